"""Emit the model as C: CasADi's code generator for the functions, Jinja2 for the rest.

Output folder (``generated/`` by default), owned entirely by the generator:

- ``stewart_ctrl_model.c``, ``stewart_ctrl_model.h``: the functions
  the C controller calls (:data:`CONTROLLER_FUNCTIONS`), the only generated code
  the controller library (and so the myRIO's) compiles;
- ``stewart_fast.c``, ``stewart_fast.h``: the estimator of the Python
  controller's fast sample (:data:`FAST_FUNCTIONS`, :mod:`modelgen.fast_sample`),
  straight-line code with the longest compile of the three, which does not
  depend on the parameters' values (they enter through its inputs): the Python
  runtime compiles it into a library of its own, once per machine for all
  parameter files with the same file (:func:`runtime_py.native.compiled.fast_library`);
- ``stewart.c``, ``stewart.h``: the other functions of :data:`Model.GENERATED`
  (the simulator's, the board's simulated I/O's, the Python runtime's);
  ``stewart.h`` includes ``stewart_ctrl_model.h`` and ``stewart_fast.h`` and
  so declares every generated function. Each is ``stewart_<name>`` with CasADi's calling convention
  ``int f(const double** arg, double** res, int* iw, double* w, int mem)``
  and ``stewart_<name>_SZ_{ARG,RES,IW,W}`` macros sizing all work memory;
  each file holds its own copy of the helpers its functions share (static);
- ``stewart_params.h``: dimensions, limits, gains and covariances as constants,
  the parameter file's sha256 (``STEWART_PARAMS_SHA256``) and the work sizes
  of the functions the C controller calls (``STEWART_CTRL_WORK_*``), all as
  plain C: the C runtime's public header includes it, CasADi's header not;
- ``stewart_board_config.h``: the board program's configuration (``[board]``:
  pin map, potentiometer calibration, PWM registers, IMU source, E-stop, loop
  rate, supervisor budgets), constants prefixed ``STEWART_BOARD_``;
- ``stewart_contracts.h``, ``stewart_board_contracts.h``, ``stewart_sensors.h``:
  the runtimes' contracts (status codes, limits, supervisor, link layouts,
  sensor model) from :mod:`modelgen.contracts` (:mod:`modelgen.contracts_emit`;
  the same for every parameter file);
- ``manifest.json``: each function's inputs, outputs, shapes, operation count
  and work sizes, the parameter file's hash and the CasADi version.

Generation is deterministic and atomic: everything is written into a temporary
folder beside the output, which replaces the output only when all succeeded.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path

import casadi as cs
import numpy as np
import jinja2

from . import constants_emit, contracts_emit
from .constants_emit import GenerationError
from .model import Model, build_model
from .params import ParameterWarning, Params
from .physics import PREFIX
from .version import __version__

BASENAME = "stewart"
#: the file (without .c / .h) of the controller's functions; BASENAME's holds the others.
#: CasADi names a file's own entry points after it (<name>_casadi_version, ...): it
#: must not begin with stewart_controller_ or stewart_sim_, the API's names, which the
#: libraries' export map (runtime_c/cmake/stewart_controller.map) exports
CONTROLLER_BASENAME = "stewart_ctrl_model"
#: the file of the Python controller's fast estimator (:data:`FAST_FUNCTIONS`)
FAST_BASENAME = "stewart_fast"
GENERATED_FILES = ("manifest.json", "stewart.c", "stewart.h", "stewart_board_config.h",
                   "stewart_board_contracts.h", "stewart_contracts.h",
                   "stewart_ctrl_model.c", "stewart_ctrl_model.h", "stewart_fast.c",
                   "stewart_fast.h", "stewart_params.h", "stewart_sensors.h")
#: the generated code's integer type; int is the natural word on the myRIO's ARM and
#: the C runtime's public struct uses int. (casadi.external, which breaks on int,
#: casadi#2616, is not used: modelgen.compiled loads the code through ctypes.)
CASADI_INT = "int"
CODEGEN_OPTIONS = {"with_header": True, "avoid_stack": True, "casadi_int": CASADI_INT,
                   "verbose": False}

#: the generated functions runtime_c/src/controller/ calls (it checks
#: at compile time that each fits the STEWART_CTRL_WORK_* sizes emitted for them):
#: generated into CONTROLLER_BASENAME.c, the controller library's only generated code
CONTROLLER_FUNCTIONS = ("fk_newton", "measurement_and_jacobian", "control_terms",
                        "dynamics_terms", "leg_lengths", "leg_jacobian", "leg_accel_bias",
                        "duty_for_force")
#: the functions generated into FAST_BASENAME.c (parameter-independent: its own library)
FAST_FUNCTIONS = ("fast_update",)

_env = jinja2.Environment(loader=jinja2.PackageLoader("modelgen", "templates"),
                          undefined=jinja2.StrictUndefined, keep_trailing_newline=True,
                          trim_blocks=False, lstrip_blocks=False)


def render_template(name: str, **context) -> str:
    """The template ``modelgen/templates/<name>`` rendered with ``context``
    (strict: a name the template uses and ``context`` lacks is an error)."""
    return _env.get_template(name).render(**context)

_DOCS = {
    "leg_lengths": "leg lengths s(q), m",
    "leg_jacobian": "leg Jacobian J = ds/dq",
    "mass_matrix": "mass matrix M(q) of the Lagrangian",
    "bias_forces": "bias h(q, qd) = C(q, qd) qd + G(q)",
    "gravity_forces": "gravity term G(q)",
    "inverse_dynamics": "tau = M(q) qdd + h(q, qd)",
    "forward_dynamics": "qdd = M^-1 (J^T F - h)",
    "fl_forces": "feedback-linearizing leg forces F = J^-T (M u + h), N",
    "dynamics_terms": "mass matrix M(q), bias h(q, qd) and leg Jacobian J(q) in one call",
    "measurement": "measurement y = (s(q), r, omega_p(r, rdot))",
    "measurement_jacobian": "measurement Jacobian dy/dxi",
    "fk_newton": "forward kinematics by Newton iterations from q0; converged flag, "
                 "iteration count, max leg-length residual (m)",
    "plant_step": "state after one sample time under constant F (RK4 sub-steps around one "
                  "forward-dynamics function)",
    "ekf_step": "one EKF cycle on x = (q, qd, d, e, b): prediction x- = A x + B a, "
                "P- = Phi P Phi^T + Q (Phi = [[F, G], [0, I]]), update one channel at a time "
                "(P - g g^T, g = P h^T / sqrt(s)), skipping unusable channels and gating outliers",
    "ekf_step_sparse": "ekf_step on the non-zeros of each channel's Jacobian row only (P "
                       "symmetric): the same numbers at a fraction of the operations",
    "drift_parity": "the drift test's parity residuals of the pose channels from their "
                    "innovations, Jacobian rows and variances, and whether the fit is well posed",
    "fast_predict": "the fast sample's prediction: the mean x- = A x + B a, the EKF's "
                    "measurement model there and its Jacobian (dense)",
    "fast_update": "the fast sample's estimator: screening, stuck test, EKF cycle, drift test "
                   "and health, and whether they were clean (the platform's parameters enter "
                   "through its inputs only)",
    "fast_law": "the fast sample's law: workspace, reference and condition checks, the LQR "
                "law's forces over the legs' effectiveness, and whether they were clean",
    "fl_lqr_control": "u = qdd_des - K (xi_hat - xi_des), F = J^-T (M u + h) saturated, "
                      "and the acceleration u_applied of the saturated F at xi_hat",
    "leg_accel_bias": "leg accelerations at zero platform acceleration, Jdot(q, qd) qd, m/s^2",
    "driven_dynamics": "the platform on driven legs at duties in [-1, 1]: qdd, the legs' "
                       "forces on the platform (N) and the motor currents (A)",
    "plant_step_driven": "state after one sample time under constant duties (RK4 sub-steps)",
    "pot_voltage": "potentiometer voltages of leg lengths s, V (noise-free, not quantized)",
    "duty_for_force": "the duty in [-1, 1] that makes each leg push F (N) at leg speed s_dot "
                      "and acceleration s_ddot: the drive model inverted, dead band compensated",
    "plant_step_param": "plant_step of the platform whose physical parameters are theta "
                        "(modelgen.plant.PLANT_PARAMETERS)",
    "plant_step_driven_param": "plant_step_driven of the platform whose physical parameters "
                               "are theta",
    "measurement_param": "noise-free measurement y = (s, r, omega_p) of the platform whose "
                         "physical parameters are theta",
    "measurement_and_jacobian": "measurement y and the structural non-zeros of dy/dxi row by "
                                "row (columns: STEWART_MEAS_JAC_COL) in one call",
    "control_terms": "tau = M(q) u + h(q, qd) by inverse dynamics, leg Jacobian J(q) and leg "
                     "lengths s(q) in one call",
}


@dataclass
class CheckResult:
    differing: list[str]
    missing: list[str]
    extra: list[str]

    @property
    def ok(self) -> bool:
        return not (self.differing or self.missing or self.extra)


def _header_context(params: Params) -> dict:
    # the file's name is left out on purpose: a renamed copy of a parameter
    # file generates the same bytes and so stays current
    return dict(modelgen_version=__version__, casadi_version=cs.__version__,
                params_sha256=params.sha256)


def _header(params: Params, style: str) -> str:
    ctx = _header_context(params)
    if style == "c":
        ctx.update(open="/*", cont=" *", close=" */")
    return render_template("file_header.j2", **ctx)


def _io(f: cs.Function, inputs: bool) -> list[dict]:
    n = f.n_in() if inputs else f.n_out()
    out = []
    for i in range(n):
        sp = f.sparsity_in(i) if inputs else f.sparsity_out(i)
        name = f.name_in(i) if inputs else f.name_out(i)
        out.append({"name": name, "shape": [sp.size1(), sp.size2()]})
    return out


def operation_count(f: cs.Function) -> int:
    """Scalar operations of ``f`` with every call inlined (SX instructions).

    A function with a linear-solver node cannot be expanded to SX; its count is
    that of its MX instructions' SX parts plus a dense estimate for the solve.
    """
    if not f.is_a("MXFunction"):
        return int(f.n_instructions())
    try:
        return int(f.expand().n_instructions())
    except RuntimeError:
        return _mx_operation_estimate(f)


def operation_count_exact(f: cs.Function) -> bool:
    """Whether :func:`operation_count` is an exact count (no linear-solver node)."""
    if not f.is_a("MXFunction"):
        return True
    try:
        f.expand()
        return True
    except RuntimeError:
        return False


def _mx_operation_estimate(f: cs.Function) -> int:
    """Count the scalar work of an MX function node by node (calls expanded)."""
    total = 0
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        if op == cs.OP_CALL:
            total += operation_count(f.instruction_MX(k).which_function())
        elif op == cs.OP_MTIMES:
            x = f.instruction_MX(k)
            a, b = x.dep(1), x.dep(2)
            total += 2 * a.size1() * a.size2() * b.size2()
        elif op == cs.OP_SOLVE:
            x = f.instruction_MX(k)
            n = x.dep(1).size1()
            total += n ** 3 // 3 + 2 * n * n * x.dep(0).size2()
        elif op not in (cs.OP_INPUT, cs.OP_OUTPUT, cs.OP_CONST, cs.OP_PARAMETER):
            total += f.instruction_MX(k).nnz()
    return total


def _work_sizes(header: str, c_name: str) -> dict:
    sizes = {}
    for key in ("ARG", "RES", "IW", "W"):
        m = re.search(rf"#define {c_name}_SZ_{key} (\d+)", header)
        if not m:
            raise GenerationError(f"{c_name}_SZ_{key} missing from the generated header")
        sizes[key.lower()] = int(m.group(1))
    return sizes


def controller_work_sizes(c_hdr: str) -> dict:
    """The largest of each work size (arg, res, iw, w) over
    :data:`CONTROLLER_FUNCTIONS`: what one controller's work arrays hold."""
    per = [_work_sizes(c_hdr, PREFIX + name) for name in CONTROLLER_FUNCTIONS]
    return {key: max(s[key] for s in per) for key in ("arg", "res", "iw", "w")}


