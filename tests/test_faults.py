"""Faults on demand (``--fault``), a plant of other parameters (``--plant-params``)
and the study commands: issue 9.

Every fault's effect is checked against an independent expectation: the
measurement noise of a run is y - h(xi) with h the generated sensor model at
the recorded true state, so a sensor fault must leave that noise equal to a
fault-free run's (same seed) outside its window and change it exactly as
specified inside."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from runtime_py.sim import scenarios
from runtime_py.contracts import WARN_GATED, WARN_MEASUREMENT_LATE, WARN_MEASUREMENT_NONFINITE
from runtime_py.cli.main import main
from runtime_py.sim.faults import CHANNELS, KINDS, FaultSchedule, parse_fault, schedule
from runtime_py.sim.plants import DrivenPlant, GeneratedPlant
from runtime_py.sim.backends import CompiledBackend
from runtime_py.sim.loop import simulate
from runtime_py.sim.options import SimOptions

from test_cli_errors import assert_one_error

REPO = Path(__file__).resolve().parent.parent
DT = 0.01
N = 300          # samples of the head of "step": 3 s


# ---- parsing -------------------------------------------------------------------

@pytest.mark.parametrize("spec,window,channels,value", [
    ("imu-dropout,t=1,d=0.5", (100, 150), (6, 7, 8, 9, 10, 11), None),
    ("gyro-dropout,t=0.2,d=0.05", (20, 25), (9, 10, 11), None),
    ("encoder-dropout,leg=2,t=1,d=0.1", (100, 110), (1,), None),
    ("encoder-spike,t=2,leg=3,value=0.05", (200, 201), (2,), 0.05),
    ("encoder-stuck,t=1.5,d=0.5,leg=6", (150, 200), (5,), None),
    ("imu-bias,t=1.2,d=0.03,channel=wx,value=30", (120, 123), (9,), 30.0),
    ("imu-bias,channel=s4,value=-0.001", (0, 1), (3,), -0.001),
    ("stuck,channel=theta,t=1", (100, 101), (7,), None),
    ("gyro-stuck,t=1,d=1", (100, 200), (9, 10, 11), None),
    ("set,channel=wx,value=35,t=1,d=0.03", (100, 103), (9,), 35.0),
    ("noise-scale,value=5", (0, N), tuple(range(12)), 5.0),
    ("noise-scale,value=5,t=1,d=1", (100, 200), tuple(range(12)), 5.0),
    ("force-loss,leg=4,value=0.5", (0, N), (), 0.5),
    ("delay,value=1", (0, N), tuple(range(12)), 1.0),
    ("delay,value=5,group=imu", (0, N), (6, 7, 8, 9, 10, 11), 5.0),
    ("delay,value=2,group=legs,t=1", (100, N), (0, 1, 2, 3, 4, 5), 2.0),
    (" imu-dropout , t=1 , d=10 ", (100, N), (6, 7, 8, 9, 10, 11), None),   # clipped to the run
])
def test_good_specs_parse_to_their_window_and_channels(spec, window, channels, value):
    f = parse_fault(spec, DT)
    assert f.window(N, DT) == window
    assert f.channels == channels and f.value == value
    assert " " not in f.spec


def test_force_loss_names_its_leg_zero_based():
    assert parse_fault("force-loss,leg=4,value=0.5", DT).leg == 3


@pytest.mark.parametrize("spec,fragment", [
    ("imu-droput,t=1", "unknown fault 'imu-droput'"),
    ("", "known are imu-dropout, gyro-dropout"),
    ("imu-dropout,tt=1", "unknown key 'tt'"),
    ("imu-dropout,t", "'t' is not key=value"),
    ("imu-dropout,t=", "'t=' is not key=value"),
    ("imu-dropout,t=1,t=2", "t given twice"),
    ("imu-dropout,leg=2", "imu-dropout takes no leg"),
    ("encoder-spike,leg=3", "encoder-spike needs value="),
    ("encoder-dropout,t=1", "encoder-dropout needs leg="),
    ("encoder-dropout,leg=7", "leg must be 1 to 6, not 7"),
    ("encoder-dropout,leg=0", "leg must be 1 to 6"),
    ("encoder-dropout,leg=2.0", "leg must be 1 to 6"),
    ("imu-bias,channel=vx,value=1", "unknown channel 'vx'"),
    ("imu-bias,channel=wx,value=abc", "value=abc is not a finite number"),
    ("imu-bias,channel=wx,value=nan", "value=nan is not a finite number"),
    ("imu-dropout,t=-1", "t must be >= 0"),
    ("imu-dropout,d=0", "d must be > 0"),
    ("noise-scale,value=-1", "value must be >= 0"),
    ("force-loss,leg=1,value=-0.5", "value must be >= 0"),
    ("delay,value=1.5", "an integer >= 0"),
    ("delay,value=1,group=gps", "unknown group 'gps' (groups: legs, imu)"),
    ("imu-dropout,group=imu", "imu-dropout takes no group"),
    ("delay,value=1,group=imu,group=legs", "group given twice"),
])
def test_bad_specs_are_refused_naming_the_problem(spec, fragment):
    with pytest.raises(ValueError) as exc:
        parse_fault(spec, DT)
    assert fragment in str(exc.value)


def test_a_fault_after_the_run_is_refused():
    with pytest.raises(ValueError, match="after the run's end"):
        FaultSchedule([parse_fault("imu-dropout,t=5", DT)], N, DT)


def test_every_fault_kind_and_channel_is_known():
    assert len(CHANNELS) == 12 and {"imu-dropout", "gyro-dropout", "encoder-dropout",
                                    "encoder-spike", "encoder-stuck", "imu-bias", "set",
                                    "noise-scale", "force-loss", "delay"} <= set(KINDS)


# ---- the schedule on its own ---------------------------------------------------

def _stream(sched, y_true, noise):
    """The measurements a schedule gives for (n, 12) noise-free readings and noise."""
    out = np.empty_like(y_true)
    for k in range(y_true.shape[0]):
        y = y_true[k] + noise[k]
        sched.sensors(k, y, y_true[k])
        out[k] = y
    return out


def test_delay_and_noise_scale_compose_as_documented():
    rng = np.random.default_rng(1)
    y_true, noise = rng.standard_normal((20, 12)), rng.standard_normal((20, 12))
    got = _stream(schedule(["delay,value=2", "noise-scale,value=3"], 20, DT), y_true, noise)
    scaled = y_true + 3 * noise
    np.testing.assert_allclose(got[2:], scaled[:-2], rtol=0, atol=1e-12)
    assert np.isnan(got[:2]).all()          # nothing has arrived yet: no reading, not sample 0's


def test_a_delayed_group_gives_no_reading_until_its_first_late_one_arrives():
    """delay,value=3,group=imu: the IMU channels are NaN (dropped) at k < 3, then
    the reading of k - 3; the legs as taken; the ages (legs, imu) are (0, 3)
    throughout (the first reading repeated would be a stuck channel to the
    stuck test, and its age would not be 3)."""
    rng = np.random.default_rng(2)
    y_true, noise = rng.standard_normal((12, 12)), rng.standard_normal((12, 12))
    sched = schedule(["delay,value=3,group=imu"], 12, DT)
    got = _stream(sched, y_true, noise)
    y = y_true + noise
    assert np.isnan(got[:3, 6:]).all()
    np.testing.assert_array_equal(got[3:, 6:], y[:-3, 6:])
    np.testing.assert_array_equal(got[:, :6], y[:, :6])
    assert [sched.ages(k) for k in range(12)] == [(0, 3)] * 12


def test_actuator_faults_touch_only_their_leg_in_their_window():
    sched = schedule(["force-loss,leg=4,value=0.5,t=0.02,d=0.02"], 10, DT)
    for k in range(10):
        F = np.arange(1.0, 7.0)
        sched.actuators(k, F)
        expected = np.arange(1.0, 7.0)
        if k in (2, 3):
            expected[3] *= 0.5
        np.testing.assert_array_equal(F, expected)


# ---- in the closed loop --------------------------------------------------------

@pytest.fixture(scope="module")
def backend(compiled):
    return CompiledBackend(compiled)


@pytest.fixture(scope="module")
def head(params):
    return scenarios.load("step", params.sample_time, params=params).head(N)


def _run(head, params, backend, specs, controller="python", plant=None):
    sched = schedule(specs, head.t.size, params.sample_time)
    return simulate(head, params, backend, SimOptions(controller=controller), plant=plant,
                    faults=sched)


def measured_noise(result, compiled) -> np.ndarray:
    """(N, 12) y - h(xi): the noise and faults on top of the ideal sensors."""
    meas = compiled.functions["measurement"]
    out = np.empty_like(result.y)
    for k, xi in enumerate(result.xi):
        meas.in_buf[0][:] = xi
        meas.call()
        out[k] = result.y[k] - meas.out_buf[0]
    return out


@pytest.fixture(scope="module")
def baseline(head, params, backend, compiled):
    """The fault-free run's noise, per controller."""
    return {c: measured_noise(_run(head, params, backend, [], c), compiled)
            for c in ("python", "c")}


