/* The supervisor's state machine and fault checks: see supervisor.h. */
#define _POSIX_C_SOURCE 200809L
#include "supervisor.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

#include <stewart/stewart_controller.h>

/* The [board] section's budgets (generated/stewart_board_config.h, STEWART_BOARD_*) */
#include "stewart_board_config.h"

const sv_transition SV_TABLE[] = SV_TRANSITIONS;
const int SV_TABLE_SIZE = (int)(sizeof SV_TABLE / sizeof SV_TABLE[0]);

static const char *const STATE_NAMES[SV_N_STATES] = SV_STATE_NAMES;
static const char *const EVENT_NAMES[SV_N_EVENTS] = SV_EVENT_NAMES;
static const char *const SOURCE_NAMES[SV_N_SOURCES] = SV_SOURCE_NAMES;

const char *sv_state_name(sv_state s) { return (unsigned)s < SV_N_STATES ? STATE_NAMES[s] : "?"; }
const char *sv_event_name(sv_event e) { return (unsigned)e < SV_N_EVENTS ? EVENT_NAMES[e] : "?"; }
const char *sv_source_name(sv_fault_source s)
{
    return (unsigned)s < SV_N_SOURCES ? SOURCE_NAMES[s] : "?";
}

int sv_default_config(sv_config *cfg, double rate_hz)
{
    if (!cfg || !(rate_hz > 0)) return SV_ERR_ARGUMENT;
    const double r = rate_hz;
    *cfg = (sv_config){
        .leg_min = STEWART_MIN_LEG_LENGTH, .leg_max = STEWART_MAX_LEG_LENGTH, .leg_margin = 0.002,
        .leg_budget = (int32_t)ceil(0.1 * r), .imu_budget = (int32_t)ceil(1.0 * r),
        .sat_budget = (int32_t)ceil(0.5 * r), .fk_budget = 10,
        .reinit_max = 3, .reinit_window = (int32_t)ceil(10.0 * r),
        .gated_budget = (int32_t)ceil(0.5 * r),
        .reinit_budget = (int32_t)ceil(0.5 * r),
        .miss_budget = 5, .miss_window = (int32_t)ceil(1.0 * r)};
#ifdef STEWART_BOARD_DEADLINE_MISS_BUDGET
    cfg->leg_margin = STEWART_BOARD_LEG_MARGIN;
    cfg->sat_budget = (int32_t)ceil(STEWART_BOARD_SATURATION_BUDGET_S * r);
    cfg->reinit_budget = (int32_t)ceil(STEWART_BOARD_REINIT_BUDGET_S * r);
    cfg->miss_budget = STEWART_BOARD_DEADLINE_MISS_BUDGET < SV_MISS_RING
                     ? STEWART_BOARD_DEADLINE_MISS_BUDGET : SV_MISS_RING - 1;
    cfg->miss_window = (int32_t)ceil(STEWART_BOARD_DEADLINE_MISS_WINDOW / STEWART_BOARD_LOOP_RATE * r);
#else
#error "generated/stewart_board_config.h has no [board] budgets: regenerate"
#endif
    return SV_OK;
}

int sv_init(supervisor *sv, const sv_config *cfg)
{
    if (!sv || !cfg || cfg->miss_budget >= SV_MISS_RING || cfg->reinit_max >= 16) return SV_ERR_ARGUMENT;
    memset(sv, 0, sizeof *sv);
    sv->cfg = *cfg;
    sv->state = SV_INIT;
    sv->fault_period = -1;
    return SV_OK;
}

static void log_transition(supervisor *sv, sv_state from, sv_event ev, int64_t period,
                           const char *reason)
{
    const uint32_t n = sv->log_count;
    if (n >= SV_LOG_MAX) { sv->log_lost++; return; }
    sv_log_entry *e = &sv->log[n];
    e->period = period;
    e->from = from;
    e->to = sv->state;
    e->event = ev;
    e->source = ev == SV_EV_FAULT ? sv->fault : SV_SRC_NONE;
    snprintf(e->reason, sizeof e->reason, "%s", reason ? reason : "");
    __atomic_store_n(&sv->log_count, n + 1, __ATOMIC_RELEASE);
}

