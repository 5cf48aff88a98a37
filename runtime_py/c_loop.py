"""The closed loop in one C call: ``libstewart_sim`` (``runtime_c/sim/``) through ctypes.

:func:`run` is what ``sim.simulate`` does with ``SimOptions(loop="c")``: the
same plant (the generated one, or a :class:`sim.ParametricPlant`), the same
pre-drawn sensor and force noise, the same faults (a ``faults.FaultSchedule``)
and the C controller, the whole run inside C; the result is the
``SimResult`` the Python loop gives with ``controller="c"``.

The library is loaded inside the process that calls (a ctypes handle cannot
be pickled): a worker of a Monte Carlo study calls :func:`run` (or
``simulate``) itself, and the first call in each process builds (if needed)
and loads the library of its generated folder.
"""
from __future__ import annotations

import ctypes
import time
from pathlib import Path

import numpy as np

#: the stewart_sim_fault_kind of each fault name of runtime_py.faults
FAULT_KINDS = {"noise-scale": 1, "imu-dropout": 2, "gyro-dropout": 2, "encoder-dropout": 2,
               "encoder-stuck": 3, "gyro-stuck": 3, "stuck": 3, "set": 4, "encoder-spike": 5,
               "imu-bias": 5, "delay": 6, "force-loss": 7, "drift": 8}
STOP_LEG_LIMIT, STOP_NONFINITE = 1, 2
_STATUS = {1: "a NULL pointer", 2: "a configuration value out of range",
           3: "work memory too small", 4: "the controller refused its set-up",
           5: "a generated plant function failed"}

_i32, _dbl = ctypes.c_int32, ctypes.c_double
_pd, _pi = ctypes.POINTER(_dbl), ctypes.POINTER(_i32)


class Fault(ctypes.Structure):
    _fields_ = [("kind", _i32), ("k0", _i32), ("k1", _i32), ("leg", _i32), ("n_channels", _i32),
                ("channels", _i32 * 12), ("value", _dbl), ("held", _dbl * 12)]


class Config(ctypes.Structure):
    _fields_ = [("n_samples", _i32), ("mode", _i32), ("feedforward", _i32), ("drive", _i32),
                ("parametric", _i32), ("n_faults", _i32), ("leg_min", _dbl), ("leg_max", _dbl),
                ("leg_length_std", _dbl), ("leg_length_quantum", _dbl)]


class Inputs(ctypes.Structure):
    _fields_ = [("xi0", _pd), ("q_des", _pd), ("qd_des", _pd), ("qdd_des", _pd),
                ("noise", _pd), ("force_noise", _pd), ("theta", _pd),
                ("faults", ctypes.POINTER(Fault)), ("history", _pd)]


class Outputs(ctypes.Structure):
    _fields_ = [("xi", _pd), ("xi_hat", _pd), ("y", _pd), ("forces", _pd), ("duty", _pd),
                ("status", _pi), ("conditions", ctypes.POINTER(ctypes.c_uint32)),
                ("samples", _i32), ("stop", _i32), ("stop_sample", _i32),
                ("stop_leg", _i32), ("stop_length", _dbl)]


class CLoopError(RuntimeError):
    """libstewart_sim refused the run (a status other than STEWART_SIM_OK)."""


_LIBRARIES: dict[str, ctypes.CDLL] = {}
_BUILT: dict[str, Path] = {}


def library_path(generated: str | Path) -> Path:
    """libstewart_sim.so of the host build of ``generated``: built (CMake, if
    anything changed) on the first call in a process, then reused."""
    from .c_controller import build
    key = str(Path(generated).resolve())
    if key not in _BUILT:
        # the loop's library only: a variant's folder needs no test programs
        _BUILT[key] = build("host", generated, targets=["stewart_sim"]) / "sim" / \
            "libstewart_sim.so"
    return _BUILT[key]


