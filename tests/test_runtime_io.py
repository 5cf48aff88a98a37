"""The Python runtime's inputs and outputs: scenarios, CSV trajectories, the
time-series file, sensors, leg and force limits, backends, metrics and the CLI.

Simulations here are short slices (100-300 samples) of the paper's scenarios,
run on the session's compiled C (``CompiledBackend(compiled)``, no recompile)
and the session's CasADi model; the CLI is started as a subprocess three
times (two full "dancing" runs, one that fails before simulating).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import compile_variant
from runtime_py.report import metrics as output_metrics
from runtime_py.contracts import WARN_REFERENCE_REFUSED
from runtime_py.report import timeseries as output_timeseries
from runtime_py.report.metrics import metrics
from runtime_py.report.timeseries import COLUMNS, STATE_NAMES, read_timeseries, write_timeseries
from runtime_py.sim.scenarios import Reference, TrajectoryError, dancing, from_csv, load, step
from runtime_py.sim.backends import CasadiBackend, CompiledBackend
from runtime_py.sim.loop import simulate
from runtime_py.sim.options import SimOptions, SimulationError
from runtime_py.sim.sensors import sensor_std

REPO = Path(__file__).resolve().parent.parent
DT = 0.01


# ---------------------------------------------------------------------------
# helpers

def head(ref: Reference, n: int) -> Reference:
    """The first n samples of a reference."""
    return Reference(ref.name, ref.t[:n], ref.q_des[:n], ref.qd_des[:n], ref.qdd_des[:n],
                     ref.xi0)


def constant_pose(q, n: int, xi0=None) -> Reference:
    """Hold the pose q for n samples, starting from the paper's initial state."""
    q_des = np.tile(np.asarray(q, dtype=float), (n, 1))
    zeros = np.zeros((n, 6))
    return Reference("hold", np.arange(n) * DT, q_des, zeros, zeros.copy(),
                     step().xi0 if xi0 is None else np.asarray(xi0, dtype=float))


def run(ref, params, compiled, **opts):
    return simulate(ref, params, CompiledBackend(compiled), SimOptions(**opts))


def write_csv(path: Path, rows, header: str | None = None) -> Path:
    """Rows of numbers (written %.17g) or of ready-made strings."""
    lines = [header] if header is not None else []
    for row in rows:
        lines.append(",".join(v if isinstance(v, str) else "%.17g" % v for v in row))
    path.write_text("\n".join(lines) + "\n")
    return path


def gamma(model, xi: np.ndarray) -> np.ndarray:
    """The noise-free measurement of every row of xi, by the CasADi model."""
    return np.asarray(model.measurement.map(xi.shape[0])(xi.T)).T


@pytest.fixture(scope="module")
def short_run(params, compiled):
    """250 samples of "dancing" in the default closed loop (EKF on), seed 2."""
    return run(head(dancing(), 250), params, compiled, seed=2)


# ---------------------------------------------------------------------------
# 1. the paper's scenarios

def test_step_scenario_matches_notes():
    ref = step()
    assert ref.name == "step"
    assert ref.t.size == 6001
    np.testing.assert_allclose(ref.t, np.arange(6001) * 0.01, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.diff(ref.t), 0.01, rtol=0, atol=1e-12)
    assert ref.q_des.shape == ref.qd_des.shape == ref.qdd_des.shape == (6001, 6)
    assert np.all(ref.q_des[:, 2] == 0.4)
    assert np.all(ref.qd_des == 0) and np.all(ref.qdd_des == 0)
    assert np.array_equal(ref.xi0, [0, 0, 0.32, 0, 0, 0, 0, 0, 0, 0, 0, 0])

    def at(t, axis):
        return ref.q_des[int(round(t / 0.01)), axis]

    # (axis, value, start, end, end included)
    windows = [(0, 0.075, 10, 20, False), (1, 0.075, 20, 30, False),
               (3, 0.15, 30, 40, False), (4, 0.15, 40, 50, False), (5, 0.15, 50, 60, True)]
    k = np.arange(6001)                      # sample indices: t_k = k / 100, no float compare
    for axis, value, lo, hi, closed in windows:
        inside = (k >= 100 * lo) & ((k <= 100 * hi) if closed else (k < 100 * hi))
        expected = np.where(inside, value, 0.0)
        assert np.array_equal(ref.q_des[:, axis], expected), f"axis {axis}"
        # the edges, explicitly
        assert at(lo - 0.01, axis) == 0.0
        assert at(lo, axis) == value
        assert at(hi - 0.01, axis) == value
        assert at(hi, axis) == (value if closed else 0.0)
    assert at(60.0, 5) == 0.15 and ref.t[-1] == pytest.approx(60.0, abs=1e-12)
    # at most one of x, y, phi, theta, psi is non-zero at any sample
    assert np.all(np.count_nonzero(ref.q_des[:, [0, 1, 3, 4, 5]], axis=1) <= 1)


