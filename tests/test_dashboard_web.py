"""`autarep dashboard --web` driven in headless Chromium (Debian's `chromium`, launched by
Playwright): the page shows the five joints running, `e` shows E-STOP, `q` ends the session
after the loop's safe stop; a second browser meanwhile gets the "in use" page and its
WebSocket is refused, so no second loop runs on the arm. What the page draws is read from the
terminal bytes its WebSocket received (the page writes exactly those into its terminal).
Also the command line of the servers the dashboard can run (--web, --foxglove): warnings, bad
options, a port in use."""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import aiohttp
import pytest
from playwright.sync_api import sync_playwright

from autarep_hw.faces.bench.browser import TIMEOUT_S, free_port, open_dashboard, wait_for
from autarep_hw.faces.dashboard.loop_process import dedicated_cpus
from autarep_hw.faces.dashboard.web import IN_USE_CLOSE_CODE, is_loopback
from tests import debian
from tests.test_dashboard import TOLERANT, UI_TIMEOUT_S, cpu_seconds

JOINTS = ("waist", "shoulder", "elbow", "wrist_pitch", "wrist_roll")


@pytest.fixture
def chromium() -> str:
    path = shutil.which("chromium")
    debian.require([] if path else ["chromium"], "the browser dashboard's tests")
    assert path is not None
    return path


@contextlib.contextmanager
def off_the_loops_core() -> Iterator[None]:
    """This process, and the browser it starts, kept off the core the loop process gets
    (``dedicated_cpus``), as docs/dashboard.md advises for a browser on the arm's computer:
    here (2 cores) Chromium loading the page beside the loop stalled it for 57–112 ms in 4 of
    7 sessions, none in 6 with it kept off."""
    cpus = dedicated_cpus()
    before = os.sched_getaffinity(0)
    if cpus is not None:
        os.sched_setaffinity(0, cpus[1])
    try:
        yield
    finally:
        os.sched_setaffinity(0, before)


