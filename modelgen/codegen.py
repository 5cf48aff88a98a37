"""Emit the model as C: CasADi's code generator for the functions, Jinja2 for the rest.

Output folder (``generated/`` by default), owned entirely by the generator:

- ``stewart_ctrl_model.c``, ``stewart_ctrl_model.h``: the functions
  the C controller calls (:data:`CONTROLLER_FUNCTIONS`), the only generated code
  the controller library (and so the myRIO's) compiles;
- ``stewart.c``, ``stewart.h``: the other functions of :data:`Model.GENERATED`
  (the simulator's, the board's simulated I/O's, the Python runtime's);
  ``stewart.h`` includes ``stewart_ctrl_model.h`` and so declares every
  generated function. Each is ``stewart_<name>`` with CasADi's calling convention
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
from dataclasses import dataclass
from pathlib import Path

import casadi as cs
import jinja2
import numpy as np

from . import contracts_emit
from .control_design import lqr_gain, paper_ekf_tuning, physical_ekf_tuning
from .model import EFF, NB, NE, NEF, NY, Model, build_model
from .params import LATENCY_BUFFER_SAMPLES, Params
from .physics import NLEG, NQ, NX, PREFIX
from .plant import N_PLANT_PARAMETERS
from .version import __version__

BASENAME = "stewart"
#: the file (without .c / .h) of the controller's functions; BASENAME's holds the others.
#: CasADi names a file's own entry points after it (<name>_casadi_version, ...): it
#: must not begin with stewart_controller_ or stewart_sim_, the API's names, which the
#: libraries' export map (runtime_c/cmake/stewart_controller.map) exports
CONTROLLER_BASENAME = "stewart_ctrl_model"
GENERATED_FILES = ("manifest.json", "stewart.c", "stewart.h", "stewart_board_config.h",
                   "stewart_board_contracts.h", "stewart_contracts.h",
                   "stewart_ctrl_model.c", "stewart_ctrl_model.h",
                   "stewart_params.h", "stewart_sensors.h")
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


class GenerationError(RuntimeError):
    """The generator could not produce or place its output."""


@dataclass
class CheckResult:
    differing: list[str]
    missing: list[str]
    extra: list[str]

    @property
    def ok(self) -> bool:
        return not (self.differing or self.missing or self.extra)


def _fmt(x: float) -> str:
    """Lossless C literal of a double (repr is the shortest round-trip form)."""
    x = float(x)
    if not np.isfinite(x):
        raise GenerationError(f"non-finite constant {x!r}")
    s = repr(x)
    return s if any(c in s for c in ".en") else s + ".0"


def _array(name: str, a: np.ndarray, doc: str) -> dict:
    a = np.atleast_2d(np.asarray(a, dtype=float))
    rows, cols = a.shape
    lines = [", ".join(_fmt(v) for v in a[:, j]) + "," for j in range(cols)]
    return dict(name=name, doc=doc, rows=rows, cols=cols, size=rows * cols, lines=lines)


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


def _identity_blocks(m: np.ndarray, what: str) -> np.ndarray:
    """The scalars c_IJ of a matrix made of 6 x 6 blocks c_IJ I (rows and
    columns multiples of 6), or GenerationError naming the matrix."""
    rows, cols = m.shape[0] // NQ, m.shape[1] // NQ
    c = m[::NQ, ::NQ].copy()
    if not np.array_equal(np.kron(c, np.eye(NQ)), m):
        raise GenerationError(f"{what} is not made of multiples of the 6 x 6 identity: the C "
                              "controller's structured mean prediction does not apply")
    return c.reshape(rows, cols)


def _ekf_structure(tuning, mode: str) -> tuple[np.ndarray, np.ndarray]:
    """Check the structure the C controller's prediction relies on and return
    the block scalars of A (3 x 3) and B (3 x 1): every scheduled Phi is
    [[F, G], [0, I]] (d a random walk) and every Q block diagonal in (xi, d)."""
    for phi, q in zip(tuning.transitions, tuning.process_noises):
        if not (np.array_equal(phi[NX:, :NX], np.zeros((NE - NX, NX)))
                and np.array_equal(phi[NX:, NX:], np.eye(NE - NX))):
            raise GenerationError(f"{mode} EKF: Phi's disturbance rows are not [0, I]")
        if np.any(phi[:NX, EFF:] != 0):
            raise GenerationError(f"{mode} EKF: Phi moves xi with the gyro bias, or its leg "
                                  "effectiveness columns are not left to the runtimes (0)")
        if np.any(q[:NX, NX:] != 0) or np.any(q[NX:, :NX] != 0):
            raise GenerationError(f"{mode} EKF: Q couples xi and d")
    # e and the gyro bias (rows and columns 18 on) do not move in the mean step
    a, b, n3 = tuning.mean_transition, tuning.input_matrix, 3 * NQ
    if not (np.array_equal(a[n3:], np.eye(NE)[n3:]) and np.array_equal(a[:n3, n3:], 0 * a[:n3, n3:])
            and not b[n3:].any()):
        raise GenerationError(f"{mode} EKF: the mean step moves the gyro bias")
    return (_identity_blocks(a[:n3, :n3], f"{mode} EKF mean transition A"),
            _identity_blocks(b[:n3], f"{mode} EKF input matrix B"))


def _int_array(name: str, values, doc: str) -> dict:
    values = [int(v) for v in values]
    return dict(name=name, doc=doc, size=len(values), line=", ".join(map(str, values)))


def _drive_context(p: Params) -> dict:
    from . import drive
    d = p.drive
    return dict(model=drive.DRIVE_MODELS.index(d.model), model_name=d.model,
                plant_substeps=d.plant_substeps, gear_ratio=_fmt(d.gear_ratio),
                no_load_speed=_fmt(drive.no_load_speed(d)),
                governor_speed=_fmt(d.governor_speed),
                stall_force=_fmt(drive.steady_force(d, 1.0, 1e-9)),
                reflected_inertia=_fmt(d.reflected_inertia),
                pot_gain=_fmt(d.pot_gain), pot_offset=_fmt(d.pot_offset),
                pot_noise_std=_fmt(d.pot_noise_std), adc_bits=d.adc_bits,
                adc_min=_fmt(d.adc_min), adc_max=_fmt(d.adc_max),
                leg_servo_gain=_fmt(d.leg_servo_gain),
                servo_prediction_share=_fmt(d.leg_servo_prediction_share),
                disturbance_variance=_fmt(d.disturbance_rate_std ** 2 * p.sample_time),
                supply_voltage=_fmt(d.supply_voltage), force_constant=_fmt(d.force_constant),
                circuit_resistance=_fmt(d.motor_resistance + d.bridge_resistance),
                bridge_drop=_fmt(d.bridge_drop), bridge_smoothing=_fmt(d.bridge_smoothing_voltage))


def _board_context(p: Params) -> dict:
    from . import board as bm
    b = p.board
    pwm = b.pwm_setting
    if pwm is None:        # validated parameters always have one
        raise GenerationError(f"board.pwm_frequency = {b.pwm_frequency}: not achievable")

    def ints(values):
        return ", ".join(str(int(v)) for v in values)

    def doubles(values):
        return ", ".join(_fmt(v) for v in values)

    def names(values):
        return ", ".join(f'"{v}"' for v in values)
    pins = {role: b.pins(role) for role in ("pwm", "in1", "in2", "pot")}
    legs = dict(
        pwm_connector=ints(q.connector_index for q in pins["pwm"]),
        pwm_channel=ints(q.index for q in pins["pwm"]),
        pwm_bit=ints(bm.sysselect_bit(q) for q in pins["pwm"]),
        in1_connector=ints(q.connector_index for q in pins["in1"]),
        in1_dio=ints(q.index for q in pins["in1"]),
        in2_connector=ints(q.connector_index for q in pins["in2"]),
        in2_dio=ints(q.index for q in pins["in2"]),
        pot_connector=ints(q.connector_index for q in pins["pot"]),
        pot_channel=ints(q.index for q in pins["pot"]),
        pot_gain=doubles(b.pot_gain), pot_offset=doubles(b.pot_offset),
        pot_min=doubles(bm.AI_RANGE[q.connector][0] for q in pins["pot"]),
        pot_max=doubles(bm.AI_RANGE[q.connector][1] for q in pins["pot"]),
        pwm_name=names(b.pwm), in1_name=names(b.in1), in2_name=names(b.in2),
        pot_name=names(b.pot))
    estop = bm.PINS.get(b.estop_pin) if b.estop_pin else None
    return dict(
        loop_rate=_fmt(b.loop_rate), loop_period_ns=b.loop_period_ns, rt_priority=b.rt_priority,
        deadline_miss_budget=b.deadline_miss_budget, deadline_miss_window=b.deadline_miss_window,
        saturation_budget_s=_fmt(b.saturation_budget_s),
        saturation_budget_periods=b.saturation_budget_periods,
        reinit_budget_s=_fmt(b.reinit_budget_s), reinit_budget_periods=b.reinit_budget_periods,
        leg_margin=_fmt(b.leg_margin),
        leg_min=_fmt(p.min_length + b.leg_margin), leg_max=_fmt(p.max_length - b.leg_margin),
        link_timeout_periods=b.link_timeout_periods,
        pwm=dict(requested=_fmt(pwm.requested_hz), achieved=_fmt(pwm.achieved_hz),
                 divider=pwm.divider, clock_select=pwm.clock_select,
                 counter_max=pwm.counter_max, steps=pwm.steps,
                 resolution=_fmt(pwm.resolution), resolution_pct=f"{100 * pwm.resolution:.4g}",
                 bits=f"{pwm.bits:.2f}"),
        imu=dict(source=bm.IMU_SOURCES.index(b.imu_source), source_name=b.imu_source,
                 bus="AB".index(b.imu_bus), bus_name=b.imu_bus,
                 address=f"0x{b.imu_i2c_address:02x}", speed=b.imu_i2c_speed,
                 counter=bm.I2C_COUNTERS[b.imu_i2c_speed], baud=b.imu_uart_baud,
                 timeout=b.imu_timeout_periods),
        estop=dict(present=int(estop is not None),
                   connector=estop.connector_index if estop else 0,
                   dio=estop.index if estop else 0,
                   active_high=int(b.estop_active == "high"), name=b.estop_pin),
        legs=legs)


def _codegen(base: str, functions: list[cs.Function]) -> tuple[str, str]:
    """CasADi's C source and header of ``functions`` as ``base``.c / ``base``.h."""
    with tempfile.TemporaryDirectory(prefix="modelgen-cg-") as tmp:
        cg = cs.CodeGenerator(base + ".c", CODEGEN_OPTIONS)
        for f in functions:
            cg.add(f)
        cg.generate(tmp + os.sep)
        src = Path(tmp, base + ".c").read_text()
        hdr = Path(tmp, base + ".h").read_text()
    if tmp in src or tmp in hdr:
        raise GenerationError("the generated code names a temporary path")
    return src, hdr


