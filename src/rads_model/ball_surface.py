"""The surface a ball's centre moves on: the skin through the cell centres, enveloped by the ball.

The skin is a cubic spline (``RectBivariateSpline``, continuous slope and curvature) through the
solved cell-centre heights, on the tensor grid of the mean column x and mean row y (the cells'
in-plane moves of about a millimetre are left out of the skin's shape).  A rigid ball of radius R
resting on the skin has its centre at

    H(c) = max_p  z(p) + sqrt(R^2 - |p - c|^2)

(the skin dilated by the ball), and the contact normal at the touching point is the normal of H
at the centre (envelope theorem), so the ball's centre moves on H whatever the skin's curvature:
where the skin is curved tighter than the ball (a groove narrower than the ball), H has a crease
and the ball bridges the groove.  H is computed on a regular grid from the skin sampled on that
grid (the best sample, refined by a quadratic through its 3x3 neighbours), then interpolated by
C1 bicubic Hermite patches whose node data (H, H_x, H_y, H_xy) are those of a bicubic spline
through the grid values.

Over time the node data are interpolated between surface updates, cubic (``CubicSpline``:
periodic over one wave period, or not-a-knot through time samples) or linear; a static surface
has one sample.  Several tables of the same grid can be stacked so one batched evaluation serves
balls on different surfaces (``SurfaceStack``).  SI units throughout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np
from scipy.interpolate import CubicSpline, RectBivariateSpline

#: Default spacing of the centre-surface grid, m.
DEFAULT_SPACING_M = 0.005
TIME_INTERPOLATIONS = ("cubic", "linear")


class BallSurfaceError(ValueError):
    """Surface samples that cannot be turned into a ball surface; the message says what is wrong."""


@dataclass(frozen=True)
class Grid:
    """Regular grid over the skin: nodes x0 + i hx (i = 0..nx), y0 + j hy (j = 0..ny)."""

    x0: float
    y0: float
    hx: float
    hy: float
    nx: int
    ny: int

    @classmethod
    def covering(cls, x_min: float, x_max: float, y_min: float, y_max: float, spacing: float) -> "Grid":
        if not (math.isfinite(spacing) and spacing > 0):
            raise BallSurfaceError(f"grid spacing must be > 0, got {spacing!r}")
        nx = max(1, math.ceil((x_max - x_min) / spacing - 1e-9))
        ny = max(1, math.ceil((y_max - y_min) / spacing - 1e-9))
        hx = (x_max - x_min) / nx if x_max > x_min else spacing
        hy = (y_max - y_min) / ny if y_max > y_min else spacing
        return cls(x_min, y_min, hx, hy, nx, ny)

    @property
    def x(self) -> np.ndarray:
        return self.x0 + self.hx * np.arange(self.nx + 1)

    @property
    def y(self) -> np.ndarray:
        return self.y0 + self.hy * np.arange(self.ny + 1)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max): the frame's edges."""
        return self.x0, self.x0 + self.nx * self.hx, self.y0, self.y0 + self.ny * self.hy


def skin_grid(centres: np.ndarray, spacing: float = DEFAULT_SPACING_M) -> Grid:
    """The grid over a lattice's cell centres (rows, cols, 3): mean first/last column x, row y."""
    centres = _check_centres(centres)
    xs, ys = _axes(centres)
    return Grid.covering(xs[0], xs[-1], ys[0], ys[-1], spacing)


def _check_centres(centres) -> np.ndarray:
    centres = np.asarray(centres, dtype=float)
    if centres.ndim != 3 or centres.shape[-1] != 3:
        raise BallSurfaceError(f"cell centres must have shape (rows, cols, 3), got {centres.shape}")
    if not np.isfinite(centres).all():
        raise BallSurfaceError("cell centres contain NaN or inf")
    return centres


