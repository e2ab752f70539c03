"""Which nodes a run needs, with which parameters: ``--sim`` or ``--driver``, tracking, recording or not.

Tracking: a scene with ``camera`` and ``ball`` sections gets the tracker node, fed in simulation by
the synthetic camera node (``rads_tracking.camera_node``, rendering the model's ball truth and
surface) or, with ``camera=DEVICE|VIDEO``, reading that camera or video itself (no synthetic camera
then; with ``driver``, tracking needs ``camera``).  The
tracker's calibration is the given file; without one, the simulated camera is calibrated at start
from a rendered frame of the scene's markers, exactly as ``rads calibrate`` does with a bench image
(so a simulated run carries a real calibration's error), or, for a scene without markers, from the
synthetic camera's known pose.  The generated calibration goes into the run's work directory and,
with a recording, into the bag's run info.

Every run gets the stack's Fast DDS profile (``FASTRTPS_DEFAULT_PROFILES_FILE``, unless the user
set one): a 16 MiB shared-memory segment and 4 MiB UDP socket buffers, without which a 640x480
bgr8 frame (0.9 MB) does not fit Fast DDS's default 512 KiB segment and about half the frames of
a best-effort image stream are lost.
"""

from __future__ import annotations

import atexit
import json
import math
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

from rads_model.scene import Scene

from .launcher import NodeSpec
from .node_selection import select_nodes

#: The stack's Fast DDS participant profile: the builtin transports (shared memory, UDPv4), larger.
FAST_DDS_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<!-- rads launch: room for camera images (a 640x480 bgr8 frame is 0.9 MB) -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>rads_shm</transport_id>
      <type>SHM</type>
      <segment_size>16777216</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>rads_udp</transport_id>
      <type>UDPv4</type>
      <sendBufferSize>4194304</sendBufferSize>
      <receiveBufferSize>4194304</receiveBufferSize>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="rads_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>rads_shm</transport_id>
        <transport_id>rads_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
"""
PROFILE_VARIABLE = "FASTRTPS_DEFAULT_PROFILES_FILE"


@dataclass(frozen=True)
class StackOptions:
    scene_path: Path
    driver: bool = False  # False: the model node stands in for the hardware (plant mode)
    record_dir: Optional[Path] = None
    port: Optional[str] = None
    model_rate_hz: float = 100.0
    sequencer: bool = True
    fidelity: str = "auto"  # the model node's surface level (auto: a net level for a scene with a ball)
    tracking: bool = True  # camera and tracker nodes when the scene has camera and ball sections
    camera: Optional[str] = None  # a camera device or video file the tracker reads (no synthetic camera)
    calibration: Optional[Path] = None  # the tracker's calibration (default: calibrate the simulated camera)
    record_images: bool = False  # also record /camera/image_raw
    work_dir: Optional[Path] = None  # generated files (default: a temporary directory removed at exit)
    foxglove_port: Optional[int] = None  # serve the topics to Foxglove on this port (rads.foxglove_node)
    nodes: Optional[tuple[str, ...]] = None  # start only these nodes (rads.node_selection); None: all
    use_sim_time: bool = False  # every node on /clock time
    # simulated bench (no driver): the plant owns time (rads_model.sim_clock) and every node runs on it
    sim_clock: bool = True
    real_time_factor: float = 1.0  # simulated seconds per wall second to aim for (0: as fast as possible)
    lockstep: bool = True  # the plant steps on only once the loop's nodes acted (rads_model.lockstep; simulation)
    sim_duration_s: Optional[float] = None  # the plant ends the run after this much simulated time
    recorder_parameters: dict = field(default_factory=dict)  # split files, compression (rads.record_options)
    targets_mm: tuple = ()  # closed-loop ball positioning: successive (x, y) targets, mm (needs tracking)
    segments: tuple = ()  # the sequencer's program: ORDER:AMPLITUDE_DEG:FREQUENCY_HZ:DURATION_S each


@dataclass
class StackPlan:
    specs: list[NodeSpec]
    notes: list[str] = field(default_factory=list)  # what the launcher decided, for the log


def _temporary_dir() -> Path:
    path = Path(tempfile.mkdtemp(prefix="rads_run_"))
    atexit.register(shutil.rmtree, path, True)
    return path


def _tracking_specs(scene: Scene, options: StackOptions, scene_file: str) -> tuple[list[NodeSpec], list[str], dict]:
    """Camera and tracker nodes, the notes for the log, and what the bag's run info gets."""
    if not options.tracking or scene.camera is None:
        if options.camera or options.calibration:
            what = "--no-camera" if not options.tracking else "the scene has no camera section"
            raise ValueError(f"{options.scene_path}: camera: --camera/--calibration given, but {what}")
        return [], [], {}
    if scene.ball is None:
        return [], [f"{scene.name} has a camera but no ball section: no tracker"], {}
    if options.driver and options.camera is None:
        return [], ["--driver without --camera: no tracker (the synthetic camera stands in for the camera in "
                    "simulation only; give --camera DEVICE --calibration CAL.yaml)"], {}
    from rads_tracking.calibration import load_calibration, save_calibration

    notes = []
    if options.calibration is not None:
        calibration = load_calibration(options.calibration)
        path, how = Path(options.calibration).resolve(), f"{options.calibration} (given)"
        size = (calibration.camera.width_px, calibration.camera.height_px)
        if options.camera is None and size != (scene.camera.width_px, scene.camera.height_px):
            raise ValueError(f"{options.calibration}: the calibration is for {size[0]}x{size[1]} px images, the "
                             f"scene's camera renders {scene.camera.width_px}x{scene.camera.height_px}")
    elif options.camera is not None:
        raise ValueError(f"--camera {options.camera} needs --calibration CAL.yaml "
                         f"(rads calibrate IMAGE --scene {options.scene_path} --out CAL.yaml)")
    else:
        from rads_tracking.live import calibrate_simulated

        calibration, how = calibrate_simulated(scene)
        path = (options.work_dir or _temporary_dir()) / "calibration_sim.yaml"
        save_calibration(calibration, path)
        notes.append(f"no --calibration: calibrated the simulated camera from {how}: {path}")
    specs = []
    if options.camera is None:
        specs.append(NodeSpec("rads_camera", "rads_tracking.camera_node", {"scene": scene_file}))
        notes.append(f"synthetic camera {scene.camera.width_px}x{scene.camera.height_px} at {scene.camera.fps:g} fps "
                     f"on /camera/image_raw")
    else:
        notes.append(f"the tracker reads {options.camera} itself (no synthetic camera)")
    tracker = {"scene": scene_file, "calibration": str(path)}
    if options.camera is not None:
        tracker["camera"] = options.camera
        if options.record_dir is not None:
            tracker["wait_for_subscribers"] = 1  # a video's first frames reach the bag
    specs.append(NodeSpec("rads_tracker", "rads_tracking.node", tracker))
    run_info = {"camera": options.camera or "synthetic", "calibration": how,
                "calibration_yaml": Path(path).read_text()}
    return specs, notes, run_info


