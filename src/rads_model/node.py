"""Model node: the lattice model as plant (standing in for the hardware) or as predictor.

Plant mode subscribes ``/rads/servo/command`` and publishes ``/rads/servo/state``
with the driver's contract, plus ``/rads/model/surface``.  Predictor mode
subscribes the measured ``/rads/servo/state`` and publishes the surface.

A scene with a ball section also gets the ball (``rads_model.ball_model``): each
solved surface is fed to it and the ball is advanced to the surface's time on
the surface thread, then published on ``/rads/model/ball`` (geometry_msgs/
PointStamped, ``rads_lattice``, metres, the ball's centre) at ``ball_rate_hz``
samples a second, each stamped with its own time (a burst per surface, a surface
period or more behind the clock).  With a ball no surface is dropped: a dropped
surface changes how the ball rolls, so on a machine too slow to solve them at
``surface_rate_hz`` the surfaces and the ball fall behind the clock instead (a
warning says by how much); their stamps stay the times they belong to.  With
``surface_process:=true`` (``rads launch --sim --target`` sets it) the surfaces are solved in a
worker process (``rads_model.surface_process``) while the ball rolls on the last one, so the
node uses two cores and keeps up with the clock where one core is not enough.  In plant mode that ball is the truth the
synthetic camera renders; in predictor mode it is a prediction, re-anchored on
the tracker's ``/rads/ball/position`` (and ``/rads/ball/velocity``) whenever a
fix newer than the last one is at most ``anchor_max_age_s`` old.  A scene without
a ball has no ball model, no ball publisher and no tracking subscriptions.

Parameters: ``scene`` (path, required), ``mode`` (plant | predictor),
``rate_hz`` (model step and state rate, default 100), ``surface_rate_hz``
(default 10), ``fidelity`` (auto | geometric | net_coarse | net: the surface
level, see ``rads_model.surface``; the net levels solve the lattice net,
warm-started; auto, the default: net_coarse for a scene with a ball, whose ball
never moves on the flat geometric layout, else geometric), ``ball_rate_hz``
(100), ``ball_dt_s`` (the ball's RK4 step, 0.005), ``anchor_max_age_s`` (0.5),
``surface_process`` (false).
With ``use_sim_time:=true`` the stamps, the timers and the plant's step lengths
follow ``/clock`` (``rads bag play --clock``).

Simulated time (plant mode, ``sim_clock:=true``, what ``rads bench`` and ``rads launch --sim`` run):
the node owns time (``rads_model.sim_clock``).  It steps the plant (``rads_model.plant_sim``) one
model period at a time, solving each surface and rolling the ball on it within the step, publishes
the step's outputs stamped with its time and then that time on ``/clock``, paced to
``real_time_factor`` (1; 0: as fast as possible).  With ``lockstep:=true`` it takes the next step
only once the nodes named in ``lockstep_nodes`` have acted on this one and taken everything sent to
them; one that does not answer within ``lockstep_timeout_s`` (5 s) stops the run naming it.
``sim_duration_s`` (0: no end) ends the run (exit status 0) after the step at that time;
``lockstep_slack_topics`` (none) names topics whose newest message a reader may still be working on
when the clock advances (the camera's images: the tracker works beside the plant).
"""

from __future__ import annotations

import math
import sys
from concurrent.futures.process import BrokenProcessPool

import numpy as np

from geometry_msgs.msg import PointStamped, Vector3Stamped
from rclpy.node import Node
from rclpy.time import Time
from sensor_msgs.msg import JointState, PointCloud2

from .ball import MODE_NAMES, BallError
from .ball_model import ball_predictor
from .commands import CommandRejected, CommandValidator
from .kinematics import KinematicsError
from .lattice_model import LatticeModel
from .plant import ServoPlant
from .plant_sim import BALL_DT_S, PlantSimulation
from .ros_support import (COMMAND_TOPIC, LATTICE_FRAME, RELIABLE_QOS, STATE_TOPIC, SURFACE_TOPIC, LatestWorker,
                          declare, joint_state, node_main, point_cloud, positive, stamp_ns, step_clock)
from .sim_clock import SimClock
from .scene import load_scene
from .net_solver import NetSolverError
from .surface import AUTO, FIDELITIES, SurfaceModel, surface_level
from .surface_process import SurfaceProcess

MODES = ("plant", "predictor")
BALL_TOPIC = "/rads/model/ball"
TRACKED_TOPIC = "/rads/ball/position"
TRACKED_VELOCITY_TOPIC = "/rads/ball/velocity"
#: A clock jump (s) between surfaces past which the ball starts over rather than roll through it.
MAX_BALL_GAP_S = 5.0


