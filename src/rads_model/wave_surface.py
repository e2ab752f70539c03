"""One period of surfaces under a periodic row schedule, for the ball to roll on at any frequency.

The lattice and its net are quasi-static: the surface at a moment depends on the servo angles and
the lattice's history, not on how fast they got there.  Under a periodic schedule the history
settles (the play operator after a period, the net's warm-started shape after a few), and from
then on the surface is a function of the wave's phase alone.  So one period of surfaces at N
phases serves every frequency whose servo motion has the same shape: time maps to phase as
u = f t.  The servos' rate limit (``max_speed_deg_s``) is the exception: where the commanded
sine is faster than the servo can follow (2 pi f A > max speed), the servo motion flattens into a
frequency-dependent ramp, and that frequency gets its own period of surfaces.

``servo_waveform`` gives the steady servo angles over one period (the plant's rate limiter run to
its periodic state), ``surface_period`` the surfaces: the kinematic model driven through the
waveform (sub-sampled between phases) until its history settles, then the net, started cold, at
each phase until the first phase of the next period repeats the first phase of the period m
back within ``closure_mm`` (the net solves are deterministic from their warm start, so the rest
repeats too).  m = 1 is the common case; a net that snaps between two shapes on alternate periods
repeats with m = 2, and its surfaces are a cycle of two periods.  A net that does not repeat within
``max_net_periods`` is not periodic: its surfaces are the transient as solved, for as long as the
run needs.  Starting every setting's net cold (the flat layout at the settled play operator's
state) is the rule that makes a setting's surfaces its own, whatever was built before it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from threadpoolctl import threadpool_limits

from rads_control.sequence import Schedule

from .ball_surface import DEFAULT_SPACING_M, CentreSurface, Grid, centre_node_data, skin_grid
from .kinematics import KinematicsError
from .lattice_model import LatticeModel
from .net_solver import NetSolverError
from .scene import Scene, Sequence
from .surface import FIDELITIES, SurfaceModel


class WaveSurfaceError(ValueError):
    """A schedule or setting the wave surfaces cannot be built for; the message says why."""


@dataclass(frozen=True)
class PeriodSettings:
    """How one period of surfaces is built: phases per period, the net level, the centre-surface grid,
    kinematic sub-steps per phase, and when the net's history counts as settled: a period (or a
    cycle of up to ``max_cycle`` periods) repeats within ``closure_mm`` within ``max_net_periods``."""

    phases: int = 32
    fidelity: str = "net_coarse"
    spacing_m: float = DEFAULT_SPACING_M
    substeps: int = 4
    kinematic_periods: int = 2
    max_net_periods: int = 12
    max_cycle: int = 4
    closure_mm: float = 0.01
    time_interpolation: str = "cubic"

    def __post_init__(self):
        if self.phases < 4:
            raise WaveSurfaceError(f"phases must be >= 4, got {self.phases}")
        if self.fidelity not in FIDELITIES:
            raise WaveSurfaceError(f"fidelity must be one of {FIDELITIES}, got {self.fidelity!r}")
        if not (self.substeps >= 1 and self.kinematic_periods >= 1 and self.max_net_periods >= 1
                and self.max_cycle >= 1):
            raise WaveSurfaceError("substeps, kinematic_periods, max_net_periods and max_cycle must be >= 1")
        if not (math.isfinite(self.closure_mm) and self.closure_mm > 0):
            raise WaveSurfaceError(f"closure_mm must be > 0, got {self.closure_mm}")


@dataclass(frozen=True)
class WavePeriod:
    """The surfaces of a wave, and how they were obtained.

    Periodic (``cycle_periods`` >= 1): one cycle of the net's settled response, over knots in [0, 1)
    that span ``cycle_periods`` wave periods (a net that snaps between two shapes on alternate
    periods has a cycle of 2).  Not periodic (``cycle_periods`` = 0, the net did not repeat within
    ``max_net_periods``): the transient as solved, knots in wave periods from the first net period.
    """

    surface: CentreSurface
    centres_m: np.ndarray  # (knots, rows, cols, 3) cell centres
    rate_limited: bool
    net_periods: int  # periods of net solves
    cycle_periods: int  # wave periods per cycle of the surfaces; 0: not periodic
    closure_mm: float  # largest height change at the start of the cycle between its two passes (best m)
    infeasible_steps: int  # kinematic steps the lattice could not follow (kept its state, as the node does)
    unsolved: int  # net solves that failed (the previous surface kept)
    solves: int


def wave_sequence(scene: Scene, order: tuple[int, ...], amplitude_deg: float, frequency_hz: float) -> Sequence:
    """The scene's sequence as a travelling wave with this row order, amplitude and frequency."""
    if scene.sequence is None:
        raise WaveSurfaceError(f"scene {scene.name!r} has no sequence section (rows of servos to fire)")
    return dataclasses.replace(scene.sequence, pattern="travelling_forward", order=tuple(order),
                               amplitude_deg=float(amplitude_deg), frequency_hz=float(frequency_hz), cycles=0)


