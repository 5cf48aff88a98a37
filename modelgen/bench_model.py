"""The CasADi model of one leg on the bench (a leg drive's identification,
``runtime_py.identify``): one leg (Actuonix P16 on one L298N channel,
``modelgen.drive``) alone, driven by a duty profile, unloaded or pushing a
constant known axial load ``F_load`` (N, positive resists extension).

Bench model, state (s, s_dot) (m, m/s), input duty d in [-1, 1] held over each
sample (zero-order hold: ``duty[k]`` acts from ``t[k]`` to ``t[k+1]``, the
potentiometer is read at ``t[k]``)::

    m_r s_ddot = X i(d, s_dot) - friction(s_dot) - k_eta(X i, s_dot) (F_load - F_stop(s, s_dot))
    pot = pot_offset + pot_gain s

with ``modelgen.drive``'s ``motor_current``, ``friction_force``,
``efficiency_factor`` and ``end_stop_force`` on a DriveParams whose identified
fields are CasADi symbols. It is the platform model of ``modelgen.model`` with a
massless platform: the rod is in force balance, so the screw pushes with
F = F_load - F_stop and the end stop's force reaches the motor through the
screw's efficiency like any other load. The load's own mass is left out next
to the reflected inertia m_r (119 kg for the default P16 22:1). Integration:
fixed-step RK4, ``substeps`` per sample (default ``actuators.plant_substeps``,
20: 0.5 ms at 100 Hz), refined 4, 16 or 64 times in a sample that starts
stiff (REFINEMENT: against an end stop or stalled under a load the
efficiency's smoothing makes the leg's damping reach ~6e4 1/s, beyond RK4's
stability at 0.5 ms), one CasADi Function per sample (the sub-steps folds in a
switch), compiled to C when a compiler is there (0.4 s), a ``mapaccum`` over
the log; the fit's model also propagates the sensitivities of the state to
the parameters (forward, exact for the discretized model).
"""
from __future__ import annotations

import dataclasses
from dataclasses import replace

import casadi as cs
import numpy as np

from . import drive as drv
from .cc import compiler
from .drive import DriveParams


#: the numeric DriveParams fields, inputs of the compiled bench functions
FIELDS = tuple(f.name for f in dataclasses.fields(DriveParams)
               if f.type in ("float", float))


#: the fields the fit's model propagates sensitivities for (then the start length)
SENSITIVE = ("torque_constant", "rotor_inertia", "coulomb_friction", "viscous_friction",
             "bridge_drop", "efficiency_driving", "efficiency_backdriven")


def bench_acceleration(d: DriveParams, s, s_dot, duty, f_load, s_min, s_max):
    """s_ddot (m/s^2) of one leg on the bench at length s (m), speed s_dot (m/s),
    duty in [-1, 1], constant axial load f_load (N, positive resists extension);
    CasADi expressions (any field of ``d`` may be a symbol)."""
    f_motor = d.force_constant * drv.motor_current(d, duty, s_dot)
    f_stop = drv.end_stop_force(d, s, s_dot, s_min, s_max)
    f_rod = f_load - f_stop
    # the load's power decides the efficiency; on the bench the rod's force is
    # known (f_rod pushes against the leg: the leg's force on its load is f_rod)
    k_eta = drv.efficiency_factor(d, f_rod, s_dot)
    return (f_motor - drv.friction_force(d, s_dot) - k_eta * f_rod) / d.reflected_inertia


def _symbolic_drive(p: cs.SX, template: DriveParams) -> DriveParams:
    return replace(template, **{name: p[i] for i, name in enumerate(FIELDS)})


def _parameter_vector(d: DriveParams, s_min: float, s_max: float, f_load: float) -> np.ndarray:
    return np.array([float(getattr(d, n)) for n in FIELDS] + [s_min, s_max, f_load])


_CACHE: dict = {}
#: sub-step refinement factors, chosen per sample by the stiffness at its start
REFINEMENT = (1, 4, 16, 64)


