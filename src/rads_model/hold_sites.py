"""Hold sites: static servo poses that make a well in the ball's surface, where a ball rests in
it, and which wells draw a ball in from which other sites.

Opening one servo's cell fully (the servo at its upper limit, every other expanding servo at the
sequence's centre) sinks the skin around that cell: the ball's centre surface (``ball_surface``,
the skin enveloped by the ball) has a local minimum near the cell, a well several millimetres
deep.  A ball in the well's basin rolls in and, slowed by its rolling resistance, comes to rest at
the bottom, where the slope is below its stiction threshold.  That is how the positioner stops and
holds a ball (``rads_control.positioning``): a physical well, not a ball left where the wave
happened to stop.

The basins are wide: on the 11x15 bench the well of a servo draws in a ball resting at the site
of the servo one row up or down (113 mm away, slopes of 0.056-0.067 on the way, three times the
ball's stiction slope), so a ball is carried from site to site by switching poses.  A site
``reaches`` the sites whose resting ball its pose draws in: a steepest descent on its static
centre surface from around the other site's rest point ends at this site's bottom, and the slope
there is at least ``TRANSFER_SLOPE_MARGIN`` times the ball's stiction slope (along a row, 150 mm,
the slopes are 0.021-0.033: marginal, and the skin's branch decides; those are not counted).

Servos opened together make wider wells: on the 11x15 bench the three servos of a lattice column
at 60 deg sink a valley along it whose bottom, at the middle row, draws in a ball resting at the
middle site of the next column (150 mm away; slopes 0.057-0.074 warm-started, 0.078 from rest),
where a single servo's well does not.  So the sites include such groups (``servo_groups``), and
the column valleys carry a ball across columns.

Leaving a site needs a release first.  With backlash the cells around an opened servo stay open
after it closes (rings of cells: 41.5 and 36.9 deg around a servo back at 30 from 60), so a
ring-shaped well stays around the old one and holds the ball.  The release swings the old servo
below and above the centre by whole tolerances, ``centre - k tol, centre + (k - 1) tol, ...,
centre`` for ``k`` rings, which sets every ring back to the centre (tested on the play operator),
the last swing in two halves; then the new site's pose opens its well.  On the headless bench
(the four kinds of transfer of the 11x15 bench, outer to middle row and back, in the centre and a
side column, at 5, 10, 15 and 20 Hz surfaces) this carried the ball over in 16 transfers of 16;
the last swing in one step, in 14 (from an outer row's centre site the ball stopped 15-25 mm off
it, towards the frame, where the skin is too level); a release of one ring only, in 2 of 8 (at 10
and 20 Hz); opening the new servo to 45 deg before and during the release, in 4 of 8; each step
0.4 s instead of 0.5 s (the servos' 120 deg/s need 0.44 s for the largest swing), in 4 of 8.

``hold_sites`` computes, for each expanding servo, its pose, the bottom of its well (the local
minimum of the static centre surface reached by descent from the servo's cell; SI), the well's
depth (the lowest point of a circle ``RIM_M`` around the bottom, above it), its release
(``release_poses``) and the sites it reaches.  Solved with the net at the ``net`` level from the
rest state, as a design is, so the sites depend on the scene alone.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np
from scipy.optimize import minimize

from .ball import BallParameters
from .ball_surface import CentreSurface
from .lattice_model import LatticeModel
from .scene import Scene, sequence_centre_deg
from .surface import SurfaceModel

#: Radius (m) of the circle around a well's bottom on which its depth is measured.
RIM_M = 0.05
#: A well reaches another site only where the slope around that site is this many times the ball's
#: stiction slope (a transfer that does not hang on the skin's branch in the dead band).
TRANSFER_SLOPE_MARGIN = 2.0
#: Length of one step of the steepest descent (m), at most so many steps, from so many points on a
#: circle of ``DESCENT_START_M`` around a site's rest point (a ball is never at the exact bottom).
DESCENT_STEP_M = 1e-3
DESCENT_STEPS = 600
DESCENT_STARTS = 8
DESCENT_START_M = 0.005


class HoldSiteError(ValueError):
    """The scene has no ball, no sequence or no expanding servos to make wells with."""


@dataclass(frozen=True)
class Pose:
    """A static command of the expanding servos (servo name -> angle, deg)."""

    name: str
    servo_deg: tuple[tuple[str, float], ...]

    def __str__(self) -> str:
        return self.name

    def targets_rad(self) -> dict[str, float]:
        """The pose as servo targets, rad."""
        return {name: math.radians(deg) for name, deg in self.servo_deg}


@dataclass(frozen=True)
class HoldSite(Pose):
    """A servo's well: its pose, where a ball rests in it (m, lattice frame), how deep it is (m), the
    poses that release it (first to last), the sites whose resting ball its well draws in and the
    servos it opens (none given: one)."""

    rest_xy_m: tuple[float, float]
    depth_m: float
    release: tuple[Pose, ...] = ()
    reaches: tuple[str, ...] = ()
    opened: tuple[str, ...] = ()

    def __str__(self) -> str:
        return f"hold at {self.name}"


def _members(names: str | Sequence[str]) -> tuple[str, ...]:
    return (names,) if isinstance(names, str) else tuple(names)


def site_pose(scene: Scene, names: str | Sequence[str]) -> dict[str, float]:
    """The pose (deg) that makes the well of servo ``names`` (or of several servos together): each of
    them at its upper limit, every other expanding servo at the sequence's centre (within its limits)."""
    members, centre = _members(names), sequence_centre_deg(scene)
    pose = {}
    for actuator in scene.expanding_actuators:
        low, high = scene.expanding_limits_deg(actuator)
        pose[actuator.name] = float(high if actuator.name in members else min(max(centre, low), high))
    return pose


