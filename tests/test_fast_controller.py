"""The Python loop's fast path (runtime_py/reference/fast.py, issue 25) against the
readable reference implementation it replaces in ``sim`` (runtime_py/reference/
controller.py): step by step over inputs with every kind of fault, in closed loop
with faults, and its vectorized parts against the reference's loops. The two
agree to 1e-12 (in practice bit for bit)."""
from __future__ import annotations

import numpy as np
import pytest

from runtime_py.reference import channel_health as ch
from runtime_py.reference import controller as pyctl
from runtime_py.reference import ekf
from runtime_py.reference import fast
from runtime_py.sim.backends import CompiledBackend
from runtime_py.sim.faults import schedule
from runtime_py.sim.loop import simulate
from runtime_py.sim.options import SimOptions
from runtime_py.sim.scenarios import dancing, step

TOL = 1e-12


def _faulty_inputs(log):
    """y and the reference of a clean run with faults written in: dropouts, a
    spike, glitches, a stuck gyro and a stuck encoder, an encoder drifting,
    implausible and non-finite readings, refused references."""
    y = log.y.copy()
    q, qd, qdd = log.q_des.copy(), log.qd_des.copy(), log.qdd_des.copy()
    y[100:180, 6:] = np.nan
    y[200:240, :6] = np.nan
    y[300, 2] += 0.05
    y[350:353, 9] = 35.0
    y[400:500, 10] = 5.0
    y[450, 7] = 1.3
    y[455, 6] = -1.3
    y[460, 11] = np.inf
    y[560:700, 4] = y[560, 4]                     # an encoder stuck
    y[720:, 3] += 0.002 * np.arange(len(y) - 720) / 100   # an encoder drifting, 2 mm/s
    q[520, 2] = 0.6
    qdd[530, 2] = 1e3
    qd[540, 4] = np.nan
    return y, q, qd, qdd


def _assert_same(a, b, what):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    both_nan = np.isnan(a) & np.isnan(b)
    assert np.all(both_nan | (np.abs(a - b) <= TOL * np.maximum(1.0, np.abs(b)))), what


@pytest.mark.parametrize("mode", ["default", "paper"])
def test_fast_path_equals_the_reference_step_by_step(mode, params, compiled):
    backend = CompiledBackend(compiled)
    ref = dancing()
    log = simulate(ref.head(900), params, backend, SimOptions(seed=4, controller="python-reference"))
    y, q, qd, qdd = _faulty_inputs(log)
    slow = pyctl.PythonController(backend, paper=mode == "paper")
    quick = fast.FastController(backend, paper=mode == "paper")
    seen = set()
    for k in range(len(y)):
        if k == 760:                               # the readings' ages change mid-run
            for c in (slow, quick):
                c.set_measurement_ages(2, 1)
        out = [c.step(y[k], q[k], qd[k], qdd[k]) for c in (slow, quick)]
        assert out[0][0] == out[1][0] and slow.conditions == quick.conditions, k
        seen.add(out[0][0])
        for name in ("estimate", "disturbance", "gyro_bias", "leg_effectiveness", "covariance"):
            _assert_same(getattr(quick, name)(), getattr(slow, name)(), f"{name} at {k}")
        _assert_same(out[1][1], out[0][1], f"forces at {k}")
        _assert_same(quick.innovation(), slow.innovation(), f"innovation at {k}")
    np.testing.assert_array_equal(quick.counters(), slow.counters())
    np.testing.assert_array_equal(quick.isolations(), slow.isolations())
    np.testing.assert_array_equal(quick.late_counts(), slow.late_counts())
    assert quick.reinitializations == slow.reinitializations >= 1
    assert len(seen) >= 5, seen                   # the faults were seen, not skipped


