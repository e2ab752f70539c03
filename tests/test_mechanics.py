"""The one mechanics model: cell angles of a lattice, the joint fit from its header command, the extremes."""

from __future__ import annotations

import math
import shlex

import numpy as np
import pytest
import yaml

from conftest import ROOT
from rads.cli import main
from rads_model.captures import chord_profile, read_motive_csv
from rads_model.mechanics import MechanicsParameters, column_angles_deg, lattice_angles_deg, load_mechanics
from rads_model.profile_solver import solve_cells
from rads_model.row_model import RowParameters, predict
from rads_model.strand_model import StrandParameters, stable_states

DATA = ROOT / "data"
T4 = "t4_48_45_40_40_38_22_30_40_45"


def test_a_lock_opens_a_diamond_of_cells_and_a_row_pitch_is_its_columns_mean():
    angles = lattice_angles_deg({4: 45.0}, 8, 11, 3, 10.0)
    assert angles[3, 4] == 45.0
    assert angles[2, 4] == angles[3, 5] == angles[4, 4] == 35.0  # graph distance 1
    assert angles[4, 3] == angles[1, 4] == 25.0 and angles[0, 4] == 15.0 and angles[7, 4] == 5.0  # distance 2, 3, 4
    assert angles[3, 9] == 0.0 and angles[0, 0] == 0.0  # beyond the die-off distance
    column = column_angles_deg({4: 45.0}, 11, 8, 10.0)
    assert math.isclose(column[4], (15 + 25 + 35 + 45 + 35 + 25 + 15 + 5) / 8)
    # two locks asking more than the cells between them can give: the middle of the two bounds
    strained = lattice_angles_deg({0: 40.0, 2: 0.0}, 1, 3, 0, 10.0)
    assert strained.tolist() == [[40.0, 20.0, 0.0]]
    one_row = column_angles_deg({1: 30.0}, 4, 1, 10.0)
    assert one_row.tolist() == [20.0, 30.0, 20.0, 10.0]


def _fit_command(out) -> list[str]:
    # the March folder is a bench of its own, fitted on nothing: the header must name both folders
    return ["fit-mechanics", "--captures", str(DATA / "optitrack" / "multiform"),
            "--captures", str(DATA / "optitrack" / "march_2024"),
            "--strand", str(DATA / "lock_strand" / "markerxyz_public.csv"),
            "--fit", f"multiform/{T4}", "markerxyz_public/AOM_L3_1_4_7_303030_1", "markerxyz_public/AOM_L0_1",
            "--grid", "small", "--out", str(out)]


def test_the_joint_fit_is_reproduced_by_the_command_in_its_header(tmp_path, capsys):
    first = tmp_path / "first.yaml"
    assert main(_fit_command(first)) == 0
    header = first.read_text().splitlines()
    command = shlex.split(header[1].removeprefix("# "))
    assert command[:2] == ["rads", "fit-mechanics"] and command[-2:] == ["--out", str(first)]
    assert command.count("--captures") == 2
    assert any("captures.yaml" in line for line in header[:4])  # the data provenance
    again = tmp_path / "again.yaml"
    assert main(command[1:-1] + [str(again)]) == 0
    assert yaml.safe_load(again.read_text()) == yaml.safe_load(first.read_text())
    fitted = load_mechanics(first)
    assert fitted.fitted_on == (f"multiform/{T4}", "markerxyz_public/AOM_L3_1_4_7_303030_1",
                                "markerxyz_public/AOM_L0_1")
    # the March lattice was not in this fit: its single lock, spread by the play operator, is predicted
    capsys.readouterr()
    assert main(["validate", "--captures", str(DATA / "optitrack" / "march_2024"), "--params", str(first),
                 "--json"]) == 0
    report = yaml.safe_load(capsys.readouterr().out)
    scores = {c["name"]: c for c in report["captures"]}
    assert scores["lock45_column4_20240319"]["rms_mm"] < 5.0
    assert scores["lock45_column4_20240319"]["rms_mm"] < scores["lock45_column4_20240319"]["paper_baseline"][
        "rms_mm"] / 3
    assert not any(c["in_fit"] for c in report["captures"])


