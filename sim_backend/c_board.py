"""The firmware's C core as an emulated board (``autarep emulate serial --board c``).

The core (firmware/core) is the whole board's behaviour; here it is built for Linux with the
host HAL (firmware/hal/host) into a shared library and called through ctypes. Before each call
the HAL's inputs are filled from the simulated arm (``BoardArm``, the same plant, encoders,
brakes and gripper the Python board drives): the clock, each drive's torque over the last
tick, the gripper's opening and force, the fault lines; after it the outputs (the joints'
torques, the gripper's force) drive the arm's next stretch, and the bytes the core wrote to
its UART are the reply frames. The core samples the encoders and (in lock-step) advances the
arm through two callbacks, at the moments it would on a board.

The library is built on first use (``make -C firmware host``, or ``make firmware-host``).
With ``AUTAREP_FIRMWARE_SANITIZE=1`` a process whose AddressSanitizer runtime is loaded (a
child started with ``sanitizer_env``) loads the ASan + UBSan build instead: a memory error or
undefined behaviour in the core then aborts the emulator, and the host sees the link lost.
"""

from __future__ import annotations

import ctypes
import fcntl
import os
import shutil
import subprocess
from pathlib import Path
from typing import Any

import numpy as np

from autarep_hw.config import ExperimentConfig
from autarep_hw.drivers import protocol as p
from autarep_hw.errors import ConfigError
from autarep_hw.sim_backend.bridge_emulator import EmulatedBoard

FIRMWARE_DIR = Path(__file__).resolve().parents[1] / "firmware"
SANITIZE_ENV = "AUTAREP_FIRMWARE_SANITIZE"
MAX_JOINTS = p.MAX_JOINTS
TX_CAPACITY = 16384
FEED_BYTES = 256               # bytes a call: their replies always fit the HAL's tx buffer

READ_ENCODERS = ctypes.CFUNCTYPE(None, ctypes.POINTER(ctypes.c_int32), ctypes.c_uint8)
LOCKSTEP_PERIOD = ctypes.CFUNCTYPE(None)


class BoardConfig(ctypes.Structure):
    """``bridge_config_t`` of firmware/core/board.h."""

    _fields_ = [
        ("n", ctypes.c_uint8),
        ("capabilities", ctypes.c_uint8),
        ("max_rate_hz", ctypes.c_uint16),
        ("identity_version", ctypes.c_uint16),
        ("counts_per_rev", ctypes.c_uint32 * MAX_JOINTS),
        ("torque_limit_mnm", ctypes.c_uint16 * MAX_JOINTS),
        ("gripper_full_opening_10um", ctypes.c_uint16),
        ("gripper_force_limit_cn", ctypes.c_uint16),
        ("gripper_force_cn", ctypes.c_uint16),
        ("gripper_kp_n_per_m", ctypes.c_float),
        ("gripper_kd_n_s_per_m", ctypes.c_float),
    ]


class HostHal(ctypes.Structure):
    """``struct bridge_hal`` of firmware/hal/host/hal_host.h."""

    _fields_ = [
        ("now_us", ctypes.c_uint32),
        ("counts", ctypes.c_int32 * MAX_JOINTS),
        ("torque_unm", ctypes.c_int32 * MAX_JOINTS),
        ("gripper_opening_um", ctypes.c_int32),
        ("gripper_force_mn", ctypes.c_int32),
        ("fault_inputs", ctypes.c_uint16),
        ("uid", ctypes.c_uint8 * p.UID_BYTES),
        ("reset_cause", ctypes.c_uint8),
        ("joint_outputs_on", ctypes.c_uint8),
        ("gripper_output_on", ctypes.c_uint8),
        ("torque_mnm", ctypes.c_int16 * MAX_JOINTS),
        ("gripper_force_cmd_mn", ctypes.c_int32),
        ("tx_len", ctypes.c_uint32),
        ("tx_overflow", ctypes.c_uint32),
        ("tx", ctypes.c_uint8 * TX_CAPACITY),
        ("read_encoders", READ_ENCODERS),
        ("lockstep_period", LOCKSTEP_PERIOD),
    ]


