"""The estimator survives sensor faults and model error, in the C runtime and
the Python runtime alike (issue 9): a bad channel costs that channel only,
outliers are gated, a lost estimate is re-initialized, references are
checked, the covariance stays positive definite, and a plant that is not the
controller's model is tracked without a steady-state error."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from runtime_py.reference import controller as pyctl
from runtime_py import contracts
from runtime_py.native.c_controller import CController
from runtime_py.sim.faults import schedule
from runtime_py.report.metrics import errors
from runtime_py.sim.scenarios import Reference, dancing, step
from runtime_py.sim.plants import ParametricPlant
from runtime_py.sim.backends import CompiledBackend
from runtime_py.sim.loop import simulate
from runtime_py.sim.options import SimOptions

REPO = Path(__file__).resolve().parent.parent
R_T = 0.02


def _controllers(compiled, host_build, mode="default"):
    lib = host_build / "libstewart_controller.so"
    return (pyctl.PythonController(CompiledBackend(compiled), paper=mode == "paper"),
            CController(mode, lib))


def _clean_log(params, compiled, n=700):
    ref = dancing()
    ref = Reference(ref.name, ref.t[:n], ref.q_des[:n], ref.qd_des[:n], ref.qdd_des[:n], ref.xi0)
    return simulate(ref, params, CompiledBackend(compiled), SimOptions(seed=4))


def _faulty_inputs(log):
    """y and the reference of a clean run with every kind of fault written in."""
    y = log.y.copy()
    q, qd, qdd = log.q_des.copy(), log.qd_des.copy(), log.qdd_des.copy()
    y[100:180, 6:] = np.nan                       # IMU dropout
    y[200:240, :6] = np.nan                       # every leg: the estimate is lost, then re-initialized
    y[300, 2] += 0.05                             # encoder spike
    y[350:353, 9] = 35.0                          # in-range gyro glitch
    y[400:500, 10] = 5.0                          # a gyro channel stuck at 5 rad/s
    y[450, 7] = 1.3                               # implausible pitch
    y[455, 6] = -1.3                              # implausible roll
    y[460, 11] = np.inf
    q[520, 2] = 0.6                               # unreachable reference
    qdd[530, 2] = 1e3                             # absurd acceleration
    qd[540, 4] = np.nan
    return y, q, qd, qdd


@pytest.mark.parametrize("mode", ["default", "paper"])
def test_python_and_c_agree_under_faults(mode, params, compiled, host_build):
    log = _clean_log(params, compiled)
    y, q, qd, qdd = _faulty_inputs(log)
    py, c = _controllers(compiled, host_build, mode)
    st = np.zeros((2, len(y)), dtype=int)
    cond = np.zeros((2, len(y)), dtype=np.int64)
    F = np.zeros((2, len(y), 6))
    X = np.zeros((2, len(y), 12))
    for k in range(len(y)):
        for i, ctrl in enumerate((py, c)):
            s, f = ctrl.step(y[k], q[k], qd[k], qdd[k])
            st[i, k], F[i, k], X[i, k], cond[i, k] = s, f, ctrl.estimate(), ctrl.conditions
    np.testing.assert_array_equal(st[0], st[1])
    np.testing.assert_array_equal(cond[0], cond[1])
    assert [pyctl.most_severe(int(m)) for m in cond[1]] == list(st[1])
    for a, b in ((F[0], F[1]), (X[0], X[1])):
        scale = np.maximum(np.abs(b).max(axis=0), 1e-12)
        assert (np.abs(a - b) / scale).max() < 1e-9
    seen = set(st[1])
    expected = {contracts.WARN_MEASUREMENT_NONFINITE, contracts.WARN_MEASUREMENT_RANGE,
                contracts.WARN_REFERENCE_REFUSED, contracts.WARN_REINITIALIZED, 0}
    expected |= {contracts.WARN_GATED} if mode == "default" else set()
    assert expected <= seen | {contracts.WARN_ESTIMATE_LOST}, seen
    assert contracts.WARN_ESTIMATE_LOST in seen and st[1][240] == contracts.WARN_REINITIALIZED
    assert c.counters()[1, 2] >= 40
    np.testing.assert_array_equal(py.counters(), c.counters())
    assert py.reinitializations == c.reinitializations >= 1
    if mode == "default":
        assert c.counters()[2, 9] >= 3 and c.counters()[2, 2] >= 1   # glitch and spike gated


def _step_both(py, c, y, q, qd, qdd):
    """Both runtimes over the inputs: statuses and conditions, (2, N) each."""
    st = np.zeros((2, len(y)), dtype=int)
    cond = np.zeros((2, len(y)), dtype=np.int64)
    for k in range(len(y)):
        for i, ctrl in enumerate((py, c)):
            st[i, k] = ctrl.step(y[k], q[k], qd[k], qdd[k])[0]
            cond[i, k] = ctrl.conditions
    return st, cond


def test_a_dropped_channel_does_not_hide_a_gated_one(params, compiled, host_build):
    """The IMU dropped (WARN_MEASUREMENT_NONFINITE) while an encoder spikes: the
    status shows the drop, the conditions both the drop and WARN_GATED, the
    same in both runtimes; the status is always the most severe condition of
    the mask."""
    log = _clean_log(params, compiled, n=300)
    y, q, qd, qdd = log.y.copy(), log.q_des, log.qd_des, log.qdd_des
    y[100:180, 6:] = np.nan                       # IMU dropout
    y[120:125, 2] += 0.05                         # encoder spike inside it
    y[250, 2] += 0.05                             # and one alone
    st, cond = _step_both(*_controllers(compiled, host_build), y, q, qd, qdd)
    np.testing.assert_array_equal(st[0], st[1])
    np.testing.assert_array_equal(cond[0], cond[1])
    for k in range(len(y)):
        assert pyctl.most_severe(int(cond[1, k])) == st[1, k], k
        assert cond[1, k] >> st[1, k] & 1 or st[1, k] == 0, k
    drop, gated = contracts.WARN_MEASUREMENT_NONFINITE, contracts.WARN_GATED
    both = (1 << drop) | (1 << gated)
    assert np.all(st[1, 120:125] == drop)
    assert np.all(cond[1, 120:125] & both == both)           # the spike gated, and seen
    assert np.all(cond[1, 100:120] == 1 << drop)             # the dropout alone
    assert st[1, 250] == gated and cond[1, 250] == 1 << gated
    assert np.all(cond[1, 190:240] == 0) and np.all(st[1, 190:240] == 0)
    assert pyctl.condition_codes(both) == [drop, gated]


def _spd(P):
    try:
        np.linalg.cholesky(0.5 * (P + P.T))
        return np.allclose(P, P.T, rtol=0, atol=1e-12 * np.abs(P).max())
    except np.linalg.LinAlgError:
        return False


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_fuzzed_inputs_never_break_the_controllers(seed, params, compiled, host_build):
    """Random corruption of every kind, then clean data: forces always finite,
    the covariance SPD throughout, and the controllers back to status 0."""
    rng = np.random.default_rng(seed)
    xi = np.concatenate([params.home_pose, np.zeros(6)])
    y0 = compiled.measurement(xi)
    z6 = np.zeros(6)
    py, c = _controllers(compiled, host_build)
    for k in range(500):
        y = y0 + 1e-4 * rng.normal(size=12)
        for i in np.flatnonzero(rng.uniform(size=12) < 0.15):
            y[i] = rng.choice([np.nan, np.inf, -np.inf, 1e6, -1e3, y[i] + rng.normal(scale=0.1),
                               y[i] + rng.normal(scale=10.0)])
        q = params.home_pose + (rng.normal(scale=0.3, size=6) if rng.uniform() < 0.1 else 0)
        qd = rng.normal(scale=5.0, size=6) if rng.uniform() < 0.05 else z6
        for ctrl in (py, c):
            s, f = ctrl.step(y, q, qd, z6)
            assert np.all(np.isfinite(f)) and s in pyctl.STATUS.values(), s
        if k % 25 == 0 and py.started:           # (the two start together: same inputs)
            assert _spd(c.estimator_covariance()) and _spd(py.covariance())
    for k in range(100):
        statuses = [ctrl.step(y0 + 1e-4 * rng.normal(size=12), params.home_pose, z6, z6)[0]
                    for ctrl in (py, c)]
    assert statuses == [0, 0]
    for ctrl in (py, c):
        np.testing.assert_allclose(ctrl.estimate()[:6], params.home_pose, atol=2e-3)


def _extended(ref: Reference, seconds: float, dt: float = 0.01) -> Reference:
    """The reference held at its last sample for ``seconds`` more."""
    n = int(round(seconds / dt))
    t = np.concatenate([ref.t, ref.t[-1] + dt * np.arange(1, n + 1)])

    def hold(a, rest=None):
        tail = np.repeat(a[-1:], n, axis=0) if rest is None else np.zeros((n, a.shape[1]))
        return np.vstack([a, tail])
    return Reference(ref.name, t, hold(ref.q_des), hold(ref.qd_des, 0), hold(ref.qdd_des, 0),
                     ref.xi0)


def _run(ref, params, compiled, specs, controller="python", plant=None):
    backend = CompiledBackend(compiled)
    faults = schedule(specs, ref.t.size, params.sample_time) if specs else None
    return simulate(ref, params, backend, SimOptions(seed=0, controller=controller),
                    faults=faults, plant=plant)


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["python", "c"])
@pytest.mark.parametrize("t0,d", [(10.0, 1.0), (10.0, 5.0), (0.5, 60.0)])
def test_recovery_after_an_imu_outage(controller, t0, d, params, compiled, host_build):
    """During "step" (extended so that a 60 s outage ends inside the run): the
    loop stays stable and e_t is back inside r_t within 2 s of the IMU's return
    (once the reference's own step transient, if one falls there, has passed)."""
    ref = _extended(step(), 4.0)
    res = _run(ref, params, compiled, [f"imu-dropout,t={t0},d={d}"], controller)
    e_t, _ = errors(res)
    back = int(round((t0 + d) / 0.01))
    clean = _run(ref, params, compiled, [], controller)
    e_clean, _ = errors(clean)
    # after 2 s of the return, e_t is inside r_t wherever the fault-free loop is
    window = slice(back + 200, min(back + 400, e_t.size))
    inside = e_clean[window] < R_T
    assert inside.any()
    assert np.all(e_t[window][inside] < R_T)
    assert np.abs(e_t - e_clean)[back + 200:].max() < 0.005
    assert np.all(res.status[int(round(t0 / 0.01)):back] == contracts.WARN_MEASUREMENT_NONFINITE)


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["python", "c"])
def test_an_encoder_spike_and_gyro_glitches_are_gated(controller, params, compiled, host_build):
    ref = step()
    clean = errors(_run(ref, params, compiled, [], controller))[0]
    for specs, bound in ((["encoder-spike,t=20,leg=3,value=0.05"], 0.002),
                         (["set,channel=wx,value=35,t=10,d=0.03"], 0.05),
                         (["set,channel=wx,value=5,t=10,d=1"], 0.05)):
        res = _run(ref, params, compiled, specs, controller)
        assert np.abs(errors(res)[0] - clean).max() < bound, specs
        assert contracts.WARN_GATED in set(res.status) if controller == "c" else True


