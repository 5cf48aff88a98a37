"""Identification of a leg's drive from bench logs (runtime_py/identify/fit.py).

The synthetic logs come from the bench model with known parameters (the
defaults perturbed by 15-20 %, a viscous friction of 8 % of the back-EMF
damping, a pot calibration inside the ADC's range), integrated with 4x the
fit's sub-steps, with the default pot noise (2 mV) and the 12-bit ADC's
quantization. The bench model itself is checked against scipy's solve_ivp on
an independent transcription of the drive's equations.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from modelgen.params import DEFAULT_PARAMS_PATH, loads_params
from modelgen import bench_model as bench
from runtime_py.identify import excitation
from runtime_py.identify import fit as idf
from runtime_py.identify import io
from runtime_py.cli.main import main as runtime_main


@pytest.fixture(scope="module")
def nominal(params):
    return replace(params.drive, model="p16")


@pytest.fixture(scope="module")
def truth(nominal):
    """The leg the synthetic logs are made of: every identifiable value off the file's."""
    d = nominal
    return replace(d, torque_constant=d.torque_constant * 1.15,
                   rotor_inertia=d.rotor_inertia * 0.8,
                   coulomb_friction=d.coulomb_friction * 1.2, bridge_drop=d.bridge_drop * 0.85,
                   viscous_friction=4e-7,      # 8 % of K_t^2 / R (the file says 0)
                   efficiency_driving=0.6, efficiency_backdriven=0.36,
                   pot_gain=24.0, pot_offset=0.1 - 24.0 * 0.27)   # 0.1-4.9 V over the stroke


# ---------------------------------------------------------------- the model
def _rhs(d, s, v, duty, f_load, s_min, s_max):
    """The bench's s_ddot, transcribed from modelgen/drive.py's equations in plain math."""
    g = 2 * math.pi * d.gear_ratio / d.screw_lead
    x, m = d.torque_constant * g, d.rotor_inertia * g ** 2
    e = duty * d.supply_voltage - x * v
    v0, eps = d.bridge_drop, d.bridge_smoothing_voltage
    dz = e - 0.5 * (math.hypot(e + v0, eps) - math.hypot(e - v0, eps))
    f_motor = x * dz / (d.motor_resistance + d.bridge_resistance)
    friction = d.viscous_friction * g ** 2 * v + d.coulomb_friction * g * math.tanh(
        v / d.friction_smoothing_speed)

    def ramp(y, r=1e-4):
        return 0.0 if y <= 0 else (y * y / (2 * r) if y < r else y - r / 2)
    lam = d.end_stop_damping
    f_stop = d.end_stop_stiffness * (ramp(s_min - s) * (1 - lam * v) - ramp(s - s_max) * (1 + lam * v))
    f_rod = f_load - f_stop                    # the leg's force on its load
    w = 0.5 * (1 + math.tanh(f_rod * v / d.power_smoothing))     # by the load's power
    k = w / d.efficiency_driving + (1 - w) * d.efficiency_backdriven
    return (f_motor - friction - k * f_rod) / m


@pytest.mark.slow
@pytest.mark.parametrize("f_load", [0.0, 8.0])
def test_the_bench_model_against_solve_ivp(params, truth, f_load):
    """RK4 with 20 sub-steps (refined where stiff) against Radau at rtol 1e-10,
    sample by sample (zero-order hold), through the retracted end stop."""
    from scipy.integrate import solve_ivp

    s_min, s_max = params.min_length, params.max_length
    duty = np.concatenate([np.zeros(20), np.full(100, -0.6), np.zeros(50), np.full(30, 0.8),
                           np.full(30, 0.4), np.zeros(30), np.full(40, -0.3)])
    dt = 0.01
    t = np.arange(duty.size) * dt
    x = np.array([0.275, 0.0])
    ref = [x]
    for k in range(t.size - 1):
        sol = solve_ivp(lambda _, z: [z[1], _rhs(truth, z[0], z[1], duty[k], f_load, s_min,
                                                 s_max)],
                        (t[k], t[k + 1]), x, method="Radau", rtol=1e-10, atol=1e-13)
        x = sol.y[:, -1]
        ref.append(x)
    ref = np.array(ref)
    assert ref[:, 0].min() < s_min - 1e-4          # it did press into the end stop
    sim = bench.simulate_bench(truth, s_min, s_max, t, duty, 0.275, f_load)
    # measured: 5.1e-7 m unloaded (leaving the end stop, where the load's power
    # switches the efficiency within microseconds), far below the ADC's 54 um
    err_s = np.abs(sim["s"] - ref[:, 0]).max()
    err_v = np.abs(sim["s_dot"] - ref[:, 1]).max()
    print(f"bench model vs Radau, F_load {f_load} N: {err_s:.2g} m, {err_v:.2g} m/s")
    assert err_s < 1e-6
    assert err_v < 2e-5


