"""Linear designs on the feedback-linearized platform: LQR gain and EKF matrices.

Under exact feedback linearization the platform is the double integrator
qdd = u (eq. 16): A = [[0, I6], [0, 0]], B = [[0], [I6]] (12 x 12, 12 x 6).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as cs
import numpy as np

from . import exact
from .model import BIAS, EFF, NB, ND, NE, NEF, build_model
from .params import Params


def double_integrator(nq: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """Continuous double integrator (A (2nq, 2nq), B (2nq, nq))."""
    a = np.zeros((2 * nq, 2 * nq))
    a[:nq, nq:] = np.eye(nq)
    b = np.zeros((2 * nq, nq))
    b[nq:, :] = np.eye(nq)
    return a, b


def lqr_gain(params: Params, paper: bool = False) -> np.ndarray:
    """Continuous LQR gain K (6, 12) of the double integrator with N, O (eq. 19):
    the default loop's weights, or the paper's with ``paper=True``. Computed in
    exact arithmetic (:func:`modelgen.exact.lqr`): the same bits on every CPU.
    """
    a, b = double_integrator()
    n, o = ((params.paper_state_weight, params.paper_input_weight) if paper
            else (params.state_weight, params.input_weight))
    return exact.lqr(a, b, n, o)


def zoh_double_integrator(dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold sampling of qdd = u over dt: A (12, 12) =
    [[I, dt I], [0, I]], B (12, 6) = [[dt^2/2 I], [dt I]]."""
    a = np.eye(12)
    a[:6, 6:] = dt * np.eye(6)
    b = np.vstack([0.5 * dt ** 2 * np.eye(6), dt * np.eye(6)])
    return a, b


def ekf_prediction_matrices(params: Params) -> tuple[np.ndarray, np.ndarray]:
    """Forward-Euler discretization of the double integrator (eq. 21).

    Returns A_d (12, 12) = [[I, dt I], [0, I]] and B_d (12, 6) = [[0], [dt I]].
    """
    dt = params.sample_time
    ad = np.eye(12)
    ad[:6, 6:] = dt * np.eye(6)
    bd = np.zeros((12, 6))
    bd[6:, :] = dt * np.eye(6)
    return ad, bd


#: the estimator state (modelgen.model.NE): xi = (q, qdot) (12), the generalized
#: disturbance acceleration d (6), the legs' effectiveness errors e (6) and the
#: gyro bias b (3)


@dataclass(frozen=True)
class EkfTuning:
    """An EKF design on the estimator state x = (q, qdot, d, e, b) (27,): prediction
    x- = A x + B a, P- = Phi P Phi^T + Q, then the update, one channel at a
    time, with the diagonal measurement noise R; initial covariance P0.

    ``process_noise`` Q, ``initial_covariance`` P0, ``transition`` Phi,
    ``mean_transition`` A (27, 27), ``input_matrix`` B (27, 6),
    ``measurement_noise`` R (12, 12, diagonal). The covariance prediction is
    scheduled over the height z: ``heights`` (n,), ``transitions`` and
    ``process_noises`` (n, 27, 27), interpolated linearly in z and clamped at
    the ends; ``transition`` and ``process_noise`` are their values at the home
    height. ``gate_sigma``: innovation gate in standard deviations (0: none).
    ``disturbance``: whether d, e and the gyro bias b are estimated (off: their
    variances are 0 and they stay 0).
    ``force_inputs`` (n, 12, 6), if given: Phi's d columns times M^-1 J^T at
    each scheduled height, the response of xi over a sample to a constant
    force on each leg; the runtimes fill Phi's e columns with it times
    diag(F_cmd), the forces commanded for the sample (Phi's e columns in
    ``transitions`` are 0: they depend on the forces).
    ``mean_steps`` (n, 12, 12), if given, replaces A and B by the scheduled
    exponential-Euler step x-[:12] = x[:12] + Psi(z) (qd, a + d), d- = d, with
    Psi = the integral of exp(s A_c) over the sample (interpolated as Phi is);
    A and B are then its zero-order-hold limit A_c -> the double integrator.
    ``driven_force_inputs`` (n, 12, 6), if given: the same for driven (P16)
    legs, per unit motor force (the motor side of modelgen.drive): Phi's d
    columns times M^-1 J^T (k0 I + m_r J M^-1 J^T)^-1, the rotor's reflected
    inertia m_r accelerated with the platform (:func:`driven_force_input`);
    the runtimes fill Phi's e columns with it times the duty's motor force per
    unit effectiveness of the sample. ``driven_accelerations`` (n, 6, 6): the
    platform's acceleration per unit motor force itself
    (:func:`driven_force_input`), for the acceleration of the motor force the
    duties add beyond the law's forces (the servo's share).
    """

    process_noise: np.ndarray
    measurement_noise: np.ndarray
    initial_covariance: np.ndarray
    mean_transition: np.ndarray
    input_matrix: np.ndarray
    transition: np.ndarray
    name: str
    heights: np.ndarray
    transitions: np.ndarray
    process_noises: np.ndarray
    gate_sigma: float
    disturbance: bool
    mean_steps: np.ndarray | None = None
    force_inputs: np.ndarray | None = None
    driven_force_inputs: np.ndarray | None = None
    driven_accelerations: np.ndarray | None = None