def _check_noise(got, base, rows, cols, expected_in):
    """``got`` equals ``base`` outside rows x cols, ``expected_in`` inside."""
    outside = np.ones(got.shape, bool)
    outside[np.ix_(rows, cols)] = False
    np.testing.assert_allclose(got[outside], base[outside], rtol=0, atol=1e-12)
    inside = got[np.ix_(rows, cols)]
    if np.isnan(expected_in).all():
        assert np.isnan(inside).all()
    else:
        np.testing.assert_allclose(inside, expected_in, rtol=0, atol=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["python", "c"])
@pytest.mark.parametrize("spec,k0,k1,cols,change", [
    ("encoder-spike,t=2,leg=3,value=0.05", 200, 201, [2], lambda b: b + 0.05),
    ("imu-bias,t=1.2,d=0.03,channel=wx,value=0.5", 120, 123, [9], lambda b: b + 0.5),
    ("noise-scale,value=5,t=1,d=0.5", 100, 150, list(range(12)), lambda b: 5 * b),
])
def test_additive_and_scaling_faults_change_y_exactly_in_their_window(
        spec, k0, k1, cols, change, controller, head, params, backend, compiled, baseline):
    base = baseline[controller]
    got = measured_noise(_run(head, params, backend, [spec], controller), compiled)
    rows = list(range(k0, k1))
    _check_noise(got, base, rows, cols, change(base[np.ix_(rows, cols)]))


