/* FAKE of NI's MyRio.h (C Support for myRIO), for tests only: the session
 * functions and status macro the myrio backend uses, with NI's names and
 * signatures; the bodies are this project's simulation (fake_myrio.c). */
#ifndef FAKE_MYRIO_H
#define FAKE_MYRIO_H

#include "NiFpga.h"
#include "MyRio1900.h"

/* as NI's MyRio.h: anything but success, warnings included (NI's MyRio_Open
 * and device functions stop at the first status that is not 0) */
#define MyRio_IsNotSuccess(status) ((status) != NiFpga_Status_Success)

/* opens the session on the FPGA personality (NI: initializes NiFpga, opens and
 * runs the bitfile, waits until the system is ready) */
NiFpga_Status MyRio_Open(void);
NiFpga_Status MyRio_Close(void);

#endif /* FAKE_MYRIO_H */
