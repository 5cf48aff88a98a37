"""Closed-form references for the loop, independent of the nonlinear model.

- :func:`linear_sampled_loop`: under exact feedback linearization the platform
  is the double integrator qdd = u; sampled with a zero-order hold it is
  xi+ = A xi + B u with A = [[I, dt I], [0, I]], B = [[dt^2/2 I], [dt I]].
  The loop u = qdd_des - K (xi - xi_des) (or without qdd_des) is then linear.
- :func:`paper_dancing_readings`: the paper's loop on "dancing" under the
  readings of its reference velocity that the project's notes list.
- :func:`closed_loop_spectral_radius`: stability of the full loop (plant,
  sensors, EKF, estimate-based feedback linearization) linearized at hover,
  by central differences of the generated functions.
"""
from __future__ import annotations

import numpy as np

from modelgen.control_design import lqr_gain, zoh_double_integrator

from .scenarios import Reference, dancing


def linear_sampled_loop(reference: Reference, K: np.ndarray, dt: float, feedforward: bool,
                        qd_des_in_law: np.ndarray | None = None) -> np.ndarray:
    """(N, 12) states of the sampled double-integrator loop from ``reference.xi0``.

    ``qd_des_in_law`` replaces the reference velocity inside the control law
    (the metric is the caller's business).
    """
    a, b = zoh_double_integrator(dt)
    qd_law = reference.qd_des if qd_des_in_law is None else qd_des_in_law
    xi_des = np.hstack([reference.q_des, qd_law])
    xi = np.array(reference.xi0, dtype=float)
    out = np.empty((reference.t.size, 12))
    for k in range(reference.t.size):
        out[k] = xi
        u = (reference.qdd_des[k] if feedforward else 0.0) - K @ (xi - xi_des[k])
        xi = a @ xi + b @ u
    return out


def paper_dancing_readings(params) -> dict[str, float]:
    """e_t at the end of "dancing" for the paper's law u = -K (xi - xi_des), no noise."""
    dt = params.sample_time
    ref = dancing(dt)
    K = lqr_gain(params, paper=True)
    xi_des = ref.xi_des

    def final(states, metric_des):
        return float(np.linalg.norm(states[-1] - metric_des[-1]))
    printed = ref.qd_des.copy()
    printed[:, 2] = 0.4                               # eq. (27) as printed
    zero = np.zeros_like(ref.qd_des)
    erratum = linear_sampled_loop(ref, K, dt, False)
    as_printed = linear_sampled_loop(ref, K, dt, False, printed)
    regulated = linear_sampled_loop(ref, K, dt, False, zero)
    return {
        "qd_des as erratum 6 (zd_des = 0)": final(erratum, xi_des),
        "qd_des as printed (zd_des = 0.4)": final(as_printed, np.hstack([ref.q_des, printed])),
        "qd_des = 0 in the law and the metric": final(regulated, np.hstack([ref.q_des, zero])),
        "qd_des = 0 in the law, true qd_des in the metric": final(regulated, xi_des),
        "erratum-6 reference plus feed-forward": final(
            linear_sampled_loop(ref, lqr_gain(params, paper=True), dt, True), xi_des),
    }


def steady_state_covariance(compiled, tuning, xi: np.ndarray, steps: int = 3000) -> np.ndarray:
    """The EKF's covariance after ``steps`` cycles at a fixed state (12 x 12)."""
    ekf = compiled.ekf_step
    args = (tuning.process_noise, tuning.measurement_noise, tuning.mean_transition,
            tuning.input_matrix, tuning.transition)
    P = tuning.initial_covariance.copy()
    y = compiled.measurement(xi)
    for _ in range(steps):
        _, P = ekf(xi, P, np.zeros(6), y, *args)
    return P


def closed_loop_spectral_radius(params, compiled, paper: bool, model=None) -> float:
    """Largest |eigenvalue| of the sampled closed loop linearized at hover (z = 0.4 m).

    The loop state is (xi_k, xi_hat_{k-1}, a_{k-1}) (30,); the EKF gain is
    frozen at its steady state, as for a linear analysis. Above 1: unstable.
    """
    from .sim import loop_constants

    tuning, K = loop_constants(compiled.constants, paper)
    xi_d = np.concatenate([params.home_pose, np.zeros(6)])
    xi_d[2] = 0.4
    P = steady_state_covariance(compiled, tuning, xi_d)
    args = (tuning.process_noise, tuning.measurement_noise, tuning.mean_transition,
            tuning.input_matrix, tuning.transition)
    no_limits = np.array([-np.inf, np.inf])

    def step(z):
        xi, xi_hat, a = z[:12], z[12:24], z[24:]
        y = compiled.measurement(xi)
        xi_hat2, _ = compiled.ekf_step(xi_hat, P, a, y, *args)
        F, u, u_applied = compiled.fl_lqr_control(xi_hat2, xi_d, np.zeros(6), K, no_limits)
        return np.concatenate([compiled.plant_step(xi, F), xi_hat2, u if paper else u_applied])

    z0 = np.concatenate([xi_d, xi_d, np.zeros(6)])
    h = 1e-7
    jac = np.stack([(step(z0 + h * e) - step(z0 - h * e)) / (2 * h) for e in np.eye(30)], axis=1)
    return float(np.abs(np.linalg.eigvals(jac)).max())
