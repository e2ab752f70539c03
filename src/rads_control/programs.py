"""Programs of travelling waves (ROS-free): their files, and what the ball did in each segment.

A program file (YAML) names its scene and lists its segments, each a ``setting``
(``ORDER:AMPLITUDE_DEG:FREQUENCY_HZ:DURATION_S``, ``rads_control.sequence.Segment``) and, optionally,
its ``map_regime`` (the regime the regime map gives that setting)::

    scene: lattice_11x15_ball
    segments:
      - {setting: "012:10:1:6", map_regime: static}

``load_program(path, scene)`` reads one (``ProgramError`` names the file, the entry and what is
wrong).  ``segment_motions(scene, program, times_s, centres_m, left_at_s)`` cuts a ball trajectory (the
model's ``/rads/model/ball`` samples, or a headless run's) at the program's segment boundaries and
classifies each piece as the regime map does (``rads_model.regimes.classify``, with the wave's
direction from the rows' servo cells on the flat layout).  A segment the ball never reached (it
left before) has no motion.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from rads_model.regimes import Motion, classify
from rads_model.scene import Scene
from rads_model.surface import cell_centres_m
from rads_model.sweep import direction_of

from .sequence import Program, Segment, SequenceError

REGIMES = ("static", "back_and_forth", "follows", "rolls_back", "leaves")


class ProgramError(ValueError):
    """A program file that cannot be read; the message names the file and the entry."""


@dataclass(frozen=True)
class ProgramFile:
    program: Program
    map_regimes: tuple[Optional[str], ...]  # per segment, None where the file gives none


def load_program(path, scene: Scene) -> ProgramFile:
    import yaml

    path = str(path)
    try:
        with open(path, encoding="utf-8") as handle:
            data = yaml.safe_load(handle)
    except OSError as error:
        raise ProgramError(f"{path}: cannot read the program: {error.strerror}") from None
    except yaml.YAMLError as error:
        raise ProgramError(f"{path}: not YAML: {error}") from None
    if not isinstance(data, dict) or set(data) - {"scene", "segments"}:
        raise ProgramError(f"{path}: expected a mapping with 'scene' and 'segments' only")
    if data.get("scene") != scene.name:
        raise ProgramError(f"{path}: scene: the program is for {data.get('scene')!r}, this scene is {scene.name!r}")
    entries = data.get("segments")
    if not isinstance(entries, list) or not entries:
        raise ProgramError(f"{path}: segments: a non-empty list is required")
    segments, regimes = [], []
    for index, entry in enumerate(entries):
        where = f"{path}: segments[{index}]"
        if not isinstance(entry, dict) or "setting" not in entry or set(entry) - {"setting", "map_regime"}:
            raise ProgramError(f"{where}: expected {{setting: ORDER:AMPLITUDE_DEG:FREQUENCY_HZ:DURATION_S, "
                               f"map_regime: REGIME}}, got {entry!r}")
        regime = entry.get("map_regime")
        if regime is not None and regime not in REGIMES:
            raise ProgramError(f"{where}: map_regime {regime!r} is not one of {REGIMES}")
        try:
            segments.append(Segment.parse(entry["setting"]))
        except SequenceError as error:
            raise ProgramError(f"{where}: {error}") from None
        regimes.append(regime)
    try:
        program = Program(scene, segments)
    except SequenceError as error:
        raise ProgramError(f"{path}: {error}") from None
    return ProgramFile(program, tuple(regimes))


@dataclass(frozen=True)
class SegmentMotion:
    """One segment: its setting, its time span (s), and the ball's motion in it (None: no ball)."""

    segment: Segment
    start_s: float
    end_s: float
    motion: Optional[Motion]
    start_xy_mm: Optional[tuple[float, float]]
    end_xy_mm: Optional[tuple[float, float]]
    on_lattice_s: float

    @property
    def regime(self) -> str:
        return "no ball" if self.motion is None else self.motion.regime

    def as_dict(self) -> dict:
        return {"setting": self.segment.text(), "description": self.segment.describe(), "regime": self.regime,
                "start_s": self.start_s, "end_s": self.end_s,
                "start_xy_mm": None if self.start_xy_mm is None else list(self.start_xy_mm),
                "end_xy_mm": None if self.end_xy_mm is None else list(self.end_xy_mm),
                "on_lattice_s": self.on_lattice_s}


def flat_centres_m(scene: Scene) -> np.ndarray:
    """Cell centres (rows, cols, 3) m of the flat initial layout (for the rows' directions)."""
    lattice = scene.lattice
    return cell_centres_m(scene, np.full((lattice.rows, lattice.cols), scene.cell.initial_angle_rad))


def segment_motions(scene: Scene, program: Program, times_s, centres_m, left_at_s: float = math.nan
                    ) -> list[SegmentMotion]:
    times_s = np.asarray(times_s, dtype=float)
    centres_m = np.asarray(centres_m, dtype=float).reshape(-1, 3)
    layout = flat_centres_m(scene)
    motions = []
    for index, segment in enumerate(program.segments):
        start, end = float(program.starts_s[index]), float(program.starts_s[index + 1])
        inside = (times_s >= start) & (times_s <= end)
        t, xy = times_s[inside], centres_m[inside, :2]
        left = left_at_s if math.isfinite(left_at_s) and start <= left_at_s <= end else math.nan
        if len(t) < 2:
            motions.append(SegmentMotion(segment, start, end, None, None, None, 0.0))
            continue
        motion = classify(t, xy, direction_of(scene, segment.order, layout), left)
        on_lattice = (min(left, end) if math.isfinite(left) else min(float(t[-1]) + 1e-9, end)) - start
        motions.append(SegmentMotion(segment, start, end, motion, tuple(np.round(xy[0] * 1e3, 1).tolist()),
                                     tuple(np.round(xy[-1] * 1e3, 1).tolist()), round(max(on_lattice, 0.0), 3)))
    return motions
