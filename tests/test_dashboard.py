"""The dashboard driven as a user would (Textual's ``App.run_test`` and ``Pilot``) against the
real loop process on the simulated arm and over the serial emulator; the loop process's own
stops when the UI dies or hangs; an SVG snapshot of the main screen."""

from __future__ import annotations

import asyncio
import fcntl
import json
import os
import re
import select
import signal
import struct
import subprocess
import sys
import termios
import textwrap
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import aiohttp
import numpy as np
import pytest
from textual.pilot import Pilot
from textual.widgets import Log

from autarep_hw.backend import open_backend
from autarep_hw.config import default_config
from autarep_hw.faces.dashboard.app import Dashboard, position_bar
from autarep_hw.faces.dashboard.loop_process import (
    TIMING_EVENT,
    LoopProcess,
    LoopSpec,
    dedicated_cpus,
)
from autarep_hw.session import LiveLoop
from autarep_hw.sim_backend import emulate_cli

TIMEOUT_S = 20.0      # generous: the loop process is spawned and the machine may be loaded
# the UI here is the test process, which a loaded machine starves of the CPU for more than the
# default 0.5 s now and then: the loop then rightly stops as ui_lost. Tests of everything else
# give it this long; the ui_lost rule has its own test (0.3 s, below)
UI_TIMEOUT_S = 5.0


async def until(pilot: Pilot[Any], condition: Callable[[], bool], what: str) -> None:
    """Wait for condition; a timeout names what was awaited and what the app was doing
    instead (its state, periods, and the stop's reason and message)."""
    deadline = time.monotonic() + TIMEOUT_S
    while not condition():
        if time.monotonic() > deadline:
            app = pilot.app
            status = getattr(app, "status", {}) or {}
            raise AssertionError(
                f"timed out waiting for {what} (state {state(app)}, {status.get('periods')} "
                f"periods, {status.get('reason')}: {status.get('message')})")
        await pilot.pause(0.05)


def state(app: Dashboard) -> str:
    return str(app.status.get("state"))


def test_every_key_drives_the_loop_process() -> None:
    """Each key's effect is asserted on what the loop process reports (its state, law,
    reference, gripper, disturbance), not on the screen."""
    link = LoopProcess(LoopSpec(ui_timeout_s=UI_TIMEOUT_S))
    hello = link.wait_hello()
    app = Dashboard(link, hello)

    async def drive() -> None:
        async with app.run_test(size=(140, 45)) as pilot:
            await until(pilot, lambda: state(app) == "RUNNING" and app.status["periods"] > 300,
                        "RUNNING")
            for key, field, expected in [("c", "controller", "pbc"),
                                         ("o", "observer", "none"),
                                         ("t", "selected_reference", "sine"),
                                         ("g", "gripper_open", False),
                                         ("d", "disturbance_on", False)]:
                await pilot.press(key)
                await until(pilot, lambda f=field, e=expected: app.status[f] == e,
                            f"{key} → {field} {expected}")
            assert app.status["reference"] == "sine"          # re-planned while running
            await pilot.press("j", "j")
            assert app.selected == 2
            await pilot.press("k")
            assert app.selected == 1
            await pilot.press("down")                          # the table's own cursor
            assert app.selected == 2
            await pilot.press("plus")
            await until(pilot, lambda: app.status["reference"] == "jog", "jog")
            await pilot.press("minus")
            await pilot.press("h")
            await until(pilot, lambda: app.status["reference"] == "home", "home")
            await pilot.press("s")
            await until(pilot, lambda: state(app) == "HOLD", "HOLD")
            await pilot.press("s")
            await until(pilot, lambda: state(app) == "RUNNING", "RUNNING again")
            await pilot.press("e")
            await until(pilot, lambda: state(app) == "E-STOP", "E-STOP")
            assert not app.status["enabled"] and app.status["reason"] == "estop"
            await until(pilot, lambda: any("before the next period" in line
                                           for line in app.query_one("#events", Log).lines),
                        "the E-stop's timing")
            print(next(line for line in app.query_one("#events", Log).lines
                       if "E-stop: outputs off" in line))
            assert "E-STOP" in str(app.header_text())
            await pilot.press("s")                             # latched: refused
            await pilot.pause(0.3)
            assert state(app) == "E-STOP"
            await pilot.press("r")
            await until(pilot, lambda: state(app) == "DISABLED", "reset")
            await pilot.press("s")
            await until(pilot, lambda: state(app) == "RUNNING", "restart")
            await pilot.press("q")
            await until(pilot, lambda: app.loop_ended, "the loop's safe stop")
        assert app.return_code == 0
        assert app.status["state"] == "DISABLED" and not app.status["enabled"]

    try:
        asyncio.run(drive())
    finally:
        link.close()
    assert link.process.exitcode == 0


