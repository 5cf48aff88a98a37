/* Stewart platform controller: EKF + feedback-linearizing LQR, allocation-free.
 *
 * One controller lives in memory the caller provides (a C variable, or a
 * LabVIEW array of DBL of the size stewart_controller_size gives); several
 * may coexist. No function allocates, recurses, or touches global mutable
 * state, so calls on different controllers may run in parallel.
 *
 * Units are SI. Arrays are flat double arrays:
 *   y        (12) measurement: leg lengths s_1..s_6 (m), Euler angles
 *                 phi, theta, psi (rad, ZYX), body rates omega_p (rad/s)
 *   q_des    (6)  desired pose (x, y, z in m; phi, theta, psi in rad)
 *   qd_des   (6)  its rate, qdd_des (6) its second derivative
 *   forces   (6)  leg forces, N, positive pushing the legs apart
 *   duties   (6)  PWM duties in [-1, 1] of legs driven by duty (P16 + L298N),
 *                 positive extending
 *   xi_hat   (12) state estimate (q, qdot); d_hat (6) disturbance estimate;
 *                 b_hat (3) gyro bias estimate (rad/s: the body rates read omega_p + b)
 *   P        (144) its covariance, column-major 12 x 12
 *
 * Every function but stewart_status_message (which decodes one) returns a
 * stewart_status. Whatever the status, stewart_controller_step writes finite
 * forces (unless `forces` itself is NULL): see the status list for what the
 * controller does with each kind of bad input.
 *
 * Include it as <stewart/stewart_controller.h>; the generated
 * <stewart/stewart_params.h> is installed beside it.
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

/* 2: stewart_controller_params_sha256; the header no longer includes stewart.h
 * 3: fault-tolerant estimation: channels dropped one at a time, innovation
 *    gating, re-initialization, the disturbance estimate (offset-free
 *    tracking), reference checks; statuses 12 and 13; counters, disturbance,
 *    estimator covariance read-outs
 * 4: the drive stage (P16 legs driven by duty): stewart_controller_set_drive,
 *    stewart_controller_step_duty, the governor's state in the struct (its
 *    size changed, hence a new major version)
 * 5: gyro bias estimation: the estimator state (xi, d, b) has 21 entries,
 *    stewart_controller_gyro_bias, stewart_controller_estimator_covariance
 *    21 x 21; stewart_controller_conditions, the step's conditions as a
 *    bitmask (the struct's size changed)
 * 6: delayed fusion: the EKF fuses at the horizon t - STEWART_FUSION_HORIZON_SAMPLES
 *    from a ring buffer of readings stamped with the sample they were taken;
 *    stewart_controller_set_measurement_ages, stewart_controller_late_counters,
 *    status 17 STEWART_WARN_MEASUREMENT_LATE; the stuck test:
 *    stewart_controller_isolations, statuses 14 STEWART_WARN_CHANNEL_ISOLATED
 *    and 15 STEWART_ERR_UNOBSERVABLE; the drift test (STEWART_DRIFT_*), whose
 *    isolations are the stuck test's (14); leg effectiveness estimation: the
 *    estimator state (xi, d, e, b) has 27 entries (e the legs' effectiveness
 *    errors, before the gyro bias), stewart_controller_leg_effectiveness, the
 *    estimator covariance 27 x 27; the law commands F / (1 + e_hat) (ideal
 *    legs; with a drive stage the duty is divided by 1 + e_hat instead, e
 *    scaling the duty's effect); status 16
 *    STEWART_ERR_LEG_WEAK (the struct's size changed) */
#define STEWART_CONTROLLER_API_VERSION 6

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

/* Fallback forces: the last good forces of this controller; before its first
 * good step, the forces that hold the platform at rest at the home pose
 * (STEWART_HOME_HOLDING_FORCES). */

typedef enum stewart_mode {
    /* physically derived EKF with the disturbance estimate (R from the sensor
     * noise, Q from a leg-force error, Phi of the platform's linearization
     * scheduled over the height), innovation gating, feed-forward of qdd_des
     * and of the disturbance, prediction with the acceleration of the applied
     * (saturated) forces */
    STEWART_MODE_DEFAULT = 0,
    /* the paper's law: its LQR weights and EKF numbers, no feed-forward, no
     * disturbance estimate, no gate, prediction with the virtual input u
     * (channels that are NaN or implausible are still dropped) */
    STEWART_MODE_PAPER = 1
} stewart_mode;

