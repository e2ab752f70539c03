"""The authors' bench firmware, host side: the backend and the driver against the emulated board over a pty.

What the host sent is read off the emulator's log of the bytes that left the host's port
(``host_writes``) and of the lines the board accepted, so the assertions are on the wire.
"""

from __future__ import annotations

import math
import time

import pytest
import serial

from conftest import SCENES
from rads_driver.driver import OK, WARN, DriverConfig, ServoDriver
from rads_driver.emulators.firmware_emulator import FirmwareEmulator
from rads_driver.firmware import FirmwareBackend, FirmwareError, encode_command, parse_reply, wire_time_s
from rads_model.commands import CommandRejected
from rads_model.scene import load_scene

SCENE = load_scene(SCENES / "bench_3x3_firmware.yaml")
NAMES = [a.name for a in SCENE.actuators]
RESET_S = 0.5  # the emulated board's reset; the backend waits the same before its first line


def test_encoding_refuses_impossible_commands():
    with pytest.raises(FirmwareError, match="0..180"):
        encode_command([0] * 9, [0] * 8 + [200])
    with pytest.raises(FirmwareError, match="9 linear and 9 expanding"):
        encode_command([0] * 8, [0] * 9)
    with pytest.raises(FirmwareError, match="63-byte receive buffer"):
        encode_command([100] * 9, [180] * 9)  # 72 bytes: the board would lose the end of the line


def test_a_scene_whose_lines_cannot_fit_the_board_is_refused():
    text = (SCENES / "bench_3x3_firmware.yaml").read_text().replace("max_mm: 20.0", "max_mm: 150.0")
    from rads_model.scene import parse_scene

    with pytest.raises(FirmwareError, match="receive buffer"):
        FirmwareBackend(parse_scene(text), "/dev/null")


def test_reply_lines():
    assert parse_reply("START_LINEAR,3,from=0,to=12").to_mm == 12
    assert parse_reply("FINISH_EXPANDING,15\r").finished  # the board ends lines with CRLF
    assert parse_reply("START_EXPANDING,12,angle=95").angle_deg == 95
    assert parse_reply("ACK") is None  # it never sends one


def test_a_60_byte_line_takes_about_62_ms_at_9600_baud():
    line = encode_command([10] * 9, [120, 120, 120, 0, 120, 0, 120, 120, 120])
    assert 55 <= len(line) <= 63
    assert wire_time_s(line) == pytest.approx(len(line) / 960)


@pytest.fixture
def board(tmp_path):
    with FirmwareEmulator(link_path=tmp_path / "ttyACM0", reset_delay_s=RESET_S, linear_speed_mm_s=20.0) as emulator:
        yield emulator


@pytest.fixture
def driver(board):
    backend = FirmwareBackend(SCENE, board.path, reset_delay_s=RESET_S)
    warnings = []
    servo_driver = ServoDriver(SCENE, backend, DriverConfig(rate_hz=50, watchdog_s=5.0, reconnect_min_s=0.05),
                               log_warning=warnings.append)
    yield servo_driver
    backend.close()
    assert warnings == []


def full(linear_mm=5.0, expanding_deg=60.0, **overrides):
    values = {n: (linear_mm * 1e-3 if n.startswith("linear") else math.radians(expanding_deg)) for n in NAMES}
    values.update(overrides)
    return list(values), list(values.values())


def run(driver, seconds, command=None):
    end, state = time.monotonic() + seconds, None
    while time.monotonic() < end:
        if command:
            driver.command(*command)
        state = driver.step() or state
        time.sleep(0.02)
    return state


def run_until(driver, condition, timeout, what, command=None):
    end, state = time.monotonic() + timeout, None
    while not condition(state):
        assert time.monotonic() < end, f"timed out waiting for {what}"
        if command:
            driver.command(*command)
        state = driver.step() or state
        time.sleep(0.02)
    return state


def positions(state) -> dict[str, float]:
    return dict(zip(state.names, state.positions))


def test_nothing_is_sent_on_open_and_stage_positions_are_unknown_until_acknowledged(board, driver):
    state = run_until(driver, lambda s: s is not None and math.isfinite(positions(s)["expand_1_1"]), 5 * RESET_S + 5,
                      "the boot pass")
    run(driver, RESET_S + 1.0)  # well past the reset: the old backend sent a stored line here
    assert board.host_writes == [], "the host sent a line nobody commanded"
    state = run(driver, 0.1)
    assert positions(state)["expand_1_1"] == 0.0  # the board drives its servos to 0 deg at boot
    assert all(math.isnan(positions(state)[n]) for n in NAMES if n.startswith("linear"))
    level, message, values = driver.diagnostics()
    assert level == WARN and "homing needed" in message and values["homing_needed"] == "True"
    with pytest.raises(CommandRejected, match="incomplete|every joint"):
        driver.command(["linear_0_0"], [0.003])
    state = run_until(driver, lambda s: s and positions(s)["linear_2_2"] == pytest.approx(0.005), 30,
                      "the stages acknowledging 5 mm", full(linear_mm=5.0))
    assert all(v == pytest.approx(0.005) for n, v in positions(state).items() if n.startswith("linear"))
    assert driver.diagnostics()[0] == OK and not driver.backend.homing_needed
    assert board.physical_linear_mm[0] == pytest.approx(5.0)


