/* The myrio backend (board/board_io_myrio.c) against the fake of NI's C
 * Support for myRIO (board/fake_myrio/): channel mapping from the generated
 * stewart_board_config.h, SYSSELECT bits, PWM divider / maximum / compare for
 * given duties, direction pins, calibration, the link IMU, the E-stop, the
 * self-test's failure paths, and zero duty (compare 0, IN1 = IN2 = 0) after
 * safe(), close(), a failed open, a refused and a failed write.
 *
 * The fake models the pins as NI's personality drives them (fake_myrio.h):
 * "zero duty" is also checked on the enable pins' modelled output, with the
 * wiring of docs/guides/board.md (10 kOhm pull-downs on the enable lines, the E-stop's
 * normally-closed contact) or without it (an unwired E-stop reads active).
 *
 * Written against the generated configuration, whatever it is; the figures of
 * the shipped [board] (20 kHz: divider 1, maximum 1999, 2000 steps; legs 1-3
 * on MXP A, 4-6 on MXP B) are checked when that is the configuration. */
#include <math.h>
#include <string.h>

#include "check.h"

#include "board_io_myrio.h"
#include "PWM.h"
#include "fake_myrio.h"
#include "stewart_board_config.h"
#include "stewart_params.h"

/* the fake's registers by connector and channel (this test's own table) */
static const uint32_t SYSSELECT[3] = {SYSSELECTA, SYSSELECTB, SYSSELECTC};
static const uint32_t PWM_CNFG[3][3] = {{PWMA_0CNFG, PWMA_1CNFG, PWMA_2CNFG},
                                        {PWMB_0CNFG, PWMB_1CNFG, PWMB_2CNFG},
                                        {PWMC_0CNFG, PWMC_1CNFG, 0}};
static const uint32_t PWM_CS[3][3] = {{PWMA_0CS, PWMA_1CS, PWMA_2CS}, {PWMB_0CS, PWMB_1CS, PWMB_2CS},
                                      {PWMC_0CS, PWMC_1CS, 0}};
static const uint32_t PWM_MAX[3][3] = {{PWMA_0MAX, PWMA_1MAX, PWMA_2MAX},
                                       {PWMB_0MAX, PWMB_1MAX, PWMB_2MAX}, {PWMC_0MAX, PWMC_1MAX, 0}};
static const uint32_t PWM_CMP[3][3] = {{PWMA_0CMP, PWMA_1CMP, PWMA_2CMP},
                                       {PWMB_0CMP, PWMB_1CMP, PWMB_2CMP}, {PWMC_0CMP, PWMC_1CMP, 0}};
static const uint32_t AI_VAL[3][4] = {{AIA_0VAL, AIA_1VAL, AIA_2VAL, AIA_3VAL},
                                      {AIB_0VAL, AIB_1VAL, AIB_2VAL, AIB_3VAL},
                                      {AIC_0VAL, AIC_1VAL, 0, 0}};
static const double AI_WEIGHT[3] = {FAKE_MXP_WGHT / 1e9, FAKE_MXP_WGHT / 1e9, FAKE_MSP_WGHT / 1e9};

static uint32_t dio_reg(int connector, int dio, int which)   /* which: 0 dir, 1 out, 2 in */
{
    static const uint32_t banks[5][3] = {
        {DIOA_70DIR, DIOA_70OUT, DIOA_70IN}, {DIOA_158DIR, DIOA_158OUT, DIOA_158IN},
        {DIOB_70DIR, DIOB_70OUT, DIOB_70IN}, {DIOB_158DIR, DIOB_158OUT, DIOB_158IN},
        {DIOC_70DIR, DIOC_70OUT, DIOC_70IN}};
    return banks[connector * 2 + (dio >= 8)][which];
}

static uint32_t cmp_reg(int leg) { return PWM_CMP[STEWART_BOARD_PWM_CONNECTOR[leg]][STEWART_BOARD_PWM_CHANNEL[leg]]; }
static uint32_t pot_reg(int leg) { return AI_VAL[STEWART_BOARD_POT_CONNECTOR[leg]][STEWART_BOARD_POT_CHANNEL[leg]]; }

static int pin_level(int connector, int dio) { return (fake_myrio_reg(dio_reg(connector, dio, 2)) >> (dio % 8)) & 1; }
static int pin_is_output(int connector, int dio) { return (fake_myrio_reg(dio_reg(connector, dio, 0)) >> (dio % 8)) & 1; }
static int in1(int leg) { return pin_level(STEWART_BOARD_IN1_CONNECTOR[leg], STEWART_BOARD_IN1_DIO[leg]); }
static int in2(int leg) { return pin_level(STEWART_BOARD_IN2_CONNECTOR[leg], STEWART_BOARD_IN2_DIO[leg]); }

/* the enable pin of a leg (its PWM's DIO) and its modelled output */
static int en_dio(int leg) { return fake_myrio_pwm_pin(STEWART_BOARD_PWM_CONNECTOR[leg], STEWART_BOARD_PWM_CHANNEL[leg]); }
static double en_duty(int leg) { return fake_myrio_pin_duty(STEWART_BOARD_PWM_CONNECTOR[leg], en_dio(leg)); }

/* every leg's enable pin low all the time: no leg driven, whatever the registers say */
static int legs_off(void)
{
    int ok = 1;
    for (int i = 0; i < 6; ++i) ok &= en_duty(i) == 0.0;
    return ok;
}

static uint16_t expected_cmp(double duty) { return (uint16_t)floor(fabs(duty) * STEWART_BOARD_PWM_STEPS + 0.5); }

/* every leg at compare 0 with both direction pins low (outputs), the enable pins low */
static int at_zero_duty(void)
{
    int ok = legs_off();
    for (int i = 0; i < 6; ++i) {
        ok &= fake_myrio_reg(cmp_reg(i)) == 0;
        ok &= in1(i) == 0 && in2(i) == 0;
        ok &= pin_is_output(STEWART_BOARD_IN1_CONNECTOR[i], STEWART_BOARD_IN1_DIO[i]);
        ok &= pin_is_output(STEWART_BOARD_IN2_CONNECTOR[i], STEWART_BOARD_IN2_DIO[i]);
    }
    return ok;
}

/* after a failed open: no compare above 0, no direction pin driven high
 * (pins not yet configured stay inputs) */
static int nothing_driven(void)
{
    int ok = 1;
    for (int i = 0; i < 6; ++i) {
        int c1 = STEWART_BOARD_IN1_CONNECTOR[i], d1 = STEWART_BOARD_IN1_DIO[i];
        int c2 = STEWART_BOARD_IN2_CONNECTOR[i], d2 = STEWART_BOARD_IN2_DIO[i];
        ok &= fake_myrio_reg(cmp_reg(i)) == 0;
        ok &= !((fake_myrio_reg(dio_reg(c1, d1, 1)) >> (d1 % 8)) & 1);
        ok &= !((fake_myrio_reg(dio_reg(c2, d2, 1)) >> (d2 % 8)) & 1);
    }
    return ok;
}

