"""`make results` (runtime_py/report/results.py): the pages' stamps, --only and the index,
a failing command (the old page stays, exit 1), bad input (exit 2), atomic writes, and one
real section end to end."""
from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
import time
from pathlib import Path

import pytest

from runtime_py.report import results as R

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable


def _echo(text):
    """A section whose one command prints ``text``."""
    def build(ctx):
        ctx.heading("echo")
        ctx.markdown(ctx.run(["-c", f"print({text!r})"]))
    return build


def _fail(ctx):
    ctx.text(ctx.run(["-c", "print('fine')"]))
    ctx.text(ctx.run(["-c", "import sys; print('| garbage |'); "
                            "sys.stderr.write('boom: the reason\\n'); sys.exit(4)"]))


@pytest.fixture
def fake_sections(monkeypatch):
    secs = [R.Section("alpha", "Alpha", "the first", _echo("| a | b |\n|---|---|\n| 1 | 2 |")),
            R.Section("beta", "Beta", "the second", _echo("beta says 42")),
            R.Section("gamma", "Gamma", "fails", _fail)]
    monkeypatch.setattr(R, "SECTIONS", secs)
    return secs


def test_stamp_and_rendering(fake_sections, tmp_path):
    assert R.main(["--only", "alpha", "beta", "--out", str(tmp_path)]) == 0
    page = (tmp_path / "alpha.md").read_text()
    s = R.read_stamp(tmp_path / "alpha.md")
    code = "print(" + repr("| a | b |\n|---|---|\n| 1 | 2 |") + ")"
    assert s["page"] == "alpha" and s["commands"] == [shlex.join(["python", "-c", code])]
    assert re.fullmatch(r"\d{4}-\d\d-\d\d \d\d:\d\d UTC", s["date"])
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, text=True,
                          capture_output=True).stdout.strip()
    assert re.fullmatch(re.escape(head) + r"(-dirty)?", s["commit"])
    assert f"{os.cpu_count()} cores" in s["machine"] and "unknown CPU" not in s["machine"]
    assert re.fullmatch(r"\d+\.\d\d / \d+\.\d\d / \d+\.\d\d", s["load"])
    assert s["seconds"] >= 0 and s["generator"] == "python -m runtime_py.report.results --only alpha"
    # the Markdown table is a table, not fenced; a text line is fenced
    assert "\n| a | b |\n|---|---|\n| 1 | 2 |\n" in page
    assert "```\nbeta says 42\n```" in (tmp_path / "beta.md").read_text()
    # no path of this machine in a page
    for p in tmp_path.glob("*.md"):
        assert str(ROOT) not in p.read_text() and str(tmp_path) not in p.read_text()


def test_commit_dirty_outside_the_results_folder(tmp_path):
    repo = tmp_path / "repo"
    repo.mkdir()
    git = ["git", "-c", "user.email=t@t", "-c", "user.name=t"]
    subprocess.run(git + ["init", "-q"], cwd=repo, check=True)
    (repo / "a.txt").write_text("a")
    subprocess.run(git + ["add", "a.txt"], cwd=repo, check=True)
    subprocess.run(git + ["commit", "-qm", "a"], cwd=repo, check=True)
    out = repo / "docs" / "results"
    out.mkdir(parents=True)
    (out / "new.md").write_text("x")
    rev = R.commit(repo, out)
    assert re.fullmatch(r"[0-9a-f]{7,}", rev)          # a new page does not make it dirty
    (repo / "a.txt").write_text("changed")
    assert R.commit(repo, out) == rev + "-dirty"


