/* Fault-tolerant EKF (Algorithm 1 of the paper, one channel at a time,
 * innovation gating, re-initialization) with a disturbance estimate,
 * feedback-linearizing LQR, and the drive stage (forces to duties, the
 * leg-speed reference governor), on the generated model functions.
 * The same algorithm as runtime_py/controller.py; see stewart_controller.h
 * for the API.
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
 * pairs of doubles (stewart_linalg.h: sl_v2); one generated call
 * gives y and its Jacobian (each angle's sin and cos once), one the
 * linearization's tau = M u + h by inverse dynamics, J and the leg lengths
 * that the health check needs. */
#include <stewart/stewart_controller.h>

#include <math.h>
#include <string.h>

#include "stewart_ctrl_model.h"   /* the generated functions the controller calls:
                                      private to the library, and all it links */
#include "stewart_sensors.h"   /* generated sensor model: the ADC's step */
#include "linalg.h"
#include "testing.h"

#define NQ STEWART_NQ
#define NX STEWART_NX
#define NY STEWART_NY
#define NL STEWART_NLEG
#define NE STEWART_NE
#define NN (NX * NX)
#define NEE (NE * NE)
#define NR (NE - NX)               /* the random-walk states: d (6), e (6), the gyro bias b (3) */
#define NEF STEWART_NEF            /* leg-effectiveness states e, x[EFF .. EFF + 5] */
#define EFF (NX + NQ)              /* index of e in x */
#define NB 3                       /* gyro bias states, x[BIAS .. BIAS + 2] */
#define BIAS (EFF + NEF)           /* index of b in x */
#define NMOVE BIAS                 /* the states whose columns of [F G] can be non-zero: xi, d, e */
#define NS STEWART_EKF_SCHEDULE_N
#define NBUF STEWART_LATENCY_BUFFER_SAMPLES   /* ring buffer of delayed fusion */
#define HORIZON STEWART_FUSION_HORIZON_SAMPLES
#define MAGIC 0x53545736u          /* "STW6": the struct of API version 6 */
#define MODE_NO_DISTURBANCE 2      /* internal: stewart_controller_testing_no_disturbance */

/* compile-time checks (C99 has no static_assert) */
typedef char check_dims_[(NX == 2 * NQ && NY == NX && NL == NQ && NEF == NL &&
                          NE == NX + NQ + NEF + NB) ? 1 : -1];
/* The public struct is sized by the generated STEWART_CTRL_WORK_* macros; each
 * generated function called here must fit them (a function added here must be
 * added to modelgen.codegen.CONTROLLER_FUNCTIONS too, or this fails). */
#define FITS_(f) (f##_SZ_ARG <= STEWART_CTRL_WORK_ARG && f##_SZ_RES <= STEWART_CTRL_WORK_RES && \
                  f##_SZ_IW <= STEWART_CTRL_WORK_IW && f##_SZ_W <= STEWART_CTRL_WORK_W)
typedef char check_work_sizes_[(FITS_(stewart_fk_newton) && FITS_(stewart_measurement_and_jacobian) &&
                                FITS_(stewart_control_terms) && FITS_(stewart_dynamics_terms) &&
                                FITS_(stewart_leg_lengths) && FITS_(stewart_leg_jacobian) &&
                                FITS_(stewart_leg_accel_bias) && FITS_(stewart_duty_for_force))
                               ? 1 : -1];
/* the update reads the non-zeros of dy/dx (columns of xi and of the gyro bias) */
typedef char check_jacobian_[(STEWART_MEAS_JAC_NNZ <= NY * NE) ? 1 : -1];
/* the kernels take rows and columns in pairs (an odd estimator state's last alone) */
typedef char check_pairs_[(NX % 2 == 0 && NQ % 2 == 0) ? 1 : -1];
typedef char check_casadi_types_[(sizeof(casadi_int) == sizeof(int) &&
                                  sizeof(casadi_real) == sizeof(double)) ? 1 : -1];
typedef char check_sha256_[(sizeof STEWART_PARAMS_SHA256 == 65) ? 1 : -1];

/* One mode's constant tables, all from the generated stewart_params.h. */
typedef struct tuning {
    const double *lqr_gain;      /* K (6 x 12) */
    const double *mean_a;        /* A (3 x 3 blocks c I): x- = A x + B a, x = (q, qd, d) */
    const double *mean_b;        /* B (3 blocks c I) */
    const double *mean_steps;    /* Psi (12 x 12) at each scheduled height, or NULL: A, B */
    const double *phi_table;     /* Phi (NE x NE) at each scheduled height (NS columns) */
    const double *q_table;       /* Q (NE x NE) likewise */
    const double *heights;       /* the scheduled heights (n_heights) */
    int n_heights;
    const double *r;             /* R (12 x 12), diagonal */
    const double *p0;            /* P0 (NE x NE) */
    const double *force_inputs;  /* Phi_d M^-1 J^T (12 x 6) at each scheduled height, or NULL (no e) */
    const double *driven_force_inputs;  /* with a drive stage: per unit motor force, or NULL */
    double gate;                 /* innovation gate in standard deviations, 0: none */
    int disturbance;             /* d is estimated (else it stays 0, its variance 0) */
    int predict_with_u;          /* 1: a = u (paper), 0: a = acceleration of the saturated F */
} tuning;

static const double PAPER_HEIGHT[1] = {0.0};   /* one entry: no schedule */

