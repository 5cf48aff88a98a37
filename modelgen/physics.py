"""The platform's physics, written once (CasADi): what the symbolic model
(:mod:`modelgen.model`, the physical parameters as numbers) and the parametric
plant (:mod:`modelgen.plant`, the physical parameters an input) are both built
from, the same operations in the same order either way.

Coordinates: q = (x, y, z, phi, theta, psi) (NQ,), the position of {P} in {B}
(m) and ZYX Euler angles (rad); qd = dq/dt (NQ,) with Euler-angle *rates*;
the state xi = (q, qd) (NX,); one length s (m) and one force F (N, positive
extending) per leg (NLEG,).
"""
from __future__ import annotations

import casadi as cs

from . import drive as drv

NQ = 6    # generalized coordinates
NX = 12   # state xi = (q, qd)
NLEG = 6
#: C symbol prefix of the public generated functions (the model's and the
#: parametric plant's CasADi Functions are named with it)
PREFIX = "stewart_"


# --------------------------------------------------------------------------
# kinematics (work on SX or MX)

def rotation(r):
    """ZYX rotation R = Rz(psi) Ry(theta) Rx(phi), maps {P} vectors to {B} (3, 3)."""
    phi, theta, psi = r[0], r[1], r[2]
    cf, sf = cs.cos(phi), cs.sin(phi)
    ct, st = cs.cos(theta), cs.sin(theta)
    cp, sp = cs.cos(psi), cs.sin(psi)
    return cs.vertcat(
        cs.horzcat(cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf),
        cs.horzcat(sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf),
        cs.horzcat(-st, ct * sf, ct * cf))


def euler_rates_to_body(r):
    """E_p(r) (3, 3) with omega_p = E_p(r) rdot, the body angular velocity (eq. 5)."""
    phi, theta = r[0], r[1]
    cf, sf = cs.cos(phi), cs.sin(phi)
    ct, st = cs.cos(theta), cs.sin(theta)
    return cs.vertcat(cs.horzcat(1, 0, -st),
                      cs.horzcat(0, cf, ct * sf),
                      cs.horzcat(0, -sf, ct * cf))


def body_angular_velocity(r, rd):
    """omega_p (3,) in {P} from Euler angles r and rates rd."""
    return cs.mtimes(euler_rates_to_body(r), rd)


# --------------------------------------------------------------------------
# dense linear solves that stay in SX (no sparse storage in the runtimes)

def cholesky_solve(a, b):
    """Solve a x = b for symmetric positive definite a (n, n), SX, no pivoting."""
    return cholesky_solve_columns(a, b)


def cholesky_solve_columns(a, b):
    """Solve a X = b for SPD a (n, n) and every column of b (n, m), one factorization."""
    n = a.shape[0]
    L = [[None] * n for _ in range(n)]
    for j in range(n):
        d = a[j, j] - sum((L[j][k] * L[j][k] for k in range(j)), cs.SX(0))
        L[j][j] = cs.sqrt(d)
        inv = 1 / L[j][j]
        for i in range(j + 1, n):
            L[i][j] = (a[i, j] - sum((L[i][k] * L[j][k] for k in range(j)), cs.SX(0))) * inv
    cols = []
    for c in range(b.shape[1]):
        y = [None] * n
        for i in range(n):
            y[i] = (b[i, c] - sum((L[i][k] * y[k] for k in range(i)), cs.SX(0))) / L[i][i]
        x = [None] * n
        for i in reversed(range(n)):
            x[i] = (y[i] - sum((L[k][i] * x[k] for k in range(i + 1, n)), cs.SX(0))) / L[i][i]
        cols.append(cs.vertcat(*x))
    return cs.horzcat(*cols)


# --------------------------------------------------------------------------
# the physics written once, for numbers (the platform's own model) and for
# CasADi symbols (the parametric plant of modelgen.plant, whose parameters are
# an input): the same operations in the same order either way

def leg_energy_terms(b, qp, qpd, p, gvec):
    """Kinetic and potential energy (J) of one leg: base joint b (3,), platform
    joint qp (3,) and its velocity qpd (3,), gravity gvec (3,) m/s^2; ``p`` has
    the leg's ``top_mass``, ``top_com_distance``, ``top_inertia``,
    ``bottom_mass``, ``bottom_com_distance``, ``bottom_inertia`` (numbers or
    symbols) and ``leg_energy``."""
    leg = qp - b
    s = cs.norm_2(leg)
    sd = cs.dot(leg, qpd) / s                   # leg extension rate
    # With n = leg/s, dn/dt = (qpd - n sd)/s and |dn/dt|^2 = (|qpd|^2 - sd^2)/s^2.
    # Top COM velocity qpd - l_t dn/dt, bottom COM velocity l_b dn/dt, both parts
    # spin at |dn/dt| about axes normal to the leg; collected in powers of 1/s:
    #   T = m_t |qpd|^2 / 2 + a(s) (|qpd|^2 - sd^2) / 2,  a(s) = -2 m_t l_t / s + k / s^2
    k_rot = p.top_mass * p.top_com_distance ** 2 + p.top_inertia + p.bottom_inertia
    if p.leg_energy == "complete":
        k_rot += p.bottom_mass * p.bottom_com_distance ** 2
    a_s = -2.0 * p.top_mass * p.top_com_distance / s + k_rot / (s * s)
    v2 = cs.dot(qpd, qpd)
    t_leg = 0.5 * p.top_mass * v2 + 0.5 * a_s * (v2 - sd * sd)
    n = leg / s
    v_leg = -cs.dot(gvec, p.top_mass * (qp - p.top_com_distance * n)
                    + p.bottom_mass * (b + p.bottom_com_distance * n))
    return t_leg, v_leg


