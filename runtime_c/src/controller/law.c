/* The law of the controller: feedback linearization with LQR (u = qdd_ff -
 * K (xi_hat - xi_ref) - d_hat, tau = M u + h, F = J^-T tau over the legs'
 * effectiveness), the reference's screening, the leg-speed governor, and the
 * drive stage (forces to duties, the per-leg servo), on the estimate ekf.c
 * gives; api.c sequences a step. As runtime_py/controller.py. */
#include "internal.h"

/* The reference to track into work->ref: the given one if valid (and it becomes
 * the held pose), else the held pose (before any: the estimate's) at rest.
 * Returns 1 if the given reference was refused. */
static int choose_reference(stewart_controller *c, const double *x, const double *q_des,
                            const double *qd_des, const double *qdd_des)
{
    double *ref = sc_work_of(c)->ref, *s = sc_work_of(c)->legs;
    int ok = sl_all_finite(NQ, q_des) && sl_all_finite(NQ, qd_des) && sl_all_finite(NQ, qdd_des);
    for (int i = 0; ok && i < NQ; ++i)
        ok = fabs(qd_des[i]) <= STEWART_MAX_REFERENCE_RATE[i] &&
             fabs(qdd_des[i]) <= STEWART_MAX_REFERENCE_ACCELERATION[i];
    if (ok) {
        const double *in[1] = {q_des};
        double *out[1] = {s};
        ok = call_generated(c, stewart_leg_lengths, 1, in, 1, out) == 0 && sl_all_finite(NL, s);
        for (int i = 0; ok && i < NL; ++i)
            ok = s[i] >= STEWART_MIN_LEG_LENGTH + STEWART_LEG_LENGTH_MARGIN &&
                 s[i] <= STEWART_MAX_LEG_LENGTH - STEWART_LEG_LENGTH_MARGIN;
    }
    if (ok) {
        memcpy(ref, q_des, sizeof(double) * NQ);
        memcpy(ref + NQ, qd_des, sizeof(double) * NQ);
        memcpy(ref + 2 * NQ, qdd_des, sizeof(double) * NQ);
        memcpy(c->hold, q_des, sizeof c->hold);
        c->have_hold = 1;
        return 0;
    }
    memcpy(ref, c->have_hold ? c->hold : x, sizeof(double) * NQ);
    memset(ref + NQ, 0, sizeof(double) * 2 * NQ);
    return 1;
}

/* 1 + e_hat_i, e_hat_i clamped: what leg i is expected to deliver per unit
 * of its command (a wild estimate cannot command a division by 0 or a sign flip) */
static double effectiveness(const double *x, int leg)
{
    double e = x[EFF + leg];
    if (e < STEWART_LEG_EFFECTIVENESS_MIN) e = STEWART_LEG_EFFECTIVENESS_MIN;
    if (e > STEWART_LEG_EFFECTIVENESS_MAX) e = STEWART_LEG_EFFECTIVENESS_MAX;
    return 1.0 + e;
}

/* u = qdd_ff - K (xi_hat - xi_ref) - d_hat, F_des = J^-T tau saturated with
 * tau = M u + h (inverse dynamics), the forces commanded F_des / (1 + e_hat)
 * saturated, and the acceleration the next prediction uses, into work->forces and work->accel; J into work->jac and the leg lengths at x into work->legs_at_x (the
 * health check's), which *legs_known says were computed. */
