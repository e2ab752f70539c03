"""The ball's centre surface: the skin enveloped by the ball (against analytic envelopes), its
interpolation in space and time, stacked tables, and the errors."""

import math

import numpy as np
import pytest

from rads_model.ball_surface import (BallSurfaceError, CentreSurface, Grid, skin_grid, skin_heights, sphere_envelope,
                                     stack)

R = 0.03


def lattice(height, rows: int = 11, cols: int = 15, width: float = 0.53, depth: float = 0.38):
    x, y = np.meshgrid(np.linspace(0, width, cols), np.linspace(0, depth, rows))
    return np.stack([x, y, height(x, y)], axis=-1)


def inside(grid: Grid, margin: float = 2 * R):
    x, y = np.meshgrid(grid.x, grid.y)
    x_min, x_max, y_min, y_max = grid.bounds
    return x, y, (x > x_min + margin) & (x < x_max - margin) & (y > y_min + margin) & (y < y_max - margin)


def test_on_a_tilted_plane_the_centre_rides_one_radius_along_the_normal():
    # the centre of a ball on the plane z = s x is R along the normal: z = s x + R sqrt(1 + s^2)
    s = 0.2
    centres = lattice(lambda x, y: s * x)
    grid = skin_grid(centres, 0.005)
    heights = sphere_envelope(skin_heights(centres, grid), grid, R)
    x, _, mask = inside(grid)
    np.testing.assert_allclose(heights[mask], (s * x + R * math.hypot(1, s))[mask], atol=5e-6)
    surface = CentreSurface.static(centres, R, 0.005)
    point = surface.evaluate([0.2, 0.31], [0.1, 0.2], 0.0)
    np.testing.assert_allclose(point.hx, s, atol=2e-4)
    np.testing.assert_allclose(point.hy, 0, atol=2e-4)
    np.testing.assert_allclose(point.ht, 0, atol=1e-12)


def test_in_a_spherical_bowl_the_centre_moves_on_the_concentric_sphere():
    rb, cx, cy = 0.5, 0.265, 0.19
    centres = lattice(lambda x, y: rb - np.sqrt(rb ** 2 - (x - cx) ** 2 - (y - cy) ** 2))
    surface = CentreSurface.static(centres, R, 0.005)
    x, y = np.array([0.265, 0.3, 0.2]), np.array([0.19, 0.22, 0.15])
    q = np.sqrt((rb - R) ** 2 - (x - cx) ** 2 - (y - cy) ** 2)
    point = surface.evaluate(x, y, 0.0)
    np.testing.assert_allclose(point.h, rb - q, atol=2e-5)  # the skin spline through 165 cells is this close
    np.testing.assert_allclose(point.hx, (x - cx) / q, atol=2e-3)
    np.testing.assert_allclose(point.hy, (y - cy) / q, atol=2e-3)


def test_a_ball_wider_than_a_groove_bridges_it():
    # a groove 10 mm deep and about 30 mm wide under a 30 mm ball: it rests on the flanks, not the bottom
    def groove(x):
        return -0.01 * np.exp(-((x - 0.265) / 0.015) ** 2)

    centres = lattice(lambda x, y: groove(x), cols=57)
    grid = skin_grid(centres, 0.0025)
    skin = skin_heights(centres, grid)
    heights = sphere_envelope(skin, grid, R)
    column = int(np.argmin(np.abs(grid.x - 0.265)))
    # the exact envelope over the same skin, on a fine line of touching points across the groove
    line = Grid(grid.x[column] - R, grid.y[5], 2 * R / 20000, 1e-3, 20000, 1)
    p = line.x
    exact = (skin_heights(centres, line)[0] + np.sqrt(np.maximum(R ** 2 - (p - grid.x[column]) ** 2, 0))).max()
    assert heights[5, column] == pytest.approx(exact, abs=2e-5)  # the quadratic refinement on steep flanks
    assert heights[5, column] > skin[5, column] + R + 0.002  # well above "bottom + R"
    assert (heights >= skin + R - 1e-9).all()  # never below one radius over the skin under it


def test_in_time_the_surface_follows_the_cubic_through_its_samples():
    # a flat skin moving as a sin(2 pi u), sampled at 32 phases: H_t and H_tt match the derivatives
    a, f = 0.004, 2.0
    phases = np.arange(32) / 32
    snapshots = [lattice(lambda x, y, u=u: 0 * x + a * math.sin(2 * math.pi * u), rows=5, cols=5) for u in phases]
    surface = CentreSurface.from_centres(snapshots, phases, R, 0.02, periodic=True)
    t = np.linspace(0, 0.5, 7)
    point = surface.evaluate(np.full(7, 0.2), np.full(7, 0.2), t, f)
    w = 2 * math.pi * f
    np.testing.assert_allclose(point.h, R + a * np.sin(w * t), atol=a * 1e-4)
    np.testing.assert_allclose(point.ht, a * w * np.cos(w * t), atol=a * w * 1e-3)
    np.testing.assert_allclose(point.htt, -a * w * w * np.sin(w * t), atol=a * w * w * 5e-3)
    # one period later: the same (the phase, not the time)
    later = surface.evaluate(np.full(7, 0.2), np.full(7, 0.2), t + 1 / f, f)
    np.testing.assert_allclose(later.h, point.h, atol=1e-12)
    linear = CentreSurface.from_centres(snapshots, phases, R, 0.02, periodic=True, time_interpolation="linear")
    assert linear.evaluate([0.2], [0.2], [0.0], f).htt[0] == 0.0


