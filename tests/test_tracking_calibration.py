"""Calibration to the lattice frame from rendered marker images; the scene's camera and ball sections."""

import dataclasses
import math

import cv2
import numpy as np
import pytest

from conftest import SCENES
from rads_model.scene import SceneError, load_scene, parse_scene
from rads_tracking.calibration import (CalibrationError, MissingMarkersError, calibrate, load_calibration,
                                       marker_corners_m, save_calibration)
from rads_tracking.camera_model import bench_camera, intrinsics_from_fov
from rads_tracking.renderer import SyntheticCamera, Imaging

BENCH = load_scene(SCENES / "lattice_11x15_ball.yaml")
WITH_INTRINSICS = dataclasses.replace(BENCH, camera=dataclasses.replace(
    BENCH.camera, intrinsics=intrinsics_from_fov(640, 480, 60.0)))


def rotation_error_deg(a, b):
    return math.degrees(math.acos(np.clip((np.trace(a @ b.T) - 1) / 2, -1, 1)))


@pytest.mark.parametrize("scene, tilt_deg", [(BENCH, 0), (BENCH, 20), (WITH_INTRINSICS, 0), (WITH_INTRINSICS, 20)],
                         ids=["homography-straight", "homography-tilted", "pnp-straight", "pnp-tilted"])
def test_calibration_recovers_the_rendered_camera_pose(scene, tilt_deg):
    truth = bench_camera(scene, tilt_deg)
    image = SyntheticCamera(scene, truth).render(None, Imaging(noise_sigma=3, seed=4))
    calibration = calibrate(image, scene)
    assert calibration.markers_used == (0, 1, 2, 3)
    assert np.linalg.norm(calibration.camera.centre_m - truth.centre_m) < 0.002
    assert rotation_error_deg(calibration.camera.rotation, truth.rotation) < 0.1
    assert calibration.camera.tilt_deg == pytest.approx(tilt_deg, abs=0.1)
    assert calibration.camera_height_m == pytest.approx(0.7 * math.cos(math.radians(tilt_deg)), abs=0.002)
    assert calibration.reprojection_error_px < 1.0
    # the image -> plane map puts known plane points where they are
    plane = np.array([[0.0, 0.0, 0.0], [0.568, 0.416, 0.0], [0.3, 0.1, 0.0]])
    mapped = calibration.plane_points_m(truth.project(plane))
    assert np.abs(mapped - plane[:, :2]).max() < 0.001


def test_rendered_markers_sit_where_the_pinhole_formula_puts_them():
    """Camera model and renderer against the pinhole formula by hand: u = cx + f X / Z."""
    truth = bench_camera(WITH_INTRINSICS, 0)
    f = 320 / math.tan(math.radians(30))
    marker = marker_corners_m(BENCH.camera.markers, 1)  # corners in the lattice frame
    centre = np.array([15 * 0.037857142857 / 2, 11 * 0.037857142857 / 2])  # pitch at 30 deg cells
    # seen from straight above with image x = lattice x and image y = -lattice y
    expected = np.column_stack([319.5 + f * (marker[:, 0] - centre[0]) / 0.7,
                                239.5 - f * (marker[:, 1] - centre[1]) / 0.7])
    assert np.abs(truth.project(marker) - expected).max() < 1e-6
    image = SyntheticCamera(WITH_INTRINSICS, truth).render(None)
    detector = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50))
    corners, ids, _ = detector.detectMarkers(image)
    found = dict(zip(ids.ravel().tolist(), corners))
    assert np.abs(found[1].reshape(4, 2) - expected).max() < 1.0


def test_missing_markers_are_named():
    image = SyntheticCamera(BENCH, bench_camera(BENCH, 0)).render(None)
    hidden = image.copy()
    hidden[:130, 500:] = 200   # marker 1 (top right) and
    hidden[380:, 500:] = 200   # marker 2 (bottom right) painted over
    with pytest.raises(MissingMarkersError) as info:
        calibrate(hidden, BENCH)
    assert info.value.missing == [1, 2] and info.value.found == [0, 3]
    assert "missing marker ids: 1, 2" in str(info.value)
    assert calibrate(hidden, BENCH, min_markers=2).markers_used == (0, 3)


def test_calibration_refuses_a_frame_of_another_size_and_a_scene_without_markers():
    image = SyntheticCamera(BENCH, bench_camera(BENCH, 0)).render(None)
    with pytest.raises(CalibrationError, match="image is 320x240 px, the scene's camera is 640x480"):
        calibrate(cv2.resize(image, (320, 240)), BENCH)
    bare = dataclasses.replace(BENCH, camera=dataclasses.replace(BENCH.camera, markers=None))
    with pytest.raises(CalibrationError, match="no camera.markers section"):
        calibrate(image, bare)


