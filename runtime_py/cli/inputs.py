"""What the command groups share: the compiled model of a folder of generated code
(refusing one of other parameters), an output folder, the ``--params`` and
``--generated`` options."""
from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from modelgen import paths

from runtime_py.cli_common import UsageError


def compiled_model(params, generated: Path):
    """The compiled model of ``generated``, refusing a folder made from other parameters."""
    from runtime_py.native.compiled import (
        CompiledModel, GeneratedError, ProvenanceError, read_manifest,
    )

    generated = Path(generated)
    if not generated.is_dir():
        raise UsageError(f"{generated}: not a folder of generated code "
                         "(run `python -m modelgen generate --out FOLDER`)")
    try:
        read_manifest(generated)
        cm = CompiledModel(generated)
        cm.check_params(params)
    except (GeneratedError, ProvenanceError) as exc:
        raise UsageError(str(exc)) from None
    return cm


def check_writable(path: Path, what: str = "--out") -> None:
    """Refuse, before any work, a path that cannot be made: its nearest existing
    folder cannot take a new entry (a probe folder made there and removed at once:
    the kernel's own answer, as root too)."""

    parent = Path(path).absolute().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise UsageError(f"{path}: {parent} is not a folder ({what})")
    try:
        Path(tempfile.mkdtemp(prefix=".stewart-probe-", dir=parent)).rmdir()
    except OSError as exc:
        raise UsageError(f"{path}: cannot be written there ({exc.strerror or exc}; {what})") \
            from None


def output_folder(path: Path) -> Path:
    """An output folder that can be written (made when the run writes): refused
    if it is an existing file, or if it could not be made."""
    if path.exists() and not path.is_dir():
        raise UsageError(f"{path}: exists and is not a folder (--out names the output folder)")
    if not path.exists():
        check_writable(path)
    return path


def add_model_options(p: argparse.ArgumentParser) -> None:
    """``--params`` and ``--generated``, for a command that runs the generated code."""
    p.add_argument("--params", type=Path, default=None,
                   help="parameter file (default: the shipped one); generated/ must match it")
    p.add_argument("--generated", type=Path, default=paths.default_generated(),
                   help="folder of the generated code (default: generated/ of the "
                        "checkout; installed: ./generated if present, else the shipped one)")
