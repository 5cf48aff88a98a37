"""Platform parameter files (TOML): loading and validation.

A parameter file describes one platform completely; see ``default_params.toml``
for the format, with every key documented. :func:`load_params` returns a frozen
:class:`Params`; every problem found is reported at once in one
:class:`ParameterError` whose lines name the field, the value and the rule.
"""
from __future__ import annotations

import hashlib
import json
import math
import tomllib
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import board as board_mod
from . import exact
from .board import BoardParams
from .drive import DRIVE_MODELS, DriveParams

DEFAULT_PARAMS_PATH = Path(__file__).with_name("default_params.toml")
SCHEMA_VERSION = 1
LEG_ENERGY_MODELS = ("complete", "paper_b9")
#: Two joints closer than this (m) are taken as coincident.
JOINT_MIN_SEPARATION = 1e-6
#: RK4 sub-steps per sample beyond this are refused (a run would crawl: the
#: plant's cost grows with them, its accuracy no longer: docs/guides/simulation.md "The plant's sub-steps")
MAX_PLANT_SUBSTEPS = 1000
#: samples the controllers' delayed-fusion ring buffer holds
#: (STEWART_LATENCY_BUFFER_SAMPLES): the fusion horizon is at most one less
LATENCY_BUFFER_SAMPLES = 16


class ParameterError(ValueError):
    """A parameter file breaks one or more rules; ``problems`` lists them."""

    def __init__(self, source: str, problems: list[str]):
        self.source = source
        self.problems = list(problems)
        if len(problems) == 1:
            super().__init__(f"invalid parameters in {source}: {problems[0]}")
        else:
            lines = "\n".join(f"  - {p}" for p in problems)
            super().__init__(f"invalid parameters in {source} ({len(problems)} problems):\n{lines}")


class ParameterWarning(UserWarning):
    """A parameter is allowed but physically suspect."""


