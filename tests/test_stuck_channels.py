"""Stuck channels (issue 20, section 3): a frozen encoder or gyro is isolated
by the stuck test, the loop runs on the other channels while the pose stays
observable, and declares WARN_UNOBSERVABLE when it does not; the same in
the C and the Python runtimes; fault-free runs never isolate. The plant is the
generated plant with the fault written into its readings (runtime_py.sim.faults),
independent of the detector."""
from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import assert_runtimes_agree, faulted_readings, step_both_runtimes

from runtime_py.reference import channel_health as ch
from runtime_py.reference import controller as pyctl
from runtime_py.native.c_controller import CController
from runtime_py.sim.faults import schedule
from runtime_py.report.metrics import errors
from runtime_py.sim.scenarios import dancing, step
from runtime_py.sim.backends import CompiledBackend
from runtime_py.sim.loop import simulate
from runtime_py.sim.options import SimOptions

ISOLATED, UNOBSERVABLE = 1 << pyctl.WARN_CHANNEL_ISOLATED, 1 << pyctl.WARN_UNOBSERVABLE
DT = 0.01


def _run(params, compiled, scenario, specs, actuators="ideal", loop="c", controller="c", seed=0):
    ref = {"step": step, "dancing": dancing}[scenario]()
    faults = schedule(specs, ref.t.size, params.sample_time) if specs else None
    opt = SimOptions(seed=seed, loop=loop, controller=controller, actuators=actuators)
    return simulate(ref, params, CompiledBackend(compiled), opt, faults=faults)


def _leg_margin(res, compiled) -> float:
    """The smallest distance (m) of a true leg length to its limits over the run."""
    f = compiled.functions["leg_lengths"]
    c = compiled.constants
    lo, hi = c["STEWART_MIN_LEG_LENGTH"], c["STEWART_MAX_LEG_LENGTH"]
    worst = math.inf
    for q in res.xi[::5, :6]:
        f.in_buf[0][:] = q
        f.call()
        s = f.out_buf[0]
        worst = min(worst, float(np.min(s - lo)), float(np.min(hi - s)))
    return worst


def _first(mask, since: int) -> int:
    hits = np.flatnonzero(mask[since:])
    assert hits.size, "never"
    return since + int(hits[0])


# ---- the rows of issue 20's table ---------------------------------------------------

WHY = [
    # (scenario, faults, actuators, t0 of the fault)
    ("step", ("encoder-stuck,leg=2,t=10,d=40",), "ideal", 10.0),
    ("dancing", ("encoder-stuck,leg=2,t=5,d=40",), "ideal", 5.0),
    ("step", ("encoder-stuck,leg=2,t=10,d=40",), "p16", 10.0),
    ("step", ("gyro-stuck,t=10,d=50",), "ideal", 10.0),
    # two legs: the IMU's angles and the four other legs still fix the pose
    # (channel_health: the largest growth of a pose std is 17.5 for 2 and 5)
    ("step", ("encoder-stuck,leg=2,t=12,d=48", "encoder-stuck,leg=5,t=12,d=48"), "ideal", 12.0),
]


@pytest.mark.slow
@pytest.mark.parametrize("scenario,specs,actuators,t0", WHY)
def test_a_stuck_channel_is_isolated_and_the_loop_runs_on_the_rest(scenario, specs, actuators,
                                                                  t0, params, compiled,
                                                                  host_build):
    res = _run(params, compiled, scenario, specs, actuators)   # no stop: inside the limits
    k0 = int(round(t0 / DT))
    cond = res.conditions.astype(np.int64)
    assert not np.any(cond[:k0] & ISOLATED)                    # nothing before the fault
    first = _first(cond & ISOLATED, k0)
    assert (first - k0) * DT <= 1.0                            # isolated within 1 s
    assert not np.any(cond & UNOBSERVABLE)                     # the pose stays observable
    e_t, _ = errors(res)
    assert e_t[-1] <= 0.02
    assert _leg_margin(res, compiled) > 0.0
    stuck = res.y[k0 + 1:k0 + 200]
    legs = [int(s.split("leg=")[1].split(",")[0]) - 1 for s in specs if "leg=" in s]
    channels = legs or [9, 10, 11]
    assert np.all(stuck[:, channels] == stuck[0, channels])    # the readings are frozen
    # isolated on every sample the fault lasts after the window, never status 0 there
    end = min(res.status.size, int(round((t0 + 40.0) / DT)))
    assert np.all(cond[first:end] & ISOLATED)
    assert np.all(res.status[first:end] == pyctl.WARN_CHANNEL_ISOLATED)


