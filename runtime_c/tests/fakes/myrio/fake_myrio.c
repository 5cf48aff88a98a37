/* A fake of the subset of NI's C Support for myRIO that board_io_myrio.c
 * uses: an in-memory register file, the connectors' pins modelled from it
 * (fake_myrio.h), a trace of every call and register access, simulated
 * analog inputs and wiring, injected failures. The NI functions behave as NI
 * documents them: MyRio_Open's sequence and failures and MyRio_Close's reset
 * (hardware.md), MyRio_IsNotSuccess as != 0 (MyRio.h), NiFpga_MergeStatus
 * (NiFpga.h); Pwm_Configure read-modify-writes the configuration register
 * and returns at a status that is not 0 (PWM.c), the PWM output cleared when
 * CNTR = CMP (PWM.c's comments), Dio_WriteBit makes the channel an output,
 * Dio_ReadBit makes it an input (DIO.c), Aio_Scaling turns the nanovolt
 * constants into volts (AIO.c), the void functions lose their status. The
 * code is this project's own. For tests only (test_board_io_myrio). */
#include "fake_myrio.h"

#include <math.h>
#include <string.h>

#include "AIO.h"
#include "DIO.h"
#include "PWM.h"

NiFpga_Session myrio_session;

#define NREG (FAKE_MYRIO_REGISTER_END - FAKE_MYRIO_NO_REGISTER)
#define TRACE_CAPACITY 16384
#define NCONN 3
#define NDIO 16
#define VCC 3.3                 /* V, the DIO lines' high level */
#define THRESHOLD 1.65          /* V, where a pin reads high (LVTTL's VIL 0.8 / VIH 2.0) */
#define MXP_PULL_OHMS 40e3      /* MXP DIO: 40 kOhm pull-up (hardware.md) */
#define MXP_I2C_PULL_OHMS 2.2e3 /* MXP DIO14/15: 2.2 kOhm pull-up */
#define MSP_PULL_OHMS 40e3      /* MSP DIO: 40 kOhm pull-down */
#define SYSRDY_TIMEOUT_STATUS NiFpga_Status_CommunicationTimeout
/* what a write to an indicator returns: NI's documentation names no code for
 * it; the FPGA Interface refuses it as an invalid parameter here (to confirm
 * on a board: NiFpga_WriteU8 on DIOA_70IN and print the status) */
#define INDICATOR_WRITE_STATUS NiFpga_Status_InvalidParameter

static const char *const reg_names[NREG] = {
    "(none)",
#define NAME(name, width) #name,
    FAKE_MYRIO_REGISTERS(NAME)
#undef NAME
};
static const unsigned char reg_width[NREG] = {
    0,
#define WIDTH(name, width) width,
    FAKE_MYRIO_REGISTERS(WIDTH)
#undef WIDTH
};

typedef struct {
    fake_myrio_wire_kind kind;
    double ohms;
} wire;

static struct {
    int open, session, running;
    fake_myrio_open_stage fail_stage;
    NiFpga_Status open_failure;
    uint16_t reg[NREG];
    uint16_t power_on[NREG];
    wire wiring[NCONN][NDIO];
    uint8_t short_mask[NREG];     /* DIO input registers: shorted bits */
    uint8_t short_level[NREG];
    int fail_kinds[NREG];
    int fail_count[NREG];
    NiFpga_Status fail_status[NREG];
    int stuck[NREG];
    fake_myrio_event trace[TRACE_CAPACITY];
    size_t n_trace, dropped, width_errors, silent_failures, refused_writes;
} fk;

static int index_of(uint32_t reg)
{
    if (reg <= FAKE_MYRIO_NO_REGISTER || reg >= FAKE_MYRIO_REGISTER_END) return -1;
    return (int)(reg - FAKE_MYRIO_NO_REGISTER);
}

static void record(fake_myrio_op op, uint32_t reg, uint32_t value, NiFpga_Status status)
{
    if (fk.n_trace < TRACE_CAPACITY) {
        fake_myrio_event *e = &fk.trace[fk.n_trace++];
        e->op = op;
        e->reg = reg;
        e->value = value;
        e->status = status;
    } else {
        ++fk.dropped;
    }
}

