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
    const board_app *app;
    const rt_stats *rt;
    const char *io_name, *actuators, *drive, *noise_file, *log_file, *json_file;
    const char *const *inject_specs;
    int n_inject;
    unsigned long long seed;
    double noise_scale;
    int have_sim;
    board_io_sim_record sim;      /* valid when have_sim */
    int exit_code;
    int quiet;
    unsigned printed;             /* transitions printed so far (the log thread's) */
} board_report;

/* The log thread's hook: print the supervisor's transitions not printed yet. */
void board_report_transitions(void *report);
/* The summary lines (metrics, timing, exit) on stdout. */
int board_report_print(const board_report *r);
/* The JSON, written to path atomically (a temporary file, then renamed). */
int board_report_json(const board_report *r, const char *path);

#endif /* STEWART_BOARD_REPORT_H */
