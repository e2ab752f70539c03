"""The ``rads`` commands of the mechanics: fit-mechanics, validate, design."""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

from rads_model.scene import load_scene

from .cli_common import DEFAULT_PARAMETERS, UsageError
from .progress import progress_bar, step


def _benches(args):
    """The row folders of --captures and the strand table of --strand as benches."""
    from rads_model.joint_fit import row_bench, strand_bench

    benches = []
    for directory in args.captures or []:
        if not Path(directory).is_dir():
            raise UsageError(f"{directory}: not a folder of captures")
        benches.append(row_bench(directory))
    if args.strand:
        benches.append(strand_bench(args.strand))
    names = [b.name for b in benches]
    if len(set(names)) != len(names):
        raise UsageError(f"benches must have distinct names, got {', '.join(names)}")
    return benches


def _fit_names(args, benches) -> dict:
    """--fit BENCH/NAME... as bench name -> capture names."""
    fit: dict = {}
    known = {b.name: b for b in benches}
    for item in args.fit:
        bench, _, name = item.partition("/")
        if bench not in known or name not in known[bench].profiles:
            raise UsageError(f"--fit {item}: no capture {name!r} in a bench named {bench!r} "
                             f"(benches: {', '.join(known)})")
        fit.setdefault(bench, []).append(name)
    return fit


def _summary_line(label: str, report) -> str:
    summary = report.summary()
    model, paper, mean = summary["model"], summary["paper_baseline"], summary["mean_baseline"]
    text = f"{label:<44} {model['mean_rms_mm']:7.2f} {model['worst_max_mm']:7.2f} | paper {paper['mean_rms_mm']:6.2f}"
    text += f" | mean {mean['mean_rms_mm']:6.2f}" if mean else " | mean      -"
    states = [r["model"] for r in report.rows if "states" in r["model"] and not r["in_fit"]]
    if states:
        text += (f" | {np.mean([s['states'] for s in states]):.1f} states, top-ranked "
                 f"{np.mean([s['top_state_rms_mm'] for s in states]):.2f}")
    return text


def _fitted_with(parameters) -> str:
    """The constants a fold was fitted with: how far they move from fold to fold shows how firm they are."""
    return (f" | fitted gain {parameters.pitch_gain_mm_per_deg:.3f}, band {parameters.dead_band_deg:g}, offset "
            f"{parameters.marker_offset_mm:.1f}, clamp {parameters.clamp_start_deg:.1f}")


