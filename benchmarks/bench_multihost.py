#!/usr/bin/env python3
"""Command-to-state latency of the driver across a network link (two network namespaces, as root).

Run: ``sudo .venv/bin/python benchmarks/bench_multihost.py [--commands 200]``.  The bench host (one
namespace) runs the emulated DYNAMIXEL bus and ``rads launch SCENE --driver --nodes driver
--network``; a probe node publishes complete commands 0.01 rad apart (within one slew step) and
times each from its publish to the first /rads/servo/state that reports it (within half an encoder
tick), the driver's 100 Hz loop included.  The probe runs (1) on the bench host itself, (2) on the
workstation host across the veth link with multicast discovery, (3) the same with a Fast DDS
discovery server on the bench host (``rads discovery-server``, ``ROS_DISCOVERY_SERVER``).  Also
printed: the time from the probe's start to its first state (discovery), and the round trip of a
JointState to an echo node on the bench host and back, without the driver (the link's own share).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import print_table  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SCENE = ROOT / "scenes" / "lattice_11x15_ball.yaml"
DOMAIN_ID = 213
SERVER_PORT = 11811
HALF_TICK_RAD = math.pi / 4096


def time_answers(node_name: str, out_topic: str, in_topic: str, count: int, ready, messages) -> None:
    """Publish ``count`` JointStates on ``out_topic`` (after 10 unmeasured ones), each once the last was
    answered on ``in_topic``, and print one JSON line: discovery time and the answer latencies.

    ``ready(answers, publisher)``: discovery is done; ``messages(answers)`` then gives
    ``k -> (message, is_answer(received))``."""
    import rclpy
    from sensor_msgs.msg import JointState

    from rads_model.ros_support import RELIABLE_QOS

    start = time.monotonic()
    rclpy.init()
    node = rclpy.create_node(node_name)
    answers: list[JointState] = []
    node.create_subscription(JointState, in_topic, answers.append, RELIABLE_QOS)
    publisher = node.create_publisher(JointState, out_topic, RELIABLE_QOS)
    while not ready(answers, publisher) and time.monotonic() - start < 60:
        rclpy.spin_once(node, timeout_sec=0.05)
    discovery_s = time.monotonic() - start
    message_for = messages(answers)
    latencies = []
    for k in range(count + 10):  # 10 untimed first: they arm the driver (after its watchdog), match the echo
        message, is_answer = message_for(k)
        answers.clear()
        sent = time.monotonic()
        publisher.publish(message)
        while time.monotonic() - sent < 0.5:
            rclpy.spin_once(node, timeout_sec=0.001)
            if any(is_answer(answer) for answer in answers):
                if k >= 10:
                    latencies.append(time.monotonic() - sent)
                break
        time.sleep(0.02)
    node.destroy_node()
    rclpy.shutdown()
    print(json.dumps({"discovery_s": discovery_s, "latencies_s": latencies, "commands": count}), flush=True)


def probe(commands: int) -> None:
    """Complete commands 0.01 rad apart, each timed to the first state that reports it."""
    from sensor_msgs.msg import JointState

    def messages(states):
        names, base = list(states[-1].name), np.array(states[-1].position)

        def message_for(k: int):
            target = base + (0.01 if k % 2 else 0.0)
            return (JointState(name=names, position=target.tolist()),
                    lambda state: np.abs(np.array(state.position) - target).max() < HALF_TICK_RAD)
        return message_for

    time_answers("latency_probe", "/rads/servo/command", "/rads/servo/state", commands,
                 lambda states, publisher: bool(states) and publisher.get_subscription_count() >= 1, messages)


def ping(count: int) -> None:
    """9-joint JointStates timed to their copy from ``echo``."""
    from sensor_msgs.msg import JointState

    names = [f"joint_{k}" for k in range(9)]
    time_answers("latency_ping", "/rads/bench/ping", "/rads/bench/pong", count,
                 lambda _answers, publisher: publisher.get_subscription_count() >= 1,
                 lambda _answers: lambda k: (JointState(name=names, position=[float(k)] * 9),
                                             lambda answer: answer.position[0] == float(k)))


def echo() -> None:
    """On its host: send every /rads/bench/ping back on /rads/bench/pong until SIGINT."""
    import rclpy
    from sensor_msgs.msg import JointState

    from rads_model.ros_support import RELIABLE_QOS

    rclpy.init()
    node = rclpy.create_node("latency_echo")
    pong = node.create_publisher(JointState, "/rads/bench/pong", RELIABLE_QOS)
    node.create_subscription(JointState, "/rads/bench/ping", pong.publish, RELIABLE_QOS)
    try:
        rclpy.spin(node)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def run_probe(host, env: dict[str, str], commands: int, mode: str = "--probe") -> dict:
    done = subprocess.run(host.command([sys.executable, str(Path(__file__).resolve()), mode, str(commands)]), env=env,
                          capture_output=True, text=True, timeout=120)
    lines = [line for line in done.stdout.splitlines() if line.startswith("{")]
    if done.returncode != 0 or not lines:
        raise RuntimeError(f"probe failed ({done.returncode}):\n{done.stdout}\n{done.stderr}")
    return json.loads(lines[-1])


class BenchHost:
    """The emulated bus and the driver, on one host, until ``close``."""

    def __init__(self, host, env: dict[str, str], work: Path):
        link = self.link = work / "ttyBENCH"
        rads = [sys.executable, "-m", "rads.cli"]
        self.processes = [subprocess.Popen(host.command([*rads, "emulate", "dynamixel", "--scene", str(SCENE),
                                                         "--link", str(link)]), env=env,
                                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
        end = time.monotonic() + 20
        while not link.exists() and time.monotonic() < end:
            time.sleep(0.05)
        log = work / "bench_host.log"
        with open(log, "w") as output:
            self.processes.append(subprocess.Popen(
                host.command([*rads, "launch", str(SCENE), "--driver", "--port", str(link), "--nodes", "driver",
                              "--network"]), env=env, stdout=output, stderr=subprocess.STDOUT))
        while " servos, " not in log.read_text():  # the driver node is up: the probe times discovery alone
            if time.monotonic() > end + 30:
                raise RuntimeError(f"the driver did not start:\n{log.read_text()}")
            time.sleep(0.05)

    def close(self) -> None:
        for process in reversed(self.processes):
            process.send_signal(signal.SIGINT)
            try:
                process.wait(timeout=15)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        self.link.unlink(missing_ok=True)


def row(what: str, result: dict) -> list[str]:
    latency = np.array(result["latencies_s"]) * 1e3
    if latency.size == 0:
        return [what, "-", "-", "-", f"0/{result['commands']}", f"{result['discovery_s']:.2f} s"]
    return [what, f"{np.percentile(latency, 50):.2f} ms", f"{np.percentile(latency, 99):.2f} ms",
            f"{latency.max():.2f} ms", f"{latency.size}/{result['commands']}", f"{result['discovery_s']:.2f} s"]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--commands", type=int, default=200, help="commands timed per configuration (default 200)")
    parser.add_argument("--probe", type=int, metavar="N", help=argparse.SUPPRESS)  # the probe process itself
    parser.add_argument("--ping", type=int, metavar="N", help=argparse.SUPPRESS)  # the round-trip probe
    parser.add_argument("--echo", action="store_true", help=argparse.SUPPRESS)  # its echo
    args = parser.parse_args()
    if args.probe is not None:
        probe(args.probe)
        return 0
    if args.ping is not None:
        ping(args.ping)
        return 0
    if args.echo:
        echo()
        return 0
    from rads.netns import HostPair
    from rads.stack import ros_environment

    work = Path(tempfile.mkdtemp(prefix="rads_bench_multihost_"))
    env = ros_environment(DOMAIN_ID, localhost_only=False)
    env["ROS_LOG_DIR"] = str(work / "log")
    rows = []
    with HostPair() as hosts:
        bench = BenchHost(hosts.a, env, work)
        try:
            rows.append(row("same host (bench host)", run_probe(hosts.a, env, args.commands)))
            rows.append(row("across the link, multicast discovery", run_probe(hosts.b, env, args.commands)))
        finally:
            bench.close()
        echoing = subprocess.Popen(hosts.a.command([sys.executable, str(Path(__file__).resolve()), "--echo"]),
                                   env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            round_trips = [row("DDS round trip alone, same host", run_probe(hosts.a, env, args.commands, "--ping")),
                           row("DDS round trip alone, across the link",
                               run_probe(hosts.b, env, args.commands, "--ping"))]
        finally:
            echoing.send_signal(signal.SIGINT)
            echoing.wait(timeout=15)
        server_env = dict(env, ROS_DISCOVERY_SERVER=f"{hosts.a.address}:{SERVER_PORT}")
        server = subprocess.Popen(hosts.a.command([sys.executable, "-m", "rads.cli", "discovery-server",
                                                   "--address", hosts.a.address, "--port", str(SERVER_PORT)]),
                                  env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        bench = BenchHost(hosts.a, server_env, work)
        try:
            rows.append(row("across the link, discovery server", run_probe(hosts.b, server_env, args.commands)))
        finally:
            bench.close()
            server.send_signal(signal.SIGINT)
            server.wait(timeout=10)
    print(f"Command-to-state latency through the DYNAMIXEL driver (100 Hz loop, emulated bus at 1 Mbaud); "
          f"load average {os.getloadavg()[0]:.2f}")
    print_table(["probe", "p50", "p99", "max", "answered", "first state after"], rows)
    print("\nRound trip of a 9-joint JointState to an echo node on the bench host and back (no driver)")
    print_table(["probe", "p50", "p99", "max", "answered", "matched after"], round_trips)
    return 0


if __name__ == "__main__":
    sys.exit(main())
