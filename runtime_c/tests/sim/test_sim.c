/* The closed loop in C: its argument checks, a hover, the stops and the faults.
 * (Its parity with runtime_py's loop is tests/test_c_loop.py's.) */
#include <stdlib.h>
#include <string.h>

#include "check.h"
#include "stewart_sim.h"

#define N 60

static double q_des[N * 6], qd_des[N * 6], qdd_des[N * 6], noise[N * 12], history[N * 12];
static double xi[N * 12], xi_hat[N * 12], y[N * 12], forces[N * 6], duty[N * 6];
static int32_t status[N];
static double work_mem[1 << 16];

static void setup(stewart_sim_config *cfg, stewart_sim_inputs *in, stewart_sim_outputs *out,
                  double *xi0)
{
    memset(xi0, 0, 12 * sizeof(double));
    memcpy(xi0, STEWART_HOME_POSE, 6 * sizeof(double));
    for (int k = 0; k < N; ++k) memcpy(q_des + 6 * k, STEWART_HOME_POSE, 6 * sizeof(double));
    memset(noise, 0, sizeof noise);
    memset(cfg, 0, sizeof *cfg);
    cfg->n_samples = N;
    cfg->mode = STEWART_MODE_DEFAULT;
    cfg->feedforward = 1;
    cfg->leg_min = STEWART_MIN_LEG_LENGTH;
    cfg->leg_max = STEWART_MAX_LEG_LENGTH;
    cfg->leg_length_std = STEWART_LEG_LENGTH_STD;
    memset(in, 0, sizeof *in);
    in->xi0 = xi0;
    in->q_des = q_des;
    in->qd_des = qd_des;
    in->qdd_des = qdd_des;
    in->noise = noise;
    memset(out, 0, sizeof *out);
    out->xi = xi;
    out->xi_hat = xi_hat;
    out->y = y;
    out->forces = forces;
    out->duty = duty;
    out->status = status;
}

static int32_t run(const stewart_sim_config *cfg, const stewart_sim_inputs *in,
                   stewart_sim_outputs *out)
{
    return stewart_sim_run(cfg, in, out, work_mem, (int32_t)sizeof work_mem);
}

static void test_api(void)
{
    int32_t v = 0, bytes = 0, count = 0;
    CHECK_STATUS(stewart_sim_api_version(&v), STEWART_SIM_OK);
    CHECK(v == STEWART_SIM_API_VERSION);
    CHECK_STATUS(stewart_sim_work_size(&bytes), STEWART_SIM_OK);
    CHECK(bytes >= (int32_t)sizeof(stewart_controller) && bytes <= (int32_t)sizeof work_mem);
    CHECK_STATUS(stewart_sim_plant_parameters(&count), STEWART_SIM_OK);
    CHECK(count == STEWART_PLANT_PARAMETERS);
    CHECK_STATUS(stewart_sim_work_size(NULL), STEWART_SIM_ERR_NULL_POINTER);

    stewart_sim_config cfg;
    stewart_sim_inputs in;
    stewart_sim_outputs out;
    double xi0[12];
    setup(&cfg, &in, &out, xi0);
    CHECK_STATUS(stewart_sim_run(NULL, &in, &out, work_mem, (int32_t)sizeof work_mem),
                 STEWART_SIM_ERR_NULL_POINTER);
    CHECK_STATUS(stewart_sim_run(&cfg, &in, &out, work_mem, bytes - 1), STEWART_SIM_ERR_MEMORY);
    CHECK_STATUS(stewart_sim_run(&cfg, &in, &out, (char *)work_mem + 4, bytes),
                 STEWART_SIM_ERR_MEMORY);
    cfg.parametric = 1;                      /* without theta */
    CHECK_STATUS(run(&cfg, &in, &out), STEWART_SIM_ERR_NULL_POINTER);
    cfg.parametric = 0;
    cfg.n_samples = 0;
    CHECK_STATUS(run(&cfg, &in, &out), STEWART_SIM_ERR_ARGUMENT);
    cfg.n_samples = N;
    cfg.drive = 9;
    CHECK_STATUS(run(&cfg, &in, &out), STEWART_SIM_ERR_ARGUMENT);
    cfg.drive = STEWART_DRIVE_STAGE_NONE;
    cfg.leg_max = cfg.leg_min;
    CHECK_STATUS(run(&cfg, &in, &out), STEWART_SIM_ERR_ARGUMENT);
    cfg.leg_max = STEWART_MAX_LEG_LENGTH;
    cfg.mode = 7;
    CHECK_STATUS(run(&cfg, &in, &out), STEWART_SIM_ERR_CONTROLLER);
    cfg.mode = STEWART_MODE_DEFAULT;
    stewart_sim_fault f = {STEWART_SIM_FAULT_DELAY, 0, N, 0, 0, {0}, 1.0, {0}};
    cfg.n_faults = 1;
    in.faults = &f;                          /* a delay without its history */
    CHECK_STATUS(run(&cfg, &in, &out), STEWART_SIM_ERR_ARGUMENT);
    f.kind = STEWART_SIM_FAULT_NAN;
    f.n_channels = 1;
    f.channels[0] = 12;
    CHECK_STATUS(run(&cfg, &in, &out), STEWART_SIM_ERR_ARGUMENT);
    f.kind = 99;
    f.channels[0] = 0;
    CHECK_STATUS(run(&cfg, &in, &out), STEWART_SIM_ERR_ARGUMENT);
}

