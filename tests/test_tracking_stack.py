"""The tracker in the stack: synthetic camera, tracker and recorder as real processes, and ``rads launch``."""

from __future__ import annotations

import json
import math
import re
import signal
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from geometry_msgs.msg import PointStamped
from rclpy.qos import qos_profile_sensor_data
from rosbags.highlevel import AnyReader
from sensor_msgs.msg import Image, PointCloud2

from conftest import SCENES
from ros_helpers import Peer, Process, fresh_domain_id, rads_process, started_pids, wait_until
from rads.bagfile import TYPESTORE
from rads.stack import StackOptions, plan_stack, ros_environment
from rads_model.ros_support import RELIABLE_QOS, point_cloud
from rads_model.scene import load_scene
from rads_model.surface import cell_centres_m
from rads_tracking.calibration import save_calibration
from rads_tracking.live import (MAX_EXTRAPOLATION_S, BallTruth, CaptureError, LiveCapture, calibrate_simulated,
                                simulated_camera, surface_grid)
from rads_tracking.renderer import Imaging, SyntheticCamera
from rads_tracking.surface_heights import SurfaceHeights

BALL = SCENES / "lattice_11x15_ball.yaml"
RADIUS_M = 0.030
CENTRE_XY = np.array([0.284, 0.208])   # the 11x15 bench's middle
CIRCLE_M, PERIOD_S = 0.10, 16.0        # about 39 mm/s


def read_bag(path: Path) -> dict[str, list]:
    """topic -> [(receive ns, message)] with the rosbags reader."""
    topics: dict[str, list] = {}
    with AnyReader([path], default_typestore=TYPESTORE) as reader:
        for connection, timestamp, raw in reader.messages():
            topics.setdefault(connection.topic, []).append((timestamp, reader.deserialize(raw, connection.msgtype)))
    return topics


def header_s(message) -> float:
    return message.header.stamp.sec + message.header.stamp.nanosec * 1e-9


def tracker_statuses(topics) -> list:
    return [status for _, array in topics.get("/diagnostics", []) for status in array.status
            if status.name == "rads_tracker: ball"]


def level(status) -> int:
    """A DiagnosticStatus level as read from a bag (rosbags reads ``byte`` as an int)."""
    return status.level[0] if isinstance(status.level, bytes) else int(status.level)


def value(status, key: str) -> str:
    return next(v.value for v in status.values if v.key == key)


def launch_env(tmp_path: Path, domain_id: int) -> dict[str, str]:
    env = ros_environment(domain_id)   # what rads launch gives its nodes, the Fast DDS profile included
    env["ROS_LOG_DIR"] = str(tmp_path / "ros_log")
    return env


def spec_process(spec, env, tmp_path: Path) -> Process:
    """A node of a planned stack as its own process, with its parameters as the launcher passes them."""
    params = tmp_path / f"{spec.name}.yaml"
    params.write_text(yaml.safe_dump({"/**": {"ros__parameters": spec.parameters}}))
    return Process([sys.executable, "-m", spec.module, "--ros-args", "--params-file", str(params)], env)


def small_scene(tmp_path: Path) -> Path:
    """The ball bench with a 320x240 camera (light frames for the runs that record or read video)."""
    text = BALL.read_text().replace("width_px: 640", "width_px: 320").replace("height_px: 480", "height_px: 240")
    path = tmp_path / "bench_320.yaml"
    path.write_text(text)
    return path


def sagging_skin(scene) -> np.ndarray:
    """(rows, cols, 3) cell centres of a skin sagging up to 15 mm in the middle (the layout at the initial angle)."""
    centres = cell_centres_m(scene, np.full((scene.lattice.rows, scene.lattice.cols), scene.cell.initial_angle_rad))
    r2 = np.sum((centres[..., :2] - CENTRE_XY) ** 2, axis=-1)
    centres[..., 2] = -0.015 * np.exp(-r2 / (2 * 0.15 ** 2))
    return centres


