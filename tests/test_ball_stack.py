"""The ball in the running stack: the model node's /rads/model/ball from its start in a lockstep run, the
predictor's re-anchoring, no ball model for a scene without a ball, and
`rads bag report` on a recorded run."""

from __future__ import annotations

import json
import signal
from pathlib import Path

import cv2
import numpy as np

from conftest import SCENES
from ros_helpers import Peer, fresh_domain_id, node_process, rads_process, ros_env
from rads.bag_report import ball_errors
from rads.bag_tools import point_series
from rads_model.ros_support import RELIABLE_QOS
from rads_model.scene import load_scene

def bench_scene(tmp_path: Path) -> Path:
    """The 11x15 bench with the camera at 10 fps (fewer frames to render) and a 12 deg wave, which moves
    the ball and keeps it on the surface."""
    text = (SCENES / "lattice_11x15_ball.yaml").read_text().replace("fps: 30.0", "fps: 10.0")
    text = text.replace("amplitude_deg: 15.0", "amplitude_deg: 12.0")
    path = tmp_path / "bench.yaml"
    path.write_text(text)
    return path


def test_the_stack_rolls_the_ball_from_its_start_and_bag_report_compares_it(tmp_path):
    """The ball from its start in the bag of a lockstep run (the headless comparison is in
    test_sim_time_stack), and ``rads bag report``'s errors recomputed another way."""
    scene_path = bench_scene(tmp_path)
    env = ros_env(tmp_path, fresh_domain_id())
    bag = tmp_path / "bag"
    run = rads_process(["launch", str(scene_path), "--sim", "--rate", "0", "--duration", "3", "--record", str(bag)],
                       env)
    assert run.finish(timeout=180) == 0, run.output()
    assert "net_coarse surface every 10 steps, ball on /rads/model/ball" in run.output()
    t_ball, ball = point_series(bag, "/rads/model/ball")
    scene = load_scene(scene_path)
    assert np.all(np.diff(t_ball) > 0) and t_ball[0] == 0.0 and np.isfinite(ball).all()
    np.testing.assert_allclose(ball[0, :2] * 1e3, scene.ball.initial_xy_mm, atol=1e-6)  # placed at its start
    moved_mm = np.hypot(*(ball[:, :2] - ball[0, :2]).T).max() * 1e3
    assert moved_mm > 1.0, moved_mm  # the wave moved the ball

    out = tmp_path / "report"
    report = rads_process(["bag", "report", str(bag), "--out", str(out)], env)
    assert report.finish(timeout=120) == 0, report.output()
    for name in ("ball.png", "servos.png", "surface.png"):
        image = cv2.imread(str(out / name))
        assert image is not None and image.shape[0] > 200 and image.shape[1] > 400, name
        assert image.std() > 10  # a picture, not a blank page
    errors = json.loads((out / "errors.json").read_text())["errors"]
    # recomputed here another way: the model's sample nearest each tracked stamp
    t_tracked, tracked = point_series(bag, "/rads/ball/position")
    nearest = np.abs(t_ball[None, :] - t_tracked[:, None]).argmin(axis=1)
    close = (np.abs(t_ball[nearest] - t_tracked) < 0.02) & (t_tracked >= t_ball[0]) & (t_tracked <= t_ball[-1])
    distance_mm = np.hypot(*(tracked[close, :2] - ball[nearest[close], :2]).T) * 1e3
    assert errors["compared"] >= close.sum() > 10
    # the nearest sample and the report's interpolation differ by at most one sample's step of the ball
    step_mm = np.hypot(*np.diff(ball[:, :2], axis=0).T).max() * 1e3
    assert errors["median_mm"] is not None, errors
    assert abs(errors["median_mm"] - np.median(distance_mm)) <= step_mm + 0.1
    assert f"median {errors['median_mm']:.2f} mm" in report.output()


