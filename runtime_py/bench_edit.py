"""``python -m runtime_py.bench_edit`` (``make edit-bench``, part of ``make
bench``): the edit-to-result time of a parameter change, step by step.

A copy of the shipped parameter file with ``platform.mass`` changed (by a
factor that differs on every call, so that nothing is cached), then, timed
one after the other (wall time and the processor time of the child
processes):

1. ``modelgen generate`` of the changed file into a temporary folder;
2. the C runtime's CMake builds of that code (cold, temporary folders): host,
   myRIO (cross) and host with the sanitizers, as ``make test`` builds them;
3. the first ``runtime_py sim step`` on it, which compiles the Python
   runtime's library of the generated code, then a second one (warm): their
   difference is that compile, the second the simulation alone.

Wall-clock figures: on a shared machine they follow its load.
"""
from __future__ import annotations

import argparse
import os
import random
import re
import resource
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m runtime_py.bench_edit", description=__doc__)
    ap.parse_args(argv)
    from .c_controller import build
    py = sys.executable
    rows: list[tuple[str, float, float]] = []
    factor = 1.02 + random.random() * 1e-6          # a new file every call: nothing cached
    with tempfile.TemporaryDirectory(prefix="stewart-edit-") as tmp:
        tmp = Path(tmp)
        params = tmp / "edited.toml"
        params.write_text(changed_params(Path(DEFAULT_PARAMS_PATH).read_text(), factor))
        gen = tmp / "generated"
        _timed("modelgen generate", lambda: _run(
            [py, "-m", "modelgen", "generate", "--params", str(params), "--out", str(gen)]), rows)
        _timed("C runtime, host build (CMake, -O3)",
               lambda: build("host", gen, out=tmp / "rc-host"), rows)
        _timed("C runtime, myRIO build (cross, -O3)",
               lambda: build("myrio", gen, out=tmp / "rc-myrio"), rows)
        _timed("C runtime, host build with ASan/UBSan",
               lambda: build("host", gen, sanitize=True, out=tmp / "rc-asan"), rows)
        sim = [py, "-m", "runtime_py", "sim", "step", "--params", str(params), "--generated",
               str(gen), "--no-plots", "--out", str(tmp / "out")]
        _timed("first sim step (compiles the Python library, then 60 s of step)",
               lambda: _run(sim), rows)
        _timed("second sim step (the simulation alone)", lambda: _run(sim), rows)
    print(f"edit-to-result of a parameter change (platform.mass x {factor:.7f}), "
          f"build root {paths.build_root().name}/, one step after the other:")
    for what, wall, cpu in rows:
        print(f"  {what:66s} {wall:6.1f} s wall {cpu:6.1f} s CPU")
    compile_s = rows[-2][1] - rows[-1][1]
    total = sum(w for _, w, _ in rows[:-1])
    print(f"  of the first sim, the Python library's compile: {compile_s:.1f} s")
    print(f"  total, edit to the first result (every build included): {total:.1f} s wall, "
          f"{sum(c for _, _, c in rows[:-1]):.1f} s CPU; cpu count {os.cpu_count()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
