/* One period of stewart_board: see board_app.h. */
#define _POSIX_C_SOURCE 200809L
#include "board_app.h"
#include "link_board.h"

#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <string.h>
#include <time.h>

static const double ZERO6[6] = {0, 0, 0, 0, 0, 0};

int board_app_init(board_app *a)
{
    if (!a || !a->io || !a->sc || !(a->rate_hz > 0)) return -1;
    int32_t st = stewart_controller_init(&a->ctrl, (int32_t)sizeof a->ctrl, STEWART_MODE_DEFAULT);
    if (st == STEWART_OK && a->driven) st = stewart_controller_set_drive(&a->ctrl, a->drive_stage);
    if (st != STEWART_OK) return -1;
    if (homing_init(&a->home, a->sc->xi0, a->rate_hz) != HOMING_OK) return -1;
    a->run_start = a->hold_start = a->homing_deadline = -1;
    a->last_status = -1;
    return 0;
}

/* HOLD at the estimated pose, from RUN. */
static void hold(board_app *a, int64_t k, const char *why)
{
    double xi_hat[12];
    stewart_controller_estimate(&a->ctrl, xi_hat);
    memcpy(a->q_hold, xi_hat, sizeof a->q_hold);
    a->hold_start = k;
    sv_apply(&a->sv, SV_EV_HOLD, k, why);
}

int board_app_execute(board_app *a, int64_t k, board_app_command cmd, const char *why)
{
    if (!a) return BOARD_APP_REFUSED_ARGUMENT;
    switch (cmd) {
    case BOARD_APP_HOLD:
        if (a->sv.state != SV_RUN) return BOARD_APP_REFUSED_STATE;
        hold(a, k, why);
        return BOARD_APP_DONE;
    case BOARD_APP_RESUME:
        if (a->sv.state != SV_HOLD || a->stop) return BOARD_APP_REFUSED_STATE;
        sv_apply(&a->sv, SV_EV_RESUME, k, why);
        a->run_start = k;
        return BOARD_APP_DONE;
    case BOARD_APP_RESET:
        if (a->sv.state != SV_FAULT || (a->link_used && !a->link_ok)) return BOARD_APP_REFUSED_STATE;
        sv_apply(&a->sv, SV_EV_RESET, k, why);
        a->started = 0;
        a->run_start = a->hold_start = a->homing_deadline = -1;
        stewart_controller_reset(&a->ctrl);
        homing_init(&a->home, a->sc->xi0, a->rate_hz);
        return BOARD_APP_DONE;
    case BOARD_APP_ESTOP:
        sv_fault(&a->sv, SV_SRC_ESTOP, k, why);
        a->io->safe(a->io);
        return BOARD_APP_DONE;
    case BOARD_APP_SHUTDOWN:
        a->signals[1] = SIGTERM;
        a->signals[0]++;
        return BOARD_APP_DONE;
    }
    return BOARD_APP_REFUSED_ARGUMENT;
}

void board_app_link_session(board_app *a)
{
    a->link_used = 1;
    a->link_ok = 1;
}

void board_app_link_alive(board_app *a, int alive)
{
    if (a->link_used) a->link_ok = alive;
}

static void stall_ms(double ms)
{
    struct timespec ts = {(time_t)(ms / 1000), (long)(fmod(ms, 1000.0) * 1e6)};
    while (nanosleep(&ts, &ts) == -1 && errno == EINTR) {}
}

/* The controller's step; `stepped` tells the caller to log and check it. The
 * readings' ages go first (delayed fusion fuses each at the sample it was
 * taken; an age past the horizon is refused by the controller, STEWART_WARN_MEASUREMENT_LATE). */
static int32_t control(board_app *a, const board_sensors *s, const double q[6], const double qd[6],
                       const double qdd[6], double F[6], double duty[6])
{
    memset(duty, 0, 6 * sizeof(double));
    const int32_t sa = stewart_controller_set_measurement_ages(&a->ctrl, s->age[0], s->age[1]);
    if (sa != STEWART_OK) return sa;
    for (int g = 0; g < 2; ++g) if (s->age[g] > a->age_max[g]) a->age_max[g] = s->age[g];
    const double *y = s->y;
    if (a->driven && !a->homing_by_controller)
        return stewart_controller_step_duty(&a->ctrl, y, q, qd, qdd, F, duty);
    return stewart_controller_step(&a->ctrl, y, q, qd, qdd, F);
}

