/* The "myrio" backend of stewart_board on NI's C Support for myRIO (see
 * board_io_myrio.h for what it does; the pin map and rates come from the
 * generated stewart_board_config.h).
 *
 * Which NI functions, and why not everywhere:
 *   - open() configures through NI's device functions, in this order:
 *     MyRio_Open; Dio_WriteBit (the enable pins as DIO: outputs, low, until
 *     their PWM takes them; the direction pins: outputs, low);
 *     Pwm_CounterCompare(0), Pwm_Configure (enabled, not inverted),
 *     Pwm_ClockSelect, Pwm_CounterMaximum; then routes the PWM outputs to
 *     their pins (compare already 0) by setting their SYSSELECTA/B/C bits
 *     with NiFpga_ReadU8/NiFpga_WriteU8, clearing the bits of SPI, encoder
 *     and I2C that would take one of our DIO pins; Aio_Scaling; Dio_ReadBit (the
 *     E-stop: an input). NI's device functions return
 *     void (a failure is only printed), so open() reads every register back
 *     with NiFpga_Read* and fails when one is not what it wrote.
 *   - the loop path (read, write, safe) accesses the same registers with
 *     NiFpga_ReadU16 / NiFpga_WriteU16 / NiFpga_WriteU8 directly: they return
 *     a status, so a failed access reaches the supervisor within the period.
 *     (Aio_Read returns 0.0 V on a failed read, which is a valid reading: 0 V
 *     is legs.min_length with the default calibration. Dio_WriteBit costs
 *     four bus accesses per pin; a bank's output register is written once
 *     here, from a shadow. Dio_ReadBit would turn an output into an input.)
 *   - safe() writes compare 0 and the direction pins low, and keeps the PWM
 *     outputs selected (a deselected pin falls back to its DIO: an output
 *     driven low here).
 *
 * NI's status semantics, deliberately (NiFpga.h, MyRio.h): 0 success, < 0
 * error, > 0 warning. MyRio_Open and NI's device functions stop at the first
 * status that is not 0 (MyRio_IsNotSuccess), so a warning from MyRio_Open
 * means the FPGA was maybe not reset, run or ready: open() fails on it. It
 * then calls MyRio_Close in every case: NI's MyRio_Open returns without
 * closing a session NiFpga_Open had opened (a later step failed), and the
 * close resets the FPGA. A warning from one register access (NiFpga_Read*,
 * NiFpga_Write*) means the access was done: the loop uses the value and keeps
 * the status (last_status); open() verifies every register by reading it
 * back, so a device function that stopped at a warning is caught there.
 *
 * What the FPGA does without us (hardware.md): before MyRio_Open and after
 * MyRio_Close (NiFpga_Close resets the FPGA) every pin is an input at its
 * pull: MXP 40 kOhm up to 3.3 V, MSP 40 kOhm down. So (1) the enable lines
 * need external pull-downs (about 10 kOhm; not on MXP DIO14/15, whose 2.2 kOhm
 * pull-up wins), (2) an unwired E-stop input reads high on MXP, low on MSP:
 * open() refuses an E-stop whose active level is not that level (a cut wire
 * must read "active"), and (3) a read with the E-stop active (or unreadable)
 * drives zero duty at once, not only at the next write.
 *
 * Public sources checked for NI's API (names, signatures, register names,
 * SYSSELECT bits, scaling; no NI code is copied here): copies of NI's PWM.h /
 * PWM.c (Pwm_ClockDivider values 1..7 for /1../64; "clears the output when
 * CNTR = CMP"), DIO.h / DIO.c (MyRio_Dio {dir, out, in, bit}; the 2013 layout
 * had {reg, bit}), AIO.h / AIO.c (MyRio_Aio, Aio_Scaling: constants in
 * nanovolts) in public myRIO course repositories found by searching for
 * "Pwm_CounterCompare", "Dio_WriteBit(MyRio_Dio" and "Aio_Read(MyRio_Aio";
 * the SYSSELECT bits of A/B PWM0..2 (2, 3, 4) and C PWM0..1 (1, 3) in two
 * public projects (a "PwmMyRio" class and a robot library, "robot.cpp");
 * register names AIA_0VAL .. AIC_1VAL, DIOA_70DIR .. DIOC_70IN in
 * mahilab/mahi-daq (which, like this file, reads the AI value register
 * itself with NiFpga_ReadU16 to get a status) and in copies of
 * MyRio1900.h; MyRio_Open / MyRio_IsNotSuccess in NI's examples as copied
 * in public repositories. Not verified on a board.
 */
#define _POSIX_C_SOURCE 200809L

#include "board_io_myrio.h"

#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>
#include <time.h>

#include "MyRio.h"
#include "AIO.h"
#include "DIO.h"
#include "PWM.h"

#include "stewart_board_config.h"
#include "stewart_params.h"

extern NiFpga_Session myrio_session;

