"""Parameter files: the shipped default, and one test per validation rule.

Each invalid case starts from the shipped ``default_params.toml``, parsed with
``tomllib``, changes one thing in the dict and writes it back with the small
TOML writer below. The tests check that the problem line names the field and
gives the rule that was broken.
"""
from __future__ import annotations

import copy
import json
import math
import re
import subprocess
import sys
import tomllib
import warnings

import numpy as np
import pytest

import modelgen
from modelgen import ParameterError, ParameterWarning
from modelgen.params import DEFAULT_PARAMS_PATH

REPO = DEFAULT_PARAMS_PATH.parent.parent

RING_KEYS = ("base_radius", "platform_radius", "base_pair_centres_deg",
             "platform_pair_centres_deg", "base_half_spacing_deg",
             "platform_half_spacing_deg")
#: An inertia that meets the triangle inequality (0.02 + 0.02 >= 0.03).
PHYSICAL_INERTIA = [[0.02, 0.0, 0.0], [0.0, 0.02, 0.0], [0.0, 0.0, 0.03]]


# ---------------------------------------------------------------------------
# a minimal TOML writer: top-level scalars, then one [table] per dict; values
# are bools, ints, floats (nan and inf included), strings, nested lists and
# inline tables.

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _toml_key(key: str) -> str:
    return key if _BARE_KEY.match(key) else json.dumps(key)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # JSON string escapes are valid TOML basic-string escapes
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"cannot write {type(v).__name__} as TOML")


def to_toml(doc: dict) -> str:
    lines = [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in doc.items()
             if not isinstance(v, dict)]
    for name, table in doc.items():
        if isinstance(table, dict):
            lines += ["", f"[{_toml_key(name)}]"]
            lines += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------
# helpers

DEFAULT_TEXT = DEFAULT_PARAMS_PATH.read_text(encoding="utf-8")


@pytest.fixture
def doc() -> dict:
    """A fresh, mutable copy of the shipped parameters."""
    return copy.deepcopy(tomllib.loads(DEFAULT_TEXT))


def load(doc: dict) -> modelgen.Params:
    """Load a document that must be valid (the paper's inertia warning is ignored)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ParameterWarning)
        return modelgen.loads_params(to_toml(doc))


def problems_of(doc: dict) -> list[str]:
    """The problem lines of a document that must be rejected."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ParameterWarning)
        with pytest.raises(ParameterError) as info:
            modelgen.loads_params(to_toml(doc))
    err = info.value
    assert err.problems, "a ParameterError must list at least one problem"
    for p in err.problems:
        assert p in str(err)
    return err.problems


def assert_problem(doc: dict, field: str, *rule_fragments: str) -> str:
    """The document is rejected with a problem line "<field> = ...: <rule>"
    containing every fragment; returns that line."""
    problems = problems_of(doc)
    lines = [p for p in problems if p.startswith(f"{field} = ")]
    assert lines, f"no problem names {field!r}; got {problems}"
    for line in lines:
        if all(f in line.split(": ", 1)[1] for f in rule_fragments):
            return line
    raise AssertionError(f"no problem for {field!r} contains {rule_fragments}; got {lines}")


def set_value(doc: dict, dotted: str, value) -> None:
    section, key = dotted.split(".")
    doc[section][key] = value


def use_explicit_joints(doc: dict, base, platform) -> None:
    for k in RING_KEYS:
        del doc["geometry"][k]
    doc["geometry"]["base_joints"] = np.asarray(base, dtype=float).tolist()
    doc["geometry"]["platform_joints"] = np.asarray(platform, dtype=float).tolist()


def ring(radius: float, angles_deg) -> np.ndarray:
    a = np.deg2rad(np.asarray(angles_deg, dtype=float))
    return radius * np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1)


# ---------------------------------------------------------------------------
# the writer itself

def test_writer_round_trips_the_default_file(doc):
    assert tomllib.loads(to_toml(doc)) == doc


def test_writer_writes_non_finite_floats_and_nested_lists():
    d = {"t": {"a": math.nan, "b": -math.inf, "c": [[1, 2.5], [True, "x\"y"]]}}
    back = tomllib.loads(to_toml(d))["t"]
    assert math.isnan(back["a"]) and back["b"] == -math.inf
    assert back["c"] == [[1, 2.5], [True, "x\"y"]]


# ---------------------------------------------------------------------------
# the shipped file

