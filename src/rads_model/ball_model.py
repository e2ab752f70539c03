"""The ball as the model node will run it: fed solved surfaces as they come, advanced to a time.

``ball_predictor(scene)`` is None for a scene without a ball (no ball model at all).  Each
``add_surface(t, centres)`` turns one solved surface (cell centres, as ``SurfaceModel.centres_m``
returns them) into the ball's centre surface once (the envelope is the costly part) and keeps those
from just before the ball's time on (at least four); the centre surface over time is the cubic
through them (linear through two).
``advance(t)`` integrates the ball up to t with the event-driven integrator (or the fixed step);
it cannot run past the latest surface.  A surface that stops changing (a static scene, a wave that
stopped) is static: a ball at rest on it is not stepped at all.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from .ball import BallError, BallParameters
from .ball_sim import BallState, Trajectory, simulate_events, simulate_fixed, start_at_rest
from .ball_surface import DEFAULT_SPACING_M, CentreSurface, Grid, centre_node_data, skin_grid
from .scene import Scene

#: Surfaces kept for the time interpolation (cubic through four).
KEPT = 4
#: Height changes below this (m) between consecutive surfaces count as no change.
UNCHANGED_M = 1e-9


class BallPredictor:
    """One ball on a stream of surfaces (see the module docstring)."""

    def __init__(self, ball: BallParameters, spacing: float = DEFAULT_SPACING_M, start_xy=None,
                 integrator: str = "events", dt: float = 0.002, rtol: float = 1e-6):
        if integrator not in ("events", "fixed"):
            raise BallError(f"integrator must be events or fixed, got {integrator!r}")
        self.ball, self.spacing, self.integrator, self.dt, self.rtol = ball, spacing, integrator, dt, rtol
        self._start_xy = None if start_xy is None else tuple(float(v) for v in start_xy)
        self._snapshots: deque = deque()
        self._grid: Grid | None = None
        self.state: BallState | None = None
        self.steps = 0

    @property
    def position(self) -> np.ndarray | None:
        """(x, y, z) of the ball's centre, m (None before the first surface)."""
        return None if self.state is None else self.state.y[:3, 0].copy()

    @property
    def mode(self) -> int | None:
        return None if self.state is None else int(self.state.mode[0])

    def add_surface(self, t: float, centres_m: np.ndarray) -> None:
        """A solved surface at time ``t`` (s, increasing)."""
        if self._snapshots and not t > self._snapshots[-1][0]:
            raise BallError(f"surface times must increase: {t} after {self._snapshots[-1][0]}")
        if self._grid is None:
            self._grid = skin_grid(centres_m, self.spacing)
        data = centre_node_data(centres_m, self._grid, self.ball.radius)
        if self._snapshots and np.abs(data[0] - self._snapshots[-1][1][0]).max() < UNCHANGED_M:
            data = self._snapshots[-1][1]  # the same surface again
        self._snapshots.append((float(t), data))
        if self.state is not None:  # keep what spans the ball's time, and at least KEPT surfaces
            while len(self._snapshots) > KEPT and self._snapshots[1][0] <= self.state.t:
                self._snapshots.popleft()
        if self.state is None:
            surface = self._surface()
            x_min, x_max, y_min, y_max = surface.grid.bounds
            start = self._start_xy or ((x_min + x_max) / 2, (y_min + y_max) / 2)
            self.state = start_at_rest(self.ball, surface, [start], float(t))

    def _surface(self) -> CentreSurface:
        times = [t for t, _ in self._snapshots]
        data = [d for _, d in self._snapshots]
        if all(d is data[0] for d in data):  # nothing moved: one static surface
            return CentreSurface.from_node_data(self._grid, [times[0]], np.stack(data[:1]), self.ball.radius)
        return CentreSurface.from_node_data(self._grid, times, np.stack(data), self.ball.radius)

    def advance(self, t: float) -> BallState:
        """Integrate the ball to time ``t`` (no later than the latest surface)."""
        if self.state is None:
            raise BallError("no surface yet: add_surface first")
        latest = self._snapshots[-1][0]
        if t > latest + 1e-12:
            raise BallError(f"cannot advance to t = {t:.6f} s past the latest surface at {latest:.6f} s")
        duration = t - self.state.t
        if duration <= 0:
            return self.state
        surface = self._surface()
        run: Trajectory
        if self.integrator == "events":
            run = simulate_events(self.ball, surface, self.state, duration, rtol=self.rtol, atol=self.rtol * 1e-3,
                                  record_dt=duration)
        else:
            run = simulate_fixed(self.ball, surface, self.state, duration, min(self.dt, duration),
                                 record_dt=duration)
        self.steps += run.steps
        self.state = BallState(float(t), run.final.y, run.final.mode)
        return self.state


def ball_predictor(scene: Scene, **options) -> BallPredictor | None:
    """The scene's ball as a ``BallPredictor``, or None when the scene has no ball."""
    if scene.ball is None:
        return None
    start = tuple(v * 1e-3 for v in scene.ball.initial_xy_mm)
    return BallPredictor(BallParameters.from_scene(scene.ball), start_xy=start, **options)