/* docs/guides/board.md's wiring of the enable lines: 10 kOhm to GND */
static void wire_enable_pull_downs(void)
{
    for (int i = 0; i < 6; ++i)
        fake_myrio_wire(STEWART_BOARD_PWM_CONNECTOR[i], en_dio(i), FAKE_WIRE_PULL_DOWN, 10e3);
}

/* a fresh fake with the legs at a plausible 0.33 m, the enable lines pulled
 * down and the E-stop released (its contact closed) */
static void world(void)
{
    fake_myrio_reset();
    wire_enable_pull_downs();
    for (int i = 0; i < 6; ++i)
        fake_myrio_set_volts(pot_reg(i), STEWART_BOARD_POT_OFFSET[i] + STEWART_BOARD_POT_GAIN[i] * (0.33 + 0.01 * i));
#if STEWART_BOARD_ESTOP_PRESENT
    fake_myrio_set_input(dio_reg(STEWART_BOARD_ESTOP_CONNECTOR, STEWART_BOARD_ESTOP_DIO, 2),
                         STEWART_BOARD_ESTOP_DIO % 8, !STEWART_BOARD_ESTOP_ACTIVE_HIGH);
#endif
}

static board_io io;

static int open_fresh(void)
{
    world();
    if (board_io_myrio_init(&io) != BOARD_IO_OK) return -1;
    return io.open(&io);
}

static int write_duties(const double d[6])
{
    board_command cmd;
    memset(&cmd, 0, sizeof cmd);
    cmd.driven = 1;
    for (int i = 0; i < 6; ++i) cmd.duty[i] = d[i];
    return io.write(&io, &cmd);
}

static void test_open_maps_the_generated_channels(void)
{
    world();
    fake_myrio_set_power_on(SYSSELECTA, 0x40);   /* a bit that is not ours (nor takes our pins) stays */
    CHECK_STATUS(board_io_myrio_init(&io), BOARD_IO_OK);
    CHECK(strcmp(io.name, "myrio") == 0);
    CHECK_STATUS(io.open(&io), BOARD_IO_OK);
    CHECK(fake_myrio_is_open());
    uint8_t mask[3] = {0, 0, 0};
    for (int i = 0; i < 6; ++i) {
        int c = STEWART_BOARD_PWM_CONNECTOR[i], k = STEWART_BOARD_PWM_CHANNEL[i];
        CHECK(fake_myrio_reg(PWM_CNFG[c][k]) == (Pwm_Enabled | Pwm_NotInverted));
        CHECK(fake_myrio_reg(PWM_CS[c][k]) == STEWART_BOARD_PWM_CLOCK_SELECT);
        CHECK(fake_myrio_reg(PWM_MAX[c][k]) == STEWART_BOARD_PWM_COUNTER_MAX);
        CHECK(fake_myrio_reg(PWM_CMP[c][k]) == 0);
        mask[c] = (uint8_t)(mask[c] | (1u << STEWART_BOARD_PWM_SYSSELECT_BIT[i]));
        /* the output routed to its pin only after its compare was 0 */
        size_t zero = fake_myrio_find(0, FAKE_OP_PWM_COUNTER_COMPARE, PWM_CMP[c][k]);
        size_t route = fake_myrio_find(0, FAKE_OP_WRITE_U8, SYSSELECT[c]);
        CHECK(zero != (size_t)-1 && route != (size_t)-1 && zero < route);
    }
    CHECK(at_zero_duty());
    CHECK(fake_myrio_reg(SYSSELECTA) == (mask[0] | 0x40));
    CHECK(fake_myrio_reg(SYSSELECTB) == mask[1]);
    CHECK(fake_myrio_reg(SYSSELECTC) == mask[2]);
    /* the PWM channels not configured are untouched */
    for (int c = 0; c < 3; ++c)
        for (int k = 0; k < (c == 2 ? 2 : 3); ++k) {
            int used = 0;
            for (int i = 0; i < 6; ++i)
                used |= STEWART_BOARD_PWM_CONNECTOR[i] == c && STEWART_BOARD_PWM_CHANNEL[i] == k;
            if (!used) CHECK(fake_myrio_count(FAKE_OP_WRITE_U8, PWM_CNFG[c][k]) == 0);
        }
#if STEWART_BOARD_ESTOP_PRESENT
    CHECK(!pin_is_output(STEWART_BOARD_ESTOP_CONNECTOR, STEWART_BOARD_ESTOP_DIO));
#endif
    if (STEWART_BOARD_PWM_STEPS == 2000 && STEWART_BOARD_PWM_CONNECTOR[0] == 0 &&
        STEWART_BOARD_PWM_CONNECTOR[5] == 1) {   /* the shipped [board] */
        CHECK(STEWART_BOARD_PWM_DIVIDER == 1 && STEWART_BOARD_PWM_CLOCK_SELECT == Pwm_1x);
        CHECK(fake_myrio_reg(PWMA_0MAX) == 1999 && fake_myrio_reg(PWMB_2MAX) == 1999);
        CHECK(fake_myrio_reg(SYSSELECTA) == (0x1C | 0x40));    /* PWM0..2: bits 2, 3, 4 */
        CHECK(fake_myrio_reg(SYSSELECTB) == 0x1C);
        CHECK(fake_myrio_reg(SYSSELECTC) == 0);
        CHECK(STEWART_BOARD_PWM_FREQUENCY_ACHIEVED == 20000.0);
    }
    CHECK_STATUS(io.open(&io), BOARD_IO_ERR_STATE);            /* already open */
    CHECK_STATUS(board_io_myrio_init(&io), BOARD_IO_ERR_STATE);
    io.close(&io);
    CHECK(!fake_myrio_is_open());
    CHECK(strcmp(STEWART_BOARD_PARAMS_SHA256, STEWART_PARAMS_SHA256) == 0);
}

