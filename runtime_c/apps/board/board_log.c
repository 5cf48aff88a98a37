/* The log thread and its ring buffer: see board_log.h. */
#define _POSIX_C_SOURCE 200809L
#include "board_log.h"

#include <errno.h>
#include <math.h>
#include <sched.h>
#include <string.h>
#include <time.h>

#define MASK (BOARD_LOG_CAPACITY - 1)

static void sleep_ms(long ms)
{
    struct timespec ts = {ms / 1000, (ms % 1000) * 1000000L};
    while (nanosleep(&ts, &ts) == -1 && errno == EINTR) {}
}

static void put(FILE *fh, const double *v, int n)
{
    for (int i = 0; i < n; ++i) {
        if (isnan(v[i])) fputs(",nan", fh);
        else fprintf(fh, ",%.17g", v[i]);
    }
}

static void write_row(board_log *log, const board_log_row *r)
{
    FILE *fh = log->fh;
    fprintf(fh, "%.17g", r->t);
    put(fh, r->xi, 12); put(fh, r->xi_hat, 12); put(fh, r->y, 12);
    put(fh, r->q_des, 6); put(fh, r->qd_des, 6); put(fh, r->qdd_des, 6); put(fh, r->F, 6);
    if (log->driven) put(fh, r->duty, 6);
    if (fputc('\n', fh) == EOF) log->io_error = 1;
    log->rows_written++;
}

/* Write every row the loop has published; returns how many. */
static uint32_t drain(board_log *log)
{
    const uint32_t head = __atomic_load_n(&log->head, __ATOMIC_ACQUIRE);
    uint32_t tail = log->tail, n = 0;
    for (; tail != head; ++tail, ++n) {
        if (log->fh) write_row(log, &log->ring[tail & MASK]);
        __atomic_store_n(&log->tail, tail + 1, __ATOMIC_RELEASE);
    }
    return n;
}

static void *drainer(void *arg)
{
    board_log *log = arg;
    for (;;) {
        const int stop = __atomic_load_n(&log->stop, __ATOMIC_ACQUIRE);
        if (drain(log) && log->fh) {
            if (fflush(log->fh) != 0) log->io_error = 1;
            const long at = ftell(log->fh);
            if (at > 0) __atomic_store_n(&log->flushed_bytes, (uint64_t)at, __ATOMIC_RELEASE);
        }
        if (log->hook) log->hook(log->hook_ctx);
        if (stop) break;
        sleep_ms(10);
    }
    if (log->fh && fflush(log->fh) != 0) log->io_error = 1;
    return NULL;
}

int board_log_open(board_log *log, const char *path, const char *provenance, int driven,
                   int blocking, char *err, size_t size)
{
    if (!log) return BOARD_LOG_ERR_ARGUMENT;
    memset(log, 0, offsetof(board_log, ring));
    log->driven = driven;
    log->blocking = blocking;
    if (!path) return BOARD_LOG_OK;
    log->fh = fopen(path, "w");
    if (!log->fh) {
        snprintf(err, size, "--log %s: cannot be written (%s)", path, strerror(errno));
        return BOARD_LOG_ERR_IO;
    }
    static char buf[1 << 16];              /* stdio's buffer: no allocation when writing */
    setvbuf(log->fh, buf, _IOFBF, sizeof buf);
    fprintf(log->fh, "%s\n", provenance);
    static const struct { const char *name; int n; } cols[] = {
        {"xi", 12}, {"xi_hat", 12}, {"y", 12}, {"q_des", 6}, {"qd_des", 6}, {"qdd_des", 6},
        {"F", 6}, {"duty", 6}};
    fputs("t", log->fh);
    for (int c = 0; c < (driven ? 8 : 7); ++c)
        for (int i = 0; i < cols[c].n; ++i) fprintf(log->fh, ",%s_%d", cols[c].name, i);
    fputc('\n', log->fh);
    if (fflush(log->fh) != 0) log->io_error = 1;
    const long at = ftell(log->fh);
    log->flushed_bytes = at > 0 ? (uint64_t)at : 0;
    return BOARD_LOG_OK;
}

int board_log_start(board_log *log, void (*hook)(void *ctx), void *ctx)
{
    if (!log) return BOARD_LOG_ERR_ARGUMENT;
    log->hook = hook;
    log->hook_ctx = ctx;
    pthread_attr_t attr;
    struct sched_param sp;
    memset(&sp, 0, sizeof sp);
    pthread_attr_init(&attr);
    pthread_attr_setstacksize(&attr, 256 * 1024);
    pthread_attr_setinheritsched(&attr, PTHREAD_EXPLICIT_SCHED);
    pthread_attr_setschedpolicy(&attr, SCHED_OTHER);
    pthread_attr_setschedparam(&attr, &sp);
    const int e = pthread_create(&log->thread, &attr, drainer, log);
    pthread_attr_destroy(&attr);
    if (e) return BOARD_LOG_ERR_THREAD;
    log->started = 1;
    return BOARD_LOG_OK;
}

int board_log_push(board_log *log, const board_log_row *row)
{
    const uint32_t head = log->head;
    while (head - __atomic_load_n(&log->tail, __ATOMIC_ACQUIRE) >= BOARD_LOG_CAPACITY) {
        if (!log->blocking || !log->started) { log->dropped++; return BOARD_LOG_DROPPED; }
        sleep_ms(1);
    }
    log->ring[head & MASK] = *row;
    __atomic_store_n(&log->head, head + 1, __ATOMIC_RELEASE);
    return BOARD_LOG_OK;
}

int board_log_close(board_log *log)
{
    if (!log) return BOARD_LOG_ERR_ARGUMENT;
    if (log->started) {
        __atomic_store_n(&log->stop, 1, __ATOMIC_RELEASE);
        pthread_join(log->thread, NULL);
        log->started = 0;
    } else {
        drain(log);
        if (log->hook) log->hook(log->hook_ctx);
    }
    int st = log->io_error ? BOARD_LOG_ERR_IO : BOARD_LOG_OK;
    if (log->fh) {
        if (fclose(log->fh) != 0) st = BOARD_LOG_ERR_IO;
        log->fh = NULL;
    }
    return st;
}
