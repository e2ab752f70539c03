"""Closed-loop positioning core: the positioner's choices on constructed plants, and the regime map it reads."""

import math

import numpy as np
import pytest

from conftest import SCENES
from rads_control.closed_loop import HeadlessBench
from rads_control.positioning import (LOST, MOVING, REACHED, STALLED, Candidate, Positioner, PositionerConfig,
                                      PositioningError, Setting, default_candidates)
from rads_control.regime_map import RegimeMapError, load_regime_map, map_beside
from rads_model.hold_sites import HoldSite, Pose
from rads_model.scene import load_scene

SCENE = load_scene(SCENES / "lattice_11x15_ball.yaml")

SLOW, FAST = 0.004, 0.02  # m/s


def compass(speeds=(SLOW, FAST)):
    """Settings that each push the ball one way at one speed (8 directions); nothing known of them."""
    candidates, velocity = [], {}
    for k in range(8):
        for speed in speeds:
            setting = Setting((k % 3, (k + 1) % 3, (k + 2) % 3), 0.5 + 0.1 * k, speed * 1000)
            candidates.append(Candidate(setting))
            angle = k * math.pi / 4
            velocity[setting] = speed * np.array([math.cos(angle), math.sin(angle)])
    return candidates, velocity


def drive(positioner, velocity, start, targets, duration_s, dt=0.1, lose=None, drift=None):
    """A constructed plant: the chosen setting moves the ball at its velocity (no momentum); ``lose``
    (t0, t1): no fixes then; ``drift(t)``: an extra push (m/s).  Returns per-tick records."""
    xy = np.array(start, dtype=float)
    positioner.set_target(0.0, targets[0])
    index, records, t = 0, [], 0.0
    while t < duration_s:
        if lose is None or not lose[0] <= t < lose[1]:
            positioner.fix(t, xy)
        decision = positioner.update(t)
        records.append((t, xy.copy(), decision.status, decision.setting, index))
        if decision.status == REACHED and index + 1 < len(targets):
            index += 1
            positioner.set_target(t, targets[index])
        if decision.setting is not None:
            xy = xy + velocity[decision.setting] * dt
        if drift is not None:
            xy = xy + drift(t) * dt
        t += dt
    return records


def test_reaches_successive_targets_learning_what_each_setting_does():
    candidates, velocity = compass()
    positioner = Positioner(candidates, PositionerConfig(coast_decel=1e3))
    targets = [(0.30, 0.20), (0.22, 0.26)]
    records = drive(positioner, velocity, (0.25, 0.19), targets, 200.0)
    reached = [next((r for r in records if r[4] == i and r[2] == REACHED), None) for i in range(2)]
    assert all(reached), "a target was never reached"
    for i, record in enumerate(reached):
        assert np.hypot(*(record[1] - targets[i])) <= 0.008
    final = records[-1]
    assert final[2] == REACHED and final[3] is None  # holds at rest
    assert np.hypot(*(final[1] - targets[1])) <= 0.008


def test_the_regime_map_prior_aims_the_first_choice_and_it_slows_near_the_target():
    candidates, velocity = compass()
    informed = [Candidate(c.setting, tuple(velocity[c.setting])) for c in candidates]
    positioner = Positioner(informed, PositionerConfig(coast_decel=1e3, exploration_m=0.0))
    positioner.set_target(0.0, (0.40, 0.20))
    positioner.fix(0.0, (0.20, 0.20))
    first = positioner.update(0.0).setting
    assert np.allclose(velocity[first], (FAST, 0.0))  # far: the fast setting straight at the target
    positioner = Positioner(informed, PositionerConfig(coast_decel=1e3, exploration_m=0.0))
    positioner.set_target(0.0, (0.215, 0.20))  # 15 mm short: the fast one would overshoot by 25 mm
    positioner.fix(0.0, (0.20, 0.20))
    near = positioner.update(0.0).setting
    assert np.allclose(velocity[near], (SLOW, 0.0))  # near: the slow one in the same direction