def test_the_sensitivities_against_finite_differences(params, truth):
    s_min, s_max = params.min_length, params.max_length
    t = np.arange(300) * 0.01
    duty = np.where(t < 1, 0.7, np.where(t < 2, -0.4, 0.2))
    sim = bench.simulate_bench(truth, s_min, s_max, t, duty, 0.35, 8.0, sensitivities=True)
    for j, name in enumerate(bench.SENSITIVE):
        v = getattr(truth, name)
        h = 1e-4 * abs(v)
        sp = bench.simulate_bench(replace(truth, **{name: v + h}), s_min, s_max, t, duty, 0.35, 8.0)
        sn = bench.simulate_bench(replace(truth, **{name: v - h}), s_min, s_max, t, duty, 0.35, 8.0)
        fd = (sp["s"] - sn["s"]) / (2 * h)
        assert np.abs(fd - sim["S"][:, 0, j]).max() <= 1e-4 * np.abs(fd).max(), name


# ---------------------------------------------------------------- the excitation
@pytest.mark.slow
@pytest.mark.parametrize("kind", ["steps", "ramps", "chirp", "all"])
def test_the_excitation_stays_inside_the_stroke(params, nominal, kind):
    """On the file's nominal leg, started at mid-stroke: the identification
    segments keep 15 % of the stroke from both end stops; the sweep of "all"
    rests against both (from any start) and then leaves them for good."""
    s_min, s_max = params.min_length, params.max_length
    margin = 0.15 * (s_max - s_min)
    t, duty = excitation.excitation(kind, params=params)
    assert np.all(np.abs(duty) <= 1) and duty[0] == 0 and duty[-1] == 0
    assert np.allclose(np.diff(t), params.sample_time)
    for start in ([0.5 * (s_min + s_max)] if kind != "all" else [0.37, 0.28, 0.46]):
        s = bench.simulate_bench(nominal, s_min, s_max, t, duty, start)["s"]
        if kind == "all":
            assert s.min() < s_min and s.max() > s_max              # both stops reached
            last = np.nonzero((s < s_min + 1e-3) | (s > s_max - 1e-3))[0][-1]
            back = last + np.nonzero(np.abs(s[last:] - 0.5 * (s_min + s_max)) < 0.002)[0][0]
            s = s[back:]                                # back at mid-stroke after the sweep
            assert s.size > 0.4 * t.size
        assert s.min() > s_min + margin and s.max() < s_max - margin, start


@pytest.mark.slow
def test_an_excitation_that_would_leave_the_stroke_is_refused(params):
    with pytest.raises(io.LogError, match="closer than 15% of the stroke"):
        excitation.excitation("steps", amplitude=1.0, duration=80.0, params=params)
    with pytest.raises(io.LogError, match="amplitude"):
        excitation.excitation("steps", amplitude=1.5, params=params)
    t, duty = excitation.excitation("all", params=params, f_load=8.0)       # recentred under a load
    assert t[-1] > 60


# ---------------------------------------------------------------- the fit
def _log(params, truth, kind="all", f_load=0.0, seed=0, s0=0.31):
    t, duty = excitation.excitation(kind, params=params, f_load=f_load)
    y = excitation.synthetic_log(t, duty, truth, params.min_length, params.max_length, s0,
                          f_load=f_load, seed=seed)
    return t, duty, y


