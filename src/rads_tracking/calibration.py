"""Camera calibration to the lattice frame from ArUco markers at known positions on the frame (z = 0).

Two methods:

- ``pnp`` (the scene gives ``camera.intrinsics``): the camera pose by ``cv2.solvePnP`` on all
  marker corners (IPPE for the planar start, Levenberg-Marquardt polish), lens distortion
  included.  The ball's position then comes from its outline's cone of rays (exact perspective).
- ``homography`` (no intrinsics): the plane homography image -> lattice plane fitted to the
  corners maps the ball's image centre onto the plane; the camera's pose, needed only for the
  parallax correction and the expected ball size, comes from solvePnP with intrinsics assumed
  from ``camera.fov_deg`` (square pixels, centred principal point, no distortion): approximate.

Saved and loaded as YAML in millimetres (``save_calibration`` / ``load_calibration``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
import yaml

from rads_model.scene import Markers, Scene

from .camera_model import PinholeCamera, camera_matrix, scene_intrinsics

Method = Literal["pnp", "homography"]
MIN_MARKERS = 3
FORMAT = "rads-calibration-1"


class CalibrationError(ValueError):
    """A calibration that cannot be made or read; the message says why."""


class MissingMarkersError(CalibrationError):
    """Fewer markers found in the image than the calibration needs."""

    def __init__(self, found: list[int], missing: list[int], needed: int):
        self.found, self.missing, self.needed = found, missing, needed
        super().__init__(f"found {len(found)} of the scene's markers ({_ids(found)}), need at least {needed}; "
                         f"missing marker ids: {_ids(missing)}")


def _ids(ids) -> str:
    return ", ".join(str(i) for i in ids) or "none"


@dataclass(frozen=True)
class MarkerObservation:
    ids: np.ndarray          # (M,) marker ids, ascending
    corners_px: np.ndarray   # (M, 4, 2) image corners in ArUco order (top-left, top-right, bottom-right, bottom-left)


@dataclass(frozen=True)
class Calibration:
    method: Method
    camera: PinholeCamera
    image_to_plane_m: np.ndarray      # 3x3: image px -> lattice plane z = 0, metres
    intrinsics_source: str
    markers_used: tuple[int, ...]
    reprojection_error_px: float      # rms over the marker corners used
    scene_name: str = "-"

    @property
    def camera_height_m(self) -> float:
        return float(self.camera.centre_m[2])

    def plane_points_m(self, pixels) -> np.ndarray:
        """(N, 2) image px -> (N, 2) points on the lattice plane z = 0 through the image homography."""
        mapped = cv2.perspectiveTransform(np.asarray(pixels, dtype=np.float64).reshape(-1, 1, 2),
                                          self.image_to_plane_m)
        return mapped.reshape(-1, 2)

    def describe(self) -> str:
        return {"pnp": "solvePnP on the marker corners with the scene's intrinsics",
                "homography": f"plane homography; no camera.intrinsics, so the pose for the parallax correction "
                              f"uses intrinsics from {self.intrinsics_source} (approximate)"}[self.method]


def marker_corners_m(markers: Markers, marker_id: int) -> np.ndarray:
    """(4, 3) lattice-frame corners of a marker in ArUco order; the marker reads upright from above (y up)."""
    x, y = (v * 1e-3 for v in markers.centre_mm(marker_id))
    half = markers.size_mm * 1e-3 / 2
    return np.array([[x - half, y + half, 0.0], [x + half, y + half, 0.0],
                     [x + half, y - half, 0.0], [x - half, y - half, 0.0]])


def marker_detector(markers: Markers) -> cv2.aruco.ArucoDetector:
    parameters = cv2.aruco.DetectorParameters()
    parameters.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    parameters.cornerRefinementWinSize = 4
    parameters.cornerRefinementMinAccuracy = 0.01
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, markers.dictionary))
    return cv2.aruco.ArucoDetector(dictionary, parameters)


def detect_markers(image: np.ndarray, markers: Markers) -> MarkerObservation:
    """The scene's markers found in ``image`` (ids not in the scene are ignored)."""
    corners, ids, _ = marker_detector(markers).detectMarkers(image)
    known = set(markers.ids)
    found = {}
    if ids is not None:
        for marker_id, quad in zip(ids.ravel().tolist(), corners):
            if marker_id in known and marker_id not in found:  # a duplicate id: keep the first
                found[marker_id] = quad.reshape(4, 2).astype(np.float64)
    order = sorted(found)
    return MarkerObservation(np.array(order, dtype=int),
                             np.array([found[i] for i in order]).reshape(-1, 4, 2))


