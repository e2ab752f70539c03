"""Quasi-static shape of one lattice row (or a strand) in its vertical plane (ROS-free).

The row is a chain of segments between the lattice ends and the cell centres
(lengths from the cells' pitch).  Its shape minimizes

    E = sum_j f(beta_j)^2 + g * sum_i y_i * l_i

over the segment angles psi, where beta_j are the bends between consecutive
segments (including the clamp angles at both ends), f is the paper's
dead-zone coupling (bends within the backlash band cost nothing), y_i the
node heights and g the weight-to-bending-stiffness ratio (1/mm).  Subject to
the ends being held (x_end = E, y_end = ``end_height_mm``) and the table
(y_i >= the lower end's node).  The nodes are the cells' centres on their neutral
plane; a capture's markers sit ``marker_offset_mm`` above it, along each cell's
normal (the bisector of its two segments; at a clamped end the clamp's, at a pinned
end its segment's), so the held ends and the predicted heights are the markers'.
Solved with SLSQP (scipy); a run that does not converge to ``tolerance`` raises
``SolverError``.  ``previous`` warm-starts a stream of solves by following the previous
equilibrium; a cold solve returns the lowest-energy equilibrium found from several starts.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np
from scipy.optimize import minimize


#: Iterations a warm start gets before the solve falls back to the cold starts.
WARM_ITERATIONS = 40
#: Two equilibria whose node heights differ by less than this are the same state, mm.
DISTINCT_MM = 2.0


class SolverError(RuntimeError):
    """The equilibrium solve failed to converge; the message says why."""


@dataclass(frozen=True)
class ChainShape:
    x_mm: np.ndarray  # node positions along the chord, lattice end first (the first marker at 0)
    y_mm: np.ndarray  # node heights (the first marker at 0)
    angles_rad: np.ndarray  # segment angles
    energy: float
    iterations: int
    marker_x_mm: np.ndarray  # the markers above the nodes (the nodes themselves without an offset)
    marker_y_mm: np.ndarray

    def heights_at(self, along_mm: np.ndarray) -> np.ndarray:
        """The markers' heights at positions along the chord."""
        return np.interp(along_mm, self.marker_x_mm, self.marker_y_mm)

    def shifted(self, dx_mm: float, dy_mm: float) -> "ChainShape":
        return dataclasses.replace(self, x_mm=self.x_mm + dx_mm, y_mm=self.y_mm + dy_mm,
                                   marker_x_mm=self.marker_x_mm + dx_mm, marker_y_mm=self.marker_y_mm + dy_mm)


def _dead_zone(bend: np.ndarray, band: float) -> np.ndarray:
    return np.maximum(0.0, bend - band) + np.minimum(0.0, bend + band)


