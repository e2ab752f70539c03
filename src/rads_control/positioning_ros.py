"""The sequencer's closed-loop mode in ROS: fixes and targets in, settings to the node, status out.

``PositioningLink`` wires a ``Positioner`` into the sequencer node: it subscribes the tracker's
``/rads/ball/position`` (geometry_msgs/PointStamped, lattice frame, metres; each fix timed by its
stamp) and ``/rads/ball/target`` (PointStamped, metres: a new target at once), takes successive
targets from the ``target_mm`` parameter ([x1, y1, x2, y2, ...] in mm, each held ``hold_s``
within tolerance before the next), decides at ``control_rate_hz``, hands every change of setting
to the node (``apply(setting or None)``), logs each change of status and publishes it on
``/diagnostics`` (``rads_sequencer: positioning``; OK reached / moving / idle, WARN stalled,
ERROR ball lost) once a second and on every change.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Callable, Optional

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter

from rads_model.hold_sites import hold_sites
from rads_model.ros_support import LATTICE_FRAME, declare, positive, stamp_ns

from .positioning import IDLE, LOST, REACHED, STALLED, Positioner, PositionerConfig, Setting, default_candidates
from .regime_map import load_regime_map, map_beside

POSITION_TOPIC = "/rads/ball/position"
TARGET_TOPIC = "/rads/ball/target"
DIAGNOSTICS_TOPIC = "/diagnostics"
OK, WARN, ERROR = 0, 1, 2
LEVELS = {LOST: ERROR, STALLED: WARN}


def targets_from_mm(values) -> list[np.ndarray]:
    """[x1, y1, x2, y2, ...] mm -> points in metres (ValueError when not pairs of finite numbers)."""
    values = [float(v) for v in values]
    if len(values) % 2 or not all(math.isfinite(v) for v in values):
        raise ValueError(f"target_mm must be pairs of finite x, y in mm, got {values}")
    return [np.array(values[k:k + 2]) * 1e-3 for k in range(0, len(values), 2)]


class PositioningLink:
    def __init__(self, node: Node, scene, scene_path: str, apply: Callable[[Optional[Setting]], None]):
        self.node, self.apply = node, apply
        sequence = scene.sequence
        map_path = declare(node, "regime_map", "", "regime map CSV (rads sweep); default: the scene's "
                           "<stem>.regimes.csv beside it if there is one, else every order at the scene's wave")
        stored = map_beside(Path(scene_path))
        if map_path or stored.exists():
            path = Path(map_path or stored)
            candidates = load_regime_map(path, scene)
            where = f"regime map {path} ({len(candidates)} settings)"
        else:
            candidates = default_candidates(len(sequence.rows), sequence.frequency_hz, sequence.amplitude_deg)
            where = f"no regime map: every order at {sequence.frequency_hz:g} Hz, {sequence.amplitude_deg:g} deg"
        tolerance_mm = declare(node, "tolerance_mm", 8.0, "reached within this distance [mm]", positive, "must be > 0")
        self.hold_s = declare(node, "hold_s", 2.0, "time held at a target before the next [s]",
                              lambda v: v >= 0, "must be >= 0")
        rate = declare(node, "control_rate_hz", 10.0, "decision rate [Hz]", positive, "must be > 0")
        sites = hold_sites(scene) if declare(node, "hold_sites", True, "hold the ball in a servo's well at "
                                             "targets that are hold sites (rads_model.hold_sites)") else []
        if sites:
            where += "; hold sites " + ", ".join(
                f"{s.name} ({s.rest_xy_m[0] * 1e3:.1f}, {s.rest_xy_m[1] * 1e3:.1f}) mm"
                + (f" from {'/'.join(s.reaches)}" if s.reaches else "") for s in sites)
        self.positioner = Positioner(candidates, PositionerConfig(
            tolerance_m=tolerance_mm * 1e-3, release_m=max(1.5 * tolerance_mm, tolerance_mm + 2.0) * 1e-3), sites)
        targets = node.declare_parameter("target_mm", Parameter.Type.DOUBLE_ARRAY, ParameterDescriptor(
            description="successive targets [x1, y1, x2, y2, ...] in mm (lattice frame)")).value
        if targets is None:  # typed and empty, so that it can be set at run time like any other
            node.set_parameters([Parameter("target_mm", Parameter.Type.DOUBLE_ARRAY, [])])
        self.queue = targets_from_mm(targets or [])
        self.status, self._held_since, self.reached = IDLE, math.nan, 0
        node.create_subscription(PointStamped, POSITION_TOPIC, self.on_fix, 10)
        node.create_subscription(PointStamped, TARGET_TOPIC, self.on_target, 10)
        self.diagnostics = node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, 10)
        node.create_timer(1.0 / rate, self.on_control)
        node.create_timer(1.0, self.publish_status)
        node.get_logger().info(f"closed loop: {where}; tolerance {tolerance_mm:g} mm; targets on {TARGET_TOPIC}"
                               + (f" and {len(self.queue)} from target_mm" if self.queue else ""))
        if self.queue:
            self._next_target()

    def now_s(self) -> float:
        return self.node.get_clock().now().nanoseconds * 1e-9

    def on_fix(self, message: PointStamped) -> None:
        self.positioner.fix(stamp_ns(message.header.stamp) * 1e-9, (message.point.x, message.point.y))

    def on_target(self, message: PointStamped) -> None:
        if message.header.frame_id not in ("", LATTICE_FRAME):
            self.node.get_logger().warning(f"target in frame {message.header.frame_id!r} ignored: "
                                           f"targets are in {LATTICE_FRAME}")
            return
        self.queue = []
        self._set_target(np.array([message.point.x, message.point.y]))

    def set_targets_mm(self, values) -> None:
        """New successive targets (the ``target_mm`` parameter at run time; ValueError when malformed)."""
        self.queue = targets_from_mm(values)
        if self.queue:
            self._next_target()

    def _next_target(self) -> None:
        self._set_target(self.queue.pop(0))

    def _set_target(self, xy: np.ndarray) -> None:
        self.positioner.set_target(self.now_s(), xy)
        self._held_since = math.nan
        site = self.positioner.site
        self.node.get_logger().info(f"positioning: target ({xy[0] * 1e3:.1f}, {xy[1] * 1e3:.1f}) mm"
                                    + (f", hold site '{site.name}'" if site else ""))

    def on_control(self) -> None:
        t = self.now_s()
        decision = self.positioner.update(t)
        if decision.changed:
            self.apply(decision.setting)
        if decision.status == REACHED:
            if math.isnan(self._held_since):
                self._held_since = t
            elif self.queue and t - self._held_since >= self.hold_s:
                self._next_target()
        else:
            self._held_since = math.nan
        if decision.status != self.status:
            self.status = decision.status
            self.reached += decision.status == REACHED
            self.node.get_logger().info(f"positioning: {self.describe()}")
            self.publish_status()

    def describe(self) -> str:
        p, target, d = self.positioner.position, self.positioner.target, self.positioner.distance
        where = "no fix" if p is None else f"ball ({p[0] * 1e3:.1f}, {p[1] * 1e3:.1f}) mm"
        aim = "" if target is None else f", target ({target[0] * 1e3:.1f}, {target[1] * 1e3:.1f}) mm"
        off = "" if math.isnan(d) else f", {d * 1e3:.1f} mm off"
        setting = self.positioner.setting
        return f"{self.status}: {where}{aim}{off}, {setting or 'stopped'}"

    def publish_status(self) -> None:
        p, target = self.positioner.position, self.positioner.target
        values = {"status": self.status, "distance_mm": f"{self.positioner.distance * 1e3:.1f}",
                  "position_mm": "-" if p is None else f"{p[0] * 1e3:.1f},{p[1] * 1e3:.1f}",
                  "target_mm": "-" if target is None else f"{target[0] * 1e3:.1f},{target[1] * 1e3:.1f}",
                  "setting": str(self.positioner.setting or "stopped"), "windows": self.positioner.chosen,
                  "targets_left": len(self.queue)}
        status = DiagnosticStatus(level=bytes([LEVELS.get(self.status, OK)]), name="rads_sequencer: positioning",
                                  message=self.describe(), hardware_id="rads_sequencer",
                                  values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.node.get_clock().now().to_msg()
        self.diagnostics.publish(array)
