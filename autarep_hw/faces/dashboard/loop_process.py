"""The dashboard's loop in a process of its own, so that the UI's redraws never hold the loop's
interpreter (the GIL): measured here, a 1 kHz loop in a thread beside 8 ms of Python work 20
times a second went from jitter p99 22 µs to 7.3 ms.

The loop process (``serve``) opens the backend, runs ``LiveLoop`` and talks to the UI over one
``multiprocessing`` pipe: the UI sends commands (tuples) and a heartbeat; the loop sends
``("hello", describe)`` once, then ``("telemetry", status, rows, events)`` at ``PUBLISH_HZ``
when something changed (a stopped arm sends nothing: the UI then idles),
and ``("bye", status, timing)`` when it ends, or ``("error", message, exit code)`` when it
cannot start.
It polls the pipe once per period, so a command takes effect at the next period boundary.

The loop never waits for the UI: its messages go out through ``Outbox``, a thread of its own
that does the writing, so a UI that stops reading for a while (a held event loop) fills the
pipe and blocks that thread, not the loop; beyond ``OUTBOX_MESSAGES`` waiting, a publish is
skipped (the UI's plots then miss those rows).

If the UI dies, its end of the pipe closes and the loop sees it at once; if it stops answering
while the arm is enabled (no message for ``ui_timeout_s``: a hung UI is an E-stop key that no
longer works) — either way the named stop ``ui_lost`` (a controlled hold, then disable), and
the loop process ends. The other way round,
``LoopProcess.receive`` reports a dead loop process so the UI can show FAULT.
"""

from __future__ import annotations

import contextlib
import json
import multiprocessing
import os
import queue
import signal
import threading
import time
import warnings
from dataclasses import dataclass, replace
from multiprocessing.connection import Connection
from multiprocessing.reduction import ForkingPickler
from pathlib import Path
from typing import Any

from autarep_hw.errors import AutarepError, ConfigError

PUBLISH_HZ = 20.0
# messages waiting for a UI that does not read them, 2 s of telemetry: beyond, a publish is
# skipped (an event loop held 3 s filled the pipe and stalled the loop 563 ms: issue 41)
OUTBOX_MESSAGES = 40
# the session's last event: its real-time figures (``LiveLoop.timing``) and the reason of the
# stop that ended it ("completed" for none) as JSON after this
TIMING_EVENT = "loop timing: "
OUTBOX_CLOSE_S = 5.0          # how long the last message ("bye") may wait for the UI [s]
UI_TIMEOUT_S = 0.5


@dataclass(frozen=True)
class LoopSpec:
    """What the loop process opens: the experiment file (None: the built-in default) with the
    command line's overrides, the backend URL and its options, a calibration file, whether the
    UI starts the arm at once (the simulated arm and an emulated device), whether its
    latched stops outlive the process (a real arm: autarep_hw/latch.py), the file the
    events are journalled to (appended), and whether the loop's process starts the emulated
    device behind the URL first (``autarep_hw.sim_backend.emulated``)."""

    backend_url: str = "sim"
    config_path: Path | None = None
    controller: str | None = None
    observer: str | None = None
    calibration: Path | None = None
    backend_options: tuple[tuple[str, Any], ...] = ()
    autostart: bool = True
    persistent_latch: bool = False
    ui_timeout_s: float = UI_TIMEOUT_S
    realtime: bool = True
    journal: Path | None = None
    emulate: bool = False
    cpu: int | None = None      # the CPU the loop process pins itself to (a core of its own)


def load_spec_config(spec: LoopSpec) -> Any:
    """The spec's experiment config with the command line's overrides and the calibration
    file's collision bounds, validated (ConfigError names the file and key)."""
    from autarep_hw.calibration_file import load_calibration
    from autarep_hw.config import default_config, load_config
    overrides = {"controller": spec.controller, "observer": spec.observer}
    config = (load_config(spec.config_path, **overrides) if spec.config_path
              else default_config(**overrides))
    if spec.calibration is None:
        return config
    return config.with_calibration(load_calibration(spec.calibration, config.robot.joint_names),
                                   spec.calibration)


