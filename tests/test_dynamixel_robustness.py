"""The DYNAMIXEL bus survives any reply: malformed, short, out of order, foreign, random; alerts are data.

Expected values come from the test's own packing of the X-series feedback
layout (e-Manual: Present Current/Load 126 int16, Present Velocity 128
int32, Present Position 132 int32; 4096 ticks per turn, 2048 the centre),
not from the code under test.
"""

from __future__ import annotations

import dataclasses
import math
import struct
import time

import numpy as np
import pytest

from conftest import SCENES
from rads_driver import dynamixel as dxl
from rads_driver.driver import DriverConfig, ServoDriver
from rads_driver.dynamixel_backend import DynamixelBackend
from rads_driver.dynamixel_bus import BusError, DynamixelBus, MalformedReply
from rads_driver.emulators.dynamixel_emulator import (DynamixelEmulator, raw_reply, truncate, wrong_id,
                                                      wrong_length)
from rads_model.scene import load_scene

BALL = load_scene(SCENES / "lattice_11x15_ball.yaml")
SCENE = dataclasses.replace(BALL, actuators=BALL.actuators[:3], sequence=None)  # ids 1, 2, 3
NAMES = [a.name for a in SCENE.actuators]
FEEDBACK_ADDRESS, FEEDBACK_LENGTH = 126, 10  # e-Manual: 126..135
HARDWARE_ERROR_STATUS = 70
OVERHEATING, OVERLOAD = 1 << 2, 1 << 5  # e-Manual, Hardware Error Status bits


def rad(ticks: int) -> float:
    return (ticks - 2048) * 2 * math.pi / 4096


def wait_until(condition, timeout_s=3.0, what="condition"):
    end = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.005)


@pytest.fixture
def emulator(tmp_path):
    with DynamixelEmulator(ids=[1, 2, 3], link_path=tmp_path / "ttyDXL") as emulator:
        yield emulator


@pytest.fixture
def backend(emulator):
    backend = DynamixelBackend(SCENE, DynamixelBus(emulator.path, timeout_s=0.02, retries=2))
    backend.connect()
    yield backend
    backend.close()


# ---- through the pty ----------------------------------------------------------------------
def test_valid_crc_status_packets_of_the_wrong_length_are_counted_and_retried(emulator, backend):
    bus = backend.bus
    for fault, call, expected in (
            (wrong_length(+1), lambda: bus.ping(2)[0], 1020),
            (wrong_length(-1), lambda: bus.ping(2)[0], 1020),
            (wrong_length(-1), lambda: bus.read(3, 0, 2), struct.pack("<H", 1020)),
            (wrong_length(+2), lambda: bus.read(3, 11, 1), bytes([3])),
            (wrong_length(+1), lambda: bus.write(1, 65, b"\x01"), None)):  # a write's status has no parameters
        before = bus.stats.malformed_replies
        emulator.fault_next_replies(fault)
        assert call() == expected
        assert bus.stats.malformed_replies == before + 1
    assert bus.stats.retries >= 5


def test_a_sync_read_reply_short_by_a_few_bytes_is_retried_not_decoded(emulator, backend):
    bus = backend.bus
    for fault in (wrong_length(-3), truncate(3), wrong_length(-10)):
        emulator.fault_next_replies(fault)  # the first of the three replies
        positions, velocities, efforts = backend.read_state()
        assert positions == {n: 0.0 for n in NAMES}
    assert bus.stats.malformed_replies >= 2 and bus.stats.crc_errors >= 1
    with pytest.raises(MalformedReply, match="id 1 sent 7 parameter bytes, expected 10"):
        bus.retries = 0
        emulator.fault_next_replies(wrong_length(-3))
        backend.read_state()
    assert backend.read_state()[0] == {n: 0.0 for n in NAMES}  # and the next one is fine


def test_out_of_order_duplicate_and_foreign_replies(emulator, backend):
    bus = backend.bus
    emulator.swap_next_replies()
    assert backend.read_state()[0] == {n: 0.0 for n in NAMES}
    assert bus.stats.malformed_replies >= 1
    emulator.fault_next_replies(wrong_id(7))  # id 1's reply claims to come from 7: skipped, id 1 retried
    before = bus.stats.unexpected_replies
    assert backend.read_state()[0] == {n: 0.0 for n in NAMES}
    assert bus.stats.unexpected_replies == before + 1
    emulator.fault_next_replies(wrong_id(2))  # id 1's reply as a second status from id 2
    assert backend.read_state()[0] == {n: 0.0 for n in NAMES}
    instruction = dxl.Packet(1, dxl.WRITE, b"\x40\x00\x01").encode()  # an instruction where a status belongs
    emulator.fault_next_replies(raw_reply(instruction))
    assert bus.ping(1)[0] == 1020


