"""A pseudo-terminal as stderr, to see what the commands draw there."""

from __future__ import annotations

import contextlib
import fcntl
import os
import select
import struct
import termios


def _drain(fd: int) -> str:
    shown = b""
    while select.select([fd], [], [], 0.2)[0]:
        shown += os.read(fd, 65536)
    return shown.decode(errors="replace")


@contextlib.contextmanager
def terminal(redirect: bool = True):
    """A 100-column pseudo-terminal, as sys.stderr when ``redirect``: yields (its stream, a function
    returning what it showed since the last call)."""
    main_fd, terminal_fd = os.openpty()
    fcntl.ioctl(terminal_fd, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    try:
        with os.fdopen(terminal_fd, "w") as stream, \
                contextlib.redirect_stderr(stream) if redirect else contextlib.nullcontext():
            yield stream, lambda: (stream.flush(), _drain(main_fd))[1]
    finally:
        os.close(main_fd)
