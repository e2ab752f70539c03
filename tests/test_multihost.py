"""The stack split over two hosts: two network namespaces joined by a veth pair (run as root).

The bench host runs the emulated DYNAMIXEL bus and ``rads launch --nodes driver``; the workstation
host runs the predictor model, the sequencer and the recorder.  Nothing on the workstation
publishes servo states, so the states in its bag can only come from the bench host's driver, over
the link.
"""

from __future__ import annotations

import json
import signal
import sys
from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader

from conftest import SCENES
from ros_helpers import Process, fresh_domain_id, rads_process, ros_env, started_pids
from rads.netns import HostPair, ip
from test_stack import TYPESTORE

BALL = str(SCENES / "lattice_11x15_ball.yaml")


def rads(host, *args: str) -> list[str]:
    return host.command([sys.executable, "-m", "rads.cli", *args])


def bag_messages(bag) -> dict[str, list[tuple[int, object]]]:
    """topic -> [(serialized size in bytes, message)]"""
    topics: dict[str, list] = {}
    with AnyReader([bag], default_typestore=TYPESTORE) as reader:
        for connection, _, raw in reader.messages():
            topics.setdefault(connection.topic, []).append((len(raw), reader.deserialize(raw, connection.msgtype)))
    return topics


def test_the_workstation_records_the_bench_hosts_servo_states_across_the_link(tmp_path):
    env = ros_env(tmp_path, fresh_domain_id())  # LOCALHOST discovery, which --network must lift
    bag = tmp_path / "bag"
    link = tmp_path / "ttyBENCH"
    with HostPair() as hosts:
        bench_host, workstation = hosts.a, hosts.b
        emulator = Process(rads(bench_host, "emulate", "dynamixel", "--scene", BALL, "--link", str(link)), env)
        emulator.wait_for("device:", timeout=20)
        bench = Process(rads(bench_host, "launch", BALL, "--driver", "--port", str(link), "--nodes", "driver",
                             "--network"), env)
        received_before = workstation.received_bytes()
        work = Process(rads(workstation, "launch", BALL, "--driver", "--nodes", "model,sequencer,recorder",
                            "--network", "--record", str(bag), "--duration", "8"), env)
        assert work.finish(timeout=60) == 0, work.output()
        received = workstation.received_bytes() - received_before
        assert bench.finish(timeout=30, sig=signal.SIGINT) == 0, bench.output()
        assert emulator.finish(timeout=10, sig=signal.SIGINT) == 0, emulator.output()
        assert not bench_host.pids() and not workstation.pids()
    assert not [line for line in ip("netns", "list").splitlines() if bench_host.namespace in line
                or workstation.namespace in line]
    assert set(started_pids(bench.output())) == {"rads_driver"}
    assert set(started_pids(work.output())) == {"rads_model", "rads_sequencer", "rads_recorder"}
    assert "driver are expected on other hosts" in work.output()

    topics = bag_messages(bag)
    states = [message for _, message in topics["/rads/servo/state"]]
    assert len(states) > 100, {topic: len(messages) for topic, messages in topics.items()}
    names = ["row0_left", "row0_centre", "row0_right", "row1_left", "row1_centre", "row1_right",
             "row2_left", "row2_centre", "row2_right"]
    assert all(list(s.name) == names and len(s.effort) == len(names) for s in states)  # the driver's contract
    positions = np.degrees([s.position for s in states])
    # the workstation's sequencer moved the emulated servos from their centre (0 deg) into its 30 +/- 15 deg
    assert np.all(positions.max(axis=0) - positions.min(axis=0) > 10), (positions.min(axis=0), positions.max(axis=0))
    assert np.all((positions[-1] > 14) & (positions[-1] < 46)), positions[-1]
    diagnostics = [m for _, m in topics["/diagnostics"]]
    assert any(status.name == f"rads_driver: dynamixel on {link}" for m in diagnostics for status in m.status)
    assert "/rads/model/surface" in topics, f"the predictor on the workstation published no surface:\n{work.output()}"
    # every state crossed the veth link: its bytes arrived on the workstation's interface
    assert received > sum(size for size, _ in topics["/rads/servo/state"])