/* compare = STEPS (100 %) must fit the 16-bit compare register */
typedef char stewart_board_pwm_steps_fit_16_bits[
    (STEWART_BOARD_PWM_STEPS >= 1 && STEWART_BOARD_PWM_STEPS <= 65535 &&
     STEWART_BOARD_PWM_COUNTER_MAX + 1 == STEWART_BOARD_PWM_STEPS) ? 1 : -1];

#define NLEG 6
#define NBANK 6            /* A 7:0, A 15:8, B 7:0, B 15:8, C 7:0, (C 15:8: none) */
/* the self-test's slack around the leg limits, m, and around the inputs' ranges, V */
#define LENGTH_SLACK 0.01
#define VOLTS_SLACK 0.05

typedef struct {
    uint32_t dir, out, in;
    int used;
    uint8_t mask;          /* this backend's output bits */
    uint8_t shadow;        /* the output register as it should be */
    int dirty;             /* shadow not yet written (or its write failed) */
} dio_bank;

typedef struct {
    int initialized, open;
    MyRio_Pwm pwm[NLEG];
    MyRio_Dio in1[NLEG], in2[NLEG];
    MyRio_Dio en[NLEG];    /* the enable (PWM) pins as DIO */
    int in1_bank[NLEG], in2_bank[NLEG];
    MyRio_Aio pot[NLEG];
    dio_bank bank[NBANK];
    uint32_t sysselect[3];
    uint8_t sysselect_mask[3];
    uint8_t sysselect_clear[3];   /* bits of functions that would take our DIO pins */
    MyRio_Dio estop;
    int estop_last;        /* the E-stop at the last read (1: active) */
    uint16_t cmp[NLEG];    /* compare values as last written */
    int dir[NLEG];         /* -1, 0, +1 as the pins stand */
    double imu[6];
    int imu_have;
    unsigned imu_age;      /* reads since the last sample */
    NiFpga_Status last_status;
    struct timespec t0;
} myrio_state;

static myrio_state g;

/* ---- the registers of the configured channels ------------------------------ */

#define PWM_CASE(conn, k, C) case conn * 4 + k: \
    p->cnfg = PWM##C##_##k##CNFG; p->cs = PWM##C##_##k##CS; p->max = PWM##C##_##k##MAX; \
    p->cmp = PWM##C##_##k##CMP; p->cntr = PWM##C##_##k##CNTR; return 0;

static int pwm_registers(int connector, int channel, MyRio_Pwm *p)
{
    if (channel < 0 || channel > 3) return -1;
    switch (connector * 4 + channel) {
    PWM_CASE(0, 0, A) PWM_CASE(0, 1, A) PWM_CASE(0, 2, A)
    PWM_CASE(1, 0, B) PWM_CASE(1, 1, B) PWM_CASE(1, 2, B)
    PWM_CASE(2, 0, C) PWM_CASE(2, 1, C)
    default: return -1;
    }
}

static int dio_registers(int connector, int dio, MyRio_Dio *d, int *bank)
{
    int high = dio >= 8;
    if (dio < 0 || dio > 15 || (connector == 2 && high)) return -1;
    switch (connector * 2 + high) {
    case 0: d->dir = DIOA_70DIR; d->out = DIOA_70OUT; d->in = DIOA_70IN; break;
    case 1: d->dir = DIOA_158DIR; d->out = DIOA_158OUT; d->in = DIOA_158IN; break;
    case 2: d->dir = DIOB_70DIR; d->out = DIOB_70OUT; d->in = DIOB_70IN; break;
    case 3: d->dir = DIOB_158DIR; d->out = DIOB_158OUT; d->in = DIOB_158IN; break;
    case 4: d->dir = DIOC_70DIR; d->out = DIOC_70OUT; d->in = DIOC_70IN; break;
    default: return -1;
    }
    d->bit = (uint8_t)(dio % 8);
    *bank = connector * 2 + high;
    return 0;
}

/* the pin a PWM output shares with a DIO: A/B PWM0..2 = DIO8..10, C PWM0 =
 * DIO3, PWM1 = DIO7 (NI's myRIO pinout, as modelgen/board.py) */
static int pwm_dio(int connector, int channel)
{
    if (connector < 2) return channel >= 0 && channel <= 2 ? 8 + channel : -1;
    return channel == 0 ? 3 : channel == 1 ? 7 : -1;
}

/* the SYSSELECT bits of the functions that take a DIO pin from its DIO: MXP
 * SPI bits 0, 1 (DIO5-7; NI's SPI example sets both), encoder bit 5 (DIO11,
 * 12), I2C bit 7 (DIO14, 15); MSP encoders bits 0 (DIO0, 2) and 2 (DIO4, 6),
 * assumed from the PWM bits 1 and 3 between them (not verified) */
