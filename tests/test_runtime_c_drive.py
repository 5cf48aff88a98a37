"""The C runtime's drive stage (issue 10, P16 legs): C against the Python
controller on driven legs, for the three drive stages, in the closed loop and
by replay (host, sanitizers, and the myRIO build under qemu-arm); the replay's
handling of a log's drive stage; ``sim --controller c --actuators p16``.

Parity is max |C - Python| / max |Python| per column of F, xi_hat and duty,
over the first 3 s of "step" (the reference step at t = 0 and the transient
after it, where the governor is at work). Measured on this machine (pytest -s
prints it): at most a few 1e-12 on the host and under qemu-arm.
"""
from __future__ import annotations

import dataclasses
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from runtime_py.sim import scenarios
from runtime_py.native.c_controller import CController
from runtime_py.report.timeseries import read_timeseries, write_timeseries
from runtime_py.sim.backends import CompiledBackend
from runtime_py.sim.loop import simulate
from runtime_py.sim.options import SimOptions

PARITY_TOLERANCE = 1e-9
ARM_SYSROOT = "/usr/arm-linux-gnueabi"
DRIVES = ("static", "feedforward", "governed", "servo")
SECONDS = 3.0
#: the verdict line of stewart_replay on a log of driven legs
VERDICT = re.compile(r"replay: (PASS|FAIL) max relative difference F (\S+), xi_hat (\S+), "
                     r"duty (\S+) \(tolerance (\S+)\)\n")


@pytest.fixture(scope="session")
def step_head(params):
    """The first SECONDS of "step"."""
    ref = scenarios.load("step", params.sample_time)
    n = int(round(SECONDS / params.sample_time)) + 1
    return dataclasses.replace(ref, t=ref.t[:n], q_des=ref.q_des[:n], qd_des=ref.qd_des[:n],
                               qdd_des=ref.qdd_des[:n])


@pytest.fixture(scope="session")
def python_runs(params, compiled, step_head):
    """The Python controller on P16 legs, one run per drive stage (seed 0)."""
    backend = CompiledBackend(compiled)
    return {d: simulate(step_head, params, backend, SimOptions(seed=0, actuators="p16", drive=d))
            for d in DRIVES}


@pytest.fixture(scope="session")
def driven_logs(python_runs, params, tmp_path_factory):
    """Their time series as `sim` writes them (provenance: actuators=p16 drive=...)."""
    out = tmp_path_factory.mktemp("driven-logs")
    return {d: write_timeseries(r, out / f"step-p16-{d}.csv", params)
            for d, r in python_runs.items()}


def _rel(a, b) -> float:
    """max |a - b| over each column relative to the column's max |b|."""
    scale = np.maximum(np.abs(b).max(axis=0), 1e-300)
    return float((np.abs(a - b) / scale).max())


def _replay(binary, log, *args, emulator=(), text=None):
    if text is None:
        text = Path(log).read_text()
    return subprocess.run([*emulator, str(binary), *args], input=text, capture_output=True,
                          text=True)


def _check_driven_replay(proc, log, label):
    """PASS, every step STEWART_OK (nothing else on stderr), and the figures
    this test computes from the output: F, xi_hat and duty within the bound."""
    assert proc.returncode == 0, proc.stderr
    assert VERDICT.fullmatch(proc.stderr), proc.stderr
    m = VERDICT.fullmatch(proc.stderr)
    assert m.group(1) == "PASS" and float(m.group(5)) == PARITY_TOLERANCE
    ref = read_timeseries(log)
    lines = proc.stdout.strip().splitlines()
    assert lines[0] == ",".join(["t"] + [f"F_{i}" for i in range(6)]
                                + [f"xi_hat_{i}" for i in range(12)]
                                + [f"duty_{i}" for i in range(6)])
    data = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    assert data.shape == (ref["t"].size, 25)
    np.testing.assert_array_equal(data[:, 0], ref["t"])
    figures = {"F": _rel(data[:, 1:7], ref["F"]), "xi_hat": _rel(data[:, 7:19], ref["xi_hat"]),
               "duty": _rel(data[:, 19:25], ref["duty"])}
    print(f"\n{label}: max relative difference to the Python runtime "
          + ", ".join(f"{k} {v:.2e}" for k, v in figures.items()))
    assert max(figures.values()) < PARITY_TOLERANCE
    for k, printed in zip(("F", "xi_hat", "duty"), m.group(2, 3, 4)):
        assert float(printed) == pytest.approx(figures[k], rel=0.06, abs=1e-300)
    assert np.all(np.abs(data[:, 19:25]) <= 1.0)


