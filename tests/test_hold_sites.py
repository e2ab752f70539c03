"""Hold sites: each servo's well on the 11x15 ball bench, checked against the ball's own dynamics."""

import math

import numpy as np
import pytest

from conftest import SCENES
from rads_model.ball import STUCK, BallParameters
from rads_model.ball_sim import simulate_fixed, start_at_rest
from rads_model.hold_sites import HoldSiteError, hold_sites, pose_surface, site_pose
from rads_model.scene import load_scene

SCENE = load_scene(SCENES / "lattice_11x15_ball.yaml")
SIDE_M = SCENE.cell.side_mm * 1e-3


@pytest.fixture(scope="module")
def sites():
    return hold_sites(SCENE)


def test_a_site_per_servo_its_pose_opening_only_that_servo(sites):
    assert [s.name for s in sites] == [a.name for a in SCENE.expanding_actuators]
    for site in sites:
        pose = dict(site.servo_deg)
        assert pose == site_pose(SCENE, site.name)
        others = {v for name, v in pose.items() if name != site.name}
        assert others == {SCENE.sequence.centre_deg}
        assert pose[site.name] == SCENE.sequence.centre_deg + SCENE.sequence.amplitude_deg


def test_each_well_lies_at_its_servo_and_is_a_minimum(sites):
    for site in sites:
        actuator = SCENE.actuator(site.name)
        cell_xy = np.array([(actuator.cell[1] + 0.5) * SIDE_M, (actuator.cell[0] + 0.5) * SIDE_M])
        assert np.abs(np.array(site.rest_xy_m) - cell_xy).max() < SIDE_M / 2, site  # within its own cell
        assert site.depth_m > 3e-3, site  # millimetres deep: a ball held there needs a push to leave
        surface = pose_surface(SCENE, dict(site.servo_deg))
        x, y = site.rest_xy_m
        point = surface.evaluate(x, y, 0.0)
        assert math.hypot(point.hx[0], point.hy[0]) < 1e-3  # level at the bottom
        assert point.hxx[0] > 0 and point.hxx[0] * point.hyy[0] - point.hxy[0] ** 2 > 0  # a bowl


@pytest.mark.parametrize("name, offset_mm", [("row1_centre", (0.0, -45.0)), ("row0_left", (40.0, 20.0)),
                                             ("row2_right", (-30.0, -30.0))])
def test_a_ball_released_in_the_basin_comes_to_rest_at_the_site(sites, name, offset_mm):
    """The ball's integrator, not the minimization that found the site: released at rest 42-45 mm
    away on the standing skin, it rolls in and stops within its stiction zone of the bottom."""
    site = next(s for s in sites if s.name == name)
    surface = pose_surface(SCENE, dict(site.servo_deg))
    ball = BallParameters.from_scene(SCENE.ball)
    start_xy = np.array(site.rest_xy_m) + np.array(offset_mm) * 1e-3
    run = simulate_fixed(ball, surface, start_at_rest(ball, surface, [start_xy]), 8.0, 0.002, record_dt=0.1)
    end = run.y[-1, :2, 0]
    assert run.mode[-1, 0] == STUCK
    assert np.hypot(*(end - site.rest_xy_m)) < 5e-3, (end, site.rest_xy_m)
    assert np.hypot(*(run.y[:, :2, 0] - site.rest_xy_m).T).max() < 1.3 * np.hypot(*offset_mm) * 1e-3  # no escape


def test_a_scene_without_a_ball_has_no_hold_sites():
    with pytest.raises(HoldSiteError, match="need a ball"):
        hold_sites(load_scene(SCENES / "lattice_8x11_airfoil.yaml"))
