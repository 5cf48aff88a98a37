"""Kinematic calibration (issue 20, section 5): `excite --kinematic`, `calibrate`,
the [calibration] table and both runtimes' use of it.

The synthetic logs here are built from the parameter module's own leg-length
function (``modelgen.params.leg_lengths_np``) on a geometry with moved joints and
offset encoders, with seeded noise: independent of the fit's model code. The
end-to-end test runs the generated plant in the C loop with the offset as a
sensor fault (``faults.py``), independent of the calibration code.
"""
from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from modelgen.params import ParameterError, leg_lengths_np, load_params, loads_params
from runtime_py.identify import calibration as cal
from runtime_py.cli.main import main
from runtime_py.report.timeseries import COLUMNS
from runtime_py.contracts import WARN_CHANNEL_ISOLATED

REPO = Path(__file__).resolve().parents[1]
DEFAULT_TEXT = (REPO / "modelgen" / "default_params.toml").read_text()


@pytest.fixture(scope="module")
def params():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_params()


@pytest.fixture(scope="module")
def poses(params):
    return cal.excitation_poses(params, 48)


def _centroid_free(rng, size):
    e = size * rng.standard_normal((6, 3))
    return e - e.mean(axis=0)


def synthetic_log(path, params, poses, offset, d_base=None, d_plat=None, seed=0,
                  noise_scale=1.0, hold_s=cal.HOLD_S):
    """A time series in sim's format of holds at ``poses`` on a platform whose
    joints are the file's plus d_base / d_plat and whose encoders read the true
    length plus ``offset``; the readings carry the [sensors] noise times
    ``noise_scale`` (seeded). Between holds, one sample of a move (another q_des)."""
    rng = np.random.default_rng(seed)
    base = params.base_joints + (0 if d_base is None else d_base)
    plat = params.platform_joints + (0 if d_plat is None else d_plat)
    dt = params.sample_time
    per_hold = int(round(hold_s / dt))
    rows = []
    t = 0.0
    for q in poses:
        for k in range(per_hold + 1):
            row = np.zeros(len(COLUMNS))
            row[0] = t
            y = np.zeros(12)
            y[:6] = leg_lengths_np(base, plat, q) + offset
            y[6:9] = q[3:]
            y[:6] += noise_scale * params.leg_length_std * rng.standard_normal(6)
            y[6:9] += noise_scale * params.euler_angle_std * rng.standard_normal(3)
            row[1:7] = q
            row[25:37] = y
            # the last sample is the move's first (another q_des): the hold ends
            row[37:43] = q if k < per_hold else q + 1e-3
            rows.append(row)
            t += dt
    np.savetxt(path, np.array(rows), fmt="%.17g", delimiter=",", header=",".join(COLUMNS),
               comments="")
    return Path(path)


def _holds(path):
    log = cal.read_log(path)
    return cal.holds_of(log["t"], log["y"], log["q_des"])


# ---- the parameter table ---------------------------------------------------------

def test_calibration_table_is_optional_and_defaults_to_zeros(params):
    assert np.array_equal(params.leg_length_offset, np.zeros(6))
    assert np.array_equal(params.base_joint_correction, np.zeros((6, 3)))


def test_calibration_table_moves_the_joints_and_keeps_the_offsets():
    corr = np.zeros((6, 3))
    corr[2] = [1e-3, -2e-3, 0.5e-3]
    text = DEFAULT_TEXT + (
        "\n[calibration]\nleg_length_offset = [0.003, 0, 0, 0, 0, -0.001]\n"
        "platform_joint_correction = " + str(corr.tolist()) + "\n")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        nominal = loads_params(DEFAULT_TEXT)
        p = loads_params(text)
    assert p.leg_length_offset.tolist() == [0.003, 0, 0, 0, 0, -0.001]
    assert np.allclose(p.platform_joints - nominal.platform_joints, corr, rtol=0, atol=1e-15)
    assert np.array_equal(p.base_joints, nominal.base_joints)


@pytest.mark.parametrize("table, words", [
    ("leg_length_offset = [0.003, 0, 0]", "shape (6,)"),
    ("leg_length_offset = [0.03, 0, 0, 0, 0, 0]", "exceeds 0.02 m"),
    ("base_joint_correction = [[0, 0], [0, 0], [0, 0], [0, 0], [0, 0], [0, 0]]", "shape (6, 3)"),
    ("leg_offset = [0, 0, 0, 0, 0, 0]", "unknown key"),
])
def test_calibration_table_is_validated(table, words):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(ParameterError, match=words.replace("(", r"\(").replace(")", r"\)")):
            loads_params(DEFAULT_TEXT + "\n[calibration]\n" + table + "\n")