def render(params: Params, model: Model | None = None) -> dict[str, bytes]:
    """Every output file's bytes, keyed by file name (nothing is written)."""
    model = build_model(params) if model is None else model
    unknown = set(CONTROLLER_FUNCTIONS) - set(model.GENERATED)
    if unknown:
        raise GenerationError(f"CONTROLLER_FUNCTIONS not generated: {sorted(unknown)}")
    c_header = _header(params, "c")
    files, headers, file_of = {}, {}, {}
    for base in (CONTROLLER_BASENAME, BASENAME):
        names = [n for n in model.GENERATED if (n in CONTROLLER_FUNCTIONS) == (base != BASENAME)]
        src, hdr = _codegen(base, [getattr(model, n) for n in names])
        if base == BASENAME:
            # stewart.h declares every generated function: the controller's by inclusion
            hdr = (f"/* Every generated function: the controller's ({CONTROLLER_BASENAME}.c) "
                   f"from\n * {CONTROLLER_BASENAME}.h, the others ({BASENAME}.c) below. */\n"
                   f"#include \"{CONTROLLER_BASENAME}.h\"\n" + hdr)
        files[base + ".c"], files[base + ".h"] = c_header + src, c_header + hdr
        headers[base] = hdr
        file_of.update((n, base) for n in names)
    c_hdr = headers[CONTROLLER_BASENAME]

    k = lqr_gain(params)
    phys = physical_ekf_tuning(params, model)
    paper = paper_ekf_tuning(params)
    p = params
    n_sched = phys.heights.size

    def schedule(mats):
        return np.stack([m.reshape(-1, order="F") for m in mats], axis=1)
    a_blocks, b_blocks = _ekf_structure(phys, "default")
    pa_blocks, pb_blocks = _ekf_structure(paper, "paper")
    row_start, jac_col = model.measurement_jacobian_pattern
    arrays = [
        _array("STEWART_BASE_JOINTS", p.base_joints.T, "base joints b_i in {B}, column i = leg i, m"),
        _array("STEWART_PLATFORM_JOINTS", p.platform_joints.T,
               "platform joints p_i in {P}, column i = leg i, m"),
        _array("STEWART_HOME_POSE", p.home_pose.reshape(-1, 1), "home pose q"),
        _array("STEWART_HOME_HOLDING_FORCES",
               np.array(model.fl_forces(p.home_pose, np.zeros(NQ), np.zeros(NQ))),
               "leg forces that hold the platform at rest at the home pose, N"),
        _array("STEWART_LQR_GAIN", k,
               "LQR gain K of the double integrator, u = qdd_des - K (xi - xi_des)"),
        _array("STEWART_LQR_PAPER_GAIN", lqr_gain(params, paper=True),
               "LQR gain K with the paper's weights"),
        _array("STEWART_LQR_STATE_WEIGHT", p.state_weight, "LQR state weight N"),
        _array("STEWART_LQR_INPUT_WEIGHT", p.input_weight, "LQR input weight O"),
        _array("STEWART_EKF_A", phys.mean_transition,
               "EKF mean prediction A of x = (q, qd, d), zero-order hold "
               "[[I, dt I, dt^2/2 I], [0, I, dt I], [0, 0, I]] (the default filter "
               "steps with STEWART_EKF_MEAN_STEP_SCHEDULE; A, B are its limit at A_c = 0)"),
        _array("STEWART_EKF_B", phys.input_matrix,
               "EKF mean prediction B (default: zero-order hold [[dt^2/2 I], [dt I], [0]])"),
        _array("STEWART_EKF_PHI", phys.transition,
               "EKF covariance prediction Phi = expm(A_c dt), A_c at the home height"),
        _array("STEWART_EKF_SCHEDULE_HEIGHTS", phys.heights.reshape(-1, 1),
               "heights z (m) of the scheduled covariance prediction, level pose"),
        _array("STEWART_EKF_PHI_SCHEDULE", schedule(phys.transitions),
               "Phi = expm(A_c(z) dt) at each scheduled height, column k = Phi_k column-major"),
        _array("STEWART_EKF_Q_SCHEDULE", schedule(phys.process_noises),
               "process noise Q(z) at each scheduled height, column k = Q_k column-major"),
        _array("STEWART_EKF_MEAN_STEP_SCHEDULE", schedule(phys.mean_steps),
               "mean prediction x-[:12] = x[:12] + Psi(z) (qd, a + d), Psi = the integral "
               "of expm(s A_c(z)) over the sample (12 x 12), column k = Psi_k column-major"),
        _array("STEWART_EKF_FORCE_INPUT_SCHEDULE", schedule(phys.force_inputs),
               "Phi's d columns times M^-1 J^T (12 x 6) at each scheduled height: xi's "
               "response over a sample to a constant unit force on each leg; Phi's e "
               "columns are it times diag(F_cmd), column k = height k column-major"),
        _array("STEWART_EKF_DRIVEN_FORCE_INPUT_SCHEDULE", schedule(phys.driven_force_inputs),
               "driven (P16) legs: Phi's d columns times M^-1 J^T (k0 I + m_r J M^-1 J^T)^-1 "
               "(12 x 6) at each scheduled height: xi's response over a sample to a constant "
               "unit motor force on each leg, the rotor's reflected inertia m_r moving with "
               "the platform; Phi's e columns are it times the duty's motor force per unit "
               "e, column k = height k column-major"),
        _array("STEWART_DRIVEN_ACCELERATION_SCHEDULE", schedule(phys.driven_accelerations),
               "driven (P16) legs: M^-1 J^T (k0 I + m_r J M^-1 J^T)^-1 (6 x 6) at each "
               "scheduled height, the platform's acceleration per unit motor force on each "
               "leg (for the duties' force beyond the law's: the servo's), column k = "
               "height k column-major"),
        _array("STEWART_EKF_PAPER_A", paper.mean_transition,
               "paper's EKF prediction A_d = [[I, dt I], [0, I]] (d: constant, unused)"),
        _array("STEWART_EKF_PAPER_B", paper.input_matrix,
               "paper's EKF prediction B_d = [[0], [dt I], [0]]"),
        _array("STEWART_EKF_PROCESS_NOISE", phys.process_noise,
               "EKF process noise Q, physically derived (default tuning), home height"),
        _array("STEWART_EKF_MEASUREMENT_NOISE", phys.measurement_noise,
               "EKF measurement noise R, from the sensor noise (default tuning)"),
        _array("STEWART_EKF_INITIAL_COVARIANCE", phys.initial_covariance,
               "EKF initial covariance P0 (default tuning)"),
        _array("STEWART_EKF_PAPER_PROCESS_NOISE", paper.process_noise,
               "EKF process noise, the paper's tuning (d block 0)"),
        _array("STEWART_EKF_PAPER_MEASUREMENT_NOISE", paper.measurement_noise,
               "EKF measurement noise, the paper's tuning"),
        _array("STEWART_EKF_PAPER_INITIAL_COVARIANCE", paper.initial_covariance,
               "EKF initial covariance, the paper's tuning (d block 0)"),
        _array("STEWART_EKF_A_BLOCKS", a_blocks,
               "STEWART_EKF_A as 6 x 6 blocks c_IJ I of (q, qd, d): the c_IJ"),
        _array("STEWART_EKF_B_BLOCKS", b_blocks, "STEWART_EKF_B as blocks c_I I: the c_I"),
        _array("STEWART_EKF_PAPER_A_BLOCKS", pa_blocks, "STEWART_EKF_PAPER_A's block scalars"),
        _array("STEWART_EKF_PAPER_B_BLOCKS", pb_blocks, "STEWART_EKF_PAPER_B's block scalars"),
        _array("STEWART_MAX_REFERENCE_RATE", p.max_reference_rate.reshape(-1, 1),
               "references with |qd_des| above this are refused, m/s and rad/s"),
        _array("STEWART_MAX_REFERENCE_ACCELERATION", p.max_reference_acceleration.reshape(-1, 1),
               "references with |qdd_des| above this are refused, m/s^2 and rad/s^2"),
    ]
    # [calibration]: emitted only when a leg reads an offset, so that the
    # uncalibrated parameters generate the same bytes as before the table
    # existed; the runtimes subtract it from the leg readings before fusion
    leg_offset = bool(np.any(p.leg_length_offset != 0.0))
    if leg_offset:
        arrays.append(_array("STEWART_LEG_LENGTH_OFFSET", p.leg_length_offset.reshape(-1, 1),
                             "[calibration] what leg encoder i reads beyond the true length, m "
                             "(subtracted from y[i] before fusion)"))
    ctx = _header_context(params)
    ctx.update(open="/*", cont=" *", close=" */", nq=NQ, nx=NX, ny=NY, nleg=NLEG,
               leg_offset=leg_offset,
               sample_time=_fmt(p.sample_time), plant_substeps=p.plant_substeps,
               plant_parameters=N_PLANT_PARAMETERS,
               gravity=_fmt(p.gravity), min_length=_fmt(p.min_length),
               max_length=_fmt(p.max_length), min_force=_fmt(p.min_force),
               max_force=_fmt(p.max_force), fk_max_iterations=p.fk_max_iterations,
               fk_tolerance=_fmt(p.fk_tolerance), leg_length_std=_fmt(p.leg_length_std),
               euler_angle_std=_fmt(p.euler_angle_std), body_rate_std=_fmt(p.body_rate_std),
               ne=NE, nef=NEF, nb=NB, n_schedule=n_sched, gate_sigma=_fmt(phys.gate_sigma),
               reinit_samples=max(1, int(round(p.reinit_after_s / p.sample_time))),
               legs_latency=int(round(p.legs_latency / p.sample_time)),
               imu_latency=int(round(p.imu_latency / p.sample_time)),
               fusion_horizon=int(round(p.latency_limit / p.sample_time)),
               latency_buffer=LATENCY_BUFFER_SAMPLES,
               arrays=arrays, controller_functions=[PREFIX + n for n in CONTROLLER_FUNCTIONS],
               jac_nnz=int(row_start[-1]),
               int_arrays=[_int_array("STEWART_MEAS_JAC_ROW_START", row_start,
                                      "non-zeros of row i of dy/dxi: [start[i], start[i + 1])"),
                           _int_array("STEWART_MEAS_JAC_COL", jac_col,
                                      "column of each non-zero of dy/dxi, row by row")],
               work=controller_work_sizes(c_hdr), drive=_drive_context(p))
    files["stewart_params.h"] = render_template("stewart_params.h.j2", **ctx)
    ctx = _header_context(params)
    ctx.update(open="/*", cont=" *", close=" */", **_board_context(params))
    files["stewart_board_config.h"] = render_template("stewart_board_config.h.j2", **ctx)
    files.update(contracts_emit.c_headers())

    functions = []
    for name, f in zip(model.GENERATED, model.generated_functions()):
        functions.append(dict(name=name, c_name=f.name(), doc=_DOCS[name],
                              inputs=_io(f, True), outputs=_io(f, False),
                              operations=operation_count(f),
                              operations_exact=operation_count_exact(f),
                              c_file=file_of[name] + ".c",
                              work=_work_sizes(headers[file_of[name]], f.name())))
    header_text = (f"Generated by modelgen {__version__} with CasADi {cs.__version__} from "
                   f"the parameter file with sha256 {p.sha256}. Do not edit: change the "
                   "parameters and run `python -m modelgen generate`.")
    ctx = _header_context(params)
    pwm = p.board.pwm_setting
    ctx.update(header_text=header_text, casadi_int=CASADI_INT, functions=functions,
               controller_basename=CONTROLLER_BASENAME, basename=BASENAME,
               board=dict(frequency_hz=pwm.achieved_hz, divider=pwm.divider,
                          counter_max=pwm.counter_max, steps=pwm.steps,
                          loop_rate_hz=p.board.loop_rate, imu_source=p.board.imu_source))
    manifest = render_template("manifest.json.j2", **ctx)
    json.loads(manifest)   # the template must produce valid JSON
    files["manifest.json"] = manifest
    assert tuple(sorted(files)) == GENERATED_FILES
    return {name: text.encode("utf-8") for name, text in files.items()}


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
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.new-", dir=out.parent))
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
