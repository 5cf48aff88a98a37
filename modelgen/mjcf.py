"""The platform as a MuJoCo model (MJCF), rendered from the same parameters.

An independent physics model for the closed loop (``runtime_py.plant_mujoco``):
it shares the parameters with the CasADi model, not its equations. Platform
body on a free joint; per leg a bottom part on a universal joint at the base
(two hinges) and a top part on a prismatic joint, closed on the platform by a
``connect`` equality (the spherical joint); a motor on each prismatic joint.

MuJoCo's compiler refuses two things the parameters hold: the paper's platform
inertia breaks the triangle inequality (notes, erratum 11), and the leg parts
have no inertia about their axis. The XML therefore carries placeholders that
it accepts, and :func:`exact_inertias` gives the true values, which the plant
writes into the compiled model (MuJoCo's dynamics do not check them; the
legs' spin about their axis is no degree of freedom, so a zero moment leaves
the mass matrix positive definite).

This module needs no MuJoCo: it only writes text.
"""
from __future__ import annotations

import jinja2
import numpy as np

from .params import Params, rotation_matrix_np

_env = jinja2.Environment(loader=jinja2.PackageLoader("modelgen", "templates"),
                          undefined=jinja2.StrictUndefined, keep_trailing_newline=True)

#: MuJoCo integration step per sample: 10 RK4 steps per 0.01 s sample
SUBSTEPS = 10
INTEGRATOR = "RK4"
#: equality constraints: time constant 2 steps (MuJoCo's smallest safe one),
#: critically damped; impedance at MuJoCo's maximum 0.9999 at every violation
SOLREF_STEPS = 2.0
SOLIMP = (0.9999, 0.9999, 0.001, 0.5, 2.0)
#: placeholder for a zero principal moment (kg m^2), replaced after compilation
_ZERO_PLACEHOLDER = 1e-10


def _f(x) -> str:
    """A number as MJCF text, shortest repr that round-trips (no rounding)."""
    return repr(float(x))


def _v(a) -> str:
    return " ".join(_f(x) for x in np.asarray(a, dtype=float).ravel())


def quat_from_matrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z), w >= 0, of a rotation matrix R (3, 3)."""
    R = np.asarray(R, dtype=float)
    tr = np.trace(R)
    if tr > 0:
        w = np.sqrt(1.0 + tr) / 2
        q = np.array([w, (R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w),
                      (R[1, 0] - R[0, 1]) / (4 * w)])
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k]) * 2
        q = np.empty(4)
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = s / 4
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def leg_frame(n: np.ndarray) -> np.ndarray:
    """Frame (3, 3) of a leg's bottom part, columns x, y, z: z = n (the leg's unit
    direction at the home pose), x horizontal and normal to it (the first hinge)."""
    a = np.cross([0.0, 0.0, 1.0], n)
    if np.linalg.norm(a) < 1e-9:        # a vertical leg: any horizontal axis
        a = np.array([1.0, 0.0, 0.0])
    a /= np.linalg.norm(a)
    return np.column_stack([a, np.cross(n, a), n])


def home_legs(params: Params) -> list[dict]:
    """Per leg at the home pose: base joint b (3,) in {B}, platform joint p (3,)
    in {P}, length s0 (m) and the bottom part's frame (3, 3)."""
    q = params.home_pose
    R = rotation_matrix_np(q[3:])
    legs = []
    for i in range(6):
        b, p = params.base_joints[i], params.platform_joints[i]
        d = q[:3] + R @ p - b
        s0 = float(np.linalg.norm(d))
        legs.append(dict(i=i + 1, b=b, p=p, s0=s0, frame=leg_frame(d / s0)))
    return legs


def platform_principal(params: Params) -> tuple[np.ndarray, np.ndarray]:
    """Principal moments (3,) kg m^2 and axes quaternion (4,) of the platform's
    inertia about its COM in {P} (as the parameters give it, unphysical or not)."""
    moments, axes = np.linalg.eigh(params.platform_inertia)
    if np.linalg.det(axes) < 0:
        axes[:, 2] = -axes[:, 2]
    return moments, quat_from_matrix(axes)


def exact_inertias(params: Params) -> dict[str, tuple[np.ndarray, np.ndarray | None]]:
    """Body name -> (principal moments (3,) kg m^2, inertia quaternion (4,) or None
    to keep the compiled one): the values to write into ``model.body_inertia``
    and ``model.body_iquat`` after compilation."""
    moments, iquat = platform_principal(params)
    out = {"platform": (moments, iquat)}
    for i in range(1, 7):
        out[f"leg{i}_bottom"] = (np.array([params.bottom_inertia, params.bottom_inertia, 0.0]), None)
        out[f"leg{i}_top"] = (np.array([params.top_inertia, params.top_inertia, 0.0]), None)
    return out


def _placeholder(moments: np.ndarray) -> np.ndarray:
    """Principal moments MuJoCo's compiler accepts: each > 0 and the largest no
    more than the sum of the other two."""
    m = np.maximum(np.asarray(moments, dtype=float), _ZERO_PLACEHOLDER)
    k = int(np.argmax(m))
    others = m.sum() - m[k]
    m[k] = min(m[k], others)
    return m


def render_mjcf(params: Params, substeps: int = SUBSTEPS, integrator: str = INTEGRATOR) -> str:
    """The MJCF text (str) of the platform of ``params``, at its home pose.

    ``substeps`` MuJoCo steps make one sample (``params.sample_time`` s);
    ``integrator`` is MuJoCo's ("RK4", "implicitfast", "Euler").
    """
    timestep = params.sample_time / substeps
    legs = home_legs(params)
    q = params.home_pose
    moments, iquat = platform_principal(params)
    ctx = dict(
        source_name=params.source_name, sha256=params.sha256,
        timestep=_f(timestep), integrator=integrator, gravity=_f(-params.gravity),
        solref=f"{_f(SOLREF_STEPS * timestep)} 1", solimp=_v(SOLIMP),
        platform=dict(pos=_v(q[:3]), quat=_v(quat_from_matrix(rotation_matrix_np(q[3:]))),
                      com=_v(params.platform_com), mass=_f(params.platform_mass),
                      iquat=_v(iquat), diaginertia=_v(_placeholder(moments)),
                      radius=_f(np.linalg.norm(params.platform_joints, axis=1).max())),
        bottom=dict(com=_f(params.bottom_com_distance), length=_f(2 * params.bottom_com_distance),
                    mass=_f(params.bottom_mass),
                    diaginertia=_v(_placeholder([params.bottom_inertia] * 2 + [0.0]))),
        top=dict(minus_com=_f(-params.top_com_distance),
                 minus_length=_f(-2 * params.top_com_distance), mass=_f(params.top_mass),
                 diaginertia=_v(_placeholder([params.top_inertia] * 2 + [0.0]))),
        legs=[dict(i=leg["i"], b=_v(leg["b"]), p=_v(leg["p"]), s0=_f(leg["s0"]),
                   quat=_v(quat_from_matrix(leg["frame"]))) for leg in legs],
    )
    return _env.get_template("stewart.xml.j2").render(**ctx)
