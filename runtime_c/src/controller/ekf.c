/* The controller's estimator: the fault-tolerant EKF (Algorithm 1 of the
 * paper, one channel at a time, innovation gating, re-initialization) with
 * the disturbance, leg-effectiveness and gyro-bias estimates, the channels'
 * stuck and drift tests, and delayed fusion, on the generated model
 * functions (api.c sequences a step, law.c acts on the estimate). The same
 * algorithm as runtime_py/controller.py.
 *
 * Where the time goes, and the structure each part uses (docs/design/controller.md):
 * the prediction P- = Phi P Phi^T + Q works on Phi = [[F, G], [0, I]] (d is a
 * random walk; the generator checks it) and on the Cholesky factor of P that
 * the last health check left, and writes the lower triangle only; the mean's
 * A and B are multiples of the identity in 6 x 6 blocks; the update takes one
 * channel at a time on the Jacobian's structural non-zeros (50 of 144) and
 * downdates the lower triangle, P - g g^T (the legs' and angles' downdates of
 * the columns no later channel of theirs reads deferred and applied together:
 * the same bits); the covariance lives in two slots, the step computing into
 * the one not committed (the commit: a flip); the Cholesky factorization of the
 * health check doubles as the finiteness check of P; the kernels work on
 * pairs of doubles (linalg.h: sl_v2); one generated call
 * gives y and its Jacobian (each angle's sin and cos once), one the
 * linearization's tau = M u + h by inverse dynamics, J and the leg lengths
 * that the health check needs. */
#include "internal.h"

/* Whether p's lower triangle (the estimated states' block) is positive
 * definite; see sl_lower_is_pd (a success also proves it finite). Its
 * Cholesky factor goes to work->chol, which then no longer belongs to the
 * committed covariance (until the caller commits p: work->factored). */
int sc_covariance_pd(stewart_controller *c, const tuning *tu, const double *p)
{
    sc_work_of(c)->factored = 0.0;
    return tu->disturbance ? sl_lower_is_pd(NE, p, NE, sc_work_of(c)->chol)
                           : sl_lower_is_pd(NX, p, NE, sc_work_of(c)->chol);
}

/* The step's covariance p (step_cov: columns 0..5 whole, the rest lower)
 * committed: with d, its slot becomes the committed one as it is (the read-outs
 * mirror it); without d, its 12 x 12 block into the committed slot, both
 * triangles (the rest of that slot as it was). */
void sc_commit_covariance(stewart_controller *c, const tuning *tu, const double *p)
{
    if (tu->disturbance) sc_work_of(c)->cov_in_slot = sc_work_of(c)->cov_in_slot == 1.0 ? 0.0 : 1.0;
    else sl_sym_to_full(NX, NQ, p, NE, (double *)committed_cov(c), NE);
}

/* The pose of x is inside the workspace: legs s (at x) within their limits
 * and the margin, tilt within the plausibility limit. */
int sc_plausible_pose(const double *x, const double *s)
{
    if (!sl_all_finite(NL, s)) return 0;
    for (int i = 0; i < NL; ++i)
        if (s[i] < STEWART_MIN_LEG_LENGTH - STEWART_LEG_LENGTH_MARGIN ||
            s[i] > STEWART_MAX_LEG_LENGTH + STEWART_LEG_LENGTH_MARGIN)
            return 0;
    return fabs(x[3]) <= STEWART_MAX_TILT_ANGLE && fabs(x[4]) <= STEWART_MAX_TILT_ANGLE;
}

/* Which channels of y are usable (finite and plausible), and the status the
 * others give: NONFINITE if any is NaN or infinite, else RANGE if any is
 * implausible, else OK. */
static stewart_status screen_measurement(const double *y, int *usable)
{
    int nonfinite = 0, implausible = 0;
    for (int i = 0; i < NY; ++i) {
        int ok = isfinite(y[i]) != 0;
        if (!ok) nonfinite = 1;
        else {
            if (i < NL)
                ok = y[i] >= STEWART_MIN_LEG_LENGTH - STEWART_LEG_LENGTH_MARGIN &&
                     y[i] <= STEWART_MAX_LEG_LENGTH + STEWART_LEG_LENGTH_MARGIN;
            else if (i < 8) ok = fabs(y[i]) <= STEWART_MAX_TILT_ANGLE;
            else if (i == 8) ok = fabs(y[i]) <= STEWART_MAX_YAW_ANGLE;
            else ok = fabs(y[i]) <= STEWART_MAX_BODY_RATE;
            if (!ok) implausible = 1;
        }
        usable[i] = ok;
    }
    return nonfinite ? STEWART_WARN_MEASUREMENT_NONFINITE
                     : (implausible ? STEWART_WARN_MEASUREMENT_RANGE : STEWART_OK);
}

/* The stuck test of one sample (stewart_controller.h): in a new frame, each
 * usable channel's repeat run, its isolation and re-admission; then usable[i] = 0
 * for the isolated channels. Returns 1 if any channel is isolated. */
static int channel_tests(stewart_controller *c, const double *y, int *usable)
{
    int any = 0, fresh = 0;
    /* only a frame that shows noise counts: some usable channel moved by at
     * least STEWART_STUCK_EVIDENCE of its noise std (else the runs hold) */
    for (int i = 0; i < NY; ++i)
        fresh |= usable[i] && c->stuck_have[i] &&
                 fabs(y[i] - c->stuck_last[i]) >= STEWART_STUCK_EVIDENCE * c->stuck_sigma[i];
    for (int i = 0; i < NY; ++i) {
        const int32_t n = c->stuck_window[i];
        if (!usable[i]) {
            if (c->isolated[i] || c->drifting[i]) any = 1;
            continue;
        }
        const int repeat = c->stuck_have[i] && y[i] == c->stuck_last[i];
        c->stuck_last[i] = y[i];
        c->stuck_have[i] = 1;
        if (fresh && n > 0) {
            c->stuck_repeats[i] = repeat ? c->stuck_repeats[i] + 1 : 0;
            if (!c->isolated[i]) {
                if (c->stuck_repeats[i] + 1 >= n) {      /* n readings in a row equal */
                    c->isolated[i] = 1;
                    c->readmit_clean[i] = 0;
                    c->isolations[i]++;
                }
            } else {
                c->readmit_clean[i] = (2 * (c->stuck_repeats[i] + 1) < n) ? c->readmit_clean[i] + 1 : 0;
                if (c->readmit_clean[i] >= STEWART_READMIT_SAMPLES) {
                    c->isolated[i] = 0;
                    c->readmit_clean[i] = 0;
                }
            }
        }
        if (c->isolated[i] || c->drifting[i]) {     /* stuck, or drifting (drift_tests) */
            usable[i] = 0;
            any = 1;
        }
    }
    return any;
}

/* The drift test's parity residuals z (NP) of the pose channels (0..8:
 * legs, Euler angles; stewart_controller.h), from the prediction's
 * measurement yp and Jacobian hnz that ekf_cycle left: the innovation at the
 * prediction nu0 = y - yp (angles wrapped) less h_i dq, dq the weighted least-squares pose correction of the kept
 * (accepted) pose channels (Lambda = sum h_j^T h_j / r_j, h_j the pose
 * columns of row j), over sqrt(r_i - h_i Lambda^-1 h_i^T) (+ for a watched
 * channel, outside the fit); NaN for a channel neither kept nor watched, one
 * whose residual variance is at most
 * STEWART_DRIFT_MIN_REDUNDANCY r_i, or all if Lambda is not positive
 * definite. As runtime_py/channel_health.py parity_residuals. */
