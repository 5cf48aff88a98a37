/* Unit test of the supervisor alone (ctest, host and qemu-arm): every
 * transition of its table, every refused one, and every fault source driving
 * FAULT in the period its condition is met (and not before). */
#define _POSIX_C_SOURCE 200809L
#include <math.h>
#include <string.h>

#include <stewart/stewart_controller.h>

#include "check.h"
#include "stewart_board_config.h"
#include "supervisor.h"

static sv_config cfg;

/* A supervisor brought to `state` along the table's own transitions. */
static void reach(supervisor *sv, sv_state state)
{
    sv_init(sv, &cfg);
    if (state == SV_INIT) return;
    sv_apply(sv, SV_EV_READY, 0, "ready");
    if (state == SV_HOMING) sv_apply(sv, SV_EV_START_HOMING, 1, NULL);
    if (state == SV_RUN || state == SV_HOLD) sv_apply(sv, SV_EV_START_RUN, 1, NULL);
    if (state == SV_HOLD) sv_apply(sv, SV_EV_HOLD, 2, NULL);
    if (state == SV_FAULT) sv_fault(sv, SV_SRC_ESTOP, 1, "test");
    CHECK(sv->state == state);
}

static void good_sensors(board_sensors *s)
{
    memset(s, 0, sizeof *s);
    for (int i = 0; i < 6; ++i) s->y[i] = 0.33;
    for (int i = 0; i < 12; ++i) s->channel_ok[i] = 1;
}

static int inputs(supervisor *sv, int64_t k, const board_sensors *s, int read_status,
                  uint32_t skipped, int link_used, int link_ok)
{
    const sv_inputs in = {read_status, s, skipped, link_used, link_ok};
    return sv_check_inputs(sv, k, &in);
}

static int outputs_with(supervisor *sv, int64_t k, int32_t status, uint32_t conditions,
                        int driven, double value, const int32_t *counters)
{
    double F[6] = {1, 1, 1, 1, 1, 1}, d[6] = {0.1, 0.1, 0.1, 0.1, 0.1, 0.1};
    if (driven) d[2] = value; else F[2] = value;
    const sv_outputs out = {status, conditions, driven, F, d, counters};
    return sv_check_outputs(sv, k, &out);
}

static int outputs(supervisor *sv, int64_t k, int32_t status, int driven, double value,
                   const int32_t *counters)
{
    return outputs_with(sv, k, status, 0u, driven, value, counters);
}

static void test_table(void)
{
    supervisor sv;
    int walked[SV_N_STATES][SV_N_EVENTS] = {{0}};
    for (int i = 0; i < SV_TABLE_SIZE; ++i) {
        const sv_transition *t = &SV_TABLE[i];
        reach(&sv, t->from);
        const uint32_t n = sv.log_count;
        const int st = sv_apply(&sv, t->event, 10, "walk");
        CHECK(st == (t->event == SV_EV_FAULT ? SV_FAULTED : SV_OK));
        CHECK(sv.state == t->to);
        CHECK(sv.log_count == n + 1);
        CHECK(sv.log[n].from == t->from && sv.log[n].to == t->to && sv.log[n].event == t->event);
        CHECK(sv.log[n].period == 10);
        walked[t->from][t->event] = 1;
    }
    /* everything else is refused and changes nothing (FAULT is latched in FAULT) */
    for (int s = 0; s < SV_N_STATES; ++s)
        for (int e = 0; e < SV_N_EVENTS; ++e) {
            if (walked[s][e]) continue;
            reach(&sv, (sv_state)s);
            const uint32_t n = sv.log_count;
            const int st = sv_apply(&sv, (sv_event)e, 10, NULL);
            if (e == SV_EV_FAULT) CHECK(s == SV_FAULT && st == SV_FAULTED);
            else CHECK(st == SV_ERR_TRANSITION);
            CHECK(sv.state == (sv_state)s && sv.log_count == n);
        }
    CHECK(sv_apply(&sv, SV_N_EVENTS, 0, NULL) == SV_ERR_ARGUMENT);
}

