"""A DYNAMIXEL Protocol 2.0 bus over pyserial: timeouts, bounded retries, resynchronization.

Every read has a timeout; a transaction that times out or gets a bad reply
is retried at most ``retries`` times.  Garbage on the line is skipped by the
packet reader.  Every reply is checked before its data is used: a status
packet must come from an id that was asked, in the order asked, once, with
exactly the parameter length the instruction implies; anything else is a
counted error (``stats``) and the transaction is retried.  Only ``BusError``
subclasses leave this module: a vanished device raises ``BusDisconnected``
so the caller can reconnect with backoff.

The hardware alert bit (0x80) of a status packet is not a failure: the data
is used and the id is kept in ``alert_ids`` until one of its status packets
comes without the bit.
"""

from __future__ import annotations

import errno
import grp
import os
import pwd
import stat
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


class PortPermissionError(BusMisconfigured):
    """The user may not open the serial device."""


class PortBusy(BusError):
    """Another process holds the serial device (exclusive lock); retried."""


class MalformedReply(BusError):
    """Replies with a valid CRC but the wrong content: length, order, duplicates, kind."""


class StatusError(BusError):
    """A servo answered with a non-zero error result (the low 7 bits of the error byte)."""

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
    malformed_replies: int = 0   # valid CRC, wrong length/kind, or out of order/duplicate
    unexpected_replies: int = 0  # status packets from ids that were not asked
    alert_replies: int = 0       # status packets with the hardware alert bit
    last_error: str = ""


# ---- opening the port -------------------------------------------------------------------
def permission_message(port: str) -> str:
    """Why the current user may not open ``port`` and how to fix it."""
    try:
        user = pwd.getpwuid(os.getuid()).pw_name
    except KeyError:
        user = f"uid {os.getuid()}"
    try:
        info = os.stat(port)
    except OSError:
        return (f"{port}: permission denied for user {user}; check the device's group with ls -l {port} and "
                f"add yourself to it: sudo usermod -aG <group> $USER, then log out and in again")
    try:
        group = grp.getgrgid(info.st_gid).gr_name
    except KeyError:
        group = str(info.st_gid)
    device = os.path.realpath(port)
    where = port if device == port else f"{port} ({device})"
    text = (f"{where}: permission denied for user {user}: the device is {stat.filemode(info.st_mode)} "
            f"owned by group {group}. Fix: sudo usermod -aG {group} $USER, then log out and in again "
            f"(group membership is read at login)")
    if group == "root" or not info.st_mode & stat.S_IRGRP:
        text += "; or install tools/99-rads-serial.rules in /etc/udev/rules.d (group dialout, mode 0660)"
    return text


def open_serial(port: str, baud: int, **options) -> serial.Serial:
    """Open a serial port exclusively.

    Raises ``PortPermissionError`` (not retried) when the user may not open
    it, ``PortBusy`` when another process holds it and ``BusDisconnected``
    when it is missing or unusable.
    """
    try:
        return serial.Serial(port, baud, exclusive=True, **options)
    except SERIAL_FAILURES as error:
        code = getattr(error, "errno", None)
        if code in (errno.EACCES, errno.EPERM):
            raise PortPermissionError(permission_message(port)) from None
        if code in (errno.EAGAIN, errno.EWOULDBLOCK) and "lock" in str(error):
            raise PortBusy(f"{port}: in use by another process (it holds the port's exclusive lock); close "
                           f"it first (find it with: fuser -v {port})") from None
        raise BusDisconnected(f"{port}: cannot open: {error}") from None
    except ValueError as error:  # pyserial refuses the settings themselves (e.g. the baud rate)
        raise BusMisconfigured(f"{port}: cannot open at {baud} baud: {error}") from None


def close_serial(port: serial.Serial | None) -> None:
    """Close a port that may already be gone."""
    if port is not None:
        try:
            port.close()
        except SERIAL_FAILURES:
            pass


@dataclass(frozen=True)
class Expect:
    """One status packet a transaction waits for."""

    servo_id: int
    length: int  # parameter bytes after the error byte


