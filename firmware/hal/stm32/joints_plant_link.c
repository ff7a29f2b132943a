/* The QEMU build's joints: the simulated arm (sim_backend/plant_link.py) over the plant link
 * (docs/firmware.md, "The plant link"). QEMU has no motors and its timers no encoder mode,
 * so where the NUCLEO reads timers and an ADC and drives PWM, this build asks the simulated arm:
 * every exchange sends the outputs as they are now with the board's µs clock, the arm advances
 * to that time under the outputs it had and takes the new ones, and answers with what the board
 * reads. An exchange runs when the core samples the encoders (a Command, a Poll) and at a tick
 * with none since the last, so the arm's time is the firmware's clock and every sample is the
 * arm at that moment.
 *
 * The link is a pair of named pipes opened through ARM semihosting (QEMU's
 * -semihosting-config target=native; the folder comes as the command line), not a second
 * USART: QEMU's USART takes one byte per round trip between its I/O thread and the CPU
 * (~60 µs each, measured), so an Inputs frame took 4 ms; a semihosting read takes a whole frame.
 *
 * Frames as on the host link (COBS, payload ‖ CRC-32 LE, 0x00), little-endian payloads:
 *   Outputs  board → arm  0x01 ‖ time_us u32 ‖ flags u8 (1 joints on, 2 gripper on)
 *                         ‖ n u8 ‖ n × torque i16 [mN·m] ‖ gripper force i32 [mN]
 *   Inputs   arm → board  0x81 ‖ time_us u32 (the Outputs' it answers) ‖ n × count i32
 *                         ‖ n × torque i32 [µN·m] ‖ opening i32 [µm] ‖ force i32 [mN]
 *                         ‖ fault bits u16
 * A link that ends or answers wrongly is the drivers' fault line: BP_DRIVER_FAULT until an
 * exchange succeeds.
 *
 * Lock-step (the command line's second word `lockstep`: `autarep emulate serial --board qemu
 * --lockstep`): the board's clock is the arm's, the Inputs' time_us; an exchange samples the arm
 * where it is, and the core's hal_lockstep_period sends flag 4 (advance): the arm takes the
 * outputs and advances one control period under them, as the C board's emulator does — so a
 * lock-step run of the ARM binary is the C board's, to the count and the µN·m·s. */
#include <string.h>

#include "../../core/cobs.h"
#include "../../core/hal.h"
#include "../../core/protocol.h"
#include "hal_stm32.h"

#define PLANT_OUTPUTS 0x01u
#define PLANT_INPUTS 0x81u
#define FLAG_JOINTS_ON 0x01u
#define FLAG_GRIPPER_ON 0x02u
#define FLAG_ADVANCE 0x04u                /* lock-step: advance one period under these outputs */
#define INPUTS_LEN(n) (1u + 4u + 8u * (n) + 4u + 4u + 2u)
#define CHUNK_MAX COBS_ENCODED_MAX(INPUTS_LEN(BP_MAX_JOINTS) + 4u)

#define SYS_OPEN 0x01
#define SYS_WRITE 0x05
#define SYS_READ 0x06
#define SYS_GET_CMDLINE 0x15
#define OPEN_READ 0                      /* the modes of SYS_OPEN: "rb", "wb" */
#define OPEN_WRITE 4

static struct {
    bool joints_on, gripper_on;
    uint8_t n;
    int16_t torque_mnm[BP_MAX_JOINTS];
    int32_t gripper_force_cmd_mn;
    int32_t counts[BP_MAX_JOINTS];
    int32_t torque_unm[BP_MAX_JOINTS];
    int32_t opening_um, force_mn;
    uint16_t faults;
    bool lost;                           /* the latest exchange failed */
    bool lockstep;                       /* the arm steps one period per Command */
    uint32_t clock_us;                   /* lock-step: the arm's clock, the latest Inputs' */
    bool exchanged;                      /* since the last tick */
    int to_arm, from_arm;                /* semihosting handles */
} arm;
static uint8_t chunk[CHUNK_MAX];
static size_t chunk_len;

