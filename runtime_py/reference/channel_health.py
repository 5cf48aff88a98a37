"""Stuck channels: the windowed test, the isolation of a flagged channel, its
re-admission, and whether the pose stays observable without the isolated
channels. The same algorithm as ``runtime_c/src/controller/`` (ekf.c's
``channel_tests`` and ``pose_observable``, api.c's ``stuck_window``).

The stuck test. A channel whose noise model says it must vary repeats its
reading exactly (bit for bit) only if it is frozen, or if it is quantized and
the quantum is not small against the noise: a still, healthy channel whose
true value sits at the centre of a quantization bin of width q repeats with
probability p = erf(q / (2 sqrt(2) sigma)) per sample (noise sigma), so N
readings in a row equal the first with probability p^N. The window of a
channel is the smallest N with p^N <= STUCK_FALSE_ALARM (at least
STUCK_MIN_SAMPLES); where that N exceeds STUCK_MAX_SAMPLES (a quantum large
against the noise: a still channel legitimately repeats), the test is off for
that channel: it cannot tell a frozen reading from a still one, and says so
(``stuck_windows`` gives 0). The noise and quantum of each channel:

- encoders (ideal legs): sigma = STEWART_LEG_LENGTH_STD, q from the generated
  R (its leg variance is sigma^2 + q^2 / 12);
- potentiometers (P16 legs, any drive stage): sigma = STEWART_POT_NOISE_STD /
  STEWART_POT_GAIN, q = one ADC count / STEWART_POT_GAIN;
- Euler angles and body rates: sigma from R, not quantized.

Only a frame that shows noise counts: some usable channel moved by at least
STUCK_EVIDENCE of its noise std since its last reading. Otherwise (noise-free
inputs, a frame read again, a platform at rest without noise) every run
holds: nothing says the channels must vary (and a frame frozen whole is not
detected by this test). A channel whose repeat run
reaches its window is isolated: left out of the
EKF (as if dropped, but not counted as rejected), WARN_CHANNEL_ISOLATED (14)
every sample it is out. It is re-admitted after READMIT_SAMPLES samples in a
row whose repeat run stayed below half its window (the hysteresis). The
paper's mode (no gate) runs no channel test.

Observability: while a channel is isolated, the pose (6) must still be fixed
by the remaining leg and Euler-angle channels (the body rates do not read the
pose): the information matrix Lambda = sum over them of h_i^T h_i / R_ii
(h_i the leg Jacobian's row, or a unit row for an angle) at the committed
estimate must be positive definite, and each pose coordinate's one-sample
variance diag(Lambda^-1) at most OBSERVABLE_STD_GROWTH^2 times the one all
twelve channels give. Otherwise WARN_UNOBSERVABLE (15), every sample.
"""
from __future__ import annotations

import math

import numpy as np

# STUCK_EVIDENCE, STUCK_FALSE_ALARM, STUCK_MIN_SAMPLES, STUCK_MAX_SAMPLES,
# READMIT_SAMPLES, OBSERVABLE_STD_GROWTH and the drift test's DRIFT_*: the
# generated contract (modelgen/contracts/; stewart_controller.h's constants)
from runtime_py.contracts import (
    DRIFT_CLIP, DRIFT_H, DRIFT_K, DRIFT_MIN_REDUNDANCY, OBSERVABLE_STD_GROWTH, READMIT_SAMPLES,
    STUCK_EVIDENCE, STUCK_FALSE_ALARM, STUCK_MAX_SAMPLES, STUCK_MIN_SAMPLES, adc_lsb,
)


def stuck_window(sigma: float, quantum: float) -> int:
    """The stuck window (samples) of a channel of noise ``sigma`` and quantum
    ``quantum`` (0: not quantized); 0 if the test is off (see the module)."""
    p = math.erf(quantum / (2.0 * math.sqrt(2.0) * sigma)) if sigma > 0 else 1.0
    pn, n = 1.0, 0              # the smallest n with p^n <= STUCK_FALSE_ALARM, by products
    while pn > STUCK_FALSE_ALARM:
        n += 1
        if n > STUCK_MAX_SAMPLES:
            return 0
        pn *= p
    return max(n, STUCK_MIN_SAMPLES)


