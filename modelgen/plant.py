"""The parametric plant: the platform's physical parameters as an input vector.

The generated ``plant_step`` and ``plant_step_driven`` have the parameters
folded in as constants; a Monte Carlo study or a model-mismatch run that
perturbs them would generate and compile a plant per variant. The functions
here take them as a vector theta (:data:`PLANT_PARAMETERS`, built by
:func:`plant_parameters` from any parameter file) instead, from the same
physics (``modelgen.physics``' energy and drive terms, the same operations):

- ``plant_step_param(xi, F, theta) -> xi_next``: ``plant_step`` of the
  platform theta describes (RK4, ``simulation.plant_substeps`` sub-steps);
- ``plant_step_driven_param(xi, duty, theta) -> xi_next``: the same on P16
  legs (``actuators.plant_substeps`` sub-steps);
- ``measurement_param(xi, theta) -> y``: the noise-free measurement (12,).

Equal, to rounding, to the functions generated from the perturbed file
itself whenever that file differs from the generating one only in
:data:`PLANT_PARAMETERS` (:func:`parametric_problems` names what else differs).
"""
from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import casadi as cs
import numpy as np

from . import physics as phy
from .params import Params

_LEG_KEYS = (("bottom_mass", "legs.bottom_mass", "kg"),
             ("bottom_com_distance", "legs.bottom_com_distance", "m"),
             ("bottom_inertia", "legs.bottom_inertia_transverse", "kg m^2"),
             ("top_mass", "legs.top_mass", "kg"),
             ("top_com_distance", "legs.top_com_distance", "m"),
             ("top_inertia", "legs.top_inertia_transverse", "kg m^2"))
#: the drive's parameters the driven plant depends on (DriveParams fields)
DRIVE_KEYS = ("gear_ratio", "screw_lead", "supply_voltage", "bridge_drop", "bridge_resistance",
              "motor_resistance", "torque_constant", "rotor_inertia", "viscous_friction",
              "coulomb_friction", "efficiency_driving", "efficiency_backdriven",
              "friction_smoothing_speed", "bridge_smoothing_voltage", "power_smoothing",
              "end_stop_stiffness", "end_stop_damping")
_INERTIA = (("xx", 0, 0), ("yy", 1, 1), ("zz", 2, 2), ("xy", 0, 1), ("xz", 0, 2), ("yz", 1, 2))


def _names() -> tuple[str, ...]:
    names = ["environment.gravity", "platform.mass"]
    names += [f"platform.inertia_{n}" for n, _, _ in _INERTIA]
    names += [f"platform.com_offset_{a}" for a in "xyz"]
    names += [key for _, key, _ in _LEG_KEYS]
    names += ["legs.min_length", "legs.max_length"]
    for joints in ("base_joints", "platform_joints"):
        names += [f"geometry.{joints}_{i + 1}{a}" for i in range(6) for a in "xyz"]
    names += [f"actuators.{k}" for k in DRIVE_KEYS]
    return tuple(names)


#: the entries of theta, in order: the parameter file's key (matrices and
#: joints by entry, legs numbered from 1), SI units
PLANT_PARAMETERS = _names()
N_PLANT_PARAMETERS = len(PLANT_PARAMETERS)


def plant_parameters(params: Params) -> np.ndarray:
    """theta (N_PLANT_PARAMETERS,) of a platform: gravity m/s^2, platform mass kg,
    inertia about the COM in {P} (xx, yy, zz, xy, xz, yz) kg m^2, COM offset in
    {P} m, the legs' masses kg, COM distances m and transverse inertias kg m^2,
    the leg limits m (the end stops of P16 legs and where a run stops), the
    base and platform joints (leg 1 x, y, z, ... leg 6) m, the drive's
    parameters (:data:`DRIVE_KEYS`, SI units)."""
    p = params
    inertia = [p.platform_inertia[i, j] for _, i, j in _INERTIA]
    legs = [getattr(p, attr) for attr, _, _ in _LEG_KEYS]
    theta = np.concatenate([[p.gravity, p.platform_mass], inertia, p.platform_com, legs,
                            [p.min_length, p.max_length], np.ravel(p.base_joints),
                            np.ravel(p.platform_joints),
                            [getattr(p.drive, k) for k in DRIVE_KEYS]]).astype(float)
    assert theta.shape == (N_PLANT_PARAMETERS,)
    return theta


def index(name: str) -> int:
    """Position of ``name`` (an entry of :data:`PLANT_PARAMETERS`) in theta."""
    return PLANT_PARAMETERS.index(name)


