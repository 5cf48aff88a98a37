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

/* Plausibility limits of a measurement channel, beyond which it is dropped. */
#define STEWART_LEG_LENGTH_MARGIN 0.005      /* m beyond the leg-length limits */
#define STEWART_MAX_TILT_ANGLE 1.2           /* rad, |phi| and |theta| (ZYX chart ends at pi/2) */
#define STEWART_MAX_YAW_ANGLE 3.14159265358979323846   /* rad, |psi| */
#define STEWART_MAX_BODY_RATE 35.0           /* rad/s, about a 2000 deg/s gyro's full scale */
/* Consecutive samples in which all six leg lengths were usable and at least
 * two failed the gate, after which the estimate counts as lost: six legs
 * determine the pose (they are the pose's only redundancy-free measurement),
 * so one faulty encoder fails the gate alone, while several failing together
 * mean the estimate is wrong (e.g. after a stuck encoder dragged it along). */
#define STEWART_REINIT_CONTRADICTED_SAMPLES 3
/* The stuck test (runtime_py/channel_health.py has the full story): a
 * channel whose reading repeats exactly N times in a row is isolated, left
 * out of the EKF (STEWART_WARN_CHANNEL_ISOLATED). N is the smallest window
 * with p^N <= STEWART_STUCK_FALSE_ALARM, p = erf(q / (2 sqrt(2) sigma)) the
 * probability that a still, healthy channel of noise sigma and quantum q
 * (its value at a bin's centre) repeats, at least STEWART_STUCK_MIN_SAMPLES;
 * above STEWART_STUCK_MAX_SAMPLES (a quantum large against the noise) the
 * test is off for that channel. Encoders: sigma = STEWART_LEG_LENGTH_STD, q
 * from R (sigma^2 + q^2 / 12); with a drive stage the potentiometers: sigma =
 * STEWART_POT_NOISE_STD / STEWART_POT_GAIN, q = one ADC count /
 * STEWART_POT_GAIN; angles and rates: sigma from R, q = 0. An isolated
 * channel is re-admitted after STEWART_READMIT_SAMPLES samples in a row whose
 * repeat run stayed below half its window. Only a frame that shows noise
 * counts: some usable channel moved by at least STEWART_STUCK_EVIDENCE of its
 * noise std since its last reading; otherwise (noise-free inputs, a frame read
 * again, a platform at rest without noise) the runs hold: nothing says the
 * channels must vary, and a frame frozen whole is not detected here. The
 * paper's mode runs no test. */
#define STEWART_STUCK_EVIDENCE 0.1
#define STEWART_STUCK_FALSE_ALARM 1e-12
#define STEWART_STUCK_MIN_SAMPLES 10
#define STEWART_STUCK_MAX_SAMPLES 80
#define STEWART_READMIT_SAMPLES 50
/* The drift test (runtime_py/channel_health.py has the full story): per
 * pose channel (legs, Euler angles) a two-sided CUSUM on its parity residual
 * z: the innovation at the prediction nu0 = y - h(x-) (angles wrapped) less
 * h_i dq, dq the weighted least-squares pose correction of the accepted pose
 * channels, over its std sqrt(r_i - h_i Lambda^-1 h_i^T), clipped to
 * +-STEWART_DRIFT_CLIP: g+ = max(0, g+ + z - K), g- = max(0, g- - z - K) in
 * each EKF cycle the update accepted the channel (a variance at most
 * STEWART_DRIFT_MIN_REDUNDANCY r_i: no residual, the sums hold). A sum above
 * STEWART_DRIFT_H isolates its channel (the largest if several) as the stuck
 * test does (STEWART_WARN_CHANNEL_ISOLATED from the next sample, counted in
 * stewart_controller_isolations, the observability check); every parity sum
 * restarts at 0. One channel is out for drift at a time: an alarm while one
 * is out re-admits it (the residuals of a leg, its neighbours and the yaw are
 * nearly collinear: the first pick can be wrong). While isolated for drift, its screened reading's parity
 * residual outside the fit (over sqrt(r_i + h_i Lambda^-1 h_i^T)) feeds two
 * re-admission sums of the same form, each held at most H;
 * it is re-admitted after STEWART_READMIT_SAMPLES cycles in a row with both
 * at most H / 2, they restart at 0. The body rates are not tested (no
 * redundancy in a sample; a gyro's drift is its bias's change, estimated).
 * The paper's mode runs no test. */