def driven_force_input(m_inv_jt: np.ndarray, J: np.ndarray, drive) -> np.ndarray:
    """(6, 6) the platform's acceleration per unit motor force at each driven
    leg: a motor force X i accelerates the rotor (m_r, reflected through the
    gear) and, through the screw, the platform; with the leg forces F,
    k F + m_r J M^-1 J^T F = X i (modelgen.drive's elimination, velocity
    terms left out), so q_ddot = M^-1 J^T (k0 I + m_r J M^-1 J^T)^-1 X i. k0
    is the screw's efficiency factor at zero load power (1/eta_d + eta_b) / 2,
    where Newton's method in the drive starts: m_r J M^-1 J^T dominates k
    (``drive.dominance_ratio``), so the choice costs a few per cent."""
    k0 = 0.5 * (1.0 / drive.efficiency_driving + drive.efficiency_backdriven)
    leg_mobility = exact.matmul(J, m_inv_jt)                  # J M^-1 J^T
    screw = drive.reflected_inertia * leg_mobility + k0 * np.eye(NEF)
    # symmetric: M^-1 J^T S^-1 = (S^-1 (M^-1 J^T)^T)^T
    return exact.solve(screw, np.ascontiguousarray(m_inv_jt.T)).T


def _augment(a12: np.ndarray, b12: np.ndarray, disturbance: bool):
    """A (21, 21), B (21, 6) of x = (q, qdot, d, b) from the 12-state A, B: d
    adds to the acceleration as the input does (zero-order hold); d and b are
    constant."""
    a = np.eye(NE)
    a[:12, :12] = a12
    b = np.zeros((NE, 6))
    b[:12] = b12
    if disturbance:
        a[:12, 12:12 + ND] = b12   # q += dt^2/2 d, qd += dt d: d enters like a
    return a, b


#: the share of e's random walk left in its common mode (all legs alike)
COMMON_MODE_WALK = 0.01


def effectiveness_walk(q_e: float) -> np.ndarray:
    """(6, 6) Q of e per sample: q_e in each leg's own direction, but only
    COMMON_MODE_WALK of it in the common mode (all legs alike). At constant
    forces, mostly the platform's weight, all legs stronger by a share is the
    same acceleration as a d along the weight: a full walk there drifts e and
    d apart without bound (leg 4 at 0.7x: e_hat +0.1 on the good legs and
    d_z -1.0 m/s^2 after 60 s); the prior P0 keeps the common mode, so a weak
    leg present from the start is still learnt whole."""
    common = np.full((NEF, NEF), (1.0 - COMMON_MODE_WALK) / NEF)
    return q_e * (np.eye(NEF) - common)


