"""Reading the stack's bags: summaries and plots (rosbags, ROS-free)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator, Optional

import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import ReaderError

from .bagfile import RUN_INFO_TOPIC, TYPESTORE


STATE_TOPIC, COMMAND_TOPIC, SURFACE_TOPIC = "/rads/servo/state", "/rads/servo/command", "/rads/model/surface"
TRACKED_TOPIC, MODEL_TOPIC = "/rads/ball/position", "/rads/model/ball"
#: What ``plot`` and the bag report read.
PLOT_TOPICS = (STATE_TOPIC, COMMAND_TOPIC, SURFACE_TOPIC, TRACKED_TOPIC, MODEL_TOPIC)


class BagError(ValueError):
    """A bag that cannot be opened or lacks what is asked of it."""


@dataclass
class TopicSummary:
    topic: str
    msgtype: str
    count: int
    first_ns: int
    last_ns: int

    @property
    def rate_hz(self) -> float:
        span = (self.last_ns - self.first_ns) / 1e9
        return (self.count - 1) / span if self.count > 1 and span > 0 else 0.0


def _open(path: Path) -> AnyReader:
    if not Path(path).exists():
        raise BagError(f"{path}: no such bag")
    try:
        reader = AnyReader([Path(path)], default_typestore=TYPESTORE)
        reader.open()
    except (ReaderError, OSError, KeyError, ValueError) as error:
        raise BagError(f"{path}: cannot open bag: {error}") from None
    return reader


Progress = Optional[Callable[[], None]]  # called after each message read


def message_count(path: Path, topics) -> int:
    """How many messages the bag holds on ``topics``."""
    reader = _open(path)
    try:
        return sum(c.msgcount for c in reader.connections if c.topic in topics)
    finally:
        reader.close()


def _topic_messages(path: Path, topic: str, progress: Progress = None) -> Iterator:
    """The deserialized messages on ``topic``, in the bag's order; none for a topic the bag lacks."""
    reader = _open(path)
    connections = [c for c in reader.connections if c.topic == topic]
    try:
        # an empty list would mean every topic to rosbags
        for connection, _t, raw in reader.messages(connections) if connections else ():
            yield reader.deserialize(raw, connection.msgtype)
            if progress is not None:
                progress()
    finally:
        reader.close()


def summarize(path: Path) -> tuple[list[TopicSummary], dict]:
    """Per-topic counts/times and the run info stored in the bag."""
    reader = _open(path)
    try:
        stats: dict[str, TopicSummary] = {}
        run_info = {}
        for connection, timestamp, raw in reader.messages():
            entry = stats.get(connection.topic)
            if entry is None:
                entry = stats[connection.topic] = TopicSummary(connection.topic, connection.msgtype, 0, timestamp,
                                                               timestamp)
            entry.count += 1
            entry.first_ns, entry.last_ns = min(entry.first_ns, timestamp), max(entry.last_ns, timestamp)
            if connection.topic == RUN_INFO_TOPIC and not run_info:
                run_info = json.loads(reader.deserialize(raw, connection.msgtype).data)
    finally:
        reader.close()
    return sorted(stats.values(), key=lambda s: s.topic), run_info


def format_info(path: Path) -> str:
    topics, run_info = summarize(path)
    if not topics:
        return f"{path}: empty bag"
    start = min(t.first_ns for t in topics)
    end = max(t.last_ns for t in topics)
    lines = [f"bag       {path}",
             f"scene     {run_info.get('scene_name', '?')} ({run_info.get('mode', '?')})",
             f"duration  {(end - start) / 1e9:.2f} s",
             f"messages  {sum(t.count for t in topics)}",
             "",
             f"{'topic':<24} {'type':<32} {'count':>7} {'rate Hz':>8}"]
    lines += [f"{t.topic:<24} {t.msgtype:<32} {t.count:>7d} {t.rate_hz:>8.1f}" for t in topics]
    return "\n".join(lines)


