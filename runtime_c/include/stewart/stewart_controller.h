/* Stewart platform controller: EKF + feedback-linearizing LQR, allocation-free.
 *
 * One controller lives in memory the caller provides (a C variable, or a
 * LabVIEW array of DBL of the size stewart_controller_size gives); several
 * may coexist. No function allocates, recurses, or touches global mutable
 * state, so calls on different controllers may run in parallel.
 *
 * Units are SI. Arrays are flat double arrays (sizes from stewart_params.h):
 *   y        [STEWART_NY]     measurement: leg lengths s_1..s_6 (m), Euler angles
 *                             phi, theta, psi (rad, ZYX), body rates omega_p (rad/s)
 *   q_des    [STEWART_NQ]     desired pose (x, y, z in m; phi, theta, psi in rad)
 *   qd_des   [STEWART_NQ]     its rate; qdd_des [STEWART_NQ] its second derivative
 *   forces   [STEWART_NLEG]   leg forces, N, positive pushing the legs apart
 *   duties   [STEWART_NLEG]   PWM duties in [-1, 1] of legs driven by duty
 *                             (P16 + L298N), positive extending
 *   xi_hat   [STEWART_NX]     state estimate (q, qdot)
 *   d_hat    [STEWART_NQ]     disturbance estimate (m/s^2, rad/s^2)
 *   e_hat    [STEWART_NEF]    leg effectiveness estimate
 *   b_hat    [STEWART_NB]     gyro bias estimate (rad/s: the body rates read omega_p + b)
 *   P        [STEWART_NX * STEWART_NX]  covariance of xi_hat, column-major
 *
 * Every function but stewart_status_message (which decodes one) returns a
 * stewart_status: STEWART_OK, an error (0 < status < STEWART_WARN_FIRST:
 * nothing done, or the fallback forces) or a warning (the forces computed).
 * Whatever the status, stewart_controller_step writes finite forces (unless
 * `forces` itself is NULL): see the status list for what the controller does
 * with each kind of bad input.
 *
 * Include it as <stewart/stewart_controller.h>; the generated
 * <stewart/stewart_params.h> and <stewart/stewart_contracts.h> are installed
 * beside it.
 */
#ifndef STEWART_CONTROLLER_H
#define STEWART_CONTROLLER_H

#include <stddef.h>
#include <stdint.h>

/* generated: dimensions, limits, gains, work sizes (plain C: no model functions) */
#include <stewart/stewart_params.h>

