"""The regime sweep: a ball under travelling waves over a grid of row orders, frequencies, amplitudes.

The work unit is a pure, picklable function of (scene, setting group): ``run_unit(SweepUnit)``
takes one row order's settings (amplitude, frequency), builds one period of surfaces per distinct
servo motion (``wave_surface``: one per amplitude for every frequency the servos follow exactly,
one per setting where their rate limit binds), stacks them, runs every setting's ball in one
batched fixed-step integration on its own table, and classifies each run (``regimes``).
``plan`` cuts a grid into units; ``run_sweep`` runs them on local processes (``concurrent.futures``)
or, given a scheduler's address, on an existing Dask distributed cluster whose workers can import
``rads_model``.  Both give the same results: a unit's run depends on nothing but the unit.
"""

from __future__ import annotations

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
from .ball_surface import stack
from .regimes import Thresholds, classify, wave_direction
from .scene import Scene
from .surface import SurfaceModel
from .wave_surface import PeriodSettings, WaveSurfaceError, is_rate_limited, surface_period, wave_sequence


class SweepError(RuntimeError):
    """A sweep that could not run where it was sent (a cluster out of reach); the message says why."""


@dataclass(frozen=True)
class SweepSettings:
    """One run per setting: ``duration_s`` of a ball started at rest at ``ball_start_m`` (default:
    the scene's), RK4 step ``dt_s``, samples every ``record_dt_s``; surfaces per ``period``; what the
    frame's edge does; the regime thresholds; at most ``max_tables`` surface periods per unit (each a
    few MB: see ``CentreSurface.nbytes``)."""

    duration_s: float = 10.0
    ball_start_m: Optional[tuple[float, float]] = None
    dt_s: float = 0.002
    record_dt_s: float = 0.02
    period: PeriodSettings = field(default_factory=PeriodSettings)
    edge: str = "leave"
    thresholds: Thresholds = field(default_factory=Thresholds)
    max_tables: int = 64

    def __post_init__(self):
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
    regime: str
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
    closure_mm: float  # how far the last period of surfaces was from repeating the one before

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


@threadpool_limits.wrap(limits=1)  # one BLAS thread: the units fill the cores, in this process or a worker
def run_unit(unit: SweepUnit) -> list[SettingResult]:
    """Every setting of one unit: surfaces, one batched ball integration, regimes (in the unit's order)."""
    scene, settings = unit.scene, unit.settings
    if scene.ball is None:
        raise WaveSurfaceError(f"scene {scene.name!r} has no ball: nothing to sweep")
    surface_model = SurfaceModel(scene, settings.period.fidelity)  # warm from one period to the next
    tables, periods, table_of, shared = [], [], {}, {}
    for amplitude, f in sorted({(a, f) for _, a, f in unit.settings_list}):
        sequence = wave_sequence(scene, unit.order, amplitude, f)
        if not is_rate_limited(scene, sequence) and amplitude in shared:
            table_of[amplitude, f] = shared[amplitude]
            continue
        period = surface_period(scene, sequence, settings.period, surface_model, tables[0].grid if tables else None)
        table_of[amplitude, f] = len(tables)
        if not period.rate_limited:
            shared[amplitude] = len(tables)
        tables.append(period.surface)
        periods.append(period)
    surface = stack(tables)
    del tables
    ball = BallParameters.from_scene(scene.ball, settings.edge)
    start = settings.ball_start_m or tuple(v * 1e-3 for v in scene.ball.initial_xy_mm)
    count = unit.count
    shifts = [phase_shift(scene, order, unit.order) for order, _, _ in unit.settings_list]
    if any(c is None for c in shifts):
        raise WaveSurfaceError(f"unit of order {unit.order} holds orders that are not its phase shifts")
    wave = Wave(np.array([f for _, _, f in unit.settings_list]), -np.array(shifts),
                np.array([table_of[a, f] for _, a, f in unit.settings_list]))
    state = start_at_rest(ball, surface, np.tile(start, (count, 1)), 0.0, wave)
    run = simulate_fixed(ball, surface, state, settings.duration_s, settings.dt_s, wave, settings.record_dt_s)
    left, flights = {}, {}
    for ball_index, t, _, to in run.events:
        if to >= LEFT:
            left.setdefault(ball_index, t)
        flights[ball_index] = flights.get(ball_index, 0) + (to == FLIGHT)
    layout = periods[0].centres_m.mean(axis=0)
    directions = {}
    results = []
    for i, (order, amplitude, f) in enumerate(unit.settings_list):
        period = periods[table_of[amplitude, f]]
        if order not in directions:
            directions[order] = direction_of(scene, order, layout)
        motion = classify(run.t, run.xy[:, i], directions[order], left.get(i, math.nan), settings.thresholds)
        results.append(SettingResult(tuple(order), amplitude, f, motion.regime, motion.mean_velocity,
                                     motion.displacement, motion.along_wave, motion.amplitude, motion.where,
                                     motion.left_at, period.rate_limited, period.infeasible_steps,
                                     flights.get(i, 0), period.net_periods, period.closure_mm))
    return results


def plan(scene: Scene, orders: Iterable[tuple[int, ...]], frequencies_hz: Iterable[float],
         amplitudes_deg: Iterable[float], settings: SweepSettings = SweepSettings()) -> list[SweepUnit]:
    """Units of work for a grid: the orders that are phase shifts of one another (012, 120 and 201
    with the 120 deg step: the same wave started a third of a period apart) share one order's
    surfaces and run in one batch, cut where its periods of surfaces (one per amplitude for the
    frequencies the servos follow, one per rate-limited setting) would exceed ``max_tables``."""
    if scene.ball is None:
        raise WaveSurfaceError(f"scene {scene.name!r} has no ball: nothing to sweep")
    frequencies = sorted(set(float(f) for f in frequencies_hz))
    amplitudes = sorted(set(float(a) for a in amplitudes_deg))
    classes: dict[tuple[int, ...], list[tuple[int, ...]]] = {}
    for order in map(tuple, orders):
        home = next((r for r in classes if phase_shift(scene, order, r) is not None), order)
        classes.setdefault(home, []).append(order)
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
