"""Servo driver node: ``/rads/servo/command`` in, measured ``/rads/servo/state`` and ``/diagnostics`` out.

Parameters: ``scene`` (required), ``port``, ``protocol`` (dynamixel | firmware)
and ``baud`` (default: the scene's servo_bus), ``timeout_s``, ``retries``,
``rate_hz`` (bus loop, 100), ``watchdog_s`` (0.5), ``watchdog_action``
(hold | relax), ``diagnostics_rate_hz`` (1), ``accept_mismatch`` (false: a
servo whose model, mode, direction or limits do not match the scene stops the
node with an error naming it; true: logged and accepted).
Services: ``~/enable_torque`` (std_srvs/SetBool), ``~/estop`` (std_srvs/Trigger),
``~/reboot`` (std_srvs/Trigger, buses with a reboot instruction: clears
hardware errors).

Targets have a lifetime: after a reconnect, a watchdog expiry, an e-stop or a
torque change nothing moves until a command for every joint of the bus
arrives; an empty command is ignored.
"""

from __future__ import annotations

import sys

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger

from rads_control.timing import DeadlineLoop
from rads_model.commands import CommandRejected
from rads_model.ros_support import (COMMAND_TOPIC, RELIABLE_QOS, STATE_TOPIC, NodeFailure, declare, joint_state,
                                   node_main, positive)
from rads_model.scene import ServoBus, load_scene

from .backends import make_backend
from .driver import ERROR, LEVEL_NAMES, OK, DriverConfig, ServoDriver
from .dynamixel_bus import BusError

PROTOCOLS = ("dynamixel", "firmware")