def cmd_fit_mechanics(args) -> int:
    from rads_model.joint_fit import (FIT_START, GRID, SMALL_GRID, fit_mechanics, grid_points, leave_one_bench_out,
                                      leave_one_capture_out, paired_marker_offset_mm)
    from rads_model.mechanics import save_mechanics

    benches = _benches(args)
    fit = _fit_names(args, benches)
    grid = SMALL_GRID if args.grid == "small" else GRID
    if args.marker_offset_mm is not None:
        if not 0 <= args.marker_offset_mm < 100:
            raise UsageError(f"--marker-offset-mm: must be a height in [0, 100) mm, got {args.marker_offset_mm}")
        grid = dict(grid, marker_offset_mm=(args.marker_offset_mm,))
    if args.centre_share is not None and args.hinges != "both":
        raise UsageError("--centre-share: only with --hinges both (a cell bends at one hinge otherwise)")
    share = FIT_START.centre_share if args.centre_share is None else args.centre_share
    if not 0 < share < 1:
        raise UsageError(f"--centre-share: must lie in (0, 1), got {share}")
    start = dataclasses.replace(FIT_START, hinges=args.hinges, centre_share=share)
    if args.jobs < 1:
        raise UsageError(f"--jobs: must be >= 1, got {args.jobs}")
    lines = []
    by_name = {b.name: b for b in benches}
    held = [(b, n) for b, names in fit.items() for n in names if by_name[b].kind == "row"]
    fits = 1 + (len(fit) + len(held) if args.leave_out else 0)
    bar = progress_bar(fits * grid_points(grid), desc="[fit-mechanics]", unit="point")
    progress = step(bar)

    def report(line: str) -> None:
        bar.write(line, file=sys.stdout)  # above the bar
        sys.stdout.flush()
        lines.append(line)

    if args.leave_out:
        report("held out (fitted without it)                 rms mm  max mm | baselines (mean rms mm)")
        for bench_name, parameters, fold in leave_one_bench_out(benches, fit, grid, start, progress, args.jobs):
            report(_summary_line(f"bench {bench_name}", fold) + _fitted_with(parameters))
        scores = []
        for label, parameters, fold in leave_one_capture_out(benches, fit, held, grid, start, progress, args.jobs):
            row = fold.rows[0]
            scores.append(row["model"])
            mean = f"{row['mean']['rms_mm']:6.2f}" if row["mean"] else f"{'-':>6}"
            report(f"capture {label:<36} {row['model']['rms_mm']:7.2f} {row['model']['max_mm']:7.2f} | paper "
                   f"{row['paper']['rms_mm']:6.2f} | mean {mean}" + _fitted_with(parameters))
        if scores:
            report(f"leave-one-capture-out over {len(scores)} row captures: mean RMS "
                   f"{np.mean([s['rms_mm'] for s in scores]):.2f} mm, worst max "
                   f"{np.max([s['max_mm'] for s in scores]):.2f} mm")
    bar.write(f"fitting on {sum(map(len, fit.values()))} captures of {len(fit)} benches ...", file=sys.stderr)
    parameters, cost = fit_mechanics(benches, fit, grid, start, progress)
    bar.close()
    for bench in benches:
        names = fit.get(bench.name, [])
        if names:
            report(_summary_line(f"fit {bench.name} ({len(names)} captures)",
                                 bench.score(parameters, names, [], flat_from=names)))
    how = "held" if args.marker_offset_mm is not None else "fitted"
    measured = []  # benches whose captures pair up measure their own markers' offset
    for bench in benches:
        own = bench.measured(fit.get(bench.name, []))
        if own is not bench:
            measured.append(f"{bench.name} {own.marker_offset_mm:.2f} mm (fitting captures; "
                            f"{paired_marker_offset_mm([bench]):.2f} mm on all)")
    report(f"marker offset {parameters.marker_offset_mm:g} mm {how}"
           + (" (the other benches); measured on the marker spacings of captures with the same locks: "
              + ", ".join(measured) if measured else ""))
    provenance = sorted({str(Path(d) / "captures.yaml") for d in args.captures or []}
                        | ({str(Path(args.strand).parent / "captures.yaml")} if args.strand else set()))
    command = ("rads fit-mechanics" + "".join(f" --captures {d}" for d in args.captures or [])
               + (f" --strand {args.strand}" if args.strand else "") + f" --fit {' '.join(args.fit)}"
               + (f" --grid {args.grid}" if args.grid != "full" else "")
               + (f" --marker-offset-mm {args.marker_offset_mm:g}" if args.marker_offset_mm is not None else "")
               + (f" --hinges {args.hinges}" if args.hinges != "centres" else "")
               + (f" --centre-share {args.centre_share:g}" if args.centre_share is not None else "")
               + (" --leave-out" if args.leave_out else "")
               + f" --out {args.out}")
    header = "\n".join([
        "The one mechanics model's parameters (rads_model.mechanics), fitted by:", command,
        "Data: the RADs authors' public captures (TransformativeRoboticsLab/Auxetic-Backlash-Model), described by "
        + ", ".join(provenance) + ".",
        f"Grid {grid}; cost (mean over benches of the fitting captures' mean height RMS) {cost:.2f} mm.", *lines])
    save_mechanics(parameters, args.out, header)
    print(f"wrote {args.out}: pitch gain {parameters.pitch_gain_mm_per_deg:.4f} mm/deg, dead band "
          f"{parameters.dead_band_deg:g} deg, weight to bending {parameters.gravity_per_mm:.3g} 1/mm, start clamp "
          f"{parameters.clamp_start_deg:g} deg, bending at "
          + {"centres": "the cells' centres", "joints": "the joints between cells",
             "both": f"both ({parameters.centre_share:g} of each cell's bend at its centre)"}[parameters.hinges])
    return 0


