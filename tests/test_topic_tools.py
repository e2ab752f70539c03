"""rads topic list|echo|hz, rads node list, rads param get|set against a live stack over real DDS."""

from __future__ import annotations

import json
import math
import re
import signal

import pytest
import yaml

from conftest import SCENES
from ros_helpers import Process, fresh_domain_id, rads_process, ros_env
from rads.topic_tools import RateWindow, coerce, message_to_dict
from rads_model.scene import load_scene

BALL = str(SCENES / "lattice_11x15_ball.yaml")


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    """A simulated bench running for the module's tests: (environment, launch process)."""
    env = ros_env(tmp_path_factory.mktemp("topic_tools"), fresh_domain_id())
    launch = rads_process(["launch", BALL, "--sim", "--no-camera", "--duration", "150"], env)
    Process.started.remove(launch)  # outlives each test on purpose: this fixture stops it
    try:
        launch.wait_for(r"\[rads_sequencer\].*scene lattice_11x15_ball", timeout=60)
        launch.wait_for(r"\[rads_model\].*plant mode", timeout=60)
        yield env, launch
    finally:
        code = launch.finish(sig=signal.SIGINT, timeout=60)
    assert code == 0, launch.output()


def run(env, *args, timeout=90):
    process = rads_process(list(args), env)
    return process, process.finish(timeout=timeout)


def run_together(env, *commands, timeout=90):
    """Independent commands at the same time (each mostly waits on discovery): [(process, code)]."""
    processes = [rads_process(list(command), env) for command in commands]
    return [(process, process.finish(timeout=timeout)) for process in processes]


def test_message_to_dict_nests_messages_lists_arrays_and_maps_non_finite_numbers_for_json():
    from sensor_msgs.msg import JointState, PointCloud2, PointField

    state = JointState(name=["a", "b"], position=[1.0, math.nan], velocity=[math.inf, 0.5])
    state.header.stamp.sec, state.header.frame_id = 3, "f"
    data = message_to_dict(state)
    assert data["header"] == {"stamp": {"sec": 3, "nanosec": 0}, "frame_id": "f"}
    assert data["name"] == ["a", "b"] and data["position"][0] == 1.0 and math.isnan(data["position"][1])
    assert message_to_dict(state, finite_only=True)["velocity"] == [None, 0.5]
    cloud = PointCloud2(fields=[PointField(name="x", offset=0, datatype=7, count=1)], data=bytes([1, 2, 255]))
    as_dict = message_to_dict(cloud)
    assert as_dict["data"] == [1, 2, 255] and as_dict["fields"][0]["name"] == "x"
    json.dumps(message_to_dict(cloud, finite_only=True))  # plain data all the way down
    assert message_to_dict(cloud, arrays=False)["data"] == "<sequence of 3>"


def test_rate_window_and_parameter_coercion():
    window = RateWindow(size=3)
    assert window.line() is None
    for t in (0.0, 0.1, 0.2, 0.3, 0.5):
        window.add(t)
    assert window.times == [0.2, 0.3, 0.5] and window.total == 5
    assert window.line().startswith("average rate: 6.667 Hz  min 0.1000 s  max 0.2000 s")
    assert coerce(1, "double") == 1.0 and isinstance(coerce(1, "double"), float)
    assert coerce([0, 2], "double_array") == [0.0, 2.0]
    assert coerce(True, "double") is True and coerce(2, "integer") == 2  # nothing else is converted


def test_echo_once_json_prints_one_state_with_the_scene_joints(stack):
    env, _ = stack
    process, code = run(env, "topic", "echo", "/rads/servo/state", "--once", "--json", "--timeout", "30")
    assert code == 0, process.output()
    (line,) = [line for line in process.lines if line.startswith("{")]
    state = json.loads(line)
    names = [a.name for a in load_scene(BALL).actuators]
    assert len(state["name"]) == 9 and state["name"] == names
    assert len(state["position"]) == 9 and all(isinstance(v, float) for v in state["position"])
    stamp = state["header"]["stamp"]
    assert (stamp["sec"] * 10**9 + stamp["nanosec"]) % 10_000_000 == 0  # a step of the plant's simulated time


