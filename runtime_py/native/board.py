"""The board program (``runtime_c/apps/board``: ``stewart_board``) from Python.

:func:`executable` builds it with the C runtime (:func:`runtime_py.native.c_build.build`,
the same CMake for the host and the myRIO) and gives the command that runs it
(under qemu-arm for the myRIO build). :func:`write_noise_file` writes the
sensor noise the Python loop draws for a seed, so that the board's sim backend
(``--noise-file``) sees the same noise (``runtime_py.studies.sil`` compares the
board's software-in-the-loop with the Python loop on it); :func:`bench` measures
the loop's wake-up latency at given rates, with and without SCHED_FIFO.
"""
from __future__ import annotations

import json
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from runtime_py.native.c_build import build

ARM_SYSROOT = "/usr/arm-linux-gnueabi"


def executable(target: str = "host", generated=None) -> list[str]:
    """Build (incrementally) and return the command of ``stewart_board``."""
    exe = str(build(target, generated, targets=["stewart_board"]) / "board" / "stewart_board")
    return ["qemu-arm", "-L", ARM_SYSROOT, exe] if target == "myrio" else [exe]


def standard_normals(samples: int, seed: int) -> np.ndarray:
    """(samples, 12): the standard normals ``simulate`` draws for its sensor noise
    (``numpy.random.default_rng(seed).standard_normal((n, 12))``; row k is the
    same for any n > k)."""
    return np.random.default_rng(seed).standard_normal((samples, 12))


def write_noise_file(path: str | Path, samples: int, seed: int) -> Path:
    """The noise file of ``stewart_board --noise-file``: a comment line, the header
    z_0..z_11, then one row of 12 standard normals per sample (%.17g)."""
    path = Path(path)
    z = standard_normals(samples, seed)
    header = (f"# stewart-board noise: numpy.random.default_rng({seed}).standard_normal"
              f"(({samples}, 12))\n" + ",".join(f"z_{i}" for i in range(12)))
    np.savetxt(path, z, fmt="%.17g", delimiter=",", header=header, comments="")
    return path


def run(args: list[str], target: str = "host", generated=None, **kw) -> subprocess.CompletedProcess:
    """``stewart_board ARGS`` (built first); output captured as text."""
    return subprocess.run(executable(target, generated) + [str(a) for a in args],
                          capture_output=True, text=True, **kw)


#: the histogram summary's bins, us
BENCH_BINS = (0, 10, 20, 50, 100, 200, 500, 1000)


def _bins(hist: list, overflow: int) -> list[int]:
    """Counts per BENCH_BINS interval (the last one: the overflow, >= 1 ms)."""
    counts = [0] * len(BENCH_BINS)
    for us, n in hist:
        i = max(j for j, lo in enumerate(BENCH_BINS[:-1]) if us >= lo)
        counts[i] += n
    counts[-1] = overflow
    return counts


def bench(target: str = "host", seconds: float = 5.0, rates=(100, 1000), generated=None,
          dt: float = 0.01) -> list[dict]:
    """The loop's latency figures: ``stewart_board`` on the sim backend (step
    scenario, ideal legs), ``seconds`` of wall time at each rate, with SCHED_FIFO
    (priority 70, memory locked) and with normal scheduling (``--no-rt``); the
    controller and the plant step each period as in a run. One dict per run."""
    rows = []
    for rate in rates:
        samples_s = seconds * rate * dt          # the sim steps dt per period
        if samples_s > 60.0:
            raise ValueError(f"{seconds} s at {rate} Hz needs {samples_s:g} s of the step "
                             "scenario, which has 60 s")
        for rt in (True, False):
            with tempfile.TemporaryDirectory() as tmp:
                js = Path(tmp) / "bench.json"
                args = ["--io", "sim", "--scenario", "step", "--duration", repr(samples_s),
                        "--rate", rate, "--miss-budget", -1, "--json", js, "--quiet"]
                proc = run(args + ([] if rt else ["--no-rt"]), target, generated)
                if proc.returncode != 0 or not js.exists():
                    raise RuntimeError(f"stewart_board failed ({proc.returncode}): {proc.stderr}")
                timing = json.loads(js.read_text())["timing"]
            lat = timing["latency_us"]
            rows.append({"rate_hz": rate, "asked_realtime": rt, "realtime": timing["realtime"],
                         "memory_locked": timing["memory_locked"], "periods": timing["periods"],
                         "misses": timing["deadline_misses"], "skipped": timing["periods_skipped"],
                         "max_us": lat["max"], "mean_us": lat["mean"], "p99_us": lat["p99"],
                         "p999_us": lat["p999"], "work_max_us": timing["work_us"]["max"],
                         "work_mean_us": timing["work_us"]["mean"],
                         "bins": _bins(lat["histogram"], lat["overflow_over_1000"]),
                         "warning": proc.stderr.strip()})
    return rows


def format_bench(rows: list[dict], target: str, seconds: float) -> str:
    head = (f"loop latency of stewart_board ({target}; sim backend, step scenario, ideal legs, "
            f"{seconds:g} s per run): wake-up minus deadline")
    bins = " ".join(f"<{hi}" for hi in BENCH_BINS[1:]) + " >=1000"
    lines = [head, f"{'rate':>7s}  {'scheduling':24s}{'periods':>8s}{'misses':>7s}{'max us':>9s}"
                   f"{'mean us':>9s}{'p99 us':>8s}{'p99.9 us':>9s}{'work mean/max us':>18s}"
                   f"  histogram (us: {bins})"]
    def us(v, width, digits):
        return f"{'>=1000':>{width}s}" if v >= 1000 and digits == 0 else f"{v:>{width}.{digits}f}"
    for r in rows:
        sched = ("SCHED_FIFO 70, mlockall" if r["realtime"] else
                 "asked SCHED_FIFO: refused" if r["asked_realtime"] else "normal (--no-rt)")
        lines.append(f"{r['rate_hz']:>4d} Hz  {sched:24s}{r['periods']:>8d}{r['misses']:>7d}"
                     f"{r['max_us']:>9.1f}{r['mean_us']:>9.1f}{us(r['p99_us'], 8, 0)}"
                     f"{us(r['p999_us'], 9, 0)}{r['work_mean_us']:>11.1f}/{r['work_max_us']:<6.0f}"
                     "  " + " ".join(str(c) for c in r["bins"]))
    if any(r["asked_realtime"] and not r["realtime"] for r in rows):
        lines.append("SCHED_FIFO was not permitted here: both rows of a rate ran with normal "
                     "scheduling")
    return "\n".join(lines)
