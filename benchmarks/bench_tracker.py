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
lighting changes; and what the error would be without the parallax correction;
(4) the tracker node in its own process: image-to-published latency, from the image's stamp
(taken just before publishing it) to the ball position arriving in this process, p50 / p99 (target
p99 <= 10 ms), for 640x480 bgr8 frames at 30 fps, with the stack's Fast DDS profile (what
``rads launch`` gives its nodes) and with Fast DDS's defaults; and the node's own account
(image received to position published).  ``--node-seconds 0`` skips it.
Every camera is calibrated from a rendered image of its markers, as ``rads calibrate`` does.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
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


NODE_LINE = re.compile(r"latency image stamp to position published: (.*?); image stamp to tracker: (.*?); "
                       r"tracker to published: (.*)$")


def _node_run(seconds: float, profile: bool, calibration_path: Path, frames: list, work: Path, domain_id: int) -> list:
    """One tracker node process fed rendered frames at 30 fps; a table row."""
    from rads.stack import PROFILE_VARIABLE, ros_environment

    env = ros_environment(domain_id)
    if not profile:
        env.pop(PROFILE_VARIABLE)
    env["ROS_LOG_DIR"] = str(work / "log")
    node = subprocess.Popen([sys.executable, "-m", "rads_tracking.node", "--ros-args", "-p",
                             f"scene:={ROOT / 'scenes' / 'lattice_11x15_ball.yaml'}", "-p",
                             f"calibration:={calibration_path}"], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    code = (f"import sys; sys.path.insert(0, {str(Path(__file__).resolve().parent)!r}); import bench_tracker; "
            f"bench_tracker.feed({seconds!r}, {str(work / 'frames.npy')!r})")
    np.save(work / "frames.npy", np.stack(frames))
    feeder = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                            timeout=seconds + 120)
    node.send_signal(signal.SIGINT)
    output = node.communicate(timeout=30)[0]
    if feeder.returncode != 0:
        raise RuntimeError(f"feeder failed:\n{feeder.stdout}\n{feeder.stderr}\n{output}")
    result = json.loads(feeder.stdout.strip().splitlines()[-1])
    in_node = NODE_LINE.search(output)
    latencies = np.array(result["latencies_ms"])
    label = "stack profile (16 MiB SHM, 4 MiB UDP)" if profile else "Fast DDS defaults"
    if not len(latencies):
        return [label, str(result["sent"]), "0", "-", "-", "-", in_node.group(3) if in_node else "-"]
    return [label, str(result["sent"]), str(len(latencies)), f"{np.percentile(latencies, 50):.2f}",
            f"{np.percentile(latencies, 99):.2f}", f"{latencies.max():.2f}",
            in_node.group(3).split(" over")[0] if in_node else "-"]


def feed(seconds: float, frames_file: str) -> None:
    """Publish the frames at 30 fps for ``seconds`` (stamped just before publishing), time the positions coming back.

    Runs in its own process (started by ``node_latency``) with the environment under test; prints JSON.
    """
    import rclpy
    from geometry_msgs.msg import PointStamped
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import Image

    frames = np.load(frames_file)
    rclpy.init()
    node = rclpy.create_node("bench_feeder")
    publisher = node.create_publisher(Image, "/camera/image_raw", qos_profile_sensor_data)
    sent, latencies = {}, []

    def on_position(message):
        key = (message.header.stamp.sec, message.header.stamp.nanosec)
        if key in sent:
            latencies.append((time.time_ns() - sent[key]) / 1e6)

    node.create_subscription(PointStamped, "/rads/ball/position", on_position, 10)
    give_up = time.monotonic() + 60
    while publisher.get_subscription_count() < 1 or node.count_publishers("/rads/ball/position") < 1:
        if time.monotonic() > give_up:
            raise SystemExit("the tracker node did not come up within 60 s")
        rclpy.spin_once(node, timeout_sec=0.05)
    time.sleep(1.0)
    messages = []
    for image in frames:
        message = Image()
        message.height, message.width = image.shape[:2]
        message.encoding, message.step, message.header.frame_id = "bgr8", image.shape[1] * 3, "camera"
        message.data = image.tobytes()
        messages.append(message)
    start = time.monotonic()
    k = 0
    while time.monotonic() - start < seconds:
        due = start + k / 30
        while time.monotonic() < due:
            rclpy.spin_once(node, timeout_sec=max(0.0, due - time.monotonic()))
        message = messages[k % len(messages)]
        stamp = time.time_ns()
        message.header.stamp.sec, message.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        sent[(message.header.stamp.sec, message.header.stamp.nanosec)] = stamp
        publisher.publish(message)
        k += 1
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    node.destroy_node()
    rclpy.shutdown()
    print(json.dumps({"sent": k, "latencies_ms": latencies}))


def node_latency(seconds: float) -> None:
    from rads_tracking.calibration import save_calibration
    from rads_tracking.live import calibrate_simulated

    work = Path(tempfile.mkdtemp(prefix="rads_bench_tracker_"))
    try:
        synthetic, _ = setup(BENCH)
        calibration, _ = calibrate_simulated(BENCH)
        save_calibration(calibration, work / "CAL.yaml")
        # a ball going round the lattice centre once in 3 s (210 mm/s), round and round
        frames = [synthetic.render((0.284 + 0.1 * math.cos(2 * math.pi * k / 90),
                                    0.208 + 0.1 * math.sin(2 * math.pi * k / 90)), Imaging(noise_sigma=2, seed=k))
                  for k in range(90)]
        rows = [_node_run(seconds, profile, work / "CAL.yaml", frames, work, 200 + i)
                for i, profile in enumerate((True, False))]
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print(f"\nTracker node, 640x480 bgr8 at 30 fps for {seconds:g} s, image stamp (just before publish) to the "
          f"position received by the publishing process (ms):\n")
    print_table(["transport", "frames sent", "positions", "p50", "p99", "max",
                 "node: image received to published"], rows)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=100, help="frames per accuracy row (default 100)")
    parser.add_argument("--node-seconds", type=float, default=20.0,
                        help="seconds of frames for the node latency part (default 20; 0 skips it)")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    throughput(60)
    accuracy(args.frames)
    if args.node_seconds > 0:
        node_latency(args.node_seconds)
    return 0


if __name__ == "__main__":
    sys.exit(main())
