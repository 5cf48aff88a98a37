/* FAKE of NI's PWM.h (C Support for myRIO), for tests only: the PWM types
 * and functions with NI's names, enumerator values and signatures (as public
 * copies of NI's PWM.h declare them); bodies in fake_myrio.c. */
#ifndef FAKE_PWM_H
#define FAKE_PWM_H

#include "MyRio.h"

typedef enum {
    Pwm_Invert = 0x01,
    Pwm_Mode = 0x04
} Pwm_ConfigureMask;

typedef enum {
    Pwm_NotInverted = 0x00,
    Pwm_Inverted = 0x01,
    Pwm_Disabled = 0x00,
    Pwm_Enabled = 0x04
} Pwm_ConfigureSettings;

typedef enum {
    Pwm_Off = 0x00,
    Pwm_1x = 0x01,
    Pwm_2x = 0x02,
    Pwm_4x = 0x03,
    Pwm_8x = 0x04,
    Pwm_16x = 0x05,
    Pwm_32x = 0x06,
    Pwm_64x = 0x07
} Pwm_ClockDivider;

typedef struct {
    uint32_t cnfg;
    uint32_t cs;
    uint32_t max;
    uint32_t cmp;
    uint32_t cntr;
} MyRio_Pwm;

void Pwm_Configure(MyRio_Pwm *channel, Pwm_ConfigureMask mask, Pwm_ConfigureSettings settings);
void Pwm_ClockSelect(MyRio_Pwm *channel, Pwm_ClockDivider divider);
void Pwm_CounterMaximum(MyRio_Pwm *channel, uint16_t counterMax);
void Pwm_CounterCompare(MyRio_Pwm *channel, uint16_t counterCompare);

#endif /* FAKE_PWM_H */
