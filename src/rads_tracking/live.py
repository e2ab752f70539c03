"""What the tracker and the synthetic camera need around the tracking core in a running stack (ROS-free).

- ``BallTruth``: the ball's true centre at any time from its latest stamped samples (the synthetic
  camera images the ball where it is at the render time, extrapolating the last two samples);
- ``surface_grid``: the (rows, cols, 3) cell centres of a surface cloud's columns (the model node's
  ``/rads/model/surface``: one point per cell, row-major);
- ``simulated_camera`` / ``calibrate_simulated``: the scene's camera as the synthetic camera places it,
  and its calibration from a rendered frame of the markers (as ``rads calibrate`` does on a bench);
- ``LiveCapture``: frames of a camera device or a video file read on a thread, the driver's buffer
  kept at one frame, only the newest frame waiting for the tracker (a video plays at its frame rate);
- ``NoiseBank``: sensor noise for a stream of synthetic frames;
- ``debug_view``: a downscaled copy of a frame with the detection and the track drawn;
- ``LatencyWindow``: percentiles of the last latencies.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

import cv2
import numpy as np

from rads_model.scene import Scene

from .calibration import Calibration, CalibrationError, calibrate
from .camera_model import PinholeCamera, bench_camera
from .renderer import Imaging, SyntheticCamera

#: The truth is extrapolated at most this far past its last sample (the ball is then held there).
MAX_EXTRAPOLATION_S = 0.25
#: Two samples further apart than this give no velocity (the truth stopped and restarted), nor closer than
#: the minimum (a burst from a publisher catching up).
MAX_SAMPLE_GAP_S = 0.5
MIN_SAMPLE_GAP_S = 1e-3


class BallTruth:
    """The ball's centre [m] at a time [s], from the last two (time, centre) samples."""

    def __init__(self, max_extrapolation_s: float = MAX_EXTRAPOLATION_S):
        self.max_extrapolation_s = max_extrapolation_s
        self._samples: deque[tuple[float, np.ndarray]] = deque(maxlen=2)
        self.count = 0

    def add(self, time_s: float, centre_m) -> None:
        centre = np.asarray(centre_m, dtype=float).reshape(3)
        if not np.all(np.isfinite(centre)):
            raise ValueError(f"ball truth must be finite, got {centre.tolist()}")
        if self._samples and time_s <= self._samples[-1][0]:
            self._samples.clear()   # time went backwards (a replay restarted) or a duplicate: start over
        self._samples.append((float(time_s), centre))
        self.count += 1

    @property
    def known(self) -> bool:
        return bool(self._samples)

    def at(self, time_s: float) -> Optional[np.ndarray]:
        """Centre at ``time_s``: linear through the last two samples, held beyond the extrapolation limit."""
        if not self._samples:
            return None
        t1, p1 = self._samples[-1]
        if len(self._samples) < 2:
            return p1.copy()
        t0, p0 = self._samples[0]
        if not MIN_SAMPLE_GAP_S <= t1 - t0 <= MAX_SAMPLE_GAP_S:
            return p1.copy()
        dt = float(np.clip(time_s - t1, t0 - t1, self.max_extrapolation_s))
        return p1 + (p1 - p0) * (dt / (t1 - t0))


def surface_grid(columns: dict[str, np.ndarray], rows: int, cols: int) -> np.ndarray:
    """(rows, cols, 3) cell centres [m] from a surface cloud's ``x``, ``y``, ``z`` columns (one point per cell)."""
    missing = [name for name in ("x", "y", "z") if name not in columns]
    if missing:
        raise ValueError(f"surface cloud has no {', '.join(missing)} field")
    count = len(columns["x"])
    if count != rows * cols:
        raise ValueError(f"surface cloud has {count} points, the scene's lattice {rows}x{cols} has {rows * cols} cells")
    centres = np.stack([np.asarray(columns[name], dtype=float) for name in ("x", "y", "z")], axis=-1)
    if not np.all(np.isfinite(centres)):
        raise ValueError("surface cloud has non-finite points")
    return centres.reshape(rows, cols, 3)


