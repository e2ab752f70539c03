"""Inverse design of servo angles through the lattice net."""

from __future__ import annotations

import dataclasses
import math
import re
import subprocess
import sys

import numpy as np
import pytest

from conftest import SCENES
from rads_model.lattice_model import LatticeModel
from rads_model.scene import load_scene
from rads_model.servo_design import ServoDesignError, design_servos, profile_target
from rads_model.surface import net_for_scene, pitch_mm

BALL = SCENES / "lattice_11x15_ball.yaml"


WANTED_DEG = {"row1_left": 48.0, "row1_centre": 40.0, "row1_right": 20.0, "row0_centre": 35.0}


def _reachable_map():
    """The ball bench with the calibrated pitch law (the scene file keeps the paper's for its camera
    and marker layout), the heights the wanted servo angles give, and the heights at the start."""
    scene = dataclasses.replace(load_scene(BALL), pitch_law=None)
    net = net_for_scene(scene)
    model = LatticeModel(scene)
    start = net.solve(pitch_mm(scene, model.cell_angles_rad)).heights_mm
    model.command({name: math.radians(angle) for name, angle in WANTED_DEG.items()})
    return scene, net.solve(pitch_mm(scene, model.cell_angles_rad)).heights_mm, start


def test_a_reachable_height_map_is_recovered():
    scene, goal, start = _reachable_map()
    wanted = WANTED_DEG
    design = design_servos(scene, lambda _x, _y: goal)
    assert design.rms_mm < 0.5 * float(np.sqrt(np.mean((start - goal) ** 2)))
    # row1_centre (40 deg) and row1_right (20 deg) leave the cell centres within a mm of where other
    # angles do (a row takes that much extra length, or lack of it, by rocking its cells at their
    # joints), and so, on the suspended side, does row0_centre (35 deg): solved warm along the fit,
    # the net settles on branches where 7 deg less fits the map as well (0.32 against 0.37 mm RMS).
    # Only the servo that shapes the map is recovered.
    assert design.servo_deg["row1_left"] == pytest.approx(wanted["row1_left"], abs=1.0)
    # the Jacobian takes no solve of its own (one per servo would be 9): one solve per evaluation
    # of the fit (30 at most), and at most one more for the result
    assert design.solves <= 31
    lower, upper = scene.expanding_limits_deg(scene.actuator("row1_left"))
    assert all(lower <= angle <= upper for angle in design.servo_deg.values())


def test_a_reachable_height_map_is_recovered_within_half_a_mm():
    scene, goal, _ = _reachable_map()
    assert design_servos(scene, lambda _x, _y: goal).rms_mm < 0.5


def test_profile_target_is_the_same_on_every_row():
    target = profile_target(np.array([0.0, 100.0]), np.array([0.0, -10.0]))
    x = np.array([[50.0, 150.0], [60.0, 150.0]])
    heights = target(x, np.zeros_like(x))
    # one frame for all rows: along x from the lattice's low-x side
    assert heights[0, 0] == 0.0 and heights[0, 1] == pytest.approx(-10.0) and heights[1, 0] == pytest.approx(-1.0)


def test_a_scene_without_servos_is_refused():
    with pytest.raises(ServoDesignError, match="no expanding servos"):
        design_servos(load_scene(SCENES / "strand_12.yaml"), lambda x, _y: np.zeros_like(x))


def test_design_command_on_the_ball_bench(tmp_path):
    dip = tmp_path / "dip.txt"  # a groove along x, deepest in the middle: what expanding servos can make
    x = np.linspace(0.0, 530.0, 12)
    dip.write_text("\n".join(f"{a:.1f} {-8.0 * math.sin(math.pi * a / 530.0):.3f}" for a in x))
    png = tmp_path / "design.png"
    result = subprocess.run([sys.executable, "-m", "rads.cli", "design", "--target", str(dip), "--scene", str(BALL),
                             "--out", str(png)], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert "[design]" not in result.stderr  # stderr is a pipe: no progress bar
    rms = float(re.search(r"RMS ([\d.]+) mm", result.stdout).group(1))
    flat_rms = math.sqrt(np.mean([(8.0 * math.sin(math.pi * a / 530.0)) ** 2 for a in np.linspace(0, 530, 15)]))
    assert rms < 0.9 * flat_rms  # better than leaving the servos where they start (the flat skin)
    assert len(re.findall(r"^row\d_\w+\s+[\d.]+$", result.stdout, re.M)) == 9
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_an_upward_bump_is_approached_within_what_the_lattice_can_take():
    """The suspended bench cannot raise its skin much: the fit pushes neighbouring servos apart until
    the cells between them cannot follow.  The design stays on what the lattice can take and still
    beats leaving the servos where they start."""
    scene = load_scene(BALL)
    span = 530.0  # the x span of the frame, mm
    x = np.linspace(0.0, span, 30)
    target = profile_target(x, 5.0 * np.sin(np.pi * x / span))
    design = design_servos(scene, target)
    model = LatticeModel(scene)
    model.command({name: math.radians(angle) for name, angle in design.servo_deg.items()})  # raises if not
    flat = net_for_scene(scene).solve(pitch_mm(scene, LatticeModel(scene).cell_angles_rad))
    start_miss = flat.heights_mm - target(flat.positions_mm[..., 0], flat.positions_mm[..., 1])
    assert design.rms_mm < 0.9 * math.sqrt(np.mean(start_miss ** 2))
