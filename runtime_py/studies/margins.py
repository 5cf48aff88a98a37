"""The sampled loop's robustness as python-control systems: margins, delay margins, peaks.

The loop (plant, sensors, EKF, estimate-based feedback linearization, LQR) is
linearized at a pose by central differences of the generated functions, as in
:func:`runtime_py.studies.analysis.closed_loop_spectral_radius`, but cut in two
at the plant's input, the six leg forces F (N):

- the plant ``G`` (``control.ss``, sample time dt): xi+ = A xi + B F,
  y = C xi; 12 states, 6 inputs F, 12 outputs y (the readings);
- the controller ``K``: its state (x_hat, the estimator's NE, and the
  acceleration a of the previous sample its prediction uses), input y,
  output F, with the EKF's gain frozen at its steady state at the pose.

The loop is F = K G F (positive feedback); its return ratio at the plant's
input is M = -K G, the closed loop is stable when det(I + M) has no zero
outside the unit circle. "Per loop" is per degree of freedom: M is taken to
the coordinates of the law's acceleration u (F = T u, T = J^-T M at the pose,
so that the channels are the six decoupled axes of the linearization) and each
axis is broken with the other five closed:
L_i = M_ii - M_ir (I + M_rr)^-1 M_ri. python-control gives each axis's gain,
phase and stability margins (``stability_margins`` on the axis's frequency
response); the delay margin is the phase margin over its crossover frequency,
the smallest over the crossovers. The delay of every channel at once (a bus, a
late computation: what the simulation's ``force-delay`` does) has its own
margin from the eigenvalues of M (the characteristic loci): the smallest
(pi + arg lambda) / omega where |lambda(omega)| = 1. It does not depend on the
coordinates.

Shapes: xi (12,), F (6,), y (12,); frequencies in rad/s; delays in s.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from modelgen.control_design import NE
from modelgen.model import EFF, NEF
from runtime_py.reference.ekf import loop_constants
from runtime_py.studies.analysis import ekf_arguments, steady_state_covariance

AXES = ("x", "y", "z", "phi", "theta", "psi")


@dataclasses.dataclass
class HoverLoop:
    """The loop cut at the plant's input (the module docstring)."""

    plant: object          # control.StateSpace: F (6) -> y (12)
    controller: object     # control.StateSpace: y (12) -> F (6)
    force_per_accel: np.ndarray   # T (6, 6): F = T u at the pose
    dt: float
    pose: np.ndarray       # (6,) the pose linearized at
    reference_input: tuple = ()   # (Br (NE + 6, 6), Dr (6, 6)): the controller's pose reference

    def return_ratio(self):
        """M = -K G (6 x 6), the return ratio at the plant's input."""
        return -(self.controller * self.plant)

    def closed_loop(self):
        """The closed loop (controller and plant), the reference held: a
        ``control.StateSpace`` from a force disturbance at the plant's input (6)
        to the readings y (12)."""
        import control
        return control.feedback(self.plant, self.controller, sign=1)


    def reference_loop(self):
        """The closed loop from the pose reference (6, deviations from ``pose``)
        to the pose (6): a ``control.StateSpace`` for step responses."""
        import control
        (A, B, C, _), (Ac, Bc, Cc, Dc) = (
            (s.A, s.B, s.C, s.D) for s in (self.plant, self.controller))
        Br, Dr = self.reference_input
        top = np.hstack([A + B @ Dc @ C, B @ Cc])
        bottom = np.hstack([Bc @ C, Ac])
        n = A.shape[0]
        out = np.zeros((6, n + Ac.shape[0]))
        out[:, :6] = np.eye(6)
        return control.ss(np.vstack([top, bottom]), np.vstack([B @ Dr, Br]), out,
                          np.zeros((6, 6)), self.dt)


def _jacobian(f, z0: np.ndarray, h: float = 1e-7) -> np.ndarray:
    return np.stack([(f(z0 + h * e) - f(z0 - h * e)) / (2 * h) for e in np.eye(z0.size)], axis=1)


