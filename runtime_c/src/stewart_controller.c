/* EKF (Algorithm 1 of the paper, Joseph-form update, Cholesky solve) and
 * feedback-linearizing LQR on the generated model functions. The same
 * algorithm as runtime_py/sim.py; see stewart_controller.h for the API. */
#include <stewart/stewart_controller.h>

#include <math.h>
#include <string.h>

#include "stewart.h"           /* generated model functions: private to the library */
#include "stewart_linalg.h"

#define NQ STEWART_NQ
#define NX STEWART_NX
#define NY STEWART_NY
#define NL STEWART_NLEG
#define NN (NX * NX)
#define MAGIC 0x53545731u          /* "STW1" */

/* compile-time checks (C99 has no static_assert) */
typedef char check_dims_[(NX == 2 * NQ && NY == NX && NL == NQ) ? 1 : -1];
/* The public struct is sized by the generated STEWART_CTRL_WORK_* macros; each
 * generated function called here must fit them (a function added here must be
 * added to modelgen.codegen.CONTROLLER_FUNCTIONS too, or this fails). */
#define FITS_(f) (f##_SZ_ARG <= STEWART_CTRL_WORK_ARG && f##_SZ_RES <= STEWART_CTRL_WORK_RES && \
                  f##_SZ_IW <= STEWART_CTRL_WORK_IW && f##_SZ_W <= STEWART_CTRL_WORK_W)
typedef char check_work_sizes_[(FITS_(stewart_fk_newton) && FITS_(stewart_measurement) &&
                                FITS_(stewart_measurement_jacobian) &&
                                FITS_(stewart_dynamics_terms) && FITS_(stewart_leg_lengths))
                               ? 1 : -1];
typedef char check_casadi_types_[(sizeof(casadi_int) == sizeof(int) &&
                                  sizeof(casadi_real) == sizeof(double)) ? 1 : -1];
typedef char check_sha256_[(sizeof STEWART_PARAMS_SHA256 == 65) ? 1 : -1];

/* One mode's constant tables, all from the generated stewart_params.h. */
typedef struct tuning {
    const double *lqr_gain;      /* K (6 x 12) */
    const double *mean_a;        /* A (12 x 12): xi- = A xi + B a */
    const double *mean_b;        /* B (12 x 6) */
    const double *phi;           /* Phi (12 x 12): P- = Phi P Phi^T + Q */
    const double *q;             /* Q (12 x 12) */
    const double *r;             /* R (12 x 12) */
    const double *p0;            /* P0 (12 x 12) */
    int predict_with_u;          /* 1: a = u (paper), 0: a = acceleration of the saturated F */
} tuning;

/* R diagonal (both shipped tunings): K R is a column scaling */
static int tu_r_diagonal(const tuning *tu)
{
    for (int j = 0; j < NY; ++j)
        for (int i = 0; i < NY; ++i)
            if (i != j && tu->r[i + NY * j] != 0.0) return 0;
    return 1;
}

static const tuning TUNINGS[2] = {
    {STEWART_LQR_GAIN, STEWART_EKF_A, STEWART_EKF_B, STEWART_EKF_PHI, STEWART_EKF_PROCESS_NOISE,
     STEWART_EKF_MEASUREMENT_NOISE, STEWART_EKF_INITIAL_COVARIANCE, 0},
    {STEWART_LQR_PAPER_GAIN, STEWART_EKF_PAPER_A, STEWART_EKF_PAPER_B, STEWART_EKF_PAPER_A,
     STEWART_EKF_PAPER_PROCESS_NOISE, STEWART_EKF_PAPER_MEASUREMENT_NOISE,
     STEWART_EKF_PAPER_INITIAL_COVARIANCE, 1},
};

