"""The regime sweep: a ball under travelling waves over a grid of row orders, frequencies, amplitudes.

The work unit is a pure, picklable function of (scene, setting group): ``run_unit(SweepUnit)``
takes one row order's settings (amplitude, frequency), builds one cycle of surfaces per distinct
servo motion (``wave_surface``: one per amplitude for every frequency the servos follow exactly,
one per setting where their rate limit binds), each from a cold net so that it depends on nothing
built before it, stacks them (each table with its own knots), runs an ensemble of balls per setting
in one batched fixed-step integration (every start of a small box at the step, the nominal start at half
the step), classifies each run (``regimes``) and reports the majority regime with the fraction of
runs that agree: a setting is robust when that fraction is at least ``ROBUST_AGREEMENT``.
``plan`` cuts a grid into units; ``run_sweep`` runs them on local processes (``concurrent.futures``)
or, given a scheduler's address, on an existing Dask distributed cluster whose workers can import
``rads_model``.  Both give the same results: a unit's run depends on nothing but the unit.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from multiprocessing import get_context
from typing import Callable, Iterable, Optional

import numpy as np
from threadpoolctl import threadpool_limits

from .ball import FLIGHT, LEFT, BallParameters
from .ball_sim import Wave, simulate_fixed, start_at_rest
from .ball_surface import Grid, skin_grid, stack
from .lattice_model import LatticeModel
from .regimes import REGIMES, ROBUST_AGREEMENT, Thresholds, classify, wave_direction
from .scene import Scene
from .surface import SurfaceModel
from .wave_surface import PeriodSettings, WavePeriod, WaveSurfaceError, is_rate_limited, surface_period, wave_sequence


class SweepError(RuntimeError):
    """A sweep that could not run where it was sent (a cluster out of reach); the message says why."""


@dataclass(frozen=True)
class SweepSettings:
    """An ensemble of runs per setting: ``duration_s`` of a ball started at rest at
    ``starts_per_side``^2 points of a ``start_box_m`` box around ``ball_start_m`` (default: the
    scene's start), RK4 step ``dt_s``, and from ``ball_start_m`` at ``dt_s / 2``; samples every
    ``record_dt_s``; surfaces per ``period``; what the frame's edge does; the regime thresholds; at
    most ``max_tables`` surface periods per unit (each a few MB: see ``CentreSurface.nbytes``)."""

    duration_s: float = 10.0
    ball_start_m: Optional[tuple[float, float]] = None
    dt_s: float = 0.002
    record_dt_s: float = 0.02
    period: PeriodSettings = field(default_factory=PeriodSettings)
    edge: str = "leave"
    thresholds: Thresholds = field(default_factory=Thresholds)
    max_tables: int = 16
    starts_per_side: int = 3
    start_box_m: float = 0.01

    def __post_init__(self):
        if self.starts_per_side < 1:
            raise WaveSurfaceError(f"starts_per_side must be >= 1, got {self.starts_per_side}")
        if not (math.isfinite(self.start_box_m) and self.start_box_m >= 0):
            raise WaveSurfaceError(f"start_box_m must be >= 0, got {self.start_box_m}")
        for name in ("duration_s", "dt_s", "record_dt_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise WaveSurfaceError(f"{name} must be > 0, got {value}")
        if self.max_tables < 1:
            raise WaveSurfaceError(f"max_tables must be >= 1, got {self.max_tables}")


@dataclass(frozen=True)
class SweepUnit:
    """Settings (order, amplitude deg, frequency Hz) run as one batch.  Every order fires the rows
    with the lags of ``order`` shifted by a constant, so all run on ``order``'s surfaces, each at
    its own phase; settings with the same servo motion share one period of surfaces."""

    scene: Scene
    order: tuple[int, ...]
    settings_list: tuple[tuple[tuple[int, ...], float, float], ...]
    settings: SweepSettings

    @property
    def count(self) -> int:
        return len(self.settings_list)


@dataclass(frozen=True)
class SettingResult:
    """One setting's run (SI units; mm only where the name says so)."""

    order: tuple[int, ...]
    amplitude_deg: float
    frequency_hz: float
    regime: str  # the ensemble's majority
    mean_velocity: tuple[float, float]
    displacement: tuple[float, float]
    along_wave: float
    amplitude: float
    where: tuple[float, float]
    left_at: float
    rate_limited: bool
    infeasible_steps: int
    flights: int
    net_periods: int
    closure_mm: float  # how far the surfaces were from repeating at the start of their cycle
    agreement: float  # fraction of the ensemble's runs (every start, and the half step) in ``regime``
    nominal_regime: str  # the run from the nominal start at dt_s (the figures above are its)
    half_step_regime: str  # the run from the nominal start at dt_s / 2
    cycle_periods: int  # wave periods per cycle of the surfaces; 0: not periodic (the transient)

    @property
    def robust(self) -> bool:
        return self.agreement >= ROBUST_AGREEMENT

    @property
    def order_text(self) -> str:
        return "".join(str(r) for r in self.order)


def row_lags(scene: Scene, order: tuple[int, ...]) -> np.ndarray:
    """Each row's firing lag (fraction of a period) for a firing order, as the schedule fires them."""
    sequence = scene.sequence
    lags = np.empty(len(sequence.rows))
    for rank, row in enumerate(order):
        degrees = sequence.phase_offsets_deg[rank] if sequence.phase_offsets_deg is not None \
            else sequence.phase_step_deg * rank
        lags[row] = (degrees / 360.0) % 1.0
    return lags


def direction_of(scene: Scene, order: tuple[int, ...], centres_m: np.ndarray) -> np.ndarray:
    """The wave's travel direction in the plane (unit, or zero) from the rows' servo cells."""
    positions = []
    for row in scene.sequence.rows:
        cells = [scene.actuator(name).cell for name in row]
        positions.append(np.mean([centres_m[c[0], c[1], :2] for c in cells], axis=0))
    return wave_direction(np.array(positions), row_lags(scene, order))


def phase_shift(scene: Scene, order: tuple[int, ...], reference: tuple[int, ...]) -> float | None:
    """c such that ``order`` fires every row c periods after ``reference`` does (its surfaces at
    phase u are the reference's at u - c), or None when the lags differ by more than a shift."""
    difference = (row_lags(scene, order) - row_lags(scene, reference)) % 1.0
    c = float(difference[0])
    wrapped = (difference - c + 0.5) % 1.0 - 0.5
    return c if np.all(np.abs(wrapped) < 1e-9) else None


def rest_grid(scene: Scene, settings: PeriodSettings) -> Grid:
    """The centre-surface grid of a sweep: over the lattice at rest (the net solved cold), so that it
    does not depend on which settings a unit holds."""
    rest = SurfaceModel(scene, settings.fidelity).centres_m(LatticeModel(scene).cell_angles_rad)
    return skin_grid(rest, settings.spacing_m)


def start_offsets_m(settings: "SweepSettings") -> np.ndarray:
    """(starts, 2) offsets of the ensemble's starts from the nominal one: a square grid of
    ``starts_per_side``^2 points over a ``start_box_m`` box, the nominal start first."""
    side = settings.starts_per_side
    axis = np.linspace(-settings.start_box_m / 2, settings.start_box_m / 2, side) if side > 1 else np.zeros(1)
    grid = np.array([(x, y) for y in axis for x in axis])
    centre = np.argmin(np.hypot(*grid.T))
    return np.vstack([grid[centre], np.delete(grid, centre, axis=0)])


def majority(regimes: list[str], nominal: str) -> tuple[str, float]:
    """The most common regime and the fraction of runs that have it; a tie goes to the nominal run's
    regime when it is among the tied, else to the first in ``REGIMES``."""
    counts = {r: regimes.count(r) for r in REGIMES}
    top = max(counts.values())
    tied = [r for r in REGIMES if counts[r] == top]
    return (nominal if nominal in tied else tied[0]), top / len(regimes)


def wave_of(period: WavePeriod, f: float, shift: float) -> tuple[float, float]:
    """(rate, offset) of a ball's time on a period's knots: u = rate t + offset.  A cycle of m wave
    periods spans [0, 1); a transient is in wave periods from its first net period (the ball starts
    one period in, so that a shifted order has the period before it)."""
    if period.cycle_periods:
        return f / period.cycle_periods, -shift / period.cycle_periods
    return f, 1.0 - shift


def _roll(ball: BallParameters, group: list[tuple[WavePeriod, list[int]]], unit: SweepUnit, shifts: list[float],
          start_m: np.ndarray, dt_s: float, offsets_m: np.ndarray) -> dict[int, list]:
    """One batched integration of every start of every setting of ``group`` (periods, each with the
    settings that run on it): {setting index: [(t, xy, left at, flights) per start]}."""
    settings = unit.settings
    surface = stack([period.surface for period, _ in group])
    balls, rates, phases, tables = [], [], [], []
    for table, (period, members) in enumerate(group):
        for i in members:
            rate, offset = wave_of(period, unit.settings_list[i][2], shifts[i])
            for k in range(len(offsets_m)):
                balls.append((i, k))
                rates.append(rate), phases.append(offset), tables.append(table)
    wave = Wave(np.array(rates), np.array(phases), np.array(tables, dtype=np.intp))
    state = start_at_rest(ball, surface, start_m + offsets_m[[k for _, k in balls]], 0.0, wave)
    run = simulate_fixed(ball, surface, state, settings.duration_s, dt_s, wave, settings.record_dt_s)
    left, flights = {}, {}
    for b, t, _, to in run.events:
        if to >= LEFT:
            left.setdefault(b, t)
        flights[b] = flights.get(b, 0) + (to == FLIGHT)
    out: dict[int, list] = {}
    for b, (i, _) in enumerate(balls):
        out.setdefault(i, []).append((run.t, run.xy[:, b], left.get(b, math.nan), flights.get(b, 0)))
    return out


def reference_order(scene: Scene, order: tuple[int, ...]) -> tuple[int, ...]:
    """The order whose surfaces ``order`` runs on in a sweep: the smallest of its rotations that
    fire the rows with its lags shifted by a constant (012 for 012, 120 and 201 with the 120 deg
    step), whatever else the grid holds."""
    rotations = [tuple(order[k:] + order[:k]) for k in range(len(order))]
    return min(r for r in rotations if phase_shift(scene, order, r) is not None)


@threadpool_limits.wrap(limits=1)  # one BLAS thread: the units fill the cores, in this process or a worker
def run_unit(unit: SweepUnit) -> list[SettingResult]:
    """Every setting of one unit: surfaces, batched ball integrations, regimes (in the unit's order).

    Each servo motion's surfaces are built cold (``surface_period`` without a warm start), so a
    setting's result does not depend on the other settings of its unit.  Every setting's ball runs
    from each start of the ensemble (``start_offsets_m``) at ``dt_s``, and from the nominal start
    at ``dt_s / 2``; its regime is the ensemble's majority.
    """
    scene, settings = unit.scene, unit.settings
    if scene.ball is None:
        raise WaveSurfaceError(f"scene {scene.name!r} has no ball: nothing to sweep")
    shifts = [phase_shift(scene, order, unit.order) for order, _, _ in unit.settings_list]
    if any(c is None for c in shifts):
        raise WaveSurfaceError(f"unit of order {unit.order} holds orders that are not its phase shifts")
    motions: dict[tuple, list[int]] = {}  # one build per servo motion: an amplitude, or a rate-limited setting
    for i, (_, amplitude, f) in enumerate(unit.settings_list):
        limited = is_rate_limited(scene, wave_sequence(scene, unit.order, amplitude, f))
        motions.setdefault((amplitude, f) if limited else (amplitude, None), []).append(i)
    ball = BallParameters.from_scene(scene.ball, settings.edge)
    start = np.array(settings.ball_start_m or tuple(v * 1e-3 for v in scene.ball.initial_xy_mm))
    offsets = start_offsets_m(settings)
    period_of: dict[int, WavePeriod] = {}
    cycles: list = []
    runs: dict[int, list] = {}
    half: dict[int, list] = {}
    grid = rest_grid(scene, settings.period)

    def integrate(group) -> None:
        for i, found in _roll(ball, group, unit, shifts, start, settings.dt_s, offsets).items():
            runs[i] = found
        for i, found in _roll(ball, group, unit, shifts, start, settings.dt_s / 2, offsets[:1]).items():
            half[i] = found

    for (amplitude, limited_f), members in motions.items():
        fastest = max(unit.settings_list[i][2] for i in members)
        period = surface_period(scene, wave_sequence(scene, unit.order, amplitude, limited_f or fastest),
                                settings.period, grid=grid, cover_periods=math.ceil(fastest * settings.duration_s) + 2)
        period_of.update({i: period for i in members})
        if period.cycle_periods:  # cycles of every length stack: one batch for them all
            cycles.append((period, members))
        else:  # a transient is long: run it now, and let its surfaces go
            integrate([(period, members)])
    if cycles:
        integrate(cycles)
    layout = next(iter(period_of.values())).centres_m.mean(axis=0)
    directions = {}
    results = []
    for i, (order, amplitude, f) in enumerate(unit.settings_list):
        period = period_of[i]
        if order not in directions:
            directions[order] = direction_of(scene, order, layout)
        nominal, *others, half_step = [classify(t, xy, directions[order], left, settings.thresholds)
                                       for t, xy, left, _ in runs[i] + half[i]]
        flights = runs[i][0][3]
        regime, agreement = majority([m.regime for m in [nominal, *others, half_step]], nominal.regime)
        results.append(SettingResult(tuple(order), amplitude, f, regime, nominal.mean_velocity, nominal.displacement,
                                     nominal.along_wave, nominal.amplitude, nominal.where, nominal.left_at,
                                     period.rate_limited, period.infeasible_steps, flights, period.net_periods,
                                     period.closure_mm, agreement, nominal.regime, half_step.regime,
                                     period.cycle_periods))
    return results


def plan(scene: Scene, orders: Iterable[tuple[int, ...]], frequencies_hz: Iterable[float],
         amplitudes_deg: Iterable[float], settings: SweepSettings = SweepSettings()) -> list[SweepUnit]:
    """Units of work for a grid: the orders that are phase shifts of one another (012, 120 and 201
    with the 120 deg step: the same wave started a third of a period apart) share the surfaces of
    their ``reference_order`` and run in one batch, cut where its periods of surfaces (one per amplitude for the
    frequencies the servos follow, one per rate-limited setting) would exceed ``max_tables``."""
    if scene.ball is None:
        raise WaveSurfaceError(f"scene {scene.name!r} has no ball: nothing to sweep")
    frequencies = sorted(set(float(f) for f in frequencies_hz))
    amplitudes = sorted(set(float(a) for a in amplitudes_deg))
    classes: dict[tuple[int, ...], list[tuple[int, ...]]] = {}
    for order in map(tuple, orders):
        classes.setdefault(reference_order(scene, order), []).append(order)
    units = []
    for reference, members in classes.items():
        chunk, tables, shared = [], 0, set()
        for amplitude in amplitudes:
            for f in frequencies:
                limited = is_rate_limited(scene, wave_sequence(scene, reference, amplitude, f))
                needs = 1 if limited or amplitude not in shared else 0
                if chunk and tables + needs > settings.max_tables:
                    units.append(SweepUnit(scene, reference, tuple(chunk), settings))
                    chunk, tables, shared = [], 0, set()
                    needs = 1
                chunk += [(order, amplitude, f) for order in members]
                tables += needs
                if not limited:
                    shared.add(amplitude)
        if chunk:
            units.append(SweepUnit(scene, reference, tuple(chunk), settings))
    return units


def check_units(scene: Scene, results: list[SettingResult], fraction: float, settings: SweepSettings,
                seed: int = 0) -> list[SweepUnit]:
    """A reproducibility check: a random ``fraction`` of the settings of ``results`` (at least one),
    each in a unit of its own (built cold, from its own order's surfaces, not a shifted order's) at
    half the step."""
    if not (math.isfinite(fraction) and 0 < fraction <= 1):
        raise WaveSurfaceError(f"the checked fraction must be in (0, 1], got {fraction}")
    chosen = np.random.default_rng(seed).choice(len(results), max(1, round(fraction * len(results))), replace=False)
    half = dataclasses.replace(settings, dt_s=settings.dt_s / 2)
    return [SweepUnit(scene, r.order, ((r.order, r.amplitude_deg, r.frequency_hz),), half)
            for r in (results[k] for k in sorted(chosen))]


def run_sweep(units: list[SweepUnit], workers: int | None = None,
              progress: Callable[[int, int, float], None] | None = None, scheduler: str | None = None,
              connect_timeout_s: float = 10.0) -> list[SettingResult]:
    """Run units on ``workers`` local processes (default: the cores), or on the Dask distributed
    cluster whose scheduler listens at ``scheduler`` (``tcp://host:port``; its workers decide how
    many run at once); ``progress(done, total, elapsed_s)`` after each unit.  Results in the order
    of the units."""
    total = sum(u.count for u in units)
    started = time.monotonic()
    results: list = [None] * len(units)
    done = 0
    run = _on_cluster(units, scheduler, connect_timeout_s) if scheduler else _on_processes(units, workers)
    for k, unit_results in run:
        results[k] = unit_results
        done += units[k].count
        if progress is not None:
            progress(done, total, time.monotonic() - started)
    return [r for unit_results in results for r in unit_results]


def _on_processes(units: list[SweepUnit], workers: int | None):
    """(unit index, results) as local worker processes finish them."""
    with ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1, mp_context=get_context("spawn")) as pool:
        futures = {pool.submit(run_unit, unit): k for k, unit in enumerate(units)}
        for future in as_completed(futures):
            yield futures[future], future.result()


def _on_cluster(units: list[SweepUnit], scheduler: str, connect_timeout_s: float):
    """(unit index, results) as the Dask cluster at ``scheduler`` finishes them."""
    from distributed import Client
    from distributed import as_completed as cluster_completed

    try:
        client = Client(scheduler, timeout=connect_timeout_s, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as error:
        raise SweepError(f"no Dask scheduler reachable at {scheduler!r} within {connect_timeout_s:g} s: "
                         f"{error}") from None
    with client:
        futures = client.map(run_unit, units, pure=False)
        index = {future.key: k for k, future in enumerate(futures)}
        for future in cluster_completed(futures, loop=client.loop):
            yield index[future.key], future.result()
