"""The README's command synopses match the command lines' --help."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

from modelgen.cli import build_parser as modelgen_parser
from runtime_py.cli import build_parser as runtime_parser

REPO = Path(__file__).resolve().parent.parent
SYNOPSIS = re.compile(r"^\.venv/bin/python -m (modelgen|runtime_py) ([a-z-]+)(.*)$")


def _synopses() -> dict[tuple[str, str], set[str]]:
    """(tool, command) -> the options the README's synopsis lines name."""
    text = (REPO / "README.md").read_text()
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
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return {o for a in sub.choices[command]._actions for o in a.option_strings
            if o.startswith("--") and o != "--help"}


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
        assert (tool, command) in synopses, f"no README synopsis of {tool} {command}"
        assert named == _options(p, command), (
            f"{tool} {command}: README names {sorted(named)}, --help has "
            f"{sorted(_options(p, command))}")


def test_console_scripts_name_themselves(monkeypatch):
    from modelgen.cli import prog_name

    monkeypatch.setattr("sys.argv", ["/somewhere/bin/runtime-py"])
    assert prog_name("runtime_py") == "runtime-py"
    monkeypatch.setattr("sys.argv", ["/somewhere/runtime_py/__main__.py"])
    assert prog_name("runtime_py") == "python -m runtime_py"
