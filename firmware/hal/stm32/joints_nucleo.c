/* The NUCLEO-F446RE's joints (docs/firmware.md has the wiring table): six quadrature encoders on
 * the six timers with an encoder mode, six motors on three dual VNH5019 H-bridge boards (PWM at
 * 20 kHz on TIM10–14, INA/INB per motor), their current-sense outputs on ADC1/ADC2, the brake
 * release, the E-stop and the drivers' wired-OR fault line. Index 0–4: the joints in Identity's
 * order (waist, shoulder, elbow, wrist pitch, wrist roll); 5: the gripper.
 *
 * Torque is commanded in voltage mode: duty = τ / τ_stall + ω / ω_no-load (the DC motor's
 * torque at a given voltage falls linearly with speed: the back-EMF feed-forward), ω from the
 * encoder's counts over the last tick, recomputed at every tick (a host that stalls does not
 * leave a stale feed-forward driving a joint). The electrical facts below (stall current, the
 * shields' current-sense gain, the gripper's travel per count) are assumptions until measured
 * (docs/firmware.md, "What to measure").
 *
 * Outputs off (protocol.md §6) on a VNH5019 is INA = INB = 0 with PWM held high: both low-side
 * switches on, the winding shorted ("brake to GND", the datasheet's truth table). A low PWM
 * input turns both low sides off and the winding floats: that is the on state's zero duty, never
 * the off state. The brake release is low whenever the outputs are off or the E-stop loop is
 * open, whatever the core asked. */
#include <string.h>

#include "../../core/hal.h"
#include "../../core/protocol.h"
#include "cortex_m.h"
#include "hal_stm32.h"
#include "stm32f4.h"

#define MOTORS 6u
#define GRIPPER 5u
#define PWM_ARR 4199u                    /* 84 MHz / 4200 = 20 kHz */
#define PWM_HIGH (PWM_ARR + 1u)          /* a compare above the period: the output stays high */
#define CS_MV_PER_A 140u                 /* the VNH5019 shield's current-sense gain */
#define ADC_FULL_MV 3300u
#define OVERCURRENT_MA 8000u             /* above the motors' stall current, below the
                                            VNH5019's 12 A: a short or a jammed gearbox */
#define ADC_SILENT_TICKS 2u              /* ticks without a current sample: the sensing is dead */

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
} motor_t;

#define PIN(port, n, af) {GPIO##port##_BASE, (n), (af)}
static const motor_t MOTOR[MOTORS] = {
    {TIM1_BASE, PIN(A, 8, 1), PIN(A, 9, 1), TIM10_BASE, 1, PIN(B, 8, 3), PIN(C, 8, 0),
     PIN(C, 9, 0), 3000, 942.0f / 150.0f},
    {TIM2_BASE, PIN(A, 15, 1), PIN(B, 3, 1), TIM11_BASE, 1, PIN(B, 9, 3), PIN(C, 10, 0),
     PIN(C, 11, 0), 3000, 942.0f / 300.0f},
    {TIM3_BASE, PIN(B, 4, 2), PIN(B, 5, 2), TIM12_BASE, 1, PIN(B, 14, 9), PIN(C, 12, 0),
     PIN(D, 2, 0), 3000, 942.0f / 200.0f},
    {TIM4_BASE, PIN(B, 6, 2), PIN(B, 7, 2), TIM12_BASE, 2, PIN(B, 15, 9), PIN(A, 10, 0),
     PIN(A, 11, 0), 3000, 942.0f / 100.0f},
    {TIM5_BASE, PIN(A, 0, 2), PIN(A, 1, 2), TIM13_BASE, 1, PIN(A, 6, 9), PIN(A, 12, 0),
     PIN(B, 2, 0), 3000, 942.0f / 60.0f},
    {TIM8_BASE, PIN(C, 6, 3), PIN(C, 7, 3), TIM14_BASE, 1, PIN(A, 7, 9), PIN(B, 12, 0),
     PIN(B, 13, 0), 1500, 0.0f},                /* the gripper */
};
static const pin_t CURRENT_SENSE[MOTORS] = {          /* ADC channels 10–13 (ADC1), 8–9 (ADC2) */
    PIN(C, 0, 0), PIN(C, 1, 0), PIN(C, 2, 0), PIN(C, 3, 0), PIN(B, 0, 0), PIN(B, 1, 0),
};
static const pin_t BRAKE_RELEASE = PIN(B, 10, 0);      /* high: brakes released */
static const pin_t ESTOP_OPEN = PIN(C, 4, 0);          /* high: the E-stop loop is open */
static const pin_t DRIVER_OK = PIN(C, 5, 0);           /* low: a VNH5019's EN/DIAG pulled down */
#define GRIPPER_UM_PER_COUNT_X1000 50u                  /* 0.05 µm a count (assumed) */

