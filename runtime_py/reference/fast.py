"""The Python controller's fast path: :class:`FastController`, the algorithm of
:class:`runtime_py.reference.controller.PythonController` with far fewer Python
and numpy calls per sample (the default of ``sim``'s Python loop).

``PythonController`` stays the readable statement of the algorithm (the C
runtime's parity oracle); this class overrides only the methods of the common
sample (the screening, the ring buffer, one EKF cycle with its drift test, the
health check, the law) with the same arithmetic on preallocated arrays:

- the EKF cycle is the generated ``ekf_step_sparse``: ``ekf_step``'s numbers
  with each channel's update on its Jacobian row's non-zeros
  (``modelgen/ekf_kernels.py``);
- the height schedules (Phi, Q, the e columns, the mean step) are one buffer,
  interpolated once per cycle at one point (:func:`schedule_point`) from
  tables whose differences are computed once; ``ekf_step_sparse`` reads Phi
  and Q from it (column-major, no reshaped copies);
- the finite and range checks are one reduction each (``a.min() >= lo`` is
  ``np.all(a >= lo)``, NaN included), the screening's bounds one pair of arrays;
- the drift test's parity residuals are the generated ``drift_parity``'s
  (:func:`parity_residuals_batched`, all channels in one numpy solve, where
  its fit is not well posed), and
  the stuck and drift tests' per-channel loops run vectorized
  (:class:`FastChannelHealth`, :class:`FastDriftTest`) unless a channel is
  isolated, where the reference's loops run;
- the rare paths (a start or re-initialization, a lost estimate, the replay of
  delayed fusion, the drive stages' duties) are the reference's own methods.

The results equal the reference's to rounding (tests/test_fast_controller.py:
states, covariances, statuses and counters over runs with faults);
``python -m runtime_py bench-loop`` measures both.
"""
from __future__ import annotations

import math

import numpy as np

from modelgen.control_design import NE
from modelgen.model import EFF, NB, ND, NEF, NY

from modelgen.fast_sample import FORCE_MARGIN, LAW_SETTINGS, UPDATE_SETTINGS

from runtime_py.contracts import (
    DRIFT_CLIP, DRIFT_H, DRIFT_K, DRIFT_MIN_REDUNDANCY, LEG_EFFECTIVENESS_MAX,
    LEG_EFFECTIVENESS_MIN, WARN_ESTIMATE_LOST, ERR_ILL_CONDITIONED,
    WARN_MEASUREMENT_NONFINITE, WARN_MEASUREMENT_RANGE, ERR_NUMERIC, WARN_UNOBSERVABLE,
    LEG_LENGTH_MARGIN, LEG_WEAK_EFFECTIVENESS, MAX_BODY_RATE, MAX_JACOBIAN_CONDITION,
    MAX_TILT_ANGLE, MAX_YAW_ANGLE, OK, REINIT_CONTRADICTED_SAMPLES, STUCK_EVIDENCE,
    WARN_CHANNEL_ISOLATED, WARN_GATED, WARN_REINITIALIZED,
)
from runtime_py.reference.channel_health import pose_observable, wrapped_innovations
from runtime_py.reference.controller import PythonController, most_severe
from runtime_py.reference.fast_parts import (
    ALL, ANY, FastChannelHealth, FastDriftTest, Schedule, all_finite, parity_residuals_batched,
    schedule_point,
)

TWO_PI = 2.0 * math.pi

