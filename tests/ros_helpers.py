"""Helpers for tests that run real node processes over Fast DDS."""

from __future__ import annotations

import contextlib
import fcntl
import itertools
import os
import queue
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

from conftest import ROOT

_domains = itertools.count((os.getpid() * 7) % 150 + 20)
#: One lock file per domain id, shared by every test session on the machine.
DOMAIN_LOCKS = Path(tempfile.gettempdir()) / "rads-test-domains"
_held_domains: dict[int, int] = {}  # domain id -> the open file holding its lock (for this process's life)


def _lock_domain(domain_id: int) -> bool:
    DOMAIN_LOCKS.mkdir(exist_ok=True)
    with contextlib.suppress(PermissionError):  # another user's directory: its mode stays theirs
        os.chmod(DOMAIN_LOCKS, 0o1777)
    try:
        fd = os.open(DOMAIN_LOCKS / f"{domain_id}.lock", os.O_CREAT | os.O_RDONLY, 0o644)
    except PermissionError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        return False
    _held_domains[domain_id] = fd
    return True


def fresh_domain_id() -> int:
    """A ROS_DOMAIN_ID for one test (20..229), so tests never see each other's topics.

    Test sessions running at the same time (several people share this machine) would otherwise pick
    the same ids now and then and see each other's messages: a session locks each id it takes, until
    it ends, and skips ids another session holds.  Once it has gone round, it reuses its own.
    """
    for _ in range(210):
        domain_id = 20 + (next(_domains) - 20) % 210
        if domain_id in _held_domains or _lock_domain(domain_id):
            return domain_id
    raise RuntimeError(f"every ROS domain id 20..229 is held by another test session ({DOMAIN_LOCKS})")


def ros_env(tmp_path: Path, domain_id: int) -> dict[str, str]:
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_LOG_DIR=str(tmp_path / "ros_log"), PYTHONUNBUFFERED="1", RCUTILS_COLORIZED_OUTPUT="0")
    return env


class Process:
    """A child process whose merged output is collected line by line."""

    started: list["Process"] = []

    @classmethod
    def kill_leftovers(cls) -> None:
        """Kill what a failed test left running (a launcher's nodes follow it: PR_SET_PDEATHSIG)."""
        for process in cls.started:
            if process.popen.poll() is None:
                process.popen.kill()
                process.popen.wait()
            process._reader.join(timeout=5)
            process.popen.stdout.close()
        cls.started.clear()

    def __init__(self, args: list[str], env: dict[str, str], user: int | None = None):
        """``user``: run as this uid (its own group, no supplementary groups); needs root."""
        identity = {} if user is None else {"user": user, "group": user, "extra_groups": []}
        self.popen = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                      env=env, cwd=ROOT, bufsize=1, **identity)
        self.lines: list[str] = []
        self._queue: queue.Queue[str] = queue.Queue()
        self._reader = threading.Thread(target=self._pump, daemon=True)
        self._reader.start()
        Process.started.append(self)

    def _pump(self):
        for line in self.popen.stdout:
            self.lines.append(line.rstrip("\n"))
            self._queue.put(line)

    def wait_for(self, pattern: str, timeout: float = 30.0) -> re.Match:
        """Block until a line matching ``pattern`` appears (earlier lines included)."""
        regex = re.compile(pattern)
        end = time.monotonic() + timeout
        seen = 0
        while time.monotonic() < end:
            for line in self.lines[seen:]:
                match = regex.search(line)
                if match:
                    return match
            seen = len(self.lines)
            try:
                self._queue.get(timeout=0.1)
            except queue.Empty:
                if self.popen.poll() is not None and seen == len(self.lines):
                    break
        raise AssertionError(f"no line matching {pattern!r} within {timeout} s; output:\n" + self.output())

    def finish(self, timeout: float = 60.0, sig: int | None = None) -> int:
        if sig is not None and self.popen.poll() is None:
            self.popen.send_signal(sig)
        try:
            code = self.popen.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.popen.send_signal(signal.SIGUSR1)  # a node prints every thread's stack: where it is stuck
            time.sleep(1.0)
            self.popen.kill()
            self.popen.wait()
            self._reader.join(timeout=5)
            raise AssertionError("process did not finish in time; output:\n" + self.output())
        self._reader.join(timeout=5)
        self.popen.stdout.close()
        return code

    def output(self) -> str:
        return "\n".join(self.lines)


def rads_process(args: list[str], env: dict[str, str]) -> Process:
    return Process([sys.executable, "-m", "rads.cli", *args], env)


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    stat = Path(f"/proc/{pid}/stat")
    return not (stat.exists() and stat.read_text().split()[2] == "Z")


def started_pids(output: str) -> dict[str, int]:
    return {m.group(1): int(m.group(2)) for m in re.finditer(r"started (\w+) \(pid (\d+)\)", output)}