/* Layout of ctrl->work: 12 x 12 blocks, then vectors. */
enum {
    W_PP = 0,          /* predicted covariance P- */
    W_T = 1 * NN,      /* product temporary, then T = (I - K H) P- */
    W_H = 2 * NN,      /* measurement Jacobian H */
    W_PHT = 3 * NN,    /* P- H^T */
    W_HP = 4 * NN,     /* H P-, its transpose */
    W_S = 5 * NN,      /* S = H P- H^T + R, then its Cholesky factor */
    W_K = 6 * NN,      /* gain K */
    W_KR = 7 * NN,     /* K R - T H^T */
    W_PN = 8 * NN,     /* updated covariance */
    W_P2 = 9 * NN,     /* T H^T */
    W_VEC = 10 * NN,   /* vectors below */
    W_XP = W_VEC,              /* predicted state (12) */
    W_XN = W_XP + NX,          /* updated state (12) */
    W_YP = W_XN + NX,          /* predicted measurement (12) */
    W_M = W_YP + NY,           /* mass matrix (36) */
    W_HB = W_M + NQ * NQ,      /* bias forces (6) */
    W_J = W_HB + NQ,           /* leg Jacobian (36) */
    W_JT = W_J + NQ * NQ,      /* J^T, LU factors (36) */
    W_JINV = W_JT + NQ * NQ,   /* J^-T (36) */
    W_TAU = W_JINV + NQ * NQ,  /* generalized force (6) */
    W_F = W_TAU + NQ,          /* forces (6) */
    W_U = W_F + NL,            /* virtual input u (6) */
    W_A = W_U + NQ,            /* acceleration (6) */
    W_E = W_A + NQ,            /* state error (12) */
    W_S6 = W_E + NX,           /* leg lengths (6) */
    W_MISC = W_S6 + NL,        /* fk outputs (4) */
    W_END = W_MISC + 8
};
typedef char check_work_size_[(W_END <= STEWART_CTRL_WORK_DOUBLES) ? 1 : -1];

static int call_generated(stewart_controller *c,
                          int (*f)(const casadi_real **, casadi_real **, casadi_int *,
                                   casadi_real *, int),
                          int n_in, const double *const *in, int n_out, double *const *out)
{
    for (int i = 0; i < n_in; ++i) c->work_arg[i] = in[i];
    for (int i = 0; i < n_out; ++i) c->work_res[i] = out[i];
    return f(c->work_arg, c->work_res, c->work_iw, c->work_w, 0);
}

static void write_fallback(const stewart_controller *c, double *forces)
{
    if (!forces) return;
    const double *src = (c && c->magic == MAGIC && c->have_forces) ? c->forces
                                                                   : STEWART_HOME_HOLDING_FORCES;
    memcpy(forces, src, sizeof(double) * NL);
}

int32_t stewart_controller_api_version(int32_t *version)
{
    if (!version) return STEWART_ERR_NULL_POINTER;
    *version = STEWART_CONTROLLER_API_VERSION;
    return STEWART_OK;
}

int32_t stewart_controller_params_sha256(char *out, int32_t size)
{
    if (!out) return STEWART_ERR_NULL_POINTER;
    if (size < (int32_t)sizeof STEWART_PARAMS_SHA256) return STEWART_ERR_MEMORY;
    memcpy(out, STEWART_PARAMS_SHA256, sizeof STEWART_PARAMS_SHA256);
    return STEWART_OK;
}

int32_t stewart_controller_size(int32_t *bytes, int32_t *doubles)
{
    if (!bytes && !doubles) return STEWART_ERR_NULL_POINTER;
    if (bytes) *bytes = (int32_t)sizeof(stewart_controller);
    if (doubles)
        *doubles = (int32_t)((sizeof(stewart_controller) + sizeof(double) - 1) / sizeof(double));
    return STEWART_OK;
}

