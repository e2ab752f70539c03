"""Playing a bag back with its recorded timing (ROS-free core; the publishers are injected).

Message k of a pass is due at ``t0 + (recv_k - first) / rate`` on the monotonic
clock, ``recv`` being the receive time the recorder stored and ``first`` the
first played receive time (the bag start plus ``start_s``).  The player sleeps
until each due time, publishes, and keeps the lateness (publish time minus due
time) of every message.  With a clock rate it also publishes the bag time
``first + (now - t0) rate`` on a fixed grid between messages, as
``ros2 bag play --clock`` does, so nodes with ``use_sim_time`` run on the
recorded time.  A late clock tick is not followed by a burst: ticks a period
or more behind are skipped.
"""

from __future__ import annotations

import collections
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator, Sequence

import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.interfaces import Qos
from rosbags.rosbag2 import ReaderError

from .bagfile import RUN_INFO_TOPIC, TYPESTORE


#: An hour of a 100 Hz topic.
LATENESS_HISTORY = 360_000


class PlayError(ValueError):
    """A bag that cannot be played as asked (missing, unreadable, unknown topic, bad option)."""


@dataclass(frozen=True)
class PlayOptions:
    topics: tuple[str, ...] = ()  # empty: every topic of the bag but /rads/run_info
    rate: float = 1.0
    start_s: float = 0.0  # skip this much of the bag's beginning
    loop: bool = False
    clock_hz: float | None = None  # publish /clock at this rate; None: no /clock

    def __post_init__(self):
        if not (math.isfinite(self.rate) and self.rate > 0):
            raise PlayError(f"rate must be a positive number, got {self.rate!r}")
        if not (math.isfinite(self.start_s) and self.start_s >= 0):
            raise PlayError(f"start must be a number of seconds >= 0, got {self.start_s!r}")
        if self.clock_hz is not None and not (math.isfinite(self.clock_hz) and self.clock_hz > 0):
            raise PlayError(f"clock rate must be a positive number, got {self.clock_hz!r}")


@dataclass(frozen=True)
class PlayedTopic:
    topic: str
    msgtype: str
    count: int  # messages in the bag
    qos: tuple[Qos, ...]  # the publishers' offered QoS, as recorded


@dataclass
class PlayReport:
    published: dict[str, int] = field(default_factory=dict)
    #: publish time minus due time of the last LATENESS_HISTORY messages (bounded for --loop)
    lateness_s: collections.deque = field(default_factory=lambda: collections.deque(maxlen=LATENESS_HISTORY))
    clock_ticks: int = 0
    last_clock_ns: int = -1
    passes: int = 0
    wall_s: float = 0.0
    interrupted: bool = False

    @property
    def messages(self) -> int:
        return sum(self.published.values())

    def summary(self) -> str:
        counts = ", ".join(f"{t} {n}" for t, n in sorted(self.published.items()))
        line = (f"played {self.messages} messages in {self.wall_s:.2f} s"
                f"{' (interrupted)' if self.interrupted else ''}"
                f"{f', {self.passes} passes' if self.passes > 1 else ''} ({counts or 'none'})")
        if self.lateness_s:
            late = np.asarray(self.lateness_s) * 1e3
            p50, p99 = np.percentile(late, [50, 99])
            line += f"; lateness p50 {p50:.3f} ms, p99 {p99:.3f} ms, max {late.max():.3f} ms"
        if self.clock_ticks:
            line += f"; /clock published {self.clock_ticks} times"
        return line


@dataclass(frozen=True)
class Timeline:
    """Bag time <-> monotonic time for one pass."""

    first_ns: int  # bag time of the pass's start
    t0: float  # monotonic time of the pass's start
    rate: float

    def due(self, recv_ns: int) -> float:
        return self.t0 + (recv_ns - self.first_ns) * 1e-9 / self.rate

    def bag_ns(self, monotonic_s: float) -> int:
        return self.first_ns + int(round((monotonic_s - self.t0) * self.rate * 1e9))


