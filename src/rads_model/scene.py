"""Scene files: one YAML file describes a bench, loaded into frozen dataclasses.

Users type millimetres and degrees; the dataclasses expose SI values
(metres, radians) through properties with ``_m`` / ``_rad`` in their names.
See README.md, "Scene files", for every field.
"""

from __future__ import annotations

import math
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Optional, Union

import numpy as np
import yaml

from . import relations
from .schema import SchemaError, build

BoundaryKind = Literal["free", "pinned", "clamped", "suspended"]
ActuatorKind = Literal["expanding", "linear"]


class SceneError(ValueError):
    """A scene file that cannot be used; names the file, the field and the reason."""

    def __init__(self, source: str, field_path: str, reason: str):
        self.source, self.field, self.reason = source, field_path, reason
        super().__init__(f"{source}: {field_path}: {reason}")


def _require(condition: bool, path: str, reason: str) -> None:
    if not condition:
        raise SchemaError(path, reason)


@dataclass(frozen=True)
class Lattice:
    rows: int
    cols: int

    def __post_init__(self):
        _require(self.rows >= 1, "rows", f"must be >= 1, got {self.rows}")
        _require(self.cols >= 1, "cols", f"must be >= 1, got {self.cols}")

    @property
    def cell_count(self) -> int:
        return self.rows * self.cols

    def contains(self, cell: tuple[int, int]) -> bool:
        return 0 <= cell[0] < self.rows and 0 <= cell[1] < self.cols


@dataclass(frozen=True)
class CellGeometry:
    side_mm: float
    thickness_mm: float
    backlash_mm: float
    angle_min_deg: float = 0.0
    angle_max_deg: float = 60.0
    initial_angle_deg: Optional[float] = None

    def __post_init__(self):
        _require(self.side_mm > 0, "side_mm", f"must be > 0, got {self.side_mm}")
        _require(self.thickness_mm > 0, "thickness_mm", f"must be > 0, got {self.thickness_mm}")
        _require(self.backlash_mm >= 0, "backlash_mm", f"must be >= 0, got {self.backlash_mm}")
        _require(self.angle_min_deg < self.angle_max_deg, "angle_max_deg",
                 f"must exceed angle_min_deg ({self.angle_min_deg}), got {self.angle_max_deg}")
        if self.initial_angle_deg is not None:
            _require(self.angle_min_deg <= self.initial_angle_deg <= self.angle_max_deg,
                     "initial_angle_deg",
                     f"must lie in [{self.angle_min_deg}, {self.angle_max_deg}], got {self.initial_angle_deg}")

    @property
    def side_m(self) -> float:
        return self.side_mm * 1e-3

    @property
    def thickness_m(self) -> float:
        return self.thickness_mm * 1e-3

    @property
    def backlash_m(self) -> float:
        return self.backlash_mm * 1e-3

    @property
    def angle_min_rad(self) -> float:
        return math.radians(self.angle_min_deg)

    @property
    def angle_max_rad(self) -> float:
        return math.radians(self.angle_max_deg)

    @property
    def initial_angle_rad(self) -> float:
        start = self.angle_min_deg if self.initial_angle_deg is None else self.initial_angle_deg
        return math.radians(start)

    @property
    def tolerance_rad(self) -> float:
        """Neighbour tolerance dphi = arcsin(2b/L) (inf when the cells decouple)."""
        return relations.neighbour_tolerance_rad(self.backlash_mm, self.side_mm)

    @property
    def die_off_cells(self) -> float:
        """floor(angle range / dphi): cells one actuator can reach."""
        return relations.die_off_cells(self.angle_max_rad - self.angle_min_rad, self.tolerance_rad)


@dataclass(frozen=True)
class PitchLaw:
    """Cell pitch [mm] = at_unit_dilation_mm + gain_mm * (alpha - 1) (the paper: L + 10 (alpha - 1))."""

    at_unit_dilation_mm: Optional[float] = None  # default: the cell side L
    gain_mm: float = 10.0

    def __post_init__(self):
        if self.at_unit_dilation_mm is not None:
            _require(self.at_unit_dilation_mm > 0, "at_unit_dilation_mm",
                     f"must be > 0, got {self.at_unit_dilation_mm}")
        _require(math.isfinite(self.gain_mm), "gain_mm", f"must be finite, got {self.gain_mm}")

    def pitch_mm(self, alpha, side_mm: float):
        base = side_mm if self.at_unit_dilation_mm is None else self.at_unit_dilation_mm
        return base + self.gain_mm * (np.asarray(alpha, dtype=float) - 1.0)


