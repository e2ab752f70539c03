"""Sequencer core: schedules, patterns, validation; the deadline loop."""

import math
import threading
import time
import types

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from conftest import SCENES
from rads_control import timing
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


class _FakeTime:
    """The deadline loop's clock: moved on by the loop's waits and by the ticks' work, not by the machine."""

    def __init__(self):
        self.now = 1000.0

    def monotonic(self) -> float:
        return self.now


class _FakeStop:
    """Stands in for the loop's stop event: waiting moves the fake clock on by the delay plus an oversleep
    (a late wake-up) chosen per tick."""

    def __init__(self, clock: _FakeTime, oversleep, ticks_so_far):
        self.clock, self.oversleep, self.ticks_so_far = clock, oversleep, ticks_so_far
        self.flag, self.waited_before = False, set()

    def is_set(self) -> bool:
        return self.flag

    def set(self) -> None:
        self.flag = True

    def wait(self, delay: float) -> bool:
        k = self.ticks_so_far()
        self.waited_before.add(k)
        self.clock.now += delay + self.oversleep(k)
        return self.flag


def run_on_a_fake_clock(monkeypatch, period, ticks, work=lambda k: 0.0, oversleep=lambda k: 0.0):
    """Run a DeadlineLoop for ``ticks`` ticks on a fake clock: tick k takes ``work(k)`` seconds and the
    wait before it wakes ``oversleep(k)`` late.  Returns the loop and per tick (grid index of its
    deadline, its deadline, send time, finish time, whether it waited)."""
    clock = _FakeTime()
    monkeypatch.setattr(timing, "time", types.SimpleNamespace(monotonic=clock.monotonic))
    start, record, done = clock.now, [], threading.Event()

    def tick(deadline):
        sent = clock.now
        clock.now += work(len(record))
        record.append((deadline, sent, clock.now))
        if len(record) == ticks:
            stop.set()
            done.set()
    loop = DeadlineLoop(period, tick)
    stop = _FakeStop(clock, oversleep, lambda: len(record))
    loop._stop = stop
    loop.start()
    assert done.wait(30)
    loop.stop()
    rows = []
    for k, (deadline, sent, finished) in enumerate(record):
        index = round((deadline - start) / period) - 1  # the first deadline is one period after the start
        assert deadline == pytest.approx(start + (index + 1) * period, abs=1e-9), "a deadline off the grid"
        rows.append((index, deadline, sent, finished, k in stop.waited_before))
    return loop, rows


def test_deadline_loop_on_time_ticks_every_period(monkeypatch):
    loop, rows = run_on_a_fake_clock(monkeypatch, 0.01, 50, work=lambda k: 0.001)
    assert [index for index, *_ in rows] == list(range(50))
    assert all(waited for *_, waited in rows)
    np.testing.assert_allclose(loop.lateness_s(), 0.0, atol=1e-9)
    assert loop.overruns == 0


def test_a_12_ms_stall_is_one_late_tick_then_the_grid_again(monkeypatch):
    """A 10 ms loop whose tick 20 takes 12 ms: tick 21 goes out 2 ms late at once, tick 22 is back on
    its deadline; no deadline is dropped (tick 21 was less than a period late) and none is doubled."""
    loop, rows = run_on_a_fake_clock(monkeypatch, 0.01, 40, work=lambda k: 0.012 if k == 20 else 0.001)
    assert [index for index, *_ in rows] == list(range(40)) and loop.overruns == 0
    lateness = loop.lateness_s()
    assert lateness[21] == pytest.approx(0.002, abs=1e-9) and not rows[21][4]  # sent without waiting
    np.testing.assert_allclose(np.delete(lateness, 21), 0.0, atol=1e-9)
    sent = np.array([row[2] for row in rows])
    np.testing.assert_allclose(np.diff(sent)[19:23], [0.010, 0.012, 0.008, 0.010], atol=1e-9)


@pytest.mark.parametrize("stall_s, skipped, late_s", [
    (0.035, 2, [0.005, 0.0]),  # 25 ms behind: d21, d22 dropped, d23 5 ms late, d24 on time
    (0.0201, 1, [0.0001, 0.0]),  # 10.1 ms behind: d21 dropped, d22 0.1 ms late
    (0.0299, 1, [0.0099, 0.0009]),  # d22 9.9 ms late; its 1 ms of work makes d23 0.9 ms late; d24 on time
], ids=["35ms", "20.1ms", "29.9ms"])
def test_a_longer_stall_skips_the_deadlines_more_than_a_period_late(monkeypatch, stall_s, skipped, late_s):
    loop, rows = run_on_a_fake_clock(monkeypatch, 0.01, 40, work=lambda k: stall_s if k == 20 else 0.001)
    indices = [index for index, *_ in rows]
    assert indices == list(range(21)) + list(range(21 + skipped, 40 + skipped))
    assert loop.overruns == skipped
    lateness = loop.lateness_s()
    np.testing.assert_allclose(lateness[21:23], late_s, atol=1e-9)  # only what is less than a period late
    np.testing.assert_allclose(np.delete(lateness, [21, 22]), 0.0, atol=1e-9)
    assert all(waited for *_, waited in rows[23:])  # then once per period again


