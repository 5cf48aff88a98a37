"""The structured EKF step of both runtimes against a plain dense EKF written
out here in numpy: the algorithm before the structure was exploited (dense
Phi P Phi^T + Q with Phi, Q interpolated entry by entry, and the sequential
Joseph form (I - k h) P (I - k h)^T + r k k^T per channel on the dense
Jacobian). Random states and covariances, several steps in a row so that
every block of P (the disturbance's, the gyro bias's, the cross terms) is
populated; then the
covariance over a long faulty run, and the symmetric update at an extreme
ratio of prior to measurement variance."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import random_pose
from runtime_py.reference import controller as pyctl
from runtime_py.reference import ekf
from runtime_py.native.c_controller import CController
from modelgen.model import BIAS, EFF, NB, NE, NEF
from runtime_py.sim.backends import CompiledBackend


def _tuning(c: dict, mode: str):
    """A(z), B(z) (22, 22), (22, 6), Phi(z), Q(z) as functions; R's diagonal; P0; gate; K."""
    if mode == "paper":
        a, q, b = c["STEWART_EKF_PAPER_A"], c["STEWART_EKF_PAPER_PROCESS_NOISE"], c["STEWART_EKF_PAPER_B"]
        return (lambda z: a, lambda z: b, lambda z: a, lambda z: q,
                np.diag(c["STEWART_EKF_PAPER_MEASUREMENT_NOISE"]),
                c["STEWART_EKF_PAPER_INITIAL_COVARIANCE"], 0.0, c["STEWART_LQR_PAPER_GAIN"])
    hs = c["STEWART_EKF_SCHEDULE_HEIGHTS"]

    def interpolated(table, n=NE, m=None):   # each entry linear in z, clamped at the ends
        return lambda z: np.array([np.interp(z, hs, row) for row in table]).reshape(
            (n, n if m is None else m), order="F")
    psi = interpolated(c["STEWART_EKF_MEAN_STEP_SCHEDULE"], 12)

    def a_of(z):                  # x-[:12] = x[:12] + Psi (qd, a + d), d- = d, b- = b
        a = np.eye(NE)
        a[:12, 6:18] += psi(z)
        return a
    return (a_of, lambda z: np.vstack([psi(z)[:, 6:], np.zeros((NE - 12, 6))]),
            interpolated(c["STEWART_EKF_PHI_SCHEDULE"]),
            interpolated(c["STEWART_EKF_Q_SCHEDULE"]), np.diag(c["STEWART_EKF_MEASUREMENT_NOISE"]),
            c["STEWART_EKF_INITIAL_COVARIANCE"], float(c["STEWART_EKF_GATE_SIGMA"]),
            c["STEWART_LQR_GAIN"], interpolated(c["STEWART_EKF_FORCE_INPUT_SCHEDULE"], 12, NEF))


def dense_ekf(compiled, tuning, x, P, a, y, forces):
    """One cycle of the plain EKF: (x (NE,), P (NE, NE), gated channels). The
    gyro channels read omega_p + b, b = x[BIAS:]; Phi's e columns are the
    force inputs times the forces commanded over the sample: written out here."""
    A, B, phi, q, r, _, gate = tuning[:7]
    xp = A(x[2]) @ x + B(x[2]) @ a
    Phi = phi(x[2])
    if len(tuning) > 8:                    # the default filter: the e columns
        Phi[:12, EFF:EFF + NEF] = tuning[8](x[2]) * forces[None, :]
    Pn = Phi @ P @ Phi.T + q(x[2])
    H = np.hstack([compiled.measurement_jacobian(xp[:12]), np.zeros((12, NE - 12))])
    H[9:12, BIAS:BIAS + NB] = np.eye(3)
    nu0 = y - compiled.measurement(xp[:12])
    nu0[9:12] -= xp[BIAS:BIAS + NB]
    nu0[6:9] = (nu0[6:9] + np.pi) % (2 * np.pi) - np.pi
    xn, gated = xp.copy(), []
    for i in range(12):
        h = H[i]
        nu = nu0[i] - h @ (xn - xp)
        s = h @ Pn @ h + r[i]
        if gate > 0 and nu * nu > gate * gate * s:
            gated.append(i)
            continue
        k = Pn @ h / s
        xn = xn + k * nu
        i_kh = np.eye(NE) - np.outer(k, h)
        Pn = i_kh @ Pn @ i_kh.T + r[i] * np.outer(k, k)
    return xn, Pn, gated


