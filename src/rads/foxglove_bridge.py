"""The stack's topics on the Foxglove WebSocket protocol (ROS-free core; the ``foxglove-sdk`` server).

What ``foxglove_bridge`` does for a ROS 2 graph: one channel per ROS topic, its
messages forwarded as they arrive in their CDR bytes (``cdr`` message encoding)
with the ROS 2 message definition as schema (``ros2msg``, dependencies
appended as rosbag2 writes them into MCAP files), so Foxglove decodes them as it
decodes a bag.  Channels are advertised by ``advertise``; a topic's messages are
wanted only while a client subscribes to its channel (``wanted_topics``), so an
rclpy side can subscribe on demand and an unwatched image stream costs nothing.
One more channel, ``/rads/foxglove/scene`` (``foxglove.SceneUpdate``), carries
the ball and the surface as 3D entities (``rads.foxglove_scene``), built from
the topics it needs while a client watches it.

The server listens on localhost (``host``) at ``port`` (0: any free port;
``port`` tells which).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Callable, Sequence

import foxglove
from foxglove.channels import SceneUpdateChannel

from .bagfile import TYPESTORE
from .foxglove_options import DEFAULT_PORT
from .foxglove_scene import SCENE_TOPIC, SOURCES, SceneStyle, scene_update

SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"


class BridgeError(RuntimeError):
    """The server cannot start (port taken, bad address) or a topic cannot be served."""


@dataclass(frozen=True)
class BridgeOptions:
    host: str = "127.0.0.1"
    port: int = DEFAULT_PORT  # 0: any free port
    name: str = "rads"
    scene: SceneStyle = SceneStyle()
    topic_whitelist: tuple[str, ...] = (".*",)  # regular expressions a served topic must match in full

    def __post_init__(self):
        if not (isinstance(self.port, int) and 0 <= self.port <= 65535):
            raise BridgeError(f"port must be an integer in 0..65535, got {self.port!r}")
        try:
            [re.compile(pattern) for pattern in self.topic_whitelist]
        except re.error as error:
            raise BridgeError(f"topic whitelist: {error.pattern!r} is not a regular expression: {error}") from None

    def serves(self, topic: str) -> bool:
        return any(re.fullmatch(pattern, topic) for pattern in self.topic_whitelist)


def ros2_schema(msgtype: str) -> foxglove.Schema:
    """The ``ros2msg`` schema of a ROS 2 type (``pkg/msg/Name``) from the Jazzy type store."""
    try:
        text, _digest = TYPESTORE.generate_msgdef(msgtype, ros_version=2)
    except Exception as error:  # noqa: BLE001 - rosbags raises several kinds for an unknown type
        raise BridgeError(f"{msgtype}: no message definition for this type ({error})") from None
    return foxglove.Schema(name=msgtype, encoding=SCHEMA_ENCODING, data=text.encode())


class FoxgloveBridge:
    def __init__(self, options: BridgeOptions = BridgeOptions()):
        self.options = options
        self._context = foxglove.Context()
        self._channels: dict[str, foxglove.Channel] = {}
        self.msgtypes: dict[str, str] = {}
        self.forwarded: dict[str, int] = {}  # ROS topic -> messages sent to clients
        self.scene_updates = 0
        self._scene = SceneUpdateChannel(SCENE_TOPIC, context=self._context)
        try:
            self._server = foxglove.start_server(name=options.name, host=options.host, port=options.port,
                                                 context=self._context)
        except RuntimeError as error:
            raise BridgeError(f"Foxglove WebSocket server on {options.host}:{options.port}: {error}") from None

    @property
    def port(self) -> int:
        return self._server.port

    @property
    def url(self) -> str:
        return f"ws://{self.options.host}:{self.port}"

    def advertise(self, topic: str, msgtype: str) -> None:
        """Offer ``topic`` to clients (again, if its type changed); ``BridgeError`` for an unknown type."""
        if self.msgtypes.get(topic) == msgtype:
            return
        schema = ros2_schema(msgtype)
        self.unadvertise(topic)
        self._channels[topic] = foxglove.Channel(topic, schema=schema, message_encoding=MESSAGE_ENCODING,
                                                 context=self._context)
        self.msgtypes[topic] = msgtype

    def unadvertise(self, topic: str) -> None:
        channel = self._channels.pop(topic, None)
        self.msgtypes.pop(topic, None)
        if channel is not None:
            channel.close()

    def wanted_topics(self) -> set[str]:
        """The advertised topics a client watches, directly or through the scene channel."""
        wanted = {topic for topic, channel in self._channels.items() if channel.has_sinks()}
        if self._scene.has_sinks():
            wanted |= {topic for topic, msgtype in SOURCES.items() if self.msgtypes.get(topic) == msgtype}
        return wanted

    def publish(self, topic: str, raw: bytes, log_time_ns: int) -> None:
        """Forward one CDR message of an advertised topic to the clients that watch it."""
        channel = self._channels.get(topic)
        if channel is None:
            return
        if channel.has_sinks():
            channel.log(raw, log_time=log_time_ns)
            self.forwarded[topic] = self.forwarded.get(topic, 0) + 1
        if topic in SOURCES and self.msgtypes[topic] == SOURCES[topic] and self._scene.has_sinks():
            update = scene_update(topic, raw, self.options.scene)
            if update is not None:
                self._scene.log(update, log_time=log_time_ns)
                self.scene_updates += 1

    def tee(self, publish: Callable[[str, bytes], None], clock: Callable[[], int]) -> Callable[[str, bytes], None]:
        """``publish(topic, raw)`` that also forwards to the clients, stamped ``clock()`` [ns]."""
        def both(topic: str, raw: bytes) -> None:
            publish(topic, raw)
            self.publish(topic, raw, clock())
        return both

    def summary(self) -> str:
        counts = ", ".join(f"{t} {n}" for t, n in sorted(self.forwarded.items()))
        return (f"Foxglove bridge {self.url}: forwarded {sum(self.forwarded.values())} messages "
                f"({counts or 'none'}), {self.scene_updates} scene updates")

    def close(self) -> None:
        for topic in list(self._channels):
            self.unadvertise(topic)
        self._scene.close()
        self._server.stop()


def advertise_all(bridge: FoxgloveBridge, topics: Sequence[tuple[str, str]]) -> dict[str, str]:
    """Advertise the (topic, type) pairs the whitelist lets through; returns topic -> why it is not served."""
    problems = {}
    for topic, msgtype in topics:
        if bridge.options.serves(topic):
            try:
                bridge.advertise(topic, msgtype)
            except BridgeError as error:
                problems[topic] = str(error)
    return problems

