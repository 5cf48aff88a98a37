/* stewart_board's day-one modes: see day_one.h. */
#define _GNU_SOURCE                  /* syscall() for perf_event_open */
#include "day_one.h"

#include <errno.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#if defined(__linux__) && defined(__has_include)
#if __has_include(<linux/perf_event.h>)
#include <linux/perf_event.h>
#include <sys/syscall.h>
#define DAY_ONE_HAVE_PERF 1
#endif
#endif

#include <stewart/stewart_controller.h>

#include "board_io_sim.h"
#include "inject.h"
#include "rt_loop.h"
#include "scenario.h"
#include "stewart_board_config.h"
#ifdef STEWART_BOARD_WITH_MYRIO
#include "board_io_myrio.h"
#endif

#define NLEG 6
#define TIMING_MAX_SECONDS 600.0             /* the sample arrays are static: 10 min at 100 Hz */
#define TIMING_MAX_SAMPLES 60001
#define TIMING_BINS 13                       /* the histogram's bins: edges below, the last open */
#define CALIBRATE_NS 50000000L               /* the cycle counter against CLOCK_MONOTONIC: 50 ms */
#define WIRING_SETTLE 10                     /* periods at zero duty before and after a pulse */
#define WIRING_MIN_MOVE 0.001                /* m: less is "did not move" (noise is ~0.1 mm) */
#define WIRING_OTHER_MAX 0.0005              /* m: another leg moving more is a crossed wire */
#define WIRING_SPEED_MAX 0.060               /* m/s: faster than the P16's 38.8 mm/s no-load: implausible */
#define DEFAULT_TIMING_JSON "stewart_board_timing.json"
#define DEFAULT_WIRING_OUT "stewart_board_wiring.toml"

/* Bin edges in us: 1-2-5 steps from 0 to 20 ms, the last bin [20 ms, inf). */
static const double EDGES_US[TIMING_BINS] = {0, 5, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000,
                                             10000, 20000};

typedef struct day_opts {
    int mode;                                /* 1 self-test, 2 timing, 3 check-wiring */
    const char *io, *json, *out;
    double seconds, duty, pulse, raise;      /* raise: m, the sim's start above home */
    int no_rt, priority;
    unsigned reversed;
    injections inject;
} day_opts;

static int say_usage(const char *fmt, const char *a, const char *b)
{
    fprintf(stderr, "stewart_board: error: ");
    fprintf(stderr, fmt, a, b);
    fprintf(stderr, "\n");
    return DAY_ONE_EXIT_USAGE;
}

static int num(const char *opt, const char *v, double lo, double hi, int lo_open, double *out)
{
    char *end;
    const double x = strtod(v, &end);
    if (end == v || *end || !isfinite(x) || (lo_open ? x <= lo : x < lo) || x > hi) {
        fprintf(stderr, "stewart_board: error: %s must be a number in %s%g, %g], not '%s'\n", opt,
                lo_open ? "(" : "[", lo, hi, v);
        return DAY_ONE_EXIT_USAGE;
    }
    *out = x;
    return 0;
}

static int writable(const char *opt, const char *path)
{
    char tmp[4096];
    snprintf(tmp, sizeof tmp, "%s.tmp", path);
    FILE *fh = fopen(tmp, "w");
    if (!fh) {
        fprintf(stderr, "stewart_board: error: %s %s: cannot be written (%s)\n", opt, path, strerror(errno));
        return DAY_ONE_EXIT_USAGE;
    }
    fclose(fh);
    remove(tmp);
    return 0;
}

