"""Weak or strong legs (issue 20, item 4): the leg-effectiveness states e.

The plant is the generated plant with ``force-loss`` (leg i delivers value
times the force commanded; with P16 legs its duty's effect is scaled), which
knows nothing of the estimator; seed 0. Before the e states a leg at 0.9x /
1.2x its force left the workspace at 32.0 / 21.3 s on "step": the
disturbance d, a slow random walk of generalized acceleration, cannot follow
an error proportional to the force, which jumps at every reference step. The
law now commands F_des / (1 + e_hat), so the compensation scales with the
force at once; a leg below half its force is declared (WARN_LEG_WEAK). With a
drive stage (P16 legs) e scales the duty's effect and the duty is divided by
1 + e_hat (the tests at the end of this file)."""
from __future__ import annotations

import numpy as np
import pytest

from runtime_py.reference import controller as pyctl
from runtime_py.reference import ekf, law
from runtime_py.sim import scenarios
from runtime_py.sim.faults import schedule
from runtime_py.report.metrics import errors
from runtime_py.sim.backends import CompiledBackend
from runtime_py.sim.loop import simulate
from runtime_py.sim.options import SimOptions
from runtime_py.studies.tables import run

WEAK = 1 << pyctl.WARN_LEG_WEAK
#: the issue's figure for any one leg at 0.7..1.3x its force
E_T_BOUND = 0.02


def _loop(compiled, params, scenario, specs, actuators="ideal", loop="c", probe=None):
    ref = scenarios.load(scenario, params.sample_time, params=params)
    faults = schedule(specs, ref.t.size, params.sample_time) if specs else None
    opts = SimOptions(seed=0, controller="c", loop=loop, actuators=actuators)
    if probe is None:
        return run(ref, params, CompiledBackend(compiled), opts, faults=faults)
    return simulate(ref, params, CompiledBackend(compiled), opts, faults=faults, probe=probe)


# the sweep's corners on two legs (the full sweep: `runtime_py study lab`)
@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["step", "dancing"])
@pytest.mark.parametrize("leg,gain", [(1, 0.7), (4, 1.3), (4, 0.7), (1, 1.3)])
def test_one_leg_at_0_7_or_1_3x_its_force_is_tracked(compiled, params, scenario, leg, gain):
    _assert_tracked_never_declared(
        _loop(compiled, params, scenario, [f"force-loss,leg={leg},value={gain}"]),
        f"{scenario} leg {leg} at {gain}x")


def _assert_tracked_never_declared(r, label):
    """The run completes, ends within E_T_BOUND, and no sample declares a weak
    leg (0.7x is well above half its force)."""
    assert r.stopped is None, r.stopped
    e_t = float(errors(r.result)[0][-1])
    print(f"{label}: e_t final {e_t:.4f}")
    assert e_t <= E_T_BOUND
    assert not np.any(r.result.conditions.astype(np.int64) & WEAK)


@pytest.mark.slow
@pytest.mark.parametrize("actuators", ["ideal", "p16"])
@pytest.mark.parametrize("scenario", ["step", "dancing"])
def test_fault_free_runs_never_declare_a_weak_leg(compiled, params, scenario, actuators):
    r = _loop(compiled, params, scenario, [], actuators)
    assert r.stopped is None, r.stopped
    assert not np.any(r.result.conditions.astype(np.int64) & WEAK)


#: a leg that changes mid-run: e's covariance has shrunk by then (e walks
#: slowly), and with its correlations kept d and e shared the loss in wild
#: opposite swings (leg 4 at 0.7x from 0.5 s on "dancing" left the workspace
#: at 1.50 s, declared weak on the way); the update's NIS restarts e's
#: covariance and the change is re-learnt
@pytest.mark.parametrize("leg,gain", [(4, 0.7), (1, 1.3)])
def test_a_leg_that_changes_mid_run_is_relearnt(compiled, params, leg, gain):
    t0 = 0.5
    ref = scenarios.load("dancing", params.sample_time, params=params)
    e_hat = np.full((ref.t.size, 6), np.nan)

    def probe(k, ctrl):
        e_hat[k] = ctrl.leg_effectiveness()
    res = _loop(compiled, params, "dancing", [f"force-loss,leg={leg},value={gain},t={t0}"],
                loop="python", probe=probe)
    e_t = float(errors(res)[0][-1])
    factor = 1.0 + e_hat[-1, leg - 1]
    others = 1.0 + np.delete(e_hat[-1], leg - 1).mean()
    print(f"leg {leg} at {gain}x from {t0} s: e_t final {e_t:.4f}, 1 + e_hat {factor:.3f}, "
          f"the others' mean {others:.3f}")
    assert e_t <= E_T_BOUND
    assert not np.any(res.conditions.astype(np.int64) & WEAK)   # 0.7x is not weak
    assert abs(factor / others - gain) <= 0.1 * gain                # re-learnt


