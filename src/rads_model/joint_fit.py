"""Joint calibration of the one mechanics model on every bench together, and its held-out folds (ROS-free).

Benches: folders of row captures (each with its manifest or readable file names) and a
strand table.  Measured, not fitted: each lattice's flat pitch (its flat capture; for
the strand, its unlocked fitting states).  Fitted on the fitting captures of all
benches at once:

1. for each neighbour tolerance and markers' offset above the cells' neutral plane of the
   grid, the pitch gain by least squares on the neutral arc lengths (a chain of cells is as
   long as its pitches say; the markers' arc is longer by the offset times the chain's
   turn), each bench weighted equally;
2. the tolerance, the offset, the dead band, the weight to bending ratio and the row
   benches' start clamp, by a grid search on the mean over benches of the mean height RMS
   (a strand state: its nearest predicted stable state);
3. the offset and the clamp, refined continuously from the grid's best (Nelder-Mead within
   the grid's ranges, the gain refitted at each offset): the two trade against each other,
   and on the grid alone the held-out folds flipped between near-ties.

Also measured, not fitted: the markers' offset of a bench whose fitting captures share their
locks in different shapes (the strand's states; ``paired_marker_offset_mm``).  The markers are
mounted bench by bench, so the grid's offset is that of the other benches (the rows').  A
bench's manifest may set its offset; that value wins over both.

``leave_one_bench_out`` and ``leave_one_capture_out`` refit without the held-out data and
score it, next to the paper's relations and the no-physics mean of the fitting captures
of the same bench.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import multiprocessing
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional, Sequence

import numpy as np
from scipy.optimize import minimize
from threadpoolctl import threadpool_limits

from .captures import Profile, chord_profile, read_markerxyz, read_motive_csv
from .manifest import Clamp, row_folder, strand_configurations, strand_manifest_of
from .mechanics import PAPER_TOLERANCE_DEG, ROW_BENCH_ROWS, MechanicsParameters, column_angles_deg
from .profile_solver import SolverError
from .row_model import RowParameters, Validation, predict_profile, score, validate
from .strand_model import StrandParameters, nearest_state, strand_profile, validate_strand

#: The search grid: the play operator's neighbour tolerance (deg; the pitch gain is fitted for each),
#: the dead band (deg), log10 of the weight to bending ratio (1/mm) and the row benches' start clamp (deg).
#: The tolerance stays the paper's arcsin(2b/L) (the scenes' backlash gives the same): fitted over
#: (9, 11.5, 14) deg it chased the fitting benches and every bench held out got worse.
#: The markers' offset (mm) on the grid is that of the benches whose captures never share their locks
#: (the rows'); a bench whose fitting captures pair up measures its own (``Bench.measured``).
GRID = {"tolerance_deg": (PAPER_TOLERANCE_DEG,),
        "marker_offset_mm": (0.0, 4.0, 6.0, 8.0, 10.0),
        "dead_band_deg": (0.0, 4.0, 8.0, 12.0),
        "log_gravity": (-5.5, -5.0, -4.5),
        "clamp_start_deg": (22.0, 26.0, 30.0, 34.0, 38.0)}
#: What a fit starts from: the constants the grid and the refinement do not set (e.g. ``hinges``) are its.
FIT_START = MechanicsParameters(pitch_gain_mm_per_deg=0.2, dead_band_deg=0.0, gravity_per_mm=1e-5,
                                clamp_start_deg=28.0)
#: The grid's best is then refined continuously in the rows' markers' offset and clamp: at most this
#: many evaluations, to this step (mm, deg), from a first simplex this wide (mm, deg).
REFINE_EVALUATIONS = 30
REFINE_TOLERANCE = 0.1
REFINE_STEP = (1.0, 2.0)
#: A small grid for quick checks (tests).
SMALL_GRID = {"tolerance_deg": (PAPER_TOLERANCE_DEG,), "marker_offset_mm": (0.0, 8.0), "dead_band_deg": (0.0, 8.0),
              "log_gravity": (-5.0,), "clamp_start_deg": (26.0, 30.0)}
#: A fold: what was held out, the parameters fitted without it, its scores.
Fold = tuple[str, MechanicsParameters, Validation]
#: Cost of a case whose equilibrium cannot be found, mm.
FAILED_MM = 1e3


class JointFitError(ValueError):
    """Benches or fitting captures that cannot be fitted together; the message says which."""


@dataclass
class Bench:
    """One bench's captures and what each one is."""

    name: str
    kind: str  # "row" or "strand"
    profiles: dict[str, Profile]
    locks: dict[str, dict[int, float]]  # rows: column 0-based; strand: the crowns placed, cell 1-based -> deg
    cells: int
    rows: int = 1
    flat: Optional[str] = None  # the flat capture (rows)
    clamps: dict[str, Clamp] = field(default_factory=dict)
    side_mm: float = 35.0
    marker_offset_mm: Optional[float] = None  # the markers above the cells' neutral plane; None: the parameters'

    def offset_mm(self, mechanics: MechanicsParameters) -> float:
        return mechanics.marker_offset_mm if self.marker_offset_mm is None else self.marker_offset_mm

    def measured(self, fit_names: Sequence[str]) -> "Bench":
        """This bench with its markers' offset measured on the pairs among ``fit_names`` (captures with
        the same locks), unless its manifest sets one or it has no such pairs."""
        if self.marker_offset_mm is not None:
            return self
        offset = paired_marker_offset_mm([self], {self.name: fit_names})
        return self if offset is None else dataclasses.replace(self, marker_offset_mm=offset)

    def neutral_arc_mm(self, name: str, mechanics: MechanicsParameters) -> float:
        """The capture's chain length on the cells' neutral plane: the markers' arc less what their
        offset adds where the chain turns (the offset times the turn from end to end)."""
        profile = self.profiles[name]
        slopes = np.arctan2(np.diff(profile.height_mm), np.diff(profile.along_mm))
        return profile.arc_mm - self.offset_mm(mechanics) * float(slopes[0] - slopes[-1])

    def flat_pitch_mm(self, fit_names: Sequence[str], mechanics: MechanicsParameters) -> Optional[float]:
        """Measured: the flat capture's per-cell arc (rows), the unlocked fitting states' (strand)."""
        names = ([self.flat] if self.kind == "row" and self.flat in self.profiles
                 else [n for n in fit_names if self.kind == "strand" and not self.locks[n]])
        if not names:
            return None
        return float(np.mean([self.neutral_arc_mm(n, mechanics) / (len(self.profiles[n].along_mm) - 1)
                              for n in names]))

    def view(self, mechanics: MechanicsParameters, name: str, flat_pitch_mm: Optional[float]):
        offset = self.offset_mm(mechanics)
        if self.kind == "strand":
            return StrandParameters.from_mechanics(mechanics, self.cells, flat_pitch_mm, offset)
        # the flat capture lies on the table: its ends leave it at 0 deg, not at the bench's clamp
        clamp = self.clamps.get(name, Clamp()) if name != self.flat else Clamp(0.0, 0.0)
        return RowParameters.from_mechanics(mechanics, self.cells, flat_pitch_mm, self.rows, clamp.start_deg,
                                            clamp.end_deg, marker_offset_mm=offset)

    def angle_sum_deg(self, mechanics: MechanicsParameters, name: str) -> float:
        """The chain's length beyond flat, per mm of pitch gain: end cells count half."""
        locks = self.locks[name] if self.kind == "row" else {c - 1: a for c, a in self.locks[name].items()}
        angles = column_angles_deg(locks, self.cells, self.rows, mechanics.tolerance_deg)
        weights = np.ones(self.cells)
        weights[[0, -1]] = 0.5
        return float(weights @ angles)

    def score(self, mechanics: MechanicsParameters, names: Sequence[str], fitting: Sequence[str] = (),
              flat_from: Optional[Sequence[str]] = None, reference: Optional[Sequence[Profile]] = None,
              flat_pitch_mm: Optional[float] = None, progress: Optional[Callable[[], None]] = None,
              max_states: Optional[int] = None) -> Validation:
        """The model and both baselines on ``names``, ``fitting`` (of this bench) marked as fitted.

        ``flat_from``: the captures whose flat pitch and paired markers' offset are measured (default
        ``fitting``), unless ``flat_pitch_mm`` is given; ``reference``: the row profiles of the mean
        baseline (default the fitting ones; a strand's mean is over its fitting states);
        ``progress()`` after each capture;
        ``max_states``: a strand's predicted states, the lowest in energy (default: all found).
        """
        measured_from = fitting if flat_from is None else flat_from
        bench = self.measured(measured_from)  # the markers' offset, too, is measured on those captures
        flat = flat_pitch_mm or bench.flat_pitch_mm(measured_from, mechanics) or mechanics.flat_pitch_mm
        fitted = dataclasses.replace(mechanics, fitted_on=tuple(fitting))
        mean_of = [bench.profiles[n] for n in fitting] if reference is None else list(reference)
        report = Validation()
        for name in names:
            parameters = bench.view(fitted, name, flat)
            profiles = {name: bench.profiles[name]}
            if bench.kind == "strand":
                one = validate_strand(profiles, parameters, bench.locks, [bench.profiles[n] for n in fitting],
                                      max_states)
            else:
                one = validate(profiles, parameters, mean_of, {name: bench.locks[name]}, bench.side_mm)
            report.rows.extend(one.rows)
            if progress is not None:
                progress()
        for row in report.rows:
            row["bench"] = bench.name
        return report

    def model_rms_mm(self, mechanics: MechanicsParameters, name: str, flat_pitch_mm: float) -> float:
        """Height RMS of the model alone (a strand state: its nearest predicted state)."""
        parameters = self.view(mechanics, name, flat_pitch_mm)
        profile = self.profiles[name]
        try:
            if self.kind == "strand":
                return nearest_state(parameters, name, profile, self.locks[name])[0].rms_mm
            heights, _shape = predict_profile(parameters, self.locks[name], profile)
        except (SolverError, ValueError):
            return FAILED_MM
        return score(name, profile, heights).rms_mm


