/* Faults on demand, for the tests and for trying the supervisor out:
 * `--inject NAME@T[:ARG]` (repeatable), active from time T on, T in s.
 *
 * Sensor and output faults act in the sim backend, from its sample
 * round(T / dt) (the plant's time); the others in the program, from its
 * period round(T x rate) (the same sample when the run starts in RUN at the
 * parameters' rate).
 *
 *   sim backend  nan-channel[:CH]  channel CH (1-12: s1..s6, phi, theta, psi,
 *                                  wx, wy, wz; default 1) reads NaN, not ok
 *                channel-error     read() fails with BOARD_IO_ERR_CHANNEL
 *                estop             the E-stop input is active
 *                leg-limit[:LEG]   leg LEG (1-6, default 1) reads 1 mm short of
 *                                  its maximum length
 *                write-error       write() fails with BOARD_IO_ERR_CHANNEL
 *                stuck-channel[:CH] channel CH (1-12, default 1) frozen at its
 *                                  reading at T (after the noise, before delays)
 *                drift-channel[:CH] channel CH (1-12, default 1) gains
 *                                  INJECT_DRIFT_RATE of its kind times the time
 *                                  since T (a growing offset; after the noise,
 *                                  before delays)
 *                delay[:N]         every channel reads its reading of N samples
 *                                  earlier (1-100, default 1; before sample N
 *                                  none has arrived: NaN), as a slow bus would;
 *                                  the controller is told the true age N
 *                delay-legs[:N]    the same for the leg lengths (channels 1-6)
 *                delay-imu[:N]     the same for the IMU (channels 7-12)
 *   program      saturate          the command of leg 1 at its limit (duty +1,
 *                                  or the maximum force with ideal legs)
 *                nan-output        the control step's output non-finite
 *                status:CODE       the control step returns CODE (a stewart_status)
 *                stall:MS          the period's work takes MS ms longer (real
 *                                  deadline misses; not with --free-run)
 *                sigterm           the program sends itself SIGTERM
 *                link-lost         the command link is used and lost
 */
#ifndef STEWART_BOARD_INJECT_H
#define STEWART_BOARD_INJECT_H

#include <stddef.h>

typedef enum inject_kind {
    INJECT_NAN_CHANNEL, INJECT_CHANNEL_ERROR, INJECT_ESTOP, INJECT_LEG_LIMIT, INJECT_WRITE_ERROR,
    INJECT_SATURATE, INJECT_NAN_OUTPUT, INJECT_STATUS, INJECT_STALL, INJECT_SIGTERM,
    INJECT_LINK_LOST, INJECT_STUCK_CHANNEL, INJECT_DELAY, INJECT_DELAY_LEGS, INJECT_DELAY_IMU,
    INJECT_DRIFT_CHANNEL, INJECT_N_KINDS
} inject_kind;

#define INJECT_MAX 16
#define INJECT_DELAY_MAX 100  /* samples: the longest delay (the sim keeps as many readings) */
/* drift-channel's rates: a leg 1 mm/s, an Euler angle 2 mrad/s, a body rate
 * 5 mrad/s per s (the drift test's figures, tests/test_drift_channels.py) */
#define INJECT_DRIFT_RATE_LEG 0.001
#define INJECT_DRIFT_RATE_ANGLE 0.002
#define INJECT_DRIFT_RATE_GYRO 0.005

typedef struct inject_item {
    inject_kind kind;
    double t;          /* s */
    double arg;        /* CH, LEG, CODE, MS or N (the default where optional) */
    int fired;         /* one-shot faults (sigterm): already done; stuck-channel: held set */
    double held;       /* stuck-channel: the frozen reading */
} inject_item;

typedef struct injections {
    int n;
    inject_item item[INJECT_MAX];
} injections;

/* Parse one NAME@T[:ARG] into inj; err gets one line on failure (-1). */
int inject_parse(injections *inj, const char *spec, char *err, size_t size);

/* The first item of `kind` active at index k of a clock of step `step` s
 * (k >= round(T / step)), or NULL. */
inject_item *inject_active(injections *inj, inject_kind kind, long k, double step);

const char *inject_name(inject_kind kind);

#endif /* STEWART_BOARD_INJECT_H */