static stewart_status control(stewart_controller *c, const tuning *tu, const double *x,
                              int *legs_known)
{
    sc_work *w = sc_work_of(c);
    const double *ref = w->ref;
    double *e = w->err, *u = w->u, *m = w->mass, *hb = w->bias_forces, *j = w->jac;
    double *jt = w->jac_t, *tau = w->tau, *f = w->forces, *a = w->accel, *jinv = w->jac_inv_t;
    int piv[NQ];
    *legs_known = 0;
    for (int i = 0; i < NX; ++i) e[i] = x[i] - ref[i];
    sl_gemv(NQ, NX, tu->lqr_gain, e, u);
    for (int i = 0; i < NQ; ++i)
        u[i] = ((c->feedforward ? ref[2 * NQ + i] : 0.0) - x[NX + i]) - u[i];

    const double *in[3] = {x, x + NQ, u};
    double *out[3] = {tau, j, w->legs_at_x};
    if (call_generated(c, stewart_control_terms, 3, in, 3, out)) return STEWART_ERR_NUMERIC;
    *legs_known = 1;
    sl_transpose(NL, NQ, j, jt);
    const double jt_norm = sl_norm1(NQ, NQ, jt);   /* before the LU overwrites J^T */
    if (sl_lu(NQ, jt, piv)) return STEWART_ERR_ILL_CONDITIONED;
    sl_lu_inverse(NQ, jt, piv, jinv);              /* J^-T */
    const double cond = jt_norm * sl_norm1(NQ, NQ, jinv);
    if (!(cond <= STEWART_MAX_JACOBIAN_CONDITION)) return STEWART_ERR_ILL_CONDITIONED;
    sl_gemv(NQ, NQ, jinv, tau, f);
    int saturated = 0;
    for (int i = 0; i < NL; ++i) {
        if (f[i] < STEWART_MIN_FORCE) { f[i] = STEWART_MIN_FORCE; saturated = 1; }
        else if (f[i] > STEWART_MAX_FORCE) { f[i] = STEWART_MAX_FORCE; saturated = 1; }
    }
    /* the legs' effectiveness: leg i delivers (1 + e_i) F_cmd_i, so F_cmd =
     * F_des / (1 + e_hat) (e_hat clamped) delivers F_des as expected; where
     * F_cmd saturates, the expected force (1 + e_hat) F_cmd gives the
     * acceleration (fexp, the spent work->tmp) */
    double *fexp = w->tmp;
    memcpy(fexp, f, sizeof(double) * NL);
    for (int i = 0; i < NL; ++i) {
        /* with a drive stage e scales the duty's effect: the duty compensates */
        const double k = c->drive != STEWART_DRIVE_STAGE_NONE ? 1.0 : effectiveness(x, i);
        double fc = f[i] / k;
        if (fc < STEWART_MIN_FORCE || fc > STEWART_MAX_FORCE) {
            fc = fc < STEWART_MIN_FORCE ? STEWART_MIN_FORCE : STEWART_MAX_FORCE;
            fexp[i] = k * fc;
            saturated = 1;
        }
        f[i] = fc;
    }
    if (tu->predict_with_u || !saturated) {
        /* the paper predicts with u; unsaturated forces give exactly u, too */
        memcpy(a, u, sizeof(double) * NQ);
    } else {                                        /* M a = J^T F - h */
        const double *in_d[2] = {x, x + NQ};
        double *out_d[3] = {m, hb, jt};             /* J again, into the spent J^T */
        if (call_generated(c, stewart_dynamics_terms, 2, in_d, 3, out_d)) return STEWART_ERR_NUMERIC;
        for (int i = 0; i < NQ; ++i) {
            double s = 0.0;
            for (int l = 0; l < NL; ++l) s += j[l + NL * i] * fexp[l];
            a[i] = s - hb[i];
        }
        if (sl_cholesky(NQ, m)) return STEWART_ERR_NUMERIC;
        sl_cholesky_solve(NQ, m, 1, a);
    }
    if (!sl_all_finite(NL, f) || !sl_all_finite(NQ, a)) return STEWART_ERR_NUMERIC;
    return STEWART_OK;
}

/* The governed stage's reference (stewart_drive_stage): the screened reference
 * in work->ref becomes the one the law tracks, and the governor's pose after this
 * step goes to work->gov (committed with the estimate). The governor starts at
 * the estimate's pose. Returns 0, or -1 if a generated function failed or the
 * legs' travel came out non-finite. */
static int govern(stewart_controller *c, const double *x)
{
    sc_work *w = sc_work_of(c);
    double *ref = w->ref, *gov = w->gov, *e = w->gov_err, *j = w->jac;
    const double reach = STEWART_GOVERNOR_LEG_SPEED * STEWART_SAMPLE_TIME;   /* m per sample */
    memcpy(gov, c->governor_started ? c->governor : x, sizeof(double) * NQ);
    for (int i = 0; i < NQ; ++i) e[i] = ref[i] - gov[i];
    const double *in[1] = {gov};
    double *out[1] = {j};                           /* J at the governor's pose */
    if (call_generated(c, stewart_leg_jacobian, 1, in, 1, out)) return -1;
    double ds = 0.0;                                /* max over the legs of |J e| */
    for (int l = 0; l < NL; ++l) {
        double s = 0.0;
        for (int i = 0; i < NQ; ++i) s += j[l + NL * i] * e[i];
        if (!(fabs(s) <= ds)) ds = fabs(s);         /* NaN included */
    }
    if (!isfinite(ds)) return -1;
    if (ds <= reach) {                              /* reachable: the reference itself */
        memcpy(gov, ref, sizeof(double) * NQ);
        return 0;
    }
    const double frac = reach / ds;
    for (int i = 0; i < NQ; ++i) {
        gov[i] += frac * e[i];
        ref[i] = gov[i];
        ref[NQ + i] = frac * e[i] / STEWART_SAMPLE_TIME;
        ref[2 * NQ + i] = 0.0;
    }
    return 0;
}

