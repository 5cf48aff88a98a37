"""The closed loop as an FMI 2.0 co-simulation FMU (``modelgen fmu --closed-loop``).

The plant of :mod:`modelgen.fmu_export` (the generated ``stewart_plant_step``
and ``stewart_measurement``) and the C controller (``runtime_c/src/controller/``,
its sources and the controller's generated functions compiled into the FMU's
binary, the controller's memory inside the FMU instance, nothing allocated
while stepping): one sample as the C loop (``runtime_c/src/sim/``) runs it
without sensor noise, faults or drive stage, so that the FMU is deterministic.
The wrapper is ``templates/fmu/closed_loop_fmu.c``.

Variables (value references in this order, :func:`closed_loop_variables`): the
reference ``q_des.*``, ``qd_des.*``, ``qdd_des.*`` (inputs; the home pose at
rest by default), the state ``q.*``, ``qd.*``, the estimate ``q_hat.*``,
``qd_hat.*`` and the leg forces ``F[1..6]`` (outputs), the initial state
``q0.*``, ``qd0.*`` (parameters), then the Integer output ``status`` (the
controller's stewart_status). The controller runs in its default mode with
the acceleration feed-forward on. A communication step must be a whole number
of sample times; any other is refused (fmi2Error).
"""
from __future__ import annotations

import hashlib
import uuid
from pathlib import Path

from . import paths
from .fmu_export import (
    FMI_HEADERS, POSE, POSE_UNITS, RATE_UNITS, TEMPLATES, FmuError, Variable, check_out,
    package, platform_folder, read_generated, render, units_of,
)
from .params import Params
from .version import __version__

MODEL_IDENTIFIER = "stewart_closed_loop"
WRAPPER = "closed_loop_fmu.c"
#: the generated files: the plant's (stewart.c) and the controller's (stewart_ctrl_model.c);
#: stewart.h includes the Python fast estimator's header (declarations only)
GENERATED_FILES = ("stewart.c", "stewart_ctrl_model.c", "stewart.h", "stewart_ctrl_model.h",
                   "stewart_fast.h", "stewart_params.h", "stewart_sensors.h")
#: the controller's public headers, included as <stewart/...>
PUBLIC_HEADERS = ("stewart_params.h", "stewart_contracts.h")
#: the controller's sources, runtime_c/src/controller/
CONTROLLER_FILES = ("api.c", "ekf.c", "law.c", "internal.h", "linalg.h", "testing.h")
#: only the FMI functions leave the binary (the controller's API and CasADi's stay inside)
EXPORT_MAP = b"{\n  global: fmi2*;\n  local: *;\n};\n"
DESCRIPTION = ("Stewart platform closed loop: the plant (Lagrangian dynamics, RK4 over one "
               "sample time) and the C controller (EKF and feedback-linearizing LQR, default "
               "mode), noise-free sensors, from the parameter file of sha256 {sha}")


def closed_loop_variables(params: Params) -> list[Variable]:
    """Every variable of the closed-loop FMU, in value-reference order (module docstring)."""
    home = [float(x) for x in params.home_pose]
    acc_units = ("m/s2", "m/s2", "m/s2", "rad/s2", "rad/s2", "rad/s2")
    v = [Variable(f"q_des.{n}", "input", u, f"reference pose: {n}", home[i])
         for i, (n, u) in enumerate(zip(POSE, POSE_UNITS))]
    v += [Variable(f"qd_des.{n}", "input", u, f"reference pose rate: d{n}/dt", 0.0)
          for n, u in zip(POSE, RATE_UNITS)]
    v += [Variable(f"qdd_des.{n}", "input", u, f"reference acceleration: d2{n}/dt2", 0.0)
          for n, u in zip(POSE, acc_units)]
    v += [Variable(f"q.{n}", "output", u, f"pose: {n}", None) for n, u in zip(POSE, POSE_UNITS)]
    v += [Variable(f"qd.{n}", "output", u, f"pose rate: d{n}/dt", None)
          for n, u in zip(POSE, RATE_UNITS)]
    v += [Variable(f"q_hat.{n}", "output", u, f"the controller's estimate of the pose: {n}",
                   None, discrete=True) for n, u in zip(POSE, POSE_UNITS)]
    v += [Variable(f"qd_hat.{n}", "output", u, f"the controller's estimate of d{n}/dt", None,
                   discrete=True) for n, u in zip(POSE, RATE_UNITS)]
    v += [Variable(f"F[{i + 1}]", "output", "N", f"force of leg {i + 1} over the last sample",
                   None, discrete=True) for i in range(6)]
    v += [Variable(f"q0.{n}", "parameter", u, f"initial pose: {n}", home[i])
          for i, (n, u) in enumerate(zip(POSE, POSE_UNITS))]
    v += [Variable(f"qd0.{n}", "parameter", u, f"initial pose rate: d{n}/dt", 0.0)
          for n, u in zip(POSE, RATE_UNITS)]
    v += [Variable("status", "output", "", "the most severe stewart_status of the step's "
                   "samples (0: STEWART_OK; stewart_controller.h)", None, kind="Integer")]
    return v


