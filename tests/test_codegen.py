"""The generated C: equal to the symbolic model, reproducible, checked, atomic."""
import hashlib
import json
import re
import subprocess
import sys
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest

import modelgen
from modelgen import codegen, constants_emit
from modelgen.model import NE
from runtime_py.native.compiled import CompiledModel, build_library
from conftest import REPO, col, random_pose


def spd(rng, n, scale):
    a = rng.normal(size=(n, n))
    return scale * (a @ a.T + n * np.eye(n))


def test_compiled_equals_symbolic(compiled, model, params, rng):
    """Every generated function, compiled C vs CasADi's virtual machine, random inputs."""
    worst = {}
    for _ in range(10):
        q = random_pose(rng, params)
        qd, u = rng.normal(scale=0.5, size=6), rng.normal(size=6)
        F = rng.normal(scale=2, size=6)
        xi = np.concatenate([q, qd])
        cases = {"leg_lengths": [q], "leg_jacobian": [q], "mass_matrix": [q],
                 "bias_forces": [q, qd], "gravity_forces": [q], "inverse_dynamics": [q, qd, u],
                 "forward_dynamics": [q, qd, F], "fl_forces": [q, qd, u],
                 "dynamics_terms": [q, qd],
                 "measurement": [xi], "measurement_jacobian": [xi],
                 "measurement_and_jacobian": [np.concatenate([xi, rng.normal(scale=0.05, size=NE - 12)])], "control_terms": [q, qd, u],
                 "fk_newton": [np.array(model.leg_lengths(q)).ravel(), params.home_pose],
                 "plant_step": [xi, F],
                 "ekf_step": [np.concatenate([xi, rng.normal(size=NE - 12)]), spd(rng, NE, 1e-3), u,
                              np.array(model.measurement(xi)).ravel() + 1e-3 * rng.normal(size=12),
                              (rng.uniform(size=12) > 0.2).astype(float), spd(rng, NE, 1e-4),
                              rng.uniform(1e-6, 1e-2, size=12),
                              np.eye(NE) + 0.01 * rng.normal(size=(NE, NE)),
                              rng.normal(size=(NE, 6)),
                              np.vstack([np.eye(12, NE) + 0.01 * rng.normal(size=(12, NE)),
                                         np.eye(NE)[12:]]), 3.0],
                 "fl_lqr_control": [xi, xi + rng.normal(scale=0.01, size=12), u,
                                    rng.normal(size=(6, 12)), np.array([-1.0, 1.5])],
                 "leg_accel_bias": [q, qd],
                 "driven_dynamics": [xi, rng.uniform(-1, 1, size=6)],
                 "plant_step_driven": [xi, rng.uniform(-1, 1, size=6)],
                 "pot_voltage": [np.array(model.leg_lengths(q)).ravel()],
                 "duty_for_force": [F, rng.normal(scale=0.02, size=6),
                                    rng.normal(scale=0.5, size=6)]}
        from modelgen.plant import plant_parameters
        theta = plant_parameters(params)
        theta = theta * (1 + 0.02 * rng.normal(size=theta.size)) + 1e-3 * rng.normal(size=theta.size)
        cases.update({"plant_step_param": [xi, F, theta],
                      "plant_step_driven_param": [xi, rng.uniform(-1, 1, size=6), theta],
                      "measurement_param": [xi, theta]})
        cases["ekf_step_sparse"] = cases["ekf_step"]
        cases["drift_parity"] = [rng.normal(scale=1e-3, size=9), rng.normal(size=(9, 6)),
                                 rng.uniform(1e-8, 1e-6, size=9),
                                 (rng.uniform(size=9) > 0.2).astype(float),
                                 (rng.uniform(size=9) > 0.7).astype(float), 0.05]
        # the fast sample's three calls (modelgen/fast_sample.py) on plausible inputs
        x_est = np.concatenate([xi, rng.normal(scale=0.01, size=NE - 12)])
        y_meas = np.array(model.measurement(xi)).ravel() + 1e-3 * rng.normal(size=12)
        bounds = np.column_stack([y_meas - 1.0, y_meas + 1.0])
        stuck = np.column_stack([y_meas + 1e-3, np.ones(12), np.full(12, 3.0),
                                 np.full(12, 20.0), np.full(12, 1e-3)])
        cases["fast_predict"] = [x_est, u, 0.01 * rng.normal(size=(12, 12))]
        cases["fast_update"] = [x_est, np.array(model.measurement(xi)).ravel(),
                                rng.normal(size=(12, NE)), spd(rng, NE, 1e-3),
                                np.vstack([np.eye(12, NE) + 0.01 * rng.normal(size=(12, NE)),
                                           np.eye(NE)[12:]]),
                                rng.normal(size=(6, 12)), F, spd(rng, NE, 1e-4), y_meas,
                                rng.uniform(1e-6, 1e-2, size=12), 20.0, bounds, stuck,
                                rng.uniform(0, 2, size=(9, 2)),
                                [-0.5, 0.1, 1.5, 5.0, 12.0, 0.01, 1.0, 27.0, 1.0]]
        cases["fast_law"] = [x_est, np.column_stack([q, qd, u, np.full(6, 10.0),
                                                     np.full(6, 100.0)]),
                             rng.normal(size=(6, 12)),
                             [-100.0, 100.0, 1e-10, 0.2, 0.6, 0.1, 0.7, 0.5, 1e6, 1.0, 0.0,
                              -0.9, 1.0]]
        assert set(cases) == set(model.GENERATED)
        for name, args in cases.items():
            sym = getattr(model, name)(*args)
            sym = sym if isinstance(sym, (list, tuple)) else [sym]
            c = getattr(compiled, name)(*args)
            c = c if isinstance(c, tuple) else (c,)
            for s_out, c_out in zip(sym, c):
                s_out = np.array(s_out).reshape(np.shape(c_out) if np.ndim(c_out) == 2 else -1)
                scale = max(1.0, np.abs(s_out).max())
                err = np.abs(s_out - c_out).max() / scale
                worst[name] = max(worst.get(name, 0.0), err)
    for name, err in worst.items():
        assert err < 1e-12, f"{name}: relative difference {err:.2e}"


