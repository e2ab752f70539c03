"""Integrating balls on a centre surface: an event-driven integrator and a batched fixed-step one.

Both integrate the same mechanics (``rads_model.ball.dynamics``) and make the same mode changes
(``settle``): the frame's edge, landing, loss of contact, a rolling ball coming to rest where
stiction can hold it (elsewhere it rolls on through its turning point: a ball rolling up a slope
and back),
slipping where rolling would need more friction than mu_s N, gripping again when the slip ends.

- ``simulate_events``: one ball, ``scipy.integrate.solve_ivp`` between mode changes, each located
  by a terminal event function, so every change happens at its own time.  The reference, and
  the predictor's integrator.
- ``simulate_fixed``: a batch of balls (each on its own table and wave of a stacked surface), RK4
  with a fixed step; mode changes are tested after every step, so each happens up to one step
  late.  What the sweeps use: one vectorized step advances every ball of the batch.

On a static surface a ball that is at rest stays at rest: the integration stops once every ball
rests (and does not start when they start at rest).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from scipy.integrate import solve_ivp

from .ball import (AT_FRAME, FLIGHT, LEFT, MODE_NAMES, REST_SPEED, ROLLING, SLIP_SPEED, SLIPPING, STUCK, BallError,
                   BallParameters, dynamics, land, on_surface, roll_spin)
from .ball_surface import CentreSurface, SurfacePoint


#: How far (m) a ball in flight may enter the skin before it counts as landed (a flight that starts
#: on the skin must not land at once).
LANDING_DEPTH = 1e-9


class BallState(NamedTuple):
    """A batch of B balls at time t: y (9, B) rows x, y, z, v_x, v_y, v_z, w_x, w_y, w_z; modes (B,)."""

    t: float
    y: np.ndarray
    mode: np.ndarray

    @property
    def count(self) -> int:
        return self.y.shape[1]


@dataclass(frozen=True)
class Wave:
    """How each ball's time maps onto its surface: u = rate t + offset, on table ``table``."""

    rate: np.ndarray
    offset: np.ndarray
    table: np.ndarray

    @classmethod
    def of(cls, count: int, rate=1.0, offset=0.0, table=0) -> "Wave":
        shape = (count,)
        return cls(np.broadcast_to(np.asarray(rate, dtype=float), shape).copy(),
                   np.broadcast_to(np.asarray(offset, dtype=float), shape).copy(),
                   np.broadcast_to(np.asarray(table, dtype=np.intp), shape).copy())


    def pick(self, index) -> "Wave":
        return Wave(self.rate[index], self.offset[index], self.table[index])


@dataclass
class Trajectory:
    """Samples of B balls: t (n,), y (n, 9, B), mode (n, B); mode changes (ball, t, from, to)."""

    t: np.ndarray
    y: np.ndarray
    mode: np.ndarray
    final: BallState
    events: list = field(default_factory=list)
    steps: int = 0

    @property
    def xy(self) -> np.ndarray:
        """(n, B, 2) centre positions in the plane."""
        return np.moveaxis(self.y[:, :2], 1, 2)


def _surface_at(surface: CentreSurface, y: np.ndarray, t, wave: Wave) -> SurfacePoint:
    return surface.evaluate(y[0], y[1], t, wave.rate, wave.offset, wave.table)


def start_at_rest(p: BallParameters, surface: CentreSurface, xy, t0: float = 0.0,
                  wave: Wave | None = None) -> BallState:
    """Balls placed at rest on the skin at (x, y) (B, 2) m, riding it; released at once if they cannot rest."""
    xy = np.atleast_2d(np.asarray(xy, dtype=float))
    if xy.ndim != 2 or xy.shape[1] != 2 or not np.isfinite(xy).all():
        raise BallError(f"start positions must be finite (x, y) pairs, got {np.asarray(xy).tolist()}")
    wave = wave or Wave.of(len(xy))
    x_min, x_max, y_min, y_max = surface.grid.bounds
    outside = (xy[:, 0] < x_min) | (xy[:, 0] > x_max) | (xy[:, 1] < y_min) | (xy[:, 1] > y_max)
    if outside.any():
        bad = xy[outside][0]
        raise BallError(f"start position ({bad[0] * 1e3:.1f}, {bad[1] * 1e3:.1f}) mm is off the surface "
                        f"[{x_min * 1e3:.1f}, {x_max * 1e3:.1f}] x [{y_min * 1e3:.1f}, {y_max * 1e3:.1f}] mm")
    y = np.zeros((9, len(xy)))
    y[:2] = xy.T
    mode = np.full(len(xy), STUCK)
    sp = _surface_at(surface, y, t0, wave)
    on_surface(y, sp, slice(None))
    return settle(p, surface, BallState(t0, y, mode), wave, sp)[0]


