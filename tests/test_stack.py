"""The stack as users run it: real node processes over Fast DDS, real bags."""

from __future__ import annotations

import os
import re
import signal
import struct
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from conftest import SCENES
from terminal import terminal
from ros_helpers import (flushed_messages, fresh_domain_id, interrupt, pid_alive, rads_process, ros_env,
                         started_pids, wait_until)
from rads.bagfile import TYPESTORE
from rads.cli import main
from rads.shm import stale_fast_dds_files
from rads_driver.emulators.dynamixel_emulator import DynamixelEmulator

BALL = str(SCENES / "lattice_11x15_ball.yaml")


def read_bag(path: Path) -> dict[str, list]:
    """topic -> [(receive ns, message)] with rosbags."""
    topics: dict[str, list] = {}
    with AnyReader([path], default_typestore=TYPESTORE) as reader:
        for connection, timestamp, raw in reader.messages():
            topics.setdefault(connection.topic, []).append((timestamp, reader.deserialize(raw, connection.msgtype)))
    return topics


def header_ns(message) -> int:
    return message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec


def shm_files() -> set[str]:
    return {p.name for p in Path("/dev/shm").glob("fastrtps_*")}


@pytest.fixture
def env(tmp_path):
    return ros_env(tmp_path, fresh_domain_id())


@pytest.fixture(params=["sim", "driver"])
def plant(request, tmp_path):
    """The launch flags for the plant: the model node (--sim) or the driver on an emulated bus (the swap)."""
    if request.param == "sim":
        yield ["--sim"]
        return
    with DynamixelEmulator(ids=range(1, 10), link_path=tmp_path / "ttyUSB0") as emulator:
        yield ["--driver", "--port", emulator.path]


def run_until_recorded(run, bag: Path, enough, what: str, timeout: float = 150.0) -> None:
    """Let a launch run until its bag (as flushed so far) satisfies ``enough``, then Ctrl-C it.

    Fast DDS discovery takes 1-4 s on a quiet machine and much longer on a loaded one: a fixed
    ``--duration`` would test the machine's load, not the stack.
    """
    wait_until(lambda: run.popen.poll() is not None or enough(flushed_messages(bag)), timeout, what,
               poll_s=0.5, detail=run.output)
    assert run.popen.poll() is None, "the launch ended by itself:\n" + run.output()
    assert interrupt(run) == 0, run.output()


def heights_m(cloud) -> np.ndarray:
    return np.frombuffer(bytes(cloud.data), np.float32).reshape(cloud.width, -1)[:, 2]


def skin_moved(flushed) -> bool:
    """A surface off the plane among the flushed ones: the commands have reached the net."""
    return any(np.abs(heights_m(TYPESTORE.deserialize_cdr(data, msgtype))).max() > 1e-3
               for _, data, msgtype in flushed.get("/rads/model/surface", ()))


#: Two seconds of each stream the bench test judges.
ENOUGH = {"/rads/servo/command": 200, "/rads/servo/state": 200, "/rads/model/surface": 20}


