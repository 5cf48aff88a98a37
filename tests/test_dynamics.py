"""Lagrangian dynamics against independent computations.

- reference values of the project's notes (a MuJoCo multibody model and a
  separate Lagrangian, agreeing to ~1e-15);
- leg energy against its definition from part velocities, in numpy;
- energy conservation of passive motion and the power balance dE/dt = qd.J^T F;
- massless legs against Newton-Euler for a rigid platform with a COM offset;
- statics.
"""
import warnings

import numpy as np
import pytest

import modelgen
from conftest import col, random_pose

ZERO = np.zeros(6)


def test_reference_static_forces(compiled):
    for z, f_ref in ((0.32, 1.17917578), (0.36, 1.16681745), (0.40, 1.15836609)):
        F = compiled.fl_forces([0, 0, z, 0, 0, 0], ZERO, ZERO)
        np.testing.assert_allclose(F, f_ref, rtol=0, atol=5e-9)


def test_reference_forward_dynamics(compiled):
    q = [0.01, -0.02, 0.36, 0.05, -0.04, 0.1]
    qd = [0.1, -0.2, 0.15, 0.5, -0.3, 0.7]
    F = [2, 3, 1.5, 2.5, 1, 3]
    ref = [0.467099412, -1.094230854, 8.376275666, -2.941122027, -11.671594404, 13.573786213]
    np.testing.assert_allclose(compiled.forward_dynamics(q, qd, F), ref, rtol=0, atol=1e-9)


def test_mass_matrix_symmetric_positive_definite(compiled, params, rng):
    for _ in range(50):
        M = compiled.mass_matrix(random_pose(rng, params))
        np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-15)
        assert np.linalg.eigvalsh(M).min() > 0


def test_inverse_and_forward_dynamics_consistent(compiled, params, rng):
    """tau(q, qd, qdd) = M qdd + h, and forward dynamics inverts J^T F = tau."""
    for _ in range(20):
        q = random_pose(rng, params)
        qd, qdd = rng.normal(size=6), rng.normal(size=6)
        M, h = compiled.mass_matrix(q), compiled.bias_forces(q, qd)
        np.testing.assert_allclose(compiled.inverse_dynamics(q, qd, qdd), M @ qdd + h, atol=1e-12)
        np.testing.assert_allclose(compiled.gravity_forces(q), compiled.bias_forces(q, ZERO),
                                   atol=1e-14)
        F = rng.normal(size=6)
        a = compiled.forward_dynamics(q, qd, F)
        J = compiled.leg_jacobian(q)
        np.testing.assert_allclose(M @ a + h, J.T @ F, atol=1e-11)
        np.testing.assert_allclose(compiled.fl_forces(q, qd, a), F, atol=1e-10)


def rotation(r):
    cx, sx, cy, sy, cz, sz = np.cos(r[0]), np.sin(r[0]), np.cos(r[1]), np.sin(r[1]), np.cos(r[2]), np.sin(r[2])
    return (np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
            @ np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
            @ np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]]))


def euler_to_body(r):
    return np.array([[1, 0, -np.sin(r[1])],
                     [0, np.cos(r[0]), np.cos(r[1]) * np.sin(r[0])],
                     [0, -np.sin(r[0]), np.cos(r[1]) * np.cos(r[0])]])


def energy_direct(p, q, qd, complete=True):
    """Kinetic and potential energy from the definitions (notes, erratum 7 and 9)."""
    R, Ep = rotation(q[3:]), euler_to_body(q[3:])
    w_p = Ep @ qd[3:]
    w = R @ w_p
    c = R @ p.platform_com
    v_c = qd[:3] + np.cross(w, c)
    T = 0.5 * p.platform_mass * v_c @ v_c + 0.5 * w_p @ p.platform_inertia @ w_p
    g = np.array([0, 0, -p.gravity])
    V = -p.platform_mass * g @ (q[:3] + c)
    for i in range(6):
        arm = R @ p.platform_joints[i]
        qp = q[:3] + arm
        qpd = qd[:3] + np.cross(w, arm)
        leg = qp - p.base_joints[i]
        s = np.linalg.norm(leg)
        n = leg / s
        nd = (qpd - n * (n @ qpd)) / s
        w_leg = np.cross(n, nd)
        v_top = qpd - p.top_com_distance * nd
        v_bot = p.bottom_com_distance * nd
        T += 0.5 * p.top_mass * v_top @ v_top + 0.5 * (p.top_inertia + p.bottom_inertia) * w_leg @ w_leg
        if complete:
            T += 0.5 * p.bottom_mass * v_bot @ v_bot
        V += -g @ (p.top_mass * (qp - p.top_com_distance * n)
                   + p.bottom_mass * (p.base_joints[i] + p.bottom_com_distance * n))
    return T, V


@pytest.mark.parametrize("energy", ["complete", "paper_b9"])
def test_energy_matches_definition(params, rng, energy):
    p = params.replace(leg_energy=energy, platform_com=np.array([0.01, -0.02, 0.03]))
    model = modelgen.build_model(p)
    for _ in range(20):
        q, qd = random_pose(rng, p), rng.normal(size=6)
        T, V = (float(v) for v in model.energy(q, qd))
        T_ref, V_ref = energy_direct(p, q, qd, complete=(energy == "complete"))
        assert abs(T - T_ref) < 1e-14 * max(1, T_ref)
        assert abs(V - V_ref) < 1e-14 * max(1, abs(V_ref))


