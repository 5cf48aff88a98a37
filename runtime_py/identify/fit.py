"""Identifying one leg's drive from a bench log (the actuator issue's section 4).

The bench: ONE leg (Actuonix P16 on one L298N channel, ``modelgen.drive``) alone,
unloaded or pushing a constant known axial load ``F_load`` (N, positive resists
extension, e.g. a hanging mass m: F_load = m g on a vertical leg), driven by a
duty profile (``excitation``) while the board logs ``t, duty, pot_voltage``.

Bench model, state (s, s_dot) (m, m/s), input duty d in [-1, 1] held over each
sample (zero-order hold: ``duty[k]`` acts from ``t[k]`` to ``t[k+1]``, the
potentiometer is read at ``t[k]``)::

    m_r s_ddot = X i(d, s_dot) - friction(s_dot) - k_eta(X i, s_dot) (F_load - F_stop(s, s_dot))
    pot = pot_offset + pot_gain s

with ``modelgen.drive``'s ``motor_current``, ``friction_force``,
``efficiency_factor`` and ``end_stop_force`` on a DriveParams whose identified
fields are CasADi symbols. It is the platform model of ``modelgen.model`` with a
massless platform: the rod is in force balance, so the screw pushes with
F = F_load - F_stop and the end stop's force reaches the motor through the
screw's efficiency like any other load. The load's own mass is left out next
to the reflected inertia m_r (119 kg for the default P16 22:1). Integration:
fixed-step RK4, ``substeps`` per sample (default ``actuators.plant_substeps``,
20: 0.5 ms at 100 Hz), refined 4, 16 or 64 times in a sample that starts
stiff (REFINEMENT: against an end stop or stalled under a load the
efficiency's smoothing makes the leg's damping reach ~6e4 1/s, beyond RK4's
stability at 0.5 ms), one CasADi Function per sample (the sub-steps folds in a
switch), compiled to C when a compiler is there (0.4 s), a ``mapaccum`` over
the log; the fit's model also propagates the sensitivities of the state to
the parameters (forward, exact for the discretized model).

What a duty + potentiometer log can tell (with R = motor_resistance +
bridge_resistance known, and V_s, G = 2 pi N / lead known):

- Per unit of leg mass the dynamics read
  ``s_ddot = a dz(d V_s - X s_dot, V_0) - (c/m_r) s_dot - (F_c/m_r) sgn(s_dot) - k_eta F/m_r``
  with a = X/(R m_r): from s(t) only a, X, V_0, F_c/m_r and c/m_r are
  determined. Scaling R, m_r, F_c and c together leaves the log unchanged, so R
  must be given (an ohmmeter across the motor, plus the bridge's slope): then
  X = K_t G (``torque_constant``), m_r = J_m G^2 (``rotor_inertia``), F_c
  (``coulomb_friction``), c (``viscous_friction``) and V_0 (``bridge_drop``)
  follow. Which excitation shows what: duty steps give a (the time constant
  m_r R / X^2, 24 ms by default) and the speed per duty V_s/X (so X); the start
  of motion and the slow ramps give the dead band, V_0 + R F_c / X; separating
  V_0 from F_c takes the phases where the bridge conducts no current
  (|d V_s - X s_dot| < V_0: the leg coasts on friction alone), which the steps
  *down* in duty magnitude (1 -> 0.5 of the amplitude) produce; c/m_r is seen
  only there as well (elsewhere it adds to the back-EMF damping X^2/(R m_r),
  4961 N s/m by default), so it is the least determined one.
- ``pot_gain`` and ``pot_offset``: the dynamics are unchanged when lengths are
  scaled by k and X by 1/k, a by k, F_c/m_r by k (the smoothing speeds aside),
  so the gain is known only from the end stops, where the stroke
  (legs.max_length - legs.min_length) is known in metres: the slow
  end-stop-to-end-stop sweep of ``excitation`` (kind ``sweep``, the start of
  ``all``), read at rest against each stop (``pot_calibration``). Without a
  sweep both are held and the fitted dynamics are in the units of the file's
  pot gain (a gain 3 % off makes X 3 % off). Samples on the ADC's rails are
  left out (clipped); when the end stops are only seen there (a calibration
  of exactly 0-5 V over the stroke; the default is 0.25-4.75 V), the pot is held.
- ``efficiency_driving``, ``efficiency_backdriven``: only with a known load
  (``F_load`` != 0); unloaded they act only against the end stops, where they
  trade off against the held ``end_stop_stiffness``: held. Under a constant
  load they and the friction are three constant forces in two directions
  (F_c + F/eta_d extending, -F_c + eta_b F retracting): with a load the
  friction (``coulomb_friction``, ``viscous_friction``) is held at the file's
  values, those of an unloaded log's fit, and the efficiencies are fitted.
- Held always (datasheet or measured, or numerical): supply_voltage,
  gear_ratio, screw_lead, motor_resistance, bridge_resistance (R), the end
  stops' stiffness and damping, the smoothing constants, the ADC.
  ``pot_noise_std`` is estimated from the residuals (RMS minus the ADC's
  quantization, q^2/12).

``identify`` calibrates the pot from the sweep, then fits the identifiable
set by output error from the first sample after the sweep (the end stops'
model, whose efficiency and stiffness are held, would bias the dynamics): the
simulated pot voltage against the logged one, ``scipy.optimize.least_squares``
kept in bounds by reflection, log-parameters for the positive values, the
length and speed at the fit's start as nuisance parameters. It reports a 95 %
interval per parameter from the Jacobian at the optimum, 1.96 sqrt(s^2 (J^T J)^-1)
(s^2 = SSR / (n - p); delta method through the log-parameters; widened by the
pot gain's own interval through the length scaling above), the RMS residual
in V and m and the normalized fit 100 (1 - |y - y_sim| / |y - mean y|) %.
Arrays are numpy, SI units; shapes are in each docstring.
"""
from __future__ import annotations

import csv
import dataclasses
import math
import os
import re
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import casadi as cs
import numpy as np

from modelgen import drive as drv
from modelgen.drive import DriveParams

from runtime_py.contracts import adc_volts

#: the numeric DriveParams fields, inputs of the compiled bench functions
FIELDS = tuple(f.name for f in dataclasses.fields(DriveParams)
               if f.type in ("float", float))
#: the fields the fit's model propagates sensitivities for (then the start length)
SENSITIVE = ("torque_constant", "rotor_inertia", "coulomb_friction", "viscous_friction",
             "bridge_drop", "efficiency_driving", "efficiency_backdriven")
#: every parameter identify can fit, in table order, with its unit
FIT_UNITS = {"torque_constant": "N m/A", "rotor_inertia": "kg m^2",
             "coulomb_friction": "N m", "viscous_friction": "N m s/rad", "bridge_drop": "V",
             "efficiency_driving": "", "efficiency_backdriven": "", "pot_gain": "V/m",
             "pot_offset": "V", "s0": "m"}
