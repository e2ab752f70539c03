"""Small rclpy helpers shared by the stack's nodes: message building, parameters, main loop.

This module imports rclpy; the library cores never import it.
"""

from __future__ import annotations

import faulthandler
import signal
import sys
import threading
from collections import deque
from typing import Callable, Sequence

import numpy as np
import rclpy
import rclpy.logging
from builtin_interfaces.msg import Time
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState, PointCloud2, PointField

COMMAND_TOPIC = "/rads/servo/command"
STATE_TOPIC = "/rads/servo/state"
SURFACE_TOPIC = "/rads/model/surface"
LATTICE_FRAME = "rads_lattice"

#: Reliable, deep enough for 100 Hz through a 1 s subscriber stall.
RELIABLE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE)


class NodeFailure(RuntimeError):
    """A fatal condition a node reports and exits on (status 1), e.g. its bag cannot be written."""


class RunFinished(Exception):
    """A node's run is complete (a simulated run reached its duration): the node exits with status 0."""


class ParameterError(ValueError):
    """A node parameter with an invalid value."""


def declare(node: Node, name: str, default, description: str, check: Callable[[object], bool] | None = None,
            reason: str = ""):
    """Declare a parameter, read it, and validate it (raises ``ParameterError`` naming it)."""
    value = node.declare_parameter(name, default, ParameterDescriptor(description=description)).value
    if check is not None and not check(value):
        raise ParameterError(f"parameter {name!r} = {value!r}: {reason or 'invalid value'}")
    return value


def uses_sim_time(node: Node) -> bool:
    """True when the node runs on /clock (``use_sim_time:=true``, which rclpy declares on every node)."""
    return bool(node.get_parameter("use_sim_time").value)


def step_clock(node: Node) -> Callable[[], float]:
    """Seconds to measure step lengths with: the node's clock under ``use_sim_time`` (the /clock time,
    which a bag played faster runs faster), else the monotonic clock (immune to wall-clock jumps)."""
    if uses_sim_time(node):
        clock = node.get_clock()
        return lambda: clock.now().nanoseconds * 1e-9
    import time

    return time.monotonic


def header_stamp_ns(data: bytes) -> int | None:
    """The header stamp (ns) of a serialized message that starts with a std_msgs/Header (CDR), else None."""
    if len(data) < 12 or data[0] != 0 or data[1] not in (0, 1):
        return None
    order = "little" if data[1] == 1 else "big"
    return int.from_bytes(data[4:8], order, signed=True) * 1_000_000_000 + int.from_bytes(data[8:12], order)


def receive_clock(node: Node) -> Callable[[bytes], int]:
    """Receive time (ns) of a raw message: the wall clock, or under ``use_sim_time`` the /clock time, but
    never before the message's own stamp: on the simulated plant's time a step's messages go out
    before the step's /clock does (``rads_model.sim_clock``), so they are taken at their stamp."""
    if not uses_sim_time(node):
        import time

        return lambda _data: time.time_ns()
    clock = node.get_clock()
    return lambda data: max(clock.now().nanoseconds, header_stamp_ns(data) or 0)


def positive(value) -> bool:
    return isinstance(value, (int, float)) and np.isfinite(value) and value > 0


def stamp_ns(stamp: Time) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def joint_state(stamp: Time, names: Sequence[str], positions, velocities=None, efforts=None) -> JointState:
    message = JointState()
    message.header.stamp = stamp
    message.name = list(names)
    message.position = [float(v) for v in positions]
    if velocities is not None:
        message.velocity = [float(v) for v in velocities]
    if efforts is not None:
        message.effort = [float(v) for v in efforts]
    return message


def point_cloud(stamp: Time, frame_id: str, columns: dict[str, np.ndarray]) -> PointCloud2:
    """Unorganized float32 cloud with one field per column (first three should be x, y, z)."""
    names = list(columns)
    data = np.stack([np.asarray(columns[n], dtype=np.float32).reshape(-1) for n in names], axis=-1)
    message = PointCloud2()
    message.header.stamp = stamp
    message.header.frame_id = frame_id
    message.height = 1
    message.width = data.shape[0]
    message.fields = [PointField(name=n, offset=4 * i, datatype=PointField.FLOAT32, count=1)
                      for i, n in enumerate(names)]
    message.is_bigendian = sys.byteorder == "big"
    message.point_step = 4 * len(names)
    message.row_step = message.point_step * message.width
    message.is_dense = True
    message.data = data.tobytes()
    return message


def cloud_columns(message: PointCloud2) -> dict[str, np.ndarray]:
    """Inverse of ``point_cloud`` for float32 clouds."""
    count = len(message.fields)
    data = np.frombuffer(bytes(message.data), dtype=np.float32).reshape(-1, count)
    return {field.name: data[:, i] for i, field in enumerate(message.fields)}


