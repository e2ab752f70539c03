"""A ball on the moving skin: contact mechanics, vectorized over a batch of balls (ROS-free, SI).

The ball's centre moves on the centre surface z = H(x, y, t) (``ball_surface``: the skin enveloped
by the ball) while it touches the skin; n = (-H_x, -H_y, 1) / s with s = sqrt(1 + |grad H|^2) is
the contact normal.  The skin's material moves vertically, at H_t.  Newton-Euler for the centre
acceleration a and the spin w (inertia I = k m R^2; k = 2/5 solid, 2/3 hollow) gives:

- normal force: the constraint fixes a.n = A / s with A = H_tt + 2 grad(H_t).v + v^T hess(H) v,
  so N / m = (g + A) / s.  The skin pushes the ball up when it rises and lets go where it falls
  faster than gravity allows (g + A < 0): contact is lost and the ball flies ballistically.
- rolling without slipping (``ROLLING``): w_t = n x v_rel / R and
  (1 + k) a_t = k R w_n (n x dn/dt) + (k du_z/dt - g) e_z,t - c_rr (N/m) v_hat,
  with the rolling resistance a torque c_rr R N opposing the rolling; it holds while the friction
  it needs, f/m = a_t + g e_z,t, stays within mu_s N.
- slipping (``SLIPPING``): friction mu_k N against the slip velocity v_rel - R w x n; the spin
  follows the torques of friction and rolling resistance (the latter linear below ``SPIN_SCALE``).
- at rest on the skin (``STUCK``): the ball rides the skin with v_h = 0 while the resistance this
  needs, rho = (1 + k) A e_z,t - drive, stays within c_rr N and the friction (A + g) e_z,t within
  mu_s N.  On a static slope of gradient G both reduce to |G| <= min(c_rr, mu_s).
- in flight (``FLIGHT``): a = -g e_z, constant spin; a landing is inelastic along the normal (a
  foam ball); tangential velocity and spin are kept.
- the frame's edge ends the run there (``LEFT``: off the surface, or ``AT_FRAME``: held at the
  frame, per ``BallParameters.edge``).

The skin's acceleration under the ball, du_z/dt, is taken as d(H_t)/dt following the centre, and
the skin's in-plane motion is left out.  States are (9, B) arrays: rows x, y, z, v_x, v_y, v_z,
w_x, w_y, w_z of B balls.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .ball_surface import SurfacePoint

GRAVITY = 9.81
STUCK, ROLLING, SLIPPING, FLIGHT, LEFT, AT_FRAME = range(6)
MODE_NAMES = ("stuck", "rolling", "slipping", "flight", "left", "at_frame")
INERTIA_FACTORS = {"solid": 0.4, "hollow": 2.0 / 3.0}
EDGE_ACTIONS = ("leave", "stop")
#: Below these speeds (m/s) a ball decelerating to rest has stopped rolling / slipping; the state is
#: then set exactly (at rest, or rolling) and the stiction and friction limits decide what follows.
REST_SPEED = 1e-4
SLIP_SPEED = 1e-4
#: Below this speed (m/s) of rolling (slip) the resistance (friction) acts against the push on the
#: ball rather than against its motion: at zero speed the direction of the motion is not defined,
#: and a ball whose push falls below the resistance then turns back at once (and stops) instead of
#: hovering at a speed of nothing.
DIRECTION_SPEED = 1e-5
#: A slipping ball's rolling-resistance torque grows linearly up to its full value c_rr R N over
#: this spin (rad/s), so it can hold a spin at zero instead of flipping its sign every step.
SPIN_SCALE = 1.0
_TINY = 1e-12


class BallError(ValueError):
    """Invalid ball parameters or state; the message names the quantity."""


@dataclass(frozen=True)
class BallParameters:
    """A ball in SI units: radius m, mass kg, I = inertia_factor m R^2, Coulomb friction coefficients,
    rolling resistance c_rr (resistance = c_rr N), ``edge``: what the frame's edge does."""

    radius: float
    mass: float
    inertia_factor: float = 0.4
    static_friction: float = 0.3
    kinetic_friction: float = 0.3
    rolling_resistance: float = 0.02
    edge: str = "leave"

    def __post_init__(self):
        for name in ("radius", "mass", "inertia_factor"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise BallError(f"{name} must be a finite number > 0, got {value!r}")
        for name in ("static_friction", "kinetic_friction", "rolling_resistance"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise BallError(f"{name} must be a finite number >= 0, got {value!r}")
        if self.kinetic_friction > self.static_friction:
            raise BallError(f"kinetic_friction ({self.kinetic_friction}) must not exceed static_friction "
                            f"({self.static_friction})")
        if self.edge not in EDGE_ACTIONS:
            raise BallError(f"edge must be one of {EDGE_ACTIONS}, got {self.edge!r}")

    @classmethod
    def from_scene(cls, ball, edge: str = "leave") -> "BallParameters":
        """From a scene's ``ball`` section (``rads_model.scene.Ball``)."""
        kinetic = ball.kinetic_friction if ball.kinetic_friction is not None else ball.static_friction
        inertia = INERTIA_FACTORS[ball.inertia] if isinstance(ball.inertia, str) else float(ball.inertia)
        return cls(ball.radius_m, ball.mass_g * 1e-3, inertia, ball.static_friction, kinetic,
                   ball.rolling_resistance, edge)

    @property
    def rest_slope(self) -> float:
        """Steepest static slope (gradient) a ball at rest holds on: min(c_rr, mu_s)."""
        return min(self.rolling_resistance, self.static_friction)


class Limits(NamedTuple):
    """What the mode changes test, per ball (B,): N/m, speeds and the forces per mass at the limits."""

    normal_per_mass: np.ndarray
    speed: np.ndarray  # |v_rel|
    slip_speed: np.ndarray
    slip: np.ndarray  # slip velocity of the contact point (3, B)
    rolling_friction: np.ndarray  # friction a rolling ball needs
    rest_friction: np.ndarray  # friction a ball at rest needs
    rest_push: np.ndarray  # resistance a ball at rest needs
    rest_push_vector: np.ndarray  # its direction and size (3, B): the ball is pushed the other way
    rolling_friction_vector: np.ndarray  # (3, B): a slip starts against it


_NEXT = np.array([1, 2, 0])
_AFTER = np.array([2, 0, 1])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross products of (3, B) stacks of vectors."""
    return a[_NEXT] * b[_AFTER] - a[_AFTER] * b[_NEXT]


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a * b).sum(axis=0)


def _unit(a: np.ndarray, magnitude: np.ndarray, fallback: np.ndarray, floor: float) -> np.ndarray:
    """a / |a|, or the fallback's direction where |a| <= floor (zero if the fallback is zero too)."""
    size = np.sqrt(_dot(fallback, fallback))
    use = magnitude > floor
    return np.where(use, a / np.where(use, magnitude, 1.0), fallback / np.where(size > _TINY, size, np.inf))


def dynamics(p: BallParameters, mode: np.ndarray, y: np.ndarray, sp: SurfacePoint,
             limits: bool = False):
    """dy/dt (9, B) for balls in ``mode`` at states ``y`` (9, B) on the surface point ``sp``.

    With ``limits`` also the ``Limits`` the mode changes test.  Balls at rest ride the skin
    (a = (0, 0, A)), balls in flight fall, finished balls (``LEFT``, ``AT_FRAME``) do not move.
    Vectors are (3, B) stacks.
    """
    k, r, g = p.inertia_factor, p.radius, GRAVITY
    vx, vy = y[3], y[4]
    w = y[6:9]
    hx, hy = sp.hx, sp.hy
    inv_s = 1.0 / np.sqrt(1.0 + hx * hx + hy * hy)
    n = np.stack([-hx * inv_s, -hy * inv_s, inv_s])
    big_a = sp.htt + 2 * (sp.hxt * vx + sp.hyt * vy) + sp.hxx * vx * vx + 2 * sp.hxy * vx * vy + sp.hyy * vy * vy
    nm = (g + big_a) * inv_s
    nm_pos = np.maximum(nm, 0.0)
    gdx = sp.hxx * vx + sp.hxy * vy + sp.hxt
    gdy = sp.hxy * vx + sp.hyy * vy + sp.hyt
    ndot = np.stack([-gdx * inv_s, -gdy * inv_s, np.zeros_like(gdx)]) - n * ((hx * gdx + hy * gdy) * inv_s * inv_s)
    v_rel = np.stack([vx, vy, hx * vx + hy * vy])
    ez_t = n * -n[2]
    ez_t[2] += 1.0
    udz = sp.htt + sp.hxt * vx + sp.hyt * vy
    w_n = _dot(w, n)
    drive = (k * r * w_n) * _cross(n, ndot) + (k * udz - g) * ez_t
    a_n = big_a * inv_s
    rest_push = ((1 + k) * big_a) * ez_t - drive
    # rolling
    speed = np.sqrt(_dot(v_rel, v_rel))
    resist = p.rolling_resistance * nm_pos
    roll_at = (drive - resist * _unit(v_rel, speed, -rest_push, DIRECTION_SPEED)) * (1.0 / (1 + k))
    roll_acc = roll_at + a_n * n
    roll_friction = roll_at + g * ez_t
    rel_acc = roll_acc.copy()
    rel_acc[2] -= udz
    roll_dw = ((_dot(_cross(n, v_rel), ndot) / r) * n + w_n * ndot
               + (_cross(ndot, v_rel) + _cross(n, rel_acc)) * (1.0 / r))
    # slipping (only where a ball slips, or its limits are wanted)
    slipping_ = mode == SLIPPING
    if limits or slipping_.any():
        slip = v_rel - r * _cross(w, n)
        slip_speed = np.sqrt(_dot(slip, slip))
        slide_f = -(p.kinetic_friction * nm_pos) * _unit(slip, slip_speed, -roll_friction, DIRECTION_SPEED)
        slide_acc = slide_f - g * ez_t + a_n * n
        w_t = w - w_n * n
        spin = resist / np.maximum(np.sqrt(_dot(w_t, w_t)), SPIN_SCALE)
        slide_dw = (-_cross(n, slide_f) - spin * w_t) * (1.0 / (k * r))
    else:
        slide_acc = slide_dw = np.zeros_like(n)
    # pick per mode
    rolling_ = mode == ROLLING
    stuck = mode == STUCK
    out = np.empty_like(y)
    moving = mode < LEFT
    out[0:2] = np.where(moving & ~stuck, y[3:5], 0.0)
    out[2] = np.where(moving, y[5], 0.0)
    out[3:6] = np.where(rolling_, roll_acc, np.where(slipping_, slide_acc, 0.0))
    out[5] = np.where(stuck, big_a, np.where(mode == FLIGHT, -g, out[5]))
    out[6:9] = np.where(rolling_, roll_dw, np.where(slipping_, slide_dw, 0.0))
    if not limits:
        return out
    rest_friction = (big_a + g) * np.sqrt(_dot(ez_t, ez_t))
    return out, Limits(nm, speed, slip_speed, slip, np.sqrt(_dot(roll_friction, roll_friction)), rest_friction,
                       np.sqrt(_dot(rest_push, rest_push)), rest_push, roll_friction)


def on_surface(y: np.ndarray, sp: SurfacePoint, index) -> None:
    """Put balls ``index`` on the centre surface: z = H, v_z = H_t + grad(H).v_h (in place)."""
    y[2, index] = sp.h[index]
    y[5, index] = sp.ht[index] + sp.hx[index] * y[3, index] + sp.hy[index] * y[4, index]


def roll_spin(p: BallParameters, y: np.ndarray, sp: SurfacePoint, index) -> None:
    """Spin of balls ``index`` rolling at their velocity: w_t = n x v_rel / R, w_n kept (in place)."""
    hx, hy = sp.hx[index], sp.hy[index]
    inv_s = 1.0 / np.sqrt(1.0 + hx * hx + hy * hy)
    n = np.stack([-hx * inv_s, -hy * inv_s, inv_s])
    vx, vy = y[3, index], y[4, index]
    v_rel = np.stack([vx, vy, hx * vx + hy * vy])
    y[6:9, index] = _dot(y[6:9, index], n) * n + _cross(n, v_rel) / p.radius


def land(y: np.ndarray, sp: SurfacePoint, index) -> None:
    """Inelastic landing of balls ``index``: the velocity into the skin along the normal is removed."""
    hx, hy = sp.hx[index], sp.hy[index]
    inv_s = 1.0 / np.sqrt(1.0 + hx * hx + hy * hy)
    n = np.stack([-hx * inv_s, -hy * inv_s, inv_s])
    rel = y[3:6, index].copy()
    rel[2] -= sp.ht[index]
    y[3:6, index] = y[3:6, index] - np.minimum(_dot(rel, n), 0.0) * n
