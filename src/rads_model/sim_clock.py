"""Simulated time over ROS: the plant's ``/clock`` and the lockstep barrier (``rads_model.lockstep``).

``SimClock`` (in the model node in plant mode, ``sim_clock:=true``) owns time.  It advances the
simulated time in steps of the model's period and publishes each step's time on ``/clock``
(rosgraph_msgs/Clock), after the step's outputs; in lockstep only once they have been taken by
every participant that reads them and has outputs of its own (a recorder is waited for before the
next step instead), so a node acting on clock time T has every message the plant
published up to T, whatever the order DDS delivered the topics in.  It paces the steps to ``real_time_factor`` times
the wall clock (0: as fast as the loop goes); a machine too slow for that factor gets fewer steps
a second, never a skipped one.  With ``lockstep`` it advances past a time only when the loop is
quiescent at it (``lockstep.Barrier``): every participant has acted on that time and every message
on a counted topic has been taken by every participant that reads it.  A participant that has not
answered within ``timeout_s`` stops the run with a ``NodeFailure`` naming it and the step.

``LockstepParticipant`` is how a node takes part: it reports on ``/rads/sim/progress``
(diagnostic_msgs/DiagnosticStatus: ``name`` the node, ``values`` the ``lockstep.Progress`` pairs),
counts what the node takes from its inputs (``subscription``) and publishes (``publish``).  An
active participant (``on_clock`` and ``period_ns`` given: the sequencer, the camera) is due on the
first ``/clock`` time and then every period (on the first clock time at or after it): there it
calls ``on_clock(time_ns)`` with the node's clock already at that time, then reports that it acted
and when it is due next.  A passive one (the tracker, the recorder) only takes messages.  Until the
first ``/clock`` it reports that it joined, once its inputs have publishers (unless
``wait_for_inputs`` is false: a recorder of topics that may never be published).  Reports are
coalesced: one for every batch of callbacks the executor runs.  What another participant sends in
the step may arrive before or after the clock: a node that reads one (a controller reading the
tracker's fixes) uses only those stamped before the time it acts on.
"""

from __future__ import annotations

import time
from typing import Callable

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from rosgraph_msgs.msg import Clock as ClockMessage

from .lockstep import JOINED, Barrier, LockstepError, Progress
from .ros_support import NodeFailure, RunFinished

CLOCK_TOPIC = "/clock"
PROGRESS_TOPIC = "/rads/sim/progress"
#: Reliable and in order.  The reports of every participant share one history at the plant's reader (a
#: topic without keys is one instance): deep enough that none is dropped while the plant is busy with a
#: solve, though each participant's newest report would do.
PROGRESS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)
#: The plant sends a time only once the last one was acted on: a short history is enough.
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE)
#: How often (s, wall) the achieved real-time factor is logged and published on /diagnostics.
REPORT_EVERY_S = 5.0
#: Wall time (s) the plant waits, once everything matched, before time 0.
SETTLE_S = 0.2


def _ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


