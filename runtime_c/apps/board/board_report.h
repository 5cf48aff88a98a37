/* What stewart_board prints and writes after a run: the summary lines on
 * stdout, the live transition lines (printed from the log thread), and the
 * JSON (--json): the metric keys of `runtime_py sim --json` (metrics.h) plus
 * the loop's timing, the supervisor's final state, fault and transitions,
 * and, with the sim backend, what the outputs got.
 */
#ifndef STEWART_BOARD_REPORT_H
#define STEWART_BOARD_REPORT_H

#include <stdio.h>

#include "board_app.h"
#include "board_io_sim.h"

typedef struct board_report {
    const board_app *app;             /* the run's app: supervisor, metrics, log */
    const rt_stats *rt;               /* the loop's timing */
    const char *io_name;              /* the I/O backend (--io) */
    const char *actuators;            /* ideal or p16 (--actuators), NULL: the parameters' */
    const char *drive;                /* the drive stage (--drive) of driven legs */
    const char *noise_file;           /* the sim backend's noise (--noise-file), NULL: none */
    const char *log_file;             /* the CSV log (--log), NULL: none */
    const char *json_file;            /* this JSON (--json), NULL: none */
    const char *const *inject_specs;  /* the faults injected (--inject), n_inject of them */
    int n_inject;                     /* how many */
    unsigned long long seed;          /* the sim backend's noise seed */
    double noise_scale;               /* the sim backend's noise scale */
    int have_sim;                     /* the sim backend ran: sim is valid */
    board_io_sim_record sim;          /* what the sim backend's outputs got */
    int exit_code;                    /* the program's exit code */
    int quiet;                        /* no live transition lines */
    unsigned printed;                 /* transitions printed so far (the log thread's) */
} board_report;

/* The log thread's hook: print the supervisor's transitions not printed yet. */
void board_report_transitions(void *report);
/* The summary lines (metrics, timing, exit) on stdout. */
int board_report_print(const board_report *r);
/* The JSON, written to path atomically (a temporary file, then renamed). */
int board_report_json(const board_report *r, const char *path);

#endif /* STEWART_BOARD_REPORT_H */