def interrupt(process: Process) -> int:
    return process.finish(sig=signal.SIGINT)


class Peer:
    """An rclpy node in the test process, on its own context and domain."""

    def __init__(self, domain_id: int):
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node("test_peer", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.received: list = []  # messages a test subscription collects

    def spin_until(self, condition, timeout: float, what: str):
        end = time.monotonic() + timeout
        while not condition():
            assert time.monotonic() < end, f"timed out waiting for {what}"
            self.executor.spin_once(timeout_sec=0.05)

    def drain(self, quiet_s: float, timeout: float, what: str):
        """Spin until no message has arrived in `received` for `quiet_s` seconds."""
        end = time.monotonic() + timeout
        count, quiet_since = len(self.received), time.monotonic()
        while time.monotonic() - quiet_since < quiet_s:
            assert time.monotonic() < end, f"{what}: messages kept arriving for {timeout} s"
            self.executor.spin_once(timeout_sec=0.02)
            if len(self.received) != count:
                count, quiet_since = len(self.received), time.monotonic()

    def call(self, client, request, timeout=10.0):
        self.spin_until(lambda: client.service_is_ready(), timeout, f"service {client.srv_name}")
        future = client.call_async(request)
        self.spin_until(future.done, timeout, f"reply from {client.srv_name}")
        return future.result()

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def node_process(module: str, env, *parameters: str, user: int | None = None) -> Process:
    args = [sys.executable, "-m", module, "--ros-args"]
    for parameter in parameters:
        args += ["-p", parameter]
    return Process(args, env, user=user)


#: The unprivileged uid (and gid) of ``nobody`` for runs that must not rely on root.
NOBODY = 65534


@contextlib.contextmanager
def directory_owned_by(uid: int | None):
    """A fresh directory under the system temp dir owned by ``uid`` (None: by the caller).

    pytest's ``tmp_path`` lies under a 0700 directory of the invoking user, out of another
    user's reach, so a process run as another uid needs a directory of its own.
    """
    path = Path(tempfile.mkdtemp(prefix="rads-test-"))
    try:
        if uid is not None:
            os.chown(path, uid, uid)
        yield path
    finally:
        shutil.rmtree(path, ignore_errors=True)


def numbered_commands_main(rate_hz: float) -> None:
    """Publish JointState commands ``name ["k"], position [k]`` stamped with their publish time
    (``time.time_ns()``) at ``rate_hz`` until SIGINT, printing ``sent K STAMP_NS`` for each."""
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = rclpy.create_node("numbered_commands")
    # deep and reliable: a reader matched late still gets everything it was sent
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10_000, reliability=ReliabilityPolicy.RELIABLE)
    publisher = node.create_publisher(JointState, "/rads/servo/command", qos)
    start, k = time.monotonic(), 0
    try:
        while True:
            time.sleep(max(0.0, start + k / rate_hz - time.monotonic()))
            message = JointState()
            stamp = time.time_ns()
            message.header.stamp.sec, message.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
            message.name, message.position = ["k"], [float(k)]
            publisher.publish(message)
            print(f"sent {k} {stamp}", flush=True)
            k += 1
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def numbered_commands(env: dict[str, str], rate_hz: float, user: int | None = None) -> Process:
    """A process running ``numbered_commands_main`` (the tests directory on its path)."""
    code = f"import sys; sys.path.insert(0, {str(Path(__file__).parent)!r}); " \
           f"import ros_helpers; ros_helpers.numbered_commands_main({rate_hz!r})"
    return Process([sys.executable, "-c", code], env, user=user)


def wait_until(condition, timeout: float, what: str, poll_s: float = 0.05, detail=lambda: "") -> None:
    """Poll ``condition`` until it holds; fail naming ``what`` (and ``detail()``) after ``timeout`` seconds."""
    end = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < end, f"timed out after {timeout} s waiting for {what}\n{detail()}"
        time.sleep(poll_s)


def flushed_messages(bag: Path) -> dict[str, list[tuple[int, bytes, str]]]:
    """topic -> [(log time ns, CDR bytes, message type)] readable from a bag still being written:
    its MCAP file up to the recorder's last flush (a torn last record ends the readable part)."""
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    files = sorted(Path(bag).glob("*.mcap"))
    schemas, channels, topics = {}, {}, {}
    if not files:
        return topics
    with open(files[0], "rb") as stream:
        try:
            for record in StreamReader(stream, skip_magic=False).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record.name
                elif isinstance(record, Channel):
                    channels[record.id] = (record.topic, schemas[record.schema_id])
                elif isinstance(record, Message):
                    topic, msgtype = channels[record.channel_id]
                    topics.setdefault(topic, []).append((record.log_time, record.data, msgtype))
        except Exception:  # noqa: BLE001 - the end of what was flushed so far
            pass
    return topics
