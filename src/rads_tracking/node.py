"""Tracker node: camera images in, the ball's lattice-frame position and velocity out.

Subscribes ``/camera/image_raw`` (sensor_msgs/Image, sensor-data QoS; encodings bgr8, rgb8,
mono8).  Publishes ``/rads/ball/position`` (geometry_msgs/PointStamped, frame rads_lattice,
metres, stamped with the image's time) on frames where the ball is found and the filter accepts
it, ``/rads/ball/velocity`` (geometry_msgs/Vector3Stamped, m/s) while the track is alive
(tracking or coasting), and ``/diagnostics``.  Malformed images (unknown encoding, data that
does not match the size, a size other than the calibration's) are counted and logged, never a
crash.  Image times going backwards (a bag replayed from its start) restart the track.

Parameters: ``scene`` (required), ``calibration`` (required, CAL.yaml from ``rads calibrate``),
``image_topic`` (/camera/image_raw), ``position_source`` (filtered | measured), ``lost_after_s``
(0.5), ``diagnostics_rate_hz`` (1).
"""

from __future__ import annotations

import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped, Vector3Stamped
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Image

from rads_model.ros_support import LATTICE_FRAME, declare, node_main, positive, stamp_ns
from rads_model.scene import load_scene

from .calibration import load_calibration
from .image_codec import ImageFormatError, image_to_bgr
from .kalman import FilterConfig
from .tracker import BallTracker, FrameSizeError

POSITION_TOPIC = "/rads/ball/position"
VELOCITY_TOPIC = "/rads/ball/velocity"
OK, WARN, ERROR, STALE = 0, 1, 2, 3
STALE_AFTER_S = 2.0
POSITION_SOURCES = ("filtered", "measured")


class TrackerNode(Node):
    def __init__(self):
        super().__init__("rads_tracker")
        scene_path = declare(self, "scene", "", "scene YAML file", bool, "a scene file is required")
        calibration_path = declare(self, "calibration", "", "calibration YAML from rads calibrate", bool,
                                   "a calibration file is required (rads calibrate IMAGE --scene SCENE --out FILE)")
        image_topic = declare(self, "image_topic", "/camera/image_raw", "camera image topic", bool, "must be set")
        self.position_source = declare(self, "position_source", "filtered", "published position",
                                       lambda v: v in POSITION_SOURCES, f"must be one of {POSITION_SOURCES}")
        lost_after_s = declare(self, "lost_after_s", 0.5, "seconds without the ball before the track is lost",
                               positive, "must be > 0")
        diagnostics_hz = declare(self, "diagnostics_rate_hz", 1.0, "diagnostics rate [Hz]", positive, "must be > 0")
        self.scene = load_scene(scene_path)
        self.calibration = load_calibration(calibration_path)
        self.tracker = BallTracker(self.scene, self.calibration, filter_config=FilterConfig(lost_after_s=lost_after_s))
        self.position_pub = self.create_publisher(PointStamped, POSITION_TOPIC, 10)
        self.velocity_pub = self.create_publisher(Vector3Stamped, VELOCITY_TOPIC, 10)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(Image, image_topic, self.on_image, qos_profile_sensor_data)
        self.create_timer(1.0 / diagnostics_hz, self.publish_diagnostics)
        self.frames = self.malformed = self.failed = self.published = self.colourless = 0
        self.last_error = "-"
        self.last_frame_wall = None
        self.last_stamp_ns = None
        self.busy_s = 0.0
        camera = self.calibration.camera
        self.get_logger().info(f"tracking {self.scene.name}'s ball on {image_topic}: {camera.width_px}x"
                               f"{camera.height_px}, {self.calibration.method} calibration, "
                               f"{'colour' if not self.tracker.detector.uses_background_model else 'background'} "
                               f"segmentation")

    def on_image(self, message: Image) -> None:
        started = time.perf_counter()
        try:
            image = image_to_bgr(message.data, message.width, message.height, message.step, message.encoding)
            self.tracker.check_size(image)
        except (ImageFormatError, FrameSizeError) as error:
            self.malformed += 1
            self.last_error = str(error)
            self.get_logger().warning(f"malformed image ({self.malformed} so far): {error}",
                                      throttle_duration_sec=1.0)
            return
        if message.encoding == "mono8" and not self.tracker.detector.uses_background_model:
            self.colourless += 1
            if self.colourless == 1:
                self.get_logger().warning("mono8 images carry no colour: the ball's colour range cannot match")
        stamp = stamp_ns(message.header.stamp)
        if self.last_stamp_ns is not None and stamp < self.last_stamp_ns:
            self.get_logger().info("image time went backwards: track restarted")
            self.tracker.filter.reset()
        self.last_stamp_ns = stamp
        try:
            result = self.tracker.process(image, stamp * 1e-9)
        except Exception as error:  # noqa: BLE001 - one bad frame must not stop the tracker
            self.failed += 1
            self.last_error = f"{type(error).__name__}: {error}"
            self.get_logger().error(f"frame not tracked ({self.failed} so far): {self.last_error}",
                                    throttle_duration_sec=1.0)
            return
        self.frames += 1
        self.last_frame_wall = time.monotonic()
        track = result.track
        if result.found and (track.accepted or self.position_source == "measured"):
            point = result.fix.position_m if self.position_source == "measured" else (*track.position_m,
                                                                                       result.fix.position_m[2])
            out = PointStamped()
            out.header.stamp, out.header.frame_id = message.header.stamp, LATTICE_FRAME
            out.point.x, out.point.y, out.point.z = (float(v) for v in point)
            self.position_pub.publish(out)
            self.published += 1
        if track.state != "lost":
            velocity = Vector3Stamped()
            velocity.header.stamp, velocity.header.frame_id = message.header.stamp, LATTICE_FRAME
            velocity.vector.x, velocity.vector.y = (float(v) for v in track.velocity_m_s)
            self.velocity_pub.publish(velocity)
        self.busy_s += time.perf_counter() - started

    def publish_diagnostics(self) -> None:
        state = self.tracker.filter.state
        idle = self.last_frame_wall is None or time.monotonic() - self.last_frame_wall > STALE_AFTER_S
        if idle:
            level, text = STALE, "no camera images"
        elif self.malformed and self.frames == 0:
            level, text = ERROR, f"every image malformed: {self.last_error}"
        elif state == "lost":
            level, text = WARN, "ball not in view"
        else:
            level, text = OK, f"ball {state}"
        values = {"frames": self.frames, "found": self.tracker.found, "published": self.published,
                  "malformed": self.malformed, "failed": self.failed, "outliers": self.tracker.filter.outliers,
                  "rejected_candidates": self.tracker.detector.rejected, "track": state,
                  "mean_processing_ms": f"{1e3 * self.busy_s / self.frames:.2f}" if self.frames else "-",
                  "last_malformed": self.last_error}
        status = DiagnosticStatus(level=bytes([level]), name="rads_tracker: ball", message=text,
                                  hardware_id=f"camera {self.calibration.camera.width_px}x"
                                              f"{self.calibration.camera.height_px}",
                                  values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics_pub.publish(array)

    def close(self, logger) -> None:
        logger.info(f"frames {self.frames}, ball found {self.tracker.found}, positions published {self.published}, "
                    f"malformed images {self.malformed}, failed frames {self.failed}, "
                    f"outliers {self.tracker.filter.outliers}")


def main(argv: list[str] | None = None) -> int:
    return node_main(TrackerNode, __doc__,
                     "python -m rads_tracking.node --ros-args -p scene:=FILE -p calibration:=CAL.yaml", argv)


if __name__ == "__main__":
    sys.exit(main())
