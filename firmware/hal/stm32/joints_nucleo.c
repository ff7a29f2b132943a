/* The NUCLEO-F446RE's joints (docs/firmware.md has the wiring table): six quadrature encoders on
 * the six timers with an encoder mode, six motors on three dual VNH5019 H-bridge boards (PWM at
 * 20 kHz on TIM10–14, INA/INB per motor), their current-sense outputs on ADC1/ADC2, the brake
 * release, the E-stop and the drivers' wired-OR fault line. Index 0–4: the joints in Identity's
 * order (waist, shoulder, elbow, wrist pitch, wrist roll); 5: the gripper.
 *
 * Torque is commanded in voltage mode: duty = τ / τ_stall + ω / ω_no-load (the DC motor's
 * torque at a given voltage falls linearly with speed: the back-EMF feed-forward), ω from the
 * encoder's counts over the last tick. The electrical facts below (stall current, the shields'
 * current-sense gain, the gripper's travel per count) are assumptions until measured
 * (docs/firmware.md, "What to measure"). */
#include <string.h>

#include "../../core/hal.h"
#include "../../core/protocol.h"
#include "hal_stm32.h"
#include "stm32f4.h"

#define MOTORS 6u
#define GRIPPER 5u
#define PWM_ARR 4199u                    /* 84 MHz / 4200 = 20 kHz */
#define CS_MV_PER_A 140u                 /* the VNH5019 shield's current-sense gain */
#define ADC_FULL_MV 3300u
#define OVERCURRENT_MA 8000u             /* above the motors' stall current, below the
                                            VNH5019's 12 A: a short or a jammed gearbox */

typedef struct {
    uint32_t port, pin, af;
} pin_t;

typedef struct {
    uint32_t encoder_timer;
    pin_t encoder_a, encoder_b;
    uint32_t pwm_timer, pwm_channel;
    pin_t pwm, ina, inb;
    uint32_t stall_current_ma;           /* the current at the torque limit (assumed) */
    float no_load_rad_s;                 /* the joint's no-load speed: 942 rad/s / gear */
    uint32_t counts_per_rev;             /* the robot file's */
    uint32_t stall;                      /* the torque limit [µN·m] (the board config's);
                                            the gripper's stall force [mN] */
} motor_t;

#define PIN(port, n, af) {GPIO##port##_BASE, (n), (af)}
static const motor_t MOTOR[MOTORS] = {
    {TIM1_BASE, PIN(A, 8, 1), PIN(A, 9, 1), TIM10_BASE, 1, PIN(B, 8, 3), PIN(C, 8, 0),
     PIN(C, 9, 0), 3000, 942.0f / 150.0f, 307200, 10000000},
    {TIM2_BASE, PIN(A, 15, 1), PIN(B, 3, 1), TIM11_BASE, 1, PIN(B, 9, 3), PIN(C, 10, 0),
     PIN(C, 11, 0), 3000, 942.0f / 300.0f, 614400, 20000000},
    {TIM3_BASE, PIN(B, 4, 2), PIN(B, 5, 2), TIM12_BASE, 1, PIN(B, 14, 9), PIN(C, 12, 0),
     PIN(D, 2, 0), 3000, 942.0f / 200.0f, 409600, 10000000},
    {TIM4_BASE, PIN(B, 6, 2), PIN(B, 7, 2), TIM12_BASE, 2, PIN(B, 15, 9), PIN(A, 10, 0),
     PIN(A, 11, 0), 3000, 942.0f / 100.0f, 204800, 4000000},
    {TIM5_BASE, PIN(A, 0, 2), PIN(A, 1, 2), TIM13_BASE, 1, PIN(A, 6, 9), PIN(A, 12, 0),
     PIN(B, 2, 0), 3000, 942.0f / 60.0f, 122880, 1000000},
    {TIM8_BASE, PIN(C, 6, 3), PIN(C, 7, 3), TIM14_BASE, 1, PIN(A, 7, 9), PIN(B, 12, 0),
     PIN(B, 13, 0), 1500, 0.0f, 0, 30000},      /* gripper: stall force 30 N [mN] */
};
static const pin_t CURRENT_SENSE[MOTORS] = {          /* ADC channels 10–13 (ADC1), 8–9 (ADC2) */
    PIN(C, 0, 0), PIN(C, 1, 0), PIN(C, 2, 0), PIN(C, 3, 0), PIN(B, 0, 0), PIN(B, 1, 0),
};
static const pin_t BRAKE_RELEASE = PIN(B, 10, 0);      /* high: brakes released */
static const pin_t ESTOP_OPEN = PIN(C, 4, 0);          /* high: the E-stop loop is open */
static const pin_t DRIVER_OK = PIN(C, 5, 0);           /* low: a VNH5019's EN/DIAG pulled down */
#define GRIPPER_UM_PER_COUNT_X1000 50u                  /* 0.05 µm a count (assumed) */

