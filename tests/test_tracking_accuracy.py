"""Ball tracking accuracy on rendered frames with known ball positions (the CLI's code path).

Each camera is calibrated from a rendered image of its markers, the calibration goes through
its YAML file, and the tracker locates the ball in frames rendered at random known positions
on the 11x15 bench at 640x480.  Targets: median error <= 1 mm, 95th percentile <= 3 mm.
"""

import dataclasses

import cv2
import numpy as np
import pytest

from conftest import SCENES
from rads_model.scene import HsvRange, Intrinsics, load_scene
from rads_tracking.calibration import calibrate, load_calibration, save_calibration
from rads_tracking.camera_model import bench_camera, intrinsics_from_fov, lattice_centre_m
from rads_tracking.detector import BallDetector, DetectorConfig
from rads_tracking.renderer import SyntheticCamera, Imaging
from rads_tracking.surface_heights import SurfaceHeights
from rads_tracking.tracker import BallTracker

BENCH = load_scene(SCENES / "lattice_11x15_ball.yaml")
FRAMES = 30
#: ball centres on the lattice (568 x 416 mm), a ball radius from its sides
LOW, HIGH = np.array([0.03, 0.03]), np.array([0.538, 0.386])


def with_intrinsics(scene, intrinsics):
    return dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, intrinsics=intrinsics))


FOV_INTRINSICS = intrinsics_from_fov(640, 480, 60.0)
DISTORTED = Intrinsics(FOV_INTRINSICS.fx_px * 1.01, FOV_INTRINSICS.fy_px, 322.0, 236.5,
                       (-0.22, 0.06, 0.0008, -0.0005, 0.0))
SCENES_BY_NAME = {
    "homography": BENCH,                                    # the shipped scene: no intrinsics
    "pnp": with_intrinsics(BENCH, FOV_INTRINSICS),
    "pnp_distorted": with_intrinsics(BENCH, DISTORTED),
}


def calibrated(tmp_path_factory, scene, tilt_deg):
    camera = bench_camera(scene, tilt_deg)
    synthetic = SyntheticCamera(scene, camera)
    calibration = calibrate(synthetic.render(None, Imaging(noise_sigma=2, seed=99)), scene)
    path = tmp_path_factory.mktemp("cal") / "CAL.yaml"
    save_calibration(calibration, path)
    return synthetic, load_calibration(path)


def errors_mm(tracker, synthetic, imaging, seed, frames=FRAMES, surface=None):
    rng = np.random.default_rng(seed)
    errors = []
    for i in range(frames):
        xy = rng.uniform(LOW, HIGH)
        image = synthetic.render(xy, dataclasses.replace(imaging, seed=seed * 1000 + i), surface)
        _, fix = tracker.locate(image)
        assert fix is not None, f"ball at {xy * 1e3} mm not found"
        errors.append(np.linalg.norm(fix.position_m[:2] - xy) * 1e3)
    return np.array(errors)


CONDITIONS = {
    "noise": Imaging(noise_sigma=6),
    "blur": Imaging(blur_px=12, blur_direction_deg=30, noise_sigma=2),
    "dim": Imaging(gain=0.5, noise_sigma=3),
    "bright_uneven": Imaging(gain=1.4, gain_gradient=0.3, noise_sigma=3),
}


@pytest.mark.parametrize("tilt_deg", [0, 20])
@pytest.mark.parametrize("method", ["homography", "pnp", "pnp_distorted"])
def test_position_error_within_targets(tmp_path_factory, method, tilt_deg):
    scene = SCENES_BY_NAME[method]
    synthetic, calibration = calibrated(tmp_path_factory, scene, tilt_deg)
    assert calibration.method == method.split("_")[0]
    tracker = BallTracker(scene, calibration)
    conditions = CONDITIONS if method != "pnp_distorted" else {"noise": CONDITIONS["noise"]}
    for seed, (name, imaging) in enumerate(conditions.items()):
        errors = errors_mm(tracker, synthetic, imaging, seed + 10 * tilt_deg)
        assert np.median(errors) <= 1.0, f"{method} tilt {tilt_deg} {name}: median {np.median(errors):.2f} mm"
        assert np.percentile(errors, 95) <= 3.0, f"{method} tilt {tilt_deg} {name}: p95 {np.percentile(errors, 95):.2f}"


