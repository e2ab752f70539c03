"""The washboard: a row expanded between unexpanded rows, in the lattice net and in rigid cells.

The net folds its cells at their centres (a node bend is free within the dead band), so an
over-long row zig-zags node by node.  Rigid cells cannot fold: they take the row's extra
length by rocking about their diagonals, so their joints alternate while their centres stay
smooth.  "Two-cell" below is the amplitude of the (-1)^column component of a row's heights
(about 3 % of the amplitude for a half sine, the amplitude for a zig-zag).  See README.md,
"The washboard: artefact of the net's nodes".
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from rads_model.net_solver import NetParameters, NetSolver
from rads_model.rigid_cells import RigidCells

SUSPENDED = {side: "suspended" for side in ("x_min", "x_max", "y_min", "y_max")}
FRAME_MM, EXPANDED_MM = 37.857, 40.0  # the paper's pitch at 30 and 45 deg
BAND = NetParameters(dead_band_rad=math.radians(30.26))  # the ball bench's arctan(b/t)
ROWS, COLS, ROW = 5, 9, 2


def two_cell(heights: np.ndarray) -> float:
    inner = np.asarray(heights, dtype=float)[1:-1]
    return float(abs(np.mean(inner * (-1.0) ** np.arange(len(inner)))))


@pytest.fixture(scope="module")
def pitch():
    pitch = np.full((ROWS, COLS), FRAME_MM)
    pitch[ROW, 1:-1] = EXPANDED_MM  # 5.7 % too long between two rows at the frame pitch
    return pitch


@pytest.fixture(scope="module")
def net_shape(pitch):
    net = NetSolver(ROWS, COLS, SUSPENDED, FRAME_MM, BAND)
    dome = -5 * np.outer(np.sin(np.pi * np.arange(ROWS) / (ROWS - 1)), np.sin(np.pi * np.arange(COLS) / (COLS - 1)))
    return min((net.solve(pitch, start_heights_mm=s) for s in (None, dome, -dome)), key=lambda s: s.energy)


@pytest.fixture(scope="module")
def cells(pitch):
    return RigidCells(ROWS, COLS, pitch, FRAME_MM, parameters=BAND)


@pytest.fixture(scope="module")
def from_net(cells, net_shape):
    """The rigid cells started from the net's equilibrium."""
    return cells.solve(cells.start(heights_mm=net_shape.heights_mm))


def test_the_net_zig_zags_the_expanded_row(net_shape):
    row = net_shape.heights_mm[ROW]
    assert two_cell(row) > 3.0  # measured 5.6 mm
    assert np.abs(np.diff(row, 2)).max() > 20.0  # measured 31 mm: neighbours differ by 10-20 mm


def test_rigid_cells_cannot_hold_the_nets_zig_zag(from_net):
    assert two_cell(from_net.heights_mm[ROW]) < 1.0  # measured 0.2 mm: the alternation of the centres is gone


def test_rigid_cells_rock_with_smooth_centres_and_lower_energy(cells, from_net):
    rocking = cells.solve(cells.start(rocking_rad=0.05))
    assert rocking.energy < from_net.energy  # measured 11.3 against 19.0
    centres = rocking.heights_mm[ROW]
    joints = np.concatenate([[0.0], rocking.row_joints_mm[ROW, :, 2], [0.0]])
    assert two_cell(centres) < 0.5  # measured 0.12 mm
    assert np.abs(np.diff(centres, 2)).max() < 6.0  # measured 4.8 mm (the held ends); the net: 31 mm
    assert two_cell(joints) > 3.0  # measured 6.0 mm: the cells rock about their diagonals in alternation
    tilts = np.degrees(np.arccos(rocking.rotations[ROW, 1:-1, 2, 2]))
    # the row's 5.7 % goes into the tilt: cos(tilt) = 37.857 / 40 at 18.9 deg if it all did
    assert 10.0 < np.median(tilts) < 25.0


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
    """At k = 0 without a band the bend is |k|^2: Newton must see its stiffness there (flat starts)."""
    import scipy.sparse as sp

    net = NetSolver(5, 7, {side: "pinned" for side in SUSPENDED}, 37.0, NetParameters(dead_band_rad=0.0))
    pitch = np.full((5, 7), 37.5)
    rest = net._rest(pitch)
    flat = net.frame_mm.copy()
    _energy, _gradient, (values, _convex) = net._terms(flat, rest, True)
    hessian = sp.csc_matrix((values, net._indices, net._indptr), shape=(net._size,) * 2)
    lift = np.zeros(net._size)
    lift[net._free_index % 3 == 2] = np.sin(np.arange(np.sum(net._free_index % 3 == 2)))  # heights only

    def gradient(step):
        moved = flat.copy()
        moved.ravel()[net._free_index] += step * lift
        return net._terms(moved, rest, False)[1].ravel()[net._free_index]
    finite = (gradient(1e-6) - gradient(-1e-6)) / 2e-6
    assert np.abs(finite).max() > 1e-4  # the bends do resist the lift
    np.testing.assert_allclose(hessian @ lift, finite, rtol=1e-6, atol=1e-9 * np.abs(finite).max())