static int parse(int argc, char **argv, day_opts *o)
{
    memset(o, 0, sizeof *o);
    o->io = "sim";
    o->seconds = 10.0;
    o->duty = 0.3;
    o->pulse = 0.5;
    o->priority = STEWART_BOARD_RT_PRIORITY;
    for (int i = 1; i < argc; ++i) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        int mode = !strcmp(a, "--self-test") ? 1 : !strcmp(a, "--timing") ? 2
                 : !strcmp(a, "--check-wiring") ? 3 : 0;
        if (mode) {
            if (o->mode && o->mode != mode)
                return say_usage("--self-test, --timing and --check-wiring are one at a time%s%s", "", "");
            o->mode = mode;
            continue;
        }
        if (!strcmp(a, "--no-rt")) { o->no_rt = 1; continue; }
        if (strncmp(a, "--", 2)) return say_usage("unexpected argument '%s'%s", a, "");
        if (!v) return say_usage("%s needs a value%s", a, "");
        ++i;
        double x;
        if (!strcmp(a, "--io")) {
            if (strcmp(v, "sim") && strcmp(v, "myrio")) return say_usage("--io must be sim|myrio, not '%s'%s", v, "");
            o->io = v;
        } else if (!strcmp(a, "--json")) o->json = v;
        else if (!strcmp(a, "--out")) o->out = v;
        else if (!strcmp(a, "--seconds")) { if (num(a, v, 0, TIMING_MAX_SECONDS, 1, &o->seconds)) return 2; }
        else if (!strcmp(a, "--duty")) { if (num(a, v, 0, 0.5, 1, &o->duty)) return 2; }
        else if (!strcmp(a, "--pulse")) { if (num(a, v, 0, 2.0, 1, &o->pulse)) return 2; }
        else if (!strcmp(a, "--priority")) {
            if (num(a, v, 1, 99, 0, &x)) return 2;
            if (x != floor(x)) return say_usage("--priority must be an integer in [1, 99], not '%s'%s", v, "");
            o->priority = (int)x;
        } else if (!strcmp(a, "--sim-raise")) {
            if (num(a, v, -0.05, 0.1, 0, &o->raise)) return 2;
        } else if (!strcmp(a, "--sim-reverse-leg")) {
            if (num(a, v, 1, NLEG, 0, &x)) return 2;
            if (x != floor(x)) return say_usage("--sim-reverse-leg must be a leg 1-6, not '%s'%s", v, "");
            o->reversed |= 1u << ((int)x - 1);
        } else if (!strcmp(a, "--inject")) {
            char err[512];
            if (inject_parse(&o->inject, v, err, sizeof err)) return say_usage("%s%s", err, "");
        } else return say_usage("unknown option '%s' (with %s)", a,
                                o->mode == 1 ? "--self-test" : o->mode == 2 ? "--timing" : "--check-wiring");
    }
    const int sim = !strcmp(o->io, "sim");
    if (!sim && (o->reversed || o->inject.n || o->raise != 0))
        return say_usage("--sim-reverse-leg, --sim-raise and --inject are for --io sim%s%s", "", "");
    if (o->json && o->mode != 2) return say_usage("--json is for --timing here%s%s", "", "");
    if (o->out && o->mode != 3) return say_usage("--out is for --check-wiring%s%s", "", "");
    if (o->mode == 2) {
        if (!o->json) o->json = DEFAULT_TIMING_JSON;
        if (writable("--json", o->json)) return 2;
    }
    if (o->mode == 3) {
        if (!o->out) o->out = DEFAULT_WIRING_OUT;
        if (writable("--out", o->out)) return 2;
    }
    return 0;
}

/* ---- the backend ---- */

static scenario g_home;                      /* the "step" reference: its start pose is home */

static int backend(const day_opts *o, board_io *io)
{
    char err[512];
    memset(io, 0, sizeof *io);
    if (scenario_load(&g_home, "step", STEWART_SAMPLE_TIME, err, sizeof err))
        return say_usage("%s%s", err, "");
    if (!strcmp(o->io, "sim")) {
        board_io_sim_config cfg = {1, {0}, 1, 1.0, NULL, 0, (injections *)&o->inject, o->reversed};
        memcpy(cfg.xi0, g_home.xi0, sizeof cfg.xi0);
        cfg.xi0[2] += o->raise;              /* z: every leg longer (or shorter) */
        if (board_io_sim_create(io, &cfg, err, sizeof err)) return say_usage("%s%s", err, "");
        return 0;
    }
#ifdef STEWART_BOARD_WITH_MYRIO
    const int st = board_io_myrio_init(io);
    if (st) {
        fprintf(stderr, "stewart_board: error: --io myrio: the backend cannot be set up (status %d)\n", st);
        return DAY_ONE_EXIT_OPEN;
    }
    return 0;
#else
    return say_usage("--io myrio: this build has no myrio backend (configure CMake with "
                     "-DMYRIO_C_SUPPORT_DIR=...)%s%s", "", "");
#endif
}

/* every way out: zero duty, closed; the sim's and the reference's memory freed */
static int done(board_io *io, int opened)
{
    int st = BOARD_IO_OK;
    if (opened) { st = io->safe(io); io->close(io); }
    if (!strcmp(io->name ? io->name : "", "sim")) board_io_sim_destroy(io);
    scenario_free(&g_home);
    return st;
}

/* open (its status in *opened) and the backend's own self-test (returned) */
static int open_and_test(board_io *io, char *msg, size_t size, int *opened)
{
    msg[0] = '\0';
    int st = io->open(io);
    *opened = st;
    if (st != BOARD_IO_OK) {
        printf("open: FAILED (status %d)%s\n", st, !strcmp(io->name, "myrio")
               ? ": FPGA busy (a LabVIEW start-up application?), bitfile missing or its signature "
                 "not the compiled header's" : "");
        return st;
    }
    st = io->self_test(io, msg, size);
    printf("open: ok; backend self-test: %s (status %d)\n", msg[0] ? msg : "-", st);
    return st;
}

/* the backend made and opened and its own self-test run (its status in *bst):
 * 0, or the exit code with everything released. A channel the self-test finds
 * off (BOARD_IO_ERR_CHANNEL) is not a failure here: the caller reports it */
