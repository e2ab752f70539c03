"""Inverse design of servo angles: the lattice skin conforming to a target profile (ROS-free).

The target gives a height at each cell centre: a profile along x (a NACA ``.dat`` file's
upper surface scaled to the lattice's x span, or a polyline in mm) the same for every
row, or any height map.  The forward model is the
whole stack's: servo angles -> cell angles (the backlash play operator, from the scene's
initial state, so a design does not depend on a history) -> the lattice net's equilibrium
(the ``net`` level), warm-started from the previous evaluation.  The angles are
fitted within the servo limits by bounded least squares on the heights at every cell
centre.  The Jacobian needs no extra solve: each servo's pitch change (the play operator
and the pitch law, by a finite difference) moves the equilibrium as the implicit function
theorem says (``NetSolver.pitch_response``: the Hessian at the equilibrium factored once for
all servos).  Where that Hessian is not positive definite, each column is one solve warm
from the current equilibrium instead.  Where the fit asks for angles the lattice cannot
take (two servos too far apart for the cells between them), it is evaluated at the last
angles on the way there that the lattice can take, and the design reports those.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.optimize import least_squares

from .kinematics import InfeasibleActuationError
from .lattice_model import LatticeModel
from .net_solver import NetShape, NetSolverError
from .scene import Scene
from .surface import NET_TOLERANCE, net_for_scene, pitch_mm


#: Servo angle step of the pitch's finite difference in the Jacobian, deg.
STEP_DEG = 0.05
#: Bisections onto the edge of what the lattice can take, when the fit asks for more.
FEASIBLE_BISECTIONS = 20


class ServoDesignError(ValueError):
    """The scene has no servos to design with."""


@dataclass
class ServoDesign:
    servo_deg: dict[str, float]
    shape: NetShape
    target_mm: np.ndarray  # (rows, cols) target height at each cell centre
    rms_mm: float
    max_mm: float
    solves: int  # forward solves of the net
    factorizations: int  # sparse Cholesky factorizations, in the solves and the Jacobians


def profile_target(along_mm: np.ndarray, height_mm: np.ndarray) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """A target that is one profile along x (from the lattice's low-x side), the same on every row."""
    def heights(x_mm: np.ndarray, _y_mm: np.ndarray) -> np.ndarray:
        return np.interp(x_mm - x_mm.min(), along_mm, height_mm)
    return heights


def design_servos(scene: Scene, target: Callable[[np.ndarray, np.ndarray], np.ndarray],
                  max_iterations: int = 30, progress: Callable[[], None] | None = None) -> ServoDesign:
    """Servo angles (deg, within their limits) whose predicted skin is nearest the target.

    ``target(x_mm, y_mm)`` gives the wanted height at the cell centres (arrays (rows, cols)).
    The Jacobian comes from the equilibrium's response to the servos' pitch changes (see the
    module docstring).  ``progress()`` after each forward solve of the net.
    """
    servos = scene.expanding_actuators
    if not servos:
        raise ServoDesignError(f"{scene.name}: no expanding servos to design")
    net = net_for_scene(scene)
    limits = np.array([scene.expanding_limits_deg(a) for a in servos], dtype=float)
    start = np.clip(math.degrees(scene.cell.initial_angle_rad), limits[:, 0], limits[:, 1])
    # the last evaluation: the angles asked for, the angles the lattice took, their pitch and equilibrium
    current: dict[str, object] = {"asked": None, "angles": start, "pitch": None, "shape": None}
    solves = 0

    model = LatticeModel(scene)

    def pitch(angles_deg: np.ndarray) -> np.ndarray:
        """The pitch the servo angles give; raises ``InfeasibleActuationError`` if the lattice cannot take them."""
        model.reset()  # from the initial state: one design, one lattice
        model.command({a.name: math.radians(v) for a, v in zip(servos, angles_deg)})
        return pitch_mm(scene, model.cell_angles_rad)

    def realizable(angles_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(angles, pitch): the angles themselves, or, where the lattice cannot take them (two servos
        too far apart for the cells between them), the last point it can take on the way there from
        the angles of the last evaluation."""
        try:
            return angles_deg, pitch(angles_deg)
        except InfeasibleActuationError:
            good, bad = current["angles"], angles_deg
            for _ in range(FEASIBLE_BISECTIONS):
                middle = (good + bad) / 2
                try:
                    pitch(middle)
                    good = middle
                except InfeasibleActuationError:
                    bad = middle
            return good, pitch(good)

    def solve(cell_pitch_mm: np.ndarray, previous: NetShape | None) -> NetShape:
        nonlocal solves
        solves += 1
        if progress is not None:
            progress()
        # the tight level: the Jacobian linearizes about a real equilibrium (net_coarse stops on
        # the flat start, where gravity alone is below its force tolerance)
        return net.solve(cell_pitch_mm, previous=previous, tolerance=NET_TOLERANCE["net"])

    def error(positions_mm: np.ndarray) -> np.ndarray:
        return (positions_mm[..., 2] - target(positions_mm[..., 0], positions_mm[..., 1])).ravel()

    def residual(angles_deg: np.ndarray) -> np.ndarray:
        angles, pitch_now = realizable(angles_deg)
        shape = solve(pitch_now, current["shape"])
        current.update(asked=angles_deg.copy(), angles=angles, pitch=pitch_now, shape=shape)
        return error(shape.positions_mm)

    def jacobian(angles_deg: np.ndarray) -> np.ndarray:
        if current["asked"] is None or not np.array_equal(current["asked"], angles_deg):
            residual(angles_deg)
        angles, base_pitch, base_shape = current["angles"], current["pitch"], current["shape"]
        base = error(base_shape.positions_mm)
        steps, changes = [], []
        for i in range(len(servos)):  # a step each servo can take, up (or down at its limit or a coupling)
            for step in (STEP_DEG, -STEP_DEG):
                moved = angles + step * np.eye(len(servos))[i]
                if limits[i, 0] <= moved[i] <= limits[i, 1]:
                    try:
                        changes.append(pitch(moved) - base_pitch)
                        steps.append(step)
                        break
                    except InfeasibleActuationError:
                        continue
            else:
                changes.append(np.zeros_like(base_pitch))  # held by its neighbours both ways
                steps.append(STEP_DEG)
        try:
            response = net.pitch_response(base_shape, base_pitch, np.stack(changes))
            positions = base_shape.positions_mm + response  # the linearized equilibrium after each servo's step
        except NetSolverError:  # not at a minimum: one solve per servo
            positions = [solve(base_pitch + change, base_shape).positions_mm for change in changes]
        return np.column_stack([(error(p) - base) / step for p, step in zip(positions, steps)])

    fitted = least_squares(residual, start, jac=jacobian, bounds=(limits[:, 0], limits[:, 1]), xtol=1e-3,
                           ftol=1e-4, max_nfev=max_iterations)
    if current["asked"] is None or not np.array_equal(current["asked"], fitted.x):
        residual(fitted.x)
    angles, shape = current["angles"], current["shape"]
    wanted = target(shape.positions_mm[..., 0], shape.positions_mm[..., 1])
    miss = shape.heights_mm - wanted
    return ServoDesign({a.name: float(v) for a, v in zip(servos, angles)}, shape, wanted,
                       float(np.sqrt(np.mean(miss ** 2))), float(np.abs(miss).max()), solves,
                       net.factorizations)
