"""The tracker node in its own process: rendered camera images in, ball position and velocity out."""

from __future__ import annotations

import signal

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, Vector3Stamped
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Image

from conftest import SCENES
from ros_helpers import Peer, fresh_domain_id, node_process, ros_env
from rads_model.scene import load_scene
from rads_tracking.calibration import Calibration, save_calibration
from rads_tracking.camera_model import bench_camera
from rads_tracking.renderer import Imaging, SyntheticCamera

DT = 1 / 30
START_S = 100.0


def ball_xy(k):
    return np.array([0.15 + 0.15 * k * DT, 0.2])


def image_message(image: np.ndarray, k: int, encoding: str = "bgr8") -> Image:
    message = Image()
    stamp_ns = int((START_S + k * DT) * 1e9)
    message.header.stamp.sec, message.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    message.header.frame_id = "camera"
    message.height, message.width = image.shape[:2]
    message.encoding = encoding
    message.step = image.shape[1] * (1 if image.ndim == 2 else 3)
    message.data = image.tobytes()
    return message


def stamp_key(header):
    return header.stamp.sec, header.stamp.nanosec


@pytest.fixture
def bench(tmp_path):
    """A 320x240 camera over the ball bench (frames small enough for Fast DDS's default shared memory)."""
    text = (SCENES / "lattice_11x15_ball.yaml").read_text()
    scene_path = tmp_path / "scene.yaml"
    scene_path.write_text(text.replace("width_px: 640", "width_px: 320").replace("height_px: 480", "height_px: 240"))
    scene = load_scene(scene_path)
    camera = bench_camera(scene)
    calibration = Calibration("pnp", camera, np.linalg.inv(camera.plane_homography()), "the rendering camera",
                              (0, 1, 2, 3), 0.0, scene.name)
    save_calibration(calibration, tmp_path / "CAL.yaml")
    return scene_path, tmp_path / "CAL.yaml", SyntheticCamera(scene, camera)


def test_tracker_node_publishes_the_ball_and_survives_bad_images(tmp_path, bench):
    scene_path, calibration_path, synthetic = bench
    domain_id = fresh_domain_id()
    node = node_process("rads_tracking.node", ros_env(tmp_path, domain_id), f"scene:={scene_path}",
                        f"calibration:={calibration_path}")
    peer = Peer(domain_id)
    positions, velocities, diagnostics = {}, [], []
    try:
        publisher = peer.node.create_publisher(Image, "/camera/image_raw", qos_profile_sensor_data)
        peer.node.create_subscription(PointStamped, "/rads/ball/position",
                                      lambda m: positions.setdefault(stamp_key(m.header), m), 10)
        peer.node.create_subscription(Vector3Stamped, "/rads/ball/velocity", velocities.append, 10)
        peer.node.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, 10)
        peer.spin_until(lambda: publisher.get_subscription_count() >= 1, 30, "the tracker's image subscription")

        def send_until_positioned(message):
            key = stamp_key(message.header)
            for _ in range(50):   # best effort: send again until the answer for this frame arrives
                publisher.publish(message)
                try:
                    peer.spin_until(lambda: key in positions, 0.3, "")
                    return positions[key]
                except AssertionError:
                    continue
            raise AssertionError(f"no position for frame {key}; node output:\n{node.output()}")

        frames = {k: synthetic.render(ball_xy(k), Imaging(noise_sigma=2, seed=k)) for k in range(16)}
        for k in range(10):
            position = send_until_positioned(image_message(frames[k], k))
            assert position.header.frame_id == "rads_lattice"
            assert np.hypot(position.point.x - ball_xy(k)[0], position.point.y - ball_xy(k)[1]) < 0.002
            assert position.point.z == pytest.approx(0.030, abs=0.001)
        bad = [image_message(frames[10], 10, "yuv422"),                       # unsupported encoding
               image_message(frames[10][:100], 10),                           # data shorter than width x height
               image_message(np.zeros((120, 160, 3), np.uint8), 10)]          # not the calibrated size
        bad[1].height = 240

        def malformed_counted() -> bool:
            return any(int(_value(d, "malformed")) >= 3 for d in diagnostics)

        for _ in range(100):  # best effort on a loaded machine: until three of them have been counted
            for message in bad:
                publisher.publish(message)
                peer.executor.spin_once(timeout_sec=0.02)
            if malformed_counted():
                break
        no_ball = image_message(synthetic.render(None, Imaging(noise_sigma=2, seed=1)), 11)
        grey = image_message(frames[12][..., 1].copy(), 12, "mono8")
        for message in (no_ball, grey):
            for _ in range(3):
                publisher.publish(message)
        position = send_until_positioned(image_message(frames[13][..., ::-1].copy(), 13, "rgb8"))
        assert np.hypot(position.point.x - ball_xy(13)[0], position.point.y - ball_xy(13)[1]) < 0.002
        send_until_positioned(image_message(frames[14], 14))
        assert stamp_key(no_ball.header) not in positions and stamp_key(grey.header) not in positions
        peer.spin_until(malformed_counted, 10, "diagnostics counting the malformed images")
        assert velocities and abs(velocities[-1].vector.x - 0.15) < 0.05 and abs(velocities[-1].vector.y) < 0.05
        assert velocities[-1].header.frame_id == "rads_lattice"
        counted = next(d.status[0] for d in diagnostics if int(_value(d, "malformed")) >= 3)
        assert counted.name == "rads_tracker: ball" and counted.level == bytes([0]), counted  # OK: ball tracked
    finally:
        peer.close()
    assert node.finish(sig=signal.SIGINT) == 0, node.output()
    output = node.output()
    assert "malformed image" in output and "unsupported encoding 'yuv422'" in output
    assert "mono8 images carry no colour" in output


def _value(diagnostic: DiagnosticArray, key: str) -> str:
    return next(v.value for v in diagnostic.status[0].values if v.key == key)


def test_tracker_node_refuses_to_start_without_a_calibration(tmp_path):
    node = node_process("rads_tracking.node", ros_env(tmp_path, fresh_domain_id()),
                        f"scene:={SCENES / 'lattice_11x15_ball.yaml'}")
    assert node.finish(timeout=30) == 2
    assert "a calibration file is required" in node.output()


def test_tracker_node_help():
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-m", "rads_tracking.node", "--help"], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0 and "usage: python -m rads_tracking.node" in done.stdout
    assert "/rads/ball/position" in done.stdout