/* RUN (again) from this period on: the controller starts afresh from the legs. */
static void enter_run(board_app *a, int64_t k)
{
    if (a->homing_by_controller) {
        stewart_controller_set_drive(&a->ctrl, a->driven ? a->drive_stage : STEWART_DRIVE_STAGE_NONE);
        stewart_controller_reset(&a->ctrl);
        a->homing_by_controller = 0;
    }
    a->run_start = k;
}

static void start(board_app *a, int64_t k, const board_sensors *s)
{
    double err;
    char why[SV_REASON_MAX];
    homing_error(&a->home, s->y, &err);
    if (!isfinite(err)) return;                            /* a leg unread: wait */
    a->started = 1;
    if (err <= a->home.tolerance) {
        snprintf(why, sizeof why, "the legs within %.2f mm of the start pose", err * 1e3);
        sv_apply(&a->sv, SV_EV_START_RUN, k, why);
        enter_run(a, k);
        return;
    }
    const double speed = a->driven ? a->home.speed : STEWART_GOVERNOR_LEG_SPEED;
    a->homing_deadline = k + (int64_t)ceil((err / speed + 5.0) * a->rate_hz);
    snprintf(why, sizeof why, "a leg %.1f mm from its start length: homing at %.0f mm/s",
             err * 1e3, speed * 1e3);
    sv_apply(&a->sv, SV_EV_START_HOMING, k, why);
    if (!a->driven) {                       /* ideal legs: the governed controller */
        a->homing_by_controller = 1;
        stewart_controller_set_drive(&a->ctrl, STEWART_DRIVE_STAGE_GOVERNED);
        stewart_controller_reset(&a->ctrl);
    }
}

static void stop_requests(board_app *a, int64_t k)
{
    const int n = (int)a->signals[0];
    char why[SV_REASON_MAX];
    const char *sig = a->signals[1] == SIGINT ? "SIGINT" : "SIGTERM";
    if (n > a->signals_seen) {
        const int second = a->signals_seen > 0;
        a->signals_seen = n;
        a->stop = 1;
        snprintf(a->stop_reason, sizeof a->stop_reason, "%s", sig);
        if (a->sv.state == SV_RUN) {
            snprintf(why, sizeof why, "%s: graceful stop, holding the pose for %.2f s", sig,
                     (double)a->hold_periods / a->rate_hz);
            hold(a, k, why);
        } else if (a->sv.state == SV_HOMING || (a->sv.state == SV_HOLD && second)) {
            snprintf(why, sizeof why, "%s: stop", sig);
            sv_apply(&a->sv, SV_EV_STOP, k, why);
        }
    }
    if (a->sv.state == SV_HOLD && a->stop && k - a->hold_start >= a->hold_periods)
        sv_apply(&a->sv, SV_EV_STOP, k, "the hold after the stop request is over");
}

/* The program's faults on demand of period k (inject.h): SIGTERM, a stall. */
static void program_faults(board_app *a, int64_t k, double step)
{
    inject_item *it;
    if ((it = inject_active(a->inject, INJECT_SIGTERM, (long)k, step)) && !it->fired) {
        it->fired = 1;
        raise(SIGTERM);
    }
    if ((it = inject_active(a->inject, INJECT_STALL, (long)k, step)) && !it->fired) {
        it->fired = 1;
        stall_ms(it->arg);
    }
}

/* HOMING's command into cmd: the homing law on P16 legs, the controller in
 * its governed stage towards the start pose on ideal ones; a timeout is a
 * fault, and once every leg is at its start length RUN begins (no command
 * this period). *st: the controller's status (-1: no step). Returns whether
 * a command was computed. */
