/* The I/O backends of stewart_board behind one small interface.
 *
 * A backend reads the sensors and writes the legs' commands once per period.
 * Two exist: "sim" (board_io_sim.c: the generated plant, with the drive model
 * when the parameters have one, and the sensor model with noise, in-process)
 * and "myrio" (board_io_myrio.c: NI's C Support for myRIO, compiled only when
 * its sources are given to CMake with -DMYRIO_C_SUPPORT_DIR=...; tested here
 * against a fake of that API, runtime_c/tests/fakes/myrio/).
 *
 * Every function returns 0 on success or a negative BOARD_IO_* code. After
 * open() fails, and after close(), the outputs are at zero duty; safe() drives
 * them there at once and must work in any state (the supervisor calls it on
 * every exit path, including after a failed write).
 */
#ifndef STEWART_BOARD_IO_H
#define STEWART_BOARD_IO_H

#include <stddef.h>

enum {
    BOARD_IO_OK = 0,
    BOARD_IO_ERR_OPEN = -1,       /* the device or session cannot be opened */
    BOARD_IO_ERR_CHANNEL = -2,    /* a channel failed (self-test or read/write) */
    BOARD_IO_ERR_STATE = -3,      /* called before open() or after close() */
    BOARD_IO_ERR_ARGUMENT = -4    /* a NULL pointer, a non-finite or out-of-range command */
};

/* One period's readings. A channel that failed this period is NaN (the
 * controller drops non-finite channels); channel_ok says which. */
typedef struct board_sensors {
    double t;                /* s, the backend's clock (sim: k * dt) */
    double y[12];            /* leg lengths (m, calibrated), Euler angles (rad), body rates (rad/s) */
    int channel_ok[12];      /* 1: read this period */
    int estop;               /* 1: the E-stop input is active */
    /* samples between when the legs' (0) and the IMU's (1) readings were
     * taken and this period (>= 0; the controller's set_measurement_ages):
     * sim: the injected delays (0 without); myrio: the configured latencies,
     * the IMU's from the link's timestamp when it comes from the PC */
    int age[2];
} board_sensors;

/* The legs' command of one period: duties in [-1, 1] (P16 legs), or forces
 * in N (ideal legs: the sim backend only). */
typedef struct board_command {
    int driven;              /* 1: duty is used, 0: force */
    double duty[6];
    double force[6];
} board_command;

typedef struct board_io board_io;
struct board_io {
    const char *name;
    void *state;                                             /* the backend's own */
    int (*open)(board_io *io);
    /* every channel once: readings in range, outputs settable; a line into msg */
    int (*self_test)(board_io *io, char *msg, size_t size);
    int (*read)(board_io *io, board_sensors *out);
    int (*write)(board_io *io, const board_command *cmd);
    int (*safe)(board_io *io);                               /* zero duty now */
    void (*close)(board_io *io);                             /* leaves zero duty */
    /* Optional, NULL when the backend has no truth (myrio): the true state xi
     * (12) at the last read. The sim backend has it; the board program then
     * logs it and computes e_t and e_l from it (added for the board program:
     * a trailing member, so initializers that leave it out get NULL). */
    int (*truth)(board_io *io, double xi[12]);
};

#endif /* STEWART_BOARD_IO_H */
