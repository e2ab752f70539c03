"""Readers for motion-capture files of RADs lattices and strands (ROS-free).

- OptiTrack Motive CSV exports, in the headerless per-frame form (rows
  ``frame, time, X,Y,Z per marker``) and the full v1.24 form with its header
  lines.  Blank cells (a marker lost in a frame) read as NaN.
- The authors' ``markerxyz`` tables (``file,marker,mean_x,mean_y,mean_z``).

Units are mm as exported.  ``chord_profile`` splits a static capture into the
chord-row markers (the cell centres of one row) and the edge markers, and
returns the row as a height profile above the table.  ``locks_from_capture_name``
reads the authors' file-name conventions fully or refuses the name (a
``captures.yaml`` manifest, ``rads_model.manifest``, describes any capture).
"""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: Markers in one lattice row lie within this band across the row (mm).
ROW_BAND_MM = 25.0


class CaptureError(ValueError):
    """A capture file that cannot be read; names the file and the line."""

    def __init__(self, path: Path | str, line: int | None, reason: str):
        where = f"{path}: line {line}" if line is not None else f"{path}"
        super().__init__(f"{where}: {reason}")


@dataclass(frozen=True)
class Capture:
    name: str
    frames: np.ndarray  # (frames, markers, 3), mm, NaN where a marker was lost

    @property
    def mean_markers_mm(self) -> np.ndarray:
        """Per-marker mean position over the frames it was seen in, (markers, 3)."""
        with np.errstate(invalid="ignore"):
            seen = np.isfinite(self.frames).all(axis=2)
            counts = seen.sum(axis=0)
            total = np.where(seen[..., None], self.frames, 0.0).sum(axis=0)
        keep = counts > 0
        return total[keep] / counts[keep, None]


def _parse_row(path: Path, number: int, cells: list[str], width: int | None) -> list[float]:
    try:
        values = [float(c) if c.strip() else np.nan for c in cells]
    except ValueError:
        bad = next(c for c in cells if c.strip() and not _is_number(c))
        raise CaptureError(path, number, f"not a number: {bad!r}") from None
    if len(values) < 5 or (len(values) - 2) % 3:
        raise CaptureError(path, number, f"expected frame, time and X,Y,Z triples, got {len(values)} fields")
    if width is not None and len(values) != width:
        raise CaptureError(path, number, f"{len(values)} fields where earlier rows have {width}")
    return values


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def read_motive_csv(path: str | Path) -> Capture:
    """Read a Motive CSV export (either form); raises ``CaptureError`` naming file and line."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as error:
        raise CaptureError(path, None, f"cannot read: {error.strerror or error}") from None
    rows, width = [], None
    lines = text.splitlines()
    header = bool(lines) and lines[0].startswith("Format Version")
    data_start = 0
    if header:
        for number, line in enumerate(lines, start=1):
            if line.startswith("Frame,"):
                data_start = number
                break
        else:
            raise CaptureError(path, len(lines), "Motive header without a 'Frame,Time' line")
    for number, line in enumerate(lines[data_start:], start=data_start + 1):
        if not line.strip():
            continue
        cells = next(csv.reader([line]))
        while cells and not cells[-1].strip() and len(cells) > 2 and (len(cells) - 2) % 3:
            cells.pop()  # trailing separators
        values = _parse_row(path, number, cells, width)
        width = len(values)
        rows.append(values)
    if not rows:
        raise CaptureError(path, None, "no frames")
    frames = np.array(rows)[:, 2:].reshape(len(rows), -1, 3)
    return Capture(path.stem, frames)


def read_markerxyz(path: str | Path) -> dict[str, np.ndarray]:
    """The authors' strand table: {state file name: (markers, 3) mm, in marker order}."""
    path = Path(path)
    states: dict[str, list[tuple[int, list[float]]]] = {}
    try:
        handle = path.open(newline="")
    except OSError as error:
        raise CaptureError(path, None, f"cannot read: {error.strerror or error}") from None
    with handle:
        reader = csv.reader(handle)
        header = next(reader, None)
        if header != ["file", "marker", "mean_x", "mean_y", "mean_z"]:
            raise CaptureError(path, 1, f"expected header file,marker,mean_x,mean_y,mean_z, got {header}")
        for number, row in enumerate(reader, start=2):
            if not row:
                continue
            if len(row) != 5:
                raise CaptureError(path, number, f"expected 5 fields, got {len(row)}")
            try:
                states.setdefault(row[0], []).append((int(row[1]), [float(v) for v in row[2:]]))
            except ValueError:
                raise CaptureError(path, number, f"not a number in {row[1:]}") from None
    return {name: np.array([xyz for _, xyz in sorted(markers)]) for name, markers in states.items()}