static void test_duties_to_compare_values_and_pins(void)
{
    CHECK_STATUS(open_fresh(), BOARD_IO_OK);
    const double d[6] = {0.25, 0.5, -0.75, 1.0, -1.0, 0.0};
    CHECK_STATUS(write_duties(d), BOARD_IO_OK);
    for (int i = 0; i < 6; ++i) {
        CHECK(fake_myrio_reg(cmp_reg(i)) == expected_cmp(d[i]));
        CHECK(in1(i) == (d[i] > 0));
        CHECK(in2(i) == (d[i] < 0));
    }
    if (STEWART_BOARD_PWM_STEPS == 2000) {
        CHECK(fake_myrio_reg(cmp_reg(0)) == 500 && fake_myrio_reg(cmp_reg(1)) == 1000);
        CHECK(fake_myrio_reg(cmp_reg(2)) == 1500 && fake_myrio_reg(cmp_reg(3)) == 2000);
        CHECK(fake_myrio_reg(cmp_reg(4)) == 2000 && fake_myrio_reg(cmp_reg(5)) == 0);
    }
    /* rounded to the nearest step */
    const double steps[6] = {0.7 / STEWART_BOARD_PWM_STEPS, 1.3 / STEWART_BOARD_PWM_STEPS,
                             -2.6 / STEWART_BOARD_PWM_STEPS, 0.5 + 0.4 / STEWART_BOARD_PWM_STEPS,
                             -0.5 + 0.6 / STEWART_BOARD_PWM_STEPS, 1.0 - 0.3 / STEWART_BOARD_PWM_STEPS};
    const unsigned half = STEWART_BOARD_PWM_STEPS / 2;
    const unsigned want[6] = {1, 1, 3, half + (STEWART_BOARD_PWM_STEPS % 2 ? 1 : 0),
                              half - (STEWART_BOARD_PWM_STEPS % 2 ? 0 : 1), STEWART_BOARD_PWM_STEPS};
    CHECK_STATUS(write_duties(steps), BOARD_IO_OK);
    for (int i = 0; i < 6; ++i) CHECK(fake_myrio_reg(cmp_reg(i)) == want[i]);
    CHECK(in2(2) == 1 && in1(3) == 1 && in2(4) == 1);
    /* a duty below half a step is 0: both pins low */
    const double tiny[6] = {0.1 / STEWART_BOARD_PWM_STEPS, -0.1 / STEWART_BOARD_PWM_STEPS, -0.0, 0, 0, 0};
    CHECK_STATUS(write_duties(tiny), BOARD_IO_OK);
    CHECK(at_zero_duty());
    /* a reversal: the enable goes to 0 before the pins change, the new duty after */
    const double fwd[6] = {0.4, 0.4, 0.4, 0.4, 0.4, 0.4};
    const double rev[6] = {-0.4, 0.4, 0.4, 0.4, 0.4, 0.4};
    CHECK_STATUS(write_duties(fwd), BOARD_IO_OK);
    fake_myrio_trace_clear();
    CHECK_STATUS(write_duties(rev), BOARD_IO_OK);
    uint32_t out1 = dio_reg(STEWART_BOARD_IN1_CONNECTOR[0], STEWART_BOARD_IN1_DIO[0], 1);
    size_t zero = fake_myrio_find(0, FAKE_OP_WRITE_U16, cmp_reg(0));
    size_t pins = fake_myrio_find(0, FAKE_OP_WRITE_U8, out1);
    CHECK(zero != (size_t)-1 && fake_myrio_trace(zero)->value == 0);
    CHECK(pins != (size_t)-1 && zero < pins);
    size_t again = fake_myrio_find(pins, FAKE_OP_WRITE_U16, cmp_reg(0));
    CHECK(again != (size_t)-1 && fake_myrio_trace(again)->value == expected_cmp(0.4));
    CHECK(in1(0) == 0 && in2(0) == 1 && in1(1) == 1 && in2(1) == 0);
    /* the legs that keep their direction see no zero in between */
    CHECK(fake_myrio_count(FAKE_OP_WRITE_U16, cmp_reg(1)) == 1);
    /* the loop path writes registers directly (a status each), no NI device call */
    CHECK(fake_myrio_count(FAKE_OP_DIO_WRITE_BIT, 0) == 0);
    CHECK(fake_myrio_count(FAKE_OP_PWM_COUNTER_COMPARE, 0) == 0);
    io.close(&io);
    CHECK(legs_off());
}

static void test_garbage_is_refused_with_zero_duty(void)
{
    const double good[6] = {0.3, -0.3, 0.3, -0.3, 0.3, -0.3};
    const double bad[][6] = {{NAN, 0, 0, 0, 0, 0}, {0, 0, 2.0, 0, 0, 0}, {0, 0, 0, 0, 0, -1.5},
                             {0, INFINITY, 0, 0, 0, 0}, {0, 0, 0, 1.0000001, 0, 0}};
    CHECK_STATUS(open_fresh(), BOARD_IO_OK);
    for (size_t k = 0; k < sizeof bad / sizeof bad[0]; ++k) {
        CHECK_STATUS(write_duties(good), BOARD_IO_OK);
        CHECK(!at_zero_duty());
        CHECK_STATUS(write_duties(bad[k]), BOARD_IO_ERR_ARGUMENT);
        CHECK(at_zero_duty());
    }
    board_command forces;
    memset(&forces, 0, sizeof forces);          /* force commands: not for real legs */
    CHECK_STATUS(write_duties(good), BOARD_IO_OK);
    CHECK_STATUS(io.write(&io, &forces), BOARD_IO_ERR_ARGUMENT);
    CHECK(at_zero_duty());
    CHECK_STATUS(write_duties(good), BOARD_IO_OK);
    CHECK_STATUS(io.write(&io, NULL), BOARD_IO_ERR_ARGUMENT);
    CHECK(at_zero_duty());
    io.close(&io);
}

