"""The board program (runtime_c/apps/board: stewart_board): its build for the host
and the myRIO, software in the loop against the Python simulation on the same
noise (host and qemu-arm), its JSON and log, the supervisor's faults and exit
paths (the outputs at zero on every one), the real-time loop.

The SIL comparison shares the noise: runtime_py writes the standard normals
numpy draws for the seed (runtime_py.native.board.write_noise_file), the board's sim
backend reads them (--noise-file); trajectories, estimates, readings, forces
and duties must then equal the Python loop's to a relative 1e-9 (measured: 0
on the host against the C controller, about 2e-13 under qemu-arm, 1e-10
against the Python controller; pytest -s prints them).
"""
from __future__ import annotations

import json
import re
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from runtime_py.native import board
from runtime_py import contracts
from runtime_py.studies import sil
from runtime_py.cli.main import main as runtime_main
from runtime_py.report.timeseries import read_timeseries

REPO = Path(__file__).resolve().parent.parent


#: what stewart_board adds to the keys of `runtime_py sim --json`
BOARD_KEYS = {"program", "io", "truth", "realtime", "timing", "supervisor", "log", "noise",
              "outputs", "exit_code", "measurement_ages", "link"}


def _ctest_one(build_dir, name):
    proc = subprocess.run(["ctest", "--test-dir", str(build_dir), "-R", f"^{name}$",
                           "--output-on-failure"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "100% tests passed, 0 tests failed out of 1" in proc.stdout


def test_supervisor_unit_test_on_host_and_under_qemu(host_build, myrio_build):
    """runtime_c/tests/board/test_supervisor.c: every transition of the table, the
    refused ones, each fault source in the period its condition is met."""
    _ctest_one(host_build, "test_supervisor")
    _ctest_one(myrio_build, "test_supervisor")
    assert (host_build / "board" / "stewart_board").exists()
    assert (myrio_build / "board" / "stewart_board").exists()


def test_arm_board_program_is_a_cortex_a9_binary_for_ni_linux_rt(myrio_build):
    exe = myrio_build / "board" / "stewart_board"
    attrs = subprocess.run(["arm-linux-gnueabi-readelf", "-A", str(exe)], capture_output=True,
                           text=True).stdout
    assert "Tag_CPU_arch: v7" in attrs and "Tag_FP_arch: VFPv3" in attrs
    # zig's build links glibc dynamically (no static glibc) and needs nothing
    # above NI Linux RT's 2.24 (tests/test_glibc_versions.py checks every artifact)
    dyn = subprocess.run(["arm-linux-gnueabi-readelf", "-d", "-V", str(exe)], capture_output=True,
                         text=True).stdout
    assert "Shared library: [libc.so.6]" in dyn
    versions = {tuple(map(int, v.split("."))) for v in re.findall(r"Name: GLIBC_([0-9.]+)", dyn)}
    assert versions and max(versions) <= (2, 24), versions


# ---- software in the loop against the Python simulation ---------------------------

SIL_CASES = [  # scenario, legs, duration (None: all of it), target, Python controller
    ("step", "ideal", None, "host", "c"),
    ("dancing", "p16", None, "host", "c"),
    ("step", "p16", 15.0, "host", "c"),
    ("dancing", "ideal", None, "host", "python"),
    ("step", "ideal", 10.0, "myrio", "c"),
    # ARM against x86-64: their libm's sin/cos differ in the last bit now and then,
    # and the closed p16 loop (servo, governor) amplifies that: seeds 0..3 of this
    # case, largest relative difference at 2 s 5e-11..1.5e-9 (1e-7 for seed 3) and
    # at 3 s 4e-10..2e-7 with the controller before issue 13's control step;
    # 6e-11..1.1e-9 at 2 s and 1.2e-9..6.5e-9 at 3 s after it (seed 0: 1e-10 at 2 s);
    # with the gyro bias states (21 states) 2.7e-12..1.9e-10 at 1.5 s, and at 2 s
    # 8e-12..4.5e-11 for seeds 1..3 but 6e-8 for seed 0 (amplified between 1.5 and 2 s)
    ("dancing", "p16", 1.5, "myrio", "c"),
]


@pytest.mark.slow
@pytest.mark.parametrize("scenario,legs,duration,target,controller", SIL_CASES)
def test_sil_equals_the_python_simulation(scenario, legs, duration, target, controller,
                                          params, compiled, tmp_path, request):
    request.getfixturevalue("myrio_build" if target == "myrio" else "host_build")
    res = sil.sil_compare(scenario, params, compiled, legs, "servo", 0, duration, target,
                            controller, tmp_path)
    assert res["exit_code"] == 0, res["stderr"]
    diff = res["difference"]
    assert set(diff) == ({"xi", "xi_hat", "y", "F", "duty"} if legs == "p16"
                         else {"xi", "xi_hat", "y", "F"})
    print(f"\n{scenario} {legs} {target} vs {controller}: "
          + ", ".join(f"{k} {v:.1e}" for k, v in diff.items()))
    assert max(diff.values()) <= sil.SIL_TOLERANCE
    b, p = res["board"], res["python"]
    for key in ("e_t_final", "e_t_rms", "e_t_last1s_rms", "e_l_final", "e_l_rms",
                "e_l_last1s_rms", "peak_force", "saturated_time_s", "time_outside_r_t_s"):
        assert b[key] == pytest.approx(p[key], rel=1e-9, abs=1e-15), key
    assert b["n_samples"] == p["n_samples"] == res["samples"]
    assert b["status_counts"] == p["status_counts"]
    assert b["condition_counts"] == p["condition_counts"]
    if legs == "p16":
        assert b["peak_duty"] == pytest.approx(p["peak_duty"], rel=1e-9)
        assert b["duty_saturated_longest_s"] == p["duty_saturated_longest_s"]


@pytest.fixture(scope="module")
def imu_late_variant(params, compiled):
    """The shipped parameters with the IMU 10 samples late (imu_latency = 0.10 s,
    the fusion horizon 10): (params, generated folder, its host build). The
    folder is the lab study's of that latency (study lab's "IMU 10 samples
    late" cases, test_latency.py's horizon 10): one generation and one build
    for the three."""
    from runtime_py.native.c_build import build
    from runtime_py.sim.backends import CompiledBackend
    from runtime_py.studies import lab
    p, be = lab.latency_variant(params, CompiledBackend(compiled), (0.0, 0.10))
    assert (p.imu_latency, p.latency_limit, p.legs_latency) == (0.10, 0.10, 0.0)
    return p, be.generated, build("host", be.generated, targets=["stewart_board"])


@pytest.mark.slow
def test_board_passes_the_injected_delays_true_age_and_tracks_as_the_sim(
        imu_late_variant, compiled, tmp_path):
    """`stewart_board --inject delay-imu@0:10` on "step", built with the IMU's
    latency configured (10 samples): the sim backend tells the controller the
    IMU readings are 10 samples old, so delayed fusion fuses each at its own
    sample. The board's run equals the Python loop's with `delay,value=10,
    group=imu` (the sim's own age bookkeeping) on the same noise, sample for
    sample, and meets the issue's figure (e_t final <= 0.02; told age 0, as
    main's board was, the same run leaves the legs' limits at 3.36 s: the
    supervisor's leg-limit FAULT, exit 3). Before the first late reading
    arrives the IMU reads NaN on both (dropped)."""
    from runtime_py.native.compiled import read_constants
    from runtime_py.sim.backends import CompiledBackend
    p, folder, _ = imu_late_variant
    be = CompiledBackend(compiled)
    be.constants, be.generated, be.params_sha256 = read_constants(folder), folder, p.sha256
    res = sil.sil_compare("step", p, compiled, "ideal", "servo", 0, None, "host", "c", tmp_path,
                            generated=folder, inject=["delay-imu@0:10"],
                            faults=["delay,value=10,group=imu"], backend=be)
    assert res["exit_code"] == 0, res["stderr"]
    b, py = res["board"], res["python"]
    print(f"\nboard e_t final {b['e_t_final']:.5f}, Python loop {py['e_t_final']:.5f}; "
          + ", ".join(f"{k} {v:.1e}" for k, v in res["difference"].items()))
    assert b["measurement_ages"]["imu_max"] == 10 and b["measurement_ages"]["legs_max"] == 0
    assert b["measurement_ages"]["late"] == [0] * 12          # within the horizon: none refused
    assert b["e_t_final"] <= 0.02
    assert max(res["difference"].values()) <= sil.SIL_TOLERANCE
    assert b["e_t_final"] == pytest.approx(py["e_t_final"], rel=1e-9)
    assert b["status_counts"] == py["status_counts"]
    assert np.isnan(read_timeseries(res["log"])["y"][:10, 6:]).all()


@pytest.mark.slow
def test_json_has_the_metric_keys_of_runtime_py_sim(params, compiled, tmp_path, host_build):
    res = sil.sil_compare("dancing", params, compiled, "p16", "servo", 1, 2.0, "host", "c",
                            tmp_path)
    b, p = res["board"], res["python"]
    assert set(p) <= set(b), sorted(set(p) - set(b))
    assert set(b) - set(p) == BOARD_KEYS
    for key in ("scenario", "params_sha256", "actuators", "drive", "sample_time", "mode", "seed",
                "noise_scale", "sensor_std", "controller", "feedforward", "velocity_reference"):
        assert b[key] == p[key], key
    assert b["supervisor"]["final_state"] == "IDLE" and b["supervisor"]["fault"] is None
    assert [(t["from"], t["to"]) for t in b["supervisor"]["transitions"]] == [
        ("INIT", "IDLE"), ("IDLE", "RUN"), ("RUN", "IDLE")]
    timing = b["timing"]
    assert timing["free_run"] is True and timing["latency_us"] is None
    assert timing["periods"] == b["n_samples"] + 1 and timing["deadline_misses"] == 0
    assert b["outputs"]["zero_at_exit"] is True and b["log"]["dropped"] == 0
    assert b["noise"] == {"source": "file", "file": str(res["noise"]), "rows_file": 201,
                          "rows_generated": 0}


@pytest.mark.slow
@pytest.mark.parametrize("legs", ["ideal", "p16"])
def test_the_log_reads_back_and_replays_pass(legs, params, compiled, tmp_path, host_build,
                                             capsys):
    res = sil.sil_compare("step", params, compiled, legs, "servo", 0, 5.0, "host", "c",
                            tmp_path)
    log = read_timeseries(res["log"])
    assert log["provenance"]["program"] == "stewart_board"
    assert log["provenance"]["params_sha256"] == params.sha256
    assert (log["duty"] is not None) == (legs == "p16")
    assert log["t"].size == 501 and np.all(np.isfinite(log["xi"]))
    assert runtime_main(["replay", str(res["log"]), "--out", str(tmp_path / "replay.csv")]) == 0
    out = capsys.readouterr().out
    assert "replay: PASS" in out and "steps not STEWART_OK: 0" in out


@pytest.mark.slow
def test_the_sil_and_bench_commands(tmp_path, host_build, capsys):
    assert runtime_main(["board-sil", "dancing", "--actuators", "p16", "--duration", "1",
                         "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "board SIL: PASS: largest relative difference 0.00e+00" in out
    assert (tmp_path / "board.csv").exists() and (tmp_path / "python.json").exists()
    assert runtime_main(["board-bench", "--seconds", "0.2"]) == 0
    table = capsys.readouterr().out.splitlines()
    assert table[0].startswith("loop latency of stewart_board (host")
    rows = [ln for ln in table if ln.lstrip().startswith(("100 Hz", "1000 Hz"))]
    assert len(rows) == 4 and "normal (--no-rt)" in rows[1]


@pytest.mark.sanitize
def test_the_sanitized_board_program_is_clean(tmp_path):
    """The whole program under AddressSanitizer and UBSan: P16 legs, homing, a
    CSV log and a fault."""
    from runtime_py.native.c_build import build
    exe = build("host", sanitize=True) / "board" / "stewart_board"
    for extra in ([], ["--inject", "nan-channel@0.5:2"]):
        proc = subprocess.run([str(exe), "--io", "sim", "--scenario", "dancing", "--duration",
                               "1", "--free-run", "--actuators", "p16", "--sim-start",
                               "0,0,0.33,0,0,0", "--log", str(tmp_path / "l.csv"), *extra],
                              capture_output=True, text=True)
        assert proc.returncode == (3 if extra else 0), proc.stderr
        assert "Sanitizer" not in proc.stderr and "runtime error" not in proc.stderr


# ---- the board's own noise, CSV references, homing --------------------------------

def _run(*args, target="host", **kw):
    return board.run(list(args), target, **kw)


@pytest.mark.slow
def test_own_generator_is_deterministic_per_seed(tmp_path, host_build):
    runs = []
    for seed in (5, 5, 6):
        js = tmp_path / f"m{len(runs)}.json"
        proc = _run("--io", "sim", "--scenario", "dancing", "--duration", "2", "--free-run",
                    "--seed", seed, "--json", js, "--quiet")
        assert proc.returncode == 0, proc.stderr
        runs.append(json.loads(js.read_text()))
    assert runs[0]["e_t_rms"] == runs[1]["e_t_rms"] != runs[2]["e_t_rms"]
    assert runs[0]["noise"]["source"].startswith("xoshiro256**")
    assert runs[0]["noise"]["rows_generated"] == 201


@pytest.mark.slow
def test_csv_reference_equals_runtime_pys(params, compiled, tmp_path, host_build):
    """A CSV of poses only on an uneven time grid, resampled by the C^2 spline
    (scenarios.quintic_resample; scenario.c's to the bit): the same reference
    samples and the same loop."""
    t = np.array([0.0, 0.37, 1.0, 1.55, 2.4, 3.0])
    q = np.zeros((t.size, 6))
    q[:, 2] = [0.32, 0.34, 0.36, 0.35, 0.33, 0.34]
    q[:, 3] = 0.05 * np.sin(t)
    q[:, 5] = [0, 0.02, 0.05, 0.03, -0.01, 0.0]
    path = tmp_path / "wave.csv"
    np.savetxt(path, np.hstack([t[:, None], q]), fmt="%.17g", delimiter=",",
               header="t,x,y,z,phi,theta,psi", comments="")
    res = sil.sil_compare(str(path), params, compiled, "ideal", "servo", 2, None, "host", "c",
                            tmp_path)
    assert res["exit_code"] == 0, res["stderr"]
    log = read_timeseries(res["log"])
    from runtime_py.sim import scenarios
    ref = scenarios.load(str(path), params.sample_time, params=params)
    for name in ("q_des", "qd_des", "qdd_des"):
        np.testing.assert_array_equal(log[name], getattr(ref, name))
    assert max(res["difference"].values()) <= sil.SIL_TOLERANCE
    assert res["board"]["scenario"] == "wave"


@pytest.mark.slow
@pytest.mark.parametrize("legs", ["p16", "ideal"])
def test_homing_when_the_platform_starts_elsewhere(legs, tmp_path, host_build):
    js = tmp_path / "m.json"
    proc = _run("--io", "sim", "--scenario", "dancing", "--duration", "3", "--free-run",
                "--actuators", legs, "--sim-start", "0.01,0,0.35,0,0,0.05", "--json", js)
    assert proc.returncode == 0, proc.stderr
    m = json.loads(js.read_text())
    tr = m["supervisor"]["transitions"]
    assert [(x["from"], x["to"]) for x in tr] == [("INIT", "IDLE"), ("IDLE", "HOMING"),
                                                 ("HOMING", "RUN"), ("RUN", "IDLE")]
    assert "HOMING -> RUN (homed" in proc.stdout
    assert tr[2]["t"] < (5.0 if legs == "p16" else 8.0)          # 33 mm at 10 or 23 mm/s
    assert m["n_samples"] == 301 and m["outputs"]["zero_at_exit"]


# ---- the supervisor in the program: faults, exit paths ------------------------------

#: (inject, legs, fault source, period of the fault): injected at t = 1 s, period 100;
#: the channel budgets: a leg 10 periods, the IMU 100; saturation 50
FAULTS = [
    ("estop@1", "ideal", "estop", 100),
    ("channel-error@1", "ideal", "io-read", 100),
    ("nan-channel@1:3", "p16", "channel", 110),
    ("nan-channel@1:10", "ideal", "channel", 200),
    ("leg-limit@1:2", "p16", "leg-limit", 100),
    # the governed stage: with the servo, leg 1, forced to full duty whatever
    # it is commanded, reads as a leg that does not follow its duty and is
    # declared weak (WARN_LEG_WEAK) at period 149, one before the saturation budget
    ("saturate@1", "p16:governed", "saturation", 150),
    ("nan-output@1", "p16", "control", 100),
    (f"status@1:{contracts.ERR_NUMERIC}", "ideal", "estimator", 100),
    (f"status@1:{contracts.WARN_ESTIMATE_LOST}", "p16", "estimator", 100),
    (f"status@1:{contracts.ERR_ILL_CONDITIONED}", "ideal", "control", 100),
    # re-initialized in every period: the counters never move, the status does;
    # more than 50 periods (0.5 s) in a row
    (f"status@1:{contracts.WARN_REINITIALIZED}", "ideal", "reinit", 150),
    (f"status@1:{contracts.WARN_REINITIALIZED}", "p16", "reinit", 150),
    # isolated channels leave the pose unobservable (WARN_UNOBSERVABLE): at once
    (f"status@1:{contracts.WARN_UNOBSERVABLE}", "ideal", "unobservable", 100),
    (f"status@1:{contracts.WARN_UNOBSERVABLE}", "p16", "unobservable", 100),
    ("write-error@1", "p16", "io-write", 100),
    ("link-lost@1", "ideal", "link", 100),
]


@pytest.mark.slow
@pytest.mark.parametrize("spec,legs,source,period", FAULTS)
def test_each_fault_source_drives_fault_with_zero_duty_in_its_period(spec, legs, source, period,
                                                                    tmp_path, host_build):
    js, log = tmp_path / "m.json", tmp_path / "log.csv"
    legs, _, drive = legs.partition(":")            # "p16:STAGE": that drive stage
    proc = _run("--io", "sim", "--scenario", "step", "--duration", "3", "--free-run",
                "--actuators", legs, *(("--drive", drive) if drive else ()), "--inject", spec,
                "--json", js, "--log", log)
    assert proc.returncode == 3, proc.stderr
    m = json.loads(js.read_text())
    sv, out = m["supervisor"], m["outputs"]
    assert sv["final_state"] == "FAULT" and m["exit_code"] == 3
    assert sv["fault"]["source"] == source and sv["fault"]["period"] == period
    assert sv["transitions"][-1]["to"] == "FAULT" and sv["transitions"][-1]["period"] == period
    # the periods before the fault wrote a command (the plant advanced), the fault's did not
    assert out["writes"] == period and out["last_nonzero_sample"] == period - 1
    assert out["zero_at_exit"] and out["last_command"] == [0.0] * 6
    assert f"exit: FAULT ({source} at t = {period / 100:.3f} s" in proc.stdout
    assert m["faults"] == [spec]
    read_timeseries(log)                       # the log of a faulted run reads back too


def _sim_log(tmp_path, name, *inject):
    """The log of 2 s of "step" on ideal legs (seed 4, free run) with the
    injections given; a fault later in the run is allowed (exit 3)."""
    log = tmp_path / f"{name}.csv"
    args = [a for spec in inject for a in ("--inject", spec)]
    proc = _run("--io", "sim", "--scenario", "step", "--duration", "2", "--free-run",
                "--actuators", "ideal", "--seed", "4", "--log", log, "--quiet", *args)
    assert proc.returncode in (0, 3), proc.stderr
    ts = read_timeseries(log)
    assert ts["t"].size > 120
    np.testing.assert_allclose(ts["t"], np.arange(ts["t"].size) * 0.01, rtol=0, atol=1e-9)
    return ts


def _sensor_noise(ts, compiled):
    """(N, 12) y - h(xi) of a board log: h the generated sensor model at the
    logged true state (the noise of each sample, and the injections)."""
    meas = compiled.functions["measurement"]
    out = np.empty_like(ts["y"])
    for k, xi in enumerate(ts["xi"]):
        meas.in_buf[0][:] = xi
        meas.call()
        out[k] = ts["y"][k] - meas.out_buf[0]
    return out


def _truth(ts, compiled, k):
    meas = compiled.functions["measurement"]
    meas.in_buf[0][:] = ts["xi"][k]
    meas.call()
    return meas.out_buf[0].copy()


@pytest.fixture(scope="module")
def fault_free_log(tmp_path_factory, host_build):
    return _sim_log(tmp_path_factory.mktemp("board_base"), "base")


@pytest.mark.slow
def test_injected_stuck_channel_is_frozen_in_the_log(tmp_path, fault_free_log, compiled):
    """stuck-channel@0.5:3: s3 reads, from sample 50 on, exactly its reading at
    sample 50 (the fault-free run's) while the true leg moves; the other channels
    keep their own noise (y - h(xi) as fault-free)."""
    base, ts = fault_free_log, _sim_log(tmp_path, "stuck", "stuck-channel@0.5:3")
    n = ts["t"].size
    np.testing.assert_array_equal(ts["y"][:51], base["y"][:51])
    assert np.all(ts["y"][50:, 2] == base["y"][50, 2])
    true_s3 = [_truth(ts, compiled, k)[2] for k in (50, n - 1)]
    assert abs(true_s3[1] - true_s3[0]) > 1e-3          # the leg moved, its reading did not
    others = [c for c in range(12) if c != 2]
    np.testing.assert_allclose(_sensor_noise(ts, compiled)[:, others],
                               _sensor_noise(base, compiled)[:n, others], rtol=0, atol=1e-12)


def test_injected_drift_grows_in_the_log(tmp_path, fault_free_log, compiled):
    """drift-channel@0.5:2: s2 reads, from sample 50 on, its fault-free reading
    plus 1 mm/s times the time since 0.5 s; the other channels keep their noise."""
    base, ts = fault_free_log, _sim_log(tmp_path, "drift", "drift-channel@0.5:2")
    n = ts["t"].size
    np.testing.assert_array_equal(ts["y"][:50], base["y"][:50])
    k = np.arange(50, n)
    np.testing.assert_allclose(_sensor_noise(ts, compiled)[50:, 1] - _sensor_noise(base, compiled)[50:n, 1],
                               0.001 * 0.01 * (k - 50), rtol=0, atol=1e-12)
    others = [c for c in range(12) if c != 1]
    np.testing.assert_allclose(_sensor_noise(ts, compiled)[:, others],
                               _sensor_noise(base, compiled)[:n, others], rtol=0, atol=1e-12)


@pytest.mark.parametrize("spec,late,n_late", [("delay-imu@1:5", list(range(6, 12)), 5),
                                             ("delay-legs@1:3", list(range(6)), 3),
                                             ("delay@1:2", list(range(12)), 2)])
def test_injected_delay_makes_its_group_late_in_the_log(spec, late, n_late, tmp_path,
                                                        fault_free_log, compiled):
    """From sample 100 on the group's readings are h(xi[k - N]) + noise[k - N] (the
    noise the fault-free run drew at sample k - N), the other channels h(xi[k]) +
    noise[k]; before, the fault-free readings."""
    base, ts = fault_free_log, _sim_log(tmp_path, "late", spec)
    n = ts["t"].size
    np.testing.assert_array_equal(ts["y"][:100], base["y"][:100])
    noise = _sensor_noise(base, compiled)
    prompt = [c for c in range(12) if c not in late]
    for k in range(100, n):
        y_late = _truth(ts, compiled, k - n_late)[late] + noise[k - n_late, late]
        np.testing.assert_allclose(ts["y"][k, late], y_late, rtol=0, atol=1e-12)
        if prompt:
            np.testing.assert_allclose(ts["y"][k, prompt],
                                       _truth(ts, compiled, k)[prompt] + noise[k, prompt],
                                       rtol=0, atol=1e-12)


@pytest.mark.slow
def test_stuck_encoders_isolated_then_unobservable_fault_with_zero_duty(tmp_path, host_build):
    """The board's own injections: legs 2 and 5 frozen at 1 s run on
    (WARN_CHANNEL_ISOLATED, the IMU and four legs fix the pose); with the IMU's
    angles frozen too the controller declares WARN_UNOBSERVABLE once the legs are
    isolated, and the supervisor
    FAULTs (source unobservable) within 0.5 s, with zero duty. (The IMU's
    angles frozen too: isolated, so four legs remain; one NaN angle alone
    would leave the pose observable, 4 legs and 2 angles.)"""
    js = tmp_path / "m.json"
    stuck = ("--inject", "stuck-channel@1:2", "--inject", "stuck-channel@1:5")
    proc = _run("--io", "sim", "--scenario", "step", "--duration", "3", "--free-run",
                *stuck, "--json", js, "--quiet")
    assert proc.returncode == 0, proc.stderr
    m = json.loads(js.read_text())
    isolated, unobservable = str(contracts.WARN_CHANNEL_ISOLATED), str(contracts.WARN_UNOBSERVABLE)
    assert m["supervisor"]["fault"] is None and m["condition_counts"].get(isolated, 0) > 150
    assert unobservable not in m["condition_counts"]
    imu = [a for ch in (7, 8, 9) for a in ("--inject", f"stuck-channel@1:{ch}")]
    proc = _run("--io", "sim", "--scenario", "step", "--duration", "3", "--free-run",
                *stuck, *imu, "--json", js, "--quiet")
    assert proc.returncode == 3, proc.stderr
    m = json.loads(js.read_text())
    sv, out = m["supervisor"], m["outputs"]
    assert sv["fault"]["source"] == "unobservable"
    assert 100 < sv["fault"]["period"] <= 150
    assert out["zero_at_exit"] and out["last_command"] == [0.0] * 6
    assert out["writes"] == sv["fault"]["period"]


def test_no_imu_runs_on_the_legs_alone(tmp_path, host_build):
    js = tmp_path / "m.json"
    proc = _run("--io", "sim", "--scenario", "step", "--duration", "3", "--free-run",
                "--inject", "nan-channel@0:10", "--no-imu", "--json", js, "--quiet")
    assert proc.returncode == 0, proc.stderr
    m = json.loads(js.read_text())
    nan = str(contracts.WARN_MEASUREMENT_NONFINITE)
    assert m["supervisor"]["fault"] is None and m["status_counts"] == {nan: 301}
    assert m["condition_counts"] == {nan: 301}          # wx NaN in every sample, nothing else


@pytest.mark.slow
def test_deadline_misses_beyond_the_budget_fault(tmp_path, host_build):
    """A real stall of 150 ms at 100 Hz: 14 periods skipped, more than the budget (5 in
    1 s; 10 with the [board] section's)."""
    js = tmp_path / "m.json"
    proc = _run("--io", "sim", "--scenario", "step", "--duration", "1", "--inject",
                "stall@0.3:150", "--json", js, "--quiet")
    assert proc.returncode == 3, proc.stderr
    m = json.loads(js.read_text())
    fault, t = m["supervisor"]["fault"], m["timing"]
    assert fault["source"] == "deadline"
    assert t["deadline_misses"] >= 1 and t["periods_skipped"] >= 11
    assert 30 < fault["period"] <= 30 + 1 + t["periods_skipped"]
    out = m["outputs"]          # periods 0..30 wrote (fewer if the busy machine made a miss)
    assert out["zero_at_exit"] and out["writes"] <= 31 and out["last_nonzero_sample"] == out["writes"] - 1
    assert t["latency_us"]["max"] > 100000
    # the same stall with the budget off: the run goes on to its end
    proc = _run("--io", "sim", "--scenario", "step", "--duration", "1", "--inject",
                "stall@0.3:150", "--miss-budget", "-1", "--json", js, "--quiet")
    assert proc.returncode == 0 and json.loads(js.read_text())["supervisor"]["fault"] is None


@pytest.mark.slow
def test_sigterm_holds_then_stops_with_zero_duty(params, tmp_path, host_build, capsys):
    js, log = tmp_path / "m.json", tmp_path / "log.csv"
    proc = _run("--io", "sim", "--scenario", "step", "--duration", "3", "--free-run",
                "--actuators", "p16", "--inject", "sigterm@1", "--json", js, "--log", log)
    assert proc.returncode == 0, proc.stderr
    m = json.loads(js.read_text())
    tr = [(x["period"], x["from"], x["to"]) for x in m["supervisor"]["transitions"]]
    assert tr == [(0, "INIT", "IDLE"), (0, "IDLE", "RUN"), (100, "RUN", "HOLD"),
                  (150, "HOLD", "IDLE")]
    assert m["supervisor"]["stop_reason"] == "SIGTERM" and m["n_samples"] == 100
    assert m["outputs"]["zero_at_exit"] and m["outputs"]["writes"] == 150
    # the HOLD rows are the controller's too: the whole log replays
    assert runtime_main(["replay", str(log), "--out", str(tmp_path / "r.csv")]) == 0
    assert "replay: PASS" in capsys.readouterr().out


@pytest.mark.slow
def test_a_real_signal_to_the_real_time_loop(tmp_path, host_build):
    """SIGTERM from outside during a paced run: HOLD, then exit 0 at zero duty;
    two SIGINTs: the hold is cut short."""
    for sig, count in ((signal.SIGTERM, 1), (signal.SIGINT, 2)):
        js = tmp_path / f"{sig}.json"
        p = subprocess.Popen(board.executable() + ["--io", "sim", "--scenario", "step",
                                                    "--duration", "20", "--hold", "1",
                                                    "--json", str(js), "--quiet"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        time.sleep(0.4)
        for _ in range(count):
            p.send_signal(sig)
            time.sleep(0.05)
        out, err = p.communicate(timeout=10)
        assert p.returncode == 0, err
        m = json.loads(js.read_text())
        sv = m["supervisor"]
        assert [x["to"] for x in sv["transitions"]] == ["IDLE", "RUN", "HOLD", "IDLE"]
        held = sv["transitions"][3]["period"] - sv["transitions"][2]["period"]
        assert (100 <= held <= 105) if count == 1 else (held < 20)      # 1 s, or cut short
        assert m["outputs"]["zero_at_exit"] and m["timing"]["periods"] > 30
        assert sv["stop_reason"] == ("SIGTERM" if sig == signal.SIGTERM else "SIGINT")


def test_real_time_loop_at_1khz_measures_latency(tmp_path, host_build):
    js = tmp_path / "m.json"
    proc = _run("--io", "sim", "--scenario", "step", "--duration", "3", "--rate", "1000",
                "--miss-budget", "-1", "--json", js, "--quiet")
    assert proc.returncode == 0, proc.stderr
    t = json.loads(js.read_text())["timing"]
    assert t["rate_hz"] == 1000 and not t["free_run"]
    assert t["periods"] + t["periods_skipped"] == 302
    lat = t["latency_us"]
    assert 0 <= lat["mean"] <= lat["max"] and sum(n for _, n in lat["histogram"]) \
        + lat["overflow_over_1000"] == t["periods"]
    assert isinstance(t["realtime"], bool) and isinstance(t["memory_locked"], bool)
    if not t["realtime"]:
        assert "warning: not all real-time settings are permitted" in proc.stderr


BAD_INPUT = [
    (["--io", "sim"], "--scenario is required"),
    (["--scenario", "walk"], "walk: neither a scenario (step, dancing) nor an existing CSV file"),
    (["--scenario", "step", "--frobnicate", "1"], "unknown option '--frobnicate'"),
    (["--scenario", "step", "--rate", "-5"], "--rate must be a number in"),
    (["--scenario", "step", "--priority", "0"], "--priority must be a number in [1, 99]"),
    (["--scenario", "step", "--seed", "-1"], "--seed must be an integer >= 0"),
    (["--scenario", "step", "--drive", "turbo"], "--drive must be static|feedforward|governed|servo"),
    (["--scenario", "step", "--inject", "meteor@1"], "unknown fault 'meteor'"),
    (["--scenario", "step", "--inject", "status@1"], "status needs an argument"),
    (["--scenario", "step", "--inject", "delay-imu@1:101"],
     "the argument of delay-imu must be an integer in [1, 100]"),
    (["--scenario", "step", "--inject", "stuck-channel@1:13"],
     "the argument of stuck-channel must be an integer in [1, 12]"),
    (["--scenario", "step", "--noise-file", "/nonexistent.csv"], "--noise-file /nonexistent.csv: cannot be read"),
    (["--scenario", "step", "--io", "myrio", "--free-run"], "are for --io sim"),
    (["--scenario", "step", "--json", "/"], "--json /: is a folder"),
    (["--scenario", "step", "--sim-start", "1,2"], "--sim-start must be six numbers"),
    (["--scenario", "step", "--sim-start", "0,0,0.6,0,0,0"], "the sim's start pose puts leg 1 at"),
]


@pytest.mark.parametrize("args,message", BAD_INPUT)
def test_bad_input_is_one_error_line_and_exit_2(args, message, host_build):
    proc = _run(*args)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith("stewart_board: error: ")
    assert message in proc.stderr, proc.stderr
    assert proc.stdout == ""


def test_bad_csv_reference_names_the_row(tmp_path, host_build):
    path = tmp_path / "bad.csv"
    path.write_text("t,x,y,z,phi,theta,psi\n0,0,0,0.32,0,0,0\n0.5,0,0,0.9,0,0,0\n")
    proc = _run("--io", "sim", "--scenario", path)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1
    assert "bad: row 3: the pose is outside the workspace: leg" in proc.stderr
    path.write_text("0,0,0,0.32,0,0,0\n1,0,0,abc,0,0,0\n")
    proc = _run("--io", "sim", "--scenario", path)
    assert proc.returncode == 2 and "bad: row 2: not a number: 'abc'" in proc.stderr