@pytest.mark.parametrize("periodic", [True, False])
def test_a_long_series_fitted_in_bands_of_rows_is_the_series_fitted_at_once(monkeypatch, periodic):
    # the time spline is fitted a band of grid rows at a time (a long transient needs no full-size
    # temporaries): the bands give the coefficients of one fit
    import rads_model.ball_surface as ball_surface

    grid = Grid.covering(0.0, 0.2, 0.0, 0.15, 0.01)
    knots = np.arange(24) / 24 if periodic else np.linspace(0.0, 3.0, 24)
    data = np.random.default_rng(3).normal(size=(24, 4, grid.ny + 1, grid.nx + 1))
    whole = CentreSurface.from_node_data(grid, knots, data, R, periodic)
    monkeypatch.setattr(ball_surface, "_SPLINE_CHUNK_BYTES", data.nbytes // 5)
    banded = CentreSurface.from_node_data(grid, knots, data, R, periodic)
    np.testing.assert_array_equal(banded._flat, whole._flat)
    # and that fit is scipy's spline through the samples, at a node
    from scipy.interpolate import CubicSpline

    node_x, node_y = grid.x[3], grid.y[2]
    series = np.concatenate([data[:, 0, 2, 3], data[:1, 0, 2, 3]]) if periodic else data[:, 0, 2, 3]
    spline = CubicSpline(np.append(knots, 1.0) if periodic else knots, series,
                         bc_type="periodic" if periodic else "not-a-knot")
    at = np.linspace(0.0, 0.99 if periodic else 3.0, 9)
    here = whole.evaluate(np.full(9, node_x), np.full(9, node_y), at)
    np.testing.assert_allclose(here.h, spline(at), atol=1e-5)


def test_stacked_tables_each_answer_for_their_own_balls():
    flat = CentreSurface.static(lattice(lambda x, y: 0 * x), R, 0.01)
    raised = CentreSurface.static(lattice(lambda x, y: 0 * x + 0.01), R, 0.01)
    both = stack([flat, raised])
    point = both.evaluate([0.2, 0.2], [0.2, 0.2], 0.0, table=np.array([0, 1]))
    np.testing.assert_allclose(point.h, [R, R + 0.01], atol=1e-7)
    tilted = CentreSurface.static(lattice(lambda x, y: 0.1 * x), R, 0.005)
    with pytest.raises(BallSurfaceError, match="same grid"):
        stack([flat, tilted])


def test_tables_of_different_knots_stack_and_each_answers_as_alone():
    # a cycle of two periods (16 phases), one period (8 phases) and a transient (held at its ends)
    grid = Grid.covering(0.0, 0.2, 0.0, 0.15, 0.01)
    rng = np.random.default_rng(5)
    tables = [CentreSurface.from_node_data(grid, np.arange(16) / 16, rng.normal(size=(16, 4, grid.ny + 1, grid.nx + 1)),
                                           R, periodic=True),
              CentreSurface.from_node_data(grid, np.arange(8) / 8, rng.normal(size=(8, 4, grid.ny + 1, grid.nx + 1)),
                                           R, periodic=True),
              CentreSurface.from_node_data(grid, (np.arange(20) + 1) / 8, rng.normal(size=(20, 4, grid.ny + 1,
                                                                                          grid.nx + 1)), R)]
    both = stack(tables)
    assert both.tables == 3 and not both.is_static
    x, y = rng.uniform(0, 0.2, 30), rng.uniform(0, 0.15, 30)
    t = np.linspace(-0.5, 4.0, 30)  # beyond the transient's ends too: held there
    for k, alone in enumerate(tables):
        mine = both.evaluate(x, y, t, 0.7, 0.1, np.full(30, k))
        np.testing.assert_allclose(np.array(mine), np.array(alone.evaluate(x, y, t, 0.7, 0.1)), rtol=1e-12, atol=1e-12)
    uneven = CentreSurface.from_node_data(grid, [0.0, 0.1, 0.5], rng.normal(size=(3, 4, grid.ny + 1, grid.nx + 1)), R)
    with pytest.raises(BallSurfaceError, match="uniform knots"):
        stack([tables[1], uneven])


def test_bad_input_is_refused_with_the_reason():
    with pytest.raises(BallSurfaceError, match="shape"):
        skin_grid(np.zeros((3, 3)))
    with pytest.raises(BallSurfaceError, match="NaN"):
        CentreSurface.static(lattice(lambda x, y: x * np.nan), R)
    with pytest.raises(BallSurfaceError, match="radius"):
        CentreSurface.static(lattice(lambda x, y: 0 * x), 0.0)
    with pytest.raises(BallSurfaceError, match="spacing"):
        CentreSurface.static(lattice(lambda x, y: 0 * x), R, -1.0)
    snapshots = [lattice(lambda x, y: 0 * x)] * 2
    with pytest.raises(BallSurfaceError, match="increase"):
        CentreSurface.from_centres(snapshots, [0.0, 0.0], R)
    with pytest.raises(BallSurfaceError, match="phases"):
        CentreSurface.from_centres(snapshots, [0.0, 1.0], R, periodic=True)