def test_the_alert_bit_gives_data_and_an_alert_read_at_most_once_per_second(emulator, tmp_path):
    now = [100.0]
    backend = DynamixelBackend(SCENE, DynamixelBus(emulator.path, timeout_s=0.02, retries=2), clock=lambda: now[0])
    backend.connect()
    try:
        assert backend.alerts() == {}
        emulator.set_hardware_error(2, OVERHEATING | OVERLOAD)
        positions, _, _ = backend.read_state()
        assert positions == {n: 0.0 for n in NAMES}  # the data is used
        alerts = backend.alerts()
        assert list(alerts) == ["row0_centre"]
        assert "overheating" in alerts["row0_centre"] and "overload" in alerts["row0_centre"]

        def reads_of_70():
            return sum(1 for _, p in emulator.packet_log if p.instruction == dxl.READ and p.servo_id == 2
                       and struct.unpack("<HH", p.parameters) == (HARDWARE_ERROR_STATUS, 1))

        first = reads_of_70()
        for _ in range(20):
            backend.read_state()
        assert reads_of_70() == first  # the clock did not move: no new read
        now[0] += 1.0
        backend.read_state()
        assert reads_of_70() == first + 1
        emulator.set_hardware_error(2, 0)
        backend.read_state()  # status packets without the bit clear the alert
        assert backend.alerts() == {}
        assert backend.counters()["alert_replies"] >= 20
    finally:
        backend.close()


def test_reboot_clears_a_hardware_error_and_leaves_torque_off(emulator, backend):
    backend.set_torque(True)
    wait_until(lambda: emulator.servos[3].table[64] == 1, what="torque on")
    emulator.set_hardware_error(3, 1)  # input voltage: not a shutdown, torque stays on
    backend.read_state()
    assert "input voltage" in backend.alerts()["row0_right"]
    backend.reboot(["row0_right"])
    backend.read_state()
    assert backend.alerts() == {}
    assert emulator.servos[3].table[HARDWARE_ERROR_STATUS] == 0
    assert emulator.servos[3].table[64] == 0 and emulator.servos[2].table[64] == 1
    with pytest.raises(BusError, match="no servo named nobody"):
        backend.reboot(["nobody"])


# ---- fuzz ---------------------------------------------------------------------------------
class ScriptedSerial:
    """Stands in for the port: answers every request with ``reply`` (what the fuzz put on the line)."""

    def __init__(self):
        self.reply = b""
        self.pending = bytearray()
        self.timeout = 0.0

    def reset_input_buffer(self):
        self.pending.clear()

    def write(self, data):
        self.pending += self.reply
        return len(data)

    @property
    def in_waiting(self):
        return len(self.pending)

    def read(self, size):
        if not self.pending:
            return b""  # nothing more will come: the bus's deadline ends the wait
        data = bytes(self.pending[:size])
        del self.pending[:size]
        return data

    def close(self):
        pass


def feedback(ticks: int, velocity: int = 0, load: int = 0) -> bytes:
    return struct.pack("<hii", load, velocity, ticks)


def status(servo_id: int, parameters: bytes, error: int = 0) -> bytes:
    return dxl.Packet(servo_id, dxl.STATUS, parameters, error).encode()


def mutate(rng: np.random.Generator, packets: list[bytes], truth: list[bytes]) -> tuple[bytes, bool]:
    """(reply bytes, whether a correct decode is still possible) for one fuzz input."""
    stream = b"".join(packets)
    kind = rng.integers(9)
    if kind == 0:  # random bytes in place of the replies
        return rng.bytes(int(rng.integers(0, 80))), False
    if kind == 1:  # some bytes replaced
        data = bytearray(stream)
        for i in rng.integers(0, len(data), int(rng.integers(1, 6))):
            data[i] = int(rng.integers(256))
        return bytes(data), bytes(data) == stream
    if kind == 2:  # random bytes inserted between or inside packets
        data = bytearray(stream)
        at = int(rng.integers(0, len(data) + 1))
        data[at:at] = rng.bytes(int(rng.integers(1, 20)))
        return bytes(data), False
    if kind == 3:  # cut short
        return stream[:int(rng.integers(0, len(stream)))], False
    if kind == 4:  # one packet re-encoded with a valid CRC but a wrong parameter length
        i = int(rng.integers(3))
        length = int(rng.choice([n for n in range(0, 16) if n != FEEDBACK_LENGTH]))
        packets = list(packets)
        packets[i] = status(i + 1, (truth[i] + rng.bytes(16))[:length])
        return b"".join(packets), False
    if kind == 5:  # a random error byte (the alert bit alone keeps the data good)
        i = int(rng.integers(3))
        error = int(rng.choice([0x80, int(rng.integers(1, 256))]))
        packets = list(packets)
        packets[i] = status(i + 1, truth[i], error)
        return b"".join(packets), error == 0x80
    if kind == 6:  # shuffled, duplicated or foreign packets
        order = [int(i) for i in rng.choice(3, size=int(rng.integers(1, 5)), replace=True)]
        foreign = status(int(rng.integers(4, 253)), truth[0]) if rng.integers(2) else b""
        return foreign + b"".join(packets[i] for i in order), False
    if kind == 7:  # garbage before, between and after intact packets
        pieces = [rng.bytes(int(rng.integers(0, 12))) for _ in range(4)]
        return b"".join(p + q for p, q in zip(pieces, packets + [b""])), True
    return stream, True  # intact


