"""``python -m modelgen`` as a new user meets it: ``init`` writes a commented
copy of the defaults and never over a file; a platform the legs cannot hold
is named (a warning), one whose controller cannot be designed refused in one
line (exit 2, nothing written); a warning raised deep in the generator is one
clean line.
"""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import modelgen
from modelgen.params import DEFAULT_PARAMS_PATH

REPO = Path(__file__).resolve().parents[1]


def modelgen_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "modelgen", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd or REPO)


def errors(proc) -> list[str]:
    return [line for line in proc.stderr.splitlines() if line.startswith("error:")]


def variant(tmp_path: Path, pattern: str, replacement: str) -> Path:
    """The default file with one line changed (the change asserted to happen)."""
    text = DEFAULT_PARAMS_PATH.read_text()
    changed, n = re.subn(pattern, replacement, text, count=1, flags=re.M)
    assert n == 1, pattern
    path = tmp_path / "variant.toml"
    path.write_text(changed)
    return path


def test_init_writes_the_defaults_commented(tmp_path):
    target = tmp_path / "my_platform.toml"
    proc = modelgen_cli("init", target)
    assert proc.returncode == 0, proc.stderr
    assert target.read_text() == DEFAULT_PARAMS_PATH.read_text()
    assert sum(line.lstrip().startswith("#") for line in target.read_text().splitlines()) > 50
    mine = modelgen.load_params(target)
    default = modelgen.load_params()
    assert mine.platform_mass == default.platform_mass
    np.testing.assert_array_equal(mine.base_joints, default.base_joints)
    assert "generate --params" in proc.stdout


@pytest.mark.parametrize("case", ["exists", "folder", "suffix", "no parent"])
def test_init_refuses_in_one_line_and_loses_nothing(case, tmp_path):
    existing = tmp_path / "mine.toml"
    existing.write_text("# my own platform, hours of work\n")
    target, expected = {
        "exists": (existing, "exists"),
        "folder": (tmp_path, "is a folder"),
        "suffix": (tmp_path / "mine.txt", "ends in .toml"),
        "no parent": (tmp_path / "nope" / "mine.toml", "is not a folder"),
    }[case]
    proc = modelgen_cli("init", target)
    assert proc.returncode == 2 and len(errors(proc)) == 1, proc.stderr
    assert expected in errors(proc)[0] and "Traceback" not in proc.stderr
    assert existing.read_text() == "# my own platform, hours of work\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine.toml"]


def test_a_platform_the_legs_cannot_hold_is_named(tmp_path):
    """50 kg on 50-N legs (84 N on leg 1 at home): generated (a study of force
    saturation wants such a platform) with one warning naming the leg and its force."""
    params = variant(tmp_path, r"^mass = 0\.528$", "mass = 50")
    proc = modelgen_cli("generate", "--params", params, "--out", tmp_path / "generated")
    assert proc.returncode == 0, proc.stderr
    warned = [line for line in proc.stderr.splitlines() if "cannot hold" in line]
    assert len(warned) == 1 and warned[0].startswith("warning: the legs cannot hold"), proc.stderr
    assert "leg 1 needs 84.19 N" in warned[0] and "[-50, 50] N" in warned[0], warned


@pytest.mark.slow
def test_the_run_of_a_platform_the_legs_cannot_hold_names_the_cause(tmp_path):
    """The 50 kg platform's run stopped at 0.17 s naming only a leg out of its
    limits: the stop now says why (compiles the variant's library: slow)."""
    params = variant(tmp_path, r"^mass = 0\.528$", "mass = 50")
    gen = tmp_path / "generated"
    assert modelgen_cli("generate", "--params", params, "--out", gen).returncode == 0
    proc = subprocess.run([sys.executable, "-m", "runtime_py", "sim", "step", "--params", params,
                           "--generated", gen, "--no-plots", "--out", tmp_path / "run"],
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 3, proc.stderr
    stop = [line for line in errors(proc) if "the run stops" in line]
    assert len(stop) == 1 and "the cause: the legs cannot hold this platform, leg 1 needs " \
        "84.19 N at the home pose, outside [-50, 50] N" in stop[0], proc.stderr
    assert "Traceback" not in proc.stderr


def test_a_mass_of_1e300_is_one_line(tmp_path):
    """The legs' warning, then the exact design's singular matrix: exit 2, one
    error line, no traceback, the output folder not created."""
    params = variant(tmp_path, r"^mass = 0\.528$", "mass = 1e300")
    out = tmp_path / "generated"
    proc = modelgen_cli("generate", "--params", params, "--out", out)
    assert proc.returncode == 2 and len(errors(proc)) == 1, proc.stderr
    assert "Traceback" not in proc.stderr and not out.exists()


def test_the_hold_check_is_the_statics(params, model):
    """The bound the check applies is J^-T G at home: the legs' forces balance
    the weight (J^T F = G, checked here apart), within the limits for the
    default platform, outside them for legs weaker than its largest force."""
    import warnings

    from modelgen.codegen import check_legs_hold
    from modelgen.params import ParameterWarning
    with warnings.catch_warnings():
        warnings.simplefilter("error", ParameterWarning)
        assert check_legs_hold(params, model)
    home = np.asarray(params.home_pose, dtype=float)
    F = np.asarray(model.fl_forces(home, np.zeros(6), np.zeros(6))).ravel()
    J = np.asarray(model.leg_jacobian(home))
    G = np.asarray(model.gravity_forces(home)).ravel()
    np.testing.assert_allclose(J.T @ F, G, rtol=1e-9, atol=1e-9)
    limit = 0.9 * abs(F).max()
    weaker = params.replace(max_force=limit, min_force=-limit)
    with pytest.warns(ParameterWarning, match="cannot hold"):
        assert not check_legs_hold(weaker, model)


def test_a_design_that_fails_is_one_line(tmp_path):
    """An inertia of 1e300 kg m^2: statics hold, the exact LQR/EKF design finds
    a singular matrix; one error line, exit 2, no traceback."""
    params = variant(tmp_path, r"^inertia = .*$",
                     "inertia = [[1e300, 0, 0], [0, 1e300, 0], [0, 0, 1e300]]")
    proc = modelgen_cli("generate", "--params", params, "--out", tmp_path / "generated")
    assert proc.returncode == 2 and len(errors(proc)) == 1, proc.stderr
    assert "design failed" in errors(proc)[0] and "Traceback" not in proc.stderr
    assert not (tmp_path / "generated").exists()


def test_a_warning_from_inside_the_generator_is_one_clean_line(tmp_path):
    """A rotor inertia far too small for the platform: the generator's
    ParameterWarning (raised while it builds the model) is one ``warning:``
    line, without Python's file:line, category and source line."""
    params = variant(tmp_path, r"^mass = 0\.528$", "mass = 20")
    proc = modelgen_cli("generate", "--params", params, "--out", tmp_path / "generated")
    warned = [line for line in proc.stderr.splitlines() if "reflected rotor inertia" in line]
    assert len(warned) == 1 and warned[0].startswith("warning: actuators:"), proc.stderr
    assert "ParameterWarning" not in proc.stderr and ".py:" not in proc.stderr, proc.stderr
