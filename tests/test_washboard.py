"""The washboard: a row expanded between unexpanded rows, in the lattice net and in rigid cells.

A row 5.7 % too long for its frame must leave the plane.  Rigid cells (``rigid_cells``: squares
with 6 DoF joined at their corners) cannot fold at their centres: they take the extra length by
rocking about their diagonals, so their corners alternate while their centres stay smooth.  The
net's cells are rigid too (a stiff kink at the centre) and bend at their joints, so it does the
same.  (The earlier net bent at its nodes, the cell centres, and zig-zagged node by node instead:
two-cell amplitude 5.6 mm, |d2| 31 mm on this lattice.)  "Two-cell" is the amplitude of the
(-1)^column component of a row's heights (about 3 % of the amplitude for a half sine, the
amplitude for a zig-zag); "|d2|" the largest second difference along the row.  See README.md,
"The washboard".
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.sparse as sp

from conftest import SCENES
from rads_model.lattice_model import LatticeModel
from rads_model.net_solver import NetParameters, NetSolver
from rads_model.rigid_cells import RigidCells
from rads_model.scene import load_scene
from rads_model.surface import SurfaceModel

SUSPENDED = {side: "suspended" for side in ("x_min", "x_max", "y_min", "y_max")}
FRAME_MM, EXPANDED_MM = 37.857, 40.0  # the paper's pitch at 30 and 45 deg
BAND = NetParameters(dead_band_rad=math.radians(30.26))  # the ball bench's arctan(b/t)
ROWS, COLS, ROW = 5, 9, 2
#: Smooth centres: the rigid cells' rocking equilibrium has |d2| 3.7 mm on this lattice (4.6-4.8 mm
#: on 7x11 at dead bands of 4-30 deg); their kinked equilibria 14.8-16.8 mm, the node-bending net 31 mm.
SMOOTH_D2_MM = 6.0


def two_cell(heights: np.ndarray) -> float:
    inner = np.asarray(heights, dtype=float)[1:-1]
    return float(abs(np.mean(inner * (-1.0) ** np.arange(len(inner)))))


def d2(heights: np.ndarray) -> float:
    return float(np.abs(np.diff(heights, 2)).max())


@pytest.fixture(scope="module")
def pitch():
    pitch = np.full((ROWS, COLS), FRAME_MM)
    pitch[ROW, 1:-1] = EXPANDED_MM  # 5.7 % too long between two rows at the frame pitch
    return pitch


@pytest.fixture(scope="module")
def net():
    return NetSolver(ROWS, COLS, SUSPENDED, FRAME_MM, BAND)


@pytest.fixture(scope="module")
def net_shapes(net, pitch):
    """The net's equilibria from four starts: flat, a low dome down and up, the row's joints rocking."""
    dome = -5 * np.outer(np.sin(np.pi * np.arange(ROWS) / (ROWS - 1)), np.sin(np.pi * np.arange(COLS) / (COLS - 1)))
    rocking = np.zeros(net._joint_count)
    rocking[np.arange(ROWS * (COLS - 1)).reshape(ROWS, COLS - 1)[ROW]] = 2.0 * (-1.0) ** np.arange(COLS - 1)
    return [net.solve(pitch), net.solve(pitch, start_heights_mm=dome), net.solve(pitch, start_heights_mm=-dome),
            net.solve(pitch, start_joint_offsets_mm=rocking)]


@pytest.fixture(scope="module")
def net_shape(net_shapes):
    return min(net_shapes, key=lambda s: s.energy)


@pytest.fixture(scope="module")
def cells(pitch):
    return RigidCells(ROWS, COLS, pitch, FRAME_MM, parameters=BAND)


@pytest.fixture(scope="module")
def rigid_from_net(cells, net_shape):
    return cells.solve(cells.start_from_net(net_shape))


@pytest.fixture(scope="module")
def rigid_rocking(cells):
    return cells.solve(cells.start(rocking_rad=0.05))


def test_the_net_rocks_the_expanded_row_with_smooth_centres(net_shapes, net_shape):
    centres = net_shape.heights_mm[ROW]
    joints = np.concatenate([[0.0], net_shape.row_joints_mm[ROW, :, 2], [0.0]])
    assert two_cell(centres) < 1.0  # measured 0.47 mm; the node-bending net: 5.6 mm
    assert d2(centres) < SMOOTH_D2_MM  # measured 4.1 mm; the node-bending net: 31 mm
    # the row's 5.7 % goes into its joints: cos(tilt) = 37.857 / 40 tilts each cell 18.9 deg, so a
    # half cell (20 mm) lifts its joint by 6.5 mm, up and down in alternation
    assert two_cell(joints) > 3.0  # measured 5.8 mm (the rigid cells' corners: 6.2 mm)
    assert net_shape.energy < min(s.energy for s in net_shapes if s is not net_shape)  # from the rocking start


def test_rigid_cells_hold_the_nets_equilibrium(net_shape, rigid_from_net, rigid_rocking):
    """Started from the net's shape, the rigid cells stay near it and reach their lowest equilibrium
    found (lower than from their own rocking start)."""
    centres, reference = net_shape.heights_mm[ROW], rigid_from_net.heights_mm[ROW]
    # the rigid cells are chiral (the checkerboard's tilted diagonals): their rocking row tilts across
    # the lattice, so the rows either side of it differ by 3.3 mm where the net is mirror-symmetric
    assert np.abs(rigid_from_net.heights_mm[ROW - 1] - rigid_from_net.heights_mm[ROW + 1]).max() > 2.0
    assert np.abs(centres - reference).max() < 4.0  # measured 3.3 mm (row heights up to 10.5 mm)
    assert abs(d2(centres) - d2(reference)) < 1.0  # measured 4.1 against 3.7 mm
    joints = np.concatenate([[0.0], rigid_from_net.row_joints_mm[ROW, :, 2], [0.0]])
    net_joints = np.concatenate([[0.0], net_shape.row_joints_mm[ROW, :, 2], [0.0]])
    assert abs(two_cell(joints) - two_cell(net_joints)) < 1.0  # the corners alternate as the joints do
    assert rigid_from_net.energy < 1.01 * rigid_rocking.energy  # measured 11.07 against 11.33


def test_rigid_cells_rock_with_smooth_centres_and_lower_energy(cells, rigid_rocking):
    flat = cells.solve(cells.start())
    assert rigid_rocking.energy < flat.energy  # measured 11.3 against 19.0
    centres = rigid_rocking.heights_mm[ROW]
    joints = np.concatenate([[0.0], rigid_rocking.row_joints_mm[ROW, :, 2], [0.0]])
    assert two_cell(centres) < 0.5  # measured 0.12 mm
    assert d2(centres) < 6.0  # measured 4.8 mm (the held ends); from flat: 14.8 mm
    assert two_cell(joints) > 3.0  # measured 6.0 mm: the cells rock about their diagonals in alternation
    tilts = np.degrees(np.arccos(rigid_rocking.rotations[ROW, 1:-1, 2, 2]))
    # the row's 5.7 % goes into the tilt: cos(tilt) = 37.857 / 40 at 18.9 deg if it all did
    assert 10.0 < np.median(tilts) < 25.0


def test_the_most_unstable_modes_of_the_compressed_net_rock_its_joints(net, pitch):
    """At the flat state with the row compressed the Hessian's most unstable modes move the joints,
    not the centres (the node-bending net's were node-by-node zig-zags of the centre heights)."""
    values = net._terms(net._frame_state.copy(), net._rest(pitch), True)[2][0]()
    hessian = sp.csc_matrix((values, net._indices, net._indptr), shape=(net._size,) * 2).toarray()
    eigenvalues, vectors = np.linalg.eigh(hessian)
    free = net._free_index
    heights = (free < net._joint_base) & (free % 3 == 2)
    assert eigenvalues[0] < 0  # compressed: the flat net is unstable
    for k in range(3):
        assert eigenvalues[k] < 0
        assert np.sum(vectors[heights, k] ** 2) < 0.2  # measured 0.02-0.12 of the mode in the centre heights


def test_the_ball_bench_under_the_wave_has_no_washboard():
    """The ball bench with its first servo row at 45 deg and its last at 15 deg (a travelling wave's
    extremes), solved at the streaming level: no row alternates node by node."""
    scene = load_scene(SCENES / "lattice_11x15_ball.yaml")
    model = LatticeModel(scene)
    model.command({f"row0_{s}": math.radians(45) for s in ("left", "centre", "right")}
                  | {f"row2_{s}": math.radians(15) for s in ("left", "centre", "right")})
    heights = SurfaceModel(scene, "net_coarse").centres_m(model.cell_angles_rad)[..., 2] * 1e3
    assert np.abs(heights).max() > 1.0  # the expanded cells do move the skin
    # the rigid cells: two-cell 0.14 and 0.07 mm on the servo rows; the node-bending net: 3.3 mm
    assert max(two_cell(row) for row in heights) < 0.5


def test_rigid_cells_meet_at_their_corners_at_rest():
    rng = np.random.default_rng(3)
    pitch = rng.uniform(36.0, 42.0, (4, 5))
    cells = RigidCells(4, 5, pitch, 38.0)
    gaps = cells.residuals(cells.start())[: 3 * (4 * 4 + 3 * 5)]
    # the frame is laid out at one pitch, so only the joints' spacing along the lattice may differ
    gap_vectors = gaps.reshape(-1, 3)
    assert np.abs(gap_vectors[:, 2]).max() == 0.0  # flat: no corner above another
    uniform = RigidCells(4, 5, np.full((4, 5), 38.0), 38.0)
    assert np.abs(uniform.residuals(uniform.start())[: 3 * 31]).max() < 1e-12  # every corner meets its neighbour's


@pytest.mark.parametrize("rows, cols, pitch_mm, match", [
    (2, 5, 38.0, "at least 3x3"), (4, 5, 30.0, "between the side"), (4, 5, 50.0, "between the side"),
    (4, 5, math.nan, "between the side")])
def test_rigid_cells_refuse_bad_lattices(rows, cols, pitch_mm, match):
    with pytest.raises(ValueError, match=match):
        RigidCells(rows, cols, np.full((rows, cols), pitch_mm), 38.0)


def test_the_nets_hessian_holds_a_straight_joint_without_a_dead_band():
    """At a straight joint without a band the bend is beta^2: Newton must see its stiffness there (flat starts)."""
    net = NetSolver(5, 7, {side: "pinned" for side in SUSPENDED}, 37.0, NetParameters(dead_band_rad=0.0))
    pitch = np.full((5, 7), 37.5)
    rest = net._rest(pitch)
    flat = net._frame_state.copy()
    values = net._terms(flat, rest, True)[2][0]()
    hessian = sp.csc_matrix((values, net._indices, net._indptr), shape=(net._size,) * 2)
    free = net._free_index
    lift = np.zeros(net._size)
    heights = (free < net._joint_base) & (free % 3 == 2)
    lift[heights] = np.sin(np.arange(np.sum(heights)))  # heights, and the joints' bends
    lift[free >= net._joint_base] = np.cos(np.arange(np.sum(free >= net._joint_base)))

    def gradient(step):
        moved = flat.copy()
        moved[free] += step * lift
        return net._terms(moved, rest, False)[1][free]
    finite = (gradient(1e-6) - gradient(-1e-6)) / 2e-6
    assert np.abs(finite).max() > 1e-4  # the bends do resist the lift
    np.testing.assert_allclose(hessian @ lift, finite, rtol=1e-6, atol=1e-9 * np.abs(finite).max())