def linearize_loop(params, compiled, paper: bool = False, pose=None, K=None) -> HoverLoop:
    """The loop at ``pose`` (6,; default the hover pose, z = 0.4 m), zero velocity.

    ``K`` (6, 12) replaces the mode's LQR gain (a design's). The EKF's covariance
    is its steady state there; the disturbance and leg-effectiveness estimates
    are held as in ``closed_loop_spectral_radius``."""
    import control

    tuning, K_mode = loop_constants(compiled.constants, paper)
    K = K_mode if K is None else np.asarray(K, float)
    if pose is None:
        pose = np.array(params.home_pose, float)
        pose[2] = 0.4
    xi_d = np.concatenate([np.asarray(pose, float), np.zeros(6)])
    P = steady_state_covariance(compiled, tuning, xi_d)
    args = ekf_arguments(tuning, xi_d[2])
    no_limits = np.array([-np.inf, np.inf])
    F0 = compiled.fl_lqr_control(xi_d, xi_d, np.zeros(6), K, no_limits)[0]
    y0 = compiled.measurement(xi_d)

    def plant(z):                                   # z = (xi, F)
        return np.concatenate([compiled.plant_step(z[:12], z[12:]), compiled.measurement(z[:12])])

    def controller(z):                              # z = (x_hat, a, y, pose reference)
        x_hat, a, y, r = z[:NE], z[NE:NE + 6], z[NE + 6:NE + 18], z[NE + 18:]
        x2 = compiled.ekf_step(x_hat, P, a, y, *args)[0]
        if not tuning.disturbance:
            x2[12:] = 0.0
        x2[EFF:EFF + NEF] = 0.0
        ref = np.concatenate([r, np.zeros(6)])
        F, u, u_applied = compiled.fl_lqr_control(x2[:12], ref, -x2[12:18], K, no_limits)
        return np.concatenate([x2, u if paper else u_applied, F])

    jp = _jacobian(plant, np.concatenate([xi_d, F0]))
    xc0 = np.concatenate([xi_d, np.zeros(NE - 12 + 6)])
    jc = _jacobian(controller, np.concatenate([xc0, y0, xi_d[:6]]))
    n_c, y_end = NE + 6, NE + 18
    dt = float(params.sample_time)
    G = control.ss(jp[:12, :12], jp[:12, 12:], jp[12:, :12], jp[12:, 12:] * 0, dt)
    Kc = control.ss(jc[:n_c, :n_c], jc[:n_c, n_c:y_end], jc[n_c:, :n_c], jc[n_c:, n_c:y_end], dt)
    Kr = (jc[:n_c, y_end:], jc[n_c:, y_end:])
    T = _jacobian(lambda u: compiled.fl_lqr_control(xi_d, xi_d, u, K, no_limits)[0], np.zeros(6))
    return HoverLoop(G, Kc, T, dt, xi_d[:6].copy(), Kr)


def frequencies(dt: float, n: int = 600) -> np.ndarray:
    """A log grid of n frequencies (rad/s) from 1e-2 rad/s to just below Nyquist."""
    return np.logspace(-2, math.log10(0.999 * math.pi / dt), n)


def return_ratio_response(loop: HoverLoop, omega: np.ndarray) -> np.ndarray:
    """M(e^{j omega dt}) (n, 6, 6) in the law's acceleration coordinates."""
    M = loop.return_ratio()
    resp = M(np.exp(1j * omega * loop.dt))          # (6, 6, n)
    T = loop.force_per_accel
    return np.einsum("ij,jkn,kl->nil", np.linalg.inv(T), resp, T)


def axis_loop_response(m: np.ndarray, i: int) -> np.ndarray:
    """L_i (n,): axis i broken, the other five closed (the module docstring)."""
    r = [k for k in range(m.shape[1]) if k != i]
    m_rr = m[:, r][:, :, r]
    solve = np.linalg.solve(np.eye(len(r))[None] + m_rr, m[:, r, i][:, :, None])[:, :, 0]
    return m[:, i, i] - np.einsum("nk,nk->n", m[:, i, r], solve)


def _crossings(mag_minus_1: np.ndarray) -> np.ndarray:
    """Indices k with a sign change between k and k + 1."""
    s = np.sign(mag_minus_1)
    return np.nonzero(s[:-1] * s[1:] < 0)[0]


def delay_margin_of(response: np.ndarray, omega: np.ndarray) -> tuple[float, float]:
    """(delay margin s, its crossover rad/s) of a SISO return ratio L(omega) (n,):
    the smallest phase margin over its crossover frequency over every |L| = 1,
    interpolated linearly in log |L| and in the phase; inf without a crossover."""
    mag = np.log(np.abs(response))
    phase = np.unwrap(np.angle(response))
    best = (math.inf, math.nan)
    for k in _crossings(mag):
        f = mag[k] / (mag[k] - mag[k + 1])
        w = omega[k] + f * (omega[k + 1] - omega[k])
        ph = phase[k] + f * (phase[k + 1] - phase[k])
        pm = (ph + math.pi) % (2 * math.pi)         # phase margin in [0, 2 pi)
        if pm / w < best[0]:
            best = (pm / w, w)
    return best


