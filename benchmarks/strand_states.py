#!/usr/bin/env python3
"""The strand's stable states: how many the model holds, and what finding more of them buys.

Run: ``.venv/bin/python benchmarks/strand_states.py [--random-starts N]`` (about half a minute;
on demand, not a test).

The strand's never-fitted states of ``data/lock_strand/markerxyz_public.csv`` with
``params/mechanics_v1.yaml``, scored as ``rads validate --strand`` scores them (height RMS of
the nearest predicted state; "top": the lowest-energy state), for several ways of searching the
model's equilibria:

- ``bumps``: the product's ten starts (a bump at five positions, two widths);
- ``bumps, lowest 3``: the same, the three lowest in energy (``--max-states 3``);
- ``bumps, perturbation-stable``: the same, less every state that a small random push
  (``PUSH_RAD`` per segment, ``PUSHES`` tries) sends to a distinct state of lower energy;
- ``buckling modes``: three starts, the first buckling mode and its mixtures with the second
  (an arch leaning left, centred, leaning right: the shapes of the three unlocked states);
- ``random``: N smooth random starts (the first three buckling modes, random amplitudes): how
  many equilibria the landscape holds.

"Spread" is the median over states of the energy gap between the lowest two predicted states,
relative to the lowest: how far apart in energy the model's states are.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import print_table  # noqa: E402

from rads_model.joint_fit import fitted_names, strand_bench  # noqa: E402
from rads_model.mechanics import load_mechanics  # noqa: E402
from rads_model.profile_solver import DISTINCT_MM, ChainShape, SolverError, segment_count  # noqa: E402
from rads_model.row_model import score  # noqa: E402
from rads_model.strand_model import stable_states  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
TABLE = ROOT / "data" / "lock_strand" / "markerxyz_public.csv"
PUSH_RAD, PUSHES = 0.01, 4


def mode_slopes(amplitudes: np.ndarray, segments: int) -> np.ndarray:
    """Angles of ``segments`` segments of a height profile sum_m a_m sin((m+1) pi s), the arch's rise 0.3
    of the span."""
    edges = np.linspace(0, 1, segments + 1)
    middle = (edges[:-1] + edges[1:]) / 2
    slope = sum(a * (m + 1) * np.pi * np.cos((m + 1) * np.pi * middle) for m, a in enumerate(amplitudes))
    return np.arctan(0.3 * slope / abs(amplitudes[0]))


def random_starts(count: int, segments: int) -> list[np.ndarray]:
    rng = np.random.default_rng(1)
    starts = []
    for _ in range(count):
        amplitudes = rng.normal(0, 1, 3) * (1.0, 0.5, 0.3)
        amplitudes[0] = abs(amplitudes[0]) + 0.3  # an arch up, as every measured state
        starts.append(mode_slopes(amplitudes, segments))
    return starts


def states_from(parameters, crowns, markers, starts) -> list[ChainShape]:
    """The distinct equilibria from these starts, lowest energy first (none if every start fails)."""
    try:
        return stable_states(parameters, crowns, markers, starts=starts)
    except SolverError:
        return []


def perturbation_stable(parameters, crowns, markers, states: list[ChainShape], rng) -> list[ChainShape]:
    kept = []
    for state in states:
        pushed = states_from(parameters, crowns, markers,
                             [state.angles_rad + rng.normal(0, PUSH_RAD, len(state.angles_rad)) for _ in range(PUSHES)])
        if not any(p.energy < state.energy and np.abs(p.y_mm - state.y_mm).max() > DISTINCT_MM for p in pushed):
            kept.append(state)
    return kept


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--random-starts", type=int, default=40, metavar="N",
                        help="smooth random starts of the 'random' search (default 40)")
    args = parser.parse_args()
    if args.random_starts < 1:
        parser.error(f"--random-starts: at least 1, got {args.random_starts}")
    mechanics = load_mechanics()
    bench = strand_bench(TABLE)
    fit = fitted_names(mechanics, bench)
    bench = bench.measured(fit)
    flat = bench.flat_pitch_mm(fit, mechanics)
    held_out = [n for n in sorted(bench.profiles) if n not in fit]
    segments = segment_count(bench.cells, mechanics.hinges, pinned_ends=2)  # the strand's ends are free
    searches = {"bumps": None, "bumps, lowest 3": None, "bumps, perturbation-stable": None,
                "buckling modes": [mode_slopes(np.array([1.0, c]), segments) for c in (-0.5, 0.0, 0.5)],
                f"random ({args.random_starts})": random_starts(args.random_starts, segments)}
    results: dict[str, list[tuple[float, float, int, float]]] = {label: [] for label in searches}
    rng = np.random.default_rng(0)
    for index, name in enumerate(held_out, 1):
        print(f"\r{index}/{len(held_out)} {name}".ljust(40), end="", file=sys.stderr, flush=True)
        parameters, profile, crowns = bench.view(mechanics, name, flat), bench.profiles[name], bench.locks[name]
        markers = np.column_stack([profile.along_mm, profile.height_mm])
        product = stable_states(parameters, crowns, markers)
        for label, starts in searches.items():
            if label == "bumps":
                states = product
            elif label == "bumps, lowest 3":
                states = product[:3]
            elif label == "bumps, perturbation-stable":
                states = perturbation_stable(parameters, crowns, markers, product, rng)
            else:
                states = states_from(parameters, crowns, markers, starts)
            if not states:
                raise SystemExit(f"{name}: the search '{label}' found no equilibrium")
            errors = [score(name, profile, s.heights_at(profile.along_mm)).rms_mm for s in states]
            spread = (states[1].energy - states[0].energy) / states[0].energy if len(states) > 1 else float("nan")
            results[label].append((min(errors), errors[0], len(states), spread))
    print(file=sys.stderr)
    rows = []
    for label, values in results.items():
        nearest, top, count, spread = (np.array(column) for column in zip(*values))
        rows.append([label, f"{count.mean():.1f}", f"{nearest.mean():.2f}",
                     f"{int((nearest <= 5).sum())}/{len(nearest)}",
                     f"{nearest.max():.2f}", f"{top.mean():.2f}", f"{100 * np.nanmedian(spread):.1f} %"])
    print(f"strand: {len(held_out)} never-fitted states, {TABLE.relative_to(ROOT)}, params/mechanics_v1.yaml")
    print_table(["search", "states/pattern", "nearest mm", "<= 5 mm", "worst nearest mm", "top mm", "spread"], rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
