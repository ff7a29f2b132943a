"""Experiment files (TOML, DESIGN.md) → a validated ``ExperimentConfig``.

Tables: ``[robot] [controller] [observer] [trajectory] [[disturbance]] [plant] [loop]
[safety]``. Gains sit directly in ``[controller]`` / ``[observer]`` (for the ``type`` named
there) or in a sub-table per type, e.g. ``[controller.pbc]``, so that a command-line
``--controller pbc`` finds its own gains. Unknown keys, wrong types, NaN and negative gains are
errors that name the file and the key.

Command-line overrides (``--controller``, ``--observer``, ``--duration``, ``--realtime``, the
rate) are written into the document before it is validated, so every check — the ones across
keys too — runs on the configuration that will run, and a message names where each value came
from: the file's table and key, or the option (``origins``).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from autarep_hw import schema
from autarep_hw.backend import check_sim_tables
from autarep_hw.controllers import KINDS as CONTROLLER_KINDS
from autarep_hw.controllers import Controller, controller_class
from autarep_hw.errors import ConfigError
from autarep_hw.model import RobotModel, load_robot
from autarep_hw.observers import KINDS as OBSERVER_KINDS
from autarep_hw.observers import Observer, observer_class
from autarep_hw.safety import Safety
from autarep_hw.scheduling import DEFAULT_PRIORITY, MAX_PRIORITY
from autarep_hw.trajectory import TrajectorySpec

if TYPE_CHECKING:
    from autarep_hw.calibration_file import Calibration

# the experiment files shipped in the package (examples/ in the repository)
EXAMPLES = Path(__file__).parent / "examples"
TABLES = ("robot", "controller", "observer", "trajectory", "disturbance", "plant", "loop",
          "safety")
LOOP_KEYS = ("rate_hz", "duration_s", "realtime", "priority")
# the lowest [loop] rate_hz: the defaults follow the period down to here (docs/rates.md); below
# it they track more than 10× worse than at 1 kHz (75 Hz: 26× on the default experiment)
MIN_RATE_HZ = 100.0
DEFAULT_TYPES = {"controller": "smc", "observer": "momentum"}
# [controller] keys beside the type and the gains
CONTROLLER_OPTIONS = ("model", "friction_feedforward")


@dataclass(frozen=True)
class ExperimentConfig:
    """Everything a run needs; ``doc`` is the raw (validated) document, ``source`` its file."""

    doc: dict[str, Any]
    source: str
    robot: RobotModel = field(repr=False)
    controller_type: str
    observer_type: str
    rate_hz: float
    duration_s: float
    realtime: bool
    # [loop] priority: the SCHED_FIFO priority a real-time run asks for (0: the normal class;
    # autarep_hw.scheduling)
    priority: int
    trajectory: TrajectorySpec = field(repr=False)
    safety: Safety = field(repr=False)
    # the model the controller and observer use: [controller] model, default [robot] model (the
    # simulated arm is always built from [robot] and [plant])
    control_robot: RobotModel = field(repr=False)
    friction_feedforward: bool          # [controller] friction_feedforward
    # "table.key" → the command-line option that set it (absent: the file, or the default)
    origins: dict[str, str] = field(default_factory=dict, repr=False)

    def where(self, table: str) -> str:
        return f"{self.source}: [{table}]"

    def _gains(self, table: str, kind: str) -> dict[str, Any]:
        section = dict(self.doc.get(table, {}))
        file_kind = section.pop("type", None)
        for key in CONTROLLER_OPTIONS if table == "controller" else ():
            section.pop(key, None)
        own = section.pop(kind, {})
        for other in (CONTROLLER_KINDS if table == "controller" else OBSERVER_KINDS):
            section.pop(other, None)
        direct = section if file_kind in (None, kind) else {}
        return {**direct, **schema.as_table(own, f"{self.where(table)}.{kind}")}

    def make_controller(self) -> Controller:
        cls = controller_class(self.controller_type)
        return cls(self.control_robot, 1.0 / self.rate_hz,
                   self._gains("controller", self.controller_type),
                   self.where("controller"))

    def make_observer(self) -> Observer:
        cls = observer_class(self.observer_type)
        return cls(self.control_robot, 1.0 / self.rate_hz,
                   self._gains("observer", self.observer_type),
                   self.where("observer"))

    def rate_defaults(self) -> str | None:
        """The defaults this configuration's rate changed and the file leaves to it, as one line
        ("at 200 Hz the defaults follow the period …"); None where there are none (at 1 kHz)."""
        dt = 1.0 / self.rate_hz
        law, observer = controller_class(self.controller_type), observer_class(self.observer_type)
        changed = []
        for table, kind, shipped, at_rate in (
                ("controller", self.controller_type, law.GAINS, law.defaults(dt)),
                ("observer", self.observer_type, observer.PARAMS, observer.defaults(dt))):
            given = self._gains(table, kind)
            keys = [f"{key} {value:.4g} (shipped {shipped[key]:g})"
                    for key, value in at_rate.items() if value != shipped[key] and key not in given]
            if keys:
                changed.append(f"[{table}] {kind} " + ", ".join(keys))
        if not changed:
            return None
        return (f"at {self.rate_hz:g} Hz the defaults follow the period (docs/rates.md): "
                + "; ".join(changed))

    def sim_options(self) -> dict[str, Any]:
        """Options for ``open_backend("sim", …)`` from [plant] and [[disturbance]]."""
        return {"rate_hz": self.rate_hz, "plant": self.doc.get("plant", {}),
                "disturbance": self.doc.get("disturbance", []), "robot": self.robot}

    def override(self, **options: Any) -> ExperimentConfig:
        """Command-line options (``OPTIONS``; None: not given) win over the file; the result is
        validated again as a whole (``apply_overrides``)."""
        doc = copy.deepcopy(self.doc)
        origins = {**self.origins, **apply_overrides(doc, options)}
        types = {"controller": options.get("controller") or self.controller_type,
                 "observer": options.get("observer") or self.observer_type}
        return from_dict(doc, self.source, self.robot, origins, types)

    def with_calibration(self, calibration: Calibration | None, path: Path | str
                         ) -> ExperimentConfig:
        """The configuration a run with this calibration file has: its collision bounds, where
        it has them, in ``[safety] collision_residual_nm`` and
        ``collision_residual_transient_nm`` (they win over the experiment file's)."""
        bound = None if calibration is None else calibration.collision_residual_nm
        if bound is None:
            return self
        assert calibration is not None
        transient = calibration.collision_residual_transient_nm
        for key, values in (("collision_residual_nm", bound),
                            ("collision_residual_transient_nm", transient)):
            if values is not None and not np.all(np.isfinite(values)):
                missing = [n for n, v in zip(self.robot.joint_names, values, strict=True)
                           if not np.isfinite(v)]
                raise ConfigError(f"{path}: key '{key}' is missing for {', '.join(missing)}; "
                                  "run autarep calibrate --steps collision again (it measures "
                                  "every joint)")
        return self.with_collision_residual(
            bound.tolist(), f"calibration {path}",
            None if transient is None else transient.tolist())

    def with_collision_residual(self, bound_nm: Any, origin: str,
                                transient_nm: Any = None) -> ExperimentConfig:
        """``[safety] collision_residual_nm`` set to ``bound_nm`` [N·m] (per joint) and
        ``collision_residual_transient_nm`` to ``transient_nm`` (None: the file's removed) from
        ``origin`` (a calibration file: it wins over the experiment file), validated again."""
        safety = {**self.doc.get("safety", {}), "collision_residual_nm": bound_nm}
        safety.pop("collision_residual_transient_nm", None)
        origins = {"safety.collision_residual_nm": origin}
        if transient_nm is not None:
            safety["collision_residual_transient_nm"] = transient_nm
            origins["safety.collision_residual_transient_nm"] = origin
        return self.with_tables(origins, safety=safety)

    def with_tables(self, origins: dict[str, str] | None = None,
                    **tables: Any) -> ExperimentConfig:
        """This configuration with whole tables replaced (``disturbance=[]``, ``safety={…}``),
        validated again; the controller and observer types and the origins stay, ``origins``
        adds where the new values came from."""
        doc = {**copy.deepcopy(self.doc), **tables}
        return from_dict(doc, self.source, self.robot, {**self.origins, **(origins or {})},
                         {"controller": self.controller_type, "observer": self.observer_type})

    def origin(self, table: str, key: str) -> str:
        """Where ``[table] key``'s value came from, for messages."""
        option = self.origins.get(f"{table}.{key}")
        return option if option is not None else f"{self.source}: [{table}] {key}"


# the command-line overrides: option name → (table, key, the flag that sets it)
OPTIONS = {"controller": ("controller", "type", "--controller"),
           "observer": ("observer", "type", "--observer"),
           "duration_s": ("loop", "duration_s", "--duration"),
           "realtime": ("loop", "realtime", "--realtime"),
           "rate_hz": ("loop", "rate_hz", "--rate")}


def apply_overrides(doc: dict[str, Any], options: dict[str, Any]) -> dict[str, str]:
    """Write the given loop ``options`` (None: not given) into ``doc`` and check the types;
    returns the origins of all ("table.key" → "--flag value"). The controller's and observer's
    types stay out of the document (its gains sit under the file's own type) and go to
    ``from_dict`` as ``types``."""
    origins = {}
    for name, value in options.items():
        if name not in OPTIONS:
            raise TypeError(f"unknown override {name!r}")
        if value is None:
            continue
        table, key, flag = OPTIONS[name]
        if name == "controller":
            schema.choice(value, "controller", flag, CONTROLLER_KINDS)
        elif name == "observer":
            schema.choice(value, "observer", flag, OBSERVER_KINDS)
        if table == "loop":
            doc[table] = {**doc.get(table, {}), key: value}
        origins[f"{table}.{key}"] = flag if isinstance(value, bool) else f"{flag} {value}"
    return origins


def from_dict(doc: dict[str, Any], source: str = "<config>",
              robot: RobotModel | None = None, origins: dict[str, str] | None = None,
              types: dict[str, str | None] | None = None) -> ExperimentConfig:
    """Validate a parsed experiment document (the same checks as ``load_config``);
    ``origins``: which values the command line set (``apply_overrides``); ``types``: the
    controller's and observer's types where the command line chose them."""
    schema.check_keys(doc, TABLES, source)
    for name in TABLES:
        if name in doc and name != "disturbance":
            schema.as_table(doc[name], f"{source}: [{name}]")
    robot_table = doc.get("robot", {})
    schema.check_keys(robot_table, ("model",), f"{source}: [robot]")
    if robot is None:
        robot = load_robot(robot_table.get("model", "autarep"))
    loop = doc.get("loop", {})
    schema.check_keys(loop, LOOP_KEYS, f"{source}: [loop]")
    rate = schema.number(loop.get("rate_hz", 1000.0), "rate_hz", f"{source}: [loop]",
                         positive=True)
    if rate < MIN_RATE_HZ:
        where = (origins or {}).get("loop.rate_hz", f"{source}: [loop] rate_hz")
        raise ConfigError(f"{where}: {rate:g} Hz is below {MIN_RATE_HZ:g} Hz, the lowest rate "
                          "the laws' and observers' defaults serve (below it they track more "
                          f"than 10× worse than at 1 kHz; docs/rates.md); use {MIN_RATE_HZ:g} Hz "
                          "or more")
    duration = schema.number(loop.get("duration_s", 6.0), "duration_s", f"{source}: [loop]",
                             positive=True)
    realtime = schema.boolean(loop.get("realtime", False), "realtime", f"{source}: [loop]")
    priority = schema.integer(loop.get("priority", DEFAULT_PRIORITY), "priority",
                              f"{source}: [loop]", minimum=0, maximum=MAX_PRIORITY)
    kinds = {table: schema.choice(doc.get(table, {}).get("type", DEFAULT_TYPES[table]), "type",
                                  f"{source}: [{table}]", options)
             for table, options in (("controller", CONTROLLER_KINDS),
                                    ("observer", OBSERVER_KINDS))}
    kinds.update({table: kind for table, kind in (types or {}).items() if kind})
    check_sim_tables(robot, doc.get("plant", {}), doc.get("disturbance", []), source)
    controller_table = doc.get("controller", {})
    where = f"{source}: [controller]"
    control_robot = robot
    if "model" in controller_table:
        name = controller_table["model"]
        if not isinstance(name, str):
            raise ConfigError(f"{where}: key 'model' must be a robot name or file, "
                              f"got {name!r}")
        control_robot = load_robot(name)
        if control_robot.joint_names != robot.joint_names:
            raise ConfigError(f"{where}: key 'model': {name} has joints "
                              f"{control_robot.joint_names}, the arm ([robot]) has "
                              f"{robot.joint_names}")
    feedforward = schema.boolean(controller_table.get("friction_feedforward", False),
                                 "friction_feedforward", where)
    cfg = ExperimentConfig(
        control_robot=control_robot, friction_feedforward=feedforward,
        doc=doc, source=source, robot=robot,
        controller_type=kinds["controller"], observer_type=kinds["observer"],
        rate_hz=rate, duration_s=duration, realtime=realtime, priority=priority,
        trajectory=TrajectorySpec.from_dict(doc.get("trajectory", {}), robot,
                                            f"{source}: [trajectory]"),
        safety=Safety.from_dict(doc.get("safety", {}), robot, f"{source}: [safety]"),
        origins=dict(origins or {}),
    )
    # the collision residual has an observer of its own (autarep_hw.collision); this check
    # is on the control observer's estimate
    explicit = doc.get("safety", {}).get("collision_threshold_nm", False) is not False
    if explicit and cfg.observer_type == "none":
        raise ConfigError(f"{cfg.origin('safety', 'collision_threshold_nm')} needs a "
                          "disturbance observer (its estimate is the collision signal), but the "
                          f"observer is none ({cfg.origin('observer', 'type')}); choose an "
                          "observer or set collision_threshold_nm = false")
    # every gain table is checked now, also those of types only a command-line option selects
    for kind in CONTROLLER_KINDS:
        if kind == cfg.controller_type or kind in doc.get("controller", {}):
            replace(cfg, controller_type=kind).make_controller()
    for kind in OBSERVER_KINDS:
        if kind == cfg.observer_type or kind in doc.get("observer", {}):
            replace(cfg, observer_type=kind).make_observer()
    return cfg


def load_config(path: str | Path, **overrides: Any) -> ExperimentConfig:
    """Read and validate an experiment file with the command line's ``overrides`` (``OPTIONS``)
    applied first; errors name the file and the key, or the option (ConfigError)."""
    path = Path(path)
    doc = schema.read_toml(path, "config file")
    for table in ("robot", "controller"):     # robot files relative to the experiment file
        section = doc.get(table)
        if not isinstance(section, dict):
            continue
        model = section.get("model")
        if isinstance(model, str) and model.endswith((".toml", ".urdf")):
            model_path = Path(model)
            if not model_path.is_absolute():
                section["model"] = str(path.parent / model_path)
    origins = apply_overrides(doc, overrides)
    return from_dict(doc, str(path), origins=origins,
                     types={t: overrides.get(t) for t in ("controller", "observer")})


def default_config(**overrides: Any) -> ExperimentConfig:
    """The built-in default experiment: ``examples/default.toml`` as shipped in the package
    (with ``overrides``, as ``load_config``)."""
    return load_config(EXAMPLES / "default.toml", **overrides)
