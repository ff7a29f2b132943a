"""The dashboard in a browser: ``autarep dashboard --web`` serves the same Textual app through
textual-serve (Textual's own server: each browser session runs the app as a child process
whose terminal is the page).

One session at a time against one arm: while a browser holds the session — or the previous
session's app process still lives, whatever became of its WebSocket — another gets an "in use"
page (HTTP 409) and its WebSocket is closed before any app starts, so there is never a second
loop on the same arm. The session ends when its app exits (``q``: after the loop's
safe stop) or when the browser goes away (the app is told to quit, and its loop makes the
same safe stop, ``LoopProcess.close``); only then may the next browser start one.
"""

from __future__ import annotations

import asyncio
import ipaddress
import os
import sys
from pathlib import Path
from typing import Any

from aiohttp import web
from textual_serve.server import Server

IN_USE_PAGE = """<!DOCTYPE html>
<html><head><title>autarep dashboard: in use</title></head>
<body style="font-family: monospace; background: #0c181f; color: #eee; padding: 2em">
<h1>autarep dashboard: in use</h1>
<p>Another browser is driving this arm. One session at a time: reload this page when it has
ended (its user pressed <b>q</b> or closed the page).</p>
</body></html>
"""
IN_USE_CLOSE_CODE = 4409          # the WebSocket's close code for a session refused as in use


def live_children() -> list[int]:
    """This process's children that have not ended (Linux's /proc; a zombie has ended): the
    server's only children are its sessions' app processes."""
    alive = []
    for task in Path(f"/proc/{os.getpid()}/task").iterdir():
        try:
            children = (task / "children").read_text().split()
        except OSError:                       # the thread ended, or a kernel without the file
            continue
        for child in children:
            try:
                state = Path(f"/proc/{child}/stat").read_text().rsplit(")", 1)[1].split()[0]
            except (FileNotFoundError, IndexError):
                continue                      # it ended between the two reads
            if state != "Z":
                alive.append(int(child))
    return alive


def is_loopback(host: str) -> bool:
    """Whether ``host`` (a name or an address) is reachable from this machine only."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class OneSessionServer(Server):
    """textual-serve's server holding at most one app session (see the module's docstring).
    The page's WebSocket address is the one the browser used (its Host header), so a page
    served on 0.0.0.0 works from another machine."""

    def __init__(self, command: str, host: str, port: int) -> None:
        super().__init__(command, host=host, port=port, title="autarep dashboard")
        self._session: asyncio.Task[Any] | None = None     # the open session's handler

    @property
    def in_use(self) -> bool:
        """A session is open, or the last one's app has not ended yet (it ends with its loop's
        safe stop, at most ``LoopProcess.close``'s 5 s after its page went away)."""
        return self._session is not None or bool(live_children())

    async def handle_index(self, request: web.Request) -> Any:
        if self.in_use:
            return web.Response(status=409, text=IN_USE_PAGE, content_type="text/html")
        self.public_url = f"{request.scheme}://{request.host}"
        return await super().handle_index(request)

    async def handle_websocket(self, request: web.Request) -> web.WebSocketResponse:
        if self.in_use:
            refused = web.WebSocketResponse()
            await refused.prepare(request)
            await refused.close(code=IN_USE_CLOSE_CODE, message=b"in use")
            return refused
        self._session = asyncio.current_task()
        try:
            return await super().handle_websocket(request)
        finally:
            self._session = None

    async def on_shutdown(self, app: web.Application) -> None:
        """Ctrl+C (or SIGTERM): the open session ends now — its handler, cancelled, tells the
        app to quit and waits for it, so the loop makes its safe stop before the server exits
        (left to aiohttp, the session ran on for ~20 s after Ctrl+C)."""
        if self._session is not None:
            self._session.cancel()

    async def on_startup(self, app: web.Application) -> None:
        print(f"autarep dashboard: serving on http://{self.host}:{self.port} (one browser "
              "session at a time; Ctrl+C ends it)", flush=True)


def warn_if_open(host: str, port: int, what: str) -> None:
    """A host other than a loopback one is warned about on stderr: ``what`` it opens to
    whoever reaches host:port."""
    if not is_loopback(host):
        print(f"autarep dashboard: warning: --host {host} opens {what} to anyone who can reach "
              f"this machine on port {port}", file=sys.stderr, flush=True)


def serve(command: str, host: str, port: int) -> None:
    """Serve the dashboard ``command`` (a shell command line) on host:port until Ctrl+C."""
    warn_if_open(host, port, "the dashboard, and with it the arm's controls,")
    OneSessionServer(command, host, port).serve()
