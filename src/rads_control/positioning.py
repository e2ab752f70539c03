"""Closed-loop ball positioning (ROS-free): tracked ball positions in, a travelling wave or a stop out.

The positioner drives the ball to a target with the sequencer's travelling waves.  Its actions
are candidate settings (row order, frequency, amplitude), each held for a decision window of at
least one wave period, and the stop (None): the servos hold still where the wave left them, so
the skin stands still and a ball at rest on it stays there, held by stiction (sending every
servo back to its centre angle would reshape the skin and roll the ball away).

What a setting does to the ball depends on where the ball is, so the positioner predicts a
setting's displacement over a window at the ball's position from what that setting did in
earlier windows near there (a Gaussian kernel of width ``kernel_m`` in position), blended with
the regime map's mean velocity for that setting (``rads_control.regime_map``), which stands
alone where the setting has not been seen yet.  It picks the setting whose predicted end point
lies nearest the target, so that near the target it prefers the settings that move the ball
less (it slows down), less a bonus of up to ``exploration_m`` for a setting not yet tried near
the ball (so a wrong prior is found out); among equal scores the gentlest (smallest amplitude,
then frequency) wins.  It stops once the ball is within ``tolerance_m`` and moves again only
when the ball drifts out past ``release_m`` (it holds).

The ball keeps rolling after the wave stops: on a level skin it coasts |v|^2 / (2 a) further,
with a = ``coast_decel`` (the rolling resistance's deceleration, c_rr g / (1 + k) for a ball of
inertia factor k).  So the positioner judges from where the ball would come to rest (its
velocity is a line fit through the fixes of the last ``velocity_s``): it chooses the next
setting from that point, and while the ball rolls (faster than ``rolling_speed``) it cuts a
window short and stops as soon as the ball would coast to within ``tolerance_m`` of the target
(its brake).

Where the target is a hold site's rest point (``rads_model.hold_sites``: a static pose that sinks
the skin into a well around one servo's cell; within ``tolerance_m``), the positioner holds the
ball there with the well instead of stopping, and carries it there from well to well: once the
ball is within ``capture_m`` of a site and slower than ``capture_speed``, and a chain of sites
leads from that site to the target's (``hold_sites.route``: each site's well draws in a ball
resting at the one before), it commands that site's pose (a ``HoldSite`` in place of a setting),
and the ball rolls in and comes to rest at the bottom.  Of sites whose rest points lie within a
millimetre of each other (a servo, its column and its row of servos), the one that opens the
fewest servos is taken (its release leaves the least backlash), then the deepest.

At a site on the way, once the ball has rested within ``via_m`` of its bottom for ``dwell_s``
(a valley's bottom is long: the ball may rest a little off the lowest point; a ball swinging
through the deep well is slow at each turn), the positioner runs the site's release poses (each
for ``release_step_s``: they clear the open cells backlash leaves around its servo) and then the
next site's pose, whose well draws the ball over.  It keeps a pose while the ball stays within
``capture_m`` (a ball drawn over from the site before may swing further through the deep well:
that pose it keeps).  If the ball comes to rest off the site for ``settle_s`` and farther than
``via_m`` from it, it releases that site and goes on from the site the ball rests at, if that is
another one with a chain to the target's (a column's valley may let it roll to its far end);
otherwise (and for a ball at rest nearer than ``via_m``, in the same well) it goes back to waves
for ``min_window_s`` before it tries a well again.

Status: ``reached`` (within tolerance, stopped), ``moving``, ``stalled`` (moving, but the
distance has not shrunk by ``stall_progress_m`` for ``stall_s``; it keeps trying), ``lost`` (no
fix for ``lost_after_s``: it stops a wave, or keeps a site's pose, until the ball is seen again), ``idle`` (no target yet).
Times in seconds on any monotonic clock, positions in metres in the lattice frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import permutations
from typing import NamedTuple, Optional, Sequence

import numpy as np

from rads_model.hold_sites import HoldSite, Pose, route

IDLE, MOVING, REACHED, STALLED, LOST = "idle", "moving", "reached", "stalled", "lost"
STATUSES = (IDLE, MOVING, REACHED, STALLED, LOST)


class PositioningError(ValueError):
    """An invalid positioning configuration, candidate or target; the message names it."""


@dataclass(frozen=True)
class Setting:
    """A travelling wave: the rows' firing order (row indices), frequency Hz, amplitude deg."""

    order: tuple[int, ...]
    frequency_hz: float
    amplitude_deg: float

    def __str__(self) -> str:
        return f"order {''.join(map(str, self.order))} {self.frequency_hz:g} Hz {self.amplitude_deg:g} deg"


