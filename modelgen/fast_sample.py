"""The Python controller's common sample in three generated calls (issue 25's
fast Python loop), for :class:`runtime_py.reference.fast.FastController`.

A sample of the controller (``runtime_py/reference/controller.py``) is
*clean* when nothing out of the ordinary happens in it: every reading is
finite and plausible, no channel is stuck, drifting or gated, the estimate
stays healthy, the reference is valid, the law's Jacobian well conditioned and
its forces inside the limits. Such a sample's status is OK, and its arithmetic
is a fixed sequence with no branch that changes what is computed:

- ``fast_predict(x, a, A, B) -> (x_pred, y_pred, H)``: the mean prediction
  x- = A x + B a and the EKF's measurement model there with its Jacobian
  (dense, NY x NE): ``ekf_step``'s own first steps;
- ``fast_update(x_pred, y_pred, H, P, Phi, Q, y, r, gate, bounds, stuck,
  cusum, settings) -> (clean, checks, x_next, P_next, nis, stuck_next,
  cusum_next)``: the screening (bounds) and the stuck test's update, the EKF
  cycle (``ekf_step_sparse``'s kernels: the same numbers), the drift test's
  parity residuals (``drift_parity``'s) and CUSUM update, and the estimate's
  health: finite, not weak, P's Cholesky pivots positive. It does not depend
  on the platform's parameters, only on the Jacobian's pattern of structural
  zeros: its file (``stewart_fast.c``) is the same for every parameter file of
  one pattern, and its library is compiled once per machine, never on the way
  from a parameter edit to a result;
- ``fast_law(x, ref, K, settings) -> (clean, checks, forces, accel)``: the new
  estimate in the workspace (legs, tilt), the reference's screening, the
  Jacobian's condition and the law (``fl_lqr_control``), the forces divided by
  the legs' expected effectiveness and inside the limits.

The caller chains them (each call reads the previous one's outputs in place),
commits the outputs only when both ``clean`` are 1, and otherwise runs the
sample step by step from the state it left untouched, which handles every
condition. A check that cannot be decided to the reference's bit (a Cholesky
pivot, a condition number, a force within rounding of its threshold) is given
a margin: a sample near a threshold is never clean (the step-by-step path
decides it), so a clean sample's verdicts are the reference's.

Shapes and meanings: :data:`PREDICT`, :func:`update_interface`, :data:`LAW`.
"""
from __future__ import annotations

import casadi as cs

from .ekf_kernels import downdate_function
from .physics import NQ, NX

#: ``fast_update``'s settings vector (input ``settings``), in order
UPDATE_SETTINGS = ("leg_weak", "stuck_evidence", "drift_k", "drift_clip", "drift_h",
                   "drift_min_redundancy", "drift_enabled", "spd_states", "use_e_columns")
#: the checks a clean sample passes in ``fast_update`` (output ``checks``, 1 each)
UPDATE_CHECKS = ("screened", "not_stuck", "accepted", "no_drift_alarm", "parity_posed",
                 "finite", "covariance_pd", "not_weak")
#: ``fast_law``'s settings vector, in order
LAW_SETTINGS = ("force_min", "force_max", "force_margin", "leg_room_min", "leg_room_max",
                "workspace_min",
                "workspace_max", "max_tilt", "max_condition", "feedforward", "paper",
                "effectiveness_min", "effectiveness_max")
#: the checks a clean sample passes in ``fast_law``
LAW_CHECKS = ("in_workspace", "reference_valid", "well_conditioned", "forces_in_limits",
              "law_finite")
#: a Cholesky pivot of a clean sample exceeds this share of its diagonal entry
PIVOT_MARGIN = 1e-9
#: a clean sample's condition number is below (1 - this) times the limit
CONDITION_MARGIN = 1e-9
#: a clean sample's forces are inside their limits by this share of the range
#: (the caller's ``force_margin`` setting; 0 without limits)
FORCE_MARGIN = 1e-12


def _all(flags) -> cs.SX:
    """1 if every one of ``flags`` (SX scalars) is non-zero."""
    out = flags[0]
    for f in flags[1:]:
        out = cs.logic_and(out, f)
    return out


def _any(flags) -> cs.SX:
    out = flags[0]
    for f in flags[1:]:
        out = cs.logic_or(out, f)
    return out


def _finite(v) -> cs.SX:
    """1 if every entry of v is finite (|v| < inf is false for NaN and inf)."""
    return _all([cs.fabs(v[i]) < cs.inf for i in range(v.numel())])


