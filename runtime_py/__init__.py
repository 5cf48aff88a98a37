"""runtime_py: closed-loop simulation of the paper's estimation and control loop
(EKF + feedback-linearizing LQR) on the compiled generated functions of
``generated/``: scenarios, metrics, time series and plots.
"""
from runtime_py.sim.scenarios import Reference, TrajectoryError, dancing, from_csv, step
from runtime_py.sim.backends import CasadiBackend, CompiledBackend
from runtime_py.sim.loop import simulate
from runtime_py.sim.options import SimOptions, SimResult, SimulationError

__all__ = ["Reference", "TrajectoryError", "dancing", "from_csv", "step", "CasadiBackend",
           "CompiledBackend", "SimOptions", "SimResult", "SimulationError", "simulate"]
