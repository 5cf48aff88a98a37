"""``python -m runtime_py bench``: the closed loop's real-time factor on the
60 s "step" scenario (no plots), with the compiled generated C and with the
same functions in CasADi's virtual machine, measured in one run."""
from __future__ import annotations

import numpy as np

from modelgen.model import build_model

from runtime_py.sim import scenarios
from runtime_py.sim.backends import CasadiBackend, CompiledBackend
from runtime_py.sim.loop import simulate
from runtime_py.sim.options import SimOptions


def run_benchmark(params, compiled, repeats: int = 3) -> int:
    model = build_model(params)
    ref = scenarios.step(params.sample_time)
    duration = ref.t.size * params.sample_time      # simulated time: N samples of dt
    results = {}
    for backend, reps in ((CompiledBackend(compiled), repeats), (CasadiBackend(model), 1)):
        walls = [simulate(ref, params, backend, SimOptions(seed=0)).sim_wall_s
                 for _ in range(reps)]
        results[backend.name] = min(walls)
    n = ref.t.size
    print(f"closed loop, scenario step ({duration:g} s, {n} samples, 4 generated calls per sample)")
    print(f"{'backend':28s}{'loop wall':>12s}{'per sample':>14s}{'real-time factor':>18s}")
    for name, wall in results.items():
        print(f"{name:28s}{wall:10.3f} s{wall / n * 1e6:11.1f} us{duration / wall:15.0f}x")
    c, v = results[CompiledBackend.name], results[CasadiBackend.name]
    print(f"compiled C is {v / c:.1f}x faster than CasADi's virtual machine "
          f"(target: at least 200x real time with the compiled code: "
          f"{'met' if duration / c >= 200 else 'NOT met'})")
    return 0
