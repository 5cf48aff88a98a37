"""The board program's software-in-the-loop against the Python loop.

:func:`sil_compare` runs ``stewart_board --io sim --free-run`` and
:func:`runtime_py.sim.loop.simulate` on the same scenario, parameters, seed and
noise (``runtime_py.native.board.write_noise_file``) and compares their
trajectories and commands (``runtime_py board-sil``).
"""
from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np

from runtime_py.native.board import run, write_noise_file
from runtime_py.report.metrics import metrics
from runtime_py.report.timeseries import read_timeseries
from runtime_py.sim import scenarios
from runtime_py.sim.faults import schedule
from runtime_py.sim.backends import CompiledBackend
from runtime_py.sim.loop import simulate
from runtime_py.sim.options import SimOptions
from runtime_py.studies.tables import truncate

#: the columns compared by the SIL comparison (trajectories and commands)
COMPARED = ("xi", "xi_hat", "y", "F", "duty")
#: the bound of the SIL comparison with the shared noise (relative to each column's scale)
SIL_TOLERANCE = 1e-9
#: the metrics printed side by side
SIL_METRICS = ("e_t_final", "e_t_rms", "e_t_last1s_rms", "e_l_final", "e_l_rms",
               "e_l_last1s_rms", "peak_force", "peak_duty", "duty_saturated_longest_s",
               "n_samples")


def _max_relative(a: np.ndarray, b: np.ndarray) -> float:
    """max |a - b| over each column relative to the column's largest |b|; NaN
    (a dropped reading) on both sides is equal, on one side only infinitely far."""
    if a.shape != b.shape:
        return float("inf")
    both = np.isnan(a) & np.isnan(b)
    if (np.isnan(a) ^ np.isnan(b)).any():
        return float("inf")
    a, b = np.where(both, 0.0, a), np.where(both, 0.0, b)
    scale = np.maximum(np.abs(b).max(axis=0), 1e-300)
    return float((np.abs(a - b) / scale).max()) if a.size else 0.0


def sil_compare(scenario: str, params, compiled, actuators: str = "ideal", drive: str = "servo",
                seed: int = 0, duration: float | None = None, target: str = "host",
                controller: str = "c", out: str | Path | None = None, generated=None,
                inject=(), faults=(), backend=None) -> dict:
    """Run ``stewart_board --io sim --free-run`` and ``simulate`` on the same
    reference, seed and noise (the noise file); returns the board's metrics
    (``board``), the Python loop's (``python``), the largest relative difference
    per compared column group (``difference``), the board's exit code and the
    files written (in ``out``, default a temporary folder). ``inject``: the
    board's ``--inject`` specs, ``faults``: the Python loop's fault specs (the
    same faults in each one's syntax); ``backend``: the Python loop's (default
    the compiled functions given, e.g. a generated variant's constants with
    ``generated`` its folder)."""
    ref = truncate(scenarios.load(scenario, params.sample_time, params=params), duration,
                   params.sample_time)
    folder = Path(out) if out is not None else Path(tempfile.mkdtemp(prefix="board-sil-"))
    folder.mkdir(parents=True, exist_ok=True)
    noise = write_noise_file(folder / "noise.csv", ref.t.size, seed)
    log, js = folder / "board.csv", folder / "board.json"
    args = ["--io", "sim", "--scenario", scenario, "--free-run", "--noise-file", noise,
            "--seed", seed, "--actuators", actuators, "--drive", drive, "--log", log,
            "--json", js, "--quiet"]
    if duration is not None:
        args += ["--duration", repr(float(duration))]
    args += [a for spec in inject for a in ("--inject", spec)]
    proc = run(args, target, generated)
    result = simulate(ref, params, backend or CompiledBackend(compiled),
                      SimOptions(seed=seed, controller=controller, actuators=actuators,
                                 drive=drive),
                      faults=schedule(list(faults), ref.t.size, params.sample_time))
    py = metrics(result, params)
    (folder / "python.json").write_text(json.dumps(py, indent=2, sort_keys=True) + "\n")
    out_dict = {"exit_code": proc.returncode, "stderr": proc.stderr, "stdout": proc.stdout,
                "python": py, "samples": ref.t.size, "folder": folder}
    if proc.returncode != 0 or not js.exists():
        return out_dict
    board = json.loads(js.read_text())
    logged = read_timeseries(log)
    diff = {}
    for name in COMPARED:
        a, b = logged.get(name), getattr(result, name)
        if a is None or b is None:
            continue
        diff[name] = _max_relative(a, b)
    out_dict.update(board=board, difference=diff, log=log, json=js, noise=noise)
    return out_dict
