"""rads bag play: recorded timing and QoS, /clock, nodes on sim time, and the predictor re-run on a recorded run."""

from __future__ import annotations

import re
import signal
import time

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from conftest import SCENES
from ros_helpers import Peer, flushed_messages, fresh_domain_id, node_process, rads_process, ros_env
from rads.bag_play import BagSource, PlayError, PlayOptions, play
from rads.bagfile import TYPESTORE, BagRecorder
from rads.bag_tools import surface_series
from rads.play_commands import playback_qos

BALL = str(SCENES / "lattice_11x15_ball.yaml")
STATE = "/rads/servo/state"
SURFACE = "/rads/model/surface"


def string_bytes(text: str) -> bytes:
    message = TYPESTORE.types["std_msgs/msg/String"](data=text)
    return bytes(TYPESTORE.serialize_cdr(message, "std_msgs/msg/String"))


def read_bag(path) -> dict[str, list[tuple[int, bytes]]]:
    """topic -> [(receive ns, raw)] in bag order."""
    topics: dict[str, list] = {}
    with AnyReader([path], default_typestore=TYPESTORE) as reader:
        for connection, timestamp, raw in reader.messages():
            topics.setdefault(connection.topic, []).append((timestamp, bytes(raw)))
    return topics


class FakeClock:
    """A monotonic clock that advances only by sleeping; ``stall_at`` adds one delay at that sleep."""

    def __init__(self, stall_at: int | None = None, stall_s: float = 0.0):
        self.t = 50.0
        self.sleeps = 0
        self.stall_at, self.stall_s = stall_at, stall_s

    def now(self) -> float:
        return self.t

    def sleep_until(self, deadline: float) -> None:
        self.sleeps += 1
        self.t = max(self.t, deadline) + (self.stall_s if self.sleeps == self.stall_at else 0.0)


@pytest.fixture
def small_bag(tmp_path):
    """Two topics at irregular receive times, 1 s after the run info."""
    bag = tmp_path / "bag"
    recorder = BagRecorder(bag, {"start_ns": 1_000_000_000})
    times = {"/a": [2.0, 2.013, 2.5, 2.5, 3.25], "/b": [2.001, 2.9, 4.0]}
    merged = sorted((t, topic, i) for topic, ts in times.items() for i, t in enumerate(ts))
    for t, topic, i in merged:
        recorder.write(topic, "std_msgs/msg/String", int(round(t * 1e9)), string_bytes(f"{topic} {i}"))
    recorder.close()
    return bag, merged


def test_messages_are_published_at_their_scaled_receive_times_with_a_clock_grid(small_bag):
    bag, merged = small_bag
    source = BagSource(bag)
    topics = [t.topic for t in source.select([])]
    assert topics == ["/a", "/b"]  # the run info is not played unless named
    clock, sent, ticks = FakeClock(), [], []
    report = play(source, topics, PlayOptions(rate=2.0, start_s=1.05, clock_hz=10.0),
                  lambda topic, raw: sent.append((clock.now(), topic, raw)), lambda ns: ticks.append((clock.now(), ns)),
                  clock.sleep_until, clock.now)
    source.close()
    first_ns = 2_050_000_000  # bag start (the run info at 1 s) + 1.05 s
    expected = [(t, topic, i) for t, topic, i in merged if t * 1e9 >= first_ns]
    assert [(topic, raw) for _, topic, raw in sent] == \
        [(topic, string_bytes(f"{topic} {i}")) for _, topic, i in expected]
    t0 = 50.0
    assert [s for s, _, _ in sent] == pytest.approx([t0 + (t - 2.05) / 2.0 for t, _, _ in expected], abs=1e-9)
    assert max(report.lateness_s) == pytest.approx(0.0, abs=1e-9)
    # the clock: every 0.1 s of playback, 0.2 s of bag time, up to the last message
    grid = ticks[:-1]
    assert [w for w, _ in grid] == pytest.approx([t0 + 0.1 * k for k in range(len(grid))], abs=1e-9)
    assert [ns for _, ns in grid] == [first_ns + 200_000_000 * k for k in range(len(grid))]
    assert ticks[-1] == (sent[-1][0], 4_000_000_000)
    assert report.published == {"/a": 3, "/b": 2} and report.clock_ticks == len(ticks) == 11


