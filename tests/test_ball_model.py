"""The streaming ball predictor the model node will call: no ball, no model; a static surface is
not stepped; a moving one carries the ball; time only goes forward."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from rads_model.ball import ROLLING, STUCK, BallError, BallParameters
from rads_model.ball_model import BallPredictor, ball_predictor
from rads_model.scene import load_scene

SCENES = Path(__file__).resolve().parent.parent / "scenes"


def lattice(height, cells: int = 9, size: float = 0.4) -> np.ndarray:
    x, y = np.meshgrid(np.linspace(0, size, cells), np.linspace(0, size, cells))
    return np.stack([x, y, height(x, y)], axis=-1)


def test_a_scene_without_a_ball_gets_no_ball_model():
    scene = load_scene(SCENES / "lattice_8x11_airfoil.yaml")
    assert scene.ball is None and ball_predictor(scene) is None
    bench = load_scene(SCENES / "lattice_11x15_ball.yaml")
    predictor = ball_predictor(bench)
    assert predictor.ball.radius == pytest.approx(0.03)
    assert ball_predictor(dataclasses.replace(bench, ball=None)) is None


def test_a_ball_on_an_unchanging_surface_is_not_stepped():
    predictor = BallPredictor(BallParameters(0.03, 0.008), spacing=0.02, start_xy=(0.2, 0.2))
    flat = lattice(lambda x, y: 0 * x)
    for k in range(5):
        predictor.add_surface(0.1 * k, flat)
        predictor.advance(0.1 * k)
    assert predictor.mode == STUCK and predictor.steps == 0
    np.testing.assert_allclose(predictor.position, [0.2, 0.2, 0.03], atol=1e-7)


@pytest.mark.parametrize("integrator", ["events", "fixed"])
def test_a_tilting_surface_sets_the_ball_rolling_downhill(integrator):
    predictor = BallPredictor(BallParameters(0.03, 0.008, rolling_resistance=0.01), spacing=0.02,
                              start_xy=(0.2, 0.2), integrator=integrator)
    for k in range(6):  # the skin tilts up along x, a little more every 0.1 s
        predictor.add_surface(0.1 * k, lattice(lambda x, y, k=k: 0.02 * k * (x - 0.2)))
    predictor.advance(0.5)
    assert predictor.mode == ROLLING
    assert predictor.position[0] < 0.2 - 1e-3  # downhill is -x
    assert abs(predictor.position[1] - 0.2) < 1e-6
    with pytest.raises(BallError, match="past the latest surface"):
        predictor.advance(0.6)
    with pytest.raises(BallError, match="increase"):
        predictor.add_surface(0.5, lattice(lambda x, y: 0 * x))


def test_advance_keeps_the_samples_of_the_way_and_anchor_puts_the_ball_where_it_was_seen():
    predictor = BallPredictor(BallParameters(0.03, 0.008, rolling_resistance=0.01), spacing=0.02,
                              start_xy=(0.2, 0.2), integrator="fixed", dt=0.005)
    for k in range(3):
        predictor.add_surface(0.1 * k, lattice(lambda x, y, k=k: 0.02 * k * (x - 0.2)))
    predictor.advance(0.2, record_dt=0.01)
    times, centres = predictor.samples
    np.testing.assert_allclose(times, np.arange(1, 21) * 0.01, atol=1e-9)  # after the start, up to the end
    assert np.all(np.diff(centres[:, 0]) <= 0) and centres[-1, 0] < 0.2  # downhill, sample by sample
    np.testing.assert_allclose(centres[-1], predictor.position)
    # a fix 10 mm up the slope, at rest there: the ball is put there, on the skin, and rolls down from it
    seen = (predictor.position[0] + 0.01, 0.21)
    jump = predictor.anchor(0.2, seen)
    assert abs(jump - np.hypot(0.01, 0.01)) < 1e-9
    np.testing.assert_allclose(predictor.position[:2], seen, atol=1e-12)
    assert predictor.position[2] > 0.03  # the slope lifts it above its height on a flat skin
    predictor.add_surface(0.3, lattice(lambda x, y: 0.04 * (x - 0.2)))
    predictor.advance(0.3)
    assert predictor.position[0] < seen[0] and abs(predictor.position[1] - 0.21) < 1e-6
    with pytest.raises(BallError, match="off the surface"):
        predictor.anchor(0.3, (5.0, 0.2))
    with pytest.raises(BallError, match="ball is at"):
        predictor.anchor(0.25, seen)


def test_no_sample_lands_a_hair_before_the_end_of_an_advance():
    """An advance that ends 100 ns past a record step (surface stamps jitter) keeps the end, not both:
    two samples 100 ns apart would get the same stamp in float seconds."""
    predictor = BallPredictor(BallParameters(0.03, 0.008, rolling_resistance=0.01), spacing=0.02,
                              start_xy=(0.2, 0.2), integrator="fixed", dt=0.005)
    for k in range(3):
        predictor.add_surface(0.1 * k, lattice(lambda x, y, k=k: 0.02 * k * (x - 0.2)))
    predictor.advance(0.1 + 1e-7, record_dt=0.01)
    times, _ = predictor.samples
    assert times[-1] == 0.1 + 1e-7 and np.diff(times).min() > 0.009, times
    predictor.advance(0.2, record_dt=0.01)
    assert predictor.samples[0][0] > 0.1 + 0.009  # the next advance starts one step on


def test_the_surface_level_auto_solves_the_net_for_a_ball_and_lays_out_cells_without_one():
    from rads_model.surface import surface_level

    bench = load_scene(SCENES / "lattice_11x15_ball.yaml")
    assert surface_level(bench) == "net_coarse"
    assert surface_level(dataclasses.replace(bench, ball=None)) == "geometric"
    assert surface_level(bench, "net") == "net"
    with pytest.raises(ValueError, match="fidelity"):
        surface_level(bench, "finest")
