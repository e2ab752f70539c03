"""The driver core against the emulated DYNAMIXEL bus: target lifetime, rate limits, watchdog, e-stop,
reconnect, a loop that cannot die.  What reached the servos is read off the emulator's wire log."""

from __future__ import annotations

import math
import struct
import time

import pytest

from conftest import SCENES
from rads_driver import dynamixel as dxl
from rads_driver.driver import ERROR, OK, STALE, WARN, DriverConfig, ServoDriver
from rads_driver.dynamixel_backend import DynamixelBackend
from rads_driver.dynamixel_bus import BusMisconfigured, DynamixelBus
from rads_driver.emulators.dynamixel_emulator import DynamixelEmulator
from rads_model.commands import CommandRejected
from rads_model.scene import load_scene

SCENE = load_scene(SCENES / "lattice_11x15_ball.yaml")
NAMES = [a.name for a in SCENE.actuators]
IDS = {a.name: a.id for a in SCENE.actuators}
TORQUE_ENABLE, GOAL_POSITION = 64, 116  # X-series control table (e-Manual)
MAX_SPEED_RAD_S = math.radians(120)  # the scene's max_speed_deg_s
PERIOD_S = 0.01


class SteppedClock:
    """The driver's clock, advanced by the test: rate limits and the watchdog see exact periods."""

    def __init__(self):
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture
def bench(tmp_path):
    emulator = DynamixelEmulator(ids=range(1, 10), link_path=tmp_path / "ttyDXL").start()
    bus = DynamixelBus(emulator.path, timeout_s=0.02, retries=2)
    clock = SteppedClock()
    warnings = []
    driver = ServoDriver(SCENE, DynamixelBackend(SCENE, bus),
                         DriverConfig(rate_hz=100, watchdog_s=0.3, reconnect_min_s=0.05), clock=clock,
                         log_warning=warnings.append)
    driver.warnings = warnings
    yield emulator, driver, clock
    driver.backend.close()
    emulator.stop()


def full(**angles_deg) -> tuple[list[str], list[float]]:
    """A complete command: every servo at 30 deg unless given."""
    return NAMES, [math.radians(angles_deg.get(n, 30.0)) for n in NAMES]


def run(driver, clock, steps, command=None):
    state = None
    for _ in range(steps):
        if command:
            driver.command(*command)
        clock.now += PERIOD_S
        state = driver.step() or state
    return state


def wait_until(condition, timeout=2.0, what="condition"):
    end = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < end, f"timed out waiting for {what}"
        time.sleep(0.002)


def writes(emulator, since=0.0, address=None):
    """(time, address, {id: bytes}) of every write-type packet on the wire after ``since``."""
    found = []
    for t, packet in list(emulator.packet_log):
        if t < since or packet.instruction not in (dxl.WRITE, dxl.SYNC_WRITE):
            continue
        if packet.instruction == dxl.WRITE:
            at = struct.unpack_from("<H", packet.parameters)[0]
            data = {packet.servo_id: packet.parameters[2:]}
        else:
            at, length = struct.unpack_from("<HH", packet.parameters)
            body = packet.parameters[4:]
            data = {body[i]: body[i + 1:i + 1 + length] for i in range(0, len(body), length + 1)}
        if address is None or at == address:
            found.append((t, at, data))
    return found


def goal_deg(data: bytes) -> float:
    return math.degrees((struct.unpack("<i", data)[0] - 2048) * 2 * math.pi / 4096)


def last_wire_time(emulator) -> float:
    return emulator.packet_log[-1][0]


def test_nothing_is_written_on_connect_and_nothing_moves_before_a_complete_command(bench):
    emulator, driver, clock = bench
    state = run(driver, clock, 10)
    assert state is not None and driver.diagnostics()[0] == OK
    assert writes(emulator) == [], "the driver wrote to the servos before any command"
    with pytest.raises(CommandRejected) as info:
        driver.command(["row0_left"], [math.radians(40)])  # one joint: no command for the other eight
    assert info.value.kind == "incomplete" and "row0_centre" in str(info.value)
    assert driver.command([], []) is False  # an empty message is no command
    run(driver, clock, 10)
    wait_until(lambda: len(emulator.packet_log) > 20, what="more traffic")
    assert writes(emulator) == []
    run(driver, clock, 5, full(row0_left=40))
    wait_until(lambda: writes(emulator, address=TORQUE_ENABLE), what="torque on")
    goal_writes = writes(emulator, address=GOAL_POSITION)
    torque_writes = writes(emulator, address=TORQUE_ENABLE)
    assert goal_writes[0][0] <= torque_writes[0][0], "torque came on before a goal near the servos was set"
    assert set(goal_writes[0][2]) == set(IDS.values())


