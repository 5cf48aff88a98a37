"""Monte Carlo studies: ``runtime_py mc SCENARIO --runs N``.

A study is N closed-loop runs of one scenario, run i with its own sensor-noise
seed and its own plant (``--vary``, :mod:`.variants`), all with the same faults
(``--fault``, the specs of ``runtime_py.sim.faults``). What decides the runs (the
scenario, the study's seed, the perturbations, the faults, the controller, the
loop, the parameter file's hash) is the study's spec; run i is a
:class:`RunSpec`, picklable, made in this process and run anywhere by
:func:`run_one`, which loads the compiled code in the process (or thread) it
runs in: ctypes handles do not cross processes. Its seeds come from the
study's seed and i alone (``numpy.random.SeedSequence(seed, spawn_key=(i,))``
for the noise, ``(i, 1)`` for the plant; the consistency study's disturbance walk from
the noise seed), so a run's result does not depend
on how many workers there are or which one ran it.

The runs go to local worker processes (``--workers K``, default the CPU count;
1: this process) or to a Dask cluster (``--dask ADDRESS``); each finished run
is one line of ``runs.jsonl`` in the study's folder (:mod:`.store`), written as
it ends. The same command on the same folder resumes a study (more ``--runs``
extend it); on Ctrl-C the runs in progress end and are written first.
"""
from __future__ import annotations

import hashlib
import json
import multiprocessing
import os
import signal
import sys
import threading
import time
import warnings
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from modelgen.cli_common import display_path

from modelgen import __version__, paths, plant as mp
from modelgen.params import ParameterError, DEFAULT_PARAMS_PATH, loads_params
from runtime_py.native.compiled import CompiledModel
from runtime_py.report.metrics import errors
from runtime_py.sim import scenarios
from runtime_py.sim.backends import CompiledBackend
from runtime_py.sim.faults import schedule
from runtime_py.sim.loop import simulate
from runtime_py.sim.options import SimOptions, SimulationError
from runtime_py.sim.plants import GeneratedPlant
from runtime_py.studies import consistency
from runtime_py.studies.store import StudyFolder
from runtime_py.studies.tables import truncate
from runtime_py.studies.variants import (
    DISTRIBUTION, plant_for, describe, draw_variant, variant_params)

#: the closed loops run_one runs: runtime_py.sim.loop's Python loop, or one C call per run
#: (runtime_py.sim.c_loop, sim --loop c; the C controller)
LOOPS = ("python", "c")
LOOP = "c"
#: the built-in studies that take the place of SCENARIO
STUDIES = ("consistency",)
#: the scenario of the consistency study
CONSISTENCY_SCENARIO = "step"
#: the per-run figures of the summary table: (record key, title)
METRICS = (("e_t_rms", "e_t RMS"), ("e_t_final", "e_t final"), ("e_l_rms", "e_l RMS"),
           ("e_l_final", "e_l final"), ("peak_force", "peak |F| N"))
#: the histograms' x-axis labels (e_t, e_l: 2-norms over the 12 states, mixed units)
METRIC_AXES = {"e_t_rms": "RMS of e_t over the run (mixed units, 2-norm)",
               "e_t_final": "e_t at the end (mixed units, 2-norm)",
               "e_l_rms": "RMS of e_l over the run (mixed units, 2-norm)",
               "e_l_final": "e_l at the end (mixed units, 2-norm)",
               "peak_force": "largest |F| of any leg (N)"}
QUANTILES = (0.0, 0.05, 0.5, 0.95, 1.0)
#: how long --dask waits for its scheduler, s
DASK_CONNECT_TIMEOUT_S = 10.0


class StudyInputError(ValueError):
    """A user's mistake: one line, exit code 2."""


class RunError(RuntimeError):
    """A run raised (not a stop of the loop, which is a result): the study stops."""


@dataclass(frozen=True)
class RunSpec:
    """Run ``index`` of a study: everything :func:`run_one` needs, picklable.

    ``seed`` is the sensor-noise seed (``sim --seed``), ``variant`` the plant's
    perturbed parameters ((table.key, value), ...; () nominal), ``faults`` the
    fault specs, ``scenario`` a built-in name or a CSV path, ``duration`` s
    (None: all of it), ``params_text`` the controller's parameter file,
    ``generated`` its generated folder, ``consistency`` whether to record NEES
    and NIS, ``loop`` the closed loop (:data:`LOOP`)."""

    index: int
    seed: int
    variant: tuple
    faults: tuple[str, ...]
    scenario: str
    duration: float | None
    controller: str
    paper: bool
    params_text: str
    params_source: str
    generated: str
    consistency: bool = False
    loop: str = "python"