#: the fast estimator's file (host only, never on the board): its temporaries
#: as C locals, which the compiler keeps in registers (a third fewer
#: instructions than CODEGEN_OPTIONS' work array, and a quicker compile)
FAST_CODEGEN_OPTIONS = dict(CODEGEN_OPTIONS, avoid_stack=False)


def _codegen(base: str, functions: list[cs.Function], options=None) -> tuple[str, str]:
    """CasADi's C source and header of ``functions`` as ``base``.c / ``base``.h
    (``options``: CasADi's code generator options, default CODEGEN_OPTIONS)."""
    with tempfile.TemporaryDirectory(prefix="modelgen-cg-") as tmp:
        cg = cs.CodeGenerator(base + ".c", CODEGEN_OPTIONS if options is None else options)
        for f in functions:
            cg.add(f)
        cg.generate(tmp + os.sep)
        src = Path(tmp, base + ".c").read_text()
        hdr = Path(tmp, base + ".h").read_text()
    if tmp in src or tmp in hdr:
        raise GenerationError("the generated code names a temporary path")
    return src, hdr


def check_legs_hold(params: Params, model: Model) -> bool:
    """Warn (ParameterWarning) unless the legs can hold the platform still at
    its home pose: the gravity-holding forces F = J^-T G(q_home) (N, (6,))
    within [legs.min_force, legs.max_force]; True if they can. Not an error: a
    study of force saturation wants such a platform; a user who did not mean
    it is told before the run falls at its first samples."""
    home = np.asarray(params.home_pose, dtype=float)
    hold = np.asarray(model.fl_forces(home, np.zeros(6), np.zeros(6))).ravel()
    bad = [i for i, f in enumerate(hold)
           if not np.isfinite(f) or f > params.max_force or f < params.min_force]
    if not bad:
        return True
    i = max(bad, key=lambda k: abs(hold[k]) if np.isfinite(hold[k]) else np.inf)
    warnings.warn(
        f"the legs cannot hold the platform at its home pose: leg {i + 1} needs "
        f"{hold[i]:.4g} N, outside [legs.min_force, legs.max_force] = "
        f"[{params.min_force:g}, {params.max_force:g}] N (the platform's mass "
        f"{params.platform_mass:g} kg, gravity {params.gravity:g} m/s^2): the forces "
        "saturate and the platform falls; lighten it or give stronger legs",
        ParameterWarning, stacklevel=2)
    return False


