"""Foxglove bridge node: serves the ROS graph's topics on the Foxglove WebSocket protocol.

Every topic with a publisher (matching ``topic_whitelist``) is advertised to
Foxglove clients; the node subscribes to a topic (raw, with a QoS matching its
publishers) only while a client watches it, or watches the scene channel
``/rads/foxglove/scene`` built from it, and forwards each message's CDR bytes
stamped with its receive time (``/clock`` time under ``use_sim_time``).  Topics
that vanish from the graph are withdrawn.  See ``rads.foxglove_bridge``.

Parameters: ``port`` (8765; 0: any free port, logged), ``host`` (127.0.0.1),
``topic_whitelist`` (regular expressions, default every topic), ``scene``
(scene file: the ball's radius and the lattice shape for the 3D scene; without
it a 30 mm ball and no surface mesh).
"""

from __future__ import annotations

import sys

from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from rads_model.ros_support import NodeFailure, declare, node_main, receive_clock

from .foxglove_bridge import DEFAULT_PORT, BridgeError, BridgeOptions, FoxgloveBridge, advertise_all
from .foxglove_scene import SceneStyle
from .topic_tools import matching_qos, message_class

DISCOVERY_PERIOD_S = 0.5
SUBSCRIPTION_PERIOD_S = 0.1


class FoxgloveNode(Node):
    def __init__(self):
        super().__init__("rads_foxglove")
        port = declare(self, "port", DEFAULT_PORT, "WebSocket port (0: any free port)",
                       lambda v: isinstance(v, int) and 0 <= v <= 65535, "must be an integer in 0..65535")
        host = declare(self, "host", "127.0.0.1", "address to listen on", bool, "must be set")
        whitelist = declare(self, "topic_whitelist", [".*"], "regular expressions of the topics to serve")
        scene_path = declare(self, "scene", "", "scene file (ball radius, lattice shape)")
        scene = None
        if scene_path:
            from rads_model.scene import load_scene

            scene = load_scene(scene_path)
        try:
            self.bridge = FoxgloveBridge(BridgeOptions(host=host, port=port, scene=SceneStyle.for_scene(scene),
                                                       topic_whitelist=tuple(whitelist)))
        except BridgeError as error:
            raise NodeFailure(str(error)) from None
        self._forwarding = {}  # topic -> its subscription, while a client watches it
        self._classes = {}  # message type -> its rclpy class
        self._reported: set[str] = set()
        self._receive_ns = receive_clock(self)  # /clock under use_sim_time
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(DISCOVERY_PERIOD_S, self._discover, clock=steady)
        self.create_timer(SUBSCRIPTION_PERIOD_S, self._follow_clients, clock=steady)
        self.get_logger().info(f"Foxglove WebSocket server on {self.bridge.url} (Foxglove: Open connection, "
                               f"Foxglove WebSocket, {self.bridge.url})")

    def _discover(self) -> None:
        present = {name: types[0] for name, types in self.get_topic_names_and_types()
                   if types and self.count_publishers(name) > 0}
        for topic in [t for t in self.bridge.msgtypes if t not in present]:
            self._unsubscribe(topic)
            self.bridge.unadvertise(topic)
        fresh = [(t, m) for t, m in present.items() if self.bridge.msgtypes.get(t) != m and t not in self._reported]
        problems = {}
        for topic, msgtype in fresh:
            self._unsubscribe(topic)  # a type change: a new channel, a new subscription
            try:
                self._classes[msgtype] = message_class(msgtype)
            except (ImportError, AttributeError, ValueError):
                problems[topic] = f"type {msgtype} is not installed here"
        problems.update(advertise_all(self.bridge, [(t, m) for t, m in fresh if t not in problems]))
        for topic, problem in problems.items():
            self._reported.add(topic)
            self.get_logger().warning(f"{topic}: not served: {problem}")

    def _follow_clients(self) -> None:
        wanted = self.bridge.wanted_topics()
        for topic in [t for t in self._forwarding if t not in wanted]:
            self._unsubscribe(topic)
        for topic in wanted - self._forwarding.keys():
            self._forwarding[topic] = self.create_subscription(
                self._classes[self.bridge.msgtypes[topic]], topic, self._forwarder(topic), matching_qos(self, topic),
                raw=True)

    def _forwarder(self, topic: str):
        bridge, receive_ns = self.bridge, self._receive_ns

        def forward(raw: bytes) -> None:
            bridge.publish(topic, raw, receive_ns(raw))
        return forward

    def _unsubscribe(self, topic: str) -> None:
        subscription = self._forwarding.pop(topic, None)
        if subscription is not None:
            self.destroy_subscription(subscription)

    def close(self, logger) -> None:
        logger.info(self.bridge.summary())
        self.bridge.close()


def main(argv: list[str] | None = None) -> int:
    return node_main(FoxgloveNode, __doc__, "python -m rads.foxglove_node --ros-args [-p port:=8765] "
                                            "[-p scene:=SCENE] [-p topic_whitelist:=\"['/rads/.*']\"]", argv)


if __name__ == "__main__":
    sys.exit(main())