def test_ball_errors_interpolate_the_model_and_leave_out_what_it_does_not_span():
    t_model = np.array([0.0, 0.1, 0.2, 0.3, 1.0, 1.1])  # a 0.7 s gap
    model = np.stack([t_model, 2 * t_model, 0 * t_model], axis=1)  # x = t, y = 2 t (m)
    t_tracked = np.array([-0.05, 0.05, 0.15, 0.25, 0.6, 1.05, 1.2])
    tracked = np.stack([t_tracked + 0.003, 2 * t_tracked + 0.004, 0 * t_tracked], axis=1)  # 3, 4 mm off: 5 mm
    errors = ball_errors(t_tracked, tracked, t_model, model)
    assert (errors.compared, errors.left_out) == (4, 3)  # before, in the gap, after
    for value in (errors.median_mm, errors.p95_mm, errors.max_mm, errors.rms_mm):
        assert abs(value - 5.0) < 1e-9
    np.testing.assert_allclose(errors.bias_mm, (3.0, 4.0), atol=1e-9)
    assert errors.lag_s == 0.0
    # a tracked ball 0.3 s behind a model moving at 1 m/s: 300 mm off, and 0.3 s of lag
    t_model = np.arange(0.0, 2.0, 0.01)
    model = np.stack([t_model, 0 * t_model, 0 * t_model], axis=1)
    t_tracked = np.arange(0.5, 1.5, 0.1)
    behind = ball_errors(t_tracked, np.stack([t_tracked - 0.3, 0 * t_tracked, 0 * t_tracked], axis=1), t_model, model)
    assert abs(behind.median_mm - 300.0) < 1e-6
    assert behind.lag_s == 0.3 and behind.lagged_rms_mm < 1e-6
    assert ball_errors(t_tracked, tracked, t_model[:1], model[:1]) is None


def test_the_model_node_runs_no_ball_for_a_scene_without_one(tmp_path):
    from geometry_msgs.msg import PointStamped
    from sensor_msgs.msg import PointCloud2

    domain_id = fresh_domain_id()
    env = ros_env(tmp_path, domain_id)
    airfoil = str(SCENES / "lattice_8x11_airfoil.yaml")
    model = node_process("rads_model.node", env, f"scene:={airfoil}", "mode:=predictor")
    peer = Peer(domain_id)
    clouds, balls = [], []
    try:
        peer.node.create_subscription(PointCloud2, "/rads/model/surface", clouds.append, RELIABLE_QOS)
        peer.node.create_subscription(PointStamped, "/rads/model/ball", balls.append, RELIABLE_QOS)
        peer.spin_until(lambda: len(clouds) >= 5, 60, "the model's surfaces")
        # a tracked ball does not make one: the node does not listen for it
        tracked = peer.node.create_publisher(PointStamped, "/rads/ball/position", RELIABLE_QOS)
        peer.spin_until(lambda: len(clouds) >= 10, 30, "more surfaces")
        assert peer.node.count_publishers("/rads/model/ball") == 0
        assert tracked.get_subscription_count() == 0
    finally:
        peer.close()
    assert model.finish(sig=signal.SIGINT) == 0, model.output()
    assert not balls
    assert "geometric surface, no ball" in model.output()
    assert "ball at" not in model.output()


def test_the_predictor_re_anchors_its_ball_on_a_fresh_tracked_fix_only(tmp_path):
    from geometry_msgs.msg import PointStamped

    domain_id = fresh_domain_id()
    env = ros_env(tmp_path, domain_id)
    model = node_process("rads_model.node", env, f"scene:={SCENES / 'lattice_11x15_ball.yaml'}", "mode:=predictor")
    peer = Peer(domain_id)
    balls: list = []

    def fix(x: float, y: float, age_s: float) -> PointStamped:
        message = PointStamped()
        now = peer.node.get_clock().now().nanoseconds - int(age_s * 1e9)
        message.header.stamp.sec, message.header.stamp.nanosec = divmod(now, 1_000_000_000)
        message.header.frame_id = "rads_lattice"
        message.point.x, message.point.y, message.point.z = x, y, 0.03
        return message

    def latest_xy() -> np.ndarray:
        return np.array([balls[-1].point.x, balls[-1].point.y])
    try:
        peer.node.create_subscription(PointStamped, "/rads/model/ball", balls.append, RELIABLE_QOS)
        tracked = peer.node.create_publisher(PointStamped, "/rads/ball/position", RELIABLE_QOS)
        peer.spin_until(lambda: balls and tracked.get_subscription_count() >= 1, 60, "the predicted ball")
        np.testing.assert_allclose(latest_xy(), (0.2625, 0.1925), atol=1e-9)  # the scene's start, at rest
        tracked.publish(fix(0.10, 0.30, age_s=2.0))  # too old to anchor on
        seen = len(balls)
        peer.spin_until(lambda: len(balls) >= seen + 30, 30, "the ball's next samples")
        np.testing.assert_allclose(latest_xy(), (0.2625, 0.1925), atol=1e-9)
        tracked.publish(fix(0.15, 0.12, age_s=0.0))
        peer.spin_until(lambda: np.hypot(*(latest_xy() - (0.15, 0.12))) < 0.005, 30, "the ball at the fix")
    finally:
        peer.close()
    assert model.finish(sig=signal.SIGINT) == 0, model.output()
    assert all(np.hypot(m.point.x - 0.10, m.point.y - 0.30) > 0.05 for m in balls)  # never at the stale fix
    assert "re-anchored 1 times" in model.output()