def test_the_governor_is_at_work_in_the_window(python_runs):
    """The three stages give three different runs: the parity below covers
    the feed-forward and the governor, not only the static map."""
    duty = {d: r.duty for d, r in python_runs.items()}
    assert np.abs(duty["feedforward"] - duty["static"]).max() > 1e-3
    assert np.abs(duty["governed"] - duty["feedforward"]).max() > 1e-2
    for r in python_runs.values():
        assert np.all(r.status == 0) and np.abs(r.duty).max() > 0.1


@pytest.mark.parametrize("drive", DRIVES)
def test_closed_loop_c_controller_on_p16_legs_equals_python(drive, params, compiled, step_head,
                                                            python_runs, host_build):
    """The C controller's duties drive the plant: the same run as the Python
    controller's, forces, duties, estimates and the true trajectory."""
    py = python_runs[drive]
    c = simulate(step_head, params, CompiledBackend(compiled),
                 SimOptions(seed=0, actuators="p16", drive=drive, controller="c"))
    assert c.backend.endswith("C controller") and np.all(c.status == 0)
    figures = {"F": _rel(c.F, py.F), "duty": _rel(c.duty, py.duty),
               "xi_hat": _rel(c.xi_hat, py.xi_hat)}
    print(f"\nclosed loop, {drive}: C against Python "
          + ", ".join(f"{k} {v:.2e}" for k, v in figures.items())
          + f", max |xi_C - xi_py| {np.abs(c.xi - py.xi).max():.1e}")
    assert max(figures.values()) < PARITY_TOLERANCE
    assert np.abs(c.xi - py.xi).max() < 1e-9


@pytest.mark.parametrize("drive", DRIVES)
def test_host_replay_of_a_p16_log_matches_python(drive, driven_logs, host_build):
    proc = _replay(host_build / "stewart_replay", driven_logs[drive])
    _check_driven_replay(proc, driven_logs[drive], f"host replay, {drive}")


@pytest.mark.parametrize("drive", DRIVES)
def test_arm_replay_of_a_p16_log_under_qemu_matches_python(drive, driven_logs, myrio_build):
    proc = _replay(myrio_build / "stewart_replay", driven_logs[drive],
                   emulator=("qemu-arm", "-L", ARM_SYSROOT))
    _check_driven_replay(proc, driven_logs[drive], f"qemu-arm replay, {drive}")


def test_sanitized_replay_of_a_p16_log_is_clean(driven_logs, sanitized_build):
    proc = _replay(sanitized_build / "stewart_replay", driven_logs["governed"])
    _check_driven_replay(proc, driven_logs["governed"], "sanitized replay, governed")


# ---- the replay and a log's drive stage ----------------------------------------

def _without_provenance(log) -> str:
    lines = Path(log).read_text().splitlines(keepends=True)
    assert "actuators=p16" in lines[0]
    return "".join(lines[1:])


def test_replay_takes_the_drive_stage_from_the_log(driven_logs, host_build):
    exe = host_build / "stewart_replay"
    log = driven_logs["governed"]
    ok = _replay(exe, log, "--drive", "governed")               # the same: accepted
    assert ok.returncode == 0 and "PASS" in ok.stderr
    proc = _replay(exe, log, "--drive", "static")
    assert proc.returncode == 2 and proc.stdout == ""
    assert "the log was run with drive=governed, the replay asks for --drive static" in proc.stderr
    proc = _replay(exe, log, "--drive", "fast")
    assert proc.returncode == 2 and "--drive needs static, feedforward, governed or servo" in proc.stderr
    text = Path(log).read_text().replace("drive=governed", "drive=turbo", 1)
    proc = _replay(exe, log, text=text)
    assert proc.returncode == 2 and "cannot replay: the log's legs (actuators=p16 drive=turbo)" \
        in proc.stderr


