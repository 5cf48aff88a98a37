"""The closed loop in one C call: ``libstewart_sim`` (``runtime_c/src/sim/``) through ctypes.

:func:`run` is the run of ``sim.simulate`` with ``SimOptions(loop="c")``: the
same plant (the generated one, or a ``plants.ParametricPlant``), the same
pre-drawn sensor and force noise, the same faults (a ``faults.FaultSchedule``)
and the C controller, the whole run inside C. It gives the run's records as
arrays (:class:`CLoopRun`); ``sim.simulate`` makes them the ``SimResult`` the
Python loop gives with ``controller="c"``.

The library is loaded inside the process that calls (a ctypes handle cannot
be pickled): a worker of a Monte Carlo study calls :func:`run` (or
``simulate``) itself, and the first call in each process builds (if needed)
and loads the library of its generated folder.
"""
from __future__ import annotations

import ctypes
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from runtime_py.native.c_build import build
from runtime_py.native.c_controller import DRIVE_STAGES, MODES
from runtime_py.native.compiled import ProvenanceError
from runtime_py.sim.faults import FaultSchedule

#: the stewart_sim_fault_kind of each fault name of runtime_py.sim.faults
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
    if faults is None:
        return None, False
    if not isinstance(faults, FaultSchedule):
        raise ValueError("the C loop takes faults as a runtime_py.sim.faults.FaultSchedule, "
                         f"not {type(faults).__name__}")
    for f in faults.faults:
        if f.name not in FAULT_KINDS:
            raise ValueError(f"the C loop has no {f.name} fault ({f.spec!r}): "
                             "run it with --loop python")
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


@dataclass
class CLoopRun:
    """What one ``stewart_sim_run`` recorded. ``records``: the arrays by
    ``SimResult``'s names, one row per sample of the reference (N): ``xi``,
    ``xi_hat``, ``y`` (N, 12), ``F`` (N, 6) N, ``duty`` (N, 6) (None on ideal
    legs), ``status`` (N,) int32, ``conditions`` (N,) uint32, of which the
    first ``samples`` rows were run. ``stop``: 0, or why the run stopped early
    (STOP_LEG_LIMIT, STOP_NONFINITE) at the sample ``stop_sample``; at a leg
    limit, the leg ``stop_leg`` (0-based), its length ``stop_length`` (m) and
    the limits ``leg_limits`` (min, max) m it left. ``wall_s``: the call's
    wall time (s)."""

    records: dict
    samples: int
    stop: int
    stop_sample: int
    stop_leg: int
    stop_length: float
    leg_limits: tuple[float, float]
    wall_s: float


def run(reference, params, backend, opt, noise: np.ndarray, force_noise: np.ndarray | None,
        feedforward: bool, plant=None, faults=None) -> CLoopRun:
    """The run of ``sim.simulate`` with ``opt.loop == "c"`` (already validated,
    ``plant`` None or a ``plants.ParametricPlant`` for the run's legs;
    ``reference`` the law's, ``noise`` (N, 12) and ``force_noise`` (N, 6) or
    None drawn as the Python loop draws them), in one C call: its records.
    ProvenanceError if the library was generated from other parameters."""
    driven = opt.actuators == "p16"
    lib = load(library_path(backend.generated))
    if params_sha256(lib) != params.sha256:
        raise ProvenanceError(f"libstewart_sim was generated from parameters sha256 "
                              f"{params_sha256(lib)[:12]}, not {params.sha256[:12]}: rebuild it")
    n = reference.t.size
    cfg = _config(n, params, backend, opt, feedforward, plant, faults)
    inputs, _keep = _inputs(reference, noise, force_noise, plant, faults)
    outputs, records = _outputs(n, driven)
    wall = _call(lib, cfg, inputs, outputs)
    return CLoopRun(records, outputs.samples, outputs.stop, outputs.stop_sample, outputs.stop_leg,
                    outputs.stop_length, (cfg.leg_min, cfg.leg_max), wall)