#: Rate-limiter steps per waveform sample, and the most periods it may take to settle.
LIMITER_STEPS = 10
MAX_LIMITER_PERIODS = 50


def _speeds(scene: Scene, names) -> np.ndarray:
    return np.array([scene.max_speed_si(scene.actuator(name)) for name in names])


def _commanded(schedule: Schedule, samples: int) -> np.ndarray:
    """(samples, actuators) commanded targets at phases k / samples of a period once every row runs
    (the schedule starts each row after its lag: the first periods are a start-up)."""
    sequence = schedule.sequence
    lags_deg = sequence.phase_offsets_deg or (sequence.phase_step_deg * (len(sequence.rows) - 1),)
    settled = 1 + math.ceil(max(max(lags_deg), 0.0) / 360.0)
    period = 1.0 / sequence.frequency_hz
    return np.array([schedule.targets_array(period * (settled + k / samples)) for k in range(samples)])


def is_rate_limited(scene: Scene, sequence: Sequence, samples: int = 400) -> bool:
    """Whether some actuator cannot follow its commanded motion: the steepest step between
    ``samples`` phases of a period is faster than its max speed (2 pi f A > max speed for a sine)."""
    schedule = Schedule(scene, sequence)
    targets = _commanded(schedule, samples)
    rate = np.abs(np.diff(np.vstack([targets, targets[:1]]), axis=0)).max(axis=0) * samples * sequence.frequency_hz
    return bool((rate > _speeds(scene, schedule.names) * (1 + 1e-9)).any())


