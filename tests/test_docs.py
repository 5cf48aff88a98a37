"""The documentation: the CLI reference's synopses match the command lines'
--help, the site builds strictly (a dead link fails it), the README is a short
front page whose relative links all resolve."""
from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from modelgen.cli import build_parser as modelgen_parser
from runtime_py.cli.main import build_parser as runtime_parser

REPO = Path(__file__).resolve().parent.parent
CLI_PAGE = REPO / "docs" / "reference" / "cli.md"
SYNOPSIS = re.compile(r"^\.venv/bin/python -m (modelgen|runtime_py) ([a-z-]+)(.*)$")
#: the pages `make results` writes (docs/results/); the nav names them
RESULTS = ("index", "paper", "faults", "monte-carlo", "drive", "identification", "speed",
           "latency", "board")
README_MAX_LINES = 200


def _synopses() -> dict[tuple[str, str], set[str]]:
    """(tool, command) -> the options the CLI reference's synopsis lines name."""
    text = CLI_PAGE.read_text()
    found: dict[tuple[str, str], set[str]] = {}
    for block in re.findall(r"```sh\n(.*?)```", text, re.S):
        for line in block.splitlines():
            m = SYNOPSIS.match(line.strip())
            if m:
                usage = m.group(3).split("#")[0]
                found.setdefault((m.group(1), m.group(2)), set()).update(
                    re.findall(r"--[a-z][a-z-]*", usage))
    return found


def _options(parser, command: str) -> set[str]:
    """The options --help shows: not a hidden one (help=SUPPRESS), a removed
    option kept only to say that it was removed, which the reference leaves out."""
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return {o for a in sub.choices[command]._actions for o in a.option_strings
            if o.startswith("--") and o != "--help" and a.help != argparse.SUPPRESS}


def _commands(parser) -> set[str]:
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return set(sub.choices)


@pytest.mark.parametrize("tool,parser", [("modelgen", modelgen_parser),
                                         ("runtime_py", runtime_parser)])
def test_every_command_has_a_synopsis_with_exactly_its_options(tool, parser):
    synopses = _synopses()
    p = parser()
    for command in sorted(_commands(p)):
        named = set().union(*[v for (t, c), v in synopses.items() if t == tool and c == command]
                            or [set()])
        assert (tool, command) in synopses, f"no synopsis of {tool} {command} in {CLI_PAGE.name}"
        assert named == _options(p, command), (
            f"{tool} {command}: {CLI_PAGE.name} names {sorted(named)}, --help has "
            f"{sorted(_options(p, command))}")
    # and no synopsis of a command that does not exist
    for t, c in synopses:
        if t == tool:
            assert c in _commands(p), f"{CLI_PAGE.name}: a synopsis of {tool} {c}, no such command"


def test_console_scripts_name_themselves(monkeypatch):
    from modelgen.cli_common import prog_name

    monkeypatch.setattr("sys.argv", ["/somewhere/bin/runtime-py"])
    assert prog_name("runtime_py") == "runtime-py"
    monkeypatch.setattr("sys.argv", ["/somewhere/runtime_py/__main__.py"])
    assert prog_name("runtime_py") == "python -m runtime_py"


# ---- the site ---------------------------------------------------------------------

def _site_copy(tmp_path: Path) -> Path:
    """The sources of the site in a scratch folder: mkdocs.yml, docs/ and what
    the hook reads; placeholders for results pages `make results` has not
    written yet (the nav names them)."""
    root = tmp_path / "repo"
    root.mkdir()
    shutil.copy2(REPO / "mkdocs.yml", root / "mkdocs.yml")
    shutil.copytree(REPO / "docs", root / "docs")
    for part in ("runtime_c/include", "runtime_c/apps/board", "modelgen", "generated"):
        shutil.copytree(REPO / part, root / part,
                        ignore=shutil.ignore_patterns("__pycache__", "*.so", "*.o"))
    (root / "docs" / "results").mkdir(exist_ok=True)
    for name in RESULTS:
        page = root / "docs" / "results" / f"{name}.md"
        if not page.exists():
            page.write_text(f"# {name}\n\nNot written yet: `make results`.\n")
    return root


def _build(root: Path, tmp_path: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    return subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict",
                           "--site-dir", str(tmp_path / "site")],
                          cwd=root, capture_output=True, text=True, env=env, timeout=300)


@pytest.mark.slow
def test_the_site_builds_strictly_without_a_warning(tmp_path):
    root = _site_copy(tmp_path)
    run = _build(root, tmp_path)
    log = run.stdout + run.stderr
    assert run.returncode == 0, log
    assert "WARNING" not in log, log
    site = tmp_path / "site"
    # the pages made at build time from the sources are there and not empty
    for page in ("reference/c-api.html", "reference/status-codes.html",
                 "reference/parameters.html", "reference/functions.html"):
        assert (site / page).stat().st_size > 5000, page
    c_api = (site / "reference" / "c-api.html").read_text()
    assert "stewart_controller_step_duty" in c_api
    status = (site / "reference" / "status-codes.html").read_text()
    assert "STEWART_WARN_MEASUREMENT_LATE" in status and "homing-timeout" in status
    # every nav page was built (a page missing from docs/ fails the build above)
    assert (site / "guides" / "board.html").exists()


@pytest.mark.slow
@pytest.mark.parametrize("breakage", ["dead link", "dead anchor", "missing nav page"])
def test_a_broken_site_fails_the_strict_build(tmp_path, breakage):
    root = _site_copy(tmp_path)
    page = root / "docs" / "guides" / "parameters.md"
    if breakage == "dead link":
        page.write_text(page.read_text() + "\nSee [nowhere](no-such-page.md).\n")
    elif breakage == "dead anchor":
        page.write_text(page.read_text() + "\nSee [nowhere](simulation.md#no-such-section).\n")
    else:
        (root / "docs" / "results" / "speed.md").unlink()
    run = _build(root, tmp_path)
    assert run.returncode != 0, f"{breakage}: the strict build passed\n{run.stdout}{run.stderr}"


# ---- the README -------------------------------------------------------------------

def test_the_readme_is_short():
    lines = (REPO / "README.md").read_text().splitlines()
    assert len(lines) <= README_MAX_LINES, f"README.md has {len(lines)} lines (at most {README_MAX_LINES})"


def test_every_relative_link_of_the_readme_exists():
    text = (REPO / "README.md").read_text()
    targets = re.findall(r"\]\(([^)\s]+)\)", text) + re.findall(r'src="([^"]+)"', text)
    relative = [t for t in targets if not re.match(r"^[a-z]+:|^#", t)]
    assert relative, "the README links into the docs"
    for target in relative:
        path = target.split("#", 1)[0]
        assert (REPO / path).exists(), f"README.md links to {target}, which does not exist"


def test_the_readme_keeps_the_two_commands():
    text = (REPO / "README.md").read_text()
    assert "## The two commands" in text
    block = text.split("## The two commands", 1)[1].split("```sh", 1)[1].split("```", 1)[0]
    assert [line.split()[:2] for line in block.strip().splitlines()] == [["make", "run"],
                                                                         ["make", "test"]]