@pytest.mark.parametrize("actuators", ["ideal", "p16"])
def test_the_closed_loop_with_faults_is_unchanged(actuators, params, compiled):
    """``sim``'s loop with the fast path (the default) and with the reference:
    the same states, estimates, forces, duties and statuses."""
    backend = CompiledBackend(compiled)
    ref = step(params.sample_time).head(1300)
    specs = ["encoder-stuck,leg=2,t=2,d=1.5", "drift,channel=s5,rate=0.001,t=4",
             "imu-dropout,t=6,d=0.3", "encoder-spike,leg=3,value=0.02,t=7",
             "delay,value=2,group=imu,t=9", "force-loss,leg=4,value=0.7,t=10"]
    runs = [simulate(ref, params, backend, SimOptions(controller=c, actuators=actuators),
                     faults=schedule(specs, ref.t.size, params.sample_time))
            for c in ("python-reference", "python")]
    for name in ("xi", "xi_hat", "F", "duty", "status", "conditions"):
        a, b = getattr(runs[0], name), getattr(runs[1], name)
        if a is None:
            assert b is None
            continue
        _assert_same(b, a, name)
    assert set(runs[0].status) - {0}, "the faults left no trace"


def test_batched_parity_residuals_equal_the_reference():
    rng = np.random.default_rng(3)
    r = rng.uniform(0.5, 2.0, 12) * 1e-6
    for trial in range(300):
        h = rng.standard_normal((9, 6))
        nu = rng.standard_normal(12) * 1e-3
        kept = rng.random(9) < 0.85
        watched = ~kept & (rng.random(9) < 0.5)
        if trial % 50 == 0:
            kept[:] = False                      # no fit: every residual NaN
        want = ch.parity_residuals(nu, h, r, kept, watched)
        got = fast.parity_residuals_batched(nu, h, r, kept, watched)
        _assert_same(got, want, f"trial {trial}")


def test_generated_drift_parity_equals_the_reference(model):
    """drift_parity (the fast path's) against channel_health.parity_residuals:
    to rounding where it calls its fit well posed, which a random fit of 7 or
    more channels is; NaN everywhere without a fit."""
    from runtime_py.contracts import DRIFT_MIN_REDUNDANCY
    rng = np.random.default_rng(5)
    r = rng.uniform(0.5, 2.0, 12) * 1e-6
    posed = 0
    for trial in range(200):
        h = rng.standard_normal((9, 6))
        nu = rng.standard_normal(12) * 1e-3
        kept = rng.random(9) < 0.85
        watched = ~kept & (rng.random(9) < 0.5)
        if trial % 50 == 0:
            kept[:] = False
        z, ok = model.drift_parity(nu[:9], h, r[:9], kept, watched, DRIFT_MIN_REDUNDANCY)
        want = ch.parity_residuals(nu, h, r, kept, watched)[:9]
        assert bool(float(ok)) or kept.sum() < 7 or trial % 50 == 0, f"trial {trial}"
        if float(ok):
            posed += 1
            np.testing.assert_allclose(np.array(z).ravel(), want, rtol=1e-9, atol=1e-12)
        elif not kept.any():
            assert np.isnan(np.array(z)).all()
    assert posed >= 100


def test_sparse_ekf_step_equals_the_dense_one_bit_for_bit(model):
    """ekf_step_sparse (the fast path's) and ekf_step (the reference's) on the
    same inputs, channels unused and gated among them: the same bits."""
    rng = np.random.default_rng(6)
    ne = model.ekf_step.size1_in(0)
    for trial in range(10):
        a = rng.standard_normal((ne, ne))
        P = 1e-3 * a @ a.T
        P = 0.5 * (P + P.T)                  # exactly symmetric, as every P of the filter
        x = rng.normal(scale=0.01, size=ne)
        x[2] = 0.6
        phi = np.eye(ne)
        phi[:12, :24] += rng.normal(scale=0.01, size=(12, 24))
        y = np.array(model.measurement(x[:12])).ravel() + rng.normal(scale=1e-3, size=12)
        args = [x, P, rng.standard_normal(6), y, (rng.random(12) > 0.2).astype(float),
                np.diag(rng.uniform(1e-6, 1e-4, ne)), rng.uniform(1e-6, 1e-4, 12), np.eye(ne),
                np.zeros((ne, 6)), phi, 2.0 if trial % 2 else 0.0]
        dense, sparse = model.ekf_step(*args), model.ekf_step_sparse(*args)
        for d, s in zip(dense, sparse):
            assert np.array_equal(np.array(d), np.array(s)), f"trial {trial}"