def serve(conn: Connection, spec: LoopSpec) -> None:
    """The loop process: open, run the live loop until quit or the UI goes away, close."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)      # Ctrl-C belongs to the UI
    if spec.cpu is not None:          # before any thread starts: each inherits it
        os.sched_setaffinity(0, {spec.cpu})
    # the UI's process loaded the same files first and showed their warnings, one line each;
    # printed again from here they would land on the dashboard's screen
    warnings.simplefilter("ignore")
    from autarep_hw import latch
    from autarep_hw.backend import open_backend
    from autarep_hw.calibration_file import load_calibration
    from autarep_hw.loop import FIFO_SPIN_S
    from autarep_hw.safety import SafetyStop
    from autarep_hw.scheduling import fifo_priority, granted
    from autarep_hw.session import LiveLoop
    from autarep_hw.sim_backend.emulated import emulated
    device = contextlib.ExitStack()
    try:
        config = load_spec_config(spec)
        calibration = (load_calibration(spec.calibration, config.robot.joint_names)
                       if spec.calibration else None)
        url = spec.backend_url
        if spec.emulate:
            url, _ = device.enter_context(emulated(url, config, spec.config_path))
        options = (config.sim_options() if url == "sim"
                   else {"rate_hz": config.rate_hz, "robot": config.robot,
                         **dict(spec.backend_options)})
        backend = open_backend(url, calibration=calibration, **options)
    except AutarepError as exc:
        device.close()
        conn.send(("error", str(exc), 2 if isinstance(exc, ConfigError) else 3))
        return
    with device, backend, contextlib.ExitStack() as stack:
        journal = (stack.enter_context(spec.journal.open("a", encoding="utf-8"))
                   if spec.journal else None)
        live = LiveLoop(backend, config, realtime=spec.realtime, journal=journal)
        key = latch.latch_key(url, backend.arm_id)          # the arm's own ID where it has one
        latched = latch.read_latch(key) if spec.persistent_latch else None
        if latched is not None:
            live.supervisor.latch(SafetyStop(latched["reason"], latched["message"]))
            live.state, live.reason = "FAULT", latched["reason"]
            live.message = f"latched since {latched['since']}: {latched['message']}"
        conn.send(("hello", live.describe()))
        # SCHED_FIFO at [loop] priority as `autarep run` asks, on a core of the loop's own only
        # (without one — one CPU, or a LoopProcess made without ``cpu`` — the normal class: at
        # SCHED_FIFO on cores shared with the UI, the loop once starved a test's UI into a
        # ui_lost stop beside two busy processes) and not beside an emulated board's threads in this
        # process (they need the time the loop would spin away). With the UI's core saturated
        # (a browser on this machine) the normal class let the machine's other work onto the
        # loop's core: 4–6 overruns per 1000 periods. The outbox's thread, started inside,
        # inherits the class: it takes the GIL too, and preempted by a normal-class process
        # while holding it, would hold the loop.
        own_core = spec.cpu is not None and spec.realtime and not spec.emulate
        with fifo_priority(config.priority if own_core else 0, own_cpu=True) as scheduling:
            if granted(scheduling):
                live.spin_s = FIFO_SPIN_S
            live.event(f"loop: {scheduling}" + (f" on CPU {spec.cpu}, a core of its own"
                                                if spec.cpu is not None else ""))
            outbox = Outbox(conn)
            _run(conn, outbox, live, spec)
        # the journal keeps them too
        live.event(TIMING_EVENT + json.dumps({**live.timing(),
                                              "stop_reason": live.reason or "completed"}))
        if spec.persistent_latch:
            if live.supervisor.latched is not None and latched is None:
                stop = live.supervisor.latched
                latch.write_latch(key, url, stop.reason, str(stop))
            elif live.supervisor.latched is None:
                latch.clear_latch(key)
    outbox.close(("bye", live.status(), live.timing()))


class Outbox:
    """The loop process's messages to the UI, written by a thread of their own: the loop
    pickles a message and hands it over (``offer``, never blocking); the thread's write is
    the one that waits when the UI does not read (it releases the GIL meanwhile)."""

    def __init__(self, conn: Connection) -> None:
        self._conn = conn
        self._queue: queue.Queue[memoryview | None] = queue.Queue(maxsize=OUTBOX_MESSAGES)
        self.broken = False           # a write failed: the UI's end is closed
        self.skipped = 0              # messages not sent: the outbox was full
        self._thread = threading.Thread(target=self._write_all, name="loop-outbox",
                                        daemon=True)
        self._thread.start()

    def offer(self, message: tuple[Any, ...]) -> None:
        try:
            self._queue.put_nowait(ForkingPickler.dumps(message))
        except queue.Full:
            self.skipped += 1

    def close(self, last: tuple[Any, ...]) -> None:
        """Send ``last`` after what is waiting, then end the thread (within OUTBOX_CLOSE_S
        each: a UI that no longer reads does not hold the process; one that is gone, not at
        all)."""
        if self.broken:
            return
        with contextlib.suppress(queue.Full):
            self._queue.put(ForkingPickler.dumps(last), timeout=OUTBOX_CLOSE_S)
            self._queue.put(None, timeout=OUTBOX_CLOSE_S)
        self._thread.join(OUTBOX_CLOSE_S)

    def _write_all(self) -> None:
        while (data := self._queue.get()) is not None:
            try:
                self._conn.send_bytes(data)
            except OSError:
                self.broken = True
                return


def _run(conn: Connection, outbox: Outbox, live: Any, spec: LoopSpec) -> None:
    from autarep_hw.loop import collector_frozen
    heard = time.monotonic()
    next_publish = heard
    published: dict[str, Any] | None = None     # the status last sent
    with collector_frozen(spec.realtime):
        while not live.finished:
            live.step()
            now = time.monotonic()
            try:
                while conn.poll():
                    message = conn.recv()
                    heard = now
                    if message[0] == "estop":
                        _estop(live)
                    elif message[0] != "heartbeat":
                        live.apply(*message)
                if live.enabled and now - heard > spec.ui_timeout_s:
                    _lose_ui(live, f"no word from the dashboard for {now - heard:.2f} s "
                             f"(ui_timeout_s = {spec.ui_timeout_s:g})")
                    return
                if outbox.broken:
                    raise EOFError
                if now >= next_publish:
                    next_publish = now + 1.0 / PUBLISH_HZ
                    rows, events = live.drain()
                    status = live.status()
                    if rows or events or status != published:    # stopped: nothing new
                        outbox.offer(("telemetry", status, rows, events))
                        published = status
            except (EOFError, OSError):
                _lose_ui(live, "the dashboard's pipe closed (its process died)")
                return


def _estop(live: Any) -> None:
    """The E-stop, timed from the command's arrival to the outputs off, as an event."""
    arrived = time.perf_counter()
    periods = live.periods
    live.apply("estop")
    off_us = (time.perf_counter() - arrived) * 1e6
    if not live.enabled and live.periods == periods:
        live.event(f"E-stop: outputs off {off_us:.0f} µs after the command arrived, before "
                   "the next period")