def test_parallax_correction_is_what_makes_it_accurate(tmp_path_factory):
    """The uncorrected skin point is off by radius x distance from the nadir / height; the centre is not."""
    synthetic, calibration = calibrated(tmp_path_factory, SCENES_BY_NAME["pnp"], 0)
    tracker = BallTracker(SCENES_BY_NAME["pnp"], calibration)
    camera = synthetic.camera
    corner = np.array([0.04, 0.04])
    _, fix = tracker.locate(synthetic.render(corner))
    # similar triangles: the viewing ray through the centre (at height R) meets z = 0 farther out
    nadir = camera.centre_m[:2]
    expected_offset = (corner - nadir) * BENCH.ball.radius_m / (camera.centre_m[2] - BENCH.ball.radius_m)
    assert np.linalg.norm(fix.plane_point_m[:2] - (corner + expected_offset)) * 1e3 < 1.0
    assert fix.parallax_m * 1e3 == pytest.approx(np.linalg.norm(expected_offset) * 1e3, abs=1.0)
    assert fix.parallax_m > 0.010
    assert np.linalg.norm(fix.position_m[:2] - corner) * 1e3 < 1.0


def test_no_ball_no_detection(tmp_path_factory):
    synthetic, calibration = calibrated(tmp_path_factory, BENCH, 0)
    tracker = BallTracker(BENCH, calibration)
    for i, imaging in enumerate([Imaging(), Imaging(noise_sigma=8), Imaging(gain=1.6, gain_gradient=0.4),
                                 Imaging(gain=0.4, noise_sigma=5), Imaging(noise_sigma=4, blur_px=20)]):
        image = synthetic.render(None, dataclasses.replace(imaging, seed=i))
        assert tracker.process(image, time_s=i / 30).found is False
    # orange things that are not the ball: a square, a disc far too small, a thin streak
    image = synthetic.render(None, Imaging(noise_sigma=3, seed=7))
    orange = (25, 115, 235)
    cv2.rectangle(image, (100, 100), (150, 150), orange, -1)
    cv2.circle(image, (400, 300), 6, orange, -1)
    cv2.line(image, (300, 50), (500, 60), orange, 5)
    detection, fix = tracker.locate(image)
    assert detection is None and fix is None
    assert tracker.detector.rejected >= 2


def test_ball_among_orange_clutter_is_still_found(tmp_path_factory):
    synthetic, calibration = calibrated(tmp_path_factory, BENCH, 0)
    tracker = BallTracker(BENCH, calibration)
    xy = np.array([0.3, 0.2])
    image = synthetic.render(xy, Imaging(noise_sigma=3, seed=3))
    cv2.rectangle(image, (60, 60), (110, 110), (25, 115, 235), -1)
    _, fix = tracker.locate(image)
    assert np.linalg.norm(fix.position_m[:2] - xy) * 1e3 < 1.0


@pytest.mark.parametrize("y_mm", [-80.0, -70.0, 485.0])
def test_ball_partly_outside_the_frame(tmp_path_factory, y_mm):
    """Balls on the frame board cut by the image's top or bottom edge (10 to 45 % of the outline hidden)."""
    synthetic, calibration = calibrated(tmp_path_factory, SCENES_BY_NAME["pnp"], 0)
    tracker = BallTracker(SCENES_BY_NAME["pnp"], calibration)
    xy = np.array([0.2, y_mm * 1e-3])
    detection, fix = tracker.locate(synthetic.render(xy, Imaging(noise_sigma=3, seed=1)))
    assert detection.clipped
    assert np.linalg.norm(fix.position_m[:2] - xy) * 1e3 < 2.0


