/* Every status code of the controller API, the state each leaves behind, the
 * drive stage (duties, the reference governor), and the independence of
 * several controllers. */
#include <stdlib.h>
#include <string.h>

#include <stewart/stewart_controller.h>

#include "check.h"
#include "stewart.h"      /* the generated model: measurements of a known state */
#include "linalg.h"
#include "testing.h"

static const double ZERO6[6] = {0, 0, 0, 0, 0, 0};

/* y = measurement(xi) through the generated function */
static void measure(const double *xi, double *y)
{
    double w[stewart_measurement_SZ_W];
    const casadi_real *arg[stewart_measurement_SZ_ARG] = {xi};
    casadi_real *res[stewart_measurement_SZ_RES] = {y};
    casadi_int iw[stewart_measurement_SZ_IW + 1];
    stewart_measurement(arg, res, iw, w, 0);
}

static void home_state(double *xi)
{
    memset(xi, 0, 12 * sizeof(double));
    memcpy(xi, STEWART_HOME_POSE, 6 * sizeof(double));
}

/* A motion of every coordinate, at phase w k (w per sample of 0.01 s), its
 * velocity consistent: every channel varies, as with a noisy sensor (the
 * stuck test isolates a channel that repeats while the others move). */
static void wander(double *xi, int k, double w)
{
    for (int j = 0; j < 6; ++j) {
        const double a = 0.003;
        xi[j] = STEWART_HOME_POSE[j] + a * sin(w * k + j);
        xi[6 + j] = a * w / 0.01 * cos(w * k + j);
    }
}

static int all_finite(const double *x, int n)
{
    for (int i = 0; i < n; ++i)
        if (!isfinite(x[i])) return 0;
    return 1;
}

static int same(const double *a, const double *b, int n) { return !memcmp(a, b, n * sizeof(double)); }

static stewart_controller *new_controller(int mode)
{
    stewart_controller *c = malloc(sizeof *c);
    CHECK(c != NULL);
    CHECK_STATUS(stewart_controller_init(c, (int32_t)sizeof *c, mode), STEWART_OK);
    return c;
}

static void test_init(void)
{
    int32_t version = 0, bytes = 0, doubles = 0;
    CHECK_STATUS(stewart_controller_api_version(&version), STEWART_OK);
    CHECK(version == STEWART_CONTROLLER_API_VERSION);
    CHECK_STATUS(stewart_controller_api_version(NULL), STEWART_ERR_NULL_POINTER);
    char sha[66];
    memset(sha, 'x', sizeof sha);
    CHECK_STATUS(stewart_controller_params_sha256(NULL, 65), STEWART_ERR_NULL_POINTER);
    CHECK_STATUS(stewart_controller_params_sha256(sha, 64), STEWART_ERR_MEMORY);
    CHECK(sha[0] == 'x');                                  /* nothing written */
    CHECK_STATUS(stewart_controller_params_sha256(sha, 65), STEWART_OK);
    CHECK(strlen(sha) == 64 && !strcmp(sha, STEWART_PARAMS_SHA256) && sha[65] == 'x');
    for (int i = 0; i < 64; ++i) CHECK((sha[i] >= '0' && sha[i] <= '9') || (sha[i] >= 'a' && sha[i] <= 'f'));
    CHECK_STATUS(stewart_controller_size(&bytes, &doubles), STEWART_OK);
    CHECK(bytes == (int32_t)sizeof(stewart_controller));
    CHECK(doubles * (int32_t)sizeof(double) >= bytes && (doubles - 1) * (int32_t)sizeof(double) < bytes);
    CHECK_STATUS(stewart_controller_size(NULL, NULL), STEWART_ERR_NULL_POINTER);
    double *mem = malloc(sizeof(double) * (size_t)(doubles + 1));
    CHECK_STATUS(stewart_controller_init(NULL, bytes, 0), STEWART_ERR_NULL_POINTER);
    CHECK_STATUS(stewart_controller_init(mem, bytes - 1, 0), STEWART_ERR_MEMORY);
    CHECK_STATUS(stewart_controller_init((char *)mem + 4, bytes, 0), STEWART_ERR_MEMORY);
    CHECK_STATUS(stewart_controller_init(mem, bytes, 7), STEWART_ERR_BAD_MODE);
    CHECK_STATUS(stewart_controller_init(mem, bytes, STEWART_MODE_PAPER), STEWART_OK);
    free(mem);
    for (int s = 0; s < STEWART_N_STATUS; ++s) {
        CHECK(stewart_status_message(s) != NULL);
        CHECK(strcmp(stewart_status_message(s), "unknown status code") != 0);
    }
    CHECK(!strcmp(stewart_status_message(STEWART_N_STATUS), "unknown status code"));
    CHECK(!strcmp(stewart_status_message(-1), "unknown status code"));
}

static void test_uninitialized_and_null(void)
{
    stewart_controller *c = malloc(sizeof *c);
    memset(c, 0xAB, sizeof *c);
    double xi[12], y[12], f[6], est[12];
    home_state(xi);
    measure(xi, y);
    CHECK_STATUS(stewart_controller_step(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f),
                 STEWART_ERR_NOT_INITIALIZED);
    CHECK(same(f, STEWART_HOME_HOLDING_FORCES, 6));
    CHECK_STATUS(stewart_controller_estimate(c, est), STEWART_ERR_NOT_INITIALIZED);
    CHECK_STATUS(stewart_controller_reset(c), STEWART_ERR_NOT_INITIALIZED);
    CHECK_STATUS(stewart_controller_step(NULL, y, STEWART_HOME_POSE, ZERO6, ZERO6, f),
                 STEWART_ERR_NULL_POINTER);
    CHECK(same(f, STEWART_HOME_HOLDING_FORCES, 6));
    CHECK_STATUS(stewart_controller_init(c, (int32_t)sizeof *c, 0), STEWART_OK);
    CHECK_STATUS(stewart_controller_step(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, NULL),
                 STEWART_ERR_NULL_POINTER);
    CHECK_STATUS(stewart_controller_step(c, NULL, STEWART_HOME_POSE, ZERO6, ZERO6, f),
                 STEWART_ERR_NULL_POINTER);
    CHECK(same(f, STEWART_HOME_HOLDING_FORCES, 6));
    CHECK_STATUS(stewart_controller_step(c, y, STEWART_HOME_POSE, NULL, ZERO6, f),
                 STEWART_ERR_NULL_POINTER);
    CHECK_STATUS(stewart_controller_estimate(c, NULL), STEWART_ERR_NULL_POINTER);
    CHECK_STATUS(stewart_controller_covariance(c, NULL), STEWART_ERR_NULL_POINTER);
    CHECK_STATUS(stewart_controller_forces(c, NULL), STEWART_ERR_NULL_POINTER);
    CHECK_STATUS(stewart_controller_set_estimate(c, NULL, NULL), STEWART_ERR_NULL_POINTER);
    free(c);
}

/* At rest at home with an exact measurement: FK gives the pose, u = 0, and
 * the forces are those that hold the platform (generated independently by
 * CasADi's fl_forces into stewart_params.h). */
static void test_hover_in(int mode)
{
    stewart_controller *c = new_controller(mode);
    double xi[12], y[12], f[6], est[12], P[144];
    home_state(xi);
    measure(xi, y);
    for (int k = 0; k < 5; ++k) {
        CHECK_STATUS(stewart_controller_step(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f), STEWART_OK);
        for (int i = 0; i < 6; ++i) CHECK_NEAR(f[i], STEWART_HOME_HOLDING_FORCES[i], 1e-9);
    }
    CHECK_STATUS(stewart_controller_estimate(c, est), STEWART_OK);
    for (int i = 0; i < 12; ++i) CHECK_NEAR(est[i], xi[i], 1e-10);
    CHECK_STATUS(stewart_controller_covariance(c, P), STEWART_OK);
    for (int j = 0; j < 12; ++j) {
        CHECK(P[j + 12 * j] > 0);
        for (int i = 0; i < 12; ++i) CHECK(P[i + 12 * j] == P[j + 12 * i]);
    }
    free(c);
}

