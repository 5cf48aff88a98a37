/* stewart_replay: run a recorded or simulated log through the C controller.
 *
 *   stewart_replay [--paper] [--no-feedforward] [--drive static|feedforward|governed|servo]
 *                  [--tolerance X] < timeseries.csv > replay.csv
 *
 * Input: CSV with a header row (the simulation's timeseries.csv format),
 * optionally preceded by one provenance comment line
 *   # stewart-codegen provenance: params_sha256=<64 hex> mode=default ...
 * (space-separated key=value, any order, unknown keys ignored). The columns
 * t, y_0..y_11, q_des_0..q_des_5, qd_des_0..qd_des_5 and qdd_des_0..qdd_des_5
 * are found by name, others are ignored. Rows must be one sample time apart.
 * Output: t, F_0..F_5, xi_hat_0..xi_hat_11 (%.17g), one row per input row;
 * in driven mode then duty_0..duty_5. A step that returns a status other than
 * STEWART_OK is reported on standard error (its forces are the controller's
 * fallback, its duties 0).
 *
 * Driven mode (legs driven by duty, stewart_controller_step_duty): a log whose
 * provenance line says actuators=p16 is replayed in the drive stage its
 * drive=static|feedforward|governed|servo names (--drive, if given, must be the
 * same); a log without the line in the stage --drive names. A log with the
 * columns duty_0..duty_5 needs a drive stage.
 *
 * The provenance line is checked first: a log of other parameters, another
 * mode or controller settings the C controller does not have is refused
 * (without the line: a warning). When the log has the columns F_* and
 * xi_hat_*, the replay's forces and estimates are compared with them (max
 * |C - log| over each column relative to the column's max |log|), and in
 * driven mode the duties with duty_* if the log has them; a line
 * "replay: PASS|FAIL max relative difference F .., xi_hat .. (tolerance ..)"
 * (driven: "F .., xi_hat .., duty .. (tolerance ..)") goes to standard error.
 *
 * Exit status: 0 done (and PASS); 1 bad input (the message names the line) or
 * FAIL; 2 usage, or a log this controller cannot replay.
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
#define N_CONTROL (6 + 12)                /* F_0..F_5, xi_hat_0..xi_hat_11 */
#define N_COMPARED (N_CONTROL + 6)        /* and duty_0..duty_5 (driven mode) */
#define PROVENANCE_PREFIX "# stewart-codegen provenance:"
#define DEFAULT_TOLERANCE 1e-9

enum { EXIT_DONE = 0, EXIT_BAD_INPUT = 1, EXIT_REFUSED = 2 };

static char line[MAX_LINE];
static char *fields[MAX_FIELDS];

typedef struct options {
    int mode;                 /* STEWART_MODE_* */
    int feedforward;          /* effective: the mode's default unless --no-feedforward */
    int drive_flag;           /* --drive: stewart_drive_stage, -1 if not given */
    int drive;                /* effective: the log's (provenance) or --drive's */
    double tolerance;
} options;

static const char *const DRIVE_NAMES[] = {"none", "static", "feedforward", "governed", "servo"};

/* The stewart_drive_stage of a name (static, feedforward, governed, servo), or -1. */
static int drive_stage(const char *name)
{
    for (int k = STEWART_DRIVE_STAGE_STATIC; k <= STEWART_DRIVE_STAGE_SERVO; ++k)
        if (!strcmp(name, DRIVE_NAMES[k])) return k;
    return -1;
}

/* The provenance keys this tool checks; a value longer than its buffer is
 * kept truncated (it then differs from every value accepted). */
typedef struct provenance {
    int present;
    char params_sha256[80], mode[16], fl_at_true_state[16], feedforward[16],
        velocity_reference[32], actuators[16], drive[16];
} provenance;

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
    fprintf(f, "usage: stewart_replay [--paper] [--no-feedforward] "
               "[--drive static|feedforward|governed|servo] [--tolerance X] "
               "< timeseries.csv > out.csv\n"
               "Replays the measurements and references of a time series (columns t, y_*,\n"
               "q_des_*, qd_des_*, qdd_des_*) through the C controller and writes t, F_0..F_5,\n"
               "xi_hat_0..xi_hat_11 (driven legs: and duty_0..duty_5); compares them with the\n"
               "log's F_*, xi_hat_* (and duty_*) (relative tolerance X, default %g).\n"
               "The drive stage is the log's (provenance actuators=p16 drive=...), else --drive's.\n",
            DEFAULT_TOLERANCE);
}

