"""``rads sweep``: the ball's regime map over row orders, frequencies and amplitudes (headless)."""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from pathlib import Path

from .cli_common import FIDELITIES, UsageError, non_negative_float, positive_float
from .progress import progress_bar

DEFAULT_ORDERS = "012,021,102,120,201,210"


def parse_values(spec: str, what: str) -> list[float]:
    """'a,b,c' or 'start:stop:step' (stop included) -> floats."""
    spec = spec.strip()
    try:
        parts = [float(p) for p in spec.split(":" if ":" in spec else ",") if p.strip()]
    except ValueError:
        raise UsageError(f"{what}: expected a comma list or start:stop:step, got {spec!r}") from None
    if not parts or not all(math.isfinite(v) for v in parts):
        raise UsageError(f"{what}: no finite values in {spec!r}")
    if ":" not in spec:
        return parts
    if len(parts) != 3:
        raise UsageError(f"{what}: expected start:stop:step, got {spec!r}")
    start, stop, step = parts
    if step <= 0 or stop < start:
        raise UsageError(f"{what}: {spec!r} needs start <= stop and a step > 0")
    count = int(math.floor((stop - start) / step + 1e-9)) + 1
    return [round(start + k * step, 10) for k in range(count)]


def parse_orders(spec: str, rows: int) -> list[tuple[int, ...]]:
    """'012,021' -> [(0, 1, 2), (0, 2, 1)]; each a permutation of the scene's row indices."""
    orders = []
    for item in filter(None, (p.strip() for p in spec.split(","))):
        if not item.isdigit() or sorted(int(c) for c in item) != list(range(rows)):
            raise UsageError(f"--orders: {item!r} is not an order of the scene's {rows} rows "
                             f"(a permutation of {''.join(str(r) for r in range(rows))})")
        orders.append(tuple(int(c) for c in item))
    if not orders:
        raise UsageError(f"--orders: no orders in {spec!r}")
    return orders


