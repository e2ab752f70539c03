"""The emulated board against the sketch's documented behaviour: a hand-made oracle of lines, then a real port.

``data/firmware_lines.csv`` holds edge-case lines and how the sketch reads
them, worked out by hand from the semantics in DESIGN.md (Arduino
``readStringUntil``, ``String.toInt()``, 16-bit ``int``, the 64-byte receive
buffer); the emulator's parser must agree with every row.
"""

from __future__ import annotations

import codecs
import csv
import math
import time

import pytest
import serial
from hypothesis import given, strategies as st

from conftest import DATA, SCENES
from rads_driver.emulators.firmware_emulator import (RX_USABLE_BYTES, FirmwareEmulator, ReceiveBuffer,
                                                     counts_to_pulse_s)
from rads_driver.emulators.sketch_parser import parse_line, to_int
from rads_driver.firmware import EXPANDING_SLOTS, PLACEHOLDER, encode_command
from rads_model.scene import load_scene

SCENE = load_scene(SCENES / "bench_3x3_firmware.yaml")
ROWS = list(csv.DictReader((DATA / "firmware_lines.csv").read_text(encoding="ascii").splitlines()))
NEWLINE = ord("\n")


def expected_parse(text: str):
    if text == "ignored":
        return None
    linear, expanding = text.split("|")
    return [int(v) for v in linear.split()], [int(v) for v in expanding.split()]


def read_one_line(buffer: ReceiveBuffer) -> tuple[bytes, str]:
    """What ``readStringUntil('\\n')`` returns when no more bytes come: (line, 'newline' | 'timeout')."""
    line = bytearray()
    while (byte := buffer.pop()) is not None:
        if byte == NEWLINE:
            return bytes(line), "newline"
        line.append(byte)
    return bytes(line), "timeout"


def test_the_oracle_covers_the_required_edge_cases():
    cases = {row["case"] for row in ROWS}
    assert len(ROWS) >= 16
    assert {"double_comma", "junk_after_E", "x_field", "decimal", "trailing_letters", "SX", "wrap_16_bit",
            "negatives", "leading_space_fields", "crlf", "fields_17", "fields_19", "empty_line",
            "long_76"} <= cases


@pytest.mark.parametrize("row", ROWS, ids=[row["case"] for row in ROWS])
def test_the_sketch_parser_reads_each_oracle_line_as_the_sketch_does(row):
    wire = codecs.escape_decode(row["wire"].encode("ascii"))[0]
    buffer = ReceiveBuffer()  # the line arrives while the board is busy in a pass, then the loop reads
    dropped = buffer.push(wire)
    assert dropped == max(0, len(wire) - 63)
    line, ends = read_one_line(buffer)
    assert ends == row["ends"]
    assert parse_line(line) == expected_parse(row["expected"]), row["why"]


@given(st.integers(-32768, 32767), st.sampled_from(["", " ", "\t ", "\r"]), st.sampled_from(["", "abc", ".9", " 7", "E"]))
def test_to_int_reads_the_leading_integer_of_any_16_bit_value(value, before, after):
    assert to_int(f"{before}{value}{after}".encode()) == value


def _bench_targets():
    """Integer targets within the bench scene's limits, in the firmware's slot order."""
    linear = [None] * 9
    expanding = [st.just(PLACEHOLDER)] * 9
    for actuator in SCENE.actuators:
        if actuator.kind == "linear":
            linear[actuator.id] = st.integers(math.ceil(actuator.min_mm), math.floor(actuator.max_mm))
        else:
            low, high = SCENE.expanding_limits_deg(actuator)
            expanding[EXPANDING_SLOTS.index(actuator.id)] = st.integers(math.ceil(low), math.floor(high))
    return st.tuples(*linear).map(list), st.tuples(*expanding).map(list)


@given(*_bench_targets())
def test_host_lines_for_the_bench_read_back_exactly_and_fit_the_receive_buffer(linear, expanding):
    line = encode_command(linear, expanding)
    assert len(line) <= RX_USABLE_BYTES
    buffer = ReceiveBuffer()
    assert buffer.push(line) == 0
    raw, ends = read_one_line(buffer)
    assert ends == "newline"
    assert parse_line(raw) == (linear, expanding)


def test_the_widest_bench_line_fills_the_buffer_exactly():
    # 2-digit mm on every stage and 3-digit angles on the 7 servos: 63 bytes with the newline (counted by hand)
    line = encode_command([20] * 9, [180 if ch is not None else PLACEHOLDER for ch in EXPANDING_SLOTS])
    assert len(line) == 63 == RX_USABLE_BYTES


# ---- through a real serial port -------------------------------------------------------------------------

