"""Closed-loop positioning through real processes: ``rads launch --sim --target ... --target ...``.

The model node rolls the simulated ball (``/rads/model/ball``), the synthetic camera renders it, the
tracker finds it, the sequencer in closed-loop mode chooses its waves from the tracked positions, the
recorder writes the bag.  Checked: the loop closes (the sequencer positions from the tracker's fixes,
which agree with where the ball was a moment before, and it changes its wave as it learns), and its
status is in the bag.  With targets off the hold sites, whether the ball gets within 10 mm of them
is printed, not asserted: on this bench's simulated skin the waves mostly do not bring it there (see
the README).  With targets at the centre column's hold sites, the wells carry the ball to each in
turn (asserted), and ``rads bag report`` runs on that bag.
"""

from __future__ import annotations

import json
import re

import numpy as np
from rosbags.highlevel import AnyReader

from conftest import SCENES
from ros_helpers import fresh_domain_id, rads_process
from rads.bagfile import TYPESTORE
from rads.stack import ros_environment

BALL = SCENES / "lattice_11x15_ball.yaml"
TARGETS_MM = ((245.0, 180.0), (275.0, 200.0))
RUN_S = 25
NAME = "rads_sequencer: positioning"
#: Seconds a reported position may lag the truth as the recorder received it, or lead it: the model
#: sends its truths in a burst per surface, and the camera renders the ball extrapolated from the
#: last two to the render time (at most 0.25 s ahead).
LAG_S = 0.3


def bench_scene(tmp_path) -> str:
    """The 11x15 bench with its camera at 15 fps: half the frames to render and track, each fix still
    within the sequencer's 10 Hz control period."""
    path = tmp_path / BALL.name
    path.write_text(BALL.read_text().replace("fps: 30.0", "fps: 15.0"))
    regimes = BALL.with_suffix(".regimes.csv")  # the regime map the sequencer finds beside its scene
    (tmp_path / regimes.name).write_bytes(regimes.read_bytes())
    return str(path)


def bag_series(bag):
    """Ball truth and the tracker's fixes (n, 3) [received s, x m, y m] and the positioner's statuses [(received s, {key: value},
    level)], by the times the recorder received them: the model node's stamps are its simulated
    bench's, which may fall behind the clock of the camera, tracker and sequencer on a busy machine."""
    truth, fixes, statuses = [], [], []
    with AnyReader([bag], default_typestore=TYPESTORE) as reader:
        connections = [c for c in reader.connections
                       if c.topic in ("/rads/model/ball", "/rads/ball/position", "/diagnostics")]
        for connection, received_ns, raw in reader.messages(connections=connections):
            message = reader.deserialize(raw, connection.msgtype)
            stamp = received_ns * 1e-9
            if connection.topic in ("/rads/model/ball", "/rads/ball/position"):
                (truth if connection.topic == "/rads/model/ball" else fixes).append(
                    (stamp, message.point.x, message.point.y))
            else:
                statuses += [(stamp, {v.key: v.value for v in s.values}, int(s.level)) for s in message.status
                             if s.name == NAME]
    return np.array(truth), np.array(fixes), statuses


