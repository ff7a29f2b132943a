"""The dashboard's live loop over Foxglove's WebSocket protocol (``autarep dashboard
--foxglove [PORT]``): a Foxglove app anywhere that reaches the port plots the arm as it runs.

Served by Foxglove's own SDK (``foxglove-sdk``; its server runs on threads of its own) from
the dashboard's UI process, never the loop's: what it publishes is the telemetry the loop
process already sends the UI (every ``decimate``-th period, 10 by default), so the loop pays
nothing. The channels and messages are the MCAP file's (``autarep_hw.faces.mcap_log``):
``/joint_states`` (q_d, q, τ, d̂ and, on the simulated arm, d_true; no q̇, which the
telemetry does not carry), ``/tf`` from the model's forward kinematics at the measured q,
``/robot_description`` (the URDF, sent again to each new subscriber) and ``/log`` (the
dashboard's events). Log times are the samples' times ``t`` [s] in nanoseconds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from autarep_hw.faces.mcap_log import (
    FRAME_TRANSFORMS_SCHEMA,
    JOINT_STATES_SCHEMA,
    LOG_INFO,
    LOG_SCHEMA,
    STRING_SCHEMA,
    link_frames,
    robot_description,
    stamp,
    transforms,
)
from autarep_hw.model import RobotModel

DEFAULT_PORT = 8765                 # Foxglove's own default
ROW_QUANTITIES = ("q_d", "q", "tau", "d_hat", "d_true")   # a telemetry row: t, then n of each


class FoxgloveLive:
    """A Foxglove WebSocket server on host:port publishing telemetry rows of ``robot``'s
    joints; ``close`` stops it. OSError (a port in use) from the constructor."""

    def __init__(self, robot: RobotModel, host: str, port: int) -> None:
        import foxglove

        self.robot, self.joints = robot, list(robot.joint_names)
        self.frames = link_frames(robot.pin_model)
        self.urdf = robot_description(robot)
        self.context = context = foxglove.Context()     # kept: its channels live as long
        self.states = foxglove.Channel("/joint_states", schema=JOINT_STATES_SCHEMA,
                                       context=context)
        self.tf = foxglove.Channel("/tf", schema=FRAME_TRANSFORMS_SCHEMA, context=context)
        self.description = foxglove.Channel("/robot_description", schema=STRING_SCHEMA,
                                            context=context)
        self.log = foxglove.Channel("/log", schema=LOG_SCHEMA, context=context)
        self.last_t = 0.0
        live = self

        class NewSubscriber(foxglove.ServerListener):
            def on_subscribe(self, client: Any, channel: Any) -> None:
                if channel.topic == "/robot_description":
                    live.description.log({"data": live.urdf},
                                         log_time=round(live.last_t * 1e9))

        try:
            self.server = foxglove.start_server(name="autarep dashboard", host=host, port=port,
                                                server_listener=NewSubscriber(),
                                                context=context)
        except RuntimeError as exc:           # the SDK's error for a port it cannot bind
            raise OSError(str(exc)) from None
        self.port = self.server.port

    def publish(self, rows: Sequence[Sequence[float]]) -> None:
        """Telemetry rows (``t``, then q_d, q, τ, d̂, d_true of each joint; d_true NaN on
        hardware) as joint states and link transforms."""
        n = len(self.joints)
        for row in rows:
            t = float(row[0])
            message: dict[str, Any] = {"t": t, "joints": self.joints}
            for k, name in enumerate(ROW_QUANTITIES):
                values = [float(v) for v in row[1 + k * n:1 + (k + 1) * n]]
                if not any(math.isnan(v) for v in values):
                    message[name] = values
            ns = round(t * 1e9)
            self.states.log(message, log_time=ns)
            self.tf.log(transforms(self.robot, self.frames, t, np.array(message["q"])),
                        log_time=ns)
            self.last_t = t

    def events(self, lines: Sequence[str]) -> None:
        """The dashboard's event lines as log messages (at the last sample's time)."""
        for line in lines:
            self.log.log({"timestamp": stamp(self.last_t), "level": LOG_INFO, "message": line,
                          "name": "autarep dashboard", "file": "", "line": 0},
                         log_time=round(self.last_t * 1e9))

    def close(self) -> None:
        self.server.stop()
