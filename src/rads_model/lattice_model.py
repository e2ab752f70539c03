"""The kinematic model of a scene: servo names in, per-cell angles out (radians)."""

from __future__ import annotations

from typing import Mapping

import numpy as np

from .kinematics import BacklashLattice, KinematicsError, LatticeGraph, PlayOperator
from .scene import Scene


class UnknownServoError(KinematicsError):
    """A command names a servo the scene does not have."""


class LatticeModel:
    """Stateful predictor of cell angles for a scene's expanding servos and locks.

    Servos not named in a command keep their last commanded angle (initially
    the cell's initial angle, clipped to the servo's limits).  Locks are
    pinned at their angle for ever.
    """

    def __init__(self, scene: Scene):
        self.scene = scene
        self.servos = scene.expanding_actuators
        self.servo_names = tuple(a.name for a in self.servos)
        cells = [a.cell for a in self.servos] + [lock.cell for lock in scene.locks]
        labels = list(self.servo_names) + [f"lock at cell {list(lock.cell)}" for lock in scene.locks]
        self.operator = PlayOperator(LatticeGraph(scene.lattice.rows, scene.lattice.cols), cells,
                                     scene.cell.tolerance_rad, scene.cell.angle_min_rad,
                                     scene.cell.angle_max_rad, labels)
        initial = scene.cell.initial_angle_rad
        self.servo_targets_rad = np.array([np.clip(initial, *scene.joint_limits_si(a)) for a in self.servos])
        self._lock_angles_rad = np.array([lock.angle_rad for lock in scene.locks])
        self._servo_index = {name: i for i, name in enumerate(self.servo_names)}
        self.lattice = BacklashLattice(self.operator, initial)
        self.lattice.step(self._pinned(self.servo_targets_rad))
        self._initial = (self.servo_targets_rad.copy(), self.lattice.state_rad.copy())

    def reset(self) -> None:
        """Back to the scene's initial state, as a new model starts (no history)."""
        targets, state = self._initial
        self.servo_targets_rad, self.lattice.state_rad = targets.copy(), state.copy()

    def _pinned(self, servo_angles: np.ndarray) -> np.ndarray:
        return np.concatenate([servo_angles, self._lock_angles_rad])

    @property
    def cell_angles_rad(self) -> np.ndarray:
        """Current cell angles, shape (rows, cols), radians."""
        return self.lattice.state_rad

    def command(self, servo_angles_rad: Mapping[str, float]) -> np.ndarray:
        """Apply named servo angles (radians) and return the new cell angles.

        Raises ``UnknownServoError`` for names the scene lacks and the
        kinematic errors for NaN, out-of-range or infeasible angles; on error
        the model state is unchanged.
        """
        targets = self.servo_targets_rad.copy()
        for name, angle in servo_angles_rad.items():
            if name not in self._servo_index:
                known = ", ".join(self.servo_names) or "none"
                raise UnknownServoError(f"unknown servo {name!r} (scene servos: {known})")
            targets[self._servo_index[name]] = angle
        state = self.lattice.step(self._pinned(targets))
        self.servo_targets_rad = targets
        return state

    def dilation(self) -> np.ndarray:
        """Per-cell dilation factor alpha from the scene's angle law."""
        return np.asarray(self.scene.angle_law.alpha(self.cell_angles_rad))