def _cholesky_pivots_ok(P, n: int, margin: float) -> cs.SX:
    """1 if the Cholesky factorization of P[:n, :n] (by columns) has every
    pivot above ``margin`` times its diagonal entry: positive definite with
    room to spare for rounding (LAPACK's factorization, in another order,
    then succeeds too)."""
    low = [[None] * n for _ in range(n)]
    ok = []
    for j in range(n):
        d = P[j, j] - sum((low[j][k] * low[j][k] for k in range(j)), cs.SX(0))
        ok.append(d > margin * P[j, j])
        low[j][j] = cs.sqrt(cs.if_else(d > 0, d, 1))
        for i in range(j + 1, n):
            s = P[i, j] - sum((low[i][k] * low[j][k] for k in range(j)), cs.SX(0))
            low[i][j] = s / low[j][j]
    return _all(ok)


def _one_norm_condition(a, margin: float):
    """(cond_1(a), ok): ||a||_1 ||a^-1||_1 of a square SX by Gauss-Jordan
    elimination without pivoting, and whether every pivot exceeds ``margin``
    times the largest entry (else the value is not trusted)."""
    n = a.size1()
    m = [[a[i, j] for j in range(n)] + [cs.SX(1 if i == j else 0) for j in range(n)]
         for i in range(n)]
    scale = cs.mmax(cs.fabs(a))
    ok = []
    for c in range(n):
        piv = m[c][c]
        ok.append(cs.fabs(piv) > margin * scale)
        piv = cs.if_else(cs.fabs(piv) > 0, piv, 1)
        m[c] = [v / piv for v in m[c]]
        for r in range(n):
            if r != c:
                f = m[r][c]
                m[r] = [vr - f * vc for vr, vc in zip(m[r], m[c])]
    inv = cs.SX(n, n)
    for i in range(n):
        for j in range(n):
            inv[i, j] = m[i][n + j]

    def one_norm(mat):                  # the largest column sum of |entries|
        return cs.mmax(cs.sum1(cs.fabs(mat)))
    return one_norm(a) * one_norm(inv), _all(ok)


# ---- fast_predict --------------------------------------------------------------

def predict_interface(ne: int, ny: int, nd: int) -> tuple[tuple, tuple]:
    """(inputs, outputs) of ``fast_predict``: (name, shape, meaning) each."""
    return ((("x", (ne, 1), "the committed estimate (q, qd, d, e, b)"),
             ("a", (NQ, 1), "the acceleration the last forces give"),
             ("psi", (NQ + nd, NX), "the mean step Psi at the estimate's height, transposed "
                                    "(its rows by columns: the schedule's layout)")),
            (("x_pred", (ne, 1), "the predicted mean x- = A x + B a"),
             ("y_pred", (ny, 1), "the measurement model at x-"),
             ("H", (ny, ne), "its Jacobian (dense)")))


def fast_predict_function(name: str, measurement_rows: cs.Function, nd: int) -> cs.Function:
    """``fast_predict`` from ``measurement_rows(x) -> (y (ny,), H (ny, ne))``,
    the EKF's measurement model and its Jacobian (``ekf_step``'s); nd
    disturbance states after xi. A and B are the mean step's
    (runtime_py.reference.ekf.mean_prediction with Psi: the identity, Psi's
    blocks in rows :12), their exact zeros structural: ekf_step's dense
    products add those zero terms, which change no sum, so x- is the same.
    (A tuning without mean steps is not on the fast path.)"""
    ne, ny = measurement_rows.size1_in(0), measurement_rows.size1_out(0)
    ins, outs = predict_interface(ne, ny, nd)
    x, a, psi_t = (cs.SX.sym(n, *shape) for n, shape, _ in ins)
    psi = psi_t.T                                  # (12, 6 + nd)
    A = cs.SX(cs.DM.eye(ne))
    for r in range(NX):
        for c in range(NQ):
            A[r, NQ + c] = (1 if r == NQ + c else 0) + psi[r, c]
        for c in range(nd):
            A[r, NX + c] = psi[r, NQ + c]
    B = cs.SX(ne, NQ)
    B[:NX, :] = psi[:, NQ:]
    x_pred = cs.mtimes(A, x) + cs.mtimes(B, a)     # ekf_step's order: A x, then B a, added
    y_pred, H = measurement_rows(x_pred)
    return cs.Function(name, [x, a, psi_t], [x_pred, y_pred, H],
                       [n for n, _, _ in ins], [n for n, _, _ in outs], {"cse": True})


