"""The Python runtime's controller: the same algorithm as the C runtime's
(``runtime_c/src/stewart_controller.c``), on the generated functions.

Per sample, ``step(y, q_des, qd_des, qdd_des)``:

1. Each of the twelve channels of y is screened: a NaN, infinite or
   implausible reading (the limits of ``runtime_c``'s header) is dropped, the
   others are used. Then the stuck test (:mod:`runtime_py.reference.channel_health`): a
   channel that repeats its reading for its window while the others show
   noise is isolated (WARN_CHANNEL_ISOLATED), left out of the EKF and of any
   re-initialization until re-admitted; if the rest cannot fix the pose,
   ERR_UNOBSERVABLE. ``isolations()`` counts them per channel.
2. The reference is screened: non-finite, a rate or acceleration beyond the
   generated limits, or a pose with a leg within 5 mm of its limits is refused; the
   controller then holds the last valid pose at rest (before any: the estimate's).
3. The estimator state x = (q, qd, d, e, b) (27,), d the generalized disturbance
   acceleration, e the legs' effectiveness errors (leg i delivers (1 + e_i)
   times the force commanded), b the gyro bias (the body-rate channels read
   omega_p + b): started from
   forward kinematics of the legs at rest, d = e = b = 0; then per
   sample the generated ``ekf_step``: prediction with the covariance transition
   and process noise interpolated in the estimate's height, update one channel
   at a time, each channel gated against its innovation variance. Phi's e
   columns are the scheduled force inputs Phi_d M^-1 J^T times the forces
   commanded for the sample (:func:`force_columns`).
4. Health: if no leg length has been accepted for STEWART_REINIT_SAMPLES
   samples, or all six were usable and two or more gated for 3 samples
   running (one faulty encoder fails the gate alone), or the
   estimate leaves the workspace, or P is not symmetric
   positive definite, the estimate is lost: it is re-initialized from forward
   kinematics of the legs as soon as all six are usable (until then the mean is
   predicted, P held, and the law acts on that prediction).
5. The law at the estimate: u = qdd_des - K (xi_hat - xi_des) - d_hat (qdd_des
   only with feed-forward), F_des = J^-T (M u + h) saturated; the forces
   commanded are F_des / (1 + e_hat) (ideal legs; e_hat clamped to
   [LEG_EFFECTIVENESS_MIN, LEG_EFFECTIVENESS_MAX]) saturated, so the expected
   delivered force is F_des; the next prediction uses the acceleration of the
   expected forces (the paper's mode: u). A leg with e_hat below
   LEG_WEAK_EFFECTIVENESS is declared (ERR_LEG_WEAK).
6. With driven legs (``drive``, the P16 model of modelgen.drive), the forces
   become duties: ``duty_for_force(F, s_dot, s_ddot)`` at the estimate's leg
   speeds s_dot = J qd_hat, with s_ddot = J a + Jdot qd_hat (the leg
   accelerations the law asks for: the rotor's inertia, reflected through the
   gear, is then fed forward) or s_ddot = 0 ("static": the force map alone).
   "governed" also passes the reference through a governor first: the pose the
   law tracks moves towards the reference at most at the leg speed
   STEWART_GOVERNOR_LEG_SPEED (max over the legs of |J (q_ref - q_gov)| / dt),
   with that velocity and zero acceleration, and equals the reference (its
   velocity and acceleration too) once it is reachable within one sample; the
   governor's pose is committed with the estimate (not after ERR_NUMERIC).
   "servo" (the default with P16 legs) adds to the governed duties a per-leg
   position loop: STEWART_LEG_SERVO_GAIN (s_gov - s_meas), s_gov the leg
   lengths of the governed pose, s_meas the leg readings the EKF accepted
   this sample (0 for the others), before the clip to [-1, 1].
   Whenever the fallback forces are returned (the law failed, or the sample
   ended before it), the duty is 0: the leg holds by friction.
   With driven legs the d block of the EKF's Q is
   STEWART_EKF_DRIVEN_DISTURBANCE_VARIANCE I (a faster random walk: d also
   takes up the drive's model error), and e scales the duty's effect (a weak
   bridge channel or supply): the forces are not divided by 1 + e_hat, the
   duty is (feed-forward plus servo, then the clip); Phi's e columns are the
   driven force inputs (per unit motor force, the rotor's reflected inertia
   moving with the platform) times the duties' motor force per unit e
   (:func:`duty_forces`), and the next prediction's acceleration adds
   STEWART_DRIVE_SERVO_PREDICTION_SHARE of the motor force the duties add
   beyond the law's forces (mostly the servo's; d takes up the rest).

The status codes are the C runtime's (:data:`STATUS`), one per sample, the most
severe condition of the sample; ``conditions`` is the bitmask of every
condition of the last sample (bit ``1 << code``, as C's
``stewart_controller_conditions``: a dropped channel does not hide a gated
one); ``counters()`` gives per channel how often it was accepted, rejected
and gated.
"""
from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from modelgen.control_design import NE, EkfTuning
from modelgen.model import BIAS, EFF, NB, ND, NEF, NY

from runtime_py.reference.channel_health import (
    ChannelHealth, DriftTest, channel_noise, parity_residuals, pose_observable, stuck_windows,
    wrapped_innovations,
)

# the status codes (OK, ERR_*, WARN_*, STATUS, SEVERITY) and the limits: the
# generated contract (modelgen/contracts/), the C runtime's
from runtime_py.contracts import (
    EFFECTIVENESS_RELEARN_SHARE, EFFECTIVENESS_SURPRISE_CYCLES, EFFECTIVENESS_SURPRISE_MEAN_WEIGHT,
    EFFECTIVENESS_SURPRISE_NIS, EFFECTIVENESS_SURPRISE_RATIO, ERR_ESTIMATOR,
    ERR_FORWARD_KINEMATICS, ERR_ILL_CONDITIONED, ERR_LEG_WEAK, ERR_MEASUREMENT_NONFINITE,
    ERR_MEASUREMENT_RANGE, ERR_NUMERIC, ERR_REFERENCE, ERR_UNOBSERVABLE, LEG_EFFECTIVENESS_MAX,
    LEG_EFFECTIVENESS_MIN, LEG_EFFECTIVENESS_STILL, LEG_LENGTH_MARGIN, LEG_WEAK_EFFECTIVENESS,
    MAX_BODY_RATE, MAX_JACOBIAN_CONDITION, MAX_TILT_ANGLE, MAX_YAW_ANGLE, OK,
    REINIT_CONTRADICTED_SAMPLES, SEVERITY, STATUS, WARN_CHANNEL_ISOLATED, WARN_GATED,
    WARN_MEASUREMENT_LATE, WARN_REINITIALIZED,
)


def most_severe(conditions: int) -> int:
    """The status a bitmask of conditions (bit ``1 << code``) gives: the first
    code of :data:`SEVERITY` whose bit is set, else OK."""
    for code in SEVERITY:
        if conditions >> code & 1:
            return code
    return OK


