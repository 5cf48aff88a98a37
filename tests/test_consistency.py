"""NEES and NIS (runtime_py/studies/consistency.py) on a case with a known answer:
a linear Gaussian system whose Kalman filter (written here) is exact, so
NEES ~ chi2(n) and NIS ~ chi2(m); the chi-square band against its closed form;
and the Python controller's innovation() against the batch form of its update."""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from runtime_py.studies import consistency

DT = 0.1


def _double_integrator(q: float):
    """2-D double integrator: F (4, 4), the process noise of white acceleration of
    spectral density q, H (2, 4) reading the positions."""
    i2 = np.eye(2)
    F = np.block([[i2, DT * i2], [0 * i2, i2]])
    Q = q * np.block([[DT ** 3 / 3 * i2, DT ** 2 / 2 * i2], [DT ** 2 / 2 * i2, DT * i2]])
    H = np.hstack([i2, 0 * i2])
    return F, Q, H


def _kalman_runs(n_runs=50, k=200, q_filter_scale=1.0, seed=4):
    """The consistency records of ``n_runs`` runs of the exact filter (or one whose
    Q is ``q_filter_scale`` times the truth's); on odd samples channel 2 is missing."""
    rng = np.random.default_rng(seed)
    F, Q, H = _double_integrator(0.5)
    Qf = Q * q_filter_scale
    R = np.diag([0.04, 0.09])
    P0 = np.diag([1.0, 1.0, 0.25, 0.25])
    lq, lr, l0 = (np.linalg.cholesky(m) for m in (Q, R, P0))
    out = []
    for _ in range(n_runs):
        x = l0 @ rng.standard_normal(4)
        xh, P = np.zeros(4), P0.copy()
        xs, xhs, Ps, nis, dof = [], [], [], [], []
        for j in range(k):
            x = F @ x + lq @ rng.standard_normal(4)
            y = H @ x + lr @ rng.standard_normal(2)
            xh, P = F @ xh, F @ P @ F.T + Qf
            rows = [0] if j % 2 else [0, 1]
            h, r = H[rows], R[np.ix_(rows, rows)]
            nu = y[rows] - h @ xh
            S = h @ P @ h.T + r
            G = P @ h.T @ np.linalg.inv(S)
            xh, P = xh + G @ nu, (np.eye(4) - G @ h) @ P
            xs.append(x), xhs.append(xh), Ps.append(P)
            nis.append(float(nu @ np.linalg.solve(S, nu))), dof.append(len(rows))
        res = SimpleNamespace(xi=np.array(xs), xi_hat=np.array(xhs))
        out.append(consistency.run_record(res, np.array(Ps), np.array(nis), np.array(dof)))
    return out


def test_the_band_is_the_chi_square_quantiles():
    # chi2 with 2 degrees of freedom: P(X <= x) = 1 - exp(-x / 2)
    lo, hi = consistency.chi2_band(2)
    assert lo == pytest.approx(-2 * math.log(0.975), rel=1e-12)
    assert hi == pytest.approx(-2 * math.log(0.025), rel=1e-12)


def test_nees_of_one_sample_is_the_quadratic_form():
    e = np.array([[1.0, 2.0]])
    P = np.array([[[4.0, 1.0], [1.0, 2.0]]])
    # inverse of [[4, 1], [1, 2]] is [[2, -1], [-1, 4]] / 7
    assert consistency.nees(e, P)[0] == pytest.approx((2 - 4 + 16) / 7, rel=1e-14)


def test_an_exact_filter_is_consistent():
    f = consistency.aggregate(_kalman_runs())
    assert f["n_state"] == 4 and f["runs"] == 50 and f["samples"] == 200
    assert f["nees_time"] == pytest.approx(4.0, abs=0.25)
    assert f["nis_time_per_channel"] == pytest.approx(1.0, abs=0.04)
    assert f["nis_channels_mean"] == pytest.approx(1.5)
    lo, hi = consistency.chi2_band(50 * 4)
    assert f["nees_band"] == pytest.approx((lo / 50, hi / 50))
    # about 95 % of the samples inside the bands (correlated in time: some slack)
    assert 0.88 <= f["nees_inside"] <= 0.995
    assert 0.90 <= f["nis_inside"] <= 0.99
    assert f["nees_q_mean"] == pytest.approx(2.0, abs=0.2)
    assert np.allclose(f["state_ratio"], 1.0, atol=0.12)
    assert consistency.verdict(f)
    assert "consistency: PASS" in consistency.report(f)


@pytest.mark.parametrize("scale,too", [(0.05, "sure"), (20.0, "unsure")])
def test_a_mistuned_filter_fails(scale, too):
    f = consistency.aggregate(_kalman_runs(q_filter_scale=scale))
    assert not consistency.verdict(f)
    assert "consistency: FAIL" in consistency.report(f)
    if too == "sure":       # Q too small: the errors exceed what P says
        assert f["nees_time"] > 6 and max(f["state_ratio"]) > 1.5
    else:
        assert f["nees_time"] < 3 and max(f["state_ratio"]) < 0.9 and min(f["state_ratio"]) < 0.5


