"""The law of the Python controller (:mod:`runtime_py.reference.controller`, steps 2,
5 and 6 of its docstring): :class:`Law`, the controller's law part: the reference's
screening and governor, feedback linearization with LQR at the estimate, the
forces compensated for the legs' effectiveness, and the duties of driven legs
(:func:`duty_forces`, their motor forces)."""
from __future__ import annotations

import math

import numpy as np

from modelgen.model import EFF, ND, NEF

# the status codes (OK, ERR_*, WARN_*, STATUS, SEVERITY) and the limits: the
# generated contract (modelgen/contracts/), the C runtime's
from runtime_py.contracts import (
    ERR_ILL_CONDITIONED, ERR_NUMERIC, LEG_EFFECTIVENESS_MAX, LEG_EFFECTIVENESS_MIN,
    LEG_LENGTH_MARGIN, MAX_JACOBIAN_CONDITION, OK,
)

from runtime_py.reference.ekf import interpolate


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


class Law:
    """The law's part of :class:`runtime_py.reference.controller.PythonController`
    (a base class: the state it works on is the controller's)."""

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
        accel = interpolate(self.tuning.heights, self.tuning.driven_accelerations, x[2]) @ share
        return duty, accel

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
