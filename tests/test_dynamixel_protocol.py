"""DYNAMIXEL Protocol 2.0: byte-exact packets, codec invariants, and the official SDK as a second opinion."""

from __future__ import annotations

import struct
import time

import dynamixel_sdk as sdk
import pytest
from hypothesis import given, strategies as st

from rads_driver import dynamixel as dxl
from rads_driver import xseries as x
from rads_driver.dynamixel_bus import BusTimeout, DynamixelBus, StatusError
from rads_driver.emulators.dynamixel_emulator import DynamixelEmulator
from sdk_client import PatientPortHandler


def test_ping_instruction_matches_the_manual_byte_for_byte():
    # e-Manual, Protocol 2.0, Ping example: ID 1
    assert dxl.ping(1).encode() == bytes.fromhex("FF FF FD 00 01 03 00 01 19 4E")
    # ... and its status packet: model number 1030 (0x0406), firmware 0x26
    status = bytes.fromhex("FF FF FD 00 01 07 00 55 00 06 04 26 65 5D")
    assert dxl.Packet(1, dxl.STATUS, bytes([0x06, 0x04, 0x26])).encode() == status
    assert dxl.decode(status) == dxl.Packet(1, dxl.STATUS, bytes([0x06, 0x04, 0x26]), 0)


def test_read_and_sync_write_layouts():
    # Read Present Position (132, 4 bytes) from id 1: FF FF FD 00 01 07 00 02 84 00 04 00 CRC
    packet = dxl.read(1, x.PRESENT_POSITION, 4).encode()
    assert packet[:12] == bytes.fromhex("FF FF FD 00 01 07 00 02 84 00 04 00")
    sync = dxl.sync_write(x.GOAL_POSITION, 4, {1: struct.pack("<i", 150), 2: struct.pack("<i", 170)}).encode()
    assert sync[:17] == bytes.fromhex("FF FF FD 00 FE 11 00 83 74 00 04 00 01 96 00 00 00")


def test_crc_agrees_with_the_official_sdk():
    handler = sdk.Protocol2PacketHandler()
    for data in (b"", b"\xff\xff\xfd\x00\x01\x03\x00\x01", bytes(range(256))):
        assert dxl.crc16(data) == handler.updateCRC(0, list(data), len(data))


def test_byte_stuffing_inside_parameters():
    packet = dxl.write(1, 0x20, b"\xff\xff\xfd\x10").encode()
    assert b"\xff\xff\xfd\xfd\x10" in packet  # an extra FD after the header-like run
    assert dxl.decode(packet).parameters == struct.pack("<H", 0x20) + b"\xff\xff\xfd\x10"


@given(st.integers(0, dxl.BROADCAST_ID), st.sampled_from([dxl.PING, dxl.READ, dxl.WRITE, dxl.SYNC_WRITE, dxl.STATUS]),
       st.binary(max_size=64), st.integers(0, 255))
def test_encode_decode_round_trip(servo_id, instruction, parameters, error):
    packet = dxl.Packet(servo_id, instruction, parameters, error if instruction == dxl.STATUS else 0)
    assert dxl.decode(packet.encode()) == packet


@given(st.binary(max_size=40), st.binary(max_size=40), st.binary(max_size=30))
def test_reader_resynchronizes_after_any_garbage(before, after, parameters):
    packet = dxl.Packet(3, dxl.STATUS, parameters)
    reader = dxl.PacketReader()
    stream = before.replace(b"\xff\xff\xfd\x00", b"") + packet.encode() + after.replace(b"\xff\xff\xfd\x00", b"")
    for i in range(0, len(stream), 7):  # arrives in pieces
        reader.feed(stream[i:i + 7])
    assert packet in list(reader.packets())


def test_corrupt_packets_raise_clear_errors():
    good = dxl.ping(1).encode()
    with pytest.raises(dxl.CrcError, match="CRC mismatch"):
        dxl.decode(good[:-1] + bytes([good[-1] ^ 1]))
    with pytest.raises(dxl.PacketError, match="length field"):
        dxl.decode(good + b"\x00")
    with pytest.raises(dxl.PacketError, match="not a packet"):
        dxl.decode(b"\x00" * 10)


