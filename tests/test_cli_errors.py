"""A user's mistake gets one clear error line and a documented exit code, never
a traceback, and nothing already written is lost or half-replaced."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from modelgen.cli import main as modelgen_main
from runtime_py.cli.main import main as runtime_main

REPO = Path(__file__).resolve().parent.parent


def error_lines(captured) -> list[str]:
    return [line for line in captured.err.splitlines() if not line.startswith("warning:")]


def assert_one_error(capsys, code, expected_code, *fragments):
    cap = capsys.readouterr()
    assert code == expected_code, cap
    lines = error_lines(cap)
    assert len(lines) == 1 and lines[0].startswith("error: "), cap.err
    for f in fragments:
        assert f in lines[0], lines[0]
    assert "Traceback" not in cap.err
    return lines[0]


@pytest.mark.slow
def test_generate_into_a_file_is_refused_and_the_file_kept(tmp_path, capsys):
    target = tmp_path / "notes.txt"
    target.write_text("mine")
    assert_one_error(capsys, modelgen_main(["generate", "--out", str(target)]), 2,
                     "is not a folder")
    assert target.read_text() == "mine"


@pytest.mark.slow
def test_generate_into_a_folder_with_foreign_files_is_refused(tmp_path, capsys):
    (tmp_path / "keep.txt").write_text("mine")
    assert_one_error(capsys, modelgen_main(["generate", "--out", str(tmp_path)]), 2, "keep.txt")
    assert (tmp_path / "keep.txt").read_text() == "mine"


@pytest.mark.slow
def test_summary_never_overwrites_another_platforms_code(tmp_path, capsys):
    other = tmp_path / "other.toml"
    other.write_text((REPO / "modelgen" / "default_params.toml").read_text()
                     .replace("mass = 0.528", "mass = 0.6"))
    gen = tmp_path / "gen"
    assert modelgen_main(["generate", "--params", str(other), "--out", str(gen)]) == 0
    before = {p.name: p.read_bytes() for p in gen.iterdir()}
    capsys.readouterr()
    assert_one_error(capsys, modelgen_main(["summary", "--out", str(gen)]), 4,
                     "another parameter file", "left as it is")
    assert {p.name: p.read_bytes() for p in gen.iterdir()} == before
    # the same parameters: up to date, nothing rewritten
    assert modelgen_main(["summary", "--params", str(other), "--out", str(gen)]) == 0
    assert "up to date" in capsys.readouterr().out


@pytest.mark.parametrize("main", [modelgen_main, runtime_main])
def test_bench_repeats_must_be_positive(main, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["bench", "--repeats", "0"])
    assert exc.value.code == 2
    assert "--repeats: must be at least 1, not 0" in capsys.readouterr().err


def test_sim_out_an_existing_file(tmp_path, capsys):
    target = tmp_path / "out.txt"
    target.write_text("mine")
    assert_one_error(capsys, runtime_main(["sim", "step", "--out", str(target), "--no-plots"]),
                     2, "is not a folder")
    assert target.read_text() == "mine"


@pytest.mark.parametrize("argv", [["hmi", "--sim"], ["hmi", "--sim", "--port", "0", "--no-browser"],
                                  ["hmi", "--board", "127.0.0.1:5600", "--sim"]])
def test_hmi_sim_was_removed(argv, capsys, monkeypatch):
    """``hmi --sim`` (removed: the page runs on the board program's host build,
    ``--sil``) says so in one line, exit code 2, and starts nothing."""
    import runtime_py.pc.hmi.server
    monkeypatch.setattr(runtime_py.pc.hmi.server, "main", lambda args: pytest.fail("the HMI started"))
    line = assert_one_error(capsys, runtime_main(argv), 2, "--sim was removed", "--sil")
    assert line == ("error: --sim was removed: the page runs on the board program's host build "
                    "(--sil, the default)")


@pytest.mark.parametrize("damage", ["garbage", "no functions", "missing"])
def test_a_corrupt_manifest(tmp_path, capsys, damage):
    gen = tmp_path / "gen"
    shutil.copytree(REPO / "generated", gen)
    if damage == "garbage":
        (gen / "manifest.json").write_text("{ not json")
    elif damage == "no functions":
        (gen / "manifest.json").write_text(json.dumps({"params_sha256": "x"}))
    else:
        (gen / "manifest.json").unlink()
    assert_one_error(capsys, runtime_main(["sim", "step", "--generated", str(gen), "--no-plots",
                                           "--out", str(tmp_path / "o")]), 2, "manifest.json")


def test_replay_of_a_folder(tmp_path, capsys):
    assert_one_error(capsys, runtime_main(["replay", str(tmp_path)]), 2, "is a folder")


def test_a_typo_in_the_first_data_row_is_not_a_header(tmp_path, capsys):
    path = tmp_path / "typo.csv"
    path.write_text("0,0,0,0.4,0,0,0\n0.5,0,0,0.4x,0,0,0\n1,0,0,0.4,0,0,0\n".replace(
        "0,0,0,0.4,0,0,0\n0.5", "0,0,0,0.4o,0,0,0\n0.5", 1))
    assert_one_error(capsys, runtime_main(["sim", str(path), "--no-plots",
                                           "--out", str(tmp_path / "o")]), 2, "row 1:", "0.4o")


def test_a_trajectory_outside_the_workspace_names_row_and_leg(tmp_path, capsys):
    path = tmp_path / "high.csv"
    path.write_text("t,x,y,z,phi,theta,psi\n0,0,0,0.4,0,0,0\n1,0,0,0.4,0,0,0\n"
                    "2,0,0,0.6,0,0,0\n3,0,0,0.4,0,0,0\n")
    line = assert_one_error(capsys, runtime_main(["sim", str(path), "--no-plots",
                                                  "--out", str(tmp_path / "o")]), 2, "row 4:")
    assert "leg 1 would be 0.6" in line and "outside its limits" in line
    assert not (tmp_path / "o").exists()


def test_a_trajectory_within_the_controllers_leg_margin_is_refused(tmp_path, capsys, params):
    """A pose 2 mm inside a leg's limit passed the check and the controller (which
    keeps 5 mm, LEG_LENGTH_MARGIN) refused it in the run, which then stopped at
    3.21 s: the file is refused up front, naming the margin."""
    from runtime_py.sim.scenarios import leg_lengths_of_poses

    lo, hi = 0.40, 0.60                     # z where the longest leg is max_length - 2 mm
    target = params.max_length - 0.002
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if leg_lengths_of_poses(np.array([[0, 0, mid, 0, 0, 0]]), params).max() < target:
            lo = mid
        else:
            hi = mid
    path = tmp_path / "near.csv"
    path.write_text(f"t,x,y,z,phi,theta,psi\n0,0,0,0.4,0,0,0\n1,0,0,{lo!r},0,0,0\n"
                    "2,0,0,0.4,0,0,0\n")
    line = assert_one_error(capsys, runtime_main(["sim", str(path), "--no-plots",
                                                  "--out", str(tmp_path / "o")]), 2, "row 3:")
    assert "within the controller's 5 mm margin" in line and "0.468" in line
    assert not (tmp_path / "o").exists()


def test_a_well_formed_file_reads_as_row_by_row_and_a_comment_is_no_number(tmp_path):
    """The one-pass parse of a well-formed file gives the row-by-row reading's
    numbers; a '#' line, which numpy would skip as a comment, is still refused."""
    from runtime_py.sim import scenarios

    rows = "\n".join(f"{0.1 * k!r}, 0, 0, {0.4 + 0.001 * k!r}, 0, 0, 0" for k in range(50))
    text = "t,x,y,z,phi,theta,psi\n\n" + rows + "\n"
    fast = scenarios._well_formed_rows(text)
    assert fast is not None
    assert np.array_equal(fast, scenarios._checked_rows(tmp_path / "f.csv", text))
    commented = text.replace("\n\n", "\n# made by hand\n")
    assert scenarios._well_formed_rows(commented) is None
    (tmp_path / "c.csv").write_text(commented)
    with pytest.raises(scenarios.TrajectoryError, match="row 2: not a number"):
        scenarios.read_rows(tmp_path / "c.csv")


@pytest.mark.slow
def test_a_run_that_stops_keeps_its_time_series_and_plots(tmp_path, capsys):
    """The paper's loop diverges (docs/guides/simulation.md): the samples before the stop are written."""
    out = tmp_path / "run"
    code = runtime_main(["sim", "step", "--paper", "--out", str(out),
                         "--json", str(out / "metrics.json")])
    cap = capsys.readouterr()
    assert code == 3
    assert "leg 6 is 0.47" in cap.err and "outside its limits" in cap.err
    assert f"are in {out}" in cap.err or "timeseries.csv" in cap.err
    from runtime_py.report.timeseries import read_timeseries

    ts = read_timeseries(out / "timeseries.csv")
    assert 200 < ts["t"].size < 400 and ts["provenance"]["mode"] == "paper"
    # the last row written is the last sample before the legs left their limits
    assert np.all(np.isfinite(ts["xi"]))
    for png in ("positions.png", "velocities.png", "forces.png", "errors.png"):
        assert (out / png).stat().st_size > 10_000
    m = json.loads((out / "metrics.json").read_text())
    assert "outside its limits" in m["stopped"] and m["n_samples"] == ts["t"].size