def test_partial_commands_merge_into_a_complete_one_at_the_rate_limit(bench):
    emulator, driver, clock = bench
    run(driver, clock, 3)
    run(driver, clock, 40, full())  # from 0 (power-on) toward 30 deg at 120 deg/s: 0.25 s
    start = last_wire_time(emulator)
    run(driver, clock, 40, (["row0_left"], [math.radians(50)]))  # now a partial command merges
    wait_until(lambda: abs(emulator.goal_rad(1) - math.radians(50)) < 2e-3, what="row0_left at 50 deg")
    goals = [goal_deg(d[1]) for _t, _a, d in writes(emulator, since=start, address=GOAL_POSITION) if 1 in d]
    steps = [b - a for a, b in zip(goals, goals[1:])]
    tick_deg = 360 / 4096
    assert max(steps) <= math.degrees(MAX_SPEED_RAD_S) * PERIOD_S + tick_deg  # never faster than the limit
    assert len(goals) >= 20 / (math.degrees(MAX_SPEED_RAD_S) * PERIOD_S)  # so 20 deg took that many steps
    assert emulator.goal_rad(2) == pytest.approx(math.radians(30), abs=2e-3)  # the others keep theirs


@pytest.mark.parametrize("names, positions, kind", [
    (["row0_left"], [math.nan], "non_finite"), (["row0_left"], [math.inf], "non_finite"),
    (["nope"], [0.5], "unknown_name"), (["row0_left"], [math.radians(75)], "out_of_range"),
])
def test_bad_commands_are_never_sent(bench, names, positions, kind):
    emulator, driver, clock = bench
    run(driver, clock, 30, full())
    wait_until(lambda: abs(emulator.goal_rad(1) - math.radians(30)) < 2e-3, what="the first goal")
    before = emulator.goal_rad(1)
    with pytest.raises(CommandRejected) as info:
        driver.command(names, positions)
    assert info.value.kind == kind
    run(driver, clock, 10)
    assert emulator.goal_rad(1) == before
    assert driver.validator.rejected == {kind: 1}


def test_an_empty_command_does_not_feed_the_watchdog(bench):
    emulator, driver, clock = bench
    run(driver, clock, 5, full())
    for _ in range(40):  # 0.4 s of empty messages: longer than the 0.3 s watchdog
        driver.command([], [])
        run(driver, clock, 1)
    assert driver.watchdog_tripped and driver.empty_commands == 40


def test_watchdog_hold_clears_the_targets(bench):
    emulator, driver, clock = bench
    run(driver, clock, 30, full(row1_centre=35))
    run(driver, clock, 31)  # silence longer than the 0.3 s watchdog
    assert driver.watchdog_tripped and driver.diagnostics()[0] == WARN
    tripped = last_wire_time(emulator)
    run(driver, clock, 20)
    assert writes(emulator, since=tripped) == []  # hold: nothing written, torque stays on
    assert emulator.servos[5].table[TORQUE_ENABLE] == 1
    with pytest.raises(CommandRejected, match="after watchdog"):
        driver.command(["row1_centre"], [math.radians(20)])
    run(driver, clock, 10, full(row1_centre=34))
    wait_until(lambda: abs(emulator.goal_rad(5) - math.radians(34)) < 2e-3, what="the new goal")
    assert driver.diagnostics()[0] == OK


def test_watchdog_relax_turns_torque_off_and_a_fresh_command_brings_it_back(bench):
    emulator, driver, _clock = bench
    clock = SteppedClock()
    relaxing = ServoDriver(SCENE, driver.backend, DriverConfig(watchdog_s=0.2, watchdog_action="relax"),
                           clock=clock)
    run(relaxing, clock, 30, full(row1_centre=35))
    run(relaxing, clock, 21)
    wait_until(lambda: all(s.table[TORQUE_ENABLE] == 0 for s in emulator.servos.values()), what="torque off")
    relaxed = last_wire_time(emulator)
    run(relaxing, clock, 10)
    assert writes(emulator, since=relaxed) == []
    run(relaxing, clock, 5, full(row1_centre=34))
    wait_until(lambda: all(s.table[TORQUE_ENABLE] == 1 for s in emulator.servos.values()), what="torque on")
    first_goal = writes(emulator, since=relaxed, address=GOAL_POSITION)[0]
    present = math.degrees(emulator.present_rad(5))
    assert goal_deg(first_goal[2][5]) == pytest.approx(present, abs=2.0)  # resumes from where it relaxed to


def test_estop_latches_and_no_old_target_is_sent_after_it(bench):
    emulator, driver, clock = bench
    run(driver, clock, 50, full(row2_right=40))
    stopped = time.monotonic()
    driver.estop()
    wait_until(lambda: all(s.table[TORQUE_ENABLE] == 0 for s in emulator.servos.values()), what="torque off")
    with pytest.raises(CommandRejected, match="e-stop active"):
        driver.command(["row2_right"], [math.radians(20)])
    run(driver, clock, 20)
    assert driver.diagnostics()[0] == WARN and "torque off" in driver.diagnostics()[1]
    after = [w for w in writes(emulator, since=stopped)]
    assert [w[1] for w in after] == [TORQUE_ENABLE] and set(after[0][2].values()) == {b"\x00"}
    driver.set_torque(True)  # releases the e-stop, but nothing moves yet
    run(driver, clock, 20)
    assert [w[1] for w in writes(emulator, since=stopped)] == [TORQUE_ENABLE]
    run(driver, clock, 30, full(row2_right=20))
    wait_until(lambda: abs(emulator.goal_rad(9) - math.radians(20)) < 2e-3, what="the new goal")
    assert all(s.table[TORQUE_ENABLE] == 1 for s in emulator.servos.values())


