"""Quasi-static shape of one lattice row (or a strand) in its vertical plane (ROS-free).

``solve_chain``: a chain of straight segments bending at its nodes.  Its shape minimizes

    E = sum_j f(beta_j; s_j b)^2 / s_j + g * sum_i w_i * y_i * l

over the segment angles psi, where beta_j are the bends between consecutive
segments (including the clamp angles at both ends), f is the paper's
dead-zone coupling (bends within the backlash band b cost nothing), s_j the share of
a cell's bend hinge j takes (1 where a cell bends at one hinge: its band and its
compliance beyond), y_i the
node heights, w_i the share of a cell's weight node i carries, l the mean segment
and g the weight-to-bending-stiffness ratio (1/mm).  Subject to
the ends being held (x_end = E, y_end = ``end_height_mm``) and the table
(y_i >= the lower end's node).  A capture's markers sit ``marker_offset_mm`` above
the nodes, along each node's normal (the bisector of its two segments; at a clamped
end the clamp's, at a pinned end its segment's), so the held ends are the markers'.
Solved with SLSQP (scipy); a run that does not converge to ``tolerance`` raises
``SolverError``.  ``previous`` warm-starts a stream of solves by following the previous
equilibrium; a cold solve returns the lowest-energy equilibrium found from several starts.

``solve_cells``: a row of cells as such a chain, the markers above the cells' centres,
bending at the cells' centres (segments from centre to centre), at the joints between
rigid cells (segments from joint to joint: the lattice net's discretization) or at both, each
cell's bend shared between its centre and its joint.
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
#: Where ``solve_cells`` bends a row of cells: at their centres, at the joints between them, at both.
HINGES = ("centres", "joints", "both")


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
                all_states: bool = False, marker_offset_mm: float = 0.0,
                node_weights: Optional[Sequence[float]] = None, bend_shares: Optional[Sequence[float]] = None):
    """Equilibrium of the held chain; see the module docstring for the energy.

    A clamp angle of None leaves that end free to rotate (pinned).  ``end_to_end_mm`` and
    ``end_height_mm`` place the last marker relative to the first.  ``starts``: segment
    angles to start the cold solves from (default: three generic shapes).  With
    ``all_states`` the result is every distinct equilibrium found, lowest energy first.
    ``node_weights``: the share of one cell's weight each node carries (default 1 at every
    interior node; the end nodes are held, their weight does not count).  ``bend_shares``: the
    share s_j of a cell's bend the hinge at each node takes, in (0, 1] (default 1 at every node;
    a pinned end node bends nothing, its share does not count): its dead band is s_j times
    ``dead_band_rad`` and its stiffness 1 / s_j, so hinges sharing a cell's bend in series bend as
    the cell would at one hinge.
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
    carried = np.ones(n - 1) if node_weights is None else np.asarray(node_weights, dtype=float)[1:-1]
    if len(carried) != n - 1 or not np.isfinite(carried).all() or (carried < 0).any():
        raise ValueError(f"node_weights must be {n + 1} finite weights >= 0, got {node_weights!r}")
    below = np.concatenate([np.cumsum(carried[::-1])[::-1], [0.0]])  # the interior weight a segment lifts
    lower = np.tril(np.ones((n - 1, n)))  # node k (1..n-1) is lifted by segments j < k
    node_rise = end_height_mm  # the last node above the first (exact with both ends clamped)
    if clamp_start_rad is not None and clamp_end_rad is not None:
        node_rise -= h * (math.cos(clamp_end_rad) - math.cos(clamp_start_rad))
    start_is_lower = node_rise >= 0  # the table: no cell centre below the lower end's
    shares = np.ones(n + 1) if bend_shares is None else np.asarray(bend_shares, dtype=float)
    if shares.shape != (n + 1,) or not np.isfinite(shares).all() or (shares <= 0).any() or (shares > 1).any():
        raise ValueError(f"bend_shares must be {n + 1} shares in (0, 1], got {bend_shares!r}")
    shares = shares[1 - len(head):n + len(tail)]  # the nodes that bend: a clamped end's, every interior one
    bands = shares * dead_band_rad

    def energy(psi):
        bends = np.diff(np.concatenate([head, psi, tail]))
        return float(np.sum(_dead_zone(bends, bands) ** 2 / shares) + weight * (carried @ nodes(psi)[1][1:-1]))

    def energy_gradient(psi):
        bends = np.diff(np.concatenate([head, psi, tail]))
        # d f(beta)^2 / d beta (f' = 1 outside the band), padded: psi_i ends bend offset + i - 1
        # and starts bend offset + i
        torque = np.concatenate([[0.0], 2 * _dead_zone(bends, bands) / shares, [0.0]])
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


