"""The firmware's ARM binary in QEMU as the board (``autarep emulate serial --pty --board qemu``).

``make -C firmware qemu`` builds the STM32 target's sources for QEMU's ``netduinoplus2``
(STM32F405, Cortex-M4F); QEMU runs that binary with its USART2 on a new pseudo-terminal, which
a host opens like any board's; this process's simulated arm (of the experiment file) answers
the binary's plant link (``plant_link``, two named pipes the binary opens through semihosting):
the encoder counts, currents and fault lines a NUCLEO reads from its pins, the outputs it
drives.
What this proves is the firmware — protocol, watchdog, faults, sampling, its timing against the
host — executed as ARM code in a closed loop; QEMU's clock is the host's, not the chip's, so the
MCU's own cycle budget is the bench's to measure (docs/firmware.md).

Needs Debian's ``gcc-arm-none-eabi``, ``libnewlib-arm-none-eabi`` and ``qemu-system-arm``; a
missing one is a one-line error naming its package.
"""

from __future__ import annotations

import ctypes
import os
import re
import select
import shutil
import signal
import subprocess
import tempfile
import threading
import time
import tty
from pathlib import Path

from autarep_hw.config import ExperimentConfig
from autarep_hw.drivers import protocol as p
from autarep_hw.errors import ConfigError
from autarep_hw.sim_backend import plant_link
from autarep_hw.sim_backend.bridge_emulator import FaultInjection
from autarep_hw.sim_backend.c_board import FIRMWARE_DIR, build_firmware

ELF = FIRMWARE_DIR / "build" / "qemu" / "bridge.elf"
PACKAGES = {"arm-none-eabi-gcc": "gcc-arm-none-eabi libnewlib-arm-none-eabi",
            "qemu-system-arm": "qemu-system-arm"}
PTY_LINE = re.compile(r"char device redirected to (/dev/pts/\d+) \(label serial1\)")
PROBE_TOKEN = 0x51454D55                 # "QEMU"
PROBE_S = 10.0
FIRMWARE_JOINTS = 5                       # firmware/boards/autarep.h: what the binary drives
MAX_RATE_HZ = 200                         # firmware/hal/stm32/main.c: what the QEMU build claims
EXAMPLE = "examples/qemu_200hz.toml"      # the default experiment at that rate
# How long a host waits for the binary's reply before it counts as missing (three in a row:
# link_lost): QEMU and the plant link's process are scheduled like any program, and a shared
# machine stalls them past the default 3 × 10 ms about once in ten runs here, past 3 × 50 ms
# on a CI machine. The link's own bounds are tested on the Python and C boards.
REPLY_TIMEOUT_S = 0.2


def missing_tools() -> list[str]:
    """The Debian packages whose programs are not on PATH (empty: all there)."""
    return [package for program, package in PACKAGES.items() if shutil.which(program) is None]


def check_tools() -> None:
    missing = missing_tools()
    if missing:
        raise ConfigError(f"--board qemu needs {' and '.join(missing)} (Debian: apt install "
                          f"{' '.join(missing)})")


def _die_with_parent() -> None:
    """In QEMU's process before it starts: killed when this process dies, however it dies (a
    test kills the emulator with SIGKILL)."""
    pr_set_pdeathsig = 1
    ctypes.CDLL("libc.so.6", use_errno=True).prctl(pr_set_pdeathsig, signal.SIGKILL)