def paired_marker_offset_mm(benches: Sequence[Bench], fit: Optional[dict[str, Sequence[str]]] = None,
                            ) -> Optional[float]:
    """The markers' height above the cells' neutral plane, measured on captures with the same locks
    in different shapes (a strand's states): the same cells, so their marker spacings differ only by
    the offset times the cells' bends.  Least squares over every segment of every such pair among
    ``fit`` (bench name -> capture names; default all captures); None without such pairs."""
    bends, lengths = [], []
    for bench in benches:
        names = sorted(bench.profiles) if fit is None else sorted(fit.get(bench.name, ()))
        groups: dict[tuple, list[str]] = {}
        for name in names:
            groups.setdefault(tuple(sorted(bench.locks[name].items())), []).append(name)
        for group in groups.values():
            segments = [_marker_segments(bench.profiles[n]) for n in group]
            for (length_a, bend_a), (length_b, bend_b) in itertools.combinations(segments, 2):
                lengths.append(length_a - length_b)
                bends.append(bend_a - bend_b)
    if not bends:
        return None
    bend, length = np.concatenate(bends), np.concatenate(lengths)
    return float(bend @ length / (bend @ bend))


def _marker_segments(profile: Profile) -> tuple[np.ndarray, np.ndarray]:
    """Each marker segment's length and the mean bend (rad, positive: arching) at its two ends."""
    steps = np.diff(np.column_stack([profile.along_mm, profile.height_mm]), axis=0)
    turns = np.concatenate([[0.0], -np.diff(np.arctan2(steps[:, 1], steps[:, 0])), [0.0]])
    return np.hypot(steps[:, 0], steps[:, 1]), (turns[:-1] + turns[1:]) / 2


