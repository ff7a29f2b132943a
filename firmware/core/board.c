#include "board.h"

#include <string.h>

#define FAULT_CAUSES (BP_OVERCURRENT | BP_DRIVER_FAULT)
#define UNMS 1000000                 /* µN·m·µs in a µN·m·s */
#define GRIPPER_RATE_SPAN_US 1000u   /* the gripper's speed: its opening's change over ≥ 1 ms */

static bool outputs_on(const bridge_t *b) { return b->enabled && b->faults == 0u; }

uint16_t bridge_status(const bridge_t *b)
{
    uint16_t bits = b->faults;
    if (b->enabled) {
        bits |= BP_ENABLED;
    }
    if (b->torque_clipped) {
        bits |= BP_TORQUE_CLIPPED;
    }
    return bits;
}

/* ---- outputs ----------------------------------------------------------------------------- */

static void apply_joint_outputs(bridge_t *b)
{
    hal_set_joint_outputs(b->hal, outputs_on(b), b->setpoint_mnm, b->cfg.n);
}

/* The gripper's set-point becomes its present opening (§3: never zero, which would close it). */
static void hold_gripper(bridge_t *b)
{
    b->gripper_target_um = hal_gripper_opening_um(b->hal);
}

static void zero_setpoints(bridge_t *b)
{
    memset(b->setpoint_mnm, 0, sizeof b->setpoint_mnm);
}

/* Disabled, by request or a fault: outputs off, set-points zeroed, the gripper held. */
static void outputs_off(bridge_t *b)
{
    b->enabled = false;
    zero_setpoints(b);
    hold_gripper(b);
    apply_joint_outputs(b);
    hal_set_gripper_output(b->hal, false, 0);
}

static void latch(bridge_t *b, uint16_t bits)
{
    b->faults |= (uint16_t)(bits | BP_FAULT_LATCHED);
    outputs_off(b);
}

/* Latches the fault causes present now. */
static void latch_fault_inputs(bridge_t *b)
{
    uint16_t causes = (uint16_t)(hal_fault_inputs(b->hal) & FAULT_CAUSES);
    if (causes != 0u) {
        latch(b, causes);
    }
}

/* ---- the tick ---------------------------------------------------------------------------- */

static void integrate_torque(bridge_t *b, uint32_t dt_us)
{
    int32_t torque_unm[BP_MAX_JOINTS] = {0};
    if (b->cfg.capabilities & BP_CAP_TORQUE_MEASURED) {
        hal_read_torque_unm(b->hal, torque_unm, b->cfg.n);
    } else if (outputs_on(b)) {          /* an echo of the set-points (§3), 0 while off */
        for (size_t i = 0; i < b->cfg.n; i++) {
            torque_unm[i] = (int32_t)b->setpoint_mnm[i] * 1000;
        }
    }
    for (size_t i = 0; i < b->cfg.n; i++) {
        int64_t sum = b->impulse_rem_unm_us[i] + (int64_t)torque_unm[i] * (int64_t)dt_us;
        int64_t whole = sum / UNMS, rem = sum % UNMS;
        if (rem < 0) {                    /* the floor: the remainder in [0, 1 µN·m·s) */
            rem += UNMS;
            whole -= 1;
        }
        b->impulse_unms[i] += whole;
        b->impulse_rem_unm_us[i] = (int32_t)rem;
    }
}

static int32_t round_to_i32(float x)
{
    return (int32_t)(x >= 0.0f ? x + 0.5f : x - 0.5f);
}

/* The force-limited position loop: closing force kp (w − w_set) + kd ẇ, within ± the grasp
 * force (the motor's speed envelope is the motor's own). The speed is the opening's change over
 * spans of at least 1 ms (an emulator's ticks may come closer than a target's). */