def test_a_stall_makes_messages_late_but_the_schedule_does_not_slip_and_the_clock_does_not_burst(small_bag):
    bag, merged = small_bag
    source = BagSource(bag)
    clock, sent, ticks = FakeClock(stall_at=3, stall_s=0.35), [], []
    report = play(source, ["/a", "/b"], PlayOptions(clock_hz=100.0), lambda topic, raw: sent.append(clock.now()),
                  lambda ns: ticks.append(clock.now()), clock.sleep_until, clock.now)
    source.close()
    due = [50.0 + (t - 1.0) for t, _, _ in merged]
    assert max(np.array(sent) - np.array(due)) == pytest.approx(0.0, abs=1e-9)  # the stall came before them
    gaps = np.diff(ticks[:-1])  # the last tick goes out with the last message
    assert gaps.max() == pytest.approx(0.36, abs=1e-9)  # the stalled tick 50.02 -> 50.37
    assert gaps.min() >= 0.01 - 1e-9  # then the grid again (50.38, ...): no burst of missed ticks
    assert report.clock_ticks == len(ticks)
    # a stall while a message is due: it and the next one go out late, the rest on their times
    source = BagSource(bag)
    clock, sent = FakeClock(stall_at=2, stall_s=0.3), []
    report = play(source, ["/a", "/b"], PlayOptions(), lambda topic, raw: sent.append(clock.now()), None,
                  clock.sleep_until, clock.now)
    source.close()
    assert list(report.lateness_s) == pytest.approx([0.0, 0.3, 0.288, 0.0, 0.0, 0.0, 0.0, 0.0], abs=1e-9)
    assert np.array(sent) - np.array(due) == pytest.approx(list(report.lateness_s), abs=1e-9)


def test_play_options_and_topics_are_checked(small_bag):
    bag, _ = small_bag
    with pytest.raises(PlayError, match="rate must be a positive number"):
        PlayOptions(rate=0.0)
    with pytest.raises(PlayError, match="start must be"):
        PlayOptions(start_s=-1.0)
    source = BagSource(bag)
    with pytest.raises(PlayError, match=r"no topic /nope in the bag \(it has /a, /b, /rads/run_info\)"):
        source.select(["/a", "/nope"])
    with pytest.raises(PlayError, match="beyond the bag's end"):
        play(source, ["/a"], PlayOptions(start_s=9.0), lambda *_: None)
    source.close()
    with pytest.raises(PlayError, match="no such bag"):
        BagSource(bag.parent / "missing")


def test_recorded_qos_becomes_the_publishers_qos():
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    infinite = QosTime(sec=9223372036, nsec=854775807)

    def offered(reliability, durability=QosDurability.VOLATILE):
        return Qos(history=QosHistory.UNKNOWN, depth=0, reliability=reliability, durability=durability,
                   deadline=infinite, lifespan=QosTime(sec=2, nsec=0), liveliness=QosLiveliness.AUTOMATIC,
                   liveliness_lease_duration=infinite, avoid_ros_namespace_conventions=False)

    profile, note = playback_qos([offered(QosReliability.BEST_EFFORT, QosDurability.TRANSIENT_LOCAL)], 7)
    assert note is None and profile.depth == 7
    assert profile.reliability == ReliabilityPolicy.BEST_EFFORT
    assert profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert profile.lifespan.nanoseconds == 2_000_000_000 and profile.deadline.nanoseconds == 0  # 0: infinite
    profile, note = playback_qos([offered(QosReliability.BEST_EFFORT), offered(QosReliability.RELIABLE)], 100)
    assert profile.reliability == ReliabilityPolicy.RELIABLE and "different QoS" in note
    profile, note = playback_qos([], 100)
    assert profile.reliability == ReliabilityPolicy.RELIABLE and "no offered QoS" in note


