"""The bench's real-time cells: the loop's jitter on the wall clock, the live loop in its own
process behind each UI (headless, the terminal dashboard, Foxglove), and a moving reference
tracked over the real-time emulator on each board."""

from __future__ import annotations

import math
import os
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from autarep_hw.config import EXAMPLES, default_config
from autarep_hw.experiment import run_experiment
from autarep_hw.faces.bench import browser, lost_frames

# the live loop's UI timeout in the bench [s]: a starved UI is measured, not a ui_lost stop
BENCH_UI_TIMEOUT_S = 5.0


def loop_jitter(duration_s: float) -> dict[str, float]:
    summary = run_experiment(default_config().override(duration_s=duration_s, realtime=True,
                                                       controller="pbc")).summary
    return {"p50_us": summary["period_jitter_p50_us"], "p99_us": summary["period_jitter_p99_us"],
            "max_us": summary["period_jitter_max_us"], "overruns": summary["overruns"],
            "cycles": summary["cycles"]}


def tolerant_config(directory: Path) -> Path:
    """The default experiment riding out this machine's stalls, so that a stall is measured
    rather than ending the run (a fresh clone's first run stopped after 143 periods), written
    to ``directory``/tolerant.toml."""
    import tomli_w
    doc = default_config().doc
    doc = {**doc, "safety": {**doc.get("safety", {}), "max_stall_s": 0.5,
                             "max_consecutive_overruns": 1_000_000, "max_overrun_share": 1.0,
                             "collision_threshold_nm": False}}
    config = directory / "tolerant.toml"
    config.write_text(tomli_w.dumps(doc))
    return config


def per_1000(timing: dict[str, Any]) -> dict[str, float]:
    """The loop's overruns per 1000 periods, from its ``LiveLoop.timing``."""
    return {"overruns_per_1000": round(1000 * timing["overruns"] / max(timing["periods"], 1),
                                       3)}


def live_loop_timing(duration_s: float, ui: str) -> dict[str, Any]:
    """The dashboard's live loop at 1 kHz in its own process on the simulated arm, running
    the default experiment for ``duration_s`` of wall time, read at 10 Hz by ``ui``: a bare
    client (receive, heartbeat, sleep: "headless"), the dashboard itself drawing every poll
    ("dashboard": ``App.run_test`` at 140×45: Textual's headless driver lays out and renders
    each frame, it only writes no bytes to a terminal), or the dashboard also serving the
    loop to Foxglove with a client subscribed to every channel ("foxglove", as
    ``--foxglove``), or the dashboard served to headless Chromium ("browser": ``autarep
    dashboard --web``, ``browser.browser_loop_timing``). The loop on a core of its own and
    this process on the others, as ``autarep dashboard`` runs them. The loop process's own
    figures over the whole session (and, for "foxglove", the messages the client received)."""
    if ui == "browser":
        with tempfile.TemporaryDirectory() as folder:
            session = browser.browser_loop_timing(duration_s, tolerant_config(Path(folder)),
                                                  BENCH_UI_TIMEOUT_S)
        return session if "not_run" in session else {**session, **per_1000(session)}
    import asyncio

    from autarep_hw.faces.dashboard.app import Dashboard
    from autarep_hw.faces.dashboard.foxglove_live import PROTOCOL, FoxgloveClient, FoxgloveLive
    from autarep_hw.faces.dashboard.loop_process import LoopProcess, LoopSpec, dedicated_cpus
    cpus, own = dedicated_cpus(), os.sched_getaffinity(0)
    if cpus is not None:                 # as `autarep dashboard` does
        os.sched_setaffinity(0, cpus[1])
    directory = tempfile.TemporaryDirectory()
    config = tolerant_config(Path(directory.name))
    # and riding out a UI starved of the CPU: with a core busy the drawing dashboard went
    # without a heartbeat past the default 0.5 s, the loop stopped as ui_lost and its "bye",
    # read by the UI, never reached this function (a loaded make test, once)
    spec = LoopSpec(config_path=config, ui_timeout_s=BENCH_UI_TIMEOUT_S)
    link = LoopProcess(spec, cpu=cpus[0] if cpus is not None else None)
    live = FoxgloveLive(default_config().robot, "127.0.0.1", 0) if ui == "foxglove" else None
    received = 0
    try:
        hello = link.wait_hello()
        if ui != "headless":
            app = Dashboard(link, hello, publisher=live)

            async def draw() -> None:
                async with app.run_test(size=(140, 45)) as pilot:
                    await pilot.pause(duration_s)

            async def draw_and_subscribe() -> None:
                nonlocal received
                import aiohttp
                assert live is not None
                async with app.run_test(size=(140, 45)), aiohttp.ClientSession() as session, \
                        session.ws_connect(f"ws://127.0.0.1:{live.port}",
                                           protocols=(PROTOCOL,)) as ws:
                    client = FoxgloveClient(ws, timeout_s=5.0)
                    await client.subscribe("/joint_states", "/tf", "/robot_description", "/log")
                    end = time.monotonic() + duration_s
                    while time.monotonic() < end:
                        await client.receive_one()
                    received = sum(len(m) for m in client.messages.values())
            asyncio.run(draw() if live is None else draw_and_subscribe())
        else:
            link.send("start_stop")
            end = time.monotonic() + duration_s
            while time.monotonic() < end:
                link.receive()
                link.send("heartbeat")
                time.sleep(0.1)
        link.send("quit")
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            for message in link.receive():
                if message[0] == "bye":
                    timing: dict[str, Any] = {**message[2], **per_1000(message[2]),
                                              "stop_reason": message[1]["reason"] or "completed"}
                    if live is not None:
                        timing["foxglove_messages"] = received
                    return timing
            time.sleep(0.02)
        seen = app.status if ui != "headless" else {}
        raise RuntimeError("the loop process did not report its timing ("
                           f"{link.dead or 'its process alive'}; the UI saw state "
                           f"{seen.get('state')}, reason {seen.get('reason')})")
    finally:
        link.close()
        if live is not None:
            live.close()
        os.sched_setaffinity(0, own)
        directory.cleanup()