def test_only_keeps_the_other_stamps_in_the_index(fake_sections, tmp_path):
    assert R.main(["--only", "alpha", "beta", "--out", str(tmp_path)]) == 0
    first = R.read_stamp(tmp_path / "alpha.md")
    # a stamp written earlier: the index must show it as read back from the page
    text = (tmp_path / "beta.md").read_text().replace(
        R.read_stamp(tmp_path / "beta.md")["date"], "2001-02-03 04:05 UTC", 1)
    (tmp_path / "beta.md").write_text(text)
    assert R.main(["--only", "alpha", "--out", str(tmp_path)]) == 0
    index = (tmp_path / "index.md").read_text()
    assert "[Beta](beta.md)" in index and "2001-02-03 04:05 UTC" in index
    assert "[Alpha](alpha.md)" in index and first["date"] in index
    assert R.read_stamp(tmp_path / "beta.md")["date"] == "2001-02-03 04:05 UTC"
    row = next(ln for ln in index.splitlines() if ln.startswith("| gamma"))
    assert "not produced yet" in row


def test_a_failing_command_leaves_the_old_page_and_exits_1(fake_sections, tmp_path, capsys):
    old = "<!-- the old page -->\n# Gamma\nthe figures of last time\n"
    (tmp_path / "gamma.md").write_text(old)
    code = R.main(["--out", str(tmp_path)])
    assert code == 1
    assert (tmp_path / "gamma.md").read_text() == old
    assert (tmp_path / "alpha.md").is_file() and (tmp_path / "beta.md").is_file()  # the others
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1
    assert "gamma.md" in err[0] and "exited 4" in err[0] and "sys.exit(4)" in err[0]
    assert "boom: the reason" in err[0]
    index = (tmp_path / "index.md").read_text()
    row = next(ln for ln in index.splitlines() if ln.startswith("| gamma"))
    assert "failed" in row and "exited 4" in row
    assert not list(tmp_path.glob(".*.tmp"))


