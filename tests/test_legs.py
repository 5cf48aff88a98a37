"""The leg demand of a scenario (speeds and forces the actuators must deliver)."""
from __future__ import annotations

import numpy as np
import pytest

from runtime_py.studies.legs import reference_demand, run_demand, summary
from runtime_py.sim.scenarios import Reference, dancing
from runtime_py.sim.backends import CompiledBackend
from runtime_py.sim.loop import simulate
from runtime_py.sim.options import SimOptions


def _head(ref, n):
    return Reference(ref.name, ref.t[:n], ref.q_des[:n], ref.qd_des[:n], ref.qdd_des[:n], ref.xi0)


def test_reference_leg_speeds_are_the_rate_of_the_leg_lengths(compiled):
    """J qd against central differences of s(q_des(t)) on the smooth dancing reference."""
    ref = _head(dancing(), 500)
    d = reference_demand(ref, compiled)
    fd = (d["length"][2:] - d["length"][:-2]) / (2 * 0.01)
    np.testing.assert_allclose(d["speed"][1:-1], fd, rtol=0, atol=2e-6)
    # the forces at rest on the reference's pose are the holding forces there
    hold = compiled.fl_forces(ref.q_des[0], np.zeros(6), np.zeros(6))
    np.testing.assert_allclose(d["force"][0], compiled.fl_forces(ref.q_des[0], ref.qd_des[0],
                                                                 ref.qdd_des[0]))
    assert np.abs(d["force"][0] - hold).max() < 0.2


def test_run_demand_and_summary(params, compiled):
    ref = _head(dancing(), 300)
    res = simulate(ref, params, CompiledBackend(compiled), SimOptions(seed=0))
    d = run_demand(res, compiled)
    s = summary(d)
    assert s["peak_force"] == np.abs(res.F).max()
    assert s["peak_speed"] >= s["rms_speed"] > 0
    # the true leg speeds: differences of the true leg lengths agree (after the
    # start's fast transient, where differences over 0.02 s are too coarse)
    lengths = np.array([compiled.leg_lengths(x[:6]) for x in res.xi])
    fd = (lengths[2:] - lengths[:-2]) / 0.02
    assert np.abs(d["speed"][1:-1] - fd)[100:].max() < 1e-4


# --------------------------------------------------------------------------
# the P16 variants against a demand (the actuator issue's section 2)

def test_force_speed_line_is_the_drive_models(params):
    """legs' vectorized line against modelgen.drive's steady_force and no_load_speed,
    for each P16 gear ratio; line_speed inverts it."""
    from modelgen import drive as drv
    from runtime_py.studies.legs import P16_GEAR_RATIOS, line_force, line_speed, stall_force

    for n in P16_GEAR_RATIOS:
        d = params.drive.with_gear_ratio(n)
        v0 = drv.no_load_speed(d)
        v = np.linspace(1e-6, 0.999 * v0, 50)
        np.testing.assert_allclose(line_force(d, v), [drv.steady_force(d, 1.0, x) for x in v],
                                   rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(line_speed(d, line_force(d, v)), v, rtol=1e-9)
        assert abs(line_force(d, v0)) < 1e-6 * stall_force(d)
        assert line_force(d, 1.01 * v0) < 0 and line_speed(d, 1.01 * stall_force(d)) == 0
        assert stall_force(d) == pytest.approx(drv.steady_force(d, 1.0, 1e-12), rel=1e-9)
    # same motor and screw: speed ~ 1/N, force ~ N (the bridge drop and friction aside)
    f22, f256 = (stall_force(params.drive.with_gear_ratio(n)) for n in (22, 256))
    assert f256 / f22 == pytest.approx(256 / 22, rel=0.01)


def test_variant_verdict_sets_each_sample_against_the_line(params):
    from runtime_py.studies.legs import line_force, variant_verdict, verdict_text

    d = params.drive
    v0 = variant_verdict(d, {"speed": np.zeros((1, 6)), "force": np.zeros((1, 6))})["no_load_speed"]
    v = np.full((3, 6), 0.5 * v0)
    on_line = line_force(d, 0.5 * v0)
    just = variant_verdict(d, {"speed": v, "force": np.full((3, 6), on_line)})
    assert just["ratio"] == pytest.approx(1.0, abs=1e-9)
    under = variant_verdict(d, {"speed": v, "force": np.full((3, 6), 0.5 * on_line)})
    assert under["feasible"] and 0.5 < under["ratio"] < 1
    # the rotor's inertia counts: eta_d m_r |a| on top of the force
    a = 0.6 * on_line / (d.efficiency_driving * d.reflected_inertia)
    accel = variant_verdict(d, {"speed": v, "force": np.full((3, 6), 0.5 * on_line),
                                "accel": np.full((3, 6), -a)})
    assert not accel["feasible"] and accel["force_demand"] == pytest.approx(1.1 * on_line)
    assert verdict_text(accel) == f"no, {accel['ratio']:.2f}x"
    # faster than the no-load speed, or a force beyond the stall force while moving
    fast = variant_verdict(d, {"speed": np.full((1, 6), 2 * v0), "force": np.zeros((1, 6))})
    assert not fast["feasible"] and fast["ratio"] == pytest.approx(2.0) and fast["force_at_peak_speed"] < 0
    stall = variant_verdict(d, {"speed": np.full((1, 6), 1e-3), "force": np.full((1, 6), 1e4)})
    assert stall["ratio"] == np.inf and verdict_text(stall).startswith("no, F ")
    # at rest any force up to the stall force is feasible
    assert variant_verdict(d, {"speed": np.zeros((1, 6)), "force": np.full((1, 6), 100.0)})["feasible"]


def test_step_reference_jumps_dancing_does_not(compiled):
    from runtime_py.studies.legs import has_jumps
    from runtime_py.sim.scenarios import step

    assert has_jumps(reference_demand(_head(step(), 1200), compiled), 0.01)
    assert not has_jumps(reference_demand(_head(dancing(), 500), compiled), 0.01)


@pytest.mark.slow
def test_legs_command_prints_the_variants(capsys):
    """`runtime_py legs dancing`: the demand table as before, then one row per P16
    gear ratio and which can do the reference and the loop (docs/guides/legs.md)."""
    from runtime_py.cli.main import main

    assert main(["legs", "dancing"]) == 0
    out = capsys.readouterr().out
    assert "reference (exact linearization)          15.9 mm/s" in out
    assert "closed loop (default mode, seed 0)       51.2 mm/s" in out
    rows = {line.split()[0]: line for line in out.splitlines()
            if line.strip().startswith(("22:1", "64:1", "256:1"))}
    assert set(rows) == {"22:1", "64:1", "256:1"}
    assert "38.8 mm/s" in rows["22:1"] and "130.8 N" in rows["22:1"]
    assert "3.3 mm/s" in rows["256:1"] and "1521.5 N" in rows["256:1"]
    assert "yes, 0.415" in rows["22:1"] and "no, 1.34x" in rows["22:1"]
    assert "no, 1.20x" in rows["64:1"] and "no, 4.82x" in rows["256:1"]
    assert "feasible for the reference: 22:1" in out
    assert "feasible for the closed loop: none (closest 22:1, 1.34x too slow)" in out
