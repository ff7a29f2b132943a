"""The CANopen facts the CAN backend and the emulated drives share (docs/can.md): the CiA 402
drive state machine (controlword commands, statusword states), the object dictionary entries
used, the PDO layout, EMCY error codes and their meanings, and the bus load of one period.

The protocol itself (NMT, SDO, PDO, SYNC, EMCY, heartbeat) is the ``canopen`` library's; this
module only names what this project uses of it.
"""

from __future__ import annotations

import struct
from importlib import resources
from typing import Any

# one joint drive's dictionary, and the gripper's
EDS_FILE = str(resources.files("autarep_hw.drivers") / "cia402_servo.eds")
GRIPPER_EDS_FILE = str(resources.files("autarep_hw.drivers") / "cia402_gripper.eds")

# -- objects (CiA 301 communication, CiA 402 drive profile) --------------------------------------
DEVICE_TYPE = 0x1000                  # low 16 bits: the profile number, 402
PRODUCER_HEARTBEAT_MS = 0x1017
CONTROLWORD = 0x6040
STATUSWORD = 0x6041
MODES_OF_OPERATION = 0x6060
MODES_OF_OPERATION_DISPLAY = 0x6061
POSITION_ACTUAL = 0x6064              # encoder increments, INTEGER32
VELOCITY_ACTUAL = 0x606C              # increments per second, INTEGER32
TARGET_TORQUE = 0x6071                # per mille of the rated torque, INTEGER16
MAX_TORQUE = 0x6072                   # per mille of the rated torque, UNSIGNED16
RATED_TORQUE = 0x6076                 # mN·m, UNSIGNED32
TORQUE_ACTUAL = 0x6077                # per mille of the rated torque, INTEGER16
TARGET_POSITION = 0x607A              # the gripper's opening set-point [µm], INTEGER32
SOFTWARE_POSITION_LIMIT = 0x607D      # the gripper's: sub 1 closed, sub 2 fully open [µm]
ENCODER_RESOLUTION = 0x608F           # sub 1 increments per sub 2 motor revolutions
GEAR_RATIO = 0x6091                   # sub 1 motor revolutions per sub 2 shaft revolutions
SUPPORTED_DRIVE_MODES = 0x6502
IDENTITY = 0x1018                     # sub 1 vendor ID, 2 product code, 4 serial number
LOCKSTEP_EMULATION = 0x2000           # manufacturer object of the emulated drives only
# The emulated drives' 0x1018 vendor ID: "AUTR" in ASCII. CiA assigns vendor IDs in sequence
# from small numbers, so no real drive says this by accident; only a drive that says it is
# asked for 0x2000 (manufacturer-specific: on any other drive absent or something else)
EMULATOR_VENDOR_ID = 0x4155_5452
# SDO abort codes of an object a drive does not have (CiA 301)
OBJECT_DOES_NOT_EXIST = 0x0602_0000
SUBINDEX_DOES_NOT_EXIST = 0x0609_0011

CYCLIC_SYNCHRONOUS_TORQUE = 10        # 0x6060 value; bit 9 of 0x6502
CST_SUPPORTED = 1 << 9
CYCLIC_SYNCHRONOUS_POSITION = 8       # the gripper's mode; bit 7 of 0x6502
CSP_SUPPORTED = 1 << 7
PROFILE_402 = 402

# the PDO layout the backend configures: what it sends and receives every period
RPDO1 = (CONTROLWORD, TARGET_TORQUE)
TPDO1 = (POSITION_ACTUAL, VELOCITY_ACTUAL)
TPDO2 = (STATUSWORD, TORQUE_ACTUAL)
GRIPPER_RPDO1 = (CONTROLWORD, TARGET_POSITION)      # the gripper's; its TPDOs are the joints'


# -- the state machine ----------------------------------------------------------------------------
SHUTDOWN = 0x06                      # → ready to switch on (power stage off)
SWITCH_ON = 0x07                     # → switched on
ENABLE_OPERATION = 0x0F              # → operation enabled (torque follows the target)
DISABLE_VOLTAGE = 0x00               # → switch on disabled
FAULT_RESET = 0x80                   # fault → switch on disabled, on the rising edge

# (mask, value, name) of the statusword, in the order CiA 402 lists them
STATES = (
    (0x4F, 0x00, "not ready to switch on"),
    (0x4F, 0x40, "switch on disabled"),
    (0x6F, 0x21, "ready to switch on"),
    (0x6F, 0x23, "switched on"),
    (0x6F, 0x27, "operation enabled"),
    (0x6F, 0x07, "quick stop active"),
    (0x4F, 0x0F, "fault reaction active"),
    (0x4F, 0x08, "fault"),
)
STATUSWORD_OF = {name: value for _, value, name in STATES}
VOLTAGE_ENABLED = 0x10               # statusword bit 4
REMOTE = 0x200                       # statusword bit 9: the drive follows the bus


def state_name(statusword: int) -> str:
    """The CiA 402 state a statusword shows, e.g. ``"operation enabled"``."""
    for mask, value, name in STATES:
        if statusword & mask == value:
            return name
    return "unknown"