@dataclass(frozen=True)
class Params:
    """Validated platform parameters, SI units.

    Arrays: ``base_joints``, ``platform_joints`` (6, 3), row i the joint of leg i
    in {B} and {P}; ``platform_inertia`` (3, 3) about the COM in {P};
    ``platform_com`` (3,); ``home_pose`` (6,) q = (x, y, z, phi, theta, psi);
    ``state_weight`` N (12, 12); ``input_weight`` O (6, 6) (and the paper's
    ``paper_state_weight``, ``paper_input_weight``); ``process_noise``,
    ``measurement_noise``, ``initial_covariance`` (12, 12): the paper's EKF
    tuning. Sensor standard deviations: ``leg_length_std`` (m),
    ``euler_angle_std`` (rad), ``body_rate_std`` (rad/s).
    """

    base_joints: np.ndarray
    platform_joints: np.ndarray
    platform_mass: float
    platform_inertia: np.ndarray
    platform_com: np.ndarray
    leg_energy: str
    bottom_mass: float
    bottom_com_distance: float
    bottom_inertia: float
    top_mass: float
    top_com_distance: float
    top_inertia: float
    min_length: float
    max_length: float
    min_force: float
    max_force: float
    gravity: float
    sample_time: float
    plant_substeps: int
    home_pose: np.ndarray
    state_weight: np.ndarray
    input_weight: np.ndarray
    paper_state_weight: np.ndarray
    paper_input_weight: np.ndarray
    process_noise: np.ndarray
    measurement_noise: np.ndarray
    initial_covariance: np.ndarray
    fk_max_iterations: int
    fk_tolerance: float
    leg_length_std: float = 2e-4
    euler_angle_std: float = 0.5 * math.pi / 180
    body_rate_std: float = 0.01
    leg_length_quantum: float = 0.0
    #: how late each sensor group's readings reach the controller, s (a whole
    #: number of samples): the age a reading has unless the caller gives one
    legs_latency: float = 0.0
    imu_latency: float = 0.0
    #: the fusion horizon, s: the EKF fuses at t - latency_limit, and a reading
    #: older than this is refused (default: the larger group latency)
    latency_limit: float = 0.0
    actuator_force_noise_std: float = 0.0
    leg_force_noise_std: float = 0.05
    initial_velocity_std: float = 0.01
    #: innovation gate: a channel whose innovation exceeds this many standard
    #: deviations of its own S is dropped from the update
    innovation_gate_sigma: float = 20.0
    #: random walk of the disturbance-acceleration state's translation, m/s^2 per sqrt(s)
    disturbance_rate_std: float = 0.003
    #: and of its rotation, rad/s^2 per sqrt(s)
    rotational_disturbance_rate_std: float = 0.02
    #: its initial standard deviation, m/s^2 (rad/s^2)
    initial_disturbance_std: float = 1.0
    #: random walk of the gyro-bias states, rad/s per sqrt(s)
    gyro_bias_rate_std: float = 1.0e-3
    #: their initial standard deviation, rad/s
    initial_gyro_bias_std: float = 0.05
    #: random walk of the leg-effectiveness states e (leg i delivers (1 + e_i)
    #: times the force the law commands), 1 per sqrt(s)
    leg_effectiveness_rate_std: float = 1.0e-4
    #: their initial standard deviation (e starts at 0)
    initial_leg_effectiveness_std: float = 0.1
    #: samples with no leg length accepted after which the estimate counts as lost
    reinit_after_s: float = 0.25
    #: references beyond these are refused: |qd_des| (m/s, rad/s), |qdd_des| (m/s^2, rad/s^2)
    max_reference_rate: np.ndarray = field(default_factory=lambda: np.array([0.5] * 3 + [2.0] * 3))
    max_reference_acceleration: np.ndarray = field(
        default_factory=lambda: np.array([20.0] * 3 + [50.0] * 3))
    #: the leg drive ([actuators]); ``drive.model == "ideal"``: force-source legs
    drive: DriveParams = field(default_factory=DriveParams)
    #: the board program's wiring, calibration, rates and budgets ([board])
    board: BoardParams = field(default_factory=BoardParams)
    #: [calibration]: what leg encoder k reads beyond the true joint-to-joint
    #: length (6,) m; the runtimes subtract it from the readings before fusion
    leg_length_offset: np.ndarray = field(default_factory=lambda: np.zeros(6))
    #: [calibration]: the corrections (6, 3) m already added to ``base_joints``
    #: and ``platform_joints`` (row i: leg i, in {B} and {P}), as given
    base_joint_correction: np.ndarray = field(default_factory=lambda: np.zeros((6, 3)))
    platform_joint_correction: np.ndarray = field(default_factory=lambda: np.zeros((6, 3)))
    source_name: str = "<memory>"
    sha256: str = ""
    raw: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def disturbance_rate_stds(self) -> np.ndarray:
        """(6,) the random walk's rate of each disturbance coordinate: the
        translation's three (m/s^2 per sqrt(s)), then the rotation's (rad/s^2
        per sqrt(s))."""
        return np.array([self.disturbance_rate_std] * 3 + [self.rotational_disturbance_rate_std] * 3)

    def replace(self, **changes) -> "Params":
        """A copy with some fields changed (e.g. massless legs for a test).

        The copy gets a hash of its own (of the original's and the changes), so
        that code generated from the original is never taken for the copy's.
        """
        from dataclasses import replace

        if "sha256" not in changes:
            tag = self.sha256 + repr(sorted((k, np.asarray(v).tolist()) for k, v in changes.items()))
            changes["sha256"] = hashlib.sha256(tag.encode()).hexdigest()
            changes.setdefault("source_name", f"{self.source_name} (modified)")
        return replace(self, **changes)


# ---------------------------------------------------------------------------
# schema: section -> key -> kind ("required" keys have no default)

_GEOMETRY_PAIRS = ("base_radius", "platform_radius", "base_pair_centres_deg",
                   "platform_pair_centres_deg", "base_half_spacing_deg",
                   "platform_half_spacing_deg")
_GEOMETRY_EXPLICIT = ("base_joints", "platform_joints")