def test_failed_page_through_the_command_line(tmp_path):
    """The exit code as `make results` sees it: a section list with a failing command, the
    module run as a program (sitecustomize-free: a small driver)."""
    driver = tmp_path / "driver.py"
    driver.write_text(
        "import sys\nfrom runtime_py.report import results as R\n"
        "def bad(ctx):\n    ctx.run(['-c', 'import sys; sys.exit(3)'])\n"
        "R.SECTIONS = [R.Section('bad', 'Bad', 'fails', bad)]\n"
        "sys.exit(R.main(sys.argv[1:]))\n")
    p = subprocess.run([PY, str(driver), "--out", str(tmp_path / "out")], cwd=ROOT, text=True,
                       capture_output=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert p.returncode == 1, p.stderr
    assert "bad.md not written" in p.stderr and "exited 3" in p.stderr
    assert not (tmp_path / "out" / "bad.md").exists()


def test_bad_input_is_one_line_and_exit_2(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    for args, words in ((["--only", "nosuch"], ("--only", "nosuch", "paper")),
                        (["--bogus"], ("--bogus",)),
                        (["--out", str(ROOT / "pyproject.toml")], ("not a folder",))):
        p = subprocess.run([PY, "-m", "runtime_py.report.results", *args], cwd=tmp_path,
                           text=True, capture_output=True, env=env)
        assert p.returncode == 2, (args, p.stderr)
        lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
        assert all(w in lines[0] for w in words), lines
    assert not (ROOT / "docs" / "results" / "nosuch.md").exists()
    h = subprocess.run([PY, "-m", "runtime_py.report.results", "--help"], cwd=tmp_path,
                       text=True, capture_output=True, env=env)
    assert h.returncode == 0 and "0 every page" in h.stdout and "2 bad input" in h.stdout
    for s in R.SECTIONS:
        assert s.name in h.stdout


def test_write_is_atomic(tmp_path, monkeypatch):
    page = tmp_path / "p.md"
    page.write_text("old")

    def broken(src, dst):
        raise KeyboardInterrupt
    monkeypatch.setattr(R.os, "replace", broken)
    with pytest.raises(KeyboardInterrupt):
        R.write_atomic(page, "new")
    assert page.read_text() == "old" and not list(tmp_path.glob(".*.tmp"))
    monkeypatch.undo()
    old_umask = os.umask(0o022)
    try:
        R.write_atomic(page, "new")
    finally:
        os.umask(old_umask)
    assert page.read_text() == "new" and page.stat().st_mode & 0o777 == 0o644


def test_the_page_names_the_docs_link_to():
    assert [s.name for s in R.SECTIONS] == ["paper", "faults", "monte-carlo", "drive",
                                            "identification", "speed", "latency", "board"]


@pytest.mark.slow
def test_a_real_section_end_to_end(tmp_path):
    """`analyze` through the real runner: its thresholds land on the page, stamped."""
    def analyze(ctx):
        ctx.text(ctx.run(["-m", "runtime_py", "analyze"]))
    sec = R.Section("paper", "Paper", "analyze only", analyze)
    ok, seconds = R.produce(sec, tmp_path, True, "python -m runtime_py.report.results --quick",
                            R.commit(ROOT, tmp_path))
    assert ok, seconds
    page = (tmp_path / "paper.md").read_text()
    s = R.read_stamp(tmp_path / "paper.md")
    assert s["commands"] == ["python -m runtime_py analyze"] and s["quick"] is True
    assert "- `python -m runtime_py analyze`" in page
    # analyze's closed-form reference of the notes (erratum 6), computed, not typed here
    assert re.search(r"qd_des as erratum 6 \(zd_des = 0\)\s+0\.0683\d", page)
    assert str(ROOT) not in page and "/tmp/" not in page


@pytest.mark.slow
def test_quick_paper_page_from_sim_json(tmp_path):
    """The real paper section at --quick: the sim table made from --json, the paper's loop
    stopping (exit 3 with its metrics) rendered as a stop, not a failure."""
    p = subprocess.run([PY, "-m", "runtime_py.report.results", "--quick", "--only", "paper",
                        "--out", str(tmp_path)], cwd=ROOT, text=True, capture_output=True,
                       env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert p.returncode == 0, p.stderr
    page = (tmp_path / "paper.md").read_text()
    row = next(ln for ln in page.splitlines() if ln.startswith("| `sim step --paper`"))
    assert "stops:" in row
    row = next(ln for ln in page.splitlines() if ln.startswith("| `sim step`"))
    e_t_final = float(row.split("|")[2])
    assert 0 < e_t_final < 0.02


def test_bars_inside_a_cell_are_escaped():
    """`study faults` prints `peak |de_t|` in its header: a column of its own otherwise."""
    row = R.escape_bars("| fault | peak |de_t| | final e_t |")
    assert row == "| fault | peak \\|de_t\\| | final e_t |"
    assert len(re.split(r"(?<!\\)\|", row)) - 2 == 3
    assert R.escape_bars("|---|---|---|") == "|---|---|---|"
    assert R.escape_bars("| a |  | b \\| c |") == "| a |  | b \\| c |"


def test_killed_run_leaves_the_old_page(tmp_path):
    """SIGTERM in the middle of a page's command: the old page stays, exit 130, the
    run's temporary folder is removed."""
    marker = tmp_path / "started"
    driver = tmp_path / "driver.py"
    driver.write_text(
        "import sys\nfrom runtime_py.report import results as R\n"
        "def slow(ctx):\n"
        "    (ctx.tmp / 'x').write_text('x')\n"
        f"    open({str(marker)!r}, 'w').write(str(ctx.tmp))\n"
        "    ctx.run(['-c', 'import time; time.sleep(30)'])\n"
        "R.SECTIONS = [R.Section('slow', 'Slow', 'sleeps', slow)]\n"
        "sys.exit(R.main(sys.argv[1:]))\n")
    out = tmp_path / "out"
    out.mkdir()
    (out / "slow.md").write_text("old\n")
    p = subprocess.Popen([PY, str(driver), "--out", str(out)], cwd=ROOT, text=True,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    for _ in range(300):
        if marker.exists() and marker.read_text():
            break
        time.sleep(0.1)
    time.sleep(0.5)
    p.terminate()
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert (out / "slow.md").read_text() == "old\n"
    assert not Path(marker.read_text()).exists()
    assert "interrupted" in err
