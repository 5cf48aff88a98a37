"""Linear designs on the feedback-linearized platform: LQR gain and EKF matrices.

Under exact feedback linearization the platform is the double integrator
qdd = u (eq. 16): A = [[0, I6], [0, 0]], B = [[0], [I6]] (12 x 12, 12 x 6).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import exact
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


@dataclass(frozen=True)
class EkfTuning:
    """An EKF design: prediction xi- = A xi + B a, P- = Phi P Phi^T + Q, then the
    update with measurement noise R; initial covariance P0.

    ``process_noise`` Q, ``measurement_noise`` R, ``initial_covariance`` P0,
    ``transition`` Phi, ``mean_transition`` A (all 12 x 12), ``input_matrix`` B (12 x 6).
    """

    process_noise: np.ndarray
    measurement_noise: np.ndarray
    initial_covariance: np.ndarray
    mean_transition: np.ndarray
    input_matrix: np.ndarray
    transition: np.ndarray
    name: str


def paper_ekf_tuning(params: Params) -> EkfTuning:
    """The paper's EKF: forward-Euler double integrator (eq. 21, 23) for the mean
    and the covariance, and its tuning numbers (sec. 5.1) from the parameter file."""
    ad, bd = ekf_prediction_matrices(params)
    return EkfTuning(params.process_noise, params.measurement_noise,
                     params.initial_covariance, ad, bd, ad, "paper")


def hover_linearization(params: Params, model=None) -> np.ndarray:
    """A_c (12, 12): d(xi_dot)/d(xi) of the platform at the home pose, at rest,
    under the leg forces that hold it there (held constant).

    Its block dqdd/dq is the legs' geometric stiffness: legs in compression
    push a displaced platform further (positive entries, an unstable plant),
    which is what an estimate-based feedback linearization leaves uncancelled.
    """
    import casadi as cs
    from .model import build_model

    model = build_model(params) if model is None else model
    xi = cs.MX.sym("xi", 12)
    F = cs.MX.sym("F", 6)
    qdd = model.forward_dynamics(xi[:6], xi[6:], F)
    jac = cs.Function("hover_jacobian", [xi, F], [cs.jacobian(qdd, xi)])
    q0 = params.home_pose
    F0 = np.array(model.fl_forces(q0, np.zeros(6), np.zeros(6))).ravel()
    a = np.zeros((12, 12))
    a[:6, 6:] = np.eye(6)
    a[6:, :] = np.array(jac(np.concatenate([q0, np.zeros(6)]), F0))
    return a


def physical_ekf_tuning(params: Params, model=None) -> EkfTuning:
    """EKF design derived from the platform and the noise sources it stands for.

    - Mean prediction: exact zero-order hold of the double integrator under the
      acceleration a the applied forces give at the estimate:
      q+ = q + dt qd + dt^2/2 a, qd+ = qd + dt a.
    - Covariance prediction: Phi = expm(A_c dt) with A_c the platform's
      linearization at the home pose under its holding forces
      (:func:`hover_linearization`): a pose error grows through the legs'
      geometric stiffness, and the filter must know it to stay ahead of it.
    - Process noise: each leg's force is off by white noise of
      ``leg_force_noise_std`` (N), constant over a sample, accelerating the
      platform by M^-1 J^T dF (home pose): Q = G (sigma_F^2 M^-1 J^T J M^-T) G^T
      with G = [dt^2/2 I; dt I].
    - Measurement noise: R = diag(sigma_s^2 (+ quantum^2/12), sigma_r^2, sigma_w^2)
      from the sensor standard deviations.
    - Initial covariance: the pose comes from forward kinematics of noisy leg
      lengths, cov q = sigma_s^2 J^-1 J^-T; the velocity is 0 with
      ``initial_velocity_std``.

    Every matrix product, solve and exponential is exact arithmetic rounded
    once (:mod:`modelgen.exact`), so the tuning has the same bits on every CPU.
    """
    from .model import build_model

    model = build_model(params) if model is None else model
    q0 = params.home_pose
    M = np.array(model.mass_matrix(q0))
    J = np.array(model.leg_jacobian(q0))
    dt = params.sample_time
    A, B = zoh_double_integrator(dt)     # B is also the noise input G of the docstring
    cov_a = exact.gram(exact.solve(M, J.T), params.leg_force_noise_std ** 2)
    Q = exact.congruence(B, cov_a)
    var_s = params.leg_length_std ** 2 + params.leg_length_quantum ** 2 / 12
    R = np.diag([var_s] * 6 + [params.euler_angle_std ** 2] * 3 + [params.body_rate_std ** 2] * 3)
    P0 = np.zeros((12, 12))
    P0[:6, :6] = exact.gram(exact.solve(J, np.eye(6)), var_s)
    P0[6:, 6:] = params.initial_velocity_std ** 2 * np.eye(6)
    Phi = exact.expm(hover_linearization(params, model), dt)
    return EkfTuning(Q, R, P0, A, B, Phi, "physical")
