"""Quasi-static shape of one lattice row (or a strand) in its vertical plane (ROS-free).

The row is a chain of segments between the lattice ends and the cell centres
(lengths from the cells' pitch).  Its shape minimizes

    E = sum_j f(beta_j)^2 + g * sum_i y_i * l_i

over the segment angles psi, where beta_j are the bends between consecutive
segments (including the clamp angles at both ends), f is the paper's
dead-zone coupling (bends within the backlash band cost nothing), y_i the
node heights and g the weight-to-bending-stiffness ratio (1/mm).  Subject to
the ends being held (x_end = E, y_end = ``end_height_mm``) and the table
(y_i >= the lower end).  Solved with SLSQP (scipy); a run that does not converge to
``tolerance`` raises ``SolverError``.  ``previous`` warm-starts a stream of
solves by following the previous equilibrium; a cold solve returns the lowest-energy
equilibrium found from several starts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np
from scipy.optimize import minimize


class SolverError(RuntimeError):
    """The equilibrium solve failed to converge; the message says why."""


@dataclass(frozen=True)
class ChainShape:
    x_mm: np.ndarray  # node positions along the chord, lattice end first
    y_mm: np.ndarray  # node heights above the table
    angles_rad: np.ndarray  # segment angles
    energy: float
    iterations: int

    def heights_at(self, along_mm: np.ndarray) -> np.ndarray:
        return np.interp(along_mm, self.x_mm, self.y_mm)


def _dead_zone(bend: np.ndarray, band: float) -> np.ndarray:
    return np.maximum(0.0, bend - band) + np.minimum(0.0, bend + band)


def solve_chain(lengths_mm: Sequence[float], end_to_end_mm: float, clamp_start_rad: float,
                clamp_end_rad: float = 0.0, dead_band_rad: float = 0.0, gravity_per_mm: float = 1e-3,
                end_height_mm: float = 0.0,
                previous: Optional[ChainShape] = None, tolerance: float = 1e-10,
                max_iterations: int = 500) -> ChainShape:
    """Equilibrium of the held chain; see the module docstring for the energy."""
    lengths = np.asarray(lengths_mm, dtype=float)
    values = [end_to_end_mm, clamp_start_rad, clamp_end_rad, dead_band_rad, gravity_per_mm, end_height_mm]
    if lengths.ndim != 1 or len(lengths) < 2 or not np.isfinite(lengths).all() or (lengths <= 0).any():
        raise ValueError(f"lengths_mm must be >= 2 positive finite lengths, got {lengths_mm!r}")
    if not all(np.isfinite(v) for v in values):
        raise ValueError(f"chain parameters must be finite, got {values}")
    if end_to_end_mm <= 0 or math.hypot(end_to_end_mm, end_height_mm) > lengths.sum():
        raise ValueError(f"end_to_end_mm {end_to_end_mm:.2f} must lie in (0, {lengths.sum():.2f}] "
                         "(the chain cannot stretch)")
    if dead_band_rad < 0 or gravity_per_mm < 0:
        raise ValueError("dead_band_rad and gravity_per_mm must be >= 0")

    def nodes(psi):
        x = np.concatenate([[0.0], np.cumsum(lengths * np.cos(psi))])
        y = np.concatenate([[0.0], np.cumsum(lengths * np.sin(psi))])
        return x, y

    def energy(psi):
        bends = np.diff(np.concatenate([[clamp_start_rad], psi, [clamp_end_rad]]))
        return float(np.sum(_dead_zone(bends, dead_band_rad) ** 2) + gravity_per_mm * np.sum(nodes(psi)[1][1:-1])
                     * lengths.mean())

    constraints = [
        {"type": "eq", "fun": lambda psi: np.array([nodes(psi)[0][-1] - end_to_end_mm,
                                                    nodes(psi)[1][-1] - end_height_mm])},
        {"type": "ineq", "fun": lambda psi: nodes(psi)[1][1:-1] - min(0.0, end_height_mm)},
    ]
    ramp = np.linspace(1.0, -1.0, len(lengths))
    cold_starts = [ramp * abs(clamp_start_rad) * 0.8, ramp * 0.2, np.sin(np.linspace(0, np.pi, len(lengths))) * 0.3]
    warm = previous is not None and len(previous.angles_rad) == len(lengths)
    # warm: follow the previous equilibrium (streaming); cold: the lowest-energy equilibrium of several starts
    candidates = []
    messages = []
    for start in ([previous.angles_rad] if warm else []) + cold_starts:
        result = minimize(energy, start, method="SLSQP", constraints=constraints,
                          options={"maxiter": max_iterations, "ftol": tolerance})
        x, y = nodes(result.x)
        closure = max(abs(x[-1] - end_to_end_mm), abs(y[-1] - end_height_mm))
        if result.success and closure <= 1e-3:
            candidates.append((result.fun, result, x, y))
            if warm:
                break
        else:
            messages.append(f"{result.message} after {result.nit} iterations (closure {closure:.1e} mm)")
    if not candidates:
        raise SolverError("chain equilibrium did not converge from any start: " + "; ".join(messages))
    _energy, result, x, y = min(candidates, key=lambda c: c[0])
    return ChainShape(x, y, result.x, float(result.fun), int(result.nit))


def row_lengths_mm(pitches_mm: Sequence[float]) -> np.ndarray:
    """Centre-to-centre segments of a row of cells with the given pitches."""
    pitch = np.asarray(pitches_mm, dtype=float)
    return (pitch[:-1] + pitch[1:]) / 2