@pytest.mark.slow
@pytest.mark.parametrize("spec,k0,k1,cols", [
    ("imu-dropout,t=1,d=0.5", 100, 150, list(range(6, 12))),
    ("gyro-dropout,t=1,d=0.3", 100, 130, [9, 10, 11]),
    ("encoder-dropout,leg=2,t=1,d=0.1", 100, 110, [1]),
])
def test_dropouts_make_exactly_their_window_nan_and_the_c_controller_says_so(
        spec, k0, k1, cols, head, params, backend, compiled, baseline):
    result = _run(head, params, backend, [spec], "c")
    got = measured_noise(result, compiled)
    assert np.isnan(result.y[k0:k1][:, cols]).all()
    assert np.isfinite(np.delete(result.y, range(k0, k1), axis=0)).all()
    _check_noise(got, baseline["c"], list(range(k0, k1)), cols, np.full((k1 - k0, len(cols)),
                                                                        np.nan))
    # STEWART_WARN_MEASUREMENT_NONFINITE exactly while the reading is missing
    expected = np.zeros(N, np.int32)
    expected[k0:k1] = WARN_MEASUREMENT_NONFINITE
    np.testing.assert_array_equal(result.status, expected)


def test_the_python_controller_drops_a_missing_channel(head, params, backend):
    """It leaves the NaN channels out of the update and goes on
    (WARN_MEASUREMENT_NONFINITE)."""
    result = _run(head, params, backend, ["imu-dropout,t=1,d=0.5"])
    assert np.isnan(result.y[100:150, 6:]).all()
    nan = WARN_MEASUREMENT_NONFINITE
    assert np.all(result.status[100:150] == nan) and np.all(result.status[150:] != nan)
    assert np.all(np.isfinite(result.F)) and np.all(np.isfinite(result.xi_hat))


