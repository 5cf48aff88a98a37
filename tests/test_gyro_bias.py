"""Gyro bias estimation (issue 20, item 1) on an independent plant: the
parametric plant with a platform 20 % heavier than the controller's model,
the C controller in the loop, seed 0. A constant bias of 0.05 rad/s on each
body rate (and on all three at once) must leave the tracking at e_t <= 0.01
at the end and the bias estimate within 10 % from 20 s on; a 0.02 rad/s step
of the bias mid-run is re-learnt within 10 s. Before the bias states the
"step" scenario ended at e_t 0.03-0.11 (psi off by 0.1 rad with wz biased)."""
from __future__ import annotations

import numpy as np
import pytest

import modelgen.plant as mp
from runtime_py.sim import scenarios
from runtime_py.contracts import WARN_GATED
from runtime_py.sim.faults import schedule
from runtime_py.sim.plants import ParametricPlant
from runtime_py.sim.backends import CompiledBackend
from runtime_py.sim.loop import simulate
from runtime_py.sim.options import SimOptions

AXES = {"wx": 0, "wy": 1, "wz": 2}
BIAS = 0.05            # rad/s, the top of a MEMS gyro's range
STEP = 0.02            # rad/s, the bias step mid-run


def _mismatched_plant(compiled, params, ref):
    """The parametric plant with a platform 20 % heavier than the controller's model
    (the disturbance estimate takes it up; joint errors are issue 20's calibration row)."""
    theta = mp.plant_parameters(params)
    theta[mp.index("platform.mass")] *= 1.2
    return ParametricPlant(compiled, theta, ref.xi0, "platform 20 % heavier")


def _run(compiled, params, scenario, specs, controller="c"):
    """(result, b_hat (N, 3)) of the loop with these fault specs."""
    ref = scenarios.load(scenario, params.sample_time, params=params)
    b_hat = np.full((ref.t.size, 3), np.nan)

    def probe(k, ctrl):
        b_hat[k] = ctrl.gyro_bias()
    res = simulate(ref, params, CompiledBackend(compiled), SimOptions(controller=controller),
                   plant=_mismatched_plant(compiled, params, ref),
                   faults=schedule(specs, ref.t.size, params.sample_time), probe=probe)
    return res, b_hat


def _e_t_final(res):
    ref = np.concatenate([res.q_des, res.qd_des], axis=1)
    return float(np.linalg.norm(res.xi[-1] - ref[-1]))


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["step", "dancing"])
@pytest.mark.parametrize("axes", ["wx", "wy", "wz", "wx,wy,wz"])
def test_a_constant_gyro_bias_is_estimated_and_the_loop_tracks(compiled, params, scenario, axes):
    channels = axes.split(",")
    specs = [f"imu-bias,channel={ch},value={BIAS},d=100" for ch in channels]
    res, b_hat = _run(compiled, params, scenario, specs)
    truth = np.zeros(3)
    truth[[AXES[ch] for ch in channels]] = BIAS
    e_t = _e_t_final(res)
    late = res.t >= min(20.0, res.t[-1])          # "dancing" lasts 20 s: its last sample
    err = np.abs(b_hat[late] - truth).max()
    print(f"{scenario} {axes}: e_t final {e_t:.5f}, bias error from 20 s on {err:.2e} rad/s")
    assert np.all(res.status[res.t > 1.0] == 0)
    assert e_t <= 0.01
    assert err <= 0.1 * BIAS


