"""The authors' bench firmware (RADS_SERVO.ino: Arduino + PCA9685), host side (ROS-free).

Wire protocol, 9600 baud 8N1, ASCII lines:

- host -> board: ``S,<18 integers>,E\\n``: 9 linear stage targets in mm (3x3
  grid, channels 0-8) then 9 expanding cell angles in degrees 0-180 (3x3 grid
  on channels 9, 10, 11 / -, 12, - / 13, 14, 15; the two middle-row cells
  without a servo carry a placeholder).  Anything else is silently ignored.
- board -> host, for every channel on every pass of its main loop (from
  boot on, with or without a command), lines ending in ``\\r\\n``:
  ``START_LINEAR,<ch>,from=<mm>,to=<mm>`` / ``FINISH_LINEAR,<ch>`` and
  ``START_EXPANDING,<ch>,angle=<deg>`` / ``FINISH_EXPANDING,<ch>``.  No ACK.

Opening the port resets the board, which ignores input for about 2 s, drives
the expanding servos to 0 deg and believes every linear stage is at 0 mm
(it moves stages relative to that belief).  Linear moves block the board, so
a pass can take seconds.  The board's receive buffer holds 64 bytes: the
backend sends one line at a time, only once the previous line is off the
wire and the board has finished two passes since, so the board has taken it
and at most one line is ever in its buffer (coalescing to the latest targets
in between; in practice a line every two passes, about 1.5 s).  Integers only: 1 mm and 1 deg resolution.  There is no
position feedback: the state reports, per channel, the last target the board
acknowledged with a FINISH line.

Safety on this bus: nothing is sent on open, and nothing until the driver
writes a complete set of targets after it (no stored line is ever replayed);
after every open the linear stage positions are unknown (NaN in the state,
``homing_needed``) until each stage acknowledged a target sent since; there
is no torque control, so ``set_torque(False)`` (e-stop) stops all sending at
once and drops queued bytes, and the servos hold their last position.
"""

from __future__ import annotations

import math
import re
import time
from dataclasses import dataclass
from typing import Optional

import serial

from rads_model.scene import Scene

from .dynamixel_bus import SERIAL_FAILURES, BusDisconnected, close_serial, open_serial

BAUD = 9600
RESET_DELAY_S = 2.0
LINEAR_CHANNELS = tuple(range(9))
#: Expanding grid slots (row-major 3x3) -> PWM channel; None: no servo on that cell.
EXPANDING_SLOTS = (9, 10, 11, None, 12, None, 13, 14, 15)
PLACEHOLDER = 0
#: The board reads a line only at the top of its loop, and runs two passes after an accepted one: a
#: line sent after two pass ends is alone in the receive buffer.
PASSES_BETWEEN_LINES = 2
#: Without a single reply for this long the board is assumed to have lost its pass-end line.
SILENT_BOARD_S = 30.0
#: The board's receive buffer: 64 bytes, 63 usable; a longer line loses its end.
RX_USABLE_BYTES = 63

_REPLY = re.compile(r"^(START|FINISH)_(LINEAR|EXPANDING),(\d+)(?:,from=(-?\d+),to=(-?\d+)|,angle=(-?\d+))?$")


class FirmwareError(ValueError):
    """A command or scene the firmware cannot take."""


def encode_command(linear_mm: list[int], expanding_deg: list[int]) -> bytes:
    """``S,<9 linear mm>,<9 expanding deg>,E\\n`` (linear -999..999 mm, expanding 0..180 deg)."""
    if len(linear_mm) != 9 or len(expanding_deg) != 9:
        raise FirmwareError("the firmware takes 9 linear and 9 expanding values")
    values = [int(v) for v in linear_mm] + [int(v) for v in expanding_deg]
    for i, value in enumerate(values[:9]):
        if not -999 <= value <= 999:
            raise FirmwareError(f"linear channel {i}: {value} mm outside -999..999")
    for i, value in enumerate(values[9:]):
        if not 0 <= value <= 180:
            raise FirmwareError(f"expanding slot {i}: {value} deg outside 0..180")
    line = ("S," + ",".join(str(v) for v in values) + ",E\n").encode("ascii")
    if len(line) > RX_USABLE_BYTES:
        raise FirmwareError(f"a {len(line)}-byte line overflows the board's {RX_USABLE_BYTES}-byte receive buffer")
    return line


