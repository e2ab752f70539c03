"""Hold sites: each servo's well on the 11x15 ball bench, checked against the ball's own dynamics."""

import math

import numpy as np
import pytest

from conftest import SCENES
from rads_model.ball import STUCK, BallParameters
from rads_model.ball_sim import simulate_fixed, start_at_rest
from rads_model.hold_sites import HoldSiteError, hold_sites, pose_surface, release_poses, route, site_pose
from rads_model.lattice_model import LatticeModel
from rads_model.scene import load_scene

SCENE = load_scene(SCENES / "lattice_11x15_ball.yaml")
SIDE_M = SCENE.cell.side_mm * 1e-3


@pytest.fixture(scope="module")
def sites():
    return hold_sites(SCENE)


SERVOS = [a.name for a in SCENE.expanding_actuators]


def test_a_site_per_servo_its_pose_opening_only_that_servo_then_the_columns_and_rows_of_servos(sites):
    groups = {"column 3 servos": ("row0_left", "row1_left", "row2_left"),
              "column 7 servos": ("row0_centre", "row1_centre", "row2_centre"),
              "column 11 servos": ("row0_right", "row1_right", "row2_right"),
              "row 2 servos": ("row0_left", "row0_centre", "row0_right"),
              "row 5 servos": ("row1_left", "row1_centre", "row1_right"),
              "row 8 servos": ("row2_left", "row2_centre", "row2_right")}
    assert [s.name for s in sites] == SERVOS + list(groups)
    for site in sites:
        pose = dict(site.servo_deg)
        members = groups.get(site.name, (site.name,))
        assert pose == site_pose(SCENE, members)
        assert {v for name, v in pose.items() if name not in members} == {SCENE.sequence.centre_deg}
        assert {pose[m] for m in members} == {SCENE.cell.angle_max_deg} == {60.0}  # fully open


def test_each_well_lies_at_its_servo_and_is_a_minimum(sites):
    for site in sites[:len(SERVOS)]:
        actuator = SCENE.actuator(site.name)
        cell_xy = np.array([(actuator.cell[1] + 0.5) * SIDE_M, (actuator.cell[0] + 0.5) * SIDE_M])
        assert np.abs(np.array(site.rest_xy_m) - cell_xy).max() < SIDE_M / 2, site  # within its own cell
        assert site.depth_m > 8e-3, site  # about a centimetre deep: a ball held there needs a push to leave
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


def test_the_release_sets_the_cells_backlash_left_open_around_a_servo_back_to_the_centre():
    """The play operator's own state: after a site's pose and back to the centre, rings of cells stay
    open around the servo; after the release poses every cell is back at the centre angle (also for
    a column of servos opened and released together, whose rings overlap)."""
    centre = math.radians(SCENE.sequence.centre_deg)
    for name in ("row1_centre", "row0_left", ("row0_left", "row1_left", "row2_left")):
        closed = LatticeModel(SCENE)
        closed.command({n: math.radians(v) for n, v in site_pose(SCENE, name).items()})
        closed.command({m: centre for m in ((name,) if isinstance(name, str) else name)})
        assert np.degrees(closed.cell_angles_rad).max() > 40.0  # the rings left open: 41.5 and 36.9 deg
        model = LatticeModel(SCENE)
        model.command({n: math.radians(v) for n, v in site_pose(SCENE, name).items()})
        release = release_poses(SCENE, name)
        members = (name,) if isinstance(name, str) else name
        for member in members:
            assert [dict(p.servo_deg)[member] for p in release] == pytest.approx([6.93, 41.54, 35.77, 30.0], abs=0.01)
        for pose in release:
            assert {n for n, v in pose.servo_deg if v != SCENE.sequence.centre_deg} <= set(members)
            model.command(pose.targets_rad())
        np.testing.assert_allclose(model.cell_angles_rad, centre, atol=1e-12)


def test_each_well_draws_in_the_ball_resting_at_the_sites_one_row_up_and_down(sites):
    """On the 11x15 bench the servos of a column are 113 mm apart and their wells' basins reach each
    other's sites steeply; along a row (150 mm) a single servo's slopes are marginal and not counted,
    but a whole column's valley draws in the middle site of the next column."""
    reaches = {s.name: set(s.reaches) for s in sites}
    for column, index in (("left", 3), ("centre", 7), ("right", 11)):
        single = {n for n in reaches[f"row1_{column}"] if not n.endswith("servos")}
        assert single == {f"row0_{column}", f"row2_{column}"}
        for row in ("row0", "row2"):
            assert f"row1_{column}" in reaches[f"{row}_{column}"]
            assert not {n for n in reaches[f"{row}_{column}"] if not n.endswith("servos")} - {f"row1_{column}"}
        assert f"column {index} servos" in reaches[f"row1_{column}"]
    assert {"row1_left", "row1_right"} <= reaches["column 7 servos"]
    assert "row1_centre" in reaches["column 3 servos"] and "row1_centre" in reaches["column 11 servos"]
    assert [s.name for s in route(sites, "row0_centre", "row2_centre")] == ["row0_centre", "row1_centre",
                                                                          "row2_centre"]
    assert [s.name for s in route(sites, "row1_left", "row1_left")] == ["row1_left"]
    across = [s.name for s in route(sites, "row0_left", "row0_right")]
    assert across[0] == "row0_left" and across[-1] == "row0_right" and "column 7 servos" in across


@pytest.mark.parametrize("start, goal", [("row1_centre", "row0_centre"), ("row0_left", "row1_left"),
                                         ("row1_left", "column 7 servos")])
def test_a_ball_resting_at_a_site_rolls_into_the_well_that_reaches_it(sites, start, goal):
    """The ball's integrator on the goal's static surface, released at rest 5 mm from the start's
    bottom: it comes to rest within its stiction zone of the goal's bottom."""
    by_name = {s.name: s for s in sites}
    surface = pose_surface(SCENE, dict(by_name[goal].servo_deg))
    ball = BallParameters.from_scene(SCENE.ball)
    start_xy = np.array(by_name[start].rest_xy_m) + np.array([0.005, 0.0])
    run = simulate_fixed(ball, surface, start_at_rest(ball, surface, [start_xy]), 10.0, 0.002, record_dt=0.1)
    assert run.mode[-1, 0] == STUCK
    assert np.hypot(*(run.y[-1, :2, 0] - by_name[goal].rest_xy_m)) < 5e-3