def render(params: Params, model: Model | None = None) -> dict[str, bytes]:
    """Every output file's bytes, keyed by file name (nothing is written)."""
    model = build_model(params) if model is None else model
    check_legs_hold(params, model)
    unknown = (set(CONTROLLER_FUNCTIONS) | set(FAST_FUNCTIONS)) - set(model.GENERATED)
    if unknown:
        raise GenerationError(f"CONTROLLER_FUNCTIONS not generated: {sorted(unknown)}")
    files, headers, file_of = _c_sources(params, model)
    work = controller_work_sizes(headers[CONTROLLER_BASENAME])
    ctx = _header_context(params)
    ctx.update(open="/*", cont=" *", close=" */",
               **constants_emit.params_header(params, model, CONTROLLER_FUNCTIONS, work))
    files["stewart_params.h"] = render_template("stewart_params.h.j2", **ctx)
    ctx = _header_context(params)
    ctx.update(open="/*", cont=" *", close=" */", **constants_emit.board_header(params))
    files["stewart_board_config.h"] = render_template("stewart_board_config.h.j2", **ctx)
    files.update(contracts_emit.c_headers())
    files["manifest.json"] = _manifest(params, model, headers, file_of)
    assert tuple(sorted(files)) == GENERATED_FILES
    return {name: text.encode("utf-8") for name, text in files.items()}