class LockstepParticipant:
    """A node's part in the lockstep barrier (see the module docstring)."""

    def __init__(self, node: Node, on_clock: Callable[[int], None] | None = None, period_ns: int | None = None,
                 wait_for_inputs: bool = True):
        if (on_clock is None) != (period_ns is None) or (period_ns is not None and period_ns <= 0):
            raise ValueError("an active lockstep participant needs on_clock and a period_ns > 0, a passive one neither")
        self.node = node
        self._wait_for_inputs = wait_for_inputs
        self.progress = Progress(node.get_name(), due_ns=None if on_clock is None else 0)
        self._on_clock, self._period_ns = on_clock, period_ns
        self._inputs, self._outputs = [], []
        self._publisher = node.create_publisher(DiagnosticStatus, PROGRESS_TOPIC, PROGRESS_QOS)
        self._pending = node.create_guard_condition(self._send)
        self._dirty = False
        if on_clock is not None:
            node.create_subscription(ClockMessage, CLOCK_TOPIC, self._clock, CLOCK_QOS)
        self._join_timer = node.create_timer(0.2, self._join, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def subscription(self, msg_type, topic: str, callback, qos, raw: bool = False):
        """``node.create_subscription`` whose takes are counted (the callback runs first)."""
        self.progress.consumed.setdefault(topic, 0)

        def counted(message) -> None:
            callback(message)
            self.progress.consumed[topic] += 1
            self.report()

        subscription = self.node.create_subscription(msg_type, topic, counted, qos, raw=raw)
        self._inputs.append(subscription)
        return subscription

    def output(self, publisher):
        """Declare a counted output (its matched subscribers go into the join reports); returns it."""
        self._outputs.append(publisher)
        return publisher

    def publish(self, publisher, message) -> None:
        """Publish and count it (reported with the node's next report)."""
        publisher.publish(message)
        topic = publisher.topic_name
        self.progress.published[topic] = self.progress.published.get(topic, 0) + 1

    def report(self) -> None:
        """Report the progress once the executor has run the callbacks ready now (one report for them all)."""
        if not self._dirty:
            self._dirty = True
            self._pending.trigger()

    def _send(self) -> None:
        self._dirty = False
        status = DiagnosticStatus(name=self.progress.node, message="lockstep progress",
                                  values=[KeyValue(key=k, value=v) for k, v in self.progress.to_pairs()])
        self._publisher.publish(status)

    def _join(self) -> None:
        """Until the first clock time: report that the node is ready, once its inputs have publishers."""
        if self.progress.acted_ns != JOINED or self.node.get_clock().now().nanoseconds > 0:
            self._join_timer.cancel()
            return
        inputs = not self._wait_for_inputs or all(s.get_publisher_count() > 0 for s in self._inputs)
        if inputs and self._publisher.get_subscription_count() > 0:
            self.progress.subscribers = {p.topic_name: p.get_subscription_count() for p in self._outputs}
            self._send()  # repeated: a plant that matched late still hears it, and the matches grow

    def _clock(self, message: ClockMessage) -> None:
        time_ns = _ns(message.clock)
        due = self.progress.due_ns
        if time_ns < due or time_ns <= self.progress.acted_ns:
            return
        self.node.get_clock().set_ros_time_override(Time(nanoseconds=time_ns))  # before rclpy's time source sees it
        self._on_clock(time_ns)
        self.progress.acted_ns = time_ns
        self.progress.due_ns = due + self._period_ns * (1 + (time_ns - due) // self._period_ns)
        self.report()


class SimClock:
    """The plant's clock: steps, pacing, lockstep barrier, real-time factor (see the module docstring).

    ``step(time_ns)`` is the plant's step to that time: it publishes the step's outputs (through
    ``count`` for the counted topics).  ``consumed`` is what the plant has taken from its own counted
    inputs (the node keeps it).  ``duration_s`` (None: no end): after the step at that time, once the
    loop is quiescent, the clock raises ``RunFinished``."""

    def __init__(self, node: Node, step_s: float, step: Callable[[int], None], participants=(),
                 real_time_factor: float = 1.0, lockstep: bool = True, timeout_s: float = 5.0,
                 start_timeout_s: float = 120.0, duration_s: float | None = None, slack: dict | None = None):
        self.node = node
        self.step_ns = int(round(step_s * 1e9))
        self._step = step
        self.real_time_factor = real_time_factor
        self.lockstep = lockstep
        self.barrier = Barrier(participants, slack)
        self.consumed: dict[str, int] = {}
        self._outputs = []
        self.timeout_s, self.start_timeout_s = timeout_s, start_timeout_s
        self.end_ns = None if duration_s is None else int(round(duration_s * 1e9))
        self.time_ns: int | None = None  # the latest step's time (None: not started)
        self._previous_ns = -1
        self._unclocked = False  # the latest step's outputs are published, its /clock not yet
        self.steps = 0
        self._created = time.monotonic()
        self._joined_at: float | None = None
        self._wall0 = 0.0
        self._waiting_since = time.monotonic()
        self._last_report = (time.monotonic(), 0)
        self.waits = 0  # times the barrier held a step back
        self._clock_pub = node.create_publisher(ClockMessage, CLOCK_TOPIC, CLOCK_QOS)
        self._diagnostics = node.create_publisher(DiagnosticArray, "/diagnostics", 10)
        if lockstep:
            node.create_subscription(DiagnosticStatus, PROGRESS_TOPIC, self._on_progress, PROGRESS_QOS)
        # reports wake the clock in lockstep; the timer paces it, and watches start and timeouts
        poll_s = 0.002 if real_time_factor > 0 or not lockstep else 0.05
        self._timer = node.create_timer(poll_s, self.advance, clock=Clock(clock_type=ClockType.STEADY_TIME))

    # --- the barrier ------------------------------------------------------------------------------------------
    def output(self, publisher):
        """Declare one of the plant's counted outputs (time 0 waits until it matched its readers); returns it."""
        self._outputs.append(publisher)
        return publisher

    def count(self, publisher, message) -> None:
        publisher.publish(message)
        self.barrier.count_own(publisher.topic_name)

    def input(self, topic: str) -> None:
        """Declare one of the plant's counted inputs (time 0 waits until its publishers matched the plant)."""
        self.consumed.setdefault(topic, 0)

    def took(self, topic: str) -> None:
        """The plant took one message from its counted input ``topic``."""
        self.consumed[topic] = self.consumed.get(topic, 0) + 1
        self.advance()

    def _on_progress(self, message: DiagnosticStatus) -> None:
        try:
            self.barrier.report(Progress.from_pairs(message.name, [(v.key, v.value) for v in message.values]))
        except LockstepError as error:
            raise NodeFailure(str(error)) from None
        self.advance()

    def _waiting(self, time_ns: int | None, sinks: bool = True) -> list[str]:
        if not self.lockstep:
            return []
        if time_ns is None:
            return self.barrier.waiting_on(-1, self.consumed) or self.barrier.unmatched(
                {p.topic_name: p.get_subscription_count() for p in self._outputs}, self.consumed)
        return self.barrier.waiting_on(time_ns, self.consumed, sinks)

    # --- stepping ---------------------------------------------------------------------------------------------
    def advance(self) -> None:
        """Take as many steps as the barrier and the pacing allow (at most 20 ms of wall time at once)."""
        started = time.monotonic()
        while time.monotonic() - started < 0.02:
            if self._unclocked:  # the step's outputs are out: its time once they are taken (the others acted before)
                waiting = self._waiting(self._previous_ns, sinks=False)
                if waiting:
                    self._check_timeout(waiting)
                    return
                self._publish_clock()
            waiting = self._waiting(self.time_ns)
            if waiting:
                self._check_timeout(waiting)
                return
            if self.end_ns is not None and self.time_ns is not None and self.time_ns >= self.end_ns:
                self._finish()
            if self.time_ns is None and not self._ready_to_start():
                return
            next_ns = 0 if self.time_ns is None else self.time_ns + self.step_ns
            if self.real_time_factor > 0 and next_ns * 1e-9 > (time.monotonic() - self._wall0) * self.real_time_factor:
                return
            self._take_step(next_ns)

    def _ready_to_start(self) -> bool:
        now = time.monotonic()
        if self._joined_at is None:
            self._joined_at = now
        if now - self._joined_at < SETTLE_S:
            return False
        self._wall0 = now
        self._last_report = (now, 0)
        return True

    def _take_step(self, time_ns: int) -> None:
        self._previous_ns, self.time_ns = (-1 if self.time_ns is None else self.time_ns), time_ns
        self._step(time_ns)
        self.steps += 1
        self._waiting_since = time.monotonic()
        self._unclocked = True
        if not self.lockstep:
            self._publish_clock()

    def _publish_clock(self) -> None:
        message = ClockMessage()
        message.clock = Time(nanoseconds=self.time_ns).to_msg()
        self._clock_pub.publish(message)
        self._unclocked = False
        self._maybe_report()

    def _check_timeout(self, waiting: list[str]) -> None:
        now = time.monotonic()
        if self.time_ns is None:
            if now - self._created > self.start_timeout_s:
                raise NodeFailure(f"lockstep: the loop did not start within {self.start_timeout_s:g} s: waiting on "
                                  + "; ".join(waiting))
            return
        self.waits += 1
        if now - self._waiting_since > self.timeout_s:
            raise NodeFailure(f"lockstep: step {self.steps - 1} (t = {self.time_ns * 1e-9:.3f} s): no answer within "
                              f"{self.timeout_s:g} s from " + "; ".join(waiting))

    # --- real-time factor -------------------------------------------------------------------------------------
    def achieved(self) -> tuple[float, float]:
        """(simulated seconds, wall seconds) since time 0."""
        if self.time_ns is None:
            return 0.0, 0.0
        return self.time_ns * 1e-9, time.monotonic() - self._wall0

    def _maybe_report(self, force: bool = False) -> None:
        now = time.monotonic()
        then, sim_then = self._last_report
        if not force and now - then < REPORT_EVERY_S:
            return
        self._last_report = (now, self.time_ns)
        sim_s, wall_s = self.achieved()
        recent = (self.time_ns - sim_then) * 1e-9 / max(now - then, 1e-9)
        overall = sim_s / wall_s if wall_s > 0 else 0.0
        self.node.get_logger().info(f"sim time {sim_s:.2f} s after {wall_s:.1f} s wall: real-time factor "
                                    f"{recent:.2f} (overall {overall:.2f}, target "
                                    f"{self.real_time_factor:g}{' = as fast as possible' if not self.real_time_factor else ''})")
        values = {"sim_time_s": f"{sim_s:.3f}", "wall_s": f"{wall_s:.3f}", "real_time_factor": f"{overall:.4f}",
                  "recent_real_time_factor": f"{recent:.4f}", "target_real_time_factor": f"{self.real_time_factor:g}",
                  "lockstep": str(self.lockstep).lower(), "steps": str(self.steps)}
        status = DiagnosticStatus(level=bytes([0]), name="rads_model: sim clock", message=f"real-time factor {overall:.2f}",
                                  hardware_id="simulated bench",
                                  values=[KeyValue(key=k, value=v) for k, v in values.items()])
        array = DiagnosticArray(status=[status])
        array.header.stamp = Time(nanoseconds=self.time_ns or 0).to_msg()
        self._diagnostics.publish(array)

    def _finish(self) -> None:
        self._timer.cancel()
        self._maybe_report(force=True)
        sim_s, wall_s = self.achieved()
        raise RunFinished(f"simulated {sim_s:.3f} s in {wall_s:.2f} s wall (real-time factor "
                          f"{sim_s / max(wall_s, 1e-9):.2f}), {self.steps} steps")
