"""Reference trajectories: the paper's "step" and "dancing" scenarios and CSV files.

A :class:`Reference` holds, at every sample time t_k = k dt (k = 0..N-1):
``q_des`` (N, 6), ``qd_des`` (N, 6) and ``qdd_des`` (N, 6) in SI units, the
initial true state ``xi0`` (12,) and a name.
"""
from __future__ import annotations

import csv
import io
import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from modelgen.cli_common import progress_line
from runtime_py.contracts import LEG_LENGTH_MARGIN

#: a trajectory file larger than this (bytes) gets a line on stderr while it is read
BIG_FILE_BYTES = 5_000_000
#: initial state of both paper scenarios (sec. 5): level, centred, at rest
PAPER_XI0 = np.array([0, 0, 0.32, 0, 0, 0, 0, 0, 0, 0, 0, 0], dtype=float)


@dataclass(frozen=True)
class Reference:
    name: str
    t: np.ndarray
    q_des: np.ndarray
    qd_des: np.ndarray
    qdd_des: np.ndarray
    xi0: np.ndarray

    @property
    def xi_des(self) -> np.ndarray:
        """(N, 12) desired state (q_des, qd_des)."""
        return np.hstack([self.q_des, self.qd_des])

    def head(self, rows: int) -> "Reference":
        """The first ``rows`` samples of this reference (the same name and xi0)."""
        return Reference(self.name, self.t[:rows], self.q_des[:rows], self.qd_des[:rows],
                         self.qdd_des[:rows], self.xi0)


class TrajectoryError(ValueError):
    """A trajectory file is malformed; the message names the row."""


def _times(duration: float, dt: float) -> np.ndarray:
    n = int(round(duration / dt))
    return np.arange(n + 1) * dt


def step(dt: float = 0.01) -> Reference:
    """The paper's "step" scenario (eq. 26), 60 s: z_des = 0.4 m throughout (a
    step from 0.32 m at t = 0), then 0.075 m in x, y and 0.15 rad in phi,
    theta, psi, each for 10 s in turn; qd_des = 0."""
    t = _times(60.0, dt)
    q = np.zeros((t.size, 6))
    q[:, 2] = 0.4
    for axis, (lo, value) in enumerate([(10, 0.075), (20, 0.075), (None, None),
                                        (30, 0.15), (40, 0.15), (50, 0.15)]):
        if lo is None:
            continue
        # psi holds up to and including t = 60 (eq. 26); compare in samples, not floats
        k = np.arange(t.size)
        mask = (k >= round(lo / dt)) & (k < round((lo + 10) / dt))
        if lo == 50:
            mask |= k == round(60 / dt)
        q[mask, axis] = value
    zeros = np.zeros_like(q)
    return Reference("step", t, q, zeros, zeros.copy(), PAPER_XI0.copy())


def dancing(dt: float = 0.01) -> Reference:
    """The paper's "dancing" scenario (eq. 27, with erratum 6: zd_des = 0), 20 s:
    q_des = (0, 0, 0.4, 0.1 sin t, 0.1 cos t, 0)."""
    t = _times(20.0, dt)
    q = np.zeros((t.size, 6))
    qd = np.zeros_like(q)
    qdd = np.zeros_like(q)
    q[:, 2] = 0.4
    q[:, 3], q[:, 4] = 0.1 * np.sin(t), 0.1 * np.cos(t)
    qd[:, 3], qd[:, 4] = 0.1 * np.cos(t), -0.1 * np.sin(t)
    qdd[:, 3], qdd[:, 4] = -0.1 * np.sin(t), -0.1 * np.cos(t)
    return Reference("dancing", t, q, qd, qdd, PAPER_XI0.copy())


SCENARIOS = {"step": step, "dancing": dancing}


def _is_number(cell: str) -> bool:
    try:
        float(cell)
        return True
    except ValueError:
        return False