def test_it_holds_within_release_and_moves_again_past_it():
    candidates, velocity = compass()
    config = PositionerConfig(coast_decel=1e3, tolerance_m=0.008, release_m=0.012)
    positioner = Positioner(candidates, config)
    positioner.set_target(0.0, (0.2, 0.2))
    positioner.fix(0.0, (0.205, 0.2))
    assert positioner.update(0.0) == (None, REACHED, False)
    positioner.fix(1.0, (0.21, 0.2))  # 10 mm: inside release
    assert positioner.update(1.0).status == REACHED
    positioner.fix(2.0, (0.215, 0.2))  # 15 mm: out
    decision = positioner.update(2.0)
    assert decision.status == MOVING and decision.setting is not None and decision.changed


def test_stalled_when_nothing_moves_the_ball_and_it_keeps_trying():
    candidates, _ = compass()
    still = {c.setting: np.zeros(2) for c in candidates}
    positioner = Positioner(candidates, PositionerConfig(coast_decel=1e3, stall_s=8.0))
    records = drive(positioner, still, (0.2, 0.2), [(0.3, 0.2)], 20.0)
    statuses = [r[2] for r in records]
    assert statuses[0] == MOVING
    first_stall = next(r[0] for r in records if r[2] == STALLED)
    assert 8.0 < first_stall <= 8.0 + 0.2
    tried = {r[3] for r in records if r[3] is not None}
    assert len(tried) >= 5  # it goes on trying other settings


def test_ball_lost_rests_and_it_resumes_when_seen_again():
    candidates, velocity = compass()
    positioner = Positioner(candidates, PositionerConfig(coast_decel=1e3, lost_after_s=1.0))
    records = drive(positioner, velocity, (0.2, 0.2), [(0.35, 0.2)], 12.0, lose=(3.0, 6.0))
    during = [r for r in records if 4.05 <= r[0] < 6.0]
    assert during and all(r[2] == LOST and r[3] is None for r in during)
    assert all(r[2] != LOST for r in records if r[0] < 3.85)  # last fix at 2.9 or 3.0 s
    after = [r for r in records if r[0] >= 6.0]
    assert after[0][2] in (MOVING, REACHED) and any(r[3] is not None for r in after)


def test_it_brakes_a_coasting_ball_by_resting():
    candidates, _ = compass()
    config = PositionerConfig(coast_decel=0.14, release_m=0.012)
    positioner = Positioner(candidates, config)
    positioner.set_target(0.0, (0.30, 0.20))
    # rolling at 60 mm/s towards the target, 40 mm short: it coasts 12.9 mm ... not enough, keep going
    for k in range(5):
        positioner.fix(k * 0.1, (0.26 - 0.006 * (4 - k), 0.20))
    assert positioner.update(0.4).setting is not None
    # 13 mm short at 60 mm/s: it coasts 12.9 mm, to 0.1 mm of the target: rest and let it roll in
    positioner2 = Positioner(candidates, config)
    positioner2.set_target(0.0, (0.30, 0.20))
    for k in range(5):
        positioner2.fix(k * 0.1, (0.287 - 0.006 * (4 - k), 0.20))
    decision = positioner2.update(0.4)
    assert decision.setting is None and decision.status == MOVING
    assert positioner2.velocity == pytest.approx([0.06, 0.0])


SITE = HoldSite("row1_centre", (("row1_centre", 60.0),), (0.20, 0.20), 0.012)


def resting(positioner, t, xy, seconds=0.5):
    """Fixes of a ball at rest at ``xy`` for ``seconds`` up to ``t``."""
    for k in range(int(seconds / 0.1) + 1):
        positioner.fix(t - seconds + 0.1 * k, xy)