def solve_chain(lengths_mm: Sequence[float], end_to_end_mm: float, clamp_start_rad: Optional[float],
                clamp_end_rad: Optional[float] = 0.0, dead_band_rad: float = 0.0, gravity_per_mm: float = 1e-3,
                end_height_mm: float = 0.0,
                previous: Optional[ChainShape] = None, tolerance: float = 1e-10,
                max_iterations: int = 500, starts: Optional[Sequence[np.ndarray]] = None,
                all_states: bool = False, marker_offset_mm: float = 0.0):
    """Equilibrium of the held chain; see the module docstring for the energy.

    A clamp angle of None leaves that end free to rotate (pinned).  ``end_to_end_mm`` and
    ``end_height_mm`` place the last marker relative to the first.  ``starts``: segment
    angles to start the cold solves from (default: three generic shapes).  With
    ``all_states`` the result is every distinct equilibrium found, lowest energy first.
    """
    lengths = np.asarray(lengths_mm, dtype=float)
    values = [end_to_end_mm, dead_band_rad, gravity_per_mm, end_height_mm, marker_offset_mm]
    values += [v for v in (clamp_start_rad, clamp_end_rad) if v is not None]
    if lengths.ndim != 1 or len(lengths) < 2 or not np.isfinite(lengths).all() or (lengths <= 0).any():
        raise ValueError(f"lengths_mm must be >= 2 positive finite lengths, got {lengths_mm!r}")
    if not all(np.isfinite(v) for v in values):
        raise ValueError(f"chain parameters must be finite, got {values}")
    if end_to_end_mm <= 0 or math.hypot(end_to_end_mm, end_height_mm) > lengths.sum() + 2 * marker_offset_mm:
        raise ValueError(f"end_to_end_mm {end_to_end_mm:.2f} must lie in (0, {lengths.sum():.2f}] "
                         "(the chain cannot stretch)")
    if dead_band_rad < 0 or gravity_per_mm < 0 or marker_offset_mm < 0:
        raise ValueError("dead_band_rad, gravity_per_mm and marker_offset_mm must be >= 0")
    h = marker_offset_mm

    def nodes(psi):
        x = np.concatenate([[0.0], np.cumsum(lengths * np.cos(psi))])
        y = np.concatenate([[0.0], np.cumsum(lengths * np.sin(psi))])
        return x, y

    def normals(psi):
        """Each cell's orientation: the bisector of its segments, the clamp at a clamped end."""
        first = psi[0] if clamp_start_rad is None else clamp_start_rad
        last = psi[-1] if clamp_end_rad is None else clamp_end_rad
        return np.concatenate([[first], (psi[:-1] + psi[1:]) / 2, [last]])

    def end_to_end(psi):
        """The last marker relative to the first."""
        x, y = nodes(psi)
        phi = normals(psi)[[0, -1]]
        return np.array([x[-1] - h * (math.sin(phi[1]) - math.sin(phi[0])),
                         y[-1] + h * (math.cos(phi[1]) - math.cos(phi[0]))])

    def end_to_end_jacobian(psi):
        jacobian = np.vstack([-lengths * np.sin(psi), lengths * np.cos(psi)])
        if clamp_start_rad is None:  # the first marker turns with the first segment
            jacobian[:, 0] += h * np.array([math.cos(psi[0]), math.sin(psi[0])])
        if clamp_end_rad is None:
            jacobian[:, -1] -= h * np.array([math.cos(psi[-1]), math.sin(psi[-1])])
        return jacobian

    head = [] if clamp_start_rad is None else [clamp_start_rad]
    tail = [] if clamp_end_rad is None else [clamp_end_rad]

    n = len(lengths)
    offset = len(head)
    weight = gravity_per_mm * lengths.mean()
    scale = 1.0 / (1.0 + weight * lengths.sum())
    below = n - 1 - np.arange(n)  # interior nodes after each segment (a segment lifts those)
    lower = np.tril(np.ones((n - 1, n)))  # node k (1..n-1) is lifted by segments j < k
    node_rise = end_height_mm  # the last node above the first (exact with both ends clamped)
    if clamp_start_rad is not None and clamp_end_rad is not None:
        node_rise -= h * (math.cos(clamp_end_rad) - math.cos(clamp_start_rad))
    start_is_lower = node_rise >= 0  # the table: no cell centre below the lower end's

    def energy(psi):
        bends = np.diff(np.concatenate([head, psi, tail]))
        return float(np.sum(_dead_zone(bends, dead_band_rad) ** 2) + weight * np.sum(nodes(psi)[1][1:-1]))

    def energy_gradient(psi):
        bends = np.diff(np.concatenate([head, psi, tail]))
        # d f(beta)^2 / d beta (f' = 1 outside the band), padded: psi_i ends bend offset + i - 1
        # and starts bend offset + i
        torque = np.concatenate([[0.0], 2 * _dead_zone(bends, dead_band_rad), [0.0]])
        index = offset + np.arange(n)
        return weight * lengths * np.cos(psi) * below + torque[index] - torque[index + 1]

    constraints = [
        {"type": "eq", "fun": lambda psi: end_to_end(psi) - [end_to_end_mm, end_height_mm],
         "jac": end_to_end_jacobian},
        {"type": "ineq", "fun": lambda psi: nodes(psi)[1][1:-1] - (0.0 if start_is_lower else nodes(psi)[1][-1]),
         "jac": lambda psi: (lower - (0.0 if start_is_lower else 1.0)) * (lengths * np.cos(psi))},
    ]
    ramp = np.linspace(1.0, -1.0, len(lengths))
    cold_starts = list(starts) if starts is not None else [
        ramp * abs(clamp_start_rad or 0.5) * 0.8, ramp * 0.2, np.sin(np.linspace(0, np.pi, len(lengths))) * 0.3]
    warm = previous is not None and len(previous.angles_rad) == len(lengths)
    # warm: follow the previous equilibrium (streaming); cold: the lowest-energy equilibrium of several starts
    candidates = []
    messages = []
    for index, start in enumerate(([previous.angles_rad] if warm else []) + cold_starts):
        # a warm start far from the new equilibrium is given up early: the cold starts are cheaper
        budget = min(max_iterations, WARM_ITERATIONS) if warm and index == 0 else max_iterations
        # SLSQP's tolerance is absolute: the energy is scaled to order one, whatever the weight
        result = minimize(lambda psi: scale * energy(psi), start, jac=lambda psi: scale * energy_gradient(psi),
                          method="SLSQP", constraints=constraints, options={"maxiter": budget, "ftol": tolerance})
        result.fun = energy(result.x)
        closure = float(np.abs(end_to_end(result.x) - [end_to_end_mm, end_height_mm]).max())
        if result.success and closure <= 1e-3:
            candidates.append((result.fun, result))
            if warm:
                break
        else:
            messages.append(f"{result.message} after {result.nit} iterations (closure {closure:.1e} mm)")
    if not candidates:
        raise SolverError("chain equilibrium did not converge from any start: " + "; ".join(messages))
    candidates.sort(key=lambda c: c[0])

    def shape(result) -> ChainShape:
        x, y = nodes(result.x)
        phi = normals(result.x)
        marker_x, marker_y = x - h * np.sin(phi), y + h * np.cos(phi)
        return ChainShape(x - marker_x[0], y - marker_y[0], result.x, float(result.fun), int(result.nit),
                          marker_x - marker_x[0], marker_y - marker_y[0])

    shapes = [shape(result) for _e, result in candidates]
    if not all_states:
        return shapes[0]
    distinct: list[ChainShape] = []
    for shape in shapes:  # the same state reached from two starts counts once
        if all(np.abs(shape.y_mm - kept.y_mm).max() > DISTINCT_MM for kept in distinct):
            distinct.append(shape)
    return distinct


def row_lengths_mm(pitches_mm: Sequence[float]) -> np.ndarray:
    """Centre-to-centre segments of a row of cells with the given pitches."""
    pitch = np.asarray(pitches_mm, dtype=float)
    return (pitch[:-1] + pitch[1:]) / 2