def _random_covariance(rng, p0_diag):
    """SPD (12, 12) with every pair of states correlated, ~10 times P0's scale."""
    s = np.sqrt(10 * p0_diag[:12])
    L = np.tril(rng.normal(size=(12, 12))) + 3 * np.eye(12)
    corr = L @ L.T
    d = 1 / np.sqrt(np.diag(corr))
    return (s * d)[:, None] * corr * (s * d)[None, :]


def _close(actual, desired, what):
    scale = np.abs(desired).max()
    assert np.abs(actual - desired).max() <= 1e-11 * scale, (what, np.abs(actual - desired).max(),
                                                            scale)


@pytest.mark.parametrize("mode", ["default", "paper"])
def test_both_runtimes_equal_the_dense_ekf(mode, params, compiled, host_build, rng):
    """From a random estimate and covariance (set_estimate, so the first
    prediction's acceleration is 0), five samples in a row; each compared with
    one dense cycle from the state the runtime had before it, whose
    acceleration is the law's u at that state (the forces stay unsaturated)."""
    c = compiled.constants
    tuning = _tuning(c, mode)
    K, p0 = tuning[7], tuning[5]
    ref = np.concatenate([params.home_pose, np.zeros(6)])
    z6 = np.zeros(6)
    z10 = np.zeros(NE - 12)
    for trial in range(3):
        xi = np.concatenate([random_pose(rng, params, 0.5), rng.normal(scale=0.05, size=6)])
        P12 = _random_covariance(rng, np.diag(p0) if mode == "default" else np.full(18, 1e-6))
        P12 = 0.5 * (P12 + P12.T)
        ctrl = CController(mode, host_build / "libstewart_controller.so")
        assert ctrl.set_estimate(xi, P12) == 0
        py = pyctl.PythonController(CompiledBackend(compiled), paper=mode == "paper")
        x = np.concatenate([xi, z10])
        P = p0.copy()
        P[:12, :12], P[:12, 12:], P[12:, :12] = P12, 0.0, 0.0
        py.set_estimate(x, P)
        a = np.zeros(6)
        forces = np.asarray(c["STEWART_HOME_HOLDING_FORCES"], dtype=float).ravel()   # before any step
        truth = xi + np.concatenate([rng.normal(scale=3e-4, size=6), np.zeros(6)])
        gyro_bias = rng.normal(scale=0.03, size=3)
        for k in range(5):
            y = compiled.measurement(truth) + rng.normal(scale=1e-4, size=12)
            y[9:12] += gyro_bias
            x_ref, P_ref, gated = dense_ekf(compiled, tuning, x, P, a, y, forces)
            assert not gated
            status, F = ctrl.step(y, params.home_pose, z6, z6)
            assert status == 0 and np.all(np.abs(F) < params.max_force)
            forces = F.copy()                          # commanded over the next sample
            x_c = np.concatenate([ctrl.estimate(), ctrl.disturbance(), ctrl.leg_effectiveness(),
                                  ctrl.gyro_bias()])
            P_c = ctrl.estimator_covariance()
            py_status, _ = py.step(y, params.home_pose, z6, z6)
            assert py_status == 0
            for name, xa, Pa in (("C", x_c, P_c), ("Python", py.x, py.P)):
                _close(xa, x_ref, f"{name} estimate, trial {trial} sample {k}")
                for blk in (np.s_[:12, :12], np.s_[12:, :12], np.s_[12:, 12:]):
                    if mode == "default" or blk == np.s_[:12, :12]:
                        _close(Pa[blk], P_ref[blk], f"{name} covariance {blk}, sample {k}")
                assert np.array_equal(Pa, Pa.T)
            # the next prediction's acceleration: u of the law at this estimate
            x, P = x_c, P_c
            u = -K @ (x[:12] - ref)
            a = u - x[12:18] if mode == "default" else u
    if mode == "paper":       # no disturbance or bias state: their block stays exactly 0
        assert not P_c[12:].any() and not P_c[:, 12:].any()
        assert not ctrl.gyro_bias().any() and not py.gyro_bias().any()
    else:                     # the bias moved towards the gyro's
        assert np.all(ctrl.gyro_bias() * gyro_bias > 0)