def _embed(m12: np.ndarray, d_block: np.ndarray | float = 0.0, b_block: float = 0.0,
           e_block: np.ndarray | float = 0.0) -> np.ndarray:
    """(NE, NE): m12 for xi, then diag(d_block) (d: (6,) or a scalar times
    I), e_block (6, 6, or a scalar times I: the leg effectiveness e),
    b_block I (the gyro bias b)."""
    out = np.zeros((NE, NE))
    out[:12, :12] = m12
    out[12:12 + ND, 12:12 + ND] = np.diag(np.broadcast_to(np.asarray(d_block, dtype=float), (ND,)))
    out[EFF:EFF + NEF, EFF:EFF + NEF] = e_block * np.eye(NEF) if np.isscalar(e_block) else e_block
    out[BIAS:BIAS + NB, BIAS:BIAS + NB] = b_block * np.eye(NB)
    return out


def paper_ekf_tuning(params: Params) -> EkfTuning:
    """The paper's EKF: forward-Euler double integrator (eq. 21, 23) for the mean
    and the covariance, and its tuning numbers (sec. 5.1) from the parameter
    file; no disturbance state (it stays 0) and no innovation gate."""
    ad, bd = ekf_prediction_matrices(params)
    a, b = _augment(ad, bd, disturbance=False)
    q = _embed(params.process_noise)
    home_z = float(params.home_pose[2])
    return EkfTuning(q, params.measurement_noise, _embed(params.initial_covariance), a, b, a,
                     "paper", np.array([home_z]), a[None], q[None], 0.0, False)


def hover_linearization(params: Params, model=None, pose=None) -> np.ndarray:
    """A_c (12, 12): d(xi_dot)/d(xi) of the platform at rest at ``pose`` (6,)
    (default: the home pose), under the leg forces that hold it there (held
    constant).

    Its block dqdd/dq is the legs' geometric stiffness: legs in compression
    push a displaced platform further (positive entries, an unstable plant),
    which is what an estimate-based feedback linearization leaves uncancelled.
    """

    model = build_model(params) if model is None else model
    xi = cs.MX.sym("xi", 12)
    F = cs.MX.sym("F", 6)
    qdd = model.forward_dynamics(xi[:6], xi[6:], F)
    jac = cs.Function("hover_jacobian", [xi, F], [cs.jacobian(qdd, xi)])
    q0 = params.home_pose if pose is None else np.asarray(pose, dtype=float)
    F0 = np.array(model.fl_forces(q0, np.zeros(6), np.zeros(6))).ravel()
    a = np.zeros((12, 12))
    a[:6, 6:] = np.eye(6)
    a[6:, :] = np.array(jac(np.concatenate([q0, np.zeros(6)]), F0))
    return a


def schedule_heights(params: Params, n: int = 9) -> np.ndarray:
    """(n,) heights z (m) of the level pose (x, y of the home pose) spanning
    where every leg stays 5 mm inside its limits, rounded inward to 1 mm.
    Plain float arithmetic (sqrt is correctly rounded): the same on every CPU."""

    x0, y0 = float(params.home_pose[0]), float(params.home_pose[1])
    lo, hi = -math.inf, math.inf
    for b, p in zip(params.base_joints.tolist(), params.platform_joints.tolist()):
        d2 = (p[0] + x0 - b[0]) ** 2 + (p[1] + y0 - b[1]) ** 2      # horizontal, squared
        smin, smax = params.min_length + 0.005, params.max_length - 0.005
        lo = max(lo, math.sqrt(max(smin * smin - d2, 0.0)))
        hi = min(hi, math.sqrt(max(smax * smax - d2, 0.0)))
    lo, hi = math.ceil(lo * 1000) / 1000, math.floor(hi * 1000) / 1000
    return np.array([lo + (hi - lo) * k / (n - 1) for k in range(n)])