def test_a_held_marker_offset_is_kept_and_named_in_the_header(tmp_path, capsys):
    held = tmp_path / "held.yaml"
    assert main(_fit_command(held) + ["--marker-offset-mm", "5"]) == 0
    assert load_mechanics(held).marker_offset_mm == 5.0
    assert "--marker-offset-mm 5 --out" in held.read_text().splitlines()[1]
    assert main(_fit_command(tmp_path / "x.yaml") + ["--marker-offset-mm", "-1"]) == 2
    assert "--marker-offset-mm: must be a height in [0, 100) mm" in capsys.readouterr().err


def test_the_fits_discretization_is_written_to_the_file_and_its_command(tmp_path, capsys):
    both = tmp_path / "both.yaml"
    assert main(_fit_command(both) + ["--hinges", "both", "--centre-share", "0.9"]) == 0
    fitted = load_mechanics(both)
    assert (fitted.hinges, fitted.centre_share) == ("both", 0.9)
    assert "--hinges both --centre-share 0.9 --out" in both.read_text().splitlines()[1]
    assert "0.9 of each cell's bend at its centre" in capsys.readouterr().out
    with pytest.raises(SystemExit) as usage:
        main(_fit_command(tmp_path / "x.yaml") + ["--hinges", "knees"])
    assert usage.value.code == 2 and "invalid choice: 'knees'" in capsys.readouterr().err
    assert main(_fit_command(tmp_path / "x.yaml") + ["--hinges", "both", "--centre-share", "1"]) == 2
    assert "--centre-share: must lie in (0, 1), got 1.0" in capsys.readouterr().err
    assert main(_fit_command(tmp_path / "x.yaml") + ["--centre-share", "0.9"]) == 2
    assert "--centre-share: only with --hinges both" in capsys.readouterr().err
    assert main(_fit_command(tmp_path / "x.yaml") + ["--leave-out", "--jobs", "0"]) == 2
    assert "--jobs: must be >= 1, got 0" in capsys.readouterr().err
    assert not (tmp_path / "x.yaml").exists()


def test_fit_names_an_unknown_capture(tmp_path, capsys):
    command = _fit_command(tmp_path / "x.yaml")
    command[command.index("--fit") + 1] = "multiform/t9_nothing"
    assert main(command) == 2
    assert "--fit multiform/t9_nothing: no capture 't9_nothing' in a bench named 'multiform'" in capsys.readouterr().err


BASE = MechanicsParameters(pitch_gain_mm_per_deg=0.25, dead_band_deg=8.0, gravity_per_mm=1e-5, clamp_start_deg=28.0,
                           flat_pitch_mm=37.0)
EXTREMES = {"huge backlash": dict(tolerance_deg=90.0, dead_band_deg=60.0),
            "no backlash": dict(tolerance_deg=1e-9, dead_band_deg=0.0),
            "weightless": dict(gravity_per_mm=0.0),
            "heavy": dict(gravity_per_mm=1e-2),
            "stiff": dict(dead_band_deg=0.0, gravity_per_mm=1e-9),
            "markers far above the cells": dict(marker_offset_mm=20.0)}


@pytest.fixture(scope="module")
def t4():
    return chord_profile(T4, read_motive_csv(DATA / "optitrack" / "multiform" / f"{T4}.csv").mean_markers_mm)


def _segments_mm(pitch: np.ndarray, hinges: str) -> np.ndarray:
    """The straight pieces between a clamped row's bends: centre to centre, joint to joint, half cells."""
    return {"centres": (pitch[:-1] + pitch[1:]) / 2, "joints": pitch[1:-1],
            "both": np.repeat(pitch[1:-1] / 2, 2)}[hinges]