def load(path: str | Path) -> ctypes.CDLL:
    """The library at ``path``, loaded once per process."""
    key = str(Path(path).resolve())
    lib = _LIBRARIES.get(key)
    if lib is None:
        lib = ctypes.CDLL(key)
        lib.stewart_sim_run.argtypes = [ctypes.POINTER(Config), ctypes.POINTER(Inputs),
                                        ctypes.POINTER(Outputs), ctypes.c_void_p, _i32]
        for name in ("stewart_sim_run", "stewart_sim_work_size", "stewart_sim_plant_parameters",
                     "stewart_controller_params_sha256"):
            getattr(lib, name).restype = _i32
        lib.stewart_sim_work_size.argtypes = [_pi]
        lib.stewart_sim_plant_parameters.argtypes = [_pi]
        lib.stewart_controller_params_sha256.argtypes = [ctypes.c_char_p, _i32]
        _LIBRARIES[key] = lib
    return lib


def params_sha256(lib: ctypes.CDLL) -> str:
    """The parameter hash the library was generated from."""
    buf = ctypes.create_string_buffer(65)
    lib.stewart_controller_params_sha256(buf, 65)
    return buf.value.decode("ascii")


def _ptr(a: np.ndarray | None, kind=_pd):
    return None if a is None else a.ctypes.data_as(kind)


def _rows(a, cols: int) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(a, dtype=float).reshape(-1, cols))


def fault_table(faults) -> tuple[ctypes.Array | None, bool]:
    """The stewart_sim_fault array of a ``faults.FaultSchedule`` (None for
    none) and whether it has a delay (which needs the history array)."""
    from .faults import FaultSchedule

    if faults is None:
        return None, False
    if not isinstance(faults, FaultSchedule):
        raise ValueError("the C loop takes faults as a runtime_py.faults.FaultSchedule, "
                         f"not {type(faults).__name__}")
    table = (Fault * max(1, len(faults.faults)))()
    for row, f, (k0, k1) in zip(table, faults.faults, faults.windows):
        row.kind, row.k0, row.k1 = FAULT_KINDS[f.name], k0, k1
        row.leg = f.leg if f.kind.stage == "actuator" else 0
        row.n_channels = len(f.channels)
        for i, ch in enumerate(f.channels):
            row.channels[i] = ch
        row.value = 0.0 if f.value is None else f.value
        if f.name == "drift":            # the C loop adds value (k - k0): the drift per sample
            row.value = f.value * faults.dt
    return table, any(f.name == "delay" for f in faults.faults)


def _config(n: int, params, backend, opt, feedforward: bool, plant, faults) -> Config:
    from .c_controller import DRIVE_STAGES, MODES

    c = backend.constants
    driven = opt.actuators == "p16"
    return Config(n_samples=n, mode=MODES["paper" if opt.paper else "default"],
                  feedforward=int(feedforward), drive=DRIVE_STAGES[opt.drive if driven else None],
                  parametric=int(plant is not None),
                  n_faults=len(faults.faults) if faults is not None else 0,
                  leg_min=plant.min_length if plant else c["STEWART_MIN_LEG_LENGTH"],
                  leg_max=plant.max_length if plant else c["STEWART_MAX_LEG_LENGTH"],
                  leg_length_std=params.leg_length_std,
                  leg_length_quantum=params.leg_length_quantum)


def _inputs(reference, noise, force_noise, plant, faults) -> tuple[Inputs, list]:
    """The Inputs of a run and the arrays and table it points into (keep them alive)."""
    table, delayed = fault_table(faults)
    arrays = [np.ascontiguousarray(reference.xi0, dtype=float),
              *(_rows(a, 6) for a in (reference.q_des, reference.qd_des, reference.qdd_des)),
              _rows(noise, 12), None if force_noise is None else _rows(force_noise, 6),
              None if plant is None else np.ascontiguousarray(plant.theta, dtype=float)]
    history = np.zeros((reference.t.size, 12)) if delayed else None
    inputs = Inputs(*[_ptr(a) for a in arrays], table, _ptr(history))
    return inputs, arrays + [table, history]


