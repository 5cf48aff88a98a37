"""The rules a parameter file's sections must follow, one step per section.

:func:`modelgen.params.validate` runs these steps in the order of the file's
sections and builds :class:`modelgen.params.Params` of what they return. Each
step reads its section through a :class:`Checker`, which collects every problem
(one line each: the field, the value, the rule) instead of stopping at the
first, so that one pass names them all; a step returns what it read (NaN or
None where a value is bad) so that the later steps can still be checked.
The schema (every section and key a file may hold) and the limits the rules
check against are here too.
"""
from __future__ import annotations

import json
import math

import numpy as np

from . import board as board_mod
from . import exact
from .drive import DRIVE_MODELS, DriveParams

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


class Checker:
    """Collects problems instead of stopping at the first."""

    def __init__(self, doc: dict):
        self.doc = doc
        self.problems: list[str] = []

    def fail(self, name: str, value, rule: str) -> None:
        self.problems.append(f"{name} = {_short(value)}: {rule}")

    def table(self, name: str) -> dict:
        """Section ``name`` of the document ({} if it is missing or not a table)."""
        t = self.doc.get(name)
        return t if isinstance(t, dict) else {}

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



def check_sections(ck: Checker, doc: dict) -> None:
    """The document's outline: no unknown section or key, ``schema`` the
    version this generator reads, every required section and key present
    (the [geometry] keys are checked by :func:`geometry`: it has two forms)."""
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


def geometry(ck: Checker, geo: dict) -> tuple:
    """[geometry]: the joints (base, platform), each (6, 3) in {B} and {P}, of
    either the ring description (three pairs of joints on a circle) or the
    explicit joints, not both; None where they cannot be had. No two joints
    of one ring may coincide."""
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
    return base, plat


def legs(ck: Checker, table: dict) -> dict:
    """[legs]: the energy model, the two parts' masses, COM distances and
    transverse inertias, the stroke (min < max length, the top part's COM on
    the leg at the shortest) and the force limits (min < max), as the fields
    of :class:`modelgen.params.Params`."""
    energy = table.get("energy", "complete")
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
    return dict(leg_energy=energy, bottom_mass=mb, bottom_com_distance=lb, bottom_inertia=ib,
                top_mass=mt, top_com_distance=lt, top_inertia=it, min_length=smin,
                max_length=smax, min_force=fmin, max_force=fmax)


def simulation(ck: Checker) -> dict:
    """[environment]'s gravity and [simulation]'s sample time, the plant's RK4
    sub-steps per sample (at most MAX_PLANT_SUBSTEPS) and the home pose (6,)
    (None if bad), as the fields of :class:`modelgen.params.Params`."""
    g = ck.number("environment", "gravity", nonneg=True)
    dt = ck.number("simulation", "sample_time", positive=True)
    substeps = ck.integer("simulation", "plant_substeps", maximum=MAX_PLANT_SUBSTEPS)
    home = ck.array("simulation", "home_pose", (6,))
    return dict(gravity=g, sample_time=dt, plant_substeps=substeps, home_pose=home)


def weights_and_noises(ck: Checker) -> dict:
    """[control]'s LQR weights N (12, 12, semi-definite) and O (6, 6, definite),
    the default loop's and the paper's, and [estimation]'s paper tuning: the
    process noise Q (semi-definite), the measurement noise R and the initial
    covariance P0 (definite), each a diagonal or a full symmetric matrix."""
    return dict(
        state_weight=ck.matrix("control", "state_weight", 12, definite="psd"),
        input_weight=ck.matrix("control", "input_weight", 6, definite="pd"),
        paper_state_weight=ck.matrix("control", "paper_state_weight", 12, definite="psd"),
        paper_input_weight=ck.matrix("control", "paper_input_weight", 6, definite="pd"),
        process_noise=ck.matrix("estimation", "process_noise", 12, definite="psd"),
        measurement_noise=ck.matrix("estimation", "measurement_noise", 12, definite="pd"),
        initial_covariance=ck.matrix("estimation", "initial_covariance", 12, definite="pd"))


def sensors(ck: Checker, dt: float) -> dict:
    """The noise of what the controller reads: [simulation]'s actuator force
    noise, [sensors]' standard deviations of the leg lengths, Euler angles
    (given in degrees, kept in radians) and body rates, the leg encoders'
    quantum, and the sensor groups' latencies (:func:`latencies`)."""
    f_noise = (ck.number("simulation", "actuator_force_noise_std", nonneg=True)
               if "actuator_force_noise_std" in ck.table("simulation") else 0.0)
    s_std = ck.number("sensors", "leg_length_std", positive=True)
    e_std = ck.number("sensors", "euler_angle_std_deg", positive=True)
    w_std = ck.number("sensors", "body_rate_std", positive=True)
    quantum = (ck.number("sensors", "leg_length_quantum", nonneg=True)
               if "leg_length_quantum" in ck.table("sensors") else 0.0)
    latency = latencies(ck, ck.table("sensors"), dt)
    return dict(actuator_force_noise_std=f_noise, leg_length_std=s_std,
                euler_angle_std=math.radians(e_std), body_rate_std=w_std,
                leg_length_quantum=quantum, **latency)


def estimation(ck: Checker, dt: float, measurement_noise: np.ndarray) -> dict:
    """[estimation]'s default tuning: the legs' force noise, the initial
    velocity's standard deviation and the optional rates and priors of the
    disturbance, gyro-bias and leg-effectiveness states (each > 0), then
    [control]'s optional reference limits (> 0 in every coordinate); the
    re-initialization at least one sample after the last leg length, and R
    diagonal (the update runs channel by channel)."""
    ekf_f = ck.number("estimation", "leg_force_noise_std", positive=True)
    ekf_v0 = ck.number("estimation", "initial_velocity_std", positive=True)
    est = ck.table("estimation")
    ctl = ck.table("control")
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
    for name, m in (("estimation.measurement_noise", measurement_noise),):
        if np.all(np.isfinite(m)) and np.any(m - np.diag(np.diag(m))):
            ck.fail(name, m.tolist(), "must be diagonal: the estimator processes the twelve "
                    "channels one at a time (a sensor's noise is independent of the others)")
    return dict(leg_force_noise_std=ekf_f, initial_velocity_std=ekf_v0, **optional)


def forward_kinematics(ck: Checker) -> dict:
    """[forward_kinematics]: Newton's iteration count (>= 1) and tolerance (> 0)."""
    return dict(fk_max_iterations=ck.integer("forward_kinematics", "max_iterations"),
                fk_tolerance=ck.number("forward_kinematics", "tolerance", positive=True))


def actuators(ck: Checker, table: dict) -> DriveParams:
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


def calibration(ck: Checker, table: dict) -> dict:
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


def latencies(ck: Checker, sensors: dict, dt: float) -> dict:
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