/* What the current-sense interrupt (TIM12's update) adds up between two ticks. */
static volatile struct {
    uint32_t sum[MOTORS];                /* ADC counts */
    uint32_t peak[MOTORS];
    uint32_t samples;
} adc;

/* The tick's and the core's (never at once: main.c masks the tick while the core runs). */
static struct {
    uint8_t joints;                      /* the board's joints (≤ 5: the gripper is index 5) */
    uint32_t counts_per_rev[MOTORS];     /* the board config's */
    uint32_t stall[MOTORS];              /* the torque limit [µN·m], the gripper's stall [mN] */
    uint16_t last_cnt[MOTORS];
    int32_t count[MOTORS];               /* the 16-bit counters extended to 32 bits */
    float rate_rad_s[MOTORS];            /* over the last tick */
    bool forward[MOTORS];                /* the direction driven (the sense's sign) */
    uint32_t current_ma[MOTORS];         /* the last tick's mean */
    bool overcurrent;                    /* a sample in the last tick above OVERCURRENT_MA */
    uint32_t ticks_without_samples;
    bool joints_on, gripper_on;          /* the outputs the core set, refreshed every tick */
    int16_t torque_mnm[MOTORS];
    int32_t gripper_force_mn;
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
    TIM_CCR(t, m->pwm_channel) = PWM_HIGH;                  /* off: braking, from the start */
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
            adc.sum[i] += raw[i];
            if (raw[i] > adc.peak[i]) {
                adc.peak[i] = raw[i];
            }
        }
        adc.samples++;
        ADC_SR(ADC1_BASE) = 0u;
        ADC_SR(ADC2_BASE) = 0u;
    }
    ADC_CR2(ADC1_BASE) |= ADC_CR2_JSWSTART;
    ADC_CR2(ADC2_BASE) |= ADC_CR2_JSWSTART;
}

/* An ADC result [0, 4095] as the current [mA]: 64-bit, as 4095 × 3.3 V × 10⁶ does not fit in
 * 32 bits (the full scale is 23.6 A). */
static uint32_t milliamps(uint32_t counts)
{
    return (uint32_t)((uint64_t)counts * ADC_FULL_MV * 1000u / (4095u * CS_MV_PER_A));
}

static bool estop_open(void) { return gpio_read(ESTOP_OPEN.port, ESTOP_OPEN.pin); }

static void motor_off(const motor_t *m)
{
    gpio_write(m->ina.port, m->ina.pin, false);             /* no high side first … */
    gpio_write(m->inb.port, m->inb.pin, false);
    TIM_CCR(m->pwm_timer, m->pwm_channel) = PWM_HIGH;       /* … then both low sides on (at
                                                               the next PWM period, ≤ 50 µs) */
}