class ModelNode(Node):
    def __init__(self):
        super().__init__("rads_model")
        scene_path = declare(self, "scene", "", "scene YAML file", lambda v: bool(v), "a scene file is required")
        self.mode = declare(self, "mode", "plant", "plant (stands in for hardware) or predictor",
                            lambda v: v in MODES, f"must be one of {MODES}")
        rate_hz = declare(self, "rate_hz", 100.0, "model step / state publish rate [Hz]", positive, "must be > 0")
        surface_hz = declare(self, "surface_rate_hz", 10.0, "surface publish rate [Hz]", positive, "must be > 0")
        fidelity = declare(self, "fidelity", AUTO, "surface fidelity level", lambda v: v in (AUTO,) + FIDELITIES,
                           f"must be {AUTO} or one of {FIDELITIES}")
        ball_hz = declare(self, "ball_rate_hz", 100.0, "ball samples published per second [Hz]", positive,
                          "must be > 0")
        self.ball_dt_s = declare(self, "ball_dt_s", BALL_DT_S, "the ball's RK4 step [s]", positive, "must be > 0")
        self.anchor_max_age_s = declare(self, "anchor_max_age_s", 0.5, "oldest tracked fix the predictor "
                                        "re-anchors on [s]", positive, "must be > 0")
        self.scene = load_scene(scene_path)
        fidelity = surface_level(self.scene, fidelity)
        self.surface = SurfaceModel(self.scene, fidelity)
        self.unsolved = 0
        self.model = LatticeModel(self.scene)
        self.validator = CommandValidator(self.scene)
        self.plant = ServoPlant(self.scene)
        self.infeasible = 0
        self.steps = 0
        self._step_clock = step_clock(self)  # /clock under use_sim_time
        self._last_step = self._step_clock()
        self._model_stamp = None
        self.surface_pub = self.create_publisher(PointCloud2, SURFACE_TOPIC, RELIABLE_QOS)
        if self.mode == "plant":
            self.state_pub = self.create_publisher(JointState, STATE_TOPIC, RELIABLE_QOS)
            self.create_subscription(JointState, COMMAND_TOPIC, self.on_command, RELIABLE_QOS)
        else:
            self.create_subscription(JointState, STATE_TOPIC, self.on_measured_state, RELIABLE_QOS)
        self._setup_ball(1.0 / ball_hz)
        self.sim_clock = None
        self.surface_process = None
        if self.mode == "plant" and declare(self, "sim_clock", False, "own the simulated time: publish /clock"):
            self._start_sim_clock(scene_path, fidelity, rate_hz, surface_hz, 1.0 / ball_hz)
            return
        self.create_timer(1.0 / rate_hz, self.on_tick)
        # a ball needs every surface: a dropped one would change how it rolls, so it lags instead; with
        # surface_process they are solved in a worker process, so that the ball rolls on one while the
        # next is solved
        self.surface_process = None
        if self.ball is not None and declare(self, "surface_process", False, "solve the surfaces in a process "
                                             "of their own (scenes with a ball)"):
            self.surface_process = SurfaceProcess(scene_path, fidelity)
        self.surface_worker = LatestWorker(self._publish_surface, "surface", keep_all=self.ball is not None)
        self.surface_rate_hz = surface_hz
        self.create_timer(1.0 / surface_hz, self.on_surface_tick)
        ball = "no ball" if self.ball is None else f"ball on {BALL_TOPIC}" + (
            f", re-anchored on {TRACKED_TOPIC}" if self.mode == "predictor" else "")
        self.get_logger().info(f"scene {self.scene.name}: {self.mode} mode, {rate_hz:g} Hz, "
                               f"{len(self.plant.names)} joints, {fidelity} surface, {ball}")
        # the first solve starts the net cold: at the lattice's rest state, before any command moved it, so
        # the net starts from the same shape every run (started cold later, it may settle on another of the
        # compressed net's buckled shapes) and warm-starts from there
        if self.get_clock().now().nanoseconds > 0:  # on sim time before the first /clock: at its first tick
            self.on_surface_tick()

    def _start_sim_clock(self, scene_path: str, fidelity: str, rate_hz: float, surface_hz: float,
                         record_dt: float) -> None:
        """Plant mode on the node's own simulated time (the module docstring)."""
        factor = declare(self, "real_time_factor", 1.0, "simulated seconds per wall second to aim for (0: as fast "
                         "as possible)", lambda v: isinstance(v, (int, float)) and math.isfinite(v) and v >= 0,
                         "must be a number >= 0")
        lockstep = declare(self, "lockstep", False, "advance only when the loop's nodes have acted on the step")
        participants = declare(self, "lockstep_nodes", [""], "the nodes the lockstep barrier waits for")
        timeout_s = declare(self, "lockstep_timeout_s", 5.0, "longest wait for a node of the loop [s]", positive,
                            "must be > 0")
        slack = declare(self, "lockstep_slack_topics", [""], "topics whose newest message a reader may still be "
                        "working on when the clock advances (the tracker's images)")
        duration_s = declare(self, "sim_duration_s", 0.0, "simulated seconds to run (0: no end)",
                             lambda v: isinstance(v, (int, float)) and math.isfinite(v) and v >= 0, "must be >= 0")
        solving = None
        if self.ball is not None and declare(self, "surface_process", False, "solve the surfaces in a process "
                                             "of their own (scenes with a ball)"):
            self.surface_process = SurfaceProcess(scene_path, fidelity)
            solving = lambda angles, stages: self.surface_process.submit(angles, stages).result()  # noqa: E731
        self.simulation = PlantSimulation(
            self.scene, fidelity, rate_hz, surface_hz, self.ball_dt_s, record_dt, solve=solving,
            warn=lambda text: self.get_logger().warning(text, throttle_duration_sec=1.0))
        self.surface_worker = None
        self.sim_clock = SimClock(self, self.simulation.step_s, self._sim_step, [n for n in participants if n],
                                  float(factor), bool(lockstep), float(timeout_s),
                                  duration_s=float(duration_s) or None, slack={t: 1 for t in slack if t})
        for publisher in (self.state_pub, self.surface_pub) + ((self.ball_pub,) if self.ball is not None else ()):
            self.sim_clock.output(publisher)
        self.sim_clock.input(COMMAND_TOPIC)
        what = (f"lockstep with {', '.join(self.sim_clock.barrier.expected) or 'no other node'}" if lockstep
                else "free-running")
        self.get_logger().info(f"scene {self.scene.name}: plant mode on simulated time ({what}, real-time factor "
                               f"{factor:g}), {rate_hz:g} Hz steps, {fidelity} surface every "
                               f"{self.simulation.surface_every} steps, "
                               + ("no ball" if self.ball is None else f"ball on {BALL_TOPIC}"))

    def _sim_step(self, time_ns: int) -> None:
        """One step of the simulated plant to ``time_ns``: its outputs, counted for the lockstep barrier."""
        out = self.simulation.step()
        stamp = Time(nanoseconds=time_ns).to_msg()
        publish = self.sim_clock.count
        publish(self.state_pub, joint_state(stamp, self.simulation.names, out.positions, out.velocities))
        self.steps += 1
        if out.surface is not None:
            surface = out.surface
            publish(self.surface_pub, point_cloud(stamp, LATTICE_FRAME, {
                "x": surface.centres_m[..., 0], "y": surface.centres_m[..., 1], "z": surface.centres_m[..., 2],
                "angle": surface.angles_rad, "alpha": surface.dilation}))
        for ts, centre in zip(out.ball_times_s, out.ball_centres_m):
            message = PointStamped()
            message.header.stamp = Time(nanoseconds=int(round(ts * 1e9))).to_msg()
            message.header.frame_id = LATTICE_FRAME
            message.point.x, message.point.y, message.point.z = (float(v) for v in centre)
            publish(self.ball_pub, message)

    def _setup_ball(self, record_dt: float) -> None:
        """The scene's ball, if it has one: its model, publisher and (predictor mode) tracking inputs."""
        self.ball = self._new_ball()
        self.ball_record_dt = record_dt
        self.ball_origin_ns = None  # the ball's time 0 (its first surface), kept small for the integrator
        self.ball_failures = 0
        self.anchor_jumps: list[float] = []
        self._fix = self._fix_velocity = None
        self._fix_used_ns = -1
        self._ball_gone = False
        if self.ball is None:
            return
        if self.surface.fidelity == "geometric":
            self.get_logger().warning("geometric surface: the layout is flat, so the ball stays where it starts "
                                      "(fidelity:=auto or a net level solves the skin it rolls on)")
        self.ball_pub = self.create_publisher(PointStamped, BALL_TOPIC, RELIABLE_QOS)
        if self.mode == "predictor":
            self.create_subscription(PointStamped, TRACKED_TOPIC, self.on_fix, RELIABLE_QOS)
            self.create_subscription(Vector3Stamped, TRACKED_VELOCITY_TOPIC, self.on_fix_velocity, RELIABLE_QOS)

    def _new_ball(self):
        return ball_predictor(self.scene, integrator="fixed", dt=self.ball_dt_s)

    def on_fix(self, message: PointStamped) -> None:
        self._fix = (stamp_ns(message.header.stamp), message.point.x, message.point.y)

    def on_fix_velocity(self, message: Vector3Stamped) -> None:
        self._fix_velocity = (stamp_ns(message.header.stamp), message.vector.x, message.vector.y)

    def on_command(self, message: JointState) -> None:
        try:
            command = self.validator.validate(message.name, message.position)
        except CommandRejected as error:
            total = sum(self.validator.rejected.values())
            self.get_logger().warning(f"rejected command ({error.kind}, {total} so far): {error}",
                                      throttle_duration_sec=1.0)
        else:
            (self.simulation if self.sim_clock is not None else self.plant).set_targets(command)
        if self.sim_clock is not None:
            self.sim_clock.took(COMMAND_TOPIC)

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
        stamp = self._model_stamp = self.get_clock().now().to_msg()
        if self.mode == "plant":
            self.state_pub.publish(joint_state(stamp, self.plant.names, self.plant.positions, self.plant.velocities))
        self.steps += 1

    def on_surface_tick(self) -> None:
        """Snapshot the lattice for the surface worker (the solve runs off the executor thread)."""
        if self.surface_worker.backlog > self.surface_rate_hz:
            self.get_logger().warning(f"the surface solves (and the ball) are {self.surface_worker.backlog} surfaces "
                                      f"behind the clock", throttle_duration_sec=5.0)
        stages = {a.name: self.plant.position(a.name) for a in self.scene.actuators if a.kind == "linear"}
        # stamped with the model step the lattice is at (the ball rolls on it at that time)
        stamp = self._model_stamp if self._model_stamp is not None else self.get_clock().now().to_msg()
        angles = self.model.cell_angles_rad.copy()
        solving = self.surface_process.submit(angles, stages) if self.surface_process is not None else None
        self.surface_worker.submit((stamp, angles, self.model.dilation(), stages, solving))

    def _step_model(self) -> None:
        angles = {a.name: self.plant.position(a.name) for a in self.model.servos}
        try:
            self.model.command(angles)
        except KinematicsError as error:
            self.infeasible += 1
            self.get_logger().warning(f"lattice cannot follow the servos ({self.infeasible} steps): {error}",
                                      throttle_duration_sec=1.0)

    def _publish_surface(self, snapshot) -> None:
        stamp, angles, dilation, stages, solving = snapshot
        try:
            centres = self._centres(angles, stages, solving)
        except NetSolverError as error:
            self.unsolved += 1
            self.get_logger().warning(f"surface not solved ({self.unsolved} times), not published: {error}",
                                      throttle_duration_sec=1.0)
            return
        cloud = point_cloud(stamp, LATTICE_FRAME, {
            "x": centres[..., 0], "y": centres[..., 1], "z": centres[..., 2], "angle": angles, "alpha": dilation})
        try:
            self.surface_pub.publish(cloud)
            if self.ball is not None:
                self._advance_ball(stamp_ns(stamp), centres)
        except Exception:  # noqa: BLE001 - the context went away under a solve that finished during shutdown
            if not self.surface_worker.stopping:
                raise

    def _centres(self, angles, stages, solving):
        """The surface's cell centres: from the worker process if it was sent there, else solved here."""
        if solving is not None and self.surface_process is not None:
            try:
                return solving.result()
            except BrokenProcessPool:
                self.get_logger().error("the surface process died: the surfaces are solved in the node from now on")
                self.surface_process = None
        return self.surface.centres_m(angles, stages)

    def _advance_ball(self, now_ns: int, centres) -> None:
        """Feed the ball this surface, advance it to the surface's time, re-anchor it, publish its way there."""
        if self.ball_origin_ns is not None:
            t = (now_ns - self.ball_origin_ns) * 1e-9
            if t <= self.ball.state.t or t > self.ball.state.t + MAX_BALL_GAP_S:
                if t == self.ball.state.t:  # /clock paused: the same time again
                    return
                self.get_logger().warning(f"time jumped by {t - self.ball.state.t:+.1f} s: the ball starts again "
                                          f"from the scene's start")
                self.ball, self._ball_gone, self.ball_origin_ns = self._new_ball(), False, None
        if self.ball_origin_ns is None:
            self.ball_origin_ns = now_ns
        t = (now_ns - self.ball_origin_ns) * 1e-9
        placed = self.ball.state is None
        try:
            self.ball.add_surface(t, centres)
            self.ball.advance(t, self.ball_record_dt)
            if self.mode == "predictor":
                self._anchor(now_ns, t)
        except BallError as error:
            self.ball_failures += 1
            self.get_logger().warning(f"ball not advanced ({self.ball_failures} times): {error}",
                                      throttle_duration_sec=1.0)
            return
        if not self.ball.on_frame:
            if not self._ball_gone:
                self._ball_gone = True
                self.get_logger().info(f"the ball is {MODE_NAMES[self.ball.mode]} at t = {t:.2f} s: no more "
                                       f"{BALL_TOPIC}")
            return
        times, centres_m = ([t], [self.ball.position]) if placed else self.ball.samples
        for ts, centre in zip(times, centres_m):
            message = PointStamped()
            message.header.stamp = Time(nanoseconds=self.ball_origin_ns + int(round(ts * 1e9))).to_msg()
            message.header.frame_id = LATTICE_FRAME
            message.point.x, message.point.y, message.point.z = (float(v) for v in centre)
            self.ball_pub.publish(message)

    def _anchor(self, now_ns: int, t: float) -> None:
        """Predictor: put the ball where the newest tracked fix saw it (moved on by its velocity to t)."""
        fix, velocity = self._fix, self._fix_velocity
        if fix is None or fix[0] <= self._fix_used_ns or (now_ns - fix[0]) * 1e-9 > self.anchor_max_age_s:
            return
        self._fix_used_ns = fix[0]
        v = (0.0, 0.0)
        if velocity is not None and abs(velocity[0] - fix[0]) * 1e-9 <= self.anchor_max_age_s:
            v = velocity[1:]
        ahead = (now_ns - fix[0]) * 1e-9
        self.anchor_jumps.append(self.ball.anchor(t, (fix[1] + v[0] * ahead, fix[2] + v[1] * ahead), v))
        self._ball_gone = False

    def close(self, logger) -> None:
        if self.sim_clock is not None:
            self._close_simulation(logger)
            return
        self.surface_worker.stop()
        if self.surface_process is not None:
            self.surface_process.close()
        logger.info(f"steps {self.steps}, commands accepted {self.validator.accepted}, "
                    f"rejected {dict(self.validator.rejected) or 0}, infeasible steps {self.infeasible}, "
                    f"unsolved surfaces {self.unsolved}, surfaces dropped {self.surface_worker.dropped}, "
                    f"most surfaces waiting {self.surface_worker.max_backlog}")
        if self.ball is not None:
            jumps = ""
            if self.anchor_jumps:
                jumps = f", re-anchored {len(self.anchor_jumps)} times (median jump " \
                        f"{np.median(self.anchor_jumps) * 1e3:.2f} mm, max {max(self.anchor_jumps) * 1e3:.2f} mm)"
            _log_ball(logger, self.ball, self.ball_failures, jumps)

    def _close_simulation(self, logger) -> None:
        if self.surface_process is not None:
            self.surface_process.close()
        sim, sim_s_wall = self.simulation, self.sim_clock.achieved()
        logger.info(f"simulated {sim_s_wall[0]:.3f} s in {sim_s_wall[1]:.2f} s wall, {self.sim_clock.steps} steps "
                    f"(held back by the barrier {self.sim_clock.waits} times); commands accepted "
                    f"{self.validator.accepted}, rejected {dict(self.validator.rejected) or 0}, infeasible steps "
                    f"{sim.infeasible}, unsolved surfaces {sim.unsolved}")
        if sim.ball is not None:
            _log_ball(logger, sim.ball, sim.ball_failures)


def _log_ball(logger, ball, failures: int, extra: str = "") -> None:
    """The closing line of a node's ball: where it is, how it was integrated."""
    at = ball.position
    where = "none" if at is None else f"({at[0] * 1e3:.1f}, {at[1] * 1e3:.1f}) mm, {MODE_NAMES[ball.mode]}"
    logger.info(f"ball at {where}, {ball.steps} integration steps, failures {failures}{extra}")


def main(argv: list[str] | None = None) -> int:
    return node_main(ModelNode, __doc__, "python -m rads_model.node --ros-args -p scene:=FILE [-p mode:=plant]", argv)


if __name__ == "__main__":
    sys.exit(main())
