/* Every status code of the controller API, the state each leaves behind, and
 * the independence of several controllers. */
#include <stdlib.h>
#include <string.h>

#include <stewart/stewart_controller.h>

#include "check.h"
#include "stewart.h"      /* the generated model: measurements of a known state */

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
    for (int s = 0; s <= STEWART_ERR_NUMERIC + 1; ++s) CHECK(stewart_status_message(s) != NULL);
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

/* A rejected measurement: time update only, forces held. */
static void test_bad_measurements(void)
{
    stewart_controller *c = new_controller(STEWART_MODE_DEFAULT);
    double xi[12], y[12], f[6], f_good[6], est[12], P_before[144], P[144];
    home_state(xi);
    xi[6] = 0.01;                    /* moving along x, so the prediction moves the estimate */
    measure(xi, y);
    /* before the first good step: nothing is started, forces = home holding forces */
    double ybad[12];
    memcpy(ybad, y, sizeof y);
    ybad[2] = NAN;
    CHECK_STATUS(stewart_controller_step(c, ybad, STEWART_HOME_POSE, ZERO6, ZERO6, f),
                 STEWART_ERR_MEASUREMENT_NONFINITE);
    CHECK(same(f, STEWART_HOME_HOLDING_FORCES, 6));
    CHECK(c->started == 0);
    for (int k = 0; k < 3; ++k)
        CHECK_STATUS(stewart_controller_step(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f_good), STEWART_OK);

    struct { int index; double value; int status; } cases[] = {
        {0, INFINITY, STEWART_ERR_MEASUREMENT_NONFINITE},
        {11, NAN, STEWART_ERR_MEASUREMENT_NONFINITE},
        {3, 0.1, STEWART_ERR_MEASUREMENT_RANGE},                  /* leg far too short */
        {5, STEWART_MAX_LEG_LENGTH + 0.01, STEWART_ERR_MEASUREMENT_RANGE},
        {7, 1.3, STEWART_ERR_MEASUREMENT_RANGE},                  /* tilt beyond the limit */
        {8, -4.0, STEWART_ERR_MEASUREMENT_RANGE},                 /* yaw beyond pi */
        {10, 100.0, STEWART_ERR_MEASUREMENT_RANGE},               /* rate beyond full scale */
    };
    for (size_t n = 0; n < sizeof cases / sizeof cases[0]; ++n) {
        stewart_controller_estimate(c, est);
        stewart_controller_covariance(c, P_before);
        memcpy(ybad, y, sizeof y);
        ybad[cases[n].index] = cases[n].value;
        CHECK_STATUS(stewart_controller_step(c, ybad, STEWART_HOME_POSE, ZERO6, ZERO6, f),
                     cases[n].status);
        CHECK(same(f, f_good, 6));
        /* the time update happened: covariance grew by at least Q, position moved by dt v */
        stewart_controller_covariance(c, P);
        for (int i = 0; i < 12; ++i) CHECK(P[i + 12 * i] > P_before[i + 12 * i]);
        double est2[12];
        stewart_controller_estimate(c, est2);
        CHECK_NEAR(est2[0] - est[0], STEWART_SAMPLE_TIME * est[6], 1e-9);
        CHECK(all_finite(est2, 12) && all_finite(P, 144));
    }
    /* a good measurement afterwards is accepted again */
    CHECK_STATUS(stewart_controller_step(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f), STEWART_OK);
    free(c);
}