def next_state(state: str, controlword: int) -> str | None:
    """The state a controlword takes the drive to from ``state`` (the transitions of CiA 402
    with quick stop and halt left out); None: no transition."""
    if controlword & FAULT_RESET:
        return "switch on disabled" if state == "fault" else None
    if controlword & 0x02 == 0:                                # disable voltage
        return "switch on disabled" if state in (
            "ready to switch on", "switched on", "operation enabled",
            "quick stop active") else None
    if controlword & 0x04 == 0:                                # quick stop
        return {"ready to switch on": "switch on disabled",
                "switched on": "switch on disabled",
                "operation enabled": "quick stop active"}.get(state)
    command = controlword & 0x0F
    if command == SHUTDOWN:
        return "ready to switch on" if state in (
            "switch on disabled", "switched on", "operation enabled") else None
    if command == SWITCH_ON:
        return "switched on" if state in ("ready to switch on", "operation enabled") else None
    if command == ENABLE_OPERATION:
        return "operation enabled" if state in ("switched on", "quick stop active") else None
    return None


# -- EMCY ---------------------------------------------------------------------------------------
# error codes of CiA 301 / CiA 402 that a drive sends; the classes (high byte) cover the rest
ERROR_MEANINGS = {
    0x2310: "continuous over-current",
    0x2320: "short circuit at the motor outputs",
    0x3210: "DC link over-voltage",
    0x3220: "DC link under-voltage",
    0x4310: "drive over-temperature",
    0x5530: "EEPROM fault",
    0x7305: "incremental encoder 1 fault",
    0x8110: "CAN overrun (objects lost)",
    0x8130: "life guard or heartbeat error",
    0x8140: "recovered from bus off",
    0x8250: "RPDO timeout (the host stopped commanding)",
    0x8611: "following error",
    0xFF00: "device specific",
}
ERROR_CLASSES = {
    0x10: "generic error", 0x20: "current", 0x30: "voltage", 0x40: "temperature",
    0x50: "device hardware", 0x60: "device software", 0x70: "additional modules",
    0x80: "monitoring", 0x81: "communication", 0x82: "protocol error", 0x90: "external error",
    0xF0: "additional functions", 0xFF: "device specific",
}


def error_meaning(code: int) -> str:
    """What an EMCY error code means, e.g. ``0x2310`` → ``"continuous over-current"``."""
    if code in ERROR_MEANINGS:
        return ERROR_MEANINGS[code]
    high = code >> 8
    return ERROR_CLASSES.get(high, ERROR_CLASSES.get(high & 0xF0, "unknown error"))


# -- PDO data -----------------------------------------------------------------------------------
_CODES = {(8, True): "b", (8, False): "B", (16, True): "h", (16, False): "H",
          (32, True): "i", (32, False): "I"}


def pdo_layout(pdo_map: Any) -> tuple[struct.Struct, tuple[int, ...]]:
    """A canopen ``PdoMap``'s data as one ``struct`` (little endian, whole bytes) and the object
    indices in order: one pack or unpack per frame instead of one canopen variable per field."""
    from canopen.objectdictionary import SIGNED_TYPES
    codes, indices = [], []
    for var in pdo_map.map:
        code = _CODES.get((var.length, var.od.data_type in SIGNED_TYPES))
        if code is None or var.offset % 8:
            raise ValueError(f"{pdo_map.name}: {var.name} is {var.length} bits at bit "
                             f"{var.offset}; only whole 8/16/32-bit fields are supported")
        codes.append(code)
        indices.append(var.index)
    return struct.Struct("<" + "".join(codes)), tuple(indices)


# -- the bus ------------------------------------------------------------------------------------
def frame_bits(data_bytes: int, worst_case: bool = False) -> int:
    """Bits on the wire of one CAN 2.0A data frame (11-bit identifier) with ``data_bytes`` of
    data, interframe space included: 47 + 8·n, plus at worst one stuff bit per four bits of
    the 34 + 8·n bits that are stuffed."""
    bits = 47 + 8 * data_bytes
    return bits + (34 + 8 * data_bytes - 1) // 4 if worst_case else bits


def period_bits(drives: int, worst_case: bool = False, gripper: bool = False,
                gripper_every: int = 1) -> float:
    """Bits of one control period, on average: a 4-byte RPDO per joint drive, a SYNC without
    counter, an 8-byte TPDO1 and a 4-byte TPDO2 per drive; with the ``gripper`` drive its two
    TPDOs every ``gripper_every``-th period (its RPDO goes only when its set-point changes;
    that, and heartbeats at a few per second, are left out)."""
    tpdos = frame_bits(8, worst_case) + frame_bits(4, worst_case)
    bits = drives * (frame_bits(4, worst_case) + tpdos) + frame_bits(0, worst_case)
    return bits + (tpdos / gripper_every if gripper else 0)


def max_rate_hz(drives: int, bitrate: int, gripper: bool = False,
                gripper_every: int = 1) -> float:
    """The highest loop rate [Hz] the bus carries with every frame at its worst-case length."""
    return bitrate / period_bits(drives, True, gripper, gripper_every)