def test_bench_records_a_complete_bag(tmp_path, env, plant):
    bag = tmp_path / "bag"
    shm_before = shm_files()
    run = rads_process(["launch", BALL, *plant, "--no-camera", "--record", str(bag), "--fidelity", "net_coarse"], env)
    run_until_recorded(run, bag, lambda flushed: all(len(flushed.get(t, ())) >= n for t, n in ENOUGH.items())
                       and skin_moved(flushed), "two seconds of commands, states and surfaces in the bag")
    assert "all nodes stopped cleanly" in run.output()
    topics = read_bag(bag)
    assert {"/rads/servo/command", "/rads/servo/state", "/rads/model/surface", "/rads/run_info"} <= set(topics)
    commands, states, surfaces = topics["/rads/servo/command"], topics["/rads/servo/state"], topics["/rads/model/surface"]
    for topic, count in ENOUGH.items():  # the closed bag keeps at least what was flushed while running
        assert len(topics[topic]) >= count, run.output()
    if plant[0] == "--sim":
        # the plant's own time, in lockstep: every command, state and surface on its grid, none lost
        published = int(re.search(r"published (\d+) commands on simulated time", run.output()).group(1))
        assert len(commands) == published  # the recorder kept every command
        for messages, step_ns in ((commands, 10_000_000), (states, 10_000_000), (surfaces, 100_000_000)):
            stamps = np.array([header_ns(m) for _, m in messages])
            assert stamps[0] == 0 and np.all(np.diff(stamps) == step_ns), run.output()
        assert header_ns(commands[-1][1]) >= header_ns(states[-1][1]) - 10_000_000
    else:
        summary = re.search(r"published (\d+) commands; send lateness .* max ([\d.]+) ms, overruns (\d+)",
                            run.output())
        assert summary, run.output()
        published, max_late_s, overruns = int(summary.group(1)), float(summary.group(2)) / 1e3, int(summary.group(3))
        assert len(commands) == published  # the recorder kept every command
        # the commands come off the sequencer's absolute 10 ms grid: one per deadline between the first and
        # the last, except the deadlines it dropped and counted; the stamps are taken up to the largest send
        # lateness (plus a few ms of the tick's own work, however loaded the machine) after the deadline
        periods = (header_ns(commands[-1][1]) - header_ns(commands[0][1])) / 1e9 * 100.0
        slack = max_late_s * 100.0 + 5
        assert periods - overruns - slack <= len(commands) - 1 <= periods + slack, run.output()
        # the driver's states come from a loop on a grid too (never two per period); a loop that misses
        # periods skips them, so how many it keeps on a loaded machine is a benchmark figure, not a test
        periods = (header_ns(states[-1][1]) - header_ns(states[0][1])) / 1e9 * 100.0
        assert 0.2 * periods <= len(states) - 1 <= periods + 5, run.output()
    for messages in (commands, states, surfaces):
        stamps = np.array([header_ns(m) for _, m in messages])
        assert np.all(np.diff(stamps) > 0), "header stamps must increase"
        assert np.all(np.diff([t for t, _ in messages]) >= 0), "bag times must not go back"
    names = list(states[-1][1].name)
    assert len(names) == 9 and names == list(commands[-1][1].name)
    # the plant follows the commands: the last state is within 5 deg of a command stamped in the half
    # second before it (the nodes stop together, so the sequencer may send a little after the plant's
    # last state; the wave moves at most 15 deg x 2 pi x 0.5 Hz = 47 deg/s, and on the wall clock a
    # loaded machine delays the emulated bus's states by a few tenths of a second)
    last_state = states[-1][1]
    recent = [m for _, m in commands if 0 <= header_ns(last_state) - header_ns(m) <= 500_000_000]
    assert recent and min(np.max(np.abs(np.array(last_state.position) - np.array(m.position)))
                          for m in recent) < np.radians(5)
    for _, cloud in surfaces:
        assert cloud.header.frame_id == "rads_lattice" and cloud.width == 165
        assert np.isfinite(np.frombuffer(bytes(cloud.data), np.float32)).all()
    # the solved net: the skin leaves the plane (the last surface may be caught as the rows pass the centre)
    assert max(np.abs(heights_m(cloud)).max() for _, cloud in surfaces) > 1e-3
    run_info = topics["/rads/run_info"][0][1].data
    assert f'"mode": "{plant[0][2:]}"' in run_info and "lattice_11x15_ball" in run_info
    assert '"fidelity": "net_coarse"' in run_info
    # files no live process uses that were not there before (other people's runs on this machine
    # create and use their own meanwhile)
    left = {path.name for path in stale_fast_dds_files()} - shm_before
    assert not left, f"shared-memory files left behind: {left}"


SURFACE_PANEL_PX = 420  # a height map of `rads bag plot`: 4.2 in wide at 100 dpi


