"""MuJoCo as an independent plant (runtime_py/sim/plant_mujoco.py, modelgen/mjcf.py).

Figures measured with the default parameters, MuJoCo 3.3.7, RK4 with 10 steps
per 0.01 s sample, connect constraints solref (0.002 s, 1), solimp 0.9999:
- free dynamics: the hard-constrained accelerations from MuJoCo's own M,
  bias forces and constraint Jacobians agree with the generated
  forward_dynamics to 3.6e-14 (20 random states and forces); MuJoCo's
  soft-constrained mj_forward leaves out the constraints' dJ/dt qd and is off
  by up to 0.09 at the notes' reference state (q in m/s^2, rad/s^2).
- open loop under constant forces from random states: max |xi_mujoco -
  xi_plant_step| 1.8e-5 after 0.1 s, 7.1e-5 after 0.2 s, 1.6e-3 after 0.5 s
  (the platform is statically unstable: e-folding ~0.16 s).
- closed loop, default mode, seed 0: the loop on MuJoCo and the loop on the
  generated plant differ by 3.0e-8 over "dancing" (loop closure violation
  1.6e-8 m); step e_t final 0.0033, dancing 0.0037.
- closed loop against the linear sampled loop, started on the reference, true
  state fed back: "spin" max |q - q_des| 5.2e-4, "translate" max |qd - qd_des|
  3.2e-3. A controller model with the Coriolis term's sign flipped gives
  1.1e-2 and 3.8e-3, one without the leg parts' inertia 5.3e-4 and 4.5e-3;
  the two loops of "dancing" then differ by 2.7e-3 and 4.2e-4 (docs/guides/simulation.md, "MuJoCo
  plant": the mutation check).
"""
from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from conftest import random_pose  # noqa: E402
from modelgen.control_design import lqr_gain  # noqa: E402
from modelgen.mjcf import render_mjcf  # noqa: E402
from runtime_py.sim import scenarios  # noqa: E402
from runtime_py.studies.analysis import linear_sampled_loop  # noqa: E402
from runtime_py.report.metrics import metrics  # noqa: E402
from runtime_py.sim.plant_mujoco import MujocoPlant, load_model  # noqa: E402
from runtime_py.sim.scenarios import Reference  # noqa: E402
from runtime_py.sim.backends import CompiledBackend
from runtime_py.sim.loop import simulate
from runtime_py.sim.options import SimOptions  # noqa: E402

NOTES_STATICS = [(0.32, 0.32841996, 1.17917578), (0.36, 0.36750466, 1.16681745),
                 (0.40, 0.40676734, 1.15836609)]
NOTES_STATE = (np.array([0.01, -0.02, 0.36, 0.05, -0.04, 0.1]),
               np.array([0.1, -0.2, 0.15, 0.5, -0.3, 0.7]),
               np.array([2, 3, 1.5, 2.5, 1, 3.0]))
NOTES_QDD = np.array([0.467099412, -1.094230854, 8.376275666, -2.941122027,
                      -11.671594404, 13.573786213])


@pytest.fixture(scope="module")
def plant(params):
    return MujocoPlant(params, np.r_[params.home_pose, np.zeros(6)])


@pytest.fixture(scope="module")
def backend(compiled):
    return CompiledBackend(compiled)


def _random_state(rng, params, speed=0.3):
    return np.r_[random_pose(rng, params), rng.uniform(-speed, speed, 6)]


# ---- the model -----------------------------------------------------------------

def test_mjcf_is_rendered_from_the_parameters(params):
    xml = render_mjcf(params)
    assert xml.count("<connect ") == 6 and xml.count("<motor ") == 6
    assert xml.count('type="slide"') == 6 and xml.count('type="hinge"') == 12
    assert f'gravity="0 0 {-params.gravity!r}"' in xml
    m = load_model(params)
    assert m.nv == 6 + 6 * 3 and m.neq == 6 and m.nu == 6
    assert m.opt.timestep * 10 == pytest.approx(params.sample_time, rel=1e-15)