def _lose_ui(live: Any, message: str) -> None:
    if live.enabled:
        live.fail("ui_lost", message)
    live.quit()


# the CPUs the dashboard shares between its loop and its UI, as `autarep dashboard --web` hands
# them to each session's app (the server itself keeps off the loop's core, and its children
# inherit that narrower set); unset, this process's own
SHARED_CPUS_VARIABLE = "AUTAREP_DASHBOARD_CPUS"


def dedicated_cpus() -> tuple[int, set[int]] | None:
    """With two CPUs or more: the one the loop process gets to itself (the last) and the
    others, for the UI; None on one CPU. Measured here (2 cores), the UI drawing beside the
    1 kHz loop without this raised the loop's jitter p99 from 1 µs to 45–64 µs in some runs:
    the scheduler put the UI, or what it displaced, on the loop's core. The CPUs shared are
    ``$AUTAREP_DASHBOARD_CPUS`` (comma-separated) when set, else this process's affinity."""
    shared = os.environ.get(SHARED_CPUS_VARIABLE)
    cpus = ({int(cpu) for cpu in shared.split(",")} if shared
            else os.sched_getaffinity(0))
    if len(cpus) < 2:
        return None
    loop_cpu = max(cpus)
    return loop_cpu, cpus - {loop_cpu}


