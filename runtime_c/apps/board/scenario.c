/* The references: see scenario.h. Every formula follows runtime_py/scenarios.py
 * operation for operation (numpy's round is C's nearbyint: half to even). */
#define _POSIX_C_SOURCE 200809L
#include "scenario.h"

#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "stewart_model.h"
#include <stewart/stewart_params.h>

__attribute__((format(printf, 3, 4)))
static int fail(char *err, size_t size, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(err, size, fmt, ap);
    va_end(ap);
    return SCENARIO_ERR_INPUT;
}

static const double PAPER_XI0[12] = {0, 0, 0.32, 0, 0, 0, 0, 0, 0, 0, 0, 0};

/* Leg lengths of pose q; 0 if inside [min, max] (inclusive), else 1 with the leg. */
static int outside_workspace(const double q[6], int *leg, double *length)
{
    double s[6];
    if (stewart_model_leg_lengths(q, s)) { *leg = 0; *length = NAN; return 1; }
    for (int i = 0; i < 6; ++i)
        if (!(s[i] >= STEWART_MIN_LEG_LENGTH && s[i] <= STEWART_MAX_LEG_LENGTH)) {
            *leg = i; *length = s[i]; return 1;
        }
    return 0;
}

/* A cell as Python's float() reads it (surrounding blanks allowed). */
static int parse_cell(const char *a, const char *b, double *v)
{
    char buf[128];
    while (a < b && (*a == ' ' || *a == '\t' || *a == '\r')) ++a;
    while (b > a && (b[-1] == ' ' || b[-1] == '\t' || b[-1] == '\r')) --b;
    if (a == b || (size_t)(b - a) >= sizeof buf) return 0;
    memcpy(buf, a, (size_t)(b - a));
    buf[b - a] = '\0';
    if (strchr(buf, 'x') || strchr(buf, 'X')) return 0;     /* no hex floats */
    char *end;
    errno = 0;
    *v = strtod(buf, &end);
    return *end == '\0';
}

/* runtime_py.scenarios.knot_data: the shape-preserving slopes m and (if c is
 * not NULL) curvatures c (rows x 6) of f (rows x 6) at the knots t. First and
 * last knot: curvature 0, slope 0 with rest, else the adjacent secant. Interior
 * knots: slope 0 where the secants on either side change sign or one is 0, else their weighted harmonic mean cut to SLOPE_LIMIT times the
 * smaller; curvature the second difference cut to CURVATURE_LIMIT |m| / the
 * longer adjacent piece, at an extremum to EXTREMUM_CURVATURE_LIMIT times the
 * smaller |secant| / piece (0 next to a flat stretch). */
#define SLOPE_LIMIT 1.5
#define CURVATURE_LIMIT 5.0
#define EXTREMUM_CURVATURE_LIMIT 16.0
static double signed_min(double x, double bound)
{
    const double mag = fmin(fabs(x), bound);
    return x > 0 ? mag : (x < 0 ? -mag : 0.0);
}

static void knot_data(const double *t, const double *f, long rows, double *m, double *c, int rest)
{
    for (int j = 0; j < 6; ++j) {
        m[j] = rest ? 0.0 : (f[6 + j] - f[j]) / (t[1] - t[0]);
        m[(rows - 1) * 6 + j] = rest ? 0.0 : (f[(rows - 1) * 6 + j] - f[(rows - 2) * 6 + j])
                                              / (t[rows - 1] - t[rows - 2]);
        if (c) c[j] = c[(rows - 1) * 6 + j] = 0.0;
        for (long i = 1; i + 1 < rows; ++i) {
            const double h0 = t[i] - t[i - 1], h1 = t[i + 1] - t[i];
            const double d0 = (f[i * 6 + j] - f[(i - 1) * 6 + j]) / h0;
            const double d1 = (f[(i + 1) * 6 + j] - f[i * 6 + j]) / h1;
            double slope = 0.0;
            if (d0 * d1 > 0) {
                const double w0 = 2 * h1 + h0, w1 = h1 + 2 * h0;
                const double mean = (w0 + w1) / (w0 / d0 + w1 / d1);
                slope = signed_min(mean, SLOPE_LIMIT * fmin(fabs(d0), fabs(d1)));
            }
            m[i * 6 + j] = slope;
            const double bound = d0 * d1 > 0 ? CURVATURE_LIMIT * fabs(slope) / fmax(h0, h1)
                : EXTREMUM_CURVATURE_LIMIT * fmin(fabs(d0) / h0, fabs(d1) / h1);
            if (c) c[i * 6 + j] = signed_min(2.0 * (d1 - d0) / (h0 + h1), bound);
        }
    }
}