static void test_bad_reference(void)
{
    stewart_controller *c = new_controller(STEWART_MODE_DEFAULT);
    double xi[12], y[12], f[6], f_good[6], q_bad[6], qd_bad[6], est[12], est2[12];
    home_state(xi);
    measure(xi, y);
    CHECK_STATUS(stewart_controller_step(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f_good), STEWART_OK);
    memcpy(q_bad, STEWART_HOME_POSE, sizeof q_bad);
    q_bad[2] = 0.6;                                   /* every leg beyond its maximum */
    /* the estimator still runs: the platform measured 2 mm higher moves the estimate */
    stewart_controller_estimate(c, est);
    xi[2] += 0.002;
    measure(xi, y);
    CHECK_STATUS(stewart_controller_step(c, y, q_bad, ZERO6, ZERO6, f), STEWART_ERR_REFERENCE);
    CHECK(same(f, f_good, 6));
    stewart_controller_estimate(c, est2);
    CHECK(est2[2] > est[2] + 0.001);
    memcpy(qd_bad, ZERO6, sizeof qd_bad);
    qd_bad[4] = NAN;
    CHECK_STATUS(stewart_controller_step(c, y, STEWART_HOME_POSE, qd_bad, ZERO6, f), STEWART_ERR_REFERENCE);
    CHECK(same(f, f_good, 6));
    CHECK(c->steps == 1);
    free(c);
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

/* Rotated by 90 degrees about z the platform is singular (det J = 0). */
static void test_ill_conditioned(void)
{
    stewart_controller *c = new_controller(STEWART_MODE_DEFAULT);
    double xi[12], y[12], f[6], f_good[6];
    home_state(xi);
    measure(xi, y);
    CHECK_STATUS(stewart_controller_step(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f_good), STEWART_OK);
    xi[5] = 1.5707963267948966;
    measure(xi, y);
    CHECK_STATUS(stewart_controller_set_estimate(c, xi, STEWART_EKF_INITIAL_COVARIANCE), STEWART_OK);
    CHECK_STATUS(stewart_controller_step(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f),
                 STEWART_ERR_ILL_CONDITIONED);
    CHECK(same(f, f_good, 6));
    double est[12];
    stewart_controller_estimate(c, est);
    CHECK(all_finite(est, 12));
    free(c);
}

/* An indefinite covariance makes H P H^T + R indefinite: the update is skipped. */
static void test_estimator_failure(void)
{
    stewart_controller *c = new_controller(STEWART_MODE_DEFAULT);
    double xi[12], y[12], f[6], f_good[6], P[144], est[12];
    home_state(xi);
    measure(xi, y);
    CHECK_STATUS(stewart_controller_step(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f_good), STEWART_OK);
    memcpy(P, STEWART_EKF_INITIAL_COVARIANCE, sizeof P);
    P[0] += 1.0; P[13] += 1.0; P[1] += 2.0; P[12] += 2.0;     /* x-y block [[1, 2], [2, 1]] */
    CHECK_STATUS(stewart_controller_set_estimate(c, xi, P), STEWART_OK);
    CHECK_STATUS(stewart_controller_step(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f), STEWART_ERR_ESTIMATOR);
    CHECK(same(f, f_good, 6));
    stewart_controller_estimate(c, est);
    CHECK(all_finite(est, 12));
    /* the estimate is the prediction of the state set (at rest: unchanged) */
    for (int i = 0; i < 12; ++i) CHECK_NEAR(est[i], xi[i], 1e-12);
    free(c);
}

/* Overflow in the prediction: the state is left exactly as it was. */
static void test_numeric_failure(void)
{
    stewart_controller *c = new_controller(STEWART_MODE_DEFAULT);
    double xi[12], y[12], f[6], f_good[6], P[144], P_after[144], est[12];
    home_state(xi);
    measure(xi, y);
    CHECK_STATUS(stewart_controller_step(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f_good), STEWART_OK);
    memset(P, 0, sizeof P);
    for (int i = 0; i < 12; ++i) P[i + 12 * i] = 1.79e308;     /* Phi P Phi^T exceeds DBL_MAX */
    CHECK_STATUS(stewart_controller_set_estimate(c, xi, P), STEWART_OK);
    CHECK_STATUS(stewart_controller_step(c, y, STEWART_HOME_POSE, ZERO6, ZERO6, f), STEWART_ERR_NUMERIC);
    CHECK(same(f, f_good, 6));
    stewart_controller_covariance(c, P_after);
    stewart_controller_estimate(c, est);
    CHECK(same(P_after, P, 144));
    CHECK(same(est, xi, 12));
    /* set_estimate refuses what it cannot use, and changes nothing */
    double bad[144];
    memcpy(bad, STEWART_EKF_INITIAL_COVARIANCE, sizeof bad);
    bad[1] = 1e-3;                                         /* not symmetric */
    CHECK_STATUS(stewart_controller_set_estimate(c, xi, bad), STEWART_ERR_ESTIMATOR);
    memcpy(bad, STEWART_EKF_INITIAL_COVARIANCE, sizeof bad);
    bad[13] = -1.0;                                        /* negative variance */
    CHECK_STATUS(stewart_controller_set_estimate(c, xi, bad), STEWART_ERR_ESTIMATOR);
    double xi_nan[12];
    memcpy(xi_nan, xi, sizeof xi_nan);
    xi_nan[3] = NAN;
    CHECK_STATUS(stewart_controller_set_estimate(c, xi_nan, STEWART_EKF_INITIAL_COVARIANCE),
                 STEWART_ERR_NUMERIC);
    stewart_controller_covariance(c, P_after);
    CHECK(same(P_after, P, 144));
    free(c);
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

/* Two controllers interleaved give bit-identical results to each run alone. */
static void test_instances_are_independent(void)
{
    enum { N = 60 };
    static double fa[N][6], fb[N][6];
    double xi[12], y[12], yb[12], f[6];
    stewart_controller *a = new_controller(STEWART_MODE_DEFAULT);
    stewart_controller *b = new_controller(STEWART_MODE_PAPER);
    home_state(xi);
    for (int k = 0; k < N; ++k) {
        xi[0] = 0.005 * sin(0.1 * k);
        measure(xi, y);
        stewart_controller_step(a, y, STEWART_HOME_POSE, ZERO6, ZERO6, fa[k]);
    }
    stewart_controller_init(a, (int32_t)sizeof *a, STEWART_MODE_DEFAULT);
    for (int k = 0; k < N; ++k) {
        xi[0] = 0.005 * sin(0.1 * k);
        measure(xi, y);
        memcpy(yb, y, sizeof y);
        yb[0] += 0.001;
        stewart_controller_step(b, yb, STEWART_HOME_POSE, ZERO6, ZERO6, fb[k]);
        CHECK_STATUS(stewart_controller_step(a, y, STEWART_HOME_POSE, ZERO6, ZERO6, f), STEWART_OK);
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
        xi[1] = 0.004 * cos(0.07 * k);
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

int main(void)
{
    test_init();
    test_uninitialized_and_null();
    test_hover_in(STEWART_MODE_DEFAULT);
    test_hover_in(STEWART_MODE_PAPER);
    test_bad_measurements();
    test_bad_reference();
    test_forward_kinematics_failure();
    test_ill_conditioned();
    test_estimator_failure();
    test_numeric_failure();
    test_reset_and_feedforward();
    test_instances_are_independent();
    test_byte_copy_is_a_snapshot();
    return check_report("test_controller");
}