/* The motor forces (N) of a driven leg at the duty applied, the model's
 * feed-forward duty ff (duty_for_force's, which delivers the law's force),
 * the expected gain 1 + e_hat and the leg speed s_dot (m/s), with
 * modelgen/drive.py's motor X dz(v, V_0) / (R + r_b), v = gain d V_s - X s_dot
 * the expected motor voltage (dz smoothed over eps): *effort, d/de of it,
 * X V_s d dz'(v) / (R + r_b), the force per unit e (0 inside the bridge's
 * dead band); *extra, the force the duty adds beyond the feed-forward one's
 * (the servo's share, and what the clip took), X (dz(v) - dz(v_ff)) /
 * (R + r_b). As runtime_py/controller.py `duty_forces`. */
static void duty_forces(double duty, double ff, double gain, double s_dot, double *effort,
                        double *extra)
{
    const double x = STEWART_DRIVE_FORCE_CONSTANT, v0 = STEWART_DRIVE_BRIDGE_DROP;
    const double eps2 = STEWART_DRIVE_BRIDGE_SMOOTHING * STEWART_DRIVE_BRIDGE_SMOOTHING;
    const double v = gain * duty * STEWART_DRIVE_SUPPLY_VOLTAGE - x * s_dot;
    const double hi = v + v0, lo = v - v0;
    const double rh = sqrt(hi * hi + eps2), rl = sqrt(lo * lo + eps2);
    const double slope = 1.0 - 0.5 * (hi / rh - lo / rl);
    *effort = x * STEWART_DRIVE_SUPPLY_VOLTAGE / STEWART_DRIVE_CIRCUIT_RESISTANCE * duty * slope;
    const double v_ff = ff * STEWART_DRIVE_SUPPLY_VOLTAGE - x * s_dot;
    const double hf = v_ff + v0, lf = v_ff - v0;
    const double dz = v - 0.5 * (rh - rl);
    const double dz_ff = v_ff - 0.5 * (sqrt(hf * hf + eps2) - sqrt(lf * lf + eps2));
    *extra = x / STEWART_DRIVE_CIRCUIT_RESISTANCE * (dz - dz_ff);
}

/* The duties of the law's forces work->forces into work->duty (stewart_drive_stage):
 * duty_for_force(F, s_dot, s_ddot) at the estimate x, s_dot = J qd_hat,
 * s_ddot = 0 (static) or J a + Jdot qd_hat, with J at the estimate (work->jac,
 * left by control) and a the acceleration the next prediction uses (work->accel).
 * The duties are divided by 1 + e_hat (the legs' effectiveness scales the
 * duty's effect); the acceleration of the motor force they add beyond the
 * law's (duty_forces' extra, mostly the servo's), times
 * STEWART_DRIVE_SERVO_PREDICTION_SHARE, is added to work->accel, the next
 * prediction's, and their force per unit e goes to work->effort.
 * Returns 0, or -1 if a generated function failed or a value came out
 * non-finite (a duty outside [-1, 1] included). */