def leg_lengths_of_poses(q: np.ndarray, params) -> np.ndarray:
    """Leg lengths (N, 6) m at the poses q (N, 6) (ZYX angles), all at once."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    cx, sx = np.cos(q[:, 3]), np.sin(q[:, 3])
    cy, sy = np.cos(q[:, 4]), np.sin(q[:, 4])
    cz, sz = np.cos(q[:, 5]), np.sin(q[:, 5])
    r = np.empty((q.shape[0], 3, 3))          # Rz(psi) Ry(theta) Rx(phi)
    r[:, 0, 0], r[:, 0, 1], r[:, 0, 2] = cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx
    r[:, 1, 0], r[:, 1, 1], r[:, 1, 2] = sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx
    r[:, 2, 0], r[:, 2, 1], r[:, 2, 2] = -sy, cy * sx, cy * cx
    legs = (np.matmul(r, params.platform_joints.T) + q[:, :3, None]
            - params.base_joints.T[None])              # (N, 3, 6): one leg per column
    return np.sqrt(np.sum(legs * legs, axis=1))


def workspace_violation(q: np.ndarray, params) -> tuple[int, str] | None:
    """The first of the poses q (N, 6) that puts a leg outside its limits or
    within the controller's margin of them (LEG_LENGTH_MARGIN: the controller
    refuses such a reference and holds the last pose), as (index, what); None
    if every pose is inside."""

    s = leg_lengths_of_poses(q, params)
    lo, hi = params.min_length + LEG_LENGTH_MARGIN, params.max_length - LEG_LENGTH_MARGIN
    bad = (s < lo) | (s > hi)
    rows = np.flatnonzero(bad.any(axis=1))
    if rows.size == 0:
        return None
    k = int(rows[0])
    i = int(np.flatnonzero(bad[k])[0])
    where = ("outside its limits" if not params.min_length <= s[k, i] <= params.max_length
             else f"within the controller's {1e3 * LEG_LENGTH_MARGIN:g} mm margin of its limits")
    return k, (f"leg {i + 1} would be {s[k, i]:.4f} m long, {where} "
               f"[{params.min_length}, {params.max_length}] m")


def leg_limit_violation(q: np.ndarray, params) -> str | None:
    """None if every leg of pose q (6,) is inside its limits and the controller's
    margin, else which is not."""
    bad = workspace_violation(q, params)
    return None if bad is None else bad[1]


def check_workspace(ref: Reference, params) -> None:
    """Raise TrajectoryError at the first sample whose pose puts a leg outside its
    limits or within the controller's margin of them."""
    bad = workspace_violation(ref.q_des, params)
    if bad:
        raise TrajectoryError(f"{ref.name}: at t = {ref.t[bad[0]]:.2f} s the reference pose is "
                              f"outside the workspace: {bad[1]}")


#: the knot data limits of :func:`knot_data`: a quintic Hermite piece (secant
#: delta, length h) whose end slopes m are within [0, SLOPE_LIMIT] delta and end
#: curvatures c within CURVATURE_LIMIT |m| / h, or at an end of slope 0 that is
#: an extremum (curving away from the piece) within EXTREMUM_CURVATURE_LIMIT
#: |delta| / h, is monotone: it stays between its rows' values. The derivative
#: is linear in (m0, m1, c0, c1), and the sets are inside polytopes, so their
#: vertices decide: checked on a fine grid of the piece, they hold up to 1.5,
#: 5.33 and 20.0 (at slope limit 2 the curvature limit drops to 1)
SLOPE_LIMIT = 1.5
CURVATURE_LIMIT = 5.0
EXTREMUM_CURVATURE_LIMIT = 16.0


