"""rads render / calibrate / track end to end, as a user runs them (subprocesses of .venv/bin/rads)."""

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from conftest import ROOT, SCENES

RADS = str(Path(sys.executable).parent / "rads")
SCENE = str(SCENES / "lattice_11x15_ball.yaml")
BALLS_MM = [(60.0, 50.0), (284.0, 208.0), (510.0, 370.0), (420.0, 90.0)]


def rads(*args, cwd=None):
    return subprocess.run([RADS, *map(str, args)], capture_output=True, text=True, cwd=cwd or ROOT, timeout=120)


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    """Rendered calibration image, ball images at known positions and an empty frame; the calibration."""
    folder = tmp_path_factory.mktemp("cli")
    done = rads("render", SCENE, "--out", folder / "markers.png", "--noise", 2, "--seed", 1)
    assert done.returncode == 0, done.stderr
    for i, (x, y) in enumerate(BALLS_MM):
        done = rads("render", SCENE, "--ball", f"{x},{y}", "--out", folder / f"img_{i:03d}.png", "--noise", 3,
                    "--blur", 4, "--seed", i)
        assert done.returncode == 0, done.stderr
        assert f"ball centre at ({x:.1f}, {y:.1f}, 30.0) mm" in done.stdout
    assert rads("render", SCENE, "--out", folder / "empty.png", "--noise", 3).returncode == 0
    calibrated = rads("calibrate", folder / "markers.png", "--scene", SCENE, "--out", folder / "CAL.yaml")
    assert calibrated.returncode == 0, calibrated.stderr
    return folder, calibrated.stdout


def test_calibrate_reports_markers_error_and_camera_height(bench):
    folder, report = bench
    assert "markers found    0, 1, 2, 3" in report
    error_px = float(report.split("reprojection")[1].split("px")[0])
    height_mm = float(report.split("camera height")[1].split("mm")[0])
    assert error_px < 1.0 and height_mm == pytest.approx(700.0, abs=2.0)
    assert "method           homography" in report and "parallax" in report
    assert (folder / "CAL.yaml").read_text().startswith("# Camera calibration")


def test_track_json_one_object_per_frame(bench):
    folder, _ = bench
    images = [folder / f"img_{i:03d}.png" for i in range(len(BALLS_MM))] + [folder / "empty.png"]
    done = rads("track", *images, "--calibration", folder / "CAL.yaml", "--scene", SCENE, "--json")
    assert done.returncode == 0, done.stderr
    rows = [json.loads(line) for line in done.stdout.splitlines()]
    assert [row["frame"] for row in rows] == list(range(len(images)))
    assert [row["source"] for row in rows] == [image.name for image in images]
    for row, (x, y) in zip(rows, BALLS_MM):
        assert row["found"] is True
        assert np.hypot(row["x_mm"] - x, row["y_mm"] - y) < 1.5
        assert 20 < row["radius_px"] < 32
    assert rows[-1] == {"frame": len(images) - 1, "source": "empty.png", "found": False}
    assert "ball found in 4 of 5 frames" in done.stderr


def test_track_table(bench):
    folder, _ = bench
    done = rads("track", folder / "img_001.png", folder / "empty.png", "--calibration", folder / "CAL.yaml",
                "--scene", SCENE)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0].split()[:4] == ["frame", "source", "found", "x"]
    assert lines[1].split()[1:3] == ["img_001.png", "yes"] and abs(float(lines[1].split()[3]) - 284.0) < 1.5
    assert lines[2].split()[1:] == ["empty.png", "no", "-", "-", "-"]
    assert lines[-1].startswith("ball found in 1 of 2 frames")


