"""Tracker node: camera images in, the ball's lattice-frame position and velocity out.

Images: subscribes ``/camera/image_raw`` (sensor_msgs/Image, sensor-data QoS: best effort, keep last
5; encodings bgr8, rgb8, mono8), or, with ``camera`` set, reads a camera device (``0``,
``/dev/video0``; driver buffer kept at one frame) or a video file (played once at its frame rate)
itself, each frame stamped with the time it was read.  Skin heights for the parallax correction
come from ``/rads/model/surface`` (sensor_msgs/PointCloud2 of cell centres) when it is published
(flat z = 0 until then).

Publishes ``/rads/ball/position`` (geometry_msgs/PointStamped, frame rads_lattice, metres, stamped
with the image's time) on frames where the ball is found and the filter accepts it,
``/rads/ball/velocity`` (geometry_msgs/Vector3Stamped, m/s) while the track is alive (tracking or
coasting), ``/diagnostics`` (OK tracking, WARN coasting, ERROR ball lost / no images / every image
malformed; values: frame counts, image-to-published latency percentiles) and, only with
``debug_image:=true``, ``/rads/ball/debug_image`` (bgr8, downscaled by ``debug_scale``, the detected
outline in green and the track in red).  Malformed images (unknown encoding, data that does not
match the size, a size other than the calibration's) are counted and logged, never a crash.
Image times going backwards (a bag replayed from its start) restart the track.

Parameters: ``scene`` (required), ``calibration`` (required, CAL.yaml from ``rads calibrate``),
``image_topic`` (/camera/image_raw), ``camera`` ("" : subscribe ``image_topic``), ``wait_for_subscribers``
(0: with ``camera``, start reading once this many position subscribers matched), ``surface_topic``
(/rads/model/surface; "" : flat skin), ``position_source`` (filtered | measured), ``lost_after_s``
(0.5), ``debug_image`` (false), ``debug_scale`` (0.5), ``diagnostics_rate_hz`` (1), ``lockstep`` (false).

With ``lockstep:=true`` (on the simulated plant's clock, ``rads_model.sim_clock``) the images are
taken reliably and every frame is tracked, on the skin the plant published up to the frame's time.
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped, Vector3Stamped
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rclpy.time import Time
from sensor_msgs.msg import Image, PointCloud2

from rads_model.ros_support import (LATTICE_FRAME, RELIABLE_QOS, SURFACE_TOPIC, cloud_columns, declare, node_main,
                                    positive, stamp_ns)
from rads_model.scene import load_scene
from rads_model.sim_clock import LockstepParticipant

from .calibration import load_calibration
from .image_codec import ImageFormatError, image_to_bgr
from .kalman import FilterConfig
from .live import CaptureError, LatencyWindow, LiveCapture, debug_view, surface_grid
from .surface_heights import SurfaceHeights
from .tracker import BallTracker, FrameSizeError

POSITION_TOPIC = "/rads/ball/position"
VELOCITY_TOPIC = "/rads/ball/velocity"
DEBUG_TOPIC = "/rads/ball/debug_image"
OK, WARN, ERROR, STALE = 0, 1, 2, 3
#: No image for this long: the diagnostics say "no camera images" (ERROR).
NO_IMAGES_AFTER_S = 2.0
POSITION_SOURCES = ("filtered", "measured")
#: Sensor-data QoS (best effort, keep last 5): a tracker that stalls catches up on at most 5 frames.
IMAGE_QOS = qos_profile_sensor_data
SURFACE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=2, reliability=ReliabilityPolicy.BEST_EFFORT)


def _non_negative_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


class TrackerNode(Node):
    def __init__(self):
        super().__init__("rads_tracker")
        scene_path = declare(self, "scene", "", "scene YAML file", bool, "a scene file is required")
        calibration_path = declare(self, "calibration", "", "calibration YAML from rads calibrate", bool,
                                   "a calibration file is required (rads calibrate IMAGE --scene SCENE --out FILE)")
        image_topic = declare(self, "image_topic", "/camera/image_raw", "camera image topic", bool, "must be set")
        camera = declare(self, "camera", "", "camera device or video file to read instead of image_topic")
        self.wait_for_subscribers = declare(self, "wait_for_subscribers", 0,
                                            "with camera: start once this many position subscribers matched",
                                            _non_negative_int, "must be an integer >= 0")
        surface_topic = declare(self, "surface_topic", SURFACE_TOPIC, "surface cloud topic ('' : flat skin)")
        self.position_source = declare(self, "position_source", "filtered", "published position",
                                       lambda v: v in POSITION_SOURCES, f"must be one of {POSITION_SOURCES}")
        lost_after_s = declare(self, "lost_after_s", 0.5, "seconds without the ball before the track is lost",
                               positive, "must be > 0")
        self.debug = declare(self, "debug_image", False, f"publish {DEBUG_TOPIC}",
                             lambda v: isinstance(v, bool), "must be true or false")
        self.debug_scale = declare(self, "debug_scale", 0.5, "debug image scale", lambda v: positive(v) and v <= 1,
                                   "must lie in (0, 1]")
        diagnostics_hz = declare(self, "diagnostics_rate_hz", 1.0, "diagnostics rate [Hz]", positive, "must be > 0")
        self.scene = load_scene(scene_path)
        self.calibration = load_calibration(calibration_path)
        self.tracker = BallTracker(self.scene, self.calibration, filter_config=FilterConfig(lost_after_s=lost_after_s))
        self.position_pub = self.create_publisher(PointStamped, POSITION_TOPIC, 10)
        self.velocity_pub = self.create_publisher(Vector3Stamped, VELOCITY_TOPIC, 10)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.debug_pub = self.create_publisher(Image, DEBUG_TOPIC, qos_profile_sensor_data) if self.debug else None
        self.frames = self.malformed = self.failed = self.published = self.colourless = 0
        self.surfaces = self.bad_surfaces = 0
        self.surface_cells = None
        self.last_error = "-"
        self.last_frame_wall = None
        self.last_stamp_ns = None
        self.busy_s = 0.0
        self.transport = LatencyWindow()   # image stamp -> tracker callback
        self.latency = LatencyWindow()     # image stamp -> position published
        self.processing = LatencyWindow()  # callback -> position published
        self.capture = None
        self.video_ended = False
        self.participant = None
        subscribe, image_qos, surface_qos = self.create_subscription, IMAGE_QOS, SURFACE_QOS
        if declare(self, "lockstep", False, "take part in the simulated plant's lockstep barrier (sim time)"):
            if camera:
                raise ValueError("parameter 'lockstep': not with 'camera' (a real camera runs on the wall clock)")
            self.participant = LockstepParticipant(self)
            subscribe, image_qos, surface_qos = self.participant.subscription, RELIABLE_QOS, RELIABLE_QOS
            self.participant.output(self.position_pub)
            self.participant.output(self.velocity_pub)
        if surface_topic:
            subscribe(PointCloud2, surface_topic, self.on_surface, surface_qos)
        if camera:
            try:
                self.capture = LiveCapture(camera, lambda: self.get_clock().now().nanoseconds,
                                           self._wake, fallback_fps=self.scene.camera.fps if self.scene.camera else 30)
            except CaptureError as error:
                raise ValueError(f"parameter 'camera': {error}") from None
            self._guard = self.create_guard_condition(self.on_captured)
            self._start_timer = self.create_timer(0.1, self._maybe_start_capture)
            source = f"{self.capture.kind} {camera} ({self.capture.size[0]}x{self.capture.size[1]} at " \
                     f"{self.capture.fps:g} fps)"
        else:
            subscribe(Image, image_topic, self.on_image, image_qos)
            source = image_topic
        self.create_timer(1.0 / diagnostics_hz, self.publish_diagnostics)
        camera_model = self.calibration.camera
        self.get_logger().info(f"tracking {self.scene.name}'s ball on {source}: {camera_model.width_px}x"
                               f"{camera_model.height_px}, {self.calibration.method} calibration {calibration_path}, "
                               f"{'colour' if not self.tracker.detector.uses_background_model else 'background'} "
                               f"segmentation" + (f", debug image on {DEBUG_TOPIC}" if self.debug else ""))

    # --- inputs ---------------------------------------------------------------------------------------------
    def on_surface(self, message: PointCloud2) -> None:
        lattice = self.scene.lattice
        try:
            centres = surface_grid(cloud_columns(message), lattice.rows, lattice.cols)
            if self.surface_cells is None or not np.array_equal(centres, self.surface_cells):
                self.tracker.set_surface(SurfaceHeights(centres))
                self.surface_cells = centres
            self.surfaces += 1
        except ValueError as error:
            self.bad_surfaces += 1
            self.get_logger().warning(f"surface ignored ({self.bad_surfaces} so far): {error}",
                                      throttle_duration_sec=1.0)

    def on_image(self, message: Image) -> None:
        started = time.perf_counter()
        stamp = stamp_ns(message.header.stamp)
        self.transport.add(self.get_clock().now().nanoseconds * 1e-9 - stamp * 1e-9)
        try:
            image = image_to_bgr(message.data, message.width, message.height, message.step, message.encoding)
        except ImageFormatError as error:
            self._malformed(error)
            return
        if message.encoding == "mono8" and not self.tracker.detector.uses_background_model:
            self.colourless += 1
            if self.colourless == 1:
                self.get_logger().warning("mono8 images carry no colour: the ball's colour range cannot match")
        self.track(image, message.header.stamp, started)

    def _wake(self) -> None:
        self._guard.trigger()

    def _maybe_start_capture(self) -> None:
        if self.position_pub.get_subscription_count() >= self.wait_for_subscribers:
            self._start_timer.cancel()
            self.capture.start()
            self.get_logger().info(f"reading {self.capture.kind} {self.capture.source}")

    def on_captured(self) -> None:
        frame = self.capture.take()
        if frame is None:
            if self.capture.ended and not self.video_ended:
                self.video_ended = True
                self.get_logger().info(f"video {self.capture.source} ended after {self.capture.frames} frames")
            return
        started = time.perf_counter()
        stamp = Time(nanoseconds=frame.stamp_ns, clock_type=self.get_clock().clock_type)
        self.track(frame.image, stamp.to_msg(), started)

    # --- tracking -------------------------------------------------------------------------------------------
    def _malformed(self, error) -> None:
        self.malformed += 1
        self.last_error = str(error)
        self.get_logger().warning(f"malformed image ({self.malformed} so far): {error}", throttle_duration_sec=1.0)

    def track(self, image: np.ndarray, stamp_msg, started: float) -> None:
        try:
            self.tracker.check_size(image)
        except FrameSizeError as error:
            self._malformed(error)
            return
        stamp = stamp_ns(stamp_msg)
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
            out.header.stamp, out.header.frame_id = stamp_msg, LATTICE_FRAME
            out.point.x, out.point.y, out.point.z = (float(v) for v in point)
            self._publish(self.position_pub, out)
            self.published += 1
            self.latency.add(self.get_clock().now().nanoseconds * 1e-9 - stamp * 1e-9)
            self.processing.add(time.perf_counter() - started)
        if track.state != "lost":
            velocity = Vector3Stamped()
            velocity.header.stamp, velocity.header.frame_id = stamp_msg, LATTICE_FRAME
            velocity.vector.x, velocity.vector.y = (float(v) for v in track.velocity_m_s)
            self._publish(self.velocity_pub, velocity)
        self.busy_s += time.perf_counter() - started
        if self.debug_pub is not None:
            self._publish_debug(image, result, stamp_msg)

    def _publish(self, publisher, message) -> None:
        if self.participant is not None:
            self.participant.publish(publisher, message)
        else:
            publisher.publish(message)

    def _publish_debug(self, image: np.ndarray, result, stamp_msg) -> None:
        track = result.track
        track_px, text = None, f"ball {track.state}"
        if track.position_m is not None:
            xy = track.position_m
            z = float(self.tracker.locator.surface.height_m(xy)) + self.tracker.locator.ball_radius_m
            track_px = self.calibration.camera.project(np.array([[xy[0], xy[1], z]]))[0]
            text += f" x {xy[0] * 1e3:.1f} y {xy[1] * 1e3:.1f} mm"
        small = debug_view(image, self.debug_scale, result.detection, track_px, text)
        message = Image()
        message.header.stamp, message.header.frame_id = stamp_msg, "camera"
        message.height, message.width = small.shape[:2]
        message.encoding, message.step = "bgr8", small.shape[1] * 3
        message.data = small.tobytes()
        self.debug_pub.publish(message)

    # --- diagnostics ----------------------------------------------------------------------------------------
    def status(self) -> tuple[int, str]:
        state = self.tracker.filter.state
        if self.last_frame_wall is None or time.monotonic() - self.last_frame_wall > NO_IMAGES_AFTER_S:
            if self.malformed and self.frames == 0:
                return ERROR, f"every image malformed: {self.last_error}"
            if self.capture is not None and self.capture.ended:
                return ERROR, f"no camera images: video {self.capture.source} ended"
            return ERROR, "no camera images"
        if state == "lost":
            return ERROR, "ball lost (not in view)"
        if state == "coasting":
            return WARN, "ball coasting (not seen in the last frames)"
        return OK, "ball tracking"

    def publish_diagnostics(self) -> None:
        level, text = self.status()
        latency = self.latency.percentiles_ms(50, 99)
        values = {"frames": self.frames, "found": self.tracker.found, "published": self.published,
                  "malformed": self.malformed, "failed": self.failed, "outliers": self.tracker.filter.outliers,
                  "rejected_candidates": self.tracker.detector.rejected, "track": self.tracker.filter.state,
                  "mean_processing_ms": f"{1e3 * self.busy_s / self.frames:.2f}" if self.frames else "-",
                  "latency_p50_ms": "-" if math.isnan(latency[0]) else f"{latency[0]:.2f}",
                  "latency_p99_ms": "-" if math.isnan(latency[1]) else f"{latency[1]:.2f}",
                  "surfaces": self.surfaces, "skin": "flat" if self.tracker.locator.surface.is_flat else "surface",
                  "last_malformed": self.last_error}
        if self.capture is not None:
            values.update(captured=self.capture.frames, capture_dropped=self.capture.dropped,
                          capture_reopens=self.capture.reopens)
        status = DiagnosticStatus(level=bytes([level]), name="rads_tracker: ball", message=text,
                                  hardware_id=f"camera {self.calibration.camera.width_px}x"
                                              f"{self.calibration.camera.height_px}",
                                  values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics_pub.publish(array)

    def close(self, logger) -> None:
        if self.capture is not None:
            self.capture.stop()
        logger.info(f"frames {self.frames}, ball found {self.tracker.found}, positions published {self.published}, "
                    f"malformed images {self.malformed}, failed frames {self.failed}, "
                    f"outliers {self.tracker.filter.outliers}, surfaces {self.surfaces}")
        logger.info(f"latency image stamp to position published: {self.latency.describe()}; "
                    f"image stamp to tracker: {self.transport.describe()}; "
                    f"tracker to published: {self.processing.describe()}")


def main(argv: list[str] | None = None) -> int:
    return node_main(TrackerNode, __doc__,
                     "python -m rads_tracking.node --ros-args -p scene:=FILE -p calibration:=CAL.yaml "
                     "[-p camera:=DEVICE|VIDEO]", argv)


if __name__ == "__main__":
    sys.exit(main())
