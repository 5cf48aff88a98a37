"""Delayed fusion (issue 20, latency): the [sensors] latency keys and their
constants, late readings refused and counted (WARN_MEASUREMENT_LATE), Python/C parity
with latency on, the fusion's timing (innovations), and the issue's figures
with the delay fault on the generated plant (the fault delays the plant's
readings in the loop; the filter's compensation is separate code that only
learns each group's true age).

The variants' generated folders differ from the shipped one in the latency
constants alone (checked): the Python controller runs the shipped compiled
functions with a variant's constants, the C controller and the C loop are
built from the variant's folder.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from modelgen.param_rules import LATENCY_BUFFER_SAMPLES
from modelgen.params import ParameterError, loads_params
from runtime_py.reference import controller as pyctl
from runtime_py import contracts
from runtime_py.sim import scenarios
from runtime_py.native.c_build import build
from runtime_py.native.c_controller import CController
from runtime_py.native.compiled import read_constants
from runtime_py.sim.faults import schedule
from runtime_py.report.metrics import metrics
from runtime_py.sim.backends import CompiledBackend
from runtime_py.sim.loop import simulate
from runtime_py.sim.options import SimOptions, SimulationError
from runtime_py.studies.tables import truncate
from runtime_py.studies import lab

REPO = Path(__file__).resolve().parent.parent
DEFAULT_TEXT = (REPO / "modelgen" / "default_params.toml").read_text()
DT = 0.01
LATE = 1 << contracts.WARN_MEASUREMENT_LATE


def _with_sensors(**keys) -> str:
    """The shipped parameter file with these [sensors] keys set."""
    text = DEFAULT_TEXT
    for key, value in keys.items():
        pattern = re.compile(rf"^{key} = .*$", re.M)
        if pattern.search(text):
            text = pattern.sub(f"{key} = {value}", text, count=1)
        else:
            text = text.replace("[sensors]\n", f"[sensors]\n{key} = {value}\n", 1)
    return text


# ---- the parameters ----------------------------------------------------------

@pytest.mark.parametrize("keys,message", [
    (dict(legs_latency=0.015), "sensors.legs_latency = 0.015: must be a whole number of "
                               "samples (simulation.sample_time = 0.01 s)"),
    (dict(imu_latency=-0.01), "sensors.imu_latency = -0.01: must be >= 0"),
    (dict(imu_latency='"late"'), 'sensors.imu_latency = "late": must be a number'),
    (dict(imu_latency=0.05, latency_limit=0.03),
     "sensors.latency_limit = 0.03: must be >= legs_latency and imu_latency"),
    (dict(imu_latency=0.16), "the fusion horizon must be at most 15 samples"),
    (dict(latency_limit=0.155), "sensors.latency_limit = 0.155: must be a whole number"),
])
def test_bad_latency_settings_are_refused_naming_the_key(keys, message):
    with pytest.raises(ParameterError) as exc:
        loads_params(_with_sensors(**keys))
    assert message in str(exc.value)


def test_bad_latency_is_one_line_and_exit_2_from_the_command_line(tmp_path):
    import subprocess
    import sys
    bad = tmp_path / "bad.toml"
    bad.write_text(_with_sensors(imu_latency=0.025))
    proc = subprocess.run([sys.executable, "-m", "modelgen", "generate", "--params", str(bad),
                           "--out", str(tmp_path / "gen")], capture_output=True, text=True,
                          cwd=REPO)
    assert proc.returncode == 2, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if "imu_latency" in ln]
    assert len(lines) == 1 and "whole number of samples" in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr


def test_latency_defaults_keep_the_filter_without_latency(params):
    assert (params.legs_latency, params.imu_latency, params.latency_limit) == (0.0, 0.0, 0.0)
    c = read_constants(REPO / "generated")
    assert (c["STEWART_LEGS_LATENCY_SAMPLES"], c["STEWART_IMU_LATENCY_SAMPLES"],
            c["STEWART_FUSION_HORIZON_SAMPLES"]) == (0, 0, 0)
    assert c["STEWART_LATENCY_BUFFER_SAMPLES"] == LATENCY_BUFFER_SAMPLES == 16


@pytest.fixture(scope="module")
def variants(params, compiled):
    """{horizon: (params, generated folder)}: the IMU this many samples late,
    the legs on time, the horizon the IMU's latency; and (2, 3) for the
    defaults of the ages."""
    out = {}
    for legs, imu in ((0, 5), (0, 10), (2, 3)):
        # the lab study's folders (build/lab-variants): (0, 5) and (0, 10) are its
        # latency cases', generated and built once for both
        p, be = lab.latency_variant(params, CompiledBackend(compiled), (legs * DT, imu * DT))
        assert (p.legs_latency, p.imu_latency, p.latency_limit) == \
            (legs * DT, imu * DT, max(legs, imu) * DT)
        out[imu] = (p, be.generated)
    return out


@pytest.mark.slow
def test_the_latency_keys_become_the_constants_and_nothing_else(variants):
    """Loaded from a file, a latency becomes samples in stewart_params.h; the
    model functions of a variant are the shipped ones (only the provenance
    line names another parameter file)."""
    p = loads_params(_with_sensors(legs_latency=0.02, imu_latency=0.03))
    assert p.latency_limit == pytest.approx(0.03)
    _, folder = variants[3]
    c = read_constants(folder)
    assert (c["STEWART_LEGS_LATENCY_SAMPLES"], c["STEWART_IMU_LATENCY_SAMPLES"],
            c["STEWART_FUSION_HORIZON_SAMPLES"]) == (2, 3, 3)

    def body(path):
        return [ln for ln in path.read_text().splitlines() if "sha256" not in ln]
    for name in ("stewart_ctrl_model.c", "stewart.c", "stewart_fast.c"):
        assert body(folder / name) == body(REPO / "generated" / name), name


def _backend(compiled, variant):
    """The shipped compiled functions, the variant's constants and folder."""
    params, folder = variant
    be = CompiledBackend(compiled)
    be.constants, be.generated, be.params_sha256 = read_constants(folder), folder, params.sha256
    return be


