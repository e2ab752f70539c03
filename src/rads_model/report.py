"""Human-readable and machine-readable views of a lattice state (ROS-free)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .lattice_model import LatticeModel


def grid_table(values: np.ndarray, marks: dict[tuple[int, int], str] | None = None) -> str:
    """Grid of values (one decimal: deg, mm) with row/column headers; ``marks`` suffix cells (servo "*")."""
    marks = marks or {}
    rows, cols = values.shape
    header = "row\\col " + "".join(f"{c:>7d}" for c in range(cols))
    lines = [header]
    for r in range(rows):
        cells = "".join(f"{values[r, c]:>6.1f}{marks.get((r, c), ' ')}" for c in range(cols))
        lines.append(f"{r:>7d} {cells}")
    return "\n".join(lines)


def pinned_marks(model: LatticeModel) -> dict[tuple[int, int], str]:
    """'*' on servo cells, 'L' on locked cells."""
    marks = {a.cell: "*" for a in model.servos}
    marks.update({lock.cell: "L" for lock in model.scene.locks})
    return marks


def state_summary(model: LatticeModel) -> dict:
    """JSON-ready summary of the model's current prediction (degrees at this edge)."""
    scene = model.scene
    return {
        "scene": scene.name,
        "rows": scene.lattice.rows,
        "cols": scene.lattice.cols,
        "units": {"angles": "deg", "dilation": "1"},
        "tolerance_deg": float(np.degrees(model.operator.tolerance_rad)),
        "die_off_cells": _json_number(model.operator.die_off_cells),
        "servo_targets_deg": {n: float(np.degrees(v)) for n, v in zip(model.servo_names, model.servo_targets_rad)},
        "cell_angles_deg": np.degrees(model.cell_angles_rad).round(6).tolist(),
        "dilation": np.round(model.dilation(), 6).tolist(),
    }


def _json_number(value: float):
    return None if not np.isfinite(value) else int(value)


def write_heatmap(path: Path, frames_deg: list[tuple[str, np.ndarray, bool]], model: LatticeModel,
                  title: str) -> Path:
    """PNG heat map of angle fields (deg) side by side, servo/lock cells marked.

    Each frame is (label, field, on_angle_scale): True colours it on the cell
    angle limits, False on the field's own range (for differences).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scene = model.scene
    fig, axes = plt.subplots(1, len(frames_deg), figsize=(4.2 * len(frames_deg), 3.6), squeeze=False)
    for axis, (label, field, on_angle_scale) in zip(axes[0], frames_deg):
        limits = (scene.cell.angle_min_deg, scene.cell.angle_max_deg) if on_angle_scale else (None, None)
        image = axis.imshow(field, origin="lower", cmap="viridis", vmin=limits[0], vmax=limits[1])
        for (r, c), mark in pinned_marks(model).items():
            axis.text(c, r, mark, ha="center", va="center", color="white", fontsize=9, fontweight="bold")
        axis.set_title(label, fontsize=9)
        axis.set_xlabel("column (x)")
        axis.set_ylabel("row (y)")
        fig.colorbar(image, ax=axis, label="cell angle [deg]", shrink=0.85)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
