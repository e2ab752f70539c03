"""The driver's DYNAMIXEL backend: scene servos <-> X-series ids over one bus (ROS-free)."""

from __future__ import annotations

import struct

from rads_model.scene import Scene

from . import xseries as x
from .dynamixel_bus import BusError, DynamixelBus


class DynamixelBackend:
    def __init__(self, scene: Scene, bus: DynamixelBus):
        linear = [a.name for a in scene.actuators if a.kind == "linear"]
        if linear:
            raise ValueError(f"{scene.name}: servo_bus: DYNAMIXEL backend drives expanding servos only, "
                             f"not the linear stages {', '.join(linear)}")
        self.bus = bus
        self.names = tuple(a.name for a in scene.actuators)
        self.ids = {a.name: a.id for a in scene.actuators}
        bad = [n for n, i in self.ids.items() if not 0 <= i <= 252]
        if bad:
            raise ValueError(f"{scene.name}: actuators: DYNAMIXEL ids must lie in 0..252 ({', '.join(bad)})")
        self._by_id = {i: n for n, i in self.ids.items()}

    def connect(self) -> None:
        self.bus.open()
        for name, servo_id in self.ids.items():
            try:
                self.bus.ping(servo_id)
            except BusError as error:
                raise type(error)(f"servo {name} (id {servo_id}) does not answer: {error}") from None

    def close(self) -> None:
        self.bus.close()

    def set_torque(self, enabled: bool) -> None:
        value = bytes([1 if enabled else 0])
        self.bus.sync_write(x.TORQUE_ENABLE, 1, {i: value for i in self.ids.values()})

    def write_targets(self, targets: dict[str, float]) -> None:
        data = {self.ids[n]: struct.pack("<i", x.ticks_from_rad(v)) for n, v in targets.items()}
        self.bus.sync_write(x.GOAL_POSITION, 4, data)

    def read_state(self):
        replies = self.bus.sync_read(x.FEEDBACK_ADDRESS, x.FEEDBACK_LENGTH, list(self.ids.values()))
        positions, velocities, efforts = {}, {}, {}
        for servo_id, data in replies.items():
            name = self._by_id[servo_id]
            positions[name], velocities[name], efforts[name] = x.decode_feedback(data)
        return positions, velocities, efforts

    def counters(self) -> dict[str, int]:
        s = self.bus.stats
        return {"transactions": s.transactions, "timeouts": s.timeouts, "retries": s.retries,
                "crc_errors": s.crc_errors, "garbage_bytes": s.garbage_bytes, "status_errors": s.status_errors,
                "disconnects": s.disconnects}