@pytest.mark.slow
def test_the_inertia_warning_shows_once_per_command(tmp_path, capsys):
    assert runtime_main(["sim", "dancing", "--no-plots", "--out", str(tmp_path / "o")]) == 0
    warnings = [line for line in capsys.readouterr().err.splitlines() if "triangle" in line]
    assert len(warnings) == 1, warnings


def test_a_files_warning_shows_once_per_machine_unless_asked(tmp_path, monkeypatch, capsys):
    """The inertia warning printed on every command was noise: by default it shows
    the first time a file's contents are loaded on a machine (the record under
    XDG_CACHE_HOME), always or never when STEWART_PARAM_WARNINGS says so."""
    from modelgen.cli_common import load_command_params, start_command, warnings_record

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))

    def shown(how):
        monkeypatch.setenv("STEWART_PARAM_WARNINGS", how)
        start_command()
        load_command_params(None)
        return [line for line in capsys.readouterr().err.splitlines() if "triangle" in line]
    first = shown("once")
    assert len(first) == 1 and "shown once for this file on this machine" in first[0]
    assert shown("once") == [] and warnings_record().is_file()
    assert len(shown("always")) == 1 and shown("never") == []
    other = tmp_path / "other.toml"            # another file's contents: its own first time
    other.write_text((REPO / "modelgen" / "default_params.toml").read_text() + "\n# mine\n")
    monkeypatch.setenv("STEWART_PARAM_WARNINGS", "once")
    start_command()
    load_command_params(other)
    assert len([l for l in capsys.readouterr().err.splitlines() if "triangle" in l]) == 1


