/* One period of stewart_board, and the program state it works on.
 *
 * Per period (board_period, called by rt_run):
 *   1. faults on demand of the program (inject.h); the end of the reference
 *      (RUN -> IDLE, then stop)
 *   2. read the sensors (io->read), and the true state where the backend has one
 *   3. the supervisor's input checks (E-stop, channels, leg limits, deadline
 *      misses, the link) and the stop requests (SIGINT/SIGTERM: RUN -> HOLD,
 *      after the hold time HOLD -> IDLE; a second signal ends the hold)
 *   4. IDLE's start: RUN when the legs are at the start pose, else HOMING
 *   5. the state's command: HOMING the homing law (P16 legs; ideal legs: the
 *      controller in its governed stage), RUN the controller on the
 *      reference sample k - k_run (stewart_controller_step_duty on P16 legs,
 *      stewart_controller_step on ideal ones), HOLD the controller on the
 *      pose held; then the supervisor's output checks (non-finite output,
 *      saturation, the controller's status and counters)
 *   6. write it (io->write; a failed write is a fault) or, in IDLE and
 *      FAULT, io->safe() (zero duty)
 *   7. log the controller's row (inputs, estimate, outputs) and add the RUN
 *      sample to the metrics
 * It returns RT_STOP in FAULT and in IDLE once stopped or done; the caller
 * then calls io->safe() and io->close() whatever happened.
 *
 * The RUN reference index is k - k_run with k the loop's period (missed
 * periods skip their samples). The log's t is the reference's time in RUN and
 * goes on by dt in HOLD; only periods with a controller step are logged.
 */
#ifndef STEWART_BOARD_APP_H
#define STEWART_BOARD_APP_H

#include <signal.h>
#include <stdint.h>

#include <stewart/stewart_controller.h>

#include "board_io.h"
#include "board_log.h"
#include "homing.h"
#include "inject.h"
#include "metrics.h"
#include "rt_loop.h"
#include "scenario.h"
#include "supervisor.h"

typedef struct board_app {
    /* set up by main */
    board_io *io;
    const scenario *sc;
    int driven, drive_stage;         /* P16 legs and their stewart_drive_stage */
    double rate_hz;
    int64_t idle_periods, hold_periods;
    injections *inject;
    board_log *log;
    metrics *metrics;
    volatile sig_atomic_t *signals;  /* SIGINT/SIGTERM received */
    /* The PC link (link_board.h; NULL without --link): a reference source
     * for RUN in place of the scenario (0: a sample, 1: the end of the
     * reference, < 0: an error, a control fault), and the link's health for
     * the supervisor (link_used and not link_ok: FAULT). With the link, FAULT
     * does not end the loop (the link's RESET leaves it; SIGINT/SIGTERM or
     * the link's SHUTDOWN end it), and every period is published. */
    struct link_board *link;
    int (*link_reference)(void *ctx, int64_t k, double q[6], double qd[6], double qdd[6]);
    void *link_ctx;
    int link_used, link_ok;
    /* the loop's state */
    supervisor sv;
    stewart_controller ctrl;
    homing home;
    int started, stop, done, homing_by_controller;
    int signals_seen;
    int64_t run_start, hold_start, homing_deadline, last_period;
    double q_hold[6], log_t;
    long logged, dropped;
    int32_t last_status;
    int age_max[2];                  /* the largest legs' and IMU's ages passed (samples) */
    char stop_reason[96];
} board_app;

/* Controller, supervisor and homing of the app (main has set the fields above). */
int board_app_init(board_app *app);
int board_period(void *app, const rt_tick *tick);

/* An operator's command to the app, decoded by the link (link_board.c) from
 * its COMMAND; the link itself handles what it owns (the reference: pose,
 * scenario, stop). */
typedef enum board_app_command {
    BOARD_APP_HOLD,       /* RUN -> HOLD at the estimated pose (q_hold) */
    BOARD_APP_RESUME,     /* HOLD -> RUN (no stop request pending), from q_hold */
    BOARD_APP_RESET,      /* FAULT -> IDLE, the link alive: controller, homing and start reset */
    BOARD_APP_ESTOP,      /* FAULT (source estop) and zero duty in this period */
    BOARD_APP_SHUTDOWN    /* as SIGTERM: a graceful stop, then the program ends */
} board_app_command;

enum { BOARD_APP_DONE = 0, BOARD_APP_REFUSED_STATE = 1, BOARD_APP_REFUSED_ARGUMENT = -1 };

/* Executes cmd in period k; why (may be NULL) goes into the supervisor's
 * log. BOARD_APP_DONE, BOARD_APP_REFUSED_STATE (not in a state it applies
 * in; nothing changed), or BOARD_APP_REFUSED_ARGUMENT (no app, unknown cmd). */
int board_app_execute(board_app *app, int64_t k, board_app_command cmd, const char *why);

/* The link's health, as the link reports it (the supervisor's input: a link
 * in use and not alive is a fault): a session opened (the link is in use from
 * then on, and alive), and each period whether a datagram came within the
 * link's timeout (no effect before the first session). */
void board_app_link_session(board_app *app);
void board_app_link_alive(board_app *app, int alive);

#endif /* STEWART_BOARD_APP_H */
