/* The controller library's private definitions, shared by its three files:
 * api.c (the API: init, modes, read-outs, the step's sequence), ekf.c (the
 * estimator: screening, channel tests, prediction, update, restarts) and law.c
 * (feedback linearization with LQR, the governor, the drive stage). Not
 * installed; the functions shared between the files are hidden in the
 * shared library (sc_: stewart controller). */
#ifndef STEWART_CONTROLLER_INTERNAL_H
#define STEWART_CONTROLLER_INTERNAL_H

#include <stewart/stewart_controller.h>

#include <math.h>
#include <string.h>

#include "stewart_ctrl_model.h"   /* the generated functions the controller calls:
                                      private to the library, and all it links */
#include "stewart_sensors.h"   /* generated sensor model: the ADC's step */
#include "linalg.h"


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

/* The controller's work memory: the public struct's `work`, an array of
 * STEWART_CTRL_WORK_DOUBLES doubles, seen through this struct of doubles (no
 * padding; a double's alignment). cov_slot, chol and the two flags are kept
 * from one step to the next; the rest is one step's scratch, meaningless
 * between calls. */
typedef struct sc_work {
    /* kept between steps */
    double cov_slot[NEE];      /* one of the two covariance slots, NE x NE (c->P the other: cov_in_slot) */
    double chol[NEE];          /* the Cholesky factor of the committed covariance (n x n, n
                                  estimated) that the last health check left: the next
                                  prediction's P = L L^T while `factored` */
    /* one step's scratch: matrices */
    double fg[NX * NE];        /* [F G], the top 12 rows of Phi at the estimate's height */
    double fg_l[NX * NE];      /* T = [F G] L (12 x 18), L the factor of P */
    double q_xx[NX * NX];      /* Q_xx (12 x 12) at the estimate's height: lower triangle */
    double q_walk[NR * NR];    /* Q of the random walks (d, e, b; 15 x 15): lower triangle */
    /* one step's scratch: vectors */
    double x_step[NE];         /* the step's estimate, at the horizon */
    double x_pred[NE];         /* predicted state */
    double y_pred[NY];         /* predicted measurement */
    double h_nz[STEWART_MEAS_JAC_NNZ];   /* the Jacobian's non-zeros at the prediction */
    double nu0[NY];            /* innovations at the prediction */
    double tmp[NE];            /* scratch */
    double mass[NQ * NQ];      /* mass matrix (saturated forces only) */
    double bias_forces[NQ];    /* bias forces (likewise) */
    double jac[NQ * NQ];       /* leg Jacobian J */
    double jac_t[NQ * NQ];     /* J^T, its LU factors */
    double jac_inv_t[NQ * NQ]; /* J^-T */
    double tau[NQ];            /* generalized force */
    double forces[NL];         /* forces commanded, F_des / (1 + e_hat) */
    double u[NQ];              /* virtual input u */
    double accel[NQ];          /* acceleration */
    double err[NX];            /* state error */
    double legs[NL];           /* leg lengths */
    double legs_at_x[NL];      /* leg lengths at the estimate, from the law's call */
    double ref[3 * NQ];        /* the reference tracked: q, qd, qdd */
    double fk_out[8];          /* fk outputs (4) */
    double gov[NQ];            /* the governor's pose after this step */
    double gov_err[NQ];        /* reference minus governor pose */
    double s_dot[NL];          /* leg speeds */
    double s_ddot[NL];         /* leg accelerations */
    double jdot_qd[NL];        /* Jdot qd */
    double duty[NL];           /* duties */
    double effort[NL];         /* their motor force per unit e */
    double x_now[NE];          /* the current estimate: the step's x predicted forward */
    double y_horizon[NY];      /* the readings fused this step, taken at the horizon */
    /* kept between steps: 1.0 or 0.0 (doubles: the memory is an array of doubles) */
    double factored;           /* 1.0: chol is the factor of the committed covariance */
    double cov_in_slot;        /* 1.0: the committed covariance is cov_slot, the step's c->P; else the reverse */
} sc_work;
/* it fits the public work memory, and is doubles through and through */
typedef char check_work_fits_[(sizeof(sc_work) <= sizeof(double) * STEWART_CTRL_WORK_DOUBLES &&
                               sizeof(sc_work) % sizeof(double) == 0) ? 1 : -1];

