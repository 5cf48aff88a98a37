"""Kinematics against independent numpy computations and finite differences."""
import numpy as np
import casadi as cs

from modelgen.physics import body_angular_velocity, euler_rates_to_body, rotation
from conftest import col, random_pose


def rx(a):
    return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])


def ry(a):
    return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])


def rz(a):
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])


def R_of(r):
    return np.array(cs.DM(rotation(cs.DM(r))))


def test_rotation_is_zyx_and_orthogonal(rng):
    for _ in range(50):
        r = rng.uniform(-np.pi, np.pi, 3)
        R = R_of(r)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
        assert abs(np.linalg.det(R) - 1) < 1e-14
        np.testing.assert_allclose(R, rz(r[2]) @ ry(r[1]) @ rx(r[0]), atol=1e-15)


def test_body_rates_from_rotation_derivative(rng):
    """[omega_p]x = R^T dR/dt, with dR/dt by central differences (checks eq. 5)."""
    for _ in range(20):
        r = rng.uniform(-1.2, 1.2, 3)
        rd = rng.normal(size=3)
        h = 1e-6
        dR = (R_of(r + h * rd) - R_of(r - h * rd)) / (2 * h)
        W = R_of(r).T @ dR
        w_fd = np.array([W[2, 1], W[0, 2], W[1, 0]])
        w = col(cs.DM(body_angular_velocity(cs.DM(r), cs.DM(rd))))
        np.testing.assert_allclose(w, w_fd, atol=1e-9)
        np.testing.assert_allclose(W, -W.T, atol=1e-9)


def leg_lengths_direct(params, q):
    """s_i = |t + R p_i - b_i| with R from elementary rotations."""
    R = rz(q[5]) @ ry(q[4]) @ rx(q[3])
    return np.array([np.linalg.norm(q[:3] + R @ params.platform_joints[i] - params.base_joints[i])
                     for i in range(6)])


def test_home_leg_lengths_match_notes(compiled, params):
    np.testing.assert_allclose(compiled.leg_lengths(params.home_pose), 0.32841996, atol=5e-9)
    np.testing.assert_allclose(compiled.leg_lengths([0, 0, 0.4, 0, 0, 0]), 0.40676734, atol=5e-9)


def test_leg_lengths_against_numpy(model, params, rng):
    for _ in range(50):
        q = random_pose(rng, params)
        np.testing.assert_allclose(col(model.leg_lengths(q)), leg_lengths_direct(params, q),
                                   rtol=0, atol=1e-15)


def central_jacobian(fun, x, h=1e-6):
    x = np.asarray(x, dtype=float)
    cols = []
    for j in range(x.size):
        e = np.zeros_like(x)
        e[j] = h
        cols.append((fun(x + e) - fun(x - e)) / (2 * h))
    return np.stack(cols, axis=1)


def test_leg_jacobian_against_finite_differences(model, params, rng):
    for _ in range(30):
        q = random_pose(rng, params)
        J = np.array(model.leg_jacobian(q))
        J_fd = central_jacobian(lambda x: leg_lengths_direct(params, x), q)
        np.testing.assert_allclose(J, J_fd, rtol=0, atol=1e-9)


def measurement_direct(params, xi):
    q, qd = xi[:6], xi[6:]
    phi, theta = q[3], q[4]
    E = np.array([[1, 0, -np.sin(theta)],
                  [0, np.cos(phi), np.cos(theta) * np.sin(phi)],
                  [0, -np.sin(phi), np.cos(theta) * np.cos(phi)]])
    return np.concatenate([leg_lengths_direct(params, q), q[3:], E @ qd[3:]])


def test_measurement_and_jacobian_against_finite_differences(model, params, rng):
    for _ in range(30):
        xi = np.concatenate([random_pose(rng, params), rng.normal(scale=0.5, size=6)])
        np.testing.assert_allclose(col(model.measurement(xi)), measurement_direct(params, xi),
                                   atol=1e-15)
        G = np.array(model.measurement_jacobian(xi))
        G_fd = central_jacobian(lambda x: measurement_direct(params, x), xi)
        np.testing.assert_allclose(G, G_fd, rtol=0, atol=1e-8)