def channel_noise(constants: dict, r: np.ndarray, driven: bool) -> tuple[np.ndarray, np.ndarray]:
    """(12,) noise std and (12,) quantum of each channel (see the module);
    ``r`` (12,) the diagonal of R, ``driven``: P16 legs (potentiometers
    through the ADC)."""
    c = constants
    if driven:
        gain = float(c["STEWART_POT_GAIN"])
        sigma = float(c["STEWART_POT_NOISE_STD"]) / gain
        quantum = adc_lsb(float(c["STEWART_ADC_MIN"]), float(c["STEWART_ADC_MAX"]),
                          int(c["STEWART_ADC_BITS"])) / gain
    else:
        sigma = float(c["STEWART_LEG_LENGTH_STD"])
        quantum = math.sqrt(max(0.0, 12.0 * (float(r[0]) - sigma * sigma)))
    sigmas = np.array([sigma] * 6 + [math.sqrt(float(r[i])) for i in range(6, 12)])
    quanta = np.array([quantum] * 6 + [0.0] * 6)
    return sigmas, quanta


def stuck_windows(constants: dict, r: np.ndarray, driven: bool) -> np.ndarray:
    """(12,) int: each channel's stuck window (0: off); arguments as
    :func:`channel_noise`."""
    sigmas, quanta = channel_noise(constants, r, driven)
    return np.array([stuck_window(s, q) for s, q in zip(sigmas, quanta)], dtype=np.int64)


def pose_information(J: np.ndarray, r: np.ndarray, kept: np.ndarray) -> np.ndarray:
    """Lambda (6, 6) of the kept leg (0..5) and Euler-angle (6..8) channels:
    sum of h_i^T h_i / r_i, summed in channel order (as the C runtime)."""
    lam = np.zeros((6, 6))
    for i in range(6):
        if kept[i]:
            lam += np.outer(J[i], J[i]) / r[i]
    for k in range(3):
        if kept[6 + k]:
            lam[3 + k, 3 + k] += 1.0 / r[6 + k]
    return lam


def pose_variances(lam: np.ndarray) -> np.ndarray | None:
    """diag(Lambda^-1) by Cholesky (None if Lambda is not positive definite)."""
    try:
        low = np.linalg.cholesky(lam)
    except np.linalg.LinAlgError:
        return None
    inv = np.linalg.inv(low)
    return np.sum(inv * inv, axis=0)


def pose_observable(J: np.ndarray, r: np.ndarray, kept: np.ndarray) -> bool:
    """Whether the kept channels fix the pose (see the module)."""
    full = pose_variances(pose_information(J, r, np.ones(12, dtype=bool)))
    part = pose_variances(pose_information(J, r, kept))
    if full is None or part is None:
        return False
    return bool(np.all(part <= OBSERVABLE_STD_GROWTH ** 2 * full))


class ChannelHealth:
    """Per channel: the last usable reading, its repeat run, isolated or not,
    the re-admission count and the isolations (see the module)."""

    def __init__(self, windows: np.ndarray, sigmas: np.ndarray):
        self.windows = np.asarray(windows, dtype=np.int64)
        self.sigmas = np.asarray(sigmas, dtype=float)
        self.reset()

    def reset(self) -> None:
        self.last = np.zeros(12)
        self.have_last = np.zeros(12, dtype=bool)
        self.repeats = np.zeros(12, dtype=np.int64)
        self.isolated = np.zeros(12, dtype=bool)
        self.clean = np.zeros(12, dtype=np.int64)
        self.isolations = np.zeros(12, dtype=np.int64)

    def update(self, y: np.ndarray, usable: np.ndarray) -> np.ndarray:
        """The sample's readings y (12,) and which are usable; returns the
        isolated channels (12,) bool (the object's own array)."""
        # only a frame that shows noise counts: some usable channel moved by at
        # least STUCK_EVIDENCE of its noise std (else the runs hold)
        fresh = any(usable[i] and self.have_last[i]
                    and abs(y[i] - self.last[i]) >= STUCK_EVIDENCE * self.sigmas[i]
                    for i in range(12))
        for i in range(12):
            n = int(self.windows[i])
            if not usable[i]:
                continue
            repeat = bool(self.have_last[i] and y[i] == self.last[i])
            self.last[i], self.have_last[i] = y[i], True
            if not fresh or n == 0:
                continue
            self.repeats[i] = self.repeats[i] + 1 if repeat else 0
            if not self.isolated[i]:
                if self.repeats[i] + 1 >= n:           # n readings in a row equal
                    self.isolated[i], self.clean[i] = True, 0
                    self.isolations[i] += 1
            else:
                self.clean[i] = self.clean[i] + 1 if 2 * (self.repeats[i] + 1) < n else 0
                if self.clean[i] >= READMIT_SAMPLES:
                    self.isolated[i], self.clean[i] = False, 0
        return self.isolated