def test_tracked_position_follows_the_ball_truth(tmp_path):
    """Synthetic camera -> tracker -> recorder; a peer stands in for the model: a sagging skin at 10 Hz and
    the ball's truth going round a slow circle on it at 30 Hz."""
    domain_id = fresh_domain_id()
    env = launch_env(tmp_path, domain_id)
    bag = tmp_path / "bag"
    scene = load_scene(BALL)
    # on the wall clock: the peer is no simulated plant
    plan = plan_stack(scene, StackOptions(BALL, record_dir=bag, work_dir=tmp_path, sim_clock=False))
    assert any("calibrated the simulated camera from a rendered frame of the markers" in n for n in plan.notes)
    specs = {spec.name: spec for spec in plan.specs}
    specs["rads_tracker"].parameters["debug_image"] = True
    # the model node is left out: the peer is the ball's truth and the surface here
    nodes = {name: spec_process(specs[name], env, tmp_path) for name in ("rads_camera", "rads_tracker",
                                                                          "rads_recorder")}
    skin = sagging_skin(scene)
    heights = SurfaceHeights(skin)
    peer = Peer(domain_id)
    positions, debug_images = [], []
    try:
        truth = peer.node.create_publisher(PointStamped, "/rads/model/ball", RELIABLE_QOS)
        surface = peer.node.create_publisher(PointCloud2, "/rads/model/surface", RELIABLE_QOS)
        peer.node.create_subscription(PointStamped, "/rads/ball/position", positions.append, 10)
        peer.node.create_subscription(Image, "/rads/ball/debug_image", debug_images.append, qos_profile_sensor_data)
        peer.spin_until(lambda: truth.get_subscription_count() >= 2 and surface.get_subscription_count() >= 3, 60,
                        "the camera, the tracker and the recorder")
        # the skin first, with time to arrive: the tracker knows it from its first fix
        surface.publish(point_cloud(peer.node.get_clock().now().to_msg(), "rads_lattice",
                                    {"x": skin[..., 0], "y": skin[..., 1], "z": skin[..., 2]}))
        settle = time.monotonic() + 1.0
        while time.monotonic() < settle:
            peer.executor.spin_once(timeout_sec=0.05)
        start, due, k, tracked_since = time.monotonic(), time.monotonic(), 0, None
        while tracked_since is None or time.monotonic() - tracked_since < 8.0:
            assert time.monotonic() - start < 60, "no tracked position within 60 s:\n" + \
                "\n".join(p.output() for p in nodes.values())
            peer.executor.spin_once(timeout_sec=max(0.0, due - time.monotonic()))
            if time.monotonic() < due:
                continue
            due = max(due + 1 / 30, time.monotonic())   # 30 Hz; a late peer skips, never bursts
            now = peer.node.get_clock().now()
            phase = 2 * math.pi * (now.nanoseconds * 1e-9 % PERIOD_S) / PERIOD_S   # the ball's place at that time
            xy = CENTRE_XY + CIRCLE_M * np.array([math.cos(phase), math.sin(phase)])
            message = PointStamped()
            message.header.stamp = now.to_msg()
            message.header.frame_id = "rads_lattice"
            message.point.x, message.point.y = float(xy[0]), float(xy[1])
            message.point.z = float(heights.height_m(xy)) + RADIUS_M   # the ball's centre, on the skin
            if k % 3 == 0:  # the skin before the ball on it: the tracker knows the skin from its first fix
                surface.publish(point_cloud(message.header.stamp, "rads_lattice",
                                            {"x": skin[..., 0], "y": skin[..., 1], "z": skin[..., 2]}))
            truth.publish(message)
            k += 1
            if positions and tracked_since is None:
                tracked_since = time.monotonic()
    finally:
        peer.close()
    for name in ("rads_camera", "rads_tracker"):
        assert nodes[name].finish(sig=signal.SIGINT) == 0, nodes[name].output()
    assert nodes["rads_recorder"].finish(sig=signal.SIGINT) == 0, nodes["rads_recorder"].output()
    topics = read_bag(bag)
    truths = topics["/rads/model/ball"]
    t_truth = np.array([header_s(m) for _, m in truths])
    xy_truth = np.array([[m.point.x, m.point.y] for _, m in truths])
    assert np.all(np.diff(t_truth) > 0)
    def truth_known(stamp: float) -> bool:   # between two truths at most 0.1 s apart (the peer was not held up)
        i = np.searchsorted(t_truth, stamp)
        return 0 < i < len(t_truth) and t_truth[i] - t_truth[i - 1] <= 0.1

    recorded = [m for _, m in topics["/rads/ball/position"] if truth_known(header_s(m))]
    assert len(recorded) >= 60, nodes["rads_tracker"].output()   # 2 s of 30 fps at least, out of about 8 s
    t = np.array([header_s(m) for m in recorded])
    xy = np.array([[m.point.x, m.point.y] for m in recorded])
    expected = np.column_stack([np.interp(t, t_truth, xy_truth[:, 0]), np.interp(t, t_truth, xy_truth[:, 1])])
    errors_mm = np.linalg.norm(xy - expected, axis=1) * 1e3
    assert np.median(errors_mm) <= 1.0 and np.percentile(errors_mm, 95) <= 3.0, \
        f"median {np.median(errors_mm):.2f} mm, p95 {np.percentile(errors_mm, 95):.2f} mm, max {errors_mm.max():.2f}"
    assert all(m.header.frame_id == "rads_lattice" for m in recorded)
    # the tracker put the ball on the published skin (15 mm sag: 3 mm of parallax error on the circle if not)
    z_truth = np.interp(t, t_truth, [m.point.z for _, m in truths])
    assert np.all(np.abs(np.array([m.point.z for m in recorded]) - z_truth) <= 0.001)
    # the velocity follows the circle: 2 pi r / T along the tangent
    velocities = [m for _, m in topics["/rads/ball/velocity"] if t_truth[0] + 1 <= header_s(m) <= t_truth[-1]]
    speed_mm_s = np.median([math.hypot(m.vector.x, m.vector.y) for m in velocities]) * 1e3
    assert speed_mm_s == pytest.approx(2 * math.pi * CIRCLE_M / PERIOD_S * 1e3, abs=10), speed_mm_s
    statuses = tracker_statuses(topics)
    assert any(level(s) == 0 and s.message == "ball tracking" for s in statuses), [s.message for s in statuses]
    assert value(statuses[-1], "skin") == "surface" and int(value(statuses[-1], "surfaces")) > 0
    # the debug view: downscaled, the detected outline drawn in green
    assert debug_images, "no debug image"
    view = np.frombuffer(bytes(debug_images[-1].data), np.uint8).reshape(240, 320, 3)
    assert (debug_images[-1].width, debug_images[-1].height, debug_images[-1].encoding) == (320, 240, "bgr8")
    assert np.count_nonzero((view[..., 1] > 200) & (view[..., 0] < 80) & (view[..., 2] < 80)) > 20
    assert "/camera/image_raw" not in topics  # images are recorded only when asked for
    assert "frames" in nodes["rads_camera"].output() and "with the ball" in nodes["rads_camera"].output()