static uint8_t taking_bits(int connector, int dio)
{
    if (connector < 2) {
        if (dio >= 5 && dio <= 7) return 0x03;
        if (dio == 11 || dio == 12) return 0x20;
        if (dio == 14 || dio == 15) return 0x80;
        return 0;
    }
    if (dio == 0 || dio == 2) return 0x01;
    if (dio == 4 || dio == 6) return 0x04;
    return 0;
}

#define AI_CASE(conn, k, C, SIGNED) case conn * 4 + k: \
    a->val = AI##C##_##k##VAL; a->wght = AI##C##_##k##WGHT; a->ofst = AI##C##_##k##OFST; \
    a->is_signed = SIGNED; return 0;

static int ai_registers(int connector, int channel, MyRio_Aio *a)
{
    memset(a, 0, sizeof *a);
    if (channel < 0 || channel > 3) return -1;
    switch (connector * 4 + channel) {
    AI_CASE(0, 0, A, NiFpga_False) AI_CASE(0, 1, A, NiFpga_False)
    AI_CASE(0, 2, A, NiFpga_False) AI_CASE(0, 3, A, NiFpga_False)
    AI_CASE(1, 0, B, NiFpga_False) AI_CASE(1, 1, B, NiFpga_False)
    AI_CASE(1, 2, B, NiFpga_False) AI_CASE(1, 3, B, NiFpga_False)
    AI_CASE(2, 0, C, NiFpga_True) AI_CASE(2, 1, C, NiFpga_True)
    default: return -1;
    }
}

/* ---- small helpers ---------------------------------------------------------- */

static int failed(NiFpga_Status s)
{
    if (NiFpga_IsError(s)) {
        g.last_status = s;
        return 1;
    }
    return 0;
}

static int write_cmp(int leg, uint16_t value)
{
    if (failed(NiFpga_WriteU16(myrio_session, g.pwm[leg].cmp, value))) return -1;
    g.cmp[leg] = value;
    return 0;
}

static void set_pin(int bank, uint8_t bit, int level)
{
    dio_bank *b = &g.bank[bank];
    uint8_t v = level ? (uint8_t)(b->shadow | (1u << bit)) : (uint8_t)(b->shadow & ~(1u << bit));
    if (v != b->shadow) {
        b->shadow = v;
        b->dirty = 1;
    }
}

static void set_direction(int leg, int dir)
{
    set_pin(g.in1_bank[leg], g.in1[leg].bit, dir > 0);
    set_pin(g.in2_bank[leg], g.in2[leg].bit, dir < 0);
}

/* writes the banks whose shadow changed (all: every used bank) */
static int flush_banks(int all)
{
    int err = 0;
    for (int k = 0; k < NBANK; ++k) {
        dio_bank *b = &g.bank[k];
        if (!b->used || !(all || b->dirty)) continue;
        if (failed(NiFpga_WriteU8(myrio_session, b->out, b->shadow))) {
            b->dirty = 1;
            err = -1;
        } else {
            b->dirty = 0;
        }
    }
    return err;
}

/* compare 0 on every leg, then both direction pins low; tries everything */
static int outputs_zero(void)
{
    int err = 0;
    for (int i = 0; i < NLEG; ++i)
        if (write_cmp(i, 0) != 0) err = -1;
    for (int i = 0; i < NLEG; ++i) {
        set_direction(i, 0);
        g.dir[i] = 0;
    }
    if (flush_banks(1) != 0) err = -1;
    return err ? BOARD_IO_ERR_CHANNEL : BOARD_IO_OK;
}

static double volts_of(const MyRio_Aio *a, uint16_t raw)
{
    double counts = a->is_signed && raw >= 32768u ? (double)raw - 65536.0 : (double)raw;
    return counts * a->scale_weight + a->scale_offset;
}

static double seconds_since_open(void)
{
    struct timespec now;
    if (clock_gettime(CLOCK_MONOTONIC, &now) != 0) return NAN;
    return (double)(now.tv_sec - g.t0.tv_sec) + 1e-9 * (double)(now.tv_nsec - g.t0.tv_nsec);
}

static int own(const board_io *io) { return io != NULL && io->state == (const void *)&g; }

/* ---- open: configure and verify every channel -------------------------------- */

static int read_u8(uint32_t reg, uint8_t *v) { return failed(NiFpga_ReadU8(myrio_session, reg, v)); }
static int read_u16(uint32_t reg, uint16_t *v) { return failed(NiFpga_ReadU16(myrio_session, reg, v)); }

static int verify_pwm(int leg)
{
    uint8_t cnfg = 0, cs = 0;
    uint16_t max = 0, cmp = 1;
    if (read_u8(g.pwm[leg].cnfg, &cnfg) || read_u8(g.pwm[leg].cs, &cs) ||
        read_u16(g.pwm[leg].max, &max) || read_u16(g.pwm[leg].cmp, &cmp)) return -1;
    return ((cnfg & (Pwm_Invert | Pwm_Mode)) == (Pwm_NotInverted | Pwm_Enabled) &&
            cs == STEWART_BOARD_PWM_CLOCK_SELECT && max == STEWART_BOARD_PWM_COUNTER_MAX &&
            cmp == 0) ? 0 : -1;
}

