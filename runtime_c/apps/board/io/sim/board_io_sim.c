/* The sim backend: see board_io_sim.h. */
#define _POSIX_C_SOURCE 200809L
#include "board_io_sim.h"

#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "stewart_model.h"
#include "stewart_sensors.h"
#include <stewart/stewart_params.h>

typedef struct sim_state {
    board_io_sim_config cfg;
    int opened, closed, broken;
    double xi[12];
    long k;                       /* the sample index: plant steps so far */
    double *noise;                /* the file's rows x 12, or NULL */
    long noise_rows;
    double z[12];                 /* the standard normals of sample z_k */
    long z_k;
    uint64_t rng[4];
    int have_spare;
    double spare;
    double std[12];               /* scale * sigma of each channel */
    double history[INJECT_DELAY_MAX + 1][12];   /* the readings before the delays, by k mod rows */
    board_io_sim_record rec;
} sim_state;

static sim_state SIM;             /* one sim per process */

/* ---- the own generator: xoshiro256** (Blackman, Vigna), seeded by splitmix64 ---- */

static uint64_t splitmix64(uint64_t *x)
{
    uint64_t z = (*x += 0x9e3779b97f4a7c15ull);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    return z ^ (z >> 31);
}

static uint64_t rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }

static uint64_t xoshiro(uint64_t s[4])
{
    const uint64_t result = rotl(s[1] * 5, 7) * 9, t = s[1] << 17;
    s[2] ^= s[0]; s[3] ^= s[1]; s[1] ^= s[2]; s[0] ^= s[3];
    s[2] ^= t; s[3] = rotl(s[3], 45);
    return result;
}

static double standard_normal(sim_state *s)
{
    if (s->have_spare) { s->have_spare = 0; return s->spare; }
    /* u1 in (0, 1], u2 in [0, 1): 53-bit uniforms */
    const double u1 = ((double)(xoshiro(s->rng) >> 11) + 1.0) * 0x1.0p-53;
    const double u2 = (double)(xoshiro(s->rng) >> 11) * 0x1.0p-53;
    const double r = sqrt(-2.0 * log(u1)), a = 6.283185307179586 * u2;
    s->spare = r * sin(a);
    s->have_spare = 1;
    return r * cos(a);
}

/* The normals of sample k (samples are visited in order). */
static void normals(sim_state *s, long k)
{
    if (s->z_k == k) return;
    if (k < s->noise_rows) memcpy(s->z, s->noise + k * 12, sizeof s->z);
    else {
        for (int i = 0; i < 12; ++i) s->z[i] = standard_normal(s);
        s->rec.noise_rows_generated++;
    }
    s->z_k = k;
}

/* ---- the noise file: optional '#' lines and header row, then rows of 12 numbers ---- */

static int load_noise(sim_state *s, const char *path, char *err, size_t size)
{
    FILE *fh = fopen(path, "r");
    if (!fh) {
        snprintf(err, size, "--noise-file %s: cannot be read (%s)", path, strerror(errno));
        return BOARD_IO_ERR_ARGUMENT;
    }
    long cap = 4096, rows = 0, lineno = 0;
    double *data = malloc((size_t)cap * 12 * sizeof(double));
    char line[1024];
    int st = data ? BOARD_IO_OK : BOARD_IO_ERR_OPEN;
    while (st == BOARD_IO_OK && fgets(line, sizeof line, fh)) {
        ++lineno;
        if (line[0] == '#' || line[strspn(line, " \t\r\n")] == '\0') continue;
        if (rows == 0 && (line[0] == 'z' || line[0] == 'Z')) continue;      /* header z_0,... */
        if (rows == cap) {
            double *grown = realloc(data, (size_t)(cap *= 2) * 12 * sizeof(double));
            if (!grown) { st = BOARD_IO_ERR_OPEN; break; }
            data = grown;
        }
        char *p = line, *end;
        for (int i = 0; i < 12; ++i) {
            const double v = strtod(p, &end);
            if (end == p || !isfinite(v) || (i < 11 && *end != ',')) {
                snprintf(err, size, "--noise-file %s: line %ld: expected 12 finite numbers "
                         "separated by commas", path, lineno);
                st = BOARD_IO_ERR_ARGUMENT;
                break;
            }
            data[rows * 12 + i] = v;
            p = end + 1;
        }
        if (st == BOARD_IO_OK && end[strspn(end, " \t\r\n")] != '\0') {
            snprintf(err, size, "--noise-file %s: line %ld: more than 12 numbers", path, lineno);
            st = BOARD_IO_ERR_ARGUMENT;
        }
        ++rows;
    }
    fclose(fh);
    if (st == BOARD_IO_OK && rows == 0) {
        snprintf(err, size, "--noise-file %s: no rows of numbers", path);
        st = BOARD_IO_ERR_ARGUMENT;
    }
    if (st != BOARD_IO_OK) { free(data); return st; }
    s->noise = data;
    s->noise_rows = rows;
    s->rec.noise_rows_file = rows;
    return BOARD_IO_OK;
}