static void test_latch_and_reset(void)
{
    supervisor sv;
    reach(&sv, SV_RUN);
    CHECK(sv_fault(&sv, SV_SRC_LEG_LIMIT, 5, "first") == SV_FAULTED);
    CHECK(sv_fault(&sv, SV_SRC_ESTOP, 6, "second") == SV_FAULTED);
    CHECK(sv.fault == SV_SRC_LEG_LIMIT && sv.fault_period == 5 && !strcmp(sv.fault_detail, "first"));
    board_sensors s;
    good_sensors(&s);
    CHECK(inputs(&sv, 7, &s, BOARD_IO_OK, 0, 0, 1) == SV_FAULTED);   /* stays */
    CHECK(sv_apply(&sv, SV_EV_RESET, 8, "reset") == SV_OK);
    CHECK(sv.state == SV_IDLE && sv.fault == SV_SRC_NONE && sv.fault_period == -1);
}

/* source `src` from each of the states in `states` (a mask), in period k_fault */
static void expect_fault(supervisor *sv, sv_fault_source src, int64_t k)
{
    CHECK(sv->state == SV_FAULT);
    CHECK(sv->fault == src);
    CHECK(sv->fault_period == k);
    CHECK(sv->log[sv->log_count - 1].source == src);
}

static void test_sensor_sources(void)
{
    supervisor sv;
    board_sensors s;
    const sv_state active[4] = {SV_IDLE, SV_HOMING, SV_RUN, SV_HOLD};
    for (int i = 0; i < 4; ++i) {
        reach(&sv, active[i]);                                   /* E-stop */
        good_sensors(&s);
        CHECK(inputs(&sv, 20, &s, BOARD_IO_OK, 0, 0, 1) == SV_OK);
        s.estop = 1;
        CHECK(inputs(&sv, 21, &s, BOARD_IO_OK, 0, 0, 1) == SV_FAULTED);
        expect_fault(&sv, SV_SRC_ESTOP, 21);

        reach(&sv, active[i]);                                   /* read() failed */
        good_sensors(&s);
        CHECK(inputs(&sv, 22, &s, BOARD_IO_ERR_CHANNEL, 0, 0, 1) == SV_FAULTED);
        expect_fault(&sv, SV_SRC_IO_READ, 22);

        for (int ch = 0; ch < 12; ch += 11) {                    /* a leg, the IMU: budgets */
            reach(&sv, active[i]);
            good_sensors(&s);
            const int32_t budget = ch < 6 ? cfg.leg_budget : cfg.imu_budget;
            s.y[ch] = NAN;
            for (int32_t k = 0; k < budget; ++k) CHECK(inputs(&sv, 100 + k, &s, 0, 0, 0, 1) == SV_OK);
            s.y[ch] = 0.33;                                      /* one good reading resets it */
            CHECK(inputs(&sv, 100 + budget, &s, 0, 0, 0, 1) == SV_OK);
            s.channel_ok[ch] = 0;                                /* not ok counts too */
            for (int32_t k = 0; k < budget; ++k) CHECK(inputs(&sv, 200 + k, &s, 0, 0, 0, 1) == SV_OK);
            CHECK(inputs(&sv, 200 + budget, &s, 0, 0, 0, 1) == SV_FAULTED);
            expect_fault(&sv, SV_SRC_CHANNEL, 200 + budget);
        }

        for (int lim = 0; lim < 2; ++lim) {                       /* leg limits: RUN, HOLD only */
            reach(&sv, active[i]);
            good_sensors(&s);
            s.y[4] = lim ? cfg.leg_max - cfg.leg_margin + 1e-4 : cfg.leg_min + cfg.leg_margin - 1e-4;
            const int moving = active[i] == SV_RUN || active[i] == SV_HOLD;
            CHECK(inputs(&sv, 30, &s, 0, 0, 0, 1) == (moving ? SV_FAULTED : SV_OK));
            if (moving) expect_fault(&sv, SV_SRC_LEG_LIMIT, 30);
            s.y[4] = lim ? cfg.leg_max - cfg.leg_margin - 1e-4 : cfg.leg_min + cfg.leg_margin + 1e-4;
            reach(&sv, active[i]);
            CHECK(inputs(&sv, 31, &s, 0, 0, 0, 1) == SV_OK);
        }

        reach(&sv, active[i]);                                   /* the link */
        good_sensors(&s);
        CHECK(inputs(&sv, 40, &s, 0, 0, 0, 0) == SV_OK);           /* not used: no fault */
        const int moving = active[i] == SV_RUN || active[i] == SV_HOLD;
        CHECK(inputs(&sv, 41, &s, 0, 0, 1, 0) == (moving ? SV_FAULTED : SV_OK));
        if (moving) expect_fault(&sv, SV_SRC_LINK, 41);
    }
    sv_config legs_alone = cfg;                                  /* --no-imu: IMU unchecked */
    legs_alone.imu_budget = -1;
    sv_init(&sv, &legs_alone);
    sv_apply(&sv, SV_EV_READY, 0, NULL);
    sv_apply(&sv, SV_EV_START_RUN, 0, NULL);
    good_sensors(&s);
    for (int ch = 6; ch < 12; ++ch) { s.y[ch] = NAN; s.channel_ok[ch] = 0; }
    for (int k = 0; k < 10 * cfg.imu_budget; ++k) CHECK(inputs(&sv, k, &s, 0, 0, 0, 1) == SV_OK);
    s.y[0] = NAN;                                                /* the legs still are */
    for (int32_t k = 0; k <= cfg.leg_budget; ++k) inputs(&sv, 5000 + k, &s, 0, 0, 0, 1);
    expect_fault(&sv, SV_SRC_CHANNEL, 5000 + cfg.leg_budget);
    reach(&sv, SV_INIT);                                         /* INIT: not checked */
    good_sensors(&s);
    s.estop = 1;
    CHECK(inputs(&sv, 1, &s, 0, 0, 0, 1) == SV_OK && sv.state == SV_INIT);
}