#: the duty of the end-stop-to-end-stop sweep (slow: 20 mm/s with the default P16 22:1)
SWEEP_DUTY = 0.6
#: seconds at rest (duty 0) at each end stop and between the segments
DWELL = 1.5
#: the identification segments must keep the nominal leg this fraction of the
#: stroke away from each end stop (room for a leg ~20 % off the nominal)
STROKE_MARGIN = 0.15
#: the sweep is recognized when the log spans this fraction of the stroke at the
#: file's pot gain
SWEEP_SPAN = 0.8
#: a log shorter than this is refused
MIN_SAMPLES = 200
EXCITATION_KINDS = ("steps", "ramps", "chirp", "sweep", "all")


class LogError(ValueError):
    """A bench log or an excitation request that cannot be used: one line."""


# ---------------------------------------------------------------- the bench model
def bench_acceleration(d: DriveParams, s, s_dot, duty, f_load, s_min, s_max):
    """s_ddot (m/s^2) of one leg on the bench at length s (m), speed s_dot (m/s),
    duty in [-1, 1], constant axial load f_load (N, positive resists extension);
    CasADi expressions (any field of ``d`` may be a symbol)."""
    f_motor = d.force_constant * drv.motor_current(d, duty, s_dot)
    f_stop = drv.end_stop_force(d, s, s_dot, s_min, s_max)
    f_rod = f_load - f_stop
    # the load's power decides the efficiency; on the bench the rod's force is
    # known (f_rod pushes against the leg: the leg's force on its load is f_rod)
    k_eta = drv.efficiency_factor(d, f_rod, s_dot)
    return (f_motor - drv.friction_force(d, s_dot) - k_eta * f_rod) / d.reflected_inertia


def _symbolic_drive(p: cs.SX, template: DriveParams) -> DriveParams:
    return replace(template, **{name: p[i] for i, name in enumerate(FIELDS)})


def _parameter_vector(d: DriveParams, s_min: float, s_max: float, f_load: float) -> np.ndarray:
    return np.array([float(getattr(d, n)) for n in FIELDS] + [s_min, s_max, f_load])


_CACHE: dict = {}
#: sub-step refinement factors, chosen per sample by the stiffness at its start
REFINEMENT = (1, 4, 16, 64)


def _sample_function(substeps: int, sensitivities: tuple[str, ...] = (),
                     compiled: bool = True) -> cs.Function:
    """One sample: z_next = f(z, duty, dt, p), ``substeps`` RK4 steps of dt/substeps
    (refined where stiff, REFINEMENT).

    z = (s, s_dot) (2,), or with ``sensitivities`` (names of SENSITIVE fields)
    (s, s_dot, vec(S)) (2 + 2 n,), S = d(s, s_dot)/d(those fields..., s0, v0)
    (2, n = len(sensitivities) + 2, column-major); p = the FIELDS of a
    DriveParams, then s_min, s_max (m), F_load (N)."""
    key = (substeps, tuple(sensitivities), compiled)
    if key in _CACHE:
        return _CACHE[key]
    npar = len(FIELDS) + 3
    p = cs.SX.sym("p", npar)
    d = _symbolic_drive(p, DriveParams(model="p16"))
    s_min, s_max, f_load = p[npar - 3], p[npar - 2], p[npar - 1]
    x = cs.SX.sym("x", 2)
    duty, h = cs.SX.sym("duty"), cs.SX.sym("h")

    def f(x):
        return cs.vertcat(x[1], bench_acceleration(d, x[0], x[1], duty, f_load, s_min, s_max))

    k1 = f(x)
    k2 = f(x + h / 2 * k1)
    k3 = f(x + h / 2 * k2)
    k4 = f(x + h * k3)
    x_next = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    if sensitivities:
        n = len(sensitivities) + 2
        sens_idx = [FIELDS.index(name) for name in sensitivities]
        S = cs.SX.sym("S", 2, n)
        b = cs.horzcat(cs.jacobian(x_next, p)[:, sens_idx], cs.SX.zeros(2, 2))
        S_next = cs.mtimes(cs.jacobian(x_next, x), S) + b
        z, z_next = cs.vertcat(x, cs.vec(S)), cs.vertcat(x_next, cs.vec(S_next))
    else:
        z, z_next = x, x_next
    sub = cs.Function("bench_substep", [z, duty, h, p], [z_next])
    # the stiffness at the sample's start: against an end stop, or stalled
    # under a load, the efficiency's smoothing over power_smoothing (1 mW)
    # damps s_dot at up to ~(1/eta_d - eta_b) F^2 / (2 P_s m_r), 5.7e4 1/s at
    # 107 N, where RK4 at 0.5 ms is unstable: the sub-steps are refined there
    acc = bench_acceleration(d, x[0], x[1], duty, f_load, s_min, s_max)
    jx = cs.jacobian(acc, x)
    lam = cs.fabs(jx[1]) + cs.sqrt(cs.fabs(jx[0]))
    hn = h / substeps
    gap = cs.fmin(x[0] - s_min, s_max - x[0]) - cs.fabs(x[1]) * h
    level = cs.if_else(lam * hn < 1.5, 0, cs.if_else(lam * hn < 6, 1, cs.if_else(
        lam * hn < 24, 2, 3)))
    level = cs.fmax(level, cs.if_else(gap < 1e-3, 1, 0))
    choose = cs.Function("bench_refinement", [x, duty, h, p], [level])
    zm = cs.MX.sym("z", z.numel())
    um, dtm, pm = cs.MX.sym("duty"), cs.MX.sym("dt"), cs.MX.sym("p", npar)
    branches = []
    for m in REFINEMENT:
        n = substeps * m
        body = sub.fold(n)(zm, um, dtm / n, pm) if n > 1 else sub(zm, um, dtm, pm)
        branches.append(cs.Function(f"bench_sample_{m}", [zm, um, dtm, pm], [body]))
    switch = cs.Function.conditional("bench_switch", branches[:-1], branches[-1])
    out = switch(choose(zm[:2], um, dtm, pm), zm, um, dtm, pm)
    fn = None
    if compiled:
        try:
            from modelgen.cc import compiler
            fn = cs.Function("bench_sample", [zm, um, dtm, pm], [out],
                             {"jit": True, "compiler": "shell",
                              "jit_options": {"compiler": compiler(), "flags": ["-O2"],
                                              "verbose": False}})
        except Exception:           # no C compiler: CasADi's virtual machine (7x slower)
            fn = None
    if fn is None:
        fn = cs.Function("bench_sample", [zm, um, dtm, pm], [out])
    _CACHE[key] = fn
    return fn


