"""Cell-centre positions of the surface from the cell angles (fast geometric level).

The geometric estimate lays cells out in the plane with the paper's pitch law,
pitch = L + 10 mm (alpha - 1), accumulated along rows and columns, and lifts
cells driven by linear stages to their stage height.  It is the cheapest
fidelity level; it has no gravity, bending or boundary mechanics.
"""

from __future__ import annotations

import numpy as np

from .scene import Scene

#: The paper's pitch growth per unit of dilation, metres.
PITCH_GAIN_M = 0.010


def cell_centres_m(scene: Scene, cell_angles_rad: np.ndarray, stage_heights_m: dict | None = None) -> np.ndarray:
    """(rows, cols, 3) cell centres in the lattice frame (x along columns, y along rows, z up), metres."""
    alpha = np.asarray(scene.angle_law.alpha(cell_angles_rad), dtype=float)
    pitch = scene.cell.side_m + PITCH_GAIN_M * (alpha - 1.0)
    # A cell's centre sits half its own pitch past the end of the previous cells.
    x = np.cumsum(pitch, axis=1) - pitch / 2
    y = np.cumsum(pitch, axis=0) - pitch / 2
    z = np.zeros_like(x)
    for actuator in scene.actuators:
        if actuator.kind == "linear" and stage_heights_m and actuator.name in stage_heights_m:
            z[actuator.cell] = stage_heights_m[actuator.name]
    return np.stack([x, y, z], axis=-1)
