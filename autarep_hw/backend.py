"""The one interface every backend implements: simulated arm, serial servo bridge, CAN drives.

Shaped after python-can's ``BusABC``: the public methods hold the shared checks (lifecycle,
shapes, finiteness) and call a small abstract core (``_enable``, ``_read``, ``_write`` …) that
each backend provides. Backends are chosen by URL and imported lazily with ``open_backend``.

Lifecycle: opened (disabled) → ``enable()`` → enabled ↔ ``disable()`` → ``close()`` (idempotent).
``write`` while disabled and any call after ``close`` raise ``BackendStateError``.
"""

from __future__ import annotations

import importlib
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from types import TracebackType
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from autarep_hw import joint_loops
from autarep_hw.errors import BackendError, BackendStateError, ConfigError, LimitError

if TYPE_CHECKING:
    from autarep_hw.calibration_file import Calibration
    from autarep_hw.model import RobotModel


# How long a hardware backend waits for the device's reply in a period [s], unless told: a
# device on its own clock must answer well within a period or two; a lock-step device (an
# emulator advancing one period per command) stands still while the host waits, so a late reply
# costs nothing there, and three in a row are only a stall of this machine (the emulator is
# another process or thread): tens of milliseconds on a shared one, seen in CI. The lock-step
# figure is the serial bridge's (a late reply is known by its sequence number); lock-step CAN
# drives, whose TPDOs carry no SYNC count, get longer: can_backend.LOCKSTEP_TPDO_TIMEOUT_S
REPLY_TIMEOUT_S = 0.01
LOCKSTEP_REPLY_TIMEOUT_S = 0.1


@dataclass(frozen=True)
class Status:
    """Device status that comes with every reading."""

    enabled: bool
    faults: tuple[str, ...] = ()     # names of active (latched) faults, e.g. ("watchdog",)
    message: str = ""

    @property
    def ok(self) -> bool:
        return not self.faults


class JointState(NamedTuple):
    """One measurement: t [s] when it was sampled, on the device's clock (monotonic, never
    wrapping; a backend without a device clock uses the host's at read), q [rad] and qd [rad/s],
    float64 of shape (n,). ``tau_applied`` [N·m], shape (n,): the torque that acted on the arm
    between the previous sample and this one, where the backend knows it better than "the last
    command written" (the servo bridge latches a sample as each command starts, so the torque
    before it is the command before the last); None otherwise.

    The gripper, as its drive reports it with the same sample: ``gripper_opening_m`` [m]
    between the fingers (0 = closed) and ``gripper_force_n`` [N], the closing force the gripper
    motor gives, from its current (while the fingers hold an object still: the grasp force;
    negative while opening); None where the backend has no gripper.

    ``t_uncertainty_s`` [s]: how much later than ``t`` the device may have sampled, where ``t``
    is a host-clock time taken before the frame that made it sample went out (CAN: the time the
    SYNC's send took, during which the host may have been preempted); 0 for a device clock.

    A named tuple (made every period: a third of the cost of a frozen dataclass); treat its
    arrays as read-only. ``state._replace(q=…)`` makes a changed copy."""

    t: float
    q: np.ndarray
    qd: np.ndarray
    status: Status = Status(enabled=False)
    tau_applied: np.ndarray | None = None
    gripper_opening_m: float | None = None
    gripper_force_n: float | None = None
    t_uncertainty_s: float = 0.0