void fake_myrio_reset(void)
{
    size_t width_errors = fk.width_errors;   /* a diagnostic of the whole run */
    memset(&fk, 0, sizeof fk);
    fk.width_errors = width_errors;
    myrio_session = 0;
}

int fake_myrio_is_open(void) { return fk.open; }
int fake_myrio_running(void) { return fk.running; }
int fake_myrio_session_open(void) { return fk.session; }
size_t fake_myrio_refused_writes(void) { return fk.refused_writes; }

/* the DIO banks: {dir, out, in} and where their bit 0 is (connector, dio) */
static const uint32_t banks[][3] = {
    {DIOA_70DIR, DIOA_70OUT, DIOA_70IN}, {DIOA_158DIR, DIOA_158OUT, DIOA_158IN},
    {DIOB_70DIR, DIOB_70OUT, DIOB_70IN}, {DIOB_158DIR, DIOB_158OUT, DIOB_158IN},
    {DIOC_70DIR, DIOC_70OUT, DIOC_70IN}};
#define NBANK (sizeof banks / sizeof banks[0])

/* the bank of an input register, -1: not one */
static int bank_of_input(int in_index)
{
    for (size_t b = 0; b < NBANK; ++b)
        if (index_of(banks[b][2]) == in_index) return (int)b;
    return -1;
}

static int dio_bank(int in_index, int *dir_index, int *out_index)
{
    int b = bank_of_input(in_index);
    if (b < 0) return 0;
    *dir_index = index_of(banks[b][0]);
    *out_index = index_of(banks[b][1]);
    return 1;
}

static int pin_exists(int c, int dio) { return c >= 0 && c < NCONN && dio >= 0 && dio < (c == 2 ? 8 : NDIO); }

/* indicators: what the FPGA reports; NiFpga_Write* refuses them */
static int is_indicator(int i)
{
    int d, o;
    if (i <= 0 || i >= NREG) return 0;
    return dio_bank(i, &d, &o) || strstr(reg_names[i], "VAL") != NULL || strstr(reg_names[i], "CNTR") != NULL;
}

/* the PWM channels: registers, pin, SYSSELECT bit (A/B PWM0..2: DIO8..10,
 * bits 2..4; C PWM0, 1: DIO3, 7, bits 1, 3; modelgen/board.py, hardware.md) */
typedef struct {
    uint32_t cnfg, cs, max, cmp;
    int dio, bit;
} pwm_channel;
static const pwm_channel pwms[NCONN][3] = {
    {{PWMA_0CNFG, PWMA_0CS, PWMA_0MAX, PWMA_0CMP, 8, 2}, {PWMA_1CNFG, PWMA_1CS, PWMA_1MAX, PWMA_1CMP, 9, 3},
     {PWMA_2CNFG, PWMA_2CS, PWMA_2MAX, PWMA_2CMP, 10, 4}},
    {{PWMB_0CNFG, PWMB_0CS, PWMB_0MAX, PWMB_0CMP, 8, 2}, {PWMB_1CNFG, PWMB_1CS, PWMB_1MAX, PWMB_1CMP, 9, 3},
     {PWMB_2CNFG, PWMB_2CS, PWMB_2MAX, PWMB_2CMP, 10, 4}},
    {{PWMC_0CNFG, PWMC_0CS, PWMC_0MAX, PWMC_0CMP, 3, 1}, {PWMC_1CNFG, PWMC_1CS, PWMC_1MAX, PWMC_1CMP, 7, 3},
     {0, 0, 0, 0, -1, 0}}};

static const uint32_t sysselect_regs[NCONN] = {SYSSELECTA, SYSSELECTB, SYSSELECTC};

/* the SYSSELECT bits of the other functions that take a pin from its DIO:
 * MXP SPI bits 0, 1 (NI's SPI example sets both; DIO5 CLK, 6 MISO, 7 MOSI),
 * encoder bit 5 (DIO11, 12), I2C bit 7 (DIO14, 15); MSP encoders bits 0 and 2
 * (DIO0/2, DIO4/6: assumed from the PWM bits 1, 3 between them, unverified) */
