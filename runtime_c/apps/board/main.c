/* stewart_board: the real-time controller program of the platform.
 *
 *   stewart_board --io sim|myrio --scenario step|dancing|FILE.csv [--duration S]
 *                 [--seed N] [--noise-scale X] [--noise-file FILE.csv]
 *                 [--actuators ideal|p16] [--drive static|feedforward|governed|servo]
 *                 [--rate HZ] [--priority N] [--no-rt] [--free-run] [--log FILE.csv]
 *                 [--json FILE] [--inject NAME@T[:ARG]]... [--sim-start X,Y,Z,PHI,THETA,PSI]
 *                 [--idle S] [--hold S] [--miss-budget N] [--no-imu] [--quiet]
 *                 [--link [HOST:]PORT] [--link-timeout PERIODS] [--telemetry-decimation N]
 *                 [--link-imu] [--key FILE]
 *
 * Sets up the I/O backend, the controller, the supervisor and the log thread,
 * runs the loop (rt_loop.h, board_app.h), and on every way out leaves the
 * outputs at zero duty (io->safe(), io->close(); a crash handler does the same
 * before the default action). Exit codes: 0 done (the reference ended, or a
 * graceful stop on SIGINT/SIGTERM), 2 bad input (one error line), 3 a fault
 * (the state is in the JSON). The day-one modes (--self-test, --timing,
 * --check-wiring: day_one.h) have their own options and exit codes.
 */
#define _POSIX_C_SOURCE 200809L
#include <errno.h>
#include <math.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "board_app.h"
#include "board_io_sim.h"
#include "board_report.h"
#include "day_one.h"             /* --self-test, --timing, --check-wiring */
#include "link_board.h"
#include "stewart_board_config.h"     /* the [board] section: priority, rates, budgets */
#ifdef STEWART_BOARD_WITH_MYRIO      /* CMake: -DMYRIO_C_SUPPORT_DIR=... (board/myrio.cmake) */
#include "board_io_myrio.h"
#endif

#define USAGE \
    "usage: stewart_board --io sim|myrio --scenario step|dancing|FILE.csv [--duration S]\n" \
    "       [--seed N] [--noise-scale X] [--noise-file FILE.csv] [--actuators ideal|p16]\n" \
    "       [--drive static|feedforward|governed|servo] [--rate HZ] [--priority N] [--no-rt]\n" \
    "       [--free-run] [--log FILE.csv] [--json FILE] [--inject NAME@T[:ARG]]...\n" \
    "       [--sim-start X,Y,Z,PHI,THETA,PSI] [--idle S] [--hold S] [--miss-budget N] [--no-imu] [--quiet]\n" \
    "       [--link [HOST:]PORT] [--link-timeout PERIODS] [--telemetry-decimation N] [--link-imu]\n" \
    "       [--key FILE]\n" \
    DAY_ONE_USAGE

typedef struct options {
    const char *io, *scenario, *noise_file, *log, *json, *actuators, *drive, *link, *key;
    int link_timeout, decimation, link_imu;
    double duration, noise_scale, rate, idle, hold, sim_start[6];
    unsigned long long seed;
    int priority, no_rt, free_run, quiet, miss_budget, have_start, no_imu;
    injections inject;
    const char *inject_specs[INJECT_MAX];
} options;

static volatile sig_atomic_t g_signals[2];     /* count, last signal */
static board_io *g_io;

static void on_stop(int sig) { g_signals[1] = sig; g_signals[0]++; }

static void on_crash(int sig)                  /* zero duty, then the default action */
{
    if (g_io && g_io->safe) g_io->safe(g_io);
    signal(sig, SIG_DFL);
    raise(sig);
}

__attribute__((format(printf, 1, 2)))
static int usage_error(const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    fprintf(stderr, "stewart_board: error: ");
    vfprintf(stderr, fmt, ap);
    fprintf(stderr, "\n");
    va_end(ap);
    return 2;
}

