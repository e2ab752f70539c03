#!/usr/bin/env python3
"""Driver figures on the emulated DYNAMIXEL bus (1 Mbaud, paced at the line rate).

Run: ``.venv/bin/python benchmarks/bench_driver.py``.  Prints (1) the loop rate
the driver core achieves with 16 servos (sync write of goals + sync read of
load/velocity/position per loop, back to back) against the wire-time limit
computed from the packet sizes, return delays included (target: within 20 %);
(2) command-to-bytes latency through the driver node: from a JointState
published by another process to the goal bytes reaching the emulated servo.
The emulator runs in its own process for (1) so it does not share the GIL.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import print_table  # noqa: E402

import yaml  # noqa: E402

from rads_driver import xseries as x  # noqa: E402
from rads_driver.driver import DriverConfig, ServoDriver  # noqa: E402
from rads_driver.dynamixel_backend import DynamixelBackend  # noqa: E402
from rads_driver.dynamixel_bus import DynamixelBus  # noqa: E402
from rads_model.scene import parse_scene  # noqa: E402

BAUD = 1_000_000
RETURN_DELAY_US = 20
SERVOS = 16


def scene_text(count: int) -> str:
    actuators = [{"name": f"s{i}", "id": i, "cell": [i // 4, i % 4]} for i in range(1, count + 1)]
    return yaml.safe_dump({"name": "bench16", "lattice": {"rows": 5, "cols": 4},
                           "cell": {"side_mm": 35, "thickness_mm": 6, "backlash_mm": 3.5,
                                    "initial_angle_deg": 30},
                           "actuators": actuators,
                           "servo_bus": {"protocol": "dynamixel", "baud": BAUD, "timeout_s": 0.02}})


def wire_limit_hz(count: int) -> tuple[float, float]:
    """Loop period lower bound from bytes on the wire and return delays."""
    sync_write = 10 + 4 + count * 5
    sync_read = 10 + 4 + count
    status = 11 + x.FEEDBACK_LENGTH
    seconds = (sync_write + sync_read + count * status) * 10 / BAUD + count * RETURN_DELAY_US * 1e-6
    return 1 / seconds, seconds


def loop_rate(work: Path) -> float:
    link = work / "ttyDXL16"
    emulator = subprocess.Popen([sys.executable, "-m", "rads.cli", "emulate", "dynamixel", "--servos", str(SERVOS),
                                 "--link", str(link), "--return-delay-us", str(RETURN_DELAY_US)],
                                stdout=subprocess.PIPE, text=True)
    try:
        while "device:" not in emulator.stdout.readline():
            pass
        scene = parse_scene(scene_text(SERVOS))
        driver = ServoDriver(scene, DynamixelBackend(scene, DynamixelBus(str(link), BAUD, 0.02, 2)),
                             DriverConfig(watchdog_s=10.0))
        names = [a.name for a in scene.actuators]
        driver.step()
        start = time.perf_counter()
        loops = 0
        while time.perf_counter() - start < 5.0:
            t = time.perf_counter() - start
            driver.command(names, [math.radians(30 + 10 * math.sin(t))] * SERVOS)
            driver.step()
            loops += 1
        rate = loops / (time.perf_counter() - start)
        counters = driver.backend.counters()
        driver.backend.close()
        if counters["timeouts"]:
            print(f"warning: {counters['timeouts']} timeouts during the run")
        return rate
    finally:
        emulator.terminate()
        emulator.wait()


def command_latency(work: Path) -> np.ndarray:
    import rclpy
    from sensor_msgs.msg import JointState

    from rads_driver.emulators.dynamixel_emulator import DynamixelEmulator
    from rads_model.ros_support import RELIABLE_QOS

    scene_file = work / "bench16.yaml"
    scene_file.write_text(scene_text(SERVOS))
    env = dict(os.environ, ROS_DOMAIN_ID="212", ROS_LOG_DIR=str(work / "log"))
    latencies = []
    with DynamixelEmulator(ids=range(1, SERVOS + 1), link_path=work / "ttyLAT",
                           return_delay_us=RETURN_DELAY_US) as emulator:
        node = subprocess.Popen([sys.executable, "-m", "rads_driver.node", "--ros-args", "-p", f"scene:={scene_file}",
                                 "-p", f"port:={emulator.path}", "-p", "watchdog_s:=5.0"], env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        rclpy.init(domain_id=212)
        peer = rclpy.create_node("latency_probe")
        publisher = peer.create_publisher(JointState, "/rads/servo/command", RELIABLE_QOS)
        try:
            end = time.monotonic() + 30
            while publisher.get_subscription_count() < 1 and time.monotonic() < end:
                time.sleep(0.05)
            time.sleep(1.0)
            names = [f"s{i}" for i in range(1, SERVOS + 1)]
            for _ in range(50):  # a complete command arms the driver; then single-joint commands merge into it
                publisher.publish(JointState(name=names, position=[math.radians(30)] * SERVOS))
                time.sleep(0.01)
            angle = math.radians(30)
            for i in range(200):
                angle = math.radians(30) + (0.01 if i % 2 == 0 else -0.01)  # within one slew step
                seen = len(emulator.goal_log)
                sent = time.monotonic()
                publisher.publish(JointState(name=["s1"], position=[angle]))
                wanted = x.ticks_from_rad(angle)
                deadline = sent + 0.5
                while time.monotonic() < deadline:
                    hits = [t for t, i, ticks in list(emulator.goal_log)[seen:] if i == 1 and ticks == wanted]
                    if hits:
                        latencies.append(hits[0] - sent)
                        break
                    time.sleep(0.0002)
                time.sleep(0.02)
        finally:
            peer.destroy_node()
            rclpy.shutdown()
            node.send_signal(2)
            node.wait()
    return np.array(latencies)


def main() -> int:
    work = Path(tempfile.mkdtemp(prefix="rads_bench_driver_"))
    limit_hz, period = wire_limit_hz(SERVOS)
    rate = loop_rate(work)
    latency = command_latency(work) * 1e3
    print(f"DYNAMIXEL driver on the emulated bus, {SERVOS} servos, {BAUD} baud, return delay {RETURN_DELAY_US} us")
    print_table(["figure", "measured", "reference"], [
        ["wire-time limit per loop (sync write + sync read)", f"{period * 1e3:.2f} ms", f"{limit_hz:.0f} Hz"],
        ["achieved driver loop rate", f"{rate:.0f} Hz", f"{rate / limit_hz * 100:.0f} % of the limit (target >= 80 %)"],
        ["command-to-bytes latency p50 (node at 100 Hz)", f"{np.percentile(latency, 50):.2f} ms", "loop period 10 ms"],
        ["command-to-bytes latency p99", f"{np.percentile(latency, 99):.2f} ms", f"{len(latency)} commands"],
    ])
    return 0


if __name__ == "__main__":
    sys.exit(main())
