"""Synthetic camera node: the bench as the scene's camera sees it, rendered from the model's truth.

Publishes ``/camera/image_raw`` (sensor_msgs/Image, bgr8, frame ``camera``, sensor-data QoS: best
effort, keep last 5) at ``fps`` (default: the scene's ``camera.fps``), each frame stamped with its
render time.  What is drawn (``rads_tracking.renderer``): the frame board with the scene's ArUco
markers, the lattice skin from the latest ``/rads/model/surface`` (sensor_msgs/PointCloud2 of cell
centres; the flat initial layout until one arrives) and the ball from ``/rads/model/ball``
(geometry_msgs/PointStamped, rads_lattice, metres: the ball's centre), extrapolated from its last
two samples to the render time (at most 0.25 s ahead); no ball until a truth arrives.  Sensor
noise (``noise_sigma``) comes from a bank of 8 Gaussian noise frames drawn at start, one picked at
random per frame; board and skin are drawn again only when the surface changes.
A 640x480 frame is 0.9 MB: more than Fast DDS's default 512 KiB shared-memory segment, so run the
node with the stack's Fast DDS profile (``rads launch`` sets ``FASTRTPS_DEFAULT_PROFILES_FILE``).

Parameters: ``scene`` (required), ``fps`` (0: the scene's), ``noise_sigma`` (2.0 grey levels),
``tilt_deg`` (0: straight down), ``seed`` (-1: random noise), ``image_topic`` (/camera/image_raw),
``ball_topic`` (/rads/model/ball), ``surface_topic`` (/rads/model/surface), ``lockstep`` (false).

With ``lockstep:=true`` (on the simulated plant's clock, ``rads_model.sim_clock``) the node renders
on the ``/clock`` times its frame rate makes due instead of on a timer, from the truth and surface
the plant published up to that time, and publishes the images reliably: the plant waits for each.
"""

from __future__ import annotations

import math
import sys
import time

from geometry_msgs.msg import PointStamped
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import Image, PointCloud2

from rads_model.ros_support import RELIABLE_QOS, SURFACE_TOPIC, cloud_columns, declare, node_main, positive, stamp_ns
from rads_model.scene import load_scene
from rads_model.sim_clock import LockstepParticipant

from .live import BallTruth, LatencyWindow, NoiseBank, simulated_camera, surface_grid
from .renderer import Imaging, SyntheticCamera

IMAGE_TOPIC = "/camera/image_raw"
BALL_TRUTH_TOPIC = "/rads/model/ball"
CAMERA_FRAME = "camera"
#: Only the latest truth and surface matter; best effort matches reliable and best-effort publishers alike.
LATEST_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
NOISELESS = Imaging()
#: Lockstep: every frame reaches the tracker (the plant waits for it), so reliable; two frames at most in flight.
IMAGE_LOCKSTEP_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5, reliability=ReliabilityPolicy.RELIABLE)


