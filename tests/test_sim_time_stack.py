"""The simulated bench on the plant's own time: lockstep runs that do not depend on the machine's load,
one physics for the stack and the headless plant, and a loop that stops when one of its nodes dies."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from conftest import SCENES
from ros_helpers import fresh_domain_id, rads_process, ros_env, started_pids
from test_stack import read_bag, header_ns
from rads.cli import main
from rads_control.programs import load_program
from rads_model.plant_sim import simulate_commands
from rads_model.scene import load_scene

BALL = SCENES / "lattice_11x15_ball.yaml"
PROGRAM = SCENES / "programs" / "lattice_11x15_ball.yaml"
SUMMARY_KEYS = {"sim_duration_s", "wall_s", "real_time_factor", "ball_on_lattice_s", "segments"}


@contextlib.contextmanager
def busy_cores(count: int = 2):
    """``count`` processes spinning on the CPU (a machine busy with other jobs)."""
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(count)]
    try:
        yield
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()


def run_bench(tmp_path, name: str, duration_s: float):
    out = tmp_path / name
    env = ros_env(tmp_path / f"{name}_env", fresh_domain_id())
    run = rads_process(["bench", "--duration", str(duration_s), "--rate", "0", "--out", str(out)], env)
    assert run.finish(timeout=240) == 0, run.output()
    return out, run.output()


def ball_messages(bag):
    return [(header_ns(m), (m.point.x, m.point.y, m.point.z)) for _, m in read_bag(bag)["/rads/model/ball"]]


def test_lockstep_bench_gives_the_same_messages_idle_and_beside_two_busy_loops(tmp_path):
    idle, idle_output = run_bench(tmp_path, "idle", 3.0)
    with busy_cores(2):
        loaded, loaded_output = run_bench(tmp_path, "loaded", 3.0)
    for out, output in ((idle, idle_output), (loaded, loaded_output)):
        summary = json.loads((out / "summary.json").read_text())
        assert SUMMARY_KEYS <= set(summary), summary
        assert summary["sim_duration_s"] == 3.0 and summary["ball_on_lattice_s"] == 3.0, output
        # the program's first segment only (3 of its 6 s), classified on what of it ran
        assert [s["setting"] for s in summary["segments"]] == ["012:10:1:6", "012:15:1.1:7", "102:15:0.4:7"]
        assert summary["segments"][0]["end_xy_mm"] is not None and summary["segments"][1]["regime"] == "no ball"
        for picture in ("trajectory.png", "ball_xy.png", "run.png"):
            assert (out / picture).read_bytes()[:4] == b"\x89PNG"
        assert (out / "animation.gif").read_bytes()[:6] == b"GIF89a"
    a, b = ball_messages(idle / "bag"), ball_messages(loaded / "bag")
    assert len(a) == len(b) == 301  # 100 Hz from t = 0 to 3 s, each stamped with its own time
    assert [t for t, _ in a] == [t for t, _ in b] == [10_000_000 * k for k in range(301)]
    assert np.abs(np.array([p for _, p in a]) - np.array([p for _, p in b])).max() <= 1e-6
    # the loop's other messages too: the commands, and the tracker's fixes of the seeded camera's frames
    idle_bag, loaded_bag = read_bag(idle / "bag"), read_bag(loaded / "bag")
    for topic in ("/rads/servo/command", "/rads/servo/state", "/rads/ball/position"):
        first, second = idle_bag[topic], loaded_bag[topic]
        assert [header_ns(m) for _, m in first] == [header_ns(m) for _, m in second], topic
    fixes = [np.array([[m.point.x, m.point.y] for _, m in bag["/rads/ball/position"]]) for bag in (idle_bag, loaded_bag)]
    assert len(fixes[0]) == 91 and np.abs(fixes[0] - fixes[1]).max() <= 1e-6


def test_the_stack_and_the_headless_plant_roll_the_same_ball_over_twenty_seconds(tmp_path):
    """One physics, two drivers: the launched stack in lockstep, and ``simulate_commands`` headless."""
    scene = load_scene(BALL)
    program = load_program(PROGRAM, scene).program
    headless = {}
    worker = threading.Thread(target=lambda: headless.update(run=simulate_commands(
        scene, "net_coarse", 20.0, program.targets)))
    worker.start()
    env = ros_env(tmp_path, fresh_domain_id())
    bag = tmp_path / "bag"
    run = rads_process(["launch", str(BALL), "--sim", "--no-camera", "--rate", "0", "--duration", "20",
                        "--program", str(PROGRAM), "--fidelity", "net_coarse", "--record", str(bag)], env)
    assert run.finish(timeout=300) == 0, run.output()
    worker.join()
    simulation, outputs = headless["run"]
    times = np.concatenate([o.ball_times_s for o in outputs])
    centres = np.concatenate([o.ball_centres_m for o in outputs])
    stack = ball_messages(bag)
    assert simulation.ball_left_at_s is None and len(stack) == len(times) == 2001
    assert [t for t, _ in stack] == [int(round(t * 1e9)) for t in times]
    assert np.abs(np.array([p for _, p in stack]) - centres).max() < 1e-4  # 0.1 mm; the same floats in fact


def test_a_node_killed_in_lockstep_stops_the_run_within_two_seconds_and_the_bag_stays_readable(tmp_path):
    env = ros_env(tmp_path, fresh_domain_id())
    bag = tmp_path / "bag"
    run = rads_process(["launch", str(BALL), "--sim", "--no-camera", "--record", str(bag)], env)
    run.wait_for(r"sim time [\d.]+ s after", timeout=90)  # running: its first real-time factor report
    killed = time.monotonic()
    os.kill(started_pids(run.output())["rads_sequencer"], signal.SIGKILL)
    run.wait_for(r"the run cannot go on without rads_sequencer", timeout=10)
    assert time.monotonic() - killed < 2.0, run.output()
    assert run.finish(timeout=30) == 1, run.output()
    assert "failed nodes: rads_sequencer" in run.output()
    topics = read_bag(bag)
    assert len(topics["/rads/servo/state"]) > 100 and len(topics["/rads/servo/command"]) > 100


def test_a_participant_that_stops_answering_is_named_with_its_step(tmp_path):
    """SIGSTOP: alive but silent; the plant names it and the step it waits on, and the run stops."""
    env = ros_env(tmp_path, fresh_domain_id())
    run = rads_process(["launch", str(BALL), "--sim", "--no-camera"], env)
    run.wait_for(r"sim time [\d.]+ s after", timeout=90)
    pid = started_pids(run.output())["rads_sequencer"]
    os.kill(pid, signal.SIGSTOP)
    try:
        run.wait_for(r"lockstep: step \d+ \(t = [\d.]+ s\): no answer within 5 s from rads_sequencer", timeout=30)
    finally:
        os.kill(pid, signal.SIGCONT)
    assert run.finish(timeout=30) == 1, run.output()


@pytest.mark.parametrize("rate", ["-1", "nan", "fast"])
def test_a_bad_rate_is_refused_with_exit_status_2(rate, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["bench", "--rate", rate])
    assert exit_.value.code == 2 and "--rate" in capsys.readouterr().err


def test_lockstep_with_a_real_driver_is_refused(capsys):
    assert main(["launch", str(BALL), "--driver", "--port", "/dev/null", "--lockstep"]) == 2
    assert "--lockstep: only with --sim and the synthetic camera" in capsys.readouterr().err
