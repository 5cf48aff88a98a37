"""Numbers that must come out with the same bits on every machine.

LAPACK and BLAS results depend on the kernels OpenBLAS picks for the CPU at
run time (measured: the LQR gain, Phi, Q and P0 changed in their last bits
under four OPENBLAS_CORETYPE values), and numpy's sin and cos are SIMD-dispatched
loops whose last bits no one promises across CPUs or numpy versions (equal
here with and without AVX-512 for numpy 2.4): either would change the bytes
of ``generated/``. Every
constant the generator derives from the parameters (joint positions, LQR
gain, EKF matrices) is therefore computed here in ``DIGITS``-digit arithmetic
(mpmath: pure Python on integers, no BLAS, no SIMD) and rounded once to a
double. The result is the correctly rounded value of the exact computation
on the given doubles, which is the same on every CPU.

Arrays go in and come out as float64 numpy arrays; mpmath stays inside.
"""
from __future__ import annotations

import mpmath
import numpy as np

#: working precision (decimal digits) of every computation here
DIGITS = 50
#: a Riccati solution counts as exact when its residual is this far below the
#: scale of the equation (far below double precision, far above DIGITS)
_RESIDUAL_DIGITS = 40

_ctx = mpmath.MPContext()
_ctx.dps = DIGITS


class ExactError(ArithmeticError):
    """An exact computation did not converge or met a singular matrix."""


def _m(a) -> "mpmath.matrix":
    a = np.atleast_2d(np.asarray(a, dtype=float))
    return _ctx.matrix([[_ctx.mpf(float(v)) for v in row] for row in a])


def _np(m) -> np.ndarray:
    return np.array([[float(m[i, j]) for j in range(m.cols)] for i in range(m.rows)])


def _max_abs(m) -> "mpmath.mpf":
    return max((abs(m[i, j]) for i in range(m.rows) for j in range(m.cols)), default=_ctx.zero)


def _sym(m):
    return (m + m.T) / 2


def cos_sin_deg(degrees) -> tuple[np.ndarray, np.ndarray]:
    """cos and sin (n,) of angles (n,) in degrees, correctly rounded."""
    deg = np.asarray(degrees, dtype=float).ravel()
    rad = [_ctx.mpf(float(d)) * _ctx.pi / 180 for d in deg]
    return (np.array([float(_ctx.cos(r)) for r in rad]),
            np.array([float(_ctx.sin(r)) for r in rad]))


def matmul(*arrays) -> np.ndarray:
    """The product of the arrays (each 2-D), rounded once at the end."""
    out = _m(arrays[0])
    for a in arrays[1:]:
        out = out * _m(a)
    return _np(out)


def solve(a, b) -> np.ndarray:
    """x (n, k) with a x = b, a (n, n) nonsingular."""
    try:
        return _np(_ctx.inverse(_m(a)) * _m(b))
    except ZeroDivisionError:
        raise ExactError("singular matrix") from None


def expm(a, scale: float = 1.0) -> np.ndarray:
    """exp(scale * a) of a square matrix a.

    A coordinate that a leaves alone (its row and its column all zero: the
    gyro bias and the leg effectiveness in the EKF's A_c) is the identity's,
    and the series runs on the other coordinates alone: the same digits as
    the whole matrix's series (mpmath's Taylor scaling and its stopping test
    read the infinity norm, which zero rows do not change; a dot product is
    exact before its one rounding, so zero terms change nothing), at a
    fraction of the cost (27 coordinates to 18: 3.4 times fewer products)."""
    a = np.atleast_2d(np.asarray(a, dtype=float))
    n = a.shape[0]
    moving = [i for i in range(n) if a[i, :].any() or a[:, i].any()]
    out = np.eye(n)
    if moving:
        block = np.ix_(moving, moving)
        out[block] = _np(_ctx.expm(_m(a[block]) * _ctx.mpf(float(scale))))
    return out


def expm_integral(a, t: float) -> np.ndarray:
    """The integral of exp(s a) ds over s in [0, t] of a square matrix a:
    t sum_k (t a)^k / (k + 1)!, summed until a term is below the working
    precision of the sum."""
    ta = _m(a) * _ctx.mpf(float(t))
    n = ta.rows
    term = _ctx.eye(n)
    total = _ctx.eye(n)
    tol = _ctx.mpf(10) ** (-DIGITS)
    for k in range(1, 1000):
        term = term * ta / (k + 1)
        total += term
        if _max_abs(term) <= tol * _max_abs(total):
            return _np(total * _ctx.mpf(float(t)))
    raise ExactError("the series of the integral of exp(s a) did not converge")


def gram(a, scale: float = 1.0) -> np.ndarray:
    """scale * a a^T, exactly symmetric."""
    m = _m(a)
    return _np(_sym(m * m.T * _ctx.mpf(float(scale))))


def congruence(b, c) -> np.ndarray:
    """b c b^T for symmetric c, exactly symmetric."""
    mb = _m(b)
    return _np(_sym(mb * _m(c) * mb.T))


def lqr(a, b, q, r) -> np.ndarray:
    """Continuous LQR gain K = r^-1 b^T X (m, n), X the stabilizing solution of
    a^T X + X a - X b r^-1 b^T X + q = 0 (a (n, n), b (n, m), q (n, n), r (m, m)).

    python-control's ``lqr`` (the control engineer's design, in double
    precision) gives the start; Newton-Kleinman steps then drive the residual,
    evaluated in DIGITS digits, below 1e-40 of the scale. A step's Lyapunov
    equation is solved in double precision: it only steers the iteration,
    whose limit is fixed by the exact residual (the same bits on every CPU).
    """
    import control
    import scipy.linalg

    a, b, q, r = (np.atleast_2d(np.asarray(v, dtype=float)) for v in (a, b, q, r))
    try:
        x0 = np.asarray(control.lqr(a, b, q, r)[1])
    except (ValueError, np.linalg.LinAlgError, control.ControlArgument) as exc:
        raise ExactError(f"no LQR design: {exc}") from None
    ma, mb, mq = _m(a), _m(b), _m(q)
    try:
        r_inv_bt = _ctx.inverse(_m(r)) * mb.T
    except ZeroDivisionError:
        raise ExactError("the input weight is singular") from None
    g = mb * r_inv_bt
    x = _sym(_m(x0))
    scale = max(_max_abs(mq), _max_abs(x), _ctx.one)
    tol = scale * _ctx.mpf(10) ** (-_RESIDUAL_DIGITS)
    for _ in range(12):
        res = ma.T * x + x * ma - x * g * x + mq
        if _max_abs(res) <= tol:
            return _np(r_inv_bt * x)
        closed = _np(ma - g * x)
        step = scipy.linalg.solve_continuous_lyapunov(closed.T, -_np(res))
        x = _sym(x + _m(step))
    raise ExactError("the Riccati iteration did not converge (is the pair stabilizable?)")