def test_calibration_file_round_trip_and_errors(tmp_path):
    calibration = calibrate(SyntheticCamera(BENCH, bench_camera(BENCH, 20)).render(None), BENCH)
    path = tmp_path / "CAL.yaml"
    save_calibration(calibration, path)
    loaded = load_calibration(path)
    assert loaded.method == calibration.method and loaded.markers_used == calibration.markers_used
    assert np.allclose(loaded.camera.centre_m, calibration.camera.centre_m, atol=1e-9)
    assert np.allclose(loaded.image_to_plane_m, calibration.image_to_plane_m, rtol=1e-9)
    text = path.read_text()
    assert "camera_position_mm" in text and text.startswith("# Camera calibration")
    for broken, message in [
        (text.replace("method: homography", "method: guess"), "method: must be 'pnp' or 'homography'"),
        (text.replace("camera_matrix_px:", "camera_matrix_pixels:"), "camera_matrix_px: required field is missing"),
        (text.replace("format: rads-calibration-1", "format: other"), "not a rads calibration file"),
        ("camera: [1, 2", "invalid YAML"),
    ]:
        path.write_text(broken)
        with pytest.raises(CalibrationError, match=message) as info:
            load_calibration(path)
        assert str(path) in str(info.value)
    with pytest.raises(CalibrationError, match="cannot read"):
        load_calibration(tmp_path / "missing.yaml")


MINIMAL = """
name: tiny
lattice: {rows: 2, cols: 3}
cell: {side_mm: 35, thickness_mm: 6, backlash_mm: 3.5}
ball: {radius_mm: 30, mass_g: 8, initial_xy_mm: [50, 30], color_hsv: {low: [170, 100, 40], high: [8, 255, 255]}}
camera:
  intrinsics: {fx_px: 550, fy_px: 551, cx_px: 320, cy_px: 240, distortion: [-0.1, 0.01, 0, 0, 0]}
  markers: {dictionary: DICT_4X4_50, size_mm: 30, centres_mm: {0: [-40, -40], 3: [165, 110]}}
"""


def test_camera_and_ball_sections_parse():
    scene = parse_scene(MINIMAL)
    assert scene.ball.color_hsv.wraps_hue and scene.ball.color_hsv.low == (170, 100, 40)
    assert scene.camera.intrinsics.fy_px == 551.0 and scene.camera.intrinsics.distortion[0] == -0.1
    assert scene.camera.markers.centres_mm == ((0, -40.0, -40.0), (3, 165.0, 110.0))
    assert scene.camera.markers.centre_mm(3) == (165.0, 110.0) and scene.camera.fov_deg == 60.0


@pytest.mark.parametrize("replace, extra, field, reason", [
    ("low: [170, 100, 40]", "low: [190, 100, 40]", "ball.color_hsv.low", "hue must lie in [0, 179]"),
    ("low: [170, 100, 40]", "low: [170, 300, 40]", "ball.color_hsv.low", "saturation and value"),
    ("low: [170, 100, 40]", "low: [170, 100]", "ball.color_hsv.low", "list of 3 items"),
    ("fx_px: 550", "fx_px: -5", "camera.intrinsics.fx_px", "must be > 0"),
    ("cx_px: 320", "cx_px: 900", "camera.intrinsics", "outside the 640x480 image"),
    ("distortion: [-0.1, 0.01, 0, 0, 0]", "distortion: [-0.1]", "camera.intrinsics.distortion", "list of 5"),
    ("DICT_4X4_50", "DICT_9X9_50", "camera.markers.dictionary", "must be one of"),
    ("size_mm: 30", "size_mm: 0", "camera.markers.size_mm", "must be > 0"),
    ("3: [165, 110]", "77: [165, 110]", "camera.markers.centres_mm", "marker id 77 is not in DICT_4X4_50"),
    ("3: [165, 110]", "3: [165]", "camera.markers.centres_mm.3", "[x_mm, y_mm]"),
    ("3: [165, 110]", "x: [165, 110]", "camera.markers.centres_mm.x", "marker ids must be integers"),
    ("{0: [-40, -40], 3: [165, 110]}", "[[0, -40, -40]]", "camera.markers.centres_mm", "must be a mapping"),
])
def test_invalid_camera_and_ball_sections_name_the_field(tmp_path, replace, extra, field, reason):
    assert replace in MINIMAL
    path = tmp_path / "bad.yaml"
    path.write_text(MINIMAL.replace(replace, extra, 1))
    with pytest.raises(SceneError) as info:
        load_scene(path)
    assert info.value.field == field
    assert reason in info.value.reason
    assert str(info.value).startswith(f"{path}: {field}: ")