def simulate_bench(d: DriveParams, s_min: float, s_max: float, t: np.ndarray,
                   duty: np.ndarray, s0: float, f_load: float = 0.0, substeps: int | None = None,
                   sensitivities: bool | tuple[str, ...] = False, v0: float = 0.0) -> dict:
    """The leg on the bench along a log, starting at s0 (m) and speed v0 (m/s).

    t (N,) s, strictly increasing; duty (N,) in [-1, 1] (duty[k] held over
    [t[k], t[k+1]), the last one unused). Returns ``s``, ``s_dot`` (N,) at t
    (m, m/s) and, with ``sensitivities`` (True: every SENSITIVE field, or a tuple
    of their names), ``S`` (N, 2, len(those) + 2): the derivatives of (s, s_dot)
    with respect to those fields (their SI units), then s0 and v0."""
    substeps = substeps or d.plant_substeps
    t, duty = np.asarray(t, float), np.asarray(duty, float)
    if sensitivities is True:
        sensitivities = SENSITIVE
    sensitivities = tuple(sensitivities or ())
    fn = _sample_function(substeps, sensitivities)
    n = len(sensitivities) + 2
    z0 = np.zeros(2 + (2 * n if sensitivities else 0))
    z0[0], z0[1] = s0, v0
    if sensitivities:
        z0[2 + 2 * (n - 2)] = 1.0          # ds/ds0 = 1 at the start
        z0[2 + 2 * (n - 1) + 1] = 1.0      # ds_dot/dv0 = 1
    p = _parameter_vector(d, s_min, s_max, f_load)
    steps = t.size - 1
    z = np.asarray(fn.mapaccum(steps)(z0, duty[None, :steps], np.diff(t)[None, :], p))
    z = np.hstack([z0[:, None], z])
    out = {"s": z[0], "s_dot": z[1]}
    if sensitivities:
        out["S"] = z[2:].T.reshape(t.size, n, 2).transpose(0, 2, 1)
    return out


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


# ---------------------------------------------------------------- excitation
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
    kinds = ["steps", "ramps", "chirp"] if kind == "all" else [kind]
    rest = np.zeros(int(round(DWELL / dt)))
    pieces, ident, s_parts = [], [], []
    if params is not None:
        d, s_min, s_max = replace(params.drive, model="p16"), params.min_length, params.max_length
        stroke, mid = s_max - s_min, 0.5 * (s_min + s_max)
        state = {"s": mid if leg_start is None else leg_start, "v": 0.0, "duty": None}

    def run(samples):
        """The nominal leg's lengths at the samples' times, continuing from the
        profile so far, and its state after them (nothing is added)."""
        first = state["duty"] is None
        ext = samples if first else np.concatenate([[state["duty"]], samples])
        sim = simulate_bench(d, s_min, s_max, np.arange(ext.size) * dt, ext, state["s"],
                             f_load, v0=state["v"])
        return (sim["s"] if first else sim["s"][1:]), sim["s"][-1], sim["s_dot"][-1]

    def add(samples, identifying=False):
        pieces.append(samples)
        ident.append(np.full(samples.size, identifying))
        if params is not None:
            s, state["s"], state["v"] = run(samples)
            state["duty"] = samples[-1]
            s_parts.append(s)

    def back_to_mid():
        """duty +-SWEEP_DUTY until the nominal leg is at mid-stroke, then rest."""
        s_end = state["s"]
        if abs(s_end - mid) <= 0.002:
            return
        probe = _hold([-math.copysign(SWEEP_DUTY, s_end - mid)], 2 * stroke / v_slow, dt)
        s = run(probe)[0]
        crossed = np.nonzero(np.sign(s - mid) != np.sign(s_end - mid))[0]
        add(probe[:int(crossed[0]) + 1 if crossed.size else probe.size])
        add(rest)

    add(rest)
    if kind in ("sweep", "all"):
        # the slower direction's steady speed on the nominal leg (the load slows one)
        probe = run(np.concatenate([_hold([SWEEP_DUTY], 2.0, dt), rest,
                                    _hold([-SWEEP_DUTY], 2.0, dt)]))[0]
        k1, k2 = int(round(2.0 / dt)) - 1, probe.size - 1
        v_slow = min(abs(probe[k1] - probe[k1 - 10]), abs(probe[k2] - probe[k2 - 10])) / (10 * dt)
        full = 1.3 * stroke / v_slow + 0.5         # from anywhere, for a leg 30 % slower
        for level, hold in ((-SWEEP_DUTY, full), (0.0, DWELL), (SWEEP_DUTY, full), (0.0, DWELL)):
            add(_hold([level], hold, dt))
        back_to_mid()
    elif params is not None:
        v_slow = drv.no_load_speed(d, SWEEP_DUTY)
    for k in kinds if kind != "sweep" else []:
        add(np.concatenate([_segment(k, amplitude, duration, dt), rest]), identifying=True)
        if params is not None:              # back to mid-stroke on the nominal leg
            back_to_mid()
    duty = np.concatenate(pieces)
    t = np.arange(duty.size) * dt
    if params is not None and kind != "sweep":
        mask = np.concatenate(ident)
        s = np.concatenate(s_parts)
        lo, hi = s_min + STROKE_MARGIN * stroke, s_max - STROKE_MARGIN * stroke
        bad = mask & ((s < lo) | (s > hi))
        if bad.any():
            k = int(np.argmax(bad))
            raise LogError(
                f"the excitation would take the nominal leg to {s[k]:.4f} m at t = {t[k]:.2f} s, "
                f"closer than {STROKE_MARGIN:.0%} of the stroke to an end stop "
                f"(identification segments must stay in [{lo:.3f}, {hi:.3f}] m): "
                "lower the amplitude or the duration")
    return t, duty



# ---------------------------------------------------------------- the pot's calibration
#: readings within this fraction of the log's span of its extremes count as "at an end stop"
STOP_BAND = 0.03
#: seconds of rest (duty 0) against each end stop the calibration needs
MIN_REST = 0.5


@dataclass
class PotCalibration:
    """The potentiometer from the sweep: V at rest against each end stop (the
    median of the second half of the longest rest there, ``n_*`` samples), the
    gain and offset they give over the known stroke, their 95 % half-widths
    (the plateaus' noise, plus the worst case of what friction holds of the
    stop's spring at rest), and ``fit_start``: the first sample after the
    last one at an end stop, where the dynamics' fit begins."""
    gain: float
    offset: float
    gain_ci: float
    offset_ci: float
    v_retracted: float
    v_extended: float
    n_retracted: int
    n_extended: int
    fit_start: int


def _longest_run(mask: np.ndarray) -> tuple[int, int]:
    """(start, stop) of the longest run of True in mask (N,), (0, 0) if none."""
    best, start = (0, 0), None
    for k, v in enumerate(np.append(mask, False)):
        if v and start is None:
            start = k
        elif not v and start is not None:
            if k - start > best[1] - best[0]:
                best = (start, k)
            start = None
    return best