_SCHEMA = {
    "geometry": set(_GEOMETRY_PAIRS + _GEOMETRY_EXPLICIT),
    "platform": {"mass", "inertia", "com_offset"},
    "legs": {"energy", "bottom_mass", "bottom_com_distance", "bottom_inertia_transverse",
             "top_mass", "top_com_distance", "top_inertia_transverse",
             "min_length", "max_length", "min_force", "max_force"},
    "environment": {"gravity"},
    "simulation": {"sample_time", "plant_substeps", "home_pose", "actuator_force_noise_std"},
    "sensors": {"leg_length_std", "euler_angle_std_deg", "body_rate_std", "leg_length_quantum",
                "legs_latency", "imu_latency", "latency_limit"},
    "control": {"state_weight", "input_weight", "paper_state_weight", "paper_input_weight",
                "max_reference_rate", "max_reference_acceleration"},
    "estimation": {"process_noise", "measurement_noise", "initial_covariance",
                   "leg_force_noise_std", "initial_velocity_std", "innovation_gate_sigma",
                   "disturbance_rate_std", "rotational_disturbance_rate_std",
                   "initial_disturbance_std", "reinit_after_s",
                   "gyro_bias_rate_std", "initial_gyro_bias_std",
                   "leg_effectiveness_rate_std", "initial_leg_effectiveness_std"},
    "forward_kinematics": {"max_iterations", "tolerance"},
    # optional as a whole: without it the legs are ideal force sources and the
    # drive functions are generated from the P16 defaults of modelgen.drive
    "actuators": {"model", "gear_ratio", "screw_lead", "supply_voltage", "bridge_drop",
                  "bridge_resistance", "motor_resistance", "torque_constant", "rotor_inertia",
                  "viscous_friction", "coulomb_friction", "efficiency_driving",
                  "efficiency_backdriven", "friction_smoothing_speed", "friction_compensation_speed",
                  "bridge_smoothing_voltage", "power_smoothing", "end_stop_stiffness",
                  "end_stop_damping", "plant_substeps", "governor_speed_fraction",
                  "disturbance_rate_std", "leg_servo_gain", "leg_servo_prediction_share",
                  "pot_gain", "pot_offset",
                  "pot_noise_std", "adc_bits", "adc_min", "adc_max"},
    # optional as a whole: the board program's pin map, calibration, rates and
    # budgets (modelgen/board.py); defaults: the wiring of docs/guides/board.md "Deployment on the myRIO"
    "board": set(board_mod.KEYS),
    # optional as a whole, every key default zeros: a kinematic calibration
    # (`runtime_py calibrate`, docs/calibration.md)
    "calibration": {"leg_length_offset", "base_joint_correction", "platform_joint_correction"},
}
_OPTIONAL_SECTIONS = {"actuators", "board", "calibration"}
#: a calibration entry larger than this (m) is a wrong table, not a calibration
MAX_CALIBRATION = 0.02
_OPTIONAL = {("platform", "com_offset"), ("legs", "energy"),
             ("estimation", "innovation_gate_sigma"), ("estimation", "disturbance_rate_std"),
             ("estimation", "rotational_disturbance_rate_std"),
             ("estimation", "initial_disturbance_std"), ("estimation", "reinit_after_s"),
             ("estimation", "gyro_bias_rate_std"), ("estimation", "initial_gyro_bias_std"),
             ("estimation", "leg_effectiveness_rate_std"),
             ("estimation", "initial_leg_effectiveness_std"),
             ("control", "max_reference_rate"), ("control", "max_reference_acceleration"),
             ("simulation", "actuator_force_noise_std"), ("sensors", "leg_length_quantum"),
             ("sensors", "legs_latency"), ("sensors", "imu_latency"), ("sensors", "latency_limit")}


class _Checker:
    """Collects problems instead of stopping at the first."""

    def __init__(self, doc: dict):
        self.doc = doc
        self.problems: list[str] = []

    def fail(self, name: str, value, rule: str) -> None:
        self.problems.append(f"{name} = {_short(value)}: {rule}")

    def get(self, section: str, key: str):
        table = self.doc.get(section)
        return table.get(key, _MISSING) if isinstance(table, dict) else _MISSING

    def number(self, section, key, *, positive=False, nonneg=False):
        name = f"{section}.{key}"
        v = self.get(section, key)
        if v is _MISSING:               # reported once, as a missing key
            return math.nan
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.fail(name, v, "must be a number")
            return math.nan
        v = float(v)
        if not math.isfinite(v):
            self.fail(name, v, "must be finite")
        elif positive and v <= 0:
            self.fail(name, v, "must be > 0")
        elif nonneg and v < 0:
            self.fail(name, v, "must be >= 0")
        return v

    def integer(self, section, key, *, minimum=1, maximum=None):
        name = f"{section}.{key}"
        v = self.get(section, key)
        if v is _MISSING:
            return minimum
        if isinstance(v, bool) or not isinstance(v, int):
            self.fail(name, v, "must be an integer")
            return minimum
        if v < minimum:
            self.fail(name, v, f"must be >= {minimum}")
            return minimum
        if maximum is not None and v > maximum:
            self.fail(name, v, f"must be <= {maximum}")
            return maximum
        return v

    def array(self, section, key, shape):
        """A numeric array of the given shape, or None (problem recorded)."""
        name = f"{section}.{key}"
        v = self.get(section, key)
        if v is _MISSING:
            return None
        if _not_numeric(v):
            self.fail(name, v, f"must be a numeric array of shape {shape}")
            return None
        try:
            a = np.array(v, dtype=float)
        except (TypeError, ValueError):
            self.fail(name, v, f"must be a numeric array of shape {shape}")
            return None
        if a.shape != shape:
            self.fail(name, v, f"must be a numeric array of shape {shape}, got shape {a.shape}")
            return None
        if not np.all(np.isfinite(a)):
            self.fail(name, v, "must contain only finite numbers")
            return None
        return a

    def matrix(self, section, key, n, *, definite):
        """A symmetric n x n matrix given as a diagonal list or a full nested list.

        ``definite`` is "pd" (positive definite) or "psd" (semi-definite).
        """
        name = f"{section}.{key}"
        v = self.get(section, key)
        if isinstance(v, list) and v and not isinstance(v[0], list):
            a = self.array(section, key, (n,))
            a = None if a is None else np.diag(a)
        else:
            a = self.array(section, key, (n, n))
        if a is None:
            return np.full((n, n), np.nan)
        if not np.allclose(a, a.T, rtol=0, atol=1e-12 * max(1.0, np.abs(a).max())):
            self.fail(name, v, "must be symmetric")
            return a
        eig = np.linalg.eigvalsh(a)
        tol = 1e-12 * max(1.0, np.abs(eig).max())
        if definite == "pd" and eig.min() <= tol:
            self.fail(name, v, f"must be symmetric positive definite (smallest eigenvalue {eig.min():.6g})")
        elif definite == "psd" and eig.min() < -tol:
            self.fail(name, v, f"must be symmetric positive semi-definite (smallest eigenvalue {eig.min():.6g})")
        return a