static void test_calibration_volts_to_metres(void)
{
    board_sensors s;
    CHECK_STATUS(open_fresh(), BOARD_IO_OK);
    for (int i = 0; i < 6; ++i) {
        int c = STEWART_BOARD_POT_CONNECTOR[i];
        uint16_t raw = (uint16_t)(c == 2 ? 700 + 100 * i : 1000 + 300 * i);
        fake_myrio_set_raw(pot_reg(i), raw);
    }
    CHECK_STATUS(io.read(&io, &s), BOARD_IO_OK);
    for (int i = 0; i < 6; ++i) {
        int c = STEWART_BOARD_POT_CONNECTOR[i];
        double raw = c == 2 ? 700 + 100 * i : 1000 + 300 * i;
        double v = raw * AI_WEIGHT[c];
        CHECK(s.channel_ok[i] == 1);
        CHECK_NEAR(s.y[i], (v - STEWART_BOARD_POT_OFFSET[i]) / STEWART_BOARD_POT_GAIN[i], 1e-12);
    }
    /* volts set through the fake's 12-bit ADC: within half a count */
    for (int i = 0; i < 6; ++i)
        fake_myrio_set_volts(pot_reg(i), STEWART_BOARD_POT_OFFSET[i] + STEWART_BOARD_POT_GAIN[i] * 0.3284);
    CHECK_STATUS(io.read(&io, &s), BOARD_IO_OK);
    for (int i = 0; i < 6; ++i)
        CHECK_NEAR(s.y[i], 0.3284, 0.5 * AI_WEIGHT[STEWART_BOARD_POT_CONNECTOR[i]] / fabs(STEWART_BOARD_POT_GAIN[i]) + 1e-12);
    if (STEWART_BOARD_POT_GAIN[0] == 25.0 && STEWART_BOARD_POT_OFFSET[0] == -6.75 &&
        STEWART_BOARD_POT_CONNECTOR[0] != 2) {
        fake_myrio_set_raw(pot_reg(0), 0);           /* 0 V: legs.min_length */
        fake_myrio_set_raw(pot_reg(1), 2048);        /* 2.5 V: mid-stroke */
        CHECK_STATUS(io.read(&io, &s), BOARD_IO_OK);
        CHECK_NEAR(s.y[0], 0.27, 1e-12);
        CHECK_NEAR(s.y[1], 0.27 + 2048 * (FAKE_MXP_WGHT / 1e9) / 25.0, 1e-12);
    }
    /* a failed read: that channel only is NaN, the read still succeeds */
    fake_myrio_fail(pot_reg(2), FAKE_READ, 1);
    CHECK_STATUS(io.read(&io, &s), BOARD_IO_OK);
    CHECK(isnan(s.y[2]) && s.channel_ok[2] == 0);
    CHECK(s.channel_ok[1] == 1 && s.channel_ok[3] == 1);
    CHECK_STATUS(io.read(&io, &s), BOARD_IO_OK);
    CHECK(s.channel_ok[2] == 1);
    /* a garbage raw value (far outside the input's range) is not a reading */
    fake_myrio_set_raw(pot_reg(4), STEWART_BOARD_POT_CONNECTOR[4] == 2 ? 0x7FFF : 0xFFFF);
    CHECK_STATUS(io.read(&io, &s), BOARD_IO_OK);
    CHECK(isnan(s.y[4]) && s.channel_ok[4] == 0);
    CHECK(s.t >= 0.0 && s.t < 60.0);
    CHECK_STATUS(io.read(&io, NULL), BOARD_IO_ERR_ARGUMENT);
    io.close(&io);
    CHECK_STATUS(io.read(&io, &s), BOARD_IO_ERR_STATE);
    CHECK(isnan(s.y[0]) && s.channel_ok[0] == 0 && s.estop == 1);
}

static void test_imu_through_the_link_goes_stale(void)
{
    board_sensors s;
    const double imu[6] = {0.01, -0.02, 0.03, 0.1, -0.2, NAN};
    CHECK_STATUS(open_fresh(), BOARD_IO_OK);
    CHECK_STATUS(io.read(&io, &s), BOARD_IO_OK);
    for (int k = 6; k < 12; ++k) CHECK(s.channel_ok[k] == 0 && isnan(s.y[k]));
    CHECK_STATUS(board_io_myrio_set_imu(&io, imu), BOARD_IO_OK);
    for (int n = 0; n < STEWART_BOARD_IMU_TIMEOUT_PERIODS; ++n) {
        CHECK_STATUS(io.read(&io, &s), BOARD_IO_OK);
        for (int k = 0; k < 5; ++k) CHECK(s.channel_ok[6 + k] == 1 && s.y[6 + k] == imu[k]);
        CHECK(s.channel_ok[11] == 0 && isnan(s.y[11]));     /* the NaN channel */
    }
    CHECK_STATUS(io.read(&io, &s), BOARD_IO_OK);            /* stale */
    for (int k = 6; k < 12; ++k) CHECK(s.channel_ok[k] == 0 && isnan(s.y[k]));
    CHECK_STATUS(board_io_myrio_set_imu(&io, imu), BOARD_IO_OK);
    CHECK_STATUS(io.read(&io, &s), BOARD_IO_OK);
    CHECK(s.channel_ok[6] == 1);
    CHECK_STATUS(board_io_myrio_set_imu(&io, NULL), BOARD_IO_ERR_ARGUMENT);
    board_io other;
    memset(&other, 0, sizeof other);
    CHECK_STATUS(board_io_myrio_set_imu(&other, imu), BOARD_IO_ERR_STATE);
    io.close(&io);
}

static void test_estop(void)
{
#if STEWART_BOARD_ESTOP_PRESENT
    board_sensors s;
    const uint32_t in = dio_reg(STEWART_BOARD_ESTOP_CONNECTOR, STEWART_BOARD_ESTOP_DIO, 2);
    const int bit = STEWART_BOARD_ESTOP_DIO % 8, active = STEWART_BOARD_ESTOP_ACTIVE_HIGH;
    const double d[6] = {0.5, 0.5, 0.5, 0.5, 0.5, 0.5};
    CHECK_STATUS(open_fresh(), BOARD_IO_OK);
    CHECK_STATUS(io.read(&io, &s), BOARD_IO_OK);
    CHECK(s.estop == 0);
    CHECK_STATUS(write_duties(d), BOARD_IO_OK);
    CHECK(!at_zero_duty());
    fake_myrio_set_input(in, bit, active);
    CHECK_STATUS(io.read(&io, &s), BOARD_IO_OK);
    CHECK(s.estop == 1);
    CHECK_STATUS(write_duties(d), BOARD_IO_OK);      /* gated: zero duty while active */
    CHECK(at_zero_duty());
    fake_myrio_set_input(in, bit, !active);
    CHECK_STATUS(io.read(&io, &s), BOARD_IO_OK);
    CHECK(s.estop == 0);
    CHECK_STATUS(write_duties(d), BOARD_IO_OK);
    CHECK(!at_zero_duty());
    fake_myrio_fail(in, FAKE_READ, 1);                /* unreadable: counts as active */
    CHECK_STATUS(io.read(&io, &s), BOARD_IO_OK);
    CHECK(s.estop == 1);
    io.close(&io);
#endif
}

