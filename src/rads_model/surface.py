"""The surface at a chosen fidelity level: cell-centre positions from the cell angles.

The geometric level lays cells out in the plane with the scene's pitch law (by default
the paper's, pitch = L + 10 mm (alpha - 1)), accumulated along rows and columns, and
lifts cells driven by linear stages to their stage height: no gravity, bending or
boundary mechanics.  The net levels solve the lattice net (``net_solver``: rigid cells
bending at their joints; the centres are returned, the joints stay in ``SurfaceModel.last``,
which also warm-starts the next solve).
"""

from __future__ import annotations

import numpy as np

from .net_solver import NetParameters, NetSolver
from .relations import bend_limit_rad
from .scene import Scene


def cell_centres_m(scene: Scene, cell_angles_rad: np.ndarray, stage_heights_m: dict | None = None) -> np.ndarray:
    """(rows, cols, 3) cell centres in the lattice frame (x along columns, y along rows, z up), metres."""
    pitch = pitch_mm(scene, cell_angles_rad) * 1e-3
    # A cell's centre sits half its own pitch past the end of the previous cells.
    x = np.cumsum(pitch, axis=1) - pitch / 2
    y = np.cumsum(pitch, axis=0) - pitch / 2
    z = np.zeros_like(x)
    for actuator in scene.actuators:
        if actuator.kind == "linear" and stage_heights_m and actuator.name in stage_heights_m:
            z[actuator.cell] = stage_heights_m[actuator.name]
    return np.stack([x, y, z], axis=-1)


#: Surface fidelity levels, fastest first: the geometric layout, the net solved to a coarse
#: force tolerance, and the net solved tight.
FIDELITIES = ("geometric", "net_coarse", "net")
NET_TOLERANCE = {"net_coarse": 1e-4, "net": 1e-8}
#: The default level of the model node and the launcher: ``surface_level`` picks one for the scene.
AUTO = "auto"
#: The level ``auto`` gives a scene with a ball: the geometric layout is flat (only linear stages
#: lift cells), so a ball on it never moves.
BALL_FIDELITY = "net_coarse"
#: Height of the dome a net on a table starts from when it starts cold, mm.
TABLE_START_MM = 20.0


def surface_level(scene: Scene, fidelity: str = AUTO) -> str:
    """The fidelity level to run: ``fidelity`` itself, or for ``auto`` the net (``BALL_FIDELITY``) when
    the scene has a ball and the geometric layout otherwise."""
    if fidelity == AUTO:
        return BALL_FIDELITY if scene.ball is not None else "geometric"
    if fidelity not in FIDELITIES:
        raise ValueError(f"fidelity must be {AUTO} or one of {FIDELITIES}, got {fidelity!r}")
    return fidelity


def pitch_mm(scene: Scene, cell_angles_rad: np.ndarray) -> np.ndarray:
    """Per-cell pitch from the cell angles (the scene's pitch law; by default the paper's), mm."""
    return scene.pitch_law.pitch_mm(scene.angle_law.alpha(cell_angles_rad), scene.cell.side_mm)


def net_for_scene(scene: Scene, parameters: NetParameters | None = None) -> NetSolver:
    """The net of a scene: its boundary, its frame at the initial cell angle, its linear stages."""
    if parameters is None:
        parameters = NetParameters(dead_band_rad=float(bend_limit_rad(scene.cell.backlash_mm,
                                                                      scene.cell.thickness_mm)),
                                   floor_mm=0.0 if scene.boundary.table else None)
    boundary = scene.boundary
    frame = float(pitch_mm(scene, np.array(scene.cell.initial_angle_rad)))
    stages = tuple(a.cell for a in scene.actuators if a.kind == "linear")
    return NetSolver(scene.lattice.rows, scene.lattice.cols,
                     {side: getattr(boundary, side) for side in ("x_min", "x_max", "y_min", "y_max")},
                     frame, parameters, boundary.end_to_end_mm, stages)


class SurfaceModel:
    """Cell centres at a chosen fidelity level, warm-starting the net from the last solve."""

    def __init__(self, scene: Scene, fidelity: str = "geometric"):
        if fidelity not in FIDELITIES:
            raise ValueError(f"fidelity must be one of {FIDELITIES}, got {fidelity!r}")
        self.scene, self.fidelity = scene, fidelity
        self.net = net_for_scene(scene) if fidelity != "geometric" else None
        self._stages = [a.name for a in scene.actuators if a.kind == "linear"]
        self.last = None

    def centres_m(self, cell_angles_rad: np.ndarray, stage_heights_m: dict | None = None) -> np.ndarray:
        """(rows, cols, 3) cell centres, metres.

        Raises ``NetSolverError`` if the net does not converge; the next call then starts cold.
        """
        if self.net is None:
            return cell_centres_m(self.scene, cell_angles_rad, stage_heights_m)
        heights = [1e3 * (stage_heights_m or {}).get(name, 0.0) for name in self._stages]
        previous, self.last = self.last, None
        self.last = self.net.solve(pitch_mm(self.scene, cell_angles_rad), previous=previous,
                                   start_heights_mm=None if previous else self._cold_start_mm(),
                                   held_heights_mm=heights, tolerance=NET_TOLERANCE[self.fidelity])
        return self.last.positions_mm * 1e-3

    def _cold_start_mm(self) -> np.ndarray | None:
        """On a table, start from a low dome: the flat, compressed net is a saddle the table props up."""
        if not self.scene.boundary.table:
            return None
        rows, cols = self.scene.lattice.rows, self.scene.lattice.cols
        across = np.sin(np.pi * (np.arange(rows) + 1) / (rows + 1)) if rows > 1 else np.ones(1)
        along = np.sin(np.pi * np.arange(cols) / max(cols - 1, 1))
        return TABLE_START_MM * np.outer(across, along)
