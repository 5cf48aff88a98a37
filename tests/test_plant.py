"""The plant: RK4 around one shared forward-dynamics function, its sub-steps'
accuracy, and the parametric plant (modelgen/plant.py) against the plant
generated from a perturbed parameter file."""
from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
import scipy.integrate

import modelgen
from modelgen import plant as mp
from modelgen.params import validate
from runtime_py.bench.c_loop import old_plant_step  # the plant_step before issue 13

from conftest import random_pose


def _states(rng, params, model, n, speed=0.1):
    """n states around the home pose with rates of the closed loop's size and
    forces that accelerate them (N)."""
    xs, fs = [], []
    for _ in range(n):
        q = random_pose(rng, params, spread=0.5)
        qd = rng.normal(scale=speed, size=6)
        xs.append(np.concatenate([q, qd]))
        fs.append(np.array(model.fl_forces(q, qd, rng.normal(scale=0.5, size=6))).ravel())
    return np.array(xs), np.array(fs)


@pytest.fixture(scope="module")
def model4(params):
    """The model of the parameters with 4 sub-steps (the fold's loop in C)."""
    return modelgen.build_model(params.replace(plant_substeps=4))


@pytest.mark.parametrize("which", ["default", "4 sub-steps"])
def test_shared_plant_step_equals_the_old_construction_bit_for_bit(which, model, model4,
                                                                   params, rng):
    m = model if which == "default" else model4
    old = old_plant_step(m, m.params.plant_substeps)
    xs, fs = _states(rng, params, model, 12, speed=0.3)
    for xi, F in zip(xs, fs):
        assert np.array_equal(np.array(m.plant_step(xi, F)), np.array(old(xi, F)))


def test_compiled_plant_step_is_the_casadi_one(model, compiled, params, rng):
    xs, fs = _states(rng, params, model, 6)
    for xi, F in zip(xs, fs):
        np.testing.assert_allclose(compiled.plant_step(xi, F),
                                   np.array(model.plant_step(xi, F)).ravel(), rtol=0, atol=1e-15)


def _fine(compiled, xi, F, dt):
    """One sample of xi' = (qd, forward_dynamics(q, qd, F)) by scipy's DOP853."""
    def f(_, x):
        return np.concatenate([x[6:], compiled.forward_dynamics(x[:6], x[6:], F)])
    return scipy.integrate.solve_ivp(f, (0.0, dt), xi, method="DOP853", rtol=1e-13,
                                     atol=1e-15).y[:, -1]


def test_default_substeps_are_accurate_against_a_fine_integration(model, compiled, params, rng):
    """The default (1 sub-step) against DOP853 at rtol 1e-13, from states with
    the closed loop's rates: positions within 1e-9 m and angles within 1e-9 rad
    per sample (the sub-steps' table, docs/results/speed.md: at most 1.3e-10, 1.8e-10 over the loop's
    states), far below the sensor noise (2e-4 m, 8.7e-3 rad); and 2 sub-steps
    at least 10 times closer (fourth order: 16)."""
    assert params.plant_substeps == 1
    xs, fs = _states(rng, params, model, 5)
    errs = []
    for xi, F in zip(xs, fs):
        ref = _fine(compiled, xi, F, params.sample_time)
        one = compiled.plant_step(xi, F)
        two = np.array(_step_with(model, 2)(xi, F)).ravel()
        errs.append((np.abs(one - ref), np.abs(two - ref)))
    one = np.max([e[0] for e in errs], axis=0)
    two = np.max([e[1] for e in errs], axis=0)
    assert one[:3].max() < 1e-9 and one[3:6].max() < 1e-9 and one[6:].max() < 1e-8
    assert one.max() > 10 * two.max()


def _step_with(model, n):
    """plant_step with n sub-steps of the default model's forward dynamics."""
    from modelgen.physics import expand_sx, rk4_plant
    fd = expand_sx(model.forward_dynamics, "fd")
    return rk4_plant(lambda x, F: fd(x[:6], x[6:], F), [("F", 6)], model.params.sample_time / n,
                     n, "rk4", "step", ["xi", "F"])[1]


def test_substep_table_converges_at_fourth_order(model, params, rng):
    """modelgen.plant.substep_errors, the bench's table: halving the sub-step
    divides the error by about 2^4."""
    xs, fs = _states(rng, params, model, 8)
    e = mp.substep_errors(model, xs, fs, (1, 2, 4))
    for n in (1, 2):
        ratio = e[n] / e[2 * n]
        assert np.all(ratio > 10) and np.all(ratio < 25), (n, ratio)


# ---- the parametric plant ---------------------------------------------------------