def test_default_file_loads_with_triangle_inequality_warning():
    with pytest.warns(ParameterWarning, match="triangle inequality") as record:
        p = modelgen.load_params()
    assert isinstance(p, modelgen.Params)
    assert any("platform.inertia" in str(w.message) for w in record)
    with pytest.warns(ParameterWarning, match="triangle inequality"):
        q = modelgen.loads_params(DEFAULT_TEXT)
    np.testing.assert_array_equal(p.base_joints, q.base_joints)
    np.testing.assert_array_equal(p.platform_inertia,
                                  [[0.03, 0.01, 0.01], [0.01, 0.03, 0.01], [0.01, 0.01, 0.02]])


def test_default_file_values_and_hash():
    import hashlib

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ParameterWarning)
        p = modelgen.load_params()
        q = modelgen.load_params(DEFAULT_PARAMS_PATH)
    assert p.sha256 == q.sha256 == hashlib.sha256(DEFAULT_PARAMS_PATH.read_bytes()).hexdigest()
    assert p.source_name == DEFAULT_PARAMS_PATH.name
    assert p.platform_mass == 0.528
    assert p.leg_energy == "complete"
    assert (p.min_length, p.max_length) == (0.27, 0.47)
    np.testing.assert_array_equal(p.home_pose, [0, 0, 0.32, 0, 0, 0])
    np.testing.assert_array_equal(p.input_weight, 10 * np.eye(6))
    np.testing.assert_array_equal(np.diag(p.paper_state_weight),
                                  [30, 30, 5, 30, 30, 200, 3, 3, 1, 3, 3, 20])
    np.testing.assert_array_equal(p.paper_input_weight, 10 * np.eye(6))
    np.testing.assert_array_equal(np.diag(p.process_noise), [1] * 6 + [5] * 6)
    np.testing.assert_array_equal(np.diag(p.measurement_noise), [10] * 6 + [1] * 3 + [3] * 3)
    np.testing.assert_allclose(np.diag(p.initial_covariance), 1e-2 * np.array([100] * 6 + [1] * 6))
    assert p.state_weight.shape == p.initial_covariance.shape == (12, 12)


def test_physical_inertia_gives_no_warning(doc):
    doc["platform"]["inertia"] = PHYSICAL_INERTIA
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        p = modelgen.loads_params(to_toml(doc))
    assert [w for w in record if issubclass(w.category, ParameterWarning)] == []
    np.testing.assert_array_equal(p.platform_inertia, PHYSICAL_INERTIA)


def test_default_joint_angles_match_the_leg_numbering():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ParameterWarning)
        p = modelgen.load_params()
    base = ring(0.20, [-20, 20, 100, 140, 220, 260])
    platform = ring(0.16, [-40, 40, 80, 160, 200, 280])
    np.testing.assert_allclose(p.base_joints, base, rtol=0, atol=1e-15)
    np.testing.assert_allclose(p.platform_joints, platform, rtol=0, atol=1e-15)
    # the home leg length quoted in the file's comments
    legs = p.home_pose[:3] + p.platform_joints - p.base_joints
    np.testing.assert_allclose(np.linalg.norm(legs, axis=1), 0.3284, atol=5e-5)


# ---------------------------------------------------------------------------
# structure: keys, sections, schema version

@pytest.mark.parametrize("section, key", [("legs", "bottom_masss"), ("platform", "colour"),
                                          ("geometry", "base_radius_mm")])
def test_unknown_key_in_a_section(doc, section, key):
    doc[section][key] = 1.0
    assert_problem(doc, f"{section}.{key}", "unknown key", "known:")


def test_unknown_section(doc):
    doc["motors"] = {"stroke": 0.2}
    assert_problem(doc, "motors", "unknown section")


def test_unknown_top_level_key(doc):
    doc["version"] = 3
    assert_problem(doc, "version", "unknown section or key")


@pytest.mark.parametrize("field", ["legs.bottom_mass", "platform.inertia", "control.input_weight",
                                   "simulation.home_pose", "forward_kinematics.tolerance",
                                   "geometry.base_radius"])
def test_missing_key(doc, field):
    section, key = field.split(".")
    del doc[section][key]
    assert_problem(doc, field, "missing key")


def test_optional_keys_may_be_omitted(doc):
    del doc["platform"]["com_offset"]
    del doc["legs"]["energy"]
    p = load(doc)
    np.testing.assert_array_equal(p.platform_com, np.zeros(3))
    assert p.leg_energy == "complete"


@pytest.mark.parametrize("section", ["geometry", "legs", "control", "estimation",
                                     "forward_kinematics"])
def test_missing_section(doc, section):
    del doc[section]
    assert_problem(doc, section, "missing section")


def test_section_given_as_a_value(doc):
    doc["environment"] = 9.81
    assert_problem(doc, "environment", "must be a table [environment]")


@pytest.mark.parametrize("version", [2, 0, "1"])
def test_wrong_schema_version(doc, version):
    doc["schema"] = version
    assert_problem(doc, "schema", "must be 1")


