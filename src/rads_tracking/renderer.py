"""Synthetic camera: frames of the bench with a known ball position, the tracker's ground truth.

What is drawn, through a pinhole camera (``camera_model.PinholeCamera``):

- the frame board on z = 0 with the scene's ArUco markers (``cv2.aruco.generateImageMarker``),
  painted once into a texture of the plane and warped into the frame by its homography (board and
  skin are drawn again only when the surface changes: a stream of frames reuses them);
- the lattice skin: one quad per cell, corners midway between cell centres (flat at the
  initial layout unless a surface is given), Lambert-shaded by the quad's normal, far first;
- the ball: a ray-cast sphere centred ``radius`` above the skin under its (x, y), Lambert
  shaded with ambient light, its edge anti-aliased by the exact silhouette cone.

Then, in this order: motion blur of the ball (a line kernel ``blur_px`` long: the ball's image
moves that far during the exposure, centred on the given position), lens distortion (the ideal
image resampled through the camera's distortion), lighting gain (times an optional left-to-right
gradient), Gaussian sensor noise.  Images are BGR uint8.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from rads_model.scene import Scene
from rads_model.surface import cell_centres_m

from .camera_model import PinholeCamera
from .surface_heights import SurfaceHeights

BOARD_BGR = (200, 203, 205)
TABLE_BGR = (70, 80, 90)
SKIN_BGR = (72, 72, 76)
JOINT_BGR = (48, 48, 50)
BALL_BGR = (25, 115, 235)  # orange foam: OpenCV hue about 13
BOARD_MARGIN_M = 0.09


@dataclass(frozen=True)
class Imaging:
    """Image degradations and lighting of one synthetic frame."""

    noise_sigma: float = 0.0          # Gaussian sensor noise, grey levels
    blur_px: float = 0.0              # length of the ball's motion smear, px
    blur_direction_deg: float = 0.0   # image direction of the smear (0: +u, 90: +v)
    gain: float = 1.0                 # lighting gain on the whole image
    gain_gradient: float = 0.0        # gain runs from (1 - g) at the left to (1 + g) at the right
    light_direction: tuple[float, float, float] = (0.3, -0.2, 1.0)  # towards the light, lattice frame
    ambient: float = 0.35             # share of light that is ambient
    ball_bgr: tuple[int, int, int] = BALL_BGR
    seed: int | None = None

    def __post_init__(self):
        if not (self.noise_sigma >= 0 and self.blur_px >= 0 and self.gain > 0 and 0 <= self.gain_gradient < 1
                and 0 <= self.ambient <= 1):
            raise ValueError(f"imaging: noise_sigma >= 0, blur_px >= 0, gain > 0, 0 <= gain_gradient < 1 and "
                             f"0 <= ambient <= 1 required, got {self}")


def cell_corner_grid(centres_m: np.ndarray, pitch_m: float) -> np.ndarray:
    """(rows + 1, cols + 1, 3) cell corners midway between the (rows, cols, 3) centres, extrapolated at the sides."""
    padded = np.asarray(centres_m, dtype=float)
    for axis, step in ((0, np.array([0.0, pitch_m, 0.0])), (1, np.array([pitch_m, 0.0, 0.0]))):
        first = np.take(padded, [0], axis=axis)
        last = np.take(padded, [-1], axis=axis)
        if padded.shape[axis] >= 2:
            before = 2 * first - np.take(padded, [1], axis=axis)
            after = 2 * last - np.take(padded, [-2], axis=axis)
        else:
            before, after = first - step, last + step
        padded = np.concatenate([before, padded, after], axis=axis)
    return (padded[:-1, :-1] + padded[1:, :-1] + padded[:-1, 1:] + padded[1:, 1:]) / 4


def line_kernel(length_px: float, direction_deg: float) -> np.ndarray:
    """Normalized, point-symmetric anti-aliased line kernel (a motion smear of ``length_px``)."""
    size = 2 * int(math.ceil(length_px / 2)) + 3
    kernel = np.zeros((size, size), np.float32)
    centre = (size - 1) / 2
    angle = math.radians(direction_deg)
    dx, dy = math.cos(angle) * length_px / 2, math.sin(angle) * length_px / 2
    scale = 16
    start = (round((centre - dx) * scale), round((centre - dy) * scale))
    end = (round((centre + dx) * scale), round((centre + dy) * scale))
    cv2.line(kernel, start, end, 1.0, 1, cv2.LINE_AA, 4)
    kernel = kernel + kernel[::-1, ::-1]
    return kernel / kernel.sum()


class SyntheticCamera:
    """Renders the bench of ``scene`` as ``camera`` sees it."""

    def __init__(self, scene: Scene, camera: PinholeCamera):
        if scene.ball is None:
            raise ValueError(f"scene {scene.name!r} has no ball section: nothing to render for the tracker")
        self.scene, self.camera = scene, camera
        self.ball_radius_m = scene.ball.radius_m
        initial = np.full((scene.lattice.rows, scene.lattice.cols), scene.cell.initial_angle_rad)
        self.flat_centres_m = cell_centres_m(scene, initial)
        self.pitch_m = float(np.mean(np.diff(self.flat_centres_m[0, :, 0]))) if scene.lattice.cols > 1 \
            else scene.cell.side_m
        self._canvas_matrix, self._canvas_size, self._distortion_maps = self._canvas()
        self._texture, self._texture_to_world = self._board_texture()
        self._flat_cells = self._cell_polygons_world(self.flat_centres_m)
        self._gain_maps: dict[tuple[float, float], np.ndarray] = {}
        self._rng = np.random.default_rng()
        self._background_key, self._background = None, None  # the last board + skin drawn (a stream reuses it)

    # --- geometry -------------------------------------------------------------------------------------------
    def _canvas(self):
        """The ideal (undistorted) image the scene is drawn in, larger than the frame if the lens distorts."""
        cam = self.camera
        if not cam.has_distortion:
            return cam.matrix.copy(), (cam.width_px, cam.height_px), None
        u, v = np.meshgrid(np.arange(cam.width_px, dtype=np.float32), np.arange(cam.height_px, dtype=np.float32))
        pixels = np.stack([u, v], axis=-1).reshape(-1, 1, 2)
        normalized = cv2.undistortPoints(pixels, cam.matrix, cam.distortion).reshape(cam.height_px, cam.width_px, 2)
        ideal = normalized * [cam.matrix[0, 0], cam.matrix[1, 1]] + [cam.matrix[0, 2], cam.matrix[1, 2]]
        low = np.floor(ideal.reshape(-1, 2).min(axis=0)) - 2
        high = np.ceil(ideal.reshape(-1, 2).max(axis=0)) + 2
        offset = np.maximum(-low, 0.0)
        size = (int(max(high[0], cam.width_px) + offset[0]), int(max(high[1], cam.height_px) + offset[1]))
        matrix = cam.matrix.copy()
        matrix[0, 2] += offset[0]
        matrix[1, 2] += offset[1]
        maps = (ideal[..., 0] + offset[0]).astype(np.float32), (ideal[..., 1] + offset[1]).astype(np.float32)
        return matrix, size, maps

    def _project_canvas(self, points_m: np.ndarray) -> np.ndarray:
        """World points -> ideal canvas pixels (no distortion)."""
        cam = self.camera.camera_coordinates(points_m)
        pixels = cam @ self._canvas_matrix.T
        return pixels[:, :2] / pixels[:, 2:3]

    def _board_texture(self):
        """Frame board with the markers, as an image of the plane z = 0; and its texture px -> world map."""
        markers = self.scene.camera.markers if self.scene.camera is not None else None
        xs = [self.flat_centres_m[..., 0].min() - self.pitch_m, self.flat_centres_m[..., 0].max() + self.pitch_m]
        ys = [self.flat_centres_m[..., 1].min() - self.pitch_m, self.flat_centres_m[..., 1].max() + self.pitch_m]
        if markers is not None:
            half = markers.size_mm * 1e-3 / 2
            xs += [m[1] * 1e-3 + s * half for m in markers.centres_mm for s in (-1, 1)]
            ys += [m[2] * 1e-3 + s * half for m in markers.centres_mm for s in (-1, 1)]
        x0, x1 = min(xs) - BOARD_MARGIN_M, max(xs) + BOARD_MARGIN_M
        y0, y1 = min(ys) - BOARD_MARGIN_M, max(ys) + BOARD_MARGIN_M
        depth = max(float(self.camera.camera_coordinates([[(x0 + x1) / 2, (y0 + y1) / 2, 0.0]])[0, 2]), 0.05)
        scale = 1.5 * self.camera.focal_px / depth  # texture px per metre, finer than the image
        size = (int(math.ceil((x1 - x0) * scale)), int(math.ceil((y1 - y0) * scale)))
        texture = np.empty((size[1], size[0], 3), np.uint8)
        texture[:] = BOARD_BGR
        # texture px (u, v) -> world (x0 + u / scale, y0 + v / scale), pixel centres at integers
        to_world = np.array([[1 / scale, 0, x0], [0, 1 / scale, y0], [0, 0, 1]])
        if markers is not None:
            dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, markers.dictionary))
            side_tex = markers.size_mm * 1e-3 * scale
            marker_px = int(math.ceil(side_tex)) * 2
            for marker_id, x_mm, y_mm in markers.centres_mm:
                image = cv2.aruco.generateImageMarker(dictionary, marker_id, marker_px)
                # marker image (a, b) -> texture: upright seen from above (y up), so image rows run along -y
                centre = np.array([(x_mm * 1e-3 - x0) * scale, (y_mm * 1e-3 - y0) * scale])
                affine = self._pixel_area_affine(side_tex, marker_px, centre)
                warped = cv2.warpAffine(image, affine, size, flags=cv2.INTER_LINEAR, borderValue=255)
                mask = cv2.warpAffine(np.full_like(image, 255), affine, size, flags=cv2.INTER_LINEAR,
                                      borderValue=0)
                alpha = (mask.astype(np.float32) / 255)[..., None]
                texture[:] = (texture * (1 - alpha) + warped[..., None].astype(np.float32) * alpha).astype(np.uint8)
        return texture, to_world

    @staticmethod
    def _pixel_area_affine(side_tex: float, marker_px: int, centre: np.ndarray) -> np.ndarray:
        """Affine map marker image px -> texture px: the marker's square (pixel edges) onto its metric square.

        Marker image pixel edges run from -0.5 to marker_px - 0.5; they must land on centre -/+ side / 2,
        rows reversed (the image's top row on +y).
        """
        k = side_tex / marker_px
        return np.array([[k, 0.0, centre[0] - side_tex / 2 + 0.5 * k],
                         [0.0, -k, centre[1] + side_tex / 2 - 0.5 * k]])

    def _cell_polygons_world(self, centres_m: np.ndarray):
        """Per-cell corner quads (N, 4, 3) and shading normals (N, 3), from cell centres."""
        corners = cell_corner_grid(centres_m, self.pitch_m)
        inset = 0.92  # the skin's joint lines between cells
        quads = np.stack([corners[:-1, :-1], corners[:-1, 1:], corners[1:, 1:], corners[1:, :-1]], axis=2)
        quads = quads.reshape(-1, 4, 3)
        middle = quads.mean(axis=1, keepdims=True)
        normals = np.cross(quads[:, 2] - quads[:, 0], quads[:, 3] - quads[:, 1])
        normals *= np.sign(normals[:, 2:3] + 1e-12)
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        return quads, middle + inset * (quads - middle), normals

    def ball_centre_m(self, ball_xy_m, surface_centres_m: np.ndarray | None = None) -> np.ndarray:
        """Where the ball's centre is: ``radius`` above the skin under (x, y)."""
        xy = np.asarray(ball_xy_m, dtype=float)
        heights = SurfaceHeights(surface_centres_m) if surface_centres_m is not None else SurfaceHeights()
        return np.array([xy[0], xy[1], float(heights.height_m(xy)) + self.ball_radius_m])

    # --- drawing --------------------------------------------------------------------------------------------
    def render(self, ball_xy_m=None, imaging: Imaging = Imaging(), surface_centres_m: np.ndarray | None = None,
               ball_centre_m=None) -> np.ndarray:
        """One BGR frame; the ball at ``ball_xy_m`` on the skin (or at ``ball_centre_m``), none if both None."""
        rng = np.random.default_rng(imaging.seed) if imaging.seed is not None else self._rng
        light = np.asarray(imaging.light_direction, dtype=float)
        light /= np.linalg.norm(light)
        image = self._board_and_skin(surface_centres_m, light, imaging.ambient).copy()
        if ball_centre_m is None and ball_xy_m is not None:
            ball_centre_m = self.ball_centre_m(ball_xy_m, surface_centres_m)
        if ball_centre_m is not None:
            self._draw_ball(image, np.asarray(ball_centre_m, dtype=float), light, imaging)
        if self._distortion_maps is not None:
            image = cv2.remap(image, *self._distortion_maps, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        return self._expose(image, imaging, rng)

    def _board_and_skin(self, surface_centres_m, light, ambient) -> np.ndarray:
        """The frame board and the lattice skin (no ball), drawn again only when the surface or light changes."""
        surface = None if surface_centres_m is None else np.asarray(surface_centres_m, dtype=float)
        key = (None if surface is None else surface.tobytes(), light.tobytes(), ambient)
        if key != self._background_key:
            width, height = self._canvas_size
            plane_to_canvas = self._canvas_matrix @ np.column_stack(
                [self.camera.rotation[:, 0], self.camera.rotation[:, 1], self.camera.translation_m])
            homography = plane_to_canvas @ self._texture_to_world
            image = cv2.warpPerspective(self._texture, homography, (width, height), flags=cv2.INTER_LINEAR,
                                        borderMode=cv2.BORDER_CONSTANT, borderValue=TABLE_BGR)
            cells = self._flat_cells if surface is None else self._cell_polygons_world(surface)
            self._draw_cells(image, cells, light, ambient)
            self._background_key, self._background = key, image
        return self._background

    def _draw_cells(self, image, cells, light, ambient) -> None:
        quads, skins, normals = cells
        depth = self.camera.camera_coordinates(quads.mean(axis=1))[:, 2]
        outline = self._project_canvas(quads.reshape(-1, 3)).reshape(-1, 4, 2)
        inner = self._project_canvas(skins.reshape(-1, 3)).reshape(-1, 4, 2)
        shade = ambient + (1 - ambient) * np.clip(normals @ light, 0, 1)
        shade /= ambient + (1 - ambient) * max(light[2], 1e-6)  # a flat cell keeps its nominal colour
        joint = np.outer(shade, JOINT_BGR)
        checker = np.where(np.indices((self.scene.lattice.rows, self.scene.lattice.cols)).sum(axis=0).ravel() % 2,
                           1.0, 1.08)
        skin = np.outer(shade * checker, SKIN_BGR)
        fixed_outline = np.round(outline * 16).astype(np.int32)
        fixed_inner = np.round(inner * 16).astype(np.int32)
        for i in np.argsort(-depth):
            cv2.fillConvexPoly(image, fixed_outline[i], joint[i].tolist(), cv2.LINE_AA, 4)
            cv2.fillConvexPoly(image, fixed_inner[i], skin[i].tolist(), cv2.LINE_AA, 4)

    def _draw_ball(self, image, centre_m, light, imaging: Imaging) -> None:
        camera_centre = self.camera.centre_m
        offset = centre_m - camera_centre
        distance = float(np.linalg.norm(offset))
        radius = self.ball_radius_m
        if distance <= radius * 1.001 or self.camera.camera_coordinates(centre_m[None])[0, 2] <= radius:
            return  # the camera is inside or in front of the ball: nothing sensible to draw
        axis = offset / distance
        half_angle = math.asin(radius / distance)
        centre_px = self._project_canvas(centre_m[None])[0]
        focal = float(self._canvas_matrix[0, 0])
        cos_off_axis = float(axis @ self.camera.optical_axis)
        reach = 1.3 * focal * math.tan(half_angle) / cos_off_axis ** 2 + imaging.blur_px / 2 + 3
        height, width = image.shape[:2]
        u0, v0 = max(int(centre_px[0] - reach), 0), max(int(centre_px[1] - reach), 0)
        u1, v1 = min(int(centre_px[0] + reach) + 2, width), min(int(centre_px[1] + reach) + 2, height)
        if u0 >= u1 or v0 >= v1:
            return
        u, v = np.meshgrid(np.arange(u0, u1, dtype=float), np.arange(v0, v1, dtype=float))
        k = self._canvas_matrix
        rays_cam = np.stack([(u - k[0, 2]) / k[0, 0], (v - k[1, 2]) / k[1, 1], np.ones_like(u)], axis=-1)
        rays_cam /= np.linalg.norm(rays_cam, axis=-1, keepdims=True)
        rays = rays_cam @ self.camera.rotation
        along = rays @ axis
        # coverage: signed angular distance to the silhouette cone, in pixels (ramp one pixel wide)
        angle = np.arccos(np.clip(along, -1.0, 1.0))
        per_pixel = rays_cam[..., 2] ** 2 / focal
        coverage = np.clip(0.5 + (half_angle - angle) / per_pixel, 0.0, 1.0).astype(np.float32)
        # nearest surface point along each ray (clamped to the silhouette for edge pixels)
        b = along * distance
        disc = np.maximum(b * b - (distance * distance - radius * radius), 0.0)
        t = b - np.sqrt(disc)
        normals = (rays * t[..., None] - offset) / radius
        normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
        shade = imaging.ambient + (1 - imaging.ambient) * np.clip(normals @ light, 0.0, 1.0)
        colour = (shade[..., None] * np.asarray(imaging.ball_bgr, dtype=float)).astype(np.float32)
        premultiplied = colour * coverage[..., None]
        if imaging.blur_px > 0:
            kernel = line_kernel(imaging.blur_px, imaging.blur_direction_deg)
            premultiplied = cv2.filter2D(premultiplied, -1, kernel, borderType=cv2.BORDER_CONSTANT)
            coverage = cv2.filter2D(coverage, -1, kernel, borderType=cv2.BORDER_CONSTANT)
        patch = image[v0:v1, u0:u1].astype(np.float32)
        image[v0:v1, u0:u1] = np.clip(patch * (1 - coverage[..., None]) + premultiplied + 0.5, 0, 255).astype(np.uint8)

    def _expose(self, image: np.ndarray, imaging: Imaging, rng: np.random.Generator) -> np.ndarray:
        if imaging.gain == 1.0 and imaging.gain_gradient == 0.0 and imaging.noise_sigma == 0.0:
            return image
        exposed = image.astype(np.float32)
        if imaging.gain_gradient:
            exposed *= self._gain_map(imaging.gain, imaging.gain_gradient, image.shape[1])
        elif imaging.gain != 1.0:
            exposed *= imaging.gain
        if imaging.noise_sigma > 0:
            noise = np.empty_like(exposed)
            cv2.setRNGSeed(int(rng.integers(2 ** 31)))   # OpenCV's generator: 3x numpy's speed, seeded from ours
            cv2.randn(noise, 0.0, float(imaging.noise_sigma))
            exposed += noise
        np.clip(exposed, 0, 255, out=exposed)
        exposed += 0.5
        return exposed.astype(np.uint8)

    def _gain_map(self, gain: float, gradient: float, width: int) -> np.ndarray:
        key = (gain, gradient)
        if key not in self._gain_maps:
            ramp = gain * (1 + gradient * np.linspace(-1, 1, width, dtype=np.float32))
            self._gain_maps[key] = ramp[None, :, None]
        return self._gain_maps[key]