static void reset_checks(supervisor *sv)
{
    memset(sv->bad_run, 0, sizeof sv->bad_run);
    sv->sat_run = sv->fk_run = sv->gated_run = sv->reinit_run = 0;
    sv->have_counters = 0;
}

int sv_apply(supervisor *sv, sv_event ev, int64_t period, const char *reason)
{
    if (!sv || (unsigned)ev >= SV_N_EVENTS) return SV_ERR_ARGUMENT;
    if (ev == SV_EV_FAULT) return sv_fault(sv, SV_SRC_NONE, period, reason);
    for (int i = 0; i < SV_TABLE_SIZE; ++i)
        if (SV_TABLE[i].from == sv->state && SV_TABLE[i].event == ev) {
            const sv_state from = sv->state;
            sv->state = SV_TABLE[i].to;
            if (ev == SV_EV_RESET) {
                sv->fault = SV_SRC_NONE;
                sv->fault_period = -1;
                sv->fault_detail[0] = '\0';
            }
            if (sv->state == SV_RUN || sv->state == SV_HOMING) reset_checks(sv);
            log_transition(sv, from, ev, period, reason);
            return SV_OK;
        }
    return SV_ERR_TRANSITION;
}

int sv_fault(supervisor *sv, sv_fault_source src, int64_t period, const char *detail)
{
    if (!sv) return SV_ERR_ARGUMENT;
    if (sv->state == SV_FAULT) return SV_FAULTED;          /* latched: the first one stays */
    const sv_state from = sv->state;
    sv->state = SV_FAULT;
    sv->fault = src;
    sv->fault_period = period;
    snprintf(sv->fault_detail, sizeof sv->fault_detail, "%s", detail ? detail : "");
    char reason[SV_REASON_MAX];
    snprintf(reason, sizeof reason, "%s: %s", sv_source_name(src), detail ? detail : "");
    log_transition(sv, from, SV_EV_FAULT, period, reason);
    return SV_FAULTED;
}

static int active(const supervisor *sv)
{
    return sv->state == SV_IDLE || sv->state == SV_HOMING || sv->state == SV_RUN
        || sv->state == SV_HOLD;
}

static int moving(const supervisor *sv)
{
    return sv->state == SV_HOMING || sv->state == SV_RUN || sv->state == SV_HOLD;
}

static const char *const CHANNELS[12] = {"s1", "s2", "s3", "s4", "s5", "s6",
                                         "phi", "theta", "psi", "wx", "wy", "wz"};

