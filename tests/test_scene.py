"""Scene files: shipped scenes load; invalid ones fail naming file, field and reason."""

import math

import numpy as np

import pytest

from conftest import SCENES
from rads_model.lattice_model import LatticeModel, UnknownServoError
from rads_model.scene import SceneError, load_scene, parse_scene

MINIMAL = """
name: tiny
lattice: {rows: 2, cols: 3}
cell: {side_mm: 35, thickness_mm: 6, backlash_mm: 3.5}
actuators:
  - {name: s1, id: 1, cell: [0, 0]}
"""


@pytest.mark.parametrize("path", sorted(SCENES.glob("*.yaml")), ids=lambda p: p.name)
def test_every_shipped_scene_loads_and_predicts(path):
    scene = load_scene(path)
    model = LatticeModel(scene)
    assert model.cell_angles_rad.shape == (scene.lattice.rows, scene.lattice.cols)


def test_shipped_benches_match_the_paper():
    ball = load_scene(SCENES / "lattice_11x15_ball.yaml")
    assert (ball.lattice.rows, ball.lattice.cols) == (11, 15)
    assert len(ball.expanding_actuators) == 9 and len({a.cell[0] for a in ball.actuators}) == 3
    assert ball.cell.backlash_mm / ball.cell.side_mm == pytest.approx(0.1)
    firmware = load_scene(SCENES / "bench_3x3_firmware.yaml")
    assert sorted(a.id for a in firmware.actuators if a.kind == "expanding") == [9, 10, 11, 12, 13, 14, 15]
    assert sum(a.kind == "linear" for a in firmware.actuators) == 9
    assert load_scene(SCENES / "strand_12.yaml").lattice.rows == 1


def test_minimal_scene_defaults():
    scene = parse_scene(MINIMAL)
    assert scene.cell.angle_max_deg == 60.0 and scene.angle_law.slope_deg == 70.0
    assert scene.boundary.x_min == "free" and scene.ball is None
    assert scene.joint_limits_si(scene.actuators[0]) == (0.0, pytest.approx(math.radians(60)))


@pytest.mark.parametrize("replace, extra, field, reason", [
    ("rows: 2", "rows: 0", "lattice.rows", "must be >= 1"),
    ("rows: 2", "rows: two", "lattice.rows", "must be an integer"),
    ("side_mm: 35", "side_mm: .nan", "cell.side_mm", "finite"),
    ("side_mm: 35", "side_mm: -1", "cell.side_mm", "> 0"),
    ("cell: [0, 0]", "cell: [5, 0]", "actuators[0].cell", "outside the 2x3 lattice"),
    ("cell: [0, 0]", "cell: [0]", "actuators[0].cell", "list of 2 items"),
    ("id: 1,", "id: 1, colour: red,", "actuators[0].colour", "unknown key"),
    ("name: tiny", "name: tiny\nshape: round", "shape", "unknown key"),
    ("cell: {side_mm: 35,", "cell: {", "cell.side_mm", "required field is missing"),
    ("id: 1,", "id: 1, kind: rotary,", "actuators[0].kind", "must be one of"),
    ("id: 1,", "id: 1, min_deg: 10, max_deg: 70,", "actuators[0].min_deg", "within the cell's angle limits"),
    ("id: 1,", "id: 1, kind: linear,", "actuators[0].min_mm", "need min_mm and max_mm"),
])
def test_invalid_scenes_name_the_field(tmp_path, replace, extra, field, reason):
    assert replace in MINIMAL
    path = tmp_path / "bad.yaml"
    path.write_text(MINIMAL.replace(replace, extra, 1))
    with pytest.raises(SceneError) as info:
        load_scene(path)
    assert info.value.source == str(path)
    assert info.value.field == field
    assert reason in info.value.reason
    assert str(path) in str(info.value) and field in str(info.value)


def test_duplicate_servos_and_locks_on_driven_cells(tmp_path):
    text = MINIMAL + "  - {name: s1, id: 2, cell: [1, 1]}\n"
    with pytest.raises(SceneError, match=r"actuators\[1\]\.name: duplicate servo name"):
        parse_scene(text)
    text = MINIMAL + "locks:\n  - {cell: [0, 0], angle_deg: 20}\n"
    with pytest.raises(SceneError, match=r"locks\[0\]\.cell: cell \[0, 0\] is already held by actuators\[0\]"):
        parse_scene(text)
    text = MINIMAL + "locks:\n  - {cell: [1, 1], angle_deg: 75}\n"
    with pytest.raises(SceneError, match=r"locks\[0\]\.angle_deg"):
        parse_scene(text)


def test_yaml_problems_are_reported_with_the_line(tmp_path):
    path = tmp_path / "broken.yaml"
    path.write_text("name: a\nname: b\n")
    with pytest.raises(SceneError, match=r"broken.yaml: line 2: invalid YAML: duplicate key 'name'"):
        load_scene(path)
    path.write_text("name: [unclosed\n")
    with pytest.raises(SceneError, match="invalid YAML"):
        load_scene(path)
    path.write_text("- just\n- a list\n")
    with pytest.raises(SceneError, match="<root>: must be a mapping"):
        load_scene(path)
    with pytest.raises(SceneError, match="cannot read"):
        load_scene(tmp_path / "missing.yaml")


def test_unsafe_yaml_tags_are_refused():
    with pytest.raises(SceneError, match="invalid YAML"):
        parse_scene("name: !!python/object/apply:os.system ['true']\n")


def test_model_rejects_unknown_servo_names():
    model = LatticeModel(parse_scene(MINIMAL))
    with pytest.raises(UnknownServoError, match="unknown servo 'nope'.*s1"):
        model.command({"nope": 0.2})


def test_model_reset_forgets_the_history_as_a_new_model():
    """With backlash the cells' angles depend on the path; after ``reset`` a command gives what
    it gives a model built fresh, not what it gives after the earlier commands."""
    scene = load_scene(SCENES / "lattice_11x15_ball.yaml")
    model = LatticeModel(scene)
    model.command({"row1_centre": math.radians(48)})
    model.command({"row1_centre": math.radians(35)})
    after_history = model.cell_angles_rad.copy()
    model.reset()
    np.testing.assert_array_equal(model.cell_angles_rad, LatticeModel(scene).cell_angles_rad)
    model.command({"row1_centre": math.radians(35)})
    fresh = LatticeModel(scene)
    fresh.command({"row1_centre": math.radians(35)})
    np.testing.assert_array_equal(model.cell_angles_rad, fresh.cell_angles_rad)
    assert not np.array_equal(after_history, fresh.cell_angles_rad)  # the history mattered
