"""Prediction against measurement for a recorded run: the ball, the servos and the surface (ROS-free).

``report(bag, out_dir)`` reads the tracked ball (``/rads/ball/position``), the model's ball
(``/rads/model/ball``: the truth in simulation, the prediction with the driver), the servo states
and commands and the surfaces, and writes

- ``ball.png``: the two trajectories in the lattice plane and x, y over time;
- ``servos.png``: the servo schedule, reported (solid) and commanded (dashed);
- ``surface.png``: the surface's heights at a few instants as height maps, the ball on them;
- ``errors.json``: the error statistics ``ball_errors`` computes.

The model's ball is interpolated linearly at each tracked stamp; tracked samples outside the model's
time span or in a gap of more than ``MAX_GAP_S`` between model samples are left out (counted).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .bag_tools import (COMMAND_TOPIC, MODEL_TOPIC, STATE_TOPIC, SURFACE_TOPIC, TRACKED_TOPIC, BagError, Progress,
                        joint_series, point_series, surface_series)

#: Model samples further apart than this (s) do not bracket a tracked sample.
MAX_GAP_S = 0.25
#: Time shifts (s) searched for the lag of the tracked ball behind the model's.
LAGS_S = np.round(np.arange(-1.0, 1.0 + 1e-9, 0.01), 2)
#: Height maps drawn.
INSTANTS = 4


@dataclass(frozen=True)
class BallErrors:
    """Distances in the lattice plane between tracked and model ball, mm; ``bias`` = mean of tracked - model;
    ``lag_s``: the delay of the model's ball (within +/- 1 s) that brings it closest (rms) to the tracked one,
    and ``lagged_rms_mm`` that rms (a tracked ball behind the model's by a camera's latency has lag_s > 0)."""

    compared: int
    left_out: int
    median_mm: float
    p95_mm: float
    max_mm: float
    rms_mm: float
    bias_mm: tuple[float, float]
    lag_s: float
    lagged_rms_mm: float

    def describe(self) -> str:
        return (f"tracked vs model ball: {self.compared} samples compared ({self.left_out} left out), planar error "
                f"median {self.median_mm:.2f} mm, p95 {self.p95_mm:.2f} mm, max {self.max_mm:.2f} mm, "
                f"rms {self.rms_mm:.2f} mm, bias ({self.bias_mm[0]:+.2f}, {self.bias_mm[1]:+.2f}) mm; the tracked ball "
                f"follows the model's best {self.lag_s:+.2f} s later (rms {self.lagged_rms_mm:.2f} mm)")


def ball_errors(t_tracked: np.ndarray, tracked_m: np.ndarray, t_model: np.ndarray, model_m: np.ndarray,
                max_gap_s: float = MAX_GAP_S) -> BallErrors | None:
    """Planar errors of the model's ball at the tracked stamps (s; positions (n, 2+) m); None if none compare."""
    t_tracked, t_model = np.asarray(t_tracked, float), np.asarray(t_model, float)
    if len(t_model) < 2 or len(t_tracked) == 0:
        return None
    after = np.searchsorted(t_model, t_tracked, side="right")
    inside = (after > 0) & (after < len(t_model))
    index = np.clip(after, 1, len(t_model) - 1)
    inside &= (t_model[index] - t_model[index - 1]) <= max_gap_s
    inside |= np.isin(t_tracked, t_model)
    if not inside.any():
        return None
    at = t_tracked[inside]
    model = np.stack([np.interp(at, t_model, model_m[:, k]) for k in (0, 1)], axis=1)
    difference = (np.asarray(tracked_m, float)[inside, :2] - model) * 1e3
    distance = np.hypot(difference[:, 0], difference[:, 1])
    lag, lagged = _lag(t_tracked, np.asarray(tracked_m, float), t_model, model_m)
    return BallErrors(int(inside.sum()), int((~inside).sum()), float(np.median(distance)),
                      float(np.percentile(distance, 95)), float(distance.max()),
                      float(np.sqrt(np.mean(distance ** 2))), tuple(float(v) for v in difference.mean(axis=0)),
                      lag, lagged)