def test_manifest_describes_the_compiled_functions(compiled, params):
    man = compiled.manifest
    assert man["params_sha256"] == hashlib.sha256(
        Path(modelgen.params.DEFAULT_PARAMS_PATH).read_bytes()).hexdigest()
    import casadi
    assert man["casadi_version"] == casadi.__version__
    names = [f["name"] for f in man["functions"]]
    for required in ("leg_lengths", "leg_jacobian", "mass_matrix", "bias_forces",
                     "forward_dynamics", "fl_forces", "measurement", "measurement_jacobian",
                     "fk_newton", "plant_step"):
        assert required in names
    for f in man["functions"]:
        assert f["c_name"] == "stewart_" + f["name"]
        assert f["operations"] > 0
    shapes = {f["name"]: (f["inputs"], f["outputs"]) for f in man["functions"]}
    assert shapes["fl_forces"][1] == [{"name": "F", "shape": [6, 1]}]
    assert shapes["measurement_jacobian"][1] == [{"name": "dy_dxi", "shape": [12, 12]}]


def test_the_controllers_functions_are_generated_apart_from_the_others():
    """stewart_ctrl_model.c defines the C controller's functions
    (codegen.CONTROLLER_FUNCTIONS) and no other, stewart_fast.c the fast
    estimator's (codegen.FAST_FUNCTIONS) and no other, stewart.c every other
    one; stewart.h declares all of them (it includes the other two headers),
    the manifest names each one's file, and STEWART_CTRL_WORK_* are the
    largest of the controller's functions' work sizes."""
    gen = REPO / "generated"
    man = json.loads((gen / "manifest.json").read_text())
    assert man["c_sources"] == ["stewart_ctrl_model.c", "stewart_fast.c", "stewart.c"]
    assert man["c_fast_source"] == "stewart_fast.c"
    names = [f["name"] for f in man["functions"]]
    ctrl, fast = set(codegen.CONTROLLER_FUNCTIONS), set(codegen.FAST_FUNCTIONS)
    assert ctrl < set(names) and fast < set(names) and not ctrl & fast
    defined = {}
    for source in man["c_sources"]:
        text = (gen / source).read_text()
        defined[source] = set(re.findall(r"^CASADI_SYMBOL_EXPORT int stewart_(\w+)\(const "
                                         r"casadi_real\*\* arg", text, re.M))
    assert defined["stewart_ctrl_model.c"] == ctrl
    assert defined["stewart_fast.c"] == fast
    assert defined["stewart.c"] == set(names) - ctrl - fast
    for f in man["functions"]:
        assert f["c_file"] == ("stewart_ctrl_model.c" if f["name"] in ctrl
                               else "stewart_fast.c" if f["name"] in fast
                               else "stewart.c"), f["name"]
    assert '#include "stewart_fast.h"' in (gen / "stewart.h").read_text()
    ctrl_header = (gen / "stewart_ctrl_model.h").read_text()
    assert '#include "stewart_ctrl_model.h"' in (gen / "stewart.h").read_text()
    assert set(re.findall(r"^int stewart_(\w+)\(const", ctrl_header, re.M)) == ctrl
    params_h = (gen / "stewart_params.h").read_text()
    for key in ("arg", "res", "iw", "w"):
        want = max(f["work"][key] for f in man["functions"] if f["name"] in ctrl)
        assert re.search(rf"^#define STEWART_CTRL_WORK_{key.upper()} {want}\b", params_h,
                         re.M), key


