"""Quasi-static 3D shape of a lattice as a net of cell-centre nodes (ROS-free, numpy/scipy).

Nodes sit at the cell centres of a ``rows x cols`` lattice.  The energy (dimensionless,
lengths in mm) of node positions X is

    E = stretch * sum_bars ((|x_b - x_a| - l) / l)^2            bars along rows/columns
      + shear * stretch * sum_diagonals (same form)            keeps the plane from shearing
      + sum_bends max(0, |k| - c)^2 / l^2 + band_stiffness * |k|^2 / l^2   (cubic onset just past c)
      + gravity * sum_nodes z
      + floor_stiffness * sum_nodes min(0, z - floor)^2        only with a floor

with ``k = x_a - 2 x_m + x_b`` the discrete curvature of three consecutive nodes along a
row or column and ``c = 2 l sin(dead_band / 2)``: a joint bends freely up to the dead band
(the paper's phi = arctan(b/t)) and stiffly beyond; ``|k| / l`` is the bend angle for small
bends, so the bend term is the chain model's f(beta)^2.  ``band_stiffness`` is a small stiffness
(the skin's) inside the dead band that makes the equilibrium unique.

Boundary conditions per side (x_min: column 0, x_max: last column, y_min: row 0, y_max:
last row): ``free``; ``pinned`` and ``suspended`` hold the side's nodes at the frame, free to
rotate; ``clamped`` also holds the tangent across the side at a clamp angle, through fixed
ghost nodes one bar beyond the side.  The frame is the layout at the reference pitch, with
the x span set to ``end_to_end_mm`` when the scene gives one.

The equilibrium is found by Newton's method.  The sparse Hessian fills a pattern built
once; ``banded.BandedCholesky`` (reverse Cuthill-McKee ordering, LAPACK banded Cholesky)
factors it and tells whether it is positive definite.  Where it is not (a compressed net
before it buckles), the step uses its convex part (compressed bars' negative geometric
stiffness left out) with an adaptive Levenberg shift.  A trust region caps each step, a
backtracking (Armijo) line search makes every accepted step lower the energy, and a
factorization is reused while it keeps cutting the force fast.  The solve has converged
when the largest force on a free coordinate is below ``tolerance``; otherwise
``NetSolverError`` is raised.  A solve starts from ``previous`` (warm, for streaming) or
from the flat frame layout lifted by ``start_heights_mm``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping, NamedTuple, Optional

import numpy as np

from .banded import BandedCholesky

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
HELD = ("pinned", "suspended", "clamped")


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

    def __post_init__(self):
        for name in ("dead_band_rad", "stretch", "shear", "band_stiffness", "gravity", "floor_stiffness"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"NetParameters.{name} must be a finite number >= 0, got {value!r}")
        if self.stretch <= 0 or self.band_stiffness <= 0:
            raise ValueError("NetParameters.stretch and .band_stiffness must be > 0")
        if self.floor_mm is not None and not math.isfinite(self.floor_mm):
            raise ValueError(f"NetParameters.floor_mm must be finite or None, got {self.floor_mm!r}")
        for side, angle in self.clamp_angles_rad.items():
            if side not in SIDES or not math.isfinite(angle):
                raise ValueError(f"NetParameters.clamp_angles_rad: bad entry {side!r}: {angle!r}")


@dataclass(frozen=True)
class NetShape:
    positions_mm: np.ndarray  # (rows, cols, 3): x along columns, y along rows, z up
    energy: float
    iterations: int
    max_force: float  # largest force left on a free coordinate
    energies: tuple[float, ...]  # energy after each accepted step (non-increasing)

    @property
    def heights_mm(self) -> np.ndarray:
        return self.positions_mm[..., 2]


class _Rest(NamedTuple):
    bar_rest: np.ndarray  # mm
    bar_weight: np.ndarray  # stiffness / rest^2 per bar
    bend_scale: np.ndarray  # 1 / rest^2 per bend
    band: np.ndarray  # |k| at the dead band's edge, mm
    width: np.ndarray  # the cubic onset's width, mm
    safe_width: np.ndarray  # width, never 0 (no division by zero without a band)


def _pairs(*groups: np.ndarray) -> np.ndarray:
    return np.stack(groups, axis=1)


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
        self.boundary = {side: boundary.get(side, "free") for side in SIDES}
        n = rows * cols
        index = np.arange(n).reshape(rows, cols)
        span_x = end_to_end_mm if end_to_end_mm is not None else frame_pitch_mm * (cols - 1)
        x = np.linspace(0.0, span_x, cols) if cols > 1 else np.zeros(1)
        y = np.arange(rows) * frame_pitch_mm
        frame = np.zeros((n, 3))
        frame[:, 0] = np.tile(x, rows)
        frame[:, 1] = np.repeat(y, cols)

        # bars: along rows (x), along columns (y); diagonals for shear
        self._row_bars = _pairs(index[:, :-1].ravel(), index[:, 1:].ravel())
        self._col_bars = _pairs(index[:-1, :].ravel(), index[1:, :].ravel())
        self._diagonals = np.concatenate([_pairs(index[:-1, :-1].ravel(), index[1:, 1:].ravel()),
                                          _pairs(index[:-1, 1:].ravel(), index[1:, :-1].ravel())])
        bends = [_pairs(index[:, :-2].ravel(), index[:, 1:-1].ravel(), index[:, 2:].ravel()),
                 _pairs(index[:-2, :].ravel(), index[1:-1, :].ravel(), index[2:, :].ravel())]

        # held sides, and for clamped sides fixed ghost nodes one bar beyond the side
        fixed = np.zeros((n, 3), dtype=bool)
        side_nodes = {"x_min": index[:, 0], "x_max": index[:, -1], "y_min": index[0, :], "y_max": index[-1, :]}
        inner = {"x_min": index[:, 1] if cols > 1 else None, "x_max": index[:, -2] if cols > 1 else None,
                 "y_min": index[1, :] if rows > 1 else None, "y_max": index[-2, :] if rows > 1 else None}
        ghost_positions, ghost_parents = [], []
        for side, kind in self.boundary.items():
            if kind == "free":
                continue
            fixed[side_nodes[side]] = True
            if kind == "clamped" and inner[side] is not None:
                angle = parameters.clamp_angles_rad.get(side, 0.0)
                outward = -1.0 if side.endswith("min") else 1.0
                offset = np.zeros(3)
                offset[0 if side.startswith("x") else 1] = outward * frame_pitch_mm * math.cos(angle)
                offset[2] = outward * frame_pitch_mm * math.sin(angle)  # tangent elevation along +x / +y
                ids = n + len(ghost_positions) + np.arange(len(side_nodes[side]))
                ghost_positions.extend(frame[side_nodes[side]] + offset)
                ghost_parents.extend(side_nodes[side])
                bends.append(_pairs(ids, side_nodes[side], inner[side]))
        self._held = np.array([index[tuple(cell)] for cell in held_cells], dtype=int)
        fixed[self._held, 2] = True
        self._ghost_parents = np.array(ghost_parents, dtype=int)
        self.node_count = n + len(ghost_parents)
        self.frame_mm = np.vstack([frame, np.reshape(ghost_positions, (-1, 3))])
        fixed = np.vstack([fixed, np.ones((len(ghost_parents), 3), dtype=bool)])
        self._bends = np.concatenate(bends)
        self._bars = np.concatenate([self._row_bars, self._col_bars, self._diagonals])
        self.free = ~fixed.ravel()
        if not self.free.any():
            raise ValueError("every node is held: nothing to solve")
        self._free_index = np.flatnonzero(self.free)
        self._build_pattern()

    # -- sparse pattern, built once ------------------------------------------------------
    def _build_pattern(self) -> None:
        """Map every 3x3 block entry of every element to its slot in the free-free CSC data."""
        rows_list, cols_list = [], []
        for elements in (self._bars, self._bends):
            k = elements.shape[1]
            a = np.repeat(elements, k, axis=1)  # (m, k*k) node of the block row
            b = np.tile(elements, (1, k))  # (m, k*k) node of the block column
            r = (3 * a[..., None, None] + np.arange(3)[:, None]).repeat(3, axis=-1)
            c = (3 * b[..., None, None] + np.arange(3)[None, :]).repeat(3, axis=-2)
            rows_list.append(r.ravel())
            cols_list.append(c.ravel())
        diag = np.arange(3 * self.node_count)
        rows_all = np.concatenate(rows_list + [diag])
        cols_all = np.concatenate(cols_list + [diag])
        reduced = np.full(3 * self.node_count, -1)
        reduced[self._free_index] = np.arange(len(self._free_index))
        keep = (reduced[rows_all] >= 0) & (reduced[cols_all] >= 0)
        self._keep = keep
        r, c = reduced[rows_all[keep]], reduced[cols_all[keep]]
        size = len(self._free_index)
        keys, self._slot = np.unique(c.astype(np.int64) * size + r, return_inverse=True)
        self._indices = (keys % size).astype(np.int32)
        self._indptr = np.searchsorted(keys // size, np.arange(size + 1)).astype(np.int32)
        self._size = size
        self._banded = BandedCholesky(self._indices, self._indptr, size)

        # gradient scatter: bar ends (a, b), then bend nodes (a, m, b), each with 3 coordinates
        self._gradient_ids = np.concatenate([(3 * self._bars.T[:, :, None] + np.arange(3)).ravel(),
                                             (3 * self._bends.T[:, :, None] + np.arange(3)).ravel()])
        p = self.parameters
        self._bar_weights = np.concatenate([np.full(len(self._row_bars) + len(self._col_bars), p.stretch),
                                            np.full(len(self._diagonals), p.stretch * p.shear)])

    # -- energy, gradient, Hessian -------------------------------------------------------
    def _rest(self, pitch_mm: np.ndarray) -> _Rest:
        """Per-solve constants from the pitch: rest lengths and the bend band."""
        bar_rest, bend_rest = self.rest_lengths(pitch_mm)
        band = 2 * bend_rest * math.sin(self.parameters.dead_band_rad / 2)
        return _Rest(bar_rest, self._bar_weights / bar_rest ** 2, 1.0 / bend_rest ** 2, band, SMOOTHING * band,
                     np.maximum(SMOOTHING * band, 1e-300))

    def energy(self, pitch_mm: np.ndarray, positions_mm: np.ndarray) -> float:
        """The net's energy for a pitch and (rows, cols, 3) node positions (held nodes at the frame)."""
        X = self.frame_mm.copy()
        X[: self.rows * self.cols] = np.where(self.free[: 3 * self.rows * self.cols].reshape(-1, 3),
                                              np.asarray(positions_mm, dtype=float).reshape(-1, 3),
                                              X[: self.rows * self.cols])
        return self._terms(X, self._rest(pitch_mm), False)[0]

    def _terms(self, X: np.ndarray, rest: _Rest, hessian: bool):
        """Energy, gradient and (if ``hessian``) the free-free Hessian's CSC values: the exact
        Hessian and a function giving its convex part, which leaves out the negative geometric
        stiffness of compressed bars.
        """
        p = self.parameters
        d = X[self._bars[:, 1]] - X[self._bars[:, 0]]
        length = np.sqrt(np.einsum("ij,ij->i", d, d))
        length_safe = np.maximum(length, 1e-12)
        u = d / length_safe[:, None]
        stretch = length - rest.bar_rest
        energy = float(rest.bar_weight @ stretch ** 2)
        force = (2 * rest.bar_weight * stretch)[:, None] * u  # dE/dx_b

        a, m, b = self._bends.T
        kappa = X[a] - 2 * X[m] + X[b]
        norm = np.sqrt(np.einsum("ij,ij->i", kappa, kappa))
        norm_safe = np.maximum(norm, 1e-12)
        # (|k| - c)_+^2 with a cubic onset over the first SMOOTHING * c beyond the band: C2, so
        # Newton converges fast where bends sit at the band edge; flat (no cone) at k = 0
        over = norm - rest.band
        width, safe_width = rest.width, rest.safe_width
        onset = (over > 0) & (over < width)
        beyond = over >= width
        bend_energy = np.where(beyond, over ** 2 - width * over + width ** 2 / 3,
                               np.where(onset, over ** 3 / (3 * safe_width), 0.0))
        d_energy = np.where(beyond, 2 * over - width, np.where(onset, over ** 2 / safe_width, 0.0))
        energy += float(rest.bend_scale @ (bend_energy + p.band_stiffness * norm ** 2))
        g_kappa = (rest.bend_scale * (d_energy / norm_safe + 2 * p.band_stiffness))[:, None] * kappa
        per_node = np.concatenate([-force, force, g_kappa, -2 * g_kappa, g_kappa]).ravel()
        gradient = np.bincount(self._gradient_ids, weights=per_node, minlength=3 * self.node_count).reshape(-1, 3)

        z = X[:, 2]
        energy += p.gravity * float(np.sum(z[: self.rows * self.cols]))
        gradient[: self.rows * self.cols, 2] += p.gravity
        below = np.zeros(len(z))
        if p.floor_mm is not None:
            below = np.minimum(0.0, z - p.floor_mm)
            below[self.rows * self.cols:] = 0.0
            energy += p.floor_stiffness * float(np.sum(below ** 2))
            gradient[:, 2] += 2 * p.floor_stiffness * below
        if not hessian:
            return energy, gradient, None

        eye = np.eye(3)
        uu = u[:, :, None] * u[:, None, :]
        tension = 1.0 - rest.bar_rest / length_safe  # < 0 in compression: may make the Hessian indefinite
        stiffness = 2 * rest.bar_weight[:, None, None]
        dd_energy = np.where(beyond, 2.0, np.where(onset, 2 * over / safe_width, 0.0))

        n_hat = kappa / norm_safe[:, None]
        nn = n_hat[:, :, None] * n_hat[:, None, :]
        # d_energy / |k| at a straight joint (k = 0) is its limit: 2 without a band (the bend is |k|^2), 0 in one
        ratio = np.where(norm > 1e-12, d_energy / norm_safe, np.where(rest.band > 0, 0.0, 2.0))
        h_kappa = rest.bend_scale[:, None, None] * (dd_energy[:, None, None] * nn + 2 * p.band_stiffness * eye
                                                    + ratio[:, None, None] * (eye - nn))
        w = np.array([1.0, -2.0, 1.0])
        bend_blocks = (np.outer(w, w).ravel()[None, :, None, None] * h_kappa[:, None]).ravel()
        diagonal = np.zeros((self.node_count, 3))
        diagonal[:, 2] = 2 * p.floor_stiffness * (below < 0)

        def values(t: np.ndarray) -> np.ndarray:
            k_bar = stiffness * (uu + t[:, None, None] * (eye - uu))
            bar_blocks = np.stack([k_bar, -k_bar, -k_bar, k_bar], axis=1)  # (aa, ab, ba, bb)
            entries = np.concatenate([bar_blocks.ravel(), bend_blocks, diagonal.ravel()])[self._keep]
            return np.bincount(self._slot, weights=entries, minlength=len(self._indices))
        return energy, gradient, (values(tension), lambda: values(np.maximum(0.0, tension)))

    # -- public --------------------------------------------------------------------------
    def rest_lengths(self, pitch_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Bar and bend rest lengths (mm) from a (rows, cols) per-cell pitch."""
        pitch = np.asarray(pitch_mm, dtype=float)
        if pitch.shape != (self.rows, self.cols) or not np.isfinite(pitch).all() or (pitch <= 0).any():
            raise ValueError(f"pitch_mm must be a finite positive ({self.rows}, {self.cols}) array")
        flat = np.concatenate([pitch.ravel(), pitch.ravel()[self._ghost_parents]])  # a ghost has its edge's pitch
        pairs = np.concatenate([self._row_bars, self._col_bars])
        along = (flat[pairs[:, 0]] + flat[pairs[:, 1]]) / 2
        nr = len(self._row_bars)
        row_rest = along[:nr].reshape(self.rows, self.cols - 1)
        col_rest = along[nr:].reshape(self.rows - 1, self.cols)
        # both diagonals of a quad: the hypotenuse of its mean side lengths (mirror-symmetric)
        quad = np.hypot((row_rest[:-1] + row_rest[1:]) / 2, (col_rest[:, :-1] + col_rest[:, 1:]) / 2).ravel()
        diagonal = np.concatenate([quad, quad])
        bar_rest = np.concatenate([along, diagonal])
        a, m, b = self._bends.T
        bend_rest = (flat[a] + 2 * flat[m] + flat[b]) / 4
        return bar_rest, bend_rest

    def solve(self, pitch_mm: np.ndarray, previous: Optional[NetShape] = None,
              start_heights_mm: Optional[np.ndarray] = None, held_heights_mm: Optional[np.ndarray] = None,
              tolerance: float = 1e-8, max_iterations: int = 200) -> NetShape:
        """Equilibrium for a per-cell pitch (rows, cols) in mm; see the module docstring.

        ``held_heights_mm``: one height per held cell (default 0).
        """
        if not (math.isfinite(tolerance) and tolerance > 0):
            raise ValueError(f"tolerance must be > 0, got {tolerance!r}")
        rest = self._rest(pitch_mm)
        X = self.frame_mm.copy()
        if previous is not None:
            if previous.positions_mm.shape != (self.rows, self.cols, 3):
                raise ValueError("previous shape belongs to another net")
            X[: self.rows * self.cols] = np.where(self.free[: 3 * self.rows * self.cols].reshape(-1, 3),
                                                  previous.positions_mm.reshape(-1, 3), X[: self.rows * self.cols])
        elif start_heights_mm is not None:
            lift = np.asarray(start_heights_mm, dtype=float).reshape(-1)
            if lift.shape != (self.rows * self.cols,) or not np.isfinite(lift).all():
                raise ValueError(f"start_heights_mm must be a finite ({self.rows}, {self.cols}) array")
            X[: self.rows * self.cols, 2] += np.where(self.free.reshape(-1, 3)[: self.rows * self.cols, 2], lift, 0.0)
        if held_heights_mm is not None:
            held = np.asarray(held_heights_mm, dtype=float).reshape(-1)
            if held.shape != self._held.shape or not np.isfinite(held).all():
                raise ValueError(f"held_heights_mm must be {len(self._held)} finite heights")
            X[self._held, 2] = held
        free = self._free_index
        energy, gradient, _ = self._terms(X, rest, False)
        energies = [energy]
        try_exact, previous_force = True, math.inf
        reuse = None  # the last positive definite factorization, kept while it keeps converging fast
        shift = 1e-9
        for iteration in range(max_iterations + 1):
            g = gradient.ravel()[free]
            max_force = float(np.abs(g).max())
            if not math.isfinite(max_force):
                raise NetSolverError(f"non-finite forces after {iteration} iterations")
            if max_force <= tolerance:
                return self._shape(X, energy, iteration, max_force, energies)
            if iteration == max_iterations:
                break
            if reuse is not None and max_force > REUSE_BELOW * previous_force:
                reuse = None  # the old factorization no longer converges fast enough
            accepted = self._line_search(X, reuse(-g), g, energy, rest, halvings=2) if reuse else None
            if accepted is None:
                reuse = None
                hessian, convex_part = self._terms(X, rest, True)[2]
                if try_exact:  # pure Newton towards a minimum where the Hessian is positive definite
                    solve = self._banded.factor(hessian)
                    if solve is not None:
                        accepted = self._line_search(X, solve(-g), g, energy, rest)
                        reuse = solve if accepted is not None else None
                if accepted is None:  # indefinite here: the convex part of the Hessian, shifted, descends
                    convex = convex_part()
                    scale = float(convex[self._banded.diagonal_slots].mean())
                    while accepted is None:
                        if shift > 1e6:
                            raise NetSolverError(f"no descent step found after {iteration} iterations "
                                                 f"(largest force {max_force:.3g})")
                        solve = self._banded.factor(convex, shift * scale)
                        if solve is not None:
                            accepted = self._line_search(X, solve(-g), g, energy, rest)
                        shift = shift * 100 if accepted is None else max(shift / 10, 1e-12)
                    try_exact = max_force < EXACT_BELOW * previous_force
                else:
                    try_exact = True
            previous_force = max_force
            X, energy, gradient = accepted
            energies.append(energy)
        raise NetSolverError(f"did not converge in {max_iterations} iterations: largest force {max_force:.3g} "
                             f"> tolerance {tolerance:.3g}")

    def _line_search(self, X, step, g, energy, rest: _Rest, halvings: int = 30):
        """(positions, energy, gradient) after a step along ``step`` that lowers the energy, or None."""
        longest = float(np.abs(step).max()) if np.isfinite(step).all() else math.inf
        if longest > self._max_step_mm:  # trust region: no node moves more than a fraction of a cell per step
            step = step * (self._max_step_mm / longest)
        slope = float(step @ g)
        if not (np.isfinite(step).all() and slope < 0):
            return None
        t = 1.0
        for _ in range(halvings + 1):
            trial = X.copy()
            trial.ravel()[self._free_index] += t * step
            trial_energy, trial_gradient, _ = self._terms(trial, rest, False)
            # Armijo sufficient decrease, with room for round-off once the forces are tiny
            if math.isfinite(trial_energy) and trial_energy <= energy + 1e-4 * t * slope + ROUNDOFF * abs(energy):
                return trial, trial_energy, trial_gradient
            t *= 0.5
        return None

    def _shape(self, X, energy, iterations, max_force, energies) -> NetShape:
        positions = X[: self.rows * self.cols].reshape(self.rows, self.cols, 3).copy()
        return NetShape(positions, float(energy), iterations, max_force, tuple(energies))

