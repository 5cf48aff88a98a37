/* The supervisor of stewart_board: a state machine over the loop.
 *
 * States, events and transitions (sv_apply; any other pair is refused with
 * SV_ERR_TRANSITION): the generated contract, stewart_board_contracts.h
 * (modelgen/contracts/supervisor.py: SV_STATES, SV_EVENTS, SV_TRANSITIONS with
 * the condition of each; docs/design/supervisor.md shows them as tables).
 *
 * Fault sources, each to FAULT in the period it is seen (sv_fault):
 *   self-test       open() or self_test() failed (INIT)
 *   io-read         read() failed                                       (IDLE..HOLD)
 *   io-write        write() failed                                      (HOMING..HOLD)
 *   estop           the E-stop input is active                          (IDLE..HOLD)
 *   channel         a channel not ok or non-finite for more than its budget:
 *                   leg_budget periods (legs), imu_budget (IMU; < 0: the IMU
 *                   unchecked, legs alone)                              (IDLE..HOLD)
 *   leg-limit       a leg reading within leg_margin of its limits       (RUN, HOLD)
 *   saturation      a duty at +-1 (ideal legs: a force at its limit) for more
 *                   than sat_budget periods in a row                    (HOMING..HOLD)
 *   estimator       the step's status or conditions STEWART_WARN_ESTIMATE_LOST
 *                   or STEWART_ERR_NUMERIC;
 *                   _FORWARD_KINEMATICS for more than fk_budget periods;
 *                   more than reinit_max re-initializations within
 *                   reinit_window periods; a channel gated in more than
 *                   gated_budget periods in a row                       (HOMING..HOLD)
 *   control         the control step's output non-finite, or its status
 *                   an error the step should never give (any STEWART_ERR_*
 *                   but _NUMERIC and _FORWARD_KINEMATICS, or unknown)  (HOMING..HOLD)
 *   deadline        more than miss_budget periods missed within the last
 *                   miss_window periods (1 s)                           (HOMING..HOLD)
 *   link            the command link is used and lost                   (RUN, HOLD)
 *   homing-timeout  HOMING did not reach the start pose in time         (HOMING)
 *   reinit          the estimate re-initialized (the step's status or conditions
 *                   STEWART_WARN_REINITIALIZED) in more than reinit_budget
 *                   periods in a row (lost: estimator, at once)        (HOMING..HOLD)
 *   unobservable    the step's status or conditions STEWART_WARN_UNOBSERVABLE:
 *                   stuck channels isolated, the rest do not fix the pose (HOMING..HOLD)
 *   leg-weak        the step's status or conditions STEWART_WARN_LEG_WEAK: a
 *                   leg delivers under half its force (duty effect)     (HOMING..HOLD)
 * The first fault is latched with its period and detail; later ones are not
 * recorded. The caller writes zero duty in that same period (io->safe()).
 *
 * Every transition goes into a fixed log (SV_LOG_MAX entries) whose count is
 * published with a release store, so that a lower-priority thread may print
 * new entries while the loop runs. No function allocates, blocks or prints.
 */
#ifndef STEWART_BOARD_SUPERVISOR_H
#define STEWART_BOARD_SUPERVISOR_H

#include <stdint.h>

#include "board_io.h"
#include "stewart_board_contracts.h"

enum { SV_OK = 0, SV_FAULTED = 1, SV_ERR_ARGUMENT = -1, SV_ERR_TRANSITION = -2 };

/* sv_state, sv_event, sv_fault_source and the transitions: the generated contract */

typedef struct sv_transition { sv_state from; sv_event event; sv_state to; } sv_transition;
/* The table above, as data (the unit test walks it). */
extern const sv_transition SV_TABLE[];
extern const int SV_TABLE_SIZE;

