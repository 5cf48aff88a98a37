/* Benchmark of the closed loop in C: one stewart_sim_run over a scenario.
 *
 *   stewart_sim_bench [--scenario step|dancing] [--samples N] [--p16] [--repeats R]
 *
 * The reference is the board's (runtime_py/scenarios.py's, to the last bit but
 * for sin/cos), the sensor noise the nominal sigmas times standard normals of
 * a fixed generator (xoshiro256**, Box-Muller). Prints the best wall time of
 * R runs, per sample, and the real-time factor. Under
 * `valgrind --tool=callgrind` the instructions per sample follow from the
 * inclusive costs of stewart_sim_run, stewart_controller_step(_duty), the
 * plant functions and stewart_measurement (runtime_py/bench_loop.py). */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "scenario.h"
#include "stewart_sim.h"

static uint64_t rng[4] = {0x9e3779b97f4a7c15ull, 0xbf58476d1ce4e5b9ull, 0x94d049bb133111ebull, 1};

static uint64_t rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }

static uint64_t next(void)
{
    const uint64_t result = rotl(rng[1] * 5, 7) * 9, t = rng[1] << 17;
    rng[2] ^= rng[0]; rng[3] ^= rng[1]; rng[1] ^= rng[2]; rng[0] ^= rng[3];
    rng[2] ^= t; rng[3] = rotl(rng[3], 45);
    return result;
}

static double normal(void)
{
    const double u1 = ((double)(next() >> 11) + 1.0) * 0x1.0p-53;
    const double u2 = (double)(next() >> 11) * 0x1.0p-53;
    return sqrt(-2.0 * log(u1)) * cos(6.283185307179586 * u2);
}

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static void *zeros(size_t n)
{
    void *p = calloc(n, sizeof(double));
    if (!p) { fprintf(stderr, "stewart_sim_bench: out of memory\n"); exit(2); }
    return p;
}

int main(int argc, char **argv)
{
    const char *name = "step";
    long samples = -1;
    int p16 = 0, repeats = 1;
    for (int i = 1; i < argc; ++i) {
        if (!strcmp(argv[i], "--scenario") && i + 1 < argc) name = argv[++i];
        else if (!strcmp(argv[i], "--samples") && i + 1 < argc) samples = atol(argv[++i]);
        else if (!strcmp(argv[i], "--repeats") && i + 1 < argc) repeats = atoi(argv[++i]);
        else if (!strcmp(argv[i], "--p16")) p16 = 1;
        else {
            fprintf(stderr, "usage: stewart_sim_bench [--scenario step|dancing] [--samples N] "
                            "[--p16] [--repeats R]\n");
            return 2;
        }
    }
    scenario sc;
    char err[256];
    if (scenario_load(&sc, name, STEWART_SAMPLE_TIME, err, sizeof err) != SCENARIO_OK) {
        fprintf(stderr, "stewart_sim_bench: %s\n", err);
        return 2;
    }
    const long n = samples > 0 && samples < sc.n ? samples : sc.n;
    double *q = zeros((size_t)n * 6), *qd = zeros((size_t)n * 6), *qdd = zeros((size_t)n * 6);
    double *noise = zeros((size_t)n * 12);
    for (long k = 0; k < n; ++k) {
        double t;
        scenario_sample(&sc, k, &t, q + 6 * k, qd + 6 * k, qdd + 6 * k);
        for (int i = 0; i < 12; ++i)
            noise[12 * k + i] = normal() * (i < 6 ? STEWART_LEG_LENGTH_STD
                                            : i < 9 ? STEWART_EULER_ANGLE_STD
                                                    : STEWART_BODY_RATE_STD);
    }
    double *xi = zeros((size_t)n * 12), *xi_hat = zeros((size_t)n * 12);
    double *y = zeros((size_t)n * 12), *forces = zeros((size_t)n * 6);
    double *duty = zeros((size_t)n * 6);
    int32_t *status = calloc((size_t)n, sizeof(int32_t));
    int32_t bytes = 0;
    stewart_sim_work_size(&bytes);
    void *work = zeros((size_t)bytes / sizeof(double) + 1);
    stewart_sim_config cfg = {(int32_t)n, STEWART_MODE_DEFAULT, 1,
                              p16 ? STEWART_DRIVE_STAGE_SERVO : STEWART_DRIVE_STAGE_NONE, 0, 0,
                              STEWART_MIN_LEG_LENGTH, STEWART_MAX_LEG_LENGTH,
                              STEWART_LEG_LENGTH_STD, 0.0};
    stewart_sim_inputs in = {sc.xi0, q, qd, qdd, noise, NULL, NULL, NULL, NULL};
    stewart_sim_outputs out = {xi, xi_hat, y, forces, duty, status, NULL, 0, 0, 0, 0, 0.0};
    double best = INFINITY;
    for (int r = 0; r < (repeats > 0 ? repeats : 1); ++r) {
        const double t0 = now_s();
        const int32_t st = stewart_sim_run(&cfg, &in, &out, work, bytes);
        const double wall = now_s() - t0;
        if (st != STEWART_SIM_OK || out.stop != STEWART_SIM_COMPLETED) {
            fprintf(stderr, "stewart_sim_bench: status %d, stop %d at sample %d\n", (int)st,
                    (int)out.stop, (int)out.stop_sample);
            return 1;
        }
        if (wall < best) best = wall;
    }
    const double simulated = (double)n * STEWART_SAMPLE_TIME;
    printf("%s, %s legs, %ld samples (%.2f s): best of %d runs %.6f s, %.3f us per sample, "
           "%.0fx real time\n", sc.name, p16 ? "P16" : "ideal", n, simulated, repeats, best,
           best / (double)n * 1e6, simulated / best);
    free(q); free(qd); free(qdd); free(noise); free(xi); free(xi_hat); free(y); free(forces);
    free(duty); free(status); free(work);
    scenario_free(&sc);
    return 0;
}