def _axes(centres: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    xs = centres[..., 0].mean(axis=0)
    ys = centres[..., 1].mean(axis=1)
    for name, axis in (("column x", xs), ("row y", ys)):
        if len(axis) > 1 and not (np.diff(axis) > 0).all():
            raise BallSurfaceError(f"mean {name} of the cell centres must increase, got {np.round(axis, 4)}")
    return xs, ys


def skin_heights(centres: np.ndarray, grid: Grid) -> np.ndarray:
    """Skin heights (ny+1, nx+1) on the grid: the cubic spline through the cell-centre heights.

    A lattice with fewer than four cells along an axis gets the highest degree its cells allow.
    """
    centres = _check_centres(centres)
    xs, ys = _axes(centres)
    z = centres[..., 2]
    if len(xs) == 1 and len(ys) == 1:
        return np.full((grid.ny + 1, grid.nx + 1), z[0, 0])
    if len(xs) == 1:
        return np.repeat(_spline_1d(ys, z[:, 0], grid.y)[:, None], grid.nx + 1, axis=1)
    if len(ys) == 1:
        return np.repeat(_spline_1d(xs, z[0], grid.x)[None, :], grid.ny + 1, axis=0)
    spline = RectBivariateSpline(ys, xs, z, kx=min(3, len(ys) - 1), ky=min(3, len(xs) - 1), s=0)
    return spline(grid.y, grid.x)


def _spline_1d(knots: np.ndarray, values: np.ndarray, at: np.ndarray) -> np.ndarray:
    if len(knots) < 3:
        return np.interp(at, knots, values)
    return CubicSpline(knots, values)(at)


def sphere_envelope(skin: np.ndarray, grid: Grid, radius: float) -> np.ndarray:
    """Height of the centre of a ball of ``radius`` resting on the skin, at every grid node.

    The maximum over skin samples p of z(p) + sqrt(R^2 - |p - c|^2), refined by the vertex of the
    quadratic through the best sample and its eight neighbours (exact for a locally quadratic
    objective).  Only samples a ball can touch are searched: the touching point lies within
    R sin(steepest skin slope) of the centre.  Beyond the frame there is no skin.
    """
    if not (math.isfinite(radius) and radius > 0):
        raise BallSurfaceError(f"ball radius must be > 0, got {radius!r}")
    ny1, nx1 = skin.shape
    hx, hy = grid.hx, grid.hy
    slope = 0.0
    if nx1 > 1:
        slope = max(slope, float(np.abs(np.diff(skin, axis=1)).max()) / hx)
    if ny1 > 1:
        slope = max(slope, float(np.abs(np.diff(skin, axis=0)).max()) / hy)
    reach = min(radius, radius * slope / math.hypot(1.0, slope) + 2 * max(hx, hy))
    ri = min(int(reach / hx), nx1 - 1)
    rj = min(int(reach / hy), ny1 - 1)
    dj, di = np.mgrid[-rj - 1:rj + 2, -ri - 1:ri + 2]  # one ring more for the refinement's neighbours
    r2 = (di * hx) ** 2 + (dj * hy) ** 2
    cap = np.where(r2 < radius ** 2, np.sqrt(np.maximum(radius ** 2 - r2, 0.0)), -np.inf)
    search = (np.abs(di) <= ri) & (np.abs(dj) <= rj) & (r2 <= reach ** 2 + 1e-30) & np.isfinite(cap)
    pj, pi = rj + 1, ri + 1
    padded = np.full((ny1 + 2 * pj, nx1 + 2 * pi), -np.inf)
    padded[pj:pj + ny1, pi:pi + nx1] = skin
    best = np.full(skin.shape, -np.inf)
    best_j = np.zeros(skin.shape, dtype=np.intp)
    best_i = np.zeros(skin.shape, dtype=np.intp)
    for oj, oi in zip(dj[search], di[search]):
        candidate = padded[pj + oj:pj + oj + ny1, pi + oi:pi + oi + nx1] + cap[oj + rj + 1, oi + ri + 1]
        better = candidate > best
        best = np.where(better, candidate, best)
        best_j[better], best_i[better] = oj, oi
    # quadratic through the 3x3 samples around the best one
    rows, cols = np.indices(skin.shape)
    samples = {}
    for sj in (-1, 0, 1):
        for si in (-1, 0, 1):
            oj, oi = best_j + sj, best_i + si
            value = padded[pj + rows + oj, pi + cols + oi] + cap[oj + rj + 1, oi + ri + 1]
            samples[sj, si] = value
    f0 = samples[0, 0]
    with np.errstate(invalid="ignore", divide="ignore"):  # neighbours beyond the frame or the ball: -inf
        gx = (samples[0, 1] - samples[0, -1]) / 2
        gy = (samples[1, 0] - samples[-1, 0]) / 2
        kxx = samples[0, 1] - 2 * f0 + samples[0, -1]
        kyy = samples[1, 0] - 2 * f0 + samples[-1, 0]
        kxy = (samples[1, 1] - samples[1, -1] - samples[-1, 1] + samples[-1, -1]) / 4
        det = kxx * kyy - kxy ** 2
        dx = -(kyy * gx - kxy * gy) / det
        dy = -(kxx * gy - kxy * gx) / det
        gain = 0.5 * (gx * dx + gy * dy)  # q(d) - f0 at the vertex, >= 0 for a maximum
    usable = (np.isfinite(gain) & (kxx < 0) & (det > 0) & (np.abs(dx) <= 1) & (np.abs(dy) <= 1)
              & (gain >= 0))
    return np.where(usable, f0 + np.where(usable, gain, 0.0), f0)


def node_data(heights: np.ndarray, grid: Grid) -> np.ndarray:
    """(4, ny+1, nx+1) node data H, H_x, H_y, H_xy of the bicubic spline through grid heights."""
    if heights.shape != (grid.ny + 1, grid.nx + 1):
        raise BallSurfaceError(f"heights have shape {heights.shape}, the grid needs {(grid.ny + 1, grid.nx + 1)}")
    ky, kx = min(3, grid.ny), min(3, grid.nx)
    spline = RectBivariateSpline(grid.y, grid.x, heights, kx=ky, ky=kx, s=0)
    data = np.empty((4,) + heights.shape)
    data[0] = heights
    data[1] = spline(grid.y, grid.x, dy=1)  # the spline's second coordinate is x
    data[2] = spline(grid.y, grid.x, dx=1)
    data[3] = spline(grid.y, grid.x, dx=1, dy=1)
    return data


def centre_node_data(centres: np.ndarray, grid: Grid, radius: float) -> np.ndarray:
    """Node data (4, ny+1, nx+1) of the ball-centre surface for one snapshot of cell centres."""
    return node_data(sphere_envelope(skin_heights(centres, grid), grid, radius), grid)


class SurfacePoint(NamedTuple):
    """The centre surface and its derivatives at a batch of points (arrays of shape (B,))."""

    h: np.ndarray
    hx: np.ndarray
    hy: np.ndarray
    hxx: np.ndarray
    hxy: np.ndarray
    hyy: np.ndarray
    ht: np.ndarray
    hxt: np.ndarray
    hyt: np.ndarray
    htt: np.ndarray


#: Cubic Hermite basis [value at 0, slope at 0, value at 1, slope at 1] as coefficients of
#: 1, u, u^2, u^3 (rows); the slope columns get the cell width.
_HERMITE = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [-3.0, -2.0, 3.0, -1.0], [2.0, 1.0, -2.0, 1.0]])
#: Powers of u and their first two derivatives: (powers[:, _POWER_INDEX] * _POWER_COEF)[d] is the
#: d-th derivative of (1, u, u^2, u^3).
_POWER_INDEX = np.array([[0, 1, 2, 3], [0, 0, 1, 2], [0, 0, 0, 1]])
_POWER_COEF = np.array([[1.0, 1.0, 1.0, 1.0], [0.0, 1.0, 2.0, 3.0], [0.0, 0.0, 2.0, 6.0]])
#: The same for the time cubic, highest power first (CubicSpline's order).
_TIME_INDEX = np.array([[3, 2, 1, 0], [2, 1, 0, 0], [1, 0, 0, 0]])
_TIME_COEF = np.array([[1.0, 1.0, 1.0, 1.0], [3.0, 2.0, 1.0, 0.0], [6.0, 2.0, 0.0, 0.0]])