@dataclass(frozen=True)
class Profile:
    """One lattice row as (distance along the chord, height above the table), mm, in chord order."""

    name: str
    along_mm: np.ndarray  # from the lattice end (the corners) when the edge markers are there
    height_mm: np.ndarray
    edge_markers: int
    end_to_end_mm: float  # lattice end to end along the chord

    @property
    def chord_mm(self) -> float:
        """First to last chord marker."""
        return float(self.along_mm[-1] - self.along_mm[0])

    @property
    def arc_mm(self) -> float:
        return float(np.hypot(np.diff(self.along_mm), np.diff(self.height_mm)).sum())


def chord_profile(name: str, markers_mm: np.ndarray, up_axis: int = 1, min_row_markers: int = 8) -> Profile:
    """Split markers into the chord row and the edges; heights above the table (edge markers' level).

    The chord row is the largest group of markers lying within ``ROW_BAND_MM``
    of each other across the row, on either horizontal axis.
    """
    horizontal = [a for a in range(3) if a != up_axis]
    best = None
    for across, along in (horizontal, horizontal[::-1]):
        order = np.argsort(markers_mm[:, across])
        values = markers_mm[order, across]
        groups = np.split(order, np.flatnonzero(np.diff(values) > ROW_BAND_MM) + 1)
        group = max(groups, key=len)
        if best is None or len(group) > len(best[0]):
            best = (group, along)
    row, along = best
    if len(row) < min_row_markers:
        raise CaptureError(name, None, f"no row of >= {min_row_markers} markers found (largest: {len(row)})")
    edges = np.setdiff1d(np.arange(len(markers_mm)), row)
    chord = markers_mm[row][np.argsort(markers_mm[row, along])]
    if len(edges) >= 4:
        # the four lowest edge markers are the lattice corners, on the table: they give the
        # table level and the lattice ends (so a missing first chord marker shifts nothing)
        corners = markers_mm[edges][np.argsort(markers_mm[edges, up_axis])[:4]]
        table = float(np.median(corners[:, up_axis]))
        start, end = float(corners[:, along].min()), float(corners[:, along].max())
    else:
        table = float(chord[:, up_axis].min())
        start, end = float(chord[0, along]), float(chord[-1, along])
    return Profile(name, chord[:, along] - start, chord[:, up_axis] - table, len(edges), end - start)


LOCK_NAME = re.compile(r"^t\d+_((?:\d+_){8}\d+)$")
#: The March 2024 form: one or more ``lock<deg>_column<k>`` (k counted from 1), then the date.
COLUMN_LOCKS_NAME = re.compile(r"^(?P<locks>lock\d+_column\d+(?:_lock\d+_column\d+)*)_(?P<date>\d{8})$")
COLUMN_LOCK = re.compile(r"lock(\d+)_column(\d+)")
FLAT_NAME = re.compile(r"^flat(?:_\d{8})?$")


class CaptureNameError(CaptureError):
    """A capture name that does not tell its configuration fully."""

    def __init__(self, name: str, reason: str):
        super().__init__(name, None, f"{reason}; describe the capture in a captures.yaml manifest beside it")


def lock_angles_from_name(name: str) -> list[float] | None:
    """The 9 lock angles (deg) encoded in a multiform capture name ``tN_a_b_..._i``; None otherwise."""
    match = LOCK_NAME.match(name)
    return [float(v) for v in match.group(1).split("_")] if match else None


def locks_from_capture_name(name: str, lock_columns: tuple[int, ...]) -> dict[int, float]:
    """Lock angle (deg) per column counted from 1, read fully from one of the authors' capture names.

    ``tN_<angles>``: one angle per column of ``lock_columns`` (counted from 1), in order;
    ``lock<deg>_column<k>[_lock<deg>_column<k>...]_<yyyymmdd>``; ``flat[_<yyyymmdd>]``: no locks.
    Any other name, a wrong angle count or a column named twice raise ``CaptureNameError``.
    """
    if FLAT_NAME.match(name):
        return {}
    match = LOCK_NAME.match(name)
    if match:
        angles = [float(v) for v in match.group(1).split("_")]
        if len(angles) != len(lock_columns):
            raise CaptureNameError(name, f"{len(angles)} lock angles in the name for {len(lock_columns)} lock columns")
        return dict(zip(lock_columns, angles))
    match = COLUMN_LOCKS_NAME.match(name)
    if match:
        locks: dict[int, float] = {}
        for angle, column in COLUMN_LOCK.findall(match["locks"]):
            if int(column) in locks:
                raise CaptureNameError(name, f"column {column} is locked twice in the name")
            if int(column) < 1:
                raise CaptureNameError(name, f"column {column}: columns count from 1")
            locks[int(column)] = float(angle)
        return locks
    raise CaptureNameError(name, "the locks cannot be read from the name (known forms: tN_<angles>, "
                                 "lock<deg>_column<k>[_lock<deg>_column<k>...]_<yyyymmdd>, flat[_<yyyymmdd>])")