static int number(const char *opt, const char *s, double lo, double hi, double *out)
{
    char *end;
    errno = 0;
    const double v = strtod(s, &end);
    if (end == s || *end || !isfinite(v) || v < lo || v > hi) {
        char range[64];
        snprintf(range, sizeof range, "a number in [%g, %g]", lo, hi);
        return usage_error("%s must be %s, not '%s'", opt, range, s);
    }
    *out = v;
    return 0;
}

static int choice(const char *opt, const char *v, const char *const *names, int n)
{
    for (int i = 0; i < n; ++i) if (!strcmp(v, names[i])) return i;
    char list[128] = "";
    for (int i = 0; i < n; ++i) {
        strncat(list, names[i], sizeof list - strlen(list) - 1);
        if (i + 1 < n) strncat(list, "|", sizeof list - strlen(list) - 1);
    }
    usage_error("%s must be %s", opt, list);
    return -1;
}

static const char *const DRIVES[] = {"static", "feedforward", "governed", "servo"};

static void set_defaults(options *o)
{
    memset(o, 0, sizeof *o);
    o->io = "sim";
    o->actuators = NULL;                       /* myrio: p16; sim: the parameters' model */
    o->drive = "servo";
    o->duration = NAN;
    o->noise_scale = 1.0;
    o->rate = 1.0 / STEWART_SAMPLE_TIME;
    o->hold = 0.5;
    o->priority = STEWART_BOARD_RT_PRIORITY;
    o->miss_budget = -2;                       /* the supervisor's default */
    o->link_timeout = STEWART_BOARD_LINK_TIMEOUT_PERIODS;
    o->decimation = 1;
}

/* --sim-start's six numbers X,Y,Z,PHI,THETA,PSI; 0, or 2 after a usage error. */
static int parse_sim_start(const char *v, options *o)
{
    const char *p = v;
    for (int j = 0; j < 6; ++j) {
        char *end;
        o->sim_start[j] = strtod(p, &end);
        if (end == p || !isfinite(o->sim_start[j]) || (j < 5 ? *end != ',' : *end != '\0'))
            return usage_error("--sim-start must be six numbers X,Y,Z,PHI,THETA,PSI (m, rad), "
                               "not '%s'", v);
        p = end + 1;
    }
    o->have_start = 1;
    return 0;
}