@pytest.mark.parametrize("hinges, centre_share", [("centres", 0.5), ("joints", 0.5), ("both", 0.5), ("both", 0.9)])
@pytest.mark.parametrize("case", list(EXTREMES))
def test_extremes_of_the_unified_path_hold_the_ends_keep_the_length_and_stay_on_the_table(case, hinges, centre_share,
                                                                                          t4):
    import dataclasses

    mechanics = dataclasses.replace(BASE, hinges=hinges, centre_share=centre_share, **EXTREMES[case])
    locks = {1: 48.0, 3: 40.0, 6: 22.0}
    row = RowParameters.from_mechanics(mechanics, 11, marker_offset_mm=mechanics.marker_offset_mm)
    shape = predict(row, locks, 360.0)
    lengths = np.hypot(np.diff(shape.x_mm), np.diff(shape.y_mm))
    pitch = row.pitches_mm(locks)
    assert np.allclose(lengths, _segments_mm(pitch, hinges), atol=1e-6)
    assert len(shape.marker_x_mm) == 11  # a marker on every cell, wherever the row bends
    assert np.all(np.diff(shape.marker_x_mm) > 0)
    assert abs(shape.marker_x_mm[-1] - 360.0) < 1e-3 and abs(shape.marker_y_mm[-1]) < 1e-3  # the held markers
    assert shape.y_mm.min() >= min(shape.y_mm[[0, -1]]) - 1e-3 and np.isfinite(shape.energy)  # the table
    strand = StrandParameters.from_mechanics(mechanics, 12, marker_offset_mm=mechanics.marker_offset_mm)
    states = stable_states(strand, {4: 30.0, 9: 30.0}, np.array([[0.0, 0.0], [400.0, 0.0]]))
    assert states and all(s.y_mm.min() >= min(s.y_mm[[0, -1]]) - 1e-3 for s in states)
    assert all(abs(s.marker_x_mm[-1] - 400.0) < 1e-3 and abs(s.marker_y_mm[-1]) < 1e-3 for s in states)
    assert [s.energy for s in states] == sorted(s.energy for s in states)
    if case == "huge backlash":  # the locks open no neighbour: only their own columns are longer
        assert np.count_nonzero(pitch > mechanics.flat_pitch_mm) == 3
    if case == "no backlash":  # every cell of the lattice follows the locks
        assert np.all(pitch > mechanics.flat_pitch_mm + 0.25 * 20)


def test_the_marker_offset_is_measured_on_states_that_share_their_locks():
    """Two shapes of the same chain, their markers 7 mm above it: the spacings give the offset back."""
    import dataclasses

    from rads_model.captures import Profile
    from rads_model.joint_fit import Bench, paired_marker_offset_mm

    strand = dataclasses.replace(StrandParameters.from_mechanics(BASE, 12), marker_offset_mm=7.0)
    profiles, locks = {}, {}
    for index, (span, rise) in enumerate([(400.0, 0.0), (380.0, 15.0)]):
        state = stable_states(strand, {4: 30.0}, np.array([[0.0, 10.0], [span, 10.0 + rise]]))[0]
        profiles[f"s{index}"] = Profile(f"s{index}", state.marker_x_mm, state.marker_y_mm, 0, span)
        locks[f"s{index}"] = {4: 30.0}
    bench = Bench("synthetic", "strand", profiles, locks, 12)
    assert paired_marker_offset_mm([bench]) == pytest.approx(7.0, rel=0.1)
    unpaired = Bench("one", "strand", {"s0": profiles["s0"]}, {"s0": {4: 30.0}}, 12)
    assert paired_marker_offset_mm([unpaired]) is None

    # a bench whose fitting captures pair up is scored with the offset they measure, not the parameters'
    measured = bench.measured(["s0", "s1"])
    assert measured.marker_offset_mm == pytest.approx(paired_marker_offset_mm([bench]))
    assert bench.measured(["s0"]) is bench  # no pair among the fitting captures
    manifest_set = dataclasses.replace(bench, marker_offset_mm=3.0)
    assert manifest_set.measured(["s0", "s1"]) is manifest_set  # a manifest's offset wins

    def rms_mm(scored: Bench) -> float:
        report = scored.score(dataclasses.replace(BASE, marker_offset_mm=0.0), ["s1"], ["s0", "s1"])
        return report.rows[0]["model"]["rms_mm"]
    assert rms_mm(bench) == rms_mm(measured) < rms_mm(dataclasses.replace(bench, marker_offset_mm=0.0))