class LatestWorker:
    """A thread that runs ``job(item)`` on the latest submitted item; older unstarted items are dropped.

    Keeps slow work (a surface solve) off the executor thread so the fixed-rate callbacks keep
    their rate; ``dropped`` counts items replaced before they started.  With ``keep_all`` it drops
    nothing: every item runs, in order (a stream whose every item matters, such as the surfaces a
    simulated ball rolls on), and ``backlog`` / ``max_backlog`` say how far behind it is / was.
    """

    def __init__(self, job: Callable[[object], None], name: str, keep_all: bool = False):
        self._job = job
        self._items: deque = deque()
        self._keep_all = keep_all
        self._stopping = False
        self._ready = threading.Condition()
        self.dropped = 0
        self.max_backlog = 0
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._thread.start()

    @property
    def stopping(self) -> bool:
        return self._stopping

    @property
    def backlog(self) -> int:
        """Items waiting to start."""
        return len(self._items)

    def submit(self, item) -> None:
        with self._ready:
            if self._items and not self._keep_all:
                self.dropped += len(self._items)
                self._items.clear()
            self._items.append(item)
            self.max_backlog = max(self.max_backlog, len(self._items))
            self._ready.notify()

    def _loop(self) -> None:
        while True:
            with self._ready:
                while not self._items and not self._stopping:
                    self._ready.wait()
                if self._stopping:
                    return
                item = self._items.popleft()
            self._job(item)

    def stop(self, timeout_s: float = 5.0) -> None:
        with self._ready:
            self._stopping = True
            self._ready.notify()
        self._thread.join(timeout_s)


_interrupted = threading.Event()


class interrupts_deferred:
    """A block that a Ctrl-C or SIGTERM does not cut in two (a message sent and counted): the signals
    are held for its duration and handled as it ends."""

    SIGNALS = {signal.SIGINT, signal.SIGTERM}

    def __enter__(self):
        self._previous = signal.pthread_sigmask(signal.SIG_BLOCK, self.SIGNALS)

    def __exit__(self, *_exc):
        signal.pthread_sigmask(signal.SIG_SETMASK, self._previous)
        return False


def _on_sigint(_signum, _frame) -> None:
    _interrupted.set()
    raise KeyboardInterrupt


#: Longest wait for work (s) before the main loop is back in Python, where a Ctrl-C is handled.
SPIN_POLL_S = 0.1


def run(node_factory: Callable[[], Node], args: list[str] | None = None) -> int:
    """Init rclpy, build the node, spin until Ctrl-C/SIGTERM, shut down cleanly; return an exit code.

    Ctrl-C does not depend on rclpy waking the executor: Python runs a signal's handler only once
    the main thread is back from C, so the executor waits at most ``SPIN_POLL_S`` at a time, and a
    KeyboardInterrupt lost in a finalizer (where Python only prints it) still ends the loop.
    ``kill -USR1 <pid>`` prints every thread's stack to stderr and the node runs on: a stuck node
    says where it is stuck.
    """
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:  # Python's own behaviour, remembered
        signal.signal(signal.SIGINT, _on_sigint)                        # (rclpy's handler chains to it)
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    _interrupted.clear()
    rclpy.init(args=args)
    node = None
    executor = SingleThreadedExecutor()
    try:
        node = node_factory()
        executor.add_node(node)
        while rclpy.ok() and not _interrupted.is_set():
            executor.spin_once(timeout_sec=SPIN_POLL_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RunFinished as done:
        rclpy.logging.get_logger("rads").info(str(done))
    except NodeFailure as error:
        rclpy.logging.get_logger("rads").fatal(str(error))
        return 1
    except RuntimeError:
        # rclpy can fail to take a message that raced the context's shutdown (SIGINT/SIGTERM), or
        # whose conversion to Python the SIGINT's KeyboardInterrupt broke off (a large image):
        # the node is stopping anyway; anything else while the context is up is a real error
        if rclpy.ok() and not _interrupted.is_set():
            raise
    except ValueError as error:  # invalid parameter, scene or sequence: already a clear message
        rclpy.logging.get_logger("rads").fatal(str(error))
        return 2
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if close is not None:  # the context may be shut down already: log without rosout
                close(rclpy.logging.get_logger(f"rads.{node.get_name()}"))
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown()
        if rclpy.ok():
            rclpy.shutdown()
    return 0


def node_main(node_factory: Callable[[], Node], doc: str, usage: str, argv: list[str] | None = None) -> int:
    """A node module's ``main``: ``--help`` prints the module docstring and usage, else run the node."""
    argv = sys.argv if argv is None else argv
    if "-h" in argv or "--help" in argv:
        print(doc.strip() + "\n\nusage: " + usage)
        return 0
    return run(node_factory, argv)
