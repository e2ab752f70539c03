"""The simulated bench's plant on simulated time, step by step (ROS-free): servos, lattice, surfaces, ball.

``PlantSimulation`` is what the model node runs in plant mode on its own clock
(``rads_model.sim_clock``), and what ``simulate_commands`` runs headless: one physics, two drivers.
Step k is at time k / ``model_rate_hz`` (a whole number of nanoseconds).  Each step after the first moves the servos toward their
targets for one period (``ServoPlant``), the lattice follows them (``LatticeModel``); every
``model_rate_hz / surface_rate_hz`` steps, from step 0 on, the skin is solved (``SurfaceModel``,
warm from the previous solve; the first at the rest state) and the ball (placed at rest at the
scene's start on the first surface) rolls to that time on the cubic through the last surfaces,
with samples every ``ball_record_dt_s``.  Targets set after step k move the servos from step k + 1
on: in the stack, the sequencer's command for clock time T is taken before the step after T.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Mapping, Optional

import numpy as np

from .ball import MODE_NAMES, BallError
from .ball_model import ball_predictor
from .kinematics import KinematicsError
from .lattice_model import LatticeModel
from .net_solver import NetSolverError
from .plant import ServoPlant
from .scene import Scene
from .surface import SurfaceModel

#: The ball's fixed RK4 step (s): on the bench's wave 5 ms stays within 0.06 mm of 2 ms steps at
#: 55 % of their cost (benchmarks/bench_ball_stack.py).
BALL_DT_S = 0.005


class PlantSimulationError(ValueError):
    """Rates a plant simulation cannot run with; the message says which."""


@dataclass(frozen=True)
class Surface:
    """One solved skin: cell centres (rows, cols, 3) m, cell angles (rows, cols) rad, dilation."""

    centres_m: np.ndarray
    angles_rad: np.ndarray
    dilation: np.ndarray


@dataclass(frozen=True)
class StepOutput:
    """What one step produced: its time (s), the servo state, the surface (None between solves or when
    the solve failed) and the ball samples rolled on it (times s (n,), centres m (n, 3); none when no
    surface was solved or the ball has left)."""

    time_s: float
    positions: np.ndarray
    velocities: np.ndarray
    surface: Optional[Surface]
    ball_times_s: np.ndarray
    ball_centres_m: np.ndarray


class PlantSimulation:
    """See the module docstring.  ``solve`` replaces the in-process surface solve (angles, stages) ->
    centres, e.g. a worker process's; ``warn`` gets a message for each step the model could not take."""

    def __init__(self, scene: Scene, fidelity: str, model_rate_hz: float = 100.0, surface_rate_hz: float = 10.0,
                 ball_dt_s: float = BALL_DT_S, ball_record_dt_s: float = 0.01,
                 solve: Callable | None = None, warn: Callable[[str], None] = lambda _message: None):
        for name, value in (("model_rate_hz", model_rate_hz), ("surface_rate_hz", surface_rate_hz),
                            ("ball_dt_s", ball_dt_s), ("ball_record_dt_s", ball_record_dt_s)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise PlantSimulationError(f"{name} must be a number > 0, got {value!r}")
        ratio = model_rate_hz / surface_rate_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise PlantSimulationError(f"the model rate {model_rate_hz:g} Hz must be a whole multiple of the surface "
                                       f"rate {surface_rate_hz:g} Hz")
        self.scene = scene
        self.step_ns = int(round(1e9 / model_rate_hz))
        self.step_s = self.step_ns * 1e-9
        self.surface_every = int(round(ratio))
        self.ball_record_dt_s = ball_record_dt_s
        self.plant = ServoPlant(scene)
        self.model = LatticeModel(scene)
        self.surface_model = SurfaceModel(scene, fidelity)
        self._solve = solve or self.surface_model.centres_m
        self.ball = ball_predictor(scene, integrator="fixed", dt=ball_dt_s)
        self._warn = warn
        self.k = -1
        self.infeasible = self.unsolved = self.ball_failures = 0
        self.ball_left_at_s: float | None = None

    @property
    def names(self) -> tuple[str, ...]:
        return self.plant.names

    def set_targets(self, command: Mapping[str, float]) -> None:
        """Validated targets (rad or m) for named joints; they act from the next step on."""
        self.plant.set_targets(command)

    def step(self) -> StepOutput:
        self.k += 1
        t = self.k * self.step_ns * 1e-9  # as the clock's nanoseconds give it to every node
        if self.k > 0:
            self.plant.advance(self.step_s)
            try:
                self.model.command({a.name: self.plant.position(a.name) for a in self.model.servos})
            except KinematicsError as error:  # the lattice keeps its state
                self.infeasible += 1
                self._warn(f"lattice cannot follow the servos ({self.infeasible} steps): {error}")
        surface, times, centres = None, np.empty(0), np.empty((0, 3))
        if self.k % self.surface_every == 0:
            surface = self._surface()
            if surface is not None and self.ball is not None:
                times, centres = self._roll(t, surface.centres_m)
        return StepOutput(t, self.plant.positions.copy(), self.plant.velocities.copy(), surface, times, centres)

    def _surface(self) -> Optional[Surface]:
        stages = {a.name: self.plant.position(a.name) for a in self.scene.actuators if a.kind == "linear"}
        angles = self.model.cell_angles_rad.copy()
        try:
            centres = np.asarray(self._solve(angles, stages))
        except NetSolverError as error:
            self.unsolved += 1
            self._warn(f"surface not solved ({self.unsolved} times), not published: {error}")
            return None
        return Surface(centres, angles, self.model.dilation())

    def _roll(self, t: float, centres_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Feed the ball this surface and roll it there: the samples of its way (none once it has left)."""
        if self.ball_left_at_s is not None:
            return np.empty(0), np.empty((0, 3))
        placed = self.ball.state is None
        try:
            self.ball.add_surface(t, centres_m)
            self.ball.advance(t, self.ball_record_dt_s)
        except BallError as error:
            self.ball_failures += 1
            self._warn(f"ball not advanced ({self.ball_failures} times): {error}")
            return np.empty(0), np.empty((0, 3))
        if not self.ball.on_frame:
            self.ball_left_at_s = t
            self._warn(f"the ball is {MODE_NAMES[self.ball.mode]} at t = {t:.2f} s")
            return np.empty(0), np.empty((0, 3))
        if placed:
            return np.array([t]), self.ball.position.reshape(1, 3)
        return self.ball.samples


def simulate_commands(scene: Scene, fidelity: str, duration_s: float, targets: Callable[[float], Mapping],
                      **options) -> tuple[PlantSimulation, list[StepOutput]]:
    """Headless: the plant from t = 0 to ``duration_s`` with ``targets(t)`` (name -> rad or m) commanded
    at every step's time t, as the sequencer commands it on each clock time in lockstep."""
    simulation = PlantSimulation(scene, fidelity, **options)
    steps = int(math.floor(duration_s / simulation.step_s + 1e-9))
    outputs = []
    for _ in range(steps + 1):
        out = simulation.step()
        outputs.append(out)
        simulation.set_targets(targets(out.time_s))
    return simulation, outputs