@pytest.mark.parametrize("after_s", [0.3, 1.0, 6.0])
def test_ctrl_c_on_hmi_is_no_traceback(after_s, host_build):
    """Ctrl-C, the documented way to stop ``hmi``, gave two tracebacks; while the
    command line loads it gave one. Now: exit 0 once it serves (its way to stop),
    130 before, and no traceback at any moment."""
    import signal

    proc = subprocess.Popen([sys.executable, "-m", "runtime_py", "hmi", "--no-browser",
                             "--port", "0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    time.sleep(after_s)
    proc.send_signal(signal.SIGINT)
    try:
        out, err = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        raise AssertionError(f"hmi did not stop on Ctrl-C: {err[-500:]}")
    assert "Traceback" not in err, err
    assert proc.returncode in (0, 130), (proc.returncode, err)


def test_an_output_that_cannot_be_made_is_named_as_given_before_any_work(tmp_path, capsys):
    """`modelgen generate --out /proc/nope` named its temporary sibling
    (/proc/.nope.new-...); `sim --out /proc/nope` ran 60 s before failing to
    write. Both now name the path asked for, and sim refuses it up front."""
    assert modelgen_main(["generate", "--out", "/proc/nope"]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("error:")]
    assert err == ["error: /proc/nope: cannot be written there (No such file or directory)"]
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    for out in ("/proc/nope", str(blocker / "run")):
        code = runtime_main(["sim", "step", "--no-plots", "--out", out])
        cap = capsys.readouterr()
        assert code == 2 and "loop:" not in cap.out            # refused before the run
        lines = error_lines(cap)
        assert len(lines) == 1 and out in lines[0] and ".new-" not in lines[0], cap.err
    line = assert_one_error(capsys, runtime_main(
        ["sim", "step", "--no-plots", "--out", str(tmp_path / "o"), "--json", "/proc/x.json"]),
        2, "/proc/x.json", "--json")
    assert not (tmp_path / "o").exists()


def test_a_time_series_cut_short_names_its_row_not_numpys_hint(tmp_path, capsys):
    from runtime_py.report.timeseries import COLUMNS

    row = ",".join(["0.0"] * len(COLUMNS))
    log = tmp_path / "cut.csv"
    log.write_text(",".join(COLUMNS) + "\n" + row + "\n" + row + "\n" + row[:40] + "\n")
    line = assert_one_error(capsys, runtime_main(["replay", str(log)]), 2, "cut.csv: row 4:")
    assert "a time-series row has 61" in line and "usecols" not in line


def test_replay_judges_the_logs_provenance(params):
    from runtime_py.cli.replay import replay_mode
    from runtime_py.cli_common import UsageError

    prov = {"params_sha256": params.sha256, "mode": "default", "fl_at_true_state": "0",
            "feedforward": "1", "velocity_reference": "paper", "use_ekf": "1", "saturate": "1"}
    assert replay_mode(prov, params, paper_flag=False) == "default"
    assert replay_mode(dict(prov, mode="paper", feedforward="0"), params, False) == "paper"
    assert replay_mode(None, params, paper_flag=True) == "paper"       # cannot check: the flag
    with pytest.raises(UsageError, match="other|not from"):
        replay_mode(dict(prov, params_sha256="0" * 64), params, False)
    with pytest.raises(UsageError, match="default mode, not the paper mode"):
        replay_mode(prov, params, paper_flag=True)
    for key, value in (("fl_at_true_state", "1"), ("velocity_reference", "zero"),
                       ("use_ekf", "0"), ("feedforward", "0")):
        with pytest.raises(UsageError, match=f"cannot judge.*{key}={value}"):
            replay_mode(dict(prov, **{key: value}), params, False)


def test_waits_of_seconds_say_what_they_are(tmp_path, monkeypatch, capsys):
    """Generation, a fit and a large trajectory file print a line before their
    wait (on a terminal, or with STEWART_PROGRESS=1; never in a pipe otherwise)."""
    from runtime_py.sim import scenarios

    monkeypatch.setenv("STEWART_PROGRESS", "1")
    assert modelgen_main(["generate", "--out", str(tmp_path / "gen")]) == 0
    assert "generating from default_params.toml: " in capsys.readouterr().err
    path = tmp_path / "traj.csv"
    path.write_text("t,x,y,z,phi,theta,psi\n0,0,0,0.4,0,0,0\n1,0,0,0.41,0,0,0\n")
    monkeypatch.setattr(scenarios, "BIG_FILE_BYTES", 10)
    scenarios.load(str(path), 0.01)
    assert "reading traj.csv (0 MB): parsing" in capsys.readouterr().err
    monkeypatch.setenv("STEWART_PROGRESS", "0")
    scenarios.load(str(path), 0.01)
    assert capsys.readouterr().err == ""          # not a terminal, not asked: quiet