static void parity_residuals(const tuning *tu, const double *y, const double *yp,
                             const double *hnz, const int *kept, const int *watched, double *z)
{
    double h[NP][NQ], nu[NP], lam[NQ * NQ], dq[NQ];
    memset(lam, 0, sizeof lam);
    memset(dq, 0, sizeof dq);
    for (int i = 0; i < NP; ++i) {
        double v = y[i] - yp[i];
        if (i >= NL) {                               /* angles: wrapped to [-pi, pi) */
            const double two_pi = 6.283185307179586;
            v = v - two_pi * floor((v + 3.141592653589793) / two_pi);
        }
        nu[i] = v;
        z[i] = NAN;
        for (int a = 0; a < NQ; ++a) h[i][a] = 0.0;
        for (int k = STEWART_MEAS_JAC_ROW_START[i]; k < STEWART_MEAS_JAC_ROW_START[i + 1]; ++k)
            if (STEWART_MEAS_JAC_COL[k] < NQ) h[i][STEWART_MEAS_JAC_COL[k]] = hnz[k];
        if (!kept[i]) continue;
        const double ri = tu->r[i + NY * i];
        for (int b = 0; b < NQ; ++b) {
            for (int a = 0; a < NQ; ++a) lam[a + NQ * b] += h[i][a] * h[i][b] / ri;
            dq[b] += h[i][b] * (nu[i] / ri);
        }
    }
    if (sl_cholesky(NQ, lam)) return;
    sl_cholesky_solve(NQ, lam, 1, dq);
    for (int i = 0; i < NP; ++i) {
        if (!(kept[i] || watched[i])) continue;
        double w[NQ], lev = 0.0, hdq = 0.0;          /* w = L^-1 h_i^T: lev = h Lambda^-1 h^T */
        for (int a = 0; a < NQ; ++a) {
            double v = h[i][a];
            for (int k = 0; k < a; ++k) v -= lam[a + NQ * k] * w[k];
            w[a] = v / lam[a + NQ * a];
            lev += w[a] * w[a];
            hdq += h[i][a] * dq[a];
        }
        const double ri = tu->r[i + NY * i];
        const double var = kept[i] ? ri - lev : ri + lev;
        if (var > STEWART_DRIFT_MIN_REDUNDANCY * ri) z[i] = (nu[i] - hdq) / sqrt(var);
    }
}

/* One step of a two-sided CUSUM pair on z (clipped to +-STEWART_DRIFT_CLIP). */
static void cusum_step(double *high, double *low, double z)
{
    const double zc = z < -STEWART_DRIFT_CLIP ? -STEWART_DRIFT_CLIP
                    : (z > STEWART_DRIFT_CLIP ? STEWART_DRIFT_CLIP : z);
    const double h = *high + zc - STEWART_DRIFT_K, l = *low - zc - STEWART_DRIFT_K;
    *high = h > 0.0 ? h : 0.0;
    *low = l > 0.0 ? l : 0.0;
}

/* The drift test of one EKF cycle (stewart_controller.h): the parity sums
 * of each pose channel the update accepted (z), isolation of the largest
 * above STEWART_DRIFT_H (every parity sum restarts); a drift-isolated
 * channel's re-admission sums on its residual outside the fit (watched: its
 * reading screened) and re-admission. As runtime_py/channel_health.py
 * DriftTest.update. */
static void drift_tests(stewart_controller *c, const double *z, const int *accepted,
                        const int *watched)
{
    double worst = STEWART_DRIFT_H;
    int which = -1;
    for (int i = 0; i < NP; ++i) {
        if (c->drifting[i]) {
            if (!(watched[i] && isfinite(z[i]))) continue;
            cusum_step(&c->drift_readmit_high[i], &c->drift_readmit_low[i], z[i]);
            if (c->drift_readmit_high[i] > STEWART_DRIFT_H) c->drift_readmit_high[i] = STEWART_DRIFT_H;
            if (c->drift_readmit_low[i] > STEWART_DRIFT_H) c->drift_readmit_low[i] = STEWART_DRIFT_H;
            const double most = c->drift_readmit_high[i] > c->drift_readmit_low[i]
                              ? c->drift_readmit_high[i] : c->drift_readmit_low[i];
            c->drift_clean[i] = (2.0 * most <= STEWART_DRIFT_H) ? c->drift_clean[i] + 1 : 0;
            if (c->drift_clean[i] >= STEWART_READMIT_SAMPLES) {
                c->drifting[i] = 0;
                c->drift_clean[i] = 0;
                c->drift_readmit_high[i] = c->drift_readmit_low[i] = 0.0;
            }
            continue;
        }
        if (!(accepted[i] && isfinite(z[i]))) continue;   /* no residual: the sums hold */
        cusum_step(&c->drift_high[i], &c->drift_low[i], z[i]);
        const double g = c->drift_high[i] > c->drift_low[i] ? c->drift_high[i] : c->drift_low[i];
        if (g > worst) {
            worst = g;
            which = i;
        }
    }
    if (which < 0) return;
    for (int i = 0; i < NP; ++i) {                   /* one out for drift at a time */
        if (!c->drifting[i]) continue;
        c->drifting[i] = 0;
        c->drift_clean[i] = 0;
        c->drift_readmit_high[i] = c->drift_readmit_low[i] = 0.0;
    }
    c->drifting[which] = 1;
    c->drift_clean[which] = 0;
    c->drift_readmit_high[which] = c->drift_readmit_low[which] = 0.0;
    c->isolations[which]++;
    for (int i = 0; i < NP; ++i) c->drift_high[i] = c->drift_low[i] = 0.0;
}

/* Lambda (6 x 6, column-major, into lam) of the kept leg and Euler-angle
 * channels at the leg Jacobian jac (6 x 6, column-major): sum of h_i^T h_i /
 * r_i in channel order (runtime_py/channel_health.py pose_information). */
static void pose_information(const double *jac, const double *r, const int *kept, double *lam)
{
    memset(lam, 0, sizeof(double) * NQ * NQ);
    for (int i = 0; i < NL; ++i) {
        if (!kept[i]) continue;
        for (int b = 0; b < NQ; ++b)
            for (int a = 0; a < NQ; ++a)
                lam[a + NQ * b] += jac[i + NL * a] * jac[i + NL * b] / r[i + NY * i];
    }
    for (int k = 0; k < 3; ++k)
        if (kept[NL + k]) lam[(3 + k) * (NQ + 1)] += 1.0 / r[(NL + k) * (NY + 1)];
}

/* diag(Lambda^-1) into var by Cholesky (lam overwritten); -1 if Lambda is not
 * positive definite. */
static int pose_variances(double *lam, double *var)
{
    for (int j = 0; j < NQ; ++j) {
        double d = lam[j + NQ * j];
        for (int k = 0; k < j; ++k) d -= lam[j + NQ * k] * lam[j + NQ * k];
        if (!(d > 0.0)) return -1;
        const double l = sqrt(d);
        lam[j + NQ * j] = l;
        for (int i = j + 1; i < NQ; ++i) {
            double v = lam[i + NQ * j];
            for (int k = 0; k < j; ++k) v -= lam[i + NQ * k] * lam[j + NQ * k];
            lam[i + NQ * j] = v / l;
        }
    }
    /* Lambda^-1 = L^-T L^-1: var_j = sum over i of (L^-1)_ij^2, column j of L^-1 by forward substitution */
    for (int j = 0; j < NQ; ++j) {
        double col[NQ], sum = 0.0;
        for (int i = 0; i < NQ; ++i) {
            double v = (i == j) ? 1.0 : 0.0;
            for (int k = j; k < i; ++k) v -= lam[i + NQ * k] * col[k];
            col[i] = i < j ? 0.0 : v / lam[i + NQ * i];
            if (i >= j) sum += col[i] * col[i];
        }
        var[j] = sum;
    }
    return 0;
}