def settle(p: BallParameters, surface: CentreSurface, state: BallState, wave: Wave, sp: SurfacePoint,
           limits=None, previous: tuple | None = None) -> tuple[BallState, list, bool]:
    """Make the mode changes due at ``state`` (``sp``: the surface under it; ``limits``: its
    ``Limits``, computed when not given).  ``previous`` = (y, limits) one step back, for a batched
    run: a rolling ball whose velocity reversed within the step (or that slowed below ``REST_SPEED``)
    comes to rest where stiction can hold it, and rolls on through the turning point elsewhere; a
    slipping one whose slip reversed grips.  Returns (state, changes (ball, t, from, to), whether any velocity,
    spin or mode changed).
    """
    t, y, mode = state.t, state.y.copy(), state.mode.copy()
    before = mode.copy()
    altered = False
    x_min, x_max, y_min, y_max = surface.grid.bounds
    off = (mode < LEFT) & ((y[0] < x_min) | (y[0] > x_max) | (y[1] < y_min) | (y[1] > y_max))
    if off.any():
        mode[off] = LEFT if p.edge == "leave" else AT_FRAME
        if p.edge == "stop":
            y[0, off] = np.clip(y[0, off], x_min, x_max)
            y[1, off] = np.clip(y[1, off], y_min, y_max)
            y[3:, off] = 0.0
    landed = (mode == FLIGHT) & (y[2] < sp.h - LANDING_DEPTH)
    if landed.any():
        land(y, sp, landed)
        mode[landed] = SLIPPING
    touching = mode <= SLIPPING
    on_surface(y, sp, touching)
    if limits is None or landed.any():
        limits = dynamics(p, mode, y, sp, limits=True)[1]
    lifts = touching & (limits.normal_per_mass < 0)
    mode[lifts] = FLIGHT
    grips = landed & (limits.slip_speed < SLIP_SPEED)
    stops = np.zeros_like(grips)
    if previous is not None:
        was_y, was = previous
        slowing = limits.speed < was.speed
        reversed_ = was_y[3] * y[3] + was_y[4] * y[4] < 0
        # a ball turning back comes to rest only where stiction can hold it there; elsewhere it
        # rolls on through the turning point (stopping it costs up to a step per reversal)
        nm_now = np.maximum(limits.normal_per_mass, 0.0)
        holds = ((limits.rest_push <= p.rolling_resistance * nm_now)
                 & (limits.rest_friction <= p.static_friction * nm_now))
        stops = (mode == ROLLING) & holds & (reversed_ | ((limits.speed < REST_SPEED) & slowing))
        slip_reversed = np.einsum("ib,ib->b", was.slip, limits.slip) < 0
        fading = (limits.slip_speed < SLIP_SPEED) & (limits.slip_speed < was.slip_speed)
        grips |= (mode == SLIPPING) & ~landed & (slip_reversed | fading)
    if stops.any():
        y[3:5, stops] = 0.0
        on_surface(y, sp, stops)
        mode[stops] = STUCK
    if grips.any():
        mode[grips] = ROLLING
    rolls = (mode == ROLLING) | (mode == STUCK)
    roll_spin(p, y, sp, rolls)
    if stops.any() or grips.any():
        limits = dynamics(p, mode, y, sp, limits=True)[1]
    nm = np.maximum(limits.normal_per_mass, 0.0)
    # at rest while both the rolling resistance and friction hold it; otherwise it starts rolling ...
    released = (mode == STUCK) & ((limits.rest_push > p.rolling_resistance * nm)
                                  | (limits.rest_friction > p.static_friction * nm))
    mode[released] = ROLLING
    # ... unless rolling would need more friction than static friction gives: then it slips
    mode[(mode == ROLLING) & (limits.rolling_friction > p.static_friction * nm)] = SLIPPING
    changed = np.flatnonzero(mode != before)
    altered = bool(len(changed) or landed.any() or stops.any() or grips.any() or off.any())
    events = [(int(b), float(t), int(before[b]), int(mode[b])) for b in changed]
    return BallState(t, y, mode), events, altered


