"""The main job: the simulated bench, end to end through the ROS stack.

Model node as plant (surface at the ``net_coarse`` level), sequencer running
the scene's travelling wave over the servo rows, recorder writing a bag; afterwards a PNG of the run and the
predicted cell angles at the end of the run.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from rads_model.lattice_model import LatticeModel
from rads_model.report import grid_table, pinned_marks
from rads_model.scene import load_scene

from .bag_tools import format_info, plot, surface_series
from .launcher import run_launch
from .stack import StackOptions, plan_stack, ros_environment

#: The bench streams the solved net (within microns of the tight solve, at about half its cost).
FIDELITY = "net_coarse"


def run_simulated_bench(scene_path: Path, out_dir: Path, duration_s: float, domain_id: int | None,
                        stream=sys.stdout, rate: float = 1.0, lockstep: bool = True, seed: int = 0) -> int:
    scene = load_scene(scene_path)
    if out_dir.exists():
        raise ValueError(f"{out_dir}: run folder exists already")
    out_dir.mkdir(parents=True)
    bag = out_dir / "bag"
    options = StackOptions(scene_path, record_dir=bag, fidelity=FIDELITY, real_time_factor=rate, lockstep=lockstep,
                           sim_duration_s=duration_s)
    plan = plan_stack(scene, options)
    for spec in plan.specs:
        if spec.name == "rads_camera":
            spec.parameters["seed"] = seed
    print(f"[bench] {scene.name}: simulated bench (model as plant) for {duration_s:g} s of simulated time, "
          f"recording to {bag}", file=stream, flush=True)
    for note in plan.notes:
        print(f"[bench] {note}", file=stream, flush=True)
    status = run_launch(plan.specs, None, ros_environment(domain_id), scene.launch.restart_on_crash,
                        scene.launch.max_restarts, stream, stop_on_exit=lockstep)
    if not bag.exists():
        print("[bench] no bag was written", file=stream)
        return status or 1
    print("\n" + format_info(bag), file=stream)
    png, maps = plot(bag, out_dir / "run.png")
    _, clouds = surface_series(bag)
    angles_deg = np.degrees(clouds[-1][:, 3]).reshape(scene.lattice.rows, scene.lattice.cols)
    model = LatticeModel(scene)
    print(f"\nPredicted cell angles [deg] at the end of the run (* servo, L lock); "
          f"die-off {model.operator.die_off_cells:g} cells:", file=stream)
    print(grid_table(angles_deg, pinned_marks(model)), file=stream)
    heights_mm = clouds[-1][:, 2].reshape(scene.lattice.rows, scene.lattice.cols) * 1e3
    print(f"\nPredicted skin heights [mm] at the end of the run ({FIDELITY} surface, sides suspended):", file=stream)
    print(grid_table(heights_mm, pinned_marks(model)), file=stream)
    print(f"\nbag:  {bag.resolve()}\nplot: {png.resolve()}\nsurface: {maps.resolve()}", file=stream)
    return status
