"""The Python runtime's controller: the same algorithm as the C runtime's
(``runtime_c/src/controller/``), on the generated functions.

Per sample, ``step(y, q_des, qd_des, qdd_des)``:

1. Each of the twelve channels of y is screened: a NaN, infinite or
   implausible reading (the limits of ``runtime_c``'s header) is dropped, the
   others are used. Then the stuck test (:mod:`runtime_py.reference.channel_health`): a
   channel that repeats its reading for its window while the others show
   noise is isolated (WARN_CHANNEL_ISOLATED), left out of the EKF and of any
   re-initialization until re-admitted; if the rest cannot fix the pose,
   WARN_UNOBSERVABLE. ``isolations()`` counts them per channel.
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
   LEG_WEAK_EFFECTIVENESS is declared (WARN_LEG_WEAK).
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
from dataclasses import dataclass

import numpy as np

from modelgen.control_design import NE
from modelgen.model import BIAS, EFF, NB, ND, NEF, NY

from runtime_py.reference.channel_health import (
    ChannelHealth, DriftTest, channel_noise, parity_residuals, pose_observable, stuck_windows,
)

# the status codes (OK, ERR_*, WARN_*, STATUS, SEVERITY) and the limits: the
# generated contract (modelgen/contracts/), the C runtime's
from runtime_py.contracts import (
    ERR_FORWARD_KINEMATICS, ERR_NUMERIC, LEG_LENGTH_MARGIN, LEG_WEAK_EFFECTIVENESS, MAX_BODY_RATE,
    MAX_TILT_ANGLE, MAX_YAW_ANGLE, OK, REINIT_CONTRADICTED_SAMPLES, SEVERITY, STATUS,
    WARN_CHANNEL_ISOLATED, WARN_ESTIMATE_LOST, WARN_GATED, WARN_LEG_WEAK,
    WARN_MEASUREMENT_NONFINITE, WARN_MEASUREMENT_RANGE, WARN_REFERENCE_REFUSED,
    WARN_REINITIALIZED, WARN_UNOBSERVABLE,
)
from runtime_py.reference.ekf import Estimator, jacobian_rows, loop_constants
from runtime_py.reference.law import Law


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
    status = (WARN_MEASUREMENT_NONFINITE if not finite.all()
              else WARN_MEASUREMENT_RANGE if not usable.all() else OK)
    return usable, status


@dataclass
class StepEstimate:
    """The estimate a step works on until it commits it (``PythonController._commit``):
    x, P at the horizon time h, x_now predicted forward to the current sample,
    the health counters and flags."""
    x: np.ndarray
    P: np.ndarray
    h: int
    x_now: np.ndarray | None
    no_leg: int
    lost: bool
    contradicted: int
    reinit: bool = False
    hold_p: bool = False          # P held (not committed)


class PythonController(Estimator, Law):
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

    #: the stuck and the drift tests' classes (runtime_py.reference.fast: leaner ones)
    health_class, drift_class = ChannelHealth, DriftTest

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
        self.health = self.health_class(np.zeros(12, dtype=np.int64) if paper
                                    else stuck_windows(c, self.r, driven),
                                    channel_noise(c, self.r, driven)[0])
        # the drift test (channel_health): on the innovations at the prediction
        self.drift = self.drift_class(enabled=self.tuning.gate_sigma > 0)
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
            return self._step_at_true_state(y, q_des, qd_des, qdd_des, xi_true)
        screened, usable = self._screen(y, happened)
        k = self.sample
        self.sample += 1
        self._buffer(k, y, usable, screened, happened)
        est = self._estimate(k, y, bool(usable[:6].all()), happened)
        if est is None:                              # no estimate, or a numeric failure
            return self._finish(happened), self._fallback()
        return self._act(k, est, q_des, qd_des, qdd_des, xi_true, happened)

    def _step_at_true_state(self, y, q_des, qd_des, qdd_des, xi_true):
        """``step`` with ``true_state``: the law at the true state, no estimator."""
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

    def _screen(self, y, happened: set) -> tuple[np.ndarray, np.ndarray]:
        """Step 1: (screened, usable), each (12,) bool: the finite and
        plausible channels, and of those the ones the EKF may use (not isolated)."""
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
                happened.add(WARN_UNOBSERVABLE)
        return screened, usable

    def _estimate(self, k: int, y, legs_usable: bool, happened: set):
        """Steps 3 and 4 at sample k: a :class:`StepEstimate` (the committed
        estimate's successor, not committed yet), or None when the step ends
        here (no start yet, or a numeric failure: then ERR_NUMERIC happened)."""
        e = StepEstimate(self.x.copy(), self.P.copy(), self.horizon_time, None,
                         self.no_leg_samples, self.lost, self.contradicted)
        if not self.started or e.lost:
            return e if self._start_or_predict(e, k, y, legs_usable, happened) else None
        if k - e.h <= self.horizon:                  # the horizon's buffer still filling
            e.hold_p = True
            e.x_now = self._forward(e.x, k, e.h)
            return e
        return e if self._fuse(e, k, y, legs_usable, happened) else None

    def _start_or_predict(self, e, k: int, y, legs_usable: bool, happened: set) -> bool:
        """No estimate yet, or a lost one: start from forward kinematics of the
        legs if they are all usable; else (lost) predict the mean only. False
        when there is still no estimate."""
        start = self._fk_start(y[:6]) if legs_usable else None
        if start is not None:
            e.x, e.P = start
            e.h = k
            if self.started:
                happened.add(WARN_REINITIALIZED)
                e.reinit = True
            e.lost, e.no_leg, e.contradicted = False, 0, 0
            self.accel[:] = 0.0
        elif not self.started:
            if legs_usable:
                happened.add(ERR_FORWARD_KINEMATICS)
            return False
        else:                                        # lost: predict the mean only
            while k - e.h > self.horizon:
                e.x = self._replay_step(e.x, e.h)
                e.h += 1
            e.hold_p = True
            happened.add(WARN_ESTIMATE_LOST)
        e.x_now = self._forward(e.x, k, e.h)
        return True

    def _fuse(self, e, k: int, y, legs_usable: bool, happened: set) -> bool:
        """Fuse the readings taken at the horizon's next sample, then the health
        check (step 4); False on a numeric failure."""
        x, P, h = e.x, e.P, e.h
        slot = (h + 1) % self.buffer_samples
        y_h, use_h = self._ring_y[slot].copy(), self._ring_use[slot].copy()
        slot_h = h % self.buffer_samples
        replay = (None if np.array_equal(x, self._ring_law[slot_h])
                  else self._replay_step(x, h))
        x, P, accepted, gated, drift_terms = self._ekf_cycle(
            x, P, y_h, use_h, self._ring_accel[slot_h], self._ring_force[slot_h], replay)
        e.x, e.P, e.h = x, P, h + 1
        self._servo_legs[:], self._servo_use[:] = y_h[:6], accepted[:6]
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(P))):
            self._lose(k)                        # the next good legs re-initialize
            happened.add(ERR_NUMERIC)
            return False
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
        e.no_leg = 0 if accepted[:6].any() else e.no_leg + 1
        e.contradicted = (e.contradicted + 1 if use_h[:6].all() and gated[:6].sum() >= 2
                          else 0)
        e.x_now = self._forward(x, k, e.h)
        if (e.no_leg >= self.reinit_samples or e.contradicted >= REINIT_CONTRADICTED_SAMPLES
                or not self._healthy(e.x_now, P)):
            start = self._fk_start(y[:6]) if legs_usable else None
            if start is not None:
                e.x, e.P = start
                e.x_now, e.h = e.x, k
                happened.add(WARN_REINITIALIZED)
                e.reinit, e.no_leg, e.contradicted = True, 0, 0
                self.accel[:] = 0.0
            else:
                e.lost = True
                happened.add(WARN_ESTIMATE_LOST)
        return True

    def _act(self, k: int, e, q_des, qd_des, qdd_des, xi_true, happened: set):
        """Steps 2, 5 and 6 on the current estimate, and the commit of the
        estimate ``e``: (status, F)."""
        x = e.x_now                                  # the law acts on the current estimate
        ref = self._reference(x, q_des, qd_des, qdd_des)
        if ref[3]:
            happened.add(WARN_REFERENCE_REFUSED)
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
        self._commit(e)
        if (self.tuning.disturbance and not e.lost and not e.reinit
                and (self.weak_hold > 0 or np.any(x[EFF:EFF + NEF] < LEG_WEAK_EFFECTIVENESS))):
            happened.add(WARN_LEG_WEAK)            # a leg under half its force (or e restarted)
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

    def _commit(self, e) -> None:
        """The step's estimate becomes the controller's."""
        self.x[:], self.x_now[:], self.horizon_time = e.x, e.x_now, e.h
        if not e.hold_p:
            self.P[:] = e.P
        self.started, self.lost, self.no_leg_samples = True, e.lost, e.no_leg
        self.contradicted = e.contradicted
        self.reinitializations += e.reinit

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