/* 0, or the exit status */
static int parse_args(int argc, char **argv, options *opt)
{
    int no_feedforward = 0;
    opt->mode = STEWART_MODE_DEFAULT;
    opt->tolerance = DEFAULT_TOLERANCE;
    opt->drive_flag = -1;
    opt->drive = STEWART_DRIVE_STAGE_NONE;
    for (int i = 1; i < argc; ++i) {
        if (!strcmp(argv[i], "--paper")) opt->mode = STEWART_MODE_PAPER;
        else if (!strcmp(argv[i], "--no-feedforward")) no_feedforward = 1;
        else if (!strcmp(argv[i], "--drive") && i + 1 < argc) {
            opt->drive_flag = drive_stage(argv[++i]);
            if (opt->drive_flag < 0) {
                fprintf(stderr, "stewart_replay: --drive needs static, feedforward, governed or servo, "
                                "not '%s'\n", argv[i]);
                return EXIT_REFUSED;
            }
        }
        else if (!strcmp(argv[i], "--tolerance") && i + 1 < argc) {
            char *end;
            opt->tolerance = strtod(argv[++i], &end);
            if (end == argv[i] || *end != '\0' || !(opt->tolerance >= 0.0) ||
                !isfinite(opt->tolerance)) {
                fprintf(stderr, "stewart_replay: --tolerance needs a finite number >= 0, not '%s'\n",
                        argv[i]);
                return EXIT_REFUSED;
            }
        } else if (!strcmp(argv[i], "-h") || !strcmp(argv[i], "--help")) {
            usage(stdout);
            return -1;
        } else {
            fprintf(stderr, "stewart_replay: unknown argument '%s'\n", argv[i]);
            usage(stderr);
            return EXIT_REFUSED;
        }
    }
    /* feed-forward is on in the default mode and off in the paper's (init) */
    opt->feedforward = (opt->mode == STEWART_MODE_DEFAULT) && !no_feedforward;
    return 0;
}

/* Read the key=value pairs of a provenance line (after its prefix). */
static int parse_provenance(char *s, provenance *p)
{
    struct { const char *key; char *dst; size_t size; } keys[] = {
        {"params_sha256", p->params_sha256, sizeof p->params_sha256},
        {"mode", p->mode, sizeof p->mode},
        {"fl_at_true_state", p->fl_at_true_state, sizeof p->fl_at_true_state},
        {"feedforward", p->feedforward, sizeof p->feedforward},
        {"velocity_reference", p->velocity_reference, sizeof p->velocity_reference},
        {"actuators", p->actuators, sizeof p->actuators},
        {"drive", p->drive, sizeof p->drive},
    };
    memset(p, 0, sizeof *p);
    p->present = 1;
    for (char *tok = strtok(s, " \t\r\n"); tok; tok = strtok(NULL, " \t\r\n")) {
        char *eq = strchr(tok, '=');
        if (!eq || eq == tok) {
            fprintf(stderr, "stewart_replay: line 1: provenance item '%s' is not key=value\n", tok);
            return EXIT_BAD_INPUT;
        }
        *eq = '\0';
        for (size_t k = 0; k < sizeof keys / sizeof keys[0]; ++k)
            if (!strcmp(tok, keys[k].key)) snprintf(keys[k].dst, keys[k].size, "%s", eq + 1);
    }
    return 0;
}

/* The drive stage of the replay into opt->drive: the log's (actuators=p16
 * drive=...), which --drive must match, else --drive's; 0 or the exit status. */