static int homing_period(board_app *a, int64_t k, const board_sensors *s, board_command *cmd,
                         int32_t *st)
{
    supervisor *sv = &a->sv;
    int done = 0, computed = 0;
    if (k >= a->homing_deadline) {
        double err;
        homing_error(&a->home, s->y, &err);
        char d[SV_REASON_MAX];
        snprintf(d, sizeof d, "a leg still %.1f mm from its start length", err * 1e3);
        sv_fault(sv, SV_SRC_HOMING_TIMEOUT, k, d);
    } else if (a->driven) {
        int ok[6];
        for (int i = 0; i < 6; ++i) ok[i] = s->channel_ok[i];
        computed = homing_duty(&a->home, s->y, ok, cmd->duty, &done) == HOMING_OK;
        if (!computed) sv_fault(sv, SV_SRC_CONTROL, k, "the homing law failed");
    } else {
        homing_settled(&a->home, s->y, &done);
        if (!done) {
            *st = control(a, s, a->sc->xi0, ZERO6, ZERO6, cmd->force, cmd->duty);
            computed = 1;
        }
    }
    if (done) {
        sv_apply(sv, SV_EV_HOMED, k, "every leg at its start length");
        enter_run(a, k);
        computed = 0;
        *st = -1;
    }
    return computed;
}

/* The outputs' faults on demand, then the supervisor's output checks of the
 * command; the controller's conditions (0 without a step) into *conditions. */
static void check_outputs(board_app *a, int64_t k, double step, board_command *cmd, int32_t *st,
                          uint32_t *conditions)
{
    inject_item *it;
    if (inject_active(a->inject, INJECT_SATURATE, (long)k, step)) {
        if (a->driven) cmd->duty[0] = 1.0; else cmd->force[0] = STEWART_MAX_FORCE;
    }
    if (inject_active(a->inject, INJECT_NAN_OUTPUT, (long)k, step)) cmd->force[0] = cmd->duty[0] = NAN;
    if ((it = inject_active(a->inject, INJECT_STATUS, (long)k, step)) && *st >= 0) *st = (int32_t)it->arg;
    int32_t counters[STEWART_COUNTERS];
    const int have = *st >= 0 && stewart_controller_counters(&a->ctrl, counters) == STEWART_OK;
    if (*st >= 0 && stewart_controller_conditions(&a->ctrl, conditions) != STEWART_OK)
        *conditions = 0;
    const sv_outputs out = {*st, *conditions, a->driven, cmd->force, cmd->duty,
                            have ? counters : NULL};
    sv_check_outputs(&a->sv, k, &out);
}

/* The command written in HOMING, RUN and HOLD (a failed write is a fault),
 * else zero duty. */
static void write_command(board_app *a, int64_t k, int computed, const board_command *cmd)
{
    supervisor *sv = &a->sv;
    if (computed && (sv->state == SV_HOMING || sv->state == SV_RUN || sv->state == SV_HOLD)) {
        const int ws = a->io->write(a->io, cmd);
        if (ws != BOARD_IO_OK) {
            char d[SV_REASON_MAX];
            snprintf(d, sizeof d, "write() returned %d", ws);
            sv_fault(sv, SV_SRC_IO_WRITE, k, d);
            a->io->safe(a->io);
        }
    } else {
        a->io->safe(a->io);
    }
}

/* A controller step's log row (inputs, estimate, outputs) and, in RUN, its
 * sample of the metrics. */
static void log_step(board_app *a, double t, const double xi[12], int truth, const board_sensors *s,
                     const double q[6], const double qd[6], const double qdd[6],
                     const board_command *cmd, int32_t st, uint32_t conditions, int run_sample)
{
    board_log_row row;
    row.t = t;
    memcpy(row.xi, xi, sizeof row.xi);
    stewart_controller_estimate(&a->ctrl, row.xi_hat);
    memcpy(row.y, s->y, sizeof s->y);
    memcpy(row.q_des, q, sizeof row.q_des);
    memcpy(row.qd_des, qd, sizeof row.qd_des);
    memcpy(row.qdd_des, qdd, sizeof row.qdd_des);
    memcpy(row.F, cmd->force, sizeof row.F);
    memcpy(row.duty, cmd->duty, sizeof row.duty);
    if (board_log_push(a->log, &row) == BOARD_LOG_DROPPED) a->dropped++;
    else a->logged++;
    a->log_t = t;
    a->last_status = st;
    if (a->metrics && run_sample)
        metrics_add(a->metrics, t, truth ? xi : NULL, row.xi_hat, q, qd, cmd->force,
                    a->driven ? cmd->duty : NULL, st, conditions);
}