/* Whether the kept channels fix the pose at the committed estimate (or the
 * home pose before the first): stewart_controller.h. */
static int pose_observable(stewart_controller *c, const int *kept)
{
    double *jac = sc_work_of(c)->jac, lam[NQ * NQ], full[NQ], part[NQ];
    const double *r = sc_tunings[c->mode].r;
    const double *in[1] = {c->started ? c->x : STEWART_HOME_POSE};
    double *out[1] = {jac};
    static const int all[NY] = {1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1};
    if (call_generated(c, stewart_leg_jacobian, 1, in, 1, out)) return 0;
    pose_information(jac, r, all, lam);
    if (pose_variances(lam, full)) return 0;
    pose_information(jac, r, kept, lam);
    if (pose_variances(lam, part)) return 0;
    for (int j = 0; j < NQ; ++j)
        if (!(part[j] <= STEWART_OBSERVABLE_STD_GROWTH * STEWART_OBSERVABLE_STD_GROWTH * full[j]))
            return 0;
    return 1;
}

/* Algorithm 1, initialization: forward kinematics of the leg lengths, at rest,
 * d = 0, into x; the covariance P0 into p. Returns 0, or -1 if it failed. */
static int fk_start(stewart_controller *c, const tuning *tu, const double *y, double *x,
                    double *p)
{
    double *misc = sc_work_of(c)->fk_out, *q = sc_work_of(c)->tmp;
    const double *in[2] = {y, STEWART_HOME_POSE};
    double *out[4] = {q, misc, misc + 1, misc + 2};
    if (call_generated(c, stewart_fk_newton, 2, in, 4, out) || misc[0] != 1.0 ||
        !sl_all_finite(NQ, q))
        return -1;
    memset(x, 0, sizeof(double) * NE);
    memcpy(x, q, sizeof(double) * NQ);
    memcpy(p, tu->p0, sizeof(double) * NEE);
    memset(c->gyro_gated, 0, sizeof c->gyro_gated);
    c->weak_run = 0;
    c->weak_hold = 0;
    c->surprise_n = 0;
    c->nis_mean = (double)NY;
    return 0;
}

/* What the prediction needs of Phi and Q at the height z: [F G] (the top 12
 * rows of Phi, n columns) into work->fg, the lower triangles of Q_xx and Q_dd
 * into work->q_xx and work->q_walk; linear between the scheduled heights, clamped at the
 * ends (runtime_py/controller.py `scheduled`: the same a + w (b - a)).
 * [F G]'s e columns: the force inputs (interpolated alike; with a drive stage
 * the driven legs' per unit motor force, force_input_table) times the forces
 * per unit e of the sample, `forces` (runtime_py `force_columns`). */
/* The force inputs Phi's e columns are made of: per unit leg force (ideal
 * legs), or per unit motor force with a drive stage (e then scales the duty's
 * effect, and the rotor's inertia moves with the platform). */
static const double *force_input_table(const stewart_controller *c, const tuning *tu)
{
    return c->drive != STEWART_DRIVE_STAGE_NONE ? tu->driven_force_inputs : tu->force_inputs;
}

static void schedule(stewart_controller *c, const tuning *tu, double z, const double *forces)
{
    double *phi = sc_work_of(c)->fg, *qx = sc_work_of(c)->q_xx, *qd = sc_work_of(c)->q_walk;
    const int ne = n_estimated(tu);
    const int nphi = ne < EFF ? ne : EFF;   /* [F G]'s e columns below; the gyro bias's: 0, unread */
    int i;
    double w;
    schedule_point(tu, z, &i, &w);
    const double *pa = tu->phi_table + (size_t)NEE * i, *qa = tu->q_table + (size_t)NEE * i;
    if (w == 0.0) {
        for (int j = 0; j < nphi; ++j)
            for (int r = 0; r < NX; ++r) phi[r + NX * j] = pa[r + NE * j];
        for (int j = 0; j < NX; ++j)
            for (int r = j; r < NX; ++r) qx[r + NX * j] = qa[r + NE * j];
        for (int j = NX; j < ne; ++j)
            for (int r = j; r < NE; ++r) qd[(r - NX) + NR * (j - NX)] = qa[r + NE * j];
    } else {
        const double *pb = pa + NEE, *qb = qa + NEE;
        for (int j = 0; j < nphi; ++j)
            for (int r = 0; r < NX; ++r) {
                const int k = r + NE * j;
                phi[r + NX * j] = pa[k] + w * (pb[k] - pa[k]);
            }
        for (int j = 0; j < NX; ++j)
            for (int r = j; r < NX; ++r) {
                const int k = r + NE * j;
                qx[r + NX * j] = qa[k] + w * (qb[k] - qa[k]);
            }
        for (int j = NX; j < ne; ++j)
            for (int r = j; r < NE; ++r) {
                const int k = r + NE * j;
                qd[(r - NX) + NR * (j - NX)] = qa[k] + w * (qb[k] - qa[k]);
            }
    }
    if (ne > EFF) {                        /* [F G]'s e columns: G_e = Phi_d M^-1 J^T diag(F) */
        const double *ga = force_input_table(c, tu) + (size_t)NX * NL * i;
        const double *gb = w == 0.0 ? ga : ga + NX * NL;
        for (int l = 0; l < NEF; ++l)
            for (int r = 0; r < NX; ++r) {
                const int k = r + NX * l;
                phi[r + NX * (EFF + l)] = (ga[k] + w * (gb[k] - ga[k])) * forces[l];
            }
    }
    if (c->drive != STEWART_DRIVE_STAGE_NONE && tu->disturbance)
        for (int j = 0; j < NQ; ++j)       /* driven legs: the d block's own random walk */
            for (int r = j; r < NQ; ++r)
                qd[r + NR * j] = (r == j) ? STEWART_EKF_DRIVEN_DISTURBANCE_VARIANCE : 0.0;
}

/* The mean prediction xp of x under the acceleration a. With mean_steps
 * (the default filter): xp[:12] = x[:12] + Psi(x's height) (qd, a + d),
 * xp[12:] = d, Psi interpolated as Phi is (modelgen.control_design: the
 * exact step of the linearized motion). Else x- = A x + B a with A, B made of
 * blocks c I (the generated block scalars): row block I is sum_J c_IJ x_J +
 * c_I a, summed in the order of the dense product A x + B a (runtime_py's
 * ekf_step), whose other terms are zeros. */