def physical_ekf_tuning(params: Params, model=None, n_heights: int = 9) -> EkfTuning:
    """EKF design derived from the platform and the noise sources it stands for.

    - Mean prediction: from the acceleration a the applied forces give at the
      estimate, plus the disturbance d, the exact step of the linearized
      motion (``mean_steps``): x-[:12] = x[:12] + Psi (qd, a + d), d- = d,
      Psi = the integral of expm(s A_c) over the sample (A_c below; for the
      double integrator it is the zero-order hold A, B: q+ = q + dt qd +
      dt^2/2 (a + d), qd+ = qd + dt (a + d)). Over a sample the
      acceleration changes by A_c's pull on the moving platform (about 29 1/s^2
      times the speed); the zero-order hold above misses dt^2/2 of it in the
      velocity on every sample (at 0.05 m/s, 7e-5 m/s per sample), a bias of
      1.7e-3 m/s after the filter's correction, where its P says 1.5e-3
      (the consistency study's NEES 14-15 for half a second after a step).
    - Covariance prediction: Phi = expm(A_c dt) with A_c the platform's
      linearization at rest at the level pose of height z under its holding
      forces (:func:`hover_linearization`; d enters qdd as a does), scheduled
      over :func:`schedule_heights`: a pose error grows through the legs'
      geometric stiffness (36 1/s^2 at z = 0.32 m, 29 at 0.40 m in x), and the
      filter must know it to stay ahead of it.
    - Process noise: each leg's force is off by white noise of
      ``leg_force_noise_std`` (N), constant over a sample, accelerating the
      platform by M^-1 J^T dF (at each scheduled pose): Q = G (sigma_F^2 M^-1
      J^T J M^-T) G^T with G = [dt^2/2 I; dt I]; d is a random walk of
      ``disturbance_rate_std`` per sqrt(s) in translation and
      ``rotational_disturbance_rate_std`` in rotation: its Q block is
      diag(sigma_d^2) dt.
    - Measurement noise: R = diag(sigma_s^2 (+ quantum^2/12), sigma_r^2, sigma_w^2)
      from the sensor standard deviations.
    - Initial covariance: the pose comes from forward kinematics of noisy leg
      lengths, cov q = sigma_s^2 J^-1 J^-T; the velocity is 0 with
      ``initial_velocity_std``, d is 0 with ``initial_disturbance_std``.
    - Gyro bias b (the body-rate channels read omega_p + b): 0 with
      ``initial_gyro_bias_std``, a random walk of ``gyro_bias_rate_std`` per
      sqrt(s) (Q block sigma_b^2 dt I); it does not drive the motion (Phi's
      and Psi's b columns are zero: the mean step leaves it unchanged).
    - Leg effectiveness e (leg i delivers (1 + e_i) F_cmd_i; the law commands
      F_cmd = F_des / (1 + e_hat), so the expected acceleration is F_des's and
      the mean step is unchanged): 0 with ``initial_leg_effectiveness_std``, a
      random walk of ``leg_effectiveness_rate_std`` per sqrt(s) in each leg's
      own direction, 1 % of it in the common mode (:func:`effectiveness_walk`). Its columns
      of Phi are Phi_d M^-1 J^T diag(F_cmd) (Phi_d: Phi's d columns, the
      response to a constant acceleration): the runtimes form them from
      ``force_inputs`` = Phi_d M^-1 J^T at the scheduled heights and the
      sample's forces. e and d are told apart when the forces change (a
      reference step, gravity's share moving between legs): at constant
      forces the priors split the disturbance between them. With driven
      (P16) legs e scales the duty's effect (a weak bridge channel or
      supply): Phi's e columns are ``driven_force_inputs``
      (:func:`driven_force_input`) times the duty's motor force per unit e.

    Every matrix product, solve and exponential is exact arithmetic rounded
    once (:mod:`modelgen.exact`), so the tuning has the same bits on every CPU.
    """

    model = build_model(params) if model is None else model
    dt = params.sample_time
    A12, B12 = zoh_double_integrator(dt)     # B12 is also the noise input G of the docstring
    A, B = _augment(A12, B12, disturbance=True)
    q_d = params.disturbance_rate_stds ** 2 * dt
    q_b = params.gyro_bias_rate_std ** 2 * dt
    q_e = effectiveness_walk(params.leg_effectiveness_rate_std ** 2 * dt)
    heights = schedule_heights(params, n_heights)
    phis, qs, psis, gfs, gds, gas = _scheduled_prediction(params, model, heights, B12,
                                                          q_d, q_b, q_e)
    var_s = params.leg_length_std ** 2 + params.leg_length_quantum ** 2 / 12
    R = np.diag([var_s] * 6 + [params.euler_angle_std ** 2] * 3 + [params.body_rate_std ** 2] * 3)
    P0 = _initial_covariance(params, model, var_s)
    home = int(np.argmin(np.abs(heights - params.home_pose[2])))
    return EkfTuning(qs[home], R, P0, A, B, phis[home], "physical", heights, np.array(phis),
                     np.array(qs), float(params.innovation_gate_sigma), True, np.array(psis),
                     np.array(gfs), np.array(gds), np.array(gas))