@dataclass(frozen=True)
class Candidate:
    """A setting the positioner may choose, with what the regime map says it does (m/s)."""

    setting: Setting
    prior_velocity: tuple[float, float] = (0.0, 0.0)
    regime: str = ""


@dataclass(frozen=True)
class PositionerConfig:
    """Distances in metres, times in seconds (see the module docstring)."""

    tolerance_m: float = 0.008
    release_m: float = 0.012
    window_periods: float = 1.0
    min_window_s: float = 1.5
    kernel_m: float = 0.03
    prior_weight: float = 0.5  # how many windows' worth of evidence the regime map counts for
    exploration_m: float = 0.01
    stall_s: float = 12.0
    stall_progress_m: float = 0.005
    lost_after_s: float = 1.0
    coast_decel: float = 0.14  # m/s^2: the 11x15 bench's foam ball, 0.02 x 9.81 / 1.4
    velocity_s: float = 0.4
    rolling_speed: float = 0.005
    capture_m: float = 0.06
    capture_speed: float = 0.10
    settle_s: float = 4.0
    release_step_s: float = 0.5
    dwell_s: float = 1.0
    via_m: float = 0.015

    def __post_init__(self):
        for name, value in vars(self).items():
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise PositioningError(f"{name} must be a finite number >= 0, got {value!r}")
        for name in ("tolerance_m", "window_periods", "kernel_m", "stall_s", "lost_after_s", "coast_decel",
                     "velocity_s"):
            if getattr(self, name) <= 0:
                raise PositioningError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if self.release_m < self.tolerance_m:
            raise PositioningError(f"release_m ({self.release_m}) must be >= tolerance_m ({self.tolerance_m})")


class Decision(NamedTuple):
    """What to run now (a wave, a hold site's pose, or None: stop, the servos hold still) and the
    status; ``changed``: the setting differs from the last decision."""

    setting: Optional[Setting | Pose]
    status: str
    changed: bool


def _nearest_then_simplest(site: HoldSite, xy: np.ndarray) -> tuple[float, int, float]:
    """Sort key: the distance from ``xy`` to the site's rest point to the millimetre, then the fewest
    servos opened, then the deeper well (several poses share a rest point: a servo, its column and its
    row of servos; the fewer cells a pose opens, the less backlash its release leaves behind)."""
    return round(float(np.hypot(*(xy - site.rest_xy_m))) * 1e3), max(len(site.opened), 1), -site.depth_m


def default_candidates(rows: int, frequency_hz: float, amplitude_deg: float) -> list[Candidate]:
    """Every firing order of ``rows`` rows at one frequency and amplitude, nothing known of them."""
    return [Candidate(Setting(order, float(frequency_hz), float(amplitude_deg)))
            for order in permutations(range(rows))]


