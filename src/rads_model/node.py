"""Model node: the lattice model as plant (standing in for the hardware) or as predictor.

Plant mode subscribes ``/rads/servo/command`` and publishes ``/rads/servo/state``
with the driver's contract, plus ``/rads/model/surface``.  Predictor mode
subscribes the measured ``/rads/servo/state`` and publishes the surface only.

Parameters: ``scene`` (path, required), ``mode`` (plant | predictor),
``rate_hz`` (model step and state rate, default 100), ``surface_rate_hz``
(default 10), ``fidelity`` (geometric | net_coarse | net: the surface level, see
``rads_model.surface``; the net levels solve the lattice net, warm-started).
With ``use_sim_time:=true`` the stamps, the timers and the plant's step lengths
follow ``/clock`` (``rads bag play --clock``).
"""

from __future__ import annotations

import math
import sys

from rclpy.node import Node
from sensor_msgs.msg import JointState, PointCloud2

from .commands import CommandRejected, CommandValidator
from .kinematics import KinematicsError
from .lattice_model import LatticeModel
from .plant import ServoPlant
from .ros_support import (COMMAND_TOPIC, LATTICE_FRAME, RELIABLE_QOS, STATE_TOPIC, SURFACE_TOPIC, LatestWorker,
                          declare, joint_state, node_main, point_cloud, positive, step_clock)
from .scene import load_scene
from .net_solver import NetSolverError
from .surface import FIDELITIES, SurfaceModel

MODES = ("plant", "predictor")


class ModelNode(Node):
    def __init__(self):
        super().__init__("rads_model")
        scene_path = declare(self, "scene", "", "scene YAML file", lambda v: bool(v), "a scene file is required")
        self.mode = declare(self, "mode", "plant", "plant (stands in for hardware) or predictor",
                            lambda v: v in MODES, f"must be one of {MODES}")
        rate_hz = declare(self, "rate_hz", 100.0, "model step / state publish rate [Hz]", positive, "must be > 0")
        surface_hz = declare(self, "surface_rate_hz", 10.0, "surface publish rate [Hz]", positive, "must be > 0")
        fidelity = declare(self, "fidelity", "geometric", "surface fidelity level", lambda v: v in FIDELITIES,
                           f"must be one of {FIDELITIES}")
        self.scene = load_scene(scene_path)
        self.surface = SurfaceModel(self.scene, fidelity)
        self.unsolved = 0
        self.model = LatticeModel(self.scene)
        self.validator = CommandValidator(self.scene)
        self.plant = ServoPlant(self.scene)
        self.infeasible = 0
        self.steps = 0
        self._step_clock = step_clock(self)  # /clock under use_sim_time
        self._last_step = self._step_clock()
        self.surface_pub = self.create_publisher(PointCloud2, SURFACE_TOPIC, RELIABLE_QOS)
        if self.mode == "plant":
            self.state_pub = self.create_publisher(JointState, STATE_TOPIC, RELIABLE_QOS)
            self.create_subscription(JointState, COMMAND_TOPIC, self.on_command, RELIABLE_QOS)
        else:
            self.create_subscription(JointState, STATE_TOPIC, self.on_measured_state, RELIABLE_QOS)
        self.create_timer(1.0 / rate_hz, self.on_tick)
        self.surface_worker = LatestWorker(self._publish_surface, "surface")
        self.create_timer(1.0 / surface_hz, self.on_surface_tick)
        self.get_logger().info(f"scene {self.scene.name}: {self.mode} mode, {rate_hz:g} Hz, "
                               f"{len(self.plant.names)} joints")

    def on_command(self, message: JointState) -> None:
        try:
            command = self.validator.validate(message.name, message.position)
        except CommandRejected as error:
            total = sum(self.validator.rejected.values())
            self.get_logger().warning(f"rejected command ({error.kind}, {total} so far): {error}",
                                      throttle_duration_sec=1.0)
            return
        self.plant.set_targets(command)

    def on_measured_state(self, message: JointState) -> None:
        """Adopt the measured positions; NaN is a position the driver does not know (kept as modelled)."""
        names, positions = list(message.name), list(message.position)
        if len(names) == len(positions):
            names, positions = [n for n, v in zip(names, positions) if not math.isnan(v)], \
                [v for v in positions if not math.isnan(v)]
        try:
            measured = self.validator.validate(names, positions)
        except CommandRejected as error:
            self.get_logger().warning(f"ignored measured state: {error}", throttle_duration_sec=1.0)
            return
        self.plant.set_measured(measured)

    def on_tick(self) -> None:
        now = self._step_clock()
        # a long stall must not teleport the servos; a looped /clock jumps back
        dt = min(max(now - self._last_step, 0.0), 0.5)
        self._last_step = now
        if self.mode == "plant":
            self.plant.advance(dt)
        self._step_model()
        stamp = self.get_clock().now().to_msg()
        if self.mode == "plant":
            self.state_pub.publish(joint_state(stamp, self.plant.names, self.plant.positions, self.plant.velocities))
        self.steps += 1

    def on_surface_tick(self) -> None:
        """Snapshot the lattice for the surface worker (the solve runs off the executor thread)."""
        stages = {a.name: self.plant.position(a.name) for a in self.scene.actuators if a.kind == "linear"}
        self.surface_worker.submit((self.get_clock().now().to_msg(), self.model.cell_angles_rad.copy(),
                                    self.model.dilation(), stages))

    def _step_model(self) -> None:
        angles = {a.name: self.plant.position(a.name) for a in self.model.servos}
        try:
            self.model.command(angles)
        except KinematicsError as error:
            self.infeasible += 1
            self.get_logger().warning(f"lattice cannot follow the servos ({self.infeasible} steps): {error}",
                                      throttle_duration_sec=1.0)

    def _publish_surface(self, snapshot) -> None:
        stamp, angles, dilation, stages = snapshot
        try:
            centres = self.surface.centres_m(angles, stages)
        except NetSolverError as error:
            self.unsolved += 1
            self.get_logger().warning(f"surface not solved ({self.unsolved} times), not published: {error}",
                                      throttle_duration_sec=1.0)
            return
        cloud = point_cloud(stamp, LATTICE_FRAME, {
            "x": centres[..., 0], "y": centres[..., 1], "z": centres[..., 2], "angle": angles, "alpha": dilation})
        try:
            self.surface_pub.publish(cloud)
        except Exception:  # noqa: BLE001 - the context went away under a solve that finished during shutdown
            if not self.surface_worker.stopping:
                raise

    def close(self, logger) -> None:
        self.surface_worker.stop()
        logger.info(f"steps {self.steps}, commands accepted {self.validator.accepted}, "
                    f"rejected {dict(self.validator.rejected) or 0}, infeasible steps {self.infeasible}, "
                    f"unsolved surfaces {self.unsolved}, surfaces dropped {self.surface_worker.dropped}")


def main(argv: list[str] | None = None) -> int:
    return node_main(ModelNode, __doc__, "python -m rads_model.node --ros-args -p scene:=FILE [-p mode:=plant]", argv)


if __name__ == "__main__":
    sys.exit(main())
