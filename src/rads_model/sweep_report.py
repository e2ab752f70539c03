"""What a regime sweep writes: a CSV row per setting, a heat map (order x frequency, a panel per
amplitude), a markdown summary (each order's frequency bands per regime), and a text map for the
terminal."""

from __future__ import annotations

import csv
import math
from collections import Counter
from pathlib import Path
from typing import Sequence

import numpy as np

from .regimes import REGIME_LABELS, REGIMES, ROBUST_AGREEMENT
from .sweep import SettingResult

COLUMNS = ("order", "amplitude_deg", "frequency_hz", "regime", "mean_vx_mm_s", "mean_vy_mm_s", "displacement_x_mm",
           "displacement_y_mm", "along_wave_mm", "oscillation_amplitude_mm", "where_x_mm", "where_y_mm", "left_at_s",
           "rate_limited", "infeasible_steps", "flights", "net_periods", "closure_mm", "cycle_periods", "agreement",
           "nominal_regime", "half_step_regime")
#: One letter per regime for the text map.
LETTERS = {"follows": "F", "back_and_forth": "B", "static": "S", "rolls_back": "R", "leaves": "L"}
COLOURS = {"follows": "#2ca02c", "back_and_forth": "#1f77b4", "static": "#bbbbbb", "rolls_back": "#d62728",
           "leaves": "#ff7f0e"}


def record(r: SettingResult) -> dict:
    """One setting as a row of ``COLUMNS``: numbers (mm, s), None where there is none (not left)."""

    def mm(value: float):
        return None if math.isnan(value) else round(value * 1e3, 3)

    return dict(zip(COLUMNS, (r.order_text, r.amplitude_deg, r.frequency_hz, r.regime, mm(r.mean_velocity[0]),
                              mm(r.mean_velocity[1]), mm(r.displacement[0]), mm(r.displacement[1]),
                              mm(r.along_wave), mm(r.amplitude), mm(r.where[0]), mm(r.where[1]),
                              None if math.isnan(r.left_at) else round(r.left_at, 3), int(r.rate_limited),
                              r.infeasible_steps, r.flights, r.net_periods, round(r.closure_mm, 4),
                              r.cycle_periods, round(r.agreement, 3), r.nominal_regime, r.half_step_regime)))


def write_csv(results: Sequence[SettingResult], path: Path) -> Path:
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(COLUMNS)
        for r in results:
            writer.writerow(["" if v is None else f"{v:g}" if isinstance(v, float) else v
                             for v in record(r).values()])
    return path


def _grid(results: Sequence[SettingResult]):
    orders = list(dict.fromkeys(r.order_text for r in results))
    frequencies = sorted({r.frequency_hz for r in results})
    amplitudes = sorted({r.amplitude_deg for r in results})
    return orders, frequencies, amplitudes


def text_map(results: Sequence[SettingResult]) -> str:
    """One block per amplitude: a row per order, a letter per frequency (F follows, B back and
    forth, S static, R rolls back, L leaves; lower case where the regime is not robust)."""
    orders, frequencies, amplitudes = _grid(results)
    lookup = {(r.order_text, r.amplitude_deg, r.frequency_hz): LETTERS[r.regime] if r.robust else
              LETTERS[r.regime].lower() for r in results}
    lines = ["regimes: " + ", ".join(f"{LETTERS[k]} {REGIME_LABELS[k]}" for k in REGIMES)
             + f" (lower case: fewer than {ROBUST_AGREEMENT:.0%} of the ensemble agree)"]
    for amplitude in amplitudes:
        lines.append(f"amplitude {amplitude:g} deg, frequencies {frequencies[0]:g}..{frequencies[-1]:g} Hz:")
        for order in orders:
            row = "".join(lookup.get((order, amplitude, f), ".") for f in frequencies)
            lines.append(f"  {order:>6s}  {row}")
        counts = Counter(r.regime for r in results if r.amplitude_deg == amplitude)
        lines.append("          " + ", ".join(f"{REGIME_LABELS[k]} {counts[k]}" for k in REGIMES if counts[k]))
    robust = sum(r.robust for r in results)
    lines.append(f"robust: {robust} of {len(results)} settings ({robust / len(results):.0%})")
    return "\n".join(lines)


def frequency_bands(frequencies: Sequence[float], grid: Sequence[float]) -> str:
    """Frequencies as runs of neighbours on the sweep's frequency grid: '0.1-0.4, 1.2, 2-2.3' (Hz)."""
    position = {f: k for k, f in enumerate(sorted(grid))}
    runs: list[list[float]] = []
    for f in sorted(frequencies):
        if runs and position[f] == position[runs[-1][-1]] + 1:
            runs[-1].append(f)
        else:
            runs.append([f])
    return ", ".join(f"{r[0]:g}" if len(r) == 1 else f"{r[0]:g}-{r[-1]:g}" for r in runs)


