"""A pinhole camera with OpenCV's lens distortion, placed in the lattice frame.

World = the ``rads_lattice`` frame (origin at a lattice corner, x along columns,
y along rows, z up), in metres.  ``rotation`` maps world to camera coordinates
(OpenCV's camera frame: x right, y down, z forward): ``p_cam = rotation @ p_world
+ translation_m``.  Pixels are OpenCV pixels (the centre of the top-left pixel is
(0, 0)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from rads_model.scene import Camera, Intrinsics, Scene
from rads_model.surface import cell_centres_m


def camera_matrix(intrinsics: Intrinsics) -> np.ndarray:
    return np.array([[intrinsics.fx_px, 0.0, intrinsics.cx_px],
                     [0.0, intrinsics.fy_px, intrinsics.cy_px],
                     [0.0, 0.0, 1.0]])


def intrinsics_from_fov(width_px: int, height_px: int, fov_deg: float) -> Intrinsics:
    """Square pixels, principal point at the image centre, no distortion, ``fov_deg`` across the width."""
    focal_px = (width_px / 2) / math.tan(math.radians(fov_deg) / 2)
    return Intrinsics(fx_px=focal_px, fy_px=focal_px, cx_px=(width_px - 1) / 2, cy_px=(height_px - 1) / 2)


def scene_intrinsics(camera: Camera) -> tuple[Intrinsics, str]:
    """The scene's intrinsics, or the ones its ``fov_deg`` implies; with where they came from."""
    if camera.intrinsics is not None:
        return camera.intrinsics, "scene intrinsics"
    return intrinsics_from_fov(camera.width_px, camera.height_px, camera.fov_deg), f"fov_deg {camera.fov_deg:g}"


@dataclass(frozen=True)
class PinholeCamera:
    """Intrinsics, distortion and pose of one camera; projects world points and back-projects pixels."""

    matrix: np.ndarray                      # 3x3 camera matrix, px
    distortion: np.ndarray                  # (5,) k1, k2, p1, p2, k3
    rotation: np.ndarray                    # 3x3, world -> camera
    translation_m: np.ndarray               # (3,), world -> camera
    width_px: int
    height_px: int
    _rvec: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        for name in ("matrix", "distortion", "rotation", "translation_m"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=float))
        object.__setattr__(self, "_rvec", cv2.Rodrigues(self.rotation)[0])

    @property
    def centre_m(self) -> np.ndarray:
        """Optical centre in the world frame, metres."""
        return -self.rotation.T @ self.translation_m

    @property
    def optical_axis(self) -> np.ndarray:
        """Unit viewing direction in the world frame."""
        return self.rotation[2]

    @property
    def focal_px(self) -> float:
        return float(math.sqrt(self.matrix[0, 0] * self.matrix[1, 1]))

    @property
    def has_distortion(self) -> bool:
        return bool(np.any(self.distortion != 0))

    @property
    def tilt_deg(self) -> float:
        """Angle between the optical axis and straight down."""
        return math.degrees(math.acos(float(np.clip(-self.optical_axis[2], -1.0, 1.0))))

    def without_distortion(self) -> "PinholeCamera":
        return replace(self, distortion=np.zeros(5))

    def project(self, points_m: np.ndarray) -> np.ndarray:
        """(N, 3) world points -> (N, 2) pixels, with the lens distortion."""
        points = np.asarray(points_m, dtype=float).reshape(-1, 1, 3)
        pixels, _ = cv2.projectPoints(points, self._rvec, self.translation_m, self.matrix, self.distortion)
        return pixels.reshape(-1, 2)

    def camera_coordinates(self, points_m: np.ndarray) -> np.ndarray:
        return np.asarray(points_m, dtype=float).reshape(-1, 3) @ self.rotation.T + self.translation_m

    def rays_camera(self, pixels: np.ndarray) -> np.ndarray:
        """(N, 2) pixels -> (N, 3) unit ray directions in the camera frame (distortion removed)."""
        pixels = np.asarray(pixels, dtype=np.float64).reshape(-1, 1, 2)
        if self.has_distortion:
            normalized = cv2.undistortPoints(pixels, self.matrix, self.distortion).reshape(-1, 2)
        else:
            k = self.matrix
            normalized = np.empty((pixels.shape[0], 2))
            normalized[:, 1] = (pixels[:, 0, 1] - k[1, 2]) / k[1, 1]
            normalized[:, 0] = (pixels[:, 0, 0] - k[0, 2] - k[0, 1] * normalized[:, 1]) / k[0, 0]
        rays = np.column_stack([normalized, np.ones(len(normalized))])
        return rays / np.linalg.norm(rays, axis=1, keepdims=True)

    def rays_world(self, pixels: np.ndarray) -> np.ndarray:
        """(N, 2) pixels -> (N, 3) unit ray directions in the world frame."""
        return self.rays_camera(pixels) @ self.rotation

    def plane_homography(self) -> np.ndarray:
        """3x3 homography from the world plane z = 0 (metres) to undistorted pixels."""
        h = self.matrix @ np.column_stack([self.rotation[:, 0], self.rotation[:, 1], self.translation_m])
        return h / h[2, 2]


def look_at(eye_m, target_m, image_up=(0.0, 1.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """(rotation, translation) of a camera at ``eye_m`` looking at ``target_m``, ``image_up`` up in the image."""
    eye, target, up = (np.asarray(v, dtype=float) for v in (eye_m, target_m, image_up))
    forward = target - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(-up, forward)
    if np.linalg.norm(right) < 1e-9:
        raise ValueError("look_at: image_up is parallel to the viewing direction")
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    rotation = np.vstack([right, down, forward])
    return rotation, -rotation @ eye


def lattice_centre_m(scene: Scene) -> np.ndarray:
    """Centre of the lattice frame (the layout at the initial cell angle) on z = 0, metres."""
    centres = cell_centres_m(scene, np.full((scene.lattice.rows, scene.lattice.cols), scene.cell.initial_angle_rad))
    return np.array([(centres[..., 0].min() + centres[..., 0].max()) / 2,
                     (centres[..., 1].min() + centres[..., 1].max()) / 2, 0.0])


def bench_camera(scene: Scene, tilt_deg: float = 0.0, azimuth_deg: float = 270.0,
                 intrinsics: Intrinsics | None = None) -> PinholeCamera:
    """The scene's camera looking at the lattice centre from ``camera.height_mm`` away.

    ``tilt_deg`` leans it from straight down; ``azimuth_deg`` is the direction (from +x towards +y)
    the camera moves to as it tilts (270: towards -y, looking along +y, the lattice's short side).
    Intrinsics: the given ones, else the scene's, else from ``fov_deg``.
    """
    if scene.camera is None:
        raise ValueError(f"scene {scene.name!r} has no camera section")
    if intrinsics is None:
        intrinsics, _ = scene_intrinsics(scene.camera)
    distance = scene.camera.height_mm * 1e-3
    tilt, azimuth = math.radians(tilt_deg), math.radians(azimuth_deg)
    target = lattice_centre_m(scene)
    eye = target + distance * np.array([math.sin(tilt) * math.cos(azimuth), math.sin(tilt) * math.sin(azimuth),
                                        math.cos(tilt)])
    rotation, translation = look_at(eye, target)
    return PinholeCamera(camera_matrix(intrinsics), np.asarray(intrinsics.distortion, dtype=float), rotation,
                         translation, scene.camera.width_px, scene.camera.height_px)
