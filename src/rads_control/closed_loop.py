"""The positioner in closed loop with the ROS-free bench: what the stack does in simulation, headless.

``HeadlessBench`` is the model node's plant without ROS, stepped on simulated time: the
sequencer's schedule (or the last command, held: the stop) drives the rate-limited servos (``ServoPlant``) at ``rate_hz``,
the lattice follows (``LatticeModel``), the skin is solved at ``surface_rate_hz``
(``SurfaceModel``) and the ball rolls on it (``BallPredictor``), as in ``rads_model.node``.
``run_closed_loop`` feeds the ball's position to a ``Positioner`` after every surface (the fix a
tracker would give, optionally with Gaussian noise), runs what it decides, and moves on to the
next target once the ball has been held within tolerance for ``hold_s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

from rads_model.ball_model import ball_predictor
from rads_model.hold_sites import Pose
from rads_model.kinematics import KinematicsError
from rads_model.lattice_model import LatticeModel
from rads_model.plant import ServoPlant
from rads_model.scene import Scene
from rads_model.surface import SurfaceModel

from .positioning import REACHED, Positioner, Setting
from .sequence import Schedule, travelling_wave


class HeadlessBench:
    """The simulated bench stepped on simulated time (see the module docstring); SI units."""

    def __init__(self, scene: Scene, fidelity: str = "net_coarse", rate_hz: float = 100.0,
                 surface_rate_hz: float = 10.0, ball_start_m: Optional[tuple[float, float]] = None,
                 integrator: str = "fixed"):
        if scene.ball is None or scene.sequence is None:
            raise ValueError(f"scene {scene.name!r}: the bench needs a ball and a sequence section")
        self.scene = scene
        self.dt = 1.0 / rate_hz
        self.steps_per_surface = max(1, int(round(rate_hz / surface_rate_hz)))
        self.plant = ServoPlant(scene)
        self.model = LatticeModel(scene)
        self.surface = SurfaceModel(scene, fidelity)
        self.ball = ball_predictor(scene, integrator=integrator)
        if ball_start_m is not None:
            self.ball._start_xy = tuple(float(v) for v in ball_start_m)
        self.schedule: Optional[Schedule] = None
        self._t0 = 0.0
        self.t = 0.0
        self._steps = 0
        self.infeasible = 0
        self._surface_tick()

    def run(self, setting: Optional[Setting | Pose]) -> None:
        """Run ``setting`` from now on (None: stop, holding the last command; a hold site: its pose); the
        same setting again keeps its schedule going."""
        if isinstance(setting, Pose):
            self.schedule = None
            self.plant.set_targets(setting.targets_rad())
        elif setting is None:
            self.schedule = None
        elif self.schedule is None or self._setting != setting:
            self.schedule, self._t0 = travelling_wave(self.scene, setting.order, setting.frequency_hz, setting.amplitude_deg), self.t
        self._setting = setting

    def advance_surface(self) -> np.ndarray:
        """Step the servos and lattice up to the next surface, solve it, roll the ball; its centre (m)."""
        for _ in range(self.steps_per_surface):
            if self.schedule is not None:
                self.plant.set_targets(dict(zip(self.schedule.names, self.schedule.targets_array(self.t - self._t0))))
            self.plant.advance(self.dt)
            self.t += self.dt
            self._steps += 1
            try:
                self.model.command({s.name: self.plant.position(s.name) for s in self.model.servos})
            except KinematicsError:  # the lattice keeps its state, as the node does
                self.infeasible += 1
        return self._surface_tick()

    def _surface_tick(self) -> np.ndarray:
        stages = {a.name: self.plant.position(a.name) for a in self.scene.actuators if a.kind == "linear"}
        self.centres = self.surface.centres_m(self.model.cell_angles_rad, stages)
        self.ball.add_surface(self.t, self.centres)
        self.ball.advance(self.t)
        return self.ball.position

    @property
    def on_surface(self) -> bool:
        return self.ball.mode < 4  # rads_model.ball.LEFT


@dataclass
class LoopTrace:
    """What a closed-loop run did: per fix t (n,) s, ball xy (n, 2) m, status, setting text, target index."""

    t: list = field(default_factory=list)
    xy: list = field(default_factory=list)
    status: list = field(default_factory=list)
    setting: list = field(default_factory=list)
    target: list = field(default_factory=list)
    reached_at: list = field(default_factory=list)  # (target index, t s, distance m)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self.t), np.array(self.xy)


def run_closed_loop(bench: HeadlessBench, positioner: Positioner, targets_m: Sequence[tuple[float, float]],
                    timeout_s: float, hold_s: float = 1.0, noise_m: float = 0.0,
                    rng: Optional[np.random.Generator] = None) -> LoopTrace:
    """Drive the ball to each target in turn (see the module docstring); stops after the last target's
    hold, after ``timeout_s`` of simulated time, or when the ball leaves the surface."""
    rng = rng or np.random.default_rng(0)
    trace = LoopTrace()
    index, held_since = 0, math.nan
    positioner.set_target(bench.t, targets_m[0])
    xy = bench.ball.position[:2]
    end = bench.t + timeout_s
    while bench.t < end and bench.on_surface:
        positioner.fix(bench.t, xy + (rng.normal(0.0, noise_m, 2) if noise_m else 0.0))
        decision = positioner.update(bench.t)
        trace.t.append(bench.t), trace.xy.append(xy.copy()), trace.status.append(decision.status)
        trace.setting.append(str(decision.setting) if decision.setting else "stop"), trace.target.append(index)
        if decision.status == REACHED:
            if math.isnan(held_since):
                held_since = bench.t
                trace.reached_at.append((index, bench.t, positioner.distance))
            elif bench.t - held_since >= hold_s:
                index += 1
                if index == len(targets_m):
                    break
                positioner.set_target(bench.t, targets_m[index])
                held_since = math.nan
                continue
        else:
            held_since = math.nan
        bench.run(decision.setting)
        xy = bench.advance_surface()[:2]
    return trace
