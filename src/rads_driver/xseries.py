"""X-series (XL430/XM430/XC430...) control table, model numbers and unit conversions.

Addresses, sizes, access and initial values follow the ROBOTIS e-Manual
control table of the XM430-W350 (Protocol 2.0, firmware 45 and later), which
all X-series 430/540/330 servos share for the items used here.

Positions are 4096 ticks per turn; this stack maps a joint angle of 0 rad to
``ZERO_TICKS`` (the servo's centre), so cell angles 0..60 deg are ticks
2048..2731.  Velocity is 0.229 rev/min per unit.  Address 126 is Present
Load (0.1 %) on the XL430 and Present Current (2.69 mA) on current-sensing
models (XM/XH); ``decode_feedback`` reports the raw value / 1000 as effort.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

MODEL_NUMBER = 0          # 2 bytes
FIRMWARE_VERSION = 6      # 1
ID = 7                    # 1
BAUD_RATE = 8             # 1, code: see BAUD_RATES
RETURN_DELAY_TIME = 9     # 1, units of 2 us
DRIVE_MODE = 10           # 1, bit 0: reverse direction
OPERATING_MODE = 11       # 1, 3: position control
MAX_POSITION_LIMIT = 48   # 4
MIN_POSITION_LIMIT = 52   # 4
SHUTDOWN = 63             # 1, hardware error bits that turn torque off
TORQUE_ENABLE = 64        # 1; EEPROM (addresses < 64) is write-locked while torque is on
STATUS_RETURN_LEVEL = 68  # 1
HARDWARE_ERROR_STATUS = 70  # 1
PROFILE_VELOCITY = 112    # 4
GOAL_POSITION = 116       # 4
MOVING = 122              # 1
PRESENT_LOAD = 126        # 2, signed (Present Current on XM/XH)
PRESENT_VELOCITY = 128    # 4, signed, 0.229 rpm
PRESENT_POSITION = 132    # 4, signed ticks
EEPROM_END = 64           # first RAM address

#: One sync read covers load, velocity and position (126..135).
FEEDBACK_ADDRESS, FEEDBACK_LENGTH = PRESENT_LOAD, 10

TICKS_PER_TURN = 4096
ZERO_TICKS = 2048
MAX_TICKS = 4095
RPM_PER_UNIT = 0.229

XM430_W350_MODEL = 1020
XM430_W210_MODEL = 1030
#: Model numbers (e-Manual) of the X-series servos whose control table matches this module.
MODEL_NAMES = {
    1000: "XH430-W210", 1010: "XH430-W350", 1020: "XM430-W350", 1030: "XM430-W210",
    1040: "XH430-V210", 1050: "XH430-V350", 1060: "XL430-W250", 1070: "XC430-W150",
    1080: "XC430-W240", 1090: "2XL430-W250", 1100: "XH540-W270", 1110: "XH540-W150",
    1120: "XM540-W270", 1130: "XM540-W150", 1190: "XL330-M077", 1200: "XL330-M288",
}

#: Baud Rate (address 8) code -> bits per second.
BAUD_RATES = {0: 9600, 1: 57600, 2: 115200, 3: 1_000_000, 4: 2_000_000, 5: 3_000_000, 6: 4_000_000,
              7: 4_500_000}
BAUD_CODES = {baud: code for code, baud in BAUD_RATES.items()}
FACTORY_BAUD, FACTORY_ID = 57600, 1

POSITION_CONTROL = 3
OPERATING_MODES = {0: "current control", 1: "velocity control", 3: "position control",
                   4: "extended position control", 5: "current-based position control", 16: "PWM control"}
DRIVE_MODE_REVERSE = 0x01

#: Hardware Error Status (address 70) bit -> what it means.
HARDWARE_ERRORS = {0: "input voltage error", 2: "overheating error", 3: "motor encoder error",
                   4: "electrical shock error", 5: "overload error"}


@dataclass(frozen=True)
class Item:
    address: int
    size: int
    name: str
    writable: bool
    initial: int = 0


_R, _RW = False, True
#: The control table up to Backup Ready (147); indirect addresses are not modelled.
CONTROL_TABLE = (
    Item(0, 2, "Model Number", _R, XM430_W350_MODEL), Item(2, 4, "Model Information", _R),
    Item(6, 1, "Firmware Version", _R, 45), Item(7, 1, "ID", _RW, 1), Item(8, 1, "Baud Rate", _RW, 1),
    Item(9, 1, "Return Delay Time", _RW, 250), Item(10, 1, "Drive Mode", _RW, 0),
    Item(11, 1, "Operating Mode", _RW, 3), Item(12, 1, "Secondary(Shadow) ID", _RW, 255),
    Item(13, 1, "Protocol Type", _RW, 2), Item(20, 4, "Homing Offset", _RW, 0),
    Item(24, 4, "Moving Threshold", _RW, 10), Item(31, 1, "Temperature Limit", _RW, 80),
    Item(32, 2, "Max Voltage Limit", _RW, 160), Item(34, 2, "Min Voltage Limit", _RW, 95),
    Item(36, 2, "PWM Limit", _RW, 885), Item(38, 2, "Current Limit", _RW, 1193),
    Item(44, 4, "Velocity Limit", _RW, 200), Item(48, 4, "Max Position Limit", _RW, 4095),
    Item(52, 4, "Min Position Limit", _RW, 0), Item(63, 1, "Shutdown", _RW, 52),
    Item(64, 1, "Torque Enable", _RW, 0), Item(65, 1, "LED", _RW, 0),
    Item(68, 1, "Status Return Level", _RW, 2), Item(69, 1, "Registered Instruction", _R),
    Item(70, 1, "Hardware Error Status", _R), Item(76, 2, "Velocity I Gain", _RW, 1920),
    Item(78, 2, "Velocity P Gain", _RW, 100), Item(80, 2, "Position D Gain", _RW, 0),
    Item(82, 2, "Position I Gain", _RW, 0), Item(84, 2, "Position P Gain", _RW, 800),
    Item(88, 2, "Feedforward 2nd Gain", _RW, 0), Item(90, 2, "Feedforward 1st Gain", _RW, 0),
    Item(98, 1, "Bus Watchdog", _RW, 0), Item(100, 2, "Goal PWM", _RW, 885),
    Item(102, 2, "Goal Current", _RW, 1193), Item(104, 4, "Goal Velocity", _RW, 0),
    Item(108, 4, "Profile Acceleration", _RW, 0), Item(112, 4, "Profile Velocity", _RW, 0),
    Item(116, 4, "Goal Position", _RW, ZERO_TICKS), Item(120, 2, "Realtime Tick", _R),
    Item(122, 1, "Moving", _R), Item(123, 1, "Moving Status", _R), Item(124, 2, "Present PWM", _R),
    Item(126, 2, "Present Current", _R), Item(128, 4, "Present Velocity", _R),
    Item(132, 4, "Present Position", _R, ZERO_TICKS), Item(136, 4, "Velocity Trajectory", _R),
    Item(140, 4, "Position Trajectory", _R), Item(144, 2, "Present Input Voltage", _R, 120),
    Item(146, 1, "Present Temperature", _R, 30), Item(147, 1, "Backup Ready", _R),
)
TABLE_SIZE = CONTROL_TABLE[-1].address + CONTROL_TABLE[-1].size


class FeedbackLengthError(ValueError):
    """Feedback bytes of the wrong length."""


def model_name(model: int) -> str:
    return MODEL_NAMES.get(model, f"unknown model {model}")


def describe_hardware_error(bits: int) -> str:
    """'overheating error, overload error' for Hardware Error Status bits; '' for none."""
    names = [name for bit, name in HARDWARE_ERRORS.items() if bits & (1 << bit)]
    unknown = bits & ~sum(1 << bit for bit in HARDWARE_ERRORS)
    if unknown:
        names.append(f"undocumented bits 0x{unknown:02X}")
    return ", ".join(names)


def ticks_from_rad(angle_rad: float) -> int:
    return int(round(ZERO_TICKS + angle_rad * TICKS_PER_TURN / (2 * math.pi)))


def rad_from_ticks(ticks: int) -> float:
    return (ticks - ZERO_TICKS) * 2 * math.pi / TICKS_PER_TURN


def joint_range_ticks(low_rad: float, high_rad: float) -> tuple[int, int]:
    """(min, max) Position Limit ticks that just cover the joint range [low, high]."""
    low = ZERO_TICKS + low_rad * TICKS_PER_TURN / (2 * math.pi)
    high = ZERO_TICKS + high_rad * TICKS_PER_TURN / (2 * math.pi)
    return max(0, math.floor(low + 1e-9)), min(MAX_TICKS, math.ceil(high - 1e-9))


def rad_s_from_units(units: int) -> float:
    return units * RPM_PER_UNIT * 2 * math.pi / 60.0


def units_from_rad_s(speed_rad_s: float) -> int:
    return max(1, int(round(abs(speed_rad_s) * 60.0 / (2 * math.pi) / RPM_PER_UNIT)))


def decode_feedback(data: bytes) -> tuple[float, float, float]:
    """(position rad, velocity rad/s, effort) from the 10 feedback bytes (126..135)."""
    if len(data) != FEEDBACK_LENGTH:
        raise FeedbackLengthError(f"feedback: {len(data)} bytes, expected {FEEDBACK_LENGTH} (addresses 126..135)")
    load, velocity, position = struct.unpack("<hii", data)
    return rad_from_ticks(position), rad_s_from_units(velocity), load / 1000.0