def test_dancing_scenario_matches_notes():
    ref = dancing()
    assert ref.name == "dancing"
    assert ref.t.size == 2001
    t = np.arange(2001) * 0.01
    np.testing.assert_allclose(ref.t, t, rtol=0, atol=1e-12)
    z = np.zeros_like(t)
    q = np.stack([z, z, z + 0.4, 0.1 * np.sin(t), 0.1 * np.cos(t), z], axis=1)
    qd = np.stack([z, z, z, 0.1 * np.cos(t), -0.1 * np.sin(t), z], axis=1)   # erratum 6: zd = 0
    qdd = np.stack([z, z, z, -0.1 * np.sin(t), -0.1 * np.cos(t), z], axis=1)
    np.testing.assert_allclose(ref.q_des, q, rtol=0, atol=1e-15)
    np.testing.assert_allclose(ref.qd_des, qd, rtol=0, atol=1e-15)
    np.testing.assert_allclose(ref.qdd_des, qdd, rtol=0, atol=1e-15)
    assert np.all(ref.qd_des[:, 2] == 0)
    # qd and qdd really are the derivatives: central differences, error h^2/6 * 0.1
    for f, df in ((ref.q_des, ref.qd_des), (ref.qd_des, ref.qdd_des)):
        fd = np.gradient(f, ref.t, axis=0)
        np.testing.assert_allclose(fd[1:-1], df[1:-1], rtol=0, atol=2e-6)
    assert np.array_equal(ref.xi0, [0, 0, 0.32, 0, 0, 0, 0, 0, 0, 0, 0, 0])
    assert np.array_equal(ref.xi_des, np.hstack([ref.q_des, ref.qd_des]))


def test_load_names_the_scenarios():
    assert load("step").t.size == 6001
    assert load("dancing").t.size == 2001


# ---------------------------------------------------------------------------
# 2. CSV trajectories

def smooth_q(t):
    z = np.zeros_like(t)
    return np.stack([z, z, 0.36 + 0.01 * np.sin(2 * t), 0.05 * np.sin(t), z, z], axis=1)


def test_csv_positions_only_resampled_and_differentiated(tmp_path):
    """7 columns with a header, sampled at 0.005 s for 2 s: resampled at 0.01 s
    by the C^2 spline, derivatives the spline's.

    Measured against the closed forms, away from the first and last 0.05 s
    (the spline starts and ends at rest): q exact (every sample is a row), qd
    5.8e-5 (at z's extremum, t = pi/4, where the knot slope is 0), qdd 3.3e-7.
    The tolerances are 1e-4 and 1e-6."""
    tf = np.arange(401) * 0.005
    path = write_csv(tmp_path / "smooth.csv", np.hstack([tf[:, None], smooth_q(tf)]),
                     header="t,x,y,z,phi,theta,psi")
    ref = from_csv(path)
    assert ref.name == "smooth"
    assert ref.t.size == 201
    np.testing.assert_allclose(ref.t, np.arange(201) * 0.01, rtol=0, atol=1e-12)
    t = ref.t
    z = np.zeros_like(t)
    qd = np.stack([z, z, 0.02 * np.cos(2 * t), 0.05 * np.cos(t), z, z], axis=1)
    qdd = np.stack([z, z, -0.04 * np.sin(2 * t), -0.05 * np.sin(t), z, z], axis=1)
    np.testing.assert_allclose(ref.q_des, smooth_q(t), rtol=0, atol=1e-15)
    np.testing.assert_allclose(ref.qd_des[5:-5], qd[5:-5], rtol=0, atol=1e-4)
    np.testing.assert_allclose(ref.qdd_des[5:-5], qdd[5:-5], rtol=0, atol=1e-6)
    # at rest at the first and last row
    assert not ref.qd_des[0].any() and not ref.qd_des[-1].any()
    assert np.array_equal(ref.xi0, np.concatenate([ref.q_des[0], np.zeros(6)]))


def _jump_csv(tmp_path) -> Path:
    """The issue's coarse grid: 4 rows, x steps 5 cm between t = 10 and 10.5 s."""
    q = np.zeros((4, 6))
    q[:, 2] = 0.4
    q[2:, 0] = 0.05
    return write_csv(tmp_path / "jump.csv", np.hstack([[[0.0], [10.0], [10.5], [20.0]], q]),
                     header="t,x,y,z,phi,theta,psi")


