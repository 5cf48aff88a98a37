"""Kinematic calibration (issue 20, section 5): an excitation that exposes the
leg-length offsets and the joint position errors, and their fit to a log.

The measurement model of a pose q_j = (p_j, r_j) held still:

    s_ij = | p_j + R(r_j) (P_i + dP_i) - (B_i + dB_i) | + o_i     (legs, 6)
    e_j  = r_j                                                    (IMU Euler angles, 3)

with B_i, P_i the parameter file's joints (its geometry, any earlier
calibration included), o_i what encoder i reads beyond the true length, dB_i
(in {B}) and dP_i (in {P}) the joints' errors. Each pose gives 9 equations and
6 unknowns (q_j, nuisance), so 3 per pose for the 42 calibration numbers.

What the sensors cannot see (gauge freedoms), and so is not fitted:

* a common shift of the six base joints: it moves {B}'s origin (p_j shifts
  by the same vector, every length and angle stays);
* a common shift of the six platform joints, in {P}: it moves {P}'s origin,
  the control point (p_j shifts by -R_j times it).

{B} and {P} are *defined* by their joints' centroids, so the fit keeps them:
dB and dP each sum to zero over the legs (15 + 15 free numbers), 36 parameters
with the offsets. The frames' orientations are not free: the IMU measures
R(r_j) of {P} against {B} (without it, a rotation of either frame would be a
gauge freedom too, 3 + 3 more). A joint error along its leg and the offset are
told apart only because the leg's direction changes from pose to pose: the
excitation tilts and turns the platform in all six coordinates.

The excitation is a trajectory CSV (``scenarios.from_csv``): holds at poses
spread over the workspace, joined by slow moves. ``fit`` averages the end of
every hold (the platform at rest) and solves for the parameters and the poses
with ``scipy.optimize.least_squares``; the 95 % intervals come from the
Jacobian at the solution and the residual variance.
"""
from __future__ import annotations

import hashlib
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from modelgen.params import Params, leg_lengths_np, rotation_matrix_np

from runtime_py.identify.io import atomic_write as _atomic_write
from runtime_py.report.timeseries import read_timeseries

#: the excitation's defaults: poses, seconds of each hold and the last part of
#: it that the fit averages (the platform at rest after settling)
POSES = 64
HOLD_S = 3.0
AVERAGE_S = 2.0
#: the least time a hold gives the platform to settle before the average (s)
SETTLE_S = 1.0
#: distance (m) every leg keeps from its limits at every pose of the excitation
LEG_MARGIN = 0.03
#: the box the poses are drawn from, about the mid-stroke height: x, y, z
#: offsets (m) and phi, theta, psi (rad)
POSE_SPREAD = np.array([0.06, 0.06, 0.05, 0.25, 0.25, 0.3])
#: the slowest a move may be: m/s and rad/s (far below the reference limits)
MOVE_SPEED = np.array([0.05, 0.05, 0.05, 0.2, 0.2, 0.2])
#: names of the fitted channels (the log's y_0..y_8)
CHANNELS = ("s1", "s2", "s3", "s4", "s5", "s6", "phi", "theta", "psi")
#: the fit refuses (condition number of the weighted problem, unit-scaled
#: parameters, the poses marginalized, above this; a good log: 40, --joints all 1,700) a
#: log whose poses do not determine the parameters
MAX_CONDITION = 5e3
#: and a fit whose residuals exceed the sensors' noise by this factor (RMS of
#: the weighted residuals): the log does not show a platform at rest or this model
MAX_RESIDUAL_SCALE = 30.0
#: residuals beyond this many times the noise (offsets only) suggest joint errors
NOISE_WARNING = 3.0
#: degrees of freedom the fit needs beyond the unknowns
MIN_REDUNDANCY = 10

#: exit codes of `runtime_py calibrate` (docs/calibration.md, docs/reference/cli.md)
EXIT_OK, EXIT_USAGE, EXIT_FIT = 0, 2, 4


