"""A Monte Carlo study's folder: ``spec.json`` (what decides the runs) and
``runs.jsonl`` (one JSON object per finished run, appended, flushed and synced
as the run ends), so that an interrupted study loses nothing.

Opening a folder again with the same spec resumes it: the runs already in
``runs.jsonl`` are skipped. A folder of another spec is refused (the first
field that differs named), and so is a folder with other files but no
``spec.json``: nothing there is touched. A last line cut short by a crash is
dropped (that run is done again); any other unreadable line stops with its
number.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

SPEC = "spec.json"
RUNS = "runs.jsonl"


class StoreError(ValueError):
    """The folder cannot hold this study: one line naming the problem."""


def _first_difference(old: dict, new: dict) -> str:
    for key in sorted(set(old) | set(new)):
        if old.get(key) != new.get(key):
            return (f"{key} = {json.dumps(old.get(key))} there, "
                    f"{json.dumps(new.get(key))} here")
    return ""


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)


class StudyFolder:
    """The folder ``path`` of a study whose spec is the JSON-able dict ``spec``."""

    def __init__(self, path: Path, spec: dict):
        self.path = Path(path)
        self.spec = spec

    @property
    def runs_path(self) -> Path:
        return self.path / RUNS

    def open(self) -> dict[int, dict]:
        """Create the folder (or check its spec) and return the finished runs by index."""
        if self.path.exists() and not self.path.is_dir():
            raise StoreError(f"{self.path}: exists and is not a folder (--out names the "
                             "study's folder)")
        spec_path = self.path / SPEC
        if spec_path.is_file():
            try:
                old = json.loads(spec_path.read_text(encoding="utf-8"))
            except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
                raise StoreError(f"{spec_path}: not readable JSON ({exc}): not a study folder "
                                 "this command can resume") from None
            if old != self.spec:
                raise StoreError(f"{self.path} holds a study of another spec "
                                 f"({_first_difference(old, self.spec)}): give another --out, "
                                 "or the options it was made with")
            return self._read_runs()
        if self.path.is_dir() and any(self.path.iterdir()):
            raise StoreError(f"{self.path}: a folder with files but no {SPEC}: not a study "
                             "folder (give an empty or new --out)")
        self.path.mkdir(parents=True, exist_ok=True)
        _write_atomic(spec_path, json.dumps(self.spec, indent=2, sort_keys=True) + "\n")
        return {}

    def _read_runs(self) -> dict[int, dict]:
        """The records of ``runs.jsonl`` by index; a last line cut short is cut off."""
        path = self.runs_path
        if not path.exists():
            return {}
        data = path.read_bytes()
        runs: dict[int, dict] = {}
        good_end = 0
        lines = data.split(b"\n")
        for number, line in enumerate(lines, 1):
            last = number == len(lines)
            if not line.strip():
                good_end += len(line) + (0 if last else 1)
                continue
            try:
                record = json.loads(line)
                index = record["index"]
            except (ValueError, KeyError, TypeError):
                if last:                 # cut short by a crash: done again
                    break
                raise StoreError(f"{path}: line {number} is not a run record: the folder is "
                                 "damaged (move it away to start again)") from None
            if last:                     # complete JSON but no newline: keep it, end it
                with path.open("ab") as fh:
                    fh.write(b"\n")
            runs.setdefault(int(index), record)
            good_end += len(line) + 1
        if good_end < len(data):
            os.truncate(path, good_end)
        return runs

    def records(self) -> dict[int, dict]:
        """The finished runs on disk now, by index."""
        return self._read_runs()

    def append(self, record: dict) -> None:
        """Add one finished run, on disk before this returns."""
        with self.runs_path.open("a", encoding="utf-8") as fh:
            fh.write(json.dumps(record, sort_keys=True, allow_nan=True) + "\n")
            fh.flush()
            os.fsync(fh.fileno())

    def write_text(self, name: str, text: str) -> Path:
        """A result file of the study (summary, figures' data), written atomically."""
        path = self.path / name
        _write_atomic(path, text)
        return path
