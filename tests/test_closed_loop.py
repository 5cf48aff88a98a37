"""Closed-loop results of the Python runtime, each against a closed form or a
stated figure (fixed seeds).

Figures measured with the default parameters (sensor noise: legs 0.2 mm,
Euler angles 0.5 deg, body rates 0.01 rad/s):
- wiring (true state fed back, no noise, no saturation) against the linear
  sampled-data loop: max |q - q_lin| 3.5e-3 (step, paper gains), 7.3e-4
  (step, default), 9.6e-4 (dancing, paper), 1.9e-4 (dancing, default); it
  halves with the sample time (9.6e-4, 4.7e-4, 2.4e-4 at 10, 5, 2.5 ms on
  dancing), the mark of a first-order hold residual: the forces are constant
  over a sample while M, h and J move.
- the paper's exact loop is unstable at hover (spectral radius 1.0052).
"""
import numpy as np
import pytest

from modelgen.control_design import lqr_gain
from runtime_py.sim import scenarios
from runtime_py.studies.analysis import (
    closed_loop_spectral_radius, linear_sampled_loop, paper_dancing_readings,
)
from runtime_py.report.metrics import metrics
from runtime_py.sim.backends import CompiledBackend
from runtime_py.sim.loop import simulate
from runtime_py.sim.options import SimOptions, SimulationError

WIRING_TOLERANCE = {("step", True): 5e-3, ("step", False): 1.5e-3,
                    ("dancing", True): 1.5e-3, ("dancing", False): 4e-4}


@pytest.fixture(scope="module")
def backend(compiled):
    return CompiledBackend(compiled)


@pytest.mark.parametrize("name", ["step", "dancing"])
@pytest.mark.parametrize("paper", [True, False])
def test_wiring_matches_linear_sampled_loop(name, paper, params, backend):
    ref = scenarios.load(name)
    r = simulate(ref, params, backend,
                 SimOptions(paper=paper, use_ekf=False, sensor_noise=False, saturate=False))
    lin = linear_sampled_loop(ref, lqr_gain(params, paper=paper), params.sample_time,
                              feedforward=not paper)
    e_nl = r.xi[:, :6] - ref.q_des
    e_lin = lin[:, :6] - ref.q_des
    residual = np.abs(e_nl - e_lin).max()
    assert residual < WIRING_TOLERANCE[(name, paper)]
    assert residual < 0.05 * np.abs(e_lin).max()       # small against the motion itself
    assert np.abs(r.xi[:, 6:] - lin[:, 6:]).max() < 3 * WIRING_TOLERANCE[(name, paper)]


def test_analytic_paper_readings_match_notes(params):
    """The notes' closed-form table: 0.13 matches a loop regulating velocity to zero."""
    r = paper_dancing_readings(params)
    assert abs(r["qd_des as erratum 6 (zd_des = 0)"] - 0.068) < 1e-3
    assert abs(r["qd_des as printed (zd_des = 0.4)"] - 0.806) < 1e-3
    assert abs(r["qd_des = 0 in the law and the metric"] - 0.135) < 1e-3
    assert abs(r["qd_des = 0 in the law, true qd_des in the metric"] - 0.149) < 1e-3
    assert abs(r["erratum-6 reference plus feed-forward"] - 0.00034) < 1e-5


@pytest.mark.slow
@pytest.mark.parametrize("name,e_t_max", [("step", 0.005), ("dancing", 0.01)])
def test_default_mode_beats_the_paper(name, e_t_max, params, backend):
    """Default loop, seed 0: e_t final within the target (13x below the paper's
    0.13 on dancing) and e_l final <= 0.005."""
    r = simulate(scenarios.load(name), params, backend, SimOptions(seed=0))
    m = metrics(r, params)
    assert m["e_t_final"] <= e_t_max
    assert m["e_l_final"] <= 0.005
    assert m["saturated_time_s"] == 0.0


@pytest.mark.slow
def test_default_mode_over_seeds(params, backend):
    """Not one lucky seed: over seeds 1..5 the median of the final errors meets
    the targets and the last-second RMS stays near them (measured over 20
    seeds: step e_t final median 0.0038, <= 0.005 in 16 of 20; e_l final
    <= 0.005 in 20 of 20; dancing e_t final <= 0.01 in 20 of 20)."""
    for name, e_t_max in (("step", 0.005), ("dancing", 0.01)):
        ref = scenarios.load(name)
        ms = [metrics(simulate(ref, params, backend, SimOptions(seed=s)), params)
              for s in range(1, 6)]
        assert np.median([m["e_t_final"] for m in ms]) <= e_t_max
        assert np.median([m["e_l_final"] for m in ms]) <= 0.005
        assert max(m["e_l_last1s_rms"] for m in ms) <= 0.0065


def test_paper_loop_is_unstable_and_default_is_not(params, compiled, model):
    """Feedback linearization at the estimate leaves the legs' geometric
    stiffness (dqdd/dq ~ +36 1/s^2 in x, y, psi) acting on the estimation error;
    the paper's EKF tuning (R = 10 m^2 on the leg lengths) is too slow for it."""
    assert closed_loop_spectral_radius(params, compiled, paper=True) > 1.004
    # the default loop's slowest mode is its disturbance estimate's (e-folding
    # in about 3.5 s: the random walk it assumes is slow)
    assert closed_loop_spectral_radius(params, compiled, paper=False, model=model) < 0.998


@pytest.mark.parametrize("name", ["step", "dancing"])
def test_paper_mode_stops_when_a_leg_leaves_its_limits(name, params, backend):
    with pytest.raises(SimulationError, match=r"leg \d is .* at t = \d+\.\d\d s, outside its limits"):
        simulate(scenarios.load(name), params, backend, SimOptions(paper=True, seed=0))


@pytest.mark.slow
def test_paper_mode_with_exact_linearization_reproduces_its_tracking(params, backend):
    """With M, h, J at the true state (the idealization under which the paper's
    figures are consistent): step e_t final <= r_t; dancing e_t final is the
    closed-form 0.068 of the paper's law (not 0.13: the paper regulated the
    velocity to zero), well above r_t."""
    opts = dict(paper=True, fl_at_true_state=True, seed=0)
    step = metrics(simulate(scenarios.load("step"), params, backend, SimOptions(**opts)), params)
    assert step["e_t_final"] <= 0.02
    dance = metrics(simulate(scenarios.load("dancing"), params, backend, SimOptions(**opts)),
                    params)
    analytic = paper_dancing_readings(params)["qd_des as erratum 6 (zd_des = 0)"]
    assert dance["e_t_final"] > 2 * 0.02
    assert abs(dance["e_t_final"] - analytic) < 0.15 * analytic
    # ... but the paper's EKF tuning passes this sensor noise through: e_l above r_l
    assert step["e_l_final"] > 0.01 and dance["e_l_final"] > 0.01