static int drive_duties(stewart_controller *c, const double *x, const double *y,
                        const int *servo_use)
{
    sc_work *w = sc_work_of(c);
    const double *j = w->jac, *a = w->accel;
    double *sd = w->s_dot, *sdd = w->s_ddot, *jdq = w->jdot_qd, *duty = w->duty;
    double *effort = w->effort, *extra = jdq, *ff = sdd;   /* both spent by then */
    for (int l = 0; l < NL; ++l) {
        double s = 0.0;
        for (int i = 0; i < NQ; ++i) s += j[l + NL * i] * x[NQ + i];
        sd[l] = s;
    }
    if (c->drive == STEWART_DRIVE_STAGE_STATIC) {
        memset(sdd, 0, sizeof(double) * NL);
    } else {
        const double *in[2] = {x, x + NQ};
        double *out[1] = {jdq};
        if (call_generated(c, stewart_leg_accel_bias, 2, in, 1, out)) return -1;
        for (int l = 0; l < NL; ++l) {
            double s = 0.0;
            for (int i = 0; i < NQ; ++i) s += j[l + NL * i] * a[i];
            sdd[l] = s + jdq[l];
        }
    }
    if (!sl_all_finite(NL, sd) || !sl_all_finite(NL, sdd)) return -1;
    const double *in[3] = {w->forces, sd, sdd};
    double *out[1] = {duty};
    if (call_generated(c, stewart_duty_for_force, 3, in, 1, out)) return -1;
    memcpy(ff, duty, sizeof(double) * NL);
    if (c->drive == STEWART_DRIVE_STAGE_SERVO) {     /* the per-leg position loop */
        double *s_gov = w->legs;
        const double *in_l[1] = {w->gov};
        double *out_l[1] = {s_gov};
        if (call_generated(c, stewart_leg_lengths, 1, in_l, 1, out_l)) return -1;
        for (int l = 0; l < NL; ++l) {
            const double err = servo_use[l] ? s_gov[l] - y[l] : 0.0;
            duty[l] = duty[l] + STEWART_LEG_SERVO_GAIN * err;
        }
    }
    /* the legs' effectiveness scales the duty's effect: the duty that
     * delivers it is the model's divided by 1 + e_hat (e_hat clamped) */
    for (int l = 0; l < NL; ++l) {
        const double gain = effectiveness(x, l);
        /* a feed-forward duty at its clip (the model asks more than full
         * duty) stays saturated: dividing the clipped 1 would not */
        double v = fabs(ff[l]) >= 1.0 ? duty[l] : duty[l] / gain;
        if (v < -1.0) v = -1.0;
        if (v > 1.0) v = 1.0;
        duty[l] = v;
        duty_forces(v, ff[l], gain, sd[l], effort + l, extra + l);
    }
    {   /* a += G(z) (share extra), G interpolated as Phi is (schedule_point) */
        const tuning *tu = &sc_tunings[c->mode];
        int i;
        double wz;
        schedule_point(tu, x[2], &i, &wz);
        const double *ga = STEWART_DRIVEN_ACCELERATION_SCHEDULE + (size_t)NQ * NL * i;
        const double *gb = wz == 0.0 ? ga : ga + NQ * NL;
        double *acc = w->accel;
        for (int r = 0; r < NQ; ++r) {
            double s = 0.0;
            for (int l = 0; l < NL; ++l) {
                const int k = r + NQ * l;
                s += (ga[k] + wz * (gb[k] - ga[k])) * (STEWART_DRIVE_SERVO_PREDICTION_SHARE * extra[l]);
            }
            acc[r] += s;
        }
    }
    for (int l = 0; l < NL; ++l)
        if (!(duty[l] >= -1.0 && duty[l] <= 1.0)) return -1;
    return 0;
}

/* The law at the estimate x: the reference (screened, then governed), the
 * forces and, with `duties`, the duties. Returns the law's status (0,
 * STEWART_ERR_ILL_CONDITIONED or STEWART_ERR_NUMERIC); *legs_known: the leg
 * lengths at x are in work->legs_at_x. */
stewart_status sc_apply_law(stewart_controller *c, const tuning *tu, const double *x,
                            const double *y, const double *q_des, const double *qd_des,
                            const double *qdd_des, const int *servo_use, const double *duties,
                            sample *sm, int *legs_known)
{
    *legs_known = 0;
    if (choose_reference(c, x, q_des, qd_des, qdd_des))
        sm->happened |= HAPPENED(STEWART_WARN_REFERENCE_REFUSED);
    const int governed = c->drive == STEWART_DRIVE_STAGE_GOVERNED ||
                         c->drive == STEWART_DRIVE_STAGE_SERVO;
    stewart_status st = (governed && govern(c, x)) ? STEWART_ERR_NUMERIC
                                                   : control(c, tu, x, legs_known);
    if (st == STEWART_OK && duties && drive_duties(c, x, y, servo_use)) st = STEWART_ERR_NUMERIC;
    return st;
}