static int verify_output_low(const MyRio_Dio *d)
{
    uint8_t dir = 0, out = 0xFF;
    if (read_u8(d->dir, &dir) || read_u8(d->out, &out)) return -1;
    return ((dir >> d->bit) & 1u) && !((out >> d->bit) & 1u) ? 0 : -1;
}

static int configure(void)
{
    /* 0. the enable pins as DIO outputs, low: until their PWM takes them (and
     * if SYSSELECT ever hands them back) they are driven off, not left to the
     * 40 kOhm pull-up of an MXP line; verified */
    for (int i = 0; i < NLEG; ++i) {
        Dio_WriteBit(&g.en[i], NiFpga_False);
        if (verify_output_low(&g.en[i]) != 0) return -1;
    }
    /* 1. direction pins: outputs, low (with the enable low: the bridge off); verified */
    for (int i = 0; i < NLEG; ++i) {
        Dio_WriteBit(&g.in1[i], NiFpga_False);
        Dio_WriteBit(&g.in2[i], NiFpga_False);
        if (verify_output_low(&g.in1[i]) != 0 || verify_output_low(&g.in2[i]) != 0) return -1;
        g.dir[i] = 0;
    }
    for (int k = 0; k < NBANK; ++k) {
        dio_bank *b = &g.bank[k];
        if (!b->used) continue;
        if (read_u8(b->out, &b->shadow)) return -1;
        b->shadow = (uint8_t)(b->shadow & ~b->mask);
        b->dirty = 0;
    }
    /* 2. PWM: compare 0 first, then enable, clock, period; verified */
    for (int i = 0; i < NLEG; ++i) {
        Pwm_CounterCompare(&g.pwm[i], 0);
        Pwm_Configure(&g.pwm[i], (Pwm_ConfigureMask)(Pwm_Invert | Pwm_Mode),
                      (Pwm_ConfigureSettings)(Pwm_NotInverted | Pwm_Enabled));
        Pwm_ClockSelect(&g.pwm[i], (Pwm_ClockDivider)STEWART_BOARD_PWM_CLOCK_SELECT);
        Pwm_CounterMaximum(&g.pwm[i], (uint16_t)STEWART_BOARD_PWM_COUNTER_MAX);
        if (verify_pwm(i) != 0) return -1;
        g.cmp[i] = 0;
    }
    /* 3. route the PWM outputs to their pins (compare already 0) */
    for (int c = 0; c < 3; ++c) {
        uint8_t v = 0;
        if (!g.sysselect_mask[c]) continue;
        if (read_u8(g.sysselect[c], &v)) return -1;
        v = (uint8_t)((v & ~g.sysselect_clear[c]) | g.sysselect_mask[c]);
        if (failed(NiFpga_WriteU8(myrio_session, g.sysselect[c], v))) return -1;
        if (read_u8(g.sysselect[c], &v) || (v & g.sysselect_mask[c]) != g.sysselect_mask[c] ||
            (v & g.sysselect_clear[c]) != 0)
            return -1;
    }
    /* 4. potentiometers: NI's scaling constants */
    for (int i = 0; i < NLEG; ++i) Aio_Scaling(&g.pot[i]);
    /* 5. the E-stop: an input */
#if STEWART_BOARD_ESTOP_PRESENT
    {
        uint8_t dir = 0xFF;
        (void)Dio_ReadBit(&g.estop);
        if (read_u8(g.estop.dir, &dir) || ((dir >> g.estop.bit) & 1u)) return -1;
    }
#endif
    g.imu_have = 0;
    g.imu_age = 0;
    g.estop_last = 0;
    return 0;
}

static int myrio_open(board_io *io)
{
    if (!own(io)) return BOARD_IO_ERR_ARGUMENT;
    if (g.open) return BOARD_IO_ERR_STATE;
    /* the pin map and the model must come from one parameter file */
    if (strcmp(STEWART_BOARD_PARAMS_SHA256, STEWART_PARAMS_SHA256) != 0) return BOARD_IO_ERR_OPEN;
    /* I2C and UART IMUs: configured by [board], no driver yet */
    if (STEWART_BOARD_IMU_SOURCE != STEWART_BOARD_IMU_LINK) return BOARD_IO_ERR_OPEN;
    /* a cut or unwired E-stop must read active: its active level must be the
     * level its pin's pull gives (MXP up, MSP down) */
    if (STEWART_BOARD_ESTOP_PRESENT &&
        STEWART_BOARD_ESTOP_ACTIVE_HIGH != (STEWART_BOARD_ESTOP_CONNECTOR != 2))
        return BOARD_IO_ERR_OPEN;
    NiFpga_Status s = MyRio_Open();
    if (MyRio_IsNotSuccess(s)) {     /* != 0: a warning too (NI's MyRio_Open stopped there) */
        g.last_status = s;
        (void)MyRio_Close();        /* a session it left open; the FPGA reset: nothing driven */
        return BOARD_IO_ERR_OPEN;
    }
    g.open = 1;
    if (configure() != 0) {
        (void)outputs_zero();
        (void)MyRio_Close();
        g.open = 0;
        return BOARD_IO_ERR_OPEN;
    }
    if (clock_gettime(CLOCK_MONOTONIC, &g.t0) != 0) memset(&g.t0, 0, sizeof g.t0);
    return BOARD_IO_OK;
}

