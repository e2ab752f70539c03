"""Capture manifests (captures.yaml) and the authors' capture names, read fully or refused."""

from __future__ import annotations

import json
import shutil

import pytest

from conftest import ROOT
from rads.cli import main
from rads_model.captures import CaptureError, CaptureNameError, locks_from_capture_name
from rads_model.manifest import (ManifestError, load_row_manifest, load_strand_manifest, row_folder,
                                 strand_configurations)
from rads_model.mechanics import load_mechanics
from rads_model.strand_model import crowns_from_strand_name

DATA = ROOT / "data"
MARCH = DATA / "optitrack" / "march_2024"
MULTIFORM = DATA / "optitrack" / "multiform"
STRAND = DATA / "lock_strand" / "markerxyz_public.csv"
LOCK_COLUMNS = tuple(range(2, 11))  # the row parameters' lock columns 1..9 (0-based), counted from 1
LOCKED = "lock45_column4_20240319.csv"


# -- names -------------------------------------------------------------------------------

def test_names_are_read_fully_including_two_locks():
    assert locks_from_capture_name("lock45_column4_20240319", LOCK_COLUMNS) == {4: 45.0}
    assert locks_from_capture_name("lock45_column4_lock30_column6_20240319", LOCK_COLUMNS) == {4: 45.0, 6: 30.0}
    assert locks_from_capture_name("lock22_column1_lock48_column11_lock30_column7_20240401", LOCK_COLUMNS) == {
        1: 22.0, 11: 48.0, 7: 30.0}
    assert locks_from_capture_name("flat_20240319", LOCK_COLUMNS) == {}
    assert locks_from_capture_name("t4_48_45_40_40_38_22_30_40_45", LOCK_COLUMNS) == dict(
        zip(LOCK_COLUMNS, [48.0, 45.0, 40.0, 40.0, 38.0, 22.0, 30.0, 40.0, 45.0]))


@pytest.mark.parametrize("name, reason", [
    ("lock45_column4_lock30_column6", "cannot be read from the name"),  # no date: not the March form
    ("lock45_column4_lock30_20240319", "cannot be read from the name"),  # a lock without its column
    ("lock45_column4_lock30_column4_20240319", "column 4 is locked twice"),
    ("lock45_column0_20240319", "columns count from 1"),
    ("t1_45_45_40", "cannot be read from the name"),
    ("flatish_20240319", "cannot be read from the name"),
    ("session2", "cannot be read from the name"),
])
def test_names_that_cannot_be_read_fully_are_refused(name, reason):
    with pytest.raises(CaptureNameError, match=reason) as error:
        locks_from_capture_name(name, LOCK_COLUMNS)
    assert str(error.value).startswith(f"{name}: ") and "captures.yaml" in str(error.value)


def test_a_wrong_angle_count_for_the_lock_columns_is_refused():
    with pytest.raises(CaptureNameError, match="9 lock angles in the name for 8 lock columns"):
        locks_from_capture_name("t1_45_45_40_40_35_30_30_40_45", LOCK_COLUMNS[:8])


# -- the shipped manifests ---------------------------------------------------------------

def test_shipped_row_manifests_agree_with_the_names():
    for folder in (MULTIFORM, MARCH):
        manifest = load_row_manifest(folder / "captures.yaml")
        assert manifest.lattice.cells == 11 and manifest.up_axis == 1 and manifest.flat.startswith("flat_")
        assert set(manifest.files) == {p.stem for p in folder.glob("*.csv")}  # every capture described
        for name, configuration in manifest.configurations.items():
            assert configuration.locks_deg == locks_from_capture_name(name, LOCK_COLUMNS), name