static struct {
    uint16_t last_cnt[MOTORS];
    int32_t count[MOTORS];               /* the 16-bit counters extended to 32 bits */
    float rate_rad_s[MOTORS];            /* over the last tick */
    bool forward[MOTORS];                /* the direction driven (the sense's sign) */
    uint32_t current_sum[MOTORS];        /* ADC counts since the last read, from the ISR */
    uint32_t current_samples;
    uint32_t current_peak[MOTORS];
    uint32_t current_ma[MOTORS];         /* the last tick's mean */
    bool overcurrent;                    /* a sample in the last tick above OVERCURRENT_MA */
} io;

static void enable_clocks(void)
{
    RCC_AHB1ENR |= RCC_AHB1ENR_GPIOAEN | RCC_AHB1ENR_GPIOBEN | RCC_AHB1ENR_GPIOCEN |
                   RCC_AHB1ENR_GPIODEN;
    RCC_APB1ENR |= RCC_APB1ENR_TIM2EN | RCC_APB1ENR_TIM3EN | RCC_APB1ENR_TIM4EN |
                   RCC_APB1ENR_TIM5EN | RCC_APB1ENR_TIM12EN | RCC_APB1ENR_TIM13EN |
                   RCC_APB1ENR_TIM14EN;
    RCC_APB2ENR |= RCC_APB2ENR_TIM1EN | RCC_APB2ENR_TIM8EN | RCC_APB2ENR_TIM10EN |
                   RCC_APB2ENR_TIM11EN | RCC_APB2ENR_ADC1EN | RCC_APB2ENR_ADC2EN;
}

static void encoder_init(const motor_t *m)
{
    gpio_alternate(m->encoder_a.port, m->encoder_a.pin, m->encoder_a.af);
    gpio_alternate(m->encoder_b.port, m->encoder_b.pin, m->encoder_b.af);
    gpio_pull_up(m->encoder_a.port, m->encoder_a.pin);      /* open-collector encoders */
    gpio_pull_up(m->encoder_b.port, m->encoder_b.pin);
    uint32_t t = m->encoder_timer;
    TIM_CCMR1(t) = 0x0101u | (3u << 4) | (3u << 12);        /* TI1, TI2 inputs, filter 8 */
    TIM_SMCR(t) = TIM_SMCR_SMS_ENCODER3;
    TIM_ARR(t) = 0xFFFFu;                                   /* TIM2/5 too: 16 bits extended */
    TIM_CNT(t) = 0u;
    TIM_CR1(t) = TIM_CR1_CEN;
}

static void pwm_init(const motor_t *m)
{
    gpio_alternate(m->pwm.port, m->pwm.pin, m->pwm.af);
    gpio_mode(m->ina.port, m->ina.pin, GPIO_MODE_OUTPUT);
    gpio_mode(m->inb.port, m->inb.pin, GPIO_MODE_OUTPUT);
    uint32_t t = m->pwm_timer;
    /* TIM10/11 count the APB2 timer clock (168 MHz) ÷ 2, TIM12–14 the APB1's (84 MHz) */
    TIM_PSC(t) = (t == TIM10_BASE || t == TIM11_BASE) ? 1u : 0u;
    TIM_ARR(t) = PWM_ARR;
    uint32_t shift = m->pwm_channel == 1u ? 0u : 8u;        /* OCxM = PWM mode 1, preload */
    TIM_CCMR1(t) = (TIM_CCMR1(t) & ~(0xFFu << shift)) | ((6u << 4) | (1u << 3)) << shift;
    TIM_CCER(t) |= 1u << (4u * (m->pwm_channel - 1u));
    TIM_CCR(t, m->pwm_channel) = 0u;
    TIM_EGR(t) = TIM_EGR_UG;
    TIM_CR1(t) = TIM_CR1_ARPE | TIM_CR1_CEN;
}

/* Current sense: ADC1's injected group converts the joints 0–3 (channels 10–13), ADC2's the
 * wrist roll and the gripper (8, 9, then again), started in TIM12's update interrupt — the start
 * of every PWM period, while every driven high side is on (the VNH5019 senses only then). */