/* ---- self-test -------------------------------------------------------------- */

typedef struct {
    int problems;
    char first[200];
} findings;

static void problem(findings *f, const char *fmt, ...)
{
    if (f->problems++ == 0) {
        va_list ap;
        va_start(ap, fmt);
        vsnprintf(f->first, sizeof f->first, fmt, ap);
        va_end(ap);
    }
}

static void test_pin(findings *f, int leg, const char *role, const char *name,
                     const MyRio_Dio *d, int bank)
{
    for (int level = 1; level >= 0; --level) {
        uint8_t out = 0, in = 0;
        set_pin(bank, d->bit, level);
        if (flush_banks(0) != 0 || read_u8(d->out, &out) || read_u8(d->in, &in)) {
            problem(f, "leg %d %s %s: access failed (NiFpga status %ld)", leg + 1, role, name,
                    (long)g.last_status);
            return;
        }
        if (((out >> d->bit) & 1u) != (unsigned)level || ((in >> d->bit) & 1u) != (unsigned)level) {
            problem(f, "leg %d %s %s: set %s, output register %u, pin reads %u", leg + 1, role, name,
                    level ? "high" : "low", (out >> d->bit) & 1u, (in >> d->bit) & 1u);
            return;
        }
    }
}

/* The self-test's PWM part: each leg's configuration still in place and its
 * compare settable, the SYSSELECT bits set. */
static void test_pwm_outputs(findings *f)
{
    /* PWM: configuration still in place, compare settable (enable pulses of one
     * step with IN1 = IN2 = 0: the bridge brakes, nothing moves) */
    for (int i = 0; i < NLEG; ++i) {
        static const uint16_t values[2] = {1, 0};
        if (verify_pwm(i) != 0) {
            problem(f, "leg %d PWM %s: configuration not as written (or unreadable)", i + 1,
                    STEWART_BOARD_PWM_NAME[i]);
            continue;
        }
        for (int k = 0; k < 2; ++k) {
            uint16_t back = 0xFFFF;
            if (write_cmp(i, values[k]) != 0 || read_u16(g.pwm[i].cmp, &back) || back != values[k]) {
                problem(f, "leg %d PWM %s: compare %u written, %u read back", i + 1,
                        STEWART_BOARD_PWM_NAME[i], values[k], back);
                break;
            }
        }
    }
    for (int c = 0; c < 3; ++c) {
        uint8_t v = 0;
        if (g.sysselect_mask[c] && (read_u8(g.sysselect[c], &v) ||
                                    (v & g.sysselect_mask[c]) != g.sysselect_mask[c]))
            problem(f, "SYSSELECT%c: PWM bits 0x%02x not set (register 0x%02x)", 'A' + c,
                    g.sysselect_mask[c], v);
    }
}

/* The self-test's potentiometers: readable, in the input's range, the length
 * near the stroke; the lengths' range into smin, smax. */
static void test_potentiometers(findings *f, double *smin, double *smax)
{
    for (int i = 0; i < NLEG; ++i) {
        uint16_t raw = 0;
        if (read_u16(g.pot[i].val, &raw)) {
            problem(f, "leg %d potentiometer %s: read failed (NiFpga status %ld)", i + 1,
                    STEWART_BOARD_POT_NAME[i], (long)g.last_status);
            continue;
        }
        double v = volts_of(&g.pot[i], raw);
        double s = (v - STEWART_BOARD_POT_OFFSET[i]) / STEWART_BOARD_POT_GAIN[i];
        if (!(v >= STEWART_BOARD_POT_MIN_VOLTS[i] - VOLTS_SLACK &&
              v <= STEWART_BOARD_POT_MAX_VOLTS[i] + VOLTS_SLACK)) {
            problem(f, "leg %d potentiometer %s: %.3f V, outside the input's [%g, %g] V", i + 1,
                    STEWART_BOARD_POT_NAME[i], v, STEWART_BOARD_POT_MIN_VOLTS[i],
                    STEWART_BOARD_POT_MAX_VOLTS[i]);
        } else if (!(s >= STEWART_MIN_LEG_LENGTH - LENGTH_SLACK &&
                     s <= STEWART_MAX_LEG_LENGTH + LENGTH_SLACK)) {
            problem(f, "leg %d potentiometer %s: %.3f V = %.4f m, outside the stroke [%g, %g] m "
                    "(wiring or calibration)", i + 1, STEWART_BOARD_POT_NAME[i], v, s,
                    STEWART_MIN_LEG_LENGTH, STEWART_MAX_LEG_LENGTH);
        } else {
            *smin = s < *smin ? s : *smin;
            *smax = s > *smax ? s : *smax;
        }
    }
}