static const tuning TUNINGS[3] = {
    {STEWART_LQR_GAIN, STEWART_EKF_A_BLOCKS, STEWART_EKF_B_BLOCKS,
     STEWART_EKF_MEAN_STEP_SCHEDULE, STEWART_EKF_PHI_SCHEDULE,
     STEWART_EKF_Q_SCHEDULE, STEWART_EKF_SCHEDULE_HEIGHTS, NS, STEWART_EKF_MEASUREMENT_NOISE,
     STEWART_EKF_INITIAL_COVARIANCE, STEWART_EKF_FORCE_INPUT_SCHEDULE,
     STEWART_EKF_DRIVEN_FORCE_INPUT_SCHEDULE, STEWART_EKF_GATE_SIGMA, 1, 0},
    {STEWART_LQR_PAPER_GAIN, STEWART_EKF_PAPER_A_BLOCKS, STEWART_EKF_PAPER_B_BLOCKS, NULL,
     STEWART_EKF_PAPER_A,
     STEWART_EKF_PAPER_PROCESS_NOISE, PAPER_HEIGHT, 1, STEWART_EKF_PAPER_MEASUREMENT_NOISE,
     STEWART_EKF_PAPER_INITIAL_COVARIANCE, NULL, NULL, 0.0, 0, 1},
    {STEWART_LQR_GAIN, STEWART_EKF_A_BLOCKS, STEWART_EKF_B_BLOCKS,
     STEWART_EKF_MEAN_STEP_SCHEDULE, STEWART_EKF_PHI_SCHEDULE,
     STEWART_EKF_Q_SCHEDULE, STEWART_EKF_SCHEDULE_HEIGHTS, NS, STEWART_EKF_MEASUREMENT_NOISE,
     STEWART_EKF_INITIAL_COVARIANCE, STEWART_EKF_FORCE_INPUT_SCHEDULE,
     STEWART_EKF_DRIVEN_FORCE_INPUT_SCHEDULE, STEWART_EKF_GATE_SIGMA, 0, 0},   /* MODE_NO_DISTURBANCE */
};

/* Layout of ctrl->work: matrices, then vectors. */
enum {
    W_PN = 0,                  /* one of the two covariance slots, NE x NE (c->P the other; W_PSLOT) */
    W_CHOL = W_PN + NEE,       /* Cholesky factor of the covariance (health check; n x n, n estimated) */
    W_PHI = W_CHOL + NEE,      /* [F G], the top 12 rows of Phi at the estimate's height */
    W_WP = W_PHI + NX * NE,    /* T = [F G] L (12 x 18), L the factor of P */
    W_Q = W_WP + NX * NE,      /* Q_xx (12 x 12) at the estimate's height: lower triangle */
    W_QD = W_Q + NX * NX,      /* Q of the random walks (d, e, b; 15 x 15): lower triangle */
    W_VEC = W_QD + NR * NR,
    W_XP = W_VEC,              /* predicted state (NE) */
    W_XN = W_XP + NE,          /* the step's estimate (NE) */
    W_YP = W_XN + NE,          /* predicted measurement (12) */
    W_HNZ = W_YP + NY,         /* the Jacobian's non-zeros at the prediction */
    W_NU0 = W_HNZ + STEWART_MEAS_JAC_NNZ,   /* innovations at the prediction (12) */
    W_TMP = W_NU0 + NY,        /* scratch (NE) */
    W_M = W_TMP + NE,          /* mass matrix (36; saturated forces only) */
    W_HB = W_M + NQ * NQ,      /* bias forces (6; likewise) */
    W_J = W_HB + NQ,           /* leg Jacobian (36) */
    W_JT = W_J + NQ * NQ,      /* J^T, LU factors (36) */
    W_JINV = W_JT + NQ * NQ,   /* J^-T (36) */
    W_TAU = W_JINV + NQ * NQ,  /* generalized force (6) */
    W_F = W_TAU + NQ,          /* forces commanded, F_des / (1 + e_hat) (6) */
    W_U = W_F + NL,            /* virtual input u (6) */
    W_A = W_U + NQ,            /* acceleration (6) */
    W_E = W_A + NQ,            /* state error (12) */
    W_S6 = W_E + NX,           /* leg lengths (6) */
    W_SX = W_S6 + NL,          /* leg lengths at the estimate, from the law's call (6) */
    W_REF = W_SX + NL,         /* the reference tracked: q, qd, qdd (18) */
    W_MISC = W_REF + 3 * NQ,   /* fk outputs (4) */
    W_GOV = W_MISC + 8,        /* the governor's pose after this step (6) */
    W_GE = W_GOV + NQ,         /* reference minus governor pose (6) */
    W_SD = W_GE + NQ,          /* leg speeds s_dot (6) */
    W_SDD = W_SD + NL,         /* leg accelerations s_ddot (6) */
    W_JDQ = W_SDD + NL,        /* Jdot qd (6) */
    W_DUTY = W_JDQ + NL,       /* duties (6) */
    W_EFFORT = W_DUTY + NL,    /* their motor force per unit e (6) */
    W_FACTORED = W_EFFORT + NL,  /* 1.0: W_CHOL is the factor of the committed covariance */
    W_XF = W_FACTORED + 1,     /* the current estimate: the step's x predicted forward (NE) */
    W_YH = W_XF + NE,          /* the readings fused this step, taken at the horizon (12) */
    W_PSLOT = W_YH + NY,       /* 1.0: the committed covariance is in W_PN, the step's in c->P; else the reverse */
    W_END = W_PSLOT + 1
};
typedef char check_work_size_[(W_END <= STEWART_CTRL_WORK_DOUBLES) ? 1 : -1];

/* what happened in a step: one bit per status code */
#define HAPPENED(code) (1u << (code))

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

/* The duties that go with the fallback forces: 0 (the legs hold by friction). */
static void write_zero_duties(double *duties)
{
    if (duties) memset(duties, 0, sizeof(double) * NL);
}

static void set_stuck_windows(stewart_controller *c);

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
    c->drive = STEWART_DRIVE_STAGE_NONE;
    c->ages[0] = STEWART_LEGS_LATENCY_SAMPLES;
    c->ages[1] = STEWART_IMU_LATENCY_SAMPLES;
    c->magic = MAGIC;
    set_stuck_windows(c);
    return STEWART_OK;
}

/* The stuck window (samples) of a channel of noise sigma and quantum q (0:
 * not quantized); 0: the test is off (stewart_controller.h). */
static int32_t stuck_window(double sigma, double quantum)
{
    const double p = sigma > 0.0 ? erf(quantum / (2.0 * sqrt(2.0) * sigma)) : 1.0;
    /* the smallest n with p^n <= the false-alarm rate, by products (no log:
     * its newer glibc symbol version would not load on the myRIO) */
    double pn = 1.0;
    int32_t n = 0;
    while (pn > STEWART_STUCK_FALSE_ALARM) {
        if (++n > STEWART_STUCK_MAX_SAMPLES) return 0;
        pn *= p;
    }
    return n < STEWART_STUCK_MIN_SAMPLES ? STEWART_STUCK_MIN_SAMPLES : n;
}

