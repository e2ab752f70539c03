"""The ball under a servo schedule, headless: what the model node in plant mode computes, without ROS.

``simulate_schedule`` plays the scene's sequence (``rads_control.sequence.Schedule``, as the
sequencer sends it) to the simulated servos (``ServoPlant``, rate-limited) and the lattice
(``LatticeModel``) at the model rate, solves the surface (``SurfaceModel``) at the surface rate,
and rolls the scene's ball, placed at rest at its start at t = 0, over those surfaces with the
sweep's integrator (batched fixed-step RK4, cubic in time through all the surfaces).  The schedule
starts ``start_delay_s`` after the ball is placed (before it, if negative), as in a launched stack,
where the model node places the ball on its first surface and the sequencer starts a little
earlier or later.

``schedule_start`` finds when a recorded command stream started the schedule (its commands are
stamped when sent, some late), to run the headless schedule from the same moment.

This is the stack's run without its timing: the node solves surfaces on timer ticks that a loaded
machine delays and drops, and steps its ball with its own RK4 step on a cubic through the last
four surfaces; how far that moves the ball is what the stack consistency test measures.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rads_control.sequence import Schedule

from .ball import BallParameters
from .ball_sim import Trajectory, simulate_fixed, start_at_rest
from .ball_surface import DEFAULT_SPACING_M, CentreSurface, centre_node_data, skin_grid
from .kinematics import KinematicsError
from .lattice_model import LatticeModel
from .plant import ServoPlant
from .scene import Scene, Sequence
from .surface import AUTO, SurfaceModel, surface_level


class ScheduleRunError(ValueError):
    """A scene or setting a schedule run cannot be made for; the message says why."""


@dataclass(frozen=True)
class ScheduleRunSettings:
    """Times in seconds, rates in Hz; ``dt_s`` is the ball's RK4 step (the sweep's)."""

    duration_s: float = 10.0
    start_delay_s: float = 0.0
    model_rate_hz: float = 100.0
    surface_rate_hz: float = 10.0
    fidelity: str = AUTO
    dt_s: float = 0.002
    record_dt_s: float = 0.01
    spacing_m: float = DEFAULT_SPACING_M

    def __post_init__(self):
        for name in ("duration_s", "model_rate_hz", "surface_rate_hz", "dt_s", "record_dt_s", "spacing_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ScheduleRunError(f"{name} must be > 0, got {value}")
        if not math.isfinite(self.start_delay_s):
            raise ScheduleRunError(f"start_delay_s must be finite, got {self.start_delay_s}")
        ratio = self.model_rate_hz / self.surface_rate_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ScheduleRunError(f"the model rate {self.model_rate_hz:g} Hz must be a whole multiple of the "
                                   f"surface rate {self.surface_rate_hz:g} Hz")


@dataclass(frozen=True)
class ScheduleRun:
    """The surfaces' times (s) and cell centres (n, rows, cols, 3) m, and the ball's trajectory."""

    surface_times: np.ndarray
    centres_m: np.ndarray
    trajectory: Trajectory
    infeasible_steps: int


def _schedule(scene: Scene, sequence: Sequence | None) -> Schedule:
    sequence = sequence or scene.sequence
    if sequence is None:
        raise ScheduleRunError(f"scene {scene.name!r} has no sequence section (rows of servos to fire)")
    return Schedule(scene, sequence)


#: How far (s) from its first command's stamp ``schedule_start`` looks for the schedule's start.
START_SEARCH_S = 0.2


def schedule_start(scene: Scene, names, times_s: np.ndarray, positions: np.ndarray,
                   sequence: Sequence | None = None) -> float:
    """The time (s, on the commands' clock) the schedule started, fitted to recorded commands: the one
    that makes the schedule's targets closest (least squares) to the commands sent over the first
    period, searched from 10 ms after the first command's stamp to ``START_SEARCH_S`` before it."""
    schedule = _schedule(scene, sequence)
    times_s = np.asarray(times_s, dtype=float)
    if len(times_s) < 2:
        raise ScheduleRunError("need at least two commands to find the schedule's start")
    order = [list(names).index(name) for name in schedule.names]
    first = times_s <= times_s[0] + schedule.period_s
    sent = np.asarray(positions, dtype=float)[first][:, order]

    def misfit(start: float) -> float:
        return float(sum(np.sum((schedule.targets_array(t - start) - row) ** 2)
                         for t, row in zip(times_s[first], sent)))

    coarse = times_s[0] - np.arange(-0.01, START_SEARCH_S + 1e-9, 1e-3)  # 1 ms grid, then 0.05 ms around the best
    best = coarse[int(np.argmin([misfit(t) for t in coarse]))]
    fine = best + np.arange(-2e-3, 2e-3 + 1e-9, 5e-5)
    return float(fine[int(np.argmin([misfit(t) for t in fine]))])


def schedule_surfaces(scene: Scene, settings: ScheduleRunSettings, sequence: Sequence | None = None
                      ) -> tuple[np.ndarray, np.ndarray, int]:
    """(times s, cell centres (n, rows, cols, 3) m, infeasible kinematic steps) of the schedule's surfaces
    from t = 0 to the duration, one every surface period (the servos move from the schedule's start on,
    if that is earlier)."""
    schedule = _schedule(scene, sequence)
    delay = settings.start_delay_s
    plant, model = ServoPlant(scene), LatticeModel(scene)
    surface = SurfaceModel(scene, surface_level(scene, settings.fidelity))
    step_s = 1.0 / settings.model_rate_hz
    every = int(round(settings.model_rate_hz / settings.surface_rate_hz))
    stages = [a.name for a in scene.actuators if a.kind == "linear"]
    servos = [a.name for a in model.servos]
    times, centres, infeasible = [], [], 0
    steps = int(math.floor(settings.duration_s * settings.model_rate_hz + 1e-9))
    first = min(0, int(math.floor(delay * settings.model_rate_hz)))
    if first < 0:  # the net starts cold at the rest state, as the node's does (its shape then warm-starts on)
        surface.centres_m(model.cell_angles_rad, {name: plant.position(name) for name in stages})
    for k in range(first, steps + 1):
        t = k * step_s
        if k > first:  # the servos move toward the targets sent so far, then the lattice follows them
            plant.advance(step_s)
            try:
                model.command({name: plant.position(name) for name in servos})
            except KinematicsError:  # the lattice keeps its state, as the node does
                infeasible += 1
        if t >= delay - 1e-12:
            plant.set_targets(schedule.targets(t - delay))
        if k >= 0 and k % every == 0:
            times.append(t)
            centres.append(surface.centres_m(model.cell_angles_rad, {name: plant.position(name) for name in stages}))
    return np.array(times), np.stack(centres), infeasible


def simulate_schedule(scene: Scene, settings: ScheduleRunSettings = ScheduleRunSettings(),
                      sequence: Sequence | None = None) -> ScheduleRun:
    """The scene's ball under the schedule (the scene's sequence unless given); see the module docstring."""
    if scene.ball is None:
        raise ScheduleRunError(f"scene {scene.name!r} has no ball")
    times, centres, infeasible = schedule_surfaces(scene, settings, sequence)
    return ScheduleRun(times, centres, ball_on_surfaces(scene, times, centres, settings), infeasible)


def ball_on_surfaces(scene: Scene, times: np.ndarray, centres_m: np.ndarray,
                     settings: ScheduleRunSettings = ScheduleRunSettings()) -> Trajectory:
    """The scene's ball, placed at rest at its start at ``times[0]``, on these surfaces (cell centres
    (n, rows, cols, 3) m at ``times`` s, cubic in time through all of them) up to ``times[-1]``:
    the sweep's integrator (batched fixed-step RK4 at ``settings.dt_s``)."""
    if scene.ball is None:
        raise ScheduleRunError(f"scene {scene.name!r} has no ball")
    radius = scene.ball.radius_m
    grid = skin_grid(centres_m[0], settings.spacing_m)
    data = np.stack([centre_node_data(c, grid, radius) for c in centres_m])
    surface = CentreSurface.from_node_data(grid, np.asarray(times, dtype=float), data, radius)
    ball = BallParameters.from_scene(scene.ball)
    start = start_at_rest(ball, surface, [tuple(v * 1e-3 for v in scene.ball.initial_xy_mm)], float(times[0]))
    return simulate_fixed(ball, surface, start, float(times[-1] - times[0]), settings.dt_s,
                          record_dt=settings.record_dt_s)