static void test_self_test(void)
{
    char msg[256];
    CHECK_STATUS(open_fresh(), BOARD_IO_OK);
    CHECK_STATUS(io.self_test(&io, msg, sizeof msg), BOARD_IO_OK);
    CHECK(strstr(msg, "self-test passed") != NULL);
    CHECK(at_zero_duty());
    CHECK_STATUS(io.self_test(&io, NULL, 0), BOARD_IO_OK);

    /* a potentiometer that cannot be read */
    fake_myrio_fail(pot_reg(2), FAKE_READ, 1);
    CHECK_STATUS(io.self_test(&io, msg, sizeof msg), BOARD_IO_ERR_CHANNEL);
    CHECK(strstr(msg, "leg 3 potentiometer") != NULL && strstr(msg, STEWART_BOARD_POT_NAME[2]) != NULL);
    CHECK(at_zero_duty());
    /* one out of its input's range */
    fake_myrio_set_raw(pot_reg(1), STEWART_BOARD_POT_CONNECTOR[1] == 2 ? 0x7FFF : 0xFFFF);
    CHECK_STATUS(io.self_test(&io, msg, sizeof msg), BOARD_IO_ERR_CHANNEL);
    CHECK(strstr(msg, "leg 2 potentiometer") != NULL && strstr(msg, "input") != NULL);
    io.close(&io);

    /* a compare register that does not take its value */
    CHECK_STATUS(open_fresh(), BOARD_IO_OK);
    fake_myrio_stick(cmp_reg(4), 1);
    CHECK_STATUS(io.self_test(&io, msg, sizeof msg), BOARD_IO_ERR_CHANNEL);
    CHECK(strstr(msg, "leg 5 PWM") != NULL);
    fake_myrio_stick(cmp_reg(4), 0);
    CHECK(at_zero_duty());
    /* a direction pin shorted to ground */
    fake_myrio_short_pin(dio_reg(STEWART_BOARD_IN2_CONNECTOR[3], STEWART_BOARD_IN2_DIO[3], 2),
                         STEWART_BOARD_IN2_DIO[3] % 8, 0);
    CHECK_STATUS(io.self_test(&io, msg, sizeof msg), BOARD_IO_ERR_CHANNEL);
    CHECK(strstr(msg, "leg 4 IN2") != NULL && strstr(msg, STEWART_BOARD_IN2_NAME[3]) != NULL);
    fake_myrio_short_pin(dio_reg(STEWART_BOARD_IN2_CONNECTOR[3], STEWART_BOARD_IN2_DIO[3], 2),
                         STEWART_BOARD_IN2_DIO[3] % 8, -1);
    CHECK(at_zero_duty());
    /* a direction bank that cannot be written */
    uint32_t out = dio_reg(STEWART_BOARD_IN1_CONNECTOR[0], STEWART_BOARD_IN1_DIO[0], 1);
    fake_myrio_fail(out, FAKE_WRITE, 1);
    CHECK_STATUS(io.self_test(&io, msg, sizeof msg), BOARD_IO_ERR_CHANNEL);
    CHECK(at_zero_duty());
#if STEWART_BOARD_ESTOP_PRESENT
    /* an E-stop input that cannot be read; an active one is reported, not a failure */
    const uint32_t in = dio_reg(STEWART_BOARD_ESTOP_CONNECTOR, STEWART_BOARD_ESTOP_DIO, 2);
    int shared = 0;     /* the E-stop's input register also read for a direction pin */
    for (int i = 0; i < 6; ++i)
        shared |= dio_reg(STEWART_BOARD_IN1_CONNECTOR[i], STEWART_BOARD_IN1_DIO[i], 2) == in ||
                  dio_reg(STEWART_BOARD_IN2_CONNECTOR[i], STEWART_BOARD_IN2_DIO[i], 2) == in;
    fake_myrio_fail(in, FAKE_READ, shared ? -1 : 1);
    CHECK_STATUS(io.self_test(&io, msg, sizeof msg), BOARD_IO_ERR_CHANNEL);
    CHECK(shared || strstr(msg, "E-stop") != NULL);
    fake_myrio_fail(in, FAKE_READ, 0);
    fake_myrio_set_input(in, STEWART_BOARD_ESTOP_DIO % 8, STEWART_BOARD_ESTOP_ACTIVE_HIGH);
    CHECK_STATUS(io.self_test(&io, msg, sizeof msg), BOARD_IO_OK);
    CHECK(strstr(msg, "E-stop ACTIVE") != NULL);
#endif
    io.close(&io);
    CHECK_STATUS(io.self_test(&io, msg, sizeof msg), BOARD_IO_ERR_STATE);
}

static void test_zero_duty_after_safe_and_close(void)
{
    const double d[6] = {0.9, -0.9, 0.6, -0.6, 0.3, -0.3};
    CHECK_STATUS(open_fresh(), BOARD_IO_OK);
    CHECK_STATUS(write_duties(d), BOARD_IO_OK);
    CHECK(!at_zero_duty());
    CHECK_STATUS(io.safe(&io), BOARD_IO_OK);
    CHECK(at_zero_duty());
    CHECK_STATUS(io.safe(&io), BOARD_IO_OK);           /* idempotent */
    CHECK_STATUS(write_duties(d), BOARD_IO_OK);
    io.close(&io);
    CHECK(legs_off());
    CHECK(!fake_myrio_is_open());
    CHECK(fake_myrio_count(FAKE_OP_CLOSE, 0) == 1);
    /* after close: safe() works and touches nothing, the rest refuses */
    size_t n = fake_myrio_trace_count();
    CHECK_STATUS(io.safe(&io), BOARD_IO_OK);
    CHECK_STATUS(write_duties(d), BOARD_IO_ERR_STATE);
    io.close(&io);                                       /* twice: harmless */
    CHECK(fake_myrio_trace_count() == n);
    /* and it opens again */
    CHECK_STATUS(io.open(&io), BOARD_IO_OK);
    CHECK(at_zero_duty());
    io.close(&io);
}

static void test_failed_open(void)
{
    board_sensors s;
    /* MyRio_Open fails: nothing written, no session left open */
    world();
    CHECK_STATUS(board_io_myrio_init(&io), BOARD_IO_OK);
    fake_myrio_fail_open(NiFpga_Status_ResourceNotFound);
    CHECK_STATUS(io.open(&io), BOARD_IO_ERR_OPEN);
    CHECK(!fake_myrio_is_open());
    CHECK(fake_myrio_count(FAKE_OP_WRITE_U8, 0) == 0 && fake_myrio_count(FAKE_OP_WRITE_U16, 0) == 0);
    CHECK_STATUS(io.read(&io, &s), BOARD_IO_ERR_STATE);
    CHECK_STATUS(io.safe(&io), BOARD_IO_OK);
    /* a failure half-way (routing connector B's PWM): zero duty, session closed */
    world();
    CHECK_STATUS(board_io_myrio_init(&io), BOARD_IO_OK);
    fake_myrio_fail(SYSSELECT[STEWART_BOARD_PWM_CONNECTOR[5]], FAKE_WRITE, 1);
    CHECK_STATUS(io.open(&io), BOARD_IO_ERR_OPEN);
    CHECK(!fake_myrio_is_open());
    CHECK(fake_myrio_count(FAKE_OP_CLOSE, 0) == 1);
    CHECK(legs_off());
    CHECK(nothing_driven());
    /* a PWM register that does not take its configuration (a void NI call failed) */
    world();
    CHECK_STATUS(board_io_myrio_init(&io), BOARD_IO_OK);
    fake_myrio_fail(PWM_MAX[STEWART_BOARD_PWM_CONNECTOR[3]][STEWART_BOARD_PWM_CHANNEL[3]], FAKE_WRITE, 1);
    CHECK_STATUS(io.open(&io), BOARD_IO_ERR_OPEN);
    CHECK(fake_myrio_silent_failures() >= 1);
    CHECK(!fake_myrio_is_open());
    CHECK(fake_myrio_count(FAKE_OP_WRITE_U8, SYSSELECTA) == 0);   /* never routed */
    CHECK(fake_myrio_count(FAKE_OP_WRITE_U8, SYSSELECTB) == 0);
    CHECK(nothing_driven());
    /* a direction pin whose direction register cannot be read */
    world();
    CHECK_STATUS(board_io_myrio_init(&io), BOARD_IO_OK);
    fake_myrio_fail(dio_reg(STEWART_BOARD_IN1_CONNECTOR[2], STEWART_BOARD_IN1_DIO[2], 0), FAKE_READ, -1);
    CHECK_STATUS(io.open(&io), BOARD_IO_ERR_OPEN);
    CHECK(!fake_myrio_is_open());
    CHECK(nothing_driven());
    /* before init's open: the functions refuse */
    CHECK_STATUS(io.self_test(&io, NULL, 0), BOARD_IO_ERR_STATE);
}