def test_rads_launch_runs_the_camera_and_the_tracker(tmp_path):
    """The default simulated bench with the tracker: calibrated from a rendered marker frame at start."""
    bag = tmp_path / "bag"
    env = launch_env(tmp_path, fresh_domain_id())
    run = rads_process(["launch", str(BALL), "--record", str(bag), "--duration", "12"], env)
    assert run.finish(timeout=120) == 0, run.output()
    output = run.output()
    assert {"rads_model", "rads_camera", "rads_tracker", "rads_recorder", "rads_sequencer"} == \
        set(started_pids(output))
    assert re.search(r"\[launch\] no --calibration: calibrated the simulated camera from a rendered frame of the "
                     r"markers \(homography, markers 0, 1, 2, 3, [\d.]+ px rms\)", output), output
    topics = read_bag(bag)
    statuses = tracker_statuses(topics)
    assert statuses and max(int(value(s, "frames")) for s in statuses) > 0, output   # the camera's frames arrived
    assert max(int(value(s, "surfaces")) for s in statuses) > 0   # and the model's surfaces
    assert "debug image on" not in output   # only when asked for
    assert "/camera/image_raw" not in topics
    # the scene's ball is drawn by the camera (where the model last put it, even after it left the
    # surface, perhaps before the recorder matched /rads/model/ball): the tracker sees it
    assert "/rads/ball/position" in topics and "/rads/ball/velocity" in topics
    run_info = json.loads(topics["/rads/run_info"][0][1].data)
    assert run_info["tracking"]["camera"] == "synthetic"
    assert run_info["tracking"]["calibration_yaml"].count("rads-calibration-1") == 1   # the bag carries it
    info = rads_process(["bag", "info", str(bag)], env)
    assert info.finish() == 0
    assert re.search(r"/diagnostics\s+diagnostic_msgs/msg/DiagnosticArray\s+\d+", info.output()), info.output()