class DriverNode(Node):
    def __init__(self):
        super().__init__("rads_driver")
        scene_path = declare(self, "scene", "", "scene YAML file", bool, "a scene file is required")
        self.scene = load_scene(scene_path)
        bus = self.scene.servo_bus or ServoBus(protocol="dynamixel")
        port = declare(self, "port", bus.port, "serial port")
        protocol = declare(self, "protocol", bus.protocol, "servo protocol", lambda v: v in PROTOCOLS,
                           f"must be one of {PROTOCOLS}")
        baud = declare(self, "baud", bus.baud, "baud rate", lambda v: isinstance(v, int) and v > 0, "must be > 0")
        timeout_s = declare(self, "timeout_s", bus.timeout_s, "reply timeout [s]", positive, "must be > 0")
        retries = declare(self, "retries", bus.retries, "retries per transaction",
                          lambda v: isinstance(v, int) and v >= 0, "must be >= 0")
        config = DriverConfig(
            rate_hz=declare(self, "rate_hz", 100.0, "bus loop rate [Hz]", positive, "must be > 0"),
            watchdog_s=declare(self, "watchdog_s", 0.5, "command watchdog timeout [s]", positive, "must be > 0"),
            watchdog_action=declare(self, "watchdog_action", "hold", "hold or relax on watchdog timeout",
                                    lambda v: v in ("hold", "relax"), "must be hold or relax"))
        diagnostics_hz = declare(self, "diagnostics_rate_hz", 1.0, "diagnostics rate [Hz]", positive, "must be > 0")
        accept_mismatch = declare(self, "accept_mismatch", False, "run with servos that do not match the scene",
                                  lambda v: isinstance(v, bool), "must be true or false")
        backend = make_backend(self.scene, protocol, port, baud, timeout_s, retries, accept_mismatch)
        self.driver = ServoDriver(self.scene, backend, config, log_warning=self._log_step_error)
        self.state_pub = self.create_publisher(JointState, STATE_TOPIC, RELIABLE_QOS)
        self.diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(JointState, COMMAND_TOPIC, self.on_command, RELIABLE_QOS)
        self.create_service(SetBool, "~/enable_torque", self.on_enable_torque)
        self.create_service(Trigger, "~/estop", self.on_estop)
        if hasattr(backend, "reboot"):
            self.create_service(Trigger, "~/reboot", self.on_reboot)
        self.create_timer(1.0 / diagnostics_hz, self.publish_diagnostics)
        self._status_name = f"rads_driver: {protocol} on {port}"
        self._last_level = None
        self._was_connected = False
        self.loop = DeadlineLoop(1.0 / config.rate_hz, self.tick)
        self.loop.start()
        self.get_logger().info(f"{protocol} bus on {port} at {baud} baud, {len(backend.names)} servos, "
                               f"{config.rate_hz:g} Hz loop, watchdog {config.watchdog_s:g} s {config.watchdog_action}")

    def on_command(self, message: JointState) -> None:
        try:
            self.driver.command(message.name, message.position)
        except CommandRejected as error:
            total = sum(self.driver.validator.rejected.values())
            text = f"rejected command ({error.kind}, {total} so far): {error}"
            if error.kind == "incomplete":  # its own call site: not hidden by the throttle of bad values
                self.get_logger().warning(text, throttle_duration_sec=1.0)
            else:
                self.get_logger().warning(text, throttle_duration_sec=1.0)

    def _log_step_error(self, text: str) -> None:
        self.get_logger().error(text, throttle_duration_sec=1.0)

    def tick(self, _deadline: float) -> None:
        state = self.driver.step()  # never raises
        connected = self.driver.backend_connected
        if connected and not self._was_connected:
            for note in getattr(self.driver.backend, "bringup_notes", ()):
                self.get_logger().info(f"bring-up: {note}")
        self._was_connected = connected
        if state is not None:
            try:
                self.state_pub.publish(joint_state(self.get_clock().now().to_msg(), state.names, state.positions,
                                                   state.velocities, state.efforts))
            except Exception as error:  # noqa: BLE001 - e.g. the context shutting down; the loop goes on
                self._log_step_error(f"state not published: {type(error).__name__}: {error}")

    def publish_diagnostics(self) -> None:
        if self.driver.fatal_error:
            raise NodeFailure(f"refusing to run: {self.driver.fatal_error}")
        level, message, values = self.driver.diagnostics()
        if self.loop.error is not None:
            level, message = ERROR, f"bus loop stopped: {type(self.loop.error).__name__}: {self.loop.error}"
        if level != self._last_level:
            text = f"bus status {LEVEL_NAMES[level]}: {message}"
            if level == OK:  # one call site per severity: rclpy refuses to change it between calls
                self.get_logger().info(text)
            else:
                self.get_logger().warning(text)
            self._last_level = level
        status = DiagnosticStatus(level=bytes([level]), name=self._status_name, message=message,
                                  hardware_id=self._status_name.split(" on ")[-1],
                                  values=[KeyValue(key=k, value=v) for k, v in values.items()])
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics_pub.publish(array)

    def on_enable_torque(self, request, response):
        self.driver.set_torque(request.data)
        response.success, response.message = True, f"torque {'on' if request.data else 'off'}"
        return response

    def on_estop(self, _request, response):
        self.driver.estop()
        response.success = True
        response.message = ("e-stop: torque off until enable_torque true" if self.driver.torque_control else
                            "e-stop: no torque control: sending stopped, servos hold their last position, "
                            "until enable_torque true")
        return response

    def on_reboot(self, _request, response):
        try:
            self.driver.reboot()
        except BusError as error:
            response.success, response.message = False, f"reboot failed: {error}"
        else:
            response.success, response.message = True, "rebooted: torque off, waiting for a command"
        return response

    def close(self, logger) -> None:
        self.loop.stop()
        self.driver.backend.close()
        logger.info(f"targets sent {self.driver.sent_targets}, commands rejected "
                    f"{dict(self.driver.validator.rejected) or 0}, bus {self.driver.backend.counters()}")


def main(argv: list[str] | None = None) -> int:
    return node_main(DriverNode, __doc__, "python -m rads_driver.node --ros-args -p scene:=FILE [-p port:=DEV]", argv)


if __name__ == "__main__":
    sys.exit(main())