static void test_failed_write(void)
{
    const double d[6] = {0.5, -0.5, 0.5, -0.5, 0.5, -0.5};
    /* one failed compare write: the write fails, every output goes to zero */
    CHECK_STATUS(open_fresh(), BOARD_IO_OK);
    CHECK_STATUS(write_duties(d), BOARD_IO_OK);
    fake_myrio_fail(cmp_reg(2), FAKE_WRITE, 1);
    CHECK_STATUS(write_duties(d), BOARD_IO_ERR_CHANNEL);
    CHECK(at_zero_duty());
    CHECK_STATUS(write_duties(d), BOARD_IO_OK);          /* the bus is back */
    CHECK(!at_zero_duty());
    /* a direction bank that stays unwritable: every other output still at zero */
    const double r[6] = {-0.5, 0.5, -0.5, 0.5, -0.5, 0.5};
    uint32_t out = dio_reg(STEWART_BOARD_IN1_CONNECTOR[5], STEWART_BOARD_IN1_DIO[5], 1);
    fake_myrio_fail(out, FAKE_WRITE, -1);
    CHECK_STATUS(write_duties(r), BOARD_IO_ERR_CHANNEL);
    for (int i = 0; i < 6; ++i) CHECK(fake_myrio_reg(cmp_reg(i)) == 0);
    CHECK_STATUS(io.safe(&io), BOARD_IO_ERR_CHANNEL);
    fake_myrio_fail(out, FAKE_WRITE, 0);
    CHECK_STATUS(io.safe(&io), BOARD_IO_OK);             /* the bank is rewritten */
    CHECK(at_zero_duty());
    io.close(&io);
}

static void test_describe(void)
{
    char text[1024], small[16];
    CHECK_STATUS(board_io_myrio_describe(text, sizeof text), BOARD_IO_OK);
    CHECK(strstr(text, STEWART_BOARD_PWM_NAME[0]) != NULL && strstr(text, "leg 6:") != NULL);
    CHECK_STATUS(board_io_myrio_describe(small, sizeof small), BOARD_IO_ERR_ARGUMENT);
    CHECK_STATUS(board_io_myrio_describe(NULL, 0), BOARD_IO_ERR_ARGUMENT);
    CHECK_STATUS(board_io_myrio_init(NULL), BOARD_IO_ERR_ARGUMENT);
}

extern NiFpga_Session myrio_session;

/* NI's status semantics (NiFpga.h, MyRio.h): warnings (> 0) are not
 * success; MergeStatus keeps the first error, lets a warning replace only a
 * success */
static void test_ni_status_semantics(void)
{
    NiFpga_Status s;
    CHECK(MyRio_IsNotSuccess((NiFpga_Status)1) && MyRio_IsNotSuccess(NiFpga_Status_FpgaBusy));
    CHECK(!MyRio_IsNotSuccess(NiFpga_Status_Success));
    CHECK(!NiFpga_IsError((NiFpga_Status)1));
    s = 0;
    CHECK(NiFpga_MergeStatus(&s, 5) == 5 && s == 5);
    CHECK(NiFpga_MergeStatus(&s, 7) == 5);                       /* the first warning stays */
    CHECK(NiFpga_MergeStatus(&s, NiFpga_Status_SignatureMismatch) == NiFpga_Status_SignatureMismatch);
    CHECK(NiFpga_MergeStatus(&s, NiFpga_Status_FpgaBusy) == NiFpga_Status_SignatureMismatch);
    CHECK(NiFpga_MergeStatus(&s, 0) == NiFpga_Status_SignatureMismatch);
    CHECK(NiFpga_MergeStatus(NULL, 0) == NiFpga_Status_InvalidParameter);
}

/* MyRio_Open's failures: each leaves no session, nothing written, every leg off */
static void test_each_open_failure_leaves_the_legs_off(void)
{
    static const struct { fake_myrio_open_stage stage; NiFpga_Status status; } cases[] = {
        {FAKE_OPEN_INITIALIZE, NiFpga_Status_ResourceNotFound},
        {FAKE_OPEN_BITFILE, NiFpga_Status_BitfileReadError},
        {FAKE_OPEN_BITFILE, NiFpga_Status_SignatureMismatch},
        {FAKE_OPEN_BITFILE, NiFpga_Status_FpgaBusy},
        {FAKE_OPEN_BITFILE, NiFpga_Status_FpgaBusyFpgaInterfaceCApi},
        {FAKE_OPEN_BITFILE, (NiFpga_Status)63000},    /* a warning: the session is open, not run */
        {FAKE_OPEN_RESET, NiFpga_Status_CommunicationTimeout},
        {FAKE_OPEN_RUN, (NiFpga_Status)1},            /* run with a warning: MyRio_Open returns it */
        {FAKE_OPEN_SYSRDY, 0},                        /* SYSRDY not within 5 s */
    };
    for (size_t k = 0; k < sizeof cases / sizeof cases[0]; ++k) {
        world();
        CHECK_STATUS(board_io_myrio_init(&io), BOARD_IO_OK);
        fake_myrio_fail_open_at(cases[k].stage, cases[k].status);
        CHECK_STATUS(io.open(&io), BOARD_IO_ERR_OPEN);
        CHECK(!fake_myrio_session_open());           /* the session MyRio_Open left is closed */
        CHECK(!fake_myrio_running());
        CHECK(fake_myrio_count(FAKE_OP_WRITE_U8, 0) == 0 && fake_myrio_count(FAKE_OP_WRITE_U16, 0) == 0);
        CHECK(legs_off());
        CHECK_STATUS(io.safe(&io), BOARD_IO_OK);
        CHECK(legs_off());
    }
    /* a warning from one register read at open: NI's Pwm_Configure stops there
     * (MyRio_ReturnIfNotSuccess), the read-back sees it, the open fails */
    world();
    CHECK_STATUS(board_io_myrio_init(&io), BOARD_IO_OK);
    fake_myrio_fail_status(PWM_CNFG[STEWART_BOARD_PWM_CONNECTOR[2]][STEWART_BOARD_PWM_CHANNEL[2]],
                           FAKE_READ, 1, (NiFpga_Status)2);
    CHECK_STATUS(io.open(&io), BOARD_IO_ERR_OPEN);
    CHECK(fake_myrio_silent_failures() >= 1);
    CHECK(!fake_myrio_session_open() && legs_off());
}

