/* The "myrio" backend of stewart_board: NI's C Support for myRIO (default
 * FPGA personality) driving six Actuonix P16-P legs on three L298N bridges.
 *
 * The pin map, the potentiometers' calibration, the PWM registers, the IMU
 * source and the E-stop input come from the generated
 * stewart_board_config.h ([board] of the parameter file). Per leg:
 *
 *   - drive, sign-magnitude: |duty| is the PWM on the L298N's enable input
 *     (compare = round(|duty| * STEWART_BOARD_PWM_STEPS)), the sign the
 *     direction pins: duty > 0 (the leg extends): IN1 high, IN2 low; duty < 0:
 *     IN1 low, IN2 high; a compare of 0: IN1 and IN2 both LOW and the enable
 *     low, i.e. the bridge off and the motor coasting (not braking: braking
 *     would need the enable high). The lead screw holds the leg by friction
 *     (the 22:1 P16 needs about 31 N to be back-driven; the platform weighs
 *     about 1 N per leg). While a direction changes, the enable is held at 0.
 *   - a command with a duty that is not finite or outside [-1, 1] is refused
 *     whole: BOARD_IO_ERR_ARGUMENT, and the outputs go to zero duty (a bad
 *     command means the controller is broken; nothing is clipped);
 *   - potentiometer: volts = raw * weight + offset (NI's scaling constants),
 *     leg length s = (volts - pot_offset) / pot_gain;
 *   - IMU through the link (the paper's Fig. 4): board_io_myrio_set_imu gives
 *     the latest sample the PC sent; read() uses it for
 *     STEWART_BOARD_IMU_TIMEOUT_PERIODS periods, then the six IMU channels
 *     are NaN and not ok until the next sample. (I2C and UART IMU sources are
 *     configured by [board] but have no driver yet: open() refuses them.)
 *
 * read() returns BOARD_IO_OK when some channels failed: those are NaN with
 * channel_ok 0 (the controller drops them); a failed E-stop read counts as an
 * active E-stop. While the E-stop input is active, write() drives zero duty
 * whatever the command (the supervisor faults on it anyway).
 *
 * One backend per process: NI's session (myrio_session) is global, and so is
 * this backend's state. Not thread-safe: call every function, the IMU setter
 * included, from the loop's thread.
 */
#ifndef STEWART_BOARD_IO_MYRIO_H
#define STEWART_BOARD_IO_MYRIO_H

#include <stddef.h>

#include "board_io.h"

/* Fills io with the myrio backend (name "myrio"). Refused (BOARD_IO_ERR_STATE)
 * while a myrio backend is open. */
int board_io_myrio_init(board_io *io);

/* The latest IMU sample from the link: phi, theta, psi (rad), body rates
 * (rad/s), as y[6..11] of board_sensors. A non-finite value makes that
 * channel not ok. BOARD_IO_ERR_STATE before board_io_myrio_init. */
int board_io_myrio_set_imu(board_io *io, const double imu[6]);

/* The pin map, calibration and PWM figures as text (one line each, for the
 * program's start-up print-out). */
int board_io_myrio_describe(char *text, size_t size);

#endif /* STEWART_BOARD_IO_MYRIO_H */