def test_csv_coarse_grid_gives_no_velocity_where_the_pose_holds(tmp_path):
    """Between equal rows the reference is the pose at rest (numpy.gradient
    gave 0.095 m/s there); over the jump it rises monotonically from 0 to
    0.05 m with a continuous velocity and acceleration (C^2)."""
    ref = from_csv(_jump_csv(tmp_path))
    flat = (ref.t <= 10.0) | (ref.t >= 10.5)
    assert np.array_equal(ref.q_des[flat & (ref.t <= 10.0), 0], np.zeros(1001))
    assert np.all(ref.q_des[flat & (ref.t >= 10.5), 0] == 0.05)
    assert not ref.qd_des[flat].any() and not ref.qdd_des[flat].any()
    x, v = ref.q_des[~flat, 0], ref.qd_des[~flat, 0]
    assert np.all(np.diff(x) > 0) and np.all(v > 0) and x.min() > 0 and x.max() < 0.05
    # the derivatives are those of the resampled pose (central differences; of
    # qd first order at the rows, where the third derivative jumps: 5 %)
    for f, df, tol in ((ref.q_des[:, 0], ref.qd_des[:, 0], 0.002),
                       (ref.qd_des[:, 0], ref.qdd_des[:, 0], 0.06)):
        fd = (f[2:] - f[:-2]) / 0.02
        assert np.abs(fd - df[1:-1]).max() < tol * np.abs(df).max()
    assert np.all(ref.q_des[:, [1, 3, 4, 5]] == 0) and np.all(ref.q_des[:, 2] == 0.4)


def _rows(rng, n):
    t = np.cumsum(rng.uniform(0.05, 1.0, n))
    f = rng.standard_normal((n, 6))
    f[rng.random((n, 6)) < 0.3] = 0.0          # flat stretches and repeated rows
    f[3:5] = f[2]
    return t - t[0], f


@pytest.mark.parametrize("seed", range(5))
def test_quintic_spline_is_c2_flat_and_never_overshoots(seed):
    """On random rows (uneven grid, repeated values): scipy's BPoly of the same
    knot values, slopes and curvatures (an independent evaluation) gives the same
    spline and derivatives; values, slopes and curvatures agree from both sides
    of every row; no piece leaves its two rows' range; a piece between equal
    rows is constant; the slopes are those of the values (central differences)."""
    from scipy.interpolate import BPoly
    from runtime_py.sim.scenarios import knot_data, quintic_resample

    rng = np.random.default_rng(seed)
    t_file, f = _rows(rng, 12)
    t = np.linspace(0, t_file[-1], 20001)
    value, slope, curvature = quintic_resample(t_file, f, t)
    m, c = knot_data(t_file, f)
    for j in range(6):
        bp = BPoly.from_derivatives(t_file, np.stack([f[:, j], m[:, j], c[:, j]], axis=1))
        for got, order in ((value, 0), (slope, 1), (curvature, 2)):
            want = bp(t, nu=order)
            assert np.abs(got[:, j] - want).max() <= 1e-9 * (1 + np.abs(want).max())
    eps = 1e-9
    for k in range(1, t_file.size - 1):
        left = quintic_resample(t_file, f, np.array([t_file[k] - eps]))
        right = quintic_resample(t_file, f, np.array([t_file[k] + eps]))
        for a, b in zip(left, right):
            assert np.abs(a - b).max() < 1e-5 * (1 + np.abs(curvature).max())
    piece = np.clip(np.searchsorted(t_file, t, side="right") - 1, 0, t_file.size - 2)
    lo, hi = np.minimum(f[piece], f[piece + 1]), np.maximum(f[piece], f[piece + 1])
    assert np.all(value >= lo - 1e-12) and np.all(value <= hi + 1e-12)
    equal = f[piece] == f[piece + 1]
    assert np.all(value[equal] == f[piece][equal]) and not slope[equal].any()
    h = t[1] - t[0]
    fd = (value[2:] - value[:-2]) / (2 * h)
    assert np.abs(fd - slope[1:-1]).max() < 1e-3 * (1 + np.abs(slope).max())


@pytest.mark.parametrize("ncols", [13, 19])
def test_csv_derivatives_taken_as_given(tmp_path, ncols):
    """Given qd (and qdd) columns are used as they are, even if they are not the
    derivatives of q; the time grid already is the sample time, so no resampling."""
    n = 50
    t = np.arange(n) * 0.01
    q = smooth_q(t)
    qd_given = np.tile([0.1, -0.2, 0.3, -0.4, 0.5, -0.6], (n, 1)) * (1 + t[:, None])
    qdd_given = np.tile([7.0, 6.0, 5.0, 4.0, 3.0, 2.0], (n, 1))
    blocks = [t[:, None], q, qd_given] + ([qdd_given] if ncols == 19 else [])
    ref = from_csv(write_csv(tmp_path / f"given{ncols}.csv", np.hstack(blocks)))
    assert ref.t.size == n
    np.testing.assert_allclose(ref.q_des, q, rtol=0, atol=1e-15)
    np.testing.assert_allclose(ref.qd_des, qd_given, rtol=0, atol=1e-15)
    if ncols == 19:
        np.testing.assert_allclose(ref.qdd_des, qdd_given, rtol=0, atol=1e-15)
    else:
        # qdd from the given qd: d/dt of c (1 + t) is c, exact for a linear function
        np.testing.assert_allclose(ref.qdd_des, np.tile([0.1, -0.2, 0.3, -0.4, 0.5, -0.6], (n, 1)),
                                   rtol=0, atol=1e-10)