#: The spatial derivatives evaluated: (x order, y order) = 00, 10, 01, 20, 11, 02.
_DX = np.array([0, 1, 0, 2, 1, 0])
_DY = np.array([0, 0, 1, 0, 1, 2])


def _hermite_to_powers(hx: float, hy: float) -> np.ndarray:
    """(16, 16): corner data (corner cx + 2 cy, datum H, H_x, H_y, H_xy) -> coefficients of
    ux^a uy^b (index 4 a + b) of the bicubic patch, as a right-multiplying matrix."""
    along_x = _HERMITE * np.array([1.0, hx, 1.0, hx])  # (power, basis p = 2 cx + x flag)
    along_y = _HERMITE * np.array([1.0, hy, 1.0, hy])
    matrix = np.zeros((16, 16))
    for cy in (0, 1):
        for cx in (0, 1):
            for y_flag in (0, 1):
                for x_flag in (0, 1):
                    row = 4 * (cx + 2 * cy) + x_flag + 2 * y_flag
                    matrix[row] = np.outer(along_x[:, 2 * cx + x_flag], along_y[:, 2 * cy + y_flag]).ravel()
    return matrix


#: Node data (bytes) per band of grid rows fitted in time at once.
_SPLINE_CHUNK_BYTES = 64 << 20


