"""The X-series emulator behaves like the hardware, judged by the official SDK and the e-Manual.

The control table below is copied from the ROBOTIS e-Manual (XM430-W350,
Protocol 2.0 control table), not imported from the code under test.
"""

from __future__ import annotations

import struct
import time

import dynamixel_sdk as sdk
import pytest

from rads_driver import dynamixel as dxl
from rads_driver.dynamixel_bus import DynamixelBus
from rads_driver.emulators.dynamixel_emulator import DynamixelEmulator, ServoConfig
from sdk_client import PatientPortHandler

# e-Manual XM430-W350 control table: address, size [byte], name, access, initial value (None: varies).
EMANUAL_TABLE = [
    (0, 2, "Model Number", "R", 1020), (2, 4, "Model Information", "R", None), (6, 1, "Firmware Version", "R", None),
    (7, 1, "ID", "RW", 1), (8, 1, "Baud Rate", "RW", 1), (9, 1, "Return Delay Time", "RW", 250),
    (10, 1, "Drive Mode", "RW", 0), (11, 1, "Operating Mode", "RW", 3), (12, 1, "Secondary(Shadow) ID", "RW", 255),
    (13, 1, "Protocol Type", "RW", 2), (20, 4, "Homing Offset", "RW", 0), (24, 4, "Moving Threshold", "RW", 10),
    (31, 1, "Temperature Limit", "RW", 80), (32, 2, "Max Voltage Limit", "RW", 160),
    (34, 2, "Min Voltage Limit", "RW", 95), (36, 2, "PWM Limit", "RW", 885), (38, 2, "Current Limit", "RW", 1193),
    (44, 4, "Velocity Limit", "RW", 200), (48, 4, "Max Position Limit", "RW", 4095),
    (52, 4, "Min Position Limit", "RW", 0), (63, 1, "Shutdown", "RW", 52),
    (64, 1, "Torque Enable", "RW", 0), (65, 1, "LED", "RW", 0), (68, 1, "Status Return Level", "RW", 2),
    (69, 1, "Registered Instruction", "R", 0), (70, 1, "Hardware Error Status", "R", 0),
    (76, 2, "Velocity I Gain", "RW", 1920), (78, 2, "Velocity P Gain", "RW", 100),
    (80, 2, "Position D Gain", "RW", 0), (82, 2, "Position I Gain", "RW", 0), (84, 2, "Position P Gain", "RW", 800),
    (88, 2, "Feedforward 2nd Gain", "RW", 0), (90, 2, "Feedforward 1st Gain", "RW", 0),
    (98, 1, "Bus Watchdog", "RW", 0), (100, 2, "Goal PWM", "RW", None), (102, 2, "Goal Current", "RW", None),
    (104, 4, "Goal Velocity", "RW", None), (108, 4, "Profile Acceleration", "RW", 0),
    (112, 4, "Profile Velocity", "RW", 0), (116, 4, "Goal Position", "RW", None), (120, 2, "Realtime Tick", "R", None),
    (122, 1, "Moving", "R", 0), (123, 1, "Moving Status", "R", 0), (124, 2, "Present PWM", "R", None),
    (126, 2, "Present Current", "R", None), (128, 4, "Present Velocity", "R", None),
    (132, 4, "Present Position", "R", None), (136, 4, "Velocity Trajectory", "R", None),
    (140, 4, "Position Trajectory", "R", None), (144, 2, "Present Input Voltage", "R", None),
    (146, 1, "Present Temperature", "R", None),
]
EEPROM_END = 64  # addresses below are the EEPROM area, locked while torque is on
# e-Manual: Baud Rate (8) values; Protocol 2.0 status error numbers; X-series model numbers.
BAUD_CODE = {9600: 0, 57600: 1, 115200: 2, 1_000_000: 3, 2_000_000: 4, 3_000_000: 5, 4_000_000: 6, 4_500_000: 7}
INSTRUCTION_ERROR, DATA_RANGE_ERROR, DATA_LENGTH_ERROR, DATA_LIMIT_ERROR, ACCESS_ERROR = 2, 4, 5, 6, 7
XM430_W350, XM430_W210 = 1020, 1030
TORQUE_ENABLE, GOAL_POSITION, MOVING, PRESENT_POSITION, HARDWARE_ERROR_STATUS = 64, 116, 122, 132, 70


class Sdk:
    """The official client on one port."""

    def __init__(self, path: str, baud: int = 1_000_000):
        self.port = PatientPortHandler(path)
        assert self.port.openPort() and self.port.setBaudRate(baud)
        self.handler = sdk.PacketHandler(2.0)

    def read(self, servo_id: int, address: int, size: int):
        data, result, error = self.handler.readTxRx(self.port, servo_id, address, size)
        assert result == sdk.COMM_SUCCESS, self.handler.getTxRxResult(result)
        return int.from_bytes(bytes(data), "little"), error

    def write(self, servo_id: int, address: int, size: int, value: int) -> int:
        """The status error number of a write (0: done)."""
        result, error = self.handler.writeTxRx(self.port, servo_id, address, size, list(value.to_bytes(size, "little")))
        assert result == sdk.COMM_SUCCESS, self.handler.getTxRxResult(result)
        return error

    def close(self):
        self.port.closePort()


