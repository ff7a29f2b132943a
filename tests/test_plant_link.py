"""The simulated arm's side of the QEMU build's plant link (sim_backend/plant_link.py): its
frames, and an arm whose time is the board's clock."""

import numpy as np
import pytest

from autarep_hw.config import default_config
from autarep_hw.drivers.protocol import FrameError, unframe
from autarep_hw.sim_backend.plant_link import INPUTS, Outputs, PlantLinkArm, unpack_outputs


def test_outputs_frames_round_trip_and_damage_is_refused() -> None:
    sent = Outputs(4_000_000_123, True, False, (100, -2000, 0, 32767, -32768), -1500)
    frame = sent.pack()
    assert frame.endswith(b"\x00") and b"\x00" not in frame[:-1]
    assert unpack_outputs(unframe(frame[:-1])) == sent
    damaged = bytearray(frame[:-1])
    damaged[3] ^= 0x40
    with pytest.raises(FrameError):
        unpack_outputs(unframe(bytes(damaged)))
    with pytest.raises(ValueError, match="for 5 joints"):
        unpack_outputs(unframe(frame[:-1])[:-2])


def test_the_arm_advances_by_the_boards_clock_across_its_wrap() -> None:
    """Each exchange advances the arm by the µs since the previous one (the u32 clock
    wrapping between them), under the outputs held until then; its answer echoes the time."""
    arm = PlantLinkArm(default_config())
    start = 2**32 - 3000
    reply = unframe(arm.answer(Outputs(start, True, False, (0,) * 5, 0))[:-1])
    assert reply[0] == INPUTS and int.from_bytes(reply[1:5], "little") == start
    t0 = arm.plant.t
    arm.answer(Outputs(start, True, False, (0, 2000, 0, 0, 0), 0))   # no time: nothing moves
    assert arm.plant.t == t0
    arm.answer(Outputs((start + 5000) % 2**32, True, False, (0, 2000, 0, 0, 0), 0))
    assert arm.plant.t - t0 == pytest.approx(5e-3, abs=1e-9)         # across the wrap
    assert arm.plant.tau_applied[1] == pytest.approx(2.0, abs=0.05)  # 2 N·m held 5 ms
    with pytest.raises(ValueError, match="the arm has 5"):
        arm.answer(Outputs(start, True, False, (0,) * 4, 0))
    assert np.isfinite(arm.plant.q).all()