static int open_for_day_one(const day_opts *o, board_io *io, const char *mode, int *bst)
{
    const int code = backend(o, io);
    if (code) { scenario_free(&g_home); return code; }
    char msg[512];
    int opened;
    *bst = open_and_test(io, msg, sizeof msg, &opened);
    if (opened != BOARD_IO_OK || (*bst != BOARD_IO_OK && *bst != BOARD_IO_ERR_CHANNEL)) {
        done(io, 1);
        printf("%s: the backend cannot be used (exit code %d)\n", mode, DAY_ONE_EXIT_OPEN);
        return DAY_ONE_EXIT_OPEN;
    }
    return 0;
}

/* ---- --self-test ---- */

static int self_test(const day_opts *o)
{
    board_io io;
    int bst;
    /* a channel the backend's self-test finds off still gets its row in the
     * table (that is when the table helps); a backend that does not open does not */
    int code = open_for_day_one(o, &io, "self-test", &bst);
    if (code) return code;
    board_sensors s;
    memset(&s, 0, sizeof s);
    const int rs = io.read(&io, &s);
    const double lo = STEWART_BOARD_LEG_MIN_LENGTH - STEWART_BOARD_LEG_MARGIN;
    const double hi = STEWART_BOARD_LEG_MAX_LENGTH + STEWART_BOARD_LEG_MARGIN;
    int off = rs != BOARD_IO_OK || bst != BOARD_IO_OK;
    printf("read: status %d\n", rs);
    printf("leg  pwm     in1     in2     pot     expected                read                  ok\n");
    for (int i = 0; i < NLEG; ++i) {
        const double len = s.y[i];
        const double volts = len * STEWART_BOARD_POT_GAIN[i] + STEWART_BOARD_POT_OFFSET[i];
        const int ok = s.channel_ok[i] && isfinite(len) && len >= lo && len <= hi;
        off |= !ok;
        printf("%-4d %-7s %-7s %-7s %-7s %.3f-%.3f m          %8.4f m %6.3f V   %s\n", i + 1,
               STEWART_BOARD_PWM_NAME[i], STEWART_BOARD_IN1_NAME[i], STEWART_BOARD_IN2_NAME[i],
               STEWART_BOARD_POT_NAME[i], lo, hi, len, volts, ok ? "ok" : "OFF");
    }
    static const char *const IMU[6] = {"phi", "theta", "psi", "wx", "wy", "wz"};
    for (int i = 0; i < 6; ++i) {
        /* the IMU comes through the link (imu_source "link"): unread until the PC sends one */
        const int ok = s.channel_ok[6 + i] && isfinite(s.y[6 + i]);
        const int needed = STEWART_BOARD_IMU_SOURCE != STEWART_BOARD_IMU_LINK;
        if (needed) off |= !ok;
        printf("imu  %-7s %-31s %10.5f      %s\n", IMU[i],
               STEWART_BOARD_IMU_SOURCE == STEWART_BOARD_IMU_LINK ? "from the link (PC)" : "on the board",
               s.y[6 + i], ok ? "ok" : needed ? "OFF" : "none yet (link)");
    }
    printf("estop %-6s expected released (%s)    read %s    %s\n", STEWART_BOARD_ESTOP_NAME,
           STEWART_BOARD_ESTOP_ACTIVE_HIGH ? "active high" : "active low",
           s.estop ? "ACTIVE" : "released", s.estop ? "OFF" : "ok");
    done(&io, 1);
    code = s.estop ? DAY_ONE_EXIT_ESTOP : off ? DAY_ONE_EXIT_OFF : DAY_ONE_EXIT_OK;
    printf("self-test: %s (exit code %d)\n", code ? "something is off" : "as expected", code);
    return code;
}

/* ---- --timing ---- */

static int64_t g_step_ns[TIMING_MAX_SAMPLES], g_period_ns[TIMING_MAX_SAMPLES],
               g_latency_ns[TIMING_MAX_SAMPLES];
static int64_t g_sorted[TIMING_MAX_SAMPLES];
static stewart_controller g_ctrl;            /* large: not on the stack */

