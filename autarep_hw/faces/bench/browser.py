"""The bench's browser cell: the live loop behind ``autarep dashboard --web`` with the page
open in headless Chromium (Debian's ``chromium``, driven by Playwright: both come with
``make bench``'s install), then ``q``; the loop's own figures from the session's journal (its
last event, ``loop_process.TIMING_EVENT``). Also what the browser dashboard's tests drive the
page with: ``open_dashboard`` (what the page has drawn) and ``wait_for``."""

from __future__ import annotations

import json
import os
import re
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from playwright.sync_api import Browser, Page

TIMEOUT_S = 30.0      # how long the page may take to show what is waited for [s]
ANSI = re.compile(r"\x1b(\[[0-9;?<>=]*[ -/]*[@-~]|\][^\x07\x1b]*(\x07|\x1b\\)|[()][0-9A-B]|[=>78])")


def open_dashboard(browser: Browser, url: str) -> tuple[Page, Callable[[], str]]:
    """A page on the dashboard at ``url`` and what it has drawn so far: the terminal bytes its
    WebSocket received, without the escape sequences (the page writes exactly those into its
    terminal)."""
    received: list[bytes] = []
    page = browser.new_page(viewport={"width": 1200, "height": 800})
    page.on("websocket", lambda ws: ws.on(
        "framereceived", lambda frame: received.append(
            frame if isinstance(frame, bytes) else frame.encode())))
    page.goto(url)
    return page, lambda: ANSI.sub("", b"".join(received).decode("utf-8", "replace"))


def wait_for(page: Page, condition: Callable[[], bool], what: str,
             page_text: Callable[[], str]) -> None:
    """Wait until ``condition()``, letting Playwright deliver the page's events meanwhile
    (``page.wait_for_timeout``: a plain sleep would hold them)."""
    deadline = time.monotonic() + TIMEOUT_S
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}; the page said "
                                 f"{page_text()[-600:]!r}")
        page.wait_for_timeout(100)


def free_port() -> int:
    """A TCP port nobody listens on now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def browser_loop_timing(duration_s: float, config: Path, ui_timeout_s: float) -> dict[str, Any]:
    """``autarep dashboard --web --config config`` with one page open in headless Chromium
    for ``duration_s`` of the loop's running, then ``q``: the loop process's figures over the
    session (``LiveLoop.timing``, as the journal has them) and its stop reason. Chromium is kept
    off the loop's core, as docs/dashboard.md advises for a browser on the arm's computer; the
    server keeps itself off it. {"not_run": why} without Chromium or Playwright."""
    chromium = shutil.which("chromium")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        return {"not_run": "needs Playwright (make bench installs it)"}
    if chromium is None:
        return {"not_run": "needs Chromium (the Debian package chromium)"}
    from autarep_hw.faces.dashboard.loop_process import TIMING_EVENT, dedicated_cpus
    with tempfile.TemporaryDirectory() as directory:
        journal = Path(directory) / "events.log"
        port = free_port()
        # the server first, from this process's whole set of CPUs: it divides them itself
        server = subprocess.Popen(
            [sys.executable, "-m", "autarep_hw.faces.cli", "dashboard", "--web", "--port",
             str(port), "--config", str(config), "--journal", str(journal),
             "--ui-timeout", str(ui_timeout_s)],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        cpus, own = dedicated_cpus(), os.sched_getaffinity(0)
        try:
            assert server.stdout is not None
            line = server.stdout.readline()
            if not line.startswith("autarep dashboard: serving on"):
                raise RuntimeError(f"autarep dashboard --web did not start: {line.strip()}")
            if cpus is not None:                   # Chromium, started from here, inherits it
                os.sched_setaffinity(0, cpus[1])
            with sync_playwright() as playwright:
                browser = playwright.chromium.launch(executable_path=chromium)
                page, text = open_dashboard(browser, f"http://localhost:{port}/")
                wait_for(page, lambda: "RUNNING" in text(), "RUNNING", text)
                page.wait_for_timeout(duration_s * 1000)
                page.locator(".xterm-helper-textarea").focus()
                page.keyboard.press("q")
                page.wait_for_selector("body.-closed", timeout=TIMEOUT_S * 1000)
                browser.close()
        finally:
            os.sched_setaffinity(0, own)
            server.terminate()
            server.wait(10)
        events = journal.read_text(encoding="utf-8").splitlines()
    for event in events:
        if TIMING_EVENT in event:
            timing: dict[str, Any] = json.loads(event.split(TIMING_EVENT, 1)[1])
            return timing
    raise RuntimeError(f"the browser session's journal has no {TIMING_EVENT.strip()!r} "
                       f"event: {events[-3:]}")
