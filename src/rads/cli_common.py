"""What the ``rads`` command modules share: project paths, defaults, argument types, usage errors."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

PROJECT_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_SCENE = PROJECT_ROOT / "scenes" / "lattice_11x15_ball.yaml"
FIDELITIES = ("geometric", "net_coarse", "net")  # rads_model.surface.FIDELITIES, without importing scipy here
DEFAULT_PARAMETERS = PROJECT_ROOT / "params" / "mechanics_v1.yaml"  # rads_model.mechanics.DEFAULT_PARAMETERS


class UsageError(ValueError):
    """A malformed command-line value."""


def positive_int(text: str, unit: str = "") -> int:
    """A whole number > 0 (an argparse type); ``unit`` names what it counts in the messages."""
    of = f" of {unit}" if unit else ""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number{of}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive {'number' + of if unit else 'whole number'}, "
                                         f"got {text!r}")
    return value


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}")
    return value


def non_negative_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"must be a number >= 0, got {text!r}")
    return value


def real_time_factor(text: str) -> float:
    """``--rate``: simulated seconds per wall second, a number >= 0 (0: as fast as possible)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number (a real-time factor >= 0; 0: as fast as "
                                         "possible)") from None
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"must be a real-time factor >= 0 (0: as fast as possible), got {text!r}")
    return value


def add_sim_time_options(parser: argparse.ArgumentParser) -> None:
    """``--rate`` and ``--lockstep``/``--no-lockstep`` of a simulated run (the plant owns time); ``--lockstep``
    is None when not given (on in simulation)."""
    parser.add_argument("--rate", type=real_time_factor, default=1.0, metavar="R",
                        help="simulated seconds per wall second to aim for (default 1: paced to the wall clock when "
                             "the machine keeps up; 0: as fast as possible)")
    parser.add_argument("--lockstep", action=argparse.BooleanOptionalAction, default=None,
                        help="the plant advances a step only once the camera, tracker, sequencer and recorder have "
                             "acted on the last one (default: on in simulation; not with a real driver)")


def point_mm(text: str) -> tuple[float, float]:
    """'X,Y' in mm -> (x, y)."""
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X_MM,Y_MM, got {text!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return x, y


def seconds_list(text: str) -> list[float]:
    """'T1,T2,...' in s (each finite and not negative) -> [T1, T2, ...]."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated seconds, got {text!r}") from None
    if not all(math.isfinite(v) and v >= 0 for v in values):
        raise argparse.ArgumentTypeError(f"seconds must be finite and not negative, got {text!r}")
    return values