@dataclass(frozen=True)
class AngleLaw:
    """theta[deg] = slope_deg * alpha + offset_deg (the paper: 70 alpha - 60)."""

    slope_deg: float = relations.PAPER_ANGLE_SLOPE_DEG
    offset_deg: float = relations.PAPER_ANGLE_OFFSET_DEG

    def __post_init__(self):
        _require(self.slope_deg != 0, "slope_deg", "must be non-zero")

    def alpha(self, theta_rad):
        """Dilation factor for cell angles in radians."""
        return relations.alpha_from_theta_deg(np.degrees(theta_rad), self.slope_deg, self.offset_deg)


@dataclass(frozen=True)
class Actuator:
    """One servo.  ``expanding``: sets a cell angle (deg); ``linear``: a stage height (mm)."""

    name: str
    id: int
    cell: tuple[int, int]
    kind: ActuatorKind = "expanding"
    min_deg: Optional[float] = None
    max_deg: Optional[float] = None
    max_speed_deg_s: float = 120.0
    min_mm: Optional[float] = None
    max_mm: Optional[float] = None
    max_speed_mm_s: float = 5.0

    def __post_init__(self):
        _require(self.id >= 0, "id", f"must be >= 0, got {self.id}")
        _require(self.max_speed_deg_s > 0, "max_speed_deg_s", f"must be > 0, got {self.max_speed_deg_s}")
        _require(self.max_speed_mm_s > 0, "max_speed_mm_s", f"must be > 0, got {self.max_speed_mm_s}")
        if self.kind == "expanding":
            _require(self.min_mm is None and self.max_mm is None, "min_mm",
                     "only linear actuators take mm limits; use min_deg/max_deg")
            if self.min_deg is not None and self.max_deg is not None:
                _require(self.min_deg < self.max_deg, "max_deg",
                         f"must exceed min_deg ({self.min_deg}), got {self.max_deg}")
        else:
            _require(self.min_deg is None and self.max_deg is None, "min_deg",
                     "linear actuators take min_mm/max_mm, not degrees")
            _require(self.min_mm is not None and self.max_mm is not None, "min_mm",
                     "linear actuators need min_mm and max_mm")
            _require(self.min_mm < self.max_mm, "max_mm",
                     f"must exceed min_mm ({self.min_mm}), got {self.max_mm}")


@dataclass(frozen=True)
class Lock:
    """A mechanical lock holding one cell at a fixed angle."""

    cell: tuple[int, int]
    angle_deg: float

    @property
    def angle_rad(self) -> float:
        return math.radians(self.angle_deg)


@dataclass(frozen=True)
class Boundary:
    """Boundary condition per lattice side (x along columns, y along rows)."""

    x_min: BoundaryKind = "free"
    x_max: BoundaryKind = "free"
    y_min: BoundaryKind = "free"
    y_max: BoundaryKind = "free"
    end_to_end_mm: Optional[float] = None
    table: bool = False  # the lattice rests on a table at the level of its held sides

    def __post_init__(self):
        if self.end_to_end_mm is not None:
            _require(self.end_to_end_mm > 0, "end_to_end_mm", f"must be > 0, got {self.end_to_end_mm}")


@dataclass(frozen=True)
class HsvRange:
    """A colour range in OpenCV's HSV (h 0-179, s and v 0-255); low h > high h wraps through red (h = 0)."""

    low: tuple[int, int, int]
    high: tuple[int, int, int]

    def __post_init__(self):
        for name, hsv in (("low", self.low), ("high", self.high)):
            _require(0 <= hsv[0] <= 179, name, f"hue must lie in [0, 179] (OpenCV's range), got {hsv[0]}")
            _require(0 <= hsv[1] <= 255 and 0 <= hsv[2] <= 255, name,
                     f"saturation and value must lie in [0, 255], got {list(hsv[1:])}")
        _require(self.low[1] <= self.high[1] and self.low[2] <= self.high[2], "high",
                 f"saturation and value must not be below low's, got low {list(self.low)} high {list(self.high)}")

    @property
    def wraps_hue(self) -> bool:
        return self.low[0] > self.high[0]


