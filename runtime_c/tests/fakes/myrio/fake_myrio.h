/* The test side of the fake NI C Support API (fake_myrio.c): the registers
 * the fake holds, the trace of every call and register access, the pins of
 * the connectors and what is wired to them, simulated analog inputs, and
 * injected failures.
 *
 * Registers hold what was last written (PWM, DIO direction/output, SYSSELECT)
 * or what the test set (analog values). Indicators (DIO inputs, AI values,
 * PWM counters) refuse writes. The pins are modelled from the registers as
 * NI's FPGA personality drives them (hardware.md, "NI Linux Real-Time on the
 * myRIO"; NI's PWM.c and DIO.c comments):
 *   - a pin whose SYSSELECT bit hands it to a PWM outputs that PWM: high for
 *     min(CMP, MAX + 1) of every MAX + 1 counts, inverted by CNFG's invert bit,
 *     low while CNFG disables it; a PWM whose bit is clear outputs nothing;
 *   - a pin taken by SPI (MXP bits 0, 1: DIO5-7), the encoder (MXP bit 5:
 *     DIO11, 12; MSP bits 0, 2: DIO0/2, DIO4/6) or I2C (MXP bit 7: DIO14, 15)
 *     is not the DIO's: its DIO output does not reach it;
 *   - otherwise a DIO whose direction bit is 1 drives its output bit;
 *   - an undriven pin sits at what is wired to it against the internal pull:
 *     MXP 40 kOhm up to 3.3 V (DIO14/15: 2.2 kOhm), MSP 40 kOhm down.
 * A DIO bank's input register reads its pins (threshold 1.65 V). MyRio_Open
 * (Reset) and MyRio_Close (NiFpga_Close resets the FPGA) put every control
 * back to its reset value (fake_myrio_set_power_on; default 0): every pin an
 * input, every PWM deselected. The wiring and the analog values are the
 * world's and stay.
 */
#ifndef FAKE_MYRIO_CONTROL_H
#define FAKE_MYRIO_CONTROL_H

#include <stddef.h>
#include <stdint.h>

#include "MyRio.h"

typedef enum {
    FAKE_OP_OPEN = 1, FAKE_OP_CLOSE,
    FAKE_OP_READ_U8, FAKE_OP_WRITE_U8, FAKE_OP_READ_U16, FAKE_OP_WRITE_U16,
    FAKE_OP_PWM_CONFIGURE, FAKE_OP_PWM_CLOCK_SELECT, FAKE_OP_PWM_COUNTER_MAXIMUM,
    FAKE_OP_PWM_COUNTER_COMPARE, FAKE_OP_DIO_WRITE_BIT, FAKE_OP_DIO_READ_BIT,
    FAKE_OP_AIO_READ, FAKE_OP_AIO_SCALING
} fake_myrio_op;

typedef struct {
    fake_myrio_op op;
    uint32_t reg;          /* the register (or a channel's first register) */
    uint32_t value;        /* written or read value; for calls their argument */
    NiFpga_Status status;  /* register accesses: what the access returned */
} fake_myrio_event;

/* access kinds for fake_myrio_fail */
#define FAKE_READ 1
#define FAKE_WRITE 2

void fake_myrio_reset(void);    /* everything back to the start (but the width errors) */
int fake_myrio_is_open(void);

/* registers */
uint16_t fake_myrio_reg(uint32_t reg);           /* current value (0xFFFF: no such register) */
void fake_myrio_set_power_on(uint32_t reg, uint16_t value);
const char *fake_myrio_reg_name(uint32_t reg);

/* trace */
size_t fake_myrio_trace_count(void);
const fake_myrio_event *fake_myrio_trace(size_t i);
size_t fake_myrio_trace_dropped(void);           /* events beyond the trace's capacity */
void fake_myrio_trace_clear(void);
/* index of the first event at or after `from` with this op and register (reg 0:
 * any), or (size_t)-1 */