def test_red_ball_with_hue_wrapping_through_zero(tmp_path_factory):
    red = HsvRange(low=(170, 100, 25), high=(8, 255, 255))
    scene = dataclasses.replace(BENCH, ball=dataclasses.replace(BENCH.ball, color_hsv=red))
    detector = BallDetector(DetectorConfig(color_hsv=red))
    probe = np.zeros((1, 4, 3), np.uint8)
    probe[0] = cv2.cvtColor(np.array([[[175, 200, 200], [3, 200, 200], [90, 200, 200], [12, 200, 200]]], np.uint8),
                            cv2.COLOR_HSV2BGR)[0]
    assert (detector.mask(probe)[0] > 0).tolist() == [True, True, False, False]
    synthetic, calibration = calibrated(tmp_path_factory, scene, 0)
    tracker = BallTracker(scene, calibration)
    for i, xy in enumerate([(0.1, 0.1), (0.3, 0.25), (0.5, 0.35)]):
        # BGR (36, 30, 225): hue about 179, so noise scatters its pixels on both sides of 0
        image = synthetic.render(xy, Imaging(noise_sigma=4, ball_bgr=(36, 30, 225), seed=i))
        hue = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)[..., 0]
        _, fix = tracker.locate(image)
        assert np.linalg.norm(fix.position_m[:2] - np.array(xy)) * 1e3 < 1.0
    assert (hue < 5).sum() > 50 and (hue > 175).sum() > 50  # the wrap mattered


def test_ball_of_unknown_colour_by_background_model(tmp_path_factory):
    scene = dataclasses.replace(BENCH, ball=dataclasses.replace(BENCH.ball, color_hsv=None))
    synthetic, calibration = calibrated(tmp_path_factory, scene, 0)
    tracker = BallTracker(scene, calibration)
    assert tracker.detector.uses_background_model
    for i in range(40):
        tracker.detector.learn_background(synthetic.render(None, Imaging(noise_sigma=3, seed=100 + i)))
    errors = []
    for i, xy in enumerate(np.random.default_rng(5).uniform(LOW, HIGH, size=(8, 2))):
        image = synthetic.render(xy, Imaging(noise_sigma=3, ball_bgr=(200, 120, 60), seed=i))  # a blue ball
        _, fix = tracker.locate(image)
        errors.append(np.linalg.norm(fix.position_m[:2] - xy) * 1e3)
    assert np.median(errors) < 1.5 and max(errors) < 3.0


def test_ball_on_a_sunken_skin(tmp_path_factory):
    """With the skin heights given the tracker intersects at skin + radius; assuming it flat is worse."""
    scene = SCENES_BY_NAME["pnp"]
    synthetic, calibration = calibrated(tmp_path_factory, scene, 20)
    centres = synthetic.flat_centres_m.copy()
    middle = lattice_centre_m(scene)[:2]
    centres[..., 2] = -0.04 * np.exp(-np.sum((centres[..., :2] - middle) ** 2, axis=-1) / 0.15 ** 2)
    informed = BallTracker(scene, calibration, surface=SurfaceHeights(centres))
    naive = BallTracker(scene, calibration)
    rng = np.random.default_rng(8)
    good, bad = [], []
    for i in range(10):
        xy = rng.uniform(LOW + 0.1, HIGH - 0.1)
        image = synthetic.render(xy, Imaging(noise_sigma=3, seed=i), surface_centres_m=centres)
        good.append(np.linalg.norm(informed.locate(image)[1].position_m[:2] - xy) * 1e3)
        bad.append(np.linalg.norm(naive.locate(image)[1].position_m[:2] - xy) * 1e3)
    assert np.median(good) < 1.0 and max(good) < 3.0
    assert np.median(bad) > 3 * np.median(good)


def test_frames_of_another_size_are_refused(tmp_path_factory):
    synthetic, calibration = calibrated(tmp_path_factory, BENCH, 0)
    tracker = BallTracker(BENCH, calibration)
    with pytest.raises(ValueError, match="frame is 320x240 px, the calibration is for 640x480"):
        tracker.locate(np.zeros((240, 320, 3), np.uint8))
