"""MuJoCo as the plant: an independent physics engine for the closed loop.

:class:`MujocoPlant` has the interface of ``runtime_py.sim.plants.GeneratedPlant``:
``state`` (12,) the true xi = (position of {P} in {B} m, ZYX Euler angles rad,
their rates), ``measure()`` the noise-free y (12,) computed from MuJoCo's own
kinematics, ``step(F)`` one sample under constant leg forces F (6,) N. The
model is the MJCF of ``modelgen.mjcf`` (same parameters, no CasADi, no
generated code), with the exact inertias written in after compilation.

MuJoCo's equality constraints are soft: the loop closes up to a small
violation (``constraint_violation()``); :meth:`MujocoPlant.hard_acceleration`
gives the accelerations of the hard-constrained multibody system from
MuJoCo's mass matrix, bias forces and constraint Jacobians, for checks.
"""
from __future__ import annotations

import numpy as np

from modelgen import mjcf
from modelgen.params import Params, rotation_matrix_np

try:
    import mujoco
except ImportError as exc:          # a regular dependency; say so in one line
    raise ImportError(f"the MuJoCo plant needs the mujoco package ({exc}): "
                      "pip install mujoco") from None

NLEG = 6


def euler_rate_matrix(r: np.ndarray) -> np.ndarray:
    """E(r) (3, 3) with omega_p = E(r) rdot: body rates from ZYX Euler-angle rates."""
    phi, theta = r[0], r[1]
    sf, cf, st, ct = np.sin(phi), np.cos(phi), np.sin(theta), np.cos(theta)
    return np.array([[1.0, 0.0, -st], [0.0, cf, sf * ct], [0.0, -sf, cf * ct]])


def euler_rate_matrix_dot(r: np.ndarray, rd: np.ndarray) -> np.ndarray:
    """dE/dt (3, 3) at angles r (3,) and rates rd (3,)."""
    phi, theta = r[0], r[1]
    dphi, dtheta = rd[0], rd[1]
    sf, cf, st, ct = np.sin(phi), np.cos(phi), np.sin(theta), np.cos(theta)
    return np.array([[0.0, 0.0, -ct * dtheta],
                     [0.0, -sf * dphi, cf * ct * dphi - sf * st * dtheta],
                     [0.0, -cf * dphi, -sf * ct * dphi - cf * st * dtheta]])


def euler_from_matrix(R: np.ndarray) -> np.ndarray:
    """ZYX Euler angles (phi, theta, psi) (3,) rad of R = Rz(psi) Ry(theta) Rx(phi)."""
    return np.array([np.arctan2(R[2, 1], R[2, 2]), -np.arcsin(np.clip(R[2, 0], -1.0, 1.0)),
                     np.arctan2(R[1, 0], R[0, 0])])


def _quat_to_matrix(quat: np.ndarray) -> np.ndarray:
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, quat)
    return R.reshape(3, 3)


def load_model(params: Params, substeps: int = mjcf.SUBSTEPS,
               integrator: str = mjcf.INTEGRATOR) -> "mujoco.MjModel":
    """The compiled MuJoCo model of ``params`` with the exact inertias.

    The compiler accepts only physical inertias, so the MJCF holds placeholders;
    here ``body_inertia`` and ``body_iquat`` get the parameters' values (the
    paper's platform inertia, which breaks the triangle inequality, and zero
    moments about the legs' axes) and ``mj_setConst`` recomputes what derives
    from them. Raises ValueError (one line) if MuJoCo refuses the model.
    """
    try:
        m = mujoco.MjModel.from_xml_string(mjcf.render_mjcf(params, substeps, integrator))
    except ValueError as exc:
        raise ValueError(f"MuJoCo refused the platform's model: {exc}") from None
    for body, (moments, iquat) in mjcf.exact_inertias(params).items():
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)
        m.body_inertia[b] = moments
        if iquat is not None:
            m.body_iquat[b] = iquat
    d = mujoco.MjData(m)
    mujoco.mj_setConst(m, d)
    return m