def test_shipped_strand_manifest_lists_every_state_with_its_held_locks():
    manifest = load_strand_manifest(DATA / "lock_strand" / "captures.yaml")
    assert len(manifest.states) == 27 and manifest.table == STRAND
    for name, configuration in manifest.states.items():
        assert configuration.locks_deg == crowns_from_strand_name(name)[0], name
    ten_to_twelve = manifest.states["AOM_L3_10_11_12_303030_1"]
    assert ten_to_twelve.fallen_out_deg == {10: 30.0, 11: 30.0}
    assert ten_to_twelve.crowns_deg() == {10: 30.0, 11: 30.0, 12: 30.0}  # placed, so they set the angles
    assert manifest.states["AOM_L3_4_5_6_303030_2"].locks_deg == {4: 30.0, 6: 30.0}


# -- good and malformed manifests ----------------------------------------------------------

@pytest.fixture
def march(tmp_path):
    """A copy of the March folder without its manifest."""
    for path in MARCH.glob("*.csv"):
        shutil.copy(path, tmp_path / path.name)
    return tmp_path


def _manifest(folder, text):
    (folder / "captures.yaml").write_text(text)
    return folder / "captures.yaml"


def test_a_manifest_describes_captures_names_cannot(march):
    (march / LOCKED).rename(march / "session2_bump.csv")
    with pytest.raises(CaptureError, match=r"session2_bump.csv: the locks cannot be read from the name"):
        row_folder(march, LOCK_COLUMNS, 11)
    _manifest(march, "lattice: {cells: 11, side_mm: 35.0}\nflat: flat_20240319.csv\ncaptures:\n"
                     "  - file: session2_bump.csv\n    locks: {4: 45, 6: 30}\n    clamp: {start_deg: 20}\n")
    folder = row_folder(march, LOCK_COLUMNS, 11)
    bump = folder.configurations["session2_bump"]
    assert bump.locks_deg == {4: 45.0, 6: 30.0} and bump.locks_0based() == {3: 45.0, 5: 30.0}
    assert bump.clamp.start_deg == 20.0 and bump.clamp.end_deg is None
    assert folder.flat == "flat_20240319" and folder.configurations["flat_20240319"].locks_deg == {}
    assert folder.marker_offset_mm is None  # not given: the parameters' offset


def test_a_manifest_sets_its_markers_offset_for_the_model(march):
    from rads_model.joint_fit import row_bench

    parameters = load_mechanics()
    _manifest(march, f"lattice: {{cells: 11}}\nmarker_offset_mm: 0\ncaptures:\n"
                     f"  - {{file: {LOCKED}, locks: {{4: 45}}}}\n")
    bench = row_bench(march)
    assert bench.marker_offset_mm == 0.0
    assert bench.view(parameters, LOCKED.removesuffix(".csv"), 37.0).marker_offset_mm == 0.0
    (march / "captures.yaml").unlink()
    assert row_bench(march).view(parameters, LOCKED.removesuffix(".csv"), 37.0).marker_offset_mm == \
        parameters.marker_offset_mm


def test_captures_a_manifest_does_not_list_fall_back_to_their_names(march):
    shutil.copy(march / LOCKED, march / "lock45_column4_lock30_column6_20240319.csv")
    _manifest(march, f"lattice: {{cells: 11}}\ncaptures:\n  - {{file: {LOCKED}, locks: {{4: 40}}}}\n")
    folder = row_folder(march, LOCK_COLUMNS, 11)
    assert folder.configurations["lock45_column4_20240319"].locks_deg == {4: 40.0}  # the manifest wins
    assert folder.configurations["lock45_column4_lock30_column6_20240319"].locks_deg == {4: 45.0, 6: 30.0}
    assert folder.configurations["lock45_column4_lock30_column6_20240319"].source == "file name"
    assert folder.flat == "flat_20240319"  # the one flat name


def test_a_manifest_may_take_the_lattice_from_a_scene(march):
    scene = ROOT / "scenes" / "lattice_8x11_airfoil.yaml"
    _manifest(march, f"scene: {scene}\ncaptures:\n  - {{file: {LOCKED}, locks: {{11: 45}}}}\n")
    manifest = load_row_manifest(march / "captures.yaml")
    assert manifest.lattice.cells == 11 and manifest.lattice.angle_max_deg == 60.0
    _manifest(march, f"scene: {scene}\ncaptures:\n  - {{file: {LOCKED}, locks: {{12: 45}}}}\n")
    with pytest.raises(ManifestError, match=r"captures\[0\].locks.12: column 12 is outside the lattice"):
        load_row_manifest(march / "captures.yaml")