def test_the_closed_loop_runs_through_camera_tracker_and_sequencer(tmp_path):
    bag = tmp_path / "bag"
    env = ros_environment(fresh_domain_id())
    env["ROS_LOG_DIR"] = str(tmp_path / "ros_log")
    targets = [arg for x, y in TARGETS_MM for arg in ("--target", f"{x:g},{y:g}")]
    run = rads_process(["launch", bench_scene(tmp_path), "--sim", *targets, "--record", str(bag), "--duration",
                        str(RUN_S)], env)
    assert run.finish(timeout=RUN_S + 90) == 0, run.output()
    output = run.output()
    assert "[launch] closed loop: the sequencer positions the ball at (245, 180) mm, then (275, 200) mm" in output
    assert re.search(r"closed loop: regime map \S+lattice_11x15_ball\.regimes\.csv \(14 settings\)", output), output
    assert re.search(r"positioning: moving: ball \([\d.]+, [\d.]+\) mm, target \(245\.0, 180\.0\) mm", output), output
    truth, fixes, statuses = bag_series(bag)
    assert len(truth) > 100 and statuses, output
    fixed = [(t, s) for t, s, _ in statuses if s["position_mm"] != "-"]
    assert len(fixed) >= RUN_S // 2, output  # the tracker's fixes reached the sequencer all along
    # the position the sequencer acts on is the tracker's last fix (reported to 0.1 mm), from when the
    # recorder has the fixes (it may match the topic after the first statuses)
    checked = [(t, s) for t, s in fixed if t > fixes[0, 0] + 1.5]
    assert len(checked) >= len(fixed) // 2, (len(checked), len(fixed))
    for t, s in checked:
        before = fixes[(fixes[:, 0] > t - 1.5) & (fixes[:, 0] <= t + 0.05)]
        reported = np.array(s["position_mm"].split(","), float)
        assert len(before) and np.hypot(*(before[:, 1:] * 1e3 - reported).T).min() < 0.08, (t, s)
    # and the tracker's fixes follow the ball: each is where the truth was at some moment within LAG_S
    # of it (as received)
    errors = []
    for t, x, y in fixes:
        recent = truth[np.abs(truth[:, 0] - t) <= LAG_S]
        if len(recent):
            errors.append(np.hypot(recent[:, 1] - x, recent[:, 2] - y).min() * 1e3)
    print(f"tracked positions off the truth: median {np.median(errors):.2f} mm, 90th percentile "
          f"{np.percentile(errors, 90):.2f} mm, max {max(errors):.2f} mm ({len(errors)} fixes)")
    assert len(errors) > 100 and np.median(errors) < 2.0, errors
    settings = {s["setting"] for _, s in fixed} - {"stopped"}
    assert len(settings) >= 2, settings  # it tried more than one wave
    assert {level for _, s, level in statuses if s["status"] == "lost"} <= {2}
    assert {level for _, s, level in statuses if s["status"] == "moving"} == {0}
    closest = [np.hypot(truth[:, 1] - x * 1e-3, truth[:, 2] - y * 1e-3).min() * 1e3 for x, y in TARGETS_MM]
    print(f"closest approach to the targets: {closest[0]:.1f} mm, {closest[1]:.1f} mm; "
          f"{len(settings)} waves tried; reached {sum(s['status'] == 'reached' for _, s in fixed)} status reports")


def test_the_closed_loop_carries_the_ball_from_well_to_well_to_two_successive_targets(tmp_path):
    """The ball at the scene's start, beside the middle row's centre site; the targets are the centre
    column's outer sites, first row 0's, then row 2's (through row 1's): the truth comes within 10 mm
    of each in turn, the sequencer reports both reached, and ``rads bag report`` runs on the bag."""
    targets_mm = ((265.0, 79.6), (265.0, 299.0))
    bag = tmp_path / "bag"
    env = ros_environment(fresh_domain_id())
    env["ROS_LOG_DIR"] = str(tmp_path / "ros_log")
    run_s = 50
    targets = [arg for x, y in targets_mm for arg in ("--target", f"{x:g},{y:g}")]
    run = rads_process(["launch", bench_scene(tmp_path), "--sim", *targets, "--record", str(bag), "--duration",
                        str(run_s)], env)
    assert run.finish(timeout=run_s + 90) == 0, run.output()
    output = run.output()
    truth, _fixes, statuses = bag_series(bag)
    (x1, y1), (x2, y2) = np.array(targets_mm) * 1e-3
    first = np.flatnonzero(np.hypot(truth[:, 1] - x1, truth[:, 2] - y1) < 0.010)
    assert len(first), output
    later = truth[first[0]:]
    to_second = np.hypot(later[:, 1] - x2, later[:, 2] - y2)
    start = statuses[0][0]
    print(f"target 1 first within 10 mm at {truth[first[0], 0] - start:.1f} s, target 2 at "
          f"{later[np.argmax(to_second < 0.010), 0] - start:.1f} s (by the recorder's clock from the first "
          f"status); closest to target 2: {to_second.min() * 1e3:.1f} mm")
    print("\n".join(line for line in output.splitlines() if "positioning:" in line))
    assert (to_second < 0.010).any(), output
    reached = {s["target_mm"] for _, s, _ in statuses if s["status"] == "reached"}
    assert reached >= {"265.0,79.6", "265.0,299.0"}, reached
    assert any(s["setting"].startswith("release row0_centre") for _, s, _ in statuses)
    out = tmp_path / "report"
    report = rads_process(["bag", "report", str(bag), "--out", str(out)], env)
    assert report.finish(timeout=120) == 0, report.output()
    assert {"ball.png", "servos.png", "surface.png", "errors.json"} <= {p.name for p in out.iterdir()}
    assert json.loads((out / "errors.json").read_text())["errors"]["compared"] > 100
    print(report.output())
