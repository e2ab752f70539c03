"""DYNAMIXEL X-series servos emulated behind a pseudo-terminal (Protocol 2.0).

Each servo holds the X-series control table (``xseries.CONTROL_TABLE``);
present position moves toward goal position at the profile velocity (or the
no-load speed) while torque is on.  Replies come after the servo's return
delay time, paced at the line rate, in request order for Sync/Bulk Read.

As the hardware does:

- Ping, Read, Write, Reboot, Sync Read/Write and Bulk Read/Write are served;
  any other instruction (Factory Reset, Reg Write, Action, Clear, Fast Sync
  Read...) is answered with Instruction Error, never with silence.  A
  broadcast (id 254) only gets replies to Ping; broadcast Write and Reboot
  are executed silently.
- Writes to read-only or undefined addresses, and to the EEPROM area
  (addresses < 64) while torque is on, get Access Error (7); writes that
  cover part of an item get Data Length Error (5); out-of-range values Data
  Range Error (4); a goal outside the Position Limits Data Limit Error (6).
- ID (7) and Baud Rate (8) take effect after the status reply.  A servo
  only hears a packet when its baud matches the line: the emulator reads
  the speed the host set on the port from the pty's termios (on the master
  fd, ``TCGETS2``) for every packet, and paces at that speed.
- Reboot: torque off, RAM back to its initial values with goal = present,
  hardware error cleared, then silent for ``reboot_s``.
- Status Return Level (68) 0 answers only Ping, 1 also reads, 2 everything.
- ``set_hardware_error`` sets Hardware Error Status (70) and the alert bit
  (0x80) of the servo's status packets; bits that the servo's Shutdown (63)
  selects turn torque off and keep it off until a reboot.
- Two servos given the same id both answer (on hardware the replies collide).

Faults for tests: drop, corrupt the CRC of, or transform (``fault_next_replies``
with ``truncate``, ``wrong_length``, ``wrong_id``, ``raw_reply``) the next
replies, swap the order of the next multi-servo reply, inject garbage, vanish
(close the pty) and reappear.  ``packet_log`` keeps every instruction packet
received, with its ``time.monotonic()``.
"""

from __future__ import annotations

import array
import collections
import fcntl
import math
import struct
import termios
import threading
import time
from dataclasses import dataclass
from typing import Callable, Optional

from .. import dynamixel as dxl
from .. import xseries as x
from .pty_device import PtyDevice, pace

NO_LOAD_SPEED_RAD_S = 4.8  # XM430 at 12 V: about 46 rpm
TABLE_SIZE = x.TABLE_SIZE
ACCESS_ERROR, DATA_LENGTH_ERROR, DATA_RANGE_ERROR, DATA_LIMIT_ERROR, INSTRUCTION_ERROR = 7, 5, 4, 6, 2

_ITEM_AT = {}
for _item in x.CONTROL_TABLE:
    for _offset in range(_item.size):
        _ITEM_AT[_item.address + _offset] = _item

#: Value checks on writes (Data Range Error when false): item address -> check.
_VALUE_CHECKS: dict[int, Callable[[int], bool]] = {
    x.ID: lambda v: 0 <= v <= dxl.MAX_ID,
    x.BAUD_RATE: lambda v: v in x.BAUD_RATES,
    x.RETURN_DELAY_TIME: lambda v: 0 <= v <= 254,
    x.OPERATING_MODE: lambda v: v in x.OPERATING_MODES,
    x.MAX_POSITION_LIMIT: lambda v: 0 <= v <= x.MAX_TICKS,
    x.MIN_POSITION_LIMIT: lambda v: 0 <= v <= x.MAX_TICKS,
    x.TORQUE_ENABLE: lambda v: v in (0, 1),
    x.STATUS_RETURN_LEVEL: lambda v: 0 <= v <= 2,
}


