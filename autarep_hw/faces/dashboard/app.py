"""The terminal dashboard (Textual): watch and drive the arm live on any backend.

The UI never runs the loop: it talks to the loop process (``loop_process``) through a
``link`` — ``LoopProcess`` in use, any object with ``send``, ``receive`` and ``dead`` in tests
— reading what the loop published at ``POLL_HZ`` (header, table, events; the plots at
``PLOT_HZ``) and sending the keys' commands and a heartbeat. What it shows is what the loop
process reported, never a guess of its own.

The heartbeat comes from a thread of its own (``HEARTBEAT_HZ``), so that a UI that is merely
slow — a redraw, a page captured in the browser — keeps the arm running; it beats only while
the event loop has run within ``HUNG_UI_S``, so a UI that really hangs stops the arm
(``ui_lost``) as one that is frozen or gone does. The E-stop key acts from the driver's input
thread (``estop_driver``), whatever the event loop is doing.
"""

from __future__ import annotations

import asyncio
import math
import signal
import threading
import time
from collections import deque
from typing import Any, ClassVar, Protocol

from rich.text import Text
from textual import events
from textual.app import App, ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal
from textual.coordinate import Coordinate
from textual.driver import Driver
from textual.message import Message
from textual.widgets import DataTable, Footer, Log, Static
from textual_plotext import PlotextPlot

POLL_HZ = 10.0
PLOT_HZ = 4.0                 # the plots redraw less often: one costs ~35 ms at 140×45
HISTORY_S = 5.0               # the plots' time window [s]
PLOT_EVERY = 4                # plot every 4th telemetry row (25 Hz): plotext's cost grows
                              # with the points, and a plot is ~60 characters wide
QUIT_TIMEOUT_S = 5.0          # how long `q` waits for the loop's safe stop
HEARTBEAT_HZ = 10.0           # the heartbeat thread's beat (the loop's bound: ui_timeout_s, 0.5 s)
# the event loop may be held this long (a redraw, a page capture) before the UI counts as hung
# and the heartbeat stops [s]: a Chromium screenshot of the page held it 0.9–1.2 s (issue 41)
HUNG_UI_S = 3.0
ESTOP_KEY = "e"
STATE_STYLES = {"RUNNING": "bold green", "HOLD": "bold yellow", "DISABLED": "bold",
                "E-STOP": "bold white on red", "FAULT": "bold white on red"}
BAR_WIDTH = 9
# the table's columns: label and width [characters], 80 columns wide in all
COLUMNS = (("joint", 11), ("q_d rad", 7), ("q rad", 7), ("e mrad", 7), ("τ N·m", 7),
           ("d̂ N·m", 7), ("position", BAR_WIDTH + 2), ("", 3))


class Link(Protocol):
    dead: str | None

    def send(self, *command: Any) -> None: ...

    def receive(self) -> list[tuple[Any, ...]]: ...


class Publisher(Protocol):
    """Where else the telemetry goes (``foxglove_live.FoxgloveLive``)."""

    def publish(self, rows: list[list[float]]) -> None: ...

    def events(self, lines: list[str]) -> None: ...


def position_bar(q: float, low: float, high: float, width: int = BAR_WIDTH) -> str:
    """q [rad] within [low, high] as a bar: ``├───●──────┤``; ``◀``/``▶`` beyond a limit."""
    if q < low:
        return "◀" + "─" * (width + 1)
    if q > high:
        return "─" * (width + 1) + "▶"
    at = round((q - low) / (high - low) * (width - 1)) if high > low else 0
    return "├" + "─" * at + "●" + "─" * (width - 1 - at) + "┤"


def gripper_text(status: dict[str, Any]) -> str:
    """The gripper's command and, where the backend reports them, its opening and force."""
    text = "open" if status.get("gripper_open") else "close"
    opening, force = status.get("gripper_opening_m"), status.get("gripper_force_n")
    if opening is not None and force is not None:
        text += f" {opening * 1e3:.1f} mm {force:+.1f} N"
    return text


