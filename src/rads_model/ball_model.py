"""The ball as the model node will run it: fed solved surfaces as they come, advanced to a time.

``ball_predictor(scene)`` is None for a scene without a ball (no ball model at all).  Each
``add_surface(t, centres)`` turns one solved surface (cell centres, as ``SurfaceModel.centres_m``
returns them) into the ball's centre surface once (the envelope is the costly part) and keeps those
from just before the ball's time on (at least four); the centre surface over time is the cubic
through them (linear through two).
``advance(t)`` integrates the ball up to t with the event-driven integrator (or the fixed step);
it cannot run past the latest surface; with ``record_dt`` it also keeps the samples of the way
(``samples``: times and centres).  ``anchor(t, xy, velocity)`` puts the ball where a measurement
saw it (on the skin, riding it), for a predictor corrected by tracking.  A surface that stops
changing (a static scene, a wave that stopped) is static: a ball at rest on it is not stepped at all.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from .ball import LEFT, REST_SPEED, ROLLING, STUCK, BallError, BallParameters, on_surface
from .ball_sim import BallState, Trajectory, Wave, settle, simulate_events, simulate_fixed, start_at_rest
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
        #: (times s (n,), centres m (n, 3)) of the last ``advance``: its end alone without ``record_dt``
        self.samples: tuple[np.ndarray, np.ndarray] = (np.empty(0), np.empty((0, 3)))

    @property
    def position(self) -> np.ndarray | None:
        """(x, y, z) of the ball's centre, m (None before the first surface)."""
        return None if self.state is None else self.state.y[:3, 0].copy()

    @property
    def mode(self) -> int | None:
        return None if self.state is None else int(self.state.mode[0])

    @property
    def on_frame(self) -> bool:
        """Whether the ball is still on the surface (False once it has left it)."""
        return self.state is not None and int(self.state.mode[0]) < LEFT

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

    def advance(self, t: float, record_dt: float | None = None) -> BallState:
        """Integrate the ball to time ``t`` (no later than the latest surface); with ``record_dt`` (s)
        keep samples every ``record_dt`` on the way, and the end, in ``samples``."""
        if self.state is None:
            raise BallError("no surface yet: add_surface first")
        latest = self._snapshots[-1][0]
        if t > latest + 1e-12:
            raise BallError(f"cannot advance to t = {t:.6f} s past the latest surface at {latest:.6f} s")
        duration = t - self.state.t
        if duration <= 0:
            self.samples = (np.empty(0), np.empty((0, 3)))
            return self.state
        surface = self._surface()
        every = duration if record_dt is None else min(record_dt, duration)
        run: Trajectory
        if self.integrator == "events":
            run = simulate_events(self.ball, surface, self.state, duration, rtol=self.rtol, atol=self.rtol * 1e-3,
                                  record_dt=every)
        else:
            run = simulate_fixed(self.ball, surface, self.state, duration, min(self.dt, duration), record_dt=every)
        self.steps += run.steps
        self.state = BallState(float(t), run.final.y, run.final.mode)
        later = run.t > run.t[0] + 1e-12  # the start is the previous end
        times, centres = np.append(run.t[later], t), np.vstack([run.y[later, :3, 0], run.final.y[:3, 0]])
        # a sample within a hundredth of a record step of the end is the end's: the two would be
        # stamped within a float's resolution of each other
        keep = np.append(times[:-1] < t - max(1e-9, 0.01 * every), True)
        self.samples = (times[keep], centres[keep])
        return self.state

    def anchor(self, t: float, xy, velocity_xy=(0.0, 0.0)) -> float:
        """Put the ball at ``xy`` (m) moving at ``velocity_xy`` (m/s) at the ball's time ``t`` (s, the
        time it was last advanced to): on the skin, riding it, rolling (at rest below ``REST_SPEED``).
        Returns how far (m, in the plane) the model's ball was from there.  A ball that has left the
        surface is put back on it; a position off the surface raises ``BallError``."""
        if self.state is None:
            raise BallError("no surface yet: add_surface first")
        if abs(t - self.state.t) > 1e-9:
            raise BallError(f"anchor at t = {t:.6f} s, but the ball is at t = {self.state.t:.6f} s")
        xy, velocity = np.asarray(xy, dtype=float).reshape(2), np.asarray(velocity_xy, dtype=float).reshape(2)
        if not (np.isfinite(xy).all() and np.isfinite(velocity).all()):
            raise BallError(f"anchor position and velocity must be finite, got {xy.tolist()}, {velocity.tolist()}")
        surface = self._surface()
        x_min, x_max, y_min, y_max = surface.grid.bounds
        if not (x_min <= xy[0] <= x_max and y_min <= xy[1] <= y_max):
            raise BallError(f"anchor ({xy[0] * 1e3:.1f}, {xy[1] * 1e3:.1f}) mm is off the surface")
        jump = float(np.hypot(*(self.state.y[:2, 0] - xy)))
        y = np.zeros((9, 1))
        y[:2, 0], y[3:5, 0] = xy, velocity
        moving = bool(np.hypot(*velocity) >= REST_SPEED)
        if not moving:
            y[3:5] = 0.0
        mode = np.array([ROLLING if moving else STUCK])
        wave = Wave.of(1)
        sp = surface.evaluate(y[0], y[1], t, wave.rate, wave.offset, wave.table)
        on_surface(y, sp, slice(None))
        self.state = settle(self.ball, surface, BallState(float(t), y, mode), wave, sp)[0]
        return jump


def ball_predictor(scene: Scene, **options) -> BallPredictor | None:
    """The scene's ball as a ``BallPredictor``, or None when the scene has no ball."""
    if scene.ball is None:
        return None
    start = tuple(v * 1e-3 for v in scene.ball.initial_xy_mm)
    return BallPredictor(BallParameters.from_scene(scene.ball), start_xy=start, **options)