def _good_rows(n=6):
    t = np.arange(n) * 0.01
    return [list(r) for r in np.hstack([t[:, None], smooth_q(t)])]


def _bad_file(tmp_path, case):
    """A CSV with one defect; returns (path, the file row that holds it)."""
    rows = _good_rows()
    header = "t,x,y,z,phi,theta,psi"
    if case == "repeated time":
        rows[3][0] = rows[2][0]                     # data row 4 -> file row 5
        return write_csv(tmp_path / "f.csv", rows, header), 5
    if case == "decreasing time":
        rows[4][0] = rows[2][0] - 0.005             # data row 5 -> file row 6
        return write_csv(tmp_path / "f.csv", rows, header), 6
    if case == "short row":
        rows[2] = rows[2][:6]                       # file row 4
        return write_csv(tmp_path / "f.csv", rows, header), 4
    if case == "first row 8 columns":
        rows[0] = rows[0] + [0.0]                   # file row 2 (after the header)
        return write_csv(tmp_path / "f.csv", rows, header), 2
    if case in ("nan", "inf", "-inf"):
        rows[3][4] = case                           # file row 5, column 5
        return write_csv(tmp_path / "f.csv", rows, header), 5
    if case == "not a number":
        rows[1][2] = "0.1x"                         # file row 3
        return write_csv(tmp_path / "f.csv", rows, header), 3
    if case == "not a number, no header":
        rows[4][6] = "abc"                          # file row 5
        return write_csv(tmp_path / "f.csv", rows), 5
    raise AssertionError(case)


BAD_CASES = ["repeated time", "decreasing time", "short row", "first row 8 columns",
             "nan", "inf", "-inf", "not a number", "not a number, no header"]


@pytest.mark.parametrize("case", BAD_CASES)
def test_csv_errors_name_the_row(tmp_path, case):
    path, row = _bad_file(tmp_path, case)
    with pytest.raises(TrajectoryError) as exc:
        from_csv(path)
    msg = str(exc.value)
    assert f"row {row}:" in msg, msg
    assert path.name in msg
    # and through load(), which the CLI uses
    with pytest.raises(TrajectoryError, match=f"row {row}:"):
        load(str(path))


def test_csv_error_details(tmp_path):
    """The messages say what is wrong, not only where."""
    path, _ = _bad_file(tmp_path, "repeated time")
    with pytest.raises(TrajectoryError, match="increase"):
        from_csv(path)
    path, _ = _bad_file(tmp_path, "first row 8 columns")
    with pytest.raises(TrajectoryError, match="8 columns"):
        from_csv(path)
    path, _ = _bad_file(tmp_path, "short row")
    with pytest.raises(TrajectoryError, match="6 columns"):
        from_csv(path)
    path, _ = _bad_file(tmp_path, "nan")
    with pytest.raises(TrajectoryError, match="non-finite value in column 5"):
        from_csv(path)


def test_csv_needs_two_data_rows(tmp_path):
    path = write_csv(tmp_path / "one.csv", _good_rows(1), header="t,x,y,z,phi,theta,psi")
    with pytest.raises(TrajectoryError, match="two data rows"):
        from_csv(path)


def test_load_missing_file_names_the_scenarios(tmp_path):
    with pytest.raises(TrajectoryError) as exc:
        load("nope")
    msg = str(exc.value)
    assert "nope" in msg and "step" in msg and "dancing" in msg


# ---------------------------------------------------------------------------
# 3. the time-series file

def test_columns_layout():
    expected = (["t"] + [f"xi_{i}" for i in range(12)] + [f"xi_hat_{i}" for i in range(12)]
                + [f"y_{i}" for i in range(12)] + [f"q_des_{i}" for i in range(6)]
                + [f"qd_des_{i}" for i in range(6)] + [f"qdd_des_{i}" for i in range(6)]
                + [f"F_{i}" for i in range(6)])
    assert list(COLUMNS) == expected
    assert len(COLUMNS) == 1 + 3 * 12 + 4 * 6 == 61


def test_timeseries_round_trip_is_lossless(tmp_path, short_run, params):
    path = write_timeseries(short_run, tmp_path / "timeseries.csv", params)
    lines = path.read_text().splitlines()
    assert lines[0].startswith("# stewart-codegen provenance: ")
    assert lines[1].split(",") == list(COLUMNS)
    assert len(lines) == 2 + short_run.t.size
    assert all(len(line.split(",")) == 61 for line in lines[2:])
    back = read_timeseries(path)
    assert set(back) == {"t", "xi", "xi_hat", "y", "q_des", "qd_des", "qdd_des", "F", "duty",
                         "provenance"}
    assert back.pop("duty") is None      # ideal legs: no duty columns
    prov = back.pop("provenance")
    assert prov["params_sha256"] == params.sha256 and prov["mode"] == "default"
    assert prov["seed"] == "2" and prov["controller"] == "python"
    for key in back:
        original = getattr(short_run, key)
        assert back[key].shape == original.shape, key
        assert np.array_equal(back[key], original), key