static uint8_t taking_bits(int c, int dio)
{
    if (c < 2) {
        if (dio >= 5 && dio <= 7) return 0x03;
        if (dio == 11 || dio == 12) return 0x20;
        if (dio == 14 || dio == 15) return 0x80;
        return 0;
    }
    if (dio == 0 || dio == 2) return 0x01;
    if (dio == 4 || dio == 6) return 0x04;
    return 0;
}

double fake_myrio_pwm_duty(int c, int k)
{
    if (c < 0 || c >= NCONN || k < 0 || k > 2 || pwms[c][k].dio < 0) return -1.0;
    const pwm_channel *p = &pwms[c][k];
    uint8_t cnfg = (uint8_t)fk.reg[index_of(p->cnfg)], cs = (uint8_t)fk.reg[index_of(p->cs)];
    double max = fk.reg[index_of(p->max)], cmp = fk.reg[index_of(p->cmp)], duty;
    if (!fk.running || !(cnfg & Pwm_Enabled)) return 0.0;   /* "disables PWM output": low (assumed) */
    if (cs == Pwm_Off) duty = cmp > 0 ? 1.0 : 0.0;          /* no clock: CNTR stays 0, set (assumed) */
    else duty = (cmp < max + 1 ? cmp : max + 1) / (max + 1);  /* set at 0, cleared at CNTR = CMP */
    return (cnfg & Pwm_Inverted) ? 1.0 - duty : duty;
}

int fake_myrio_pwm_pin(int c, int k)
{
    if (c < 0 || c >= NCONN || k < 0 || k > 2) return -1;
    return pwms[c][k].dio;
}

/* the pin's state: driven (and its duty) or at its pulls (and their voltage) */
static int pin_state(int c, int dio, double *duty, double *volts)
{
    int driven = 0;
    *duty = 0.0;
    *volts = 0.0;
    if (fk.running) {
        uint8_t sel = (uint8_t)fk.reg[index_of(sysselect_regs[c])];
        int pwm = -1;
        for (int k = 0; k < 3; ++k)
            if (pwms[c][k].dio == dio) pwm = k;
        if (pwm >= 0 && ((sel >> pwms[c][pwm].bit) & 1u)) {
            *duty = fake_myrio_pwm_duty(c, pwm);
            driven = 1;
        } else if (!(sel & taking_bits(c, dio))) {
            int b = c * 2 + (dio >= 8), bit = dio % 8;
            if ((fk.reg[index_of(banks[b][0])] >> bit) & 1u) {
                *duty = (fk.reg[index_of(banks[b][1])] >> bit) & 1u ? 1.0 : 0.0;
                driven = 1;
            }
        }
    }
    if (driven) {
        *volts = VCC * *duty;
    } else {
        const wire *w = &fk.wiring[c][dio];
        int up = c < 2;                                   /* MXP pull-up, MSP pull-down */
        double ri = c < 2 ? (dio >= 14 ? MXP_I2C_PULL_OHMS : MXP_PULL_OHMS) : MSP_PULL_OHMS;
        switch (w->kind) {
        case FAKE_WIRE_LOW: *volts = 0.0; break;
        case FAKE_WIRE_HIGH: *volts = VCC; break;
        case FAKE_WIRE_PULL_DOWN: *volts = up ? VCC * w->ohms / (w->ohms + ri) : 0.0; break;
        case FAKE_WIRE_PULL_UP: *volts = up ? VCC : VCC * ri / (w->ohms + ri); break;
        default: *volts = up ? VCC : 0.0; break;
        }
        *duty = *volts >= THRESHOLD ? 1.0 : 0.0;
    }
    /* a short wins over everything */
    {
        int b = c * 2 + (dio >= 8), bit = dio % 8, i = index_of(banks[b][2]);
        if ((fk.short_mask[i] >> bit) & 1u) {
            *duty = (fk.short_level[i] >> bit) & 1u ? 1.0 : 0.0;
            *volts = VCC * *duty;
        }
    }
    return driven;
}

