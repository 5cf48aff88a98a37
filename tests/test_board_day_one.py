"""stewart_board's day-one modes (runtime_c/apps/board/day_one.c, issue 22 item 4):
--self-test, --timing and --check-wiring against the sim backend on the host,
and --timing under qemu-arm (the ARM build). The timing tests check the
report's shape (bins, counts summing to the samples, percentiles ordered,
max >= p99), never the times."""
from __future__ import annotations

import json
import re
import tomllib
from pathlib import Path

import pytest

from runtime_py.native import board

REPO = Path(__file__).resolve().parent.parent
CONFIG = (REPO / "generated" / "stewart_board_config.h").read_text()


def _names(kind):
    return re.search(rf"STEWART_BOARD_{kind}_NAME\[6\] = \{{(.*?)\}}", CONFIG).group(1) \
        .replace('"', "").replace(" ", "").split(",")


def _run(*args, target="host"):
    return board.run(list(args), target, timeout=300)


def _one_error_line(proc, code=2):
    assert proc.returncode == code, (proc.stdout, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("stewart_board: error: "), proc.stderr


# ---- --self-test -----------------------------------------------------------------

def test_self_test_prints_the_wiring_table_and_passes(host_build):
    proc = _run("--self-test", "--io", "sim")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rows = [l.split() for l in proc.stdout.splitlines() if re.match(r"^[1-6] ", l)]
    assert [r[0] for r in rows] == ["1", "2", "3", "4", "5", "6"]
    for kind, col in (("PWM", 1), ("IN1", 2), ("IN2", 3), ("POT", 4)):
        assert [r[col] for r in rows] == _names(kind), kind
    assert all(r[-1] == "ok" for r in rows)
    assert re.search(r"estop A/DIO13 .* read released +ok", proc.stdout)
    assert "self-test: as expected (exit code 0)" in proc.stdout


@pytest.mark.parametrize("inject, code, line", [
    ("nan-channel@0:3", 5, r"^3 .* OFF$"),
    ("leg-limit@0:2", 0, r"^2 .* ok$"),              # inside the margin: not off
    ("estop@0", 6, r"^estop .* ACTIVE +OFF$"),
    ("channel-error@0", 5, r"^read: status -2$"),
])
def test_self_test_exits_non_zero_on_anything_off(inject, code, line, host_build):
    proc = _run("--self-test", "--io", "sim", "--inject", inject)
    assert proc.returncode == code, proc.stdout + proc.stderr
    assert re.search(line, proc.stdout, re.M), proc.stdout
    assert f"(exit code {code})" in proc.stdout


# ---- --timing --------------------------------------------------------------------

def _check_timing_report(js: dict, stdout: str, samples: int):
    assert js["samples"] == samples
    assert js["io_failures"] == 0 and js["controller_refused"] == 0    # every step a real one
    assert js["step_clock"] in ("perf_cycles", "clock_monotonic")
    assert set(js["series"]) == {"step", "period_jitter", "latency"}
    for name, s in js["series"].items():
        h = s["histogram"]
        edges, counts = h["edges_us"], h["counts"]
        assert len(counts) == len(edges) and h["last_bin_open"], name
        assert edges == sorted(edges) and len(set(edges)) == len(edges), name
        assert sum(counts) == s["samples"] == samples, name
        assert s["min_us"] <= s["p50_us"] <= s["p90_us"] <= s["p99_us"] <= s["p99_9_us"] <= s["max_us"]
        assert s["min_us"] <= s["mean_us"] <= s["max_us"]
        # the smallest sample lies in the lowest non-empty bin, the largest in the highest
        low = min(i for i, c in enumerate(counts) if c)
        assert edges[low] <= s["min_us"] and (low + 1 == len(edges) or s["min_us"] < edges[low + 1])
        top = max(i for i, c in enumerate(counts) if c)
        assert edges[top] <= s["max_us"] and (top + 1 == len(edges) or s["max_us"] < edges[top + 1])
        # the printed histogram has the same non-empty bins and counts
        printed = re.search(rf"^{'jitter' if name == 'period_jitter' else name} +n (\d+).*\n((?:  \[.*\n)+)",
                            stdout, re.M)
        assert printed and int(printed.group(1)) == samples, stdout
        got = [int(l.split()[3]) for l in printed.group(2).splitlines()]
        assert got == [c for c in counts if c], (name, got, counts)


@pytest.mark.slow
def test_timing_on_the_host_reports_a_well_formed_histogram(tmp_path, host_build):
    js = tmp_path / "t.json"
    proc = _run("--timing", "--io", "sim", "--seconds", "1", "--no-rt", "--json", js)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    _check_timing_report(json.loads(js.read_text()), proc.stdout, 100)
    assert f"timing: written to {js}" in proc.stdout


def test_timing_under_qemu_arm_prints_its_histogram(tmp_path, myrio_build):
    js = tmp_path / "t.json"
    proc = _run("--timing", "--io", "sim", "--seconds", "0.5", "--no-rt", "--json", js, target="myrio")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    _check_timing_report(json.loads(js.read_text()), proc.stdout, 50)


def test_timing_default_json_is_in_the_current_folder(tmp_path, host_build):
    exe = board.executable("host")
    import subprocess
    proc = subprocess.run(exe + ["--timing", "--seconds", "0.1", "--no-rt"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert json.loads((tmp_path / "stewart_board_timing.json").read_text())["samples"] == 10


@pytest.mark.parametrize("args", [
    ["--timing", "--seconds", "0"], ["--timing", "--seconds", "-1"], ["--timing", "--seconds", "x"],
    ["--timing", "--seconds", "1e9"], ["--timing", "--json", "/nonexistent-folder/t.json"],
    ["--self-test", "--io", "foo"], ["--self-test", "--timing"], ["--check-wiring", "--duty", "0.9"],
    ["--check-wiring", "--sim-reverse-leg", "7"], ["--self-test", "--bogus", "1"],
    ["--check-wiring", "--out", "/nonexistent-folder/w.toml"], ["--self-test", "--json", "x.json"],
])
def test_day_one_bad_input_is_one_line_and_exit_2(args, tmp_path, host_build):
    _one_error_line(_run(*args))


# ---- --check-wiring --------------------------------------------------------------

def _fragment(path):
    text = path.read_text()
    return text, tomllib.loads(text)["board"]


def test_check_wiring_passes_on_the_sim_and_writes_the_fragment(tmp_path, host_build):
    out = tmp_path / "w.toml"
    out.write_text("old contents\n")
    proc = _run("--check-wiring", "--io", "sim", "--out", out)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    moved = [float(m) for m in re.findall(r"^leg \d .*: ([+-][\d.]+) mm at duty \+0\.30.*: ok$",
                                          proc.stdout, re.M)]
    assert len(moved) == 6 and all(1.0 < m < 30.0 for m in moved), proc.stdout
    text, frag = _fragment(out)
    assert frag["in1"] == _names("IN1") and frag["in2"] == _names("IN2")
    assert "all 6 legs move the right way" in text and text.count("direction +1") == 6
    assert not list(tmp_path.glob("*.tmp"))


def test_check_wiring_detects_a_leg_wired_backwards(tmp_path, host_build):
    out = tmp_path / "w.toml"
    proc = _run("--check-wiring", "--io", "sim", "--out", out, "--sim-reverse-leg", "3")
    assert proc.returncode == 5, proc.stdout + proc.stderr
    assert re.search(r"^leg 3 .*: -[\d.]+ mm at duty \+0\.30.*OFF: moved the wrong way", proc.stdout, re.M)
    assert not re.search(r"^leg [4-6] ", proc.stdout, re.M), "it must stop at the leg off"
    text, frag = _fragment(out)
    in1, in2 = _names("IN1"), _names("IN2")
    assert frag["in1"] == in1[:2] + [in2[2]] + in1[3:] and frag["in2"] == in2[:2] + [in1[2]] + in2[3:]
    assert "leg 3: direction -1 (reversed)" in text and "leg 4: not checked" in text


def test_check_wiring_refuses_to_move_with_the_estop_active(tmp_path, host_build):
    out = tmp_path / "w.toml"
    proc = _run("--check-wiring", "--io", "sim", "--out", out, "--inject", "estop@0")
    assert proc.returncode == 6, proc.stdout + proc.stderr
    assert "is active: nothing moved" in proc.stdout and not out.exists()
    assert not re.search(r"^leg \d", proc.stdout, re.M)


def test_check_wiring_stops_when_the_estop_goes_active(tmp_path, host_build):
    out = tmp_path / "w.toml"
    proc = _run("--check-wiring", "--io", "sim", "--out", out, "--inject", "estop@1")
    assert proc.returncode == 6, proc.stdout + proc.stderr
    assert "STOPPED: the E-stop input became active (outputs at zero)" in proc.stdout
    assert "not checked" in out.read_text()


def test_check_wiring_says_when_a_leg_does_not_move(tmp_path, host_build):
    """A duty inside the P16's dead band does not move a leg: reported, not passed."""
    out = tmp_path / "w.toml"
    proc = _run("--check-wiring", "--io", "sim", "--out", out, "--duty", "0.01")
    assert proc.returncode == 5, proc.stdout + proc.stderr
    assert re.search(r"^leg 1 .*OFF: moved less than 1\.0 mm", proc.stdout, re.M)


# ---- the myrio backend (on a stand-in of NI's sources made of the fake) ----------

@pytest.fixture(scope="module")
def standin_board(tmp_path_factory):
    """stewart_board with the myrio backend, built on a folder laid out like NI's
    C Support for myRIO made of the fake (as test_board_myrio does for the library)."""
    import shutil
    import subprocess
    from runtime_py.native.c_build import SOURCE
    fake = SOURCE / "tests" / "fakes" / "myrio"
    ni = tmp_path_factory.mktemp("ni") / "source"
    (ni / "csupport").mkdir(parents=True)
    for h in ("MyRio.h", "NiFpga.h", "MyRio1900.h", "AIO.h", "DIO.h", "PWM.h", "fake_myrio.h"):
        shutil.copy(fake / h, ni / "csupport" / h)
    shutil.copy(fake / "fake_myrio.c", ni / "MyRio.c")
    for c in ("NiFpga.c", "AIO.c", "DIO.c", "PWM.c"):
        (ni / c).write_text("/* stand-in */\ntypedef int stand_in;\n")
    (ni / "csupport" / "NiFpga_MyRio1900Fpga60.h").write_text("/* stand-in */\n")
    # a folder of the build root, as the other builds: the suite's compiler cache
    # (tests/conftest.py) serves what this build shares with them
    from modelgen import paths
    out = paths.build_root() / "runtime_c" / "host-ni-standin-day-one"
    for cmd in (["cmake", "-S", SOURCE, "-B", out, "-DCMAKE_BUILD_TYPE=Release",
                 f"-DSTEWART_GENERATED_DIR={REPO / 'generated'}", f"-DMYRIO_C_SUPPORT_DIR={ni}"],
                ["cmake", "--build", out, "--target", "stewart_board", "-j", "2"]):
        proc = subprocess.run([str(c) for c in cmd], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return out / "board" / "stewart_board"


@pytest.mark.slow
def test_myrio_backend_day_one_on_the_fake(standin_board, tmp_path):
    """The fake's analog inputs read 0 V: every leg below its stroke. --self-test
    still prints the table, every leg OFF, the E-stop ACTIVE (the MXP input floats
    high, unwired), and exits 6; --timing measures (zero
    duty; the controller refuses those steps, and says so); --check-wiring
    refuses to move (4)."""
    import subprocess
    run = lambda *a: subprocess.run([str(standin_board), *map(str, a)], capture_output=True,
                                    text=True, timeout=120)
    proc = run("--self-test", "--io", "myrio")
    # the fake as it comes: the MXP E-stop input floats high (its pull-up), active
    assert proc.returncode == 6, proc.stdout + proc.stderr
    assert re.search(r"estop A/DIO13 +expected released .* read ACTIVE +OFF", proc.stdout)
    rows = [l.split() for l in proc.stdout.splitlines() if re.match(r"^[1-6] ", l)]
    assert len(rows) == 6 and all(r[-1] == "OFF" and r[-3] == "0.000" for r in rows), proc.stdout
    js = tmp_path / "t.json"
    proc = run("--timing", "--io", "myrio", "--seconds", "0.2", "--no-rt", "--json", js)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    report = json.loads(js.read_text())
    assert report["io"] == "myrio" and report["controller_refused"] == report["samples"] == 20
    proc = run("--check-wiring", "--io", "myrio", "--out", tmp_path / "w.toml")
    assert proc.returncode == 4 and not (tmp_path / "w.toml").exists(), proc.stdout


@pytest.mark.slow
def test_check_wiring_pulses_a_leg_in_its_upper_half_inward_first(tmp_path, host_build):
    """Legs above the middle of their stroke get the pulse inward first (away
    from the end stop), and pass: the direction is judged against that sign."""
    out = tmp_path / "w.toml"
    proc = _run("--check-wiring", "--io", "sim", "--out", out, "--sim-raise", "0.08")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    moved = [float(m) for m in re.findall(r"^leg \d .*: ([+-][\d.]+) mm at duty -0\.30.*: ok$",
                                          proc.stdout, re.M)]
    assert len(moved) == 6 and all(-30.0 < m < -1.0 for m in moved), proc.stdout
    assert _fragment(out)[1]["in1"] == _names("IN1")
