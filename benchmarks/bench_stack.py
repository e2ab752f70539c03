#!/usr/bin/env python3
"""Measure the simulated bench through the ROS stack.

Run: ``.venv/bin/python benchmarks/bench_stack.py [--duration 20]``.  Launches
the 11x15 bench (model as plant, sequencer at 100 Hz, recorder) in its own
ROS domain and prints: sequencer command-stamp jitter against the 100 Hz
grid, model-node update rate, per-node peak memory (VmHWM), and whether the
bag kept every command the sequencer published.  Targets: jitter p99 <= 2 ms,
model keeps up with 100 Hz, <= 200 MB per node, count published = count in bag.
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
    parser.add_argument("--duration", type=float, default=20.0, help="seconds of bench run (default 20)")
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="rads_bench_stack_"))
    bag = work / "bag"
    env = dict(os.environ, ROS_DOMAIN_ID="211", ROS_LOG_DIR=str(work / "log"), PYTHONUNBUFFERED="1")
    command = [sys.executable, "-m", "rads.cli", "launch", str(SCENE), "--sim", "--record", str(bag),
               "--duration", str(args.duration)]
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

    names, stamps, _ = joint_series(bag, "/rads/servo/command")
    period = np.diff(stamps)
    jitter_ms = np.abs(period - 0.01) * 1e3
    _, state_stamps, _ = joint_series(bag, "/rads/servo/state")
    published = int(re.search(r"published (\d+) commands", output).group(1))
    steps, accepted = map(int, re.search(r"steps (\d+), commands accepted (\d+)", output).groups())
    lateness = re.search(r"send lateness p50 ([\d.]+) ms, p99 ([\d.]+) ms, max ([\d.]+) ms, overruns (\d+)", output)
    state_rate = (len(state_stamps) - 1) / (state_stamps[-1] - state_stamps[0])
    print(f"Simulated 11x15 bench through the stack, {args.duration:g} s, 2-core machine")
    print_table(["figure", "measured", "target"], [
        ["command stamp period jitter p50", f"{np.percentile(jitter_ms, 50):.3f} ms", ""],
        ["command stamp period jitter p99", f"{np.percentile(jitter_ms, 99):.3f} ms", "<= 2 ms"],
        ["command stamp period jitter max", f"{jitter_ms.max():.3f} ms", ""],
        ["sequencer send lateness p50 / p99 / max", f"{lateness.group(1)} / {lateness.group(2)} / "
                                                    f"{lateness.group(3)} ms", ""],
        ["sequencer overruns (missed 10 ms deadlines)", lateness.group(4), "0"],
        ["model state rate (in the bag)", f"{state_rate:.1f} Hz", ">= 100 Hz commands kept up"],
        ["model steps / commands accepted", f"{steps} / {accepted}", ""],
        ["commands published / in the bag", f"{published} / {len(stamps)}", "equal"],
        *[[f"peak memory {name}", f"{mib:.0f} MiB", "<= 200 MB"] for name, mib in sorted(peaks.items())],
    ])
    return 0


if __name__ == "__main__":
    sys.exit(main())