@pytest.fixture
def server(tmp_path: Path) -> Iterator[tuple[str, Path, subprocess.Popen[str]]]:
    """`autarep dashboard --web` on a free port (the experiment riding out this machine's
    stalls, and the loop waiting 5 s for a word from its UI: with a core busy, the browser
    beside the UI starved it past the default 0.5 s in 2 of 4 runs here, a ui_lost stop
    before the test's `e`); yields its URL, journal and process."""
    config, journal = tmp_path / "tolerant.toml", tmp_path / "events.log"
    config.write_text(TOLERANT)
    port = free_port()
    process = subprocess.Popen(
        [sys.executable, "-m", "autarep_hw.faces.cli", "dashboard", "--web", "--port", str(port),
         "--config", str(config), "--journal", str(journal), "--ui-timeout", str(UI_TIMEOUT_S)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert process.stdout is not None
    line = process.stdout.readline()
    assert line.startswith(f"autarep dashboard: serving on http://localhost:{port}"), line
    try:
        yield f"http://localhost:{port}/", journal, process
    finally:
        process.terminate()
        process.wait(10)


def status_of(url: str) -> tuple[int, str]:
    try:
        with urllib.request.urlopen(url, timeout=10) as response:
            return response.status, response.read().decode()
    except urllib.error.HTTPError as error:
        return error.code, error.read().decode()


async def second_websocket(url: str) -> int | None:
    """A second session's WebSocket: the close code the server ends it with."""
    async with aiohttp.ClientSession() as session, \
            session.ws_connect(url.replace("http", "ws") + "ws") as ws:
        await ws.receive(timeout=10)
        return ws.close_code


@pytest.mark.timing
def test_the_dashboard_in_a_browser_one_session_at_a_time(
        chromium: str, server: tuple[str, Path, subprocess.Popen[str]], tmp_path: Path) -> None:
    url, journal, _ = server
    with off_the_loops_core(), sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=chromium)
        page, text = open_dashboard(browser, url)
        wait_for(page, lambda: all(j in text() for j in JOINTS) and "RUNNING" in text(),
                 "the five joints RUNNING", text)
        # a second browser: the "in use" page; a WebSocket opened anyway is refused (from a
        # thread of its own: Playwright's event loop runs in this one)
        second = browser.new_context().new_page()
        response = second.goto(url)
        assert response is not None and response.status == 409
        assert "Another browser is driving this arm" in second.content()
        with concurrent.futures.ThreadPoolExecutor(1) as pool:
            assert pool.submit(asyncio.run, second_websocket(url)).result(30) \
                == IN_USE_CLOSE_CODE
        # the terminal takes the keys; under load one `e` was lost (never reached the app),
        # so it is pressed again every 2 s until the E-stop shows (it is idempotent: latched)
        deadline = time.monotonic() + TIMEOUT_S
        while "estop:" not in text() and time.monotonic() < deadline:
            page.bring_to_front()
            page.locator(".xterm-helper-textarea").focus()
            page.keyboard.press("e")
            page.wait_for_timeout(2000)
        wait_for(page, lambda: "estop:" in text(), "E-STOP after `e`", text)
        assert " E-STOP " in text()
        page.screenshot(path=str(tmp_path / "estop.png"))
        page.keyboard.press("q")
        page.wait_for_selector("body.-closed", timeout=TIMEOUT_S * 1000)   # "Session ended."
        browser.close()
    assert "quit: arm disabled" in journal.read_text()
    assert (tmp_path / "estop.png").read_bytes().startswith(b"\x89PNG")
    # the session over (its app process has exited: the page says "Session ended" as the
    # WebSocket closes, a moment before; under load that moment was long enough to see 409),
    # the next browser gets the dashboard
    deadline = time.monotonic() + TIMEOUT_S
    code, body = status_of(url)
    while code == 409 and time.monotonic() < deadline:
        time.sleep(0.1)
        code, body = status_of(url)
    assert code == 200 and "textual.js" in body


def descendants(pid: int) -> list[int]:
    """Every process below ``pid`` (Linux's /proc)."""
    found = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        for child in map(int, (task / "children").read_text().split()):
            found += [child, *descendants(child)]
    return found


@pytest.mark.timing
def test_a_closed_tab_after_a_ui_lost_stop_ends_its_app_and_loop_and_the_next_opens(
        chromium: str, tmp_path: Path) -> None:
    """Issue 41: a session's app frozen 1.2 s (SIGSTOP/SIGCONT: its loop stops as ui_lost, the
    default 0.5 s) idles (≤ 2 % of a core over 3 s with the page open), then its tab closed: the
    app, its loop process and the rest end within 2 s (measured 0.40 s; a plain close 0.70 s),
    nothing is left below the server, and the next browser gets a running dashboard. The server
    and its app keep off the loop's core, which the loop has alone (before, the server's page
    load beside the loop stalled it 100 ms once in 6 suites: an overrun stop before the
    ui_lost). Before, such an app kept rendering at 85–90 % of a core for minutes, ignored
    SIGTERM, and a second session was accepted beside it."""
    port = free_port()
    process = subprocess.Popen([sys.executable, "-m", "autarep_hw.faces.cli", "dashboard",
                                "--web", "--port", str(port)],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert process.stdout is not None
    assert process.stdout.readline().startswith("autarep dashboard: serving on")
    url = f"http://localhost:{port}/"
    try:
        with off_the_loops_core(), sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=chromium)
            page, text = open_dashboard(browser, url)
            wait_for(page, lambda: "RUNNING" in text(), "RUNNING", text)
            apps = [pid for pid in descendants(process.pid)
                    if b"faces.cli\x00dashboard" in Path(f"/proc/{pid}/cmdline").read_bytes()]
            assert apps, "no app process below the server"
            cpus = dedicated_cpus()
            if cpus is not None:     # the server and its app off the loop's core, the loop on it
                loops = [pid for pid in descendants(process.pid) if pid not in apps
                         and b"spawn_main" in Path(f"/proc/{pid}/cmdline").read_bytes()]
                assert os.sched_getaffinity(process.pid) == cpus[1]
                assert all(os.sched_getaffinity(pid) == cpus[1] for pid in apps)
                assert loops and all(os.sched_getaffinity(pid) == {cpus[0]} for pid in loops)
                if os.geteuid() == 0:       # root: the loop asked for SCHED_FIFO and has it
                    assert all(os.sched_getscheduler(pid) == os.SCHED_FIFO for pid in loops)
            for pid in apps:
                os.kill(pid, signal.SIGSTOP)
            time.sleep(1.2)
            for pid in apps:
                os.kill(pid, signal.SIGCONT)
            wait_for(page, lambda: "ui_lost" in text(), "the ui_lost stop", text)
            page.wait_for_timeout(1000)                  # the stop's last redraws
            before, start = sum(map(cpu_seconds, apps)), time.monotonic()
            page.wait_for_timeout(3000)
            share = (sum(map(cpu_seconds, apps)) - before) / (time.monotonic() - start)
            assert share <= 0.02, f"the stopped app used {share:.1%} of a core"
            page.close()
            closed = time.monotonic()
            while descendants(process.pid) and time.monotonic() - closed < 10.0:
                time.sleep(0.05)
            took = time.monotonic() - closed
            assert descendants(process.pid) == [], "processes left after the tab closed"
            assert took < 2.0, f"{took:.2f} s to end the closed tab's app and loop"
            page, text = open_dashboard(browser, url)
            wait_for(page, lambda: "RUNNING" in text(), "the next session RUNNING", text)
            browser.close()
        print(f"the stopped app idled at {share:.1%} of a core; it and its loop ended "
              f"{took:.2f} s after the close")
    finally:
        process.terminate()
        process.wait(10)


@pytest.mark.timing
def test_ctrl_c_on_the_server_ends_the_open_session_with_the_safe_stop(
        chromium: str, server: tuple[str, Path, subprocess.Popen[str]]) -> None:
    """Ctrl+C on `autarep dashboard --web` while a browser drives the arm: the session's app
    quits and its loop makes the safe stop before the server exits 0 (left to aiohttp's
    shutdown, the session ran on for ~20 s)."""
    url, journal, process = server
    with off_the_loops_core(), sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=chromium)
        page, text = open_dashboard(browser, url)
        wait_for(page, lambda: "RUNNING" in text(), "RUNNING", text)
        process.send_signal(signal.SIGINT)
        start = time.monotonic()
        assert process.wait(TIMEOUT_S) == 0
        took = time.monotonic() - start
        browser.close()
    assert "quit: arm disabled" in journal.read_text()
    assert took < 10.0, took          # the safe stop (≤ 5 s) and the app's exit, not a timeout
    print(f"Ctrl+C → server exited after {took:.2f} s, the arm stopped")