class Positioner:
    """The controller (see the module docstring): ``set_target``, then ``update`` with every fix or tick."""

    def __init__(self, candidates: Sequence[Candidate], config: PositionerConfig = PositionerConfig(),
                 sites: Sequence[HoldSite] = ()):
        if not candidates:
            raise PositioningError("no candidate settings to move the ball with")
        for c in candidates:
            if not (c.setting.frequency_hz > 0 and math.isfinite(c.setting.frequency_hz)):
                raise PositioningError(f"candidate {c.setting}: frequency must be > 0")
            if not np.isfinite(c.prior_velocity).all():
                raise PositioningError(f"candidate {c.setting}: prior velocity must be finite")
        self.candidates = sorted(candidates, key=lambda c: (c.setting.amplitude_deg, c.setting.frequency_hz))
        self.config = config
        self.windows = np.array([max(config.min_window_s, config.window_periods / c.setting.frequency_hz)
                                 for c in self.candidates])
        self._priors = np.array([c.prior_velocity for c in self.candidates], dtype=float) * self.windows[:, None]
        self._seen: list[list[tuple[np.ndarray, np.ndarray]]] = [[] for _ in self.candidates]
        self.target: Optional[np.ndarray] = None
        self.status = IDLE
        self.active: Optional[int] = None  # candidate index running now
        self._window_start: Optional[tuple[float, np.ndarray]] = None
        self._fix: Optional[tuple[float, np.ndarray]] = None
        self._recent: list[tuple[float, np.ndarray]] = []
        self._best = math.inf
        self._progress_t = 0.0
        self.chosen = 0  # windows started
        self.sites = tuple(sites)
        self.site: Optional[HoldSite] = None  # the target's hold site, if it is one
        self.holding: Optional[Pose] = None  # the site (or release) pose that runs now
        self._chain: list[HoldSite] = []  # the sites still to go through after the one held, to the target's
        self._release: tuple[Pose, ...] = ()  # the release of the site just left, running since _release_start
        self._release_start = 0.0
        self._transit = False  # the ball came from the site before: it may swing past capture_m
        self._resting_since = math.inf  # since when the ball rests at the site held
        self._left: Optional[HoldSite] = None  # the site the ball was last carried away from
        self._hold_start = 0.0
        self._hold_after = -math.inf  # no hold before this time (the last one did not take the ball)

    # -- inputs ----------------------------------------------------------------------------------
    def set_target(self, t: float, xy) -> None:
        target = np.asarray(xy, dtype=float).reshape(-1)
        if target.shape != (2,) or not np.isfinite(target).all():
            raise PositioningError(f"target must be a finite (x, y) in metres, got {xy!r}")
        self.target = target
        near = [s for s in self.sites if np.hypot(*(target - s.rest_xy_m)) <= self.config.tolerance_m]
        self.site = min(near, key=lambda s: _nearest_then_simplest(s, target)) if near else None
        self.holding, self._hold_after = None, -math.inf
        self._chain, self._release, self._transit, self._left = [], (), False, None
        self._best, self._progress_t = math.inf, t
        if self.status in (REACHED, IDLE, STALLED):
            self.status = MOVING

    def fix(self, t: float, xy) -> None:
        """A tracked position (m) at time t (s)."""
        xy = np.asarray(xy, dtype=float).reshape(2)
        if np.isfinite(xy).all():
            self._fix = (float(t), xy)
            self._recent = [f for f in self._recent if f[0] > t - self.config.velocity_s] + [self._fix]

    @property
    def position(self) -> Optional[np.ndarray]:
        return None if self._fix is None else self._fix[1].copy()

    @property
    def distance(self) -> float:
        """Distance (m) of the last fix from the target (nan without either)."""
        if self._fix is None or self.target is None:
            return math.nan
        return float(np.hypot(*(self.target - self._fix[1])))

    @property
    def velocity(self) -> np.ndarray:
        """The ball's velocity (m/s): a line through the fixes of the last ``velocity_s`` (zero from one)."""
        if len(self._recent) < 2:
            return np.zeros(2)
        t = np.array([f[0] for f in self._recent])
        xy = np.array([f[1] for f in self._recent])
        if np.ptp(t) <= 0:
            return np.zeros(2)
        return np.polyfit(t - t[-1], xy, 1)[0]

    def coast_point(self) -> Optional[np.ndarray]:
        """Where the ball would come to rest on a level skin from its last fix and velocity (m)."""
        if self._fix is None:
            return None
        v = self.velocity
        return self._fix[1] + v * np.hypot(*v) / (2 * self.config.coast_decel)

    @property
    def setting(self) -> Optional[Setting | Pose]:
        if self.holding is not None:
            return self.holding
        return None if self.active is None else self.candidates[self.active].setting

    # -- the decision ----------------------------------------------------------------------------
    def update(self, t: float) -> Decision:
        """Decide at time t (s) from the fixes so far."""
        before = self.setting
        self._decide(float(t))
        return Decision(self.setting, self.status, self.setting != before)

    def _decide(self, t: float) -> None:
        c = self.config
        if self.target is None:
            self.status, self.active = IDLE, None
            return
        if self._fix is None or t - self._fix[0] > c.lost_after_s:
            # a wave stops; a site's pose stays (the servos hold still either way): a ball swinging
            # through a deep well is lost to the camera for moments
            self.status, self.active, self._window_start = LOST, None, None
            return
        d = self.distance
        if d < self._best - c.stall_progress_m or not math.isfinite(self._best):
            self._best, self._progress_t = d, t
        if self.status == LOST:  # seen again: judge progress from here
            self.status, self._best, self._progress_t = MOVING, d, t
        if self.site is not None and self._hold(t, d):
            return
        if d <= c.tolerance_m or (self.status == REACHED and d <= c.release_m):
            self._close_window(t)
            self.status, self.active = REACHED, None
            self._best, self._progress_t = d, t
            return
        coast = self.coast_point()
        rolling = np.hypot(*self.velocity) > c.rolling_speed
        if rolling and np.hypot(*(self.target - coast)) <= c.tolerance_m:  # it rolls in by itself: stop (the brake)
            self._close_window(t)
            self.active = None
            self._update_moving_status(t)
            return
        if self.active is not None and t - self._window_start[0] < self.windows[self.active]:
            self._update_moving_status(t)
            return
        self._close_window(t)
        self.active = self._choose(coast)
        self._window_start = (t, coast)
        self.chosen += 1
        self._update_moving_status(t)

    def _hold(self, t: float, d: float) -> bool:
        """Hold the ball in a site's well, carry it on to the target's (see the module docstring);
        False: not now."""
        c = self.config
        speed = float(np.hypot(*self.velocity))
        if self._release:  # leaving a site: its release poses, then the next site's pose
            step = int((t - self._release_start) // c.release_step_s)
            if step < len(self._release):
                self.holding = self._release[step]
                self._update_moving_status(t)
                return True
            self._release, self.holding, self._hold_start, self._transit = (), self._chain.pop(0), t, True
            self._resting_since = math.inf
        if self.holding is not None:
            to_site = float(np.hypot(*(self._fix[1] - self.holding.rest_xy_m)))
            at_rest = speed < c.rolling_speed
            near_m = c.via_m if self._chain else c.tolerance_m  # at a site on the way, or at the target's
            resting_here = to_site <= near_m and at_rest
            self._resting_since = min(self._resting_since, t) if resting_here else math.inf
            if self._chain and t - self._resting_since >= c.dwell_s:  # rested at a site on the way: on to the next
                self._release, self._release_start, self._left = self.holding.release, t, self.holding
                self._progress_t = t  # a site on the way is progress, however far it is from the target
                return self._hold(t, d)
            resting_off = to_site > near_m and at_rest and t - self._hold_start > c.settle_s
            if (to_site > c.capture_m and not self._transit) or resting_off:
                left = self.holding
                self.holding, self._chain, self._transit = None, [], False
                # resting within via_m of the site held is resting at it: no transfer to a neighbour
                chain = self._chain_from_ball() if resting_off and to_site > c.via_m else None
                if chain is None or chain[0] in (left, self._left):  # not the transfer that just failed
                    if resting_off:  # the well did not take it: waves for a while
                        self._hold_after = t + c.min_window_s
                    return False
                # it rests at another site (a valley's far end, say): release the one left, then on from there
                self._release, self._release_start, self._left, self._chain = left.release, t, left, chain
                return self._hold(t, d)
        elif speed <= c.capture_speed and t >= self._hold_after and (chain := self._chain_from_ball()):
            self._close_window(t)
            self.holding, self._chain, self.active, self._hold_start = chain[0], chain[1:], None, t
            self._resting_since = math.inf
        else:
            return False
        if self.holding is self.site and (d <= c.tolerance_m or (self.status == REACHED and d <= c.release_m)):
            self.status, self._best, self._progress_t = REACHED, d, t
        else:
            self._update_moving_status(t)
        return True

    def _chain_from_ball(self) -> Optional[list[HoldSite]]:
        """The sites from the nearest one within ``capture_m`` of the ball that has a chain to the
        target's, to the target's; None if there is none."""
        near = sorted(range(len(self.sites)), key=lambda i: _nearest_then_simplest(self.sites[i], self._fix[1]))
        for i in near:
            if np.hypot(*(self._fix[1] - self.sites[i].rest_xy_m)) > self.config.capture_m:
                break
            chain = route(self.sites, self.sites[i].name, self.site.name)
            if chain is not None:
                return chain
        return None

    def _update_moving_status(self, t: float) -> None:
        self.status = STALLED if t - self._progress_t > self.config.stall_s else MOVING

    def _close_window(self, t: float) -> None:
        """Learn how the active setting moved the coasting point since its window began (a window cut
        short before half its length counts not; one past half is scaled to a full one)."""
        if self.active is None or self._window_start is None:
            return
        t0, xy0 = self._window_start
        xy = self.coast_point()
        elapsed = t - t0
        window = self.windows[self.active]
        if elapsed >= window / 2:
            self._seen[self.active].append((xy0, (xy - xy0) * min(window / elapsed, 2.0)))
        self._window_start = None

    def predictions(self, xy) -> tuple[np.ndarray, np.ndarray]:
        """Each candidate's predicted displacement over its window from ``xy`` (k, 2) m, and the
        kernel weight of what was seen of it near ``xy`` (k,) (0: only the regime map's word)."""
        xy = np.asarray(xy, dtype=float)
        c = self.config
        predicted = self._priors.copy() * c.prior_weight
        weight = np.zeros(len(self.candidates))
        for i, seen in enumerate(self._seen):
            if not seen:
                continue
            starts = np.array([s for s, _ in seen])
            moves = np.array([m for _, m in seen])
            w = np.exp(-0.5 * np.sum((starts - xy) ** 2, axis=1) / c.kernel_m ** 2)
            weight[i] = w.sum()
            predicted[i] += w @ moves
        predicted /= (c.prior_weight + weight)[:, None] if c.prior_weight > 0 else np.maximum(weight, 1e-12)[:, None]
        return predicted, weight

    def _choose(self, xy: np.ndarray) -> int:
        predicted, weight = self.predictions(xy)
        miss = np.hypot(*(self.target - (xy + predicted)).T)
        score = miss - self.config.exploration_m / (1.0 + weight)
        return int(np.argmin(score))