/* ---- the generated model ---- */

static int measure(sim_state *s, double y[12])
{
    return stewart_model_measurement(s->xi, NULL, y) ? BOARD_IO_ERR_CHANNEL : BOARD_IO_OK;
}

/* The injections stuck-channel (each frozen at its first active reading),
 * drift-channel (INJECT_DRIFT_RATE_* times the samples since its start times dt) and,
 * after the readings of sample k are kept, delay, delay-legs, delay-imu (their
 * channels of N samples earlier; before sample N none has arrived: NaN):
 * y (12) in place, and the readings' true ages (legs, IMU) in samples. */
static void stuck_and_delayed(sim_state *s, double y[12], int age[2])
{
    injections *inj = s->cfg.inject;
    const long rows = INJECT_DELAY_MAX + 1;
    if (!inj) return;
    for (int i = 0; i < inj->n; ++i) {
        inject_item *it = &inj->item[i];
        const double k0 = nearbyint(it->t / STEWART_SAMPLE_TIME);
        if ((it->kind != INJECT_STUCK_CHANNEL && it->kind != INJECT_DRIFT_CHANNEL)
            || (double)s->k < k0) continue;
        const int ch = (int)it->arg - 1;
        if (it->kind == INJECT_DRIFT_CHANNEL) {
            const double rate = ch < 6 ? INJECT_DRIFT_RATE_LEG
                              : (ch < 9 ? INJECT_DRIFT_RATE_ANGLE : INJECT_DRIFT_RATE_GYRO);
            y[ch] += rate * STEWART_SAMPLE_TIME * ((double)s->k - k0);
            continue;
        }
        if (!it->fired) { it->held = y[ch]; it->fired = 1; }
        y[ch] = it->held;
    }
    memcpy(s->history[s->k % rows], y, sizeof s->history[0]);
    for (int i = 0; i < inj->n; ++i) {
        const inject_item *it = &inj->item[i];
        int lo, hi;
        switch (it->kind) {
        case INJECT_DELAY: lo = 0; hi = 12; break;
        case INJECT_DELAY_LEGS: lo = 0; hi = 6; break;
        case INJECT_DELAY_IMU: lo = 6; hi = 12; break;
        default: continue;
        }
        if ((double)s->k < nearbyint(it->t / STEWART_SAMPLE_TIME)) continue;
        const long from = s->k - (long)it->arg;
        const double *past = from >= 0 ? s->history[from % rows] : NULL;
        for (int c = lo; c < hi; ++c) y[c] = past ? past[c] : NAN;
        if (lo == 0) age[0] = (int)it->arg;           /* the true age goes with the reading */
        if (hi == 12) age[1] = (int)it->arg;
    }
}

/* ---- the interface ---- */

static int sim_open(board_io *io)
{
    sim_state *s = io->state;
    if (s->closed) return BOARD_IO_ERR_STATE;
    s->opened = 1;
    return BOARD_IO_OK;
}