static int64_t now_ns(void)
{
    struct timespec ts;
    if (clock_gettime(CLOCK_MONOTONIC, &ts)) return -1;
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

/* The step's clock: the A9's cycle counter (perf_event_open, this thread's
 * cycles) where the kernel allows it, calibrated against CLOCK_MONOTONIC;
 * else CLOCK_MONOTONIC itself. */
typedef struct step_clock { int fd; double ns_per_cycle; const char *name; } step_clock;

static int cycles(const step_clock *c, int64_t *out)
{
    uint64_t v;
    if (read(c->fd, &v, sizeof v) != (ssize_t)sizeof v) return -1;
    *out = (int64_t)v;
    return 0;
}

static int clock_setup(step_clock *c)
{
    c->fd = -1;
    c->ns_per_cycle = 1.0;
    c->name = "clock_gettime(CLOCK_MONOTONIC)";
#ifdef DAY_ONE_HAVE_PERF
    struct perf_event_attr pe;
    memset(&pe, 0, sizeof pe);
    pe.type = PERF_TYPE_HARDWARE;
    pe.size = sizeof pe;
    pe.config = PERF_COUNT_HW_CPU_CYCLES;
    pe.exclude_kernel = 1;                   /* allowed at perf_event_paranoid 2 */
    pe.exclude_hv = 1;
    const long fd = syscall(__NR_perf_event_open, &pe, 0, -1, -1, 0);
    if (fd < 0) return 0;
    c->fd = (int)fd;
    int64_t c0, c1, t0 = now_ns(), t1;
    if (cycles(c, &c0)) { close(c->fd); c->fd = -1; return 0; }
    do t1 = now_ns(); while (t1 >= 0 && t1 - t0 < CALIBRATE_NS);      /* busy: cycles count */
    if (t1 < 0 || cycles(c, &c1) || c1 <= c0) { close(c->fd); c->fd = -1; return 0; }
    c->ns_per_cycle = (double)(t1 - t0) / (double)(c1 - c0);
    c->name = "perf_event_open cycle counter";
#endif
    return 0;
}

static int stamp(const step_clock *c, int64_t *out)
{
    if (c->fd >= 0) return cycles(c, out);
    *out = now_ns();
    return *out < 0 ? -1 : 0;
}

static int cmp64(const void *a, const void *b)
{
    const int64_t x = *(const int64_t *)a, y = *(const int64_t *)b;
    return (x > y) - (x < y);
}

typedef struct series_stats {
    double min, mean, p50, p90, p99, p999, max;   /* us */
    long counts[TIMING_BINS];
} series_stats;

/* nearest-rank percentile of the sorted samples */
static double rank(const int64_t *sorted, long n, double pct)
{
    long i = (long)ceil(pct / 100.0 * (double)n) - 1;
    if (i < 0) i = 0;
    if (i >= n) i = n - 1;
    return (double)sorted[i] / 1000.0;
}

static int summarize(const int64_t *ns, long n, series_stats *st)
{
    memset(st, 0, sizeof *st);
    if (n <= 0) return -1;
    memcpy(g_sorted, ns, (size_t)n * sizeof *ns);
    qsort(g_sorted, (size_t)n, sizeof *g_sorted, cmp64);
    double sum = 0;
    for (long i = 0; i < n; ++i) {
        const double us = (double)ns[i] / 1000.0;
        sum += us;
        int b = TIMING_BINS - 1;
        while (b > 0 && us < EDGES_US[b]) --b;
        st->counts[b]++;
    }
    st->min = (double)g_sorted[0] / 1000.0;
    st->max = (double)g_sorted[n - 1] / 1000.0;
    st->mean = sum / (double)n;
    st->p50 = rank(g_sorted, n, 50);
    st->p90 = rank(g_sorted, n, 90);
    st->p99 = rank(g_sorted, n, 99);
    st->p999 = rank(g_sorted, n, 99.9);
    return 0;
}

static int print_series(const char *name, const series_stats *st, long n)
{
    printf("%-8s n %ld  min %.1f  mean %.1f  p50 %.1f  p90 %.1f  p99 %.1f  p99.9 %.1f  max %.1f us\n",
           name, n, st->min, st->mean, st->p50, st->p90, st->p99, st->p999, st->max);
    for (int b = 0; b < TIMING_BINS; ++b) {
        if (!st->counts[b]) continue;
        char range[48];
        if (b + 1 < TIMING_BINS) snprintf(range, sizeof range, "[%g, %g) us", EDGES_US[b], EDGES_US[b + 1]);
        else snprintf(range, sizeof range, "[%g, inf) us", EDGES_US[b]);
        const int bar = (int)(40.0 * (double)st->counts[b] / (double)n + 0.5);
        printf("  %-20s %8ld  %.*s\n", range, st->counts[b], bar,
               "########################################");
    }
    return 0;
}

static int json_series(FILE *fh, const char *name, const series_stats *st, long n, int last)
{
    fprintf(fh, "    \"%s\": {\"samples\": %ld, \"min_us\": %.3f, \"mean_us\": %.3f, \"p50_us\": %.3f, "
            "\"p90_us\": %.3f, \"p99_us\": %.3f, \"p99_9_us\": %.3f, \"max_us\": %.3f,\n"
            "      \"histogram\": {\"edges_us\": [", name, n, st->min, st->mean, st->p50, st->p90,
            st->p99, st->p999, st->max);
    for (int b = 0; b < TIMING_BINS; ++b) fprintf(fh, "%s%g", b ? ", " : "", EDGES_US[b]);
    fprintf(fh, "], \"last_bin_open\": true, \"counts\": [");
    for (int b = 0; b < TIMING_BINS; ++b) fprintf(fh, "%s%ld", b ? ", " : "", st->counts[b]);
    return fprintf(fh, "]}}%s\n", last ? "" : ",") < 0 ? -1 : 0;
}

/* What --timing counted over its periods. */
typedef struct timing_run {
    long n, misses, failures, refused, skipped;
    int64_t period;                          /* ns */
} timing_run;

/* tr->n periods of read, controller step (at the home pose) and write of zero
 * duty, each stamped into g_step_ns, g_period_ns and g_latency_ns; the
 * misses, failures and refused steps counted. 0, or -1 if a clock failed. */
static int measure_periods(board_io *io, step_clock *clk, timing_run *tr)
{
    const double q[6] = {g_home.xi0[0], g_home.xi0[1], g_home.xi0[2], g_home.xi0[3], g_home.xi0[4],
                         g_home.xi0[5]};
    const double zero[6] = {0, 0, 0, 0, 0, 0};
    const int64_t period = tr->period;
    board_command cmd;
    memset(&cmd, 0, sizeof cmd);
    cmd.driven = 1;                          /* zero duty: the legs never move */
    int64_t t0 = now_ns(), prev = 0;
    if (t0 < 0) return -1;
    t0 += period;
    int64_t slot = 0;                        /* the deadline's index: skipped periods count */
    for (long k = 0; k < tr->n; ++k, ++slot) {
        const int64_t deadline = t0 + slot * period;
        struct timespec ts = {(time_t)(deadline / 1000000000LL), (long)(deadline % 1000000000LL)};
        int r;
        while ((r = clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL)) == EINTR) {}
        const int64_t wake = now_ns();
        int64_t c0, c1;
        if (r || wake < 0 || stamp(clk, &c0)) return -1;
        board_sensors s;
        double F[6], duty[6];
        if (io->read(io, &s) != BOARD_IO_OK) ++tr->failures;
        stewart_controller_set_measurement_ages(&g_ctrl, s.age[0], s.age[1]);
        /* a refused step (unread legs, say) is not a representative one: counted */
        if (stewart_controller_step_duty(&g_ctrl, s.y, q, zero, zero, F, duty) != STEWART_OK) ++tr->refused;
        if (io->write(io, &cmd) != BOARD_IO_OK) ++tr->failures;
        if (stamp(clk, &c1)) return -1;
        g_step_ns[k] = clk->fd >= 0 ? (int64_t)llround((double)(c1 - c0) * clk->ns_per_cycle) : c1 - c0;
        g_latency_ns[k] = wake - deadline;
        /* the whole period's jitter: |wake-up to wake-up - T| (the first has no predecessor: 0) */
        g_period_ns[k] = k ? llabs(wake - prev - period) : 0;
        prev = wake;
        /* a step that ends past the next deadline is a miss: the periods passed
         * are skipped (as rt_loop does), so that a late loop does not pile up latency */
        const int64_t end = now_ns();
        if (end > deadline + period) {
            const int64_t behind = (end - deadline) / period;
            ++tr->misses;
            tr->skipped += (long)(behind - 1);
            slot += behind - 1;
        }
    }
    return 0;
}