def _lag(t_tracked, tracked_m, t_model, model_m) -> tuple[float, float]:
    """(shift s, rms mm) of the model's ball, delayed by each of ``LAGS_S``, against the tracked samples it spans."""
    best = (0.0, math.inf)
    for lag in LAGS_S:
        at = t_tracked - lag
        inside = (at >= t_model[0]) & (at <= t_model[-1])
        if inside.sum() < 3:
            continue
        model = np.stack([np.interp(at[inside], t_model, model_m[:, k]) for k in (0, 1)], axis=1)
        rms = float(np.sqrt(np.mean(np.sum((tracked_m[inside, :2] - model) ** 2, axis=1)))) * 1e3
        if rms < best[1] - 1e-9:
            best = (float(lag), rms)
    return best


@dataclass
class Report:
    files: list[Path]
    errors: BallErrors | None
    notes: list[str]


def report(bag: Path, out_dir: Path, progress: Progress = None) -> Report:
    """Write the report's pictures and statistics for ``bag`` into ``out_dir`` (see the module docstring);
    ``progress()`` after each of the ``message_count(bag, PLOT_TOPICS)`` messages read."""
    t_tracked, tracked = point_series(bag, TRACKED_TOPIC, progress)
    t_model, model = point_series(bag, MODEL_TOPIC, progress)
    if not len(t_tracked) and not len(t_model):
        raise BagError(f"{bag}: no ball in the bag (no messages on {TRACKED_TOPIC} or {MODEL_TOPIC})")
    notes = [f"no messages on {topic}" for topic, t in ((TRACKED_TOPIC, t_tracked), (MODEL_TOPIC, t_model))
             if not len(t)]
    errors = ball_errors(t_tracked, tracked, t_model, model)
    if errors is None and not notes:
        notes.append("the tracked and the model's ball do not overlap in time")
    starts = [t[0] for t in (t_tracked, t_model) if len(t)]
    try:
        servos = joint_series(bag, STATE_TOPIC, progress)
    except BagError:
        servos = None
        notes.append(f"no messages on {STATE_TOPIC}")
    try:
        commands = joint_series(bag, COMMAND_TOPIC, progress)
    except BagError:
        commands = None
    try:
        surfaces = surface_series(bag, progress=progress)
    except BagError:
        surfaces = None
        notes.append(f"no messages on {SURFACE_TOPIC}")
    start = min(starts + [s[1][0] for s in (servos, commands) if s is not None])
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    import matplotlib

    matplotlib.use("Agg")
    files = [_plot_ball(out_dir / "ball.png", start, (t_tracked, tracked), (t_model, model), errors)]
    if servos is not None:
        files.append(_plot_servos(out_dir / "servos.png", start, servos, commands))
    if surfaces is not None:
        files.append(plot_surfaces(out_dir / "surface.png", start, surfaces, (t_model, model), (t_tracked, tracked)))
    summary = out_dir / "errors.json"
    summary.write_text(json.dumps({"bag": str(bag), "errors": asdict(errors) if errors else None, "notes": notes},
                                  indent=2) + "\n")
    files.append(summary)
    return Report(files, errors, notes)


def _plot_ball(path: Path, start: float, tracked, model, errors: BallErrors | None) -> Path:
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(11, 6))
    plane = fig.add_subplot(1, 2, 1)
    along = [fig.add_subplot(2, 2, 2), fig.add_subplot(2, 2, 4)]
    for (t, p), label, style in ((model, "model", "-"), (tracked, "tracked", ".")):
        if not len(t):
            continue
        plane.plot(p[:, 0] * 1e3, p[:, 1] * 1e3, style, ms=2, lw=1, label=label)
        for axis, k in zip(along, (0, 1)):
            axis.plot(t - start, p[:, k] * 1e3, style, ms=2, lw=1, label=label)
    plane.set_aspect("equal")
    plane.set_xlabel("x [mm]")
    plane.set_ylabel("y [mm]")
    plane.set_title("ball in the lattice plane" + (f"\nerror median {errors.median_mm:.2f} mm, max "
                                                   f"{errors.max_mm:.2f} mm" if errors else ""))
    plane.legend(fontsize=8)
    for axis, name in zip(along, "xy"):
        axis.set_ylabel(f"{name} [mm]")
        axis.legend(fontsize=7)
    along[1].set_xlabel("time [s]")
    return _save(fig, path)