static int myrio_self_test(board_io *io, char *msg, size_t size)
{
    findings f;
    double smin = INFINITY, smax = -INFINITY;
    int estop = 0;
    memset(&f, 0, sizeof f);
    if (!own(io)) return BOARD_IO_ERR_ARGUMENT;
    if (!g.open) {
        if (msg && size) snprintf(msg, size, "self-test: the myrio backend is not open");
        return BOARD_IO_ERR_STATE;
    }
    if (outputs_zero() != BOARD_IO_OK) problem(&f, "zero duty could not be written");
    test_pwm_outputs(&f);
    /* direction pins: each high and low, alone, with the enable at 0 */
    (void)outputs_zero();
    for (int i = 0; i < NLEG; ++i) {
        test_pin(&f, i, "IN1", STEWART_BOARD_IN1_NAME[i], &g.in1[i], g.in1_bank[i]);
        test_pin(&f, i, "IN2", STEWART_BOARD_IN2_NAME[i], &g.in2[i], g.in2_bank[i]);
    }
    test_potentiometers(&f, &smin, &smax);
#if STEWART_BOARD_ESTOP_PRESENT
    {
        uint8_t in = 0;
        if (read_u8(g.estop.in, &in)) {
            problem(&f, "E-stop %s: read failed (NiFpga status %ld)", STEWART_BOARD_ESTOP_NAME,
                    (long)g.last_status);
            estop = 1;
        } else {
            estop = (int)((in >> g.estop.bit) & 1u) == STEWART_BOARD_ESTOP_ACTIVE_HIGH;
        }
    }
#endif
    if (outputs_zero() != BOARD_IO_OK) problem(&f, "zero duty could not be written at the end");
    if (msg && size) {
        if (f.problems)
            snprintf(msg, size, "self-test failed (%d problem%s), first: %s", f.problems,
                     f.problems > 1 ? "s" : "", f.first);
        else
            snprintf(msg, size, "self-test passed: 6 potentiometers %.4f..%.4f m, 6 PWM at %.6g Hz "
                     "(%d steps), 12 direction pins, E-stop %s", smin, smax,
                     STEWART_BOARD_PWM_FREQUENCY_ACHIEVED, STEWART_BOARD_PWM_STEPS,
                     STEWART_BOARD_ESTOP_PRESENT ? (estop ? "ACTIVE" : "released") : "none");
    }
    return f.problems ? BOARD_IO_ERR_CHANNEL : BOARD_IO_OK;
}

/* ---- the loop path ------------------------------------------------------------ */

static void clear_sensors(board_sensors *out)
{
    out->t = NAN;
    for (int k = 0; k < 12; ++k) {
        out->y[k] = NAN;
        out->channel_ok[k] = 0;
    }
    out->estop = 1;
    out->age[0] = STEWART_LEGS_LATENCY_SAMPLES;   /* the lab's declared latencies (e.g. a filter's) */
    out->age[1] = STEWART_IMU_LATENCY_SAMPLES;
}

static int myrio_read(board_io *io, board_sensors *out)
{
    if (out == NULL) return BOARD_IO_ERR_ARGUMENT;
    clear_sensors(out);
    if (!own(io)) return BOARD_IO_ERR_ARGUMENT;
    if (!g.open) return BOARD_IO_ERR_STATE;
    out->t = seconds_since_open();
    for (int i = 0; i < NLEG; ++i) {
        uint16_t raw = 0;
        if (read_u16(g.pot[i].val, &raw)) continue;
        double v = volts_of(&g.pot[i], raw);
        if (!(v >= STEWART_BOARD_POT_MIN_VOLTS[i] - VOLTS_SLACK &&
              v <= STEWART_BOARD_POT_MAX_VOLTS[i] + VOLTS_SLACK)) continue;
        out->y[i] = (v - STEWART_BOARD_POT_OFFSET[i]) / STEWART_BOARD_POT_GAIN[i];
        out->channel_ok[i] = 1;
    }
    if (g.imu_have && g.imu_age < (unsigned)STEWART_BOARD_IMU_TIMEOUT_PERIODS) {
        for (int k = 0; k < 6; ++k) {
            if (isfinite(g.imu[k])) {
                out->y[6 + k] = g.imu[k];
                out->channel_ok[6 + k] = 1;
            }
        }
    }
    if (g.imu_age < 0xFFFFFFFFu) ++g.imu_age;
#if STEWART_BOARD_ESTOP_PRESENT
    {
        uint8_t in = 0;
        out->estop = read_u8(g.estop.in, &in) ? 1 :
            (int)((in >> g.estop.bit) & 1u) == STEWART_BOARD_ESTOP_ACTIVE_HIGH;
    }
#else
    out->estop = 0;
#endif
    g.estop_last = out->estop;
    if (out->estop) (void)outputs_zero();    /* at once, not at the next write */
    return BOARD_IO_OK;
}