def test_missing_schema_version(doc):
    del doc["schema"]
    assert_problem(doc, "schema", "must be 1")


def test_boolean_schema_version_is_rejected(doc):
    doc["schema"] = True
    assert_problem(doc, "schema", "must be 1")


# ---------------------------------------------------------------------------
# shapes

@pytest.mark.parametrize("field, value, shape", [
    ("platform.inertia", [[0.02, 0.0], [0.0, 0.02]], "(3, 3), got shape (2, 2)"),
    ("platform.com_offset", [0.0, 0.0], "(3,), got shape (2,)"),
    ("simulation.home_pose", [0.0, 0.0, 0.32, 0.0, 0.0], "(6,), got shape (5,)"),
    ("geometry.base_pair_centres_deg", [0.0, 120.0], "(3,), got shape (2,)"),
    ("control.state_weight", [1.0] * 11, "(12,), got shape (11,)"),
    ("control.input_weight", np.eye(5).tolist(), "(6, 6), got shape (5, 5)"),
    ("platform.inertia", [[0.02, 0.0, 0.0], [0.0, 0.02], [0.0, 0.0, 0.03]], "(3, 3)"),
])
def test_wrong_shape(doc, field, value, shape):
    set_value(doc, field, value)
    assert_problem(doc, field, "must be a numeric array of shape", shape)


def test_explicit_joints_with_five_rows(doc):
    base = ring(0.20, [-20, 20, 100, 140, 220, 260])
    platform = ring(0.16, [-40, 40, 80, 160, 200, 280])
    use_explicit_joints(doc, base[:5], platform)
    assert_problem(doc, "geometry.base_joints", "shape (6, 3), got shape (5, 3)")


# ---------------------------------------------------------------------------
# numbers: finite, positive, right type

@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("field", ["platform.mass", "environment.gravity", "legs.max_force",
                                   "geometry.base_half_spacing_deg"])
def test_non_finite_scalar(doc, field, value):
    set_value(doc, field, value)
    assert_problem(doc, field, "must be finite")


@pytest.mark.parametrize("field, value", [
    ("simulation.home_pose", [0.0, 0.0, math.nan, 0.0, 0.0, 0.0]),
    ("platform.inertia", [[0.03, 0.01, 0.01], [0.01, math.inf, 0.01], [0.01, 0.01, 0.02]]),
    ("control.state_weight", [30, 30, 5, 30, 30, -math.inf, 3, 3, 1, 3, 3, 20]),
    ("geometry.platform_pair_centres_deg", [60.0, math.nan, 300.0]),
])
def test_non_finite_array_entry(doc, field, value):
    set_value(doc, field, value)
    assert_problem(doc, field, "must contain only finite numbers")


@pytest.mark.parametrize("field, value, rule", [
    ("platform.mass", 0.0, "must be > 0"),
    ("platform.mass", -0.5, "must be > 0"),
    ("legs.bottom_mass", -0.1187, "must be >= 0"),
    ("legs.top_mass", -0.027, "must be >= 0"),
    ("legs.bottom_com_distance", -0.1, "must be >= 0"),
    ("legs.top_inertia_transverse", -1e-5, "must be >= 0"),
    ("geometry.base_radius", -0.20, "must be > 0"),
    ("geometry.platform_radius", 0.0, "must be > 0"),
    ("geometry.platform_half_spacing_deg", 0.0, "must be > 0"),
    ("legs.min_length", -0.27, "must be > 0"),
    ("environment.gravity", -9.81, "must be >= 0"),
    ("simulation.sample_time", 0.0, "must be > 0"),
    ("forward_kinematics.tolerance", 0.0, "must be > 0"),
    ("simulation.plant_substeps", 0, "must be >= 1"),
    ("forward_kinematics.max_iterations", -3, "must be >= 1"),
    ("estimation.disturbance_rate_std", 0.0, "must be > 0"),
    ("estimation.rotational_disturbance_rate_std", -1.0, "must be > 0"),
])
def test_non_positive_value(doc, field, value, rule):
    set_value(doc, field, value)
    assert_problem(doc, field, rule)


def test_a_file_without_the_rotation_s_walk_rate_gets_the_default(doc):
    """An older parameter file (no rotational_disturbance_rate_std) loads; d's
    rotation walks at the documented default, its translation as the file says."""
    del doc["estimation"]["rotational_disturbance_rate_std"]
    doc["estimation"]["disturbance_rate_std"] = 0.005
    p = load(doc)
    assert p.disturbance_rate_stds.tolist() == [0.005] * 3 + [0.02] * 3


