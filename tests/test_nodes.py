"""Node behaviour seen from another real ROS process: bad commands, run-time parameters, services."""

from __future__ import annotations

import math
import re
import signal
import sys
import time

import numpy as np
import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from sensor_msgs.msg import JointState, PointCloud2
from std_srvs.srv import Trigger

from conftest import ROOT, SCENES
from ros_helpers import Peer, Process, fresh_domain_id, node_process, ros_env
from rads_model.ros_support import RELIABLE_QOS

BALL = str(SCENES / "lattice_11x15_ball.yaml")


@pytest.fixture
def domain(tmp_path):
    domain_id = fresh_domain_id()
    return domain_id, ros_env(tmp_path, domain_id)


def command(names, positions) -> JointState:
    message = JointState()
    message.name, message.position = list(names), [float(p) for p in positions]
    return message


def test_bad_commands_are_rejected_and_do_not_crash_the_model(domain):
    domain_id, env = domain
    model = node_process("rads_model.node", env, f"scene:={BALL}", "mode:=plant")
    peer = Peer(domain_id)
    try:
        publisher = peer.node.create_publisher(JointState, "/rads/servo/command", RELIABLE_QOS)
        peer.node.create_subscription(JointState, "/rads/servo/state", peer.received.append, RELIABLE_QOS)
        peer.spin_until(lambda: publisher.get_subscription_count() >= 1 and peer.received, 30, "the model node")
        bad = [command(["row0_left"], [math.nan]), command(["row0_left"], [math.inf]),
               command(["ghost"], [0.3]), command(["row0_left"], [math.radians(90)]),
               command(["row0_left", "row0_right"], [0.3])]
        for message in bad:
            publisher.publish(message)
        target = math.radians(40)
        publisher.publish(command(["row0_left"], [target]))
        index = lambda m: list(m.name).index("row0_left")  # noqa: E731
        peer.spin_until(lambda: abs(peer.received[-1].position[index(peer.received[-1])] - target) < 1e-9,
                        15, "the plant to reach the good command")
        positions = np.array([m.position for m in peer.received])
        velocities = np.array([m.velocity for m in peer.received])
        assert np.isfinite(positions).all() and np.isfinite(velocities).all()
        assert positions.max() <= math.radians(60) + 1e-9
        # rate-limited at 120 deg/s whatever the plant's step times were: each reported velocity is the
        # step over its time, and the servo goes from 30 deg straight to the target, never past it
        assert np.abs(velocities).max() <= math.radians(120) * (1 + 1e-12)
        row0_left = positions[:, index(peer.received[-1])]
        assert row0_left[0] == pytest.approx(math.radians(30), abs=1e-12)
        assert row0_left[-1] == pytest.approx(target, abs=1e-12)
        assert np.all(np.diff(row0_left) >= 0) and row0_left.max() <= target + 1e-12
        others = np.delete(positions, index(peer.received[-1]), axis=1)
        assert np.all(others == others[0])  # the rejected commands moved nothing
    finally:
        peer.close()
    assert model.finish(sig=signal.SIGINT) == 0, model.output()
    summary = re.search(r"commands accepted (\d+), rejected (\{.*\})", model.output())
    assert summary, model.output()
    assert int(summary.group(1)) == 1
    assert summary.group(2) == "{'non_finite': 2, 'unknown_name': 1, 'out_of_range': 1, 'malformed': 1}"
    assert "rejected command (non_finite" in model.output()


def stamp_ns(message) -> int:
    return message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec


def _double(name: str, value: float) -> ParameterMsg:
    return ParameterMsg(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value))


def test_sequencer_parameters_and_services_at_run_time(domain):
    domain_id, env = domain
    sequencer = node_process("rads_control.node", env, f"scene:={BALL}")
    peer = Peer(domain_id)
    try:
        peer.node.create_subscription(JointState, "/rads/servo/command", peer.received.append, RELIABLE_QOS)
        peer.spin_until(lambda: len(peer.received) > 20, 30, "commands from the sequencer")
        set_parameters = peer.node.create_client(SetParameters, "/rads_sequencer/set_parameters")
        result = peer.call(set_parameters, SetParameters.Request(parameters=[_double("amplitude_deg", 40.0)]))
        assert not result.results[0].successful
        assert "sequence.amplitude_deg" in result.results[0].reason
        result = peer.call(set_parameters, SetParameters.Request(parameters=[_double("amplitude_deg", 5.0)]))
        assert result.results[0].successful, result.results[0].reason
        changed_ns = time.time_ns()  # the change was made before the reply: later commands are the new wave
        after = lambda: [m for m in peer.received if stamp_ns(m) > changed_ns]  # noqa: E731
        peer.spin_until(lambda: len(after()) >= 150, 30, "commands after the change")
        swing = np.degrees(np.ptp([m.position[0] for m in after()]))
        # +/-5 deg now, not +/-15; 1.5 s or more of a 2 s sine spans more than its amplitude
        assert 5.0 < swing <= 10.0 + 1e-6
        stop = peer.node.create_client(Trigger, "/rads_sequencer/stop")
        assert peer.call(stop, Trigger.Request()).success
        stopped_at_ns = time.time_ns()
        # Messages already in flight are delivered; then the stream must go quiet.
        peer.drain(quiet_s=0.5, timeout=5.0, what="after ~/stop")
        count = len(peer.received)
        assert stamp_ns(peer.received[-1]) <= stopped_at_ns  # nothing stamped after the stop reply
        reverse = peer.node.create_client(Trigger, "/rads_sequencer/reverse")
        reply = peer.call(reverse, Trigger.Request())
        assert reply.success and reply.message == "travelling_backward"
        start = peer.node.create_client(Trigger, "/rads_sequencer/start")
        assert peer.call(start, Trigger.Request()).success
        peer.spin_until(lambda: len(peer.received) > count + 20, 30, "commands after start")
    finally:
        peer.close()
    assert sequencer.finish(sig=signal.SIGINT) == 0, sequencer.output()
    assert "sequence changed: {'amplitude_deg': 5.0}" in sequencer.output()
    assert re.search(r"send lateness p50 [\d.]+ ms, p99 [\d.]+ ms", sequencer.output())