def _plot_servos(path: Path, start: float, servos, commands) -> Path:
    import matplotlib.pyplot as plt

    names, t, positions = servos
    fig, axis = plt.subplots(figsize=(10, 4.5))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, name in enumerate(names):
        colour = colours[i % len(colours)]
        axis.plot(t - start, np.degrees(positions[:, i]), color=colour, lw=1.2, label=name)
        if commands is not None and name in commands[0]:
            j = commands[0].index(name)
            axis.plot(commands[1] - start, np.degrees(commands[2][:, j]), color=colour, lw=0.8, ls="--")
    axis.set_xlabel("time [s]")
    axis.set_ylabel("servo angle [deg]")
    axis.set_title("servo schedule: reported (solid), commanded (dashed)")
    axis.legend(fontsize=6, ncol=3, loc="upper right")
    return _save(fig, path)


def surface_picks(t: np.ndarray, start: float, at_s=None) -> np.ndarray:
    """Indices of the surface stamps ``t`` (s) nearest ``start + at_s`` (s from the start), or ``INSTANTS``
    evenly spread ones when ``at_s`` is None; ``BagError`` for an instant outside the surface's time span."""
    if at_s is None:
        return np.unique(np.linspace(0, len(t) - 1, min(INSTANTS, len(t))).round().astype(int))
    wanted = start + np.asarray(at_s, dtype=float)
    outside = [f"{a:g}" for a, w in zip(at_s, wanted) if not t[0] - 0.5 <= w <= t[-1] + 0.5]
    if outside:
        raise BagError(f"--at {','.join(outside)}: outside the surface's span, {t[0] - start:.2f} to "
                       f"{t[-1] - start:.2f} s from the bag's start")
    return np.abs(t[None, :] - wanted[:, None]).argmin(axis=1)


def plot_surfaces(path: Path, start: float, surfaces, model, tracked, at_s=None) -> Path:
    """Height maps of the surface at the instants of ``surface_picks``, the ball drawn on each."""
    import matplotlib.pyplot as plt

    t, clouds = surfaces
    picks = surface_picks(t, start, at_s)
    z = clouds[picks, :, 2] * 1e3
    low, high = float(z.min()), float(z.max())
    if math.isclose(low, high):
        low, high = low - 1.0, high + 1.0
    fig, axes = plt.subplots(1, len(picks), figsize=(4.2 * len(picks), 3.8), squeeze=False)
    for axis, k in zip(axes[0], picks):
        x, y, height = clouds[k, :, 0] * 1e3, clouds[k, :, 1] * 1e3, clouds[k, :, 2] * 1e3
        image = axis.tricontourf(x, y, height, levels=np.linspace(low, high, 25), cmap="viridis", extend="both")
        for (times, points), marker, label in ((model, "o", "model"), (tracked, "x", "tracked")):
            if len(times):
                at = int(np.clip(np.searchsorted(times, t[k]), 0, len(times) - 1))
                if abs(times[at] - t[k]) <= 1.0:
                    axis.plot(points[at, 0] * 1e3, points[at, 1] * 1e3, marker, color="red", ms=8, mfc="none",
                              label=label)
        axis.set_aspect("equal")
        axis.set_title(f"t = {t[k] - start:.1f} s", fontsize=9)
        axis.set_xlabel("x [mm]")
    axes[0][0].set_ylabel("y [mm]")
    if axes[0][0].get_legend_handles_labels()[0]:  # no ball near the first instant: nothing to name
        axes[0][0].legend(fontsize=7, loc="upper right")
    fig.colorbar(image, ax=axes[0].tolist(), label="height [mm]", shrink=0.8)
    return _save(fig, path, tight=False)


def _save(fig, path: Path, tight: bool = True) -> Path:
    import matplotlib.pyplot as plt

    if tight:
        fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