/* The 12 x 12 block of the mode's initial covariance (the estimator's is 21 x 21). */
static void p0_block(int mode, double *P)
{
    const double *p0 = mode == STEWART_MODE_PAPER ? STEWART_EKF_PAPER_INITIAL_COVARIANCE
                                                  : STEWART_EKF_INITIAL_COVARIANCE;
    for (int j = 0; j < 12; ++j)
        for (int i = 0; i < 12; ++i) P[i + 12 * j] = p0[i + STEWART_NE * j];
}

static int32_t counter(const stewart_controller *c, int kind, int channel)
{
    int32_t n[STEWART_COUNTERS];
    stewart_controller_counters(c, n);
    return kind == 3 ? n[3 * STEWART_NY] : n[kind * STEWART_NY + channel];
}

static int spd(const double *P, int n)
{
    double l[STEWART_NE * STEWART_NE];
    memcpy(l, P, sizeof(double) * (size_t)(n * n));
    return sl_cholesky(n, l) == 0;
}

/* The benchmark's hook: the default tuning with the disturbance estimate off
 * keeps d and its covariance exactly 0 while the 18-state filter, on the same
 * measurements of a platform off its estimate, moves them; it refuses the
 * paper mode. */
static void test_no_disturbance_hook(void)
{
    stewart_controller *c18 = new_controller(STEWART_MODE_DEFAULT);
    stewart_controller *c12 = new_controller(STEWART_MODE_DEFAULT);
    stewart_controller *cp = new_controller(STEWART_MODE_PAPER);
    CHECK_STATUS(stewart_controller_testing_no_disturbance(cp), STEWART_ERR_BAD_MODE);
    CHECK_STATUS(stewart_controller_testing_no_disturbance(NULL), STEWART_ERR_NULL_POINTER);
    CHECK_STATUS(stewart_controller_testing_no_disturbance(c12), STEWART_OK);
    CHECK_STATUS(stewart_controller_testing_no_disturbance(c12), STEWART_ERR_BAD_MODE);
    double xi[12], y[12], f[6], d12[6], d18[6], P12[STEWART_NE * STEWART_NE], P18[STEWART_NE * STEWART_NE];
    home_state(xi);
    xi[2] += 0.01;                  /* the truth 1 cm above the reference: the law pushes */
    measure(xi, y);
    for (int k = 0; k < 20; ++k) {
        CHECK_STATUS(stewart_controller_step(c18, y, STEWART_HOME_POSE, ZERO6, ZERO6, f), STEWART_OK);
        CHECK_STATUS(stewart_controller_step(c12, y, STEWART_HOME_POSE, ZERO6, ZERO6, f), STEWART_OK);
    }
    CHECK_STATUS(stewart_controller_disturbance(c12, d12), STEWART_OK);
    CHECK_STATUS(stewart_controller_disturbance(c18, d18), STEWART_OK);
    CHECK_STATUS(stewart_controller_estimator_covariance(c12, P12), STEWART_OK);
    CHECK_STATUS(stewart_controller_estimator_covariance(c18, P18), STEWART_OK);
    int d18_moved = 0;
    for (int i = 0; i < 6; ++i) {
        CHECK(d12[i] == 0.0);
        d18_moved |= d18[i] != 0.0;
    }
    CHECK(d18_moved);
    int cross18 = 0;
    for (int j = 0; j < STEWART_NE; ++j)
        for (int i = 0; i < STEWART_NE; ++i)
            if (i >= 12 || j >= 12) {
                CHECK(P12[i + STEWART_NE * j] == 0.0);
                cross18 |= P18[i + STEWART_NE * j] != 0.0;
            }
    CHECK(cross18);
    double P[144];
    CHECK_STATUS(stewart_controller_covariance(c12, P), STEWART_OK);
    CHECK(spd(P, 12));
    free(c18);
    free(c12);
    free(cp);
}

/* A bad channel costs that channel only: the rest of y is used, the forces
 * are computed, and each check (roll and pitch included) rejects what it should. */
static void test_bad_measurements(void)
{
    stewart_controller *c = new_controller(STEWART_MODE_DEFAULT);
    double xi[12], y[12], f[6], est[12], ybad[12];
    home_state(xi);
    measure(xi, y);
    /* before the first good step: a leg missing, nothing starts, home holding forces */
    memcpy(ybad, y, sizeof y);
    ybad[2] = NAN;
    CHECK_STATUS(stewart_controller_step(c, ybad, STEWART_HOME_POSE, ZERO6, ZERO6, f),
                 STEWART_WARN_MEASUREMENT_NONFINITE);
    CHECK(same(f, STEWART_HOME_HOLDING_FORCES, 6));
    CHECK(c->started == 0);
    CHECK_STATUS(stewart_controller_step(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f), STEWART_OK);

    struct { int index; double value; int status; } cases[] = {
        {0, INFINITY, STEWART_WARN_MEASUREMENT_NONFINITE},
        {11, NAN, STEWART_WARN_MEASUREMENT_NONFINITE},
        {3, 0.1, STEWART_WARN_MEASUREMENT_RANGE},                  /* leg far too short */
        {5, STEWART_MAX_LEG_LENGTH + 0.01, STEWART_WARN_MEASUREMENT_RANGE},
        {6, 1.3, STEWART_WARN_MEASUREMENT_RANGE},                  /* roll beyond the limit */
        {7, -1.3, STEWART_WARN_MEASUREMENT_RANGE},                 /* pitch beyond the limit */
        {8, -4.0, STEWART_WARN_MEASUREMENT_RANGE},                 /* yaw beyond pi */
        {10, 100.0, STEWART_WARN_MEASUREMENT_RANGE},               /* rate beyond full scale */
    };
    for (size_t n = 0; n < sizeof cases / sizeof cases[0]; ++n) {
        const int ch = cases[n].index;
        const int32_t rejected = counter(c, 1, ch), accepted_other = counter(c, 0, ch == 0 ? 1 : 0);
        const int32_t accepted_self = counter(c, 0, ch);
        memcpy(ybad, y, sizeof y);
        ybad[ch] = cases[n].value;
        CHECK_STATUS(stewart_controller_step(c, ybad, STEWART_HOME_POSE, ZERO6, ZERO6, f),
                     cases[n].status);
        CHECK(counter(c, 1, ch) == rejected + 1);                /* this channel: rejected */
        CHECK(counter(c, 0, ch) == accepted_self);
        CHECK(counter(c, 0, ch == 0 ? 1 : 0) == accepted_other + 1);   /* the others: used */
        /* forces computed, not held: at rest at home they hold the platform */
        for (int i = 0; i < 6; ++i) CHECK_NEAR(f[i], STEWART_HOME_HOLDING_FORCES[i], 1e-6);
        stewart_controller_estimate(c, est);
        for (int i = 0; i < 12; ++i) CHECK_NEAR(est[i], xi[i], 1e-6);
    }
    /* the rates' channels alone missing for long: the legs keep the pose, no
     * re-initialization, and the covariance stays bounded and SPD */
    memcpy(ybad, y, sizeof y);
    ybad[9] = ybad[10] = ybad[11] = NAN;
    for (int k = 0; k < 600; ++k)
        CHECK_STATUS(stewart_controller_step(c, ybad, STEWART_HOME_POSE, ZERO6, ZERO6, f),
                     STEWART_WARN_MEASUREMENT_NONFINITE);
    double Pfull[STEWART_NE * STEWART_NE];
    stewart_controller_estimator_covariance(c, Pfull);
    CHECK(spd(Pfull, STEWART_NE));
    for (int i = 0; i < STEWART_NE; ++i) CHECK(Pfull[i + STEWART_NE * i] < 1.0);
    CHECK(counter(c, 3, 0) == 0);
    CHECK_STATUS(stewart_controller_step(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f), STEWART_OK);
    free(c);
}

