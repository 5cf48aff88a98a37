"""``python -m runtime_py.studies.bench [--runs N]`` (``make mc-bench``): the wall
time of ``mc step --runs N`` on one worker (this process) and then on two
local worker processes, in one command, the speed-up, and whether both gave
the same runs. Wall-clock figures: on a shared machine they follow its load;
the runs' processor time over the wall time says how many cores they got."""
from __future__ import annotations

import argparse
import json
import shutil
import time
import warnings
from pathlib import Path

from modelgen import paths
from modelgen.params import load_params

from runtime_py.studies.mc import Study, run_study


def _records(folder: Path) -> dict[int, dict]:
    runs = {}
    for line in (folder / "runs.jsonl").read_text().splitlines():
        r = json.loads(line)
        runs[r["index"]] = r
    return runs


def _result(record: dict) -> dict:
    return {k: v for k, v in record.items() if k not in ("wall_s", "cpu_s")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m runtime_py.studies.bench", description=__doc__)
    ap.add_argument("--runs", type=int, default=200, help="runs of step (default 200)")
    ap.add_argument("--duration", type=float, default=None, metavar="S",
                    help="only the first S seconds of step")
    args = ap.parse_args(argv)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        params = load_params()
    walls, runs = {}, {}
    for workers in (1, 2):
        folder = paths.build_root() / "mc-bench" / f"workers-{workers}"
        shutil.rmtree(folder, ignore_errors=True)
        study = Study("step", args.runs, params, None, paths.default_generated(), folder,
                      duration=args.duration, workers=workers, plots=False)
        t0 = time.perf_counter()
        run_study(study, out=lambda *a: None)
        walls[workers] = time.perf_counter() - t0
        runs[workers] = _records(folder)
        cpu = sum(r["cpu_s"] for r in runs[workers].values())
        busy = sum(r["wall_s"] for r in runs[workers].values())
        print(f"mc step --runs {args.runs} --workers {workers}: {walls[workers]:.1f} s wall "
              f"({args.runs / walls[workers]:.2f} runs/s); per run {busy / args.runs:.3f} s "
              f"wall, {cpu / args.runs:.3f} s CPU; the runs got {cpu / walls[workers]:.2f} "
              "cores on average")
    same = all(_result(runs[1][i]) == _result(runs[2][i]) for i in runs[1])
    print(f"speed-up from 1 to 2 workers: {walls[1] / walls[2]:.2f} (2 = linear); the same "
          f"runs on both: {'yes' if same else 'NO'}")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