@dataclass(frozen=True)
class ServoConfig:
    """One emulated servo's EEPROM settings.  The defaults are a factory-fresh XM430-W350."""

    servo_id: int = x.FACTORY_ID
    baud: int = x.FACTORY_BAUD
    return_delay_us: int = 500
    model: int = x.XM430_W350_MODEL
    firmware: int = 45
    operating_mode: int = x.POSITION_CONTROL
    drive_mode: int = 0
    min_position: int = 0
    max_position: int = x.MAX_TICKS

    def __post_init__(self):
        if not 0 <= self.servo_id <= dxl.MAX_ID:
            raise ValueError(f"servo_id: must lie in 0..{dxl.MAX_ID}, got {self.servo_id}")
        if self.baud not in x.BAUD_CODES:
            raise ValueError(f"baud: {self.baud} is not an X-series rate ({', '.join(map(str, x.BAUD_CODES))})")
        if not 0 <= self.return_delay_us <= 508:
            raise ValueError(f"return_delay_us: must lie in 0..508, got {self.return_delay_us}")

    @classmethod
    def factory_fresh(cls) -> "ServoConfig":
        """As shipped: id 1, 57600 baud, 500 us return delay, position control, limits 0..4095."""
        return cls()


def line_baud(fd: int) -> Optional[int]:
    """The speed the user set on the pty (read on the master fd), None if unreadable."""
    buffer = array.array("i", [0] * 64)
    try:
        fcntl.ioctl(fd, 0x802C542A, buffer)  # TCGETS2: struct termios2, c_ospeed at index 10
        return buffer[10] or None
    except OSError:
        try:
            speed = termios.tcgetattr(fd)[5]
        except termios.error:
            return None
        return next((b for b in x.BAUD_CODES if getattr(termios, f"B{b}", None) == speed), None)