/* An in-range glitch (a plausible but wrong rate) fails the gate and is left out. */
static void test_gating(void)
{
    stewart_controller *c = new_controller(STEWART_MODE_DEFAULT);
    stewart_controller *p = new_controller(STEWART_MODE_PAPER);
    double xi[12], y[12], f[6], est[12], yg[12];
    home_state(xi);
    measure(xi, y);
    for (int k = 0; k < 50; ++k) {
        stewart_controller_step(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f);
        stewart_controller_step(p, y, STEWART_HOME_POSE, ZERO6, ZERO6, f);
    }
    memcpy(yg, y, sizeof y);
    yg[9] = STEWART_MAX_BODY_RATE;            /* exactly the plausibility limit: in range */
    for (int k = 0; k < 3; ++k)
        CHECK_STATUS(stewart_controller_step(c, yg, STEWART_HOME_POSE, ZERO6, ZERO6, f),
                     STEWART_WARN_GATED);
    CHECK(counter(c, 2, 9) == 3);
    stewart_controller_estimate(c, est);
    CHECK(fabs(est[9]) < 1e-6);               /* the roll rate estimate did not take it */
    /* the paper's filter has no gate: it takes the glitch */
    CHECK_STATUS(stewart_controller_step(p, yg, STEWART_HOME_POSE, ZERO6, ZERO6, f), STEWART_OK);
    stewart_controller_estimate(p, est);
    CHECK(fabs(est[9]) > 1.0);
    free(c);
    free(p);
}

static uint32_t conditions_of(const stewart_controller *c)
{
    uint32_t mask = 0xffffffffu;
    CHECK_STATUS(stewart_controller_conditions(c, &mask), STEWART_OK);
    return mask;
}

/* The step's conditions: every one of the sample (a NaN channel and a gated
 * one together), the status their most severe; the argument errors alone;
 * reset clears them; the read-out's own refusals. */
static void test_conditions(void)
{
    stewart_controller *c = new_controller(STEWART_MODE_DEFAULT);
    double xi[12], y[12], f[6], yb[12], dty[6];
    uint32_t mask = 7;
    home_state(xi);
    measure(xi, y);
    CHECK(conditions_of(c) == 0);
    for (int k = 0; k < 50; ++k)
        CHECK_STATUS(stewart_controller_step(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f), STEWART_OK);
    CHECK(conditions_of(c) == 0);
    memcpy(yb, y, sizeof y);
    yb[6] = NAN;                              /* roll dropped */
    yb[9] = STEWART_MAX_BODY_RATE;            /* roll rate in range, gated */
    CHECK_STATUS(stewart_controller_step(c, yb, STEWART_HOME_POSE, ZERO6, ZERO6, f),
                 STEWART_WARN_MEASUREMENT_NONFINITE);
    CHECK(conditions_of(c) == ((1u << STEWART_WARN_MEASUREMENT_NONFINITE) | (1u << STEWART_WARN_GATED)));
    yb[6] = 2.0;                              /* roll implausible, and the reference refused */
    double q_bad[6];
    memcpy(q_bad, STEWART_HOME_POSE, sizeof q_bad);
    q_bad[2] = 10.0;
    CHECK_STATUS(stewart_controller_step(c, yb, q_bad, ZERO6, ZERO6, f), STEWART_WARN_REFERENCE_REFUSED);
    CHECK(conditions_of(c) == ((1u << STEWART_WARN_MEASUREMENT_RANGE) | (1u << STEWART_WARN_GATED)
                               | (1u << STEWART_WARN_REFERENCE_REFUSED)));
    CHECK_STATUS(stewart_controller_step(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, NULL),
                 STEWART_ERR_NULL_POINTER);
    CHECK(conditions_of(c) == 1u << STEWART_ERR_NULL_POINTER);
    CHECK_STATUS(stewart_controller_step_duty(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f, dty),
                 STEWART_ERR_BAD_MODE);
    CHECK(conditions_of(c) == 1u << STEWART_ERR_BAD_MODE);
    CHECK_STATUS(stewart_controller_step(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f), STEWART_OK);
    CHECK(conditions_of(c) == 0);
    yb[6] = NAN;
    stewart_controller_step(c, yb, STEWART_HOME_POSE, ZERO6, ZERO6, f);
    CHECK(conditions_of(c) != 0);
    CHECK_STATUS(stewart_controller_reset(c), STEWART_OK);
    CHECK(conditions_of(c) == 0);
    /* the first step with a leg dropped: no start, the status and mask of the drop */
    yb[0] = NAN;
    CHECK_STATUS(stewart_controller_step(c, yb, STEWART_HOME_POSE, ZERO6, ZERO6, f),
                 STEWART_WARN_MEASUREMENT_NONFINITE);
    CHECK(conditions_of(c) == 1u << STEWART_WARN_MEASUREMENT_NONFINITE);
    CHECK_STATUS(stewart_controller_conditions(c, NULL), STEWART_ERR_NULL_POINTER);
    CHECK_STATUS(stewart_controller_conditions(NULL, &mask), STEWART_ERR_NULL_POINTER);
    CHECK(mask == 7);
    c->magic = 0;
    CHECK_STATUS(stewart_controller_conditions(c, &mask), STEWART_ERR_NOT_INITIALIZED);
    free(c);
}

/* Every leg missing for long: the estimate is lost, predicted meanwhile, and
 * re-initialized from forward kinematics when the legs return. */
static void test_lost_and_reinitialized(void)
{
    stewart_controller *c = new_controller(STEWART_MODE_DEFAULT);
    double xi[12], y[12], f[6], ybad[12], est[12], Pfull[STEWART_NE * STEWART_NE];
    home_state(xi);
    measure(xi, y);
    CHECK_STATUS(stewart_controller_step(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f), STEWART_OK);
    memcpy(ybad, y, sizeof y);
    for (int i = 0; i < 6; ++i) ybad[i] = NAN;
    for (int k = 1; k < STEWART_REINIT_SAMPLES; ++k)
        CHECK_STATUS(stewart_controller_step(c, ybad, STEWART_HOME_POSE, ZERO6, ZERO6, f),
                     STEWART_WARN_MEASUREMENT_NONFINITE);
    for (int k = 0; k < 6000; ++k)            /* a minute without legs */
        CHECK_STATUS(stewart_controller_step(c, ybad, STEWART_HOME_POSE, ZERO6, ZERO6, f),
                     STEWART_WARN_ESTIMATE_LOST);
    CHECK(c->lost == 1 && all_finite(f, 6));
    stewart_controller_estimator_covariance(c, Pfull);
    CHECK(all_finite(Pfull, STEWART_NE * STEWART_NE));
    /* the platform has moved meanwhile: the legs say where it is now */
    xi[0] = 0.01;
    xi[2] = 0.35;
    measure(xi, y);
    CHECK_STATUS(stewart_controller_step(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f),
                 STEWART_WARN_REINITIALIZED);
    CHECK(counter(c, 3, 0) == 1 && c->lost == 0);
    stewart_controller_estimate(c, est);
    for (int i = 0; i < 6; ++i) CHECK_NEAR(est[i], xi[i], 1e-9);
    for (int i = 6; i < 12; ++i) CHECK(est[i] == 0.0);
    stewart_controller_estimator_covariance(c, Pfull);
    CHECK(same(Pfull, STEWART_EKF_INITIAL_COVARIANCE, STEWART_NE * STEWART_NE));
    CHECK_STATUS(stewart_controller_step(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f), STEWART_OK);
    free(c);
}

