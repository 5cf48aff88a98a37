/* Faults on demand: see inject.h. */
#define _POSIX_C_SOURCE 200809L
#include "inject.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <stewart/stewart_controller.h>

static const struct { const char *name; int arg; double def, lo, hi; } KINDS[INJECT_N_KINDS] = {
    [INJECT_NAN_CHANNEL] = {"nan-channel", 1, 1, 1, 12},
    [INJECT_CHANNEL_ERROR] = {"channel-error", 0, 0, 0, 0},
    [INJECT_ESTOP] = {"estop", 0, 0, 0, 0},
    [INJECT_LEG_LIMIT] = {"leg-limit", 1, 1, 1, 6},
    [INJECT_WRITE_ERROR] = {"write-error", 0, 0, 0, 0},
    [INJECT_SATURATE] = {"saturate", 0, 0, 0, 0},
    [INJECT_NAN_OUTPUT] = {"nan-output", 0, 0, 0, 0},
    [INJECT_STATUS] = {"status", 2, 0, 0, STEWART_N_STATUS - 1},   /* 2: ARG required; a code */
    [INJECT_STALL] = {"stall", 2, 0, 0, 10000},
    [INJECT_SIGTERM] = {"sigterm", 0, 0, 0, 0},
    [INJECT_LINK_LOST] = {"link-lost", 0, 0, 0, 0},
    [INJECT_STUCK_CHANNEL] = {"stuck-channel", 1, 1, 1, 12},
    [INJECT_DELAY] = {"delay", 1, 1, 1, INJECT_DELAY_MAX},
    [INJECT_DELAY_LEGS] = {"delay-legs", 1, 1, 1, INJECT_DELAY_MAX},
    [INJECT_DELAY_IMU] = {"delay-imu", 1, 1, 1, INJECT_DELAY_MAX},
    [INJECT_DRIFT_CHANNEL] = {"drift-channel", 1, 1, 1, 12},
};

const char *inject_name(inject_kind kind)
{
    return (unsigned)kind < INJECT_N_KINDS ? KINDS[kind].name : "?";
}

int inject_parse(injections *inj, const char *spec, char *err, size_t size)
{
    const char *at = strchr(spec, '@');
    if (!at) {
        snprintf(err, size, "--inject %s: expected NAME@T[:ARG]", spec);
        return -1;
    }
    int kind = -1;
    for (int k = 0; k < INJECT_N_KINDS; ++k)
        if (strlen(KINDS[k].name) == (size_t)(at - spec) && !strncmp(spec, KINDS[k].name, (size_t)(at - spec)))
            kind = k;
    if (kind < 0) {
        char names[384] = "";
        for (int k = 0; k < INJECT_N_KINDS; ++k) {
            strncat(names, KINDS[k].name, sizeof names - strlen(names) - 1);
            if (k + 1 < INJECT_N_KINDS) strncat(names, ", ", sizeof names - strlen(names) - 1);
        }
        snprintf(err, size, "--inject %s: unknown fault '%.*s' (known: %s)", spec,
                 (int)(at - spec), spec, names);
        return -1;
    }
    char *end;
    const double t = strtod(at + 1, &end);
    if (end == at + 1 || !isfinite(t) || t < 0 || (*end && *end != ':')) {
        snprintf(err, size, "--inject %s: T must be a time >= 0 in s", spec);
        return -1;
    }
    double arg = KINDS[kind].def;
    if (*end == ':') {
        if (!KINDS[kind].arg) {
            snprintf(err, size, "--inject %s: %s takes no argument", spec, KINDS[kind].name);
            return -1;
        }
        const char *a = end + 1;
        arg = strtod(a, &end);
        if (end == a || *end || !(arg >= KINDS[kind].lo && arg <= KINDS[kind].hi)
            || (kind != INJECT_STALL && arg != floor(arg))) {
            snprintf(err, size, "--inject %s: the argument of %s must be %s in [%g, %g]", spec,
                     KINDS[kind].name, kind == INJECT_STALL ? "a number" : "an integer",
                     KINDS[kind].lo, KINDS[kind].hi);
            return -1;
        }
    } else if (KINDS[kind].arg == 2) {
        snprintf(err, size, "--inject %s: %s needs an argument (%s@T:%s)", spec, KINDS[kind].name,
                 KINDS[kind].name, kind == INJECT_STALL ? "MS" : "CODE");
        return -1;
    }
    if (inj->n >= INJECT_MAX) {
        snprintf(err, size, "--inject: at most %d faults", INJECT_MAX);
        return -1;
    }
    inj->item[inj->n++] = (inject_item){(inject_kind)kind, t, arg, 0, 0.0};
    return 0;
}

inject_item *inject_active(injections *inj, inject_kind kind, long k, double step)
{
    if (!inj) return NULL;
    for (int i = 0; i < inj->n; ++i)
        if (inj->item[i].kind == kind && (double)k >= nearbyint(inj->item[i].t / step))
            return &inj->item[i];
    return NULL;
}