def test_heavy_rows_sag_below_light_ones():
    import dataclasses

    locks = {c: 40.0 for c in range(1, 10)}
    light = predict(RowParameters.from_mechanics(dataclasses.replace(BASE, gravity_per_mm=0.0), 11), locks, 390.0)
    heavy = predict(RowParameters.from_mechanics(dataclasses.replace(BASE, gravity_per_mm=1e-2), 11), locks, 390.0)
    assert heavy.y_mm.mean() < light.y_mm.mean() - 1.0


def test_a_manifest_gives_the_rows_of_the_lattice(tmp_path):
    import shutil

    from rads_model.joint_fit import row_bench
    from rads_model.manifest import ManifestError, load_row_manifest

    march = DATA / "optitrack" / "march_2024"
    for name in ("flat_20240319.csv", "lock45_column4_20240319.csv"):
        shutil.copy(march / name, tmp_path / name)
    manifest = tmp_path / "captures.yaml"
    entry = "captures:\n  - {file: lock45_column4_20240319.csv, locks: {4: 45}}\n"
    manifest.write_text("lattice: {cells: 11, rows: 0}\n" + entry)
    with pytest.raises(ManifestError, match=r"captures.yaml: lattice.rows: must be >= 1, got 0"):
        load_row_manifest(manifest)
    assert row_bench(march).rows == 8  # the authors' row benches by default
    manifest.write_text("lattice: {cells: 11, rows: 1}\nflat: flat_20240319.csv\n" + entry)
    narrow = row_bench(tmp_path)
    assert narrow.rows == 1 and narrow.flat == "flat_20240319"
    wide = row_bench(march)
    # one row: the lock's neighbours open fully; in 8 rows the column mean is smaller
    lock = "lock45_column4_20240319"
    assert narrow.angle_sum_deg(BASE, lock) > 2 * wide.angle_sum_deg(BASE, lock)


def test_the_grids_best_is_refined_continuously_within_the_grids_ranges():
    """The rows' markers' offset and clamp trade against each other: the fit refines the grid's best
    between grid points (a cost whose minimum lies off the grid), and never beyond the grid's range."""
    import dataclasses

    from rads_model.joint_fit import _refined

    grid = {"marker_offset_mm": (0.0, 4.0, 8.0), "clamp_start_deg": (26.0, 30.0)}

    def spread_of(tolerance, offset):
        return dataclasses.replace(BASE, tolerance_deg=tolerance, marker_offset_mm=offset), {"bench": 37.0}

    def refine(best_offset, best_clamp):
        def cost_of(trial, _flats):
            return (trial.marker_offset_mm - best_offset) ** 2 + 0.1 * (trial.clamp_start_deg - best_clamp) ** 2
        start = dataclasses.replace(BASE, marker_offset_mm=4.0, clamp_start_deg=26.0)
        return _refined(start, cost_of(start, {}), {"bench": 37.0}, grid, spread_of, cost_of)

    cost, mechanics, flats = refine(5.3, 27.5)
    assert mechanics.marker_offset_mm == pytest.approx(5.3, abs=0.15)
    assert mechanics.clamp_start_deg == pytest.approx(27.5, abs=0.3)
    assert cost < 0.05 and flats == {"bench": 37.0}
    _cost, edge, _flats = refine(12.0, 20.0)  # the minimum beyond the grid: the refinement stops at its edge
    assert edge.marker_offset_mm <= 8.0 and edge.clamp_start_deg >= 26.0
    assert edge.marker_offset_mm == pytest.approx(8.0, abs=0.15)
    assert edge.clamp_start_deg == pytest.approx(26.0, abs=0.3)


@pytest.mark.parametrize("hinges", ["centres", "joints", "both"])
def test_a_flat_row_has_its_markers_over_the_cell_centres_wherever_it_bends(hinges):
    """Weightless, both ends clamped flat and held one centre-to-centre length apart: the row lies
    straight, each marker the offset above its cell's centre."""
    import dataclasses

    mechanics = dataclasses.replace(BASE, hinges=hinges, gravity_per_mm=0.0, marker_offset_mm=6.0)
    row = RowParameters.from_mechanics(mechanics, 11, clamp_start_deg=0.0, marker_offset_mm=6.0)
    locks = {1: 48.0, 5: 30.0}
    pitch = row.pitches_mm(locks)
    centres = np.concatenate([[0.0], np.cumsum((pitch[:-1] + pitch[1:]) / 2)])
    shape = predict(row, locks, float(centres[-1]))
    assert np.allclose(shape.marker_x_mm, centres, atol=1e-3)
    assert np.allclose(shape.marker_y_mm, 0.0, atol=1e-3)
    assert np.allclose(shape.y_mm, -6.0, atol=1e-3)  # the chain itself: the offset below the markers


