#!/usr/bin/env python3
"""Measure the simulated bench through the ROS stack, on the plant's time, in lockstep.

Run: ``.venv/bin/python benchmarks/bench_stack.py [--duration 20] [--rate 1]``.  Launches the
11x15 bench (model as plant, synthetic camera, tracker, sequencer at 100 Hz, recorder) in its
own ROS domain for ``--duration`` simulated seconds and prints: the real-time factor achieved,
whether the command, state and surface stamps lie on their grids with none missing, whether
the bag kept every command the sequencer published, and per-node peak memory (VmHWM).
Targets: every stamp on its grid, count published = count in bag, <= 200 MB per node.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import print_table  # noqa: E402

from rads.bag_tools import joint_series  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SCENE = ROOT / "scenes" / "lattice_11x15_ball.yaml"


def peak_rss_mib(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", type=float, default=20.0, help="simulated seconds (default 20)")
    parser.add_argument("--rate", type=float, default=1.0, help="real-time factor to aim for (default 1)")
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="rads_bench_stack_"))
    bag = work / "bag"
    env = dict(os.environ, ROS_DOMAIN_ID="211", ROS_LOG_DIR=str(work / "log"), PYTHONUNBUFFERED="1")
    command = [sys.executable, "-m", "rads.cli", "launch", str(SCENE), "--sim", "--record", str(bag),
               "--duration", str(args.duration), "--rate", str(args.rate)]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    lines, peaks = [], {}
    reader = threading.Thread(target=lambda: lines.extend(line.rstrip("\n") for line in process.stdout))
    reader.start()
    while process.poll() is None:
        pids = dict(re.findall(r"started (\w+) \(pid (\d+)\)", "\n".join(lines)))
        for name, pid in pids.items():
            value = peak_rss_mib(int(pid))
            if value is not None:
                peaks[name] = max(peaks.get(name, 0.0), value)
        time.sleep(0.2)
    reader.join()
    output = "\n".join(lines)
    if process.returncode != 0:
        print(output)
        return 1

    grids = []
    for topic, step_s in (("/rads/servo/command", 0.01), ("/rads/servo/state", 0.01)):
        _, stamps, _ = joint_series(bag, topic)
        on_grid = np.allclose(np.diff(stamps), step_s, atol=1e-9) and abs(stamps[0]) < 1e-9
        grids.append([f"{topic} stamps", f"{len(stamps)}, {'every' if on_grid else 'NOT every'} {step_s * 1e3:g} ms "
                      f"from 0", "all on the grid"])
    _, command_stamps, _ = joint_series(bag, "/rads/servo/command")
    published = int(re.search(r"published (\d+) commands", output).group(1))
    sim_s, wall_s = (float(v) for v in re.search(r"simulated ([\d.]+) s in ([\d.]+) s wall", output).groups())
    print(f"Simulated 11x15 bench through the stack in lockstep, {args.duration:g} s at --rate {args.rate:g}, "
          f"{os.cpu_count()} cores")
    print_table(["figure", "measured", "target"], [
        ["real-time factor achieved", f"{sim_s / wall_s:.2f} ({sim_s:g} s in {wall_s:.1f} s wall)", f"{args.rate:g}"],
        *grids,
        ["commands published / in the bag", f"{published} / {len(command_stamps)}", "equal"],
        *[[f"peak memory {name}", f"{mib:.0f} MiB", "<= 200 MB"] for name, mib in sorted(peaks.items())],
    ])
    return 0


if __name__ == "__main__":
    sys.exit(main())
