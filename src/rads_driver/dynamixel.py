"""DYNAMIXEL Protocol 2.0 packets: encode, decode, CRC-16, byte stuffing (ROS-free, no I/O).

Packet layout: ``FF FF FD 00 | ID | LEN_L LEN_H | INST | PARAMS... | CRC_L CRC_H``
with LEN = stuffed parameter bytes + 3 (instruction + CRC).  In the
instruction and parameters every ``FF FF FD`` is followed by an extra ``FD``
(byte stuffing) so a header never appears inside a packet.  The CRC-16 (poly
0x8005, initial value 0, MSB first) covers everything from the header to the
last parameter, after stuffing.  Status packets carry instruction 0x55 and an
error byte before their parameters.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Mapping, Sequence

HEADER = b"\xff\xff\xfd\x00"
BROADCAST_ID = 0xFE
MAX_ID = 252

PING, READ, WRITE, REG_WRITE, ACTION, FACTORY_RESET, REBOOT, CLEAR = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x08, 0x10
STATUS, SYNC_READ, SYNC_WRITE, BULK_READ, BULK_WRITE = 0x55, 0x82, 0x83, 0x92, 0x93
#: Parameter bytes of a Ping status packet: model number (2) and firmware version (1).
PING_REPLY_LENGTH = 3
#: Status error byte: bit 7 is the hardware alert, the low 7 bits the result of the instruction.
ALERT_BIT = 0x80


def _crc_table() -> list[int]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return table


_CRC_TABLE = _crc_table()


def crc16(data: bytes) -> int:
    """CRC-16/BUYPASS as DYNAMIXEL 2.0 uses it."""
    crc = 0
    for byte in data:
        crc = ((crc << 8) ^ _CRC_TABLE[((crc >> 8) ^ byte) & 0xFF]) & 0xFFFF
    return crc


def stuff(payload: bytes) -> bytes:
    """Insert 0xFD after every FF FF FD in instruction + parameters."""
    return payload.replace(b"\xff\xff\xfd", b"\xff\xff\xfd\xfd")


def unstuff(payload: bytes) -> bytes:
    return payload.replace(b"\xff\xff\xfd\xfd", b"\xff\xff\xfd")


class PacketError(ValueError):
    """Bytes that are not a valid Protocol 2.0 packet."""


class CrcError(PacketError):
    """A packet whose CRC does not match its contents."""


@dataclass(frozen=True)
class Packet:
    servo_id: int
    instruction: int
    parameters: bytes = b""
    error: int = 0  # status packets only

    def encode(self) -> bytes:
        if not 0 <= self.servo_id <= BROADCAST_ID:
            raise PacketError(f"servo id {self.servo_id} outside 0..{BROADCAST_ID}")
        body = bytes([self.instruction])
        if self.instruction == STATUS:
            body += bytes([self.error])
        body = stuff(body + bytes(self.parameters))
        head = HEADER + bytes([self.servo_id]) + struct.pack("<H", len(body) + 2)
        packet = head + body
        return packet + struct.pack("<H", crc16(packet))


def decode(packet: bytes) -> Packet:
    """Decode one complete packet (header included); raises ``PacketError``/``CrcError``."""
    if len(packet) < 10 or not packet.startswith(HEADER):
        raise PacketError(f"not a packet: {packet[:12].hex(' ')}")
    length = struct.unpack_from("<H", packet, 5)[0]
    if len(packet) != 7 + length:
        raise PacketError(f"length field {length} does not match {len(packet) - 7} bytes")
    expected = crc16(packet[:-2])
    received = struct.unpack_from("<H", packet, len(packet) - 2)[0]
    if expected != received:
        raise CrcError(f"CRC mismatch: received {received:04X}, computed {expected:04X}")
    body = unstuff(packet[7:-2])
    if not body:
        raise PacketError("packet without instruction")
    instruction = body[0]
    if instruction == STATUS:
        if len(body) < 2:
            raise PacketError("status packet without error byte")
        return Packet(packet[4], instruction, bytes(body[2:]), body[1])
    return Packet(packet[4], instruction, bytes(body[1:]))


class PacketReader:
    """Splits a byte stream into packets, skipping garbage and resynchronizing on the header.

    ``feed`` bytes as they arrive; ``packets`` yields decoded packets and
    counts what it had to drop (garbage bytes, CRC failures, packets with a
    valid CRC that still do not decode, e.g. a status packet without its
    error byte).  It never raises on any input.
    """

    def __init__(self):
        self.buffer = bytearray()
        self.garbage_bytes = 0
        self.crc_errors = 0
        self.malformed_packets = 0

    def feed(self, data: bytes) -> None:
        self.buffer += data

    def packets(self):
        while True:
            start = self.buffer.find(HEADER)
            if start < 0:
                keep = 3 if self.buffer.endswith(b"\xff\xff\xfd") else 2 if self.buffer.endswith(b"\xff\xff") \
                    else 1 if self.buffer.endswith(b"\xff") else 0
                self.garbage_bytes += len(self.buffer) - keep
                del self.buffer[:len(self.buffer) - keep]
                return
            if start:
                self.garbage_bytes += start
                del self.buffer[:start]
            if len(self.buffer) < 7:
                return
            length = struct.unpack_from("<H", self.buffer, 5)[0]
            if length < 3 or length > 1024:
                self.garbage_bytes += 1  # a false header: skip one byte and look again
                del self.buffer[:1]
                continue
            if len(self.buffer) < 7 + length:
                return
            raw = bytes(self.buffer[:7 + length])
            try:
                packet = decode(raw)
            except CrcError:
                self.crc_errors += 1
                del self.buffer[:1]
                continue
            except PacketError:
                self.malformed_packets += 1
                del self.buffer[:7 + length]
                continue
            del self.buffer[:7 + length]
            yield packet


def ping(servo_id: int) -> Packet:
    return Packet(servo_id, PING)


def read(servo_id: int, address: int, length: int) -> Packet:
    return Packet(servo_id, READ, struct.pack("<HH", address, length))


def write(servo_id: int, address: int, data: bytes) -> Packet:
    return Packet(servo_id, WRITE, struct.pack("<H", address) + bytes(data))


def sync_read(address: int, length: int, ids: Sequence[int]) -> Packet:
    return Packet(BROADCAST_ID, SYNC_READ, struct.pack("<HH", address, length) + bytes(ids))


def reboot(servo_id: int) -> Packet:
    return Packet(servo_id, REBOOT)


def bulk_read(items: Sequence[tuple[int, int, int]]) -> Packet:
    """One packet reading ``(id, address, length)`` per servo; replies come in this order."""
    params = bytearray()
    for servo_id, address, length in items:
        params += struct.pack("<BHH", servo_id, address, length)
    return Packet(BROADCAST_ID, BULK_READ, bytes(params))


def bulk_write(items: Sequence[tuple[int, int, bytes]]) -> Packet:
    """One packet writing ``(id, address, data)`` per servo; no replies."""
    params = bytearray()
    for servo_id, address, data in items:
        params += struct.pack("<BHH", servo_id, address, len(data)) + bytes(data)
    return Packet(BROADCAST_ID, BULK_WRITE, bytes(params))


def sync_write(address: int, length: int, data: Mapping[int, bytes]) -> Packet:
    params = bytearray(struct.pack("<HH", address, length))
    for servo_id, value in data.items():
        if len(value) != length:
            raise PacketError(f"sync write to id {servo_id}: {len(value)} bytes, expected {length}")
        params += bytes([servo_id]) + bytes(value)
    return Packet(BROADCAST_ID, SYNC_WRITE, bytes(params))


#: Status error byte results (low 7 bits), Protocol 2.0.
ERROR_NAMES = {1: "result fail", 2: "instruction error", 3: "CRC error", 4: "data range error",
               5: "data length error", 6: "data limit error", 7: "access error"}


def describe_error(error: int) -> str:
    parts = []
    if error & 0x7F:
        parts.append(ERROR_NAMES.get(error & 0x7F, f"error {error & 0x7F}"))
    if error & ALERT_BIT:
        parts.append("hardware alert")
    return ", ".join(parts) or "ok"
