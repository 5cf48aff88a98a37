"""The estimator of the Python controller (:mod:`runtime_py.reference.controller`,
steps 3 and 4 of its docstring): the EKF's tuning and schedules from the generated
constants, and :class:`Estimator`, the controller's estimator part: the start from
forward kinematics, one generated EKF cycle with the restarts of the gyro bias and
the legs' effectiveness, the health check, the ring buffer of the delayed fusion
and the prediction forward through it."""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from modelgen.control_design import NE, EkfTuning
from modelgen.model import BIAS, EFF, NB, ND, NEF, NY

from runtime_py.reference.channel_health import wrapped_innovations

# the status codes (OK, ERR_*, WARN_*, STATUS, SEVERITY) and the limits: the
# generated contract (modelgen/contracts/), the C runtime's
from runtime_py.contracts import (
    EFFECTIVENESS_RELEARN_SHARE, EFFECTIVENESS_SURPRISE_CYCLES, EFFECTIVENESS_SURPRISE_MEAN_WEIGHT,
    EFFECTIVENESS_SURPRISE_NIS, EFFECTIVENESS_SURPRISE_RATIO, LEG_EFFECTIVENESS_STILL,
    LEG_LENGTH_MARGIN, LEG_WEAK_EFFECTIVENESS, MAX_TILT_ANGLE, WARN_MEASUREMENT_LATE,
)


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


def interpolate(heights: np.ndarray, tables: np.ndarray, z: float) -> np.ndarray:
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
    (:func:`interpolate`) times diag(forces) (the C runtime's ``schedule``);
    ``driven``: the driven legs' inputs per unit motor force
    (``driven_force_inputs``) times the duty's motor forces per unit e."""
    table = tuning.driven_force_inputs if driven else tuning.force_inputs
    return interpolate(tuning.heights, table, z) * forces[None, :]


def scheduled(tuning: EkfTuning, z: float) -> tuple[np.ndarray, np.ndarray]:
    """Phi, Q (NE, NE) at height z (:func:`interpolate`; Phi's e columns 0)."""
    return (interpolate(tuning.heights, tuning.transitions, z),
            interpolate(tuning.heights, tuning.process_noises, z))


def mean_prediction(tuning: EkfTuning, z: float) -> tuple[np.ndarray, np.ndarray]:
    """A (NE, NE), B (NE, 6) of the mean prediction x- = A x + B a at height z:
    the tuning's own without ``mean_steps``, else x-[:12] = x[:12] + Psi(z)
    (qd, a + d), d- = d, b- = b with Psi (12, 12) interpolated (:func:`interpolate`)."""
    if tuning.mean_steps is None:
        return tuning.mean_transition, tuning.input_matrix
    psi = interpolate(tuning.heights, tuning.mean_steps, z)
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


class Estimator:
    """The estimator's part of :class:`runtime_py.reference.controller.PythonController`
    (a base class: the state it works on is the controller's, set by its
    ``__init__`` and ``reset``)."""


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
