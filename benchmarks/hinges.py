#!/usr/bin/env python3
"""Where rows and strands bend: the joint fit under each of the chain's discretizations.

Run: ``.venv/bin/python benchmarks/hinges.py [--leave-out [--jobs N]] [--hinges LIST]`` (on 2
cores about 10 minutes; with ``--leave-out --jobs 2`` about 40; on demand, not a test).

The row and strand views solve a chain of cells (``profile_solver.solve_cells``) that bends at
the cells' centres, at the joints between rigid cells (the lattice net's discretization) or at
both, each cell's bend shared between its centre (``centre_share``) and its joint.  For each, the
one parameter set is fitted as ``params/mechanics_v1.yaml`` was (the same benches, fitting captures
and grid; ``FIT_START`` with that ``hinges`` and share), and the table gives
the fitted constants, each bench's cost on its fitting captures (mean height RMS at the
markers; a strand state: its nearest predicted state), the strand's never-fitted states
(nearest predicted state, states per pattern) and, with ``--leave-out``, the row captures
each held out of a refit (mean RMS, worst max).  Choosing among them by the held-out columns
would select on the held-out data; the fit's own cost is the column to choose by.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import shlex
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import print_table  # noqa: E402

from rads.cli import build_parser  # noqa: E402
from rads.mechanics_commands import _benches, _fit_names  # noqa: E402
from rads_model.joint_fit import FIT_START, GRID, fit_mechanics, leave_one_capture_out  # noqa: E402
from rads_model.profile_solver import HINGES  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
PARAMETERS = ROOT / "params" / "mechanics_v1.yaml"
#: The discretizations fitted by default: HINGES, bending at both with four centre shares.
DISCRETIZATIONS = "centres,joints,both:0.5,both:0.75,both:0.9,both:0.95"


def discretization(text: str) -> dict:
    """``hinges`` or ``both:SHARE`` as ``MechanicsParameters`` fields; ValueError naming what is wrong."""
    hinges, _, share = text.partition(":")
    if hinges not in HINGES or (share and hinges != "both"):
        raise ValueError(f"{text!r}: expected one of {', '.join(HINGES)}, or both:SHARE")
    fields = {"hinges": hinges}
    if share:
        fields["centre_share"] = float(share)
        if not 0 < fields["centre_share"] < 1:
            raise ValueError(f"{text!r}: the centre's share must lie in (0, 1)")
    return fields


def header_fit():
    """The benches and fitting captures of the fit command on line 2 of the parameter file, read by
    ``rads fit-mechanics``'s own parser (its paths taken from the project's root)."""
    command = shlex.split(PARAMETERS.read_text().splitlines()[1].removeprefix("# "))
    args = build_parser().parse_args(command[1:])
    args.captures = [str(ROOT / d) for d in args.captures or []]
    args.strand = str(ROOT / args.strand) if args.strand else None
    benches = _benches(args)
    return benches, _fit_names(args, benches)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--leave-out", action="store_true", help="also refit leaving out each row capture")
    parser.add_argument("--jobs", type=int, default=1, metavar="N",
                        help="--leave-out: refit N held-out folds at once, one process each (default 1)")
    parser.add_argument("--hinges", default=DISCRETIZATIONS,
                        help=f"discretizations to fit, comma-separated: {', '.join(HINGES)} or both:SHARE (the "
                             f"centre's share of each cell's bend; default {DISCRETIZATIONS})")
    args = parser.parse_args()
    try:
        chosen = [(text, discretization(text)) for text in args.hinges.split(",")]
    except ValueError as error:
        parser.error(f"--hinges: {error}")
    if args.jobs < 1:
        parser.error(f"--jobs: at least 1, got {args.jobs}")
    benches, fit = header_fit()
    strand = next(b for b in benches if b.kind == "strand")
    held = [(b.name, n) for b in benches if b.kind == "row" for n in fit.get(b.name, [])]
    rows = []
    for hinges, fields in chosen:
        print(f"fitting with hinges at {hinges} ...", file=sys.stderr, flush=True)
        start = dataclasses.replace(FIT_START, **fields)
        mechanics, cost = fit_mechanics(benches, fit, GRID, start)
        costs = []
        for bench in benches:
            names = fit.get(bench.name, [])
            report = bench.score(mechanics, names, names)
            costs.append(f"{np.mean([r['model']['rms_mm'] for r in report.rows]):.2f}")
        unseen = [n for n in sorted(strand.profiles) if n not in fit.get(strand.name, [])]
        report = strand.score(mechanics, unseen, [], flat_from=fit.get(strand.name, []))
        nearest = [r["model"]["rms_mm"] for r in report.rows]
        states = [r["model"]["states"] for r in report.rows]
        held_out = "-"
        if args.leave_out:
            folds = [fold.rows[0]["model"] for _label, _p, fold in leave_one_capture_out(benches, fit, held, GRID,
                                                                                       start, jobs=args.jobs)]
            held_out = (f"{np.mean([f['rms_mm'] for f in folds]):.2f} / "
                        f"{np.max([f['max_mm'] for f in folds]):.2f}")
        rows.append([hinges, f"{mechanics.pitch_gain_mm_per_deg:.4f}", f"{mechanics.dead_band_deg:g}",
                     f"{mechanics.gravity_per_mm:.3g}", f"{mechanics.clamp_start_deg:.1f}",
                     f"{mechanics.marker_offset_mm:.2f}", *costs, f"{cost:.2f}",
                     f"{np.mean(nearest):.2f} ({sum(n <= 5 for n in nearest)}/{len(nearest)})",
                     f"{np.mean(states):.1f}", held_out])
    print(f"joint fit as {PARAMETERS.relative_to(ROOT)} (its header's benches and captures), per discretization")
    print_table(["hinges", "gain mm/deg", "band deg", "gravity 1/mm", "clamp deg", "offset mm",
                 *(f"{b.name} fit mm" for b in benches), "cost mm", "strand unseen mm (<= 5)", "states/pattern",
                 "rows held out mean / max mm"], rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
