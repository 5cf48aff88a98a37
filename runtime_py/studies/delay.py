"""The delay at which the simulated loop breaks: the check of the predicted delay margin.

The plant gets every force ``d`` samples late (the ``force-delay`` fault: the
controller is not told, as with an actuator's or a bus's lag) on the nonlinear
generated plant, with the sensors' noise. A run *breaks* when it stops (a leg
leaves its limits, forward kinematics fails) or when its RMS tracking error
e_t is more than ``BREAK_FACTOR`` times the run's without the delay: an
oscillation that grows until the legs' limits or the forces' saturation bound
it. The breaking delay is found by a scan of whole samples and a bisection of
the fraction between the last whole sample that holds and the first that
breaks (fractions by the fault's blend of two samples' forces).
"""
from __future__ import annotations

import math

import numpy as np

from runtime_py.report.metrics import errors
from runtime_py.sim.backends import CompiledBackend
from runtime_py.sim.faults import FaultSchedule, parse_fault
from runtime_py.sim.loop import simulate
from runtime_py.sim.options import SimOptions, SimulationError

#: a run breaks when its RMS e_t exceeds this many times the undelayed run's
BREAK_FACTOR = 10.0


def _rms_tracking_error(result) -> float:
    return float(np.sqrt(np.mean(errors(result)[0] ** 2)))


def run_with_force_delay(params, compiled, reference, samples: float, seed: int = 0,
                         controller: str = "c"):
    """(result, stopped): the run of ``reference`` with every force ``samples``
    samples late (0: none); ``stopped`` the stop's message or None."""

    dt = params.sample_time
    faults = None
    if samples > 0:
        faults = FaultSchedule([parse_fault(f"force-delay,value={samples!r}", dt)],
                               reference.t.size, dt)
    opts = SimOptions(seed=seed, controller=controller)
    try:
        return simulate(reference, params, CompiledBackend(compiled), opts, faults=faults), None
    except SimulationError as exc:
        return exc.result, str(exc)


def breaks(params, compiled, reference, samples: float, baseline_rms: float, seed: int = 0,
           controller: str = "c") -> bool:
    """Whether the run with that force delay breaks (the module docstring)."""
    result, stopped = run_with_force_delay(params, compiled, reference, samples, seed, controller)
    if stopped is not None or result is None:
        return True
    rms = _rms_tracking_error(result)
    return not math.isfinite(rms) or rms > BREAK_FACTOR * baseline_rms


def simulated_breaking_delay(params, compiled, reference, max_samples: int = 30,
                             tol: float = 0.05, seed: int = 0, controller: str = "c") -> float:
    """The smallest force delay (s) at which the run of ``reference`` breaks, to
    ``tol`` samples; inf if it holds at ``max_samples``; 0 if it breaks with none."""
    result, stopped = run_with_force_delay(params, compiled, reference, 0.0, seed, controller)
    if stopped is not None:
        return 0.0
    baseline = _rms_tracking_error(result)
    lo = 0.0
    for d in range(1, max_samples + 1):
        if breaks(params, compiled, reference, float(d), baseline, seed, controller):
            hi = float(d)
            break
        lo = float(d)
    else:
        return math.inf
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if breaks(params, compiled, reference, mid, baseline, seed, controller):
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi) * params.sample_time