def test_five_times_the_sensor_noise(params, compiled, host_build):
    """Sensors 5x noisier than [sensors] says: the 20-sigma gate keeps the good
    readings (a 5-sigma one dropped a third of them and the estimate drifted
    away) and the loop tracks with an error the noise's size. Measured (C
    controller, "step"): the last second's RMS e_t 0.0276 (seed 0; 0.0268
    with d's rotation walking at 0.003), 0.0272 / 0.0342 (seeds 1, 2), gated
    samples 0.1 %; the 1x loop ends at 0.004. One sample's e_t is noise here:
    the final one is 0.018-0.040 over seeds 0-4 at either walk rate."""
    res = _run(step(), params, compiled, ["noise-scale,value=5"], "c")
    e_t = errors(res)[0]
    assert np.sqrt(np.mean(e_t[-100:] ** 2)) <= 0.035
    assert np.mean(res.status == contracts.WARN_GATED) < 0.005


@pytest.mark.parametrize("change,value", [("mass = 0.528", "mass = 0.792"),      # payload +50 %
                                          ("mass = 0.528", "mass = 0.3696"),     # -30 %
                                          ("bottom_mass = 0.1187", "bottom_mass = 0.15431"),
                                          ("bottom_mass = 0.1187", "bottom_mass = 0.08309")])
