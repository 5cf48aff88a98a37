"""The excitation of a leg on the bench (:func:`excitation`: end-stop sweep, steps,
ramps, chirp, timed on the parameter file's nominal leg) and the log a board
would write for it (:func:`synthetic_log`, the ADC's :func:`quantize`)."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from modelgen import drive as drv
from modelgen.drive import DriveParams

from modelgen.bench_model import simulate_bench

from runtime_py.contracts import adc_volts
from runtime_py.identify.io import LogError


#: the duty of the end-stop-to-end-stop sweep (slow: 20 mm/s with the default P16 22:1)
SWEEP_DUTY = 0.6


#: seconds at rest (duty 0) at each end stop and between the segments
DWELL = 1.5


#: the identification segments must keep the nominal leg this fraction of the
#: stroke away from each end stop (room for a leg ~20 % off the nominal)
STROKE_MARGIN = 0.15


EXCITATION_KINDS = ("steps", "ramps", "chirp", "sweep", "all")


def quantize(volts: np.ndarray, d: DriveParams) -> np.ndarray:
    """The ADC's reading (V) of voltages (any shape): ``adc_bits`` codes over
    [adc_min, adc_max), rounded to the nearest code, clipped at the rails (the
    contract's sensor model, :func:`runtime_py.contracts.adc_volts`)."""
    return adc_volts(np.asarray(volts, float), d.adc_min, d.adc_max, d.adc_bits)


def synthetic_log(t: np.ndarray, duty: np.ndarray, d: DriveParams, s_min: float, s_max: float,
                  s0: float, f_load: float = 0.0, seed: int = 0,
                  substep_factor: int = 4) -> np.ndarray:
    """The pot voltages (N,) V a board would log for leg drive ``d``: the bench
    model with ``substep_factor`` times the fit's sub-steps, Gaussian pot noise
    of ``d.pot_noise_std`` and the ADC's quantization (``quantize``)."""
    sim = simulate_bench(d, s_min, s_max, t, duty, s0, f_load,
                         substeps=substep_factor * d.plant_substeps)
    rng = np.random.default_rng(seed)
    v = drv.pot_voltage(d, sim["s"]) + d.pot_noise_std * rng.standard_normal(t.size)
    return quantize(v, d)


def _hold(levels, hold: float, dt: float) -> np.ndarray:
    n = max(1, int(round(hold / dt)))
    return np.repeat(np.asarray(levels, float), n)


def _segment(kind: str, amplitude: float, duration: float, dt: float) -> np.ndarray:
    """The duty samples (dt apart) of one identification segment, zero-mean and
    sign-symmetric (no net displacement on a symmetric leg), ending at 0."""
    a = amplitude
    if kind == "steps":
        # steps up and down in magnitude (a step 1 -> 0.5 lets the leg coast
        # with the bridge off: V_0 apart from F_c), around the dead band (0.3)
        levels = np.array([1, 0.5, 0, -1, -0.5, 0, 0.3, 0, -0.3, 0,
                           0.7, 0.2, 0, -0.7, -0.2, 0]) * a
        return _hold(levels, duration / levels.size, dt)
    n = max(8, int(round(duration / dt)))
    x = np.arange(n) / n
    if kind == "ramps":
        # triangles 0 -> a -> 0 -> -a -> 0: one slow (half the time), two faster
        def tri(u):
            return np.interp(u, [0, 0.25, 0.5, 0.75, 1], [0, 1, 0, -1, 0])
        u = np.where(x < 0.5, tri(2 * x), tri((4 * x) % 1))
        return a * u
    if kind == "chirp":
        # sine sweep 0.5 Hz -> 5 Hz, logarithmic, faded in and out over 5 %
        f0, f1 = 0.5, 5.0
        tt = x * duration
        k = math.log(f1 / f0) / duration
        phase = 2 * math.pi * f0 * (np.exp(k * tt) - 1) / k
        fade = np.clip(np.minimum(x, 1 - x) / 0.05, 0, 1)
        return a * fade * np.sin(phase)
    raise LogError(f"unknown excitation kind {kind!r} (one of {', '.join(EXCITATION_KINDS)})")


def _check_request(kind: str, amplitude: float, duration: float, f_load: float, params) -> None:
    """LogError for an excitation that cannot be made."""
    if not 0 < amplitude <= 1:
        raise LogError(f"amplitude {amplitude:g}: must be in (0, 1]")
    if not (math.isfinite(duration) and 0 < duration <= 600):
        raise LogError(f"duration {duration:g}: must be > 0 s and at most 600 s")
    if not math.isfinite(f_load):
        raise LogError(f"load {f_load:g}: must be a finite force (N)")
    if kind not in EXCITATION_KINDS:
        raise LogError(f"unknown excitation kind {kind!r} (one of {', '.join(EXCITATION_KINDS)})")
    if kind in ("sweep", "all") and params is None:
        raise LogError("the sweep is timed on the parameter file's nominal leg: give params")


class _Profile:
    """A duty profile being put together, piece by piece, and (with ``params``)
    the file's nominal leg simulated along it (``f_load`` N), from ``leg_start``
    (default mid-stroke)."""

    def __init__(self, dt: float, params, f_load: float, leg_start: float | None):
        self.dt, self.params, self.f_load = dt, params, f_load
        self.rest = np.zeros(int(round(DWELL / dt)))
        self.pieces, self.ident, self.s_parts = [], [], []
        self.v_slow = None
        if params is not None:
            self.d = replace(params.drive, model="p16")
            self.s_min, self.s_max = params.min_length, params.max_length
            self.stroke, self.mid = self.s_max - self.s_min, 0.5 * (self.s_min + self.s_max)
            self.state = {"s": self.mid if leg_start is None else leg_start, "v": 0.0,
                          "duty": None}

    def run(self, samples):
        """The nominal leg's lengths at the samples' times, continuing from the
        profile so far, and its state after them (nothing is added)."""
        state, dt = self.state, self.dt
        first = state["duty"] is None
        ext = samples if first else np.concatenate([[state["duty"]], samples])
        sim = simulate_bench(self.d, self.s_min, self.s_max, np.arange(ext.size) * dt, ext,
                             state["s"], self.f_load, v0=state["v"])
        return (sim["s"] if first else sim["s"][1:]), sim["s"][-1], sim["s_dot"][-1]

    def add(self, samples, identifying=False):
        self.pieces.append(samples)
        self.ident.append(np.full(samples.size, identifying))
        if self.params is not None:
            s, self.state["s"], self.state["v"] = self.run(samples)
            self.state["duty"] = samples[-1]
            self.s_parts.append(s)

    def back_to_mid(self):
        """duty +-SWEEP_DUTY until the nominal leg is at mid-stroke, then rest."""
        s_end, mid = self.state["s"], self.mid
        if abs(s_end - mid) <= 0.002:
            return
        probe = _hold([-math.copysign(SWEEP_DUTY, s_end - mid)], 2 * self.stroke / self.v_slow,
                      self.dt)
        s = self.run(probe)[0]
        crossed = np.nonzero(np.sign(s - mid) != np.sign(s_end - mid))[0]
        self.add(probe[:int(crossed[0]) + 1 if crossed.size else probe.size])
        self.add(self.rest)

    def sweep(self):
        """The end-stop-to-end-stop sweep (the pot's calibration), then back to mid-stroke."""
        dt, rest = self.dt, self.rest
        # the slower direction's steady speed on the nominal leg (the load slows one)
        probe = self.run(np.concatenate([_hold([SWEEP_DUTY], 2.0, dt), rest,
                                         _hold([-SWEEP_DUTY], 2.0, dt)]))[0]
        k1, k2 = int(round(2.0 / dt)) - 1, probe.size - 1
        self.v_slow = min(abs(probe[k1] - probe[k1 - 10]),
                          abs(probe[k2] - probe[k2 - 10])) / (10 * dt)
        full = 1.3 * self.stroke / self.v_slow + 0.5    # from anywhere, for a leg 30 % slower
        for level, hold in ((-SWEEP_DUTY, full), (0.0, DWELL), (SWEEP_DUTY, full), (0.0, DWELL)):
            self.add(_hold([level], hold, dt))
        self.back_to_mid()

    def check_margin(self, t: np.ndarray) -> None:
        """LogError if an identification segment takes the nominal leg closer
        than STROKE_MARGIN of the stroke to an end stop."""
        mask = np.concatenate(self.ident)
        s = np.concatenate(self.s_parts)
        lo = self.s_min + STROKE_MARGIN * self.stroke
        hi = self.s_max - STROKE_MARGIN * self.stroke
        bad = mask & ((s < lo) | (s > hi))
        if bad.any():
            k = int(np.argmax(bad))
            raise LogError(
                f"the excitation would take the nominal leg to {s[k]:.4f} m at t = {t[k]:.2f} s, "
                f"closer than {STROKE_MARGIN:.0%} of the stroke to an end stop "
                f"(identification segments must stay in [{lo:.3f}, {hi:.3f}] m): "
                "lower the amplitude or the duration")


def excitation(kind: str = "all", amplitude: float = 0.8, duration: float = 10.0,
               dt: float = 0.01, params=None, f_load: float = 0.0,
               leg_start: float | None = None):
    """A duty profile for one leg on the bench: ``(t, duty)``, (N,) each, t in s
    from 0 at ``dt``, duty in [-1, 1].

    kind: ``steps`` (16 levels of ``duration``/16 each: up, down, through zero,
    a step 1 -> 0.5 that lets the leg coast), ``ramps`` (triangles to +-amplitude,
    one slow, two fast), ``chirp`` (0.5 -> 5 Hz), ``sweep`` (the pot
    calibration: duty -0.6 into the retracted end stop from wherever the leg is,
    rest, +0.6 through the whole stroke into the extended stop, rest, back to
    mid-stroke), or ``all`` (the sweep, then steps, ramps and chirp). Each
    identification segment lasts ``duration`` s at peak |duty| ``amplitude``,
    starts and ends at rest (1.5 s at duty 0), and is followed by a move back
    to mid-stroke computed on the nominal model.

    With ``params`` (modelgen Params; needed for the sweep and ``all``) the
    profile is simulated on the file's nominal leg (``f_load`` N): if an
    identification segment would come closer than 15 % of the stroke to an
    end stop, LogError says where (lower the amplitude or the duration). The
    leg is taken to start at ``leg_start`` (default mid-stroke; the sweep's
    timing assumes nothing about it)."""
    _check_request(kind, amplitude, duration, f_load, params)
    kinds = ["steps", "ramps", "chirp"] if kind == "all" else [kind]
    profile = _Profile(dt, params, f_load, leg_start)
    profile.add(profile.rest)
    if kind in ("sweep", "all"):
        profile.sweep()
    elif params is not None:
        profile.v_slow = drv.no_load_speed(profile.d, SWEEP_DUTY)
    for k in kinds if kind != "sweep" else []:
        profile.add(np.concatenate([_segment(k, amplitude, duration, dt), profile.rest]),
                    identifying=True)
        if params is not None:              # back to mid-stroke on the nominal leg
            profile.back_to_mid()
    duty = np.concatenate(profile.pieces)
    t = np.arange(duty.size) * dt
    if params is not None and kind != "sweep":
        profile.check_margin(t)
    return t, duty