def release_poses(scene: Scene, names: str | Sequence[str], label: str | None = None) -> tuple[Pose, ...]:
    """The poses that take the rings of open cells left around servo ``names`` (one or several, which
    swing together) back to the centre (see the module docstring), within the servos' limits, every
    other servo at the centre.  ``label``: the well's name in the poses' names (default the servo's)."""
    members = _members(names)
    pose = site_pose(scene, members)
    opened, centre = max(pose[m] for m in members), sequence_centre_deg(scene)
    tolerance = math.degrees(scene.cell.tolerance_rad)
    rings = max(0, math.ceil((opened - centre) / tolerance) - 1)
    angles = [centre + (-1) ** (rings - k + 1) * k * tolerance for k in range(rings, 0, -1)]
    if angles:  # the last swing back to the centre in two halves: the ball rides out the old well's end
        angles.append((angles[-1] + centre) / 2)
    angles.append(centre)
    limits = {m: scene.expanding_limits_deg(scene.actuator(m)) for m in members}
    return tuple(Pose(f"release {label or members[0]} {i + 1}/{len(angles)}",
                      tuple(dict(pose, **{m: float(min(max(angle, limits[m][0]), limits[m][1]))
                                          for m in members}).items()))
                 for i, angle in enumerate(angles))


def servo_groups(scene: Scene) -> dict[str, tuple[str, ...]]:
    """The wells to try: each expanding servo alone (by its name), then the servos that share a
    lattice column (``column C servos``) and those that share a lattice row (``row R servos``), where
    there are two or more."""
    servos = scene.expanding_actuators
    groups = {a.name: (a.name,) for a in servos}
    for axis, word in ((1, "column"), (0, "row")):
        for index in sorted({a.cell[axis] for a in servos}):
            members = tuple(a.name for a in servos if a.cell[axis] == index)
            if len(members) > 1:
                groups[f"{word} {index} servos"] = members
    return groups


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


