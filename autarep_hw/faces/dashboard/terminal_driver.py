"""Textual's Linux driver, but a SIGCONT that follows a SIGSTOP from outside (a frozen terminal,
a suspended laptop, ``kill -STOP``) changes nothing.

Textual (8.2) restarts application mode at every SIGCONT: a new writer thread and a new input
thread, the old ones left running. After a SIGSTOP that did not come through its own SIGTSTP
handler (which stops application mode first) the old threads were never stopped: the app then
burned most of a core, ``q`` blanked the screen and the process waited for them forever at exit
(seen with py-spy: ``threading._shutdown`` behind two ``textual-output`` and a
``textual-input`` thread). Here application mode restarts only after Textual's own suspend.
"""

from __future__ import annotations

from typing import Any

from textual.drivers.linux_driver import LinuxDriver


class TerminalDriver(LinuxDriver):
    def _sigcont_application(self, *_: Any) -> None:
        # set by Textual's SIGTSTP handler's suspend (a Textual without it: its own behaviour)
        if getattr(self, "_must_signal_resume", True):
            super()._sigcont_application()
        # else the terminal kept the screen as it was, and the app's next update redraws it
