"""The 12-cell strand with lock crowns: its stable states, fitted parameters and baselines (ROS-free).

Cell angles come from the backlash play operator along the strand (the locks pinned at
their crown angle, every other cell starting at 0 deg), so a lock also opens its
neighbours within the die-off distance.  Pitch per cell: ``flat_pitch_mm +
pitch_gain_mm_per_deg * angle``.  The shape is a chain through the cell-centre markers,
its end cells held where the bench holds them (the measured end markers: a boundary
condition, not a fitted value) and free to rotate there, under its weight, on the table
(never below the lower end).  Several starts (a bump at five positions, two widths) give
the distinct equilibria, lowest energy first: the predicted stable states.  A measured
state is scored against the nearest predicted state.

Known hardware facts (data/lock_strand provenance): the middle crown of three consecutive
locks falls out, and in 10_11_12 only 12 holds.
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence

import numpy as np
from scipy.optimize import minimize

from .captures import Profile
from .kinematics import BacklashLattice, LatticeGraph, PlayOperator
from .profile_solver import ChainShape, SolverError, row_lengths_mm, solve_chain
from .relations import neighbour_tolerance_rad
from .row_model import Score, Validation, circular_arc, mean_baseline, paper_pitch_mm, score
from .schema import load_yaml, save_yaml

#: ``AOM_L0_k`` (no locks) and ``AOM_L3_a_b_c_303030_k`` (crown angles, 2 digits each; k: state).
STRAND_NAME = re.compile(r"^AOM_L(?P<count>\d+)(?:_(?P<cells>(?:\d+_)*\d+)_(?P<angles>\d+))?_(?P<state>\d+)$")
#: Lock patterns whose held crowns the data README documents as an exception to the rule.
DOCUMENTED_FALL_OUTS = {(10, 11, 12): (12,)}


@dataclass(frozen=True)
class StrandParameters:
    flat_pitch_mm: float
    pitch_gain_mm_per_deg: float
    gravity_per_mm: float
    dead_band_deg: float = 0.0
    cells: int = 12
    tolerance_deg: float = math.degrees(neighbour_tolerance_rad(3.5, 35.0))  # b/L = 0.1
    version: int = 1
    fitted_on: tuple[str, ...] = ()
    note: str = "-"


def load_strand_parameters(path: str | Path) -> StrandParameters:
    return load_yaml(StrandParameters, path)


def save_strand_parameters(parameters: StrandParameters, path: str | Path, header: str) -> None:
    save_yaml(parameters, path, header)


def locks_from_strand_name(name: str) -> Optional[dict[int, float]]:
    """Held lock angle (deg) per cell (1-based) from a strand state name; None if not one."""
    match = STRAND_NAME.match(name.removesuffix(".csv"))
    if not match:
        return None
    count = int(match["count"])
    if count == 0:
        return {} if match["cells"] is None else None
    cells = tuple(int(c) for c in (match["cells"] or "").split("_") if c)
    digits = match["angles"] or ""
    if len(cells) != count or len(digits) != 2 * count:
        return None
    angles = [float(digits[2 * i:2 * i + 2]) for i in range(count)]
    held = DOCUMENTED_FALL_OUTS.get(cells)
    if held is None:  # the middle crown of three consecutive locks falls out
        held = tuple(c for i, c in enumerate(cells)
                     if not (0 < i < count - 1 and cells[i - 1] == c - 1 and cells[i + 1] == c + 1))
    return {c: a for c, a in zip(cells, angles) if c in held}


def cell_angles_deg(locks: dict[int, float], parameters: StrandParameters) -> np.ndarray:
    """Cell angles (deg) from the play operator, locks pinned, the rest starting at 0."""
    if not locks:
        return np.zeros(parameters.cells)
    operator = PlayOperator(LatticeGraph(1, parameters.cells), [(0, c - 1) for c in locks],
                            math.radians(parameters.tolerance_deg), 0.0, math.radians(90.0))
    lattice = BacklashLattice(operator, 0.0)
    return np.degrees(lattice.step(np.radians(list(locks.values())))[0])


def _bump_starts(segments: int) -> list[np.ndarray]:
    """Segment angles of a bump at five positions and two widths along the strand."""
    edges = np.linspace(0, 1, segments + 1)
    middle = (edges[:-1] + edges[1:]) / 2
    starts = []
    for centre in (0.25, 0.35, 0.5, 0.65, 0.75):
        for width in (0.2, 0.35):
            slope = -2 * (middle - centre) / width ** 2 * np.exp(-((middle - centre) / width) ** 2) * 0.4
            starts.append(np.arctan(slope))
    return starts


def stable_states(parameters: StrandParameters, locks: dict[int, float], markers_yz_mm: np.ndarray) -> list[ChainShape]:
    """Distinct equilibria, lowest energy first, in the markers' frame (y along, z up, mm)."""
    pitch = parameters.flat_pitch_mm + parameters.pitch_gain_mm_per_deg * cell_angles_deg(locks, parameters)
    lengths = row_lengths_mm(pitch)
    start, end = markers_yz_mm[0], markers_yz_mm[-1]
    span, rise = float(end[0] - start[0]), float(end[1] - start[1])
    if math.hypot(span, rise) >= lengths.sum():
        raise SolverError(f"the strand ({lengths.sum():.1f} mm of chain) cannot reach its held ends "
                          f"({math.hypot(span, rise):.1f} mm apart)")
    states = solve_chain(lengths, span, None, None, math.radians(parameters.dead_band_deg),
                         parameters.gravity_per_mm, rise, starts=_bump_starts(len(lengths)), all_states=True,
                         tolerance=1e-8)
    return [dataclasses.replace(s, x_mm=s.x_mm + start[0], y_mm=s.y_mm + start[1]) for s in states]


