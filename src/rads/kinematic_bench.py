"""A short simulated bench run of the kinematic model alone (no ROS).

The scene's expanding servos are grouped in rows by their lattice row and
driven with a travelling sine wave; the model's prediction is sampled at a
fixed rate.  Prints the final cell angles and die-off, writes a PNG heat map.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rads_model.lattice_model import LatticeModel
from rads_model.report import grid_table, pinned_marks, write_heatmap
from rads_model.scene import Scene


@dataclass(frozen=True)
class WaveRun:
    duration_s: float = 4.0
    rate_hz: float = 50.0
    frequency_hz: float = 0.5
    amplitude_deg: float = 18.0
    phase_step_deg: float = 120.0

    def __post_init__(self):
        for name in ("duration_s", "rate_hz", "frequency_hz"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value}")
        if not (math.isfinite(self.amplitude_deg) and self.amplitude_deg >= 0):
            raise ValueError(f"amplitude_deg must be >= 0, got {self.amplitude_deg}")


def servo_rows(model: LatticeModel) -> list[list[int]]:
    """Indices of the model's servos grouped by lattice row, rows in ascending order."""
    rows: dict[int, list[int]] = {}
    for index, servo in enumerate(model.servos):
        rows.setdefault(servo.cell[0], []).append(index)
    return [rows[r] for r in sorted(rows)]


def run_wave(scene: Scene, run: WaveRun, out_dir: Path, stream=sys.stdout) -> dict:
    """Drive a travelling wave through the model; return figures of the run."""
    model = LatticeModel(scene)
    if not model.servos:
        raise ValueError(f"scene {scene.name!r} has no expanding servos to drive")
    centre = np.degrees(model.servo_targets_rad)
    phase = np.zeros(len(model.servos))
    for order, members in enumerate(servo_rows(model)):
        phase[members] = math.radians(run.phase_step_deg) * order
    lows, highs = np.array([scene.expanding_limits_deg(a) for a in model.servos]).T
    steps = max(1, int(round(run.duration_s * run.rate_hz)))
    low = high = model.cell_angles_rad.copy()
    for step in range(1, steps + 1):
        t = step / run.rate_hz
        wave = centre + run.amplitude_deg * np.sin(2 * math.pi * run.frequency_hz * t - phase)
        state = model.command(dict(zip(model.servo_names, np.radians(np.clip(wave, lows, highs)))))
        low, high = np.minimum(low, state), np.maximum(high, state)
        if step % max(1, steps // 4) == 0:
            print(f"[bench] t = {t:5.2f} s  step {step}/{steps}", file=stream, flush=True)
    final_deg = np.degrees(model.cell_angles_rad)
    travel_deg = np.degrees(high - low)
    png = write_heatmap(out_dir / "cell_angles.png",
                        [("final cell angles [deg]", final_deg, True), ("angle travel over the run [deg]", travel_deg, False)],
                        model, f"{scene.name}: travelling wave {run.frequency_hz} Hz, +/-{run.amplitude_deg} deg")
    print(f"\nPredicted cell angles [deg] at t = {steps / run.rate_hz:.2f} s (* servo, L lock):", file=stream)
    print(grid_table(final_deg, pinned_marks(model)), file=stream)
    moved = int(np.count_nonzero(travel_deg > 1e-9))
    print(f"\nneighbour tolerance dphi = {math.degrees(model.operator.tolerance_rad):.3f} deg, "
          f"die-off distance = {model.operator.die_off_cells:g} cells, "
          f"cells moved by the wave: {moved}/{scene.lattice.cell_count}", file=stream)
    print(f"heat map: {png}", file=stream)
    return {"png": png, "final_deg": final_deg, "travel_deg": travel_deg, "cells_moved": moved}