def test_a_cell_whose_centre_takes_none_of_its_bend_is_rigid():
    """Bending at both, a cell's centre stiffens as its share of the cell's bend goes to zero: the row
    becomes the chain of rigid cells bending at their joints."""
    pitch = 37.0 + 0.25 * np.array([0.0, 48.0, 40.0, 30.0, 40.0, 22.0, 10.0, 0.0, 0.0, 0.0, 0.0])
    held = (pitch, 360.0, 0.0, math.radians(28.0), 0.0, math.radians(8.0), 1e-4, 5.0)
    joints = solve_cells(*held, hinges="joints").marker_y_mm
    gaps = [np.abs(solve_cells(*held, hinges="both", centre_share=share).marker_y_mm - joints).max()
            for share in (0.5, 0.05, 0.01, 0.001)]
    assert gaps[0] > 2.0  # sharing the bend moves the row by millimetres
    assert gaps == sorted(gaps, reverse=True) and gaps[-1] < 0.05


def test_an_unknown_hinge_placement_is_refused_by_name(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("pitch_gain_mm_per_deg: 0.2\ndead_band_deg: 8\ngravity_per_mm: 1.0e-5\nclamp_start_deg: 28\n"
                    "hinges: knees\n")
    with pytest.raises(ValueError, match=r"bad.yaml: hinges: must be one of 'centres', 'joints', 'both', got 'knees'"):
        load_mechanics(path)
    with pytest.raises(ValueError, match="hinges: must be one of centres, joints, both, got 'knees'"):
        MechanicsParameters(0.2, 8.0, 1e-5, 28.0, hinges="knees")
    with pytest.raises(ValueError, match=r"centre_share: must lie in \(0, 1\), got 1.0"):
        MechanicsParameters(0.2, 8.0, 1e-5, 28.0, hinges="both", centre_share=1.0)
    with pytest.raises(ValueError, match=r"centre_share must lie in \(0, 1\), got 0.0"):
        solve_cells([37.0] * 5, 140.0, 0.0, 0.0, 0.0, 0.1, 1e-5, hinges="both", centre_share=0.0)


def test_held_out_folds_fitted_in_parallel_are_the_folds_fitted_one_by_one():
    """``jobs`` fits the folds in processes of their own: the same parameters and scores, in the same
    order, each fold fitted without what it holds out, the progress counted per grid point."""
    from rads_model.joint_fit import fit_each, grid_points, leave_one_capture_out, row_bench

    bench = row_bench(DATA / "optitrack" / "multiform")
    held = ["t4_48_45_40_40_38_22_30_40_45", "t5_48_45_42_40_38_22_25_40_45", "t6_48_45_42_40_38_22_25_38_45"]
    fit = {"multiform": held}
    grid = {"tolerance_deg": (BASE.tolerance_deg,), "marker_offset_mm": (4.0,), "dead_band_deg": (4.0, 8.0),
            "log_gravity": (-5.0,), "clamp_start_deg": (28.0,)}
    ticks = []
    one_by_one = leave_one_capture_out([bench], fit, [("multiform", n) for n in held], grid, BASE)
    parallel = leave_one_capture_out([bench], fit, [("multiform", n) for n in held], grid, BASE,
                                     progress=lambda: ticks.append(1), jobs=2)
    assert len(ticks) == 3 * grid_points(grid)
    for (label, parameters, report), (label_2, parameters_2, report_2), name in zip(one_by_one, parallel, held):
        assert label == label_2 == f"multiform/{name}" and parameters == parameters_2
        assert f"multiform/{name}" not in parameters.fitted_on and len(parameters.fitted_on) == 2
        assert report.rows == report_2.rows and not report.rows[0]["in_fit"]
    with pytest.raises(ValueError, match="jobs must be >= 1, got 0"):
        fit_each([bench], [fit], grid, BASE, jobs=0)