def row_bench(directory: str | Path, cells: int = 11, rows: int = ROW_BENCH_ROWS) -> Bench:
    """A folder of row captures as a bench (its manifest, else the authors' file names)."""
    folder = row_folder(directory, tuple(range(2, cells)), cells)
    if not folder.files:
        raise JointFitError(f"{directory}: no .csv captures")
    cells = folder.lattice.cells if folder.lattice is not None else cells
    rows = folder.lattice.rows if folder.lattice is not None and folder.lattice.rows else rows
    profiles = {name: chord_profile(name, read_motive_csv(path).mean_markers_mm, folder.up_axis)
                for name, path in folder.files.items()}
    configurations = folder.configurations
    return Bench(Path(directory).name, "row", profiles, {n: c.locks_0based() for n, c in configurations.items()},
                 cells, rows, folder.flat, {n: c.clamp for n, c in configurations.items()},
                 folder.lattice.side_mm if folder.lattice is not None else 35.0, folder.marker_offset_mm)


def strand_bench(table: str | Path, cells: int = 12) -> Bench:
    """A strand table as a bench (the captures.yaml beside it, else the state names)."""
    profiles = {name.removesuffix(".csv"): strand_profile(name, markers)
                for name, markers in read_markerxyz(table).items()}
    configurations = strand_configurations(table, list(profiles), cells)
    manifest = strand_manifest_of(table)
    return Bench(Path(table).stem, "strand", profiles, {n: c.crowns_deg() for n, c in configurations.items()}, cells,
                 marker_offset_mm=manifest.marker_offset_mm if manifest is not None else None)


