"""``python -m runtime_py.bench.edit`` (``make edit-bench``, part of ``make
bench``): the edit-to-result time of a parameter change, step by step.

A copy of the shipped parameter file with ``platform.mass`` changed (by a
factor that differs on every call, so that nothing is cached), then, timed
one after the other (wall time and the processor time of the child
processes), the edit path:

1. ``modelgen generate`` of the changed file into a temporary folder;
2. the first ``runtime_py sim step`` on it: it builds what it needs, the
   Python runtime's library of the generated code (the CMake target
   ``stewart_model`` of the host build, cold), then runs 60 s of "step";
3. a second one (warm): the simulation alone.

The edit-to-result time is 1 + 2. The fast estimator's library
(``stewart_fast.c``, :func:`runtime_py.native.compiled.fast_library`) is the
same for every parameter file (the parameters are its inputs): built once per
machine, it is found on that path, which the report says. The builds a user
asks for separately are not on that path; ``--all`` times them after it, cold,
as ``make test`` builds them (the fast estimator's library too): the rest of the C runtime's host build, the myRIO build (cross;
``make run``'s replay, ``deploy``) and the host build with the sanitizers
(the tests'). Their folders are removed at the end.

Every compile of a generated C file (``stewart_ctrl_model.c``,
``stewart.c``, ``stewart_fast.c``) is counted (a compiler launcher that logs it,
CMAKE_C_COMPILER_LAUNCHER), per step and in all. Wall-clock figures follow a
shared machine's load; the processor time of the child processes less so.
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
from runtime_py.native.c_build import build, build_dir
from runtime_py.native.compiled import fast_library, fast_library_file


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
  case "$a" in */stewart.c|*/stewart_ctrl_model.c|*/stewart_fast.c) echo "$a" >> "{log}" ;; esac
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


def _edit_path(py, params: Path, gen: Path, out: Path, timed) -> bool:
    """Generate, then the first and the second sim (module docstring); whether
    the fast estimator's library was built already (it is the same for every
    parameter file of one Jacobian pattern: once per machine)."""
    timed("modelgen generate", lambda: _run(
        [py, "-m", "modelgen", "generate", "--params", str(params), "--out", str(gen)]))
    found = fast_library_file(gen).exists()
    sim = [py, "-m", "runtime_py", "sim", "step", "--params", str(params), "--generated",
           str(gen), "--no-plots", "--out", str(out)]
    timed("first sim step (builds the Python library, then 60 s of step)", lambda: _run(sim))
    timed("second sim step (the simulation alone)", lambda: _run(sim))
    return found


def _asked_builds(gen: Path, launcher: Path, timed, tmp: Path) -> None:
    timed("the fast estimator's library (once per machine, not per edit)",
          lambda: fast_library(gen, tmp / "fast-cold"))
    timed("C runtime, the rest of the host build (CMake, -O3)",
          lambda: build("host", gen, launcher=launcher))
    timed("C runtime, myRIO build (cross, -O3)", lambda: build("myrio", gen, launcher=launcher))
    timed("C runtime, host build with ASan/UBSan",
          lambda: build("host", gen, sanitize=True, launcher=launcher))


def _report(factor: float, rows: list, n_compiles: int, fast_found: bool) -> None:
    print(f"edit-to-result of a parameter change (platform.mass x {factor:.7f}), "
          f"build root {paths.build_root().name}/, one step after the other:")
    for what, wall, cpu, n in rows[:3]:
        print(f"  {what:62s} {wall:6.1f} s wall {cpu:6.1f} s CPU {n:2d} x generated .c")
    total = rows[0][1] + rows[1][1]
    print(f"  edit to the first result (generate + the first sim): {total:.1f} s wall, "
          f"{rows[0][2] + rows[1][2]:.1f} s CPU (target 30 s: {'met' if total <= 30 else 'NOT met'}); "
          f"of the first sim, the build of the Python library: {rows[1][1] - rows[2][1]:.1f} s")
    print("  the fast estimator's library (stewart_fast.c, the same for every parameter file): "
          + ("found built, as after any first run on this machine" if fast_found
             else "built in the first sim (the first on this machine)"))
    if len(rows) > 3:
        print("builds asked for separately (not on the edit path), cold, after it:")
        for what, wall, cpu, n in rows[3:]:
            print(f"  {what:62s} {wall:6.1f} s wall {cpu:6.1f} s CPU {n:2d} x generated .c")
    print(f"  {n_compiles} compiles of the generated C files in all; cpu count {os.cpu_count()}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m runtime_py.bench.edit", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--all", action="store_true",
                    help="also time the builds not on the edit path (host, myRIO, sanitizers)")
    args = ap.parse_args(argv)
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
        env = {"CMAKE_C_COMPILER_LAUNCHER": str(launcher)}
        old = {k: os.environ.get(k) for k in env}
        os.environ.update(env)                      # the sims' own build counts its compiles
        try:
            fast_found = _edit_path(py, params, gen, tmp / "out", timed)
            if args.all:
                _asked_builds(gen, launcher, timed, tmp)
            n_compiles = compiles(log)
        finally:
            for k, v in old.items():
                os.environ.pop(k) if v is None else os.environ.__setitem__(k, v)
            for folder in folders:
                shutil.rmtree(folder, ignore_errors=True)
    _report(factor, rows, n_compiles, fast_found)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