static void test_deadline(void)
{
    supervisor sv;
    board_sensors s;
    good_sensors(&s);
    reach(&sv, SV_RUN);                      /* budget in one miss */
    CHECK(inputs(&sv, 50, &s, 0, (uint32_t)cfg.miss_budget, 0, 1) == SV_OK);
    CHECK(inputs(&sv, 52, &s, 0, 1, 0, 1) == SV_FAULTED);
    expect_fault(&sv, SV_SRC_DEADLINE, 52);
    reach(&sv, SV_RUN);                      /* more than the budget at once */
    CHECK(inputs(&sv, 60, &s, 0, (uint32_t)cfg.miss_budget + 1, 0, 1) == SV_FAULTED);
    expect_fault(&sv, SV_SRC_DEADLINE, 60);
    reach(&sv, SV_RUN);                      /* spread over more than the window: fine */
    for (int i = 0; i < 4 * cfg.miss_budget; ++i)
        CHECK(inputs(&sv, (int64_t)(i + 1) * cfg.miss_window, &s, 0, 1, 0, 1) == SV_OK);
    reach(&sv, SV_IDLE);                     /* outputs off: not counted */
    CHECK(inputs(&sv, 70, &s, 0, 50, 0, 1) == SV_OK);
    sv_config off = cfg;
    off.miss_budget = -1;
    sv_init(&sv, &off);
    sv_apply(&sv, SV_EV_READY, 0, NULL);
    sv_apply(&sv, SV_EV_START_RUN, 0, NULL);
    CHECK(inputs(&sv, 80, &s, 0, 1000, 0, 1) == SV_OK);
}

/* The step's status and conditions, not only the counters: re-initialized in
 * more than reinit_budget periods in a row faults (source reinit), whether
 * the status or only the conditions show it, with counters that never move;
 * a gap restarts the run; a lost or failed estimate hidden behind a more
 * severe status still faults. */
