"""One exception tree for the whole application (after python-can's ``exceptions.py``).

``ConfigError`` and its children mean *bad input*: the CLI prints their one-line message and
exits with code 2. ``BackendError`` and its children mean something went wrong with the arm or
the link to it; the control loop turns them into a safe stop with a named reason (exit 3).
"""

from __future__ import annotations


class AutarepError(Exception):
    """Base of every error this package raises on purpose."""


class ConfigError(AutarepError, ValueError):
    """Bad input: a config/robot file, a key, a value, a URL or a port. Message names it."""


class RobotFileError(ConfigError):
    """A robot description (URDF or DH TOML) is missing, malformed or physically invalid."""


class RobotFileWarning(UserWarning):
    """A robot description that loads but is unphysical (the CLI prints it as one line)."""


class BackendError(AutarepError):
    """The backend (simulated arm or hardware) failed or refused an operation."""


class BackendStateError(BackendError):
    """An operation the lifecycle does not allow (read after close, write while disabled)."""


class LinkLostError(BackendError):
    """The host lost the device: consecutive replies missing or the port went away."""


class BackendTimeoutError(BackendError):
    """One reply did not arrive in time (a single miss; repeated misses become LinkLostError)."""


class DeviceFaultError(BackendError):
    """The device reports a latched fault (watchdog, over-current, driver fault …)."""


class LimitError(BackendError):
    """A command or measurement is outside a hard limit of the arm (shape, range, torque)."""