@pytest.mark.slow
def test_generator_emits_the_offset_only_when_calibrated(params):
    """Default zeros leave stewart_params.h as it was; an offset adds the array
    and the flag the C runtime reads."""
    from modelgen.codegen import render

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        p = loads_params(DEFAULT_TEXT + "\n[calibration]\nleg_length_offset = "
                         "[0.003, 0, 0, 0, 0, 0]\n")
    default = (REPO / "generated" / "stewart_params.h").read_text()
    assert "STEWART_LEG_LENGTH_OFFSET" not in default
    header = render(p)["stewart_params.h"].decode()
    assert "#define STEWART_HAS_LEG_LENGTH_OFFSET 1" in header
    from runtime_py.native.compiled import read_constants
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        Path(tmp, "stewart_params.h").write_text(header)
        assert read_constants(tmp)["STEWART_LEG_LENGTH_OFFSET"].tolist() == [0.003, 0, 0, 0, 0, 0]


# ---- the excitation ----------------------------------------------------------------

def test_excitation_poses_stay_inside_the_legs_and_span_six_dof(params, poses):
    for q in poses:
        s = leg_lengths_np(params.base_joints, params.platform_joints, q)
        assert s.min() >= params.min_length + cal.LEG_MARGIN - 1e-12
        assert s.max() <= params.max_length - cal.LEG_MARGIN + 1e-12
    spread = poses.max(axis=0) - poses.min(axis=0)
    assert np.all(spread > cal.POSE_SPREAD)          # every coordinate moves over half its box


def test_excite_kinematic_writes_a_scenario_sim_accepts(tmp_path, params, capsys):
    from runtime_py.sim.scenarios import load

    out = tmp_path / "exc.csv"
    assert main(["excite", "--kinematic", "--poses", "20", "--out", str(out)]) == 0
    ref = load(str(out), params.sample_time, params=params)       # inside the workspace
    assert np.abs(ref.qd_des).max(axis=0)[:3].max() <= 0.5 and np.abs(ref.qdd_des).max() < 20
    assert "expected 95 % intervals" in capsys.readouterr().out


@pytest.mark.parametrize("argv, words", [
    (["--leg", "3"], "--leg"), (["--kind", "chirp"], "--kind"),
    (["--hold", "1"], "--hold 1"), (["--out-csv"], None)])
def test_excite_kinematic_refuses_bench_options(tmp_path, argv, words, capsys):
    if words is None:      # the trajectory must be a .csv
        argv, words = [], "the trajectory is a .csv"
        out = tmp_path / "exc.txt"
    else:
        out = tmp_path / "exc.csv"
    assert main(["excite", "--kinematic", "--out", str(out)] + argv) == 2
    err = _errors(capsys)
    assert len(err) == 1 and words in err[0]
    assert not out.exists()


# ---- the fit -------------------------------------------------------------------------

@pytest.mark.slow
def test_offsets_recovered_with_intervals_that_cover(tmp_path, params, poses):
    """An offset on one leg, noise three times [sensors]': the estimates within
    0.3 mm, and the 95 % intervals (scaled by the residual variance) cover the
    truth in at least 90 % of 10 seeds x 6 legs (expected 95 %; binomial 5th
    percentile 52 of 60)."""
    truth = np.array([0.003, 0, 0, 0, 0, 0])
    covered, n = 0, 0
    for seed in range(10):
        log = synthetic_log(tmp_path / f"log{seed}.csv", params, poses, truth, seed=seed,
                            noise_scale=3.0)
        c = cal.fit(_holds(log), params)
        assert 2.0 < c.scale < 4.0
        assert np.abs(c.offset - truth).max() < 0.3e-3 * 3
        covered += int(np.sum(np.abs(c.offset - truth) <= c.offset_ci))
        n += 6
    assert covered >= 52, f"{covered} of {n} intervals cover the true offsets"


def test_offsets_within_0_3_mm_at_the_sensors_noise(tmp_path, params, poses):
    truth = np.array([0.003, 0, 0, 0, 0, 0])
    c = cal.fit(_holds(synthetic_log(tmp_path / "log.csv", params, poses, truth)), params)
    assert np.abs(c.offset - truth).max() < 0.3e-3
    assert c.scale < 1.5