def _check(result, truth, tolerances):
    for name, tol in tolerances.items():
        e = result.estimate(name)
        true = getattr(truth, name)
        assert e.status in ("fitted", "sweep"), name
        assert abs(e.value - true) <= tol * abs(true), (name, e.value, true)
        assert abs(e.value - true) <= e.ci, (name, e.value, e.ci, true)    # the 95 % interval


@pytest.mark.slow
def test_the_fit_recovers_the_unloaded_leg(params, truth):
    """Unloaded, the log determines X, m_r, V_0 and the pot to ~1 %; F_c and c
    only through the short coasting phases (95 % intervals ~5 % and ~10 %: they
    trade off with V_0 and with the back-EMF damping). Tolerances per parameter
    (measured errors, seed 1): X 0.3 %, m_r 0.04 %, F_c 0.9 %, c 2.9 %,
    V_0 0.3 %, gain 0.05 %, offset 0.07 %. Over seeds 0-7 the largest errors
    were 0.8, 1.6, 4.3, 10, 1.6, 0.05, 0.07 % and the 95 % intervals missed 3 of
    56 values."""
    t, duty, y = _log(params, truth, seed=1)
    r = idf.identify(t, duty, y, params)
    _check(r, truth, {"torque_constant": 0.02, "rotor_inertia": 0.04, "coulomb_friction": 0.05,
                      "viscous_friction": 0.15, "bridge_drop": 0.04, "pot_gain": 0.005,
                      "pot_offset": 0.005})
    # unidentifiable without a load, and R always: held at the file's values
    for name in ("efficiency_driving", "efficiency_backdriven", "motor_resistance",
                 "bridge_resistance", "supply_voltage", "gear_ratio", "screw_lead"):
        e = r.estimate(name)
        assert e.status == "held" and e.value == getattr(params.drive, name), name
        assert name in r.held
    assert any("efficiency_driving, efficiency_backdriven held" in n for n in r.notes)
    assert r.estimate("pot_gain").status == "sweep" and r.calibration is not None
    assert 0.0019 < r.rms_v < 0.0021 and r.fit_percent > 99
    assert abs(r.estimate("pot_noise_std").value - truth.pot_noise_std) < 1e-4
    assert r.nfev < 30 and r.converged
    assert r.not_identified() == []           # a bench log identifies the drive


@pytest.mark.slow
def test_the_fit_recovers_the_loaded_leg(params, truth):
    """With a known 8 N load (0.8 kg hanging) the efficiencies are identifiable
    too, and the load's asymmetry pins F_c and c: every value within 2 % but
    eta_b (the load drives the motor only in short phases; 95 % interval ~6 %).
    Measured (seed 0): largest error 1.5 % (F_c), eta_b 2.7 %."""
    t, duty, y = _log(params, truth, f_load=8.0, seed=0, s0=0.4)
    # the friction as the unloaded fit gave it, in the parameter file
    unloaded = params.replace(drive=replace(params.drive, coulomb_friction=truth.coulomb_friction,
                                            viscous_friction=truth.viscous_friction))
    r = idf.identify(t, duty, y, unloaded, f_load=8.0)
    _check(r, truth, {"torque_constant": 0.005, "rotor_inertia": 0.02, "bridge_drop": 0.01,
                      "efficiency_driving": 0.02, "efficiency_backdriven": 0.05,
                      "pot_gain": 0.005, "pot_offset": 0.005})
    assert "efficiency_driving" not in r.held
    assert "coulomb_friction" in r.held and "viscous_friction" in r.held


@pytest.mark.slow
def test_without_a_sweep_the_pot_is_held(params, nominal, truth):
    """A log of steps alone cannot scale lengths: the pot is the file's, and said so."""
    leg = replace(truth, pot_gain=nominal.pot_gain, pot_offset=nominal.pot_offset)
    t, duty = excitation.excitation("steps", params=params)
    y = excitation.synthetic_log(t, duty, leg, params.min_length, params.max_length, 0.37, seed=2)
    r = idf.identify(t, duty, y, params, leg=4)
    assert r.estimate("pot_gain").status == "held" and r.calibration is None
    assert r.fit_start == 0 and "pot_gain" in r.held
    assert any("no end-stop sweep" in n for n in r.notes)
    assert abs(r.estimate("torque_constant").value / truth.torque_constant - 1) < 0.03


