"""Closed-loop positioning end to end: ``rads launch --sim --target ... --target ...`` as real processes.

The model node rolls the simulated ball (``/rads/model/ball``), the synthetic camera renders it, the
tracker finds it, the sequencer in closed-loop mode moves it with its waves, the recorder writes the
bag; the ball's truth in the bag must come within 10 mm of each target in turn.
"""

from __future__ import annotations

import re
import signal

import numpy as np
from rosbags.highlevel import AnyReader

from conftest import SCENES
from ros_helpers import fresh_domain_id, rads_process
from rads.bagfile import TYPESTORE
from rads.stack import ros_environment

BALL = SCENES / "lattice_11x15_ball.yaml"
#: Two targets the ball can rest at on the 11x15 bench, from its start at (262.5, 192.5) mm.
TARGETS_MM = ((245.0, 180.0), (275.0, 200.0))
WITHIN_M = 0.010
RUN_S = 60


def bag_series(bag) -> dict[str, list]:
    """topic -> [(stamp s, message)] for the ball truth and the positioner's diagnostics."""
    out: dict[str, list] = {}
    with AnyReader([bag], default_typestore=TYPESTORE) as reader:
        connections = [c for c in reader.connections if c.topic in ("/rads/model/ball", "/diagnostics")]
        for connection, _, raw in reader.messages(connections=connections):
            message = reader.deserialize(raw, connection.msgtype)
            stamp = message.header.stamp.sec + message.header.stamp.nanosec * 1e-9
            out.setdefault(connection.topic, []).append((stamp, message))
    return out


def test_the_ball_reaches_two_successive_targets_through_the_stack(tmp_path):
    bag = tmp_path / "bag"
    env = ros_environment(fresh_domain_id())
    env["ROS_LOG_DIR"] = str(tmp_path / "ros_log")
    targets = [arg for x, y in TARGETS_MM for arg in ("--target", f"{x:g},{y:g}")]
    run = rads_process(["launch", str(BALL), "--sim", *targets, "--record", str(bag), "--duration", str(RUN_S)], env)
    second = re.escape(f"positioning: target ({TARGETS_MM[1][0]:.1f}, {TARGETS_MM[1][1]:.1f}) mm")
    try:
        run.wait_for(second, timeout=RUN_S + 30)
        run.wait_for(second + r"[\s\S]*positioning: reached", timeout=RUN_S + 30)
    finally:
        status = run.finish(timeout=60, sig=signal.SIGINT)
    output = run.output()
    assert status == 0, output
    assert re.search(r"closed loop: regime map \S+lattice_11x15_ball\.regimes\.csv \(\d+ settings\)", output), output
    series = bag_series(bag)
    truth = np.array([(t, m.point.x, m.point.y) for t, m in series["/rads/model/ball"]])
    reached_at = -np.inf
    for x_mm, y_mm in TARGETS_MM:
        later = truth[truth[:, 0] > reached_at]
        near = np.hypot(later[:, 1] - x_mm * 1e-3, later[:, 2] - y_mm * 1e-3) <= WITHIN_M
        assert near.any(), f"the ball never came within 10 mm of ({x_mm}, {y_mm}) mm after {reached_at:.1f} s"
        reached_at = later[np.argmax(near), 0]
    statuses = [(t, s) for t, a in series["/diagnostics"] for s in a.status if s.name == "rads_sequencer: positioning"]
    reached = [s for _, s in statuses if s.values[0].value == "reached"]
    assert {s.message.split("target ")[1].split(" mm")[0] for s in reached} == \
        {f"({x:.1f}, {y:.1f})" for x, y in TARGETS_MM}
