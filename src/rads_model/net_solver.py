"""Quasi-static 3D shape of a lattice as a net of rigid cells bending at their joints (ROS-free, numpy/scipy).

Nodes sit at the cell centres of a ``rows x cols`` lattice; two neighbouring cells meet at a
joint between their centres.  The unknowns are the node positions and, for every joint, its
out-of-plane bend, stored as the joint's offset from the chord between the two centres
(``q = beta * frame pitch / 4``, mm: for two equal half-cells the joint's height above the
chord for small bends).  The two half-cells of a joint are straight arms of lengths
``l_u, l_v`` (half of each cell's pitch) meeting at the bend ``beta``, so the chord between
the centres is ``L(beta) = sqrt(l_u^2 + l_v^2 + 2 l_u l_v cos(beta))``: a joint that bends
shortens its chord, as a real lattice takes extra length out of the plane by rocking its
cells at their joints.  The energy (dimensionless, lengths in mm) is

    E = stretch * sum_joints ((|x_v - x_u| - L(beta)) / (l_u + l_v))^2       rows and columns
      + shear * stretch * sum_diagonals ((|x_b - x_a| - l) / l)^2          keeps the plane from shearing
      + sum_joints f(|beta|) + band_stiffness * beta^2                      the dead band, at the joints
      + cell_stiffness * sum_cells r^2                                      the cells are rigid
      + sum_in-plane bends (f(|k|) + band_stiffness * k^2) / l^2           in-plane bends, at the nodes
      + gravity * sum_nodes z
      + floor_stiffness * sum_(nodes, joints) min(0, z - floor)^2           only with a floor

with ``f(x) = max(0, x - c)^2`` (a cubic onset over the first ``SMOOTHING * c`` beyond the
band ``c``): a joint bends freely up to the dead band (the paper's phi = arctan(b/t)) and
stiffly beyond.  ``r`` is the kink of a cell at its centre along a row (column): the slope of
its arm on one side minus the slope on the other, each arm's slope being the chord's slope
in the row's vertical plane (x-z for a row, y-z for a column) plus the arm's angle to the
chord in the joint's triangle.  A large ``cell_stiffness`` (100 times a joint beyond its band)
makes the cells straight, so the net bends only at its joints: a
compressed row can no longer zig-zag node by node for free (its centres stay smooth), it
rocks its cells at the joints instead.  ``k`` is the in-plane (lateral) component of
``x_a - 2 x_m + x_b`` over three consecutive nodes, with the band ``2 l sin(dead_band / 2)``.

Boundary conditions per side (x_min: column 0, x_max: last column, y_min: row 0, y_max:
last row): ``free``; ``pinned`` and ``suspended`` hold the side's nodes at the frame, free to
rotate across the side (the joints between two held cells stay straight: the frame holds
them); ``clamped`` also holds the side cells' tangent across the side at a clamp angle,
through fixed ghost nodes one bar beyond the side (a cell kink against a fixed, straight arm).
The frame is the layout at the reference pitch, with the x span set to ``end_to_end_mm``
when the scene gives one.

The equilibrium is found by Newton's method.  The sparse Hessian fills a pattern built
once; ``sparse_cholesky.SparseCholesky`` (a nested-dissection ordering and CHOLMOD's
supernodal Cholesky) factors it and tells whether it is positive definite.  Where it is not (a compressed net
before it buckles), the step uses its convex part (the negative geometric stiffness of
compressed bars and the curvature of the nonlinear measures left out) with an adaptive
Levenberg shift.  A trust region caps each step, a backtracking (Armijo) line search makes
every accepted step lower the energy, and a factorization is reused while it keeps cutting
the force fast.  The solve has converged when the largest force on a free coordinate is
below ``tolerance``; otherwise ``NetSolverError`` is raised.  A solve starts from
``previous`` (warm, for streaming) or from the flat frame layout lifted by
``start_heights_mm`` (optionally with ``start_joint_offsets_mm``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping, NamedTuple, Optional

import numpy as np
from scipy.linalg import eigh
from scipy.sparse import csc_matrix, csr_matrix
from scipy.sparse.linalg import ArpackError, ArpackNoConvergence, eigsh

from .sparse_cholesky import SparseCholesky

SIDES = ("x_min", "x_max", "y_min", "y_max")
#: Largest move of any coordinate in one Newton step, in frame pitches.
MAX_STEP_PITCHES = 0.25
#: Width of the smoothed band edge, as a fraction of the band.
SMOOTHING = 0.05
#: Relative energy change below which a step counts as not raising the energy (float round-off).
ROUNDOFF = 1e-13
#: A factorization is reused for the next step while each step cuts the largest force by this factor.
REUSE_BELOW = 0.25
#: After a convex step, retry exact Newton once the largest force has fallen by this factor.
EXACT_BELOW = 0.5
#: Convex steps in a row that do not halve the largest force while the Hessian is indefinite and the
#: force is within ``SADDLE_FORCES`` times the tolerance: the net creeps towards a saddle, and the next
#: step goes down its most negative curvature instead.
STALL_STEPS = 10
SADDLE_FORCES = 1e3
#: Up to this many unknowns the lowest curvature comes from a dense eigensolver (tens of ms), above it
#: from Lanczos (ARPACK).
DENSE_EIGEN_SIZE = 2000
HELD = ("pinned", "suspended", "clamped")
#: After a full Newton step lowers the energy, these multiples of it are tried while they lower it
#: further (inside the trust region): a net sliding along one of its mechanisms (a row's cells
#: rocking at their joints) gets there in fewer factorizations.
EXPAND = (2.0, 4.0)
#: ... but only when the energy's slope along the step, at the step's end, is still this fraction of
#: its slope at the start (on a quadratic it is zero there: a longer step would only cost an evaluation).
EXPAND_SLOPE = 0.25
#: Largest pitch change of the forward difference of the forces in ``pitch_response``, mm: the
#: truncation error (about this over the pitch, relative) and the round-off (the forces' terms'
#: round-off over this) are both below 1e-7 of the response.
PITCH_DIFFERENCE_MM = 1e-6


class NetSolverError(RuntimeError):
    """The net equilibrium did not converge (or the problem is malformed); the message says why."""


@dataclass(frozen=True)
class NetParameters:
    """Material and load constants of the net (dimensionless energy, lengths in mm)."""

    dead_band_rad: float = 0.0  # free bend per joint
    stretch: float = 1e4  # bar stiffness relative to bending
    shear: float = 1e-2  # diagonal bars, relative to ``stretch``
    band_stiffness: float = 1e-4  # bend stiffness inside the dead band, relative to beyond it
    gravity: float = 1e-4  # weight per node, energy per mm of height
    floor_mm: Optional[float] = None  # a table under the net, or None
    floor_stiffness: float = 10.0
    clamp_angles_rad: Mapping[str, float] = field(default_factory=dict)  # per clamped side, default 0
    cell_stiffness: float = 100.0  # a cell's kink at its centre, relative to a joint bent beyond its band

    def __post_init__(self):
        for name in ("dead_band_rad", "stretch", "shear", "band_stiffness", "gravity", "floor_stiffness",
                     "cell_stiffness"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"NetParameters.{name} must be a finite number >= 0, got {value!r}")
        if self.stretch <= 0 or self.band_stiffness <= 0 or self.cell_stiffness <= 0:
            raise ValueError("NetParameters.stretch, .band_stiffness and .cell_stiffness must be > 0")
        if self.floor_mm is not None and not math.isfinite(self.floor_mm):
            raise ValueError(f"NetParameters.floor_mm must be finite or None, got {self.floor_mm!r}")
        for side, angle in self.clamp_angles_rad.items():
            if side not in SIDES or not math.isfinite(angle):
                raise ValueError(f"NetParameters.clamp_angles_rad: bad entry {side!r}: {angle!r}")


@dataclass(frozen=True)
class NetShape:
    positions_mm: np.ndarray  # (rows, cols, 3) cell centres: x along columns, y along rows, z up
    energy: float
    iterations: int
    max_force: float  # largest force left on a free coordinate
    energies: tuple[float, ...]  # energy after each accepted step (non-increasing)
    joint_offsets_mm: np.ndarray  # per joint (row joints row-major, then column joints): bend x frame pitch / 4
    row_joints_mm: np.ndarray  # (rows, cols - 1, 3): the joint between cells (r, c) and (r, c + 1)
    col_joints_mm: np.ndarray  # (rows - 1, cols, 3): the joint between cells (r, c) and (r + 1, c)
    factorizations: int = 0  # sparse Cholesky factorizations the solve took (positive definite or not)

    @property
    def heights_mm(self) -> np.ndarray:
        return self.positions_mm[..., 2]


class _Rest(NamedTuple):
    arm_u: np.ndarray  # per bar (joints, then ghost bars): the first cell's half pitch, mm
    arm_v: np.ndarray  # the second cell's
    diagonal_rest: np.ndarray  # mm
    bar_weight: np.ndarray  # per joint's chord stretch / (l_u + l_v)^2, then per diagonal stretch * shear / rest^2
    lateral_scale: np.ndarray  # 1 / rest^2 per in-plane bend
    lateral_band: np.ndarray  # |k| at the dead band's edge, mm
    floor_arm: np.ndarray  # per joint: l_u (the joint seen from the first cell)


def _pairs(*groups: np.ndarray) -> np.ndarray:
    return np.stack(groups, axis=1)


def _dead_zone(x: np.ndarray, band, width):
    """The band law and its first two derivatives at ``x >= 0``: free up to ``band``, then
    ``(x - band)^2`` with a cubic onset over ``width`` (C2, so Newton converges at the band edge);
    without a band, ``x^2``."""
    over = np.maximum(x - band, 0.0)
    smooth = np.asarray(width) > 0
    safe = np.where(smooth, width, 1.0)
    m = np.where(smooth, np.minimum(over, width), 0.0)
    value = m ** 3 / (3 * safe) + (over - m) * over
    first = m * m / safe + 2 * (over - m)
    second = np.where(smooth, 2 * m / safe, 2.0)
    return value, first, second


_EYE = np.eye(3)
_PAIR = np.array([[1.0, -1.0], [-1.0, 1.0]])  # a bar's two ends
_KINK_LOW = np.array([[1.0, -1.0, 0.0], [-1.0, 1.0, 0.0], [0.0, 0.0, 0.0]])  # (low u, cell, high v)
_KINK_HIGH = np.array([[0.0, 0.0, 0.0], [0.0, 1.0, -1.0], [0.0, -1.0, 1.0]])
_LATERAL = np.array([1.0, -2.0, 1.0])
_LATERAL_OUTER = np.outer(_LATERAL, _LATERAL).ravel()


def _block(rows: np.ndarray, cols: Optional[np.ndarray] = None) -> tuple[np.ndarray, np.ndarray]:
    """Row and column indices of every entry of every element's dense block (row-major)."""
    cols = rows if cols is None else cols
    return np.repeat(rows, cols.shape[1], axis=1).ravel(), np.tile(cols, (1, rows.shape[1])).ravel()


