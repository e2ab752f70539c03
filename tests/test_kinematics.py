"""The backlash play operator: hysteresis, die-off, feasibility, extremes, invariants."""

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings, strategies as st

import rads_model.kinematics as kin
from rads_model.kinematics import (AngleOutOfRangeError, BacklashLattice, InfeasibleActuationError, LatticeGraph,
                                   NonFiniteInputError, PlayOperator)

DPHI = math.asin(0.2)  # b/L = 0.1
LIMIT = math.radians(60.0)


def operator(rows, cols, cells, dphi=DPHI, present=None):
    return PlayOperator(LatticeGraph(rows, cols, present), cells, dphi, 0.0, LIMIT)


def neighbour_gaps(state):
    return np.concatenate([np.abs(np.diff(state, axis=0)).ravel(), np.abs(np.diff(state, axis=1)).ravel()])


def test_hysteresis_same_command_two_histories_two_states():
    op = operator(1, 9, [(0, 4)])
    from_above = BacklashLattice(op, math.radians(30))
    from_below = BacklashLattice(op, math.radians(30))
    from_above.step([math.radians(55)])
    from_below.step([math.radians(5)])
    a = from_above.step([math.radians(30)])
    b = from_below.step([math.radians(30)])
    assert a[0, 4] == b[0, 4] == pytest.approx(math.radians(30))
    # The neighbours stay where the last push left them: above the servo in one
    # history, below it in the other.
    assert a[0, 3] == pytest.approx(math.radians(30) + DPHI)
    assert b[0, 3] == pytest.approx(math.radians(30) - DPHI)


def test_die_off_matches_floor_of_range_over_dphi():
    op = operator(1, 21, [(0, 10)])
    state = op.apply(np.zeros((1, 21)), [LIMIT])
    moved = np.flatnonzero(state[0] > 1e-12)
    reach = int(np.max(np.abs(moved - 10)))
    assert reach == math.floor(LIMIT / DPHI) == 5
    np.testing.assert_allclose(state[0, 10 - 5:10 + 6], LIMIT - DPHI * np.abs(np.arange(-5, 6)))


def test_inconsistent_actuation_is_reported_naming_both_servos():
    op = PlayOperator(LatticeGraph(1, 5), [(0, 0), (0, 2)], DPHI, 0.0, LIMIT, labels=["left", "right"])
    with pytest.raises(InfeasibleActuationError) as info:
        op.apply(np.zeros((1, 5)), [0.0, 3 * DPHI])
    message = str(info.value)
    assert "left" in message and "right" in message and "2 cells apart" in message
    assert info.value.distance == 2


def test_failed_step_leaves_the_state_unchanged():
    op = operator(1, 5, [(0, 0), (0, 4)])
    lattice = BacklashLattice(op, 0.1)
    before = lattice.step([0.2, 0.3]).copy()
    for bad in ([0.0, LIMIT], [math.nan, 0.1], [0.1, math.inf], [-0.5, 0.1]):
        with pytest.raises(kin.KinematicsError):
            lattice.step(bad)
        np.testing.assert_array_equal(lattice.state_rad, before)


@pytest.mark.parametrize("bad, error", [(math.nan, NonFiniteInputError), (math.inf, NonFiniteInputError),
                                        (-math.inf, NonFiniteInputError), (LIMIT + 0.01, AngleOutOfRangeError),
                                        (-0.01, AngleOutOfRangeError)])
def test_non_finite_and_out_of_range_angles_raise(bad, error):
    op = operator(3, 3, [(1, 1)])
    with pytest.raises(error):
        op.apply(np.zeros((3, 3)), [bad])
    with pytest.raises(NonFiniteInputError):
        op.apply(np.full((3, 3), math.nan), [0.1])


def test_angles_exactly_at_the_limits_are_accepted():
    op = operator(3, 3, [(0, 0), (2, 2)])
    state = op.apply(np.full((3, 3), 0.5), [0.0, min(LIMIT, 4 * DPHI)])
    assert np.isfinite(state).all() and state.min() >= 0.0 and state.max() <= LIMIT


def test_rigid_coupling_moves_every_cell_with_the_servo():
    op = operator(4, 6, [(2, 3)], dphi=0.0)
    state = op.apply(np.zeros((4, 6)), [0.7])
    np.testing.assert_array_equal(state, np.full((4, 6), 0.7))
    with pytest.raises(InfeasibleActuationError):
        operator(4, 6, [(0, 0), (3, 5)], dphi=0.0).apply(np.zeros((4, 6)), [0.1, 0.2])


@pytest.mark.parametrize("dphi", [LIMIT, 10.0, math.inf])
def test_huge_backlash_decouples_cells(dphi):
    op = operator(5, 5, [(0, 0), (4, 4)], dphi=dphi)
    previous = np.full((5, 5), 0.3)
    state = op.apply(previous, [0.0, LIMIT])  # any pair of angles is feasible
    expected = previous.copy()
    expected[0, 0], expected[4, 4] = 0.0, LIMIT
    np.testing.assert_array_equal(state, expected)


def test_single_cell_and_no_servo_lattices():
    one = operator(1, 1, [(0, 0)])
    assert one.apply(np.zeros((1, 1)), [0.4])[0, 0] == 0.4
    free = PlayOperator(LatticeGraph(1, 1), [], DPHI, 0.0, LIMIT)
    assert free.apply(np.full((1, 1), 0.2), [])[0, 0] == 0.2
    chain = PlayOperator(LatticeGraph(1, 7), [], DPHI, 0.0, LIMIT)
    previous = np.linspace(-0.2, 2.0, 7).reshape(1, 7)
    np.testing.assert_array_equal(chain.apply(previous, []), np.clip(previous, 0.0, LIMIT))


