#!/usr/bin/env python3
"""The washboard question: the lattice net against rigid cells with corner joints.

Run: ``.venv/bin/python benchmarks/washboard.py`` (a few minutes; on demand, not a test).

1. A row expanded between unexpanded rows (7x11, suspended sides, frame at 30 deg, row 3
   at 45 deg: 5.7 % too long), for dead bands of 30.26 (the scene's arctan(b/t)), 8 and 4 deg:
   the net (lowest energy of three cold starts: flat, a low dome down, up) and the rigid
   cells (``rads_model.rigid_cells``) from a slight rocking and from flat.
2. The net's Hessian at the flat, compressed state: its most unstable modes.
3. The ball bench (11x15) with the travelling wave's servo rows at 45 and 15 deg: the net
   and the rigid cells along the servo rows.

"Two-cell" is the amplitude of the (-1)^column component of a row's heights over its
interior cells (0 for any smooth profile, the amplitude for a zig-zag); "|d2|" the largest
second difference of the heights along the row.
"""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import print_table  # noqa: E402

from rads_model.lattice_model import LatticeModel  # noqa: E402
from rads_model.net_solver import NetParameters, NetSolver  # noqa: E402
from rads_model.relations import bend_limit_rad  # noqa: E402
from rads_model.rigid_cells import RigidCells  # noqa: E402
from rads_model.scene import load_scene  # noqa: E402
from rads_model.surface import net_for_scene, pitch_mm  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SUSPENDED = {side: "suspended" for side in ("x_min", "x_max", "y_min", "y_max")}
FRAME_MM, EXPANDED_MM = 37.857, 40.0  # the paper's pitch at 30 and 45 deg


def two_cell(heights: np.ndarray) -> float:
    """Amplitude of the (-1)^k component of a profile over its interior points."""
    inner = np.asarray(heights, dtype=float)[1:-1]
    return float(abs(np.mean(inner * (-1.0) ** np.arange(len(inner)))))


def d2(heights: np.ndarray) -> float:
    return float(np.abs(np.diff(heights, 2)).max())


def expanded_row(rows: int = 7, cols: int = 11) -> np.ndarray:
    pitch = np.full((rows, cols), FRAME_MM)
    pitch[rows // 2, 1:-1] = EXPANDED_MM
    return pitch


def net_best(net: NetSolver, pitch: np.ndarray):
    rows, cols = pitch.shape
    dome = -5 * np.outer(np.sin(np.pi * np.arange(rows) / (rows - 1)), np.sin(np.pi * np.arange(cols) / (cols - 1)))
    return min((net.solve(pitch, start_heights_mm=start) for start in (None, dome, -dome)), key=lambda s: s.energy)


def row_table() -> None:
    pitch = expanded_row()
    r = pitch.shape[0] // 2
    lines = []
    for band_deg in (30.26, 8.0, 4.0):
        parameters = NetParameters(dead_band_rad=math.radians(band_deg))
        net = net_best(NetSolver(*pitch.shape, SUSPENDED, FRAME_MM, parameters), pitch)
        z = net.heights_mm[r]
        lines.append([f"{band_deg:g}", "net", f"{net.energy:.2f}", f"{two_cell(z):.2f}", f"{d2(z):.1f}", "-",
                      " ".join(f"{v:.1f}" for v in z)])
        cells = RigidCells(*pitch.shape, pitch, FRAME_MM, parameters=parameters)
        for name, start in (("rigid cells, rocking start", cells.start(rocking_rad=0.05)),
                            ("rigid cells, flat start", cells.start())):
            shape = cells.solve(start)
            z = shape.heights_mm[r]
            joints = shape.row_joints_mm[r, :, 2]
            lines.append([f"{band_deg:g}", name, f"{shape.energy:.2f}", f"{two_cell(z):.2f}", f"{d2(z):.1f}",
                          f"{two_cell(np.concatenate([[0], joints, [0]])):.2f}", " ".join(f"{v:.1f}" for v in z)])
    print("A row 5.7 % too long between unexpanded rows (7x11, suspended): heights along it, mm")
    print_table(["band deg", "model", "energy", "two-cell (centres)", "|d2| (centres)", "two-cell (joints)",
                 "centre heights"], lines)


def hessian_modes() -> None:
    pitch = expanded_row()
    rows, cols = pitch.shape
    net = NetSolver(rows, cols, SUSPENDED, FRAME_MM, NetParameters(dead_band_rad=math.radians(30.26)))
    rest = net._rest(pitch)
    _energy, _gradient, (values, _convex) = net._terms(net.frame_mm.copy(), rest, True)
    hessian = sp.csc_matrix((values, net._indices, net._indptr), shape=(net._size,) * 2).toarray()
    eigenvalues, vectors = np.linalg.eigh(hessian)
    free = net._free_index
    z = free % 3 == 2
    cells = free[z] // 3
    print("\nThe net's Hessian at the flat state with that row compressed: its most unstable modes")
    for k in range(3):
        mode = np.zeros((rows, cols))
        mode[cells // cols, cells % cols] = vectors[z, k]
        row = mode[rows // 2] / np.abs(mode).max()
        print(f"  eigenvalue {eigenvalues[k]:.3f}, vertical share {np.sum(vectors[z, k] ** 2):.2f}, |d2| {d2(row):.2f} "
              f"(a zig-zag: 4), along the row: {' '.join(f'{v:+.2f}' for v in row)}")


def bench_table() -> None:
    scene = load_scene(ROOT / "scenes" / "lattice_11x15_ball.yaml")
    model = LatticeModel(scene)
    model.command({f"row0_{s}": math.radians(45) for s in ("left", "centre", "right")}
                  | {f"row2_{s}": math.radians(15) for s in ("left", "centre", "right")})
    pitch = pitch_mm(scene, model.cell_angles_rad)
    band = float(bend_limit_rad(scene.cell.backlash_mm, scene.cell.thickness_mm))
    net = net_for_scene(scene).solve(pitch)
    frame = float(pitch_mm(scene, np.array(scene.cell.initial_angle_rad)))
    cells = RigidCells(11, 15, pitch, frame, scene.cell.side_mm, NetParameters(dead_band_rad=band))
    rigid = cells.solve(cells.start(rocking_rad=0.05), tolerance=5e-5)  # the finite differences' floor here
    tilt = np.degrees(np.arccos(np.clip(rigid.rotations[..., 2, 2], -1, 1)))
    print("\nThe ball bench (11x15), servo rows at 45 deg (row 2) and 15 deg (row 8): heights, mm")
    lines = []
    for r in (2, 8):
        for name, z in (("net", net.heights_mm[r]), ("rigid cells", rigid.heights_mm[r])):
            lines.append([str(r), name, f"{two_cell(z):.2f}", f"{d2(z):.1f}", " ".join(f"{v:.1f}" for v in z)])
    print_table(["row", "model", "two-cell", "|d2|", "heights"], lines)
    print(f"  energies: net {net.energy:.2f}, rigid cells {rigid.energy:.2f}; rigid cell tilts on the 45 deg servo "
          f"cells {', '.join(f'{tilt[2, c]:.1f}' for c in (3, 7, 11))} deg, elsewhere median {np.median(tilt):.1f} deg")


if __name__ == "__main__":
    row_table()
    hessian_modes()
    bench_table()