/* An estimate that the legs contradict (several gated together) is lost and
 * re-initialized after STEWART_REINIT_CONTRADICTED_SAMPLES samples. */
static void test_contradicted_estimate(void)
{
    stewart_controller *c = new_controller(STEWART_MODE_DEFAULT);
    double xi[12], y[12], f[6], P[144], est[12], off[12];
    home_state(xi);
    measure(xi, y);
    CHECK_STATUS(stewart_controller_step(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f), STEWART_OK);
    for (int k = 0; k < 100; ++k) stewart_controller_step(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f);
    memcpy(off, xi, sizeof off);
    off[0] += 0.03;                                /* 3 cm off in x: every leg disagrees */
    for (int j = 0; j < 12; ++j)
        for (int i = 0; i < 12; ++i) P[i + 12 * j] = i == j ? 1e-10 : 0.0;   /* and sure of it */
    CHECK_STATUS(stewart_controller_set_estimate(c, off, P), STEWART_OK);
    for (int k = 1; k < STEWART_REINIT_CONTRADICTED_SAMPLES; ++k) {
        /* gated; the platform that does not move under the off estimate's
         * forces may also read as weak legs (16, more severe) */
        const int32_t st = stewart_controller_step(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f);
        uint32_t mask = 0;
        CHECK_STATUS(stewart_controller_conditions(c, &mask), STEWART_OK);
        CHECK(mask & (1u << STEWART_WARN_GATED));
        CHECK(st == STEWART_WARN_GATED || st == STEWART_WARN_LEG_WEAK);
    }
    CHECK_STATUS(stewart_controller_step(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f),
                 STEWART_WARN_REINITIALIZED);
    stewart_controller_estimate(c, est);
    for (int i = 0; i < 6; ++i) CHECK_NEAR(est[i], xi[i], 1e-9);
    free(c);
}

static void test_bad_reference(void)
{
    stewart_controller *c = new_controller(STEWART_MODE_DEFAULT);
    stewart_controller *h = new_controller(STEWART_MODE_DEFAULT);   /* given the held pose */
    double xi[12], y[12], f[6], fh[6], q_bad[6], qd_bad[6], qdd_bad[6], est[12], est2[12];
    double q_up[6];
    home_state(xi);
    measure(xi, y);
    memcpy(q_up, STEWART_HOME_POSE, sizeof q_up);
    q_up[2] += 0.01;
    CHECK_STATUS(stewart_controller_step(c, y, q_up, ZERO6, ZERO6, f), STEWART_OK);
    CHECK_STATUS(stewart_controller_step(h, y, q_up, ZERO6, ZERO6, fh), STEWART_OK);
    memcpy(q_bad, STEWART_HOME_POSE, sizeof q_bad);
    q_bad[2] = 0.6;                                   /* every leg beyond its maximum */
    memcpy(qd_bad, ZERO6, sizeof qd_bad);
    memcpy(qdd_bad, ZERO6, sizeof qdd_bad);
    qdd_bad[2] = 1e3;                                 /* far beyond the acceleration limit */
    stewart_controller_estimate(c, est);
    xi[2] += 0.0005;                                  /* the estimator still runs */
    measure(xi, y);
    const double *refs[3][3] = {{q_bad, ZERO6, ZERO6}, {q_up, qd_bad, ZERO6}, {q_up, ZERO6, qdd_bad}};
    for (int n = 0; n < 3; ++n) {
        if (n == 1) qd_bad[4] = NAN;
        CHECK_STATUS(stewart_controller_step(c, y, refs[n][0], refs[n][1], refs[n][2], f),
                     STEWART_WARN_REFERENCE_REFUSED);
        CHECK_STATUS(stewart_controller_step(h, y, q_up, ZERO6, ZERO6, fh), STEWART_OK);
        CHECK(same(f, fh, 6));                        /* the last valid pose, held at rest */
    }
    stewart_controller_estimate(c, est2);
    CHECK(est2[2] > est[2] + 0.0002);
    qd_bad[4] = STEWART_MAX_REFERENCE_RATE[4] * 1.01;     /* just too fast */
    CHECK_STATUS(stewart_controller_step(c, y, q_up, qd_bad, ZERO6, f), STEWART_WARN_REFERENCE_REFUSED);
    qd_bad[4] = STEWART_MAX_REFERENCE_RATE[4] * 0.99;     /* just allowed */
    CHECK_STATUS(stewart_controller_step(c, y, q_up, qd_bad, ZERO6, f), STEWART_OK);
    /* no valid reference ever: the estimate's pose is held */
    stewart_controller *d = new_controller(STEWART_MODE_DEFAULT);
    CHECK_STATUS(stewart_controller_step(d, y, q_bad, ZERO6, ZERO6, f), STEWART_WARN_REFERENCE_REFUSED);
    CHECK(all_finite(f, 6));
    free(c);
    free(h);
    free(d);
}

static void test_forward_kinematics_failure(void)
{
    stewart_controller *c = new_controller(STEWART_MODE_DEFAULT);
    double y[12] = {0.27, 0.47, 0.27, 0.47, 0.27, 0.47, 0, 0, 0, 0, 0, 0};   /* no such pose */
    double f[6];
    CHECK_STATUS(stewart_controller_step(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f),
                 STEWART_ERR_FORWARD_KINEMATICS);
    CHECK(same(f, STEWART_HOME_HOLDING_FORCES, 6));
    CHECK(c->started == 0);
    double xi[12];
    home_state(xi);
    measure(xi, y);
    CHECK_STATUS(stewart_controller_step(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f), STEWART_OK);
    free(c);
}

/* cond_1(J^T) at the home pose turned by psi about z */
static double condition_at(double psi)
{
    double q[6], jt[36], jinv[36];
    int piv[6];
    memcpy(q, STEWART_HOME_POSE, sizeof q);
    q[5] = psi;
    double w[stewart_leg_jacobian_SZ_W + 1], j[36];
    const casadi_real *arg[stewart_leg_jacobian_SZ_ARG + 1] = {q};
    casadi_real *res[stewart_leg_jacobian_SZ_RES + 1] = {j};
    casadi_int iw[stewart_leg_jacobian_SZ_IW + 1];
    stewart_leg_jacobian(arg, res, iw, w, 0);
    sl_transpose(6, 6, j, jt);
    const double n1 = sl_norm1(6, 6, jt);
    if (sl_lu(6, jt, piv)) return INFINITY;
    sl_lu_inverse(6, jt, piv, jinv);
    return n1 * sl_norm1(6, 6, jinv);
}

/* Turned by 90 degrees about z the platform is singular (det J = 0): the law
 * refuses just above the condition limit, and works just below it. */
