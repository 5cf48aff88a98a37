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
dT/dqd, so M is never formed on the control path. The physics itself (the
kinematics, the energy terms, the driven legs, the RK4 sample) is
:mod:`modelgen.physics`, shared with the parametric plant (:mod:`modelgen.plant`).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import casadi as cs

from . import drive as drv
import numpy as np

from .params import ParameterWarning, Params
from .physics import (NLEG, NQ, NX, PREFIX, body_angular_velocity, cholesky_solve, driven_terms,
                      expand_sx, leg_energy_terms, platform_energy_terms, rk4_plant)
from .ekf_kernels import (channel_gain_function, channel_update_function, downdate_function,
                          parity_residuals_function)
from .fast_sample import fast_law_function, fast_predict_function, fast_update_function
from .plant import build_parametric_plant

NY = 12   # measurement y = (s, r, omega_p)
#: estimator state x = (q, qd, d, e, b) (27,): d the generalized disturbance
#: acceleration (6), e the legs' effectiveness errors (6: leg i delivers 1 + e_i
#: times the force commanded), b the gyro bias (3, rad/s: the IMU's body rates
#: read omega_p + b). The states that move xi (d, e) come first: the C
#: prediction's [F G] is then one block of columns
NE = 27
ND = 6    # disturbance states, x[12:18]
NEF = 6   # leg-effectiveness states, x[18:24]
NB = 3    # gyro bias states, x[24:27]
EFF = NX + ND            # index of e in x
BIAS = EFF + NEF         # index of b in x
NMOVE = BIAS             # the states whose columns of [F G] can be non-zero
GYRO_CHANNELS = (9, 10, 11)   # the body-rate channels of y, read with the bias
#: measurement channels that are angles: their innovations are wrapped to (-pi, pi]
ANGLE_CHANNELS = (6, 7, 8)


def _dm(a):
    return cs.DM(np.asarray(a, dtype=float))


def _max_abs(v):
    """max |v_i|, NaN if any entry is not finite (C's fmax would drop a NaN)."""
    finite = cs.sum1(cs.fabs(v) < cs.inf)
    return cs.if_else(finite == v.numel(), cs.mmax(cs.fabs(v)), float("nan"))


def wrap_angle(v):
    """v wrapped to [-pi, pi): v - 2 pi floor((v + pi) / (2 pi)) (SX or MX)."""
    two_pi = 2 * np.pi
    return v - two_pi * cs.floor((v + np.pi) / two_pi)


def covariance_prediction(P, Phi, Q):
    """P- = Phi P Phi^T + Q (NE, NE) for Phi = [[F, G], [0, I]] (F (12, 12),
    G (12, 15): d, e and b are random walks; the e columns the runtime's, at the forces) and Q = [[Q_x, 0], [0, Q_d]],
    the structure of every tuning (checked by the generator): W = [F G] P (12, 21), then
    P-_xx = W [F G]^T + Q_x (its lower triangle, mirrored: exactly symmetric),
    P-_xd = W[:, 12:], P-_dd = P_dd + Q_d. Works on SX and MX."""
    top = Phi[:NX, :]
    W = cs.mtimes(top, P)
    Pxx = cs.tril2symm(cs.tril(cs.mtimes(W, top.T) + Q[:NX, :NX]))
    Pxd = W[:, NX:]
    Pdd = P[NX:, NX:] + Q[NX:, NX:]
    return cs.vertcat(cs.horzcat(Pxx, Pxd), cs.horzcat(Pxd.T, Pdd))


def ekf_measurement(measurement, x):
    """The EKF's measurement model (12,) on the estimator state x (NE,): the
    sensors' y = (s, r, omega_p) of xi = x[:12], the body rates read with the
    gyro bias b = x[BIAS:BIAS + NB] added (an IMU's rate reads omega_p + b)."""
    y = measurement(x[:NX])
    return cs.vertcat(y[:GYRO_CHANNELS[0]], y[GYRO_CHANNELS[0]:] + x[BIAS:BIAS + NB])


