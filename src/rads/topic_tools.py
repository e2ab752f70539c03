"""Looking at a running stack over DDS: topics, messages, rates, nodes, parameters (thin rclpy parts).

What ``ros2 topic|node|param`` do, without the ``ros2`` CLI (not on PyPI):
a short-lived hidden node (``_rads_cli_<pid>``) on the given domain reads the
graph, subscribes, or calls a node's parameter services.  Messages become
plain dicts with ``message_to_dict`` (``rosidl_runtime_py`` is not in the
wheels): nested messages as dicts, arrays as lists, non-finite floats as
``None`` when the output is JSON.
"""

from __future__ import annotations

import array
import contextlib
import math
import os
import time
from dataclasses import dataclass
from typing import Callable, Iterator

import numpy as np


class ToolError(RuntimeError):
    """The graph does not have what was asked for (no such topic or node, no answer in time)."""


# ---------------------------------------------------------------- messages to plain data (no rclpy needed)

def message_to_dict(message, finite_only: bool = False, arrays: bool = True):
    """A ROS message (rclpy class instance) as nested dicts, lists and scalars, in field order.

    ``finite_only``: NaN and inf become ``None`` (JSON has no such numbers).  ``arrays=False``
    summarises every sequence as ``"<sequence of N>"`` (``ros2 topic echo --no-arr``).
    """
    if hasattr(message, "get_fields_and_field_types"):
        return {name: message_to_dict(getattr(message, name), finite_only, arrays)
                for name in message.get_fields_and_field_types()}
    if isinstance(message, (list, tuple, array.array, np.ndarray, bytes, bytearray)):
        if not arrays:
            return f"<sequence of {len(message)}>"
        if isinstance(message, (bytes, bytearray)):
            return list(message)
        return [message_to_dict(v, finite_only, arrays) for v in message]
    if isinstance(message, np.generic):
        message = message.item()
    if isinstance(message, float) and finite_only and not math.isfinite(message):
        return None
    return message


# ---------------------------------------------------------------- a session on the graph

@dataclass
class Session:
    node: object
    executor: object
    context: object

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.05, max(0.0, end - time.monotonic())))

    def spin_until(self, condition: Callable[[], bool], timeout_s: float | None) -> bool:
        end = None if timeout_s is None else time.monotonic() + timeout_s
        while not condition():
            if end is not None and time.monotonic() >= end:
                return False
            self.executor.spin_once(timeout_sec=0.05)
        return True


def apply_ros_environment(domain_id: int | None, network: bool) -> None:
    """Domain and discovery range as ``rads launch --domain-id/--network`` set them, for this process."""
    from .stack import ros_environment

    env = ros_environment(domain_id, localhost_only=not network)
    for name in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE"):
        if name in env:
            os.environ[name] = env[name]


@contextlib.contextmanager
def ros_session(domain_id: int | None = None, network: bool = False, name: str | None = None) -> Iterator[Session]:
    """rclpy up on its own context, one node and an executor; all shut down on exit (also on Ctrl-C)."""
    apply_ros_environment(domain_id, network)
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    context = Context()
    rclpy.init(context=context)
    node = executor = None
    try:
        node = rclpy.create_node(name or f"_rads_cli_{os.getpid()}", context=context,
                                 start_parameter_services=False)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        yield Session(node, executor, context)
    finally:
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=context)


def stop_on_signals() -> None:
    """SIGINT and SIGTERM end a command as Ctrl-C does (KeyboardInterrupt), also when the shell that
    started it in the background made it ignore SIGINT."""
    import signal

    def stop(_signum, _frame):
        raise KeyboardInterrupt

    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, stop)


def message_class(msgtype: str):
    """``pkg/msg/Name`` -> the rclpy message class."""
    import importlib

    package, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


# ---------------------------------------------------------------- topics

#: Keep listening while the graph still changed this recently (discovery trickles in on a busy machine).
SETTLE_S = 1.0


def settled(session: Session, spin_s: float, look: Callable[[], object]):
    """``look()`` after at least ``spin_s`` of discovery, longer (up to twice that) while its answer
    still changed within the last ``SETTLE_S``."""
    start = time.monotonic()
    answer, changed = look(), start
    while True:
        now = time.monotonic()
        if now - start >= 2 * spin_s or (now - start >= spin_s and now - changed >= SETTLE_S):
            return answer
        session.spin_for(0.1)
        latest = look()
        if latest != answer:
            answer, changed = latest, time.monotonic()


def topic_types(session: Session, spin_s: float) -> dict[str, list[str]]:
    """Every topic the graph shows after ``spin_s`` seconds of discovery (``settled``), with its types."""
    return settled(session, spin_s, lambda: dict(session.node.get_topic_names_and_types()))


def wait_for_topic(session: Session, topic: str, timeout_s: float | None, notice_after_s: float | None = None,
                   notice: Callable[[], None] | None = None) -> str:
    """The type of ``topic`` once a publisher of it is discovered; ``ToolError`` after the timeout.
    ``notice()`` is called once if nothing is found within ``notice_after_s``."""
    found: dict[str, str] = {}
    start = time.monotonic()

    def discovered() -> bool:
        if notice is not None and "noticed" not in found and notice_after_s is not None \
                and time.monotonic() - start >= notice_after_s:
            found["noticed"] = ""
            notice()
        for name, types in session.node.get_topic_names_and_types():
            if name == topic and types and session.node.count_publishers(topic):
                found["type"] = types[0]
                return True
        return False

    if not session.spin_until(discovered, timeout_s):
        raise ToolError(f"no publisher of {topic} within {timeout_s:g} s")
    return found["type"]