static int choose_drive(const provenance *p, options *opt)
{
    if (!p->present) {
        opt->drive = opt->drive_flag < 0 ? STEWART_DRIVE_STAGE_NONE : opt->drive_flag;
        return 0;
    }
    if (!p->actuators[0] || !strcmp(p->actuators, "ideal")) {
        if (opt->drive_flag >= 0) {
            fprintf(stderr, "stewart_replay: the log was run on ideal legs (no actuators=p16 in "
                            "its provenance line): drop --drive\n");
            return EXIT_REFUSED;
        }
        opt->drive = STEWART_DRIVE_STAGE_NONE;
        return 0;
    }
    const int stage = strcmp(p->actuators, "p16") ? -1 : drive_stage(p->drive);
    if (stage < 0) {
        fprintf(stderr, "stewart_replay: cannot replay: the log's legs (actuators=%s drive=%s) "
                        "are not the C controller's (actuators=p16 with drive=static, "
                        "feedforward, governed or servo)\n", p->actuators, p->drive);
        return EXIT_REFUSED;
    }
    if (opt->drive_flag >= 0 && opt->drive_flag != stage) {
        fprintf(stderr, "stewart_replay: the log was run with drive=%s, the replay asks for "
                        "--drive %s\n", p->drive, DRIVE_NAMES[opt->drive_flag]);
        return EXIT_REFUSED;
    }
    opt->drive = stage;
    return 0;
}

/* Refuse a log this controller cannot reproduce; 0 or the exit status. */
static int check_provenance(const provenance *p, options *opt)
{
    char sha[65];
    if (stewart_controller_params_sha256(sha, (int32_t)sizeof sha) != STEWART_OK)
        return EXIT_BAD_INPUT;
    const char *mode = opt->mode == STEWART_MODE_PAPER ? "paper" : "default";
    if (!p->present) {
        fprintf(stderr, "stewart_replay: warning: the log has no provenance line: cannot check "
                        "that its parameters (this controller's: sha256 %s) and mode (%s) are "
                        "the replay's\n", sha, mode);
        return choose_drive(p, opt);
    }
    if (!p->params_sha256[0] || !p->mode[0])
        fprintf(stderr, "stewart_replay: warning: the provenance line names no %s: not checked\n",
                !p->params_sha256[0] ? "params_sha256" : "mode");
    if (p->params_sha256[0] && strcmp(p->params_sha256, sha) != 0) {
        fprintf(stderr, "stewart_replay: the log was made with parameters sha256 %s, this "
                        "controller was generated from sha256 %s: regenerate and rebuild with "
                        "the log's parameters\n", p->params_sha256, sha);
        return EXIT_REFUSED;
    }
    if (p->mode[0] && strcmp(p->mode, mode) != 0) {
        fprintf(stderr, "stewart_replay: the log was run in mode %s, the replay is in mode %s%s\n",
                p->mode, mode, !strcmp(p->mode, "paper") ? " (add --paper)"
                               : !strcmp(p->mode, "default") ? " (drop --paper)" : "");
        return EXIT_REFUSED;
    }
    /* the C controller: estimate-based linearization, the mode's feed-forward
     * (or --no-feedforward), the reference velocity as given */
    char bad[160] = "";
    size_t n = 0;
    const char *ff = opt->feedforward ? "1" : "0";
    if (p->fl_at_true_state[0] && strcmp(p->fl_at_true_state, "0") != 0)
        n += (size_t)snprintf(bad + n, sizeof bad - n, "%sfl_at_true_state=%s", n ? ", " : "",
                              p->fl_at_true_state);
    if (n < sizeof bad && p->feedforward[0] && strcmp(p->feedforward, ff) != 0)
        n += (size_t)snprintf(bad + n, sizeof bad - n, "%sfeedforward=%s", n ? ", " : "",
                              p->feedforward);
    if (n < sizeof bad && p->velocity_reference[0] && strcmp(p->velocity_reference, "paper") != 0)
        n += (size_t)snprintf(bad + n, sizeof bad - n, "%svelocity_reference=%s", n ? ", " : "",
                              p->velocity_reference);
    if (n) {
        fprintf(stderr, "stewart_replay: cannot replay: the log's controller settings (%s) are "
                        "not the C controller's (fl_at_true_state=0, feedforward=%s, "
                        "velocity_reference=paper)\n", bad, ff);
        return EXIT_REFUSED;
    }
    return choose_drive(p, opt);
}

/* Column of `name` in the header, or -1. */
static int find_column(const char *name, int n_cols)
{
    for (int c = 0; c < n_cols; ++c)
        if (!strcmp(fields[c], name)) return c;
    return -1;
}