def test_end_stops_on_the_adcs_rails_cannot_calibrate(params, nominal, truth):
    """A calibration that maps the stroke onto exactly 0-5 V: at rest against a
    stop the ADC reads a rail, which tells nothing."""
    gain = 5.0 / (params.max_length - params.min_length)
    leg = replace(truth, pot_gain=gain, pot_offset=-gain * params.min_length)
    t, duty = excitation.excitation("sweep", params=params)
    y = excitation.synthetic_log(t, duty, leg, params.min_length, params.max_length, 0.37)
    cal, why = idf.pot_calibration(t, duty, y, nominal, params.min_length, params.max_length)
    assert cal is None and "rails" in why
    y = excitation.synthetic_log(t, duty, truth, params.min_length, params.max_length, 0.37)
    cal, why = idf.pot_calibration(t, duty, y, nominal, params.min_length, params.max_length)
    assert cal is not None and abs(cal.gain - truth.pot_gain) <= cal.gain_ci


# ---------------------------------------------------------------- the command line
def _read_csv(path):
    lines = [ln for ln in Path(path).read_text().splitlines() if not ln.startswith("#")]
    assert lines[0] == "t,duty"
    return np.loadtxt(lines[1:], delimiter=",", ndmin=2).T


@pytest.mark.slow
def test_the_command_line_round_trip(tmp_path, params, truth, capsys):
    """excite -> (the board: a synthetic log with extra columns) -> identify ->
    a fragment that parses and loads into the parameter file."""
    exc = tmp_path / "excite.csv"
    assert runtime_main(["excite", "--out", str(exc), "--leg", "2"]) == 0
    assert exc.read_text().startswith("# stewart-codegen provenance:")
    assert "leg=2" in exc.read_text().splitlines()[0]
    t, duty = _read_csv(exc)
    y = excitation.synthetic_log(t, duty, truth, params.min_length, params.max_length, 0.33, seed=5)
    log = tmp_path / "leg2.csv"
    rows = [f"{a:.17g},{b:.17g},{c:.17g},{k}" for k, (a, b, c) in enumerate(zip(t, duty, y))]
    provenance = exc.read_text().splitlines()[0]       # the board may keep it: skipped
    log.write_text(provenance + "\nt,duty,pot_voltage,k\n" + "\n".join(rows) + "\n")
    frag, png = tmp_path / "frag.toml", tmp_path / "fit.png"
    capsys.readouterr()
    assert runtime_main(["identify", str(log), "--leg", "2", "--out", str(frag),
                         "--plot", str(png)]) == 0
    out = capsys.readouterr().out
    for word in ("torque_constant", "fitted", "held (parameter file)", "RMS residual",
                 "fitted (end-stop sweep)"):
        assert word in out
    assert png.stat().st_size > 20_000
    text = frag.read_text()
    assert "leg 2" in text and "held at the values of" in text and "RMS residual" in text
    table = tomllib.loads(text)["actuators"]
    merged = loads_params(io.merge_fragment(DEFAULT_PARAMS_PATH.read_text(), text))
    assert merged.drive.model == "p16"
    for key, value in table.items():
        assert getattr(merged.drive, key) == value, key
    assert abs(merged.drive.torque_constant / truth.torque_constant - 1) < 0.02
    assert merged.drive.motor_resistance == params.drive.motor_resistance
    # merging again replaces the section instead of adding a second one
    twice = io.merge_fragment(io.merge_fragment(DEFAULT_PARAMS_PATH.read_text(), text), text)
    assert twice.count("\n[actuators]\n") == 1 and twice.count(io.FRAGMENT_MARK) == 1
    assert loads_params(twice).drive == merged.drive


def _one_error(capsys, code):
    cap = capsys.readouterr()
    lines = [ln for ln in cap.err.splitlines() if not ln.startswith("warning:")]
    assert code == 2, cap
    assert len(lines) == 1 and lines[0].startswith("error: "), cap.err
    assert "Traceback" not in cap.err
    return lines[0]


def _good_rows(n=300):
    return [f"{0.01 * k:.2f},{0.5 if 50 < k < 150 else 0.0},{2.5 + 0.001 * k:.4f}"
            for k in range(n)]


