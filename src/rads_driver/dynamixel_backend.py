"""The driver's DYNAMIXEL backend: scene servos <-> X-series ids over one bus (ROS-free).

``connect`` is a bring-up check: every scene servo must answer a ping, be a
known X-series model in position control (Operating Mode 3), turn the
normal way (Drive Mode bit 0 clear) and have Position Limits at least as
wide as the scene's joint range.  A servo that does not answer is a retried
``BusError``; a misconfigured one is ``BusMisconfigured`` (no retry fixes
it: ``rads servo setup`` does), unless ``accept_mismatch`` turns the
mismatches into warnings in ``bringup_notes``.

Hardware alerts (the 0x80 bit of status packets) do not stop the data: the
backend reads Hardware Error Status (70) of the alerting servos at most once
per ``ALERT_READ_INTERVAL_S`` and reports it in ``alerts()``.
"""

from __future__ import annotations

import math
import struct
import time
from typing import Sequence

from rads_model.scene import Scene

from . import xseries as x
from .dynamixel_bus import BusDisconnected, BusError, BusMisconfigured, BusTimeout, DynamixelBus, MalformedReply

ALERT_READ_INTERVAL_S = 1.0
REBOOT_WAIT_S = 3.0  # longest a rebooted servo may stay silent before reboot() gives up