static void predict_mean(const tuning *tu, const double *x, const double *a, double *xp)
{
    if (tu->mean_steps) {
        int i;
        double w, f[NX];
        schedule_point(tu, x[2], &i, &w);
        const double *pa = tu->mean_steps + (size_t)NX * NX * i;
        const double *pb = w == 0.0 ? pa : pa + NX * NX;
        for (int j = 0; j < NQ; ++j) {
            f[j] = x[NQ + j];
            f[NQ + j] = a[j] + x[NX + j];
        }
        sl_v2 acc[NX / 2];
        SL_UNROLL_SCALAR
        for (int v = 0; v < NX / 2; ++v) acc[v] = sl_load2(x + 2 * v);
        const sl_v2 wv = sl_splat2(w);
        for (int j = 0; j < NX; ++j) {
            const sl_v2 fj = sl_splat2(f[j]);
            const double *ca = pa + NX * j, *cb = pb + NX * j;
            SL_UNROLL_SCALAR
            for (int v = 0; v < NX / 2; ++v) {
                const sl_v2 lo = sl_load2(ca + 2 * v);
                const sl_v2 psi = sl_madd2(lo, wv, sl_sub2(sl_load2(cb + 2 * v), lo));
                acc[v] = sl_madd2(acc[v], psi, fj);
            }
        }
        SL_UNROLL_SCALAR
        for (int v = 0; v < NX / 2; ++v) sl_store2(xp + 2 * v, acc[v]);
        for (int j = NX; j < NE; ++j) xp[j] = x[j];
        return;
    }
    for (int bi = 0; bi < 3; ++bi)
        for (int i = 0; i < NQ; ++i) {
            double v = 0.0;
            for (int bj = 0; bj < 3; ++bj) v += tu->mean_a[bi + 3 * bj] * x[NQ * bj + i];
            xp[NQ * bi + i] = v + tu->mean_b[bi] * a[i];
        }
    for (int j = 3 * NQ; j < NE; ++j) xp[j] = x[j];   /* the gyro bias */
}

/* x (at sample j) predicted to j + 1 into xp under the forces applied after
 * sample j: their acceleration a_j was computed at the law's estimate x_law
 * of sample j, so the step is the mean step of (x_law, a_j) plus
 * Phi (x - x_law), the change of the motion under the same forces (Phi at
 * x_law's height, interpolated as the covariance's; its e columns at the
 * forces commanded after sample j: another e_hat delivers another force);
 * exactly the mean step where x is x_law. As runtime_py/controller.py `_replay_step`. */
static void replay_step(const stewart_controller *c, const tuning *tu, const double *x,
                        uint32_t j, double *xp)
{
    const double *x_law = c->ring_law + NE * (j % NBUF), *a = c->ring_accel + NQ * (j % NBUF);
    int same = 1;
    for (int i = 0; i < NE; ++i) same &= x[i] == x_law[i];
    if (same) {
        predict_mean(tu, x, a, xp);
        return;
    }
    double dev[NE];
    for (int i = 0; i < NE; ++i) dev[i] = x[i] - x_law[i];
    predict_mean(tu, x_law, a, xp);
    int i;
    double w;
    schedule_point(tu, x_law[2], &i, &w);
    const double *pa = tu->phi_table + (size_t)NEE * i;
    const double *pb = w == 0.0 ? pa : pa + NEE;
    /* Phi = [[F G 0], [0 I]] (schedule's [F G]: the random walks' rows are
     * the identity; the table's e and gyro bias columns of xi's rows zero,
     * the e columns below) */
    for (int col = 0; col < NX + NQ; ++col) {
        const double d = dev[col];
        const double *ca = pa + NE * col, *cb = pb + NE * col;
        for (int r = 0; r < NX; ++r) xp[r] += (ca[r] + w * (cb[r] - ca[r])) * d;
    }
    if (n_estimated(tu) > EFF) {   /* the e columns: at the forces commanded after sample j */
        const double *f = c->ring_force + NL * (j % NBUF);
        const double *ga = force_input_table(c, tu) + (size_t)NX * NL * i;
        const double *gb = w == 0.0 ? ga : ga + NX * NL;
        for (int l = 0; l < NEF; ++l) {
            const double d = dev[EFF + l];
            for (int r = 0; r < NX; ++r) {
                const int k = r + NX * l;
                xp[r] += (ga[k] + w * (gb[k] - ga[k])) * f[l] * d;
            }
        }
    }
    for (int r = NX; r < NE; ++r) xp[r] += dev[r];
}

/* The current estimate at sample k into xn: x (at the horizon time h)
 * predicted through the buffered steps of samples h .. k - 1 (replay_step). */
static void predict_forward(const stewart_controller *c, const tuning *tu, const double *x,
                            uint32_t h, uint32_t k, double *xn)
{
    double tmp[NE];
    memcpy(xn, x, sizeof(double) * NE);
    for (uint32_t j = h; j != k; ++j) {
        replay_step(c, tu, xn, j, tmp);
        memcpy(xn, tmp, sizeof tmp);
    }
}

/* T = [F G] L into wp (12 x nd, nd: the states that move xi), two columns at
 * once: column j sums rows k >= j of L (see predict_covariance). */
SL_INLINE void predict_fg_l(int n, int nd, const double *restrict l, const double *restrict top,
                            double *restrict wp)
{
    enum { V = NX / 2 };                             /* pairs of rows of a 12-row column */
    for (int j = 0; j < nd; j += 2) {                /* T = [F G] L, two columns at once */
        sl_v2 a0[V], a1[V];
        const sl_v2 d0 = sl_splat2(l[j + n * j]);    /* k = j: L[j, j + 1] = 0 */
        SL_UNROLL_SCALAR
        for (int v = 0; v < V; ++v) {
            a0[v] = sl_madd2(sl_splat2(0.0), sl_load2(top + NX * j + 2 * v), d0);
            a1[v] = sl_splat2(0.0);
        }
        for (int k = j + 1; k < nd; ++k) {
            const sl_v2 b0 = sl_splat2(l[k + n * j]), b1 = sl_splat2(l[k + n * (j + 1)]);
            const double *tk = top + NX * k;
            SL_UNROLL_SCALAR
            for (int v = 0; v < V; ++v) {
                const sl_v2 t = sl_load2(tk + 2 * v);
                a0[v] = sl_madd2(a0[v], t, b0);
                a1[v] = sl_madd2(a1[v], t, b1);
            }
        }
        SL_UNROLL_SCALAR
        for (int v = 0; v < V; ++v) {
            sl_store2(wp + NX * j + 2 * v, a0[v]);
            sl_store2(wp + NX * (j + 1) + 2 * v, a1[v]);
        }
    }
}

/* P-_xx = T T^T + Q_x into pn's lower triangle, mirrored into the whole
 * columns 0..5 (see predict_covariance). */
SL_INLINE void predict_xx(int nd, const double *restrict wp, const double *restrict qx,
                          double *restrict pn)
{
    enum { V = NX / 2 };
    SL_UNROLL
    for (int j = 0; j < NX; j += 2) {                /* P-_xx: columns j, j + 1 from row j on */
        sl_v2 a0[V], a1[V];
        SL_UNROLL_SCALAR
        for (int v = j / 2; v < V; ++v) a0[v] = a1[v] = sl_splat2(0.0);
        for (int k = 0; k < nd; ++k) {
            const double *tk = wp + NX * k;
            const sl_v2 b0 = sl_splat2(tk[j]), b1 = sl_splat2(tk[j + 1]);
            SL_UNROLL_SCALAR
            for (int v = j / 2; v < V; ++v) {
                const sl_v2 t = sl_load2(tk + 2 * v);
                a0[v] = sl_madd2(a0[v], t, b0);
                a1[v] = sl_madd2(a1[v], t, b1);
            }
        }
        /* + Q_x, stored from row j; row j of column j + 1 (above its
         * diagonal) is then overwritten by the mirror or never read */
        SL_UNROLL_SCALAR
        for (int v = j / 2; v < V; ++v) {
            sl_store2(pn + NE * j + 2 * v, sl_add2(a0[v], sl_load2(qx + NX * j + 2 * v)));
            sl_store2(pn + NE * (j + 1) + 2 * v, sl_add2(a1[v], sl_load2(qx + NX * (j + 1) + 2 * v)));
        }
        for (int b = 0; b < 2; ++b)                  /* the whole columns' upper part */
            for (int i = j + b + 1; i < NQ; ++i) pn[j + b + NE * i] = pn[i + NE * (j + b)];
    }
}