def test_track_a_video_with_the_filter(bench):
    """A lossless video of the ball rolling at 150 mm/s along x, hidden for 5 frames."""
    folder, _ = bench
    from rads_model.scene import load_scene
    from rads_tracking.camera_model import bench_camera
    from rads_tracking.renderer import Imaging, SyntheticCamera

    scene = load_scene(SCENE)
    synthetic = SyntheticCamera(scene, bench_camera(scene))
    video = folder / "roll.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"FFV1"), 30.0, (640, 480))
    hidden = range(15, 20)
    for i in range(30):
        xy = None if i in hidden else (0.1 + 0.15 * i / 30, 0.2)
        writer.write(synthetic.render(xy, Imaging(noise_sigma=2, seed=i)))
    writer.release()
    done = rads("track", video, "--calibration", folder / "CAL.yaml", "--scene", SCENE, "--json", "--filter")
    assert done.returncode == 0, done.stderr
    rows = [json.loads(line) for line in done.stdout.splitlines()]
    assert len(rows) == 30 and all(row["source"] == "roll.avi" for row in rows)
    assert [row["found"] for row in rows] == [i not in hidden for i in range(30)]
    assert {rows[i]["track"] for i in hidden} == {"coasting"}
    assert rows[-1]["track"] == "tracking" and abs(rows[-1]["vx_mm_s"] - 150) < 20 and abs(rows[-1]["vy_mm_s"]) < 20
    for i in hidden:   # coasting on the velocity: where the ball would be
        assert abs(rows[i]["track_x_mm"] - (100 + 150 * i / 30)) < 4


def test_calibrate_exit_2_naming_the_missing_markers(bench, tmp_path):
    folder, _ = bench
    image = cv2.imread(str(folder / "markers.png"))
    image[:130, :140] = 200   # paints over marker 3 (top left: x -40, y 456 mm)
    image[:130, 500:] = 200   # and marker 2 (top right)
    cv2.imwrite(str(tmp_path / "hidden.png"), image)
    done = rads("calibrate", tmp_path / "hidden.png", "--scene", SCENE, "--out", tmp_path / "CAL.yaml")
    assert done.returncode == 2
    assert "missing marker ids: 2, 3" in done.stderr and done.stderr.startswith("rads: error:")
    assert not (tmp_path / "CAL.yaml").exists()


@pytest.mark.parametrize("args, message", [
    (["render", SCENE, "--ball", "12", "--out", "x.png"], "expected X_MM,Y_MM"),
    (["render", SCENE, "--ball", "1,2", "--out", "x.txt"], "give an image file name"),
    (["render", SCENE, "--noise", "-1", "--out", "x.png"], "must be a number >= 0"),
    (["render", SCENE, "--tilt-deg", "85", "--out", "x.png"], "--tilt-deg must lie in [0, 60]"),
    (["calibrate", "nowhere.png", "--scene", SCENE, "--out", "CAL.yaml"], "no such file: nowhere.png"),
    (["track", "nowhere.png", "--calibration", "CAL.yaml", "--scene", SCENE], "CAL.yaml: cannot read"),
])
def test_clear_errors(tmp_path, args, message):
    done = rads(*args, cwd=tmp_path)
    assert done.returncode == 2
    assert message in done.stderr


def test_track_refuses_unreadable_inputs(bench, tmp_path):
    folder, _ = bench
    (tmp_path / "notes.txt").write_text("hello")
    (tmp_path / "broken.png").write_bytes(b"not a png")
    calibration = folder / "CAL.yaml"
    done = rads("track", tmp_path / "missing.png", "--calibration", calibration, "--scene", SCENE)
    assert done.returncode == 2 and "no such file" in done.stderr
    done = rads("track", folder / "img_000.png", tmp_path / "broken.png", "--calibration", calibration,
                "--scene", SCENE, "--json")
    assert done.returncode == 2 and "broken.png: not a readable image" in done.stderr
    assert json.loads(done.stdout.splitlines()[0])["found"] is True  # frames before it were reported
    done = rads("track", tmp_path / "notes.txt", "--calibration", calibration, "--scene", SCENE)
    assert done.returncode == 2 and "not a readable video" in done.stderr


def test_help_of_each_command():
    for command in ("calibrate", "track", "render"):
        done = rads(command, "--help")
        assert done.returncode == 0 and "usage: rads " + command in done.stdout