def test_no_line_from_before_a_device_loss_is_replayed(board, driver):
    run_until(driver, lambda _s: board.linear_mm[8] == 3, 30, "the first command", full(linear_mm=3.0))
    lines_before = len(board.host_writes)
    board.device.vanish()
    run_until(driver, lambda _s: not driver.backend_connected, 5, "the loss")
    board.device.reappear()
    run_until(driver, lambda _s: driver.backend_connected and board.resets == 2, 10, "the reopen")
    driver.command([], [])
    with pytest.raises(CommandRejected, match="after reconnect"):
        driver.command(["linear_0_0"], [0.003])
    run(driver, RESET_S + 1.5)
    assert len(board.host_writes) == lines_before, "a stored line was sent again after the reopen"
    assert board.linear_mm == [0] * 9  # the board's belief was zeroed by the reset; nothing moved it
    assert board.physical_linear_mm[0] == pytest.approx(3.0)  # the stage stays where it stood
    assert driver.diagnostics()[0] == WARN and driver.backend.homing_needed


def test_estop_sends_nothing_after_the_call_returns(board, driver):
    targets = [full(linear_mm=float(k % 4), expanding_deg=40.0 + 5 * (k % 20)) for k in range(200)]
    run_until(driver, lambda _s: board.commands_accepted >= 1, 30, "a first accepted line", targets[0])
    for command in targets[1:60]:  # 50 Hz of changing commands: the backend always has a line queued
        driver.command(*command)
        driver.step()
        time.sleep(0.02)
    driver.estop()
    returned = time.monotonic()
    writes_then = len(board.host_writes)
    for command in targets[60:]:
        with pytest.raises(CommandRejected):
            driver.command(*command)
        driver.step()
        time.sleep(0.01)
    assert [t for t, _data in board.host_writes if t > returned + 0.005] == []
    assert len(board.host_writes) == writes_then
    last_wire_end = board.host_writes[-1][0] + wire_time_s(encode_command([0] * 9, [0] * 9))
    assert all(t <= last_wire_end + 1.5 for t, _line in board.accepted)  # only what was already on the wire
    level, message, values = driver.diagnostics()
    assert level == WARN and "no torque control: sending stopped" in message
    assert values["torque_control"] == "False"
    driver.set_torque(True)
    run(driver, 0.5)
    assert len(board.host_writes) == writes_then  # the release alone sends nothing
    run_until(driver, lambda _s: board.expanding_deg[4] == 33, 20, "a fresh command", full(expanding_deg=33.0))


def test_a_flood_overflows_the_receive_buffer_but_the_backend_never_does(board):
    port = serial.Serial(board.path, 9600)
    board.wait_until(lambda: board.passes >= 1, 10)
    flood = b"".join(encode_command([i] * 9, [90] * 9) for i in range(10))
    port.write(flood)
    port.flush()
    time.sleep(wire_time_s(flood) + 0.3)  # every byte has reached the board at 9600 baud
    port.close()
    assert board.bytes_dropped > 0
    assert board.wait_until(lambda: not board.host_connected, 5)  # so the next open resets the board
    dropped = board.bytes_dropped  # what an unpaced host does to the real board
    backend = FirmwareBackend(SCENE, board.path, reset_delay_s=RESET_S)
    driver = ServoDriver(SCENE, backend, DriverConfig(rate_hz=50, watchdog_s=2.0))
    command = full(linear_mm=3.0, expanding_deg=30.0, expand_1_1=math.radians(100))
    commands = 0

    def arrived(state):
        return (state is not None and board.expanding_deg[4] == 100 and board.linear_mm[0] == 3
                and positions(state)["expand_1_1"] == pytest.approx(math.radians(100))
                and positions(state)["linear_0_0"] == pytest.approx(0.003))

    end = time.monotonic() + 30.0
    state = None
    while not arrived(state) and time.monotonic() < end:
        driver.command(*command)  # at 50 Hz, far faster than the 15 lines/s the wire takes: coalesced
        commands += 1
        state = driver.step() or state
        time.sleep(0.02)
    assert arrived(state), (board.expanding_deg, board.linear_mm)
    assert board.bytes_dropped == dropped
    assert backend.lines_sent < commands / 3
    assert state.velocities is None  # the firmware reports no velocity
    backend.close()