class BagSource:
    """An open bag: its topics (with their recorded QoS) and its messages in receive-time order."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if not self.path.exists():
            raise PlayError(f"{self.path}: no such bag")
        try:
            self.reader = AnyReader([self.path], default_typestore=TYPESTORE)
            self.reader.open()
        except (ReaderError, OSError, KeyError, ValueError) as error:
            raise PlayError(f"{self.path}: cannot open bag: {error}") from None
        topics: dict[str, PlayedTopic] = {}
        for connection in self.reader.connections:
            qos = tuple(getattr(connection.ext, "offered_qos_profiles", ()) or ())
            known = topics.get(connection.topic)
            count = connection.msgcount + (known.count if known else 0)
            topics[connection.topic] = PlayedTopic(connection.topic, connection.msgtype, count,
                                                   qos or (known.qos if known else ()))
        self.topics = topics

    @property
    def start_ns(self) -> int:
        return self.reader.start_time

    @property
    def end_ns(self) -> int:
        return self.reader.end_time

    def select(self, wanted: Sequence[str]) -> list[PlayedTopic]:
        """The topics to play: ``wanted`` (each must be in the bag), or all but the run info."""
        if not wanted:
            return [t for name, t in sorted(self.topics.items()) if name != RUN_INFO_TOPIC]
        missing = [t for t in wanted if t not in self.topics]
        if missing:
            raise PlayError(f"{self.path}: no topic {', '.join(missing)} in the bag (it has "
                            f"{', '.join(sorted(self.topics))})")
        return [self.topics[t] for t in dict.fromkeys(wanted)]

    def run_info(self) -> dict:
        """The run info the recorder stored first in the bag ({} if none)."""
        connections = [c for c in self.reader.connections if c.topic == RUN_INFO_TOPIC]
        for connection, _timestamp, raw in self.reader.messages(connections):
            return json.loads(self.reader.deserialize(raw, connection.msgtype).data)
        return {}

    def messages(self, topics: Sequence[str], start_ns: int) -> Iterator[tuple[str, int, bytes]]:
        connections = [c for c in self.reader.connections if c.topic in set(topics)]
        for connection, timestamp, raw in self.reader.messages(connections, start=start_ns):
            yield connection.topic, timestamp, bytes(raw)

    def close(self) -> None:
        self.reader.close()


def _sleep_until(deadline: float) -> None:
    delay = deadline - time.monotonic()
    if delay > 0:
        time.sleep(delay)


def play(source: BagSource, topics: Sequence[str], options: PlayOptions,
         publish: Callable[[str, bytes], None], publish_clock: Callable[[int], None] | None = None,
         sleep_until: Callable[[float], None] = _sleep_until,
         now: Callable[[], float] = time.monotonic) -> PlayReport:
    """Publish the bag's messages on ``topics`` at their recorded times; Ctrl-C ends it early.

    ``publish(topic, raw)`` sends one serialized message, ``publish_clock(bag_ns)`` one /clock
    (called only when ``options.clock_hz`` is set).
    """
    report = PlayReport()
    first_ns = source.start_ns + int(round(options.start_s * 1e9))
    if first_ns > source.end_ns:
        raise PlayError(f"start {options.start_s:g} s lies beyond the bag's end "
                        f"({(source.end_ns - source.start_ns) * 1e-9:.2f} s)")
    clock_period = None if options.clock_hz is None or publish_clock is None else 1.0 / options.clock_hz
    began = now()
    try:
        while True:
            report.passes += 1
            timeline = Timeline(first_ns, now(), options.rate)
            tick = 0  # index of the next clock tick, at t0 + tick period
            last_ns = first_ns
            for topic, recv_ns, raw in source.messages(topics, first_ns):
                due = timeline.due(recv_ns)
                if clock_period is not None:
                    tick = _clock_ticks(timeline, tick, due, clock_period, publish_clock, report, sleep_until, now)
                sleep_until(due)
                publish(topic, raw)
                report.lateness_s.append(now() - due)
                report.published[topic] = report.published.get(topic, 0) + 1
                last_ns = recv_ns
            if clock_period is not None and last_ns > report.last_clock_ns:  # the clock ends where the messages do
                publish_clock(last_ns)
                report.last_clock_ns = last_ns
                report.clock_ticks += 1
            if not options.loop:
                break
    except KeyboardInterrupt:
        report.interrupted = True
    report.wall_s = now() - began
    return report


def _clock_ticks(timeline: Timeline, tick: int, until: float, period: float,
                 publish_clock: Callable[[int], None], report: PlayReport,
                 sleep_until: Callable[[float], None], now: Callable[[], float]) -> int:
    """Publish the clock ticks due up to ``until``; returns the next tick's index."""
    while timeline.t0 + tick * period <= until:
        at = timeline.t0 + tick * period
        sleep_until(at)
        report.last_clock_ns = timeline.bag_ns(at)
        publish_clock(report.last_clock_ns)
        report.clock_ticks += 1
        tick += 1
        behind = now() - (timeline.t0 + tick * period)
        if behind >= period:  # a stall: keep the grid, drop the ticks it missed
            tick = math.floor((now() - timeline.t0) / period + 1e-9) + 1
    return tick