def test_launch_with_a_calibration_records_images_on_request(tmp_path):
    scene_path = small_scene(tmp_path)
    calibration, _ = calibrate_simulated(load_scene(scene_path))
    save_calibration(calibration, tmp_path / "CAL.yaml")
    bag = tmp_path / "bag"
    env = launch_env(tmp_path, fresh_domain_id())
    run = rads_process(["launch", str(scene_path), "--calibration", str(tmp_path / "CAL.yaml"), "--record", str(bag),
                        "--record-images", "--duration", "8"], env)
    assert run.finish(timeout=120) == 0, run.output()
    assert "calibrated the simulated camera" not in run.output()
    topics = read_bag(bag)
    images = [m for _, m in topics.get("/camera/image_raw", [])]
    assert len(images) >= 30, run.output()   # a second of frames at least
    assert {(m.width, m.height, m.encoding, m.header.frame_id) for m in images} == {(320, 240, "bgr8", "camera")}
    stamps = [header_s(m) for m in images]
    assert np.all(np.diff(stamps) > 0)
    metadata = (bag / "metadata.yaml").read_text()
    assert "/camera/image_raw" in metadata and "reliability: reliable" in metadata  # every frame, in lockstep
    info = rads_process(["bag", "info", str(bag)], env)
    assert info.finish() == 0
    assert re.search(r"/camera/image_raw\s+sensor_msgs/msg/Image\s+\d+", info.output()), info.output()


def test_launch_tracks_a_video_file_without_the_synthetic_camera(tmp_path):
    """--camera VIDEO: the tracker reads the file itself; its positions lie on the ball's rendered path."""
    scene_path = small_scene(tmp_path)
    scene = load_scene(scene_path)
    synthetic = SyntheticCamera(scene, simulated_camera(scene))
    calibration, _ = calibrate_simulated(scene)
    save_calibration(calibration, tmp_path / "CAL.yaml")
    frames = 120
    path = np.linspace([0.12, 0.14], [0.45, 0.27], frames)   # 4 s at 30 fps
    video = tmp_path / "ball.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"FFV1"), 30.0, (320, 240))
    assert writer.isOpened()
    for k, xy in enumerate(path):
        writer.write(synthetic.render(xy, Imaging(noise_sigma=2, seed=k)))
    writer.release()
    bag = tmp_path / "bag"
    env = launch_env(tmp_path, fresh_domain_id())
    run = rads_process(["launch", str(scene_path), "--camera", str(video), "--calibration", str(tmp_path / "CAL.yaml"),
                        "--record", str(bag), "--duration", "14"], env)
    assert run.finish(timeout=120) == 0, run.output()
    output = run.output()
    assert "rads_camera" not in started_pids(output) and "rads_tracker" in started_pids(output)
    assert f"video {video} ended after {frames} frames" in output, output
    topics = read_bag(bag)
    positions = [m for _, m in topics.get("/rads/ball/position", [])]
    assert len(positions) >= frames // 2, output   # frames the tracker could not keep up with are skipped
    xy = np.array([[m.point.x, m.point.y] for m in positions])
    direction = (path[-1] - path[0]) / np.linalg.norm(path[-1] - path[0])
    offset = xy - path[0]
    across_mm = np.abs(offset[:, 0] * direction[1] - offset[:, 1] * direction[0]) * 1e3
    along = offset @ direction
    assert across_mm.max() <= 3.0, across_mm.max()
    assert along.min() >= -0.005 and along.max() <= np.linalg.norm(path[-1] - path[0]) + 0.005
    assert np.all(np.diff(along) > -0.002)   # the ball moves one way along its path, in stamp order
    assert np.all(np.diff([header_s(m) for m in positions]) > 0)


def test_stack_plans_the_tracking_nodes(tmp_path):
    scene = load_scene(BALL)
    names = lambda options: [s.name for s in plan_stack(scene, options).specs]  # noqa: E731
    assert names(StackOptions(BALL, work_dir=tmp_path)) == ["rads_model", "rads_camera", "rads_tracker",
                                                           "rads_sequencer"]
    assert names(StackOptions(BALL, tracking=False)) == ["rads_model", "rads_sequencer"]
    assert names(StackOptions(BALL, driver=True)) == ["rads_driver", "rads_model", "rads_sequencer"]
    save_calibration(calibrate_simulated(scene)[0], tmp_path / "CAL.yaml")
    plan = plan_stack(scene, StackOptions(BALL, camera="0", calibration=tmp_path / "CAL.yaml"))
    assert [s.name for s in plan.specs] == ["rads_model", "rads_tracker", "rads_sequencer"]
    assert plan.specs[1].parameters["camera"] == "0"
    with pytest.raises(ValueError, match="needs --calibration"):
        plan_stack(scene, StackOptions(BALL, camera="0"))
    airfoil = SCENES / "lattice_8x11_airfoil.yaml"
    assert "rads_tracker" not in [s.name for s in plan_stack(load_scene(airfoil), StackOptions(airfoil)).specs]
    with pytest.raises(ValueError, match="no camera"):
        plan_stack(load_scene(airfoil), StackOptions(airfoil, record_dir=tmp_path / "bag", record_images=True))
    small = load_scene(small_scene(tmp_path))
    with pytest.raises(ValueError, match="320x240"):   # a calibration for another image size
        plan_stack(small, StackOptions(BALL, calibration=tmp_path / "CAL.yaml"))
    plan = plan_stack(scene, StackOptions(BALL, record_dir=tmp_path / "bag", record_images=True, work_dir=tmp_path))
    recorder = next(s for s in plan.specs if s.name == "rads_recorder")
    assert {"/camera/image_raw", "/rads/ball/velocity"} <= set(recorder.parameters["topics"])