BallInertia = Literal["solid", "hollow"]


@dataclass(frozen=True)
class Ball:
    """The ball on the skin: size, mass, inertia (I = k m R^2: solid k = 2/5, hollow 2/3, or k itself),
    Coulomb friction (static; kinetic, by default the static one), rolling resistance (resistance =
    coefficient x normal force) and where it starts."""

    radius_mm: float
    mass_g: float
    initial_xy_mm: tuple[float, float]
    static_friction: float = 0.3
    rolling_resistance: float = 0.02
    color_hsv: Optional[HsvRange] = None  # the tracker segments this colour; none: background model
    inertia: Union[BallInertia, float] = "solid"
    kinetic_friction: Optional[float] = None

    def __post_init__(self):
        _require(self.radius_mm > 0, "radius_mm", f"must be > 0, got {self.radius_mm}")
        _require(self.mass_g > 0, "mass_g", f"must be > 0, got {self.mass_g}")
        _require(self.static_friction >= 0, "static_friction", "must be >= 0")
        _require(self.rolling_resistance >= 0, "rolling_resistance", "must be >= 0")
        if not isinstance(self.inertia, str):
            _require(0 < self.inertia <= 1, "inertia",
                     f"must be solid, hollow or a factor I / (m R^2) in (0, 1], got {self.inertia}")
        if self.kinetic_friction is not None:
            _require(0 <= self.kinetic_friction <= self.static_friction, "kinetic_friction",
                     f"must lie in [0, static_friction = {self.static_friction}], got {self.kinetic_friction}")

    @property
    def radius_m(self) -> float:
        return self.radius_mm * 1e-3


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels and OpenCV's distortion coefficients (k1, k2, p1, p2, k3)."""

    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    distortion: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)

    def __post_init__(self):
        _require(self.fx_px > 0, "fx_px", f"must be > 0, got {self.fx_px}")
        _require(self.fy_px > 0, "fy_px", f"must be > 0, got {self.fy_px}")


MarkerDictionary = Literal["DICT_4X4_50", "DICT_4X4_100", "DICT_4X4_250", "DICT_4X4_1000",
                           "DICT_5X5_50", "DICT_5X5_100", "DICT_5X5_250", "DICT_5X5_1000",
                           "DICT_6X6_50", "DICT_6X6_100", "DICT_6X6_250", "DICT_6X6_1000",
                           "DICT_7X7_50", "DICT_7X7_100", "DICT_7X7_250", "DICT_7X7_1000"]


@dataclass(frozen=True)
class Markers:
    """ArUco markers flat on the frame (z = 0): ``centres_mm`` maps marker id -> [x, y] in the lattice frame.

    In the file ``centres_mm`` is a mapping ``{id: [x_mm, y_mm]}``; loaded, a tuple of (id, x_mm, y_mm)
    sorted by id.  Each marker reads upright seen from above with x to the right and y up: its top
    edge (as ``cv2.aruco.generateImageMarker`` draws it) faces +y.
    """

    centres_mm: tuple[tuple[int, float, float], ...]
    dictionary: MarkerDictionary = "DICT_4X4_50"
    size_mm: float = 30.0

    def __post_init__(self):
        _require(self.size_mm > 0, "size_mm", f"must be > 0, got {self.size_mm}")
        _require(len(self.centres_mm) >= 1, "centres_mm", "needs at least one marker")
        capacity = int(self.dictionary.rsplit("_", 1)[1])
        for marker_id, _, _ in self.centres_mm:
            _require(0 <= marker_id < capacity, "centres_mm",
                     f"marker id {marker_id} is not in {self.dictionary} (ids 0..{capacity - 1})")

    @property
    def ids(self) -> tuple[int, ...]:
        return tuple(marker_id for marker_id, _, _ in self.centres_mm)

    def centre_mm(self, marker_id: int) -> tuple[float, float]:
        for candidate, x_mm, y_mm in self.centres_mm:
            if candidate == marker_id:
                return x_mm, y_mm
        raise KeyError(f"no marker with id {marker_id} (markers: {list(self.ids)})")