double fake_myrio_pin_duty(int c, int dio)
{
    double duty, volts;
    if (!pin_exists(c, dio)) return -1.0;
    (void)pin_state(c, dio, &duty, &volts);
    return duty;
}

double fake_myrio_pin_volts(int c, int dio)
{
    double duty, volts;
    if (!pin_exists(c, dio)) return -1.0;
    (void)pin_state(c, dio, &duty, &volts);
    return volts;
}

int fake_myrio_pin_driven(int c, int dio)
{
    double duty, volts;
    if (!pin_exists(c, dio)) return -1;
    return pin_state(c, dio, &duty, &volts);
}

void fake_myrio_wire(int c, int dio, fake_myrio_wire_kind kind, double ohms)
{
    if (!pin_exists(c, dio)) return;
    fk.wiring[c][dio].kind = kind;
    fk.wiring[c][dio].ohms = ohms > 0.0 ? ohms : 1.0;
}

void fake_myrio_unwire_all(void) { memset(fk.wiring, 0, sizeof fk.wiring); }

static uint16_t current(int i)
{
    int b = bank_of_input(i);
    if (b >= 0) {
        int c = b / 2, base = (b % 2) * 8;
        uint8_t level = 0;
        for (int bit = 0; bit < 8; ++bit) {
            double duty, volts;
            if (!pin_exists(c, base + bit)) continue;
            (void)pin_state(c, base + bit, &duty, &volts);
            if (volts >= THRESHOLD) level = (uint8_t)(level | (1u << bit));
        }
        return level;
    }
    return fk.reg[i];
}

uint16_t fake_myrio_reg(uint32_t reg)
{
    int i = index_of(reg);
    return i < 0 ? 0xFFFF : current(i);
}

void fake_myrio_set_power_on(uint32_t reg, uint16_t value)
{
    int i = index_of(reg);
    if (i >= 0) fk.power_on[i] = value;
}

const char *fake_myrio_reg_name(uint32_t reg)
{
    int i = index_of(reg);
    return i < 0 ? "(not a register)" : reg_names[i];
}

size_t fake_myrio_trace_count(void) { return fk.n_trace; }
const fake_myrio_event *fake_myrio_trace(size_t i) { return i < fk.n_trace ? &fk.trace[i] : NULL; }
size_t fake_myrio_trace_dropped(void) { return fk.dropped; }
void fake_myrio_trace_clear(void) { fk.n_trace = 0; fk.dropped = 0; }
size_t fake_myrio_width_errors(void) { return fk.width_errors; }
size_t fake_myrio_silent_failures(void) { return fk.silent_failures; }

size_t fake_myrio_find(size_t from, fake_myrio_op op, uint32_t reg)
{
    for (size_t i = from; i < fk.n_trace; ++i)
        if (fk.trace[i].op == op && (reg == 0 || fk.trace[i].reg == reg)) return i;
    return (size_t)-1;
}

size_t fake_myrio_count(fake_myrio_op op, uint32_t reg)
{
    size_t n = 0;
    for (size_t i = 0; i < fk.n_trace; ++i)
        if (fk.trace[i].op == op && (reg == 0 || fk.trace[i].reg == reg)) ++n;
    return n;
}

void fake_myrio_set_raw(uint32_t val_reg, uint16_t raw)
{
    int i = index_of(val_reg);
    if (i >= 0) fk.reg[i] = raw;
}

void fake_myrio_set_volts(uint32_t val_reg, double volts)
{
    int is_c = val_reg == AIC_0VAL || val_reg == AIC_1VAL;
    double w = (is_c ? FAKE_MSP_WGHT : FAKE_MXP_WGHT) / 1e9;
    double counts = floor(volts / w + 0.5);
    if (is_c) {
        counts = counts < -2048 ? -2048 : counts > 2047 ? 2047 : counts;
        fake_myrio_set_raw(val_reg, (uint16_t)(int16_t)counts);
    } else {
        counts = counts < 0 ? 0 : counts > 4095 ? 4095 : counts;
        fake_myrio_set_raw(val_reg, (uint16_t)counts);
    }
}