def test_at_a_hold_site_it_holds_the_ball_in_the_well_until_it_leaves_the_basin():
    candidates, _ = compass()
    positioner = Positioner(candidates, PositionerConfig(coast_decel=1e3), sites=[SITE])
    positioner.set_target(0.0, (0.203, 0.199))  # 3.2 mm from the site's rest point: the site's target
    assert positioner.site == SITE
    resting(positioner, 1.0, (0.25, 0.20))  # 50 mm off, in the basin (60 mm), at rest
    decision = positioner.update(1.0)
    assert (decision.setting, decision.status, decision.changed) == (SITE, MOVING, True)
    for k in range(1, 6):  # rolling in (at 50 mm/s): it keeps the pose
        positioner.fix(1.0 + 0.2 * k, (0.25 - 0.01 * k, 0.20))
        assert positioner.update(1.0 + 0.2 * k).setting == SITE
    resting(positioner, 3.0, (0.201, 0.20))
    assert positioner.update(3.0) == (SITE, REACHED, False)  # reached, and still held by the well
    positioner.fix(3.2, (0.27, 0.20))  # knocked out of the basin (70 mm): waves again
    decision = positioner.update(3.2)
    assert isinstance(decision.setting, Setting) and decision.status == MOVING


def test_of_sites_sharing_a_rest_point_the_one_opening_fewest_servos_holds_the_ball():
    """A servo, its column and its row of servos can make wells at the same spot (their rest points
    apart by a fraction of a millimetre): the target and the capture go to the pose that opens the
    fewest servos, then to the deeper well, not to whichever the solver's last digits put nearest."""
    column = HoldSite("column", (("a", 60.0), ("b", 60.0)), (0.2002, 0.20), 0.010, opened=("a", "b"))
    row = HoldSite("row", (("c", 60.0), ("d", 60.0)), (0.2004, 0.20), 0.0135, opened=("c", "d"))
    for sites, expected in (([column, row, SITE], SITE), ([column, row], row)):
        positioner = Positioner(compass()[0], PositionerConfig(coast_decel=1e3), sites=sites)
        positioner.set_target(0.0, (0.2003, 0.20))
        assert positioner.site == expected
        resting(positioner, 1.0, (0.23, 0.20))
        assert positioner.update(1.0).setting == expected


def test_a_ball_resting_just_off_the_targets_well_is_not_sent_to_a_neighbouring_site():
    """At rest 9 mm from the target's site (beyond the 8 mm tolerance, within via_m) and nearer a
    neighbouring site whose well leads back: that is the target's well, not a transfer."""
    target_site = HoldSite("a", (("a", 60.0),), (0.10, 0.20), 0.012, (Pose("release a", (("a", 30.0),)),), ("b",))
    neighbour = HoldSite("b", (("b", 60.0),), (0.10, 0.216), 0.011, (Pose("release b", (("b", 30.0),)),), ("a",))
    config = PositionerConfig(coast_decel=1e3, settle_s=2.0)
    positioner = Positioner(compass()[0], config, sites=[target_site, neighbour])
    positioner.set_target(0.0, target_site.rest_xy_m)
    resting(positioner, 1.0, (0.10, 0.203))
    assert positioner.update(1.0).setting == target_site
    resting(positioner, 4.0, (0.10, 0.209), seconds=3.0)  # the well leaves it 9 mm off
    assert positioner.update(4.0).setting not in (neighbour, *target_site.release)


def test_a_ball_lost_in_a_well_keeps_the_sites_pose():
    positioner = Positioner(compass()[0], PositionerConfig(coast_decel=1e3, lost_after_s=1.0), sites=[SITE])
    positioner.set_target(0.0, SITE.rest_xy_m)
    resting(positioner, 1.0, (0.23, 0.20))
    assert positioner.update(1.0).setting == SITE
    assert positioner.update(2.5) == (SITE, LOST, False)  # no fix since 1.0 s: lost, the pose stays
    for k in range(4):  # seen again, swinging through the well at 300 mm/s
        positioner.fix(2.6 + 0.1 * k, (0.17 + 0.03 * k, 0.20))
    assert positioner.update(2.9).setting == SITE