@pytest.mark.filterwarnings("ignore:overflow encountered in dot:RuntimeWarning")
def test_all_finite_is_isfinite_all():
    """fast.all_finite against np.isfinite(a).all(), an overflowing sum of
    squares included (finite entries: the entrywise test decides)."""
    cases = [np.zeros(27), np.full((27, 27), 1e200), np.array([1.0, np.nan]),
             np.array([np.inf, 1.0]), np.array([-np.inf]), [0.1, 0.2], np.eye(3)]
    for a in cases:
        assert fast.all_finite(a) == bool(np.isfinite(a).all()), a


def test_vectorized_stuck_and_drift_tests_equal_the_reference():
    rng = np.random.default_rng(5)
    windows = np.array([6, 6, 0, 8, 6, 6, 5, 5, 5, 7, 7, 7])
    sigmas = np.full(12, 1e-3)
    slow, quick = ch.ChannelHealth(windows, sigmas), fast.FastChannelHealth(windows, sigmas)
    walk = rng.standard_normal(12)
    for k in range(400):
        walk = walk + rng.standard_normal(12) * 2e-3
        y = walk.copy()
        y[rng.random(12) < 0.1] = np.nan                         # gaps
        if 100 <= k < 160 or 250 <= k < 256:
            y[3] = y[9] = 0.5                     # stuck: long enough to isolate, then not
        usable = np.isfinite(y) & (rng.random(12) < 0.9)
        np.testing.assert_array_equal(quick.update(y, usable), slow.update(y, usable))
        for name in ("last", "have_last", "repeats", "isolated", "clean", "isolations"):
            np.testing.assert_array_equal(getattr(quick, name), getattr(slow, name), name)
    assert slow.isolations.sum() >= 1
    slow_d, quick_d = ch.DriftTest(), fast.FastDriftTest()
    for k in range(600):
        z = rng.standard_normal(12) + (2.5 if 200 <= k < 300 else 0.0)
        z[rng.random(12) < 0.1] = np.nan
        accepted, watched = rng.random(12) < 0.9, rng.random(12) < 0.5
        assert quick_d.update(z, accepted, watched) == slow_d.update(z, accepted, watched), k
        for name in ("parity", "readmit", "drifting", "clean", "isolations"):
            np.testing.assert_array_equal(getattr(quick_d, name), getattr(slow_d, name), name)
    assert slow_d.isolations.sum() >= 1


def test_schedules_equal_interpolate(params, compiled):
    tuning, _ = ekf.loop_constants(CompiledBackend(compiled).constants, False)
    heights = [float(v) for v in tuning.heights]
    table = fast.Schedule(tuning.transitions)
    out = np.empty(tuning.transitions.shape[1:], order="F")
    for z in np.concatenate([np.linspace(heights[0] - 0.05, heights[-1] + 0.05, 97), heights]):
        i, w = fast.schedule_point(heights, float(z))
        np.testing.assert_array_equal(table.at(i, w, out),
                                      ekf.interpolate(tuning.heights, tuning.transitions, z))


def test_bench_loop_prints_both_implementations(capsys):
    """``bench-loop``'s lines of the Python loop: the two real-time factors' ratio
    and both instruction counts, with the targets' verdicts."""
    from runtime_py.bench import c_loop

    walls = {"Python loop, Python controller (sim)": 1.0, c_loop.PY_REFERENCE: 5.0}
    c_loop.print_python_loop(walls, 60.0, {"python": 350_000.0, "python-reference": 1_400_000.0})
    out = capsys.readouterr().out
    assert "60x real time, 5.00x the real-time factor of the reference" in out
    assert "(12x; target 4x: met)" in out
    assert "350,000, reference implementation 1,400,000 (4.00x fewer; target 400,000: met)" in out
    c_loop.print_python_loop({**walls, c_loop.PY_REFERENCE: 2.0}, 60.0, None)
    assert "target 4x: NOT met" in capsys.readouterr().out