def _variants(params):
    """(label, parameter document) of plants to perturb: the mismatch study's and
    more (the inertia's products, gravity, the drive)."""
    from runtime_py.studies.tables import mismatch_variants
    out = [v for v in mismatch_variants(params)[2:] if "+1 %" not in v[0]]
    doc = json.loads(json.dumps(params.raw))
    doc["platform"]["inertia"] = [[0.031, 0.012, 0.008], [0.012, 0.029, 0.011],
                                  [0.008, 0.011, 0.021]]
    doc["environment"]["gravity"] = 9.79
    doc["legs"]["min_length"], doc["legs"]["max_length"] = 0.28, 0.46
    doc.setdefault("actuators", {}).update(coulomb_friction=3.5e-4, rotor_inertia=1.3e-7,
                                           bridge_drop=2.16, torque_constant=6.5e-3,
                                           efficiency_driving=0.61, end_stop_stiffness=2e5)
    out.append(("inertia, gravity, stroke, drive", doc))
    return out


@pytest.mark.slow
def test_parametric_plant_equals_the_plant_generated_from_the_varied_file(params, model, rng):
    """Per sample, the generated parametric functions at theta of a varied file
    against the functions generated from that file: within 1e-12 relative."""
    xs, fs = _states(rng, params, model, 4)
    duties = rng.uniform(-0.6, 0.6, size=(4, 6))
    for label, doc in _variants(params):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            varied = validate(doc, label)
        mv, theta = modelgen.build_model(varied), mp.plant_parameters(varied)
        assert not mp.parametric_problems(varied, params)
        for xi, F, d in zip(xs, fs, duties):
            xd = np.concatenate([xi[:6], 0.05 * xi[6:]])
            for mine, theirs in ((model.plant_step_param(xi, F, theta), mv.plant_step(xi, F)),
                                 (model.plant_step_driven_param(xd, d, theta),
                                  mv.plant_step_driven(xd, d)),
                                 (model.measurement_param(xi, theta), mv.measurement(xi))):
                a, b = np.array(mine).ravel(), np.array(theirs).ravel()
                assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max(), label
        # and it is another plant: the nominal one differs
        assert not np.allclose(np.array(model.plant_step_param(xs[0], fs[0], theta)),
                               np.array(model.plant_step(xs[0], fs[0])), rtol=0, atol=1e-12)


def test_compiled_parametric_plant_at_the_nominal_parameters_is_the_plant(compiled, params,
                                                                         model, rng):
    theta = mp.plant_parameters(params)
    xs, fs = _states(rng, params, model, 4)
    for xi, F in zip(xs, fs):
        assert np.array_equal(compiled.plant_step_param(xi, F, theta), compiled.plant_step(xi, F))
        assert np.array_equal(compiled.measurement_param(xi, theta), compiled.measurement(xi))
        d = np.full(6, 0.3)
        assert np.array_equal(compiled.plant_step_driven_param(xi, d, theta),
                              compiled.plant_step_driven(xi, d))


def test_plant_parameters_name_every_entry(params):
    theta = mp.plant_parameters(params)
    assert theta.shape == (mp.N_PLANT_PARAMETERS,) == (len(set(mp.PLANT_PARAMETERS)),)
    assert theta[mp.index("platform.mass")] == params.platform_mass
    assert theta[mp.index("platform.inertia_xz")] == params.platform_inertia[0, 2]
    assert theta[mp.index("legs.top_inertia_transverse")] == params.top_inertia
    assert theta[mp.index("geometry.base_joints_4y")] == params.base_joints[3, 1]
    assert theta[mp.index("geometry.platform_joints_6z")] == params.platform_joints[5, 2]
    assert theta[mp.index("actuators.rotor_inertia")] == params.drive.rotor_inertia
    assert theta[mp.index("legs.max_length")] == params.max_length


def test_parametric_problems_name_the_settings_built_in(params):
    other = params.replace(plant_substeps=3, leg_energy="paper_b9")
    problems = mp.parametric_problems(other, params)
    assert problems == ["simulation.plant_substeps = 3, the generated parametric plant's is 1",
                        "legs.energy = 'paper_b9', the generated parametric plant's is "
                        "'complete'"]


@pytest.mark.parametrize("line, message", [
    ("plant_substeps = 0", "simulation.plant_substeps = 0: must be >= 1"),
    ("plant_substeps = 1.5", "simulation.plant_substeps = 1.5: must be an integer"),
    ("plant_substeps = 5000", "simulation.plant_substeps = 5000: must be <= 1000"),
    ("plant_substeps = 20                    # RK4 sub-steps per sample with the drive (0.5 ms)"
     "|plant_substeps = 1001", "actuators.plant_substeps = 1001: must be <= 1000"),
])
def test_bad_substeps_are_one_error_line(line, message, tmp_path):
    """`modelgen generate` names the key, the value and the rule, writes nothing."""
    import subprocess
    import sys
    from pathlib import Path
    text = (Path(__file__).resolve().parent.parent / "modelgen" / "default_params.toml").read_text()
    old, new = line.split("|") if "|" in line else ("plant_substeps = 1\n", line + "\n")
    assert old in text
    (tmp_path / "p.toml").write_text(text.replace(old, new))
    proc = subprocess.run([sys.executable, "-m", "modelgen", "generate", "--params", "p.toml",
                           "--out", "gen"], cwd=tmp_path, capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [f"error: invalid parameters in p.toml: {message}"]
    assert not (tmp_path / "gen").exists()
