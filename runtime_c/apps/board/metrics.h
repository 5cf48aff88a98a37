/* The run's figures, accumulated per RUN sample without storing the run, with
 * the keys and definitions of runtime_py/output.py's metrics() (the keys of
 * `runtime_py sim --json`):
 *
 *   e_t = |xi - xi_des|, e_l = |xi_hat - xi| (2-norms over the 12 states):
 *   e_t_final, e_t_rms, e_t_last1s_rms (the last round(1 / dt) samples), the
 *   same for e_l, tracking_rms and estimation_rms per state, and the time
 *   outside r_t = 0.02 and r_l = 0.01. They need the true state xi: the sim
 *   backend has it; on the real board (no truth) they are left out.
 *   peak_force (leg, t), saturated_time_s (a force at a limit), peak_duty,
 *   duty_saturated_s and duty_saturated_longest_s (|duty| at 1; null with
 *   ideal legs), status_counts, condition_counts (samples per condition of
 *   the step's conditions bitmask), n_samples, duration_s.
 */
#ifndef STEWART_BOARD_METRICS_H
#define STEWART_BOARD_METRICS_H

#include <stdint.h>
#include <stdio.h>

#include <stewart/stewart_controller.h>

#define METRICS_LAST_MAX 10000      /* samples of the last second: dt >= 0.1 ms */
#define METRICS_R_T 0.02
#define METRICS_R_L 0.01

enum { METRICS_OK = 0, METRICS_ERR_ARGUMENT = -1 };

typedef struct metrics {
    double dt;
    int have_truth, driven;
    long n, last_n;
    double t_first, t_last;
    double e_t, e_l, sum_et2, sum_el2, track_sq[12], est_sq[12];
    double last_et2[METRICS_LAST_MAX], last_el2[METRICS_LAST_MAX];
    long outside_rt, outside_rl;
    double peak_force, peak_force_t;
    int peak_force_leg;
    long force_saturated;
    double peak_duty;
    long duty_saturated, duty_run[6], duty_longest;
    long status_counts[STEWART_N_STATUS], status_other;  /* samples per status; unknown ones */
    long condition_counts[32];      /* samples with bit 1 << code of the conditions */
} metrics;

int metrics_init(metrics *m, double dt, int have_truth, int driven);
/* One RUN sample: xi may be NULL (no truth), duty NULL with ideal legs. */
int metrics_add(metrics *m, double t, const double xi[12], const double xi_hat[12],
                const double q_des[6], const double qd_des[6], const double F[6],
                const double duty[6], int32_t status, uint32_t conditions);
/* The metrics as JSON members ("key": value,\n each, indented), for main's object. */
int metrics_write_json(const metrics *m, FILE *fh);

#endif /* STEWART_BOARD_METRICS_H */