def test_a_node_prints_its_threads_stacks_on_sigusr1_and_runs_on(domain):
    domain_id, env = domain
    sequencer = node_process("rads_control.node", env, f"scene:={BALL}")
    peer = Peer(domain_id)
    try:
        peer.node.create_subscription(JointState, "/rads/servo/command", peer.received.append, RELIABLE_QOS)
        peer.spin_until(lambda: len(peer.received) > 5, 30, "commands from the sequencer")
        # its deadline loop sends before the main thread has finished starting (on a loaded machine
        # seconds before): once the start line is out, the main thread is on its way to the executor
        sequencer.wait_for(r"rads_sequencer\]: scene lattice_11x15_ball", timeout=30)
        for _ in range(5):
            sequencer.popen.send_signal(signal.SIGUSR1)
            try:
                sequencer.wait_for(r"in spin", timeout=3)  # the main thread, in the executor
                break
            except AssertionError:
                continue
        sequencer.wait_for(r"in spin", timeout=1)
        sequencer.wait_for(r"in _run", timeout=10)  # the deadline loop's thread
        count = len(peer.received)
        peer.spin_until(lambda: len(peer.received) > count + 20, 30, "commands after the stack dump")
    finally:
        peer.close()
    assert sequencer.finish(sig=signal.SIGINT) == 0, sequencer.output()
    assert re.search(r"published \d+ commands", sequencer.output())


@pytest.mark.parametrize("flags", [["--no-rclpy-signals"], ["--finalizers"], ["--no-rclpy-signals", "--finalizers"]])
def test_ctrl_c_ends_a_node_whatever_rclpy_does_with_it(domain, flags):
    """Nothing but Python's handler sees the Ctrl-C, or its KeyboardInterrupt is lost in a finalizer."""
    _, env = domain
    node = Process([sys.executable, str(ROOT / "tests" / "idle_node.py"), *flags], env)
    node.wait_for(r"idle node spinning", timeout=30)
    time.sleep(0.5)
    assert node.finish(sig=signal.SIGINT, timeout=10) == 0, node.output()
    assert "idle node closed" in node.output()


def test_model_node_publishes_the_solved_net_surface(domain):
    domain_id, env = domain
    model = node_process("rads_model.node", env, f"scene:={BALL}", "mode:=plant", "fidelity:=net")
    peer = Peer(domain_id)
    clouds: list = []
    try:
        publisher = peer.node.create_publisher(JointState, "/rads/servo/command", RELIABLE_QOS)
        peer.node.create_subscription(PointCloud2, "/rads/model/surface", clouds.append, RELIABLE_QOS)
        peer.spin_until(lambda: publisher.get_subscription_count() >= 1 and clouds, 30, "the model's surface")
        publisher.publish(command(["row1_centre"], [math.radians(55)]))
        fields = lambda cloud: np.frombuffer(bytes(cloud.data), np.float32).reshape(-1, len(cloud.fields))  # noqa: E731
        peer.spin_until(lambda: np.abs(fields(clouds[-1])[:, 2]).max() > 1e-3, 20, "the skin to move out of plane")
    finally:
        peer.close()
    assert model.finish(sig=signal.SIGINT) == 0, model.output()
    z = fields(clouds[-1])[:, 2].reshape(11, 15)
    assert np.isfinite(z).all()
    assert np.all(z[0] == 0) and np.all(z[:, 0] == 0)  # the suspended sides stay on the frame
    assert "unsolved surfaces 0" in model.output()


def test_latest_worker_runs_the_newest_item_and_drops_the_rest():
    import threading

    from rads_model.ros_support import LatestWorker

    done, started, release = [], threading.Event(), threading.Event()

    def job(item):
        started.set()
        release.wait(5)
        done.append(item)
    worker = LatestWorker(job, "test")
    worker.submit(0)  # starts at once, then blocks on release
    assert started.wait(5)
    for item in range(1, 6):
        worker.submit(item)  # each replaces the one before: only 5 survives
    release.set()
    end = time.monotonic() + 5
    while len(done) < 2 and time.monotonic() < end:
        time.sleep(0.01)
    worker.stop()
    assert done == [0, 5] and worker.dropped == 4