def dashboard_loop_timing(duration_s: float, pairs: int) -> dict[str, Any]:
    """Headless against the dashboard drawing, the dashboard serving Foxglove as well and the
    dashboard in a browser, ``pairs`` times interleaved (headless, dashboard, foxglove,
    browser, headless, …) in the same bench run, so that a noisy phase of the machine falls on
    all; the medians of each figure, and every run. The target: each UI's p99 within 1.5× +
    50 µs of headless, its overruns at most headless + 1 per 1000 periods (medians). Without
    Chromium the browser's entry says why it was skipped, and the target is not met."""
    runs: dict[str, list[dict[str, Any]]] = {"headless": [], "dashboard": [], "foxglove": [],
                                             "browser": []}
    for _ in range(pairs):
        for ui, measured in runs.items():
            measured.append(live_loop_timing(duration_s, ui))
    out: dict[str, Any] = {}
    if "not_run" in runs["browser"][0]:
        out["browser"] = runs.pop("browser")[0]
    for name, measured in runs.items():
        out[name] = {key: statistics.median(r[key] for r in measured)
                     for key in ("periods", "jitter_p50_us", "jitter_p99_us", "jitter_max_us",
                                 "overruns_per_1000")}
        out[name]["stop_reason"] = ("completed" if all(r["stop_reason"] == "completed"
                                                       for r in measured)
                                    else next(r["stop_reason"] for r in measured
                                              if r["stop_reason"] != "completed"))
        out[name]["runs"] = measured
    out["foxglove"]["messages_median"] = statistics.median(
        r["foxglove_messages"] for r in runs["foxglove"])
    head = out["headless"]
    out["met"] = head["stop_reason"] == "completed" and "not_run" not in out["browser"] and all(
        ui["stop_reason"] == "completed"
        and ui["jitter_p99_us"] <= 1.5 * head["jitter_p99_us"] + 50
        and ui["overruns_per_1000"] <= head["overruns_per_1000"] + 1
        for ui in (out["dashboard"], out["foxglove"], out["browser"]))
    return out


TRACKING_CASES = (("smc", 1000.0), ("smc", 500.0), ("pbc", 1000.0), ("pbc", 500.0))


def realtime_tracking(duration_s: float,
                      cases: tuple[tuple[str, float], ...] = TRACKING_CASES) -> dict[str, Any]:
    """Max error % of the moving-reference example (examples/sine_realtime.toml) on the
    simulated arm and over the real-time bridge emulator on a pty, side by side: each
    (controller, rate [Hz]) of ``cases`` with the momentum DO. Targets: HIL ≤ 2 × simulated
    + 0.1; the C core's board, run right after, ≤ 1.2 × the Python board's."""
    from autarep_hw.config import load_config
    from autarep_hw.experiment import worst_error_pct

    path = EXAMPLES / "sine_realtime.toml"
    out = {}
    for controller, rate in cases:
        config = load_config(path).override(controller=controller, rate_hz=rate,
                                            duration_s=duration_s)
        simulated = worst_error_pct(run_experiment(config).summary)
        s = lost_frames.run_over_emulator(config).summary
        hil_pct = worst_error_pct(s)
        c = lost_frames.run_over_emulator(config, ["--board", "c"]).summary
        c_pct = worst_error_pct(c)
        out[f"{controller}+momentum@{int(rate)}"] = {
            "simulated_pct": round(simulated, 3),
            # a run that stopped early has no error over the window (NaN: not JSON)
            "hil_pct": round(hil_pct, 3) if math.isfinite(hil_pct) else None,
            "bound_pct": round(2 * simulated + 0.1, 3),
            "met": s["stop_reason"] == "completed" and hil_pct <= 2 * simulated + 0.1,
            "stop_reason": s["stop_reason"], "skipped_periods": s["skipped_periods"],
            "longest_stall_ms": s["longest_stall_ms"],
            # the firmware's C core as the board, right after: within 1.2× of the above
            "c_board_pct": round(c_pct, 3) if math.isfinite(c_pct) else None,
            "c_board_stop_reason": c["stop_reason"],
            "c_board_met": (c["stop_reason"] == "completed" and math.isfinite(hil_pct)
                            and c_pct <= 1.2 * hil_pct)}
    return out