static int sim_read(board_io *io, board_sensors *out)
{
    sim_state *s = io->state;
    if (!s->opened || s->closed) return BOARD_IO_ERR_STATE;
    if (!out) return BOARD_IO_ERR_ARGUMENT;
    injections *inj = s->cfg.inject;
    const double dt = STEWART_SAMPLE_TIME;
    out->t = (double)s->k * dt;
    out->estop = inject_active(inj, INJECT_ESTOP, s->k, dt) != NULL;
    double y_true[12];
    if (s->broken || inject_active(inj, INJECT_CHANNEL_ERROR, s->k, dt) || measure(s, y_true)) {
        for (int i = 0; i < 12; ++i) { out->y[i] = NAN; out->channel_ok[i] = 0; }
        return BOARD_IO_ERR_CHANNEL;
    }
    normals(s, s->k);
    for (int i = 0; i < 12; ++i) out->y[i] = y_true[i] + s->z[i] * s->std[i];
    if (s->cfg.driven)
        for (int i = 0; i < 6; ++i) {
            const double z = s->z[i] * s->std[i] / STEWART_LEG_LENGTH_STD;   /* a standard normal */
            out->y[i] = stewart_potentiometer_length(y_true[i], z * STEWART_POT_NOISE_STD);
        }
    const inject_item *leg = inject_active(inj, INJECT_LEG_LIMIT, s->k, dt);
    if (leg) out->y[(int)leg->arg - 1] = STEWART_MAX_LEG_LENGTH - 0.001;
    const inject_item *nan_ch = inject_active(inj, INJECT_NAN_CHANNEL, s->k, dt);
    if (nan_ch) out->y[(int)nan_ch->arg - 1] = NAN;
    out->age[0] = out->age[1] = 0;
    stuck_and_delayed(s, out->y, out->age);
    for (int i = 0; i < 12; ++i) out->channel_ok[i] = isfinite(out->y[i]) != 0;
    return BOARD_IO_OK;
}

static void record(sim_state *s, const double duty[6], const double force[6], int driven)
{
    int zero = 1;
    for (int i = 0; i < 6; ++i) {
        s->rec.duty[i] = duty ? duty[i] : 0.0;
        s->rec.force[i] = force ? force[i] : 0.0;
        if (s->rec.duty[i] != 0.0 || s->rec.force[i] != 0.0) zero = 0;
    }
    s->rec.driven = driven;
    s->rec.zero = zero;
    if (!zero) s->rec.last_nonzero = s->k;
}

static int sim_write(board_io *io, const board_command *cmd)
{
    sim_state *s = io->state;
    if (!s->opened || s->closed) return BOARD_IO_ERR_STATE;
    if (!cmd || cmd->driven != s->cfg.driven) return BOARD_IO_ERR_ARGUMENT;
    for (int i = 0; i < 6; ++i) {
        const double v = cmd->driven ? cmd->duty[i] : cmd->force[i];
        if (!isfinite(v) || (cmd->driven && fabs(v) > 1.0)) return BOARD_IO_ERR_ARGUMENT;
    }
    if (inject_active(s->cfg.inject, INJECT_WRITE_ERROR, s->k, STEWART_SAMPLE_TIME))
        return BOARD_IO_ERR_CHANNEL;
    s->rec.writes++;
    record(s, cmd->driven ? cmd->duty : NULL, cmd->driven ? NULL : cmd->force, cmd->driven);
    double next[12], wired[6];       /* the duties as the (mis)wired bridges apply them */
    for (int i = 0; i < 6; ++i)
        wired[i] = (s->cfg.reversed_legs >> i & 1u) ? -cmd->duty[i] : cmd->duty[i];
    const int fail = stewart_model_plant_step(s->xi, cmd->driven ? wired : cmd->force, cmd->driven,
                                              NULL, next);
    memcpy(s->xi, next, sizeof next);
    for (int i = 0; i < 12; ++i) if (!isfinite(s->xi[i])) s->broken = 1;
    if (fail) s->broken = 1;
    s->k++;
    s->rec.samples = s->k;
    return BOARD_IO_OK;
}

static int sim_safe(board_io *io)
{
    sim_state *s = io->state;
    if (!s) return BOARD_IO_ERR_STATE;
    s->rec.safes++;
    record(s, NULL, NULL, s->cfg.driven);
    return BOARD_IO_OK;
}

