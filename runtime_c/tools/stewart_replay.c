/* stewart_replay: run a recorded or simulated log through the C controller.
 *
 *   stewart_replay [--paper] [--no-feedforward] < timeseries.csv > replay.csv
 *
 * Input: CSV with a header row (the simulation's timeseries.csv format); the
 * columns t, y_0..y_11, q_des_0..q_des_5, qd_des_0..qd_des_5 and
 * qdd_des_0..qdd_des_5 are found by name, others are ignored. Rows must be
 * one sample time apart. Output: t, F_0..F_5, xi_hat_0..xi_hat_11 (%.17g), one
 * row per input row. A step that returns a status other than STEWART_OK is
 * reported on standard error (its forces are the controller's fallback).
 * Exit status: 0 done, 1 bad input (the message names the line), 2 usage.
 */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <stewart/stewart_controller.h>

#define MAX_LINE 65536
#define MAX_FIELDS 1024
#define N_WANTED (1 + 12 + 18)

static char line[MAX_LINE];
static char *fields[MAX_FIELDS];

static int split(char *s, char **out, int max)
{
    int n = 0;
    size_t len = strlen(s);
    while (len > 0 && (s[len - 1] == '\n' || s[len - 1] == '\r')) s[--len] = '\0';
    for (;;) {
        if (n == max) return -1;
        out[n++] = s;
        char *comma = strchr(s, ',');
        if (!comma) break;
        *comma = '\0';
        s = comma + 1;
    }
    return n;
}

static int is_blank(const char *s)
{
    for (; *s; ++s)
        if (*s != ' ' && *s != '\t' && *s != '\r' && *s != '\n') return 0;
    return 1;
}

static void usage(FILE *f)
{
    fprintf(f, "usage: stewart_replay [--paper] [--no-feedforward] < timeseries.csv > out.csv\n"
               "Replays the measurements and references of a time series (columns t, y_*,\n"
               "q_des_*, qd_des_*, qdd_des_*) through the C controller and writes t, F_0..F_5,\n"
               "xi_hat_0..xi_hat_11.\n");
}

