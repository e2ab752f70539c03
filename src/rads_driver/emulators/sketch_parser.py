"""How the authors' sketch (RADS_SERVO.ino) reads one command line: a model of its documented behaviour.

We do not have the sketch source.  What is documented (README, DESIGN): the
board reads at most one line per loop iteration with Arduino
``Serial.readStringUntil('\\n')``; a line that does not start with ``S``,
lacks ``E``, or does not carry 18 fields is silently ignored; fields are
parsed with Arduino ``String.toInt()`` into 16-bit signed ``int`` s; the
first 9 are linear stage targets (mm), the next 9 expanding angles (deg).

The precise model chosen here (``parse_line``), step by step:

1. **The line** is what ``readStringUntil('\\n')`` returns: every byte before
   the ``\\n`` (the ``\\n`` itself is consumed and dropped; a line cut short
   by the 1 s stream timeout has none).  Nothing is trimmed: a trailing
   ``\\r`` stays in the line.  Arduino ``String`` searches (``indexOf``,
   ``atol``) are C-string functions that stop at a NUL byte, so the line is
   taken up to its first NUL.
2. **S**: the line must begin with the byte ``S`` (``startsWith("S")``):
   no leading whitespace, upper case only.
3. **E**: the end marker is the first ``E`` after the ``S``
   (``indexOf('E', 1)``); no ``E``: ignored.  Everything after that ``E``
   (``\\r``, junk, more commas) is never looked at, so ``...,E\\r\\n`` (a
   host sending CRLF) and ``...,E junk`` are accepted.  "Lacks E" in the
   documented behaviour speaks of presence, not of the last byte, so the
   model searches rather than testing ``endsWith("E")``.
4. **Fields**: the text before the ``E`` is split at every comma; a field is
   the text strictly between two consecutive commas.  The text between the
   ``S`` and the first comma (normally empty) and between the last comma and
   the ``E`` (normally empty) are not fields: ``SX,...`` reads like ``S,...``
   and ``...,18E`` (no comma before E) has one field fewer.  ``,,`` is an
   empty field.  There must be exactly 18 fields (17 or 19: ignored), that is
   19 commas before the ``E``: the framing ``S,<18 values>,E`` of the
   protocol, with ``S`` and ``E`` as separate items.
5. **Values**: each field goes through ``String.toInt()``, which is avr-libc
   ``atol``: optional leading whitespace (space, ``\\t``, ``\\v``, ``\\f``,
   ``\\r``), an optional ``+`` or ``-``, then the longest run of decimal
   digits; anything after it is ignored (``12abc`` -> 12, ``1.7`` -> 1,
   ``12 `` -> 12) and no digits give 0 (``x``, empty, ``-``, ``- 5``).
   avr-libc's ``atol`` does not detect overflow; it accumulates in 32 bits,
   i.e. modulo 2**32.  The ``long`` is then stored in a 16-bit ``int``:
   C ``(int16_t)`` wrap, 70000 -> 4464, 32768 -> -32768 (the wrap modulo
   2**16 of a value already wrapped modulo 2**32 is the wrap of the exact
   value, so the 32-bit detail never shows).
6. The result is ``(linear[0:9], expanding[9:18])``, unclamped: what the
   sketch does with odd values (negative angles, 4464 mm) is the emulator's
   business, not the parser's.

Receive-buffer effects (63 usable bytes, a longer backlog lost) happen before
this function: see ``firmware_emulator.ReceiveBuffer``.
"""

from __future__ import annotations

FIELDS = 18
LINEAR_FIELDS = 9
_WHITESPACE = b" \t\n\v\f\r"  # C isspace() in the "C" locale
_DIGITS = b"0123456789"


def int16(value: int) -> int:
    """C ``(int16_t)value``: two's-complement wrap into [-32768, 32767]."""
    return (value + 0x8000) % 0x10000 - 0x8000


def to_int(field: bytes) -> int:
    """Arduino ``String.toInt()`` (avr-libc ``atol``) of ``field``, stored in a 16-bit ``int``."""
    i, n = 0, len(field)
    while i < n and field[i] in _WHITESPACE:
        i += 1
    negative = False
    if i < n and field[i] in b"+-":
        negative = field[i] == ord("-")
        i += 1
    value = 0
    while i < n and field[i] in _DIGITS:
        value = (value * 10 + field[i] - ord("0")) % 0x1_0000_0000  # 32-bit accumulation
        i += 1
    return int16(-value if negative else value)


def parse_line(raw: bytes) -> tuple[list[int], list[int]] | None:
    """(linear mm, expanding deg) as the sketch reads the line ``raw`` (without its ``\\n``), or None if ignored."""
    line = bytes(raw).split(b"\0", 1)[0]
    if not line.startswith(b"S"):
        return None
    end = line.find(b"E", 1)
    if end < 0:
        return None
    fields = line[:end].split(b",")[1:-1]
    if len(fields) != FIELDS:
        return None
    values = [to_int(field) for field in fields]
    return values[:LINEAR_FIELDS], values[LINEAR_FIELDS:]