def test_a_host_open_to_the_network_is_warned_about() -> None:
    assert is_loopback("localhost") and is_loopback("127.0.0.1") and is_loopback("::1")
    assert not is_loopback("0.0.0.0") and not is_loopback("lab-pc.local")
    process = subprocess.Popen(
        [sys.executable, "-m", "autarep_hw.faces.cli", "dashboard", "--web", "--host",
         "0.0.0.0", "--port", str(free_port())],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert process.stderr is not None and process.stdout is not None
        warning = process.stderr.readline()
        assert warning.startswith("autarep dashboard: warning: --host 0.0.0.0 opens the "
                                  "dashboard"), warning
        assert process.stdout.readline().startswith("autarep dashboard: serving on")
    finally:
        process.terminate()
        process.wait(10)


@pytest.mark.parametrize(("args", "expected"), [
    (["--port", "8123"], "--port needs --web"),
    (["--port", "8000"], "--port needs --web"),              # the default's value, given
    (["--host", "localhost"], "--host needs --web or --foxglove"),
    (["--web", "--port", "70000"], "--port 70000 is not a TCP port"),
    (["--web", "--config", "missing.toml"], "missing.toml"),
    (["--web", "--ui-timeout", "inf"], "--ui-timeout must be finite"),
])
def test_bad_web_options_are_one_line_and_exit_2(args: list[str], expected: str) -> None:
    out = subprocess.run([sys.executable, "-m", "autarep_hw.faces.cli", "dashboard", *args],
                         capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert out.returncode == 2, out.stderr
    assert expected in out.stderr and out.stderr.count("\n") == 1, out.stderr


@pytest.mark.parametrize(("server", "expected"), [
    (["--web", "--port"], "autarep dashboard --web: cannot listen on 127.0.0.1:"),
    (["--foxglove"], "autarep dashboard --foxglove: cannot listen on 127.0.0.1:"),
])
def test_a_port_in_use_is_one_line_and_exit_2(server: list[str], expected: str) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        out = subprocess.run([sys.executable, "-m", "autarep_hw.faces.cli", "dashboard",
                              *server, str(port), "--host", "127.0.0.1"],
                             capture_output=True, text=True, timeout=60,
                             stdin=subprocess.DEVNULL)
    assert out.returncode == 2, out.stderr
    assert f"{expected}{port}" in out.stderr, out.stderr
    assert out.stderr.count("\n") == 1, out.stderr
