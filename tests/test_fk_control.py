"""Forward kinematics round trip, the plant step, and the linear designs."""
import numpy as np
import scipy.linalg

from modelgen.control_design import ekf_prediction_matrices, lqr_gain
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


def test_plant_step_matches_fine_integration(compiled, params, rng):
    """One sample under constant F against RK4 with 50 sub-steps in numpy."""
    q = random_pose(rng, params)
    qd = rng.normal(scale=0.3, size=6)
    F = compiled.fl_forces(q, qd, rng.normal(size=6))
    xi = np.concatenate([q, qd])
    x = xi.copy()
    n = 50
    h = params.sample_time / n

    def f(x):
        return np.concatenate([x[6:], compiled.forward_dynamics(x[:6], x[6:], F)])
    for _ in range(n):
        k1 = f(x); k2 = f(x + h / 2 * k1); k3 = f(x + h / 2 * k2); k4 = f(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    np.testing.assert_allclose(compiled.plant_step(xi, F), x, rtol=0, atol=1e-10)


def test_lqr_gain_solves_riccati_and_matches_closed_form(params):
    K = lqr_gain(params)
    A = np.zeros((12, 12)); A[:6, 6:] = np.eye(6)
    B = np.zeros((12, 6)); B[6:] = np.eye(6)
    N, O = params.state_weight, params.input_weight
    D = scipy.linalg.solve_continuous_are(A, B, N, O)
    np.testing.assert_allclose(K, np.linalg.solve(O, B.T @ D), atol=1e-10)
    # per axis, for diagonal N and O: Kp = sqrt(Nq/O), Kd = sqrt(Nqd/O + 2 Kp)
    nq, nqd, o = np.diag(N)[:6], np.diag(N)[6:], np.diag(O)
    kp = np.sqrt(nq / o)
    kd = np.sqrt(nqd / o + 2 * kp)
    np.testing.assert_allclose(np.diag(K[:, :6]), kp, rtol=1e-10)
    np.testing.assert_allclose(np.diag(K[:, 6:]), kd, rtol=1e-10)
    np.testing.assert_allclose(kp[[0, 2, 5]], [1.732, 0.707, 4.472], atol=5e-4)
    np.testing.assert_allclose(kd[[0, 2, 5]], [1.940, 1.231, 3.308], atol=5e-4)


def test_ekf_matrices(params):
    Ad, Bd = ekf_prediction_matrices(params)
    dt = params.sample_time
    x, u = np.arange(12.0), np.arange(6.0) + 1
    np.testing.assert_allclose(Ad @ x + Bd @ u, np.concatenate([x[:6] + dt * x[6:], x[6:] + dt * u]))