@pytest.mark.parametrize("case,fragment", [
    ("missing", "No such file"),
    ("no column", "no column 'pot_voltage'"),
    ("not a number", "row 42: duty is not a number: 'x'"),
    ("short", "the fit needs at least 200"),
    ("time back", "row 101: time does not increase"),
    ("duty range", "row 11: duty 1.5 is outside [-1, 1]"),
    ("folder", "is a folder"),
    ("flat", "the leg hardly moves"),
    ("plot format", "matplotlib cannot write .xyz"),
])
def test_bad_logs_give_one_error_line(tmp_path, capsys, case, fragment):
    rows = _good_rows()
    header = "t,duty,pot_voltage"
    if case == "no column":
        header = "t,duty,pot"
    elif case == "not a number":
        rows[40] = "0.40,x,2.5"
    elif case == "short":
        rows = rows[:50]
    elif case == "time back":
        rows[99] = "0.50,0,2.5"
    elif case == "duty range":
        rows[9] = "0.09,1.5,2.5"
    elif case == "flat":
        rows = [f"{0.01 * k:.2f},0,2.5" for k in range(300)]
    log = tmp_path / "log.csv"
    if case != "missing":
        log.write_text(header + "\n" + "\n".join(rows) + "\n")
    target = tmp_path if case == "folder" else log
    plot = ["--plot", str(tmp_path / "p.xyz")] if case == "plot format" else []
    line = _one_error(capsys, runtime_main(["identify", str(target), "--out",
                                            str(tmp_path / "f.toml")] + plot))
    assert fragment in line, line
    assert not (tmp_path / "f.toml").exists()


def test_bad_excite_options_give_one_error_line(tmp_path, capsys):
    line = _one_error(capsys, runtime_main(["excite", "--out", str(tmp_path / "e.csv"),
                                            "--amplitude", "0"]))
    assert "amplitude" in line
    line = _one_error(capsys, runtime_main(["excite", "--out", str(tmp_path),
                                            "--kind", "steps"]))
    assert "is a folder" in line
    line = _one_error(capsys, runtime_main(["excite", "--out", str(tmp_path / "e.csv"),
                                            "--kind", "steps", "--amplitude", "1",
                                            "--duration", "80"]))
    assert "closer than 15% of the stroke" in line
    assert not (tmp_path / "e.csv").exists()


def test_random_data_identifies_nothing_and_writes_no_fragment(tmp_path, capsys):
    """Random t, duty, pot data fitted "successfully" (exit 0, 95 % intervals of
    +-750 to 100,000 %, a fragment saying "paste this"): now exit 1, one error line
    naming the fit and the widest intervals, the old fragment untouched."""
    rng = np.random.default_rng(0)
    t = np.arange(3000) * 0.01
    rows = [f"{a:.2f},{d:.4f},{v:.4f}" for a, d, v in
            zip(t, rng.uniform(-1, 1, t.size), rng.uniform(0, 5, t.size))]
    log = tmp_path / "random.csv"
    log.write_text("t,duty,pot_voltage\n" + "\n".join(rows) + "\n")
    frag = tmp_path / "f.toml"
    frag.write_text("# the fragment of a good fit, kept\n")
    assert runtime_main(["identify", str(log), "--out", str(frag)]) == 1
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error:")]
    assert len(err) == 1 and "does not identify leg 1's drive" in err[0], err
    assert "at least 80 % needed" in err[0] and "torque_constant +- " in err[0]
    assert frag.read_text() == "# the fragment of a good fit, kept\n"


def test_a_failed_write_keeps_the_old_fragment(tmp_path, monkeypatch):
    target = tmp_path / "frag.toml"
    target.write_text("mine")

    def broken(self, text, **kw):
        Path.write_bytes(self, text[:10].encode())
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(Path, "write_text", broken)
    with pytest.raises(OSError):
        io.write_fragment(target, "[actuators]\nmodel = 'p16'\n")
    monkeypatch.undo()
    assert target.read_text() == "mine"
    assert [p.name for p in tmp_path.iterdir()] == ["frag.toml"]