class Wire:
    """The host end: a pyserial port on the emulator, with what it has read so far."""

    def __init__(self, path: str):
        self.port = serial.Serial(path, 9600, timeout=0.05)
        self.seen = b""

    def read_until(self, marker: bytes, timeout_s: float = 10.0, after: int = 0) -> int:
        """Read until ``marker`` appears at or after offset ``after``; returns the offset just past it."""
        end = time.monotonic() + timeout_s
        while (found := self.seen.find(marker, after)) < 0:
            assert time.monotonic() < end, f"no {marker!r} from the board; read {self.seen[-300:]!r}"
            self.seen += self.port.read(512)
        return found + len(marker)

    def write(self, data: bytes) -> None:
        self.port.write(data)
        self.port.flush()

    def close(self) -> None:
        self.port.close()


@pytest.fixture
def board(tmp_path):
    with FirmwareEmulator(link_path=tmp_path / "ttyACM0", reset_delay_s=0.3, linear_speed_mm_s=20.0) as emulator:
        yield emulator


@pytest.fixture
def wire(board):
    host = Wire(board.path)
    yield host
    host.close()


def started_expanding_angles(text: bytes) -> dict[int, int]:
    """Channel -> angle of the START_EXPANDING lines in ``text`` (the last one per channel)."""
    return {channel: angle for channel, angle in _expanding_starts(text)}


def channel_angles(text: bytes, channel: int) -> list[int]:
    """The angles of ``channel``'s START_EXPANDING lines in ``text``, in order."""
    return [angle for ch, angle in _expanding_starts(text) if ch == channel]


def _expanding_starts(text: bytes):
    for line in text.split(b"\r\n"):
        if line.startswith(b"START_EXPANDING,"):
            channel, angle = line[len(b"START_EXPANDING,"):].split(b",angle=")
            yield int(channel), int(angle)


def passes_between(board, t0: float, t1: float) -> int:
    return sum(t0 < end < t1 for _start, end in board.pass_log)


def test_the_board_runs_passes_from_boot_without_a_command(board, wire):
    wire.write(b"S,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,1,E\n")  # during the reset: lost
    end = wire.read_until(b"FINISH_EXPANDING,15\r\n")
    wire.read_until(b"FINISH_EXPANDING,15\r\n", after=end)  # and a second pass
    first_pass = wire.seen[:end]
    lines = first_pass.split(b"\r\n")
    assert lines[-1] == b"" and all(not line.endswith(b"\r") and b"\n" not in line for line in lines)
    expected = []
    for channel in range(9):
        expected += [f"START_LINEAR,{channel},from=0,to=0".encode(), f"FINISH_LINEAR,{channel}".encode()]
    for channel in (9, 10, 11, 12, 13, 14, 15):
        expected += [f"START_EXPANDING,{channel},angle=0".encode(), f"FINISH_EXPANDING,{channel}".encode()]
    assert lines[:-1] == expected  # the servos boot at 0 deg, the stages believed at 0 mm
    assert board.commands_accepted == 0 and board.lines_ignored == 0 and board.resets == 1
    assert board.bytes_lost_in_reset == 40
    assert board.expanding_deg == [0] * 9
    assert [c for c in board.expanding_pulse_counts if c is not None] == [150] * 7  # SERVOMIN


def test_an_accepted_line_is_followed_by_two_passes_before_the_next_is_read(board, wire):
    first = b"S,0,0,0,0,0,0,0,0,0,30,30,30,0,30,0,30,30,30,E\n"
    second = b"S,0,0,0,0,0,0,0,0,0,40,40,40,0,40,0,40,40,40,E\n"
    start = wire.read_until(b"START_LINEAR,1,")  # the board is busy in a pass
    wire.write(first)
    assert board.wait_until(lambda: board.commands_accepted == 1, 10)
    wire.write(second)  # arrives during the first of the two passes that follow
    assert board.wait_until(lambda: board.commands_accepted == 2, 10)
    (t_first, got_first), (t_second, got_second) = board.accepted
    assert got_first[1][0] == 30 and got_second[1][0] == 40
    assert passes_between(board, t_first, t_second) == 2
    assert board.lines_ignored == 0 and board.bytes_dropped == 0
    # on the wire, channel 9 pass after pass: the pass the line arrived in, two at 30 deg, then 40
    wire.read_until(b"START_EXPANDING,9,angle=40", after=start)
    assert channel_angles(wire.seen[start:], 9)[:4] == [0, 30, 30, 40]


def test_two_lines_back_to_back_overflow_the_buffer_and_the_second_is_lost(board, wire):
    first = b"S,1,2,3,4,5,6,7,8,9,10,20,30,40,50,60,70,80,90,E\n"  # 49 bytes
    second = b"S,5,5,5,5,5,5,5,5,5,5,5,5,5,5,5,5,5,5,E\n"  # 40 bytes: only its first 14 fit
    wire.read_until(b"START_LINEAR,1,")
    wire.write(first + second)
    assert board.wait_until(lambda: board.commands_accepted + board.lines_ignored == 2, 15)
    assert board.bytes_dropped == 49 + 40 - 63
    assert [values for _t, values in board.accepted] == [([1, 2, 3, 4, 5, 6, 7, 8, 9], [10, 20, 30, 40, 50, 60, 70, 80, 90])]
    (t_first, line_first), (t_rest, line_rest) = board.received_lines
    assert line_first == first[:-1]
    assert line_rest == b"S,5,5,5,5,5,5,"  # no newline: taken after the 1 s timeout, and ignored
    assert board.lines_ignored == 1
    assert passes_between(board, t_first, t_rest) == 2


