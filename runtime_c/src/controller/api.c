/* The controller's API (stewart_controller.h): the memory, the modes and
 * drive stages, the read-outs, and the sequence of one step: the sample
 * screened and buffered, the estimator (ekf.c), the law (law.c), the rest
 * of the health check, the commit. See docs/design/controller.md. */
#include "internal.h"
#include "testing.h"

static const double PAPER_HEIGHT[1] = {0.0};   /* one entry: no schedule */

const tuning sc_tunings[3] = {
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

stewart_status stewart_controller_api_version(int32_t *version)
{
    if (!version) return STEWART_ERR_NULL_POINTER;
    *version = STEWART_CONTROLLER_API_VERSION;
    return STEWART_OK;
}

stewart_status stewart_controller_params_sha256(char *out, int32_t size)
{
    if (!out) return STEWART_ERR_NULL_POINTER;
    if (size < (int32_t)sizeof STEWART_PARAMS_SHA256) return STEWART_ERR_MEMORY;
    memcpy(out, STEWART_PARAMS_SHA256, sizeof STEWART_PARAMS_SHA256);
    return STEWART_OK;
}

stewart_status stewart_controller_size(int32_t *bytes, int32_t *doubles)
{
    if (!bytes && !doubles) return STEWART_ERR_NULL_POINTER;
    if (bytes) *bytes = (int32_t)sizeof(stewart_controller);
    if (doubles)
        *doubles = (int32_t)((sizeof(stewart_controller) + sizeof(double) - 1) / sizeof(double));
    return STEWART_OK;
}

stewart_status stewart_controller_init(void *memory, int32_t size, int32_t mode)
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

static stewart_status check_ctrl(const stewart_controller *c)
{
    if (!c) return STEWART_ERR_NULL_POINTER;
    if (c->magic != MAGIC ||
        (c->mode != STEWART_MODE_DEFAULT && c->mode != STEWART_MODE_PAPER &&
         c->mode != MODE_NO_DISTURBANCE) ||
        c->drive < STEWART_DRIVE_STAGE_NONE || c->drive > STEWART_DRIVE_STAGE_SERVO)
        return STEWART_ERR_NOT_INITIALIZED;
    return STEWART_OK;
}

stewart_status stewart_controller_testing_no_disturbance(stewart_controller *c)
{
    const stewart_status st = check_ctrl(c);
    if (st) return st;
    if (c->mode != STEWART_MODE_DEFAULT) return STEWART_ERR_BAD_MODE;
    c->mode = MODE_NO_DISTURBANCE;
    return stewart_controller_reset(c);
}

stewart_status stewart_controller_reset(stewart_controller *c)
{
    const stewart_status st = check_ctrl(c);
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
    sc_work_of(c)->cov_in_slot = 0.0;
    sc_work_of(c)->factored = 0.0;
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

stewart_status stewart_controller_set_feedforward(stewart_controller *c, int32_t enabled)
{
    const stewart_status st = check_ctrl(c);
    if (st) return st;
    c->feedforward = enabled ? 1 : 0;
    return STEWART_OK;
}

stewart_status stewart_controller_set_drive(stewart_controller *c, int32_t stage)
{
    const stewart_status st = check_ctrl(c);
    if (st) return st;
    if (stage < STEWART_DRIVE_STAGE_NONE || stage > STEWART_DRIVE_STAGE_SERVO)
        return STEWART_ERR_BAD_MODE;
    c->drive = stage;
    c->governor_started = 0;
    memset(c->governor, 0, sizeof c->governor);
    set_stuck_windows(c);
    return STEWART_OK;
}

/* The estimate is finite, its pose inside the workspace, and its covariance
 * (p's lower triangle, the block of the states the mode estimates) positive
 * definite. */
static int healthy(stewart_controller *c, const tuning *tu, const double *x, const double *p)
{
    if (!sl_all_finite(NE, x) || !sc_covariance_pd(c, tu, p)) return 0;
    double *s = sc_work_of(c)->legs;
    const double *in[1] = {x};
    double *out[1] = {s};
    return call_generated(c, stewart_leg_lengths, 1, in, 1, out) == 0 && sc_plausible_pose(x, s);
}

stewart_status stewart_controller_set_estimate(stewart_controller *c,
                                               const double xi_hat[STEWART_NX],
                                               const double P[STEWART_NX * STEWART_NX])
{
    const stewart_status st = check_ctrl(c);
    if (st) return st;
    if (!xi_hat || !P) return STEWART_ERR_NULL_POINTER;
    if (!sl_all_finite(NX, xi_hat) || !sl_all_finite(NN, P)) return STEWART_ERR_NUMERIC;
    for (int j = 0; j < NX; ++j)
        for (int i = j + 1; i < NX; ++i)
            if (P[i + NX * j] != P[j + NX * i]) return STEWART_ERR_BAD_ARGUMENT;
    const tuning *tu = &sc_tunings[c->mode];
    double *x = sc_work_of(c)->x_step, *p = step_cov(c);
    memcpy(p, tu->p0, sizeof(double) * NEE);        /* d: its initial variance */
    for (int j = 0; j < NX; ++j)
        for (int i = 0; i < NX; ++i) p[i + NE * j] = P[i + NX * j];
    for (int j = 0; j < NX; ++j)
        for (int i = NX; i < NE; ++i) p[i + NE * j] = p[j + NE * i] = 0.0;
    memcpy(x, xi_hat, sizeof(double) * NX);
    memset(x + NX, 0, sizeof(double) * (NE - NX));   /* d, e, b: 0 */
    if (!healthy(c, tu, x, p)) return STEWART_ERR_BAD_ARGUMENT;
    memcpy(c->x, x, sizeof c->x);
    memcpy(c->x_now, x, sizeof c->x_now);
    c->horizon_time = c->sample - 1u;               /* the estimate of the last sample */
    memcpy((double *)committed_cov(c), p, sizeof c->P);   /* both triangles */
    sc_work_of(c)->factored = 1.0;                      /* healthy() factored p */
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

static stewart_status read_out(const stewart_controller *c, double *dst, int what)
{
    const stewart_status st = check_ctrl(c);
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

stewart_status stewart_controller_estimate(const stewart_controller *c, double xi_hat[STEWART_NX])
{
    return read_out(c, xi_hat, OUT_ESTIMATE);
}

stewart_status stewart_controller_covariance(const stewart_controller *c, double P[STEWART_NX * STEWART_NX])
{
    return read_out(c, P, OUT_COVARIANCE);
}

stewart_status stewart_controller_forces(const stewart_controller *c, double forces[STEWART_NLEG])
{
    return read_out(c, forces, OUT_FORCES);
}

stewart_status stewart_controller_disturbance(const stewart_controller *c, double d_hat[STEWART_NQ])
{
    return read_out(c, d_hat, OUT_DISTURBANCE);
}

stewart_status stewart_controller_estimator_covariance(const stewart_controller *c, double P[STEWART_NE * STEWART_NE])
{
    return read_out(c, P, OUT_FULL_COVARIANCE);
}

stewart_status stewart_controller_gyro_bias(const stewart_controller *c, double b_hat[STEWART_NB])
{
    return read_out(c, b_hat, OUT_GYRO_BIAS);
}

stewart_status stewart_controller_leg_effectiveness(const stewart_controller *c, double e_hat[STEWART_NEF])
{
    return read_out(c, e_hat, OUT_LEG_EFFECTIVENESS);
}

stewart_status stewart_controller_counters(const stewart_controller *c, int32_t counters[STEWART_COUNTERS])
{
    const stewart_status st = check_ctrl(c);
    if (st) return st;
    if (!counters) return STEWART_ERR_NULL_POINTER;
    memcpy(counters, c->counters, sizeof c->counters);
    return STEWART_OK;
}

stewart_status stewart_controller_isolations(const stewart_controller *c, int32_t isolations[STEWART_NY])
{
    const stewart_status st = check_ctrl(c);
    if (st) return st;
    if (!isolations) return STEWART_ERR_NULL_POINTER;
    memcpy(isolations, c->isolations, sizeof c->isolations);
    return STEWART_OK;
}

stewart_status stewart_controller_set_measurement_ages(stewart_controller *c, int32_t legs_age,
                                                       int32_t imu_age)
{
    const stewart_status st = check_ctrl(c);
    if (st) return st;
    if (legs_age < 0 || imu_age < 0) return STEWART_ERR_BAD_ARGUMENT;
    c->ages[0] = legs_age;
    c->ages[1] = imu_age;
    return STEWART_OK;
}

stewart_status stewart_controller_late_counters(const stewart_controller *c, int32_t late[STEWART_NY])
{
    const stewart_status st = check_ctrl(c);
    if (st) return st;
    if (!late) return STEWART_ERR_NULL_POINTER;
    memcpy(late, c->late, sizeof c->late);
    return STEWART_OK;
}

stewart_status stewart_controller_conditions(const stewart_controller *c, uint32_t *mask)
{
    const stewart_status st = check_ctrl(c);
    if (st) return st;
    if (!mask) return STEWART_ERR_NULL_POINTER;
    *mask = c->conditions;
    return STEWART_OK;
}

/* a step's status: the most severe of what happened, the lowest code (the
 * codes are numbered in severity order: stewart_contracts.h) */
static stewart_status most_severe(unsigned happened)
{
    for (int code = STEWART_OK + 1; code < STEWART_N_STATUS; ++code)
        if (happened & HAPPENED(code)) return (stewart_status)code;
    return STEWART_OK;
}

/* The fallback forces and zero duties (if wanted), and the status. */
static stewart_status fail(const stewart_controller *c, double *forces, double *duties,
                           stewart_status status)
{
    write_fallback(c, forces);
    write_zero_duties(duties);
    return status;
}

/* The step's conditions (stewart_controller_conditions) and its status: the
 * most severe of them. */
static stewart_status conclude(stewart_controller *c, unsigned happened)
{
    c->conditions = happened;
    return most_severe(happened);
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

/* The law at the current estimate (work->x_now), then the rest of the health
 * check, on the leg lengths of the law's generated call (computed here if the
 * law stopped before it): a pose outside the workspace is lost, and if
 * re-initialized, the law runs again at the new estimate. Returns the law's
 * status. */
static stewart_status law_and_pose_check(stewart_controller *c, const tuning *tu,
                                         const double *y, const double *q_des,
                                         const double *qd_des, const double *qdd_des,
                                         const double *duties, sample *sm)
{
    sc_work *w = sc_work_of(c);
    double *x = w->x_step, *p = step_cov(c), *xn = w->x_now;
    const double *yh = w->y_horizon;
    int legs_known;
    stewart_status st = sc_apply_law(c, tu, xn, yh, q_des, qd_des, qdd_des, sm->servo_use, duties, sm,
                              &legs_known);
    if (!sm->check_pose) return st;
    double *s = w->legs_at_x;
    const double *in[1] = {xn};
    double *out[1] = {s};
    const int have_legs = legs_known || call_generated(c, stewart_leg_lengths, 1, in, 1, out) == 0;
    if (!(have_legs && sc_plausible_pose(xn, s)) &&
        sc_reinit_or_lose(c, tu, y, sm->legs_usable, x, p, sm)) {
        memcpy(xn, x, sizeof(double) * NE);
        st = sc_apply_law(c, tu, xn, yh, q_des, qd_des, qdd_des, sm->servo_use, duties, sm,
                          &legs_known);
    }
    return st;
}

/* Commit the estimate (also when the law failed: the estimator ran), the
 * governor's pose, the covariance and the estimator's bookkeeping; a weak leg
 * into sm->happened. */
static void commit_estimate(stewart_controller *c, const tuning *tu, sample *sm)
{
    sc_work *w = sc_work_of(c);
    const double *xn = w->x_now;
    memcpy(c->x, w->x_step, sizeof c->x);
    memcpy(c->x_now, xn, sizeof c->x_now);
    c->horizon_time = sm->horizon;
    if (c->drive == STEWART_DRIVE_STAGE_GOVERNED || c->drive == STEWART_DRIVE_STAGE_SERVO) {
        memcpy(c->governor, w->gov, sizeof c->governor);
        c->governor_started = 1;
    }
    if (!sm->hold_p) {
        sc_commit_covariance(c, tu, step_cov(c));
        /* the next prediction's factor, unless p is a re-initialization's P0 */
        w->factored = (sm->pd && !sm->reinit) ? 1.0 : 0.0;
    }
    c->started = 1;
    c->lost = sm->lost;
    c->no_leg_samples = sm->no_leg;
    c->contradicted = sm->contradicted;
    c->counters[3 * NY] += sm->reinit;
    if (tu->disturbance && !sm->lost && !sm->reinit) { /* a leg under half its force */
        int weak = c->weak_hold > 0;                 /* or e restarted from a declaration */
        for (int l = 0; l < NEF; ++l) weak |= xn[EFF + l] < STEWART_LEG_WEAK_EFFECTIVENESS;
        if (weak) sm->happened |= HAPPENED(STEWART_WARN_LEG_WEAK);
    }
    if (c->weak_hold > 0) c->weak_hold--;
}

/* A good step's outputs: the forces (and duties), the acceleration the next
 * prediction uses, and the status. */
static stewart_status commit_outputs(stewart_controller *c, const sample *sm, double *forces,
                                     double *duties)
{
    const sc_work *w = sc_work_of(c);
    memcpy(c->forces, w->forces, sizeof c->forces);
    memcpy(c->accel, w->accel, sizeof c->accel);
    c->have_forces = 1;
    const stewart_status st = conclude(c, sm->happened);
    if (st == STEWART_OK) c->steps++;
    memcpy(forces, c->forces, sizeof c->forces);
    if (duties) {
        memcpy(c->drive_effort, w->effort, sizeof c->drive_effort);
        memcpy(duties, w->duty, sizeof(double) * NL);
    }
    return st;
}

/* One sample (stewart_controller_step); with `duties`, the drive stage's
 * duties too (stewart_controller_step_duty, which checks the drive stage). */
static stewart_status step_sample(stewart_controller *c, const double *y_read,
                                  const double *q_des, const double *qd_des,
                                  const double *qdd_des, double *forces, double *duties)
{
    stewart_status st = check_ctrl(c);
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
    const tuning *tu = &sc_tunings[c->mode];
    sample sm;
    sc_begin_sample(c, y, &sm);
    if (sc_estimate(c, tu, y, &sm)) return fail(c, forces, duties, conclude(c, sm.happened));
    st = law_and_pose_check(c, tu, y, q_des, qd_des, qdd_des, duties, &sm);
    if (st == STEWART_ERR_NUMERIC) {
        sc_lose(c, sm.k);
        return fail(c, forces, duties, conclude(c, sm.happened | HAPPENED(st)));
    }
    commit_estimate(c, tu, &sm);
    if (st) {
        sm.happened |= HAPPENED(st);
        return fail(c, forces, duties, conclude(c, sm.happened));
    }
    return commit_outputs(c, &sm, forces, duties);
}


stewart_status stewart_controller_step(stewart_controller *c, const double y[STEWART_NY],
                                       const double q_des[STEWART_NQ],
                                       const double qd_des[STEWART_NQ],
                                       const double qdd_des[STEWART_NQ],
                                       double forces[STEWART_NLEG])
{
    return step_sample(c, y, q_des, qd_des, qdd_des, forces, NULL);
}

stewart_status stewart_controller_step_duty(stewart_controller *c, const double y[STEWART_NY],
                                            const double q_des[STEWART_NQ],
                                            const double qd_des[STEWART_NQ],
                                            const double qdd_des[STEWART_NQ],
                                            double forces[STEWART_NLEG],
                                            double duties[STEWART_NLEG])
{
    const stewart_status st = check_ctrl(c);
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
