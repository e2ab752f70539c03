"""Validation of servo commands against a scene (shared by the model node and the driver).

A command is a set of joint names with target positions in SI units
(radians for expanding servos, metres for linear stages).  A command with any
unknown name, NaN/inf or out-of-range value is rejected as a whole: partial
application would leave the bench in a state nobody asked for.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

from .scene import Scene


class CommandRejected(ValueError):
    """A servo command that must not reach the model or the hardware."""

    def __init__(self, reason: str, kind: str):
        self.kind = kind  # one of: unknown_name, non_finite, out_of_range, malformed
        super().__init__(reason)


@dataclass
class CommandValidator:
    """Checks commands against the scene's joint names and limits; counts rejections by kind."""

    scene: Scene
    rejected: dict[str, int] = field(default_factory=dict)
    accepted: int = 0

    def __post_init__(self):
        self._limits = {a.name: self.scene.joint_limits_si(a) for a in self.scene.actuators}

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(self._limits)

    def validate(self, names: Sequence[str], positions: Sequence[float]) -> dict[str, float]:
        """Return {name: position} or raise ``CommandRejected`` (and count it)."""
        try:
            command = self._check(list(names), list(positions))
        except CommandRejected as error:
            self.rejected[error.kind] = self.rejected.get(error.kind, 0) + 1
            raise
        self.accepted += 1
        return command

    def _check(self, names: list[str], positions: list[float]) -> dict[str, float]:
        if len(names) != len(positions):
            raise CommandRejected(f"{len(names)} names but {len(positions)} positions", "malformed")
        if len(set(names)) != len(names):
            raise CommandRejected(f"duplicate joint names in {names}", "malformed")
        command = {}
        for name, position in zip(names, positions):
            if name not in self._limits:
                raise CommandRejected(f"unknown joint {name!r} (scene joints: {', '.join(self._limits)})",
                                      "unknown_name")
            value = float(position)
            if not math.isfinite(value):
                raise CommandRejected(f"joint {name!r}: position is {value}", "non_finite")
            low, high = self._limits[name]
            if not low - 1e-9 <= value <= high + 1e-9:
                raise CommandRejected(f"joint {name!r}: position {value:.6g} outside [{low:.6g}, {high:.6g}]",
                                      "out_of_range")
            command[name] = min(max(value, low), high)
        return command
