"""X-series (XL430/XM430/XC430...) control table addresses and unit conversions.

Positions are 4096 ticks per turn; this stack maps a joint angle of 0 rad to
``ZERO_TICKS`` (the servo's centre), so cell angles 0..60 deg are ticks
2048..2731.  Velocity is 0.229 rev/min per unit; load 0.1 % per unit.
"""

from __future__ import annotations

import math
import struct

MODEL_NUMBER = 0          # 2 bytes
FIRMWARE_VERSION = 6      # 1
RETURN_DELAY_TIME = 9     # 1, units of 2 us
TORQUE_ENABLE = 64        # 1
HARDWARE_ERROR_STATUS = 70  # 1
PROFILE_VELOCITY = 112    # 4
GOAL_POSITION = 116       # 4
MOVING = 122              # 1
PRESENT_LOAD = 126        # 2, signed, 0.1 %
PRESENT_VELOCITY = 128    # 4, signed, 0.229 rpm
PRESENT_POSITION = 132    # 4, signed ticks

#: One sync read covers load, velocity and position (126..135).
FEEDBACK_ADDRESS, FEEDBACK_LENGTH = PRESENT_LOAD, 10

TICKS_PER_TURN = 4096
ZERO_TICKS = 2048
RPM_PER_UNIT = 0.229
XM430_MODEL = 1030


def ticks_from_rad(angle_rad: float) -> int:
    return int(round(ZERO_TICKS + angle_rad * TICKS_PER_TURN / (2 * math.pi)))


def rad_from_ticks(ticks: int) -> float:
    return (ticks - ZERO_TICKS) * 2 * math.pi / TICKS_PER_TURN


def rad_s_from_units(units: int) -> float:
    return units * RPM_PER_UNIT * 2 * math.pi / 60.0


def units_from_rad_s(speed_rad_s: float) -> int:
    return max(1, int(round(abs(speed_rad_s) * 60.0 / (2 * math.pi) / RPM_PER_UNIT)))


def decode_feedback(data: bytes) -> tuple[float, float, float]:
    """(position rad, velocity rad/s, load fraction -1..1) from the 10 feedback bytes."""
    load, velocity, position = struct.unpack("<hii", data)
    return rad_from_ticks(position), rad_s_from_units(velocity), load / 1000.0