def _time_coefficients(knots: np.ndarray, data: np.ndarray, kind: str) -> np.ndarray:
    """(4, intervals, ...) coefficients in (u - knot), highest power first, of node data (knots, ...)."""
    coef = np.zeros((4, len(knots) - 1) + data.shape[1:])
    if kind == "constant":
        coef[3] = data[:-1]
    elif kind == "linear":
        coef[2] = np.diff(data, axis=0) / np.diff(knots).reshape((-1,) + (1,) * (data.ndim - 1))
        coef[3] = data[:-1]
    else:
        coef[:] = CubicSpline(knots, data, axis=0, bc_type=kind).c
    return coef


class _Layout(NamedTuple):
    """Per table of a stacked surface (tables,): first knot, knot span, intervals, the table's first
    interval in the coefficients, whether its knots are phases of one period."""

    lo: np.ndarray
    span: np.ndarray
    intervals: np.ndarray
    first: np.ndarray
    periodic: np.ndarray


class CentreSurface:
    """The ball-centre surface over time: node data on a grid, interpolated in time.

    ``coef`` has shape (tables, intervals, 4, ny+1, nx+1, 4): per table and time interval the
    cubic's coefficients in (u - knot), highest power first, for the node data H, H_x, H_y, H_xy.
    Time maps to the knot coordinate per ball: u = rate t + offset, wrapped into one period when
    ``periodic`` (phases in [0, 1)), held at the ends otherwise.  A ``stack`` of tables of different
    knots keeps each table's own knots and periodicity (``knots`` and ``periodic`` are then the
    first table's).
    """

    def __init__(self, grid: Grid, knots: np.ndarray, coef: np.ndarray, periodic: bool, radius: float):
        knots = np.asarray(knots, dtype=float)
        if coef.ndim != 6 or coef.shape[1] != len(knots) - 1 or coef.shape[2:] != (4, grid.ny + 1, grid.nx + 1, 4):
            raise BallSurfaceError(f"coefficients of shape {coef.shape} do not fit {len(knots)} knots and the "
                                   f"{grid.ny + 1}x{grid.nx + 1} grid")
        tables, intervals = coef.shape[:2]
        # (tables * intervals * nodes, 16): one gather per corner fetches 4 time coefficients x 4 node data
        flat = np.ascontiguousarray(
            np.moveaxis(coef, 2, -2).reshape(tables * intervals * (grid.ny + 1) * (grid.nx + 1), 16))
        layout = _Layout(np.full(tables, knots[0]), np.full(tables, knots[-1] - knots[0]), np.full(tables, intervals),
                         np.arange(tables) * intervals, np.full(tables, periodic))
        self._set(grid, knots, periodic, radius, flat, layout, mixed=False)

    def _set(self, grid: Grid, knots: np.ndarray, periodic: bool, radius: float, flat: np.ndarray, layout: _Layout,
             mixed: bool) -> None:
        """``layout``: per table its first knot, span, intervals, first interval in ``flat``, periodicity;
        ``mixed``: the tables have knots of their own (each uniform), ``knots`` are the first's."""
        self.grid, self.knots, self.periodic, self.radius = grid, knots, periodic, float(radius)
        self._flat, self._layout, self._mixed, self.tables = flat, layout, mixed, len(layout.lo)
        self._uniform = bool(np.allclose(np.diff(knots), knots[1] - knots[0])) if len(knots) > 1 else True
        self._corners = np.array([0, 1, grid.nx + 1, grid.nx + 2], dtype=np.intp)
        self._to_powers = _hermite_to_powers(grid.hx, grid.hy)
        self._scale_x = _POWER_COEF * np.array([1.0, 1.0 / grid.hx, 1.0 / grid.hx ** 2])[:, None]
        self._scale_y = _POWER_COEF * np.array([1.0, 1.0 / grid.hy, 1.0 / grid.hy ** 2])[:, None]

    @property
    def intervals(self) -> int:
        return len(self.knots) - 1

    def knot_spacing(self, table: int = 0) -> float:
        """The mean spacing of a table's knots (in u)."""
        return float(self._layout.span[table] / self._layout.intervals[table])

    @property
    def nbytes(self) -> int:
        return self._flat.nbytes

    # -- construction -------------------------------------------------------------------
    @classmethod
    def from_node_data(cls, grid: Grid, knots: Sequence[float], data: np.ndarray, radius: float,
                       periodic: bool = False, time_interpolation: str = "cubic",
                       dtype=np.float32) -> "CentreSurface":
        """From node data (samples, 4, ny+1, nx+1) at ``knots``.

        ``periodic``: the samples cover one period at phases ``knots`` in [0, 1) (the first is not
        repeated).  One sample: a static surface.
        """
        data = np.asarray(data, dtype=float)
        knots = np.asarray(knots, dtype=float)
        if time_interpolation not in TIME_INTERPOLATIONS:
            raise BallSurfaceError(f"time interpolation must be one of {TIME_INTERPOLATIONS}, got {time_interpolation!r}")
        if data.ndim != 4 or data.shape[0] != len(knots) or len(knots) < 1:
            raise BallSurfaceError(f"node data of shape {data.shape} do not match {len(knots)} time knots")
        if not np.isfinite(data).all():
            raise BallSurfaceError("node data contain NaN or inf")
        if len(knots) > 1 and not (np.diff(knots) > 0).all():
            raise BallSurfaceError("time knots must increase")
        if periodic:
            if knots[0] < 0 or knots[-1] >= 1:
                raise BallSurfaceError(f"periodic knots are phases in [0, 1), got {knots[0]}..{knots[-1]}")
            knots = np.append(knots, knots[0] + 1.0)
            data = np.concatenate([data, data[:1]])
        if len(knots) == 1:
            knots = np.array([knots[0], knots[0] + 1.0])
            data = np.concatenate([data, data])
            kind = "constant"
        else:
            kind = "linear" if time_interpolation == "linear" or len(knots) == 2 else \
                ("periodic" if periodic else "not-a-knot")
        # (tables, intervals, ny+1, nx+1, time power, datum): the layout ``__init__`` keeps, filled a
        # band of grid rows at a time so that a long transient needs no full-size temporaries
        flat = np.empty((1, len(knots) - 1, data.shape[2], data.shape[3], 4, 4), dtype=dtype)
        for band in np.array_split(np.arange(data.shape[2]), max(1, data.nbytes // _SPLINE_CHUNK_BYTES)):
            rows = slice(band[0], band[-1] + 1)
            # (power, interval, datum, row, col) -> (interval, row, col, power, datum)
            flat[0, :, rows] = _time_coefficients(knots, data[:, :, rows], kind).transpose(1, 3, 4, 0, 2)
        return cls(grid, knots, np.moveaxis(flat, -2, 2), periodic, radius)

    @classmethod
    def from_centres(cls, centres: Sequence[np.ndarray], knots: Sequence[float], radius: float,
                     spacing: float = DEFAULT_SPACING_M, periodic: bool = False,
                     time_interpolation: str = "cubic", grid: Grid | None = None) -> "CentreSurface":
        """From cell-centre snapshots (each (rows, cols, 3), metres) at ``knots`` (times, or phases)."""
        centres = [_check_centres(c) for c in centres]
        if not centres:
            raise BallSurfaceError("no surface snapshots")
        grid = grid or skin_grid(np.mean(centres, axis=0), spacing)
        data = np.stack([centre_node_data(c, grid, radius) for c in centres])
        return cls.from_node_data(grid, knots, data, radius, periodic, time_interpolation)

    @classmethod
    def static(cls, centres: np.ndarray, radius: float, spacing: float = DEFAULT_SPACING_M) -> "CentreSurface":
        return cls.from_centres([centres], [0.0], radius, spacing)

    @property
    def is_static(self) -> bool:
        return (not self._mixed and self.intervals == 1 and not self.periodic
                and not np.any(self._flat.reshape(-1, 4, 4)[:, :3]))

    # -- evaluation ---------------------------------------------------------------------
    def evaluate(self, x, y, t, rate=1.0, offset=0.0, table=0) -> SurfacePoint:
        """H and its derivatives at centres (x, y) and times t (arrays of one shape (B,) or scalars).

        ``rate``/``offset`` map time to the knot coordinate (u = rate t + offset; for a periodic
        wave rate is the frequency and offset the start phase); ``table`` picks a stacked table.
        Points beyond the grid take the edge patch's polynomial (the frame's edge event stops a
        ball before that matters).
        """
        g = self.grid
        x = np.atleast_1d(np.asarray(x, dtype=float))
        y = np.atleast_1d(np.asarray(y, dtype=float))
        rate = np.broadcast_to(np.asarray(rate, dtype=float), x.shape)
        u = rate * np.asarray(t, dtype=float) + offset
        table = np.asarray(table, dtype=np.intp)
        if self._mixed:  # tables of their own knots (each uniform): per-ball layouts
            layout = _Layout(*(field[table] for field in self._layout))
            wrapped = layout.lo + np.mod(u - layout.lo, layout.span)
            u = np.where(layout.periodic, wrapped, np.clip(u, layout.lo, layout.lo + layout.span))
            step = layout.span / layout.intervals
            j = np.minimum(((u - layout.lo) / step).astype(np.intp), layout.intervals - 1)
            du = u - (layout.lo + j * step)
            first = layout.first
        else:
            lo, hi = self.knots[0], self.knots[-1]
            u = lo + np.mod(u - lo, hi - lo) if self.periodic else np.clip(u, lo, hi)
            if self._uniform:
                j = np.minimum(((u - lo) * (self.intervals / (hi - lo))).astype(np.intp), self.intervals - 1)
            else:
                j = np.clip(np.searchsorted(self.knots, u, side="right") - 1, 0, self.intervals - 1)
            du = u - self.knots[j]
            first = table * self.intervals
        fx = (x - g.x0) * (1.0 / g.hx)
        fy = (y - g.y0) * (1.0 / g.hy)
        ix = np.minimum(np.maximum(fx.astype(np.intp), 0), g.nx - 1)
        iy = np.minimum(np.maximum(fy.astype(np.intp), 0), g.ny - 1)
        ux = fx - ix  # beyond the grid: the edge patch's polynomial
        uy = fy - iy
        base = ((first + j) * (g.ny + 1) + iy) * (g.nx + 1) + ix
        count = len(x)
        # (B, corner, time power, datum) -> (B, time power, corner x datum)
        node = self._flat[base[:, None] + self._corners].reshape(count, 4, 4, 4).transpose(0, 2, 1, 3)
        times = (du[:, None] ** np.arange(4.0))[:, _TIME_INDEX] * _TIME_COEF  # (B, time derivative, power)
        times[:, 1] *= rate[:, None]
        times[:, 2] *= (rate * rate)[:, None]
        data = times @ node.reshape(count, 4, 16).astype(float)  # (B, time derivative, corner x datum)
        power = (data.reshape(count * 3, 16) @ self._to_powers).reshape(count, 3, 16)  # bicubic in (ux, uy)
        bx = (ux[:, None] ** np.arange(4.0))[:, _POWER_INDEX] * self._scale_x  # (B, x derivative, power)
        by = (uy[:, None] ** np.arange(4.0))[:, _POWER_INDEX] * self._scale_y
        weights = (bx[:, _DX, :, None] * by[:, _DY, None, :]).reshape(count, 6, 16)
        out = power @ weights.transpose(0, 2, 1)  # (B, time derivative, spatial derivative)
        return SurfacePoint(out[:, 0, 0], out[:, 0, 1], out[:, 0, 2], out[:, 0, 3], out[:, 0, 4], out[:, 0, 5],
                            out[:, 1, 0], out[:, 1, 1], out[:, 1, 2], out[:, 2, 0])


def stack(surfaces: Sequence[CentreSurface]) -> CentreSurface:
    """One surface holding several tables of the same grid and radius (``table=`` picks one).

    Tables of the same knots and periodicity stack as they are; tables of different knots (a
    cycle of two periods beside one of one, a transient) stack when each has uniform knots.
    """
    first = surfaces[0]
    for other in surfaces[1:]:
        if other.grid != first.grid or other.radius != first.radius:
            raise BallSurfaceError("stacked surfaces need the same grid and ball radius")
    g = first.grid
    flat = np.concatenate([s._flat for s in surfaces])
    if all(s.periodic == first.periodic and np.array_equal(s.knots, first.knots) and not s._mixed
           for s in surfaces[1:]):
        per = first.intervals * (g.ny + 1) * (g.nx + 1)
        coef = np.moveaxis(flat.reshape(len(flat) // per, first.intervals, g.ny + 1, g.nx + 1, 4, 4), -2, 2)
        return CentreSurface(g, first.knots, coef, first.periodic, first.radius)
    if not all(s._uniform for s in surfaces):
        raise BallSurfaceError("stacked surfaces of different knots need uniform knots each")
    lo, span, intervals, _, periodic = (np.concatenate(column) for column in zip(*(s._layout for s in surfaces)))
    layout = _Layout(lo, span, intervals, np.concatenate([[0], np.cumsum(intervals)[:-1]]), periodic)
    mixed = CentreSurface.__new__(CentreSurface)
    mixed._set(g, first.knots, first.periodic, first.radius, flat, layout, mixed=True)
    return mixed