def joint_series(path: Path, topic: str, progress: Progress = None) -> tuple[list[str], np.ndarray, np.ndarray]:
    """(names, stamps s, positions (n, joints)) of a JointState topic, by header stamp."""
    names, stamps, rows = None, [], []
    for message in _topic_messages(path, topic, progress):
        if names is None:
            names = list(message.name)
        order = [list(message.name).index(n) for n in names]
        stamps.append(message.header.stamp.sec + message.header.stamp.nanosec * 1e-9)
        rows.append(np.asarray(message.position)[order])
    if names is None:
        raise BagError(f"{path}: no messages on {topic}")
    return names, np.array(stamps), np.array(rows)


def point_series(path: Path, topic: str, progress: Progress = None) -> tuple[np.ndarray, np.ndarray]:
    """(stamps s, points (n, 3)) of a PointStamped topic, by header stamp; empty arrays without messages."""
    stamps, points = [], []
    for message in _topic_messages(path, topic, progress):
        stamps.append(message.header.stamp.sec + message.header.stamp.nanosec * 1e-9)
        points.append((message.point.x, message.point.y, message.point.z))
    order = np.argsort(stamps, kind="stable")
    return np.array(stamps)[order], np.array(points, dtype=float).reshape(-1, 3)[order]


def surface_series(path: Path, topic: str = SURFACE_TOPIC,
                   progress: Progress = None) -> tuple[np.ndarray, np.ndarray]:
    """(stamps s, fields (n, points, k)) of the float32 surface clouds; fields ordered as in the cloud."""
    stamps, clouds = [], []
    for message in _topic_messages(path, topic, progress):
        count = len(message.fields)
        clouds.append(np.frombuffer(bytes(message.data), dtype=np.float32).reshape(-1, count))
        stamps.append(message.header.stamp.sec + message.header.stamp.nanosec * 1e-9)
    if not clouds:
        raise BagError(f"{path}: no messages on {topic}")
    return np.array(stamps), np.stack(clouds)


def plot(path: Path, out: Path, at_s=None, progress: Progress = None) -> list[Path]:
    """Commanded vs reported servo angles and the predicted surface over time as the PNG ``out``, and
    height maps of the surface at ``at_s`` (s from the bag's start; default a few evenly spread
    instants) as ``<out stem>_surface.png`` beside it: (the two files).  ``progress()`` after each
    of the ``message_count(path, PLOT_TOPICS)`` messages read."""
    from .bag_report import plot_surfaces

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names, t_state, state = joint_series(path, STATE_TOPIC, progress)
    try:
        command_names, t_command, command = joint_series(path, COMMAND_TOPIC, progress)
    except BagError:
        command_names, t_command, command = [], np.array([]), np.empty((0, 0))
    t_surface, surface = surface_series(path, progress=progress)
    start = min(t_state[0], t_command[0] if len(t_command) else t_state[0], t_surface[0])
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(10, 7), sharex=True)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, name in enumerate(names):
        colour = colours[i % len(colours)]
        top.plot(t_state - start, np.degrees(state[:, i]), color=colour, lw=1.2, label=f"{name} reported")
        if name in command_names:
            j = command_names.index(name)
            top.plot(t_command - start, np.degrees(command[:, j]), color=colour, lw=0.8, ls="--")
    top.set_ylabel("servo angle [deg]")
    top.set_title("servo angles: reported (solid) vs commanded (dashed)")
    top.legend(fontsize=6, ncol=3, loc="upper right")
    angle = np.degrees(surface[:, :, 3]) if surface.shape[2] > 3 else None
    z = surface[:, :, 2] * 1e3
    if angle is not None:
        bottom.fill_between(t_surface - start, angle.min(axis=1), angle.max(axis=1), alpha=0.25,
                            label="cell angle range [deg]")
        bottom.plot(t_surface - start, angle.mean(axis=1), label="mean cell angle [deg]")
    bottom.plot(t_surface - start, z.max(axis=1), label="max height [mm]")
    bottom.plot(t_surface - start, z.min(axis=1), label="min height [mm] (0 at the geometric level)")
    bottom.set_xlabel("time [s]")
    bottom.set_title("predicted surface")
    bottom.legend(fontsize=7)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    maps = plot_surfaces(out.with_name(f"{out.stem}_surface.png"), start, (t_surface, surface),
                         point_series(path, MODEL_TOPIC, progress), point_series(path, TRACKED_TOPIC, progress), at_s)
    return [out, maps]
