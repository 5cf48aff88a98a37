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
- :func:`paper_stability_thresholds`: how far each of three quantities must
  move from the paper's values for that spectral radius to fall to 1.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from modelgen.control_design import NE, lqr_gain, zoh_double_integrator
from modelgen.model import EFF, NEF

from runtime_py.reference.ekf import mean_prediction, scheduled, loop_constants
from runtime_py.sim.scenarios import Reference, dancing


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


def ekf_arguments(tuning, z: float) -> tuple:
    """The constant inputs of the generated ``ekf_step`` after (x, P, a, y):
    every channel used, the tuning's Q, R, A, B and Phi at height z, no gate
    (a linear analysis)."""

    phi, q = scheduled(tuning, z)
    return (np.ones(12), q, np.diag(tuning.measurement_noise), *mean_prediction(tuning, z),
            phi, 0.0)


def steady_state_covariance(compiled, tuning, xi: np.ndarray, steps: int = 3000) -> np.ndarray:
    """The EKF's covariance after ``steps`` cycles at a fixed state, (NE x NE)
    for the estimator's state x = (xi, d, e, b)."""
    args = ekf_arguments(tuning, xi[2])
    P = tuning.initial_covariance.copy()
    y = compiled.measurement(xi)
    x = np.concatenate([xi, np.zeros(NE - 12)])
    for _ in range(steps):
        P = compiled.ekf_step(x, P, np.zeros(6), y, *args)[1]
    return P


def _central_jacobian(f, z0: np.ndarray, h: float = 1e-7) -> np.ndarray:
    """(m, n) Jacobian of f: R^n -> R^m at z0 by central differences."""
    return np.stack([(f(z0 + h * e) - f(z0 - h * e)) / (2 * h) for e in np.eye(z0.size)], axis=1)


def closed_loop_spectral_radius(params, compiled, paper: bool, model=None, tuning=None,
                                stiffness_scale: float = 1.0) -> float:
    """Largest |eigenvalue| of the sampled closed loop linearized at hover (z = 0.4 m).

    The loop state is (xi_k, x_hat_{k-1}, a_{k-1}), x_hat the estimator's
    state; the EKF gain is frozen at its steady state, as for a linear
    analysis. Above 1: unstable. The leg effectiveness e is held at 0: its
    columns of Phi are the forces over the sample (the scheduled Phi this
    analysis steps has them 0) and the law's 1 / (1 + e) is not linearized,
    so e's rows and columns of the loop's Jacobian are exactly the identity
    and 0 (six eigenvalues 1 that belong to no mode of the loop; at a fixed
    operating point e and d explain the same accelerations).
    ``tuning`` replaces the mode's EKF tuning. ``stiffness_scale`` s scales
    the platform's own state dependence under constant forces (the plant
    step's Jacobian beyond the double integrator's, i.e. the legs' geometric
    stiffness) in the plant and, consistently, in the linearization's
    cancellation of it (dF/dxi_hat at K = 0): a platform s times as stiff.
    """

    mode_tuning, K = loop_constants(compiled.constants, paper)
    tuning = mode_tuning if tuning is None else tuning
    xi_d = np.concatenate([params.home_pose, np.zeros(6)])
    xi_d[2] = 0.4
    P = steady_state_covariance(compiled, tuning, xi_d)
    args = ekf_arguments(tuning, xi_d[2])
    no_limits = np.array([-np.inf, np.inf])
    zeros6 = np.zeros(6)
    F0 = compiled.fl_lqr_control(xi_d, xi_d, zeros6, K, no_limits)[0]
    # the parts that stiffness_scale removes (0 at s = 1): linear in the deviation
    plant_extra = (1.0 - stiffness_scale) * (
        _central_jacobian(lambda x: compiled.plant_step(x, F0), xi_d)
        - zoh_double_integrator(params.sample_time)[0])
    cancel_extra = (1.0 - stiffness_scale) * _central_jacobian(
        lambda x: compiled.fl_lqr_control(x, xi_d, zeros6, 0 * K, no_limits)[0], xi_d)

    def step(z):
        xi, x_hat, a = z[:12], z[12:12 + NE], z[12 + NE:]
        y = compiled.measurement(xi)
        x_hat2 = compiled.ekf_step(x_hat, P, a, y, *args)[0]
        if not tuning.disturbance:
            x_hat2[12:] = 0.0      # not estimated: no (marginal) mode of its own
        x_hat2[EFF:EFF + NEF] = 0.0   # e: held (the docstring)
        F, u, u_applied = compiled.fl_lqr_control(x_hat2[:12], xi_d, -x_hat2[12:18], K, no_limits)
        F = F - cancel_extra @ (x_hat2[:12] - xi_d)
        xi_next = compiled.plant_step(xi, F) - plant_extra @ (xi - xi_d)
        return np.concatenate([xi_next, x_hat2, u if paper else u_applied])

    z0 = np.concatenate([xi_d, xi_d, np.zeros(NE - 12 + 6)])
    return float(np.abs(np.linalg.eigvals(_central_jacobian(step, z0))).max())


def _scaled_tuning(tuning, which: str, value: float):
    """The tuning with the leg-length entries of R (``which="R_legs"``) or the
    velocity entries of Q (``"Q_velocities"``) set to ``value``."""
    if which == "R_legs":
        r = tuning.measurement_noise.copy()
        r[range(6), range(6)] = value
        return dataclasses.replace(tuning, measurement_noise=r)
    q = tuning.process_noise.copy()
    q[range(6, 12), range(6, 12)] = value
    return dataclasses.replace(tuning, process_noise=q, process_noises=q[None])


def _bisect_unit_radius(radius, lo: float, hi: float, rel_tol: float = 2e-3) -> float:
    """The point in [lo, hi] where radius(x) crosses 1 (radius(lo) - 1 and
    radius(hi) - 1 of opposite signs), by bisection to ``rel_tol``."""
    below_at_lo = radius(lo) < 1.0
    if below_at_lo == (radius(hi) < 1.0):
        raise ValueError(f"no stability boundary between {lo} and {hi}")
    while hi - lo > rel_tol * hi:
        mid = 0.5 * (lo + hi)
        if (radius(mid) < 1.0) == below_at_lo:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def paper_stability_thresholds(params, compiled) -> dict[str, float]:
    """Where the paper's loop (at hover) becomes stable, one quantity at a time.

    Returns ``R_legs`` (m^2: measurement noise entries of the leg lengths,
    stable below; the paper's 10), ``Q_velocities`` (process noise entries of
    the velocities, stable above; the paper's 5) and ``stiffness_scale``
    (stable below; 1 = this platform).
    """

    tuning, _ = loop_constants(compiled.constants, paper=True)

    def with_tuning(which):
        return lambda v: closed_loop_spectral_radius(
            params, compiled, True, tuning=_scaled_tuning(tuning, which, v))
    return {
        "R_legs": _bisect_unit_radius(with_tuning("R_legs"), 1.0, 10.0),
        "Q_velocities": _bisect_unit_radius(with_tuning("Q_velocities"), 5.0, 100.0),
        "stiffness_scale": _bisect_unit_radius(
            lambda s: closed_loop_spectral_radius(params, compiled, True, stiffness_scale=s),
            0.0, 1.0),
    }