def test_the_controllers_nis_is_the_batch_form_of_its_update(params, compiled):
    """innovation() after a step = nu^T S^-1 nu of the update linearized at the
    prediction, over the channels it used (one of them dropped here)."""
    from modelgen.model import BIAS, EFF, NB, NEF
    from runtime_py.reference.controller import PythonController
    from runtime_py.reference.ekf import force_columns, mean_prediction, scheduled
    from runtime_py.sim.plants import GeneratedPlant
    from runtime_py.sim.backends import CompiledBackend
    from runtime_py.sim.sensors import sensor_std

    ctrl = PythonController(CompiledBackend(compiled))
    xi0 = np.concatenate([params.home_pose, np.zeros(6)])
    plant = GeneratedPlant(compiled, xi0)
    rng = np.random.default_rng(7)
    q_des = params.home_pose + np.array([0.01, 0, 0.02, 0, 0.02, 0])   # some motion
    for k in range(30):
        y = plant.measure() + rng.standard_normal(12) * sensor_std(params)
        if k == 29:
            y[10] = np.nan                                   # wy dropped
            x, P, a = ctrl.x.copy(), ctrl.P.copy(), ctrl.accel.copy()
            F_prev = ctrl.forces.copy()                      # commanded over the sample
        _, F = ctrl.step(y, q_des, np.zeros(6), np.zeros(6))
        plant.step(F)
        assert k == 0 or ctrl.innovation()[1] == (11 if k == 29 else 12)
    t = ctrl.tuning
    phi, q = scheduled(t, x[2])
    phi = phi.copy()
    # the e columns: the force inputs at x's height times the forces of the sample
    phi[:12, EFF:EFF + NEF] = force_columns(t, x[2], F_prev)
    a_mean, b_mean = mean_prediction(t, x[2])
    x_pred = a_mean @ x + b_mean @ a
    P_pred = phi @ P @ phi.T + q
    used = [i for i in range(12) if i != 10]
    # the gyro rows read the body rates plus the bias b = x[BIAS:] (an independent
    # construction of the filter's measurement model from the plant's)
    gyro_bias = np.zeros((12, 3))
    gyro_bias[9:12] = np.eye(3)
    H = np.hstack([compiled.measurement_jacobian(x_pred[:12]), np.zeros((12, BIAS - 12)),
                   gyro_bias])[used]
    nu = (y - compiled.measurement(x_pred[:12]) - gyro_bias @ x_pred[BIAS:BIAS + NB])[used]
    S = H @ P_pred @ H.T + np.diag(ctrl.r[used])
    nis, m = ctrl.innovation()
    assert m == 11
    assert nis == pytest.approx(float(nu @ np.linalg.solve(S, nu)), rel=1e-9)


def test_the_disturbed_plant_feels_d_as_a_generalized_acceleration(compiled, params):
    """The forces DisturbedPlant passes on accelerate the platform by exactly d
    more than the commanded ones (the generated forward dynamics, not the
    M and J the plant uses), at a tilted moving pose."""
    class Recorder:
        name = "recorder"

        def __init__(self):
            self.state = np.concatenate([params.home_pose + [0.01, -0.02, 0.03, 0.05, -0.04, 0.1],
                                         [0.02, 0.0, -0.01, 0.1, 0.0, 0.05]])
            self.forces = None

        def step(self, forces):
            self.forces = np.array(forces)
    d = np.array([[0.1, -0.2, 0.05, 0.3, -0.1, 0.2]])
    inner = Recorder()
    plant = consistency.DisturbedPlant(inner, compiled, d)
    F = np.asarray(compiled.constants["STEWART_HOME_HOLDING_FORCES"]) + 0.5
    plant.step(F)
    q, qd = inner.state[:6], inner.state[6:]
    extra = (np.asarray(compiled.forward_dynamics(q, qd, inner.forces)).ravel()
             - np.asarray(compiled.forward_dynamics(q, qd, F)).ravel())
    np.testing.assert_allclose(extra, d[0], rtol=1e-9, atol=1e-12)
    assert plant.state is inner.state and "disturbance" in plant.name


def test_the_disturbance_walk_has_the_filters_rate():
    """Increments N(0, rate^2 dt) from 0, the filter's Q_dd = rate^2 dt I."""
    walk = consistency.disturbance_walk(np.random.default_rng(3), 200_001, 0.01, 0.003)
    assert walk.shape == (200_001, 6) and np.all(walk[0] == 0)
    steps = np.diff(walk, axis=0)
    assert np.std(steps) == pytest.approx(0.003 * 0.1, rel=0.01)
    assert abs(np.mean(steps)) < 3e-6


def test_the_disturbance_walk_has_each_coordinates_rate(params):
    """The study's truth walks as the filter's Q_dd: the translation at
    disturbance_rate_std, the rotation at rotational_disturbance_rate_std."""
    rates = params.disturbance_rate_stds
    assert rates.tolist() == [params.disturbance_rate_std] * 3 + [
        params.rotational_disturbance_rate_std] * 3
    walk = consistency.disturbance_walk(np.random.default_rng(4), 100_001, 0.01, rates)
    np.testing.assert_allclose(np.std(np.diff(walk, axis=0), axis=0), rates * 0.1, rtol=0.02)