def test_bag_play_usage_errors_exit_2(tmp_path, small_bag):
    bag, _ = small_bag
    env = ros_env(tmp_path, fresh_domain_id())
    for args, message in ((["bag", "play", str(tmp_path / "missing")], "no such bag"),
                          (["bag", "play", str(bag), "--topics", "/nope"], "no topic /nope in the bag"),
                          (["bag", "play", "--topics", "/a"], "the bag directory is missing"),
                          (["bag", "play", str(bag), "--rate", "0"], "must be a positive number")):
        run = rads_process(args, env)
        assert run.finish(timeout=60) == 2, run.output()
        assert message in run.output()


def offsets_ms(new_ns: list[int], original_ns: list[int]) -> np.ndarray:
    """Each message's time from the first one in the re-run, minus the same in the original [ms]."""
    return ((np.array(new_ns) - new_ns[0]) - (np.array(original_ns) - original_ns[0])) / 1e6


def interpolated(stamps: np.ndarray, clouds: np.ndarray, t: float) -> np.ndarray:
    k = int(np.clip(np.searchsorted(stamps, t), 1, len(stamps) - 1))
    w = (t - stamps[k - 1]) / (stamps[k] - stamps[k - 1])
    return (1 - w) * clouds[k - 1] + w * clouds[k]


#: Cell angles of the re-run surface against the original surface at the same time.  The re-run's time
#: is the recorder's receive time of each state, which trails the plant's stamp by the delivery latency
#: (ms, tens of ms on a loaded machine), so each re-run surface is compared with the original within
#: +/- SHIFT_S of its stamp; what is left comes from the 10 Hz interpolation and the predictor stepping
#: on the latest state at its ticks (measured: 0.27 deg with a 15 deg swing).  A loaded machine may
#: deliver a single state later than that: every surface must match within the replay's drift bound
#: (MAX_DRIFT_S), and all but a few within SHIFT_S.
SHIFT_S = 0.06
MAX_DRIFT_S = 0.25
LATE_SURFACES_ALLOWED = 0.1
ANGLE_TOLERANCE_DEG = 1.0
#: Seconds of bag time after the first played state before the predictor's surfaces are compared.
STATE_DELIVERY_S = 0.5


