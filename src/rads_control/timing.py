"""A fixed-rate loop on the monotonic clock with absolute deadlines (ROS-free).

Deadlines are t0 + k * period, so lateness does not accumulate; a tick that
runs later than one full period skips the missed deadlines and counts an
overrun.  Lateness (send time - deadline) is kept for the last hour of ticks.
"""

from __future__ import annotations

import collections
import threading
import time
from typing import Callable

import numpy as np


class DeadlineLoop:
    def __init__(self, period_s: float, tick: Callable[[float], None], history: int = 360_000):
        if not (period_s > 0 and np.isfinite(period_s)):
            raise ValueError(f"period_s must be a positive number, got {period_s}")
        self.period_s = period_s
        self._tick = tick
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="deadline-loop")
        self._lateness = collections.deque(maxlen=history)
        self.overruns = 0
        self.error: BaseException | None = None

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=2.0)

    def lateness_s(self) -> np.ndarray:
        return np.array(self._lateness)

    def _run(self) -> None:
        deadline = time.monotonic() + self.period_s
        while not self._stop.is_set():
            delay = deadline - time.monotonic()
            if delay > 0:
                if self._stop.wait(delay):
                    break
            sent = time.monotonic()
            try:
                self._tick(deadline)
            except Exception as error:  # noqa: BLE001 - reported by the owner, loop ends
                self.error = error
                break
            self._lateness.append(sent - deadline)
            deadline += self.period_s
            behind = time.monotonic() - deadline
            if behind > self.period_s:
                skipped = int(behind // self.period_s)
                self.overruns += skipped
                deadline += skipped * self.period_s