class CameraNode(Node):
    def __init__(self):
        super().__init__("rads_camera")
        scene_path = declare(self, "scene", "", "scene YAML file", bool, "a scene file is required")
        fps = declare(self, "fps", 0.0, "frame rate [Hz] (0: the scene's camera.fps)",
                      lambda v: isinstance(v, (int, float)) and math.isfinite(v) and v >= 0, "must be >= 0")
        noise = declare(self, "noise_sigma", 2.0, "Gaussian sensor noise [grey levels]",
                        lambda v: isinstance(v, (int, float)) and math.isfinite(v) and v >= 0, "must be >= 0")
        tilt = declare(self, "tilt_deg", 0.0, "camera tilt from straight down [deg]",
                       lambda v: isinstance(v, (int, float)) and 0 <= v <= 60, "must lie in [0, 60]")
        seed = declare(self, "seed", -1, "noise seed (-1: random)", lambda v: isinstance(v, int), "must be an integer")
        image_topic = declare(self, "image_topic", IMAGE_TOPIC, "image topic", bool, "must be set")
        ball_topic = declare(self, "ball_topic", BALL_TRUTH_TOPIC, "ball truth topic", bool, "must be set")
        surface_topic = declare(self, "surface_topic", SURFACE_TOPIC, "surface topic", bool, "must be set")
        self.scene = load_scene(scene_path)
        if self.scene.camera is None:
            raise ValueError(f"{scene_path}: camera: the scene has no camera section")
        self.fps = float(fps) if fps > 0 else self.scene.camera.fps
        if not positive(self.fps):
            raise ValueError(f"parameter 'fps': the scene's camera.fps {self.fps!r} must be > 0")
        self.synthetic = SyntheticCamera(self.scene, simulated_camera(self.scene, tilt))
        camera = self.synthetic.camera
        self.noise = NoiseBank((camera.height_px, camera.width_px, 3), float(noise),
                               seed=seed if seed >= 0 else None) if noise > 0 else None
        self.truth = BallTruth()
        self.surface = None
        self.surfaces = self.bad_truths = self.bad_surfaces = 0
        self.frames = self.frames_with_ball = 0
        self.render_times = LatencyWindow()
        self.participant = None
        if declare(self, "lockstep", False, "take part in the simulated plant's lockstep barrier (sim time)"):
            self.participant = LockstepParticipant(self, lambda _time_ns: self.on_frame(), int(round(1e9 / self.fps)))
            self.publisher = self.participant.output(self.create_publisher(Image, image_topic, IMAGE_LOCKSTEP_QOS))
            self.participant.subscription(PointStamped, ball_topic, self.on_truth, RELIABLE_QOS)
            self.participant.subscription(PointCloud2, surface_topic, self.on_surface, RELIABLE_QOS)
        else:
            self.publisher = self.create_publisher(Image, image_topic, qos_profile_sensor_data)
            self.create_subscription(PointStamped, ball_topic, self.on_truth, LATEST_QOS)
            self.create_subscription(PointCloud2, surface_topic, self.on_surface, LATEST_QOS)
            self.create_timer(1.0 / self.fps, self.on_frame)
        self.get_logger().info(f"synthetic camera over {self.scene.name}: {camera.width_px}x{camera.height_px} bgr8 "
                               f"at {self.fps:g} fps on {image_topic}, {camera.centre_m[2] * 1e3:.0f} mm up, tilt "
                               f"{tilt:g} deg; ball from {ball_topic}, skin from {surface_topic}")

    def on_truth(self, message: PointStamped) -> None:
        try:
            self.truth.add(stamp_ns(message.header.stamp) * 1e-9, (message.point.x, message.point.y, message.point.z))
        except ValueError as error:
            self.bad_truths += 1
            self.get_logger().warning(f"ball truth ignored ({self.bad_truths} so far): {error}",
                                      throttle_duration_sec=1.0)

    def on_surface(self, message: PointCloud2) -> None:
        lattice = self.scene.lattice
        try:
            self.surface = surface_grid(cloud_columns(message), lattice.rows, lattice.cols)
            self.surfaces += 1
        except ValueError as error:
            self.bad_surfaces += 1
            self.get_logger().warning(f"surface ignored ({self.bad_surfaces} so far): {error}",
                                      throttle_duration_sec=1.0)

    def on_frame(self) -> None:
        now = self.get_clock().now()
        started = time.perf_counter()
        centre = self.truth.at(now.nanoseconds * 1e-9)
        image = self.synthetic.render(None, NOISELESS, surface_centres_m=self.surface, ball_centre_m=centre)
        if self.noise is not None:
            self.noise.apply(image)
        message = Image()
        message.header.stamp, message.header.frame_id = now.to_msg(), CAMERA_FRAME
        message.height, message.width = image.shape[:2]
        message.encoding, message.is_bigendian, message.step = "bgr8", 0, image.shape[1] * 3
        message.data = image.tobytes()
        if self.participant is not None:
            self.participant.publish(self.publisher, message)
        else:
            self.publisher.publish(message)
        self.render_times.add(time.perf_counter() - started)
        self.frames += 1
        self.frames_with_ball += centre is not None

    def close(self, logger) -> None:
        logger.info(f"frames {self.frames} ({self.frames_with_ball} with the ball), ball truths {self.truth.count}, "
                    f"surfaces {self.surfaces}, ignored truths {self.bad_truths}, ignored surfaces "
                    f"{self.bad_surfaces}; render + publish {self.render_times.describe()}")


def main(argv: list[str] | None = None) -> int:
    return node_main(CameraNode, __doc__, "python -m rads_tracking.camera_node --ros-args -p scene:=FILE", argv)


if __name__ == "__main__":
    sys.exit(main())