# -- batched fixed step ---------------------------------------------------------------------
def simulate_fixed(p: BallParameters, surface: CentreSurface, start: BallState, duration: float, dt: float,
                   wave: Wave | None = None, record_dt: float | None = None) -> Trajectory:
    """RK4 with step ``dt`` for every ball of ``start``; samples every ``record_dt`` (default dt).

    Balls that are done (off the surface, or at rest on a static one) drop out of the batch.
    """
    _check_times(duration, dt)
    wave = wave or Wave.of(start.count)
    every = max(1, int(round((record_dt or dt) / dt)))
    steps = int(math.ceil(duration / dt - 1e-9))
    t_end = start.t + duration
    static = surface.is_static
    sp = _surface_at(surface, start.y, start.t, wave)
    # the surface may have changed since the start state was made: what is due happens first
    state, events, _ = settle(p, surface, start, wave, sp)
    full_y, full_mode = state.y.copy(), state.mode.copy()
    index = np.arange(start.count)  # which ball of ``start`` each working ball is
    times, ys, modes = [state.t], [full_y.copy()], [full_mode.copy()]
    rate, limits = dynamics(p, state.mode, state.y, sp, limits=True)
    done = 0
    for step in range(1, steps + 1):
        finished = state.mode >= LEFT
        if static:
            finished |= state.mode == STUCK
        if finished.all():
            break
        if finished.sum() * 4 >= len(finished):  # a quarter of the batch is done: leave it behind
            keep = ~finished
            full_y[:, index], full_mode[index] = state.y, state.mode
            index, wave = index[keep], wave.pick(keep)
            state = BallState(state.t, state.y[:, keep], state.mode[keep])
            rate = rate[:, keep]
            limits = type(limits)(*(field[..., keep] for field in limits))
        h = min(dt, t_end - state.t)
        y1 = _rk4(p, surface, state, h, wave, rate)
        moved = BallState(state.t + h, y1, state.mode)
        sp = _surface_at(surface, y1, moved.t, wave)
        rate, new_limits = dynamics(p, moved.mode, y1, sp, limits=True)
        state, changes, altered = settle(p, surface, moved, wave, sp, new_limits, previous=(state.y, limits))
        if altered:
            rate, new_limits = dynamics(p, state.mode, state.y, sp, limits=True)
        else:
            rate[2] = state.y[5]
        limits = new_limits
        events.extend((int(index[b]), t, before, after) for b, t, before, after in changes)
        done = step
        if step % every == 0 or step == steps:
            full_y[:, index], full_mode[index] = state.y, state.mode
            times.append(state.t), ys.append(full_y.copy()), modes.append(full_mode.copy())
    full_y[:, index], full_mode[index] = state.y, state.mode
    if times[-1] < t_end - 1e-12:  # everything at rest for good (or off the surface) before the end
        record = np.arange(times[-1] + every * dt, t_end, every * dt)
        for ts in list(record) + [t_end]:
            times.append(ts), ys.append(full_y.copy()), modes.append(full_mode.copy())
    final = BallState(t_end if times[-1] >= t_end - 1e-12 else state.t, full_y, full_mode)
    return Trajectory(np.array(times), np.array(ys), np.array(modes), final, events, done)


def _check_times(duration: float, dt: float) -> None:
    if not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration >= 0):
        raise BallError(f"duration must be a finite number >= 0, got {duration!r}")
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise BallError(f"time step must be a finite number > 0, got {dt!r}")


def _rk4(p: BallParameters, surface: CentreSurface, s: BallState, h: float, wave: Wave, k1: np.ndarray):
    def f(t, y):
        return dynamics(p, s.mode, y, _surface_at(surface, y, t, wave))

    k2 = f(s.t + h / 2, s.y + h / 2 * k1)
    k3 = f(s.t + h / 2, s.y + h / 2 * k2)
    k4 = f(s.t + h, s.y + h * k3)
    return s.y + h / 6 * (k1 + 2 * (k2 + k3) + k4)


# -- one ball, event driven ------------------------------------------------------------------
#: Most mode changes one run may make before it is cut short (a guard against chattering).
MAX_SEGMENTS = 100_000
#: A rolling ball whose velocity turns square to its heading has stopped if it is slower than this
#: (m/s); faster, it only changed direction.
TURN_SPEED = 10 * REST_SPEED
#: A rolling ball has stopped once its velocity points back against its heading by this much (m/s).
REVERSE_SPEED = 1e-6
#: Mode changes in a row at one instant that count as chattering (an error, rather than a hang).
MAX_CHANGES_AT_ONCE = 50