typedef struct sv_config {
    double leg_min, leg_max, leg_margin;   /* m */
    int32_t leg_budget, imu_budget;        /* periods a channel may be bad in a row; < 0: unchecked */
    int32_t sat_budget;                    /* periods an output may stay at its limit */
    int32_t fk_budget;                     /* periods waiting for the first forward kinematics */
    int32_t reinit_max, reinit_window;     /* re-initializations allowed within the window (periods) */
    int32_t gated_budget;                  /* periods in a row with a gated channel */
    int32_t reinit_budget;                 /* periods in a row re-initialized (status 12) */
    int32_t miss_budget, miss_window;      /* missed periods allowed within the window; < 0: off */
} sv_config;

#define SV_LOG_MAX 64
#define SV_REASON_MAX 112
#define SV_MISS_RING 64                    /* miss_budget is at most SV_MISS_RING - 1 */

typedef struct sv_log_entry {
    int64_t period;
    sv_state from, to;
    sv_event event;
    sv_fault_source source;
    char reason[SV_REASON_MAX];
} sv_log_entry;

typedef struct supervisor {
    sv_config cfg;
    sv_state state;
    sv_fault_source fault;                 /* the latched fault, SV_SRC_NONE if none */
    int64_t fault_period;
    char fault_detail[SV_REASON_MAX];
    /* fault checks */
    int32_t bad_run[12], sat_run, fk_run, gated_run, reinit_run;
    int64_t reinit_last;                   /* the period of reinit_run's last step */
    int32_t prev_gated, prev_reinit, have_counters;
    int64_t reinit_at[16];
    int32_t reinit_count;
    int64_t miss_at[SV_MISS_RING];
    int64_t misses;
    /* the transition log */
    sv_log_entry log[SV_LOG_MAX];
    uint32_t log_count;                    /* entries written (release store) */
    uint32_t log_lost;                     /* transitions beyond SV_LOG_MAX */
} supervisor;

/* The defaults at a loop rate: leg margin 2 mm, a leg 0.1 s, the IMU 1 s,
 * saturation 0.5 s, 10 periods for the first forward kinematics, 3
 * re-initializations in 10 s, gating 0.5 s, re-initialized in a row 0.5 s
 * (a healthy re-initialization is one period and a lost estimate faults at
 * once, status 10, so a status 12 that persists means the estimate cannot
 * settle), 5 missed periods in 1 s; the generated stewart_board_config.h
 * ([board] of the parameter file) replaces the leg margin, saturation,
 * re-initialization and deadline budgets. */
int sv_default_config(sv_config *cfg, double rate_hz);
int sv_init(supervisor *sv, const sv_config *cfg);          /* state INIT */

/* A transition of the table; reason (may be NULL) goes into the log. */
int sv_apply(supervisor *sv, sv_event ev, int64_t period, const char *reason);
/* FAULT from any state but FAULT (the first fault is latched): SV_FAULTED. */
int sv_fault(supervisor *sv, sv_fault_source src, int64_t period, const char *detail);

/* Before the control step: the readings (read() status and sensors), the
 * periods the loop skipped before this one, the command link. */
typedef struct sv_inputs {
    int read_status;
    const board_sensors *sensors;
    uint32_t skipped;
    int link_used, link_ok;
} sv_inputs;
int sv_check_inputs(supervisor *sv, int64_t period, const sv_inputs *in);

/* After the control step (or the homing law): its status (-1: no controller
 * step), its conditions (stewart_controller_conditions: bit 1 << code; 0 with
 * no controller step), the outputs, and the controller's counters (NULL:
 * none). */
typedef struct sv_outputs {
    int32_t status;
    uint32_t conditions;
    int driven;
    const double *forces, *duties;
    const int32_t *counters;               /* STEWART_COUNTERS (37) */
} sv_outputs;
int sv_check_outputs(supervisor *sv, int64_t period, const sv_outputs *out);

const char *sv_state_name(sv_state s);
const char *sv_event_name(sv_event e);
const char *sv_source_name(sv_fault_source s);

#endif /* STEWART_BOARD_SUPERVISOR_H */