def _spd(P):
    return np.array_equal(P, P.T) and np.linalg.eigvalsh(P).min() > 0


@pytest.mark.slow
def test_covariance_spd_and_symmetric_every_sample_of_a_faulty_run(params, compiled,
                                                                   host_build):
    """The C covariance through 1,500 samples of dancing with 5x the sensor
    noise, an IMU dropout, stuck and spiking channels and lost legs: exactly
    symmetric and positive definite after every sample the estimator ran."""
    from runtime_py.sim.faults import schedule
    from runtime_py.sim.scenarios import Reference, dancing
    from runtime_py.sim.loop import simulate
    from runtime_py.sim.options import SimOptions

    n = 1500
    d = dancing()
    ref = Reference(d.name, d.t[:n], d.q_des[:n], d.qd_des[:n], d.qdd_des[:n], d.xi0)
    specs = ["noise-scale,value=5", "imu-dropout,t=2,d=2", "set,channel=wy,value=4,t=6,d=1",
             "encoder-spike,t=8,leg=2,value=0.03", "encoder-dropout,leg=4,t=10,d=0.5"]
    specs += [f"encoder-dropout,leg={leg},t=12,d=0.4" for leg in range(1, 7)]
    log = simulate(ref, params, CompiledBackend(compiled), SimOptions(seed=3),
                   faults=schedule(specs, n, params.sample_time))
    c = CController("default", host_build / "libstewart_controller.so")
    seen = set()
    for k in range(log.t.size):
        status, _ = c.step(log.y[k], log.q_des[k], log.qd_des[k], log.qdd_des[k])
        seen.add(status)
        if status not in (pyctl.ERR_FORWARD_KINEMATICS, pyctl.WARN_ESTIMATE_LOST, pyctl.ERR_NUMERIC):
            assert _spd(c.estimator_covariance()), k
    assert {0, pyctl.WARN_MEASUREMENT_NONFINITE, pyctl.WARN_ESTIMATE_LOST, pyctl.WARN_REINITIALIZED,
            pyctl.WARN_GATED} <= seen


def test_symmetric_update_at_an_extreme_variance_ratio(model, rng):
    """One channel whose prior variance along h exceeds its noise 1e12 times
    (P's condition number 1e10): the generated channel kernel's P - g g^T is
    exactly symmetric, positive definite, and the Joseph form's result to
    rounding (numpy, dense)."""
    kernel = model.kernels["ekf_channel_update"]
    Q, _ = np.linalg.qr(rng.normal(size=(NE, NE)))
    P = Q @ np.diag(np.logspace(0, -10, NE)) @ Q.T
    P = 0.5 * (P + P.T)
    h = rng.normal(size=NE)
    h[12:] = 0.0
    hph = h @ P @ h
    r = 1e-12 * hph
    x = rng.normal(size=NE)
    out = kernel(x, P, x, h, 1e-3, r, 1.0, 0.0)
    P_new = np.array(out[1])
    assert float(out[2]) == 1.0
    k = P @ h / (hph + r)
    i_kh = np.eye(NE) - np.outer(k, h)
    joseph = i_kh @ P @ i_kh.T + r * np.outer(k, k)
    assert np.array_equal(P_new, P_new.T)
    assert np.linalg.eigvalsh(P_new).min() > 0
    # agreement relative to each entry's own scale sqrt(P_ii P_jj)
    scale = np.sqrt(np.outer(np.diag(P), np.diag(P)))
    assert (np.abs(P_new - joseph) / scale).max() < 1e-10
    # the variance along h collapsed to about r, as it should
    assert abs(h @ P_new @ h - r * hph / (hph + r)) < 1e-3 * r


