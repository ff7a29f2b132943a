"""Objects on the table that the simulated arm picks up and carries (``[[plant.object]]``).

Each object lies with its grasp point at ``position_m`` [m] in the base frame. When the
gripper's fingers close while the tool point is within REACH_M of a free object's grasp point,
they close on it (the gripper's contact model gets its width); once they squeeze it with more
than HOLD_FORCE_N it is **held**: its mass and inertia are added to the body of the plant's last
joint, at the tool point, in the plant's own Pinocchio model — the controller's model does not
know it, so to the laws it is a disturbance, as a picked load is on a real arm. When the fingers
open past its width it is **released** where the tool point is then (its new place on the
table).

An object's inertia is its own about its centre of mass, ``com_m`` [m] from the grasp point in
the tool frame (default 0: the grasp point is its centre); default, a solid cube of side
``width_m``: m·w²/6 about each axis.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from autarep_hw import schema
from autarep_hw.errors import ConfigError

REACH_M = 0.01                # the tool point this close to a grasp point closes on it [m]
HOLD_FORCE_N = 1.0            # squeezed this hard, the object is held (carried) [N]
OBJECT_KEYS = ("position_m", "width_m", "mass_kg", "com_m", "inertia_kgm2")


@dataclass(frozen=True)
class SceneObject:
    """An object: grasp point [m] (3,), width [m] between the fingers, mass [kg], centre of
    mass [m] (3,) from the grasp point in the tool frame, inertia [kg·m²] (3, 3) about it."""

    position_m: np.ndarray
    width_m: float
    mass_kg: float
    com_m: np.ndarray
    inertia_kgm2: np.ndarray


def _vector(table: Mapping[str, Any], key: str, where: str, default: Any = None) -> np.ndarray:
    value = table.get(key, default)
    if not isinstance(value, list) or len(value) != 3:
        raise ConfigError(f"{where}: key '{key}' needs 3 values [m], got {value!r}")
    return np.array([schema.number(v, key, where) for v in value])


def parse_objects(value: Any, max_width_m: float, where: str) -> tuple[SceneObject, ...]:
    """``[[plant.object]]`` (absent: none), validated; errors name ``where``, the object and
    the key."""
    if value is None:
        return ()
    if not isinstance(value, list):
        raise ConfigError(f"{where}: [[plant.object]] must be an array of tables")
    out = []
    for index, entry in enumerate(value, start=1):
        here = f"{where} object {index}"
        table = schema.as_table(entry, here)
        schema.check_keys(table, OBJECT_KEYS, here)
        for key in ("position_m", "width_m", "mass_kg"):
            if key not in table:
                raise ConfigError(f"{here}: missing key '{key}'")
        width = schema.number(table["width_m"], "width_m", here, positive=True)
        if width >= max_width_m:
            raise ConfigError(f"{here}: key 'width_m': {width} m does not fit between the "
                              f"fingers (at most {max_width_m} m open)")
        mass = schema.number(table["mass_kg"], "mass_kg", here, positive=True)
        if "inertia_kgm2" in table:
            diagonal = _vector(table, "inertia_kgm2", here)
            if np.any(diagonal <= 0):
                raise ConfigError(f"{here}: key 'inertia_kgm2' needs 3 positive values "
                                  "(about the x, y, z axes of the tool frame)")
        else:
            diagonal = np.full(3, mass * width**2 / 6.0)
        out.append(SceneObject(_vector(table, "position_m", here), width, mass,
                               _vector(table, "com_m", here, [0.0, 0.0, 0.0]),
                               np.diag(diagonal)))
    return tuple(out)


class Scene:
    """The objects and which one the fingers hold, against the plant's own ``model``
    (``tool_frame``: the tool point's frame; the object's inertia goes to its joint's body)."""

    def __init__(self, objects: tuple[SceneObject, ...], model: pin.Model, data: pin.Data,
                 tool_frame: int) -> None:
        self.objects = list(objects)
        self.positions = [o.position_m.copy() for o in objects]     # where each lies now [m]
        self.model, self.data, self.tool_frame = model, data, tool_frame
        frame = model.frames[tool_frame]
        self.joint, self.tool_in_joint = frame.parentJoint, frame.placement
        self.body = model.inertias[self.joint].copy()          # the body without a payload
        self.held: int | None = None
        self.under: int | None = None     # the free object between the fingers, if any
        # per object, when the fingers held it: [grasped, released] [s] (released None: still)
        self.held_s: list[list[list[float | None]]] = [[] for _ in objects]

    def tool_point(self, q: np.ndarray) -> np.ndarray:
        pin.forwardKinematics(self.model, self.data, q)
        return pin.updateFramePlacement(self.model, self.data, self.tool_frame).translation

    def width_between_fingers(self, q: np.ndarray) -> float:
        """Before a step at q [rad]: the width [m] of the object the fingers would close on
        (the held one, else a free one within REACH_M of the tool point; 0: none)."""
        if self.held is not None:
            return self.objects[self.held].width_m
        tool = self.tool_point(q)
        self.under = None
        for i, position in enumerate(self.positions):
            if np.linalg.norm(position - tool) <= REACH_M:
                self.under = i
                return self.objects[i].width_m
        return 0.0

    def after_step(self, q: np.ndarray, contact_force_n: float, opening_m: float,
                   t: float) -> None:
        """After a step that ended at t [s]: hold the object the fingers squeeze, release the
        one they let go of (at the tool point, q [rad])."""
        if self.held is None:
            if self.under is not None and contact_force_n > HOLD_FORCE_N:
                self.held = self.under
                self.held_s[self.held].append([t, None])
                o = self.objects[self.held]
                payload = pin.Inertia(o.mass_kg, o.com_m, o.inertia_kgm2)
                self.model.inertias[self.joint] = self.body + self.tool_in_joint.act(payload)
        elif opening_m > self.objects[self.held].width_m:
            self.positions[self.held] = self.tool_point(q).copy()
            self.model.inertias[self.joint] = self.body.copy()
            self.held_s[self.held][-1][1] = t
            self.held = None

    def report(self) -> list[dict[str, Any]]:
        """Each object as summary.json's ``objects`` has it: where it lay at the start and
        lies now [m], its width [m] and mass [kg], and when the fingers held it
        (``held_s``: [grasped, released] [s] pairs, released None while still held)."""
        return [{"start_m": o.position_m.tolist(),
                 "position_m": [round(float(v), 6) for v in position],
                 "width_m": o.width_m, "mass_kg": o.mass_kg,
                 "held_s": [[None if t is None else round(t, 6) for t in pair]
                            for pair in held]}
                for o, position, held in zip(self.objects, self.positions, self.held_s,
                                             strict=True)]
