#!/usr/bin/env python3
"""Soak the simulated bench: memory, rates, drops and bag growth over a long run.

Run: ``.venv/bin/python benchmarks/bench_soak.py --minutes 5 [--sample-s 30] [--no-camera]``.
Launches ``rads launch SCENE --sim --record BAG --duration N*60`` in its own ROS
domain and samples every node's resident memory (VmRSS from /proc) and CPU
share, and the bag's size on disk, every ``--sample-s`` seconds.  After the
run it bins the bag's receive times into the same windows for the message
rates, and compares what was published with what was recorded: the
sequencer's commands (its closing count) against the commands in the bag and
the commands the model accepted.  Prints a table over time and a summary per
node (memory at the first and last sample, growth per minute).
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import print_table  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SCENE = ROOT / "scenes" / "lattice_11x15_ball.yaml"
CLOCK_TICKS = os.sysconf("SC_CLK_TCK")


def rss_mib(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def cpu_s(pid: int) -> float | None:
    """User + system CPU seconds of a process."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS


def directory_bytes(path: Path) -> int:
    return sum(f.stat().st_size for f in path.glob("*") if f.is_file()) if path.exists() else 0


@dataclass
class Sample:
    t_s: float
    rss: dict[str, float]
    cpu: dict[str, float]
    bag_bytes: int


@dataclass
class Run:
    lines: list[str] = field(default_factory=list)
    samples: list[Sample] = field(default_factory=list)

    def pids(self) -> dict[str, int]:
        return {name: int(pid) for name, pid in re.findall(r"started (\w+) \(pid (\d+)\)", "\n".join(self.lines))}


def soak(scene: Path, minutes: float, sample_s: float, extra: list[str], work: Path,
         domain_id: int) -> tuple[Run, Path]:
    bag = work / "bag"
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_LOG_DIR=str(work / "log"), PYTHONUNBUFFERED="1")
    command = [sys.executable, "-m", "rads.cli", "launch", str(scene), "--sim", "--record", str(bag),
               "--duration", str(minutes * 60), *extra]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    run = Run()
    reader = threading.Thread(target=lambda: run.lines.extend(line.rstrip("\n") for line in process.stdout))
    reader.start()
    start = time.monotonic()
    last_cpu: dict[str, tuple[float, float]] = {}
    next_sample = start + sample_s
    while process.poll() is None:
        time.sleep(0.2)
        now = time.monotonic()
        if now < next_sample:
            continue
        next_sample += sample_s
        rss, cpu = {}, {}
        for name, pid in run.pids().items():
            memory, used = rss_mib(pid), cpu_s(pid)
            if memory is None or used is None:
                continue
            rss[name] = memory
            before = last_cpu.get(name)
            cpu[name] = 100 * (used - before[1]) / (now - before[0]) if before else float("nan")
            last_cpu[name] = (now, used)
        run.samples.append(Sample(now - start, rss, cpu, directory_bytes(bag)))
    reader.join()
    if process.returncode != 0:
        print("\n".join(run.lines))
        raise SystemExit(f"rads launch failed with status {process.returncode}")
    return run, bag


def receive_times(bag: Path) -> dict[str, np.ndarray]:
    from rosbags.highlevel import AnyReader

    from rads.bagfile import TYPESTORE

    times: dict[str, list[int]] = {}
    with AnyReader([bag], default_typestore=TYPESTORE) as reader:
        for connection, timestamp, _raw in reader.messages():
            times.setdefault(connection.topic, []).append(timestamp)
    return {topic: np.array(ts) for topic, ts in times.items()}


SHORT = {"/rads/servo/command": "cmd", "/rads/servo/state": "state", "/rads/model/surface": "surface",
         "/rads/model/ball": "ball truth", "/rads/ball/position": "ball pos", "/rads/ball/velocity": "ball vel",
         "/diagnostics": "diag"}