@dataclass(frozen=True)
class Camera:
    """The camera over the bench.  ``intrinsics`` when known; otherwise ``fov_deg`` (horizontal) stands in."""

    width_px: int = 640
    height_px: int = 480
    fps: float = 30.0
    height_mm: float = 600.0
    fov_deg: float = 60.0
    intrinsics: Optional[Intrinsics] = None
    markers: Optional[Markers] = None

    def __post_init__(self):
        _require(self.width_px > 0, "width_px", "must be > 0")
        _require(self.height_px > 0, "height_px", "must be > 0")
        _require(self.fps > 0, "fps", "must be > 0")
        _require(self.height_mm > 0, "height_mm", "must be > 0")
        _require(0 < self.fov_deg < 180, "fov_deg", f"must lie in (0, 180), got {self.fov_deg}")
        if self.intrinsics is not None:
            _require(0 <= self.intrinsics.cx_px <= self.width_px and 0 <= self.intrinsics.cy_px <= self.height_px,
                     "intrinsics", f"principal point ({self.intrinsics.cx_px}, {self.intrinsics.cy_px}) lies "
                                   f"outside the {self.width_px}x{self.height_px} image")


@dataclass(frozen=True)
class ServoBus:
    protocol: Literal["firmware", "dynamixel", "maestro"]
    port: str = "/dev/ttyUSB0"
    baud: int = 9600
    timeout_s: float = 0.1
    retries: int = 3

    def __post_init__(self):
        _require(self.baud > 0, "baud", f"must be > 0, got {self.baud}")
        _require(self.timeout_s > 0, "timeout_s", f"must be > 0, got {self.timeout_s}")
        _require(self.retries >= 0, "retries", f"must be >= 0, got {self.retries}")


PatternName = Literal["travelling_forward", "travelling_backward", "standing", "one_shot"]
#: The longest command line the authors' firmware takes (its receive buffer: 64 bytes, 63 usable).
FIRMWARE_LINE_BYTES = 63
#: Share of the firmware board's time its (blocking, one after another) stage moves may take at the
#: pattern's peak speed; the rest goes to printing its passes and reading lines.
FIRMWARE_STAGE_LOAD = 0.5


@dataclass(frozen=True)
class LinearPattern:
    """Linear stages swinging about a height: stage k of ``stages`` follows
    ``centre_mm + amplitude_mm * sin(2 pi t / period_s - k * phase_step_deg)``."""

    stages: tuple[str, ...]
    centre_mm: float
    amplitude_mm: float = 2.0
    period_s: float = 20.0
    phase_step_deg: float = 0.0

    def __post_init__(self):
        _require(len(self.stages) >= 1, "stages", "needs at least one linear stage")
        _require(self.amplitude_mm >= 0, "amplitude_mm", f"must be >= 0, got {self.amplitude_mm}")
        _require(self.period_s > 0, "period_s", f"must be > 0, got {self.period_s}")

    @property
    def peak_speed_mm_s(self) -> float:
        return 2 * math.pi * self.amplitude_mm / self.period_s