int sv_check_inputs(supervisor *sv, int64_t period, const sv_inputs *in)
{
    if (!sv || !in) return SV_ERR_ARGUMENT;
    if (!active(sv)) return sv->state == SV_FAULT ? SV_FAULTED : SV_OK;
    const sv_config *c = &sv->cfg;
    char d[SV_REASON_MAX];
    /* deadline misses: the periods skipped, within the window */
    if (moving(sv) && c->miss_budget >= 0)
        for (uint32_t i = 0; i < in->skipped; ++i) {
            const int64_t at = period - (int64_t)in->skipped + (int64_t)i;
            sv->miss_at[sv->misses % SV_MISS_RING] = at;
            sv->misses++;
            if (sv->misses > c->miss_budget) {
                const int64_t oldest = sv->miss_at[(sv->misses - 1 - c->miss_budget) % SV_MISS_RING];
                if (period - oldest < c->miss_window) {
                    snprintf(d, sizeof d, "%d periods missed within %d (budget %d)",
                             (int)c->miss_budget + 1, (int)c->miss_window, (int)c->miss_budget);
                    return sv_fault(sv, SV_SRC_DEADLINE, period, d);
                }
            }
        }
    if (in->read_status != BOARD_IO_OK || !in->sensors) {
        snprintf(d, sizeof d, "read() returned %d", in->read_status);
        return sv_fault(sv, SV_SRC_IO_READ, period, d);
    }
    const board_sensors *s = in->sensors;
    if (s->estop) return sv_fault(sv, SV_SRC_ESTOP, period, "the E-stop input is active");
    for (int i = 0; i < 12; ++i) {
        const int ok = s->channel_ok[i] && isfinite(s->y[i]);
        sv->bad_run[i] = ok ? 0 : sv->bad_run[i] + 1;
        const int32_t budget = i < 6 ? c->leg_budget : c->imu_budget;
        if (budget >= 0 && sv->bad_run[i] > budget) {
            snprintf(d, sizeof d, "channel %s not read for %d periods (budget %d)", CHANNELS[i],
                     (int)sv->bad_run[i], (int)budget);
            return sv_fault(sv, SV_SRC_CHANNEL, period, d);
        }
    }
    if (sv->state == SV_RUN || sv->state == SV_HOLD) {
        for (int i = 0; i < 6; ++i) {
            const double y = s->y[i];
            if (isfinite(y) && (y < c->leg_min + c->leg_margin || y > c->leg_max - c->leg_margin)) {
                snprintf(d, sizeof d, "leg %d reads %.4f m, within %g m of its limits [%g, %g] m",
                         i + 1, y, c->leg_margin, c->leg_min, c->leg_max);
                return sv_fault(sv, SV_SRC_LEG_LIMIT, period, d);
            }
        }
        if (in->link_used && !in->link_ok)
            return sv_fault(sv, SV_SRC_LINK, period, "the command link is lost");
    }
    return SV_OK;
}