int32_t stewart_controller_init(void *memory, int32_t size, int32_t mode)
{
    if (!memory) return STEWART_ERR_NULL_POINTER;
    if (size < (int32_t)sizeof(stewart_controller) || ((uintptr_t)memory % sizeof(double)) != 0)
        return STEWART_ERR_MEMORY;
    if (mode != STEWART_MODE_DEFAULT && mode != STEWART_MODE_PAPER) return STEWART_ERR_BAD_MODE;
    stewart_controller *c = (stewart_controller *)memory;
    memset(c, 0, sizeof *c);
    c->mode = mode;
    c->feedforward = (mode == STEWART_MODE_DEFAULT);
    c->r_diagonal = tu_r_diagonal(&TUNINGS[mode]);
    c->magic = MAGIC;
    return STEWART_OK;
}

static int32_t check_ctrl(const stewart_controller *c)
{
    if (!c) return STEWART_ERR_NULL_POINTER;
    if (c->magic != MAGIC || (c->mode != STEWART_MODE_DEFAULT && c->mode != STEWART_MODE_PAPER))
        return STEWART_ERR_NOT_INITIALIZED;
    return STEWART_OK;
}

int32_t stewart_controller_reset(stewart_controller *c)
{
    const int32_t st = check_ctrl(c);
    if (st) return st;
    c->started = 0;
    c->have_forces = 0;
    memset(c->xi_hat, 0, sizeof c->xi_hat);
    memset(c->P, 0, sizeof c->P);
    memset(c->accel, 0, sizeof c->accel);
    return STEWART_OK;
}

int32_t stewart_controller_set_feedforward(stewart_controller *c, int32_t enabled)
{
    const int32_t st = check_ctrl(c);
    if (st) return st;
    c->feedforward = enabled ? 1 : 0;
    return STEWART_OK;
}

static void commit_estimate(stewart_controller *c, const double *xi_hat, const double *P)
{
    memcpy(c->xi_hat, xi_hat, sizeof c->xi_hat);
    memcpy(c->P, P, sizeof c->P);
    c->started = 1;
}

int32_t stewart_controller_set_estimate(stewart_controller *c, const double xi_hat[12],
                                        const double P[144])
{
    const int32_t st = check_ctrl(c);
    if (st) return st;
    if (!xi_hat || !P) return STEWART_ERR_NULL_POINTER;
    if (!sl_all_finite(NX, xi_hat) || !sl_all_finite(NN, P)) return STEWART_ERR_NUMERIC;
    for (int j = 0; j < NX; ++j) {
        if (P[j + NX * j] < 0.0) return STEWART_ERR_ESTIMATOR;
        for (int i = j + 1; i < NX; ++i)
            if (P[i + NX * j] != P[j + NX * i]) return STEWART_ERR_ESTIMATOR;
    }
    commit_estimate(c, xi_hat, P);
    return STEWART_OK;
}

enum { OUT_ESTIMATE, OUT_COVARIANCE, OUT_FORCES };

static int32_t read_out(const stewart_controller *c, double *dst, int what)
{
    const int32_t st = check_ctrl(c);
    if (st) return st;
    if (!dst) return STEWART_ERR_NULL_POINTER;
    if (what == OUT_ESTIMATE) memcpy(dst, c->xi_hat, sizeof c->xi_hat);
    else if (what == OUT_COVARIANCE) memcpy(dst, c->P, sizeof c->P);
    else write_fallback(c, dst);
    return STEWART_OK;
}

int32_t stewart_controller_estimate(const stewart_controller *c, double xi_hat[12])
{
    return read_out(c, xi_hat, OUT_ESTIMATE);
}

int32_t stewart_controller_covariance(const stewart_controller *c, double P[144])
{
    return read_out(c, P, OUT_COVARIANCE);
}

int32_t stewart_controller_forces(const stewart_controller *c, double forces[6])
{
    return read_out(c, forces, OUT_FORCES);
}