/* How forces become duties on legs driven by duty (the P16 + L298N model of
 * modelgen/drive.py, the generated stewart_duty_for_force), set by
 * stewart_controller_set_drive; init sets STEWART_DRIVE_STAGE_NONE. With
 * s_dot = J qd_hat the leg speeds at the estimate and a the acceleration the
 * law's saturated forces give (the one the next prediction uses):
 *   duty = duty_for_force(F, s_dot, s_ddot) with */
typedef enum stewart_drive_stage {
    /* ideal force-source legs: no duties (stewart_controller_step_duty refuses) */
    STEWART_DRIVE_STAGE_NONE = 0,
    /* s_ddot = 0: the static force map alone */
    STEWART_DRIVE_STAGE_STATIC = 1,
    /* s_ddot = J a + Jdot qd_hat: the rotor's inertia, reflected through the
     * gear, fed forward */
    STEWART_DRIVE_STAGE_FEEDFORWARD = 2,
    /* feed-forward, and the reference governor before the law: the pose the
     * law tracks moves towards the (screened) reference at most at the leg
     * speed STEWART_GOVERNOR_LEG_SPEED (max over the legs of
     * |J (q_ref - q_gov)| / dt, J at q_gov), with that velocity and zero
     * acceleration, and equals the reference (its velocity and acceleration
     * too) once the reference is reachable within one sample. The governor
     * starts at the estimate's pose; init, reset and set_drive restart it. */
    STEWART_DRIVE_STAGE_GOVERNED = 3,
    /* governed, plus a per-leg position loop on the potentiometers (the
     * default of the simulation with P16 legs): duty += STEWART_LEG_SERVO_GAIN
     * (s(q_gov) - y_leg) for each leg whose reading the EKF accepted this
     * sample, then clipped to [-1, 1]. */
    STEWART_DRIVE_STAGE_SERVO = 4
} stewart_drive_stage;
/* With any drive stage, the disturbance block of the default mode's process
 * noise Q (rows and columns 12..17) is STEWART_EKF_DRIVEN_DISTURBANCE_VARIANCE
 * times the identity: a faster random walk, d also takes up the drive's model
 * error. */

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
 * the same forces move a different state differently) (the read-outs of xi_hat, d_hat, b_hat give that current
 * estimate; the covariances are the horizon's). After a start or a
 * re-initialization the horizon waits at that sample until it lies the
 * horizon behind. With a horizon of 0 this is the filter without latency. */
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
    double surprise_nis[STEWART_EFFECTIVENESS_SURPRISE_CYCLES];  /* their NIS, oldest first */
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
    int32_t counters[STEWART_COUNTERS];
    int32_t ages[2];             /* the legs' and the IMU's readings are this many samples old */
    uint32_t sample;             /* the next step's sample index (wraps) */
    uint32_t horizon_time;       /* the sample x, P stand at */
    int32_t late[STEWART_NY];    /* per channel: readings refused as older than the horizon */
    double x[STEWART_NE];        /* estimate (xi_hat, d_hat, e_hat, b_hat) at the horizon */
    double x_now[STEWART_NE];    /* the current estimate: x predicted forward */
    /* the ring buffer, slot = sample mod its size: readings by the sample
     * they were taken, whether each is usable, the acceleration applied after */
    double ring_y[STEWART_LATENCY_BUFFER_SAMPLES * STEWART_NY];
    int32_t ring_use[STEWART_LATENCY_BUFFER_SAMPLES * STEWART_NY];
    double ring_accel[STEWART_LATENCY_BUFFER_SAMPLES * STEWART_NQ];
    double ring_law[STEWART_LATENCY_BUFFER_SAMPLES * STEWART_NE];   /* the estimate each came from */
    double ring_force[STEWART_LATENCY_BUFFER_SAMPLES * STEWART_NLEG]; /* the forces commanded after */
    double drive_effort[STEWART_NLEG];  /* with a drive stage: the motor force per unit e of the last duties */
    double P[STEWART_NE * STEWART_NE];
    double accel[STEWART_NQ];    /* acceleration the next prediction uses */
    double forces[STEWART_NLEG]; /* last good forces */
    double hold[STEWART_NQ];     /* last valid reference pose */
    double governor[STEWART_NQ]; /* the pose the governed reference has reached */
    /* work memory: the generated functions' (scratch of one call), and the
     * controller's own, laid out by its private struct (src/controller/internal.h:
     * the second covariance slot and the Cholesky factor the next prediction
     * starts from, kept between calls; then one step's scratch) */
    double work_w[STEWART_CTRL_WORK_W];
    double work[STEWART_CTRL_WORK_DOUBLES];
    const double *work_arg[STEWART_CTRL_WORK_ARG];
    double *work_res[STEWART_CTRL_WORK_RES];
    /* the generated code's casadi_int is int (checked in src/controller/internal.h) */
    int work_iw[STEWART_CTRL_WORK_IW > 0 ? STEWART_CTRL_WORK_IW : 1];
} stewart_controller;