def test_fuzz_ten_thousand_replies_never_escape_as_anything_but_bus_errors():
    rng = np.random.default_rng(20240611)
    bus = DynamixelBus("fuzz", timeout_s=1e-6, retries=0)  # what is on the line is all there is
    port = ScriptedSerial()
    bus._serial = port  # the bus's whole receive path, without a pty
    backend = DynamixelBackend(SCENE, bus)
    outcomes = {"data": 0, "bus error": 0, "good input decoded": 0}
    for _ in range(10_000):
        ticks = [int(t) for t in rng.integers(0, 4096, 3)]
        truth = [feedback(t, int(rng.integers(-300, 300)), int(rng.integers(-1000, 1000))) for t in ticks]
        packets = [status(i + 1, truth[i]) for i in range(3)]
        port.reply, intact = mutate(rng, packets, truth)
        try:
            positions, velocities, efforts = backend.read_state()
        except BusError as error:
            outcomes["bus error"] += 1
            assert not intact, f"a correct reply failed: {error}"
            continue
        outcomes["data"] += 1
        assert positions == {n: pytest.approx(rad(t), abs=1e-12) for n, t in zip(NAMES, ticks)}
        outcomes["good input decoded"] += intact
    assert outcomes["data"] > 2000 and outcomes["bus error"] > 2000
    counters = backend.counters()
    assert counters["malformed_replies"] > 0 and counters["crc_errors"] > 0 and counters["garbage_bytes"] > 0
    assert counters["unexpected_replies"] > 0


def test_reader_and_decoder_never_raise_on_random_streams():
    rng = np.random.default_rng(7)
    header = b"\xff\xff\xfd\x00"
    for _ in range(20_000):
        data = rng.bytes(int(rng.integers(0, 64)))
        if rng.integers(2):  # make headers and plausible lengths common
            at = int(rng.integers(0, len(data) + 1))
            data = data[:at] + header + bytes([int(rng.integers(256)), int(rng.integers(0, 20)), 0]) + data[at:]
        reader = dxl.PacketReader()
        reader.feed(data)
        for packet in reader.packets():
            assert packet.instruction != dxl.STATUS or isinstance(packet.error, int)
        try:
            dxl.decode(data)
        except dxl.PacketError:
            pass


def test_faults_through_the_pty_while_the_driver_runs_and_a_new_command_still_arrives(emulator):
    rng = np.random.default_rng(11)
    backend = DynamixelBackend(SCENE, DynamixelBus(emulator.path, timeout_s=0.005, retries=1))
    driver = ServoDriver(SCENE, backend, DriverConfig(rate_hz=200, watchdog_s=5.0, reconnect_min_s=0.01,
                                                      reconnect_max_s=0.05))
    try:
        wait_until(lambda: driver.step() is not None, what="first state")
        faults = [lambda: raw_reply(rng.bytes(int(rng.integers(0, 40)))), lambda: truncate(int(rng.integers(1, 6))),
                  lambda: wrong_length(int(rng.choice([-4, -1, 1, 3]))), lambda: wrong_id(int(rng.integers(4, 250)))]
        target = math.radians(20)
        for i in range(300):
            if rng.integers(3) == 0:
                emulator.swap_next_replies()
            else:
                emulator.fault_next_replies(faults[int(rng.integers(len(faults)))]())
            if rng.integers(4) == 0:
                emulator.inject_garbage(rng.bytes(int(rng.integers(1, 30))))
            driver.command(NAMES, [target] * 3)
            driver.step()
        assert driver.step_errors == 0  # nothing but bus errors came out of the backend
        counters = backend.counters()
        assert counters["malformed_replies"] + counters["crc_errors"] + counters["unexpected_replies"] > 100
        new_target = math.radians(35)

        def goal_reached():
            return all(abs(emulator.goal_rad(i) - new_target) < 1e-3 for i in (1, 2, 3))

        end = time.monotonic() + 10.0  # a bound for a loaded machine, not a speed requirement
        while not goal_reached():
            assert time.monotonic() < end, f"the new command never reached the servos: {driver.last_error}"
            driver.command(NAMES, [new_target] * 3)
            driver.step()
            time.sleep(0.002)
    finally:
        backend.close()
