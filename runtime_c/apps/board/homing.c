/* HOMING's law: see homing.h. */
#define _POSIX_C_SOURCE 200809L
#include "homing.h"

#include <math.h>
#include <stddef.h>

#include "stewart_model.h"
#include <stewart/stewart_params.h>

int homing_init(homing *h, const double q_start[6], double rate_hz)
{
    if (!h || !q_start || !(rate_hz > 0)) return HOMING_ERR_ARGUMENT;
    if (stewart_model_leg_lengths(q_start, h->target)) return HOMING_ERR_MODEL;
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
    double v[6], zero[6] = {0, 0, 0, 0, 0, 0};
    for (int i = 0; i < 6; ++i) {
        double vi = ok[i] && isfinite(y[i]) ? h->gain * (h->target[i] - y[i]) : 0.0;
        v[i] = vi > h->speed ? h->speed : vi < -h->speed ? -h->speed : vi;
    }
    if (stewart_model_duty_for_force(STEWART_HOME_HOLDING_FORCES, v, zero, duty)) return HOMING_ERR_MODEL;
    for (int i = 0; i < 6; ++i)
        if (!ok[i] || !isfinite(duty[i])) duty[i] = 0.0;
    return homing_settled(h, y, done);
}