/* --timing's JSON file. 0, or DAY_ONE_EXIT_USAGE if it cannot be written. */
static int write_timing_json(const day_opts *o, const timing_run *tr, const step_clock *clk,
                             const rt_stats *rs, const series_stats st[3])
{
    const double rate = 1.0 / STEWART_SAMPLE_TIME;
    const long n = tr->n;
    FILE *fh = fopen(o->json, "w");
    if (!fh) {
        fprintf(stderr, "stewart_board: error: --json %s: cannot be written (%s)\n", o->json, strerror(errno));
        return DAY_ONE_EXIT_USAGE;
    }
    fprintf(fh, "{\n  \"program\": \"stewart_board --timing\",\n  \"io\": \"%s\",\n  \"rate_hz\": %g,\n"
            "  \"period_us\": %g,\n  \"samples\": %ld,\n  \"step_clock\": \"%s\",\n  \"ns_per_cycle\": %.6f,\n"
            "  \"realtime\": %s,\n  \"memory_locked\": %s,\n  \"deadline_misses\": %ld,\n  \"periods_skipped\": %ld,\n"
            "  \"io_failures\": %ld,\n  \"controller_refused\": %ld,\n  \"series\": {\n", o->io, rate, (double)tr->period / 1000.0, n,
            clk->fd >= 0 ? "perf_cycles" : "clock_monotonic", clk->fd >= 0 ? clk->ns_per_cycle : 1.0,
            rs->realtime_granted ? "true" : "false", rs->memory_locked ? "true" : "false", tr->misses,
            tr->skipped, tr->failures, tr->refused);
    int bad = json_series(fh, "step", &st[0], n, 0);
    bad |= json_series(fh, "period_jitter", &st[1], n, 0);
    bad |= json_series(fh, "latency", &st[2], n, 1);
    bad |= fprintf(fh, "  }\n}\n") < 0;
    if (fclose(fh) || bad) {
        fprintf(stderr, "stewart_board: error: --json %s: cannot be written (%s)\n", o->json, strerror(errno));
        return DAY_ONE_EXIT_USAGE;
    }
    return 0;
}

