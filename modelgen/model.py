"""The symbolic Stewart platform model (CasADi).

Coordinates: q = (x, y, z, phi, theta, psi) (6,), the position of {P} in {B}
(m) and ZYX Euler angles (rad); qd = dq/dt (6,) with Euler-angle *rates*;
the state is xi = (q, qd) (12,). Leg forces F (6,) in N, positive extending.
All matrices are dense; in C they are stored column-major (CasADi's layout).

The dynamics come from the Lagrangian, derived by CasADi's AD, never
transcribed. The platform and each leg contribute separately: a leg's kinetic
and potential energy depend only on its platform joint position q_p (3,) and
velocity, so its Euler-Lagrange force in q_p coordinates is one shared
function of (b_i, q_p, q_p', q_p''); the chain rule (point transformations
preserve Euler-Lagrange) maps it to q with J_p = dq_p/dq. The inverse dynamics
tau(q, qd, qdd) = M qdd + h is a directional derivative of the momentum
dT/dqd, so M is never formed on the control path.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as cs
import numpy as np

from .params import Params

NQ = 6    # generalized coordinates
NX = 12   # state xi = (q, qd)
NY = 12   # measurement y = (s, r, omega_p)
NLEG = 6
#: C symbol prefix of the public generated functions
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


def _dm(a):
    return cs.DM(np.asarray(a, dtype=float))


# --------------------------------------------------------------------------
# dense linear solves that stay in SX (no sparse storage in the runtimes)

def _cholesky_solve(a, b):
    """Solve a x = b for symmetric positive definite a (n, n), SX, no pivoting."""
    n = a.shape[0]
    L = [[None] * n for _ in range(n)]
    for j in range(n):
        d = a[j, j] - sum((L[j][k] * L[j][k] for k in range(j)), cs.SX(0))
        L[j][j] = cs.sqrt(d)
        inv = 1 / L[j][j]
        for i in range(j + 1, n):
            L[i][j] = (a[i, j] - sum((L[i][k] * L[j][k] for k in range(j)), cs.SX(0))) * inv
    y = [None] * n
    for i in range(n):
        y[i] = (b[i] - sum((L[i][k] * y[k] for k in range(i)), cs.SX(0))) / L[i][i]
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = (y[i] - sum((L[k][i] * x[k] for k in range(i + 1, n)), cs.SX(0))) / L[i][i]
    return cs.vertcat(*x)


def _max_abs(v):
    """max |v_i|, NaN if any entry is not finite (C's fmax would drop a NaN)."""
    finite = cs.sum1(cs.fabs(v) < cs.inf)
    return cs.if_else(finite == v.numel(), cs.mmax(cs.fabs(v)), float("nan"))


# --------------------------------------------------------------------------

@dataclass
class Model:
    """CasADi Functions of one platform; each takes and returns dense columns/matrices.

    Public functions (the generated C has each as ``stewart_<name>``):

    ``leg_lengths(q) -> s (6,)``; ``leg_jacobian(q) -> J = ds/dq (6, 6)``;
    ``mass_matrix(q) -> M (6, 6)``; ``bias_forces(q, qd) -> h = C qd + G (6,)``;
    ``gravity_forces(q) -> G (6,)``; ``inverse_dynamics(q, qd, qdd) -> M qdd + h``;
    ``forward_dynamics(q, qd, F) -> qdd = M^-1 (J^T F - h)``;
    ``fl_forces(q, qd, u) -> F = J^-T (M u + h)``;
    ``dynamics_terms(q, qd) -> (M, h, J)``: the three model terms of the feedback
    linearization in one call, for runtimes that do their own 6 x 6 solves;
    ``measurement(xi) -> y = (s, r, omega_p) (12,)``;
    ``measurement_jacobian(xi) -> dy/dxi (12, 12)``;
    ``fk_newton(s_meas, q0) -> (q, converged, iterations, residual)``;
    ``plant_step(xi, F) -> xi after one sample_time under constant F``;
    ``ekf_step(xi_hat, P, a, y, Q, R, A, B, Phi) -> (xi_hat, P)``: one EKF cycle
    (Algorithm 1): prediction xi- = A xi_hat + B a, P- = Phi P Phi^T + Q, update
    with y (Joseph form);
    ``fl_lqr_control(xi_hat, xi_des, qdd_des, K, F_limits) -> (F, u, u_applied)``:
    u = qdd_des - K (xi_hat - xi_des), F = J^-T (M u + h) saturated to
    F_limits = (min, max), and the acceleration u_applied those F give at xi_hat.

    ``energy(q, qd) -> (kinetic, potential)`` (J) is for tests, not generated.
    """

    params: Params
    leg_lengths: cs.Function
    leg_jacobian: cs.Function
    mass_matrix: cs.Function
    bias_forces: cs.Function
    gravity_forces: cs.Function
    inverse_dynamics: cs.Function
    forward_dynamics: cs.Function
    fl_forces: cs.Function
    dynamics_terms: cs.Function
    measurement: cs.Function
    measurement_jacobian: cs.Function
    fk_newton: cs.Function
    plant_step: cs.Function
    ekf_step: cs.Function
    fl_lqr_control: cs.Function
    energy: cs.Function
    kernels: dict

    #: the functions emitted as C, in the order of the generated file
    GENERATED = ("leg_lengths", "leg_jacobian", "mass_matrix", "bias_forces",
                 "gravity_forces", "inverse_dynamics", "forward_dynamics", "fl_forces",
                 "dynamics_terms", "measurement", "measurement_jacobian", "fk_newton",
                 "plant_step", "ekf_step", "fl_lqr_control")

    def generated_functions(self) -> list[cs.Function]:
        return [getattr(self, name) for name in self.GENERATED]


def build_model(params: Params) -> Model:
    """Build every model function of the platform described by ``params``."""
    p = params
    B = _dm(p.base_joints.T)        # (3, 6) base joints in {B}
    P = _dm(p.platform_joints.T)    # (3, 6) platform joints in {P}
    gvec = _dm([0.0, 0.0, -p.gravity])

    # ---- one leg, in its platform-joint coordinates ----------------------
    b = cs.SX.sym("b", 3)
    qp = cs.SX.sym("qp", 3)
    qpd = cs.SX.sym("qpd", 3)
    qpdd = cs.SX.sym("qpdd", 3)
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
    mom = cs.gradient(t_leg, qpd)
    f_leg = (cs.jtimes(mom, cs.vertcat(qp, qpd), cs.vertcat(qpd, qpdd))
             - cs.gradient(t_leg, qp) + cs.gradient(v_leg, qp))
    leg_id = cs.Function("leg_inverse_dynamics", [b, qp, qpd, qpdd], [f_leg],
                         ["b", "qp", "qpd", "qpdd"], ["f"], {"cse": True})
    leg_mass = cs.Function("leg_mass", [b, qp], [cs.densify(cs.hessian(t_leg, qpd)[0])],
                           ["b", "qp"], ["m"], {"cse": True})
    leg_energy = cs.Function("leg_energy", [b, qp, qpd], [t_leg, v_leg])

    # ---- platform ---------------------------------------------------------
    q = cs.SX.sym("q", NQ)
    qd = cs.SX.sym("qd", NQ)
    qdd = cs.SX.sym("qdd", NQ)
    t, r = q[:3], q[3:]
    R = rotation(r)
    omega = cs.mtimes(R, body_angular_velocity(r, qd[3:]))     # in {B}
    c_world = cs.mtimes(R, _dm(p.platform_com))
    v_com = qd[:3] + cs.cross(omega, c_world)
    w_p = body_angular_velocity(r, qd[3:])
    t_plat = 0.5 * p.platform_mass * cs.dot(v_com, v_com) \
        + 0.5 * cs.dot(w_p, cs.mtimes(_dm(p.platform_inertia), w_p))
    v_plat = -p.platform_mass * cs.dot(gvec, t + c_world)
    xi_sx = cs.vertcat(q, qd)
    tau_plat = (cs.jtimes(cs.gradient(t_plat, qd), xi_sx, cs.vertcat(qd, qdd))
                - cs.gradient(t_plat, q) + cs.gradient(v_plat, q))

    joints = t + cs.mtimes(R, P)                                # (3, 6) q_p of every leg
    joints_d = cs.jtimes(joints, q, qd)
    joints_dd = cs.jtimes(joints_d, xi_sx, cs.vertcat(qd, qdd))
    joint_kin = cs.Function("joint_kinematics", [q, qd, qdd],
                            [joints, joints_d, joints_dd],
                            ["q", "qd", "qdd"], ["qp", "qpd", "qpdd"], {"cse": True})

    # generalized force of the six leg forces at the joints plus the platform's own
    f_joint = cs.SX.sym("f_joint", 3, NLEG)
    # sum_i J_pi^T f_i with J_pi = d q_pi / dq, as a directional derivative
    work = cs.sum2(cs.sum1(joints * f_joint))                   # sum_i q_pi . f_i (f held fixed)
    tau_total = tau_plat + cs.gradient(work, q)
    assemble = cs.Function("assemble_generalized_force", [q, qd, qdd, f_joint], [tau_total],
                           ["q", "qd", "qdd", "f_joint"], ["tau"], {"cse": True})

    m_legs = cs.SX.sym("m_legs", 3, 3 * NLEG)
    m_total = cs.hessian(t_plat, qd)[0]
    jp = cs.jacobian(cs.vec(joints), q)                         # (18, 6)
    for i in range(NLEG):
        jpi = jp[3 * i:3 * i + 3, :]
        m_total += cs.mtimes([jpi.T, m_legs[:, 3 * i:3 * i + 3], jpi])
    mass_assemble = cs.Function("assemble_mass_matrix", [q, m_legs], [cs.densify(m_total)],
                                ["q", "m_legs"], ["M"], {"cse": True})
    joint_pos = cs.Function("joint_positions", [q], [joints], ["q"], ["qp"], {"cse": True})

    # ---- leg lengths, Jacobian, measurement (pure SX) ---------------------
    s_all = cs.sqrt(cs.sum1((joints - B) ** 2)).T               # (6,)
    J = cs.jacobian(s_all, q)
    leg_lengths = cs.Function(PREFIX + "leg_lengths", [q], [s_all], ["q"], ["s"], {"cse": True})
    leg_jacobian = cs.Function(PREFIX + "leg_jacobian", [q], [cs.densify(J)], ["q"], ["J"], {"cse": True})
    xi = cs.SX.sym("xi", NX)
    y = cs.vertcat(leg_lengths(xi[:6]), xi[3:6], body_angular_velocity(xi[3:6], xi[9:12]))
    measurement = cs.Function(PREFIX + "measurement", [xi], [y], ["xi"], ["y"], {"cse": True})
    measurement_jacobian = cs.Function(PREFIX + "measurement_jacobian", [xi],
                                       [cs.densify(cs.jacobian(y, xi))], ["xi"], ["dy_dxi"],
                                       {"cse": True})

    # solve kernels (dense, SX): J^T F = tau and M qdd = rhs
    a66 = cs.SX.sym("A", 6, 6)
    b6 = cs.SX.sym("b", 6)
    spd_solve = cs.Function("spd_solve", [a66, b6], [_cholesky_solve(a66, b6)],
                            ["A", "b"], ["x"], {"cse": True})
    gen_solve = cs.Function("dense_solve", [a66, b6], [cs.solve(a66, b6)],
                            ["A", "b"], ["x"], {"cse": True})

    # ---- MX compositions: kernels called per leg, code emitted once -------
    qm = cs.MX.sym("q", NQ)
    qdm = cs.MX.sym("qd", NQ)
    um = cs.MX.sym("u", NQ)
    Fm = cs.MX.sym("F", NLEG)
    leg_id_map = leg_id.map(NLEG, "serial")
    leg_mass_map = leg_mass.map(NLEG, "serial")
    Bm = cs.MX(B)

    def tau_of(qv, qdv, qddv):
        kp, kpd, kpdd = joint_kin(qv, qdv, qddv)
        return assemble(qv, qdv, qddv, leg_id_map(Bm, kp, kpd, kpdd))

    def mass_of(qv):
        return mass_assemble(qv, leg_mass_map(Bm, joint_pos(qv)))

    zero6 = cs.MX.zeros(NQ)
    mass_matrix = cs.Function(PREFIX + "mass_matrix", [qm], [mass_of(qm)], ["q"], ["M"])
    bias_forces = cs.Function(PREFIX + "bias_forces", [qm, qdm], [tau_of(qm, qdm, zero6)],
                              ["q", "qd"], ["h"])
    gravity_forces = cs.Function(PREFIX + "gravity_forces", [qm], [tau_of(qm, zero6, zero6)],
                                 ["q"], ["G"])
    inverse_dynamics = cs.Function(PREFIX + "inverse_dynamics", [qm, qdm, um], [tau_of(qm, qdm, um)],
                                   ["q", "qd", "qdd"], ["tau"])
    rhs = cs.mtimes(leg_jacobian(qm).T, Fm) - tau_of(qm, qdm, zero6)
    forward_dynamics = cs.Function(PREFIX + "forward_dynamics", [qm, qdm, Fm],
                                   [spd_solve(mass_of(qm), rhs)],
                                   ["q", "qd", "F"], ["qdd"])
    fl_forces = cs.Function(PREFIX + "fl_forces", [qm, qdm, um],
                            [gen_solve(leg_jacobian(qm).T, tau_of(qm, qdm, um))],
                            ["q", "qd", "u"], ["F"])
    # expanded to one SX graph with common subexpressions shared between M, h
    # and J: the C runtime calls it every sample, and it runs 1.7x faster so
    dt_mx = cs.Function("dynamics_terms_mx", [qm, qdm],
                        [mass_of(qm), tau_of(qm, qdm, zero6), leg_jacobian(qm)]).expand()
    dynamics_terms = cs.Function(PREFIX + "dynamics_terms", dt_mx.sx_in(),
                                 dt_mx.call(dt_mx.sx_in()), ["q", "qd"], ["M", "h", "J"],
                                 {"cse": True})

    # ---- plant step: RK4 under constant F ---------------------------------
    h = p.sample_time / p.plant_substeps
    xim = cs.MX.sym("xi", NX)

    def f_ode(x):
        return cs.vertcat(x[6:], forward_dynamics(x[:6], x[6:], Fm))

    k1 = f_ode(xim)
    k2 = f_ode(xim + h / 2 * k1)
    k3 = f_ode(xim + h / 2 * k2)
    k4 = f_ode(xim + h * k3)
    rk4 = cs.Function("rk4_substep", [xim, Fm], [xim + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])
    x_acc = xim
    substep = rk4.fold(p.plant_substeps) if p.plant_substeps > 1 else None
    if substep is not None:
        # fold repeats the sub-step as a loop in C; F is the same every sub-step
        x_acc = substep(xim, cs.repmat(Fm, 1, p.plant_substeps))[:, -1]
    else:
        x_acc = rk4(xim, Fm)
    plant_step = cs.Function(PREFIX + "plant_step", [xim, Fm], [x_acc], ["xi", "F"], ["xi_next"])

    # ---- forward kinematics: frozen-after-convergence Newton, unrolled as a loop
    s_meas = cs.SX.sym("s_meas", NLEG)
    z = cs.SX.sym("z", NQ + 1)                   # (q, iterations so far)
    res = leg_lengths(z[:6]) - s_meas
    r_inf = _max_abs(res)
    active = r_inf > p.fk_tolerance
    dq = gen_solve(leg_jacobian(z[:6]), res)
    z_next = cs.vertcat(cs.if_else(active, z[:6] - dq, z[:6]), z[6] + active)
    newton = cs.Function("fk_newton_iteration", [z, s_meas], [z_next], {"cse": True})
    s_m = cs.MX.sym("s_meas", NLEG)
    q0 = cs.MX.sym("q0", NQ)
    z_fin = newton.fold(p.fk_max_iterations)(cs.vertcat(q0, 0), cs.repmat(s_m, 1, p.fk_max_iterations))
    z_fin = z_fin[:, -1]
    resid = _max_abs(leg_lengths(z_fin[:6]) - s_m)
    fk_newton = cs.Function(PREFIX + "fk_newton", [s_m, q0],
                            [z_fin[:6], resid <= p.fk_tolerance, z_fin[6], resid],
                            ["s_meas", "q0"], ["q", "converged", "iterations", "residual"])

    # ---- one EKF cycle (Algorithm 1): predict with a linear model, update with y.
    # x- = A x + B a,  P- = Phi P Phi^T + Q  (eq. 23 with A = Phi = A_d, B = B_d,
    # a = u); then eq. 22, 24, 25 with the Joseph form. MX with matrix
    # products and a linear solve: loops in C rather than 20k lines.
    xh = cs.MX.sym("xi_hat", NX)
    Pm = cs.MX.sym("P", NX, NX)
    a_prev = cs.MX.sym("a", NQ)
    y_meas = cs.MX.sym("y", NY)
    Qn = cs.MX.sym("Q", NX, NX)
    Rn = cs.MX.sym("R", NY, NY)
    A_pred = cs.MX.sym("A", NX, NX)
    B_pred = cs.MX.sym("B", NX, NQ)
    Phi = cs.MX.sym("Phi", NX, NX)
    x_pred = cs.mtimes(A_pred, xh) + cs.mtimes(B_pred, a_prev)
    P_pred = cs.mtimes([Phi, Pm, Phi.T]) + Qn
    P_pred = 0.5 * (P_pred + P_pred.T)
    H = measurement_jacobian(x_pred)
    HP = cs.mtimes(H, P_pred)
    S = cs.mtimes(HP, H.T) + Rn
    Kg = cs.solve(S, HP, "ldl").T                                # K = P H^T S^-1, S SPD
    x_upd = x_pred + cs.mtimes(Kg, y_meas - measurement(x_pred))
    IKH = cs.DM.eye(NX) - cs.mtimes(Kg, H)
    P_upd = cs.mtimes([IKH, P_pred, IKH.T]) + cs.mtimes([Kg, Rn, Kg.T])   # Joseph form
    P_upd = 0.5 * (P_upd + P_upd.T)
    ekf_step = cs.Function(PREFIX + "ekf_step",
                           [xh, Pm, a_prev, y_meas, Qn, Rn, A_pred, B_pred, Phi],
                           [x_upd, cs.densify(P_upd)],
                           ["xi_hat", "P", "a", "y", "Q", "R", "A", "B", "Phi"],
                           ["xi_hat_next", "P_next"])

    # ---- feedback linearization with LQR at the estimate, saturated
    xh_m = cs.MX.sym("xi_hat", NX)
    xdes_m = cs.MX.sym("xi_des", NX)
    qdd_des_m = cs.MX.sym("qdd_des", NQ)
    K_m = cs.MX.sym("K", NQ, NX)
    lim_m = cs.MX.sym("F_limits", 2)
    u_cmd = qdd_des_m - cs.mtimes(K_m, xh_m - xdes_m)
    F_cmd = fl_forces(xh_m[:NQ], xh_m[NQ:], u_cmd)
    F_sat = cs.fmin(cs.fmax(F_cmd, lim_m[0]), lim_m[1])
    u_applied = forward_dynamics(xh_m[:NQ], xh_m[NQ:], F_sat)
    fl_lqr_control = cs.Function(PREFIX + "fl_lqr_control",
                                 [xh_m, xdes_m, qdd_des_m, K_m, lim_m],
                                 [F_sat, u_cmd, u_applied],
                                 ["xi_hat", "xi_des", "qdd_des", "K", "F_limits"],
                                 ["F", "u", "u_applied"])

    # ---- energy for tests ---------------------------------------------------
    t_legs, v_legs = 0, 0
    for i in range(NLEG):
        ti, vi = leg_energy(B[:, i], joints[:, i], joints_d[:, i])
        t_legs += ti
        v_legs += vi
    energy = cs.Function("energy", [q, qd], [t_plat + t_legs, v_plat + v_legs],
                         ["q", "qd"], ["kinetic", "potential"])

    kernels = dict(leg_inverse_dynamics=leg_id, leg_mass=leg_mass, joint_kinematics=joint_kin,
                   assemble_generalized_force=assemble, assemble_mass_matrix=mass_assemble,
                   joint_positions=joint_pos, spd_solve=spd_solve, dense_solve=gen_solve,
                   rk4_substep=rk4, fk_newton_iteration=newton)
    return Model(params=p, leg_lengths=leg_lengths, leg_jacobian=leg_jacobian,
                 mass_matrix=mass_matrix, bias_forces=bias_forces,
                 gravity_forces=gravity_forces, inverse_dynamics=inverse_dynamics,
                 forward_dynamics=forward_dynamics, fl_forces=fl_forces,
                 dynamics_terms=dynamics_terms,
                 measurement=measurement, measurement_jacobian=measurement_jacobian,
                 fk_newton=fk_newton, plant_step=plant_step, ekf_step=ekf_step,
                 fl_lqr_control=fl_lqr_control, energy=energy, kernels=kernels)