def test_a_late_wake_up_is_not_followed_by_a_burst(monkeypatch):
    """Woken 25 ms late for tick 20 of a 10 ms loop: tick 20 goes out 25 ms late, the deadline after it
    (already 16 ms past) is skipped, the next one (6 ms past) goes out at once, then the grid again."""
    loop, rows = run_on_a_fake_clock(monkeypatch, 0.01, 40, work=lambda k: 0.001,
                                     oversleep=lambda k: 0.025 if k == 20 else 0.0)
    assert [index for index, *_ in rows] == list(range(21)) + list(range(22, 41)) and loop.overruns == 1
    lateness = loop.lateness_s()
    np.testing.assert_allclose(lateness[20:23], [0.025, 0.006, 0.0], atol=1e-9)
    np.testing.assert_allclose(np.delete(lateness, [20, 21]), 0.0, atol=1e-9)


_disturbance = st.one_of(st.just(0.0), st.just(0.0), st.just(0.0), st.floats(0.0, 0.05))


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(works=st.lists(st.floats(0.0, 0.003) | st.floats(0.0, 0.05), min_size=60, max_size=60),
       oversleeps=st.lists(_disturbance, min_size=60, max_size=60))
def test_deadline_loop_invariants_under_any_stalls_and_late_wake_ups(monkeypatch, works, oversleeps):
    """10 ms loop, 60 ticks with arbitrary work (up to 5 periods) and late wake-ups (up to 5 periods),
    then 10 quiet ticks (3 ms of work, on-time wake-ups)."""
    period, quiet = 0.01, 10
    work = lambda k: works[k] if k < 60 else 0.003  # noqa: E731
    oversleep = lambda k: oversleeps[k] if k < 60 else 0.0  # noqa: E731
    loop, rows = run_on_a_fake_clock(monkeypatch, period, 60 + quiet, work, oversleep)
    indices = np.array([index for index, *_ in rows])
    lateness = loop.lateness_s()
    assert np.all(np.diff(indices) >= 1)  # on the absolute grid, each deadline at most once
    assert np.all(lateness >= -1e-9)  # never early
    # every grid deadline up to the last (quiet) tick was either served or counted as an overrun
    assert len(rows) + loop.overruns == indices[-1] + 1
    for (index, _, _, finished, _), (next_index, _, _, _, _) in zip(rows, rows[1:]):
        for skipped in range(index + 1, next_index):  # dropped only when already a period or more past
            assert finished - (1000.0 + (skipped + 1) * period) >= period - 1e-9
    for k, (_, deadline, sent, _, waited) in enumerate(rows):
        if waited:
            assert sent - deadline == pytest.approx(oversleep(k), abs=1e-9)  # late only by the late wake-up
        else:
            assert sent - deadline <= period + 1e-9  # a catch-up tick is less than a period late
    # no burst: three ticks after the last disturbance the loop is back on time, once per period
    assert all(waited for *_, waited in rows[60 + 2:])
    np.testing.assert_allclose(lateness[60 + 2:], 0.0, atol=1e-9)
    assert np.all(np.diff(indices[60 + 2:]) == 1)


def test_deadline_loop_on_the_real_clock_keeps_to_its_grid():
    """The thread on the machine's clock: however the scheduler treats it, deadlines stay on one grid
    and each skipped one is counted."""
    period, deadlines, enough = 0.005, [], threading.Event()

    def tick(deadline):
        deadlines.append(deadline)
        if len(deadlines) >= 20:
            enough.set()
    loop = DeadlineLoop(period, tick)
    loop.start()
    assert enough.wait(30)
    loop.stop()
    assert not loop._thread.is_alive()
    steps = np.diff(deadlines) / period
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)  # whole periods: no drift
    assert np.all(np.round(steps) >= 1)
    assert int(np.sum(np.round(steps) - 1)) <= loop.overruns  # every skipped deadline counted
    assert len(loop.lateness_s()) == len(deadlines) and np.all(loop.lateness_s() >= 0)


