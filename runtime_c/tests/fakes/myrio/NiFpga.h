/* FAKE of NI's FPGA Interface C API (NiFpga.h), for tests only.
 *
 * The names, types and signatures of the subset the myrio backend uses, as
 * NI's C Support for myRIO declares them (checked against public copies of
 * NiFpga.h and of the myRIO examples that call these functions); the bodies
 * are this project's own simulation (fake_myrio.c), not NI's code. Never
 * compiled into the real board program: CMake builds it only for
 * test_board_io_myrio.
 */
#ifndef FAKE_NIFPGA_H
#define FAKE_NIFPGA_H

#include <stddef.h>
#include <stdint.h>

#define NiFpga_Cpp 0

typedef int32_t NiFpga_Status;
typedef uint32_t NiFpga_Session;
typedef uint8_t NiFpga_Bool;

#define NiFpga_False ((NiFpga_Bool)0)
#define NiFpga_True ((NiFpga_Bool)1)

/* the status codes the fake returns (values as NI's NiFpga.h documents them).
 * NI's convention: 0 success, < 0 error, > 0 warning (the operation completed,
 * with something to report). */
#define NiFpga_Status_Success ((NiFpga_Status)0)
#define NiFpga_Status_BitfileReadError ((NiFpga_Status)-63101)
#define NiFpga_Status_SignatureMismatch ((NiFpga_Status)-63106)
#define NiFpga_Status_FpgaBusy ((NiFpga_Status)-61141)
#define NiFpga_Status_FpgaBusyFpgaInterfaceCApi ((NiFpga_Status)-61200)
#define NiFpga_Status_InvalidParameter ((NiFpga_Status)-52005)
#define NiFpga_Status_ResourceNotFound ((NiFpga_Status)-52006)
#define NiFpga_Status_CommunicationTimeout ((NiFpga_Status)-61046)
#define NiFpga_Status_InvalidSession ((NiFpga_Status)-63195)

#define NiFpga_IsError(status) ((status) < NiFpga_Status_Success)
#define NiFpga_IsNotError(status) ((status) >= NiFpga_Status_Success)

/* NI's NiFpga.h semantics: keeps the first error; a warning replaces only a
 * success; returns the merged status (this project's own code) */
static inline NiFpga_Status NiFpga_MergeStatus(NiFpga_Status *status, NiFpga_Status newStatus)
{
    if (status == NULL) return NiFpga_Status_InvalidParameter;
    if (NiFpga_IsNotError(*status) && (*status == NiFpga_Status_Success || NiFpga_IsError(newStatus)))
        *status = newStatus;
    return *status;
}

NiFpga_Status NiFpga_ReadU8(NiFpga_Session session, uint32_t indicator, uint8_t *value);
NiFpga_Status NiFpga_WriteU8(NiFpga_Session session, uint32_t control, uint8_t value);
NiFpga_Status NiFpga_ReadU16(NiFpga_Session session, uint32_t indicator, uint16_t *value);
NiFpga_Status NiFpga_WriteU16(NiFpga_Session session, uint32_t control, uint16_t value);

#endif /* FAKE_NIFPGA_H */