static int timing(const day_opts *o)
{
    board_io io;
    int bst;
    /* a channel off (legs not connected yet) does not stop the measurement:
     * its outputs stay at zero duty */
    const int code = open_for_day_one(o, &io, "timing", &bst);
    if (code) return code;
    if (bst != BOARD_IO_OK) printf("timing: a channel is off (above): measured anyway, at zero duty\n");
    if (stewart_controller_init(&g_ctrl, (int32_t)sizeof g_ctrl, STEWART_MODE_DEFAULT) != STEWART_OK
        || stewart_controller_set_drive(&g_ctrl, STEWART_DRIVE_STAGE_SERVO) != STEWART_OK) {
        fprintf(stderr, "stewart_board: error: the controller cannot be set up\n");
        done(&io, 1);
        return DAY_ONE_EXIT_OPEN;
    }
    step_clock clk;
    clock_setup(&clk);
    const double rate = 1.0 / STEWART_SAMPLE_TIME;
    const int64_t period = (int64_t)llround(1e9 / rate);
    long n = (long)llround(o->seconds * rate);
    if (n < 1) n = 1;
    if (n > TIMING_MAX_SAMPLES) n = TIMING_MAX_SAMPLES;
    rt_config rc = {rate, o->priority, !o->no_rt, 0};
    rt_stats rs;
    memset(&rs, 0, sizeof rs);
    rt_prepare(&rc, &rs);
    printf("timing: %ld periods at %g Hz, the step (read, controller, write of zero duty) on %s%s, "
           "the period and latency on clock_gettime(CLOCK_MONOTONIC); SCHED_FIFO %s, memory %s\n",
           n, rate, clk.name, clk.fd >= 0 ? " (calibrated)" : "",
           rs.realtime_granted ? "granted" : "not used", rs.memory_locked ? "locked" : "not locked");
    fflush(stdout);
    timing_run tr;
    memset(&tr, 0, sizeof tr);
    tr.n = n;
    tr.period = period;
    if (measure_periods(&io, &clk, &tr)) { done(&io, 1); return DAY_ONE_EXIT_CLOCK; }
    if (clk.fd >= 0) close(clk.fd);
    done(&io, 1);
    series_stats st[3];
    summarize(g_step_ns, n, &st[0]);
    summarize(g_period_ns, n, &st[1]);
    summarize(g_latency_ns, n, &st[2]);
    print_series("step", &st[0], n);
    print_series("jitter", &st[1], n);
    print_series("latency", &st[2], n);
    printf("deadline misses %ld (%ld periods skipped), I/O failures %ld, controller steps refused %ld%s\n",
           tr.misses, tr.skipped, tr.failures, tr.refused,
           clk.fd >= 0 ? "" : " (no cycle counter here: perf_event_open refused or absent)");
    const int jst = write_timing_json(o, &tr, &clk, &rs, st);
    if (jst) return jst;
    printf("timing: written to %s\n", o->json);
    return tr.failures ? DAY_ONE_EXIT_OFF : DAY_ONE_EXIT_OK;
}

/* ---- --check-wiring ---- */

typedef struct leg_result {
    int tested, direction;                   /* +1 right way, -1 reversed, 0 not moved / untested */
    double duty, moved, speed, rest_volts;   /* the pulse's duty, m, m/s (at that duty), V */
    char why[160];
} leg_result;

static int pace(const day_opts *o, int64_t *next)
{
    if (!strcmp(o->io, "sim")) return 0;     /* the sim's clock is its sample index */
    *next += (int64_t)llround(STEWART_SAMPLE_TIME * 1e9);
    struct timespec ts = {(time_t)(*next / 1000000000LL), (long)(*next % 1000000000LL)};
    int r;
    while ((r = clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL)) == EINTR) {}
    return r;
}

/* n periods of one duty on one leg (the others zero): the legs' mean over them
 * in mean (when not NULL). 0, or DAY_ONE_EXIT_ESTOP / _OFF with the outputs at zero. */