def report(run: Run, bag: Path, minutes: float, sample_s: float, scene: Path, extra: list[str]) -> None:
    output = "\n".join(run.lines)
    times = receive_times(bag)
    launch_start_ns = min(ts.min() for ts in times.values())
    nodes = sorted({name for s in run.samples for name in s.rss})
    topics = [t for t in SHORT if t in times]
    headers = ["t [s]", *(f"{n} MiB" for n in nodes), "bag MB", *(f"{SHORT[t]} Hz" for t in topics)]
    rows = []
    previous_t = 0.0
    for sample in run.samples:
        lo, hi = launch_start_ns + int(previous_t * 1e9), launch_start_ns + int(sample.t_s * 1e9)
        rates = [np.count_nonzero((times[t] >= lo) & (times[t] < hi)) / (sample.t_s - previous_t) for t in topics]
        rows.append([f"{sample.t_s:.0f}", *(f"{sample.rss.get(n, float('nan')):.1f}" for n in nodes),
                     f"{sample.bag_bytes / 1e6:.2f}", *(f"{r:.1f}" for r in rates)])
        previous_t = sample.t_s
    flags = " ".join(extra) or "(camera and tracker as the scene asks)"
    print(f"Soak: {scene.name}, rads launch --sim --record for {minutes:g} min, {flags}; "
          f"samples every {sample_s:g} s (rates: bag receive times in each window)")
    print_table(headers, rows)

    print("\nPer node (RSS at the first and last sample, CPU share over the run):")
    summary = []
    span_min = (run.samples[-1].t_s - run.samples[0].t_s) / 60 if len(run.samples) > 1 else float("nan")
    for name in nodes:
        series = [s.rss[name] for s in run.samples if name in s.rss]
        cpu = [s.cpu[name] for s in run.samples if name in s.cpu and np.isfinite(s.cpu[name])]
        summary.append([name, f"{series[0]:.1f}", f"{series[-1]:.1f}", f"{max(series):.1f}",
                        f"{(series[-1] - series[0]) / span_min:+.2f}", f"{np.mean(cpu):.0f}" if cpu else "-"])
    print_table(["node", "RSS first MiB", "RSS last MiB", "RSS max MiB", "growth MiB/min", "CPU %"], summary)

    published = re.search(r"published (\d+) commands", output)
    accepted = re.search(r"commands accepted (\d+)", output)
    lateness = re.search(r"send lateness p50 ([\d.]+) ms, p99 ([\d.]+) ms, max ([\d.]+) ms, overruns (\d+)", output)
    recorded = len(times.get("/rads/servo/command", []))
    size = directory_bytes(bag)
    duration_s = (max(ts.max() for ts in times.values()) - launch_start_ns) / 1e9
    figures = [["commands published (sequencer)", published.group(1) if published else "?"],
               ["commands recorded", str(recorded)],
               ["commands accepted (model)", accepted.group(1) if accepted else "?"],
               ["dropped (published - recorded)", str(int(published.group(1)) - recorded) if published else "?"],
               ["sequencer lateness p50 / p99 / max, overruns",
                f"{lateness.group(1)} / {lateness.group(2)} / {lateness.group(3)} ms, {lateness.group(4)}"
                if lateness else "?"],
               ["messages in the bag", str(sum(len(ts) for ts in times.values()))],
               ["bag size", f"{size / 1e6:.1f} MB ({size / 1e6 / (duration_s / 60):.2f} MB/min)"],
               ["failed nodes", "none" if "all nodes stopped cleanly" in output else "see the launch output"]]
    print()
    print_table(["figure", "measured"], figures)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--minutes", type=float, default=5.0, help="length of the run (default 5)")
    parser.add_argument("--sample-s", type=float, default=30.0, help="seconds between samples (default 30)")
    parser.add_argument("--scene", type=Path, default=SCENE, help="scene (default: the 11x15 ball bench)")
    parser.add_argument("--no-camera", action="store_true", help="without the synthetic camera and tracker")
    parser.add_argument("--domain-id", type=int, default=212, help="ROS_DOMAIN_ID of the run (default 212)")
    parser.add_argument("--keep", action="store_true", help="keep the bag (printed) instead of deleting it")
    args = parser.parse_args()
    if not (args.minutes > 0 and args.sample_s > 0):
        parser.error("--minutes and --sample-s must be positive")
    extra = ["--no-camera"] if args.no_camera else []
    work = Path(tempfile.mkdtemp(prefix="rads_soak_"))
    try:
        run, bag = soak(args.scene, args.minutes, args.sample_s, extra, work, args.domain_id)
        report(run, bag, args.minutes, args.sample_s, args.scene, extra)
        if args.keep:
            print(f"\nbag: {bag}")
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