static void test_ill_conditioned(void)
{
    double lo = 1.5, hi = 1.5707963267948966;       /* cond(lo) < limit < cond(hi) */
    for (int it = 0; it < 80; ++it) {
        const double mid = 0.5 * (lo + hi);
        if (condition_at(mid) < STEWART_MAX_JACOBIAN_CONDITION) lo = mid; else hi = mid;
    }
    double below = 1.5, above = 1.5707963267948966;   /* cond 0.5x and 2x the limit */
    for (int it = 0; it < 80; ++it) {
        const double mid = 0.5 * (below + lo);
        if (condition_at(mid) < 0.5 * STEWART_MAX_JACOBIAN_CONDITION) below = mid; else lo = mid;
    }
    for (int it = 0; it < 80; ++it) {
        const double mid = 0.5 * (hi + above);
        if (condition_at(mid) < 2.0 * STEWART_MAX_JACOBIAN_CONDITION) hi = mid; else above = mid;
    }
    CHECK(condition_at(below) < STEWART_MAX_JACOBIAN_CONDITION);
    CHECK(condition_at(above) > STEWART_MAX_JACOBIAN_CONDITION);
    const double psis[2] = {below, above};
    for (int n = 0; n < 2; ++n) {
        stewart_controller *c = new_controller(STEWART_MODE_DEFAULT);
        double xi[12], y[12], f[6], f_good[6], P[144], est[12], q_ref[6];
        home_state(xi);
        measure(xi, y);
        CHECK_STATUS(stewart_controller_step(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f_good),
                     STEWART_OK);
        xi[5] = psis[n];
        measure(xi, y);
        p0_block(STEWART_MODE_DEFAULT, P);
        CHECK_STATUS(stewart_controller_set_estimate(c, xi, P), STEWART_OK);
        memcpy(q_ref, xi, sizeof q_ref);
        const int32_t st = stewart_controller_step(c, y, q_ref, ZERO6, ZERO6, f);
        if (n == 0) {
            CHECK(st == STEWART_OK);
            CHECK(!same(f, f_good, 6));
        } else {
            CHECK(st == STEWART_ERR_ILL_CONDITIONED);
            CHECK(same(f, f_good, 6));                 /* the last good forces */
        }
        stewart_controller_estimate(c, est);
        CHECK(all_finite(est, 12));
        CHECK_NEAR(est[5], psis[n], 1e-9);              /* the estimator ran */
        free(c);
    }
}

/* set_estimate refuses what it cannot use, and changes nothing. */
static void test_set_estimate_refusals(void)
{
    stewart_controller *c = new_controller(STEWART_MODE_DEFAULT);
    double xi[12], y[12], f[6], P[144], bad[144], est[12], xi_bad[12];
    home_state(xi);
    measure(xi, y);
    CHECK_STATUS(stewart_controller_step(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f), STEWART_OK);
    stewart_controller_estimate(c, est);
    p0_block(STEWART_MODE_DEFAULT, P);
    memcpy(bad, P, sizeof bad);
    bad[1] = 1e-3;                                          /* not symmetric */
    CHECK_STATUS(stewart_controller_set_estimate(c, xi, bad), STEWART_ERR_BAD_ARGUMENT);
    memcpy(bad, P, sizeof bad);
    bad[0] += 1.0; bad[13] += 1.0; bad[1] += 2.0; bad[12] += 2.0;  /* x-y block [[1,2],[2,1]] */
    CHECK_STATUS(stewart_controller_set_estimate(c, xi, bad), STEWART_ERR_BAD_ARGUMENT);
    memcpy(bad, P, sizeof bad);
    bad[13] = -1.0;                                         /* negative variance */
    CHECK_STATUS(stewart_controller_set_estimate(c, xi, bad), STEWART_ERR_BAD_ARGUMENT);
    memcpy(xi_bad, xi, sizeof xi_bad);
    xi_bad[2] = 5.0;                                        /* finite but absurd */
    CHECK_STATUS(stewart_controller_set_estimate(c, xi_bad, P), STEWART_ERR_BAD_ARGUMENT);
    xi_bad[2] = NAN;
    CHECK_STATUS(stewart_controller_set_estimate(c, xi_bad, P), STEWART_ERR_NUMERIC);
    double est2[12];
    stewart_controller_estimate(c, est2);
    CHECK(same(est, est2, 12));
    free(c);
}

/* Overflow in the prediction: the state is left as it was, the estimate is
 * marked lost, and the next good leg lengths bring it back. The estimate
 * moves (x velocity 0.05 m/s, so that the prediction changes it): the one
 * left is the one before the step, not the step's half-done prediction. */
static void test_numeric_failure(void)
{
    stewart_controller *c = new_controller(STEWART_MODE_DEFAULT);
    double xi[12], moving[12], y[12], f[6], f_good[6], P[144], P_after[144], est[12];
    home_state(xi);
    measure(xi, y);
    CHECK_STATUS(stewart_controller_step(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f_good), STEWART_OK);
    memset(P, 0, sizeof P);
    for (int i = 0; i < 12; ++i) P[i + 12 * i] = 1.79e308;     /* Phi P Phi^T exceeds DBL_MAX */
    memcpy(moving, xi, sizeof moving);
    moving[6] = 0.05;
    CHECK_STATUS(stewart_controller_set_estimate(c, moving, P), STEWART_OK);
    CHECK_STATUS(stewart_controller_step(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f), STEWART_ERR_NUMERIC);
    CHECK(same(f, f_good, 6));
    stewart_controller_covariance(c, P_after);
    stewart_controller_estimate(c, est);
    CHECK(same(P_after, P, 144));
    CHECK(same(est, moving, 12));
    CHECK(c->lost == 1);
    CHECK_STATUS(stewart_controller_step(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f),
                 STEWART_WARN_REINITIALIZED);
    CHECK_STATUS(stewart_controller_step(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f), STEWART_OK);
    free(c);
}

/* M a = J^T F - h at the estimate, solved here on its own */
static void saturated_acceleration(const double *est, const double *f, double *a)
{
    double m[36], hb[6], j[36];
    double w[stewart_dynamics_terms_SZ_W + 1];
    const casadi_real *arg[stewart_dynamics_terms_SZ_ARG + 1] = {est, est + 6};
    casadi_real *res[stewart_dynamics_terms_SZ_RES + 1] = {m, hb, j};
    casadi_int iw[stewart_dynamics_terms_SZ_IW + 1];
    stewart_dynamics_terms(arg, res, iw, w, 0);
    double aug[6][7];
    for (int r = 0; r < 6; ++r) {
        double s = -hb[r];
        for (int l = 0; l < 6; ++l) s += j[l + 6 * r] * f[l];
        for (int k = 0; k < 6; ++k) aug[r][k] = m[r + 6 * k];
        aug[r][6] = s;
    }
    for (int k = 0; k < 6; ++k)                    /* Gauss-Jordan, M is SPD */
        for (int r = 0; r < 6; ++r) {
            if (r == k) continue;
            const double g = aug[r][k] / aug[k][k];
            for (int q = k; q < 7; ++q) aug[r][q] -= g * aug[k][q];
        }
    for (int r = 0; r < 6; ++r) a[r] = aug[r][6] / aug[r][r];
}

/* A yaw rate far off makes the law ask for forces beyond both limits: they
 * are clamped to exactly -50 and +50 N, and the next prediction uses the
 * acceleration of the clamped forces as the legs are expected to deliver
 * them, (1 + e_hat) f (the paper's: u itself). */
