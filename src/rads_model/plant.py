"""Simulated servos: positions move toward their targets at the scene's rate limits.

This is the part of the plant that stands in for the hardware's servo loop;
its state is what the driver would report as measured positions/velocities.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from .scene import Scene


class ServoPlant:
    """Rate-limited first-order servos, SI units (rad or m, per second)."""

    def __init__(self, scene: Scene):
        self.names = tuple(a.name for a in scene.actuators)
        initial = []
        for actuator in scene.actuators:
            low, high = scene.joint_limits_si(actuator)
            start = scene.cell.initial_angle_rad if actuator.kind == "expanding" else low
            initial.append(min(max(start, low), high))
        self.positions = np.array(initial, dtype=float)
        self.targets = self.positions.copy()
        self.velocities = np.zeros_like(self.positions)
        self.max_speed = np.array([scene.max_speed_si(a) for a in scene.actuators])
        self._index = {name: i for i, name in enumerate(self.names)}

    def set_targets(self, command: Mapping[str, float]) -> None:
        """Targets for named joints (validated beforehand); others keep theirs."""
        for name, value in command.items():
            self.targets[self._index[name]] = value

    def set_measured(self, positions: Mapping[str, float]) -> None:
        """Adopt measured positions (predictor mode): no motion model in between."""
        for name, value in positions.items():
            self.positions[self._index[name]] = self.targets[self._index[name]] = value

    def advance(self, dt_s: float) -> np.ndarray:
        """Move every servo toward its target for ``dt_s`` seconds; return positions."""
        if not np.isfinite(dt_s) or dt_s < 0:
            raise ValueError(f"dt_s must be a finite, non-negative time step, got {dt_s}")
        step = np.clip(self.targets - self.positions, -self.max_speed * dt_s, self.max_speed * dt_s)
        self.positions = self.positions + step
        self.velocities = step / dt_s if dt_s > 0 else np.zeros_like(step)
        return self.positions

    def position(self, name: str) -> float:
        return float(self.positions[self._index[name]])