def test_replay_of_a_p16_log_without_provenance_needs_drive(driven_logs, host_build):
    exe = host_build / "stewart_replay"
    bare = _without_provenance(driven_logs["feedforward"])
    proc = _replay(exe, None, text=bare)
    assert proc.returncode == 2 and "give --drive static|feedforward|governed|servo" in proc.stderr
    proc = _replay(exe, None, "--drive", "feedforward", text=bare)
    warning, verdict = proc.stderr.splitlines()
    assert proc.returncode == 0 and warning.startswith("stewart_replay: warning: the log has no "
                                                       "provenance line")
    assert VERDICT.fullmatch(verdict + "\n").group(1) == "PASS"
    # the wrong stage: the duties differ (the forces do not: only the governor changes the law)
    proc = _replay(exe, None, "--drive", "static", text=bare)
    assert proc.returncode == 1 and VERDICT.search(proc.stderr).group(1) == "FAIL"


def test_replay_refuses_drive_on_an_ideal_log_and_duties_without_a_stage(driven_logs, params,
                                                                         compiled, host_build,
                                                                         step_head, tmp_path):
    exe = host_build / "stewart_replay"
    ideal = write_timeseries(simulate(step_head, params, CompiledBackend(compiled),
                                      SimOptions(seed=0)), tmp_path / "ideal.csv", params)
    proc = _replay(exe, ideal, "--drive", "static")
    assert proc.returncode == 2 and "run on ideal legs" in proc.stderr
    proc = _replay(exe, ideal)                                  # the ideal-leg log as before
    assert proc.returncode == 0
    assert re.fullmatch(r"replay: PASS max relative difference F \S+, xi_hat \S+ "
                        r"\(tolerance 1e-09\)\n", proc.stderr), proc.stderr
    assert "duty" not in proc.stdout
    text = Path(driven_logs["static"]).read_text().replace(" actuators=p16 drive=static", "", 1)
    proc = _replay(exe, None, text=text)
    assert proc.returncode == 2 and "its provenance line names no actuators=p16" in proc.stderr


def test_replay_fails_on_a_tampered_duty(driven_logs, host_build, tmp_path):
    lines = Path(driven_logs["static"]).read_text().splitlines(keepends=True)
    c = lines[1].strip().split(",").index("duty_2")
    fields = lines[150].rstrip("\n").split(",")
    fields[c] = repr(float(fields[c]) + 1e-4)
    lines[150] = ",".join(fields) + "\n"
    proc = _replay(host_build / "stewart_replay", None, text="".join(lines))
    assert proc.returncode == 1
    m = VERDICT.fullmatch(proc.stderr)
    assert m and m.group(1) == "FAIL" and float(m.group(4)) > 1e-6
    assert max(float(m.group(2)), float(m.group(3))) < PARITY_TOLERANCE


# ---- runtime_py: replay and sim -------------------------------------------------

