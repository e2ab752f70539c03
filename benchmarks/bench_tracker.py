#!/usr/bin/env python3
"""Ball tracker speed and accuracy on rendered frames of the 11x15 ball bench.

Run: ``.venv/bin/python benchmarks/bench_tracker.py [--frames N]``.  Prints
(1) tracker throughput on one core (OpenCV and BLAS limited to one thread): detection +
location + Kalman filter per frame, at 640x480 (the scene's camera) and 1280x720 (the same
60 deg lens 850 mm up so the frame fits), target >= 300 frames/s at 640x480;
(2) synthetic camera frames/s (target: keeps up with 30 fps at 640x480);
(3) accuracy against the rendered ball positions: median / 95th percentile / max error in the
lattice frame for a camera straight above and tilted by 20 deg, homography calibration (the
shipped scene, no intrinsics) and solvePnP (intrinsics given), under noise, motion blur and
lighting changes; and what the error would be without the parallax correction.
Every camera is calibrated from a rendered image of its markers, as ``rads calibrate`` does.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # set before numpy loads
os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import print_table  # noqa: E402

from rads_model.scene import load_scene  # noqa: E402
from rads_tracking.calibration import calibrate  # noqa: E402
from rads_tracking.camera_model import bench_camera, intrinsics_from_fov  # noqa: E402
from rads_tracking.renderer import Imaging, SyntheticCamera  # noqa: E402
from rads_tracking.tracker import BallTracker  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
BENCH = load_scene(ROOT / "scenes" / "lattice_11x15_ball.yaml")
LOW, HIGH = np.array([0.03, 0.03]), np.array([0.538, 0.386])   # ball centres on the lattice, a radius in
CONDITIONS = {
    "clean": Imaging(),
    "noise 6": Imaging(noise_sigma=6),
    "blur 12 px": Imaging(blur_px=12, blur_direction_deg=30, noise_sigma=2),
    "dim x0.5": Imaging(gain=0.5, noise_sigma=3),
    "bright x1.4, uneven": Imaging(gain=1.4, gain_gradient=0.3, noise_sigma=3),
}


def with_camera(scene, **changes):
    return dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, **changes))


def setup(scene, tilt_deg=0.0):
    synthetic = SyntheticCamera(scene, bench_camera(scene, tilt_deg))
    calibration = calibrate(synthetic.render(None, Imaging(noise_sigma=2, seed=99)), scene)
    return synthetic, calibration


def frames_per_second(call, frames) -> float:
    for frame in frames[:5]:
        call(frame)   # warm up
    times = []
    for _ in range(3):
        start = time.perf_counter()
        for frame in frames:
            call(frame)
        times.append((time.perf_counter() - start) / len(frames))
    return 1.0 / min(times)


def throughput(count: int) -> None:
    rows = []
    for label, scene in (("640x480", BENCH),
                         ("1280x720", with_camera(BENCH, width_px=1280, height_px=720, height_mm=850.0))):
        synthetic, calibration = setup(scene)
        rng = np.random.default_rng(1)
        frames = [synthetic.render(rng.uniform(LOW, HIGH), Imaging(noise_sigma=3, blur_px=4, seed=i))
                  for i in range(count)]
        empty = [synthetic.render(None, Imaging(noise_sigma=3, seed=i)) for i in range(count)]
        tracker = BallTracker(scene, calibration)
        clock = iter(np.arange(0, 1e6, 1 / 30))
        with_ball = frames_per_second(lambda f: tracker.process(f, next(clock)), frames)
        without = frames_per_second(lambda f: tracker.process(f, next(clock)), empty)
        render = frames_per_second(lambda i: synthetic.render((0.2 + 1e-3 * i, 0.2)), list(range(30)))
        render_noisy = frames_per_second(
            lambda i: synthetic.render((0.2 + 1e-3 * i, 0.2), Imaging(noise_sigma=3, blur_px=8)), list(range(30)))
        rows.append([label, f"{with_ball:.0f}", f"{without:.0f}", f"{render:.0f}", f"{render_noisy:.0f}"])
    print("Throughput on one core (frames/s):\n")
    print_table(["frame", "track: ball in view", "track: no ball", "render", "render + noise, blur"], rows)


def accuracy(count: int) -> None:
    rows = []
    intrinsics = intrinsics_from_fov(640, 480, BENCH.camera.fov_deg)
    for method, scene in (("homography", BENCH), ("pnp", with_camera(BENCH, intrinsics=intrinsics))):
        for tilt in (0, 20):
            synthetic, calibration = setup(scene, tilt)
            tracker = BallTracker(scene, calibration)
            for seed, (name, imaging) in enumerate(CONDITIONS.items()):
                rng = np.random.default_rng(seed)
                errors, uncorrected, missed = [], [], 0
                for i in range(count):
                    xy = rng.uniform(LOW, HIGH)
                    _, fix = tracker.locate(synthetic.render(xy, dataclasses.replace(imaging, seed=i)))
                    if fix is None:
                        missed += 1
                        continue
                    errors.append(np.linalg.norm(fix.position_m[:2] - xy) * 1e3)
                    uncorrected.append(np.linalg.norm(fix.plane_point_m[:2] - xy) * 1e3)
                errors = np.array(errors)
                rows.append([method, f"{tilt}", name, f"{missed}/{count}", f"{np.median(errors):.2f}",
                             f"{np.percentile(errors, 95):.2f}", f"{errors.max():.2f}",
                             f"{np.median(uncorrected):.1f} / {np.max(uncorrected):.1f}"])
    print(f"\nAccuracy, {count} frames per row, ball anywhere on the lattice (error in the lattice frame, mm):\n")
    print_table(["calibration", "tilt deg", "frames", "missed", "median", "p95", "max",
                 "without parallax correction: median / max"], rows)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=100, help="frames per accuracy row (default 100)")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    throughput(60)
    accuracy(args.frames)
    return 0


if __name__ == "__main__":
    sys.exit(main())
