"""The simulated arm on the QEMU build's plant link: what a NUCLEO reads from its timers and ADC
and drives through its H-bridges, the ARM binary in QEMU exchanges with this over a pair of
named pipes it opens through semihosting (firmware/hal/stm32/joints_plant_link.c,
docs/firmware.md "The plant link").

Every exchange is one Outputs frame from the board — its µs clock, the joints' and the gripper's
outputs as they are now — answered by one Inputs frame: the arm advanced from the previous
frame's time to this one's under the outputs it had, then given these, and sampled (encoder
counts, each joint's torque from its current, the gripper's opening and force, the fault lines).
So the arm's time is the firmware's clock, whatever QEMU's pace. In lock-step the arm keeps its
own clock instead (the Inputs' time is the arm's, which the binary takes as its own): an
exchange samples it where it is, and one flagged ADVANCE takes the outputs and advances one
control period under them, in one stretch as the C board's emulator does. Framing is the host
link's (COBS, payload ‖ CRC-32, 0x00).
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from autarep_hw.config import ExperimentConfig
from autarep_hw.drivers import protocol as p
from autarep_hw.sim_backend.bridge_emulator import BoardArm, FaultInjection

OUTPUTS = 0x01
INPUTS = 0x81
JOINTS_ON = 0x01
GRIPPER_ON = 0x02
ADVANCE = 0x04                           # lock-step: advance one period under these outputs
MAX_STRETCH_US = 1000                    # the arm advances in pieces of at most a tick


@dataclass(frozen=True)
class Outputs:
    time_us: int                         # the board's clock, u32
    joints_on: bool
    gripper_on: bool
    torque_mnm: tuple[int, ...]          # per joint [mN·m, joint side]
    gripper_force_mn: int                # closing force [mN]; negative opens
    advance: bool = False                # lock-step: one period under these outputs

    def pack(self) -> bytes:
        """The frame (delimiter included): what the firmware sends (tests build it here)."""
        n = len(self.torque_mnm)
        flags = ((JOINTS_ON if self.joints_on else 0) | (GRIPPER_ON if self.gripper_on else 0)
                 | (ADVANCE if self.advance else 0))
        return p.encode_payload(struct.pack(f"<BIBB{n}hi", OUTPUTS, self.time_us, flags, n,
                                            *self.torque_mnm, self.gripper_force_mn))


def unpack_outputs(payload: bytes) -> Outputs:
    """An Outputs payload (type ‖ body, CRC removed); ValueError for anything else."""
    if len(payload) < 7 or payload[0] != OUTPUTS:
        raise ValueError(f"not an Outputs frame: {payload[:1].hex()} of {len(payload)} bytes")
    time_us, flags, n = struct.unpack_from("<IBB", payload, 1)
    if len(payload) != 7 + 2 * n + 4:
        raise ValueError(f"an Outputs frame for {n} joints of {len(payload)} bytes")
    *torque, force = struct.unpack_from(f"<{n}hi", payload, 7)
    return Outputs(time_us, bool(flags & JOINTS_ON), bool(flags & GRIPPER_ON), tuple(torque),
                   force, bool(flags & ADVANCE))


class PlantLinkArm:
    """The simulated arm of ``config`` behind the plant link, with the arm's injected
    ``faults`` (the encoders' glitch and freeze, the drivers' fault line at ``fault_after_s``
    of the arm's time: for one exchange, or from then on with ``fault_persists``) and holding
    ``brake``s or none; the link's own faults are not here (QEMU's board is the firmware under
    test)."""

    def __init__(self, config: ExperimentConfig, faults: FaultInjection | None = None,
                 brake: bool = True, lockstep: bool = False) -> None:
        self.faults = faults or FaultInjection()
        self.lockstep = lockstep
        self.dt = 1.0 / config.rate_hz
        self.arm = BoardArm(config, self.faults, brake)
        self._fault_fired = False
        self.plant = self.arm.plant
        self.n = self.arm.n
        self.plant.gripper.board_force_n = 0.0
        self._last_us: int | None = None
        self._outputs = Outputs(0, False, False, (0,) * self.n, 0)

    def answer(self, outputs: Outputs) -> bytes:
        """Advance to the frame's time under the outputs held, take its outputs, sample:
        the Inputs frame (delimiter included)."""
        if len(outputs.torque_mnm) != self.n:
            raise ValueError(f"the board sends {len(outputs.torque_mnm)} joints, the arm has "
                             f"{self.n}")
        if self.lockstep:
            self._outputs = outputs
            if outputs.advance:
                self._step(self.dt)
            return self._inputs(self.arm.clock_us() % 2**32)
        if self._last_us is not None:
            self._advance((outputs.time_us - self._last_us) % 2**32)
        self._last_us = outputs.time_us
        self._outputs = outputs
        return self._inputs(outputs.time_us)

    def _advance(self, elapsed_us: int) -> None:
        while elapsed_us > 0:
            step = min(elapsed_us, MAX_STRETCH_US)
            self._step(step * 1e-6)
            elapsed_us -= step

    def _step(self, dt: float) -> None:
        """One stretch of dt [s] under the outputs held."""
        held = self._outputs
        self.plant.gripper.board_force_n = held.gripper_force_mn / 1000.0
        self.arm.advance(dt, np.array(held.torque_mnm, dtype=float) / 1000.0, held.joints_on,
                         held.gripper_on)

    def _inputs(self, time_us: int) -> bytes:
        plant = self.plant
        counts = self.arm.sample_counts().tolist()
        torque_unm = np.round(plant.tau_applied * 1e6).astype(np.int64).tolist()
        body = struct.pack(f"<BI{self.n}i{self.n}iiiH", INPUTS, time_us, *counts, *torque_unm,
                           round(plant.gripper.opening_m * 1e6),
                           round(plant.gripper.force_n * 1000), self._fault_lines())
        return p.encode_payload(body)

    def _fault_lines(self) -> int:
        """The drivers' fault line: once at ``fault_after_s``, or from then on."""
        at = self.faults.fault_after_s
        if at is None or self.plant.t < at:
            return 0
        first, self._fault_fired = not self._fault_fired, True
        return p.DRIVER_FAULT if first or self.faults.fault_persists else 0


def make_pipes(folder: Path) -> None:
    """The link's two named pipes in ``folder``: ``to_arm`` (the board writes) and
    ``from_arm`` (the board reads)."""
    os.mkfifo(folder / "to_arm")
    os.mkfifo(folder / "from_arm")


def serve(arm: PlantLinkArm, folder: Path) -> None:
    """Open the arm's ends of the pipes in ``folder`` (in the board's order: it opens to_arm
    first), then answer every Outputs frame until the board's side closes (QEMU ended). A
    damaged frame goes unanswered (the board's read waits for the next answer)."""
    with open(folder / "to_arm", "rb", buffering=0) as board_out, \
            open(folder / "from_arm", "wb", buffering=0) as board_in:
        pending = b""
        while data := board_out.read(4096):
            *chunks, pending = (pending + data).split(b"\x00")
            for chunk in chunks:
                if not chunk:
                    continue
                try:
                    reply = arm.answer(unpack_outputs(p.unframe(chunk)))
                except (p.FrameError, ValueError):
                    continue
                board_in.write(reply)