def _first_declaration(res, t0):
    """(weak per sample, the declaring samples' indices, the first's delay
    after t0 in s): never declared before the fault, declared after it."""
    weak = (res.conditions.astype(np.int64) & WEAK) != 0
    assert not weak[res.t < t0].any()
    first = np.flatnonzero(weak)
    assert first.size, "never declared"
    return weak, first, res.t[first[0]] - t0


#: a leg at 0.3x from 5 s is declared within this (s; measured 0.11 s, and the
#: leg leaves its limits 2.9 s after the fault: the supervisor faults first)
DECLARE_WITHIN_S = 0.2


def test_a_leg_at_0_3x_its_force_is_declared(compiled, params):
    t0 = 5.0
    r = _loop(compiled, params, "step", [f"force-loss,leg=4,value=0.3,t={t0}"])
    res = r.result
    weak, first, delay = _first_declaration(res, t0)
    print(f"declared {delay:.2f} s after the fault")
    assert delay <= DECLARE_WITHIN_S
    # the status shows it (nothing more severe happened): the supervisor faults
    assert res.status[first[0]] == pyctl.WARN_LEG_WEAK
    # and it stands: e restarts while the forces are constant (the readings
    # no longer tell e), and the declaration holds while e is re-learnt
    # (before the hold, 50 ms of status 0 after each restart, about every 1.5 s)
    late = res.t >= t0 + DECLARE_WITHIN_S
    gaps = np.flatnonzero(late & ~weak)
    assert not gaps.size, f"status 0 again at {res.t[gaps[0]]:.2f} s"


#: the effectiveness estimate is within 10 % of the true factor from this time on
#: (s; measured 10.96 s for leg 4 at 0.7x, after the first reference step at
#: 10 s: e is learnt when the forces change; 0.16 s for leg 2 at 1.3x)
CONVERGED_BY_S = 12.0


@pytest.mark.slow
@pytest.mark.parametrize("leg,gain", [(4, 0.7), (2, 1.3)])
def test_the_effectiveness_estimate_converges(compiled, params, leg, gain):
    ref = scenarios.load("step", params.sample_time, params=params)
    e_hat = np.full((ref.t.size, 6), np.nan)

    def probe(k, ctrl):
        e_hat[k] = ctrl.leg_effectiveness()
    res = _loop(compiled, params, "step", [f"force-loss,leg={leg},value={gain}"], loop="python",
                probe=probe)
    factor = 1.0 + e_hat[:, leg - 1]
    outside = np.flatnonzero(np.abs(factor - gain) > 0.1 * gain)
    settled = res.t[outside[-1] + 1] if outside.size else 0.0
    late = res.t >= CONVERGED_BY_S
    others = np.delete(e_hat[late], leg - 1, axis=1)
    # relative to the good legs' mean: what the platform's weight cannot hide
    # (all legs alike is the same acceleration as a d along the weight, so the
    # common mode is shared with d: measured up to 0.07 on the good legs)
    relative = factor[late] / (1.0 + others.mean(axis=1))
    print(f"leg {leg} at {gain}x: within 10 % from {settled:.2f} s on; final 1 + e_hat "
          f"{factor[-1]:.3f}; the other legs' |e_hat| <= {np.abs(others).max():.3f}; "
          f"relative {relative.min():.3f}..{relative.max():.3f}")
    assert settled <= CONVERGED_BY_S
    assert np.all(np.abs(relative - gain) <= 0.1 * gain)
    assert np.abs(others).max() <= 0.25