def test_nodes_names_a_part_of_the_plan_and_rejects_what_the_plan_lacks(tmp_path):
    from rads.cli import build_parser
    from rads.launch_options import multihost_options
    from rads.stack import StackOptions, plan_stack
    from rads_model.scene import load_scene

    def plan(*argv: str):
        args = build_parser().parse_args(["launch", BALL, *argv])
        return plan_stack(load_scene(BALL), StackOptions(Path(BALL), driver=args.driver, tracking=False,
                                                         record_dir=tmp_path / "bag" if args.record else None,
                                                         **multihost_options(args)))

    workstation = plan("--driver", "--nodes", "rads_model, sequencer,recorder", "--record", "b",
                       "--max-bag-size", "100000", "--compression", "zstd", "--use-sim-time")
    specs = {spec.name: spec for spec in workstation.specs}
    assert list(specs) == ["rads_model", "rads_recorder", "rads_sequencer"]
    assert specs["rads_model"].parameters["mode"] == "predictor"
    assert specs["rads_sequencer"].parameters["wait_for_subscribers"] == 2  # the driver elsewhere, the recorder
    assert specs["rads_recorder"].parameters["max_bag_size"] == 100000
    assert specs["rads_recorder"].parameters["compression"] == "zstd"
    assert all(spec.parameters["use_sim_time"] is True for spec in workstation.specs)
    assert [spec.name for spec in plan("--driver", "--nodes", "driver").specs] == ["rads_driver"]
    assert "use_sim_time" not in plan("--driver", "--nodes", "driver").specs[0].parameters
    for argv, complaint in [(["--nodes", "driver"], "driver not in this run's plan"),
                            (["--driver", "--nodes", "model,trackr"], "trackr not in this run's plan"),
                            (["--nodes", " , "], "no node named"),
                            (["--max-bag-duration", "5"], "--max-bag-duration: only with --record")]:
        try:
            plan(*argv)
        except ValueError as error:
            assert complaint in str(error), error
        else:
            raise AssertionError(f"{argv} was accepted")


PUBLISHER = """
import time, rclpy
from sensor_msgs.msg import JointState
from rads_model.ros_support import RELIABLE_QOS
rclpy.init()
node = rclpy.create_node("discovery_test_publisher")
publisher = node.create_publisher(JointState, "/rads/servo/command", RELIABLE_QOS)
try:
    while True:
        publisher.publish(JointState(name=["k"], position=[1.5]))
        time.sleep(0.02)
except KeyboardInterrupt:
    pass
"""


def test_nodes_find_each_other_through_a_discovery_server_and_not_without_it(tmp_path):
    domain_id = fresh_domain_id()
    env = ros_env(tmp_path, domain_id)
    port = 21000 + domain_id  # one per domain: test sessions running at the same time do not share a server
    server = rads_process(["discovery-server", "--address", "127.0.0.1", "--port", str(port)], env)
    clients = dict(env, ROS_DISCOVERY_SERVER=f"127.0.0.1:{port}", ROS_SUPER_CLIENT="TRUE")
    echo = rads_process(["topic", "echo", "/rads/servo/command", "--once", "--json", "--timeout", "30"], clients)
    stray = rads_process(["topic", "echo", "/rads/servo/command", "--once", "--json", "--timeout", "2"],
                         dict(clients, ROS_DISCOVERY_SERVER=f"127.0.0.1:{port + 1}"))  # no server there
    server.wait_for("Server is running", timeout=20)
    # the publisher, a client too, in a process of its own: Fast DDS keeps a process's first discovery
    # settings, so a client in the test process would not find later tests' nodes
    publisher = Process([sys.executable, "-c", PUBLISHER], clients)
    try:
        assert echo.finish(timeout=40) == 0, echo.output()
    finally:
        publisher.finish(timeout=10, sig=signal.SIGINT)
    assert json.loads(echo.lines[-1])["position"] == [1.5]
    assert stray.finish(timeout=20) != 0, stray.output()
    assert server.finish(timeout=10, sig=signal.SIGINT) == 0, server.output()