def simulated_camera(scene: Scene, tilt_deg: float = 0.0) -> PinholeCamera:
    """The scene's camera as the synthetic camera places it: over the lattice centre, ``camera.height_mm`` up."""
    return bench_camera(scene, tilt_deg)


def calibrate_simulated(scene: Scene, tilt_deg: float = 0.0, seed: int = 0) -> tuple[Calibration, str]:
    """Calibration of the simulated camera and how it was made.

    With ``camera.markers``: from a rendered frame of the markers (no ball, sensor noise 2), by the
    same ``calibrate`` a bench image goes through, so a simulated run carries a real calibration's
    error.  Without markers: the rendering camera's own pose (exact).
    """
    camera = simulated_camera(scene, tilt_deg)
    if scene.camera.markers is None:
        known = Calibration("pnp", camera, np.linalg.inv(camera.plane_homography()), "the synthetic camera",
                            (), 0.0, scene.name)
        return known, "the synthetic camera's known pose (the scene has no camera.markers)"
    frame = SyntheticCamera(scene, camera).render(None, Imaging(noise_sigma=2.0, seed=seed))
    try:
        calibration = calibrate(frame, scene)
    except CalibrationError as error:
        raise CalibrationError(f"calibrating the simulated camera from a rendered marker frame: {error}") from None
    return calibration, (f"a rendered frame of the markers ({calibration.method}, markers "
                         f"{', '.join(map(str, calibration.markers_used))}, "
                         f"{calibration.reprojection_error_px:.2f} px rms)")


class NoiseBank:
    """Gaussian sensor noise for a stream of frames: ``count`` noise frames drawn once, one picked at random
    for each frame and added with saturation (a fraction of the cost of drawing it anew every frame)."""

    def __init__(self, shape: tuple[int, ...], sigma: float, count: int = 8, seed: int | None = None):
        self._rng = np.random.default_rng(seed)
        noise = np.rint(self._rng.normal(0.0, sigma, (count, *shape)))
        self._up = np.clip(noise, 0, 255).astype(np.uint8)
        self._down = np.clip(-noise, 0, 255).astype(np.uint8)

    def apply(self, image: np.ndarray) -> np.ndarray:
        """Add one of the noise frames to ``image`` (uint8, in place) and return it."""
        k = int(self._rng.integers(len(self._up)))
        cv2.add(image, self._up[k], dst=image)
        cv2.subtract(image, self._down[k], dst=image)
        return image


class CaptureError(ValueError):
    """A camera or video that cannot be opened; the message names it."""


@dataclass(frozen=True)
class CapturedFrame:
    index: int
    stamp_ns: int        # clock time when the frame was read
    image: np.ndarray    # BGR uint8


def capture_kind(source: str) -> str:
    """``camera`` (an index such as ``0``, or a ``/dev/`` device) or ``video`` (an existing file)."""
    if source.isdigit() or source.startswith("/dev/"):
        return "camera"
    if Path(source).is_file():
        return "video"
    raise CaptureError(f"camera {source!r}: neither a camera (an index such as 0, or /dev/videoN) "
                       f"nor an existing video file")


