"""runtime_py: closed-loop simulation of the paper's estimation and control loop
(EKF + feedback-linearizing LQR) on the compiled generated functions of
``generated/``: scenarios, metrics, time series and plots.

The names below load on first use (PEP 562), so that ``python -m runtime_py``
starts without the simulation's imports (and a Ctrl-C while it loads is the
command line's to report).
"""
from __future__ import annotations

import importlib

#: every public name, and the module that defines it
_EXPORTS = {
    "Reference": "runtime_py.sim.scenarios", "TrajectoryError": "runtime_py.sim.scenarios",
    "dancing": "runtime_py.sim.scenarios", "from_csv": "runtime_py.sim.scenarios",
    "step": "runtime_py.sim.scenarios",
    "CasadiBackend": "runtime_py.sim.backends", "CompiledBackend": "runtime_py.sim.backends",
    "simulate": "runtime_py.sim.loop",
    "SimOptions": "runtime_py.sim.options", "SimResult": "runtime_py.sim.options",
    "SimulationError": "runtime_py.sim.options",
}
__all__ = list(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'runtime_py' has no attribute {name!r}")