def png_width(path) -> int:
    """The width in pixels in a PNG's header."""
    data = path.read_bytes()
    assert data[:4] == b"\x89PNG"
    return struct.unpack(">I", data[16:20])[0]


def test_bag_opens_with_the_mcap_reader_and_bag_commands(tmp_path, env, capsys):
    bag = tmp_path / "bag"
    run = rads_process(["launch", BALL, "--no-camera", "--record", str(bag)], env)
    plotted = ("/rads/servo/command", "/rads/servo/state", "/rads/model/surface")  # what `rads bag plot` draws
    run_until_recorded(run, bag, lambda flushed: all(len(flushed.get(t, ())) >= 10 for t in plotted),
                       "commands, states and surfaces in the bag")
    (mcap_file,) = bag.glob("*.mcap")
    with open(mcap_file, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        decoded = [(channel.topic, message) for _s, channel, _m, message in reader.iter_decoded_messages()]
    topics = {topic for topic, _ in decoded}
    assert "/rads/servo/state" in topics
    state = next(m for t, m in decoded if t == "/rads/servo/state")
    assert len(state.name) == 9
    metadata = (bag / "metadata.yaml").read_text()
    assert "version: 9" in metadata and "storage_identifier: mcap" in metadata
    assert "offered_qos_profiles" in metadata and "reliability: reliable" in metadata
    assert "rads.scene" in metadata  # the scene travels with the bag
    info = rads_process(["bag", "info", str(bag)], env)
    assert info.finish() == 0
    assert re.search(r"/rads/servo/state\s+sensor_msgs/msg/JointState\s+\d+\s+\d+\.\d", info.output())
    png = tmp_path / "plot.png"
    plot = rads_process(["bag", "plot", str(bag), "--out", str(png)], env)
    assert plot.finish() == 0, plot.output()
    assert png.read_bytes()[:4] == b"\x89PNG"
    # the height maps beside it: 4 evenly spread instants by default, or the ones asked for
    assert png_width(tmp_path / "plot_surface.png") == 4 * SURFACE_PANEL_PX
    assert f"wrote {tmp_path / 'plot_surface.png'}" in plot.output()
    assert "[bag plot]" not in plot.output()  # its stderr is a pipe: no progress bar
    # instants inside the surface's span (s from the bag's start: its first state, command or surface;
    # on a loaded machine the first surface may come a second after the first command)
    from rads.bag_tools import COMMAND_TOPIC, STATE_TOPIC, joint_series, surface_series
    t_surface = surface_series(bag)[0]
    start = min(t_surface[0], *(joint_series(bag, topic)[1][0] for topic in (STATE_TOPIC, COMMAND_TOPIC)))
    first = t_surface[0] - start
    with terminal() as (_stream, shown):
        assert main(["bag", "plot", str(bag), "--out", str(tmp_path / "at.png"), "--at",
                     f"{first:.3f},{first + 0.3:.3f}"]) == 0
        drawn = shown()
    assert png_width(tmp_path / "at_surface.png") == 2 * SURFACE_PANEL_PX
    counts = dict(re.findall(r"^(/rads/\S+)\s+\S+\s+(\d+)", info.output(), re.M))
    read = sum(int(counts.get(t, 0)) for t in ("/rads/servo/state", "/rads/servo/command", "/rads/model/surface",
                                              "/rads/model/ball", "/rads/ball/position"))
    assert "[bag plot]" in drawn and f"{read}/{read} [" in drawn  # every message it reads, counted
    assert main(["bag", "plot", str(bag), "--out", str(tmp_path / "late.png"), "--at", f"{first:.3f},3600"]) == 2
    assert "--at 3600: outside the surface's span" in capsys.readouterr().err


def test_recorder_never_overwrites_a_bag(tmp_path, env):
    bag = tmp_path / "existing"
    bag.mkdir()
    result = rads_process(["record", str(bag), "--duration", "1"], env)
    assert result.finish() == 2
    assert "exists already" in result.output()
    assert list(bag.iterdir()) == []


def test_sigkilled_node_is_reported_and_ctrl_c_leaves_no_children(tmp_path, env):
    run = rads_process(["launch", BALL, "--sim"], env)
    run.wait_for(r"\[rads_model\].*plant mode", timeout=30)
    pids = started_pids(run.output())
    assert {"rads_model", "rads_sequencer"} <= set(pids) and "rads_recorder" not in pids  # nothing to record
    os.kill(pids["rads_model"], signal.SIGKILL)
    run.wait_for(r"node rads_model killed by SIGKILL unexpectedly", timeout=10)
    code = interrupt(run)
    assert code == 1  # a node failed during the run
    assert "failed nodes: rads_model" in run.output()
    wait_until(lambda: not any(pid_alive(pid) for pid in pids.values()), 10, "every node to be gone")


@pytest.mark.parametrize("rate", ["1", "0"])  # paced, and as fast as possible
def test_ctrl_c_stops_every_node_cleanly(tmp_path, env, rate):
    run = rads_process(["launch", BALL, "--sim", "--rate", rate, "--record", str(tmp_path / "bag")], env)
    run.wait_for(r"recording \d+ topics", timeout=30)
    run.wait_for(r"\[rads_model\].*plant mode", timeout=30)
    pids = started_pids(run.output())
    time.sleep(1.5)  # let the nodes run a little: interrupting a running stack is the case here
    assert interrupt(run) == 0, run.output()
    wait_until(lambda: not any(pid_alive(pid) for pid in pids.values()), 10, "every node to be gone")
    assert (tmp_path / "bag" / "metadata.yaml").exists()


def test_crashed_node_is_restarted_when_the_scene_asks(tmp_path, env):
    scene = tmp_path / "restart.yaml"
    scene.write_text(Path(BALL).read_text().replace("restart_on_crash: false", "restart_on_crash: true"))
    # free-running simulated time: in lockstep a node that exits ends the run instead (the next test)
    run = rads_process(["launch", str(scene), "--sim", "--no-lockstep"], env)
    run.wait_for(r"\[rads_model\].*plant mode", timeout=30)
    os.kill(started_pids(run.output())["rads_model"], signal.SIGKILL)
    run.wait_for(r"restarting rads_model \(1/3\)", timeout=10)
    first_pid = int(re.search(r"started rads_model \(pid (\d+)\)", run.output()).group(1))
    run.wait_for(rf"started rads_model \(pid (?!{first_pid}\))\d+\)", timeout=10)
    # the restarted plant is alive and working: it logs its start line a second time
    deadline = time.monotonic() + 30
    while len(re.findall(r"\[rads_model\].*plant mode", run.output())) < 2:
        assert time.monotonic() < deadline, run.output()
        time.sleep(0.1)
    assert interrupt(run) == 1  # the crash is still reported in the exit status


def test_the_main_job_runs_the_simulated_bench(tmp_path, env):
    """`rads bench` (what the README's main command runs), ended with Ctrl-C once the skin has moved:
    bag, plot, angle and height tables."""
    out = tmp_path / "run"
    run = rads_process(["bench", "--out", str(out), "--duration", "300"], env)
    run_until_recorded(run, out / "bag", skin_moved, "a surface off the plane in the bag")  # Ctrl-C: as users end it
    output = run.output()
    assert "all nodes stopped cleanly" in output and "unsolved surfaces 0" in output
    assert "Predicted cell angles [deg]" in output and "Predicted skin heights [mm] at the end of the run" in output
    assert (out / "bag" / "metadata.yaml").exists() and (out / "run.png").read_bytes()[:4] == b"\x89PNG"
    assert (out / "run_surface.png").read_bytes()[:4] == b"\x89PNG" and f"surface: {out.resolve() / 'run_surface.png'}" in output
    surfaces = read_bag(out / "bag")["/rads/model/surface"]
    assert max(np.abs(heights_m(cloud)).max() for _, cloud in surfaces) > 1e-3  # net_coarse, not the flat geometric