/* Per channel of y, how often the stuck test isolated it (since init or reset). */
STEWART_API int32_t stewart_controller_isolations(const stewart_controller *ctrl,
                                                  int32_t isolations[STEWART_NY]);

/* The API version the library was built with (STEWART_CONTROLLER_API_VERSION). */
STEWART_API int32_t stewart_controller_api_version(int32_t *version);

/* The memory one controller needs: in bytes, and in doubles (the length of a
 * LabVIEW DBL array). Either pointer may be NULL, not both. */
STEWART_API int32_t stewart_controller_size(int32_t *bytes, int32_t *doubles);

/* Set up a controller in `memory` (`size` bytes, aligned for double) in the
 * given mode. It then waits for its first measurement. */
STEWART_API int32_t stewart_controller_init(void *memory, int32_t size, int32_t mode);

/* Forget the estimate: the next step initializes from its measurement again. */
STEWART_API int32_t stewart_controller_reset(stewart_controller *ctrl);

/* Turn the acceleration feed-forward on (1) or off (0); init sets it on in
 * the default mode and off in the paper's. */
STEWART_API int32_t stewart_controller_set_feedforward(stewart_controller *ctrl,
                                                       int32_t enabled);

/* The drive stage (stewart_drive_stage; else STEWART_ERR_BAD_MODE and nothing
 * changes); it restarts the governor. */
STEWART_API int32_t stewart_controller_set_drive(stewart_controller *ctrl, int32_t stage);

/* Replace the estimate and its covariance (an external initialization, or a
 * known pose at start-up); the disturbance and gyro bias estimates restart
 * at 0 with their initial variances. Both must be finite (else STEWART_ERR_NUMERIC), P exactly
 * symmetric and positive definite, and the pose inside the workspace (every
 * leg within its limits and STEWART_LEG_LENGTH_MARGIN, tilt within
 * STEWART_MAX_TILT_ANGLE) (else STEWART_ERR_ESTIMATOR); on an error nothing
 * changes. The controller counts as started afterwards. */
STEWART_API int32_t stewart_controller_set_estimate(stewart_controller *ctrl,
                                                    const double xi_hat[STEWART_NX],
                                                    const double P[STEWART_NX * STEWART_NX]);

/* One sample: screen the twelve channels of y and the reference; EKF
 * prediction and the update one usable, ungated channel at a time (on the
 * first call, after reset, or when the estimate is lost: forward kinematics
 * of the leg lengths, at rest, with the initial covariance); then
 * u = qdd_des - K (xi_hat - xi_des) - d_hat (qdd_des only with feed-forward),
 * F = J^-T (M u + h) at the estimate, saturated to the force limits. Writes
 * the six leg forces to `forces`; see the status list. With a drive stage it
 * is stewart_controller_step_duty without the duties (the governed stage's
 * governor still shapes the reference). */