class CalibrationError(ValueError):
    """A log or a fit the calibration refuses; ``exit_code`` EXIT_USAGE for an
    unusable input, EXIT_FIT for a fit it cannot trust."""

    def __init__(self, message: str, exit_code: int = EXIT_USAGE):
        super().__init__(message)
        self.exit_code = exit_code


# ---- the excitation -----------------------------------------------------------

def legs_inside(params: Params, q: np.ndarray, margin: float) -> bool:
    """Whether every leg at pose q (6,) is at least ``margin`` (m) inside its limits."""
    s = leg_lengths_np(params.base_joints, params.platform_joints, q)
    return bool(np.all(s >= params.min_length + margin) and np.all(s <= params.max_length - margin))


def _centre(params: Params) -> np.ndarray:
    """The level pose above the home pose whose legs are at mid-stroke on average."""
    centre = np.array(params.home_pose, dtype=float)
    mid = 0.5 * (params.min_length + params.max_length)
    for _ in range(60):
        s = leg_lengths_np(params.base_joints, params.platform_joints, centre).mean()
        centre[2] += mid - s
    return centre


def offset_information(params: Params, q: np.ndarray, samples: int) -> np.ndarray:
    """(6, 6) what a hold at pose q (6,) averaged over ``samples`` samples tells
    about the six offsets, its pose unknown (the pose's block marginalized)."""
    layout = Layout(np.zeros((36, 0)))
    J = _jacobian(params, layout, np.zeros(6), q[None, :], _weights(params, np.array([samples])))
    a, b = J[:, :6], J[:, 6:]
    return a.T @ a - a.T @ b @ np.linalg.solve(b.T @ b, b.T @ a)


def excitation_poses(params: Params, n: int = POSES, seed: int = 0,
                     margin: float = LEG_MARGIN, samples: int = 200) -> np.ndarray:
    """(n, 6) poses, each with every leg ``margin`` inside its limits, chosen for
    the offsets: from a seeded Latin hypercube of 20 n candidates in POSE_SPREAD
    about the mid-stroke height, greedily the pose that most reduces the sum of
    the offsets' variances (A-optimal; every hold's pose is a nuisance unknown),
    then ordered nearest-neighbour from the centre (short moves).
    CalibrationError if the geometry leaves too few candidates."""
    if n < 1:
        raise CalibrationError(f"--poses {n}: needs at least one pose")
    centre = _centre(params)
    rng = np.random.default_rng(seed)
    m = 20 * n
    strata = (np.argsort(rng.random((m, 6)), axis=0) + rng.random((m, 6))) / m
    pool = [q for q in centre + (2 * strata - 1) * POSE_SPREAD if legs_inside(params, q, margin)]
    if len(pool) < 2 * n:
        raise CalibrationError(f"only {len(pool)} of {m} candidate poses keep every leg "
                               f"{margin * 1e3:g} mm inside its limits in this geometry")
    infos = np.array([offset_information(params, q, samples) for q in pool])
    total = 1e-9 * np.eye(6) * np.trace(infos.mean(axis=0))
    chosen: list[int] = []
    for _ in range(n):
        best, best_cost = -1, math.inf
        for k in range(len(pool)):
            if k in chosen:
                continue
            cost = np.trace(np.linalg.inv(total + infos[k]))
            if cost < best_cost:
                best, best_cost = k, cost
        chosen.append(best)
        total = total + infos[best]
    left, order, here = list(chosen), [], centre
    scale = 1.0 / POSE_SPREAD
    while left:
        k = min(left, key=lambda i: float(np.sum(((pool[i] - here) * scale) ** 2)))
        order.append(k)
        left.remove(k)
        here = pool[k]
    return np.array([pool[k] for k in order])


