#!/usr/bin/env python3
"""The washboard question: the lattice net against rigid cells with corner joints.

Run: ``.venv/bin/python benchmarks/washboard.py`` (a few minutes; on demand, not a test).

1. A row expanded between unexpanded rows (7x11, suspended sides, frame at 30 deg, row 3
   at 45 deg: 5.7 % too long), for dead bands of 30.26 (the scene's arctan(b/t)), 8 and 4 deg:
   the net from four cold starts (flat, a low dome down, up, the row's joints rocking), the
   rigid cells (``rads_model.rigid_cells``) from a slight rocking, from flat and from the net's
   lowest-energy equilibrium.
2. The net's Hessian at the flat, compressed state: its most unstable modes.
3. The ball bench (11x15) with the travelling wave's servo rows at 45 and 15 deg: the net
   and the rigid cells along the servo rows.
4. The ball bench under the scene's travelling wave, streamed as the model node does (10 Hz,
   each solve warm from the last) at ``net_coarse``: the washboard measures over a period.

"Two-cell" is the amplitude of the (-1)^column component of a row's heights over its
interior cells (0 for any smooth profile, the amplitude for a zig-zag); "|d2|" the largest
second difference of the heights along the row.  Joints: the net's joint heights, the rigid
cells' corners.
"""

from __future__ import annotations

import math
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import print_table  # noqa: E402

from rads_model.lattice_model import LatticeModel  # noqa: E402
from rads_model.net_solver import NetParameters, NetShape, NetSolver  # noqa: E402
from rads_model.relations import bend_limit_rad  # noqa: E402
from rads_model.rigid_cells import RigidCells  # noqa: E402
from rads_model.scene import load_scene  # noqa: E402
from rads_model.surface import SurfaceModel, net_for_scene, pitch_mm  # noqa: E402
from rads_model.wave_surface import PeriodSettings, surface_period  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SUSPENDED = {side: "suspended" for side in ("x_min", "x_max", "y_min", "y_max")}
FRAME_MM, EXPANDED_MM = 37.857, 40.0  # the paper's pitch at 30 and 45 deg


def two_cell(heights: np.ndarray) -> float:
    """Amplitude of the (-1)^k component of a profile over its interior points."""
    inner = np.asarray(heights, dtype=float)[1:-1]
    return float(abs(np.mean(inner * (-1.0) ** np.arange(len(inner)))))


def d2(heights: np.ndarray) -> float:
    return float(np.abs(np.diff(heights, 2)).max())


def padded(joints: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], joints, [0.0]])


