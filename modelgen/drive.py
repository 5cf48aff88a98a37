"""The leg drive: an Actuonix P16-P (DC motor, spur gears, lead screw,
potentiometer) on one channel of an L298N H-bridge, symbolic.

Per leg, along its axis (s the joint-to-joint length, m; positive force extends):

- bridge and motor (current quasi-static: L/R of such motors is about 0.1 ms,
  far below the 0.5 ms integration sub-step, so the inductance is left out):
  the motor sees e = d V_s - K_e G s_dot (d the duty in [-1, 1], PWM averaged);
  the L298N's drop V_0 + r_b |i| acts against the current, so
  i = dz(e, V_0) / (R + r_b), dz the dead zone of width V_0 (smoothed);
- gear and screw: G = 2 pi N / lead (motor rad per m of leg), the motor force
  at the leg X i with X = K_t G; rotor inertia, motor friction (viscous b,
  Coulomb T_c) reflected through G: m_r = J_m G^2, c = b G^2, F_c = T_c G;
- efficiency: the motor-side force the screw needs to push the load with F is
  k F, k = 1 / eta_d when the screw drives the load (power F s_dot > 0) and
  k = eta_b when the load drives the screw (F s_dot < 0: a load that helps the
  motion, lowering a weight), self-locking when eta_b <= 0 (the load cannot turn
  it: the motor must push it through). The screw then dissipates (k - 1) F s_dot
  >= 0 in both cases. Which applies is decided by the load's power F s_dot
  (smoothed), F being unknown until the platform's equations are solved with it
  (below); the motor's power X i s_dot would not do: against Coulomb friction it
  has the sign of s_dot whether the load helps or not, and it is 0 at duty 0,
  where a self-locking leg must hold;
- end stops outside [legs.min_length, legs.max_length]: Hunt-Crossley contact
  k delta (1 + lambda delta_dot), smooth at contact.

Motor side:   m_r s_ddot = X i - c s_dot - F_c tanh(s_dot / v_c) - k(F s_dot) F
Platform:     M q_ddot + h = J^T (F + F_stop),   s_ddot = J q_ddot + Jdot q_dot

Eliminating q_ddot gives k(F s_dot) F + m_r J M^-1 J^T F = rhs (6 equations in
F, nonlinear through k only), solved by Newton's method from k at zero power
(``NEWTON_PASSES`` passes, to rounding for the P16's rotor inertias: the
m_r J M^-1 J^T term dominates, checked at generation by ``dominance_ratio``,
``modelgen.model`` warning when it does not: at the defaults from a platform of
about 4 kg).

Smoothing, and its accuracy: tanh(v / v_c) is within 0.1 % of sign(v) for
|v| > 3.8 v_c; the smoothed dead zone is within 0.1 % of V_0 of the hard one
for |e - V_0| > 16 eps (eps the smoothing voltage); the efficiency is within
0.1 % of (1/eta_d - eta_b) of its hard value for |F s_dot| > 3.8 p_s
(p_s the smoothing power), so a self-locking leg holding F creeps at
|s_dot| <= p_s atanh(1 - 2 w0) / |F|, w0 = -eta_b / (1/eta_d - eta_b) the
driving weight at which k = 0 (0.84 mm/s at 1.18 N, p_s = 1 mW, eta_b = -0.2;
Coulomb friction usually holds it first).

Stiffness: near zero speed the efficiency's smoothing acts like a viscous
damper of F^2 (1/eta_d - eta_b) / (2 p_s) on the rotor, an eigenvalue
lambda = F^2 (1/eta_d - eta_b) / (2 p_s m_r); RK4 at the sub-step h is stable
for h lambda < 2.78: |F| < 34 N at 22:1 (392 N at 256:1) with the defaults.
A leg stalled or pushed into an end stop beyond that chatters inside the
sample (at 22:1 against the upper stop at duty 1: its speed reads 1.5e-4 m/s
instead of 1e-5 m/s) and creeps into the stop about eight times faster than
the exact solution (0.65 mm against 0.08 mm over 10 s, measured against scipy's
Radau); the platform's own loads (a few N) are far inside the limit.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import casadi as cs

from .contracts import sensor_model

#: leg drive models a parameter file can name
DRIVE_MODELS = ("ideal", "p16")


@dataclass(frozen=True)
class DriveParams:
    """The ``[actuators]`` section, SI units (motor-side values at the motor shaft)."""

    model: str = "ideal"
    gear_ratio: float = 22.0
    screw_lead: float = 0.004                 # m of leg per screw turn
    supply_voltage: float = 12.0              # V
    bridge_drop: float = 1.8                  # V, L298N drop at zero current
    bridge_resistance: float = 0.7            # ohm, its growth with current
    motor_resistance: float = 12.0            # ohm
    torque_constant: float = 7.263e-3         # N m/A = V s/rad
    rotor_inertia: float = 1.0e-7             # kg m^2
    viscous_friction: float = 0.0             # N m s/rad
    coulomb_friction: float = 2.69e-4         # N m
    efficiency_driving: float = 0.68
    efficiency_backdriven: float = 0.30
    friction_smoothing_speed: float = 2.0e-4  # m/s
    #: the controller's friction compensation uses a wider tanh: its leg speed is
    #: an estimate, and a sign flip of the full Coulomb force on noise chatters
    friction_compensation_speed: float = 2.0e-4  # m/s
    bridge_smoothing_voltage: float = 0.02    # V
    power_smoothing: float = 1.0e-3           # W
    end_stop_stiffness: float = 1.0e5         # N/m
    end_stop_damping: float = 10.0            # s/m (Hunt-Crossley lambda)
    plant_substeps: int = 20                  # RK4 sub-steps per sample with the drive
    #: the controller's reference governor moves the legs at most this fraction
    #: of the no-load speed at full duty (the rest is the feedback's headroom)
    governor_speed_fraction: float = 0.6
    #: with driven legs the estimator's disturbance state also takes up the
    #: drive's model error: its random walk is faster (m/s^2 per sqrt(s))
    disturbance_rate_std: float = 0.01
    #: the "servo" drive stage adds this duty per metre of leg-length error
    #: (governed reference against the accepted potentiometer reading)
    leg_servo_gain: float = 100.0
    #: the share of the motor force the duties add beyond the law's forces
    #: (mostly the servo's) that the estimator's next prediction takes in; d
    #: takes up the rest. 0 (d all of it, as before e was estimated on driven
    #: legs): the servo's push, in the direction of motion, reads as all legs
    #: 25 % strong (e_hat +0.25 on fault-free "dancing", e_t 0.014); 1: d no
    #: longer holds the servo back and the two position loops stack into a
    #: 4.4 Hz cycle on fault-free "step" (e_t 0.0073); 0.5: 0.0015 and 0.0038
    leg_servo_prediction_share: float = 0.5
    pot_gain: float = 22.5                    # V/m
    pot_offset: float = -5.825                # V at s = 0
    pot_noise_std: float = 2.0e-3             # V
    adc_bits: int = 12
    adc_min: float = 0.0                      # V
    adc_max: float = 5.0                      # V

    # derived, leg-referred
    @property
    def transmission(self) -> float:
        """G = 2 pi N / lead: motor radians per metre of leg."""
        return 2 * math.pi * self.gear_ratio / self.screw_lead

    @property
    def force_constant(self) -> float:
        """X = K_t G: motor force at the leg per ampere, N/A (= back-EMF V per m/s)."""
        return self.torque_constant * self.transmission

    @property
    def reflected_inertia(self) -> float:
        """m_r = J_m G^2, kg."""
        return self.rotor_inertia * self.transmission ** 2

    @property
    def viscous_leg(self) -> float:
        return self.viscous_friction * self.transmission ** 2

    @property
    def coulomb_leg(self) -> float:
        return self.coulomb_friction * self.transmission

    @property
    def adc_quantum(self) -> float:
        """V per ADC count (the contract's sensor model, modelgen.contracts)."""
        return sensor_model("adc_lsb").evaluate(adc_min=self.adc_min, adc_max=self.adc_max,
                                                adc_bits=self.adc_bits)

    @property
    def governor_speed(self) -> float:
        """Largest leg speed (m/s) the governed reference asks for."""
        return self.governor_speed_fraction * no_load_speed(self)

    def with_gear_ratio(self, n: float) -> "DriveParams":
        return replace(self, gear_ratio=float(n))


def smooth_abs(x, eps):
    return cs.sqrt(x * x + eps * eps)


def dead_zone(e, width, eps):
    """e - width sign(e) outside [-width, width], 0 inside; smoothed over eps."""
    return e - 0.5 * (smooth_abs(e + width, eps) - smooth_abs(e - width, eps))


def motor_current(d: DriveParams, duty, s_dot):
    """Current (A) of the motor at duty in [-1, 1] and leg speed s_dot (m/s)."""
    e = duty * d.supply_voltage - d.force_constant * s_dot
    return dead_zone(e, d.bridge_drop, d.bridge_smoothing_voltage) / (
        d.motor_resistance + d.bridge_resistance)


def friction_force(d: DriveParams, s_dot):
    """Motor-side friction reflected to the leg, N, against the motion."""
    return d.viscous_leg * s_dot + d.coulomb_leg * cs.tanh(s_dot / d.friction_smoothing_speed)


def efficiency_factor(d: DriveParams, force, s_dot):
    """k in (motor-side force) = k F, F the leg's force on its load (N, positive
    extends) at leg speed s_dot: 1/eta_d when the screw drives the load
    (F s_dot > 0), eta_b when the load drives the screw (F s_dot < 0); smoothed."""
    w = 0.5 * (1 + cs.tanh(force * s_dot / d.power_smoothing))
    return w / d.efficiency_driving + (1 - w) * d.efficiency_backdriven


def screw_force_slope(d: DriveParams, force, s_dot):
    """d(k F)/dF: the Jacobian's diagonal of Newton's method on the leg forces."""
    u = force * s_dot / d.power_smoothing
    th = cs.tanh(u)
    return (efficiency_factor(d, force, s_dot)
            + 0.5 * (1 - th * th) * u * (1 / d.efficiency_driving - d.efficiency_backdriven))


#: Newton passes on the leg forces in the driven dynamics (one more than needed)
NEWTON_PASSES = 4
#: m_r times the smallest eigenvalue of J M^-1 J^T at the home pose must exceed
#: the largest |d(k F)/dF| this many times: Newton's matrix stays positive
#: definite, the leg forces are unique (the residual is strongly monotone). At
#: the defaults the ratio is 11 (22:1) to 1500 (256:1); 3 passes reach rounding
#: there, measured over random states, duties and speeds 1e-5..0.1 m/s, also
#: for eta_b = -0.9
DOMINANCE = 2.0


def screw_slope_bound(d: DriveParams) -> float:
    """The largest |d(k F)/dF| over all F and s_dot (max of u sech^2 u is 0.4477)."""
    return (max(1 / d.efficiency_driving, abs(d.efficiency_backdriven))
            + 0.5 * 0.44773 * (1 / d.efficiency_driving - d.efficiency_backdriven))


def dominance_ratio(d: DriveParams, min_eig_jmjt: float) -> float:
    """The ratio m_r lambda_min(J M^-1 J^T) / max |d(k F)/dF| (dimensionless;
    ``min_eig_jmjt`` the smallest eigenvalue of J M^-1 J^T at the home pose,
    1/kg): below DOMINANCE the driven dynamics' leg forces are not guaranteed
    unique, nor Newton's passes converged (``modelgen.model.check_drive_dominance``
    warns then)."""
    return d.reflected_inertia * min_eig_jmjt / screw_slope_bound(d)


def dead_zone_inverse(y, width: float, eps: float, iterations: int = 5):
    """e with dead_zone(e, width, eps) = y, to rounding.

    Writing e = y (1 + t), the dead zone's definition squared gives
    Q(t) = 2 y^2 t^3 + (y^2 + eps^2) t^2 - 2 width^2 t - width^2 = 0, whose one
    positive root is wanted; Q is convex for t > 0 and Q(0) < 0, and both
    (width^2 + width sqrt(width^2 + eps^2)) / eps^2 (the root at y = 0) and
    width / |y| (e = y + width sign(y)) lie above it, so Newton's method from
    the smaller of the two descends monotonically onto it (5 passes reach
    rounding for every y, measured over 1e-14 <= |y| <= 60 V).
    """
    if width == 0:
        return y
    w2, e2 = width * width, eps * eps
    t = cs.fmin((w2 + width * math.sqrt(w2 + e2)) / e2, width / cs.fmax(cs.fabs(y), 1e-300))
    y2 = y * y
    for _ in range(iterations):
        q = ((2 * y2 * t + (y2 + e2)) * t - 2 * w2) * t - w2
        dq = (6 * y2 * t + 2 * (y2 + e2)) * t - 2 * w2
        t = t - q / dq
    return y * (1 + t)


def _ramp(x, eps):
    """0 for x <= 0, x - eps/2 for x >= eps, a parabola between (continuous slope)."""
    return cs.if_else(x <= 0, 0, cs.if_else(x < eps, x * x / (2 * eps), x - 0.5 * eps))


def end_stop_force(d: DriveParams, s, s_dot, s_min, s_max, eps=1e-4):
    """Force of the stroke's end stops on the leg (N, positive extends); exactly zero
    inside the stroke, Hunt-Crossley damped in contact."""
    over = _ramp(s - s_max, eps)
    under = _ramp(s_min - s, eps)
    lam = d.end_stop_damping
    return d.end_stop_stiffness * (under * (1 - lam * s_dot) - over * (1 + lam * s_dot))


def pot_voltage(d: DriveParams, s):
    """Potentiometer wiper voltage (V) at leg length s (m), noise-free, not quantized."""
    return d.pot_offset + d.pot_gain * s


def duty_for_force(d: DriveParams, force, s_dot, s_ddot):
    """The duty (in [-1, 1]) that makes a leg push with ``force`` (N) while moving at
    ``s_dot`` (m/s) and accelerating at ``s_ddot`` (m/s^2): the drive model inverted.

    The motor-side force the leg needs is X i = k(F s_dot) F + m_r s_ddot +
    friction; the current then needs e = dz^-1((R + r_b) i) (the bridge's drop
    added back: the dead band compensated, the smoothed dead zone inverted to
    rounding), and d = (e + X s_dot) / V_s, saturated to [-1, 1].
    """
    f_motor = (efficiency_factor(d, force, s_dot) * force
               + d.reflected_inertia * s_ddot + d.viscous_leg * s_dot
               + d.coulomb_leg * cs.tanh(s_dot / d.friction_compensation_speed))
    y = f_motor / d.force_constant * (d.motor_resistance + d.bridge_resistance)
    e = dead_zone_inverse(y, d.bridge_drop, d.bridge_smoothing_voltage)
    duty = (e + d.force_constant * s_dot) / d.supply_voltage
    return cs.fmin(cs.fmax(duty, -1.0), 1.0)


def steady_force(d: DriveParams, duty: float, s_dot: float) -> float:
    """Force (N) a leg pushes at constant speed s_dot (m/s) and duty, with the
    smoothing left out (the force-speed line of the datasheets at duty = 1).
    NaN where no steady motion exists: a self-locking screw (eta_b <= 0) whose
    motor brakes the motion locks."""
    e = duty * d.supply_voltage - d.force_constant * s_dot
    i = math.copysign(max(abs(e) - d.bridge_drop, 0.0), e) / (d.motor_resistance + d.bridge_resistance)
    f_motor = d.force_constant * i - d.viscous_leg * s_dot - d.coulomb_leg * math.copysign(1.0, s_dot) * (s_dot != 0)
    # the load's power has the sign of the motor side's (f_motor = k F, k > 0)
    k = 1 / d.efficiency_driving if f_motor * s_dot >= 0 else d.efficiency_backdriven
    return f_motor / k if k > 0 else math.nan


def no_load_speed(d: DriveParams, duty: float = 1.0) -> float:
    """Speed (m/s) at which the leg pushes no force at full duty."""
    v_lo, v_hi = 1e-9, 10.0
    for _ in range(200):
        v = 0.5 * (v_lo + v_hi)
        if steady_force(d, duty, v) > 0:
            v_lo = v
        else:
            v_hi = v
    return 0.5 * (v_lo + v_hi)