def knot_data(t: np.ndarray, f: np.ndarray, curvature: bool = True, rest: bool = True):
    """Shape-preserving slopes and curvatures (n, m) at the knots t (n,) of the
    values f (n, m).

    Interior knots: slope 0 where the secants on either side change sign or
    one is 0 (a local extremum or a flat stretch), else their weighted harmonic
    mean (Fritsch-Butland, as scipy's ``PchipInterpolator``) cut to
    SLOPE_LIMIT times the smaller; curvature the three-point second difference,
    cut to CURVATURE_LIMIT |slope| / (the longer adjacent piece), at an
    extremum to EXTREMUM_CURVATURE_LIMIT times the smaller |secant| / piece,
    0 next to a flat stretch (and everywhere if not ``curvature``). First and last knot: curvature
    0, slope 0 with ``rest`` (a pose reference starts and ends at rest, as the
    run starts at rest), else the adjacent secant."""
    h = np.diff(t)[:, None]
    delta = np.diff(f, axis=0) / h
    m = np.zeros_like(f)
    c = np.zeros_like(f)
    if not rest:
        m[0], m[-1] = delta[0], delta[-1]
    if f.shape[0] > 2:
        d0, d1, h0, h1 = delta[:-1], delta[1:], h[:-1], h[1:]
        w0, w1 = 2 * h1 + h0, h1 + 2 * h0
        same = d0 * d1 > 0
        with np.errstate(divide="ignore", invalid="ignore"):
            mean = np.where(same, (w0 + w1) / (w0 / d0 + w1 / d1), 0.0)
        cap = SLOPE_LIMIT * np.minimum(np.abs(d0), np.abs(d1))
        m[1:-1] = np.where(same, np.sign(mean) * np.minimum(np.abs(mean), cap), 0.0)
        if curvature:
            second = 2.0 * (d1 - d0) / (h0 + h1)
            bound = np.where(same, CURVATURE_LIMIT * np.abs(m[1:-1]) / np.maximum(h0, h1),
                             EXTREMUM_CURVATURE_LIMIT * np.minimum(np.abs(d0) / h0,
                                                                   np.abs(d1) / h1))
            c[1:-1] = np.sign(second) * np.minimum(np.abs(second), bound)
    return m, c


def quintic_resample(t_file: np.ndarray, f: np.ndarray, t: np.ndarray, curvature: bool = True,
                     rest: bool = True):
    """The C^2 spline of the rows f (n, m) at the strictly increasing times
    t_file (n,), and its first and second derivatives, at the times t (N,)
    inside [t_file[0], t_file[-1]]: three (N, m) arrays.

    Each piece is the quintic Hermite polynomial of its two rows' values and
    the slopes and curvatures of :func:`knot_data` (zero curvature without
    ``curvature``; ``rest`` as there): values, slopes and curvatures agree at every row (C^2); a
    piece between equal rows is constant (no velocity reference where the pose
    holds) and no piece leaves the range of its two rows (no overshoot: a plain
    natural cubic spline does both). At a row that is a local extremum the
    slope is 0, at one that ends a flat stretch the curvature too. Operation for operation as
    the board's ``scenario.c`` (the same samples to the bit).
    """
    m, c = knot_data(t_file, f, curvature, rest)
    i = np.clip(np.searchsorted(t_file, t, side="right") - 1, 0, t_file.size - 2)
    h = (t_file[i + 1] - t_file[i])[:, None]
    s = ((t - t_file[i])[:, None]) / h
    dp = f[i + 1] - f[i]
    m0, m1 = m[i] * h, m[i + 1] * h        # per piece length
    k0, k1 = c[i] * (h * h), c[i + 1] * (h * h)
    s2 = s * s
    s3 = s2 * s
    # the basis: smoothstep 10 s^3 - 15 s^4 + 6 s^5 (values), s - 6 s^3 + 8 s^4 - 3 s^5
    # and -4 s^3 + 7 s^4 - 3 s^5 (slopes), s^2 (1 - s)^3 / 2 and s^3 (1 - s)^2 / 2 (curvatures)
    b = (s3 * (10.0 + s * (-15.0 + 6.0 * s)), s + s3 * (-6.0 + s * (8.0 - 3.0 * s)),
         s3 * (-4.0 + s * (7.0 - 3.0 * s)), s2 * (0.5 + s * (-1.5 + s * (1.5 - 0.5 * s))),
         s3 * (0.5 + s * (-1.0 + 0.5 * s)))
    db = (30.0 * s2 * (1.0 - s) * (1.0 - s), 1.0 + s2 * (-18.0 + s * (32.0 - 15.0 * s)),
          s2 * (-12.0 + s * (28.0 - 15.0 * s)), s * (1.0 + s * (-4.5 + s * (6.0 - 2.5 * s))),
          s2 * (1.5 + s * (-4.0 + 2.5 * s)))
    ddb = (s * (60.0 + s * (-180.0 + 120.0 * s)), s * (-36.0 + s * (96.0 - 60.0 * s)),
           s * (-24.0 + s * (84.0 - 60.0 * s)), 1.0 + s * (-9.0 + s * (18.0 - 10.0 * s)),
           s * (3.0 + s * (-12.0 + 10.0 * s)))

    def combine(w):
        return dp * w[0] + (m0 * w[1] + m1 * w[2]) + (k0 * w[3] + k1 * w[4])
    return f[i] + combine(b), combine(db) / h, combine(ddb) / (h * h)