def condition_codes(conditions: int) -> list[int]:
    """The status codes whose bits are set in a bitmask of conditions, ascending."""
    return [code for code in STATUS.values() if code and conditions >> code & 1]

#: how forces become duties (step 6); None: ideal force-source legs, no duties
DRIVE_STAGES = (None, "static", "feedforward", "governed", "servo")
#: the sensor groups of a measurement's age (set_measurement_ages): their y indices
SENSOR_GROUPS = {"legs": slice(0, 6), "imu": slice(6, 12)}


def loop_constants(constants: dict, paper: bool) -> tuple[EkfTuning, np.ndarray]:
    """The EKF tuning and LQR gain K (6, 12) of a mode, from the constants of a
    generated folder (``read_constants``): the same numbers the C runtime reads."""
    c = constants
    n = c["STEWART_EKF_SCHEDULE_N"]

    def unstack(table, size=NE, cols=None):   # column k: the k-th height's (size, cols) matrix
        shape = (size, size if cols is None else cols)
        return np.stack([table[:, k].reshape(shape, order="F") for k in range(n)])
    driven_accelerations = unstack(c["STEWART_DRIVEN_ACCELERATION_SCHEDULE"], 6, NEF)
    if paper:
        a = c["STEWART_EKF_PAPER_A"]
        q = c["STEWART_EKF_PAPER_PROCESS_NOISE"]
        z = np.array([c["STEWART_HOME_POSE"][2]])
        # one height: the C runtime's schedule point is then always the first
        # height's, so a drive stage adds the first driven-acceleration table
        tuning = EkfTuning(q, c["STEWART_EKF_PAPER_MEASUREMENT_NOISE"],
                           c["STEWART_EKF_PAPER_INITIAL_COVARIANCE"], a, c["STEWART_EKF_PAPER_B"],
                           a, "paper", z, a[None], q[None], 0.0, False,
                           driven_accelerations=driven_accelerations[:1])
        return tuning, c["STEWART_LQR_PAPER_GAIN"]
    tuning = EkfTuning(c["STEWART_EKF_PROCESS_NOISE"], c["STEWART_EKF_MEASUREMENT_NOISE"],
                       c["STEWART_EKF_INITIAL_COVARIANCE"], c["STEWART_EKF_A"], c["STEWART_EKF_B"],
                       c["STEWART_EKF_PHI"], "physical", c["STEWART_EKF_SCHEDULE_HEIGHTS"],
                       unstack(c["STEWART_EKF_PHI_SCHEDULE"]), unstack(c["STEWART_EKF_Q_SCHEDULE"]),
                       float(c["STEWART_EKF_GATE_SIGMA"]), True,
                       unstack(c["STEWART_EKF_MEAN_STEP_SCHEDULE"], 12),
                       unstack(c["STEWART_EKF_FORCE_INPUT_SCHEDULE"], 12, NEF),
                       unstack(c["STEWART_EKF_DRIVEN_FORCE_INPUT_SCHEDULE"], 12, NEF),
                       driven_accelerations)
    return tuning, c["STEWART_LQR_GAIN"]


def _interpolate(heights: np.ndarray, tables: np.ndarray, z: float) -> np.ndarray:
    """tables[k] (each the value at heights[k]) at height z: linear in z
    between the heights, clamped at the ends (the C runtime's formula, a + w (b - a))."""
    if heights.size == 1 or not z > heights[0]:
        return tables[0]
    if z >= heights[-1]:
        return tables[-1]
    i = min(int((z - heights[0]) / (heights[1] - heights[0])), heights.size - 2)
    w = (z - heights[i]) / (heights[i + 1] - heights[i])
    return tables[i] + w * (tables[i + 1] - tables[i])


def force_columns(tuning: EkfTuning, z: float, forces: np.ndarray,
                  driven: bool = False) -> np.ndarray:
    """(12, 6) Phi's e columns at height z for the forces commanded over the
    sample (6,): the force inputs Phi_d M^-1 J^T interpolated
    (:func:`_interpolate`) times diag(forces) (the C runtime's ``schedule``);
    ``driven``: the driven legs' inputs per unit motor force
    (``driven_force_inputs``) times the duty's motor forces per unit e."""
    table = tuning.driven_force_inputs if driven else tuning.force_inputs
    return _interpolate(tuning.heights, table, z) * forces[None, :]


def _dead_zone(v, hi_sq, lo_sq):
    """modelgen.drive's smoothed dead zone dz(v) = v - (sqrt((v + V_0)^2 +
    eps^2) - sqrt((v - V_0)^2 + eps^2)) / 2, given the two roots' arguments."""
    return v - 0.5 * (np.sqrt(hi_sq) - np.sqrt(lo_sq))


def duty_forces(duty, ff, gain, s_dot, drive: dict):
    """The motor forces (N, each (6,)) of driven legs at the duties applied
    ``duty``, the model's feed-forward duties ``ff`` (duty_for_force's, which
    deliver the law's forces), the expected effectiveness gain = 1 + e_hat and
    the leg speeds s_dot (m/s), with modelgen.drive's motor X dz(v, V_0) /
    (R + r_b), v = gain d V_s - X s_dot the expected motor voltage: (effort,
    extra). effort = d/de of the motor force, X V_s d dz'(v) / (R + r_b), the
    force per unit e (0 inside the bridge's dead band, where a weaker duty
    changes nothing); extra = the force the duty adds beyond the feed-forward
    one's (the servo's share, and what the clip took), X (dz(v) - dz(v_ff)) /
    (R + r_b). ``drive``: the generated STEWART_DRIVE_* constants (the C
    runtime's duty_forces)."""
    v_s, x, v0, eps, r = (drive["STEWART_DRIVE_SUPPLY_VOLTAGE"], drive["STEWART_DRIVE_FORCE_CONSTANT"],
                          drive["STEWART_DRIVE_BRIDGE_DROP"], drive["STEWART_DRIVE_BRIDGE_SMOOTHING"],
                          drive["STEWART_DRIVE_CIRCUIT_RESISTANCE"])
    eps2 = eps * eps
    v = gain * duty * v_s - x * s_dot
    hi, lo = v + v0, v - v0
    hi_sq, lo_sq = hi * hi + eps2, lo * lo + eps2
    slope = 1.0 - 0.5 * (hi / np.sqrt(hi_sq) - lo / np.sqrt(lo_sq))
    effort = x * v_s / r * duty * slope
    v_ff = ff * v_s - x * s_dot
    hf, lf = v_ff + v0, v_ff - v0
    extra = x / r * (_dead_zone(v, hi_sq, lo_sq) - _dead_zone(v_ff, hf * hf + eps2, lf * lf + eps2))
    return effort, extra


