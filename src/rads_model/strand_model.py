"""The 12-cell strand with lock crowns: the strand view of the one mechanics model (ROS-free).

Cell angles come from the backlash play operator along the strand (the crowns pinned at
their angle, every other cell starting at 0 deg), so a crown also opens its neighbours
within the die-off distance.  A crown that fell out after it was placed leaves its cell
where it put it (the play operator has nothing that pushes the cell back): the crowns
placed, held or not, set the angles.  Pitch per cell: the pitch law of
``params/mechanics_v1.yaml`` (``StrandParameters.from_mechanics``; the strand is one row
wide).  The shape is the chain of cells of ``profile_solver.solve_cells`` (bending where the
parameters' ``hinges`` say), its markers over the cells' centres, its end cells held where
the bench holds them (the measured end markers: a boundary condition, not a fitted
value) and free to rotate there, under its weight, on the table
(never below the lower end).  Several starts (a bump at five positions, two widths) give
the distinct equilibria, lowest energy first: the predicted stable states.  A measured
state is scored against the nearest predicted state.

Known hardware facts (data/lock_strand provenance): the middle crown of three consecutive
locks falls out, and in 10_11_12 only 12 holds.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from .captures import Profile
from .mechanics import PAPER_TOLERANCE_DEG, MechanicsParameters, column_angles_deg
from .profile_solver import ChainShape, SolverError, row_lengths_mm, segment_count, solve_cells
from .row_model import Score, Validation, circular_arc, mean_baseline, paper_pitch_mm, score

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
    tolerance_deg: float = PAPER_TOLERANCE_DEG  # b/L = 0.1
    fitted_on: tuple[str, ...] = ()
    marker_offset_mm: float = 0.0  # the bench's markers above the cells' neutral plane
    hinges: str = "centres"  # where the strand bends (profile_solver.HINGES)
    centre_share: float = 0.5  # hinges "both": a cell's share of its bend at its centre

    @classmethod
    def from_mechanics(cls, mechanics: MechanicsParameters, cells: int = 12,
                       flat_pitch_mm: Optional[float] = None, marker_offset_mm: float = 0.0) -> "StrandParameters":
        """The strand bench's view: the shared constants, the strand's cells, flat pitch and markers."""
        return cls(flat_pitch_mm=mechanics.flat_pitch_mm if flat_pitch_mm is None else flat_pitch_mm,
                   pitch_gain_mm_per_deg=mechanics.pitch_gain_mm_per_deg, gravity_per_mm=mechanics.gravity_per_mm,
                   dead_band_deg=mechanics.dead_band_deg, cells=cells, tolerance_deg=mechanics.tolerance_deg,
                   fitted_on=mechanics.fitted_on, marker_offset_mm=marker_offset_mm, hinges=mechanics.hinges,
                   centre_share=mechanics.centre_share)


def crowns_from_strand_name(name: str) -> Optional[tuple[dict[int, float], dict[int, float]]]:
    """The crowns a strand state name places, cell (1-based) -> deg: (held, fallen out); None if not one."""
    match = STRAND_NAME.match(name.removesuffix(".csv"))
    if not match:
        return None
    count = int(match["count"])
    if count == 0:
        return ({}, {}) if match["cells"] is None else None
    cells = tuple(int(c) for c in (match["cells"] or "").split("_") if c)
    digits = match["angles"] or ""
    if len(cells) != count or len(digits) != 2 * count:
        return None
    angles = [float(digits[2 * i:2 * i + 2]) for i in range(count)]
    held = DOCUMENTED_FALL_OUTS.get(cells)
    if held is None:  # the middle crown of three consecutive locks falls out
        held = tuple(c for i, c in enumerate(cells)
                     if not (0 < i < count - 1 and cells[i - 1] == c - 1 and cells[i + 1] == c + 1))
    return ({c: a for c, a in zip(cells, angles) if c in held},
            {c: a for c, a in zip(cells, angles) if c not in held})


def placed_from_strand_name(name: str) -> Optional[dict[int, float]]:
    """Every crown the name places, held or fallen out, cell (1-based) -> deg; None if not one."""
    crowns = crowns_from_strand_name(name)
    return None if crowns is None else dict(sorted({**crowns[0], **crowns[1]}.items()))


def cell_angles_deg(crowns: dict[int, float], parameters: StrandParameters) -> np.ndarray:
    """Cell angles (deg) from the play operator, crowns (cell, 1-based -> deg) pinned, the rest from 0."""
    return column_angles_deg({c - 1: a for c, a in crowns.items()}, parameters.cells, 1, parameters.tolerance_deg)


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


def stable_states(parameters: StrandParameters, crowns: dict[int, float], markers_yz_mm: np.ndarray,
                  starts: Optional[Sequence[np.ndarray]] = None) -> list[ChainShape]:
    """Distinct equilibria, lowest energy first, in the markers' frame (y along, z up, mm).

    ``crowns``: the crowns placed (held or fallen out), cell (1-based) -> deg; ``starts``: segment
    angles to start from (default: the bumps).
    """
    pitch = parameters.flat_pitch_mm + parameters.pitch_gain_mm_per_deg * cell_angles_deg(crowns, parameters)
    reach = float(row_lengths_mm(pitch).sum())  # centre to centre, wherever the strand bends
    start, end = markers_yz_mm[0], markers_yz_mm[-1]
    span, rise = float(end[0] - start[0]), float(end[1] - start[1])
    if math.hypot(span, rise) >= reach:
        raise SolverError(f"the strand ({reach:.1f} mm of chain) cannot reach its held ends "
                          f"({math.hypot(span, rise):.1f} mm apart)")
    segments = segment_count(len(pitch), parameters.hinges, pinned_ends=2)
    states = solve_cells(pitch, span, rise, None, None, math.radians(parameters.dead_band_deg),
                         parameters.gravity_per_mm, parameters.marker_offset_mm, parameters.hinges,
                         parameters.centre_share, starts=starts or _bump_starts(segments), all_states=True,
                         tolerance=1e-8)
    return [s.shifted(start[0], start[1]) for s in states]


def strand_profile(name: str, markers_mm: np.ndarray) -> Profile:
    """A strand state as a profile: along = y (along the strand), height = z (mm)."""
    if markers_mm.ndim != 2 or markers_mm.shape[1] != 3 or len(markers_mm) < 3:
        raise ValueError(f"{name}: need (markers >= 3, 3) positions, got shape {markers_mm.shape}")
    return Profile(name, markers_mm[:, 1].copy(), markers_mm[:, 2].copy(), 0,
                   float(markers_mm[-1, 1] - markers_mm[0, 1]))


def nearest_state(parameters: StrandParameters, name: str, profile: Profile,
                  crowns: Optional[dict[int, float]] = None,
                  max_states: Optional[int] = None) -> tuple[Score, int, int, Score]:
    """Score against the nearest predicted stable state: (score, its energy rank, states predicted,
    the score of the lowest-energy state: the one the model ranks most likely).

    ``crowns``: the crowns placed (held or fallen out) per cell (1-based), deg; by default read
    from the state name.  ``max_states``: predict only that many states, the lowest in energy.
    """
    crowns = placed_from_strand_name(name) if crowns is None else crowns
    if crowns is None:
        raise ValueError(f"{name}: not a strand state name (AOM_L0_k or AOM_L3_a_b_c_303030_k)")
    states = stable_states(parameters, crowns, np.column_stack([profile.along_mm, profile.height_mm]))[:max_states]
    scores = [score(name, profile, s.heights_at(profile.along_mm)) for s in states]
    rank = int(np.argmin([s.rms_mm for s in scores]))
    return scores[rank], rank, len(states), scores[0]


def relaxed_from_measured(parameters: StrandParameters, name: str, profile: Profile,
                          crowns: dict[int, float]) -> Score:
    """The equilibrium the model relaxes to from the measured shape itself.  Far from the measured
    state, the state is not an equilibrium of the model (other starts may still end nearer)."""
    markers = np.column_stack([profile.along_mm, profile.height_mm])
    steps = np.diff(markers, axis=0)
    slopes = np.arctan2(steps[:, 1], steps[:, 0])  # centre to centre
    if parameters.hinges != "centres":  # a cell turned as the markers on either side, its halves alike
        cells = np.concatenate([slopes[:1], (slopes[:-1] + slopes[1:]) / 2, slopes[-1:]])
        slopes = cells if parameters.hinges == "joints" else np.concatenate([cells[:1], np.repeat(cells[1:-1], 2),
                                                                             cells[-1:]])
    state = stable_states(parameters, crowns, markers, starts=[slopes])[0]
    return score(name, profile, state.heights_at(profile.along_mm))


def validate_strand(profiles: dict[str, Profile], parameters: StrandParameters,
                    crowns_by_name: Optional[dict[str, dict[int, float]]] = None,
                    fitting: Optional[Sequence[Profile]] = None, max_states: Optional[int] = None) -> Validation:
    """Every state: the model's nearest state and both baselines (mean of the fitting states).

    ``crowns_by_name``: the crowns placed (held or fallen out) per cell (1-based), deg, per state; by
    default read from the names.  ``fitting``: the states of the mean baseline (default: those of
    ``profiles`` the parameters name).  ``max_states``: as ``nearest_state``.
    """
    if fitting is None:
        fitting = [profiles[n] for n in parameters.fitted_on if n in profiles]
    known = crowns_by_name or {}
    report = Validation()
    for name, profile in profiles.items():
        crowns = known[name] if name in known else placed_from_strand_name(name)
        if crowns is None:
            report.skipped.append(name)
            continue
        model, rank, count, top = nearest_state(parameters, name, profile, crowns, max_states)
        relaxed = relaxed_from_measured(parameters, name, profile, crowns)
        # the paper's relations: its pitch law, a circular arc between the held end markers
        arc = float(row_lengths_mm(paper_pitch_mm(cell_angles_deg(crowns, parameters))).sum())
        along, height = profile.along_mm, profile.height_mm
        paper = (circular_arc(along, along[0], along[-1], arc)
                 + np.interp(along, [along[0], along[-1]], [height[0], height[-1]]))
        report.rows.append({"name": name, "in_fit": name in parameters.fitted_on,
                            "model": dict(model.as_dict(), state_rank=rank, states=count,
                                          top_state_rms_mm=round(top.rms_mm, 3),
                                          relaxed_rms_mm=round(relaxed.rms_mm, 3)),
                            "paper": score(name, profile, paper).as_dict(),
                            "mean": (score(name, profile, mean_baseline(profile, fitting)).as_dict()
                                     if fitting else None)})
    return report
