/* stewart_board's day-one modes on a new board (issue 22, item 4):
 *
 *   --self-test      open the backend (myrio: the FPGA, NI's open checks the
 *                    bitfile's signature), its own self-test, every configured
 *                    input read once, the wiring table expected printed beside
 *                    what was read; non-zero on anything off
 *   --timing         the control step (read, controller, write of zero duty:
 *                    the legs never move) and the whole period measured for
 *                    --seconds S; a histogram with max and percentiles,
 *                    printed and written as JSON
 *   --check-wiring   each leg in turn: a small duty pulse out and the same back;
 *                    its potentiometer must move the right way by a plausible
 *                    amount; writes the [board] fragment (in1/in2 per leg,
 *                    the measured speeds and rest volts as comments)
 *
 * Exit codes (DAY_ONE_EXIT_*): 0 all as expected; 2 bad input (one line);
 * 3 the clock failed (--timing); 4 the backend cannot be opened (myrio: FPGA
 * busy, bitfile missing or signature mismatch) or, for --check-wiring, its own
 * self-test failed (--self-test prints the table and exits 5, --timing measures);
 * 5 a reading or a leg is off (a channel unread or out of range, a leg that
 * moves the wrong way, too little, too much, or moves another leg); 6 the
 * E-stop input is active (--check-wiring refuses to move; --self-test reports it).
 */
#ifndef STEWART_BOARD_DAY_ONE_H
#define STEWART_BOARD_DAY_ONE_H

enum {
    DAY_ONE_EXIT_OK = 0,
    DAY_ONE_EXIT_USAGE = 2,
    DAY_ONE_EXIT_CLOCK = 3,
    DAY_ONE_EXIT_OPEN = 4,
    DAY_ONE_EXIT_OFF = 5,
    DAY_ONE_EXIT_ESTOP = 6
};

#define DAY_ONE_USAGE \
    "       stewart_board --self-test [--io sim|myrio] [--inject NAME@T[:ARG]]...\n" \
    "       stewart_board --timing [--seconds S] [--json FILE] [--io sim|myrio] [--no-rt] [--priority N]\n" \
    "       stewart_board --check-wiring [--out FILE] [--duty D] [--pulse S] [--io sim|myrio]\n" \
    "       [--sim-reverse-leg N]... [--sim-raise DZ] [--inject NAME@T[:ARG]]...\n" \
    "day one: --timing writes stewart_board_timing.json, --check-wiring stewart_board_wiring.toml\n" \
    "by default; exit codes 0 as expected, 2 bad input, 3 the clock failed, 4 the backend cannot\n" \
    "be opened (--check-wiring: or its self-test failed), 5 a reading or a leg off, 6 the E-stop\n" \
    "input is active\n"

/* 1 when argv asks for a day-one mode (then *code is the exit code), 0 otherwise. */
int day_one_dispatch(int argc, char **argv, int *code);

#endif /* STEWART_BOARD_DAY_ONE_H */
