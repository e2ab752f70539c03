"""The regime map as the positioner's prior: ``rads sweep``'s ``regimes.csv`` read back into candidates.

Each row of the map is a setting (order, amplitude, frequency) and what the ball did under it
headless: its regime and mean velocity.  Settings under which the ball left the surface, and
settings whose regime is not robust (a map with an ``agreement`` column: fewer than
``ROBUST_AGREEMENT`` of the ensemble's runs agree), are left out; the rest become ``Candidate``s
whose prior velocity is the map's mean velocity.  Orders that
fire the rows with the same lags up to a shift (012, 120 and 201 with the 120 deg step) make the
same wave started at another phase: they become one candidate (the first order of the map), its
prior the mean of theirs, so the positioner does not explore one wave three times.  A map is
stored with its scene as ``<scene stem>.regimes.csv`` beside the scene file (``map_beside``), or
given by path.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from rads_model.regimes import ROBUST_AGREEMENT
from rads_model.scene import Scene

from .positioning import Candidate, Setting

REQUIRED = ("order", "amplitude_deg", "frequency_hz", "regime", "mean_vx_mm_s", "mean_vy_mm_s")


class RegimeMapError(ValueError):
    """A regime map that cannot be read; the message names the file, row and column."""


def map_beside(scene_path: Path) -> Path:
    """Where a scene's stored regime map lives: ``<scene stem>.regimes.csv`` beside it."""
    scene_path = Path(scene_path)
    return scene_path.with_name(f"{scene_path.stem}.regimes.csv")


def load_regime_map(path: Path, scene: Scene) -> list[Candidate]:
    """Candidates from a sweep's CSV for ``scene`` (see the module docstring)."""
    from rads_model.sweep import phase_shift

    path = Path(path)
    rows = len(scene.sequence.rows)
    try:
        handle = open(path, newline="")
    except OSError as error:
        raise RegimeMapError(f"{path}: cannot read the regime map: {error.strerror}") from None
    with handle:
        reader = csv.DictReader(handle)
        missing = [c for c in REQUIRED if c not in (reader.fieldnames or ())]
        if missing:
            raise RegimeMapError(f"{path}: not a regime map (rads sweep's regimes.csv): no column {', '.join(missing)}")
        candidates = []
        for line, row in enumerate(reader, start=2):
            order_text = row["order"].strip()
            if not order_text.isdigit() or sorted(map(int, order_text)) != list(range(rows)):
                raise RegimeMapError(f"{path}:{line}: order {order_text!r} is not an order of the scene's {rows} rows")
            try:
                setting = Setting(tuple(map(int, order_text)), float(row["frequency_hz"]), float(row["amplitude_deg"]))
                velocity = (float(row["mean_vx_mm_s"]) * 1e-3, float(row["mean_vy_mm_s"]) * 1e-3)
                agreement = float(row.get("agreement") or 1.0)
            except ValueError as error:
                raise RegimeMapError(f"{path}:{line}: {error}") from None
            if row["regime"] != "leaves" and agreement >= ROBUST_AGREEMENT:
                candidates.append(Candidate(setting, velocity, row["regime"]))
    if not candidates:
        raise RegimeMapError(f"{path}: no robust setting in the map keeps the ball on the surface")
    waves: dict[Setting, list[Candidate]] = {}
    for c in candidates:
        same = next((s for s in waves if (s.frequency_hz, s.amplitude_deg) == (c.setting.frequency_hz,
                     c.setting.amplitude_deg) and phase_shift(scene, c.setting.order, s.order) is not None), None)
        waves.setdefault(same or c.setting, []).append(c)
    return [Candidate(setting, tuple(np.mean([c.prior_velocity for c in group], axis=0)),
                      "/".join(dict.fromkeys(c.regime for c in group)))
            for setting, group in waves.items()]
