/* The sim backend (`--io sim`): software in the loop, in-process.
 *
 * The plant is the generated model: stewart_plant_step under the commanded
 * forces (ideal legs) or stewart_plant_step_driven under the commanded duties
 * (P16 legs on L298N bridges). Its clock is the sample index k (t = k dt):
 *
 *   read()   the noise-free measurement of the current state
 *            (stewart_measurement) plus the noise of sample k, exactly as
 *            runtime_py/sim.py: y = y_true + z_k * (scale * sigma) with the
 *            STEWART_* standard deviations; on P16 legs the leg lengths come
 *            from the potentiometers through the ADC (potentiometer_legs:
 *            offset + gain s + z * STEWART_POT_NOISE_STD, STEWART_ADC_BITS
 *            over [STEWART_ADC_MIN, STEWART_ADC_MAX], back to metres).
 *            Reading twice at the same k gives the same reading.
 *   write()  holds the command for one sample: the plant advances to k + 1.
 *   safe()   zero command, the plant does NOT advance: while no command is
 *            written (INIT, IDLE, FAULT) the simulated platform is frozen
 *            where it is (P16 legs hold a pose at zero duty, their screws
 *            need 31 N to back-drive; ideal legs would not, which the
 *            freeze hides).
 *
 * The standard normals z_k (12 per sample) come from a noise file (the
 * sequence numpy.random.default_rng(seed).standard_normal((n, 12)) draws,
 * written by runtime_py; rows beyond the file's come from the generator below)
 * or from the backend's own generator: xoshiro256** seeded by splitmix64 of
 * the seed, Box-Muller pairs; deterministic per seed, not numpy's sequence.
 *
 * The sim's own faults (nan-channel, channel-error, estop, leg-limit,
 * write-error, stuck-channel, delay, delay-legs, delay-imu: inject.h) act from
 * their sample on; the delays replay the readings the sim kept (the last
 * INJECT_DELAY_MAX + 1 samples'). It records what the
 * outputs got (board_io_sim_record): every exit path must leave zero there.
 */
#ifndef STEWART_BOARD_IO_SIM_H
#define STEWART_BOARD_IO_SIM_H

#include <stddef.h>
#include <stdint.h>

#include "board_io.h"
#include "inject.h"

typedef struct board_io_sim_config {
    int driven;                 /* 1: P16 legs (duties), 0: ideal legs (forces) */
    double xi0[12];             /* the plant's start state */
    uint64_t seed;              /* of the own generator (also past the file's rows) */
    double noise_scale;         /* every sigma times this, >= 0 */
    const char *noise_file;     /* NULL: the own generator */
    long samples_needed;        /* the self-test says when the file has fewer rows */
    injections *inject;         /* NULL: none */
    /* legs whose motor is wired backwards (bit i: leg i + 1): write() drives
     * them with the duty's opposite sign, as a bridge with IN1 and IN2 swapped
     * would (stewart_board --sim-reverse-leg, for --check-wiring's test).
     * A trailing member: initializers that leave it out get 0, none reversed. */
    unsigned reversed_legs;
} board_io_sim_config;

/* What the outputs saw. */
typedef struct board_io_sim_record {
    long samples;               /* plant steps so far (= writes applied) */
    long writes, safes;
    long last_nonzero;          /* sample at which the last non-zero command was written, -1 none */
    int zero;                   /* the outputs are at zero now */
    int driven;
    double duty[6], force[6];   /* the command the outputs hold now */
    long noise_rows_file;       /* rows in the noise file (0 without one) */
    long noise_rows_generated;  /* samples whose noise came from the own generator */
} board_io_sim_record;

/* Set up the backend in *io (one sim per process); loads the noise file.
 * err gets one line on failure (BOARD_IO_ERR_ARGUMENT: a bad file). */
int board_io_sim_create(board_io *io, const board_io_sim_config *cfg, char *err, size_t size);
int board_io_sim_get_record(const board_io *io, board_io_sim_record *out);
/* Free the noise file's memory (after close). */
void board_io_sim_destroy(board_io *io);

#endif /* STEWART_BOARD_IO_SIM_H */