def _controllers(compiled, variant):
    be = _backend(compiled, variant)
    lib = build(generated=variant[1], targets=["stewart_controller"]) / "libstewart_controller.so"
    return pyctl.PythonController(be), CController("default", lib,
                                                   expected_sha256=variant[0].sha256)


# ---- the controllers, stepped by hand --------------------------------------------

def _hover_readings(compiled, params, n, seed=5):
    """n noisy readings of the platform at rest at its home pose (12,)."""
    meas = compiled.functions["measurement"]
    meas.in_buf[0][:] = np.concatenate([params.home_pose, np.zeros(6)])
    meas.call()
    sigma = np.array([params.leg_length_std] * 6 + [params.euler_angle_std] * 3
                     + [params.body_rate_std] * 3)
    return meas.out_buf[0] + np.random.default_rng(seed).standard_normal((n, 12)) * sigma


def _step_all(ctrls, ys, ages, params):
    """Step each controller through ys with ages[k] = (legs, imu); the statuses,
    conditions, forces and estimates of every sample, per controller."""
    zero = np.zeros(6)
    out = []
    for ctrl in ctrls:
        rec = []
        for y, age in zip(ys, ages):
            ctrl.set_measurement_ages(*age)
            st, F = ctrl.step(y, params.home_pose, zero, zero)
            rec.append((st, ctrl.conditions, F.copy(), ctrl.estimate().copy()))
        out.append(rec)
    return out


@pytest.mark.slow
def test_a_group_older_than_the_horizon_is_refused_counted_and_declared(params, compiled,
                                                                         variants):
    """Horizon 5: the IMU 6 samples old for 10 samples is refused (WARN_MEASUREMENT_LATE
    on each, 10 per IMU channel in the late counters, the legs untouched); the
    IMU readings those samples would have fused (taken 45..54) are missing
    from the accepted ones; 5 samples old again is fused. Python = C."""
    n = 120
    ys = _hover_readings(compiled, params, n)
    window = range(50, 60)
    ages = [(0, 6) if k in window else (0, 5) for k in range(n)]
    ctrls = _controllers(compiled, variants[5])
    runs = _step_all(ctrls, ys, ages, params)
    clean_ctrl = pyctl.PythonController(_backend(compiled, variants[5]))
    clean = _step_all([clean_ctrl], ys, [(0, 5)] * n, params)[0]
    py, c = ctrls
    for ctrl in ctrls:
        np.testing.assert_array_equal(ctrl.late_counts(), [0] * 6 + [10] * 6)
    missing = clean_ctrl.counters()[0] - py.counters()[0]
    np.testing.assert_array_equal(missing, [0] * 6 + [10] * 6)
    np.testing.assert_array_equal(py.counters(), c.counters())
    for rec in runs:
        for k, (st, cond, _, _) in enumerate(rec):
            assert bool(cond & LATE) == (k in window), k
            if k in window:
                assert st == contracts.WARN_MEASUREMENT_LATE
    for (st_p, cond_p, f_p, x_p), (st_c, cond_c, f_c, x_c) in zip(*runs):
        assert (st_p, cond_p) == (st_c, cond_c)
        np.testing.assert_allclose(f_c, f_p, rtol=0, atol=1e-9 * np.abs(f_p).max())
        np.testing.assert_allclose(x_c, x_p, rtol=0, atol=1e-9)
    assert all(st == 0 for st, *_ in clean)