static void adc_init(void)
{
    for (size_t i = 0; i < MOTORS; i++) {
        gpio_mode(CURRENT_SENSE[i].port, CURRENT_SENSE[i].pin, GPIO_MODE_ANALOG);
    }
    ADC_CCR = ADC_CCR_ADCPRE_DIV4;                          /* 84 MHz / 4 = 21 MHz */
    ADC_SMPR1(ADC1_BASE) = 0x492u;                /* channels 10–13: 28 cycles */
    ADC_SMPR2(ADC2_BASE) = (2u << 24) | (2u << 27);         /* channels 8, 9: 28 cycles */
    ADC_JSQR(ADC1_BASE) = (3u << 20) | (13u << 15) | (12u << 10) | (11u << 5) | 10u;
    ADC_JSQR(ADC2_BASE) = (3u << 20) | (9u << 15) | (8u << 10) | (9u << 5) | 8u;
    ADC_CR1(ADC1_BASE) = ADC_CR1_SCAN;
    ADC_CR1(ADC2_BASE) = ADC_CR1_SCAN;
    ADC_CR2(ADC1_BASE) = ADC_CR2_ADON;
    ADC_CR2(ADC2_BASE) = ADC_CR2_ADON;
    TIM_DIER(TIM12_BASE) = TIM_DIER_UIE;
    NVIC_ISER(TIM8_BRK_TIM12_IRQ / 32u) = 1u << (TIM8_BRK_TIM12_IRQ % 32u);
}

void TIM8_BRK_TIM12_IRQHandler(void)
{
    TIM_SR(TIM12_BASE) = ~TIM_SR_UIF;
    if (ADC_SR(ADC1_BASE) & ADC_SR_JEOC) {                  /* the last period's conversion */
        uint32_t raw[MOTORS] = {ADC_JDR(ADC1_BASE, 1), ADC_JDR(ADC1_BASE, 2),
                                ADC_JDR(ADC1_BASE, 3), ADC_JDR(ADC1_BASE, 4),
                                ADC_JDR(ADC2_BASE, 1), ADC_JDR(ADC2_BASE, 2)};
        for (size_t i = 0; i < MOTORS; i++) {
            io.current_sum[i] += raw[i];
            if (raw[i] > io.current_peak[i]) {
                io.current_peak[i] = raw[i];
            }
        }
        io.current_samples++;
        ADC_SR(ADC1_BASE) = 0u;
        ADC_SR(ADC2_BASE) = 0u;
    }
    ADC_CR2(ADC1_BASE) |= ADC_CR2_JSWSTART;
    ADC_CR2(ADC2_BASE) |= ADC_CR2_JSWSTART;
}

static uint32_t milliamps(uint32_t adc)
{
    return adc * ADC_FULL_MV * 1000u / (4095u * CS_MV_PER_A);
}

static void drive(size_t i, bool on, float duty)
{
    const motor_t *m = &MOTOR[i];
    bool forward = duty >= 0.0f;
    float magnitude = forward ? duty : -duty;
    if (!on || gpio_read(ESTOP_OPEN.port, ESTOP_OPEN.pin)) {
        magnitude = 0.0f;                 /* INA = INB = 0: both low sides on, the winding
                                             short-circuited (dynamic braking) */
    }
    if (magnitude > 1.0f) {
        magnitude = 1.0f;
    }
    io.forward[i] = forward;
    gpio_write(m->ina.port, m->ina.pin, magnitude > 0.0f && forward);
    gpio_write(m->inb.port, m->inb.pin, magnitude > 0.0f && !forward);
    TIM_CCR(m->pwm_timer, m->pwm_channel) = (uint32_t)(magnitude * (float)(PWM_ARR + 1u));
}

void stm32_joints_init(uint8_t n)
{
    (void)n;                              /* the wiring is for the AUTAREP board's 5 + 1 */
    enable_clocks();
    gpio_mode(BRAKE_RELEASE.port, BRAKE_RELEASE.pin, GPIO_MODE_OUTPUT);
    gpio_write(BRAKE_RELEASE.port, BRAKE_RELEASE.pin, false);
    gpio_pull_up(ESTOP_OPEN.port, ESTOP_OPEN.pin);
    gpio_mode(ESTOP_OPEN.port, ESTOP_OPEN.pin, GPIO_MODE_INPUT);
    gpio_pull_up(DRIVER_OK.port, DRIVER_OK.pin);
    gpio_mode(DRIVER_OK.port, DRIVER_OK.pin, GPIO_MODE_INPUT);
    for (size_t i = 0; i < MOTORS; i++) {
        encoder_init(&MOTOR[i]);
        pwm_init(&MOTOR[i]);
        drive(i, false, 0.0f);
    }
    adc_init();
}