/* One semihosting call (ARM's semihosting spec: BKPT 0xAB on M-profile, op in r0, the block of
 * arguments at r1, the result in r0). */
static int32_t semihost(int32_t op, const void *args)
{
    register int32_t r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = args;
    __asm__ volatile("bkpt 0xab" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

static int open_pipe(const char *folder, size_t folder_len, const char *name, int32_t mode)
{
    static char path[160];
    size_t name_len = strlen(name);
    if (folder_len + 1u + name_len >= sizeof path) {
        return -1;
    }
    memcpy(path, folder, folder_len);
    path[folder_len] = '/';
    memcpy(&path[folder_len + 1u], name, name_len + 1u);
    uint32_t args[3] = {(uint32_t)(uintptr_t)path, (uint32_t)mode,
                        (uint32_t)(folder_len + 1u + name_len)};
    return (int)semihost(SYS_OPEN, args);
}

static void send_outputs(uint32_t now_us, uint8_t extra_flags)
{
    uint8_t raw[1u + 4u + 1u + 1u + 2u * BP_MAX_JOINTS + 4u + 4u];
    uint8_t *p = raw;
    *p++ = PLANT_OUTPUTS;
    p = bp_put_u32(p, now_us);
    *p++ = (uint8_t)((arm.joints_on ? FLAG_JOINTS_ON : 0u) |
                     (arm.gripper_on ? FLAG_GRIPPER_ON : 0u) | extra_flags);
    *p++ = arm.n;
    for (size_t i = 0; i < arm.n; i++) {
        p = bp_put_u16(p, (uint16_t)arm.torque_mnm[i]);
    }
    p = bp_put_u32(p, (uint32_t)arm.gripper_force_cmd_mn);
    uint8_t frame[COBS_ENCODED_MAX(sizeof raw) + 1u];
    size_t framed = bp_frame(raw, (size_t)(p - raw), frame);       /* the CRC goes after p */
    uint32_t args[3] = {(uint32_t)arm.to_arm, (uint32_t)(uintptr_t)frame, (uint32_t)framed};
    if (semihost(SYS_WRITE, args) != 0) {
        arm.lost = true;
    }
}

/* A complete chunk: true when it is the Inputs answering now_us (stored); in lock-step any
 * time, the arm's clock. */
static bool take_inputs(uint32_t now_us)
{
    uint8_t raw[CHUNK_MAX];
    size_t len;
    if (bp_unframe(chunk, chunk_len, raw, &len) != BP_FRAME_MESSAGE ||
        len != INPUTS_LEN(arm.n) || raw[0] != PLANT_INPUTS ||
        (!arm.lockstep && bp_get_u32(&raw[1]) != now_us)) {
        return false;
    }
    arm.clock_us = bp_get_u32(&raw[1]);
    const uint8_t *p = &raw[5];
    for (size_t i = 0; i < arm.n; i++, p += 4) {
        arm.counts[i] = (int32_t)bp_get_u32(p);
    }
    for (size_t i = 0; i < arm.n; i++, p += 4) {
        arm.torque_unm[i] = (int32_t)bp_get_u32(p);
    }
    arm.opening_um = (int32_t)bp_get_u32(p);
    arm.force_mn = (int32_t)bp_get_u32(p + 4);
    arm.faults = bp_get_u16(p + 8);
    return true;
}

/* Send the outputs, read until the answer (the pipe's read returns what the arm wrote: the
 * whole frame, or its first part). */
static void exchange(uint8_t extra_flags)
{
    uint32_t now_us = hal_now_us(&stm32_hal);
    arm.exchanged = true;
    arm.lost = false;
    send_outputs(now_us, extra_flags);
    uint8_t got[CHUNK_MAX];
    while (!arm.lost) {
        uint32_t args[3] = {(uint32_t)arm.from_arm, (uint32_t)(uintptr_t)got, sizeof got};
        int32_t unread = semihost(SYS_READ, args);
        if (unread < 0 || (size_t)unread >= sizeof got) {
            arm.lost = true;              /* an error, or the end: the arm's process ended */
            break;
        }
        for (size_t i = 0; i < sizeof got - (size_t)unread; i++) {
            if (got[i] != 0u) {
                if (chunk_len < sizeof chunk) {
                    chunk[chunk_len] = got[i];
                }
                chunk_len++;              /* an over-long chunk fails to decode */
                continue;
            }
            bool answered = chunk_len <= sizeof chunk && take_inputs(now_us);
            chunk_len = 0;
            if (answered) {
                return;
            }
        }
    }
}

/* The command line (QEMU's -semihosting-config arg=FOLDER[,arg=lockstep]): the link's folder,
 * then `lockstep` or nothing. Read once, at the first call (before the HAL's clock is used). */
static const char *command_line(size_t *folder_len)
{
    static char line[160];
    static bool read;
    static bool ok;
    if (!read) {
        read = true;
        uint32_t args[2] = {(uint32_t)(uintptr_t)line, sizeof line};
        ok = semihost(SYS_GET_CMDLINE, args) == 0;
        char *space = strchr(line, ' ');
        arm.lockstep = ok && space != NULL && strcmp(space + 1, "lockstep") == 0;
    }
    const char *space = strchr(line, ' ');
    *folder_len = space != NULL ? (size_t)(space - line) : strlen(line);
    return ok ? line : NULL;
}

bool stm32_joints_lockstep(void)
{
    size_t len;
    (void)command_line(&len);
    return arm.lockstep;
}

bool stm32_plant_clock_us(uint32_t *now_us)
{
    *now_us = arm.clock_us;
    return arm.lockstep;
}

/* The board powers up once the arm's end of both pipes is open. */
void stm32_joints_init(const bridge_config_t *cfg)
{
    arm.n = cfg->n;
    size_t len;
    const char *folder = command_line(&len);
    if (folder == NULL) {
        arm.lost = true;
        return;
    }
    arm.to_arm = open_pipe(folder, len, "to_arm", OPEN_WRITE);
    arm.from_arm = open_pipe(folder, len, "from_arm", OPEN_READ);
    if (arm.to_arm < 0 || arm.from_arm < 0) {
        arm.lost = true;
        return;
    }
    exchange(0u);
}

/* At a tick with no exchange since the last (a Command's sample is one): the arm brought to
 * now, so the tick's reads (currents, the gripper, the fault lines) are of now. */
void stm32_joints_tick(void)
{
    if (!arm.exchanged) {
        exchange(0u);
    }
    arm.exchanged = false;
}

/* ---- core/hal.h: the joints, the gripper, the fault inputs ------------------------------ */

void hal_read_encoders(bridge_hal_t *hal, int32_t *counts, uint8_t n)
{
    (void)hal;
    (void)n;                              /* the board's, as given to stm32_joints_init */
    exchange(0u);
    memcpy(counts, arm.counts, (size_t)n * sizeof *counts);
}

void hal_read_torque_unm(bridge_hal_t *hal, int32_t *torque_unm, uint8_t n)
{
    (void)hal;
    memcpy(torque_unm, arm.torque_unm, (size_t)n * sizeof *torque_unm);
}

void hal_set_joint_outputs(bridge_hal_t *hal, bool on, const int16_t *torque_mnm, uint8_t n)
{
    (void)hal;
    arm.joints_on = on;
    memcpy(arm.torque_mnm, torque_mnm, (size_t)n * sizeof *torque_mnm);
}

int32_t hal_gripper_opening_um(bridge_hal_t *hal) { (void)hal; return arm.opening_um; }
int32_t hal_gripper_force_mn(bridge_hal_t *hal) { (void)hal; return arm.force_mn; }

void hal_set_gripper_output(bridge_hal_t *hal, bool on, int32_t force_mn)
{
    (void)hal;
    arm.gripper_on = on;
    arm.gripper_force_cmd_mn = force_mn;
}

uint16_t hal_fault_inputs(bridge_hal_t *hal)
{
    (void)hal;
    return (uint16_t)(arm.faults | (arm.lost ? BP_DRIVER_FAULT : 0u));
}

void hal_lockstep_period(bridge_hal_t *hal)
{
    (void)hal;
    exchange(FLAG_ADVANCE);
}