def test_the_dynamics_share_nothing_with_casadi_or_the_generated_code():
    """The MuJoCo side imports neither CasADi, nor the model, nor generated code."""
    import ast
    import modelgen.mjcf
    import runtime_py.sim.plant_mujoco
    for mod in (modelgen.mjcf, runtime_py.sim.plant_mujoco):
        tree = ast.parse(open(mod.__file__).read())
        names = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        names |= {n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
        assert not {m for m in names if m.split(".")[-1] in
                    ("casadi", "model", "codegen", "compiled", "sim")}, (mod.__name__, names)


def test_compiler_refuses_the_paper_inertia_so_it_is_set_after_compilation(params):
    """MuJoCo refuses the paper's platform inertia (notes, erratum 11); the
    compiled model carries it exactly, and zero moments about the legs' axes."""
    I = params.platform_inertia
    xml = ('<mujoco><worldbody><body><freejoint/><inertial pos="0 0 0" mass="1" fullinertia="'
           f'{I[0, 0]} {I[1, 1]} {I[2, 2]} {I[0, 1]} {I[0, 2]} {I[1, 2]}"/></body></worldbody></mujoco>')
    with pytest.raises(ValueError, match="inertia"):
        mujoco.MjModel.from_xml_string(xml)
    m = load_model(params)
    b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "platform")
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, m.body_iquat[b])
    R = R.reshape(3, 3)
    assert np.abs(R @ np.diag(m.body_inertia[b]) @ R.T - I).max() < 1e-15
    for name, moment in (("leg1_bottom", params.bottom_inertia), ("leg1_top", params.top_inertia)):
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
        assert list(m.body_inertia[b]) == [moment, moment, 0.0]


def test_state_and_measurement_round_trip(plant, params, compiled, rng):
    """Inverse kinematics closes the loop exactly; state and y read back from
    MuJoCo equal xi and the generated measurement."""
    for _ in range(10):
        xi = _random_state(rng, params)
        plant.set_state(xi)
        assert plant.constraint_violation() < 1e-12
        assert np.abs(plant.state - xi).max() < 1e-12
        assert np.abs(plant.measure() - compiled.measurement(xi).ravel()).max() < 1e-12


# ---- free dynamics against the generated model -----------------------------------

def test_hard_constrained_accelerations_match_forward_dynamics(plant, params, compiled, rng):
    for _ in range(20):
        xi = _random_state(rng, params, speed=0.5)
        F = rng.uniform(-3, 5, 6)
        plant.set_state(xi)
        qdd = compiled.forward_dynamics(xi[:6], xi[6:], F).ravel()
        assert np.abs(plant.hard_acceleration(F) - qdd).max() < 1e-10


def test_notes_reference_values(plant, params):
    """Static holding forces at three heights and the notes' reference qdd."""
    for z, s, f in NOTES_STATICS:
        plant.set_state(np.r_[0, 0, z, 0, 0, 0, np.zeros(6)])
        assert np.abs(plant.measure()[:6] - s).max() < 1e-8
        assert np.abs(plant.hard_acceleration(np.full(6, f))).max() < 1e-6
    q, qd, F = NOTES_STATE
    plant.set_state(np.r_[q, qd])
    assert np.abs(plant.hard_acceleration(F) - NOTES_QDD).max() < 1e-8
    # soft constraints: right at rest, off by the constraints' dJ/dt qd in motion
    assert 0.01 < np.abs(plant.soft_acceleration(F) - NOTES_QDD).max() < 0.15
    plant.set_state(np.r_[q, np.zeros(6)])
    assert np.abs(plant.soft_acceleration(F) - plant.hard_acceleration(F)).max() < 2e-3