def pot_calibration(t, duty, y, d: DriveParams, s_min: float, s_max: float,
                    f_load: float = 0.0):
    """The pot's gain (V/m) and offset (V) from an end-stop-to-end-stop sweep in
    the log: ``(PotCalibration, "")``, or ``(None, why not)``.

    t, duty, y (N,): the log. A sweep is there when the readings off the ADC's
    rails span >= 80 % of the stroke at the file's pot gain and the leg rests
    (duty 0) for >= 0.5 s within 3 % of that span of both extremes, off the
    rails. At rest the end stop's spring has relaxed (the push's ~1 mm is gone;
    what is left is the friction's hold, ~0.1 mm by default), so these readings
    are the pot at legs.min_length and legs.max_length. The sign of the gain is
    the file's. ``f_load`` (N) widens the intervals: a load presses the leg
    into one stop and pulls it off the other."""
    off = ~_rails(y, d)
    stroke = s_max - s_min
    nominal_span = abs(d.pot_gain) * stroke
    span = float(np.ptp(y[off])) if off.any() else 0.0
    if span < SWEEP_SPAN * nominal_span:
        return None, (f"no end-stop sweep in the log: it spans {span:.3f} V, less than "
                      f"{SWEEP_SPAN:.0%} of the stroke at the file's pot gain ({nominal_span:.3f} V)")
    lo, hi = float(y[off].min()), float(y[off].max())
    band = STOP_BAND * span
    dt = float(np.median(np.diff(t)))
    levels = []
    for label, near in (("low", y <= lo + band), ("high", y >= hi - band)):
        a, b = _longest_run(near & off & (duty == 0))
        if (b - a) * dt < MIN_REST:
            return None, (f"the leg does not rest (duty 0) for {MIN_REST:g} s against the {label}-"
                          "voltage end stop off the ADC's rails (the default calibration puts the "
                          "end stops on the rails: 0 and 5 V)")
        vals = y[(a + b) // 2:b]
        levels.append((float(np.median(vals)), float(np.std(vals)) / math.sqrt(vals.size),
                       vals.size))
    (v_lo, e_lo, n_lo), (v_hi, e_hi, n_hi) = levels
    sign = 1.0 if d.pot_gain > 0 else -1.0
    gain = sign * (v_hi - v_lo) / stroke
    (v_r, e_r, n_r), (v_e, e_e, n_e) = ((levels[0], levels[1]) if sign > 0
                                         else (levels[1], levels[0]))
    gain_sd = math.hypot(e_lo, e_hi) / stroke
    offset = v_r - gain * s_min
    offset_sd = math.hypot(e_r, s_min * gain_sd)
    # where the leg rests against a stop: the rod's balance F_stop = F_load - F
    # with k_eta |F| <= F_c held by friction (k_eta at zero power, (1/eta_d +
    # eta_b) / 2): |delta| <= (F_c / k_eta + |F_load|) / k_stop, 0.1 mm unloaded
    # by default; added to the intervals as a worst case
    k_rest = 0.5 / d.efficiency_driving + 0.5 * d.efficiency_backdriven
    delta = (d.coulomb_leg / max(k_rest, 1e-3) + abs(f_load)) / d.end_stop_stiffness
    gain_sys = 2 * delta * abs(gain) / stroke
    offset_sys = abs(gain) * delta + s_min * gain_sys
    at_stop = off & ((y <= lo + band) | (y >= hi - band))
    fit_start = int(np.nonzero(at_stop)[0][-1]) + 1
    return PotCalibration(gain, offset, 1.96 * gain_sd + gain_sys, 1.96 * offset_sd + offset_sys,
                          v_r, v_e, n_r, n_e, fit_start), ""


# ---------------------------------------------------------------- the fit
@dataclass(frozen=True)
class _Spec:
    """One fitted parameter: value = ref exp(theta) (log) or ref + scale theta."""
    name: str
    log: bool
    ref: float
    scale: float
    lo: float
    hi: float

    def value(self, theta: float) -> float:
        return self.ref * math.exp(theta) if self.log else self.ref + self.scale * theta

    def slope(self, theta: float) -> float:
        """d value / d theta."""
        return self.value(theta) if self.log else self.scale

    def theta(self, value: float) -> float:
        return math.log(value / self.ref) if self.log else (value - self.ref) / self.scale


def _specs(names, d0: DriveParams, s_min: float, s_max: float) -> list[_Spec]:
    """Normalized parameters: theta = 0 at the file's value, 1 a large change."""
    default = DriveParams()
    stroke = s_max - s_min
    damping = d0.torque_constant ** 2 / (d0.motor_resistance + d0.bridge_resistance)

    def pos(name):
        v = getattr(d0, name)
        return v if v > 0 else getattr(default, name)

    def log(name, lo, hi):
        return _Spec(name, True, pos(name), 1.0, math.log(lo), math.log(hi))

    eta_d, eta_b = d0.efficiency_driving, d0.efficiency_backdriven
    table = {
        "torque_constant": lambda: log("torque_constant", 0.2, 5),
        "rotor_inertia": lambda: log("rotor_inertia", 0.1, 10),
        "coulomb_friction": lambda: log("coulomb_friction", 0.02, 50),
        "bridge_drop": lambda: log("bridge_drop", 0.02, 10),
        # linear (it may be 0), in units of 10 % of the back-EMF damping K_t^2 / R
        "viscous_friction": lambda: _Spec("viscous_friction", False, d0.viscous_friction,
                                          0.1 * damping,
                                          -d0.viscous_friction / (0.1 * damping), 100.0),
        "efficiency_driving": lambda: _Spec("efficiency_driving", True, eta_d, 1.0,
                                            math.log(0.02 / eta_d), math.log(1.0 / eta_d)),
        "efficiency_backdriven": lambda: _Spec("efficiency_backdriven", False, eta_b, 0.1,
                                               (-0.95 - eta_b) / 0.1, (1.0 - eta_b) / 0.1),
        "s0": lambda: _Spec("s0", False, 0.5 * (s_min + s_max), 0.5 * stroke, -1.1, 1.1),
        "v0": lambda: _Spec("v0", False, 0.0, drv.no_load_speed(d0), -3.0, 3.0),
    }
    return [table[n]() for n in names]


@dataclass
class Estimate:
    """One row of the fit table: value in SI units (``unit``), ``ci`` the 95 %
    half-width (NaN unless determined from the log), ``nominal`` the parameter
    file's value, ``status``: ``fitted`` (output error), ``sweep`` (the pot's
    end-stop calibration), ``residuals`` (pot noise), ``held`` (the file's)."""
    name: str
    value: float
    ci: float
    nominal: float
    unit: str
    status: str


@dataclass
class IdentResult:
    """What ``identify`` found. ``drive``: the file's DriveParams with the
    identified values. Arrays (N,) over the log: ``measured`` and ``simulated``
    pot voltages (V; simulated NaN before ``fit_start``), ``s`` the simulated
    length (m), ``used`` the samples fitted (from fit_start on, off the ADC's
    rails). ``rms_v`` (V) and ``rms_m`` (m) the RMS residual, ``fit_percent``
    100 (1 - |y - y_sim| / |y - mean y|) over the used samples."""
    drive: DriveParams
    estimates: list[Estimate]
    t: np.ndarray
    duty: np.ndarray
    measured: np.ndarray
    simulated: np.ndarray
    s: np.ndarray
    used: np.ndarray
    rms_v: float
    rms_m: float
    fit_percent: float
    leg: int
    f_load: float
    fit_start: int
    calibration: PotCalibration | None
    notes: list[str] = field(default_factory=list)
    nfev: int = 0
    wall_s: float = 0.0
    converged: bool = True

    def estimate(self, name: str) -> Estimate:
        return next(e for e in self.estimates if e.name == name)

    @property
    def fitted(self) -> tuple[str, ...]:
        """The [actuators] fields determined from the log (fit or sweep)."""
        return tuple(e.name for e in self.estimates
                     if e.status in ("fitted", "sweep", "residuals") and e.name in FIT_UNITS)

    @property
    def held(self) -> tuple[str, ...]:
        """The [actuators] fields left at the parameter file's values."""
        return tuple(e.name for e in self.estimates if e.status == "held")


def _rails(volts: np.ndarray, d: DriveParams) -> np.ndarray:
    """(N,) bool: readings at (or beyond) the ADC's lowest or highest code."""
    q = d.adc_quantum
    return (volts <= d.adc_min + 0.5 * q) | (volts >= d.adc_min + (2 ** d.adc_bits - 1.5) * q)


class _Problem:
    """Residuals (V, on the used samples) and their Jacobian in theta, one
    simulation per theta (cached for the Jacobian's call)."""

    def __init__(self, specs, d0, s_min, s_max, t, duty, y, used, f_load, substeps):
        self.specs, self.d0, self.s_min, self.s_max = specs, d0, s_min, s_max
        self.t, self.duty, self.y, self.used, self.f_load = t, duty, y, used, f_load
        self.substeps = substeps
        self.sens = tuple(sp.name for sp in specs if sp.name in SENSITIVE)
        self._key, self._val = None, None
        self.nfev = 0

    def drive(self, theta) -> tuple[DriveParams, float, float]:
        v = {sp.name: sp.value(th) for sp, th in zip(self.specs, theta)}
        s0, v0 = v.pop("s0"), v.pop("v0")
        return replace(self.d0, **v), s0, v0

    def evaluate(self, theta):
        key = np.asarray(theta, float).tobytes()
        if key == self._key:
            return self._val
        d, s0, v0 = self.drive(theta)
        sim = simulate_bench(d, self.s_min, self.s_max, self.t, self.duty, s0, self.f_load,
                             substeps=self.substeps, sensitivities=self.sens, v0=v0)
        self.nfev += 1
        s, S = sim["s"], sim["S"][:, 0, :]
        y = d.pot_offset + d.pot_gain * s
        cols = []
        for sp, th in zip(self.specs, theta):
            j = len(self.sens) + ("s0", "v0").index(sp.name) if sp.name in ("s0", "v0") \
                else self.sens.index(sp.name)
            cols.append(d.pot_gain * S[:, j] * sp.slope(th))
        self._key, self._val = key, (y, s, np.column_stack(cols))
        return self._val

    def residuals(self, theta):
        return (self.evaluate(theta)[0] - self.y)[self.used]

    def jacobian(self, theta):
        return self.evaluate(theta)[2][self.used]


def _reflect(theta, lo, hi):
    """theta folded into [lo, hi] by reflection at the bounds, and d(folded)/d(theta) (+-1)."""
    w = hi - lo
    u = np.mod(theta - lo, 2 * w)
    back = u > w
    return lo + np.where(back, 2 * w - u, u), np.where(back, -1.0, 1.0)


def _least_squares(problem: _Problem, theta0: np.ndarray):
    """The bounded fit, theta in [lo, hi] of each _Spec. trf's own bounded steps
    (Coleman-Li scaling) creep along the valley of the correlated parameters
    (X with c, V_0 with F_c: 45 simulations where 8 do), so the box is kept by
    reflection instead: an unbounded trf solve of the model at theta folded
    into the box (MINUIT's device, without its sine's flat ends)."""
    from scipy.optimize import least_squares

    lo = np.array([sp.lo for sp in problem.specs])
    hi = np.array([sp.hi for sp in problem.specs])

    def res(theta):
        return problem.residuals(_reflect(theta, lo, hi)[0])

    def jac(theta):
        folded, sign = _reflect(theta, lo, hi)
        return problem.jacobian(folded) * sign

    sol = least_squares(res, _reflect(theta0, lo, hi)[0], jac=jac, method="trf", x_scale=1.0,
                        ftol=1e-10, xtol=1e-10, gtol=1e-10, max_nfev=100)
    sol.x = _reflect(sol.x, lo, hi)[0]
    return sol


#: fitted from every log; with a known load also LOAD_FIT; the pot from a sweep
BASE_FIT = ("torque_constant", "rotor_inertia", "coulomb_friction", "viscous_friction",
            "bridge_drop")
LOAD_FIT = ("efficiency_driving", "efficiency_backdriven")
#: held with a load: under a constant load the efficiencies and the friction are
#: three constant forces in two directions (F_c + F/eta_d extending, -F_c +
#: eta_b F retracting), so the friction comes from an unloaded log first
LOAD_HELD = ("coulomb_friction", "viscous_friction")
POT_FIT = ("pot_gain", "pot_offset")
#: every [actuators] field identify can determine, in table order, with its unit
FIT_UNITS = {"torque_constant": "N m/A", "rotor_inertia": "kg m^2",
             "coulomb_friction": "N m", "viscous_friction": "N m s/rad", "bridge_drop": "V",
             "efficiency_driving": "", "efficiency_backdriven": "", "pot_gain": "V/m",
             "pot_offset": "V", "pot_noise_std": "V"}
#: how each fitted value scales with the length scale (1/k^power): the pot gain's
#: relative uncertainty times power adds to its interval
SCALE_POWER = {"torque_constant": 1, "rotor_inertia": 2, "coulomb_friction": 1,
               "viscous_friction": 2, "efficiency_driving": 1, "efficiency_backdriven": 1,
               "s0": 1}
#: always the parameter file's (given: measured or from the datasheet), shown in the table
GIVEN = {"motor_resistance": "ohm", "bridge_resistance": "ohm", "supply_voltage": "V",
         "gear_ratio": "", "screw_lead": "m", "end_stop_stiffness": "N/m"}


def identify(t, duty, pot_volts, params, leg: int = 1, f_load: float = 0.0,
             substeps: int | None = None) -> IdentResult:
    """Fit the leg drive of ``params`` (modelgen Params) to a bench log.

    t (N,) s strictly increasing, duty (N,) in [-1, 1] (held from t[k] to
    t[k+1]), pot_volts (N,) V as the board read them; f_load (N) the constant
    axial load (positive resists extension); ``leg`` (1-6) only labels the result.

    1. The pot: calibrated from the end-stop sweep when the log holds one
       (``pot_calibration``), else held at the file's values.
    2. The dynamics, from the first sample after the sweep (the whole log
       without one): output error on the pot voltage (samples on the ADC's rails
       left out), fitting BASE_FIT, plus LOAD_FIT with a load, and the start's
       length and speed (nuisance); ``substeps`` RK4 sub-steps per sample
       (default the file's plant_substeps).
    3. pot_noise_std from the residuals. Every other field is the file's
       (``IdentResult.held``; ``notes`` say why)."""
    wall = time.perf_counter()
    t, duty, y = (np.asarray(a, float).ravel() for a in (t, duty, pot_volts))
    if not math.isfinite(f_load):
        raise LogError(f"load {f_load:g}: must be a finite force (N)")
    check_log(t, duty, y)
    d0 = params.drive if params.drive.model == "p16" else replace(params.drive, model="p16")
    s_min, s_max = params.min_length, params.max_length
    notes = []
    cal, why = pot_calibration(t, duty, y, d0, s_min, s_max, f_load)
    if cal is not None:
        d0 = replace(d0, pot_gain=cal.gain, pot_offset=cal.offset)
        k0 = cal.fit_start
    else:
        notes.append(f"pot_gain, pot_offset held: {why}; the fitted dynamics are then in the "
                     "units of the file's pot gain (a gain 3 % off makes X about 3 % off)")
        k0 = 0
    if f_load == 0:
        notes.append("efficiency_driving, efficiency_backdriven held: unloaded, they act only "
                     "against the end stops (trading off with end_stop_stiffness); log with a "
                     "known load (--load) to fit them")
    notes.append("held, given: R = motor_resistance + bridge_resistance (R scales with m_r, "
                 "F_c and c: no log tells it), supply_voltage, gear_ratio, screw_lead, the "
                 "end stops, the smoothing constants, the ADC")
    used = ~_rails(y, d0)
    used[:k0] = False
    if used.sum() < MIN_SAMPLES:
        raise LogError(f"only {int(used.sum())} samples to fit after the sweep and off the ADC's "
                       f"rails; the fit needs at least {MIN_SAMPLES}")
    if (~_rails(y, d0)[k0:]).sum() < t.size - k0:
        notes.append(f"{int(_rails(y, d0)[k0:].sum())} samples on the ADC's rails left out")
    moved = float(np.ptp(y[k0:][used[k0:]]))
    if moved < 20 * max(d0.pot_noise_std, d0.adc_quantum):
        raise LogError(f"the leg hardly moves in the part of the log to fit (its pot spans "
                       f"{moved * 1e3:.1f} mV): nothing to identify (play an `excite` profile)")
    substeps = substeps or d0.plant_substeps
    base = BASE_FIT if f_load == 0 else tuple(n for n in BASE_FIT if n not in LOAD_HELD)
    names = base + (LOAD_FIT if f_load != 0 else ()) + ("s0", "v0")
    if f_load != 0:
        notes.append("coulomb_friction, viscous_friction held: under a constant load they "
                     "trade off with the efficiencies; fit an unloaded log first and put its "
                     "values in the parameter file")
    specs = _specs(names, d0, s_min, s_max)
    w = slice(k0, None)
    prob = _Problem(specs, d0, s_min, s_max, t[w], duty[w], y[w], used[w], f_load, substeps)
    theta0 = np.zeros(len(specs))
    s_start = (y[k0] - d0.pot_offset) / d0.pot_gain
    theta0[-2] = specs[-2].theta(min(max(s_start, s_min), s_max))
    if "viscous_friction" in names and d0.viscous_friction == 0:
        theta0[names.index("viscous_friction")] = 0.5      # off its bound (0): 5 % of X^2/R
    try:
        sol = _least_squares(prob, theta0)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise LogError(f"the fit failed: {exc}") from None
    converged = sol.status > 0
    if not converged:
        notes.append(f"the fit did not converge: {sol.message}")
    theta = sol.x
    y_fit, s_fit, jac = prob.evaluate(theta)
    r = (y_fit - y[w])[used[w]]
    jac = jac[used[w]]
    n, npar = r.size, theta.size
    s2 = float(r @ r) / max(n - npar, 1)
    try:
        sd = np.sqrt(np.maximum(np.diag(s2 * np.linalg.inv(jac.T @ jac)), 0.0))
    except np.linalg.LinAlgError:
        sd = np.full(npar, np.inf)
        notes.append("the Jacobian is singular at the optimum: no confidence intervals")
    drive, _, _ = prob.drive(theta)
    rms_v = float(np.sqrt(np.mean(r ** 2)))
    noise = math.sqrt(max(rms_v ** 2 - drive.adc_quantum ** 2 / 12, 0.0))
    drive = replace(drive, pot_noise_std=noise, model=params.drive.model)
    nominal = params.drive
    estimates = []
    # the pot's gain sets the length scale: lengths k times those the sweep says
    # leave the log unchanged with X, F_c, 1/eta times 1/k and m_r, c times 1/k^2,
    # so the gain's relative uncertainty adds to theirs (in quadrature)
    gain_rel = cal.gain_ci / abs(cal.gain) if cal else 0.0
    for sp, th, sdev in zip(specs, theta, sd):
        ci = 1.96 * sdev * abs(sp.slope(th))
        ci = math.hypot(ci, SCALE_POWER.get(sp.name, 0) * gain_rel * abs(sp.value(th)))
        estimates.append(Estimate(sp.name, sp.value(th), ci,
                                  getattr(nominal, sp.name, math.nan),
                                  FIT_UNITS.get(sp.name, "m" if sp.name == "s0" else "m/s"),
                                  "fitted"))
    for name in LOAD_FIT if f_load == 0 else LOAD_HELD:
        estimates.append(Estimate(name, getattr(nominal, name), math.nan, getattr(nominal, name),
                                  FIT_UNITS[name], "held"))
    for name, ci in (("pot_gain", cal.gain_ci if cal else math.nan),
                     ("pot_offset", cal.offset_ci if cal else math.nan)):
        estimates.append(Estimate(name, getattr(drive, name), ci, getattr(nominal, name),
                                  FIT_UNITS[name], "sweep" if cal else "held"))
    estimates.append(Estimate("pot_noise_std", noise, math.nan, nominal.pot_noise_std, "V",
                              "residuals"))
    for name, unit in GIVEN.items():
        estimates.append(Estimate(name, getattr(nominal, name), math.nan, getattr(nominal, name),
                                  unit, "held"))
    order = list(FIT_UNITS) + ["s0", "v0"] + list(GIVEN)
    estimates.sort(key=lambda e: order.index(e.name))
    y_sim = np.full(t.size, np.nan)
    s_sim = np.full(t.size, np.nan)
    y_sim[w], s_sim[w] = y_fit, s_fit
    yu = y[used]
    denom = float(np.linalg.norm(yu - yu.mean()))
    return IdentResult(
        drive=drive, estimates=estimates, t=t, duty=duty, measured=y, simulated=y_sim,
        s=s_sim, used=used, rms_v=rms_v, rms_m=rms_v / abs(drive.pot_gain),
        fit_percent=100.0 * (1 - float(np.linalg.norm(r)) / denom) if denom > 0 else math.nan,
        leg=leg, f_load=f_load, fit_start=k0, calibration=cal, notes=notes, nfev=prob.nfev,
        wall_s=time.perf_counter() - wall, converged=converged)


def check_log(t: np.ndarray, duty: np.ndarray, y: np.ndarray, rows=None) -> None:
    """Refuse a log the fit cannot use (LogError naming the row: ``rows`` (N,)
    the file's line numbers, default the sample index + 1)."""
    rows = np.arange(1, t.size + 1) if rows is None else rows
    if not (t.size == duty.size == y.size):
        raise LogError("t, duty and pot_voltage must have the same length")
    if t.size < MIN_SAMPLES:
        raise LogError(f"the log has {t.size} samples; the fit needs at least {MIN_SAMPLES}")
    for name, a in (("t", t), ("duty", duty), ("pot_voltage", y)):
        bad = ~np.isfinite(a)
        if bad.any():
            k = int(np.argmax(bad))
            raise LogError(f"row {rows[k]}: {name} is not a finite number")
    dt = np.diff(t)
    if (dt <= 0).any():
        k = int(np.argmax(dt <= 0)) + 1
        raise LogError(f"row {rows[k]}: time does not increase (t = {t[k]:g} s after "
                       f"{t[k - 1]:g} s)")
    med = float(np.median(dt))
    if (dt > 5 * med).any():
        k = int(np.argmax(dt > 5 * med)) + 1
        raise LogError(f"row {rows[k]}: a gap of {dt[k - 1]:g} s in the log (sample time "
                       f"{med:g} s)")
    if (np.abs(duty) > 1 + 1e-9).any():
        k = int(np.argmax(np.abs(duty) > 1 + 1e-9))
        raise LogError(f"row {rows[k]}: duty {duty[k]:g} is outside [-1, 1]")


# ---------------------------------------------------------------- files
LOG_COLUMNS = ("t", "duty", "pot_voltage")


def read_log(path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A bench log: CSV with a header row naming at least ``t`` (s), ``duty``
    ([-1, 1]) and ``pot_voltage`` (V), in any order, other columns ignored;
    ``#`` lines (a provenance line) and blank lines skipped. Returns t, duty,
    pot_voltage and the rows' line numbers, (N,) each; LogError names the row
    of a bad cell, a missing column, a short log, time that does not increase.
    OSError for a file that cannot be opened."""
    path = Path(path)
    if path.is_dir():
        raise LogError(f"{path}: is a folder, not a log")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise LogError(f"{path.name}: not a text file") from None
    header, rows, lines = None, [], []
    for lineno, row in enumerate(csv.reader(text.splitlines()), start=1):
        if not row or all(not c.strip() for c in row) or row[0].lstrip().startswith("#"):
            continue
        if header is None:
            header = [c.strip() for c in row]
            missing = [c for c in LOG_COLUMNS if c not in header]
            if missing:
                raise LogError(f"{path.name}: row {lineno}: no column {', '.join(map(repr, missing))} "
                               f"in the header (it has {', '.join(header)}; a log needs "
                               f"{', '.join(LOG_COLUMNS)})")
            idx = [header.index(c) for c in LOG_COLUMNS]
            continue
        if len(row) < len(header):
            raise LogError(f"{path.name}: row {lineno}: {len(row)} cells, the header has "
                           f"{len(header)}")
        values = []
        for name, i in zip(LOG_COLUMNS, idx):
            try:
                values.append(float(row[i]))
            except ValueError:
                raise LogError(f"{path.name}: row {lineno}: {name} is not a number: "
                               f"{row[i].strip()!r}") from None
        rows.append(values)
        lines.append(lineno)
    if header is None:
        raise LogError(f"{path.name}: empty (a log has a header row {','.join(LOG_COLUMNS)} "
                       "and one row per sample)")
    data = np.array(rows, float).reshape(-1, 3)
    t, duty, y = data.T
    try:
        check_log(t, duty, y, rows=np.array(lines))
    except LogError as exc:
        raise LogError(f"{path.name}: {exc}") from None
    return t, duty, y, np.array(lines)


def atomic_write(path: Path, write, error=None) -> Path:
    """write(tmp_path) then rename onto path: an existing file is replaced whole
    or left as it was, never half-written. A folder for path raises ``error``
    (LogError by default) with one line."""
    path = Path(path)
    if path.is_dir():
        raise (error or LogError)(f"{path}: is a folder (give a file name)")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def write_excitation(path, t: np.ndarray, duty: np.ndarray, provenance: dict) -> Path:
    """The duty profile as CSV: a provenance comment line, ``t,duty``, one row per
    sample (``%.17g``)."""
    from runtime_py.report.output import format_provenance

    def write(tmp):
        np.savetxt(tmp, np.column_stack([t, duty]), fmt="%.17g", delimiter=",",
                   header=format_provenance(provenance) + "\nt,duty", comments="")
    return atomic_write(path, write)


def write_log(path, t: np.ndarray, duty: np.ndarray, pot_volts: np.ndarray,
              provenance: dict | None = None) -> Path:
    """A bench log (``t,duty,pot_voltage``) as ``read_log`` reads it."""
    from runtime_py.report.output import format_provenance

    head = (format_provenance(provenance) + "\n" if provenance else "") + ",".join(LOG_COLUMNS)

    def write(tmp):
        np.savetxt(tmp, np.column_stack([t, duty, pot_volts]), fmt="%.17g", delimiter=",",
                   header=head, comments="")
    return atomic_write(path, write)


def _toml_value(v) -> str:
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    return repr(float(v))


#: the first words of a fragment's comment header
FRAGMENT_MARK = "# [actuators] identified by `runtime_py identify`"


def fragment_text(result: IdentResult, params, source: str = "", source_sha256: str = "") -> str:
    """The ``[actuators]`` section of the identified drive, as TOML: a comment
    header (the log, the leg, the load, the fit's quality, what was fitted with
    its 95 % interval and what was held), then every [actuators] key. Fitted
    values are rounded to 6 significant digits, held ones are the file's."""
    est = {e.name: e for e in result.estimates}
    used = int(result.used.sum())
    dt = float(np.median(np.diff(result.t)))
    lines = [f"{FRAGMENT_MARK} from {source or 'a log'}"
             + (f" (sha256 {source_sha256[:12]})" if source_sha256 else "")
             + f", leg {result.leg}, load {result.f_load:g} N",
             f"# fit: {used} samples ({dt:g} s) from t = {result.t[result.fit_start]:.2f} s, RMS "
             f"residual {result.rms_v * 1e3:.3f} mV = {result.rms_m * 1e6:.1f} um, fit "
             f"{result.fit_percent:.2f} %" + ("" if result.converged else " (NOT CONVERGED)"),
             "# determined from the log (95 % interval):"]
    for e in result.estimates:
        if e.status in ("fitted", "sweep") and e.name in FIT_UNITS:
            lines.append(f"#   {e.name} = {e.value:.6g} +- {e.ci:.2g} {e.unit}".rstrip()
                         + (" (end-stop sweep)" if e.status == "sweep" else ""))
    lines.append(f"#   pot_noise_std = {est['pot_noise_std'].value:.3g} V (from the residuals)")
    lines.append(f"# held at the values of {params.source_name}: "
                 + ", ".join(n for n in result.held))
    lines.append("#   (and every other key below; R = motor_resistance + bridge_resistance is "
                 "not identifiable from a log: measure it)")
    lines.append("# paste this over the [actuators] section of the parameter file (or add it), "
                 "then run `python -m modelgen generate --params FILE`")
    lines.append("[actuators]")
    for f in dataclasses.fields(DriveParams):
        name = f.name
        if name == "model":
            lines.append('model = "p16"                      # the drive these values are for')
            continue
        value = getattr(result.drive, name)
        e = est.get(name)
        if e is not None and e.status in ("fitted", "sweep", "residuals"):
            value = float(f"{value:.6g}")
            note = {"fitted": "fitted", "sweep": "end-stop sweep",
                    "residuals": "from the residuals"}[e.status]
        else:
            value = getattr(params.drive, name)
            note = "held"
        lines.append(f"{name} = {_toml_value(value)}".ljust(40) + f"# {note}")
    return "\n".join(lines) + "\n"


def write_fragment(path, text: str) -> Path:
    """Write the TOML fragment atomically (a temporary file, then a rename)."""
    return atomic_write(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))


def merge_fragment(params_text: str, fragment: str) -> str:
    """A parameter file's text with its ``[actuators]`` section (if any, up to
    the next table) replaced by the fragment's, or the fragment appended."""
    out, skipping = [], False
    for line in params_text.splitlines():
        header = re.match(r"\s*\[([^\]]+)\]", line)
        if header:
            skipping = header.group(1).strip() == "actuators"
            if skipping:            # an earlier fragment's comment header goes with it
                k = len(out)
                while k > 0 and out[k - 1].startswith("#"):
                    k -= 1
                if k < len(out) and out[k].startswith(FRAGMENT_MARK):
                    del out[k:]
        if not skipping:
            out.append(line)
    return "\n".join(out).rstrip("\n") + "\n\n" + fragment


def plot_format(path) -> str:
    """The image format a plot file's suffix names (png without one); LogError
    for one matplotlib cannot write or for a folder."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    path = Path(path)
    if path.is_dir():
        raise LogError(f"{path}: is a folder (--plot names the image file)")
    fmt = path.suffix.lstrip(".").lower() or "png"
    supported = FigureCanvasAgg(Figure()).get_supported_filetypes()
    if fmt not in supported:
        raise LogError(f"{path.name}: matplotlib cannot write .{fmt} (give one of "
                       f"{', '.join('.' + k for k in sorted(supported))})")
    return fmt


def write_plot(result: IdentResult, path, title: str = "") -> Path:
    """Measured and simulated pot voltage over the log, the residual and the
    duty (matplotlib, Agg), atomically; the format from the file's suffix."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    fmt = plot_format(path)
    t = result.t
    fig, axes = plt.subplots(3, 1, figsize=(12, 8), sharex=True, layout="constrained",
                             gridspec_kw={"height_ratios": [3, 1.4, 1.2]})
    ax = axes[0]
    ax.plot(t, result.measured, lw=0.8, color="0.45", label="measured")
    ax.plot(t, result.simulated, lw=1.0, color="C3", label="simulated (fitted model)")
    if result.calibration is not None:
        c = result.calibration
        for v, lab in ((c.v_retracted, "retracted stop"), (c.v_extended, "extended stop")):
            ax.axhline(v, lw=0.6, ls=":", color="C0")
        ax.axvline(t[result.fit_start], lw=0.8, ls="--", color="C0",
                   label="the fit starts (after the sweep)")
    ax.set_ylabel("pot voltage [V]")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(title or f"leg {result.leg}: RMS residual {result.rms_v * 1e3:.2f} mV "
                 f"({result.rms_m * 1e3:.3f} mm), fit {result.fit_percent:.2f} %")
    r = np.where(result.used, result.simulated - result.measured, np.nan)
    axes[1].plot(t, r * 1e3, lw=0.6, color="C3")
    axes[1].set_ylabel("simulated -\nmeasured [mV]")
    axes[2].plot(t, result.duty, lw=0.8, color="C2")
    axes[2].set_ylabel("duty")
    axes[2].set_ylim(-1.05, 1.05)
    axes[2].set_xlabel("time [s]")
    for a in axes:
        a.grid(True, alpha=0.3)

    def write(tmp):
        fig.savefig(tmp, dpi=110, format=fmt)
    try:
        return atomic_write(path, write)
    finally:
        plt.close(fig)


def format_result(result: IdentResult) -> str:
    """The fit table (parameter, value, 95 % interval, unit, status), the fit's
    quality, the leg-side values and the notes, as printed by the command."""
    lines = [f"{'parameter':24s}{'value':>14s}{'95 % interval':>26s}  {'unit':10s}status"]
    for e in result.estimates:
        if math.isfinite(e.ci):
            rel = f" ({100 * e.ci / abs(e.value):.2g} %)" if e.value else ""
            ci = f"+- {e.ci:.3g}{rel}"
        else:
            ci = "-"
        status = {"fitted": "fitted", "sweep": "fitted (end-stop sweep)",
                  "residuals": "from the residuals", "held": "held (parameter file)"}[e.status]
        if e.name in ("s0", "v0"):
            status = "fitted (start of the fit, not written)"
        lines.append(f"{e.name:24s}{e.value:14.6g}{ci:>26s}  {e.unit:10s}{status}")
    d = result.drive
    r_total = d.motor_resistance + d.bridge_resistance
    lines += ["",
              f"fit: {int(result.used.sum())} samples from t = {result.t[result.fit_start]:.2f} s,"
              f" RMS residual {result.rms_v * 1e3:.3f} mV = {result.rms_m * 1e6:.1f} um, fit "
              f"{result.fit_percent:.2f} %, {result.nfev} simulations, {result.wall_s:.1f} s"
              + ("" if result.converged else " (NOT CONVERGED)"),
              f"leg side: X = {d.force_constant:.4g} N/A, m_r = {d.reflected_inertia:.4g} kg, "
              f"F_c = {d.coulomb_leg:.4g} N, c = {d.viscous_leg:.4g} N s/m, time constant "
              f"m_r R / X^2 = {1e3 * d.reflected_inertia * r_total / d.force_constant ** 2:.3g} ms,"
              f" no-load speed {1e3 * drv.no_load_speed(d):.3g} mm/s"]
    lines += ["notes:"] + [f"  - {n}" for n in result.notes]
    return "\n".join(lines)
