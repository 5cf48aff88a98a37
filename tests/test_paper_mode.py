"""The paper mode: its divergence, its stability thresholds, and the options
that reproduce the notes' closed-form table (noise scale, velocity reference).

The closed forms are computed here by a small numpy double-integrator loop
with the paper's per-axis LQR gains in closed form (K_p = sqrt(N_q/O),
K_d = sqrt(N_qd/O + 2 K_p)), independent of runtime_py and of the LQR solver.
"""
import json
import math

import numpy as np
import pytest

from runtime_py.sim import scenarios
from runtime_py.studies.analysis import _scaled_tuning, closed_loop_spectral_radius
from runtime_py.cli.main import main
from runtime_py.report.metrics import format_metrics, metrics
from runtime_py.sim.backends import CompiledBackend
from runtime_py.sim.loop import simulate
from runtime_py.sim.options import SimOptions, SimulationError
from modelgen.control_design import paper_ekf_tuning

DT = 0.01


@pytest.fixture(scope="module")
def backend(compiled):
    return CompiledBackend(compiled)


def paper_gain(params) -> np.ndarray:
    """(6, 12) LQR gain of q'' = u with diagonal weights, in closed form per axis."""
    n = np.diag(params.paper_state_weight)
    o = np.diag(params.paper_input_weight)
    kp = np.sqrt(n[:6] / o)
    kd = np.sqrt(n[6:] / o + 2 * kp)
    return np.hstack([np.diag(kp), np.diag(kd)])


def dancing_closed_form(K: np.ndarray, zero_velocity: bool) -> float:
    """e_t at t = 20 s of u = -K (xi - xi_des) on q'' = u, zero-order hold at DT,
    from xi0 = (0, 0, 0.32, 0...); qd_des = 0 in the law and the metric if
    ``zero_velocity``, else the erratum-6 reference."""
    t = np.arange(2001) * DT
    q_des = np.zeros((t.size, 6))
    q_des[:, 2] = 0.4
    q_des[:, 3], q_des[:, 4] = 0.1 * np.sin(t), 0.1 * np.cos(t)
    qd_des = np.zeros_like(q_des)
    if not zero_velocity:
        qd_des[:, 3], qd_des[:, 4] = 0.1 * np.cos(t), -0.1 * np.sin(t)
    q, qd = np.array([0, 0, 0.32, 0, 0, 0.0]), np.zeros(6)
    for k in range(t.size - 1):
        u = -K @ np.concatenate([q - q_des[k], qd - qd_des[k]])
        q, qd = q + DT * qd + 0.5 * DT ** 2 * u, qd + DT * u
    return float(np.linalg.norm(np.concatenate([q - q_des[-1], qd - qd_des[-1]])))


def test_closed_forms_are_the_notes_figures(params):
    K = paper_gain(params)
    assert dancing_closed_form(K, False) == pytest.approx(0.068, abs=5e-4)
    assert dancing_closed_form(K, True) == pytest.approx(0.135, abs=5e-4)


@pytest.mark.parametrize("velocity_reference,zero", [("paper", False), ("zero", True)])
def test_exact_linearization_reproduces_the_closed_form_within_1_percent(
        velocity_reference, zero, params, backend):
    """--paper --fl-at-true-state --noise-scale 0 [--velocity-reference zero]:
    dancing e_t final 0.0684 (erratum 6) and 0.1345 (zero velocity reference)."""
    r = simulate(scenarios.load("dancing"), params, backend,
                 SimOptions(paper=True, fl_at_true_state=True, noise_scale=0.0,
                            velocity_reference=velocity_reference))
    m = metrics(r, params)
    expected = dancing_closed_form(paper_gain(params), zero)
    assert m["e_t_final"] == pytest.approx(expected, rel=0.01)
    assert m["velocity_reference"] == velocity_reference and m["noise_scale"] == 0.0
    assert m["sensor_noise"] is False
    assert np.all(r.qd_des == 0) == zero


@pytest.mark.parametrize("name", ["step", "dancing"])
def test_paper_mode_stops_at_a_leg_limit_even_without_noise(name, params, backend):
    """The divergence is the loop's, not the noise's (notes: after ~14 s noise-free)."""
    with pytest.raises(SimulationError, match=r"leg \d is .* outside its limits"):
        simulate(scenarios.load(name), params, backend,
                 SimOptions(paper=True, noise_scale=0.0))


@pytest.mark.slow
def test_paper_loop_stability_thresholds(params, compiled):
    """The thresholds of docs/guides/simulation.md (``runtime_py analyze``: R legs 6.70, Q
    velocities 7.60, stiffness 0.809x): the spectral radius crosses 1 there."""
    tuning = paper_ekf_tuning(params)

    def rho(**kw):
        return closed_loop_spectral_radius(params, compiled, True, **kw)

    def tuned(which, v):
        return rho(tuning=_scaled_tuning(tuning, which, v))
    assert tuned("R_legs", 6.5) < 1 < tuned("R_legs", 6.9)
    assert tuned("Q_velocities", 7.8) < 1 < tuned("Q_velocities", 7.4)
    assert rho(stiffness_scale=0.79) < 1 < rho(stiffness_scale=0.83)
    assert rho(stiffness_scale=1.0) == pytest.approx(rho(), abs=1e-12)