static void gripper_loop(bridge_t *b, uint32_t now_us)
{
    int32_t opening_um = hal_gripper_opening_um(b->hal);
    uint32_t span_us = now_us - b->gripper_last_us;
    if (span_us >= GRIPPER_RATE_SPAN_US) {
        b->gripper_rate_m_s = (float)(opening_um - b->gripper_last_um) / (float)span_us;
        b->gripper_last_um = opening_um;
        b->gripper_last_us = now_us;
    }
    if (!outputs_on(b)) {
        return;                          /* the motor is off (outputs_off) */
    }
    float force_n = b->cfg.gripper_kp_n_per_m * (float)(opening_um - b->gripper_target_um) * 1e-6f
                    + b->cfg.gripper_kd_n_s_per_m * b->gripper_rate_m_s;
    float limit_n = (float)b->gripper_grasp_cn * 0.01f;
    if (force_n > limit_n) {
        force_n = limit_n;
    } else if (force_n < -limit_n) {
        force_n = -limit_n;
    }
    hal_set_gripper_output(b->hal, true, round_to_i32(force_n * 1000.0f));
}

/* The impulse brought up to now: the torque since the last integration over the time since.
 * A clock read earlier than the last (the HAL's contract says never; a HAL bug, or a µs clock
 * racing its millisecond interrupt) adds nothing, rather than 2³² µs of torque. */
static void integrate_to(bridge_t *b, uint32_t now)
{
    uint32_t dt_us = now - b->last_tick_us;
    if (dt_us > 0x7FFFFFFFu) {
        return;
    }
    integrate_torque(b, dt_us);
    b->last_tick_us = now;
}

void bridge_tick(bridge_t *b, bool run_watchdog)
{
    uint32_t now = hal_now_us(b->hal);
    integrate_to(b, now);
    latch_fault_inputs(b);
    if (run_watchdog && b->enabled &&
        now - b->last_command_us > (uint32_t)b->watchdog_ms * 1000u) {
        latch(b, BP_WATCHDOG);
    }
    gripper_loop(b, now);
}

/* ---- requests ---------------------------------------------------------------------------- */

/* The impulse whole + rem / 10⁶ [µN·m·s] (rem in [0, 10⁶)) rounded half away from zero, as the
 * wrapping i32 of State: the value is negative exactly when whole is. */
static int32_t impulse_wire(int64_t whole, int32_t rem)
{
    int64_t rounded = whole + (whole < 0 ? rem > UNMS / 2 : rem >= UNMS / 2);
    uint32_t bits = (uint32_t)(uint64_t)rounded;
    return bits <= 0x7FFFFFFFu ? (int32_t)bits : (int32_t)(bits - 0x80000000u) - 0x7FFFFFFF - 1;
}

static uint16_t clamp_u16(int32_t v)
{
    return v < 0 ? 0u : v > 0xFFFF ? 0xFFFFu : (uint16_t)v;
}

static int16_t clamp_i16(int32_t v)
{
    return v < -32767 ? -32767 : v > 32767 ? 32767 : (int16_t)v;
}

/* Divide by 10, rounding half away from zero. */
static int32_t tenths(int32_t v)
{
    return v >= 0 ? (v + 5) / 10 : (v - 5) / 10;
}

/* A message of this type, every field zero. */
static bp_message_t message_of(uint8_t type)
{
    bp_message_t m;
    memset(&m, 0, sizeof m);
    m.type = type;
    return m;
}

static void send(bridge_t *b, const bp_message_t *reply)
{
    size_t len = bp_encode(reply, b->frame);
    hal_uart_write(b->hal, b->frame, len);
}

/* State: the counts latched now, the impulse up to now (§3: to this State's sample, not to the
 * last tick: between ticks a real board's sample is up to a tick later), the gripper, the
 * status. The time is read before the counts: a latch that takes time (the QEMU build's plant
 * link, a round trip to another process, which samples the arm at the time it is asked) must
 * not stamp its counts with when it returned — on a loaded host that was tens of ms, and the
 * host's velocity check saw a jump. */