def _not_numeric(v) -> bool:
    """True if a (nested) list holds anything but ints and floats (bools and strings included)."""
    if isinstance(v, list):
        return any(_not_numeric(x) for x in v)
    return isinstance(v, bool) or not isinstance(v, (int, float))


_MISSING = object()


def _toml(value) -> str:
    """A value as TOML writes it (true, "text", [1.0, 2.0]), for messages."""
    if value is None or value is _MISSING:
        return "(missing)"
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else
                                            "-inf" if v == -math.inf else repr(v))
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + "}"
    return str(value)


def _short(value) -> str:
    s = _toml(value)
    return s if len(s) <= 120 else s[:117] + "..."


def _ring_joints(radius, centres_deg, half_deg, *, platform: bool) -> np.ndarray:
    c = np.asarray(centres_deg, dtype=float)
    if platform:
        # leg 2k+1 -> pair k-1, + half spacing; leg 2k+2 -> pair k, - half spacing
        angles = [a for k in range(3) for a in (c[k - 1] + half_deg, c[k] - half_deg)]
    else:
        angles = [a for k in range(3) for a in (c[k] - half_deg, c[k] + half_deg)]
    # correctly rounded: numpy's SIMD sin/cos promise no last bits across CPUs
    cos, sin = exact.cos_sin_deg(angles)
    return radius * np.stack([cos, sin, np.zeros(6)], axis=1)


def rotation_matrix_np(r) -> np.ndarray:
    """ZYX rotation Rz(psi) Ry(theta) Rx(phi) for r = (phi, theta, psi), numpy."""
    phi, theta, psi = r
    cx, sx, cy, sy, cz, sz = (np.cos(phi), np.sin(phi), np.cos(theta),
                              np.sin(theta), np.cos(psi), np.sin(psi))
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


def leg_lengths_np(base_joints, platform_joints, q) -> np.ndarray:
    """Leg lengths (6,) at pose q (6,), numpy (used for validation)."""
    q = np.asarray(q, dtype=float)
    legs = q[:3] + platform_joints @ rotation_matrix_np(q[3:]).T - base_joints
    return np.linalg.norm(legs, axis=1)


