"""The closed-loop FMU's figures in docs/guides/fmu.md: FMPy's simulate_fmu of
``out/stewart_closed_loop.fmu`` (``python -m modelgen fmu --closed-loop``) on
"step" against the C loop run noise-free, over 10 s and 60 s.

    python tests/fmu_figures.py
"""
import dataclasses
import time
import warnings
from pathlib import Path

import numpy as np
from fmpy import simulate_fmu

from modelgen.params import load_params
from runtime_py.report.metrics import metrics
from runtime_py.sim.loop import simulate
from runtime_py.sim.options import SimOptions
from runtime_py.sim.scenarios import step

FMU = Path(__file__).resolve().parents[1] / "out" / "stewart_closed_loop.fmu"
POSE = ("x", "y", "z", "phi", "theta", "psi")


def figures(seconds: float, params) -> str:
    dt = params.sample_time
    n = int(round(seconds / dt))
    ref = step(dt).head(n)
    res = simulate(ref, params, None, SimOptions(loop="c", controller="c", noise_scale=0.0))
    names = [f"{p}.{a}" for p in ("q_des", "qd_des", "qdd_des") for a in POSE]
    sig = np.zeros(n + 1, dtype=[("time", float)] + [(m, float) for m in names])
    sig["time"] = np.arange(n + 1) * dt
    data = np.hstack([ref.q_des, ref.qd_des, ref.qdd_des])
    for i, m in enumerate(names):
        sig[m] = data[np.minimum(np.arange(n + 1), n - 1), i]
    start = {f"q0.{a}": ref.xi0[i] for i, a in enumerate(POSE)}
    start.update({f"qd0.{a}": ref.xi0[6 + i] for i, a in enumerate(POSE)})
    out = [f"{p}.{a}" for p in ("q", "qd", "q_hat", "qd_hat") for a in POSE]
    out += [f"F[{i + 1}]" for i in range(6)] + ["status"]
    t0 = time.perf_counter()
    r = simulate_fmu(str(FMU), stop_time=n * dt, step_size=dt, output_interval=dt, input=sig,
                     start_values=start, output=out)
    wall = time.perf_counter() - t0
    xi, xh, F = (np.column_stack([r[m] for m in out[a:b]]) for a, b in ((0, 12), (12, 24), (24, 30)))
    ours = metrics(dataclasses.replace(res, xi=xi[:-1], xi_hat=xh[1:], F=F[1:]), params)
    theirs = metrics(res, params)
    return (f"{seconds:.0f} s of step: simulate_fmu {wall:.2f} s wall ({seconds / wall:.0f}x real "
            f"time), the C loop {res.sim_wall_s:.3f} s; max |difference| xi "
            f"{np.abs(xi[:-1] - res.xi).max():.1e}, xi_hat {np.abs(xh[1:] - res.xi_hat).max():.1e}, "
            f"F {np.abs(F[1:] - res.F).max():.1e}; e_t final {ours['e_t_final']:.6f} (C loop "
            f"{theirs['e_t_final']:.6f}), e_t RMS {ours['e_t_rms']:.6f} ({theirs['e_t_rms']:.6f}); "
            f"statuses {sorted(int(s) for s in set(r['status'][1:]))}")


if __name__ == "__main__":
    warnings.simplefilter("ignore")
    p = load_params()
    for s in (10.0, 60.0):
        print(figures(s, p))