def run_seeds(seed: int, index: int) -> tuple[int, np.random.Generator]:
    """Run ``index``'s sensor-noise seed and the generator of its plant draws."""
    noise = np.random.SeedSequence(seed, spawn_key=(index,)).generate_state(1, np.uint64)[0]
    return int(noise), np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(index, 1)))


# ---- one run, in whatever process runs it ---------------------------------------

@dataclass
class _Context:
    params: object
    backend: object
    reference: object


_local = threading.local()


def _context(spec: RunSpec) -> _Context:
    """The parameters, compiled controller code and reference of a run, loaded
    once per thread (the compiled functions' buffers are not shared)."""
    key = (hashlib.sha256(spec.params_text.encode()).hexdigest(), spec.generated,
           spec.scenario, spec.duration)
    cache = getattr(_local, "contexts", None)
    if cache is None:
        cache = _local.contexts = {}
    if key not in cache:

        with warnings.catch_warnings():      # shown once by the command already
            warnings.simplefilter("ignore")
            params = loads_params(spec.params_text, spec.params_source)
        backend = CompiledBackend(CompiledModel(spec.generated, paths.build_root() / "host"))
        backend.model.check_params(params)
        ref = truncate(scenarios.load(spec.scenario, params.sample_time, params=params),
                       spec.duration, params.sample_time)
        cache.clear()                        # one study at a time per thread
        cache[key] = _Context(params, backend, ref)
    return cache[key]


class _Recorder:
    """The probe of a consistency run: the filter's P of xi and its NIS per sample."""

    def __init__(self, n: int):
        self.cov = np.full((n, 12, 12), np.nan)
        self.nis = np.full(n, np.nan)
        self.dof = np.zeros(n, dtype=int)

    def __call__(self, k: int, controller) -> None:
        self.cov[k] = controller.covariance()[:12, :12]
        self.nis[k], self.dof[k] = controller.innovation()


def _simulate(spec: RunSpec, ctx: _Context, probe):
    """The closed loop of a run: (result, stop message or None)."""

    if spec.loop not in LOOPS:
        raise ValueError(f"loop {spec.loop!r} is not one of {', '.join(LOOPS)}")
    ref, params = ctx.reference, ctx.params
    opts = SimOptions(seed=spec.seed, controller=spec.controller, paper=spec.paper,
                      loop=spec.loop)
    plant = plant_for(spec.variant, params, ref.xi0, ctx.backend.model)
    if spec.consistency:          # the truth carries the noise the filter's model assumes
        params = consistency.model_noise_params(params)
        walk = consistency.disturbance_walk(
            np.random.default_rng(np.random.SeedSequence(spec.seed, spawn_key=(2,))),
            ref.t.size, params.sample_time, params.disturbance_rate_stds)
        plant = consistency.DisturbedPlant(
            plant or GeneratedPlant(ctx.backend.model, ref.xi0), ctx.backend.model, walk)
    faults = schedule(list(spec.faults), ref.t.size, params.sample_time)
    try:
        return simulate(ref, params, ctx.backend, opts, plant=plant, faults=faults,
                        probe=probe), None
    except SimulationError as exc:
        return exc.result, str(exc)


def run_one(spec: RunSpec) -> dict:
    """Run ``spec``; its record (JSON-able): ``index``, ``seed``, ``variant``
    {key: value}, ``loop``, ``stopped`` (the stop message, None if it ran to
    the end), ``n_samples``, ``e_t_rms``, ``e_t_final``, ``e_l_rms``,
    ``e_l_final`` (the 2-norms of ``runtime_py.report.metrics.errors``), ``peak_force`` (N, the
    largest |F| commanded), ``status_counts``, ``wall_s`` and ``cpu_s`` (its
    wall-clock and processor time, s: the only fields that vary), and for a
    consistency run the figures of ``consistency.run_record``."""

    t0, cpu0 = time.perf_counter(), time.process_time()
    ctx = _context(spec)
    recorder = _Recorder(ctx.reference.t.size) if spec.consistency else None
    result, stopped = _simulate(spec, ctx, recorder)
    record = {"index": spec.index, "seed": spec.seed, "variant": dict(spec.variant),
              "loop": spec.loop, "stopped": stopped,
              "n_samples": 0 if result is None else int(result.t.size)}
    if result is not None:
        e_t, e_l = errors(result)
        codes, counts = np.unique(result.status, return_counts=True)
        record.update({
            "e_t_rms": float(np.sqrt(np.mean(e_t ** 2))), "e_t_final": float(e_t[-1]),
            "e_l_rms": float(np.sqrt(np.mean(e_l ** 2))), "e_l_final": float(e_l[-1]),
            "peak_force": float(np.abs(result.F).max()),
            "status_counts": {str(int(c)): int(n) for c, n in zip(codes, counts)}})
        if recorder is not None:
            record.update(consistency.run_record(result, recorder.cov, recorder.nis,
                                                 recorder.dof))
    record["wall_s"] = time.perf_counter() - t0
    record["cpu_s"] = time.process_time() - cpu0      # < wall_s when the CPU is shared
    return record