def plan_stack(scene: Scene, options: StackOptions) -> StackPlan:
    from rads_model.surface import surface_level

    scene_file = str(options.scene_path.resolve())
    fidelity = surface_level(scene, options.fidelity)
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
                               "fidelity": fidelity}))
    else:
        specs.append(NodeSpec("rads_model", "rads_model.node",
                              {"scene": scene_file, "mode": "plant", "rate_hz": options.model_rate_hz,
                               "fidelity": fidelity}))
    tracking, notes, tracking_info = _tracking_specs(scene, options, scene_file)
    specs += tracking
    if options.record_images and not tracking:
        raise ValueError("--record-images: this run has no camera")
    if options.record_dir is not None:
        from .recorder import DEFAULT_TOPICS, IMAGE_TOPIC

        command_subscribers += 1
        run_info = {"mode": "driver" if options.driver else "sim", "scene_name": scene.name,
                    "fidelity": fidelity,
                    "model_rate_hz": options.model_rate_hz, "host": os.uname().nodename}
        if tracking_info:
            run_info["tracking"] = tracking_info
        recorder = {"bag": str(options.record_dir), "scene": scene_file, "run_info": json.dumps(run_info),
                    **options.recorder_parameters}
        if options.record_images:
            recorder["topics"] = DEFAULT_TOPICS + [IMAGE_TOPIC]
            notes.append(f"recording {IMAGE_TOPIC} too")
        specs.append(NodeSpec("rads_recorder", "rads.recorder", recorder, stops_last=True))
    sequencer = {"scene": scene_file, "wait_for_subscribers": command_subscribers}
    if options.targets_mm:
        if not tracking or not options.sequencer or scene.sequence is None:
            raise ValueError(f"{options.scene_path}: --target needs the sequencer and ball tracking "
                             "(camera and ball sections, no --no-camera)")
        sequencer.update(closed_loop=True, target_mm=[float(v) for xy in options.targets_mm for v in xy])
        notes.append("closed loop: the sequencer positions the ball at " +
                     ", then ".join(f"({x:g}, {y:g}) mm" for x, y in options.targets_mm))
        if not options.driver:  # the loop acts on the simulated ball: it must keep up with the clock
            model = next(spec for spec in specs if spec.name == "rads_model")
            model.parameters["surface_process"] = True
    if options.segments:
        if options.targets_mm:
            raise ValueError("--program and --target: the closed loop chooses the waves itself")
        sequencer["segments"] = list(options.segments)
    if options.sequencer and scene.sequence is not None:
        specs.append(NodeSpec("rads_sequencer", "rads_control.node", sequencer))
    if options.foxglove_port is not None:
        specs.append(NodeSpec("rads_foxglove", "rads.foxglove_node", {"port": options.foxglove_port,
                                                                      "scene": scene_file}))
    # the plant owns time when it simulates, unless a real device is in the loop (a driver, a camera)
    simulated = not options.driver and options.camera is None and options.sim_clock
    if simulated:
        notes.append(_own_time(specs, options))
    if options.use_sim_time or simulated:
        for spec in specs:
            spec.parameters["use_sim_time"] = True
    return select_nodes(StackPlan(specs, notes), options.nodes)


