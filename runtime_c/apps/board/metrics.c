/* The run's figures: see metrics.h. */
#define _POSIX_C_SOURCE 200809L
#include "metrics.h"

#include <math.h>
#include <string.h>

#include <stewart/stewart_params.h>

static const char *const NAMES[12] = {"x", "y", "z", "phi", "theta", "psi",
                                      "xd", "yd", "zd", "phid", "thetad", "psid"};

int metrics_init(metrics *m, double dt, int have_truth, int driven)
{
    if (!m || !(dt > 0)) return METRICS_ERR_ARGUMENT;
    memset(m, 0, sizeof *m);
    m->dt = dt;
    m->have_truth = have_truth;
    m->driven = driven;
    long last = (long)nearbyint(1.0 / dt);
    m->last_n = last < 1 ? 1 : last > METRICS_LAST_MAX ? METRICS_LAST_MAX : last;
    return METRICS_OK;
}

int metrics_add(metrics *m, double t, const double xi[12], const double xi_hat[12],
                const double q_des[6], const double qd_des[6], const double F[6],
                const double duty[6], int32_t status, uint32_t conditions)
{
    if (!m || !xi_hat || !q_des || !qd_des || !F || (m->driven && !duty)) return METRICS_ERR_ARGUMENT;
    if (m->n == 0) m->t_first = t;
    m->t_last = t;
    if (m->have_truth && xi) {
        double et2 = 0.0, el2 = 0.0;
        for (int i = 0; i < 12; ++i) {
            const double tr = xi[i] - (i < 6 ? q_des[i] : qd_des[i - 6]), es = xi_hat[i] - xi[i];
            et2 += tr * tr;
            el2 += es * es;
            m->track_sq[i] += tr * tr;
            m->est_sq[i] += es * es;
        }
        m->e_t = sqrt(et2);
        m->e_l = sqrt(el2);
        m->sum_et2 += m->e_t * m->e_t;
        m->sum_el2 += m->e_l * m->e_l;
        m->last_et2[m->n % m->last_n] = m->e_t * m->e_t;
        m->last_el2[m->n % m->last_n] = m->e_l * m->e_l;
        m->outside_rt += m->e_t > METRICS_R_T;
        m->outside_rl += m->e_l > METRICS_R_L;
    }
    int at_limit = 0;
    for (int i = 0; i < 6; ++i) {
        if ((m->n == 0 && i == 0) || fabs(F[i]) > m->peak_force) {   /* numpy's first argmax */
            m->peak_force = fabs(F[i]);
            m->peak_force_leg = i + 1;
            m->peak_force_t = t;
        }
        if (F[i] <= STEWART_MIN_FORCE + 1e-12 || F[i] >= STEWART_MAX_FORCE - 1e-12) at_limit = 1;
    }
    m->force_saturated += at_limit;
    if (m->driven) {
        int sat = 0;
        for (int i = 0; i < 6; ++i) {
            const double a = fabs(duty[i]);
            if (a > m->peak_duty) m->peak_duty = a;
            const int s = a >= 1.0 - 1e-12;
            sat |= s;
            m->duty_run[i] = s ? m->duty_run[i] + 1 : 0;
            if (m->duty_run[i] > m->duty_longest) m->duty_longest = m->duty_run[i];
        }
        m->duty_saturated += sat;
    }
    if (status >= 0 && status < STEWART_N_STATUS) m->status_counts[status]++;
    else m->status_other++;
    for (int c = 0; c < 32; ++c) m->condition_counts[c] += (conditions >> c) & 1u;
    m->n++;
    return METRICS_OK;
}

static void num(FILE *fh, const char *key, double v)
{
    if (isfinite(v)) fprintf(fh, "  \"%s\": %.17g,\n", key, v);
    else fprintf(fh, "  \"%s\": null,\n", key);
}

static double last_rms(const metrics *m, const double *ring)
{
    const long k = m->n < m->last_n ? m->n : m->last_n;
    double s = 0.0;
    for (long i = 0; i < k; ++i) s += ring[i];
    return k ? sqrt(s / (double)k) : NAN;
}

int metrics_write_json(const metrics *m, FILE *fh)
{
    if (!m || !fh) return METRICS_ERR_ARGUMENT;
    const double n = (double)m->n, dt = m->dt;
    fprintf(fh, "  \"n_samples\": %ld,\n", m->n);
    num(fh, "duration_s", m->n ? m->t_last - m->t_first : 0.0);
    num(fh, "sample_time", dt);
    if (m->have_truth && m->n) {
        num(fh, "e_t_final", m->e_t);
        num(fh, "e_t_rms", sqrt(m->sum_et2 / n));
        num(fh, "e_t_last1s_rms", last_rms(m, m->last_et2));
        num(fh, "e_l_final", m->e_l);
        num(fh, "e_l_rms", sqrt(m->sum_el2 / n));
        num(fh, "e_l_last1s_rms", last_rms(m, m->last_el2));
        for (int w = 0; w < 2; ++w) {
            fprintf(fh, "  \"%s\": {", w ? "estimation_rms" : "tracking_rms");
            for (int i = 0; i < 12; ++i)
                fprintf(fh, "%s\"%s\": %.17g", i ? ", " : "", NAMES[i],
                        sqrt((w ? m->est_sq[i] : m->track_sq[i]) / n));
            fputs("},\n", fh);
        }
        num(fh, "time_outside_r_t_s", (double)m->outside_rt * dt);
        num(fh, "time_outside_r_l_s", (double)m->outside_rl * dt);
    }
    num(fh, "r_t", METRICS_R_T);
    num(fh, "r_l", METRICS_R_L);
    num(fh, "peak_force", m->peak_force);
    fprintf(fh, "  \"peak_force_leg\": %d,\n", m->peak_force_leg);
    num(fh, "peak_force_t", m->peak_force_t);
    num(fh, "saturated_time_s", (double)m->force_saturated * dt);
    if (m->driven) {
        num(fh, "peak_duty", m->peak_duty);
        num(fh, "duty_saturated_s", (double)m->duty_saturated * dt);
        num(fh, "duty_saturated_longest_s", (double)m->duty_longest * dt);
    } else {
        fputs("  \"peak_duty\": null,\n  \"duty_saturated_s\": null,\n"
              "  \"duty_saturated_longest_s\": null,\n", fh);
    }
    fputs("  \"status_counts\": {", fh);
    int first = 1;
    for (int s = 0; s < STEWART_N_STATUS; ++s)
        if (m->status_counts[s]) {
            fprintf(fh, "%s\"%d\": %ld", first ? "" : ", ", s, m->status_counts[s]);
            first = 0;
        }
    if (m->status_other) fprintf(fh, "%s\"other\": %ld", first ? "" : ", ", m->status_other);
    fputs("},\n  \"condition_counts\": {", fh);
    first = 1;
    for (int c = 0; c < 32; ++c)
        if (m->condition_counts[c]) {
            fprintf(fh, "%s\"%d\": %ld", first ? "" : ", ", c, m->condition_counts[c]);
            first = 0;
        }
    fputs("},\n", fh);
    return METRICS_OK;
}
