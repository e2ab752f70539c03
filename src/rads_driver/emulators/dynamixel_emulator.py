"""DYNAMIXEL X-series servos emulated behind a pseudo-terminal (Protocol 2.0).

Each servo holds a control table; present position moves toward goal
position at the profile velocity (or the no-load speed) while torque is on.
Replies come after the servo's return delay time, paced at the line rate, in
id order for Sync Read.  Faults for tests: drop the next replies, corrupt the
next replies' CRC, inject garbage bytes, vanish (close the pty) and reappear.
"""

from __future__ import annotations

import collections
import struct
import threading
import time
from dataclasses import dataclass, field

from .. import dynamixel as dxl
from .. import xseries as x
from .pty_device import PtyDevice, pace

NO_LOAD_SPEED_RAD_S = 4.8  # XM430 at 12 V: about 46 rpm
TABLE_SIZE = 147


@dataclass
class EmulatedServo:
    servo_id: int
    return_delay_us: int = 20
    table: bytearray = field(default_factory=lambda: bytearray(TABLE_SIZE))
    position_ticks: float = float(x.ZERO_TICKS)
    velocity_ticks_s: float = 0.0
    updated: float = field(default_factory=time.monotonic)

    def __post_init__(self):
        struct.pack_into("<H", self.table, x.MODEL_NUMBER, x.XM430_MODEL)
        self.table[x.FIRMWARE_VERSION] = 45
        self.table[7] = self.servo_id
        self.table[x.RETURN_DELAY_TIME] = min(254, self.return_delay_us // 2)
        struct.pack_into("<i", self.table, x.GOAL_POSITION, x.ZERO_TICKS)
        self._sync_present()

    def advance(self, now: float) -> None:
        dt = now - self.updated
        self.updated = now
        goal = struct.unpack_from("<i", self.table, x.GOAL_POSITION)[0]
        if not self.table[x.TORQUE_ENABLE]:
            self.velocity_ticks_s = 0.0
        else:
            profile = struct.unpack_from("<I", self.table, x.PROFILE_VELOCITY)[0]
            speed_rad_s = x.rad_s_from_units(profile) if profile else NO_LOAD_SPEED_RAD_S
            speed = speed_rad_s * x.TICKS_PER_TURN / (2 * 3.141592653589793)
            error = goal - self.position_ticks
            step = max(-speed * dt, min(speed * dt, error))
            self.position_ticks += step
            self.velocity_ticks_s = step / dt if dt > 0 else 0.0
        self._sync_present()

    def _sync_present(self) -> None:
        velocity_units = int(round(self.velocity_ticks_s * 60 / x.TICKS_PER_TURN / x.RPM_PER_UNIT))
        struct.pack_into("<i", self.table, x.PRESENT_POSITION, int(round(self.position_ticks)))
        struct.pack_into("<i", self.table, x.PRESENT_VELOCITY, velocity_units)
        struct.pack_into("<h", self.table, x.PRESENT_LOAD, max(-1000, min(1000, velocity_units * 2)))
        goal = struct.unpack_from("<i", self.table, x.GOAL_POSITION)[0]
        self.table[x.MOVING] = int(abs(goal - self.position_ticks) > 1)

    def read(self, address: int, length: int) -> bytes | None:
        if address < 0 or length <= 0 or address + length > TABLE_SIZE:
            return None
        return bytes(self.table[address:address + length])

    def write(self, address: int, data: bytes) -> int:
        """Write into the table; returns the status error code (0 ok)."""
        if address < 0 or address + len(data) > TABLE_SIZE or address < x.RETURN_DELAY_TIME:
            return 7 if address < x.RETURN_DELAY_TIME else 4  # access error (read-only) / range
        if address == x.GOAL_POSITION and len(data) >= 4:
            goal = struct.unpack_from("<i", data)[0]
            if not 0 <= goal < x.TICKS_PER_TURN:
                return 6  # data limit error
        self.table[address:address + len(data)] = data
        return 0


class DynamixelEmulator:
    """Servos with ids ``ids`` on one emulated bus; runs in a background thread."""

    def __init__(self, ids=range(1, 4), baud: int = 1_000_000, link_path=None, return_delay_us: int = 20):
        self.servos = {i: EmulatedServo(i, return_delay_us) for i in ids}
        self.device = PtyDevice(link_path, baud)
        self.reader = dxl.PacketReader()
        self.drop_replies = 0
        self.corrupt_replies = 0
        self.pending_garbage = b""
        self.instructions: dict[int, int] = {}
        self.goal_log: collections.deque = collections.deque(maxlen=10_000)  # (monotonic s, id, ticks)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="dynamixel-emulator", daemon=True)

    @property
    def path(self) -> str:
        return self.device.path

    def start(self) -> "DynamixelEmulator":
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.device.close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *_exc):
        self.stop()

    # ---- faults -------------------------------------------------------------------------
    def drop_next_replies(self, count: int) -> None:
        with self._lock:
            self.drop_replies += count

    def corrupt_next_replies(self, count: int) -> None:
        with self._lock:
            self.corrupt_replies += count

    def inject_garbage(self, data: bytes) -> None:
        with self._lock:
            self.pending_garbage += data

    def vanish(self) -> None:
        with self._lock:
            self.device.vanish()
            self.reader = dxl.PacketReader()

    def reappear(self) -> None:
        with self._lock:
            self.device.reappear()

    # ---- serving ------------------------------------------------------------------------
    def goal_rad(self, servo_id: int) -> float:
        return x.rad_from_ticks(struct.unpack_from("<i", self.servos[servo_id].table, x.GOAL_POSITION)[0])

    def present_rad(self, servo_id: int) -> float:
        servo = self.servos[servo_id]
        servo.advance(time.monotonic())
        return x.rad_from_ticks(int(round(servo.position_ticks)))

    def _serve(self) -> None:
        while not self._stop.is_set():
            data = self.device.read(0.01)
            if not data:
                continue
            pace(len(data) * self.device.byte_time_s())  # the request's own wire time
            with self._lock:
                self.reader.feed(data)
                packets = list(self.reader.packets())
            for packet in packets:
                self.instructions[packet.instruction] = self.instructions.get(packet.instruction, 0) + 1
                self._handle(packet)

    def _reply(self, servo: EmulatedServo, parameters: bytes = b"", error: int = 0) -> None:
        pace(servo.table[x.RETURN_DELAY_TIME] * 2e-6)
        encoded = dxl.Packet(servo.servo_id, dxl.STATUS, parameters, error).encode()
        with self._lock:
            if self.drop_replies:
                self.drop_replies -= 1
                return
            if self.corrupt_replies:
                self.corrupt_replies -= 1
                encoded = encoded[:-1] + bytes([encoded[-1] ^ 0xFF])
            encoded, self.pending_garbage = self.pending_garbage + encoded, b""
            device = self.device
        try:
            device.write_paced(encoded)
        except OSError:
            pass  # vanished meanwhile

    def _handle(self, packet: dxl.Packet) -> None:
        now = time.monotonic()
        for servo in self.servos.values():
            servo.advance(now)
        params = packet.parameters
        if packet.instruction == dxl.SYNC_WRITE:
            address, length = struct.unpack_from("<HH", params)
            body = params[4:]
            for offset in range(0, len(body) - length + 1, length + 1):
                servo = self.servos.get(body[offset])
                if servo is not None:
                    servo.write(address, body[offset + 1:offset + 1 + length])
                    if address == x.GOAL_POSITION:
                        self.goal_log.append((now, servo.servo_id, struct.unpack_from("<i", servo.table, address)[0]))
            return
        if packet.instruction == dxl.SYNC_READ:
            address, length = struct.unpack_from("<HH", params)
            for servo_id in params[4:]:
                servo = self.servos.get(servo_id)
                if servo is not None:
                    data = servo.read(address, length)
                    self._reply(servo, data or b"", 0 if data is not None else 4)
            return
        targets = self.servos.values() if packet.servo_id == dxl.BROADCAST_ID else \
            [self.servos[packet.servo_id]] if packet.servo_id in self.servos else []
        for servo in targets:
            if packet.instruction == dxl.PING:
                self._reply(servo, servo.read(x.MODEL_NUMBER, 2) + servo.read(x.FIRMWARE_VERSION, 1))
            elif packet.servo_id == dxl.BROADCAST_ID:
                continue  # only ping answers a broadcast
            elif packet.instruction == dxl.READ and len(params) == 4:
                address, length = struct.unpack("<HH", params)
                data = servo.read(address, length)
                self._reply(servo, data or b"", 0 if data is not None else 4)
            elif packet.instruction == dxl.WRITE and len(params) >= 3:
                address = struct.unpack_from("<H", params)[0]
                self._reply(servo, b"", servo.write(address, params[2:]))
            else:
                self._reply(servo, b"", 2)  # instruction error