/* P-_dx = L_d T^T into pn's rows 12.. of columns 0..11: rows in pairs, an odd
 * last row alone (see predict_covariance). */
SL_INLINE void predict_dx(int n, int nd, const double *restrict l, const double *restrict wp,
                          double *restrict pn)
{
    enum { V = NX / 2 };
    for (int m = NX; m + 1 < n; m += 2) {            /* P-_dx: rows m, m + 1 */
        sl_v2 a0[V], a1[V];
        SL_UNROLL_SCALAR
        for (int v = 0; v < V; ++v) a0[v] = a1[v] = sl_splat2(0.0);
        for (int k = 0; k <= m && k < nd; ++k) {
            const sl_v2 b0 = sl_splat2(l[m + n * k]), b1 = sl_splat2(l[m + 1 + n * k]);
            const double *tk = wp + NX * k;
            SL_UNROLL_SCALAR
            for (int v = 0; v < V; ++v) {
                const sl_v2 t = sl_load2(tk + 2 * v);
                a0[v] = sl_madd2(a0[v], t, b0);
                a1[v] = sl_madd2(a1[v], t, b1);
            }
        }
        const sl_v2 d1 = sl_splat2(l[m + 1 + n * (m + 1)]);   /* k = m + 1: L[m, m + 1] = 0 */
        double r0[NX], r1[NX];
        SL_UNROLL_SCALAR
        for (int v = 0; v < V; ++v) {
            sl_store2(r0 + 2 * v, a0[v]);
            sl_store2(r1 + 2 * v, m + 1 < nd ? sl_madd2(a1[v], sl_load2(wp + NX * (m + 1) + 2 * v), d1)
                                             : a1[v]);
        }
        for (int i = 0; i < NX; ++i) {
            pn[m + NE * i] = r0[i];
            pn[m + 1 + NE * i] = r1[i];
        }
    }
    if ((n - NX) & 1) {                              /* P-_dx: an odd last row alone */
        const int m = n - 1, kn = m < nd ? m + 1 : nd;
        sl_v2 a0[V];
        SL_UNROLL_SCALAR
        for (int v = 0; v < V; ++v) a0[v] = sl_splat2(0.0);
        for (int k = 0; k < kn; ++k) {
            const sl_v2 b0 = sl_splat2(l[m + n * k]);
            SL_UNROLL_SCALAR
            for (int v = 0; v < V; ++v) a0[v] = sl_madd2(a0[v], sl_load2(wp + NX * k + 2 * v), b0);
        }
        double r0[NX];
        SL_UNROLL_SCALAR
        for (int v = 0; v < V; ++v) sl_store2(r0 + 2 * v, a0[v]);
        for (int i = 0; i < NX; ++i) pn[m + NE * i] = r0[i];
    }
}

/* P- = Phi P Phi^T + Q into pn (n = 18, or 12 without d: its columns 0..5
 * whole, the others' lower part; sl_sym_downdate), for Phi = [[F, G], [0, I]]
 * and Q = [[Q_x, 0], [0, Q_d]] (the generator checks both), from the
 * Cholesky factor L of P (l: lower, n x n, leading dimension n; the health
 * check's, P = L L^T): T = [F G] L (into wp, 12 x n; column j sums rows
 * k >= j of L), P-_xx = T T^T + Q_x (the lower triangle, mirrored into the
 * whole columns), P-_dx = L_d T^T (L_d: the rows of d; row m sums k <= m),
 * P-_dd = P_dd + Q_d. 4,572 multiply-adds for 18 states, 5,292 from P
 * itself (modelgen.model.covariance_prediction, which the Python runtime
 * runs: the two agree to rounding) and 11,664 for the dense product.
 * p: the committed covariance (full), for P_dd. */
SL_INLINE void predict_covariance(int n, const double *restrict p, const double *restrict l,
                                  const double *restrict top, const double *restrict qx,
                                  const double *restrict qd, double *restrict wp,
                                  double *restrict pn)
{
    enum { V = NX / 2 };                             /* pairs of rows of a 12-row column */
    /* the states that move xi: (xi, d, e); [F G]'s columns of the gyro bias
     * are 0 (the generator checks it), and so are T's: skipped */
    const int nd = n < NMOVE ? n : NMOVE;
    predict_fg_l(n, nd, l, top, wp);
    predict_xx(nd, wp, qx, pn);
    predict_dx(n, nd, l, wp, pn);
    for (int m = NX; m < n; ++m)                     /* P-_dd */
        for (int k = NX; k <= m; ++k) pn[m + NE * k] = p[m + NE * k] + qd[(m - NX) + NR * (k - NX)];
}

/* The update, one usable channel i at a time, of x (which holds the
 * prediction xp on entry) and p (n estimated states; the pose's columns 0..5
 * whole, as every leg channel reads them, the others' lower part: 186 entries
 * downdated per channel for 18 states, not 237 with columns 0..11 whole):
 * innovation nu = nu0_i - h_i (x - xp) (linearized at the prediction), gated
 * against s = h_i P h_i^T + r_i; then x + k nu and P - k s k^T with
 * k = P h_i^T / s, the Joseph form for this gain, exactly symmetric as g g^T
 * with g = P h_i^T / sqrt(s) (modelgen.model.channel_update_function on why it
 * stays positive definite). h_i: the Jacobian's non-zeros of row i (none in
 * a d column; the gyro rows' in the bias's). Sets accepted[i], gated[i] and
 * the NIS, the sum of nu^2 / s over the accepted channels.
 * A channel that reads the whole columns only (the legs and the angles)
 * downdates those at once and leaves the rest of its downdate pending; the
 * pending ones are applied together (sl_sym_downdate_rest: the same
 * differences in the same order, so the same bits) before a channel that
 * reads another column (a body rate) and at the end. */