def test_read_timeseries_rejects_a_wrong_header(tmp_path, short_run, params):
    good = write_timeseries(short_run, tmp_path / "good.csv", params).read_text().splitlines()[1:]
    wrong_name = tmp_path / "renamed.csv"
    wrong_name.write_text("\n".join([good[0].replace("xi_hat_3", "xihat_3")] + good[1:]) + "\n")
    missing = tmp_path / "missing.csv"
    missing.write_text("\n".join([good[0].rsplit(",", 1)[0]] + good[1:]) + "\n")
    for path in (wrong_name, missing):
        with pytest.raises(ValueError, match="header"):
            read_timeseries(path)


# ---------------------------------------------------------------------------
# 4. sensors

def test_sensor_noise_statistics(params, compiled, model):
    """With the EKF bypassed, y - gamma(xi) is the injected noise: per-channel
    standard deviations within 15 % of sensor_std (the sampling spread of a
    standard deviation over 300 samples is ~4 %), means within 4 standard errors."""
    n = 300
    res = run(head(dancing(), n), params, compiled, use_ekf=False, seed=0)
    assert np.array_equal(res.xi_hat, res.xi)        # bypassed: the true state is fed back
    noise = res.y - gamma(model, res.xi)
    std = sensor_std(params)
    np.testing.assert_allclose(std, [2e-4] * 6 + [np.radians(0.5)] * 3 + [0.01] * 3, rtol=1e-12)
    ratio = noise.std(axis=0, ddof=1) / std
    assert np.all(np.abs(ratio - 1) < 0.15), ratio
    z = noise.mean(axis=0) / (std / np.sqrt(n))
    assert np.all(np.abs(z) < 4), z
    # the noise is what the compiled measurement adds too
    y_c = np.array([compiled.measurement(x) for x in res.xi[:20]])
    np.testing.assert_allclose(y_c, gamma(model, res.xi[:20]), rtol=0, atol=1e-12)


def test_sensor_noise_off(params, compiled, model):
    res = run(head(dancing(), 50), params, compiled, use_ekf=False, sensor_noise=False)
    np.testing.assert_allclose(res.y, gamma(model, res.xi), rtol=0, atol=1e-12)


def test_sensor_seed(params, compiled):
    ref = head(dancing(), 100)
    a = run(ref, params, compiled, seed=5)
    b = run(ref, params, compiled, seed=5)
    c = run(ref, params, compiled, seed=6)
    assert np.array_equal(a.y, b.y)
    assert np.array_equal(a.xi, b.xi) and np.array_equal(a.F, b.F)
    assert not np.array_equal(a.y, c.y)
    # every sample differs, not only a few
    assert np.all(np.any(a.y != c.y, axis=1))


@pytest.mark.slow
def test_leg_length_quantization(params, model, tmp_path):
    quantum = 1e-3
    p = params.replace(leg_length_quantum=quantum)
    res = run(head(dancing(), 200), p, compile_variant(p, tmp_path / "gen"), seed=1)
    legs = res.y[:, :6]
    steps = np.round(legs / quantum)
    np.testing.assert_allclose(legs, steps * quantum, rtol=0, atol=1e-12)
    # they still follow the true lengths, to within half a quantum plus noise
    true_legs = gamma(model, res.xi)[:, :6]
    assert np.abs(legs - true_legs).max() < quantum / 2 + 6 * params.leg_length_std
    # the IMU channels are not quantized
    imu = res.y[:, 6:]
    assert not np.allclose(imu, np.round(imu / quantum) * quantum, rtol=0, atol=1e-12)


# ---------------------------------------------------------------------------
# 5. leg limits

def test_leg_limit_stops_the_run(params, compiled):
    """The paper's loop diverges (docs/guides/simulation.md): the run stops when a leg leaves its limits."""
    with pytest.raises(SimulationError) as exc:
        run(head(step(), 400), params, compiled, paper=True)
    msg = str(exc.value)
    assert "outside its limits" in msg, msg
    import re
    m = re.search(r"leg (\d) is ([0-9.]+) m long at t = ([0-9.]+) s", msg)
    assert m, msg
    assert 1 <= int(m.group(1)) <= 6
    assert float(m.group(2)) > params.max_length or float(m.group(2)) < params.min_length
    assert 2.0 < float(m.group(3)) < 4.0
    assert exc.value.result is not None and exc.value.result.t.size > 200