@pytest.mark.parametrize("speed", [(0.05, 0, 0, 0, 0, 0), (0, 0.03, 0.02, 0.2, 0, -0.1)])
@pytest.mark.parametrize("extra_force, factor", [(0.0, 20), (0.3, 3)])
def test_the_mean_prediction_follows_the_moving_platform(params, compiled, speed, extra_force,
                                                          factor):
    """Over one sample of a moving platform under constant forces, the mean
    prediction against the motion integrated here (DOP853 on the generated
    forward dynamics): the scheduled step x + Psi (qd, a) is closer in velocity
    than the zero-order hold q + dt qd + dt^2/2 a, qd + dt a, which misses the
    change of the acceleration as the platform moves
    (modelgen.control_design.physical_ekf_tuning): 20 times under the holding
    forces Psi linearizes at, 3 times 0.3 N away from them."""
    from scipy.integrate import solve_ivp

    tuning, _ = ekf.loop_constants(compiled.constants, paper=False)
    dt = params.sample_time
    q = params.home_pose.copy()
    q[2] = 0.37                                    # between two scheduled heights
    xi = np.concatenate([q, speed])
    F = np.asarray(compiled.constants["STEWART_HOME_HOLDING_FORCES"]) + extra_force
    a = np.asarray(compiled.forward_dynamics(q, xi[6:], F)).ravel()
    truth = solve_ivp(lambda t, s: np.concatenate(
        [s[6:], np.asarray(compiled.forward_dynamics(s[:6], s[6:], F)).ravel()]),
        (0.0, dt), xi, method="DOP853", rtol=1e-13, atol=1e-16).y[:, -1]
    x = np.concatenate([xi, np.zeros(NE - 12)])
    a_psi, b_psi = ekf.mean_prediction(tuning, q[2])
    psi_err = np.abs((a_psi @ x + b_psi @ a)[:12] - truth)
    zoh_err = np.abs((tuning.mean_transition @ x + tuning.input_matrix @ a)[:12] - truth)
    assert zoh_err[6:].max() > 1e-6                 # the effect is there to be caught
    print(f"velocity error: Psi {psi_err[6:].max():.3g}, zero-order hold {zoh_err[6:].max():.3g}")
    assert psi_err[6:].max() < zoh_err[6:].max() / factor, (psi_err, zoh_err)
    assert psi_err[:6].max() <= zoh_err[:6].max()


def test_the_disturbance_walks_at_its_translation_and_rotation_rates():
    """Q's d block at every scheduled height (and the unscheduled one) is
    diag(sigma_t^2 x3, sigma_r^2 x3) dt with the rates read here from the
    parameter file itself: d's translation at ``disturbance_rate_std``, its
    rotation at ``rotational_disturbance_rate_std`` (a centre of mass off
    needs the faster rotation: test_fault_tolerance's combined mismatch), and
    no correlation between d's coordinates or with the other states."""
    import tomllib
    from pathlib import Path

    from modelgen.model import ND
    from runtime_py.native.compiled import read_constants

    repo = Path(__file__).resolve().parent.parent
    raw = tomllib.loads((repo / "modelgen" / "default_params.toml").read_text())
    est, dt = raw["estimation"], raw["simulation"]["sample_time"]
    want = np.array([est["disturbance_rate_std"]] * 3
                    + [est["rotational_disturbance_rate_std"]] * 3) ** 2 * dt
    assert want[3] > 10 * want[0]                  # the shipped rotation walks faster
    c = read_constants(repo / "generated")
    schedule = np.asarray(c["STEWART_EKF_Q_SCHEDULE"]).reshape(NE * NE, -1, order="F")
    tables = [c["STEWART_EKF_PROCESS_NOISE"]] + [schedule[:, k] for k in range(schedule.shape[1])]
    assert len(tables) == 1 + c["STEWART_EKF_SCHEDULE_N"]
    for q in tables:
        q = np.asarray(q).reshape(NE, NE, order="F")
        d = slice(12, 12 + ND)
        np.testing.assert_allclose(np.diag(q[d, d]), want, rtol=1e-12)
        off = q[d].copy()
        off[:, d] = off[:, d] - np.diag(np.diag(q[d, d]))
        assert np.all(off == 0.0)