@pytest.mark.slow
def test_ages_default_to_the_configured_latency_and_negative_ones_are_refused(
        params, compiled, variants):
    """Variant (legs 2, imu 3): without set_measurement_ages the controllers
    take those ages; set to 4 (above the horizon 3) the IMU is refused."""
    ys = _hover_readings(compiled, params, 30)
    py, c = _controllers(compiled, variants[3])
    assert py.ages == (2, 3)
    zero = np.zeros(6)
    for ctrl in (py, c):
        for y in ys:
            st, _ = ctrl.step(y, params.home_pose, zero, zero)
            assert st == 0
        ctrl.set_measurement_ages(0, 4)
        st, _ = ctrl.step(ys[0], params.home_pose, zero, zero)
        assert st == contracts.WARN_MEASUREMENT_LATE
        with pytest.raises(ValueError, match="age"):
            ctrl.set_measurement_ages(-1, 0)
    np.testing.assert_allclose(c.estimate(), py.estimate(), rtol=0, atol=1e-9)
    assert c._lib.stewart_controller_set_measurement_ages(c._handle, 0, -1) == \
        contracts.ERR_BAD_ARGUMENT


# ---- closed loops ---------------------------------------------------------------

def _run(ref, params, backend, opt, specs, probe=None):
    faults = schedule(list(specs), ref.t.size, params.sample_time)
    try:
        return simulate(ref, params, backend, opt, faults=faults, probe=probe), None
    except SimulationError as exc:
        return exc.result, str(exc)


@pytest.mark.slow
def test_python_and_c_agree_with_latency_on(params, compiled, variants):
    """Horizon 5, "dancing" 4 s: the legs 3 late, the IMU 5 late, then 8 late
    (refused) for 0.3 s, a leg dropped: the Python controller, the C controller
    in the Python loop and the C loop give the same status and conditions on
    every sample, forces and estimates within 1e-9; the refused IMU readings
    are counted by both controllers."""
    p5, _ = variants[5]
    be = _backend(compiled, variants[5])
    ref = truncate(scenarios.load("dancing", DT, params=p5), 4.0, DT)
    specs = ("delay,value=3,group=legs,t=0.5", "delay,value=5,group=imu,t=1",
             "delay,value=8,group=imu,t=2,d=0.3", "encoder-dropout,leg=2,t=1.5,d=0.1")
    seen = {}

    def probe(k, ctrl):
        seen[type(ctrl).__name__] = ctrl
    py, stop_py = _run(ref, p5, be, SimOptions(), specs, probe)
    c, stop_c = _run(ref, p5, be, SimOptions(controller="c"), specs, probe)
    cl, stop_cl = _run(ref, p5, be, SimOptions(controller="c", loop="c"), specs)
    assert stop_py is stop_c is stop_cl is None
    for other in (c, cl):
        assert np.array_equal(other.status, py.status)
        assert np.array_equal(other.conditions, py.conditions)
        for name in ("F", "xi_hat"):
            a, b = getattr(py, name), getattr(other, name)
            scale = np.abs(a).max(axis=0)
            assert np.max(np.abs(a - b) / scale) <= 1e-9, name
    late = (py.conditions & LATE) != 0
    assert late.sum() == 30 and late[200:230].all()
    for ctrl in seen.values():
        np.testing.assert_array_equal(ctrl.late_counts(), [0] * 6 + [30] * 6)


@pytest.mark.slow
def test_python_and_c_agree_with_latency_and_a_weak_leg(params, compiled, variants):
    """Horizon 5, "dancing" 4 s, leg 4 at 0.7x from 0.5 s, the IMU 5 samples
    late, the legs 3 late from 1 s: the replayed forward prediction moves xi by
    Phi's e columns at each buffered sample's forces (the horizon's e_hat is
    not the one the law used). The Python controller and the C controller in
    the Python loop: the same status and conditions every sample, forces,
    estimates and e_hat within 1e-9; the run stays inside; leg 4 is learnt the
    weakest (by 0.2 below every other leg at the end: measured -0.44 against
    -0.19 and above)."""
    p5, _ = variants[5]
    be = _backend(compiled, variants[5])
    ref = truncate(scenarios.load("dancing", DT, params=p5), 4.0, DT)
    specs = ("force-loss,leg=4,value=0.7,t=0.5", "delay,value=5,group=imu",
             "delay,value=3,group=legs,t=1")
    e_hat = {}

    def probe(k, ctrl):
        # the Python loop's controller is the fast path, a PythonController
        name = "python" if isinstance(ctrl, pyctl.PythonController) else type(ctrl).__name__
        e_hat.setdefault(name, np.zeros((ref.t.size, 6)))[k] = ctrl.leg_effectiveness()
    py, stop_py = _run(ref, p5, be, SimOptions(), specs, probe)
    c, stop_c = _run(ref, p5, be, SimOptions(controller="c"), specs, probe)
    assert stop_py is stop_c is None
    assert np.array_equal(c.status, py.status)
    assert np.array_equal(c.conditions, py.conditions)
    for a, b in ((py.F, c.F), (py.xi_hat, c.xi_hat),
                 (e_hat["python"], e_hat["CController"])):
        scale = np.maximum(np.abs(a).max(axis=0), 1e-12)
        assert np.max(np.abs(a - b) / scale) <= 1e-9
    final = e_hat["CController"][-1]
    assert final[3] < np.delete(final, 3).min() - 0.2, final