def _outputs(n: int, driven: bool) -> tuple[Outputs, dict]:
    """The Outputs of a run of n samples and its arrays by SimResult's names."""
    arrays = {"xi": np.zeros((n, 12)), "xi_hat": np.zeros((n, 12)), "y": np.zeros((n, 12)),
              "F": np.zeros((n, 6)), "duty": np.zeros((n, 6)) if driven else None,
              "status": np.zeros(n, dtype=np.int32),
              "conditions": np.zeros(n, dtype=np.uint32)}
    out = Outputs(*[_ptr(arrays[k]) for k in ("xi", "xi_hat", "y", "F", "duty")],
                  _ptr(arrays["status"], _pi),
                  _ptr(arrays["conditions"], ctypes.POINTER(ctypes.c_uint32)))
    return out, arrays


def _call(lib, cfg: Config, inputs: Inputs, outputs: Outputs) -> float:
    """stewart_sim_run in work memory of its own; its wall time (s)."""
    size = _i32()
    lib.stewart_sim_work_size(ctypes.byref(size))
    work = np.zeros(-(-size.value // 8))          # doubles: aligned for double
    t0 = time.perf_counter()
    rc = lib.stewart_sim_run(ctypes.byref(cfg), ctypes.byref(inputs), ctypes.byref(outputs),
                             work.ctypes.data, size.value)
    wall = time.perf_counter() - t0
    if rc != 0:
        raise CLoopError(f"stewart_sim_run: status {rc}: {_STATUS.get(rc, 'unknown')}")
    return wall


def run(reference, params, backend, opt, noise: np.ndarray, force_noise: np.ndarray | None,
        feedforward: bool, plant=None, faults=None):
    """The run of ``sim.simulate`` with ``opt.loop == "c"`` (already validated;
    ``reference`` the law's, ``noise`` (N, 12) and ``force_noise`` (N, 6) or
    None drawn as the Python loop draws them): a ``SimResult``, or
    ``SimulationError`` with the result up to the stop."""
    from .compiled import ProvenanceError
    from .controller import loop_constants
    from .sim import ParametricPlant, SimResult, SimulationError, _head

    if plant is not None and not isinstance(plant, ParametricPlant):
        raise ValueError(f"the C loop runs the generated plant or a sim.ParametricPlant, "
                         f"not {getattr(plant, 'name', type(plant).__name__)}")
    driven = opt.actuators == "p16"
    if plant is not None and plant.driven != driven:
        raise ValueError(f"the parametric plant is for {'P16' if plant.driven else 'ideal'} "
                         f"legs, the run for {opt.actuators}")
    lib = load(library_path(backend.generated))
    if params_sha256(lib) != params.sha256:
        raise ProvenanceError(f"libstewart_sim was generated from parameters sha256 "
                              f"{params_sha256(lib)[:12]}, not {params.sha256[:12]}: rebuild it")
    n = reference.t.size
    cfg = _config(n, params, backend, opt, feedforward, plant, faults)
    inputs, _keep = _inputs(reference, noise, force_noise, plant, faults)
    outputs, a = _outputs(n, driven)
    wall = _call(lib, cfg, inputs, outputs)
    rows = outputs.samples
    ref = reference if rows == n else _head(reference, rows)
    name = plant.name if plant is not None else (
        "generated model, P16 legs" if driven else "generated model")
    result = SimResult(ref, opt, ref.t, a["xi"][:rows], a["xi_hat"][:rows], a["y"][:rows],
                       a["F"][:rows], wall, backend.name + ", C controller, C loop",
                       loop_constants(backend.constants, opt.paper)[0].name, None,
                       a["status"][:rows], name, tuple(getattr(faults, "specs", ())),
                       plant.params_sha256 if plant is not None else backend.params_sha256,
                       None if a["duty"] is None else a["duty"][:rows],
                       a["conditions"][:rows])
    if outputs.stop == STOP_LEG_LIMIT:
        k, i = outputs.stop_sample, outputs.stop_leg
        raise SimulationError(
            f"leg {i + 1} is {outputs.stop_length:.5f} m long at t = {reference.t[k]:.2f} s, "
            f"outside its limits [{cfg.leg_min}, {cfg.leg_max}] m: the run stops",
            result if rows > 0 else None)
    if outputs.stop == STOP_NONFINITE:
        raise SimulationError(f"the plant state became non-finite at "
                              f"t = {reference.t[outputs.stop_sample]:.2f} s", result)
    return result