def test_echo_prints_yaml_documents(stack):
    env, _ = stack
    process, code = run(env, "topic", "echo", "/rads/model/surface", "--once", "--no-arr", "--timeout", "30")
    assert code == 0, process.output()
    text = process.output()
    assert text.rstrip().endswith("---")
    # the stream merges stdout with the node's log lines on stderr: the document starts at its header
    document = text[text.index("header:"):]
    cloud = yaml.safe_load(document.rstrip().removesuffix("---"))
    assert cloud["header"]["frame_id"] == "rads_lattice" and cloud["width"] == 11 * 15
    assert cloud["fields"] == "<sequence of 5>" and cloud["data"] == f"<sequence of {11 * 15 * 5 * 4}>"


def test_hz_reports_the_state_rate(stack):
    env, _ = stack
    process, code = run(env, "topic", "hz", "/rads/servo/state", "--duration", "3")
    assert code == 0, process.output()
    rate = float(re.search(r"/rads/servo/state: \d+ messages; average rate: ([\d.]+) Hz", process.output()).group(1))
    assert 50.0 <= rate <= 150.0, process.output()  # the model's 100 Hz, generously


def test_topic_and_node_lists(stack):
    env, _ = stack
    (topics, code), (nodes, node_code) = run_together(env, ["topic", "list", "--show-types", "--spin-time", "5"],
                                                         ["node", "list", "--spin-time", "5"])
    assert code == 0, topics.output()
    assert "/rads/servo/state [sensor_msgs/msg/JointState]" in topics.lines
    assert "/rads/servo/command [sensor_msgs/msg/JointState]" in topics.lines
    assert "/rads/model/surface [sensor_msgs/msg/PointCloud2]" in topics.lines
    code = node_code
    assert code == 0, nodes.output()
    assert {"/rads_model", "/rads_sequencer"} <= set(nodes.lines), nodes.output()
    assert not [line for line in nodes.lines if "_rads_cli" in line]  # hidden: the tool's own node


def test_param_get_and_set_change_the_running_sequencer(stack):
    env, launch = stack
    process, code = run(env, "param", "get", "/rads_sequencer", "frequency_hz")
    assert code == 0, process.output()
    assert json.loads(process.lines[-1]) == {"frequency_hz": 0.5}
    process, code = run(env, "param", "set", "/rads_sequencer", "frequency_hz", "1")  # an int for a double
    assert code == 0, process.output()
    assert "set frequency_hz = 1.0 on /rads_sequencer" in process.output()
    launch.wait_for(r"\[rads_sequencer\].*sequence changed: \{'frequency_hz': 1\.0\}", timeout=10)
    (process, code), refused, wrong, missing, absent = run_together(
        env, ["param", "get", "rads_sequencer", "frequency_hz"],  # refusals leave the value as it is
        ["param", "set", "/rads_sequencer", "frequency_hz", "-1"], ["param", "set", "/rads_sequencer", "scene", "x"],
        ["param", "get", "/rads_sequencer", "no_such_parameter"],
        ["param", "get", "/no_such_node", "x", "--timeout", "2"])
    assert code == 0 and json.loads(process.lines[-1]) == {"frequency_hz": 1.0}, process.output()
    for (process, code), message in ((refused, "refused frequency_hz = -1.0: sequence.frequency_hz: must lie in (0, 50"),
                                     (wrong, "refused scene = 'x': scene cannot change at run time"),
                                     (missing, "has no parameter 'no_such_parameter'"),
                                     (absent, "node /no_such_node does not answer on its parameter services")):
        assert code == 1 and message in process.output(), process.output()


def test_usage_errors_and_help(tmp_path, capsys):
    from rads.cli import main

    env = ros_env(tmp_path, fresh_domain_id())
    (bad_domain, code), (nothing, nothing_code) = run_together(
        env, ["topic", "list", "--domain-id", "999"], ["topic", "echo", "/nothing", "--timeout", "1"])
    assert code == 2 and "--domain-id must lie in 0..232" in bad_domain.output(), bad_domain.output()
    assert nothing_code == 1 and "no publisher of /nothing within 1 s" in nothing.output(), nothing.output()
    for command in (["topic", "list"], ["topic", "echo"], ["topic", "hz"], ["node", "list"], ["param", "get"],
                    ["param", "set"]):
        with pytest.raises(SystemExit) as exit_status:
            main([*command, "--help"])
        assert exit_status.value.code == 0 and f"usage: rads {' '.join(command)}" in capsys.readouterr().out