SL_INLINE void update_channels(int n, const tuning *tu, const int *usable, const double *xp,
                               const double *hnz, const double *nu0, double *x, double *p,
                               int *accepted, int *gated, double *nis)
{
    *nis = 0.0;
    double pending[NY * NE];                         /* the g of the downdates left pending */
    int n_pending = 0;
    SL_UNROLL
    for (int i = 0; i < NY; ++i) {
        accepted[i] = gated[i] = 0;
        if (!usable[i]) continue;
        const int k0 = STEWART_MEAS_JAC_ROW_START[i], k1 = STEWART_MEAS_JAC_ROW_START[i + 1];
        int whole_only = 1;                          /* reads the whole columns 0..5 only */
        for (int k = k0; k < k1; ++k) whole_only &= STEWART_MEAS_JAC_COL[k] < NQ;
        if (!whole_only && n_pending) {
            sl_sym_downdate_rest(n, NQ, p, NE, pending, NE, n_pending);
            n_pending = 0;
        }
        double hdx = 0.0;
        for (int k = k0; k < k1; ++k) {
            const int j = STEWART_MEAS_JAC_COL[k];
            hdx += hnz[k] * (x[j] - xp[j]);
        }
        const double nu = nu0[i] - hdx;
        sl_v2 phv[NE / 2];                           /* P h^T, summed as for whole columns */
        double pht = 0.0;                            /* its last entry for an odd n */
        SL_UNROLL_SCALAR
        for (int v = 0; v < n / 2; ++v) phv[v] = sl_splat2(0.0);
        for (int k = k0; k < k1; ++k) {
            const int cj = STEWART_MEAS_JAC_COL[k];
            if (cj >= n) continue;                   /* a gyro bias not estimated: 0 */
            const double hk = hnz[k], *pj = p + NE * cj;
            const sl_v2 hv = sl_splat2(hk);
            if (cj < NQ) {                           /* a whole column */
                SL_UNROLL_SCALAR
                for (int v = 0; v < n / 2; ++v) phv[v] = sl_madd2(phv[v], sl_load2(pj + 2 * v), hv);
                if (n & 1) pht += pj[n - 1] * hk;
            } else {                                 /* P_rc = P_cr above the diagonal */
                double col[NE];
                for (int r = 0; r < cj; ++r) col[r] = p[cj + NE * r];
                for (int r = cj; r < n; ++r) col[r] = pj[r];
                SL_UNROLL_SCALAR
                for (int v = 0; v < n / 2; ++v) phv[v] = sl_madd2(phv[v], sl_load2(col + 2 * v), hv);
                if (n & 1) pht += col[n - 1] * hk;
            }
        }
        double ph[NE], *g = pending + NE * n_pending;
        SL_UNROLL_SCALAR
        for (int v = 0; v < n / 2; ++v) sl_store2(ph + 2 * v, phv[v]);
        if (n & 1) ph[n - 1] = pht;
        double hph = 0.0;
        for (int k = k0; k < k1; ++k)
            if (STEWART_MEAS_JAC_COL[k] < n) hph += hnz[k] * ph[STEWART_MEAS_JAC_COL[k]];
        const double s = hph + tu->r[i + NY * i];
        if (!(s > 0.0)) continue;
        if (tu->gate > 0.0 && !(nu * nu <= tu->gate * tu->gate * s)) {
            gated[i] = 1;
            continue;
        }
        const double step = nu / s, inv_root_s = 1.0 / sqrt(s);
        SL_UNROLL_SCALAR
        for (int v = 0; v < n / 2; ++v) {
            sl_store2(x + 2 * v, sl_add2(sl_load2(x + 2 * v), sl_scale2(phv[v], step)));
            sl_store2(g + 2 * v, sl_scale2(phv[v], inv_root_s));
        }
        if (n & 1) {
            x[n - 1] += pht * step;
            g[n - 1] = pht * inv_root_s;
        }
        if (whole_only) {
            sl_sym_downdate_whole(n, NQ, p, NE, g);
            n_pending++;
        } else {
            sl_sym_downdate(n, NQ, p, NE, g);
        }
        accepted[i] = 1;
        *nis += nu * nu / s;
    }
    if (n_pending) sl_sym_downdate_rest(n, NQ, p, NE, pending, NE, n_pending);
}

/* A body-rate channel gated STEWART_REINIT_SAMPLES samples running has a
 * bias estimate its own readings can no longer correct (its variance too
 * small for the innovation to pass the gate: a lock-out): that axis's bias
 * restarts at 0 with its initial variance, uncorrelated, and is re-learnt.
 * p in sl_sym_downdate's layout (row b of the columns before b, column b's
 * lower part). As runtime_py/controller.py `_restart_gated_gyro_bias`. */
static void restart_gated_gyro_bias(stewart_controller *c, const tuning *tu, const int *gated,
                                    double *x, double *p)
{
    for (int a = 0; a < NB; ++a) {
        c->gyro_gated[a] = gated[NY - NB + a] ? c->gyro_gated[a] + 1 : 0;
        if (c->gyro_gated[a] < STEWART_REINIT_SAMPLES) continue;
        const int b = BIAS + a;
        x[b] = 0.0;
        for (int k = 0; k < b; ++k) p[b + NE * k] = 0.0;
        for (int r = b; r < NE; ++r) p[r + NE * b] = 0.0;
        p[b + NE * b] = tu->p0[b + NE * b];
        c->gyro_gated[a] = 0;
    }
}

/* A leg declared weak (e_hat below STEWART_LEG_WEAK_EFFECTIVENESS) in
 * STEWART_REINIT_SAMPLES EKF cycles running while no e_hat moved by more than
 * STEWART_LEG_EFFECTIVENESS_STILL from the run's first: e restarts at 0 with
 * its initial variance, uncorrelated (p's layout as restart_gated_gyro_bias's;
 * the header says why). As runtime_py/controller.py
 * `_restart_declared_effectiveness`. */
static void restart_declared_effectiveness(stewart_controller *c, const tuning *tu, double *x,
                                           double *p)
{
    int weak = 0, moved = 0;
    for (int l = 0; l < NEF; ++l) {
        weak |= x[EFF + l] < STEWART_LEG_WEAK_EFFECTIVENESS;
        moved |= fabs(x[EFF + l] - c->weak_start[l]) > STEWART_LEG_EFFECTIVENESS_STILL;
    }
    if (!weak) {
        c->weak_run = 0;
        return;
    }
    if (c->weak_run == 0 || moved) {               /* a new run starts here */
        c->weak_run = 0;
        memcpy(c->weak_start, x + EFF, sizeof c->weak_start);
    }
    c->weak_run++;
    if (c->weak_run < STEWART_REINIT_SAMPLES) return;
    for (int b = EFF; b < EFF + NEF; ++b) {
        x[b] = 0.0;
        for (int k = 0; k < b; ++k) p[b + NE * k] = 0.0;
        for (int r = b; r < NE; ++r) p[r + NE * b] = 0.0;
    }
    for (int b = EFF; b < EFF + NEF; ++b) p[b + NE * b] = tu->p0[b + NE * b];
    c->weak_run = 0;
    c->weak_hold = STEWART_REINIT_SAMPLES;         /* the declaration stands while e is re-learnt */
}

/* The NIS of the last STEWART_EFFECTIVENESS_SURPRISE_CYCLES EKF cycles above
 * STEWART_EFFECTIVENESS_SURPRISE_NIS times as many and above
 * STEWART_EFFECTIVENESS_SURPRISE_RATIO times its running mean: e's covariance restarts
 * at STEWART_EFFECTIVENESS_RELEARN_SHARE times its initial one, uncorrelated,
 * its mean kept (p's layout as restart_gated_gyro_bias's; the header says
 * why). As runtime_py/controller.py `_restart_surprised_effectiveness`. */
static void restart_surprised_effectiveness(stewart_controller *c, const tuning *tu, double nis,
                                            double *p)
{
    enum { N = STEWART_EFFECTIVENESS_SURPRISE_CYCLES };
    if (c->surprise_n == N) {                       /* the oldest leaves */
        memmove(c->surprise_nis, c->surprise_nis + 1, sizeof(double) * (N - 1));
        c->surprise_n--;
    }
    c->surprise_nis[c->surprise_n++] = nis;
    double total = 0.0;
    for (int k = 0; k < c->surprise_n; ++k) total += c->surprise_nis[k];
    double limit = STEWART_EFFECTIVENESS_SURPRISE_RATIO * c->nis_mean;
    if (!(limit > STEWART_EFFECTIVENESS_SURPRISE_NIS)) limit = STEWART_EFFECTIVENESS_SURPRISE_NIS;
    c->nis_mean += STEWART_EFFECTIVENESS_SURPRISE_MEAN_WEIGHT * (nis - c->nis_mean);
    if (!(c->surprise_n == N && total > limit * N)) return;
    for (int b = EFF; b < EFF + NEF; ++b) {
        for (int k = 0; k < b; ++k) p[b + NE * k] = 0.0;
        for (int r = b; r < NE; ++r) p[r + NE * b] = 0.0;
    }
    for (int b = EFF; b < EFF + NEF; ++b)
        p[b + NE * b] = STEWART_EFFECTIVENESS_RELEARN_SHARE * tu->p0[b + NE * b];
    c->surprise_n = 0;
}