@pytest.mark.slow
def test_joint_errors_fitted_with_covering_intervals(tmp_path, params, poses):
    """--joints all: centroid-free joint errors of 1 mm and offsets on every leg;
    the estimates and their intervals cover the truth (90 % of 42 coordinates
    and offsets per seed, two seeds), and the offsets-only fit does not explain
    the log (residuals above NOISE_WARNING)."""
    rng = np.random.default_rng(7)
    d_base, d_plat = _centroid_free(rng, 1e-3), _centroid_free(rng, 1e-3)
    truth = 1e-3 * np.array([3.0, -1.0, 0.5, 0.0, 2.0, -0.5])
    for seed in (0, 1):
        log = synthetic_log(tmp_path / f"j{seed}.csv", params, poses, truth, d_base, d_plat,
                            seed=seed)
        c = cal.fit(_holds(log), params, "all")
        hits = (np.sum(np.abs(c.offset - truth) <= c.offset_ci)
                + np.sum(np.abs(c.base_correction - d_base) <= c.base_correction_ci)
                + np.sum(np.abs(c.platform_correction - d_plat) <= c.platform_correction_ci))
        assert hits >= 0.9 * 42, f"seed {seed}: {hits} of 42 intervals cover"
        assert abs(c.base_correction.sum(axis=0)).max() < 1e-12      # the gauge held
    plain = cal.fit(_holds(log), params, "none")
    assert plain.scale > cal.NOISE_WARNING


# ---- the command: results, garbage, atomic fragment -----------------------------------

def test_calibrate_writes_a_fragment_the_params_accept(tmp_path, params, poses, capsys):
    truth = np.array([0.0, 0.0, -0.002, 0.0, 0.0, 0.0])
    log = synthetic_log(tmp_path / "log.csv", params, poses, truth)
    out = tmp_path / "cal.toml"
    assert main(["calibrate", str(log), "--out", str(out)]) == 0
    text = out.read_text()
    assert "[calibration]" in text
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        p = loads_params(cal.merge_fragment(DEFAULT_TEXT, text))
        again = loads_params(cal.merge_fragment(cal.merge_fragment(DEFAULT_TEXT, text), text))
    assert np.abs(p.leg_length_offset - truth).max() < 0.3e-3
    assert np.array_equal(again.leg_length_offset, p.leg_length_offset)
    shown = capsys.readouterr().out
    assert "+- " in shown and "residual RMS" in shown


def _errors(capsys) -> list[str]:
    """stderr's lines but the parameter file's warnings (the shipped inertia's)."""
    return [line for line in capsys.readouterr().err.splitlines()
            if line and not line.startswith("warning: default_params.toml")]


@pytest.mark.parametrize("case", ["missing", "not-a-series", "too-few", "same-pose", "noise"])
def test_calibrate_refuses_garbage_and_keeps_the_old_fragment(case, tmp_path, params, poses,
                                                               capsys):
    out = tmp_path / "cal.toml"
    out.write_text("# an earlier fragment\n")
    log = tmp_path / "log.csv"
    expected = cal.EXIT_USAGE
    if case == "not-a-series":
        log.write_text("t,x\n0,1\n")
    elif case == "too-few":
        synthetic_log(log, params, poses[:5], np.zeros(6))
    elif case == "same-pose":            # every hold at one pose: rank-deficient
        synthetic_log(log, params, np.repeat(poses[:1], 20, axis=0), np.zeros(6))
        expected = cal.EXIT_FIT
    elif case == "noise":                # readings that are no platform at rest
        synthetic_log(log, params, poses, np.zeros(6), noise_scale=300.0)
        expected = cal.EXIT_FIT
    rc = main(["calibrate", str(log), "--out", str(out)])
    err = _errors(capsys)
    assert rc == expected, err
    assert len(err) == 1 and err[0].startswith("error: ")
    assert {"missing": "no such log", "not-a-series": "header is not the time-series",
            "too-few": "needs at least", "same-pose": "rank-deficient",
            "noise": "times the sensors' noise"}[case] in err[0]
    assert out.read_text() == "# an earlier fragment\n"
    assert not list(tmp_path.glob(".cal.toml*"))


def test_fragment_write_is_atomic(tmp_path, monkeypatch):
    """A failure while writing leaves the existing fragment whole."""
    out = tmp_path / "cal.toml"
    out.write_text("old\n")

    def broken(tmp):
        Path(tmp).write_text("half")
        raise OSError("disk full")
    with pytest.raises(OSError):
        cal.atomic_write(out, broken)
    assert out.read_text() == "old\n"
    assert [p.name for p in tmp_path.iterdir()] == ["cal.toml"]


