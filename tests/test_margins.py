"""The loop's margins (runtime_py.studies.margins, python-control) against closed
forms, against the whole loop's own linearization, and against the simulated
delay at which the nonlinear loop breaks; design's weights against their
closed form; the force-delay fault."""
from __future__ import annotations

import math
import subprocess
import sys

import control
import numpy as np
import pytest

from runtime_py.sim.faults import FaultSchedule, parse_fault
from runtime_py.studies import design
from runtime_py.studies import margins as mg

DT = 0.01


def _integrator_loop(k: np.ndarray) -> mg.HoverLoop:
    """Six decoupled sampled integrators G = dt / (z - 1) under F = -k y: the
    return ratio M = k dt / (z - 1) on each channel, a closed form."""
    G = control.ss(np.eye(6), DT * np.eye(6), np.eye(6), np.zeros((6, 6)), DT)
    K = control.ss([], [], [], -np.diag(k), DT)
    return mg.HoverLoop(G, K, np.eye(6), DT, np.zeros(6))


def _integrator_delay_margin(k: float) -> float:
    """|k dt / (e^{jw dt} - 1)| = 1 at w_c = (2 / dt) asin(k dt / 2); the phase
    there is -(pi/2 + w_c dt / 2): PM = pi/2 - w_c dt / 2, DM = PM / w_c."""
    wc = 2.0 / DT * math.asin(k * DT / 2.0)
    return (math.pi / 2 - wc * DT / 2) / wc


def test_delay_margins_of_sampled_integrators_have_their_closed_form():
    k = np.array([3.0, 5.0, 8.0, 13.0, 21.0, 34.0])
    loop = _integrator_loop(k)
    m = mg.margins(loop, mg.frequencies(DT, 4000))
    for i, name in enumerate(mg.AXES):
        # the channels are decoupled: axis i broken is the integrator itself
        assert m.axes[name]["delay_margin_s"] == pytest.approx(_integrator_delay_margin(k[i]),
                                                               rel=1e-4)
        wc = 2.0 / DT * math.asin(k[i] * DT / 2.0)
        assert m.axes[name]["gain_crossover"] == pytest.approx(wc, rel=1e-4)
        assert m.axes[name]["phase_margin_deg"] == pytest.approx(
            math.degrees(math.pi / 2 - wc * DT / 2), abs=0.05)
    # the same delay on every channel: the fastest channel's margin
    assert m.uniform_delay_s == pytest.approx(_integrator_delay_margin(k.max()), rel=1e-4)
    assert m.poles_radius == pytest.approx(np.abs(1 - k * DT).max(), rel=1e-12)


def test_the_linear_breaking_delay_is_the_delay_margin_of_sampled_integrators():
    """Time domain (the closed loop's poles with every force late) against the
    frequency domain (phase margin over crossover): a slow loop, where the
    blend of two samples is close to a true delay."""
    loop = _integrator_loop(np.full(6, 4.0))
    predicted = _integrator_delay_margin(4.0) / DT          # samples
    assert mg.breaking_delay_linear(loop, tol=0.005) == pytest.approx(predicted, rel=0.02)
    # whole samples, exactly: z^d (z - 1) + k dt = 0 has a root outside the unit
    # circle from the first whole d past the margin
    d = math.ceil(predicted)
    assert mg.delayed_spectral_radius(loop, d - 1) < 1.0 <= mg.delayed_spectral_radius(loop, d)


@pytest.fixture(scope="module")
def hover(params, compiled):
    loop = mg.linearize_loop(params, compiled)
    return loop, mg.margins(loop)


def test_the_cut_loop_closes_to_the_whole_loops_linearization(params, compiled, hover):
    """The plant and the controller, closed by python-control's feedback, have
    the poles of the whole loop's own Jacobian (analysis.closed_loop_spectral_radius,
    which never cuts the loop): a wrong sign or a dropped path would not."""
    from runtime_py.studies.analysis import closed_loop_spectral_radius

    loop, m = hover
    assert m.poles_radius == pytest.approx(closed_loop_spectral_radius(params, compiled, False),
                                           abs=1e-8)
    # and the reference loop tracks: unit DC gain on each axis
    assert np.diag(loop.reference_loop().dcgain()) == pytest.approx(np.ones(6), abs=1e-6)


def test_each_axis_is_broken_with_the_other_five_closed(hover):
    """L_i against python-control's own interconnection: the return ratio in the
    law's coordinates, the other five channels closed by ``feedback``."""
    loop, m = hover
    T = loop.force_per_accel
    Mu = control.ss([], [], [], np.linalg.inv(T), loop.dt) * loop.return_ratio() \
        * control.ss([], [], [], T, loop.dt)
    omega = np.array([0.3, 2.5, 7.0, 40.0])
    z = np.exp(1j * omega * loop.dt)
    m_u = mg.return_ratio_response(loop, omega)
    for i in (0, 2, 5):
        others = np.eye(6)
        others[i, i] = 0.0
        closed = control.feedback(Mu, control.ss([], [], [], others, loop.dt))
        want = np.array([closed(zk)[i, i] for zk in z])
        assert mg.axis_loop_response(m_u, i) == pytest.approx(want, rel=1e-7)