def descent_ends(surface: CentreSurface, starts_xy_m: np.ndarray, stop_slope: float) -> np.ndarray:
    """Where steepest descents on a static centre surface from ``starts_xy_m`` (n, 2) m end: steps of
    ``DESCENT_STEP_M`` down the slope until it is below ``stop_slope`` (a ball at rest stays there)."""
    xy = np.array(starts_xy_m, dtype=float).reshape(-1, 2)
    x_min, x_max, y_min, y_max = surface.grid.bounds
    for _ in range(DESCENT_STEPS):
        point = surface.evaluate(xy[:, 0], xy[:, 1], np.zeros(len(xy)))
        slope = np.hypot(point.hx, point.hy)
        moving = slope >= stop_slope
        if not moving.any():
            break
        step = DESCENT_STEP_M / np.maximum(slope, 1e-300)
        xy[moving, 0] -= (step * point.hx)[moving]
        xy[moving, 1] -= (step * point.hy)[moving]
        xy[:, 0], xy[:, 1] = np.clip(xy[:, 0], x_min, x_max), np.clip(xy[:, 1], y_min, y_max)
    return xy


def hold_sites(scene: Scene) -> list[HoldSite]:
    """The hold sites (see the module docstring): every expanding servo's, in the scene's servo
    order, then those of the groups of ``servo_groups``."""
    if scene.ball is None or scene.sequence is None or not scene.expanding_actuators:
        raise HoldSiteError(f"scene {scene.name!r}: hold sites need a ball, a sequence and expanding servos")
    surface = SurfaceModel(scene, "net")
    around = np.linspace(0.0, 2 * math.pi, 24, endpoint=False)
    wells = []
    groups = servo_groups(scene)
    for name, members in groups.items():
        pose = site_pose(scene, members)
        centres = pose_centres_m(scene, pose, surface)
        centre = CentreSurface.static(centres, scene.ball.radius_m)

        def height(xy: np.ndarray) -> float:
            return float(centre.evaluate(xy[0], xy[1], 0.0).h[0])

        cell = scene.actuator(members[len(members) // 2]).cell
        start = centres[cell[0], cell[1], :2]  # the (middle) servo's cell, as solved
        bottom = minimize(height, start, method="Nelder-Mead", options={"xatol": 1e-5, "fatol": 1e-10}).x
        rim = centre.evaluate(bottom[0] + RIM_M * np.cos(around), bottom[1] + RIM_M * np.sin(around),
                              np.zeros_like(around)).h
        wells.append((name, pose, centre, bottom, float(rim.min() - height(bottom))))
    stiction = BallParameters.from_scene(scene.ball).rest_slope
    spokes = np.linspace(0.0, 2 * math.pi, DESCENT_STARTS, endpoint=False)
    ring = DESCENT_START_M * np.column_stack([np.cos(spokes), np.sin(spokes)])
    sites = []
    for name, pose, centre, bottom, depth in wells:
        reaches = []
        for other, _pose, _centre, other_bottom, _depth in wells:
            if other == name:
                continue
            starts = other_bottom + ring
            point = centre.evaluate(starts[:, 0], starts[:, 1], np.zeros(len(starts)))
            steep = np.hypot(point.hx, point.hy).min() >= TRANSFER_SLOPE_MARGIN * stiction
            ends = descent_ends(centre, starts, stiction)
            if steep and np.hypot(*(ends - bottom).T).max() <= DESCENT_START_M:
                reaches.append(other)
        sites.append(HoldSite(name, tuple(pose.items()), (float(bottom[0]), float(bottom[1])), depth,
                              release_poses(scene, groups[name], name), tuple(reaches), groups[name]))
    return sites


def route(sites: list[HoldSite] | tuple[HoldSite, ...], start: str, goal: str) -> Optional[list[HoldSite]]:
    """The shortest chain of sites from ``start`` to ``goal`` (both included) along ``reaches``, or
    None if the goal's well cannot be reached from the start's by switching poses."""
    by_name = {s.name: s for s in sites}
    previous: dict[str, Optional[str]] = {start: None}
    queue = deque([start])
    while queue and goal not in previous:
        here = queue.popleft()
        for site in sites:
            if here in site.reaches and site.name not in previous:
                previous[site.name] = here
                queue.append(site.name)
    if goal not in previous:
        return None
    chain = [goal]
    while previous[chain[-1]] is not None:
        chain.append(previous[chain[-1]])
    return [by_name[n] for n in reversed(chain)]