# ---- fast_update ---------------------------------------------------------------

def update_interface(ne: int, ny: int) -> tuple[tuple, tuple]:
    """(inputs, outputs) of ``fast_update``: (name, shape, meaning) each."""
    inputs = (
        ("x_pred", (ne, 1), "the predicted mean (fast_predict's)"),
        ("y_pred", (ny, 1), "the measurement model there"),
        ("H", (ny, ne), "its Jacobian"),
        ("P", (ne, ne), "the committed covariance (symmetric)"),
        ("Phi", (ne, ne), "the covariance transition at the estimate's height"),
        ("e_columns", (NQ, NX), "Phi's e columns per unit force at that height, transposed "
                                "(the schedule's layout)"),
        ("effort", (NQ, 1), "the forces per unit e over the sample (Phi's e columns are "
                            "e_columns times them)"),
        ("Q", (ne, ne), "the process noise at that height"),
        ("y", (ny, 1), "the sample's readings"),
        ("r", (ny, 1), "the channels' variances"),
        ("gate", (1, 1), "the innovation gate, standard deviations (0: none)"),
        ("bounds", (ny, 2), "the screening's plausible range per channel: min, max"),
        ("stuck", (ny, 5), "the stuck test: last reading, have_last, repeats, window, noise std"),
        ("cusum", (9, 2), "the drift test's sums g+, g- of the pose channels"),
        ("settings", (len(UPDATE_SETTINGS), 1), "limits and switches, UPDATE_SETTINGS"),
    )
    outputs = (
        ("clean", (1, 1), "1 if every check passed"),
        ("checks", (len(UPDATE_CHECKS), 1), "each check of UPDATE_CHECKS, 1 passed"),
        ("x_next", (ne, 1), "the estimate after the EKF cycle"),
        ("P_next", (ne, ne), "its covariance"),
        ("nis", (1, 1), "the update's normalized innovation squared"),
        ("stuck_next", (ny, 3), "the stuck test's last reading, have_last, repeats"),
        ("cusum_next", (9, 2), "the drift test's sums"),
    )
    return inputs, outputs


def _stuck_test(y, screened, stuck, evidence):
    """channel_health.ChannelHealth.update with no channel isolated: (the
    next last reading, have_last and repeats (ny, 3), whether a channel's
    readings were equal for its window); ``stuck`` (ny, 5) as fast_update's."""
    ny = y.numel()
    last, have, reps, windows, sig = (stuck[:, j] for j in range(5))
    seen = [cs.logic_and(screened[i], have[i] > 0) for i in range(ny)]
    fresh = _any([cs.logic_and(seen[i], cs.fabs(y[i] - last[i]) >= evidence * sig[i])
                  for i in range(ny)])
    stuck_next = cs.SX(ny, 3)
    flagged = []
    for i in range(ny):
        repeat = cs.logic_and(seen[i], y[i] == last[i])
        stuck_next[i, 0] = cs.if_else(screened[i], y[i], last[i])
        stuck_next[i, 1] = cs.logic_or(have[i] > 0, screened[i])
        tested = cs.logic_and(fresh, cs.logic_and(screened[i], windows[i] > 0))
        rep = cs.if_else(tested, cs.if_else(repeat, reps[i] + 1, 0), reps[i])
        stuck_next[i, 2] = rep
        flagged.append(cs.logic_and(tested, rep + 1 >= windows[i]))
    return stuck_next, _any(flagged)


def _drift_cusum(z, kept, cusum, s):
    """channel_health.DriftTest.update with no channel out for drift: (the
    next sums (9, 2), whether one passed its threshold) for the parity
    residuals z (NaN: none) of the kept channels; ``s`` the settings."""
    cusum_next = cs.SX(9, 2)
    alarm = []
    for i in range(9):
        active = cs.logic_and(kept[i] > 0.5, cs.fabs(z[i]) < cs.inf)
        zc = cs.fmin(cs.fmax(cs.if_else(active, z[i], 0), -s["drift_clip"]), s["drift_clip"])
        high = cs.if_else(active, cs.fmax(0, cusum[i, 0] + zc - s["drift_k"]), cusum[i, 0])
        low = cs.if_else(active, cs.fmax(0, cusum[i, 1] - zc - s["drift_k"]), cusum[i, 1])
        cusum_next[i, 0], cusum_next[i, 1] = high, low
        alarm.append(cs.logic_and(active, cs.fmax(high, low) > s["drift_h"]))
    return cusum_next, _any(alarm)