@pytest.mark.parametrize("controller", ["python", "c"])
def test_an_unreachable_reference_is_refused_and_the_pose_held(params, compiled, controller):
    """z_des = 0.6 m needs legs of ~0.6 m, longer than max_length = 0.47 m: the
    controller refuses it (WARN_REFERENCE_REFUSED) and holds its pose; the run goes on."""
    ref = constant_pose([0, 0, 0.6, 0, 0, 0], 300)
    res = run(ref, params, compiled, controller=controller)
    assert np.all(res.status[1:] == WARN_REFERENCE_REFUSED)
    assert abs(res.xi[-1, 2] - 0.32) < 0.01 and np.all(np.isfinite(res.F))


def test_a_reference_leaving_the_workspace_holds_the_last_valid_pose(tmp_path, params, compiled):
    """A slow rise (5 mm/s, so that stopping overshoots by little) to beyond the
    workspace: refused once a leg comes within 5 mm of its limit, then held."""
    t = np.arange(801) * 0.01
    q = np.tile([0, 0, 0.44, 0, 0, 0], (801, 1))
    q[:, 2] = 0.44 + 0.005 * t               # 0.48 m after 8 s: the legs would exceed 0.47 m
    ref = from_csv(write_csv(tmp_path / "up.csv", np.hstack([t[:, None], q])))
    ref = Reference(ref.name, ref.t, ref.q_des, ref.qd_des, ref.qdd_des,
                    np.concatenate([ref.q_des[0], np.zeros(6)]))
    res = run(ref, params, compiled)
    refused = res.status == WARN_REFERENCE_REFUSED
    first = int(np.argmax(refused))
    assert refused.any() and np.all(refused[first:])
    held = ref.q_des[first - 1, 2]           # the last pose the controller accepted
    assert 0.45 < held < 0.47
    assert abs(res.xi[-1, 2] - held) < 0.003


# ---------------------------------------------------------------------------
# 6. force saturation

@pytest.mark.slow
def test_force_saturation(params, compiled, tmp_path):
    """Limits of +-1 N, below the ~1.17 N per leg that holds the platform: the
    controller asks for more, gets 1 N. 25 samples: with less than hover force
    the platform sinks and a leg reaches min_length at ~0.3 s."""
    p = params.replace(max_force=1.0, min_force=-1.0)
    ref = head(step(), 25)
    variant = compile_variant(p, tmp_path / "gen")
    res = run(ref, p, variant, seed=0)
    assert res.F.min() >= -1.0 and res.F.max() <= 1.0
    m = metrics(res, p)
    assert m["saturated_time_s"] > 0
    assert m["peak_force"] == pytest.approx(1.0, abs=1e-12)
    # without the limits the same loop asks for more than 1 N
    free = run(ref, p, variant, seed=0, saturate=False)
    assert np.abs(free.F).max() > 1.0
    # and with the default +-50 N nothing saturates
    assert metrics(run(ref, params, compiled, seed=0), params)["saturated_time_s"] == 0
    # the estimator predicts with the acceleration the saturated forces give
    # (forward dynamics, the generated function apart), not the law's u: at
    # hover the law asks for 0 and 1 N per leg lets the platform sink
    from runtime_py.reference.controller import PythonController
    ctrl = PythonController(CompiledBackend(variant))
    x = np.zeros(ctrl.x.size)
    x[:6] = p.home_pose
    zeros = np.zeros(6)
    status, F, a = ctrl._control(x, (np.asarray(p.home_pose, dtype=float), zeros, zeros))
    assert status == 0 and np.all(F == 1.0)
    sinking = np.asarray(variant.forward_dynamics(x[:6], zeros, F)).ravel()
    np.testing.assert_allclose(a, sinking, rtol=0, atol=1e-9)
    assert sinking[2] < -1.0


# ---------------------------------------------------------------------------
# 7. backends

def test_compiled_and_casadi_backends_agree(params, compiled, model):
    ref = head(dancing(), 100)
    c = simulate(ref, params, CompiledBackend(compiled), SimOptions(seed=3))
    v = simulate(ref, params, CasadiBackend(model), SimOptions(seed=3))
    assert c.backend != v.backend
    for key in ("xi", "xi_hat", "F", "y"):
        np.testing.assert_allclose(getattr(c, key), getattr(v, key), rtol=0, atol=1e-9,
                                   err_msg=key)
    assert c.fk_iterations == v.fk_iterations > 0


def test_reference_sample_time_must_match(params, compiled):
    ref = dancing(dt=0.02)
    with pytest.raises(ValueError, match="sample time"):
        run(head(ref, 10), params, compiled)


# ---------------------------------------------------------------------------
# 8. metrics

METRIC_KEYS = {"e_t_final", "e_t_rms", "e_l_final", "e_l_rms", "peak_force",
               "time_outside_r_t_s", "tracking_rms", "estimation_rms", "sim_wall_s",
               "realtime_factor"}


