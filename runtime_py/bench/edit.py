"""``python -m runtime_py.bench.edit`` (``make edit-bench``, part of ``make
bench``): the edit-to-result time of a parameter change, step by step.

A copy of the shipped parameter file with ``platform.mass`` changed (by a
factor that differs on every call, so that nothing is cached), then, timed
one after the other (wall time and the processor time of the child
processes):

1. ``modelgen generate`` of the changed file into a temporary folder;
2. the C runtime's CMake builds of that code (cold, the build folders that
   ``runtime_py.native.c_build.build`` uses for it, removed at the end): host,
   myRIO (cross) and host with the sanitizers, as ``make test`` builds them;
3. the first ``runtime_py sim step`` on it, which links the Python runtime's
   library of the generated code from the host build's objects, then a second
   one (warm): their difference is that library, the second the simulation alone.

Every compile of a generated C file (``stewart_ctrl_model.c``,
``stewart.c``) is counted (a compiler launcher that logs it,
CMAKE_C_COMPILER_LAUNCHER), per step and in all: two per target (host,
myRIO, sanitizers), one of each file. Wall-clock figures follow a shared
machine's load; the processor time of the child processes less so.
"""
from __future__ import annotations

import argparse
import os
import random
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from modelgen import paths
from modelgen.params import DEFAULT_PARAMS_PATH


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _timed(what: str, fn, rows: list) -> None:
    t0, c0 = time.perf_counter(), _children_cpu()
    fn()
    rows.append((what, time.perf_counter() - t0, _children_cpu() - c0))


def _run(cmd: list[str]) -> None:
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"error: {' '.join(cmd[:4])} ... failed:\n{proc.stderr[-2000:]}")


def changed_params(text: str, factor: float) -> str:
    """The parameter file's text with ``[platform] mass`` times ``factor``."""
    m = re.search(r"(?ms)^\[platform\]\s*$.*?^mass = ([0-9.eE+-]+)\s*$", text)
    if m is None:
        raise SystemExit("error: no [platform] mass in the shipped parameter file")
    mass = float(m.group(1)) * factor
    return text[:m.start(1)] + repr(mass) + text[m.end(1):]


#: the compiler launcher: logs each compile of a generated C file
#: (stewart_ctrl_model.c, stewart.c), then runs the compiler
LAUNCHER = """#!/bin/sh
for a in "$@"; do
  case "$a" in */stewart.c|*/stewart_ctrl_model.c) echo "$a" >> "{log}" ;; esac
done
exec "$@"
"""


def compile_logger(folder: Path) -> tuple[Path, Path]:
    """A compiler launcher in ``folder`` and the log it appends each compiled
    generated C file to (one line per compile)."""
    log, script = folder / "compiles.log", folder / "count-cc"
    log.write_text("")
    script.write_text(LAUNCHER.format(log=log))
    script.chmod(0o755)
    return script, log


def compiles(log: Path) -> int:
    return len(log.read_text().splitlines())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m runtime_py.bench.edit", description=__doc__)
    ap.parse_args(argv)
    from runtime_py.native.c_build import build, build_dir
    py = sys.executable
    rows: list[tuple[str, float, float, int]] = []
    factor = 1.02 + random.random() * 1e-6          # a new file every call: nothing cached
    with tempfile.TemporaryDirectory(prefix="stewart-edit-") as tmp:
        tmp = Path(tmp)
        launcher, log = compile_logger(tmp)

        def timed(what, fn):
            n0 = compiles(log)
            _timed(what, fn, rows)
            rows[-1] += (compiles(log) - n0,)

        params = tmp / "edited.toml"
        params.write_text(changed_params(Path(DEFAULT_PARAMS_PATH).read_text(), factor))
        gen = tmp / "generated"
        folders = [build_dir(t, gen) for t in ("host", "myrio", "host-asan")]
        try:
            timed("modelgen generate", lambda: _run(
                [py, "-m", "modelgen", "generate", "--params", str(params), "--out", str(gen)]))
            timed("C runtime, host build (CMake, -O3)",
                  lambda: build("host", gen, launcher=launcher))
            timed("C runtime, myRIO build (cross, -O3)",
                  lambda: build("myrio", gen, launcher=launcher))
            timed("C runtime, host build with ASan/UBSan",
                  lambda: build("host", gen, sanitize=True, launcher=launcher))
            sim = [py, "-m", "runtime_py", "sim", "step", "--params", str(params), "--generated",
                   str(gen), "--no-plots", "--out", str(tmp / "out")]
            timed("first sim step (links the Python library, then 60 s of step)",
                  lambda: _run(sim))
            timed("second sim step (the simulation alone)", lambda: _run(sim))
            n_compiles = compiles(log)
        finally:
            for folder in folders:
                shutil.rmtree(folder, ignore_errors=True)
    print(f"edit-to-result of a parameter change (platform.mass x {factor:.7f}), "
          f"build root {paths.build_root().name}/, one step after the other:")
    for what, wall, cpu, n in rows:
        print(f"  {what:62s} {wall:6.1f} s wall {cpu:6.1f} s CPU {n:2d} x generated .c")
    library_s = rows[-2][1] - rows[-1][1]
    total = sum(r[1] for r in rows[:-1])
    print(f"  of the first sim, the Python library (no compile: a link): {library_s:.1f} s")
    print(f"  total, edit to the first result (every build included): {total:.1f} s wall, "
          f"{sum(r[2] for r in rows[:-1]):.1f} s CPU, {n_compiles} compiles of the generated "
          f"C files (host, myRIO, sanitizers: two each); cpu count {os.cpu_count()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