void fake_myrio_set_input(uint32_t in_reg, int bit, int level)
{
    int b = bank_of_input(index_of(in_reg));
    if (b < 0 || bit < 0 || bit > 7) return;
    fake_myrio_wire(b / 2, (b % 2) * 8 + bit, level ? FAKE_WIRE_HIGH : FAKE_WIRE_LOW, 0.0);
}

void fake_myrio_short_pin(uint32_t in_reg, int bit, int level)
{
    int i = index_of(in_reg);
    if (i < 0 || bit < 0 || bit > 7) return;
    if (level < 0) {
        fk.short_mask[i] &= (uint8_t)~(1u << bit);
        return;
    }
    fk.short_mask[i] |= (uint8_t)(1u << bit);
    if (level) fk.short_level[i] |= (uint8_t)(1u << bit);
    else fk.short_level[i] &= (uint8_t)~(1u << bit);
}

void fake_myrio_fail_open_at(fake_myrio_open_stage stage, NiFpga_Status status)
{
    fk.fail_stage = stage;
    fk.open_failure = status;
}

void fake_myrio_fail_open(NiFpga_Status status) { fake_myrio_fail_open_at(FAKE_OPEN_BITFILE, status); }

void fake_myrio_fail(uint32_t reg, int kinds, int count)
{
    int i = index_of(reg);
    if (i < 0) return;
    fk.fail_kinds[i] = kinds;
    fk.fail_count[i] = count;
    fk.fail_status[i] = NiFpga_Status_CommunicationTimeout;
}

void fake_myrio_fail_status(uint32_t reg, int kinds, int count, NiFpga_Status status)
{
    int i = index_of(reg);
    fake_myrio_fail(reg, kinds, count);
    if (i >= 0) fk.fail_status[i] = status;
}

void fake_myrio_stick(uint32_t reg, int stuck)
{
    int i = index_of(reg);
    if (i >= 0) fk.stuck[i] = stuck;
}

/* ---- NI's session functions ---------------------------------------------- */

/* every control back to its reset value (the world's inputs stay) */
static void reset_fpga(void)
{
    for (int i = 1; i < NREG; ++i)
        if (!is_indicator(i)) fk.reg[i] = fk.power_on[i];
}

/* one step of MyRio_Open: the injected status, if this is its stage */
static NiFpga_Status step(fake_myrio_open_stage stage)
{
    return fk.fail_stage == stage ? fk.open_failure : NiFpga_Status_Success;
}

NiFpga_Status MyRio_Open(void)
{
    NiFpga_Status s = NiFpga_Status_Success;
    int done = 0;
    /* NiFpga_Initialize; NiFpga_Open (bitfile read -63101, signature -63106,
     * FPGA busy -61141 / -61200 come from here); Reset; Run; SYSRDY within 5 s.
     * A failed step is not done; a warning's step is; either way MyRio_Open
     * returns there (MyRio_IsNotSuccess), a session left open. */
    for (int st = FAKE_OPEN_INITIALIZE; st <= FAKE_OPEN_SYSRDY && !done; ++st) {
        NiFpga_Status r = step((fake_myrio_open_stage)st);
        if (st == FAKE_OPEN_SYSRDY && fk.fail_stage == FAKE_OPEN_SYSRDY && r == 0)
            r = SYSRDY_TIMEOUT_STATUS;
        if (NiFpga_IsNotError(r)) {
            if (st == FAKE_OPEN_BITFILE) {
                fk.session = 1;
                myrio_session = 1;
            } else if (st == FAKE_OPEN_RESET) {
                reset_fpga();
            } else if (st == FAKE_OPEN_RUN) {
                fk.running = 1;
            }
        }
        NiFpga_MergeStatus(&s, r);
        if (MyRio_IsNotSuccess(s)) done = 1;
    }
    fk.fail_stage = 0;
    fk.open_failure = NiFpga_Status_Success;
    fk.open = !MyRio_IsNotSuccess(s);
    record(FAKE_OP_OPEN, 0, 0, s);
    return s;
}