/* The option a with its value v; 0, or 2 after a usage error. */
static int parse_value(const char *a, const char *v, options *o)
{
    double x;
    if (!strcmp(a, "--io")) {
        static const char *const ios[] = {"sim", "myrio"};
        const int c = choice(a, v, ios, 2);
        if (c < 0) return 2;
        o->io = ios[c];
    } else if (!strcmp(a, "--scenario")) o->scenario = v;
    else if (!strcmp(a, "--noise-file")) o->noise_file = v;
    else if (!strcmp(a, "--log")) o->log = v;
    else if (!strcmp(a, "--json")) o->json = v;
    else if (!strcmp(a, "--link")) o->link = v;
    else if (!strcmp(a, "--key")) o->key = v;
    else if (!strcmp(a, "--link-timeout") || !strcmp(a, "--telemetry-decimation")) {
        if (number(a, v, 1, 65535, &x)) return 2;
        if (x != floor(x)) return usage_error("%s must be an integer in [1, 65535], not '%s'", a, v);
        if (a[2] == 'l') o->link_timeout = (int)x; else o->decimation = (int)x;
    }
    else if (!strcmp(a, "--actuators")) {
        static const char *const acts[] = {"ideal", "p16"};
        const int c = choice(a, v, acts, 2);
        if (c < 0) return 2;
        o->actuators = acts[c];
    } else if (!strcmp(a, "--drive")) {
        const int c = choice(a, v, DRIVES, 4);
        if (c < 0) return 2;
        o->drive = DRIVES[c];
    } else if (!strcmp(a, "--duration")) { if (number(a, v, 1e-9, 1e7, &o->duration)) return 2; }
    else if (!strcmp(a, "--noise-scale")) { if (number(a, v, 0, 1e6, &o->noise_scale)) return 2; }
    else if (!strcmp(a, "--rate")) { if (number(a, v, 0.1, 100000, &o->rate)) return 2; }
    else if (!strcmp(a, "--idle")) { if (number(a, v, 0, 1e6, &o->idle)) return 2; }
    else if (!strcmp(a, "--hold")) { if (number(a, v, 0, 1e6, &o->hold)) return 2; }
    else if (!strcmp(a, "--priority")) {
        if (number(a, v, 1, 99, &x)) return 2;
        if (x != floor(x)) return usage_error("--priority must be an integer in [1, 99], not '%s'", v);
        o->priority = (int)x;
    } else if (!strcmp(a, "--miss-budget")) {
        if (number(a, v, -1, SV_MISS_RING - 1, &x)) return 2;
        if (x != floor(x)) return usage_error("--miss-budget must be an integer (-1: off), not '%s'", v);
        o->miss_budget = (int)x;
    } else if (!strcmp(a, "--seed")) {
        char *end;
        errno = 0;
        o->seed = strtoull(v, &end, 10);
        if (end == v || *end || errno || v[0] == '-')
            return usage_error("--seed must be an integer >= 0, not '%s'", v);
    } else if (!strcmp(a, "--inject")) {
        char err[512];
        if (inject_parse(&o->inject, v, err, sizeof err)) return usage_error("%s", err);
        o->inject_specs[o->inject.n - 1] = v;
    } else if (!strcmp(a, "--sim-start")) {
        if (parse_sim_start(v, o)) return 2;
    } else return usage_error("unknown option '%s'", a);
    return 0;
}

/* The options' checks against each other and the files; 0, or 2 after a
 * usage error. */
static int check_options(options *o)
{
    if (o->link_imu && !o->link) return usage_error("--link-imu needs --link");
    if (o->key && !o->link) return usage_error("--key needs --link");
    if (!o->scenario) return usage_error("--scenario is required (step, dancing or FILE.csv)");
    const int sim = !strcmp(o->io, "sim");
    if (!sim && (o->free_run || o->noise_file || o->have_start || o->inject.n))
        return usage_error("--free-run, --noise-file, --sim-start and --inject are for --io sim");
    if (!sim && fabs(o->rate * STEWART_SAMPLE_TIME - 1.0) > 1e-9)
        return usage_error("--rate: the controller's gains are for %g Hz, the rate of --io myrio",
                           1.0 / STEWART_SAMPLE_TIME);
    if (!sim && o->actuators && !strcmp(o->actuators, "ideal"))
        return usage_error("--io myrio drives P16 legs: --actuators ideal is for --io sim");
    if (!o->actuators) o->actuators = !sim || STEWART_DRIVE_MODEL ? "p16" : "ideal";
    const char *files[2] = {o->log, o->json};
    for (int i = 0; i < 2; ++i) {
        struct stat sb;
        if (files[i] && stat(files[i], &sb) == 0 && S_ISDIR(sb.st_mode))
            return usage_error("%s %s: is a folder, not a file", i ? "--json" : "--log", files[i]);
    }
    if (o->json) {                     /* writable? (the JSON is written at the end) */
        char tmp[4096];
        snprintf(tmp, sizeof tmp, "%s.tmp", o->json);
        FILE *fh = fopen(tmp, "w");
        if (!fh) return usage_error("--json %s: cannot be written (%s)", o->json, strerror(errno));
        fclose(fh);
        remove(tmp);
    }
    return 0;
}