def test_two_stuck_legs_without_the_imu_are_declared_within_half_a_second(params, compiled,
                                                                          host_build):
    """Legs 2 and 5 frozen and the IMU out: four legs cannot fix the pose, so
    the controller declares WARN_UNOBSERVABLE (before any leg reaches its limit),
    on every sample from then on (in the conditions; the status until the
    estimate is lost, WARN_ESTIMATE_LOST)."""
    from runtime_py.sim.options import SimulationError
    specs = ("encoder-stuck,leg=2,t=12,d=48", "encoder-stuck,leg=5,t=12,d=48",
             "imu-dropout,t=12,d=48")
    with pytest.raises(SimulationError) as err:
        _run(params, compiled, "step", specs)
    res = err.value.result
    k0 = 1200
    cond = res.conditions.astype(np.int64)
    first = _first(cond & UNOBSERVABLE, k0)
    assert (first - k0) * DT <= 0.5
    # 15 on every sample from then on: the status, or behind the estimate's
    # loss (10, more severe, also a fault) in its last samples (with the leg
    # effectiveness states the unobservable estimate leaves the workspace 3
    # samples before leg 4 leaves its limits)
    assert np.all(cond[first:] & UNOBSERVABLE)
    assert np.all(np.isin(res.status[first:], (pyctl.WARN_UNOBSERVABLE, pyctl.WARN_ESTIMATE_LOST)))
    lost = np.flatnonzero(res.status[first:] == pyctl.WARN_ESTIMATE_LOST)
    assert not lost.size or np.all(res.status[first + lost[0]:] == pyctl.WARN_ESTIMATE_LOST)
    assert np.all(res.status[k0:] != 0)
    assert res.status.size - first > 100          # declared over 1 s before the run stops


@pytest.mark.slow
def test_fault_free_runs_never_isolate(params, compiled, host_build):
    for scenario, actuators, seed in (("step", "ideal", 0), ("dancing", "ideal", 1),
                                      ("step", "p16", 0), ("dancing", "p16", 2)):
        res = _run(params, compiled, scenario, (), actuators, seed=seed)
        assert not np.any(res.conditions.astype(np.int64) & (ISOLATED | UNOBSERVABLE)), \
            (scenario, actuators, seed)


# ---- the test's window and the observability --------------------------------------

def test_the_windows_follow_the_false_alarm_rate(compiled):
    c = compiled.constants
    r = np.diag(c["STEWART_EKF_MEASUREMENT_NOISE"].reshape(12, 12))
    ideal = ch.stuck_windows(c, r, driven=False)
    assert np.all(ideal == ch.STUCK_MIN_SAMPLES)             # unquantized: the floor
    p16 = ch.stuck_windows(c, r, driven=True)
    # one ADC count is 0.61 of the potentiometer noise: p = erf(0.61 / 2 sqrt 2) = 0.240
    sigma = c["STEWART_POT_NOISE_STD"]
    lsb = (c["STEWART_ADC_MAX"] - c["STEWART_ADC_MIN"]) / 2 ** c["STEWART_ADC_BITS"]
    p = math.erf(lsb / (2 * math.sqrt(2) * sigma))
    assert 0.23 < p < 0.25
    n = int(p16[0])
    assert p ** n <= ch.STUCK_FALSE_ALARM < p ** (n - 1) and n == 20
    assert np.all(p16[6:] == ch.STUCK_MIN_SAMPLES)
    # a quantum large against the noise: a still channel repeats, the test is off
    assert ch.stuck_window(1.0, 4.0) == 0 and ch.stuck_window(1.0, 0.0) == ch.STUCK_MIN_SAMPLES


def test_a_still_quantized_channel_fills_its_window_at_the_rate_predicted(rng):
    """Monte Carlo of a still channel at a bin's centre, independent of the
    module: the longest run of equal readings in 2e5 samples stays below the
    window at the P16 legs' quantum; at 4 noise stds per quantum it exceeds
    the longest window, which is why the test is off there."""
    def longest_run(q):
        y = np.round(rng.standard_normal(200_000) / q) * q
        same = np.concatenate([[False], y[1:] == y[:-1]])
        best = run = 0
        for s in same:
            run = run + 1 if s else 0
            best = max(best, run)
        return best + 1
    assert longest_run(0.61) < ch.stuck_window(1.0, 0.61)
    assert longest_run(4.0) > ch.STUCK_MAX_SAMPLES