def test_massless_legs_and_zero_gravity_are_allowed(doc):
    for key in ("bottom_mass", "top_mass", "bottom_inertia_transverse", "top_inertia_transverse"):
        doc["legs"][key] = 0.0
    doc["environment"]["gravity"] = 0.0
    p = load(doc)
    assert p.bottom_mass == p.top_mass == p.gravity == 0.0


@pytest.mark.parametrize("field, rule", [
    ("platform.mass", "must be a number"),
    ("legs.min_force", "must be a number"),
    ("simulation.plant_substeps", "must be an integer"),
    ("forward_kinematics.max_iterations", "must be an integer"),
])
def test_boolean_where_a_number_is_expected(doc, field, rule):
    set_value(doc, field, True)
    assert_problem(doc, field, rule)


def test_boolean_inside_an_array(doc):
    doc["simulation"]["home_pose"] = [True, 0.0, 0.32, 0.0, 0.0, 0.0]
    assert_problem(doc, "simulation.home_pose", "must be a numeric array")


@pytest.mark.parametrize("field, value, rule", [
    ("platform.mass", "0.528", "must be a number"),
    ("simulation.plant_substeps", 4.0, "must be an integer"),
    ("simulation.home_pose", "home", "must be a numeric array"),
    ("simulation.home_pose", [0.0, 0.0, 0.32, 0.0, 0.0, [0.0]], "must be a numeric array"),
])
def test_wrong_type(doc, field, value, rule):
    set_value(doc, field, value)
    assert_problem(doc, field, rule)


def test_strings_inside_an_array_are_rejected(doc):
    doc["simulation"]["home_pose"] = ["0", "0", "0.32", "0", "0", "0"]
    assert_problem(doc, "simulation.home_pose", "must be a numeric array")


@pytest.mark.parametrize("energy", ["quadratic", "Complete", 1])
def test_leg_energy_must_be_a_known_model(doc, energy):
    doc["legs"]["energy"] = energy
    assert_problem(doc, "legs.energy", "must be one of", "complete", "paper_b9")


def test_leg_energy_paper_b9_is_accepted(doc):
    doc["legs"]["energy"] = "paper_b9"
    assert load(doc).leg_energy == "paper_b9"


# ---------------------------------------------------------------------------
# platform inertia

def test_inertia_not_symmetric(doc):
    doc["platform"]["inertia"] = [[0.02, 0.001, 0.0], [0.0, 0.02, 0.0], [0.0, 0.0, 0.03]]
    assert_problem(doc, "platform.inertia", "must be symmetric")


def test_inertia_not_positive_semi_definite(doc):
    doc["platform"]["inertia"] = np.diag([0.01, 0.01, -0.02]).tolist()
    line = assert_problem(doc, "platform.inertia", "must be positive semi-definite")
    assert "-0.02" in line  # the offending principal moment is shown


# ---------------------------------------------------------------------------
# weights and covariances

@pytest.mark.parametrize("field, value, rule", [
    ("control.input_weight", [10, 10, 0, 10, 10, 10], "must be symmetric positive definite"),
    ("control.state_weight", [30, 30, 5, 30, 30, 200, 3, 3, -1, 3, 3, 20],
     "must be symmetric positive semi-definite"),
    ("estimation.process_noise", [1, 1, 1, 1, 1, -5, 5, 5, 5, 5, 5, 5],
     "must be symmetric positive semi-definite"),
    ("estimation.initial_covariance", [1.0] * 6 + [0.01] * 5 + [0.0],
     "must be symmetric positive definite"),
    ("estimation.measurement_noise", (np.eye(12) + np.diag(np.ones(11), 1)).tolist(),
     "must be symmetric"),
    # symmetric, positive diagonal, but indefinite: [[1, 2], [2, 1]] has eigenvalue -1
    ("control.input_weight",
     (np.eye(6) + np.kron(np.eye(3), [[0, 2], [2, 0]])).tolist(),
     "must be symmetric positive definite (smallest eigenvalue -1)"),
])
def test_weight_or_covariance_breaks_its_rule(doc, field, value, rule):
    set_value(doc, field, value)
    assert_problem(doc, field, rule)


def test_semi_definite_state_weight_and_process_noise_are_accepted(doc):
    doc["control"]["state_weight"] = [30, 30, 5, 30, 30, 200, 0, 0, 0, 0, 0, 0]
    doc["estimation"]["process_noise"] = [0] * 12
    p = load(doc)
    np.testing.assert_array_equal(np.diag(p.state_weight)[6:], 0)
    np.testing.assert_array_equal(p.process_noise, np.zeros((12, 12)))