static int sim_self_test(board_io *io, char *msg, size_t size)
{
    sim_state *s = io->state;
    if (!s->opened || s->closed) return BOARD_IO_ERR_STATE;
    double y[12];
    if (measure(s, y)) { snprintf(msg, size, "sim: the measurement failed"); return BOARD_IO_ERR_CHANNEL; }
    for (int i = 0; i < 12; ++i)
        if (!isfinite(y[i])) {
            snprintf(msg, size, "sim: channel %d is not finite at the start state", i + 1);
            return BOARD_IO_ERR_CHANNEL;
        }
    sim_safe(io);
    char noise[160];
    if (s->noise)
        snprintf(noise, sizeof noise, "noise file of %ld rows%s", s->noise_rows,
                 s->noise_rows < s->cfg.samples_needed ? " (fewer than the run's samples: "
                 "the rest from the generator)" : "");
    else
        snprintf(noise, sizeof noise, "noise xoshiro256** seed %llu", (unsigned long long)s->cfg.seed);
    snprintf(msg, size, "sim: 12 channels read, 6 outputs at zero, %s legs, noise scale %g, %s",
             s->cfg.driven ? "P16" : "ideal", s->cfg.noise_scale, noise);
    return BOARD_IO_OK;
}

static void sim_close(board_io *io)
{
    sim_state *s = io->state;
    if (!s) return;
    sim_safe(io);
    s->closed = 1;
}

static int sim_truth(board_io *io, double xi[12])
{
    sim_state *s = io->state;
    if (!s->opened || !xi) return BOARD_IO_ERR_STATE;
    memcpy(xi, s->xi, sizeof s->xi);
    return BOARD_IO_OK;
}

int board_io_sim_create(board_io *io, const board_io_sim_config *cfg, char *err, size_t size)
{
    if (!io || !cfg || !(cfg->noise_scale >= 0) || !isfinite(cfg->noise_scale))
        return BOARD_IO_ERR_ARGUMENT;
    sim_state *s = &SIM;
    memset(s, 0, sizeof *s);
    s->cfg = *cfg;
    memcpy(s->xi, cfg->xi0, sizeof s->xi);
    s->z_k = -1;
    s->rec.last_nonzero = -1;
    s->rec.zero = 1;
    s->rec.driven = cfg->driven;
    uint64_t x = cfg->seed;
    for (int i = 0; i < 4; ++i) s->rng[i] = splitmix64(&x);
    const double sigma[3] = {STEWART_LEG_LENGTH_STD, STEWART_EULER_ANGLE_STD, STEWART_BODY_RATE_STD};
    for (int i = 0; i < 12; ++i) s->std[i] = cfg->noise_scale * sigma[i < 6 ? 0 : i < 9 ? 1 : 2];
    double y0[12];
    if (measure(s, y0)) {
        snprintf(err, size, "the sim's start state cannot be measured");
        return BOARD_IO_ERR_ARGUMENT;
    }
    for (int i = 0; i < 6; ++i)
        if (!(y0[i] >= STEWART_MIN_LEG_LENGTH && y0[i] <= STEWART_MAX_LEG_LENGTH)) {
            snprintf(err, size, "the sim's start pose puts leg %d at %.4f m, outside its limits "
                     "[%g, %g] m", i + 1, y0[i], STEWART_MIN_LEG_LENGTH, STEWART_MAX_LEG_LENGTH);
            return BOARD_IO_ERR_ARGUMENT;
        }
    if (cfg->noise_file) {
        const int st = load_noise(s, cfg->noise_file, err, size);
        if (st) return st;
    }
    *io = (board_io){.name = "sim", .state = s, .open = sim_open, .self_test = sim_self_test,
                     .read = sim_read, .write = sim_write, .safe = sim_safe, .close = sim_close,
                     .truth = sim_truth};
    return BOARD_IO_OK;
}

int board_io_sim_get_record(const board_io *io, board_io_sim_record *out)
{
    if (!io || !out || io->state != &SIM) return BOARD_IO_ERR_ARGUMENT;
    *out = SIM.rec;
    return BOARD_IO_OK;
}

void board_io_sim_destroy(board_io *io)
{
    if (!io || io->state != &SIM) return;
    free(SIM.noise);
    SIM.noise = NULL;
    SIM.noise_rows = 0;
}