static int parse(int argc, char **argv, options *o)
{
    set_defaults(o);
    for (int i = 1; i < argc; ++i) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--help") || !strcmp(a, "-h")) { fputs(USAGE, stdout); exit(0); }
        if (!strcmp(a, "--no-rt")) { o->no_rt = 1; continue; }
        if (!strcmp(a, "--free-run")) { o->free_run = 1; continue; }
        if (!strcmp(a, "--quiet")) { o->quiet = 1; continue; }
        if (!strcmp(a, "--no-imu")) { o->no_imu = 1; continue; }
        if (!strcmp(a, "--link-imu")) { o->link_imu = 1; continue; }
        if (strncmp(a, "--", 2)) return usage_error("unexpected argument '%s'", a);
        if (!v) return usage_error("%s needs a value", a);
        ++i;
        if (parse_value(a, v, o)) return 2;
    }
    return check_options(o);
}

static int drive_stage(const char *name)
{
    for (int i = 0; i < 4; ++i) if (!strcmp(name, DRIVES[i])) return STEWART_DRIVE_STAGE_STATIC + i;
    return STEWART_DRIVE_STAGE_SERVO;
}

static void provenance(char *out, size_t size, const options *o, int driven)
{
    char sha[65];
    stewart_controller_params_sha256(sha, sizeof sha);
    snprintf(out, size, "# stewart-codegen provenance: version=stewart_board-4 params_sha256=%s "
             "mode=default seed=%llu noise_scale=%.17g controller=c fl_at_true_state=0 "
             "feedforward=1 velocity_reference=paper use_ekf=1 saturate=1%s%s program=stewart_board "
             "io=%s noise=%s", sha, o->seed, !strcmp(o->io, "sim") ? o->noise_scale : 0.0,
             driven ? " actuators=p16 drive=" : "", driven ? o->drive : "", o->io,
             o->noise_file ? "file" : "xoshiro256");
}

static board_app app;
static link_board lb;
static scenario builtin[2];     /* the link's SCENARIO 1 (step) and 2 (dancing) */          /* the controller and the log ring are large: not on the stack */
static board_log blog;
static metrics run_metrics;

/* The log thread's hook: the supervisor's transitions printed, the link's LOG requests served. */
typedef struct log_hook_ctx { board_report *rep; link_board *link; } log_hook_ctx;
static void log_hook(void *arg)
{
    log_hook_ctx *h = arg;
    board_report_transitions(h->rep);
    if (h->link) link_board_serve_log(h->link);
}

/* The I/O backend of --io into io; 0, or 2 after a usage error. */
static int open_backend(options *o, const scenario *sc, int driven, int sim, board_io *io)
{
    char err[1024];
    if (sim) {
        board_io_sim_config cfg = {driven, {0}, o->seed, o->noise_scale, o->noise_file, sc->n, &o->inject, 0u};
        memcpy(cfg.xi0, sc->xi0, sizeof cfg.xi0);
        if (o->have_start) { memcpy(cfg.xi0, o->sim_start, sizeof o->sim_start); memset(cfg.xi0 + 6, 0, 48); }
        if (board_io_sim_create(io, &cfg, err, sizeof err)) return usage_error("%s", err);
        return 0;
    }
    (void)err;
#ifdef STEWART_BOARD_WITH_MYRIO
    const int mst = board_io_myrio_init(io);
    if (mst) return usage_error("--io myrio: the backend cannot be set up (status %d)", mst);
    static char describe[4096];          /* the pin map, calibration and PWM figures */
    if (!o->quiet && board_io_myrio_describe(describe, sizeof describe) == BOARD_IO_OK)
        fputs(describe, stdout);
    return 0;
#else
    return usage_error("--io myrio: this build has no myrio backend (configure CMake with "
                       "-DMYRIO_C_SUPPORT_DIR=...)");
#endif
}

static void install_signal_handlers(void)
{
    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_stop;
    sigaction(SIGINT, &sa, NULL);
    sigaction(SIGTERM, &sa, NULL);
    const int crashes[] = {SIGSEGV, SIGBUS, SIGFPE, SIGILL, SIGABRT};
    for (int i = 0; i < 5; ++i) signal(crashes[i], on_crash);
}

