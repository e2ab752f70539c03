"""The ``rads servo`` commands: find X-series servos on a port (scan) and set them up for a scene (setup).

``scan`` pings every id at every baud (one broadcast ping per baud for a
large id range, single pings for a short list) and prints id, baud, model,
firmware and operating mode.  ``setup`` finds the servos the same way,
matches them to the scene's servos (by id where it fits, else in scene
order: a factory-fresh servo at 57600 baud with id 1 becomes the next scene
servo not found yet), shows what it will write (id, baud, Operating Mode 3,
Drive Mode normal, Position Limits = the scene's joint range), asks, writes
and reads everything back at the scene's baud.
"""

from __future__ import annotations

import argparse
import struct
import sys
from dataclasses import dataclass, field
from typing import Optional

from rads_driver import xseries as x
from rads_driver.dynamixel_bus import BusError, BusTimeout, DynamixelBus
from rads_model.scene import Scene, load_scene

from .cli_common import UsageError

ALL_IDS = tuple(range(0, 253))
#: Scan order: the factory rate and the usual fast one first.
DEFAULT_BAUDS = (57600, 1_000_000, 115200, 9600, 2_000_000, 3_000_000, 4_000_000, 4_500_000)
BROADCAST_ABOVE = 20  # more ids than this: one broadcast ping per baud instead of single pings
LATENCY_S = 0.03      # covers a USB adapter's 16 ms latency timer


def baud_list(text: str) -> list[int]:
    """'57600,1000000' -> [57600, 1000000]; only X-series rates."""
    bauds = []
    for part in filter(None, (p.strip() for p in text.split(","))):
        try:
            baud = int(part)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{part!r} is not a baud rate") from None
        if baud not in x.BAUD_CODES:
            raise argparse.ArgumentTypeError(
                f"{baud} is not an X-series baud rate ({', '.join(str(b) for b in x.BAUD_CODES)})")
        bauds.append(baud)
    if not bauds:
        raise argparse.ArgumentTypeError(f"no baud rate in {text!r}")
    return list(dict.fromkeys(bauds))


def id_list(text: str) -> list[int]:
    """'0-252', '1,3,5-9' -> sorted ids in 0..252."""
    ids = set()
    for part in filter(None, (p.strip() for p in text.split(","))):
        low, dash, high = part.partition("-")
        try:
            first, last = int(low), int(high) if dash else int(low)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{part!r} is not an id or a range like 1-9") from None
        if not 0 <= first <= last <= 252:
            raise argparse.ArgumentTypeError(f"{part!r}: ids lie in 0..252, low to high")
        ids.update(range(first, last + 1))
    if not ids:
        raise argparse.ArgumentTypeError(f"no id in {text!r}")
    return sorted(ids)


