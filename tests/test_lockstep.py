"""The lockstep barrier's bookkeeping (ROS-free), and the plant's steps driven headless."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import SCENES
from rads_control.sequence import Program, Schedule, Segment, SequenceError
from rads_model.lockstep import Barrier, LockstepError, Progress
from rads_model.plant_sim import PlantSimulation, PlantSimulationError, simulate_commands
from rads_model.scene import load_scene

BALL = SCENES / "lattice_11x15_ball.yaml"
COMMAND = "/rads/servo/command"
IMAGE = "/camera/image_raw"


def test_progress_survives_its_wire_form():
    progress = Progress("rads_camera", 30_000_000, due_ns=70_000_000, published={IMAGE: 2},
                        consumed={"/rads/model/ball": 7}, subscribers={IMAGE: 1})
    assert Progress.from_pairs("rads_camera", progress.to_pairs()) == progress
    passive = Progress("rads_tracker", consumed={IMAGE: 0})
    assert Progress.from_pairs("rads_tracker", passive.to_pairs()).due_ns is None


@pytest.mark.parametrize("pairs, word", [([("acted_ns", "soon")], "acted_ns"), ([("colour", "red")], "colour")])
def test_a_report_that_is_not_understood_names_the_node_and_the_key(pairs, word):
    with pytest.raises(LockstepError, match=rf"rads_camera.*{word}"):
        Progress.from_pairs("rads_camera", pairs)


def test_the_clock_waits_for_a_participant_that_has_not_joined_or_is_due():
    barrier = Barrier(["rads_sequencer", "rads_recorder"])
    assert barrier.waiting_on(0) == ["rads_sequencer (not started)", "rads_recorder (not started)"]
    barrier.report(Progress("rads_sequencer", due_ns=0))
    barrier.report(Progress("rads_recorder", consumed={COMMAND: 0}))
    assert barrier.waiting_on(-1) == []  # both joined: time 0 may come
    assert barrier.waiting_on(0) == ["rads_sequencer (due at 0.000 s, has not acted)"]
    barrier.report(Progress("rads_sequencer", 0, due_ns=10_000_000, published={COMMAND: 1}))
    assert barrier.waiting_on(0) == ["rads_recorder (1 on /rads/servo/command not taken)"]
    barrier.report(Progress("rads_recorder", consumed={COMMAND: 1}))
    assert barrier.waiting_on(0) == []
    assert barrier.waiting_on(10_000_000) == ["rads_sequencer (due at 0.010 s, has not acted)"]


def test_the_plant_waits_until_it_took_what_was_sent_to_it():
    barrier = Barrier(["rads_sequencer"])
    barrier.report(Progress("rads_sequencer", 0, due_ns=10_000_000, published={COMMAND: 1}))
    assert barrier.waiting_on(0, {COMMAND: 0}) == ["the plant (1 on /rads/servo/command not taken)"]
    assert barrier.waiting_on(0, {COMMAND: 1}) == []


def test_slack_lets_a_reader_work_on_the_newest_message_only():
    barrier = Barrier(["rads_camera", "rads_tracker"], slack={IMAGE: 1})
    barrier.report(Progress("rads_camera", 0, due_ns=40_000_000, published={IMAGE: 1}))
    barrier.report(Progress("rads_tracker", consumed={IMAGE: 0}))
    assert barrier.waiting_on(10_000_000) == []
    barrier.report(Progress("rads_camera", 40_000_000, due_ns=70_000_000, published={IMAGE: 2}))
    assert barrier.waiting_on(40_000_000) == ["rads_tracker (2 on /camera/image_raw not taken)"]
    with pytest.raises(LockstepError, match="whole numbers"):
        Barrier(["rads_tracker"], slack={IMAGE: -1})


def test_time_zero_waits_until_every_output_matched_its_readers():
    barrier = Barrier(["rads_sequencer", "rads_recorder"])
    barrier.report(Progress("rads_sequencer", due_ns=0, subscribers={COMMAND: 1}))
    barrier.report(Progress("rads_recorder", consumed={COMMAND: 0, "/rads/servo/state": 0}))
    # two readers of the commands (the recorder and the plant), one matched; the plant's state not yet
    assert barrier.unmatched({"/rads/servo/state": 0}, {COMMAND: 0}) == [
        "the plant's /rads/servo/state (0 of 1 readers matched)",
        "rads_sequencer's /rads/servo/command (1 of 2 readers matched)"]
    barrier.report(Progress("rads_sequencer", due_ns=0, subscribers={COMMAND: 2}))
    assert barrier.unmatched({"/rads/servo/state": 1}, {COMMAND: 0}) == []


def test_participants_are_named_once():
    with pytest.raises(LockstepError, match="twice"):
        Barrier(["rads_camera", "rads_camera"])


def test_a_program_runs_its_segments_one_after_another():
    scene = load_scene(BALL)
    program = Program(scene, [Segment.parse("012:10:1:2"), Segment.parse("210:15:0.5:3")])
    assert program.end_s == 5.0 and program.finished(5.0) and not program.finished(4.99)
    assert [program.segment_at(t) for t in (0.0, 1.99, 2.0, 4.9, 7.0)] == [0, 0, 1, 1, 1]
    first, second = (Schedule(scene, s.sequence) for s in program.schedules)
    assert np.array_equal(program.targets_array(1.5), first.targets_array(1.5))
    assert np.allclose(program.targets_array(2.7), second.targets_array(0.7))  # from its own start
    assert Segment.parse("012:10:1:2").text() == "012:10:1:2"


@pytest.mark.parametrize("text", ["012:10:1", "abc:10:1:2", "012:ten:1:2", "012:10:1:0", "012:10:1:nan"])
def test_a_malformed_segment_is_refused_with_its_text(text):
    with pytest.raises(SequenceError, match="segment"):
        Segment.parse(text)


def test_the_plant_steps_on_a_nanosecond_grid_and_solves_every_tenth_step():
    scene = load_scene(BALL)
    schedule = Schedule(scene, scene.sequence)
    simulation, outputs = simulate_commands(scene, "geometric", 0.25, schedule.targets)
    assert [round(o.time_s * 1e9) for o in outputs] == [10_000_000 * k for k in range(26)]
    assert [k for k, o in enumerate(outputs) if o.surface is not None] == [0, 10, 20]
    # targets set after step k act from step k + 1: step 0 and 1 at rest, then the servos move
    assert np.array_equal(outputs[0].positions, outputs[1].positions)
    moved = np.abs(outputs[2].positions - outputs[1].positions)
    assert moved.max() > 0 and np.all(moved <= simulation.plant.max_speed * 0.01 + 1e-12)
    with pytest.raises(PlantSimulationError, match="whole multiple"):
        PlantSimulation(scene, "geometric", model_rate_hz=100, surface_rate_hz=30)


def test_a_time_need_not_wait_for_a_sink_but_the_next_step_does():
    barrier = Barrier(["rads_camera", "rads_recorder"])
    barrier.report(Progress("rads_camera", 0, due_ns=40_000_000, consumed={"/rads/model/ball": 0},
                            subscribers={IMAGE: 1}))
    barrier.report(Progress("rads_recorder", consumed={"/rads/model/ball": 0, "/rads/servo/state": 0}))
    barrier.count_own("/rads/servo/state")
    assert barrier.waiting_on(0, sinks=False) == []  # the camera reads no state: the time may go out
    assert barrier.waiting_on(0) == ["rads_recorder (1 on /rads/servo/state not taken)"]
    barrier.count_own("/rads/model/ball")
    assert barrier.waiting_on(0, sinks=False) == ["rads_camera (1 on /rads/model/ball not taken)"]


def test_the_shipped_program_is_the_bench_scene_s_and_names_regime_map_settings():
    from rads_control.programs import load_program

    scene = load_scene(BALL)
    program = load_program(SCENES / "programs" / "lattice_11x15_ball.yaml", scene)
    assert [s.text() for s in program.program.segments] == ["012:10:1:6", "012:15:1.1:7", "102:15:0.4:7"]
    assert program.program.end_s == 20.0
    # each map regime is the regime map's own for that setting (the CSV the bench's README cites)
    rows = {tuple(line.split(",")[:3]): line.split(",")[3]
            for line in (SCENES.parent / "docs" / "regime_map" / "regimes.csv").read_text().splitlines()[1:]}
    for segment, regime in zip(program.program.segments, program.map_regimes):
        key = (segment.order_text, f"{segment.amplitude_deg:g}", f"{segment.frequency_hz:g}")
        assert rows[key] == regime, key


@pytest.mark.parametrize("text, words", [
    ("scene: strand_12\nsegments: [{setting: '012:10:1:6'}]\n", "for 'strand_12'"),
    ("scene: lattice_11x15_ball\nsegments: []\n", "non-empty list"),
    ("scene: lattice_11x15_ball\nsegments: [{setting: '012:10:1'}]\n", r"segments\[0\]: segment '012:10:1'"),
    ("scene: lattice_11x15_ball\nsegments: [{setting: '012:10:1:6', map_regime: wobbly}]\n", "wobbly"),
    ("scene: lattice_11x15_ball\nsegments: [{setting: '019:10:1:6'}]\n", "sequence"),
    ("scene: [unclosed\n", "not YAML"),
    ("scene: lattice_11x15_ball\nsegments: [{setting: '012:10:1:6'}]\nextra: 1\n", "'scene' and 'segments' only"),
])
def test_a_malformed_program_file_is_refused_naming_the_file_and_what_is_wrong(tmp_path, text, words):
    from rads_control.programs import ProgramError, load_program

    path = tmp_path / "program.yaml"
    path.write_text(text)
    with pytest.raises(ProgramError, match=rf"program\.yaml: .*{words}"):
        load_program(path, load_scene(BALL))
