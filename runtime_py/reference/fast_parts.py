"""The fast path's vectorized parts (runtime_py.reference.fast): the finite
check, the height schedules interpolated once per cycle, the parity residuals
in one solve, and the stuck and drift tests vectorized while no channel is
isolated, each equal to the reference's (tests/test_fast_controller.py)."""
from __future__ import annotations

import math

import numpy as np

from runtime_py.contracts import DRIFT_CLIP, DRIFT_H, DRIFT_K, DRIFT_MIN_REDUNDANCY, STUCK_EVIDENCE
from runtime_py.reference.channel_health import ChannelHealth, DriftTest

#: ndarray.any and .all without their Python-level wrapper (a sample makes
#: some twenty): over the first axis, so on the 1-D arrays here only
ANY, ALL = np.logical_or.reduce, np.logical_and.reduce


def all_finite(a: np.ndarray) -> bool:
    """``np.isfinite(a).all()``: a sum of squares is finite only if every entry
    is, and short of an overflow conversely (entries beyond 1e154: numpy warns
    of it, and the entrywise test decides)."""
    v = np.asarray(a, dtype=float).reshape(-1)
    return math.isfinite(v.dot(v)) or bool(ALL(np.isfinite(v)))


def schedule_point(heights: list[float], z: float) -> tuple[int, float | None]:
    """Where :func:`runtime_py.reference.ekf.interpolate` evaluates its tables
    at height z: (i, w), the value tables[i] + w (tables[i + 1] - tables[i]),
    or (i, None), tables[i] itself (one height, or z at or beyond an end)."""
    if len(heights) == 1 or not z > heights[0]:
        return 0, None
    if z >= heights[-1]:
        return len(heights) - 1, None
    i = min(int((z - heights[0]) / (heights[1] - heights[0])), len(heights) - 2)
    return i, (z - heights[i]) / (heights[i + 1] - heights[i])


class Schedule:
    """Tables (n, ...) of a height schedule, their differences precomputed:
    ``at(i, w, out)`` writes the interpolated value into ``out`` (any layout)."""

    def __init__(self, tables: np.ndarray):
        self.tables = np.array(tables, dtype=float)
        self.diffs = self.tables[1:] - self.tables[:-1]

    def at(self, i: int, w: float | None, out: np.ndarray) -> np.ndarray:
        if w is None:
            out[...] = self.tables[i]
        else:
            np.multiply(self.diffs[i], w, out=out)
            np.add(self.tables[i], out, out=out)
        return out


def parity_residuals_batched(nu, h_pose, r, kept, watched) -> np.ndarray:
    """:func:`runtime_py.reference.channel_health.parity_residuals` with the
    information summed in channel order as there and every channel's solve in
    one call: z (12,), NaN where none."""
    z = np.full(12, math.nan)
    idx = np.flatnonzero(kept)
    rows, rk = h_pose[idx], r[idx]
    lam = (rows[:, :, None] * rows[:, None, :] / rk[:, None, None]).sum(axis=0)
    b = (rows * (nu[idx] / rk)[:, None]).sum(axis=0)
    try:
        low = np.linalg.cholesky(lam)
    except np.linalg.LinAlgError:
        return z
    dq = np.linalg.solve(low.T, np.linalg.solve(low, b))
    kept_or_watched = kept | watched
    sel = np.flatnonzero(kept_or_watched)
    w = np.linalg.solve(low, h_pose[sel].T)
    ww = (w * w).sum(axis=0)
    var = np.where(kept[sel], r[sel] - ww, r[sel] + ww)
    ok = var > DRIFT_MIN_REDUNDANCY * r[sel]
    z[sel[ok]] = (nu[sel[ok]] - h_pose[sel[ok]] @ dq) / np.sqrt(var[ok])
    return z


class FastChannelHealth(ChannelHealth):
    """The stuck test of :class:`ChannelHealth`, vectorized while no channel is
    isolated (the reference's loop otherwise)."""

    def update(self, y: np.ndarray, usable: np.ndarray) -> np.ndarray:
        if ANY(self.isolated):
            return super().update(y, usable)
        seen = usable & self.have_last
        fresh = bool(ANY(seen & (np.abs(y - self.last) >= STUCK_EVIDENCE * self.sigmas)))
        repeat = seen & (y == self.last)
        np.copyto(self.last, y, where=usable)
        self.have_last |= usable
        if not fresh:
            return self.isolated
        tested = usable & (self.windows > 0)
        self.repeats[tested & ~repeat] = 0
        self.repeats[tested & repeat] += 1
        flagged = tested & (self.repeats + 1 >= self.windows)
        if ANY(flagged):
            self.isolated |= flagged
            self.clean[flagged] = 0
            self.isolations[flagged] += 1
        return self.isolated


class FastDriftTest(DriftTest):
    """The drift test of :class:`DriftTest`, vectorized while no channel is out
    for drift (the reference's loop otherwise)."""

    def update(self, z_parity: np.ndarray, accepted: np.ndarray, watched: np.ndarray) -> int:
        if not self.enabled or ANY(self.drifting):
            return super().update(z_parity, accepted, watched)
        z = z_parity[:9]
        active = accepted[:9] & np.isfinite(z)
        zc = np.minimum(np.maximum(np.where(active, z, 0.0), -DRIFT_CLIP), DRIFT_CLIP)
        high, low = self.parity[0, :9], self.parity[1, :9]
        np.copyto(high, np.maximum(0.0, high + zc - DRIFT_K), where=active)
        np.copyto(low, np.maximum(0.0, low - zc - DRIFT_K), where=active)
        g = np.where(active, np.maximum(high, low), -math.inf)
        which = int(np.argmax(g))
        if not g[which] > DRIFT_H:
            return -1
        self.drifting[which], self.clean[which] = True, 0
        self.readmit[:, which] = 0.0
        self.isolations[which] += 1
        self.parity[:, :9] = 0.0
        return which
