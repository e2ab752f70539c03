"""The regime classifier on constructed trajectories, and the wave's direction from rows and lags."""

import math

import numpy as np
import pytest

from rads_model.regimes import RegimeError, Thresholds, classify, wave_direction

T = np.linspace(0.0, 10.0, 501)
UP = np.array([0.0, 1.0])


def path(x, y):
    return np.column_stack([np.broadcast_to(x, T.shape), np.broadcast_to(y, T.shape)])


def test_a_ball_that_stays_within_the_static_threshold_is_static_and_says_where():
    wobble = 0.001 * np.sin(2 * np.pi * 3 * T)
    motion = classify(T, path(0.25 + wobble, 0.19), UP)
    assert motion.regime == "static"
    assert motion.where == pytest.approx((0.25, 0.19), abs=1e-4)
    # a ball that rolled into a dip and stayed there is static too, where it stayed
    settle = np.minimum(T, 2.0) * 0.02
    assert classify(T, path(0.25, 0.19 + settle), UP).regime == "static"
    assert classify(T, path(0.25, 0.19 + settle), UP).where[1] == pytest.approx(0.23)


def test_a_drift_along_the_wave_follows_it_and_against_it_rolls_back():
    drift = 0.012 * T  # 120 mm in 10 s, with a 10 mm oscillation on top
    y = 0.19 + drift + 0.01 * np.sin(2 * np.pi * 0.5 * T)
    forward = classify(T, path(0.25, y), UP)
    assert forward.regime == "follows"
    assert forward.along_wave == pytest.approx(y[-1] - y[0])
    assert forward.mean_velocity == pytest.approx((0.0, (y[-1] - y[0]) / 10.0))
    assert forward.amplitude == pytest.approx(0.01, rel=0.05)
    assert classify(T, path(0.25, y), -UP).regime == "rolls_back"


def test_motion_without_net_drift_is_back_and_forth_with_its_amplitude():
    y = 0.19 + 0.05 * np.sin(2 * np.pi * 0.3 * T)
    motion = classify(T, path(0.25, y), UP)
    assert motion.regime == "back_and_forth"
    assert motion.amplitude == pytest.approx(0.05, rel=0.02)
    # a drift smaller than the oscillation is still back and forth
    assert classify(T, path(0.25, y + 0.004 * T), UP).regime == "back_and_forth"
    # without a wave direction a drift cannot follow or roll back
    assert classify(T, path(0.25, 0.19 + 0.012 * T), np.zeros(2)).regime == "back_and_forth"


def test_a_ball_that_left_the_surface_leaves_whatever_it_did_before():
    motion = classify(T, path(0.25, 0.19 + 0.012 * T), UP, left_at=4.2)
    assert motion.regime == "leaves" and motion.left_at == 4.2


def test_thresholds_move_the_boundaries():
    y = 0.19 + 0.002 * np.sin(2 * np.pi * T)
    assert classify(T, path(0.25, y), UP).regime == "static"
    assert classify(T, path(0.25, y), UP, thresholds=Thresholds(static=0.001)).regime == "back_and_forth"


def test_the_wave_direction_from_row_positions_and_lags():
    rows = np.array([[0.26, 0.08], [0.26, 0.19], [0.26, 0.30]])
    third = 1 / 3
    assert wave_direction(rows, [0, third, 2 * third]) == pytest.approx([0, 1])  # 012: rows in order
    assert wave_direction(rows, [0, 2 * third, third]) == pytest.approx([0, -1])  # 021: each row a third earlier
    # 102 fires row 1, then 0, then 2: lags 1/3, 0, 2/3, steps -1/3 and 2/3 = -1/3 wrapped: backwards
    assert wave_direction(rows, [third, 0, 2 * third]) == pytest.approx([0, -1])
    assert wave_direction(rows, [2 * third, 0, third]) == pytest.approx([0, 1])  # 120: 012 a third later
    assert wave_direction(rows, [0, 0, 0]) == pytest.approx([0, 0])  # all together: standing
    assert wave_direction(rows[:2], [0, 0.5]) == pytest.approx([0, 0])  # half a period: no direction
    assert wave_direction(rows[::-1], [2 * third, third, 0]) == pytest.approx([0, 1])  # order of the input rows


def test_bad_trajectories_are_refused():
    with pytest.raises(RegimeError, match="NaN"):
        classify(T, path(math.nan, 0.1), UP)
    with pytest.raises(RegimeError, match="increase"):
        classify(T[::-1], path(0.1, 0.1), UP)
    with pytest.raises(RegimeError, match="positions"):
        classify(T, np.zeros((3, 2)), UP)
    with pytest.raises(RegimeError, match="thresholds"):
        Thresholds(static=0.0)
