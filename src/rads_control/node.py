"""Sequencer node: publishes row actuation targets on ``/rads/servo/command`` at a fixed rate.

The schedule comes from the scene's ``sequence`` section; parameters override
it and can be changed at run time (validated, rejected with a reason):
``pattern``, ``frequency_hz``, ``amplitude_deg``, ``order`` (row permutation).
Commands are sent from a dedicated thread against absolute deadlines on the
monotonic clock; the achieved jitter is logged at shutdown.

Services (std_srvs/Trigger): ``~/start``, ``~/stop``, ``~/reverse`` (swap
travelling_forward and travelling_backward).

Other parameters: ``scene`` (path, required), ``autostart`` (true),
``wait_for_subscribers`` (start only once this many subscribers matched, 0),
``rate_hz`` (command rate, default from the sequence), ``segments`` (a program instead of the
scene's pattern: travelling waves one after another, each ``ORDER:AMPLITUDE_DEG:FREQUENCY_HZ:DURATION_S``,
e.g. ``["012:10:1:6", "102:15:0.7:7"]``; ``rads_control.sequence.Program``; not changeable at run time).

On simulated time (``use_sim_time:=true``) with ``lockstep:=true`` (``rads bench``, ``rads launch --sim``)
the node takes part in the plant's lockstep barrier (``rads_model.sim_clock``): it sends the command
for each ``/clock`` time its rate makes due, stamped with that time, and the sequence's phase is the
clock time since its first command; there is no thread and no wall clock then.

Closed-loop mode (``closed_loop:=true``, ``rads_control.positioning_ros``): the wave is chosen
by the positioner from the tracked ball (``/rads/ball/position``) to reach the targets of
``target_mm`` ([x1, y1, x2, y2, ...] mm, changeable at run time) or ``/rads/ball/target``
(geometry_msgs/PointStamped, metres); between waves (the stop) it repeats its last command, so
the servos hold still and the skin with them (before the first wave: every servo at its centre);
at a target that is a hold site (``rads_model.hold_sites``) it commands the site's pose, whose
well holds the ball, and carries the ball there from well to well (release poses, then the next
site's pose).  Its status goes to ``/diagnostics`` and the log.  Further parameters:
``regime_map`` (CSV of ``rads sweep``; default ``<scene stem>.regimes.csv`` beside the scene),
``tolerance_mm`` (8), ``hold_s`` (2), ``control_rate_hz`` (10), ``hold_sites`` (true).  ``pattern``, ``frequency_hz``, ``amplitude_deg`` and
``order`` are then the positioner's, not changeable.
"""

from __future__ import annotations

import sys
import threading

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from rads_model.hold_sites import Pose
from rads_model.ros_support import (COMMAND_TOPIC, RELIABLE_QOS, declare, interrupts_deferred, joint_state, node_main,
                                    positive, uses_sim_time)
from rads_model.scene import load_scene
from rads_model.sim_clock import LockstepParticipant

from .sequence import Program, Schedule, Segment, SequenceError, travelling_wave, validated
from .timing import DeadlineLoop

RUNTIME = ("pattern", "frequency_hz", "amplitude_deg", "order")
REVERSED = {"travelling_forward": "travelling_backward", "travelling_backward": "travelling_forward"}