def fit_gain(benches: Sequence[Bench], fit: dict[str, Sequence[str]], mechanics: MechanicsParameters) -> float:
    """Pitch gain (mm/deg) by least squares on the arc lengths, each bench weighted equally."""
    numerator = denominator = 0.0
    for bench in benches:
        names = fit.get(bench.name, ())
        flat = bench.flat_pitch_mm(names, mechanics)
        if not names or flat is None:
            continue
        x = np.array([bench.angle_sum_deg(mechanics, n) for n in names])
        y = np.array([bench.neutral_arc_mm(n, mechanics) - flat * (bench.cells - 1) for n in names])
        numerator += float(x @ y) / len(names)
        denominator += float(x @ x) / len(names)
    if denominator == 0:
        raise JointFitError("no locked fitting capture with a measured flat pitch: the pitch gain is undetermined")
    return numerator / denominator


def fit_mechanics(benches: Sequence[Bench], fit: dict[str, Sequence[str]], grid: dict = GRID,
                  start: Optional[MechanicsParameters] = None,
                  progress: Optional[Callable[[], None]] = None) -> tuple[MechanicsParameters, float]:
    """The one parameter set fitted on ``fit`` (bench name -> capture names): (parameters, cost in mm).

    ``progress()`` after each of the ``grid_points(grid)`` grid points and refinement evaluations.
    """
    by_name = {b.name: b for b in benches}
    unknown = [f"{b}: {n}" for b, names in fit.items() for n in names
               if b not in by_name or n not in by_name[b].profiles]
    if unknown:
        raise JointFitError(f"no such bench or capture: {', '.join(unknown)}")
    used = [b.measured(fit[b.name]) for b in benches if fit.get(b.name)]
    base = start or FIT_START
    rows = [b for b in used if b.kind == "row"]
    strands = [b for b in used if b.kind == "strand"]

    def bench_cost(bench: Bench, mechanics: MechanicsParameters, flats: dict[str, float]) -> float:
        return float(np.mean([bench.model_rms_mm(mechanics, n, flats[bench.name]) for n in fit[bench.name]]))

    def spread_of(tolerance: float, offset: float) -> tuple[MechanicsParameters, dict[str, float]]:
        """The parameters with this tolerance and offset and the gain they give; each bench's flat pitch."""
        spread = dataclasses.replace(base, tolerance_deg=float(tolerance), marker_offset_mm=float(offset))
        spread = dataclasses.replace(spread, pitch_gain_mm_per_deg=fit_gain(used, fit, spread))
        return spread, {b.name: b.flat_pitch_mm(fit[b.name], spread) or base.flat_pitch_mm for b in used}

    best = None  # a bench whose manifest sets its markers' offset keeps it: the grid's is the others'
    for tolerance, offset in itertools.product(grid["tolerance_deg"], grid["marker_offset_mm"]):
        spread, flats = spread_of(tolerance, offset)

        def trial(band: float, log_gravity: float, clamp: float) -> MechanicsParameters:
            return dataclasses.replace(spread, dead_band_deg=band, gravity_per_mm=float(10.0 ** log_gravity),
                                       clamp_start_deg=clamp)

        # the strand does not depend on the clamp: its cost is computed once per (band, gravity)
        strand_costs = {(band, g): [bench_cost(b, trial(band, g, 0.0), flats) for b in strands]
                        for band, g in itertools.product(grid["dead_band_deg"], grid["log_gravity"])}
        for band, g, clamp in itertools.product(grid["dead_band_deg"], grid["log_gravity"], grid["clamp_start_deg"]):
            mechanics = trial(band, g, clamp)
            cost = float(np.mean([bench_cost(b, mechanics, flats) for b in rows] + strand_costs[(band, g)]))
            if best is None or cost < best[0]:
                best = (cost, mechanics, flats)
            if progress is not None:
                progress()
    cost, mechanics, flats = best
    if rows and refines(grid):
        strand_at_offset: dict[float, list[float]] = {}  # the strand does not depend on the clamp

        def refined_cost(trial: MechanicsParameters, trial_flats: dict[str, float]) -> float:
            if trial.marker_offset_mm not in strand_at_offset:
                strand_at_offset[trial.marker_offset_mm] = [bench_cost(b, trial, trial_flats) for b in strands]
            return float(np.mean([bench_cost(b, trial, trial_flats) for b in rows]
                                 + strand_at_offset[trial.marker_offset_mm]))
        cost, mechanics, flats = _refined(mechanics, cost, flats, grid, spread_of, refined_cost, progress)
    elif refines(grid) and progress is not None:  # nothing to refine without rows: the count stays the same
        for _ in range(REFINE_EVALUATIONS):
            progress()
    flat = float(np.mean(list(flats.values())))  # for a lattice without a flat capture
    mechanics = dataclasses.replace(mechanics, flat_pitch_mm=flat)
    fitted_on = tuple(f"{b.name}/{n}" for b in used for n in fit[b.name])
    return dataclasses.replace(mechanics, fitted_on=fitted_on), cost


