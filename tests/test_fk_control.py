"""Forward kinematics round trip, the plant step, and the linear designs."""
import numpy as np
import pytest
import scipy.linalg

from modelgen.control_design import ekf_prediction_matrices, lqr_gain
from modelgen.model import BIAS, EFF, NB, NE, NEF
from conftest import col, random_pose


def test_fk_round_trip(compiled, params, rng):
    """s(q) -> q over random reachable poses from the home pose, to 1e-10."""
    iterations = []
    worst = 0.0
    for _ in range(200):
        q = random_pose(rng, params)
        q_fk, converged, iters, residual = compiled.fk_newton(compiled.leg_lengths(q), params.home_pose)
        assert converged[0] == 1.0 and residual[0] <= params.fk_tolerance
        worst = max(worst, np.abs(q_fk - q).max())
        iterations.append(int(iters[0]))
    assert worst < 1e-10
    print(f"\nFK round trip: 200 poses, worst |q - q_fk| = {worst:.2e}, "
          f"iterations min/mean/max = {min(iterations)}/{np.mean(iterations):.2f}/{max(iterations)}")


def test_fk_reports_failure(compiled, params):
    """Lengths no pose has, and lengths that drive Newton to NaN, are not 'converged'."""
    for s in (np.full(6, 0.02), [0.3, 0.3, 0.3, 0.3, 0.3, 0.9]):
        _, converged, iters, residual = compiled.fk_newton(s, params.home_pose)
        assert converged[0] == 0.0
        assert not residual[0] <= params.fk_tolerance     # large, or NaN
        assert 1 <= iters[0] <= params.fk_max_iterations