class MujocoPlant:
    """The platform simulated by MuJoCo; see the module docstring.

    ``params``: the platform (geometry, masses, inertias, gravity, sample time,
    leg limits); ``xi0`` (12,): the initial state, set consistently in every
    joint (inverse kinematics), so the loop starts closed.
    """

    name = "MuJoCo"

    def __init__(self, params: Params, xi0: np.ndarray, substeps: int = mjcf.SUBSTEPS,
                 integrator: str = mjcf.INTEGRATOR):
        self.params = params
        #: the sha256 of the parameter file it was built from (the metrics' plant_params_sha256)
        self.params_sha256 = params.sha256
        self.model = m = load_model(params, substeps, integrator)
        self.data = mujoco.MjData(m)
        self.substeps = substeps
        self.name = f"MuJoCo {mujoco.__version__} ({integrator}, {substeps} steps per sample)"
        self.min_length, self.max_length = params.min_length, params.max_length
        ids = lambda kind, fmt: [mujoco.mj_name2id(m, kind, fmt.format(i + 1)) for i in range(NLEG)]
        self._base_site = ids(mujoco.mjtObj.mjOBJ_SITE, "base_joint{}")
        self._plat_site = ids(mujoco.mjtObj.mjOBJ_SITE, "platform_joint{}")
        self._end_site = ids(mujoco.mjtObj.mjOBJ_SITE, "leg{}_end")
        bottoms = ids(mujoco.mjtObj.mjOBJ_BODY, "leg{}_bottom")
        tops = ids(mujoco.mjtObj.mjOBJ_BODY, "leg{}_top")
        self._R0 = [_quat_to_matrix(m.body_quat[b]) for b in bottoms]
        self._s0 = np.array([m.body_pos[t][2] for t in tops])
        self._qadr = [m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"leg{i + 1}_u1")]
                      for i in range(NLEG)]
        self._vadr = [m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"leg{i + 1}_u1")]
                      for i in range(NLEG)]
        self._y = np.zeros(12)
        self.state = np.zeros(12)
        self.set_state(xi0)

    # ---- state -------------------------------------------------------------
    def set_state(self, xi: np.ndarray) -> None:
        """Set every joint from xi (12,): the platform's free joint and, by inverse
        kinematics, each leg's hinge angles, slide position and their rates."""
        xi = np.asarray(xi, dtype=float)
        q, qd = xi[:6], xi[6:]
        d, p = self.data, self.params
        R = rotation_matrix_np(q[3:])
        w_p = euler_rate_matrix(q[3:]) @ qd[3:]
        d.qpos[:3] = q[:3]
        d.qpos[3:7] = mjcf.quat_from_matrix(R)
        d.qvel[:3] = qd[:3]            # free joint: linear velocity in {B}
        d.qvel[3:6] = w_p              # angular velocity in the body frame
        omega = R @ w_p
        for i in range(NLEG):
            rp = R @ p.platform_joints[i]
            leg = q[:3] + rp - p.base_joints[i]
            leg_d = qd[:3] + np.cross(omega, rp)
            s = np.linalg.norm(leg)
            n = self._R0[i].T @ (leg / s)              # in the bottom part's home frame
            sd = float(leg @ leg_d) / s
            nd = self._R0[i].T @ ((leg_d - sd * leg / s) / s)
            # n = Rx(a1) Ry(a2) e_z = (sin a2, -sin a1 cos a2, cos a1 cos a2)
            a2 = np.arcsin(np.clip(n[0], -1.0, 1.0))
            a1 = np.arctan2(-n[1], n[2])
            a2d = nd[0] / np.cos(a2)
            a1d = (n[1] * nd[2] - n[2] * nd[1]) / (n[1] ** 2 + n[2] ** 2)
            d.qpos[self._qadr[i]:self._qadr[i] + 3] = (a1, a2, s - self._s0[i])
            d.qvel[self._vadr[i]:self._vadr[i] + 3] = (a1d, a2d, sd)
        d.qacc_warmstart[:] = 0.0
        mujoco.mj_forward(self.model, d)
        self._read_state()

    def _read_state(self) -> None:
        """xi (12,) from the free joint: quaternion -> Euler angles, body rates -> rates."""
        d = self.data
        r = euler_from_matrix(_quat_to_matrix(d.qpos[3:7]))
        self.state[:3] = d.qpos[:3]
        self.state[3:6] = r
        self.state[6:9] = d.qvel[:3]
        self.state[9:] = np.linalg.solve(euler_rate_matrix(r), d.qvel[3:6])

    # ---- the plant interface -------------------------------------------------
    def measure(self) -> np.ndarray:
        """Noise-free y (12,): leg lengths between the base and platform joint sites
        (m), Euler angles of the platform's quaternion (rad), body rates (rad/s).
        A view reused by the next call."""
        d = self.data
        mujoco.mj_kinematics(self.model, d)
        sx = d.site_xpos
        self._y[:6] = np.linalg.norm(sx[self._plat_site] - sx[self._base_site], axis=1)
        self._y[6:9] = euler_from_matrix(_quat_to_matrix(d.qpos[3:7]))
        self._y[9:] = d.qvel[3:6]
        return self._y

    def step(self, forces: np.ndarray) -> None:
        """One sample (``params.sample_time`` s) under constant leg forces (6,) N."""
        self.data.ctrl[:] = forces
        mujoco.mj_step(self.model, self.data, nstep=self.substeps)
        self._read_state()

    # ---- checks ----------------------------------------------------------------
    def constraint_violation(self) -> float:
        """Largest distance (m) between a leg's end and its platform joint."""
        mujoco.mj_kinematics(self.model, self.data)
        sx = self.data.site_xpos
        return float(np.linalg.norm(sx[self._end_site] - sx[self._plat_site], axis=1).max())

    def soft_acceleration(self, forces: np.ndarray) -> np.ndarray:
        """qdd (6,) (Euler-angle accelerations) of mj_forward at the current state
        with its soft constraints (which leave out the constraints' dJ/dt qd)."""
        m, d = self.model, self.data
        d.ctrl[:] = forces
        mujoco.mj_forward(m, d)
        return self._euler_acceleration(d.qacc[:6])

    def hard_acceleration(self, forces: np.ndarray) -> np.ndarray:
        """qdd (6,) of the hard-constrained system at the current state under leg
        forces (6,) N, from MuJoCo's quantities only: its joint-space mass matrix,
        bias forces, actuator forces, the connect points' Jacobians and their
        velocity-product accelerations (dJ/dt qd, with qacc = 0), in the KKT system
        [M J^T; J 0] [qacc; lam] = [tau - c; -dJ/dt qd]."""
        m, d = self.model, self.data
        d.ctrl[:] = forces
        mujoco.mj_forward(m, d)
        nv = m.nv
        M = np.zeros((nv, nv))
        mujoco.mj_fullM(m, M, d.qM)
        rhs_dyn = d.qfrc_actuator - d.qfrc_bias
        J = np.zeros((3 * NLEG, nv))
        jp, jr, je = np.zeros((3, nv)), np.zeros((3, nv)), np.zeros((3, nv))
        for i in range(NLEG):
            mujoco.mj_jacSite(m, d, je, jr, self._end_site[i])
            mujoco.mj_jacSite(m, d, jp, jr, self._plat_site[i])
            J[3 * i:3 * i + 3] = je - jp
        jdot_qd = self._velocity_product_acceleration()
        kkt = np.block([[M, J.T], [J, np.zeros((3 * NLEG, 3 * NLEG))]])
        sol = np.linalg.solve(kkt, np.concatenate([rhs_dyn, -jdot_qd]))
        mujoco.mj_forward(m, d)        # leave the data as mj_forward made it
        return self._euler_acceleration(sol[:6])

    def _velocity_product_acceleration(self) -> np.ndarray:
        """(18,) acceleration of each leg's end relative to its platform joint at
        qacc = 0: the constraints' dJ/dt qd (gravity's offset cancels)."""
        m, d = self.model, self.data
        d.qacc[:] = 0.0
        mujoco.mj_rnePostConstraint(m, d)
        out = np.zeros(3 * NLEG)
        a_e, a_p = np.zeros(6), np.zeros(6)
        for i in range(NLEG):
            mujoco.mj_objectAcceleration(m, d, mujoco.mjtObj.mjOBJ_SITE, self._end_site[i], a_e, 0)
            mujoco.mj_objectAcceleration(m, d, mujoco.mjtObj.mjOBJ_SITE, self._plat_site[i], a_p, 0)
            out[3 * i:3 * i + 3] = a_e[3:] - a_p[3:]
        return out

    def _euler_acceleration(self, qacc_free: np.ndarray) -> np.ndarray:
        """qdd (6,) from the free joint's accelerations (6,): linear in {B} as they
        are, body-frame angular ones to Euler-angle accelerations,
        rdd = E^-1 (d omega_p/dt - dE/dt rdot)."""
        r, rd = self.state[3:6], self.state[9:]
        out = np.empty(6)
        out[:3] = qacc_free[:3]
        out[3:] = np.linalg.solve(euler_rate_matrix(r),
                                  qacc_free[3:6] - euler_rate_matrix_dot(r, rd) @ rd)
        return out