def refines(grid: dict) -> bool:
    """Whether a fit on ``grid`` refines its best point (the grid spans an offset or a clamp range)."""
    return len(grid["marker_offset_mm"]) > 1 or len(grid["clamp_start_deg"]) > 1


def _refined(mechanics: MechanicsParameters, cost: float, flats: dict[str, float], grid: dict,
             spread_of: Callable, cost_of: Callable, progress: Optional[Callable[[], None]] = None,
             ) -> tuple[float, MechanicsParameters, dict[str, float]]:
    """The grid's best, refined continuously in the rows' markers' offset and start clamp (the two
    trade against each other, and a coarse grid makes its folds flip between near-ties): Nelder-Mead
    within the grid's ranges, the gain refitted at every offset.  ``progress()`` exactly
    ``REFINE_EVALUATIONS`` times."""
    bounds = [(min(grid[k]), max(grid[k])) for k in ("marker_offset_mm", "clamp_start_deg")]
    fixed = [low == high for low, high in bounds]
    found: dict[tuple[float, float], tuple[float, MechanicsParameters, dict[str, float]]] = {}

    def evaluate(x: np.ndarray) -> float:
        offset, clamp = (low if still else float(v) for v, (low, _), still in zip(x, bounds, fixed))
        key = (round(offset, 9), round(clamp, 9))
        if key not in found:
            spread, trial_flats = spread_of(mechanics.tolerance_deg, offset)
            trial = dataclasses.replace(spread, dead_band_deg=mechanics.dead_band_deg,
                                        gravity_per_mm=mechanics.gravity_per_mm, clamp_start_deg=clamp)
            found[key] = (cost_of(trial, trial_flats), trial, trial_flats)
            if progress is not None and len(found) <= REFINE_EVALUATIONS:
                progress()
        return found[key][0]

    start = np.array([mechanics.marker_offset_mm, mechanics.clamp_start_deg])
    step = np.array(REFINE_STEP)
    step = np.where(start + step > [high for _, high in bounds], -step, step)  # the first simplex inside
    minimize(evaluate, start, method="Nelder-Mead", bounds=bounds,
             options={"xatol": REFINE_TOLERANCE, "fatol": 1e-3, "maxfev": REFINE_EVALUATIONS,
                      "initial_simplex": [start, start + [step[0], 0.0], start + [0.0, step[1]]]})
    if progress is not None:
        for _ in range(REFINE_EVALUATIONS - min(len(found), REFINE_EVALUATIONS)):  # stopped early
            progress()
    best = min(found.values(), key=lambda f: f[0])
    return best if best[0] < cost else (cost, mechanics, flats)