#ifdef __cplusplus
extern "C" {
#endif

/* The API's major version, the soname's (libstewart_controller.so.7); 7: every
 * function returns stewart_status, the codes renumbered in severity order and
 * the handled conditions named STEWART_WARN_*, STEWART_ERR_BAD_ARGUMENT (the
 * history: runtime_c/README.md). */
#define STEWART_CONTROLLER_API_VERSION 7

/* The library's functions; everything else in it is hidden (-fvisibility=hidden). */
#if defined(__GNUC__)
#define STEWART_API __attribute__((visibility("default")))
#else
#define STEWART_API
#endif

/* The status codes (stewart_status), their severity order and messages, the
 * plausibility limits of a measurement channel and the constants of the
 * stuck, drift, observability and leg-effectiveness tests: the generated
 * contract (modelgen/contracts/). */
#include <stewart/stewart_contracts.h>

/* stewart_status is returned where LabVIEW and ctypes read an int32. */
typedef char stewart_check_status_size_[sizeof(stewart_status) == sizeof(int32_t) ? 1 : -1];

/* Fallback forces: the last good forces of this controller; before its first
 * good step, the forces that hold the platform at rest at the home pose
 * (STEWART_HOME_HOLDING_FORCES). */

/* The controller's mode (stewart_controller_init). The default: the physically
 * derived EKF with the disturbance estimate (R from the sensor noise, Q from a
 * leg-force error, Phi of the platform's linearization scheduled over the
 * height), innovation gating, feed-forward of qdd_des and of the disturbance,
 * prediction with the acceleration of the applied (saturated) forces. The
 * paper's: its LQR weights and EKF numbers, no feed-forward, no disturbance
 * estimate, no gate, prediction with the virtual input u (channels that are
 * NaN or implausible are still dropped). */
typedef enum stewart_mode {
    STEWART_MODE_DEFAULT = 0,    /* the physically derived EKF, disturbance estimate, gate */
    STEWART_MODE_PAPER = 1       /* the paper's law and EKF */
} stewart_mode;

/* How forces become duties on legs driven by duty (the P16 + L298N model of
 * modelgen/drive.py, the generated stewart_duty_for_force), set by
 * stewart_controller_set_drive; init sets STEWART_DRIVE_STAGE_NONE. With
 * s_dot = J qd_hat the leg speeds at the estimate and a the acceleration the
 * law's saturated forces give (the one the next prediction uses), duty =
 * duty_for_force(F, s_dot, s_ddot). The governor: the pose the law tracks
 * moves towards the (screened) reference at most at the leg speed
 * STEWART_GOVERNOR_LEG_SPEED (max over the legs of |J (q_ref - q_gov)| / dt,
 * J at q_gov), with that velocity and zero acceleration, and equals the
 * reference (its velocity and acceleration too) once the reference is
 * reachable within one sample; it starts at the estimate's pose, and init,
 * reset and set_drive restart it. The servo: duty += STEWART_LEG_SERVO_GAIN
 * (s(q_gov) - y_leg) for each leg whose reading the EKF accepted this sample,
 * then clipped to [-1, 1]. With any drive stage, the disturbance block of the
 * default mode's process noise Q (rows and columns 12..17) is
 * STEWART_EKF_DRIVEN_DISTURBANCE_VARIANCE times the identity: a faster random
 * walk, d also takes up the drive's model error. */
typedef enum stewart_drive_stage {
    STEWART_DRIVE_STAGE_NONE = 0,        /* ideal force-source legs: no duties */
    STEWART_DRIVE_STAGE_STATIC = 1,      /* s_ddot = 0: the static force map alone */
    STEWART_DRIVE_STAGE_FEEDFORWARD = 2, /* s_ddot = J a + Jdot qd_hat: rotor inertia fed forward */
    STEWART_DRIVE_STAGE_GOVERNED = 3,    /* feed-forward, and the reference governor */
    STEWART_DRIVE_STAGE_SERVO = 4        /* governed, plus a position loop per leg (potentiometers) */
} stewart_drive_stage;

/* Length of stewart_controller_counters' array: per channel of y, how many
 * samples it was accepted [0, 12), rejected as NaN or implausible [12, 24)
 * and gated [24, 36); then the number of re-initializations [36]. */
#define STEWART_COUNTERS (3 * STEWART_NY + 1)

/* Work memory: STEWART_CTRL_WORK_{ARG,RES,IW,W} (the generated functions') come
 * from stewart_params.h; this is the controller's own (its covariance slot,
 * the Cholesky factor it carries to the next step, and the scratch of its
 * linear algebra; checked at compile time). */
#define STEWART_CTRL_WORK_DOUBLES (8 * STEWART_NE * STEWART_NE)

/* Delayed fusion (PX4 EKF2's fusion horizon): each reading is stamped with
 * the sample it was taken (the step's sample minus its group's age) and kept
 * in a ring buffer of STEWART_LATENCY_BUFFER_SAMPLES samples, with the
 * acceleration applied after each sample. The EKF's estimate (x, P) stands at
 * the horizon, STEWART_FUSION_HORIZON_SAMPLES behind the step's sample: each
 * step it predicts to the next sample and fuses the readings taken there;
 * the law acts on the horizon's mean predicted forward through the buffered
 * accelerations, each step linearized about the estimate the law computed
 * that acceleration at (the mean step there plus Phi times the difference:
 * the same forces move a different state differently). The read-outs of
 * xi_hat, d_hat, e_hat and b_hat give that current estimate; the covariances
 * are the horizon's. After a start or a re-initialization the horizon waits
 * at that sample until it lies the horizon behind. With a horizon of 0 this
 * is the filter without latency. */
typedef char stewart_check_latency_buffer_[
    (STEWART_LATENCY_BUFFER_SAMPLES > STEWART_FUSION_HORIZON_SAMPLES &&
     (STEWART_LATENCY_BUFFER_SAMPLES & (STEWART_LATENCY_BUFFER_SAMPLES - 1)) == 0) ? 1 : -1];

/* The controller. Its fields are private: read it through the functions below. */
typedef struct stewart_controller {
    uint32_t magic;              /* set by init; guards against uninitialized memory */
    int32_t mode;                /* stewart_mode */
    int32_t feedforward;         /* 1: u = qdd_des - K (xi_hat - xi_des) - d_hat */
    int32_t drive;               /* stewart_drive_stage */
    int32_t governor_started;    /* governor holds the governed pose */
    int32_t started;             /* the estimate has been initialized from a measurement */
    int32_t lost;                /* the estimate is lost: re-initialize at the next chance */
    int32_t have_forces;         /* forces holds the output of a good step */
    int32_t have_hold;           /* hold is a valid reference pose */
    int32_t no_leg_samples;      /* consecutive samples without an accepted leg length */
    int32_t contradicted;        /* consecutive samples with six usable legs, two or more gated */
    int32_t gyro_gated[STEWART_NB];  /* consecutive samples each body-rate channel was gated */
    int32_t weak_run;            /* consecutive EKF cycles with a leg declared weak, e still */
    double weak_start[STEWART_NEF];  /* e_hat at that run's start */
    int32_t weak_hold;           /* commits a restarted e's declaration still stands */
    int32_t surprise_n;          /* EKF cycles held in surprise_nis */
    double nis_mean;             /* the NIS's running mean */
    double surprise_nis[STEWART_EFFECTIVENESS_SURPRISE_CYCLES];  /* those cycles' NIS, oldest first */
    uint32_t steps;              /* step calls that returned STEWART_OK */
    uint32_t conditions;         /* the last step's conditions: bit 1 << code */
    int32_t stuck_window[STEWART_NY];  /* each channel's stuck window, 0: test off */
    int32_t stuck_have[STEWART_NY];    /* stuck_last holds a reading */
    int32_t stuck_repeats[STEWART_NY]; /* readings in a row equal to the one before */
    int32_t isolated[STEWART_NY];      /* left out by the stuck test */
    int32_t readmit_clean[STEWART_NY]; /* isolated: samples in a row with a short run */
    int32_t isolations[STEWART_NY];    /* how often each channel was isolated */
    double stuck_last[STEWART_NY];     /* each channel's last usable reading */
    double stuck_sigma[STEWART_NY];    /* each channel's noise std (its window's) */
    double drift_high[STEWART_NY];     /* the drift test's parity sums g+ */
    double drift_low[STEWART_NY];      /* and g- */
    double drift_readmit_high[STEWART_NY];  /* drifting: the re-admission sums g+ */
    double drift_readmit_low[STEWART_NY];   /* and g- */
    int32_t drifting[STEWART_NY];      /* left out by the drift test */
    int32_t drift_clean[STEWART_NY];   /* drifting: EKF cycles in a row with both sums <= H / 2 */
    int32_t counters[STEWART_COUNTERS];  /* stewart_controller_counters' */
    int32_t ages[2];             /* the legs' and the IMU's readings are this many samples old */
    uint32_t sample;             /* the next step's sample index (wraps) */
    uint32_t horizon_time;       /* the sample x, P stand at */
    int32_t late[STEWART_NY];    /* per channel: readings refused as older than the horizon */
    double x[STEWART_NE];        /* estimate (xi_hat, d_hat, e_hat, b_hat) at the horizon */
    double x_now[STEWART_NE];    /* the current estimate: x predicted forward */
    /* the ring buffer of delayed fusion, slot = sample mod STEWART_LATENCY_BUFFER_SAMPLES */
    double ring_y[STEWART_LATENCY_BUFFER_SAMPLES * STEWART_NY];       /* readings, by the sample taken */
    int32_t ring_use[STEWART_LATENCY_BUFFER_SAMPLES * STEWART_NY];    /* 1 fused, 2 screened but isolated */
    double ring_accel[STEWART_LATENCY_BUFFER_SAMPLES * STEWART_NQ];   /* the acceleration applied after */
    double ring_law[STEWART_LATENCY_BUFFER_SAMPLES * STEWART_NE];     /* the estimate each came from */
    double ring_force[STEWART_LATENCY_BUFFER_SAMPLES * STEWART_NLEG]; /* the forces commanded after */
    double drive_effort[STEWART_NLEG];  /* drive stage: motor force per unit e of the last duties */
    double P[STEWART_NE * STEWART_NE];  /* the estimator's covariance at the horizon */
    double accel[STEWART_NQ];    /* acceleration the next prediction uses */
    double forces[STEWART_NLEG]; /* last good forces */
    double hold[STEWART_NQ];     /* last valid reference pose */
    double governor[STEWART_NQ]; /* the pose the governed reference has reached */
    /* work memory: the generated functions' scratch of one call, and the
     * controller's own (its layout: the private struct of src/controller/internal.h) */
    double work_w[STEWART_CTRL_WORK_W];            /* the generated functions' doubles */
    double work[STEWART_CTRL_WORK_DOUBLES];        /* covariance slot, Cholesky factor, scratch */
    const double *work_arg[STEWART_CTRL_WORK_ARG]; /* their arguments (set in each call) */
    double *work_res[STEWART_CTRL_WORK_RES];       /* their results (set in each call) */
    int work_iw[STEWART_CTRL_WORK_IW > 0 ? STEWART_CTRL_WORK_IW : 1];  /* casadi_int is int */
} stewart_controller;

/* ---- set-up ---------------------------------------------------------------- */

/* The API version the library was built with (STEWART_CONTROLLER_API_VERSION). */
STEWART_API stewart_status stewart_controller_api_version(int32_t *version);

/* The sha256 of the parameter file the library was generated from
 * (STEWART_PARAMS_SHA256): 64 lowercase hex digits and a NUL into `out`, which
 * holds `size` >= 65 chars (else STEWART_ERR_MEMORY, and nothing is written). */
STEWART_API stewart_status stewart_controller_params_sha256(char *out, int32_t size);

/* The memory one controller needs: in bytes, and in doubles (the length of a
 * LabVIEW DBL array). Either pointer may be NULL, not both. */
STEWART_API stewart_status stewart_controller_size(int32_t *bytes, int32_t *doubles);

/* Set up a controller in `memory` (`size` bytes, aligned for double) in the
 * given mode (stewart_mode). It then waits for its first measurement. */
STEWART_API stewart_status stewart_controller_init(void *memory, int32_t size, int32_t mode);

/* Forget the estimate: the next step initializes from its measurement again. */
STEWART_API stewart_status stewart_controller_reset(stewart_controller *ctrl);

/* Turn the acceleration feed-forward on (1) or off (0); init sets it on in
 * the default mode and off in the paper's. */
STEWART_API stewart_status stewart_controller_set_feedforward(stewart_controller *ctrl,
                                                              int32_t enabled);

/* The drive stage (stewart_drive_stage; else STEWART_ERR_BAD_MODE and nothing
 * changes); it restarts the governor. */
STEWART_API stewart_status stewart_controller_set_drive(stewart_controller *ctrl, int32_t stage);

/* Replace the estimate and its covariance (an external initialization, or a
 * known pose at start-up); the disturbance, effectiveness and gyro bias
 * estimates restart at 0 with their initial variances. Both must be finite
 * (else STEWART_ERR_NUMERIC), P exactly symmetric and positive definite, and
 * the pose inside the workspace (every leg within its limits and
 * STEWART_LEG_LENGTH_MARGIN, tilt within STEWART_MAX_TILT_ANGLE) (else
 * STEWART_ERR_BAD_ARGUMENT); on an error nothing changes. The controller
 * counts as started afterwards. */
STEWART_API stewart_status stewart_controller_set_estimate(stewart_controller *ctrl,
                                                           const double xi_hat[STEWART_NX],
                                                           const double P[STEWART_NX * STEWART_NX]);

/* The age in samples of the readings of the following steps, per sensor
 * group: the leg lengths (y[0..5]) and the IMU (y[6..11]); init and reset
 * set the configured latencies (STEWART_LEGS_LATENCY_SAMPLES,
 * STEWART_IMU_LATENCY_SAMPLES). A negative age: STEWART_ERR_BAD_ARGUMENT,
 * nothing changes. An age above STEWART_FUSION_HORIZON_SAMPLES is accepted
 * here; the step then refuses that group (STEWART_WARN_MEASUREMENT_LATE). */
STEWART_API stewart_status stewart_controller_set_measurement_ages(stewart_controller *ctrl,
                                                                   int32_t legs_age,
                                                                   int32_t imu_age);

/* ---- the step ---------------------------------------------------------------- */

/* One sample: screen the twelve channels of y and the reference; EKF
 * prediction and the update one usable, ungated channel at a time (on the
 * first call, after reset, or when the estimate is lost: forward kinematics
 * of the leg lengths, at rest, with the initial covariance); then
 * u = qdd_des - K (xi_hat - xi_des) - d_hat (qdd_des only with feed-forward),
 * F = J^-T (M u + h) at the estimate, saturated to the force limits. Writes
 * the six leg forces to `forces`; see the status list. With a drive stage it
 * is stewart_controller_step_duty without the duties (the governed stage's
 * governor still shapes the reference). */
STEWART_API stewart_status stewart_controller_step(stewart_controller *ctrl,
                                                   const double y[STEWART_NY],
                                                   const double q_des[STEWART_NQ],
                                                   const double qd_des[STEWART_NQ],
                                                   const double qdd_des[STEWART_NQ],
                                                   double forces[STEWART_NLEG]);

/* One sample on legs driven by duty: stewart_controller_step (in the governed
 * stage on the governed reference), then the duties of the new forces
 * (stewart_drive_stage). Writes the forces and the six duties, always finite
 * and in [-1, 1]; whenever the forces are the fallback forces the duties are
 * 0 (the legs then hold by their friction). Without a drive stage:
 * STEWART_ERR_BAD_MODE, nothing changed. */
STEWART_API stewart_status stewart_controller_step_duty(stewart_controller *ctrl,
                                                        const double y[STEWART_NY],
                                                        const double q_des[STEWART_NQ],
                                                        const double qd_des[STEWART_NQ],
                                                        const double qdd_des[STEWART_NQ],
                                                        double forces[STEWART_NLEG],
                                                        double duties[STEWART_NLEG]);

/* The conditions of the last step call on this controller (0 after init and
 * reset): bit (1u << code) for every status code that happened in it; its
 * status is the lowest bit set (the codes are numbered in severity order).
 * STEWART_ERR_NULL_POINTER and STEWART_ERR_BAD_MODE, the step's argument
 * errors, come alone; a call refused with STEWART_ERR_NOT_INITIALIZED
 * records nothing. */
STEWART_API stewart_status stewart_controller_conditions(const stewart_controller *ctrl,
                                                         uint32_t *mask);

/* ---- read-outs (the current estimate; the covariances are the horizon's) ------ */

/* xi_hat: the state estimate (q, qdot) */
STEWART_API stewart_status stewart_controller_estimate(const stewart_controller *ctrl,
                                                       double xi_hat[STEWART_NX]);
/* the covariance of xi_hat: the 12 x 12 block of the estimator's */
STEWART_API stewart_status stewart_controller_covariance(const stewart_controller *ctrl,
                                                         double P[STEWART_NX * STEWART_NX]);
/* the estimator's whole covariance of (xi_hat, d_hat, e_hat, b_hat) */
STEWART_API stewart_status stewart_controller_estimator_covariance(
    const stewart_controller *ctrl, double P[STEWART_NE * STEWART_NE]);
/* the last good forces (the fallback forces) */
STEWART_API stewart_status stewart_controller_forces(const stewart_controller *ctrl,
                                                     double forces[STEWART_NLEG]);
/* d_hat: generalized accelerations the model misses (m/s^2, rad/s^2) */
STEWART_API stewart_status stewart_controller_disturbance(const stewart_controller *ctrl,
                                                          double d_hat[STEWART_NQ]);
/* b_hat: the gyro bias (rad/s; 0 in the paper's mode) */
STEWART_API stewart_status stewart_controller_gyro_bias(const stewart_controller *ctrl,
                                                        double b_hat[STEWART_NB]);
/* e_hat: leg i delivers (1 + e_hat_i) times the force commanded (0 in the paper's mode) */
STEWART_API stewart_status stewart_controller_leg_effectiveness(const stewart_controller *ctrl,
                                                                double e_hat[STEWART_NEF]);
/* per channel accepted, rejected, gated; then the re-initializations (STEWART_COUNTERS) */
STEWART_API stewart_status stewart_controller_counters(const stewart_controller *ctrl,
                                                       int32_t counters[STEWART_COUNTERS]);
/* per channel of y, how often the stuck or the drift test isolated it (since init or reset) */
STEWART_API stewart_status stewart_controller_isolations(const stewart_controller *ctrl,
                                                         int32_t isolations[STEWART_NY]);
/* per channel of y, readings refused as older than the fusion horizon (since init or reset) */
STEWART_API stewart_status stewart_controller_late_counters(const stewart_controller *ctrl,
                                                            int32_t late[STEWART_NY]);

/* A short English description of a status code, "unknown status code" for a
 * number that is none (never NULL). */
STEWART_API const char *stewart_status_message(int32_t status);

#ifdef __cplusplus
}
#endif

#endif /* STEWART_CONTROLLER_H */