/* Each channel's stuck window for the mode and drive stage (none in the
 * paper's mode; with a drive stage the legs read potentiometers). */
static void set_stuck_windows(stewart_controller *c)
{
    const double *r = (c->mode == STEWART_MODE_PAPER) ? STEWART_EKF_PAPER_MEASUREMENT_NOISE
                                                      : STEWART_EKF_MEASUREMENT_NOISE;
    double sigma = STEWART_LEG_LENGTH_STD, quantum;
    if (c->drive != STEWART_DRIVE_STAGE_NONE) {
        sigma = STEWART_POT_NOISE_STD / STEWART_POT_GAIN;
        quantum = stewart_adc_lsb() / STEWART_POT_GAIN;
    } else {
        const double q2 = 12.0 * (r[0] - sigma * sigma);
        quantum = q2 > 0.0 ? sqrt(q2) : 0.0;
    }
    for (int i = 0; i < NY; ++i) {
        c->stuck_sigma[i] = i < NL ? sigma : sqrt(r[i + NY * i]);
        if (c->mode == STEWART_MODE_PAPER) c->stuck_window[i] = 0;
        else c->stuck_window[i] = stuck_window(c->stuck_sigma[i], i < NL ? quantum : 0.0);
    }
}

/* Forget the stuck and drift tests' history, isolations and their counts. */
static void reset_channel_tests(stewart_controller *c)
{
    memset(c->stuck_have, 0, sizeof c->stuck_have);
    memset(c->stuck_repeats, 0, sizeof c->stuck_repeats);
    memset(c->isolated, 0, sizeof c->isolated);
    memset(c->readmit_clean, 0, sizeof c->readmit_clean);
    memset(c->isolations, 0, sizeof c->isolations);
    memset(c->stuck_last, 0, sizeof c->stuck_last);
    memset(c->drift_high, 0, sizeof c->drift_high);
    memset(c->drift_low, 0, sizeof c->drift_low);
    memset(c->drifting, 0, sizeof c->drifting);
    memset(c->drift_clean, 0, sizeof c->drift_clean);
    memset(c->drift_readmit_high, 0, sizeof c->drift_readmit_high);
    memset(c->drift_readmit_low, 0, sizeof c->drift_readmit_low);
}

static int32_t check_ctrl(const stewart_controller *c)
{
    if (!c) return STEWART_ERR_NULL_POINTER;
    if (c->magic != MAGIC ||
        (c->mode != STEWART_MODE_DEFAULT && c->mode != STEWART_MODE_PAPER &&
         c->mode != MODE_NO_DISTURBANCE) ||
        c->drive < STEWART_DRIVE_STAGE_NONE || c->drive > STEWART_DRIVE_STAGE_SERVO)
        return STEWART_ERR_NOT_INITIALIZED;
    return STEWART_OK;
}

int32_t stewart_controller_testing_no_disturbance(stewart_controller *c)
{
    const int32_t st = check_ctrl(c);
    if (st) return st;
    if (c->mode != STEWART_MODE_DEFAULT) return STEWART_ERR_BAD_MODE;
    c->mode = MODE_NO_DISTURBANCE;
    return stewart_controller_reset(c);
}

int32_t stewart_controller_reset(stewart_controller *c)
{
    const int32_t st = check_ctrl(c);
    if (st) return st;
    c->started = 0;
    c->lost = 0;
    c->have_forces = 0;
    c->have_hold = 0;
    c->no_leg_samples = 0;
    c->contradicted = 0;
    memset(c->gyro_gated, 0, sizeof c->gyro_gated);
    c->weak_run = 0;
    c->weak_hold = 0;
    c->surprise_n = 0;
    c->nis_mean = (double)NY;
    memset(c->x, 0, sizeof c->x);
    memset(c->P, 0, sizeof c->P);
    c->work[W_PSLOT] = 0.0;
    c->work[W_FACTORED] = 0.0;
    memset(c->accel, 0, sizeof c->accel);
    memset(c->counters, 0, sizeof c->counters);
    c->conditions = 0;
    c->governor_started = 0;
    memset(c->governor, 0, sizeof c->governor);
    reset_channel_tests(c);
    c->ages[0] = STEWART_LEGS_LATENCY_SAMPLES;
    c->ages[1] = STEWART_IMU_LATENCY_SAMPLES;
    c->sample = c->horizon_time = 0;
    memset(c->late, 0, sizeof c->late);
    memset(c->x_now, 0, sizeof c->x_now);
    memset(c->ring_y, 0, sizeof c->ring_y);
    memset(c->ring_use, 0, sizeof c->ring_use);
    memset(c->ring_accel, 0, sizeof c->ring_accel);
    memset(c->ring_force, 0, sizeof c->ring_force);
    memset(c->drive_effort, 0, sizeof c->drive_effort);
    return STEWART_OK;
}

int32_t stewart_controller_set_feedforward(stewart_controller *c, int32_t enabled)
{
    const int32_t st = check_ctrl(c);
    if (st) return st;
    c->feedforward = enabled ? 1 : 0;
    return STEWART_OK;
}

int32_t stewart_controller_set_drive(stewart_controller *c, int32_t stage)
{
    const int32_t st = check_ctrl(c);
    if (st) return st;
    if (stage < STEWART_DRIVE_STAGE_NONE || stage > STEWART_DRIVE_STAGE_SERVO)
        return STEWART_ERR_BAD_MODE;
    c->drive = stage;
    c->governor_started = 0;
    memset(c->governor, 0, sizeof c->governor);
    set_stuck_windows(c);
    return STEWART_OK;
}

/* The states the mode estimates: (xi, d), or xi alone (d then stays 0, and
 * so do its covariance entries). */
static int n_estimated(const tuning *tu)
{
    return tu->disturbance ? NE : NX;
}

/* The two covariance slots: the committed covariance (with d: in
 * sl_sym_downdate's layout, columns 0..5 whole, the others' lower part, as the
 * step left it; without d: both triangles of the 12 x 12 block) and the one a
 * step computes into, which its commit makes the committed one (no copy). */
