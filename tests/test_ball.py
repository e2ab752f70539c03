"""The ball on the skin against physics derived here: rest, energy, stiction and slip thresholds,
loss of contact, the frame's edge, and no NaN at the extremes."""

import math

import numpy as np
import pytest

from rads_model.ball import (AT_FRAME, FLIGHT, GRAVITY, LEFT, ROLLING, SLIPPING, STUCK, BallError, BallParameters,
                             dynamics, on_surface, roll_spin)
from rads_model.ball_sim import BallState, Wave, simulate_events, simulate_fixed, start_at_rest
from rads_model.ball_surface import CentreSurface

R = 0.03
SIZE = 0.6


def lattice(height, cells: int = 13, size: float = SIZE) -> np.ndarray:
    """Cell centres (cells, cells, 3) over a size x size square with z = height(x, y)."""
    axis = np.linspace(0.0, size, cells)
    x, y = np.meshgrid(axis, axis)
    return np.stack([x, y, height(x, y)], axis=-1)


def static(height, radius: float = R, spacing: float = 0.01) -> CentreSurface:
    return CentreSurface.static(lattice(height), radius, spacing)


def ball(**changes) -> BallParameters:
    values = dict(radius=R, mass=0.008, inertia_factor=0.4, static_friction=0.3, kinetic_friction=0.3,
                  rolling_resistance=0.02)
    values.update(changes)
    return BallParameters(**values)


def test_a_ball_at_rest_on_a_flat_static_skin_stays_put_and_nothing_is_stepped():
    surface = static(lambda x, y: 0 * x)
    p = ball()
    start = start_at_rest(p, surface, [[0.3, 0.25]])
    assert start.mode[0] == STUCK
    assert start.y[2, 0] == pytest.approx(R, abs=1e-9)  # the centre one radius above the skin
    fixed = simulate_fixed(p, surface, start, 5.0, 0.002)
    events = simulate_events(p, surface, start, 5.0)
    for run in (fixed, events):
        assert run.steps == 0
        assert run.t[-1] == pytest.approx(5.0)
        np.testing.assert_allclose(run.xy[:, 0], [[0.3, 0.25]] * len(run.t), atol=1e-12)


def bowl(radius_of_bowl: float = 1.0):
    centre = SIZE / 2
    return lambda x, y: radius_of_bowl - np.sqrt(radius_of_bowl ** 2 - (x - centre) ** 2 - (y - centre) ** 2)


def energy(p: BallParameters, y: np.ndarray) -> np.ndarray:
    """Per unit mass: g z + |v|^2 / 2 + k R^2 |w|^2 / 2 (translation and spin)."""
    return GRAVITY * y[:, 2] + 0.5 * (y[:, 3:6] ** 2).sum(1) + 0.5 * p.inertia_factor * R ** 2 * (y[:, 6:9] ** 2).sum(1)


def test_a_ball_rolling_in_a_static_bowl_keeps_its_energy_to_the_integrators_order():
    # Rolling resistance off: energy is conserved.  The ball circles the bowl (started 50 mm off the
    # centre at 80 mm/s across), so it never turns back and RK4 shows its own order: the drift falls
    # by 2^4 when the step halves.
    p = ball(rolling_resistance=0.0)
    surface = static(bowl())
    y = start_at_rest(p, surface, [[0.35, 0.3]]).y.copy()
    y[4] = 0.08
    point = surface.evaluate(y[0], y[1], 0.0)
    on_surface(y, point, slice(None))
    roll_spin(p, y, point, slice(None))
    start = BallState(0.0, y, np.array([ROLLING]))
    drift = {}
    for dt in (0.02, 0.01):
        run = simulate_fixed(p, surface, start, 3.0, dt)
        assert set(run.mode[:, 0]) == {ROLLING}
        e = energy(p, run.y[:, :, 0])
        drift[dt] = np.abs(e - e[0]).max()
    scale = 0.5 * 1.4 * 0.08 ** 2  # the kinetic energy per mass
    assert drift[0.01] < 1e-8 * scale * 1e3
    assert 8 < drift[0.02] / drift[0.01] < 32  # fourth order
    reference = simulate_events(p, surface, start, 3.0, rtol=1e-9, atol=1e-12)
    e = energy(p, reference.y[:, :, 0])
    assert np.abs(e - e[0]).max() < 1e-5 * scale


def test_small_oscillations_in_a_bowl_have_the_rolling_pendulum_period():
    # the centre moves on a sphere of radius Rb - R; rolling adds k to the inertia:
    # T = 2 pi sqrt((1 + k) (Rb - R) / g)
    p = ball(rolling_resistance=0.0)
    surface = static(bowl(), spacing=0.005)
    start = start_at_rest(p, surface, [[0.32, 0.3]])
    run = simulate_events(p, surface, start, 5.0, record_dt=0.001)
    x = run.y[:, 0, 0] - SIZE / 2
    crossings = run.t[np.flatnonzero(np.diff(np.sign(x)))]
    period = 2 * np.diff(crossings).mean()
    assert period == pytest.approx(2 * math.pi * math.sqrt(1.4 * (1.0 - R) / GRAVITY), rel=5e-3)


