"""The lockstep barrier's bookkeeping (ROS-free): when may the simulated clock advance?

In lockstep the plant owns time (``rads_model.sim_clock``).  Every node of the loop is a
*participant*: it reports its progress, cumulative and in order, on ``/rads/sim/progress``:

- ``acted_ns``: the latest clock time (ns) it has acted on (``JOINED``: none yet, it is ready for
  the first);
- ``due_ns``: the next clock time it must act on (its frame or command period makes it due); none
  for a *passive* participant, which only takes messages (the tracker, the recorder);
- ``published``: how many messages it has published so far on each of its counted topics;
- ``consumed``: how many it has taken so far from each of its counted inputs;
- ``subscribers``: how many subscribers each of its counted outputs has matched (while it joins).

Time 0 comes once every participant has joined and every counted output, the plant's included,
has matched every participant that reads its topic: a message sent before its reader matched
would be lost, and the barrier would wait for it for ever.

The clock may advance past time T when the loop is *quiescent* at T: no participant is due at or
before T (each has acted on its due times up to T), and every message published so far on a counted topic (by the plant or any participant) has
been consumed by every participant that reads that topic.  Counting, not stamps, is what makes
the barrier immune to DDS delivering two topics in either order: a participant's report that it
published a command arrives, perhaps, before the command itself, and the plant then waits for it.

``Progress`` is one report (and its wire form, key/value strings, ``to_pairs``/``from_pairs``);
``Barrier`` holds the latest report of each participant and answers ``waiting_on(T)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

#: ``acted_ns`` of a participant that has joined but not acted on any clock time yet.
JOINED = -1
ACTED_KEY = "acted_ns"
DUE_KEY = "due_ns"
PUBLISHED_PREFIX = "published "
CONSUMED_PREFIX = "consumed "
SUBSCRIBERS_PREFIX = "subscribers "


class LockstepError(RuntimeError):
    """A lockstep run cannot go on: a participant stopped answering, or a report is malformed."""


@dataclass
class Progress:
    """One participant's cumulative progress (see the module docstring)."""

    node: str
    acted_ns: int = JOINED
    due_ns: int | None = None  # None: passive
    published: dict[str, int] = field(default_factory=dict)
    consumed: dict[str, int] = field(default_factory=dict)
    subscribers: dict[str, int] = field(default_factory=dict)

    def to_pairs(self) -> list[tuple[str, str]]:
        pairs = [(ACTED_KEY, str(self.acted_ns))]
        if self.due_ns is not None:
            pairs.append((DUE_KEY, str(self.due_ns)))
        pairs += [(PUBLISHED_PREFIX + topic, str(n)) for topic, n in sorted(self.published.items())]
        pairs += [(CONSUMED_PREFIX + topic, str(n)) for topic, n in sorted(self.consumed.items())]
        pairs += [(SUBSCRIBERS_PREFIX + topic, str(n)) for topic, n in sorted(self.subscribers.items())]
        return pairs

    @classmethod
    def from_pairs(cls, node: str, pairs) -> "Progress":
        """Parse a report; ``LockstepError`` names the node and the key that is not understood."""
        progress = cls(node)
        key = ""
        try:
            for key, value in pairs:
                if key == ACTED_KEY:
                    progress.acted_ns = int(value)
                elif key == DUE_KEY:
                    progress.due_ns = int(value)
                elif key.startswith(PUBLISHED_PREFIX):
                    progress.published[key[len(PUBLISHED_PREFIX):]] = int(value)
                elif key.startswith(CONSUMED_PREFIX):
                    progress.consumed[key[len(CONSUMED_PREFIX):]] = int(value)
                elif key.startswith(SUBSCRIBERS_PREFIX):
                    progress.subscribers[key[len(SUBSCRIBERS_PREFIX):]] = int(value)
                else:
                    raise ValueError(f"unknown key {key!r}")
        except ValueError as error:
            raise LockstepError(f"lockstep progress of {node!r} not understood at {key!r}: {error}") from None
        return progress


class Barrier:
    """The latest progress of every expected participant, and the plant's own publications."""

    def __init__(self, participants, slack: dict[str, int] | None = None):
        self.expected = tuple(participants)
        #: topic -> how many of its newest messages a reader may still be working on when the clock advances
        #: (1 on the camera's images lets the tracker work on a frame while the plant steps on)
        self.slack = dict(slack or {})
        if any(not isinstance(n, int) or n < 0 for n in self.slack.values()):
            raise LockstepError(f"lockstep slack must be whole numbers >= 0, got {self.slack}")
        if len(set(self.expected)) != len(self.expected):
            raise LockstepError(f"lockstep participants named twice: {list(self.expected)}")
        self.progress: dict[str, Progress] = {}
        self.own_published: dict[str, int] = {}  # the plant's publications on counted topics
        self.sources: set[str] = set()  # participants with counted outputs (the others are sinks: a recorder)

    def report(self, progress: Progress) -> None:
        """Take a participant's report (a node not expected is ignored: it is not part of the loop)."""
        if progress.node in self.expected:
            self.progress[progress.node] = progress
            if progress.subscribers or progress.published:
                self.sources.add(progress.node)

    def count_own(self, topic: str, n: int = 1) -> None:
        self.own_published[topic] = self.own_published.get(topic, 0) + n

    def missing(self) -> list[str]:
        """Expected participants that have not reported at all."""
        return [name for name in self.expected if name not in self.progress]

    def unmatched(self, own_subscribers: dict[str, int], own_inputs=()) -> list[str]:
        """Counted outputs (the plant's ``own_subscribers``: topic -> matched subscribers, and the
        participants') that have not matched every reader of their topic yet (the participants and
        the plant, whose counted inputs are ``own_inputs``)."""
        readers: dict[str, int] = {topic: 1 for topic in own_inputs}
        for progress in self.progress.values():
            for topic in progress.consumed:
                readers[topic] = readers.get(topic, 0) + 1
        outputs = [("the plant", own_subscribers)] + [(p.node, p.subscribers) for p in self.progress.values()]
        return [f"{node}'s {topic} ({matched} of {readers[topic]} readers matched)"
                for node, subscribers in outputs for topic, matched in sorted(subscribers.items())
                if matched < readers.get(topic, 0)]

    def published(self, topic: str) -> int:
        return self.own_published.get(topic, 0) + sum(p.published.get(topic, 0) for p in self.progress.values())

    def waiting_on(self, time_ns: int, own_consumed: dict[str, int] | None = None, sinks: bool = True) -> list[str]:
        """What keeps the loop from being quiescent at ``time_ns``: one phrase per participant that has
        not acted on it or has not consumed everything published to it (empty: the clock may advance).
        ``own_consumed``: what the plant itself has taken from its inputs, checked the same way.  With
        ``sinks`` false, the participants without outputs are not waited for (what they take changes
        nothing the others do: the plant need not wait for the recorder before it publishes a time)."""
        waiting = [f"{name} (not started)" for name in self.missing()]
        readers = [p for p in self.progress.values() if sinks or p.node in self.sources]
        if own_consumed is not None:
            readers.append(Progress("the plant", time_ns, consumed=dict(own_consumed)))
        for progress in readers:
            behind = []
            if progress.due_ns is not None and progress.due_ns <= time_ns:
                behind.append(f"due at {progress.due_ns * 1e-9:.3f} s, has not acted")
            for topic, taken in progress.consumed.items():
                sent = self.published(topic)
                if taken < sent - self.slack.get(topic, 0):
                    behind.append(f"{sent - taken} on {topic} not taken")
            if behind:
                waiting.append(f"{progress.node} ({', '.join(behind)})")
        return waiting

