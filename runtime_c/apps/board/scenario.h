/* The references stewart_board tracks: the paper's "step" and "dancing"
 * scenarios and CSV trajectories, sample for sample as runtime_py/scenarios.py
 * computes them (the same formulas, the same floating-point operations in the
 * same order, so the references are equal to the last bit but for sin/cos).
 *
 *   step     60 s: z_des = 0.4 m, then 0.075 m in x, y and 0.15 rad in phi,
 *            theta, psi for 10 s each in turn; qd_des = qdd_des = 0
 *   dancing  20 s: q_des = (0, 0, 0.4, 0.1 sin t, 0.1 cos t, 0) and its
 *            derivatives
 *   FILE.csv columns t, q_des (6) [, qd_des (6) [, qdd_des (6)]], one optional
 *            header row (no number in it); poses only: q_des, qd_des, qdd_des
 *            the C^2 spline of runtime_py.scenarios.quintic_resample and its
 *            derivatives (flat between equal rows, no overshoot); given
 *            columns resampled linearly (numpy.interp), a missing qdd_des the
 *            derivative of qd_des's spline; starts at rest at its first pose. Every row's pose and every resampled pose must
 *            keep the legs within their limits.
 *
 * Both paper scenarios start at rest at the home pose (0, 0, 0.32, 0, 0, 0).
 * The CSV data is read into heap memory by scenario_load, before the loop;
 * scenario_sample allocates nothing.
 */
#ifndef STEWART_BOARD_SCENARIO_H
#define STEWART_BOARD_SCENARIO_H

#include <stddef.h>

enum { SCENARIO_OK = 0, SCENARIO_ERR_INPUT = -1, SCENARIO_ERR_MEMORY = -2,
       SCENARIO_ERR_RANGE = -3 };

typedef enum scenario_kind { SCENARIO_STEP, SCENARIO_DANCING, SCENARIO_CSV } scenario_kind;

typedef struct scenario {
    scenario_kind kind;
    char name[96];        /* "step", "dancing", or the CSV file's stem */
    double dt;            /* s */
    long n;               /* samples, k = 0 .. n-1 */
    double xi0[12];       /* start state: at rest at the first pose (paper: home) */
    /* CSV only: the file's rows, and on its time grid the file's derivatives or
     * the knot slopes of the C^2 spline (runtime_py.scenarios.quintic_resample) */
    long rows;
    double *t_file, *q_file, *qd_file, *qdd_file;   /* rows, rows x 6 (row-major) */
    int spline;           /* 0: all columns linear; 1: q_des the spline of q_file, its
                           * knot slopes in qd_file, curvatures in qdd_file; 2: qdd_des
                           * qd_file's spline's slope, its knot slopes in qdd_file */
    int borrowed;         /* the rows are the caller's (scenario_from_rows): not freed */
} scenario;

/* "step", "dancing" or a CSV file; err gets one line on failure. */
int scenario_load(scenario *sc, const char *name_or_path, double dt, char *err, size_t size);

/* A CSV-kind scenario on the caller's buffers (no allocation): t (rows) and q
 * (rows x 6) are the trajectory's poses, qd and qdd (rows x 6) receive the knot
 * slopes and curvatures of their C^2 spline (q_des, qd_des, qdd_des are the
 * spline and its derivatives, as runtime_py.scenarios.from_csv). Checks: 2 <= rows, every value finite, t strictly
 * increasing; the poses' workspace is the caller's (the board checks each row
 * as it arrives and each sample as it plays). */
int scenario_from_rows(scenario *sc, const char *name, double dt, long rows, double *t, double *q,
                       double *qd, double *qdd, char *err, size_t size);

/* Keep the first `duration` s (round(duration / dt) + 1 samples, at most all). */
int scenario_truncate(scenario *sc, double duration, char *err, size_t size);

/* Sample k (0 <= k < n): its time and q_des, qd_des, qdd_des. */
int scenario_sample(const scenario *sc, long k, double *t, double q[6], double qd[6],
                    double qdd[6]);

void scenario_free(scenario *sc);

#endif /* STEWART_BOARD_SCENARIO_H */