def parametric_problems(plant: Params, generated_from: Params) -> list[str]:
    """What keeps the parametric plant generated from ``generated_from`` from
    being ``plant``: the settings it has built in (sample time, sub-steps, leg
    energy model), one line each naming the key and both values; [] if none."""
    out = []
    for key, attr in (("simulation.sample_time", "sample_time"),
                      ("simulation.plant_substeps", "plant_substeps"),
                      ("legs.energy", "leg_energy")):
        a, b = getattr(plant, attr), getattr(generated_from, attr)
        if a != b:
            out.append(f"{key} = {a!r}, the generated parametric plant's is {b!r}")
    a, b = plant.drive.plant_substeps, generated_from.drive.plant_substeps
    if a != b:
        out.append(f"actuators.plant_substeps = {a!r}, the generated parametric plant's is {b!r}")
    return out


def _unpack(theta, params: Params):
    """The symbols of theta (SX, N_PLANT_PARAMETERS) as the model's parameters."""
    k = iter(range(N_PLANT_PARAMETERS))

    def take(n=1):
        idx = [next(k) for _ in range(n)]
        return theta[idx[0]] if n == 1 else cs.vertcat(*[theta[i] for i in idx])
    gravity, mass = take(), take()
    moments = {name: take() for name, _, _ in _INERTIA}
    inertia = cs.SX(3, 3)
    for name, i, j in _INERTIA:
        inertia[i, j] = moments[name]
        inertia[j, i] = moments[name]
    com = take(3)
    legs = SimpleNamespace(leg_energy=params.leg_energy,
                           **{attr: take() for attr, _, _ in _LEG_KEYS})
    s_min, s_max = take(), take()
    base = cs.horzcat(*[take(3) for _ in range(6)])          # (3, 6), column i = leg i
    plat = cs.horzcat(*[take(3) for _ in range(6)])
    drive = replace(params.drive, **{key: take() for key in DRIVE_KEYS})
    return SimpleNamespace(gravity=gravity, mass=mass, inertia=inertia, com=com, legs=legs,
                           s_min=s_min, s_max=s_max, base=base, plat=plat, drive=drive)


def _dynamics(params: Params):
    """SX functions of theta: the leg lengths, q-ddot of the ideal plant, the
    driven dynamics and the measurement, built the way ``build_model`` builds
    them (one leg's Euler-Lagrange force in its joint coordinates, mapped
    through the joints' chain rule; M from the Hessians of T)."""
    NQ, NLEG = phy.NQ, phy.NLEG
    theta = cs.SX.sym("theta", N_PLANT_PARAMETERS)
    th = _unpack(theta, params)
    gvec = cs.vertcat(0.0, 0.0, -th.gravity)

    # one leg, in its platform-joint coordinates, its parameters an input
    b, qp, qpd, qpdd = (cs.SX.sym(n, 3) for n in ("b", "qp", "qpd", "qpdd"))
    leg_sym = cs.SX.sym("leg", len(_LEG_KEYS) + 1)           # the leg's parameters, gravity
    leg_p = SimpleNamespace(leg_energy=params.leg_energy,
                            **{attr: leg_sym[i] for i, (attr, _, _) in enumerate(_LEG_KEYS)})
    t_leg, v_leg = phy.leg_energy_terms(b, qp, qpd, leg_p,
                                        cs.vertcat(0.0, 0.0, -leg_sym[len(_LEG_KEYS)]))
    mom = cs.gradient(t_leg, qpd)
    f_leg = (cs.jtimes(mom, cs.vertcat(qp, qpd), cs.vertcat(qpd, qpdd))
             - cs.gradient(t_leg, qp) + cs.gradient(v_leg, qp))
    leg_id = cs.Function("leg_id", [b, qp, qpd, qpdd, leg_sym], [f_leg])
    leg_mass = cs.Function("leg_mass", [b, qp, leg_sym],
                           [cs.densify(cs.hessian(t_leg, qpd)[0])])
    leg_args = cs.vertcat(*[getattr(th.legs, attr) for attr, _, _ in _LEG_KEYS], th.gravity)

    q, qd, qdd = (cs.SX.sym(n, NQ) for n in ("q", "qd", "qdd"))
    xi = cs.vertcat(q, qd)
    t_plat, v_plat, R = phy.platform_energy_terms(q, qd, th.mass, th.com, th.inertia, gvec)
    tau_plat = (cs.jtimes(cs.gradient(t_plat, qd), xi, cs.vertcat(qd, qdd))
                - cs.gradient(t_plat, q) + cs.gradient(v_plat, q))
    joints = q[:3] + cs.mtimes(R, th.plat)                   # (3, 6)
    joints_d = cs.jtimes(joints, q, qd)
    joints_dd = cs.jtimes(joints_d, xi, cs.vertcat(qd, qdd))
    # sum_i J_pi^T f_i as the gradient of sum_i q_pi . f_i with f held fixed
    f_joint = cs.SX.sym("f_joint", 3, NLEG)
    assemble = cs.Function("assemble", [q, qd, qdd, f_joint, theta],
                           [tau_plat + cs.gradient(cs.sum2(cs.sum1(joints * f_joint)), q)])
    f_all = cs.horzcat(*[leg_id(th.base[:, i], joints[:, i], joints_d[:, i], joints_dd[:, i],
                                leg_args) for i in range(NLEG)])
    tau = assemble(q, qd, qdd, f_all, theta)
    m_total = cs.hessian(t_plat, qd)[0]
    jp = cs.jacobian(cs.vec(joints), q)                      # (18, 6)
    for i in range(NLEG):
        jpi = jp[3 * i:3 * i + 3, :]
        m_total += cs.mtimes([jpi.T, leg_mass(th.base[:, i], joints[:, i], leg_args), jpi])
    M = cs.densify(m_total)
    s_all = cs.sqrt(cs.sum1((joints - th.base) ** 2)).T      # (6,)
    J = cs.densify(cs.jacobian(s_all, q))
    h = cs.substitute(tau, qdd, cs.SX.zeros(NQ))
    F = cs.SX.sym("F", NLEG)
    qdd_ideal = phy.cholesky_solve(M, cs.mtimes(J.T, F) - h)
    forward = cs.Function("forward_dynamics_param", [xi, F, theta], [qdd_ideal],
                          ["xi", "F", "theta"], ["qdd"], {"cse": True})
    duty = cs.SX.sym("duty", NLEG)
    jdot_qd = cs.jtimes(cs.mtimes(J, qd), q, qd)
    qdd_driven, _, _ = phy.driven_terms(qd, duty, M, h, J, s_all, jdot_qd, th.drive,
                                        th.s_min, th.s_max)
    driven = cs.Function("driven_dynamics_param", [xi, duty, theta], [qdd_driven],
                         ["xi", "duty", "theta"], ["qdd"], {"cse": True})
    y = cs.vertcat(s_all, q[3:], phy.body_angular_velocity(q[3:], qd[3:]))
    measurement = cs.Function(phy.PREFIX + "measurement_param", [xi, theta], [y],
                              ["xi", "theta"], ["y"], {"cse": True})
    return forward, driven, measurement