static void test_saturation_at_both_limits(void)
{
    for (int mode = 0; mode < 2; ++mode) {
        stewart_controller *c = new_controller(mode);
        double xi[12], y[12], f[6], P[144], est[12], a[6];
        home_state(xi);
        measure(xi, y);
        CHECK_STATUS(stewart_controller_step(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f),
                     STEWART_OK);
        double xs[12];
        memcpy(xs, xi, sizeof xs);
        xs[11] = 200.0;                             /* estimated yaw rate, rad/s */
        p0_block(mode, P);
        CHECK_STATUS(stewart_controller_set_estimate(c, xs, P), STEWART_OK);
        const int32_t st = stewart_controller_step(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f);
        CHECK(st == STEWART_OK || st == STEWART_WARN_GATED);
        int lo = 0, hi = 0;
        for (int i = 0; i < 6; ++i) {
            lo += f[i] == STEWART_MIN_FORCE;
            hi += f[i] == STEWART_MAX_FORCE;
            CHECK(f[i] >= STEWART_MIN_FORCE && f[i] <= STEWART_MAX_FORCE);
        }
        CHECK(lo >= 1 && hi >= 1);
        stewart_controller_estimate(c, est);
        if (mode == STEWART_MODE_DEFAULT) {
            /* the forces the legs are expected to deliver: (1 + e_hat) f, e_hat clamped */
            double e[6], fexp[6];
            CHECK_STATUS(stewart_controller_leg_effectiveness(c, e), STEWART_OK);
            for (int i = 0; i < 6; ++i) {
                const double ei = e[i] < STEWART_LEG_EFFECTIVENESS_MIN ? STEWART_LEG_EFFECTIVENESS_MIN
                                  : e[i] > STEWART_LEG_EFFECTIVENESS_MAX ? STEWART_LEG_EFFECTIVENESS_MAX : e[i];
                fexp[i] = (1.0 + ei) * f[i];
            }
            saturated_acceleration(est, fexp, a);
            for (int i = 0; i < 6; ++i) CHECK_NEAR(c->accel[i], a[i], 1e-9 * (1.0 + fabs(a[i])));
        } else {                                    /* u = -K (xi_hat - xi_des) */
            for (int i = 0; i < 6; ++i) {
                double u = 0.0;
                for (int k = 0; k < 12; ++k) {
                    const double ref = k < 6 ? STEWART_HOME_POSE[k] : 0.0;
                    u -= STEWART_LQR_PAPER_GAIN[i + 6 * k] * (est[k] - ref);
                }
                CHECK_NEAR(c->accel[i], u, 1e-9 * (1.0 + fabs(u)));
            }
        }
        free(c);
    }
}

/* reset restarts from forward kinematics; feed-forward changes the forces. */
static void test_reset_and_feedforward(void)
{
    stewart_controller *c = new_controller(STEWART_MODE_DEFAULT);
    double xi[12], y[12], f1[6], f2[6], est[12], qdd[6] = {0, 0, 1.0, 0, 0, 0};
    home_state(xi);
    measure(xi, y);
    CHECK_STATUS(stewart_controller_step(c, y, STEWART_HOME_POSE, ZERO6, qdd, f1), STEWART_OK);
    CHECK_STATUS(stewart_controller_reset(c), STEWART_OK);
    CHECK(c->started == 0);
    CHECK_STATUS(stewart_controller_set_feedforward(c, 0), STEWART_OK);
    CHECK_STATUS(stewart_controller_step(c, y, STEWART_HOME_POSE, ZERO6, qdd, f2), STEWART_OK);
    stewart_controller_estimate(c, est);
    for (int i = 0; i < 12; ++i) CHECK_NEAR(est[i], xi[i], 1e-10);
    /* without feed-forward the upward acceleration is ignored: holding forces */
    for (int i = 0; i < 6; ++i) CHECK_NEAR(f2[i], STEWART_HOME_HOLDING_FORCES[i], 1e-9);
    /* with it the legs push harder (all six share the vertical load) */
    for (int i = 0; i < 6; ++i) CHECK(f1[i] > f2[i] + 0.05);
    free(c);
}

/* Two controllers interleaved give bit-identical results to each run alone
 * (the same status too: the wander, moved without its forces, contradicts the
 * model, and the leg-effectiveness estimate may declare a weak leg). */
static void test_instances_are_independent(void)
{
    enum { N = 60 };
    static double fa[N][6], fb[N][6];
    static int32_t sa[N];
    double xi[12], y[12], yb[12], f[6];
    stewart_controller *a = new_controller(STEWART_MODE_DEFAULT);
    stewart_controller *b = new_controller(STEWART_MODE_PAPER);
    home_state(xi);
    for (int k = 0; k < N; ++k) {
        wander(xi, k, 0.1);
        measure(xi, y);
        sa[k] = stewart_controller_step(a, y, STEWART_HOME_POSE, ZERO6, ZERO6, fa[k]);
        CHECK(sa[k] == STEWART_OK || sa[k] == STEWART_WARN_LEG_WEAK);
    }
    stewart_controller_init(a, (int32_t)sizeof *a, STEWART_MODE_DEFAULT);
    for (int k = 0; k < N; ++k) {
        wander(xi, k, 0.1);
        measure(xi, y);
        memcpy(yb, y, sizeof y);
        yb[0] += 0.001;
        stewart_controller_step(b, yb, STEWART_HOME_POSE, ZERO6, ZERO6, fb[k]);
        CHECK_STATUS(stewart_controller_step(a, y, STEWART_HOME_POSE, ZERO6, ZERO6, f), sa[k]);
        CHECK(same(f, fa[k], 6));
    }
    CHECK(!same(fa[N - 1], fb[N - 1], 6));
    free(a);
    free(b);
}

/* The memory holds no pointer between calls: a byte copy (what LabVIEW makes
 * when it copies the array) is a controller of its own, in the same state. */
static void test_byte_copy_is_a_snapshot(void)
{
    enum { N = 40 };
    double xi[12], y[12], fa[6], fb[6];
    stewart_controller *a = new_controller(STEWART_MODE_DEFAULT);
    stewart_controller *b = malloc(sizeof *b);
    home_state(xi);
    for (int k = 0; k < 2 * N; ++k) {
        wander(xi, k, 0.07);
        measure(xi, y);
        if (k == N) memcpy(b, a, sizeof *a);
        CHECK_STATUS(stewart_controller_step(a, y, STEWART_HOME_POSE, ZERO6, ZERO6, fa), STEWART_OK);
        if (k >= N) {
            CHECK_STATUS(stewart_controller_step(b, y, STEWART_HOME_POSE, ZERO6, ZERO6, fb),
                         STEWART_OK);
            CHECK(same(fa, fb, 6));
        }
    }
    memset(a, 0, sizeof *a);                   /* the copy does not depend on the original */
    CHECK_STATUS(stewart_controller_step(b, y, STEWART_HOME_POSE, ZERO6, ZERO6, fb), STEWART_OK);
    free(a);
    free(b);
}

/* ---- the drive stage ------------------------------------------------------ */

static const int32_t STAGES[4] = {STEWART_DRIVE_STAGE_STATIC, STEWART_DRIVE_STAGE_FEEDFORWARD,
                                  STEWART_DRIVE_STAGE_GOVERNED, STEWART_DRIVE_STAGE_SERVO};

static int zero6(const double *d) { return same(d, ZERO6, 6); }

static int duties_valid(const double *d)
{
    for (int i = 0; i < 6; ++i)
        if (!(isfinite(d[i]) && d[i] >= -1.0 && d[i] <= 1.0)) return 0;
    return 1;
}

/* the statuses whose forces are the fallback forces */
static int is_fallback_status(int32_t st)
{
    return st == STEWART_ERR_NULL_POINTER || st == STEWART_ERR_NOT_INITIALIZED ||
           st == STEWART_ERR_BAD_MODE || st == STEWART_ERR_FORWARD_KINEMATICS ||
           st == STEWART_ERR_ILL_CONDITIONED || st == STEWART_ERR_NUMERIC;
}

static stewart_controller *new_driven(int mode, int32_t stage)
{
    stewart_controller *c = new_controller(mode);
    CHECK_STATUS(stewart_controller_set_drive(c, stage), STEWART_OK);
    return c;
}

/* set_drive's refusals; step_duty without a drive stage, with NULL arguments
 * or uninitialized memory: fallback forces, zero duties, nothing changed. */
