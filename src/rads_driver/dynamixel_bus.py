"""A DYNAMIXEL Protocol 2.0 bus over pyserial: timeouts, bounded retries, resynchronization.

Every read has a timeout; a transaction that times out or gets a corrupt
reply is retried at most ``retries`` times; garbage on the line is skipped by
the packet reader (counted in ``stats``).  A vanished device raises
``BusDisconnected`` so the caller can reconnect with backoff.
"""

from __future__ import annotations

import struct
import termios
import time
from dataclasses import dataclass
from typing import Mapping, Sequence

import serial

from . import dynamixel as dxl

#: What pyserial lets escape when the device disappears under it.
SERIAL_FAILURES = (serial.SerialException, OSError, termios.error)


class BusError(IOError):
    """A transaction failed (after its retries)."""


class BusTimeout(BusError):
    """No (valid) reply within the timeout."""


class BusDisconnected(BusError):
    """The serial device is gone (unplugged, closed)."""


class BusMisconfigured(BusError):
    """A bus or servo set-up that no retry will fix (wrong mode, limits, model, port permission)."""


class StatusError(BusError):
    """A servo answered with a non-zero error byte."""

    def __init__(self, servo_id: int, error: int):
        self.servo_id, self.error = servo_id, error
        super().__init__(f"servo {servo_id} reported {dxl.describe_error(error)} (0x{error:02X})")


@dataclass
class BusStats:
    transactions: int = 0
    timeouts: int = 0
    retries: int = 0
    crc_errors: int = 0
    garbage_bytes: int = 0
    status_errors: int = 0
    disconnects: int = 0
    last_error: str = ""


def open_serial(port: str, baud: int, **options) -> serial.Serial:
    """Open a serial port; a missing or unusable device raises ``BusDisconnected``."""
    try:
        return serial.Serial(port, baud, **options)
    except SERIAL_FAILURES as error:
        raise BusDisconnected(f"{port}: cannot open: {error}") from None


def close_serial(port: serial.Serial | None) -> None:
    """Close a port that may already be gone."""
    if port is not None:
        try:
            port.close()
        except SERIAL_FAILURES:
            pass


class DynamixelBus:
    def __init__(self, port: str, baud: int = 1_000_000, timeout_s: float = 0.02, retries: int = 2):
        if timeout_s <= 0:
            raise ValueError(f"timeout_s must be > 0, got {timeout_s}")
        if retries < 0:
            raise ValueError(f"retries must be >= 0, got {retries}")
        self.port, self.baud, self.timeout_s, self.retries = port, baud, timeout_s, retries
        self.stats = BusStats()
        self._serial: serial.Serial | None = None
        self._reader = dxl.PacketReader()

    # ---- connection ---------------------------------------------------------------------
    @property
    def connected(self) -> bool:
        return self._serial is not None

    def open(self) -> None:
        self._serial = None
        self._serial = open_serial(self.port, self.baud, timeout=0, write_timeout=self.timeout_s * 10)
        self._reader = dxl.PacketReader()

    def close(self) -> None:
        close_serial(self._serial)
        self._serial = None

    def _lost(self, error: Exception) -> BusDisconnected:
        self.close()
        self.stats.disconnects += 1
        self.stats.last_error = f"{self.port}: device lost: {error}"
        return BusDisconnected(self.stats.last_error)

    # ---- raw I/O ------------------------------------------------------------------------
    def _send(self, packet: dxl.Packet) -> None:
        if self._serial is None:
            raise BusDisconnected(f"{self.port}: not open")
        try:
            self._serial.reset_input_buffer()
            self._serial.write(packet.encode())
        except SERIAL_FAILURES as error:
            raise self._lost(error) from None

    def _receive(self, servo_id: int, deadline: float) -> dxl.Packet:
        while True:
            for packet in self._reader.packets():
                if packet.instruction == dxl.STATUS and packet.servo_id == servo_id:
                    return packet
            self._count_reader()
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise BusTimeout(f"servo {servo_id}: no reply within {self.timeout_s * 1e3:.1f} ms")
            try:
                self._serial.timeout = remaining
                data = self._serial.read(max(1, self._serial.in_waiting))
            except (*SERIAL_FAILURES, AttributeError) as error:
                raise self._lost(error) from None
            self._reader.feed(data)

    def _count_reader(self) -> None:
        self.stats.garbage_bytes = self._reader.garbage_bytes
        self.stats.crc_errors = self._reader.crc_errors

    def _transaction(self, packet: dxl.Packet, reply_ids: Sequence[int]) -> list[dxl.Packet]:
        """Send ``packet`` and collect one status per id in ``reply_ids``, retrying on timeouts."""
        last: BusError | None = None
        for attempt in range(self.retries + 1):
            if attempt:
                self.stats.retries += 1
            self.stats.transactions += 1
            self._reader = self._fresh_reader()
            self._send(packet)
            try:
                deadline = time.monotonic() + self.timeout_s * max(1, len(reply_ids))
                replies = [self._receive(i, deadline) for i in reply_ids]
            except BusTimeout as error:
                self.stats.timeouts += 1
                self.stats.last_error = str(error)
                last = error
                continue
            finally:
                self._count_reader()
            for reply in replies:
                if reply.error:
                    self.stats.status_errors += 1
                    raise StatusError(reply.servo_id, reply.error)
            return replies
        raise last

    def _fresh_reader(self) -> dxl.PacketReader:
        reader = dxl.PacketReader()
        reader.garbage_bytes, reader.crc_errors = self._reader.garbage_bytes, self._reader.crc_errors
        return reader

    # ---- instructions -------------------------------------------------------------------
    def ping(self, servo_id: int) -> tuple[int, int]:
        """(model number, firmware version)."""
        (reply,) = self._transaction(dxl.ping(servo_id), [servo_id])
        model, firmware = struct.unpack("<HB", reply.parameters[:3])
        return model, firmware

    def read(self, servo_id: int, address: int, length: int) -> bytes:
        (reply,) = self._transaction(dxl.read(servo_id, address, length), [servo_id])
        if len(reply.parameters) != length:
            raise BusError(f"servo {servo_id}: read {len(reply.parameters)} bytes, expected {length}")
        return reply.parameters

    def write(self, servo_id: int, address: int, data: bytes) -> None:
        self._transaction(dxl.write(servo_id, address, data), [servo_id])

    def sync_write(self, address: int, length: int, data: Mapping[int, bytes]) -> None:
        """No status replies: one packet, no retry (nothing to time out on)."""
        self.stats.transactions += 1
        self._send(dxl.sync_write(address, length, data))

    def sync_read(self, address: int, length: int, ids: Sequence[int]) -> dict[int, bytes]:
        replies = self._transaction(dxl.sync_read(address, length, ids), list(ids))
        return {r.servo_id: r.parameters for r in replies}