class NetSolver:
    """Equilibria of one lattice topology and boundary; build once, solve many times."""

    def __init__(self, rows: int, cols: int, boundary: Mapping[str, str], frame_pitch_mm: float,
                 parameters: NetParameters = NetParameters(), end_to_end_mm: Optional[float] = None,
                 held_cells: tuple[tuple[int, int], ...] = ()):
        """``held_cells``: cells whose height each solve sets (linear stages), free in the plane."""
        if rows < 1 or cols < 1 or rows * cols < 2:
            raise ValueError(f"a net needs at least two nodes, got {rows}x{cols}")
        if not (math.isfinite(frame_pitch_mm) and frame_pitch_mm > 0):
            raise ValueError(f"frame_pitch_mm must be > 0, got {frame_pitch_mm!r}")
        for side, kind in boundary.items():
            if side not in SIDES or kind not in ("free",) + HELD:
                raise ValueError(f"boundary {side}: {kind!r} is not one of free, pinned, suspended, clamped")
        self.rows, self.cols, self.parameters = rows, cols, parameters
        self._max_step_mm = MAX_STEP_PITCHES * frame_pitch_mm
        #: bend angle per mm of joint offset
        self._bend_per_mm = 4.0 / frame_pitch_mm
        self.boundary = {side: boundary.get(side, "free") for side in SIDES}
        n = rows * cols
        index = np.arange(n).reshape(rows, cols)
        span_x = end_to_end_mm if end_to_end_mm is not None else frame_pitch_mm * (cols - 1)
        x = np.linspace(0.0, span_x, cols) if cols > 1 else np.zeros(1)
        y = np.arange(rows) * frame_pitch_mm
        frame = np.zeros((n, 3))
        frame[:, 0] = np.tile(x, rows)
        frame[:, 1] = np.repeat(y, cols)

        # joints along rows (x) and columns (y); diagonals for shear; in-plane bends
        self._row_bars = _pairs(index[:, :-1].ravel(), index[:, 1:].ravel())
        self._col_bars = _pairs(index[:-1, :].ravel(), index[1:, :].ravel())
        row_joint = np.arange(len(self._row_bars)).reshape(rows, cols - 1)
        col_joint = len(self._row_bars) + np.arange(len(self._col_bars)).reshape(rows - 1, cols)
        self._diagonals = np.concatenate([_pairs(index[:-1, :-1].ravel(), index[1:, 1:].ravel()),
                                          _pairs(index[:-1, 1:].ravel(), index[1:, :-1].ravel())])
        lateral = [_pairs(index[:, :-2].ravel(), index[:, 1:-1].ravel(), index[:, 2:].ravel()),
                   _pairs(index[:-2, :].ravel(), index[1:-1, :].ravel(), index[2:, :].ravel())]
        lateral_axis = [np.full(len(lateral[0]), 1), np.full(len(lateral[1]), 0)]  # rows bend in y, columns in x
        # a cell's kink along a row: (joint on its low side, joint on its high side)
        kinks = [_pairs(row_joint[:, :-1].ravel(), row_joint[:, 1:].ravel()),
                 _pairs(col_joint[:-1, :].ravel(), col_joint[1:, :].ravel())]
        self._joint_count = len(self._row_bars) + len(self._col_bars)

        # held sides, and for clamped sides fixed ghost nodes one bar beyond the side, each with a
        # fixed straight ghost joint to its side node: the arm the side cell is clamped to
        fixed = np.zeros((n, 3), dtype=bool)
        side_nodes = {"x_min": index[:, 0], "x_max": index[:, -1], "y_min": index[0, :], "y_max": index[-1, :]}
        inner = {"x_min": index[:, 1] if cols > 1 else None, "x_max": index[:, -2] if cols > 1 else None,
                 "y_min": index[1, :] if rows > 1 else None, "y_max": index[-2, :] if rows > 1 else None}
        first_joint = {"x_min": row_joint[:, 0] if cols > 1 else None, "x_max": row_joint[:, -1] if cols > 1 else None,
                       "y_min": col_joint[0, :] if rows > 1 else None, "y_max": col_joint[-1, :] if rows > 1 else None}
        ghost_positions, ghost_parents, ghost_bars, ghost_axes = [], [], [], []
        for side, kind in self.boundary.items():
            if kind == "free":
                continue
            fixed[side_nodes[side]] = True
            if kind == "clamped" and inner[side] is not None:
                angle = parameters.clamp_angles_rad.get(side, 0.0)
                outward = -1.0 if side.endswith("min") else 1.0
                axis = 0 if side.startswith("x") else 1
                offset = np.zeros(3)
                offset[axis] = outward * frame_pitch_mm * math.cos(angle)
                offset[2] = outward * frame_pitch_mm * math.sin(angle)  # tangent elevation along +x / +y
                ids = n + len(ghost_positions) + np.arange(len(side_nodes[side]))
                ghost_positions.extend(frame[side_nodes[side]] + offset)
                ghost_parents.extend(side_nodes[side])
                bars = self._joint_count + len(ghost_bars) + np.arange(len(ids))
                ghost_bars.extend(_pairs(ids, side_nodes[side]) if outward < 0 else _pairs(side_nodes[side], ids))
                ghost_axes.extend([axis] * len(ids))
                lateral.append(_pairs(ids, side_nodes[side], inner[side]))
                lateral_axis.append(np.full(len(ids), 1 - axis))
                kinks.append(_pairs(bars, first_joint[side]) if outward < 0 else _pairs(first_joint[side], bars))
        self._held = np.array([index[tuple(cell)] for cell in held_cells], dtype=int)
        fixed[self._held, 2] = True
        self._ghost_parents = np.array(ghost_parents, dtype=int)
        self.node_count = n + len(ghost_parents)
        self.frame_mm = np.vstack([frame, np.reshape(ghost_positions, (-1, 3))])
        fixed = np.vstack([fixed, np.ones((len(ghost_parents), 3), dtype=bool)])

        # every bar with a joint: the real joints, then the clamps' ghost bars (their joints held straight)
        self._bars = np.concatenate([self._row_bars, self._col_bars, np.reshape(ghost_bars, (-1, 2))]).astype(int)
        self._bar_axis = np.concatenate([np.zeros(len(self._row_bars), int), np.ones(len(self._col_bars), int),
                                         np.array(ghost_axes, dtype=int)])
        self._lateral = np.concatenate(lateral)
        self._lateral_axis = np.concatenate(lateral_axis)
        self._kinks = np.concatenate(kinks).astype(int)
        self._joint_base = 3 * self.node_count
        self.size_all = self._joint_base + len(self._bars)
        # a joint between two held cells (along a held side) stays straight: the frame holds it
        held_ends = fixed.all(axis=1)[self._bars].all(axis=1)
        free = np.concatenate([~fixed.ravel(), (np.arange(len(self._bars)) < self._joint_count) & ~held_ends])
        if not free[: 3 * self.node_count].any():
            raise ValueError("every node is held: nothing to solve")
        self.free = free
        self._free_index = np.flatnonzero(free)
        self._frame_state = np.concatenate([self.frame_mm.ravel(), np.zeros(len(self._bars))])
        self._build_pattern()

    # -- sparse pattern, built once ------------------------------------------------------
    def _build_pattern(self) -> None:
        """Degrees of freedom of every element, and each element block entry's slot in the free-free CSC data."""
        def nodes3(ids):
            return (3 * ids[:, :, None] + np.arange(3)).reshape(len(ids), 3 * ids.shape[1])
        J = self._joint_count
        joints = (self._joint_base + np.arange(J))[:, None]
        self._bar_ends = np.concatenate([self._bars[:J], self._diagonals]).astype(int)
        bar_dofs = nodes3(self._bar_ends)
        # in the bar's vertical plane: (horizontal axis, z) of both ends
        h = self._bar_axis
        self._plane_dofs = np.stack([3 * self._bars[:, 0] + h, 3 * self._bars[:, 0] + 2,
                                     3 * self._bars[:, 1] + h, 3 * self._bars[:, 1] + 2], axis=1)
        low, high = self._kinks.T
        # a kink: the low bar's (u, v) and the high bar's v plane coordinates (the cell is low's v and high's u)
        kink_dofs = np.concatenate([self._plane_dofs[low], self._plane_dofs[high][:, 2:],
                                    (self._joint_base + low)[:, None], (self._joint_base + high)[:, None]], axis=1)
        self._lateral_dofs = 3 * self._lateral + self._lateral_axis[:, None]
        floor_dofs = np.concatenate([self._plane_dofs[:J], joints], axis=1)
        chord_dofs = bar_dofs[:J]
        # blocks in the order _terms fills them: bars, chord-joint couplings (both ways), kinks,
        # in-plane bends, the floor under the joints; then the diagonal
        blocks = [_block(bar_dofs), _block(chord_dofs, joints), _block(joints, chord_dofs), _block(kink_dofs),
                  _block(self._lateral_dofs)]
        gradient_blocks = [bar_dofs, kink_dofs, self._lateral_dofs]
        if self.parameters.floor_mm is not None:
            blocks.append(_block(floor_dofs))
            gradient_blocks.append(floor_dofs)
        diag = np.arange(self.size_all)
        rows_all = np.concatenate([r for r, _ in blocks] + [diag])
        cols_all = np.concatenate([c for _, c in blocks] + [diag])
        reduced = np.full(self.size_all, -1)
        reduced[self._free_index] = np.arange(len(self._free_index))
        keep = (reduced[rows_all] >= 0) & (reduced[cols_all] >= 0)
        r, c = reduced[rows_all[keep]], reduced[cols_all[keep]]
        size = len(self._free_index)
        keys, slot = np.unique(c.astype(np.int64) * size + r, return_inverse=True)
        self._indices = (keys % size).astype(np.int32)
        self._indptr = np.searchsorted(keys // size, np.arange(size + 1)).astype(np.int32)
        # the assembly: every kept entry of every block added into its slot of the CSC data
        self._assembly = csr_matrix((np.ones(len(slot)), (slot, np.flatnonzero(keep))),
                                    shape=(len(self._indices), len(keep)))
        self._size = size
        self._cholesky = SparseCholesky(self._indices, self._indptr, size)
        self._gradient_ids = np.concatenate([dofs.ravel() for dofs in gradient_blocks])

    # -- energy, gradient, Hessian -------------------------------------------------------
    def _rest(self, pitch_mm: np.ndarray) -> _Rest:
        """Per-solve constants from the pitch: arm and rest lengths, the in-plane bend band."""
        pitch = np.asarray(pitch_mm, dtype=float)
        if pitch.shape != (self.rows, self.cols) or not np.isfinite(pitch).all() or (pitch <= 0).any():
            raise ValueError(f"pitch_mm must be a finite positive ({self.rows}, {self.cols}) array")
        flat = np.concatenate([pitch.ravel(), pitch.ravel()[self._ghost_parents]])  # a ghost has its edge's pitch
        arm_u, arm_v = flat[self._bars[:, 0]] / 2, flat[self._bars[:, 1]] / 2
        chord = (arm_u + arm_v)[: self._joint_count]
        nr = len(self._row_bars)
        row_rest = chord[:nr].reshape(self.rows, self.cols - 1)
        col_rest = chord[nr:].reshape(self.rows - 1, self.cols)
        # both diagonals of a quad: the hypotenuse of its mean side lengths (mirror-symmetric)
        quad = np.hypot((row_rest[:-1] + row_rest[1:]) / 2, (col_rest[:, :-1] + col_rest[:, 1:]) / 2).ravel()
        diagonal = np.concatenate([quad, quad])
        p = self.parameters
        a, m, b = self._lateral.T
        lateral_rest = (flat[a] + 2 * flat[m] + flat[b]) / 4
        weights = np.concatenate([p.stretch / chord ** 2, p.stretch * p.shear / diagonal ** 2])
        return _Rest(arm_u, arm_v, diagonal, weights,
                     1.0 / lateral_rest ** 2, 2 * lateral_rest * math.sin(p.dead_band_rad / 2),
                     arm_u[: self._joint_count])

    @property
    def factorizations(self) -> int:
        """Sparse Cholesky factorizations since the net was built (solves and ``pitch_response``)."""
        return self._cholesky.factorizations

    def rest_lengths(self, pitch_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Chord rest lengths of the joints (straight, mm) and of the diagonals, from a (rows, cols) pitch."""
        rest = self._rest(pitch_mm)
        return (rest.arm_u + rest.arm_v)[: self._joint_count], rest.diagonal_rest

    def _state(self, positions_mm: np.ndarray, joint_offsets_mm: Optional[np.ndarray] = None) -> np.ndarray:
        """The unknowns' vector for cell centres (free coordinates; held ones stay on the frame) and joint offsets."""
        U = self._frame_state.copy()
        n3 = 3 * self.rows * self.cols
        U[:n3] = np.where(self.free[:n3], np.asarray(positions_mm, dtype=float).reshape(-1), U[:n3])
        if joint_offsets_mm is not None:
            offsets = np.asarray(joint_offsets_mm, dtype=float).reshape(-1)
            if offsets.shape != (self._joint_count,) or not np.isfinite(offsets).all():
                raise ValueError(f"joint_offsets_mm must be {self._joint_count} finite offsets")
            U[self._joint_base: self._joint_base + self._joint_count] = offsets
        return U

    def energy(self, pitch_mm: np.ndarray, positions_mm: np.ndarray,
               joint_offsets_mm: Optional[np.ndarray] = None) -> float:
        """The net's energy for a pitch, (rows, cols, 3) node positions (held nodes at the frame)
        and the joint offsets (default: every joint straight)."""
        return self._terms(self._state(positions_mm, joint_offsets_mm), self._rest(pitch_mm), False)[0]

    def _angles(self, U: np.ndarray, rest: _Rest):
        """Per bar: the chord's slope in its vertical plane with its gradient over the plane
        coordinates (u_h, u_z, v_h, v_z) (and the pieces of its Hessian), the bend, and each arm's
        angle to the chord with its first two derivatives in the bend."""
        P = U[self._plane_dofs]
        dh, dz = P[:, 2] - P[:, 0], P[:, 3] - P[:, 1]
        rho2 = np.maximum(dh * dh + dz * dz, 1e-24)
        slope = np.arctan2(dz, dh)
        g = np.stack([-dz, dh], axis=1) / rho2[:, None]  # d slope / d (dh, dz)
        beta = self._bend_per_mm * U[self._joint_base:]
        lu, lv = rest.arm_u, rest.arm_v
        cos, sin = np.cos(beta), np.sin(beta)
        chord2 = lu * lu + lv * lv + 2 * lu * lv * cos
        gamma_u = np.arctan2(lv * sin, lu + lv * cos)  # the first cell's arm, above the chord for beta > 0
        du = (lu * lv * cos + lv * lv) / chord2
        ddu = lu * lv * sin * (lv * lv - lu * lu) / chord2 ** 2
        return slope, g, (dh, dz, rho2), beta, (cos, sin, chord2), gamma_u, du, ddu

    def _terms(self, U: np.ndarray, rest: _Rest, hessian: bool):
        """Energy, gradient over every unknown, and the free-free Hessian's CSC values: with
        ``hessian`` the pair of functions (exact Hessian, its convex part), else a function giving
        that pair later (from this evaluation's intermediate results; each assembled when called)."""
        p = self.parameters
        c = self._bend_per_mm
        J, jb = self._joint_count, self._joint_base
        X = U[:jb].reshape(-1, 3)
        slope, g, plane, beta, (cos, sin, chord2), gamma_u, du, ddu = self._angles(U, rest)
        gradient = np.zeros(self.size_all)
        joint_grad = gradient[jb: jb + J]  # a view: the joints' own terms add into it

        # bars: the joints' chords w (|d| - L(beta))^2, then the diagonals w (|d| - l)^2
        ends = self._bar_ends
        d = X[ends[:, 1]] - X[ends[:, 0]]
        length = np.sqrt(np.einsum("ij,ij->i", d, d))
        length_safe = np.maximum(length, 1e-12)
        unit = d / length_safe[:, None]
        lu, lv = rest.arm_u[:J], rest.arm_v[:J]
        chord = np.sqrt(chord2[:J])
        luv = lu * lv
        dL = -luv * sin[:J] / chord
        ddL = -luv * (cos[:J] * chord2[:J] + luv * sin[:J] ** 2) / chord ** 3
        e = length - np.concatenate([chord, rest.diagonal_rest])
        w = rest.bar_weight
        energy = float(w @ (e * e))
        force = 2 * w * e
        grads = [(force[:, None] * np.concatenate([-unit, unit], axis=1)).ravel()]
        joint_grad -= force[:J] * c * dL

        # joints' bends, in the dead band
        bj = beta[:J]
        band = p.dead_band_rad
        value, first, second = _dead_zone(np.abs(bj), band, SMOOTHING * band)
        energy += float(np.sum(value) + p.band_stiffness * (bj @ bj))
        joint_grad += c * (first * np.sign(bj) + 2 * p.band_stiffness * bj)

        # cells' kinks: r = slope_high - slope_low + gamma_v(low) + gamma_u(high), gamma_v = beta - gamma_u
        low, high = self._kinks.T
        K = p.cell_stiffness
        r = slope[high] - slope[low] + beta[low] - gamma_u[low] + gamma_u[high]
        energy += float(K * (r @ r))
        g_low, g_high = g[low], g[high]
        grad_r = np.concatenate([g_low, -g_low - g_high, g_high, (c * (1.0 - du[low]))[:, None],
                                 (c * du[high])[:, None]], axis=1)  # (kinks, 8): low u, shared cell, high v, joints
        grads.append(((2 * K) * r[:, None] * grad_r).ravel())

        # in-plane bends at the nodes
        k = U[self._lateral_dofs] @ _LATERAL
        lband = rest.lateral_band
        lvalue, lfirst, lsecond = _dead_zone(np.abs(k), lband, SMOOTHING * lband)
        energy += float(rest.lateral_scale @ (lvalue + p.band_stiffness * k * k))
        lateral_slope = rest.lateral_scale * (lfirst * np.sign(k) + 2 * p.band_stiffness * k)
        grads.append(np.outer(lateral_slope, _LATERAL).ravel())

        # gravity; the floor, under the nodes and the joints (a joint's height: z_u + l_u sin(slope + gamma_u))
        n = self.rows * self.cols
        z = U[2: 3 * self.node_count: 3]
        energy += p.gravity * float(np.sum(z[:n]))
        gradient[2: 3 * n: 3] += p.gravity
        if p.floor_mm is not None:
            below = np.minimum(0.0, z - p.floor_mm)
            below[n:] = 0.0
            energy += p.floor_stiffness * float(below @ below)
            gradient[2: 3 * self.node_count: 3] += 2 * p.floor_stiffness * below
            phi = slope[:J] + gamma_u[:J]
            arm = rest.floor_arm
            joint_below = np.minimum(0.0, X[ends[:J, 0], 2] + arm * np.sin(phi) - p.floor_mm)
            energy += p.floor_stiffness * float(joint_below @ joint_below)
            grad_phi = np.concatenate([-g[:J], g[:J], (c * du[:J])[:, None]], axis=1)  # (J, 5)
            grad_z = (arm * np.cos(phi))[:, None] * grad_phi
            grad_z[:, 1] += 1.0
            grads.append(((2 * p.floor_stiffness * joint_below)[:, None] * grad_z).ravel())
        gradient += np.bincount(self._gradient_ids, weights=np.concatenate(grads), minlength=self.size_all)

        def later():
            """The Hessian: exact blocks, each with its convex part (negative geometric stiffness of
            compressed bars and the nonlinear measures' curvature left out)."""
            uu = unit[:, :, None] * unit[:, None, :]
            geometric = (e / length_safe)[:, None, None] * (_EYE - uu)  # e (I - uu) / |d|: < 0 in compression
            compressed = e < 0

            def bar_blocks(convex: bool) -> np.ndarray:
                m = uu + (np.where(compressed[:, None, None], 0.0, geometric) if convex else geometric)
                return ((2 * w)[:, None, None, None, None] * _PAIR[None, :, None, :, None]
                        * m[:, None, :, None, :]).reshape(-1)
            # a chord's coupling of its ends to its joint, and the joint's own curvature in it
            cross = ((2 * w[:J] * -c * dL)[:, None] * np.concatenate([-unit[:J], unit[:J]], axis=1)).ravel()
            joint_gn = 2 * w[:J] * (c * dL) ** 2
            joint_geo = -2 * w[:J] * e[:J] * ddL * c * c  # < 0 in compression
            joint_curv = c * c * (second + 2 * p.band_stiffness)

            kink = (2 * K) * grad_r[:, :, None] * grad_r[:, None, :]
            dh, dz, rho2 = plane
            hxx, hxz = 2 * dh * dz / rho2 ** 2, (dz * dz - dh * dh) / rho2 ** 2
            hs = np.stack([hxx, hxz, hxz, -hxx], axis=1).reshape(-1, 2, 2)  # slope over (dh, dz)
            nodes = (hs[high][:, None, :, None, :] * _KINK_HIGH[None, :, None, :, None]
                     - hs[low][:, None, :, None, :] * _KINK_LOW[None, :, None, :, None]).reshape(-1, 6, 6)
            kink_rest = np.zeros_like(kink)
            kink_rest[:, :6, :6] = nodes
            kink_rest[:, 6, 6] = -c * c * ddu[low]
            kink_rest[:, 7, 7] = c * c * ddu[high]
            kink_rest *= ((2 * K) * r)[:, None, None]
            lateral = (rest.lateral_scale * (lsecond + 2 * p.band_stiffness))[:, None] * _LATERAL_OUTER

            floor_gn = floor_rest = None
            diagonal = np.zeros(self.size_all)
            if p.floor_mm is not None:
                diagonal[2: 3 * self.node_count: 3] = 2 * p.floor_stiffness * (below < 0)
                touching = (2 * p.floor_stiffness * (joint_below < 0))[:, None, None]
                floor_gn = touching * grad_z[:, :, None] * grad_z[:, None, :]
                hj = hs[:J]
                hphi = np.zeros((J, 5, 5))
                hphi[:, :4, :4] = (hj[:, None, :, None, :] * _PAIR[None, :, None, :, None]).reshape(-1, 4, 4)
                hphi[:, 4, 4] = c * c * ddu[:J]
                floor_rest = (2 * p.floor_stiffness * joint_below * arm)[:, None, None] * (
                    np.cos(phi)[:, None, None] * hphi - np.sin(phi)[:, None, None] * grad_phi[:, :, None]
                    * grad_phi[:, None, :])

            def values(convex: bool) -> np.ndarray:
                joints = joint_gn + joint_curv + (np.maximum(joint_geo, 0.0) if convex else joint_geo)
                diagonal[jb: jb + J] = joints
                blocks = [bar_blocks(convex), cross, cross, (kink if convex else kink + kink_rest).ravel(),
                          lateral.ravel()]
                if floor_gn is not None:
                    blocks.append((floor_gn if convex else floor_gn + floor_rest).ravel())
                return self._assembly @ np.concatenate(blocks + [diagonal])
            return (lambda: values(False)), (lambda: values(True))
        return energy, gradient, later() if hessian else later

    # -- public --------------------------------------------------------------------------
    def solve(self, pitch_mm: np.ndarray, previous: Optional[NetShape] = None,
              start_heights_mm: Optional[np.ndarray] = None, held_heights_mm: Optional[np.ndarray] = None,
              tolerance: float = 1e-8, max_iterations: int = 200,
              start_joint_offsets_mm: Optional[np.ndarray] = None) -> NetShape:
        """Equilibrium for a per-cell pitch (rows, cols) in mm; see the module docstring.

        ``held_heights_mm``: one height per held cell (default 0).
        """
        if not (math.isfinite(tolerance) and tolerance > 0):
            raise ValueError(f"tolerance must be > 0, got {tolerance!r}")
        rest = self._rest(pitch_mm)
        n = self.rows * self.cols
        if previous is not None:
            if previous.positions_mm.shape != (self.rows, self.cols, 3):
                raise ValueError("previous shape belongs to another net")
            U = self._state(previous.positions_mm, previous.joint_offsets_mm)
        else:
            U = self._state(self.frame_mm[:n], start_joint_offsets_mm)
            if start_heights_mm is not None:
                lift = np.asarray(start_heights_mm, dtype=float).reshape(-1)
                if lift.shape != (n,) or not np.isfinite(lift).all():
                    raise ValueError(f"start_heights_mm must be a finite ({self.rows}, {self.cols}) array")
                U[2: 3 * n: 3] += np.where(self.free[2: 3 * n: 3], lift, 0.0)
        if held_heights_mm is not None:
            held = np.asarray(held_heights_mm, dtype=float).reshape(-1)
            if held.shape != self._held.shape or not np.isfinite(held).all():
                raise ValueError(f"held_heights_mm must be {len(self._held)} finite heights")
            U[3 * self._held + 2] = held
        free = self._free_index
        energy, gradient, later = self._terms(U, rest, False)
        energies = [energy]
        factorizations = self.factorizations
        try_exact, previous_force = True, math.inf
        reuse = None  # the last positive definite factorization, kept while it keeps converging fast
        shift = 1e-9
        slow = 0  # convex steps in a row that did not halve the largest force
        for iteration in range(max_iterations + 1):
            g = gradient[free]
            max_force = float(np.abs(g).max())
            if not math.isfinite(max_force):
                raise NetSolverError(f"non-finite forces after {iteration} iterations")
            if max_force <= tolerance:
                return self._shape(U, rest, energy, iteration, max_force, energies,
                                   self.factorizations - factorizations)
            if iteration == max_iterations:
                break
            if reuse is not None and max_force > REUSE_BELOW * previous_force:
                reuse = None  # the old factorization no longer converges fast enough
            accepted = self._line_search(U, reuse(-g), g, energy, rest, halvings=2) if reuse else None
            if accepted is None:
                reuse = None
                exact_part, convex_part = later()
                if try_exact:  # pure Newton towards a minimum where the Hessian is positive definite
                    solve = self._cholesky.factor(exact_part())
                    if solve is not None:
                        accepted = self._line_search(U, solve(-g), g, energy, rest)
                        reuse = solve if accepted is not None else None
                if accepted is None and slow >= STALL_STEPS and max_force < SADDLE_FORCES * tolerance:
                    # creeping towards a saddle: leave it downhill
                    accepted = self._negative_curvature_step(U, exact_part(), g, energy, rest)
                    slow = 0
                if accepted is None:  # indefinite here: the convex part of the Hessian, shifted, descends
                    convex = convex_part()
                    scale = float(convex[self._cholesky.diagonal_slots].mean())
                    while accepted is None:
                        if shift > 1e6:
                            raise NetSolverError(f"no descent step found after {iteration} iterations "
                                                 f"(largest force {max_force:.3g})")
                        solve = self._cholesky.factor(convex, shift * scale)
                        if solve is not None:
                            accepted = self._line_search(U, solve(-g), g, energy, rest)
                        shift = shift * 100 if accepted is None else max(shift / 10, 1e-12)
                    try_exact = max_force < EXACT_BELOW * previous_force
                    slow = 0 if try_exact else slow + 1
                else:
                    try_exact, slow = True, 0
            previous_force = max_force
            U, energy, gradient, later = accepted
            energies.append(energy)
        raise NetSolverError(f"did not converge in {max_iterations} iterations: largest force {max_force:.3g} "
                             f"> tolerance {tolerance:.3g}")

    def _negative_curvature_step(self, U, hessian_data: np.ndarray, g: np.ndarray, energy: float, rest: _Rest):
        """A step down the Hessian's most negative curvature (the way off a saddle), as ``_line_search``
        returns it, or None where the Hessian has none."""
        hessian = csc_matrix((hessian_data, self._indices, self._indptr), shape=(self._size, self._size))
        if self._size <= DENSE_EIGEN_SIZE:
            values, vectors = eigh(hessian.toarray(), subset_by_index=[0, 0])
        else:
            try:
                values, vectors = eigsh(hessian, k=1, which="SA", tol=1e-6)
            except (ArpackNoConvergence, ArpackError):
                return None
        if values[0] >= 0:
            return None
        direction = vectors[:, 0] * (-1.0 if float(vectors[:, 0] @ g) > 0 else 1.0)
        return self._line_search(U, direction * (self._max_step_mm / float(np.abs(direction).max())), g, energy,
                                 rest)

    def _line_search(self, U, step, g, energy, rest: _Rest, halvings: int = 30):
        """(unknowns, energy, gradient, Hessian to come) after a step along ``step`` that lowers the
        energy, or None."""
        longest = float(np.abs(step).max()) if np.isfinite(step).all() else math.inf
        if longest > self._max_step_mm:  # trust region: nothing moves more than a fraction of a cell per step
            step = step * (self._max_step_mm / longest)
        slope = float(step @ g)
        if not (np.isfinite(step).all() and slope < 0):
            return None
        t = 1.0
        for _ in range(halvings + 1):
            trial = U.copy()
            trial[self._free_index] += t * step
            trial_energy, trial_gradient, trial_later = self._terms(trial, rest, False)
            # Armijo sufficient decrease, with room for round-off once the forces are tiny
            if math.isfinite(trial_energy) and trial_energy <= energy + 1e-4 * t * slope + ROUNDOFF * abs(energy):
                # a fresh Newton step along which the energy still falls steeply at its end (a
                # mechanism, where the quadratic model's curvature is too high): try longer ones
                if t == 1.0 and halvings > 2 and float(trial_gradient[self._free_index] @ step) < EXPAND_SLOPE * slope:
                    best = (trial, trial_energy, trial_gradient, trial_later)
                    for grow in EXPAND:
                        if grow * float(np.abs(step).max()) > self._max_step_mm:
                            break
                        far = U.copy()
                        far[self._free_index] += grow * step
                        far_energy, far_gradient, far_later = self._terms(far, rest, False)
                        if not (math.isfinite(far_energy) and far_energy < best[1]):
                            break
                        best = (far, far_energy, far_gradient, far_later)
                    return best
                return trial, trial_energy, trial_gradient, trial_later
            t *= 0.5
        return None

    def pitch_response(self, shape: NetShape, pitch_mm: np.ndarray, pitch_changes_mm: np.ndarray) -> np.ndarray:
        """How the equilibrium ``shape`` (solved for ``pitch_mm``) moves with the pitch, to first order.

        ``pitch_changes_mm``: (k, rows, cols) pitch changes; returns (k, rows, cols, 3), the cell
        centres' change for each.  By the implicit function theorem the free coordinates move by
        ``-H^-1 (dg/dpitch) dpitch``, with the Hessian ``H`` at the shape factored once for all k
        and the gradient's change along each pitch change by a forward difference (no extra solve).
        Raises ``NetSolverError`` if the Hessian there is not positive definite (not a minimum).
        """
        changes = np.asarray(pitch_changes_mm, dtype=float)
        if changes.ndim != 3 or changes.shape[1:] != (self.rows, self.cols) or not np.isfinite(changes).all():
            raise ValueError(f"pitch_changes_mm must be a finite (k, {self.rows}, {self.cols}) array")
        rest = self._rest(pitch_mm)
        n = self.rows * self.cols
        U = self._state(shape.positions_mm, shape.joint_offsets_mm)
        U[3 * self._held + 2] = shape.positions_mm.reshape(n, 3)[self._held, 2]
        _energy, gradient, (exact_part, _convex_part) = self._terms(U, rest, True)
        solve = self._cholesky.factor(exact_part())
        if solve is None:
            raise NetSolverError("the Hessian at this shape is not positive definite: it is no minimum")
        free = self._free_index
        pitch = np.asarray(pitch_mm, dtype=float)
        rhs = np.zeros((len(free), len(changes)))
        here = gradient[free]
        for i, change in enumerate(changes):
            h = PITCH_DIFFERENCE_MM / max(float(np.abs(change).max()), 1e-300)
            rhs[:, i] = (here - self._terms(U, self._rest(pitch + h * change), False)[1][free]) / h
        moved = np.zeros((len(changes), self.size_all))
        moved[:, free] = solve(rhs).T
        return moved[:, : 3 * n].reshape(len(changes), self.rows, self.cols, 3)

    def joints_mm(self, U: np.ndarray, rest: _Rest) -> np.ndarray:
        """(joints, 3) joint positions: the first cell's arm from its centre, in the bar's vertical plane."""
        J = self._joint_count
        X = U[: self._joint_base].reshape(-1, 3)
        slope, _g, _plane, _beta, _trig, gamma_u, _du, _ddu = self._angles(U, rest)
        phi = (slope + gamma_u)[:J]
        u, v = self._bars[:J].T
        axis = self._bar_axis[:J]
        arm = rest.arm_u[:J]
        joints = X[u] + (arm / (rest.arm_u + rest.arm_v)[:J])[:, None] * (X[v] - X[u])  # the lateral coordinate
        rows_ = np.arange(J)
        joints[rows_, axis] = X[u, axis] + arm * np.cos(phi)
        joints[:, 2] = X[u, 2] + arm * np.sin(phi)
        return joints

    def _shape(self, U, rest, energy, iterations, max_force, energies, factorizations) -> NetShape:
        n = self.rows * self.cols
        positions = U[: 3 * n].reshape(self.rows, self.cols, 3).copy()
        offsets = U[self._joint_base: self._joint_base + self._joint_count].copy()
        joints = self.joints_mm(U, rest)
        nr = len(self._row_bars)
        return NetShape(positions, float(energy), iterations, max_force, tuple(energies), offsets,
                        joints[:nr].reshape(self.rows, self.cols - 1, 3),
                        joints[nr:].reshape(self.rows - 1, self.cols, 3), factorizations)