def return_delay(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number of microseconds") from None
    if not 0 <= value <= 508:
        raise argparse.ArgumentTypeError(f"Return Delay Time lies in 0..508 us, got {value}")
    return value


@dataclass
class Found:
    """One servo as it answered: its settings read from the control table (None: unreadable)."""

    servo_id: int
    baud: int
    model: int
    firmware: int
    operating_mode: Optional[int] = None
    drive_mode: Optional[int] = None
    return_delay_us: Optional[int] = None
    min_position: Optional[int] = None
    max_position: Optional[int] = None
    torque: Optional[int] = None
    problem: str = ""


def reply_timeout_s(baud: int) -> float:
    """Request plus reply (about 30 bytes) at ``baud``, twice, plus the adapter latency."""
    return LATENCY_S + 2 * 30 * 10 / baud


def broadcast_window_s(baud: int, highest_id: int) -> float:
    """As the official SDK waits: every id's 14-byte status plus about 3 ms per id."""
    return 14 * (highest_id + 1) * 10 / baud + 0.003 * (highest_id + 1) + LATENCY_S


def _details(bus: DynamixelBus, found: Found) -> None:
    try:
        head = bus.read(found.servo_id, x.MODEL_NUMBER, 14)
        limits = bus.read(found.servo_id, x.MAX_POSITION_LIMIT, 8)
        found.torque = bus.read(found.servo_id, x.TORQUE_ENABLE, 1)[0]
    except BusError as error:
        found.problem = f"settings unreadable: {error}"
        return
    found.drive_mode, found.operating_mode = head[x.DRIVE_MODE], head[x.OPERATING_MODE]
    found.return_delay_us = head[x.RETURN_DELAY_TIME] * 2
    found.max_position, found.min_position = struct.unpack("<ii", limits)


def scan(bus: DynamixelBus, bauds: list[int], ids: list[int]) -> list[Found]:
    """Every servo with an id in ``ids`` that answers at one of ``bauds`` (the bus must be open)."""
    result = []
    for baud in bauds:
        bus.set_baud(baud)
        bus.timeout_s = reply_timeout_s(baud)
        if len(ids) > BROADCAST_ABOVE:
            answers = bus.broadcast_ping(broadcast_window_s(baud, max(ids)))
        else:
            answers = {}
            for servo_id in ids:
                try:
                    answers[servo_id] = bus.ping(servo_id)
                except BusTimeout:
                    continue
        for servo_id in sorted(set(answers) & set(ids)):
            found = Found(servo_id, baud, *answers[servo_id])
            _details(bus, found)
            result.append(found)
    return result


def _open(port: str, bauds: list[int]) -> DynamixelBus:
    bus = DynamixelBus(port, bauds[0], reply_timeout_s(bauds[0]), retries=1)
    bus.open()
    return bus


def format_table(found: list[Found]) -> str:
    lines = [f"{'id':>3}  {'baud':>7}  {'model':<20} {'firmware':>8}  {'operating mode':<32} {'limits [ticks]':>14}"]
    for f in found:
        mode = "?" if f.operating_mode is None else f"{f.operating_mode} {x.OPERATING_MODES.get(f.operating_mode, '?')}"
        limits = "?" if f.min_position is None else f"{f.min_position}..{f.max_position}"
        lines.append(f"{f.servo_id:>3}  {f.baud:>7}  {x.model_name(f.model) + f' ({f.model})':<20} {f.firmware:>8}  "
                     f"{mode:<32} {limits:>14}" + (f"  {f.problem}" if f.problem else ""))
    return "\n".join(lines)


def cmd_servo_scan(args) -> int:
    try:
        bus = _open(args.port, args.bauds)
        try:
            found = scan(bus, args.bauds, args.ids)
        finally:
            bus.close()
    except BusError as error:
        print(f"rads servo scan: error: {error}", file=sys.stderr)
        return 1
    where = f"{args.port} at {', '.join(map(str, args.bauds))} baud"
    if not found:
        print(f"no servo answered on {where}: check the servos' power (the U2D2 does not power them) and cable",
              file=sys.stderr)
        return 1
    print(format_table(found))
    print(f"{len(found)} servo(s) on {where}")
    return 0


# ---- setup ------------------------------------------------------------------------------
@dataclass
class Plan:
    """What to write to one servo so it becomes the scene servo ``name``."""

    name: str
    found: Found
    new_id: int
    new_baud: int
    writes: list[tuple[str, int, int, int]] = field(default_factory=list)  # (what, address, size, value)

    @property
    def changes(self) -> list[str]:
        text = [what for what, *_ in self.writes]
        if self.found.torque and (text or self.new_id != self.found.servo_id or self.new_baud != self.found.baud):
            text.insert(0, "torque off (the EEPROM is locked while torque is on)")
        if self.new_id != self.found.servo_id:
            text.append(f"ID {self.found.servo_id} -> {self.new_id}")
        if self.new_baud != self.found.baud:
            text.append(f"Baud Rate {self.found.baud} -> {self.new_baud}")
        return text


def _target_baud(scene: Scene, baud: Optional[int]) -> int:
    if baud is None:
        if scene.servo_bus is None or scene.servo_bus.protocol != "dynamixel":
            raise UsageError(f"{scene.name}: no DYNAMIXEL servo_bus in the scene; give --baud")
        baud = scene.servo_bus.baud
    if baud not in x.BAUD_CODES:
        raise UsageError(f"{scene.name}: servo_bus.baud {baud} is not an X-series rate "
                         f"({', '.join(str(b) for b in x.BAUD_CODES)})")
    return baud


def match(scene: Scene, found: list[Found], baud: int) -> tuple[dict[str, Found], list[str], list[Found]]:
    """(scene servo -> found servo, scene servos not found, found servos left alone)."""
    ids = {a.name: a.id for a in scene.actuators}
    assigned: dict[str, Found] = {}
    for name, servo_id in ids.items():  # already at the scene's id and baud
        hit = next((f for f in found if f.servo_id == servo_id and f.baud == baud), None)
        if hit is not None:
            assigned[name] = hit
    candidates = [f for f in found if all(f is not a for a in assigned.values())]
    for name, servo_id in ids.items():  # the scene's id at another baud
        hit = next((f for f in candidates if name not in assigned and f.servo_id == servo_id), None)
        if hit is not None:
            assigned[name] = hit
            candidates.remove(hit)
    for name in ids:  # anything else, in scene order (a new servo: id 1 at 57600)
        if name not in assigned and candidates:
            assigned[name] = candidates.pop(0)
    missing = [n for n in ids if n not in assigned]
    return assigned, missing, candidates


def plan_servo(scene: Scene, name: str, found: Found, baud: int, return_delay_us: Optional[int]) -> Plan:
    actuator = scene.actuator(name)
    low, high = x.joint_range_ticks(*scene.joint_limits_si(actuator))
    plan = Plan(name, found, actuator.id, baud)
    if found.operating_mode != x.POSITION_CONTROL:
        plan.writes.append((f"Operating Mode {found.operating_mode} -> {x.POSITION_CONTROL} (position control)",
                            x.OPERATING_MODE, 1, x.POSITION_CONTROL))
    if found.drive_mode is None or found.drive_mode & x.DRIVE_MODE_REVERSE:
        drive = (found.drive_mode or 0) & ~x.DRIVE_MODE_REVERSE
        plan.writes.append((f"Drive Mode {found.drive_mode} -> {drive} (normal direction)", x.DRIVE_MODE, 1, drive))
    if found.max_position != high:
        plan.writes.append((f"Max Position Limit {found.max_position} -> {high}", x.MAX_POSITION_LIMIT, 4, high))
    if found.min_position != low:
        plan.writes.append((f"Min Position Limit {found.min_position} -> {low}", x.MIN_POSITION_LIMIT, 4, low))
    if return_delay_us is not None and found.return_delay_us != return_delay_us // 2 * 2:
        plan.writes.append((f"Return Delay Time {found.return_delay_us} us -> {return_delay_us // 2 * 2} us",
                            x.RETURN_DELAY_TIME, 1, return_delay_us // 2))
    return plan


def apply(bus: DynamixelBus, plan: Plan) -> None:
    """Write ``plan`` at the servo's present id and baud: settings, then ID, then Baud Rate."""
    servo_id = plan.found.servo_id
    bus.set_baud(plan.found.baud)
    bus.timeout_s = reply_timeout_s(plan.found.baud)
    if plan.writes or plan.new_id != servo_id or plan.new_baud != plan.found.baud:
        bus.write(servo_id, x.TORQUE_ENABLE, b"\x00")  # the EEPROM is locked while torque is on
    for _, address, size, value in plan.writes:
        bus.write(servo_id, address, value.to_bytes(size, "little", signed=True))
    if plan.new_id != servo_id:
        bus.write(servo_id, x.ID, bytes([plan.new_id]))  # answered by the old id; the new one holds after
    if plan.new_baud != plan.found.baud:
        bus.write(plan.new_id, x.BAUD_RATE, bytes([x.BAUD_CODES[plan.new_baud]]))


def verify(bus: DynamixelBus, scene: Scene, plan: Plan) -> list[str]:
    """What differs from the plan when read back at the new id and baud."""
    bus.set_baud(plan.new_baud)
    bus.timeout_s = reply_timeout_s(plan.new_baud)
    found = Found(plan.new_id, plan.new_baud, *bus.ping(plan.new_id))
    _details(bus, found)
    if found.problem:
        return [found.problem]
    low, high = x.joint_range_ticks(*scene.joint_limits_si(scene.actuator(plan.name)))
    wrong = []
    for what, value, wanted in (("Operating Mode", found.operating_mode, x.POSITION_CONTROL),
                                ("Drive Mode bit 0", found.drive_mode & x.DRIVE_MODE_REVERSE, 0),
                                ("Min Position Limit", found.min_position, low),
                                ("Max Position Limit", found.max_position, high)):
        if value != wanted:
            wrong.append(f"{what} reads {value}, expected {wanted}")
    return wrong


def cmd_servo_setup(args) -> int:
    scene = load_scene(args.scene)
    linear = [a.name for a in scene.actuators if a.kind == "linear"]
    if linear:
        raise UsageError(f"{scene.name}: DYNAMIXEL servos drive expanding cells only, not {', '.join(linear)}")
    if not scene.actuators:
        raise UsageError(f"{scene.name}: no servos in the scene")
    baud = _target_baud(scene, args.baud)
    bauds = [baud] + [b for b in args.bauds if b != baud]
    try:
        bus = _open(args.port, bauds)
        try:
            return _setup(bus, scene, baud, bauds, args)
        finally:
            bus.close()
    except BusError as error:
        print(f"rads servo setup: error: {error}", file=sys.stderr)
        return 1


def _setup(bus: DynamixelBus, scene: Scene, baud: int, bauds: list[int], args) -> int:
    found = scan(bus, bauds, args.ids)
    if not found:
        print(f"rads servo setup: error: no servo answered on {args.port} at {', '.join(map(str, bauds))} baud: "
              f"check the servos' power and cable (rads servo scan --port {args.port})", file=sys.stderr)
        return 1
    unreadable = [f for f in found if f.problem]
    if unreadable:
        print(format_table(unreadable), file=sys.stderr)
        print("rads servo setup: error: cannot read these servos' settings; nothing written", file=sys.stderr)
        return 1
    assigned, missing, extra = match(scene, found, baud)
    plans = [plan_servo(scene, name, f, baud, args.return_delay_us) for name, f in assigned.items()]
    clash = _id_clash(plans, found)
    if clash:
        print(f"rads servo setup: error: {clash}; nothing written", file=sys.stderr)
        return 1
    print(f"{scene.name}: {len(scene.actuators)} servo(s) at {baud} baud on {args.port}")
    for plan in plans:
        changes = plan.changes
        print(f"  {plan.name:<14} id {plan.found.servo_id} at {plan.found.baud}: "
              + ("; ".join(changes) if changes else "configured, nothing to write"))
    for f in extra:
        print(f"  (left alone: id {f.servo_id} at {f.baud} baud is not needed by the scene)")
    for name in missing:
        print(f"  {name:<14} not found (id {scene.actuator(name).id}): connect it alone if it is new "
              f"(new servos all have id {x.FACTORY_ID}) and run setup again")
    todo = [p for p in plans if p.changes]
    if todo:
        if not args.yes and not _confirm(f"Write these settings to {len(todo)} servo(s)' EEPROM? [y/N] "):
            print("aborted: nothing written")
            return 1
        for plan in todo:
            apply(bus, plan)
    failed = []
    for plan in plans:
        wrong = verify(bus, scene, plan)
        failed += [f"{plan.name} (id {plan.new_id}): {w}" for w in wrong]
    if failed:
        print("rads servo setup: error: read-back differs:\n  " + "\n  ".join(failed), file=sys.stderr)
        return 1
    print(f"verified {len(plans)} servo(s) at {baud} baud" + (f"; {len(missing)} not found" if missing else ""))
    return 1 if missing else 0


def _id_clash(plans: list[Plan], found: list[Found]) -> str:
    """A new id that another servo at the same baud already has (they would both answer)."""
    moving = {id(p.found) for p in plans}
    for plan in plans:
        if plan.new_id == plan.found.servo_id:
            continue
        for other in found:
            if id(other) not in moving and other.baud in (plan.found.baud, plan.new_baud) \
                    and other.servo_id == plan.new_id:
                return (f"{plan.name}: id {plan.new_id} is taken by another servo at {other.baud} baud "
                        f"that the scene does not use; disconnect it or give it another id")
    return ""


def _confirm(prompt: str) -> bool:
    try:
        answer = input(prompt)
    except EOFError:
        return False
    return answer.strip().lower() in ("y", "yes")


def add_parser(commands) -> None:
    """Register ``rads servo scan`` and ``rads servo setup``."""
    servo = commands.add_parser("servo", help="find and set up DYNAMIXEL X-series servos",
                                description="Find DYNAMIXEL X-series servos on a serial port and set them up "
                                            "for a scene.  Exit status 0 success, 1 bus failure or servos "
                                            "missing, 2 bad input.")
    actions = servo.add_subparsers(dest="servo_command", metavar="ACTION", required=True)
    scan_parser = actions.add_parser(
        "scan", help="ping every id at every baud and list the servos",
        description="Ping every id at every baud (one broadcast ping per baud for more than "
                    f"{BROADCAST_ABOVE} ids, single pings otherwise) and print id, baud, model, firmware, "
                    "operating mode and position limits.  New X-series servos answer at 57600 baud as id 1.")
    scan_parser.add_argument("--port", required=True, help="serial port (e.g. /dev/rads_dxl, /dev/ttyUSB0)")
    scan_parser.add_argument("--bauds", type=baud_list, default=list(DEFAULT_BAUDS),
                             help="comma separated baud rates (default: all X-series rates)")
    scan_parser.add_argument("--ids", type=id_list, default=list(ALL_IDS), help="ids like 0-252 or 1,3,5-9")
    scan_parser.set_defaults(handler=cmd_servo_scan)
    setup = actions.add_parser(
        "setup", help="write a scene's ids, baud and position limits to the servos",
        description="Find the servos (any id, any baud: a factory-fresh one answers at 57600 baud as id 1), "
                    "match them to the scene's servos (by id, else in scene order) and write the scene's id, "
                    "the scene's bus baud, Operating Mode 3 (position), Drive Mode normal and Position Limits "
                    "covering the scene's joint range; then read everything back at the scene's baud.  Asks "
                    "before writing unless --yes.  Connect new servos one at a time: they share id 1.")
    setup.add_argument("--port", required=True, help="serial port")
    setup.add_argument("--scene", required=True, help="scene YAML file (its actuators and servo_bus)")
    setup.add_argument("--yes", action="store_true", help="write without asking")
    setup.add_argument("--baud", type=int, help="bus baud to set (default: the scene's servo_bus.baud)")
    setup.add_argument("--bauds", type=baud_list, default=list(DEFAULT_BAUDS),
                       help="baud rates to look for servos at (default: all X-series rates)")
    setup.add_argument("--ids", type=id_list, default=list(ALL_IDS), help="ids to look for (default 0-252)")
    setup.add_argument("--return-delay-us", type=return_delay, metavar="US",
                       help="also set Return Delay Time (0..508 us, 2 us steps; default: leave it)")
    setup.set_defaults(handler=cmd_servo_setup)