/* One EKF cycle into x (which holds the previous estimate on entry) and p
 * (sl_sym_downdate's layout: columns 0..5 whole, the others' lower part; the
 * committed covariance (committed_cov) is the previous one): prediction, then the update. Sets accepted[i] and gated[i]; returns -1 if
 * a generated function failed. The kernels are instantiated for 27 and 12
 * estimated states: loops of known length. */
static int ekf_cycle(stewart_controller *c, const tuning *tu, const double *y, const int *usable,
                     uint32_t j, double *x, double *p, int *accepted, int *gated)
{
    sc_work *w = sc_work_of(c);
    double *xp = w->x_pred, *yp = w->y_pred, *hnz = w->h_nz, *nu0 = w->nu0;
    double nis = 0.0;                                /* the update's, for the surprise test */
    /* the factor of the committed covariance: the last health check's, committed with it; else
     * (after a re-initialization or set_estimate's P) factored here. A
     * committed P is positive definite, so this fails only on a broken one */
    const double *p_committed = committed_cov(c);
    if (!(w->factored == 1.0) && !sc_covariance_pd(c, tu, p_committed)) return -1;
    schedule(c, tu, x[2], c->ring_force + NL * (j % NBUF));
    replay_step(c, tu, x, j, xp);
    if (tu->disturbance)
        predict_covariance(NE, p_committed, w->chol, w->fg, w->q_xx, w->q_walk, w->fg_l, p);
    else
        predict_covariance(NX, p_committed, w->chol, w->fg, w->q_xx, w->q_walk, w->fg_l, p);
    const double *in[1] = {xp};
    double *out[2] = {yp, hnz};
    if (call_generated(c, stewart_measurement_and_jacobian, 1, in, 2, out)) return -1;
    memcpy(x, xp, sizeof(double) * NE);
    for (int i = 0; i < NY; ++i) {
        double v = usable[i] ? y[i] - yp[i] : -yp[i];   /* (dropped: never used) */
        if (i >= 6 && i <= 8) {                          /* angles: wrapped to [-pi, pi) */
            const double two_pi = 6.283185307179586;
            v = v - two_pi * floor((v + 3.141592653589793) / two_pi);
        }
        nu0[i] = v;
    }
    if (tu->disturbance)
        update_channels(NE, tu, usable, xp, hnz, nu0, x, p, accepted, gated, &nis);
    else
        update_channels(NX, tu, usable, xp, hnz, nu0, x, p, accepted, gated, &nis);
    if (tu->disturbance) {
        restart_gated_gyro_bias(c, tu, gated, x, p);
        restart_declared_effectiveness(c, tu, x, p);
        restart_surprised_effectiveness(c, tu, nis, p);
    }
    return 0;
}

/* Sample k's part of the ring buffer: the acceleration after sample k - 1
 * (the one the last step left), the estimate it came from and the forces
 * commanded over it, then this step's readings, each group at the
 * sample it was taken (k - its age). A group older than the horizon is
 * refused: its channels unusable this step, counted late. ring_use: 1 a
 * channel to fuse, 2 one screened but isolated, 0 neither. As
 * runtime_py/controller.py `_buffer`. */
static void buffer_sample(stewart_controller *c, uint32_t k, const double *y, int *usable,
                          const int *screened, unsigned *happened)
{
    memcpy(c->ring_accel + NQ * ((k - 1u) % NBUF), c->accel, sizeof c->accel);
    memcpy(c->ring_law + NE * ((k - 1u) % NBUF), c->x_now, sizeof c->x_now);
    /* the force per unit e of each leg over sample k - 1: the forces
     * commanded with ideal legs; with a drive stage the motor force per unit
     * e of the duties the last step gave (duty_effort; 0 after the fallback's
     * zero duties) */
    for (int l = 0; l < NL; ++l)
        c->ring_force[NL * ((k - 1u) % NBUF) + l] = c->drive != STEWART_DRIVE_STAGE_NONE
            ? c->drive_effort[l] : (c->have_forces ? c->forces[l] : STEWART_HOME_HOLDING_FORCES[l]);
    memset(c->drive_effort, 0, sizeof c->drive_effort);   /* unless this step gives duties */
    memset(c->ring_use + NY * (k % NBUF), 0, sizeof(int32_t) * NY);
    memset(c->ring_y + NY * (k % NBUF), 0, sizeof(double) * NY);
    for (int g = 0; g < 2; ++g) {
        const int i0 = g ? NL : 0, i1 = g ? NY : NL;
        if (c->ages[g] > HORIZON) {
            for (int i = i0; i < i1; ++i) {
                c->late[i]++;
                usable[i] = 0;
            }
            *happened |= HAPPENED(STEWART_WARN_MEASUREMENT_LATE);
            continue;
        }
        const uint32_t slot = (k - (uint32_t)c->ages[g]) % NBUF;
        for (int i = i0; i < i1; ++i) {
            c->ring_y[NY * slot + i] = y[i];
            /* 1: fused; 2: screened but isolated (the drift test watches it) */
            c->ring_use[NY * slot + i] = usable[i] ? 1 : (screened[i] ? 2 : 0);
        }
    }
}

/* A numeric failure at sample k: the estimate is left as it was, marked lost,
 * and stands for the horizon of this sample (as if the mean had stood still),
 * so that the lost estimate's prediction keeps the horizon's lag. */
void sc_lose(stewart_controller *c, uint32_t k)
{
    c->lost = 1;
    if ((uint32_t)(k - c->horizon_time) > (uint32_t)HORIZON) c->horizon_time = k - HORIZON;
}

/* The estimate is lost: re-initialized from forward kinematics of the legs
 * (into x and p) if all six are usable, else marked lost. Returns 1 if it
 * was re-initialized. */
int sc_reinit_or_lose(stewart_controller *c, const tuning *tu, const double *y,
                          int legs_usable, double *x, double *p, sample *sm)
{
    if (legs_usable && fk_start(c, tu, y, x, p) == 0) {
        sm->happened |= HAPPENED(STEWART_WARN_REINITIALIZED);
        sm->reinit = 1;
        sm->no_leg = sm->contradicted = 0;
        sm->horizon = sm->k;
        memset(c->accel, 0, sizeof c->accel);
        return 1;
    }
    sm->lost = 1;
    sm->happened |= HAPPENED(STEWART_WARN_ESTIMATE_LOST);
    return 0;
}

/* The start of sample k = c->sample (stewart_controller_step): its
 * bookkeeping sm, the readings screened (counted when rejected), the stuck
 * test (an isolated channel is left out like a dropped one, not counted as
 * rejected, and no re-initialization uses it), and the sample's part of the
 * ring buffer. */