#: The nodes that act on each step of the loop, in lockstep: the plant waits for them.
LOCKSTEP_NODES = ("rads_sequencer", "rads_camera", "rads_tracker", "rads_recorder")


def check_real_time_factor(value: float) -> float:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
        raise ValueError(f"--rate must be a number >= 0 (0: as fast as possible), got {value!r}")
    return float(value)


def _own_time(specs: list[NodeSpec], options: StackOptions) -> str:
    """The plant owns the simulated time: its parameters, and the lockstep nodes'; the note for the log."""
    factor = check_real_time_factor(options.real_time_factor)
    model = next(spec for spec in specs if spec.name == "rads_model")
    model.parameters.update(sim_clock=True, real_time_factor=factor, lockstep=options.lockstep)
    model.parameters.pop("surface_process", None)  # on its own time the plant never falls behind the clock
    if options.sim_duration_s is not None:
        model.parameters["sim_duration_s"] = float(options.sim_duration_s)
        model.ends_run = True
    pace = "as fast as possible" if factor == 0 else f"at {factor:g} x real time"
    if not options.lockstep:
        return f"simulated time: the plant publishes /clock, {pace}"
    loop = [spec for spec in specs if spec.name in LOCKSTEP_NODES]
    model.parameters["lockstep_nodes"] = [spec.name for spec in loop] or [""]
    for spec in loop:
        spec.parameters["lockstep"] = True
    if not options.targets_mm:  # open loop: nothing waits for the fixes, the tracker may work beside the plant
        model.parameters["lockstep_slack_topics"] = ["/camera/image_raw"]
    return f"simulated time in lockstep with {', '.join(spec.name for spec in loop) or 'no other node'}, {pace}"


def join_loop(specs: list[NodeSpec], spec: NodeSpec) -> NodeSpec:
    """``spec``, a node a launch script adds to a planned stack, made part of it: on the plan's
    simulated time, and in its lockstep loop if the plan has one (the node must take part:
    ``rads_model.sim_clock.LockstepParticipant``, as the recorder does).  Returns ``spec``."""
    model = next((s for s in specs if s.name == "rads_model"), None)
    if model is None or not model.parameters.get("sim_clock"):
        return spec  # a run on the wall clock: nothing to join
    spec.parameters["use_sim_time"] = True
    if model.parameters.get("lockstep"):
        spec.parameters["lockstep"] = True
        model.parameters["lockstep_nodes"] = [n for n in model.parameters.get("lockstep_nodes", []) if n] + [spec.name]
    return spec


def node_specs(scene: Scene, options: StackOptions) -> list[NodeSpec]:
    return plan_stack(scene, options).specs


_profile_path: Optional[Path] = None


def fast_dds_profile() -> Path:
    """The stack's Fast DDS profile file, written once per process (removed at exit)."""
    global _profile_path
    if _profile_path is None or not _profile_path.exists():
        path = _temporary_dir() / "fastdds_profile.xml"
        path.write_text(FAST_DDS_PROFILE)
        _profile_path = path
    return _profile_path


def ros_environment(domain_id: Optional[int], localhost_only: bool = True) -> dict[str, str]:
    """The nodes' environment: the domain, discovery on localhost or the subnet (``--network``), the profile."""
    env = dict(os.environ)
    if domain_id is not None:
        if not 0 <= domain_id <= 232:
            raise ValueError(f"--domain-id must lie in 0..232, got {domain_id}")
        env["ROS_DOMAIN_ID"] = str(domain_id)
    # --network overrides an inherited LOCALHOST (multicast on every interface; rads.node_selection)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST" if localhost_only else "SUBNET"
    env.setdefault("PYTHONUNBUFFERED", "1")
    env.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")
    # one BLAS thread per node: the nodes already share the cores, and the net solve's
    # small sparse factorizations run faster single-threaded (benchmarks/bench_net.py)
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    # camera images need more room than Fast DDS's defaults (the module docstring)
    if not env.get(PROFILE_VARIABLE):
        env[PROFILE_VARIABLE] = str(fast_dds_profile())
    return env