/* Parse field `s` of column `name` into *v; 0 or the exit status. */
static int parse_number(const char *s, const char *name, long lineno, double *v)
{
    char *end;
    errno = 0;
    *v = strtod(s, &end);
    while (*end == ' ' || *end == '\t') ++end;
    if (end == s || *end != '\0' || errno == ERANGE) {
        fprintf(stderr, "stewart_replay: line %ld: column '%s' is not a number: '%s'\n", lineno,
                name, s);
        return EXIT_BAD_INPUT;
    }
    return 0;
}

/* "replay: PASS|FAIL ..." on stderr for the first n_cmp compared columns (F,
 * xi_hat, then the duties if n_cmp says so); 0 (PASS) or EXIT_BAD_INPUT (FAIL). */
static int report_comparison(const double *max_diff, const double *max_abs, int n_cmp,
                             double tolerance)
{
    double worst[3] = {0.0, 0.0, 0.0};     /* F, xi_hat, duty */
    for (int c = 0; c < n_cmp; ++c) {
        const double scale = max_abs[c] > 1e-300 ? max_abs[c] : 1e-300;
        const double r = max_diff[c] / scale;
        double *w = &worst[c < 6 ? 0 : (c < N_CONTROL ? 1 : 2)];
        if (!(r <= *w)) *w = r;            /* NaN counts as the worst */
    }
    const int pass = worst[0] <= tolerance && worst[1] <= tolerance && worst[2] <= tolerance;
    if (n_cmp > N_CONTROL)
        fprintf(stderr, "replay: %s max relative difference F %.1e, xi_hat %.1e, duty %.1e "
                        "(tolerance %g)\n", pass ? "PASS" : "FAIL", worst[0], worst[1], worst[2],
                tolerance);
    else
        fprintf(stderr, "replay: %s max relative difference F %.1e, xi_hat %.1e (tolerance %g)\n",
                pass ? "PASS" : "FAIL", worst[0], worst[1], tolerance);
    return pass ? 0 : EXIT_BAD_INPUT;
}

/* A replay: the columns it reads and compares, where it is, what it found. */
typedef struct replay {
    char names[N_WANTED][24], cmp_names[N_COMPARED][24];
    int col[N_WANTED], cmp_col[N_COMPARED];
    int n_cols, n_cmp, compare, n_out, driven;
    long lineno, rows, not_ok;
    double t_prev, max_diff[N_COMPARED], max_abs[N_COMPARED];
} replay;

/* the wanted columns by name: inputs, then the log's outputs to compare */
static void column_names(replay *r)
{
    int w = 0;
    snprintf(r->names[w++], sizeof r->names[0], "t");
    for (int i = 0; i < 12; ++i) snprintf(r->names[w++], sizeof r->names[0], "y_%d", i);
    for (int i = 0; i < 6; ++i) snprintf(r->names[w++], sizeof r->names[0], "q_des_%d", i);
    for (int i = 0; i < 6; ++i) snprintf(r->names[w++], sizeof r->names[0], "qd_des_%d", i);
    for (int i = 0; i < 6; ++i) snprintf(r->names[w++], sizeof r->names[0], "qdd_des_%d", i);
    for (int i = 0; i < 6; ++i) snprintf(r->cmp_names[i], sizeof r->cmp_names[0], "F_%d", i);
    for (int i = 0; i < 12; ++i) snprintf(r->cmp_names[6 + i], sizeof r->cmp_names[0], "xi_hat_%d", i);
    for (int i = 0; i < 6; ++i) snprintf(r->cmp_names[N_CONTROL + i], sizeof r->cmp_names[0], "duty_%d", i);
}

/* The provenance line (if any, checked against the options; the drive stage
 * it implies set), then the header row into `line`. 0, or the exit code. */
