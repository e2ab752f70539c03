"""Which nodes a run needs, with which parameters: ``--sim`` or ``--driver``, recording or not."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

from rads_model.scene import Scene

from .launcher import NodeSpec


@dataclass(frozen=True)
class StackOptions:
    scene_path: Path
    driver: bool = False  # False: the model node stands in for the hardware (plant mode)
    record_dir: Optional[Path] = None
    port: Optional[str] = None
    model_rate_hz: float = 100.0
    sequencer: bool = True
    fidelity: str = "geometric"  # the model node's surface level


def node_specs(scene: Scene, options: StackOptions) -> list[NodeSpec]:
    scene_file = str(options.scene_path.resolve())
    specs = []
    command_subscribers = 1  # the plant-mode model, or the driver
    if options.driver:
        if scene.servo_bus is None and options.port is None:
            raise ValueError(f"{options.scene_path}: servo_bus: --driver needs a servo_bus section or --port")
        driver = {"scene": scene_file}
        if options.port:
            driver["port"] = options.port
        specs.append(NodeSpec("rads_driver", "rads_driver.node", driver))
        specs.append(NodeSpec("rads_model", "rads_model.node",
                              {"scene": scene_file, "mode": "predictor", "rate_hz": options.model_rate_hz,
                               "fidelity": options.fidelity}))
    else:
        specs.append(NodeSpec("rads_model", "rads_model.node",
                              {"scene": scene_file, "mode": "plant", "rate_hz": options.model_rate_hz,
                               "fidelity": options.fidelity}))
    if options.record_dir is not None:
        command_subscribers += 1
        run_info = {"mode": "driver" if options.driver else "sim", "scene_name": scene.name,
                    "fidelity": options.fidelity,
                    "model_rate_hz": options.model_rate_hz, "host": os.uname().nodename}
        specs.append(NodeSpec("rads_recorder", "rads.recorder",
                              {"bag": str(options.record_dir), "scene": scene_file, "run_info": json.dumps(run_info)},
                              stops_last=True))
    if options.sequencer and scene.sequence is not None:
        specs.append(NodeSpec("rads_sequencer", "rads_control.node",
                              {"scene": scene_file, "wait_for_subscribers": command_subscribers}))
    return specs


def ros_environment(domain_id: Optional[int], localhost_only: bool = True) -> dict[str, str]:
    env = dict(os.environ)
    if domain_id is not None:
        if not 0 <= domain_id <= 232:
            raise ValueError(f"--domain-id must lie in 0..232, got {domain_id}")
        env["ROS_DOMAIN_ID"] = str(domain_id)
    if localhost_only:
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("PYTHONUNBUFFERED", "1")
    env.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")
    # one BLAS thread per node: the nodes already share the cores, and the net solve's
    # small banded factorizations run faster single-threaded (benchmarks/bench_net.py)
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    return env