def test_deadline_loop_counts_overruns_and_reports_errors():
    ticks, enough = [], threading.Event()

    def slow(deadline):  # 35 ms of work per 10 ms period: at least 2 deadlines dropped after every tick
        time.sleep(0.035)
        ticks.append(deadline)
        if len(ticks) >= 4:
            enough.set()

    loop = DeadlineLoop(0.01, slow)
    loop.start()
    assert enough.wait(30)
    loop.stop()
    assert loop.overruns >= 2 * len(ticks)
    assert np.all(np.diff(ticks) >= 0.03 - 1e-9)
    failing = DeadlineLoop(0.01, lambda _d: 1 / 0)
    failing.start()
    failing._thread.join(30)  # the loop ends by itself on the error
    assert not failing._thread.is_alive() and isinstance(failing.error, ZeroDivisionError)
    failing.stop()
    for period in (0.0, -0.01, math.inf, math.nan):
        with pytest.raises(ValueError):
            DeadlineLoop(period, lambda _d: None)


# ---- every actuator gets a target; linear stages ------------------------------------------------------

BENCH_PATH = SCENES / "bench_3x3_firmware.yaml"
BENCH = load_scene(BENCH_PATH)
BENCH_TEXT = BENCH_PATH.read_text()


def test_targets_cover_every_actuator_of_the_scene():
    for scene in (SCENE, BENCH):
        schedule = Schedule(scene, scene.sequence)
        for t in (0.0, 3.7, 41.0):
            targets = schedule.targets(t)
            assert sorted(targets) == sorted(a.name for a in scene.actuators)
            assert all(math.isfinite(v) for v in targets.values())


def test_actuators_outside_the_sequence_rest_at_the_centre_or_the_lower_limit():
    text = BENCH_TEXT.replace("    - [expand_1_1]\n", "").replace(
        "stages: [linear_0_0, linear_0_1, linear_0_2, linear_1_0, linear_1_1, linear_1_2, linear_2_0, linear_2_1, "
        "linear_2_2]", "stages: [linear_1_1]")
    scene = parse_scene(text)
    schedule = Schedule(scene, scene.sequence)
    for t in np.linspace(0, 120, 37):
        targets = schedule.targets(t)
        assert targets["expand_1_1"] == pytest.approx(math.radians(90.0))  # centre_deg
        assert targets["linear_0_0"] == 0.0 and targets["linear_2_2"] == 0.0  # min_mm of those stages
    heights = [schedule.targets(t)["linear_1_1"] for t in np.linspace(0, 60, 601)]
    assert max(heights) == pytest.approx(0.006, abs=1e-6) and min(heights) == pytest.approx(0.002, abs=1e-6)
    without = parse_scene(BENCH_TEXT[:BENCH_TEXT.index("  linear:\n")])  # no linear section: every stage at rest
    assert {name: v for name, v in Schedule(without, without.sequence).targets(12.0).items()
            if name.startswith("linear")} == {f"linear_{r}_{c}": 0.0 for r in range(3) for c in range(3)}


def test_the_bench_stage_pattern_stays_within_limits_and_travels_along_the_list():
    schedule = Schedule(BENCH, BENCH.sequence)
    pattern = BENCH.sequence.linear
    times = np.linspace(0, pattern.period_s, 6001)
    heights = np.array([[schedule.targets(t)[name] for name in pattern.stages] for t in times]) * 1e3
    for stage, column in zip(pattern.stages, heights.T):
        low, high = (v * 1e3 for v in BENCH.joint_limits_si(BENCH.actuator(stage)))
        assert low <= column.min() and column.max() <= high
        assert column.max() == pytest.approx(pattern.centre_mm + pattern.amplitude_mm, abs=1e-3)
        assert column.min() == pytest.approx(pattern.centre_mm - pattern.amplitude_mm, abs=1e-3)
    peaks = times[np.argmax(heights, axis=0)]
    lag_s = pattern.period_s * pattern.phase_step_deg / 360
    np.testing.assert_allclose(np.diff(peaks) % pattern.period_s, lag_s, atol=0.02)


LINEAR_ALL = ("stages: [linear_0_0, linear_0_1, linear_0_2, linear_1_0, linear_1_1, linear_1_2, linear_2_0, "
              "linear_2_1, linear_2_2]")


