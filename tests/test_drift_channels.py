"""Drifting channels (issue 20, section 3): a slowly growing offset on an
encoder or an Euler angle stays inside the innovation gate, so gating never
catches it; the drift test (runtime_py/reference/channel_health.py: a CUSUM per pose
channel on its parity residual) isolates it like a stuck channel and the loop
runs on the rest; the same in the C and the Python runtimes; fault-free runs
and plants the estimator absorbs never isolate. The plant is the generated
plant (or the parametric plant of another parameter set) with the drift
written into its readings by runtime_py.sim.faults, independent of the detector.

Figures that set DRIFT_K = 1.5 and DRIFT_H = 40 (clip 3). At k = 0.5, H = 25
(Python loop, seed 0 unless said, the largest parity sum over the nine pose
channels and the run): fault-free, seeds 0-3, "step" and "dancing", ideal and
P16 legs: 6.8-13.5; the plants test_fault_tolerance absorbs (platform mass
+50 % / -30 %, leg bottom mass +30 % / -30 %) and the combined mismatch
(mass +30 %, COM 1 cm, inertia x1.5, leg masses +20 %, a base joint 1 mm
off): 6.7-11.0 (the innovations at the prediction themselves reach sums of
470 there: why the test works on parity residuals). But five times the
sensor noise (test_fault_tolerance) tripped k = 0.5 again and again (e_t
0.023): z then has a std of 5, clipped 2.4, and the sums' false-alarm run
length is about exp(2 k H / 2.4^2); k = 1.5, H = 40 make it exp(20) samples,
and N(0, 1) never gets there. Detection (C loop, seed 0): 1 mm/s on encoder
2 from t = 10 s ("step") isolated after about 3 s, e_t final within 0.02
(without the test the run leaves the leg limits at 34.0 s); a 3 mm offset on
encoder 2 from the start: isolated within 1 s, e_t final <= 0.008 (0.021 in
issue 20's table).
"""
from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_runtimes_agree, faulted_readings, step_both_runtimes

from runtime_py.reference import channel_health as ch
from runtime_py.reference import controller as pyctl
from runtime_py.native.c_controller import CController
from runtime_py.sim.faults import parse_fault, schedule
from runtime_py.report.metrics import errors
from runtime_py.sim.scenarios import Reference, dancing, step
from runtime_py.sim.plants import ParametricPlant
from runtime_py.sim.backends import CompiledBackend
from runtime_py.sim.loop import simulate
from runtime_py.sim.options import SimOptions

REPO = Path(__file__).resolve().parents[1]

ISOLATED, UNOBSERVABLE = 1 << pyctl.WARN_CHANNEL_ISOLATED, 1 << pyctl.WARN_UNOBSERVABLE
DT = 0.01


def _run(params, compiled, scenario, specs, actuators="ideal", seed=0, plant=None):
    ref = {"step": step, "dancing": dancing}[scenario]()
    faults = schedule(specs, ref.t.size, params.sample_time) if specs else None
    opt = SimOptions(seed=seed, loop="c", controller="c", actuators=actuators)
    return simulate(ref, params, CompiledBackend(compiled), opt, faults=faults,
                    plant=plant(ref) if plant else None)


def _leg_margin(res, compiled) -> float:
    """The smallest distance (m) of a true leg length to its limits over the run."""
    f = compiled.functions["leg_lengths"]
    c = compiled.constants
    worst = math.inf
    for q in res.xi[::5, :6]:
        f.in_buf[0][:] = q
        f.call()
        s = f.out_buf[0]
        worst = min(worst, float(np.min(s - c["STEWART_MIN_LEG_LENGTH"])),
                    float(np.min(c["STEWART_MAX_LEG_LENGTH"] - s)))
    return worst


# ---- the fault --------------------------------------------------------------------