def _drive(ck: "_Checker", table: dict) -> DriveParams:
    """The [actuators] section: every key optional, defaults of DriveParams."""
    values = {}
    model = table.get("model", "ideal")
    if model not in DRIVE_MODELS:
        ck.fail("actuators.model", model, f"must be one of {', '.join(DRIVE_MODELS)}")
        model = "ideal"
    values["model"] = model
    positive = ("disturbance_rate_std", "gear_ratio", "screw_lead", "supply_voltage", "motor_resistance",
                "torque_constant", "rotor_inertia", "friction_smoothing_speed",
                "friction_compensation_speed",
                "bridge_smoothing_voltage", "power_smoothing", "end_stop_stiffness")
    nonneg = ("leg_servo_gain", "leg_servo_prediction_share", "bridge_drop", "bridge_resistance", "viscous_friction", "coulomb_friction",
              "end_stop_damping", "pot_noise_std", "adc_min")
    if "governor_speed_fraction" in table:
        v = table["governor_speed_fraction"]
        values["governor_speed_fraction"] = (float(v) if isinstance(v, (int, float))
                                             and not isinstance(v, bool) else math.nan)
    for key in positive + nonneg + ("pot_gain", "pot_offset", "adc_max",
                                    "efficiency_driving", "efficiency_backdriven"):
        if key in table:
            values[key] = ck.number("actuators", key, positive=key in positive,
                                    nonneg=key in nonneg)
    for key, maximum in (("plant_substeps", MAX_PLANT_SUBSTEPS), ("adc_bits", None)):
        if key in table:
            values[key] = ck.integer("actuators", key, minimum=1, maximum=maximum)
    d = DriveParams(**values)
    if not 0 < d.efficiency_driving <= 1:
        ck.fail("actuators.efficiency_driving", d.efficiency_driving, "must be in (0, 1]")
    if not -1 < d.efficiency_backdriven <= d.efficiency_driving:
        ck.fail("actuators.efficiency_backdriven", d.efficiency_backdriven,
                f"must be in (-1, actuators.efficiency_driving = {d.efficiency_driving}] "
                "(<= 0: the screw is self-locking)")
    if not d.leg_servo_prediction_share <= 1:
        ck.fail("actuators.leg_servo_prediction_share", d.leg_servo_prediction_share,
                "must be in [0, 1]")
    if "governor_speed_fraction" in table:
        ck.number("actuators", "governor_speed_fraction")
        if not 0 < d.governor_speed_fraction <= 1:
            ck.fail("actuators.governor_speed_fraction", d.governor_speed_fraction,
                    "must be in (0, 1]")
    if d.pot_gain == 0:
        ck.fail("actuators.pot_gain", d.pot_gain, "must not be 0")
    if not d.adc_max > d.adc_min:
        ck.fail("actuators.adc_max", d.adc_max, f"must be > actuators.adc_min = {d.adc_min}")
    if d.adc_bits > 24:
        ck.fail("actuators.adc_bits", d.adc_bits, "must be <= 24")
    return d


def _calibration(ck: "_Checker", table: dict) -> dict:
    """The [calibration] table's arrays (every key optional, default zeros):
    leg_length_offset (6,), base_joint_correction and platform_joint_correction
    (6, 3), all m, each entry finite and at most MAX_CALIBRATION in size."""
    shapes = {"leg_length_offset": (6,), "base_joint_correction": (6, 3),
              "platform_joint_correction": (6, 3)}
    out = {}
    for key, shape in shapes.items():
        value = ck.array("calibration", key, shape) if key in table else None
        if value is None:
            value = np.zeros(shape)
        elif np.all(np.isfinite(value)) and np.abs(value).max() > MAX_CALIBRATION:
            ck.fail(f"calibration.{key}", value.tolist(),
                    f"an entry exceeds {MAX_CALIBRATION} m: not a calibration of this platform")
        out[key] = np.where(np.isfinite(value), value, 0.0)
    return out