def test_every_generated_file_has_a_header(params):
    """The parameter-dependent files name the parameters' sha256 and CasADi;
    the contracts' headers name their definition (they depend on neither)."""
    from modelgen import contracts_emit
    for name in codegen.GENERATED_FILES:
        text = (REPO / "generated" / name).read_text()
        head = text[:600]
        assert "Generated by modelgen" in head, name
        assert "Do not edit" in head, name
        if name in contracts_emit.C_HEADERS:
            assert "from modelgen/contracts/" in head and params.sha256 not in head, name
        else:
            assert params.sha256 in head, name
            assert "CasADi" in head, name


def test_params_header_constants_are_lossless(params):
    text = (REPO / "generated" / "stewart_params.h").read_text()
    block = text.split("STEWART_BASE_JOINTS[18] = {")[1].split("};")[0]
    values = np.array([float(v) for v in block.replace("\n", " ").split(",") if v.strip()])
    np.testing.assert_array_equal(values, params.base_joints.reshape(-1))   # column i = leg i
    k_block = text.split("STEWART_LQR_GAIN[72] = {")[1].split("};")[0]
    k = np.array([float(v) for v in k_block.replace("\n", " ").split(",") if v.strip()])
    from modelgen.control_design import lqr_gain
    np.testing.assert_array_equal(k.reshape(12, 6).T, lqr_gain(params))     # column-major


@pytest.mark.slow
def test_generation_is_deterministic(params):
    a = codegen.render(params)
    b = codegen.render(params)
    assert a == b


@pytest.mark.slow
def test_committed_generated_is_current(params):
    result = codegen.check(params, REPO / "generated")
    assert result.ok, result


def _changed_params(tmp_path, section, key, value):
    doc = tomllib.loads(modelgen.params.DEFAULT_PARAMS_PATH.read_text())
    text = modelgen.params.DEFAULT_PARAMS_PATH.read_text()
    old_line = next(l for l in text.splitlines() if l.startswith(f"{key} ="))
    path = tmp_path / "changed.toml"
    path.write_text(text.replace(old_line, f"{key} = {value}"))
    assert tomllib.loads(path.read_text())[section][key] != doc[section][key]
    return path


@pytest.mark.slow
def test_check_command_names_differing_files(tmp_path):
    changed = _changed_params(tmp_path, "platform", "mass", "0.6")
    cmd = [sys.executable, "-m", "modelgen", "check", "--params", str(changed),
           "--out", str(REPO / "generated")]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 1
    for name in ("stewart.c", "stewart.h", "stewart_ctrl_model.c",
                 "stewart_ctrl_model.h", "manifest.json", "stewart_params.h"):
        assert name in proc.stderr      # the hash in every header changed
    ok = subprocess.run([sys.executable, "-m", "modelgen", "check"], capture_output=True,
                        text=True, cwd=REPO)
    assert ok.returncode == 0, ok.stderr