def test_noise_scale_scales_the_sensor_noise(params, backend):
    """With the true state fed back the trajectory does not depend on the
    noise, so y(s) - y(0) is s times one seeded realization."""
    ref = scenarios.load("dancing")
    ys = {s: simulate(ref, params, backend, SimOptions(use_ekf=False, noise_scale=s, seed=4)).y
          for s in (0.0, 0.3, 1.0)}
    noise = ys[1.0] - ys[0.0]
    assert np.abs(ys[0.3] - ys[0.0] - 0.3 * noise).max() < 1e-12
    assert np.std(noise[:, 0]) == pytest.approx(params.leg_length_std, rel=0.1)
    no_noise = simulate(ref, params, backend, SimOptions(use_ekf=False, sensor_noise=False))
    assert np.array_equal(no_noise.y, ys[0.0])


def test_estimation_error_grows_with_the_noise_scale(params, backend):
    """Paper EKF, exact linearization, dancing: e_l over the last second is
    0.00115 at 0.07x (the paper's 0.0012) and about proportional to the scale."""
    e_l = {}
    for s in (0.07, 0.6):
        r = simulate(scenarios.load("dancing"), params, backend,
                     SimOptions(paper=True, fl_at_true_state=True, noise_scale=s))
        e_l[s] = metrics(r, params)["e_l_last1s_rms"]
    assert e_l[0.07] == pytest.approx(0.0012, rel=0.1)
    assert e_l[0.6] / e_l[0.07] == pytest.approx(0.6 / 0.07, rel=0.1)
    assert e_l[0.6] < 0.01                          # r_l needs <= 0.6x


@pytest.mark.parametrize("bad,match", [
    (dict(noise_scale=-0.1), "noise_scale must be a finite number >= 0"),
    (dict(noise_scale=math.nan), "noise_scale"),
    (dict(noise_scale=math.inf), "noise_scale"),
    (dict(noise_scale="1"), "noise_scale"),
    (dict(velocity_reference="erratum"), "velocity_reference must be one of paper, zero"),
])
def test_bad_options_are_refused(bad, match, params, backend):
    with pytest.raises(ValueError, match=match):
        simulate(scenarios.load("dancing"), params, backend, SimOptions(**bad))


@pytest.mark.slow
def test_c_controller_gets_the_zero_velocity_reference(params, backend):
    """--controller c --velocity-reference zero: the C controller is fed qd_des
    = 0 too, so it follows the Python controller's run."""
    ref = scenarios.load("dancing")
    ref = scenarios.Reference(ref.name, ref.t[:300], ref.q_des[:300], ref.qd_des[:300],
                              ref.qdd_des[:300], ref.xi0)
    runs = {c: simulate(ref, params, backend,
                        SimOptions(controller=c, velocity_reference="zero", noise_scale=0.5))
            for c in ("python", "c")}
    assert np.abs(runs["c"].F - runs["python"].F).max() < 1e-9
    paper_ref = simulate(ref, params, backend, SimOptions(controller="c", noise_scale=0.5))
    assert np.abs(paper_ref.F - runs["c"].F).max() > 1e-3


def test_console_output_names_the_options_and_the_units(params, backend):
    r = simulate(scenarios.load("dancing"), params, backend,
                 SimOptions(paper=True, fl_at_true_state=True, noise_scale=0.07,
                            velocity_reference="zero"))
    text = format_metrics(metrics(r, params))
    assert "sensor noise: 0.07 x nominal = legs 0.014 mm" in text
    assert "velocity reference: zero" in text
    assert "mixed units (m, rad, m/s, rad/s)" in text
    assert "per-axis rows" in text


@pytest.mark.slow
def test_cli_noise_scale_and_velocity_reference(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["sim", "dancing", "--paper", "--fl-at-true-state", "--noise-scale", "0",
                 "--velocity-reference", "zero", "--no-plots", "--out", str(out),
                 "--json", str(out / "m.json")]) == 0
    m = json.loads((out / "m.json").read_text())
    assert (m["noise_scale"], m["velocity_reference"]) == (0.0, "zero")
    assert m["e_t_final"] == pytest.approx(0.1349, abs=2e-4)
    assert main(["sim", "dancing", "--no-noise", "--noise-scale", "1"]) == 2
    assert "--no-noise is --noise-scale 0" in capsys.readouterr().err
    # a negative scale is the option's mistake, refused by the parser (exit 2), not a run's stop
    with pytest.raises(SystemExit) as exc:
        main(["sim", "dancing", "--noise-scale", "-1", "--no-plots", "--out", str(out)])
    assert exc.value.code == 2
    assert "argument --noise-scale: must be >= 0, not -1" in capsys.readouterr().err
