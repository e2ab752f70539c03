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