static void test_drive_stage_api(void)
{
    stewart_controller *c = new_controller(STEWART_MODE_DEFAULT);
    double xi[12], y[12], f[6], d[6];
    home_state(xi);
    measure(xi, y);
    CHECK(c->drive == STEWART_DRIVE_STAGE_NONE);                 /* init's default */
    CHECK_STATUS(stewart_controller_set_drive(c, 5), STEWART_ERR_BAD_MODE);
    CHECK_STATUS(stewart_controller_set_drive(c, -1), STEWART_ERR_BAD_MODE);
    CHECK(c->drive == STEWART_DRIVE_STAGE_NONE);
    CHECK_STATUS(stewart_controller_set_drive(NULL, 1), STEWART_ERR_NULL_POINTER);
    for (int i = 0; i < 6; ++i) d[i] = 0.5;
    CHECK_STATUS(stewart_controller_step_duty(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f, d),
                 STEWART_ERR_BAD_MODE);
    CHECK(zero6(d) && same(f, STEWART_HOME_HOLDING_FORCES, 6) && c->started == 0);
    CHECK_STATUS(stewart_controller_set_drive(c, STEWART_DRIVE_STAGE_STATIC), STEWART_OK);
    for (int i = 0; i < 6; ++i) d[i] = 0.5;
    CHECK_STATUS(stewart_controller_step_duty(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f, NULL),
                 STEWART_ERR_NULL_POINTER);
    CHECK(same(f, STEWART_HOME_HOLDING_FORCES, 6) && c->started == 0);
    CHECK_STATUS(stewart_controller_step_duty(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, NULL, d),
                 STEWART_ERR_NULL_POINTER);
    CHECK(zero6(d));
    for (int i = 0; i < 6; ++i) d[i] = 0.5;
    CHECK_STATUS(stewart_controller_step_duty(c, NULL, STEWART_HOME_POSE, ZERO6, ZERO6, f, d),
                 STEWART_ERR_NULL_POINTER);
    CHECK(zero6(d) && c->started == 0);
    /* at rest at home: the duties that hold the platform, small and of one sign
     * (every leg pushes up the same load) */
    CHECK_STATUS(stewart_controller_step_duty(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f, d),
                 STEWART_OK);
    CHECK(duties_valid(d));
    for (int i = 0; i < 6; ++i) CHECK(d[i] > 0.0 && d[i] < 0.5);
    /* step without duties: the same forces as step_duty */
    stewart_controller *e = new_driven(STEWART_MODE_DEFAULT, STEWART_DRIVE_STAGE_STATIC);
    double fe[6];
    CHECK_STATUS(stewart_controller_step(e, y, STEWART_HOME_POSE, ZERO6, ZERO6, fe), STEWART_OK);
    CHECK(same(f, fe, 6));
    memset(e, 0xAB, sizeof *e);                                   /* not a controller */
    for (int i = 0; i < 6; ++i) d[i] = 0.5;
    CHECK_STATUS(stewart_controller_step_duty(e, y, STEWART_HOME_POSE, ZERO6, ZERO6, f, d),
                 STEWART_ERR_NOT_INITIALIZED);
    CHECK(zero6(d) && same(f, STEWART_HOME_HOLDING_FORCES, 6));
    CHECK_STATUS(stewart_controller_set_drive(e, 1), STEWART_ERR_NOT_INITIALIZED);
    /* a drive stage outside the enum in the memory: not a controller either */
    CHECK_STATUS(stewart_controller_init(e, (int32_t)sizeof *e, STEWART_MODE_DEFAULT), STEWART_OK);
    e->drive = 9;
    CHECK_STATUS(stewart_controller_step(e, y, STEWART_HOME_POSE, ZERO6, ZERO6, f),
                 STEWART_ERR_NOT_INITIALIZED);
    free(c);
    free(e);
}

/* Garbage in (NaN, infinite and absurd readings and references, an estimated
 * motion so fast that the forces saturate at both limits): the duties are
 * always finite and in [-1, 1], and 0 whenever the forces are the fallback. */
static void test_duties_for_garbage_input(void)
{
    const double garbage[] = {NAN, INFINITY, -INFINITY, 1e300, -1e300, 1e6, 0.0, -0.3};
    const int ng = (int)(sizeof garbage / sizeof garbage[0]);
    unsigned seed = 12345u;
    for (int m = 0; m < 2; ++m)
        for (int n = 0; n < 4; ++n) {
            stewart_controller *c = new_driven(m, STAGES[n]);
            double xi[12], y[12], yb[12], f[6], d[6], q[6], qd[6], qdd[6], P[144];
            home_state(xi);
            measure(xi, y);
            CHECK_STATUS(stewart_controller_step_duty(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f, d),
                         STEWART_OK);
            /* forces at both limits: an estimated yaw rate of 200 rad/s */
            xi[11] = 200.0;
            p0_block(m, P);
            CHECK_STATUS(stewart_controller_set_estimate(c, xi, P), STEWART_OK);
            const int32_t st = stewart_controller_step_duty(c, y, STEWART_HOME_POSE, ZERO6, ZERO6,
                                                            f, d);
            CHECK(st == STEWART_OK || st == STEWART_WARN_GATED);
            int at_limit = 0, at_full = 0;
            for (int i = 0; i < 6; ++i) {
                at_limit += f[i] == STEWART_MIN_FORCE || f[i] == STEWART_MAX_FORCE;
                at_full += fabs(d[i]) == 1.0;
            }
            CHECK(at_limit >= 2 && at_full >= 1 && duties_valid(d));
            xi[11] = 0.0;
            /* random garbage, channel by channel and in the reference */
            for (int k = 0; k < 400; ++k) {
                memcpy(yb, y, sizeof y);
                memcpy(q, STEWART_HOME_POSE, sizeof q);
                memset(qd, 0, sizeof qd);
                memset(qdd, 0, sizeof qdd);
                for (int r = 0; r < 3; ++r) {
                    seed = seed * 1103515245u + 12345u;
                    const int which = (int)((seed >> 8) % 30), g = (int)((seed >> 20) % (unsigned)ng);
                    if (which < 12) yb[which] = garbage[g];
                    else if (which < 18) q[which - 12] = garbage[g];
                    else if (which < 24) qd[which - 18] = garbage[g];
                    else qdd[which - 24] = garbage[g];
                }
                const int32_t s = stewart_controller_step_duty(c, yb, q, qd, qdd, f, d);
                CHECK(all_finite(f, 6) && duties_valid(d));
                if (is_fallback_status(s)) CHECK(zero6(d));
            }
            free(c);
        }
}

/* The law fails (forward kinematics, an ill-conditioned Jacobian, a numeric
 * failure): the fallback forces, and zero duties. */