def scheduled(tuning: EkfTuning, z: float) -> tuple[np.ndarray, np.ndarray]:
    """Phi, Q (NE, NE) at height z (:func:`_interpolate`; Phi's e columns 0)."""
    return (_interpolate(tuning.heights, tuning.transitions, z),
            _interpolate(tuning.heights, tuning.process_noises, z))


def mean_prediction(tuning: EkfTuning, z: float) -> tuple[np.ndarray, np.ndarray]:
    """A (NE, NE), B (NE, 6) of the mean prediction x- = A x + B a at height z:
    the tuning's own without ``mean_steps``, else x-[:12] = x[:12] + Psi(z)
    (qd, a + d), d- = d, b- = b with Psi (12, 12) interpolated (:func:`_interpolate`)."""
    if tuning.mean_steps is None:
        return tuning.mean_transition, tuning.input_matrix
    psi = _interpolate(tuning.heights, tuning.mean_steps, z)
    a = np.eye(NE)
    a[:12, 6:12] += psi[:, :6]
    a[:12, 12:12 + ND] = psi[:, 6:]
    b = np.zeros((NE, 6))
    b[:12] = psi[:, 6:]
    return a, b


def jacobian_rows(generated) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per channel (12), the columns of the non-zeros of its row of the EKF's
    measurement Jacobian and their positions in ``measurement_and_jacobian``'s
    second output (STEWART_MEAS_JAC_ROW_START, STEWART_MEAS_JAC_COL of the
    generated stewart_params.h, the C runtime's sparse update's pattern)."""
    text = (Path(generated) / "stewart_params.h").read_text(encoding="utf-8")
    arrays = {}
    for name in ("STEWART_MEAS_JAC_ROW_START", "STEWART_MEAS_JAC_COL"):
        m = re.search(r"static const int " + name + r"\[\d+\] = \{([^}]*)\}", text)
        if m is None:
            raise ValueError(f"{generated}/stewart_params.h lacks {name}")
        arrays[name] = np.array([int(v) for v in m.group(1).split(",") if v.strip()])
    start, col = arrays["STEWART_MEAS_JAC_ROW_START"], arrays["STEWART_MEAS_JAC_COL"]
    return [(col[start[i]:start[i + 1]], np.arange(start[i], start[i + 1])) for i in range(12)]


def usable_channels(y: np.ndarray, min_length: float, max_length: float) -> tuple[np.ndarray, int]:
    """(12,) bool: which readings are finite and plausible; and the status the
    dropped ones give (0, NONFINITE, or RANGE)."""
    finite = np.isfinite(y)
    plausible = np.zeros(12, dtype=bool)
    with np.errstate(invalid="ignore"):
        legs = y[:6]
        plausible[:6] = (legs >= min_length - LEG_LENGTH_MARGIN) & (legs <= max_length + LEG_LENGTH_MARGIN)
        plausible[6:8] = np.abs(y[6:8]) <= MAX_TILT_ANGLE
        plausible[8] = abs(y[8]) <= MAX_YAW_ANGLE
        plausible[9:] = np.abs(y[9:]) <= MAX_BODY_RATE
    usable = finite & plausible
    status = (ERR_MEASUREMENT_NONFINITE if not finite.all()
              else ERR_MEASUREMENT_RANGE if not usable.all() else OK)
    return usable, status


class PythonController:
    """The controller on the generated functions of a backend (see the module
    docstring). ``step(y, q_des, qd_des, qdd_des)`` -> ``(status, F)`` with F
    (6,) in N (a buffer reused by the next call). ``estimate()`` (12,) xi_hat,
    ``disturbance()`` (6,) d_hat, ``gyro_bias()`` (3,) b_hat (rad/s),
    ``leg_effectiveness()`` (6,) e_hat, ``covariance()`` (NE, NE), ``innovation()``
    the last update's NIS and its number of channels, ``counters()``
    (3, 12) accepted/rejected/gated per channel, ``reinitializations``.

    ``feedforward``: qdd_des in the law (None: on unless paper); ``saturate``:
    the force limits (False: none, for wiring checks). Two simulation-only
    idealizations take the true state ``xi_true`` of ``step``: ``true_state``
    feeds it back instead of an estimate; ``fl_at_true_state`` evaluates M, h, J
    of the linearization there while u still comes from the estimate.
    """

    def __init__(self, backend, paper: bool = False, feedforward: bool | None = None,
                 saturate: bool = True, true_state: bool = False,
                 fl_at_true_state: bool = False, drive: str | None = None):
        self.true_state, self.fl_at_true_state = true_state, fl_at_true_state
        if drive not in DRIVE_STAGES:
            raise ValueError(f"drive must be one of {', '.join(map(str, DRIVE_STAGES))}, not {drive!r}")
        self.drive = drive
        fns, c = backend.functions, backend.constants
        if drive is not None:
            self._duty_fn, self._jdot = fns["duty_for_force"], fns["leg_accel_bias"]
            self.governor_speed = float(c["STEWART_GOVERNOR_LEG_SPEED"])
            self.dt = float(c["STEWART_SAMPLE_TIME"])
            self.driven_q_d = float(c["STEWART_EKF_DRIVEN_DISTURBANCE_VARIANCE"])
            self.servo_gain = float(c["STEWART_LEG_SERVO_GAIN"])
            self.servo_prediction_share = float(c["STEWART_DRIVE_SERVO_PREDICTION_SHARE"])
            self.drive_constants = {k: float(c[k]) for k in (
                "STEWART_DRIVE_SUPPLY_VOLTAGE", "STEWART_DRIVE_FORCE_CONSTANT",
                "STEWART_DRIVE_BRIDGE_DROP", "STEWART_DRIVE_BRIDGE_SMOOTHING",
                "STEWART_DRIVE_CIRCUIT_RESISTANCE")}
        self.paper = paper
        self.feedforward = (not paper) if feedforward is None else feedforward
        self.tuning, self.K = loop_constants(c, paper)
        self.r = np.diag(self.tuning.measurement_noise).copy()
        self.limits = (np.array([c["STEWART_MIN_FORCE"], c["STEWART_MAX_FORCE"]]) if saturate
                       else np.array([-np.inf, np.inf]))
        self.min_length, self.max_length = c["STEWART_MIN_LEG_LENGTH"], c["STEWART_MAX_LEG_LENGTH"]
        self.max_rate, self.max_accel = (c["STEWART_MAX_REFERENCE_RATE"],
                                         c["STEWART_MAX_REFERENCE_ACCELERATION"])
        self.reinit_samples = int(c["STEWART_REINIT_SAMPLES"])
        # delayed fusion (step 3b): the horizon H and the ring buffer's size
        self.horizon = int(c["STEWART_FUSION_HORIZON_SAMPLES"])
        self.buffer_samples = int(c["STEWART_LATENCY_BUFFER_SAMPLES"])
        self.default_ages = (int(c["STEWART_LEGS_LATENCY_SAMPLES"]),
                             int(c["STEWART_IMU_LATENCY_SAMPLES"]))
        self.home = c["STEWART_HOME_POSE"]
        self.holding = c["STEWART_HOME_HOLDING_FORCES"]
        # [calibration]: what each leg encoder reads beyond the true length
        # (generated only when calibrated); subtracted before everything else
        self.leg_offset = np.asarray(c.get("STEWART_LEG_LENGTH_OFFSET", np.zeros(6)), dtype=float)
        self._ekf, self._ctrl = fns["ekf_step"], fns["fl_lqr_control"]
        self._fk, self._legs, self._jac = fns["fk_newton"], fns["leg_lengths"], fns["leg_jacobian"]
        self._fd = fns["forward_dynamics"]
        ekf = self._ekf
        ekf.in_buf[6][:] = self.r.reshape(-1, order="F")
        ekf.in_buf[10][:] = self.tuning.gate_sigma
        self._ctrl.in_buf[3][:] = self.K.reshape(-1, order="F")
        self._ctrl.in_buf[4][:] = self.limits
        # the stuck test (runtime_py.reference.channel_health); none in the paper's mode
        driven = drive is not None
        self.health = ChannelHealth(np.zeros(12, dtype=np.int64) if paper
                                    else stuck_windows(c, self.r, driven),
                                    channel_noise(c, self.r, driven)[0])
        # the drift test (channel_health): on the innovations at the prediction
        self.drift = DriftTest(enabled=self.tuning.gate_sigma > 0)
        self._meas = fns["measurement_and_jacobian"]
        self._jac_rows = jacobian_rows(backend.generated)
        self.reset()

    def reset(self) -> None:
        """Forget the estimate: the next step starts from forward kinematics."""
        self.started = False
        self.lost = False
        self.x = np.zeros(NE)
        self.P = np.zeros((NE, NE))
        self.accel = np.zeros(6)
        self.forces = self.holding.copy()
        self.have_forces = False
        self.hold = None                  # last valid reference pose
        self.no_leg_samples = 0
        self.contradicted = 0
        self.gyro_gated = np.zeros(NB, dtype=np.int64)   # samples each rate channel gated running
        self.weak_run = 0              # EKF cycles running with a leg declared weak, e still
        self.weak_start = np.zeros(NEF)   # e_hat at that run's start
        self.weak_hold = 0             # commits a restarted e's declaration still stands
        self.surprise_nis: list[float] = []   # the last cycles' NIS, oldest first
        self.nis_mean = float(NY)              # the NIS's running mean
        self.reinitializations = 0
        self._counts = np.zeros((3, 12), dtype=np.int64)
        self.fk_iterations: int | None = None
        self.duty = np.zeros(6)
        self._drive_effort = np.zeros(NEF)   # duty_forces' effort of the last step's duties
        self.governed = None              # the governor's pose (None: not started)
        self._servo_legs = np.zeros(6)    # accepted leg readings of this sample
        self._servo_use = np.zeros(6, dtype=bool)
        self._innovation = (math.nan, 0)
        self.conditions = 0               # the last step's, bit 1 << code
        self.health.reset()
        self.drift.reset()
        # delayed fusion: x, P are the estimate at the horizon time (a sample
        # index); x_now the current one the law uses (x predicted forward)
        self.sample = 0                   # index of the next step's sample
        self.horizon_time = 0
        self.x_now = np.zeros(NE)
        self.ages = self.default_ages
        self._late = np.zeros(12, dtype=np.int64)
        b = self.buffer_samples
        self._ring_y = np.zeros((b, 12))              # readings by the sample they were taken
        self._ring_use = np.zeros((b, 12), dtype=bool)
        self._ring_screened = np.zeros((b, 12), dtype=bool)   # finite and plausible
        self._ring_accel = np.zeros((b, 6))           # the acceleration applied after each sample
        self._ring_law = np.zeros((b, NE))            # the estimate that acceleration came from
        self._ring_force = np.zeros((b, 6))           # the forces commanded after each sample

    def set_estimate(self, x: np.ndarray, P: np.ndarray) -> None:
        """Start from the estimate x (NE,) with covariance P (NE, NE) as the
        estimate of the last sample (C's stewart_controller_set_estimate, which
        takes xi and its 12 x 12 block): the horizon and the law's estimate are
        both x, the estimator's counters start afresh."""
        x, P = np.asarray(x, dtype=float), np.asarray(P, dtype=float)
        if x.shape != (NE,) or P.shape != (NE, NE):
            raise ValueError(f"set_estimate takes x ({NE},) and P ({NE}, {NE}), "
                             f"not {x.shape} and {P.shape}")
        self.x[:], self.x_now[:], self.P[:] = x, x, P
        self.horizon_time = self.sample - 1
        self.started, self.lost, self.no_leg_samples, self.contradicted = True, False, 0, 0
        self.gyro_gated[:] = 0
        self.weak_run = 0
        self.weak_hold = 0
        self.surprise_nis = []
        self.nis_mean = float(NY)

    def set_measurement_ages(self, legs: int, imu: int) -> None:
        """How many samples old the readings of the following steps are, per
        group (the legs y[:6], the IMU y[6:]); init and reset: the configured
        latencies. ValueError for a negative or non-integer age (C: range)."""
        for age in (legs, imu):
            if not (isinstance(age, (int, np.integer)) and age >= 0):
                raise ValueError(f"a measurement age is a number of samples >= 0, not {age!r}")
        self.ages = (int(legs), int(imu))

    # ---- the parts of a step ----------------------------------------------

    def _fk_start(self, legs: np.ndarray):
        """(x, P): forward kinematics of the legs, at rest, d = b = 0, and P0; None
        if it did not converge."""
        fk = self._fk
        fk.in_buf[0][:] = legs
        fk.in_buf[1][:] = self.home
        fk.call()
        q, converged, iters, _ = fk.out_buf
        if converged[0] != 1.0 or not np.all(np.isfinite(q)):
            return None
        x = np.zeros(NE)
        x[:6] = q
        self.gyro_gated[:] = 0
        self.weak_run = 0
        self.weak_hold = 0
        self.surprise_nis = []
        self.nis_mean = float(NY)
        if self.fk_iterations is None:
            self.fk_iterations = int(iters[0])
        return x, self.tuning.initial_covariance.copy()

    def _reference(self, x, q_des, qd_des, qdd_des):
        """(q, qd, qdd) to track, and whether the given one was refused."""
        ok = (np.all(np.isfinite(q_des)) and np.all(np.isfinite(qd_des))
              and np.all(np.isfinite(qdd_des)) and np.all(np.abs(qd_des) <= self.max_rate)
              and np.all(np.abs(qdd_des) <= self.max_accel))
        if ok:
            self._legs.in_buf[0][:] = q_des
            self._legs.call()
            s = self._legs.out_buf[0]
            # the tracking needs room before the end stops
            ok = bool(np.all(s >= self.min_length + LEG_LENGTH_MARGIN)
                      and np.all(s <= self.max_length - LEG_LENGTH_MARGIN))
        if ok:
            self.hold = np.array(q_des, dtype=float)
            return q_des, qd_des, qdd_des, False
        pose = self.hold if self.hold is not None else x[:6].copy()
        return pose, np.zeros(6), np.zeros(6), True

    def leg_jacobian(self, q) -> np.ndarray:
        """J = ds/dq (6, 6) at the pose q (6,) (the generated ``leg_jacobian``), a new array."""
        self._jac.in_buf[0][:] = q
        self._jac.call()
        return self._jac.out_buf[0].reshape((6, 6), order="F").copy()

    def _govern(self, x, q_ref, qd_ref, qdd_ref):
        """The reference the law tracks under the leg-speed governor (step 6),
        and the governor's pose after this sample (the caller commits it)."""
        governed = x[:6].copy() if self.governed is None else self.governed.copy()
        e = np.asarray(q_ref, dtype=float) - governed
        ds = float(np.abs(self.leg_jacobian(governed) @ e).max())
        step = self.governor_speed * self.dt
        if ds <= step:
            return (q_ref, qd_ref, qdd_ref), np.array(q_ref, dtype=float)
        frac = step / ds
        governed += frac * e
        return (governed.copy(), frac * e / self.dt, np.zeros(6)), governed

    def _duties(self, x, a, q_gov=None) -> tuple[np.ndarray, np.ndarray]:
        """Duties (6,) in [-1, 1] for the forces of this sample (step 6), and
        the acceleration (6,) the next prediction adds for the motor force
        they add beyond the law's forces (:func:`duty_forces`' extra, mostly
        the servo's, times STEWART_DRIVE_SERVO_PREDICTION_SHARE); ``q_gov``:
        the governed pose, for the servo."""
        J = self.leg_jacobian(x[:6])
        s_dot = J @ x[6:12]
        if self.drive == "static":
            s_ddot = np.zeros(6)
        else:
            self._jdot.in_buf[0][:], self._jdot.in_buf[1][:] = x[:6], x[6:12]
            self._jdot.call()
            s_ddot = J @ a + self._jdot.out_buf[0]
        f = self._duty_fn
        f.in_buf[0][:], f.in_buf[1][:], f.in_buf[2][:] = self.forces, s_dot, s_ddot
        f.call()
        duty = f.out_buf[0].copy()
        ff = duty.copy()
        if self.drive == "servo":
            self._legs.in_buf[0][:] = q_gov
            self._legs.call()
            err = np.where(self._servo_use, self._legs.out_buf[0] - self._servo_legs, 0.0)
            duty = duty + self.servo_gain * err
        # the legs' effectiveness scales the duty's effect: the duty that
        # delivers it is the model's divided by 1 + e_hat (e_hat clamped);
        # a feed-forward duty at its clip (+-1: the model asks more than full
        # duty) stays saturated (dividing the clipped 1 would not)
        gain = self._effectiveness(x)
        scaled = np.where(np.abs(ff) >= 1.0, duty, duty / gain)
        duty = np.minimum(np.maximum(scaled, -1.0), 1.0)
        effort, extra = duty_forces(duty, ff, gain, s_dot, self.drive_constants)
        self._drive_effort[:] = effort
        share = self.servo_prediction_share * extra
        accel = _interpolate(self.tuning.heights, self.tuning.driven_accelerations, x[2]) @ share
        return duty, accel

    def _healthy(self, x, P) -> bool:
        """The estimate is finite, inside the workspace, and P is SPD."""
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(P))):
            return False
        self._legs.in_buf[0][:] = x[:6]
        self._legs.call()
        s = self._legs.out_buf[0]
        if not (np.all(s >= self.min_length - LEG_LENGTH_MARGIN)
                and np.all(s <= self.max_length + LEG_LENGTH_MARGIN)
                and np.all(np.abs(x[3:5]) <= MAX_TILT_ANGLE)):
            return False
        p = P if self.tuning.disturbance else P[:12, :12]
        try:
            np.linalg.cholesky(p)
        except np.linalg.LinAlgError:
            return False
        return True

    def _ekf_cycle(self, x, P, y, usable, accel, effort, x_pred=None):
        """One generated EKF cycle from (x, P), predicting with the acceleration
        ``accel`` (6,), or, given ``x_pred``, with that predicted mean (the
        covariance still from x's height); ``effort`` (6,): the forces per unit
        e over the sample (Phi's e columns); returns (x, P, accepted, gated,
        the drift test's terms or None)."""
        ekf = self._ekf
        phi, q = scheduled(self.tuning, x[2])
        if self.tuning.disturbance and self.tuning.force_inputs is not None:
            phi = phi.copy()   # the e columns: at the forces commanded over the sample
            phi[:12, EFF:EFF + NEF] = force_columns(self.tuning, x[2], effort,
                                                    self.drive is not None)
        a_mean, b_mean = mean_prediction(self.tuning, x[2])
        if x_pred is not None:
            x, accel, a_mean, b_mean = x_pred, np.zeros(6), np.eye(NE), np.zeros((NE, 6))
        if self.drive is not None and self.tuning.disturbance:
            q = q.copy()       # the d block of Q: the driven legs' random walk
            q[12:12 + ND, 12:12 + ND] = np.diag(np.full(ND, self.driven_q_d))
        drift_terms = (self._innovations_at_prediction(x, y, accel, a_mean, b_mean)
                       if self.drift.enabled else None)
        ekf.in_buf[0][:] = x
        ekf.in_buf[1][:] = P.reshape(-1, order="F")
        ekf.in_buf[2][:] = accel
        ekf.in_buf[3][:] = np.where(usable, y, 0.0)       # dropped channels: no NaN inside
        ekf.in_buf[4][:] = usable
        ekf.in_buf[5][:] = q.reshape(-1, order="F")
        ekf.in_buf[7][:] = a_mean.reshape(-1, order="F")
        ekf.in_buf[8][:] = b_mean.reshape(-1, order="F")
        ekf.in_buf[9][:] = phi.reshape(-1, order="F")
        ekf.call()
        x_next, P_next, accepted, gated, nis = ekf.out_buf
        self._innovation = (float(nis[0]), int(np.count_nonzero(accepted > 0.5)))
        x_next, P_next = x_next.copy(), P_next.reshape((NE, NE), order="F").copy()
        if self.tuning.disturbance:
            self._restart_gated_gyro_bias(gated > 0.5, x_next, P_next)
            self._restart_declared_effectiveness(x_next, P_next)
            self._restart_surprised_effectiveness(float(nis[0]), P_next)
        return x_next, P_next, accepted > 0.5, gated > 0.5, drift_terms

    def _innovations_at_prediction(self, x, y, accel, a_mean, b_mean):
        """The drift test's inputs at the prediction x- = A x + B a (x itself
        when the caller gave the predicted mean), what the generated ekf_step
        predicts, computed beside it (it gives no per-channel innovations):
        nu0 (12,) (channel_health.wrapped_innovations) and the pose columns
        (9, 6) of the pose channels' Jacobian rows."""
        xp = a_mean @ x + b_mean @ accel
        f = self._meas
        f.in_buf[0][:] = xp
        f.call()
        y_pred, nz = f.out_buf[0], f.out_buf[1]
        h_pose = np.zeros((9, 6))
        for i in range(9):
            cols, pos = self._jac_rows[i]
            h_pose[i, cols[cols < 6]] = nz[pos[cols < 6]]
        return wrapped_innovations(y, y_pred), h_pose

    def _restart_gated_gyro_bias(self, gated, x, P) -> None:
        """A body-rate channel gated reinit_samples samples running: its bias
        estimate can no longer be corrected by its own readings (a lock-out);
        that axis's bias restarts at 0 with its initial variance, uncorrelated
        (in place; the C runtime's restart_gated_gyro_bias)."""
        for a in range(NB):
            self.gyro_gated[a] = self.gyro_gated[a] + 1 if gated[12 - NB + a] else 0
            if self.gyro_gated[a] >= self.reinit_samples:
                b = BIAS + a
                x[b] = 0.0
                P[b, :] = 0.0
                P[:, b] = 0.0
                P[b, b] = self.tuning.initial_covariance[b, b]
                self.gyro_gated[a] = 0

    def _restart_declared_effectiveness(self, x, P) -> None:
        """A leg declared weak (e_hat below LEG_WEAK_EFFECTIVENESS) in
        reinit_samples EKF cycles running while no e_hat moved by more than
        LEG_EFFECTIVENESS_STILL from the run's first: the readings no longer
        tell e (at constant forces each leg's share moves xi as d does), so
        the declaration rests on readings that may no longer hold (garbage
        fused while the forces varied would leave it declared for good, as the
        gyro bias gated for good would, :meth:`_restart_gated_gyro_bias`); e
        restarts at 0 with its initial variance, uncorrelated (in place; the C
        runtime's restart_declared_effectiveness). A leg still weak is declared
        again once the forces vary. While e is being learnt (it moves), a
        declaration stands, and after a restart it stands reinit_samples more
        commits (``weak_hold``) while e is re-learnt."""
        e = slice(EFF, EFF + NEF)
        if not np.any(x[e] < LEG_WEAK_EFFECTIVENESS):
            self.weak_run = 0
            return
        if self.weak_run == 0 or np.any(np.abs(x[e] - self.weak_start) > LEG_EFFECTIVENESS_STILL):
            self.weak_run, self.weak_start[:] = 0, x[e]     # a new run starts here
        self.weak_run += 1
        if self.weak_run < self.reinit_samples:
            return
        x[e] = 0.0
        P[e, :] = 0.0
        P[:, e] = 0.0
        P[e, e] = self.tuning.initial_covariance[e, e]
        self.weak_run = 0
        self.weak_hold = self.reinit_samples   # the declaration stands while e is re-learnt

    def _restart_surprised_effectiveness(self, nis: float, P) -> None:
        """The update's NIS summed over the last EFFECTIVENESS_SURPRISE_CYCLES
        EKF cycles above EFFECTIVENESS_SURPRISE_NIS times as many (twelve
        channels give 12 a cycle) and above EFFECTIVENESS_SURPRISE_RATIO times
        the NIS's running mean (sensors 5x noisier than configured give 300 a
        cycle and restarted e all along: the loop left the workspace on
        "step"): the readings contradict the prediction, as
        a leg that lost (or regained) force mid-run makes them. e walks slowly
        (a leg's effectiveness is a property of its hardware: a fast walk
        takes up the model's other errors, which come back as a sag at the
        next change of the forces), so its covariance has shrunk: e's
        covariance restarts at EFFECTIVENESS_RELEARN_SHARE times its initial
        one, uncorrelated, its mean kept, and the change is re-learnt (with
        the correlations kept, d and e shared it in wild opposite swings: a
        leg at 0.7x from 0.5 s left the workspace). In place; the C
        runtime's restart_surprised_effectiveness."""
        h = self.surprise_nis
        h.append(nis)
        if len(h) > EFFECTIVENESS_SURPRISE_CYCLES:
            del h[0]
        total = 0.0
        for v in h:                       # oldest first: the C runtime's sum
            total += v
        limit = max(EFFECTIVENESS_SURPRISE_NIS, EFFECTIVENESS_SURPRISE_RATIO * self.nis_mean)
        self.nis_mean += EFFECTIVENESS_SURPRISE_MEAN_WEIGHT * (nis - self.nis_mean)
        if not (len(h) == EFFECTIVENESS_SURPRISE_CYCLES
                and total > limit * EFFECTIVENESS_SURPRISE_CYCLES):
            return
        e = slice(EFF, EFF + NEF)
        P[e, :] = 0.0
        P[:, e] = 0.0
        for b in range(EFF, EFF + NEF):
            P[b, b] = EFFECTIVENESS_RELEARN_SHARE * self.tuning.initial_covariance[b, b]
        h.clear()

    def _mean_step(self, x, a):
        """x predicted one sample under the acceleration a (the mean only)."""
        a_mean, b_mean = mean_prediction(self.tuning, x[2])
        return a_mean @ x + b_mean @ a

    def _replay_step(self, x, j: int):
        """x (at sample j) predicted to j + 1 under the forces applied after
        sample j: their acceleration a_j was computed at the law's estimate
        x_law of sample j, so the step is the mean step of (x_law, a_j) plus
        Phi (x - x_law), the change of the motion under the same forces
        (Phi at x_law's height, its e columns at the forces commanded after
        sample j: another e_hat delivers another force); exactly the mean step
        where x is x_law."""
        slot = j % self.buffer_samples
        x_law, a = self._ring_law[slot], self._ring_accel[slot]
        if np.array_equal(x, x_law):
            return self._mean_step(x, a)
        phi, _ = scheduled(self.tuning, x_law[2])
        if self.tuning.disturbance and self.tuning.force_inputs is not None:
            phi = phi.copy()
            phi[:12, EFF:EFF + NEF] = force_columns(self.tuning, x_law[2],
                                                    self._ring_force[slot],
                                                    self.drive is not None)
        return self._mean_step(x_law, a) + phi @ (x - x_law)

    def _buffer(self, k: int, y, usable, screened, happened: set) -> None:
        """Sample k's part of the ring buffer: the acceleration after sample
        k - 1 (the one the last step left), the estimate it came from and the
        forces per unit e over it (:meth:`_effort`), then this step's readings, each
        group at the sample it was taken (k - its age); a group older than the
        horizon is refused (its channels unusable this step, counted late)."""
        b = self.buffer_samples
        self._ring_accel[(k - 1) % b] = self.accel
        self._ring_law[(k - 1) % b] = self.x_now
        self._ring_force[(k - 1) % b] = self._effort()
        self._drive_effort[:] = 0.0                 # unless this step's law gives duties
        self._ring_use[k % b] = False
        self._ring_screened[k % b] = False
        self._ring_y[k % b] = 0.0
        for group, age in zip(SENSOR_GROUPS.values(), self.ages):
            if age > self.horizon:
                self._late[group] += 1
                usable[group] = False
                happened.add(WARN_MEASUREMENT_LATE)
                continue
            self._ring_y[(k - age) % b, group] = y[group]
            self._ring_use[(k - age) % b, group] = usable[group]
            self._ring_screened[(k - age) % b, group] = screened[group]

    def _forward(self, x, k: int, h: int):
        """The current estimate at sample k: x (at the horizon time h) predicted
        through the buffered accelerations of samples h .. k - 1."""
        for j in range(h, k):
            x = self._replay_step(x, j)
        return x

    def _control(self, x, ref, xi_true=None):
        """The law at the estimate x: (status, F, a) with status OK,
        ILL_CONDITIONED (J^T singular or cond_1 above the limit) or NUMERIC."""
        q_ref, qd_ref, qdd_ref = ref
        ctrl = self._ctrl
        xi = x[:12]
        self._jac.in_buf[0][:] = xi[:6]
        self._jac.call()
        jt = self._jac.out_buf[0].reshape((6, 6), order="F").T
        try:
            cond = np.linalg.norm(jt, 1) * np.linalg.norm(np.linalg.inv(jt), 1)
        except np.linalg.LinAlgError:
            cond = math.inf
        if not cond <= MAX_JACOBIAN_CONDITION:
            return ERR_ILL_CONDITIONED, None, None
        ctrl.in_buf[1][:6], ctrl.in_buf[1][6:] = q_ref, qd_ref
        if self.fl_at_true_state:
            # u = qdd - K (xi_hat - xi_des) = qdd - K (xi - (xi_des + xi - xi_hat))
            ctrl.in_buf[0][:] = xi_true
            ctrl.in_buf[1][:] += xi_true - xi
        else:
            ctrl.in_buf[0][:] = xi
        ctrl.in_buf[2][:] = (qdd_ref if self.feedforward else 0.0) - x[12:12 + ND]
        ctrl.call()
        F, u, u_applied = ctrl.out_buf
        a = u if self.paper else u_applied
        F, a = self._effective(x, F, a)
        if not (np.all(np.isfinite(F)) and np.all(np.isfinite(a))):
            return ERR_NUMERIC, None, None
        return OK, F, a

    @staticmethod
    def _effectiveness(x) -> np.ndarray:
        """(6,) 1 + e_hat, e_hat clamped: what each leg is expected to deliver
        per unit of its command."""
        return 1.0 + np.minimum(np.maximum(x[EFF:EFF + NEF], LEG_EFFECTIVENESS_MIN),
                                LEG_EFFECTIVENESS_MAX)

    def _effective(self, x, f_des, a):
        """(F_cmd, a): the forces that deliver f_des (6,) with the estimated
        effectiveness, F_cmd = f_des / (1 + e_hat) saturated (e_hat clamped), and
        the acceleration of the expected forces (1 + e_hat) F_cmd where one
        saturated (else ``a``, f_des's; the paper's mode keeps u)."""
        # with a drive stage e scales the duty's effect: the duty compensates (_duties)
        k = self._effectiveness(x) if self.drive is None else np.ones(NEF)
        f_cmd = f_des / k
        lo, hi = self.limits
        clipped = (f_cmd < lo) | (f_cmd > hi)
        if not clipped.any():
            return f_cmd, a.copy()
        f_cmd = np.where(f_cmd < lo, lo, np.where(f_cmd > hi, hi, f_cmd))
        if self.paper:
            return f_cmd, a.copy()
        fd = self._fd
        fd.in_buf[0][:], fd.in_buf[1][:] = x[:6], x[6:12]
        fd.in_buf[2][:] = np.where(clipped, k * f_cmd, f_des)
        fd.call()
        return f_cmd, fd.out_buf[0].copy()

    # ---- one sample (the order of runtime_c's stewart_controller_step) ----

    def step(self, y, q_des, qd_des, qdd_des, xi_true=None):
        y = np.asarray(y, dtype=float)
        if self.leg_offset.any():        # the C runtime's calibrated_measurement
            y = y.copy()
            y[:6] -= self.leg_offset
        happened = set()
        self._innovation = (math.nan, 0)            # unless the EKF update runs
        self.duty[:] = 0.0                          # unless the law succeeds
        if self.true_state:
            x = np.concatenate([xi_true, np.zeros(NE - 12)])
            ref = self._reference(x, q_des, qd_des, qdd_des)[:3]
            if self.drive in ("governed", "servo"):
                ref, self.governed = self._govern(x, *ref)
            self._servo_legs[:], self._servo_use[:] = y[:6], np.isfinite(y[:6])
            st, F, a = self._control(x, ref)
            if st:
                return self._finish({st}), self._fallback()
            self.x[:], self.forces[:], self.accel[:], self.have_forces = x, F, a, True
            self.x_now[:] = x
            if self.drive is not None:
                self.duty[:], extra = self._duties(x, a, ref[0])
                self.accel += extra
            return self._finish(set()), self.forces
        screened, meas = usable_channels(y, self.min_length, self.max_length)
        self._servo_use[:] = False        # the servo uses legs the EKF accepts this sample
        self._counts[1] += ~screened
        if meas:
            happened.add(meas)
        # the stuck test: an isolated channel is left out like a dropped one
        # (not counted as rejected), and no re-initialization uses it
        isolated = self.health.update(y, screened) | self.drift.drifting
        usable = screened & ~isolated
        if isolated.any():
            happened.add(WARN_CHANNEL_ISOLATED)
            pose = self.x[:6] if self.started else self.home      # the committed estimate
            if not pose_observable(self.leg_jacobian(pose), self.r, usable):
                happened.add(ERR_UNOBSERVABLE)
        k = self.sample
        self.sample += 1
        self._buffer(k, y, usable, screened, happened)
        legs_usable = bool(usable[:6].all())          # this step's legs: for (re)starts
        x, P = self.x.copy(), self.P.copy()
        h = self.horizon_time
        no_leg, lost, reinit, hold_p = self.no_leg_samples, self.lost, False, False
        contradicted = self.contradicted
        if not self.started or lost:
            start = self._fk_start(y[:6]) if legs_usable else None
            if start is not None:
                x, P = start
                h = k
                if self.started:
                    happened.add(WARN_REINITIALIZED)
                    reinit = True
                lost, no_leg, contradicted = False, 0, 0
                self.accel[:] = 0.0
            elif not self.started:
                if legs_usable:
                    happened.add(ERR_FORWARD_KINEMATICS)
                return self._finish(happened), self._fallback()
            else:                                    # lost: predict the mean only
                while k - h > self.horizon:
                    x = self._replay_step(x, h)
                    h += 1
                hold_p = True
                happened.add(ERR_ESTIMATOR)
            x_now = self._forward(x, k, h)
        elif k - h <= self.horizon:                  # the horizon's buffer still filling
            hold_p = True
            x_now = self._forward(x, k, h)
        else:                                        # fuse the readings taken at h + 1
            slot = (h + 1) % self.buffer_samples
            y_h, use_h = self._ring_y[slot].copy(), self._ring_use[slot].copy()
            slot_h = h % self.buffer_samples
            replay = (None if np.array_equal(x, self._ring_law[slot_h])
                      else self._replay_step(x, h))
            x, P, accepted, gated, drift_terms = self._ekf_cycle(
                x, P, y_h, use_h, self._ring_accel[slot_h], self._ring_force[slot_h], replay)
            h += 1
            self._servo_legs[:], self._servo_use[:] = y_h[:6], accepted[:6]
            if not (np.all(np.isfinite(x)) and np.all(np.isfinite(P))):
                self._lose(k)                        # the next good legs re-initialize
                return self._finish(happened | {ERR_NUMERIC}), self._fallback()
            # the drift test (isolates from the next sample on)
            if drift_terms is not None:
                nu, h_pose = drift_terms
                watched = self._ring_screened[slot] & self.drift.drifting
                z_parity = parity_residuals(nu, h_pose, self.r, accepted[:9], watched[:9])
                self.drift.update(z_parity, accepted, watched)
            self._counts[0] += accepted
            self._counts[2] += gated
            if gated.any():
                happened.add(WARN_GATED)
            no_leg = 0 if accepted[:6].any() else no_leg + 1
            contradicted = (contradicted + 1 if use_h[:6].all() and gated[:6].sum() >= 2
                            else 0)
            x_now = self._forward(x, k, h)
            if (no_leg >= self.reinit_samples or contradicted >= REINIT_CONTRADICTED_SAMPLES
                    or not self._healthy(x_now, P)):
                start = self._fk_start(y[:6]) if legs_usable else None
                if start is not None:
                    x, P = start
                    x_now, h = x, k
                    happened.add(WARN_REINITIALIZED)
                    reinit, no_leg, contradicted = True, 0, 0
                    self.accel[:] = 0.0
                else:
                    lost = True
                    happened.add(ERR_ESTIMATOR)
        x_h, x = x, x_now                            # the law acts on the current estimate
        ref = self._reference(x, q_des, qd_des, qdd_des)
        if ref[3]:
            happened.add(ERR_REFERENCE)
        law_ref, governed = (self._govern(x, *ref[:3]) if self.drive in ("governed", "servo")
                             else (ref[:3], None))
        st, F, a = self._control(x, law_ref, xi_true)
        if st == ERR_NUMERIC:
            self._lose(k)
            return self._finish(happened | {ERR_NUMERIC}), self._fallback()
        # commit the estimate (also when the law failed: the estimator ran)
        # and the governor's pose
        if governed is not None:
            self.governed = governed
        self.x[:], self.x_now[:], self.horizon_time = x_h, x, h
        if not hold_p:
            self.P[:] = P
        self.started, self.lost, self.no_leg_samples = True, lost, no_leg
        self.contradicted = contradicted
        self.reinitializations += reinit
        if (self.tuning.disturbance and not lost and not reinit
                and (self.weak_hold > 0 or np.any(x[EFF:EFF + NEF] < LEG_WEAK_EFFECTIVENESS))):
            happened.add(ERR_LEG_WEAK)            # a leg under half its force (or e restarted)
        if self.weak_hold > 0:
            self.weak_hold -= 1
        if st:
            happened.add(st)
            return self._finish(happened), self._fallback()
        self.forces[:], self.accel[:], self.have_forces = F, a, True
        if self.drive is not None:
            self.duty[:], extra = self._duties(x, a, law_ref[0])
            self.accel += extra     # the next prediction: its share of the servo's force
        return self._finish(happened), self.forces

    def _lose(self, k: int) -> None:
        """A numeric failure at sample k: the estimate is left as it was, marked
        lost, and stands for the horizon of this sample (as if the mean had
        stood still), so the lost estimate's prediction keeps the horizon's lag."""
        self.lost = True
        self.horizon_time = max(self.horizon_time, k - self.horizon)

    def _finish(self, happened: set) -> int:
        """Record the sample's conditions; its status, the most severe."""
        self.conditions = sum(1 << code for code in happened)
        return most_severe(self.conditions)

    def _fallback(self) -> np.ndarray:
        return self.forces if self.have_forces else self.holding.copy()

    def _effort(self) -> np.ndarray:
        """(6,) the force per unit e of each leg over the sample that ends now:
        the forces commanded with ideal legs; with a drive stage the motor
        force per unit e of the duties applied (:func:`duty_forces`; 0 after
        a step that gave the fallback's zero duties)."""
        return self._fallback().copy() if self.drive is None else self._drive_effort.copy()

    # ---- read-outs ----------------------------------------------------------

    def estimate(self) -> np.ndarray:
        """(12,) the current estimate xi_hat the law uses (the horizon's
        predicted forward; the same without latency)."""
        return self.x_now[:12]

    def disturbance(self) -> np.ndarray:
        return self.x_now[12:12 + ND]

    def gyro_bias(self) -> np.ndarray:
        """(3,) the gyro bias estimate b_hat, rad/s (0 in the paper's mode)."""
        return self.x_now[BIAS:BIAS + NB]

    def late_counts(self) -> np.ndarray:
        """(12,) per channel, how many readings were refused as older than the
        fusion horizon (WARN_MEASUREMENT_LATE)."""
        return self._late.copy()

    def leg_effectiveness(self) -> np.ndarray:
        """(6,) e_hat: leg i delivers (1 + e_hat_i) times the force commanded
        (0 in the paper's mode)."""
        return self.x_now[EFF:EFF + NEF]

    def covariance(self) -> np.ndarray:
        return self.P

    def innovation(self) -> tuple[float, int]:
        """(NIS, m) of the last step's EKF update: the sum over its m accepted
        channels of nu_i^2 / s_i (the sequential update's innovations, which
        equal the batch nu^T S^-1 nu of the update linearized at the
        prediction); (nan, 0) if the step ran no update (a start from forward
        kinematics, a lost estimate, the true state fed back)."""
        return self._innovation

    def isolations(self) -> np.ndarray:
        """(12,): per channel, how often the stuck or the drift test isolated it
        (``drift.isolations``: the drift test's alone)."""
        return self.health.isolations + self.drift.isolations

    def counters(self) -> np.ndarray:
        """(3, 12): per channel, samples accepted, rejected (non-finite or
        implausible), gated."""
        return self._counts.copy()
