"""A pseudo-terminal standing in for a USB serial device.

The emulator owns the master end; users open the slave end through a stable
symlink (``link_path``) with pyserial, exactly as they would open
``/dev/ttyUSB0``.  ``vanish`` closes the master, which the port sees as an
unplug (``SerialException: device reports readiness to read but returned no
data``); ``reappear`` creates a fresh pty behind the same symlink, as a
re-plugged adapter does.
"""

from __future__ import annotations

import errno
import os
import select
import time
import tty
from pathlib import Path


class PtyDevice:
    def __init__(self, link_path: str | Path | None = None, baud: int = 1_000_000):
        self.link_path = Path(link_path) if link_path else None
        self.baud = baud
        self.master: int | None = None
        self.device_path = ""
        self.reappear()

    @property
    def path(self) -> str:
        """What users open: the symlink if there is one, else the pty itself."""
        return str(self.link_path) if self.link_path else self.device_path

    @property
    def present(self) -> bool:
        return self.master is not None

    def reappear(self) -> None:
        master, slave = os.openpty()
        tty.setraw(master)
        tty.setraw(slave)
        self.device_path = os.ttyname(slave)
        os.close(slave)  # only the user's open keeps the slave side; lets us see them come and go
        self.master = master
        if self.link_path:
            tmp = self.link_path.with_name(self.link_path.name + ".tmp")
            if tmp.is_symlink() or tmp.exists():
                tmp.unlink()
            tmp.symlink_to(self.device_path)
            os.replace(tmp, self.link_path)

    def vanish(self) -> None:
        if self.master is not None:
            os.close(self.master)
            self.master = None
        if self.link_path and self.link_path.is_symlink():
            self.link_path.unlink()

    def close(self) -> None:
        self.vanish()

    def byte_time_s(self) -> float:
        """Wire time of one byte at the device's baud rate (8N1: 10 bits)."""
        return 10.0 / self.baud

    def read(self, timeout_s: float) -> bytes:
        """Bytes from the user (b"" on timeout or when nobody has the port open)."""
        master = self.master
        if master is None:
            time.sleep(timeout_s)
            return b""
        try:
            ready, _, _ = select.select([master], [], [], timeout_s)
            return os.read(master, 4096) if ready else b""
        except (OSError, ValueError) as error:
            # EIO: no one has the slave open; EBADF/ValueError: vanished meanwhile
            if isinstance(error, OSError) and error.errno not in (errno.EIO, errno.EBADF):
                raise
            time.sleep(timeout_s)
            return b""

    def peer_connected(self) -> bool:
        """True while some process has the slave end open (POLLHUP clears)."""
        if self.master is None:
            return False
        poller = select.poll()
        poller.register(self.master, select.POLLHUP)
        return not any(event & select.POLLHUP for _, event in poller.poll(0))

    def write_paced(self, data: bytes) -> None:
        """Write as a UART would: no faster than the baud rate (dropped if the device vanished)."""
        master = self.master
        if master is None:
            return
        start = time.perf_counter()
        try:
            os.write(master, data)
        except OSError:
            return
        remaining = len(data) * self.byte_time_s() - (time.perf_counter() - start)
        if remaining > 0:
            pace(remaining)


def pace(seconds: float) -> None:
    """Sleep precisely for short intervals (sleep coarse, spin the last 200 us)."""
    end = time.perf_counter() + seconds
    if seconds > 0.0005:
        time.sleep(seconds - 0.0002)
    while time.perf_counter() < end:
        pass