def test_predictor_rerun_of_a_recorded_run_through_bag_play(tmp_path):
    env = ros_env(tmp_path, fresh_domain_id())
    original, rerun = tmp_path / "original", tmp_path / "rerun"
    launch = rads_process(["launch", BALL, "--sim", "--no-camera", "--record", str(original), "--duration", "9"], env)
    assert launch.finish(timeout=90) == 0, launch.output()
    recorded = read_bag(original)
    assert len(recorded[STATE]) >= 100, launch.output()

    predictor = node_process("rads_model.node", env, f"scene:={BALL}", "mode:=predictor", "use_sim_time:=true")
    recorder = node_process("rads.recorder", env, f"bag:={rerun}", f"topics:=[{STATE},{SURFACE},/clock]")
    predictor.wait_for(r"predictor mode", timeout=60)
    recorder.wait_for(r"recording 3 topics", timeout=60)
    player = rads_process(["bag", "play", str(original), "--topics", STATE, "--clock", "--wait-for-subscribers", "2"],
                          env)
    assert player.finish(timeout=120) == 0, player.output()
    report = player.wait_for(r"played (\d+) messages .*lateness p50 ([\d.]+) ms, p99 ([\d.]+) ms, max ([\d.]+) ms; "
                             r"/clock published (\d+) times")
    assert int(report.group(1)) == len(recorded[STATE])
    assert player.wait_for(r"/rads/servo/state \(sensor_msgs/msg/JointState, \d+ messages\): reliable, volatile")
    predictor.finish(sig=signal.SIGINT, timeout=30)
    assert recorder.finish(sig=signal.SIGINT, timeout=30) == 0, recorder.output()
    replayed = read_bag(rerun)

    # every state, byte for byte, in order
    assert [raw for _, raw in replayed[STATE]] == [raw for _, raw in recorded[STATE]]
    # timing: the intervals between states as recorded; no drift accumulates over the run
    offsets = offsets_ms([t for t, _ in replayed[STATE]], [t for t, _ in recorded[STATE]])
    interval_errors = np.abs(np.diff(offsets))
    summary = (f"interval error p50 {np.median(interval_errors):.2f} ms, p99 {np.percentile(interval_errors, 99):.2f} "
               f"ms, max {interval_errors.max():.2f} ms; within 5 ms: {np.mean(interval_errors <= 5) * 100:.0f} %; "
               f"drift max {np.abs(offsets).max():.2f} ms; player lateness p50 {report.group(2)} ms, "
               f"p99 {report.group(3)} ms, max {report.group(4)} ms")
    print(summary)
    assert np.median(interval_errors) <= 5.0, summary
    # a player that slept one interval per message would drift
    assert np.abs(offsets).max() <= MAX_DRIFT_S * 1e3, summary

    # /clock: published through the run on the bag's time
    all_ns = [t for ts in recorded.values() for t, _ in ts]
    start_ns, end_ns = min(all_ns), max(all_ns)
    clock = [TYPESTORE.deserialize_cdr(raw, "rosgraph_msgs/msg/Clock").clock for _, raw in replayed["/clock"]]
    clock_ns = np.array([c.sec * 1_000_000_000 + c.nanosec for c in clock])
    assert len(clock_ns) == int(report.group(5)) and len(clock_ns) >= 50 * (end_ns - start_ns) / 1e9
    assert np.all(np.diff(clock_ns) > 0) and start_ns <= clock_ns[0] and clock_ns[-1] <= end_ns

    # the predictor ran on /clock: its surfaces carry the bag's time (the wall clock is past the run by now)
    t_original, original_clouds = surface_series(original)
    t_rerun, rerun_clouds = surface_series(rerun)
    assert len(t_rerun) >= 10
    rounding_s = 1e-6  # surface_series gives sec + nanosec * 1e-9 as a float: not exactly ns / 1e9
    assert start_ns / 1e9 - rounding_s <= t_rerun.min() and t_rerun.max() <= end_ns / 1e9 + rounding_s
    # and its lattice follows the original run's: cell angles within ANGLE_TOLERANCE_DEG, once the first
    # played state has reached it (before, the predictor's lattice is at rest: a loaded machine may
    # deliver that state a few surfaces after the first /clock)
    first_state_s = recorded[STATE][0][0] / 1e9 + STATE_DELIVERY_S

    def angle_error_deg(t: float, cloud: np.ndarray, shift_s: float) -> float:
        """Smallest worst-cell angle error against the original surface within +/- shift_s of t."""
        return min(np.degrees(np.abs(cloud[:, 3] - interpolated(t_original, original_clouds, t + shift)[:, 3])).max()
                   for shift in np.linspace(-shift_s, shift_s, int(round(shift_s / 0.005)) + 1))

    compared = [(t, cloud) for t, cloud in zip(t_rerun, rerun_clouds)
                if max(t_original[0] + MAX_DRIFT_S, first_state_s) <= t <= t_original[-1] - MAX_DRIFT_S]
    errors = np.array([angle_error_deg(t, cloud, SHIFT_S) for t, cloud in compared])
    late_errors = np.array([angle_error_deg(t, cloud, MAX_DRIFT_S) for t, cloud in compared])
    swing = np.degrees(np.ptp(original_clouds[:, :, 3], axis=0)).max()
    print(f"re-run vs original: {len(errors)} surfaces, cell angle error max {errors.max():.3f} deg "
          f"(within {SHIFT_S * 1e3:.0f} ms), {late_errors.max():.3f} deg (within {MAX_DRIFT_S * 1e3:.0f} ms), "
          f"median {np.median(errors):.3f} deg; original swing {swing:.1f} deg; original surfaces "
          f"{t_original[0]:.2f}-{t_original[-1]:.2f} s ({len(t_original)}), re-run {t_rerun[0]:.2f}-{t_rerun[-1]:.2f} s "
          f"({len(t_rerun)}), first state {first_state_s:.2f} s")
    assert len(errors) >= 5 and late_errors.max() <= ANGLE_TOLERANCE_DEG, late_errors
    assert np.mean(errors > ANGLE_TOLERANCE_DEG) <= LATE_SURFACES_ALLOWED, errors
    assert swing >= 5 * ANGLE_TOLERANCE_DEG  # the comparison is not met by a still lattice