def test_the_uniform_delay_margin_is_where_the_delayed_loop_loses_stability(hover):
    """The characteristic loci's delay margin against the poles of the loop with
    every force late (two independent computations of the same figure)."""
    loop, m = hover
    assert mg.breaking_delay_linear(loop) * DT == pytest.approx(m.uniform_delay_s, rel=0.03)
    # the worst axis's own margin is the uniform one here (x and y are the loop's weak axes)
    assert m.worst_axis in ("x", "y")
    assert m.axes[m.worst_axis]["delay_margin_s"] == pytest.approx(m.uniform_delay_s, rel=0.02)


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["step", "dancing"])
def test_the_simulated_loop_breaks_within_20_percent_of_the_predicted_delay_margin(
        params, compiled, scenario):
    """The issue's figure: the nonlinear loop (generated plant, sensor noise, the
    C controller in the Python loop) with every force late breaks within 20 % of
    the smallest delay margin along the scenario (its start pose and its reference
    every 10 s)."""
    from runtime_py.sim.scenarios import SCENARIOS
    from runtime_py.studies.delay import simulated_breaking_delay
    from runtime_py.studies.margins_report import along_scenario, worst

    ref = SCENARIOS[scenario](DT)
    predicted = worst(along_scenario(params, compiled, ref, every_s=10.0))[2].uniform_delay_s
    simulated = simulated_breaking_delay(params, compiled, ref)
    assert 0.8 * predicted <= simulated <= 1.2 * predicted, (predicted, simulated)


def test_designed_weights_give_the_targets_through_python_controls_lqr():
    """Weights from the closed form; gains from control.lqr (the Riccati
    equation, not the closed form); the bandwidth read off |T(j w)|."""
    wb = np.array([2.0, 2.5, 1.5, 4.0, 4.0, 6.0])
    zeta = np.array([0.7072, 1.0, 1.3, 0.9, 0.9, 2.0])
    r = np.full(6, 10.0)
    K = design.lqr_gain_of(design.state_weights(wb, zeta, r), r)
    for i in range(6):
        kp, kv = K[i, i], K[i, 6 + i]
        assert kv / (2 * math.sqrt(kp)) == pytest.approx(zeta[i], rel=1e-9)
        T = control.tf([kp], [1.0, kv, kp])
        assert abs(T(1j * wb[i])) == pytest.approx(1 / math.sqrt(2), rel=1e-9)
    assert np.abs(K[:, :6] - np.diag(np.diag(K[:, :6]))).max() < 1e-9     # decoupled axes


def test_design_refuses_a_damping_no_lqr_of_a_double_integrator_has():
    with pytest.raises(ValueError, match="0.7071"):
        design.axis_weights(2.0, 0.5, 10.0)
    with pytest.raises(ValueError, match="positive"):
        design.axis_weights(-1.0, 1.0, 10.0)
    with pytest.raises(ValueError, match="finite"):
        design.axis_weights(2.0, math.nan, 10.0)


def test_force_delay_gives_the_plant_earlier_forces_a_fraction_blended():
    n = 10
    f = parse_fault("force-delay,value=2.25", DT)
    sched = FaultSchedule([f], n, DT)
    seen = []
    for k in range(n):
        u = np.full(6, float(k))
        sched.actuators(k, u)
        seen.append(u[0])
    # k - 2 with weight 0.75 and k - 3 with 0.25, clamped at the first sample
    want = [0.75 * max(k - 2, 0) + 0.25 * max(k - 3, 0) for k in range(n)]
    assert seen == pytest.approx(want, abs=1e-15)
    with pytest.raises(ValueError, match="samples in"):
        parse_fault("force-delay,value=-1", DT)


def _cli(*argv):
    return subprocess.run([sys.executable, "-m", "runtime_py", *argv], capture_output=True,
                          text=True, timeout=600)


def _errors(run) -> list[str]:
    return [line for line in run.stderr.splitlines() if not line.startswith("warning:")]


def test_design_and_analyze_on_the_command_line(tmp_path):
    ok = _cli("design", "--bandwidth", "2", "--damping", "1")
    assert ok.returncode == 0, ok.stderr
    assert "state_weight = [" in ok.stdout and "delay margin" in ok.stdout
    low = _cli("design", "--bandwidth", "2", "--damping", "0.5")
    assert low.returncode == 2 and len(_errors(low)) == 1 and "0.7071" in low.stderr
    c_loop = _cli("sim", "step", "--loop", "c", "--no-plots", "--out", str(tmp_path / "s"),
                  "--fault", "force-delay,value=2")
    assert c_loop.returncode == 2 and len(_errors(c_loop)) == 1
    assert "--loop python" in c_loop.stderr
    mc = _cli("mc", "step", "--runs", "2", "--out", str(tmp_path / "mc"),
              "--fault", "force-delay,value=2")
    assert mc.returncode == 2 and len(_errors(mc)) == 1 and not (tmp_path / "mc").exists()
    lone = _cli("analyze", "--margins-only", "--breaking-delay", "--no-plots")
    assert lone.returncode == 2 and len(_errors(lone)) == 1 and "--scenario" in lone.stderr