def test_observability_of_the_remaining_channels(compiled):
    """The pose's one-sample information from the legs and angles: rank 6
    with any three legs out (the IMU's angles), not with four, nor with two
    legs out and the angles gone."""
    py = pyctl.PythonController(CompiledBackend(compiled))
    J = py.leg_jacobian(py.home)
    keep = np.ones(12, dtype=bool)
    assert ch.pose_observable(J, py.r, keep)
    for out in ([1, 4], [0, 1, 3], [1, 2, 4]):
        k = keep.copy()
        k[out] = False
        assert ch.pose_observable(J, py.r, k), out
    for out in ([0, 1, 2, 3], [1, 4, 6, 7, 8], [6, 7, 8, 0]):
        k = keep.copy()
        k[out] = False
        assert not ch.pose_observable(J, py.r, k), out
    # positive definite but ill-conditioned: angles 1e5 times noisier than
    # their R and two legs out leave the pose's std 1.7e6 times the full one
    noisy = py.r.copy()
    noisy[6:9] *= 1e10
    k = keep.copy()
    k[[1, 4]] = False
    assert np.all(np.linalg.eigvalsh(ch.pose_information(J, noisy, k)) > 0)
    assert not ch.pose_observable(J, noisy, k)
    # the information matrix against an independent one: finite differences of the legs
    f = compiled.functions["leg_lengths"]

    def legs(q):
        f.in_buf[0][:] = q
        f.call()
        return f.out_buf[0].copy()
    h = 1e-6
    Jfd = np.column_stack([(legs(py.home + h * e) - legs(py.home - h * e)) / (2 * h)
                           for e in np.eye(6)])
    np.testing.assert_allclose(J, Jfd, atol=1e-6)
    lam = ch.pose_information(J, py.r, keep)
    H = np.vstack([Jfd, np.eye(6)[3:]])
    ref = H.T @ np.diag(1 / py.r[:9]) @ H
    np.testing.assert_allclose(lam, ref, rtol=0, atol=1e-6 * np.abs(ref).max())


# ---- both runtimes, isolation and re-admission --------------------------------------

@pytest.mark.slow
def test_python_and_c_agree_through_isolation_and_readmission(params, compiled, host_build):
    """A leg frozen for 2 s and the gyro for 1 s, then healthy again: both
    runtimes isolate and re-admit on the same samples, with the same status
    and conditions every sample, forces and estimates within 1e-9."""
    ref = step()
    n = 1600
    from runtime_py.sim.scenarios import Reference
    ref = Reference(ref.name, ref.t[:n], ref.q_des[:n], ref.qd_des[:n], ref.qdd_des[:n], ref.xi0)
    specs = ("encoder-stuck,leg=3,t=9.5,d=2", "gyro-stuck,t=12,d=1")
    y = faulted_readings(ref, params, compiled, specs, seed=3)
    py = pyctl.PythonController(CompiledBackend(compiled))
    c = CController("default", host_build / "libstewart_controller.so")
    st, cond, F, X = step_both_runtimes(py, c, ref, y)
    assert_runtimes_agree(st, cond, F, X)
    iso = (cond[1] & ISOLATED) != 0
    first = _first(iso, 950)
    assert first == 950 + ch.STUCK_MIN_SAMPLES - 1             # the 10th equal reading
    back = int(np.flatnonzero(~iso[first:])[0]) + first
    # re-admitted READMIT_SAMPLES after the reading moves again (t = 11.5 s)
    assert back == 1150 + ch.READMIT_SAMPLES - 1
    assert np.all(iso[1200 + ch.STUCK_MIN_SAMPLES - 1:1300])    # the gyro
    assert not iso[1400:].any()
    expected = np.zeros(12, dtype=np.int64)
    expected[2], expected[9:] = 1, 1
    np.testing.assert_array_equal(py.isolations(), expected)
    np.testing.assert_array_equal(c.isolations(), expected)
    assert not np.any(cond[1] & UNOBSERVABLE)


def test_no_reinitialization_from_stuck_readings(params, compiled, host_build):
    """Two legs frozen: once isolated, no re-initialization from forward
    kinematics (which would take the frozen lengths) happens while they stay
    out; the run on the rest ends near the reference."""
    res = _run(params, compiled, "step",
               ("encoder-stuck,leg=2,t=12,d=48", "encoder-stuck,leg=5,t=12,d=48"))
    cond = res.conditions.astype(np.int64)
    first = _first(cond & ISOLATED, 1200)
    assert not np.any(cond[first:] & (1 << pyctl.WARN_REINITIALIZED))
    _, e_l = errors(res)
    assert e_l[-1] < 0.02


def test_study_stuck_refuses_options_that_do_not_apply(capsys):
    from runtime_py.cli.main import main
    assert main(["study", "stuck", "--duration", "5"]) == 2
    assert "study stuck: --duration does not apply" in capsys.readouterr().err