def platform_energy_terms(q, qd, mass, com, inertia, gvec):
    """Kinetic and potential energy (J) of the platform at q, qd (6,), and its
    rotation R (3, 3): ``mass`` (kg), ``com`` (3,) its centre of mass in {P} (m),
    ``inertia`` (3, 3) about it (kg m^2), gravity gvec (3,)."""
    t, r = q[:3], q[3:]
    R = rotation(r)
    omega = cs.mtimes(R, body_angular_velocity(r, qd[3:]))     # in {B}
    c_world = cs.mtimes(R, com)
    v_com = qd[:3] + cs.cross(omega, c_world)
    w_p = body_angular_velocity(r, qd[3:])
    t_plat = 0.5 * mass * cs.dot(v_com, v_com) + 0.5 * cs.dot(w_p, cs.mtimes(inertia, w_p))
    v_plat = -mass * cs.dot(gvec, t + c_world)
    return t_plat, v_plat, R


def driven_terms(qd_x, duty, M_x, h_x, J_x, s_x, jdot_qd, dp, s_min, s_max):
    """The platform on driven legs (modelgen.drive), SX: from the rates qd_x (6,),
    duties (6,), M, h, J at the state, leg lengths s_x (6,) and J-dot qd (6,),
    the drive ``dp`` and the end stops s_min, s_max (m): q-ddot (6,), the legs'
    forces on the platform (6,) N, end stops included, and the currents (6,) A."""
    sd_x = cs.mtimes(J_x, qd_x)
    cur = drv.motor_current(dp, duty, sd_x)
    f_mot = dp.force_constant * cur
    f_net = f_mot - drv.friction_force(dp, sd_x)
    f_stop = drv.end_stop_force(dp, s_x, sd_x, s_min, s_max)
    # M^-1 J^T and M^-1 (J^T F_stop - h) from one factorization of M
    sol = cholesky_solve_columns(M_x, cs.horzcat(J_x.T, cs.mtimes(J_x.T, f_stop) - h_x))
    minv_jt, minv_b = sol[:, :NLEG], sol[:, NLEG]
    m_r = dp.reflected_inertia
    a_m = m_r * cs.mtimes(J_x, minv_jt)
    rhs_f = f_net - m_r * (cs.mtimes(J_x, minv_b) + jdot_qd)
    # k(F s_dot) F + a_m F = rhs_f: Newton from k at zero power. a_m is symmetric
    # positive definite and dominates |d(k F)/dF| (modelgen.drive.dominance_ratio),
    # so Newton's matrices are too: Cholesky
    k0 = 0.5 * (1 / dp.efficiency_driving + dp.efficiency_backdriven)
    F_x = cholesky_solve(a_m + k0 * cs.SX.eye(NLEG), rhs_f)
    for _ in range(drv.NEWTON_PASSES):
        slope = drv.screw_force_slope(dp, F_x, sd_x)
        resid = drv.efficiency_factor(dp, F_x, sd_x) * F_x + cs.mtimes(a_m, F_x) - rhs_f
        F_x = F_x - cholesky_solve(a_m + cs.diag(slope), resid)
    qdd_x = cs.mtimes(minv_jt, F_x) + minv_b
    return qdd_x, F_x + f_stop, cur


def rk4_plant(qdd_of, inputs, h: float, substeps: int, name: str, c_name: str,
              names) -> tuple[cs.Function, cs.Function]:
    """The sample of a plant: ``substeps`` RK4 steps of h s of xi' = (qd,
    qdd_of(xi, *inputs)), the inputs held. A step is MX calling the SX function
    behind ``qdd_of`` four times (its code emitted once), repeated by fold (a
    loop in C). ``inputs``: (name, rows) of the inputs after xi. Returns the
    step and the sample function ``c_name``."""
    x = cs.MX.sym("xi", NX)
    args = [cs.MX.sym(n, rows) for n, rows in inputs]

    def f(xv):
        return cs.vertcat(xv[NQ:], qdd_of(xv, *args))
    k1 = f(x)
    k2 = f(x + h / 2 * k1)
    k3 = f(x + h / 2 * k2)
    k4 = f(x + h * k3)
    step = cs.Function(name, [x] + args, [x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])
    if substeps > 1:
        # the inputs are the same every sub-step
        out = step.fold(substeps)(x, *[cs.repmat(a, 1, substeps) for a in args])[:, -1]
    else:
        out = step(x, *args)
    return step, cs.Function(c_name, [x] + args, [out], names, ["xi_next"])


def expand_sx(f: cs.Function, name: str) -> cs.Function:
    """``f`` (MX, calls inlined) as one SX function with common subexpressions
    shared: the same operations, each computed once (R(phi, theta, psi) once,
    not once per kernel), so the same results to the bit."""
    e = f.expand()
    return cs.Function(name, e.sx_in(), e.call(e.sx_in()), f.name_in(), f.name_out(),
                       {"cse": True})
