"""What the two command lines (``python -m modelgen`` and ``python -m
runtime_py``) share: a parameter file loaded for a command, its warnings
printed once per command; a path as the user reads it; argparse's positive
integer; the program's name as it was called.
"""
from __future__ import annotations

import argparse
import hashlib
import math
import os
import sys
import warnings
from pathlib import Path

from .params import ParameterWarning, load_params

#: the parameter warnings this command has printed (each is printed once)
_printed_warnings: set[str] = set()


def start_command() -> None:
    """Forget the warnings printed so far: a command called in-process after
    another prints its parameter files' warnings again."""
    _printed_warnings.clear()


def print_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """``warnings.showwarning`` for a command line: a ParameterWarning as one
    ``warning:`` line on stderr, once per command (no source line, no
    category); any other warning as Python prints it."""
    if issubclass(category, ParameterWarning):
        if str(message) not in _printed_warnings:
            _printed_warnings.add(str(message))
            print(f"warning: {message}", file=sys.stderr)
        return
    print(warnings.formatwarning(message, category, filename, lineno, line), end="",
          file=sys.stderr if file is None else file)


def command_warnings():
    """The warnings filter and printer of a command (a context manager): every
    ParameterWarning, however deep the code that issues it, as :func:`print_warning`."""
    manager = warnings.catch_warnings()

    class _Clean:
        def __enter__(self):
            manager.__enter__()
            warnings.simplefilter("always", ParameterWarning)
            warnings.showwarning = print_warning

        def __exit__(self, *exc):
            return manager.__exit__(*exc)
    return _Clean()


def progress_line(text: str) -> None:
    """A line on stderr before a wait of seconds or more (a compile, generation, a
    fit, a large file): on a terminal, or wherever ``STEWART_PROGRESS=1`` (a
    log that wants them); pipes and tests otherwise keep stderr for errors."""
    if os.environ.get("STEWART_PROGRESS") == "1" or sys.stderr.isatty():
        print(text, file=sys.stderr, flush=True)


#: the environment variable that says how often a parameter file's warnings show:
#: "once" (default: once per file and machine), "always" (every command), "never"
WARNINGS_ENV = "STEWART_PARAM_WARNINGS"


def warnings_record() -> Path:
    """The per-machine record of the parameter warnings already shown
    (``$XDG_CACHE_HOME/stewart-codegen/parameter-warnings.txt``, default
    ``~/.cache``): one line per (file sha256, warning), safe to delete."""
    cache = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(cache) / "stewart-codegen" / "parameter-warnings.txt"


def _shown_before(key: str) -> bool:
    """Whether the warning ``key`` was shown on this machine; records it if not
    (an unwritable record: shown every time)."""
    record = warnings_record()
    try:
        if key in record.read_text().split():
            return True
    except OSError:
        pass
    try:
        record.parent.mkdir(parents=True, exist_ok=True)
        with record.open("a") as f:
            f.write(key + "\n")
    except OSError:
        pass
    return False


def load_command_params(path):
    """The parameter file ``path`` (None: the shipped default) as
    :func:`modelgen.params.load_params` loads it. Each of its warnings is
    printed on stderr once per command (:func:`start_command`), and by default
    only the first time on this machine for this file's contents
    (:data:`WARNINGS_ENV`: ``always`` every time, ``never`` not at all)."""

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ParameterWarning)
        params = load_params(path)
    how = os.environ.get(WARNINGS_ENV, "once")
    for w in caught:
        text = str(w.message)
        if text in _printed_warnings or how == "never":
            continue
        _printed_warnings.add(text)
        if how != "always":
            key = hashlib.sha256(f"{params.sha256}\n{text}".encode()).hexdigest()[:32]
            if _shown_before(key):
                continue
            text += (f" (shown once for this file on this machine: {WARNINGS_ENV}=always "
                     "shows it every time, =never not at all)")
        print(f"warning: {text}", file=sys.stderr)
    return params


def display_path(path) -> str:
    """``path`` relative to the current directory when it is under it, else as given."""
    try:
        return str(Path(path).resolve().relative_to(Path.cwd()))
    except ValueError:
        return str(path)


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, not {value}")
    return value


def seed(text: str) -> int:
    """argparse type: a noise seed, an integer in [0, 2**64) (the C runtimes'
    uint64 seed; numpy's SeedSequence takes no negative one)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if not 0 <= value < 2**64:
        raise argparse.ArgumentTypeError(f"must be in [0, 2**64), not {value}")
    return value


def _finite(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, not {text}")
    return value


def nonnegative_float(text: str) -> float:
    """argparse type: a finite number >= 0."""
    value = _finite(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, not {value:g}")
    return value


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    value = _finite(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, not {value:g}")
    return value


def port(text: str, lowest: int = 1) -> int:
    """argparse type: a TCP/UDP port, an integer in [1, 65535]."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if not lowest <= value <= 65535:
        raise argparse.ArgumentTypeError(f"must be a port in [{lowest}, 65535], not {value}")
    return value


def port_or_any(text: str) -> int:
    """argparse type: a port in [0, 65535], 0 for any free one."""
    return port(text, lowest=0)


def prog_name(module: str) -> str:
    """How the user called the command: ``python -m <module>`` or the script's name."""
    name = Path(sys.argv[0]).name if sys.argv and sys.argv[0] else module
    return f"python -m {module}" if name in ("__main__.py", "-m", "-c", "") else name