def grid_points(grid: dict) -> int:
    """The number of parameter sets one fit of ``fit_mechanics`` tries on ``grid``, refinement included
    (the count of its ``progress()`` calls)."""
    return math.prod(len(grid[k]) for k in ("tolerance_deg", "marker_offset_mm", "dead_band_deg", "log_gravity",
                                            "clamp_start_deg")) + (REFINE_EVALUATIONS if refines(grid) else 0)


def fitted_names(mechanics: MechanicsParameters, bench: Bench) -> list[str]:
    """The bench's captures the parameters were fitted on (``fitted_on`` holds bench/name)."""
    return [n for n in bench.profiles if f"{bench.name}/{n}" in mechanics.fitted_on]


def _bench_fit(fit: dict[str, Sequence[str]], without_bench: str = "", without: str = "") -> dict[str, list[str]]:
    return {b: [n for n in names if n != without] for b, names in fit.items() if b != without_bench}


def fit_each(benches: Sequence[Bench], fits: Sequence[dict[str, Sequence[str]]], grid: dict = GRID,
             start: Optional[MechanicsParameters] = None, progress: Optional[Callable[[], None]] = None,
             jobs: int = 1) -> list[tuple[MechanicsParameters, float]]:
    """``fit_mechanics`` on each of ``fits`` (bench name -> capture names), in order, ``jobs`` fits at once
    (one process each).  ``progress()`` ``grid_points(grid)`` times per fit, in this process."""
    if jobs < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs!r}")
    if jobs == 1 or len(fits) < 2:
        return [fit_mechanics(benches, f, grid, start, progress) for f in fits]
    with multiprocessing.Manager() as manager, ProcessPoolExecutor(min(jobs, len(fits))) as pool:
        ticks = manager.Queue() if progress is not None else None
        futures = [pool.submit(_fit_ticking, benches, f, grid, start, ticks) for f in fits]
        pending = set(futures)
        while pending or (ticks is not None and not ticks.empty()):
            _done, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
            while ticks is not None and not ticks.empty():  # the workers' grid points, passed on
                ticks.get()
                progress()
        return [future.result() for future in futures]


@threadpool_limits.wrap(limits=1)  # tiny solves: BLAS threads of several workers only wait on each other (8x slower)
def _fit_ticking(benches, fit, grid, start, ticks) -> tuple[MechanicsParameters, float]:
    """``fit_mechanics`` in a worker process, a tick on ``ticks`` (a queue, or None) per grid point."""
    return fit_mechanics(benches, fit, grid, start, None if ticks is None else lambda: ticks.put(None))


def leave_one_bench_out(benches: Sequence[Bench], fit: dict[str, Sequence[str]], grid: dict = GRID,
                        start: Optional[MechanicsParameters] = None,
                        progress: Optional[Callable[[], None]] = None, jobs: int = 1) -> list[Fold]:
    """Per bench with fitting captures: fitted on the others (``jobs`` fits at once), every capture of it
    scored."""
    held = [bench for bench in benches if fit.get(bench.name)]
    fitted = fit_each(benches, [_bench_fit(fit, without_bench=b.name) for b in held], grid, start, progress, jobs)
    # the held-out bench's flat pitch is still measured (its flat capture, or its unlocked states)
    return [(bench.name, parameters, bench.score(parameters, list(bench.profiles), [], flat_from=fit[bench.name]))
            for bench, (parameters, _cost) in zip(held, fitted)]


def leave_one_capture_out(benches: Sequence[Bench], fit: dict[str, Sequence[str]], held: Sequence[tuple[str, str]],
                          grid: dict = GRID, start: Optional[MechanicsParameters] = None,
                          progress: Optional[Callable[[], None]] = None, jobs: int = 1) -> list[Fold]:
    """Per (bench, capture) in ``held``: fitted on every other fitting capture (``jobs`` fits at once),
    that capture scored."""
    by_name = {b.name: b for b in benches}
    fold_fits = [{b: [n for n in names if not (b == bench_name and n == name)] for b, names in fit.items()}
                 for bench_name, name in held]
    fitted = fit_each(benches, fold_fits, grid, start, progress, jobs)
    return [(f"{bench_name}/{name}", parameters,
             by_name[bench_name].score(parameters, [name], fold_fit.get(bench_name, [])))
            for (bench_name, name), fold_fit, (parameters, _cost) in zip(held, fold_fits, fitted)]