def solve_cells(pitches_mm: Sequence[float], end_to_end_mm: float, end_height_mm: float,
                clamp_start_rad: Optional[float], clamp_end_rad: Optional[float], dead_band_rad: float,
                gravity_per_mm: float, marker_offset_mm: float = 0.0, hinges: str = "centres",
                centre_share: float = 0.5, **options):
    """Equilibrium of a row of cells, markers above the cells' centres: where the row bends is ``hinges``.

    ``pitches_mm``: each cell's length along the row.  The first marker sits at (0, 0), the last
    is held at (``end_to_end_mm``, ``end_height_mm``), each ``marker_offset_mm`` above its cell's
    centre along the cell's normal.  ``hinges`` (see ``HINGES``): "centres" bends the row at the
    cells' centres (straight from centre to centre), "joints" at the joints between rigid cells
    (the lattice net's discretization), "both" at both (a cell's inner and outer parts meet at
    its centre): ``centre_share`` of each cell's bend (its dead band, and its compliance beyond)
    at its centre, the rest at its joint.  A clamped end cell keeps its angle (clamp, rad); a
    pinned one (None) turns about its marker.  The table holds the chain's nodes; each cell's
    weight sits at its centre.  A row too short for its clamped ends is pulled taut.
    ``options``: those of ``solve_chain`` (``starts``: angles of the ``segment_count`` segments).
    """
    pitch = np.asarray(pitches_mm, dtype=float)
    if pitch.ndim != 1 or len(pitch) < 3 or not np.isfinite(pitch).all() or (pitch <= 0).any():
        raise ValueError(f"pitches_mm must be >= 3 positive finite pitches, got {pitches_mm!r}")
    if hinges not in HINGES:
        raise ValueError(f"hinges must be one of {', '.join(HINGES)}, got {hinges!r}")
    if not 0 < centre_share < 1:
        raise ValueError(f"centre_share must lie in (0, 1), got {centre_share!r}")
    h = marker_offset_mm
    lengths, centre_nodes, centre_segments = _cell_chain(pitch, hinges, clamp_start_rad is None,
                                                         clamp_end_rad is None)
    weights = np.zeros(len(lengths) + 1)  # each interior cell's weight at its centre
    weights[centre_nodes] = 1.0
    weights[centre_segments] += 0.5  # a straight cell's centre: half on each end of its segment
    weights[centre_segments + 1] += 0.5
    if hinges == "both":  # the cells' centres take centre_share of a cell's bend, the joints the rest
        options["bend_shares"] = np.where(np.isin(np.arange(len(lengths) + 1), centre_nodes), centre_share,
                                          1 - centre_share)
    if hinges != "centres":  # solve_chain weighs a node by its mean segment: here a cell's is its pitch
        weights *= pitch.mean() / lengths.mean()

    def arm(angle: Optional[float], half_pitch: float) -> np.ndarray:
        """A clamped end cell's centre-to-joint arm when the chain starts at its joint (else none)."""
        if angle is None or hinges == "centres":
            return np.zeros(2)
        return half_pitch * np.array([math.cos(angle), math.sin(angle)])

    head, tail = arm(clamp_start_rad, pitch[0] / 2), arm(clamp_end_rad, pitch[-1] / 2)
    # solve_chain holds its end nodes' markers: a clamped end's is the true marker moved along its cell
    target = np.array([end_to_end_mm, end_height_mm]) - head - tail
    if clamp_start_rad is not None and clamp_end_rad is not None:  # the clamps fix the ends' offsets
        shift = h * (math.sin(clamp_end_rad) - math.sin(clamp_start_rad))
        node_rise = target[1] - h * (math.cos(clamp_end_rad) - math.cos(clamp_start_rad))
        reach = math.sqrt(max(lengths.sum() ** 2 - node_rise ** 2, 0.0)) - 1e-9
        target[0] = min(target[0] + shift, reach) - shift
    result = solve_chain(lengths, float(target[0]), clamp_start_rad, clamp_end_rad, dead_band_rad, gravity_per_mm,
                         float(target[1]), marker_offset_mm=h, node_weights=weights, **options)

    def at_cells(shape: ChainShape) -> ChainShape:
        if hinges == "centres":  # the nodes are the cells' centres: solve_chain's markers are theirs
            return shape
        x, y, psi = shape.x_mm, shape.y_mm, shape.angles_rad
        if hinges == "both":
            i = centre_nodes
            centres, normal = np.column_stack([x[i], y[i]]), (psi[i - 1] + psi[i]) / 2
        else:
            i = centre_segments
            centres, normal = np.column_stack([(x[i] + x[i + 1]) / 2, (y[i] + y[i + 1]) / 2]), psi[i]
        centres = centres + h * np.column_stack([-np.sin(normal), np.cos(normal)])
        first = np.array([shape.marker_x_mm[0], shape.marker_y_mm[0]]) - head
        last = np.array([shape.marker_x_mm[-1], shape.marker_y_mm[-1]]) + tail
        markers = np.vstack([first, centres, last]) - first
        return dataclasses.replace(shape, x_mm=x - first[0], y_mm=y - first[1], marker_x_mm=markers[:, 0],
                                   marker_y_mm=markers[:, 1])

    return [at_cells(s) for s in result] if isinstance(result, list) else at_cells(result)


def _cell_chain(pitch: np.ndarray, hinges: str, arm_start: bool, arm_end: bool
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The chain's segment lengths, the nodes that are interior cells' centres and the segments that
    are whole interior cells.  A pinned end cell's inner half is a segment (the cell turns about its
    centre, the end node); a clamped one's lies outside the chain, which starts at its joint."""
    none = np.zeros(0, dtype=int)
    if hinges == "centres":
        return row_lengths_mm(pitch), np.arange(1, len(pitch) - 1), none
    interior = pitch[1:-1]
    first = 1 if arm_start else 0  # the first interior cell's first segment
    ends = (pitch[:1] / 2 if arm_start else [], pitch[-1:] / 2 if arm_end else [])
    if hinges == "both":
        lengths = np.concatenate([ends[0], np.repeat(interior / 2, 2), ends[1]])
        return lengths, first + 1 + 2 * np.arange(len(interior)), none
    return np.concatenate([ends[0], interior, ends[1]]), none, first + np.arange(len(interior))


def segment_count(cells: int, hinges: str, pinned_ends: int = 0) -> int:
    """Segments of ``solve_cells``'s chain for a row of ``cells`` with this many pinned ends."""
    return len(_cell_chain(np.ones(cells), hinges, pinned_ends > 0, pinned_ends > 1)[0])