def from_csv(path: str | Path, dt: float = 0.01, xi0: np.ndarray | None = None,
             params=None) -> Reference:
    """Read a trajectory: columns t, q_des (6) [, qd_des (6) [, qdd_des (6)]].

    One optional header row: a first row none of whose cells is a number (a
    row with some numbers is data, and a typo in it an error). With ``params``
    every row's pose is checked against the leg limits. Times must increase
    strictly; the reference is resampled at the sample time ``dt`` from the
    first to the last time. Poses only: q_des, qd_des and qdd_des are the C^2
    spline of :func:`quintic_resample` (flat between equal rows, no overshoot)
    and its derivatives. With qd_des: q_des and qd_des are resampled linearly,
    qdd_des is the derivative of qd_des's spline. With all three: all linearly.
    The run starts at rest at ``xi0`` (default: the first q_des).
    """
    data = read_rows(path, params)
    ncols = data.shape[1]
    t_file = data[:, 0]
    n = int(math.floor((t_file[-1] - t_file[0]) / dt + 1e-9))
    t = t_file[0] + np.arange(n + 1) * dt

    def resample(a):
        return np.stack([np.interp(t, t_file, a[:, j]) for j in range(6)], axis=1)

    if ncols == 7:
        q, qd, qdd = quintic_resample(t_file, data[:, 1:7], t)
    elif ncols == 13:
        q, qd = resample(data[:, 1:7]), resample(data[:, 7:13])
        _, qdd, _ = quintic_resample(t_file, data[:, 7:13], t, curvature=False, rest=False)
    else:
        q, qd, qdd = (resample(data[:, c:c + 6]) for c in (1, 7, 13))
    if xi0 is None:
        xi0 = np.concatenate([q[0], np.zeros(6)])
    return Reference(Path(path).stem, t - t[0], q, qd, qdd, np.asarray(xi0, dtype=float))