class SequencerNode(Node):
    def __init__(self):
        super().__init__("rads_sequencer")
        scene_path = declare(self, "scene", "", "scene YAML file", bool, "a scene file is required")
        self.scene = load_scene(scene_path)
        if self.scene.sequence is None:
            raise SequenceError(f"{scene_path}: sequence: the scene has no sequence section")
        base = self.scene.sequence
        rate_hz = declare(self, "rate_hz", base.rate_hz, "command rate [Hz]", positive, "must be > 0")
        changes = {
            "pattern": declare(self, "pattern", base.pattern, "named pattern"),
            "frequency_hz": float(declare(self, "frequency_hz", base.frequency_hz, "wave frequency [Hz]")),
            "amplitude_deg": float(declare(self, "amplitude_deg", base.amplitude_deg, "wave amplitude [deg]")),
            "order": tuple(declare(self, "order", list(base.order or range(len(base.rows))),
                                   "actuation order of the rows (a permutation)")),
        }
        self.schedule = Schedule(self.scene, validated(self.scene, base, rate_hz=float(rate_hz), **changes))
        segments = [text for text in declare(self, "segments", [""], "a program of travelling waves, each "
                                             "ORDER:AMPLITUDE_DEG:FREQUENCY_HZ:DURATION_S") if text]
        self.program = Program(self.scene, [Segment.parse(text) for text in segments]) if segments else None
        if self.program is not None:
            self.schedule = self.program
        self.wait_for = declare(self, "wait_for_subscribers", 0, "subscribers to wait for before starting",
                                lambda v: isinstance(v, int) and v >= 0, "must be an integer >= 0")
        self.publisher = self.create_publisher(JointState, COMMAND_TOPIC, RELIABLE_QOS)
        self.create_service(Trigger, "~/start", self.on_start)
        self.create_service(Trigger, "~/stop", self.on_stop)
        self.create_service(Trigger, "~/reverse", self.on_reverse)
        self.published = 0
        self._last = self.schedule.rest_array()  # the last command sent
        self.holding = None  # closed loop between waves: the command repeated (targets array)
        self._lock = threading.Lock()
        self._running = threading.Event()
        if declare(self, "autostart", True, "start the sequence at once"):
            self._running.set()
        self._t0 = None
        self.closed_loop = None
        if declare(self, "closed_loop", False, "choose the wave from the tracked ball to reach targets"):
            if self.program is not None:
                raise SequenceError("parameter 'segments': not with closed_loop (the loop chooses the waves)")
            from .positioning_ros import PositioningLink

            self.holding = self.schedule.rest_array()
            self.closed_loop = PositioningLink(self, self.scene, scene_path, self.apply)
        self.participant = self.loop = None
        if declare(self, "lockstep", False, "take part in the simulated plant's lockstep barrier (sim time)"):
            self.participant = LockstepParticipant(self, lambda time_ns: self.tick(time_ns * 1e-9),
                                                   int(round(1e9 / float(rate_hz))))
            self.participant.output(self.publisher)
        self.add_on_set_parameters_callback(self.on_set_parameters)  # after declaring: run-time changes only
        if self.participant is None and uses_sim_time(self):  # on /clock, free-running: a timer on that clock
            self.create_timer(1.0 / float(rate_hz), lambda: self.tick(self.get_clock().now().nanoseconds * 1e-9))
        elif self.participant is None:
            self.loop = DeadlineLoop(1.0 / float(rate_hz), self.tick)
            self.loop.start()
        seq = self.schedule.sequence
        if self.program is not None:
            self.get_logger().info(f"scene {self.scene.name}: a program of {len(self.program.segments)} travelling "
                                   "waves, " + "; ".join(f"{s.describe()} for {s.duration_s:g} s"
                                                         for s in self.program.segments)
                                   + f"; {rate_hz:g} Hz commands")
        else:
            self.get_logger().info(f"scene {self.scene.name}: {seq.pattern}, {seq.frequency_hz:g} Hz, "
                                   f"+/-{seq.amplitude_deg:g} deg, {len(seq.rows)} rows, {rate_hz:g} Hz commands")

    def tick(self, deadline_monotonic: float) -> None:
        """Called by the deadline loop once per period; publishes one command.

        Runs under the lock so that ~/stop, once answered, is never followed by a command.
        """
        if self.participant is None and self.publisher.get_subscription_count() < self.wait_for:
            return
        with self._lock:
            if not self._running.is_set():
                self._t0 = None
                return
            if self._t0 is None:
                self._t0 = deadline_monotonic
            t = deadline_monotonic - self._t0
            if self.holding is None and self.schedule.finished(t):
                self._running.clear()
                self.get_logger().info(f"sequence finished after {t:.2f} s")
                return
            stamp = self.get_clock().now().to_msg()
            targets = self.holding if self.holding is not None else self.schedule.targets_array(t)
            message = joint_state(stamp, self.schedule.names, targets)
            with interrupts_deferred():  # in lockstep this runs on the main thread, where Ctrl-C lands
                if self.participant is not None:
                    self.participant.publish(self.publisher, message)
                else:
                    self.publisher.publish(message)
                self._last = targets
                self.published += 1

    def apply(self, setting) -> None:
        """Closed loop: run this travelling wave from its start (``positioning.Setting``), command a hold
        site's pose or a release pose (``hold_sites.Pose``), or stop (None): repeat the last command."""
        if isinstance(setting, Pose):
            with self._lock:
                pose = setting.targets_rad()
                self.holding = np.array([pose.get(name, value) for name, value in zip(self.schedule.names, self._last)])
            return
        schedule = None if setting is None else travelling_wave(self.scene, setting.order, setting.frequency_hz,
                                                                 setting.amplitude_deg)
        with self._lock:
            if schedule is not None:
                self.schedule, self._t0, self.holding = schedule, None, None
            elif self.holding is None:
                self.holding = self._last

    def on_set_parameters(self, parameters) -> SetParametersResult:
        if self.closed_loop is not None:
            return self._closed_loop_parameters(parameters)
        if self.program is not None:
            return SetParametersResult(successful=False, reason="the node runs a program of segments: it cannot "
                                                                "change at run time")
        changes = {p.name: p.value for p in parameters if p.name in RUNTIME}
        frozen = [p.name for p in parameters if p.name not in RUNTIME]
        if frozen:
            return SetParametersResult(successful=False, reason=f"{', '.join(frozen)} cannot change at run time")
        if "order" in changes:
            changes["order"] = tuple(changes["order"])
        for key in ("frequency_hz", "amplitude_deg"):
            if key in changes:
                changes[key] = float(changes[key])
        try:
            schedule = Schedule(self.scene, validated(self.scene, self.schedule.sequence, **changes))
        except (SequenceError, TypeError, ValueError) as error:
            return SetParametersResult(successful=False, reason=str(error))
        with self._lock:
            self.schedule = schedule
            self._t0 = None  # the new schedule starts from its beginning
        self.get_logger().info(f"sequence changed: {changes}")
        return SetParametersResult(successful=True)

    def _closed_loop_parameters(self, parameters) -> SetParametersResult:
        refused = [p.name for p in parameters if p.name != "target_mm"]
        if refused:
            return SetParametersResult(successful=False, reason=f"{', '.join(refused)}: the closed loop chooses "
                                                                "the wave (only target_mm changes at run time)")
        try:
            for p in parameters:
                self.closed_loop.set_targets_mm(p.value or [])
        except ValueError as error:
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def on_start(self, _request, response):
        self._running.set()
        response.success, response.message = True, "started"
        return response

    def on_stop(self, _request, response):
        with self._lock:
            self._running.clear()
        response.success, response.message = True, f"stopped after {self.published} commands"
        return response

    def on_reverse(self, _request, response):
        pattern = self.schedule.sequence.pattern
        if pattern not in REVERSED:
            response.success, response.message = False, f"pattern {pattern} has no reverse"
            return response
        result = self.set_parameters([Parameter("pattern", value=REVERSED[pattern])])[0]
        response.success = result.successful
        response.message = REVERSED[pattern] if result.successful else result.reason
        return response

    def close(self, logger) -> None:
        if self.loop is not None:
            self.loop.stop()
        if self.closed_loop is not None:
            logger.info(f"positioning: {self.closed_loop.describe()}; {self.closed_loop.reached} times reached, "
                        f"{self.closed_loop.positioner.chosen} windows")
        if self.loop is None:
            logger.info(f"published {self.published} commands on simulated time")
            return
        lateness = self.loop.lateness_s()
        if len(lateness):
            p50, p99 = np.percentile(lateness, [50, 99]) * 1e3
            logger.info(f"published {self.published} commands; send lateness p50 {p50:.3f} ms, "
                        f"p99 {p99:.3f} ms, max {lateness.max() * 1e3:.3f} ms, overruns {self.loop.overruns}")
        else:
            logger.info(f"published {self.published} commands")


def main(argv: list[str] | None = None) -> int:
    return node_main(SequencerNode, __doc__, "python -m rads_control.node --ros-args -p scene:=FILE [-p pattern:=...]", argv)


if __name__ == "__main__":
    sys.exit(main())
