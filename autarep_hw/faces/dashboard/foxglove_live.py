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

import json
import math
import struct
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from autarep_hw.faces.mcap_log import (
    FRAME_TRANSFORMS_SCHEMA,
    JOINT_STATES_SCHEMA,
    LOG_INFO,
    LOG_SCHEMA,
    STRING_SCHEMA,
    link_frames,
    log_message,
    robot_description,
    transforms,
)
from autarep_hw.model import RobotModel

if TYPE_CHECKING:
    import aiohttp

# the subprotocol the SDK's server speaks: foxglove.websocket.v1 under its new name
PROTOCOL = "foxglove.sdk.v1"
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
            self.log.log(log_message(self.last_t, LOG_INFO, line, "autarep dashboard"),
                         log_time=round(self.last_t * 1e9))

    def close(self) -> None:
        self.server.stop()


class FoxgloveClient:
    """A client of the protocol as the Foxglove app speaks it (subprotocol ``PROTOCOL``), on an
    aiohttp WebSocket: the server's advertised channels by topic, subscriptions, and every
    message received, by topic, as (log time [ns], the JSON message). For the tests and the
    bench, which subscribe as a Foxglove app would."""

    def __init__(self, ws: aiohttp.ClientWebSocketResponse, timeout_s: float) -> None:
        self.ws, self.timeout_s = ws, timeout_s
        self.channels: dict[str, dict[str, Any]] = {}
        self.topic_of: dict[int, str] = {}          # subscription ID → topic
        self.messages: dict[str, list[tuple[int, dict[str, Any]]]] = {}

    async def subscribe(self, *topics: str) -> None:
        """Subscribe to ``topics`` once the server has advertised them all."""
        while not all(t in self.channels for t in topics):
            await self.receive_one()
        subscriptions = []
        for topic in topics:
            sid = len(self.topic_of) + 1
            self.topic_of[sid] = topic
            subscriptions.append({"id": sid, "channelId": self.channels[topic]["id"]})
        await self.ws.send_json({"op": "subscribe", "subscriptions": subscriptions})

    async def receive_one(self) -> None:
        """Read one frame: an advertisement, or a message on a subscription (opcode 1: the
        subscription ID, uint32, and the log time, uint64, little-endian, then the message)."""
        import aiohttp
        frame = await self.ws.receive(timeout=self.timeout_s)
        if frame.type == aiohttp.WSMsgType.TEXT:
            data = json.loads(frame.data)
            if data["op"] == "advertise":
                self.channels.update({c["topic"]: c for c in data["channels"]})
        elif frame.type == aiohttp.WSMsgType.BINARY and frame.data[0] == 1:
            sid, log_time = struct.unpack_from("<IQ", frame.data, 1)
            self.messages.setdefault(self.topic_of[sid], []).append(
                (log_time, json.loads(frame.data[13:])))