class EmulatedServo:
    def __init__(self, config: ServoConfig):
        self.config = config
        self.table = bytearray(TABLE_SIZE)
        for item in x.CONTROL_TABLE:
            self._put(item.address, item.size, item.initial)
        self._put(x.MODEL_NUMBER, 2, config.model)
        self.table[x.FIRMWARE_VERSION] = config.firmware
        self.table[x.ID] = config.servo_id
        self.table[x.BAUD_RATE] = x.BAUD_CODES[config.baud]
        self.table[x.RETURN_DELAY_TIME] = min(254, config.return_delay_us // 2)
        self.table[x.DRIVE_MODE] = config.drive_mode
        self.table[x.OPERATING_MODE] = config.operating_mode
        self._put(x.MAX_POSITION_LIMIT, 4, config.max_position)
        self._put(x.MIN_POSITION_LIMIT, 4, config.min_position)
        self.position_ticks = float(x.ZERO_TICKS)
        self.velocity_ticks_s = 0.0
        self.updated = time.monotonic()
        self.silent_until = 0.0
        self.servo_id, self.baud = config.servo_id, config.baud  # in effect (the table may be ahead)
        self._sync_present()

    def _put(self, address: int, size: int, value: int) -> None:
        self.table[address:address + size] = value.to_bytes(size, "little", signed=value < 0)

    def _get(self, address: int, size: int, signed: bool = False) -> int:
        return int.from_bytes(self.table[address:address + size], "little", signed=signed)

    def commit(self) -> None:
        """ID and Baud Rate writes take effect (after the status reply)."""
        self.servo_id, self.baud = self.table[x.ID], x.BAUD_RATES[self.table[x.BAUD_RATE]]

    @property
    def alert(self) -> bool:
        return bool(self.table[x.HARDWARE_ERROR_STATUS])

    def advance(self, now: float) -> None:
        dt = now - self.updated
        self.updated = now
        goal = self._get(x.GOAL_POSITION, 4, signed=True)
        if not self.table[x.TORQUE_ENABLE]:
            self.velocity_ticks_s = 0.0
        else:
            profile = self._get(x.PROFILE_VELOCITY, 4)
            speed_rad_s = x.rad_s_from_units(profile) if profile else NO_LOAD_SPEED_RAD_S
            speed = speed_rad_s * x.TICKS_PER_TURN / (2 * math.pi)
            error = goal - self.position_ticks
            step = max(-speed * dt, min(speed * dt, error))
            self.position_ticks += step
            self.velocity_ticks_s = step / dt if dt > 0 else 0.0
        self._sync_present()

    def _sync_present(self) -> None:
        velocity_units = int(round(self.velocity_ticks_s * 60 / x.TICKS_PER_TURN / x.RPM_PER_UNIT))
        self._put(x.PRESENT_POSITION, 4, int(round(self.position_ticks)))
        self._put(x.PRESENT_VELOCITY, 4, velocity_units)
        self._put(x.PRESENT_LOAD, 2, max(-1000, min(1000, velocity_units * 2)))
        goal = self._get(x.GOAL_POSITION, 4, signed=True)
        self.table[x.MOVING] = int(abs(goal - self.position_ticks) > 1)

    def read(self, address: int, length: int) -> bytes | None:
        """Table bytes, None for a range outside the table (Access Error)."""
        if address < 0 or length <= 0 or address + length > TABLE_SIZE:
            return None
        return bytes(self.table[address:address + length])

    def write(self, address: int, data: bytes) -> int:
        """Write into the table as the firmware does; returns the status error code (0 ok)."""
        end = address + len(data)
        if not data or address < 0 or end > TABLE_SIZE:
            return ACCESS_ERROR if data else DATA_LENGTH_ERROR
        items = list(dict.fromkeys(_ITEM_AT[a] for a in range(address, end) if a in _ITEM_AT))
        if not items or any(not item.writable for item in items):
            return ACCESS_ERROR
        if address < x.EEPROM_END and self.table[x.TORQUE_ENABLE]:
            return ACCESS_ERROR  # EEPROM is locked while torque is on
        if items[0].address < address or items[-1].address + items[-1].size > end:
            return DATA_LENGTH_ERROR
        values = {item.address: int.from_bytes(data[item.address - address:item.address - address + item.size],
                                               "little", signed=item.address == x.GOAL_POSITION)
                  for item in items}
        for item_address, value in values.items():
            check = _VALUE_CHECKS.get(item_address)
            if check is not None and not check(value):
                return DATA_RANGE_ERROR
        goal = values.get(x.GOAL_POSITION)
        if goal is not None and self.table[x.OPERATING_MODE] in (3, 5):
            if not self._get(x.MIN_POSITION_LIMIT, 4) <= goal <= self._get(x.MAX_POSITION_LIMIT, 4):
                return DATA_LIMIT_ERROR
        if values.get(x.TORQUE_ENABLE) == 1 and self.table[x.HARDWARE_ERROR_STATUS] & self.table[x.SHUTDOWN]:
            values.pop(x.TORQUE_ENABLE)  # a shutdown holds torque off until a reboot
            data = bytearray(data)
            data[x.TORQUE_ENABLE - address] = 0
        self.table[address:end] = data
        return 0

    def set_hardware_error(self, bits: int) -> None:
        self.advance(time.monotonic())  # it moved until now
        self.table[x.HARDWARE_ERROR_STATUS] = bits
        if bits & self.table[x.SHUTDOWN]:
            self.table[x.TORQUE_ENABLE] = 0

    def reboot(self, now: float, silent_s: float) -> None:
        self.advance(now)
        for item in x.CONTROL_TABLE:
            if item.address >= x.EEPROM_END and item.writable:
                self._put(item.address, item.size, item.initial)
        self.table[x.HARDWARE_ERROR_STATUS] = 0
        self.position_ticks = float(round(self.position_ticks))
        self._put(x.GOAL_POSITION, 4, int(self.position_ticks))
        self._sync_present()
        self.commit()
        self.silent_until = now + silent_s


#: A reply transformation: (status packet, encoded bytes) -> bytes to send (b"" drops the reply).
ReplyFault = Callable[[dxl.Packet, bytes], bytes]


def truncate(count: int) -> ReplyFault:
    """Cut the last ``count`` bytes off the reply (its CRC no longer fits)."""
    return lambda packet, raw: raw[:-count]


def wrong_length(delta: int) -> ReplyFault:
    """Re-encode the reply with ``delta`` parameter bytes more (zeros) or fewer, with a valid CRC."""
    def fault(packet: dxl.Packet, raw: bytes) -> bytes:
        parameters = packet.parameters + bytes(delta) if delta > 0 else packet.parameters[:len(packet.parameters)
                                                                                           + delta]
        return dxl.Packet(packet.servo_id, dxl.STATUS, parameters, packet.error).encode()
    return fault


def wrong_id(servo_id: int) -> ReplyFault:
    """Re-encode the reply as if it came from ``servo_id``."""
    return lambda packet, raw: dxl.Packet(servo_id, dxl.STATUS, packet.parameters, packet.error).encode()


def raw_reply(data: bytes) -> ReplyFault:
    """Send ``data`` in place of the reply."""
    return lambda packet, raw: bytes(data)


class DynamixelEmulator:
    """Servos on one emulated bus; runs in a background thread.

    ``ids``/``baud``/``return_delay_us`` make servos configured for a scene;
    ``servos`` (a list of ``ServoConfig``) replaces them, e.g. with
    ``[ServoConfig.factory_fresh()]`` or misconfigured servos.
    """

    def __init__(self, ids=range(1, 4), baud: int = 1_000_000, link_path=None, return_delay_us: int = 20, *,
                 servos: Optional[list[ServoConfig]] = None, reboot_s: float = 0.1):
        if servos is None:
            servos = [ServoConfig(i, baud, return_delay_us) for i in ids]
        self._servos = [EmulatedServo(config) for config in servos]
        self.reboot_s = reboot_s
        self.device = PtyDevice(link_path, baud)
        self.reader = dxl.PacketReader()
        self.drop_replies = 0
        self.corrupt_replies = 0
        self.swap_replies = 0
        self.pending_garbage = b""
        self.reply_faults: collections.deque[ReplyFault] = collections.deque()
        self.instructions: dict[int, int] = {}
        self.goal_log: collections.deque = collections.deque(maxlen=10_000)  # (monotonic s, id, ticks)
        self.packet_log: collections.deque[tuple[float, dxl.Packet]] = collections.deque(maxlen=10_000)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="dynamixel-emulator", daemon=True)

    @property
    def path(self) -> str:
        return self.device.path

    @property
    def servos(self) -> dict[int, EmulatedServo]:
        """Servos by the id in effect (the last one wins if two share an id)."""
        return {servo.servo_id: servo for servo in self._servos}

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

    def fault_next_replies(self, fault: ReplyFault, count: int = 1) -> None:
        """Apply ``fault`` to each of the next ``count`` replies."""
        with self._lock:
            self.reply_faults.extend([fault] * count)

    def swap_next_replies(self, count: int = 1) -> None:
        """The next ``count`` Sync/Bulk Reads answer in reverse order."""
        with self._lock:
            self.swap_replies += count

    def inject_garbage(self, data: bytes) -> None:
        with self._lock:
            self.pending_garbage += data

    def set_hardware_error(self, servo_id: int, bits: int) -> None:
        """Hardware Error Status (70) of ``servo_id``; non-zero sets the alert bit of its replies."""
        with self._lock:
            self.servos[servo_id].set_hardware_error(bits)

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
            master = self.device.master
            baud = line_baud(master) if master is not None else None
            if baud:
                self.device.baud = baud
            pace(len(data) * self.device.byte_time_s())  # the request's own wire time
            with self._lock:
                self.reader.feed(data)
                packets = list(self.reader.packets())
            for packet in packets:
                self.packet_log.append((time.monotonic(), packet))
                self.instructions[packet.instruction] = self.instructions.get(packet.instruction, 0) + 1
                self._handle(packet, baud)

    def _reply(self, servo: EmulatedServo, parameters: bytes = b"", error: int = 0) -> None:
        pace(servo.table[x.RETURN_DELAY_TIME] * 2e-6)
        if servo.alert:
            error |= dxl.ALERT_BIT
        packet = dxl.Packet(servo.servo_id, dxl.STATUS, parameters, error)
        encoded = packet.encode()
        with self._lock:
            if self.drop_replies:
                self.drop_replies -= 1
                return
            if self.corrupt_replies:
                self.corrupt_replies -= 1
                encoded = encoded[:-1] + bytes([encoded[-1] ^ 0xFF])
            if self.reply_faults:
                encoded = self.reply_faults.popleft()(packet, encoded)
            encoded, self.pending_garbage = self.pending_garbage + encoded, b""
            device = self.device
        try:
            device.write_paced(encoded)
        except OSError:
            pass  # vanished meanwhile

    def _hearing(self, baud: Optional[int], now: float) -> list[EmulatedServo]:
        """Servos that receive the packet: their baud matches the line and they are not rebooting."""
        return [s for s in self._servos if (baud is None or s.baud == baud) and now >= s.silent_until]

    def _handle(self, packet: dxl.Packet, baud: Optional[int]) -> None:
        now = time.monotonic()
        for servo in self._servos:
            servo.advance(now)
        hearing = self._hearing(baud, now)
        by_id = collections.defaultdict(list)
        for servo in hearing:
            by_id[servo.servo_id].append(servo)
        params = packet.parameters
        instruction = packet.instruction
        if instruction in (dxl.SYNC_WRITE, dxl.BULK_WRITE):
            for servo_id, address, data in _write_items(instruction, params):
                for servo in by_id.get(servo_id, []):
                    if servo.write(address, data) == 0 and address <= x.GOAL_POSITION < address + len(data):
                        self.goal_log.append((now, servo_id, struct.unpack_from("<i", servo.table, x.GOAL_POSITION)[0]))
            return
        if instruction in (dxl.SYNC_READ, dxl.BULK_READ):
            jobs = [(s, address, length) for servo_id, address, length in _read_items(instruction, params)
                    for s in by_id.get(servo_id, []) if s.table[x.STATUS_RETURN_LEVEL] >= 1]
            with self._lock:
                if self.swap_replies and len(jobs) > 1:
                    self.swap_replies -= 1
                    jobs.reverse()
            for servo, address, length in jobs:
                data = servo.read(address, length)
                self._reply(servo, data or b"", 0 if data is not None else ACCESS_ERROR)
            return
        if packet.servo_id == dxl.BROADCAST_ID:
            for servo in sorted(hearing, key=lambda s: s.servo_id):  # ping replies come in id order
                if instruction == dxl.PING:
                    self._reply(servo, servo.read(x.MODEL_NUMBER, 2) + servo.read(x.FIRMWARE_VERSION, 1))
                elif instruction == dxl.WRITE and len(params) >= 3:
                    servo.write(struct.unpack_from("<H", params)[0], params[2:])
                    servo.commit()
                elif instruction == dxl.REBOOT:
                    servo.reboot(now, self.reboot_s)
            return
        for servo in by_id.get(packet.servo_id, []):
            level = servo.table[x.STATUS_RETURN_LEVEL]
            if instruction == dxl.PING:
                self._reply(servo, servo.read(x.MODEL_NUMBER, 2) + servo.read(x.FIRMWARE_VERSION, 1))
            elif instruction == dxl.READ and len(params) == 4:
                address, length = struct.unpack("<HH", params)
                data = servo.read(address, length)
                if level >= 1:
                    self._reply(servo, data or b"", 0 if data is not None else ACCESS_ERROR)
            elif instruction == dxl.WRITE and len(params) >= 3:
                error = servo.write(struct.unpack_from("<H", params)[0], params[2:])
                if level >= 2:
                    self._reply(servo, b"", error)
                servo.commit()
            elif instruction == dxl.REBOOT and not params:
                if level >= 2:
                    self._reply(servo, b"")
                servo.reboot(time.monotonic(), self.reboot_s)
            elif level >= 2:
                self._reply(servo, b"", INSTRUCTION_ERROR)  # Factory Reset, Reg Write, Action, Clear, ...


def _write_items(instruction: int, params: bytes):
    """(id, address, data) of a Sync Write or Bulk Write; a malformed tail is ignored."""
    if instruction == dxl.SYNC_WRITE:
        if len(params) < 4:
            return
        address, length = struct.unpack_from("<HH", params)
        body = params[4:]
        for offset in range(0, len(body) - length, length + 1) if length else ():
            yield body[offset], address, body[offset + 1:offset + 1 + length]
        return
    offset = 0
    while offset + 5 <= len(params):
        servo_id, address, length = struct.unpack_from("<BHH", params, offset)
        data = params[offset + 5:offset + 5 + length]
        if len(data) < length:
            return
        yield servo_id, address, data
        offset += 5 + length


def _read_items(instruction: int, params: bytes):
    """(id, address, length) of a Sync Read or Bulk Read."""
    if instruction == dxl.SYNC_READ:
        if len(params) < 4:
            return
        address, length = struct.unpack_from("<HH", params)
        for servo_id in params[4:]:
            yield servo_id, address, length
        return
    for offset in range(0, len(params) - 4, 5):
        yield struct.unpack_from("<BHH", params, offset)