/* MyRio_Close resets the FPGA: every pin an input at its pulls; the wiring's
 * pull-downs keep the enables low, without them the MXP pull-up drives them high */
static void test_close_resets_the_fpga(void)
{
    const double d[6] = {0.9, -0.9, 0.6, -0.6, 0.3, -0.3};
    CHECK_STATUS(open_fresh(), BOARD_IO_OK);
    CHECK_STATUS(write_duties(d), BOARD_IO_OK);
    io.close(&io);
    CHECK(!fake_myrio_running() && !fake_myrio_session_open());
    for (int c = 0; c < 3; ++c) {
        CHECK(fake_myrio_reg(SYSSELECT[c]) == 0);
        for (int dio = 0; dio < (c == 2 ? 8 : 16); ++dio) CHECK(fake_myrio_pin_driven(c, dio) == 0);
    }
    for (int i = 0; i < 6; ++i) CHECK(fake_myrio_reg(cmp_reg(i)) == 0);
    CHECK(legs_off());
    /* unwired: MXP lines float high (40 kOhm up), MSP low (40 kOhm down) */
    fake_myrio_unwire_all();
    for (int i = 0; i < 6; ++i)
        CHECK(en_duty(i) == (STEWART_BOARD_PWM_CONNECTOR[i] == 2 ? 0.0 : 1.0));
    CHECK(fake_myrio_pin_duty(0, 0) == 1.0 && fake_myrio_pin_duty(2, 0) == 0.0);
    CHECK_NEAR(fake_myrio_pin_volts(1, 3), 3.3, 1e-12);
    /* a 10 kOhm pull-down wins over 40 kOhm (0.66 V), not over DIO14/15's 2.2 kOhm (2.7 V) */
    fake_myrio_wire(0, 8, FAKE_WIRE_PULL_DOWN, 10e3);
    fake_myrio_wire(0, 15, FAKE_WIRE_PULL_DOWN, 10e3);
    CHECK_NEAR(fake_myrio_pin_volts(0, 8), 3.3 * 10e3 / 50e3, 1e-12);
    CHECK(fake_myrio_pin_duty(0, 8) == 0.0 && fake_myrio_pin_duty(0, 15) == 1.0);
}

/* the enable pins' output from NI's registers: high for CMP of MAX + 1 counts
 * (PWM.c: set at 0, cleared when CNTR = CMP), inverted by CNFG's invert bit,
 * nothing while its SYSSELECT bit is clear; SPI taking DIO5-7 over */
static void test_pwm_pin_model(void)
{
    const double d[6] = {0.25, 0.5, -0.75, 1.0, -0.1, 0.0};
    CHECK_STATUS(open_fresh(), BOARD_IO_OK);
    CHECK_STATUS(write_duties(d), BOARD_IO_OK);
    for (int i = 0; i < 6; ++i) {
        CHECK(fake_myrio_pin_driven(STEWART_BOARD_PWM_CONNECTOR[i], en_dio(i)) == 1);
        CHECK_NEAR(en_duty(i), (double)expected_cmp(d[i]) / (STEWART_BOARD_PWM_COUNTER_MAX + 1.0), 1e-12);
    }
    /* compare above the maximum: always high */
    const int c0 = STEWART_BOARD_PWM_CONNECTOR[0], k0 = STEWART_BOARD_PWM_CHANNEL[0];
    CHECK(NiFpga_WriteU16(myrio_session, cmp_reg(0), 65535) == 0);
    CHECK(en_duty(0) == 1.0);
    CHECK(NiFpga_WriteU16(myrio_session, cmp_reg(0), expected_cmp(d[0])) == 0);
    /* the invert bit: 1 - duty */
    CHECK(NiFpga_WriteU8(myrio_session, PWM_CNFG[c0][k0], Pwm_Enabled | Pwm_Inverted) == 0);
    CHECK_NEAR(en_duty(0), 1.0 - (double)expected_cmp(d[0]) / (STEWART_BOARD_PWM_COUNTER_MAX + 1.0), 1e-12);
    /* disabled: nothing */
    CHECK(NiFpga_WriteU8(myrio_session, PWM_CNFG[c0][k0], Pwm_Disabled) == 0);
    CHECK(en_duty(0) == 0.0);
    CHECK(NiFpga_WriteU8(myrio_session, PWM_CNFG[c0][k0], Pwm_Enabled) == 0);
    CHECK(en_duty(0) > 0.0);
    /* deselected: the pin is the DIO's again, which open() drove low */
    uint8_t sel = (uint8_t)fake_myrio_reg(SYSSELECT[c0]);
    CHECK(NiFpga_WriteU8(myrio_session, SYSSELECT[c0], (uint8_t)(sel & ~(1u << STEWART_BOARD_PWM_SYSSELECT_BIT[0]))) == 0);
    CHECK(fake_myrio_pwm_duty(c0, k0) > 0.0);      /* the PWM runs, ... */
    CHECK(en_duty(0) == 0.0);                       /* ... but does not reach its pin */
    CHECK(fake_myrio_pin_driven(c0, en_dio(0)) == 1);
    CHECK(NiFpga_WriteU8(myrio_session, SYSSELECT[c0], sel) == 0);
    /* SPI (MXP bits 0, 1) takes DIO5-7: a direction pin there is no longer driven */
    if (STEWART_BOARD_IN2_CONNECTOR[2] == 0 && STEWART_BOARD_IN2_DIO[2] == 5) {
        CHECK(in2(2) == 1);                         /* leg 3 reverses: IN2 high */
        CHECK(NiFpga_WriteU8(myrio_session, SYSSELECTA, (uint8_t)(sel | 0x03)) == 0);
        CHECK(fake_myrio_pin_driven(0, 5) == 0);
        CHECK(NiFpga_WriteU8(myrio_session, SYSSELECTA, sel) == 0);
    }
    /* indicators refuse writes */
    size_t refused = fake_myrio_refused_writes();
    CHECK(NiFpga_WriteU8(myrio_session, DIOA_70IN, 0xFF) == NiFpga_Status_InvalidParameter);
    CHECK(NiFpga_WriteU16(myrio_session, PWMA_0CNTR, 1) == NiFpga_Status_InvalidParameter);
    CHECK(NiFpga_WriteU16(myrio_session, AIA_0VAL, 1) == NiFpga_Status_InvalidParameter);
    CHECK(fake_myrio_refused_writes() == refused + 3);
    io.close(&io);
    CHECK(legs_off());
    fake_myrio_reset();
    world();
    /* open() clears SPI / encoder / I2C bits that would take one of its DIO pins */
    fake_myrio_set_power_on(SYSSELECT[STEWART_BOARD_IN1_CONNECTOR[0]], 0xFF);
    CHECK_STATUS(board_io_myrio_init(&io), BOARD_IO_OK);
    CHECK_STATUS(io.open(&io), BOARD_IO_OK);
    CHECK(at_zero_duty());
    for (int i = 0; i < 6; ++i) {
        CHECK(fake_myrio_pin_driven(STEWART_BOARD_IN1_CONNECTOR[i], STEWART_BOARD_IN1_DIO[i]) == 1);
        CHECK(fake_myrio_pin_driven(STEWART_BOARD_IN2_CONNECTOR[i], STEWART_BOARD_IN2_DIO[i]) == 1);
    }
    io.close(&io);
}

