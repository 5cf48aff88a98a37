"""The EKF's channel kernels (SX): one scalar channel of the sequential update,
for a dense row of the measurement Jacobian (``ekf_step``'s) or for a row with
known structural zeros (``ekf_step_sparse``'s, the same numbers at a fraction
of the operations). :mod:`modelgen.model` builds the EKF cycles around them."""
from __future__ import annotations

import casadi as cs


def channel_update_function(n: int, name: str = "ekf_channel_update") -> cs.Function:
    """One scalar channel of the sequential update on n states (the channels
    of a diagonal R processed one at a time equal the batch update for a
    linear model):

    ``channel_update(x, P, xp, h, nu0, r, use, gate) -> (x, P, accepted, gated, nis)``:
    innovation nu = nu0 - h (x - xp) (nu0 = y_i - h_i(xp), wrapped for angles:
    the measurement linearized at the prediction xp), s = h P h^T + r; the
    channel is used if ``use`` and s > 0 and (gate <= 0 or nu^2 <= gate^2 s):
    then x + (P h^T) nu / s and P - g g^T with g = P h^T / sqrt(s); else x, P
    unchanged.

    P - g g^T is the Joseph form (I - k h) P (I - k h)^T + r k k^T for the
    gain this filter uses, k = P h^T / s (the two are equal in real
    arithmetic), at a fraction of its cost, and exactly symmetric: g_i g_j and
    g_j g_i are the same product. Its diagonal cannot lose positivity to
    rounding unless h P h^T / r exceeds about 1/eps (P_ii - g_i^2 >= P_ii r / s
    by Cauchy-Schwarz), and the runtimes check P's Cholesky factor every sample.

    ``cols``: see :func:`channel_gain_function`, the sparse form's gain
    (``ekf_step_sparse``, with :func:`downdate_function`).
    """
    x = cs.SX.sym("x", n)
    Pm = cs.SX.sym("P", n, n)
    h = cs.SX.sym("h", n)
    args, (x_next, g, accept, gated, nis) = _channel_terms(x, Pm, h)
    P_next = cs.if_else(accept, Pm - cs.mtimes(g, g.T), Pm)
    return cs.Function(name, [x, Pm, args[0], h, *args[1:]], [x_next, P_next, accept, gated, nis],
                       ["x", "P", "xp", "h", "nu0", "r", "use", "gate"],
                       ["x_next", "P_next", "accepted", "gated", "nis"], {"cse": True})


def _channel_terms(x, Pm, h):
    """The channel's inputs (xp, nu0, r, use, gate) and its terms (x_next, g,
    accepted, gated, nis) for h (dense or with structural zeros)."""
    n = x.numel()
    xp = cs.SX.sym("xp", n)
    nu0, r, use, gate = (cs.SX.sym(v) for v in ("nu0", "r", "use", "gate"))
    nu = nu0 - cs.dot(h, x - xp)
    ph = cs.mtimes(Pm, h)
    s = cs.dot(h, ph) + r
    passes = cs.logic_or(gate <= 0, nu * nu <= gate * gate * s)
    ok = cs.logic_and(use > 0, s > 0)
    accept = cs.logic_and(ok, passes)
    s_safe = cs.if_else(s > 0, s, 1)
    g = ph * (1 / cs.sqrt(s_safe))
    x_next = cs.if_else(accept, x + ph * (nu / s_safe), x)
    nis = cs.if_else(accept, nu * nu / s_safe, 0)
    return ((xp, nu0, r, use, gate),
            (x_next, g, accept, cs.logic_and(ok, cs.logic_not(passes)), nis))


def channel_gain_function(n: int, cols, name: str) -> cs.Function:
    """The first half of :func:`channel_update_function` for an h whose
    non-zeros are in columns ``cols`` (ascending):

    ``gain(x, P, xp, h, nu0, r, use, gate) -> (x, g, accepted, gated, nis)``,
    h the non-zeros only (len(cols),), g = P h^T / sqrt(s) if the channel is
    used, else 0. Only the non-zero terms are summed, in the dense form's order
    (a zero term adds nothing: the same sums). With :func:`downdate_function`'s
    P - g g^T, the numbers of :func:`channel_update_function` for a symmetric
    P (every P of the filter is) and h zero off ``cols``."""
    x = cs.SX.sym("x", n)
    Pm = cs.SX.sym("P", n, n)
    h_nz = cs.SX.sym("h", len(cols))
    h = cs.SX(n, 1)
    for k, col in enumerate(cols):
        h[int(col)] = h_nz[k]
    args, (x_next, g, accept, gated, nis) = _channel_terms(x, Pm, h)
    g_used = cs.if_else(accept, g, cs.DM.zeros(n))
    return cs.Function(name, [x, Pm, args[0], h_nz, *args[1:]], [x_next, g_used, accept, gated, nis],
                       ["x", "P", "xp", "h", "nu0", "r", "use", "gate"],
                       ["x_next", "g", "accepted", "gated", "nis"], {"cse": True})