def test_open_loop_trajectories_match_plant_step(params, compiled, rng):
    """0.1, 0.2, 0.5 s under constant forces: the holding forces of the start
    pose plus up to 0.1 N (the platform falls away from it: statically unstable)."""
    bounds = {10: 2e-6, 20: 6e-6, 50: 3e-4}          # measured 5.7e-7, 1.9e-6, 1.1e-4
    worst = dict.fromkeys(bounds, 0.0)
    for _ in range(8):
        xi = _random_state(rng, params, speed=0.1)
        F = compiled.fl_forces(xi[:6], np.zeros(6), np.zeros(6)).ravel() + rng.uniform(-0.1, 0.1, 6)
        mj = MujocoPlant(params, xi)
        x = xi.copy()
        for k in range(1, 51):
            mj.step(F)
            x = compiled.plant_step(x, F).ravel()
            if k in bounds:
                worst[k] = max(worst[k], np.abs(mj.state - x).max())
        assert mj.constraint_violation() < 1e-4                  # measured 1.8e-5 m
    assert all(worst[k] < bounds[k] for k in bounds), worst


# ---- closed loop ---------------------------------------------------------------

class _Watched(MujocoPlant):
    """A MuJoCo plant that records the largest loop-closure violation (m)."""

    violation = 0.0

    def step(self, forces):
        super().step(forces)
        self.violation = max(self.violation, self.constraint_violation())


@pytest.fixture(scope="module")
def dancing_runs(params, model, backend):
    """The default loop (EKF, noise seed 0) on dancing: MuJoCo and generated plant."""
    ref = scenarios.load("dancing")
    mj = _Watched(params, ref.xi0)
    t0 = time.perf_counter()
    r_mj = simulate(ref, params, backend, SimOptions(seed=0), plant=mj)
    wall = time.perf_counter() - t0
    r_gen = simulate(ref, params, backend, SimOptions(seed=0))
    return r_mj, r_gen, mj.violation, wall


@pytest.mark.slow
def test_closed_loop_targets_on_mujoco(dancing_runs, params, backend):
    """Default mode, seed 0: dancing e_t final <= 0.02 (measured 0.0037), step
    <= 0.01 (0.0033); the loop stays closed (violation 1.6e-8 m) and 20 s of
    dancing take seconds (1.4 s measured)."""
    r_mj, _, violation, wall = dancing_runs
    m = metrics(r_mj, params)
    assert m["plant"].startswith("MuJoCo")
    assert m["e_t_final"] <= 0.02 and m["saturated_time_s"] == 0.0
    assert violation < 1e-6
    assert wall < 15.0
    ref = scenarios.load("step")
    r = simulate(ref, params, backend, SimOptions(seed=0),
                 plant=MujocoPlant(params, ref.xi0))
    assert metrics(r, params)["e_t_final"] <= 0.01


@pytest.mark.slow
def test_closed_loop_on_mujoco_follows_the_loop_on_the_model(dancing_runs):
    """The whole loop (EKF, noise) on MuJoCo and on the controller's own model
    agree to 3e-8: any error in the controller's model (and so in the generated
    plant) shows here (a Coriolis sign error: 2.7e-3, no leg inertia: 4.2e-4)."""
    r_mj, r_gen, _, _ = dancing_runs
    assert np.abs(r_mj.xi - r_gen.xi).max() < 1e-6
    assert np.abs(r_mj.F - r_gen.F).max() < 1e-5


def _on_reference(name, params, amplitude, omega, duration=6.0):
    """Sines about (0, 0, 0.4, 0, 0, 0): amplitude (6,) m or rad, omega (6,) rad/s,
    with x, y and phi, theta a quarter period apart; xi0 on the reference, so
    the linear sampled loop stays on it exactly."""
    dt = params.sample_time
    t = np.arange(int(round(duration / dt)) + 1) * dt
    a, w = np.asarray(amplitude, float), np.asarray(omega, float)
    arg = np.outer(t, w) + np.array([0, np.pi / 2, 0, 0, np.pi / 2, 0])
    q = np.array([0, 0, 0.4, 0, 0, 0]) + a * np.sin(arg)
    qd, qdd = a * w * np.cos(arg), -a * w ** 2 * np.sin(arg)
    return Reference(name, t, q, qd, qdd, np.r_[q[0], qd[0]])


