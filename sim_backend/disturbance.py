"""Input-channel disturbance torques [N·m] injected by the simulated plant (``[[disturbance]]``).

Each entry has ``type`` and ``amplitude_nm`` (scalar or per joint) and is active for
``start_s ≤ t < stop_s`` (defaults 0 and forever); several entries are summed.

- ``step``:  amplitude
- ``sine``:  amplitude · sin(2π f (t − start_s)), ``frequency_hz``
- ``chirp``: amplitude · sin(phase), frequency sweeping linearly from ``frequency_hz`` to
  ``end_frequency_hz`` over ``sweep_s`` seconds (then holding the end frequency)
- ``noise``: zero-mean Gaussian, ``amplitude_nm`` = standard deviation, new sample each period
  (drawn from the plant's seeded generator)
- ``impact``: a torque pulse on one ``joint`` (a name): ``amplitude_nm`` (scalar) for
  ``duration_s`` from ``start_s``, as a collision with an obstacle would push that joint
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from autarep_hw import schema

KINDS = ("step", "sine", "chirp", "noise", "impact")
_KEYS = {
    "step": {"type", "amplitude_nm", "start_s", "stop_s"},
    "sine": {"type", "amplitude_nm", "frequency_hz", "start_s", "stop_s"},
    "chirp": {"type", "amplitude_nm", "frequency_hz", "end_frequency_hz", "sweep_s", "start_s",
              "stop_s"},
    "noise": {"type", "amplitude_nm", "start_s", "stop_s"},
    "impact": {"type", "joint", "amplitude_nm", "start_s", "duration_s"},
}


@dataclass(frozen=True)
class Disturbance:
    """One validated ``[[disturbance]]`` entry; ``amplitude_nm`` has shape (n,)."""

    kind: str
    amplitude_nm: np.ndarray
    start_s: float = 0.0
    stop_s: float = math.inf
    frequency_hz: float = 0.0
    end_frequency_hz: float = 0.0
    sweep_s: float = 1.0

    @classmethod
    def from_dict(cls, entry: Mapping[str, Any], joints: list[str], where: str) -> Disturbance:
        """One entry for an arm with these joint names."""
        entry = schema.as_table(entry, where)
        kind = schema.choice(entry.get("type"), "type", where, KINDS)
        schema.check_keys(entry, _KEYS[kind], where)
        if "amplitude_nm" not in entry:
            raise schema.ConfigError(f"{where}: missing key 'amplitude_nm'")
        start = schema.number(entry.get("start_s", 0.0), "start_s", where, minimum=0.0)
        if kind == "impact":
            return cls.impact(entry, joints, start, where)
        amplitude = schema.per_joint(entry["amplitude_nm"], "amplitude_nm", where, len(joints))
        stop = schema.number(entry.get("stop_s", 1e300), "stop_s", where, minimum=0.0)
        if kind in ("sine", "chirp") and "frequency_hz" not in entry:
            raise schema.ConfigError(f"{where}: missing key 'frequency_hz'")
        freq = schema.number(entry.get("frequency_hz", 0.0), "frequency_hz", where, minimum=0.0)
        end = schema.number(entry.get("end_frequency_hz", freq), "end_frequency_hz", where,
                            minimum=0.0)
        sweep = schema.number(entry.get("sweep_s", 1.0), "sweep_s", where, positive=True)
        if kind == "noise" and np.any(amplitude < 0):
            raise schema.ConfigError(f"{where}: noise 'amplitude_nm' is a standard deviation, ≥ 0")
        return cls(kind, amplitude, start, stop, freq, end, sweep)

    @classmethod
    def impact(cls, entry: Mapping[str, Any], joints: list[str], start: float,
               where: str) -> Disturbance:
        joint = schema.choice(entry.get("joint"), "joint", where, joints)
        if "duration_s" not in entry:
            raise schema.ConfigError(f"{where}: missing key 'duration_s'")
        duration = schema.number(entry["duration_s"], "duration_s", where, positive=True)
        amplitude = np.zeros(len(joints))
        amplitude[joints.index(joint)] = schema.number(entry["amplitude_nm"], "amplitude_nm",
                                                       where)
        return cls("impact", amplitude, start, start + duration)

    def value(self, t: float, rng: np.random.Generator) -> np.ndarray:
        """Torque [N·m], shape (n,), at time t [s]."""
        if not self.start_s <= t < self.stop_s:
            return np.zeros_like(self.amplitude_nm)
        tau = t - self.start_s
        if self.kind in ("step", "impact"):
            return self.amplitude_nm.copy()
        if self.kind == "sine":
            return self.amplitude_nm * math.sin(2 * math.pi * self.frequency_hz * tau)
        if self.kind == "chirp":
            k = (self.end_frequency_hz - self.frequency_hz) / self.sweep_s
            ts = min(tau, self.sweep_s)
            phase = 2 * math.pi * (self.frequency_hz * ts + 0.5 * k * ts**2
                                   + self.end_frequency_hz * (tau - ts))
            return self.amplitude_nm * math.sin(phase)
        return self.amplitude_nm * rng.standard_normal(self.amplitude_nm.shape)


def total(disturbances: list[Disturbance], t: float, rng: np.random.Generator,
          n: int) -> np.ndarray:
    """Sum of all entries at time t [s], shape (n,) (a new array). The entries not active at
    t are left out rather than added as zeros: once a period in the plant's step, at n = 5 each
    NumPy call costs about as much as the sum's arithmetic."""
    out: np.ndarray | None = None
    for d in disturbances:
        if d.start_s <= t < d.stop_s:
            if out is None:
                out = d.value(t, rng)            # a new array
            else:
                out += d.value(t, rng)
    return np.zeros(n) if out is None else out