static int controller_health(supervisor *sv, int64_t period, const sv_outputs *out)
{
    const sv_config *c = &sv->cfg;
    char d[SV_REASON_MAX];
    const int32_t st = out->status;
    /* the step's conditions beside its status: one hidden behind a more
     * severe one still counts */
    const uint32_t seen = out->conditions | (st >= 0 && st < 32 ? 1u << st : 0u);
    const uint32_t fatal = (1u << STEWART_WARN_ESTIMATE_LOST) | (1u << STEWART_ERR_NUMERIC);
    if (seen & fatal) {
        const int32_t code = (seen & (1u << STEWART_ERR_NUMERIC)) ? STEWART_ERR_NUMERIC
                                                                 : STEWART_WARN_ESTIMATE_LOST;
        snprintf(d, sizeof d, "status %d (conditions 0x%x): %s", (int)st, (unsigned)seen,
                 stewart_status_message(code));
        return sv_fault(sv, SV_SRC_ESTIMATOR, period, d);
    }
    /* isolated channels that leave the pose unobservable: the estimate
     * cannot be trusted (the step keeps running on the rest) */
    if (seen & (1u << STEWART_WARN_UNOBSERVABLE)) {
        snprintf(d, sizeof d, "status %d (conditions 0x%x): %s", (int)st, (unsigned)seen,
                 stewart_status_message(STEWART_WARN_UNOBSERVABLE));
        return sv_fault(sv, SV_SRC_UNOBSERVABLE, period, d);
    }
    /* (a lost estimate has faulted above) */
    if (!(seen & (1u << STEWART_WARN_REINITIALIZED))) sv->reinit_run = 0;
    else sv->reinit_run = (sv->reinit_run > 0 && period == sv->reinit_last + 1) ? sv->reinit_run + 1 : 1;
    sv->reinit_last = period;
    if (sv->reinit_run > c->reinit_budget) {
        snprintf(d, sizeof d, "the estimate re-initialized in %d periods in a row (budget %d)",
                 (int)sv->reinit_run, (int)c->reinit_budget);
        return sv_fault(sv, SV_SRC_REINIT, period, d);
    }
    if (seen & (1u << STEWART_WARN_LEG_WEAK)) {
        snprintf(d, sizeof d, "status %d (conditions 0x%x): %s", (int)st, (unsigned)seen,
                 stewart_status_message(STEWART_WARN_LEG_WEAK));
        return sv_fault(sv, SV_SRC_LEG_WEAK, period, d);
    }
    /* an error the step should never give (ERR_NUMERIC has faulted above, no
     * forward kinematics has its budget below), or no status at all */
    if ((st > STEWART_OK && st < STEWART_WARN_FIRST && st != STEWART_ERR_FORWARD_KINEMATICS)
        || st < 0 || st >= STEWART_N_STATUS) {
        snprintf(d, sizeof d, "status %d: %s", (int)st, stewart_status_message(st));
        return sv_fault(sv, SV_SRC_CONTROL, period, d);
    }
    sv->fk_run = st == STEWART_ERR_FORWARD_KINEMATICS ? sv->fk_run + 1 : 0;
    if (sv->fk_run > c->fk_budget) {
        snprintf(d, sizeof d, "no forward kinematics of the legs for %d periods", (int)sv->fk_run);
        return sv_fault(sv, SV_SRC_ESTIMATOR, period, d);
    }
    if (!out->counters) return SV_OK;
    int32_t gated = 0;
    for (int i = 2 * STEWART_NY; i < 3 * STEWART_NY; ++i) gated += out->counters[i];
    const int32_t reinit = out->counters[3 * STEWART_NY];
    if (sv->have_counters) {
        sv->gated_run = gated > sv->prev_gated ? sv->gated_run + 1 : 0;
        for (int32_t r = sv->prev_reinit; r < reinit; ++r)
            sv->reinit_at[sv->reinit_count++ % 16] = period;
    }
    sv->prev_gated = gated;
    sv->prev_reinit = reinit;
    sv->have_counters = 1;
    if (sv->gated_run > c->gated_budget) {
        snprintf(d, sizeof d, "a channel gated in %d periods in a row", (int)sv->gated_run);
        return sv_fault(sv, SV_SRC_ESTIMATOR, period, d);
    }
    if (sv->reinit_count > c->reinit_max
        && period - sv->reinit_at[(sv->reinit_count - 1 - c->reinit_max) % 16] < c->reinit_window) {
        snprintf(d, sizeof d, "%d re-initializations of the estimate within %d periods",
                 (int)c->reinit_max + 1, (int)c->reinit_window);
        return sv_fault(sv, SV_SRC_ESTIMATOR, period, d);
    }
    return SV_OK;
}

int sv_check_outputs(supervisor *sv, int64_t period, const sv_outputs *out)
{
    if (!sv || !out || !out->forces || (out->driven && !out->duties)) return SV_ERR_ARGUMENT;
    if (!moving(sv)) return sv->state == SV_FAULT ? SV_FAULTED : SV_OK;
    char d[SV_REASON_MAX];
    int at_limit = 0;
    for (int i = 0; i < 6; ++i) {
        const double v = out->driven ? out->duties[i] : out->forces[i];
        if (!isfinite(v) || (out->driven && fabs(v) > 1.0)) {
            snprintf(d, sizeof d, "the control step's output for leg %d is %g", i + 1, v);
            return sv_fault(sv, SV_SRC_CONTROL, period, d);
        }
        if (out->driven ? fabs(v) >= 1.0 - 1e-12
                        : (v <= STEWART_MIN_FORCE + 1e-12 || v >= STEWART_MAX_FORCE - 1e-12))
            at_limit = 1;
    }
    sv->sat_run = at_limit ? sv->sat_run + 1 : 0;
    if (sv->sat_run > sv->cfg.sat_budget) {
        snprintf(d, sizeof d, "%s at its limit for %d periods (budget %d)",
                 out->driven ? "a duty" : "a force", (int)sv->sat_run, (int)sv->cfg.sat_budget);
        return sv_fault(sv, SV_SRC_SATURATION, period, d);
    }
    if (out->status >= 0) return controller_health(sv, period, out);
    return SV_OK;
}