def _c_sources(params: Params, model: Model) -> tuple[dict, dict, dict]:
    """The generated functions' C: the controller's file and the others'
    (each ``.c`` and ``.h``, with the file header), CasADi's header of each
    (by base name) and each function's base name."""
    c_header = _header(params, "c")
    files, headers, file_of = {}, {}, {}
    own = {CONTROLLER_BASENAME: CONTROLLER_FUNCTIONS, FAST_BASENAME: FAST_FUNCTIONS}
    others = set(CONTROLLER_FUNCTIONS) | set(FAST_FUNCTIONS)
    for base in (CONTROLLER_BASENAME, FAST_BASENAME, BASENAME):
        names = [n for n in model.GENERATED
                 if (n in own[base] if base != BASENAME else n not in others)]
        src, hdr = _codegen(base, [getattr(model, n) for n in names],
                            FAST_CODEGEN_OPTIONS if base == FAST_BASENAME else None)
        if base == BASENAME:
            # stewart.h declares every generated function: the controller's and
            # the fast sample's by inclusion
            hdr = (f"/* Every generated function: the controller's ({CONTROLLER_BASENAME}.c) "
                   f"from\n * {CONTROLLER_BASENAME}.h, the Python controller's one-call sample "
                   f"({FAST_BASENAME}.c) from\n * {FAST_BASENAME}.h, the others ({BASENAME}.c) "
                   f"below. */\n#include \"{CONTROLLER_BASENAME}.h\"\n"
                   f"#include \"{FAST_BASENAME}.h\"\n" + hdr)
        files[base + ".c"], files[base + ".h"] = c_header + src, c_header + hdr
        headers[base] = hdr
        file_of.update((n, base) for n in names)
    return files, headers, file_of