def check_drive_dominance(d: drv.DriveParams, min_eig_jmjt: float) -> float:
    """The drive's dominance ratio (:func:`modelgen.drive.dominance_ratio`;
    ``min_eig_jmjt`` the smallest eigenvalue of J M^-1 J^T at the home pose,
    1/kg); warns (ParameterWarning) below ``drive.DOMINANCE``: the driven
    dynamics' leg forces are then not guaranteed unique, nor Newton's passes
    converged (the drive functions are generated for every platform, so this
    does not refuse one)."""
    ratio = drv.dominance_ratio(d, min_eig_jmjt)
    if not ratio >= drv.DOMINANCE:
        warnings.warn(
            f"actuators: the reflected rotor inertia m_r = {d.reflected_inertia:.4g} kg is "
            f"small next to the platform (m_r lambda_min(J M^-1 J^T) / max d(kF)/dF = "
            f"{ratio:.3g} < {drv.DOMINANCE:g}): the driven dynamics' leg forces may be ill "
            "determined; raise actuators.rotor_inertia or the gear ratio",
            ParameterWarning, stacklevel=3)
    return ratio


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
    ``measurement_and_jacobian(x) -> (y (12,), the structural non-zeros of
    dy/dx row by row (nnz,))``: the EKF's measurement model on the estimator
    state x (NE,) (:func:`ekf_measurement`: the gyro rows read omega_p + b),
    both in one call (each angle's sin and cos
    once), the non-zeros' columns in ``measurement_jacobian_pattern``
    (row_start (13,), column (nnz,)), for the C runtime's sparse update;
    ``control_terms(q, qd, u) -> (tau = M u + h (6,), J (6, 6), s (6,))``: the
    feedback linearization's terms by inverse dynamics (M is never formed) and
    the leg lengths, one call, for the C runtime;
    ``fk_newton(s_meas, q0) -> (q, converged, iterations, residual)``;
    ``plant_step(xi, F) -> xi after one sample_time under constant F``;
    ``ekf_step(x_hat, P, a, y, use, Q, r, A, B, Phi, gate) -> (x_hat, P,
    accepted, gated, nis)``: one EKF cycle (Algorithm 1) on the estimator state
    x = (q, qd, d, e, b) (NE,): prediction x- = A x_hat + B a, P- = Phi P Phi^T + Q,
    then the update one channel at a time (variances r (12,); channels with
    use = 0 are skipped, a channel whose innovation exceeds ``gate`` standard
    deviations is gated; the symmetric form P - (P h^T)(P h^T)^T / s, equal to
    the Joseph form for the optimal gain); Phi must be [[F, G], [0, I]] and Q
    block diagonal (:func:`covariance_prediction`); ``accepted``, ``gated`` (12,) flags and
    the normalized innovation squared of the accepted channels;
    ``ekf_step_sparse``: ``ekf_step`` on the Jacobian rows' non-zeros only (P
    symmetric), the same numbers (the Python controller's fast path);
    ``drift_parity(nu, h, r, kept, watched, min_redundancy) -> (z, posed)``:
    the drift test's parity residuals (:func:`parity_residuals_function`);
    ``fl_lqr_control(xi_hat, xi_des, qdd_des, K, F_limits) -> (F, u, u_applied)``:
    u = qdd_des - K (xi_hat - xi_des), F = J^-T (M u + h) saturated to
    F_limits = (min, max), and the acceleration u_applied those F give at xi_hat.

    The leg drive (``modelgen.drive``, the ``[actuators]`` section):
    ``leg_accel_bias(q, qd) -> Jdot qd (6,)``: leg accelerations at q_ddot = 0;
    ``driven_dynamics(xi, duty) -> (qdd, F, current)``: the platform on P16 legs
    at duties (6,) in [-1, 1]: accelerations, the legs' forces on the platform
    (N, end stops included) and the motor currents (A);
    ``plant_step_driven(xi, duty) -> xi after one sample_time`` under constant
    duties (RK4, ``actuators.plant_substeps`` sub-steps);
    ``pot_voltage(s) -> v (6,)``: potentiometer voltages, V (noise-free);
    ``duty_for_force(F, s_dot, s_ddot) -> duty (6,)``: the drive inverted, the
    duty that makes each leg push F while moving at s_dot, s_ddot, in [-1, 1].

    The parametric plant (``modelgen.plant``: the physical parameters an input
    vector theta, ``modelgen.plant.plant_parameters``):
    ``plant_step_param(xi, F, theta)``, ``plant_step_driven_param(xi, duty,
    theta)``, ``measurement_param(xi, theta) -> y``.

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
    measurement_and_jacobian: cs.Function
    measurement_jacobian_pattern: tuple
    control_terms: cs.Function
    fk_newton: cs.Function
    plant_step: cs.Function
    ekf_step: cs.Function
    ekf_step_sparse: cs.Function
    drift_parity: cs.Function
    fl_lqr_control: cs.Function
    fast_predict: cs.Function
    fast_update: cs.Function
    fast_law: cs.Function
    leg_accel_bias: cs.Function
    driven_dynamics: cs.Function
    plant_step_driven: cs.Function
    pot_voltage: cs.Function
    duty_for_force: cs.Function
    plant_step_param: cs.Function
    plant_step_driven_param: cs.Function
    measurement_param: cs.Function
    energy: cs.Function
    kernels: dict

    #: the functions emitted as C, in the order of the generated file
    GENERATED = ("leg_lengths", "leg_jacobian", "mass_matrix", "bias_forces",
                 "gravity_forces", "inverse_dynamics", "forward_dynamics", "fl_forces",
                 "dynamics_terms", "measurement", "measurement_jacobian", "fk_newton",
                 "plant_step", "ekf_step", "ekf_step_sparse", "drift_parity",
                 "fl_lqr_control", "fast_predict", "fast_update", "fast_law",
                 "leg_accel_bias", "driven_dynamics", "plant_step_driven", "pot_voltage",
                 "duty_for_force", "plant_step_param", "plant_step_driven_param",
                 "measurement_param", "measurement_and_jacobian", "control_terms")

    def generated_functions(self) -> list[cs.Function]:
        return [getattr(self, name) for name in self.GENERATED]


def build_model(params: Params) -> Model:
    """Build every model function of the platform described by ``params``."""
    p = params
    B = _dm(p.base_joints.T)        # (3, 6) base joints in {B}
    P = _dm(p.platform_joints.T)    # (3, 6) platform joints in {P}
    gvec = _dm([0.0, 0.0, -p.gravity])
    leg = _leg_kernels(p, gvec)
    body = _platform_kernels(p, P, gvec)
    meas = _measurement_functions(B, body)
    # solve kernels (dense, SX): J^T F = tau and M qdd = rhs
    a66 = cs.SX.sym("A", 6, 6)
    b6 = cs.SX.sym("b", 6)
    spd_solve = cs.Function("spd_solve", [a66, b6], [cholesky_solve(a66, b6)],
                            ["A", "b"], ["x"], {"cse": True})
    gen_solve = cs.Function("dense_solve", [a66, b6], [cs.solve(a66, b6)],
                            ["A", "b"], ["x"], {"cse": True})
    dyn = _dynamics_functions(B, leg, body, meas, spd_solve, gen_solve)

    # ---- plant step: RK4 under constant F, around one SX forward dynamics --
    fd_sx = expand_sx(dyn["forward_dynamics"], "forward_dynamics_sx")
    rk4, plant_step = rk4_plant(lambda x, F: fd_sx(x[:NQ], x[NQ:], F), [("F", NLEG)],
                                p.sample_time / p.plant_substeps, p.plant_substeps,
                                "rk4_substep", PREFIX + "plant_step", ["xi", "F"])

    # ---- the platform on driven legs (modelgen.drive) -----------------------
    m0, j0 = (np.array(f(_dm(p.home_pose))) for f in (dyn["mass_matrix"], meas["leg_jacobian"]))
    jmj = j0 @ np.linalg.solve(m0, j0.T)
    check_drive_dominance(p.drive, float(np.linalg.eigvalsh(0.5 * (jmj + jmj.T)).min()))
    driven, rk4d = _driven_functions(p, meas, dyn.pop("dynamics_terms_mx"))

    newton, fk_newton = _forward_kinematics(p, meas, gen_solve)
    channel, ekf_step, ekf_step_sparse, ekf_rows, rows, gains = _ekf_step(meas["measurement"])
    fl_lqr_control = _fl_lqr_control(dyn["fl_forces"], dyn["forward_dynamics"])
    energy = _energy_function(B, leg, body)

    kernels = dict(leg_inverse_dynamics=leg["leg_inverse_dynamics"], leg_mass=leg["leg_mass"],
                   joint_kinematics=body["joint_kinematics"],
                   assemble_generalized_force=body["assemble_generalized_force"],
                   assemble_mass_matrix=body["assemble_mass_matrix"],
                   joint_positions=body["joint_positions"], spd_solve=spd_solve,
                   dense_solve=gen_solve, rk4_substep=rk4, rk4_substep_driven=rk4d,
                   fk_newton_iteration=newton, ekf_channel_update=channel)
    drift_parity = parity_residuals_function(PREFIX + "drift_parity")
    e_slice = slice(EFF, EFF + NEF)
    fast = dict(fast_predict=fast_predict_function(PREFIX + "fast_predict", ekf_rows, ND),
                fast_update=fast_update_function(PREFIX + "fast_update", rows, gains, drift_parity,
                                                 covariance_prediction, ANGLE_CHANNELS, e_slice),
                fast_law=fast_law_function(PREFIX + "fast_law", meas["leg_lengths"],
                                           meas["leg_jacobian"], fl_lqr_control, NE, e_slice,
                                           slice(NX, NX + ND)))
    return Model(params=p, **meas, **dyn, fk_newton=fk_newton, plant_step=plant_step,
                 ekf_step=ekf_step, ekf_step_sparse=ekf_step_sparse, drift_parity=drift_parity,
                 fl_lqr_control=fl_lqr_control, **fast, **driven,
                 **build_parametric_plant(p), energy=energy, kernels=kernels)


def _leg_kernels(p: Params, gvec) -> dict:
    """One leg in its platform-joint coordinates q_p: its Euler-Lagrange force
    (``leg_inverse_dynamics(b, qp, qpd, qpdd) -> f``), its mass matrix in q_p
    (``leg_mass(b, qp) -> m``) and its energy (``leg_energy(b, qp, qpd) ->
    (T, V)``), b its base joint: one shared function for all six legs."""
    b = cs.SX.sym("b", 3)
    qp = cs.SX.sym("qp", 3)
    qpd = cs.SX.sym("qpd", 3)
    qpdd = cs.SX.sym("qpdd", 3)
    t_leg, v_leg = leg_energy_terms(b, qp, qpd, p, gvec)
    mom = cs.gradient(t_leg, qpd)
    f_leg = (cs.jtimes(mom, cs.vertcat(qp, qpd), cs.vertcat(qpd, qpdd))
             - cs.gradient(t_leg, qp) + cs.gradient(v_leg, qp))
    leg_id = cs.Function("leg_inverse_dynamics", [b, qp, qpd, qpdd], [f_leg],
                         ["b", "qp", "qpd", "qpdd"], ["f"], {"cse": True})
    leg_mass = cs.Function("leg_mass", [b, qp], [cs.densify(cs.hessian(t_leg, qpd)[0])],
                           ["b", "qp"], ["m"], {"cse": True})
    leg_energy = cs.Function("leg_energy", [b, qp, qpd], [t_leg, v_leg])
    return dict(leg_inverse_dynamics=leg_id, leg_mass=leg_mass, leg_energy=leg_energy)


def _platform_kernels(p: Params, P, gvec) -> dict:
    """The platform's own Lagrangian and its joints' kinematics, in SX on
    ``q``, ``qd``: its energy ``t_plat``, ``v_plat``, the joints q_p (3, 6)
    ``joints`` and their velocities ``joints_d``, and the kernels the
    compositions call: ``joint_kinematics`` (q_p and its two derivatives),
    ``assemble_generalized_force`` (the platform's tau plus the legs' joint
    forces mapped to q), ``assemble_mass_matrix`` (M from the legs' mass
    matrices in q_p) and ``joint_positions``."""
    q = cs.SX.sym("q", NQ)
    qd = cs.SX.sym("qd", NQ)
    qdd = cs.SX.sym("qdd", NQ)
    t = q[:3]
    t_plat, v_plat, R = platform_energy_terms(q, qd, p.platform_mass, _dm(p.platform_com),
                                              _dm(p.platform_inertia), gvec)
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
    return dict(q=q, qd=qd, t_plat=t_plat, v_plat=v_plat, joints=joints, joints_d=joints_d,
                joint_kinematics=joint_kin, assemble_generalized_force=assemble,
                assemble_mass_matrix=mass_assemble, joint_positions=joint_pos)


def _measurement_functions(B, body: dict) -> dict:
    """Leg lengths, their Jacobian and the sensors' measurement (pure SX):
    the :class:`Model` fields ``leg_lengths``, ``leg_jacobian``,
    ``measurement``, ``measurement_jacobian``, ``measurement_and_jacobian``
    (on the estimator state) and ``measurement_jacobian_pattern``."""
    q, joints = body["q"], body["joints"]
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
    # the EKF's measurement model on the estimator state: the gyro reads the
    # body rates plus its bias b; the Jacobian's non-zeros row by row (those
    # of its transpose, column by column)
    xe = cs.SX.sym("x", NE)
    y_e = ekf_measurement(measurement, xe)
    jac_t = cs.jacobian(y_e, xe).T
    measurement_and_jacobian = cs.Function(
        PREFIX + "measurement_and_jacobian", [xe], [y_e, cs.vertcat(*jac_t.nonzeros())],
        ["x"], ["y", "dy_dx_nz"], {"cse": True})
    jac_pattern = (np.array(jac_t.sparsity().colind()), np.array(jac_t.sparsity().row()))
    return dict(leg_lengths=leg_lengths, leg_jacobian=leg_jacobian, measurement=measurement,
                measurement_jacobian=measurement_jacobian,
                measurement_and_jacobian=measurement_and_jacobian,
                measurement_jacobian_pattern=jac_pattern)


def _dynamics_functions(B, leg: dict, body: dict, meas: dict, spd_solve, gen_solve) -> dict:
    """The dynamics as MX compositions (the kernels called per leg, their code
    emitted once): the :class:`Model` fields ``mass_matrix``, ``bias_forces``,
    ``gravity_forces``, ``inverse_dynamics``, ``forward_dynamics``,
    ``fl_forces``, ``dynamics_terms`` and ``control_terms`` (each expanded to
    one SX graph), and ``dynamics_terms_mx`` (M, h, J) for the driven legs."""
    leg_lengths, leg_jacobian = meas["leg_lengths"], meas["leg_jacobian"]
    joint_kin, assemble = body["joint_kinematics"], body["assemble_generalized_force"]
    mass_assemble, joint_pos = body["assemble_mass_matrix"], body["joint_positions"]
    qm = cs.MX.sym("q", NQ)
    qdm = cs.MX.sym("qd", NQ)
    um = cs.MX.sym("u", NQ)
    Fm = cs.MX.sym("F", NLEG)
    leg_id_map = leg["leg_inverse_dynamics"].map(NLEG, "serial")
    leg_mass_map = leg["leg_mass"].map(NLEG, "serial")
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
    # tau = M u + h as one directional derivative (inverse dynamics), J and s
    # sharing its kinematics: 1640 operations against 2834 for (M, h, J) and s
    ct_mx = cs.Function("control_terms_mx", [qm, qdm, um],
                        [tau_of(qm, qdm, um), leg_jacobian(qm), leg_lengths(qm)]).expand()
    control_terms = cs.Function(PREFIX + "control_terms", ct_mx.sx_in(),
                                ct_mx.call(ct_mx.sx_in()), ["q", "qd", "u"], ["tau", "J", "s"],
                                {"cse": True})
    return dict(mass_matrix=mass_matrix, bias_forces=bias_forces, gravity_forces=gravity_forces,
                inverse_dynamics=inverse_dynamics, forward_dynamics=forward_dynamics,
                fl_forces=fl_forces, dynamics_terms=dynamics_terms, control_terms=control_terms,
                dynamics_terms_mx=dt_mx)


def _driven_functions(p: Params, meas: dict, dt_mx) -> tuple[dict, cs.Function]:
    """The platform on driven legs (:mod:`modelgen.drive`, ``[actuators]``):
    the :class:`Model` fields ``leg_accel_bias``, ``driven_dynamics``,
    ``plant_step_driven``, ``pot_voltage`` and ``duty_for_force``, and the
    RK4 sub-step kernel of the driven plant."""
    dp = p.drive
    leg_lengths, leg_jacobian = meas["leg_lengths"], meas["leg_jacobian"]
    qs, qds = cs.SX.sym("q", NQ), cs.SX.sym("qd", NQ)
    jdot_qd = cs.jtimes(cs.mtimes(leg_jacobian(qs), qds), qs, qds)
    leg_accel_bias = cs.Function(PREFIX + "leg_accel_bias", [qs, qds], [jdot_qd],
                                 ["q", "qd"], ["jdot_qd"], {"cse": True})
    xs = cs.SX.sym("xi", NX)
    duty_s = cs.SX.sym("duty", NLEG)
    q_x, qd_x = xs[:NQ], xs[NQ:]
    M_x, h_x, J_x = dt_mx.call([q_x, qd_x])
    qdd_x, F_legs, cur = driven_terms(qd_x, duty_s, M_x, h_x, J_x, leg_lengths(q_x),
                                      leg_accel_bias(q_x, qd_x), dp, p.min_length, p.max_length)
    driven_dynamics = cs.Function(PREFIX + "driven_dynamics", [xs, duty_s],
                                  [qdd_x, F_legs, cur], ["xi", "duty"],
                                  ["qdd", "F", "current"], {"cse": True})
    rk4d, plant_step_driven = rk4_plant(lambda x, d: driven_dynamics(x, d)[0], [("duty", NLEG)],
                                        p.sample_time / dp.plant_substeps, dp.plant_substeps,
                                        "rk4_substep_driven", PREFIX + "plant_step_driven",
                                        ["xi", "duty"])
    s_in = cs.SX.sym("s", NLEG)
    pot_voltage = cs.Function(PREFIX + "pot_voltage", [s_in], [drv.pot_voltage(dp, s_in)],
                              ["s"], ["v"], {"cse": True})
    f_in, sd_in, sdd_in = (cs.SX.sym(n, NLEG) for n in ("F", "s_dot", "s_ddot"))
    duty_for_force = cs.Function(PREFIX + "duty_for_force", [f_in, sd_in, sdd_in],
                                 [drv.duty_for_force(dp, f_in, sd_in, sdd_in)],
                                 ["F", "s_dot", "s_ddot"], ["duty"], {"cse": True})
    return dict(leg_accel_bias=leg_accel_bias, driven_dynamics=driven_dynamics,
                plant_step_driven=plant_step_driven, pot_voltage=pot_voltage,
                duty_for_force=duty_for_force), rk4d


def _forward_kinematics(p: Params, meas: dict, gen_solve) -> tuple[cs.Function, cs.Function]:
    """Forward kinematics: Newton's iteration on the leg lengths, frozen after
    convergence (its kernel, ``fk_newton_iteration``), unrolled as a fold of
    ``forward_kinematics.max_iterations`` (``fk_newton``)."""
    leg_lengths, leg_jacobian = meas["leg_lengths"], meas["leg_jacobian"]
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
    return newton, fk_newton


def _ekf_step(measurement: cs.Function) -> tuple:
    """One EKF cycle (Algorithm 1): its channel kernel
    (:func:`channel_update_function`), ``ekf_step``, ``ekf_step_sparse`` and
    what :mod:`modelgen.fast_sample` reuses (the measurement model with its
    Jacobian, the rows' non-zero columns, each pattern's gain kernel);
    the same cycle with kernels that skip the structural zeros of each
    channel's Jacobian row (a gain kernel per pattern of non-zero columns and
    one downdate: the same sums in the same order, so the same numbers)."""
    # predict with a linear model, update with y
    # one channel at a time: x- = A x + B a, P- = Phi P Phi^T + Q (eq. 23 with
    # A = Phi = A_d, B = B_d, a = u in the paper's mode; the product on the
    # structure of Phi and Q, covariance_prediction), then eq. 22, 24, 25 per
    # channel (the symmetric form of channel_update_function), skipping unusable
    # and gated channels. MX calling one SX channel kernel: loops in C, not 40k lines.
    channel = channel_update_function(NE)
    xh = cs.MX.sym("x_hat", NE)
    Pm = cs.MX.sym("P", NE, NE)
    a_prev = cs.MX.sym("a", NQ)
    y_meas = cs.MX.sym("y", NY)
    use_m = cs.MX.sym("use", NY)
    Qn = cs.MX.sym("Q", NE, NE)
    r_m = cs.MX.sym("r", NY)
    A_pred = cs.MX.sym("A", NE, NE)
    B_pred = cs.MX.sym("B", NE, NQ)
    Phi = cs.MX.sym("Phi", NE, NE)
    gate_m = cs.MX.sym("gate")
    x_pred = cs.mtimes(A_pred, xh) + cs.mtimes(B_pred, a_prev)
    P_pred = covariance_prediction(Pm, Phi, Qn)
    # d is not measured; b is in the gyro's rows (Jacobian by CasADi, as the rest)
    xe_sym = cs.SX.sym("x", NE)
    jac = cs.jacobian(ekf_measurement(measurement, xe_sym), xe_sym)
    h_fun = cs.Function("ekf_measurement_model", [xe_sym],
                        [ekf_measurement(measurement, xe_sym), cs.densify(jac)], {"cse": True})
    y_pred, H = h_fun(x_pred)
    nu0 = y_meas - y_pred
    nu0 = cs.vertcat(nu0[:ANGLE_CHANNELS[0]], wrap_angle(nu0[ANGLE_CHANNELS[0]:ANGLE_CHANNELS[-1] + 1]),
                     nu0[ANGLE_CHANNELS[-1] + 1:])
    rows = [tuple(int(c) for c in jac[i, :].sparsity().get_col()) for i in range(NY)]
    gains = {cols: channel_gain_function(NE, cols, f"ekf_channel_gain{k}")
             for k, cols in enumerate(dict.fromkeys(rows))}
    inputs = [xh, Pm, a_prev, y_meas, use_m, Qn, r_m, A_pred, B_pred, Phi, gate_m]
    steps = [cs.Function(PREFIX + name, inputs,
                         _channel_updates(channel, gains if name.endswith("sparse") else None,
                                          rows, x_pred, P_pred, H, nu0, r_m, use_m, gate_m),
                         ["x_hat", "P", "a", "y", "use", "Q", "r", "A", "B", "Phi", "gate"],
                         ["x_hat_next", "P_next", "accepted", "gated", "nis"])
             for name in ("ekf_step", "ekf_step_sparse")]
    return channel, *steps, h_fun, rows, gains


def _channel_updates(channel, gains, rows, x_pred, P_pred, H, nu0, r_m, use_m, gate_m) -> list:
    """The twelve channels' updates from (x-, P-), in order: ``channel`` on H's
    dense rows, or (``gains`` not None) ``gains[rows[i]]`` on their non-zeros
    and the shared downdate; the outputs of ``ekf_step``."""
    downdate = downdate_function(NE)
    x_cur, P_cur = x_pred, P_pred
    acc, gat, nis_all = [], [], []
    for i in range(NY):
        terms = (nu0[i], r_m[i], use_m[i], gate_m)
        if gains is not None:
            x_next, g, ai, gi, ni = gains[rows[i]](x_cur, P_cur, x_pred, H[i, list(rows[i])].T,
                                                   *terms)
            x_cur, P_cur = x_next, downdate(P_cur, g)
        else:
            x_cur, P_cur, ai, gi, ni = channel(x_cur, P_cur, x_pred, H[i, :].T, *terms)
        acc.append(ai)
        gat.append(gi)
        nis_all.append(ni)
    return [x_cur, cs.densify(P_cur), cs.vertcat(*acc), cs.vertcat(*gat),
            sum(nis_all[1:], nis_all[0])]


def _fl_lqr_control(fl_forces: cs.Function, forward_dynamics: cs.Function) -> cs.Function:
    """Feedback linearization with LQR at the estimate, saturated:
    ``fl_lqr_control(xi_hat, xi_des, qdd_des, K, F_limits) -> (F, u, u_applied)``."""
    xh_m = cs.MX.sym("xi_hat", NX)
    xdes_m = cs.MX.sym("xi_des", NX)
    qdd_des_m = cs.MX.sym("qdd_des", NQ)
    K_m = cs.MX.sym("K", NQ, NX)
    lim_m = cs.MX.sym("F_limits", 2)
    u_cmd = qdd_des_m - cs.mtimes(K_m, xh_m - xdes_m)
    F_cmd = fl_forces(xh_m[:NQ], xh_m[NQ:], u_cmd)
    F_sat = cs.fmin(cs.fmax(F_cmd, lim_m[0]), lim_m[1])
    u_applied = forward_dynamics(xh_m[:NQ], xh_m[NQ:], F_sat)
    return cs.Function(PREFIX + "fl_lqr_control",
                       [xh_m, xdes_m, qdd_des_m, K_m, lim_m],
                       [F_sat, u_cmd, u_applied],
                       ["xi_hat", "xi_des", "qdd_des", "K", "F_limits"],
                       ["F", "u", "u_applied"])


def _energy_function(B, leg: dict, body: dict) -> cs.Function:
    """``energy(q, qd) -> (kinetic, potential)`` of the platform and its legs
    (for tests, not generated)."""
    t_legs, v_legs = 0, 0
    for i in range(NLEG):
        ti, vi = leg["leg_energy"](B[:, i], body["joints"][:, i], body["joints_d"][:, i])
        t_legs += ti
        v_legs += vi
    return cs.Function("energy", [body["q"], body["qd"]],
                       [body["t_plat"] + t_legs, body["v_plat"] + v_legs],
                       ["q", "qd"], ["kinetic", "potential"])
