"""Closed-loop positioning through real processes: ``rads launch --sim --target ... --target ...``.

The model node rolls the simulated ball (``/rads/model/ball``), the synthetic camera renders it, the
tracker finds it, the sequencer in closed-loop mode chooses its waves from the tracked positions, the
recorder writes the bag.  Checked: the loop closes (the sequencer positions from the tracker's fixes,
which agree with where the ball was a moment before, and it changes its wave as it learns), and its
status is in the bag.  Whether the ball gets within 10 mm of the targets is printed, not asserted:
on this bench's simulated skin it mostly does not (see the README).
"""

from __future__ import annotations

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
#: Seconds a reported position may lag the truth.
LAG_S = 0.3


def bag_series(bag):
    """Ball truth (n, 3) [stamp s, x m, y m] and the positioner's statuses [(stamp s, {key: value}, level)]."""
    truth, statuses = [], []
    with AnyReader([bag], default_typestore=TYPESTORE) as reader:
        connections = [c for c in reader.connections if c.topic in ("/rads/model/ball", "/diagnostics")]
        for connection, _, raw in reader.messages(connections=connections):
            message = reader.deserialize(raw, connection.msgtype)
            stamp = message.header.stamp.sec + message.header.stamp.nanosec * 1e-9
            if connection.topic == "/rads/model/ball":
                truth.append((stamp, message.point.x, message.point.y))
            else:
                statuses += [(stamp, {v.key: v.value for v in s.values}, int(s.level)) for s in message.status
                             if s.name == NAME]
    return np.array(truth), statuses


def test_the_closed_loop_runs_through_camera_tracker_and_sequencer(tmp_path):
    bag = tmp_path / "bag"
    env = ros_environment(fresh_domain_id())
    env["ROS_LOG_DIR"] = str(tmp_path / "ros_log")
    targets = [arg for x, y in TARGETS_MM for arg in ("--target", f"{x:g},{y:g}")]
    run = rads_process(["launch", str(BALL), "--sim", *targets, "--record", str(bag), "--duration", str(RUN_S)], env)
    assert run.finish(timeout=RUN_S + 90) == 0, run.output()
    output = run.output()
    assert "[launch] closed loop: the sequencer positions the ball at (245, 180) mm, then (275, 200) mm" in output
    assert re.search(r"closed loop: regime map \S+lattice_11x15_ball\.regimes\.csv \(16 settings\)", output), output
    assert re.search(r"positioning: moving: ball \([\d.]+, [\d.]+\) mm, target \(245\.0, 180\.0\) mm", output), output
    truth, statuses = bag_series(bag)
    assert len(truth) > 100 and statuses, output
    fixed = [(t, s) for t, s, _ in statuses if s["position_mm"] != "-"]
    assert len(fixed) >= RUN_S // 2, output  # the tracker's fixes reached the sequencer all along
    # the position the sequencer acts on is the ball's: where the truth was at some moment of the last
    # LAG_S (the camera's frame period, the tracker and the status period lie between them)
    errors = []
    for t, s in fixed:
        recent = truth[(truth[:, 0] > t - LAG_S) & (truth[:, 0] <= t)]
        if len(recent):
            reported = np.array(s["position_mm"].split(","), float)
            errors.append(np.hypot(*(recent[:, 1:] * 1e3 - reported).T).min())
    assert errors, "no reported position while the model published the ball"
    assert max(errors) < 3.0, errors
    settings = {s["setting"] for _, s in fixed} - {"stopped"}
    assert len(settings) >= 2, settings  # it tried more than one wave
    assert {level for _, s, level in statuses if s["status"] == "lost"} <= {2}
    assert {level for _, s, level in statuses if s["status"] == "moving"} == {0}
    closest = [np.hypot(truth[:, 1] - x * 1e-3, truth[:, 2] - y * 1e-3).min() * 1e3 for x, y in TARGETS_MM]
    print(f"closest approach to the targets: {closest[0]:.1f} mm, {closest[1]:.1f} mm; "
          f"{len(settings)} waves tried; reached {sum(s['status'] == 'reached' for _, s in fixed)} status reports")
