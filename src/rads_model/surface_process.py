"""Surface solves in a process of their own, so that the model node's net and its ball use two cores.

The model node with a ball solves every surface and then rolls the ball on it; in one Python
process the two share one core (the interpreter lock), and on the 11x15 bench they need about
as much as it has.  ``SurfaceProcess`` runs the solves in one spawned worker process (spawned,
not forked: the node's process runs DDS threads) holding its own ``SurfaceModel`` of the scene.
``submit(angles, stages)`` returns a ``Future`` of the cell centres (rows, cols, 3) m.  The solves
run in the order submitted, each warm from the last, as they would in the node's thread, so the
node can roll the ball on one surface while the next is solved.  A ``NetSolverError`` comes back
through the future (the next solve then starts cold); a worker that died raises
``concurrent.futures.process.BrokenProcessPool``.
"""

from __future__ import annotations

import multiprocessing
import signal
from concurrent.futures import Future, ProcessPoolExecutor

import numpy as np

from .scene import load_scene
from .surface import SurfaceModel

_surface: SurfaceModel | None = None  # the worker process's model


def _start(scene_path: str, fidelity: str) -> None:
    global _surface
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C stops the node, which then stops its worker
    _surface = SurfaceModel(load_scene(scene_path), fidelity)


def _solve(angles_rad: np.ndarray, stage_heights_m: dict) -> np.ndarray:
    return _surface.centres_m(angles_rad, stage_heights_m)


class SurfaceProcess:
    """A worker process solving a scene's surfaces at one fidelity level, in order (see the module docstring)."""

    def __init__(self, scene_path: str, fidelity: str):
        self._pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"), initializer=_start,
                                         initargs=(str(scene_path), fidelity))

    def submit(self, angles_rad: np.ndarray, stage_heights_m: dict | None = None) -> Future:
        return self._pool.submit(_solve, np.asarray(angles_rad, dtype=float), dict(stage_heights_m or {}))

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)