def test_nodes_stamp_with_clock_under_use_sim_time(tmp_path):
    """Plant model, sequencer and recorder with use_sim_time: stamps and receive times are /clock's."""
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    domain = fresh_domain_id()
    env = ros_env(tmp_path, domain)
    bag = tmp_path / "bag"
    model = node_process("rads_model.node", env, f"scene:={BALL}", "use_sim_time:=true")
    sequencer = node_process("rads_control.node", env, f"scene:={BALL}", "use_sim_time:=true")
    recorder = node_process("rads.recorder", env, f"bag:={bag}", "use_sim_time:=true",
                            "topics:=[/rads/servo/command,/rads/servo/state]")
    recorder.wait_for(r"recording 2 topics", timeout=90)  # a loaded machine may start it last
    peer = Peer(domain)
    try:
        clock_pub = peer.node.create_publisher(Clock, "/clock", QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE))
        seen = {"/rads/servo/state": [], "/rads/servo/command": []}
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE)
        for topic, stamps in seen.items():
            peer.node.create_subscription(JointState, topic, lambda m, s=stamps: s.append(
                m.header.stamp.sec + m.header.stamp.nanosec * 1e-9), qos)
        sim = {"ns": 1000 * 10**9}

        def tick():
            sim["ns"] += 10_000_000
            message = Clock()
            message.clock.sec, message.clock.nanosec = divmod(sim["ns"], 10**9)
            clock_pub.publish(message)

        peer.node.create_timer(0.01, tick)
        # until the recorder has filed both topics under /clock times too (it drops what comes before its
        # first /clock, and its /clock subscription may match late on a loaded machine)
        def filed() -> bool:
            flushed = flushed_messages(bag)
            return all(len(flushed.get(topic, ())) >= 10 for topic in seen)

        peer.spin_until(lambda: all(len(s) >= 50 for s in seen.values()) and filed(), 120,
                        "stamped states and commands, seen and recorded")
    finally:
        peer.close()
    for process in (model, sequencer, recorder):
        assert process.finish(sig=signal.SIGINT, timeout=30) == 0, process.output()
    for topic, stamps in seen.items():
        later = [s for s in stamps if s > 0]  # before the first /clock a node's time is 0
        assert later and 1000.0 < min(later) and max(later) <= sim["ns"] / 1e9 + 1e-6, (topic, later[:3], later[-3:])
    recorded = read_bag(bag)
    receive_s = [t / 1e9 for ts in recorded.values() for t, _ in ts]
    assert min(receive_s) > 1000.0 and max(receive_s) <= sim["ns"] / 1e9 + 1e-6
    assert recorded["/rads/run_info"][0][0] == min(t for ts in recorded.values() for t, _ in ts)


def test_sigterm_ends_a_looping_play_with_its_summary(tmp_path, small_bag):
    bag, _ = small_bag
    player = rads_process(["bag", "play", str(bag), "--loop", "--rate", "4"], ros_env(tmp_path, fresh_domain_id()))
    player.wait_for(r"\[play\] playing 8 messages on 2 topics .* looping", timeout=60)
    time.sleep(1.0)  # into a later pass
    assert player.finish(sig=signal.SIGTERM, timeout=30) == 0, player.output()
    assert re.search(r"played \d+ messages in [\d.]+ s \(interrupted\)", player.output()), player.output()
