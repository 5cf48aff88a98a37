"""What the legs must do: leg speeds and forces a scenario demands (the
actuator issue's section 2), from the reference alone and from a closed-loop run,
and which P16 gear ratio can deliver them.

From the reference: the legs' lengths s(q_des), speeds ds/dt = J(q_des) qd_des,
accelerations J qdd_des + Jdot qd_des and the forces of exact feedback
linearization along it, F = J^-T (M qdd_des + h) (the generated ``fl_forces``).
From a run: the true leg speeds J(q) qd, the commanded forces and the legs'
accelerations those forces give the plant (J qdd + Jdot qd, qdd = M^-1 (J^T F - h)).
Shapes: (N, 6) per leg; SI units.

Against a P16 variant (:func:`variant_verdict`): the drive model's force-speed
line at full duty (``modelgen.drive.steady_force``, the smoothing left out),
F_line(v) = eta_d (X i(v) - c v - F_c), i(v) = (V_s - V_0 - X v) / (R + r_b).
A leg moving at |v| while pushing F and accelerating at a needs the motor to
supply k F + m_r a + friction, so it can as long as |F| + eta_d m_r |a| <=
F_line(|v|) (the reflected rotor inertia m_r seen through the screw; its sign
against F left out: conservative). Every sample of every leg is checked; the
verdict's ratio is the largest demanded speed over the speed the line allows at
that sample's force (> 1: infeasible, by that factor).
"""
from __future__ import annotations

import math

import numpy as np

from modelgen import drive as drv

#: the gear ratios Actuonix sells the P16 with (same motor and lead screw)
P16_GEAR_RATIOS = (22, 64, 256)


def reference_demand(reference, compiled) -> dict[str, np.ndarray]:
    """Leg lengths (m), speeds (m/s) and forces (N), (N, 6) each, along the reference."""
    s, v, a, f = (np.empty((reference.t.size, 6)) for _ in range(4))
    for k in range(reference.t.size):
        q, qd, qdd = reference.q_des[k], reference.qd_des[k], reference.qdd_des[k]
        J = compiled.leg_jacobian(q)
        s[k] = compiled.leg_lengths(q)
        v[k] = J @ qd
        a[k] = J @ qdd + compiled.leg_accel_bias(q, qd)
        f[k] = compiled.fl_forces(q, qd, qdd)
    return {"length": s, "speed": v, "accel": a, "force": f}


def run_demand(result, compiled) -> dict[str, np.ndarray]:
    """Leg speeds (m/s) and accelerations (m/s^2) of the true motion and the
    commanded forces (N) of a run."""
    F = np.asarray(result.F)
    v, a = np.empty_like(F), np.empty_like(F)
    for k, x in enumerate(result.xi):
        q, qd = x[:6], x[6:]
        J = compiled.leg_jacobian(q)
        v[k] = J @ qd
        a[k] = J @ compiled.forward_dynamics(q, qd, F[k]) + compiled.leg_accel_bias(q, qd)
    return {"speed": v, "accel": a, "force": F}


def summary(demand: dict[str, np.ndarray]) -> dict[str, float]:
    """Peak and RMS over all legs and samples of |speed|, |force| and |accel|
    (where known), and the largest stroke used (max - min of a leg's length),
    where known."""
    out = {}
    for key in ("speed", "force") + (("accel",) if "accel" in demand else ()):
        a = np.abs(demand[key])
        out[f"peak_{key}"] = float(a.max())
        out[f"rms_{key}"] = float(np.sqrt(np.mean(a ** 2)))
    if "length" in demand:
        s = demand["length"]
        out["stroke"] = float((s.max(axis=0) - s.min(axis=0)).max())
    return out


# --------------------------------------------------------------------------
# the P16 variants against a demand

