"""Weak or strong legs (issue 20, item 4): the leg-effectiveness states e.

The plant is the generated plant with ``force-loss`` (leg i delivers value
times the force commanded; with P16 legs its duty's effect is scaled), which
knows nothing of the estimator; seed 0. Before the e states a leg at 0.9x /
1.2x its force left the workspace at 32.0 / 21.3 s on "step": the
disturbance d, a slow random walk of generalized acceleration, cannot follow
an error proportional to the force, which jumps at every reference step. The
law now commands F_des / (1 + e_hat), so the compensation scales with the
force at once; a leg below half its force is declared (status 16). With a
drive stage (P16 legs) e is not estimated (it stays 0): the drive's
unmodelled dynamics, which the fast d takes up, were read as effectiveness
(fault-free "dancing" 0.0024 -> 0.011); those runs keep their behaviour."""
from __future__ import annotations

import numpy as np
import pytest

from runtime_py import controller as pyctl
from runtime_py import scenarios
from runtime_py.faults import schedule
from runtime_py.output import errors
from runtime_py.sim import CompiledBackend, SimOptions, simulate
from runtime_py.study import run

WEAK = 1 << pyctl.ERR_LEG_WEAK
#: the issue's figure for any one leg at 0.7..1.3x its force
E_T_BOUND = 0.02


def _loop(compiled, params, scenario, specs, actuators="ideal", loop="c", probe=None):
    ref = scenarios.load(scenario, params.sample_time, params=params)
    faults = schedule(specs, ref.t.size, params.sample_time) if specs else None
    opts = SimOptions(seed=0, controller="c", loop=loop, actuators=actuators)
    if probe is None:
        return run(ref, params, CompiledBackend(compiled), opts, faults=faults)
    return simulate(ref, params, CompiledBackend(compiled), opts, faults=faults, probe=probe)


# the sweep's corners on two legs (the full sweep: `runtime_py study lab`)
@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["step", "dancing"])
@pytest.mark.parametrize("leg,gain", [(1, 0.7), (4, 1.3), (4, 0.7), (1, 1.3)])
def test_one_leg_at_0_7_or_1_3x_its_force_is_tracked(compiled, params, scenario, leg, gain):
    r = _loop(compiled, params, scenario, [f"force-loss,leg={leg},value={gain}"])
    assert r.stopped is None, r.stopped
    res = r.result
    e_t = float(errors(res)[0][-1])
    print(f"{scenario} leg {leg} at {gain}x: e_t final {e_t:.4f}")
    assert e_t <= E_T_BOUND
    # never declared: 0.7x is well above half its force
    assert not np.any(res.conditions.astype(np.int64) & WEAK)


@pytest.mark.parametrize("actuators", ["ideal", "p16"])
@pytest.mark.parametrize("scenario", ["step", "dancing"])
def test_fault_free_runs_never_declare_a_weak_leg(compiled, params, scenario, actuators):
    r = _loop(compiled, params, scenario, [], actuators)
    assert r.stopped is None, r.stopped
    assert not np.any(r.result.conditions.astype(np.int64) & WEAK)


#: a leg that changes mid-run: e's covariance has shrunk by then (e walks
#: slowly), and with its correlations kept d and e shared the loss in wild
#: opposite swings (leg 4 at 0.7x from 0.5 s on "dancing" left the workspace
#: at 1.50 s, declared weak on the way); the update's NIS restarts e's
#: covariance and the change is re-learnt
@pytest.mark.parametrize("leg,gain", [(4, 0.7), (1, 1.3)])
def test_a_leg_that_changes_mid_run_is_relearnt(compiled, params, leg, gain):
    t0 = 0.5
    ref = scenarios.load("dancing", params.sample_time, params=params)
    e_hat = np.full((ref.t.size, 6), np.nan)

    def probe(k, ctrl):
        e_hat[k] = ctrl.leg_effectiveness()
    res = _loop(compiled, params, "dancing", [f"force-loss,leg={leg},value={gain},t={t0}"],
                loop="python", probe=probe)
    e_t = float(errors(res)[0][-1])
    factor = 1.0 + e_hat[-1, leg - 1]
    others = 1.0 + np.delete(e_hat[-1], leg - 1).mean()
    print(f"leg {leg} at {gain}x from {t0} s: e_t final {e_t:.4f}, 1 + e_hat {factor:.3f}, "
          f"the others' mean {others:.3f}")
    assert e_t <= E_T_BOUND
    assert not np.any(res.conditions.astype(np.int64) & WEAK)   # 0.7x is not weak
    assert abs(factor / others - gain) <= 0.1 * gain                # re-learnt