/* The link of --link into lb and the app; 0, or 2 after a usage error. */
static int open_link(options *o, scenario *sc)
{
    char err[1024];
    if (link_board_open(&lb, o->link, o->key, o->link_timeout, o->decimation, sc->xi0, o->rate, err,
                        sizeof err))
        return usage_error("%s", err);
    if (!lb.key.set)                  /* no key, no commands: said once, at start */
        fprintf(stderr, "stewart_board: warning: the link has no key (%s): every datagram is "
                "refused (runtime_py keygen; docs/link.md, \"Keys\")\n", lb.key_problem);
    lb.imu_from_link = o->link_imu;
    lb.log_path = o->log;
    lb.log_bytes = &blog.flushed_bytes;
    lb.log_stopping = &blog.stop;
    lb.scenarios[0] = sc;
    const char *names[2] = {"step", "dancing"};
    for (int i = 0; i < 2; ++i) {
        if (scenario_load(&builtin[i], names[i], STEWART_SAMPLE_TIME, err, sizeof err))
            return usage_error("%s", err);
        lb.scenarios[1 + i] = &builtin[i];
    }
    app.link = &lb;
    app.link_reference = link_board_reference;
    app.link_ctx = &lb;
    return 0;
}

/* The app (main's fields of board_app), its supervisor, the link; 0, 2 after
 * a usage error, or 3 if the controller cannot be set up. */
static int set_up_app(options *o, scenario *sc, board_io *io, int driven, int sim)
{
    app.io = io;
    app.sc = sc;
    app.driven = driven;
    app.drive_stage = drive_stage(o->drive);
    app.rate_hz = o->rate;
    app.idle_periods = (int64_t)ceil(o->idle * o->rate - 1e-9);
    app.hold_periods = (int64_t)ceil(o->hold * o->rate - 1e-9);
    app.inject = &o->inject;
    app.log = &blog;
    app.metrics = &run_metrics;
    app.signals = g_signals;
    metrics_init(&run_metrics, STEWART_SAMPLE_TIME, sim, driven);
    sv_config svc;
    sv_default_config(&svc, o->rate);
    if (o->miss_budget != -2) svc.miss_budget = o->miss_budget;
    if (o->no_imu) svc.imu_budget = -1;            /* the legs alone (no IMU until the link) */
    if (o->link && open_link(o, sc)) return 2;
    if (sv_init(&app.sv, &svc) || board_app_init(&app)) {
        fprintf(stderr, "stewart_board: error: the controller cannot be set up\n");
        return 3;
    }
    return 0;
}

static void print_banner(const options *o, const scenario *sc, int driven)
{
    if (o->priority < 50 || o->priority > 80)
        fprintf(stderr, "stewart_board: warning: priority %d is outside 50-80 (PREEMPT_RT's "
                "interrupt threads run at 50; 99 is for the kernel's own watchdogs)\n", o->priority);
    if (!o->quiet)
        printf("stewart_board: io %s, scenario %s (%.2f s, %ld samples), %s legs%s%s, %g Hz%s\n",
               o->io, sc->name, (double)(sc->n - 1) * sc->dt, sc->n, driven ? "P16" : "ideal",
               driven ? ", drive stage " : "", driven ? o->drive : "", o->rate,
               o->free_run ? ", free run" : "");
    if (!o->quiet && o->link)
        printf("stewart_board: link on udp %s, timeout %d periods, telemetry every %d period(s)\n",
               o->link, o->link_timeout, o->decimation);
    fflush(stdout);
}

/* The backend opened and self-tested (READY, or a fault), the log thread, the
 * loop; then zero duty, the backend closed and the log written. */