static int hold(const day_opts *o, board_io *io, int leg, double duty, int n, double mean[6],
                int64_t *next, char *why, size_t size)
{
    board_command cmd;
    memset(&cmd, 0, sizeof cmd);
    cmd.driven = 1;
    if (leg >= 0) cmd.duty[leg] = duty;
    if (mean) memset(mean, 0, 6 * sizeof(double));
    for (int k = 0; k < n; ++k) {
        board_sensors s;
        if (io->read(io, &s) != BOARD_IO_OK) { io->safe(io); snprintf(why, size, "a read failed"); return DAY_ONE_EXIT_OFF; }
        if (s.estop) { io->safe(io); snprintf(why, size, "the E-stop input became active"); return DAY_ONE_EXIT_ESTOP; }
        for (int i = 0; i < NLEG; ++i) {
            if (!s.channel_ok[i]) {
                io->safe(io);
                snprintf(why, size, "leg %d's potentiometer unread", i + 1);
                return DAY_ONE_EXIT_OFF;
            }
            if (mean) mean[i] += s.y[i] / n;
        }
        if (io->write(io, &cmd) != BOARD_IO_OK) { io->safe(io); snprintf(why, size, "a write failed"); return DAY_ONE_EXIT_OFF; }
        if (pace(o, next)) { io->safe(io); snprintf(why, size, "the clock failed"); return DAY_ONE_EXIT_OFF; }
    }
    return 0;
}

static int write_fragment(const day_opts *o, const leg_result *r, int checked, const char *status)
{
    char tmp[4096];
    snprintf(tmp, sizeof tmp, "%s.tmp", o->out);
    FILE *fh = fopen(tmp, "w");
    if (!fh) return -1;
    fprintf(fh, "# stewart_board --check-wiring --io %s: duty %.2f for %.2f s out and back per leg\n"
            "# %s\n", o->io, o->duty, o->pulse, status);
    for (int i = 0; i < NLEG; ++i) {
        if (!r[i].tested) { fprintf(fh, "# leg %d: not checked\n", i + 1); continue; }
        fprintf(fh, "# leg %d: direction %s, moved %+.2f mm at duty %+.2f (%.1f mm/s), rest %.3f V%s%s\n",
                i + 1, r[i].direction > 0 ? "+1 (as wired)" : r[i].direction < 0 ? "-1 (reversed)" : "0 (?)",
                r[i].moved * 1e3, r[i].duty, r[i].speed * 1e3, r[i].rest_volts,
                r[i].why[0] ? ": " : "", r[i].why);
    }
    fprintf(fh, "# a reversed leg: its in1 and in2 swapped below (the motor then runs the pot's way)\n"
            "[board]\n");
    const char *const *names[2] = {STEWART_BOARD_IN1_NAME, STEWART_BOARD_IN2_NAME};
    for (int p = 0; p < 2; ++p) {
        fprintf(fh, "in%d = [", p + 1);
        for (int i = 0; i < NLEG; ++i)
            fprintf(fh, "%s\"%s\"", i ? ", " : "", names[r[i].direction < 0 ? 1 - p : p][i]);
        fprintf(fh, "]\n");
    }
    fprintf(fh, "# checked %d of %d legs\n", checked, NLEG);
    if (fflush(fh) || fsync(fileno(fh)) || fclose(fh)) { remove(tmp); return -1; }
    if (rename(tmp, o->out)) { remove(tmp); return -1; }   /* atomic: old or new, never half */
    return 0;
}

/* Leg `leg`'s result after its pulse of duty d over n periods (the legs'
 * means before and after): its move, speed and rest voltage, its direction,
 * and what is off (crossed wires, no move, too fast, reversed). 0, or
 * DAY_ONE_EXIT_OFF. */
static int judge_leg(leg_result *L, int leg, double d, int n, const double before[6],
                     const double after[6])
{
    int code = 0;
    L->tested = 1;
    L->moved = after[leg] - before[leg];
    L->speed = fabs(L->moved) / ((double)n * STEWART_SAMPLE_TIME);
    L->rest_volts = before[leg] * STEWART_BOARD_POT_GAIN[leg] + STEWART_BOARD_POT_OFFSET[leg];
    int other = -1;
    for (int j = 0; j < NLEG; ++j)
        if (j != leg && fabs(after[j] - before[j]) > WIRING_OTHER_MAX
            && (other < 0 || fabs(after[j] - before[j]) > fabs(after[other] - before[other]))) other = j;
    L->duty = d;
    L->direction = L->moved * d > 0 ? 1 : L->moved * d < 0 ? -1 : 0;
    if (other >= 0) {
        snprintf(L->why, sizeof L->why, "leg %d moved %+.2f mm too: crossed wires", other + 1,
                 (after[other] - before[other]) * 1e3);
        code = DAY_ONE_EXIT_OFF;
    } else if (fabs(L->moved) < WIRING_MIN_MOVE) {
        snprintf(L->why, sizeof L->why, "moved less than %.1f mm: motor or bridge not connected, "
                 "or duty below the dead band", WIRING_MIN_MOVE * 1e3);
        L->direction = 0;
        code = DAY_ONE_EXIT_OFF;
    } else if (L->speed > WIRING_SPEED_MAX) {
        snprintf(L->why, sizeof L->why, "%.1f mm/s is faster than a P16 can: the pot's gain "
                 "or channel is wrong", L->speed * 1e3);
        code = DAY_ONE_EXIT_OFF;
    } else if (L->direction < 0) {
        snprintf(L->why, sizeof L->why, "moved the wrong way: motor wires or IN1/IN2 swapped");
        code = DAY_ONE_EXIT_OFF;
    }
    return code;
}

