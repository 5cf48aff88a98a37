/* FAKE of the register names of NI's MyRio1900.h (default FPGA personality),
 * for tests only: the names the myrio backend uses, with this fake's own
 * register numbers (NI's real header maps them to the personality's
 * addresses). Analog scaling constants in nanovolts per count and nanovolts,
 * as NI's Aio_Scaling reads them: MXP 0-5 V over 12 bits, MSP C +-10 V. */
#ifndef FAKE_MYRIO1900_H
#define FAKE_MYRIO1900_H

#define FAKE_MYRIO_REGISTERS(X) \
    X(SYSSELECTA, 8) X(SYSSELECTB, 8) X(SYSSELECTC, 8) \
    X(PWMA_0CNFG, 8) X(PWMA_0CS, 8) X(PWMA_0MAX, 16) X(PWMA_0CMP, 16) X(PWMA_0CNTR, 16) \
    X(PWMA_1CNFG, 8) X(PWMA_1CS, 8) X(PWMA_1MAX, 16) X(PWMA_1CMP, 16) X(PWMA_1CNTR, 16) \
    X(PWMA_2CNFG, 8) X(PWMA_2CS, 8) X(PWMA_2MAX, 16) X(PWMA_2CMP, 16) X(PWMA_2CNTR, 16) \
    X(PWMB_0CNFG, 8) X(PWMB_0CS, 8) X(PWMB_0MAX, 16) X(PWMB_0CMP, 16) X(PWMB_0CNTR, 16) \
    X(PWMB_1CNFG, 8) X(PWMB_1CS, 8) X(PWMB_1MAX, 16) X(PWMB_1CMP, 16) X(PWMB_1CNTR, 16) \
    X(PWMB_2CNFG, 8) X(PWMB_2CS, 8) X(PWMB_2MAX, 16) X(PWMB_2CMP, 16) X(PWMB_2CNTR, 16) \
    X(PWMC_0CNFG, 8) X(PWMC_0CS, 8) X(PWMC_0MAX, 16) X(PWMC_0CMP, 16) X(PWMC_0CNTR, 16) \
    X(PWMC_1CNFG, 8) X(PWMC_1CS, 8) X(PWMC_1MAX, 16) X(PWMC_1CMP, 16) X(PWMC_1CNTR, 16) \
    X(DIOA_70DIR, 8) X(DIOA_70OUT, 8) X(DIOA_70IN, 8) \
    X(DIOA_158DIR, 8) X(DIOA_158OUT, 8) X(DIOA_158IN, 8) \
    X(DIOB_70DIR, 8) X(DIOB_70OUT, 8) X(DIOB_70IN, 8) \
    X(DIOB_158DIR, 8) X(DIOB_158OUT, 8) X(DIOB_158IN, 8) \
    X(DIOC_70DIR, 8) X(DIOC_70OUT, 8) X(DIOC_70IN, 8) \
    X(AIA_0VAL, 16) X(AIA_1VAL, 16) X(AIA_2VAL, 16) X(AIA_3VAL, 16) \
    X(AIB_0VAL, 16) X(AIB_1VAL, 16) X(AIB_2VAL, 16) X(AIB_3VAL, 16) \
    X(AIC_0VAL, 16) X(AIC_1VAL, 16)

#define FAKE_MYRIO_ENUM(name, width) name,
typedef enum {
    FAKE_MYRIO_NO_REGISTER = 0x100,   /* register numbers start above it */
    FAKE_MYRIO_REGISTERS(FAKE_MYRIO_ENUM)
    FAKE_MYRIO_REGISTER_END
} fake_myrio_register;
#undef FAKE_MYRIO_ENUM

#define FAKE_MXP_WGHT 1220703    /* nV per count: 5 V / 4096 */
#define FAKE_MSP_WGHT 4882813    /* nV per count: 20 V / 4096 */
#define AIA_0WGHT FAKE_MXP_WGHT
#define AIA_1WGHT FAKE_MXP_WGHT
#define AIA_2WGHT FAKE_MXP_WGHT
#define AIA_3WGHT FAKE_MXP_WGHT
#define AIB_0WGHT FAKE_MXP_WGHT
#define AIB_1WGHT FAKE_MXP_WGHT
#define AIB_2WGHT FAKE_MXP_WGHT
#define AIB_3WGHT FAKE_MXP_WGHT
#define AIC_0WGHT FAKE_MSP_WGHT
#define AIC_1WGHT FAKE_MSP_WGHT
#define AIA_0OFST 0
#define AIA_1OFST 0
#define AIA_2OFST 0
#define AIA_3OFST 0
#define AIB_0OFST 0
#define AIB_1OFST 0
#define AIB_2OFST 0
#define AIB_3OFST 0
#define AIC_0OFST 0
#define AIC_1OFST 0

#endif /* FAKE_MYRIO1900_H */
