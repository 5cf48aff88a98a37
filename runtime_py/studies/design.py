"""LQR weights from bandwidth and damping targets, per axis of the double integrator.

Under exact feedback linearization each axis is qdd = u, and the law
u = -kp (q - q_des) - kv (qd - qd_des) (qd_des = 0 in a set-point) closes it as
the second-order T(s) = kp / (s^2 + kv s + kp): natural frequency
wn = sqrt(kp), damping zeta = kv / (2 wn). The continuous LQR of the axis with
weights (qp, qv) on (q, qd) and r on u has the closed form (the Riccati
equation of a double integrator)

    kp = sqrt(qp / r),    kv = sqrt(qv / r + 2 kp),

so a target (wn, zeta) needs qp = r wn^4 and qv = 2 r wn^2 (2 zeta^2 - 1):
zeta >= 1/sqrt(2), the damping every LQR of a double integrator has at least.
The target's -3 dB bandwidth is wb = wn sqrt(1 - 2 zeta^2 + sqrt(4 zeta^4 -
4 zeta^2 + 2)), the standard second-order's. Frequencies in rad/s.
"""
from __future__ import annotations

import math

import numpy as np

from modelgen.control_design import double_integrator

#: the smallest damping an LQR of a double integrator can have
MIN_DAMPING = 1.0 / math.sqrt(2.0)


def bandwidth_factor(damping: float) -> float:
    """wb / wn of the second-order T(s) = wn^2 / (s^2 + 2 zeta wn s + wn^2)."""
    z2 = damping * damping
    return math.sqrt(1.0 - 2.0 * z2 + math.sqrt(4.0 * z2 * z2 - 4.0 * z2 + 2.0))


def axis_weights(bandwidth: float, damping: float, input_weight: float) -> tuple[float, float]:
    """(qp, qv): the state weights on one axis's position and velocity that give
    the -3 dB ``bandwidth`` (rad/s) and ``damping`` with input weight r."""
    if not (math.isfinite(bandwidth) and bandwidth > 0):
        raise ValueError(f"the bandwidth must be a positive number of rad/s, not {bandwidth}")
    if not math.isfinite(damping):
        raise ValueError(f"the damping must be a finite number (0.7071 or more), not {damping}")
    if not damping >= MIN_DAMPING - 1e-12:
        raise ValueError(f"damping {damping} is below {MIN_DAMPING:.4f}, the least an LQR of a "
                         "double integrator gives (its gain margin is infinite, its phase "
                         "margin at least 60 degrees): ask for 0.7071 or more")
    wn = bandwidth / bandwidth_factor(damping)
    r = float(input_weight)
    return r * wn ** 4, max(0.0, 2.0 * r * wn ** 2 * (2.0 * damping ** 2 - 1.0))


def state_weights(bandwidths, dampings, input_weights) -> np.ndarray:
    """The diagonal (12,) of N: positions' weights, then velocities', from
    per-axis (6,) targets (scalars broadcast) and the diagonal of O (6,)."""
    wb = np.broadcast_to(np.asarray(bandwidths, float), (6,))
    zeta = np.broadcast_to(np.asarray(dampings, float), (6,))
    r = np.asarray(input_weights, float)
    pairs = [axis_weights(float(wb[i]), float(zeta[i]), float(r[i])) for i in range(6)]
    return np.array([p for p, _ in pairs] + [v for _, v in pairs])


def lqr_gain_of(state_weight, input_weight) -> np.ndarray:
    """K (6, 12) of the continuous double integrator with these diagonals,
    from python-control's ``lqr`` (double precision: a design's proposal; the
    generator recomputes it exactly from the weights written to the file)."""
    import control

    a, b = double_integrator()
    K, _, _ = control.lqr(a, b, np.diag(state_weight), np.diag(input_weight))
    return np.asarray(K)


def axis_targets(K: np.ndarray) -> list[tuple[float, float, float]]:
    """Per axis (wn, zeta, wb) of a gain K (6, 12) on the double integrator."""
    out = []
    for i in range(6):
        kp, kv = K[i, i], K[i, 6 + i]
        wn = math.sqrt(kp)
        zeta = kv / (2.0 * wn)
        out.append((wn, zeta, wn * bandwidth_factor(zeta)))
    return out