static int myrio_write(board_io *io, const board_command *cmd)
{
    uint16_t cmp[NLEG];
    int dir[NLEG];
    if (!own(io)) return BOARD_IO_ERR_ARGUMENT;
    if (!g.open) return BOARD_IO_ERR_STATE;
    if (cmd == NULL || cmd->driven != 1) {
        (void)outputs_zero();
        return BOARD_IO_ERR_ARGUMENT;
    }
    for (int i = 0; i < NLEG; ++i) {
        const double d = cmd->duty[i];
        if (!(d >= -1.0 && d <= 1.0)) {          /* NaN too */
            (void)outputs_zero();
            return BOARD_IO_ERR_ARGUMENT;
        }
        cmp[i] = g.estop_last ? 0 : (uint16_t)floor(fabs(d) * STEWART_BOARD_PWM_STEPS + 0.5);
        dir[i] = cmp[i] == 0 ? 0 : (d > 0 ? 1 : -1);
    }
    /* the enable at 0 while a leg's direction changes */
    for (int i = 0; i < NLEG; ++i) {
        if (dir[i] != g.dir[i] && g.cmp[i] != 0 && write_cmp(i, 0) != 0) {
            (void)outputs_zero();
            return BOARD_IO_ERR_CHANNEL;
        }
    }
    for (int i = 0; i < NLEG; ++i) set_direction(i, dir[i]);
    if (flush_banks(0) != 0) {
        (void)outputs_zero();
        return BOARD_IO_ERR_CHANNEL;
    }
    for (int i = 0; i < NLEG; ++i) g.dir[i] = dir[i];
    for (int i = 0; i < NLEG; ++i) {
        if (write_cmp(i, cmp[i]) != 0) {
            (void)outputs_zero();
            return BOARD_IO_ERR_CHANNEL;
        }
    }
    return BOARD_IO_OK;
}

static int myrio_safe(board_io *io)
{
    if (!own(io)) return BOARD_IO_ERR_ARGUMENT;
    if (!g.open) return BOARD_IO_OK;     /* not open: nothing of ours is driven */
    return outputs_zero();
}

static void myrio_close(board_io *io)
{
    if (!own(io) || !g.open) return;
    (void)outputs_zero();
    (void)MyRio_Close();
    g.open = 0;
}

/* ---- public ------------------------------------------------------------------ */