#define STEWART_DRIFT_K 1.5
#define STEWART_DRIFT_H 40.0
#define STEWART_DRIFT_CLIP 3.0
#define STEWART_DRIFT_MIN_REDUNDANCY 0.01
/* While a channel is isolated, the usable leg and Euler-angle channels must
 * fix the pose: Lambda = sum h_i^T h_i / R_ii (h_i: J's row, or a unit row) at
 * the committed estimate positive definite, and each diag(Lambda^-1) at most
 * STEWART_OBSERVABLE_STD_GROWTH^2 times the one all channels give (else
 * STEWART_ERR_UNOBSERVABLE). 40: three legs isolated still pass (their
 * largest growth is 33, and the loop runs on the rest), four do not. */
#define STEWART_OBSERVABLE_STD_GROWTH 40.0
/* 1-norm condition number of J^T above which feedback linearization is refused */
#define STEWART_MAX_JACOBIAN_CONDITION 1e6
/* Leg effectiveness (leg i delivers (1 + e_i) times the force commanded): the
 * law commands F_des / (1 + e_hat_i) with e_hat_i clamped to [MIN, MAX] (a
 * wild estimate cannot command a division by 0 or a sign flip), and a leg
 * with e_hat_i below STEWART_LEG_WEAK_EFFECTIVENESS (under half its force, or
 * its duty's effect on P16 legs) is declared: STEWART_ERR_LEG_WEAK. */
#define STEWART_LEG_EFFECTIVENESS_MIN -0.8
#define STEWART_LEG_EFFECTIVENESS_MAX 1.0
#define STEWART_LEG_WEAK_EFFECTIVENESS -0.5
/* A leg declared in STEWART_REINIT_SAMPLES EKF cycles running while no e_hat
 * moved by more than STEWART_LEG_EFFECTIVENESS_STILL from the run's first: the
 * readings no longer tell e (at constant forces each leg's share moves xi as d
 * does), and the declaration rests on readings that may no longer hold
 * (garbage fused while the forces varied would leave it declared for good);
 * e restarts at 0 with its initial variance, uncorrelated, and is learnt again
 * (a leg still weak is declared again once the forces vary). While e moves,
 * a declaration stands, and after a restart it stands STEWART_REINIT_SAMPLES
 * more commits while e is re-learnt (a weak leg is then declared throughout;
 * garbage clears after them). */
#define STEWART_LEG_EFFECTIVENESS_STILL 0.01
/* The update's NIS (the sum of nu^2 / s over the accepted channels) summed
 * over the last STEWART_EFFECTIVENESS_SURPRISE_CYCLES EKF cycles above
 * STEWART_EFFECTIVENESS_SURPRISE_NIS times as many (twelve channels give 12 a
 * cycle) and above STEWART_EFFECTIVENESS_SURPRISE_RATIO times the NIS's
 * running mean (weight STEWART_EFFECTIVENESS_SURPRISE_MEAN_WEIGHT a cycle:
 * sensors noisier than configured are no surprise; 5x gave 300 a cycle and
 * restarted e all along): the readings contradict the prediction, as a leg
 * that lost (or regained) force mid-run makes them. e walks slowly (a leg's effectiveness
 * belongs to its hardware; a fast walk takes up the model's other errors), so
 * e's covariance restarts at STEWART_EFFECTIVENESS_RELEARN_SHARE times its
 * initial one, uncorrelated, its mean kept, and the change is re-learnt. */
#define STEWART_EFFECTIVENESS_SURPRISE_CYCLES 5
#define STEWART_EFFECTIVENESS_SURPRISE_NIS 40.0
#define STEWART_EFFECTIVENESS_SURPRISE_RATIO (10.0 / 3.0)
#define STEWART_EFFECTIVENESS_SURPRISE_MEAN_WEIGHT 0.005
#define STEWART_EFFECTIVENESS_RELEARN_SHARE 0.3

/* A step's status is the most severe condition of the sample, in this order:
 * 11, 8, 9, 10, 15, 16, 12, 7, 5, 6, 17, 14, 13. Codes 5, 6, 7, 10, 12, 13 and 16 are the
 * controller working around a problem: the forces are freshly computed.
 * Every condition of the sample, not only the most severe, is in the bitmask
 * of stewart_controller_conditions (bit 1 << code): a dropped channel (5)
 * does not hide a gated one (13). */