static void run(const options *o, board_io *io, board_report *rep, rt_stats *stats)
{
    rt_config rc = {o->rate, o->priority, !o->no_rt, o->free_run};
    char msg[SV_REASON_MAX] = "";
    int st = io->open(io);
    if (st == BOARD_IO_OK) st = io->self_test(io, msg, sizeof msg);
    if (st != BOARD_IO_OK) {
        char d[SV_REASON_MAX + 32];
        snprintf(d, sizeof d, "%s (status %d)", msg[0] ? msg : "open() failed", st);
        sv_fault(&app.sv, SV_SRC_SELF_TEST, 0, d);
    } else {
        sv_apply(&app.sv, SV_EV_READY, 0, msg);
    }
    log_hook_ctx hook = {rep, o->link ? &lb : NULL};
    if (board_log_start(&blog, log_hook, &hook)) {
        fprintf(stderr, "stewart_board: warning: no log thread: the log is written at the end\n");
    }
    if (app.sv.state != SV_FAULT) {
        rt_prepare(&rc, stats);
        if (rt_run(&rc, board_period, &app, stats) != RT_OK)
            sv_fault(&app.sv, SV_SRC_DEADLINE, app.last_period, "the loop's clock failed");
    }
    io->safe(io);                    /* every way out: zero duty */
    io->close(io);
    if (board_log_close(&blog) != BOARD_LOG_OK)
        fprintf(stderr, "stewart_board: warning: the log %s could not be written completely\n", o->log);
}

int main(int argc, char **argv)
{
    int day_one_code;
    if (day_one_dispatch(argc, argv, &day_one_code)) return day_one_code;
    options o;
    if (parse(argc, argv, &o)) return 2;
    char err[1024];
    scenario sc;
    if (scenario_load(&sc, o.scenario, STEWART_SAMPLE_TIME, err, sizeof err)
        || (isfinite(o.duration) && scenario_truncate(&sc, o.duration, err, sizeof err)))
        return usage_error("%s", err);
    const int driven = !strcmp(o.actuators, "p16"), sim = !strcmp(o.io, "sim");
    board_io io;
    memset(&io, 0, sizeof io);
    int code = open_backend(&o, &sc, driven, sim, &io);
    if (code) return code;
    g_io = &io;
    char prov[1024];
    provenance(prov, sizeof prov, &o, driven);
    const int blocking = o.free_run;
    if (board_log_open(&blog, o.log, prov, driven, blocking, err, sizeof err))
        return usage_error("%s", err);
    install_signal_handlers();
    if ((code = set_up_app(&o, &sc, &io, driven, sim))) return code;
    print_banner(&o, &sc, driven);

    board_report rep = {.app = &app, .io_name = o.io, .actuators = o.actuators,
                        .drive = o.drive, .noise_file = o.noise_file, .log_file = o.log,
                        .json_file = o.json, .inject_specs = o.inject_specs,
                        .n_inject = o.inject.n, .seed = o.seed, .noise_scale = o.noise_scale,
                        .have_sim = sim, .quiet = o.quiet};
    rt_stats stats;
    memset(&stats, 0, sizeof stats);
    stats.rate_hz = o.rate;
    stats.free_run = o.free_run;
    rep.rt = &stats;
    run(&o, &io, &rep, &stats);
    int exit_code = app.sv.state == SV_FAULT ? 3 : 0;
    rep.exit_code = exit_code;
    if (sim) board_io_sim_get_record(&io, &rep.sim);
    board_report_print(&rep);
    if (o.json && board_report_json(&rep, o.json)) {
        fprintf(stderr, "stewart_board: error: %s: cannot be written (%s)\n", o.json, strerror(errno));
        exit_code = exit_code ? exit_code : 2;
    }
    if (sim) board_io_sim_destroy(&io);
    scenario_free(&sc);
    if (o.link) {
        link_board_close(&lb);
        for (int i = 0; i < 2; ++i) scenario_free(&builtin[i]);
    }
    g_io = NULL;
    return exit_code;
}
