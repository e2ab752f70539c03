#!/usr/bin/env python3
"""The Foxglove bridge on the simulated bench: rates and latency a client sees, the bridge's cost.

Run: ``.venv/bin/python benchmarks/bench_foxglove.py [--idle-s 5] [--watch-s 10]``.
Launches ``rads launch SCENE --sim --no-camera --foxglove-port 0`` in its own ROS
domain, measures the bridge node's CPU share while nobody watches (``--idle-s``),
then connects one WebSocket client subscribed to the servo command and state, the
surface and the 3D scene for ``--watch-s`` and measures what arrives: messages per
second per channel and the latency from each ROS message's header stamp to its
arrival at the client (same machine, same clock), and the bridge's CPU share and
resident memory meanwhile.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import re
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import websockets

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import print_table  # noqa: E402
from bench_soak import cpu_s, rss_mib  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SCENE = ROOT / "scenes" / "lattice_11x15_ball.yaml"
TOPICS = {"/rads/servo/command": "sensor_msgs/msg/JointState", "/rads/servo/state": "sensor_msgs/msg/JointState",
          "/rads/model/surface": "sensor_msgs/msg/PointCloud2", "/rads/foxglove/scene": None}


async def watch(url: str, seconds: float) -> dict[str, list[tuple[float, int | None, int]]]:
    """topic -> [(arrival wall time [s], header stamp [ns] or None, payload bytes)] over ``seconds``."""
    from rads.bagfile import TYPESTORE

    received: dict[str, list] = {topic: [] for topic in TOPICS}
    subscriptions: dict[int, str] = {}
    async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"], max_size=None) as socket:
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            try:
                frame = await asyncio.wait_for(socket.recv(), left)
            except asyncio.TimeoutError:
                break
            arrival = time.time()
            if isinstance(frame, str):
                message = json.loads(frame)
                for channel in message.get("channels", []) if message["op"] == "advertise" else []:
                    if channel["topic"] in TOPICS:
                        subscriptions[len(subscriptions) + 1] = channel["topic"]
                        await socket.send(json.dumps({"op": "subscribe", "subscriptions": [
                            {"id": len(subscriptions), "channelId": channel["id"]}]}))
                continue
            topic = subscriptions[struct.unpack_from("<I", frame, 1)[0]]
            stamp = None
            if TOPICS[topic] is not None:
                header = TYPESTORE.deserialize_cdr(bytes(frame[13:]), TOPICS[topic]).header.stamp
                stamp = header.sec * 1_000_000_000 + header.nanosec
            received[topic].append((arrival, stamp, len(frame) - 13))
    return received


def bridge_usage(pid: int, seconds: float) -> tuple[float, float]:
    """(CPU % over ``seconds``, RSS MiB at the end) of a process."""
    before, start = cpu_s(pid), time.monotonic()
    time.sleep(seconds)
    return 100 * (cpu_s(pid) - before) / (time.monotonic() - start), rss_mib(pid)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--idle-s", type=float, default=5.0, help="seconds measured without a client (default 5)")
    parser.add_argument("--watch-s", type=float, default=10.0, help="seconds a client watches (default 10)")
    parser.add_argument("--domain-id", type=int, default=213, help="ROS_DOMAIN_ID of the run (default 213)")
    args = parser.parse_args()
    if not (args.idle_s > 0 and args.watch_s > 0):
        parser.error("--idle-s and --watch-s must be positive")
    work = Path(tempfile.mkdtemp(prefix="rads_foxglove_bench_"))
    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain_id), ROS_LOG_DIR=str(work / "log"), PYTHONUNBUFFERED="1")
    duration = args.idle_s + args.watch_s + 15
    process = subprocess.Popen([sys.executable, "-m", "rads.cli", "launch", str(SCENE), "--sim", "--no-camera",
                                "--foxglove-port", "0", "--duration", str(duration)],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(line.rstrip("\n") for line in process.stdout))
    reader.start()
    deadline = time.monotonic() + 60
    while not (found := re.search(r"Foxglove WebSocket server on (ws://\S+) ", "\n".join(lines))):
        if time.monotonic() > deadline or process.poll() is not None:
            print("\n".join(lines))
            raise SystemExit("the bridge did not start")
        time.sleep(0.1)
    url = found.group(1)
    pid = int(re.search(r"started rads_foxglove \(pid (\d+)\)", "\n".join(lines)).group(1))
    time.sleep(3.0)  # discovery
    idle_cpu, idle_rss = bridge_usage(pid, args.idle_s)
    usage: list[tuple[float, float]] = []
    meter = threading.Thread(target=lambda: usage.append(bridge_usage(pid, args.watch_s - 1.0)))
    meter.start()
    received = asyncio.run(watch(url, args.watch_s))
    meter.join()
    process.wait()
    reader.join()
    (watched_cpu, watched_rss), = usage
    load = os.getloadavg()[0]
    print(f"Foxglove bridge on {SCENE.name} (sim, no camera), one client for {args.watch_s:g} s; "
          f"load average {load:.1f}")
    rows = []
    for topic, items in received.items():
        if len(items) < 2:
            rows.append([topic, str(len(items)), "-", "-", "-", "-", "-"])
            continue
        arrivals = np.array([a for a, _s, _n in items])
        rate = (len(items) - 1) / (arrivals[-1] - arrivals[0])
        size = np.mean([n for _a, _s, n in items])
        stamped = [(a, s) for a, s, _n in items if s is not None]
        if stamped:
            latency = np.array([a - s * 1e-9 for a, s in stamped]) * 1e3
            p50, p99, peak = (f"{v:.2f}" for v in (*np.percentile(latency, [50, 99]), latency.max()))
        else:
            p50 = p99 = peak = "-"
        rows.append([topic, str(len(items)), f"{rate:.1f}", f"{size:.0f}", p50, p99, peak])
    print_table(["channel", "messages", "rate Hz", "bytes/msg", "latency p50 ms", "p99 ms", "max ms"], rows)
    print()
    print_table(["bridge node", "CPU %", "RSS MiB"], [["no client", f"{idle_cpu:.1f}", f"{idle_rss:.1f}"],
                                                    ["one client", f"{watched_cpu:.1f}", f"{watched_rss:.1f}"]])
    return 0 if process.returncode == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
