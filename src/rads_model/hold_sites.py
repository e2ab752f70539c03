"""Hold sites: static servo poses that make a well in the ball's surface, and where a ball rests in it.

Opening one servo's cell past the others' (the servo at ``centre + amplitude`` of the scene's
sequence, every other servo at the centre) sinks the skin around that cell: the ball's centre
surface (``ball_surface``, the skin enveloped by the ball) has a local minimum near the cell, a
well a few millimetres deep.  A ball in the well's basin rolls in and, slowed by its rolling
resistance, comes to rest at the bottom, where the slope is below its stiction threshold.  That
is how the positioner stops and holds a ball (``rads_control.positioning``): a physical well,
not a ball left where the wave happened to stop.

``hold_sites`` computes, for each expanding servo, its pose, the bottom of its well (the local
minimum of the static centre surface reached by descent from the servo's cell; SI) and the
well's depth (the lowest point of a circle ``RIM_M`` around the bottom, above it).  Solved with
the net at the ``net`` level from the rest state, as a design is, so the sites depend on the
scene alone.  Random poses on the 11x15 bench make their deepest well next to a servo's cell in
976 of 1500 tries (the others have no well deeper than 1 mm): the sites are the places a ball
can be held.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from .ball_surface import CentreSurface
from .lattice_model import LatticeModel
from .scene import Scene
from .surface import SurfaceModel

#: Radius (m) of the circle around a well's bottom on which its depth is measured.
RIM_M = 0.05


class HoldSiteError(ValueError):
    """The scene has no ball, no sequence or no expanding servos to make wells with."""


@dataclass(frozen=True)
class HoldSite:
    """A servo's well: the pose (servo name -> angle, deg), where a ball rests in it (m, lattice
    frame) and how deep it is (m)."""

    name: str
    servo_deg: tuple[tuple[str, float], ...]
    rest_xy_m: tuple[float, float]
    depth_m: float

    def __str__(self) -> str:
        return f"hold at {self.name}"

    def targets_rad(self) -> dict[str, float]:
        """The pose as servo targets, rad."""
        return {name: math.radians(deg) for name, deg in self.servo_deg}


def site_pose(scene: Scene, name: str) -> dict[str, float]:
    """The pose (deg) that makes the well at servo ``name``: it at the sequence's centre plus its
    amplitude (within its limits), every other expanding servo at the centre."""
    sequence = scene.sequence
    centre = math.degrees(scene.cell.initial_angle_rad) if sequence.centre_deg is None else sequence.centre_deg
    pose = {}
    for actuator in scene.expanding_actuators:
        low, high = scene.expanding_limits_deg(actuator)
        angle = centre + sequence.amplitude_deg if actuator.name == name else centre
        pose[actuator.name] = float(min(max(angle, low), high))
    return pose


def pose_centres_m(scene: Scene, pose_deg: dict[str, float], surface: SurfaceModel | None = None) -> np.ndarray:
    """The cell centres (rows, cols, 3) m under a pose (deg), solved from the scene's rest state."""
    model = LatticeModel(scene)
    model.command({name: math.radians(value) for name, value in pose_deg.items()})
    surface = surface or SurfaceModel(scene, "net")
    surface.last = None  # from the rest state, not the last pose
    return surface.centres_m(model.cell_angles_rad)


def pose_surface(scene: Scene, pose_deg: dict[str, float], surface: SurfaceModel | None = None) -> CentreSurface:
    """The static centre surface of the ball under a pose (deg), from the scene's rest state."""
    return CentreSurface.static(pose_centres_m(scene, pose_deg, surface), scene.ball.radius_m)


def hold_sites(scene: Scene) -> list[HoldSite]:
    """Every expanding servo's hold site (see the module docstring), in the scene's servo order."""
    if scene.ball is None or scene.sequence is None or not scene.expanding_actuators:
        raise HoldSiteError(f"scene {scene.name!r}: hold sites need a ball, a sequence and expanding servos")
    surface = SurfaceModel(scene, "net")
    around = np.linspace(0.0, 2 * math.pi, 24, endpoint=False)
    sites = []
    for actuator in scene.expanding_actuators:
        pose = site_pose(scene, actuator.name)
        centres = pose_centres_m(scene, pose, surface)
        centre = CentreSurface.static(centres, scene.ball.radius_m)

        def height(xy: np.ndarray) -> float:
            return float(centre.evaluate(xy[0], xy[1], 0.0).h[0])

        start = centres[actuator.cell[0], actuator.cell[1], :2]  # the servo's cell, as solved
        bottom = minimize(height, start, method="Nelder-Mead", options={"xatol": 1e-5, "fatol": 1e-10}).x
        rim = centre.evaluate(bottom[0] + RIM_M * np.cos(around), bottom[1] + RIM_M * np.sin(around),
                              np.zeros_like(around)).h
        sites.append(HoldSite(actuator.name, tuple(pose.items()), (float(bottom[0]), float(bottom[1])),
                              float(rim.min() - height(bottom))))
    return sites