static const double *committed_cov(const stewart_controller *c)
{
    return c->work[W_PSLOT] == 1.0 ? c->work + W_PN : c->P;
}

static double *step_cov(stewart_controller *c)
{
    return c->work[W_PSLOT] == 1.0 ? c->P : c->work + W_PN;
}

/* Whether p's lower triangle (the estimated states' block) is positive
 * definite; see sl_lower_is_pd (a success also proves it finite). Its
 * Cholesky factor goes to W_CHOL, which then no longer belongs to the
 * committed covariance (until the caller commits p: W_FACTORED). */
static int covariance_pd(stewart_controller *c, const tuning *tu, const double *p)
{
    c->work[W_FACTORED] = 0.0;
    return tu->disturbance ? sl_lower_is_pd(NE, p, NE, c->work + W_CHOL)
                           : sl_lower_is_pd(NX, p, NE, c->work + W_CHOL);
}

/* The step's covariance p (step_cov: columns 0..5 whole, the rest lower)
 * committed: with d, its slot becomes the committed one as it is (the read-outs
 * mirror it); without d, its 12 x 12 block into the committed slot, both
 * triangles (the rest of that slot as it was). */
static void commit_covariance(stewart_controller *c, const tuning *tu, const double *p)
{
    if (tu->disturbance) c->work[W_PSLOT] = c->work[W_PSLOT] == 1.0 ? 0.0 : 1.0;
    else sl_sym_to_full(NX, NQ, p, NE, (double *)committed_cov(c), NE);
}

/* The pose of x is inside the workspace: legs s (at x) within their limits
 * and the margin, tilt within the plausibility limit. */
static int plausible_pose(const double *x, const double *s)
{
    if (!sl_all_finite(NL, s)) return 0;
    for (int i = 0; i < NL; ++i)
        if (s[i] < STEWART_MIN_LEG_LENGTH - STEWART_LEG_LENGTH_MARGIN ||
            s[i] > STEWART_MAX_LEG_LENGTH + STEWART_LEG_LENGTH_MARGIN)
            return 0;
    return fabs(x[3]) <= STEWART_MAX_TILT_ANGLE && fabs(x[4]) <= STEWART_MAX_TILT_ANGLE;
}

/* The estimate is finite, its pose inside the workspace, and its covariance
 * (p's lower triangle, the block of the states the mode estimates) positive
 * definite. */
static int healthy(stewart_controller *c, const tuning *tu, const double *x, const double *p)
{
    if (!sl_all_finite(NE, x) || !covariance_pd(c, tu, p)) return 0;
    double *s = c->work + W_S6;
    const double *in[1] = {x};
    double *out[1] = {s};
    return call_generated(c, stewart_leg_lengths, 1, in, 1, out) == 0 && plausible_pose(x, s);
}

int32_t stewart_controller_set_estimate(stewart_controller *c, const double xi_hat[12],
                                        const double P[144])
{
    const int32_t st = check_ctrl(c);
    if (st) return st;
    if (!xi_hat || !P) return STEWART_ERR_NULL_POINTER;
    if (!sl_all_finite(NX, xi_hat) || !sl_all_finite(NN, P)) return STEWART_ERR_NUMERIC;
    for (int j = 0; j < NX; ++j)
        for (int i = j + 1; i < NX; ++i)
            if (P[i + NX * j] != P[j + NX * i]) return STEWART_ERR_ESTIMATOR;
    const tuning *tu = &TUNINGS[c->mode];
    double *x = c->work + W_XN, *p = step_cov(c);
    memcpy(p, tu->p0, sizeof(double) * NEE);        /* d: its initial variance */
    for (int j = 0; j < NX; ++j)
        for (int i = 0; i < NX; ++i) p[i + NE * j] = P[i + NX * j];
    for (int j = 0; j < NX; ++j)
        for (int i = NX; i < NE; ++i) p[i + NE * j] = p[j + NE * i] = 0.0;
    memcpy(x, xi_hat, sizeof(double) * NX);
    memset(x + NX, 0, sizeof(double) * (NE - NX));   /* d, e, b: 0 */
    if (!healthy(c, tu, x, p)) return STEWART_ERR_ESTIMATOR;
    memcpy(c->x, x, sizeof c->x);
    memcpy(c->x_now, x, sizeof c->x_now);
    c->horizon_time = c->sample - 1u;               /* the estimate of the last sample */
    memcpy((double *)committed_cov(c), p, sizeof c->P);   /* both triangles */
    c->work[W_FACTORED] = 1.0;                      /* healthy() factored p */
    c->started = 1;
    c->lost = 0;
    c->no_leg_samples = 0;
    c->contradicted = 0;
    memset(c->gyro_gated, 0, sizeof c->gyro_gated);
    c->weak_run = 0;
    c->weak_hold = 0;
    c->surprise_n = 0;
    c->nis_mean = (double)NY;
    return STEWART_OK;
}

enum { OUT_ESTIMATE, OUT_COVARIANCE, OUT_FORCES, OUT_DISTURBANCE, OUT_FULL_COVARIANCE,
       OUT_GYRO_BIAS, OUT_LEG_EFFECTIVENESS };