/* The piece of the file's grid holding x: lo with t[lo] <= x < t[lo + 1]
 * (numpy.searchsorted(t, x, "right") - 1, clipped to 0 .. rows - 2). */
static long piece_of(const scenario *sc, double x)
{
    const double *t = sc->t_file;
    long lo = 0, hi = sc->rows - 1;
    if (x >= t[hi]) return hi - 1;
    if (x < t[0]) return 0;
    while (hi - lo > 1) {
        const long mid = lo + (hi - lo) / 2;
        if (t[mid] <= x) lo = mid; else hi = mid;
    }
    return lo;
}

/* runtime_py.scenarios.quintic_resample at x for the six columns of f with
 * knot slopes m and curvatures c (NULL: 0): the value, slope and curvature of
 * the C^2 spline (quintic Hermite pieces), operation for operation. */
static void quintic(const scenario *sc, const double *f, const double *m, const double *c,
                    double x, double value[6], double slope[6], double curvature[6])
{
    const double *t = sc->t_file;
    const long i = piece_of(sc, x);
    const double h = t[i + 1] - t[i];
    const double s = (x - t[i]) / h;
    const double s2 = s * s, s3 = s2 * s;
    const double b[5] = {s3 * (10.0 + s * (-15.0 + 6.0 * s)), s + s3 * (-6.0 + s * (8.0 - 3.0 * s)),
                         s3 * (-4.0 + s * (7.0 - 3.0 * s)),
                         s2 * (0.5 + s * (-1.5 + s * (1.5 - 0.5 * s))),
                         s3 * (0.5 + s * (-1.0 + 0.5 * s))};
    const double db[5] = {30.0 * s2 * (1.0 - s) * (1.0 - s),
                          1.0 + s2 * (-18.0 + s * (32.0 - 15.0 * s)),
                          s2 * (-12.0 + s * (28.0 - 15.0 * s)),
                          s * (1.0 + s * (-4.5 + s * (6.0 - 2.5 * s))),
                          s2 * (1.5 + s * (-4.0 + 2.5 * s))};
    const double ddb[5] = {s * (60.0 + s * (-180.0 + 120.0 * s)),
                           s * (-36.0 + s * (96.0 - 60.0 * s)),
                           s * (-24.0 + s * (84.0 - 60.0 * s)),
                           1.0 + s * (-9.0 + s * (18.0 - 10.0 * s)),
                           s * (3.0 + s * (-12.0 + 10.0 * s))};
    for (int j = 0; j < 6; ++j) {
        const double w[5] = {f[(i + 1) * 6 + j] - f[i * 6 + j], m[i * 6 + j] * h,
                             m[(i + 1) * 6 + j] * h, c ? c[i * 6 + j] * (h * h) : 0.0,
                             c ? c[(i + 1) * 6 + j] * (h * h) : 0.0};
#define COMBINE(B) (w[0] * B[0] + (w[1] * B[1] + w[2] * B[2]) + (w[3] * B[3] + w[4] * B[4]))
        value[j] = f[i * 6 + j] + COMBINE(b);
        slope[j] = COMBINE(db) / h;
        curvature[j] = COMBINE(ddb) / (h * h);
#undef COMBINE
    }
}

/* numpy.interp(x, t, f[:, j]) for the six columns. */
static void interp(const scenario *sc, const double *f, double x, double out[6])
{
    const double *t = sc->t_file;
    const long m = sc->rows;
    long lo = 0, hi = m - 1;
    if (x >= t[m - 1]) { for (int j = 0; j < 6; ++j) out[j] = f[(m - 1) * 6 + j]; return; }
    if (x < t[0]) { for (int j = 0; j < 6; ++j) out[j] = f[j]; return; }
    while (hi - lo > 1) {                 /* t[lo] <= x < t[hi] */
        const long mid = lo + (hi - lo) / 2;
        if (t[mid] <= x) lo = mid; else hi = mid;
    }
    for (int j = 0; j < 6; ++j) {
        const double y0 = f[lo * 6 + j], y1 = f[(lo + 1) * 6 + j];
        if (t[lo] == x) { out[j] = y0; continue; }
        const double slope = (y1 - y0) / (t[lo + 1] - t[lo]);
        out[j] = slope * (x - t[lo]) + y0;
    }
}

