"""The servo driver core (ROS-free): safety, rate limits, watchdog, reconnect, diagnostics.

One ``step`` per loop period: (re)connect with exponential backoff when the
bus is down, move each sent target toward the commanded one no faster than
the scene's rate limit, write the targets, read the measured state.

Targets have a lifetime.  Commands are validated against the scene (unknown
names, NaN/inf and out-of-range values are rejected whole and counted).  The
commanded targets are cleared on a disconnect, on watchdog expiry, on e-stop
and when torque is switched; after that nothing moves until a *complete*
command (every joint of the bus) arrives, and partial commands merge only
into such a fresh complete one.  An empty command is no command: it does not
feed the watchdog.  Nothing is written on connect (except torque off while
e-stop is latched): the first write after a connect is the first rate-limited
step of a fresh complete command, from the measured positions, followed by
torque on.

E-stop turns torque off (on a bus without torque control it stops all
sending at once and drops queued lines) and latches until torque is enabled.
On watchdog timeout the driver holds (sends nothing new) or relaxes (torque
off).  A step never raises: bus errors are counted and retried, an
unexpected exception is logged and counted and the loop goes on; only a
misconfiguration that no retry can fix (``BusMisconfigured``) stops the
connection attempts and is reported as ``fatal_error``.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass
from typing import Callable, Literal, Optional, Protocol, Sequence

from rads_model.commands import CommandRejected, CommandValidator
from rads_model.scene import Scene

from .dynamixel_bus import BusDisconnected, BusError, BusMisconfigured

OK, WARN, ERROR, STALE = 0, 1, 2, 3
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR", STALE: "STALE"}


class ServoBackend(Protocol):
    """A servo bus as the driver needs it; positions in SI (rad or m).

    Optional members the driver uses when present: ``alerts() -> {name:
    description}`` (hardware alerts, data still valid), ``homing_needed``
    (positions lost at a device reset), ``reboot(names)``.
    """

    names: tuple[str, ...]
    torque_control: bool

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
    #: No state read for this long (s) is STALE; at least five loop periods.
    stale_after_s: float = 1.0

    def __post_init__(self):
        for name in ("rate_hz", "watchdog_s", "reconnect_min_s", "reconnect_max_s", "stale_after_s"):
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
                 clock=time.monotonic, log_warning: Optional[Callable[[str], None]] = None):
        self.scene, self.backend, self.config, self.clock = scene, backend, config, clock
        self.log_warning = log_warning or logging.getLogger("rads_driver").warning
        self.validator = CommandValidator(scene)
        self.max_speed = {a.name: scene.max_speed_si(a) for a in scene.actuators if a.name in backend.names}
        self.torque_control = bool(getattr(backend, "torque_control", True))
        self._lock = threading.Lock()        # command state, shared with the callers' threads
        self._bus_lock = threading.RLock()   # one user of the bus at a time (loop, e-stop, services)
        self._commanded: Optional[dict[str, float]] = None  # None: cleared, a complete command is needed
        self._command_time = -math.inf
        self.cleared_by = "start"            # why the targets were last cleared
        self._sent: dict[str, float] = {}
        self._backend_torque: Optional[bool] = None  # what the servos were last told (None: unknown)
        self._connected_since: Optional[float] = None
        self._next_attempt = -math.inf
        self._backoff = config.reconnect_min_s
        self._last_step: Optional[float] = None
        self._last_read: Optional[float] = None
        self.torque_enabled = True
        self.estopped = False
        self.watchdog_tripped = False
        self.last_error = ""
        self.fatal_error = ""
        self.loop_periods: list[float] = []
        self.sent_targets = 0
        self.empty_commands = 0
        self.step_errors = 0
        self.bus_errors = 0

    # ---- inputs -------------------------------------------------------------------------
    def command(self, names: Sequence[str], positions: Sequence[float]) -> bool:
        """Validate and store a command; False for an empty one (ignored).

        Raises ``CommandRejected`` for an invalid command, while e-stop is
        latched (kind ``estop``), and for a partial one while the targets are
        cleared (kind ``incomplete``).
        """
        if len(names) == 0 and len(positions) == 0:
            self.empty_commands += 1
            return False
        command = self.validator.validate(names, positions)
        if self.estopped:
            self.validator.rejected["estop"] = self.validator.rejected.get("estop", 0) + 1
            raise CommandRejected("e-stop active: no command is taken until enable_torque true", "estop")
        with self._lock:
            if self._commanded is None:
                missing = [n for n in self.backend.names if n not in command]
                if missing:
                    self.validator.rejected["incomplete"] = self.validator.rejected.get("incomplete", 0) + 1
                    raise CommandRejected(
                        f"partial command ({len(command)} of {len(self.backend.names)} joints) after "
                        f"{self.cleared_by}: nothing moves until a command for every joint arrives "
                        f"(missing {', '.join(missing)})", "incomplete")
                self._commanded = {}
            self._commanded.update(command)
            self._command_time = self.clock()
        return True

    def _clear_targets(self, reason: str) -> None:
        with self._lock:
            self._commanded = None
            self.cleared_by = reason

    def set_torque(self, enabled: bool) -> None:
        """Torque on releases e-stop; either way the old targets are gone."""
        with self._bus_lock:
            self._clear_targets("torque enabled" if enabled else "torque disabled")
            self.torque_enabled = enabled
            if enabled:
                self.estopped = False
                return  # the servos get torque with the first step of a fresh command
            self._torque_off()

    def estop(self) -> None:
        """Stop now: torque off (or, without torque control, stop sending); latched."""
        self.estopped = True  # seen by a step in progress before it writes
        with self._bus_lock:
            self._clear_targets("e-stop")
            self.torque_enabled = False
            self._torque_off()

    def _torque_off(self) -> None:
        self._backend_torque = False
        if self.backend_connected:
            try:
                self.backend.set_torque(False)
            except BusDisconnected as error:
                self._disconnected(self.clock(), str(error))
            except BusError as error:
                self.bus_errors += 1
                self.last_error = f"torque off failed: {error}"
                self._backend_torque = None

    def reboot(self, names: Optional[Sequence[str]] = None) -> None:
        """Reboot servos (clears hardware errors); their targets are cleared, torque comes back off."""
        reboot = getattr(self.backend, "reboot", None)
        if reboot is None:
            raise BusError("this bus has no reboot instruction")
        with self._bus_lock:
            if not self.backend_connected:
                raise BusDisconnected("not connected")
            self._clear_targets("reboot")
            reboot(names)
            self._backend_torque = None

    @property
    def backend_connected(self) -> bool:
        return self._connected_since is not None

    # ---- the loop -----------------------------------------------------------------------
    def step(self) -> Optional[DriverState]:
        """One loop period; returns the measured state or None.  Never raises."""
        try:
            with self._bus_lock:
                return self._step()
        except Exception as error:  # noqa: BLE001 - the loop must go on; counted and logged
            self.step_errors += 1
            self.last_error = f"unexpected {type(error).__name__}: {error}"
            self.log_warning(f"bus loop step failed ({self.step_errors} so far): {self.last_error}")
            return None

    def _step(self) -> Optional[DriverState]:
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
            self.bus_errors += 1
            self.last_error = str(error)
            return None
        self._last_read = now
        names = self.backend.names
        for name in names:  # start slewing from where the servos are, once that is known
            if not math.isfinite(self._sent.get(name, math.nan)):
                self._sent[name] = positions[name]
        return DriverState(names, [positions[n] for n in names],
                           [velocities[n] for n in names] if velocities else None,
                           [efforts[n] for n in names] if efforts else None)

    def _try_connect(self, now: float) -> bool:
        if self.fatal_error or now < self._next_attempt:
            return False
        try:
            self.backend.connect()
            if self.estopped:
                self.backend.set_torque(False)  # a latched e-stop holds across the loss
        except BusMisconfigured as error:
            self.backend.close()
            self.fatal_error = self.last_error = str(error)
            return False
        except BusError as error:
            self.backend.close()
            self.last_error = str(error)
            self._next_attempt = now + self._backoff
            self._backoff = min(self._backoff * 2, self.config.reconnect_max_s)
            return False
        self._connected_since = now
        self._backoff = self.config.reconnect_min_s
        self._sent = {}
        self._backend_torque = False if self.estopped else None
        self.watchdog_tripped = False
        return True

    def _disconnected(self, now: float, reason: str) -> None:
        self.last_error = reason
        self.backend.close()
        self._connected_since = None
        self._next_attempt = now + self._backoff
        self._sent = {}
        self._backend_torque = None
        self._clear_targets("reconnect")

    def _write(self, now: float, dt: float) -> None:
        with self._lock:
            commanded = None if self._commanded is None else dict(self._commanded)
            silent = now - self._command_time > self.config.watchdog_s
        if self.estopped or not self.torque_enabled or not self._sent or commanded is None:
            return
        if silent:
            self._trip_watchdog()
            return
        self.watchdog_tripped = False
        targets = {}
        for name, goal in commanded.items():
            current = self._sent.get(name, math.nan)
            if not math.isfinite(current):  # position unknown (e.g. after a board reset): no slewing from it
                targets[name] = goal
                continue
            limit = self.max_speed[name] * dt
            targets[name] = current + max(-limit, min(limit, goal - current))
        if self.estopped:  # e-stop arrived while this step was computing
            return
        self.backend.write_targets(targets)
        self._sent.update(targets)
        self.sent_targets += 1
        if self._backend_torque is not True:
            self.backend.set_torque(True)
            self._backend_torque = True

    def _trip_watchdog(self) -> None:
        self.watchdog_tripped = True
        self._clear_targets("watchdog")
        if self.config.watchdog_action == "relax":
            self._torque_off()

    # ---- observability ------------------------------------------------------------------
    def alerts(self) -> dict[str, str]:
        alerts = getattr(self.backend, "alerts", None)
        return dict(alerts()) if alerts is not None else {}

    def diagnostics(self) -> tuple[int, str, dict[str, str]]:
        """(level, message, key values) for /diagnostics."""
        now = self.clock()
        values = {k: str(v) for k, v in self.backend.counters().items()}
        rejected = sum(self.validator.rejected.values())
        alerts = self.alerts()
        homing = bool(getattr(self.backend, "homing_needed", False))
        values.update(connected=str(self.backend_connected), rejected_commands=str(rejected),
                      empty_commands=str(self.empty_commands), bus_errors=str(self.bus_errors),
                      step_errors=str(self.step_errors), torque=str(self.torque_enabled),
                      torque_control=str(self.torque_control), estop=str(self.estopped),
                      targets="none" if self._commanded is None else "commanded",
                      targets_cleared_by=self.cleared_by, homing_needed=str(homing),
                      last_error=self.last_error)
        values.update({f"alert {name}": text for name, text in alerts.items()})
        if self.loop_periods:
            mean = sum(self.loop_periods) / len(self.loop_periods)
            values["loop_rate_hz"] = f"{1.0 / mean:.1f}" if mean > 0 else "inf"
        if self.fatal_error:
            return ERROR, f"refusing to run: {self.fatal_error}", values
        if not self.backend_connected:
            return ERROR, f"disconnected: {self.last_error or 'not connected yet'}", values
        stale_after = max(self.config.stale_after_s, 5.0 / self.config.rate_hz)
        if self._last_read is None or now - self._last_read > stale_after:
            return STALE, "no state read from the bus recently", values
        if self.estopped:
            if self.torque_control:
                return WARN, "e-stop active: torque off until enable_torque true", values
            return WARN, ("e-stop active: no torque control: sending stopped, servos hold their last "
                          "position, until enable_torque true"), values
        if alerts:
            return WARN, "hardware alert: " + "; ".join(f"{n}: {t}" for n, t in alerts.items()), values
        if homing:
            return WARN, ("board reset: linear stage positions unknown (its zero is wherever each stage "
                          "stood at the reset): homing needed; waiting for a command"), values
        if self.watchdog_tripped:
            return WARN, (f"no command for {self.config.watchdog_s:g} s: {self.config.watchdog_action}; "
                          "waiting for a command for every joint"), values
        return OK, "running" if self._commanded is not None else "running, waiting for a command", values
