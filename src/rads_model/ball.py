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


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _unit(a, magnitude, fallback, floor):
    """a / |a|, or the fallback direction where |a| <= floor (zero if the fallback is zero too)."""
    fm = np.sqrt(_dot(fallback, fallback))
    use = magnitude > floor
    inv = 1.0 / np.where(use, magnitude, 1.0)
    inv_f = 1.0 / np.where(fm > _TINY, fm, np.inf)
    return tuple(np.where(use, a[i] * inv, fallback[i] * inv_f) for i in range(3))


def dynamics(p: BallParameters, mode: np.ndarray, y: np.ndarray, sp: SurfacePoint,
             limits: bool = False):
    """dy/dt (9, B) for balls in ``mode`` at states ``y`` (9, B) on the surface point ``sp``.

    With ``limits`` also the ``Limits`` the mode changes test.  Balls at rest ride the skin
    (a = (0, 0, A)), balls in flight fall, finished balls (``LEFT``, ``AT_FRAME``) do not move.
    """
    k, r, g = p.inertia_factor, p.radius, GRAVITY
    vx, vy = y[3], y[4]
    w = (y[6], y[7], y[8])
    hx, hy = sp.hx, sp.hy
    inv_s = 1.0 / np.sqrt(1.0 + hx * hx + hy * hy)
    n = (-hx * inv_s, -hy * inv_s, inv_s)
    big_a = sp.htt + 2 * (sp.hxt * vx + sp.hyt * vy) + sp.hxx * vx * vx + 2 * sp.hxy * vx * vy + sp.hyy * vy * vy
    nm = (g + big_a) * inv_s
    nm_pos = np.maximum(nm, 0.0)
    gdx = sp.hxx * vx + sp.hxy * vy + sp.hxt
    gdy = sp.hxy * vx + sp.hyy * vy + sp.hyt
    q = (hx * gdx + hy * gdy) * inv_s * inv_s
    ndot = (-gdx * inv_s - n[0] * q, -gdy * inv_s - n[1] * q, -n[2] * q)
    v_rel = (vx, vy, hx * vx + hy * vy)
    ez_t = (-n[2] * n[0], -n[2] * n[1], 1.0 - n[2] * n[2])
    udz = sp.htt + sp.hxt * vx + sp.hyt * vy
    w_n = _dot(w, n)
    n_x_ndot = _cross(n, ndot)
    gyro = k * r * w_n
    push = k * udz - g
    drive = tuple(gyro * n_x_ndot[i] + push * ez_t[i] for i in range(3))
    a_n = big_a * inv_s
    rest_push = tuple((1 + k) * big_a * ez_t[i] - drive[i] for i in range(3))
    # rolling
    speed = np.sqrt(_dot(v_rel, v_rel))
    e_v = _unit(v_rel, speed, tuple(-c for c in rest_push), REST_SPEED * 1e-3)
    resist = p.rolling_resistance * nm_pos
    roll_at = tuple((drive[i] - resist * e_v[i]) / (1 + k) for i in range(3))
    roll_acc = tuple(roll_at[i] + a_n * n[i] for i in range(3))
    roll_friction = tuple(roll_at[i] + g * ez_t[i] for i in range(3))
    dw_n = _dot(_cross(n, v_rel), ndot) / r
    rel_acc = (roll_acc[0], roll_acc[1], roll_acc[2] - udz)
    nd_x_v = _cross(ndot, v_rel)
    n_x_a = _cross(n, rel_acc)
    roll_dw = tuple(dw_n * n[i] + w_n * ndot[i] + (nd_x_v[i] + n_x_a[i]) / r for i in range(3))
    # slipping (only where a ball slips, or its limits are wanted)
    slipping_ = mode == SLIPPING
    if limits or slipping_.any():
        w_x_n = _cross(w, n)
        slip = tuple(v_rel[i] - r * w_x_n[i] for i in range(3))
        slip_speed = np.sqrt(_dot(slip, slip))
        e_s = _unit(slip, slip_speed, tuple(-c for c in roll_friction), SLIP_SPEED * 1e-3)
        kinetic = p.kinetic_friction * nm_pos
        slide_f = tuple(-kinetic * e_s[i] for i in range(3))
        slide_acc = tuple(slide_f[i] - g * ez_t[i] + a_n * n[i] for i in range(3))
        w_t = tuple(w[i] - w_n * n[i] for i in range(3))
        inv_wt = 1.0 / np.maximum(np.sqrt(_dot(w_t, w_t)), SPIN_SCALE)
        n_x_f = _cross(n, slide_f)
        slide_dw = tuple((-n_x_f[i] - resist * w_t[i] * inv_wt) / (k * r) for i in range(3))
    else:
        slide_acc = slide_dw = (0.0, 0.0, 0.0)
    # pick per mode
    rolling_ = mode == ROLLING
    stuck = mode == STUCK
    flying = mode == FLIGHT
    out = np.empty_like(y)
    moving = mode < LEFT
    out[0] = np.where(moving & ~stuck, vx, 0.0)
    out[1] = np.where(moving & ~stuck, vy, 0.0)
    out[2] = np.where(moving, y[5], 0.0)
    for i in range(3):
        contact_acc = np.where(rolling_, roll_acc[i], np.where(slipping_, slide_acc[i], 0.0))
        out[3 + i] = np.where(flying, -g if i == 2 else 0.0, contact_acc)
        out[6 + i] = np.where(rolling_, roll_dw[i], np.where(slipping_, slide_dw[i], 0.0))
    out[5] = np.where(stuck, big_a, out[5])
    if not limits:
        return out
    rest_friction = (big_a + g) * np.sqrt(_dot(ez_t, ez_t))
    return out, Limits(nm, speed, slip_speed, np.array(slip), np.sqrt(_dot(roll_friction, roll_friction)), rest_friction,
                       np.sqrt(_dot(rest_push, rest_push)), np.array(rest_push))


def on_surface(y: np.ndarray, sp: SurfacePoint, index) -> None:
    """Put balls ``index`` on the centre surface: z = H, v_z = H_t + grad(H).v_h (in place)."""
    y[2, index] = sp.h[index]
    y[5, index] = sp.ht[index] + sp.hx[index] * y[3, index] + sp.hy[index] * y[4, index]


def roll_spin(p: BallParameters, y: np.ndarray, sp: SurfacePoint, index) -> None:
    """Spin of balls ``index`` rolling at their velocity: w_t = n x v_rel / R, w_n kept (in place)."""
    hx, hy = sp.hx[index], sp.hy[index]
    inv_s = 1.0 / np.sqrt(1.0 + hx * hx + hy * hy)
    n = (-hx * inv_s, -hy * inv_s, inv_s)
    vx, vy = y[3, index], y[4, index]
    v_rel = (vx, vy, hx * vx + hy * vy)
    w_n = _dot((y[6, index], y[7, index], y[8, index]), n)
    n_x_v = _cross(n, v_rel)
    for i in range(3):
        y[6 + i, index] = w_n * n[i] + n_x_v[i] / p.radius


def land(y: np.ndarray, sp: SurfacePoint, index) -> None:
    """Inelastic landing of balls ``index``: the velocity into the skin along the normal is removed."""
    hx, hy = sp.hx[index], sp.hy[index]
    inv_s = 1.0 / np.sqrt(1.0 + hx * hx + hy * hy)
    n = (-hx * inv_s, -hy * inv_s, inv_s)
    rel = (y[3, index], y[4, index], y[5, index] - sp.ht[index])
    into = np.minimum(_dot(rel, n), 0.0)
    for i in range(3):
        y[3 + i, index] = y[3 + i, index] - into * n[i]