GOOD_ENTRY = f"  - file: {LOCKED}\n    locks: {{4: 45}}\n"


@pytest.mark.parametrize("text, field, reason", [
    ("lattice: {cells: 11}\nwobble: 1\ncaptures:\n" + GOOD_ENTRY, "wobble", "unknown key"),
    ("lattice: {cells: 11}\ncaptures:\n" + GOOD_ENTRY + "    wobble: 1\n", r"captures\[0\].wobble",
     "unknown key \\(allowed: locks, clamp, file\\)"),
    ("lattice: {cells: 11}\ncaptures:\n  - file: a.csv\n    file: b.csv\n    locks: {}\n", "line 4",
     "duplicate key 'file'"),
    ("lattice: {cells: 11}\ncaptures:\n  - file: x.csv\n    locks: {4: 45, 4: 30}\n", "line 4", "duplicate key 4"),
    ("lattice: {cells: 11}\ncaptures:\n" + GOOD_ENTRY + GOOD_ENTRY, r"captures\[1\].file", "listed twice"),
    ("lattice: {cells: 11}\nflat: " + LOCKED + "\ncaptures:\n" + GOOD_ENTRY, r"captures\[0\].file",
     r"listed twice \(also flat\)"),
    ("lattice: {cells: '11'}\ncaptures:\n" + GOOD_ENTRY, "lattice.cells", "must be an integer"),
    ("lattice: {cells: 1}\ncaptures:\n" + GOOD_ENTRY, "lattice.cells", "must be >= 2"),
    ("captures:\n" + GOOD_ENTRY, "lattice", "exactly one of lattice or scene"),
    ("lattice: {cells: 11}\nscene: x.yaml\ncaptures:\n" + GOOD_ENTRY, "lattice", "exactly one of lattice or scene"),
    ("scene: none.yaml\ncaptures:\n" + GOOD_ENTRY, "scene", "none.yaml: <file>: cannot read"),
    ("lattice: {cells: 11}\n", "captures", "required field is missing"),
    ("lattice: {cells: 11}\ncaptures: []\n", "captures", "must be a non-empty list"),
    ("lattice: {cells: 11}\ncaptures:\n  - " + LOCKED + "\n", r"captures\[0\]", "must be a mapping"),
    ("lattice: {cells: 11}\ncaptures:\n  - {file: " + LOCKED + "}\n", r"captures\[0\].locks",
     "required field is missing"),
    ("lattice: {cells: 11}\ncaptures:\n  - {file: missing.csv, locks: {}}\n", r"captures\[0\].file",
     "no such file 'missing.csv'"),
    ("lattice: {cells: 11}\nflat: missing.csv\ncaptures:\n" + GOOD_ENTRY, "flat", "no such file 'missing.csv'"),
    ("lattice: {cells: 11}\ncaptures:\n  - {file: 12, locks: {}}\n", r"captures\[0\].file", "must be a non-empty string"),
    ("lattice: {cells: 11}\ncaptures:\n  - {file: " + LOCKED + ", locks: [4, 45]}\n", r"captures\[0\].locks",
     "must be a mapping column -> angle"),
    ("lattice: {cells: 11}\ncaptures:\n  - {file: " + LOCKED + ", locks: {'4': 45}}\n", r"captures\[0\].locks.4",
     "the column must be an integer"),
    ("lattice: {cells: 11}\ncaptures:\n  - {file: " + LOCKED + ", locks: {4: fortyfive}}\n", r"captures\[0\].locks.4",
     "the angle must be a number"),
    ("lattice: {cells: 11}\ncaptures:\n  - {file: " + LOCKED + ", locks: {0: 45}}\n", r"captures\[0\].locks.0",
     r"column 0 is outside the lattice \(1..11, counted from 1\)"),
    ("lattice: {cells: 11}\ncaptures:\n  - {file: " + LOCKED + ", locks: {12: 45}}\n", r"captures\[0\].locks.12",
     "outside the lattice"),
    ("lattice: {cells: 11}\ncaptures:\n  - {file: " + LOCKED + ", locks: {4: 75}}\n", r"captures\[0\].locks.4",
     r"75 deg is outside the cell's angle limits \[0.0, 60.0\]"),
    ("lattice: {cells: 11, angle_max_deg: 50}\ncaptures:\n  - {file: " + LOCKED + ", locks: {4: 55}}\n",
     r"captures\[0\].locks.4", "outside the cell's angle limits"),
    ("lattice: {cells: 11}\ncaptures:\n  - {file: " + LOCKED + ", locks: {}, clamp: {start_deg: 95}}\n",
     r"captures\[0\].clamp.start_deg", r"must lie in \(-90, 90\)"),
    ("lattice: {cells: 11}\nup_axis: w\ncaptures:\n" + GOOD_ENTRY, "up_axis", "must be one of x, y, z"),
    ("lattice: {cells: 11}\nmarker_offset_mm: -2\ncaptures:\n" + GOOD_ENTRY, "marker_offset_mm",
     r"must be a height in \[0, 100\) mm, got -2"),
    ("lattice: {cells: 11}\nmarker_offset_mm: high\ncaptures:\n" + GOOD_ENTRY, "marker_offset_mm", "got 'high'"),
    ("lattice: {cells: 11}\ncaptures:\n  - {file: " + LOCKED + ", locks: {4: 45}\n", "line", "invalid YAML"),
    ("- just\n- a list\n", "<root>", "must be a mapping"),
])
def test_malformed_manifests_name_file_field_and_reason(march, text, field, reason):
    path = _manifest(march, text)
    with pytest.raises(ManifestError, match=f"^{path}: {field}.*{reason}"):
        load_row_manifest(path)