/* The tick's currents: the mean and the peak of the samples since the last tick. */
static void take_currents(void)
{
    uint32_t sum[MOTORS], peak[MOTORS], samples;
    __asm__ volatile("cpsid i");
    memcpy(sum, io.current_sum, sizeof sum);
    memcpy(peak, io.current_peak, sizeof peak);
    samples = io.current_samples;
    memset(io.current_sum, 0, sizeof io.current_sum);
    memset(io.current_peak, 0, sizeof io.current_peak);
    io.current_samples = 0u;
    __asm__ volatile("cpsie i");
    io.overcurrent = false;
    for (size_t i = 0; i < MOTORS; i++) {
        io.current_ma[i] = samples ? milliamps(sum[i] / samples) : 0u;
        io.overcurrent = io.overcurrent || milliamps(peak[i]) > OVERCURRENT_MA;
    }
}

/* Once a tick, before the core's: the counters extended, the speeds and currents over it. */
void stm32_joints_tick(void)
{
    for (size_t i = 0; i < MOTORS; i++) {
        uint16_t cnt = (uint16_t)TIM_CNT(MOTOR[i].encoder_timer);
        int16_t delta = (int16_t)(uint16_t)(cnt - io.last_cnt[i]);
        io.last_cnt[i] = cnt;
        io.count[i] += delta;
        if (MOTOR[i].counts_per_rev != 0u) {
            io.rate_rad_s[i] = (float)delta * 6.2831853f * (float)TICK_HZ /
                               (float)MOTOR[i].counts_per_rev;
        }
    }
    take_currents();
}

/* A motor's torque [µN·m] (the gripper's force [mN]) from its current, signed by the direction
 * driven (the VNH5019 senses the high side's current, not its direction). */
static int32_t from_current(size_t i)
{
    int32_t v = (int32_t)((int64_t)io.current_ma[i] * MOTOR[i].stall / MOTOR[i].stall_current_ma);
    return io.forward[i] ? v : -v;
}

static int32_t count_now(size_t i)
{
    uint16_t cnt = (uint16_t)TIM_CNT(MOTOR[i].encoder_timer);
    return io.count[i] + (int16_t)(uint16_t)(cnt - io.last_cnt[i]);
}

/* ---- core/hal.h: the joints, the gripper, the fault inputs ------------------------------ */

void hal_read_encoders(bridge_hal_t *hal, int32_t *counts, uint8_t n)
{
    (void)hal;
    for (size_t i = 0; i < n && i < GRIPPER; i++) {
        counts[i] = count_now(i);
    }
}

void hal_read_torque_unm(bridge_hal_t *hal, int32_t *torque_unm, uint8_t n)
{
    (void)hal;
    for (size_t i = 0; i < n && i < GRIPPER; i++) {
        torque_unm[i] = from_current(i);
    }
}

void hal_set_joint_outputs(bridge_hal_t *hal, bool on, const int16_t *torque_mnm, uint8_t n)
{
    (void)hal;
    for (size_t i = 0; i < n && i < GRIPPER; i++) {
        float duty = (float)torque_mnm[i] * 1000.0f / (float)MOTOR[i].stall +
                     io.rate_rad_s[i] / MOTOR[i].no_load_rad_s;
        drive(i, on, duty);
    }
    gpio_write(BRAKE_RELEASE.port, BRAKE_RELEASE.pin, on);
}

int32_t hal_gripper_opening_um(bridge_hal_t *hal)
{
    (void)hal;
    return (int32_t)((int64_t)count_now(GRIPPER) * GRIPPER_UM_PER_COUNT_X1000 / 1000);
}

int32_t hal_gripper_force_mn(bridge_hal_t *hal)
{
    (void)hal;
    return from_current(GRIPPER);
}

void hal_set_gripper_output(bridge_hal_t *hal, bool on, int32_t force_mn)
{
    (void)hal;
    drive(GRIPPER, on, (float)force_mn / (float)MOTOR[GRIPPER].stall);
}

uint16_t hal_fault_inputs(bridge_hal_t *hal)
{
    (void)hal;
    uint16_t bits = io.overcurrent ? BP_OVERCURRENT : 0u;
    if (gpio_read(ESTOP_OPEN.port, ESTOP_OPEN.pin) || !gpio_read(DRIVER_OK.port, DRIVER_OK.pin)) {
        bits |= BP_DRIVER_FAULT;          /* the E-stop cuts the drivers' supply */
    }
    return bits;
}