/* A motor on at duty [−1, 1] (clipped), or off; off too while the E-stop loop is open. */
static void drive(size_t i, bool on, float duty)
{
    const motor_t *m = &MOTOR[i];
    bool forward = duty >= 0.0f;
    float magnitude = forward ? duty : -duty;
    io.forward[i] = forward;
    if (!on || estop_open()) {
        motor_off(m);
        return;
    }
    if (magnitude > 1.0f) {
        magnitude = 1.0f;
    }
    gpio_write(m->ina.port, m->ina.pin, magnitude > 0.0f && forward);
    gpio_write(m->inb.port, m->inb.pin, magnitude > 0.0f && !forward);
    TIM_CCR(m->pwm_timer, m->pwm_channel) = (uint32_t)(magnitude * (float)(PWM_ARR + 1u));
}

/* part / whole, 0 for a whole of 0 (a config without that limit drives nothing). */
static float share(float part, uint32_t whole)
{
    return whole != 0u ? part / (float)whole : 0.0f;
}

/* The joints' duty: the torque over the stall torque plus the back-EMF's share at the speed. */
static float joint_duty(size_t i)
{
    return share((float)io.torque_mnm[i] * 1000.0f, io.stall[i]) +
           io.rate_rad_s[i] / MOTOR[i].no_load_rad_s;
}

/* The joints' outputs and the brake release as the core last set them, at this tick's speeds
 * and E-stop input. */
static void refresh_joints(void)
{
    for (size_t i = 0; i < io.joints; i++) {
        drive(i, io.joints_on, joint_duty(i));
    }
    gpio_write(BRAKE_RELEASE.port, BRAKE_RELEASE.pin, io.joints_on && !estop_open());
}

static void refresh_gripper(void)
{
    drive(GRIPPER, io.gripper_on, share((float)io.gripper_force_mn, io.stall[GRIPPER]));
}

/* Every output: at each tick, and at each joints' update (a Command, a fault), so that an
 * E-stop opened since the tick cuts the gripper too at once. The gripper's own loop, which
 * sets its output at every tick, refreshes the gripper alone. */
static void refresh_outputs(void)
{
    refresh_joints();
    refresh_gripper();
}

void stm32_joints_init(const bridge_config_t *cfg)
{
    memset(&io, 0, sizeof io);
    memset(io.forward, true, sizeof io.forward);
    io.joints = cfg->n < GRIPPER ? cfg->n : (uint8_t)GRIPPER;   /* the wiring's 5 + 1 */
    for (size_t i = 0; i < io.joints; i++) {
        io.counts_per_rev[i] = cfg->counts_per_rev[i];
        io.stall[i] = (uint32_t)cfg->torque_limit_mnm[i] * 1000u;
    }
    io.stall[GRIPPER] = (uint32_t)cfg->gripper_force_limit_cn * 10u;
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
        motor_off(&MOTOR[i]);
    }
    adc_init();
}

/* The tick's currents: the mean and the peak of the samples since the last tick. */
static void take_currents(void)
{
    uint32_t sum[MOTORS], peak[MOTORS], samples;
    irq_disable();                        /* the current-sense interrupt adds to these */
    for (size_t i = 0; i < MOTORS; i++) {
        sum[i] = adc.sum[i];
        peak[i] = adc.peak[i];
        adc.sum[i] = 0u;
        adc.peak[i] = 0u;
    }
    samples = adc.samples;
    adc.samples = 0u;
    irq_enable();
    io.overcurrent = false;
    for (size_t i = 0; i < MOTORS; i++) {
        io.current_ma[i] = samples ? milliamps(sum[i] / samples) : 0u;
        io.overcurrent = io.overcurrent || milliamps(peak[i]) > OVERCURRENT_MA;
    }
    if (samples != 0u) {
        io.ticks_without_samples = 0u;
    } else if (io.ticks_without_samples < ADC_SILENT_TICKS) {
        io.ticks_without_samples++;
    }
}

/* Once a tick, before the core's: the counters extended, the speeds and currents over it, the
 * outputs driven again at the new speed. */