def calibrate(image: np.ndarray, scene: Scene, min_markers: int = MIN_MARKERS) -> Calibration:
    """Calibrate the scene's camera from one image of its markers."""
    camera_section = scene.camera
    if camera_section is None or camera_section.markers is None:
        raise CalibrationError(f"scene {scene.name!r} has no camera.markers section: nothing to calibrate on")
    markers = camera_section.markers
    height, width = image.shape[:2]
    if (width, height) != (camera_section.width_px, camera_section.height_px):
        raise CalibrationError(f"image is {width}x{height} px, the scene's camera is "
                               f"{camera_section.width_px}x{camera_section.height_px}")
    observation = detect_markers(image, markers)
    found = observation.ids.tolist()
    if len(found) < min_markers:
        raise MissingMarkersError(found, [i for i in markers.ids if i not in found], min_markers)
    world = np.concatenate([marker_corners_m(markers, i) for i in found])
    pixels = observation.corners_px.reshape(-1, 2)
    intrinsics, source = scene_intrinsics(camera_section)
    matrix = camera_matrix(intrinsics)
    method: Method = "pnp" if camera_section.intrinsics is not None else "homography"
    distortion = np.asarray(intrinsics.distortion, dtype=float) if method == "pnp" else np.zeros(5)
    rotation, translation = _solve_pose(world, pixels, matrix, distortion)
    camera = PinholeCamera(matrix, distortion, rotation, translation, width, height)
    if method == "pnp":
        if camera.centre_m[2] <= 0:
            raise CalibrationError("the solved camera is below the lattice plane: marker positions or ids are wrong")
        image_to_plane = np.linalg.inv(camera.plane_homography())
        error = _rms(camera.project(world) - pixels)
    else:
        image_to_plane, _ = cv2.findHomography(pixels, world[:, :2], 0)
        if image_to_plane is None:
            raise CalibrationError("the marker corners do not determine a plane homography")
        mapped = cv2.perspectiveTransform(world[:, :2].reshape(-1, 1, 2), np.linalg.inv(image_to_plane))
        error = _rms(mapped.reshape(-1, 2) - pixels)
    return Calibration(method, camera, image_to_plane / image_to_plane[2, 2], source, tuple(found), error,
                       scene.name)


def _rms(residuals: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(residuals ** 2, axis=1))))