def test_full_matrix_equals_its_diagonal_list(doc):
    diag = doc["control"]["state_weight"]
    doc["control"]["state_weight"] = np.diag(np.asarray(diag, dtype=float)).tolist()
    np.testing.assert_array_equal(load(doc).state_weight, np.diag(diag))


# ---------------------------------------------------------------------------
# geometry

def test_explicit_joints_with_two_identical_rows(doc):
    base = ring(0.20, [-20, 20, 100, 140, 220, 260])
    base[4] = base[1]
    use_explicit_joints(doc, base, ring(0.16, [-40, 40, 80, 160, 200, 280]))
    assert_problem(doc, "geometry.base_joints", "joints of legs 2 and 5 coincide")


def test_ring_geometry_with_coincident_joints(doc):
    # pairs at 0, 120, 240 deg with half spacing 60 deg: joints at -60, 60, 60, 180, 180, 300
    doc["geometry"]["base_half_spacing_deg"] = 60.0
    problems = problems_of(doc)
    base = [p for p in problems if p.startswith("geometry.base_joints = ")]
    assert any("joints of legs 2 and 3 coincide" in p for p in base), problems
    assert any("joints of legs 4 and 5 coincide" in p for p in base), problems
    assert any("joints of legs 1 and 6 coincide" in p for p in base), problems  # -60 == 300


def test_ring_keys_and_explicit_joints_together(doc):
    doc["geometry"]["base_joints"] = ring(0.20, [-20, 20, 100, 140, 220, 260]).tolist()
    doc["geometry"]["platform_joints"] = ring(0.16, [-40, 40, 80, 160, 200, 280]).tolist()
    assert_problem(doc, "geometry", "give either the ring keys", "base_joints", "not both")


def test_only_one_explicit_joint_array(doc):
    for k in RING_KEYS:
        del doc["geometry"][k]
    doc["geometry"]["base_joints"] = ring(0.20, [-20, 20, 100, 140, 220, 260]).tolist()
    assert_problem(doc, "geometry.platform_joints", "missing key", "need both")


def test_explicit_joints_equal_the_ring_description(doc):
    ring_params = load(doc)
    use_explicit_joints(doc, ring_params.base_joints, ring_params.platform_joints)
    assert "base_radius" not in doc["geometry"]
    explicit = load(doc)
    np.testing.assert_array_equal(explicit.base_joints, ring_params.base_joints)
    np.testing.assert_array_equal(explicit.platform_joints, ring_params.platform_joints)
    assert explicit.platform_mass == ring_params.platform_mass
    np.testing.assert_array_equal(explicit.state_weight, ring_params.state_weight)


# ---------------------------------------------------------------------------
# leg limits

@pytest.mark.parametrize("key, value", [("min_length", 0.35), ("max_length", 0.30)])
def test_leg_limits_exclude_the_home_pose(doc, key, value):
    doc["legs"][key] = value
    line = assert_problem(doc, "simulation.home_pose", "outside the leg limits",
                          "legs.min_length", "legs.max_length")
    assert "0.3284" in line  # the home leg length is shown


@pytest.mark.parametrize("max_length", [0.27, 0.2])
def test_max_length_not_above_min_length(doc, max_length):
    doc["legs"]["max_length"] = max_length
    assert_problem(doc, "legs.max_length", "must be > legs.min_length = 0.27")


def test_top_com_beyond_min_length(doc):
    doc["legs"]["top_com_distance"] = 0.27
    assert_problem(doc, "legs.top_com_distance", "must be < legs.min_length")


def test_max_force_not_above_min_force(doc):
    doc["legs"]["max_force"] = -50.0
    assert_problem(doc, "legs.max_force", "must be > legs.min_force = -50.0")


# ---------------------------------------------------------------------------
# reporting

def test_several_problems_are_reported_together(doc):
    doc["platform"]["mass"] = 0.0
    doc["legs"]["bottom_mass"] = -1.0
    doc["environment"]["gravity"] = math.nan
    doc["control"]["input_weight"] = [10, 10, 10, 10, 10, 0]
    doc["simulation"]["home_pose"] = [0.0] * 5
    doc["legs"]["energy"] = "none"
    problems = problems_of(doc)
    expected = {"platform.mass": "must be > 0", "legs.bottom_mass": "must be >= 0",
                "environment.gravity": "must be finite",
                "control.input_weight": "positive definite",
                "simulation.home_pose": "shape (6,)", "legs.energy": "must be one of"}
    for field, rule in expected.items():
        assert any(p.startswith(f"{field} = ") and rule in p for p in problems), (field, problems)
    assert len(problems) == len(expected)