def _sample_function(substeps: int, sensitivities: tuple[str, ...] = (),
                     compiled: bool = True) -> cs.Function:
    """One sample: z_next = f(z, duty, dt, p), ``substeps`` RK4 steps of dt/substeps
    (refined where stiff, REFINEMENT).

    z = (s, s_dot) (2,), or with ``sensitivities`` (names of SENSITIVE fields)
    (s, s_dot, vec(S)) (2 + 2 n,), S = d(s, s_dot)/d(those fields..., s0, v0)
    (2, n = len(sensitivities) + 2, column-major); p = the FIELDS of a
    DriveParams, then s_min, s_max (m), F_load (N)."""
    key = (substeps, tuple(sensitivities), compiled)
    if key in _CACHE:
        return _CACHE[key]
    npar = len(FIELDS) + 3
    p = cs.SX.sym("p", npar)
    d = _symbolic_drive(p, DriveParams(model="p16"))
    s_min, s_max, f_load = p[npar - 3], p[npar - 2], p[npar - 1]
    x = cs.SX.sym("x", 2)
    duty, h = cs.SX.sym("duty"), cs.SX.sym("h")

    def f(x):
        return cs.vertcat(x[1], bench_acceleration(d, x[0], x[1], duty, f_load, s_min, s_max))

    k1 = f(x)
    k2 = f(x + h / 2 * k1)
    k3 = f(x + h / 2 * k2)
    k4 = f(x + h * k3)
    x_next = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    if sensitivities:
        n = len(sensitivities) + 2
        sens_idx = [FIELDS.index(name) for name in sensitivities]
        S = cs.SX.sym("S", 2, n)
        b = cs.horzcat(cs.jacobian(x_next, p)[:, sens_idx], cs.SX.zeros(2, 2))
        S_next = cs.mtimes(cs.jacobian(x_next, x), S) + b
        z, z_next = cs.vertcat(x, cs.vec(S)), cs.vertcat(x_next, cs.vec(S_next))
    else:
        z, z_next = x, x_next
    sub = cs.Function("bench_substep", [z, duty, h, p], [z_next])
    # the stiffness at the sample's start: against an end stop, or stalled
    # under a load, the efficiency's smoothing over power_smoothing (1 mW)
    # damps s_dot at up to ~(1/eta_d - eta_b) F^2 / (2 P_s m_r), 5.7e4 1/s at
    # 107 N, where RK4 at 0.5 ms is unstable: the sub-steps are refined there
    acc = bench_acceleration(d, x[0], x[1], duty, f_load, s_min, s_max)
    jx = cs.jacobian(acc, x)
    lam = cs.fabs(jx[1]) + cs.sqrt(cs.fabs(jx[0]))
    hn = h / substeps
    gap = cs.fmin(x[0] - s_min, s_max - x[0]) - cs.fabs(x[1]) * h
    level = cs.if_else(lam * hn < 1.5, 0, cs.if_else(lam * hn < 6, 1, cs.if_else(
        lam * hn < 24, 2, 3)))
    level = cs.fmax(level, cs.if_else(gap < 1e-3, 1, 0))
    choose = cs.Function("bench_refinement", [x, duty, h, p], [level])
    zm = cs.MX.sym("z", z.numel())
    um, dtm, pm = cs.MX.sym("duty"), cs.MX.sym("dt"), cs.MX.sym("p", npar)
    branches = []
    for m in REFINEMENT:
        n = substeps * m
        body = sub.fold(n)(zm, um, dtm / n, pm) if n > 1 else sub(zm, um, dtm, pm)
        branches.append(cs.Function(f"bench_sample_{m}", [zm, um, dtm, pm], [body]))
    switch = cs.Function.conditional("bench_switch", branches[:-1], branches[-1])
    out = switch(choose(zm[:2], um, dtm, pm), zm, um, dtm, pm)
    fn = None
    if compiled:
        try:
            fn = cs.Function("bench_sample", [zm, um, dtm, pm], [out],
                             {"jit": True, "compiler": "shell",
                              "jit_options": {"compiler": compiler(), "flags": ["-O2"],
                                              "verbose": False}})
        except Exception:           # no C compiler: CasADi's virtual machine (7x slower)
            fn = None
    if fn is None:
        fn = cs.Function("bench_sample", [zm, um, dtm, pm], [out])
    _CACHE[key] = fn
    return fn


def simulate_bench(d: DriveParams, s_min: float, s_max: float, t: np.ndarray,
                   duty: np.ndarray, s0: float, f_load: float = 0.0, substeps: int | None = None,
                   sensitivities: bool | tuple[str, ...] = False, v0: float = 0.0) -> dict:
    """The leg on the bench along a log, starting at s0 (m) and speed v0 (m/s).

    t (N,) s, strictly increasing; duty (N,) in [-1, 1] (duty[k] held over
    [t[k], t[k+1]), the last one unused). Returns ``s``, ``s_dot`` (N,) at t
    (m, m/s) and, with ``sensitivities`` (True: every SENSITIVE field, or a tuple
    of their names), ``S`` (N, 2, len(those) + 2): the derivatives of (s, s_dot)
    with respect to those fields (their SI units), then s0 and v0."""
    substeps = substeps or d.plant_substeps
    t, duty = np.asarray(t, float), np.asarray(duty, float)
    if sensitivities is True:
        sensitivities = SENSITIVE
    sensitivities = tuple(sensitivities or ())
    fn = _sample_function(substeps, sensitivities)
    n = len(sensitivities) + 2
    z0 = np.zeros(2 + (2 * n if sensitivities else 0))
    z0[0], z0[1] = s0, v0
    if sensitivities:
        z0[2 + 2 * (n - 2)] = 1.0          # ds/ds0 = 1 at the start
        z0[2 + 2 * (n - 1) + 1] = 1.0      # ds_dot/dv0 = 1
    p = _parameter_vector(d, s_min, s_max, f_load)
    steps = t.size - 1
    z = np.asarray(fn.mapaccum(steps)(z0, duty[None, :steps], np.diff(t)[None, :], p))
    z = np.hstack([z0[:, None], z])
    out = {"s": z[0], "s_dot": z[1]}
    if sensitivities:
        out["S"] = z[2:].T.reshape(t.size, n, 2).transpose(0, 2, 1)
    return out
