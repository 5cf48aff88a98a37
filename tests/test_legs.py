"""The leg demand of a scenario (speeds and forces the actuators must deliver)."""
from __future__ import annotations

import numpy as np

from runtime_py.legs import reference_demand, run_demand, summary
from runtime_py.scenarios import Reference, dancing
from runtime_py.sim import CompiledBackend, SimOptions, simulate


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