@pytest.fixture
def emulator(tmp_path):
    with DynamixelEmulator(ids=[1, 2, 3], link_path=tmp_path / "ttyDXL") as emulator:
        yield emulator


def test_official_sdk_client_agrees_with_the_emulator(emulator):
    port = PatientPortHandler(emulator.path)
    assert port.openPort() and port.setBaudRate(1_000_000)
    handler = sdk.PacketHandler(2.0)
    try:
        assert handler.ping(port, 2) == (x.XM430_W350_MODEL, sdk.COMM_SUCCESS, 0)
        assert handler.write1ByteTxRx(port, 2, x.TORQUE_ENABLE, 1) == (sdk.COMM_SUCCESS, 0)
        assert handler.write4ByteTxRx(port, 2, x.GOAL_POSITION, 2600) == (sdk.COMM_SUCCESS, 0)
        writer = sdk.GroupSyncWrite(port, handler, x.GOAL_POSITION, 4)
        assert handler.write1ByteTxRx(port, 3, x.TORQUE_ENABLE, 1)[0] == sdk.COMM_SUCCESS
        writer.addParam(3, list(struct.pack("<i", 1500)))
        assert writer.txPacket() == sdk.COMM_SUCCESS
        deadline = time.monotonic() + 3.0
        while any(handler.read1ByteTxRx(port, i, x.MOVING)[0] for i in (2, 3)):
            assert time.monotonic() < deadline, "the servos never reached their goals"
        group = sdk.GroupSyncRead(port, handler, x.PRESENT_POSITION, 4)
        for servo_id in (1, 2, 3):
            group.addParam(servo_id)
        assert group.txRxPacket() == sdk.COMM_SUCCESS
        assert [group.getData(i, x.PRESENT_POSITION, 4) for i in (1, 2, 3)] == [2048, 2600, 1500]
        # a goal beyond the table's limit is refused with the data limit error
        assert handler.write4ByteTxRx(port, 2, x.GOAL_POSITION, 5000)[1] == 6
        assert handler.ping(port, 9)[1] == sdk.COMM_RX_TIMEOUT
    finally:
        port.closePort()
    # and our bus reads the same state the SDK left behind
    bus = DynamixelBus(emulator.path)
    bus.open()
    try:
        feedback = bus.sync_read(x.FEEDBACK_ADDRESS, x.FEEDBACK_LENGTH, [1, 2, 3])
        assert [x.decode_feedback(feedback[i])[0] for i in (1, 2, 3)] == pytest.approx(
            [x.rad_from_ticks(t) for t in (2048, 2600, 1500)])
    finally:
        bus.close()


def test_bus_retries_dropped_and_corrupt_replies_and_skips_garbage(emulator):
    bus = DynamixelBus(emulator.path, timeout_s=0.02, retries=2)
    bus.open()
    try:
        emulator.drop_next_replies(1)
        assert bus.ping(1)[0] == x.XM430_W350_MODEL
        emulator.corrupt_next_replies(2)
        assert bus.read(2, x.MODEL_NUMBER, 2) == struct.pack("<H", x.XM430_W350_MODEL)
        emulator.inject_garbage(b"\x00\x13\xff\xff\xfd\x42garbage")
        assert bus.ping(3)[0] == x.XM430_W350_MODEL
        assert bus.stats.retries >= 3 and bus.stats.timeouts >= 3  # one drop, two corrupt replies
        assert bus.stats.crc_errors >= 2 and bus.stats.garbage_bytes > 0
        emulator.drop_next_replies(3)
        with pytest.raises(BusTimeout, match="servo 1: no reply within 20.0 ms"):
            bus.ping(1)  # bounded: 1 try + 2 retries
        with pytest.raises(StatusError, match="data limit error"):
            bus.write(1, x.GOAL_POSITION, struct.pack("<i", 9999))
    finally:
        bus.close()
