"""Capture readers, the chain equilibrium solver, and the row model against the authors' captures."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT
from rads_model.captures import CaptureError, chord_profile, read_markerxyz, read_motive_csv
from rads_model.profile_solver import SolverError, solve_chain
from rads_model.mechanics import load_mechanics
from rads_model.row_model import RowParameters, locks_from_name, predict_profile

DATA = ROOT / "data"
MULTIFORM = DATA / "optitrack" / "multiform"


def test_both_motive_csv_forms_read_to_the_same_layout():
    headerless = read_motive_csv(MULTIFORM / "t4_48_45_40_40_38_22_30_40_45.csv")
    full = read_motive_csv(MULTIFORM / "flat_20240414.csv")  # v1.24 with its 7 header lines
    assert headerless.frames.shape[1:] == (17, 3) and full.frames.shape[1:] == (17, 3)
    assert full.frames.shape[0] == 68  # "Total Exported Frames,68" in its header
    # markers are static: frame-to-frame spread far below a millimetre
    assert np.nanstd(headerless.frames, axis=0).max() < 0.1


def test_chord_row_split_and_missing_marker():
    full = chord_profile("t4", read_motive_csv(MULTIFORM / "t4_48_45_40_40_38_22_30_40_45.csv").mean_markers_mm)
    missing = chord_profile("t1", read_motive_csv(MULTIFORM / "t1_45_45_40_40_35_30_30_40_45.csv").mean_markers_mm)
    assert len(full.along_mm) == 11 and full.edge_markers == 6
    assert len(missing.along_mm) == 10 and missing.edge_markers == 6
    assert 383 < full.chord_mm < 386 and 406 < full.arc_mm < 412  # as the data description states
    assert 3 <= int(np.argmax(full.height_mm)) <= 4  # peak near the 4th cell
    march = read_motive_csv(DATA / "optitrack" / "march_2024" / "lock45_column4_20240319.csv")
    bump = chord_profile("march", march.mean_markers_mm)  # chord along Z in this session
    assert len(bump.along_mm) == 11 and int(np.argmax(bump.height_mm)) == 3


def test_strand_table():
    states = read_markerxyz(DATA / "lock_strand" / "markerxyz_public.csv")
    assert len(states) == 27 and all(s.shape == (12, 3) for s in states.values())


@pytest.mark.parametrize("content, message", [
    ("0,0.0,1,2,3\n1,0.01,1,2\n", r"bad.csv: line 2: expected frame, time and X,Y,Z triples, got 4 fields"),
    ("0,0.0,1,2,3\n1,0.01,1,x,3\n", r"bad.csv: line 2: not a number: 'x'"),
    ("0,0.0,1,2,3,4,5,6\n1,0.01,1,2,3\n", r"bad.csv: line 2: 5 fields where earlier rows have 8"),
    ("Format Version,1.24\nnothing else\n", r"bad.csv: line 2: Motive header without a 'Frame,Time' line"),
    ("", r"bad.csv: no frames"),
])
def test_malformed_captures_name_file_and_line(tmp_path, content, message):
    path = tmp_path / "bad.csv"
    path.write_text(content)
    with pytest.raises(CaptureError, match=message):
        read_motive_csv(path)


def test_malformed_strand_table(tmp_path):
    path = tmp_path / "strand.csv"
    path.write_text("file,marker,mean_x,mean_y,mean_z\na.csv,1,1,2\n")
    with pytest.raises(CaptureError, match=r"strand.csv: line 2: expected 5 fields, got 4"):
        read_markerxyz(path)


def test_solver_holds_the_ends_and_the_table_and_keeps_length():
    lengths = np.full(10, 40.0)
    shape = solve_chain(lengths, 380.0, math.radians(30))
    assert shape.x_mm[0] == 0 and shape.y_mm[0] == 0
    assert shape.x_mm[-1] == pytest.approx(380.0, abs=1e-3) and shape.y_mm[-1] == pytest.approx(0.0, abs=1e-3)
    assert shape.y_mm.min() >= -1e-6
    np.testing.assert_allclose(np.hypot(np.diff(shape.x_mm), np.diff(shape.y_mm)), lengths, rtol=1e-9)


@pytest.mark.parametrize("clamps", [(None, None), (math.radians(30), 0.0)])
def test_markers_above_the_neutral_plane_are_held_and_ride_on_the_cells(clamps):
    """The held ends are the markers'; each marker sits the offset above its node along the cell's
    normal (the bisector of its segments, the clamp's at a clamped end); no offset: the nodes."""
    lengths, offset = np.full(10, 40.0), 8.0
    shape = solve_chain(lengths, 370.0, *clamps, gravity_per_mm=1e-5, end_height_mm=5.0, marker_offset_mm=offset)
    assert (shape.marker_x_mm[0], shape.marker_y_mm[0]) == (0.0, 0.0)
    assert shape.marker_x_mm[-1] == pytest.approx(370.0, abs=1e-3)
    assert shape.marker_y_mm[-1] == pytest.approx(5.0, abs=1e-3)
    np.testing.assert_allclose(np.hypot(np.diff(shape.x_mm), np.diff(shape.y_mm)), lengths, rtol=1e-9)
    psi = shape.angles_rad
    first = psi[0] if clamps[0] is None else clamps[0]
    last = psi[-1] if clamps[1] is None else clamps[1]
    normal = np.concatenate([[first], (psi[:-1] + psi[1:]) / 2, [last]])
    np.testing.assert_allclose(shape.marker_x_mm - shape.x_mm, -offset * np.sin(normal), atol=1e-9)
    np.testing.assert_allclose(shape.marker_y_mm - shape.y_mm, offset * np.cos(normal), atol=1e-9)
    # an arch's markers lie on its outside: their path is longer than the chain by about offset x turn
    marker_arc = np.hypot(np.diff(shape.marker_x_mm), np.diff(shape.marker_y_mm)).sum()
    assert marker_arc - lengths.sum() == pytest.approx(offset * (normal[0] - normal[-1]), abs=1.0)
    plain = solve_chain(lengths, 370.0, *clamps, gravity_per_mm=1e-5, end_height_mm=5.0)
    np.testing.assert_array_equal(plain.marker_y_mm, plain.y_mm)
    assert shape.heights_at(np.array([185.0]))[0] != pytest.approx(plain.heights_at(np.array([185.0]))[0], abs=1.0)


def test_mirrored_scene_gives_the_mirrored_shape():
    lengths = np.full(10, 40.0)
    shape = solve_chain(lengths, 380.0, math.radians(30), 0.0)
    mirror = solve_chain(lengths, 380.0, 0.0, math.radians(-30))  # the same bench seen from the other end
    assert mirror.energy == pytest.approx(shape.energy, rel=1e-6)
    np.testing.assert_allclose(mirror.y_mm, shape.y_mm[::-1], atol=1e-3)


def test_equilibrium_is_a_minimum_and_warm_start_agrees():
    lengths = np.full(10, 40.0)
    shape = solve_chain(lengths, 380.0, math.radians(30))
    warm = solve_chain(lengths, 380.0, math.radians(30), previous=shape)
    assert warm.energy == pytest.approx(shape.energy, rel=1e-6)
    assert warm.iterations <= shape.iterations


def test_solver_failure_and_bad_input_are_clear():
    with pytest.raises(ValueError, match="cannot stretch"):
        solve_chain(np.full(10, 40.0), 450.0, 0.3)
    with pytest.raises(ValueError, match="finite"):
        solve_chain(np.full(10, 40.0), 380.0, math.nan)
    with pytest.raises(SolverError, match="did not converge"):
        solve_chain(np.full(10, 40.0), 380.0, math.radians(30), max_iterations=1)


def test_validate_command_json():
    """The stored parameter file scores a folder; the JSON keeps its shape."""
    result = subprocess.run([sys.executable, "-m", "rads.cli", "validate", "--captures", str(MULTIFORM), "--json"],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    names = {c["name"] for c in report["captures"]}
    assert len(names) == 6 and {"rms_mm", "max_mm", "arc_pct", "in_fit", "paper_baseline", "mean_baseline"} <= set(
        report["captures"][0])
    summary = report["summary"]
    assert summary["held_out"] + summary["fitted"] == 6
    assert {"held_out", "fitted", "model", "paper_baseline", "mean_baseline", "skipped"} <= set(summary)
    fitted = [c for c in report["captures"] if c["in_fit"]]
    assert fitted and all(c["rms_mm"] < c["paper_baseline"]["rms_mm"] / 1.5 for c in fitted)


def test_inverse_design_recovers_a_reachable_target():
    from rads_model.design import design_locks

    parameters = RowParameters.from_mechanics(load_mechanics(), 11)  # whatever was fitted last
    wanted = dict(zip(parameters.lock_columns, [48, 45, 42, 40, 38, 22, 25, 40, 45]))
    target = predict_profile_shape(parameters, wanted)
    design = design_locks(parameters, target.x_mm, target.y_mm, 384.0)
    assert design.rms_mm < 1.0  # the lock set can make it: the search finds a row that close
    assert set(design.locks_deg.values()) <= {22.0, 25.0, 30.0, 35.0, 38.0, 40.0, 42.0, 45.0, 48.0}


def predict_profile_shape(parameters, locks):
    from rads_model.row_model import predict

    return predict(parameters, locks, 384.0)


def test_design_command_on_an_airfoil(tmp_path):
    png = tmp_path / "design.png"
    result = subprocess.run([sys.executable, "-m", "rads.cli", "design", "--target",
                             str(DATA / "naca_profiles" / "naca0018.dat"), "--scene",
                             str(ROOT / "scenes" / "lattice_8x11_airfoil.yaml"), "--out", str(png)],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert "[design]" not in result.stderr  # stderr is a pipe: no progress bar
    rms = float(re.search(r"RMS ([\d.]+) mm", result.stdout).group(1))
    # 8.27 mm with params/mechanics_v1.yaml (6.85 mm with the earlier row-only fit)
    assert rms < 9.0 and png.read_bytes()[:4] == b"\x89PNG"
    assert len(re.findall(r"^\s+\d+\s+\d+$", result.stdout, re.M)) == 9  # one crown per locked column


def test_bad_target_files(tmp_path):
    from rads_model.design import TargetError, read_target

    path = tmp_path / "t.dat"
    path.write_text("name\n0 0\n1 x\n")
    with pytest.raises(TargetError, match=r"t.dat: line 3: not a pair of numbers"):
        read_target(path, 384.0)
    path.write_text("0 0\n")
    with pytest.raises(TargetError, match="fewer than 3 points"):
        read_target(path, 384.0)