class LiveCapture:
    """Reads a camera or a video on a thread; ``take()`` returns the newest frame not taken yet.

    A camera's driver buffer is set to one frame (``CAP_PROP_BUFFERSIZE``), so a frame is never
    older than one frame period when read; frames the consumer did not take in time are dropped
    and counted.  A camera that stops delivering is reopened every ``reopen_s``; a video plays once
    at its own frame rate (``fallback_fps`` when it has none), then ``ended`` is set.
    ``on_frame()`` is called (from the thread) after each new frame.
    """

    def __init__(self, source: str, clock_ns: Callable[[], int], on_frame: Callable[[], None] = lambda: None,
                 fallback_fps: float = 30.0, reopen_s: float = 1.0):
        self.source, self.kind = source, capture_kind(source)
        self.clock_ns, self.on_frame = clock_ns, on_frame
        self.fallback_fps, self.reopen_s = fallback_fps, reopen_s
        self.frames = self.dropped = self.reopens = 0
        self.ended = False
        self.last_error = ""
        self._latest: Optional[CapturedFrame] = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._capture = self._open()
        self.fps = self._fps()
        self._thread: Optional[threading.Thread] = None

    def _target(self):
        if self.kind == "camera" and self.source.isdigit():
            return int(self.source)
        return self.source

    def _open(self) -> cv2.VideoCapture:
        capture = cv2.VideoCapture(self._target())
        if not capture.isOpened():
            capture.release()
            what = f"camera {self.source}" if self.kind == "camera" else f"video {self.source}: not readable"
            raise CaptureError(f"cannot open {what}")
        if self.kind == "camera":
            capture.set(cv2.CAP_PROP_BUFFERSIZE, 1)
        return capture

    def _fps(self) -> float:
        fps = self._capture.get(cv2.CAP_PROP_FPS)
        return float(fps) if fps and math.isfinite(fps) and 0 < fps <= 1000 else self.fallback_fps

    @property
    def size(self) -> tuple[int, int]:
        return (int(self._capture.get(cv2.CAP_PROP_FRAME_WIDTH)), int(self._capture.get(cv2.CAP_PROP_FRAME_HEIGHT)))

    def start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="capture", daemon=True)
            self._thread.start()

    def take(self) -> Optional[CapturedFrame]:
        with self._lock:
            frame, self._latest = self._latest, None
        return frame

    def _run(self) -> None:
        start = time.monotonic()
        while not self._stop.is_set():
            if self.kind == "video":
                delay = start + self.frames / self.fps - time.monotonic()
                if delay > 0 and self._stop.wait(delay):
                    break
            ok, image = self._capture.read()
            if not ok or image is None:
                if self.kind == "video":
                    self.ended = True
                    self.on_frame()
                    break
                self.last_error = f"camera {self.source} delivered no frame"
                if self._stop.wait(self.reopen_s):
                    break
                self._reopen()
                continue
            if image.ndim == 2:
                image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
            frame = CapturedFrame(self.frames, self.clock_ns(), image)
            with self._lock:
                if self._latest is not None:
                    self.dropped += 1
                self._latest = frame
            self.frames += 1
            self.on_frame()
        self._capture.release()

    def _reopen(self) -> None:
        self._capture.release()
        self.reopens += 1
        try:
            self._capture = self._open()
        except CaptureError as error:
            self.last_error = str(error)
            self._capture = cv2.VideoCapture()

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
        else:
            self._capture.release()


def debug_view(image: np.ndarray, scale: float, detection=None, track_px=None, text: str = "") -> np.ndarray:
    """A ``scale``-sized copy of ``image`` with the detected outline (green), the track (red cross) and ``text``."""
    small = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    shift = 4
    factor = scale * (1 << shift)
    if detection is not None:
        centre = tuple(int(round(v * factor)) for v in detection.centre_px)
        cv2.circle(small, centre, int(round(detection.radius_px * factor)), (0, 255, 0), 1, cv2.LINE_AA, shift)
    if track_px is not None and np.all(np.isfinite(track_px)):
        u, v = (float(x) * scale for x in track_px)
        arm = 5
        cv2.line(small, (int(u - arm), int(v)), (int(u + arm), int(v)), (0, 0, 255), 1, cv2.LINE_AA)
        cv2.line(small, (int(u), int(v - arm)), (int(u), int(v + arm)), (0, 0, 255), 1, cv2.LINE_AA)
    if text:
        cv2.putText(small, text, (4, small.shape[0] - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1,
                    cv2.LINE_AA)
    return small


class LatencyWindow:
    """The last ``size`` latencies [s]; percentiles in ms."""

    def __init__(self, size: int = 1000):
        self._values: deque[float] = deque(maxlen=size)

    def add(self, seconds: float) -> None:
        self._values.append(seconds)

    def __len__(self) -> int:
        return len(self._values)

    def percentiles_ms(self, *quantiles: float) -> tuple[float, ...]:
        if not self._values:
            return tuple(math.nan for _ in quantiles)
        values = np.array(self._values) * 1e3
        return tuple(float(np.percentile(values, q)) for q in quantiles)

    def describe(self) -> str:
        if not self._values:
            return "-"
        p50, p99, top = self.percentiles_ms(50, 99, 100)
        return f"p50 {p50:.2f} ms, p99 {p99:.2f} ms, max {top:.2f} ms over {len(self._values)}"
