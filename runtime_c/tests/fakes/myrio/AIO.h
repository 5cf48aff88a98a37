/* FAKE of NI's AIO.h (C Support for myRIO), for tests only; bodies in
 * fake_myrio.c. */
#ifndef FAKE_AIO_H
#define FAKE_AIO_H

#include "MyRio.h"

typedef struct {
    uint32_t val;
    uint32_t wght;
    uint32_t ofst;
    uint32_t set;
    NiFpga_Bool is_signed;
    double scale_weight;
    double scale_offset;
} MyRio_Aio;

double Aio_Read(MyRio_Aio *channel);
void Aio_Scaling(MyRio_Aio *channel);

#endif /* FAKE_AIO_H */