@pytest.mark.slow
def test_runtime_py_replay_of_p16_logs(driven_logs, tmp_path, capsys, host_build):
    from runtime_py.cli.main import main

    log = driven_logs["governed"]
    out = tmp_path / "replay.csv"
    assert main(["replay", str(log), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "default mode, governed drive stage" in text
    assert re.search(r"  duty +max \|C - log\| \S+, relative to each column's scale \S+", text)
    assert "replay: PASS" in text
    assert out.read_text().splitlines()[0].endswith(",duty_5")
    assert main(["replay", str(log), "--drive", "static"]) == 2
    assert "the log was run with drive=governed, not static" in capsys.readouterr().err
    bare = tmp_path / "bare.csv"
    bare.write_text(_without_provenance(log))
    assert main(["replay", str(bare)]) == 2
    assert "give the drive stage it was run with" in capsys.readouterr().err
    assert main(["replay", str(bare), "--drive", "governed"]) == 0
    assert "replay: PASS" in capsys.readouterr().out


def test_runtime_py_replay_of_a_p16_log_on_the_myrio(driven_logs, capsys, myrio_build):
    from runtime_py.cli.main import main

    assert main(["replay", str(driven_logs["feedforward"]), "--target", "myrio"]) == 0
    text = capsys.readouterr().out
    assert "myrio under qemu-arm, default mode, feedforward drive stage" in text
    assert "  duty " in text and "replay: PASS" in text


def test_replay_drive_judges_the_provenance():
    from runtime_py.cli.replay import replay_drive
    from runtime_py.cli_common import UsageError

    p16 = {"actuators": "p16", "drive": "static"}
    assert replay_drive(p16, None, True) == "static"
    assert replay_drive(p16, "static", True) == "static"
    assert replay_drive({}, None, False) is None                # an ideal-leg log
    assert replay_drive(None, None, False) is None
    assert replay_drive(None, "governed", True) == "governed"
    for prov, flag, duty, message in ((p16, "governed", True, "was run with drive=static"),
                                      ({}, "static", False, "ideal legs"),
                                      ({}, None, True, "names no actuators=p16"),
                                      (None, None, True, "no provenance line"),
                                      ({"actuators": "p16", "drive": "x"}, None, True, "drive=x"),
                                      ({"actuators": "p99", "drive": "static"}, None, True,
                                       "actuators=p99")):
        with pytest.raises(UsageError, match=message):
            replay_drive(prov, flag, duty)


@pytest.mark.slow
def test_sim_with_the_c_controller_on_p16_legs(tmp_path, capsys, host_build):
    """The command line: no longer refused; its log replays in its drive stage."""
    from runtime_py.cli.main import main

    out = tmp_path / "run"
    assert main(["sim", "step", "--actuators", "p16", "--drive", "feedforward", "--controller",
                 "c", "--no-plots", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "P16 legs (feedforward drive stage): peak |duty|" in text
    assert "C controller" in text
    log = read_timeseries(out / "timeseries.csv")
    assert log["provenance"]["controller"] == "c" and log["provenance"]["drive"] == "feedforward"
    assert np.all(np.abs(log["duty"]) <= 1.0) and np.abs(log["duty"]).max() > 0.1
    assert main(["replay", str(out / "timeseries.csv")]) == 0
    assert "replay: PASS" in capsys.readouterr().out


def test_ctypes_binding_of_the_drive_stage(params, compiled, host_build):
    lib = host_build / "libstewart_controller.so"
    ctrl = CController("default", lib, drive="static")
    assert ctrl.api_version == 7 and ctrl.drive == "static"
    xi = np.concatenate([params.home_pose, np.zeros(6)])
    y = compiled.measurement(xi)
    z6 = np.zeros(6)
    status, forces, duties = ctrl.step_duty(y, params.home_pose, z6, z6)
    assert status == 0 and np.all(duties > 0) and np.all(duties < 0.5)
    ideal = CController("default", lib)
    assert ideal.step(y, params.home_pose, z6, z6)[0] == 0
    with pytest.raises(ValueError, match="needs a drive stage"):
        ideal.step_duty(y, params.home_pose, z6, z6)
    with pytest.raises(ValueError, match="drive must be one of"):
        CController("default", lib, drive="turbo")


@pytest.mark.parametrize("drive", DRIVES)
def test_numeric_failure_zeroes_the_duties_in_both_controllers(drive, params, compiled,
                                                               host_build):
    """A covariance that overflows in the prediction (ERR_NUMERIC, the fallback
    forces): duty 0 from the Python and the C controller alike, and the
    governor's pose, like the estimate, left as it was."""
    from runtime_py.reference.controller import ERR_NUMERIC, PythonController

    backend = CompiledBackend(compiled)
    py = PythonController(backend, drive=drive)
    c = CController("default", host_build / "libstewart_controller.so", drive=drive)
    xi = np.concatenate([params.home_pose, np.zeros(6)])
    y = compiled.measurement(xi)
    z6 = np.zeros(6)
    q_up = params.home_pose + np.array([0, 0, 0.03, 0, 0, 0])
    for ctrl in (py, c):
        assert ctrl.step(y, q_up, z6, z6)[0] == 0
    np.testing.assert_allclose(c.duties, py.duty, rtol=1e-9, atol=1e-15)
    assert np.abs(py.duty).max() > 0.01
    governed = None if py.governed is None else py.governed.copy()
    huge = np.diag(np.full(12, 1.79e308))
    py.P[:12, :12] = huge
    assert c.set_estimate(c.estimate(), huge) == 0
    for ctrl, duty in ((py, lambda: py.duty), (c, lambda: c.duties)):
        assert ctrl.step(y, q_up, z6, z6)[0] == ERR_NUMERIC
        assert np.all(duty() == 0.0)
    if drive in ("governed", "servo"):
        np.testing.assert_array_equal(py.governed, governed)