def strand_profile(name: str, markers_mm: np.ndarray) -> Profile:
    """A strand state as a profile: along = y (along the strand), height = z (mm)."""
    if markers_mm.ndim != 2 or markers_mm.shape[1] != 3 or len(markers_mm) < 3:
        raise ValueError(f"{name}: need (markers >= 3, 3) positions, got shape {markers_mm.shape}")
    return Profile(name, markers_mm[:, 1].copy(), markers_mm[:, 2].copy(), 0,
                   float(markers_mm[-1, 1] - markers_mm[0, 1]))


def nearest_state(parameters: StrandParameters, name: str, profile: Profile,
                  locks: Optional[dict[int, float]] = None) -> tuple[Score, int, int]:
    """Score against the nearest predicted stable state: (score, its energy rank, states found).

    ``locks``: held lock angle per cell (1-based); by default read from the state name.
    """
    locks = locks_from_strand_name(name) if locks is None else locks
    if locks is None:
        raise ValueError(f"{name}: not a strand state name (AOM_L0_k or AOM_L3_a_b_c_303030_k)")
    states = stable_states(parameters, locks, np.column_stack([profile.along_mm, profile.height_mm]))
    scores = [score(name, profile, s.heights_at(profile.along_mm)) for s in states]
    rank = int(np.argmin([s.rms_mm for s in scores]))
    return scores[rank], rank, len(states)


def fit_strand(profiles: dict[str, Profile], fit_names: Sequence[str],
               locks_by_name: Optional[dict[str, dict[int, float]]] = None) -> StrandParameters:
    """Pitch law from the measured arc lengths (least squares), then the joints' dead band and the
    weight to bending ratio that bring the fitting states nearest to predicted ones (Nelder-Mead)."""
    base = StrandParameters(flat_pitch_mm=37.0, pitch_gain_mm_per_deg=0.2, gravity_per_mm=1e-5)
    rows, arcs = [], []
    known = locks_by_name or {}
    for name in fit_names:
        locks = known[name] if name in known else locks_from_strand_name(name)
        if locks is None:
            raise ValueError(f"{name}: not a strand state name")
        angles = cell_angles_deg(locks, base)
        weights = np.ones(base.cells)
        weights[[0, -1]] = 0.5  # the chain runs from the first marker to the last (cell centres)
        rows.append([base.cells - 1, float(weights @ angles)])
        arcs.append(profiles[name].arc_mm)
    (flat, gain), *_ = np.linalg.lstsq(np.array(rows), np.array(arcs), rcond=None)
    base = dataclasses.replace(base, flat_pitch_mm=float(flat), pitch_gain_mm_per_deg=float(gain))

    def cost(v) -> float:
        dead_band_deg, log_gravity = float(v[0]), float(v[1])
        if not (0.0 <= dead_band_deg <= 20.0 and -6.0 <= log_gravity <= -3.0):
            return 1e6
        trial = dataclasses.replace(base, dead_band_deg=dead_band_deg, gravity_per_mm=10.0 ** log_gravity)
        try:
            return float(np.mean([nearest_state(trial, n, profiles[n], known.get(n))[0].rms_mm for n in fit_names]))
        except SolverError:
            return 1e6
    best = minimize(cost, [6.0, -4.8], method="Nelder-Mead",
                    options={"xatol": 0.05, "fatol": 0.02, "initial_simplex": [[6.0, -4.8], [9.0, -4.8], [6.0, -4.5]]})
    return dataclasses.replace(base, dead_band_deg=float(best.x[0]), gravity_per_mm=float(10.0 ** best.x[1]),
                               fitted_on=tuple(fit_names))


def validate_strand(profiles: dict[str, Profile], parameters: StrandParameters,
                    locks_by_name: Optional[dict[str, dict[int, float]]] = None) -> Validation:
    """Every state: the model's nearest state and both baselines (mean of the fitting states).

    ``locks_by_name``: held lock angle per cell (1-based) per state; by default read from the names.
    """
    fitting = [profiles[n] for n in parameters.fitted_on if n in profiles]
    known = locks_by_name or {}
    report = Validation()
    for name, profile in profiles.items():
        locks = known[name] if name in known else locks_from_strand_name(name)
        if locks is None:
            report.skipped.append(name)
            continue
        model, rank, count = nearest_state(parameters, name, profile, locks)
        # the paper's relations: its pitch law, a circular arc between the held end markers
        arc = float(row_lengths_mm(paper_pitch_mm(cell_angles_deg(locks, parameters))).sum())
        along, height = profile.along_mm, profile.height_mm
        paper = (circular_arc(along, along[0], along[-1], arc)
                 + np.interp(along, [along[0], along[-1]], [height[0], height[-1]]))
        report.rows.append({"name": name, "in_fit": name in parameters.fitted_on,
                            "model": dict(model.as_dict(), state_rank=rank, states=count),
                            "paper": score(name, profile, paper).as_dict(),
                            "mean": score(name, profile, mean_baseline(profile, fitting)).as_dict() if fitting else None})
    return report