def validate(doc: dict, source: str = "<memory>", sha256: str = "") -> Params:
    """Check a parsed parameter document and build :class:`Params`.

    Raises :class:`ParameterError` listing every problem; warns with
    :class:`ParameterWarning` for allowed but unphysical values.
    """
    ck = _Checker(doc)
    if not isinstance(doc, dict):
        raise ParameterError(source, ["the document must be a TOML table"])
    # unknown / missing keys and sections
    for key, value in doc.items():
        if key == "schema":
            continue
        if key not in _SCHEMA:
            ck.fail(key, value if not isinstance(value, dict) else "{...}",
                    f"unknown section or key (known: schema, {', '.join(_SCHEMA)})")
        elif not isinstance(value, dict):
            ck.fail(key, value, "must be a table [" + key + "]")
    if isinstance(doc.get("schema"), bool) or doc.get("schema") != SCHEMA_VERSION:
        ck.fail("schema", doc.get("schema"), f"must be {SCHEMA_VERSION}")
    for section, keys in _SCHEMA.items():
        table = doc.get(section)
        if not isinstance(table, dict):
            if section not in doc and section not in _OPTIONAL_SECTIONS:
                ck.fail(section, None, "missing section")
            continue
        for key in table:
            if key not in keys:
                ck.fail(f"{section}.{key}", table[key],
                        f"unknown key (known: {', '.join(sorted(keys))})")
        if section == "geometry" or section in _OPTIONAL_SECTIONS:
            continue
        for key in sorted(keys):
            if key not in table and (section, key) not in _OPTIONAL:
                ck.fail(f"{section}.{key}", None, "missing key")
    # go on: the values present are checked too, so that one pass names every problem

    def table(name):
        t = doc.get(name)
        return t if isinstance(t, dict) else {}

    # geometry: either ring description or explicit joints, not both
    geo = table("geometry")
    has_pairs = [k for k in _GEOMETRY_PAIRS if k in geo]
    has_explicit = [k for k in _GEOMETRY_EXPLICIT if k in geo]
    base = plat = None
    if has_explicit and has_pairs:
        ck.fail("geometry", sorted(geo), "give either the ring keys "
                f"({', '.join(_GEOMETRY_PAIRS)}) or explicit joints "
                f"({', '.join(_GEOMETRY_EXPLICIT)}), not both")
    elif has_explicit:
        for k in _GEOMETRY_EXPLICIT:
            if k not in geo:
                ck.fail(f"geometry.{k}", None, "missing key (explicit joints need both)")
        if len(has_explicit) == 2:
            base = ck.array("geometry", "base_joints", (6, 3))
            plat = ck.array("geometry", "platform_joints", (6, 3))
    else:
        missing = [k for k in _GEOMETRY_PAIRS if k not in geo]
        for k in missing:
            ck.fail(f"geometry.{k}", None, "missing key")
        if not missing:
            before = len(ck.problems)
            rb = ck.number("geometry", "base_radius", positive=True)
            rp = ck.number("geometry", "platform_radius", positive=True)
            cb = ck.array("geometry", "base_pair_centres_deg", (3,))
            cp = ck.array("geometry", "platform_pair_centres_deg", (3,))
            hb = ck.number("geometry", "base_half_spacing_deg", positive=True)
            hp = ck.number("geometry", "platform_half_spacing_deg", positive=True)
            if cb is not None and cp is not None and len(ck.problems) == before:
                base = _ring_joints(rb, cb, hb, platform=False)
                plat = _ring_joints(rp, cp, hp, platform=True)
    for name, joints in (("geometry.base_joints", base), ("geometry.platform_joints", plat)):
        if joints is None:
            continue
        for i in range(6):
            for j in range(i + 1, 6):
                d = float(np.linalg.norm(joints[i] - joints[j]))
                if d < JOINT_MIN_SEPARATION:
                    ck.fail(name, joints.round(6).tolist(),
                            f"joints of legs {i + 1} and {j + 1} coincide "
                            f"(distance {d:.3g} m < {JOINT_MIN_SEPARATION:g} m)")

    mp = ck.number("platform", "mass", positive=True)
    ip = ck.array("platform", "inertia", (3, 3))
    if ip is not None:
        if not np.allclose(ip, ip.T, rtol=0, atol=1e-15):
            ck.fail("platform.inertia", ip.tolist(), "must be symmetric")
        else:
            moments = np.linalg.eigvalsh(ip)
            if moments.min() < -1e-15:
                ck.fail("platform.inertia", ip.tolist(),
                        f"must be positive semi-definite (principal moments {moments.round(6).tolist()})")
            elif moments[0] + moments[1] < moments[2] * (1 - 1e-12):
                warnings.warn(
                    f"{source}: platform.inertia has principal moments "
                    f"{', '.join(f'{m:.4g}' for m in moments)} kg m^2, which break the "
                    f"triangle inequality A + B >= C ({moments[0] + moments[1]:.4g} < "
                    f"{moments[2]:.4g}): no rigid body has this inertia. It is used as given.",
                    ParameterWarning, stacklevel=3)
    else:
        ip = np.full((3, 3), np.nan)
    com = ck.array("platform", "com_offset", (3,)) if "com_offset" in table("platform") else np.zeros(3)

    legs = table("legs")
    energy = legs.get("energy", "complete")
    if energy not in LEG_ENERGY_MODELS:
        ck.fail("legs.energy", energy, f"must be one of {', '.join(LEG_ENERGY_MODELS)}")
    mb = ck.number("legs", "bottom_mass", nonneg=True)
    lb = ck.number("legs", "bottom_com_distance", nonneg=True)
    ib = ck.number("legs", "bottom_inertia_transverse", nonneg=True)
    mt = ck.number("legs", "top_mass", nonneg=True)
    lt = ck.number("legs", "top_com_distance", nonneg=True)
    it = ck.number("legs", "top_inertia_transverse", nonneg=True)
    smin = ck.number("legs", "min_length", positive=True)
    smax = ck.number("legs", "max_length", positive=True)
    if smin >= smax:
        ck.fail("legs.max_length", smax, f"must be > legs.min_length = {smin}")
    if lt >= smin:
        ck.fail("legs.top_com_distance", lt,
                f"must be < legs.min_length = {smin} (the top part's COM must stay on the leg)")
    fmin = ck.number("legs", "min_force")
    fmax = ck.number("legs", "max_force")
    if fmin >= fmax:
        ck.fail("legs.max_force", fmax, f"must be > legs.min_force = {fmin}")

    g = ck.number("environment", "gravity", nonneg=True)
    dt = ck.number("simulation", "sample_time", positive=True)
    substeps = ck.integer("simulation", "plant_substeps", maximum=MAX_PLANT_SUBSTEPS)
    home = ck.array("simulation", "home_pose", (6,))

    nw = ck.matrix("control", "state_weight", 12, definite="psd")
    ow = ck.matrix("control", "input_weight", 6, definite="pd")
    nw_paper = ck.matrix("control", "paper_state_weight", 12, definite="psd")
    ow_paper = ck.matrix("control", "paper_input_weight", 6, definite="pd")
    qn = ck.matrix("estimation", "process_noise", 12, definite="psd")
    rn = ck.matrix("estimation", "measurement_noise", 12, definite="pd")
    p0 = ck.matrix("estimation", "initial_covariance", 12, definite="pd")
    sim = table("simulation")
    f_noise = (ck.number("simulation", "actuator_force_noise_std", nonneg=True)
               if "actuator_force_noise_std" in sim else 0.0)
    s_std = ck.number("sensors", "leg_length_std", positive=True)
    e_std = ck.number("sensors", "euler_angle_std_deg", positive=True)
    w_std = ck.number("sensors", "body_rate_std", positive=True)
    quantum = (ck.number("sensors", "leg_length_quantum", nonneg=True)
               if "leg_length_quantum" in table("sensors") else 0.0)
    latency = _latencies(ck, table("sensors"), dt)
    ekf_f = ck.number("estimation", "leg_force_noise_std", positive=True)
    ekf_v0 = ck.number("estimation", "initial_velocity_std", positive=True)
    est = table("estimation")
    ctl = table("control")
    optional = {}
    for key in ("innovation_gate_sigma", "disturbance_rate_std",
                "rotational_disturbance_rate_std", "initial_disturbance_std",
                "reinit_after_s", "gyro_bias_rate_std", "initial_gyro_bias_std",
                "leg_effectiveness_rate_std", "initial_leg_effectiveness_std"):
        if key in est:
            optional[key] = ck.number("estimation", key, positive=True)
    for key in ("max_reference_rate", "max_reference_acceleration"):
        if key in ctl:
            a = ck.array("control", key, (6,))
            if a is not None and np.any(a <= 0):
                ck.fail(f"control.{key}", a.tolist(), "must be > 0 in every coordinate")
            elif a is not None:
                optional[key] = a
    if "reinit_after_s" in optional and optional["reinit_after_s"] < dt:
        ck.fail("estimation.reinit_after_s", optional["reinit_after_s"],
                f"must be at least one sample (simulation.sample_time = {dt})")
    for name, m in (("estimation.measurement_noise", rn),):
        if np.all(np.isfinite(m)) and np.any(m - np.diag(np.diag(m))):
            ck.fail(name, m.tolist(), "must be diagonal: the estimator processes the twelve "
                    "channels one at a time (a sensor's noise is independent of the others)")
    drive = _drive(ck, table("actuators"))
    home_legs = None
    if base is not None and plat is not None and home is not None:
        home_legs = leg_lengths_np(base, plat, home)

    def board_warning(message):
        warnings.warn(f"{source}: {message}", ParameterWarning, stacklevel=4)
    board = board_mod.resolve(ck, table("board"), pot_gain=drive.pot_gain,
                              pot_offset=drive.pot_offset, sample_time=dt, min_length=smin,
                              max_length=smax, home_legs=home_legs, warn=board_warning)
    if "loop_rate" in table("board") and math.isfinite(dt) and dt > 0 \
            and abs(board.loop_rate * dt - 1) > 1e-9:
        board_warning(f"board.loop_rate = {board.loop_rate:g} Hz is not 1 / simulation."
                      f"sample_time = {1 / dt:g} Hz: the controller's discretization (EKF "
                      "prediction, LQR) assumes the sample time")
    fk_iter = ck.integer("forward_kinematics", "max_iterations")
    fk_tol = ck.number("forward_kinematics", "tolerance", positive=True)
    calibration = _calibration(ck, table("calibration"))
    if base is not None and plat is not None:
        base = base + calibration["base_joint_correction"]
        plat = plat + calibration["platform_joint_correction"]

    if base is not None and plat is not None and home is not None and not ck.problems:
        s_home = leg_lengths_np(base, plat, home)
        for i, s in enumerate(s_home):
            if not smin <= s <= smax:
                ck.fail("simulation.home_pose", home.tolist(),
                        f"leg {i + 1} is {s:.6g} m long there, outside the leg limits "
                        f"[legs.min_length, legs.max_length] = [{smin}, {smax}] m")
    if ck.problems:
        raise ParameterError(source, ck.problems)
    return Params(
        base_joints=base, platform_joints=plat, platform_mass=mp, platform_inertia=ip,
        platform_com=com, leg_energy=energy, bottom_mass=mb, bottom_com_distance=lb,
        bottom_inertia=ib, top_mass=mt, top_com_distance=lt, top_inertia=it,
        min_length=smin, max_length=smax, min_force=fmin, max_force=fmax, gravity=g,
        sample_time=dt, plant_substeps=substeps, home_pose=home, state_weight=nw,
        input_weight=ow, paper_state_weight=nw_paper, paper_input_weight=ow_paper,
        process_noise=qn, measurement_noise=rn, initial_covariance=p0,
        fk_max_iterations=fk_iter, fk_tolerance=fk_tol, leg_length_std=s_std,
        euler_angle_std=math.radians(e_std), body_rate_std=w_std, leg_length_quantum=quantum,
        actuator_force_noise_std=f_noise, leg_force_noise_std=ekf_f,
        initial_velocity_std=ekf_v0, **latency, drive=drive, board=board, source_name=source,
        **optional, **calibration,
        sha256=sha256, raw=doc)