def expanded_row(rows: int = 7, cols: int = 11) -> np.ndarray:
    pitch = np.full((rows, cols), FRAME_MM)
    pitch[rows // 2, 1:-1] = EXPANDED_MM
    return pitch


def net_starts(net: NetSolver, pitch: np.ndarray) -> dict[str, NetShape]:
    rows, cols = pitch.shape
    dome = -5 * np.outer(np.sin(np.pi * np.arange(rows) / (rows - 1)), np.sin(np.pi * np.arange(cols) / (cols - 1)))
    rocking = np.zeros(net._joint_count)
    rocking[np.arange(rows * (cols - 1)).reshape(rows, cols - 1)[rows // 2]] = 2.0 * (-1.0) ** np.arange(cols - 1)
    return {"flat": net.solve(pitch), "dome down": net.solve(pitch, start_heights_mm=dome),
            "dome up": net.solve(pitch, start_heights_mm=-dome),
            "joints rocking": net.solve(pitch, start_joint_offsets_mm=rocking)}


def line(band: str, model: str, energy: float, z: np.ndarray, joints: np.ndarray) -> list[str]:
    return [band, model, f"{energy:.2f}", f"{two_cell(z):.2f}", f"{d2(z):.1f}", f"{two_cell(padded(joints)):.2f}",
            " ".join(f"{v:.1f}" for v in z)]


def row_table() -> None:
    pitch = expanded_row()
    r = pitch.shape[0] // 2
    lines, agreement = [], []
    for band_deg in (30.26, 8.0, 4.0):
        parameters = NetParameters(dead_band_rad=math.radians(band_deg))
        shapes = net_starts(NetSolver(*pitch.shape, SUSPENDED, FRAME_MM, parameters), pitch)
        for name, shape in shapes.items():
            lines.append(line(f"{band_deg:g}", f"net, {name}", shape.energy, shape.heights_mm[r],
                              shape.row_joints_mm[r, :, 2]))
        best = min(shapes.values(), key=lambda s: s.energy)
        cells = RigidCells(*pitch.shape, pitch, FRAME_MM, parameters=parameters)
        for name, start in (("rigid cells, rocking start", cells.start(rocking_rad=0.05)),
                            ("rigid cells, flat start", cells.start()),
                            ("rigid cells, from the net", cells.start_from_net(best))):
            shape = cells.solve(start)
            lines.append(line(f"{band_deg:g}", name, shape.energy, shape.heights_mm[r], shape.row_joints_mm[r, :, 2]))
            if name.endswith("from the net"):
                agreement.append([f"{band_deg:g}", f"{np.abs(shape.heights_mm[r] - best.heights_mm[r]).max():.2f}",
                                  f"{np.abs(shape.heights_mm - best.heights_mm).max():.2f}",
                                  f"{d2(best.heights_mm[r]):.1f} / {d2(shape.heights_mm[r]):.1f}"])
    print("A row 5.7 % too long between unexpanded rows (7x11, suspended): heights along it, mm "
          "(energies compare within a model only)")
    print_table(["band deg", "model", "energy", "two-cell (centres)", "|d2| (centres)", "two-cell (joints)",
                 "centre heights"], lines)
    print("\nThe rigid cells started from the net's lowest-energy equilibrium: how far they move, mm")
    print_table(["band deg", "max |dz| on the row", "max |dz| anywhere", "|d2| net / rigid"], agreement)


def hessian_modes() -> None:
    pitch = expanded_row()
    rows, cols = pitch.shape
    net = NetSolver(rows, cols, SUSPENDED, FRAME_MM, NetParameters(dead_band_rad=math.radians(30.26)))
    values = net._terms(net._frame_state.copy(), net._rest(pitch), True)[2][0]()
    hessian = sp.csc_matrix((values, net._indices, net._indptr), shape=(net._size,) * 2).toarray()
    eigenvalues, vectors = np.linalg.eigh(hessian)
    free = net._free_index
    z = (free < net._joint_base) & (free % 3 == 2)
    joints = free >= net._joint_base
    cells = free[z] // 3
    print("\nThe net's Hessian at the flat state with that row compressed: its most unstable modes")
    for k in range(3):
        mode = np.zeros((rows, cols))
        mode[cells // cols, cells % cols] = vectors[z, k]
        row = mode[rows // 2] / np.abs(vectors[:, k]).max()
        print(f"  eigenvalue {eigenvalues[k]:.3f}: share in the centre heights {np.sum(vectors[z, k] ** 2):.2f}, "
              f"in the joints {np.sum(vectors[joints, k] ** 2):.2f}; heights along the row: "
              f"{' '.join(f'{v:+.2f}' for v in row)}")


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
    rigid = {}
    for name, start in (("rigid cells, rocking start", cells.start(rocking_rad=0.05)),
                        ("rigid cells, from the net", cells.start_from_net(net))):
        try:
            rigid[name] = cells.solve(start, tolerance=5e-5)  # the finite differences' floor here
        except RuntimeError as error:
            print(f"  {name}: {error}")
    print("\nThe ball bench (11x15), servo rows at 45 deg (row 2) and 15 deg (row 8): heights, mm")
    lines = []
    for r in (2, 8):
        lines.append([str(r), "net", f"{net.energy:.2f}", f"{two_cell(net.heights_mm[r]):.2f}",
                      f"{d2(net.heights_mm[r]):.1f}", f"{two_cell(padded(net.row_joints_mm[r, :, 2])):.2f}",
                      " ".join(f"{v:.1f}" for v in net.heights_mm[r])])
        for name, shape in rigid.items():
            z = shape.heights_mm[r]
            lines.append([str(r), name, f"{shape.energy:.2f}", f"{two_cell(z):.2f}", f"{d2(z):.1f}",
                          f"{two_cell(padded(shape.row_joints_mm[r, :, 2])):.2f}", " ".join(f"{v:.1f}" for v in z)])
    print_table(["row", "model", "energy", "two-cell", "|d2|", "two-cell (joints)", "heights"], lines)


def stream_table() -> None:
    scene = load_scene(ROOT / "scenes" / "lattice_11x15_ball.yaml")
    surface = SurfaceModel(scene, "net_coarse")
    solve, seconds, iterations = surface.net.solve, [], []

    def timed(*args, **kwargs):
        start = time.perf_counter()
        shape = solve(*args, **kwargs)
        seconds.append(time.perf_counter() - start)
        iterations.append(shape.iterations)
        return shape
    surface.net.solve = timed
    sequence = scene.sequence
    phases = round(10.0 / sequence.frequency_hz)  # the node's 10 Hz surface rate
    period = surface_period(scene, sequence, PeriodSettings(phases=phases, substeps=5, fidelity="net_coarse",
                                                            max_net_periods=4), surface_model=surface)
    z = period.centres_m[..., 2] * 1e3
    warm_ms, warm_iterations = np.array(seconds[1:]) * 1e3, np.array(iterations[1:])
    print(f"\nThe ball bench under its travelling wave ({sequence.frequency_hz:g} Hz, {sequence.amplitude_deg:g} deg), "
          f"net_coarse streamed at 10 Hz ({len(warm_ms)} warm solves, {period.net_periods} periods):")
    print(f"  two-cell along rows at most {max(two_cell(row) for phase in z for row in phase):.2f} mm, "
          f"|d2| along rows at most {np.abs(np.diff(z, 2, axis=2)).max():.1f} mm, heights {z.min():.1f} to "
          f"{z.max():.1f} mm; the period repeats within {period.closure_mm:.2f} mm")
    print(f"  solve time median {np.median(warm_ms):.1f} ms, 90th percentile {np.percentile(warm_ms, 90):.1f} ms, "
          f"max {warm_ms.max():.1f} ms; Newton iterations median {np.median(warm_iterations):.0f}, "
          f"max {warm_iterations.max()}")


if __name__ == "__main__":
    row_table()
    hessian_modes()
    bench_table()
    stream_table()