typedef enum stewart_status {
    STEWART_OK = 0,
    /* A pointer argument is NULL. Nothing is changed; the forces, if their
     * pointer is valid, are the fallback forces (see below). */
    STEWART_ERR_NULL_POINTER = 1,
    /* The controller memory was not set up by stewart_controller_init (or was
     * overwritten). Nothing is changed; forces = the home holding forces. */
    STEWART_ERR_NOT_INITIALIZED = 2,
    /* init: the memory is smaller than stewart_controller_size gives or not
     * aligned for double; params_sha256: the buffer holds under 65 chars. */
    STEWART_ERR_MEMORY = 3,
    /* init: unknown mode; set_drive: unknown drive stage; step_duty: no drive
     * stage set (nothing is changed; fallback forces, zero duties). */
    STEWART_ERR_BAD_MODE = 4,
    /* step: a measurement channel is NaN or infinite. That channel only is
     * left out of the update (counted as rejected); the others are used;
     * forces computed as usual. */
    STEWART_ERR_MEASUREMENT_NONFINITE = 5,
    /* step: a channel is outside its plausibility limits (above). Same
     * handling as STEWART_ERR_MEASUREMENT_NONFINITE. */
    STEWART_ERR_MEASUREMENT_RANGE = 6,
    /* step: the reference is refused: a value NaN or infinite, |qd_des| or
     * |qdd_des| above STEWART_MAX_REFERENCE_RATE / _ACCELERATION, or q_des
     * puts a leg within STEWART_LEG_LENGTH_MARGIN of its length limits (the
     * tracking needs room before the end stops). The controller holds the last
     * valid reference pose at rest (before any, the estimate's pose); the
     * estimator runs normally. */
    STEWART_ERR_REFERENCE = 7,
    /* step, first call after init or reset: the six leg lengths are not all
     * usable or their forward kinematics did not converge. The controller
     * stays uninitialized and waits for the next measurement (only the
     * channel counters change); forces = the fallback forces. */
    STEWART_ERR_FORWARD_KINEMATICS = 8,
    /* step: the leg Jacobian at the estimate is singular or its condition
     * number exceeds STEWART_MAX_JACOBIAN_CONDITION. The estimator runs
     * normally; forces = the fallback forces. */
    STEWART_ERR_ILL_CONDITIONED = 9,
    /* step: the estimate is lost (no leg length accepted for
     * STEWART_REINIT_SAMPLES samples, or all six usable and two or more gated
     * for STEWART_REINIT_CONTRADICTED_SAMPLES, the estimate outside the workspace,
     * or its covariance not positive definite) and not all six leg lengths are
     * usable to re-initialize it. The mean is predicted, the covariance held,
     * and the forces are computed on that prediction; the first step with six
     * usable leg lengths re-initializes (STEWART_WARN_REINITIALIZED). */
    STEWART_ERR_ESTIMATOR = 10,
    /* step: a computed value came out non-finite (or a generated function
     * failed). The estimate, covariance and forces are left as they were
     * before the call, but the estimate is marked lost, so that the next
     * usable leg lengths re-initialize it; forces = the fallback forces. */
    STEWART_ERR_NUMERIC = 11,
    /* step: the estimate was lost and has been re-initialized from forward
     * kinematics of the leg lengths at rest, with the initial covariance (as
     * at start-up); forces computed on it. */
    STEWART_WARN_REINITIALIZED = 12,
    /* step: a channel's innovation exceeded STEWART_EKF_GATE_SIGMA standard
     * deviations of its innovation variance: that channel is left out of the
     * update (counted as gated); forces computed as usual. */
    STEWART_WARN_GATED = 13,
    /* step: a channel is isolated by the stuck test (above): left out of the
     * EKF and of any re-initialization, every sample until re-admitted;
     * the pose is still observable without it. Counted per channel
     * (stewart_controller_isolations). */
    STEWART_WARN_CHANNEL_ISOLATED = 14,
    /* step: the isolated channels leave the pose unobservable (above): the
     * estimate cannot be trusted; the filter and the law keep running on the
     * rest, and a supervisor must stop the platform (the board's FAULTs). */
    STEWART_ERR_UNOBSERVABLE = 15,
    /* step: a leg's effectiveness estimate e_hat_i is below
     * STEWART_LEG_WEAK_EFFECTIVENESS: it delivers under half the force it is
     * commanded (P16 legs: under half its duty's effect). The law still
     * compensates (F / (1 + e_hat), e_hat clamped) and the forces are
     * computed as usual; a supervisor should stop (the board's FAULTs with
     * zero duty). */
    STEWART_ERR_LEG_WEAK = 16,
    /* step: a sensor group's readings are older than the fusion horizon
     * (their age, stewart_controller_set_measurement_ages, above
     * STEWART_FUSION_HORIZON_SAMPLES): that group is refused this sample,
     * as if dropped (counted per channel, stewart_controller_late_counters);
     * forces computed as usual. */
    STEWART_WARN_MEASUREMENT_LATE = 17
} stewart_status;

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
 * from stewart_params.h; this is the scratch of the controller's own linear
 * algebra (checked at compile time). */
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
    int32_t gyro_gated[3];       /* consecutive samples each body-rate channel was gated */
    int32_t weak_run;            /* consecutive EKF cycles with a leg declared weak, e still */
    double weak_start[6];        /* e_hat at that run's start */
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
    /* scratch of one step (contents meaningless between calls) */
    double work_w[STEWART_CTRL_WORK_W];
    double work[STEWART_CTRL_WORK_DOUBLES];
    const double *work_arg[STEWART_CTRL_WORK_ARG];
    double *work_res[STEWART_CTRL_WORK_RES];
    /* the generated code's casadi_int is int (checked in stewart_controller.c) */
    int work_iw[STEWART_CTRL_WORK_IW > 0 ? STEWART_CTRL_WORK_IW : 1];
} stewart_controller;