def downdate_function(n: int, name: str = "ekf_downdate") -> cs.Function:
    """``downdate(P, g) -> P - g g^T`` for a symmetric P (n, n): the lower
    triangle downdated and mirrored (g_i g_j is g_j g_i: exactly the full
    product's numbers); g = 0 leaves P as it is (P - 0 = P)."""
    Pm = cs.SX.sym("P", n, n)
    g = cs.SX.sym("g", n)
    P_next = cs.tril2symm(cs.tril(Pm) - cs.tril(cs.mtimes(g, g.T)))
    return cs.Function(name, [Pm, g], [P_next], ["P", "g"], ["P_next"], {"cse": True})


def parity_residuals_function(name: str, n_channels: int = 9, n_pose: int = 6) -> cs.Function:
    """The drift test's parity residuals in one call (the Python controller's
    fast path; ``runtime_py.reference.channel_health.parity_residuals`` states
    them): ``parity(nu, h, r, kept, watched, min_redundancy) -> (z, posed)``, nu (9,)
    the innovations at the prediction, h (9, 6) the pose columns of their
    Jacobian rows, r (9,) their variances, kept and watched (9,) flags; the
    information Lambda = sum of the kept rows' h^T h / r, its Cholesky factor L
    (by columns; NaN everywhere if a pivot is not positive), dq = Lambda^-1
    sum h^T nu / r; z_i = (nu_i - h_i dq) / sqrt(var_i), var_i = r_i -+
    |L^-1 h_i^T|^2 (kept, watched), where kept or watched and var_i >
    min_redundancy r_i, else NaN. ``posed``: 1 if every pivot exceeds
    1e-6 of its diagonal entry of Lambda (a well-posed fit, where these z are
    LAPACK's to rounding), else 0 (the caller then computes z as the reference
    does: whether a rank-deficient Lambda has a factor is rounding's call)."""
    nu, r, kept, watched = (cs.SX.sym(v, n_channels) for v in ("nu", "r", "kept", "watched"))
    h = cs.SX.sym("h", n_channels, n_pose)
    floor = cs.SX.sym("min_redundancy")
    lam, b = cs.SX(n_pose, n_pose), cs.SX(n_pose, 1)
    for i in range(n_channels):
        row = h[i, :]
        lam = lam + cs.if_else(kept[i] > 0, cs.mtimes(row.T, row) / r[i], cs.DM.zeros(n_pose, n_pose))
        b = b + cs.if_else(kept[i] > 0, row.T * (nu[i] / r[i]), cs.DM.zeros(n_pose))
    low, pivots_ok, posed = [[None] * n_pose for _ in range(n_pose)], 1, 1
    for j in range(n_pose):
        d = lam[j, j] - sum((low[j][k] * low[j][k] for k in range(j)), cs.SX(0))
        pivots_ok = cs.logic_and(pivots_ok, d > 0)
        posed = cs.logic_and(posed, d > 1e-6 * lam[j, j])
        low[j][j] = cs.sqrt(cs.if_else(d > 0, d, 1))
        for i in range(j + 1, n_pose):
            s = lam[i, j] - sum((low[i][k] * low[j][k] for k in range(j)), cs.SX(0))
            low[i][j] = s / low[j][j]

    def forward(v):          # L^-1 v
        w = []
        for a in range(n_pose):
            w.append((v[a] - sum((low[a][k] * w[k] for k in range(a)), cs.SX(0))) / low[a][a])
        return w
    c = forward(b)
    dq = [None] * n_pose     # L^-T c
    for a in reversed(range(n_pose)):
        dq[a] = (c[a] - sum((low[k][a] * dq[k] for k in range(a + 1, n_pose)), cs.SX(0))) / low[a][a]
    z = []
    for i in range(n_channels):
        w = forward([h[i, a] for a in range(n_pose)])
        ww = sum((v * v for v in w[1:]), w[0] * w[0])
        var = cs.if_else(kept[i] > 0, r[i] - ww, r[i] + ww)
        hdq = sum((h[i, a] * dq[a] for a in range(1, n_pose)), h[i, 0] * dq[0])
        used = cs.logic_and(cs.logic_or(kept[i] > 0, watched[i] > 0), var > floor * r[i])
        z.append(cs.if_else(cs.logic_and(pivots_ok, used),
                            (nu[i] - hdq) / cs.sqrt(cs.if_else(var > 0, var, 1)), float("nan")))
    return cs.Function(name, [nu, h, r, kept, watched, floor], [cs.vertcat(*z), posed],
                       ["nu", "h", "r", "kept", "watched", "min_redundancy"], ["z", "posed"],
                       {"cse": True})