def simulate_events(p: BallParameters, surface: CentreSurface, start: BallState, duration: float,
                    wave: Wave | None = None, rtol: float = 1e-8, atol: float = 1e-10, method: str = "DOP853",
                    record_dt: float = 0.01, max_step: float | None = None) -> Trajectory:
    """One ball (``start`` holds one) with ``solve_ivp`` between mode changes located by events.

    ``max_step`` (default: a quarter of the surface's time interval) keeps a step from jumping
    over a change of the surface.
    """
    if start.count != 1:
        raise BallError(f"simulate_events integrates one ball, got {start.count}")
    _check_times(duration, record_dt)
    wave = wave or Wave.of(1)
    if max_step is None:
        rate = abs(float(wave.rate[0]))
        span = surface.knot_spacing(int(wave.table[0]))
        max_step = span / rate / 4 if rate > 0 and not surface.is_static else np.inf
    t_end = start.t + duration
    samples = start.t + record_dt * np.arange(int(math.floor(duration / record_dt + 1e-9)) + 1)
    times, ys, modes = [], [], []
    # the surface may have changed since the start state was made: what is due happens first
    state, events, _ = settle(p, surface, start, wave, _surface_at(surface, start.y, start.t, wave))
    segments, at_once = 0, 0
    while True:
        mode = int(state.mode[0])
        pending = samples[(samples >= state.t) & (samples <= t_end)]
        if times:
            pending = pending[pending > times[-1]]
        if mode >= LEFT or (surface.is_static and mode == STUCK) or state.t >= t_end or segments >= MAX_SEGMENTS:
            for ts in pending:
                times.append(ts), ys.append(state.y[:, 0]), modes.append(mode)
            break
        segments += 1
        model = _Segment(p, surface, mode, wave)
        if mode == ROLLING:
            model.aim(state.t, state.y[:, 0])
        elif mode == SLIPPING:
            model.aim_slip(state.t, state.y[:, 0])
        result = solve_ivp(model.rhs, (state.t, t_end), state.y[:, 0], method=method, rtol=rtol, atol=atol,
                           events=model.events, dense_output=True, max_step=max_step)
        if result.status == -1:
            raise BallError(f"ball integration failed at t = {result.t[-1]:.6f} s: {result.message}")
        t_stop = float(result.t[-1])
        inside = pending[pending <= t_stop]
        if len(inside):
            values = result.sol(inside)
            for i, ts in enumerate(inside):
                times.append(ts), ys.append(values[:, i]), modes.append(mode)
        at_once = at_once + 1 if t_stop <= state.t else 0
        if at_once > MAX_CHANGES_AT_ONCE:
            raise BallError(f"the ball chatters between modes at t = {t_stop:.6f} s (last mode "
                            f"{MODE_NAMES[mode]}): {at_once} changes without time passing")
        reached = BallState(t_stop, result.y[:, -1:].copy(), state.mode.copy())
        if result.status == 1:  # an event: make its change, then whatever follows at once
            kind = next(e.kind for e, hits in zip(model.events, result.t_events) if len(hits))
            state, changes = _force(p, surface, reached, wave, kind)
            events.extend(changes)
        else:
            state = settle(p, surface, reached, wave, _surface_at(surface, reached.y, t_stop, wave))[0]
    final = BallState(max(state.t, t_end), state.y, state.mode)
    return Trajectory(np.array(times), np.array(ys)[:, :, None], np.array(modes)[:, None], final, events,
                      segments)