def summary(results: Sequence[SettingResult]) -> str:
    """Markdown: per amplitude, a row per order with its frequency bands (Hz) in each regime among
    the robust settings, where the static balls rest (the range of their equilibria, mm), and the
    settings that are not robust."""
    orders, frequencies, amplitudes = _grid(results)
    robust = sum(r.robust for r in results)
    lines = [f"{robust} of {len(results)} settings ({robust / len(results):.0%}) are robust: at least "
             f"{ROBUST_AGREEMENT:.0%} of their ensemble's runs agree on the regime.", ""]
    for amplitude in amplitudes:
        lines += [f"Amplitude {amplitude:g} deg (robust settings; frequencies in Hz; static: where the ball rests, "
                  "x, y in mm)", "",
                  "| order | " + " | ".join(REGIME_LABELS[k] for k in REGIMES) + " | not robust |",
                  "|---|" + "---|" * (len(REGIMES) + 1)]
        for order in orders:
            here = [r for r in results if r.amplitude_deg == amplitude and r.order_text == order]
            cells = []
            for regime in REGIMES:
                chosen = [r for r in here if r.regime == regime and r.robust]
                cell = frequency_bands([r.frequency_hz for r in chosen], frequencies) if chosen else "-"
                if regime == "static" and chosen:
                    where = np.array([r.where for r in chosen]) * 1e3
                    low, high = where.min(axis=0), where.max(axis=0)
                    cell += f" (at {low[0]:.0f}..{high[0]:.0f}, {low[1]:.0f}..{high[1]:.0f})"
                cells.append(cell)
            shaky = [r.frequency_hz for r in here if not r.robust]
            cells.append(frequency_bands(shaky, frequencies) if shaky else "-")
            lines.append(f"| {order} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def plot_map(results: Sequence[SettingResult], path: Path, title: str) -> Path:
    """Heat map of regimes: orders down, frequencies across, one panel per amplitude; a cell's colour
    fades with its ensemble's agreement, and settings that are not robust are hatched."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import to_rgb
    from matplotlib.patches import Patch, Rectangle

    orders, frequencies, amplitudes = _grid(results)
    lookup = {(r.order_text, r.amplitude_deg, r.frequency_hz): r for r in results}
    fig, axes = plt.subplots(len(amplitudes), 1, figsize=(max(6.0, 0.16 * len(frequencies) + 2),
                                                           1.0 + 0.45 * len(orders) * len(amplitudes) + 0.6),
                             squeeze=False)
    edges = _edges(frequencies)
    lowest = 1.0 / len(REGIMES)  # the least agreement a majority can have
    for ax, amplitude in zip(axes[:, 0], amplitudes):
        for i, order in enumerate(orders):
            for j, f in enumerate(frequencies):
                r = lookup.get((order, amplitude, f))
                if r is None:
                    continue
                weight = 0.25 + 0.75 * (r.agreement - lowest) / (1 - lowest)
                colour = 1 - weight * (1 - np.array(to_rgb(COLOURS[r.regime])))
                ax.add_patch(Rectangle((edges[j], i), edges[j + 1] - edges[j], 1, facecolor=colour,
                                       hatch=None if r.robust else "///", edgecolor="#555555", linewidth=0))
        ax.set_xlim(edges[0], edges[-1])
        ax.set_ylim(0, len(orders))
        ax.set_yticks(np.arange(len(orders)) + 0.5, orders)
        ax.set_ylabel("order")
        ax.set_title(f"amplitude {amplitude:g} deg", fontsize=10)
    axes[-1, 0].set_xlabel("frequency [Hz]")
    handles = [Patch(color=COLOURS[k], label=REGIME_LABELS[k]) for k in REGIMES]
    handles.append(Patch(facecolor="white", edgecolor="#555555", hatch="///",
                         label=f"agreement < {ROBUST_AGREEMENT:g} (paler: less agreement)"))
    fig.legend(handles=handles, loc="lower center", ncol=3, fontsize=8, frameon=False)
    fig.suptitle(title, fontsize=11)
    fig.tight_layout(rect=(0, 0.09, 1, 1))
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _edges(values: list[float]) -> np.ndarray:
    values = np.asarray(values, dtype=float)
    if len(values) == 1:
        return np.array([values[0] - 0.5, values[0] + 0.5])
    middle = (values[1:] + values[:-1]) / 2
    return np.concatenate([[2 * values[0] - middle[0]], middle, [2 * values[-1] - middle[-1]]])