def build_firmware(target: str) -> None:
    """``make -C firmware <target>`` (a no-op when up to date), one process at a time; a
    ConfigError naming what is missing when it cannot."""
    if not (FIRMWARE_DIR / "Makefile").is_file():
        raise ConfigError(f"--board c: the firmware's sources are not at {FIRMWARE_DIR} (the "
                          "C board runs from a clone of the repository)")
    compiler = os.environ.get("CC", "cc")
    if shutil.which(compiler) is None:
        raise ConfigError(f"--board c: no C compiler found ('{compiler}'): install gcc "
                          "(Debian: apt install gcc) or set CC")
    make = shutil.which("make")
    if make is None:
        raise ConfigError("--board c: 'make' not found: install it (Debian: apt install make)")
    build = FIRMWARE_DIR / "build"
    build.mkdir(exist_ok=True)
    with open(build / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        done = subprocess.run([make, "-s", "-C", str(FIRMWARE_DIR), target],
                              capture_output=True, text=True)
    if done.returncode != 0:
        said = (done.stderr.strip() or done.stdout.strip()).splitlines()
        raise ConfigError(f"--board c: building the firmware ({target}) failed: "
                          f"{said[-1] if said else 'no output'}")


def sanitizer_loaded() -> bool:
    """True when this process runs with AddressSanitizer's runtime (preloaded)."""
    return "libasan" in Path("/proc/self/maps").read_text()


def sanitizer_env() -> dict[str, str]:
    """The environment a child process needs to load the sanitizer build: the ASan and UBSan
    runtimes preloaded (a Python interpreter is not linked against them), leaks not reported
    (the interpreter keeps its objects to the end by design)."""
    compiler = os.environ.get("CC", "cc")
    runtimes = [subprocess.run([compiler, f"-print-file-name={name}"], capture_output=True,
                               text=True, check=True).stdout.strip()
                for name in ("libasan.so", "libubsan.so")]
    return {"LD_PRELOAD": " ".join(runtimes), SANITIZE_ENV: "1",
            "ASAN_OPTIONS": "detect_leaks=0:abort_on_error=1",
            "UBSAN_OPTIONS": "print_stacktrace=1:halt_on_error=1"}


def library_path(sanitize: bool | None = None) -> Path:
    """The built library (built here if needed): the sanitizer build when ``sanitize`` (None:
    when SANITIZE_ENV asks for it and this process can load it)."""
    if sanitize is None:
        sanitize = os.environ.get(SANITIZE_ENV) == "1" and sanitizer_loaded()
    target = "sanitize" if sanitize else "host"
    build_firmware(target)
    return FIRMWARE_DIR / "build" / target / "libbridge.so"


_libraries: dict[Path, ctypes.CDLL] = {}


def load_library(sanitize: bool | None = None) -> ctypes.CDLL:
    path = library_path(sanitize)
    if path in _libraries:
        return _libraries[path]
    lib = ctypes.CDLL(str(path))
    lib.bridge_init.argtypes = [ctypes.c_void_p, ctypes.POINTER(BoardConfig),
                                ctypes.POINTER(HostHal)]
    lib.bridge_init.restype = ctypes.c_bool
    lib.bridge_tick.argtypes = [ctypes.c_void_p, ctypes.c_bool]
    lib.bridge_tick.restype = None
    lib.bridge_receive.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_size_t]
    lib.bridge_receive.restype = None
    lib.bridge_status.argtypes = [ctypes.c_void_p]
    lib.bridge_status.restype = ctypes.c_uint16
    for name in ("host_sizeof_hal", "host_sizeof_board", "host_sizeof_config"):
        getattr(lib, name).restype = ctypes.c_size_t
    if (lib.host_sizeof_hal() != ctypes.sizeof(HostHal)
            or lib.host_sizeof_config() != ctypes.sizeof(BoardConfig)):
        raise RuntimeError(f"{path}: the HAL or config struct does not match sim_backend/"
                           "c_board.py's mirror of it")
    _libraries[path] = lib
    return lib


