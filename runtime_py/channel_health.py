"""Stuck channels: the windowed test, the isolation of a flagged channel, its
re-admission, and whether the pose stays observable without the isolated
channels. The same algorithm as ``runtime_c/src/stewart_controller.c``
(``channel_tests``, ``stuck_window``, ``pose_observable``).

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
twelve channels give. Otherwise ERR_UNOBSERVABLE (15), every sample.
"""
from __future__ import annotations

import math

import numpy as np

#: a frame counts if some channel moved by this fraction of its noise std
STUCK_EVIDENCE = 0.1
#: probability that a still, healthy channel fills its stuck window (per window)
STUCK_FALSE_ALARM = 1e-12
#: the shortest stuck window, samples (unquantized channels never repeat exactly)
STUCK_MIN_SAMPLES = 10
#: the longest: a channel that would need more has its stuck test off
STUCK_MAX_SAMPLES = 80
#: samples in a row with a repeat run below half the window to re-admit a channel
READMIT_SAMPLES = 50
#: the largest growth of a pose coordinate's one-sample std, isolated channels out
OBSERVABLE_STD_GROWTH = 40.0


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
        quantum = ((float(c["STEWART_ADC_MAX"]) - float(c["STEWART_ADC_MIN"]))
                   / 2.0 ** int(c["STEWART_ADC_BITS"]) / gain)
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