def test_a_plant_that_is_not_the_model_is_tracked_without_sag(change, value, params, compiled,
                                                              host_build, tmp_path):
    import modelgen

    text = (REPO / "modelgen" / "default_params.toml").read_text()
    assert change in text
    path = tmp_path / "plant.toml"
    path.write_text(text.replace(change, value, 1))
    # the parametric plant of the varied file: the plant generated from it to 1e-12
    # (test_plant.py's test_parametric_plant_equals_the_plant_generated_from_the_varied_file),
    # with nothing generated or compiled; a generated variant plant in the loop is
    # test_faults.py's test_a_heavier_plant_changes_the_run_and_is_recorded
    ref = step()
    plant = ParametricPlant.from_params(compiled, modelgen.load_params(path), ref.xi0, params)
    res = _run(ref, params, compiled, [], "c", plant=plant)
    assert errors(res)[0][-1] <= 0.01
    # z is held at 0.40 m all along; the disturbance estimate settles in about
    # 8 s (a time constant of 1.5 s): the sag over 9-10 s and over the last 5 s
    sag = res.xi[:, 2] - res.q_des[:, 2]
    assert abs(np.mean(sag[900:1000])) < 1e-3 and abs(np.mean(sag[-500:])) < 2e-4


def test_the_combined_mismatch_is_tracked(params, compiled, host_build):
    """Issue 20's combination row on "dancing" (C loop and C controller): the
    plant is the parametric plant of another parameter set (mass x1.3, COM
    1 cm off in x, inertia x1.5, leg masses x1.2, every joint 1 mm off;
    runtime_py.studies.lab.combined_mismatch), e_t final within 0.02 at
    status 0 throughout. With d's rotation walking at 0.003 per sqrt(s), as
    its translation, it ends at 0.033 (the COM alone 0.024); at the default
    0.02 at 0.0148."""
    from runtime_py.studies import lab

    case = next(c for c in lab.CASES if c.plant == "mismatch")
    assert case.scenario == "dancing" and not case.faults
    row, = lab.study_lab(params, CompiledBackend(compiled), seed=0, cases=[case])
    print(f"\n{row}")
    assert row["stable"] == "yes" and row["status"] == "0:2001"
    assert row["final_e_t"] <= R_T