class CBridgeBoard(EmulatedBoard):
    """The C core on the host HAL, on the simulated arm; the same constructor as
    ``BridgeBoard`` (``EmulatedBoard``'s keywords)."""

    def __init__(self, config: ExperimentConfig, **kwargs: Any) -> None:
        super().__init__(config, **kwargs)
        self.lib = load_library()
        self.hal = HostHal()
        self.hal.uid[:] = list(self.uid)
        self.hal.reset_cause = self.faults.reset_cause
        # the callbacks must outlive every call into the core: kept here
        self._read_encoders = READ_ENCODERS(self._on_read_encoders)
        self._lockstep_period = LOCKSTEP_PERIOD(self._on_lockstep_period)
        self.hal.read_encoders = self._read_encoders
        self.hal.lockstep_period = self._lockstep_period
        self._callback_error: BaseException | None = None
        self.plant.gripper.board_force_n = 0.0
        self._refresh_inputs()
        self.board = ctypes.create_string_buffer(self.lib.host_sizeof_board())
        if not self.lib.bridge_init(self.board, ctypes.byref(self._config()),
                                    ctypes.byref(self.hal)):
            raise ValueError("the C core refused the board's configuration")

    def _config(self) -> BoardConfig:
        cfg = BoardConfig()
        gripper = self.plant.gripper.params
        cfg.n = self.n
        cfg.capabilities = self.capabilities()
        cfg.max_rate_hz = self.max_rate_hz
        cfg.identity_version = self.faults.protocol_version
        cfg.counts_per_rev[:self.n] = [int(c) for c in self.arm.counts_per_rev]
        cfg.torque_limit_mnm[:self.n] = list(self.torque_limit_mnm)
        cfg.gripper_full_opening_10um = round(gripper.max_opening_m * 1e5)
        cfg.gripper_force_limit_cn = round(gripper.stall_force_n * 100)
        cfg.gripper_force_cn = round(gripper.force_n * 100)
        cfg.gripper_kp_n_per_m = gripper.kp_n_m
        cfg.gripper_kd_n_s_per_m = gripper.kd_n_s_m
        return cfg

    # -- the arm on the HAL ------------------------------------------------------------------
    def _refresh_inputs(self) -> None:
        """The HAL's inputs from the arm as it is now."""
        hal, plant = self.hal, self.plant
        hal.now_us = self.wire_time_us()
        hal.torque_unm[:self.n] = np.round(plant.tau_applied * 1e6).astype(np.int64).tolist()
        hal.gripper_opening_um = round(plant.gripper.opening_m * 1e6)
        hal.gripper_force_mn = round(plant.gripper.force_n * 1000)
        hal.fault_inputs = p.DRIVER_FAULT if self._driver_fault_persists() else 0

    def _advance(self, dt: float) -> None:
        """One stretch of the arm under the core's outputs, then the HAL's inputs refreshed."""
        hal = self.hal
        self.plant.gripper.board_force_n = hal.gripper_force_cmd_mn / 1000.0
        self.arm.advance(dt, np.array(hal.torque_mnm[:self.n]) / 1000.0,
                         bool(hal.joint_outputs_on), bool(hal.gripper_output_on))
        self._refresh_inputs()

    def _on_read_encoders(self, counts: Any, n: int) -> None:
        try:
            for i, c in enumerate(self.arm.sample_counts().tolist()[:n]):
                counts[i] = c
        except BaseException as exc:        # raised again once the core returns
            self._callback_error = exc

    def _on_lockstep_period(self) -> None:
        try:
            self._advance(self.dt)
        except BaseException as exc:
            self._callback_error = exc

    def _call(self, function: Any, *args: Any) -> None:
        function(self.board, *args)
        if self._callback_error is not None:
            error, self._callback_error = self._callback_error, None
            raise error

    # -- EmulatedBoard ----------------------------------------------------------------------
    def tick(self, now: float, watchdog: bool = True) -> None:
        if self._driver_fault_due(now):
            self._fault_fired = True
            self.hal.fault_inputs = p.DRIVER_FAULT     # the driver's fault line, for one tick
            self._call(self.lib.bridge_tick, False)
            self.hal.fault_inputs = p.DRIVER_FAULT if self._driver_fault_persists() else 0
        if self.lockstep:
            self._call(self.lib.bridge_tick, False)
            return
        for dt in self._stretches(now - self.start):
            self._advance(dt)
            self._call(self.lib.bridge_tick, watchdog)

    def _answer(self, data: bytes, now: float) -> list[bytes]:
        sent = bytearray()
        for i in range(0, len(data), FEED_BYTES):
            piece = data[i:i + FEED_BYTES]
            self.hal.tx_len = 0
            self._call(self.lib.bridge_receive, piece, len(piece))
            if self.hal.tx_overflow:
                raise RuntimeError("the C core's replies overflowed the host HAL's buffer")
            sent += bytes(self.hal.tx[:self.hal.tx_len])
        return [frame + b"\x00" for frame in bytes(sent).split(b"\x00")[:-1]]

    def status(self) -> int:
        return int(self.lib.bridge_status(self.board))

    def joint_outputs_nm(self) -> np.ndarray:
        if not self.hal.joint_outputs_on:
            return np.zeros(self.n)
        return np.array(self.hal.torque_mnm[:self.n]) / 1000.0