def matching_qos(node, topic: str, depth: int = 100):
    """A QoS that matches every publisher of ``topic``: best effort if any offers only that,
    transient local if all of them keep samples for late joiners (as ``ros2 topic echo``)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    offered = [info.qos_profile for info in node.get_publishers_info_by_topic(topic)]
    reliability = ReliabilityPolicy.BEST_EFFORT if any(
        p.reliability == ReliabilityPolicy.BEST_EFFORT for p in offered) else ReliabilityPolicy.RELIABLE
    durability = DurabilityPolicy.TRANSIENT_LOCAL if offered and all(
        p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in offered) else DurabilityPolicy.VOLATILE
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability, durability=durability)


@dataclass
class RateWindow:
    """Receive times of the last ``size`` messages and their rate statistics (``ros2 topic hz``)."""

    size: int = 1000

    def __post_init__(self):
        self.times: list[float] = []
        self.total = 0

    def add(self, t: float) -> None:
        self.times.append(t)
        self.total += 1
        if len(self.times) > self.size:
            del self.times[: len(self.times) - self.size]

    def line(self) -> str | None:
        if len(self.times) < 2:
            return None
        gaps = np.diff(self.times)
        rate = 1.0 / gaps.mean() if gaps.mean() > 0 else math.inf
        return (f"average rate: {rate:.3f} Hz  min {gaps.min():.4f} s  max {gaps.max():.4f} s  "
                f"std dev {gaps.std():.5f} s  window {len(self.times)}")


# ---------------------------------------------------------------- nodes and parameters

def node_names(session: Session, spin_s: float, hidden: bool = False) -> list[str]:
    """Fully qualified names of the nodes discovered after ``spin_s`` (``settled``); hidden ``_`` names
    only if asked."""
    def look() -> list[str]:
        return sorted({namespace.rstrip("/") + "/" + name
                       for name, namespace in session.node.get_node_names_and_namespaces()
                       if name != session.node.get_name() and (hidden or not name.startswith("_"))})

    return settled(session, spin_s, look)


def qualified(node_name: str) -> str:
    return node_name if node_name.startswith("/") else "/" + node_name


def _parameter_client(session: Session, node_name: str, timeout_s: float):
    from rclpy.parameter_client import AsyncParameterClient

    client = AsyncParameterClient(session.node, qualified(node_name))
    if not session.spin_until(client.services_are_ready, timeout_s):
        raise ToolError(f"node {qualified(node_name)} does not answer on its parameter services "
                        f"within {timeout_s:g} s (is it running, on this domain?)")
    return client


def _result(session: Session, future, what: str, timeout_s: float):
    if not session.spin_until(future.done, timeout_s):
        raise ToolError(f"{what}: no reply within {timeout_s:g} s")
    return future.result()


PARAMETER_TYPES = ("bool", "integer", "double", "string", "byte_array", "bool_array", "integer_array",
                   "double_array", "string_array")


def get_parameter(session: Session, node_name: str, name: str, timeout_s: float = 10.0):
    """(python value, type name) of a remote node's parameter; ``ToolError`` if it is not set."""
    from rcl_interfaces.msg import ParameterType
    from rclpy.parameter import parameter_value_to_python

    client = _parameter_client(session, node_name, timeout_s)
    reply = _result(session, client.get_parameters([name]), f"get {name} on {qualified(node_name)}", timeout_s)
    if not reply.values or reply.values[0].type == ParameterType.PARAMETER_NOT_SET:
        raise ToolError(f"node {qualified(node_name)} has no parameter {name!r}")
    value = reply.values[0]
    types = {getattr(ParameterType, f"PARAMETER_{kind.upper()}"): kind for kind in PARAMETER_TYPES}
    return parameter_value_to_python(value), types[value.type]


def coerce(value, current_type: str):
    """A YAML-typed command-line value in the parameter's current type where that loses nothing
    (an integer for a double, a list of integers for a double array)."""
    if current_type == "double" and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if current_type == "double_array" and isinstance(value, list) and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        return [float(v) for v in value]
    return value


def set_parameter(session: Session, node_name: str, name: str, text: str, timeout_s: float = 10.0):
    """Set a remote node's parameter from its command-line text (YAML scalar or list); returns the
    value sent.  ``ToolError`` with the node's reason if it refuses."""
    import yaml
    from rclpy.parameter import Parameter

    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        value = text
    if value is None:
        value = text
    _, current_type = get_parameter(session, node_name, name, timeout_s)
    value = coerce(value, current_type)
    try:
        parameter = Parameter(name, value=value)
    except TypeError as error:
        raise ToolError(f"{name}: cannot send {text!r} as a parameter value: {error}") from None
    client = _parameter_client(session, node_name, timeout_s)
    reply = _result(session, client.set_parameters([parameter]), f"set {name} on {qualified(node_name)}",
                    timeout_s)
    (result,) = reply.results
    if not result.successful:
        raise ToolError(f"node {qualified(node_name)} refused {name} = {value!r}: {result.reason or 'no reason given'}")
    return value