static void stem(const char *path, char *out, size_t size)
{
    const char *base = strrchr(path, '/');
    base = base ? base + 1 : path;
    snprintf(out, size, "%s", base);
    char *dot = strrchr(out, '.');
    if (dot && dot != out) *dot = '\0';
}

/* One CSV line's cells, up to 19 numbers into v: 1 if the line is blank;
 * else the cells, how many are numbers, and the first that is not (NULL:
 * none). The line loses its newline. */
static int split_row(char *line, double v[19], int *cells, int *numeric, const char **bad)
{
    int blank = 1;
    const char *a = line;
    *cells = *numeric = 0;
    *bad = NULL;
    size_t len = strcspn(line, "\n");
    line[len] = '\0';
    for (const char *c = line; *c; ++c) if (*c != ' ' && *c != '\t' && *c != '\r' && *c != ',') blank = 0;
    if (blank) return 1;
    for (;;) {
        const char *b = strchr(a, ',');
        if (!b) b = a + strlen(a);
        double x = 0.0;
        if (parse_cell(a, b, &x)) { if (*cells < 19) v[*cells] = x; ++*numeric; }
        else if (!*bad) *bad = a;
        ++*cells;
        if (!*b) break;
        a = b + 1;
    }
    return 0;
}

/* A data row (line lineno; rows before it, the last at time *t_last): its
 * column count (the first row's, into *ncols: 7, 13 or 19), finite values, a
 * pose inside the workspace, a time after the last. SCENARIO_OK or fail's. */
static int check_row(const char *name, long lineno, const double *v, int cells, int *ncols,
                     long rows, const double *t_last, char *err, size_t size)
{
    if (rows == 0) {
        *ncols = cells;
        if (*ncols != 7 && *ncols != 13 && *ncols != 19)
            return fail(err, size, "%s: row %ld: %d columns; expected 7 (t, q_des), 13 (+ qd_des) or "
                        "19 (+ qdd_des)", name, lineno, *ncols);
    } else if (cells != *ncols) {
        return fail(err, size, "%s: row %ld: %d columns, the first data row has %d", name, lineno, cells, *ncols);
    }
    for (int i = 0; i < cells; ++i)
        if (!isfinite(v[i])) return fail(err, size, "%s: row %ld: non-finite value in column %d", name, lineno, i + 1);
    int leg; double s;
    if (outside_workspace(v + 1, &leg, &s))
        return fail(err, size, "%s: row %ld: the pose is outside the workspace: leg %d would be %.4f m long, "
                    "outside its limits [%g, %g] m", name, lineno, leg + 1, s,
                    STEWART_MIN_LEG_LENGTH, STEWART_MAX_LEG_LENGTH);
    if (rows > 0 && !(v[0] > *t_last))
        return fail(err, size, "%s: row %ld: time %.17g does not increase (previous %.17g); times must "
                    "increase strictly", name, lineno, v[0], *t_last);
    return SCENARIO_OK;
}

/* The rows read (data: rows x 19, ncols of them used) into the scenario:
 * times, poses (and rates, accelerations), the splines' knot data, the
 * sample count and the start. SCENARIO_OK or SCENARIO_ERR_MEMORY. */
static int store_rows(scenario *sc, const double *data, long rows, int ncols)
{
    sc->rows = rows;
    sc->t_file = malloc((size_t)rows * sizeof(double));
    sc->q_file = malloc((size_t)rows * 18 * sizeof(double));
    if (!sc->t_file || !sc->q_file) return SCENARIO_ERR_MEMORY;
    sc->qd_file = sc->q_file + rows * 6;
    sc->qdd_file = sc->q_file + rows * 12;
    for (long i = 0; i < rows; ++i) {
        sc->t_file[i] = data[i * 19];
        memcpy(sc->q_file + i * 6, data + i * 19 + 1, 6 * sizeof(double));
        if (ncols >= 13) memcpy(sc->qd_file + i * 6, data + i * 19 + 7, 6 * sizeof(double));
        if (ncols == 19) memcpy(sc->qdd_file + i * 6, data + i * 19 + 13, 6 * sizeof(double));
    }
    /* poses only: qd_file, qdd_file hold q's knot slopes and curvatures;
     * with qd: qdd_file holds qd's knot slopes */
    sc->spline = ncols == 7 ? 1 : (ncols == 13 ? 2 : 0);
    if (ncols == 7) knot_data(sc->t_file, sc->q_file, rows, sc->qd_file, sc->qdd_file, 1);
    if (ncols == 13) knot_data(sc->t_file, sc->qd_file, rows, sc->qdd_file, NULL, 0);
    const double span = sc->t_file[rows - 1] - sc->t_file[0];
    sc->n = (long)floor(span / sc->dt + 1e-9) + 1;
    for (int j = 0; j < 6; ++j) { sc->xi0[j] = sc->q_file[j]; sc->xi0[6 + j] = 0.0; }
    return SCENARIO_OK;
}