def test_no_hold_for_a_fast_ball_nor_for_a_target_off_the_sites():
    candidates, _ = compass()
    positioner = Positioner(candidates, PositionerConfig(coast_decel=1e3), sites=[SITE])
    positioner.set_target(0.0, SITE.rest_xy_m)
    for k in range(5):  # 40 mm off at 300 mm/s, away from the site
        positioner.fix(0.1 * k, (0.228 + 0.03 * k, 0.20))
    assert positioner.update(0.4).setting != SITE
    elsewhere = Positioner(candidates, PositionerConfig(coast_decel=1e3), sites=[SITE])
    elsewhere.set_target(0.0, (0.215, 0.20))  # 15 mm from the rest point: beyond the 8 mm tolerance
    assert elsewhere.site is None
    resting(elsewhere, 1.0, (0.21, 0.20))
    assert elsewhere.update(1.0).setting != SITE


def test_a_well_that_leaves_the_ball_off_target_gives_way_to_waves_for_a_window():
    candidates, _ = compass()
    config = PositionerConfig(coast_decel=1e3, settle_s=4.0, min_window_s=1.5)
    positioner = Positioner(candidates, config, sites=[SITE])
    positioner.set_target(0.0, SITE.rest_xy_m)
    resting(positioner, 1.0, (0.23, 0.20))
    assert positioner.update(1.0).setting == SITE
    resting(positioner, 4.9, (0.22, 0.20), seconds=3.9)  # stuck 20 mm off in the basin
    assert positioner.update(4.9).setting == SITE  # not yet settle_s
    resting(positioner, 5.1, (0.22, 0.20))
    released = positioner.update(5.1)
    assert isinstance(released.setting, Setting) and released.changed
    resting(positioner, 6.0, (0.22, 0.20))
    assert positioner.update(6.0).setting != SITE  # within min_window_s: no new hold
    resting(positioner, 6.7, (0.22, 0.20))
    assert positioner.update(6.7).setting == SITE  # then the well is tried again


def test_it_carries_the_ball_from_well_to_well_releasing_each_site_on_the_way():
    """Sites A -> B -> C along their ``reaches``; the ball at rest at A, the target at C."""
    def release(name):
        return tuple(Pose(f"release {name} {k}", ((name, v),)) for k, v in enumerate((7.0, 41.5, 30.0)))
    a = HoldSite("a", (("a", 60.0),), (0.10, 0.20), 0.012, release("a"), ("b",))
    b = HoldSite("b", (("b", 60.0),), (0.10, 0.31), 0.012, release("b"), ("a", "c"))
    c = HoldSite("c", (("c", 60.0),), (0.10, 0.42), 0.012, release("c"), ("b",))
    config = PositionerConfig(coast_decel=1e3, release_step_s=0.5, stall_s=1.5)
    positioner = Positioner(compass()[0], config, sites=[a, b, c])
    positioner.set_target(0.0, c.rest_xy_m)
    assert positioner.site is c
    resting(positioner, 1.0, (0.10, 0.20))
    assert positioner.update(1.0).setting is a  # held where it is: the first site of the chain
    resting(positioner, 1.2, (0.101, 0.20))
    assert positioner.update(1.2).setting is a  # at rest from now on ...
    resting(positioner, 2.1, (0.101, 0.20))
    assert positioner.update(2.1).setting is a  # ... but not yet for dwell_s
    resting(positioner, 1.5, (0.101, 0.20))
    assert positioner.update(2.2).setting == a.release[0]  # at rest at a for dwell_s: release it ...
    resting(positioner, 2.7, (0.101, 0.20))
    assert positioner.update(2.7).setting == a.release[1]
    resting(positioner, 3.0, (0.101, 0.20))
    assert positioner.update(3.2).setting == a.release[2]
    resting(positioner, 3.0, (0.101, 0.20))
    decision = positioner.update(3.7)  # ... then b's well draws it over, 110 mm, beyond capture_m
    assert (decision.setting, decision.status) == (b, MOVING)
    for k in range(1, 11):  # and 70 mm past it, swinging through the deep well: the pose stays
        positioner.fix(3.7 + 0.1 * k, (0.10, 0.20 + 0.018 * k))
        assert positioner.update(3.7 + 0.1 * k).setting is b
    resting(positioner, 5.5, (0.10, 0.31))
    assert positioner.update(5.5).setting is b
    resting(positioner, 6.6, (0.10, 0.31))
    # on to c; nearer c at 4.7 s (swinging past b) than now, but a site on the way is progress
    assert positioner.update(6.6) == (b.release[0], MOVING, True)
    for t in (7.1, 7.6, 8.1):
        resting(positioner, t, (0.10, 0.31))
        positioner.update(t)
    assert positioner.setting is c
    resting(positioner, 9.5, (0.10, 0.421))
    assert positioner.update(9.5) == (c, REACHED, False)  # the target's well: reached and held
    resting(positioner, 13.0, (0.10, 0.421), seconds=3.0)
    assert positioner.update(13.0).setting is c