static void test_status_and_conditions(void)
{
    supervisor sv;
    int32_t counters[STEWART_COUNTERS];
    const uint32_t r12 = 1u << STEWART_WARN_REINITIALIZED;
    CHECK(cfg.reinit_budget >= 1 && cfg.reinit_budget < cfg.reinit_window);
    memset(counters, 0, sizeof counters);
    const sv_state moving[3] = {SV_HOMING, SV_RUN, SV_HOLD};
    for (int i = 0; i < 3; ++i)
        for (int hidden = 0; hidden < 2; ++hidden) {
            /* re-initialized as the status, or among the conditions behind another */
            const int32_t st = hidden ? STEWART_WARN_MEASUREMENT_NONFINITE : STEWART_WARN_REINITIALIZED;
            const uint32_t mask = hidden ? (r12 | 1u << STEWART_WARN_MEASUREMENT_NONFINITE) : 0u;
            reach(&sv, moving[i]);
            for (int32_t k = 0; k < cfg.reinit_budget; ++k)
                CHECK(outputs_with(&sv, 1000 + k, st, mask, 0, 1.0, counters) == SV_OK);
            CHECK(outputs_with(&sv, 1000 + cfg.reinit_budget, 0, 0u, 0, 1.0, counters) == SV_OK);
            for (int32_t k = 1; k <= cfg.reinit_budget; ++k)    /* the gap restarted the run */
                CHECK(outputs_with(&sv, 1000 + cfg.reinit_budget + k, st, mask, 0, 1.0, counters) == SV_OK);
            CHECK(outputs_with(&sv, 1001 + 2 * cfg.reinit_budget, st, mask, 0, 1.0, counters)
                  == SV_FAULTED);
            expect_fault(&sv, SV_SRC_REINIT, 1001 + 2 * cfg.reinit_budget);
            CHECK(strcmp(sv_source_name(SV_SRC_REINIT), "reinit") == 0);
            /* a skipped period breaks the run too */
            reach(&sv, moving[i]);
            for (int32_t k = 0; k < cfg.reinit_budget; ++k)
                CHECK(outputs_with(&sv, 2000 + k, st, mask, 0, 1.0, counters) == SV_OK);
            CHECK(outputs_with(&sv, 2001 + cfg.reinit_budget, st, mask, 0, 1.0, counters) == SV_OK);
        }
    /* lost or numeric among the conditions, behind another status */
    const uint32_t hidden_fatal[] = {1u << STEWART_WARN_ESTIMATE_LOST, 1u << STEWART_ERR_NUMERIC};
    for (int j = 0; j < 2; ++j) {
        reach(&sv, SV_RUN);
        CHECK(outputs_with(&sv, 3000, STEWART_ERR_FORWARD_KINEMATICS,
                           hidden_fatal[j] | 1u << STEWART_ERR_FORWARD_KINEMATICS, 0, 1.0, NULL)
              == SV_FAULTED);
        expect_fault(&sv, SV_SRC_ESTIMATOR, 3000);
    }
    /* a weak leg, as the status or behind another: leg-weak, at once */
    const int32_t weak_status[] = {STEWART_WARN_LEG_WEAK, STEWART_WARN_GATED};
    for (int j = 0; j < 2; ++j) {
        reach(&sv, SV_RUN);
        CHECK(outputs_with(&sv, 3050, weak_status[j],
                           1u << STEWART_WARN_LEG_WEAK | 1u << STEWART_WARN_GATED, 0, 1.0, NULL)
              == SV_FAULTED);
        expect_fault(&sv, SV_SRC_LEG_WEAK, 3050);
        CHECK(strcmp(sv_source_name(SV_SRC_LEG_WEAK), "leg-weak") == 0);
    }
    /* the pose unobservable: at once, as the status or behind a more severe
     * one (no forward kinematics), in every moving state */
    for (int i = 0; i < 3; ++i)
        for (int hidden = 0; hidden < 2; ++hidden) {
            const int32_t st = hidden ? STEWART_ERR_FORWARD_KINEMATICS : STEWART_WARN_UNOBSERVABLE;
            const uint32_t mask = 1u << STEWART_WARN_UNOBSERVABLE | 1u << STEWART_WARN_CHANNEL_ISOLATED
                                  | (hidden ? 1u << STEWART_ERR_FORWARD_KINEMATICS : 0u);
            reach(&sv, moving[i]);
            CHECK(outputs_with(&sv, 3050, st, mask, 0, 1.0, counters) == SV_FAULTED);
            expect_fault(&sv, SV_SRC_UNOBSERVABLE, 3050);
            CHECK(strcmp(sv_source_name(SV_SRC_UNOBSERVABLE), "unobservable") == 0);
        }
    /* tolerated conditions together (a channel isolated, the pose observable): no fault */
    reach(&sv, SV_RUN);
    CHECK(outputs_with(&sv, 3100, STEWART_WARN_MEASUREMENT_NONFINITE,
                       1u << STEWART_WARN_MEASUREMENT_NONFINITE | 1u << STEWART_WARN_GATED
                       | 1u << STEWART_WARN_REFERENCE_REFUSED | 1u << STEWART_WARN_CHANNEL_ISOLATED,
                       0, 1.0, NULL) == SV_OK);
    CHECK(outputs_with(&sv, 3101, STEWART_WARN_CHANNEL_ISOLATED,
                       1u << STEWART_WARN_CHANNEL_ISOLATED, 0, 1.0, NULL) == SV_OK);
}

/* In a moving state: the saturation budget, a non-finite output, a duty out
 * of range, the controller's errors and the statuses tolerated. */