@dataclass(frozen=True)
class Sequence:
    """Row actuation schedule for the sequencer (see rads_control.sequence)."""

    rows: tuple[tuple[str, ...], ...]
    pattern: PatternName = "travelling_forward"
    order: Optional[tuple[int, ...]] = None
    frequency_hz: float = 0.5
    amplitude_deg: float = 15.0
    centre_deg: Optional[float] = None
    phase_step_deg: float = 120.0
    phase_offsets_deg: Optional[tuple[float, ...]] = None
    duty: float = 1.0
    hold_s: float = 0.0
    cycles: int = 0
    rate_hz: float = 100.0
    linear: Optional[LinearPattern] = None

    def __post_init__(self):
        patterns = typing.get_args(PatternName)
        _require(self.pattern in patterns, "pattern", f"must be one of {', '.join(patterns)}, got {self.pattern!r}")
        _require(len(self.rows) >= 1, "rows", "needs at least one row of servos")
        for i, row in enumerate(self.rows):
            _require(len(row) >= 1, f"rows[{i}]", "a row needs at least one servo")
        if self.order is not None:
            _require(sorted(self.order) == list(range(len(self.rows))), "order",
                     f"must be a permutation of 0..{len(self.rows) - 1}, got {list(self.order)}")
        _require(0 < self.frequency_hz <= 50, "frequency_hz", f"must lie in (0, 50] Hz, got {self.frequency_hz}")
        _require(self.amplitude_deg >= 0, "amplitude_deg", f"must be >= 0, got {self.amplitude_deg}")
        if self.phase_offsets_deg is not None:
            _require(len(self.phase_offsets_deg) == len(self.rows), "phase_offsets_deg",
                     f"needs one offset per row ({len(self.rows)}), got {len(self.phase_offsets_deg)}")
        _require(0 < self.duty <= 1, "duty", f"must lie in (0, 1], got {self.duty}")
        _require(self.hold_s >= 0, "hold_s", f"must be >= 0, got {self.hold_s}")
        _require(self.cycles >= 0, "cycles", f"must be >= 0 (0 = forever), got {self.cycles}")
        _require(0 < self.rate_hz <= 1000, "rate_hz", f"must lie in (0, 1000] Hz, got {self.rate_hz}")


@dataclass(frozen=True)
class Launch:
    """How the launcher supervises this scene's nodes."""

    restart_on_crash: bool = False
    max_restarts: int = 3

    def __post_init__(self):
        _require(self.max_restarts >= 0, "max_restarts", f"must be >= 0, got {self.max_restarts}")


@dataclass(frozen=True)
class Scene:
    name: str
    lattice: Lattice
    cell: CellGeometry
    description: str = "-"
    angle_law: AngleLaw = field(default_factory=AngleLaw)
    pitch_law: Optional[PitchLaw] = None  # None: the calibrated law of params/mechanics_v1.yaml
    actuators: tuple[Actuator, ...] = ()
    locks: tuple[Lock, ...] = ()
    boundary: Boundary = field(default_factory=Boundary)
    ball: Optional[Ball] = None
    camera: Optional[Camera] = None
    servo_bus: Optional[ServoBus] = None
    sequence: Optional[Sequence] = None
    launch: Launch = field(default_factory=Launch)

    def __post_init__(self):
        names, ids, pinned = set(), set(), {}
        for i, actuator in enumerate(self.actuators):
            where = f"actuators[{i}]"
            _require(actuator.name not in names, f"{where}.name", f"duplicate servo name {actuator.name!r}")
            _require(actuator.id not in ids, f"{where}.id", f"duplicate servo id {actuator.id}")
            _require(self.lattice.contains(actuator.cell), f"{where}.cell",
                     f"{list(actuator.cell)} is outside the {self.lattice.rows}x{self.lattice.cols} lattice")
            names.add(actuator.name)
            ids.add(actuator.id)
            if actuator.kind == "expanding":
                low, high = self.expanding_limits_deg(actuator)
                _require(self.cell.angle_min_deg <= low < high <= self.cell.angle_max_deg, f"{where}.min_deg",
                         f"limits [{low}, {high}] must lie within the cell's angle limits "
                         f"[{self.cell.angle_min_deg}, {self.cell.angle_max_deg}]")
                _require(actuator.cell not in pinned, f"{where}.cell",
                         f"cell {list(actuator.cell)} is already driven by {pinned.get(actuator.cell)}")
                pinned[actuator.cell] = where
        for i, lock in enumerate(self.locks):
            where = f"locks[{i}]"
            _require(self.lattice.contains(lock.cell), f"{where}.cell",
                     f"{list(lock.cell)} is outside the {self.lattice.rows}x{self.lattice.cols} lattice")
            _require(lock.cell not in pinned, f"{where}.cell",
                     f"cell {list(lock.cell)} is already held by {pinned.get(lock.cell)}")
            _require(self.cell.angle_min_deg <= lock.angle_deg <= self.cell.angle_max_deg, f"{where}.angle_deg",
                     f"{lock.angle_deg} is outside the cell's angle limits "
                     f"[{self.cell.angle_min_deg}, {self.cell.angle_max_deg}]")
            pinned[lock.cell] = where
        if self.sequence is not None:
            check_sequence(self, self.sequence, "sequence")

    def expanding_limits_deg(self, actuator: Actuator) -> tuple[float, float]:
        """Angle limits of an expanding servo, defaulting to the cell's limits."""
        low = self.cell.angle_min_deg if actuator.min_deg is None else actuator.min_deg
        high = self.cell.angle_max_deg if actuator.max_deg is None else actuator.max_deg
        return low, high

    def joint_limits_si(self, actuator: Actuator) -> tuple[float, float]:
        """(lower, upper) joint limits in SI: radians (expanding) or metres (linear)."""
        if actuator.kind == "expanding":
            low, high = self.expanding_limits_deg(actuator)
            return math.radians(low), math.radians(high)
        return actuator.min_mm * 1e-3, actuator.max_mm * 1e-3

    def max_speed_si(self, actuator: Actuator) -> float:
        """Rate limit in rad/s (expanding) or m/s (linear)."""
        if actuator.kind == "expanding":
            return math.radians(actuator.max_speed_deg_s)
        return actuator.max_speed_mm_s * 1e-3

    @property
    def expanding_actuators(self) -> tuple[Actuator, ...]:
        return tuple(a for a in self.actuators if a.kind == "expanding")

    def actuator(self, name: str) -> Actuator:
        for candidate in self.actuators:
            if candidate.name == name:
                return candidate
        raise KeyError(f"scene {self.name!r} has no servo named {name!r}")