@pytest.fixture
def emulator(tmp_path):
    with DynamixelEmulator(ids=[1, 2, 3], link_path=tmp_path / "ttyDXL") as emulator:
        yield emulator


@pytest.fixture
def client(emulator):
    client = Sdk(emulator.path)
    yield client
    client.close()


def test_initial_values_and_model_match_the_manual(tmp_path):
    with DynamixelEmulator(servos=[ServoConfig.factory_fresh()], link_path=tmp_path / "tty") as emulator:
        client = Sdk(emulator.path, 57600)  # as shipped: 57600 baud, id 1
        try:
            assert client.handler.ping(client.port, 1)[:2] == (XM430_W350, sdk.COMM_SUCCESS)
            for address, size, name, _, initial in EMANUAL_TABLE:
                if initial is not None:
                    assert client.read(1, address, size) == (initial, 0), name
        finally:
            client.close()


def test_writes_follow_the_access_rules_of_the_manual(emulator, client):
    # torque off: every RW item takes its own value back, every R item refuses with Access Error
    for address, size, name, access, _ in EMANUAL_TABLE:
        value, _ = client.read(2, address, size)
        assert client.write(2, address, size, value) == (0 if access == "RW" else ACCESS_ERROR), name
    # torque on: the EEPROM area is locked, RAM stays writable
    assert client.write(2, TORQUE_ENABLE, 1, 1) == 0
    for address, size, name, access, _ in EMANUAL_TABLE:
        value, _ = client.read(2, address, size)
        expected = ACCESS_ERROR if access == "R" or address < EEPROM_END else 0
        assert client.write(2, address, size, value) == expected, f"{name} with torque on"
    assert client.write(2, 14, 1, 0) == ACCESS_ERROR  # reserved: not in the table
    assert client.write(2, 200, 1, 0) == ACCESS_ERROR  # beyond the modelled table
    assert client.write(2, GOAL_POSITION, 2, 2048) == DATA_LENGTH_ERROR  # half of a 4-byte item
    assert client.write(2, TORQUE_ENABLE, 1, 0) == 0
    assert client.write(2, 11, 1, 2) == DATA_RANGE_ERROR  # operating mode 2 does not exist
    assert client.write(2, 7, 1, 253) == DATA_RANGE_ERROR  # ids end at 252
    assert client.write(2, 52, 4, 2048) == 0 and client.write(2, 48, 4, 2731) == 0  # narrower limits
    assert client.write(2, GOAL_POSITION, 4, 3000) == DATA_LIMIT_ERROR
    assert client.write(2, GOAL_POSITION, 4, 2500) == 0


def test_id_and_baud_change_after_the_status_reply(emulator, client):
    assert client.write(3, 7, 1, 9) == 0  # answered by id 3 ...
    assert client.handler.ping(client.port, 9)[1] == sdk.COMM_SUCCESS  # ... then it is id 9
    assert client.handler.ping(client.port, 3)[1] == sdk.COMM_RX_TIMEOUT
    assert client.write(9, 8, 1, BAUD_CODE[57600]) == 0  # answered at 1 Mbaud
    assert client.handler.ping(client.port, 9)[1] == sdk.COMM_RX_TIMEOUT  # the servo listens at 57600 now
    assert client.handler.ping(client.port, 1)[1] == sdk.COMM_SUCCESS  # the others did not change
    assert client.port.setBaudRate(57600)
    assert client.handler.ping(client.port, 9)[:2] == (XM430_W350, sdk.COMM_SUCCESS)
    assert client.handler.ping(client.port, 1)[1] == sdk.COMM_RX_TIMEOUT
    assert client.read(9, 8, 1) == (BAUD_CODE[57600], 0)


def test_bulk_read_and_bulk_write_agree_with_the_sdk(emulator, client):
    writer = sdk.GroupBulkWrite(client.port, client.handler)
    assert writer.addParam(1, 65, 1, [1])  # LED on
    assert writer.addParam(3, GOAL_POSITION, 4, list(struct.pack("<i", 1500)))
    assert writer.txPacket() == sdk.COMM_SUCCESS
    reader = sdk.GroupBulkRead(client.port, client.handler)
    assert reader.addParam(1, 65, 1) and reader.addParam(2, 0, 2) and reader.addParam(3, GOAL_POSITION, 4)
    assert reader.txRxPacket() == sdk.COMM_SUCCESS
    assert reader.getData(1, 65, 1) == 1
    assert reader.getData(2, 0, 2) == XM430_W350
    assert reader.getData(3, GOAL_POSITION, 4) == 1500
    # our bus reads the same through its own Bulk Read
    client.close()
    bus = DynamixelBus(emulator.path)
    bus.open()
    try:
        assert bus.bulk_read([(3, GOAL_POSITION, 4), (1, 65, 1)]) == {3: struct.pack("<i", 1500), 1: b"\x01"}
        bus.bulk_write([(2, 65, b"\x01"), (1, 65, b"\x00")])
        assert bus.bulk_read([(1, 65, 1), (2, 65, 1)]) == {1: b"\x00", 2: b"\x01"}
    finally:
        bus.close()
    client.port.openPort()