class DynamixelBackend:
    torque_control = True

    def __init__(self, scene: Scene, bus: DynamixelBus, accept_mismatch: bool = False, clock=time.monotonic):
        linear = [a.name for a in scene.actuators if a.kind == "linear"]
        if linear:
            raise ValueError(f"{scene.name}: servo_bus: DYNAMIXEL backend drives expanding servos only, "
                             f"not the linear stages {', '.join(linear)}")
        self.scene, self.bus, self.accept_mismatch, self.clock = scene, bus, accept_mismatch, clock
        self.names = tuple(a.name for a in scene.actuators)
        self.ids = {a.name: a.id for a in scene.actuators}
        bad = [n for n, i in self.ids.items() if not 0 <= i <= 252]
        if bad:
            raise ValueError(f"{scene.name}: actuators: DYNAMIXEL ids must lie in 0..252 ({', '.join(bad)})")
        self._by_id = {i: n for n, i in self.ids.items()}
        self.limit_ticks = {a.name: x.joint_range_ticks(*scene.joint_limits_si(a)) for a in scene.actuators}
        self.bringup_notes: list[str] = []
        self._hardware_errors: dict[int, tuple[float, str]] = {}  # id -> (read at, description)

    # ---- bring-up -----------------------------------------------------------------------
    def connect(self) -> None:
        if self.bus.baud not in x.BAUD_CODES:
            raise BusMisconfigured(f"{self.scene.name}: servo_bus.baud {self.bus.baud} is not an X-series rate "
                                   f"({', '.join(str(b) for b in x.BAUD_RATES.values())})")
        self.bringup_notes = []
        self._hardware_errors.clear()
        self.bus.open()
        self._ping_all()
        problems, notes = [], []
        for name, servo_id in self.ids.items():
            note, found = self._inspect(name, servo_id)
            notes.append(note)
            problems += found
        if problems and not self.accept_mismatch:
            raise BusMisconfigured(
                f"{self.scene.name}: {len(problems)} servo setting(s) do not fit the scene:\n  - "
                + "\n  - ".join(problems)
                + f"\nFix: rads servo setup --port {self.bus.port} --scene <the {self.scene.name} scene file> "
                  f"writes the scene's ids, baud, mode and limits (or accept_mismatch runs anyway)")
        self.bringup_notes = notes + [f"WARNING accepted mismatch: {p}" for p in problems]

    def _ping_all(self) -> None:
        missing, failures = [], []
        for name, servo_id in self.ids.items():
            try:
                self.bus.ping(servo_id)
            except BusDisconnected:
                raise
            except BusTimeout:
                missing.append(f"{name} (id {servo_id})")
            except BusError as error:
                failures.append(f"{name} (id {servo_id}): {error}")
        where = f"{self.bus.port} at {self.bus.baud} baud"
        if len(missing) == len(self.ids):
            raise BusTimeout(
                f"no servo answers on {where} (scene ids {', '.join(str(i) for i in self.ids.values())}). "
                f"New X-series servos ship at {x.FACTORY_BAUD} baud with id {x.FACTORY_ID}: run "
                f"`rads servo scan --port {self.bus.port}` to find them, then "
                f"`rads servo setup --port {self.bus.port} --scene <scene file>`")
        if missing:
            raise BusTimeout(f"servo {', '.join(missing)} does not answer on {where} "
                             f"({len(self.ids) - len(missing)} of {len(self.ids)} do): check power and cable, "
                             f"and id and baud with `rads servo scan --port {self.bus.port}`")
        if failures:
            raise BusError(f"bad replies at bring-up on {where}: {'; '.join(failures)}")

    def _inspect(self, name: str, servo_id: int) -> tuple[str, list[str]]:
        """(bring-up note, problems) for one servo."""
        head = self.bus.read(servo_id, x.MODEL_NUMBER, 14)       # model .. protocol type (0..13)
        limits = self.bus.read(servo_id, x.MAX_POSITION_LIMIT, 8)  # max, min position limit (48..55)
        hardware = self.bus.read(servo_id, x.HARDWARE_ERROR_STATUS, 1)[0]
        model = struct.unpack_from("<H", head, x.MODEL_NUMBER)[0]
        firmware, delay, drive, mode = (head[a] for a in (x.FIRMWARE_VERSION, x.RETURN_DELAY_TIME, x.DRIVE_MODE,
                                                          x.OPERATING_MODE))
        high, low = struct.unpack("<ii", limits)
        want_low, want_high = self.limit_ticks[name]
        who = f"{name} (id {servo_id})"
        problems = []
        if model not in x.MODEL_NAMES:
            problems.append(f"{who}: Model Number (address 0) is {model}, not an X-series model this driver knows "
                            f"(e.g. {x.XM430_W350_MODEL} XM430-W350); use an X-series servo")
        if mode != x.POSITION_CONTROL:
            problems.append(f"{who}: Operating Mode (address 11) is {mode} "
                            f"({x.OPERATING_MODES.get(mode, 'undefined')}), expected {x.POSITION_CONTROL} "
                            f"(position control)")
        if drive & x.DRIVE_MODE_REVERSE:
            problems.append(f"{who}: Drive Mode (address 10) is {drive}: bit 0 set turns the servo in reverse, "
                            f"expected bit 0 clear (normal direction)")
        if low > want_low or high < want_high:
            problems.append(f"{who}: Position Limits (addresses 52/48) are {low}..{high} ticks "
                            f"({_deg(low):.1f}..{_deg(high):.1f} deg), narrower than the scene's joint range "
                            f"{want_low}..{want_high} ticks ({_deg(want_low):.1f}..{_deg(want_high):.1f} deg)")
        note = (f"{who}: {x.model_name(model)} (model {model}), firmware {firmware}, "
                f"{x.OPERATING_MODES.get(mode, f'operating mode {mode}')}, drive mode {drive}, position limits "
                f"{low}..{high} ticks ({_deg(low):.1f}..{_deg(high):.1f} deg), return delay {delay * 2} us")
        if hardware:
            self._hardware_errors[servo_id] = (self.clock(), _alert_text(hardware))
            note += f"; hardware error: {x.describe_hardware_error(hardware)} (a reboot clears it)"
        return note, problems

    def close(self) -> None:
        self.bus.close()

    # ---- commands -----------------------------------------------------------------------
    def set_torque(self, enabled: bool) -> None:
        value = bytes([1 if enabled else 0])
        self.bus.sync_write(x.TORQUE_ENABLE, 1, {i: value for i in self.ids.values()})

    def write_targets(self, targets: dict[str, float]) -> None:
        try:
            data = {self.ids[n]: struct.pack("<i", x.ticks_from_rad(v)) for n, v in targets.items()}
        except KeyError as error:
            raise BusError(f"write_targets: no servo named {error.args[0]!r} on this bus") from None
        except (ValueError, OverflowError, struct.error) as error:
            raise BusError(f"write_targets: a target does not convert to ticks: {error}") from None
        self.bus.sync_write(x.GOAL_POSITION, 4, data)

    def reboot(self, names: Sequence[str] | None = None) -> None:
        """Reboot instruction to ``names`` (all when None); waits until they answer again.

        A reboot turns torque off and clears the hardware error.  Raises
        ``BusError`` when a servo does not acknowledge or does not come back
        within ``REBOOT_WAIT_S``.
        """
        names = self.names if names is None else tuple(names)
        unknown = [n for n in names if n not in self.ids]
        if unknown:
            raise BusError(f"reboot: no servo named {', '.join(unknown)} on this bus")
        for name in names:
            try:
                self.bus.reboot(self.ids[name])
            except BusDisconnected:
                raise
            except BusError as error:
                raise type(error)(f"reboot of {name} (id {self.ids[name]}) failed: {error}") from None
        deadline = time.monotonic() + REBOOT_WAIT_S
        for name in names:
            servo_id = self.ids[name]
            while True:
                try:
                    self.bus.ping(servo_id)
                    break
                except BusDisconnected:
                    raise
                except BusError as error:
                    if time.monotonic() > deadline:
                        raise BusTimeout(f"{name} (id {servo_id}) did not answer within {REBOOT_WAIT_S:g} s "
                                         f"after its reboot: {error}") from None
            self._hardware_errors.pop(servo_id, None)

    # ---- state --------------------------------------------------------------------------
    def read_state(self):
        replies = self.bus.sync_read(x.FEEDBACK_ADDRESS, x.FEEDBACK_LENGTH, list(self.ids.values()))
        positions, velocities, efforts = {}, {}, {}
        for servo_id, data in replies.items():
            name = self._by_id[servo_id]
            try:
                positions[name], velocities[name], efforts[name] = x.decode_feedback(data)
            except x.FeedbackLengthError as error:
                raise MalformedReply(f"{name} (id {servo_id}): {error}") from None
        self._refresh_alerts()
        return positions, velocities, efforts

    def _refresh_alerts(self) -> None:
        """Read Hardware Error Status of alerting servos, at most once per interval each."""
        for servo_id in list(self._hardware_errors):
            if servo_id not in self.bus.alert_ids:
                del self._hardware_errors[servo_id]  # the alert cleared
        now = self.clock()
        for servo_id in sorted(self.bus.alert_ids & set(self._by_id)):
            read_at, _ = self._hardware_errors.get(servo_id, (-math.inf, ""))
            if now - read_at < ALERT_READ_INTERVAL_S:
                continue
            try:
                text = _alert_text(self.bus.read(servo_id, x.HARDWARE_ERROR_STATUS, 1)[0])
            except BusDisconnected:
                raise
            except BusError as error:
                text = f"hardware alert; Hardware Error Status (70) unreadable: {error}"
            self._hardware_errors[servo_id] = (now, text)

    def alerts(self) -> dict[str, str]:
        """Servo name -> its current hardware error; empty when no status packet carries the alert bit."""
        result = {}
        for servo_id in sorted(self.bus.alert_ids & set(self._by_id)):
            _, text = self._hardware_errors.get(servo_id, (0.0, "hardware alert (Hardware Error Status not read yet)"))
            result[self._by_id[servo_id]] = text
        return result

    def counters(self) -> dict[str, int]:
        s = self.bus.stats
        return {"transactions": s.transactions, "timeouts": s.timeouts, "retries": s.retries,
                "crc_errors": s.crc_errors, "garbage_bytes": s.garbage_bytes, "status_errors": s.status_errors,
                "disconnects": s.disconnects, "malformed_replies": s.malformed_replies,
                "unexpected_replies": s.unexpected_replies, "alert_replies": s.alert_replies}


def _deg(ticks: int) -> float:
    return math.degrees(x.rad_from_ticks(ticks))


def _alert_text(bits: int) -> str:
    if not bits:
        return "hardware alert bit set, but Hardware Error Status (70) reads 0"
    return f"{x.describe_hardware_error(bits)} (Hardware Error Status 0x{bits:02X}); a reboot clears it"
