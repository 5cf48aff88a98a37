"""The leg drive (modelgen.drive: P16 on an L298N) against independent computations.

The reference here is this file's own numpy code for the equations of
``modelgen.drive``'s docstring: leg kinematics (lengths, Jacobian, Jdot qd) in
closed form from the joint positions, and per leg the bridge's smoothed dead
zone, the reflected friction, the efficiency decided by the load's power
F s_dot, the end stops; the platform's M and h are the generated ones (tested
against independent computations in test_dynamics.py). With these:

1. the generated plant (CasADi and compiled C) against an independent
   integration (scipy DOP853, rtol 1e-11) of a 2 s duty chirp;
2. statics: the holding duty holds, a self-locking screw at duty 0 does not
   sink, a back-drivable low-friction one sinks as its efficiency says;
3. the steady force-speed line and the no-load speed against the closed forms;
4. duty_for_force inverts the dynamics;
5. end stops;
6. the energy balance of the model's equations, every dissipation >= 0.

``pytest -s`` prints the measured figures (docs/results/drive.md).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq, fsolve

from conftest import random_pose
from modelgen import drive as drv
from modelgen.model import build_model

ZERO = np.zeros(6)
EX, EY, EZ = np.eye(3)


# --------------------------------------------------------------------------
# the independent reference

def _rot(axis, a):
    c, s = math.cos(a), math.sin(a)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    r = np.eye(3)
    r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
    return r


def _cross(a, b):
    """a x b along the last axis (np.cross is slow on small arrays)."""
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


def leg_kinematics(p, q, qd):
    """Leg lengths s, Jacobian J = ds/dq and Jdot qd, in closed form.

    R = Rz(psi) Ry(theta) Rx(phi); the world angular velocity is
    psi_dot e_z + theta_dot Rz e_y + phi_dot Rz Ry e_x, its rate at zero Euler
    accelerations alpha follows from the rates of those axes. Leg vector
    l = t + R p_i - b_i: s_dot = n . l_dot, s_ddot = n . l_ddot + (|l_dot|^2 - s_dot^2) / s.
    """
    rz, ry = _rot(2, q[5]), _rot(1, q[4])
    R = rz @ ry @ _rot(0, q[3])
    ax_phi, ax_th = rz @ ry @ EX, rz @ EY
    E = np.column_stack([ax_phi, ax_th, EZ])
    w = E @ qd[3:]
    w_zy = qd[5] * EZ + qd[4] * ax_th
    alpha = qd[4] * _cross(qd[5] * EZ, ax_th) + qd[3] * _cross(w_zy, ax_phi)
    rp = p.platform_joints @ R.T
    leg = q[:3] + rp - p.base_joints
    s = np.sqrt(np.einsum("ij,ij->i", leg, leg))
    n = leg / s[:, None]
    J = np.hstack([n, _cross(rp, n) @ E])
    ld = qd[:3] + _cross(w, rp)
    sd = np.einsum("ij,ij->i", n, ld)
    ldd = _cross(alpha, rp) + _cross(w, _cross(w, rp))
    a = np.einsum("ij,ij->i", n, ldd) + (np.einsum("ij,ij->i", ld, ld) - sd * sd) / s
    return s, J, a


class Drive:
    """One P16 + L298N channel, from the raw parameters (drive's docstring)."""

    def __init__(self, d, s_min, s_max):
        self.d = d
        G = 2 * math.pi * d.gear_ratio / d.screw_lead
        self.X = d.torque_constant * G            # N/A and V s/m
        self.m_r = d.rotor_inertia * G * G
        self.c = d.viscous_friction * G * G
        self.Fc = d.coulomb_friction * G
        self.r_total = d.motor_resistance + d.bridge_resistance
        self.s_min, self.s_max = s_min, s_max

    def current(self, duty, sd):
        d = self.d
        e = duty * d.supply_voltage - self.X * sd
        W, eps = d.bridge_drop, d.bridge_smoothing_voltage
        dz = e - 0.5 * (np.sqrt((e + W) ** 2 + eps ** 2) - np.sqrt((e - W) ** 2 + eps ** 2))
        return dz / self.r_total

    def friction(self, sd):
        return self.c * sd + self.Fc * np.tanh(sd / self.d.friction_smoothing_speed)

    def k(self, F, sd):
        """Motor-side force per load force, k(F s_dot), and dk/dF."""
        d = self.d
        u = F * sd / d.power_smoothing
        w = 0.5 * (1 + np.tanh(u))
        k = w / d.efficiency_driving + (1 - w) * d.efficiency_backdriven
        dk = 0.5 * (1 - np.tanh(u) ** 2) * sd / d.power_smoothing * (1 / d.efficiency_driving
                                                                      - d.efficiency_backdriven)
        return k, dk

    def stop(self, s, sd, eps=1e-4):
        """Hunt-Crossley end stops, the contact smoothed over eps (a parabola)."""
        def ramp(x):
            return np.where(x <= 0, 0.0, np.where(x < eps, x * x / (2 * eps), x - 0.5 * eps))
        lam = self.d.end_stop_damping
        return self.d.end_stop_stiffness * (ramp(self.s_min - s) * (1 - lam * sd)
                                            - ramp(s - self.s_max) * (1 + lam * sd))


def driven(p, drive, M_of, h_of, xi, duty):
    """(qdd, F on the platform incl. end stops, screw force F, s_dot) of
    M qdd + h = J^T (F + F_stop), m_r (J qdd + Jdot qd) = X i - friction - k(F s_dot) F:
    qdd eliminated, Newton on F to convergence."""
    q, qd = xi[:6], xi[6:]
    s, J, a = leg_kinematics(p, q, qd)
    sd = J @ qd
    M, h = M_of(q), h_of(q, qd)
    fs = drive.stop(s, sd)
    sol = np.linalg.solve(M, np.column_stack([J.T, J.T @ fs - h]))
    minv_jt, minv_b = sol[:, :6], sol[:, 6]
    A = drive.m_r * (J @ minv_jt)
    rhs = drive.X * drive.current(duty, sd) - drive.friction(sd) - drive.m_r * (J @ minv_b + a)
    F = np.linalg.solve(A + np.eye(6), rhs)
    converged = False
    for _ in range(40):
        k, dk = drive.k(F, sd)
        step = np.linalg.solve(A + np.diag(k + dk * F), k * F + A @ F - rhs)
        F = F - step
        if converged:       # one pass after the step fell to 1e-12: rounding (quadratic)
            break
        converged = np.abs(step).max() <= 1e-12 * max(1.0, np.abs(F).max())
    else:
        raise AssertionError("the reference's Newton iteration did not converge")
    return minv_jt @ F + minv_b, F + fs, F, sd


def _casadi_fns(model):
    def m_of(q):
        return np.array(model.mass_matrix(q))

    def h_of(q, qd):
        return np.array(model.bias_forces(q, qd)).ravel()
    return m_of, h_of


def _col(x):
    return np.asarray(x, dtype=float).reshape(-1)


def _variant(params, **drive_changes):
    p = params.replace(drive=dataclasses.replace(params.drive, **drive_changes))
    return p, build_model(p)


# --------------------------------------------------------------------------
# the chirp: the same 2 s of duties for tests 1 and 6

N_SAMPLES = 200
CHIRP_AMPLITUDE = 0.8


@pytest.fixture(scope="module")
def chirp(params, compiled):
    """Per leg d_i(t) = d_hold + 0.8 sin(2 pi (f0_i t + (f1_i - f0_i) t^2 / 4 s)),
    sampled and held per sample, from the home pose at rest (d_hold, the holding
    duty, makes that an equilibrium)."""
    hold = compiled.fl_forces(params.home_pose, ZERO, ZERO)
    d_hold = compiled.duty_for_force(hold, ZERO, ZERO)
    f0 = 0.30 + 0.07 * np.arange(6)
    f1 = 1.50 + np.array([0.0, 0.6, 0.2, 0.8, 0.4, 1.0])
    t = np.arange(N_SAMPLES) * params.sample_time
    T = N_SAMPLES * params.sample_time
    phase = 2 * np.pi * (np.outer(t, f0) + np.outer(t ** 2, (f1 - f0) / (2 * T)))
    duties = d_hold + CHIRP_AMPLITUDE * np.sin(phase)
    assert np.abs(duties).max() < 1
    return duties, np.concatenate([params.home_pose, ZERO])


def _run(step, xi0, duties):
    x, out = xi0.copy(), [xi0.copy()]
    for d in duties:
        x = _col(step(x, d))
        out.append(x)
    return np.array(out)


@pytest.fixture(scope="module")
def reference_run(params, compiled, chirp):
    """The independent integration: per sample, DOP853 at rtol 1e-11, atol 1e-13."""
    duties, xi0 = chirp
    drive = Drive(params.drive, params.min_length, params.max_length)

    def rhs(d):
        return lambda _t, y: np.concatenate([y[6:], driven(params, drive, compiled.mass_matrix,
                                                           compiled.bias_forces, y, d)[0]])
    x, out = xi0.copy(), [xi0.copy()]
    for d in duties:
        sol = solve_ivp(rhs(d), (0.0, params.sample_time), x, method="DOP853",
                        rtol=1e-11, atol=1e-13)
        assert sol.success
        x = sol.y[:, -1]
        out.append(x)
    return np.array(out)


# --------------------------------------------------------------------------
# 1. the generated plant against the independent integration

def test_reference_kinematics_is_the_models(params, compiled, rng):
    """The closed-form leg kinematics of the reference against the generated."""
    for _ in range(20):
        q = random_pose(rng, params)
        qd = rng.normal(scale=0.3, size=6)
        s, J, a = leg_kinematics(params, q, qd)
        np.testing.assert_allclose(s, compiled.leg_lengths(q), rtol=0, atol=1e-15)
        np.testing.assert_allclose(J, compiled.leg_jacobian(q), rtol=0, atol=1e-14)
        np.testing.assert_allclose(a, compiled.leg_accel_bias(q, qd), rtol=0, atol=1e-13)


@pytest.mark.parametrize("variant", ["default", "self-locking", "256:1 low friction"])
def test_driven_dynamics_match_the_equations(params, model, compiled, rng, variant):
    """driven_dynamics at random states, duties, speeds (1e-5..0.1 m/s: through
    the smoothings) and in end-stop contact, against the reference."""
    if variant == "default":
        p, m, fn = params, model, compiled.driven_dynamics
        mf, hf = compiled.mass_matrix, compiled.bias_forces
    else:
        changes = ({"efficiency_backdriven": -0.2} if variant == "self-locking"
                   else {"gear_ratio": 256.0, "coulomb_friction": 1e-6})
        p, m = _variant(params, **changes)
        fn = m.driven_dynamics
        mf, hf = _casadi_fns(m)
    drive = Drive(p.drive, p.min_length, p.max_length)
    worst = 0.0
    for i in range(60):
        q = random_pose(rng, p)
        qd = rng.normal(size=6) * 10.0 ** rng.uniform(-5, -1)
        if i % 6 == 0:      # the platform low: legs near or beyond min_length
            q = q.copy()
            q[2] -= 0.055
        xi, duty = np.concatenate([q, qd]), rng.uniform(-1, 1, 6)
        qdd, F, _, sd = driven(p, drive, mf, hf, xi, duty)
        out = fn(xi, duty)
        qdd_m, F_m, cur_m = (_col(v) for v in out)
        np.testing.assert_allclose(cur_m, drive.current(duty, sd), rtol=0, atol=1e-13)
        worst = max(worst, np.abs(qdd_m - qdd).max() / max(1.0, np.abs(qdd).max()),
                    np.abs(F_m - F).max() / max(1.0, np.abs(F).max()))
    print(f"\n[drive] driven_dynamics ({variant}) against the reference: {worst:.1e} (relative)")
    assert worst < 1e-10


@pytest.mark.slow
def test_generated_plant_agrees_with_an_independent_integration(params, model, compiled, chirp,
                                                                reference_run):
    """plant_step_driven (CasADi and C) over the 2 s chirp against DOP853 of the
    reference: every state's largest error over the run relative to that state's
    range over the run (the issue asks 1e-6)."""
    duties, xi0 = chirp
    ref = reference_run
    scale = np.abs(ref - ref[0]).max(axis=0)
    # the run moves the platform a few cm and turns it, inside the stroke
    assert scale[:3].max() > 0.02 and scale[3:6].max() > 0.02
    s = np.array([compiled.leg_lengths(x[:6]) for x in ref])
    assert s.min() > params.min_length + 0.01 and s.max() < params.max_length - 0.01
    figures = {}
    for name, step in (("casadi", model.plant_step_driven), ("c", compiled.plant_step_driven)):
        run = _run(step, xi0, duties)
        figures[name] = (np.abs(run - ref).max(axis=0) / scale).max()
    print(f"\n[drive] plant_step_driven ({params.drive.plant_substeps} RK4 sub-steps) against "
          f"DOP853, 2 s chirp: CasADi {figures['casadi']:.2e}, C {figures['c']:.2e} "
          f"(largest error / the state's range; ranges x, y, z "
          f"{', '.join(f'{v * 1e3:.1f}' for v in scale[:3])} mm, angles "
          f"{', '.join(f'{v:.3f}' for v in scale[3:6])} rad)")
    assert figures["casadi"] < 1e-6 and figures["c"] < 1e-6


# --------------------------------------------------------------------------
# 2. statics

def test_holding_duty_holds(params, compiled, rng):
    """At rest, the duty duty_for_force gives for the holding forces: qdd ~ 0."""
    worst = 0.0
    for i in range(10):
        q = params.home_pose if i == 0 else random_pose(rng, params)
        hold = compiled.fl_forces(q, ZERO, ZERO)
        duty = compiled.duty_for_force(hold, ZERO, ZERO)
        qdd, F, _ = compiled.driven_dynamics(np.concatenate([q, ZERO]), duty)
        np.testing.assert_allclose(F, hold, rtol=0, atol=1e-11)
        worst = max(worst, np.abs(qdd).max())
    print(f"\n[drive] |qdd| at rest under the holding duty: {worst:.1e} m/s^2, rad/s^2")
    assert worst < 1e-9


def _sink(params, model, seconds=2.0):
    """z change (m) of the platform released at rest at home, duty 0."""
    x = np.concatenate([params.home_pose, ZERO])
    for _ in range(int(round(seconds / params.sample_time))):
        x = _col(model.plant_step_driven(x, ZERO))
    return x[2] - params.home_pose[2]


@pytest.mark.slow
def test_self_locking_screw_holds_at_duty_zero_a_back_drivable_one_sinks(params, compiled):
    """Duty 0 from rest at home for 2 s.

    Self-locking (eta_b = -0.2), even without any motor friction: creep only,
    bounded by the efficiency smoothing: the leg settles where k(F s_dot) = 0,
    |s_dot| = p_s atanh(1 - 2 w0) / F, w0 = -eta_b / (1/eta_d - eta_b); with the
    P16's friction, less than the friction smoothing's creep.
    Back-drivable (eta_b = 0.3) without friction: the load drives the screw,
    m_r s_ddot = -k F with eta_b <= k <= k(0) = (1/eta_d + eta_b) / 2 while it
    sinks, so |dz| lies between 1/2 eta_b F a t^2 and 1/2 k(0) F a t^2,
    a = 1 / (m_r ds/dz) (the platform's own inertia next to m_r / k left out: < 0.1 %).
    """
    d = params.drive
    hold = compiled.fl_forces(params.home_pose, ZERO, ZERO)[0]
    n_z = compiled.leg_jacobian(params.home_pose)[0, 2]
    m_r = d.rotor_inertia * (2 * math.pi * d.gear_ratio / d.screw_lead) ** 2
    t = 2.0

    eta_b = -0.2
    w0 = -eta_b / (1 / d.efficiency_driving - eta_b)
    creep = d.power_smoothing * math.atanh(1 - 2 * w0) / hold / n_z       # platform z speed
    locked = {}
    for label, cf in (("no friction", 0.0), ("P16 friction", d.coulomb_friction)):
        p, m = _variant(params, efficiency_backdriven=eta_b, coulomb_friction=cf)
        locked[label] = _sink(p, m, t)
    # with the P16's Coulomb friction F_c the leg sticks: k F <= k(0) F is held by
    # F_c tanh(s_dot / v_c) at |s_dot| <= v_c atanh(k(0) F / F_c)
    k_zero = 0.5 * (1 / d.efficiency_driving + eta_b)
    fc = d.coulomb_friction * 2 * math.pi * d.gear_ratio / d.screw_lead
    stick = d.friction_smoothing_speed * math.atanh(k_zero * hold / fc) / n_z
    p, m = _variant(params, efficiency_backdriven=0.3, coulomb_friction=0.0)
    sunk = _sink(p, m, t)
    lo = 0.5 * 0.3 * hold / (m_r * n_z) * t ** 2
    hi = 0.5 * 0.5 * (1 / d.efficiency_driving + 0.3) * hold / (m_r * n_z) * t ** 2
    print(f"\n[drive] duty 0, 2 s: self-locking sinks {-locked['no friction'] * 1e3:.3f} mm "
          f"without friction (bound {creep * t * 1e3:.3f} mm), {-locked['P16 friction'] * 1e6:.2f} "
          f"um with the P16's (bound {stick * t * 1e6:.1f} um); back-drivable without friction sinks {-sunk * 1e3:.2f} mm "
          f"(closed-form bounds {lo * 1e3:.2f}..{hi * 1e3:.2f} mm)")
    assert 0 < -locked["no friction"] < creep * t
    assert 0 <= -locked["P16 friction"] < stick * t
    assert lo < -sunk < hi
    assert -sunk > 3 * -locked["no friction"]


# --------------------------------------------------------------------------
# 3. the steady force-speed line

def _steady_state(model, q, guess_speed, duty=1.0):
    """qd at pose q with every leg at constant speed (s_ddot = 0) under ``duty``."""
    def leg_accel(qd):
        xi = np.concatenate([q, qd])
        qdd = _col(model.driven_dynamics(xi, np.full(6, duty))[0])
        return np.array(model.leg_jacobian(q)) @ qdd + _col(model.leg_accel_bias(q, qd))
    J = np.array(model.leg_jacobian(q))
    qd0 = np.linalg.solve(J, np.full(6, guess_speed))
    qd, info, ok, msg = fsolve(leg_accel, qd0, full_output=True, xtol=1e-13)
    assert ok == 1, msg
    return qd, J @ qd


def _line_tolerance(d, force):
    """How far the smoothed model may sit from the hard force-speed line, from the
    accuracies drive's docstring states: the dead zone within 1e-3 V_0, tanh within
    1e-3 (friction, efficiency weight), for |e - V_0| > 16 eps, |v| > 3.8 v_c,
    |F v| > 3.8 p_s (checked by the callers)."""
    X = d.force_constant
    di = 1e-3 * d.bridge_drop / (d.motor_resistance + d.bridge_resistance)
    return (d.efficiency_driving * (X * di + 1e-3 * d.coulomb_leg)
            + abs(force) * 1e-3 * (1 / d.efficiency_driving - d.efficiency_backdriven)
            * d.efficiency_driving)


@pytest.mark.slow
@pytest.mark.parametrize("gear", [22, 64, 256])
def test_steady_force_speed_line_and_no_load_speed(params, model, gear):
    """Duty 1: at the state where every leg moves at constant speed carrying the
    platform, the dynamics' leg forces are drive.steady_force(1, s_dot); with
    gravity off (no load) the legs run at drive.no_load_speed."""
    p, m = (params, model) if gear == 22 else _variant(params, gear_ratio=float(gear))
    d = p.drive
    v0 = drv.no_load_speed(d)
    q = params.home_pose
    qd, sd = _steady_state(m, q, 0.9 * v0)
    F = _col(m.driven_dynamics(np.concatenate([q, qd]), np.ones(6))[1])
    line = np.array([drv.steady_force(d, 1.0, v) for v in sd])
    e = d.supply_voltage - d.force_constant * sd
    assert np.all(e - d.bridge_drop > 16 * d.bridge_smoothing_voltage)
    assert np.all(sd > 3.8 * d.friction_smoothing_speed)
    assert np.all(F * sd > 3.8 * d.power_smoothing)
    tol = _line_tolerance(d, np.abs(F).max())
    err = np.abs(F - line).max()

    p0 = p.replace(gravity=0.0)
    m0 = build_model(p0)
    qd0, sd0 = _steady_state(m0, q, v0)
    F0 = _col(m0.driven_dynamics(np.concatenate([q, qd0]), np.ones(6))[1])
    print(f"\n[drive] {gear}:1 at duty 1: legs {sd.mean() * 1e3:.3f} mm/s carrying "
          f"{F.mean():.3f} N, |F - steady_force| = {err:.1e} N (stated accuracy {tol:.1e} N); "
          f"no load: {sd0.mean() * 1e3:.4f} mm/s, no_load_speed {v0 * 1e3:.4f} mm/s, "
          f"|F| {np.abs(F0).max():.1e} N")
    assert err < tol
    # no load: the remaining |F| (velocity terms of the platform) moves the speed
    # along the line's slope only, and the smoothing at zero load power is 0.1 % wide
    slope = d.efficiency_driving * d.force_constant ** 2 / (d.motor_resistance + d.bridge_resistance)
    assert np.abs(sd0 - v0).max() < np.abs(F0).max() / slope + 1e-3 * v0


# --------------------------------------------------------------------------
# 4. duty_for_force inverts the dynamics

def test_duty_for_force_inverts_the_dynamics(params, compiled, rng):
    """Random states inside the stroke, the platform accelerating at random
    u (1e-4..0.3 m/s^2, rad/s^2: the reflected inertia makes more than that cost
    beyond the drive's capability) under the forces F = fl_forces(q, qd, u):
    driven_dynamics at the duty duty_for_force gives for (F, J qd, J u + Jdot qd)
    returns F and u. The holding forces (u = 0, in the bridge's dead-band knee)
    and speeds down to zero included; saturated duties skipped."""
    worst, worst_u, n = 0.0, 0.0, 0
    for i in range(300):
        q = random_pose(rng, params)
        qd = rng.normal(size=6) * 10.0 ** rng.uniform(-6, -1.5)
        if i % 4 == 0:
            qd = 0.0 * qd
        u = rng.normal(size=6) * 10.0 ** rng.uniform(-4, -0.5) if i % 3 else ZERO
        F = compiled.fl_forces(q, qd, u)
        J = compiled.leg_jacobian(q)
        sd, sdd = J @ qd, J @ u + compiled.leg_accel_bias(q, qd)
        duty = compiled.duty_for_force(F, sd, sdd)
        if np.abs(duty).max() > 0.999:
            continue
        n += 1
        qdd_m, F_m, _ = compiled.driven_dynamics(np.concatenate([q, qd]), duty)
        worst = max(worst, np.abs(F_m - F).max() / max(1.0, np.abs(F).max()))
        worst_u = max(worst_u, np.abs(qdd_m - u).max())
    print(f"\n[drive] duty_for_force then driven_dynamics, {n} states: |F error| "
          f"{worst:.1e} N (relative above 1 N), |qdd - u| {worst_u:.1e}")
    assert n > 200
    assert worst < 1e-9 and worst_u < 1e-9


# --------------------------------------------------------------------------
# 5. end stops

def test_end_stop_stops_a_leg_pushed_at_full_duty(params, compiled):
    """From rest 5 mm below max_length, all legs at duty 1 for 1 s: each stops
    within a bound from the contact's energy and the largest force the motor can
    push into the stop, and the stop's force stays below that force plus the
    impact's. The screw's force into the stop lies between the force-speed line's
    stall (moving in: eta_d (X i0 - F_c)) and X i0 / k(0) (at rest: the smoothed
    efficiency at zero power), i0 the current at standstill.

    (The leg then keeps creeping into the stop, the efficiency's smoothing: the
    exact solution moves 1e-5 m/s, the RK4 plant chatters, see modelgen.drive's
    "Stiffness", and moves about 10x faster; not asserted here.)"""
    d = params.drive
    drive = Drive(d, params.min_length, params.max_length)

    def length_at(z):
        return compiled.leg_lengths([0, 0, z, 0, 0, 0])[0] - (params.max_length - 0.005)
    q0 = np.array([0, 0, brentq(length_at, params.home_pose[2], 0.6), 0, 0, 0])
    run = _run(compiled.plant_step_driven, np.concatenate([q0, ZERO]), np.ones((100, 6)))
    s = np.array([compiled.leg_lengths(x[:6]) for x in run])
    sd = np.array([compiled.leg_jacobian(x[:6]) @ x[6:] for x in run])
    f_stop = drive.stop(s, sd)
    v0 = drv.no_load_speed(d)
    i0 = drive.current(1.0, 0.0)
    f_max = drive.X * i0 / drive.k(0.0, 0.0)[0]
    f_line = d.efficiency_driving * (drive.X * i0 - drive.Fc)
    impact = v0 * math.sqrt(drive.m_r * d.end_stop_stiffness)       # 1/2 k x^2 = 1/2 m_r v0^2
    bound = (f_max + impact) / d.end_stop_stiffness + 0.5e-4        # + the contact's ramp
    over = s.max() - params.max_length
    hold = compiled.fl_forces(run[-1, :6], ZERO, ZERO)
    screw = hold - f_stop[-1]                   # F_screw + F_stop carries the platform
    print(f"\n[drive] end stop at duty 1: {over * 1e3:.2f} mm beyond max_length at most "
          f"(bound {bound * 1e3:.2f} mm), leg speed after 1 s {np.abs(sd[-1]).max() * 1e3:.3f} mm/s; "
          f"stop force at most {np.abs(f_stop).max():.1f} N (bound {f_max + impact:.0f} N), "
          f"screw force {screw.min():.1f}..{screw.max():.1f} N (between {f_line:.1f} and {f_max:.1f})")
    assert 0 < over < bound
    assert np.abs(f_stop).max() < f_max + impact
    assert np.abs(sd[-1]).max() < 0.01 * v0
    assert np.all(f_line < screw) and np.all(screw < f_max)


def test_end_stop_force_is_exactly_zero_inside_the_stroke(params, rng):
    import casadi as cs
    d = params.drive
    s, v = cs.SX.sym("s"), cs.SX.sym("v")
    f = cs.Function("stop", [s, v], [drv.end_stop_force(d, s, v, params.min_length,
                                                         params.max_length)])
    inside = np.concatenate([rng.uniform(params.min_length, params.max_length, 200),
                             [params.min_length, params.max_length,
                              np.nextafter(params.min_length, 1), np.nextafter(params.max_length, 0)]])
    for x in inside:
        assert float(f(x, rng.normal(scale=0.1))) == 0.0
    # outside, it pushes back, continuous at contact
    assert float(f(params.max_length + 1e-3, 0.0)) < 0 < float(f(params.min_length - 1e-3, 0.0))
    assert abs(float(f(params.max_length + 1e-9, 0.0))) < 1e-9


# --------------------------------------------------------------------------
# 6. energy

@pytest.mark.slow
def test_energy_balance_of_the_driven_model(params, model, compiled, chirp):
    """Along the chirp (the model's driven_dynamics integrated by DOP853 at
    rtol 1e-11), the motor's mechanical power X i s_dot minus the friction's
    (c s_dot + F_c tanh(s_dot / v_c)) s_dot and the screw's (k - 1) F s_dot
    equals the rate of the platform's energy (model.energy: kinetic + potential)
    plus that of the rotors, 1/2 m_r s_dot^2 (the stops are not touched).
    Every dissipation is >= 0 at every evaluation (the second law: this is what
    a screw efficiency picked by the motor's power instead of the load's broke)."""
    duties, xi0 = chirp
    d = params.drive
    drive = Drive(d, params.min_length, params.max_length)
    least = {"friction": 0.0, "screw": 0.0}

    def rhs(duty):
        def f(_t, y):
            xi = y[:12]
            qdd, F, cur = compiled.driven_dynamics(xi, duty)
            sd = compiled.leg_jacobian(xi[:6]) @ xi[6:]
            p_fric = drive.friction(sd) * sd
            p_screw = (drive.k(F, sd)[0] - 1) * F * sd
            least["friction"] = min(least["friction"], p_fric.min())
            least["screw"] = min(least["screw"], p_screw.min())
            p_motor = drive.X * cur * sd
            return np.concatenate([xi[6:], qdd, [p_motor.sum(), np.abs(p_motor).sum(),
                                                 p_fric.sum(), p_screw.sum(),
                                                 (duty * d.supply_voltage * cur).sum(),
                                                 (cur * cur).sum() * drive.r_total]])
        return f

    def energy(xi):
        sd = compiled.leg_jacobian(xi[:6]) @ xi[6:]
        kin, pot = (float(v) for v in model.energy(xi[:6], xi[6:]))
        return kin + pot + 0.5 * drive.m_r * (sd @ sd)

    y = np.concatenate([xi0, np.zeros(6)])
    for duty in duties:
        sol = solve_ivp(rhs(duty), (0.0, params.sample_time), y, method="DOP853",
                        rtol=1e-11, atol=1e-13)
        y = sol.y[:, -1]
    w_motor, w_abs, w_fric, w_screw, w_elec, w_copper = y[12:]
    s = compiled.leg_lengths(y[:6])
    assert s.min() > params.min_length and s.max() < params.max_length
    d_e = energy(y[:12]) - energy(xi0)
    closure = w_motor - w_fric - w_screw - d_e
    print(f"\n[drive] energy over the chirp: electrical {w_elec:.4f} J (copper {w_copper:.4f} J), "
          f"motors' mechanical {w_motor:.5f} J = friction {w_fric:.5f} + screws {w_screw:.5f} + "
          f"platform and rotors {d_e:+.6f} J; residual {closure:.1e} J "
          f"({abs(closure) / w_abs:.1e} of the motors' |work|)")
    assert abs(closure) < 1e-8 * w_abs
    # the smoothed efficiency dips below 1 just above zero load power: there the
    # screw returns at most -min_u (k(u) - 1) u p_s per leg (u = F s_dot / p_s)
    power = np.linspace(0.0, 5.0, 50001) * d.power_smoothing        # F s_dot at s_dot = 1
    floor = ((drive.k(power, 1.0)[0] - 1) * power).min()
    print(f"[drive] least dissipation at any evaluation: friction {least['friction']:.1e} W, "
          f"screw {least['screw']:.1e} W (the smoothing's floor {floor:.1e} W)")
    assert least["friction"] >= 0.0 and least["screw"] >= 1.001 * floor
    assert w_screw > 0 and w_fric > 0
    assert w_elec > w_copper + w_motor - 1e-9       # the bridge's drop takes the rest