def test_metrics_recomputed(short_run, params):
    res = short_run
    m = metrics(res, params)
    assert METRIC_KEYS <= set(m)
    assert list(m["tracking_rms"]) == list(STATE_NAMES) == [
        "x", "y", "z", "phi", "theta", "psi", "xd", "yd", "zd", "phid", "thetad", "psid"]
    assert list(m["estimation_rms"]) == list(STATE_NAMES)

    xi_des = np.concatenate([res.q_des, res.qd_des], axis=1)
    e_t = np.sqrt(np.sum((res.xi - xi_des) ** 2, axis=1))
    e_l = np.sqrt(np.sum((res.xi_hat - res.xi) ** 2, axis=1))
    assert m["e_t_final"] == pytest.approx(e_t[-1], rel=1e-12)
    assert m["e_t_rms"] == pytest.approx(np.sqrt(np.mean(e_t ** 2)), rel=1e-12)
    assert m["e_l_final"] == pytest.approx(e_l[-1], rel=1e-12)
    assert m["e_l_rms"] == pytest.approx(np.sqrt(np.mean(e_l ** 2)), rel=1e-12)
    assert m["peak_force"] == pytest.approx(np.max(np.abs(res.F)), rel=1e-15)
    assert m["time_outside_r_t_s"] == pytest.approx(np.sum(e_t > 0.02) * DT, abs=1e-12)
    for i, name in enumerate(STATE_NAMES):
        assert m["tracking_rms"][name] == pytest.approx(
            np.sqrt(np.mean((res.xi[:, i] - xi_des[:, i]) ** 2)), rel=1e-12)
        assert m["estimation_rms"][name] == pytest.approx(
            np.sqrt(np.mean((res.xi_hat[:, i] - res.xi[:, i]) ** 2)), rel=1e-12)
    assert m["sim_wall_s"] == res.sim_wall_s > 0
    assert m["realtime_factor"] == pytest.approx(res.t.size * params.sample_time / res.sim_wall_s)
    assert m["n_samples"] == 250 and m["seed"] == 2
    # the error norms are the ones report.metrics.errors reports
    e_t2, e_l2 = output_metrics.errors(res)
    np.testing.assert_allclose(e_t2, e_t, rtol=1e-13)
    np.testing.assert_allclose(e_l2, e_l, rtol=1e-13)
    table = output_metrics.format_metrics(m)
    assert f"{m['e_t_final']:.5f}" in table and f"{m['e_l_final']:.5f}" in table


# ---------------------------------------------------------------------------
# 9. the command line