#: (amplitudes, angular frequencies, which error, bound): bounds 1.1-2x the
#: measured residual of the right model against the linear loop (first-order
#: hold: forces constant over a sample while M, h and J move), below what a
#: model error adds
MODEL_ERROR_CASES = {
    "spin": ([0, 0, 0, 0.15, 0.15, 0], [2] * 6, "q", 1e-3),          # measured 5.2e-4
    "translate": ([0.04, 0.04, 0.03, 0, 0, 0], [3] * 6, "qd", 3.6e-3),  # measured 3.2e-3
}


@pytest.mark.parametrize("case", sorted(MODEL_ERROR_CASES))
def test_closed_loop_on_mujoco_matches_the_linear_loop(case, params, backend):
    """Exact feedback linearization makes the loop the linear double integrator
    (the closed form ``linear_sampled_loop``); on an independent plant only a
    right model gets there. Started on the reference, so no transient hides
    the residual.
    "spin" kills a Coriolis sign error (1.1e-2), "translate" a model without
    the leg parts' inertia (4.5e-3)."""
    amplitude, omega, which, bound = MODEL_ERROR_CASES[case]
    ref = _on_reference(case, params, amplitude, omega)
    r = simulate(ref, params, backend,
                 SimOptions(use_ekf=False, sensor_noise=False, saturate=False),
                 plant=MujocoPlant(params, ref.xi0))
    err = r.xi - linear_sampled_loop(ref, lqr_gain(params, paper=False), params.sample_time,
                                     feedforward=True)
    residual = np.abs(err[:, :6] if which == "q" else err[:, 6:]).max()
    assert residual < bound


@pytest.mark.slow
def test_cli_sim_plant_mujoco(tmp_path, capsys):
    """`sim --plant mujoco` runs the loop on MuJoCo and names it in the metrics."""
    import json
    from runtime_py.cli.main import main
    out = tmp_path / "run"
    assert main(["sim", "dancing", "--plant", "mujoco", "--no-plots", "--out", str(out),
                 "--json", str(tmp_path / "m.json")]) == 0
    m = json.loads((tmp_path / "m.json").read_text())
    assert m["plant"].startswith("MuJoCo") and m["e_t_final"] <= 0.02
    assert "plant MuJoCo" in capsys.readouterr().out


@pytest.mark.slow
def test_cli_sim_plant_mujoco_records_the_plant_files_sha256(tmp_path):
    """`--plant mujoco --plant-params FILE`: the metrics and the provenance line
    carry the sha256 of FILE's bytes (computed here, independently), and the
    run is another platform's: the legs carry the extra 0.264 kg (their forces
    sum to at least its weight more, the legs being inclined)."""
    import hashlib
    import json
    from runtime_py.cli.main import main
    src = (Path(__file__).resolve().parents[1] / "modelgen" / "default_params.toml").read_text()
    assert "mass = 0.528" in src
    heavy = tmp_path / "heavy.toml"
    heavy.write_text(src.replace("mass = 0.528", "mass = 0.792", 1))
    runs = {}
    for name, extra in (("nominal", []), ("heavy", ["--plant-params", str(heavy)])):
        out = tmp_path / name
        assert main(["sim", "dancing", "--plant", "mujoco", "--no-plots", "--out", str(out),
                     "--json", str(out / "m.json")] + extra) == 0
        runs[name] = (json.loads((out / "m.json").read_text()),
                      np.loadtxt(out / "timeseries.csv", delimiter=",", skiprows=2))
    sha = hashlib.sha256(heavy.read_bytes()).hexdigest()
    m = runs["heavy"][0]
    assert m["plant_params_sha256"] == sha and m["plant"].startswith("MuJoCo")
    first = (tmp_path / "heavy" / "timeseries.csv").read_text().splitlines()[0]
    assert f"plant_params_sha256={sha}" in first
    extra = [ts[-500:, -6:].sum(axis=1).mean() for ts in (runs["heavy"][1], runs["nominal"][1])]
    assert extra[0] - extra[1] > 0.264 * 9.81