@pytest.mark.parametrize("spec,k0,k1,cols", [
    ("encoder-stuck,t=1.5,d=0.5,leg=2", 150, 200, [1]),
    ("gyro-stuck,t=1,d=0.2", 100, 120, [9, 10, 11]),
    ("stuck,channel=phi,t=1,d=0.2", 100, 120, [6]),
])
def test_stuck_readings_hold_the_value_of_their_first_sample(spec, k0, k1, cols, head, params,
                                                             backend, compiled, baseline):
    result = _run(head, params, backend, [spec])
    got = measured_noise(result, compiled)
    np.testing.assert_allclose(got[k0], baseline["python"][k0], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(result.y[k0:k1][:, cols],
                                  np.tile(result.y[k0, cols], (k1 - k0, 1)))
    _check_noise(got, baseline["python"], list(range(k0 + 1, k1)), cols, got[k0 + 1:k1][:, cols])


def test_set_gives_the_channel_its_value(head, params, backend, compiled, baseline):
    result = _run(head, params, backend, ["set,channel=wx,value=3,t=1,d=0.03"])
    np.testing.assert_array_equal(result.y[100:103, 9], 3.0)
    got = measured_noise(result, compiled)
    _check_noise(got, baseline["python"], [100, 101, 102], [9], got[100:103][:, [9]])


def _run_to_stop(head, params, backend, specs, controller):
    """The run, or its samples up to a stop: the shipped parameters fuse no
    late reading (fusion horizon 0), so a delay of every channel leaves the
    controller blind; it says so (17 on every late sample)."""
    from runtime_py.sim.options import SimulationError
    try:
        result = _run(head, params, backend, specs, controller)
    except SimulationError as exc:
        result = exc.result
    return result, (result.conditions >> WARN_MEASUREMENT_LATE) & 1


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["python", "c"])
def test_delay_feeds_the_previous_sample(controller, head, params, backend, compiled, baseline):
    """y[k] = h(xi[k-1]) + noise[k-1]; the first sample gets no reading (NaN:
    nothing has arrived yet); every sample is declared late (age 1, horizon 0)."""
    result, declared = _run_to_stop(head, params, backend, ["delay,value=1"], controller)
    assert result.t.size >= 100
    assert declared.all()
    assert np.isnan(result.y[0]).all()
    meas = compiled.functions["measurement"]
    base = baseline[controller]
    for k in (1, 2, 50, result.t.size - 1):
        meas.in_buf[0][:] = result.xi[k - 1]
        meas.call()
        np.testing.assert_allclose(result.y[k] - meas.out_buf[0], base[k - 1],
                                   rtol=0, atol=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["python", "c"])
@pytest.mark.parametrize("group,late,prompt", [("imu", list(range(6, 12)), list(range(6))),
                                               ("legs", list(range(6)), list(range(6, 12)))])
def test_delay_of_a_group_makes_only_its_readings_late(group, late, prompt, controller, head,
                                                       params, backend, compiled, baseline):
    """delay,value=5,group=G: G's readings are h(xi[k-5]) + noise[k-5] (the first
    samples the earliest), the other group's h(xi[k]) + noise[k], as fault-free;
    the late ones are declared (WARN_MEASUREMENT_LATE) from t = 1 s."""
    result, declared = _run_to_stop(head, params, backend,
                                    [f"delay,value=5,group={group},t=1"], controller)
    assert result.t.size >= 110
    assert not declared[:100].any() and declared[100:].all()
    meas = compiled.functions["measurement"]
    base = baseline[controller]
    for k in sorted({0, 99, 100, 101, 104, 105, min(150, result.t.size - 1),
                     result.t.size - 1}):
        src = k - 5 if k >= 100 else k
        meas.in_buf[0][:] = result.xi[src]
        meas.call()
        np.testing.assert_allclose(result.y[k, late] - meas.out_buf[0][late], base[src, late],
                                   rtol=0, atol=1e-12)
        meas.in_buf[0][:] = result.xi[k]
        meas.call()
        np.testing.assert_allclose(result.y[k, prompt] - meas.out_buf[0][prompt],
                                   base[k, prompt], rtol=0, atol=1e-12)