def cli(*args, cwd=REPO):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.run([sys.executable, "-m", "runtime_py", *map(str, args)], cwd=cwd,
                          env=env, capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def cli_runs(tmp_path_factory):
    """`sim dancing --seed 1` with plots and JSON, and again with --no-plots."""
    base = tmp_path_factory.mktemp("cli")
    plots, no_plots, json_path = base / "plots", base / "noplots", base / "m" / "metrics.json"
    full = cli("sim", "dancing", "--out", plots, "--json", json_path, "--seed", "1")
    bare = cli("sim", "dancing", "--out", no_plots, "--seed", "1", "--no-plots")
    return {"full": full, "bare": bare, "plots": plots, "no_plots": no_plots, "json": json_path}


PNGS = ("positions.png", "velocities.png", "forces.png", "errors.png")


@pytest.mark.slow
def test_cli_sim_with_plots_and_json(cli_runs, params):
    proc = cli_runs["full"]
    assert proc.returncode == 0, proc.stderr
    assert "e_t" in proc.stdout and "e_l" in proc.stdout
    assert "scenario dancing" in proc.stdout
    out = cli_runs["plots"]
    assert (out / "timeseries.csv").is_file()
    for name in PNGS:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    m = json.loads(cli_runs["json"].read_text())
    assert METRIC_KEYS <= set(m)
    assert set(m["tracking_rms"]) == set(STATE_NAMES) == set(m["estimation_rms"])
    assert m["sim_wall_s"] > 0 and m["realtime_factor"] > 0
    assert m["scenario"] == "dancing" and m["seed"] == 1 and m["n_samples"] == 2001
    # the JSON describes the time series written beside it
    ts = read_timeseries(out / "timeseries.csv")
    assert ts["t"].size == 2001
    e_t = np.linalg.norm(ts["xi"] - np.hstack([ts["q_des"], ts["qd_des"]]), axis=1)
    e_l = np.linalg.norm(ts["xi_hat"] - ts["xi"], axis=1)
    assert m["e_t_final"] == pytest.approx(e_t[-1], rel=1e-12)
    assert m["e_l_rms"] == pytest.approx(np.sqrt(np.mean(e_l ** 2)), rel=1e-12)
    assert m["peak_force"] == pytest.approx(np.abs(ts["F"]).max(), rel=1e-15)


@pytest.mark.slow
def test_cli_matches_in_process_run(cli_runs, params, compiled):
    """The CLI's run is the same computation as simulate() here (same seed)."""
    assert cli_runs["full"].returncode == 0, cli_runs["full"].stderr
    ts = read_timeseries(cli_runs["plots"] / "timeseries.csv")
    res = run(dancing(), params, compiled, seed=1)
    for key in ("xi", "xi_hat", "y", "F"):
        assert np.array_equal(ts[key], getattr(res, key)), key


def test_cli_no_plots(cli_runs):
    proc = cli_runs["bare"]
    assert proc.returncode == 0, proc.stderr
    out = cli_runs["no_plots"]
    assert (out / "timeseries.csv").is_file()
    assert list(out.glob("*.png")) == []
    # same seed, same run
    a = read_timeseries(out / "timeseries.csv")
    b = read_timeseries(cli_runs["plots"] / "timeseries.csv")
    assert np.array_equal(a["y"], b["y"]) and np.array_equal(a["xi"], b["xi"])


def test_cli_bad_csv_exits_2_naming_the_row(tmp_path):
    path, row = _bad_file(tmp_path, "decreasing time")
    out = tmp_path / "out"
    proc = cli("sim", path, "--out", out, "--no-plots")
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    assert f"row {row}:" in proc.stderr, proc.stderr
    errors = [line for line in proc.stderr.splitlines() if not line.startswith("warning:")]
    assert len(errors) == 1 and errors[0].startswith("error:"), proc.stderr
    assert not out.exists()                 # it failed before writing anything


# ---------------------------------------------------------------------------
# gaps found while writing these tests (runtime_py not changed; see the report)

@pytest.mark.parametrize("kind", ["directory", "not utf-8"])
def test_cli_unreadable_trajectory_is_a_clean_error(tmp_path, capsys, kind):
    from runtime_py.cli.main import main

    if kind == "directory":
        target = tmp_path / "adir"
        target.mkdir()
    else:
        target = tmp_path / "latin1.csv"
        target.write_bytes(b"t,x\xe9,y,z,phi,theta,psi\n0,0,0,0.4,0,0,0\n0.01,0,0,0.4,0,0,0\n")
    rc = main(["sim", str(target), "--out", str(tmp_path / "out"), "--no-plots"])
    assert rc == 2
    assert "error:" in capsys.readouterr().err


def test_csv_header_after_blank_line(tmp_path):
    path = tmp_path / "blank_first.csv"
    path.write_text("\nt,x,y,z,phi,theta,psi\n0,0,0,0.4,0,0,0\n0.01,0,0,0.4,0,0,0\n")
    ref = from_csv(path)
    assert ref.t.size == 2 and np.all(ref.q_des[:, 2] == 0.4)


def test_coarse_csv_is_tracked_on_a_heavier_plant(tmp_path):
    """The issue's case in the loop, on another truth than the controller's
    model (the parametric plant of a 50 % heavier platform, --loop c): with
    numpy.gradient's 0.095 m/s velocity reference where the pose holds the
    platform ended 84 mm off in x; now within 2 mm, e_t final below 0.01."""
    from runtime_py.cli.main import main
    src = (REPO / "modelgen" / "default_params.toml").read_text()
    heavy = tmp_path / "heavy.toml"
    heavy.write_text(src.replace("mass = 0.528", "mass = 0.792", 1))
    assert heavy.read_text() != src
    out = tmp_path / "run"
    assert main(["sim", str(_jump_csv(tmp_path)), "--loop", "c", "--controller", "c",
                 "--plant-params", str(heavy), "--no-plots", "--out", str(out),
                 "--json", str(out / "m.json")]) == 0
    m = json.loads((out / "m.json").read_text())
    assert m["plant"].startswith("generated from") and m["e_t_final"] < 0.01
    ts = output_timeseries.read_timeseries(out / "timeseries.csv")
    assert abs(ts["xi"][-1, 0] - 0.05) < 0.002


@pytest.mark.parametrize("rows,slope,curvature", [
    ((0.0, 1.0, 3.0), 4 / 3, 1.0),        # harmonic mean 6 / (3/1 + 3/2); second difference 1
    ((0.0, 1.0, 1.01), 0.015, -0.075),    # harmonic mean 0.0198 cut to 1.5 x 0.01; c to 5 |m|
    ((0.0, 1.0, 0.0), 0.0, -2.0),         # an extremum: slope 0, curvature kept (bound 16)
    ((0.0, 0.0, 1.0), 0.0, 0.0),          # next to a flat stretch: both 0
])
def test_knot_data_follow_the_documented_rule(rows, slope, curvature):
    """The middle knot of three rows at t = 0, 1, 2 s, computed by hand from
    knot_data's docstring; the first and last knot at rest."""
    from runtime_py.sim.scenarios import knot_data
    f = np.tile(np.array(rows)[:, None], (1, 6))
    m, c = knot_data(np.array([0.0, 1.0, 2.0]), f)
    np.testing.assert_allclose(m[1], slope, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(c[1], curvature, rtol=1e-12, atol=1e-15)
    assert not m[[0, 2]].any() and not c[[0, 2]].any()
