"""The ``rads`` commands of the ball tracker: calibrate, track, render."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

from .cli_common import DEFAULT_SCENE, UsageError, non_negative_float, positive_float

PROGRESS_PERIOD_S = 2.0




def _ball_position(text: str) -> tuple[float, float]:
    parts = text.split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        x_mm, y_mm = float(parts[0]), float(parts[1])
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X_MM,Y_MM (two numbers), got {text!r}") from None
    if not (math.isfinite(x_mm) and math.isfinite(y_mm)):
        raise argparse.ArgumentTypeError(f"ball position must be finite, got {text!r}")
    return x_mm, y_mm


def _tracking_scene(path: str):
    from rads_model.scene import load_scene

    scene = load_scene(path)
    if scene.ball is None:
        raise UsageError(f"{path}: ball: the scene has no ball section (the tracker needs its radius)")
    if scene.camera is None:
        raise UsageError(f"{path}: camera: the scene has no camera section")
    return scene


def _read_image(path: str):
    import cv2

    if not Path(path).is_file():
        raise UsageError(f"no such file: {path}")
    image = cv2.imread(path, cv2.IMREAD_COLOR)
    if image is None:
        raise UsageError(f"{path}: not a readable image")
    return image


def cmd_calibrate(args) -> int:
    import numpy as np

    from rads_tracking.calibration import calibrate, save_calibration
    from rads_tracking.camera_model import lattice_centre_m
    from rads_tracking.locator import BallLocator

    if args.min_markers < 1:
        raise UsageError(f"--min-markers must be >= 1, got {args.min_markers}")
    scene = _tracking_scene(args.scene)
    calibration = calibrate(_read_image(args.image), scene, min_markers=args.min_markers)
    save_calibration(calibration, args.out)
    camera = calibration.camera
    position_mm = camera.centre_m * 1e3
    ids = ", ".join(str(i) for i in calibration.markers_used)
    missing = [i for i in scene.camera.markers.ids if i not in calibration.markers_used]
    corners = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]) * 2 * lattice_centre_m(scene)[:2]
    parallax_mm = BallLocator(calibration, scene.ball.radius_m).parallax_m(corners) * 1e3
    print(f"{args.out}: camera calibrated to the rads_lattice frame from {args.image}")
    print(f"  method           {calibration.method}: {calibration.describe()}")
    print(f"  markers found    {ids}" + (f" (not found: {', '.join(map(str, missing))})" if missing else ""))
    print(f"  reprojection     {calibration.reprojection_error_px:.3f} px rms over {4 * len(calibration.markers_used)} "
          f"marker corners")
    print(f"  camera height    {position_mm[2]:.1f} mm above the lattice plane, over x {position_mm[0]:.1f} mm, "
          f"y {position_mm[1]:.1f} mm; tilt {camera.tilt_deg:.1f} deg")
    print(f"  parallax         the ball's centre ({scene.ball.radius_mm:g} mm up) images up to "
          f"{parallax_mm.max():.1f} mm off the skin point under it at the lattice corners: corrected")
    return 0


def _progress(index: int, count, started: float) -> None:
    elapsed = time.monotonic() - started
    rate = (index + 1) / elapsed if elapsed > 0 else 0.0
    total = f"/{count} ({100 * (index + 1) / count:.0f} %)" if count else ""
    print(f"[track] frame {index + 1}{total}, {rate:.0f} frames/s", file=sys.stderr, flush=True)


def cmd_track(args) -> int:
    from rads_tracking.calibration import load_calibration
    from rads_tracking.kalman import FilterConfig
    from rads_tracking.sources import FrameSource
    from rads_tracking.tracker import BallTracker

    scene = _tracking_scene(args.scene)
    calibration = load_calibration(args.calibration)
    if calibration.scene_name not in ("-", scene.name):
        print(f"rads: warning: {args.calibration} was made for scene {calibration.scene_name!r}, "
              f"tracking with {scene.name!r}", file=sys.stderr)
    tracker = BallTracker(scene, calibration, filter_config=FilterConfig(lost_after_s=args.lost_after))
    if args.background:
        if not tracker.detector.uses_background_model:
            raise UsageError("--background is for a ball without ball.color_hsv in the scene "
                             "(this scene's ball is segmented by its colour)")
        for path in args.background:
            tracker.detector.learn_background(_read_image(path))
    source = FrameSource(args.inputs, args.fps or scene.camera.fps)
    if not args.json:
        header = f"{'frame':>6}  {'source':<24} {'found':<5} {'x mm':>8} {'y mm':>8} {'radius px':>9}"
        if args.filter:
            header += f"  {'track':<9} {'x mm':>8} {'y mm':>8} {'vx mm/s':>8} {'vy mm/s':>8}"
        print(header)
    started = last_report = time.monotonic()
    frames = found = 0
    for frame in source:
        result = tracker.process(frame.image, frame.time_s if args.filter else None)
        frames += 1
        found += result.found
        row = {"frame": frame.index, "source": frame.source, "found": result.found}
        if result.found:
            position = result.fix.position_m * 1e3
            row.update(x_mm=round(float(position[0]), 2), y_mm=round(float(position[1]), 2),
                       z_mm=round(float(position[2]), 2), radius_px=round(result.fix.radius_px, 2),
                       parallax_mm=round(result.fix.parallax_m * 1e3, 2))
        if args.filter:
            track = result.track
            row["track"] = track.state
            if track.position_m is not None:
                row.update(track_x_mm=round(float(track.position_m[0] * 1e3), 2),
                           track_y_mm=round(float(track.position_m[1] * 1e3), 2),
                           vx_mm_s=round(float(track.velocity_m_s[0] * 1e3), 1),
                           vy_mm_s=round(float(track.velocity_m_s[1] * 1e3), 1))
        print(json.dumps(row) if args.json else _table_row(row, args.filter), flush=args.json)
        now = time.monotonic()
        if source.kind != "images" and now - last_report >= PROGRESS_PERIOD_S:
            _progress(frame.index, source.count, started)
            last_report = now
    elapsed = time.monotonic() - started
    summary = (f"ball found in {found} of {frames} frames ({frames / elapsed if elapsed > 0 else 0:.0f} frames/s, "
               f"{calibration.method} calibration)")
    print(summary, file=sys.stderr if args.json else sys.stdout)
    return 0


def _table_row(row: dict, with_track: bool) -> str:
    def number(key, digits=1):
        value = row.get(key)
        return f"{value:8.{digits}f}" if value is not None else f"{'-':>8}"

    text = (f"{row['frame']:>6}  {row['source'][:24]:<24} {'yes' if row['found'] else 'no':<5} "
            f"{number('x_mm')} {number('y_mm')} {number('radius_px'):>9}")
    if with_track:
        text += (f"  {row['track']:<9} {number('track_x_mm')} {number('track_y_mm')} "
                 f"{number('vx_mm_s', 0)} {number('vy_mm_s', 0)}")
    return text


def cmd_render(args) -> int:
    import cv2

    from rads_tracking.camera_model import bench_camera
    from rads_tracking.renderer import Imaging, SyntheticCamera

    if not 0 <= args.tilt_deg <= 60:
        raise UsageError(f"--tilt-deg must lie in [0, 60], got {args.tilt_deg:g}")
    scene = _tracking_scene(args.scene)
    camera = bench_camera(scene, args.tilt_deg)
    imaging = Imaging(noise_sigma=args.noise, blur_px=args.blur, blur_direction_deg=args.blur_direction,
                      gain=args.gain, seed=args.seed)
    synthetic = SyntheticCamera(scene, camera)
    xy_m = None if args.ball is None else (args.ball[0] * 1e-3, args.ball[1] * 1e-3)
    image = synthetic.render(xy_m, imaging)
    out = Path(args.out)
    if out.suffix.lower() not in (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"):
        raise UsageError(f"--out {args.out}: give an image file name (.png, .jpg, ...)")
    if not cv2.imwrite(str(out), image):
        raise UsageError(f"--out {args.out}: cannot write the image")
    what = "no ball (an image to calibrate on)"
    if xy_m is not None:
        centre = synthetic.ball_centre_m(xy_m)
        pixel = camera.project(centre[None])[0]
        what = (f"ball centre at ({centre[0] * 1e3:.1f}, {centre[1] * 1e3:.1f}, {centre[2] * 1e3:.1f}) mm, "
                f"image ({pixel[0]:.1f}, {pixel[1]:.1f}) px")
    print(f"{out}: {camera.width_px}x{camera.height_px}, camera tilt {args.tilt_deg:g} deg, {what}")
    return 0


def add_tracking_commands(commands) -> None:
    """Register calibrate, track and render on the ``rads`` subcommand parser."""
    calibrate = commands.add_parser(
        "calibrate", help="calibrate the camera to the lattice frame from an image of the frame's markers",
        description="Find the scene's ArUco markers (camera.markers) in IMAGE and solve the camera against the "
                    "lattice frame: solvePnP with camera.intrinsics when the scene gives them, else a plane "
                    "homography (pose for the parallax correction from camera.fov_deg).  Writes CAL.yaml.  "
                    "Exit 2 naming the missing marker ids when fewer than --min-markers are found.")
    calibrate.add_argument("image", help="image of the bench with its markers visible")
    calibrate.add_argument("--scene", default=str(DEFAULT_SCENE), help="scene YAML file (default: the ball bench)")
    calibrate.add_argument("--out", required=True, help="calibration YAML file to write")
    calibrate.add_argument("--min-markers", type=int, default=3, help="markers needed (default 3)")
    calibrate.set_defaults(handler=cmd_calibrate)

    track = commands.add_parser(
        "track", help="track the ball in images, a video file or a camera",
        description="Locate the scene's ball in each frame, in the lattice frame (mm, parallax corrected).  "
                    "INPUT: image files, one video file, or a camera index (e.g. 0).  Prints a table, or with "
                    "--json one JSON object per line per frame: frame, source, found and, when found, x_mm, "
                    "y_mm, z_mm, radius_px, parallax_mm.  Progress goes to stderr on videos and cameras.")
    track.add_argument("inputs", nargs="+", metavar="INPUT", help="image files, a video file, or a camera index")
    track.add_argument("--calibration", required=True, help="CAL.yaml written by rads calibrate")
    track.add_argument("--scene", default=str(DEFAULT_SCENE), help="scene YAML file (default: the ball bench)")
    track.add_argument("--json", action="store_true", help="one JSON object per line per frame")
    track.add_argument("--filter", action="store_true",
                       help="also run the Kalman filter (frame times from the video, or --fps for images): "
                            "track state, filtered position and velocity")
    track.add_argument("--fps", type=positive_float, help="frame rate of an image sequence (default: camera.fps)")
    track.add_argument("--lost-after", type=positive_float, default=0.5,
                       help="--filter: seconds without the ball before the track is lost (default 0.5)")
    track.add_argument("--background", nargs="+", metavar="IMAGE",
                       help="images of the empty bench for the background model (ball without color_hsv)")
    track.set_defaults(handler=cmd_track)

    render = commands.add_parser(
        "render", help="render a synthetic camera frame of the bench with the ball at a known position",
        description="Render what the scene's camera sees: frame with its markers, lattice skin, the ball as a "
                    "shaded sphere on the skin at --ball (omit it for a calibration image).")
    render.add_argument("scene", help="scene YAML file with camera and ball sections")
    render.add_argument("--ball", type=_ball_position, metavar="X_MM,Y_MM",
                        help="ball position in the lattice frame (default: no ball)")
    render.add_argument("--out", required=True, help="image file to write (PNG)")
    render.add_argument("--noise", type=non_negative_float, default=0.0, metavar="SIGMA",
                        help="Gaussian sensor noise, grey levels (default 0)")
    render.add_argument("--blur", type=non_negative_float, default=0.0, metavar="PX",
                        help="motion smear of the ball, px (default 0)")
    render.add_argument("--blur-direction", type=float, default=0.0, metavar="DEG",
                        help="image direction of the smear (default 0: along +u)")
    render.add_argument("--tilt-deg", type=float, default=0.0, metavar="D",
                        help="camera tilt from straight down, towards -y (default 0)")
    render.add_argument("--gain", type=positive_float, default=1.0, help="lighting gain (default 1)")
    render.add_argument("--seed", type=int, help="noise seed (default: random)")
    render.set_defaults(handler=cmd_render)