/* At rest at home without noise the platform hovers on the holding forces. */
static void test_hover(void)
{
    stewart_sim_config cfg;
    stewart_sim_inputs in;
    stewart_sim_outputs out;
    double xi0[12];
    setup(&cfg, &in, &out, xi0);
    CHECK_STATUS(run(&cfg, &in, &out), STEWART_SIM_OK);
    CHECK(out.samples == N && out.stop == STEWART_SIM_COMPLETED);
    double worst = 0.0, force_err = 0.0;
    for (int k = 0; k < N; ++k) {
        CHECK(status[k] == STEWART_OK);
        for (int i = 0; i < 12; ++i) worst = fmax(worst, fabs(xi[12 * k + i] - xi0[i]));
        for (int i = 0; i < 6; ++i)
            force_err = fmax(force_err, fabs(forces[6 * k + i] - STEWART_HOME_HOLDING_FORCES[i]));
    }
    CHECK(worst < 1e-9);
    CHECK(force_err < 1e-6);
    /* the controller saw the plant's measurement: the leg lengths of the home pose */
    for (int i = 0; i < 6; ++i) CHECK(fabs(y[i] - y[12 * (N - 1) + i]) < 1e-9);
}

/* A leg beyond its limit at the start stops the run before its first sample;
 * legs that lose their force let the platform fall until a leg leaves. */
static void test_stops(void)
{
    stewart_sim_config cfg;
    stewart_sim_inputs in;
    stewart_sim_outputs out;
    double xi0[12];
    setup(&cfg, &in, &out, xi0);
    cfg.leg_max = 0.3;                       /* the home legs are 0.328 m */
    CHECK_STATUS(run(&cfg, &in, &out), STEWART_SIM_OK);
    CHECK(out.stop == STEWART_SIM_STOP_LEG_LIMIT && out.samples == 0 && out.stop_sample == 0);
    CHECK(out.stop_leg >= 0 && out.stop_leg < 6 && out.stop_length > 0.3);

    setup(&cfg, &in, &out, xi0);
    stewart_sim_fault f = {STEWART_SIM_FAULT_FORCE_GAIN, 5, N, 0, 0, {0}, 0.0, {0}};
    stewart_sim_fault faults[6];
    for (int i = 0; i < 6; ++i) { faults[i] = f; faults[i].leg = i; }
    cfg.n_faults = 6;
    in.faults = faults;
    cfg.leg_min = 0.3284;                    /* 0.02 mm below the home legs (0.32842 m) */
    CHECK_STATUS(run(&cfg, &in, &out), STEWART_SIM_OK);
    /* one sample of free fall from sample 5 on drops the platform g dt^2 / 2 =
     * 0.49 mm, the legs about 0.48 mm: below leg_min at sample 6, not before */
    CHECK(out.stop == STEWART_SIM_STOP_LEG_LIMIT && out.stop_sample == 6);
    CHECK(out.samples == 6 && out.stop_length < 0.3284 && out.stop_length > 0.3278);
    CHECK(fabs(xi[12 * 5 + 2] - xi0[2]) < 1e-9);
}

/* A dropout NaNs its channels (status 5), a delay repeats the readings late,
 * a stuck channel holds its first reading. */
static void test_sensor_faults(void)
{
    stewart_sim_config cfg;
    stewart_sim_inputs in;
    stewart_sim_outputs out;
    double xi0[12];
    setup(&cfg, &in, &out, xi0);
    for (int i = 0; i < N * 12; ++i) noise[i] = 1e-5 * sin(0.7 * i);
    stewart_sim_fault faults[3] = {
        {STEWART_SIM_FAULT_NAN, 10, 12, 0, 2, {9, 10}, 0.0, {0}},
        {STEWART_SIM_FAULT_STUCK, 20, 25, 0, 1, {3}, 0.0, {0}},
        {STEWART_SIM_FAULT_DELAY, 40, N, 0, 12, {0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11}, 2.0,
         {0}}};
    cfg.n_faults = 3;
    in.faults = faults;
    in.history = history;
    CHECK_STATUS(run(&cfg, &in, &out), STEWART_SIM_OK);
    CHECK(out.samples == N);
    CHECK(status[9] == STEWART_OK && status[10] == STEWART_WARN_MEASUREMENT_NONFINITE
          && status[11] == STEWART_WARN_MEASUREMENT_NONFINITE && status[12] == STEWART_OK);
    CHECK(isnan(y[12 * 10 + 9]) && isnan(y[12 * 11 + 10]) && !isnan(y[12 * 11 + 11]));
    for (int k = 20; k < 25; ++k) CHECK(y[12 * k + 3] == y[12 * 20 + 3]);
    CHECK(y[12 * 25 + 3] != y[12 * 20 + 3]);
    for (int k = 42; k < N; ++k)
        CHECK(!memcmp(y + 12 * k, history + 12 * (k - 2), 12 * sizeof(double)));
}

int main(void)
{
    test_api();
    test_hover();
    test_stops();
    test_sensor_faults();
    return check_report("test_sim");
}