class RecordingPlant(GeneratedPlant):
    """The generated plant, keeping every force it is given."""

    def __init__(self, *args, **kw):
        super().__init__(*args, **kw)
        self.received = []

    def step(self, forces):
        self.received.append(np.array(forces))
        super().step(forces)


@pytest.mark.parametrize("controller", ["python", "c"])
def test_force_loss_halves_what_the_plant_gets_in_its_window(controller, head, params, backend,
                                                              compiled):
    plant = RecordingPlant(compiled, head.xi0)
    spec = "force-loss,leg=4,value=0.5,t=1,d=0.2"
    result = _run(head, params, backend, [spec], controller, plant)
    got = np.array(plant.received)
    expected = result.F.copy()            # the commanded forces (no force noise by default)
    expected[100:120, 3] *= 0.5
    np.testing.assert_array_equal(got, expected)
    assert result.faults == (spec,)


@pytest.mark.slow
@pytest.mark.parametrize("loop", ["python", "c"])
@pytest.mark.parametrize("value", [0.5, 1.25])
def test_force_loss_on_p16_legs_scales_the_duty_the_motor_sees(loop, value, params, backend):
    """P16 legs take duties: force-loss scales the voltage the leg's motor gets
    from its duty. To make the same motion the motor needs the same voltage,
    so over "dancing" the loop (its leg-effectiveness estimate, which divides
    the duty by 1 + e_hat) commands that leg 1/value times the fault-free duty
    (RMS, within 10 %), the others about theirs (8 %: while e is learnt,
    over these 6 s, the loss is partly shared with the other legs, up to 7 %
    at 0.5x); on main the fault did nothing (ratio 1, bit-identical)."""
    ref = scenarios.load("dancing", params.sample_time, params=params).head(600)
    opt = SimOptions(controller="c", loop=loop, actuators="p16")
    rms = []
    for specs in ([], [f"force-loss,leg=4,value={value}"]):
        r = simulate(ref, params, backend, opt,
                     faults=schedule(specs, ref.t.size, params.sample_time))
        rms.append(np.sqrt((r.duty[300:] ** 2).mean(axis=0)))
    ratio = rms[1] / rms[0]
    assert abs(ratio[3] * value - 1) < 0.1, ratio
    assert np.abs(np.delete(ratio, 3) - 1).max() < 0.08, ratio


class RecordingDrivenPlant(DrivenPlant):
    """The generated plant on P16 legs, keeping every duty it is given."""

    def __init__(self, *args, **kw):
        super().__init__(*args, **kw)
        self.received = []

    def step(self, duty):
        self.received.append(np.array(duty))
        super().step(duty)


def test_force_loss_on_p16_legs_scales_the_duty_the_plant_gets(head, params, compiled):
    """In its window the plant gets value times the commanded duty of the leg,
    elsewhere the commanded duties (recorded as commanded)."""
    plant = RecordingDrivenPlant(compiled, head.xi0)
    spec = "force-loss,leg=2,value=0.5,t=1,d=0.2"
    result = simulate(head, params, CompiledBackend(compiled),
                      SimOptions(controller="c", actuators="p16"), plant=plant,
                      faults=schedule([spec], head.t.size, params.sample_time))
    expected = result.duty.copy()
    expected[100:120, 1] *= 0.5
    np.testing.assert_array_equal(np.array(plant.received), expected)
    assert np.abs(result.duty[100:120, 1]).min() > 0


# ---- command line, metrics, provenance, replay ---------------------------------

def _hover_csv(tmp_path, seconds=2.0) -> Path:
    path = tmp_path / "hover.csv"
    rows = [f"{t:.2f},0,0,0.34,0,0,0" for t in np.arange(0, seconds + 1e-9, 0.01)]
    path.write_text("t,x,y,z,phi,theta,psi\n" + "\n".join(rows) + "\n")
    return path


