"""What the legs must do: leg speeds and forces a scenario demands (the
actuator issue's section 2), from the reference alone and from a closed-loop run.

From the reference: the legs' lengths s(q_des), speeds ds/dt = J(q_des) qd_des
and the forces of exact feedback linearization along it,
F = J^-T (M qdd_des + h) (the generated ``fl_forces``). From a run: the true
leg speeds J(q) qd and the commanded forces. Shapes: (N, 6) per leg; SI units.
"""
from __future__ import annotations

import numpy as np


def reference_demand(reference, compiled) -> dict[str, np.ndarray]:
    """Leg lengths (m), speeds (m/s) and forces (N), (N, 6) each, along the reference."""
    s, v, f = (np.empty((reference.t.size, 6)) for _ in range(3))
    for k in range(reference.t.size):
        q, qd, qdd = reference.q_des[k], reference.qd_des[k], reference.qdd_des[k]
        s[k] = compiled.leg_lengths(q)
        v[k] = compiled.leg_jacobian(q) @ qd
        f[k] = compiled.fl_forces(q, qd, qdd)
    return {"length": s, "speed": v, "force": f}


def run_demand(result, compiled) -> dict[str, np.ndarray]:
    """Leg speeds (m/s) of the true motion and the commanded forces (N) of a run."""
    v = np.array([compiled.leg_jacobian(x[:6]) @ x[6:] for x in result.xi])
    return {"speed": v, "force": np.asarray(result.F)}


def summary(demand: dict[str, np.ndarray]) -> dict[str, float]:
    """Peak and RMS over all legs and samples of |speed| and |force|, and the
    largest stroke used (max - min of a leg's length), where known."""
    out = {}
    for key in ("speed", "force"):
        a = np.abs(demand[key])
        out[f"peak_{key}"] = float(a.max())
        out[f"rms_{key}"] = float(np.sqrt(np.mean(a ** 2)))
    if "length" in demand:
        s = demand["length"]
        out["stroke"] = float((s.max(axis=0) - s.min(axis=0)).max())
    return out