def test_no_target_from_before_a_device_loss_is_ever_sent(bench):
    """Commands stop, the device is lost and comes back, then an empty command and a one-joint command."""
    emulator, driver, clock = bench
    run(driver, clock, 50, full(row0_centre=40))
    wait_until(lambda: abs(emulator.goal_rad(2) - math.radians(40)) < 2e-3, what="40 deg")
    emulator.vanish()
    run(driver, clock, 10)
    level, message, values = driver.diagnostics()
    assert level == ERROR and "disconnected" in message and values["disconnects"] == "1"
    emulator.reappear()
    for _ in range(200):  # reconnects with backoff (real time: the bus opens the new pty)
        run(driver, clock, 1)
        if driver.backend_connected:
            break
        time.sleep(0.005)
    assert driver.backend_connected
    back = time.monotonic()
    driver.command([], [])
    with pytest.raises(CommandRejected, match="after reconnect"):
        driver.command(["row0_centre"], [math.radians(40)])
    run(driver, clock, 30)
    assert writes(emulator, since=back) == [], "a target from before the loss was sent"
    run(driver, clock, 30, full(row0_centre=25))
    wait_until(lambda: abs(emulator.goal_rad(2) - math.radians(25)) < 2e-3, what="the fresh goal")
    assert driver.diagnostics()[0] == OK


def test_stale_exactly_after_the_threshold_without_reads(bench):
    emulator, driver, clock = bench
    run(driver, clock, 3)
    last_read = clock.now
    emulator.drop_next_replies(10_000)
    clock.now = last_read + 0.99  # reads fail now (real timeouts), the driver's clock says 0.99 s
    assert driver.step() is None
    assert driver.diagnostics()[0] == OK
    clock.now = last_read + 1.01
    level, _message, values = driver.diagnostics()
    assert level == STALE and int(values["timeouts"]) > 0
    emulator.drop_next_replies(-emulator.drop_replies)
    run(driver, clock, 3)
    assert driver.diagnostics()[0] == OK


def test_an_unexpected_exception_in_a_step_is_counted_and_the_loop_goes_on(bench):
    emulator, driver, clock = bench
    run(driver, clock, 3)
    backend = driver.backend
    real_read = backend.read_state
    failures = iter([ZeroDivisionError("injected"), KeyError("injected")])

    def flaky_read():
        error = next(failures, None)
        if error is not None:
            raise error
        return real_read()

    backend.read_state = flaky_read
    assert driver.step() is None and driver.step() is None
    assert driver.step_errors == 2 and "ZeroDivisionError" in driver.warnings[0]
    run(driver, clock, 30, full(row1_left=33))
    wait_until(lambda: abs(emulator.goal_rad(4) - math.radians(33)) < 2e-3, what="a goal after the faults")
    assert driver.diagnostics()[2]["step_errors"] == "2"


def test_a_misconfiguration_stops_the_connection_attempts(bench):
    emulator, driver, clock = bench
    backend = driver.backend
    attempts = []

    def misconfigured():
        attempts.append(clock.now)
        raise BusMisconfigured("servo row0_left (id 1): Operating Mode 1 (velocity), expected 3 (position)")

    backend.connect = misconfigured
    for _ in range(50):
        clock.now += 1.0  # far past any backoff
        driver.step()
    assert len(attempts) == 1
    level, message, _values = driver.diagnostics()
    assert level == ERROR and message.startswith("refusing to run: servo row0_left (id 1)")
    assert writes(emulator) == []


def test_a_hardware_alert_is_a_warning_with_the_data_still_used_and_reboot_clears_it(bench):
    emulator, driver, clock = bench
    run(driver, clock, 30, full(row1_centre=35))
    emulator.set_hardware_error(5, 0x04)  # Hardware Error Status bit 2: overheating (e-Manual, address 70)
    state = None
    for _ in range(200):
        clock.now += 0.1  # the backend reads address 70 at most once a second of its clock
        state = driver.step() or state
        if driver.alerts():
            break
    level, message, values = driver.diagnostics()
    assert level == WARN and "row1_centre" in message and "overheat" in message.lower(), message
    assert state is not None and len(state.positions) == 9  # the bus is not STALE: data still used
    state = run(driver, clock, 5)
    assert state is not None and driver.diagnostics()[0] == WARN
    rebooted = time.monotonic()
    driver.reboot()
    assert emulator.servos[5].table[70] == 0
    run(driver, clock, 20)
    assert driver.alerts() == {} and driver.diagnostics()[0] == OK
    assert writes(emulator, since=rebooted) == [], "targets from before the reboot were sent again"
    with pytest.raises(CommandRejected, match="after reboot"):
        driver.command(["row1_centre"], [math.radians(30)])