class FastController(PythonController):
    """:class:`PythonController` with the common sample's methods lean (see the
    module docstring); the same interface, the same results to rounding."""

    health_class, drift_class = FastChannelHealth, FastDriftTest

    def __init__(self, backend, **options):
        super().__init__(backend, **options)
        self._functions = backend.functions
        # ekf_step's numbers on the Jacobian rows' non-zeros only (the rare
        # paths' reference cycles call it too: the same numbers)
        ekf = self._ekf = backend.functions["ekf_step_sparse"]
        ekf.in_buf[6][:] = self.r.reshape(-1, order="F")
        ekf.in_buf[10][:] = self.tuning.gate_sigma
        t = self.tuning
        self._heights = [float(v) for v in t.heights]
        # the schedules in one buffer, one interpolation a cycle: Phi and Q
        # column-major (ekf_step's inputs, bound to it), the e columns, Psi
        parts = [("phi", t.transitions, "F"), ("q", t.process_noises, "F")]
        if t.disturbance and t.force_inputs is not None:
            parts.append(("e", t.driven_force_inputs if self.drive is not None
                          else t.force_inputs, "C"))
        if t.mean_steps is not None:
            parts.append(("psi", t.mean_steps, "C"))
        self._sched = Schedule(np.concatenate(
            [np.stack([np.asarray(m, dtype=float).ravel(order=o) for m in tables])
             for _, tables, o in parts], axis=1))
        self._sched_buf, views, at = np.empty(self._sched.tables.shape[1]), {}, 0
        self._sched_flat = {}            # each part's span of the buffer (the fast sample's)
        for name, tables, o in parts:
            size = tables[0].size
            self._sched_flat[name] = self._sched_buf[at:at + size]
            views[name] = self._sched_flat[name].reshape(tables[0].shape, order=o)
            at += size
        self._phi_flat, self._q_flat = self._sched_buf[:NE * NE], self._sched_buf[NE * NE:2 * NE * NE]
        self._phi_in, self._q_in = views["phi"], views["q"]
        self._e_cols, self._psi = views.get("e"), views.get("psi")
        self._d_block = (np.diag(np.full(ND, self.driven_q_d))
                         if self.drive is not None and t.disturbance else None)
        # A, B of the mean prediction (row-major: the innovations' products
        # are the reference's to the bit)
        self._a, self._b = np.array(t.mean_transition, dtype=float), np.array(t.input_matrix, dtype=float)
        if self._psi is not None:
            self._a, self._b = np.eye(NE), np.zeros((NE, 6))
        self._eye_block = np.eye(NE)[:12, 6:12].copy()
        # column-major views of ekf_step's buffers: A, B, P in and out
        self._a_in, self._b_in, self._p_in = (
            ekf.in_buf[i].reshape(shape, order="F")
            for i, shape in ((7, (NE, NE)), (8, (NE, 6)), (1, (NE, NE))))
        self._p_out = ekf.out_buf[1].reshape((NE, NE), order="F")
        # the pose columns of the pose channels' Jacobian rows: one gather
        h_dst, h_src = [], []
        for i in range(9):
            cols, pos = self._jac_rows[i]
            h_dst += [i * 6 + int(col) for col in cols[cols < 6]]
            h_src += [int(p) for p in pos[cols < 6]]
        self._h_dst, self._h_src = np.array(h_dst, dtype=np.intp), np.array(h_src, dtype=np.intp)
        self._h_pose = np.zeros((9, 6))
        self._drift_parity = backend.functions["drift_parity"]
        self._drift_parity.in_buf[2][:] = self.r[:9]
        self._drift_parity.in_buf[5][:] = DRIFT_MIN_REDUNDANCY
        self._z = np.full(12, math.nan)
        self._nu = np.empty(12)
        bounds = [(self.min_length - LEG_LENGTH_MARGIN, self.max_length + LEG_LENGTH_MARGIN)] * 6
        bounds += [(-MAX_TILT_ANGLE, MAX_TILT_ANGLE)] * 2 + [(-MAX_YAW_ANGLE, MAX_YAW_ANGLE)]
        bounds += [(-MAX_BODY_RATE, MAX_BODY_RATE)] * 3
        self._lo, self._hi = (np.array(v) for v in zip(*bounds))
        self._offset = bool(self.leg_offset.any())
        self._leg_room = (self.min_length + LEG_LENGTH_MARGIN, self.max_length - LEG_LENGTH_MARGIN)
        self._workspace = (self.min_length - LEG_LENGTH_MARGIN, self.max_length + LEG_LENGTH_MARGIN)
        self._setup_fast_sample()

    # ---- step 1 and the ring buffer -----------------------------------------

    def _screen(self, y, happened: set):
        # |v| <= m is -m <= v <= m, and a NaN or an infinity fails a bound:
        # in bounds is finite and plausible (controller.usable_channels)
        screened = (y >= self._lo) & (y <= self._hi)
        self._servo_use[:] = False
        if not ALL(screened):
            happened.add(WARN_MEASUREMENT_NONFINITE if not all_finite(y)
                         else WARN_MEASUREMENT_RANGE)
            self._counts[1] += ~screened
        return self._isolate(y, screened, happened)

    def _isolate(self, y, screened, happened: set):
        """The stuck and drift tests' part of :meth:`PythonController._screen`."""
        isolated = self.health.update(y, screened) | self.drift.drifting
        if not ANY(isolated):
            return screened, screened.copy()
        usable = screened & ~isolated
        happened.add(WARN_CHANNEL_ISOLATED)
        pose = self.x[:6] if self.started else self.home
        if not pose_observable(self.leg_jacobian(pose), self.r, usable):
            happened.add(WARN_UNOBSERVABLE)
        return screened, usable

    def _buffer(self, k: int, y, usable, screened, happened: set) -> None:
        legs, imu = self.ages
        if legs != imu or legs > self.horizon:
            return super()._buffer(k, y, usable, screened, happened)
        b = self.buffer_samples
        self._ring_accel[(k - 1) % b] = self.accel
        self._ring_law[(k - 1) % b] = self.x_now
        self._ring_force[(k - 1) % b] = (self._drive_effort if self.drive is not None
                                         else self.forces if self.have_forces else self.holding)
        self._drive_effort[:] = 0.0
        slot = (k - legs) % b
        if legs:                       # the sample's own slot: no reading taken then arrives
            self._ring_use[k % b] = False
            self._ring_screened[k % b] = False
            self._ring_y[k % b] = 0.0
        self._ring_y[slot], self._ring_use[slot], self._ring_screened[slot] = y, usable, screened

    # ---- steps 3 and 4 ---------------------------------------------------------

    def _fuse(self, e, k: int, y, legs_usable: bool, happened: set) -> bool:
        x, P, h = e.x, e.P, e.h
        b = self.buffer_samples
        slot, slot_h = (h + 1) % b, h % b
        y_h, use_h = self._ring_y[slot].copy(), self._ring_use[slot].copy()
        replay = None if ALL(x == self._ring_law[slot_h]) else self._replay_step(x, h)
        x, P, accepted, gated, drift_terms = self._ekf_cycle(
            x, P, y_h, use_h, self._ring_accel[slot_h], self._ring_force[slot_h], replay)
        e.x, e.P, e.h = x, P, h + 1
        if self.drive is not None:
            self._servo_legs[:], self._servo_use[:] = y_h[:6], accepted[:6]
        if not (all_finite(x) and all_finite(P)):
            self._lose(k)
            happened.add(ERR_NUMERIC)
            return False
        if drift_terms is not None:
            nu, h_pose = drift_terms
            watched = self._ring_screened[slot] & self.drift.drifting
            z_parity = self._parity(nu, h_pose, accepted[:9], watched[:9])
            self.drift.update(z_parity, accepted, watched)
        self._counts[0] += accepted
        contradicted = False
        if ANY(gated):
            self._counts[2] += gated
            happened.add(WARN_GATED)
            contradicted = bool(ALL(use_h[:6]) and gated[:6].sum() >= 2)
        e.no_leg = 0 if ANY(accepted[:6]) else e.no_leg + 1
        e.contradicted = e.contradicted + 1 if contradicted else 0
        e.x_now = self._forward(x, k, e.h)
        if (e.no_leg >= self.reinit_samples or e.contradicted >= REINIT_CONTRADICTED_SAMPLES
                or not self._healthy(e.x_now, P, finite=e.x_now is x)):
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

    def _parity(self, nu, h_pose, kept, watched) -> np.ndarray:
        """The parity residuals z (12,) of :func:`parity_residuals_batched`:
        the generated ``drift_parity``'s where its fit is well posed (its
        Cholesky factor's, LAPACK's to rounding), else that function's."""
        f = self._drift_parity
        f.in_buf[0][:], f.in_buf[1][:] = nu[:9], h_pose.reshape(-1, order="F")
        f.in_buf[3][:], f.in_buf[4][:] = kept, watched
        f.call()
        if f.out_buf[1][0] != 1.0:
            return parity_residuals_batched(nu, h_pose, self.r, kept, watched)
        self._z[:9] = f.out_buf[0]
        return self._z

    def _healthy(self, x, P, finite: bool = False) -> bool:
        """:meth:`Estimator._healthy`; ``finite``: x and P are known finite."""
        if not (finite or (all_finite(x) and all_finite(P))):
            return False
        self._legs.in_buf[0][:] = x[:6]
        self._legs.call()
        s = self._legs.out_buf[0]
        lo, hi = self._workspace
        if not (s.min() >= lo and s.max() <= hi and np.abs(x[3:5]).max() <= MAX_TILT_ANGLE):
            return False
        try:
            np.linalg.cholesky(P if self.tuning.disturbance else P[:12, :12])
        except np.linalg.LinAlgError:
            return False
        return True

    def _ekf_cycle(self, x, P, y, usable, accel, effort, x_pred=None):
        if x_pred is not None:         # a replayed prediction: the reference's cycle
            return super()._ekf_cycle(x, P, y, usable, accel, effort, x_pred)
        ekf = self._ekf
        if ekf.in_buf[9] is not self._phi_flat:   # Phi and Q: read from the schedules' buffer
            ekf.bind_input(9, self._phi_flat)     # (again if another controller bound them)
            ekf.bind_input(5, self._q_flat)
        i, w = schedule_point(self._heights, float(x[2]))
        self._sched.at(i, w, self._sched_buf)
        if self._e_cols is not None:   # the e columns: at the forces over the sample
            np.multiply(self._e_cols, effort, out=self._phi_in[:12, EFF:EFF + NEF])
        if self._d_block is not None:
            self._q_in[12:12 + ND, 12:12 + ND] = self._d_block
        a, b = self._mean_prediction()
        self._a_in[...], self._b_in[...] = a, b
        drift_terms = self._innovations(x, y, accel, a, b) if self.drift.enabled else None
        ekf.in_buf[0][:] = x
        self._p_in[...] = P
        ekf.in_buf[2][:] = accel
        y_in = ekf.in_buf[3]
        y_in[:] = 0.0
        np.copyto(y_in, y, where=usable)
        ekf.in_buf[4][:] = usable
        ekf.call()
        x_next, _, accepted, gated, nis = ekf.out_buf
        accepted, gated, nis = accepted > 0.5, gated > 0.5, float(nis[0])
        self._innovation = (nis, int(np.count_nonzero(accepted)))
        x_next, P_next = x_next.copy(), self._p_out.copy()
        if self.tuning.disturbance:
            if ANY(gated[12 - NB:]) or ANY(self.gyro_gated):
                self._restart_gated_gyro_bias(gated, x_next, P_next)
            if ANY(x_next[EFF:EFF + NEF] < LEG_WEAK_EFFECTIVENESS):
                self._restart_declared_effectiveness(x_next, P_next)
            else:
                self.weak_run = 0
            self._restart_surprised_effectiveness(nis, P_next)
        return x_next, P_next, accepted, gated, drift_terms

    def _mean_prediction(self):
        """A, B of :func:`runtime_py.reference.ekf.mean_prediction` at the
        cycle's schedule point (Psi interpolated), in ekf_step's inputs."""
        psi = self._psi
        if psi is not None:
            np.add(self._eye_block, psi[:, :6], out=self._a[:12, 6:12])
            self._a[:12, 12:12 + ND] = psi[:, 6:]
            self._b[:12] = psi[:, 6:]
        return self._a, self._b

    def _innovations(self, x, y, accel, a, b):
        """:meth:`Estimator._innovations_at_prediction` on preallocated arrays."""
        f = self._meas
        np.add(a @ x, b @ accel, out=f.in_buf[0])
        f.call()
        y_pred, nz = f.out_buf[0], f.out_buf[1]
        self._h_pose.reshape(-1)[self._h_dst] = nz[self._h_src]
        nu = np.subtract(y, y_pred, out=self._nu)
        angles = nu[6:9].tolist()
        if not all(map(math.isfinite, angles)):
            return wrapped_innovations(y, y_pred), self._h_pose
        nu[6:9] = [v - TWO_PI * math.floor((v + math.pi) / TWO_PI) for v in angles]
        return nu, self._h_pose

    # ---- steps 2 and 5 -------------------------------------------------------

    def _reference(self, x, q_des, qd_des, qdd_des):
        # |v| <= m fails for a NaN or an infinity: the finite checks of qd, qdd
        ok = (all_finite(q_des) and ALL(np.abs(qd_des) <= self.max_rate)
              and ALL(np.abs(qdd_des) <= self.max_accel))
        if ok:
            self._legs.in_buf[0][:] = q_des
            self._legs.call()
            s = self._legs.out_buf[0]
            lo, hi = self._leg_room
            ok = bool(s.min() >= lo and s.max() <= hi)
        if ok:
            self.hold = np.array(q_des, dtype=float)
            return q_des, qd_des, qdd_des, False
        pose = self.hold if self.hold is not None else x[:6].copy()
        return pose, np.zeros(6), np.zeros(6), True

    def _control(self, x, ref, xi_true=None):
        if self.fl_at_true_state:
            return super()._control(x, ref, xi_true)
        q_ref, qd_ref, qdd_ref = ref
        ctrl = self._ctrl
        self._jac.in_buf[0][:] = x[:6]
        self._jac.call()
        jt = self._jac.out_buf[0].reshape((6, 6), order="F").T
        try:     # cond_1 = ||J^T||_1 ||J^-T||_1, the 1-norm the max column sum (np.linalg.norm)
            cond = np.abs(jt).sum(axis=0).max() * np.abs(np.linalg.inv(jt)).sum(axis=0).max()
        except np.linalg.LinAlgError:
            cond = math.inf
        if not cond <= MAX_JACOBIAN_CONDITION:
            return ERR_ILL_CONDITIONED, None, None
        ctrl.in_buf[0][:] = x[:12]
        ctrl.in_buf[1][:6], ctrl.in_buf[1][6:] = q_ref, qd_ref
        np.subtract(qdd_ref if self.feedforward else 0.0, x[12:12 + ND], out=ctrl.in_buf[2])
        ctrl.call()
        F, u, u_applied = ctrl.out_buf
        F, a = self._effective(x, F, u if self.paper else u_applied)
        if not (all_finite(F) and all_finite(a)):
            return ERR_NUMERIC, None, None
        return OK, F, a

    def _effective(self, x, f_des, a):
        k = self._effectiveness(x) if self.drive is None else np.ones(NEF)
        f_cmd = f_des / k
        lo, hi = self.limits
        if f_cmd.min() >= lo and f_cmd.max() <= hi:
            return f_cmd, a.copy()
        return super()._effective(x, f_des, a)

    def _finish(self, happened: set) -> int:
        if not happened:
            self.conditions = 0
            return OK
        self.conditions = sum(1 << code for code in happened)
        return most_severe(self.conditions)

    # ---- the clean sample: one generated call ---------------------------------

    def reset(self) -> None:
        super().reset()
        self._clean_ready = False
        self._clean_accepted = 0         # clean samples since the counters were last read

    def counters(self) -> np.ndarray:
        if self._clean_accepted:
            self._counts[0] += self._clean_accepted
            self._clean_accepted = 0
        return super().counters()

    def set_estimate(self, x: np.ndarray, P: np.ndarray) -> None:
        super().set_estimate(x, P)
        self._clean_ready = self._ready()

    def set_measurement_ages(self, legs: int, imu: int) -> None:
        super().set_measurement_ages(legs, imu)
        self._clean_ready = self._ready()

    def _setup_fast_sample(self) -> None:
        """The fast sample's chain (modelgen/fast_sample.py): each call reads
        the previous one's outputs in place; the constant inputs set once."""
        fns = self._functions
        if not all(n in fns for n in ("fast_predict", "fast_update", "fast_law")):
            self._fast = None            # a backend without them: step by step always
            return
        # buffers of this controller's own: it binds its state and keeps its
        # constants in them (another controller in the process has its own)
        pred, upd, law = self._fast = tuple(fns[n].clone() for n in
                                            ("fast_predict", "fast_update", "fast_law"))
        flat = self._sched_flat         # the schedule's buffer, interpolated once a cycle
        if "psi" not in flat:           # a tuning without mean steps: step by step
            self._fast = None
            return
        pred.bind_input(2, flat["psi"])  # Psi's rows: its transpose by columns
        for i in range(3):               # x_pred, y_pred, H
            upd.bind_input(i, pred.out_buf[i])
        upd.bind_input(4, self._phi_flat)
        if "e" in flat:
            upd.bind_input(5, flat["e"])
        upd.bind_input(7, self._q_flat)
        ib = upd.in_buf
        ib[9][:], ib[10][:] = self.r, self.tuning.gate_sigma
        ib[11][:NY], ib[11][NY:] = self._lo, self._hi
        ib[12][3 * NY:4 * NY], ib[12][4 * NY:] = self.health.windows, self.health.sigmas
        ib[14][:] = [dict(
            leg_weak=LEG_WEAK_EFFECTIVENESS, stuck_evidence=STUCK_EVIDENCE, drift_k=DRIFT_K,
            drift_clip=DRIFT_CLIP, drift_h=DRIFT_H, drift_min_redundancy=DRIFT_MIN_REDUNDANCY,
            drift_enabled=float(self.drift.enabled),
            spd_states=float(NE if self.tuning.disturbance else 12),
            use_e_columns=float("e" in flat))[n] for n in UPDATE_SETTINGS]
        law.bind_input(0, upd.out_buf[2])  # x_next
        ib = law.in_buf
        ib[1][18:24], ib[1][24:] = self.max_rate, self.max_accel
        ib[2][:] = self.K.reshape(-1, order="F")
        ib[3][:] = [dict(
            force_min=self.limits[0], force_max=self.limits[1],
            force_margin=FORCE_MARGIN * (self.limits[1] - self.limits[0])
            if np.all(np.isfinite(self.limits)) else 0.0,
            leg_room_min=self._leg_room[0], leg_room_max=self._leg_room[1],
            workspace_min=self._workspace[0], workspace_max=self._workspace[1],
            max_tilt=MAX_TILT_ANGLE, max_condition=MAX_JACOBIAN_CONDITION,
            feedforward=float(self.feedforward), paper=float(self.paper),
            effectiveness_min=LEG_EFFECTIVENESS_MIN,
            effectiveness_max=LEG_EFFECTIVENESS_MAX)[n] for n in LAW_SETTINGS]
        self._fast_p_out = upd.out_buf[3].reshape((NE, NE), order="F")
        self._bound = None

    def _ready(self) -> bool:
        """Whether the next sample may be a clean one (:meth:`_clean_sample`):
        the common configuration (no true state, calibration offset or drive;
        the fusion horizon 0 and fresh readings), an estimate that is current
        and healthy in the ways a clean sample keeps (started, not lost, no
        channel isolated, no gyro gated, no leg declared weak, forces
        commanded) and a P exactly symmetric (fast_sample reads it by rows)."""
        return bool(getattr(self, "_fast", None) is not None
                    and not (self.true_state or self.fl_at_true_state or self._offset
                             or self.drive is not None)
                    and self.horizon == 0 and self.ages == (0, 0)
                    and self.started and not self.lost and self.have_forces
                    and self.horizon_time == self.sample - 1
                    and not ANY(self.health.isolated) and not ANY(self.drift.drifting)
                    and not ANY(self.gyro_gated) and self.weak_hold == 0
                    and np.array_equal(self.P, self.P.T))

    def _clean_sample(self, y, q_des, qd_des, qdd_des):
        """One sample in three generated calls (``fast_predict``,
        ``fast_update``, ``fast_law``): (OK, forces) if it was clean, its
        outputs committed as the step-by-step path commits them; else None,
        nothing changed (the caller runs the sample step by step). With the
        fusion horizon 0 the ring buffer is left alone: a step-by-step sample
        writes every slot it reads itself."""
        pred, upd, law = self._fast
        bound = self._bound            # the arrays bound (held: their memory stays theirs)
        if bound is None or bound[0] is not self.x or bound[1] is not self.P \
                or bound[2] is not self.accel or bound[3] is not self.forces:
            pred.bind_input(0, self.x)  # the state itself: read, written after the calls
            pred.bind_input(1, self.accel)
            upd.bind_input(3, self.P)   # symmetric (_ready): rows are columns
            upd.bind_input(6, self.forces)     # the effort: the forces (have_forces)
            self._bound = (self.x, self.P, self.accel, self.forces)
        i, w = schedule_point(self._heights, float(self.x[2]))
        self._sched.at(i, w, self._sched_buf)
        pred.call()
        ib = upd.in_buf
        ib[8][:] = y
        health, stuck = self.health, ib[12]
        stuck[:NY], stuck[NY:2 * NY], stuck[2 * NY:3 * NY] = (
            health.last, health.have_last, health.repeats)
        ib[13][:] = self.drift.parity[:, :9].reshape(-1)
        upd.call()
        clean, _, x_next, _, nis, stuck_next, cusum = upd.out_buf
        if clean[0] != 1.0:
            return None
        ref = law.in_buf[1]
        ref[:6], ref[6:12], ref[12:18] = q_des, qd_des, qdd_des
        law.call()
        clean, _, forces, accel = law.out_buf
        if clean[0] != 1.0:
            return None
        nis = float(nis[0])
        k = self.sample
        self.sample = k + 1
        self.x[:] = x_next
        self.x_now[:] = x_next
        self.P[...] = self._fast_p_out
        self.horizon_time = k
        self.no_leg_samples = self.contradicted = self.weak_run = 0
        health.last[:] = stuck_next[:NY]
        health.have_last[:] = True
        health.repeats[:] = stuck_next[2 * NY:]
        self.drift.parity[:, :9] = cusum.reshape(2, 9)
        self._clean_accepted += 1        # every channel accepted: counters() adds them
        self._innovation = (nis, NY)
        if self.tuning.disturbance:
            # the reference's order restarts e's covariance (if the NIS surprises)
            # before the health check: the check on P_next holds for it too (its
            # e block uncorrelated, its diagonal positive: still positive definite)
            self._restart_surprised_effectiveness(nis, self.P)
        self.hold = np.array(q_des, dtype=float)
        self.forces[:], self.accel[:] = forces, accel
        self.conditions = 0
        return OK, self.forces

    def step(self, y, q_des, qd_des, qdd_des, xi_true=None):
        if self._clean_ready:
            out = self._clean_sample(y, q_des, qd_des, qdd_des)
            if out is not None:
                return out
        out = self._stepwise(y, q_des, qd_des, qdd_des, xi_true)
        self._clean_ready = self._ready()
        return out

    def _stepwise(self, y, q_des, qd_des, qdd_des, xi_true=None):
        """The sample step by step (the reference's order, lean methods)."""
        if self.true_state or self._offset or self.drive is not None:
            return super().step(y, q_des, qd_des, qdd_des, xi_true)
        y = np.asarray(y, dtype=float)
        happened = set()
        self._innovation = (math.nan, 0)
        screened, usable = self._screen(y, happened)
        k = self.sample
        self.sample += 1
        self._buffer(k, y, usable, screened, happened)
        est = self._estimate(k, y, bool(ALL(usable[:6])), happened)
        if est is None:
            return self._finish(happened), self._fallback()
        return self._act(k, est, q_des, qd_des, qdd_des, xi_true, happened)
