"""The authors' RADS_SERVO firmware emulated behind a pseudo-terminal.

Observable behaviour reproduced: 9600 baud pacing both ways; a reset when the
port is opened (input ignored for 2 s); a 64-byte receive buffer that drops
what overflows; lines parsed once per pass of the main loop, malformed ones
(no leading S, no trailing E, not 18 integers) silently ignored; then, for
every channel on every pass, START_/FINISH_ lines, with linear moves blocking
the board for their duration (``linear_speed_mm_s``) and expanding moves
taking ``expanding_speed_deg_s``.  No ACK is ever sent.
"""

from __future__ import annotations

import threading
import time

from ..firmware import BAUD, EXPANDING_SLOTS, RESET_DELAY_S, parse_command
from .pty_device import PtyDevice

RX_BUFFER_BYTES = 64


class FirmwareEmulator:
    def __init__(self, baud: int = BAUD, link_path=None, linear_speed_mm_s: float = 4.0,
                 expanding_speed_deg_s: float = 600.0, reset_delay_s: float = RESET_DELAY_S):
        self.device = PtyDevice(link_path, baud)
        self.linear_speed_mm_s = linear_speed_mm_s
        self.expanding_speed_deg_s = expanding_speed_deg_s
        self.reset_delay_s = reset_delay_s
        self.linear_mm = [0] * 9
        self.expanding_deg = [90] * 9
        self.commands_accepted = 0
        self.lines_ignored = 0
        self.bytes_dropped = 0
        self.resets = 0
        self.passes = 0
        self._rx = bytearray()
        self._ignore_until = 0.0
        self._have_command = False
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._receive, daemon=True, name="firmware-rx"),
                         threading.Thread(target=self._main_loop, daemon=True, name="firmware-loop")]

    @property
    def path(self) -> str:
        return self.device.path

    def start(self) -> "FirmwareEmulator":
        for thread in self._threads:
            thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=5.0)
        self.device.close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *_exc):
        self.stop()

    def _receive(self) -> None:
        connected = False
        while not self._stop.is_set():
            now_connected = self.device.peer_connected()
            if now_connected and not connected:  # the host opened the port: DTR resets the board
                with self._lock:
                    self.resets += 1
                    self._ignore_until = time.monotonic() + self.reset_delay_s
                    self._rx.clear()
                    self._have_command = False
            connected = now_connected
            data = self.device.read(0.005)
            if not data:
                continue
            time.sleep(len(data) * self.device.byte_time_s())  # arrives at the line rate
            with self._lock:
                if time.monotonic() < self._ignore_until:
                    continue
                room = RX_BUFFER_BYTES - len(self._rx)
                self._rx += data[:max(0, room)]
                self.bytes_dropped += max(0, len(data) - max(0, room))

    def _take_command(self) -> None:
        """Top of the Arduino loop: consume complete lines; the last valid one wins."""
        with self._lock:
            *lines, rest = bytes(self._rx).split(b"\n")
            self._rx = bytearray(rest)
        for line in lines:
            parsed = parse_command(line)
            if parsed is None:
                self.lines_ignored += 1
                continue
            self.commands_accepted += 1
            self._have_command = True
            self._targets = parsed

    def _say(self, text: str) -> None:
        self.device.write_paced((text + "\n").encode("ascii"))

    def _main_loop(self) -> None:
        while not self._stop.is_set():
            self._take_command()
            if not self._have_command:
                time.sleep(0.01)
                continue
            linear, expanding = self._targets
            for channel in range(9):
                start, goal = self.linear_mm[channel], linear[channel]
                self._say(f"START_LINEAR,{channel},from={start},to={goal}")
                self._stop.wait(abs(goal - start) / self.linear_speed_mm_s)  # blocking closed loop
                self.linear_mm[channel] = goal
                self._say(f"FINISH_LINEAR,{channel}")
            for slot, channel in enumerate(EXPANDING_SLOTS):
                if channel is None:
                    continue
                angle = max(0, min(180, expanding[slot]))
                self._say(f"START_EXPANDING,{channel},angle={angle}")
                self._stop.wait(abs(angle - self.expanding_deg[slot]) / self.expanding_speed_deg_s)
                self.expanding_deg[slot] = angle
                self._say(f"FINISH_EXPANDING,{channel}")
            self.passes += 1