def fast_update_function(name: str, rows, gains: dict, drift_parity: cs.Function,
                         covariance_prediction, angle_channels, effectiveness: slice) -> cs.Function:
    """``fast_update`` from the EKF's pieces: ``rows`` the non-zero columns of
    each channel's Jacobian row, ``gains`` the gain kernel of each pattern
    (``ekf_step_sparse``'s), ``covariance_prediction(P, Phi, Q)``, the angle
    channels (their innovations wrapped), where e is in x."""
    ne, ny = gains[rows[0]].size1_in(0), len(rows)
    inputs, outputs = update_interface(ne, ny)
    ins = {n: cs.SX.sym(n, *shape) for n, shape, _ in inputs}
    s = {n: ins["settings"][i] for i, n in enumerate(UPDATE_SETTINGS)}
    y, x_pred, H = ins["y"], ins["x_pred"], ins["H"]
    lo, hi = ins["bounds"][:, 0], ins["bounds"][:, 1]
    checks = {}

    # the screening: in bounds is finite and plausible (NaN fails a bound)
    screened = [cs.logic_and(y[i] >= lo[i], y[i] <= hi[i]) for i in range(ny)]
    checks["screened"] = _all(screened)
    stuck_next, flagged = _stuck_test(y, screened, ins["stuck"], s["stuck_evidence"])
    checks["not_stuck"] = cs.logic_not(flagged)

    # the EKF cycle: ekf_step_sparse's (dropped channels as zeros, unused)
    use = [cs.if_else(v, 1, 0) for v in screened]
    y_in = cs.vertcat(*[cs.if_else(screened[i], y[i], 0) for i in range(ny)])
    nu0 = y_in - ins["y_pred"]
    a0, a1 = angle_channels[0], angle_channels[-1] + 1
    two_pi = 2 * cs.pi
    nu0 = cs.vertcat(nu0[:a0], nu0[a0:a1] - two_pi * cs.floor((nu0[a0:a1] + cs.pi) / two_pi),
                     nu0[a1:])
    downdate = downdate_function(ne)
    x_cur = x_pred
    # Phi's e columns at the forces (the runtime's product, entry by entry)
    phi = cs.SX(ins["Phi"])
    e_cols = ins["e_columns"].T
    for r in range(NX):
        for c in range(effectiveness.stop - effectiveness.start):
            phi[r, effectiveness.start + c] = cs.if_else(
                s["use_e_columns"] > 0, e_cols[r, c] * ins["effort"][c],
                ins["Phi"][r, effectiveness.start + c])
    P_cur = covariance_prediction(ins["P"], phi, ins["Q"])
    accepted, gated, nis_all = [], [], []
    for i in range(ny):
        x_cur, g, ai, gi, ni = gains[rows[i]](x_cur, P_cur, x_pred, H[i, list(rows[i])].T,
                                              nu0[i], ins["r"][i], use[i], ins["gate"])
        P_cur = downdate(P_cur, g)
        accepted.append(ai)
        gated.append(gi)
        nis_all.append(ni)
    x_next, P_next, nis = x_cur, P_cur, sum(nis_all[1:], nis_all[0])
    checks["accepted"] = _all(accepted)

    # the drift test at the prediction: the innovations, the pose columns of
    # the pose channels' Jacobian rows, the accepted ones kept
    kept = cs.vertcat(*accepted[:9])
    z, posed = drift_parity(nu0[:9], H[:9, :NQ], ins["r"][:9], kept, cs.DM.zeros(9),
                            s["drift_min_redundancy"])
    cusum_next, alarm = _drift_cusum(z, kept, ins["cusum"], s)
    enabled = s["drift_enabled"] > 0
    checks["no_drift_alarm"] = cs.logic_or(cs.logic_not(enabled), cs.logic_not(alarm))
    checks["parity_posed"] = cs.logic_or(cs.logic_not(enabled), posed > 0.5)
    cusum_next = cs.if_else(enabled, cusum_next, ins["cusum"])

    # the new estimate's health (its workspace: fast_law, which knows the legs)
    checks["finite"] = cs.logic_and(_finite(x_next), _finite(P_next))
    checks["covariance_pd"] = cs.if_else(s["spd_states"] > NX,
                                         _cholesky_pivots_ok(P_next, ne, PIVOT_MARGIN),
                                         _cholesky_pivots_ok(P_next, NX, PIVOT_MARGIN))
    e_hat = x_next[effectiveness]
    checks["not_weak"] = _all([e_hat[i] >= s["leg_weak"] for i in range(e_hat.numel())])

    verdicts = [checks[c] for c in UPDATE_CHECKS]
    outs = [_all(verdicts), cs.vertcat(*verdicts), x_next, cs.densify(P_next), nis, stuck_next,
            cusum_next]
    return cs.Function(name, [ins[n] for n, _, _ in inputs], outs,
                       [n for n, _, _ in inputs], [n for n, _, _ in outputs], {"cse": True})


