"""Recorder node: subscribes raw (serialized) to topics and writes a rosbag2 MCAP bag.

Parameters: ``bag`` (path of the bag directory to create, required),
``topics`` (default: the stack's topics, images excepted), ``scene`` (scene file stored in the
bag), ``run_info`` (JSON object stored in the bag), ``flush_period_s`` (1.0: how much a
killed recorder can lose at most).  Topics of the stack have
known types and are subscribed at once; other topics are subscribed as soon as
discovery reports their type.  Images are subscribed best effort (as cameras publish them).
Timestamps are receive times (ns), as rosbag2; with ``use_sim_time:=true`` they are /clock times
(messages before the first /clock are counted, not recorded; a message stamped later than the clock
is filed at its stamp) and the run info is stamped with the first message's.
With ``lockstep:=true`` (on the simulated plant's clock, ``rads_model.sim_clock``) the recorder is
part of the barrier: the plant does not step on before every message of the step is filed, so
nothing is dropped however slow the disk.
A write failure (disk full, I/O error) stops the recorder with exit status 1
after closing what it can.
Long recordings: ``max_bag_size`` (bytes) and ``max_bag_duration_s`` split the bag into numbered
MCAP files (``<bag>_0.mcap``, ...; 0: no limit), ``compression`` ``zstd`` compresses its chunks.
"""

from __future__ import annotations

import importlib
import json
import sys
import time
from pathlib import Path

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

from rads_model.ros_support import (COMMAND_TOPIC, STATE_TOPIC, SURFACE_TOPIC, NodeFailure, declare, node_main,
                                   positive, receive_clock, uses_sim_time)
from rads_model.sim_clock import LockstepParticipant

from .bag_split import SplitPolicy
from .bagfile import COMPRESSIONS, BagRecorder, RecorderError

IMAGE_TOPIC = "/camera/image_raw"
KNOWN_TYPES = {
    COMMAND_TOPIC: "sensor_msgs/msg/JointState",
    STATE_TOPIC: "sensor_msgs/msg/JointState",
    SURFACE_TOPIC: "sensor_msgs/msg/PointCloud2",
    "/rads/model/ball": "geometry_msgs/msg/PointStamped",
    "/rads/ball/position": "geometry_msgs/msg/PointStamped",
    "/rads/ball/velocity": "geometry_msgs/msg/Vector3Stamped",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    IMAGE_TOPIC: "sensor_msgs/msg/Image",
    "/rads/ball/debug_image": "sensor_msgs/msg/Image",
}
#: Images are recorded only when asked for (``rads launch --record-images``): 0.9 MB a frame at 640x480.
IMAGE_TOPICS = (IMAGE_TOPIC, "/rads/ball/debug_image")
DEFAULT_TOPICS = [topic for topic in KNOWN_TYPES if topic not in IMAGE_TOPICS]
#: Deep enough that a 100 Hz topic survives a 10 s writer stall without loss.
RECORD_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)
#: Images are published best effort (sensor data): a reliable reader would not match them.  1 s at 30 fps.
IMAGE_RECORD_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=30, reliability=ReliabilityPolicy.BEST_EFFORT)


def message_class(msgtype: str):
    package, _, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


def _qos_time(duration) -> QosTime:
    sec, nsec = divmod(int(duration.nanoseconds), 1_000_000_000)
    return QosTime(sec=sec, nsec=nsec)


def offered_qos(profile) -> Qos:
    """rclpy QoSProfile -> rosbags Qos (the enum values coincide)."""
    return Qos(history=QosHistory(int(profile.history)), depth=int(profile.depth),
               reliability=QosReliability(int(profile.reliability)),
               durability=QosDurability(int(profile.durability)),
               deadline=_qos_time(profile.deadline), lifespan=_qos_time(profile.lifespan),
               liveliness=QosLiveliness(int(profile.liveliness)),
               liveliness_lease_duration=_qos_time(profile.liveliness_lease_duration),
               avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions))


