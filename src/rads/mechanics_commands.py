"""The ``rads`` commands of the mechanics: fit-row, fit-strand, validate, design."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from rads_model.scene import load_scene

from .cli_common import DEFAULT_ROW_PARAMETERS, DEFAULT_STRAND_PARAMETERS, UsageError


def _row_folder(directory, parameters):
    """The folder's captures and what each one is (its captures.yaml, else the file names)."""
    from rads_model.manifest import row_folder

    if not Path(directory).is_dir():
        raise UsageError(f"{directory}: not a folder of captures")
    folder = row_folder(directory, tuple(c + 1 for c in parameters.lock_columns), parameters.cells)
    if not folder.files:
        raise UsageError(f"{directory}: no .csv captures")
    return folder


def _profiles(folder) -> dict:
    from rads_model.captures import chord_profile, read_motive_csv

    return {name: chord_profile(name, read_motive_csv(path).mean_markers_mm, folder.up_axis)
            for name, path in folder.files.items()}


def _row_parameters_for(folder, parameters):
    """The parameters on this folder's lattice (its manifest's cell count, when it has one)."""
    import dataclasses as dc

    if folder.lattice is not None and folder.lattice.cells != parameters.cells:
        return dc.replace(parameters, cells=folder.lattice.cells)
    return parameters


def _configured_from(folder) -> str:
    listed = sum(c.source != "file name" for c in folder.configurations.values())
    named = len(folder.configurations) - listed
    parts = ([f"{listed} from {folder.manifest}"] if listed else []) + ([f"{named} from their file names"]
                                                                         if named else [])
    return "configurations: " + ", ".join(parts)


def cmd_fit_row(args) -> int:
    from rads_model.manifest import Clamp
    from rads_model.row_model import RowParameters, fit_parameters, save_parameters, validate

    # the row model's starting parameters also give the lock columns of tN_<angles> names and the row length
    start = RowParameters(flat_pitch_mm=1.0, pitch_gain_mm_per_deg=0.12, clamp_start_deg=30.0, gravity_per_mm=1e-3)
    folder = _row_folder(args.captures, start)
    start = _row_parameters_for(folder, start)
    profiles = _profiles(folder)
    flat_name = args.flat or folder.flat
    if flat_name is None:
        raise UsageError(f"--flat: {args.captures} names no flat capture (give --flat or flat: in its captures.yaml)")
    flat = profiles.get(flat_name)
    if flat is None:
        raise UsageError(f"--flat {flat_name}: no such capture in {args.captures}")
    missing = [n for n in args.fit if n not in profiles]
    if missing:
        raise UsageError(f"--fit: no capture named {', '.join(missing)} in {args.captures}")
    clamped = [n for n in args.fit if folder.configurations[n].clamp != Clamp()]
    if clamped:
        raise UsageError(f"--fit: {', '.join(clamped)} give their own clamp angles in the manifest; fit-row fits "
                         "the clamp, so fit on captures without one")
    locks = {n: folder.configurations[n].locks_0based() for n in args.fit}
    flat_pitch = flat.arc_mm / (len(flat.along_mm) - 1)
    lines = []
    if args.leave_one_out:
        if len(args.fit) < 3:
            raise UsageError("--leave-one-out needs at least 3 captures in --fit")
        print(f"leave-one-out over {len(args.fit)} captures (each held out, fitted on the others):", flush=True)
        print(f"{'held out':<34} {'rms mm':>7} {'max mm':>7} {'arc %':>6}   fitted gain / clamp / gravity", flush=True)
        scores = []
        for held in args.fit:
            others = [n for n in args.fit if n != held]
            fold = fit_parameters(profiles, others, flat_pitch, start, locks)
            row = validate({held: profiles[held]}, fold, locks_by_name=locks).rows[0]["model"]
            scores.append(row)
            line = (f"{held:<34} {row['rms_mm']:7.2f} {row['max_mm']:7.2f} {row['arc_pct']:6.2f}   "
                    f"{fold.pitch_gain_mm_per_deg:.4f} mm/deg / {fold.clamp_start_deg:.2f} deg / "
                    f"{fold.gravity_per_mm:.3g} 1/mm")
            print(line, flush=True)
            lines.append(line)
        summary = (f"leave-one-out: mean RMS {np.mean([r['rms_mm'] for r in scores]):.2f} mm, "
                   f"worst max {np.max([r['max_mm'] for r in scores]):.2f} mm")
        print(summary, flush=True)
        lines.append(summary)
    print(f"flat pitch {flat_pitch:.3f} mm from {flat_name}; fitting on {', '.join(args.fit)} ...", file=sys.stderr)
    parameters = fit_parameters(profiles, args.fit, flat_pitch, start, locks)
    report = validate({n: profiles[n] for n in args.fit}, parameters, locks_by_name=locks)
    header = "\n".join([f"Row model parameters, fitted by: rads fit-row --captures {args.captures} --flat {flat_name} "
                        f"--fit {' '.join(args.fit)}{' --leave-one-out' if args.leave_one_out else ''}",
                        "fit RMS per capture (mm): " + ", ".join(f"{r['name']} {r['model']['rms_mm']:.2f}"
                                                             for r in report.rows), *lines])
    save_parameters(parameters, args.out, header)
    print(f"wrote {args.out}: pitch gain {parameters.pitch_gain_mm_per_deg:.4f} mm/deg, start clamp "
          f"{parameters.clamp_start_deg:.2f} deg, gravity/bending {parameters.gravity_per_mm:.3g} 1/mm")
    return 0