def _crossing_times(t: np.ndarray, x: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Times x crosses 0, each on the cubic Hermite through the samples and velocities around it
    (accurate to the step's fourth power, like the integrator)."""
    times = []
    for i in np.flatnonzero(np.sign(x[:-1]) * np.sign(x[1:]) < 0):
        h = t[i + 1] - t[i]
        p0, p1, m0, m1 = x[i], x[i + 1], v[i] * h, v[i + 1] * h
        cubic = [2 * p0 - 2 * p1 + m0 + m1, -3 * p0 + 3 * p1 - 2 * m0 - m1, m0, p0]
        roots = np.roots(cubic)
        s = min(r.real for r in roots if abs(r.imag) < 1e-9 and -1e-9 <= r.real <= 1 + 1e-9)
        times.append(t[i] + s * h)
    return np.array(times)


def test_the_fixed_step_well_period_converges_at_rk4s_order_through_the_turning_points():
    # Released 5 mm up a trough (no rolling resistance: nothing can hold it at a turning point),
    # the ball turns back twice a period.  Stopping it there costs up to a step per reversal, so
    # the period's error would only halve with the step; rolling through, it falls by 2^4.
    p = ball(rolling_resistance=0.0)
    trough = static(lambda x, y: 1.0 - np.sqrt(1.0 - (x - SIZE / 2) ** 2) + 0 * y, spacing=0.005)
    start = start_at_rest(p, trough, [[SIZE / 2 + 0.005, 0.3]])
    assert start.mode[0] == ROLLING

    def period(dt: float) -> float:
        run = simulate_fixed(p, trough, start, 3.0, dt)
        assert set(run.mode[1:, 0]) == {ROLLING}  # never put at rest
        crossings = _crossing_times(run.t, run.y[:, 0, 0] - SIZE / 2, run.y[:, 3, 0])
        return 2 * (crossings[-1] - crossings[0]) / (len(crossings) - 1)

    reference = period(0.001)
    errors = [abs(period(dt) - reference) for dt in (0.008, 0.004, 0.002)]
    assert errors[0] / errors[1] >= 4 and errors[1] / errors[2] >= 4, errors
    assert errors[2] < 1e-6 * reference


def on_slope(p: BallParameters, slope: float, duration: float = 0.5, integrator: str = "fixed"):
    surface = static(lambda x, y: slope * x)
    start = start_at_rest(p, surface, [[0.55, 0.3]])  # rolls towards -x, and stays on the skin for 0.5 s
    if integrator == "fixed":
        return start, simulate_fixed(p, surface, start, duration, 0.002, record_dt=0.01)
    return start, simulate_events(p, surface, start, duration, record_dt=0.01)


def along_slope_acceleration(run, slope: float) -> float:
    """a from s(t) = a t^2 / 2 along the slope (the ball moves down it, towards -x)."""
    s = -(run.y[:, 0, 0] - run.y[0, 0, 0]) * math.hypot(1.0, slope)
    t = run.t - run.t[0]
    return float(np.polyfit(t, s, 2)[0] * 2)


@pytest.mark.parametrize("integrator", ["fixed", "events"])
def test_stiction_holds_a_ball_below_the_rolling_resistance_slope_and_releases_it_above(integrator):
    # At rest on a slope theta the ball needs a resistance g sin(theta) against c_rr g cos(theta):
    # it stays while tan(theta) <= c_rr (friction mu_s is larger here), and then rolls with
    # (1 + k) a = g (sin(theta) - c_rr cos(theta)).
    c_rr = 0.05
    p = ball(rolling_resistance=c_rr)
    start, run = on_slope(p, 0.9 * c_rr, integrator=integrator)
    assert start.mode[0] == STUCK and run.steps == 0
    slope = 1.1 * c_rr
    start, run = on_slope(p, slope, integrator=integrator)
    assert start.mode[0] == ROLLING and set(run.mode[:, 0]) == {ROLLING}
    theta = math.atan(slope)
    expected = GRAVITY * (math.sin(theta) - c_rr * math.cos(theta)) / 1.4
    assert along_slope_acceleration(run, slope) == pytest.approx(expected, rel=1e-3)


@pytest.mark.parametrize("integrator", ["fixed", "events"])
def test_a_ball_slips_where_rolling_would_need_more_than_static_friction(integrator):
    # Rolling down a slope needs friction f = k / (1 + k) m g sin(theta) <= mu_s m g cos(theta), so it
    # rolls while tan(theta) <= mu_s (1 + k) / k (0.35 for mu_s 0.1, k 0.4) and slips beyond it:
    # a = g (sin - mu_k cos), spin-up rate mu_k g cos / (k R).
    mu = 0.1
    p = ball(static_friction=mu, kinetic_friction=mu, rolling_resistance=0.0)
    slope = 0.3
    start, run = on_slope(p, slope, integrator=integrator)
    assert set(run.mode[:, 0]) == {ROLLING}
    theta = math.atan(slope)
    assert along_slope_acceleration(run, slope) == pytest.approx(GRAVITY * math.sin(theta) / 1.4, rel=1e-3)
    slope = 0.5
    start, run = on_slope(p, slope, integrator=integrator)
    assert start.mode[0] == SLIPPING and set(run.mode[:, 0]) == {SLIPPING}
    theta = math.atan(slope)
    assert along_slope_acceleration(run, slope) == pytest.approx(
        GRAVITY * (math.sin(theta) - mu * math.cos(theta)), rel=1e-3)
    spin = np.linalg.norm(run.y[:, 6:9, 0], axis=1)
    rate = np.polyfit(run.t, spin, 1)[0]
    assert rate == pytest.approx(mu * GRAVITY * math.cos(theta) / (0.4 * R), rel=1e-3)


def falling_skin(acceleration: float, duration: float = 0.3) -> CentreSurface:
    """A flat skin at z = -a t^2 / 2 (time samples every 10 ms; the cubic in time is exact)."""
    times = np.arange(0.0, duration + 1e-9, 0.01)
    snapshots = [lattice(lambda x, y, t=t: 0 * x - 0.5 * acceleration * t * t, cells=5) for t in times]
    return CentreSurface.from_centres(snapshots, times, R, spacing=0.02)


@pytest.mark.parametrize("integrator", ["fixed", "events"])
def test_a_skin_dropped_faster_than_gravity_loses_the_ball_which_then_falls_freely(integrator):
    p = ball()
    surface = falling_skin(2 * GRAVITY)
    start = start_at_rest(p, surface, [[0.3, 0.3]])
    assert start.mode[0] == FLIGHT  # N / m = g - 2 g < 0 at once
    run = (simulate_fixed(p, surface, start, 0.25, 0.001, record_dt=0.01) if integrator == "fixed"
           else simulate_events(p, surface, start, 0.25, record_dt=0.01))
    assert set(run.mode[:, 0]) == {FLIGHT}
    np.testing.assert_allclose(run.y[:, 2, 0], R - 0.5 * GRAVITY * run.t ** 2, atol=1e-9)
    skin = -0.5 * 2 * GRAVITY * run.t ** 2
    assert (run.y[:, 2, 0] - R >= skin - 1e-8).all()  # the surface is stored in float32


def test_a_skin_dropped_slower_than_gravity_carries_the_ball_with_less_weight():
    p = ball()
    a = 0.5 * GRAVITY
    surface = falling_skin(a)
    start = start_at_rest(p, surface, [[0.3, 0.3]])
    run = simulate_fixed(p, surface, start, 0.25, 0.001, record_dt=0.01)
    assert set(run.mode[:, 0]) == {STUCK}
    np.testing.assert_allclose(run.y[:, 2, 0], R - 0.5 * a * run.t ** 2, atol=1e-9)
    sp = surface.evaluate(start.y[0], start.y[1], 0.1)
    limits = dynamics(p, start.mode, start.y, sp, limits=True)[1]
    assert limits.normal_per_mass[0] == pytest.approx(GRAVITY - a, rel=1e-6)  # float32 surface


def test_a_ball_thrown_by_a_shaking_skin_flies_and_lands_without_sinking_in():
    # z = A cos(2 pi f t): the skin accelerates down faster than g near its crests when A (2 pi f)^2 > g
    f, amplitude = 5.0, 2 * GRAVITY / (2 * math.pi * 5.0) ** 2
    phases = np.arange(32) / 32
    snapshots = [lattice(lambda x, y, u=u: 0 * x + amplitude * math.cos(2 * math.pi * u), cells=5) for u in phases]
    surface = CentreSurface.from_centres(snapshots, phases, R, spacing=0.02, periodic=True)
    p = ball()
    wave = Wave.of(1, rate=f)
    start = start_at_rest(p, surface, [[0.3, 0.3]], 0.0, wave)
    run = simulate_fixed(p, surface, start, 0.6, 0.0005, wave, record_dt=0.0005)
    kinds = {e[3] for e in run.events}
    assert FLIGHT in kinds and (STUCK in kinds or ROLLING in kinds or SLIPPING in kinds)
    assert np.isfinite(run.y).all()
    skin = surface.evaluate(run.y[:, 0, 0], run.y[:, 1, 0], run.t, f).h
    assert (run.y[:, 2, 0] >= skin - 1e-4).all()  # a landing is caught within one step
    flying = run.mode[:, 0] == FLIGHT
    # in flight the ball only falls: between samples its vertical velocity drops by g dt
    both = flying[1:] & flying[:-1]
    np.testing.assert_allclose(np.diff(run.y[:, 5, 0])[both], -GRAVITY * 0.0005, rtol=1e-6)


@pytest.mark.parametrize("integrator", ["fixed", "events"])
def test_a_ball_rolling_off_the_frame_leaves_the_surface_when_its_centre_crosses_the_edge(integrator):
    slope = -0.2  # downhill towards x_max
    p = ball(rolling_resistance=0.0)
    surface = static(lambda x, y: slope * x)
    start = start_at_rest(p, surface, [[0.5, 0.3]])
    theta = math.atan(-slope)
    a_x = GRAVITY * math.sin(theta) / 1.4 * math.cos(theta)
    t_edge = math.sqrt(2 * (SIZE - 0.5) / a_x)
    if integrator == "fixed":
        run = simulate_fixed(p, surface, start, 0.5, 0.001)
        tolerance = 0.0011
    else:
        run = simulate_events(p, surface, start, 0.5)
        tolerance = 1e-6
    ((_, t_left, _, mode),) = run.events
    assert mode == LEFT and t_left == pytest.approx(t_edge, abs=tolerance)
    assert run.final.mode[0] == LEFT
    stopping = BallParameters(R, 0.008, 0.4, 0.3, 0.3, 0.0, edge="stop")
    run = simulate_events(stopping, surface, start_at_rest(stopping, surface, [[0.5, 0.3]]), 0.5)
    assert run.final.mode[0] == AT_FRAME
    assert run.final.y[0, 0] == pytest.approx(SIZE, abs=1e-6) and not run.final.y[3:, 0].any()


EXTREMES = {
    "no friction at all": (dict(static_friction=0.0, kinetic_friction=0.0, rolling_resistance=0.0), R, None),
    "huge friction": (dict(static_friction=1e6, kinetic_friction=1e6, rolling_resistance=0.5), R, None),
    "tiny ball": (dict(radius=0.001), 0.001, None),
    "huge ball": (dict(radius=0.5), 0.5, None),
    "50 Hz wave": ({}, R, 50.0),
}


@pytest.mark.parametrize("name", EXTREMES)
def test_no_nan_at_the_extremes(name):
    changes, radius, frequency = EXTREMES[name]
    p = ball(**changes)
    if frequency is None:
        surface = CentreSurface.static(lattice(bowl(2.0)), radius, 0.01)
        wave = Wave.of(1)
    else:  # a bump travelling along x at 50 Hz
        phases = np.arange(16) / 16
        snapshots = [lattice(lambda x, y, u=u: 0.003 * np.sin(2 * np.pi * (x / 0.1 - u))) for u in phases]
        surface = CentreSurface.from_centres(snapshots, phases, radius, spacing=0.01, periodic=True)
        wave = Wave.of(1, rate=frequency)
    start = start_at_rest(p, surface, [[0.36, 0.31]], 0.0, wave)
    fixed = simulate_fixed(p, surface, start, 0.3, 0.001, wave)
    events = simulate_events(p, surface, start, 0.05 if frequency else 0.3, wave, rtol=1e-6, atol=1e-9)
    for run in (fixed, events):
        assert np.isfinite(run.y).all() and np.isfinite(run.final.y).all()
        assert run.final.mode[0] in (STUCK, ROLLING, SLIPPING, FLIGHT, LEFT)


def test_invalid_balls_and_starts_are_refused_with_the_reason():
    with pytest.raises(BallError, match="radius"):
        ball(radius=0.0)
    with pytest.raises(BallError, match="kinetic_friction"):
        ball(static_friction=0.1, kinetic_friction=0.2)
    with pytest.raises(BallError, match="edge"):
        ball(edge="bounce")
    surface = static(lambda x, y: 0 * x)
    with pytest.raises(BallError, match="off the surface"):
        start_at_rest(ball(), surface, [[0.7, 0.3]])
    with pytest.raises(BallError, match="finite"):
        start_at_rest(ball(), surface, [[math.nan, 0.3]])
    state = start_at_rest(ball(), surface, [[0.3, 0.3]])
    with pytest.raises(BallError, match="time step"):
        simulate_fixed(ball(), surface, state, 1.0, 0.0)
    two = BallState(0.0, np.repeat(state.y, 2, axis=1), np.repeat(state.mode, 2))
    with pytest.raises(BallError, match="one ball"):
        simulate_events(ball(), surface, two, 1.0)