def test_every_cell_actuated():
    rows, cols = 6, 7
    cells = [(r, c) for r in range(rows) for c in range(cols)]
    angles = np.full(rows * cols, 0.4) + 0.1 * (np.arange(rows * cols) % 2)
    state = operator(rows, cols, cells).apply(np.zeros((rows, cols)), angles)
    np.testing.assert_array_equal(state.ravel(), angles)


def test_large_200x200_lattice_matches_both_back_ends(monkeypatch):
    rows = cols = 200
    rng = np.random.default_rng(3)
    cells = [tuple(c) for c in np.unique(rng.integers(0, 200, size=(60, 2)), axis=0)]
    angles = np.full(len(cells), 0.5) + rng.uniform(-0.05, 0.05, len(cells))
    previous = rng.uniform(0, LIMIT, (rows, cols))
    dense = operator(rows, cols, cells)
    assert dense.uses_dense_table
    monkeypatch.setattr(kin, "DENSE_TABLE_LIMIT", 0)
    transform = operator(rows, cols, cells)
    assert not transform.uses_dense_table
    a, b = dense.apply(previous, angles), transform.apply(previous, angles)
    assert np.isfinite(a).all()
    np.testing.assert_allclose(a, b, atol=1e-12)
    settled = dense.apply(np.full((rows, cols), 0.5), angles)  # from a state within the constraints
    assert neighbour_gaps(settled).max() <= DPHI + 1e-9
    # cells out of every servo's reach keep their previous angle
    far = (dense.graph.distances(cells) > dense.die_off_cells).all(axis=0).reshape(rows, cols)
    np.testing.assert_array_equal(a[far], previous[far])


def test_holes_block_coupling_through_the_graph():
    present = np.ones((3, 5), dtype=bool)
    present[0:2, 2] = False  # a wall with a gap in the bottom row
    op = operator(3, 5, [(0, 0)], present=present)
    state = op.apply(np.zeros((3, 5)), [LIMIT])
    # (0, 3) is 2 columns away on the grid but 6 steps around the wall
    assert state[0, 3] == pytest.approx(max(0.0, LIMIT - 6 * DPHI))
    with pytest.raises(ValueError, match="hole"):
        operator(3, 5, [(0, 2)], present=present)


lattice_shapes = st.tuples(st.integers(1, 9), st.integers(1, 9))


@st.composite
def feasible_scenarios(draw):
    rows, cols = draw(lattice_shapes)
    dphi = draw(st.sampled_from([0.0, 0.05, DPHI, 0.5, 2.0]))
    count = draw(st.integers(0, min(4, rows * cols)))
    cells = draw(st.lists(st.tuples(st.integers(0, rows - 1), st.integers(0, cols - 1)),
                          min_size=count, max_size=count, unique=True))
    base = draw(st.floats(0.0, LIMIT))
    # angles within dphi * distance of the first pinned cell keep the set feasible when dphi > 0
    offsets = [draw(st.floats(-1.0, 1.0)) for _ in cells]
    angles = []
    for (r, c), k in zip(cells, offsets):
        d = abs(r - cells[0][0]) + abs(c - cells[0][1])
        angles.append(float(np.clip(base + k * dphi * d / 2, 0.0, LIMIT)))
    previous = np.array(draw(st.lists(st.floats(0.0, LIMIT), min_size=rows * cols, max_size=rows * cols)))
    return rows, cols, dphi, cells, angles, previous.reshape(rows, cols)


@settings(max_examples=150, deadline=None)
@given(feasible_scenarios())
def test_feasible_projection_satisfies_constraints_and_is_idempotent(scenario):
    rows, cols, dphi, cells, angles, previous = scenario
    op = operator(rows, cols, cells, dphi=dphi)
    try:
        state = op.apply(previous, angles)
    except InfeasibleActuationError:
        assume(False)
    assert np.isfinite(state).all()
    assert state.min() >= 0.0 and state.max() <= LIMIT
    for (r, c), angle in zip(cells, angles):
        assert state[r, c] == angle
    if cells:
        # from a state satisfying the constraints, neighbours stay within dphi
        settled = op.apply(np.full((rows, cols), angles[0]), angles)
        assert neighbour_gaps(settled).max(initial=0.0) <= min(dphi, LIMIT) + 1e-9
    np.testing.assert_array_equal(op.apply(state, angles), state)


@settings(max_examples=150, deadline=None)
@given(lattice_shapes, st.data())
def test_moving_one_servo_changes_nothing_beyond_its_die_off(shape, data):
    rows, cols = shape
    r = data.draw(st.integers(0, rows - 1))
    c = data.draw(st.integers(0, cols - 1))
    start = data.draw(st.floats(0.0, LIMIT))
    end = data.draw(st.floats(0.0, LIMIT))
    op = operator(rows, cols, [(r, c)])
    lattice = BacklashLattice(op, data.draw(st.floats(0.0, LIMIT)))
    before = lattice.step([start]).copy()
    after = lattice.step([end])
    distance = op.graph.distances([(r, c)])[0].reshape(rows, cols)
    beyond = distance > math.floor(LIMIT / DPHI)
    np.testing.assert_array_equal(after[beyond], before[beyond])
    assert neighbour_gaps(after).max(initial=0.0) <= DPHI + 1e-9
