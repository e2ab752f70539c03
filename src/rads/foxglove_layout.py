"""A Foxglove layout for a scene: the 3D surface and ball, servo command vs state, diagnostics.

Built with the ``foxglove-sdk`` layout types (``foxglove.layouts``), so the file
is in the format Foxglove imports (Layouts, Import from file).  Three panels:

- 3D, following the ``rads_lattice`` frame, looking down at the lattice centre
  at an angle: the surface cloud ``/rads/model/surface`` (points coloured by
  height z), the scene entities ``/rads/foxglove/scene`` (the surface mesh, the
  model's ball and the tracked ball) and a 10 cm grid in the lattice plane;
- Plot: commanded (dashed) and measured or predicted (solid) angle in radians of
  the first servo of each sequence row (the first three servos of a scene
  without a sequence), as ``position[i]`` of ``/rads/servo/command`` and
  ``/rads/servo/state``, ``i`` the servo's place in the scene's actuator list
  (the order of the joint names in both messages);
- Diagnostics summary of ``/diagnostics`` (driver, tracker).

``tools/foxglove_layout.json`` is this layout for the 11x15 ball bench.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import foxglove.layouts as fl
import numpy as np

from rads_model.scene import Scene, load_scene

from .cli_common import DEFAULT_SCENE, PROJECT_ROOT
from .foxglove_scene import SCENE_TOPIC, SURFACE_TOPIC

SHIPPED_LAYOUT = PROJECT_ROOT / "tools" / "foxglove_layout.json"
FRAME = "rads_lattice"
COMMAND_TOPIC = "/rads/servo/command"
STATE_TOPIC = "/rads/servo/state"
DIAGNOSTICS_TOPIC = "/diagnostics"
SERIES_COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b")


def plotted_servos(scene: Scene, count: int = 3) -> list[tuple[str, int]]:
    """(servo name, index in the joint arrays) of the servos the plot shows."""
    names = [a.name for a in scene.actuators]
    chosen = [row[0] for row in scene.sequence.rows] if scene.sequence is not None else names[:count]
    return [(name, names.index(name)) for name in chosen[:len(SERIES_COLOURS)]]


def _plot(scene: Scene) -> fl.PlotPanel:
    series = []
    for (name, index), colour in zip(plotted_servos(scene), SERIES_COLOURS):
        series.append(fl.PlotSeries(value=f"{COMMAND_TOPIC}.position[{index}]", label=f"{name} command",
                                    color=colour, line_style="dashed", timestamp_method="receiveTime"))
        series.append(fl.PlotSeries(value=f"{STATE_TOPIC}.position[{index}]", label=f"{name} state",
                                    color=colour, timestamp_method="receiveTime"))
    return fl.PlotPanel(title="Servo angles: command (dashed) vs state [rad]", config=fl.PlotConfig(
        paths=series, show_legend=True, legend_display="top", x_axis_val="timestamp", is_synced=True,
        y_axis_label="angle [rad]", time_window_mode="sliding", following_view_width=20.0))


def _three_dee(scene: Scene) -> fl.ThreeDeePanel:
    from rads_model.surface import cell_centres_m

    shape = (scene.lattice.rows, scene.lattice.cols)
    centres = cell_centres_m(scene, np.full(shape, scene.cell.initial_angle_rad))
    centre = tuple(round(float(v), 3) for v in centres.reshape(-1, 3).mean(axis=0))  # mm are enough
    span = float(np.ptp(centres[..., 0]) + np.ptp(centres[..., 1]))
    return fl.ThreeDeePanel(title="Surface and ball", config=fl.ThreeDeeConfig(
        follow_tf=FRAME, fixed_frame=FRAME, follow_mode="follow-pose",
        camera_state=fl.ThreeDeeCameraState(distance=round(max(0.3, 1.2 * span), 2), perspective=True, phi=50.0,
                                            theta_offset=-30.0, target_offset=centre),
        topics={
            SURFACE_TOPIC: fl.BaseRendererPointCloudTopicSettings(
                visible=True, point_size=8.0, color_mode="colormap", color_map="turbo", color_field="z"),
            SCENE_TOPIC: fl.BaseRendererSceneUpdateTopicSettings(visible=True),
        },
        layers={"grid": fl.BaseRendererGridLayerSettings(
            layer_id="foxglove.Grid", instance_id="grid", frame_id=FRAME, visible=True, size=1.0,
            divisions=10.0, position=(centre[0], centre[1], 0.0))}))


def build_layout(scene: Scene) -> fl.Layout:
    diagnostics = fl.DiagnosticsSummaryPanel(title="Diagnostics", config=fl.DiagnosticsSummaryConfig(
        topic_to_render=DIAGNOSTICS_TOPIC, sort_by_level=True))
    side = fl.SplitContainer(direction="column", items=[fl.SplitItem(proportion=2, content=_plot(scene)),
                                                        fl.SplitItem(proportion=1, content=diagnostics)])
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=3, content=_three_dee(scene)), fl.SplitItem(proportion=2, content=side)]))


def layout_json(scene: Scene) -> str:
    return json.dumps(json.loads(build_layout(scene).to_json()), indent=2) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rads.foxglove_layout", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scene", default=str(DEFAULT_SCENE), help="scene YAML file (default: the 11x15 ball bench)")
    parser.add_argument("--out", help="layout file to write (default: standard output)")
    args = parser.parse_args(argv)
    try:
        text = layout_json(load_scene(args.scene))
    except ValueError as error:
        print(f"rads: error: {error}", file=sys.stderr)
        return 2
    if args.out:
        Path(args.out).write_text(text)
        print(f"wrote {args.out}")
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
