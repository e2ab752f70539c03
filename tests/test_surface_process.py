"""The surface solves in a worker process: the same surfaces as in the node's thread, in order; a dead worker says so."""

import multiprocessing
import os
import signal
from concurrent.futures.process import BrokenProcessPool

import numpy as np
import pytest

from conftest import SCENES
from rads_control.sequence import Schedule
from rads_model.lattice_model import LatticeModel
from rads_model.scene import load_scene
from rads_model.surface import SurfaceModel
from rads_model.surface_process import SurfaceProcess

BALL = SCENES / "lattice_11x15_ball.yaml"


def wave_angles(count: int, step_s: float = 0.1) -> list[np.ndarray]:
    """The bench's cell angles under its wave, a snapshot every ``step_s`` (servos on their targets)."""
    scene = load_scene(BALL)
    schedule, model = Schedule(scene, scene.sequence), LatticeModel(scene)
    snapshots = []
    for k in range(count):
        model.command({name: value for name, value in schedule.targets(0.5 + k * step_s).items()
                       if name in {s.name for s in model.servos}})
        snapshots.append(model.cell_angles_rad.copy())
    return snapshots


def test_the_worker_solves_the_stream_as_the_thread_does_each_warm_from_the_last():
    snapshots = wave_angles(6)
    local = SurfaceModel(load_scene(BALL), "net_coarse")
    expected = [local.centres_m(angles) for angles in snapshots]
    worker = SurfaceProcess(str(BALL), "net_coarse")
    try:
        futures = [worker.submit(angles) for angles in snapshots]  # all queued at once: solved in order
        for future, centres in zip(futures, expected):
            np.testing.assert_array_equal(future.result(timeout=120), centres)
    finally:
        worker.close()
    assert np.ptp(np.stack(expected)[..., 2], axis=0).max() > 1e-3  # the wave moved the skin


def test_a_dead_worker_raises_broken_process_pool():
    before = {child.pid for child in multiprocessing.active_children()}
    worker = SurfaceProcess(str(BALL), "net_coarse")
    try:
        worker.submit(wave_angles(1)[0]).result(timeout=120)
        ours = [child.pid for child in multiprocessing.active_children() if child.pid not in before]
        assert len(ours) == 1
        os.kill(ours[0], signal.SIGKILL)
        with pytest.raises(BrokenProcessPool):
            worker.submit(wave_angles(1)[0]).result(timeout=60)
    finally:
        worker.close()
