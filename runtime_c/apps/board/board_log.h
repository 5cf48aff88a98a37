/* The program's low-priority output thread: the time-series log and live
 * printing, fed by the loop through a lock-free single-producer ring buffer.
 *
 * The loop pushes one row per control step (board_log_push: a copy into the
 * ring and a release store of the head index; never a lock, a system call or
 * an allocation). The drainer thread (SCHED_OTHER, below the loop's
 * SCHED_FIFO; 256 KiB stack) wakes every 10 ms, writes the rows to the CSV
 * and calls a hook (the program prints the supervisor's new transitions from
 * it; the link serves LOG requests from it). After each drain the CSV is
 * flushed, so that its bytes on file (flushed_bytes) can be read back while
 * it grows. When the ring is full the row is dropped and counted, unless the log
 * is blocking (free run, no real time): then the loop waits for room, so that
 * a simulation's log is complete.
 *
 * The CSV is runtime_py's timeseries.csv (runtime_py/output.py): one
 * provenance comment line "# stewart-codegen provenance: key=value ...", the
 * header row, then per row t, xi_0..11, xi_hat_0..11, y_0..11, q_des_0..5,
 * qd_des_0..5, qdd_des_0..5, F_0..5 and, on P16 legs, duty_0..5, all %.17g
 * (NaN as "nan": the true state xi where the backend has none).
 */
#ifndef STEWART_BOARD_LOG_H
#define STEWART_BOARD_LOG_H

#include <pthread.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>

#define BOARD_LOG_CAPACITY 2048      /* rows; a power of two (20 s at 100 Hz) */

enum { BOARD_LOG_OK = 0, BOARD_LOG_DROPPED = 1, BOARD_LOG_ERR_IO = -1, BOARD_LOG_ERR_THREAD = -2,
       BOARD_LOG_ERR_ARGUMENT = -3 };

typedef struct board_log_row {
    double t, xi[12], xi_hat[12], y[12], q_des[6], qd_des[6], qdd_des[6], F[6], duty[6];
} board_log_row;

typedef struct board_log {
    FILE *fh;                 /* NULL: no CSV, the thread only runs the hook */
    int driven, blocking;
    uint32_t head, tail;      /* head: the loop's (release), tail: the drainer's (release) */
    uint64_t rows_written, dropped;
    volatile uint64_t flushed_bytes;   /* the CSV's bytes on file (flushed after each drain) */
    int stop, io_error, started;
    pthread_t thread;
    void (*hook)(void *ctx);
    void *hook_ctx;
    board_log_row ring[BOARD_LOG_CAPACITY];
} board_log;

/* Open the CSV (path NULL: none) and write its provenance line and header. */
int board_log_open(board_log *log, const char *path, const char *provenance, int driven,
                   int blocking, char *err, size_t size);
/* Start the drainer thread; hook (may be NULL) runs in it every wake-up and at the end. */
int board_log_start(board_log *log, void (*hook)(void *ctx), void *ctx);
/* From the loop: BOARD_LOG_OK, or BOARD_LOG_DROPPED when the ring is full. */
int board_log_push(board_log *log, const board_log_row *row);
/* Drain what is left, stop the thread, close the file (BOARD_LOG_ERR_IO if a write failed). */
int board_log_close(board_log *log);

#endif /* STEWART_BOARD_LOG_H */
