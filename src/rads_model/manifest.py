"""Capture manifests: a ``captures.yaml`` beside the captures says what each one is (ROS-free).

Row captures (a folder of Motive CSV files)::

    lattice: {cells: 11, side_mm: 35.0}     # or scene: path/to/scene.yaml (its columns and cell)
    up_axis: y                              # optional, the capture's vertical axis (Motive: y)
    marker_offset_mm: 8.0                   # optional: markers above the cells' neutral plane (default: fitted)
    flat: flat_20240414.csv                 # optional: a flat capture of the same lattice
    captures:
      - file: t1_45_45_40_40_35_30_30_40_45.csv
        locks: {2: 45, 3: 45, 4: 40}        # column (counted from 1) -> lock angle, deg
        clamp: {start_deg: 28.0}            # optional: the bench's clamp angles (default: the parameters')

Strand states (one ``markerxyz`` table)::

    strand: markerxyz_public.csv
    lattice: {cells: 12, side_mm: 35.0}
    states:
      - name: AOM_L3_1_2_3_303030_1
        locks: {1: 30, 3: 30}               # the crowns that held, cell (counted from 1) -> deg
        fallen_out: {2: 30}                 # optional: crowns placed that fell out, cell -> deg

Reading is strict: unknown or duplicate keys, wrong types, missing files or states,
columns outside the lattice and angles outside the cell's limits raise ``ManifestError``
naming the file, the field and the reason.  Captures a manifest does not list are read
from the authors' file names (``captures.locks_from_capture_name``, strand names through
``strand_model.crowns_from_strand_name``), fully or not at all.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import yaml

from .captures import CaptureError, CaptureNameError, locks_from_capture_name, read_markerxyz
from .scene import SceneError, _StrictLoader, load_scene
from .schema import SchemaError, build

MANIFEST_NAME = "captures.yaml"
AXES = {"x": 0, "y": 1, "z": 2}
ROW_KEYS = ("lattice", "scene", "up_axis", "flat", "marker_offset_mm", "captures")
STRAND_KEYS = ("lattice", "scene", "strand", "marker_offset_mm", "states")


class ManifestError(ValueError):
    """A manifest that cannot be used; names the file, the field and the reason."""

    def __init__(self, source: Path | str, field_path: str, reason: str):
        self.source, self.field, self.reason = str(source), field_path, reason
        super().__init__(f"{source}: {field_path}: {reason}")


@dataclass(frozen=True)
class ManifestLattice:
    """The captured row or strand: cells along it, their side and angle limits."""

    cells: int
    side_mm: float = 35.0
    angle_min_deg: float = 0.0
    angle_max_deg: float = 60.0
    rows: Optional[int] = None  # rows of the lattice the captured row lies in (default: the bench's)

    def __post_init__(self):
        if self.cells < 2:
            raise ValueError(f"cells: must be >= 2, got {self.cells}")
        if self.rows is not None and self.rows < 1:
            raise ValueError(f"rows: must be >= 1, got {self.rows}")
        if self.side_mm <= 0:
            raise ValueError(f"side_mm: must be > 0, got {self.side_mm}")
        if self.angle_min_deg >= self.angle_max_deg:
            raise ValueError(f"angle_max_deg: must exceed angle_min_deg ({self.angle_min_deg}), "
                             f"got {self.angle_max_deg}")


@dataclass(frozen=True)
class Clamp:
    """Angles (deg) at which the bench holds the row's low-x and high-x ends; None: the parameters'."""

    start_deg: Optional[float] = None
    end_deg: Optional[float] = None

    def __post_init__(self):
        for name in ("start_deg", "end_deg"):
            value = getattr(self, name)
            if value is not None and not -90.0 < value < 90.0:
                raise ValueError(f"{name}: must lie in (-90, 90) deg, got {value}")


@dataclass(frozen=True)
class _RowEntry:
    file: str
    clamp: Clamp = field(default_factory=Clamp)


@dataclass(frozen=True)
class _StrandEntry:
    name: str


@dataclass(frozen=True)
class Configuration:
    """What a capture is: its locks (column or cell counted from 1 -> deg) and where that was read."""

    name: str
    locks_deg: dict[int, float]
    source: str  # the manifest's path, or "file name"
    clamp: Clamp = field(default_factory=Clamp)
    fallen_out_deg: dict[int, float] = field(default_factory=dict)  # crowns placed that fell out (strand)

    def locks_0based(self) -> dict[int, float]:
        return {column - 1: angle for column, angle in self.locks_deg.items()}

    def crowns_deg(self) -> dict[int, float]:
        """Every crown placed, held or fallen out: the play operator keeps a cell whose crown fell
        out where the crown put it (nothing pushes it back), so both set the cell angles."""
        return dict(sorted({**self.locks_deg, **self.fallen_out_deg}.items()))


@dataclass(frozen=True)
class RowFolder:
    """A folder of row captures: each capture's file and configuration, and the flat capture."""

    directory: Path
    manifest: Optional[Path]
    lattice: Optional[ManifestLattice]
    up_axis: int
    flat: Optional[str]
    files: dict[str, Path]
    configurations: dict[str, Configuration]
    marker_offset_mm: Optional[float] = None  # None: the parameters'