/* an E-stop input with nothing connected (or a cut wire) reads active on the board */
static void test_unwired_estop_reads_active(void)
{
#if STEWART_BOARD_ESTOP_PRESENT
    board_sensors s;
    const double d[6] = {0.5, 0.5, 0.5, 0.5, 0.5, 0.5};
    CHECK_STATUS(open_fresh(), BOARD_IO_OK);
    CHECK_STATUS(io.read(&io, &s), BOARD_IO_OK);
    CHECK(s.estop == 0);
    CHECK_STATUS(write_duties(d), BOARD_IO_OK);
    CHECK(en_duty(0) > 0.0);
    fake_myrio_wire(STEWART_BOARD_ESTOP_CONNECTOR, STEWART_BOARD_ESTOP_DIO, FAKE_WIRE_FLOAT, 0.0);
    CHECK_STATUS(io.read(&io, &s), BOARD_IO_OK);
    CHECK(s.estop == 1);
    CHECK(legs_off());                            /* at the read, before any write */
    CHECK_STATUS(write_duties(d), BOARD_IO_OK);
    CHECK(legs_off());
    io.close(&io);
    /* unwired from the start */
    world();
    fake_myrio_wire(STEWART_BOARD_ESTOP_CONNECTOR, STEWART_BOARD_ESTOP_DIO, FAKE_WIRE_FLOAT, 0.0);
    CHECK_STATUS(board_io_myrio_init(&io), BOARD_IO_OK);
    CHECK_STATUS(io.open(&io), BOARD_IO_OK);
    CHECK_STATUS(io.read(&io, &s), BOARD_IO_OK);
    CHECK(s.estop == 1);
    CHECK_STATUS(write_duties(d), BOARD_IO_OK);
    CHECK(legs_off());
    io.close(&io);
#endif
}

/* a failed read mid-run: an unreadable E-stop stops the legs at once; a
 * failed potentiometer is NaN and the supervisor's safe() stops them; a
 * warning on a read is a reading (the access was done) */
static void test_failed_read_mid_run(void)
{
    board_sensors s;
    const double d[6] = {0.7, -0.7, 0.7, -0.7, 0.7, -0.7};
    CHECK_STATUS(open_fresh(), BOARD_IO_OK);
    CHECK_STATUS(write_duties(d), BOARD_IO_OK);
#if STEWART_BOARD_ESTOP_PRESENT
    fake_myrio_fail(dio_reg(STEWART_BOARD_ESTOP_CONNECTOR, STEWART_BOARD_ESTOP_DIO, 2), FAKE_READ, 1);
    CHECK_STATUS(io.read(&io, &s), BOARD_IO_OK);
    CHECK(s.estop == 1);
    CHECK(at_zero_duty());
    CHECK_STATUS(io.read(&io, &s), BOARD_IO_OK);
    CHECK(s.estop == 0);
    CHECK_STATUS(write_duties(d), BOARD_IO_OK);
#endif
    CHECK(!legs_off());
    fake_myrio_fail(pot_reg(1), FAKE_READ, 1);
    CHECK_STATUS(io.read(&io, &s), BOARD_IO_OK);
    CHECK(s.channel_ok[1] == 0);
    CHECK_STATUS(io.safe(&io), BOARD_IO_OK);
    CHECK(at_zero_duty());
    fake_myrio_fail_status(pot_reg(3), FAKE_READ, 1, (NiFpga_Status)3);
    CHECK_STATUS(io.read(&io, &s), BOARD_IO_OK);
    CHECK(s.channel_ok[3] == 1);
    /* a failed write: the pins, not only the registers, at zero */
    CHECK_STATUS(write_duties(d), BOARD_IO_OK);
    fake_myrio_fail(cmp_reg(4), FAKE_WRITE, 1);
    CHECK_STATUS(write_duties(d), BOARD_IO_ERR_CHANNEL);
    CHECK(at_zero_duty());
    io.close(&io);
    CHECK(legs_off());
}

/* an E-stop whose active level is not what its pin's pull gives a cut wire
 * (MXP: high, MSP: low) would read "released" when cut: open() refuses it,
 * before MyRio_Open, nothing driven */
#define ESTOP_CUT_READS_ACTIVE \
    (!STEWART_BOARD_ESTOP_PRESENT || STEWART_BOARD_ESTOP_ACTIVE_HIGH == (STEWART_BOARD_ESTOP_CONNECTOR != 2))

static void test_estop_whose_cut_wire_reads_released_is_refused(void)
{
    world();
    fake_myrio_wire(STEWART_BOARD_ESTOP_CONNECTOR, STEWART_BOARD_ESTOP_DIO, FAKE_WIRE_FLOAT, 0.0);
    CHECK_STATUS(board_io_myrio_init(&io), BOARD_IO_OK);
    CHECK_STATUS(io.open(&io), BOARD_IO_ERR_OPEN);
    CHECK(fake_myrio_count(FAKE_OP_OPEN, 0) == 0 && !fake_myrio_session_open());
    CHECK(legs_off());
    CHECK_STATUS(io.safe(&io), BOARD_IO_OK);
}

int main(void)
{
    if (!ESTOP_CUT_READS_ACTIVE) {
        test_estop_whose_cut_wire_reads_released_is_refused();
        return check_report("test_board_io_myrio (E-stop refused)");
    }
    test_open_maps_the_generated_channels();
    test_duties_to_compare_values_and_pins();
    test_garbage_is_refused_with_zero_duty();
    test_calibration_volts_to_metres();
    test_imu_through_the_link_goes_stale();
    test_estop();
    test_self_test();
    test_zero_duty_after_safe_and_close();
    test_failed_open();
    test_failed_write();
    test_describe();
    test_ni_status_semantics();
    test_each_open_failure_leaves_the_legs_off();
    test_close_resets_the_fpga();
    test_pwm_pin_model();
    test_unwired_estop_reads_active();
    test_failed_read_mid_run();
    /* the backend never wrote an indicator (the tests' own three aside) */
    CHECK(fake_myrio_refused_writes() == 0);
    /* the backend never accessed a register with the wrong width */
    CHECK(fake_myrio_width_errors() == 0);
    return check_report("test_board_io_myrio");
}