void stm32_joints_tick(void)
{
    for (size_t i = 0; i < MOTORS; i++) {
        uint16_t cnt = (uint16_t)TIM_CNT(MOTOR[i].encoder_timer);
        int16_t delta = (int16_t)(uint16_t)(cnt - io.last_cnt[i]);
        io.last_cnt[i] = cnt;
        io.count[i] += delta;
        if (io.counts_per_rev[i] != 0u) {
            io.rate_rad_s[i] = (float)delta * 6.2831853f * (float)TICK_HZ /
                               (float)io.counts_per_rev[i];
        }
    }
    take_currents();
    refresh_outputs();
}

/* A motor's torque [µN·m] (the gripper's force [mN]) from its current, signed by the direction
 * driven (the VNH5019 senses the high side's current, not its direction). */
static int32_t from_current(size_t i)
{
    int32_t v = (int32_t)((int64_t)io.current_ma[i] * io.stall[i] / MOTOR[i].stall_current_ma);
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
    for (size_t i = 0; i < n && i < io.joints; i++) {
        counts[i] = count_now(i);
    }
}

void hal_read_torque_unm(bridge_hal_t *hal, int32_t *torque_unm, uint8_t n)
{
    (void)hal;
    for (size_t i = 0; i < n && i < io.joints; i++) {
        torque_unm[i] = from_current(i);
    }
}

void hal_set_joint_outputs(bridge_hal_t *hal, bool on, const int16_t *torque_mnm, uint8_t n)
{
    (void)hal;
    io.joints_on = on;
    for (size_t i = 0; i < n && i < io.joints; i++) {
        io.torque_mnm[i] = on ? torque_mnm[i] : 0;
    }
    refresh_outputs();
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
    io.gripper_on = on;
    io.gripper_force_mn = on ? force_mn : 0;
    refresh_gripper();
}

uint16_t hal_fault_inputs(bridge_hal_t *hal)
{
    (void)hal;
    uint16_t bits = io.overcurrent ? BP_OVERCURRENT : 0u;
    if (estop_open() || !gpio_read(DRIVER_OK.port, DRIVER_OK.pin)) {
        bits |= BP_DRIVER_FAULT;          /* the E-stop cuts the drivers' supply */
    }
    if (io.ticks_without_samples >= ADC_SILENT_TICKS) {
        bits |= BP_DRIVER_FAULT;          /* no current sense: no over-current trip either */
    }
    return bits;
}

bool stm32_joints_lockstep(void) { return false; }       /* a real arm keeps its own time */

void hal_lockstep_period(bridge_hal_t *hal) { (void)hal; }  /* never: no BP_CAP_LOCKSTEP */

/* ---- the fault handler ------------------------------------------------------------------ */

/* One motor off with stores to constant addresses: the table is const, so each line folds to
 * an address and a value (the objdump test of tests/test_stm32_hal.py checks no stack use). */
_Static_assert(MOTORS == 6u, "Fault_Handler turns six motors off");
#define MOTOR_OFF_NOW(k)                                                                      \
    (GPIO_RESET(MOTOR[k].ina.port, MOTOR[k].ina.pin),                                         \
     GPIO_RESET(MOTOR[k].inb.port, MOTOR[k].inb.pin),                                         \
     TIM_CCR(MOTOR[k].pwm_timer, MOTOR[k].pwm_channel) = PWM_HIGH)

void Fault_Handler(void)
{
    irq_disable();
    MOTOR_OFF_NOW(0);
    MOTOR_OFF_NOW(1);
    MOTOR_OFF_NOW(2);
    MOTOR_OFF_NOW(3);
    MOTOR_OFF_NOW(4);
    MOTOR_OFF_NOW(5);
    GPIO_RESET(BRAKE_RELEASE.port, BRAKE_RELEASE.pin);
    stm32_fault_mark = STM32_FAULT_MARK;
    STM32_HALT();                         /* the IWDG resets the chip (≤ 94 ms) */
}