def excitation_rows(params: Params, poses: np.ndarray, hold_s: float = HOLD_S) -> np.ndarray:
    """Trajectory rows (t, q (6)): a hold at the home pose, then every pose held
    ``hold_s`` s, the moves between them at most MOVE_SPEED (>= 1 s), and back home.
    Equal rows make flat holds in ``scenarios.from_csv``'s spline."""
    path = [np.array(params.home_pose, dtype=float)] + list(poses) + [np.array(params.home_pose)]
    rows, t = [], 0.0
    for k, q in enumerate(path):
        if k:
            t += max(1.0, float(np.max(np.abs(q - path[k - 1]) / MOVE_SPEED)))
            t = math.ceil(t * 100) / 100        # on the sample grid
        rows.append([t, *q])
        t += hold_s
        rows.append([t, *q])
    return np.array(rows)


def write_trajectory(path: Path, rows: np.ndarray) -> Path:
    """The trajectory CSV (header t,x,y,z,phi,theta,psi), written atomically."""
    head = "t,x,y,z,phi,theta,psi"
    return atomic_write(path, lambda tmp: np.savetxt(tmp, rows, fmt="%.17g", delimiter=",",
                                                     header=head, comments=""))


def atomic_write(path, write) -> Path:
    """identify.atomic_write, refusing a folder with a CalibrationError."""
    return _atomic_write(path, write, CalibrationError)


# ---- the model ------------------------------------------------------------------

def centroid_free_basis() -> np.ndarray:
    """(18, 15) orthonormal basis of six joint shifts (row-major (6, 3)) whose
    sum over the legs is zero: the identifiable joint errors of one body."""
    from scipy.linalg import null_space

    return null_space(np.kron(np.ones((1, 6)), np.eye(3)))


@dataclass(frozen=True)
class Layout:
    """The fitted parameters theta: the offsets (6), then k coefficients c of
    the joint errors: (dB.ravel(), dP.ravel()) (36,) = ``joint_basis`` (36, k) c."""
    joint_basis: np.ndarray

    @property
    def size(self) -> int:
        return 6 + self.joint_basis.shape[1]

    def unpack(self, theta: np.ndarray):
        """(offset (6,), dB (6, 3), dP (6, 3)) of theta."""
        d = self.joint_basis @ theta[6:]
        return theta[:6], d[:18].reshape(6, 3), d[18:].reshape(6, 3)


def all_joint_basis() -> np.ndarray:
    """(36, 30): both bodies' centroid-free joint shifts (the gauge removed)."""
    n = centroid_free_basis()
    g = np.zeros((36, 30))
    g[:18, :15], g[18:, 15:] = n, n
    return g