def sequence_centre_deg(scene: Scene, sequence: Sequence | None = None) -> float:
    """The angle (deg) a sequence swings the servos about: its ``centre_deg``, by default the cells'
    initial angle.  ``sequence``: by default the scene's."""
    sequence = scene.sequence if sequence is None else sequence
    return math.degrees(scene.cell.initial_angle_rad) if sequence.centre_deg is None else sequence.centre_deg


def check_sequence(scene: Scene, sequence: Sequence, where: str) -> None:
    """A sequence must drive known servos, each once, within their limits, at a pace its bus can take.

    Expanding servos outside the rows rest at the sequence centre, which must suit their limits too.
    """
    expanding = {a.name: a for a in scene.expanding_actuators}
    centre = sequence_centre_deg(scene, sequence)
    seen = set()
    for i, row in enumerate(sequence.rows):
        for j, name in enumerate(row):
            path = f"{where}.rows[{i}][{j}]"
            _require(name in expanding, path, f"{name!r} is not an expanding servo of the scene "
                                              f"(servos: {', '.join(expanding) or 'none'})")
            _require(name not in seen, path, f"servo {name!r} appears in two rows")
            seen.add(name)
            low, high = scene.expanding_limits_deg(expanding[name])
            _require(low <= centre - sequence.amplitude_deg and centre + sequence.amplitude_deg <= high,
                     f"{where}.amplitude_deg",
                     f"centre {centre} +/- amplitude {sequence.amplitude_deg} deg leaves the limits "
                     f"[{low}, {high}] of servo {name!r}")
    for name, actuator in expanding.items():
        low, high = scene.expanding_limits_deg(actuator)
        _require(name in seen or low <= centre <= high, f"{where}.rows",
                 f"servo {name!r} is in no row and would rest at the centre {centre} deg, outside its limits "
                 f"[{low}, {high}]; add it to a row or change centre_deg")
    bus = scene.servo_bus
    firmware = bus is not None and bus.protocol == "firmware"
    if sequence.linear is not None:
        _check_linear(scene, sequence.linear, f"{where}.linear", firmware)
    if firmware:
        max_rate_hz = bus.baud / 10 / FIRMWARE_LINE_BYTES
        _require(sequence.rate_hz <= max_rate_hz, f"{where}.rate_hz",
                 f"the firmware bus at {bus.baud} baud takes at most {max_rate_hz:.1f} lines/s "
                 f"({FIRMWARE_LINE_BYTES}-byte lines), got {sequence.rate_hz} Hz")