void sc_begin_sample(stewart_controller *c, const double *y, sample *sm)
{
    int usable[NY], screened[NY];
    memset(sm, 0, sizeof *sm);
    sm->no_leg = c->no_leg_samples;
    sm->contradicted = c->contradicted;
    sm->lost = c->lost;
    sm->k = c->sample;
    sm->horizon = c->horizon_time;
    const stewart_status meas = screen_measurement(y, usable);
    if (meas) sm->happened |= HAPPENED(meas);
    for (int i = 0; i < NY; ++i) {
        if (!usable[i]) c->counters[NY + i]++;
        screened[i] = usable[i];
    }
    if (channel_tests(c, y, usable)) {
        sm->happened |= HAPPENED(STEWART_WARN_CHANNEL_ISOLATED);
        if (!pose_observable(c, usable)) sm->happened |= HAPPENED(STEWART_WARN_UNOBSERVABLE);
    }
    c->sample++;
    buffer_sample(c, sm->k, y, usable, screened, &sm->happened);
    sm->legs_usable = 1;
    for (int i = 0; i < NL; ++i) sm->legs_usable &= usable[i];
}

/* Not started, or lost: a start (or re-initialization) from forward
 * kinematics of this step's legs; lost without them, the mean predicted to
 * the horizon with the covariance held. Then x predicted forward into xn.
 * Returns -1 if the controller has not started and cannot. */
static int start_or_coast(stewart_controller *c, const tuning *tu, const double *y, double *x,
                          double *p, double *xn, sample *sm)
{
    if (sm->legs_usable && fk_start(c, tu, y, x, p) == 0) {
        if (c->started) {
            sm->happened |= HAPPENED(STEWART_WARN_REINITIALIZED);
            sm->reinit = 1;
        }
        sm->lost = 0;
        sm->no_leg = sm->contradicted = 0;
        sm->horizon = sm->k;
        memset(c->accel, 0, sizeof c->accel);
    } else if (!c->started) {
        if (sm->legs_usable) sm->happened |= HAPPENED(STEWART_ERR_FORWARD_KINEMATICS);
        return -1;
    } else {                                    /* lost: predict the mean only */
        while ((uint32_t)(sm->k - sm->horizon) > (uint32_t)HORIZON) {
            replay_step(c, tu, x, sm->horizon, xn);
            memcpy(x, xn, sizeof(double) * NE);
            sm->horizon++;
        }
        sm->hold_p = 1;                         /* the covariance is held */
        sm->happened |= HAPPENED(STEWART_WARN_ESTIMATE_LOST);
    }
    predict_forward(c, tu, x, sm->horizon, sm->k, xn);
    return 0;
}

/* The drift test (isolates from the next sample on), on the prediction's
 * measurement and Jacobian that ekf_cycle left. */
static void drift_check(stewart_controller *c, const tuning *tu, const double *yh,
                        const int *accepted, const int *screened_h)
{
    int watched[NP];
    double z[NP];                             /* the drift test's parity residuals */
    for (int i = 0; i < NP; ++i) watched[i] = screened_h[i] && c->drifting[i];
    parity_residuals(tu, yh, sc_work_of(c)->y_pred, sc_work_of(c)->h_nz, accepted, watched, z);
    drift_tests(c, z, accepted, watched);
}

/* An EKF cycle's counts: accepted and gated per channel, the legs the servo
 * may use, the samples without a leg and those with two or more legs gated. */
static void count_fused(stewart_controller *c, const int *accepted, const int *gated,
                        const int *use_h, sample *sm)
{
    int any_leg = 0, any_gated = 0, legs_gated = 0, legs_fusable = 1;
    for (int i = 0; i < NY; ++i) {
        c->counters[i] += accepted[i];
        c->counters[2 * NY + i] += gated[i];
        any_gated |= gated[i];
        if (i < NL) {
            any_leg |= accepted[i];
            legs_gated += gated[i];
            legs_fusable &= use_h[i];
        }
    }
    if (any_gated) sm->happened |= HAPPENED(STEWART_WARN_GATED);
    for (int l = 0; l < NL; ++l) sm->servo_use[l] = accepted[l];
    sm->no_leg = any_leg ? 0 : sm->no_leg + 1;
    sm->contradicted = (legs_fusable && legs_gated >= 2) ? sm->contradicted + 1 : 0;
}

/* Fuse the readings taken at horizon + 1 (the ring buffer's) into x and p,
 * the health check's factorization, the drift test; then x predicted forward
 * into xn, and a re-initialization where the legs went unheard, contradicted
 * or P lost positive definiteness. Returns -1 on a numeric failure. */
static int fuse_horizon(stewart_controller *c, const tuning *tu, const double *y, double *x,
                        double *p, double *xn, sample *sm)
{
    int accepted[NY], gated[NY], use_h[NY], screened_h[NY];
    double *yh = sc_work_of(c)->y_horizon;
    const uint32_t slot = (sm->horizon + 1u) % NBUF;
    memcpy(yh, c->ring_y + NY * slot, sizeof(double) * NY);
    for (int i = 0; i < NY; ++i) {
        use_h[i] = c->ring_use[NY * slot + i] == 1;
        screened_h[i] = c->ring_use[NY * slot + i] != 0;
    }
    /* P's factorization is the health check's; when it fails, a scan
     * tells a non-finite P (numeric failure) from one not positive definite */
    if (ekf_cycle(c, tu, yh, use_h, sm->horizon, x, p, accepted, gated) ||
        !sl_all_finite(NE, x) ||
        (!(sm->pd = sc_covariance_pd(c, tu, p)) && !sl_lower_all_finite(n_estimated(tu), p, NE))) {
        sc_lose(c, sm->k);                      /* the next good legs re-initialize */
        sm->happened |= HAPPENED(STEWART_ERR_NUMERIC);
        return -1;
    }
    if (tu->gate > 0.0) drift_check(c, tu, yh, accepted, screened_h);   /* the paper's mode: no test */
    sm->horizon++;
    count_fused(c, accepted, gated, use_h, sm);
    predict_forward(c, tu, x, sm->horizon, sm->k, xn);
    if (sm->no_leg >= STEWART_REINIT_SAMPLES ||
        sm->contradicted >= STEWART_REINIT_CONTRADICTED_SAMPLES || !sm->pd) {
        if (sc_reinit_or_lose(c, tu, y, sm->legs_usable, x, p, sm))
            memcpy(xn, x, sizeof(double) * NE);
    } else {
        sm->check_pose = 1;
    }
    return 0;
}

/* The estimator's part of a step (after sc_begin_sample): the estimate at
 * the horizon into work->x_step and the step covariance (step_cov), the
 * current estimate into work->x_now, work->y_horizon the readings fused (the
 * servo's legs: this step's unless the EKF fused). Returns -1 if the step
 * fails (sm->happened says why). */
int sc_estimate(stewart_controller *c, const tuning *tu, const double *y, sample *sm)
{
    sc_work *w = sc_work_of(c);
    double *x = w->x_step, *p = step_cov(c);      /* p: sl_sym_downdate's layout */
    double *xn = w->x_now;
    memcpy(x, c->x, sizeof c->x);
    memcpy(w->y_horizon, y, sizeof(double) * NY);   /* replaced when the EKF fuses */
    if (!c->started || sm->lost) return start_or_coast(c, tu, y, x, p, xn, sm);
    if ((uint32_t)(sm->k - sm->horizon) <= (uint32_t)HORIZON) {
        sm->hold_p = 1;                             /* the horizon's buffer still filling */
        predict_forward(c, tu, x, sm->horizon, sm->k, xn);
        return 0;
    }
    return fuse_horizon(c, tu, y, x, p, xn, sm);
}