def test_python_and_c_agree_with_a_weak_leg(compiled, params, host_build):
    """A closed loop with leg 4 at 0.4x from 1 s (C controller, generated plant),
    its measurements replayed through both runtimes: the same status and
    conditions every sample (the declaration included), forces and e_hat
    within 1e-9."""
    from conftest import assert_runtimes_agree, step_both_runtimes
    from runtime_py.native.c_controller import CController

    ref = scenarios.load("step", params.sample_time, params=params)
    n = int(round(12.0 / params.sample_time))          # a reference step at 10 s
    r = _loop(compiled, params, "step", ["force-loss,leg=4,value=0.4,t=1"])
    res = r.result
    n = min(n, res.t.size)
    py = pyctl.PythonController(CompiledBackend(compiled))
    c = CController("default", host_build / "libstewart_controller.so")
    st, cond, F, E = step_both_runtimes(py, c, ref, res.y[:n],
                                        read=lambda ctrl: ctrl.leg_effectiveness())
    assert_runtimes_agree(st, cond, F, E)
    assert np.any(cond[1] & WEAK)                      # the weak leg was declared
    # the replayed C controller is the loop's own: the same forces
    np.testing.assert_array_equal(F[1], res.F[:n])


# ---- P16 (driven) legs: e scales the duty's effect ---------------------------
#
# The plant is the generated plant with the drive model (rotor, back-EMF,
# bridge dead band, screw efficiency), which the controller's ideal-leg model
# does not contain; force-loss scales the leg's duty (the motor sees value x d
# V_s). Before e was estimated on driven legs, leg 5 at 1.3x on "step" ended
# in a limit cycle (e_t final 0.0478) and a leg at 0.3x was never declared.

#: fault-free P16 runs: not worse than this (measured 0.0015 step, 0.0038 dancing)
P16_FAULT_FREE_E_T = 0.005


def _last_leg_margin(compiled, params, res) -> float:
    """The smallest distance (m) of any true leg length to its limits over the run."""
    s = np.array([np.asarray(compiled.leg_lengths(q)).ravel() for q in res.xi[:, :6]])
    return float(min((s - params.min_length).min(), (params.max_length - s).min()))


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["step", "dancing"])
def test_fault_free_p16_runs_track_with_e_estimated(compiled, params, scenario):
    r = _loop(compiled, params, scenario, [], "p16")
    assert r.stopped is None, r.stopped
    res = r.result
    e_t = float(errors(res)[0][-1])
    print(f"P16 {scenario}, fault-free: e_t final {e_t:.4f}")
    assert e_t <= P16_FAULT_FREE_E_T
    assert np.all(res.status == 0)
    assert not np.any(res.conditions.astype(np.int64) & WEAK)


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["step", "dancing"])
@pytest.mark.parametrize("leg,gain", [(1, 0.7), (4, 1.3), (4, 0.7), (1, 1.3), (5, 1.3)])
def test_one_p16_leg_at_0_7_or_1_3x_its_duty_is_tracked(compiled, params, scenario, leg, gain):
    _assert_tracked_never_declared(
        _loop(compiled, params, scenario, [f"force-loss,leg={leg},value={gain}"], "p16"),
        f"P16 {scenario} leg {leg} at {gain}x")


#: a P16 leg at 0.3x from 5 s on "step" is declared within this (s; measured
#: 5.46 s: at the reference step at 10 s, when the duties change; before it the
#: servo holds the leg on its reference and the deficit reads as d). The leg
#: never comes near its limits (the servo holds it): the loop is not at risk
P16_DECLARE_WITHIN_S = 6.0


@pytest.mark.slow
@pytest.mark.parametrize("leg", [4, 1])
def test_a_p16_leg_at_0_3x_its_duty_is_declared(compiled, params, leg):
    t0 = 5.0
    r = _loop(compiled, params, "step", [f"force-loss,leg={leg},value=0.3,t={t0}"], "p16")
    assert r.stopped is None, r.stopped
    res = r.result
    weak, first, delay = _first_declaration(res, t0)
    margin = _last_leg_margin(compiled, params, res)
    print(f"P16 leg {leg} at 0.3x from {t0} s: declared {delay:.2f} s after the fault, on "
          f"{weak[res.t >= res.t[first[0]]].mean():.0%} of the samples since; the legs stay "
          f"{1000 * margin:.1f} mm inside their limits")
    assert delay <= P16_DECLARE_WITHIN_S
    assert res.status[first[0]] == pyctl.WARN_LEG_WEAK
    assert margin > 0.005