def keep_off_the_loops_core() -> tuple[int, set[int]] | None:
    """Pin this process (and what it starts from now on) to the UI's CPUs of
    ``dedicated_cpus``, telling its children which CPUs are shared
    (``$AUTAREP_DASHBOARD_CPUS``); returns ``dedicated_cpus()``."""
    cpus = dedicated_cpus()
    if cpus is not None:
        os.environ[SHARED_CPUS_VARIABLE] = ",".join(str(c) for c in sorted({cpus[0], *cpus[1]}))
        os.sched_setaffinity(0, cpus[1])
    return cpus


class LoopProcess:
    """The UI's side: starts ``serve`` in a spawned process (pinned to ``cpu`` when given),
    sends commands, receives messages, and tells when the loop process has died."""

    def __init__(self, spec: LoopSpec, cpu: int | None = None) -> None:
        context = multiprocessing.get_context("spawn")
        self._conn, child_conn = context.Pipe()
        # the UI sends from its event loop, its heartbeat thread and its driver's input thread
        self._send_lock = threading.Lock()
        self.process = context.Process(target=serve, args=(child_conn, replace(spec, cpu=cpu)),
                                       daemon=True, name="autarep-loop")
        self.process.start()
        child_conn.close()           # so that the loop's death is an EOF here
        self.dead: str | None = None

    def wait_hello(self, timeout_s: float = 60.0) -> dict[str, Any]:
        """The loop's description once it is up; AutarepError (ConfigError for exit code 2)
        with the loop's own message if it could not start."""
        if not self._conn.poll(timeout_s):
            self.close()
            raise AutarepError(f"the loop process did not start within {timeout_s:g} s")
        try:
            message = self._conn.recv()
        except EOFError:
            raise AutarepError(f"the loop process died at start (exit code "
                               f"{self.process.exitcode})") from None
        if message[0] == "error":
            self.process.join(5.0)
            raise (ConfigError if message[2] == 2 else AutarepError)(message[1])
        description: dict[str, Any] = message[1]
        return description

    def send(self, *command: Any) -> None:
        """Send a command; a loop process that has ended is not an error here: ``receive``
        still reads what it sent before it ended (its "bye", with the stop's reason), then
        reports it dead."""
        if self.dead is None:
            with self._send_lock, contextlib.suppress(OSError):
                self._conn.send(command)

    def receive(self) -> list[tuple[Any, ...]]:
        """Every message waiting; sets ``dead`` when the loop process has ended."""
        messages: list[tuple[Any, ...]] = []
        if self.dead is not None:
            return messages
        try:
            while self._conn.poll():
                messages.append(self._conn.recv())
        except (EOFError, OSError):
            self.process.join(1.0)
            self.dead = f"the loop process died (exit code {self.process.exitcode})"
        return messages

    def close(self, timeout_s: float = 5.0) -> int | None:
        """Ask the loop to quit (a safe stop), wait for it, and end it if it will not;
        returns its exit code."""
        self.send("quit")
        deadline = time.monotonic() + timeout_s
        while self.process.is_alive() and time.monotonic() < deadline:
            self.receive()
            self.process.join(0.05)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(2.0)
        self._conn.close()
        return self.process.exitcode