def _validate_bench(args, parameters):
    """(report, notes) of --captures DIR or --strand FILE with the one parameter set."""
    from rads_model.joint_fit import fitted_names, row_bench, strand_bench

    if args.strand:
        bench = strand_bench(args.strand)
    else:
        if not Path(args.captures).is_dir():
            raise UsageError(f"{args.captures}: not a folder of captures")
        bench = row_bench(args.captures)
    fitting = fitted_names(parameters, bench)
    reference = None
    if args.reference:
        other = row_bench(args.reference)
        reference = [other.profiles[n] for n in fitted_names(parameters, other)]
    with progress_bar(len(bench.profiles), quiet=args.json, desc="[validate]", unit="capture") as bar:
        report = bench.score(parameters, list(bench.profiles), fitting, reference=reference,
                             flat_pitch_mm=args.flat_pitch_mm, progress=step(bar), max_states=args.max_states)
    flat = args.flat_pitch_mm or bench.flat_pitch_mm(fitting, parameters)
    source = ("--flat-pitch-mm" if args.flat_pitch_mm else f"measured on {bench.flat}" if bench.kind == "row"
              and flat else "measured on the fitted unlocked states" if flat else "the parameters' default")
    listed = sum(1 for n in bench.profiles if n in bench.locks)
    notes = [f"bench {bench.name}: {len(bench.profiles)} captures, {listed} configured (manifest or names); "
             f"flat pitch {flat or parameters.flat_pitch_mm:.2f} mm ({source})"]
    return report, notes


def cmd_validate(args) -> int:
    from rads_model.mechanics import load_mechanics

    if args.max_states is not None and not args.strand:
        raise UsageError("--max-states applies to --strand only")
    if args.strand and (args.reference or args.flat_pitch_mm):
        raise UsageError("--reference and --flat-pitch-mm apply to --captures only (a strand file holds its "
                         "fitting states itself)")
    params_path = args.params or DEFAULT_PARAMETERS
    parameters = load_mechanics(params_path)
    report, notes = _validate_bench(args, parameters)
    if args.json:
        print(json.dumps({"captures": [dict(r["model"], in_fit=r["in_fit"], paper_baseline=r["paper"],
                                            mean_baseline=r["mean"]) for r in report.rows],
                          "summary": report.summary()}))
        return 0
    print(f"parameters {params_path} (fitted on {len(parameters.fitted_on)} captures)")
    for note in notes:
        print(note)
    state = " state top rms relaxed" if args.strand else ""
    print(f"{'capture':<34} {'set':<5} {'rms mm':>7} {'max mm':>7} {'arc %':>6}{state} | {'paper rms':>9} | "
          f"{'mean rms':>8}")
    for r in report.rows:
        m, p, b = r["model"], r["paper"], r["mean"]
        mean_text = f"{b['rms_mm']:8.2f}" if b else f"{'-':>8}"
        matched = (f" {m['state_rank'] + 1:>2}/{m['states']} {m['top_state_rms_mm']:7.2f} {m['relaxed_rms_mm']:7.2f}"
                   if args.strand else "")
        print(f"{r['name']:<34} {'fit' if r['in_fit'] else 'test':<5} {m['rms_mm']:7.2f} {m['max_mm']:7.2f} "
              f"{m['arc_pct']:6.2f}{matched} | {p['rms_mm']:9.2f} | {mean_text}")
    if args.strand:
        print("state: energy rank of the nearest predicted stable state / stable states found; top rms: the "
              "lowest-energy state's; relaxed: the equilibrium the model relaxes to from the measured shape")
    summary = report.summary()
    print(f"over the {summary['held_out']} captures not used for fitting:")
    for key in ("model", "paper_baseline", "mean_baseline"):
        if summary[key]:
            print(f"{key:<15} mean RMS {summary[key]['mean_rms_mm']:.2f} mm, worst max "
                  f"{summary[key]['worst_max_mm']:.2f} mm")
    return 0