static void test_output_faults_in(sv_state state)
{
    supervisor sv;
    for (int driven = 0; driven < 2; ++driven) {          /* saturation budget */
        reach(&sv, state);
        const double limit = driven ? -1.0 : STEWART_MAX_FORCE;
        for (int32_t k = 0; k < cfg.sat_budget; ++k) CHECK(outputs(&sv, 300 + k, -1, driven, limit, NULL) == SV_OK);
        CHECK(outputs(&sv, 300 + cfg.sat_budget, -1, driven, 0.5, NULL) == SV_OK);   /* resets */
        for (int32_t k = 0; k < cfg.sat_budget; ++k) CHECK(outputs(&sv, 400 + k, -1, driven, limit, NULL) == SV_OK);
        CHECK(outputs(&sv, 400 + cfg.sat_budget, -1, driven, limit, NULL) == SV_FAULTED);
        expect_fault(&sv, SV_SRC_SATURATION, 400 + cfg.sat_budget);

        reach(&sv, state);                             /* a non-finite output */
        CHECK(outputs(&sv, 500, -1, driven, NAN, NULL) == SV_FAULTED);
        expect_fault(&sv, SV_SRC_CONTROL, 500);
    }
    reach(&sv, state);                                 /* a duty out of range */
    CHECK(outputs(&sv, 501, -1, 1, 1.5, NULL) == SV_FAULTED);
    expect_fault(&sv, SV_SRC_CONTROL, 501);
    const int32_t control_errors[] = {STEWART_ERR_NULL_POINTER, STEWART_ERR_NOT_INITIALIZED,
                                      STEWART_ERR_MEMORY, STEWART_ERR_BAD_MODE,
                                      STEWART_ERR_BAD_ARGUMENT, STEWART_ERR_ILL_CONDITIONED,
                                      STEWART_N_STATUS, 99};
    for (int j = 0; j < 8; ++j) {
        reach(&sv, state);
        CHECK(outputs(&sv, 510, control_errors[j], 0, 1.0, NULL) == SV_FAULTED);
        expect_fault(&sv, SV_SRC_CONTROL, 510);
    }
    const int32_t estimator_errors[] = {STEWART_WARN_ESTIMATE_LOST, STEWART_ERR_NUMERIC};
    for (int j = 0; j < 2; ++j) {
        reach(&sv, state);
        CHECK(outputs(&sv, 520, estimator_errors[j], 0, 1.0, NULL) == SV_FAULTED);
        expect_fault(&sv, SV_SRC_ESTIMATOR, 520);
    }
    const int32_t tolerated[] = {STEWART_OK, STEWART_WARN_MEASUREMENT_NONFINITE,
                                 STEWART_WARN_MEASUREMENT_RANGE, STEWART_WARN_REFERENCE_REFUSED,
                                 STEWART_WARN_REINITIALIZED, STEWART_WARN_GATED,
                                 STEWART_WARN_CHANNEL_ISOLATED,
                                 STEWART_WARN_MEASUREMENT_LATE};
    reach(&sv, state);
    for (int j = 0; j < 8; ++j) CHECK(outputs(&sv, 530 + j, tolerated[j], 0, 1.0, NULL) == SV_OK);
}

/* In a moving state: the estimator's budgets (the first FK, re-initializations
 * close together or spread out, gating in a row). */
