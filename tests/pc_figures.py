"""The figures of the PC side (issue 12; README.md, docs/guides/hmi.md): the example animation of
`runtime_py animate` (docs/animate-dancing.gif) and, with --hmi, the HMI's
screenshots (docs/hmi-*.png, taken in Debian's chromium by Playwright).

    .venv/bin/python tests/pc_figures.py [--hmi]
"""
from __future__ import annotations

import sys
import tempfile
import warnings
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
DOCS = REPO / "docs"


def animation() -> Path:
    from modelgen.params import load_params
    from runtime_py.sim import scenarios
    from runtime_py.pc.animate import animate
    from runtime_py.report.timeseries import write_timeseries
    from runtime_py.sim.loop import simulate
    from runtime_py.sim.options import SimOptions

    params = load_params()
    ref = scenarios.load("dancing", params.sample_time, params=params).head(601)
    r = simulate(ref, params, options=SimOptions(seed=0))
    with tempfile.TemporaryDirectory() as tmp:
        log = write_timeseries(r, Path(tmp) / "timeseries.csv", params)
        path, n = animate(log, DOCS / "animate-dancing.gif", params, fps=10, stride=10, dpi=60)
    print(f"wrote {path} ({n} frames, {path.stat().st_size / 1e6:.2f} MB)")
    return path


def main() -> int:
    warnings.simplefilter("ignore")
    DOCS.mkdir(exist_ok=True)
    animation()
    if "--hmi" in sys.argv[1:]:
        sys.path.insert(0, str(REPO / "tests"))
        from test_hmi_browser import screenshots
        for p in screenshots(DOCS):
            print(f"wrote {p}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