def test_the_drift_fault_adds_rate_times_the_time_since_its_start():
    f = parse_fault("drift,channel=s3,rate=0.002,t=1", DT)
    assert (f.channels, f.value, f.duration) == ((2,), 0.002, None)
    sched = schedule(["drift,channel=phi,rate=-0.01,t=0.5,d=1"], 300, DT)
    y0 = np.linspace(0.3, 0.5, 12)
    got = []
    for k in range(300):
        y = y0.copy()
        sched.sensors(k, y, y0)
        got.append(y[6] - y0[6])
        assert np.array_equal(np.delete(y, 6), np.delete(y0, 6))
    got = np.array(got)
    k = np.arange(300)
    expected = np.where((k >= 50) & (k < 150), -0.01 * (k - 50) * DT, 0.0)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-15)


@pytest.mark.parametrize("spec,message", [
    ("drift,channel=s2", "drift needs rate="),
    ("drift,rate=0.001", "drift needs channel="),
    ("drift,channel=s2,rate=fast", "rate=fast is not a finite number"),
    ("drift,channel=s9,rate=0.001", "unknown channel 's9'"),
    ("drift,channel=s2,rate=0.001,value=2", "drift takes no value"),
    ("imu-bias,channel=s2,value=0.001,rate=2", "imu-bias takes no rate"),
])
def test_bad_drift_specs_are_refused(spec, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        parse_fault(spec, DT)


@pytest.mark.slow
def test_the_cli_names_a_bad_drift_and_lists_it_in_its_help():
    py = [sys.executable, "-m", "runtime_py", "sim", "step"]
    out = subprocess.run(py + ["--fault", "drift,channel=s2", "--no-plots"], cwd=REPO,
                         capture_output=True, text=True)
    assert out.returncode == 2
    assert "drift needs rate=" in out.stderr and "Traceback" not in out.stderr
    help_text = subprocess.run(py + ["--help"], cwd=REPO, capture_output=True, text=True).stdout
    assert "drift (channel, rate)" in " ".join(help_text.split())


@pytest.mark.slow
def test_the_c_loop_writes_the_drift_as_the_python_loop(params, compiled, host_build):
    ref = step()
    ref = Reference(ref.name, ref.t[:400], ref.q_des[:400], ref.qd_des[:400],
                    ref.qdd_des[:400], ref.xi0)
    runs = []
    for loop in ("python", "c"):
        faults = schedule(["drift,channel=s4,rate=0.001,t=1"], 400, params.sample_time)
        runs.append(simulate(ref, params, CompiledBackend(compiled),
                             SimOptions(seed=2, loop=loop, controller="c"), faults=faults))
    np.testing.assert_array_equal(runs[0].y, runs[1].y)
    np.testing.assert_array_equal(runs[0].status, runs[1].status)


# ---- the test's parts, against independent computations ---------------------------

def _pose_rows(compiled):
    py = pyctl.PythonController(CompiledBackend(compiled))
    J = py.leg_jacobian(py.home)
    return np.vstack([J, np.eye(6)[3:]]), py.r


def test_parity_residuals_drop_a_pose_error_and_keep_a_channel_offset(compiled):
    """Against the projection written out (numpy least squares): a pure pose
    error H dq leaves no residual; an offset on one channel leaves
    (I - H (H^T W H)^-1 H^T W) e_i delta, each over its std."""
    H, r = _pose_rows(compiled)
    kept = np.ones(9, dtype=bool)
    rng = np.random.default_rng(5)
    dq = rng.standard_normal(6) * 1e-3
    nu = np.zeros(12)
    nu[:9] = H @ dq
    z = ch.parity_residuals(nu, H, r, kept)
    assert np.all(np.abs(z[:9]) < 1e-6) and np.all(np.isnan(z[9:]))
    W = np.diag(1 / r[:9])
    proj = np.eye(9) - H @ np.linalg.lstsq(H.T @ W @ H, H.T @ W, rcond=None)[0]
    cov = proj @ np.diag(r[:9])                      # the residual's covariance
    for i, delta in ((1, 1e-3), (4, -2e-3), (6, 0.02)):
        nu = np.zeros(12)
        nu[i] = delta
        z = ch.parity_residuals(nu, H, r, kept)
        want = proj[:, i] * delta / np.sqrt(np.diag(cov))
        np.testing.assert_allclose(z[:9], want, rtol=1e-6, atol=1e-9)
        assert np.argmax(np.abs(z[:9])) == i             # its own residual is the largest
    # a channel out of the fit has no residual unless watched: then against
    # the pose the others fix, over sqrt(r_i + h_i Lambda_rest^-1 h_i^T)
    kept[2] = False
    nu = np.zeros(12)
    nu[2] = 1e-3
    assert np.isnan(ch.parity_residuals(nu, H, r, kept)[2])
    watched = np.zeros(9, dtype=bool)
    watched[2] = True
    lam_rest = H[kept].T @ np.diag(1 / r[:9][kept]) @ H[kept]
    want = 1e-3 / math.sqrt(r[2] + H[2] @ np.linalg.solve(lam_rest, H[2]))
    assert ch.parity_residuals(nu, H, r, kept, watched)[2] == pytest.approx(want, rel=1e-9)
    assert np.all(np.isnan(ch.parity_residuals(nu, H, r, np.zeros(9, dtype=bool))))


def _feed(test, z, n):
    """n cycles of the same parity residuals z (12,), every channel accepted
    (or watched, if isolated); the isolated channel per cycle (-1: none)."""
    return [test.update(z, ~test.drifting, test.drifting.copy()) for _ in range(n)]


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_the_cusum_isolates_on_the_sample_a_constant_offset_predicts(sign):
    """z = k + 0.7 on channel 2: the sum grows by 0.7 per cycle and first
    exceeds H after floor(H / 0.7) + 1 cycles; either sign; a z below k never."""
    test = ch.DriftTest()
    z = np.zeros(12)
    z[2] = sign * (ch.DRIFT_K + 0.7)
    n = int(ch.DRIFT_H // 0.7) + 1
    got = _feed(test, z, n + 5)
    assert got.index(2) == n - 1 and got.count(2) == 1
    assert test.drifting[2] and test.isolations[2] == 1 and test.isolations.sum() == 1
    quiet = ch.DriftTest()
    z[2] = sign * (ch.DRIFT_K - 0.01)
    assert _feed(quiet, z, 5000).count(-1) == 5000
    # a spike inside the gate adds at most DRIFT_CLIP - k
    spiky = ch.DriftTest()
    z[2] = 1e3
    _feed(spiky, z, 1)
    assert spiky.parity[0, 2] == ch.DRIFT_CLIP - ch.DRIFT_K
    # the rates are not tested, the paper's mode tests nothing
    z = np.zeros(12)
    z[10] = 3.0
    assert set(_feed(ch.DriftTest(), z, 200)) == {-1}
    z[1] = 3.0
    assert set(_feed(ch.DriftTest(enabled=False), z, 200)) == {-1}


def test_an_isolation_restarts_every_sum_and_readmission_waits_for_the_offset_to_go():
    test = ch.DriftTest()
    z = np.zeros(12)
    z[0], z[3] = 3.0, 2.5                  # leg 1 drifts; leg 4 shares its residual
    got = _feed(test, z, 40)
    first = got.index(0)
    assert test.parity[:, :9].max() < 2.0 * (40 - first)          # restarted at the isolation
    assert 3 not in got[:first + 1]
    # isolated: a residual of 4 stds (outside the fit) keeps it out
    z = np.zeros(12)
    z[0] = 4.0
    assert set(_feed(test, z, 500)) == {-1} and test.drifting[0]
    assert test.readmit[0, 0] == ch.DRIFT_H                        # held at H
    # a reading that is not screened leaves its sums as they are
    test.update(np.zeros(12), np.ones(12, dtype=bool), np.zeros(12, dtype=bool))
    assert test.readmit[0, 0] == ch.DRIFT_H
    # the offset gone: its sums fall by k a cycle to H / 2, then READMIT_SAMPLES quiet cycles
    z[0] = 0.0
    for k in range(500):
        _feed(test, z, 1)
        if not test.drifting[0]:
            break
    down = int(math.ceil((ch.DRIFT_H / 2) / ch.DRIFT_K))
    assert k + 1 == down + ch.READMIT_SAMPLES - 1
    assert test.readmit[:, 0].max() == 0.0 and test.isolations[0] == 1


# ---- both runtimes ----------------------------------------------------------------

@pytest.mark.slow
def test_python_and_c_agree_with_two_legs_drifting_at_once(params, compiled, host_build):
    """Legs 3 and 6 drifting apart from 5 s (a case the test is not made
    for: one channel out for drift at a time): both runtimes isolate on the
    same samples, and at least one of the two."""
    ref = step()
    n = 1600
    ref = Reference(ref.name, ref.t[:n], ref.q_des[:n], ref.qd_des[:n], ref.qdd_des[:n], ref.xi0)
    y = faulted_readings(ref, params, compiled, ["drift,channel=s3,rate=0.002,t=5",
                                                 "drift,channel=s6,rate=-0.002,t=5"], seed=2)
    py = pyctl.PythonController(CompiledBackend(compiled))
    c = CController("default", host_build / "libstewart_controller.so")
    cond = np.zeros((2, n), dtype=np.int64)
    for k in range(n):
        for i, ctrl in enumerate((py, c)):
            ctrl.step(y[k], ref.q_des[k], ref.qd_des[k], ref.qdd_des[k])
            cond[i, k] = ctrl.conditions
    np.testing.assert_array_equal(cond[0], cond[1])
    np.testing.assert_array_equal(py.isolations(), c.isolations())
    assert py.drift.isolations[[2, 5]].sum() >= 1


@pytest.mark.slow
def test_python_and_c_agree_through_a_drift_and_its_end(params, compiled, host_build):
    """Encoder 2 drifting at 1 mm/s for 5 s, then healthy again; roll at
    -5 mrad/s later (the other side of the CUSUM): both runtimes isolate and re-admit on the same samples,
    the same status and conditions every sample, forces and estimates within 1e-9."""
    ref = step()
    n = 2600
    ref = Reference(ref.name, ref.t[:n], ref.q_des[:n], ref.qd_des[:n], ref.qdd_des[:n], ref.xi0)
    y = faulted_readings(ref, params, compiled, ["drift,channel=s2,rate=0.001,t=5,d=5",
                                                 "drift,channel=phi,rate=-0.005,t=14,d=8"], seed=1)
    py = pyctl.PythonController(CompiledBackend(compiled))
    c = CController("default", host_build / "libstewart_controller.so")
    st, cond, F, X = step_both_runtimes(py, c, ref, y)
    assert_runtimes_agree(st, cond, F, X)
    iso = (cond[1] & ISOLATED) != 0
    assert not iso[:500].any()
    first = int(np.flatnonzero(iso[500:])[0]) + 500
    assert first - 500 <= 350                                   # within 3.5 s (3.5 mm)
    back = int(np.flatnonzero(~iso[first:])[0]) + first
    assert 1000 + ch.READMIT_SAMPLES <= back <= 1300            # after the drift's end
    assert iso[1400:].any()                                     # the roll
    expected = np.zeros(12, dtype=np.int64)
    expected[1], expected[6] = 1, 1
    np.testing.assert_array_equal(py.drift.isolations, expected)
    np.testing.assert_array_equal(c.isolations(), expected)
    assert not np.any(cond[1] & UNOBSERVABLE)


# ---- the closed loop --------------------------------------------------------------

DRIFTS = [
    # (scenario, fault, actuators, t0, its end (None: the run's))
    ("step", "drift,channel=s2,rate=0.001,t=10", "ideal", 10.0, None),
    # leg 5's residual and the yaw's correlate 0.9: at k = 0.5 the first pick
    # was the yaw, the alarm came back and leg 5 went out 4.4 s after the
    # start; at k = 1.5 leg 5 at once, after 3.2 s
    ("dancing", "drift,channel=s5,rate=-0.001,t=5", "ideal", 5.0, None),
    # P16 legs run worse on five legs (the stuck leg's case too: 0.046 if it
    # stays stuck to the end): a drift that ends after 30 s, then re-admitted
    ("step", "drift,channel=s2,rate=0.001,t=10,d=30", "p16", 10.0, 40.0),
    ("step", "drift,channel=phi,rate=0.005,t=10", "ideal", 10.0, None),
]


@pytest.mark.slow
@pytest.mark.parametrize("scenario,spec,actuators,t0,t1", DRIFTS)
def test_a_drifting_channel_is_isolated_and_the_loop_runs_on_the_rest(scenario, spec, actuators,
                                                                     t0, t1, params, compiled,
                                                                     host_build):
    res = _run(params, compiled, scenario, (spec,), actuators)   # no stop: inside the limits
    k0 = int(round(t0 / DT))
    cond = res.conditions.astype(np.int64)
    assert not np.any(cond[:k0] & ISOLATED)
    first = k0 + int(np.flatnonzero(cond[k0:] & ISOLATED)[0])
    assert (first - k0) * DT <= 5.0
    k1 = res.status.size if t1 is None else int(round(t1 / DT))
    assert np.all(cond[first:k1] & ISOLATED)                     # out while it drifts
    assert np.all(res.status[first:k1] != 0)
    if t1 is not None:                                           # re-admitted after its end
        back = k1 + int(np.flatnonzero(~cond[k1:] & ISOLATED)[0])
        assert (back - k1) * DT <= 2.0 and not np.any(cond[back:] & ISOLATED)
    assert not np.any(cond & UNOBSERVABLE)
    assert errors(res)[0][-1] <= 0.02
    assert _leg_margin(res, compiled) > 0.0


def test_a_3mm_leg_offset_is_isolated_and_no_longer_costs_accuracy(params, compiled, host_build):
    """Issue 20's calibration row (3 mm on one leg: e_t 0.021 steady): the
    offset is a drift the test sees from the start; isolated, the loop ends
    as a fault-free one does."""
    res = _run(params, compiled, "step", ("imu-bias,channel=s2,value=0.003,d=60",))
    cond = res.conditions.astype(np.int64)
    first = int(np.flatnonzero(cond & ISOLATED)[0])
    assert first * DT <= 1.0 and np.all(cond[first:] & ISOLATED)
    assert errors(res)[0][-1] <= 0.008


def test_a_gyro_drift_is_taken_up_by_the_bias_states(params, compiled, host_build):
    """0.005 rad/s per s on wz from t = 10 s (0.25 rad/s at the end): not a
    pose channel, not isolated; the bias estimate follows, e_t stays in bounds."""
    res = _run(params, compiled, "step", ("drift,channel=wz,rate=0.005,t=10",))
    assert not np.any(res.conditions.astype(np.int64) & ISOLATED)
    assert errors(res)[0][-1] <= 0.02


@pytest.mark.slow
def test_no_drift_isolation_without_a_fault(params, compiled, host_build):
    """Seeds 0-3, both scenarios, ideal and P16 legs, the C loop: never
    isolated (the stuck test neither)."""
    for scenario in ("step", "dancing"):
        for actuators in ("ideal", "p16"):
            for seed in range(4):
                res = _run(params, compiled, scenario, (), actuators, seed=seed)
                assert not np.any(res.conditions.astype(np.int64) & (ISOLATED | UNOBSERVABLE)), \
                    (scenario, actuators, seed)


MISMATCHED = [("platform.mass", 1.5), ("platform.mass", 0.7), ("legs.bottom_mass", 1.3),
              ("legs.bottom_mass", 0.7)]


@pytest.mark.parametrize("name,factor", MISMATCHED)
def test_no_drift_isolation_on_plants_the_estimator_absorbs(name, factor, params, compiled,
                                                             host_build):
    """test_fault_tolerance's mismatched plants (as parametric plants), both
    scenarios: their model error moves the innovations at the prediction by
    up to two stds for seconds, but it is a pose error, which the parity
    residuals drop: never isolated."""
    from modelgen import plant as mp
    theta = mp.plant_parameters(params).copy()
    theta[mp.index(name)] *= factor
    for scenario in ("step", "dancing"):
        res = _run(params, compiled, scenario, (),
                   plant=lambda ref: ParametricPlant(compiled, theta, ref.xi0))
        assert not np.any(res.conditions.astype(np.int64) & ISOLATED), scenario
        assert errors(res)[0][-1] <= 0.02