size_t fake_myrio_find(size_t from, fake_myrio_op op, uint32_t reg);
size_t fake_myrio_count(fake_myrio_op op, uint32_t reg);
/* register accesses of the wrong width (a U8 access to a U16 register ...),
 * counted over the whole run */
size_t fake_myrio_width_errors(void);
/* failures the void NI functions met (NI prints them; the fake counts them) */
size_t fake_myrio_silent_failures(void);

/* simulated inputs */
void fake_myrio_set_volts(uint32_t val_reg, double volts);   /* quantized like the ADC */
void fake_myrio_set_raw(uint32_t val_reg, uint16_t raw);     /* any raw value, e.g. a glitch */
void fake_myrio_set_input(uint32_t in_reg, int bit, int level);
void fake_myrio_short_pin(uint32_t in_reg, int bit, int level);   /* level < 0: no short */

/* the wiring outside the board: connector 0 A, 1 B, 2 C; dio 0-15 (C: 0-7) */
typedef enum {
    FAKE_WIRE_FLOAT = 0,     /* nothing connected: the internal pull decides */
    FAKE_WIRE_LOW,           /* tied to DGND (a closed contact) */
    FAKE_WIRE_HIGH,          /* tied to +3.3 V */
    FAKE_WIRE_PULL_DOWN,     /* a resistor of `ohms` to DGND */
    FAKE_WIRE_PULL_UP        /* a resistor of `ohms` to +3.3 V */
} fake_myrio_wire_kind;
void fake_myrio_wire(int connector, int dio, fake_myrio_wire_kind kind, double ohms);
void fake_myrio_unwire_all(void);
/* the pin as the world sees it: the fraction of time it is high (0..1; a PWM:
 * its duty), its mean voltage, whether the FPGA drives it; -1: no such pin */
double fake_myrio_pin_duty(int connector, int dio);
double fake_myrio_pin_volts(int connector, int dio);
int fake_myrio_pin_driven(int connector, int dio);
/* the modelled output of a PWM channel (connector 0-2, channel 0-2) from its
 * registers alone, selected or not */
double fake_myrio_pwm_duty(int connector, int channel);
int fake_myrio_pwm_pin(int connector, int channel);   /* its DIO number, -1: none */
int fake_myrio_running(void);        /* the personality runs (MyRio_Open completed its Run) */
int fake_myrio_session_open(void);   /* a NiFpga session exists (even if MyRio_Open failed later) */
size_t fake_myrio_refused_writes(void);   /* writes to indicators, refused */

/* failures */
/* NI's MyRio_Open: NiFpga_Initialize, NiFpga_Open (bitfile, NoRun), Reset,
 * Run, wait for SYSRDY; it returns at the first status that is not 0 (a
 * warning too), leaving the session open when NiFpga_Open had opened it.
 * fake_myrio_fail_open_at makes the next MyRio_Open meet `status` at `stage`
 * (a warning: that step is done, then MyRio_Open returns it). */
typedef enum {
    FAKE_OPEN_INITIALIZE = 1, FAKE_OPEN_BITFILE, FAKE_OPEN_RESET, FAKE_OPEN_RUN, FAKE_OPEN_SYSRDY
} fake_myrio_open_stage;
void fake_myrio_fail_open_at(fake_myrio_open_stage stage, NiFpga_Status status);
void fake_myrio_fail_open(NiFpga_Status status);   /* at FAKE_OPEN_BITFILE (NiFpga_Open) */
/* the next `count` accesses of `kinds` (FAKE_READ | FAKE_WRITE) to reg fail
 * with NiFpga_Status_CommunicationTimeout; count < 0: all of them */
void fake_myrio_fail(uint32_t reg, int kinds, int count);
/* as fake_myrio_fail, with another status (a warning > 0: the access is done
 * and returns it) */
void fake_myrio_fail_status(uint32_t reg, int kinds, int count, NiFpga_Status status);
/* writes to reg succeed but leave it unchanged (a stuck register) */
void fake_myrio_stick(uint32_t reg, int stuck);

#endif /* FAKE_MYRIO_CONTROL_H */