def test_malformed_strand_manifests(tmp_path):
    shutil.copy(STRAND, tmp_path / STRAND.name)
    head = f"strand: {STRAND.name}\nlattice: {{cells: 12}}\nstates:\n"
    for entry, field, reason in [
        ("  - {name: AOM_L9_1, locks: {}}\n", r"states\[0\].name", "no state 'AOM_L9_1' in markerxyz_public.csv"),
        ("  - {name: AOM_L0_1, locks: {13: 30}}\n", r"states\[0\].locks.13", "cell 13 is outside the lattice"),
        ("  - {name: AOM_L0_1, locks: {1: 30}, fallen_out: {1: 30}}\n", r"states\[0\].fallen_out.1",
         "cannot both hold and fall out"),
        ("  - {name: AOM_L0_1, locks: {1: 30}, fallen_out: [2]}\n", r"states\[0\].fallen_out",
         "must be a mapping cell -> angle in deg"),
        ("  - {name: AOM_L0_1, locks: {}, fallen_out: {2: 75}}\n", r"states\[0\].fallen_out.2",
         "outside the cell's angle limits"),
        ("  - {name: AOM_L0_1, locks: {}}\n  - {name: AOM_L0_1, locks: {}}\n", r"states\[1\].name", "listed twice"),
        ("  - {name: AOM_L0_1, locks: {}, file: x.csv}\n", r"states\[0\].file", "unknown key"),
    ]:
        path = _manifest(tmp_path, head + entry)
        with pytest.raises(ManifestError, match=f"^{path}: {field}.*{reason}"):
            load_strand_manifest(path)


