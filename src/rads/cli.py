"""The ``rads`` command: scene checks, predictions, launching and recording the stack, bags.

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

from rads_model.scene import Lock, load_scene

from .foxglove_options import add_foxglove_options, foxglove_port
from .cli_common import (DEFAULT_SCENE, FIDELITIES, UsageError, add_sim_time_options, point_mm, positive_float,
                         positive_int,
                         seconds_list)
from .discovery_server import add_discovery_server_command
from .launch_options import add_multihost_options, is_launch_script, multihost_options, run_launch_script
from .mechanics_commands import cmd_design, cmd_fit_mechanics, cmd_validate
from .play_commands import add_play_parser
from .progress import progress_bar, step
from .record_options import add_record_options, add_split_options
from .sweep_commands import register as register_sweep
from .tracking_commands import add_tracking_commands
from .topic_commands import add_topic_commands
from .servo_commands import add_parser as add_servo_parser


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
    from rads_model.lattice_model import LatticeModel  # scipy: imported only by the commands that need it
    from rads_model.report import grid_table, pinned_marks, state_summary

    model = LatticeModel(scene)
    surface = None
    if args.fidelity != "geometric":
        from rads_model.surface import SurfaceModel

        surface = SurfaceModel(scene, args.fidelity)
    heights_mm = None
    for spec in args.step or [None]:
        if spec is not None:
            model.command({name: math.radians(deg) for name, deg in _parse_assignments(spec).items()})
        if surface is not None:  # the net follows the whole history, warm from step to step
            heights_mm = surface.centres_m(model.cell_angles_rad)[..., 2] * 1e3
    if args.json:
        summary = state_summary(model)
        if heights_mm is not None:
            summary["heights_mm"] = heights_mm.round(4).tolist()
            summary["units"]["heights"] = "mm"
        print(json.dumps(summary))
        return 0
    import numpy as np

    print(f"Predicted cell angles [deg] for {scene.name} after {len(args.step or [])} command(s) "
          f"(* servo, L lock):")
    print(grid_table(np.degrees(model.cell_angles_rad), pinned_marks(model)))
    print(f"dphi = {math.degrees(model.operator.tolerance_rad):.3f} deg, die-off {model.operator.die_off_cells:g} cells")
    if heights_mm is not None:
        print(f"\nPredicted heights [mm] ({args.fidelity} surface):")
        print(grid_table(heights_mm, pinned_marks(model)))
    return 0


def cmd_bench(args) -> int:
    if args.kinematic:
        from .kinematic_bench import WaveRun, run_wave

        scene = load_scene(args.scene)
        out = Path(args.out) if args.out else Path("runs") / time.strftime("kinematic_%Y%m%d_%H%M%S")
        run = WaveRun(duration_s=args.duration or 20.0, frequency_hz=args.frequency, amplitude_deg=args.amplitude)
        print(f"[bench] {scene.name}: kinematic model only, travelling wave for {run.duration_s} s")
        run_wave(scene, run, out)
        print(f"run folder: {out.resolve()}")
        return 0
    from .simulated_bench import run_simulated_bench

    out = Path(args.out) if args.out else Path("runs") / time.strftime("bench_%Y%m%d_%H%M%S")
    return run_simulated_bench(Path(args.scene), out, args.duration, args.domain_id, rate=args.rate,
                               lockstep=args.lockstep is not False, seed=args.seed,
                               program_path=Path(args.program) if args.program else None, fidelity=args.fidelity)


def program_segments(path, scene) -> tuple[str, ...]:
    """The segments of ``--program FILE`` (none without it)."""
    if not path:
        return ()
    from rads_control.programs import load_program

    return tuple(segment.text() for segment in load_program(path, scene).program.segments)


def cmd_launch(args) -> int:
    import tempfile

    from .launcher import run_launch
    from .stack import StackOptions, plan_stack, ros_environment

    scene = load_scene(args.scene)
    record = Path(args.record) if args.record else None
    if record is not None and record.exists():
        raise UsageError(f"--record {record}: exists already; a bag is never overwritten")
    if args.record_images and record is None:
        raise UsageError("--record-images needs --record DIR")
    env = ros_environment(args.domain_id, localhost_only=not args.network)
    with tempfile.TemporaryDirectory(prefix="rads_launch_") as work_dir:
        options = StackOptions(Path(args.scene), driver=args.driver, record_dir=record, port=args.port,
                               fidelity=args.fidelity, tracking=not args.no_camera, camera=args.camera,
                               calibration=Path(args.calibration) if args.calibration else None,
                               record_images=args.record_images, work_dir=Path(work_dir),
                               foxglove_port=foxglove_port(args), targets_mm=tuple(args.target or ()),
                               segments=program_segments(args.program, scene), **multihost_options(args))
        wall_clock = args.driver or args.camera is not None  # a real device in the loop
        if args.lockstep and wall_clock:
            raise UsageError("--lockstep: only with --sim and the synthetic camera (the simulated plant owns time); a "
                             "real driver or camera runs on the wall clock")
        simulated = {} if wall_clock else {"real_time_factor": args.rate, "lockstep": args.lockstep is not False,
                                           "sim_duration_s": args.duration}
        plan = plan_stack(scene, dataclasses.replace(options, **simulated))
        for note in plan.notes:
            print(f"[launch] {note}", flush=True)
        # simulated: the plant ends the run after --duration of its time; in lockstep any node's exit ends it
        return run_launch(plan.specs, args.duration if wall_clock else None, env, scene.launch.restart_on_crash,
                          scene.launch.max_restarts, stop_on_exit=simulated.get("lockstep", False))


def cmd_record(args) -> int:
    from .launcher import NodeSpec, run_launch
    from .stack import ros_environment

    from .record_options import bag_and_topics, record_parameters

    bag_and_topics(args)
    parameters = {"bag": str(Path(args.bag)), **record_parameters(args)}
    if args.topics:
        parameters["topics"] = args.topics
    if args.scene:
        load_scene(args.scene)
        parameters["scene"] = str(Path(args.scene).resolve())
    if Path(args.bag).exists():
        raise UsageError(f"{args.bag}: exists already; a bag is never overwritten")
    spec = NodeSpec("rads_recorder", "rads.recorder", parameters, stops_last=True)
    return run_launch([spec], args.duration, ros_environment(args.domain_id, not args.network), False, 0)


def cmd_bag_info(args) -> int:
    from .bag_tools import format_info

    print(format_info(Path(args.bag)))
    return 0


def _reading_bar(bag: str, command: str):
    """A progress bar over the messages ``rads bag plot`` and ``rads bag report`` read from ``bag``."""
    from .bag_tools import PLOT_TOPICS, message_count

    return progress_bar(message_count(Path(bag), PLOT_TOPICS), desc=f"[bag {command}]", unit="msg")


def cmd_bag_report(args) -> int:
    from .bag_report import report

    with _reading_bar(args.bag, "report") as bar:
        result = report(Path(args.bag), Path(args.out), step(bar))
    for note in result.notes:
        print(f"note: {note}")
    print(result.errors.describe() if result.errors else "no error statistics: nothing to compare")
    for path in result.files:
        print(f"wrote {path}")
    return 0


def cmd_bag_plot(args) -> int:
    from .bag_tools import plot

    with _reading_bar(args.bag, "plot") as bar:
        paths = plot(Path(args.bag), Path(args.out), args.at, step(bar))
    for path in paths:
        print(f"wrote {path}")
    return 0


def cmd_emulate(args) -> int:
    import signal
    import threading

    if args.scene:
        scene = load_scene(args.scene)
        ids = sorted(a.id for a in scene.actuators)
    else:
        ids = list(range(1, args.servos + 1)) if args.device == "dynamixel" else []
    if args.device == "dynamixel":
        from rads_driver.emulators.dynamixel_emulator import DynamixelEmulator

        emulator = DynamixelEmulator(ids=ids, baud=args.baud or 1_000_000, link_path=args.link,
                                     return_delay_us=args.return_delay_us)
        what = f"DYNAMIXEL X-series ids {ids[0]}..{ids[-1]}" if ids else "no servos"
    else:
        from rads_driver.emulators.firmware_emulator import FirmwareEmulator

        emulator = FirmwareEmulator(baud=args.baud or 9600, link_path=args.link)
        what = "RADS_SERVO firmware (3x3 linear + expanding)"
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    with emulator:
        print(f"emulating {what} at {emulator.device.baud} baud", flush=True)
        print(f"device: {emulator.path}", flush=True)
        stop.wait()
    print("emulator stopped", flush=True)
    return 0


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
    predict.add_argument("--fidelity", choices=FIDELITIES, default="geometric",
                         help="also solve the surface at this level and print the heights (default: angles only)")
    predict.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    predict.set_defaults(handler=cmd_predict)

    bench = commands.add_parser(
        "bench", help="the simulated bench: launch the stack with the model as plant, record, plot",
        description="Run the simulated bench: model node as plant, sequencer driving the servo rows, recorder. "
                    "Writes a bag and a PNG under the run folder and prints the predicted cell angles.  "
                    "--kinematic runs the kinematic model alone (no ROS) and writes a heat map.")
    bench.add_argument("--scene", default=str(DEFAULT_SCENE), help="scene YAML file (default: the 11x15 ball bench)")
    bench.add_argument("--out", help="run folder (default: runs/bench_<time>)")
    bench.add_argument("--duration", type=positive_float,
                       help="simulated seconds to run (default: the program's length, else 20)")
    bench.add_argument("--program", metavar="PROGRAM.yaml",
                       help="the sequencer's program of travelling waves (default: programs/<scene file> beside the "
                            "scene, if there is one; else the scene's sequence)")
    add_sim_time_options(bench)
    bench.add_argument("--seed", type=int, default=0, help="the synthetic camera's noise seed (default 0)")
    bench.add_argument("--fidelity", choices=FIDELITIES, default="net_coarse",
                       help="the plant's surface level (default net_coarse: the net, within microns of the tight "
                            "solve at about half its cost; geometric is flat, so the ball stays where it starts)")
    bench.add_argument("--domain-id", type=int, help="ROS_DOMAIN_ID for this run (default: inherited)")
    bench.add_argument("--kinematic", action="store_true", help="kinematic model only, no ROS")
    bench.add_argument("--frequency", type=positive_float, default=0.5, help="--kinematic wave frequency [Hz]")
    bench.add_argument("--amplitude", type=positive_float, default=18.0, help="--kinematic wave amplitude [deg]")
    bench.set_defaults(handler=cmd_bench)

    launch = commands.add_parser(
        "launch", help="start the stack's nodes as processes and supervise them",
        description="Start each node as its own process, stream their logs, supervise them; Ctrl-C or "
                    "--duration shuts everything down cleanly.  A scene with camera and ball sections also gets "
                    "the ball tracker, fed by the synthetic camera (or by --camera).")
    launch.add_argument("scene", help="scene YAML file, or a Python launch script (x.py: run with the arguments "
                                      "that follow it)")
    mode = launch.add_mutually_exclusive_group()
    mode.add_argument("--sim", action="store_true", help="model node as plant in place of the driver (default)")
    mode.add_argument("--driver", action="store_true", help="servo driver on the scene's servo bus")
    launch.add_argument("--port", help="serial port for --driver (overrides the scene)")
    launch.add_argument("--record", metavar="DIR", help="record a bag to DIR (must not exist)")
    launch.add_argument("--duration", type=positive_float,
                        help="stop after S seconds, simulated seconds with --sim (default: until Ctrl-C)")
    add_sim_time_options(launch)
    launch.add_argument("--domain-id", type=int, help="ROS_DOMAIN_ID for this run (default: inherited)")
    launch.add_argument("--network", action="store_true", help="discover peers beyond localhost")
    launch.add_argument("--fidelity", choices=("auto",) + FIDELITIES, default="auto",
                        help="the model node's surface level (default auto: net_coarse for a scene with a ball, "
                             "else geometric)")
    cameras = launch.add_mutually_exclusive_group()
    cameras.add_argument("--camera", metavar="DEVICE|VIDEO",
                         help="the tracker reads this camera (index or /dev/videoN) or video file itself, instead "
                              "of the synthetic camera (needs --calibration)")
    cameras.add_argument("--no-camera", action="store_true",
                         help="no camera and no tracker, even if the scene has a camera section")
    launch.add_argument("--calibration", metavar="CAL.yaml",
                        help="the tracker's calibration (rads calibrate); default in simulation: calibrate the "
                             "synthetic camera from a rendered frame of the scene's markers at start")
    launch.add_argument("--record-images", action="store_true",
                        help="also record /camera/image_raw (0.9 MB a frame at 640x480)")
    launch.add_argument("--target", action="append", type=point_mm, metavar="X_MM,Y_MM",
                        help="closed loop: the sequencer rolls the ball to this lattice-frame point "
                             "(repeatable: successive targets, each held 2 s)")
    launch.add_argument("--program", metavar="PROGRAM.yaml",
                        help="the sequencer runs this program of travelling waves (rads_control.programs) instead of "
                             "the scene's sequence")
    add_foxglove_options(launch)
    add_multihost_options(launch)
    add_split_options(launch)
    launch.set_defaults(handler=cmd_launch)

    record = commands.add_parser("record", help="record topics to a rosbag2 (MCAP) bag",
                                 description="Record topics raw to a new rosbag2 bag in MCAP storage.")
    record.add_argument("bag", nargs="?", help="bag directory to create (must not exist; before or after --topics)")
    record.add_argument("--topics", nargs="+", help="topics to record (default: the stack's topics)")
    record.add_argument("--scene", help="scene file to store in the bag")
    record.add_argument("--duration", type=positive_float, help="stop after S seconds (default: until Ctrl-C)")
    record.add_argument("--domain-id", type=int, help="ROS_DOMAIN_ID (default: inherited)")
    record.add_argument("--network", action="store_true", help="discover peers beyond localhost")
    add_record_options(record)
    record.set_defaults(handler=cmd_record)

    emulate = commands.add_parser(
        "emulate", help="emulate servo hardware behind a pseudo-terminal",
        description="Emulate a servo bus behind a real pseudo-terminal and print the device path to connect "
                    "to (e.g. rads launch SCENE --driver --port PATH).  Runs until Ctrl-C.")
    emulate.add_argument("device", choices=["firmware", "dynamixel"], help="what to emulate")
    emulate.add_argument("--servos", type=int, default=9, help="DYNAMIXEL servos with ids 1..N (default 9)")
    emulate.add_argument("--scene", help="take the servo ids from this scene instead")
    emulate.add_argument("--link", help="stable symlink to create for the device (like /dev/serial/by-id)")
    emulate.add_argument("--baud", type=int, help="line rate the emulator paces at (default 1000000 / 9600)")
    emulate.add_argument("--return-delay-us", type=int, default=20, help="DYNAMIXEL return delay (default 20 us)")
    emulate.set_defaults(handler=cmd_emulate)
    add_servo_parser(commands)

    fit = commands.add_parser(
        "fit-mechanics", help="fit the one mechanics model on every bench together",
        description="Jointly fit the one parameter set of the mechanics model (pitch gain from the arc lengths; "
                    "neighbour tolerance, markers' offset, dead band, weight to bending ratio and the row benches' "
                    "start clamp by a grid search) on the "
                    "named captures of row capture folders and a strand table, and write it with the command and "
                    "the data it came from.  Each lattice's flat pitch is measured (its flat capture; the strand's "
                    "unlocked fitting states).")
    fit.add_argument("--captures", nargs="+", action="extend",
                     help="folders of Motive CSV row captures (one bench each; repeatable)")
    fit.add_argument("--strand", help="markerxyz file of strand states (one bench)")
    fit.add_argument("--fit", nargs="+", required=True,
                     help="captures to fit on, as BENCH/NAME (BENCH: the folder's or table's name without suffix)")
    fit.add_argument("--grid", choices=("full", "small"), default="full", help="search grid (small: a quick check)")
    fit.add_argument("--marker-offset-mm", type=float, metavar="MM",
                     help="hold the markers' height above the cells' neutral plane of the benches that do not measure "
                          "their own (default: fitted)")
    fit.add_argument("--hinges", choices=("centres", "joints", "both"), default="centres",
                     help="where rows and strands bend: at the cells' centres (default), at the joints between "
                          "rigid cells (the lattice net's way), or at both")
    fit.add_argument("--centre-share", type=float, metavar="SHARE",
                     help="--hinges both: the share of each cell's bend (its dead band and its compliance beyond) "
                          "at its centre, the rest at its joint; in (0, 1) (default 0.5)")
    fit.add_argument("--leave-out", action="store_true",
                     help="first refit leaving out each bench, then each row capture, and score what was left out")
    fit.add_argument("--jobs", type=int, default=1, metavar="N",
                     help="--leave-out: refit N folds at once, one process each (default 1; the results are the "
                          "same)")
    fit.add_argument("--out", required=True, help="parameter file to write")
    fit.set_defaults(handler=cmd_fit_mechanics)

    validate = commands.add_parser(
        "validate", help="score the mechanics model on row captures or strand states",
        description="Predict every capture with the one parameter file, fitting nothing on them (the lattice's "
                    "flat pitch is measured on its flat capture), and print height "
                    "RMS / max error at the markers and arc-length error, next to the paper's relations and a "
                    "no-physics mean.  --captures DIR: Motive CSV row captures, each described in the folder's "
                    "captures.yaml or by its name (tN_<9 lock angles>, lockD_columnK[_lockD_columnK...]_<date>, "
                    "flat_<date>).  --strand FILE: strand states in the markerxyz format, each scored "
                    "against the nearest predicted stable state (and the lowest-energy state's error).")
    source = validate.add_mutually_exclusive_group(required=True)
    source.add_argument("--captures", help="folder of Motive CSV captures")
    source.add_argument("--strand", help="markerxyz file of strand states")
    validate.add_argument("--params", help="parameter file (default: params/mechanics_v1.yaml)")
    validate.add_argument("--reference", help="folder holding the fitting captures (for the no-physics mean)")
    validate.add_argument("--flat-pitch-mm", type=positive_float,
                          help="flat pitch of this bench, if not the one measured on its flat capture")
    validate.add_argument("--max-states", type=positive_int, metavar="N",
                          help="--strand: predict only the N lowest-energy stable states (default: all found)")
    validate.add_argument("--json", action="store_true", help="one JSON object on stdout")
    validate.set_defaults(handler=cmd_validate)

    design = commands.add_parser(
        "design", help="choose lock or servo angles so the surface conforms to a target profile",
        description="Inverse design through the forward model, for a target profile (NACA .dat, upper surface, or "
                    "an x y polyline in mm).  A scene with locks: one lock crown per locked column so the predicted "
                    "row matches (row solver).  A scene with expanding servos and no locks: servo angles within "
                    "their limits so the lattice net's skin matches the profile along x on every row.  Prints the "
                    "angles and the predicted RMS/max error, optionally plots.")
    design.add_argument("--target", required=True, help="NACA .dat file or x y polyline (mm)")
    design.add_argument("--scene", required=True,
                        help="scene with locks and boundary.end_to_end_mm, or with expanding servos")
    design.add_argument("--params", help="parameter file (default: params/mechanics_v1.yaml)")
    design.add_argument("--crowns", help="available lock angles in deg, comma separated (default: 22..48 set)")
    design.add_argument("--out", help="PNG comparing target and prediction")
    design.set_defaults(handler=cmd_design)

    register_sweep(commands)

    bag = commands.add_parser("bag", help="inspect recorded bags", description="Inspect recorded bags.")
    bag_commands = bag.add_subparsers(dest="bag_command", metavar="ACTION", required=True)
    info = bag_commands.add_parser("info", help="topics, counts, duration, rates",
                                   description="Summarize a bag: topics, types, counts, duration, rates.")
    info.add_argument("bag", help="bag directory")
    info.set_defaults(handler=cmd_bag_info)
    plot = bag_commands.add_parser("plot", help="plot commanded vs reported servo angles and the surface",
                                   description="Plot commanded vs reported servo angles and the predicted "
                                               "surface over time to a PNG, and height maps of the surface "
                                               "at chosen instants to <PNG stem>_surface.png beside it.")
    plot.add_argument("bag", help="bag directory")
    plot.add_argument("--out", required=True, help="PNG file to write")
    plot.add_argument("--at", type=seconds_list, metavar="T1,T2,...",
                      help="instants of the height maps, s from the bag's start (default: 4 evenly spread)")
    plot.set_defaults(handler=cmd_bag_plot)
    bag_report = bag_commands.add_parser(
        "report", help="tracked ball vs the model's, the servo schedule, the surface; error statistics",
        description="For a recorded run: plot the tracked ball against the model's, the servo schedule and the "
                    "surface at a few instants as height maps, and print the error statistics.")
    bag_report.add_argument("bag", help="bag directory")
    bag_report.add_argument("--out", required=True, metavar="DIR", help="directory for the pictures and errors.json")
    bag_report.set_defaults(handler=cmd_bag_report)
    add_play_parser(bag_commands)
    add_tracking_commands(commands)
    add_topic_commands(commands)
    add_discovery_server_command(commands)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    try:
        if is_launch_script(argv):
            return run_launch_script(Path(argv[1]), argv[2:])
        args = build_parser().parse_args(argv)
        return args.handler(args)
    except ValueError as error:  # invalid scene, argument, command or bag: the message says which
        print(f"rads: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