static inline sc_work *sc_work_of(stewart_controller *c)
{
    return (sc_work *)(void *)c->work;
}

static inline const sc_work *sc_work_of_const(const stewart_controller *c)
{
    return (const sc_work *)(const void *)c->work;
}

/* what happened in a step: one bit per status code */
#define HAPPENED(code) (1u << (code))

static inline int call_generated(stewart_controller *c,
                          int (*f)(const casadi_real **, casadi_real **, casadi_int *,
                                   casadi_real *, int),
                          int n_in, const double *const *in, int n_out, double *const *out)
{
    for (int i = 0; i < n_in; ++i) c->work_arg[i] = in[i];
    for (int i = 0; i < n_out; ++i) c->work_res[i] = out[i];
    return f(c->work_arg, c->work_res, c->work_iw, c->work_w, 0);
}

/* The states the mode estimates: (xi, d), or xi alone (d then stays 0, and
 * so do its covariance entries). */
static inline int n_estimated(const tuning *tu)
{
    return tu->disturbance ? NE : NX;
}

/* The two covariance slots: the committed covariance (with d: in
 * sl_sym_downdate's layout, columns 0..5 whole, the others' lower part, as the
 * step left it; without d: both triangles of the 12 x 12 block) and the one a
 * step computes into, which its commit makes the committed one (no copy). */
static inline const double *committed_cov(const stewart_controller *c)
{
    return sc_work_of_const(c)->cov_in_slot == 1.0 ? sc_work_of_const(c)->cov_slot : c->P;
}

static inline double *step_cov(stewart_controller *c)
{
    return sc_work_of(c)->cov_in_slot == 1.0 ? c->P : sc_work_of(c)->cov_slot;
}

/* Where z lies among the scheduled heights: the interval's index i and the
 * weight w of the next height (0 at and beyond the ends, one height: i = 0),
 * as runtime_py/controller.py `_interpolate`. */
static inline void schedule_point(const tuning *tu, double z, int *index, double *weight)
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

/* the pose channels: the legs and the Euler angles */
enum { NP = NL + 3 };

/* The estimator's bookkeeping of one sample, committed with the estimate. */
typedef struct sample {
    unsigned happened;           /* one bit per status code */
    int no_leg, contradicted, lost, reinit, hold_p;
    uint32_t k, horizon;         /* this step's sample; the one the estimate x stands at */
    int legs_usable;             /* this step's six legs are usable: for (re)starts */
    int check_pose;              /* the estimate's pose is to be checked at the law's leg lengths */
    int pd;                      /* the health check factored p (work->chol), positive definite */
    int servo_use[NL];           /* legs the EKF accepted this sample */
} sample;

/* the modes' tables (api.c), indexed by stewart_controller.mode */
extern const tuning sc_tunings[3];

/* ekf.c: the estimator */
int sc_covariance_pd(stewart_controller *c, const tuning *tu, const double *p);
void sc_commit_covariance(stewart_controller *c, const tuning *tu, const double *p);
int sc_plausible_pose(const double *x, const double *s);
void sc_begin_sample(stewart_controller *c, const double *y, sample *sm);
int sc_estimate(stewart_controller *c, const tuning *tu, const double *y, sample *sm);
void sc_lose(stewart_controller *c, uint32_t k);
int sc_reinit_or_lose(stewart_controller *c, const tuning *tu, const double *y,
                      int legs_usable, double *x, double *p, sample *sm);

/* law.c: the law and the drive stage */
stewart_status sc_apply_law(stewart_controller *c, const tuning *tu, const double *x,
                            const double *y, const double *q_des, const double *qd_des,
                            const double *qdd_des, const int *servo_use, const double *duties,
                            sample *sm, int *legs_known);

#endif /* STEWART_CONTROLLER_INTERNAL_H */