def test_angles_are_not_clamped_and_map_extrapolates_the_pulse(board, wire):
    wire.read_until(b"START_LINEAR,1,")
    wire.write(b"S,0,0,0,0,0,0,0,0,0,200,-10,180,0,90,0,0,0,0,E\n")
    marker = b"START_EXPANDING,9,angle=200\r\n"
    after = wire.read_until(marker)
    done = wire.read_until(b"FINISH_EXPANDING,15\r\n", after=after)
    assert started_expanding_angles(wire.seen[after - len(marker):done]) == {9: 200, 10: -10, 11: 180, 12: 90,
                                                                             13: 0, 14: 0, 15: 0}
    counts = board.expanding_pulse_counts
    # map(a, 0, 180, 150, 600) = a * 450 / 180 + 150, truncated: 200 -> 650, -10 -> 125, 180 -> 600, 90 -> 375
    assert (counts[0], counts[1], counts[2], counts[4]) == (650, 125, 600, 375)
    assert counts_to_pulse_s(650) == pytest.approx(3.174e-3, abs=1e-6)
    assert board.expanding_deg[:3] == [200, -10, 180]


def test_a_reopen_zeroes_the_stage_belief_while_the_stage_stays_put(board, wire, tmp_path):
    wire.read_until(b"START_LINEAR,1,")
    wire.write(b"S,10,0,0,0,0,0,0,0,0,120,0,0,0,0,0,0,0,0,E\n")
    wire.read_until(b"START_LINEAR,0,from=0,to=10\r\n")
    wire.read_until(b"START_EXPANDING,9,angle=120\r\n")
    assert board.linear_mm[0] == 10 and board.physical_linear_mm[0] == pytest.approx(10.0)
    accepted_at = board.accepted[0][0]
    assert board.wait_until(lambda: any(start > accepted_at for start, _end in board.pass_log), 10)
    moving = [end - start for start, end in board.pass_log if start > accepted_at][0]
    assert moving >= 10 / 20.0  # the 10 mm move at 20 mm/s blocked the board within that pass
    wire.close()
    assert board.wait_until(lambda: not board.host_connected, 5)

    again = Wire(board.path)  # DTR: the board resets
    try:
        assert board.wait_until(lambda: board.resets == 2, 5)
        assert board.linear_mm == [0] * 9 and board.physical_linear_mm[0] == pytest.approx(10.0)
        boot = again.read_until(b"FINISH_EXPANDING,15\r\n")
        assert started_expanding_angles(again.seen[:boot]) == {ch: 0 for ch in (9, 10, 11, 12, 13, 14, 15)}
        assert b"START_LINEAR,0,from=0,to=0\r\n" in again.seen[:boot]
        again.write(b"S,15,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,E\n")
        moved = again.read_until(b"START_LINEAR,0,from=0,to=15\r\n")  # relative to the belief, not the stage
        again.read_until(b"FINISH_LINEAR,0\r\n", after=moved)
        assert board.linear_mm[0] == 15
        assert board.physical_linear_mm[0] == pytest.approx(25.0)  # 15 mm further than where it stood
    finally:
        again.close()


def test_a_64_byte_line_loses_only_its_newline_and_is_read_after_the_timeout(board, wire):
    line = b"S,10,11,12,13,14,15,16,17,18,20,30,40,100,110,120,130,140,150,E\n"
    assert len(line) == 64
    wire.read_until(b"START_LINEAR,1,")
    wire.write(line)
    assert board.wait_until(lambda: board.commands_accepted == 1, 10)
    assert board.bytes_dropped == 1
    (_t, raw), = board.received_lines
    assert raw == line[:-1]


def test_a_65_byte_line_loses_its_end_marker_and_is_ignored(board, wire):
    line = b"S,100,11,12,13,14,15,16,17,18,20,30,40,100,110,120,130,140,150,E\n"
    wire.read_until(b"START_LINEAR,1,")
    wire.write(line)
    assert board.wait_until(lambda: board.lines_ignored == 1, 10)
    assert board.bytes_dropped == 2 and board.commands_accepted == 0


def test_stop_interrupts_a_long_blocking_move(tmp_path):
    emulator = FirmwareEmulator(link_path=tmp_path / "ttyACM0", reset_delay_s=0.1, linear_speed_mm_s=1.0)
    emulator.start()
    host = Wire(emulator.path)
    try:
        host.read_until(b"START_LINEAR,1,")
        host.write(b"S,500,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,E\n")  # 500 s of blocking move
        host.read_until(b"START_LINEAR,0,from=0,to=500\r\n")
    finally:
        host.close()
        emulator.stop()
    assert not any(thread.is_alive() for thread in emulator._threads)
    assert 0 < emulator.physical_linear_mm[0] < 500