def test_plant_step_is_rk4_on_forward_dynamics(compiled, params, rng):
    """One sample under constant F against RK4 in numpy with the parameter
    file's sub-steps on the compiled forward_dynamics (its accuracy against a
    fine integration: tests/test_plant.py)."""
    q = random_pose(rng, params)
    qd = rng.normal(scale=0.3, size=6)
    F = compiled.fl_forces(q, qd, rng.normal(size=6))
    xi = np.concatenate([q, qd])
    x = xi.copy()
    n = params.plant_substeps
    h = params.sample_time / n

    def f(x):
        return np.concatenate([x[6:], compiled.forward_dynamics(x[:6], x[6:], F)])
    for _ in range(n):
        k1 = f(x); k2 = f(x + h / 2 * k1); k3 = f(x + h / 2 * k2); k4 = f(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    np.testing.assert_allclose(compiled.plant_step(xi, F), x, rtol=0, atol=1e-13)


@pytest.mark.parametrize("paper", [False, True])
def test_lqr_gain_solves_riccati_and_matches_closed_form(params, paper):
    K = lqr_gain(params, paper=paper)
    A = np.zeros((12, 12)); A[:6, 6:] = np.eye(6)
    B = np.zeros((12, 6)); B[6:] = np.eye(6)
    N, O = ((params.paper_state_weight, params.paper_input_weight) if paper
            else (params.state_weight, params.input_weight))
    D = scipy.linalg.solve_continuous_are(A, B, N, O)
    np.testing.assert_allclose(K, np.linalg.solve(O, B.T @ D), atol=1e-10)
    # per axis, for diagonal N and O: Kp = sqrt(Nq/O), Kd = sqrt(Nqd/O + 2 Kp)
    nq, nqd, o = np.diag(N)[:6], np.diag(N)[6:], np.diag(O)
    kp = np.sqrt(nq / o)
    kd = np.sqrt(nqd / o + 2 * kp)
    np.testing.assert_allclose(np.diag(K[:, :6]), kp, rtol=1e-10)
    np.testing.assert_allclose(np.diag(K[:, 6:]), kd, rtol=1e-10)
    if paper:   # the notes' figures for the paper's weights
        np.testing.assert_allclose(kp[[0, 2, 5]], [1.732, 0.707, 4.472], atol=5e-4)
        np.testing.assert_allclose(kd[[0, 2, 5]], [1.940, 1.231, 3.308], atol=5e-4)


def test_ekf_matrices(params):
    Ad, Bd = ekf_prediction_matrices(params)
    dt = params.sample_time
    x, u = np.arange(12.0), np.arange(6.0) + 1
    np.testing.assert_allclose(Ad @ x + Bd @ u, np.concatenate([x[:6] + dt * x[6:], x[6:] + dt * u]))


def _batch_update(compiled, x_pred, P_pred, y, R, used):
    """Algorithm 1's update written out in numpy, the batch form over the used
    channels: K = P H^T (H P H^T + R)^-1 and the Joseph form."""
    H = np.hstack([compiled.measurement_jacobian(x_pred[:12]), np.zeros((12, NE - 12))])
    H[9:12, BIAS:BIAS + NB] = np.eye(3)           # the gyro reads omega_p + b
    H = H[used]
    y_pred = compiled.measurement(x_pred[:12])
    y_pred[9:12] += x_pred[BIAS:BIAS + NB]
    Rm = R[np.ix_(used, used)]
    K = P_pred @ H.T @ np.linalg.inv(H @ P_pred @ H.T + Rm)
    x_ref = x_pred + K @ (y - y_pred)[used]
    I_KH = np.eye(NE) - K @ H
    return x_ref, I_KH @ P_pred @ I_KH.T + K @ Rm @ K.T


def test_ekf_step_matches_numpy_algorithm(compiled, params, rng):
    """The generated cycle (the structured prediction, then one channel at a
    time) equals the dense prediction and the batch update (Joseph form) in
    numpy over the used channels, with a channel dropped and an outlier gated."""
    for trial in range(6):
        xi = np.concatenate([random_pose(rng, params), rng.normal(scale=0.2, size=6)])
        x = np.concatenate([xi, rng.normal(scale=0.1, size=NE - 12)])
        L = rng.normal(size=(NE, NE))
        P = 1e-3 * (L @ L.T) + 1e-4 * np.eye(NE)
        a, y = rng.normal(size=6), compiled.measurement(xi) + 1e-3 * rng.normal(size=12)
        Q, r = np.diag(rng.uniform(1e-6, 1e-4, NE)), rng.uniform(1e-6, 1e-3, 12)
        A = np.eye(NE) + 0.01 * np.eye(NE, k=6)
        A[18:] = np.eye(NE)[18:]
        B = rng.normal(scale=0.01, size=(NE, 6))
        Phi = A + 0.001 * rng.normal(size=(NE, NE))
        Phi[12:] = np.eye(NE)[12:]                # d, e, b random walks: the structure ekf_step uses
        x_pred = A @ x + B @ a
        P_pred = Phi @ P @ Phi.T + Q
        use = np.ones(12)
        gate = 0.0
        if trial >= 2:
            use[trial] = 0.0                      # a dropped channel (its y is anything)
            y[trial] = 1e3
        if trial >= 4:
            gate = 6.0                            # an outlier, 1e4 standard deviations off
            y[9] = compiled.measurement(x_pred[:12])[9] + 1e4 * np.sqrt(r[9] + 1.0)
        x_new, P_new, accepted, gated, nis = compiled.ekf_step(x, P, a, y, use, Q, r, A, B, Phi,
                                                               gate)
        used = (use > 0) & ~(gated > 0)
        assert not gated.any() if trial < 4 else (gated[9] == 1 and gated.sum() == 1)
        np.testing.assert_array_equal(accepted > 0, used)
        x_ref, P_ref = _batch_update(compiled, x_pred, P_pred, y, np.diag(r), used)
        np.testing.assert_allclose(x_new, x_ref, rtol=0, atol=1e-10)
        np.testing.assert_allclose(P_new, P_ref, rtol=1e-8, atol=1e-14)
        np.testing.assert_allclose(P_new, P_new.T, atol=0)
        assert np.linalg.eigvalsh(P_new).min() > 0 and nis > 0


def test_fl_lqr_control_composition(compiled, params, rng):
    K = lqr_gain(params)
    for limits in ([-50.0, 50.0], [-1.0, 1.1]):
        xi_hat = np.concatenate([random_pose(rng, params), rng.normal(scale=0.1, size=6)])
        xi_des = xi_hat + rng.normal(scale=0.02, size=12)
        qdd = rng.normal(size=6)
        F, u, u_applied = compiled.fl_lqr_control(xi_hat, xi_des, qdd, K, np.array(limits))
        np.testing.assert_allclose(u, qdd - K @ (xi_hat - xi_des), atol=1e-13)
        F_free = compiled.fl_forces(xi_hat[:6], xi_hat[6:], u)
        np.testing.assert_allclose(F, np.clip(F_free, *limits), atol=1e-13)
        np.testing.assert_allclose(u_applied, compiled.forward_dynamics(xi_hat[:6], xi_hat[6:], F),
                                   atol=1e-12)
        if np.all((F_free > limits[0]) & (F_free < limits[1])):
            np.testing.assert_allclose(u_applied, u, atol=1e-10)


@pytest.mark.slow
def test_physical_tuning_is_consistent(params, model, compiled):
    from modelgen.control_design import hover_linearization, physical_ekf_tuning
    tun = physical_ekf_tuning(params, model)
    assert np.linalg.eigvalsh(tun.process_noise).min() > -1e-20
    np.testing.assert_allclose(np.diag(tun.measurement_noise)[[0, 6, 9]],
                               [params.leg_length_std ** 2, params.euler_angle_std ** 2,
                                params.body_rate_std ** 2])
    # Phi at each scheduled height against a fine Euler product of the same
    # linearization, the disturbance entering the acceleration
    n = 1000
    for z, phi in zip(tun.heights[::4], tun.transitions[::4]):
        pose = params.home_pose.copy()
        pose[2] = z
        A = np.zeros((NE, NE))
        A[:12, :12] = hover_linearization(params, model, pose)
        A[6:12, 12:18] = np.eye(6)
        step = np.eye(NE) + A * params.sample_time / n
        np.testing.assert_allclose(phi, np.linalg.matrix_power(step, n), rtol=1e-3, atol=1e-6)
    # the gyro bias b = x[BIAS:]: a random walk of gyro_bias_rate_std per sqrt(s)
    # from 0 with initial_gyro_bias_std; the leg effectiveness e = x[EFF:BIAS]
    # likewise with its own keys; uncoupled in Q and P0
    assert NE == 27 and (EFF, BIAS) == (18, 24)
    for q in tun.process_noises:
        np.testing.assert_array_equal(q[BIAS:, BIAS:], np.eye(NB) * (
            params.gyro_bias_rate_std ** 2 * params.sample_time))
        # e's walk: whole across the legs, 1 % of it in the common mode
        q_e = params.leg_effectiveness_rate_std ** 2 * params.sample_time
        ones = np.ones(NEF) / np.sqrt(NEF)
        np.testing.assert_allclose(ones @ q[EFF:BIAS, EFF:BIAS] @ ones, 0.01 * q_e, rtol=1e-12)
        diff = np.array([1.0, -1.0, 0, 0, 0, 0]) / np.sqrt(2)
        np.testing.assert_allclose(diff @ q[EFF:BIAS, EFF:BIAS] @ diff, q_e, rtol=1e-12)
        np.testing.assert_array_equal(q[EFF:BIAS, EFF:BIAS], q[EFF:BIAS, EFF:BIAS].T)
        assert not q[EFF:, :EFF].any() and not q[BIAS:, :BIAS].any()
    p0 = tun.initial_covariance
    np.testing.assert_array_equal(p0[BIAS:, BIAS:], params.initial_gyro_bias_std ** 2 * np.eye(NB))
    np.testing.assert_array_equal(p0[EFF:BIAS, EFF:BIAS],
                                  params.initial_leg_effectiveness_std ** 2 * np.eye(NEF))
    assert not p0[EFF:, :EFF].any() and not p0[BIAS:, :BIAS].any()
    # the force inputs: Phi's d columns times M^-1 J^T at each level pose, from
    # the compiled model's M and J (numpy's solve: an independent computation);
    # Phi's own e columns are 0, left to the runtimes
    for z, phi, gf in zip(tun.heights, tun.transitions, tun.force_inputs):
        pose = params.home_pose.copy()
        pose[2], pose[3:] = z, 0.0
        M, J = np.asarray(compiled.mass_matrix(pose)), np.asarray(compiled.leg_jacobian(pose))
        np.testing.assert_allclose(gf, phi[:12, 12:18] @ np.linalg.solve(M, J.T),
                                   rtol=1e-9, atol=1e-15)
        assert not phi[:12, EFF:].any()
    A = hover_linearization(params, model)
    # the stiffness, by differences of the compiled dynamics: a displaced platform under
    # its holding forces accelerates away (the legs are in compression)
    cm = compiled
    q0, z6 = params.home_pose, np.zeros(6)
    F0 = cm.fl_forces(q0, z6, z6)
    h = 1e-6
    for i in (0, 1, 5):
        dq = h * np.eye(6)[i]
        fd = (cm.forward_dynamics(q0 + dq, z6, F0) - cm.forward_dynamics(q0 - dq, z6, F0)) / (2 * h)
        np.testing.assert_allclose(A[6:, i], fd, atol=1e-6)
        assert fd[i] > 30
