"""The identification figures (docs/guides/legs.md "Identifying the drive"): the
synthetic logs of tests/test_identify.py, fitted, one row per parameter.

    make identify-figures            (about a minute: 2 + 16 fits)
"""
from __future__ import annotations

import sys
import warnings
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

NAMES = ("torque_constant", "rotor_inertia", "coulomb_friction", "viscous_friction",
         "bridge_drop", "efficiency_driving", "efficiency_backdriven", "pot_gain", "pot_offset")


def main() -> int:
    warnings.simplefilter("ignore")
    from modelgen.params import load_params
    from runtime_py.identify import fit as idf
    import test_identify as ti

    params = load_params()
    truth = ti.truth.__wrapped__(replace(params.drive, model="p16"))
    cases = {"unloaded": dict(f_load=0.0, s0=0.31), "8 N load": dict(f_load=8.0, s0=0.4)}
    worst = {c: {n: 0.0 for n in NAMES} for c in cases}
    misses = {c: [0, 0] for c in cases}
    shown = {}
    for case, kw in cases.items():
        for seed in range(8):
            t, duty, y = ti._log(params, truth, seed=seed, **kw)
            p = params if kw["f_load"] == 0 else params.replace(drive=replace(
                params.drive, coulomb_friction=truth.coulomb_friction,
                viscous_friction=truth.viscous_friction))    # from the unloaded fit
            r = idf.identify(t, duty, y, p, f_load=kw["f_load"])
            for n in NAMES:
                e = r.estimate(n)
                if e.status == "held":
                    continue
                true = getattr(truth, n)
                err = (e.value - true) / abs(true)
                worst[case][n] = max(worst[case][n], abs(err))
                misses[case][0] += abs(e.value - true) > e.ci
                misses[case][1] += 1
                if seed == (1 if case == "unloaded" else 0):
                    shown.setdefault(case, {})[n] = (err, e.ci / abs(true))
            if seed == (1 if case == "unloaded" else 0):
                shown.setdefault(case, {})["_quality"] = (r.rms_v, r.fit_percent, r.nfev)
    print("| parameter | error, unloaded (seed 1) | 95 % interval | error, 8 N load (seed 0) "
          "| 95 % interval | largest error over seeds 0-7, unloaded / loaded |")
    print("|---|---|---|---|---|---|")
    for n in NAMES:
        cells = []
        for case in cases:
            if n in shown[case]:
                err, ci = shown[case][n]
                cells += [f"{100 * err:+.2f} %", f"±{100 * ci:.2g} %"]
            else:
                cells += ["held", ""]
        w = " / ".join(f"{100 * worst[c][n]:.2g} %" if n in shown[c] else "held" for c in cases)
        print(f"| {n} | " + " | ".join(cells) + f" | {w} |")
    for case in cases:
        rms, fit, nfev = shown[case]["_quality"]
        print(f"{case}: RMS residual {1e3 * rms:.3g} mV, fit {fit:.2f} %, {nfev} simulations; "
              f"95 % intervals missed {misses[case][0]} of {misses[case][1]} values over 8 seeds")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
