#!/usr/bin/env python3
"""Simulated seconds per wall second of the bench scene: headless, and through the stack in lockstep.

Run: ``.venv/bin/python benchmarks/bench_sim_time.py [--duration 5] [--fidelity net_coarse ...]``.
For each surface level: the headless plant (``rads_model.plant_sim.simulate_commands``, the scene's
program, one BLAS thread as the launcher runs the nodes), the stack without the camera (``rads
launch --sim --no-camera --rate 0``: plant, sequencer, recorder) and the full bench stack (``rads
bench --rate 0``: plus the synthetic camera and the tracker), each for ``--duration`` simulated
seconds; the stack's figure is the plant's own (its time 0 to its end, without start-up).  Target:
5 or more on 2 cores (``docs``: the README's simulated-time section says where the time goes).
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import print_table  # noqa: E402

from rads_control.programs import load_program  # noqa: E402
from rads_model.plant_sim import simulate_commands  # noqa: E402
from rads_model.scene import load_scene  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SCENE = ROOT / "scenes" / "lattice_11x15_ball.yaml"
PROGRAM = ROOT / "scenes" / "programs" / "lattice_11x15_ball.yaml"
FINISHED = re.compile(r"simulated ([\d.]+) s in ([\d.]+) s wall \(real-time factor")


def headless(fidelity: str, duration_s: float) -> float:
    scene = load_scene(SCENE)
    program = load_program(PROGRAM, scene).program
    started = time.perf_counter()
    simulate_commands(scene, fidelity, duration_s, program.targets)
    return duration_s / (time.perf_counter() - started)


def through_stack(command: list[str], work: Path, domain_id: int) -> float:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_LOG_DIR=str(work / "log"), PYTHONUNBUFFERED="1")
    run = subprocess.run([sys.executable, "-m", "rads.cli", *command], capture_output=True, text=True, env=env,
                         timeout=1800)
    found = FINISHED.findall(run.stdout)
    if run.returncode != 0 or not found:
        print(run.stdout[-3000:], file=sys.stderr)
        raise SystemExit(f"{' '.join(command[:2])}: failed (status {run.returncode})")
    sim_s, wall_s = (float(v) for v in found[-1])
    return sim_s / wall_s


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", type=float, default=5.0, help="simulated seconds of each run (default 5)")
    parser.add_argument("--fidelity", nargs="+", default=["geometric", "net_coarse", "net"],
                        choices=["geometric", "net_coarse", "net"], help="surface levels (default: all three)")
    args = parser.parse_args()
    rows = []
    for k, fidelity in enumerate(args.fidelity):
        work = Path(tempfile.mkdtemp(prefix="rads_bench_sim_time_"))
        print(f"[bench] {fidelity}: headless ...", file=sys.stderr, flush=True)
        alone = headless(fidelity, args.duration)
        print(f"[bench] {fidelity}: stack without the camera ...", file=sys.stderr, flush=True)
        bare = through_stack(["launch", str(SCENE), "--sim", "--no-camera", "--rate", "0", "--duration",
                              str(args.duration), "--fidelity", fidelity, "--program", str(PROGRAM),
                              "--record", str(work / "bag")], work, 212 + k)
        print(f"[bench] {fidelity}: full bench stack ...", file=sys.stderr, flush=True)
        full = through_stack(["bench", "--rate", "0", "--duration", str(args.duration), "--out",
                              str(work / "bench")] + (["--fidelity", fidelity] if fidelity != "net_coarse" else []),
                             work, 215 + k)
        rows.append([fidelity, f"{alone:.2f}", f"{bare:.2f}", f"{full:.2f}"])
    print(f"Simulated seconds per wall second, 11x15 bench, its program, {args.duration:g} s each, "
          f"{os.cpu_count()} cores (target >= 5)")
    print_table(["surface level", "headless", "stack, no camera (lockstep)", "full bench stack (lockstep)"], rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
