"""Sequencer core: schedules, patterns, validation; the deadline loop."""

import math
import time

import numpy as np
import pytest

from conftest import SCENES
from rads_control.sequence import Schedule, SequenceError, validated
from rads_control.timing import DeadlineLoop
from rads_model.scene import SceneError, load_scene, parse_scene

SCENE = load_scene(SCENES / "lattice_11x15_ball.yaml")
SEQ = SCENE.sequence


def row_values(schedule, t):
    targets = schedule.targets(t)
    return [np.degrees(targets[row[0]]) for row in SCENE.sequence.rows]


def test_travelling_forward_reaches_each_row_in_order():
    schedule = Schedule(SCENE, SEQ)
    period = 1 / SEQ.frequency_hz
    peaks = []
    for row in range(3):
        times = np.linspace(0, 2 * period, 2001)
        values = [row_values(schedule, t)[row] for t in times]
        peaks.append(times[int(np.argmax(values))])
    assert peaks == sorted(peaks)
    lag = period * SEQ.phase_step_deg / 360
    assert np.diff(peaks) == pytest.approx([lag, lag], abs=2e-3)
    assert max(row_values(schedule, period / 4)) == pytest.approx(SEQ.centre_deg + SEQ.amplitude_deg)


def test_backward_reverses_the_order_and_standing_keeps_rows_in_phase():
    backward = Schedule(SCENE, validated(SCENE, SEQ, pattern="travelling_backward"))
    period = 1 / SEQ.frequency_hz
    t = np.linspace(0, 2 * period, 2001)
    peaks = [t[int(np.argmax([row_values(backward, x)[row] for x in t]))] for row in range(3)]
    assert peaks == sorted(peaks, reverse=True)
    standing = Schedule(SCENE, validated(SCENE, SEQ, pattern="standing"))
    values = np.array([row_values(standing, x) for x in t]) - SEQ.centre_deg
    # every row moves in phase, scaled by cos(k * 120 deg): 1, -0.5, -0.5
    np.testing.assert_allclose(values[:, 1], -0.5 * values[:, 0], atol=1e-9)
    np.testing.assert_allclose(values[:, 2], -0.5 * values[:, 0], atol=1e-9)


def test_one_shot_and_cycles_end_at_the_centre():
    one_shot = Schedule(SCENE, validated(SCENE, SEQ, pattern="one_shot"))
    assert math.isfinite(one_shot.end_s) and one_shot.finished(one_shot.end_s)
    assert row_values(one_shot, one_shot.end_s + 0.1) == pytest.approx([SEQ.centre_deg] * 3)
    forever = Schedule(SCENE, SEQ)
    assert not forever.finished(1e6)


def test_duty_and_hold_shape_each_cycle():
    schedule = Schedule(SCENE, validated(SCENE, SEQ, duty=0.5, hold_s=1.0, phase_step_deg=0.0))
    period = 1 / SEQ.frequency_hz
    # active for half a period, then at rest until the next cycle (period + hold)
    assert row_values(schedule, period / 8)[0] == pytest.approx(SEQ.centre_deg + SEQ.amplitude_deg)
    assert row_values(schedule, 0.75 * period)[0] == pytest.approx(SEQ.centre_deg)
    assert row_values(schedule, period + 0.5)[0] == pytest.approx(SEQ.centre_deg)
    assert row_values(schedule, period + 1.0 + period / 8)[0] == pytest.approx(SEQ.centre_deg + SEQ.amplitude_deg)


def test_explicit_order_and_phase_offsets():
    schedule = Schedule(SCENE, validated(SCENE, SEQ, order=(2, 0, 1), phase_offsets_deg=(0.0, 90.0, 180.0)))
    period = 1 / SEQ.frequency_hz
    t = np.linspace(0, 2 * period, 4001)
    peaks = [t[int(np.argmax([row_values(schedule, x)[row] for x in t]))] for row in range(3)]
    # row 2 first (offset 0), then row 0 (90 deg), then row 1 (180 deg)
    assert peaks[2] < peaks[0] < peaks[1]


@pytest.mark.parametrize("changes, field", [
    ({"amplitude_deg": 40.0}, "sequence.amplitude_deg"),
    ({"frequency_hz": 0.0}, "sequence.frequency_hz"),
    ({"order": (0, 0, 1)}, "sequence.order"),
    ({"pattern": "zigzag"}, "sequence.pattern"),  # run-time changes bypass the YAML type check
    ({"duty": 1.5}, "sequence.duty"),
    ({"phase_offsets_deg": (0.0,)}, "sequence.phase_offsets_deg"),
])
def test_invalid_changes_are_rejected_naming_the_field(changes, field):
    with pytest.raises(SequenceError, match=f"^{field}"):
        validated(SCENE, SEQ, **changes)


def test_malformed_sequence_in_a_scene_fails_at_load():
    text = (SCENES / "lattice_11x15_ball.yaml").read_text()
    with pytest.raises(SceneError, match=r"sequence\.rows\[1\]\[0\]: 'row1_left_typo' is not an expanding servo"):
        parse_scene(text.replace("- [row1_left,", "- [row1_left_typo,"))
    with pytest.raises(SceneError, match=r"sequence\.rows\[1\]\[0\]: servo 'row0_left' appears in two rows"):
        parse_scene(text.replace("- [row1_left,", "- [row0_left,"))
    with pytest.raises(SceneError, match=r"sequence\.pattern: must be one of 'travelling_forward'"):
        parse_scene(text.replace("pattern: travelling_forward", "pattern: zigzag"))
    with pytest.raises(SceneError, match=r"sequence\.frequency_hz: must lie in \(0, 50\]"):
        parse_scene(text.replace("frequency_hz: 0.5", "frequency_hz: -2"))


def test_deadline_loop_keeps_its_rate_without_drift():
    ticks = []
    loop = DeadlineLoop(0.005, ticks.append)
    loop.start()
    time.sleep(0.5)
    loop.stop()
    deadlines = np.array(ticks)
    assert 80 <= len(deadlines) <= 101
    np.testing.assert_allclose(np.diff(deadlines), 0.005, atol=1e-9)  # absolute deadlines: no drift
    assert np.all(loop.lateness_s() >= 0)


def test_deadline_loop_counts_overruns_and_reports_errors():
    def slow(_deadline):
        time.sleep(0.035)

    loop = DeadlineLoop(0.01, slow)
    loop.start()
    time.sleep(0.3)
    loop.stop()
    assert loop.overruns >= 10
    failing = DeadlineLoop(0.01, lambda _d: 1 / 0)
    failing.start()
    time.sleep(0.1)
    failing.stop()
    assert isinstance(failing.error, ZeroDivisionError)
    with pytest.raises(ValueError):
        DeadlineLoop(0.0, lambda _d: None)