def carried_from_a_to_b(positioner, a, b):
    """The ball at rest at site a (0.10, 0.20) from 1.0 s: held there, rested 1 s, a's release (one
    pose, 0.5 s), then b's pose, at 2.7 s."""
    resting(positioner, 1.0, (0.10, 0.20))
    assert positioner.update(1.0).setting is a
    resting(positioner, 1.2, (0.10, 0.20))
    positioner.update(1.2)
    resting(positioner, 2.2, (0.10, 0.20))
    assert positioner.update(2.2).setting == a.release[0]
    resting(positioner, 2.7, (0.10, 0.20))
    assert positioner.update(2.7).setting is b


def test_a_ball_that_rests_at_another_site_on_the_way_goes_on_from_there():
    """a -> b -> c is the chain; the ball drawn out of a comes to rest at d (a valley's far end, say),
    from which d -> c leads on: the positioner holds it at d and carries it on, no waves."""
    release = (Pose("release", (("x", 30.0),)),)
    a = HoldSite("a", (("a", 60.0),), (0.10, 0.20), 0.012, release, ())
    b = HoldSite("b", (("b", 60.0),), (0.10, 0.31), 0.012, release, ("a",))
    c = HoldSite("c", (("c", 60.0),), (0.10, 0.42), 0.012, release, ("b", "d"))
    d = HoldSite("d", (("d", 60.0),), (0.16, 0.31), 0.012, release, ())
    positioner = Positioner(compass()[0], PositionerConfig(coast_decel=1e3, settle_s=4.0), sites=[a, b, c, d])
    positioner.set_target(0.0, c.rest_xy_m)
    carried_from_a_to_b(positioner, a, b)
    resting(positioner, 7.0, (0.16, 0.31), seconds=4.0)  # at rest at d, 60 mm from b, beyond settle_s
    assert positioner.update(7.0).setting == release[0]  # b released ...
    resting(positioner, 7.5, (0.16, 0.31))
    assert positioner.update(7.5).setting is d  # ... and d holds it
    resting(positioner, 7.7, (0.16, 0.31))
    positioner.update(7.7)
    resting(positioner, 8.7, (0.16, 0.31))
    assert positioner.update(8.7).setting == release[0]  # rested at d: on to c