NiFpga_Status MyRio_Close(void)
{
    /* NiFpga_Close(session, 0) resets the FPGA: every control to its reset
     * value, every pin an input at its pulls (hardware.md); NiFpga_Finalize */
    NiFpga_Status s = fk.session ? NiFpga_Status_Success : NiFpga_Status_InvalidSession;
    if (fk.session) reset_fpga();
    fk.open = 0;
    fk.session = 0;
    fk.running = 0;
    myrio_session = 0;
    record(FAKE_OP_CLOSE, 0, 0, s);
    return s;
}

/* ---- NiFpga register access ---------------------------------------------- */

static NiFpga_Status check_access(NiFpga_Session session, uint32_t reg, int kind, int width)
{
    int i = index_of(reg);
    if (!fk.session || session != myrio_session || session == 0) return NiFpga_Status_InvalidSession;
    if (i < 0) return NiFpga_Status_ResourceNotFound;
    if (reg_width[i] != width) {
        ++fk.width_errors;
        return NiFpga_Status_InvalidParameter;
    }
    if (kind == FAKE_WRITE && is_indicator(i)) {
        ++fk.refused_writes;
        return INDICATOR_WRITE_STATUS;
    }
    if ((fk.fail_kinds[i] & kind) && fk.fail_count[i] != 0) {
        if (fk.fail_count[i] > 0) --fk.fail_count[i];
        return fk.fail_status[i];
    }
    return NiFpga_Status_Success;
}

static void store(uint32_t reg, uint16_t value)
{
    int i = index_of(reg);
    if (i < 0 || fk.stuck[i] || is_indicator(i)) return;
    fk.reg[i] = value;
}

NiFpga_Status NiFpga_ReadU8(NiFpga_Session session, uint32_t indicator, uint8_t *value)
{
    NiFpga_Status s = check_access(session, indicator, FAKE_READ, 8);
    if (value == NULL) s = NiFpga_Status_InvalidParameter;
    if (!NiFpga_IsError(s)) *value = (uint8_t)current(index_of(indicator));
    record(FAKE_OP_READ_U8, indicator, NiFpga_IsError(s) ? 0u : *value, s);
    return s;
}

NiFpga_Status NiFpga_WriteU8(NiFpga_Session session, uint32_t control, uint8_t value)
{
    NiFpga_Status s = check_access(session, control, FAKE_WRITE, 8);
    if (!NiFpga_IsError(s)) store(control, value);
    record(FAKE_OP_WRITE_U8, control, value, s);
    return s;
}

NiFpga_Status NiFpga_ReadU16(NiFpga_Session session, uint32_t indicator, uint16_t *value)
{
    NiFpga_Status s = check_access(session, indicator, FAKE_READ, 16);
    if (value == NULL) s = NiFpga_Status_InvalidParameter;
    if (!NiFpga_IsError(s)) *value = current(index_of(indicator));
    record(FAKE_OP_READ_U16, indicator, NiFpga_IsError(s) ? 0u : *value, s);
    return s;
}

NiFpga_Status NiFpga_WriteU16(NiFpga_Session session, uint32_t control, uint16_t value)
{
    NiFpga_Status s = check_access(session, control, FAKE_WRITE, 16);
    if (!NiFpga_IsError(s)) store(control, value);
    record(FAKE_OP_WRITE_U16, control, value, s);
    return s;
}

/* ---- NI's device functions (void: a failure is only counted) --------------
 * As NI's: each returns at the first status that is not 0 (MyRio_ReturnIfNotSuccess:
 * a warning stops it too). */

static void lost(NiFpga_Status s)
{
    if (MyRio_IsNotSuccess(s)) ++fk.silent_failures;
}

