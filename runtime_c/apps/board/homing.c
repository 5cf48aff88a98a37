/* HOMING's law: see homing.h. */
#define _POSIX_C_SOURCE 200809L
#include "homing.h"

#include <math.h>
#include <stddef.h>

#include "stewart.h"
#include <stewart/stewart_params.h>

int homing_init(homing *h, const double q_start[6], double rate_hz)
{
    if (!h || !q_start || !(rate_hz > 0)) return HOMING_ERR_ARGUMENT;
    double w[stewart_leg_lengths_SZ_W];
    const double *arg[stewart_leg_lengths_SZ_ARG] = {q_start};
    double *res[stewart_leg_lengths_SZ_RES] = {h->target};
    if (stewart_leg_lengths(arg, res, NULL, w, 0)) return HOMING_ERR_MODEL;
    h->speed = HOMING_SPEED;
    h->gain = HOMING_GAIN;
    h->tolerance = HOMING_TOLERANCE;
    h->settle = (int32_t)ceil(HOMING_SETTLE_S * rate_hz);
    h->settled = 0;
    return HOMING_OK;
}

int homing_error(const homing *h, const double y[6], double *max_error)
{
    if (!h || !y || !max_error) return HOMING_ERR_ARGUMENT;
    double e = 0.0;
    for (int i = 0; i < 6; ++i) {
        const double d = fabs(h->target[i] - y[i]);
        e = isfinite(d) ? (d > e ? d : e) : INFINITY;
    }
    *max_error = e;
    return HOMING_OK;
}

int homing_settled(homing *h, const double y[6], int *done)
{
    double e;
    const int st = homing_error(h, y, &e);
    if (st || !done) return st ? st : HOMING_ERR_ARGUMENT;
    h->settled = e <= h->tolerance ? h->settled + 1 : 0;
    *done = h->settled >= h->settle;
    return HOMING_OK;
}

int homing_duty(homing *h, const double y[6], const int ok[6], double duty[6], int *done)
{
    if (!h || !y || !ok || !duty || !done) return HOMING_ERR_ARGUMENT;
    double v[6], zero[6] = {0, 0, 0, 0, 0, 0}, w[stewart_duty_for_force_SZ_W];
    for (int i = 0; i < 6; ++i) {
        double vi = ok[i] && isfinite(y[i]) ? h->gain * (h->target[i] - y[i]) : 0.0;
        v[i] = vi > h->speed ? h->speed : vi < -h->speed ? -h->speed : vi;
    }
    const double *arg[stewart_duty_for_force_SZ_ARG] = {STEWART_HOME_HOLDING_FORCES, v, zero};
    double *res[stewart_duty_for_force_SZ_RES] = {duty};
    if (stewart_duty_for_force(arg, res, NULL, w, 0)) return HOMING_ERR_MODEL;
    for (int i = 0; i < 6; ++i)
        if (!ok[i] || !isfinite(duty[i])) duty[i] = 0.0;
    return homing_settled(h, y, done);
}
