"""The loop on P16 legs (issue 10, section 3): duties, the drive stage, the
leg-speed governor, the potentiometer legs, and the issue's numbers on a drive
that is not the controller's model."""
import dataclasses

import numpy as np
import pytest

from runtime_py.sim import scenarios
from runtime_py.contracts import WARN_GATED
from runtime_py.reference.controller import PythonController
from runtime_py.report.metrics import longest_run, metrics
from runtime_py.sim.plants import ParametricPlant
from runtime_py.sim.backends import CompiledBackend
from runtime_py.sim.loop import simulate
from runtime_py.sim.options import SimOptions
from runtime_py.sim.sensors import potentiometer_legs


def driven_run(params, compiled, scenario, plant=None, duration=None, **opts):
    ref = scenarios.SCENARIOS[scenario](params.sample_time)
    if duration is not None:
        n = int(round(duration / params.sample_time)) + 1
        ref = scenarios.Reference(ref.name, ref.t[:n], ref.q_des[:n], ref.qd_des[:n],
                                  ref.qdd_des[:n], ref.xi0)
    opts.setdefault("actuators", "p16")
    return simulate(ref, params, CompiledBackend(compiled), SimOptions(**opts), plant=plant)


@pytest.fixture(scope="module")
def other_drive(params):
    """The parameters of a plant whose drive is not the controller's model: more
    friction and rotor inertia, a larger bridge drop, a weaker motor, a heavier
    platform. Its plant is the parametric one (nothing generated or compiled),
    the plant generated from these parameters to 1e-12 (test_plant.py's
    test_parametric_plant_equals_the_plant_generated_from_the_varied_file)."""
    d = params.drive
    drive = dataclasses.replace(d, coulomb_friction=1.3 * d.coulomb_friction,
                                rotor_inertia=1.3 * d.rotor_inertia,
                                bridge_drop=1.2 * d.bridge_drop,
                                torque_constant=0.9 * d.torque_constant,
                                efficiency_driving=0.9 * d.efficiency_driving)
    variant = params.replace(drive=drive, platform_mass=1.1 * params.platform_mass)
    return variant


@pytest.mark.slow
@pytest.mark.parametrize("scenario, bound", [("step", 0.01), ("dancing", 0.02)])
def test_governed_loop_meets_the_issue_numbers_on_another_drive(params, compiled, other_drive,
                                                               scenario, bound):
    """The issue's numbers with the default architecture, on a plant whose drive
    differs from the controller's model by 10-30 % in every main parameter."""
    ref = scenarios.SCENARIOS[scenario](params.sample_time)
    plant = ParametricPlant.from_params(compiled, other_drive, ref.xi0, params, "other drive",
                                        driven=True)
    r = driven_run(params, compiled, scenario, plant=plant)
    m = metrics(r, params)
    assert m["e_t_final"] <= bound, m["e_t_final"]
    assert m["duty_saturated_longest_s"] <= 0.2
    assert 0.3 < m["peak_duty"] <= 1.0       # the legs are really driven


def test_without_the_governor_the_legs_saturate(params, compiled):
    """What the governor is for: "dancing" starts 8 cm below its first pose, and
    the law alone asks the legs for more than their no-load speed for > 0.2 s."""
    r = driven_run(params, compiled, "dancing", duration=4.0, drive="feedforward")
    assert metrics(r, params)["duty_saturated_longest_s"] > 0.2


def test_the_governor_limits_the_leg_speed_it_asks_for(params, compiled):
    backend = CompiledBackend(compiled)
    ctrl = PythonController(backend, drive="servo")
    ref = scenarios.step(params.sample_time)
    v_max = backend.constants["STEWART_GOVERNOR_LEG_SPEED"]
    y = np.array(compiled.measurement(ref.xi0)).ravel()
    dt = params.sample_time
    speeds, caught = [], None
    prev = None
    for k in range(400):
        ctrl.step(y, ref.q_des[k], ref.qd_des[k], ref.qdd_des[k])
        g = ctrl.governed.copy()
        if prev is not None:
            speeds.append(np.abs(compiled.leg_jacobian(prev) @ (g - prev)).max() / dt)
        if caught is None and np.array_equal(g, ref.q_des[k]):
            caught = k
        prev = g
    speeds = np.array(speeds)
    assert speeds.max() <= v_max * (1 + 1e-12)
    assert speeds.max() >= 0.99 * v_max          # it does move at the limit while far
    # the 8 cm step in z at 23 mm/s: caught after about 3.5 s, then it is the reference
    assert caught is not None and 2.0 < caught * dt < 4.0
    assert np.array_equal(ctrl.governed, ref.q_des[399])