def test_paper_b9_option_drops_only_bottom_translation(params):
    """The two leg models differ exactly by the bottom part's translational energy."""
    q, qd = params.home_pose + [0.01, 0.02, 0.03, 0.1, -0.1, 0.2], np.array([0.1, 0.2, -0.3, 0.4, 0.5, -0.6])
    Tc = float(modelgen.build_model(params).energy(q, qd)[0])
    Tb = float(modelgen.build_model(params.replace(leg_energy="paper_b9")).energy(q, qd)[0])
    Tc_ref, _ = energy_direct(params, q, qd, complete=True)
    Tb_ref, _ = energy_direct(params, q, qd, complete=False)
    assert Tc - Tb > 1e-4
    assert abs((Tc - Tb) - (Tc_ref - Tb_ref)) < 1e-15


def total_energy(model, xi):
    T, V = model.energy(xi[:6], xi[6:])
    return float(T) + float(V)


def rk4(compiled, xi, F, h):
    def f(x):
        return np.concatenate([x[6:], compiled.forward_dynamics(x[:6], x[6:], F)])
    k1 = f(xi)
    k2 = f(xi + h / 2 * k1)
    k3 = f(xi + h / 2 * k2)
    k4 = f(xi + h * k3)
    return xi + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def test_passive_motion_conserves_energy(compiled, model, params):
    """F = 0 under gravity for 1 s, thrown up at 4.9 m/s and tumbling; RK4, h = 2.5e-4 s.

    Measured: relative spread of E = T + V over the motion 4.5e-13 at this h
    (1.2e-10 at h = 1e-3, 7.2e-12 at 5e-4: the 4th-order error of RK4, so
    what remains is integration error, not the model). Tolerance 1e-11.
    """
    xi = np.concatenate([params.home_pose, [0.05, -0.05, 4.9, 0.3, -0.2, 0.4]])
    E0 = total_energy(model, xi)
    energies = [E0]
    T0 = float(model.energy(xi[:6], xi[6:])[0])
    T_min = T0
    for _ in range(4000):
        xi = rk4(compiled, xi, ZERO, 2.5e-4)
        energies.append(total_energy(model, xi))
        T_min = min(T_min, float(model.energy(xi[:6], xi[6:])[0]))
    assert T0 - T_min > 0.5 * T0        # kinetic energy really turns into potential
    assert abs(xi[2] - params.home_pose[2]) < 0.1   # and back: it lands near the start
    assert (max(energies) - min(energies)) / abs(E0) < 1e-11


def test_power_balance_with_random_forces(compiled, model, params, rng):
    """dE/dt (central differences along the motion) = qd . J^T F."""
    for _ in range(20):
        q, qd, F = random_pose(rng, params), rng.normal(size=6), rng.normal(scale=3, size=6)
        qdd = compiled.forward_dynamics(q, qd, F)
        xi, xid = np.concatenate([q, qd]), np.concatenate([qd, qdd])
        h = 1e-5
        dE = (total_energy(model, xi + h * xid) - total_energy(model, xi - h * xid)) / (2 * h)
        power = qd @ compiled.leg_jacobian(q).T @ F
        assert abs(dE - power) < 1e-7 * max(1, abs(power))


def test_massless_legs_match_newton_euler(params, rng):
    """Legs of zero mass: the platform is a rigid body under six forces along the legs."""
    p = params.replace(bottom_mass=0.0, top_mass=0.0, bottom_inertia=0.0, top_inertia=0.0,
                       platform_com=np.array([0.01, -0.015, 0.02]))
    model = modelgen.build_model(p)
    g = np.array([0, 0, -p.gravity])
    for _ in range(20):
        q, qd, F = random_pose(rng, p), rng.normal(scale=0.5, size=6), rng.normal(scale=2, size=6)
        R, Ep = rotation(q[3:]), euler_to_body(q[3:])
        w = R @ Ep @ qd[3:]
        c = R @ p.platform_com
        I_w = R @ p.platform_inertia @ R.T
        force, moment = p.platform_mass * g, np.zeros(3)
        for i in range(6):
            arm = R @ p.platform_joints[i]
            leg = q[:3] + arm - p.base_joints[i]
            f = F[i] * leg / np.linalg.norm(leg)
            force += f
            moment += np.cross(arm - c, f)
        a_c = force / p.platform_mass
        alpha = np.linalg.solve(I_w, moment - np.cross(w, I_w @ w))
        tdd = a_c - np.cross(alpha, c) - np.cross(w, np.cross(w, c))
        # alpha = d/dt (R Ep rd) = R Ep rdd + d(R Ep)/dt rd
        h = 1e-6
        r_plus, r_minus = q[3:] + h * qd[3:], q[3:] - h * qd[3:]
        dW = (rotation(r_plus) @ euler_to_body(r_plus) - rotation(r_minus) @ euler_to_body(r_minus)) / (2 * h)
        rdd = np.linalg.solve(R @ Ep, alpha - dW @ qd[3:])
        qdd = col(model.forward_dynamics(q, qd, F))
        np.testing.assert_allclose(qdd, np.concatenate([tdd, rdd]), rtol=1e-7, atol=1e-7)


def test_statics(compiled, params, rng):
    for _ in range(20):
        q = random_pose(rng, params)
        F = compiled.fl_forces(q, ZERO, ZERO)
        np.testing.assert_allclose(compiled.forward_dynamics(q, ZERO, F), ZERO, atol=1e-11)
    F_home = compiled.fl_forces(params.home_pose, ZERO, ZERO)
    # the joints are 3-fold symmetric only to the rounding of their cos and sin
    # (1 ulp), which the solve through J^T amplifies by its condition number
    np.testing.assert_allclose(F_home, F_home[0], rtol=1e-12)
    assert F_home[0] > 0    # the legs push the platform up