@pytest.mark.parametrize("old, new, field, reason", [
    (LINEAR_ALL, "stages: [linear_0_0, lift_9]", "sequence.linear.stages[1]", "'lift_9' is not a linear stage"),
    (LINEAR_ALL, "stages: [linear_0_0, expand_1_1]", "sequence.linear.stages[1]",
     "'expand_1_1' is not a linear stage"),
    (LINEAR_ALL, "stages: [linear_0_0, linear_0_0]", "sequence.linear.stages[1]", "appears twice"),
    (LINEAR_ALL, "stages: []", "sequence.linear.stages", "at least one linear stage"),
    ("centre_mm: 4.0", "centre_mm: 19.0", "sequence.linear.amplitude_mm", "leaves the limits [0.0, 20.0]"),
    ("amplitude_mm: 2.0", "amplitude_mm: -1.0", "sequence.linear.amplitude_mm", "must be >= 0"),
    ("period_s: 60.0", "period_s: 0", "sequence.linear.period_s", "must be > 0"),
    ("period_s: 60.0", "period_s: 2.0", "sequence.linear.period_s", "exceeds the max_speed_mm_s 4.0"),
    ("period_s: 60.0", "period_s: 30.0", "sequence.linear.period_s", "one after another"),
    ("    centre_mm: 4.0\n", "", "sequence.linear.centre_mm", "required field is missing"),
    ("period_s: 60.0", "period_s: 60.0\n    speed: 3", "sequence.linear.speed", "unknown key"),
    ("rate_hz: 10.0", "rate_hz: 100.0", "sequence.rate_hz", "at most 15.2 lines/s"),
    ("    - [expand_1_1]\n", "", "sequence.rows", "'expand_1_1' is in no row"),
])
def test_malformed_linear_sections_fail_at_load_naming_the_field(old, new, field, reason):
    assert old in BENCH_TEXT
    text = BENCH_TEXT.replace(old, new, 1)
    if field == "sequence.rows":  # resting at the centre must suit a servo outside the rows
        text = text.replace("{name: expand_1_1, id: 12, cell: [1, 1]}",
                            "{name: expand_1_1, id: 12, cell: [1, 1], min_deg: 100.0}")
    with pytest.raises(SceneError) as info:
        parse_scene(text, "bench.yaml")
    assert info.value.field == field
    assert reason in info.value.reason
    assert str(info.value).startswith(f"bench.yaml: {field}: ")


def _pass_print_s(beliefs, goals, angles, baud=9600):
    """Wire time of one pass of the board's replies (DESIGN.md's formats, lines ending in CRLF)."""
    text = "".join(f"START_LINEAR,{ch},from={b},to={g}\r\nFINISH_LINEAR,{ch}\r\n"
                   for ch, (b, g) in enumerate(zip(beliefs, goals)))
    text += "".join(f"START_EXPANDING,{ch},angle={a}\r\nFINISH_EXPANDING,{ch}\r\n" for ch, a in angles.items())
    return len(text) * 10 / baud


def test_the_bench_sequence_suits_the_board_line_rate_and_blocking_stage_moves():
    """The board's loop as DESIGN.md describes it, fed the bench sequence by a host that sends each line at
    the start of the pass after which the board reads it: a line every two passes, the first of which
    moves the stages one after another at their speed.  Start-up (from rest to the pattern) excluded."""
    schedule = Schedule(BENCH, BENCH.sequence)
    stages = sorted((a for a in BENCH.actuators if a.kind == "linear"), key=lambda a: a.id)
    servos = {a.id: a.name for a in BENCH.expanding_actuators}
    speed_mm_s = {a.id: a.max_speed_mm_s for a in stages}

    def line_at(t):
        targets = schedule.targets(t)
        return ([round(targets[a.name] * 1e3) for a in stages],
                {ch: round(math.degrees(targets[name])) for ch, name in servos.items()})

    beliefs, angles = line_at(0.0)
    t, sampled_at, gaps, errors = 0.0, 0.0, [], []
    idle_pass_s = _pass_print_s(beliefs, beliefs, angles)
    while t < 2 * BENCH.sequence.linear.period_s:
        goals, new_angles = line_at(sampled_at)  # the line the board reads now
        moving_s = _pass_print_s(beliefs, goals, new_angles) + sum(
            abs(g - b) / speed_mm_s[ch] for ch, (b, g) in enumerate(zip(beliefs, goals))) + sum(
            abs(new_angles[ch] - angles[ch]) for ch in angles) / 600.0
        beliefs, angles = goals, new_angles
        sampled_at = t + moving_s  # the host sends the next line as the second pass starts
        idle_s = _pass_print_s(beliefs, beliefs, angles)
        gaps.append(moving_s + idle_s)
        t += moving_s + idle_s
        pattern = schedule.targets(t)
        errors.append(max(abs(b - pattern[a.name] * 1e3) for a, b in zip(stages, beliefs)))
    # moves take at most half the board's time at the pattern's peak: a line at most every 4 idle passes
    assert max(gaps) <= 4 * idle_pass_s
    assert max(errors) <= 1.5  # integer mm, one line period behind
    for goals in (line_at(s)[0] for s in np.linspace(0, 60, 121)):
        assert all(a.min_mm <= g <= a.max_mm for a, g in zip(stages, goals))