int board_period(void *ctx, const rt_tick *tick)
{
    board_app *a = ctx;
    const int64_t k = tick->period;
    const double step = 1.0 / a->rate_hz;
    supervisor *sv = &a->sv;
    a->last_period = k;
    if (a->link) link_board_poll(a->link, a, tick);     /* commands, heartbeats, the link's health */
    program_faults(a, k, step);
    int link_end = 0;
    double q[6] = {0}, qd[6] = {0}, qdd[6] = {0}, t = a->log_t + STEWART_SAMPLE_TIME;
    if (sv->state == SV_RUN && a->link_reference) {
        const int r = a->link_reference(a->link_ctx, k - a->run_start, q, qd, qdd);
        if (r < 0) sv_fault(sv, SV_SRC_CONTROL, k, "the link's reference failed");
        link_end = r == 1;
    }
    if (sv->state == SV_FAULT && !a->link) { a->io->safe(a->io); return RT_STOP; }
    if (sv->state == SV_RUN && (link_end || (!a->link_reference && k - a->run_start >= a->sc->n))) {
        a->done = 1;
        snprintf(a->stop_reason, sizeof a->stop_reason, "the reference ended");
        sv_apply(sv, SV_EV_DONE, k, "the reference ended");
        a->io->safe(a->io);
        return RT_STOP;
    }
    board_sensors s;
    memset(&s, 0, sizeof s);
    const int rs = a->io->read(a->io, &s);
    if (a->link) link_board_sensors(a->link, k, &s);
    double xi[12];
    const int truth = a->io->truth && a->io->truth(a->io, xi) == BOARD_IO_OK;
    if (!truth) for (int i = 0; i < 12; ++i) xi[i] = NAN;
    const int link_lost = inject_active(a->inject, INJECT_LINK_LOST, (long)k, step) != NULL;
    const sv_inputs in = {rs, &s, tick->skipped, a->link_used || link_lost,
                          (a->link_ok || !a->link_used) && !link_lost};
    sv_check_inputs(sv, k, &in);
    stop_requests(a, k);
    if (sv->state == SV_IDLE && !a->started && !a->stop && k >= a->idle_periods) start(a, k, &s);

    board_command cmd;
    memset(&cmd, 0, sizeof cmd);
    cmd.driven = a->driven;
    int32_t st = -1;
    int stepped = 0, computed = 0, run_sample = 0;
    if (sv->state == SV_HOMING) computed = homing_period(a, k, &s, &cmd, &st);
    if (sv->state == SV_RUN || sv->state == SV_HOLD) {
        if (sv->state == SV_RUN && !a->link_reference)
            scenario_sample(a->sc, (long)(k - a->run_start), &t, q, qd, qdd);
        else if (sv->state == SV_RUN) t = (double)(k - a->run_start) * STEWART_SAMPLE_TIME;
        else { memcpy(q, a->q_hold, sizeof q); memset(qd, 0, sizeof qd); memset(qdd, 0, sizeof qdd); }
        run_sample = sv->state == SV_RUN;
        st = control(a, &s, q, qd, qdd, cmd.force, cmd.duty);
        stepped = computed = 1;
    }
    uint32_t conditions = 0;      /* the controller step's (0 without one) */
    if (computed) check_outputs(a, k, step, &cmd, &st, &conditions);
    write_command(a, k, computed, &cmd);
    if (stepped) log_step(a, t, xi, truth, &s, q, qd, qdd, &cmd, st, conditions, run_sample);
    if (a->link) link_board_publish(a->link, a, tick, &s, q, qd, qdd, &cmd);
    if (sv->state == SV_FAULT) return a->link && !a->stop ? RT_CONTINUE : RT_STOP;
    if (sv->state == SV_IDLE && a->stop) return RT_STOP;
    return RT_CONTINUE;
}