class RecorderNode(Node):
    def __init__(self):
        super().__init__("rads_recorder")
        bag = declare(self, "bag", "", "bag directory to create", bool, "a bag path is required")
        self.topics = list(declare(self, "topics", DEFAULT_TOPICS, "topics to record"))
        scene_path = declare(self, "scene", "", "scene file to store in the bag")
        extra = json.loads(declare(self, "run_info", "{}", "JSON object stored in the bag"))
        scene_text = Path(scene_path).read_text() if scene_path else ""
        run_info = {"start_ns": time.time_ns(), "topics": self.topics, "scene_file": scene_path, **extra}
        split = SplitPolicy(
            declare(self, "max_bag_size", 0, "start a new file at this size [bytes] (0: never)",
                    lambda v: isinstance(v, int) and v >= 0, "must be an integer >= 0"),
            int(round(declare(self, "max_bag_duration_s", 0.0, "start a new file after this long [s] (0: never)",
                              lambda v: isinstance(v, (int, float)) and 0 <= v < 1e9, "must be >= 0") * 1e9)))
        compression = declare(self, "compression", "", "MCAP chunk compression: '' or zstd",
                              lambda v: v in COMPRESSIONS, f"must be one of {COMPRESSIONS}")
        try:
            self.bag = BagRecorder(bag, run_info, scene_text, defer_run_info=uses_sim_time(self), split=split,
                                   compression=compression)
        except RecorderError as error:
            raise NodeFailure(str(error)) from None
        self._recording = {}
        self.failure: RecorderError | None = None
        flush_s = declare(self, "flush_period_s", 1.0, "write buffered messages to disk this often [s]",
                          positive, "must be > 0")
        # receive times from /clock under use_sim_time (as ros2 bag record --use-sim-time); discovery and
        # flushes on the steady clock, so they go on whether /clock is published or not
        self._receive_ns = receive_clock(self)
        self.before_clock = 0  # messages that arrived on sim time before the first /clock: not recorded
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.participant = None
        if declare(self, "lockstep", False, "take part in the simulated plant's lockstep barrier (sim time)"):
            self.participant = LockstepParticipant(self, wait_for_inputs=False)
        self._discover()
        self.create_timer(0.5, self._discover, clock=steady)
        self.create_timer(flush_s, self._flush, clock=steady)
        self.get_logger().info(f"recording {len(self.topics)} topics to {bag}")

    def _discover(self) -> None:
        discovered = dict(self.get_topic_names_and_types())
        for topic in self.topics:
            if topic in self._recording:
                continue
            msgtype = KNOWN_TYPES.get(topic) or (discovered.get(topic) or [None])[0]
            if msgtype is None:
                continue
            qos = IMAGE_RECORD_QOS if msgtype == "sensor_msgs/msg/Image" and self.participant is None else RECORD_QOS
            subscribe = self.create_subscription if self.participant is None else self.participant.subscription
            self._recording[topic] = subscribe(message_class(msgtype), topic, self._writer_for(topic, msgtype), qos,
                                               raw=True)

    def _writer_for(self, topic: str, msgtype: str):
        def on_message(data: bytes) -> None:
            if self.failure is not None:
                return
            qos = [offered_qos(info.qos_profile) for info in self.get_publishers_info_by_topic(topic)] \
                if topic not in self.bag.counts else ()
            received_ns = self._receive_ns(data)
            if received_ns == 0 and self.participant is None:  # use_sim_time, no /clock yet: no time to file it at
                self.before_clock += 1
                return
            try:
                self.bag.write(topic, msgtype, received_ns, data, qos)
            except RecorderError as error:
                self.failure = error
                raise NodeFailure(str(error)) from None
        return on_message

    def _flush(self) -> None:
        if self.failure is not None:
            return
        try:
            self.bag.flush()
        except RecorderError as error:
            self.failure = error
            raise NodeFailure(str(error)) from None

    def close(self, logger) -> None:
        counts = ", ".join(f"{t} {n}" for t, n in sorted(self.bag.counts.items()))
        try:
            self.bag.close()
        except RecorderError as error:
            logger.error(str(error))
        files = self.bag.files
        early = f"; {self.before_clock} received before the first /clock, not recorded" if self.before_clock else ""
        logger.info(f"bag {self.bag.path}: {sum(self.bag.counts.values())} messages ({counts})"
                    f"{f' in {len(files)} files' if len(files) > 1 else ''}{early}")


def main(argv: list[str] | None = None) -> int:
    return node_main(RecorderNode, __doc__, "python -m rads.recorder --ros-args -p bag:=DIR [-p topics:=...]", argv)


if __name__ == "__main__":
    sys.exit(main())