static void test_estimator_budgets_in(sv_state state)
{
    supervisor sv;
    int32_t counters[STEWART_COUNTERS];
    reach(&sv, state);                                 /* the first FK: budget */
    for (int32_t k = 0; k < cfg.fk_budget; ++k)
        CHECK(outputs(&sv, 600 + k, STEWART_ERR_FORWARD_KINEMATICS, 0, 1.0, NULL) == SV_OK);
    CHECK(outputs(&sv, 600 + cfg.fk_budget, STEWART_ERR_FORWARD_KINEMATICS, 0, 1.0, NULL) == SV_FAULTED);
    expect_fault(&sv, SV_SRC_ESTIMATOR, 600 + cfg.fk_budget);

    reach(&sv, state);                                 /* re-initializations */
    memset(counters, 0, sizeof counters);
    CHECK(outputs(&sv, 700, 0, 0, 1.0, counters) == SV_OK);
    for (int r = 1; r <= cfg.reinit_max; ++r) {
        counters[STEWART_COUNTERS - 1] = r;
        CHECK(outputs(&sv, 700 + r, STEWART_WARN_REINITIALIZED, 0, 1.0, counters) == SV_OK);
    }
    counters[STEWART_COUNTERS - 1] = cfg.reinit_max + 1;
    CHECK(outputs(&sv, 710, STEWART_WARN_REINITIALIZED, 0, 1.0, counters) == SV_FAULTED);
    expect_fault(&sv, SV_SRC_ESTIMATOR, 710);
    reach(&sv, state);                                 /* ... spread out: fine */
    memset(counters, 0, sizeof counters);
    CHECK(outputs(&sv, 0, 0, 0, 1.0, counters) == SV_OK);
    for (int r = 1; r <= 3 * cfg.reinit_max; ++r) {
        counters[STEWART_COUNTERS - 1] = r;
        CHECK(outputs(&sv, (int64_t)r * cfg.reinit_window, 12, 0, 1.0, counters) == SV_OK);
    }

    reach(&sv, state);                                 /* gating in a row */
    memset(counters, 0, sizeof counters);
    CHECK(outputs(&sv, 800, 0, 0, 1.0, counters) == SV_OK);
    for (int32_t k = 1; k <= cfg.gated_budget; ++k) {
        counters[2 * STEWART_NY + 3] = k;
        CHECK(outputs(&sv, 800 + k, STEWART_WARN_GATED, 0, 1.0, counters) == SV_OK);
    }
    counters[2 * STEWART_NY + 3] = cfg.gated_budget + 1;
    CHECK(outputs(&sv, 900, STEWART_WARN_GATED, 0, 1.0, counters) == SV_FAULTED);
    expect_fault(&sv, SV_SRC_ESTIMATOR, 900);
}

static void test_output_sources(void)
{
    supervisor sv;
    const sv_state moving[3] = {SV_HOMING, SV_RUN, SV_HOLD};
    for (int i = 0; i < 3; ++i) {
        test_output_faults_in(moving[i]);
        test_estimator_budgets_in(moving[i]);
    }
    reach(&sv, SV_IDLE);                                       /* IDLE: outputs off, not checked */
    CHECK(outputs(&sv, 1, STEWART_ERR_NUMERIC, 0, NAN, NULL) == SV_OK && sv.state == SV_IDLE);
    test_status_and_conditions();
    CHECK(sv_check_outputs(&sv, 1, NULL) == SV_ERR_ARGUMENT);
}

static void test_caller_sources(void)
{
    const sv_fault_source src[] = {SV_SRC_SELF_TEST, SV_SRC_IO_WRITE, SV_SRC_HOMING_TIMEOUT};
    const sv_state from[] = {SV_INIT, SV_RUN, SV_HOMING};
    supervisor sv;
    for (int i = 0; i < 3; ++i) {
        reach(&sv, from[i]);
        CHECK(sv_fault(&sv, src[i], 42, "by the caller") == SV_FAULTED);
        expect_fault(&sv, src[i], 42);
    }
    for (int s = 0; s < SV_N_SOURCES; ++s) CHECK(strcmp(sv_source_name((sv_fault_source)s), "?"));
}

static void test_log_overflow(void)
{
    supervisor sv;
    reach(&sv, SV_RUN);
    for (int i = 0; i < SV_LOG_MAX; ++i) {
        sv_apply(&sv, SV_EV_HOLD, i, "hold");
        sv_apply(&sv, SV_EV_RESUME, i, "resume");
    }
    CHECK(sv.log_count == SV_LOG_MAX);
    CHECK(sv.log_lost == (uint32_t)(2 + 2 * SV_LOG_MAX - SV_LOG_MAX));
    CHECK(sv.state == SV_RUN);
}

int main(void)
{
    sv_default_config(&cfg, 100.0);            /* the defaults: plausible at 100 Hz */
    CHECK(cfg.leg_budget == 10 && cfg.imu_budget == 100 && cfg.sat_budget == 50);
    CHECK(cfg.miss_budget > 0 && cfg.miss_budget < SV_MISS_RING && cfg.miss_window == 100);
    CHECK(cfg.leg_margin > 0 && cfg.leg_margin < 0.01);
    /* [board] reinit_budget_s, in periods at this rate */
    CHECK(cfg.reinit_budget == (int32_t)ceil(STEWART_BOARD_REINIT_BUDGET_S * 100.0));
    cfg.miss_budget = 5;                        /* this test's own figures */
    cfg.leg_margin = 0.002;
    test_table();
    test_latch_and_reset();
    test_sensor_sources();
    test_deadline();
    test_output_sources();
    test_caller_sources();
    test_log_overflow();
    return check_report("test_supervisor");
}