static void send_state(bridge_t *b, uint16_t seq)
{
    bp_message_t m = message_of(BP_STATE);
    bp_state_t *s = &m.u.state;
    s->seq = seq;
    s->n = b->cfg.n;
    s->time_us = hal_now_us(b->hal);
    hal_read_encoders(b->hal, s->counts, b->cfg.n);
    integrate_to(b, s->time_us);
    for (size_t i = 0; i < b->cfg.n; i++) {
        s->impulse_unms[i] = impulse_wire(b->impulse_unms[i], b->impulse_rem_unm_us[i]);
    }
    s->gripper_opening_10um = clamp_u16(tenths(hal_gripper_opening_um(b->hal)));
    s->gripper_force_cn = clamp_i16(tenths(hal_gripper_force_mn(b->hal)));
    s->status = bridge_status(b);
    s->rx_errors = b->rx.rx_errors;
    send(b, &m);
}

static void send_ack(bridge_t *b, uint8_t request, uint8_t result)
{
    bp_message_t m = message_of(BP_ACK);
    m.u.ack = (bp_ack_t){.request = request, .result = result, .status = bridge_status(b)};
    send(b, &m);
}

static void send_nak(bridge_t *b, uint8_t request, uint8_t reason)
{
    bp_message_t m = message_of(BP_NAK);
    m.u.nak = (bp_nak_t){.request = request, .reason = reason};
    send(b, &m);
}

static void send_identity(bridge_t *b)
{
    bp_message_t m = message_of(BP_IDENTITY);
    bp_identity_t *id = &m.u.identity;
    const bridge_config_t *c = &b->cfg;
    id->version = c->identity_version;
    id->n = c->n;
    id->capabilities = c->capabilities;
    id->max_rate_hz = c->max_rate_hz;
    id->firmware = BRIDGE_FIRMWARE_VERSION;
    hal_read_uid(b->hal, id->uid);
    id->gripper_full_opening_10um = c->gripper_full_opening_10um;
    id->gripper_force_limit_cn = c->gripper_force_limit_cn;
    id->reset_cause = b->reset_cause;
    memcpy(id->counts_per_rev, c->counts_per_rev, sizeof id->counts_per_rev);
    memcpy(id->torque_limit_mnm, c->torque_limit_mnm, sizeof id->torque_limit_mnm);
    send(b, &m);
}

static void on_command(bridge_t *b, const bp_command_t *c)
{
    if (c->n != b->cfg.n) {
        send_nak(b, BP_COMMAND, BP_NAK_BAD_JOINT_COUNT);
        return;
    }
    b->last_command_us = hal_now_us(b->hal);
    b->torque_clipped = false;
    for (size_t i = 0; i < c->n; i++) {
        int16_t limit = (int16_t)b->cfg.torque_limit_mnm[i];
        int16_t t = c->torque_mnm[i];
        if (t > limit || t < -limit) {
            b->torque_clipped = true;
            t = t > limit ? limit : (int16_t)-limit;
        }
        b->setpoint_mnm[i] = t;
    }
    apply_joint_outputs(b);
    int64_t full_um = (int64_t)b->cfg.gripper_full_opening_10um * 10;
    b->gripper_target_um = (int32_t)((full_um * c->gripper + 32767) / 65535);
    if (b->cfg.capabilities & BP_CAP_LOCKSTEP) {
        hal_lockstep_period(b->hal);
        bridge_tick(b, false);
    }
    send_state(b, c->seq);
}

/* The fault inputs are sampled first: a cause that came since the last tick (the E-stop pressed
 * a moment ago) is refused here, not found at the next tick with the outputs already on. */
static void on_enable(bridge_t *b)
{
    latch_fault_inputs(b);
    if (b->faults != 0u) {
        send_ack(b, BP_ENABLE, BP_ACK_REFUSED);
        return;
    }
    b->enabled = true;
    b->last_command_us = hal_now_us(b->hal);
    zero_setpoints(b);                    /* never resume an old set-point */
    hold_gripper(b);
    apply_joint_outputs(b);
    gripper_loop(b, b->last_command_us);
    send_ack(b, BP_ENABLE, BP_ACK_OK);
}

/* Clears what has gone (BOARD_RESET too: the host has been told); a cause still present stays
 * latched (and re-latches at once). */
static void on_clear_fault(bridge_t *b)
{
    b->faults = 0u;
    latch_fault_inputs(b);
    send_ack(b, BP_CLEAR_FAULT, b->faults != 0u ? BP_ACK_REFUSED : BP_ACK_OK);
}

