"""A finer model of the lattice for checks: every cell a rigid square, joined at its corners (ROS-free).

The lattice net (``net_solver``) puts one node at each cell centre and lets the net bend
at the nodes.  Here each cell is a rigid body (position and rotation vector: 6 DoF) laid
out as the rotating-squares pattern: cell (r, c) turned by +phi or -phi in a checkerboard,
with phi from its pitch (pitch = s (cos phi + sin phi), s the square's side), so that it
meets its row neighbours at one diagonal's corners and its column neighbours at the
other's.  With the net's constants, the energy (dimensionless, lengths in mm) is

    stretch * sum_joints |corner_a - corner_b|^2 / l^2       the corners of a joint stay together
    + sum_joints bend(|w|) + band_stiffness * |w|^2          w: the joint's out-of-plane relative rotation
    + yaw * sum_cells yaw^2                                  the cell angles are held (servos, play operator)
    + gravity * sum_cells z

with ``bend`` the net's dead-zone law: free up to the dead band, (|w| - band)^2 beyond it
(a cubic onset over 5 % of the band).  Cells on held sides keep their centre on the frame
and may turn.  Equilibria are found by Levenberg-Marquardt on the residuals, with a
finite-difference Jacobian over groups of unknowns that share no residual (one coordinate of
cells three apart).
A few hundred unknowns take seconds: a reference for small lattices, not a streaming level.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve

from .net_solver import NetParameters

#: Width of the smoothed band edge, as a fraction of the band (as in the net).
SMOOTHING = 0.05
#: The gravity term enters the least squares as sqrt(g) (LEVER + z / (2 LEVER)): linear in z up to
#: a stiffness of g / (4 LEVER^2), negligible.
LEVER = 10.0


class RigidCellsError(RuntimeError):
    """The rigid-cell equilibrium did not converge; the message says how far it got."""


def rotation_matrices(vectors: np.ndarray) -> np.ndarray:
    """Rodrigues: rotation matrices (..., 3, 3) of rotation vectors (..., 3)."""
    angle = np.linalg.norm(vectors, axis=-1)[..., None, None]
    cross = np.zeros(vectors.shape[:-1] + (3, 3))
    cross[..., 0, 1], cross[..., 0, 2], cross[..., 1, 2] = -vectors[..., 2], vectors[..., 1], -vectors[..., 0]
    cross[..., 1, 0], cross[..., 2, 0], cross[..., 2, 1] = vectors[..., 2], -vectors[..., 1], vectors[..., 0]
    small = angle < 1e-8
    safe = np.where(small, 1.0, angle)
    first = np.where(small, 1.0, np.sin(safe) / safe)
    second = np.where(small, 0.5, (1 - np.cos(safe)) / safe ** 2)
    return np.eye(3) + first * cross + second * cross @ cross


def rotation_vectors(matrices: np.ndarray) -> np.ndarray:
    """Inverse of ``rotation_matrices`` for angles below pi."""
    cosine = np.clip((np.trace(matrices, axis1=-2, axis2=-1) - 1) / 2, -1, 1)
    angle = np.arccos(cosine)
    small = angle < 1e-8
    factor = np.where(small, 0.5, angle / (2 * np.where(small, 1.0, np.sin(angle))))
    return factor[..., None] * np.stack([matrices[..., 2, 1] - matrices[..., 1, 2],
                                         matrices[..., 0, 2] - matrices[..., 2, 0],
                                         matrices[..., 1, 0] - matrices[..., 0, 1]], axis=-1)


@dataclass(frozen=True)
class RigidShape:
    centres_mm: np.ndarray  # (rows, cols, 3)
    rotations: np.ndarray  # (rows, cols, 3, 3), cell frame to lattice frame
    row_joints_mm: np.ndarray  # (rows, cols - 1, 3): the corner joining (r, c) and (r, c + 1)
    col_joints_mm: np.ndarray  # (rows - 1, cols, 3): the corner joining (r, c) and (r + 1, c)
    energy: float
    iterations: int
    max_force: float

    @property
    def heights_mm(self) -> np.ndarray:
        return self.centres_mm[..., 2]


class RigidCells:
    """Rigid square cells with corner joints on a ``rows x cols`` lattice, every side held (suspended)."""

    def __init__(self, rows: int, cols: int, pitch_mm: np.ndarray, frame_pitch_mm: float, side_mm: float = 35.0,
                 parameters: NetParameters = NetParameters(), yaw: float = 1e6):
        pitch = np.asarray(pitch_mm, dtype=float)
        if rows < 3 or cols < 3 or pitch.shape != (rows, cols):
            raise ValueError(f"need a lattice of at least 3x3 and a ({rows}, {cols}) pitch, got {pitch.shape}")
        half_diagonal = side_mm / math.sqrt(2)
        if not (np.isfinite(pitch).all() and (pitch > side_mm * 0.999).all() and (pitch < 2 * half_diagonal).all()):
            raise ValueError(f"pitch must lie between the side {side_mm} and the diagonal {2 * half_diagonal:.2f} mm")
        self.rows, self.cols, self.parameters = rows, cols, parameters
        n = rows * cols
        index = np.arange(n).reshape(rows, cols)
        self.frame_mm = np.zeros((n, 3))
        self.frame_mm[:, 0] = np.tile(np.arange(cols) * frame_pitch_mm, rows)
        self.frame_mm[:, 1] = np.repeat(np.arange(rows) * frame_pitch_mm, cols)
        flat = pitch.ravel()
        along = flat / 2  # the joint corner's offset along the joint's direction
        across = np.sqrt(half_diagonal ** 2 - along ** 2)  # and across it
        turned = (index // cols + index % cols).ravel() % 2 == 0  # +phi cells
        row_a, row_b = index[:, :-1].ravel(), index[:, 1:].ravel()
        col_a, col_b = index[:-1, :].ravel(), index[1:, :].ravel()
        # row joint: the +phi cell's lower-right corner meets the -phi cell's lower-left one (or the mirror)
        row_across = np.where(turned[row_a], -1.0, 1.0) * (across[row_a] + across[row_b]) / 2
        col_across = np.where(turned[col_a], 1.0, -1.0) * (across[col_a] + across[col_b]) / 2
        zeros_r, zeros_c = np.zeros(len(row_a)), np.zeros(len(col_a))
        self._a = np.concatenate([row_a, col_a])
        self._b = np.concatenate([row_b, col_b])
        self._offset_a = np.concatenate([np.stack([along[row_a], row_across, zeros_r], 1),
                                         np.stack([col_across, along[col_a], zeros_c], 1)])
        self._offset_b = np.concatenate([np.stack([-along[row_b], row_across, zeros_r], 1),
                                         np.stack([col_across, -along[col_b], zeros_c], 1)])
        self._row_joints = len(row_a)
        length = np.linalg.norm(self.frame_mm[self._b] - self.frame_mm[self._a], axis=1)
        self._joint_weight = math.sqrt(parameters.stretch) / length
        held = np.zeros(n, dtype=bool)
        held[index[0]] = held[index[-1]] = held[index[:, 0]] = held[index[:, -1]] = True
        self._free = np.flatnonzero(~held)
        self._yaw = math.sqrt(yaw)
        self.size = 3 * len(self._free) + 3 * n
        colour = ((index // cols) % 3 * 3 + (index % cols) % 3).ravel()
        # one finite difference per group: one coordinate of cells three apart (they share no residual)
        self._groups = [columns[d::3] for k in range(9)
                        for columns in (self._position_columns(colour == k), self._rotation_columns(colour == k))
                        for d in range(3) if len(columns[d::3])]
        self._sparsity = self._pattern()

    # -- unknowns: free cells' centre displacements, then every cell's rotation vector ------
    def _position_columns(self, cells: np.ndarray) -> np.ndarray:
        slot = np.full(self.rows * self.cols, -1)
        slot[self._free] = np.arange(len(self._free))
        chosen = slot[np.flatnonzero(cells)]
        chosen = chosen[chosen >= 0]
        return (3 * chosen[:, None] + np.arange(3)).ravel()

    def _rotation_columns(self, cells: np.ndarray) -> np.ndarray:
        return (3 * len(self._free) + 3 * np.flatnonzero(cells)[:, None] + np.arange(3)).ravel()

    def start_from_net(self, shape) -> np.ndarray:
        """The unknowns of a net shape (``net_solver.NetShape``): its centres, and each cell turned so
        that its axes follow its arms (centre to joints) along the row and the column."""
        centres, row_joints, col_joints = shape.positions_mm, shape.row_joints_mm, shape.col_joints_mm
        along_row, along_col = np.zeros_like(centres), np.zeros_like(centres)
        along_row[:, :-1] += row_joints - centres[:, :-1]
        along_row[:, 1:] += centres[:, 1:] - row_joints
        along_col[:-1] += col_joints - centres[:-1]
        along_col[1:] += centres[1:] - col_joints
        x = along_row / np.linalg.norm(along_row, axis=-1, keepdims=True)
        y = along_col - np.sum(along_col * x, axis=-1, keepdims=True) * x
        y /= np.linalg.norm(y, axis=-1, keepdims=True)
        turns = np.stack([x, y, np.cross(x, y)], axis=-1).reshape(-1, 3, 3)  # columns: the cell's axes
        moved = (centres.reshape(-1, 3) - self.frame_mm)[self._free]
        return np.concatenate([moved.ravel(), rotation_vectors(turns).ravel()])

    def _unpack(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        centres = self.frame_mm.copy()
        centres[self._free] += u[: 3 * len(self._free)].reshape(-1, 3)
        return centres, rotation_matrices(u[3 * len(self._free):].reshape(-1, 3))

    def _joints(self, centres, rotations):
        at_a = centres[self._a] + np.einsum("jik,jk->ji", rotations[self._a], self._offset_a)
        at_b = centres[self._b] + np.einsum("jik,jk->ji", rotations[self._b], self._offset_b)
        return at_a, at_b

    def residuals(self, u: np.ndarray) -> np.ndarray:
        """The residuals whose sum of squares is the energy (plus a constant from the gravity lever)."""
        p = self.parameters
        centres, rotations = self._unpack(u)
        at_a, at_b = self._joints(centres, rotations)
        gap = (at_a - at_b) * self._joint_weight[:, None]
        relative = rotation_vectors(np.einsum("jki,jkl->jil", rotations[self._a], rotations[self._b]))
        bend = np.hypot(relative[:, 0], relative[:, 1])  # out-of-plane part, in cell a's frame
        band = p.dead_band_rad
        width = max(SMOOTHING * band, 1e-12)
        over = np.maximum(0.0, bend - band)
        dead_zone = np.where(over < width, np.sqrt(over ** 3 / (3 * width)),
                             np.sqrt(np.maximum(over ** 2 - width * over + width ** 2 / 3, 0.0)))
        skin = math.sqrt(p.band_stiffness) * np.concatenate([relative[:, 0], relative[:, 1]])
        yaw = self._yaw * np.arctan2(rotations[:, 1, 0], rotations[:, 0, 0])
        weight = math.sqrt(p.gravity) * (LEVER + centres[self._free, 2] / (2 * LEVER))
        return np.concatenate([gap.ravel(), dead_zone, skin, yaw, weight])

    def energy(self, u: np.ndarray) -> float:
        r = self.residuals(u)
        return float(r @ r) - self.parameters.gravity * LEVER ** 2 * len(self._free)

    def _pattern(self) -> sp.csr_matrix:
        """Which unknowns each residual depends on (for the grouped finite differences)."""
        nf = len(self._free)
        slot = np.full(self.rows * self.cols, -1)
        slot[self._free] = np.arange(nf)
        rows_, cols_ = [], []

        def depend(residual: int, cells) -> None:
            for cell in cells:
                if slot[cell] >= 0:
                    rows_.extend([residual] * 3)
                    cols_.extend(3 * slot[cell] + np.arange(3))
                rows_.extend([residual] * 3)
                cols_.extend(3 * nf + 3 * cell + np.arange(3))
        r = 0
        pairs = list(zip(self._a, self._b))
        for a, b in pairs:  # joint gaps
            for _ in range(3):
                depend(r, (a, b))
                r += 1
        for _ in range(3):  # dead zone, then the skin's two components
            for a, b in pairs:
                depend(r, (a, b))
                r += 1
        for cell in range(self.rows * self.cols):
            depend(r, (cell,))
            r += 1
        for cell in self._free:
            rows_.append(r)
            cols_.append(3 * slot[cell] + 2)
            r += 1
        return sp.csr_matrix((np.ones(len(rows_)), (rows_, cols_)), shape=(r, self.size))

    def _jacobian(self, u: np.ndarray, r0: np.ndarray) -> sp.csc_matrix:
        step = 1e-7
        pattern = self._sparsity.tocsc()
        data = np.zeros(pattern.nnz)
        for group in self._groups:
            moved = u.copy()
            moved[group] += step
            change = (self.residuals(moved) - r0) / step
            for column in group:
                begin, end = pattern.indptr[column], pattern.indptr[column + 1]
                data[begin:end] = change[pattern.indices[begin:end]]
        return sp.csc_matrix((data, pattern.indices, pattern.indptr), shape=pattern.shape)

    def start(self, heights_mm: Optional[np.ndarray] = None, rocking_rad: float = 0.0) -> np.ndarray:
        """Unknowns for a start: centres lifted by ``heights_mm``; cells rocked about their column
        diagonals by +/- ``rocking_rad`` in alternation along the rows."""
        u = np.zeros(self.size)
        nf = len(self._free)
        if heights_mm is not None:
            u[2: 3 * nf: 3] = np.asarray(heights_mm, dtype=float).ravel()[self._free]
        if rocking_rad:
            index = np.arange(self.rows * self.cols)
            turned = (index // self.cols + index % self.cols) % 2 == 0
            diagonal = np.where(turned[:, None], [1.0, 1.0, 0.0], [-1.0, 1.0, 0.0]) / math.sqrt(2)
            sign = np.where(index % self.cols % 2 == 0, 1.0, -1.0)
            u[3 * nf:] = (rocking_rad * sign[:, None] * diagonal).ravel()
        return u

    def solve(self, start: np.ndarray, tolerance: float = 1e-5, max_iterations: int = 2000) -> RigidShape:
        """Equilibrium from a start (``start()``); raises ``RigidCellsError`` if it does not converge."""
        u = np.array(start, dtype=float)
        r = self.residuals(u)
        cost = float(r @ r)
        damping = 1e-3
        for iteration in range(max_iterations + 1):
            jacobian = self._jacobian(u, r)
            gradient = jacobian.T @ r
            force = 2 * float(np.abs(gradient).max())  # the energy's gradient
            if force <= tolerance:
                return self._shape(u, iteration, force)
            if iteration == max_iterations:
                break
            normal = (jacobian.T @ jacobian).tocsc()
            diagonal = np.maximum(normal.diagonal(), 1e-9 * normal.diagonal().max())
            while True:
                step = spsolve((normal + sp.diags(damping * diagonal)).tocsc(), -gradient)
                trial = self.residuals(u + step)
                trial_cost = float(trial @ trial)
                if trial_cost < cost:
                    u, r, cost = u + step, trial, trial_cost
                    damping = max(damping / 3, 1e-12)
                    break
                damping *= 4
                if damping > 1e12:
                    raise RigidCellsError(f"no descent step after {iteration} iterations (largest force {force:.3g})")
        raise RigidCellsError(f"did not converge in {max_iterations} iterations: largest force {force:.3g} "
                              f"> tolerance {tolerance:.3g}")

    def _shape(self, u: np.ndarray, iterations: int, force: float) -> RigidShape:
        centres, rotations = self._unpack(u)
        at_a, _ = self._joints(centres, rotations)
        rows, cols, split = self.rows, self.cols, self._row_joints
        return RigidShape(centres.reshape(rows, cols, 3), rotations.reshape(rows, cols, 3, 3),
                          at_a[:split].reshape(rows, cols - 1, 3), at_a[split:].reshape(rows - 1, cols, 3),
                          self.energy(u), iterations, force)