def test_a_transfer_the_ball_does_not_follow_gives_way_to_waves():
    a = HoldSite("a", (("a", 60.0),), (0.10, 0.20), 0.012, (Pose("release a", (("a", 30.0),)),))
    b = HoldSite("b", (("b", 60.0),), (0.10, 0.31), 0.012, (), ("a",))
    positioner = Positioner(compass()[0], PositionerConfig(coast_decel=1e3, settle_s=4.0), sites=[a, b])
    positioner.set_target(0.0, b.rest_xy_m)
    carried_from_a_to_b(positioner, a, b)
    resting(positioner, 6.0, (0.10, 0.20), seconds=3.3)  # it stays at a: not yet settle_s
    assert positioner.update(6.0).setting is b
    resting(positioner, 6.8, (0.10, 0.20))
    assert isinstance(positioner.update(6.8).setting, Setting)  # waves


def test_invalid_configuration_and_targets_are_refused_by_name():
    with pytest.raises(PositioningError, match="release_m"):
        PositionerConfig(tolerance_m=0.01, release_m=0.005)
    with pytest.raises(PositioningError, match="kernel_m"):
        PositionerConfig(kernel_m=0.0)
    with pytest.raises(PositioningError, match="no candidate"):
        Positioner([])
    positioner = Positioner(default_candidates(3, 0.5, 15.0))
    assert len(positioner.candidates) == 6
    with pytest.raises(PositioningError, match="target"):
        positioner.set_target(0.0, (math.nan, 0.1))


def test_regime_map_from_a_sweep_csv(tmp_path):
    path = tmp_path / "bench.regimes.csv"
    path.write_text("order,amplitude_deg,frequency_hz,regime,mean_vx_mm_s,mean_vy_mm_s,where_x_mm\n"
                    "012,15,0.5,static,-3.0,-2.5,232.6\n"
                    "021,20,1,rolls_back,6.35,-17.07,328.4\n"
                    "102,20,2,leaves,50,0,0\n"
                    "120,15,0.5,back_and_forth,-5.0,-3.5,230.0\n"   # 012's wave a third of a period later
                    "120,15,1,static,1.0,1.0,230.0\n")
    candidates = load_regime_map(path, SCENE)
    assert [c.setting for c in candidates] == [Setting((0, 1, 2), 0.5, 15.0), Setting((0, 2, 1), 1.0, 20.0),
                                               Setting((1, 2, 0), 1.0, 15.0)]
    assert candidates[0].prior_velocity == pytest.approx((-0.004, -0.003))  # the mean of 012 and 120
    assert candidates[0].regime == "static/back_and_forth"
    assert candidates[1].prior_velocity == pytest.approx((0.00635, -0.01707))
    assert map_beside(tmp_path / "bench.yaml") == path
    path.write_text("order,amplitude_deg,frequency_hz,regime,mean_vx_mm_s,mean_vy_mm_s\n0123,15,0.5,static,1,1\n")
    with pytest.raises(RegimeMapError, match=r":2: order '0123'"):
        load_regime_map(path, SCENE)
    path.write_text("order,frequency_hz\n012,1\n")
    with pytest.raises(RegimeMapError, match="no column amplitude_deg"):
        load_regime_map(path, SCENE)
    with pytest.raises(RegimeMapError, match="cannot read"):
        load_regime_map(tmp_path / "missing.csv", SCENE)


def test_a_regime_map_with_agreements_gives_only_its_robust_settings(tmp_path):
    path = tmp_path / "bench.regimes.csv"
    path.write_text("order,amplitude_deg,frequency_hz,regime,mean_vx_mm_s,mean_vy_mm_s,agreement\n"
                    "012,15,0.5,back_and_forth,-3.0,-2.5,0.8\n"     # robust: 8 of 10 runs agree
                    "021,20,1,rolls_back,6.35,-17.07,0.7\n"        # not robust
                    "021,15,1,static,0.1,0.2,1\n")
    assert [c.setting for c in load_regime_map(path, SCENE)] == [Setting((0, 1, 2), 0.5, 15.0),
                                                                 Setting((0, 2, 1), 1.0, 15.0)]
    path.write_text("order,amplitude_deg,frequency_hz,regime,mean_vx_mm_s,mean_vy_mm_s,agreement\n"
                    "021,20,1,rolls_back,6.35,-17.07,0.7\n")
    with pytest.raises(RegimeMapError, match="no robust setting"):
        load_regime_map(path, SCENE)
    path.write_text("order,amplitude_deg,frequency_hz,regime,mean_vx_mm_s,mean_vy_mm_s,agreement\n"
                    "021,20,1,rolls_back,6.35,-17.07,most\n")
    with pytest.raises(RegimeMapError, match=":2:"):
        load_regime_map(path, SCENE)