def test_strand_states_come_from_the_manifest_else_from_their_names(tmp_path):
    table = tmp_path / "strand.csv"
    table.write_text("file,marker,mean_x,mean_y,mean_z\n" + "".join(
        f"{state},{m},0,{40 * m},20\n" for state in ("AOM_L0_1.csv", "AOM_L3_1_2_3_303030_1.csv", "odd_state.csv")
        for m in range(1, 13)))
    with pytest.raises(CaptureError, match=r"strand.csv: state odd_state: the locks cannot be read from the name"):
        strand_configurations(table, ["AOM_L0_1", "AOM_L3_1_2_3_303030_1", "odd_state"], 12)
    _manifest(tmp_path, "strand: strand.csv\nlattice: {cells: 12}\nstates:\n  - {name: odd_state, locks: {5: 30}}\n"
                        "  - {name: AOM_L3_1_2_3_303030_1, locks: {1: 30, 2: 30, 3: 30}}\n")
    found = strand_configurations(table, ["AOM_L0_1", "AOM_L3_1_2_3_303030_1", "odd_state"], 12)
    assert found["odd_state"].locks_deg == {5: 30.0}
    assert found["AOM_L3_1_2_3_303030_1"].locks_deg == {1: 30.0, 2: 30.0, 3: 30.0}  # the manifest says all held
    assert found["AOM_L0_1"].locks_deg == {} and found["AOM_L0_1"].source == "file name"
    (tmp_path / "captures.yaml").unlink()
    from_names = strand_configurations(table, ["AOM_L3_1_2_3_303030_1"], 12)["AOM_L3_1_2_3_303030_1"]
    assert from_names.locks_deg == {1: 30.0, 3: 30.0} and from_names.fallen_out_deg == {2: 30.0}


# -- the command -------------------------------------------------------------------------------

def _validate_json(capsys, *args):
    assert main(["validate", *args, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_validate_scores_both_locks_of_a_two_lock_name(march, capsys):
    two = march / "lock45_column4_lock30_column6_20240319.csv"
    (march / LOCKED).rename(two)
    by_name = _validate_json(capsys, "--captures", str(march))
    assert [c["name"] for c in by_name["captures"]] == ["flat_20240319", two.stem]
    assert set(by_name) == {"captures", "summary"} and by_name["summary"]["skipped"] == []
    # the same capture described by a manifest: both locks give the same score, one lock another
    _manifest(march, f"lattice: {{cells: 11}}\ncaptures:\n  - {{file: {two.name}, locks: {{4: 45, 6: 30}}}}\n")
    both = _validate_json(capsys, "--captures", str(march))
    _manifest(march, f"lattice: {{cells: 11}}\ncaptures:\n  - {{file: {two.name}, locks: {{4: 45}}}}\n")
    one = _validate_json(capsys, "--captures", str(march))
    assert both["captures"][1] == by_name["captures"][1]
    assert abs(one["captures"][1]["rms_mm"] - both["captures"][1]["rms_mm"]) > 0.1
    assert {"name", "rms_mm", "max_mm", "arc_pct", "in_fit", "paper_baseline", "mean_baseline"} <= set(one["captures"][1])


def test_validate_refuses_a_capture_it_cannot_describe(march, capsys):
    (march / LOCKED).rename(march / "lock45_column4_take2.csv")
    assert main(["validate", "--captures", str(march)]) == 2
    error = capsys.readouterr().err
    assert "lock45_column4_take2.csv: the locks cannot be read from the name" in error


def test_validate_applies_a_manifest_clamp(march, capsys):
    entry = f"  - {{file: {LOCKED}, locks: {{4: 45}}"
    _manifest(march, f"lattice: {{cells: 11}}\ncaptures:\n{entry}}}\n")
    default = _validate_json(capsys, "--captures", str(march))["captures"][1]
    _manifest(march, f"lattice: {{cells: 11}}\ncaptures:\n{entry}, clamp: {{start_deg: 10}}}}\n")
    clamped = _validate_json(capsys, "--captures", str(march))["captures"][1]
    assert abs(default["rms_mm"] - clamped["rms_mm"]) > 0.1  # the bench's boundary reaches the prediction