# ---- fast_law ------------------------------------------------------------------

def law_interface(ne: int) -> tuple[tuple, tuple]:
    """(inputs, outputs) of ``fast_law``: (name, shape, meaning) each."""
    return ((("x", (ne, 1), "the new estimate (fast_update's x_next)"),
             ("ref", (NQ, 5), "the reference q_des, qd_des, qdd_des and the limits of its "
                              "rate and acceleration"),
             ("K", (NQ, NX), "the LQR gain"),
             ("settings", (len(LAW_SETTINGS), 1), "limits and switches, LAW_SETTINGS")),
            (("clean", (1, 1), "1 if every check passed"),
             ("checks", (len(LAW_CHECKS), 1), "each check of LAW_CHECKS, 1 passed"),
             ("forces", (NQ, 1), "the forces commanded, N"),
             ("accel", (NQ, 1), "the acceleration the next prediction uses")))


def fast_law_function(name: str, leg_lengths: cs.Function, leg_jacobian: cs.Function,
                      fl_lqr_control: cs.Function, ne: int, effectiveness: slice,
                      disturbance: slice) -> cs.Function:
    """``fast_law`` from the model's functions; where e and d are in x."""
    inputs, outputs = law_interface(ne)
    x, ref, K, settings = (cs.SX.sym(n, *shape) for n, shape, _ in inputs)
    s = {n: settings[i] for i, n in enumerate(LAW_SETTINGS)}
    checks = {}
    legs = leg_lengths(x[:NQ])
    checks["in_workspace"] = _all(
        [cs.logic_and(legs[i] >= s["workspace_min"], legs[i] <= s["workspace_max"])
         for i in range(NQ)] + [cs.fabs(x[i]) <= s["max_tilt"] for i in (3, 4)])
    q_des, qd_des, qdd_des, max_rate, max_accel = (ref[:, j] for j in range(5))
    legs_des = leg_lengths(q_des)
    checks["reference_valid"] = _all(
        [cs.fabs(q_des[i]) < cs.inf for i in range(NQ)]
        + [cs.fabs(qd_des[i]) <= max_rate[i] for i in range(NQ)]
        + [cs.fabs(qdd_des[i]) <= max_accel[i] for i in range(NQ)]
        + [cs.logic_and(legs_des[i] >= s["leg_room_min"], legs_des[i] <= s["leg_room_max"])
           for i in range(NQ)])
    cond, pivots_ok = _one_norm_condition(leg_jacobian(x[:NQ]).T, 1e-6)
    checks["well_conditioned"] = cs.logic_and(
        pivots_ok, cond <= s["max_condition"] * (1 - CONDITION_MARGIN))
    qdd_law = cs.if_else(s["feedforward"] > 0, qdd_des, cs.DM.zeros(NQ)) - x[disturbance]
    F, u, u_applied = fl_lqr_control(x[:NX], cs.vertcat(q_des, qd_des), qdd_law, K,
                                     cs.vertcat(s["force_min"], s["force_max"]))
    k = 1 + cs.fmin(cs.fmax(x[effectiveness], s["effectiveness_min"]), s["effectiveness_max"])
    forces = F / k
    accel = cs.if_else(s["paper"] > 0, u, u_applied)
    # inside the limits by force_margin: a command at a limit is the
    # reference's to decide (its saturation path)
    checks["forces_in_limits"] = _all(
        [cs.logic_and(forces[i] > s["force_min"] + s["force_margin"],
                      forces[i] < s["force_max"] - s["force_margin"]) for i in range(NQ)])
    checks["law_finite"] = cs.logic_and(_finite(forces), _finite(accel))
    verdicts = [checks[c] for c in LAW_CHECKS]
    return cs.Function(name, [x, ref, K, settings],
                       [_all(verdicts), cs.vertcat(*verdicts), forces, accel],
                       [n for n, _, _ in inputs], [n for n, _, _ in outputs], {"cse": True})