def test_the_headless_bench_waves_and_its_stop_holds_the_skin_and_a_resting_ball_still():
    bench = HeadlessBench(SCENE, surface_rate_hz=5.0)
    start = bench.ball.position
    assert start[:2] == pytest.approx(np.array(SCENE.ball.initial_xy_mm) * 1e-3)
    bench.run(Setting((0, 1, 2), 0.5, 11.0))  # gentle: the skin swings, the ball stays near its start
    heights = [bench.advance_surface() is not None and bench.centres[..., 2].copy() for _ in range(5)]
    assert np.ptp(np.array(heights), axis=0).max() > 1e-3  # the wave moved the skin by more than 1 mm
    commanded = bench.plant.targets.copy()
    bench.run(None)
    bench.advance_surface()  # the servos catch up with their last targets within one surface
    for _ in range(50):  # a ball still rolling on the standing skin comes to rest (within 10 s)
        if bench.ball.mode == 0:  # at rest (rads_model.ball.STUCK)
            break
        bench.advance_surface()
    assert bench.ball.mode == 0
    held = [(bench.advance_surface().copy(), bench.centres.copy()) for _ in range(3)]
    np.testing.assert_array_equal(bench.plant.targets, commanded)
    np.testing.assert_allclose(bench.plant.positions, commanded, atol=1e-12)
    for ball, centres in held[1:]:
        np.testing.assert_array_equal(centres, held[0][1])  # the skin stands still
        np.testing.assert_allclose(ball, held[0][0], rtol=0, atol=1e-9)  # and the ball on it, within a nanometre


def test_launch_targets_put_the_sequencer_in_closed_loop_and_need_tracking(tmp_path):
    from rads.stack import StackOptions, plan_stack

    path = SCENES / "lattice_11x15_ball.yaml"
    plan = plan_stack(SCENE, StackOptions(path, targets_mm=((245.0, 180.0), (275.0, 200.0)), work_dir=tmp_path))
    sequencer = next(s for s in plan.specs if s.name == "rads_sequencer")
    assert sequencer.parameters["closed_loop"] is True
    assert sequencer.parameters["target_mm"] == [245.0, 180.0, 275.0, 200.0]
    assert {"rads_camera", "rads_tracker"} <= {s.name for s in plan.specs}
    model = next(s for s in plan.specs if s.name == "rads_model")
    # on the plant's time, strictly in lockstep: the plant waits for the tracker's every fix
    assert model.parameters["lockstep"] is True and "lockstep_slack_topics" not in model.parameters
    assert "surface_process" not in model.parameters  # the plant never falls behind its own clock
    open_loop = plan_stack(SCENE, StackOptions(path, work_dir=tmp_path))
    assert next(s for s in open_loop.specs if s.name == "rads_model").parameters["lockstep_slack_topics"] == \
        ["/camera/image_raw"]
    # on the wall clock the loop's simulated ball keeps up with the clock in a process of its own
    wall = plan_stack(SCENE, StackOptions(path, targets_mm=((245.0, 180.0),), work_dir=tmp_path, sim_clock=False))
    assert next(s for s in wall.specs if s.name == "rads_model").parameters["surface_process"] is True
    with pytest.raises(ValueError, match="--target needs the sequencer and ball tracking"):
        plan_stack(SCENE, StackOptions(path, targets_mm=((245.0, 180.0),), tracking=False))