class Dashboard(App[int]):
    """The main screen: header, joint table, two plots of the selected joint, events, keys."""

    TITLE = "autarep dashboard"
    ENABLE_COMMAND_PALETTE = False      # every action has its key; the footer needs the room
    CSS = """
    #header { height: 3; padding: 0 1; background: $panel; }
    #joints { height: auto; max-height: 8; }
    #plots { height: 1fr; min-height: 6; }
    PlotextPlot { width: 1fr; }
    #events { height: 4; border-top: solid $primary; }
    """
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("s", "start_stop", "Run"),
        Binding(ESTOP_KEY, "estop", "E-STOP"),
        Binding("r", "reset", "Reset"),
        Binding("c", "send('controller')", "Law"),
        Binding("o", "send('observer')", "Obs"),
        Binding("t", "send('reference')", "Ref"),
        Binding("j", "joint(1)", "Joint", show=False),
        Binding("k", "joint(-1)", "Joint", show=False),
        Binding("plus,equals_sign", "jog(1)", "Jog", key_display="+"),
        Binding("minus", "jog(-1)", "Jog", key_display="-"),
        Binding("h", "send('home')", "Home"),
        Binding("g", "send('gripper')", "Grip"),
        Binding("d", "send('disturbance')", "Dist"),
        Binding("q", "quit_safely", "Quit"),
        Binding("ctrl+c", "quit_safely", "Quit", show=False, priority=True),
    ]

    def __init__(self, link: Link, hello: dict[str, Any], *, autostart: bool = True,
                 poll_hz: float = POLL_HZ, publisher: Publisher | None = None,
                 hung_ui_s: float = HUNG_UI_S) -> None:
        super().__init__()
        self.link, self.hello, self.autostart, self.poll_hz = link, hello, autostart, poll_hz
        self.publisher = publisher
        self.joints: list[str] = hello["joints"]
        self.selected = 0
        self.status: dict[str, Any] = {}
        n = len(self.joints)
        self.history: deque[list[float]] = deque(
            maxlen=max(2, round(HISTORY_S * hello["rate_hz"] / hello["decimate"])))
        self.n = n
        self.quitting_since: float | None = None
        self.loop_ended = False
        self._rows_plotted = -1           # the history's rows at the last plot (-1: never)
        self._rows_seen = 0
        self.hung_ui_s = hung_ui_s
        self.event_loop_ran = time.monotonic()    # when poll_loop last ran [s, monotonic]
        self._heartbeat_stop = threading.Event()
        self._heartbeat = threading.Thread(target=self._beat, name="dashboard-heartbeat",
                                           daemon=True)

    def get_driver_class(self) -> type[Driver]:
        """In a Linux terminal, Textual's driver without its restart at a stray SIGCONT
        (``terminal_driver``); any other (the browser's, through textual-serve) as Textual
        chooses."""
        from textual.drivers.linux_driver import LinuxDriver

        from autarep_hw.faces.dashboard.terminal_driver import TerminalDriver
        chosen = super().get_driver_class()
        return estop_driver(TerminalDriver if chosen is LinuxDriver else chosen)

    # -- layout ---------------------------------------------------------------------------------
    def compose(self) -> ComposeResult:
        yield Static(id="header")
        yield DataTable(id="joints", cursor_type="row", zebra_stripes=True)
        with Horizontal(id="plots"):
            yield PlotextPlot(id="position")
            yield PlotextPlot(id="torque")
        yield Log(id="events", max_lines=500)
        yield Footer(compact=True)

    def on_mount(self) -> None:
        table = self.query_one("#joints", DataTable)
        for label, width in COLUMNS:
            table.add_column(label, width=width)
        for name in self.joints:
            table.add_row(name, "", "", "", "", "", "", "", key=name)
        self.set_interval(1.0 / self.poll_hz, self.poll_loop)
        self.set_interval(1.0 / PLOT_HZ, self._update_plots)
        # SIGTERM (a session's end, `kill`) quits as `q` does: the loop's safe stop, then exit
        asyncio.get_running_loop().add_signal_handler(signal.SIGTERM, self.action_quit_safely)
        self._heartbeat.start()           # beating before the arm is enabled, not after
        if self.autostart:
            self.link.send("start_stop")
        self.poll_loop()

    def on_unmount(self) -> None:
        self._heartbeat_stop.set()

    def _beat(self) -> None:
        """The heartbeat thread: one beat every 1/HEARTBEAT_HZ s while the event loop has run
        within ``hung_ui_s`` (HUNG_UI_S) and the loop process lives."""
        while not self._heartbeat_stop.wait(1.0 / HEARTBEAT_HZ):
            if (time.monotonic() - self.event_loop_ran <= self.hung_ui_s
                    and self.link.dead is None):
                self.link.send("heartbeat")

    # -- the loop's reports ---------------------------------------------------------------------
    def poll_loop(self) -> None:
        """Read what the loop published, send the heartbeat, redraw what changed (after the
        loop has ended nothing does: the dashboard idles). Nothing once the app is shutting down
        (a timer can fire while the screen's widgets are being removed)."""
        if not self.is_running:
            return
        self.event_loop_ran = time.monotonic()
        was_dead = self.link.dead is not None
        changed = False
        for message in self.link.receive():
            if message[0] == "telemetry":
                _, status, rows, events = message
                changed = changed or bool(rows or events) or status != self.status
                self.status = status
                self.history.extend(rows)
                self._rows_seen += len(rows)
                if self.publisher is not None:
                    self.publisher.publish(rows)
                    self.publisher.events(events)
                log = self.query_one("#events", Log)
                for event in events:
                    log.write_line(event)
            elif message[0] == "bye":
                self.status, self.loop_ended, changed = message[1], True, True
        if self.quitting_since is not None and (
                self.loop_ended or self.link.dead is not None
                or time.monotonic() - self.quitting_since > QUIT_TIMEOUT_S):
            code = 0 if self.loop_ended else 1
            self.exit(code, return_code=code)
            return
        if self.link.dead is not None and not self.loop_ended:
            self.status = {**self.status, "state": "FAULT", "reason": "loop_died",
                           "message": self.link.dead}
        if changed or (self.link.dead is not None) != was_dead:
            self.redraw()

    def redraw(self) -> None:
        """Header and table (the plots have their own, slower timer)."""
        self.query_one("#header", Static).update(self.header_text())
        if "q" in self.status:
            self._update_table()

    def header_text(self) -> Text:
        s, h = self.status, self.hello
        state = s.get("state", "…")
        text = Text()
        text.append(f"{h['backend']}", "bold")
        text.append(f"  {s.get('controller', '?').upper()} + {s.get('observer', '?')} DO"
                    f"  reference {s.get('reference', '?')}  ")
        text.append(f" {state} ", STATE_STYLES.get(state, "bold"))
        if s.get("reason"):
            text.append(f" {s['reason']}: {s.get('message', '')}", "red")
        rate = s.get("rate_hz")
        text.append(f"\nloop {'lock-step' if rate is None else f'{rate:.0f} Hz'} of "
                    f"{h['rate_hz']:g} Hz  jitter p99 "
                    f"{s.get('jitter_p99_us', 0):.0f} µs  overruns {s.get('overruns', 0)} "
                    f"(skipped {s.get('skipped', 0)})")
        # the link's counters that are not zero (all of them wrap an 80- or 140-column line)
        counters = {k: v for k, v in (s.get("counters") or {}).items() if v}
        if counters:
            text.append("  link " + " ".join(f"{k} {v}" for k, v in counters.items()))
        text.append(f"\nt {s.get('t', 0.0):.2f} s  gripper {gripper_text(s)}  disturbance "
                    f"{'on' if s.get('disturbance_on', True) else 'off'}  selected "
                    f"{self.joints[self.selected]}")
        return text

    def _update_table(self) -> None:
        s, h = self.status, self.hello
        table = self.query_one("#joints", DataTable)
        for j in range(self.n):
            q, q_d = s["q"][j], s["q_d"][j]
            values = (f"{q_d:+.4f}", f"{q:+.4f}", f"{(q_d - q) * 1e3:+.2f}",
                      f"{s['tau'][j]:+.3f}", f"{s['d_hat'][j]:+.3f}",
                      position_bar(q, h["lower_rad"][j], h["upper_rad"][j]),
                      Text("SAT", "bold red") if s["saturated"][j] else "")
            for column, value in enumerate(values, start=1):
                table.update_cell_at(Coordinate(j, column), value)

    def _update_plots(self) -> None:
        """The selected joint's q, q_d and τ, d̂ (and the true disturbance where there is
        one) over the history; nothing once the app is shutting down."""
        if not self.is_running or self._rows_plotted == self._rows_seen:
            return                        # nothing new since the last plot
        self._rows_plotted = self._rows_seen
        rows = list(self.history)[::PLOT_EVERY]
        j, n = self.selected, self.n
        name = self.joints[j]
        truth = [r[1 + 4 * n + j] for r in rows]
        self._plot("#position", f"{name}: q, q_d [rad]", rows,
                   {"q_d": 1 + j, "q": 1 + n + j})
        self._plot("#torque", f"{name}: τ, d̂, d [N·m]", rows,
                   {"τ": 1 + 2 * n + j, "d̂": 1 + 3 * n + j,
                    **({} if any(math.isnan(v) for v in truth) else {"d true": 1 + 4 * n + j})})

    def _plot(self, widget: str, title: str, rows: list[list[float]],
              columns: dict[str, int]) -> None:
        """Redraw one plot: each label's column of ``rows`` against their time."""
        plot = self.query_one(widget, PlotextPlot)
        plt = plot.plt
        plt.clear_data()
        plt.clear_figure()
        plt.title(title)
        if rows:
            t = [r[0] for r in rows]
            for label, column in columns.items():
                plt.plot(t, [r[column] for r in rows], label=label)
        plot.refresh()

    # -- keys -----------------------------------------------------------------------------------
    def action_send(self, command: str) -> None:
        self.link.send(command)

    def action_start_stop(self) -> None:
        self.link.send("start_stop")

    def action_estop(self) -> None:
        self.link.send("estop")

    def action_reset(self) -> None:
        self.link.send("reset")

    def action_joint(self, step: int) -> None:
        self.selected = (self.selected + step) % self.n
        self.query_one("#joints", DataTable).move_cursor(row=self.selected)
        self._show_selected()

    def on_data_table_row_highlighted(self, event: DataTable.RowHighlighted) -> None:
        self.selected = event.cursor_row
        self._show_selected()

    def _show_selected(self) -> None:
        """The header and the plots of the newly selected joint, at once."""
        self.redraw()
        self._rows_plotted = -1
        self._update_plots()

    def action_jog(self, sign: int) -> None:
        self.link.send("jog", self.selected, sign)

    def action_quit_safely(self) -> None:
        """Quit after the loop's safe stop (exit 0); after QUIT_TIMEOUT_S without it, exit 1."""
        if self.quitting_since is None:
            self.quitting_since = time.monotonic()
            self.link.send("quit")
            self.query_one("#events", Log).write_line("quitting: safe stop …")


def estop_driver(driver: type[Driver]) -> type[Driver]:
    """``driver`` whose input thread sends the E-stop key's command to the loop itself, before
    the key reaches the event loop (which may be busy rendering): the link's send is
    thread-safe. The key then reaches the app as any other (its binding sends the command
    again, which the loop takes as the same E-stop)."""

    class EstopDriver(driver):  # type: ignore[valid-type, misc]
        def process_message(self, message: Message) -> None:
            if isinstance(message, events.Key) and message.key == ESTOP_KEY:
                app = self._app
                if isinstance(app, Dashboard):
                    app.link.send("estop")
            super().process_message(message)

    EstopDriver.__name__ = EstopDriver.__qualname__ = f"Estop{driver.__name__}"
    return EstopDriver