# ---- the drift test ------------------------------------------------------------
#
# A channel whose reading drifts (a slowly growing offset on an encoder or an
# Euler angle) stays inside the innovation gate (20 stds) for seconds: gating
# does not catch it, and the estimator follows it. The test is a two-sided
# CUSUM per pose channel (the six legs, the three Euler angles) on its parity
# residual z, clipped to +-DRIFT_CLIP (a spike inside the gate moves a sum by
# at most DRIFT_CLIP - DRIFT_K; the gate handles those):
#   g+ = max(0, g+ + z - DRIFT_K),  g- = max(0, g- - z - DRIFT_K),
# updated in each EKF cycle for each pose channel the update accepted. z is
# the innovation at the prediction nu0 = y - h(x-) (angles wrapped) less
# h_i dq, dq the pose correction the accepted pose channels give by weighted
# least squares (Lambda = sum h_j^T h_j / r_j, h_j the pose columns of the
# Jacobian's row j at x-), over its std sqrt(r_i - h_i Lambda^-1 h_i^T) (at
# most DRIFT_MIN_REDUNDANCY r_i, or Lambda not positive definite: no residual,
# the sums hold). An error of the predicted pose (a plant that is not the
# model, a transient the disturbance estimate has not caught up with) is of
# the form h dq and drops out: the innovations at the prediction themselves
# carry it (30 % heavier leg bottoms move them by two stds for seconds), the
# parity residuals do not. A channel's own offset does not drop out; with
# these sensors the legs alone nearly fix the pose (the angles' noise is
# about 40 times the legs' in pose terms, leverage 0.985 per leg), so a leg's
# offset shows in every leg's residual, most in its own.
#
# A sum above DRIFT_H isolates its channel (the largest sum if several)
# exactly as the stuck test isolates one (WARN_CHANNEL_ISOLATED from the next
# sample, counted with the stuck test's isolations, the observability check);
# every parity sum restarts at 0 (the evidence was shared). The residuals of
# some channels are nearly collinear (a leg's with its neighbours' and the
# yaw's: correlation 0.9 at home), so the largest sum can point at the wrong
# one of them; the rest then still disagree and the alarm comes back: one
# channel is out for drift at a time, and an alarm while one is out
# re-admits it and isolates the new largest. While isolated
# for drift, the channel's reading (screened: finite and plausible) is
# compared with the pose the others fix: its parity residual outside the fit,
# over sqrt(r_i + h_i Lambda^-1 h_i^T), feeds two re-admission sums of the
# same form, each held at most DRIFT_H; it is re-admitted after
# READMIT_SAMPLES EKF cycles in a row with both at most DRIFT_H / 2 (the
# offset has gone), its sums restarting at 0. The body rates are not tested:
# one sample has no redundancy for them, and a gyro's drift is a change of
# its bias, which the bias states take up. The paper's mode (no gate) runs no
# drift test. The figures that set DRIFT_K and DRIFT_H are in
# tests/test_drift_channels.py.