class Backend(ABC):
    """Abstract arm: enable, read, write torques [N·m], set the gripper, close."""

    def __init__(self, url: str, joint_names: list[str], torque_limit: np.ndarray,
                 rate_hz: float) -> None:
        self.url = url
        self.joint_names = list(joint_names)
        self.torque_limit = np.asarray(torque_limit, dtype=float)
        self.rate_hz = float(rate_hz)
        self._enabled = False
        self._closed = False
        # raw encoder angle → joint angle; identity until a calibration is applied
        self.calibration: Calibration | None = None
        # True when the device advances one period per write (the simulated arm, a lockstep
        # emulator); False for hardware on its own clock, which the loop must pace in real time
        self.lockstep = True
        # the arm's own identity, where the device reports one (a servo bridge's unique ID, the
        # CAN drives' serial numbers): what a latched stop belongs to (autarep_hw.latch). None:
        # the device says none, and a latch falls back to the URL
        self.arm_id: str | None = None

    # -- public API: shared checks, then the backend's core --------------------------------
    @property
    def enabled(self) -> bool:
        return self._enabled

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def replies_missing(self) -> bool:
        """True while the device's latest reply is missing: the backend waited out its reply
        timeout, so a period that starts late now is the link's lateness, not the host's. The
        loop does not count such periods toward [safety]'s overrun stop; the backend's own
        bound ends a silent link as link_lost (docs/protocol.md §6, host supervision)."""
        return False

    def enable(self) -> None:
        self._check_open("enable")
        self._enable()
        self._enabled = True

    def disable(self) -> None:
        """Outputs off. Safe to call in any open state, also when already disabled."""
        self._check_open("disable")
        self._disable()
        self._enabled = False

    def read(self) -> JointState:
        """The measurement of this period, in joint angles when a calibration is applied."""
        self._check_open("read")
        state = self._read()
        if self.calibration is None:
            return state
        cal = self.calibration
        return state._replace(q=cal.joint_angle(state.q), qd=cal.joint_velocity(state.qd))

    def write(self, tau: np.ndarray) -> None:
        """Command joint torques tau [N·m], shape (n,), for the next control period."""
        self._check_open("write")
        if not self._enabled:
            raise BackendStateError(f"{self.url}: write while disabled; call enable() first")
        tau = np.asarray(tau, dtype=float)
        if tau.shape != (len(self.joint_names),):
            raise LimitError(f"{self.url}: torque has shape {tau.shape}, "
                             f"expected ({len(self.joint_names)},)")
        if not joint_loops.all_finite(tau):
            raise LimitError(f"{self.url}: non-finite torque command {tau}")
        self._write(tau)

    def set_gripper(self, opening: float, force_n: float | None = None) -> None:
        """Gripper opening set-point, 0 = closed … 1 = fully open, and the grasp force [N] its
        drive may squeeze with (None: keep the present one; the drive clips it to its stall
        force). The gripper's drive runs its own position loop: the fingers stop where they
        meet an object and press on it with that force."""
        self._check_open("set_gripper")
        if not 0.0 <= opening <= 1.0:
            raise LimitError(f"{self.url}: gripper opening {opening} outside [0, 1]")
        if force_n is not None and not (math.isfinite(force_n) and force_n > 0):
            raise LimitError(f"{self.url}: gripper force {force_n} N must be > 0")
        self._set_gripper(float(opening), None if force_n is None else float(force_n))

    def close(self) -> None:
        """Disable outputs and release the transport. Idempotent; never raises a BackendError
        (a device that cannot be told to disable any more is left to its own watchdog)."""
        if self._closed:
            return
        try:
            if self._enabled:
                self._disable()
        except BackendError:
            pass
        finally:
            self._enabled = False
            self._closed = True
            self._close()

    def true_disturbance(self) -> np.ndarray | None:
        """Lumped disturbance [N·m] the plant really applied this period; None on hardware."""
        return None

    def objects(self) -> list[dict[str, Any]] | None:
        """The simulated arm's objects on the table (``[[plant.object]]``: where each lay and
        lies, when it was held; ``sim_backend.scene.Scene.report``); None where the backend
        cannot know (hardware, and a plant behind an emulator's link)."""
        return None

    def set_disturbance_injection(self, on: bool) -> bool:
        """Switch the injected disturbance torques on or off; False: this backend injects none
        (hardware: the disturbances are real)."""
        return False

    def counters(self) -> dict[str, int]:
        """Link statistics for the summary (frames, CRC errors, timeouts …)."""
        return {}

    def __enter__(self) -> Backend:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def _check_open(self, what: str) -> None:
        if self._closed:
            raise BackendStateError(f"{self.url}: {what} after close()")

    # -- the small core each backend implements ---------------------------------------------
    @abstractmethod
    def _enable(self) -> None: ...

    @abstractmethod
    def _disable(self) -> None: ...

    @abstractmethod
    def _read(self) -> JointState: ...

    @abstractmethod
    def _write(self, tau: np.ndarray) -> None: ...

    @abstractmethod
    def _set_gripper(self, opening: float, force_n: float | None) -> None: ...

    @abstractmethod
    def _close(self) -> None: ...


# scheme → (module, class); imported only when asked for
BACKENDS: dict[str, tuple[str, str]] = {
    "sim": ("autarep_hw.sim_backend.backend", "SimBackend"),
    "serial": ("autarep_hw.drivers.serial_bridge", "SerialBridgeBackend"),
    "can": ("autarep_hw.drivers.can_backend", "CanDrivesBackend"),
}


# the simulated arm's own tables of an experiment file ([plant], [[disturbance]]): validated by
# the simulated arm, found like a backend, so the core imports nothing from sim_backend
SIM_TABLES = ("autarep_hw.sim_backend.plant", "plant_tables")


def check_sim_tables(robot: RobotModel, plant: Any, disturbance: Any, where: str) -> None:
    """Validate ``[plant]`` and ``[[disturbance]]`` as the simulated arm will read them
    (ConfigError naming ``where``, the table and the key)."""
    module_name, function_name = SIM_TABLES
    getattr(importlib.import_module(module_name), function_name)(robot, plant, disturbance,
                                                                  where)


def open_backend(url: str, *, calibration: Calibration | None = None,
                 **options: Any) -> Backend:
    """Open a backend by URL: ``sim``, ``serial:<pyserial URL or device>`` or
    ``can:<python-can interface>:<channel>``; ``calibration``
    (``autarep_hw.calibration_file.load_calibration``) maps raw encoder angles to joint
    angles."""
    scheme, _, address = url.partition(":")
    if scheme not in BACKENDS:
        raise ConfigError(f"backend URL '{url}': unknown scheme '{scheme}' "
                          f"(available: {', '.join(sorted(BACKENDS))})")
    module_name, class_name = BACKENDS[scheme]
    cls = getattr(importlib.import_module(module_name), class_name)
    backend: Backend = cls(address, **options)
    backend.calibration = calibration
    return backend