static int32_t check_measurement(const double *y)
{
    if (!sl_all_finite(NY, y)) return STEWART_ERR_MEASUREMENT_NONFINITE;
    for (int i = 0; i < NL; ++i)
        if (y[i] < STEWART_MIN_LEG_LENGTH - STEWART_LEG_LENGTH_MARGIN ||
            y[i] > STEWART_MAX_LEG_LENGTH + STEWART_LEG_LENGTH_MARGIN)
            return STEWART_ERR_MEASUREMENT_RANGE;
    if (fabs(y[6]) > STEWART_MAX_TILT_ANGLE || fabs(y[7]) > STEWART_MAX_TILT_ANGLE ||
        fabs(y[8]) > STEWART_MAX_YAW_ANGLE)
        return STEWART_ERR_MEASUREMENT_RANGE;
    for (int i = 9; i < NY; ++i)
        if (fabs(y[i]) > STEWART_MAX_BODY_RATE) return STEWART_ERR_MEASUREMENT_RANGE;
    return STEWART_OK;
}

static int32_t check_reference(stewart_controller *c, const double *q_des, const double *qd_des,
                               const double *qdd_des)
{
    if (!sl_all_finite(NQ, q_des) || !sl_all_finite(NQ, qd_des) || !sl_all_finite(NQ, qdd_des))
        return STEWART_ERR_REFERENCE;
    double *s = c->work + W_S6;
    const double *in[1] = {q_des};
    double *out[1] = {s};
    if (call_generated(c, stewart_leg_lengths, 1, in, 1, out) || !sl_all_finite(NL, s))
        return STEWART_ERR_REFERENCE;
    for (int i = 0; i < NL; ++i)
        if (s[i] < STEWART_MIN_LEG_LENGTH || s[i] > STEWART_MAX_LEG_LENGTH)
            return STEWART_ERR_REFERENCE;
    return STEWART_OK;
}

/* Algorithm 1, initialization: forward kinematics of the leg lengths, at rest,
 * into W_XN (the covariance is the mode's P0). */
static int32_t start_from_measurement(stewart_controller *c, const double *y)
{
    double *q = c->work + W_XN, *misc = c->work + W_MISC;
    const double *in[2] = {y, STEWART_HOME_POSE};
    double *out[4] = {q, misc, misc + 1, misc + 2};
    if (call_generated(c, stewart_fk_newton, 2, in, 4, out) || misc[0] != 1.0 ||
        !sl_all_finite(NQ, q))
        return STEWART_ERR_FORWARD_KINEMATICS;
    memset(q + NQ, 0, sizeof(double) * NQ);
    return STEWART_OK;
}

/* xi- = A xi_hat + B a,  P- = Phi P Phi^T + Q, into W_XP and W_PP. */
static void predict(stewart_controller *c, const tuning *tu)
{
    double *w = c->work;
    double *xp = w + W_XP, *t = w + W_T, *pp = w + W_PP;
    sl_gemv(NX, NX, tu->mean_a, c->xi_hat, xp);
    sl_gemv(NX, NQ, tu->mean_b, c->accel, w + W_E);
    for (int i = 0; i < NX; ++i) xp[i] += w[W_E + i];
    sl_gemm(NX, NX, NX, tu->phi, c->P, t);
    sl_gemm_nt_sym(NX, NX, t, tu->phi, pp);
    for (int i = 0; i < NN; ++i) pp[i] += tu->q[i];
}