def _strand_states(path: Path, parameters=None):
    """(profiles, configurations) of a strand table's states (its captures.yaml, else the state names)."""
    from rads_model.captures import read_markerxyz
    from rads_model.manifest import strand_configurations
    from rads_model.strand_model import strand_profile

    profiles = {name.removesuffix(".csv"): strand_profile(name, markers)
                for name, markers in read_markerxyz(path).items()}
    cells = parameters.cells if parameters is not None else 12
    return profiles, strand_configurations(path, list(profiles), cells)


def cmd_fit_strand(args) -> int:
    from rads_model.strand_model import fit_strand, save_strand_parameters, validate_strand

    profiles, configurations = _strand_states(args.strand)
    missing = [n for n in args.fit if n not in profiles]
    if missing:
        raise UsageError(f"--fit: no state named {', '.join(missing)} in {args.strand}")
    locks = {n: configurations[n].locks_deg for n in profiles}
    print(f"fitting on {len(args.fit)} states of {args.strand} ...", file=sys.stderr)
    parameters = fit_strand(profiles, args.fit, locks)
    report = validate_strand({n: profiles[n] for n in args.fit}, parameters, locks)
    header = "\n".join([f"Strand parameters, fitted by: rads fit-strand --strand {args.strand} --fit {' '.join(args.fit)}",
                        "fit RMS per state (mm): " + ", ".join(f"{r['name']} {r['model']['rms_mm']:.2f}"
                                                            for r in report.rows)])
    save_strand_parameters(parameters, args.out, header)
    print(f"wrote {args.out}: flat pitch {parameters.flat_pitch_mm:.2f} mm, gain {parameters.pitch_gain_mm_per_deg:.4f} "
          f"mm/deg, weight to bending {parameters.gravity_per_mm:.3g} 1/mm")
    return 0


def _validate_rows(args):
    """(report, parameters file, parameters, where the configurations came from) for --captures."""
    import dataclasses as dc

    from rads_model.row_model import Validation, load_parameters, validate

    params_path = args.params or DEFAULT_ROW_PARAMETERS
    parameters = load_parameters(params_path)
    if args.flat_pitch_mm:
        parameters = dc.replace(parameters, flat_pitch_mm=args.flat_pitch_mm)
    folder = _row_folder(args.captures, parameters)
    parameters = _row_parameters_for(folder, parameters)
    profiles = _profiles(folder)
    fitting = []
    if args.reference:
        reference_folder = _row_folder(args.reference, parameters)
        reference = _profiles(reference_folder)
        fitting = [reference[n] for n in parameters.fitted_on if n in reference]
    side_mm = folder.lattice.side_mm if folder.lattice is not None else 35.0
    report = Validation()
    for name, profile in profiles.items():
        configuration = folder.configurations[name]
        clamp = configuration.clamp
        bench = dc.replace(parameters,
                           clamp_start_deg=parameters.clamp_start_deg if clamp.start_deg is None else clamp.start_deg,
                           clamp_end_deg=parameters.clamp_end_deg if clamp.end_deg is None else clamp.end_deg)
        one = validate({name: profile}, bench, fitting, {name: configuration.locks_0based()}, side_mm)
        report.rows.extend(one.rows)
    notes = [_configured_from(folder)]
    if folder.flat is not None and folder.flat in profiles and not args.flat_pitch_mm:
        flat = profiles[folder.flat]
        measured = flat.arc_mm / (len(flat.along_mm) - 1)
        if round(measured, 2) != round(parameters.flat_pitch_mm, 2):
                notes.append(f"flat pitch measured on {folder.flat}: {measured:.2f} mm (parameters: "
                         f"{parameters.flat_pitch_mm:.2f} mm; --flat-pitch-mm {measured:.2f} predicts with it)")
    return report, params_path, parameters, notes


