"""Inverse design of servo angles: the lattice skin conforming to a target profile (ROS-free).

The target gives a height at each cell centre: a profile along x (a NACA ``.dat`` file's
upper surface scaled to the lattice's x span, or a polyline in mm) the same for every
row, or any height map.  The forward model is the
whole stack's: servo angles -> cell angles (the backlash play operator, from the scene's
initial state, so a design does not depend on a history) -> the lattice net's equilibrium
(the ``net_coarse`` level), warm-started from the previous evaluation.  The angles are
fitted within the servo limits by bounded least squares on the heights at every cell
centre; each Jacobian column is one solve warm from the current equilibrium.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.optimize import least_squares

from .lattice_model import LatticeModel
from .net_solver import NetShape
from .scene import Scene
from .surface import NET_TOLERANCE, net_for_scene, pitch_mm


#: Servo angle step of the finite-difference Jacobian, deg.
STEP_DEG = 0.05


class ServoDesignError(ValueError):
    """The scene has no servos to design with."""


@dataclass
class ServoDesign:
    servo_deg: dict[str, float]
    shape: NetShape
    target_mm: np.ndarray  # (rows, cols) target height at each cell centre
    rms_mm: float
    max_mm: float
    solves: int


def profile_target(along_mm: np.ndarray, height_mm: np.ndarray) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """A target that is one profile along x (from the lattice's low-x side), the same on every row."""
    def heights(x_mm: np.ndarray, _y_mm: np.ndarray) -> np.ndarray:
        return np.interp(x_mm - x_mm.min(), along_mm, height_mm)
    return heights


def design_servos(scene: Scene, target: Callable[[np.ndarray, np.ndarray], np.ndarray],
                  max_iterations: int = 30) -> ServoDesign:
    """Servo angles (deg, within their limits) whose predicted skin is nearest the target.

    ``target(x_mm, y_mm)`` gives the wanted height at the cell centres (arrays (rows, cols)).
    The Jacobian comes from one solve per servo, each warm from the current equilibrium.
    """
    servos = scene.expanding_actuators
    if not servos:
        raise ServoDesignError(f"{scene.name}: no expanding servos to design")
    net = net_for_scene(scene)
    limits = np.array([scene.expanding_limits_deg(a) for a in servos], dtype=float)
    current: dict[str, object] = {"angles": None, "shape": None}
    solves = 0

    def solve(angles_deg: np.ndarray, previous: NetShape | None) -> NetShape:
        nonlocal solves
        solves += 1
        model = LatticeModel(scene)  # from the initial state: one design, one lattice
        model.command({a.name: math.radians(v) for a, v in zip(servos, angles_deg)})
        # net_coarse: within microns of the tight solve, far below the Jacobian's height steps
        return net.solve(pitch_mm(scene, model.cell_angles_rad), previous=previous,
                         tolerance=NET_TOLERANCE["net_coarse"])

    def error(shape: NetShape) -> np.ndarray:
        return (shape.heights_mm - target(shape.positions_mm[..., 0], shape.positions_mm[..., 1])).ravel()

    def residual(angles_deg: np.ndarray) -> np.ndarray:
        current["shape"] = solve(angles_deg, current["shape"])
        current["angles"] = angles_deg.copy()
        return error(current["shape"])

    def jacobian(angles_deg: np.ndarray) -> np.ndarray:
        if current["angles"] is None or not np.array_equal(current["angles"], angles_deg):
            residual(angles_deg)
        base_shape, base = current["shape"], error(current["shape"])
        columns = []
        for i in range(len(servos)):
            step = STEP_DEG if angles_deg[i] + STEP_DEG <= limits[i, 1] else -STEP_DEG
            moved = angles_deg.copy()
            moved[i] += step
            columns.append((error(solve(moved, base_shape)) - base) / step)
        return np.column_stack(columns)

    start = np.clip(math.degrees(scene.cell.initial_angle_rad), limits[:, 0], limits[:, 1])
    fitted = least_squares(residual, start, jac=jacobian, bounds=(limits[:, 0], limits[:, 1]), xtol=1e-3,
                           ftol=1e-4, max_nfev=max_iterations)
    shape = solve(fitted.x, current["shape"])
    wanted = target(shape.positions_mm[..., 0], shape.positions_mm[..., 1])
    miss = shape.heights_mm - wanted
    return ServoDesign({a.name: float(v) for a, v in zip(servos, fitted.x)}, shape, wanted,
                       float(np.sqrt(np.mean(miss ** 2))), float(np.abs(miss).max()), solves)
