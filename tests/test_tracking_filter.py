"""The constant-velocity filter: velocity, gating, coasting through dropouts, losing and restarting a track."""

import numpy as np
import pytest

from conftest import SCENES
from rads_model.scene import load_scene
from rads_tracking.calibration import calibrate
from rads_tracking.camera_model import bench_camera
from rads_tracking.kalman import BallFilter, FilterConfig
from rads_tracking.renderer import SyntheticCamera, Imaging
from rads_tracking.tracker import BallTracker

DT = 1 / 30
VELOCITY = np.array([0.12, -0.05])   # m/s
START = np.array([0.1, 0.3])


def truth(t):
    return START + VELOCITY * t


def test_velocity_and_smoothing_on_a_straight_roll():
    rng = np.random.default_rng(1)
    ball_filter = BallFilter(FilterConfig(measurement_sigma_m=0.001))
    raw, filtered, velocity_errors, differenced_errors = [], [], [], []
    previous = None
    for i in range(90):
        t = i * DT
        measurement = truth(t) + rng.normal(0, 0.001, 2)
        out = ball_filter.step(t, measurement)
        assert out.accepted and out.state == "tracking"
        if i >= 30:
            raw.append(np.linalg.norm(measurement - truth(t)))
            filtered.append(np.linalg.norm(out.position_m - truth(t)))
            velocity_errors.append(np.linalg.norm(out.velocity_m_s - VELOCITY))
            differenced_errors.append(np.linalg.norm((measurement - previous) / DT - VELOCITY))
        previous = measurement
    assert np.mean(velocity_errors) < 0.5 * np.mean(differenced_errors)   # 2 cm/s against 5 cm/s
    assert np.mean(velocity_errors) < 0.025
    assert np.mean(filtered) < 0.8 * np.mean(raw)


def test_coasting_through_a_short_dropout_then_tracking_again():
    ball_filter = BallFilter(FilterConfig(lost_after_s=0.5))
    for i in range(30):
        ball_filter.step(i * DT, truth(i * DT))
    states = []
    for i in range(30, 39):  # 0.3 s without the ball
        out = ball_filter.step(i * DT, None)
        states.append(out.state)
        assert not out.accepted
        assert np.linalg.norm(out.position_m - truth(i * DT)) < 0.003  # predicted on its velocity
    assert set(states) == {"coasting"}
    sigma_coasting = out.position_sigma_m
    out = ball_filter.step(39 * DT, truth(39 * DT))
    assert out.state == "tracking" and out.accepted and out.position_sigma_m < sigma_coasting


def test_a_long_dropout_loses_the_track_and_the_next_sighting_starts_a_new_one():
    ball_filter = BallFilter(FilterConfig(lost_after_s=0.5))
    for i in range(10):
        ball_filter.step(i * DT, truth(i * DT))
    outputs = [ball_filter.step(i * DT, None) for i in range(10, 40)]
    first_lost = next(k for k, out in enumerate(outputs) if out.state == "lost")
    assert 0.5 <= first_lost * DT + DT <= 0.5 + 2 * DT   # declared lost right after lost_after_s
    assert all(out.position_m is None for out in outputs[first_lost:])
    elsewhere = np.array([0.4, 0.1])
    out = ball_filter.step(40 * DT, elsewhere)
    assert out.state == "tracking" and np.allclose(out.position_m, elsewhere) and np.allclose(out.velocity_m_s, 0)


def test_outliers_are_gated_and_a_ball_moved_by_hand_restarts_the_track():
    ball_filter = BallFilter(FilterConfig(restart_after_outliers=3))
    for i in range(30):
        ball_filter.step(i * DT, truth(i * DT))
    out = ball_filter.step(30 * DT, truth(30 * DT) + [0.08, 0.0])   # a wrong detection, 8 cm off
    assert out.outlier and not out.accepted and out.state == "coasting"
    assert np.linalg.norm(out.position_m - truth(30 * DT)) < 0.002
    out = ball_filter.step(31 * DT, truth(31 * DT))
    assert out.accepted and ball_filter.outliers == 1
    moved = np.array([0.45, 0.05])
    outs = [ball_filter.step((32 + k) * DT, moved) for k in range(3)]
    assert [o.outlier for o in outs] == [True, True, True]
    assert [o.accepted for o in outs] == [False, False, True]   # third consistent sighting: restart there
    assert np.allclose(outs[-1].position_m, moved)


def test_filter_refuses_time_going_backwards_and_bad_config():
    ball_filter = BallFilter()
    ball_filter.step(1.0, [0.1, 0.1])
    with pytest.raises(ValueError, match="time went backwards"):
        ball_filter.step(0.5, [0.1, 0.1])
    with pytest.raises(ValueError, match="lost_after_s must be > 0"):
        FilterConfig(lost_after_s=0)


def test_tracker_on_rendered_frames_ball_hidden_then_back():
    scene = load_scene(SCENES / "lattice_11x15_ball.yaml")
    synthetic = SyntheticCamera(scene, bench_camera(scene, 0))
    tracker = BallTracker(scene, calibrate(synthetic.render(None), scene))
    hidden = range(12, 18)   # 0.2 s: e.g. a hand over the ball
    states, errors = [], []
    for i in range(30):
        t = i * DT
        image = synthetic.render(None if i in hidden else truth(t), Imaging(noise_sigma=3, seed=i))
        result = tracker.process(image, time_s=t)
        assert result.found == (i not in hidden)
        states.append(result.track.state)
        errors.append(np.linalg.norm(result.track.position_m - truth(t)))
    assert states[:12] == ["tracking"] * 12 and states[12:18] == ["coasting"] * 6 and states[18:] == ["tracking"] * 12
    assert max(errors[12:18]) < 0.004 and max(errors[20:]) < 0.0015
    assert np.linalg.norm(result.track.velocity_m_s - VELOCITY) < 0.02
