"""The authors' RADS_SERVO firmware emulated behind a pseudo-terminal, as its sketch behaves.

Model (DESIGN.md's description of RADS_SERVO.ino; the line format itself is
modelled in ``sketch_parser``):

- **Power-on**: the sketch starts at once (an Arduino bootloader waits only
  after an external reset).  **Reset**: every time the host opens the port
  (DTR) the board restarts: for ``reset_delay_s`` it ignores input (bytes
  arriving then are lost, counted in ``bytes_lost_in_reset``), then
  ``setup()`` drives the expanding servos to 0 deg.  The board's RAM is
  lost: its belief of every linear stage (``linear_mm``) is 0 mm again and
  its targets are all 0, while the stages physically stay where they are
  (``physical_linear_mm``).  A reset in the middle of a move stops the stage
  part-way.  Opens are seen by polling the pty every few ms: a close and
  reopen quicker than that is not a reset (``host_connected`` tells).
- **Main loop**, from boot on, with or without a command::

      if (Serial.available()) {
          line = Serial.readStringUntil('\\n');   // 1 s timeout per byte
          if (accepted(line)) { targets = values; pass(); }
      }
      pass();

  So at most one line per iteration, and an accepted line is followed by
  two passes before the next line is read.  While reading, bytes are
  consumed as they arrive; a line left without ``\\n`` is returned after
  1 s without a new byte, and parsed like any other.
- **A pass**: for channels 0-8 ``START_LINEAR,<ch>,from=<belief>,to=<target>``,
  a move of (target - belief) mm *relative* to the belief (1 mm = 500 deg of
  rotation), blocking the board for ``|target - belief| / linear_speed_mm_s``
  (closed loop, no timeout), belief := target, ``FINISH_LINEAR,<ch>``; then
  for the expanding channels 9-15 ``START_EXPANDING,<ch>,angle=<target>``
  (the 16-bit value exactly as parsed: no clamping), the PWM output set to
  ``map(angle, 0, 180, SERVOMIN, SERVOMAX)`` counts (Arduino ``map``
  extrapolates outside 0-180), blocking for the servo's travel at
  ``expanding_speed_deg_s`` (the servo itself stops at its 0/180 deg end
  stops), ``FINISH_EXPANDING,<ch>``.  No ACK is ever sent.
- **Serial**: every printed line ends with ``\\r\\n`` (``Serial.println``) and
  goes out at the baud rate (the print blocks for its wire time); lines
  printed while no host has the port open are lost.  Received bytes arrive
  at the baud rate into the 64-byte receive ring (63 usable); a byte arriving
  when it is full is lost (``bytes_dropped``).

SERVOMIN 150 and SERVOMAX 600 counts (of 4096, at 50 Hz) are the constants of
the Adafruit PCA9685 library's servo example; the sketch's own values are not
published.  Not modelled: the 64-byte transmit buffer (prints here block for
their whole wire time instead of returning while up to 64 bytes are still
queued), 16-bit overflow in the sketch's rotation arithmetic (the relative
move is exact), RAM limits of very long lines.

Wire log for tests: ``host_writes`` ((monotonic time, bytes) as they leave
the host's port), ``received_lines`` ((monotonic time the line was taken
from the receive buffer, the line without its ``\\n``)), ``accepted`` ((time,
(linear, expanding))), ``pass_log`` ((start, end) of every completed pass);
``wait_until(predicate)`` waits for a condition on them.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from typing import Callable, Optional, Sequence

from ..firmware import BAUD, EXPANDING_SLOTS, RESET_DELAY_S
from .pty_device import PtyDevice, pace
from .sketch_parser import parse_line

RX_BUFFER_BYTES = 64
RX_USABLE_BYTES = RX_BUFFER_BYTES - 1  # the ring keeps one slot free
STREAM_TIMEOUT_S = 1.0  # Arduino Stream default: per-byte timeout of readStringUntil
LINEAR_STAGES = 9
SERVOMIN_COUNTS = 150
SERVOMAX_COUNTS = 600
PWM_FREQUENCY_HZ = 50.0
PWM_STEPS = 4096
SERVO_TRAVEL_DEG = (0.0, 180.0)


def arduino_map(x: int, in_min: int, in_max: int, out_min: int, out_max: int) -> int:
    """Arduino ``map()``: ``(x - in_min) * (out_max - out_min) / (in_max - in_min) + out_min`` in C ``long``s.

    Integer division truncates toward zero, and nothing is clamped.
    """
    numerator, span = (x - in_min) * (out_max - out_min), in_max - in_min
    quotient = abs(numerator) // abs(span)
    return (-quotient if (numerator < 0) != (span < 0) else quotient) + out_min


def angle_to_counts(angle_deg: int) -> int:
    """PCA9685 off-count (of 4096) the sketch sets for ``angle_deg``: ``map(angle, 0, 180, SERVOMIN, SERVOMAX)``."""
    return arduino_map(angle_deg, 0, 180, SERVOMIN_COUNTS, SERVOMAX_COUNTS)


def counts_to_pulse_s(counts: int) -> float:
    """Pulse width in seconds of ``counts`` PCA9685 steps at 50 Hz."""
    return counts / PWM_STEPS / PWM_FREQUENCY_HZ


class ReceiveBuffer:
    """The Arduino serial receive ring: 63 usable bytes; a byte arriving when it is full is lost."""

    def __init__(self, capacity: int = RX_USABLE_BYTES):
        self.capacity = capacity
        self._bytes: deque[int] = deque()

    def push(self, data: bytes) -> int:
        """Store what fits; returns how many bytes were lost."""
        room = max(0, self.capacity - len(self._bytes))
        self._bytes.extend(data[:room])
        return max(0, len(data) - room)

    def pop(self) -> Optional[int]:
        return self._bytes.popleft() if self._bytes else None

    def clear(self) -> None:
        self._bytes.clear()

    def __len__(self) -> int:
        return len(self._bytes)


class _Interrupted(Exception):
    """The board was reset (or the emulator stopped) while it was busy."""


class FirmwareEmulator:
    def __init__(self, baud: int = BAUD, link_path=None, linear_speed_mm_s: float = 4.0,
                 expanding_speed_deg_s: float = 600.0, reset_delay_s: float = RESET_DELAY_S, *,
                 physical_linear_mm: Sequence[float] = (0.0,) * LINEAR_STAGES):
        if linear_speed_mm_s <= 0 or expanding_speed_deg_s <= 0:
            raise ValueError(f"speeds must be > 0, got linear_speed_mm_s={linear_speed_mm_s}, "
                             f"expanding_speed_deg_s={expanding_speed_deg_s}")
        if reset_delay_s < 0:
            raise ValueError(f"reset_delay_s must be >= 0, got {reset_delay_s}")
        if len(physical_linear_mm) != LINEAR_STAGES:
            raise ValueError(f"physical_linear_mm needs {LINEAR_STAGES} stage positions, got {len(physical_linear_mm)}")
        self.device = PtyDevice(link_path, baud)
        self.linear_speed_mm_s = linear_speed_mm_s
        self.expanding_speed_deg_s = expanding_speed_deg_s
        self.reset_delay_s = reset_delay_s
        self.linear_mm = [0] * LINEAR_STAGES  # the board's belief of each stage
        self.physical_linear_mm = [float(v) for v in physical_linear_mm]  # where each stage really is
        self.expanding_deg = [0] * len(EXPANDING_SLOTS)  # per grid slot, as commanded (unclamped)
        self.expanding_pulse_counts: list[Optional[int]] = [
            None if channel is None else angle_to_counts(0) for channel in EXPANDING_SLOTS]
        self.commands_accepted = 0
        self.lines_ignored = 0
        self.bytes_dropped = 0
        self.bytes_lost_in_reset = 0
        self.resets = 0
        self.passes = 0
        self._received: list[tuple[float, bytes]] = []
        self._host_writes: list[tuple[float, bytes]] = []
        self._accepted: list[tuple[float, tuple[list[int], list[int]]]] = []
        self._pass_log: list[tuple[float, float]] = []
        self._targets: tuple[list[int], list[int]] = ([0] * LINEAR_STAGES, [0] * len(EXPANDING_SLOTS))
        self._rx = ReceiveBuffer()
        self._in_flight: deque[tuple[float, int]] = deque()  # (arrival time, byte) still on the wire
        self._wire_free_at = 0.0
        self._generation = 0
        self._boot_at = 0.0
        self._connected = False
        self._cv = threading.Condition()
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._receive, daemon=True, name="firmware-rx"),
                         threading.Thread(target=self._run, daemon=True, name="firmware-loop")]

    @property
    def path(self) -> str:
        return self.device.path

    def start(self) -> "FirmwareEmulator":
        self._boot_at = time.monotonic()  # power-on: no bootloader wait
        for thread in self._threads:
            thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        with self._cv:
            self._cv.notify_all()
        for thread in self._threads:
            if thread.is_alive():
                thread.join(timeout=5.0)
        self.device.close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *_exc):
        self.stop()

    # ---- wire log ------------------------------------------------------------------------
    @property
    def received_lines(self) -> list[tuple[float, bytes]]:
        """(monotonic time, line without its newline) for every line taken from the receive buffer."""
        with self._cv:
            return list(self._received)

    @property
    def host_writes(self) -> list[tuple[float, bytes]]:
        """(monotonic time, bytes) as the host's writes came out of the port, before their wire time."""
        with self._cv:
            return list(self._host_writes)

    @property
    def accepted(self) -> list[tuple[float, tuple[list[int], list[int]]]]:
        """(monotonic time, (linear mm, expanding deg)) for every accepted line."""
        with self._cv:
            return [(t, (list(lin), list(exp))) for t, (lin, exp) in self._accepted]

    @property
    def pass_log(self) -> list[tuple[float, float]]:
        """(start, end) monotonic times of every completed pass."""
        with self._cv:
            return list(self._pass_log)

    @property
    def host_connected(self) -> bool:
        """True while a host has the port open (as last polled: a close and reopen within a few ms is missed)."""
        with self._cv:
            return self._connected

    def wait_until(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        """Wait until ``predicate()`` (evaluated after every board event) holds; False on timeout."""
        with self._cv:
            return self._cv.wait_for(predicate, timeout_s)

    # ---- reset and receive ---------------------------------------------------------------
    def _poll_dtr(self) -> None:
        """A host opening the port raises DTR, which resets the board."""
        with self._cv:
            connected = self.device.peer_connected() and not self._stop.is_set()
            if connected and not self._connected:
                now = time.monotonic()
                self.resets += 1
                self._generation += 1
                self._boot_at = now + self.reset_delay_s
                self._rx.clear()
                self.linear_mm[:] = [0] * LINEAR_STAGES
                self._targets = ([0] * LINEAR_STAGES, [0] * len(EXPANDING_SLOTS))
            if connected != self._connected:
                self._cv.notify_all()
            self._connected = connected

    def _receive(self) -> None:
        byte_time = self.device.byte_time_s()
        while not self._stop.is_set():
            self._poll_dtr()
            data = self.device.read(0.001 if self._in_flight else 0.005)
            now = time.monotonic()
            with self._cv:
                if data:
                    self._host_writes.append((now, data))
                for byte in data:  # the host wrote them at once; they arrive one byte time apart
                    self._wire_free_at = max(self._wire_free_at, now) + byte_time
                    self._in_flight.append((self._wire_free_at, byte))
                arrived = False
                while self._in_flight and self._in_flight[0][0] <= now:
                    at, byte = self._in_flight.popleft()
                    if at < self._boot_at:
                        self.bytes_lost_in_reset += 1
                    else:
                        self.bytes_dropped += self._rx.push(bytes([byte]))
                    arrived = True
                if arrived:
                    self._cv.notify_all()

    # ---- the sketch ----------------------------------------------------------------------
    def _check(self, generation: int) -> None:
        if self._stop.is_set() or generation != self._generation:
            raise _Interrupted

    def _sleep(self, generation: int, seconds: float) -> None:
        """Busy for ``seconds`` (a move, a delay); a reset or stop interrupts it."""
        with self._cv:
            self._cv.wait_for(lambda: self._stop.is_set() or generation != self._generation, max(0.0, seconds))
            self._check(generation)

    def _run(self) -> None:
        while not self._stop.is_set():
            with self._cv:
                generation, boot_at = self._generation, self._boot_at
            try:
                self._sleep(generation, boot_at - time.monotonic())  # bootloader after a reset
                self._setup(generation)
                while True:
                    self._loop_once(generation)
            except _Interrupted:
                continue

    def _setup(self, generation: int) -> None:
        with self._cv:
            self._check(generation)
            self.expanding_deg[:] = [0] * len(EXPANDING_SLOTS)
            self.expanding_pulse_counts[:] = [None if ch is None else angle_to_counts(0) for ch in EXPANDING_SLOTS]
            self._cv.notify_all()

    def _loop_once(self, generation: int) -> None:
        with self._cv:
            self._check(generation)
            available = len(self._rx) > 0
        if available:
            line, taken_at = self._read_string_until(generation)
            parsed = parse_line(line)
            with self._cv:
                self._check(generation)
                self._received.append((taken_at, line))
                if parsed is None:
                    self.lines_ignored += 1
                else:
                    self.commands_accepted += 1
                    self._accepted.append((taken_at, parsed))
                    self._targets = parsed
                self._cv.notify_all()
            if parsed is not None:
                self._pass(generation)
        self._pass(generation)

    def _read_string_until(self, generation: int) -> tuple[bytes, float]:
        """``Serial.readStringUntil('\\n')``: (line without the newline, time it was complete)."""
        line = bytearray()
        with self._cv:
            while True:
                self._check(generation)
                byte = self._rx.pop()
                if byte is None:
                    more = self._cv.wait_for(lambda: self._stop.is_set() or generation != self._generation
                                             or len(self._rx) > 0, STREAM_TIMEOUT_S)
                    self._check(generation)
                    if not more:
                        return bytes(line), time.monotonic()  # timed out: what was read so far
                elif byte == ord("\n"):
                    return bytes(line), time.monotonic()
                else:
                    line.append(byte)

    def _say(self, generation: int, text: str) -> None:
        """``Serial.println(text)``: blocks for the wire time; lost if no host has the port open."""
        self._poll_dtr()
        self._check(generation)
        data = (text + "\r\n").encode("ascii")
        if self._connected:
            self.device.write_paced(data)
        else:
            pace(len(data) * self.device.byte_time_s())

    def _pass(self, generation: int) -> None:
        started = time.monotonic()
        with self._cv:
            linear, expanding = (list(v) for v in self._targets)
        for channel in range(LINEAR_STAGES):
            belief, goal = self.linear_mm[channel], linear[channel]
            self._say(generation, f"START_LINEAR,{channel},from={belief},to={goal}")
            self._move_stage(generation, channel, goal - belief)
            with self._cv:
                self._check(generation)
                self.linear_mm[channel] = goal
            self._say(generation, f"FINISH_LINEAR,{channel}")
        for slot, channel in enumerate(EXPANDING_SLOTS):
            if channel is None:
                continue
            angle = expanding[slot]
            self._say(generation, f"START_EXPANDING,{channel},angle={angle}")
            with self._cv:
                self._check(generation)
                previous = self.expanding_deg[slot]
                self.expanding_deg[slot] = angle
                self.expanding_pulse_counts[slot] = angle_to_counts(angle)
            low, high = SERVO_TRAVEL_DEG
            travel = abs(min(max(angle, low), high) - min(max(previous, low), high))
            self._sleep(generation, travel / self.expanding_speed_deg_s)
            self._say(generation, f"FINISH_EXPANDING,{channel}")
        with self._cv:
            self._check(generation)
            self.passes += 1
            self._pass_log.append((started, time.monotonic()))
            self._cv.notify_all()

    def _move_stage(self, generation: int, channel: int, delta_mm: int) -> None:
        """A relative move of ``delta_mm``, blocking the board; a reset stops the stage where it is."""
        duration = abs(delta_mm) / self.linear_speed_mm_s
        origin, began = self.physical_linear_mm[channel], time.monotonic()
        try:
            self._sleep(generation, duration)
        except _Interrupted:
            done = min(1.0, (time.monotonic() - began) / duration) if duration > 0 else 1.0
            self.physical_linear_mm[channel] = origin + delta_mm * done
            raise
        self.physical_linear_mm[channel] = origin + delta_mm