/* Measurement update of the prediction, Joseph form, into W_XN and W_PN. */
static int32_t update(stewart_controller *c, const tuning *tu, const double *y)
{
    double *w = c->work;
    double *xp = w + W_XP, *pp = w + W_PP, *h = w + W_H, *pht = w + W_PHT, *hp = w + W_HP;
    double *s = w + W_S, *k = w + W_K, *kr = w + W_KR, *pn = w + W_PN;
    double *xn = w + W_XN, *yp = w + W_YP, *t = w + W_T, *p2 = w + W_P2;
    const double *in[1] = {xp};
    double *out_y[1] = {yp}, *out_h[1] = {h};
    if (call_generated(c, stewart_measurement, 1, in, 1, out_y) ||
        call_generated(c, stewart_measurement_jacobian, 1, in, 1, out_h))
        return STEWART_ERR_NUMERIC;
    sl_gemm_nt(NX, NY, NX, pp, h, pht);            /* P- H^T (12 x 12) */
    sl_transpose(NX, NY, pht, hp);                 /* H P- */
    sl_gemm_nt_sym(NY, NX, hp, h, s);              /* H P- H^T */
    for (int i = 0; i < NY * NY; ++i) s[i] += tu->r[i];
    if (sl_cholesky(NY, s)) return STEWART_ERR_ESTIMATOR;
    memcpy(k, pht, sizeof(double) * NX * NY);
    sl_cholesky_solve_right(NY, s, NX, k);         /* K = P- H^T S^-1 */
    for (int i = 0; i < NY; ++i) yp[i] = y[i] - yp[i];     /* innovation */
    sl_gemv(NX, NY, k, yp, xn);
    for (int i = 0; i < NX; ++i) xn[i] += xp[i];
    /* Joseph form (I - K H) P- (I - K H)^T + K R K^T, valid for any gain K,
     * associated as T = (I - K H) P- = P- - K (H P-), then
     * T (I - K H)^T + K R K^T = T + (K R - T H^T) K^T. */
    sl_gemm(NX, NX, NY, k, hp, t);                 /* K (H P-) */
    for (int i = 0; i < NN; ++i) t[i] = pp[i] - t[i];
    sl_gemm_nt(NX, NY, NX, t, h, p2);              /* T H^T */
    if (c->r_diagonal) {
        for (int j = 0; j < NY; ++j) {
            const double rj = tu->r[j + NY * j];
            for (int i = 0; i < NX; ++i) kr[i + NX * j] = k[i + NX * j] * rj - p2[i + NX * j];
        }
    } else {
        sl_gemm(NX, NY, NY, k, tu->r, kr);
        for (int i = 0; i < NX * NY; ++i) kr[i] -= p2[i];
    }
    sl_gemm_nt(NX, NX, NY, kr, k, pn);
    for (int i = 0; i < NN; ++i) pn[i] += t[i];
    sl_symmetrize(NX, pn);
    return STEWART_OK;
}

/* u = qdd_ff - K (xi_hat - xi_des), F = J^-T (M u + h) saturated, and the
 * acceleration the next prediction uses, into W_F and W_A. */
static int32_t control(stewart_controller *c, const tuning *tu, const double *xi_hat,
                       const double *q_des, const double *qd_des, const double *qdd_des)
{
    double *w = c->work;
    double *e = w + W_E, *u = w + W_U, *m = w + W_M, *hb = w + W_HB, *j = w + W_J;
    double *jt = w + W_JT, *tau = w + W_TAU, *f = w + W_F, *a = w + W_A, *jinv = w + W_JINV;
    int piv[NQ];
    for (int i = 0; i < NQ; ++i) {
        e[i] = xi_hat[i] - q_des[i];
        e[NQ + i] = xi_hat[NQ + i] - qd_des[i];
    }
    sl_gemv(NQ, NX, tu->lqr_gain, e, u);
    for (int i = 0; i < NQ; ++i) u[i] = (c->feedforward ? qdd_des[i] : 0.0) - u[i];

    const double *in[2] = {xi_hat, xi_hat + NQ};
    double *out[3] = {m, hb, j};
    if (call_generated(c, stewart_dynamics_terms, 2, in, 3, out)) return STEWART_ERR_NUMERIC;
    sl_gemv(NQ, NQ, m, u, tau);
    for (int i = 0; i < NQ; ++i) tau[i] += hb[i];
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
    if (tu->predict_with_u || !saturated) {
        /* the paper predicts with u; unsaturated forces give exactly u, too */
        memcpy(a, u, sizeof(double) * NQ);
    } else {                                        /* M a = J^T F - h */
        for (int i = 0; i < NQ; ++i) {
            double s = 0.0;
            for (int l = 0; l < NL; ++l) s += j[l + NL * i] * f[l];
            a[i] = s - hb[i];
        }
        if (sl_cholesky(NQ, m)) return STEWART_ERR_NUMERIC;
        sl_cholesky_solve(NQ, m, 1, a);
    }
    if (!sl_all_finite(NL, f) || !sl_all_finite(NQ, a)) return STEWART_ERR_NUMERIC;
    return STEWART_OK;
}