def cmd_design(args) -> int:
    scene = load_scene(args.scene)
    if scene.locks:
        if scene.boundary.end_to_end_mm is None:
            raise UsageError(f"{args.scene}: boundary.end_to_end_mm: lock design needs the held end-to-end length")
        return _design_locks(args, scene)
    if scene.expanding_actuators:
        return _design_servos(args, scene)
    raise UsageError(f"{args.scene}: neither locks nor expanding servos to design with")


def _design_locks(args, scene) -> int:
    from rads_model.design import LOCK_CROWNS_DEG, design_locks, read_target
    from rads_model.mechanics import load_mechanics
    from rads_model.row_model import RowParameters

    columns = sorted({lock.cell[1] for lock in scene.locks})
    parameters = RowParameters.from_mechanics(load_mechanics(args.params or DEFAULT_PARAMETERS), scene.lattice.cols,
                                              rows=scene.lattice.rows, lock_columns=tuple(columns))
    chord = scene.boundary.end_to_end_mm
    along, height = read_target(args.target, chord)
    crowns = [float(c) for c in args.crowns.split(",")] if args.crowns else LOCK_CROWNS_DEG
    started = time.perf_counter()
    with progress_bar(None, desc="[design]", unit="solve") as bar:
        design = design_locks(parameters, along, height, chord, crowns, progress=step(bar))
    seconds = time.perf_counter() - started
    print(f"target {args.target} on {scene.name} (chord {chord:g} mm), lock crowns {', '.join(f'{c:g}' for c in crowns)}")
    print("column  lock [deg]")
    for column, angle in sorted(design.locks_deg.items()):
        print(f"{column:>6}  {angle:g}")
    _print_conformity(design.rms_mm, design.max_mm, design.solves, seconds)
    if args.out:
        _plot_design(args, [(along, height, "k--", "target"),
                            (design.shape.x_mm, design.shape.y_mm, "o-", "predicted row (cell centres)")],
                     design.rms_mm, design.max_mm)
    return 0


def _design_servos(args, scene) -> int:
    from rads_model.design import read_target
    from rads_model.servo_design import design_servos, profile_target
    from rads_model.surface import net_for_scene

    frame = net_for_scene(scene).frame_mm[: scene.lattice.cols, 0]
    span = float(frame.max() - frame.min())
    along, height = read_target(args.target, span)
    started = time.perf_counter()
    with progress_bar(None, desc="[design]", unit="solve") as bar:
        design = design_servos(scene, profile_target(along, height), progress=step(bar))
    seconds = time.perf_counter() - started
    print(f"target {args.target} on {scene.name} (along x, {span:g} mm, every row), servos within their limits")
    print("servo            angle [deg]")
    for name, angle in design.servo_deg.items():
        print(f"{name:<16} {angle:7.2f}")
    _print_conformity(design.rms_mm, design.max_mm, design.solves, seconds)
    if args.out:
        x = design.shape.positions_mm[..., 0]
        curves = [(along + x.min(), height, "k--", "target")]
        curves += [(x[r], design.shape.heights_mm[r], "-", f"row {r}") for r in range(scene.lattice.rows)]
        _plot_design(args, curves, design.rms_mm, design.max_mm)
    return 0


def _print_conformity(rms_mm: float, max_mm: float, solves: int, seconds: float) -> None:
    print(f"predicted conformity at the cell centres: RMS {rms_mm:.2f} mm, max {max_mm:.2f} mm "
          f"({solves} forward solves, {seconds:.2f} s)")


def _plot_design(args, curves, rms_mm: float, max_mm: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axis = plt.subplots(figsize=(8, 3.2))
    for x, y, style, label in curves:
        axis.plot(x, y, style, label=label, lw=1)
    axis.set_xlabel("along x [mm]")
    axis.set_ylabel("height [mm]")
    axis.set_aspect("equal", adjustable="datalim")
    axis.set_title(f"{Path(args.target).name}: RMS {rms_mm:.2f} mm, max {max_mm:.2f} mm")
    axis.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    plt.close(fig)
    print(f"wrote {args.out}")
