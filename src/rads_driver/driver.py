"""The servo driver core (ROS-free): safety, rate limits, watchdog, reconnect, diagnostics.

One ``step`` per loop period: (re)connect with exponential backoff when the
bus is down, move each sent target toward the commanded one no faster than
the scene's rate limit, write the targets, read the measured state.
Commands are validated against the scene (unknown names, NaN/inf and
out-of-range values are rejected whole and counted).  Targets are only sent
for a command newer than the current connection and younger than the
watchdog timeout: after a reconnect or a silence the driver never replays a
stale target.  On watchdog timeout it holds (sends nothing new) or relaxes
(torque off).  E-stop turns torque off and latches until torque is enabled.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from typing import Literal, Optional, Protocol, Sequence

from rads_model.commands import CommandValidator
from rads_model.scene import Scene

from .dynamixel_bus import BusDisconnected, BusError

OK, WARN, ERROR, STALE = 0, 1, 2, 3
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR", STALE: "STALE"}


class ServoBackend(Protocol):
    """A servo bus as the driver needs it; positions in SI (rad or m)."""

    names: tuple[str, ...]

    def connect(self) -> None: ...
    def close(self) -> None: ...
    def set_torque(self, enabled: bool) -> None: ...
    def write_targets(self, targets: dict[str, float]) -> None: ...
    def read_state(self) -> tuple[dict[str, float], Optional[dict[str, float]], Optional[dict[str, float]]]: ...
    def counters(self) -> dict[str, int]: ...


@dataclass(frozen=True)
class DriverConfig:
    rate_hz: float = 100.0
    watchdog_s: float = 0.5
    watchdog_action: Literal["hold", "relax"] = "hold"
    reconnect_min_s: float = 0.1
    reconnect_max_s: float = 2.0

    def __post_init__(self):
        for name in ("rate_hz", "watchdog_s", "reconnect_min_s", "reconnect_max_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name}: must be a positive number, got {value}")
        if self.watchdog_action not in ("hold", "relax"):
            raise ValueError(f"watchdog_action: must be hold or relax, got {self.watchdog_action!r}")


@dataclass
class DriverState:
    names: Sequence[str]
    positions: list[float]
    velocities: Optional[list[float]]
    efforts: Optional[list[float]]


class ServoDriver:
    def __init__(self, scene: Scene, backend: ServoBackend, config: DriverConfig = DriverConfig(),
                 clock=time.monotonic):
        self.scene, self.backend, self.config, self.clock = scene, backend, config, clock
        self.validator = CommandValidator(scene)
        self.max_speed = {a.name: scene.max_speed_si(a) for a in scene.actuators if a.name in backend.names}
        self._lock = threading.Lock()
        self._commanded: dict[str, float] = {}
        self._command_time = -math.inf
        self._sent: dict[str, float] = {}
        self._connected_since: Optional[float] = None
        self._next_attempt = -math.inf
        self._backoff = config.reconnect_min_s
        self._last_step: Optional[float] = None
        self._last_read: Optional[float] = None
        self.torque_enabled = True
        self.estopped = False
        self.watchdog_tripped = False
        self.last_error = ""
        self.loop_periods: list[float] = []
        self.sent_targets = 0

    # ---- inputs -------------------------------------------------------------------------
    def command(self, names: Sequence[str], positions: Sequence[float]) -> None:
        """Validate and store a command (raises ``CommandRejected``)."""
        command = self.validator.validate(names, positions)
        with self._lock:
            self._commanded.update(command)
            self._command_time = self.clock()

    def set_torque(self, enabled: bool) -> None:
        with self._lock:
            self.torque_enabled = enabled
            if enabled:
                self.estopped = False
                self._commanded = {}  # re-enabling never resumes an old target
            if self.backend_connected:
                self.backend.set_torque(enabled)

    def estop(self) -> None:
        with self._lock:
            self.estopped = True
            self.torque_enabled = False
            self._commanded = {}
        if self.backend_connected:
            self.backend.set_torque(False)

    @property
    def backend_connected(self) -> bool:
        return self._connected_since is not None

    # ---- the loop -----------------------------------------------------------------------
    def step(self) -> Optional[DriverState]:
        now = self.clock()
        if self._last_step is not None:
            self.loop_periods.append(now - self._last_step)
            del self.loop_periods[:-500]
        dt = 0.0 if self._last_step is None else min(now - self._last_step, 1.0)
        self._last_step = now
        if self._connected_since is None and not self._try_connect(now):
            return None
        try:
            self._write(now, dt)
            positions, velocities, efforts = self.backend.read_state()
        except BusDisconnected as error:
            self._disconnected(now, str(error))
            return None
        except BusError as error:
            self.last_error = str(error)
            return None
        self._last_read = now
        if not self._sent:
            self._sent = dict(positions)  # start slewing from where the servos are
        names = self.backend.names
        return DriverState(names, [positions[n] for n in names],
                           [velocities[n] for n in names] if velocities else None,
                           [efforts[n] for n in names] if efforts else None)

    def _try_connect(self, now: float) -> bool:
        if now < self._next_attempt:
            return False
        try:
            self.backend.connect()
            self.backend.set_torque(self.torque_enabled)
        except BusError as error:
            self.backend.close()
            self.last_error = str(error)
            self._next_attempt = now + self._backoff
            self._backoff = min(self._backoff * 2, self.config.reconnect_max_s)
            return False
        self._connected_since = now
        self._backoff = self.config.reconnect_min_s
        self._sent = {}
        return True

    def _disconnected(self, now: float, reason: str) -> None:
        self.last_error = reason
        self.backend.close()
        self._connected_since = None
        self._next_attempt = now + self._backoff
        self._sent = {}

    def _write(self, now: float, dt: float) -> None:
        with self._lock:
            fresh = self._command_time > self._connected_since
            silent = now - self._command_time > self.config.watchdog_s
            commanded = dict(self._commanded)
        if not self.torque_enabled or not self._sent:
            return
        if not fresh or silent:
            if fresh and silent and not self.watchdog_tripped:
                self.watchdog_tripped = True
                if self.config.watchdog_action == "relax":
                    self.backend.set_torque(False)
            return
        if self.watchdog_tripped:
            self.watchdog_tripped = False
            if self.config.watchdog_action == "relax":
                self.backend.set_torque(True)
        targets = {}
        for name, goal in commanded.items():
            if name not in self._sent:
                continue
            limit = self.max_speed[name] * dt
            current = self._sent[name]
            targets[name] = current + max(-limit, min(limit, goal - current))
        if targets:
            self.backend.write_targets(targets)
            self._sent.update(targets)
            self.sent_targets += 1

    # ---- observability ------------------------------------------------------------------
    def diagnostics(self) -> tuple[int, str, dict[str, str]]:
        """(level, message, key values) for /diagnostics."""
        now = self.clock()
        values = {k: str(v) for k, v in self.backend.counters().items()}
        rejected = sum(self.validator.rejected.values())
        values.update(connected=str(self.backend_connected), rejected_commands=str(rejected),
                      torque=str(self.torque_enabled), estop=str(self.estopped), last_error=self.last_error)
        if self.loop_periods:
            mean = sum(self.loop_periods) / len(self.loop_periods)
            values["loop_rate_hz"] = f"{1.0 / mean:.1f}" if mean > 0 else "inf"
        if not self.backend_connected:
            return ERROR, f"disconnected: {self.last_error or 'not connected yet'}", values
        if self._last_read is None or now - self._last_read > max(1.0, 5.0 / self.config.rate_hz):
            return STALE, "no state read from the bus recently", values
        if self.estopped:
            return WARN, "e-stop active: torque off until enabled", values
        if self.watchdog_tripped:
            return WARN, f"no command for {self.config.watchdog_s:g} s: {self.config.watchdog_action}", values
        return OK, "running", values
