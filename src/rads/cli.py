"""The ``rads`` command: scene checks, predictions, simulated bench runs.

Every subcommand has ``--help``.  Exit status: 0 success, 1 runtime failure,
2 bad input (invalid scene, malformed argument).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

from rads_model.kinematics import KinematicsError
from rads_model.lattice_model import LatticeModel
from rads_model.report import angle_table, pinned_marks, state_summary
from rads_model.scene import Lock, SceneError, load_scene

DEFAULT_SCENE = Path(__file__).resolve().parents[2] / "scenes" / "lattice_11x15_ball.yaml"


class UsageError(ValueError):
    """A malformed command-line value."""


def _parse_assignments(spec: str) -> dict[str, float]:
    """'name=deg,name=deg' -> {name: deg}."""
    result = {}
    for item in filter(None, (part.strip() for part in spec.split(","))):
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise UsageError(f"expected NAME=DEGREES, got {item!r}")
        try:
            degrees = float(value)
        except ValueError:
            raise UsageError(f"{name}: {value!r} is not a number") from None
        if not math.isfinite(degrees):
            raise UsageError(f"{name}: angle must be finite, got {value!r}")
        result[name] = degrees
    if not result:
        raise UsageError(f"empty servo assignment {spec!r}")
    return result


def _parse_lock(spec: str) -> Lock:
    """'ROW,COL=DEG' -> Lock."""
    cell, sep, value = spec.partition("=")
    parts = cell.split(",")
    try:
        if not sep or len(parts) != 2:
            raise ValueError
        row, col, angle = int(parts[0]), int(parts[1]), float(value)
    except ValueError:
        raise UsageError(f"expected ROW,COL=DEGREES for --lock, got {spec!r}") from None
    if not math.isfinite(angle):
        raise UsageError(f"lock angle must be finite, got {value!r}")
    return Lock(cell=(row, col), angle_deg=angle)


def cmd_scene_check(args) -> int:
    scene = load_scene(args.scene)
    cell = scene.cell
    print(f"{args.scene}: OK")
    print(f"  scene      {scene.name}: {scene.description}")
    print(f"  lattice    {scene.lattice.rows} x {scene.lattice.cols} cells, side {cell.side_mm} mm, "
          f"backlash {cell.backlash_mm} mm (b/L = {cell.backlash_mm / cell.side_mm:.3f})")
    print(f"  coupling   dphi = {math.degrees(cell.tolerance_rad):.3f} deg, die-off {cell.die_off_cells:g} cells "
          f"over [{cell.angle_min_deg}, {cell.angle_max_deg}] deg")
    kinds = {k: sum(a.kind == k for a in scene.actuators) for k in ("expanding", "linear")}
    print(f"  actuators  {kinds['expanding']} expanding, {kinds['linear']} linear; locks {len(scene.locks)}")
    sides = scene.boundary
    print(f"  boundary   x_min {sides.x_min}, x_max {sides.x_max}, y_min {sides.y_min}, y_max {sides.y_max}")
    for part in ("ball", "camera", "servo_bus"):
        print(f"  {part:<10} {'yes' if getattr(scene, part) else 'no'}")
    return 0


def cmd_predict(args) -> int:
    scene = load_scene(args.scene)
    if args.lock:
        scene = dataclasses.replace(scene, locks=scene.locks + tuple(_parse_lock(s) for s in args.lock))
    model = LatticeModel(scene)
    for spec in args.step or []:
        model.command({name: math.radians(deg) for name, deg in _parse_assignments(spec).items()})
    if args.json:
        print(json.dumps(state_summary(model)))
        return 0
    import numpy as np

    print(f"Predicted cell angles [deg] for {scene.name} after {len(args.step or [])} command(s) "
          f"(* servo, L lock):")
    print(angle_table(np.degrees(model.cell_angles_rad), pinned_marks(model)))
    print(f"dphi = {math.degrees(model.operator.tolerance_rad):.3f} deg, die-off {model.operator.die_off_cells:g} cells")
    return 0


def cmd_bench(args) -> int:
    from .kinematic_bench import WaveRun, run_wave

    scene = load_scene(args.scene)
    out = Path(args.out) if args.out else Path("runs") / time.strftime("bench_%Y%m%d_%H%M%S")
    run = WaveRun(duration_s=args.duration, rate_hz=args.rate, frequency_hz=args.frequency,
                  amplitude_deg=args.amplitude)
    print(f"[bench] {scene.name}: kinematic model, travelling wave for {run.duration_s} s at {run.rate_hz} Hz")
    run_wave(scene, run, out)
    print(f"run folder: {out.resolve()}")
    return 0


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="rads", description="RADs surface stack: scenes, model, bench runs.")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    scene = commands.add_parser("scene", help="scene file tools", description="Scene file tools.")
    scene_commands = scene.add_subparsers(dest="scene_command", metavar="ACTION", required=True)
    check = scene_commands.add_parser("check", help="validate a scene file and summarize it",
                                      description="Validate a scene file; exit 2 naming the field if invalid.")
    check.add_argument("scene", help="scene YAML file")
    check.set_defaults(handler=cmd_scene_check)

    predict = commands.add_parser(
        "predict", help="predict per-cell angles for servo/lock settings",
        description="Predict per-cell angles with the backlash model.  Each --step is one command applied "
                    "in order, so the result depends on the history (hysteresis).")
    predict.add_argument("scene", help="scene YAML file")
    predict.add_argument("--step", action="append", metavar="NAME=DEG[,NAME=DEG...]",
                         help="servo angles in degrees for one command; repeat for a history")
    predict.add_argument("--lock", action="append", metavar="ROW,COL=DEG", help="add a lock (repeatable)")
    predict.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    predict.set_defaults(handler=cmd_predict)

    bench = commands.add_parser(
        "bench", help="simulated bench run of the kinematic model (table + PNG heat map)",
        description="Drive the scene's servo rows with a travelling wave through the kinematic model, "
                    "print the predicted cell angles and die-off, write a PNG heat map.")
    bench.add_argument("--scene", default=str(DEFAULT_SCENE), help="scene YAML file (default: the 11x15 ball bench)")
    bench.add_argument("--out", help="run folder (default: runs/bench_<time>)")
    bench.add_argument("--duration", type=_positive_float, default=4.0, help="simulated seconds (default 4)")
    bench.add_argument("--rate", type=_positive_float, default=50.0, help="command rate in Hz (default 50)")
    bench.add_argument("--frequency", type=_positive_float, default=0.5, help="wave frequency in Hz (default 0.5)")
    bench.add_argument("--amplitude", type=_positive_float, default=18.0, help="wave amplitude in deg (default 18)")
    bench.set_defaults(handler=cmd_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.handler(args)
    except (SceneError, UsageError) as error:
        print(f"rads: error: {error}", file=sys.stderr)
        return 2
    except KinematicsError as error:
        print(f"rads: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