@dataclass(frozen=True)
class Reply:
    finished: bool
    linear: bool
    channel: int
    from_mm: Optional[int] = None
    to_mm: Optional[int] = None
    angle_deg: Optional[int] = None


def parse_reply(line: str) -> Optional[Reply]:
    match = _REPLY.match(line.strip())
    if not match:
        return None
    kind, family, channel, from_mm, to_mm, angle = match.groups()
    as_int = lambda v: None if v is None else int(v)  # noqa: E731
    return Reply(kind == "FINISH", family == "LINEAR", int(channel), as_int(from_mm), as_int(to_mm), as_int(angle))


def wire_time_s(data: bytes, baud: int = BAUD) -> float:
    return len(data) * 10.0 / baud


class FirmwareBackend:
    """The driver backend for the firmware: scene servo ids are the firmware's channels."""

    torque_control = False

    def __init__(self, scene: Scene, port: str, baud: int = BAUD, clock=time.monotonic,
                 reset_delay_s: float = RESET_DELAY_S):
        self.port, self.baud, self.clock, self.reset_delay_s = port, baud, clock, reset_delay_s
        self.names = tuple(a.name for a in scene.actuators)
        self._slot: dict[str, tuple[str, int]] = {}
        for actuator in scene.actuators:
            if actuator.kind == "linear":
                if actuator.id not in LINEAR_CHANNELS:
                    raise FirmwareError(f"{actuator.name}: linear stages are on channels 0-8, not {actuator.id}")
                self._slot[actuator.name] = ("linear", actuator.id)
            else:
                if actuator.id not in EXPANDING_SLOTS:
                    raise FirmwareError(f"{actuator.name}: expanding servos are on channels 9-15, not {actuator.id}")
                self._slot[actuator.name] = ("expanding", EXPANDING_SLOTS.index(actuator.id))
        self._linear_names = {n for n, (kind, _slot) in self._slot.items() if kind == "linear"}
        self._channel_name = {(kind == "linear", self._channel(kind, slot)): name
                              for name, (kind, slot) in self._slot.items()}
        self._check_limits_fit(scene)
        self.linear_mm = [0] * 9  # what the next line carries; channels without a stage stay at 0 (no move)
        self.expanding_deg = [PLACEHOLDER] * 9
        self.reported = {name: math.nan for name in self.names}
        self.homing_needed = False
        self._serial: Optional[serial.Serial] = None
        self._opened_at = 0.0
        self._stored: set[str] = set()   # names with a target written since the open
        self._sent_mm: dict[str, int] = {}  # linear targets carried by the last line sent
        self._acknowledged: set[str] = set()  # linear stages that finished a target sent since the open
        self._halted = False
        self._last_send = -math.inf
        self._last_line = b""
        self._passes_since_send = PASSES_BETWEEN_LINES
        self._last_reply = -math.inf
        self._dirty = False
        self._partial = b""
        self._pending: Optional[tuple[str, float]] = None  # (name, target) of the last START line
        self.lines_sent = 0
        self.lines_dropped = 0
        self.replies = 0
        self.unparsed_lines = 0
        self.disconnects = 0

    def _check_limits_fit(self, scene: Scene) -> None:
        """The longest line the scene's limits allow must fit the board's receive buffer."""
        linear, expanding = [0] * 9, [PLACEHOLDER] * 9
        for actuator in scene.actuators:
            kind, slot = self._slot[actuator.name]
            low, high = scene.joint_limits_si(actuator)
            widest = max((low, high), key=lambda v: len(str(self._units(kind, v))))
            (linear if kind == "linear" else expanding)[slot] = self._units(kind, widest)
        encode_command(linear, expanding)  # raises FirmwareError naming the overflow

    @staticmethod
    def _channel(kind: str, slot: int) -> int:
        return slot if kind == "linear" else EXPANDING_SLOTS[slot]

    @staticmethod
    def _units(kind: str, value_si: float) -> int:
        return int(round(value_si * 1e3)) if kind == "linear" else int(round(math.degrees(value_si)))

    def _store(self, name: str, value_si: float) -> None:
        kind, slot = self._slot[name]
        (self.linear_mm if kind == "linear" else self.expanding_deg)[slot] = self._units(kind, value_si)
        self._stored.add(name)

    # ---- backend interface ---------------------------------------------------------------
    def connect(self) -> None:
        self._serial = None
        self._serial = open_serial(self.port, self.baud, timeout=0)
        self._opened_at = self.clock()  # the board resets now: expanding servos to 0, stage belief to 0
        self._passes_since_send, self._dirty, self._partial, self._pending = PASSES_BETWEEN_LINES, False, b"", None
        self._stored, self._sent_mm, self._acknowledged = set(), {}, set()
        self.reported = {name: math.nan for name in self.names}
        self.homing_needed = bool(self._linear_names)

    def close(self) -> None:
        close_serial(self._serial)
        self._serial = None

    def set_torque(self, enabled: bool) -> None:
        """No torque control: off stops all sending now and drops what is queued; on re-arms sending."""
        self._halted = not enabled
        if enabled:
            return
        if self._dirty:
            self.lines_dropped += 1
        self._dirty = False
        if self._serial is not None:
            try:
                self._serial.reset_output_buffer()  # bytes not yet on the wire go too
            except SERIAL_FAILURES as error:
                self._lost(error)

    def write_targets(self, targets: dict[str, float]) -> None:
        if self._halted:
            return
        for name, value in targets.items():
            self._store(name, value)
        self._dirty = True
        self._send_if_possible()

    def _send_if_possible(self) -> None:
        now = self.clock()
        if (self._serial is None or self._halted or not self._dirty or len(self._stored) < len(self.names)
                or now < self._opened_at + self.reset_delay_s):
            return
        line_busy = now < self._last_send + wire_time_s(self._last_line, self.baud)
        board_busy = (self._passes_since_send < PASSES_BETWEEN_LINES
                      and now < max(self._last_send, self._last_reply) + SILENT_BOARD_S)
        if line_busy or board_busy:
            return  # coalesce: the next line carries the latest targets
        line = encode_command(self.linear_mm, self.expanding_deg)
        try:
            self._serial.write(line)
        except SERIAL_FAILURES as error:
            self._lost(error)
        self._last_send, self._last_line = now, line
        self._sent_mm = {n: self.linear_mm[self._slot[n][1]] for n in self._linear_names}
        self._passes_since_send, self._dirty = 0, False
        self.lines_sent += 1

    def _lost(self, error: Exception):
        self.close()
        self.disconnects += 1
        raise BusDisconnected(f"{self.port}: device lost: {error}")

    def read_state(self):
        if self._serial is None:
            raise BusDisconnected(f"{self.port}: not open")
        try:
            data = self._serial.read(self._serial.in_waiting or 1)
        except SERIAL_FAILURES as error:
            self._lost(error)
        *lines, self._partial = (self._partial + data).split(b"\n")
        self._partial = self._partial[-256:]  # a line that never ends is noise, not a reply
        for raw in lines:
            self._handle(raw.decode("ascii", "replace"))
        self._send_if_possible()
        return dict(self.reported), None, None

    def _handle(self, line: str) -> None:
        reply = parse_reply(line)
        if reply is None:
            self.unparsed_lines += bool(line.strip())
            return
        self.replies += 1
        self._last_reply = self.clock()
        name = self._channel_name.get((reply.linear, reply.channel))
        if reply.finished and reply.channel == EXPANDING_SLOTS[-1]:
            self._passes_since_send += 1  # channel 15 ends every pass
        if name is None:
            return
        if not reply.finished and reply.linear and reply.to_mm is not None:
            # only a move to a target sent since the open tells where a stage stands
            ours = self._sent_mm.get(name) == reply.to_mm
            self._pending = (name, reply.to_mm * 1e-3) if ours else None
        elif not reply.finished and not reply.linear and reply.angle_deg is not None:
            self._pending = (name, math.radians(reply.angle_deg))
        elif reply.finished and self._pending is not None and self._pending[0] == name:
            self.reported[name] = self._pending[1]
            if name in self._linear_names:
                self._acknowledged.add(name)
                self.homing_needed = self._acknowledged != self._linear_names

    def counters(self) -> dict[str, int]:
        return {"lines_sent": self.lines_sent, "lines_dropped": self.lines_dropped, "replies": self.replies,
                "unparsed_lines": self.unparsed_lines, "disconnects": self.disconnects}