# ---- end to end: the generated plant with a 3 mm offset, both runtimes -------------------

FAULT = "imu-bias,channel=s1,value=0.003,d=1000"      # encoder 1 reads 3 mm long, all run


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    """excite --kinematic -> sim (C loop, the generated plant, encoder 1 offset by
    3 mm as a sensor fault) -> calibrate -> the parameter file with the fragment
    and its generated code: (params, generated folder, fitted Calibration)."""
    from modelgen import codegen

    out = tmp_path_factory.mktemp("calib")
    exc = out / "exc.csv"
    assert main(["excite", "--kinematic", "--out", str(exc)]) == 0
    assert main(["sim", str(exc), "--loop", "c", "--no-plots", "--fault", FAULT,
                 "--out", str(out / "run")]) == 0
    frag = out / "cal.toml"
    assert main(["calibrate", str(out / "run" / "timeseries.csv"), "--out", str(frag)]) == 0
    path = out / "calibrated.toml"
    path.write_text(cal.merge_fragment(DEFAULT_TEXT, frag.read_text()))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        p = load_params(path)
    codegen.generate(p, out / "gen")
    return path, out / "gen", p


def _e_t_final(tmp_path, argv):
    """e_t final and the status counts of "step" on the offset plant."""
    import json

    m = tmp_path / "m.json"
    assert main(["sim", "step", "--loop", "c", "--no-plots", "--fault", FAULT.replace("1000", "60"),
                 "--out", str(tmp_path / "r"), "--json", str(m)] + argv) == 0
    data = json.loads(m.read_text())
    return data["e_t_final"], data["status_counts"]


@pytest.mark.slow
def test_offset_found_within_0_3_mm_and_e_t_final_below_0_005(calibrated, tmp_path):
    """The issue's number: the offset within 0.3 mm after `calibrate`, and "step"
    on the offset plant ends at e_t <= 0.005 with the calibrated parameters at
    status 0 throughout. Uncalibrated, the offset is not silent: the drift test
    isolates the leg in its first 2 s and keeps it out (WARN_CHANNEL_ISOLATED; it ended at e_t 0.020
    at status 0 before the drift test)."""
    path, gen, p = calibrated
    assert abs(p.leg_length_offset[0] - 0.003) < 0.3e-3
    assert np.abs(p.leg_length_offset[1:]).max() < 0.3e-3
    before, before_counts = _e_t_final(tmp_path / "before", [])
    after, after_counts = _e_t_final(tmp_path / "after", ["--params", str(path), "--generated", str(gen)])
    assert set(before_counts) == {"0", str(WARN_CHANNEL_ISOLATED)}   # isolated, kept out
    assert before_counts["0"] <= 200                                # within 2 s
    assert before <= 0.02
    assert after_counts == {"0": 6001}
    assert after <= 0.005


@pytest.mark.slow
def test_both_runtimes_use_the_calibration_alike(calibrated):
    """Python and C controllers on the calibrated code, the offset plant: the
    same status every sample, forces and estimates within 1e-9 (parity), and
    the estimate is that of calibrated readings (x within 1 mm, where the
    uncalibrated filter is 3-6 mm off)."""
    from runtime_py.sim import scenarios
    from runtime_py.native.compiled import CompiledModel
    from runtime_py.sim.faults import FaultSchedule, parse_fault
    from runtime_py.sim.backends import CompiledBackend
    from runtime_py.sim.loop import simulate
    from runtime_py.sim.options import SimOptions

    path, gen, p = calibrated
    backend = CompiledBackend(CompiledModel(gen))
    ref = scenarios.load("step", p.sample_time)
    n = int(round(15 / p.sample_time)) + 1
    ref = scenarios.Reference(ref.name, ref.t[:n], ref.q_des[:n], ref.qd_des[:n],
                              ref.qdd_des[:n], ref.xi0)
    runs = {}
    for controller in ("python", "c"):
        faults = FaultSchedule([parse_fault(FAULT, p.sample_time)], n, p.sample_time)
        runs[controller] = simulate(ref, p, backend, SimOptions(controller=controller, seed=0),
                                    faults=faults)
    py, c = runs["python"], runs["c"]
    assert np.array_equal(py.status, c.status)
    assert np.abs(py.F - c.F).max() < 1e-9
    assert np.abs(py.xi_hat - c.xi_hat).max() < 1e-9
    assert np.abs(py.xi_hat[-100:, :3] - py.xi[-100:, :3]).max() < 1e-3