def servo_waveform(scene: Scene, sequence: Sequence, samples: int) -> tuple[tuple[str, ...], np.ndarray]:
    """Actuator names and their steady positions (samples, actuators) at phases k / samples of one
    period: the commanded targets, or where a rate limit binds, the plant's rate limiter (servos
    move toward their target at their max speed) run until it is periodic."""
    if sequence.hold_s:
        raise WaveSurfaceError("hold_s > 0: the wave is not periodic in its frequency alone")
    schedule = Schedule(scene, sequence)
    if not is_rate_limited(scene, sequence):
        return tuple(schedule.names), _commanded(schedule, samples)
    targets = _commanded(schedule, samples * LIMITER_STEPS)
    step = _speeds(scene, schedule.names) / (sequence.frequency_hz * samples * LIMITER_STEPS)
    position = targets[0].copy()
    out = np.empty((samples, len(position)))
    for _ in range(MAX_LIMITER_PERIODS):  # until a period ends where it started: the periodic state
        start = position.copy()
        for k in range(samples * LIMITER_STEPS):
            if k % LIMITER_STEPS == 0:
                out[k // LIMITER_STEPS] = position
            position = position + np.clip(targets[(k + 1) % len(targets)] - position, -step, step)
        if np.abs(position - start).max() <= 1e-12:
            break
    return tuple(schedule.names), out


@threadpool_limits.wrap(limits=1)  # small banded solves: BLAS threads only wait on each other (badly on a busy machine)
def surface_period(scene: Scene, sequence: Sequence, settings: PeriodSettings = PeriodSettings(),
                   surface_model: SurfaceModel | None = None, grid: Grid | None = None,
                   cover_periods: int = 1) -> WavePeriod:
    """One settled cycle of surfaces at ``settings.phases`` phases per period; see the module docstring.

    The net starts cold (``surface_model`` None: the rule of the sweep, so a setting's surfaces do not
    depend on what was built before) or warm from ``surface_model`` (same scene and fidelity),
    which is left at the last solve.  A net that does not repeat is solved on to cover
    ``cover_periods`` wave periods after ``max_net_periods``.
    """
    if scene.ball is None:
        raise WaveSurfaceError(f"scene {scene.name!r} has no ball")
    n, sub = settings.phases, settings.substeps
    names, wave = servo_waveform(scene, sequence, n * sub)
    expanding = [i for i, name in enumerate(names) if scene.actuator(name).kind == "expanding"]
    linear = [i for i, name in enumerate(names) if scene.actuator(name).kind == "linear"]
    model = LatticeModel(scene)
    infeasible = 0
    stages: dict = {}

    def drive(index: int) -> None:
        nonlocal infeasible
        row = wave[index % (n * sub)]
        stages.update({names[i]: row[i] for i in linear})
        try:
            model.command({names[i]: row[i] for i in expanding})
        except KinematicsError:  # the lattice cannot take this step: it keeps its state (as the node does)
            infeasible += 1

    for k in range(settings.kinematic_periods * n * sub):
        drive(k + 1)
    if surface_model is None:
        surface_model = SurfaceModel(scene, settings.fidelity)
    elif surface_model.fidelity != settings.fidelity or surface_model.scene is not scene:
        raise WaveSurfaceError("the surface model to warm-start from belongs to another scene or level")
    unsolved = solves = 0
    last = ahead = None

    def solve(phase: int) -> np.ndarray:
        nonlocal unsolved, solves, last
        for k in range(sub):
            drive(phase * sub + k + 1)
        solves += 1
        try:
            last = surface_model.centres_m(model.cell_angles_rad, stages)
        except NetSolverError as error:  # keep the last surface, as the node does; none yet: give up
            unsolved += 1
            if last is None:
                raise WaveSurfaceError(f"the net did not solve at the first phase: {error}") from None
        return last

    history: list[np.ndarray] = []  # the net's periods, each (phases, rows, cols, 3)
    cycle = 0
    closure = math.inf
    while cycle == 0 and (len(history) < settings.max_net_periods or len(history) <= cover_periods):
        centres = np.empty((n,) + (scene.lattice.rows, scene.lattice.cols, 3))
        start = 1 if ahead is not None else 0
        if ahead is not None:
            centres[0] = ahead
        for phase in range(start, n):
            centres[phase] = solve(phase)
        history.append(centres)
        # the net's history has closed when the next period starts as the one m periods back did
        # (the solves are deterministic from a warm start): one solve checks every m
        ahead = solve(0)
        if len(history) > settings.max_net_periods:
            continue  # not periodic: solving on to cover the run
        gaps = [float(np.abs(ahead[..., 2] - history[-m][0][..., 2]).max() * 1e3)
                for m in range(1, min(settings.max_cycle, len(history)) + 1)]
        closure = min(gaps)
        if closure <= settings.closure_mm:  # one period if it closes, else the m that repeats best
            cycle = gaps.index(closure) + 1 if gaps[0] > settings.closure_mm else 1
    if cycle:
        # solve(k) leaves the servos at phase (k + 1) / n: shift so index k is phase k / n
        centres = np.roll(np.concatenate(history[-cycle:]), 1, axis=0)
        knots = np.arange(n * cycle) / (n * cycle)
    else:  # the transient as it was solved, from the first net period on: index k is phase (k + 1) / n
        centres = np.concatenate(history)
        knots = (np.arange(len(centres)) + 1.0) / n
    grid = grid or skin_grid(centres.mean(axis=0), settings.spacing_m)
    data = np.empty((len(centres), 4, grid.ny + 1, grid.nx + 1))
    for k, snapshot in enumerate(centres):
        data[k] = centre_node_data(snapshot, grid, scene.ball.radius_m)
    surface = CentreSurface.from_node_data(grid, knots, data, scene.ball.radius_m, periodic=bool(cycle),
                                           time_interpolation=settings.time_interpolation)
    return WavePeriod(surface, centres, is_rate_limited(scene, sequence), len(history), cycle, closure,
                      infeasible, unsolved, solves)