static int read_header(replay *r, options *opt, provenance *prov, stewart_controller *ctrl)
{
    int st;
    r->lineno = 1;
    memset(prov, 0, sizeof *prov);
    if (!fgets(line, sizeof line, stdin)) {
        fprintf(stderr, "stewart_replay: line 1: no header row (empty input)\n");
        return EXIT_BAD_INPUT;
    }
    if (line[0] == '#') {
        if (strncmp(line, PROVENANCE_PREFIX, strlen(PROVENANCE_PREFIX)) != 0) {
            fprintf(stderr, "stewart_replay: line 1: a comment line that is not the provenance "
                            "line '" PROVENANCE_PREFIX " key=value ...'\n");
            return EXIT_BAD_INPUT;
        }
        st = parse_provenance(line + strlen(PROVENANCE_PREFIX), prov);
        if (st) return st;
        ++r->lineno;
        if (!fgets(line, sizeof line, stdin)) {
            fprintf(stderr, "stewart_replay: line 2: no header row after the provenance line\n");
            return EXIT_BAD_INPUT;
        }
    }
    st = check_provenance(prov, opt);
    if (st) return st;
    r->driven = opt->drive != STEWART_DRIVE_STAGE_NONE;
    if (r->driven && (st = stewart_controller_set_drive(ctrl, opt->drive)) != STEWART_OK) {
        fprintf(stderr, "stewart_replay: %s\n", stewart_status_message(st));
        return EXIT_BAD_INPUT;
    }
    if (!strchr(line, '\n') && !feof(stdin)) {
        fprintf(stderr, "stewart_replay: line %ld: longer than %d characters\n", r->lineno,
                MAX_LINE - 1);
        return EXIT_BAD_INPUT;
    }
    return 0;
}

/* The header row's columns: every input, and the outputs to compare (all of
 * them or none). 0, or the exit code. */
static int find_columns(replay *r, const provenance *prov)
{
    const long lineno = r->lineno;
    r->n_cols = split(line, fields, MAX_FIELDS);
    if (r->n_cols < 0) {
        fprintf(stderr, "stewart_replay: line %ld: more than %d columns\n", lineno, MAX_FIELDS);
        return EXIT_BAD_INPUT;
    }
    int missing = 0, n_cmp = 0, n_duty = 0;
    for (int k = 0; k < N_WANTED; ++k) {
        r->col[k] = find_column(r->names[k], r->n_cols);
        if (r->col[k] < 0) {
            if (!missing) fprintf(stderr, "stewart_replay: line %ld: missing column ", lineno);
            fprintf(stderr, "%s'%s'", missing ? ", " : "", r->names[k]);
            missing = 1;
        }
    }
    if (missing) {
        fprintf(stderr, "\n");
        return EXIT_BAD_INPUT;
    }
    /* a log from the platform may lack the outputs: then nothing is compared */
    for (int k = 0; k < N_COMPARED; ++k) {
        const int found = (r->cmp_col[k] = find_column(r->cmp_names[k], r->n_cols)) >= 0;
        if (k < N_CONTROL) n_cmp += found; else n_duty += found;
    }
    if (n_cmp != 0 && n_cmp != N_CONTROL) {
        fprintf(stderr, "stewart_replay: line %ld: has only %d of the %d columns F_0..F_5, "
                        "xi_hat_0..xi_hat_11\n", lineno, n_cmp, N_CONTROL);
        return EXIT_BAD_INPUT;
    }
    if (n_duty != 0 && n_duty != 6) {
        fprintf(stderr, "stewart_replay: line %ld: has only %d of the 6 columns duty_0..duty_5\n",
                lineno, n_duty);
        return EXIT_BAD_INPUT;
    }
    if (n_duty && !r->driven) {
        fprintf(stderr, "stewart_replay: the log has the columns duty_0..duty_5 (legs driven by "
                        "duty) but no drive stage: %s\n",
                prov->present ? "its provenance line names no actuators=p16"
                              : "give --drive static|feedforward|governed|servo");
        return EXIT_REFUSED;
    }
    r->compare = n_cmp == N_CONTROL;
    if (r->compare && n_duty) n_cmp = N_COMPARED;      /* and the duties */
    r->n_cmp = n_cmp;
    r->n_out = r->driven ? N_COMPARED : N_CONTROL;
    return 0;
}

/* One data row in `line` (not blank): read, stepped, printed, compared. 0,
 * or the exit code. */