def _latencies(ck: _Checker, sensors: dict, dt: float) -> dict:
    """[sensors]' legs_latency, imu_latency and latency_limit (s): each >= 0 and
    a whole number of samples, the limit (default the larger latency) at least
    each latency and at most LATENCY_BUFFER_SAMPLES - 1 samples."""
    out = {}
    for key in ("legs_latency", "imu_latency", "latency_limit"):
        if key not in sensors:
            continue
        v = ck.number("sensors", key, nonneg=True)
        if not (math.isfinite(v) and v >= 0 and math.isfinite(dt) and dt > 0):
            continue
        n = v / dt
        if abs(n - round(n)) > 1e-9 * max(1.0, n):
            ck.fail(f"sensors.{key}", v, f"must be a whole number of samples "
                    f"(simulation.sample_time = {dt:g} s)")
            continue
        out[key] = round(n) * dt
    lags = [out.get(k, 0.0) for k in ("legs_latency", "imu_latency")]
    limit = out.setdefault("latency_limit", max(lags))
    if "latency_limit" in sensors and limit < max(lags) - 1e-12:
        ck.fail("sensors.latency_limit", sensors["latency_limit"],
                f"must be >= legs_latency and imu_latency (the fusion horizon: a reading "
                f"older is refused), here {max(lags):g} s")
    if math.isfinite(dt) and dt > 0 and round(limit / dt) > LATENCY_BUFFER_SAMPLES - 1:
        ck.fail("sensors.latency_limit" if "latency_limit" in sensors else "sensors",
                limit, f"the fusion horizon must be at most {LATENCY_BUFFER_SAMPLES - 1} "
                f"samples ({(LATENCY_BUFFER_SAMPLES - 1) * dt:g} s): the ring buffer's size")
    return out


def load_params(path: str | Path | None = None) -> Params:
    """Load and validate a parameter file (the shipped prototype when ``None``).

    Raises :class:`ParameterError` (a ``ValueError``) naming each bad field,
    ``FileNotFoundError`` if the file is missing.
    """
    path = DEFAULT_PARAMS_PATH if path is None else Path(path)
    if path.is_dir():
        raise ParameterError(str(path), ["is a folder, not a parameter file"])
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise
    except OSError as exc:
        raise ParameterError(str(path), [f"cannot be read ({exc.strerror or exc})"]) from None
    try:
        doc = tomllib.loads(data.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ParameterError(path.name, [f"not a valid TOML file: {exc}"]) from None
    return validate(doc, source=path.name, sha256=hashlib.sha256(data).hexdigest())


def loads_params(text: str, source: str = "<string>") -> Params:
    """Validate parameters given as TOML text (used by tests and scripts)."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(source, [f"not a valid TOML file: {exc}"]) from None
    return validate(doc, source=source, sha256=hashlib.sha256(text.encode()).hexdigest())
