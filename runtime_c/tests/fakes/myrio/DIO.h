/* FAKE of NI's DIO.h (C Support for myRIO, the 2015 layout with separate
 * direction, output and input registers), for tests only; bodies in
 * fake_myrio.c. */
#ifndef FAKE_DIO_H
#define FAKE_DIO_H

#include "MyRio.h"

typedef struct {
    uint32_t dir;
    uint32_t out;
    uint32_t in;
    uint8_t bit;
} MyRio_Dio;

/* makes the channel an output and drives value */
void Dio_WriteBit(MyRio_Dio *channel, NiFpga_Bool value);
/* makes the channel an input and returns its level */
NiFpga_Bool Dio_ReadBit(MyRio_Dio *channel);

#endif /* FAKE_DIO_H */