class DynamixelBus:
    def __init__(self, port: str, baud: int = 1_000_000, timeout_s: float = 0.02, retries: int = 2):
        if timeout_s <= 0:
            raise ValueError(f"timeout_s must be > 0, got {timeout_s}")
        if retries < 0:
            raise ValueError(f"retries must be >= 0, got {retries}")
        self.port, self.baud, self.timeout_s, self.retries = port, baud, timeout_s, retries
        self.stats = BusStats()
        self.alert_ids: set[int] = set()
        self._serial: serial.Serial | None = None
        self._reader = dxl.PacketReader()  # one reader for the bus's life: its counters are the stats'
        self._sent_at = 0.0

    # ---- connection ---------------------------------------------------------------------
    @property
    def connected(self) -> bool:
        return self._serial is not None

    def open(self) -> None:
        self._serial = None
        self._serial = open_serial(self.port, self.baud, timeout=0, write_timeout=self.timeout_s * 10)
        self._reader.buffer.clear()
        self.alert_ids.clear()

    def close(self) -> None:
        close_serial(self._serial)
        self._serial = None
        self.alert_ids.clear()  # known again from the first replies after the next open

    def set_baud(self, baud: int) -> None:
        """Change the line rate (of the open port, and for the next open)."""
        self.baud = baud
        if self._serial is not None:
            try:
                self._serial.baudrate = baud
            except SERIAL_FAILURES as error:
                raise self._lost(error) from None
            except ValueError as error:
                raise BusMisconfigured(f"{self.port}: cannot set {baud} baud: {error}") from None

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
            encoded = packet.encode()
        except (dxl.PacketError, struct.error) as error:
            raise BusError(f"{self.port}: cannot encode instruction 0x{packet.instruction:02X} "
                           f"for id {packet.servo_id}: {error}") from None
        self._reader.buffer.clear()
        try:
            self._serial.reset_input_buffer()
            self._serial.write(encoded)
        except SERIAL_FAILURES as error:
            raise self._lost(error) from None

    def _read_some(self, deadline: float, waiting_only: bool = False) -> bool:
        """Feed the reader what arrives before ``deadline``; False once it passed.

        ``waiting_only``: take just the bytes already received, without waiting
        (a reply that arrived while this process was not scheduled is no timeout).
        """
        remaining = deadline - time.monotonic()
        if remaining <= 0 and not waiting_only:
            return False
        try:
            if waiting_only:
                waiting = self._serial.in_waiting
                if not waiting:
                    return False
                self._serial.timeout = 0
                data = self._serial.read(waiting)
            else:
                self._serial.timeout = remaining
                data = self._serial.read(max(1, self._serial.in_waiting))
        except (*SERIAL_FAILURES, AttributeError) as error:
            raise self._lost(error) from None
        self._reader.feed(data)
        return True

    def _count_reader(self) -> None:
        self.stats.garbage_bytes = self._reader.garbage_bytes
        self.stats.crc_errors = self._reader.crc_errors

    def _collect(self, sent: dxl.Packet, expect: Sequence[Expect], deadline: float) -> list[dxl.Packet]:
        """The status packets ``expect`` asks for, checked; raises BusTimeout/MalformedReply."""
        wanted = {e.servo_id: e for e in expect}
        order = [e.servo_id for e in expect]
        got: dict[int, dxl.Packet] = {}
        faults: list[str] = []
        seen: list[int] = []
        undecodable = self._reader.malformed_packets
        final = False
        while True:
            for packet in self._reader.packets():
                fault = self._check(packet, sent, wanted, order, seen)
                if fault:
                    faults.append(fault)
                elif packet.instruction == dxl.STATUS and packet.servo_id in wanted:
                    got[packet.servo_id] = packet
            if len(seen) == len(order) or final:
                break
            if not self._read_some(deadline):
                final = True  # one last look at what is already there
                if not self._read_some(deadline, waiting_only=True):
                    break
        self._count_reader()
        undecodable = self._reader.malformed_packets - undecodable
        if undecodable:
            self.stats.malformed_replies += undecodable
            faults.append(f"{undecodable} packet(s) with a valid CRC that do not decode")
        if faults:
            raise MalformedReply(f"{self.port}: bad reply to instruction 0x{sent.instruction:02X}: "
                                 f"{'; '.join(faults)}")
        missing = [i for i in order if i not in got]
        if missing:
            ids = ", ".join(str(i) for i in missing)
            raise BusTimeout(f"servo {ids}: no reply within {(deadline - self._sent_at) * 1e3:.1f} ms")
        return [got[i] for i in order]

    def _check(self, packet: dxl.Packet, sent: dxl.Packet, wanted: Mapping[int, Expect], order: Sequence[int],
               seen: list[int]) -> str:
        """'' for a reply to use or to skip silently (our own echo), else what is wrong with it."""
        if packet.instruction != dxl.STATUS:
            if packet == sent:
                return ""  # a half-duplex adapter echoing the request
            self.stats.unexpected_replies += 1
            return f"an instruction packet 0x{packet.instruction:02X} where a status packet was expected"
        servo_id = packet.servo_id
        if servo_id not in wanted:
            self.stats.unexpected_replies += 1  # not ours (a late reply, noise): skip it, keep waiting
            self.stats.last_error = f"status packet from id {servo_id}, which was not asked"
            return ""
        if servo_id in seen:
            self.stats.malformed_replies += 1
            return f"a second status packet from id {servo_id}"
        expected_next = next(i for i in order if i not in seen)
        seen.append(servo_id)
        if servo_id != expected_next:
            self.stats.malformed_replies += 1
            return f"id {servo_id} replied before id {expected_next}"
        length = wanted[servo_id].length
        if len(packet.parameters) != length and not packet.error & 0x7F:
            self.stats.malformed_replies += 1
            return f"id {servo_id} sent {len(packet.parameters)} parameter bytes, expected {length}"
        if packet.error & dxl.ALERT_BIT:
            self.stats.alert_replies += 1
            self.alert_ids.add(servo_id)
        else:
            self.alert_ids.discard(servo_id)
        return ""

    def _transaction(self, packet: dxl.Packet, expect: Sequence[Expect]) -> list[dxl.Packet]:
        """Send ``packet`` and collect the status packets in ``expect``, retrying bad or missing replies."""
        last: BusError | None = None
        for attempt in range(self.retries + 1):
            if attempt:
                self.stats.retries += 1
            self.stats.transactions += 1
            self._send(packet)
            self._sent_at = time.monotonic()
            try:
                replies = self._collect(packet, expect, self._sent_at + self.timeout_s * max(1, len(expect)))
            except BusTimeout as error:
                self.stats.timeouts += 1
                self.stats.last_error = str(error)
                last = error
                continue
            except MalformedReply as error:
                self.stats.last_error = str(error)
                last = error
                continue
            failed = [r for r in replies if r.error & 0x7F]
            if failed:
                self.stats.status_errors += len(failed)
                if all(r.error & 0x7F == 3 for r in failed):  # the servo saw a corrupt request: send again
                    last = StatusError(failed[0].servo_id, failed[0].error)
                    self.stats.last_error = str(last)
                    continue
                error = StatusError(failed[0].servo_id, failed[0].error)
                self.stats.last_error = str(error)
                raise error
            return replies
        raise last

    # ---- instructions -------------------------------------------------------------------
    def _build(self, builder, *args) -> dxl.Packet:
        """An instruction packet; arguments that do not fit the protocol are a ``BusError`` too."""
        try:
            return builder(*args)
        except (ValueError, struct.error, TypeError) as error:  # PacketError is a ValueError
            raise BusError(f"{self.port}: cannot build {builder.__name__} packet: {error}") from None

    def ping(self, servo_id: int) -> tuple[int, int]:
        """(model number, firmware version)."""
        (reply,) = self._transaction(self._build(dxl.ping, servo_id), [Expect(servo_id, dxl.PING_REPLY_LENGTH)])
        model, firmware = struct.unpack("<HB", reply.parameters)
        return model, firmware

    def broadcast_ping(self, window_s: float) -> dict[int, tuple[int, int]]:
        """{id: (model, firmware)} of every servo that answers within ``window_s`` (no retries)."""
        self.stats.transactions += 1
        packet = dxl.ping(dxl.BROADCAST_ID)
        self._send(packet)
        deadline = time.monotonic() + window_s
        found: dict[int, tuple[int, int]] = {}
        undecodable = self._reader.malformed_packets
        while True:
            for reply in self._reader.packets():
                if reply.instruction != dxl.STATUS:
                    if reply != packet:
                        self.stats.unexpected_replies += 1
                    continue
                if len(reply.parameters) != dxl.PING_REPLY_LENGTH or reply.servo_id in found:
                    self.stats.malformed_replies += 1
                    continue
                found[reply.servo_id] = struct.unpack("<HB", reply.parameters)
            if not self._read_some(deadline):
                break
        self._count_reader()
        self.stats.malformed_replies += self._reader.malformed_packets - undecodable
        return found

    def read(self, servo_id: int, address: int, length: int) -> bytes:
        (reply,) = self._transaction(self._build(dxl.read, servo_id, address, length), [Expect(servo_id, length)])
        return reply.parameters

    def write(self, servo_id: int, address: int, data: bytes) -> None:
        self._transaction(self._build(dxl.write, servo_id, address, data), [Expect(servo_id, 0)])

    def reboot(self, servo_id: int) -> None:
        """Reboot instruction; the servo acknowledges, then stays silent while it restarts."""
        self._transaction(self._build(dxl.reboot, servo_id), [Expect(servo_id, 0)])

    def sync_write(self, address: int, length: int, data: Mapping[int, bytes]) -> None:
        """No status replies: one packet, no retry (nothing to time out on)."""
        packet = self._build(dxl.sync_write, address, length, data)
        self.stats.transactions += 1
        self._send(packet)

    def sync_read(self, address: int, length: int, ids: Sequence[int]) -> dict[int, bytes]:
        packet = self._build(dxl.sync_read, address, length, ids)
        replies = self._transaction(packet, [Expect(i, length) for i in ids])
        return {r.servo_id: r.parameters for r in replies}

    def bulk_read(self, items: Sequence[tuple[int, int, int]]) -> dict[int, bytes]:
        """{id: data} for ``(id, address, length)`` items (one item per id)."""
        replies = self._transaction(self._build(dxl.bulk_read, items), [Expect(i, n) for i, _, n in items])
        return {r.servo_id: r.parameters for r in replies}

    def bulk_write(self, items: Sequence[tuple[int, int, bytes]]) -> None:
        """No status replies, no retry."""
        self.stats.transactions += 1
        self._send(self._build(dxl.bulk_write, items))