def read_rows(path: str | Path, params=None) -> np.ndarray:
    """A trajectory CSV's data rows, (n, 7 | 13 | 19), checked as :func:`from_csv`
    describes (numbers, columns, finite, strictly increasing times; with
    ``params`` every row's pose inside the leg limits); TrajectoryError if not."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise TrajectoryError(f"{path.name}: cannot be read as a UTF-8 CSV file ({exc})") from None
    data = _well_formed_rows(text)
    if data is None:                  # something is wrong: the row by row reading names it
        data = _checked_rows(path, text)
    if params is not None:
        bad = workspace_violation(data[:, 1:7], params)
        if bad:
            lineno = _data_line_numbers(text)[bad[0]]
            raise TrajectoryError(f"{path.name}: row {lineno}: the pose is outside the "
                                  f"workspace: {bad[1]}")
    return data


def _data_line_numbers(text: str) -> list[int]:
    """The 1-based line numbers of the data rows (not blank, not the header)."""
    numbers = [i for i, line in enumerate(text.splitlines(), start=1)
               if line.replace(",", "").strip()]
    if numbers and not any(_is_number(c) for c in text.splitlines()[numbers[0] - 1].split(",")):
        numbers = numbers[1:]
    return numbers


def _well_formed_rows(text: str) -> np.ndarray | None:
    """The data rows in one C-speed parse when the file is well formed (an
    optional header of names, then rows of 7, 13 or 19 finite numbers at
    strictly increasing times), else None: a 10^6-row file in seconds."""

    lines = text.splitlines()
    first = next((line for line in lines if line.replace(",", "").strip()), None)
    if first is None:
        return None
    header = not any(_is_number(c) for c in first.split(","))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")      # numpy's notes on empty lines and the like
            data = np.loadtxt(io.StringIO(text), delimiter=",", ndmin=2, dtype=float, comments=None,
                              skiprows=lines.index(first) + 1 if header else 0)
    except ValueError:
        return None
    if (data.shape[0] < 2 or data.shape[1] not in (7, 13, 19) or not np.isfinite(data).all()
            or not (np.diff(data[:, 0]) > 0).all()):
        return None
    return data


def _checked_rows(path: Path, text: str) -> np.ndarray:
    """The rows read one by one, each check naming the row that fails it."""
    rows = []
    header_seen = False
    for lineno, row in enumerate(csv.reader(text.splitlines()), start=1):
        if not row or all(not c.strip() for c in row):
            continue
        numeric = [_is_number(c) for c in row]
        if not all(numeric):
            if not rows and not header_seen and not any(numeric):
                header_seen = True                # one header row, before any data
                continue
            bad = row[numeric.index(False)]
            raise TrajectoryError(f"{path.name}: row {lineno}: not a number: {bad.strip()!r}"
                                  + (" (a header row has no numbers)" if not rows else ""))
        rows.append((lineno, [float(c) for c in row]))
    if len(rows) < 2:
        raise TrajectoryError(f"{path.name}: needs at least two data rows, found {len(rows)}")
    ncols = len(rows[0][1])
    if ncols not in (7, 13, 19):
        raise TrajectoryError(f"{path.name}: row {rows[0][0]}: {ncols} columns; expected 7 "
                              "(t, q_des), 13 (+ qd_des) or 19 (+ qdd_des)")
    for lineno, values in rows:
        if len(values) != ncols:
            raise TrajectoryError(f"{path.name}: row {lineno}: {len(values)} columns, "
                                  f"the first data row has {ncols}")
        bad = [i for i, v in enumerate(values) if not math.isfinite(v)]
        if bad:
            raise TrajectoryError(f"{path.name}: row {lineno}: non-finite value in column {bad[0] + 1}")
    data = np.array([v for _, v in rows])
    t_file = data[:, 0]
    for i in range(1, len(rows)):
        if not t_file[i] > t_file[i - 1]:
            raise TrajectoryError(f"{path.name}: row {rows[i][0]}: time {float(t_file[i])!r} does not "
                                  f"increase (previous {float(t_file[i - 1])!r}); times must increase strictly")
    return data


def load(name_or_path: str, dt: float = 0.01, params=None) -> Reference:
    """A named scenario ("step", "dancing") or a CSV file; with ``params``,
    checked against the workspace (every pose's legs inside their limits)."""
    if name_or_path in SCENARIOS:
        ref = SCENARIOS[name_or_path](dt)
    else:
        path = Path(name_or_path)
        if not path.exists():
            raise TrajectoryError(f"{name_or_path}: neither a scenario ({', '.join(SCENARIOS)}) "
                                  "nor an existing CSV file")
        if path.is_dir():
            raise TrajectoryError(f"{name_or_path}: is a folder, not a CSV trajectory")
        size = path.stat().st_size
        if size > BIG_FILE_BYTES:             # a wait of seconds: say what it is
            progress_line(f"reading {path.name} ({size / 1e6:.0f} MB): parsing, checking every "
                          "pose against the legs' limits, resampling ...")
        ref = from_csv(path, dt, params=params)
    if params is not None:
        check_workspace(ref, params)
    return ref