def uniform_delay_margin(m: np.ndarray, omega: np.ndarray) -> tuple[float, float]:
    """(delay margin s, crossover rad/s) for the same delay on all six channels:
    the characteristic loci of M (the eigenvalues, tracked by sorting on the
    grid, which is fine enough for the margins' digits here)."""
    lam = np.linalg.eigvals(m)                       # (n, 6)
    best = (math.inf, math.nan)
    for k in range(lam.shape[0] - 1):
        for a in lam[k]:
            b = lam[k + 1][np.argmin(np.abs(lam[k + 1] - a))]
            da, db = math.log(abs(a)), math.log(abs(b))
            if da * db >= 0:
                continue
            f = da / (da - db)
            w = omega[k] + f * (omega[k + 1] - omega[k])
            ph = np.angle(a) + f * np.angle(b / a)
            pm = (ph + math.pi) % (2 * math.pi)
            if pm / w < best[0]:
                best = (pm / w, w)
    return best


@dataclasses.dataclass
class Margins:
    """One loop's figures: per axis and for the uniform delay."""

    axes: dict              # axis -> {gain_margin, phase_margin_deg, delay_margin_s, ...}
    uniform_delay_s: float  # the same delay on every channel at once
    uniform_crossover: float
    sensitivity_peak: float         # max over omega of the largest singular value of (I + M)^-1
    complementary_peak: float       # ... of M (I + M)^-1
    poles_radius: float             # the closed loop's largest |pole|
    omega: np.ndarray
    m: np.ndarray

    @property
    def worst_axis(self) -> str:
        return min(self.axes, key=lambda a: self.axes[a]["delay_margin_s"])


def margins(loop: HoverLoop, omega: np.ndarray | None = None) -> Margins:
    """Every figure of :class:`Margins` for the loop (python-control for the
    axes' gain and phase margins, on their frequency responses)."""
    import control

    omega = frequencies(loop.dt) if omega is None else omega
    m = return_ratio_response(loop, omega)
    axes = {}
    for i, name in enumerate(AXES):
        li = axis_loop_response(m, i)
        frd = control.frd(li, omega, dt=loop.dt)
        gm, pm, sm, wpc, wgc, wms = control.stability_margins(frd)
        dm, w_dm = delay_margin_of(li, omega)
        axes[name] = {"gain_margin": float(gm), "phase_margin_deg": float(pm),
                      "stability_margin": float(sm), "phase_crossover": float(wpc),
                      "gain_crossover": float(wgc), "delay_margin_s": dm,
                      "delay_crossover": w_dm,
                      "sensitivity_peak": float(np.max(1.0 / np.abs(1.0 + li)))}
    eye = np.eye(6)[None]
    s = np.linalg.inv(eye + m)
    ud, uw = uniform_delay_margin(m, omega)
    poles = loop.closed_loop().poles()
    return Margins(axes, ud, uw, float(np.linalg.norm(s, 2, axis=(1, 2)).max()),
                   float(np.linalg.norm(m @ s, 2, axis=(1, 2)).max()),
                   float(np.abs(poles).max()), omega, m)


def delayed_spectral_radius(loop: HoverLoop, samples: float) -> float:
    """The closed loop's largest |pole| with every force ``samples`` samples late:
    whole samples a shift register, a fraction f the blend (1 - f) F[k - m] +
    f F[k - m - 1] (the simulation's ``force-delay``)."""
    import control

    whole, frac = int(math.floor(samples)), samples - math.floor(samples)
    n = whole + (1 if frac > 0 else 0)
    if n == 0:
        return float(np.abs(loop.closed_loop().poles()).max())
    # a register of n samples of the six forces: state (F[k-1], ..., F[k-n])
    a = np.zeros((6 * n, 6 * n))
    a[6:, :-6] = np.eye(6 * (n - 1))
    b = np.zeros((6 * n, 6))
    b[:6] = np.eye(6)
    c = np.zeros((6, 6 * n))
    d = np.zeros((6, 6))
    taps = {whole: 1.0 - frac, whole + 1: frac}
    for lag, w in taps.items():
        if w == 0 or lag > n:
            continue
        if lag == 0:
            d += w * np.eye(6)
        else:
            c[:, 6 * (lag - 1):6 * lag] += w * np.eye(6)
    delay = control.ss(a, b, c, d, loop.dt)
    cl = control.feedback(loop.plant * delay, loop.controller, sign=1)
    return float(np.abs(cl.poles()).max())


def breaking_delay_linear(loop: HoverLoop, hi: float = 60.0, tol: float = 0.01) -> float:
    """The smallest delay (samples, fractions by the blend) at which the linear
    loop's largest |pole| reaches 1, by bisection after a scan of whole samples."""
    if delayed_spectral_radius(loop, 0.0) >= 1.0:
        return 0.0
    lo = 0.0
    for d in range(1, int(hi) + 1):
        if delayed_spectral_radius(loop, float(d)) >= 1.0:
            hi = float(d)
            break
        lo = float(d)
    else:
        return math.inf
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if delayed_spectral_radius(loop, mid) >= 1.0:
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)