def _point_mm(spec: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in spec.split(","))
    except ValueError:
        raise UsageError(f"--ball-start: expected X,Y in mm, got {spec!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise UsageError(f"--ball-start: must be finite, got {spec!r}")
    return x, y


def cmd_sweep(args) -> int:
    from rads_model.scene import load_scene
    from rads_model.sweep import SweepSettings, check_units, plan
    from rads_model.sweep_report import plot_map, record, summary, text_map, write_csv
    from rads_model.wave_surface import PeriodSettings

    scene = load_scene(args.scene)
    if scene.ball is None:
        raise UsageError(f"{args.scene}: the scene has no ball section: nothing to sweep")
    if scene.sequence is None:
        raise UsageError(f"{args.scene}: the scene has no sequence section (rows of servos to fire)")
    orders = parse_orders(args.orders, len(scene.sequence.rows))
    frequencies = parse_values(args.frequencies, "--frequencies")
    amplitudes = parse_values(args.amplitudes, "--amplitudes")
    start = None
    if args.ball_start:
        x_mm, y_mm = _point_mm(args.ball_start)
        start = (x_mm * 1e-3, y_mm * 1e-3)
    out = Path(args.out) if args.out else Path("runs") / time.strftime("sweep_%Y%m%d_%H%M%S")
    if out.exists() and any(out.iterdir()):
        raise UsageError(f"--out {out}: exists and is not empty")
    if args.check is not None and not 0 < args.check <= 1:
        raise UsageError(f"--check: a fraction in (0, 1], got {args.check:g}")
    if args.starts < 1:
        raise UsageError(f"--starts: at least 1 (starts per side of the box), got {args.starts}")
    settings = SweepSettings(duration_s=args.duration, ball_start_m=start, dt_s=args.dt_ms * 1e-3, edge=args.edge,
                             period=dataclasses.replace(PeriodSettings(), phases=args.phases, fidelity=args.fidelity),
                             starts_per_side=args.starts, start_box_m=args.start_box_mm * 1e-3)
    try:
        units = plan(scene, orders, frequencies, amplitudes, settings)
    except ValueError as error:  # an amplitude the servos cannot make, a frequency out of range
        raise UsageError(str(error)) from None
    total = sum(u.count for u in units)
    where = f"the Dask cluster at {args.scheduler}" if args.scheduler else f"{args.workers or 'all'} local worker(s)"
    if not args.json:
        print(f"[sweep] {scene.name}: {len(orders)} orders x {len(frequencies)} frequencies x {len(amplitudes)} "
              f"amplitudes = {total} settings of {args.duration:g} s in {len(units)} units on {where}; "
              f"{args.fidelity} surface, {args.phases} phases per period; {args.starts ** 2} starts in a "
              f"{args.start_box_mm:g} mm box at RK4 {args.dt_ms:g} ms, the nominal one at {args.dt_ms / 2:g} ms",
              file=sys.stderr, flush=True)
    began = time.monotonic()
    results = _run(units, args)
    wall = time.monotonic() - began
    check = None
    if args.check is not None:
        checked = _run(check_units(scene, results, args.check, settings, args.seed), args)
        check = _check_rows(results, checked)
    out.mkdir(parents=True, exist_ok=True)
    csv_path = write_csv(results, out / "regimes.csv").resolve()
    png = plot_map(results, out / "regimes.png", f"{scene.name}: ball regimes, {args.duration:g} s runs").resolve()
    (out / "summary.md").write_text(summary(results))
    report = {"scene": scene.name, "settings": total, "robust": sum(r.robust for r in results),
              "wall_s": round(wall, 3), "csv": str(csv_path), "png": str(png)}
    if check is not None:
        report["check"] = _write_check(check, out / "check.csv")
    if args.json:
        print(json.dumps({**report, "results": [record(r) for r in results]}))
        return 0
    print(text_map(results))
    print(f"\n{total} settings in {wall:.1f} s\ncsv: {csv_path}\npng: {png}")
    if check is not None:
        c = report["check"]
        print(f"check: {c['reproduced']} of {c['checked']} settings ({c['reproduced'] / c['checked']:.0%}) reproduce "
              f"their regime, each rebuilt alone at half the step (csv: {c['csv']})")
    return 0


def _run(units, args) -> list:
    from rads_model.sweep import SweepError, run_sweep

    with progress_bar(sum(u.count for u in units), sys.stderr, quiet=args.json) as bar:
        def progress(done: int, count: int, elapsed: float) -> None:
            bar.update(done - bar.n)

        try:
            return run_sweep(units, args.workers, progress, scheduler=args.scheduler)
        except SweepError as error:
            raise UsageError(f"--scheduler: {error}") from None


def _check_rows(results: list, checked: list) -> list[dict]:
    """One row per checked setting: the map's regime against the one rebuilt alone at half the step."""
    mapped = {(r.order, r.amplitude_deg, r.frequency_hz): r for r in results}
    rows = []
    for again in checked:
        first = mapped[again.order, again.amplitude_deg, again.frequency_hz]
        rows.append({"order": first.order_text, "amplitude_deg": first.amplitude_deg,
                     "frequency_hz": first.frequency_hz, "regime": first.regime, "agreement": round(first.agreement, 3),
                     "check_regime": again.regime, "check_agreement": round(again.agreement, 3),
                     "reproduced": int(again.regime == first.regime)})
    return rows


def _write_check(rows: list[dict], path: Path) -> dict:
    import csv

    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return {"checked": len(rows), "reproduced": sum(r["reproduced"] for r in rows), "csv": str(path.resolve())}


def register(commands) -> None:
    """Add ``sweep`` to the ``rads`` subcommands."""
    sweep = commands.add_parser(
        "sweep", help="the ball's regime map over row orders, frequencies and amplitudes",
        description="Run the headless ball simulation over a grid of travelling waves (row order, frequency, "
                    "amplitude) in parallel (local processes, or a Dask cluster), classify each run (follows the "
                    "wave, back and forth, static at an equilibrium, rolls back against the wave, leaves the "
                    "surface), give each setting the majority regime of its ensemble (starts in a box, and half "
                    "the step) with the fraction that agrees and write regimes.csv, a heat map regimes.png and summary.md (each order's "
                    "frequency bands per regime).  Lists: a comma list or start:stop:step.  A progress bar shows "
                    "on a terminal (not with --json).")
    sweep.add_argument("scene", help="scene YAML file with a ball and a sequence section")
    sweep.add_argument("--orders", default=DEFAULT_ORDERS, help=f"row firing orders (default {DEFAULT_ORDERS})")
    sweep.add_argument("--frequencies", default="0.1:5:0.1", help="wave frequencies in Hz (default 0.1:5:0.1)")
    sweep.add_argument("--amplitudes", default="10,15,20", help="wave amplitudes in deg (default 10,15,20)")
    sweep.add_argument("--ball-start", metavar="X,Y", help="ball start in mm (default: the scene's)")
    sweep.add_argument("--duration", type=positive_float, default=10.0, help="seconds per run (default 10)")
    sweep.add_argument("--out", help="output folder (default runs/sweep_<time>)")
    sweep.add_argument("--workers", type=int, help="local processes (default: the local cores)")
    sweep.add_argument("--scheduler", metavar="ADDRESS",
                       help="run on the Dask distributed cluster at this scheduler address (tcp://host:port) "
                            "instead of local processes; its workers need this package installed")
    sweep.add_argument("--json", action="store_true",
                       help="print one JSON object (the settings' rows, the file paths) instead of the text map; "
                            "no progress bar")
    sweep.add_argument("--fidelity", choices=[f for f in FIDELITIES if f != "geometric"], default="net_coarse",
                       help="surface level (default net_coarse)")
    sweep.add_argument("--phases", type=int, default=32, help="surfaces per wave period (default 32)")
    sweep.add_argument("--dt-ms", type=positive_float, default=2.0, help="ball integration step in ms (default 2)")
    sweep.add_argument("--edge", choices=["leave", "stop"], default="leave",
                       help="at the frame's edge the ball leaves the surface (default) or stops there")
    sweep.add_argument("--starts", type=int, default=3,
                       help="the ensemble: N x N ball starts in a box around the start (default 3: 9 starts)")
    sweep.add_argument("--start-box-mm", type=non_negative_float, default=10.0,
                       help="side of the box of starts in mm (default 10)")
    sweep.add_argument("--check", type=float, metavar="FRACTION",
                       help="then re-run this fraction of the settings (random), each alone and cold at half the "
                            "step, and report how many reproduce their regime (check.csv)")
    sweep.add_argument("--seed", type=int, default=0, help="seed of the --check draw (default 0)")
    sweep.set_defaults(handler=cmd_sweep)
