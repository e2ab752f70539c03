"""The main job: the simulated bench, end to end through the ROS stack, on the plant's own time.

Model node as plant (surface at the ``net_coarse`` level) owning the simulated time, in lockstep
with the sequencer, the synthetic camera, the tracker and the recorder (``rads_model.sim_clock``);
the sequencer runs the scene's program (``programs/<scene file>`` beside the scene, or the scene's
own sequence when there is none: ``rads_control.programs``) for exactly ``duration_s`` simulated
seconds.  Afterwards the run folder holds the bag, ``summary.json`` (``rads.bench_report``), the
pictures (``run.png``, ``run_surface.png``, ``trajectory.png``, ``ball_xy.png``,
``animation.gif``), and the printed summary names each segment's regime, the ball's start and
end, and its time on the lattice.
"""

from __future__ import annotations

import io
import re
import sys
import time
from pathlib import Path

import numpy as np

from rads_control.programs import load_program
from rads_model.lattice_model import LatticeModel
from rads_model.report import grid_table, pinned_marks
from rads_model.scene import load_scene

from .bag_tools import format_info, plot, surface_series
from .bench_report import ball_run, bench_summary, format_summary, write_pictures, write_summary
from .launcher import run_launch
from .stack import StackOptions, plan_stack, ros_environment

#: The bench's default surface level: the solved net (within microns of the tight solve, at about half its cost).
FIDELITY = "net_coarse"
#: What the plant logs as it ends the run: its simulated and wall seconds (rads_model.sim_clock).
FINISHED = re.compile(r"simulated ([\d.]+) s in ([\d.]+) s wall \(real-time factor")


class _Tee(io.TextIOBase):
    """The launcher's output, to the user's stream and kept for the summary."""

    def __init__(self, stream):
        self.stream, self.kept = stream, io.StringIO()

    def write(self, text: str) -> int:
        self.kept.write(text)
        return self.stream.write(text)

    def flush(self) -> None:
        self.stream.flush()


def _shown(path: Path) -> str:
    """A path as the summary shows it: relative to the working directory when it lies under it."""
    try:
        return str(Path(path).resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def default_program(scene_path: Path) -> Path | None:
    """``programs/<scene file name>`` beside the scene, if there is one."""
    path = scene_path.parent / "programs" / scene_path.name
    return path if path.exists() else None


def run_simulated_bench(scene_path: Path, out_dir: Path, duration_s: float | None, domain_id: int | None,
                        stream=sys.stdout, rate: float = 1.0, lockstep: bool = True, seed: int = 0,
                        program_path: Path | None = None, fidelity: str = FIDELITY) -> int:
    scene = load_scene(scene_path)
    program_path = program_path or default_program(scene_path)
    program = load_program(program_path, scene) if program_path is not None else None
    if duration_s is None:
        duration_s = program.program.end_s if program is not None else 20.0
    if out_dir.exists():
        raise ValueError(f"{out_dir}: run folder exists already")
    out_dir.mkdir(parents=True)
    bag = out_dir / "bag"
    segments = tuple(segment.text() for segment in program.program.segments) if program is not None else ()
    options = StackOptions(scene_path, record_dir=bag, fidelity=fidelity, real_time_factor=rate, lockstep=lockstep,
                           sim_duration_s=duration_s, segments=segments)
    plan = plan_stack(scene, options)
    for spec in plan.specs:
        if spec.name == "rads_camera":
            spec.parameters["seed"] = seed
    print(f"[bench] {scene.name}: simulated bench (model as plant) for {duration_s:g} s of simulated time, "
          f"recording to {bag}", file=stream, flush=True)
    if program is not None:
        print(f"[bench] program {program_path}: " + "; ".join(
            f"{s.describe()} for {s.duration_s:g} s" for s in program.program.segments), file=stream, flush=True)
    for note in plan.notes:
        print(f"[bench] {note}", file=stream, flush=True)
    tee = _Tee(stream)
    started = time.monotonic()
    status = run_launch(plan.specs, None, ros_environment(domain_id), scene.launch.restart_on_crash,
                        scene.launch.max_restarts, tee, stop_on_exit=lockstep)
    if not bag.exists():
        print("[bench] no bag was written", file=stream)
        return status or 1
    print("\n" + format_info(bag), file=stream)
    finished = FINISHED.findall(tee.kept.getvalue())
    sim_s, wall_s = (float(v) for v in finished[-1]) if finished else (duration_s, time.monotonic() - started)
    settings = {"lockstep": lockstep, "target_real_time_factor": rate, "seed": seed, "fidelity": fidelity,
                "program": None if program_path is None else _shown(program_path)}
    summary = bench_summary(scene, program, ball_run(bag), sim_s, wall_s, settings)
    write_summary(summary, out_dir / "summary.json")
    print("\n" + format_summary(summary), file=stream)
    png, maps = plot(bag, out_dir / "run.png")
    pictures = write_pictures(scene, bag, out_dir, summary) if scene.ball is not None else []
    _, clouds = surface_series(bag)
    angles_deg = np.degrees(clouds[-1][:, 3]).reshape(scene.lattice.rows, scene.lattice.cols)
    model = LatticeModel(scene)
    print(f"\nPredicted cell angles [deg] at the end of the run (* servo, L lock); "
          f"die-off {model.operator.die_off_cells:g} cells:", file=stream)
    print(grid_table(angles_deg, pinned_marks(model)), file=stream)
    heights_mm = clouds[-1][:, 2].reshape(scene.lattice.rows, scene.lattice.cols) * 1e3
    print(f"\nPredicted skin heights [mm] at the end of the run ({fidelity} surface, sides suspended):", file=stream)
    print(grid_table(heights_mm, pinned_marks(model)), file=stream)
    print(f"\nbag:  {bag.resolve()}\nplot: {png.resolve()}\nsurface: {maps.resolve()}\nsummary: "
          f"{(out_dir / 'summary.json').resolve()}", file=stream)
    for picture in pictures:
        print(f"picture: {picture.resolve()}", file=stream)
    return status
