"""The driver core against the emulated bus: safety, rate limits, watchdog, faults, reconnect."""

from __future__ import annotations

import math
import time

import pytest

from conftest import SCENES
from rads_driver.driver import ERROR, OK, STALE, WARN, DriverConfig, ServoDriver
from rads_driver.dynamixel_backend import DynamixelBackend
from rads_driver.dynamixel_bus import DynamixelBus
from rads_driver.emulators.dynamixel_emulator import DynamixelEmulator
from rads_model.commands import CommandRejected
from rads_model.scene import load_scene

SCENE = load_scene(SCENES / "lattice_11x15_ball.yaml")
NAMES = [a.name for a in SCENE.actuators]


@pytest.fixture
def bench(tmp_path):
    emulator = DynamixelEmulator(ids=range(1, 10), link_path=tmp_path / "ttyDXL").start()
    bus = DynamixelBus(emulator.path, timeout_s=0.02, retries=2)
    driver = ServoDriver(SCENE, DynamixelBackend(SCENE, bus), DriverConfig(rate_hz=100, watchdog_s=0.3,
                                                                           reconnect_min_s=0.05))
    yield emulator, driver
    driver.backend.close()
    emulator.stop()


def settle():
    """Sync writes get no reply: give the emulator a moment to apply them."""
    time.sleep(0.05)


def run_for(driver, seconds, command=None):
    end = time.monotonic() + seconds
    state = None
    while time.monotonic() < end:
        if command:
            driver.command(*command)
        state = driver.step() or state
        time.sleep(0.01)
    return state


def test_commands_reach_the_servos_rate_limited(bench):
    emulator, driver = bench
    state = run_for(driver, 0.1)
    assert state is not None and driver.diagnostics()[0] == OK
    target = math.radians(50)  # from 0 (power-on) at the scene's 120 deg/s: about 0.42 s
    driver.command(["row0_left"], [target])
    goals = []
    for _ in range(70):
        driver.command(["row0_left"], [target])
        driver.step()
        goals.append(emulator.goal_rad(1))
        time.sleep(0.01)
    steps = [b - a for a, b in zip(goals, goals[1:])]
    assert max(steps) <= math.radians(120) * 0.03  # never more than the rate limit per (late) period
    assert goals[-1] == pytest.approx(target, abs=2e-3)
    state = run_for(driver, 0.3, (["row0_left"], [target]))
    assert state.positions[NAMES.index("row0_left")] == pytest.approx(target, abs=3e-3)
    assert state.velocities is not None and state.efforts is not None


@pytest.mark.parametrize("names, positions, kind", [
    (["row0_left"], [math.nan], "non_finite"), (["row0_left"], [math.inf], "non_finite"),
    (["nope"], [0.5], "unknown_name"), (["row0_left"], [math.radians(75)], "out_of_range"),
])
def test_bad_commands_are_never_sent(bench, names, positions, kind):
    emulator, driver = bench
    run_for(driver, 0.05)
    before = emulator.goal_rad(1)
    with pytest.raises(CommandRejected) as info:
        driver.command(names, positions)
    assert info.value.kind == kind
    run_for(driver, 0.1)
    assert emulator.goal_rad(1) == before
    assert driver.validator.rejected == {kind: 1}


def test_watchdog_hold_and_relax(bench):
    emulator, driver = bench
    run_for(driver, 0.2, (["row1_centre"], [math.radians(35)]))
    run_for(driver, 0.5)  # silence longer than the 0.3 s watchdog
    assert driver.watchdog_tripped and driver.diagnostics()[0] == WARN
    assert emulator.servos[5].table[64] == 1  # hold: torque stays on
    relaxing = ServoDriver(SCENE, driver.backend, DriverConfig(watchdog_s=0.2, watchdog_action="relax"))
    run_for(relaxing, 0.1, (["row1_centre"], [math.radians(35)]))
    run_for(relaxing, 0.4)
    settle()
    assert all(servo.table[64] == 0 for servo in emulator.servos.values())  # relax: torque off
    run_for(relaxing, 0.1, (["row1_centre"], [math.radians(34)]))
    settle()
    assert all(servo.table[64] == 1 for servo in emulator.servos.values())  # commands bring it back


def test_estop_latches_until_torque_is_enabled(bench):
    emulator, driver = bench
    run_for(driver, 0.5, (["row2_right"], [math.radians(40)]))  # from 0 (power-on) at 120 deg/s
    driver.estop()
    settle()
    assert all(servo.table[64] == 0 for servo in emulator.servos.values())
    goal = emulator.goal_rad(9)
    run_for(driver, 0.2, (["row2_right"], [math.radians(20)]))
    assert emulator.goal_rad(9) == goal and driver.diagnostics()[0] == WARN
    driver.set_torque(True)
    settle()
    assert all(servo.table[64] == 1 for servo in emulator.servos.values())
    run_for(driver, 0.3, (["row2_right"], [math.radians(20)]))
    assert emulator.goal_rad(9) < goal


def test_device_vanishing_and_coming_back(bench):
    emulator, driver = bench
    run_for(driver, 0.5, (["row0_centre"], [math.radians(40)]))  # from 0 (power-on) at 120 deg/s
    assert driver.diagnostics()[0] == OK
    held = emulator.goal_rad(2)
    assert held == pytest.approx(math.radians(40), abs=2e-3)
    emulator.vanish()
    run_for(driver, 0.3)
    level, message, values = driver.diagnostics()
    assert level == ERROR and "disconnected" in message and values["disconnects"] == "1"
    driver.command(["row0_centre"], [math.radians(25)])  # arrives while the bus is down
    emulator.reappear()
    state = run_for(driver, 0.6)  # reconnects with backoff
    assert driver.backend_connected and state is not None
    settle()
    assert emulator.goal_rad(2) == held, "a command from before the reconnect was replayed"
    run_for(driver, 0.4, (["row0_centre"], [math.radians(25)]))
    settle()
    assert emulator.goal_rad(2) == pytest.approx(math.radians(25), abs=2e-3)
    assert driver.diagnostics()[0] == OK


def test_stale_diagnostics_when_reads_fail(bench):
    emulator, driver = bench
    run_for(driver, 0.1)
    emulator.drop_next_replies(10_000)
    run_for(driver, 1.2)
    level, _message, values = driver.diagnostics()
    assert level == STALE and int(values["timeouts"]) > 0
    emulator.drop_next_replies(-emulator.drop_replies)
    run_for(driver, 0.2)
    assert driver.diagnostics()[0] in (OK, WARN)
