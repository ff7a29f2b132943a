"""`autarep bench`'s figures of the firmware (firmware/): the C core's time per Command exchange
alone and as an emulated board beside the Python board, its memory from the compiled objects,
and the closed loop against the ARM binary in QEMU beside the other two boards."""

from __future__ import annotations

import subprocess
import time
from typing import Any

import numpy as np

from autarep_hw.config import EXAMPLES, default_config, load_config
from autarep_hw.drivers import protocol as p
from autarep_hw.experiment import run_experiment, worst_error_pct


def core_exchange(exchanges: int) -> dict[str, Any]:
    """The core alone (firmware/test/bench_exchange.c, -O2 on this machine): the time of
    ``bridge_receive`` for one Command frame up to its State queued, p50 / p99 [µs]; and
    sizeof(bridge_t), the board's state a target allocates statically [bytes]."""
    from autarep_hw.sim_backend.c_board import FIRMWARE_DIR, build_firmware
    build_firmware("host")
    out = subprocess.run([str(FIRMWARE_DIR / "build" / "host" / "bench_exchange"),
                          str(exchanges)], capture_output=True, text=True, check=True)
    fields = dict(item.split("=") for item in out.stdout.split())
    return {"p50_us": float(fields["p50_us"]), "p99_us": float(fields["p99_us"]),
            "exchanges": int(fields["exchanges"]), "board_state_bytes": int(fields["board_bytes"])}


def board_exchanges(exchanges: int) -> dict[str, Any]:
    """Each emulated board's ``receive`` of one Command frame, enabled, at a fixed time (no
    plant step: the board's logic, its sample of the encoders and the codec), interleaved
    run by run, p50 / p99 [µs]: the Python board's and the C core's through ctypes."""
    from autarep_hw.sim_backend.bridge_emulator import make_board
    boards = {kind: make_board(kind, default_config(), start=0.0, uid=bytes(12))
              for kind in ("python", "c")}
    times: dict[str, list[float]] = {kind: [] for kind in boards}
    for board in boards.values():
        board.receive(p.encode(p.Enable()), 0.0)
    for k in range(exchanges):
        frame = p.encode(p.Command(k % 65536, (100, -200, 300, 0, 5), 32768))
        for kind, board in boards.items():
            start = time.perf_counter_ns()
            board.receive(frame, 0.0)
            times[kind].append((time.perf_counter_ns() - start) / 1000.0)
    return {kind: {"p50_us": round(float(np.percentile(t, 50)), 2),
                   "p99_us": round(float(np.percentile(t, 99)), 2)}
            for kind, t in times.items()}


def static_memory() -> dict[str, int]:
    """The core's memory from its -Os objects (firmware/build/objects, ``size -A``): flash
    (.text + .rodata*), static RAM (.data + .bss, the core's own) and, with the board's state
    (sizeof(bridge_t), allocated by the target), the RAM a target gives it [bytes]."""
    from autarep_hw.sim_backend.c_board import FIRMWARE_DIR, build_firmware
    build_firmware("objects")
    objects = sorted((FIRMWARE_DIR / "build" / "objects").glob("*.o"))
    out = subprocess.run(["size", "-A", *map(str, objects)], capture_output=True, text=True,
                         check=True).stdout
    flash = ram = 0
    for line in out.splitlines():
        parts = line.split()
        if len(parts) < 2 or not parts[1].isdigit():
            continue
        if parts[0] == ".text" or parts[0].startswith(".rodata"):
            flash += int(parts[1])
        elif parts[0] in (".data", ".bss") or parts[0].startswith((".data.", ".bss.")):
            ram += int(parts[1])
    state = core_exchange(1)["board_state_bytes"]
    return {"flash_bytes": flash, "static_ram_bytes": ram, "board_state_bytes": state,
            "ram_total_bytes": ram + state}


QEMU_EXAMPLE = "qemu_200hz.toml"


def closed_loop_boards(duration_s: float) -> dict[str, Any]:
    """examples/qemu_200hz.toml (the default experiment at the 200 Hz the ARM binary claims)
    for ``duration_s`` over the real-time emulator on each board in turn — the Python board,
    the C core, the ARM binary in QEMU with the simulated arm on its plant link (replies may
    take ``qemu_board.REPLY_TIMEOUT_S``, as in tests/test_qemu.py) — and simulated:
    each run's stop and worst max error % (the summary's). Without the ARM toolchain or QEMU
    the QEMU entry names the missing packages."""
    from autarep_hw.faces.bench.lost_frames import run_over_emulator
    from autarep_hw.sim_backend import qemu_board
    config = load_config(EXAMPLES / QEMU_EXAMPLE).override(duration_s=duration_s)
    simulated = worst_error_pct(run_experiment(config).summary)
    out: dict[str, Any] = {"example": QEMU_EXAMPLE, "duration_s": duration_s,
                           "simulated_pct": round(simulated, 4)}
    for board in ("python", "c", "qemu"):
        missing = qemu_board.missing_tools() if board == "qemu" else []
        if missing:
            out[board] = {"skipped": f"needs apt install {' '.join(missing)}"}
            continue
        options = {"reply_timeout_s": qemu_board.REPLY_TIMEOUT_S} if board == "qemu" else {}
        summary = run_over_emulator(config, ["--board", board], **options).summary
        out[board] = {"stop_reason": summary["stop_reason"],
                      "max_error_pct": round(worst_error_pct(summary), 4)
                      if summary["stop_reason"] == "completed" else None}
    return out