def _nis_per_channel(ref, params, backend, specs):
    nis = []

    def probe(k, ctrl):
        value, m = ctrl.innovation()
        if m:
            nis.append(value / m)
    result, stop = _run(ref, params, backend, SimOptions(), specs, probe)
    assert stop is None
    return float(np.mean(nis[100:]))


@pytest.mark.slow
def test_late_readings_are_fused_at_the_time_they_were_taken(params, compiled, variants):
    """Every reading 5 samples late, horizon 5, "dancing" 5 s: the mean NIS per
    channel stays as without latency (the readings meet the prediction of
    their own time; one sample off is a leg-length error of the leg speed
    times 10 ms, several sigma)."""
    ref = truncate(scenarios.load("dancing", DT, params=params), 5.0, DT)
    base = _nis_per_channel(ref, params, CompiledBackend(compiled), ())
    late = _nis_per_channel(ref, variants[5][0], _backend(compiled, variants[5]),
                            ("delay,value=5",))
    print(f"mean NIS per channel: on time {base:.3f}, 5 late with horizon 5 {late:.3f}")
    assert late <= 1.3 * base


@pytest.mark.slow
def test_the_horizon_estimate_stands_at_its_own_sample(params, compiled, variants):
    """Every reading 5 samples late, horizon 5, "dancing" 5 s with a tenth of
    the sensor noise: the EKF's estimate at the horizon (the Python
    controller's x, at horizon_time) is the platform's pose at that sample,
    not one sample before or after (the platform moves more in a sample than
    the estimate is off)."""
    ref = truncate(scenarios.load("dancing", DT, params=params), 5.0, DT)
    rows = []

    def probe(k, ctrl):
        rows.append((ctrl.horizon_time, ctrl.x[:3].copy()))
    result, stop = _run(ref, variants[5][0], _backend(compiled, variants[5]),
                        SimOptions(noise_scale=0.1), ("delay,value=5",), probe)
    assert stop is None
    rows = rows[100:]
    assert all(result.t.size > h >= 1 for h, _ in rows)

    def rms(shift):
        return np.sqrt(np.mean([np.sum((x - result.xi[h + shift, :3]) ** 2) for h, x in rows]))
    own, before, after = rms(0), rms(-1), rms(1)
    print(f"horizon estimate's position error to the pose at its sample {own:.2e} m, "
          f"one before {before:.2e}, one after {after:.2e}")
    assert own < 0.7 * min(before, after)


FIGURES = [   # horizon, fault, bound on e_t final (the issue's)
    (5, "delay,value=5,group=imu", 0.01),
    (10, "delay,value=10,group=imu", 0.02),
    (5, "delay,value=5", 0.02),
]


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["step", "dancing"])
@pytest.mark.parametrize("horizon,spec,bound", FIGURES)
def test_late_measurements_meet_the_issues_figures(horizon, spec, bound, scenario, compiled,
                                                   variants):
    """`sim SCENARIO --loop c --fault SPEC` with the horizon set: the whole run
    stays in the workspace, e_t final within the issue's figure."""
    p, _ = variants[horizon]
    ref = scenarios.load(scenario, DT, params=p)
    result, stop = _run(ref, p, _backend(compiled, variants[horizon]),
                        SimOptions(controller="c", loop="c"), (spec,))
    assert stop is None
    m = metrics(result, p)
    print(f"{scenario} {spec} horizon {horizon}: e_t final {m['e_t_final']:.5f}")
    assert m["e_t_final"] <= bound
    # before the first late reading arrives the delayed group reads NaN
    # (runtime_py.sim.faults: dropped, WARN_MEASUREMENT_NONFINITE); after that
    # nothing but gating (the first reading repeated until then was isolated as
    # stuck, WARN_CHANNEL_ISOLATED)
    n_late = int(spec.split("value=")[1].split(",")[0])
    arriving = np.arange(result.t.size) < n_late
    assert set(np.unique(result.status[arriving])) <= {pyctl.WARN_MEASUREMENT_NONFINITE}
    assert set(np.unique(result.status[~arriving])) <= {0, pyctl.WARN_GATED}