def cmd_validate(args) -> int:
    if args.strand:
        from rads_model.strand_model import load_strand_parameters, validate_strand

        if args.reference or args.flat_pitch_mm:
            raise UsageError("--reference and --flat-pitch-mm apply to --captures only (a strand file holds its "
                             "fitting states itself)")

        params_path = args.params or DEFAULT_STRAND_PARAMETERS
        parameters = load_strand_parameters(params_path)
        profiles, configurations = _strand_states(args.strand, parameters)
        report = validate_strand(profiles, parameters, {n: c.locks_deg for n, c in configurations.items()})
        listed = sum(c.source != "file name" for c in configurations.values())
        notes = [f"configurations: {listed} states from the captures.yaml beside the table, "
                 f"{len(configurations) - listed} from their names"]
    else:
        report, params_path, parameters, notes = _validate_rows(args)
    if args.json:
        print(json.dumps({"captures": [dict(r["model"], in_fit=r["in_fit"], paper_baseline=r["paper"],
                                            mean_baseline=r["mean"]) for r in report.rows],
                          "summary": report.summary()}))
        return 0
    print(f"parameters {params_path} (fitted on {', '.join(parameters.fitted_on) or '-'})")
    for note in notes:
        print(note)
    state = " state" if args.strand else ""
    print(f"{'capture':<34} {'set':<5} {'rms mm':>7} {'max mm':>7} {'arc %':>6}{state} | {'paper rms':>9} | "
          f"{'mean rms':>8}")
    for r in report.rows:
        m, p, b = r["model"], r["paper"], r["mean"]
        mean_text = f"{b['rms_mm']:8.2f}" if b else f"{'-':>8}"
        matched = f" {m['state_rank'] + 1:>2}/{m['states']}" if args.strand else ""
        print(f"{r['name']:<34} {'fit' if r['in_fit'] else 'test':<5} {m['rms_mm']:7.2f} {m['max_mm']:7.2f} "
              f"{m['arc_pct']:6.2f}{matched} | {p['rms_mm']:9.2f} | {mean_text}")
    if args.strand:
        print("state: energy rank of the nearest predicted stable state / stable states found")
    summary = report.summary()
    print(f"over the {summary['held_out']} captures not used for fitting:")
    for key in ("model", "paper_baseline", "mean_baseline"):
        if summary[key]:
            print(f"{key:<15} mean RMS {summary[key]['mean_rms_mm']:.2f} mm, worst max {summary[key]['worst_max_mm']:.2f} mm")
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
    import dataclasses as dc

    from rads_model.design import LOCK_CROWNS_DEG, design_locks, read_target
    from rads_model.row_model import load_parameters

    parameters = load_parameters(args.params)
    columns = sorted({lock.cell[1] for lock in scene.locks}) or list(parameters.lock_columns)
    parameters = dc.replace(parameters, cells=scene.lattice.cols, lock_columns=tuple(columns))
    chord = scene.boundary.end_to_end_mm
    along, height = read_target(args.target, chord)
    crowns = [float(c) for c in args.crowns.split(",")] if args.crowns else LOCK_CROWNS_DEG
    started = time.perf_counter()
    design = design_locks(parameters, along, height, chord, crowns)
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
    design = design_servos(scene, profile_target(along, height))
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
