"""The driver node over a real pty: diagnostics through a device loss, target lifetime on the wire,
services, state contract."""

from __future__ import annotations

import math
import signal
import time

from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger

from conftest import SCENES
from ros_helpers import Peer, fresh_domain_id, node_process, ros_env
from rads_driver import dynamixel as dxl
from rads_driver.emulators.dynamixel_emulator import DynamixelEmulator
from rads_model.ros_support import RELIABLE_QOS

BALL = str(SCENES / "lattice_11x15_ball.yaml")
NAMES = ["row0_left", "row0_centre", "row0_right", "row1_left", "row1_centre", "row1_right",
         "row2_left", "row2_centre", "row2_right"]


def writes_since(emulator, since: float) -> list:
    return [p for t, p in list(emulator.packet_log) if t >= since and p.instruction in (dxl.WRITE, dxl.SYNC_WRITE)]


def test_driver_node_reports_error_then_ok_across_a_device_loss(tmp_path):
    domain_id = fresh_domain_id()
    env = ros_env(tmp_path, domain_id)
    with DynamixelEmulator(ids=range(1, 10), link_path=tmp_path / "ttyUSB0") as emulator:
        driver = node_process("rads_driver.node", env, f"scene:={BALL}", f"port:={emulator.path}",
                              "diagnostics_rate_hz:=5.0", "watchdog_s:=5.0")
        peer = Peer(domain_id)
        states, levels = [], []
        try:
            publisher = peer.node.create_publisher(JointState, "/rads/servo/command", RELIABLE_QOS)
            peer.node.create_subscription(JointState, "/rads/servo/state", states.append, RELIABLE_QOS)
            peer.node.create_subscription(DiagnosticArray, "/diagnostics",
                                          lambda m: levels.append(m.status[0].level[0]), 10)
            peer.spin_until(lambda: len(states) > 5 and 0 in levels, 30, "states and an OK diagnostic")
            state = states[-1]
            assert len(state.name) == 9 and len(state.velocity) == 9 and len(state.effort) == 9
            peer.spin_until(lambda: publisher.get_subscription_count() >= 1, 10, "the driver's subscription")
            command = JointState(name=NAMES, position=[math.radians(33)] * len(NAMES))
            for _ in range(20):
                publisher.publish(command)
                peer.executor.spin_once(timeout_sec=0.02)
            peer.spin_until(lambda: abs(emulator.goal_rad(4) - math.radians(33)) < 2e-3, 10, "the goal")
            publisher.publish(JointState(name=["row1_left"], position=[math.nan]))
            emulator.vanish()
            levels.clear()
            peer.spin_until(lambda: 2 in levels, 10, "an ERROR diagnostic")
            count = len(states)
            emulator.reappear()
            levels.clear()
            peer.spin_until(lambda: 0 in levels and len(states) > count + 10, 15, "OK again and new states")
            back = time.monotonic()
            publisher.publish(JointState())  # an empty message is no command
            publisher.publish(JointState(name=["row1_left"], position=[math.radians(20)]))  # partial: refused
            peer.spin_until(lambda: len(states) > count + 60, 15, "half a second of states")
            assert writes_since(emulator, back) == [], "a target was sent after the reconnect without a command"
            assert abs(emulator.goal_rad(4) - math.radians(33)) < 2e-3  # nothing stale or NaN was sent
            estop = peer.node.create_client(Trigger, "/rads_driver/estop")
            assert peer.call(estop, Trigger.Request()).success
            peer.spin_until(lambda: all(s.table[64] == 0 for s in emulator.servos.values()), 5, "torque off")
            enable = peer.node.create_client(SetBool, "/rads_driver/enable_torque")
            assert peer.call(enable, SetBool.Request(data=True)).success
            released = time.monotonic()
            peer.spin_until(lambda: len(states) > count + 120, 15, "states after the release")
            assert writes_since(emulator, released) == [], "the release alone moved the servos"
            command = JointState(name=NAMES, position=[math.radians(28)] * len(NAMES))
            peer.spin_until(lambda: publisher.publish(command) or all(s.table[64] == 1 for s in emulator.servos.values())
                            and abs(emulator.goal_rad(4) - math.radians(28)) < 2e-3, 10,
                            "torque on and the fresh goal")
        finally:
            peer.close()
        assert driver.finish(sig=signal.SIGINT) == 0, driver.output()
    output = driver.output()
    assert "bus status ERROR: disconnected" in output and "bus status OK: running" in output
    assert "rejected command (non_finite" in output
    assert "rejected command (incomplete" in output and "after reconnect" in output