def build_parametric_plant(params: Params) -> dict[str, cs.Function]:
    """``plant_step_param``, ``plant_step_driven_param``, ``measurement_param``
    (module docstring) with the sub-steps and sample time of ``params``."""
    forward, driven, measurement = _dynamics(params)
    dt = params.sample_time
    n, nd = params.plant_substeps, params.drive.plant_substeps
    inputs = [("theta", N_PLANT_PARAMETERS)]
    _, step = phy.rk4_plant(lambda x, F, th: forward(x, F, th), [("F", phy.NLEG)] + inputs,
                            dt / n, n, "rk4_substep_param", phy.PREFIX + "plant_step_param",
                            ["xi", "F", "theta"])
    _, step_d = phy.rk4_plant(lambda x, d, th: driven(x, d, th), [("duty", phy.NLEG)] + inputs,
                              dt / nd, nd, "rk4_substep_driven_param",
                              phy.PREFIX + "plant_step_driven_param", ["xi", "duty", "theta"])
    return {"plant_step_param": step, "plant_step_driven_param": step_d,
            "measurement_param": measurement}


def substep_errors(model, xi: np.ndarray, u: np.ndarray, substeps, reference: int = 64,
                   driven: bool = False) -> dict[int, np.ndarray]:
    """The error of one sample of RK4 with n sub-steps against ``reference``
    sub-steps, for each n of ``substeps``: from each state xi (N, 12) under
    the held input u (N, 6) (forces N, or duties with ``driven``), the largest
    |difference| over the N samples of positions (m), angles (rad), velocities
    (m/s) and angular rates (rad/s): n -> (4,)."""
    p = model.params
    if driven:
        dyn = model.driven_dynamics

        def qdd(x, v):
            return dyn(x, v)[0]
    else:
        fd = phy.expand_sx(model.forward_dynamics, "forward_dynamics_sx")

        def qdd(x, v):
            return fd(x[:phy.NQ], x[phy.NQ:], v)

    def sample(n):
        _, step = phy.rk4_plant(qdd, [("u", phy.NLEG)], p.sample_time / n, n, "rk4", "sample",
                                ["xi", "u"])
        return np.array(step.map(xi.shape[0])(xi.T, u.T)).T
    exact = sample(reference)
    out = {}
    for n in substeps:
        e = np.abs(sample(n) - exact).max(axis=0)
        out[n] = np.array([e[:3].max(), e[3:6].max(), e[6:9].max(), e[9:].max()])
    return out
