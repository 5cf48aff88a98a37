/* HOMING's law on P16 legs: each leg, on its own reading, moves to its length
 * at the start pose at a limited speed.
 *
 *   v_i    = clamp(gain (s_i* - s_i), -speed, speed)     leg speed wanted, m/s
 *   duty_i = duty_for_force(F_hold_i, v_i, 0)            the drive model inverted
 *
 * s_i* the leg lengths of the start pose, s_i the reading (a leg whose channel
 * is not ok gets duty 0), F_hold the forces that hold the platform at the
 * home pose (STEWART_HOME_HOLDING_FORCES: the legs carry little else when
 * moving slowly). Homing is done when every leg is within the tolerance for
 * the settle time. On ideal legs (simulation only) HOMING runs the controller
 * in its governed stage instead (the governor moves the pose at
 * STEWART_GOVERNOR_LEG_SPEED); homing_error serves both.
 */
#ifndef STEWART_BOARD_HOMING_H
#define STEWART_BOARD_HOMING_H

#include <stdint.h>

#define HOMING_SPEED 0.01          /* m/s, a quarter of the P16 22:1 no-load speed */
#define HOMING_GAIN 5.0            /* 1/s */
#define HOMING_TOLERANCE 0.001     /* m */
#define HOMING_SETTLE_S 0.2        /* s within the tolerance */

enum { HOMING_OK = 0, HOMING_ERR_ARGUMENT = -1, HOMING_ERR_MODEL = -2 };

typedef struct homing {
    double target[6];          /* leg lengths of the start pose, m */
    double speed, gain, tolerance;
    int32_t settle, settled;   /* periods needed within the tolerance, and so far */
} homing;

int homing_init(homing *h, const double q_start[6], double rate_hz);
/* The largest |s_i* - s_i| over the legs (non-finite readings count as infinite). */
int homing_error(const homing *h, const double y_legs[6], double *max_error);
/* One period: the duties, and *done = 1 once settled. */
int homing_duty(homing *h, const double y_legs[6], const int ok[6], double duty[6], int *done);
/* The settle counter of one period for the ideal legs' homing. */
int homing_settled(homing *h, const double y_legs[6], int *done);

#endif /* STEWART_BOARD_HOMING_H */