def test_launch_refuses_a_camera_without_a_calibration(tmp_path):
    run = rads_process(["launch", str(BALL), "--camera", "0", "--duration", "1"], launch_env(tmp_path, 0))
    assert run.finish(timeout=60) == 2
    assert "rads: error: --camera 0 needs --calibration CAL.yaml" in run.output()


def test_camera_node_help():
    import subprocess

    done = subprocess.run([sys.executable, "-m", "rads_tracking.camera_node", "--help"], capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0 and "usage: python -m rads_tracking.camera_node" in done.stdout
    assert "/camera/image_raw" in done.stdout and "/rads/model/ball" in done.stdout


def test_ball_truth_is_extrapolated_to_the_render_time_and_held_when_it_stops():
    truth = BallTruth()
    assert truth.at(1.0) is None
    truth.add(1.0, (0.1, 0.2, 0.03))
    assert truth.at(5.0).tolist() == [0.1, 0.2, 0.03]
    truth.add(1.1, (0.11, 0.2, 0.03))   # 0.1 m/s along x
    assert truth.at(1.15) == pytest.approx([0.115, 0.2, 0.03])
    assert truth.at(1.05) == pytest.approx([0.105, 0.2, 0.03])   # between the samples
    assert truth.at(9.0) == pytest.approx([0.11 + 0.1 * MAX_EXTRAPOLATION_S, 0.2, 0.03])   # then held
    truth.add(0.5, (0.3, 0.3, 0.03))   # time went back (a replay restarted): start over
    assert truth.at(0.6).tolist() == [0.3, 0.3, 0.03]
    truth.add(2.0, (0.4, 0.3, 0.03))   # a gap of 1.5 s: no velocity across it
    assert truth.at(2.1).tolist() == [0.4, 0.3, 0.03]
    with pytest.raises(ValueError, match="finite"):
        truth.add(3.0, (math.nan, 0.0, 0.0))


def test_surface_grid_checks_the_cloud_against_the_lattice():
    columns = {"x": np.arange(6.0), "y": np.zeros(6), "z": np.ones(6), "angle": np.zeros(6)}
    grid = surface_grid(columns, 2, 3)
    assert grid.shape == (2, 3, 3) and grid[1, 0].tolist() == [3.0, 0.0, 1.0]
    with pytest.raises(ValueError, match="6 points, the scene's lattice 3x3 has 9 cells"):
        surface_grid(columns, 3, 3)
    with pytest.raises(ValueError, match="no z field"):
        surface_grid({"x": columns["x"], "y": columns["y"]}, 2, 3)


def test_live_capture_plays_a_video_at_its_frame_rate_and_keeps_the_newest_frame(tmp_path):
    video = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"FFV1"), 20.0, (64, 48))
    for k in range(10):
        writer.write(np.full((48, 64, 3), 20 * k, np.uint8))
    writer.release()
    with pytest.raises(CaptureError, match="neither a camera"):
        LiveCapture(str(tmp_path / "missing.avi"), time.monotonic_ns)
    capture = LiveCapture(str(video), time.monotonic_ns)
    assert capture.kind == "video" and capture.fps == 20.0 and capture.size == (64, 48)
    started = time.monotonic()
    capture.start()
    wait_until(lambda: capture.ended, 30, "the video to end")
    assert time.monotonic() - started >= 9 / 20 - 0.01   # paced at 20 fps, not read as fast as possible
    assert capture.frames == 10
    last = capture.take()   # nobody took the others: only the newest is left
    assert last.index == 9 and last.image[0, 0, 0] == 180 and capture.dropped == 9
    assert capture.take() is None
    capture.stop()
