"""The sequencer's closed-loop mode as a real process, fed ball positions and targets by a test peer."""

from __future__ import annotations

import math
import re
import signal
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from sensor_msgs.msg import JointState

from conftest import SCENES
from ros_helpers import Peer, fresh_domain_id, node_process, ros_env
from rads_model.ros_support import RELIABLE_QOS

BALL = str(SCENES / "lattice_11x15_ball.yaml")
CENTRE = math.radians(30.0)


def point(x, y, node, frame="rads_lattice") -> PointStamped:
    message = PointStamped()
    message.header.stamp = node.get_clock().now().to_msg()
    message.header.frame_id = frame
    message.point.x, message.point.y = float(x), float(y)
    return message


def test_closed_loop_moves_rests_at_the_target_takes_new_targets_and_reports_a_lost_ball(tmp_path):
    domain_id = fresh_domain_id()
    env = ros_env(tmp_path, domain_id)
    sequencer = node_process("rads_control.node", env, f"scene:={BALL}", "closed_loop:=true",
                             "target_mm:=[200.0, 150.0]", "tolerance_mm:=8.0")
    peer = Peer(domain_id)
    commands, statuses = [], []
    where = {"xy": (0.30, 0.25)}

    def on_diagnostics(array):
        statuses.extend((time.monotonic(), s) for s in array.status if s.name == "rads_sequencer: positioning")

    try:
        node = peer.node
        names = []
        node.create_subscription(JointState, "/rads/servo/command", lambda m: names.append(list(m.name))
                                 or commands.append((time.monotonic(), np.array(m.position))), RELIABLE_QOS)
        node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 10)
        fixes = node.create_publisher(PointStamped, "/rads/ball/position", 10)
        targets = node.create_publisher(PointStamped, "/rads/ball/target", 10)
        feeding = {"on": True}
        node.create_timer(0.05, lambda: feeding["on"] and fixes.publish(point(*where["xy"], node)))

        def status_since(t0):
            return [s for t, s in statuses if t > t0]

        def wait_status(text, t0, timeout=20.0):
            peer.spin_until(lambda: any(s.values[0].value == text for s in status_since(t0)), timeout,
                            f"status {text}")
            return time.monotonic()

        # far from the target: a travelling wave runs
        start = time.monotonic()
        moving_at = wait_status("moving", start, 30.0)
        peer.spin_until(lambda: len([c for t, c in commands if t > moving_at]) > 150, 20, "wave commands")
        wave = np.array([c for t, c in commands if t > moving_at])
        assert np.degrees(np.ptp(wave, axis=0)).max() > 5.0  # the rows swing
        moving = next(s for s in status_since(start) if s.values[0].value == "moving")
        assert moving.level == bytes([0]) and "target (200.0, 150.0) mm" in moving.message

        # at the target: it stops, repeating its last wave command (the servos hold still)
        where["xy"] = (0.2005, 0.1502)
        reached_at = wait_status("reached", moving_at)
        peer.spin_until(lambda: len([c for t, c in commands if t > reached_at + 0.3]) > 50, 20, "held commands")
        held = np.array([c for t, c in commands if t > reached_at + 0.3])
        assert np.ptp(held, axis=0).max() == 0.0
        assert np.abs(held[0] - CENTRE).max() > 0  # held where the wave was, not sent back to the centre
        assert any(np.array_equal(c, held[0]) for t, c in commands if moving_at < t < reached_at)

        # a new target on /rads/ball/target: moving again
        targets.publish(point(0.25, 0.15, node))
        new_target_at = wait_status("moving", reached_at)
        assert any("target (250.0, 150.0) mm" in s.message for s in status_since(new_target_at - 1.0))

        # a target at the middle hold site, the ball at rest in its basin: of the sites there (row1_centre,
        # its column of servos, its row of servos) the one opening the fewest servos holds it:
        # row1_centre fully open, every other servo at the centre
        where["xy"] = (0.265, 0.16)
        targets.publish(point(0.265, 0.1893, node))
        pose = np.full(len(names[-1]), CENTRE)
        pose[names[-1].index("row1_centre")] = math.radians(60.0)  # fully open
        peer.spin_until(lambda: any(np.allclose(c, pose, atol=1e-12) for t, c in commands if t > new_target_at),
                        20, "the hold site's pose")
        where["xy"] = (0.2651, 0.1890)  # rolled in
        held_at = wait_status("reached", new_target_at)
        peer.spin_until(lambda: len([c for t, c in commands if t > held_at + 0.3]) > 30, 20, "held commands")
        assert all(np.allclose(c, pose, atol=1e-12) for t, c in commands if t > held_at)

        # no more fixes: the ball is lost (ERROR), the servos hold still
        feeding["on"] = False
        lost_at = wait_status("lost", held_at)
        lost = next(s for s in status_since(held_at) if s.values[0].value == "lost")
        assert lost.level == bytes([2])
        peer.spin_until(lambda: len([c for t, c in commands if t > lost_at + 0.3]) > 30, 20, "commands when lost")
        assert np.ptp(np.array([c for t, c in commands if t > lost_at + 0.3]), axis=0).max() == 0.0

        # run-time parameters: the wave is the closed loop's; targets may change
        set_parameters = node.create_client(SetParameters, "/rads_sequencer/set_parameters")
        frequency = ParameterMsg(name="frequency_hz", value=ParameterValue(
            type=ParameterType.PARAMETER_DOUBLE, double_value=1.0))
        result = peer.call(set_parameters, SetParameters.Request(parameters=[frequency])).results[0]
        assert not result.successful and "closed loop chooses the wave" in result.reason
        odd = ParameterMsg(name="target_mm", value=ParameterValue(
            type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=[1.0, 2.0, 3.0]))
        result = peer.call(set_parameters, SetParameters.Request(parameters=[odd])).results[0]
        assert not result.successful and "pairs" in result.reason
        good = ParameterMsg(name="target_mm", value=ParameterValue(
            type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=[260.0, 170.0]))
        assert peer.call(set_parameters, SetParameters.Request(parameters=[good])).results[0].successful
    finally:
        peer.close()
    assert sequencer.finish(sig=signal.SIGINT) == 0, sequencer.output()
    output = sequencer.output()
    assert re.search(r"closed loop: regime map \S+/scenes/lattice_11x15_ball\.regimes\.csv \(14 settings\)", output)
    assert re.search(r"positioning: reached: ball \(200\.5, 150\.2\) mm, target \(200\.0, 150\.0\) mm, 0\.5 mm off",
                     output), output
    assert "positioning: target (265.0, 189.3) mm, hold site 'row1_centre'" in output
    assert "positioning: lost" in output
    assert "positioning: target (260.0, 170.0) mm" in output
