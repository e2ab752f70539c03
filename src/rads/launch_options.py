"""``rads launch`` options of a stack split over hosts (``--nodes``), on sim time, with split bags;
and launch scripts (``rads launch x.py ARGS`` runs the script with ARGS, as ``python x.py ARGS``)."""

from __future__ import annotations

import argparse
import runpy
import sys
from pathlib import Path

from .cli_common import UsageError
from .node_selection import parse_nodes
from .record_options import record_parameters


def add_multihost_options(launch: argparse.ArgumentParser) -> None:
    launch.add_argument("--nodes", metavar="NAME[,NAME...]",
                        help="start only these nodes of the plan (driver, model, camera, tracker, sequencer, "
                             "recorder), e.g. --nodes driver on the bench PC and --nodes model,sequencer,recorder on "
                             "the workstation, both with --network and the same --domain-id")
    launch.add_argument("--use-sim-time", action="store_true",
                        help="every node takes its time from /clock (rads bag play --clock)")


def multihost_options(args) -> dict:
    """The ``StackOptions`` fields for the options above and the recorder's split options."""
    recorder = record_parameters(args)
    recorder.pop("use_sim_time", None)  # every node gets it (StackOptions.use_sim_time)
    if recorder and not args.record:
        given = ", ".join(f"--{name.removesuffix('_s').replace('_', '-')}" for name in recorder)
        raise UsageError(f"{given}: only with --record DIR")
    return {"nodes": parse_nodes(args.nodes) if args.nodes is not None else None,
            "use_sim_time": args.use_sim_time, "recorder_parameters": recorder}


def is_launch_script(argv: list[str]) -> bool:
    return len(argv) >= 2 and argv[0] == "launch" and argv[1].endswith(".py")


def run_launch_script(path: Path, arguments: list[str]) -> int:
    """Run a launch script as ``__main__`` with ``arguments``; its exit status."""
    if not path.is_file():
        raise UsageError(f"{path}: no such launch script")
    saved = sys.argv
    sys.argv = [str(path), *arguments]
    try:
        runpy.run_path(str(path), run_name="__main__")
    except SystemExit as done:
        code = done.code
        if code is None or isinstance(code, int):
            return code or 0
        print(code, file=sys.stderr)
        return 1
    finally:
        sys.argv = saved
    return 0