static int load_csv(scenario *sc, const char *path, char *err, size_t size)
{
    const char *name = sc->name;
    FILE *fh = fopen(path, "r");
    if (!fh) return fail(err, size, "%s: cannot be read as a UTF-8 CSV file (%s)", path, strerror(errno));
    long cap = 1024, rows = 0, lineno = 0;
    int ncols = 0, header_seen = 0, st = SCENARIO_OK;
    double *data = malloc((size_t)cap * 19 * sizeof(double));
    char line[4096];
    if (!data) { fclose(fh); return SCENARIO_ERR_MEMORY; }
    while (st == SCENARIO_OK && fgets(line, sizeof line, fh)) {
        ++lineno;
        double v[19];
        int cells, numeric;
        const char *bad;
        if (split_row(line, v, &cells, &numeric, &bad)) continue;
        if (bad) {
            if (rows == 0 && !header_seen && numeric == 0) { header_seen = 1; continue; }
            const char *e = strchr(bad, ',');
            int n = e ? (int)(e - bad) : (int)strlen(bad);
            st = fail(err, size, "%s: row %ld: not a number: '%.*s'%s", name, lineno, n, bad,
                     rows == 0 ? " (a header row has no numbers)" : "");
            break;
        }
        st = check_row(name, lineno, v, cells, &ncols, rows, rows > 0 ? &data[(rows - 1) * 19] : NULL,
                       err, size);
        if (st) break;
        if (rows == cap) {
            double *grown = realloc(data, (size_t)(cap *= 2) * 19 * sizeof(double));
            if (!grown) { st = SCENARIO_ERR_MEMORY; break; }
            data = grown;
        }
        memcpy(data + rows * 19, v, (size_t)ncols * sizeof(double));
        ++rows;
    }
    fclose(fh);
    if (st == SCENARIO_OK && rows < 2)
        st = fail(err, size, "%s: needs at least two data rows, found %ld", name, rows);
    if (st == SCENARIO_OK) st = store_rows(sc, data, rows, ncols);
    free(data);
    if (st) scenario_free(sc);
    return st;
}

int scenario_load(scenario *sc, const char *what, double dt, char *err, size_t size)
{
    if (!sc || !what || !(dt > 0)) return SCENARIO_ERR_INPUT;
    memset(sc, 0, sizeof *sc);
    sc->dt = dt;
    if (!strcmp(what, "step") || !strcmp(what, "dancing")) {
        sc->kind = what[0] == 's' ? SCENARIO_STEP : SCENARIO_DANCING;
        snprintf(sc->name, sizeof sc->name, "%s", what);
        sc->n = (long)nearbyint((sc->kind == SCENARIO_STEP ? 60.0 : 20.0) / dt) + 1;
        memcpy(sc->xi0, PAPER_XI0, sizeof sc->xi0);
    } else {
        struct stat sb;
        if (stat(what, &sb) != 0)
            return fail(err, size, "%s: neither a scenario (step, dancing) nor an existing CSV file", what);
        if (S_ISDIR(sb.st_mode)) return fail(err, size, "%s: is a folder, not a CSV trajectory", what);
        sc->kind = SCENARIO_CSV;
        stem(what, sc->name, sizeof sc->name);
        int st = load_csv(sc, what, err, size);
        if (st) return st;
    }
    for (long k = 0; k < sc->n; ++k) {      /* every sample inside the workspace */
        double t, q[6], qd[6], qdd[6], s;
        int leg;
        scenario_sample(sc, k, &t, q, qd, qdd);
        if (outside_workspace(q, &leg, &s)) {
            fail(err, size, "%s: at t = %.2f s the reference pose is outside the workspace: leg %d would be "
                "%.4f m long, outside its limits [%g, %g] m", sc->name, t, leg + 1, s,
                STEWART_MIN_LEG_LENGTH, STEWART_MAX_LEG_LENGTH);
            scenario_free(sc);
            return SCENARIO_ERR_INPUT;
        }
    }
    return SCENARIO_OK;
}