@dataclass(frozen=True)
class StrandManifest:
    source: Path
    table: Path
    lattice: ManifestLattice
    states: dict[str, Configuration]
    marker_offset_mm: Optional[float] = None  # None: the parameters'


# -- reading -----------------------------------------------------------------------------

def _read(path: Path) -> dict:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as error:
        raise ManifestError(path, "<file>", f"cannot read: {error.strerror or error}") from None
    try:
        data = yaml.load(text, Loader=_StrictLoader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else "<yaml>"
        raise ManifestError(path, where, f"invalid YAML: {getattr(error, 'problem', None) or error}") from None
    if not isinstance(data, dict):
        raise ManifestError(path, "<root>", f"must be a mapping, got {type(data).__name__}")
    return data


def _lattice(path: Path, data: dict) -> ManifestLattice:
    if ("lattice" in data) == ("scene" in data):
        raise ManifestError(path, "lattice", "give exactly one of lattice or scene")
    if "lattice" in data:
        try:
            return build(ManifestLattice, data["lattice"], "lattice")
        except SchemaError as error:
            raise ManifestError(path, error.path, error.reason) from None
    if not isinstance(data["scene"], str) or not data["scene"]:
        raise ManifestError(path, "scene", f"must be a path to a scene file, got {data['scene']!r}")
    try:
        scene = load_scene(path.parent / data["scene"])
    except SceneError as error:
        raise ManifestError(path, "scene", str(error)) from None
    return ManifestLattice(scene.lattice.cols, scene.cell.side_mm, scene.cell.angle_min_deg, scene.cell.angle_max_deg,
                           scene.lattice.rows)


def _marker_offset(path: Path, data: dict) -> Optional[float]:
    value = data.get("marker_offset_mm")
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 <= value < 100:
        raise ManifestError(path, "marker_offset_mm", f"must be a height in [0, 100) mm, got {value!r}")
    return float(value)


def _unknown_keys(path: Path, data: dict, allowed: tuple[str, ...]) -> None:
    for key in data:
        if key not in allowed:
            raise ManifestError(path, str(key), f"unknown key (allowed: {', '.join(allowed)})")


def _locks(path: Path, where: str, value, lattice: ManifestLattice, what: str) -> dict[int, float]:
    """``{column: deg}`` checked against the lattice (columns counted from 1) and its angle limits."""
    if not isinstance(value, dict):
        raise ManifestError(path, where, f"must be a mapping {what} -> angle in deg, got {value!r}")
    locks = {}
    for column, angle in value.items():
        if isinstance(column, bool) or not isinstance(column, int):
            raise ManifestError(path, f"{where}.{column}", f"the {what} must be an integer, got {column!r}")
        if not 1 <= column <= lattice.cells:
            raise ManifestError(path, f"{where}.{column}", f"{what} {column} is outside the lattice "
                                                           f"(1..{lattice.cells}, counted from 1)")
        if isinstance(angle, bool) or not isinstance(angle, (int, float)) or not math.isfinite(angle):
            raise ManifestError(path, f"{where}.{column}", f"the angle must be a number in deg, got {angle!r}")
        if not lattice.angle_min_deg <= angle <= lattice.angle_max_deg:
            raise ManifestError(path, f"{where}.{column}", f"{angle} deg is outside the cell's angle limits "
                                                           f"[{lattice.angle_min_deg}, {lattice.angle_max_deg}]")
        locks[column] = float(angle)
    return locks


def _entries(path: Path, data: dict, key: str, cls: type, lattice: ManifestLattice, what: str,
             mappings: tuple[str, ...] = ()):
    """(fields, locks, where, entry) per list entry; ``locks`` is required (``{}`` for none).

    ``mappings``: further optional ``{cell: deg}`` keys, left in the raw entry for the caller.
    """
    items = data.get(key)
    if not isinstance(items, list) or not items:
        raise ManifestError(path, key, f"must be a non-empty list, got {items!r}")
    for i, item in enumerate(items):
        where = f"{key}[{i}]"
        if not isinstance(item, dict):
            raise ManifestError(path, where, f"must be a mapping, got {item!r}")
        if "locks" not in item:
            raise ManifestError(path, f"{where}.locks", "required field is missing (locks: {} for none)")
        rest = {k: v for k, v in item.items() if k != "locks" and k not in mappings}
        try:
            fields = build(cls, rest, where)
        except SchemaError as error:
            extra = ", ".join(("locks",) + mappings) + ", "
            reason = error.reason
            if "unknown key" in reason:
                reason = reason.replace("allowed: ", "allowed: " + extra)
            raise ManifestError(path, error.path, reason) from None
        yield fields, _locks(path, f"{where}.locks", item["locks"], lattice, what), where, item


def load_row_manifest(path: str | Path) -> RowFolder:
    """The configurations a row manifest lists (only those; see ``row_folder`` for the whole folder)."""
    path = Path(path)
    data = _read(path)
    if "captures" not in data:
        raise ManifestError(path, "captures", "required field is missing (a list of {file, locks})")
    _unknown_keys(path, data, ROW_KEYS)
    lattice = _lattice(path, data)
    up = data.get("up_axis", "y")
    if up not in AXES:
        raise ManifestError(path, "up_axis", f"must be one of x, y, z, got {up!r}")
    files, configurations, listed = {}, {}, {}
    flat = data.get("flat")
    if flat is not None:
        flat_path = _capture_file(path, "flat", flat)
        files[flat_path.stem] = flat_path
        configurations[flat_path.stem] = Configuration(flat_path.stem, {}, str(path))
        listed[flat_path.name] = "flat"
    for entry, locks, where, _item in _entries(path, data, "captures", _RowEntry, lattice, "column"):
        capture = _capture_file(path, f"{where}.file", entry.file)
        if capture.name in listed:
            raise ManifestError(path, f"{where}.file", f"{entry.file} is listed twice (also {listed[capture.name]})")
        listed[capture.name] = where
        files[capture.stem] = capture
        configurations[capture.stem] = Configuration(capture.stem, locks, str(path), entry.clamp)
    return RowFolder(path.parent, path, lattice, AXES[up], None if flat is None else Path(flat).stem, files,
                     configurations, _marker_offset(path, data))


def _capture_file(path: Path, where: str, name) -> Path:
    if not isinstance(name, str) or not name:
        raise ManifestError(path, where, f"must be a file name, got {name!r}")
    capture = path.parent / name
    if capture.suffix != ".csv":
        raise ManifestError(path, where, f"{name}: expected a .csv capture")
    if not capture.is_file():
        raise ManifestError(path, where, f"no such file {name!r} in {path.parent}")
    return capture


def load_strand_manifest(path: str | Path) -> StrandManifest:
    path = Path(path)
    data = _read(path)
    for key in ("strand", "states"):
        if key not in data:
            raise ManifestError(path, key, "required field is missing")
    _unknown_keys(path, data, STRAND_KEYS)
    lattice = _lattice(path, data)
    if not isinstance(data["strand"], str) or not data["strand"]:
        raise ManifestError(path, "strand", f"must be a file name, got {data['strand']!r}")
    table = path.parent / data["strand"]
    if not table.is_file():
        raise ManifestError(path, "strand", f"no such file {data['strand']!r} in {path.parent}")
    names = {name.removesuffix(".csv") for name in read_markerxyz(table)}
    states = {}
    for entry, locks, where, item in _entries(path, data, "states", _StrandEntry, lattice, "cell", ("fallen_out",)):
        if entry.name not in names:
            raise ManifestError(path, f"{where}.name", f"no state {entry.name!r} in {table.name}")
        if entry.name in states:
            raise ManifestError(path, f"{where}.name", f"state {entry.name!r} is listed twice")
        fallen = _locks(path, f"{where}.fallen_out", item.get("fallen_out", {}), lattice, "cell")
        for cell in fallen:
            if cell in locks:
                raise ManifestError(path, f"{where}.fallen_out.{cell}", "a crown cannot both hold and fall out")
        states[entry.name] = Configuration(entry.name, locks, str(path), fallen_out_deg=fallen)
    return StrandManifest(path, table, lattice, states, _marker_offset(path, data))


# -- a folder or table: the manifest first, the file names second --------------------------

def row_folder(directory: str | Path, lock_columns: tuple[int, ...], cells: int) -> RowFolder:
    """Every ``.csv`` capture of a folder with its configuration.

    From ``captures.yaml`` when the folder has one; captures it does not list (and every
    capture without one) from their names, read fully (``CaptureNameError`` otherwise).
    ``lock_columns`` (counted from 1) place the angles of ``tN_<angles>`` names; ``cells``
    bounds the columns of names when there is no manifest lattice.
    """
    directory = Path(directory)
    manifest = directory / MANIFEST_NAME
    listed = load_row_manifest(manifest) if manifest.is_file() else None
    files = dict(listed.files) if listed else {}
    configurations = dict(listed.configurations) if listed else {}
    lattice = listed.lattice if listed else ManifestLattice(cells)
    for capture in sorted(directory.glob("*.csv")):
        if capture.stem in configurations:
            continue
        try:
            locks = locks_from_capture_name(capture.stem, lock_columns)
            _locks(capture, "file name", locks, lattice, "column")
        except CaptureNameError as error:
            raise CaptureError(capture, None, str(error).partition(": ")[2]) from None
        except ManifestError as error:
            raise CaptureError(capture, None, error.reason) from None
        files[capture.stem] = capture
        configurations[capture.stem] = Configuration(capture.stem, locks, "file name")
    flat = listed.flat if listed else None
    if flat is None:  # without a manifest's word, a single flat name is the flat capture
        flats = [n for n, c in configurations.items() if c.source == "file name" and not c.locks_deg]
        flat = flats[0] if len(flats) == 1 else None
    ordered = sorted(configurations)
    return RowFolder(directory, manifest if listed else None, listed.lattice if listed else None,
                     listed.up_axis if listed else AXES["y"], flat, {n: files[n] for n in ordered},
                     {n: configurations[n] for n in ordered}, listed.marker_offset_mm if listed else None)


def strand_manifest_of(table: str | Path) -> Optional[StrandManifest]:
    """The ``captures.yaml`` beside a strand table when it describes that table, else None."""
    table = Path(table)
    manifest_path = table.parent / MANIFEST_NAME
    if not manifest_path.is_file() or "states" not in _read(manifest_path):
        return None  # none, or a row manifest (describing other files)
    manifest = load_strand_manifest(manifest_path)
    return manifest if manifest.table.resolve() == table.resolve() else None


def strand_configurations(table: str | Path, names: list[str], cells: int) -> dict[str, Configuration]:
    """The configuration of every state of a strand table: from the ``captures.yaml`` beside it when
    that describes this table, else (and for states it does not list) from the state names."""
    from .strand_model import crowns_from_strand_name

    table = Path(table)
    manifest = strand_manifest_of(table)
    listed: dict[str, Configuration] = {}
    if manifest is not None:
        listed, cells = manifest.states, manifest.lattice.cells
    configurations = {}
    for name in names:
        if name in listed:
            configurations[name] = listed[name]
            continue
        crowns = crowns_from_strand_name(name)
        if crowns is None:
            raise CaptureError(table, None, f"state {name}: the locks cannot be read from the name (known forms: "
                                            "AOM_L0_k, AOM_L<n>_<cells>_<2-digit angles>_k); describe it in a "
                                            f"{MANIFEST_NAME} manifest beside the table")
        held, fallen = crowns
        outside = [c for c in {**held, **fallen} if not 1 <= c <= cells]
        if outside:
            raise CaptureError(table, None, f"state {name}: cell {outside[0]} is outside the {cells}-cell strand")
        configurations[name] = Configuration(name, held, "file name", fallen_out_deg=fallen)
    return configurations