def test_a_failed_law_gives_zero_duty(params, compiled):
    ctrl = PythonController(CompiledBackend(compiled), drive="servo")
    ref = scenarios.step(params.sample_time)
    y = np.array(compiled.measurement(ref.xi0)).ravel()
    st, _ = ctrl.step(y, ref.q_des[0], ref.qd_des[0], ref.qdd_des[0])
    assert st == 0 and np.abs(ctrl.duty).max() > 0
    bad = y.copy()
    bad[:6] = np.nan          # no legs at all on a fresh start: no estimate, no law
    ctrl.reset()
    st, F = ctrl.step(bad, ref.q_des[0], ref.qd_des[0], ref.qdd_des[0])
    assert st != 0 and np.all(np.isfinite(F))
    assert np.array_equal(ctrl.duty, np.zeros(6))


def test_potentiometer_legs_through_the_adc(params, compiled):
    c = CompiledBackend(compiled).constants
    lsb = (c["STEWART_ADC_MAX"] - c["STEWART_ADC_MIN"]) / 2 ** c["STEWART_ADC_BITS"]
    s = np.array([0.30, 0.3284, 0.35, 0.40, 0.10, 0.60])   # the last two beyond the ADC
    legs = potentiometer_legs(s, np.zeros(6), c, 1.0)
    assert np.abs(legs[:4] - s[:4]).max() <= 0.5 * lsb / c["STEWART_POT_GAIN"] + 1e-15
    # every reading is a whole number of ADC counts
    counts = (c["STEWART_POT_OFFSET"] + c["STEWART_POT_GAIN"] * legs - c["STEWART_ADC_MIN"]) / lsb
    assert np.allclose(counts, np.round(counts), atol=1e-6)
    # out of the ADC's range: clipped to its first and last count
    assert counts[4] == pytest.approx(0) and counts[5] == pytest.approx(2 ** c["STEWART_ADC_BITS"] - 1)
    noisy = potentiometer_legs(np.full(6, 0.35), np.ones(6), c, 1.0)
    assert noisy[0] - 0.35 == pytest.approx(c["STEWART_POT_NOISE_STD"] / c["STEWART_POT_GAIN"],
                                           abs=lsb / c["STEWART_POT_GAIN"])


def test_longest_run():
    mask = np.array([[0, 1], [1, 1], [1, 0], [1, 1], [0, 1]], dtype=bool)
    assert longest_run(mask) == 3
    assert longest_run(np.zeros((4, 2), dtype=bool)) == 0


@pytest.mark.slow
def test_the_servo_ignores_a_leg_the_estimator_rejects(params, compiled):
    """A 5 cm spike on one encoder for 0.1 s: the EKF gates it, and the servo
    must not act on it (100 duty/m x 5 cm would put that leg at full duty)."""
    from runtime_py.sim.faults import FaultSchedule, parse_fault

    ref = scenarios.step(params.sample_time)
    n = int(round(6.0 / params.sample_time)) + 1
    ref = scenarios.Reference(ref.name, ref.t[:n], ref.q_des[:n], ref.qd_des[:n],
                              ref.qdd_des[:n], ref.xi0)
    backend = CompiledBackend(compiled)
    runs = {}
    for spiked in (False, True):
        faults = (FaultSchedule([parse_fault("encoder-spike,leg=1,t=5,d=0.1,value=0.05",
                                             params.sample_time)], n, params.sample_time)
                  if spiked else None)
        runs[spiked] = simulate(ref, params, backend, SimOptions(actuators="p16"),
                                faults=faults)
    k = slice(500, 510)
    assert np.all(runs[True].status[k] == WARN_GATED)          # gated throughout
    # what differs is the servo's own correction of leg 1, which the fault-free run
    # applies and the gated one does not: 100 duty/m times leg 1's sub-millimetre
    # error as it drifts unservoed (0.072 at the tenth sample, measured with the
    # gyro bias states); acting on the spike would give 100 x 5 cm, clipped at 1.
    # Magnitudes: at rest leg 1's motor needs almost no force, so its duty sits at
    # the bridge's dead band, +-V_0 / V_s = +-0.15, its sign following the tiny
    # force's (both runs flip between the two from sample to sample)
    assert np.abs(np.abs(runs[True].duty[k, 0]) - np.abs(runs[False].duty[k, 0])).max() < 0.15
    assert np.abs(runs[True].duty[k, 0]).max() < 0.9