/* Per channel of y, how often the stuck test isolated it (since init or reset). */
STEWART_API int32_t stewart_controller_isolations(const stewart_controller *ctrl,
                                                  int32_t isolations[12]);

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
                                                    const double xi_hat[12], const double P[144]);

/* One sample: screen the twelve channels of y and the reference; EKF
 * prediction and the update one usable, ungated channel at a time (on the
 * first call, after reset, or when the estimate is lost: forward kinematics
 * of the leg lengths, at rest, with the initial covariance); then
 * u = qdd_des - K (xi_hat - xi_des) - d_hat (qdd_des only with feed-forward),
 * F = J^-T (M u + h) at the estimate, saturated to the force limits. Writes
 * the six leg forces to `forces`; see the status list. With a drive stage it
 * is stewart_controller_step_duty without the duties (the governed stage's
 * governor still shapes the reference). */
STEWART_API int32_t stewart_controller_step(stewart_controller *ctrl, const double y[12],
                                            const double q_des[6], const double qd_des[6],
                                            const double qdd_des[6], double forces[6]);

/* One sample on legs driven by duty: stewart_controller_step (in the governed
 * stage on the governed reference), then the duties of the new forces
 * (stewart_drive_stage). Writes the forces and the six duties, always finite
 * and in [-1, 1]; whenever the forces are the fallback forces the duties are
 * 0 (the legs then hold by their friction). Without a drive stage:
 * STEWART_ERR_BAD_MODE, nothing changed. */
STEWART_API int32_t stewart_controller_step_duty(stewart_controller *ctrl, const double y[12],
                                                 const double q_des[6], const double qd_des[6],
                                                 const double qdd_des[6], double forces[6],
                                                 double duties[6]);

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
                                               double xi_hat[12]);
STEWART_API int32_t stewart_controller_covariance(const stewart_controller *ctrl,
                                                 double P[144]);
STEWART_API int32_t stewart_controller_forces(const stewart_controller *ctrl,
                                             double forces[6]);
STEWART_API int32_t stewart_controller_disturbance(const stewart_controller *ctrl,
                                                  double d_hat[6]);
STEWART_API int32_t stewart_controller_estimator_covariance(const stewart_controller *ctrl,
                                                           double P[729]);
STEWART_API int32_t stewart_controller_gyro_bias(const stewart_controller *ctrl,
                                                double b_hat[3]);
STEWART_API int32_t stewart_controller_leg_effectiveness(const stewart_controller *ctrl,
                                                        double e_hat[6]);
STEWART_API int32_t stewart_controller_counters(const stewart_controller *ctrl,
                                               int32_t counters[37]);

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
                                                    int32_t late[12]);

/* A short English description of a status code (never NULL). */
STEWART_API const char *stewart_status_message(int32_t status);

#ifdef __cplusplus
}
#endif

#endif /* STEWART_CONTROLLER_H */
