"""The simulated bench's run folder: ``summary.json``, the ball's pictures and an animation, from its bag.

``bench_summary`` reads the bag's ball (``/rads/model/ball``), classifies each segment of the run's
program (``rads_control.programs.segment_motions``) and returns the summary; ``write_pictures``
draws ``trajectory.png`` (the ball's path over the skin's height map, one colour per segment),
``ball_xy.png`` (the ball's x and y against time, with each servo row's mean angle) and
``animation.gif`` (the skin and the ball, 5 frames a simulated second).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from rads_control.programs import ProgramFile, segment_motions
from rads_model.ros_support import STATE_TOPIC
from rads_model.scene import Scene

from .bag_tools import joint_series, point_series, surface_series

BALL_TOPIC = "/rads/model/ball"
#: The model's ball samples come at 100 Hz in bursts a surface period (0.1 s) apart: a ball whose
#: samples end more than this before the run's end has left the lattice.
LEFT_GAP_S = 0.15
ANIMATION_FPS = 5


@dataclass(frozen=True)
class BallRun:
    times_s: np.ndarray  # from the run's time 0
    centres_m: np.ndarray  # (n, 3)


def ball_run(bag: Path) -> BallRun:
    times, centres = point_series(bag, BALL_TOPIC)
    return BallRun(times, centres)


def bench_summary(scene: Scene, program: Optional[ProgramFile], ball: BallRun, sim_duration_s: float,
                  wall_s: float, settings: dict) -> dict:
    """The run's summary (``summary.json``): times, real-time factor, the ball's time on the lattice and,
    with a program, its segments."""
    on_lattice, left_at = 0.0, math.nan
    if len(ball.times_s):
        if ball.times_s[-1] < sim_duration_s - LEFT_GAP_S:
            left_at = float(ball.times_s[-1])
        on_lattice = (sim_duration_s if math.isnan(left_at) else left_at) - float(ball.times_s[0])
    summary = {"scene": scene.name, **settings, "sim_duration_s": sim_duration_s, "wall_s": round(wall_s, 3),
               "real_time_factor": round(sim_duration_s / wall_s, 3) if wall_s > 0 else None,
               "ball_on_lattice_s": round(on_lattice, 3), "ball_left_at_s": None if math.isnan(left_at) else left_at,
               "segments": []}
    if program is not None and len(ball.times_s):
        motions = segment_motions(scene, program.program, ball.times_s, ball.centres_m, left_at)
        for motion, map_regime in zip(motions, program.map_regimes):
            summary["segments"].append({**motion.as_dict(), "map_regime": map_regime})
    return summary


def format_summary(summary: dict) -> str:
    lines = [f"simulated {summary['sim_duration_s']:g} s in {summary['wall_s']:.1f} s wall: real-time factor "
             f"{summary['real_time_factor']:.2f}; the ball on the lattice for {summary['ball_on_lattice_s']:.2f} s"
             + ("" if summary["ball_left_at_s"] is None else f" (it left at {summary['ball_left_at_s']:.2f} s)")]
    if summary["segments"]:
        lines.append(f"{'segment':<28} {'from':>6} {'to':>6}  {'regime (map)':<28} {'ball from [mm]':>16} "
                     f"{'to [mm]':>16} {'on lattice':>10}")
    for s in summary["segments"]:
        regime = f"{s['regime']} ({s['map_regime'] or '-'})"
        where = [("-" if xy is None else f"({xy[0]:.1f}, {xy[1]:.1f})") for xy in (s["start_xy_mm"], s["end_xy_mm"])]
        lines.append(f"{s['description']:<28} {s['start_s']:>5.1f}s {s['end_s']:>5.1f}s  {regime:<28} "
                     f"{where[0]:>16} {where[1]:>16} {s['on_lattice_s']:>9.2f}s")
    return "\n".join(lines)


def write_summary(summary: dict, path: Path) -> Path:
    path.write_text(json.dumps(summary, indent=2) + "\n")
    return path


def _segment_spans(summary: dict):
    return [(s["start_s"], s["end_s"], s["description"]) for s in summary["segments"]]


def write_pictures(scene: Scene, bag: Path, out_dir: Path, summary: dict) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ball = ball_run(bag)
    t_surface, clouds = surface_series(bag)
    names, t_state, state = joint_series(bag, STATE_TOPIC)
    rows, cols = scene.lattice.rows, scene.lattice.cols
    x = clouds[:, :, 0].reshape(-1, rows, cols) * 1e3
    y = clouds[:, :, 1].reshape(-1, rows, cols) * 1e3
    z = clouds[:, :, 2].reshape(-1, rows, cols) * 1e3
    spans = _segment_spans(summary) or [(0.0, summary["sim_duration_s"], "run")]
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    paths = []

    # the ball's path over the skin's height map (the time-mean height of each cell)
    fig, axis = plt.subplots(figsize=(8, 6))
    mesh = axis.pcolormesh(x.mean(axis=0), y.mean(axis=0), z.mean(axis=0), shading="nearest", cmap="viridis")
    fig.colorbar(mesh, ax=axis, label="mean skin height over the run [mm]")
    xy = ball.centres_m[:, :2] * 1e3
    for k, (start, end, label) in enumerate(spans):
        inside = (ball.times_s >= start) & (ball.times_s <= end)
        if inside.any():
            axis.plot(xy[inside, 0], xy[inside, 1], color=colours[(k + 1) % len(colours)], lw=1.4,
                      label=f"{start:g}-{end:g} s: {label}")
    if len(xy):
        axis.plot(*xy[0], "o", color="white", mec="black", label="start")
        axis.plot(*xy[-1], "s", color="white", mec="black", label="end")
        axis.legend(fontsize=7, loc="upper right")
    axis.set_aspect("equal")
    axis.set(xlabel="x [mm]", ylabel="y [mm]", title=f"{scene.name}: the ball's path (model, lattice frame)")
    paths.append(_save(fig, out_dir / "trajectory.png"))

    # the ball's x and y against time, with each row's mean servo angle
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True)
    top.plot(ball.times_s, xy[:, 0], label="x")
    top.plot(ball.times_s, xy[:, 1], label="y")
    top.set(ylabel="ball centre [mm]", title="the ball (model) and the servo rows")
    for k, row in enumerate(scene.sequence.rows if scene.sequence is not None else ()):
        index = [names.index(name) for name in row if name in names]
        bottom.plot(t_state, np.degrees(state[:, index].mean(axis=1)), label=f"row {k}")
    bottom.set(xlabel="simulated time [s]", ylabel="servo angle, row mean [deg]")
    for axis in (top, bottom):
        for start, _, _ in spans[1:]:
            axis.axvline(start, color="grey", lw=0.8, ls=":")
        if axis.get_legend_handles_labels()[0]:
            axis.legend(fontsize=7, loc="upper right")
    paths.append(_save(fig, out_dir / "ball_xy.png"))
    paths.append(_animate(scene, out_dir / "animation.gif", t_surface, x, y, z, ball, spans))
    return paths


def _animate(scene: Scene, path: Path, t_surface, x, y, z, ball: BallRun, spans) -> Path:
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter

    frames = np.arange(0.0, t_surface[-1] + 1e-9, 1.0 / ANIMATION_FPS)
    low, high = float(z.min()), float(z.max())
    if math.isclose(low, high):
        low, high = low - 1.0, high + 1.0
    fig, axis = plt.subplots(figsize=(6.4, 4.8))
    mesh = axis.pcolormesh(x[0], y[0], z[0], shading="nearest", cmap="viridis", vmin=low, vmax=high)
    fig.colorbar(mesh, ax=axis, label="skin height [mm]")
    (marker,) = axis.plot([], [], "o", color="orangered", mec="black", ms=12)
    (trail,) = axis.plot([], [], "-", color="orangered", lw=1)
    axis.set_aspect("equal")
    axis.set(xlim=(x.min() - 20, x.max() + 20), ylim=(y.min() - 20, y.max() + 20), xlabel="x [mm]", ylabel="y [mm]")
    title = axis.set_title("")

    def draw(t):
        k = int(np.clip(np.searchsorted(t_surface, t + 1e-9) - 1, 0, len(t_surface) - 1))
        mesh.set_array(z[k].ravel())
        seen = ball.times_s <= t + 1e-9
        if seen.any():
            marker.set_data([ball.centres_m[seen][-1, 0] * 1e3], [ball.centres_m[seen][-1, 1] * 1e3])
            trail.set_data(ball.centres_m[seen, 0] * 1e3, ball.centres_m[seen, 1] * 1e3)
        label = next((text for start, end, text in spans if start <= t < end), spans[-1][2])
        title.set_text(f"{scene.name}  t = {t:4.1f} s  {label}")
        return mesh, marker, trail, title

    FuncAnimation(fig, draw, frames=frames, blit=False).save(path, writer=PillowWriter(fps=ANIMATION_FPS), dpi=80)
    plt.close(fig)
    return path


def _save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