@pytest.mark.slow
def test_regenerate_after_change_gives_other_dynamics(tmp_path):
    """A changed parameter reaches the compiled code (new library name, new numbers)."""
    changed = _changed_params(tmp_path, "platform", "mass", "0.6")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        p = modelgen.load_params(changed)
    out = tmp_path / "gen"
    codegen.generate(p, out)
    cm = CompiledModel(out, tmp_path / "build")
    F = cm.fl_forces(p.home_pose, np.zeros(6), np.zeros(6))
    assert np.all(F > 1.17917578 + 0.1)      # heavier platform, larger holding force
    assert cm.library_path != build_library(REPO / "generated", REPO / "build" / "host")


@pytest.mark.slow
def test_failed_generation_leaves_output_untouched(params, tmp_path, monkeypatch):
    out = tmp_path / "gen"
    codegen.generate(params, out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def broken(*a, **k):
        raise RuntimeError("simulated failure")
    monkeypatch.setattr(constants_emit, "lqr_gain", broken)
    with pytest.raises(RuntimeError, match="simulated failure"):
        codegen.generate(params, out)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["gen"]    # no leftovers


@pytest.mark.slow
def test_failed_write_leaves_output_untouched(params, tmp_path):
    out = tmp_path / "gen"
    files = codegen.generate(params, out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    bad = dict(files)
    bad["stewart.c"] = None          # writing this raises half-way through
    with pytest.raises(TypeError):
        codegen.write(bad, out)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["gen"]


@pytest.mark.slow
def test_generate_refuses_folder_with_foreign_files(params, tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    with pytest.raises(codegen.GenerationError, match="notes.txt"):
        codegen.generate(params, out)
    assert (out / "notes.txt").read_text() == "keep me"


def test_cli_rejects_bad_parameters_clearly(tmp_path):
    bad = _changed_params(tmp_path, "platform", "mass", "-1.0")
    out = tmp_path / "gen"
    proc = subprocess.run([sys.executable, "-m", "modelgen", "generate", "--params", str(bad),
                           "--out", str(out)], capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 2
    assert "platform.mass = -1.0: must be > 0" in proc.stderr
    assert not out.exists()


@pytest.mark.slow
def test_info_prints_operation_counts():
    proc = subprocess.run([sys.executable, "-m", "modelgen", "info"], capture_output=True,
                          text=True, cwd=REPO)
    assert proc.returncode == 0
    man = json.loads((REPO / "generated" / "manifest.json").read_text())
    for f in man["functions"]:
        line = next(l for l in proc.stdout.splitlines() if l.startswith(f["c_name"] + " "))
        assert (("" if f["operations_exact"] else "~") + str(f["operations"])) in line.split()


def test_all_inputs_and_outputs_are_dense(model):
    """The runtimes pass plain column-major arrays: no sparse storage anywhere."""
    for f in model.generated_functions():
        for sp in [f.sparsity_in(i) for i in range(f.n_in())] + \
                  [f.sparsity_out(i) for i in range(f.n_out())]:
            assert sp.nnz() == sp.numel(), f.name()


@pytest.mark.slow
def test_benchmark_has_inputs_for_every_generated_function(model, params):
    from modelgen.bench import sample_inputs
    inputs = sample_inputs(model, params)
    assert set(inputs) == set(model.GENERATED)
    for name, f in zip(model.GENERATED, model.generated_functions()):
        assert [np.size(v) for v in inputs[name]] == [f.nnz_in(i) for i in range(f.n_in())], name


def test_dynamics_terms_equal_the_separate_functions(model, params, rng):
    from conftest import random_pose
    for _ in range(5):
        q, qd = random_pose(rng, params), rng.normal(scale=0.5, size=6)
        M, h, J = (np.array(v) for v in model.dynamics_terms(q, qd))
        np.testing.assert_allclose(M, np.array(model.mass_matrix(q)), rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(h, np.array(model.bias_forces(q, qd)), rtol=1e-13, atol=1e-14)
        np.testing.assert_allclose(J, np.array(model.leg_jacobian(q)), rtol=1e-13, atol=1e-15)


def test_control_terms_and_merged_measurement_equal_the_separate_functions(model, params, rng):
    """tau of control_terms (inverse dynamics) is M u + h from the mass matrix
    (the kinetic energy's Hessian) and the bias forces; the merged
    measurement's non-zeros, put where measurement_jacobian_pattern says, are
    the dense Jacobian, which is exactly 0 everywhere else."""
    from conftest import random_pose
    row_start, cols = model.measurement_jacobian_pattern
    for _ in range(5):
        q, qd, u = random_pose(rng, params), rng.normal(scale=0.5, size=6), rng.normal(size=6)
        tau, J, s = (np.array(v) for v in model.control_terms(q, qd, u))
        M, h = np.array(model.mass_matrix(q)), np.array(model.bias_forces(q, qd)).ravel()
        np.testing.assert_allclose(tau.ravel(), M @ u + h, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(J, np.array(model.leg_jacobian(q)), rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(s.ravel(), np.array(model.leg_lengths(q)).ravel(), rtol=1e-15)
        xi = np.concatenate([q, qd])
        bias = rng.normal(scale=0.05, size=3)      # the gyro reads omega_p + b
        # (xi, d, e, b): d and the leg effectiveness e are not measured
        x = np.concatenate([xi, rng.normal(size=6), rng.normal(scale=0.1, size=6), bias])
        assert x.size == NE
        y, nz = (np.array(v).ravel() for v in model.measurement_and_jacobian(x))
        y_sensor = np.array(model.measurement(xi)).ravel()
        np.testing.assert_array_equal(y[:9], y_sensor[:9])
        np.testing.assert_allclose(y[9:], y_sensor[9:] + bias, rtol=0, atol=1e-15)
        H = np.zeros((12, NE))
        for i in range(12):
            H[i, cols[row_start[i]:row_start[i + 1]]] = nz[row_start[i]:row_start[i + 1]]
        np.testing.assert_array_equal(H[:, :12], np.array(model.measurement_jacobian(xi)))
        from modelgen.model import BIAS
        expected_state_columns = np.zeros((12, NE - 12))
        # d and e not measured, b in the gyro rows only
        expected_state_columns[9:, BIAS - 12:BIAS - 9] = np.eye(3)
        np.testing.assert_array_equal(H[:, 12:], expected_state_columns)


@pytest.mark.slow
def test_generation_checks_the_structure_the_c_prediction_uses(params, model):
    """The shipped tunings have it (d a random walk, Q block diagonal, A and B
    multiples of the identity in 6 x 6 blocks); a tuning without it is refused
    by name rather than emitted for a C prediction that would ignore the rest."""
    from dataclasses import replace
    from modelgen.control_design import physical_ekf_tuning
    t = physical_ekf_tuning(params, model)
    a_blocks, b_blocks = constants_emit._ekf_structure(t, "default")
    np.testing.assert_array_equal(np.kron(a_blocks, np.eye(6)), t.mean_transition[:18, :18])
    np.testing.assert_array_equal(np.kron(b_blocks, np.eye(6)), t.input_matrix[:18])
    np.testing.assert_array_equal(t.mean_transition[18:], np.eye(NE)[18:])   # b, pad held
    phis = t.transitions.copy()
    phis[3, 12, 0] = 1e-9                       # d driven by the pose
    qs = t.process_noises.copy()
    qs[0, 2, 14] = qs[0, 14, 2] = 1e-12         # process noise coupling xi and d
    a = t.mean_transition.copy()
    a[0, 1] = 1e-3                              # not a multiple of the identity
    a_b = t.mean_transition.copy()
    a_b[6, 18] = 1e-3                           # the gyro bias driving the motion
    for bad, match in ((replace(t, transitions=phis), "disturbance rows"),
                       (replace(t, mean_transition=a_b), "moves the gyro bias"),
                       (replace(t, process_noises=qs), "couples xi and d"),
                       (replace(t, mean_transition=a), "mean transition A")):
        with pytest.raises(constants_emit.GenerationError, match=match):
            constants_emit._ekf_structure(bad, "default")