def _force(p: BallParameters, surface: CentreSurface, state: BallState, wave: Wave, kind: str):
    """Make the change event ``kind`` located (its limit met, not yet crossed), then ``settle``."""
    mode = int(state.mode[0])
    sp = _surface_at(surface, state.y, state.t, wave)
    y = state.y.copy()
    if kind == "edge":
        new = LEFT if p.edge == "leave" else AT_FRAME
        if p.edge == "stop":
            y[3:] = 0.0
    elif kind == "lands":
        land(y, sp, slice(None))
        new = SLIPPING
    elif kind == "lifts":
        new = FLIGHT
    elif kind == "stops":
        if math.hypot(y[3, 0], y[4, 0]) > TURN_SPEED:  # turned without stopping: roll on, on a new heading
            return settle(p, surface, state, wave, sp)[:2]
        y[3:5] = 0.0
        on_surface(y, sp, slice(None))
        new = STUCK
    elif kind == "slides":
        new = SLIPPING
    elif kind == "grips":
        roll_spin(p, y, sp, slice(None))
        new = ROLLING
    else:  # breaks free: it rolls, or slips if rolling needs more friction (settle decides)
        new = ROLLING
    forced = BallState(state.t, y, np.array([new]))
    settled, changes, _ = settle(p, surface, forced, wave, sp)
    return settled, [(0, float(state.t), mode, new)] + changes


class _Segment:
    """Right-hand side and event functions of one ball in one mode (the last evaluation cached)."""

    def __init__(self, p: BallParameters, surface: CentreSurface, mode: int, wave: Wave):
        self.p, self.surface, self.wave = p, surface, wave
        self.modes = np.array([mode])
        self._key = None
        x_min, x_max, y_min, y_max = surface.grid.bounds

        def edge(t, y):
            return min(y[0] - x_min, x_max - y[0], y[1] - y_min, y_max - y[1])

        def lands(t, y):  # a nanometre into the skin: a flight that starts on the skin does not land at once
            return y[2] - self._at(t, y)[0].h[0] + LANDING_DEPTH

        def lifts(t, y):
            return self._at(t, y)[2].normal_per_mass[0]

        heading = np.zeros(2)  # a rolling ball stops where its velocity turns against its heading

        def stops(t, y):  # turned back by REVERSE_SPEED: a ball released at its threshold does not stop at once
            return y[3] * heading[0] + y[4] * heading[1] + REVERSE_SPEED

        def slides(t, y):
            lim = self._at(t, y)[2]
            return p.static_friction * max(lim.normal_per_mass[0], 0.0) - lim.rolling_friction[0]

        slip_heading = np.zeros(3)  # a slip that turns back against its start has ended too

        def grips(t, y):
            return self._at(t, y)[2].slip_speed[0] - SLIP_SPEED

        def turns(t, y):
            return float(self._at(t, y)[2].slip[:, 0] @ slip_heading) + REVERSE_SPEED

        turns.kind = "grips"

        def breaks_free(t, y):
            lim = self._at(t, y)[2]
            nm = max(lim.normal_per_mass[0], 0.0)
            return min(p.rolling_resistance * nm - lim.rest_push[0], p.static_friction * nm - lim.rest_friction[0])

        chosen = {FLIGHT: [edge, lands], ROLLING: [edge, lifts, stops, slides], SLIPPING: [edge, lifts, grips, turns],
                  STUCK: [edge, lifts, breaks_free]}[mode]
        for event in chosen:
            event.kind = getattr(event, "kind", event.__name__)
            event.terminal = True
            event.direction = -1
        self.events = chosen
        self.heading, self.slip_heading = heading, slip_heading

    def aim_slip(self, t0: float, y0: np.ndarray) -> None:
        """The slip direction ``turns`` watches: the slip at the start, or against the friction rolling needs."""
        limits = self._at(t0, y0)[2]
        slip = limits.slip[:, 0]
        if not np.any(slip):
            slip = -limits.rolling_friction_vector[:, 0]
        size = float(np.linalg.norm(slip))
        self.slip_heading[:] = slip / size if size > 0 else 0.0

    def aim(self, t0: float, y0: np.ndarray) -> None:
        """The heading ``stops`` watches: the velocity at the start, or from rest the way the ball is pushed."""
        speed = math.hypot(y0[3], y0[4])
        if speed > 0:
            self.heading[:] = y0[3:5] / speed
        else:
            push = -self._at(t0, y0)[2].rest_push_vector[:2, 0]
            size = math.hypot(push[0], push[1])
            self.heading[:] = push / size if size > 0 else 0.0

    def _at(self, t, y):
        key = (t, y.tobytes())
        if key != self._key:
            column = y[:, None]
            sp = _surface_at(self.surface, column, t, self.wave)
            rate, limits = dynamics(self.p, self.modes, column, sp, limits=True)
            self._key, self._value = key, (sp, rate[:, 0], limits)
        return self._value

    def rhs(self, t, y):
        return self._at(t, y)[1]