void Pwm_Configure(MyRio_Pwm *channel, Pwm_ConfigureMask mask, Pwm_ConfigureSettings settings)
{
    uint8_t v = 0;
    record(FAKE_OP_PWM_CONFIGURE, channel->cnfg, (uint32_t)mask << 8 | (uint32_t)settings, 0);
    NiFpga_Status s = NiFpga_ReadU8(myrio_session, channel->cnfg, &v);
    if (MyRio_IsNotSuccess(s)) {
        lost(s);
        return;
    }
    v = (uint8_t)((v & (uint8_t)~mask) | settings);      /* as NI's: settings not masked */
    NiFpga_MergeStatus(&s, NiFpga_WriteU8(myrio_session, channel->cnfg, v));
    lost(s);
}

void Pwm_ClockSelect(MyRio_Pwm *channel, Pwm_ClockDivider divider)
{
    record(FAKE_OP_PWM_CLOCK_SELECT, channel->cs, (uint32_t)divider, 0);
    lost(NiFpga_WriteU8(myrio_session, channel->cs, (uint8_t)divider));
}

void Pwm_CounterMaximum(MyRio_Pwm *channel, uint16_t counterMax)
{
    record(FAKE_OP_PWM_COUNTER_MAXIMUM, channel->max, counterMax, 0);
    lost(NiFpga_WriteU16(myrio_session, channel->max, counterMax));
}

void Pwm_CounterCompare(MyRio_Pwm *channel, uint16_t counterCompare)
{
    record(FAKE_OP_PWM_COUNTER_COMPARE, channel->cmp, counterCompare, 0);
    lost(NiFpga_WriteU16(myrio_session, channel->cmp, counterCompare));
}

void Dio_WriteBit(MyRio_Dio *channel, NiFpga_Bool value)
{
    uint8_t out = 0, dir = 0;
    record(FAKE_OP_DIO_WRITE_BIT, channel->out, (uint32_t)channel->bit << 8 | value, 0);
    NiFpga_Status s = NiFpga_ReadU8(myrio_session, channel->out, &out);
    if (!MyRio_IsNotSuccess(s)) s = NiFpga_ReadU8(myrio_session, channel->dir, &dir);
    if (MyRio_IsNotSuccess(s)) {
        lost(s);
        return;
    }
    out = (uint8_t)((out & ~(1u << channel->bit)) | ((value ? 1u : 0u) << channel->bit));
    dir = (uint8_t)(dir | (1u << channel->bit));
    s = NiFpga_WriteU8(myrio_session, channel->out, out);
    if (!MyRio_IsNotSuccess(s)) s = NiFpga_WriteU8(myrio_session, channel->dir, dir);
    lost(s);
}

NiFpga_Bool Dio_ReadBit(MyRio_Dio *channel)
{
    uint8_t dir = 0, in = 0;
    record(FAKE_OP_DIO_READ_BIT, channel->in, channel->bit, 0);
    NiFpga_Status s = NiFpga_ReadU8(myrio_session, channel->dir, &dir);
    if (!MyRio_IsNotSuccess(s))
        s = NiFpga_WriteU8(myrio_session, channel->dir, (uint8_t)(dir & ~(1u << channel->bit)));
    if (!MyRio_IsNotSuccess(s)) s = NiFpga_ReadU8(myrio_session, channel->in, &in);
    if (MyRio_IsNotSuccess(s)) {
        lost(s);
        return NiFpga_False;
    }
    return (in >> channel->bit) & 1u ? NiFpga_True : NiFpga_False;
}

double Aio_Read(MyRio_Aio *channel)
{
    uint16_t raw = 0;
    record(FAKE_OP_AIO_READ, channel->val, 0, 0);
    NiFpga_Status s = NiFpga_ReadU16(myrio_session, channel->val, &raw);
    if (MyRio_IsNotSuccess(s)) {
        lost(s);
        return 0.0;      /* as NI's: a failed read looks like 0 V */
    }
    return (channel->is_signed ? (double)(int16_t)raw : (double)raw) * channel->scale_weight
           + channel->scale_offset;
}

void Aio_Scaling(MyRio_Aio *channel)
{
    record(FAKE_OP_AIO_SCALING, channel->val, channel->wght, 0);
    channel->scale_weight = channel->wght / 1000000000.0;
    channel->scale_offset = (int32_t)channel->ofst / 1000000000.0;
}
