"""The simulated two-finger gripper: one geared DC motor opening and closing both fingers, the
bridge board's position loop on it, and contact with an object held between the fingers.

    m ẅ = −F_m(w_d, w, ẇ) − f(ẇ) + F_c(w, ẇ)

- w [m]: the finger opening (0 closed … ``max_opening_m``), end stops at both ends.
- F_m [N]: the motor's closing force, the board's position loop kp·(w − w_d) + kd·ẇ clamped to
  the grasp-force set-point F_set (≤ the stall force, the current limit) and, in the direction
  of motion, to the DC motor's envelope (falling linearly to 0 at the no-load speed).
- f: Coulomb + viscous friction of the lead screw; F_c: the object, a spring-damper of width
  ``object_width_m`` and stiffness ``object_stiffness_n_m`` that only pushes (0: no object).
- The reported force is F_m, what the board infers from the motor current: while the fingers
  squeeze an object and stand still it is the grasp force (F_c + the friction that holds).

Semi-implicit Euler in sub-steps of at most 0.5 ms (the stiffest mode, the 3 kN/m object on
0.4 kg, is 87 rad/s: ω·Δt ≤ 0.05).

The DME331337G-171 motor's data sheet could not be read: every default below is an assumption
for a 33 mm DC motor with a 1:171 gear on a small lead-screw gripper, noted at its value.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from autarep_hw import schema
from autarep_hw.trajectory import GRIPPER_STALL_FORCE_N

MAX_SUBSTEP_S = 5e-4
CONTACT_DAMPING_RATIO = 0.5
GRIPPER_KEYS = ("gripper_object_width_m", "gripper_object_stiffness_n_m", "gripper_force_n")


@dataclass(frozen=True)
class GripperParams:
    max_opening_m: float = 0.06          # 60 mm between the fingers (assumed)
    stall_force_n: float = GRIPPER_STALL_FORCE_N   # closing force at the current limit
    no_load_speed_m_s: float = 0.04      # opening speed at no load: 1.5 s end to end (assumed)
    moving_mass_kg: float = 0.4          # the rotor's inertia seen at the fingers (assumed)
    coulomb_n: float = 0.3               # lead-screw friction (assumed)
    viscous_n_s_m: float = 3.0
    kp_n_m: float = 3000.0               # the board's position loop (1 mm → 3 N)
    kd_n_s_m: float = 60.0
    object_width_m: float = 0.0          # [plant] gripper_object_width_m; 0: nothing to grasp
    object_stiffness_n_m: float = 3000.0     # [plant] gripper_object_stiffness_n_m
    force_n: float = 20.0                # [plant] gripper_force_n: the grasp force set-point

    @classmethod
    def from_plant(cls, table: Mapping[str, Any], where: str) -> GripperParams:
        """The gripper keys of a [plant] table (validated; the rest are the plant's)."""
        defaults = cls()
        width = schema.number(table.get("gripper_object_width_m", 0.0),
                              "gripper_object_width_m", where, minimum=0.0)
        if width >= defaults.max_opening_m:
            raise schema.ConfigError(f"{where}: key 'gripper_object_width_m': {width} m does not "
                                     f"fit between the fingers (at most "
                                     f"{defaults.max_opening_m} m open)")
        force = schema.number(table.get("gripper_force_n", defaults.force_n),
                              "gripper_force_n", where, positive=True)
        if force > defaults.stall_force_n:
            raise schema.ConfigError(f"{where}: key 'gripper_force_n': {force} N is above the "
                                     f"gripper's stall force of {defaults.stall_force_n} N")
        return cls(object_width_m=width, force_n=force,
                   object_stiffness_n_m=schema.number(
                       table.get("gripper_object_stiffness_n_m", defaults.object_stiffness_n_m),
                       "gripper_object_stiffness_n_m", where, positive=True))


class Gripper:
    """State: opening w [m], its rate [m/s], the motor's closing force [N] of the last step."""

    def __init__(self, params: GripperParams) -> None:
        self.params = params
        self.opening_m = params.max_opening_m    # power-up: open, an object between the fingers
        self.rate_m_s = 0.0
        self.force_n = 0.0                       # the motor's closing force (from its current)
        self.target_m = self.opening_m
        self.force_limit_n = params.force_n
        # the object between the fingers [m] (0: none): the [plant] table's, or the scene's
        # (autarep_hw.sim_backend.scene), set before each step
        self.object_width_m = params.object_width_m
        # the closing force [N] a board's own position loop asks (the C board's, sampled at
        # its tick); None: this model runs the loop (kp, kd, force_limit_n) every sub-step
        self.board_force_n: float | None = None
        self._contact_damping = 2 * CONTACT_DAMPING_RATIO * math.sqrt(
            params.object_stiffness_n_m * params.moving_mass_kg)

    def command(self, opening: float) -> None:
        """Opening set-point as a share of the full opening (0 closed … 1 open)."""
        self.target_m = opening * self.params.max_opening_m

    def set_force(self, force_n: float) -> None:
        """The grasp force set-point [N], clipped to the stall force (the current limit)."""
        self.force_limit_n = min(force_n, self.params.stall_force_n)

    def contact_force(self) -> float:
        """The object's push on the fingers [N] (0 without contact)."""
        p, width = self.params, self.object_width_m
        if width <= 0.0 or self.opening_m >= width:
            return 0.0
        return max(p.object_stiffness_n_m * (width - self.opening_m)
                   - self._contact_damping * self.rate_m_s, 0.0)

    def _motor_force(self) -> float:
        """The closing force [N] the board's loop asks (``board_force_n`` where a board runs
        the loop itself, else this model's loop) and the motor can give."""
        p = self.params
        if self.board_force_n is None:
            wanted = p.kp_n_m * (self.opening_m - self.target_m) + p.kd_n_s_m * self.rate_m_s
            limit = self.force_limit_n
        else:
            wanted, limit = self.board_force_n, p.stall_force_n
        share = max(1.0 - abs(self.rate_m_s) / p.no_load_speed_m_s, 0.0)
        closing_limit = limit * share if self.rate_m_s < 0 else limit    # closing: ẇ < 0
        opening_limit = limit * share if self.rate_m_s > 0 else limit
        return min(max(wanted, -opening_limit), closing_limit)

    def step(self, dt: float, powered: bool = True) -> None:
        """Advance dt [s]; ``powered`` False: the outputs are off (the motor gives nothing and
        the lead screw, not back-drivable, holds the fingers)."""
        if not powered:
            self.rate_m_s, self.force_n = 0.0, 0.0
            return
        if (self.rate_m_s == 0.0 and self.opening_m == self.target_m
                and self.board_force_n is None and self.contact_force() == 0.0):
            self.force_n = 0.0          # at rest at the set-point, touching nothing: no force
            return                      # moves it (the loop below would find it stuck)
        p = self.params
        steps = max(1, math.ceil(dt / MAX_SUBSTEP_S - 1e-9))
        h = dt / steps
        for _ in range(steps):
            self.force_n = self._motor_force()
            v = self.rate_m_s
            drive = -self.force_n + self.contact_force() - p.viscous_n_s_m * v
            # Coulomb friction: it stops the fingers rather than push them back; stuck, they
            # stay so for the rest of the step (nothing that drives them changes within it)
            if abs(v) < 1e-4 and abs(drive) <= p.coulomb_n:
                self.rate_m_s = 0.0
                break
            sign = math.copysign(1.0, v) if abs(v) >= 1e-4 else math.copysign(1.0, drive)
            self.rate_m_s = v + h * (drive - p.coulomb_n * sign) / p.moving_mass_kg
            self.opening_m += h * self.rate_m_s
            if not 0.0 <= self.opening_m <= p.max_opening_m:      # the end stops
                self.opening_m = min(max(self.opening_m, 0.0), p.max_opening_m)
                self.rate_m_s = 0.0
