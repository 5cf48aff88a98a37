"""Identifying one leg's drive from a bench log (the actuator issue's section 4).

The bench: ONE leg (Actuonix P16 on one L298N channel, ``modelgen.drive``) alone,
unloaded or pushing a constant known axial load ``F_load`` (N, positive resists
extension, e.g. a hanging mass m: F_load = m g on a vertical leg), driven by a
duty profile (``runtime_py.identify.excitation``) while the board logs ``t, duty, pot_voltage``.

The bench model: ``modelgen.bench_model``.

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

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from modelgen import drive as drv
from modelgen.drive import DriveParams

from modelgen.bench_model import SENSITIVE, simulate_bench

from runtime_py.identify.io import FIT_UNITS, MIN_SAMPLES, LogError, check_log


#: the sweep is recognized when the log spans this fraction of the stroke at the
#: file's pot gain
SWEEP_SPAN = 0.8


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


#: a fit that explains less of the pot's signal than this (%) identifies nothing
MIN_FIT_PERCENT = 80.0
#: a fitted parameter whose 95 % half-width exceeds this fraction of its value is not known
MAX_RELATIVE_INTERVAL = 0.5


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

    def not_identified(self) -> list[str]:
        """Why the log does not identify the drive ([] if it does): a fit below
        MIN_FIT_PERCENT, or a fitted parameter's 95 % interval wider than
        MAX_RELATIVE_INTERVAL of its value (a bench log of ``excite`` gives
        0.1-11 %; random data gives 750-100,000 %)."""
        why = []
        if not self.fit_percent >= MIN_FIT_PERCENT:
            why.append(f"the fit explains {self.fit_percent:.2f} % of the pot's signal "
                       f"(at least {MIN_FIT_PERCENT:g} % needed)")
        wide = [f"{e.name} +- {100 * e.ci / abs(e.value):.2g} %" for e in self.estimates
                if e.status == "fitted" and e.name in FIT_UNITS and math.isfinite(e.ci)
                and e.ci > MAX_RELATIVE_INTERVAL * abs(e.value)]
        if wide:
            why.append(f"95 % intervals wider than {100 * MAX_RELATIVE_INTERVAL:g} % of the "
                       f"value: {', '.join(wide)}")
        return why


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
#: how each fitted value scales with the length scale (1/k^power): the pot gain's
#: relative uncertainty times power adds to its interval
SCALE_POWER = {"torque_constant": 1, "rotor_inertia": 2, "coulomb_friction": 1,
               "viscous_friction": 2, "efficiency_driving": 1, "efficiency_backdriven": 1,
               "s0": 1}
#: always the parameter file's (given: measured or from the datasheet), shown in the table
GIVEN = {"motor_resistance": "ohm", "bridge_resistance": "ohm", "supply_voltage": "V",
         "gear_ratio": "", "screw_lead": "m", "end_stop_stiffness": "N/m"}


def _pot_and_notes(t, duty, y, params, f_load: float, notes: list):
    """Step 1 of :func:`identify`: (the drive to start from, with the sweep's pot
    if the log has one; the calibration or None; the fit's first sample)."""
    d0 = params.drive if params.drive.model == "p16" else replace(params.drive, model="p16")
    cal, why = pot_calibration(t, duty, y, d0, params.min_length, params.max_length, f_load)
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
    return d0, cal, k0


def _used_samples(t, y, d0: DriveParams, k0: int, notes: list) -> np.ndarray:
    """(N,) bool: the samples the fit uses (from k0 on, off the ADC's rails);
    LogError if too few, or if the leg hardly moves in them."""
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
    return used


def _estimates(specs, theta, sd, cal, drive: DriveParams, nominal: DriveParams, f_load: float,
               noise: float) -> list[Estimate]:
    """The rows of the fit table, in table order (step 3 of :func:`identify`)."""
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
    return estimates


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
    s_min, s_max = params.min_length, params.max_length
    notes = []
    d0, cal, k0 = _pot_and_notes(t, duty, y, params, f_load, notes)
    used = _used_samples(t, y, d0, k0, notes)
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
    estimates = _estimates(specs, theta, sd, cal, drive, params.drive, f_load, noise)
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
