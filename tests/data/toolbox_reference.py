"""Regenerate tests/data/puma560.toml and tests/data/toolbox_reference.json from Corke's Robotics
Toolbox, the DH conventions' own reference implementation:

    pip install -e '.[bench]'            # roboticstoolbox-python
    python tests/data/toolbox_reference.py

puma560.toml is ``roboticstoolbox.models.DH.Puma560()`` written link by link into the DH schema
(massless link 1, semi-definite inertias and all). toolbox_reference.json holds, for that file and
the two textbook arms beside it, the toolbox's M(q), C(q, q̇) q̇, g(q) and inverse dynamics
rne(q, q̇, q̈) at a few seeded random states with large velocities. tests/test_model.py compares
Pinocchio's answers against them in every run, so CI checks the DH conventions against an
independent implementation without installing the toolbox.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).parent
ROBOTS = ("puma560.toml", "textbook_standard.toml", "textbook_modified.toml")
STATES_PER_ROBOT = 4
PUMA_TORQUE_LIMIT_NM = 100.0


def _link_line(key: str, value: Any) -> str:
    if isinstance(value, str):
        return f"{key} = {json.dumps(value)}"
    if isinstance(value, list):
        return f"{key} = [{', '.join(repr(float(v)) for v in value)}]"
    return f"{key} = {float(value)!r}"


def write_puma560(path: Path) -> None:
    """The toolbox's Puma 560 as a DH TOML file: armature = Jm·G² (motor inertia seen at the
    joint), friction left out (the toolbox's is asymmetric and motor-side), torque limits a
    placeholder (the toolbox has none)."""
    import roboticstoolbox as rtb

    puma = rtb.models.DH.Puma560()
    lines = ["# Corke's Puma 560 (roboticstoolbox.models.DH.Puma560), written by",
             "# tests/data/toolbox_reference.py: do not edit by hand.",
             'convention = "standard"', 'name = "puma560"',
             _link_line("gravity", list(puma.gravity)),
             'assumption = "friction omitted; torque_limit is a placeholder (not in the '
             'toolbox model)"']
    for i, link in enumerate(puma.links):
        inertia = np.asarray(link.I)
        lines += ["", "[[link]]", f'name = "j{i + 1}"',
                  _link_line("a", link.a), _link_line("alpha", link.alpha),
                  _link_line("d", link.d), _link_line("theta_offset", link.offset),
                  _link_line("mass", link.m), _link_line("com", list(link.r)),
                  _link_line("inertia", [inertia[0, 0], inertia[1, 1], inertia[2, 2],
                                         inertia[0, 1], inertia[1, 2], inertia[0, 2]]),
                  _link_line("armature", link.Jm * link.G**2),
                  _link_line("lower", link.qlim[0]), _link_line("upper", link.qlim[1]),
                  _link_line("torque_limit", PUMA_TORQUE_LIMIT_NM)]
    path.write_text("\n".join(lines) + "\n")


def toolbox_robot(path: Path) -> Any:
    """A DH TOML file as a frictionless toolbox DHRobot (armature as Jm with G = 1)."""
    import roboticstoolbox as rtb

    doc = tomllib.loads(path.read_text())
    link_class = rtb.RevoluteDH if doc["convention"] == "standard" else rtb.RevoluteMDH
    links = [link_class(d=k["d"], a=k["a"], alpha=k["alpha"], offset=k.get("theta_offset", 0.0),
                        m=k["mass"], r=k["com"], I=k["inertia"], Jm=k.get("armature", 0.0),
                        G=1.0, qlim=[k["lower"], k["upper"]])
             for k in doc["link"]]
    return rtb.DHRobot(links, gravity=doc.get("gravity", [0.0, 0.0, -9.81]))


def reference_states(path: Path, seed: int) -> list[dict[str, list[Any]]]:
    robot = toolbox_robot(path)
    rng = np.random.default_rng(seed)
    lower, upper = robot.qlim
    states = []
    for _ in range(STATES_PER_ROBOT):
        q = rng.uniform(lower, upper)
        qd = rng.normal(0.0, 3.0, robot.n)           # large velocities: C q̇ matters
        qdd = rng.normal(0.0, 5.0, robot.n)
        states.append({"q": q.tolist(), "qd": qd.tolist(), "qdd": qdd.tolist(),
                       "mass_matrix": np.asarray(robot.inertia(q)).tolist(),
                       "coriolis_qd": (np.asarray(robot.coriolis(q, qd)) @ qd).tolist(),
                       "gravity": np.asarray(robot.gravload(q)).tolist(),
                       "inverse_dynamics": np.asarray(robot.rne(q, qd, qdd)).tolist()})
    return states


def check_written_puma560(path: Path) -> None:
    """The file, read back into the toolbox, is the toolbox's own (frictionless) Puma 560."""
    import roboticstoolbox as rtb

    own, written = rtb.models.DH.Puma560().nofriction(True, True), toolbox_robot(path)
    rng = np.random.default_rng(99)
    for _ in range(5):
        q, qd, qdd = rng.uniform(-1, 1, 6), rng.normal(0, 3, 6), rng.normal(0, 3, 6)
        np.testing.assert_allclose(written.rne(q, qd, qdd), own.rne(q, qd, qdd), atol=1e-12)
        np.testing.assert_allclose(written.inertia(q), own.inertia(q), atol=1e-12)


def main() -> None:
    import roboticstoolbox as rtb

    write_puma560(HERE / "puma560.toml")
    check_written_puma560(HERE / "puma560.toml")
    reference = {"generated_by": "tests/data/toolbox_reference.py",
                 "roboticstoolbox": rtb.__version__,
                 "robots": {name: reference_states(HERE / name, seed)
                            for seed, name in enumerate(ROBOTS)}}
    (HERE / "toolbox_reference.json").write_text(json.dumps(reference, indent=1) + "\n")


if __name__ == "__main__":
    main()