def start_qemu(plant_folder: Path, lockstep: bool = False) -> tuple[subprocess.Popen[str], str]:
    """Build the binary (if needed) and start QEMU with it; returns QEMU and the pty of the
    board's USART2 (QEMU's second serial port; the first, USART1, goes nowhere). The plant
    link's pipes are in ``plant_folder`` (the binary's semihosting command line, then
    ``lockstep`` for a lock-step arm)."""
    check_tools()
    build_firmware("qemu")
    args = f"arg={plant_folder}" + (",arg=lockstep" if lockstep else "")
    qemu = subprocess.Popen(["qemu-system-arm", "-M", "netduinoplus2", "-nographic",
                             "-monitor", "none", "-kernel", str(ELF),
                             "-serial", "null", "-serial", "pty",
                             "-semihosting-config", f"enable=on,target=native,{args}"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            preexec_fn=_die_with_parent)
    assert qemu.stdout is not None
    for line in qemu.stdout:          # QEMU names the pty on its standard output
        found = PTY_LINE.search(line)
        if found:
            return qemu, found.group(1)
    qemu.wait()
    raise ConfigError(f"--board qemu: QEMU ended (exit {qemu.returncode}) before it gave a pty")


def hold_and_probe(path: str) -> int:
    """Open the pty's terminal side and keep it open (QEMU drops what arrives on a pty it has
    not yet seen opened — its check runs once a second — so a host opening the port later
    would lose its first frames), then Ping the binary until it answers. Returns the open
    descriptor."""
    fd = os.open(path, os.O_RDWR | os.O_NOCTTY)
    tty.setraw(fd)
    decoder = p.Decoder()
    deadline = time.monotonic() + PROBE_S
    while time.monotonic() < deadline:
        # again each 0.5 s: what is written before QEMU sees the pty opened is dropped
        os.write(fd, b"\x00" + p.encode(p.Ping(PROBE_TOKEN)))
        ready, _, _ = select.select([fd], [], [], 0.5)
        if ready and p.Pong(PROBE_TOKEN) in decoder.feed(os.read(fd, 4096)):
            while select.select([fd], [], [], 0.3)[0]:     # the later probes' answers
                os.read(fd, 4096)
            return fd
    os.close(fd)
    raise ConfigError(f"--board qemu: the ARM binary did not answer a Ping on {path} in "
                      f"{PROBE_S:g} s")


def check_rate(config: ExperimentConfig) -> None:
    """``autarep run --board qemu``: a loop faster than the binary in QEMU carries is refused
    before QEMU starts (the handshake would refuse it too, less helpfully)."""
    if config.rate_hz > MAX_RATE_HZ:
        raise ConfigError(f"--board qemu: the ARM binary in QEMU carries {MAX_RATE_HZ} Hz "
                          f"(QEMU's USART), {config.source}'s [loop] rate_hz is "
                          f"{config.rate_hz:g}; {EXAMPLE} is the default experiment at "
                          f"{MAX_RATE_HZ} Hz")


def serve(config: ExperimentConfig, faults: FaultInjection, brake: bool = True,
          lockstep: bool = False) -> int:
    """``autarep emulate serial --pty --board qemu``: QEMU with the binary, the arm of
    ``config`` on its plant link (with the arm's injected ``faults``: the encoders', the
    drivers' fault line; ``lockstep``: one period per Command, the arm's clock the board's);
    print ``PTY <path>`` once the binary answers, then wait until QEMU ends or this process is
    stopped (which stops QEMU)."""
    if config.robot.nq != FIRMWARE_JOINTS:
        raise ConfigError(f"--board qemu: the binary drives {FIRMWARE_JOINTS} joints "
                          f"(firmware/boards/autarep.h), {config.source}'s arm has "
                          f"{config.robot.nq}")
    arm = plant_link.PlantLinkArm(config, faults, brake, lockstep=lockstep)
    with tempfile.TemporaryDirectory(prefix="autarep-qemu-") as name:
        folder = Path(name)
        plant_link.make_pipes(folder)
        qemu, pty = start_qemu(folder, lockstep)
        try:
            threading.Thread(target=plant_link.serve, args=(arm, folder), daemon=True).start()
            hold_and_probe(pty)
            print(f"PTY {pty}", flush=True)
            return qemu.wait()
        finally:
            if qemu.poll() is None:
                qemu.kill()
                qemu.wait()