def test_a_dead_loop_process_shows_fault_and_the_screen_keeps_working() -> None:
    link = LoopProcess(LoopSpec(ui_timeout_s=UI_TIMEOUT_S))
    app = Dashboard(link, link.wait_hello())

    async def drive() -> None:
        async with app.run_test(size=(80, 24)) as pilot:
            await until(pilot, lambda: state(app) == "RUNNING", "RUNNING")
            os.kill(link.process.pid, signal.SIGKILL)
            await until(pilot, lambda: state(app) == "FAULT", "FAULT")
            assert app.status["reason"] == "loop_died"
            assert "died" in str(app.header_text())
            await pilot.press("j")                             # still answers
            assert app.selected == 1
            await pilot.press("q")
            await pilot.pause(0.2)
        assert app.return_code == 1              # the safe stop could not be confirmed

    try:
        asyncio.run(drive())
    finally:
        link.close()


def journal_stop(path: Path) -> tuple[float, str]:
    """The wall time [s] and text of the journal's stop event."""
    for line in path.read_text().splitlines():
        stamp, _, text = line.partition(" ")
        if "stop:" in text:
            return float(stamp), text
    raise AssertionError(f"no stop in {path}: {path.read_text()!r}")


def test_the_loop_stops_the_arm_when_the_ui_is_killed(tmp_path: Path) -> None:
    """A UI process killed with SIGKILL: its pipe closes, the loop process makes the safe stop
    ui_lost (a hold, then disable) and ends. The time from the kill to the stop's start is
    measured and printed; asserted only loosely (a loaded machine)."""
    journal = tmp_path / "events.log"
    ui = textwrap.dedent(f"""
        import sys, time
        from pathlib import Path
        from autarep_hw.faces.dashboard.loop_process import LoopProcess, LoopSpec
        link = LoopProcess(LoopSpec(journal=Path({str(journal)!r})))
        link.wait_hello()
        link.send("start_stop")
        while True:
            for m in link.receive():
                if m[0] == "telemetry" and m[1]["state"] == "RUNNING" and m[1]["periods"] > 200:
                    print(link.process.pid, flush=True)
            link.send("heartbeat")
            time.sleep(0.05)
    """)
    proc = subprocess.Popen([sys.executable, "-c", ui], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        loop_pid = int(proc.stdout.readline())
        killed_at = time.time()
        proc.kill()
        proc.wait(10)
        deadline = time.monotonic() + TIMEOUT_S
        while _alive(loop_pid) and time.monotonic() < deadline:
            time.sleep(0.01)
        assert not _alive(loop_pid), "the loop process outlived its UI"
    finally:
        proc.kill()
    stopped_at, text = journal_stop(journal)
    print(f"UI killed → safe stop started after {(stopped_at - killed_at) * 1e3:.1f} ms")
    assert "ui_lost (hold)" in text and "pipe closed" in text
    assert stopped_at - killed_at < 1.0
    assert "quit: arm disabled" in journal.read_text()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie (exited, not yet reaped by its dead parent's reaper) counts as gone
    status = Path(f"/proc/{pid}/stat")
    return status.exists() and status.read_text().split()[2] != "Z"


def test_a_silent_ui_is_a_ui_lost_stop_after_the_heartbeat_timeout(tmp_path: Path) -> None:
    journal = tmp_path / "events.log"
    link = LoopProcess(LoopSpec(journal=journal, ui_timeout_s=0.3))
    try:
        link.wait_hello()
        link.send("start_stop")
        running = False
        deadline = time.monotonic() + TIMEOUT_S
        while not running and time.monotonic() < deadline:
            running = any(m[0] == "telemetry" and m[1]["state"] == "RUNNING"
                          for m in link.receive())
            # the last word to the loop: its clock is taken before the send, so the loop cannot
            # hear it earlier (a test descheduled between the two once measured 299.99 ms)
            silent_from = time.time()
            link.send("heartbeat")
            time.sleep(0.05)
        assert running
        link.process.join(TIMEOUT_S)                 # no more heartbeats
        assert link.process.exitcode == 0
        # the UI learns why: a send to the ended process fails quietly, and what the loop
        # sent before it ended is still read — its "bye", with the stop's own reason
        link.send("heartbeat")
        byes = [m for m in link.receive() if m[0] == "bye"]
        assert byes and byes[0][1]["reason"] == "ui_lost", byes
        link.receive()
        assert link.dead is not None
    finally:
        link.close()
    stopped_at, text = journal_stop(journal)
    print(f"UI silent → safe stop after {(stopped_at - silent_from) * 1e3:.0f} ms "
          "(ui_timeout_s 0.3)")
    assert "ui_lost (hold): no word from the dashboard" in text
    # the loop stamps a message with the start of the period it reads it in: up to a period
    # (1 ms) before it came
    assert 0.3 - 0.001 <= stopped_at - silent_from < 3.0


def test_the_loop_process_has_a_core_of_its_own_under_sched_fifo_and_journals_its_timing(
        tmp_path: Path) -> None:
    """Issue 41: the loop process pins itself to the core ``dedicated_cpus`` gives it and,
    there, runs under SCHED_FIFO at [loop] priority (as `autarep run` does; root here, else
    the journal says why not) — behind a browser on this machine the normal class let other
    work onto that core: 4–6 overruns per 1000 periods, 0–0.66 with SCHED_FIFO (the bench's
    browser cell). Its last event is its timing, as JSON (what that cell reads)."""
    cpus = dedicated_cpus()
    if cpus is None:
        pytest.fail("this test needs two CPUs (the loop's core and the UI's)")
    journal = tmp_path / "events.log"
    link = LoopProcess(LoopSpec(journal=journal, ui_timeout_s=UI_TIMEOUT_S), cpu=cpus[0])
    try:
        link.wait_hello()
        link.send("start_stop")
        periods, deadline = 0, time.monotonic() + TIMEOUT_S
        while periods < 200 and time.monotonic() < deadline:
            periods = max([periods] + [m[1]["periods"] for m in link.receive()
                                       if m[0] == "telemetry"])
            link.send("heartbeat")
            time.sleep(0.05)
        pid = link.process.pid
        assert pid is not None and os.sched_getaffinity(pid) == {cpus[0]}
        fifo = os.sched_getscheduler(pid) == os.SCHED_FIFO
        assert fifo or os.geteuid() != 0                 # root always gets it
        if fifo:                                         # and the journal says what it got
            assert os.sched_getparam(pid).sched_priority == default_config().priority
            assert f"loop: SCHED_FIFO 40 on CPU {cpus[0]}, a core of its own" in \
                journal.read_text()
        else:
            assert "loop: the normal class: SCHED_FIFO 40 needs root" in journal.read_text()
        link.send("quit")
        link.process.join(TIMEOUT_S)
        assert link.process.exitcode == 0
    finally:
        link.close()
    last = journal.read_text().splitlines()[-1]
    assert TIMING_EVENT in last, last
    timing = json.loads(last.split(TIMING_EVENT, 1)[1])
    assert timing["periods"] > 0 and timing["stop_reason"] == "completed"
    assert set(timing) >= {"overruns", "skipped", "jitter_p50_us", "jitter_p99_us",
                           "jitter_max_us"}


def test_a_slow_ui_keeps_the_arm_a_hung_one_stops_it_and_the_estop_key_acts_at_once(
        tmp_path: Path) -> None:
    """Issue 41: a browser's page capture held the app's event loop for about a second and the
    loop stopped as ui_lost. With the shipped 0.5 s bound: an event loop held 1.2 s keeps the
    arm running (the heartbeat thread beats on); the E-stop key, pressed while the event loop
    is held, reaches the loop from the driver's input thread at once, not when the hold ends;
    and an event loop held past ``hung_ui_s`` is a hung UI: ui_lost."""
    import threading

    from textual import events
    from textual.drivers.headless_driver import HeadlessDriver

    from autarep_hw.faces.dashboard.app import estop_driver
    journal = tmp_path / "events.log"
    # ui_timeout_s: the shipped 0.5 s, the subject here. The loop on a core of its own, as
    # `autarep dashboard` runs it, and riding out overruns (TOLERANT): beside four busy
    # processes the loop in the normal class on shared cores stopped as overrun once in 3 tries
    config = tmp_path / "tolerant.toml"
    config.write_text(TOLERANT)
    cpus = dedicated_cpus()
    link = LoopProcess(LoopSpec(config_path=config, journal=journal),
                       cpu=None if cpus is None else cpus[0])
    app = Dashboard(link, link.wait_hello(), hung_ui_s=2.0)
    pressed: list[float] = []

    async def drive() -> None:
        async with app.run_test(size=(140, 45)) as pilot:
            await until(pilot, lambda: state(app) == "RUNNING" and app.status["periods"] > 300,
                        "RUNNING")
            time.sleep(1.2)                        # the event loop held: a slow UI
            periods = app.status["periods"]
            await until(pilot, lambda: app.status["periods"] > periods + 200, "periods")
            assert state(app) == "RUNNING", app.status
            driver = estop_driver(HeadlessDriver)(app)

            def press_estop() -> None:             # as the terminal's input thread would
                pressed.append(time.time())
                driver.process_message(events.Key("e", "e"))

            threading.Timer(0.2, press_estop).start()
            time.sleep(1.5)                        # held again; the key comes in the meantime
            await until(pilot, lambda: state(app) == "E-STOP", "E-STOP")
            await pilot.press("r", "s")            # reset, start again
            await until(pilot, lambda: state(app) == "RUNNING", "RUNNING again")
            time.sleep(3.0)                        # held past hung_ui_s: a hung UI
            await until(pilot, lambda: app.status.get("reason") == "ui_lost", "ui_lost")
            await pilot.press("q")

    try:
        asyncio.run(drive())
    finally:
        link.close()
    stopped_at, text = journal_stop(journal)
    assert "stop: estop" in text, text
    print(f"E-stop key with the event loop held → stop {(stopped_at - pressed[0]) * 1e3:.0f} ms "
          "after the press")
    assert stopped_at - pressed[0] < 0.5           # the hold lasted 1.3 s more
    assert "ui_lost" in journal.read_text()


def test_a_ui_that_stops_reading_never_stalls_the_loop() -> None:
    """Issue 41: the loop process wrote its telemetry to the pipe itself, and a UI whose event
    loop was held 3 s filled it: the loop blocked in the write and stopped as an overrun (a
    563 ms stall). Its writes now go through a thread of their own (``Outbox``): with the UI
    held 4 s (and bounds that let it be), the arm runs on and the UI catches up."""
    link = LoopProcess(LoopSpec(ui_timeout_s=UI_TIMEOUT_S))
    app = Dashboard(link, link.wait_hello(), hung_ui_s=UI_TIMEOUT_S)

    async def drive() -> None:
        async with app.run_test(size=(140, 45)) as pilot:
            await until(pilot, lambda: state(app) == "RUNNING" and app.status["periods"] > 300,
                        "RUNNING")
            time.sleep(4.0)                        # the UI reads nothing for 4 s
            periods = app.status["periods"]
            await until(pilot, lambda: app.status["periods"] > periods + 4000, "catching up")
            assert state(app) == "RUNNING", app.status
            await pilot.press("q")

    try:
        asyncio.run(drive())
    finally:
        link.close()


# riding out this shared machine's stalls (the real-time bounds have their own tests in
# test_hil.py): long stalls allowed, no overrun bounds, collision detection off (a stall's
# d̂ spike is not a collision), a 500 ms board watchdog and reply timeout
TOLERANT = """
[safety]
max_stall_s = 0.5
max_consecutive_overruns = 1000000
max_overrun_share = 1.0
collision_threshold_nm = false
"""


def test_the_dashboard_over_the_serial_emulator(tmp_path: Path) -> None:
    """The real-time emulated board on a pty: the dashboard runs, shows the link counters,
    refuses the disturbance switch (a board injects none) and quits with a safe stop."""
    config = tmp_path / "tolerant.toml"
    config.write_text(TOLERANT)
    emulator, port = emulate_cli.start_on_pty(config)
    try:
        link = LoopProcess(LoopSpec(backend_url=f"serial:{port}", config_path=config,
                                    ui_timeout_s=UI_TIMEOUT_S,
                                    backend_options=(("watchdog_ms", 500),
                                                     ("reply_timeout_s", 0.2))))
        app = Dashboard(link, link.wait_hello())

        async def drive() -> None:
            async with app.run_test(size=(140, 45)) as pilot:
                await until(pilot, lambda: state(app) == "RUNNING"
                            and app.status["periods"] > 500, "RUNNING over the pty")
                assert app.hello["backend"] == f"serial:{port}"
                assert app.status["counters"]["frames_sent"] > 500
                assert "frames_sent" in str(app.header_text())
                await pilot.press("d")                 # a board injects no disturbance
                await until(pilot, lambda: any("injects none" in line
                                               for line in app.query_one("#events",
                                                                         Log).lines),
                            "the refusal")
                assert app.status["disturbance_on"] and state(app) == "RUNNING", \
                    (app.status["reason"], app.status["message"])
                await pilot.press("q")
                await until(pilot, lambda: app.loop_ended, "the safe stop")
            assert app.return_code == 0 and not app.status["enabled"]

        try:
            asyncio.run(drive())
        finally:
            link.close()
    finally:
        emulator.kill()
        emulator.wait()


def test_the_dashboard_on_emulated_can_drives(tmp_path: Path) -> None:
    """``autarep dashboard --backend can:virtual:dash --emulate``: the loop's process starts the
    drives on the virtual bus (one process's) and runs; E-stop disables the drives."""
    config = tmp_path / "tolerant.toml"
    config.write_text(TOLERANT)
    link = LoopProcess(LoopSpec(backend_url="can:virtual:dash", config_path=config,
                                ui_timeout_s=UI_TIMEOUT_S,
                                emulate=True, backend_options=(("watchdog_ms", 500),
                                                               ("reply_timeout_s", 0.2))))
    app = Dashboard(link, link.wait_hello())

    async def drive() -> None:
        async with app.run_test(size=(140, 45)) as pilot:
            await until(pilot, lambda: state(app) == "RUNNING"
                        and app.status["periods"] > 500, "RUNNING on the CAN drives")
            assert app.hello["backend"] == "can:virtual:dash"
            assert app.status["counters"]["tpdos_received"] > 5000
            await pilot.press("e")
            await until(pilot, lambda: state(app) == "E-STOP" and not app.status["enabled"],
                        "the E-stop")
            await pilot.press("q")
            await until(pilot, lambda: app.loop_ended, "the safe stop")
        assert app.return_code == 0

    try:
        asyncio.run(drive())
    finally:
        link.close()


def test_position_bar() -> None:
    assert position_bar(0.0, -1.0, 1.0, 5) == "├──●──┤"
    assert position_bar(-1.0, -1.0, 1.0, 5) == "├●────┤"
    assert position_bar(2.0, -1.0, 1.0, 5).endswith("▶")


class RecordedLink:
    """The messages of a deterministic lock-step run of the live loop, replayed once: the
    screen of a known state, for the snapshot."""

    def __init__(self, messages: list[tuple[Any, ...]]) -> None:
        self.messages, self.dead = messages, None

    def send(self, *command: Any) -> None:
        pass

    def receive(self) -> list[tuple[Any, ...]]:
        messages, self.messages = self.messages, []
        return messages


def recorded_run() -> tuple[dict[str, Any], RecordedLink]:
    config = default_config()
    live = LiveLoop(open_backend("sim", **config.sim_options()), config, realtime=False)
    live.apply("start_stop")
    messages: list[tuple[Any, ...]] = []
    for k in range(3000):
        live.step()
        if k == 1500:
            live.apply("controller", "pbc")
        if k % 50 == 49:
            rows, events = live.drain()
            messages.append(("telemetry", live.status(), rows, events))
    return live.describe(), RecordedLink(messages)


def test_main_screen_snapshot(snap_compare: Any) -> None:
    hello, link = recorded_run()
    app = Dashboard(link, hello, autostart=False)
    assert snap_compare(app, terminal_size=(140, 45))


@pytest.mark.parametrize("args", [["--config", "missing.toml"],
                                  ["--emulate"],
                                  ["--backend", "serial:/dev/nonexistent-autarep"],
                                  ["--foxglove", "70000"],
                                  ["--host", "0.0.0.0"]])
def test_bad_input_is_one_line_and_exit_2(args: list[str]) -> None:
    out = subprocess.run([sys.executable, "-m", "autarep_hw.faces.cli", "dashboard", *args],
                         capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert out.returncode == 2, out.stderr
    assert out.stderr.startswith("autarep: error: ") and out.stderr.count("\n") == 1, out.stderr


ANSI = re.compile(r"\x1b(\[[0-9;?<>=]*[ -/]*[@-~]|\][^\x07\x1b]*(\x07|\x1b\\)|[()][0-9A-B]|[=>78])")


class Terminal:
    """A pseudo-terminal of ``columns``×``rows`` with a process on it; ``text`` is everything
    it printed with the escape sequences taken out."""

    def __init__(self, args: list[str], columns: int, rows: int) -> None:
        self.master, slave = os.openpty()
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", rows, columns, 0, 0))
        self.process = subprocess.Popen(args, stdin=slave, stdout=slave, stderr=slave,
                                        env={**os.environ, "TERM": "xterm-256color"},
                                        start_new_session=True)
        os.close(slave)
        self.raw = b""

    @property
    def text(self) -> str:
        return ANSI.sub("", self.raw.decode("utf-8", "replace"))

    def read_until(self, condition: Callable[[str], bool], what: str) -> float:
        """Read until ``condition(text)``; returns the seconds it took."""
        start = time.monotonic()
        while not condition(self.text):
            if time.monotonic() - start > TIMEOUT_S:
                raise AssertionError(f"timed out waiting for {what}; the screen said "
                                     f"{self.text[-600:]!r}")
            ready, _, _ = select.select([self.master], [], [], 0.1)
            if ready:
                try:
                    self.raw += os.read(self.master, 65536)
                except OSError:             # the process ended and closed the terminal
                    break
        return time.monotonic() - start

    def type(self, keys: bytes) -> None:
        os.write(self.master, keys)

    def close(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
        self.process.wait(10)
        os.close(self.master)


def test_autarep_dashboard_on_a_real_terminal() -> None:
    """What a newcomer meets: `autarep dashboard` on a 140×45 terminal shows the joints and the
    controller, its numbers change, `e` shows E-STOP, and `q` exits 0 (times printed)."""
    terminal = Terminal([sys.executable, "-m", "autarep_hw.faces.cli", "dashboard"], 140, 45)
    try:
        shown = terminal.read_until(lambda s: "wrist_roll" in s and "SMC" in s
                                    and "RUNNING" in s, "the joints, SMC and RUNNING")
        times = re.compile(r"t (\d+\.\d\d) s")
        changing = terminal.read_until(lambda s: len(set(times.findall(s))) >= 3,
                                       "the run's time changing")
        terminal.type(b"e")
        estop = terminal.read_until(lambda s: "E-STOP" in s and "estop:" in s, "E-STOP")
        terminal.type(b"q")
        terminal.read_until(lambda s: terminal.process.poll() is not None, "the exit")
        assert terminal.process.wait(10) == 0
        print(f"on screen after {shown:.1f} s, numbers changing {changing:.1f} s later, "
              f"E-STOP {estop:.2f} s after the key")
    finally:
        terminal.close()


def cpu_seconds(pid: int) -> float:
    """The CPU time [s] a process has used so far (its threads' user + system)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def loop_process_of(pid: int) -> int:
    """The dashboard's loop process: its child started by multiprocessing's spawn (not the
    resource tracker)."""
    children = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    for child in map(int, children):
        command = Path(f"/proc/{child}/cmdline").read_bytes()
        if b"multiprocessing.spawn" in command:
            return child
    raise AssertionError(f"no loop process among {children}")


@pytest.mark.parametrize(("stop", "shown", "leave", "code"), [
    ("ui_lost", "ui_lost", b"q", 0),            # the app frozen 1.2 s (SIGSTOP, SIGCONT)
    ("estop", "E-STOP", b"\x03", 0),            # the E-stop key, then Ctrl-C
    ("loop_died", "loop_died", "SIGTERM", 1),   # the loop process killed, then SIGTERM
])
def test_after_a_stop_the_dashboard_idles_and_ends_at_once(stop: str, shown: str,
                                                           leave: bytes | str,
                                                           code: int) -> None:
    """Issue 41: after a stop the dashboard renders nothing without a change — at most 2 % of a
    core over 3 s (measured: 0 ticks of the process's CPU clock; before, 50–80 % after a
    ui_lost, 14 % after an E-stop) — and `q`, Ctrl-C and SIGTERM end it (measured 0.6–0.75 s;
    bound here 2 s for a loaded machine). After a frozen terminal (a SIGSTOP that did not come
    through Textual's own suspend) the app used to keep two writer threads and two input
    threads, burn a core and never exit (dashboard/terminal_driver.py)."""
    terminal = Terminal([sys.executable, "-m", "autarep_hw.faces.cli", "dashboard"], 140, 45)
    pid = terminal.process.pid
    try:
        terminal.read_until(lambda s: "RUNNING" in s, "RUNNING")
        if stop == "ui_lost":
            os.kill(pid, signal.SIGSTOP)
            time.sleep(1.2)
            os.kill(pid, signal.SIGCONT)
        elif stop == "estop":
            terminal.type(b"e")
        else:
            os.kill(loop_process_of(pid), signal.SIGKILL)
        terminal.read_until(lambda s: shown in s[-4000:], shown)
        settle = time.monotonic() + 1.0               # the stop's last redraws
        terminal.read_until(lambda s: time.monotonic() > settle, "a second")
        before, start = cpu_seconds(pid), time.monotonic()
        terminal.read_until(lambda s: time.monotonic() - start > 3.0, "three idle seconds")
        share = (cpu_seconds(pid) - before) / (time.monotonic() - start)
        assert share <= 0.02, f"{share:.1%} of a core after {stop}"
        asked = time.monotonic()
        if isinstance(leave, bytes):
            terminal.type(leave)
        else:
            os.kill(pid, signal.SIGTERM)
        terminal.read_until(lambda s: terminal.process.poll() is not None, "the exit")
        took = time.monotonic() - asked
        assert terminal.process.wait(10) == code
        assert took < 2.0, f"{took:.2f} s to exit after {stop}"
        print(f"{stop}: {share:.1%} of a core idle, exit {took:.2f} s after {leave!r}")
    finally:
        terminal.close()


def test_the_live_loop_over_foxglove_websocket() -> None:
    """`--foxglove`: a client of Foxglove's WebSocket protocol subscribes while the loop runs
    and receives the joint states (the five joints, times increasing with their log times),
    the links' transforms (consistent with the model's forward kinematics at the q of the same
    sample), the URDF on subscribing, and the E-stop as a log message."""
    from autarep_hw.faces.dashboard.foxglove_live import PROTOCOL, FoxgloveClient, FoxgloveLive
    from autarep_hw.faces.mcap_log import link_frames, transforms
    robot = default_config().robot
    live = FoxgloveLive(robot, "127.0.0.1", 0)              # 0: a free port
    link = LoopProcess(LoopSpec(ui_timeout_s=UI_TIMEOUT_S))
    app = Dashboard(link, link.wait_hello(), publisher=live)

    async def drive() -> None:
        async with app.run_test(size=(140, 45)) as pilot, aiohttp.ClientSession() as session, \
                session.ws_connect(f"ws://127.0.0.1:{live.port}",
                                   protocols=(PROTOCOL,)) as ws:
            client = FoxgloveClient(ws, TIMEOUT_S)
            await client.subscribe("/joint_states", "/tf", "/robot_description", "/log")
            while len(client.messages.get("/joint_states", [])) < 50 \
                    or "/robot_description" not in client.messages:
                await client.receive_one()
            await pilot.press("e")
            while not any("estop" in m["message"] for _, m in client.messages.get("/log", [])):
                await client.receive_one()
            assert client.channels["/tf"]["schemaName"] == "foxglove.FrameTransforms"
            await pilot.press("q")
            await until(pilot, lambda: app.loop_ended, "the loop's safe stop")
        states = client.messages["/joint_states"]
        assert all(m["joints"] == list(robot.joint_names) and len(m["q"]) == 5
                   and len(m["d_true"]) == 5 for _, m in states)
        times = [m["t"] for _, m in states]
        assert times == sorted(times) and times[-1] > times[0]
        assert all(ns == round(m["t"] * 1e9) for ns, m in states)
        tf_at = {ns: m for ns, m in client.messages["/tf"]}
        frames = link_frames(robot.pin_model)
        for ns, m in states[::20]:
            assert tf_at[ns] == transforms(robot, frames, m["t"], np.array(m["q"]))
        urdf = client.messages["/robot_description"][0][1]["data"]
        assert urdf.startswith("<") and "wrist_roll" in urdf

    try:
        asyncio.run(drive())
    finally:
        link.close()
        live.close()