static int replay_row(replay *r, stewart_controller *ctrl)
{
    double v[N_WANTED], logged[N_COMPARED], out[N_COMPARED];
    const long lineno = r->lineno;
    int st;
    const int n = split(line, fields, MAX_FIELDS);
    if (n != r->n_cols) {
        fprintf(stderr, "stewart_replay: line %ld: %d fields, the header has %d\n", lineno,
                n < 0 ? MAX_FIELDS : n, r->n_cols);
        return EXIT_BAD_INPUT;
    }
    for (int k = 0; k < N_WANTED; ++k)
        if ((st = parse_number(fields[r->col[k]], r->names[k], lineno, &v[k]))) return st;
    for (int k = 0; r->compare && k < r->n_cmp; ++k)
        if ((st = parse_number(fields[r->cmp_col[k]], r->cmp_names[k], lineno, &logged[k])))
            return st;
    if (!isfinite(v[0])) {
        fprintf(stderr, "stewart_replay: line %ld: t is not finite\n", lineno);
        return EXIT_BAD_INPUT;
    }
    if (r->rows > 0 && fabs(v[0] - r->t_prev - STEWART_SAMPLE_TIME) > 1e-9) {
        fprintf(stderr, "stewart_replay: line %ld: t advances by %.9g s; the controller's "
                        "sample time is %.9g s\n", lineno, v[0] - r->t_prev, STEWART_SAMPLE_TIME);
        return EXIT_BAD_INPUT;
    }
    r->t_prev = v[0];
    ++r->rows;
    st = r->driven ? stewart_controller_step_duty(ctrl, v + 1, v + 13, v + 19, v + 25, out,
                                                  out + N_CONTROL)
                   : stewart_controller_step(ctrl, v + 1, v + 13, v + 19, v + 25, out);
    if (st != STEWART_OK) {
        ++r->not_ok;
        fprintf(stderr, "stewart_replay: line %ld (t = %.9g s): status %d: %s\n", lineno, v[0],
                st, stewart_status_message(st));
    }
    if (stewart_controller_estimate(ctrl, out + 6) != STEWART_OK) return EXIT_BAD_INPUT;
    printf("%.17g", v[0]);
    for (int i = 0; i < r->n_out; ++i) printf(",%.17g", out[i]);
    printf("\n");
    for (int k = 0; r->compare && k < r->n_cmp; ++k) {
        const double d = fabs(out[k] - logged[k]), a = fabs(logged[k]);
        if (!(d <= r->max_diff[k])) r->max_diff[k] = isnan(d) ? INFINITY : d;
        if (!(a <= r->max_abs[k])) r->max_abs[k] = a;
    }
    return 0;
}

int main(int argc, char **argv)
{
    options opt;
    int st = parse_args(argc, argv, &opt);
    if (st) return st < 0 ? EXIT_DONE : st;

    static stewart_controller ctrl;
    st = stewart_controller_init(&ctrl, (int32_t)sizeof ctrl, opt.mode);
    if (st == STEWART_OK) st = stewart_controller_set_feedforward(&ctrl, opt.feedforward);
    if (st != STEWART_OK) {
        fprintf(stderr, "stewart_replay: %s\n", stewart_status_message(st));
        return EXIT_BAD_INPUT;
    }
    static replay r;
    provenance prov;
    column_names(&r);
    if ((st = read_header(&r, &opt, &prov, &ctrl)) || (st = find_columns(&r, &prov))) return st;

    printf("t");
    for (int i = 0; i < 6; ++i) printf(",F_%d", i);
    for (int i = 0; i < 12; ++i) printf(",xi_hat_%d", i);
    for (int i = 0; r.driven && i < 6; ++i) printf(",duty_%d", i);
    printf("\n");

    while (fgets(line, sizeof line, stdin)) {
        ++r.lineno;
        if (!strchr(line, '\n') && !feof(stdin)) {
            fprintf(stderr, "stewart_replay: line %ld: longer than %d characters\n", r.lineno,
                    MAX_LINE - 1);
            return EXIT_BAD_INPUT;
        }
        if (is_blank(line)) continue;
        if ((st = replay_row(&r, &ctrl))) return st;
    }
    if (ferror(stdin)) {
        fprintf(stderr, "stewart_replay: read error after line %ld\n", r.lineno);
        return EXIT_BAD_INPUT;
    }
    if (fflush(stdout) != 0) {
        fprintf(stderr, "stewart_replay: write error\n");
        return EXIT_BAD_INPUT;
    }
    if (r.not_ok) fprintf(stderr, "stewart_replay: %ld of %ld steps did not return STEWART_OK\n",
                          r.not_ok, r.rows);
    if (!r.compare) {
        fprintf(stderr, "replay: the log has no F_* and xi_hat_* columns: nothing compared\n");
        return EXIT_DONE;
    }
    return report_comparison(r.max_diff, r.max_abs, r.n_cmp, opt.tolerance);
}