static void on_message(bridge_t *b, const bp_message_t *m)
{
    switch (m->type) {
    case BP_COMMAND:
        on_command(b, &m->u.command);
        return;
    case BP_POLL:
        send_state(b, 0u);
        return;
    case BP_HELLO:
        send_identity(b);
        return;
    case BP_ENABLE:
        on_enable(b);
        return;
    case BP_DISABLE:                       /* Ack OK also with a fault latched (§6) */
        outputs_off(b);
        send_ack(b, BP_DISABLE, BP_ACK_OK);
        return;
    case BP_CLEAR_FAULT:
        on_clear_fault(b);
        return;
    case BP_SET_WATCHDOG:
        if (m->u.timeout_ms < 10u || m->u.timeout_ms > 1000u) {
            send_ack(b, BP_SET_WATCHDOG, BP_ACK_BAD_ARGUMENT);
            return;
        }
        b->watchdog_ms = m->u.timeout_ms;  /* the timer runs on (§6) */
        send_ack(b, BP_SET_WATCHDOG, BP_ACK_OK);
        return;
    case BP_SET_GRIPPER_FORCE:
        if (m->u.force_cn == 0u) {
            send_ack(b, BP_SET_GRIPPER_FORCE, BP_ACK_BAD_ARGUMENT);
            return;
        }
        b->gripper_grasp_cn = m->u.force_cn < b->cfg.gripper_force_limit_cn
                                  ? m->u.force_cn : b->cfg.gripper_force_limit_cn;
        send_ack(b, BP_SET_GRIPPER_FORCE, BP_ACK_OK);
        return;
    case BP_GET_TIMING: {
        bp_message_t timing = message_of(BP_TIMING);
        hal_take_timing(b->hal, &timing.u.timing);
        send(b, &timing);
        return;
    }
    case BP_PING: {
        bp_message_t pong = message_of(BP_PONG);
        pong.u.token = m->u.token;
        send(b, &pong);
        return;
    }
    default:                               /* a device-to-host message */
        send_nak(b, m->type, BP_NAK_UNKNOWN_TYPE);
        return;
    }
}

void bridge_receive(bridge_t *b, const uint8_t *data, size_t len)
{
    bp_message_t m;
    for (size_t i = 0; i < len; i++) {
        switch (bp_receive_byte(&b->rx, data[i], &m)) {
        case BP_RX_MESSAGE:
            on_message(b, &m);
            break;
        case BP_RX_UNUSABLE:
            send_nak(b, m.u.nak.request, m.u.nak.reason);
            break;
        default:
            break;
        }
    }
}

bool bridge_init(bridge_t *b, const bridge_config_t *cfg, bridge_hal_t *hal)
{
    memset(b, 0, sizeof *b);
    if (cfg->n == 0u || cfg->n > BP_MAX_JOINTS || cfg->gripper_force_limit_cn > 32767u) {
        return false;                      /* every force the board reports fits State's i16 */
    }
    for (size_t i = 0; i < cfg->n; i++) {
        if (cfg->counts_per_rev[i] == 0u || cfg->torque_limit_mnm[i] > 32767u) {
            return false;
        }
    }
    b->cfg = *cfg;
    b->hal = hal;
    bp_receiver_init(&b->rx);
    b->watchdog_ms = BP_DEFAULT_WATCHDOG_MS;
    b->gripper_grasp_cn = cfg->gripper_force_cn < cfg->gripper_force_limit_cn
                              ? cfg->gripper_force_cn : cfg->gripper_force_limit_cn;
    uint32_t now = hal_now_us(hal);
    b->last_tick_us = now;
    b->last_command_us = now;
    b->gripper_last_us = now;
    b->gripper_last_um = hal_gripper_opening_um(hal);
    outputs_off(b);                        /* power-up: off, the gripper's set-point its opening */
    b->reset_cause = hal_reset_cause(hal);
    if (b->reset_cause != BP_RESET_POWER_ON) {
        b->faults = BP_BOARD_RESET | BP_FAULT_LATCHED;   /* the board reset itself: latched */
    }
    return true;
}