@pytest.mark.slow
@pytest.mark.parametrize("axis", ["wx", "wz"])
def test_a_bias_step_mid_run_is_relearnt_within_10_s(compiled, params, axis):
    specs = [f"imu-bias,channel={axis},value={BIAS},d=100",
             f"imu-bias,channel={axis},value={STEP},t=30,d=100"]
    res, b_hat = _run(compiled, params, "step", specs)
    i = AXES[axis]
    before = (res.t >= 20.0) & (res.t < 30.0)
    after = res.t >= 40.0
    err_before = np.abs(b_hat[before, i] - BIAS).max()
    err_after = np.abs(b_hat[after, i] - (BIAS + STEP)).max()
    # re-learnt: from when on the estimate stays within 10 % of the new bias;
    # and when it has first moved half the step (the filter's time constant)
    outside = np.flatnonzero(np.abs(b_hat[:, i] - (BIAS + STEP)) > 0.1 * (BIAS + STEP))
    relearnt = res.t[outside[-1] + 1] - 30.0
    half = res.t[np.flatnonzero((res.t >= 30.0) & (b_hat[:, i] >= BIAS + STEP / 2))[0]] - 30.0
    print(f"step {axis}: bias error 20-30 s {err_before:.2e}, from 40 s {err_after:.2e} rad/s, "
          f"half the step learnt {half:.2f} s after it, within 10 % for good {relearnt:.2f} s "
          f"after it, e_t final {_e_t_final(res):.5f}")
    assert err_before <= 0.1 * BIAS
    assert 0.0 < relearnt <= 10.0 and err_after <= 0.1 * (BIAS + STEP)
    assert _e_t_final(res) <= 0.01


@pytest.mark.slow
def test_both_runtimes_estimate_the_same_bias(compiled, params):
    """Python and C controllers on the same run: the bias estimates and the
    statuses agree every sample (parity), and the estimate moved."""
    specs = [f"imu-bias,channel=wy,value={BIAS},d=100"]
    ref = scenarios.load("dancing", params.sample_time, params=params)
    n = 600
    ref = scenarios.Reference(ref.name, ref.t[:n], ref.q_des[:n], ref.qd_des[:n],
                              ref.qdd_des[:n], ref.xi0)
    out = {}
    for controller in ("c", "python"):
        b_hat = np.zeros((n, 3))

        def probe(k, ctrl):
            b_hat[k] = ctrl.gyro_bias()
        res = simulate(ref, params, CompiledBackend(compiled), SimOptions(controller=controller),
                       plant=_mismatched_plant(compiled, params, ref),
                       faults=schedule(specs, n, params.sample_time), probe=probe)
        out[controller] = res, b_hat
    (rc, bc), (rp, bp) = out["c"], out["python"]
    assert np.abs(bc - bp).max() <= 1e-9
    assert np.array_equal(rc.status, rp.status)
    assert np.abs(rc.F - rp.F).max() <= 1e-9
    assert abs(bc[-1, 1] - BIAS) <= 0.1 * BIAS


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["c", "python"])
def test_a_bias_jump_beyond_the_gate_is_relearnt(compiled, params, controller):
    """A 0.5 rad/s jump of the wz bias (beyond the 20-sigma gate of a converged
    bias estimate): the channel is gated, its bias restarts after the
    re-initialization time and is re-learnt; without the restart the channel
    stays gated to the end (WARN_GATED for good, psi drifting)."""
    specs = ["imu-bias,channel=wz,value=0.5,t=10,d=100"]
    ref = scenarios.load("dancing", params.sample_time, params=params)
    b_hat = np.zeros((ref.t.size, 3))

    def probe(k, ctrl):
        b_hat[k] = ctrl.gyro_bias()
    res = simulate(ref, params, CompiledBackend(compiled), SimOptions(controller=controller),
                   plant=_mismatched_plant(compiled, params, ref),
                   faults=schedule(specs, ref.t.size, params.sample_time), probe=probe)
    late = res.t >= 13.0
    print(f"{controller}: bias error from 13 s on {np.abs(b_hat[late, 2] - 0.5).max():.2e} rad/s, "
          f"gated samples after 13 s: {np.count_nonzero(res.status[late] == WARN_GATED)}")
    assert np.any(res.status[(res.t >= 10.0) & (res.t < 11.0)] == WARN_GATED)   # it was gated
    assert np.abs(b_hat[late, 2] - 0.5).max() <= 0.05
    assert np.all(res.status[late] == 0)
    assert _e_t_final(res) <= 0.01