static int check_wiring(const day_opts *o)
{
    board_io io;
    int code = backend(o, &io);
    if (code) { scenario_free(&g_home); return code; }
    char msg[512], why[160] = "";
    int opened;
    if (open_and_test(&io, msg, sizeof msg, &opened) != BOARD_IO_OK) { done(&io, 1); return DAY_ONE_EXIT_OPEN; }
    leg_result r[NLEG];
    memset(r, 0, sizeof r);
    board_sensors s;
    if (io.read(&io, &s) != BOARD_IO_OK) { done(&io, 1); printf("check-wiring: the first read failed\n"); return DAY_ONE_EXIT_OFF; }
    if (s.estop) {                          /* refuse to move anything */
        done(&io, 1);
        printf("check-wiring: the E-stop input %s is active: nothing moved (release it and run again)\n",
               STEWART_BOARD_ESTOP_NAME);
        return DAY_ONE_EXIT_ESTOP;
    }
    const int n = (int)ceil(o->pulse / STEWART_SAMPLE_TIME - 1e-9);
    int64_t next = now_ns();
    int checked = 0;
    code = 0;
    for (int leg = 0; leg < NLEG && !code; ++leg) {
        double before[6], after[6];
        if ((code = hold(o, &io, -1, 0, WIRING_SETTLE, before, &next, why, sizeof why))) break;
        /* out from the nearer end of the stroke: a leg in its upper half retracts
         * first, so that a pulse never drives a leg into its end stop */
        const double d = before[leg] > 0.5 * (STEWART_BOARD_LEG_MIN_LENGTH + STEWART_BOARD_LEG_MAX_LENGTH)
                       ? -o->duty : o->duty;
        if ((code = hold(o, &io, leg, d, n, NULL, &next, why, sizeof why))) break;
        if ((code = hold(o, &io, -1, 0, WIRING_SETTLE, after, &next, why, sizeof why))) break;
        leg_result *L = &r[leg];
        ++checked;
        code = judge_leg(L, leg, d, n, before, after);
        printf("leg %d (%s, %s/%s, %s): %+.2f mm at duty %+.2f, %.1f mm/s, rest %.3f V: %s%s%s\n",
               leg + 1, STEWART_BOARD_PWM_NAME[leg], STEWART_BOARD_IN1_NAME[leg], STEWART_BOARD_IN2_NAME[leg],
               STEWART_BOARD_POT_NAME[leg], L->moved * 1e3, d, L->speed * 1e3, L->rest_volts,
               code ? "OFF" : "ok", L->why[0] ? ": " : "", L->why);
        if (code) break;                     /* stop at the first leg off: outputs to zero below */
        /* back where it was: the same pulse with the opposite sign */
        if ((code = hold(o, &io, leg, -d, n, NULL, &next, why, sizeof why))) break;
    }
    io.safe(&io);
    char status[256];
    if (code && why[0]) snprintf(status, sizeof status, "STOPPED: %s (outputs at zero)", why);
    else if (code) snprintf(status, sizeof status, "STOPPED at leg %d (outputs at zero)", checked);
    else snprintf(status, sizeof status, "all %d legs move the right way", NLEG);
    if (why[0]) printf("check-wiring: %s\n", why);
    done(&io, 1);
    if (write_fragment(o, r, checked, status)) {
        fprintf(stderr, "stewart_board: error: --out %s: cannot be written (%s)\n", o->out, strerror(errno));
        return code ? code : DAY_ONE_EXIT_USAGE;
    }
    printf("check-wiring: %s; the [board] fragment written to %s (exit code %d)\n", status, o->out, code);
    return code;
}

int day_one_dispatch(int argc, char **argv, int *code)
{
    int mode = 0;
    for (int i = 1; i < argc; ++i)
        if (!strcmp(argv[i], "--self-test") || !strcmp(argv[i], "--timing")
            || !strcmp(argv[i], "--check-wiring")) mode = 1;
    for (int i = 1; i < argc; ++i)
        if (!strcmp(argv[i], "--help") || !strcmp(argv[i], "-h")) return 0;   /* main prints it */
    if (!mode) return 0;
    day_opts o;
    *code = parse(argc, argv, &o);
    if (*code) return 1;
    *code = o.mode == 1 ? self_test(&o) : o.mode == 2 ? timing(&o) : check_wiring(&o);
    fflush(stdout);
    return 1;
}
