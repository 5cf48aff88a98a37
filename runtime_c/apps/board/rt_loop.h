/* The fixed-rate loop of stewart_board (PREEMPT_RT conventions, hardware.md).
 *
 * rt_prepare: mlockall(MCL_CURRENT | MCL_FUTURE), a pre-faulted stack
 * (RT_STACK_PREFAULT bytes), SCHED_FIFO at the priority for the calling
 * thread only. Where a step is not permitted (a normal host, qemu) it warns
 * once on stderr and goes on; rt_stats says what was granted.
 *
 * rt_run calls the period function once per period, at absolute deadlines
 * t_k = t_0 + k T on CLOCK_MONOTONIC (clock_nanosleep with TIMER_ABSTIME; a
 * signal's EINTR resumes the sleep). The latency of a period is its wake-up
 * time minus its deadline (histogram of 1 us bins up to 1 ms, and an overflow
 * bin; max and mean). A period whose work ends after the next deadline is a
 * deadline miss: the loop skips the whole periods that have passed (their
 * indices are skipped too, so that k stays wall-clock time / T) and tells the
 * next call how many. In free run (simulation only) it never sleeps: no
 * deadlines, no latency, no misses.
 */
#ifndef STEWART_BOARD_RT_LOOP_H
#define STEWART_BOARD_RT_LOOP_H

#include <stdint.h>

#define RT_STACK_PREFAULT (256 * 1024)
#define RT_HIST_BINS 1000             /* 1 us bins [0, 1000) us, then one overflow bin */

enum { RT_OK = 0, RT_ERR_ARGUMENT = -1, RT_ERR_CLOCK = -2 };
/* what the period function returns */
enum { RT_CONTINUE = 0, RT_STOP = 1 };

typedef struct rt_config {
    double rate_hz;      /* periods per second */
    int priority;        /* SCHED_FIFO priority, 1-99 */
    int realtime;        /* 1: ask for mlockall and SCHED_FIFO; 0: normal scheduling */
    int free_run;        /* 1: no sleeping (simulation) */
} rt_config;

typedef struct rt_tick {
    int64_t period;      /* k: periods since the start, skipped ones included */
    uint32_t skipped;    /* periods skipped just before this one (a miss) */
    int64_t latency_ns;  /* wake-up minus deadline (0 in free run) */
} rt_tick;

typedef struct rt_stats {
    int memory_locked, realtime_granted, priority;
    double rate_hz;
    int free_run;
    int64_t periods;         /* period functions called */
    int64_t misses;          /* deadline misses (periods whose work ended past the next deadline) */
    int64_t skipped;         /* periods skipped by them */
    int64_t latency_max_ns, work_max_ns;
    double latency_sum_ns, work_sum_ns;
    uint32_t hist[RT_HIST_BINS + 1];
    double wall_s;           /* from the first deadline to the end */
} rt_stats;

typedef int (*rt_period_fn)(void *ctx, const rt_tick *tick);

/* Lock memory, pre-fault the stack, SCHED_FIFO (per cfg->realtime). */
int rt_prepare(const rt_config *cfg, rt_stats *stats);
/* Run until fn returns RT_STOP (or a negative status, returned). */
int rt_run(const rt_config *cfg, rt_period_fn fn, void *ctx, rt_stats *stats);
/* Latency percentile (0-100) in us from the histogram (the overflow bin counts as 1000). */
double rt_latency_percentile(const rt_stats *stats, double pct);

#endif /* STEWART_BOARD_RT_LOOP_H */
