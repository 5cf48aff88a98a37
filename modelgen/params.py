"""Platform parameter files (TOML): loading and validation.

A parameter file describes one platform completely; see ``default_params.toml``
for the format, with every key documented. :func:`load_params` returns a frozen
:class:`Params`; every problem found is reported at once in one
:class:`ParameterError` whose lines name the field, the value and the rule.
The rules of each section are :mod:`modelgen.param_rules`; :func:`validate`
runs them in order and checks what spans sections (the platform's inertia, the
board against the legs and the sample time, the home pose against the legs).
"""
from __future__ import annotations

import dataclasses
import hashlib
import math
import tomllib
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import board as board_mod
from . import param_rules as rules
from .board import BoardParams
from .drive import DriveParams
from .param_rules import Checker

DEFAULT_PARAMS_PATH = Path(__file__).with_name("default_params.toml")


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
        if "sha256" not in changes:
            tag = self.sha256 + repr(sorted((k, np.asarray(v).tolist()) for k, v in changes.items()))
            changes["sha256"] = hashlib.sha256(tag.encode()).hexdigest()
            changes.setdefault("source_name", f"{self.source_name} (modified)")
        return dataclasses.replace(self, **changes)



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


def validate(doc: dict, source: str = "<memory>", sha256: str = "") -> Params:
    """Check a parsed parameter document and build :class:`Params`.

    Raises :class:`ParameterError` listing every problem; warns with
    :class:`ParameterWarning` for allowed but unphysical values.
    """
    ck = Checker(doc)
    if not isinstance(doc, dict):
        raise ParameterError(source, ["the document must be a TOML table"])
    rules.check_sections(ck, doc)
    # go on: the values present are checked too, so that one pass names every problem
    base, plat = rules.geometry(ck, ck.table("geometry"))
    platform = _platform(ck, source)
    legs = rules.legs(ck, ck.table("legs"))
    sim = rules.simulation(ck)
    dt, home = sim["sample_time"], sim["home_pose"]
    weights = rules.weights_and_noises(ck)
    sensors = rules.sensors(ck, dt)
    estimation = rules.estimation(ck, dt, weights["measurement_noise"])
    drive = rules.actuators(ck, ck.table("actuators"))
    home_legs = None
    if base is not None and plat is not None and home is not None:
        home_legs = leg_lengths_np(base, plat, home)
    board = _board(ck, source, drive, dt, legs, home_legs)
    fk = rules.forward_kinematics(ck)
    calibration = rules.calibration(ck, ck.table("calibration"))
    if base is not None and plat is not None:
        base = base + calibration["base_joint_correction"]
        plat = plat + calibration["platform_joint_correction"]

    if base is not None and plat is not None and home is not None and not ck.problems:
        _home_inside_stroke(ck, base, plat, home, legs["min_length"], legs["max_length"])
    if ck.problems:
        raise ParameterError(source, ck.problems)
    return Params(base_joints=base, platform_joints=plat, **platform, **legs, **sim, **weights,
                  **sensors, **estimation, **fk, drive=drive, board=board, source_name=source,
                  **calibration, sha256=sha256, raw=doc)


def _platform(ck: Checker, source: str) -> dict:
    """[platform]: the mass (> 0), the inertia (3, 3) about the COM (symmetric,
    semi-definite; a warning if its principal moments break the triangle
    inequality) and the COM's offset in {P} (default 0)."""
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
                # stacklevel: the caller of load_params (or of validate)
                warnings.warn(
                    f"{source}: platform.inertia has principal moments "
                    f"{', '.join(f'{m:.4g}' for m in moments)} kg m^2, which break the "
                    f"triangle inequality A + B >= C ({moments[0] + moments[1]:.4g} < "
                    f"{moments[2]:.4g}): no rigid body has this inertia. It is used as given.",
                    ParameterWarning, stacklevel=4)
    else:
        ip = np.full((3, 3), np.nan)
    com = ck.array("platform", "com_offset", (3,)) if "com_offset" in ck.table("platform") else np.zeros(3)
    return dict(platform_mass=mp, platform_inertia=ip, platform_com=com)


def _board(ck: Checker, source: str, drive: DriveParams, dt: float, legs: dict,
           home_legs) -> BoardParams:
    """[board] (:func:`modelgen.board.resolve`), its calibration defaulting to
    [actuators]', its loop rate to 1 / sample time, its leg margin inside the
    stroke; a warning if an explicit loop rate is not 1 / sample time."""
    def board_warning(message):
        # stacklevel: load_params from board.resolve, its caller from here (as ever)
        warnings.warn(f"{source}: {message}", ParameterWarning, stacklevel=5)
    board = board_mod.resolve(ck, ck.table("board"), pot_gain=drive.pot_gain,
                              pot_offset=drive.pot_offset, sample_time=dt,
                              min_length=legs["min_length"], max_length=legs["max_length"],
                              home_legs=home_legs, warn=board_warning)
    if "loop_rate" in ck.table("board") and math.isfinite(dt) and dt > 0 \
            and abs(board.loop_rate * dt - 1) > 1e-9:
        board_warning(f"board.loop_rate = {board.loop_rate:g} Hz is not 1 / simulation."
                      f"sample_time = {1 / dt:g} Hz: the controller's discretization (EKF "
                      "prediction, LQR) assumes the sample time")
    return board


def _home_inside_stroke(ck: Checker, base, plat, home, smin: float, smax: float) -> None:
    """Every leg at the home pose (of the calibrated joints) within the leg limits."""
    s_home = leg_lengths_np(base, plat, home)
    for i, s in enumerate(s_home):
        if not smin <= s <= smax:
            ck.fail("simulation.home_pose", home.tolist(),
                    f"leg {i + 1} is {s:.6g} m long there, outside the leg limits "
                    f"[legs.min_length, legs.max_length] = [{smin}, {smax}] m")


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