def _scheduled_prediction(params: Params, model, heights: np.ndarray, B12: np.ndarray,
                          q_d, q_b: float, q_e: np.ndarray) -> tuple[list, ...]:
    """The covariance and mean prediction at each scheduled height z (the level
    pose at z): Phi = expm(A_c dt), Q (the legs' force noise through M^-1 J^T,
    then the random walks q_d of d, q_b of b and q_e of e), Psi (the mean
    step), Phi_d M^-1 J^T (the force inputs), the same for driven legs and
    the driven legs' acceleration per unit motor force: six lists, one entry
    per height (:func:`physical_ekf_tuning`)."""
    dt = params.sample_time
    phis, qs, psis, gfs, gds, gas = [], [], [], [], [], []
    for z in heights:
        pose = np.array(params.home_pose, dtype=float)
        pose[2], pose[3:] = z, 0.0
        M = np.array(model.mass_matrix(pose))
        J = np.array(model.leg_jacobian(pose))
        m_inv_jt = exact.solve(M, J.T)           # accelerations per unit leg force
        cov_a = exact.gram(m_inv_jt, params.leg_force_noise_std ** 2)
        qs.append(_embed(exact.congruence(B12, cov_a), q_d, q_b, q_e))
        a_c = np.zeros((NE, NE))
        a_c[:12, :12] = hover_linearization(params, model, pose)
        a_c[6:12, 12:12 + ND] = np.eye(ND)
        phis.append(exact.expm(a_c, dt))
        gfs.append(exact.matmul(phis[-1][:12, 12:12 + ND], m_inv_jt))
        gas.append(driven_force_input(m_inv_jt, J, params.drive))
        gds.append(exact.matmul(phis[-1][:12, 12:12 + ND], gas[-1]))
        psis.append(exact.expm_integral(a_c[:12, :12], dt))   # d- = d: xi's block is all of it
    return phis, qs, psis, gfs, gds, gas


def _initial_covariance(params: Params, model, var_s: float) -> np.ndarray:
    """P0 (NE, NE): the pose from forward kinematics of leg lengths of variance
    ``var_s`` (sigma_s^2 J^-1 J^-T at the home pose), then the priors of the
    velocity, d, the gyro bias and e (:func:`physical_ekf_tuning`)."""
    J0 = np.array(model.leg_jacobian(params.home_pose))
    P0 = np.zeros((NE, NE))
    P0[:6, :6] = exact.gram(exact.solve(J0, np.eye(6)), var_s)
    P0[6:12, 6:12] = params.initial_velocity_std ** 2 * np.eye(6)
    P0[12:12 + ND, 12:12 + ND] = params.initial_disturbance_std ** 2 * np.eye(ND)
    P0[BIAS:BIAS + NB, BIAS:BIAS + NB] = params.initial_gyro_bias_std ** 2 * np.eye(NB)
    P0[EFF:EFF + NEF, EFF:EFF + NEF] = params.initial_leg_effectiveness_std ** 2 * np.eye(NEF)
    return P0