def _run_guarded(spec: RunSpec) -> dict:
    """:func:`run_one` for a worker: an exception comes back as {"error": ...}
    (with the run's index), so that the study can name the run."""
    try:
        return run_one(spec)
    except Exception as exc:              # noqa: BLE001 - reported by the caller
        return {"index": spec.index, "error": f"{type(exc).__name__}: {exc}"}


# ---- running many --------------------------------------------------------------

def _ignore_sigint() -> None:
    """Workers leave Ctrl-C to the parent, which lets the runs in progress end."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _checked(record: dict) -> dict:
    if "error" in record:
        raise RunError(f"run {record['index']} failed: {record['error']}")
    return record


def _execute_local(specs, workers: int, on_record) -> None:
    """In this process (``workers`` 1) or a pool of spawned processes, at most
    two runs per worker queued; on Ctrl-C the queued runs are cancelled, those
    in progress end and are recorded, then KeyboardInterrupt goes on."""
    if workers == 1:
        for s in specs:
            on_record(run_one(s))
        return

    todo = list(reversed(specs))
    pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_ignore_sigint)
    running: set = set()
    try:
        try:
            while todo or running:
                while todo and len(running) < 2 * workers:
                    running.add(pool.submit(_run_guarded, todo.pop()))
                done, running = wait(running, return_when=FIRST_COMPLETED)
                for f in done:
                    on_record(_checked(f.result()))
        except KeyboardInterrupt:
            for f in running:
                f.cancel()
            for f in running:
                if not f.cancelled():
                    record = f.result()
                    if "error" not in record:
                        on_record(record)
            raise
    finally:
        for f in running:
            f.cancel()
        pool.shutdown(wait=True, cancel_futures=True)


def _execute_dask(specs, address: str, on_record) -> None:
    """On the Dask cluster at ``address``; on Ctrl-C the unfinished runs are cancelled."""
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise StudyInputError("--dask needs dask[distributed]: pip install -c constraints.txt "
                              "'dask[distributed]'") from None
    try:
        client = Client(address, timeout=DASK_CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError, ValueError) as exc:
        raise StudyInputError(f"--dask {address}: cannot connect to a Dask scheduler there "
                              f"({exc})") from None
    futures = client.map(_run_guarded, specs, pure=False)
    try:
        for f in as_completed(futures):
            on_record(_checked(f.result()))
    finally:
        client.cancel([f for f in futures if not f.done()])
        client.close()


def execute(specs, on_record, workers: int = 1, dask: str | None = None) -> None:
    """Run every spec, calling ``on_record(record)`` in this process as each ends
    (in the order they end); RunError if one raised."""
    if dask is not None:
        _execute_dask(specs, dask, on_record)
    else:
        _execute_local(specs, workers, on_record)


class Progress:
    """A one-line bar on stderr (a terminal only): runs done, stops, rate, time left."""

    def __init__(self, total: int, skipped: int, enabled: bool):
        self.total, self.done, self.stopped = total, skipped, 0
        self.new = 0
        self.enabled = enabled
        self.t0 = time.perf_counter()

    def update(self, record: dict) -> None:
        self.done += 1
        self.new += 1
        self.stopped += record.get("stopped") is not None
        if not self.enabled:
            return
        elapsed = time.perf_counter() - self.t0
        left = elapsed / self.new * (self.total - self.done)
        bar = "#" * int(30 * self.done / self.total)
        sys.stderr.write(f"\r  [{bar:<30s}] {self.done}/{self.total} runs, {self.stopped} "
                         f"stopped, {self.new / elapsed:.2f} runs/s, {left:.0f} s left ")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()


# ---- the summary -----------------------------------------------------------------

def summary_table(records: list[dict]) -> str:
    """Quantiles of the runs that ran to the end, and how many stopped."""
    done = [r for r in records if r["stopped"] is None]
    stopped = [r for r in records if r["stopped"] is not None]
    head = ["", "min", "5 %", "median", "95 %", "max"]
    rows = []
    for key, title in METRICS:
        values = np.array([r[key] for r in done])
        rows.append([title] + ([f"{q:.4g}" for q in np.quantile(values, QUANTILES)]
                               if values.size else ["-"] * len(QUANTILES)))
    widths = [max(len(row[i]) for row in [head] + rows) for i in range(len(head))]
    lines = ["  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in
                       enumerate(zip(row, widths))).rstrip() for row in [head] + rows]
    lines.append(f"{len(records)} runs: {len(done)} ran to the end, {len(stopped)} stopped "
                 "(a leg out of its limits or a non-finite state; not in the quantiles)")
    for r in sorted(stopped, key=lambda r: r["index"])[:5]:
        lines.append(f"  run {r['index']} (seed {r['seed']}): {r['stopped']}")
    if len(stopped) > 5:
        lines.append(f"  ... and {len(stopped) - 5} more (runs.jsonl)")
    return "\n".join(lines)


def write_histograms(records: list[dict], path: Path) -> Path:
    """One histogram per summary figure over the runs that ran to the end (PNG)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    done = [r for r in records if r["stopped"] is None]
    fig, axes = plt.subplots(2, 3, figsize=(13, 7), layout="constrained")
    for ax, (key, title) in zip(axes.ravel(), METRICS):
        values = [r[key] for r in done]
        if values:
            ax.hist(values, bins=max(5, min(40, len(values) // 4)), color="tab:blue")
        ax.set_title(title)
        ax.set_xlabel(METRIC_AXES[key])
        ax.set_ylabel("runs")
        ax.grid(True, alpha=0.3)
    axes.ravel()[-1].axis("off")
    fig.suptitle(f"{len(done)} runs that ran to the end ({len(records) - len(done)} stopped)")
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


# ---- the study ---------------------------------------------------------------------

@dataclass
class Study:
    """A study as the command line gives it (see ``runtime_py mc --help``)."""

    scenario: str
    runs: int
    params: object
    params_path: Path | None
    generated: Path
    out: Path
    seed: int = 0
    varies: list = field(default_factory=list)
    faults: list[str] = field(default_factory=list)
    controller: str = "c"
    loop: str = LOOP
    paper: bool = False
    duration: float | None = None
    workers: int = 1
    dask: str | None = None
    plots: bool = True
    progress: bool = False

    @property
    def consistency(self) -> bool:
        return self.scenario == "consistency"

    @property
    def reference_name(self) -> str:
        return CONSISTENCY_SCENARIO if self.consistency else self.scenario


def _scenario_identity(name: str) -> tuple[str, str]:
    """How the spec names a scenario: a built-in name, or a CSV file's name and sha256."""
    if name in scenarios.SCENARIOS:
        return name, ""
    path = Path(name)
    try:
        return path.name, hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError as exc:
        raise StudyInputError(f"{name}: not a scenario ({', '.join(scenarios.SCENARIOS)}, "
                              f"{', '.join(STUDIES)}) nor a readable CSV file "
                              f"({exc.strerror or exc})") from None


def study_spec(study: Study) -> dict:
    """What decides the runs (not how many, nor where they run): ``spec.json``."""
    name, sha = _scenario_identity(study.reference_name)
    return {"format": 1, "version": __version__, "study": "consistency" if study.consistency
            else "runs", "scenario": name, "scenario_sha256": sha, "duration_s": study.duration,
            "seed": study.seed, "vary": [[v.key, v.spread] for v in study.varies],
            "distribution": DISTRIBUTION, "faults": list(study.faults),
            "controller": study.controller, "paper": study.paper, "loop": study.loop,
            "params_sha256": study.params.sha256}


def run_specs(study: Study, indices) -> list[RunSpec]:
    """The :class:`RunSpec` of each run index (variants drawn and validated here)."""

    text = (study.params_path.read_bytes().decode("utf-8") if study.params_path is not None
            else _default_params_text())
    scenario = (study.reference_name if study.reference_name in _scenario_names()
                else str(Path(study.reference_name).resolve()))
    specs = []
    for i in indices:
        seed, rng = run_seeds(study.seed, i)
        variant = draw_variant(study.varies, study.params, rng)
        if variant:
            try:
                variant_params(study.params, variant, f"run {i}'s plant")
            except ParameterError as exc:
                raise StudyInputError(f"--vary: run {i}'s plant ({describe(variant)}) is "
                                      f"invalid: {exc.problems[0]}") from None
            if study.loop == "c":
                problems = mp.parametric_problems(
                    variant_params(study.params, variant, f"run {i}'s plant"), study.params)
                if problems:
                    raise StudyInputError(f"--vary: the C loop perturbs the physical parameters "
                                          f"only ({problems[0]}): use --loop python")
        specs.append(RunSpec(i, seed, variant, tuple(study.faults), scenario, study.duration,
                             study.controller, study.paper, text, study.params.source_name,
                             str(Path(study.generated).resolve()), study.consistency,
                             study.loop))
    return specs


def _scenario_names():
    return scenarios.SCENARIOS


def _default_params_text() -> str:
    return Path(DEFAULT_PARAMS_PATH).read_bytes().decode("utf-8")


def _consistency_figures(study: Study, records: list[dict], folder: StudyFolder) -> tuple[str, bool]:
    """The consistency report of the runs that ran to the end, its plot and data."""
    done = [r for r in records if r["stopped"] is None]
    if not done:
        return "consistency: FAIL: no run ran to the end", False
    figures = consistency.aggregate(done)
    text = consistency.report(figures)
    if len(done) < len(records):
        text += f"\n({len(records) - len(done)} runs stopped and are left out)"
    plain = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in figures.items()}
    folder.write_text("consistency.json", json.dumps(plain, indent=1, allow_nan=True) + "\n")
    if study.plots:
        consistency.plot(figures, study.params.sample_time, folder.path / "consistency.png")
    return text, consistency.verdict(figures)


def run_study(study: Study, out=print) -> int:
    """Run (or resume) a study, print its summary; the exit code: 0 done, 1 the
    consistency study failed its bands, 130 interrupted (finished runs kept)."""
    folder = StudyFolder(study.out, study_spec(study))
    finished = folder.open()
    todo = [i for i in range(study.runs) if i not in finished]
    specs = run_specs(study, todo)
    where = f"Dask at {study.dask}" if study.dask else (
        "this process" if study.workers == 1 else f"{study.workers} worker processes")
    out(f"mc {study.scenario}: {study.runs} runs ({len(finished)} done before, {len(todo)} to "
        f"run) on {where}, seed {study.seed}, loop {study.loop}, controller {study.controller}"
        + (f", vary {', '.join(f'{v.key}=+-{v.spread:g}' for v in study.varies)}"
           if study.varies else "")
        + (f", faults {'; '.join(study.faults)}" if study.faults else ""))
    progress = Progress(study.runs, study.runs - len(todo), study.progress)
    t0 = time.perf_counter()

    def on_record(record: dict) -> None:
        folder.append(record)
        finished[record["index"]] = record
        progress.update(record)
    try:
        execute(specs, on_record, workers=study.workers, dask=study.dask)
    except KeyboardInterrupt:
        progress.close()
        # the file is the record: Ctrl-C may come between a run's append and its count
        done = sum(1 for i in folder.records() if i < study.runs)
        out(f"interrupted: {done} of {study.runs} runs are in {folder.runs_path}; the same "
            "command resumes the study")
        return 130
    progress.close()
    wall = time.perf_counter() - t0
    records = [finished[i] for i in range(study.runs)]
    lines = [summary_table(records),
             f"wall time {wall:.1f} s for {len(todo)} runs"
             + (f" ({len(todo) / wall:.2f} runs/s)" if todo and wall > 0 else "")]
    code = 0
    if study.consistency:
        text, ok = _consistency_figures(study, records, folder)
        lines.append(text)
        code = 0 if ok else 1
    text = "\n".join(lines)
    folder.write_text("summary.txt", text + "\n")
    written = [folder.runs_path, folder.path / "summary.txt"]
    if study.plots:
        written.append(write_histograms(records, folder.path / "histograms.png"))
        if study.consistency:
            written.append(folder.path / "consistency.png")
    if study.consistency:
        written.append(folder.path / "consistency.json")
    out(text)
    out("wrote " + ", ".join(display_path(p) for p in written))
    return code


def default_workers() -> int:
    return os.cpu_count() or 1

