"""The in-plane backlash model: a play (backlash) operator on the lattice graph.

Neighbouring cells may differ in angle by at most the tolerance dphi.  Cells
driven by a servo or held by a lock ("pinned" cells) are set; every other cell
keeps its previous angle unless that violates the constraints, in which case
it is dragged just far enough.  In closed form::

    lower_i = max_a (theta_a - d(a, i) dphi)
    upper_i = min_a (theta_a + d(a, i) dphi)
    theta_i <- clip(previous_i, lower_i, upper_i), then into the angle limits

with d the graph distance.  This is stateful (hysteresis): the same command
reached from two histories leaves two different lattices.  Everything that
depends only on topology (distances, offsets) is computed once.

Two envelope back ends give the same numbers: a dense one (pinned x cells
offset table, any graph, fastest for a few servos) and a separable one for full
grids (the max-plus L1 distance transform by rows then columns with cumulative
maxima, O(cells) whatever the number of pinned cells).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np
from scipy.sparse import csgraph, csr_matrix

#: Pinned-angle differences below this (radians) are rounding, not infeasibility.
FEASIBILITY_SLACK_RAD = 1e-9
#: Above this many pinned x cells entries, full grids use the separable back end.
DENSE_TABLE_LIMIT = 2_000_000


class KinematicsError(ValueError):
    """Base class for invalid input to the kinematic model."""


class NonFiniteInputError(KinematicsError):
    """An angle was NaN or infinite."""


class AngleOutOfRangeError(KinematicsError):
    """A pinned angle lies outside the cell angle limits."""


class InfeasibleActuationError(KinematicsError):
    """Two pinned cells differ by more than their graph distance allows."""

    def __init__(self, first: str, second: str, difference_rad: float, allowed_rad: float, distance: int):
        self.first, self.second = first, second
        self.difference_rad, self.allowed_rad, self.distance = difference_rad, allowed_rad, distance
        super().__init__(
            f"infeasible actuation: {first} and {second} are {distance} cells apart, so they may differ "
            f"by at most {np.degrees(allowed_rad):.3f} deg, but are commanded "
            f"{np.degrees(difference_rad):.3f} deg apart")


@dataclass(frozen=True)
class LatticeGraph:
    """Cells of a rows x cols grid, 4-connected; ``present`` masks out holes."""

    rows: int
    cols: int
    present: Optional[np.ndarray] = None

    def __post_init__(self):
        if self.rows < 1 or self.cols < 1:
            raise ValueError(f"lattice must be at least 1x1, got {self.rows}x{self.cols}")
        if self.present is not None:
            mask = np.asarray(self.present, dtype=bool)
            if mask.shape != (self.rows, self.cols):
                raise ValueError(f"present mask has shape {mask.shape}, expected {(self.rows, self.cols)}")
            object.__setattr__(self, "present", None if mask.all() else mask)

    @property
    def size(self) -> int:
        return self.rows * self.cols

    @property
    def is_full_grid(self) -> bool:
        return self.present is None

    def index(self, cell: tuple[int, int]) -> int:
        row, col = cell
        if not (0 <= row < self.rows and 0 <= col < self.cols):
            raise ValueError(f"cell {cell} is outside the {self.rows}x{self.cols} lattice")
        if self.present is not None and not self.present[row, col]:
            raise ValueError(f"cell {cell} is a hole in the lattice")
        return row * self.cols + col

    def distances(self, cells: Sequence[tuple[int, int]], targets: Optional[np.ndarray] = None) -> np.ndarray:
        """Graph distances (cells) from each of ``cells`` to each target cell (flat indices; default all).

        Shape (len(cells), len(targets)); unreachable cells (across holes) get ``inf``.
        """
        sources = np.array([self.index(c) for c in cells], dtype=np.intp)
        targets = np.arange(self.size) if targets is None else np.asarray(targets, dtype=np.intp)
        if self.present is None:
            rows, cols = np.divmod(targets, self.cols)
            source_rows, source_cols = np.divmod(sources, self.cols)
            return (np.abs(rows[None, :] - source_rows[:, None])
                    + np.abs(cols[None, :] - source_cols[:, None])).astype(float)
        return csgraph.shortest_path(self._adjacency(), unweighted=True, indices=sources)[:, targets]

    def candidates_within(self, cells: Sequence[tuple[int, int]], radius: float) -> np.ndarray:
        """Flat indices of a superset of the cells within ``radius`` of any of ``cells`` (sorted)."""
        if not np.isfinite(radius) or self.present is not None:
            return np.arange(self.size)
        reach = int(radius)
        mask = np.zeros((self.rows, self.cols), dtype=bool)
        for row, col in cells:
            mask[max(0, row - reach):row + reach + 1, max(0, col - reach):col + reach + 1] = True
        return np.flatnonzero(mask)

    def _adjacency(self) -> csr_matrix:
        index = np.arange(self.size).reshape(self.rows, self.cols)
        mask = self.present
        pairs = []
        for a, b, ok in ((index[:, :-1], index[:, 1:], mask[:, :-1] & mask[:, 1:]),
                         (index[:-1, :], index[1:, :], mask[:-1, :] & mask[1:, :])):
            pairs.append(np.stack([a[ok], b[ok]]))
        edges = np.concatenate(pairs, axis=1)
        weights = np.ones(edges.shape[1])
        return csr_matrix((weights, (edges[0], edges[1])), shape=(self.size, self.size))


def _l1_max_transform(values: np.ndarray, slope: float) -> np.ndarray:
    """max over cells j of (values_j - slope * L1(i, j)) on a full grid, by rows then columns.

    Each 1D pass is two running maxima: max_{j<=i}(v_j + s j) - s i and the mirror image.
    """
    result = values
    for axis in (1, 0):
        ramp = slope * np.arange(result.shape[axis], dtype=float)
        ramp = ramp.reshape((1, -1) if axis == 1 else (-1, 1))
        forward = result + ramp
        np.maximum.accumulate(forward, axis=axis, out=forward)
        forward -= ramp
        backward = np.flip(result - ramp, axis=axis)
        np.maximum.accumulate(backward, axis=axis, out=backward)
        backward = np.flip(backward, axis=axis)
        backward += ramp
        np.maximum(forward, backward, out=forward)
        result = forward
    return result


class PlayOperator:
    """The backlash (play) operator for a fixed set of pinned cells.

    ``tolerance_rad`` is dphi (``inf`` = decoupled cells, 0 = rigid).  Angles
    are radians; states are arrays of shape (rows, cols).  Only cells within
    the die-off distance of some pinned cell can ever be constrained, so the
    operator computes bounds for those cells alone.
    """

    def __init__(self, graph: LatticeGraph, pinned_cells: Sequence[tuple[int, int]], tolerance_rad: float,
                 angle_min_rad: float, angle_max_rad: float, labels: Optional[Sequence[str]] = None):
        if not (np.isfinite(angle_min_rad) and np.isfinite(angle_max_rad) and angle_min_rad < angle_max_rad):
            raise ValueError(f"angle limits must be finite with min < max, got [{angle_min_rad}, {angle_max_rad}]")
        if np.isnan(tolerance_rad) or tolerance_rad < 0:
            raise ValueError(f"tolerance_rad must be >= 0, got {tolerance_rad}")
        self.graph = graph
        self.pinned_cells = tuple((int(c[0]), int(c[1])) for c in pinned_cells)
        if len(set(self.pinned_cells)) != len(self.pinned_cells):
            raise ValueError("a cell is pinned twice")
        self.labels = tuple(labels) if labels is not None else tuple(f"cell {list(c)}" for c in self.pinned_cells)
        if len(self.labels) != len(self.pinned_cells):
            raise ValueError("one label per pinned cell is required")
        self.angle_min_rad, self.angle_max_rad = float(angle_min_rad), float(angle_max_rad)
        span = self.angle_max_rad - self.angle_min_rad
        # A tolerance wider than the angle span behaves as "decoupled"; capping it
        # keeps every offset finite (no inf * 0 = NaN at the pinned cells).
        self.tolerance_rad = float(min(tolerance_rad, span))
        self.die_off_cells = np.inf if self.tolerance_rad == 0 else np.floor(span / self.tolerance_rad)
        self._pinned_index = np.array([graph.index(c) for c in self.pinned_cells], dtype=np.intp)
        self._count = len(self.pinned_cells)
        self._active = np.arange(graph.size)
        self.uses_dense_table = self._count > 0 and self._prepare_dense_table(span)

    def _prepare_dense_table(self, span: float) -> bool:
        """Precompute offsets d(a, i) dphi for the cells in reach; False if too large (use the transform)."""
        candidates = self.graph.candidates_within(self.pinned_cells, self.die_off_cells)
        if self.graph.is_full_grid and self._count * len(candidates) > DENSE_TABLE_LIMIT:
            return False
        distances = self.graph.distances(self.pinned_cells, candidates)
        reach = (distances <= self.die_off_cells).any(axis=0)
        self._active = candidates[reach]
        offsets = distances[:, reach] * self.tolerance_rad
        offsets[~np.isfinite(offsets)] = 4 * span + 1.0  # across holes: never constraining
        self._offsets = np.ascontiguousarray(offsets)
        # One extra row per table holds the angle limit, so one reduction also applies the limits.
        self._lower_work = np.full((self._count + 1, len(self._active)), self.angle_min_rad)
        self._upper_work = np.full((self._count + 1, len(self._active)), self.angle_max_rad)
        self._lower_rows = self._lower_work[:self._count]
        self._upper_rows = self._upper_work[:self._count]
        return True

    @property
    def shape(self) -> tuple[int, int]:
        return self.graph.rows, self.graph.cols

    def check_pinned(self, pinned_angles_rad) -> np.ndarray:
        """Validate pinned angles (finite, within limits); shape (A,) or a batch (B, A)."""
        angles = np.asarray(pinned_angles_rad, dtype=float)
        if angles.ndim == 0 or angles.ndim > 2 or angles.shape[-1] != self._count:
            raise KinematicsError(f"expected {self._count} pinned angles (or a batch of them), "
                                  f"got shape {angles.shape}")
        low = self.angle_min_rad - FEASIBILITY_SLACK_RAD
        high = self.angle_max_rad + FEASIBILITY_SLACK_RAD
        if angles.ndim == 1 and self._count <= 64:
            valid = all(low <= value <= high for value in angles.tolist())  # NaN fails too
        else:
            valid = bool(((angles >= low) & (angles <= high)).all())
        if not valid:
            self._raise_invalid(angles)
        return angles

    def _raise_invalid(self, angles: np.ndarray):
        finite = np.isfinite(angles)
        if not finite.all():
            where = tuple(np.argwhere(~finite)[0])
            raise NonFiniteInputError(f"angle of {self.labels[where[-1]]} is {angles[where]}")
        outside = (angles < self.angle_min_rad - FEASIBILITY_SLACK_RAD) | (angles > self.angle_max_rad + FEASIBILITY_SLACK_RAD)
        where = tuple(np.argwhere(outside)[0])
        raise AngleOutOfRangeError(
            f"angle of {self.labels[where[-1]]} is {np.degrees(angles[where]):.3f} deg, outside the cell "
            f"limits [{np.degrees(self.angle_min_rad):.3f}, {np.degrees(self.angle_max_rad):.3f}] deg")

    def envelope(self, pinned_angles_rad) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) bounds on every cell within the angle limits, each of shape (..., cells).

        Accepts one set of pinned angles (A,) or a batch (B, A).  Raises
        ``InfeasibleActuationError`` when no lattice state satisfies them.
        """
        angles = self.check_pinned(pinned_angles_rad)
        lower = np.full(angles.shape[:-1] + (self.graph.size,), self.angle_min_rad)
        upper = np.full(angles.shape[:-1] + (self.graph.size,), self.angle_max_rad)
        if not self._count:
            return lower, upper
        if angles.ndim == 1:
            lower[self._active], upper[self._active] = self._bounds(angles)
        elif self.uses_dense_table:  # a batch in one broadcast: (B, A, 1) against (A, cells)
            column = angles[:, :, None]
            lower[:, self._active] = np.maximum((column - self._offsets).max(axis=1), self.angle_min_rad)
            upper[:, self._active] = np.minimum((column + self._offsets).min(axis=1), self.angle_max_rad)
            crossed = ((upper - lower).min(axis=1) < -FEASIBILITY_SLACK_RAD).nonzero()[0]
            if len(crossed):
                self._bounds(angles[crossed[0]])  # raises, naming the pair
        else:
            for row, pinned in enumerate(angles):
                lower[row], upper[row] = self._bounds(pinned)
        return lower, upper

    def _bounds(self, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Bounds for the active cells (dense) or all cells (transform); checks feasibility."""
        if self.uses_dense_table:
            column = angles.reshape(-1, 1)
            np.subtract(column, self._offsets, out=self._lower_rows)
            np.add(column, self._offsets, out=self._upper_rows)
            lower = self._lower_work.max(axis=0)
            upper = self._upper_work.min(axis=0)
        else:
            seeds = np.full(self.shape, -np.inf)
            rows, cols = np.divmod(self._pinned_index, self.graph.cols)
            seeds[rows, cols] = angles
            lower = np.maximum(_l1_max_transform(seeds, self.tolerance_rad).reshape(-1), self.angle_min_rad)
            seeds[rows, cols] = -angles
            upper = np.minimum(-_l1_max_transform(seeds, self.tolerance_rad).reshape(-1), self.angle_max_rad)
        if (upper - lower).min() < -FEASIBILITY_SLACK_RAD:
            self._raise_infeasible(angles, lower, upper)
        return lower, upper

    def _raise_infeasible(self, angles: np.ndarray, lower: np.ndarray, upper: np.ndarray):
        """Name the pinned pair whose bounds cross at the worst cell."""
        worst = int(np.argmin(upper - lower))
        cell = int(self._active[worst]) if self.uses_dense_table else worst
        to_cell = self.graph.distances(self.pinned_cells, [cell])[:, 0]
        i = int(np.argmax(angles - to_cell * self.tolerance_rad))
        j = int(np.argmin(angles + to_cell * self.tolerance_rad))
        distance = float(self.graph.distances([self.pinned_cells[i]], [self._pinned_index[j]])[0, 0])
        raise InfeasibleActuationError(self.labels[i], self.labels[j], abs(angles[i] - angles[j]),
                                       distance * self.tolerance_rad, int(distance))

    def apply(self, previous_rad: np.ndarray, pinned_angles_rad) -> np.ndarray:
        """New lattice state from the previous one and the pinned angles (radians)."""
        previous = np.asarray(previous_rad, dtype=float)
        if previous.shape != self.shape:
            raise KinematicsError(f"previous state has shape {previous.shape}, expected {self.shape}")
        if not np.isfinite(previous).all():
            raise NonFiniteInputError("previous state contains NaN or inf")
        angles = self.check_pinned(pinned_angles_rad)
        if angles.ndim != 1:
            raise KinematicsError(f"apply takes one set of pinned angles, got shape {angles.shape}")
        state = np.clip(previous, self.angle_min_rad, self.angle_max_rad).reshape(-1)
        return self.project_in_place(state, angles).reshape(self.shape)

    def project_in_place(self, state: np.ndarray, angles: np.ndarray) -> np.ndarray:
        """Clamp a flat, finite state already within the angle limits into the envelope, in place.

        For callers that own a valid state and validated angles (``check_pinned``).
        """
        if self._count:
            lower, upper = self._bounds(angles)
            if len(self._active) < self.graph.size:
                active = self._active
                state[active] = np.minimum(np.maximum(state[active], lower), upper)
            else:
                np.maximum(state, lower, out=state)
                np.minimum(state, upper, out=state)
            state[self._pinned_index] = angles
        return state


class BacklashLattice:
    """A lattice that remembers its cell angles between commands (hysteresis)."""

    def __init__(self, operator: PlayOperator, initial_rad: float | np.ndarray):
        self.operator = operator
        start = np.broadcast_to(np.asarray(initial_rad, dtype=float), operator.shape).copy()
        if not np.isfinite(start).all():
            raise NonFiniteInputError("initial state contains NaN or inf")
        self.state_rad = np.clip(start, operator.angle_min_rad, operator.angle_max_rad)

    def step(self, pinned_angles_rad) -> np.ndarray:
        """Apply pinned angles and return the new state; on invalid input the state is unchanged."""
        angles = self.operator.check_pinned(pinned_angles_rad)
        if angles.ndim != 1:
            raise KinematicsError(f"step takes one set of pinned angles, got shape {angles.shape}")
        state = self.state_rad.reshape(-1).copy()
        self.state_rad = self.operator.project_in_place(state, angles).reshape(self.operator.shape)
        return self.state_rad