@pytest.mark.slow
def test_python_and_c_agree_with_a_weak_p16_leg(compiled, params, host_build):
    """A closed loop on P16 legs (servo drive stage) with leg 4 at 0.3x from
    5 s (C controller, generated plant with the drive), its measurements
    replayed through both runtimes past the declaration: the same status and
    conditions every sample, forces, duties and e_hat within 1e-9."""
    from runtime_py.native.c_controller import CController

    ref = scenarios.load("step", params.sample_time, params=params)
    r = _loop(compiled, params, "step", ["force-loss,leg=4,value=0.3,t=5"], "p16")
    res = r.result
    n = min(int(round(11.5 / params.sample_time)), res.t.size)   # declared at 10.46 s
    py = pyctl.PythonController(CompiledBackend(compiled), drive="servo")
    c = CController("default", host_build / "libstewart_controller.so", drive="servo")
    st = np.zeros((2, n), dtype=int)
    cond = np.zeros((2, n), dtype=np.int64)
    F, D, E = (np.zeros((2, n, 6)) for _ in range(3))
    for k in range(n):
        for i, ctrl in enumerate((py, c)):
            s, f = ctrl.step(res.y[k], ref.q_des[k], ref.qd_des[k], ref.qdd_des[k])
            st[i, k], F[i, k], cond[i, k] = s, f, ctrl.conditions
            D[i, k] = py.duty if i == 0 else c.duties
            E[i, k] = ctrl.leg_effectiveness()
    np.testing.assert_array_equal(st[0], st[1])
    np.testing.assert_array_equal(cond[0], cond[1])
    assert np.any(cond[1] & WEAK)                      # the weak leg was declared
    assert np.abs(E[1, :, 3]).max() > 0.4              # e moved: the parity is not of zeros
    for a, b in ((F[0], F[1]), (D[0], D[1]), (E[0], E[1])):
        scale = np.maximum(np.abs(b).max(axis=0), 1e-12)
        assert (np.abs(a - b) / scale).max() < 1e-9
    # the replayed C controller is the loop's own: the same duties
    np.testing.assert_array_equal(D[1], res.duty[:n])


def _level_pose(params, z):
    pose = np.array(params.home_pose, dtype=float)
    pose[2], pose[3:] = z, 0.0
    return pose


def test_the_driven_input_maps_match_the_drive_dynamics(compiled, params):
    """The generated driven maps against finite differences of the generated
    driven dynamics (the drive model: rotor, screw, platform solved together)
    at rest at each scheduled level pose: the platform's acceleration per unit
    motor force X di (STEWART_DRIVEN_ACCELERATION_SCHEDULE), and Phi's d
    columns times it (STEWART_EKF_DRIVEN_FORCE_INPUT_SCHEDULE)."""
    c = compiled.constants
    X = float(c["STEWART_DRIVE_FORCE_CONSTANT"])
    tun, _ = ekf.loop_constants(c, paper=False)
    duty0, h = np.full(6, 0.4), 1e-4           # outside the bridge's dead band
    for z, g, gd, phi in zip(tun.heights, tun.driven_accelerations, tun.driven_force_inputs,
                             tun.transitions):
        xi = np.concatenate([_level_pose(params, z), np.zeros(6)])
        cols = np.zeros((6, 6))
        for leg in range(6):
            up, down = duty0.copy(), duty0.copy()
            up[leg] += h
            down[leg] -= h
            qdd_u, _, i_u = (np.asarray(v).ravel() for v in compiled.driven_dynamics(xi, up))
            qdd_d, _, i_d = (np.asarray(v).ravel() for v in compiled.driven_dynamics(xi, down))
            cols[:, leg] = (qdd_u - qdd_d) / (X * (i_u[leg] - i_d[leg]))
        # at rest the screw's efficiency factor is its zero-power k0, the map's
        np.testing.assert_allclose(g, cols, rtol=1e-5, atol=1e-9 * np.abs(cols).max())
        np.testing.assert_allclose(gd, phi[:12, 12:18] @ cols, rtol=1e-5,
                                   atol=1e-9 * np.abs(gd).max())
        # the rotor's inertia dominates: far from the ideal legs' M^-1 J^T
        assert np.abs(g).max() < 0.2 * np.abs(tun.force_inputs[0]).max() / np.abs(phi[6:12, 12:18]).max()