STEWART_API int32_t stewart_controller_step(stewart_controller *ctrl,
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
STEWART_API int32_t stewart_controller_step_duty(stewart_controller *ctrl,
                                                 const double y[STEWART_NY],
                                                 const double q_des[STEWART_NQ],
                                                 const double qd_des[STEWART_NQ],
                                                 const double qdd_des[STEWART_NQ],
                                                 double forces[STEWART_NLEG],
                                                 double duties[STEWART_NLEG]);

/* The sha256 of the parameter file the library was generated from
 * (STEWART_PARAMS_SHA256): 64 lowercase hex digits and a NUL into `out`, which
 * holds `size` >= 65 chars (else STEWART_ERR_MEMORY, and nothing is written). */
STEWART_API int32_t stewart_controller_params_sha256(char *out, int32_t size);

/* Read-outs: the state estimate xi_hat, its covariance (the 12 x 12 block of
 * the estimator's), the last good forces; the disturbance estimate d_hat
 * (6: generalized accelerations, m/s^2 and rad/s^2, that the model misses);
 * the gyro bias estimate b_hat (3, rad/s; 0 in the paper's mode); the
 * leg effectiveness estimate e_hat (6: leg i delivers (1 + e_hat_i) times the
 * force commanded; 0 in the paper's mode); the
 * estimator's whole covariance of (xi_hat, d_hat, e_hat, b_hat), 27 x 27; the counters
 * (STEWART_COUNTERS int32: per channel accepted, rejected, gated, then the
 * number of re-initializations). */
STEWART_API int32_t stewart_controller_estimate(const stewart_controller *ctrl,
                                               double xi_hat[STEWART_NX]);
STEWART_API int32_t stewart_controller_covariance(const stewart_controller *ctrl,
                                                 double P[STEWART_NX * STEWART_NX]);
STEWART_API int32_t stewart_controller_forces(const stewart_controller *ctrl,
                                             double forces[STEWART_NLEG]);
STEWART_API int32_t stewart_controller_disturbance(const stewart_controller *ctrl,
                                                  double d_hat[STEWART_NQ]);
STEWART_API int32_t stewart_controller_estimator_covariance(const stewart_controller *ctrl,
                                                           double P[STEWART_NE * STEWART_NE]);
STEWART_API int32_t stewart_controller_gyro_bias(const stewart_controller *ctrl,
                                                double b_hat[STEWART_NB]);
STEWART_API int32_t stewart_controller_leg_effectiveness(const stewart_controller *ctrl,
                                                        double e_hat[STEWART_NEF]);
STEWART_API int32_t stewart_controller_counters(const stewart_controller *ctrl,
                                               int32_t counters[STEWART_COUNTERS]);

/* The conditions of the last step call on this controller (0 after init and
 * reset): bit (1u << code) for every status code that happened in it, so
 * that its status is the most severe bit set, in the order 1, 4, 11, 8, 9,
 * 10, 16, 12, 7, 5, 6, 13 (1 and 4, the step's argument errors, come alone;
 * a call refused with STEWART_ERR_NOT_INITIALIZED records nothing). */
STEWART_API int32_t stewart_controller_conditions(const stewart_controller *ctrl,
                                                 uint32_t *mask);

/* The age in samples of the readings of the following steps, per sensor
 * group: the leg lengths (y[0..5]) and the IMU (y[6..11]); init and reset
 * set the configured latencies (STEWART_LEGS_LATENCY_SAMPLES,
 * STEWART_IMU_LATENCY_SAMPLES). A negative age: STEWART_ERR_MEASUREMENT_RANGE,
 * nothing changes. An age above STEWART_FUSION_HORIZON_SAMPLES is accepted
 * here; the step then refuses that group (STEWART_WARN_MEASUREMENT_LATE). */
STEWART_API int32_t stewart_controller_set_measurement_ages(stewart_controller *ctrl,
                                                           int32_t legs_age, int32_t imu_age);

/* Per channel of y, how many readings were refused as late (older than the
 * fusion horizon); 0 after init and reset. */
STEWART_API int32_t stewart_controller_late_counters(const stewart_controller *ctrl,
                                                    int32_t late[STEWART_NY]);

/* A short English description of a status code (never NULL). */
STEWART_API const char *stewart_status_message(int32_t status);

#ifdef __cplusplus
}
#endif

#endif /* STEWART_CONTROLLER_H */