static int32_t read_out(const stewart_controller *c, double *dst, int what)
{
    const int32_t st = check_ctrl(c);
    if (st) return st;
    if (!dst) return STEWART_ERR_NULL_POINTER;
    if (what == OUT_ESTIMATE) memcpy(dst, c->x_now, sizeof(double) * NX);
    else if (what == OUT_DISTURBANCE) memcpy(dst, c->x_now + NX, sizeof(double) * NQ);
    else if (what == OUT_GYRO_BIAS) memcpy(dst, c->x_now + BIAS, sizeof(double) * NB);
    else if (what == OUT_LEG_EFFECTIVENESS) memcpy(dst, c->x_now + EFF, sizeof(double) * NEF);
    else if (what == OUT_FULL_COVARIANCE || what == OUT_COVARIANCE) {
        /* the committed slot, mirrored from its lower part where columns 6.. have no upper one */
        const double *p = committed_cov(c);
        const int n = what == OUT_COVARIANCE ? NX : NE;
        for (int j = 0; j < n; ++j)
            for (int i = 0; i < n; ++i)
                dst[i + n * j] = (j < NQ || i >= j) ? p[i + NE * j] : p[j + NE * i];
    } else write_fallback(c, dst);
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

int32_t stewart_controller_disturbance(const stewart_controller *c, double d_hat[6])
{
    return read_out(c, d_hat, OUT_DISTURBANCE);
}

int32_t stewart_controller_estimator_covariance(const stewart_controller *c, double P[729])
{
    return read_out(c, P, OUT_FULL_COVARIANCE);
}

int32_t stewart_controller_gyro_bias(const stewart_controller *c, double b_hat[3])
{
    return read_out(c, b_hat, OUT_GYRO_BIAS);
}

int32_t stewart_controller_leg_effectiveness(const stewart_controller *c, double e_hat[6])
{
    return read_out(c, e_hat, OUT_LEG_EFFECTIVENESS);
}

int32_t stewart_controller_counters(const stewart_controller *c, int32_t counters[37])
{
    const int32_t st = check_ctrl(c);
    if (st) return st;
    if (!counters) return STEWART_ERR_NULL_POINTER;
    memcpy(counters, c->counters, sizeof c->counters);
    return STEWART_OK;
}

int32_t stewart_controller_isolations(const stewart_controller *c, int32_t isolations[12])
{
    const int32_t st = check_ctrl(c);
    if (st) return st;
    if (!isolations) return STEWART_ERR_NULL_POINTER;
    memcpy(isolations, c->isolations, sizeof c->isolations);
    return STEWART_OK;
}

int32_t stewart_controller_set_measurement_ages(stewart_controller *c, int32_t legs_age,
                                                int32_t imu_age)
{
    const int32_t st = check_ctrl(c);
    if (st) return st;
    if (legs_age < 0 || imu_age < 0) return STEWART_ERR_MEASUREMENT_RANGE;
    c->ages[0] = legs_age;
    c->ages[1] = imu_age;
    return STEWART_OK;
}

int32_t stewart_controller_late_counters(const stewart_controller *c, int32_t late[12])
{
    const int32_t st = check_ctrl(c);
    if (st) return st;
    if (!late) return STEWART_ERR_NULL_POINTER;
    memcpy(late, c->late, sizeof c->late);
    return STEWART_OK;
}

int32_t stewart_controller_conditions(const stewart_controller *c, uint32_t *mask)
{
    const int32_t st = check_ctrl(c);
    if (st) return st;
    if (!mask) return STEWART_ERR_NULL_POINTER;
    *mask = c->conditions;
    return STEWART_OK;
}

/* Which channels of y are usable (finite and plausible), and the status the
 * others give: NONFINITE if any is NaN or infinite, else RANGE if any is
 * implausible, else OK. */
static int32_t screen_measurement(const double *y, int *usable)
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
    return nonfinite ? STEWART_ERR_MEASUREMENT_NONFINITE
                     : (implausible ? STEWART_ERR_MEASUREMENT_RANGE : STEWART_OK);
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
enum { NP = NL + 3 };                                /* the pose channels */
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
    double *jac = c->work + W_J, lam[NQ * NQ], full[NQ], part[NQ];
    const double *r = TUNINGS[c->mode].r;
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

/* The reference to track into W_REF: the given one if valid (and it becomes
 * the held pose), else the held pose (before any: the estimate's) at rest.
 * Returns 1 if the given reference was refused. */
static int choose_reference(stewart_controller *c, const double *x, const double *q_des,
                            const double *qd_des, const double *qdd_des)
{
    double *ref = c->work + W_REF, *s = c->work + W_S6;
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

/* Algorithm 1, initialization: forward kinematics of the leg lengths, at rest,
 * d = 0, into x; the covariance P0 into p. Returns 0, or -1 if it failed. */
static int fk_start(stewart_controller *c, const tuning *tu, const double *y, double *x,
                    double *p)
{
    double *misc = c->work + W_MISC, *q = c->work + W_TMP;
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

/* Where z lies among the scheduled heights: the interval's index i and the
 * weight w of the next height (0 at and beyond the ends, one height: i = 0),
 * as runtime_py/controller.py `_interpolate`. */
static void schedule_point(const tuning *tu, double z, int *index, double *weight)
{
    const double *hs = tu->heights;
    const int n = tu->n_heights;
    int i = 0;
    double w = 0.0;
    if (n > 1 && z > hs[0]) {
        if (z >= hs[n - 1]) {
            i = n - 1;
        } else {
            i = (int)((z - hs[0]) / (hs[1] - hs[0]));
            if (i > n - 2) i = n - 2;
            w = (z - hs[i]) / (hs[i + 1] - hs[i]);
        }
    }
    *index = i;
    *weight = w;
}

/* What the prediction needs of Phi and Q at the height z: [F G] (the top 12
 * rows of Phi, n columns) into W_PHI, the lower triangles of Q_xx and Q_dd
 * into W_Q and W_QD; linear between the scheduled heights, clamped at the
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
    double *phi = c->work + W_PHI, *qx = c->work + W_Q, *qd = c->work + W_QD;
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
    double *w = c->work;
    double *xp = w + W_XP, *yp = w + W_YP, *hnz = w + W_HNZ, *nu0 = w + W_NU0;
    double nis = 0.0;                                /* the update's, for the surprise test */
    /* the factor of the committed covariance: the last health check's, committed with it; else
     * (after a re-initialization or set_estimate's P) factored here. A
     * committed P is positive definite, so this fails only on a broken one */
    const double *p_committed = committed_cov(c);
    if (!(w[W_FACTORED] == 1.0) && !covariance_pd(c, tu, p_committed)) return -1;
    schedule(c, tu, x[2], c->ring_force + NL * (j % NBUF));
    replay_step(c, tu, x, j, xp);
    if (tu->disturbance)
        predict_covariance(NE, p_committed, w + W_CHOL, w + W_PHI, w + W_Q, w + W_QD, w + W_WP, p);
    else
        predict_covariance(NX, p_committed, w + W_CHOL, w + W_PHI, w + W_Q, w + W_QD, w + W_WP, p);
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
 * saturated, and the acceleration the next prediction uses, into W_F and W_A; J into W_J and the leg lengths at x into W_SX (the
 * health check's), which *legs_known says were computed. */
static int32_t control(stewart_controller *c, const tuning *tu, const double *x, int *legs_known)
{
    double *w = c->work;
    const double *ref = w + W_REF;
    double *e = w + W_E, *u = w + W_U, *m = w + W_M, *hb = w + W_HB, *j = w + W_J;
    double *jt = w + W_JT, *tau = w + W_TAU, *f = w + W_F, *a = w + W_A, *jinv = w + W_JINV;
    int piv[NQ];
    *legs_known = 0;
    for (int i = 0; i < NX; ++i) e[i] = x[i] - ref[i];
    sl_gemv(NQ, NX, tu->lqr_gain, e, u);
    for (int i = 0; i < NQ; ++i)
        u[i] = ((c->feedforward ? ref[2 * NQ + i] : 0.0) - x[NX + i]) - u[i];

    const double *in[3] = {x, x + NQ, u};
    double *out[3] = {tau, j, w + W_SX};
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
     * acceleration (fexp, the spent W_TMP) */
    double *fexp = w + W_TMP;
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
 * in W_REF becomes the one the law tracks, and the governor's pose after this
 * step goes to W_GOV (committed with the estimate). The governor starts at
 * the estimate's pose. Returns 0, or -1 if a generated function failed or the
 * legs' travel came out non-finite. */
static int govern(stewart_controller *c, const double *x)
{
    double *w = c->work;
    double *ref = w + W_REF, *gov = w + W_GOV, *e = w + W_GE, *j = w + W_J;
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

/* The duties of the law's forces W_F into W_DUTY (stewart_drive_stage):
 * duty_for_force(F, s_dot, s_ddot) at the estimate x, s_dot = J qd_hat,
 * s_ddot = 0 (static) or J a + Jdot qd_hat, with J at the estimate (W_J,
 * left by control) and a the acceleration the next prediction uses (W_A).
 * The duties are divided by 1 + e_hat (the legs' effectiveness scales the
 * duty's effect); the acceleration of the motor force they add beyond the
 * law's (duty_forces' extra, mostly the servo's), times
 * STEWART_DRIVE_SERVO_PREDICTION_SHARE, is added to W_A, the next
 * prediction's, and their force per unit e goes to W_EFFORT.
 * Returns 0, or -1 if a generated function failed or a value came out
 * non-finite (a duty outside [-1, 1] included). */
static int drive_duties(stewart_controller *c, const double *x, const double *y,
                        const int *servo_use)
{
    double *w = c->work;
    const double *j = w + W_J, *a = w + W_A;
    double *sd = w + W_SD, *sdd = w + W_SDD, *jdq = w + W_JDQ, *duty = w + W_DUTY;
    double *effort = w + W_EFFORT, *extra = jdq, *ff = sdd;   /* both spent by then */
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
    const double *in[3] = {w + W_F, sd, sdd};
    double *out[1] = {duty};
    if (call_generated(c, stewart_duty_for_force, 3, in, 1, out)) return -1;
    memcpy(ff, duty, sizeof(double) * NL);
    if (c->drive == STEWART_DRIVE_STAGE_SERVO) {     /* the per-leg position loop */
        double *s_gov = w + W_S6;
        const double *in_l[1] = {w + W_GOV};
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
        const tuning *tu = &TUNINGS[c->mode];
        int i;
        double wz;
        schedule_point(tu, x[2], &i, &wz);
        const double *ga = STEWART_DRIVEN_ACCELERATION_SCHEDULE + (size_t)NQ * NL * i;
        const double *gb = wz == 0.0 ? ga : ga + NQ * NL;
        double *acc = w + W_A;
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

/* a step's status: the most severe of what happened (stewart_controller.h) */
static int32_t most_severe(unsigned happened)
{
    static const int32_t order[] = STEWART_SEVERITY_ORDER;
    for (size_t i = 0; i < sizeof order / sizeof order[0]; ++i)
        if (happened & HAPPENED(order[i])) return order[i];
    return STEWART_OK;
}

/* The fallback forces and zero duties (if wanted), and the status. */
static int32_t fail(const stewart_controller *c, double *forces, double *duties, int32_t status)
{
    write_fallback(c, forces);
    write_zero_duties(duties);
    return status;
}

/* The step's conditions (stewart_controller_conditions) and its status: the
 * most severe of them. */
static int32_t conclude(stewart_controller *c, unsigned happened)
{
    c->conditions = happened;
    return most_severe(happened);
}

/* The estimator's bookkeeping of one sample, committed with the estimate. */
typedef struct sample {
    unsigned happened;           /* one bit per status code */
    int no_leg, contradicted, lost, reinit, hold_p;
    uint32_t k, horizon;         /* this step's sample; the one the estimate x stands at */
} sample;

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
static void lose(stewart_controller *c, uint32_t k)
{
    c->lost = 1;
    if ((uint32_t)(k - c->horizon_time) > (uint32_t)HORIZON) c->horizon_time = k - HORIZON;
}

/* The estimate is lost: re-initialized from forward kinematics of the legs
 * (into x and p) if all six are usable, else marked lost. Returns 1 if it
 * was re-initialized. */
static int reinit_or_lose(stewart_controller *c, const tuning *tu, const double *y,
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
    sm->happened |= HAPPENED(STEWART_ERR_ESTIMATOR);
    return 0;
}

/* The law at the estimate x: the reference (screened, then governed), the
 * forces and, with `duties`, the duties. Returns the law's status (0,
 * STEWART_ERR_ILL_CONDITIONED or STEWART_ERR_NUMERIC); *legs_known: the leg
 * lengths at x are in W_SX. */
static int32_t apply_law(stewart_controller *c, const tuning *tu, const double *x,
                         const double *y, const double *q_des, const double *qd_des,
                         const double *qdd_des, const int *servo_use, const double *duties,
                         sample *sm, int *legs_known)
{
    *legs_known = 0;
    if (choose_reference(c, x, q_des, qd_des, qdd_des)) sm->happened |= HAPPENED(STEWART_ERR_REFERENCE);
    const int governed = c->drive == STEWART_DRIVE_STAGE_GOVERNED ||
                         c->drive == STEWART_DRIVE_STAGE_SERVO;
    int32_t st = (governed && govern(c, x)) ? STEWART_ERR_NUMERIC : control(c, tu, x, legs_known);
    if (st == STEWART_OK && duties && drive_duties(c, x, y, servo_use)) st = STEWART_ERR_NUMERIC;
    return st;
}

#ifdef STEWART_HAS_LEG_LENGTH_OFFSET
/* The readings with the [calibration] leg-length offsets subtracted (the
 * encoders read the true length plus the offset), into y_cal (NY). Only in
 * code generated with offsets: without, the step reads y as given (no copy,
 * no cost). Returns 0. */
static int calibrated_measurement(const double *y, double *y_cal)
{
    memcpy(y_cal, y, sizeof(double) * NY);
    for (int l = 0; l < NL; ++l) y_cal[l] -= STEWART_LEG_LENGTH_OFFSET[l];
    return 0;
}
#endif

/* One sample (stewart_controller_step); with `duties`, the drive stage's
 * duties too (stewart_controller_step_duty, which checks the drive stage). */
static int32_t step_sample(stewart_controller *c, const double *y_read, const double *q_des,
                           const double *qd_des, const double *qdd_des, double *forces,
                           double *duties)
{
    int32_t st = check_ctrl(c);
    if (st) return fail(NULL, forces, duties, st);
    if (!forces) {
        write_zero_duties(duties);
        return conclude(c, HAPPENED(STEWART_ERR_NULL_POINTER));
    }
    if (!y_read || !q_des || !qd_des || !qdd_des)
        return fail(c, forces, duties, conclude(c, HAPPENED(STEWART_ERR_NULL_POINTER)));
#ifdef STEWART_HAS_LEG_LENGTH_OFFSET
    double y[NY];
    (void)calibrated_measurement(y_read, y);
#else
    const double *y = y_read;
#endif
    const tuning *tu = &TUNINGS[c->mode];
    double *x = c->work + W_XN, *p = step_cov(c);      /* p: sl_sym_downdate's layout */
    double *xn = c->work + W_XF, *yh = c->work + W_YH;
    int usable[NY], accepted[NY], gated[NY], use_h[NY], screened[NY], screened_h[NY];
    double z[NP];                             /* the drift test's parity residuals */
    int servo_use[NL] = {0, 0, 0, 0, 0, 0};   /* legs the EKF accepted this sample */
    sample sm = {0, c->no_leg_samples, c->contradicted, c->lost, 0, 0, c->sample, c->horizon_time};
    const int32_t meas = screen_measurement(y, usable);
    if (meas) sm.happened |= HAPPENED(meas);
    for (int i = 0; i < NY; ++i) {
        if (!usable[i]) c->counters[NY + i]++;
        screened[i] = usable[i];
    }
    /* the stuck test: an isolated channel is left out like a dropped one
     * (not counted as rejected), and no re-initialization uses it */
    if (channel_tests(c, y, usable)) {
        sm.happened |= HAPPENED(STEWART_WARN_CHANNEL_ISOLATED);
        if (!pose_observable(c, usable)) sm.happened |= HAPPENED(STEWART_ERR_UNOBSERVABLE);
    }
    c->sample++;
    buffer_sample(c, sm.k, y, usable, screened, &sm.happened);
    int legs_usable = 1;                      /* this step's legs: for (re)starts */
    for (int i = 0; i < NL; ++i) legs_usable &= usable[i];
    int check_pose = 0;       /* the estimate's pose is to be checked at the law's leg lengths */
    int pd = 0;               /* the health check factored p (W_CHOL), positive definite */
    memcpy(x, c->x, sizeof c->x);
    memcpy(yh, y, sizeof(double) * NY);      /* the servo's legs (replaced when the EKF fuses) */

    if (!c->started || sm.lost) {
        if (legs_usable && fk_start(c, tu, y, x, p) == 0) {
            if (c->started) {
                sm.happened |= HAPPENED(STEWART_WARN_REINITIALIZED);
                sm.reinit = 1;
            }
            sm.lost = 0;
            sm.no_leg = sm.contradicted = 0;
            sm.horizon = sm.k;
            memset(c->accel, 0, sizeof c->accel);
        } else if (!c->started) {
            if (legs_usable) sm.happened |= HAPPENED(STEWART_ERR_FORWARD_KINEMATICS);
            return fail(c, forces, duties, conclude(c, sm.happened));
        } else {                                    /* lost: predict the mean only */
            while ((uint32_t)(sm.k - sm.horizon) > (uint32_t)HORIZON) {
                replay_step(c, tu, x, sm.horizon, xn);
                memcpy(x, xn, sizeof(double) * NE);
                sm.horizon++;
            }
            sm.hold_p = 1;                          /* the covariance is held */
            sm.happened |= HAPPENED(STEWART_ERR_ESTIMATOR);
        }
        predict_forward(c, tu, x, sm.horizon, sm.k, xn);
    } else if ((uint32_t)(sm.k - sm.horizon) <= (uint32_t)HORIZON) {
        sm.hold_p = 1;                              /* the horizon's buffer still filling */
        predict_forward(c, tu, x, sm.horizon, sm.k, xn);
    } else {                                        /* fuse the readings taken at horizon + 1 */
        int any_leg = 0, any_gated = 0, legs_gated = 0, legs_fusable = 1;
        const uint32_t slot = (sm.horizon + 1u) % NBUF;
        memcpy(yh, c->ring_y + NY * slot, sizeof(double) * NY);
        for (int i = 0; i < NY; ++i) {
            use_h[i] = c->ring_use[NY * slot + i] == 1;
            screened_h[i] = c->ring_use[NY * slot + i] != 0;
        }
        /* P's factorization is the health check's; when it fails, a scan
         * tells a non-finite P (numeric failure) from one not positive definite */
        if (ekf_cycle(c, tu, yh, use_h, sm.horizon, x, p, accepted, gated) ||
            !sl_all_finite(NE, x) ||
            (!(pd = covariance_pd(c, tu, p)) && !sl_lower_all_finite(n_estimated(tu), p, NE))) {
            lose(c, sm.k);                          /* the next good legs re-initialize */
            return fail(c, forces, duties,
                        conclude(c, sm.happened | HAPPENED(STEWART_ERR_NUMERIC)));
        }
        /* the drift test (isolates from the next sample on), on the
         * prediction's measurement and Jacobian that ekf_cycle left */
        if (tu->gate > 0.0) {                       /* the paper's mode: no test */
            int watched[NP];
            for (int i = 0; i < NP; ++i) watched[i] = screened_h[i] && c->drifting[i];
            parity_residuals(tu, yh, c->work + W_YP, c->work + W_HNZ, accepted, watched, z);
            drift_tests(c, z, accepted, watched);
        }
        sm.horizon++;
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
        if (any_gated) sm.happened |= HAPPENED(STEWART_WARN_GATED);
        for (int l = 0; l < NL; ++l) servo_use[l] = accepted[l];
        sm.no_leg = any_leg ? 0 : sm.no_leg + 1;
        sm.contradicted = (legs_fusable && legs_gated >= 2) ? sm.contradicted + 1 : 0;
        predict_forward(c, tu, x, sm.horizon, sm.k, xn);
        if (sm.no_leg >= STEWART_REINIT_SAMPLES ||
            sm.contradicted >= STEWART_REINIT_CONTRADICTED_SAMPLES || !pd) {
            if (reinit_or_lose(c, tu, y, legs_usable, x, p, &sm))
                memcpy(xn, x, sizeof(double) * NE);
        } else {
            check_pose = 1;
        }
    }

    /* the law acts on the current estimate xn */
    int legs_known;
    st = apply_law(c, tu, xn, yh, q_des, qd_des, qdd_des, servo_use, duties, &sm, &legs_known);
    if (check_pose) {
        /* the rest of the health check, on the leg lengths of the law's
         * generated call (computed here if the law stopped before it): a pose
         * outside the workspace is lost, and if re-initialized, the law runs
         * again at the new estimate */
        double *s = c->work + W_SX;
        const double *in[1] = {xn};
        double *out[1] = {s};
        const int have_legs = legs_known || call_generated(c, stewart_leg_lengths, 1, in, 1, out) == 0;
        if (!(have_legs && plausible_pose(xn, s)) &&
            reinit_or_lose(c, tu, y, legs_usable, x, p, &sm)) {
            memcpy(xn, x, sizeof(double) * NE);
            st = apply_law(c, tu, xn, yh, q_des, qd_des, qdd_des, servo_use, duties, &sm,
                           &legs_known);
        }
    }
    if (st == STEWART_ERR_NUMERIC) {
        lose(c, sm.k);
        return fail(c, forces, duties, conclude(c, sm.happened | HAPPENED(st)));
    }
    /* commit the estimate (also when the law failed: the estimator ran) and
     * the governor's pose */
    memcpy(c->x, x, sizeof c->x);
    memcpy(c->x_now, xn, sizeof c->x_now);
    c->horizon_time = sm.horizon;
    if (c->drive == STEWART_DRIVE_STAGE_GOVERNED || c->drive == STEWART_DRIVE_STAGE_SERVO) {
        memcpy(c->governor, c->work + W_GOV, sizeof c->governor);
        c->governor_started = 1;
    }
    if (!sm.hold_p) {
        commit_covariance(c, tu, p);
        /* the next prediction's factor, unless p is a re-initialization's P0 */
        c->work[W_FACTORED] = (pd && !sm.reinit) ? 1.0 : 0.0;
    }
    c->started = 1;
    c->lost = sm.lost;
    c->no_leg_samples = sm.no_leg;
    c->contradicted = sm.contradicted;
    c->counters[3 * NY] += sm.reinit;
    if (tu->disturbance && !sm.lost && !sm.reinit) { /* a leg under half its force */
        int weak = c->weak_hold > 0;                 /* or e restarted from a declaration */
        for (int l = 0; l < NEF; ++l) weak |= xn[EFF + l] < STEWART_LEG_WEAK_EFFECTIVENESS;
        if (weak) sm.happened |= HAPPENED(STEWART_ERR_LEG_WEAK);
    }
    if (c->weak_hold > 0) c->weak_hold--;
    if (st) {
        sm.happened |= HAPPENED(st);
        return fail(c, forces, duties, conclude(c, sm.happened));
    }
    memcpy(c->forces, c->work + W_F, sizeof c->forces);
    memcpy(c->accel, c->work + W_A, sizeof c->accel);
    c->have_forces = 1;
    st = conclude(c, sm.happened);
    if (st == STEWART_OK) c->steps++;
    memcpy(forces, c->forces, sizeof c->forces);
    if (duties) {
        memcpy(c->drive_effort, c->work + W_EFFORT, sizeof c->drive_effort);
        memcpy(duties, c->work + W_DUTY, sizeof(double) * NL);
    }
    return st;
}

int32_t stewart_controller_step(stewart_controller *c, const double y[12], const double q_des[6],
                                const double qd_des[6], const double qdd_des[6],
                                double forces[6])
{
    return step_sample(c, y, q_des, qd_des, qdd_des, forces, NULL);
}

int32_t stewart_controller_step_duty(stewart_controller *c, const double y[12],
                                     const double q_des[6], const double qd_des[6],
                                     const double qdd_des[6], double forces[6], double duties[6])
{
    const int32_t st = check_ctrl(c);
    if (st) return fail(NULL, forces, duties, st);
    if (!forces || !duties)
        return fail(c, forces, duties, conclude(c, HAPPENED(STEWART_ERR_NULL_POINTER)));
    if (c->drive == STEWART_DRIVE_STAGE_NONE)
        return fail(c, forces, duties, conclude(c, HAPPENED(STEWART_ERR_BAD_MODE)));
    return step_sample(c, y, q_des, qd_des, qdd_des, forces, duties);
}

const char *stewart_status_message(int32_t status)
{
    static const char *const messages[STEWART_N_STATUS] = STEWART_STATUS_MESSAGES;
    return status >= 0 && status < STEWART_N_STATUS ? messages[status] : "unknown status code";
}