#: a leg at 0.3x from 5 s is declared within this (s; measured 0.11 s, and the
#: leg leaves its limits 2.9 s after the fault: the supervisor faults first)
DECLARE_WITHIN_S = 0.2


def test_a_leg_at_0_3x_its_force_is_declared(compiled, params):
    t0 = 5.0
    r = _loop(compiled, params, "step", [f"force-loss,leg=4,value=0.3,t={t0}"])
    res = r.result
    weak = (res.conditions.astype(np.int64) & WEAK) != 0
    assert not weak[res.t < t0].any()
    first = np.flatnonzero(weak)
    assert first.size, "never declared"
    delay = res.t[first[0]] - t0
    print(f"declared {delay:.2f} s after the fault")
    assert delay <= DECLARE_WITHIN_S
    # the status shows it (nothing more severe happened): the supervisor faults
    assert res.status[first[0]] == pyctl.ERR_LEG_WEAK
    # and it stands: e restarts while the forces are constant (the readings
    # no longer tell e), and the declaration holds while e is re-learnt
    # (before the hold, 50 ms of status 0 after each restart, about every 1.5 s)
    late = res.t >= t0 + DECLARE_WITHIN_S
    gaps = np.flatnonzero(late & ~weak)
    assert not gaps.size, f"status 0 again at {res.t[gaps[0]]:.2f} s"


#: the effectiveness estimate is within 10 % of the true factor from this time on
#: (s; measured 10.96 s for leg 4 at 0.7x, after the first reference step at
#: 10 s: e is learnt when the forces change; 0.16 s for leg 2 at 1.3x)
CONVERGED_BY_S = 12.0


@pytest.mark.slow
@pytest.mark.parametrize("leg,gain", [(4, 0.7), (2, 1.3)])
def test_the_effectiveness_estimate_converges(compiled, params, leg, gain):
    ref = scenarios.load("step", params.sample_time, params=params)
    e_hat = np.full((ref.t.size, 6), np.nan)

    def probe(k, ctrl):
        e_hat[k] = ctrl.leg_effectiveness()
    res = _loop(compiled, params, "step", [f"force-loss,leg={leg},value={gain}"], loop="python",
                probe=probe)
    factor = 1.0 + e_hat[:, leg - 1]
    outside = np.flatnonzero(np.abs(factor - gain) > 0.1 * gain)
    settled = res.t[outside[-1] + 1] if outside.size else 0.0
    late = res.t >= CONVERGED_BY_S
    others = np.delete(e_hat[late], leg - 1, axis=1)
    # relative to the good legs' mean: what the platform's weight cannot hide
    # (all legs alike is the same acceleration as a d along the weight, so the
    # common mode is shared with d: measured up to 0.07 on the good legs)
    relative = factor[late] / (1.0 + others.mean(axis=1))
    print(f"leg {leg} at {gain}x: within 10 % from {settled:.2f} s on; final 1 + e_hat "
          f"{factor[-1]:.3f}; the other legs' |e_hat| <= {np.abs(others).max():.3f}; "
          f"relative {relative.min():.3f}..{relative.max():.3f}")
    assert settled <= CONVERGED_BY_S
    assert np.all(np.abs(relative - gain) <= 0.1 * gain)
    assert np.abs(others).max() <= 0.25


def test_python_and_c_agree_with_a_weak_leg(compiled, params, host_build):
    """A closed loop with leg 4 at 0.4x from 1 s (C controller, generated plant),
    its measurements replayed through both runtimes: the same status and
    conditions every sample (the declaration included), forces and e_hat
    within 1e-9."""
    from conftest import assert_runtimes_agree, step_both_runtimes
    from runtime_py.c_controller import CController

    ref = scenarios.load("step", params.sample_time, params=params)
    n = int(round(12.0 / params.sample_time))          # a reference step at 10 s
    r = _loop(compiled, params, "step", ["force-loss,leg=4,value=0.4,t=1"])
    res = r.result
    n = min(n, res.t.size)
    py = pyctl.PythonController(CompiledBackend(compiled))
    c = CController("default", host_build / "libstewart_controller.so")
    st, cond, F, E = step_both_runtimes(py, c, ref, res.y[:n],
                                        read=lambda ctrl: ctrl.leg_effectiveness())
    assert_runtimes_agree(st, cond, F, E)
    assert np.any(cond[1] & WEAK)                      # the weak leg was declared
    # the replayed C controller is the loop's own: the same forces
    np.testing.assert_array_equal(F[1], res.F[:n])