@pytest.mark.parametrize("paper", [False, True])
def test_the_python_controller_saturates_at_both_limits(paper, params, compiled):
    """A yaw-rate estimate far off asks for forces beyond both limits: they are
    clamped to exactly -50 and +50 N, and the next prediction uses the
    acceleration those forces give at the estimate as the legs are expected to
    deliver them, (1 + e_hat) F (the paper's mode: u)."""
    ctrl = pyctl.PythonController(CompiledBackend(compiled), paper=paper)
    xi = np.concatenate([params.home_pose, np.zeros(6)])
    y = compiled.measurement(xi)
    z6 = np.zeros(6)
    assert ctrl.step(y, params.home_pose, z6, z6)[0] == 0
    ctrl.x[11] = 200.0                                # estimated yaw rate, rad/s
    ctrl.P[11, 11] = 1e-12                            # and sure of it
    status, F = ctrl.step(y, params.home_pose, z6, z6)
    assert status in (0, contracts.WARN_GATED)
    assert (F == params.min_force).any() and (F == params.max_force).any()
    x = ctrl.estimate()
    if paper:
        K = compiled.constants["STEWART_LQR_PAPER_GAIN"]
        u = -K @ (x - np.concatenate([params.home_pose, z6]))
        np.testing.assert_allclose(ctrl.accel, u, rtol=1e-12)
    else:               # the forces the legs are expected to deliver: (1 + e_hat) F, clamped
        e = np.clip(ctrl.leg_effectiveness(), contracts.LEG_EFFECTIVENESS_MIN,
                    contracts.LEG_EFFECTIVENESS_MAX)
        a = compiled.forward_dynamics(x[:6], x[6:], (1.0 + e) * F)
        np.testing.assert_allclose(ctrl.accel, a, rtol=1e-9, atol=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize("samples", [100, 500, 6000])      # 1 s, 5 s, 60 s
def test_covariance_stays_spd_through_an_imu_outage(samples, params, compiled, host_build):
    xi = np.concatenate([params.home_pose, np.zeros(6)])
    y = compiled.measurement(xi)
    y_out = y.copy()
    y_out[6:] = np.nan
    z6 = np.zeros(6)
    py, c = _controllers(compiled, host_build)
    for k in range(samples + 50):
        for ctrl in (py, c):
            ctrl.step(y_out if 10 <= k < 10 + samples else y, params.home_pose, z6, z6)
        if k == 10 + samples - 1 or k == samples + 49:
            for P in (c.estimator_covariance(), py.covariance()):
                assert _spd(P) and np.abs(P).max() < 1.0
    assert c.reinitializations == py.reinitializations == 0