def test_duty_forces_match_the_drive_model(compiled, params):
    """duty_forces against the generated drive model's motor current
    (driven_dynamics' third output, X i the motor force): the effort is the
    motor force's derivative in the duty's scale (1 + e), by central
    differences; the extra the difference of the motor forces at the applied
    and the feed-forward duty; inside the dead band the effort is 0."""
    c = compiled.constants
    X = float(c["STEWART_DRIVE_FORCE_CONSTANT"])
    constants = {k: float(c[k]) for k in (
        "STEWART_DRIVE_SUPPLY_VOLTAGE", "STEWART_DRIVE_FORCE_CONSTANT", "STEWART_DRIVE_BRIDGE_DROP",
        "STEWART_DRIVE_BRIDGE_SMOOTHING", "STEWART_DRIVE_CIRCUIT_RESISTANCE")}
    rng = np.random.default_rng(7)
    pose = np.array(params.home_pose, dtype=float)
    J = np.asarray(compiled.leg_jacobian(pose))

    def motor_force(duty, qd):
        return X * np.asarray(compiled.driven_dynamics(np.concatenate([pose, qd]), duty)[2]).ravel()
    for _ in range(5):
        qd = rng.normal(size=6) * 0.005
        s_dot = J @ qd
        duty = rng.uniform(-0.8, 0.8, 6)
        ff = duty + rng.uniform(-0.1, 0.1, 6)
        gain = rng.uniform(0.6, 1.3, 6)
        effort, extra = law.duty_forces(duty, ff, gain, s_dot, constants)
        h = 1e-6
        fd = (motor_force((gain + h) * duty, qd) - motor_force((gain - h) * duty, qd)) / (2 * h)
        np.testing.assert_allclose(effort, fd, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(extra, motor_force(gain * duty, qd) - motor_force(ff, qd),
                                   rtol=1e-9, atol=1e-9)
    # a duty inside the dead band at rest (|d V_s| < V_0): no effect to scale
    small = np.full(6, 0.5 * constants["STEWART_DRIVE_BRIDGE_DROP"] / constants["STEWART_DRIVE_SUPPLY_VOLTAGE"])
    effort, _ = law.duty_forces(small, small, np.ones(6), np.zeros(6), constants)
    outside = X * constants["STEWART_DRIVE_SUPPLY_VOLTAGE"] / constants["STEWART_DRIVE_CIRCUIT_RESISTANCE"] * small
    assert np.all(np.abs(effort) < 1e-3 * outside)


@pytest.mark.parametrize("drive", ["static", "feedforward", "governed", "servo"])
def test_the_papers_law_on_p16_legs_agrees_in_python_and_c(compiled, params, host_build, drive):
    """The paper's mode with a drive stage (``study drive``'s paper rows): the
    Python controller used to stop on a TypeError (no driven-acceleration
    table in the paper's tuning). On the readings of a C-controlled P16 loop,
    both runtimes give the same status, forces and duties for 3 s; the C
    runtime's single-height schedule adds the first height's table."""
    from runtime_py.native.c_controller import CController

    ref = scenarios.load("step", params.sample_time, params=params)
    opts = SimOptions(seed=0, controller="c", loop="c", actuators="p16", paper=True, drive=drive)
    res = run(ref, params, CompiledBackend(compiled), opts).result
    n = min(int(round(3.0 / params.sample_time)), res.t.size)
    py = pyctl.PythonController(CompiledBackend(compiled), paper=True, drive=drive)
    c = CController("paper", host_build / "libstewart_controller.so", drive=drive)
    st = np.zeros((2, n), dtype=int)
    F, D = np.zeros((2, n, 6)), np.zeros((2, n, 6))
    for k in range(n):
        for i, ctrl in enumerate((py, c)):
            st[i, k], F[i, k] = ctrl.step(res.y[k], ref.q_des[k], ref.qd_des[k], ref.qdd_des[k])
            D[i, k] = py.duty if i == 0 else c.duties
    np.testing.assert_array_equal(st[0], st[1])
    assert np.abs(D[1]).max() > 0.05                     # the duties move: not a parity of zeros
    for a, b in ((F[0], F[1]), (D[0], D[1])):
        scale = np.maximum(np.abs(b).max(axis=0), 1e-12)
        assert (np.abs(a - b) / scale).max() < 1e-9
