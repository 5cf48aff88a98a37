/* Benchmark of one full control step (EKF predict and update, FL-LQR; with
 * --drive, stewart_controller_step_duty in that drive stage).
 *
 *   stewart_bench [--steps N] [--paper | --no-disturbance]
 *                 [--drive static|feedforward|governed|servo]
 *
 * --no-disturbance: the default mode's tuning with the disturbance estimate
 * off, the 12-state instantiation of the same EKF kernels (a testing hook of
 * the library, not a mode of its API).
 *
 * Drives the controller along a 0.5 Hz circle-and-yaw motion about the home
 * pose with deterministic pseudo-random sensor noise, and prints the median,
 * 10th and 90th percentile of the time per step over batches of 100 steps.
 * Under `valgrind --tool=callgrind --toggle-collect=stewart_controller_step`
 * (with --drive: stewart_controller_step_duty) it gives the instructions per
 * step (total / N). */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include <stewart/stewart_controller.h>

#include "stewart.h"      /* the generated model: measurements of the reference */
#include "testing.h"

#define BATCH 100

static unsigned long long lcg_state = 88172645463325252ull;

static double noise(void)   /* roughly uniform in [-1, 1] */
{
    lcg_state = lcg_state * 6364136223846793005ull + 1442695040888963407ull;
    return (double)(lcg_state >> 11) / 4503599627370496.0 - 1.0;
}

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static int cmp(const void *a, const void *b)
{
    const double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static void reference_at(double t, double *q, double *qd, double *qdd)
{
    const double w = 2.0 * 3.14159265358979323846 * 0.5, r = 0.01, yaw = 0.05;
    memset(q, 0, 6 * sizeof(double));
    memset(qd, 0, 6 * sizeof(double));
    memset(qdd, 0, 6 * sizeof(double));
    q[0] = r * sin(w * t);       qd[0] = r * w * cos(w * t);     qdd[0] = -r * w * w * sin(w * t);
    q[1] = r * cos(w * t) - r;   qd[1] = -r * w * sin(w * t);    qdd[1] = -r * w * w * cos(w * t);
    q[2] = STEWART_HOME_POSE[2];
    q[5] = yaw * sin(w * t);     qd[5] = yaw * w * cos(w * t);   qdd[5] = -yaw * w * w * sin(w * t);
}

int main(int argc, char **argv)
{
    long steps = 20000;
    int mode = STEWART_MODE_DEFAULT, drive = STEWART_DRIVE_STAGE_NONE, no_disturbance = 0;
    static const char *const stages[] = {"static", "feedforward", "governed", "servo"};
    for (int i = 1; i < argc; ++i) {
        if (!strcmp(argv[i], "--steps") && i + 1 < argc) steps = atol(argv[++i]);
        else if (!strcmp(argv[i], "--paper")) mode = STEWART_MODE_PAPER;
        else if (!strcmp(argv[i], "--no-disturbance")) no_disturbance = 1;
        else if (!strcmp(argv[i], "--drive") && i + 1 < argc) {
            ++i;
            for (int k = 0; k < 4; ++k)
                if (!strcmp(argv[i], stages[k])) drive = STEWART_DRIVE_STAGE_STATIC + k;
            if (drive == STEWART_DRIVE_STAGE_NONE) {
                fprintf(stderr, "stewart_bench: --drive needs static, feedforward, governed or servo\n");
                return 2;
            }
        } else {
            fprintf(stderr, "usage: stewart_bench [--steps N] [--paper | --no-disturbance] "
                            "[--drive static|feedforward|governed|servo]\n");
            return 2;
        }
    }
    if (no_disturbance && mode == STEWART_MODE_PAPER) {
        fprintf(stderr, "stewart_bench: --no-disturbance is the default mode's tuning: not with --paper\n");
        return 2;
    }
    if (steps < BATCH) steps = BATCH;
    const long batches = steps / BATCH;
    static stewart_controller ctrl;
    if (stewart_controller_init(&ctrl, (int32_t)sizeof ctrl, mode) != STEWART_OK ||
        (no_disturbance && stewart_controller_testing_no_disturbance(&ctrl) != STEWART_OK) ||
        stewart_controller_set_drive(&ctrl, drive) != STEWART_OK)
        return 1;

    /* measurements of the reference motion itself, plus noise */
    static double y[BATCH][12], qr[BATCH][6], qdr[BATCH][6], qddr[BATCH][6];
    double w[stewart_measurement_SZ_W];
    const casadi_real *arg[stewart_measurement_SZ_ARG];
    casadi_real *res[stewart_measurement_SZ_RES];
    casadi_int iw[stewart_measurement_SZ_IW + 1];
    for (int k = 0; k < BATCH; ++k) {
        double xi[12];
        reference_at(k * STEWART_SAMPLE_TIME, qr[k], qdr[k], qddr[k]);
        memcpy(xi, qr[k], sizeof qr[k]);
        memcpy(xi + 6, qdr[k], sizeof qdr[k]);
        arg[0] = xi;
        res[0] = y[k];
        if (stewart_measurement(arg, res, iw, w, 0)) return 1;
        for (int i = 0; i < 6; ++i) y[k][i] += STEWART_LEG_LENGTH_STD * noise();
        for (int i = 6; i < 9; ++i) y[k][i] += STEWART_EULER_ANGLE_STD * noise();
        for (int i = 9; i < 12; ++i) y[k][i] += STEWART_BODY_RATE_STD * noise();
    }

    double *per_step = malloc(sizeof(double) * (size_t)batches);   /* outside the timed loop */
    if (!per_step) return 1;
    double f[6], d[6], checksum = 0.0;
    long not_ok = 0;
    for (long b = 0; b < batches; ++b) {
        const double t0 = now_s();
        if (drive == STEWART_DRIVE_STAGE_NONE)
            for (int k = 0; k < BATCH; ++k)
                not_ok += stewart_controller_step(&ctrl, y[k], qr[k], qdr[k], qddr[k], f) != STEWART_OK;
        else
            for (int k = 0; k < BATCH; ++k)
                not_ok += stewart_controller_step_duty(&ctrl, y[k], qr[k], qdr[k], qddr[k], f, d) !=
                          STEWART_OK;
        per_step[b] = (now_s() - t0) / BATCH;
        checksum += f[0];
    }
    qsort(per_step, (size_t)batches, sizeof(double), cmp);
    printf("steps %ld  median %.3f us  p10 %.3f us  p90 %.3f us  (not ok: %ld, checksum %.6g)\n",
           batches * BATCH, 1e6 * per_step[batches / 2], 1e6 * per_step[batches / 10],
           1e6 * per_step[(9 * batches) / 10], not_ok, checksum);
    free(per_step);
    return 0;
}