def _manifest(params: Params, model: Model, headers: dict, file_of: dict) -> str:
    """manifest.json: the provenance, the file names, the board's PWM figures
    and per function its file, inputs, outputs, operation count and work sizes."""
    functions = []
    for name, f in zip(model.GENERATED, model.generated_functions()):
        functions.append(dict(name=name, c_name=f.name(), doc=_DOCS[name],
                              inputs=_io(f, True), outputs=_io(f, False),
                              operations=operation_count(f),
                              operations_exact=operation_count_exact(f),
                              c_file=file_of[name] + ".c",
                              work=_work_sizes(headers[file_of[name]], f.name())))
    header_text = (f"Generated by modelgen {__version__} with CasADi {cs.__version__} from "
                   f"the parameter file with sha256 {params.sha256}. Do not edit: change the "
                   "parameters and run `python -m modelgen generate`.")
    ctx = _header_context(params)
    pwm = params.board.pwm_setting
    ctx.update(header_text=header_text, casadi_int=CASADI_INT, functions=functions,
               controller_basename=CONTROLLER_BASENAME, fast_basename=FAST_BASENAME,
               basename=BASENAME,
               board=dict(frequency_hz=pwm.achieved_hz, divider=pwm.divider,
                          counter_max=pwm.counter_max, steps=pwm.steps,
                          loop_rate_hz=params.board.loop_rate,
                          imu_source=params.board.imu_source))
    manifest = render_template("manifest.json.j2", **ctx)
    json.loads(manifest)   # the template must produce valid JSON
    return manifest


def _check_owned(out: Path) -> None:
    if out.exists():
        if not out.is_dir():
            raise GenerationError(f"{out} exists and is not a folder: choose another --out")
        foreign = sorted(p.name for p in out.iterdir() if p.name not in GENERATED_FILES)
        if foreign:
            raise GenerationError(
                f"{out} holds files the generator did not write ({', '.join(foreign)}); "
                "it replaces the whole folder, so move them away or choose another --out")


def write(files: dict[str, bytes], out: str | Path) -> None:
    """Replace folder ``out`` with ``files``, atomically as far as the OS allows.

    Files go into a temporary sibling folder that is renamed into place; the
    previous folder is kept until the new one is in place.
    """
    out = Path(out)
    _check_owned(out)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.new-", dir=out.parent))
    except OSError as exc:    # name the folder asked for, not the temporary sibling
        raise OSError(exc.errno, f"cannot be written there ({exc.strerror})", str(out)) from None
    old = None
    try:
        for name, data in files.items():
            (tmp / name).write_bytes(data)
        os.chmod(tmp, 0o755)
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=out.parent))
            os.rmdir(old)
            os.rename(out, old)
        os.rename(tmp, out)
    except BaseException:
        if old is not None and not out.exists():
            os.rename(old, out)
            old = None
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def read_params_sha256(out: str | Path) -> str | None:
    """The parameter hash recorded in ``out/manifest.json``, or None if ``out``
    holds no readable manifest."""
    try:
        value = json.loads((Path(out) / "manifest.json").read_text(encoding="utf-8"))
        value = value.get("params_sha256") if isinstance(value, dict) else None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    return value if isinstance(value, str) else None


def generate(params: Params, out: str | Path) -> dict[str, bytes]:
    """Render and write the output folder; returns the files written."""
    files = render(params)
    write(files, out)
    return files


def check(params: Params, out: str | Path) -> CheckResult:
    """Compare folder ``out`` with what ``params`` produce, byte for byte."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise GenerationError(f"{out} is a file, not a generated folder")
    files = render(params)
    present = {p.name for p in out.iterdir()} if out.is_dir() else set()
    differing = sorted(n for n in files if n in present and (out / n).read_bytes() != files[n])
    missing = sorted(n for n in files if n not in present)
    extra = sorted(present - set(files))
    return CheckResult(differing, missing, extra)
