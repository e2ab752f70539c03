"""Row actuation schedules: which servo rows move, in what order, how often (ROS-free).

A schedule maps time since start (s) to servo targets (rad).  Row k of the
actuation order lags the first by its phase (``phase_step_deg * k`` or the
explicit ``phase_offsets_deg``).  Within each period T = 1/f plus ``hold_s``,
a row is active for ``duty * T`` and follows one full sine of amplitude A
about the centre angle, then rests at the centre.

Patterns: ``travelling_forward`` (rows in order), ``travelling_backward``
(rows in reverse order), ``standing`` (every row in phase, amplitude shaped
by cos(phase) along the rows, so nodes stay still), ``one_shot`` (one
travelling cycle, then rest).

Targets cover every actuator of the scene, so each command is complete:
expanding servos outside the rows rest at the centre angle; the linear stages
of the optional ``linear`` pattern follow ``centre_mm + amplitude_mm *
sin(2 pi t / period_s - k * phase_step_deg)`` (stage k of its list, for as
long as the sequence runs; duty, hold and cycles shape the rows only); every
other linear stage rests at its lower limit.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Mapping

import numpy as np

from rads_model.scene import Scene, Sequence, check_sequence, sequence_centre_deg
from rads_model.schema import SchemaError


class SequenceError(ValueError):
    """An invalid sequence or run-time change; names the field."""


def validated(scene: Scene, sequence: Sequence, **changes) -> Sequence:
    """``sequence`` with ``changes`` applied, checked against the scene (raises ``SequenceError``)."""
    try:
        candidate = dataclasses.replace(sequence, **changes)
        check_sequence(scene, candidate, "sequence")
    except SchemaError as error:
        path = error.path if error.path.startswith("sequence.") else f"sequence.{error.path}"
        raise SequenceError(f"{path}: {error.reason}") from None
    except TypeError as error:  # unknown field in changes
        raise SequenceError(str(error)) from None
    return candidate


def travelling_wave(scene: Scene, order, frequency_hz: float, amplitude_deg: float) -> "Schedule":
    """The scene's sequence as a travelling wave with this row order, frequency and amplitude, running
    until changed (raises ``SequenceError`` for a setting the scene does not allow)."""
    return Schedule(scene, validated(scene, scene.sequence, pattern="travelling_forward", order=tuple(order),
                                     frequency_hz=float(frequency_hz), amplitude_deg=float(amplitude_deg),
                                     cycles=0))


class Schedule:
    """Evaluates a sequence for a scene: ``targets(t)`` -> {actuator name: angle rad or height m}, every actuator."""

    def __init__(self, scene: Scene, sequence: Sequence):
        self.scene = scene
        self.sequence = validated(scene, sequence)
        seq = self.sequence
        order = list(seq.order) if seq.order is not None else list(range(len(seq.rows)))
        if seq.pattern == "travelling_backward":
            order = order[::-1]
        rank = {row: k for k, row in enumerate(order)}
        row_names: list[str] = []
        phases, gains = [], []
        for row_index, row in enumerate(seq.rows):
            k = rank[row_index]
            phase_deg = seq.phase_offsets_deg[k] if seq.phase_offsets_deg is not None else seq.phase_step_deg * k
            for name in row:
                row_names.append(name)
                if seq.pattern == "standing":
                    phases.append(0.0)
                    gains.append(math.cos(math.radians(phase_deg)))
                else:
                    phases.append(math.radians(phase_deg) % (2 * math.pi))
                    gains.append(1.0)
        self._lag_s = np.array(phases) / (2 * math.pi) / seq.frequency_hz
        self._gain = np.array(gains)
        self.centre_rad = math.radians(sequence_centre_deg(scene, seq))
        self.amplitude_rad = math.radians(seq.amplitude_deg)
        self.period_s = 1.0 / seq.frequency_hz
        self.cycle_s = self.period_s + seq.hold_s
        cycles = 1 if seq.pattern == "one_shot" else seq.cycles
        self.end_s = math.inf if cycles == 0 else cycles * self.cycle_s + float(self._lag_s.max(initial=0.0))
        self.names: list[str] = [a.name for a in scene.actuators]
        index = {name: i for i, name in enumerate(self.names)}
        self._rest = np.array([self.centre_rad if a.kind == "expanding" else scene.joint_limits_si(a)[0]
                               for a in scene.actuators])
        self._row_index = np.array([index[name] for name in row_names], dtype=int)
        linear = seq.linear
        stages = linear.stages if linear is not None else ()
        self._stage_index = np.array([index[name] for name in stages], dtype=int)
        if linear is not None:
            self._stage_lag_rad = np.radians(linear.phase_step_deg * np.arange(len(stages)))
            self._stage_centre_m = linear.centre_mm * 1e-3
            self._stage_amplitude_m = linear.amplitude_mm * 1e-3
            self._stage_omega = 2 * math.pi / linear.period_s

    def finished(self, t_s: float) -> bool:
        return t_s >= self.end_s

    def rest_array(self) -> np.ndarray:
        """Every actuator at rest (expanding servos at the centre angle, linear stages at their lower limit)."""
        return self._rest.copy()

    def targets_array(self, t_s: float) -> np.ndarray:
        """Targets (rad for expanding servos, m for linear stages) in ``self.names`` order at ``t_s`` s after start."""
        targets = self._rest.copy()
        targets[self._row_index] = self._row_targets(t_s)
        if len(self._stage_index):
            targets[self._stage_index] = self._stage_centre_m + self._stage_amplitude_m * np.sin(
                self._stage_omega * t_s - self._stage_lag_rad)
        return targets

    def _row_targets(self, t_s: float) -> np.ndarray:
        """Angles (rad) of the row servos, rows in sequence order."""
        local = t_s - self._lag_s
        active_s = self.sequence.duty * self.period_s
        cycle = np.floor(local / self.cycle_s)
        within = local - cycle * self.cycle_s
        wave = np.sin(2 * math.pi * within / active_s)
        cycles = 1 if self.sequence.pattern == "one_shot" else self.sequence.cycles
        running = (local >= 0) & (within < active_s)
        if cycles:
            running &= cycle < cycles
        return self.centre_rad + self.amplitude_rad * self._gain * np.where(running, wave, 0.0)

    def targets(self, t_s: float) -> Mapping[str, float]:
        return dict(zip(self.names, self.targets_array(t_s).tolist()))


@dataclasses.dataclass(frozen=True)
class Segment:
    """One travelling wave of a program: row order, amplitude (deg), frequency (Hz), how long (s)."""

    order: tuple[int, ...]
    amplitude_deg: float
    frequency_hz: float
    duration_s: float

    @classmethod
    def parse(cls, text: str) -> "Segment":
        """``ORDER:AMPLITUDE_DEG:FREQUENCY_HZ:DURATION_S``, e.g. ``012:10:0.2:6`` (rows 0, 1, 2)."""
        parts = str(text).split(":")
        if len(parts) != 4 or not parts[0].isdigit():
            raise SequenceError(f"segment {text!r}: expected ORDER:AMPLITUDE_DEG:FREQUENCY_HZ:DURATION_S, e.g. "
                                "012:10:0.2:6")
        try:
            amplitude, frequency, duration = (float(v) for v in parts[1:])
        except ValueError:
            raise SequenceError(f"segment {text!r}: amplitude, frequency and duration must be numbers") from None
        if not (math.isfinite(duration) and duration > 0):
            raise SequenceError(f"segment {text!r}: the duration must be > 0 s")
        return cls(tuple(int(c) for c in parts[0]), amplitude, frequency, duration)

    @property
    def order_text(self) -> str:
        return "".join(str(row) for row in self.order)

    def text(self) -> str:
        return f"{self.order_text}:{self.amplitude_deg:g}:{self.frequency_hz:g}:{self.duration_s:g}"

    def describe(self) -> str:
        return f"order {self.order_text}, {self.amplitude_deg:g} deg, {self.frequency_hz:g} Hz"


class Program:
    """Segments run one after another, each a travelling wave from its own start; finished after the last.

    Evaluated like a ``Schedule`` (``names``, ``targets_array``, ``targets``, ``finished``,
    ``rest_array``); ``segment_at(t)`` is the index of the segment running at ``t`` s."""

    def __init__(self, scene: Scene, segments):
        self.segments = tuple(segments)
        if not self.segments:
            raise SequenceError("a program needs at least one segment")
        self.schedules = [travelling_wave(scene, s.order, s.frequency_hz, s.amplitude_deg) for s in self.segments]
        self.starts_s = np.concatenate([[0.0], np.cumsum([s.duration_s for s in self.segments])])
        self.end_s = float(self.starts_s[-1])
        self.names = self.schedules[0].names
        self.sequence = self.schedules[0].sequence

    def segment_at(self, t_s: float) -> int:
        return int(min(np.searchsorted(self.starts_s, t_s, side="right") - 1, len(self.segments) - 1))

    def finished(self, t_s: float) -> bool:
        return t_s >= self.end_s

    def rest_array(self) -> np.ndarray:
        return self.schedules[0].rest_array()

    def targets_array(self, t_s: float) -> np.ndarray:
        index = max(self.segment_at(t_s), 0)
        return self.schedules[index].targets_array(t_s - self.starts_s[index])

    def targets(self, t_s: float) -> Mapping[str, float]:
        return dict(zip(self.names, self.targets_array(t_s).tolist()))