int board_io_myrio_init(board_io *io)
{
    if (io == NULL) return BOARD_IO_ERR_ARGUMENT;
    if (g.open) return BOARD_IO_ERR_STATE;
    memset(&g, 0, sizeof g);
    g.sysselect[0] = SYSSELECTA;
    g.sysselect[1] = SYSSELECTB;
    g.sysselect[2] = SYSSELECTC;
    for (int i = 0; i < NLEG; ++i) {
        int b1 = 0, b2 = 0;
        if (pwm_registers(STEWART_BOARD_PWM_CONNECTOR[i], STEWART_BOARD_PWM_CHANNEL[i], &g.pwm[i]) ||
            dio_registers(STEWART_BOARD_IN1_CONNECTOR[i], STEWART_BOARD_IN1_DIO[i], &g.in1[i], &b1) ||
            dio_registers(STEWART_BOARD_IN2_CONNECTOR[i], STEWART_BOARD_IN2_DIO[i], &g.in2[i], &b2) ||
            ai_registers(STEWART_BOARD_POT_CONNECTOR[i], STEWART_BOARD_POT_CHANNEL[i], &g.pot[i]) ||
            STEWART_BOARD_PWM_SYSSELECT_BIT[i] < 0 || STEWART_BOARD_PWM_SYSSELECT_BIT[i] > 7 ||
            STEWART_BOARD_POT_GAIN[i] == 0.0) {
            memset(&g, 0, sizeof g);
            return BOARD_IO_ERR_ARGUMENT;
        }
        {
            int be = 0, dio = pwm_dio(STEWART_BOARD_PWM_CONNECTOR[i], STEWART_BOARD_PWM_CHANNEL[i]);
            if (dio_registers(STEWART_BOARD_PWM_CONNECTOR[i], dio, &g.en[i], &be)) {
                memset(&g, 0, sizeof g);
                return BOARD_IO_ERR_ARGUMENT;
            }
        }
        g.sysselect_clear[STEWART_BOARD_IN1_CONNECTOR[i]] |= taking_bits(STEWART_BOARD_IN1_CONNECTOR[i], STEWART_BOARD_IN1_DIO[i]);
        g.sysselect_clear[STEWART_BOARD_IN2_CONNECTOR[i]] |= taking_bits(STEWART_BOARD_IN2_CONNECTOR[i], STEWART_BOARD_IN2_DIO[i]);
        g.in1_bank[i] = b1;
        g.in2_bank[i] = b2;
        g.bank[b1].used = g.bank[b2].used = 1;
        g.bank[b1].dir = g.in1[i].dir; g.bank[b1].out = g.in1[i].out; g.bank[b1].in = g.in1[i].in;
        g.bank[b2].dir = g.in2[i].dir; g.bank[b2].out = g.in2[i].out; g.bank[b2].in = g.in2[i].in;
        g.bank[b1].mask = (uint8_t)(g.bank[b1].mask | (1u << g.in1[i].bit));
        g.bank[b2].mask = (uint8_t)(g.bank[b2].mask | (1u << g.in2[i].bit));
        g.sysselect_mask[STEWART_BOARD_PWM_CONNECTOR[i]] = (uint8_t)(
            g.sysselect_mask[STEWART_BOARD_PWM_CONNECTOR[i]] | (1u << STEWART_BOARD_PWM_SYSSELECT_BIT[i]));
    }
#if STEWART_BOARD_ESTOP_PRESENT
    {
        int be = 0;
        if (dio_registers(STEWART_BOARD_ESTOP_CONNECTOR, STEWART_BOARD_ESTOP_DIO, &g.estop, &be)) {
            memset(&g, 0, sizeof g);
            return BOARD_IO_ERR_ARGUMENT;
        }
        g.sysselect_clear[STEWART_BOARD_ESTOP_CONNECTOR] |= taking_bits(STEWART_BOARD_ESTOP_CONNECTOR, STEWART_BOARD_ESTOP_DIO);
    }
#endif
    g.initialized = 1;
    io->name = "myrio";
    io->state = &g;
    io->open = myrio_open;
    io->self_test = myrio_self_test;
    io->read = myrio_read;
    io->write = myrio_write;
    io->safe = myrio_safe;
    io->close = myrio_close;
    return BOARD_IO_OK;
}

int board_io_myrio_set_imu(board_io *io, const double imu[6])
{
    if (!g.initialized || !own(io)) return BOARD_IO_ERR_STATE;
    if (imu == NULL) return BOARD_IO_ERR_ARGUMENT;
    for (int k = 0; k < 6; ++k) g.imu[k] = imu[k];
    g.imu_have = 1;
    g.imu_age = 0;
    return BOARD_IO_OK;
}

int board_io_myrio_describe(char *text, size_t size)
{
    static const char *const imu_text[3] = {"through the link (from the PC)", "MXP I2C", "MXP UART"};
    size_t n = 0;
    int w;
    if (text == NULL || size == 0) return BOARD_IO_ERR_ARGUMENT;
    w = snprintf(text, size, "myrio: PWM %.6g Hz (divider %d, counter maximum %d, %d steps of %.3g %%), "
                 "loop %.6g Hz, IMU %s, E-stop %s%s\n", STEWART_BOARD_PWM_FREQUENCY_ACHIEVED,
                 STEWART_BOARD_PWM_DIVIDER, STEWART_BOARD_PWM_COUNTER_MAX, STEWART_BOARD_PWM_STEPS,
                 100.0 * STEWART_BOARD_PWM_RESOLUTION, STEWART_BOARD_LOOP_RATE,
                 imu_text[STEWART_BOARD_IMU_SOURCE],
                 STEWART_BOARD_ESTOP_PRESENT ? STEWART_BOARD_ESTOP_NAME : "none",
                 STEWART_BOARD_ESTOP_PRESENT ? (STEWART_BOARD_ESTOP_ACTIVE_HIGH ? " (active high)"
                                                                                : " (active low)") : "");
    if (w < 0 || (size_t)w >= size) return BOARD_IO_ERR_ARGUMENT;
    n = (size_t)w;
    for (int i = 0; i < NLEG; ++i) {
        w = snprintf(text + n, size - n, "leg %d: EN %s, IN1 %s, IN2 %s, potentiometer %s "
                     "(v = %.6g V + %.6g V/m * s)\n", i + 1, STEWART_BOARD_PWM_NAME[i],
                     STEWART_BOARD_IN1_NAME[i], STEWART_BOARD_IN2_NAME[i], STEWART_BOARD_POT_NAME[i],
                     STEWART_BOARD_POT_OFFSET[i], STEWART_BOARD_POT_GAIN[i]);
        if (w < 0 || (size_t)w >= size - n) return BOARD_IO_ERR_ARGUMENT;
        n += (size_t)w;
    }
    return BOARD_IO_OK;
}