def test_several_structural_problems_are_reported_together(doc):
    doc["legs"]["colour"] = "red"
    del doc["platform"]["mass"]
    del doc["estimation"]
    doc["schema"] = 7
    fields = {p.split(" = ")[0] for p in problems_of(doc)}
    assert fields == {"legs.colour", "platform.mass", "estimation", "schema"}


def test_error_is_a_value_error_naming_the_source(doc):
    doc["platform"]["mass"] = -1.0
    with pytest.raises(ValueError) as info:
        modelgen.loads_params(to_toml(doc), source="my_platform.toml")
    assert isinstance(info.value, ParameterError)
    assert info.value.source == "my_platform.toml"
    assert "invalid parameters in my_platform.toml" in str(info.value)
    assert info.value.problems == ["platform.mass = -1.0: must be > 0"]


# ---------------------------------------------------------------------------
# files and syntax

def test_load_params_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError):
        modelgen.load_params(tmp_path / "no_such_file.toml")


def test_invalid_toml_syntax_in_text():
    with pytest.raises(ParameterError) as info:
        modelgen.loads_params("schema = 1\n[platform\nmass = 1\n")
    assert "not a valid TOML file" in str(info.value)


def test_invalid_toml_syntax_in_file(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text(DEFAULT_TEXT.replace("mass = 0.528", "mass = = 0.528"), encoding="utf-8")
    with pytest.raises(ParameterError) as info:
        modelgen.load_params(path)
    assert info.value.source == "broken.toml"
    assert "not a valid TOML file" in info.value.problems[0]


def test_file_not_utf8(tmp_path):
    path = tmp_path / "latin1.toml"
    path.write_bytes(DEFAULT_TEXT.encode("utf-8") + "# caf\xe9\n".encode("latin-1"))
    with pytest.raises(ParameterError, match="not a valid TOML file"):
        modelgen.load_params(path)


def test_modified_file_loads_from_disk(tmp_path, doc):
    doc["platform"]["inertia"] = PHYSICAL_INERTIA
    doc["platform"]["mass"] = 1.25
    path = tmp_path / "heavier.toml"
    path.write_text(to_toml(doc), encoding="utf-8")
    p = modelgen.load_params(path)
    assert p.platform_mass == 1.25 and p.source_name == "heavier.toml"


def test_key_errors_do_not_hide_value_errors(doc):
    """One pass names every problem: an unknown key, a missing key and bad values."""
    doc["legs"]["colour"] = "red"
    del doc["legs"]["min_force"]
    doc["platform"]["mass"] = -1.0
    doc["sensors"]["body_rate_std"] = True
    problems = problems_of(doc)
    text = "\n".join(problems)
    assert 'legs.colour = "red": unknown key' in text, text
    assert "legs.min_force = (missing): missing key" in text, text
    assert "platform.mass = -1.0: must be > 0" in text, text
    # values as TOML writes them: true, not True; no numpy reprs
    assert "sensors.body_rate_std = true: must be a number" in text, text
    assert "True" not in text and "np." not in text
    assert len(problems) == 4, problems


def test_a_folder_or_unreadable_file_as_parameters_is_one_clean_error(tmp_path):
    for bad in (tmp_path, tmp_path / "binary.toml"):
        if bad.suffix:
            bad.write_bytes(b"\xff\xfe\x00 not text")
        with pytest.raises(ParameterError) as info:
            modelgen.load_params(bad)
        assert "\n" not in str(info.value)
    proc = subprocess.run([sys.executable, "-m", "modelgen", "check", "--params", str(tmp_path)],
                          capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines()[-1].startswith("error: ")
    assert "Traceback" not in proc.stderr and "is a folder" in proc.stderr


# ---- [actuators] (the leg drive) ----------------------------------------------

def test_actuators_section_is_optional_and_defaults_to_the_p16(doc):
    del doc["actuators"]
    p = load(doc)
    assert p.drive.model == "ideal"
    assert p.drive == modelgen.params.DriveParams()


def test_actuators_values_are_read(doc):
    doc["actuators"].update(model="p16", gear_ratio=64, efficiency_backdriven=-0.1)
    d = load(doc).drive
    assert (d.model, d.gear_ratio, d.efficiency_backdriven) == ("p16", 64.0, -0.1)
    # a gear change scales what the leg sees: G, so m_r with G^2 and F_c with G
    base = load(tomllib.loads(DEFAULT_TEXT)).drive
    assert d.transmission == pytest.approx(base.transmission * 64 / 22, rel=1e-12)
    assert d.reflected_inertia == pytest.approx(base.reflected_inertia * (64 / 22) ** 2, rel=1e-12)


@pytest.mark.parametrize("key, value, fragment", [
    ("model", "servo", "must be one of ideal, p16"),
    ("gear_ratio", 0, "must be > 0"),
    ("motor_resistance", -1.0, "must be > 0"),
    ("bridge_drop", -0.1, "must be >= 0"),
    ("efficiency_driving", 1.2, "must be in (0, 1]"),
    ("efficiency_backdriven", -1.0, "self-locking"),
    ("efficiency_backdriven", 0.9, "must be in (-1, actuators.efficiency_driving"),
    ("pot_gain", 0, "must not be 0"),
    ("adc_max", -1.0, "must be > actuators.adc_min"),
    ("adc_bits", 0, "must be >= 1"),
    ("plant_substeps", 2.5, "must be an integer"),
    ("governor_speed_fraction", 1.5, "must be in (0, 1]"),
    ("leg_servo_prediction_share", 1.5, "must be in [0, 1]"),
    ("leg_servo_prediction_share", -0.1, "must be >= 0"),
    ("torque_constant", "fast", "must be a number"),
])
def test_bad_actuator_values_are_named(doc, key, value, fragment):
    doc["actuators"][key] = value
    assert_problem(doc, f"actuators.{key}", fragment)


def test_actuator_problems_are_reported_together(doc):
    doc["actuators"].update(model="servo", gear_ratio=-2, stroke=0.2)
    problems = problems_of(doc)
    assert any(p.startswith("actuators.model = ") for p in problems)
    assert any(p.startswith("actuators.gear_ratio = ") for p in problems)
    assert any(p.startswith("actuators.stroke = ") and "unknown key" in p for p in problems)


# ---- [board] (the board program's wiring, rates and budgets) --------------------

def test_board_section_is_optional_and_defaults_to_the_shipped_wiring(doc):
    shipped = load(doc).board
    del doc["board"]
    b = load(doc).board
    assert b == shipped == modelgen.params.BoardParams()
    assert b.pwm == ("A/PWM0", "A/PWM1", "A/PWM2", "B/PWM0", "B/PWM1", "B/PWM2")
    assert b.pot == ("A/AI0", "A/AI1", "A/AI2", "B/AI0", "B/AI1", "B/AI2")
    assert (b.loop_rate, b.imu_source, b.estop_pin, b.rt_priority) == (100.0, "link", "A/DIO13", 70)
    s = b.pwm_setting
    assert (s.divider, s.counter_max, s.steps, s.achieved_hz) == (1, 1999, 2000, 20000.0)


def test_board_defaults_follow_the_actuators_and_the_sample_time(doc):
    del doc["board"]
    doc["actuators"].update(pot_gain=20.0, pot_offset=-5.0)
    doc["simulation"]["sample_time"] = 0.005
    b = load(doc).board
    assert b.pot_gain == (20.0,) * 6 and b.pot_offset == (-5.0,) * 6
    assert b.loop_rate == 200.0 and b.loop_period_ns == 5_000_000
    assert b.deadline_miss_window == 200 and b.saturation_budget_periods == 100


def test_board_values_are_read(doc):
    doc["board"].update(pot_gain=[24.1, 24.2, 24.4, 24.3, 24.1, 24.2], pot_offset=-6.5,
                        pwm_frequency=100.0, imu_source="i2c", imu_bus="B", imu_i2c_speed=100000,
                        estop_pin="", leg_margin=0.01, in1=["A/DIO0", "A/DIO2", "A/DIO4",
                                                           "C/DIO0", "B/DIO2", "B/DIO4"])
    b = load(doc).board
    assert b.pot_gain[2] == 24.4 and b.pot_offset == (-6.5,) * 6
    s = b.pwm_setting
    assert (s.divider, s.clock_select, s.counter_max) == (8, 4, 49999)
    assert (b.imu_source, b.imu_bus, b.imu_i2c_speed, b.estop_pin) == ("i2c", "B", 100000, "")
    assert b.in1[3] == "C/DIO0" and b.leg_margin == 0.01


@pytest.mark.parametrize("key, value, fragment", [
    ("pwm", ["A/PWM0", "A/PWM1", "A/PWM2", "B/PWM0", "B/PWM1"], "must be a list of 6 pin names"),
    ("pwm", ["A/PWM0", "A/PWM1", "A/PWM3", "B/PWM0", "B/PWM1", "B/PWM2"],
     'leg 3\'s "A/PWM3" is not a PWM channel'),
    ("pwm", ["A/PWM0", "A/PWM1", "A/PWM2", "B/PWM0", "B/PWM1", "C/PWM2"], "is not a PWM channel"),
    ("in1", ["A/DIO0", "A/AI1", "A/DIO4", "B/DIO0", "B/DIO2", "B/DIO4"], "not a DIO channel (it is AI)"),
    ("in2", ["A/DIO0", "A/DIO3", "A/DIO5", "B/DIO1", "B/DIO3", "B/DIO5"],
     "leg 1's IN2 A/DIO0 (MXP A pin 11) is already leg 1's IN1 A/DIO0"),
    ("in1", ["A/DIO0", "A/DIO2", "A/DIO4", "A/DIO8", "B/DIO2", "B/DIO4"],
     "leg 4's IN1 A/DIO8 (MXP A pin 27) is already leg 1's PWM (L298N EN) A/PWM0"),
    ("pot", ["A/AI0", "A/AI1", "A/AI2", "B/AI0", "B/AI1", "A/AI1"], "already leg 2's potentiometer"),
    ("estop_pin", "B/DIO5", "the E-stop input B/DIO5 (MXP B pin 21) is already leg 6's IN2"),
    ("estop_pin", "A/PWM0", 'must be a DIO channel'),
    ("estop_active", "sideways", 'must be one of "high", "low"'),
    ("pwm_frequency", 30000.0, "must be <= 25000 Hz"),
    ("pwm_frequency", 5.0, "must be >= 9.537 Hz"),
    ("pwm_frequency", -1.0, "must be > 0"),
    ("pwm_frequency", "fast", "must be a number"),
    ("imu_source", "spi", 'must be one of "link", "i2c", "uart"'),
    ("imu_bus", "C", 'must be one of "A", "B"'),
    ("imu_i2c_speed", 200000, "must be 100000 or 400000"),
    ("imu_i2c_address", 0x80, "must be in [8, 119]"),
    ("rt_priority", 99, "must be in [1, 98]"),
    ("rt_priority", 2.5, "must be an integer"),
    ("loop_rate", 0.0, "must be > 0"),
    ("loop_rate", 20000.0, "must be <= 10000 Hz"),
    ("deadline_miss_budget", -1, "must be >= 0"),
    ("link_timeout_periods", 0, "must be >= 1"),
    ("imu_timeout_periods", True, "must be an integer"),
    ("saturation_budget_s", 0.0, "must be > 0"),
    ("reinit_budget_s", -0.1, "must be > 0"),
    ("leg_margin", 0.2, "must leave some stroke"),
    ("leg_margin", 0.06, "puts the home pose's leg 1 (0.32842 m) outside [0.33, 0.41] m"),
    ("pot_gain", 0, "must not be 0"),
    ("pot_gain", [25.0] * 5, "must be a number (every leg) or a list of 6 numbers"),
    ("pot_gain", 50.0, "leg 1's potentiometer spans [7.675, 17.68] V"),
    ("pot_offset", [-6.75, -6.75, -6.75, -6.75, -6.75, -7.0], "outside B/AI2's input range [0, 5] V"),
])
def test_bad_board_values_are_named(doc, key, value, fragment):
    doc["board"][key] = value
    assert_problem(doc, f"board.{key}", fragment)


def test_the_i2c_imu_takes_its_pins(doc):
    doc["board"].update(imu_source="i2c", imu_bus="A", estop_pin="A/DIO14")
    assert_problem(doc, "board.imu_bus", "the IMU's I2C I2C.SCL A/DIO14", "already the E-stop input")
    doc["board"].update(imu_source="link")
    load(doc)                                   # the link needs no pin


def test_board_problems_are_reported_together(doc):
    doc["board"].update(pwm_frequency=30000.0, rt_priority=0, imu_source="can", colour="red",
                        in2=["A/DIO1", "A/DIO3", "A/DIO5", "B/DIO1", "B/DIO3", "B/DIO3"])
    problems = problems_of(doc)
    for field in ("board.pwm_frequency", "board.rt_priority", "board.imu_source", "board.colour",
                  "board.in2"):
        assert any(p.startswith(field + " = ") for p in problems), (field, problems)
    assert len(problems) == 5


def test_board_defaults_that_do_not_fit_warn_instead_of_failing(doc):
    """A platform without its own [board] calibration (a simulation) loads: the
    default potentiometer calibration over a longer stroke only warns."""
    del doc["board"]
    doc["legs"]["max_length"] = 0.5
    with pytest.warns(ParameterWarning, match="board.pot_gain .*default.*outside A/AI0's input range"):
        p = modelgen.loads_params(to_toml(doc))
    assert p.board.pot_gain == (22.5,) * 6


def test_a_loop_rate_off_the_sample_time_warns(doc):
    doc["board"]["loop_rate"] = 200.0
    with pytest.warns(ParameterWarning, match="board.loop_rate = 200 Hz is not 1 / simulation.sample_time"):
        p = modelgen.loads_params(to_toml(doc))
    assert p.board.loop_rate == 200.0