class DriftTest:
    """Per pose channel: the parity sums, the re-admission sums, whether it is
    isolated for drift, the re-admission count, and the drift isolations (see
    above); arrays of 12 (the rates' entries stay 0)."""

    def __init__(self, enabled: bool = True):
        self.enabled = enabled
        self.reset()

    def reset(self) -> None:
        self.parity = np.zeros((2, 12))          # g+, g- of the parity residual
        self.readmit = np.zeros((2, 12))         # g+, g- of its residual, while isolated
        self.drifting = np.zeros(12, dtype=bool)
        self.clean = np.zeros(12, dtype=np.int64)
        self.isolations = np.zeros(12, dtype=np.int64)

    @staticmethod
    def _cusum(sums: np.ndarray, i: int, z: float) -> None:
        zc = min(max(z, -DRIFT_CLIP), DRIFT_CLIP)
        sums[0, i] = max(0.0, sums[0, i] + zc - DRIFT_K)
        sums[1, i] = max(0.0, sums[1, i] - zc - DRIFT_K)

    def update(self, z_parity: np.ndarray, accepted: np.ndarray, watched: np.ndarray) -> int:
        """One EKF cycle: z_parity (12,) (NaN: none; a drift-isolated
        channel's outside the fit), ``accepted`` the channels the update fused,
        ``watched`` the drift-isolated channels whose reading was screened.
        Returns the channel isolated in this cycle, or -1."""
        if not self.enabled:
            return -1
        worst, which = DRIFT_H, -1
        for i in range(9):
            zp = float(z_parity[i])
            if self.drifting[i]:
                if not (watched[i] and math.isfinite(zp)):
                    continue
                self._cusum(self.readmit, i, zp)
                np.minimum(self.readmit[:, i], DRIFT_H, out=self.readmit[:, i])
                quiet = 2.0 * max(self.readmit[0, i], self.readmit[1, i]) <= DRIFT_H
                self.clean[i] = self.clean[i] + 1 if quiet else 0
                if READMIT_SAMPLES <= self.clean[i]:               # the offset has gone
                    self.drifting[i], self.clean[i] = False, 0
                    self.readmit[:, i] = 0.0
                continue
            if not (accepted[i] and math.isfinite(zp)):
                continue
            self._cusum(self.parity, i, zp)
            g = max(self.parity[0, i], self.parity[1, i])
            if g > worst:
                worst, which = g, i
        if which < 0:
            return -1
        # one channel out for drift at a time: an alarm while one is out says
        # that it was not (or not the only) one; it is re-admitted
        self.clean[self.drifting] = 0
        self.readmit[:, self.drifting] = 0.0
        self.drifting[:] = False
        self.drifting[which], self.clean[which] = True, 0
        self.readmit[:, which] = 0.0
        self.isolations[which] += 1
        self.parity[:, :9] = 0.0
        return which


def parity_residuals(nu: np.ndarray, h_pose: np.ndarray, r: np.ndarray, kept: np.ndarray,
                     watched: np.ndarray | None = None) -> np.ndarray:
    """z (12,): the parity residuals of the kept pose channels and of the
    ``watched`` ones outside the fit (see above), NaN elsewhere: ``nu`` (12,)
    the innovations at the prediction, ``h_pose`` (9, 6) the pose columns of
    their Jacobian rows, ``kept`` (9,) the channels of the fit (accepted),
    ``watched`` (9,) (default none)."""
    z = np.full(12, math.nan)
    lam, b = np.zeros((6, 6)), np.zeros(6)
    for i in range(9):
        if kept[i]:
            lam += np.outer(h_pose[i], h_pose[i]) / r[i]
            b += h_pose[i] * (nu[i] / r[i])
    try:
        low = np.linalg.cholesky(lam)
    except np.linalg.LinAlgError:
        return z
    dq = np.linalg.solve(low.T, np.linalg.solve(low, b))
    for i in range(9):
        if not (kept[i] or (watched is not None and watched[i])):
            continue
        w = np.linalg.solve(low, h_pose[i])
        var = r[i] - float(w @ w) if kept[i] else r[i] + float(w @ w)
        if var > DRIFT_MIN_REDUNDANCY * r[i]:
            z[i] = (nu[i] - float(h_pose[i] @ dq)) / math.sqrt(var)
    return z


def wrapped_innovations(y: np.ndarray, y_pred: np.ndarray) -> np.ndarray:
    """nu0 = y - h(x-) (12,), the angles wrapped to [-pi, pi)."""
    with np.errstate(invalid="ignore"):      # a non-finite reading: never used
        nu = np.asarray(y, dtype=float) - y_pred
        nu[6:9] = nu[6:9] - 2.0 * math.pi * np.floor((nu[6:9] + math.pi) / (2.0 * math.pi))
    return nu