int32_t stewart_controller_step(stewart_controller *c, const double y[12], const double q_des[6],
                                const double qd_des[6], const double qdd_des[6],
                                double forces[6])
{
    int32_t st = check_ctrl(c);
    if (st) {
        write_fallback(NULL, forces);
        return st;
    }
    if (!forces) return STEWART_ERR_NULL_POINTER;
    if (!y || !q_des || !qd_des || !qdd_des) {
        write_fallback(c, forces);
        return STEWART_ERR_NULL_POINTER;
    }
    const tuning *tu = &TUNINGS[c->mode];
    const int32_t meas_status = check_measurement(y);
    const double *xi_new, *P_new;            /* the estimate this sample produces */

    if (!c->started) {
        st = meas_status ? meas_status : start_from_measurement(c, y);
        if (st) {
            write_fallback(c, forces);
            return st;
        }
        xi_new = c->work + W_XN;
        P_new = tu->p0;
        memset(c->accel, 0, sizeof c->accel);
    } else {
        predict(c, tu);
        xi_new = c->work + W_XP;
        P_new = c->work + W_PP;
        if (!sl_all_finite(NX, xi_new) || !sl_all_finite(NN, P_new)) {
            write_fallback(c, forces);
            return STEWART_ERR_NUMERIC;
        }
        st = meas_status ? meas_status : update(c, tu, y);
        if (st == STEWART_ERR_NUMERIC) {
            write_fallback(c, forces);
            return st;
        }
        if (st) {            /* rejected measurement or failed update: keep the time update */
            commit_estimate(c, xi_new, P_new);
            write_fallback(c, forces);
            return st;
        }
        xi_new = c->work + W_XN;
        P_new = c->work + W_PN;
        if (!sl_all_finite(NX, xi_new) || !sl_all_finite(NN, P_new)) {
            write_fallback(c, forces);
            return STEWART_ERR_NUMERIC;
        }
    }

    st = check_reference(c, q_des, qd_des, qdd_des);
    if (st == STEWART_OK) st = control(c, tu, xi_new, q_des, qd_des, qdd_des);
    if (st != STEWART_ERR_NUMERIC) commit_estimate(c, xi_new, P_new);
    if (st) {
        write_fallback(c, forces);
        return st;
    }
    memcpy(c->forces, c->work + W_F, sizeof c->forces);
    memcpy(c->accel, c->work + W_A, sizeof c->accel);
    c->have_forces = 1;
    c->steps++;
    memcpy(forces, c->forces, sizeof c->forces);
    return STEWART_OK;
}

const char *stewart_status_message(int32_t status)
{
    switch (status) {
    case STEWART_OK: return "ok";
    case STEWART_ERR_NULL_POINTER: return "a pointer argument is NULL";
    case STEWART_ERR_NOT_INITIALIZED: return "controller memory not initialized by stewart_controller_init";
    case STEWART_ERR_MEMORY: return "memory too small, or controller memory not aligned for double";
    case STEWART_ERR_BAD_MODE: return "unknown controller mode";
    case STEWART_ERR_MEASUREMENT_NONFINITE: return "measurement is NaN or infinite: rejected";
    case STEWART_ERR_MEASUREMENT_RANGE: return "measurement outside its plausibility limits: rejected";
    case STEWART_ERR_REFERENCE: return "reference non-finite or outside the leg-length limits";
    case STEWART_ERR_FORWARD_KINEMATICS: return "forward kinematics of the leg lengths did not converge";
    case STEWART_ERR_ILL_CONDITIONED: return "leg Jacobian at the estimate is singular or ill-conditioned";
    case STEWART_ERR_ESTIMATOR: return "innovation covariance not positive definite: update skipped";
    case STEWART_ERR_NUMERIC: return "a computed value was not finite: state left unchanged";
    default: return "unknown status code";
    }
}