int main(int argc, char **argv)
{
    int mode = STEWART_MODE_DEFAULT, feedforward = -1;
    for (int i = 1; i < argc; ++i) {
        if (!strcmp(argv[i], "--paper")) mode = STEWART_MODE_PAPER;
        else if (!strcmp(argv[i], "--no-feedforward")) feedforward = 0;
        else if (!strcmp(argv[i], "-h") || !strcmp(argv[i], "--help")) { usage(stdout); return 0; }
        else {
            fprintf(stderr, "stewart_replay: unknown argument '%s'\n", argv[i]);
            usage(stderr);
            return 2;
        }
    }

    static stewart_controller ctrl;
    int st = stewart_controller_init(&ctrl, (int32_t)sizeof ctrl, mode);
    if (st == STEWART_OK && feedforward >= 0) st = stewart_controller_set_feedforward(&ctrl, feedforward);
    if (st != STEWART_OK) {
        fprintf(stderr, "stewart_replay: %s\n", stewart_status_message(st));
        return 1;
    }

    /* header: find the wanted columns by name */
    char names[N_WANTED][24];
    int col[N_WANTED];
    int w = 0;
    snprintf(names[w++], sizeof names[0], "t");
    for (int i = 0; i < 12; ++i) snprintf(names[w++], sizeof names[0], "y_%d", i);
    for (int i = 0; i < 6; ++i) snprintf(names[w++], sizeof names[0], "q_des_%d", i);
    for (int i = 0; i < 6; ++i) snprintf(names[w++], sizeof names[0], "qd_des_%d", i);
    for (int i = 0; i < 6; ++i) snprintf(names[w++], sizeof names[0], "qdd_des_%d", i);

    if (!fgets(line, sizeof line, stdin)) {
        fprintf(stderr, "stewart_replay: line 1: no header row (empty input)\n");
        return 1;
    }
    if (!strchr(line, '\n') && !feof(stdin)) {
        fprintf(stderr, "stewart_replay: line 1: longer than %d characters\n", MAX_LINE - 1);
        return 1;
    }
    const int n_cols = split(line, fields, MAX_FIELDS);
    if (n_cols < 0) {
        fprintf(stderr, "stewart_replay: line 1: more than %d columns\n", MAX_FIELDS);
        return 1;
    }
    int missing = 0;
    for (int k = 0; k < N_WANTED; ++k) {
        col[k] = -1;
        for (int c = 0; c < n_cols; ++c)
            if (!strcmp(fields[c], names[k])) { col[k] = c; break; }
        if (col[k] < 0) {
            fprintf(stderr, "%s'%s'", missing ? ", " : "stewart_replay: line 1: missing column ",
                    names[k]);
            missing = 1;
        }
    }
    if (missing) {
        fprintf(stderr, "\n");
        return 1;
    }

    printf("t");
    for (int i = 0; i < 6; ++i) printf(",F_%d", i);
    for (int i = 0; i < 12; ++i) printf(",xi_hat_%d", i);
    printf("\n");

    double v[N_WANTED], forces[6], xi_hat[12], t_prev = 0.0;
    long lineno = 1, rows = 0, not_ok = 0;
    while (fgets(line, sizeof line, stdin)) {
        ++lineno;
        if (!strchr(line, '\n') && !feof(stdin)) {
            fprintf(stderr, "stewart_replay: line %ld: longer than %d characters\n", lineno,
                    MAX_LINE - 1);
            return 1;
        }
        if (is_blank(line)) continue;
        const int n = split(line, fields, MAX_FIELDS);
        if (n != n_cols) {
            fprintf(stderr, "stewart_replay: line %ld: %d fields, the header has %d\n", lineno,
                    n < 0 ? MAX_FIELDS : n, n_cols);
            return 1;
        }
        for (int k = 0; k < N_WANTED; ++k) {
            const char *s = fields[col[k]];
            char *end;
            errno = 0;
            v[k] = strtod(s, &end);
            while (*end == ' ' || *end == '\t') ++end;
            if (end == s || *end != '\0' || errno == ERANGE) {
                fprintf(stderr, "stewart_replay: line %ld: column '%s' is not a number: '%s'\n",
                        lineno, names[k], s);
                return 1;
            }
        }
        if (!isfinite(v[0])) {
            fprintf(stderr, "stewart_replay: line %ld: t is not finite\n", lineno);
            return 1;
        }
        if (rows > 0 && fabs(v[0] - t_prev - STEWART_SAMPLE_TIME) > 1e-9) {
            fprintf(stderr, "stewart_replay: line %ld: t advances by %.9g s; the controller's "
                            "sample time is %.9g s\n", lineno, v[0] - t_prev, STEWART_SAMPLE_TIME);
            return 1;
        }
        t_prev = v[0];
        ++rows;
        st = stewart_controller_step(&ctrl, v + 1, v + 13, v + 19, v + 25, forces);
        if (st != STEWART_OK) {
            ++not_ok;
            fprintf(stderr, "stewart_replay: line %ld (t = %.9g s): status %d: %s\n", lineno, v[0],
                    st, stewart_status_message(st));
        }
        if (stewart_controller_estimate(&ctrl, xi_hat) != STEWART_OK) return 1;
        printf("%.17g", v[0]);
        for (int i = 0; i < 6; ++i) printf(",%.17g", forces[i]);
        for (int i = 0; i < 12; ++i) printf(",%.17g", xi_hat[i]);
        printf("\n");
    }
    if (ferror(stdin)) {
        fprintf(stderr, "stewart_replay: read error after line %ld\n", lineno);
        return 1;
    }
    if (fflush(stdout) != 0) {
        fprintf(stderr, "stewart_replay: write error\n");
        return 1;
    }
    if (not_ok) fprintf(stderr, "stewart_replay: %ld of %ld steps did not return STEWART_OK\n",
                        not_ok, rows);
    return 0;
}