@pytest.mark.slow
def test_sim_records_the_faults_and_their_log_replays(tmp_path, capsys):
    """Sensor faults are in the logged y, and the log holds the commanded F:
    the C controller reproduces the run from it, force-loss included."""
    out = tmp_path / "run"
    specs = ["imu-dropout,t=0.5,d=0.2", "encoder-spike,t=1,leg=3,value=0.05",
             "force-loss,leg=4,value=0.5,t=1.5,d=0.1"]
    argv = ["sim", str(_hover_csv(tmp_path)), "--controller", "c", "--no-plots", "--out",
            str(out), "--json", str(out / "m.json")]
    for s in specs:
        argv += ["--fault", s]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "fault: imu-dropout,t=0.5,d=0.2" in text
    m = json.loads((out / "m.json").read_text())
    counts = m["status_counts"]
    assert m["faults"] == specs and counts[str(WARN_MEASUREMENT_NONFINITE)] == 20  # the dropout
    assert int(counts.get(str(WARN_GATED), 0)) >= 1                     # the spike, gated
    first = (out / "timeseries.csv").read_text().splitlines()[0]
    assert " faults=" + ";".join(specs) in first and "plant_params_sha256" not in first
    assert main(["replay", str(out / "timeseries.csv")]) == 0
    assert "replay: PASS" in capsys.readouterr().out


@pytest.mark.slow
@pytest.mark.parametrize("spec,fragment", [
    ("imu-dropout,t=9", "starts at t = 9 s, after the run's end"),
    ("encoder-dropout,leg=9", "leg must be 1 to 6"),
    ("bogus", "unknown fault 'bogus'"),
])
def test_sim_refuses_a_bad_fault_in_one_line(spec, fragment, tmp_path, capsys):
    code = main(["sim", str(_hover_csv(tmp_path)), "--no-plots", "--out", str(tmp_path / "o"),
                 "--fault", spec])
    assert_one_error(capsys, code, 2, "--fault:", fragment)
    assert not (tmp_path / "o").exists()


# ---- a plant of other parameters -----------------------------------------------

def _variant(tmp_path, name, old, new) -> Path:
    path = tmp_path / name
    text = (REPO / "modelgen" / "default_params.toml").read_text()
    assert old in text
    path.write_text(text.replace(old, new))
    return path


@pytest.fixture
def plant_root(tmp_path, monkeypatch):
    """Plant folders in a temporary build root of their own (libraries stay cached)."""
    import runtime_py.sim.plants as plants
    root = tmp_path / "plants"
    monkeypatch.setattr(plants, "plant_folder", lambda p: root / p.sha256[:12] / "generated")
    return root


@pytest.mark.slow
def test_a_heavier_plant_changes_the_run_and_is_recorded(tmp_path, capsys, plant_root):
    heavy = _variant(tmp_path, "heavy.toml", "mass = 0.528", "mass = 0.6")
    csv = _hover_csv(tmp_path, 0.1)
    runs = {}
    for name, extra in (("nominal", []), ("heavy", ["--plant-params", str(heavy)])):
        out = tmp_path / name
        assert main(["sim", str(csv), "--no-plots", "--out", str(out), "--json",
                     str(out / "m.json")] + extra) == 0
        runs[name] = (json.loads((out / "m.json").read_text()),
                      np.loadtxt(out / "timeseries.csv", delimiter=",", skiprows=2))
    m, ts = runs["heavy"]
    sha = __import__("hashlib").sha256(heavy.read_bytes()).hexdigest()
    assert m["plant_params_sha256"] == sha and sha[:12] in m["plant"]
    assert m["plant"].startswith(f"generated from {heavy}")
    assert runs["nominal"][0]["plant"] == "generated model"
    # the heavier platform sinks below the nominal one (column 3: z): 2.0 mm with
    # the 0.6 kg platform (the one make run's test and the C controller's
    # parameter test generate: their compile serves this plant's too)
    assert ts[-1, 3] < runs["nominal"][1][-1, 3] - 1e-3
    first = (tmp_path / "heavy" / "timeseries.csv").read_text().splitlines()[0]
    assert f"plant_params_sha256={sha}" in first
    # its folder is generated once and reused as it is
    folder = plant_root / sha[:12] / "generated"
    stamp = {p.name: p.stat().st_mtime_ns for p in folder.iterdir()}
    capsys.readouterr()
    assert main(["sim", str(csv), "--no-plots", "--out", str(tmp_path / "again"),
                 "--plant-params", str(heavy)]) == 0
    assert {p.name: p.stat().st_mtime_ns for p in folder.iterdir()} == stamp


