#!/usr/bin/env python3
"""A launch script: the simulated 11x15 bench with a standing wave, its servo states recorded.

Run: ``rads launch examples/standing_wave.py --duration 10 --record runs/standing``, or the same
with ``.venv/bin/python examples/standing_wave.py``.  ``--help`` lists the options.

It shows the launch-script API: ``plan_stack`` gives the nodes ``rads launch`` would start for a
scene (as ``NodeSpec`` objects: name, module, parameters); the script changes their parameters,
adds a node of its own (``join_loop`` puts it on the plan's simulated time and in its lockstep
loop), and ``run_launch`` starts, supervises and stops them as ``rads launch`` does (Ctrl-C or the
duration, here wall seconds; the recorder last).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from rads.launcher import NodeSpec, run_launch
from rads.stack import StackOptions, join_loop, plan_stack, ros_environment
from rads_model.scene import load_scene

SCENE = Path(__file__).resolve().parent.parent / "scenes" / "lattice_11x15_ball.yaml"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scene", type=Path, default=SCENE, help="scene with a sequence section")
    parser.add_argument("--frequency", type=float, default=0.8, help="wave frequency [Hz] (default 0.8)")
    parser.add_argument("--record", type=Path, help="bag of /rads/servo/state and /rads/servo/command to write")
    parser.add_argument("--duration", type=float, help="stop after S seconds (default: until Ctrl-C)")
    parser.add_argument("--domain-id", type=int, help="ROS_DOMAIN_ID (default: inherited)")
    args = parser.parse_args()

    scene = load_scene(args.scene)
    # the simulated stack without camera and tracker: the model as plant, the sequencer
    specs = plan_stack(scene, StackOptions(args.scene, tracking=False)).specs
    sequencer = next(spec for spec in specs if spec.name == "rads_sequencer")
    sequencer.parameters.update(pattern="standing", frequency_hz=args.frequency)
    if args.record is not None:
        if args.record.exists():
            parser.error(f"--record {args.record}: exists already")
        recorder = NodeSpec("rads_recorder", "rads.recorder",
                            {"bag": str(args.record), "scene": str(args.scene.resolve()),
                             "topics": ["/rads/servo/state", "/rads/servo/command"],
                             "run_info": json.dumps({"mode": "sim", "scene_name": scene.name})},
                            stops_last=True)
        # on the plant's simulated time, in its lockstep loop: the plant waits for it, so it has every command
        specs.append(join_loop(specs, recorder))
    return run_launch(specs, args.duration, ros_environment(args.domain_id))


if __name__ == "__main__":
    sys.exit(main())
