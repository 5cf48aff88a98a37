/* The fixed-rate loop: see rt_loop.h. */
#define _POSIX_C_SOURCE 200809L
#include "rt_loop.h"

#include <errno.h>
#include <math.h>
#include <pthread.h>
#include <sched.h>
#include <stdio.h>
#include <string.h>
#include <sys/mman.h>
#include <time.h>

static int64_t ns_of(const struct timespec *ts)
{
    return (int64_t)ts->tv_sec * 1000000000 + ts->tv_nsec;
}

static struct timespec ts_of(int64_t ns)
{
    struct timespec ts = {(time_t)(ns / 1000000000), (long)(ns % 1000000000)};
    return ts;
}

static int64_t now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ns_of(&ts);
}

/* Touch every page of RT_STACK_PREFAULT bytes of stack, so that the loop's
 * stack is mapped (and locked) before the first period. */
static void prefault_stack(void)
{
    volatile unsigned char buf[RT_STACK_PREFAULT];
    for (size_t i = 0; i < sizeof buf; i += 1024) buf[i] = 0;
}

int rt_prepare(const rt_config *cfg, rt_stats *stats)
{
    if (!cfg || !stats || !(cfg->rate_hz > 0) || cfg->priority < 1 || cfg->priority > 99)
        return RT_ERR_ARGUMENT;
    memset(stats, 0, sizeof *stats);
    stats->priority = cfg->priority;
    stats->rate_hz = cfg->rate_hz;
    stats->free_run = cfg->free_run;
    if (!cfg->realtime || cfg->free_run) return RT_OK;
    char why[200] = "";
    if (mlockall(MCL_CURRENT | MCL_FUTURE) == 0) stats->memory_locked = 1;
    else snprintf(why, sizeof why, "mlockall: %s", strerror(errno));
    prefault_stack();
    struct sched_param sp;
    memset(&sp, 0, sizeof sp);
    sp.sched_priority = cfg->priority;
    const int e = pthread_setschedparam(pthread_self(), SCHED_FIFO, &sp);
    if (e == 0) stats->realtime_granted = 1;
    else snprintf(why + strlen(why), sizeof why - strlen(why), "%sSCHED_FIFO priority %d: %s",
                  why[0] ? "; " : "", cfg->priority, strerror(e));
    if (why[0])     /* the one warning */
        fprintf(stderr, "stewart_board: warning: not all real-time settings are permitted here "
                "(%s): going on without them\n", why);
    return RT_OK;
}

int rt_run(const rt_config *cfg, rt_period_fn fn, void *ctx, rt_stats *stats)
{
    if (!cfg || !fn || !stats || !(cfg->rate_hz > 0)) return RT_ERR_ARGUMENT;
    const int64_t period = (int64_t)llround(1e9 / cfg->rate_hz);
    const int64_t start = now_ns();
    int64_t deadline = start + (cfg->free_run ? 0 : period);
    rt_tick tick = {0, 0, 0};
    for (;;) {
        int64_t wake = now_ns();
        if (!cfg->free_run) {
            const struct timespec ts = ts_of(deadline);
            int e;
            while ((e = clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL)) == EINTR) {}
            if (e) return RT_ERR_CLOCK;
            wake = now_ns();
            const int64_t late = wake - deadline;
            if (late > stats->latency_max_ns) stats->latency_max_ns = late;
            stats->latency_sum_ns += (double)late;
            const int64_t us = late / 1000;
            stats->hist[us < RT_HIST_BINS ? us : RT_HIST_BINS]++;
            if (late >= period) {               /* this period's slot has passed: skip */
                const int64_t m = late / period;
                stats->misses++;
                stats->skipped += m;
                tick.period += m;
                tick.skipped = (uint32_t)m;
                deadline += m * period;
            }
            tick.latency_ns = wake - deadline;
        }
        const int r = fn(ctx, &tick);
        const int64_t end = now_ns();
        stats->periods++;
        if (end - wake > stats->work_max_ns) stats->work_max_ns = end - wake;
        stats->work_sum_ns += (double)(end - wake);
        if (r != RT_CONTINUE) {
            stats->wall_s = (double)(end - start) * 1e-9;
            return r < 0 ? r : RT_OK;
        }
        tick.period++;
        tick.skipped = 0;
        deadline += period;
    }
}

double rt_latency_percentile(const rt_stats *stats, double pct)
{
    uint64_t total = 0, seen = 0;
    for (int i = 0; i <= RT_HIST_BINS; ++i) total += stats->hist[i];
    if (total == 0) return 0.0;
    const double want = pct / 100.0 * (double)total;
    for (int i = 0; i <= RT_HIST_BINS; ++i) {
        seen += stats->hist[i];
        if ((double)seen >= want) return (double)i;
    }
    return (double)RT_HIST_BINS;
}
