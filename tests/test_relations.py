import math

import numpy as np
import pytest
from hypothesis import given, strategies as st

from rads_model import relations as r


def test_angle_law_round_trip_and_paper_values():
    assert r.theta_deg_from_alpha(1.0) == pytest.approx(10.0)
    assert r.alpha_from_theta_deg(10.0) == pytest.approx(1.0)
    alphas = np.linspace(0.5, 2.0, 7)
    np.testing.assert_allclose(r.alpha_from_theta_deg(r.theta_deg_from_alpha(alphas)), alphas)


def test_tolerance_and_die_off_for_the_paper_cell():
    dphi = r.neighbour_tolerance_rad(3.5, 35.0)  # b/L = 0.1
    assert math.degrees(dphi) == pytest.approx(11.537, abs=1e-3)
    assert r.die_off_cells(math.radians(60.0), dphi) == 5  # not the authors' mixed-unit 297


def test_extremes_of_backlash():
    assert r.neighbour_tolerance_rad(0.0, 35.0) == 0.0
    assert r.die_off_cells(1.0, 0.0) == math.inf  # rigid: reaches everything
    assert r.neighbour_tolerance_rad(17.5, 35.0) == math.inf  # 2b/L = 1: decoupled
    assert r.die_off_cells(1.0, math.inf) == 0


def test_curvature_and_bend_limit():
    phi = r.bend_limit_rad(3.5, 6.0)
    assert phi == pytest.approx(math.atan(3.5 / 6.0))
    assert r.max_curvature_per_m(3.5e-3, 6e-3, 35e-3) == pytest.approx(math.sin(phi) / 35e-3)
    assert r.max_curvature_per_m(0.0, 6e-3, 35e-3) == 0.0


@given(st.floats(-100, 100), st.floats(0, 50))
def test_dead_zone_is_zero_inside_and_slope_one_outside(x, b):
    y = r.dead_zone_coupling(x, b)
    if abs(x) <= b:
        assert y == 0.0
    else:
        assert y == pytest.approx(x - math.copysign(b, x))


@pytest.mark.parametrize("call", [
    lambda: r.neighbour_tolerance_rad(float("nan"), 35.0),
    lambda: r.neighbour_tolerance_rad(1.0, 0.0),
    lambda: r.neighbour_tolerance_rad(-1.0, 35.0),
    lambda: r.dead_zone_coupling(np.array([1.0, np.inf]), 0.1),
    lambda: r.alpha_from_theta_deg(float("nan")),
    lambda: r.die_off_cells(1.0, float("nan")),
    lambda: r.bend_limit_rad(1.0, 0.0),
])
def test_bad_input_raises_value_error_not_nan(call):
    with pytest.raises(ValueError):
        call()