@pytest.mark.slow
def test_a_stale_plant_folder_is_regenerated(tmp_path, plant_root, params):
    from modelgen.params import load_params
    from runtime_py.sim.plants import ensure_generated

    heavy = load_params(_variant(tmp_path, "heavy.toml", "mass = 0.528", "mass = 0.6"))
    folder = ensure_generated(heavy)
    (folder / "stewart.c").write_text("/* damaged */\n")
    assert ensure_generated(heavy) == folder
    assert "damaged" not in (folder / "stewart.c").read_text()


@pytest.mark.slow
@pytest.mark.parametrize("make,fragment", [
    (lambda d: _variant(d, "bad.toml", "mass = 0.528", "mass = -1.0"), "platform.mass = -1.0"),
    (lambda d: d / "missing.toml", "missing.toml"),
    (lambda d: _variant(d, "dt.toml", "sample_time = 0.01", "sample_time = 0.02"),
     "sample_time = 0.02 s, the controller's is 0.01 s"),
])
def test_a_bad_plant_file_gives_one_error_line(make, fragment, tmp_path, capsys, plant_root):
    code = main(["sim", str(_hover_csv(tmp_path)), "--no-plots", "--out", str(tmp_path / "o"),
                 "--plant-params", str(make(tmp_path))])
    assert_one_error(capsys, code, 2, fragment)


# ---- the studies (smoke: the head of "step") -----------------------------------

@pytest.mark.slow
def test_study_faults_prints_one_row_per_fault(capsys):
    from runtime_py.studies.tables import FAULTS

    assert main(["study", "faults", "--duration", "1", "--markdown", "--controller", "c"]) == 0
    lines = [x for x in capsys.readouterr().out.splitlines() if x.startswith("| ")]
    assert len(lines) == 2 + len(FAULTS)      # header, "none", one per fault
    assert lines[1].startswith("| none | yes |")
    assert any(x.startswith("| imu-dropout,t=0.5,d=1 |") and f"{WARN_MEASUREMENT_NONFINITE}:51" in x
               for x in lines)


@pytest.mark.slow
def test_study_mismatch_prints_one_row_per_plant(capsys, monkeypatch, plant_root):
    import runtime_py.studies.tables as study
    full = study.mismatch_variants
    monkeypatch.setattr(study, "mismatch_variants", lambda p: [full(p)[0], full(p)[2]])
    assert main(["study", "mismatch", "--duration", "0.5"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[1].split()[:2] == ["plant", "stable"]
    assert out[2].startswith("nominal") and out[3].startswith("platform mass +50 %")
    assert len(out) == 4


def test_study_refuses_a_bad_duration(capsys):
    assert_one_error(capsys, main(["study", "faults", "--duration", "-1"]), 2, "--duration")


def test_recovery_is_measured_up_to_the_next_reference_jump():
    from runtime_py.studies.tables import recovery

    t = np.arange(10) * 0.1
    e = np.array([0.5, 0.5, 0.03, 0.01, 0.03, 0.01, 0.01, 0.5, 0.01, 0.01])
    assert recovery(t, e, 2, np.array([7])) == f"{0.3:.2f}"     # below from k = 5 up to 7
    assert recovery(t, e, 2, np.array([], int)) == f"{0.6:.2f}"
    assert recovery(t, np.full(10, 0.5), 2, np.array([], int)) == "never"
    assert recovery(t, e, 10, np.array([], int)) == "-"