def test_sync_read_and_broadcast_ping_agree_with_the_sdk(emulator, client):
    group = sdk.GroupSyncRead(client.port, client.handler, 0, 2)
    for servo_id in (3, 1, 2):
        group.addParam(servo_id)
    assert group.txRxPacket() == sdk.COMM_SUCCESS
    assert [group.getData(i, 0, 2) for i in (1, 2, 3)] == [XM430_W350] * 3
    found, result = client.handler.broadcastPing(client.port)
    assert result == sdk.COMM_SUCCESS
    assert {i: model for i, (model, _) in found.items()} == {1: XM430_W350, 2: XM430_W350, 3: XM430_W350}


def test_reboot_turns_torque_off_clears_the_error_and_is_silent_for_a_while(emulator, client):
    assert client.write(1, TORQUE_ENABLE, 1, 1) == 0
    assert client.write(1, GOAL_POSITION, 4, 2300) == 0
    deadline = time.monotonic() + 3.0
    while client.read(1, MOVING, 1)[0]:
        assert time.monotonic() < deadline, "servo 1 never reached its goal"
    # overload is among Shutdown's (63) default bits: torque goes off and stays off until a reboot
    emulator.set_hardware_error(1, 1 << 5)
    assert client.read(1, TORQUE_ENABLE, 1) == (0, 0x80)  # torque off; the alert bit in the status
    assert client.write(1, TORQUE_ENABLE, 1, 1) == 0x80 and client.read(1, TORQUE_ENABLE, 1)[0] == 0
    assert client.handler.reboot(client.port, 1) == (sdk.COMM_SUCCESS, 0x80)  # answered, then reboots
    assert client.handler.ping(client.port, 1)[1] == sdk.COMM_RX_TIMEOUT  # restarting
    deadline = time.monotonic() + 3.0
    while client.handler.ping(client.port, 1)[1] != sdk.COMM_SUCCESS:
        assert time.monotonic() < deadline, "servo 1 did not come back after its reboot"
    assert client.read(1, HARDWARE_ERROR_STATUS, 1) == (0, 0)  # error cleared, no alert bit
    assert client.read(1, TORQUE_ENABLE, 1) == (0, 0)
    present, _ = client.read(1, PRESENT_POSITION, 4)
    assert client.read(1, GOAL_POSITION, 4)[0] == present == pytest.approx(2300, abs=2)


def test_unsupported_instructions_get_instruction_error_not_silence(emulator, client):
    assert client.handler.factoryReset(client.port, 2, 0xFF) == (sdk.COMM_SUCCESS, INSTRUCTION_ERROR)
    assert client.handler.regWriteTxRx(client.port, 2, 65, 1, [1]) == (sdk.COMM_SUCCESS, INSTRUCTION_ERROR)
    assert client.handler.clearMultiTurn(client.port, 2) == (sdk.COMM_SUCCESS, INSTRUCTION_ERROR)
    assert client.read(2, 65, 1) == (0, 0)  # nothing was registered or reset


def test_status_return_level_and_the_wire_log(emulator, client):
    assert client.write(2, 68, 1, 1) == 0  # from now on: replies to ping and reads only
    result, _ = client.handler.writeTxRx(client.port, 2, 65, 1, [1])
    assert result == sdk.COMM_RX_TIMEOUT
    assert client.read(2, 65, 1) == (1, 0)  # the write was done
    start = time.monotonic()
    writer = sdk.GroupSyncWrite(client.port, client.handler, GOAL_POSITION, 4)
    writer.addParam(1, list(struct.pack("<i", 2100)))
    writer.addParam(3, list(struct.pack("<i", 2200)))
    assert writer.txPacket() == sdk.COMM_SUCCESS
    deadline = time.monotonic() + 2.0
    while not any(p.instruction == dxl.SYNC_WRITE for t, p in emulator.packet_log if t >= start):
        assert time.monotonic() < deadline, "the sync write never reached the emulator"
        time.sleep(0.005)
    (logged,) = [p for t, p in emulator.packet_log if t >= start and p.instruction == dxl.SYNC_WRITE]
    # e-Manual Sync Write layout: address, data length, then id + data per servo, broadcast id
    assert logged.servo_id == 0xFE
    assert logged.parameters == struct.pack("<HH", GOAL_POSITION, 4) + b"\x01" + struct.pack("<i", 2100) \
        + b"\x03" + struct.pack("<i", 2200)