def _check_linear(scene: Scene, pattern: LinearPattern, where: str, firmware: bool) -> None:
    stages = {a.name: a for a in scene.actuators if a.kind == "linear"}
    seen, load = set(), 0.0
    for j, name in enumerate(pattern.stages):
        path = f"{where}.stages[{j}]"
        _require(name in stages, path, f"{name!r} is not a linear stage of the scene "
                                       f"(stages: {', '.join(stages) or 'none'})")
        _require(name not in seen, path, f"stage {name!r} appears twice")
        seen.add(name)
        stage = stages[name]
        _require(stage.min_mm <= pattern.centre_mm - pattern.amplitude_mm
                 and pattern.centre_mm + pattern.amplitude_mm <= stage.max_mm, f"{where}.amplitude_mm",
                 f"centre {pattern.centre_mm} +/- amplitude {pattern.amplitude_mm} mm leaves the limits "
                 f"[{stage.min_mm}, {stage.max_mm}] of stage {name!r}")
        _require(pattern.peak_speed_mm_s <= stage.max_speed_mm_s, f"{where}.period_s",
                 f"peak speed {pattern.peak_speed_mm_s:.3g} mm/s (2 pi amplitude / period) exceeds the "
                 f"max_speed_mm_s {stage.max_speed_mm_s} of stage {name!r}")
        load += pattern.peak_speed_mm_s / stage.max_speed_mm_s
    _require(not firmware or load <= FIRMWARE_STAGE_LOAD, f"{where}.period_s",
             f"the firmware moves its stages one after another and waits for each: {len(pattern.stages)} stages "
             f"at a peak {pattern.peak_speed_mm_s:.3g} mm/s would keep the board moving {load:.0%} of the time "
             f"(at most {FIRMWARE_STAGE_LOAD:.0%}); lengthen period_s or lower amplitude_mm")


class _StrictLoader(yaml.SafeLoader):
    """Safe YAML loader that rejects duplicate keys instead of keeping the last."""


def _mapping_without_duplicates(loader: _StrictLoader, node: yaml.MappingNode, deep: bool = False):
    keys = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in keys:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r}", key_node.start_mark)
        keys.add(key)
    return loader.construct_mapping(node, deep=deep)


_StrictLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _mapping_without_duplicates)


def parse_scene(text: str, source: str = "<string>") -> Scene:
    """Parse scene YAML text; errors name ``source``, the field and the reason."""
    try:
        data = yaml.load(text, Loader=_StrictLoader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else "<yaml>"
        problem = getattr(error, "problem", None) or str(error)
        raise SceneError(source, where, f"invalid YAML: {problem}") from None
    try:
        return build(Scene, _marker_centres_as_list(data))
    except SchemaError as error:
        raise SceneError(source, error.path, error.reason) from None


def _marker_centres_as_list(data):
    """``camera.markers.centres_mm`` {id: [x, y]} -> [[id, x, y], ...] sorted by id, checking ids and points."""
    camera = data.get("camera") if isinstance(data, dict) else None
    markers = camera.get("markers") if isinstance(camera, dict) else None
    centres = markers.get("centres_mm") if isinstance(markers, dict) else None
    if centres is None:
        return data
    path = "camera.markers.centres_mm"
    if not isinstance(centres, dict):
        raise SchemaError(path, f"must be a mapping of marker id to [x_mm, y_mm], got {centres!r}"[:120])
    listed = []
    for marker_id, point in centres.items():
        if isinstance(marker_id, bool) or not isinstance(marker_id, int):
            raise SchemaError(f"{path}.{marker_id}", "marker ids must be integers")
        if (not isinstance(point, (list, tuple)) or len(point) != 2
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                           for v in point)):
            raise SchemaError(f"{path}.{marker_id}", f"must be [x_mm, y_mm] (two finite numbers), got {point!r}")
        listed.append([marker_id, float(point[0]), float(point[1])])
    return {**data, "camera": {**camera, "markers": {**markers, "centres_mm": sorted(listed)}}}


def load_scene(path: str | Path) -> Scene:
    """Load and validate a scene file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as error:
        raise SceneError(str(path), "<file>", f"cannot read: {error.strerror or error}") from None
    return parse_scene(text, str(path))