def _sources(params: Params, generated: Path) -> dict[str, bytes]:
    """The sources/ of the FMU but its configuration, by path under sources/."""
    sources = read_generated(generated, params, GENERATED_FILES)
    generated = Path(generated)
    for name in PUBLIC_HEADERS:
        sources[f"stewart/{name}"] = (generated / name).read_bytes()
    runtime_c = paths.runtime_c_source()
    sources["stewart/stewart_controller.h"] = \
        (runtime_c / "include" / "stewart" / "stewart_controller.h").read_bytes()
    for name in CONTROLLER_FILES:
        sources[name] = (runtime_c / "src" / "controller" / name).read_bytes()
    sources[WRAPPER] = (TEMPLATES / WRAPPER).read_bytes()
    for header in sorted(FMI_HEADERS.glob("fmi2*.h")):
        sources[header.name] = header.read_bytes()
    return sources


def closed_loop_files(params: Params, generated: Path) -> dict[str, bytes]:
    """Every file of the closed-loop FMU but its binary, by path in the zip."""
    variables = closed_loop_variables(params)
    sources = _sources(params, generated)
    vr = {v.name: i for i, v in enumerate(variables)}
    reals = [v for v in variables if v.kind == "Real"]
    context = dict(
        version=__version__, params_sha256=params.sha256, n_real=len(reals),
        vr_ref=vr["q_des.x"], vr_q=vr["q.x"], vr_xi_hat=vr["q_hat.x"], vr_f=vr["F[1]"],
        vr_xi0=vr["q0.x"], vr_status=vr["status"], sample_time=repr(float(params.sample_time)),
        leg_quantum=repr(float(params.leg_length_quantum)), starts=[v.start_text for v in reals])
    digest = hashlib.sha256()
    for name in sorted(sources):
        digest.update(name.encode() + b"\0" + sources[name] + b"\0")
    guid = "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, "stewart-codegen:" + MODEL_IDENTIFIER
                                + ":" + digest.hexdigest())) + "}"
    sources["fmu_config.h"] = render("closed_loop_config.h.j2", guid=guid, **context).encode()
    description = render(
        "modelDescription.xml.j2", guid=guid, version=__version__, identifier=MODEL_IDENTIFIER,
        description=DESCRIPTION.format(sha=params.sha256), variables=variables,
        units=units_of(variables),
        sample_time=float(params.sample_time),
        sources=[n for n in sorted(sources) if n.endswith(".c")],
        outputs=[i + 1 for i, v in enumerate(variables) if v.causality == "output"])
    files = {"modelDescription.xml": description.encode()}
    files.update({f"sources/{n}": b for n, b in sorted(sources.items())})
    return files


def build_closed_loop_fmu(params: Params, generated: Path, out: Path, progress=None) -> Path:
    """The closed-loop FMU of ``params`` from the generated code in ``generated``, at
    ``out`` (``progress``: see :func:`modelgen.fmu_export.build_binary`)."""
    out = check_out(out)
    platform_folder()
    files = closed_loop_files(params, generated)
    build = paths.build_root() / "fmu" / MODEL_IDENTIFIER
    export_map = build / "exports.map"
    try:
        build.mkdir(parents=True, exist_ok=True)
        if not export_map.is_file() or export_map.read_bytes() != EXPORT_MAP:
            export_map.write_bytes(EXPORT_MAP)
    except OSError as exc:
        raise FmuError(f"{build}: cannot build there ({exc.strerror})") from None
    return package(files, out, progress, MODEL_IDENTIFIER,
                   hand_written=(WRAPPER,) + CONTROLLER_FILES,
                   link_flags=(f"-Wl,--version-script={export_map}",))