static void test_zero_duty_on_failed_law(void)
{
    for (int n = 0; n < 4; ++n) {
        double xi[12], y[12], f[6], f_good[6], d[6], P[144];
        /* no pose fits the legs */
        stewart_controller *c = new_driven(STEWART_MODE_DEFAULT, STAGES[n]);
        double y_fk[12] = {0.27, 0.47, 0.27, 0.47, 0.27, 0.47, 0, 0, 0, 0, 0, 0};
        for (int i = 0; i < 6; ++i) d[i] = 0.5;
        CHECK_STATUS(stewart_controller_step_duty(c, y_fk, STEWART_HOME_POSE, ZERO6, ZERO6, f, d),
                     STEWART_ERR_FORWARD_KINEMATICS);
        CHECK(zero6(d) && same(f, STEWART_HOME_HOLDING_FORCES, 6));
        /* overflow in the prediction after a good step */
        home_state(xi);
        measure(xi, y);
        CHECK_STATUS(stewart_controller_step_duty(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f_good, d),
                     STEWART_OK);
        CHECK(!zero6(d));
        memset(P, 0, sizeof P);
        for (int i = 0; i < 12; ++i) P[i + 12 * i] = 1.79e308;
        CHECK_STATUS(stewart_controller_set_estimate(c, xi, P), STEWART_OK);
        CHECK_STATUS(stewart_controller_step_duty(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f, d),
                     STEWART_ERR_NUMERIC);
        CHECK(zero6(d) && same(f, f_good, 6));
        CHECK_STATUS(stewart_controller_step_duty(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f, d),
                     STEWART_WARN_REINITIALIZED);
        CHECK(!zero6(d) && duties_valid(d));
        free(c);
    }
    /* turned 90 degrees about z, the Jacobian is singular: fallback, zero duties */
    for (int n = 0; n < 4; ++n) {
        stewart_controller *c = new_driven(STEWART_MODE_DEFAULT, STAGES[n]);
        double xi[12], y[12], f[6], f_good[6], d[6], P[144], q_ref[6];
        home_state(xi);
        measure(xi, y);
        CHECK_STATUS(stewart_controller_step_duty(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f_good, d),
                     STEWART_OK);
        xi[5] = 1.5707963267948966;
        measure(xi, y);
        p0_block(STEWART_MODE_DEFAULT, P);
        CHECK_STATUS(stewart_controller_set_estimate(c, xi, P), STEWART_OK);
        memcpy(q_ref, xi, sizeof q_ref);
        CHECK_STATUS(stewart_controller_step_duty(c, y, q_ref, ZERO6, ZERO6, f, d),
                     STEWART_ERR_ILL_CONDITIONED);
        CHECK(zero6(d) && same(f, f_good, 6));
        free(c);
    }
}

/* the largest |J(q) dq| over the legs, J the leg Jacobian at q */
static double leg_travel(const double *q, const double *dq)
{
    double w[stewart_leg_jacobian_SZ_W + 1], j[36];
    const casadi_real *arg[stewart_leg_jacobian_SZ_ARG + 1] = {q};
    casadi_real *res[stewart_leg_jacobian_SZ_RES + 1] = {j};
    casadi_int iw[stewart_leg_jacobian_SZ_IW + 1];
    stewart_leg_jacobian(arg, res, iw, w, 0);
    double mx = 0.0;
    for (int l = 0; l < 6; ++l) {
        double s = 0.0;
        for (int i = 0; i < 6; ++i) s += j[l + 6 * i] * dq[i];
        if (fabs(s) > mx) mx = fabs(s);
    }
    return mx;
}

/* The governor: towards a reference 3 cm up it asks the legs for exactly
 * STEWART_GOVERNOR_LEG_SPEED (at most), sample after sample, until the
 * reference is reachable; from then on the law gets the reference itself
 * (pose, velocity, acceleration): a byte copy switched to the ungoverned
 * feed-forward stage gives bit-identical forces and duties. The readings stay
 * at home while the law drives the legs up (an open loop): to the
 * effectiveness estimate the legs deliver nothing, and after about 60 samples
 * it declares a weak leg (16), in both instances alike. */
static int ok_or_weak(int32_t a, int32_t b)
{
    return a == b && (a == STEWART_OK || a == STEWART_WARN_LEG_WEAK);
}

static void test_governor(void)
{
    stewart_controller *c = new_driven(STEWART_MODE_DEFAULT, STEWART_DRIVE_STAGE_GOVERNED);
    stewart_controller *u = malloc(sizeof *u);
    double xi[12], y[12], f[6], d[6], fu[6], du[6], q_up[6], gov[6], dq[6], est[12];
    const double reach = STEWART_GOVERNOR_LEG_SPEED * STEWART_SAMPLE_TIME;
    home_state(xi);
    measure(xi, y);
    memcpy(q_up, STEWART_HOME_POSE, sizeof q_up);
    q_up[2] += 0.03;
    CHECK(c->governor_started == 0);
    CHECK_STATUS(stewart_controller_step_duty(c, y, q_up, ZERO6, ZERO6, f, d), STEWART_OK);
    CHECK(c->governor_started == 1);
    stewart_controller_estimate(c, est);
    for (int i = 0; i < 6; ++i) dq[i] = c->governor[i] - est[i];   /* it starts at the estimate */
    CHECK_NEAR(leg_travel(est, dq), reach, 1e-12 * reach);
    int k = 1, limited = 1, differed = 0;
    for (; k < 1000; ++k) {
        memcpy(gov, c->governor, sizeof gov);
        memcpy(u, c, sizeof *c);                                 /* the same state, ungoverned */
        CHECK_STATUS(stewart_controller_set_drive(u, STEWART_DRIVE_STAGE_FEEDFORWARD), STEWART_OK);
        const int32_t sc = stewart_controller_step_duty(c, y, q_up, ZERO6, ZERO6, f, d);
        CHECK(ok_or_weak(sc, stewart_controller_step_duty(u, y, q_up, ZERO6, ZERO6, fu, du)));
        CHECK(duties_valid(d));
        if (same(c->governor, q_up, 6)) break;                  /* reachable: passed through */
        for (int i = 0; i < 6; ++i) dq[i] = c->governor[i] - gov[i];
        const double speed = leg_travel(gov, dq) / STEWART_SAMPLE_TIME;
        limited &= fabs(speed - STEWART_GOVERNOR_LEG_SPEED) <= 1e-12 * STEWART_GOVERNOR_LEG_SPEED;
        differed += !same(f, fu, 6);
    }
    CHECK(limited);
    CHECK(differed == k - 1);                   /* the governor shaped every approaching step */
    /* 3 cm up takes about 3 cm / reach samples (the legs lean: a bit fewer) */
    CHECK(k > 0.5 * 0.03 / reach && k < 0.03 / reach + 2);
    /* reachable: the reference passes through, its velocity and acceleration too */
    double q[6], qd[6] = {0, 0, 0.01, 0, 0, 0}, qdd[6] = {0, 0, 0.02, 0, 0, 0};
    memcpy(q, q_up, sizeof q);
    for (int n = 0; n < 50; ++n) {
        q[2] += qd[2] * STEWART_SAMPLE_TIME;
        memcpy(u, c, sizeof *c);
        CHECK_STATUS(stewart_controller_set_drive(u, STEWART_DRIVE_STAGE_FEEDFORWARD), STEWART_OK);
        const int32_t sc = stewart_controller_step_duty(c, y, q, qd, qdd, f, d);
        CHECK(ok_or_weak(sc, stewart_controller_step_duty(u, y, q, qd, qdd, fu, du)));
        CHECK(same(f, fu, 6) && same(d, du, 6) && same(c->governor, q, 6));
    }
    /* reset (and set_drive) restart the governor */
    CHECK_STATUS(stewart_controller_reset(c), STEWART_OK);
    CHECK(c->governor_started == 0 && c->drive == STEWART_DRIVE_STAGE_GOVERNED);
    free(c);
    free(u);
}

int main(void)
{
    test_init();
    test_no_disturbance_hook();
    test_uninitialized_and_null();
    test_hover_in(STEWART_MODE_DEFAULT);
    test_hover_in(STEWART_MODE_PAPER);
    test_bad_measurements();
    test_gating();
    test_conditions();
    test_lost_and_reinitialized();
    test_contradicted_estimate();
    test_bad_reference();
    test_forward_kinematics_failure();
    test_ill_conditioned();
    test_set_estimate_refusals();
    test_numeric_failure();
    test_saturation_at_both_limits();
    test_reset_and_feedforward();
    test_instances_are_independent();
    test_byte_copy_is_a_snapshot();
    test_drive_stage_api();
    test_duties_for_garbage_input();
    test_zero_duty_on_failed_law();
    test_governor();
    return check_report("test_controller");
}