def _solve_pose(world: np.ndarray, pixels: np.ndarray, matrix: np.ndarray, distortion: np.ndarray):
    ok, rvec, tvec = cv2.solvePnP(world, pixels, matrix, distortion, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        raise CalibrationError("solvePnP found no camera pose for the marker corners")
    rvec, tvec = cv2.solvePnPRefineLM(world, pixels, matrix, distortion, rvec, tvec)
    return cv2.Rodrigues(rvec)[0], tvec.ravel()


# --- file format ----------------------------------------------------------------------------------------------

def save_calibration(calibration: Calibration, path: str | Path) -> None:
    """Write ``calibration`` as YAML (lengths in mm)."""
    camera = calibration.camera
    to_mm = np.diag([1e3, 1e3, 1.0])
    data = {
        "format": FORMAT,
        "scene": calibration.scene_name,
        "method": calibration.method,
        "intrinsics_source": calibration.intrinsics_source,
        "image_size_px": [camera.width_px, camera.height_px],
        "camera_matrix_px": camera.matrix.tolist(),
        "distortion": camera.distortion.tolist(),
        "rotation_lattice_to_camera": camera.rotation.tolist(),
        "translation_mm": (camera.translation_m * 1e3).tolist(),
        "camera_position_mm": (camera.centre_m * 1e3).tolist(),
        "image_to_plane_mm": (to_mm @ calibration.image_to_plane_m).tolist(),
        "markers_used": list(calibration.markers_used),
        "reprojection_error_px": calibration.reprojection_error_px,
    }
    header = (f"# Camera calibration to the rads_lattice frame, written {time.strftime('%Y-%m-%d %H:%M:%S')}.\n"
              f"# Method: {calibration.describe()}.\n")
    Path(path).write_text(header + yaml.safe_dump(data, sort_keys=False, default_flow_style=None))


def _matrix(data: dict, key: str, shape: tuple[int, ...], source: str) -> np.ndarray:
    if key not in data:
        raise CalibrationError(f"{source}: {key}: required field is missing")
    try:
        value = np.array(data[key], dtype=float)
    except (TypeError, ValueError):
        raise CalibrationError(f"{source}: {key}: must be numbers, got {data[key]!r}"[:200]) from None
    if value.shape != shape:
        raise CalibrationError(f"{source}: {key}: must have shape {list(shape)}, got {list(value.shape)}")
    if not np.all(np.isfinite(value)):
        raise CalibrationError(f"{source}: {key}: must be finite")
    return value


def load_calibration(path: str | Path) -> Calibration:
    """Read a calibration written by ``save_calibration``; errors name the file and the field."""
    source = str(path)
    try:
        data = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    except OSError as error:
        raise CalibrationError(f"{source}: cannot read: {error.strerror or error}") from None
    except yaml.YAMLError as error:
        raise CalibrationError(f"{source}: invalid YAML: {getattr(error, 'problem', None) or error}") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise CalibrationError(f"{source}: not a rads calibration file (expected format: {FORMAT})")
    method = data.get("method")
    if method not in ("pnp", "homography"):
        raise CalibrationError(f"{source}: method: must be 'pnp' or 'homography', got {method!r}")
    size = _matrix(data, "image_size_px", (2,), source)
    if np.any(size < 1) or np.any(size != np.round(size)):
        raise CalibrationError(f"{source}: image_size_px: must be two positive integers, got {data['image_size_px']}")
    matrix = _matrix(data, "camera_matrix_px", (3, 3), source)
    if matrix[0, 0] <= 0 or matrix[1, 1] <= 0:
        raise CalibrationError(f"{source}: camera_matrix_px: focal lengths must be > 0")
    rotation = _matrix(data, "rotation_lattice_to_camera", (3, 3), source)
    if not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-6) or np.linalg.det(rotation) < 0:
        raise CalibrationError(f"{source}: rotation_lattice_to_camera: must be a rotation matrix")
    translation = _matrix(data, "translation_mm", (3,), source) * 1e-3
    distortion = _matrix(data, "distortion", (5,), source)
    homography = np.diag([1e-3, 1e-3, 1.0]) @ _matrix(data, "image_to_plane_mm", (3, 3), source)
    error = data.get("reprojection_error_px")
    if not isinstance(error, (int, float)) or isinstance(error, bool) or not math.isfinite(error) or error < 0:
        raise CalibrationError(f"{source}: reprojection_error_px: must be a number >= 0, got {error!r}")
    used = data.get("markers_used", [])
    if not isinstance(used, list) or not all(isinstance(i, int) for i in used):
        raise CalibrationError(f"{source}: markers_used: must be a list of marker ids")
    camera = PinholeCamera(matrix, distortion, rotation, translation, int(size[0]), int(size[1]))
    return Calibration(method, camera, homography, str(data.get("intrinsics_source", "-")), tuple(used),
                       float(error), str(data.get("scene", "-")))