def predict(params: Params, layout: Layout, theta: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """(n, 9) legs and Euler angles the model gives at poses (n, 6)."""
    o, dB, dP = layout.unpack(theta)
    base, plat = params.base_joints + dB, params.platform_joints + dP
    out = np.empty((len(poses), 9))
    for j, q in enumerate(poses):
        legs = q[:3] + plat @ rotation_matrix_np(q[3:]).T - base
        out[j, :6] = np.linalg.norm(legs, axis=1) + o
        out[j, 6:] = q[3:]
    return out


# ---- the log ---------------------------------------------------------------------

@dataclass(frozen=True)
class Holds:
    """The log's holds: ``y`` (n, 9) averaged legs (m) and Euler angles (rad),
    ``q_des`` (n, 6) the poses asked for, ``samples`` (n,) averaged per hold,
    ``t`` (n,) each average's end time (s)."""
    y: np.ndarray
    q_des: np.ndarray
    samples: np.ndarray
    t: np.ndarray


def holds_of(t: np.ndarray, y: np.ndarray, q_des: np.ndarray, hold_s: float = HOLD_S,
             average_s: float = AVERAGE_S) -> Holds:
    """The last ``average_s`` s of every stretch of at least ``hold_s`` s over which
    q_des stays constant; samples with a non-finite leg or angle are left out."""
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    if not dt > 0:
        raise CalibrationError("the log has fewer than two samples or times that do not increase")
    still = np.r_[False, np.all(np.abs(np.diff(q_des, axis=0)) <= 1e-12, axis=1)]
    runs, start = [], None
    for k in range(t.size + 1):
        if k < t.size and still[k]:
            start = k - 1 if start is None else start
        elif start is not None:
            runs.append((start, k))
            start = None
    need, avg = int(round(hold_s / dt * 0.95)), max(1, int(round(average_s / dt)))
    ys, qs, ns, ts = [], [], [], []
    for a, b in runs:
        if b - a < need:
            continue
        window = y[b - avg:b, :9]
        ok = np.all(np.isfinite(window), axis=1)
        if ok.sum() < avg // 2:
            continue
        ys.append(window[ok].mean(axis=0))
        qs.append(q_des[b - 1])
        ns.append(int(ok.sum()))
        ts.append(float(t[b - 1]))
    return Holds(np.array(ys).reshape(-1, 9), np.array(qs).reshape(-1, 6), np.array(ns), np.array(ts))


def read_log(path: Path) -> dict:
    """The time series ``sim`` writes (``runtime_py.report.timeseries.read_timeseries``): t, y, q_des;
    CalibrationError (EXIT_USAGE) naming what is wrong with the file."""

    path = Path(path)
    if not path.exists():
        raise CalibrationError(f"{path}: no such log")
    try:
        return read_timeseries(path)
    except (ValueError, OSError) as exc:
        raise CalibrationError(f"{exc} (calibrate needs the time series of `runtime_py sim`: "
                               "t, the raw readings y_0..y_8 and q_des_0..q_des_5)") from None


# ---- the fit ------------------------------------------------------------------------

@dataclass(frozen=True)
class Calibration:
    """The fit: ``offset`` (6,) m and ``base_correction``, ``platform_correction``
    (6, 3) m (the errors of the parameter file's joints, centroid-free), each with
    its 95 % half-interval (``*_ci``, same shapes); ``poses`` (n, 6) the fitted
    poses; ``joints`` the JOINT_MODES entry and ``joint_directions`` how many
    joint-error directions were fitted; ``rms`` (9,) the residual RMS per channel (m, rad); ``scale`` the RMS
    of the weighted residuals (1: the sensors' noise); ``condition`` of the
    weighted Jacobian; ``holds`` the data."""
    offset: np.ndarray
    offset_ci: np.ndarray
    base_correction: np.ndarray
    base_correction_ci: np.ndarray
    platform_correction: np.ndarray
    platform_correction_ci: np.ndarray
    poses: np.ndarray
    rms: np.ndarray
    scale: float
    condition: float
    joints: str
    joint_directions: int
    holds: Holds
    nfev: int


#: ``--joints``: which joint errors the fit takes: none (the offsets alone) or
#: all 30 centroid-free directions. (A subset chosen by its information, with
#: the offsets and poses marginalized, was tried and dropped: the directions it
#: leaves out are those confounded with the offsets, so it biased them by
#: 1-2 mm for 1 mm joint errors, outside its intervals.)
JOINT_MODES = ("none", "all")
Z95 = 1.959963984540054


def _weights(params: Params, samples: np.ndarray) -> np.ndarray:
    """(n, 9) 1 / standard deviation of each hold's averaged legs and angles."""
    sigma = np.r_[np.full(6, params.leg_length_std), np.full(3, params.euler_angle_std)]
    return np.sqrt(np.asarray(samples, dtype=float))[:, None] / sigma[None, :]


def _rotation_derivatives(r: np.ndarray) -> np.ndarray:
    """(3, 3, 3) dR/dr_k of the ZYX rotation (central differences of a smooth
    function: errors of 1e-10, far below what the fit resolves)."""
    h = 1e-5
    out = np.empty((3, 3, 3))
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        out[k] = (rotation_matrix_np(r + e) - rotation_matrix_np(r - e)) / (2 * h)
    return out


def _jacobian(params: Params, layout: Layout, theta, poses, w) -> np.ndarray:
    """Dense (9 n, size + 6 n) Jacobian of the weighted predictions w * predict,
    in theta then the poses (analytic: u = the leg's unit vector)."""
    n, nt = len(poses), layout.size
    o, dB, dP = layout.unpack(theta)
    base, plat = params.base_joints + dB, params.platform_joints + dP
    J = np.zeros((9 * n, nt + 6 * n))
    g = layout.joint_basis
    for j, q in enumerate(poses):
        R = rotation_matrix_np(q[3:])
        legs = q[:3] + plat @ R.T - base
        u = legs / np.linalg.norm(legs, axis=1)[:, None]
        rows = slice(9 * j, 9 * j + 6)
        d_joint = np.zeros((6, 36))
        for i in range(6):
            d_joint[i, 3 * i:3 * i + 3] = -u[i]
            d_joint[i, 18 + 3 * i:18 + 3 * i + 3] = u[i] @ R
        J[rows, :6] = np.eye(6)
        J[rows, 6:nt] = d_joint @ g
        col = nt + 6 * j
        J[rows, col:col + 3] = u
        dR = _rotation_derivatives(q[3:])
        for k in range(3):
            J[rows, col + 3 + k] = np.einsum("ij,ij->i", u, plat @ dR[k].T)
        J[9 * j + 6:9 * j + 9, col + 3:col + 6] = np.eye(3)
    return J * np.asarray(w).ravel()[:, None]


def layout_for(mode: str, params: Params, poses: np.ndarray, samples: np.ndarray) -> Layout:
    """The parameters of ``--joints mode`` for holds at ``poses``."""
    if mode not in JOINT_MODES:
        raise CalibrationError(f"--joints {mode!r}: must be one of {', '.join(JOINT_MODES)}")
    if mode == "none":
        return Layout(np.zeros((36, 0)))
    return Layout(all_joint_basis())


def reduced_information(J: np.ndarray, n: int, nt: int) -> tuple[np.ndarray, float]:
    """The parameters' information (nt, nt) with every hold's pose marginalized
    (the Schur complement of the pose blocks of J^T J, J (9 n, nt + 6 n) with
    hold j's rows 9j..9j+8 and pose columns nt+6j..), and the condition number
    of the problem: that of J with unit-scaled columns (the square root of the
    scaled information's, for the parameters; inf if singular)."""
    info = np.zeros((nt, nt))
    worst_pose = 1.0
    for j in range(n):
        rows = slice(9 * j, 9 * j + 9)
        jt, jq = J[rows, :nt], J[rows, nt + 6 * j:nt + 6 * j + 6]
        c = jq.T @ jq
        ev = np.linalg.eigvalsh(c)
        if not ev[0] > 1e-12 * ev[-1]:
            return info, math.inf
        worst_pose = max(worst_pose, math.sqrt(ev[-1] / ev[0]))
        b = jt.T @ jq
        info += jt.T @ jt - b @ np.linalg.solve(c, b.T)
    d = np.sqrt(np.diag(info))
    if not np.all(d > 0):
        return info, math.inf
    ev = np.linalg.eigvalsh(info / np.outer(d, d))
    if not ev[0] > 0:
        return info, math.inf
    return info, max(worst_pose, math.sqrt(ev[-1] / ev[0]))


def _determined(J: np.ndarray, n: int, nt: int) -> tuple[np.ndarray, float]:
    """:func:`reduced_information`; CalibrationError (EXIT_FIT) if the poses do
    not determine the parameters."""
    info, condition = reduced_information(J, n, nt)
    if not condition < MAX_CONDITION:
        raise CalibrationError(f"the poses do not determine the parameters (condition number "
                               f"{condition:.3g} > {MAX_CONDITION:g}: rank-deficient); log the "
                               "excitation of `runtime_py excite --kinematic`", EXIT_FIT)
    return info, condition


def fit(holds: Holds, params: Params, joints: str = "none") -> Calibration:
    """Fit the offsets and the joint errors of ``joints`` (JOINT_MODES) to the
    holds; CalibrationError: too few poses (EXIT_USAGE), no convergence, a
    rank-deficient problem or residuals the model does not explain (EXIT_FIT)."""
    from scipy.optimize import least_squares

    n = len(holds.y)
    if n < 3:
        raise CalibrationError(f"{n} holds at rest in the log: nothing to fit (run the "
                               "excitation of `runtime_py excite --kinematic`)")
    start = holds.q_des.copy()
    start[:, 3:] = holds.y[:, 6:]            # the IMU's angles are the best start
    layout = layout_for(joints, params, start, holds.samples)
    need = math.ceil((layout.size + MIN_REDUNDANCY) / 3)
    if n < need:
        raise CalibrationError(f"{n} holds at rest in the log; the fit of {layout.size} "
                               f"parameters needs at least {need} (run the excitation of "
                               "`runtime_py excite --kinematic`)")
    w = _weights(params, holds.samples)
    nt = layout.size

    def residuals(z):
        theta, poses = z[:nt], z[nt:].reshape(n, 6)
        return ((predict(params, layout, theta, poses) - holds.y) * w).ravel()

    z0 = np.r_[np.zeros(nt), start.ravel()]
    _determined(_jacobian(params, layout, z0[:nt], start, w), n, nt)   # before, and at the end
    # Levenberg-Marquardt (MINPACK's own QR: no multi-threaded LAPACK SVD of
    # the whole problem, which contends for the cores on a loaded machine)
    sol = least_squares(residuals, z0,
                        jac=lambda z: _jacobian(params, layout, z[:nt], z[nt:].reshape(n, 6), w),
                        method="lm", xtol=1e-12, ftol=1e-12, gtol=1e-10, max_nfev=100)
    if not sol.success or not np.all(np.isfinite(sol.x)):
        raise CalibrationError(f"the fit did not converge ({sol.message})", EXIT_FIT)
    theta, poses = sol.x[:nt], sol.x[nt:].reshape(n, 6)
    J = _jacobian(params, layout, theta, poses, w)
    info, condition = _determined(J, n, nt)
    dof = J.shape[0] - J.shape[1]
    scale = float(math.sqrt(np.sum(sol.fun ** 2) / dof))
    if not scale < MAX_RESIDUAL_SCALE:
        raise CalibrationError(f"the residuals are {scale:.3g} times the sensors' noise (limit "
                               f"{MAX_RESIDUAL_SCALE:g}): the log's holds are not a platform at "
                               "rest seen by these sensors", EXIT_FIT)
    cov = scale ** 2 * np.linalg.inv(info)
    o, dB, dP = layout.unpack(theta)
    g = layout.joint_basis
    cj = g @ cov[6:, 6:] @ g.T               # the joints' coordinates' covariance
    joint_ci = Z95 * np.sqrt(np.clip(np.diag(cj), 0.0, None))
    raw = predict(params, layout, theta, poses) - holds.y
    return Calibration(o, Z95 * np.sqrt(np.diag(cov)[:6]), dB, joint_ci[:18].reshape(6, 3),
                       dP, joint_ci[18:].reshape(6, 3), poses,
                       np.sqrt(np.mean(raw ** 2, axis=0)), scale, condition, joints,
                       g.shape[1], holds, int(sol.nfev))


def design_intervals(params: Params, poses: np.ndarray, samples: int,
                     joints: str = "none") -> tuple[np.ndarray, int]:
    """The 95 % half-intervals (6,) of the offsets that a log of ``poses`` held
    still for ``samples`` samples each would give with the sensors' noise (the
    Jacobian at the nominal parameters), and the joint directions fitted: what
    ``excite --kinematic`` promises."""
    counts = np.full(len(poses), samples)
    layout = layout_for(joints, params, poses, counts)
    J = _jacobian(params, layout, np.zeros(layout.size), poses, _weights(params, counts))
    info, _ = reduced_information(J, len(poses), layout.size)
    cov = np.linalg.pinv(info)
    return Z95 * np.sqrt(np.diag(cov)[:6]), layout.joint_basis.shape[1]


# ---- the fragment ------------------------------------------------------------------

FRAGMENT_MARK = "# [calibration] fitted by `runtime_py calibrate`"


def _rows(a: np.ndarray) -> str:
    return "[" + ", ".join("[" + ", ".join(f"{v:.6e}" for v in row) + "]" for row in a) + "]"


def fragment_text(cal: Calibration, params: Params, source: str, source_sha256: str) -> str:
    """The [calibration] table: totals over the parameter file's own table (the
    fit is relative to its geometry), with a comment header of the fit."""
    o = cal.offset
    dB = params.base_joint_correction + cal.base_correction
    dP = params.platform_joint_correction + cal.platform_correction
    lines = [f"{FRAGMENT_MARK} from {source} (sha256 {source_sha256[:12]}), "
             f"{len(cal.holds.y)} poses, parameters {params.source_name}",
             f"# residual RMS: legs {1e6 * cal.rms[:6].max():.1f} um (worst), Euler angles "
             f"{1e3 * cal.rms[6:].max():.3f} mrad (worst); {cal.scale:.2f} x the sensors' "
             f"noise; condition {cal.condition:.3g}",
             "# 95 % intervals (mm): offsets " + ", ".join(
                 f"{1e3 * v:.3f} +- {1e3 * c:.3f}" for v, c in zip(o, cal.offset_ci))]
    lines.append(f"#   joints ({cal.joints}): {cal.joint_directions} of 30 directions fitted, "
                 f"worst +- {1e3 * cal.base_correction_ci.max():.3f} (base), "
                 f"{1e3 * cal.platform_correction_ci.max():.3f} (platform); each body's joints' "
                 "centroid is held (it defines {B} / {P}); the other directions keep the file's")
    lines += ["[calibration]",
              "leg_length_offset = [" + ", ".join(f"{v:.6e}" for v in o) + "]",
              f"base_joint_correction = {_rows(dB)}",
              f"platform_joint_correction = {_rows(dP)}"]
    return "\n".join(lines) + "\n"


def merge_fragment(params_text: str, fragment: str) -> str:
    """A parameter file's text with its [calibration] table (and the fragment
    header before it) replaced by the fragment, or the fragment appended."""

    out, skipping = [], False
    for line in params_text.splitlines():
        header = re.match(r"\s*\[([^\]]+)\]", line)
        if header:
            skipping = header.group(1).strip() == "calibration"
            if skipping:
                while out and out[-1].startswith("#"):
                    out.pop()
        if not skipping:
            out.append(line)
    return "\n".join(out).rstrip("\n") + "\n\n" + fragment


def format_result(cal: Calibration) -> str:
    """The estimates with their 95 % intervals and the residuals, as a table (mm)."""
    lines = ["leg  offset mm (95 %)      base joint error mm (x, y, z)      "
             "platform joint error mm (x, y, z)"]
    for i in range(6):
        b = ", ".join(f"{1e3 * v:+.3f}" for v in cal.base_correction[i])
        p = ", ".join(f"{1e3 * v:+.3f}" for v in cal.platform_correction[i])
        lines.append(f"{i + 1}    {1e3 * cal.offset[i]:+.3f} +- {1e3 * cal.offset_ci[i]:.3f}    "
                     f"{b} (+- {1e3 * cal.base_correction_ci[i].max():.3f})    "
                     f"{p} (+- {1e3 * cal.platform_correction_ci[i].max():.3f})")
    lines.append("residual RMS: " + ", ".join(
        f"{c} {1e6 * r:.1f} um" for c, r in zip(CHANNELS[:6], cal.rms[:6])) + "; " + ", ".join(
        f"{c} {1e3 * r:.3f} mrad" for c, r in zip(CHANNELS[6:], cal.rms[6:])))
    lines.append(f"{len(cal.holds.y)} poses, {cal.scale:.2f} x the sensors' noise, condition "
                 f"number {cal.condition:.3g}, {cal.nfev} evaluations"
                 + f"; joints ({cal.joints}): {cal.joint_directions} of 30 directions fitted"
                 + ("" if cal.scale < NOISE_WARNING or cal.joints == "all" else
                    f"\nwarning: the residuals are {cal.scale:.1f} x the sensors' noise: joint "
                    "errors the offsets cannot explain? (--joints all fits them)"))
    return "\n".join(lines)


def file_sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()