def line_force(d: drv.DriveParams, speed):
    """The force-speed line at full duty, N, at leg speeds ``speed`` >= 0 (m/s),
    vectorized (``drive.steady_force(d, 1, v)`` for v > 0; < 0 beyond the
    no-load speed: the leg cannot move that fast)."""
    v = np.asarray(speed, dtype=float)
    r = d.motor_resistance + d.bridge_resistance
    i = np.maximum(d.supply_voltage - d.bridge_drop - d.force_constant * v, 0.0) / r
    net = d.force_constant * i - d.viscous_leg * v - d.coulomb_leg
    return np.where(net >= 0, d.efficiency_driving * net,
                    net / d.efficiency_backdriven if d.efficiency_backdriven > 0 else -np.inf)


def line_speed(d: drv.DriveParams, force):
    """The speed (m/s) the line allows at full duty while the leg pushes ``force``
    (N, >= 0): 0 at and beyond the stall force."""
    F = np.asarray(force, dtype=float)
    r = d.motor_resistance + d.bridge_resistance
    X = d.force_constant
    v = ((X * (d.supply_voltage - d.bridge_drop) / r - d.coulomb_leg - F / d.efficiency_driving)
         / (X * X / r + d.viscous_leg))
    return np.maximum(v, 0.0)


def stall_force(d: drv.DriveParams) -> float:
    """The largest force (N) the leg still moves against at full duty: the line at
    v -> 0+ (friction included)."""
    return float(line_force(d, 0.0))


def variant_verdict(d: drv.DriveParams, demand: dict[str, np.ndarray]) -> dict:
    """Whether a drive can do ``demand`` (speed, force and, if known, accel per
    leg and sample) at full duty: ``feasible``; ``ratio``, the largest demanded
    speed over the speed the line allows at that sample's force (inf: a force
    beyond the stall force while moving); ``stall_ratio``, the largest force
    demanded while moving over the stall force; ``force_demand``, the largest
    |F| + eta_d m_r |a|; ``force_at_peak_speed``, the line at the peak speed
    (< 0: faster than the no-load speed)."""
    v = np.abs(demand["speed"])
    need = np.abs(demand["force"])
    if "accel" in demand:
        need = need + d.efficiency_driving * d.reflected_inertia * np.abs(demand["accel"])
    allowed = line_speed(d, need)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(v > 0, v / allowed, np.where(need > stall_force(d), np.inf, 0.0))
    worst = float(ratio.max())
    moving = need[v > 0]
    return {"feasible": worst <= 1.0, "ratio": worst, "force_demand": float(need.max()),
            "stall_ratio": float(moving.max()) / stall_force(d) if moving.size else 0.0,
            "force_at_peak_speed": float(line_force(d, v.max())),
            "no_load_speed": drv.no_load_speed(d), "stall_force": stall_force(d),
            "reflected_inertia": d.reflected_inertia}


def variants(base: drv.DriveParams, demands: dict[str, dict], ratios=P16_GEAR_RATIOS) -> list[dict]:
    """One row per gear ratio (same motor and screw as ``base``): its line's
    figures and a verdict per named demand."""
    rows = []
    for n in ratios:
        d = base.with_gear_ratio(n)
        rows.append({"gear_ratio": n,
                     **{name: variant_verdict(d, dem) for name, dem in demands.items()}})
    return rows


def has_jumps(demand: dict[str, np.ndarray], dt: float) -> bool:
    """Whether the legs' lengths jump between samples: by more than ten times what
    the demand's peak speed covers in a sample (plus 0.1 mm). A jump (a step in the
    reference) demands no finite speed: only the closed loop shows what it costs."""
    if "length" not in demand or len(demand["length"]) < 2:
        return False
    step = np.abs(np.diff(demand["length"], axis=0)).max()
    return bool(step > 10 * np.abs(demand["speed"]).max() * dt + 1e-4)


def verdict_text(v: dict | None) -> str:
    """'yes, 0.41' / 'no, 1.33x' (demanded / available speed at the worst sample),
    'no, F 1.3x stall' (a force beyond the stall force while moving: no speed is
    available), 'jumps' (None)."""
    if v is None:
        return "jumps"
    if v["feasible"]:
        return f"yes, {v['ratio']:.3f}"
    if math.isinf(v["ratio"]):
        return f"no, F {v['stall_ratio']:.1f}x stall"
    return f"no, {v['ratio']:.2f}x"
