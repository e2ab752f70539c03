"""The authors' bench firmware protocol: host backend against the firmware emulator over a pty."""

from __future__ import annotations

import math
import time

import pytest
import serial
from hypothesis import given, strategies as st

from conftest import SCENES
from rads_driver.driver import DriverConfig, ServoDriver
from rads_driver.emulators.firmware_emulator import FirmwareEmulator
from rads_driver.firmware import (FirmwareBackend, FirmwareError, encode_command, parse_command, parse_reply,
                                  wire_time_s)
from rads_model.scene import load_scene

SCENE = load_scene(SCENES / "bench_3x3_firmware.yaml")


@given(st.lists(st.integers(-999, 999), min_size=9, max_size=9), st.lists(st.integers(0, 180), min_size=9, max_size=9))
def test_command_line_round_trip(linear, expanding):
    line = encode_command(linear, expanding)
    assert line.startswith(b"S,") and line.endswith(b",E\n")
    assert parse_command(line) == (linear, expanding)


@pytest.mark.parametrize("line", [b"X,1,2,E", b"S,1,2,3", b"S," + b"1," * 17 + b"E", b"S," + b"1," * 19 + b"E",
                                  b"S," + b"a," * 18 + b"E", b""])
def test_malformed_lines_are_ignored_like_the_firmware_does(line):
    assert parse_command(line) is None


def test_encoding_refuses_impossible_commands():
    with pytest.raises(FirmwareError, match="0..180"):
        encode_command([0] * 9, [0] * 8 + [200])
    with pytest.raises(FirmwareError, match="9 linear and 9 expanding"):
        encode_command([0] * 8, [0] * 9)


def test_reply_lines():
    assert parse_reply("START_LINEAR,3,from=0,to=12").to_mm == 12
    assert parse_reply("FINISH_EXPANDING,15").finished
    assert parse_reply("START_EXPANDING,12,angle=95").angle_deg == 95
    assert parse_reply("ACK") is None  # it never sends one


def test_a_60_byte_line_takes_about_62_ms_at_9600_baud():
    line = encode_command([10] * 9, [120] * 9)
    assert 55 <= len(line) <= 75
    assert wire_time_s(line) == pytest.approx(len(line) / 960)


@pytest.fixture
def board(tmp_path):
    with FirmwareEmulator(link_path=tmp_path / "ttyACM0", reset_delay_s=1.0) as emulator:
        yield emulator


def test_the_board_ignores_input_right_after_open_and_malformed_lines(board):
    port = serial.Serial(board.path, 9600, timeout=0.1)
    try:
        port.write(encode_command([1] * 9, [100] * 9))  # during the reset delay: lost
        time.sleep(1.3)
        assert board.commands_accepted == 0 and board.resets == 1
        port.write(b"S,1,2,3,E\n")  # malformed: silently ignored
        port.write(encode_command([0] * 9, [45] + [90] * 8))
        deadline = time.monotonic() + 5
        seen = b""
        while b"FINISH_EXPANDING,15" not in seen and time.monotonic() < deadline:
            seen += port.read(256)
        assert board.commands_accepted == 1 and board.lines_ignored == 1
        assert b"START_EXPANDING,9,angle=45" in seen and b"ACK" not in seen
    finally:
        port.close()


def test_a_flood_overflows_the_64_byte_buffer_but_the_backend_never_does(board):
    port = serial.Serial(board.path, 9600)
    time.sleep(1.2)
    for i in range(10):
        port.write(encode_command([i] * 9, [90] * 9))
    time.sleep(1.0)
    port.close()
    assert board.bytes_dropped > 0  # what an unpaced host does to the real board
    time.sleep(0.2)
    dropped = board.bytes_dropped
    backend = FirmwareBackend(SCENE, board.path)
    driver = ServoDriver(SCENE, backend, DriverConfig(rate_hz=50, watchdog_s=2.0))
    targets = {"expand_1_1": math.radians(100), "linear_0_0": 0.003, "expand_2_2": math.radians(30)}
    end = time.monotonic() + 30.0
    state, commands = None, 0

    def arrived():
        return board.expanding_deg[4] == 100 and board.linear_mm[0] == 3 and board.expanding_deg[8] == 30

    while not (arrived() and state is not None) and time.monotonic() < end:
        # commands at 50 Hz, far faster than the 15 Hz the wire can take: coalesced
        driver.command(list(targets), list(targets.values()))
        commands += 1
        state = driver.step() or state
        time.sleep(0.02)
    settle_end = time.monotonic() + 2.5  # the next pass (about 0.8 s of replies) reports the finished moves
    while time.monotonic() < settle_end:
        driver.command(list(targets), list(targets.values()))
        commands += 1
        state = driver.step() or state
        time.sleep(0.02)
    assert arrived(), (board.expanding_deg, board.linear_mm)
    assert board.bytes_dropped == dropped
    assert backend.lines_sent < commands / 3
    reported = dict(zip(state.names, state.positions))
    assert reported["expand_1_1"] == pytest.approx(math.radians(100))
    assert reported["linear_0_0"] == pytest.approx(0.003)
    assert state.velocities is None  # the firmware reports no velocity
    driver.backend.close()