int scenario_truncate(scenario *sc, double duration, char *err, size_t size)
{
    if (!sc) return SCENARIO_ERR_INPUT;
    if (!(duration > 0) || !isfinite(duration))
        return fail(err, size, "--duration must be > 0 s, not %g", duration);
    const double keep = nearbyint(duration / sc->dt) + 1.0;
    if (keep < (double)sc->n) sc->n = (long)keep;
    return SCENARIO_OK;
}

int scenario_sample(const scenario *sc, long k, double *t, double q[6], double qd[6],
                    double qdd[6])
{
    if (!sc || k < 0 || k >= sc->n) return SCENARIO_ERR_RANGE;
    const double dt = sc->dt;
    for (int j = 0; j < 6; ++j) q[j] = qd[j] = qdd[j] = 0.0;
    if (sc->kind == SCENARIO_CSV) {
        const double t0 = sc->t_file[0], x = t0 + (double)k * dt;
        *t = x - t0;
        double unused[6];
        if (sc->spline == 1) {
            quintic(sc, sc->q_file, sc->qd_file, sc->qdd_file, x, q, qd, qdd);
        } else if (sc->spline == 2) {
            interp(sc, sc->q_file, x, q);
            interp(sc, sc->qd_file, x, qd);
            quintic(sc, sc->qd_file, sc->qdd_file, NULL, x, unused, qdd, unused);
        } else {
            interp(sc, sc->q_file, x, q);
            interp(sc, sc->qd_file, x, qd);
            interp(sc, sc->qdd_file, x, qdd);
        }
        return SCENARIO_OK;
    }
    *t = (double)k * dt;
    q[2] = 0.4;
    if (sc->kind == SCENARIO_DANCING) {
        const double s = sin(*t), c = cos(*t);
        q[3] = 0.1 * s;   q[4] = 0.1 * c;
        qd[3] = 0.1 * c;  qd[4] = -0.1 * s;
        qdd[3] = -0.1 * s; qdd[4] = -0.1 * c;
        return SCENARIO_OK;
    }
    /* step: x, y (0.075 m), phi, theta, psi (0.15 rad) for 10 s each from t = 10 s;
     * psi holds at t = 60 s as well (eq. 26) */
    static const int axes[5] = {0, 1, 3, 4, 5};
    static const double lo[5] = {10, 20, 30, 40, 50}, value[5] = {0.075, 0.075, 0.15, 0.15, 0.15};
    for (int i = 0; i < 5; ++i) {
        const double a = nearbyint(lo[i] / dt), b = nearbyint((lo[i] + 10) / dt);
        int on = (double)k >= a && (double)k < b;
        if (lo[i] == 50 && (double)k == nearbyint(60 / dt)) on = 1;
        if (on) q[axes[i]] = value[i];
    }
    return SCENARIO_OK;
}

int scenario_from_rows(scenario *sc, const char *name, double dt, long rows, double *t, double *q,
                       double *qd, double *qdd, char *err, size_t size)
{
    if (!sc || !name || !t || !q || !qd || !qdd || !(dt > 0)) return SCENARIO_ERR_INPUT;
    memset(sc, 0, sizeof *sc);
    if (rows < 2) return fail(err, size, "%s: needs at least two rows, has %ld", name, rows);
    for (long i = 0; i < rows; ++i) {
        int finite = isfinite(t[i]);
        for (int j = 0; j < 6; ++j) finite = finite && isfinite(q[i * 6 + j]);
        if (!finite) return fail(err, size, "%s: row %ld is not finite", name, i + 1);
        if (i > 0 && !(t[i] > t[i - 1]))
            return fail(err, size, "%s: row %ld: t = %g s after %g s: the times must increase strictly",
                        name, i + 1, t[i], t[i - 1]);
    }
    sc->kind = SCENARIO_CSV;
    snprintf(sc->name, sizeof sc->name, "%s", name);
    sc->dt = dt;
    sc->rows = rows;
    sc->t_file = t;
    sc->q_file = q;
    sc->qd_file = qd;
    sc->qdd_file = qdd;
    sc->borrowed = 1;
    sc->spline = 1;
    knot_data(t, q, rows, qd, qdd, 1);
    sc->n = (long)floor((t[rows - 1] - t[0]) / dt + 1e-9) + 1;
    for (int j = 0; j < 6; ++j) { sc->xi0[j] = q[j]; sc->xi0[6 + j] = 0.0; }
    return SCENARIO_OK;
}

void scenario_free(scenario *sc)
{
    if (!sc) return;
    if (!sc->borrowed) {
        free(sc->t_file);
        free(sc->q_file);
    }
    sc->t_file = sc->q_file = sc->qd_file = sc->qdd_file = NULL;
    sc->rows = 0;
}
