"""The lock strand: names and fall-outs, cell angles, distinct stable states, validation command."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT
from rads_model.captures import read_markerxyz
from rads_model.strand_model import (StrandParameters, cell_angles_deg, crowns_from_strand_name,
                                     placed_from_strand_name, stable_states, strand_profile)

STRAND = ROOT / "data" / "lock_strand" / "markerxyz_public.csv"


def held(name):
    """The crowns a state name says held (its fallen-out ones apart)."""
    return crowns_from_strand_name(name)[0]


@pytest.fixture(scope="module")
def states():
    return read_markerxyz(STRAND)


def test_lock_names_and_the_documented_fall_outs():
    assert held("AOM_L0_2.csv") == {}
    assert held("AOM_L3_1_4_7_303030_1") == {1: 30.0, 4: 30.0, 7: 30.0}
    assert held("AOM_L3_1_2_3_303030_2") == {1: 30.0, 3: 30.0}  # the middle crown falls out
    assert held("AOM_L3_4_5_6_303030_1") == {4: 30.0, 6: 30.0}
    assert held("AOM_L3_10_11_12_303030_1") == {12: 30.0}  # only 12 holds
    assert held("AOM_L3_1_2_4_303030_1") == {1: 30.0, 2: 30.0, 4: 30.0}
    for bad in ("AOM_L3_1_4_303030_1", "AOM_L2_1_4_3030", "t1_45_45_40_40_35_30_30_40_45", "AOM_L0_3_1"):
        assert crowns_from_strand_name(bad) is None


def test_a_crown_that_fell_out_leaves_its_cell_where_it_put_it():
    """Placed, then fallen out: the play operator keeps the cell open, so the strand is as long as with it held."""
    assert crowns_from_strand_name("AOM_L3_10_11_12_303030_1") == ({12: 30.0}, {10: 30.0, 11: 30.0})
    assert placed_from_strand_name("AOM_L3_4_5_6_303030_2") == {4: 30.0, 5: 30.0, 6: 30.0}
    parameters = StrandParameters(flat_pitch_mm=37.0, pitch_gain_mm_per_deg=0.25, gravity_per_mm=1e-5)
    held_only = cell_angles_deg({12: 30.0}, parameters)
    placed = cell_angles_deg(placed_from_strand_name("AOM_L3_10_11_12_303030_1"), parameters)
    assert np.allclose(placed[9:], 30.0) and held_only[9] < 30.0 - parameters.tolerance_deg


def test_locks_open_their_neighbours_within_the_die_off():
    parameters = StrandParameters(flat_pitch_mm=37.0, pitch_gain_mm_per_deg=0.25, gravity_per_mm=1e-5)
    angles = cell_angles_deg({4: 30.0}, parameters)
    dphi = parameters.tolerance_deg
    assert math.isclose(angles[3], 30.0)
    assert np.allclose(angles[[2, 4]], 30.0 - dphi) and np.allclose(angles[[1, 5]], 30.0 - 2 * dphi)
    assert np.allclose(angles[[0, 6, 7, 8, 9, 10, 11]], 0.0)  # beyond the die-off distance


def test_a_heavy_strand_has_distinct_stable_states_ordered_by_energy(states):
    """Where the weight matters the same locks give several equilibria (the solver finds and ranks them)."""
    heavy = StrandParameters(flat_pitch_mm=37.3, pitch_gain_mm_per_deg=0.26, gravity_per_mm=4e-5)
    profile = strand_profile("AOM_L3_1_4_7_303030_1", states["AOM_L3_1_4_7_303030_1.csv"])
    found = stable_states(heavy, held(profile.name),
                          np.column_stack([profile.along_mm, profile.height_mm]))
    assert len(found) >= 2
    energies = [s.energy for s in found]
    assert energies == sorted(energies)
    peaks = [s.x_mm[np.argmax(s.y_mm)] for s in found]
    assert max(peaks) - min(peaks) > 50.0  # different shapes (the arch sits elsewhere), not one state twice
    for shape in found:  # every state holds the measured ends and stays on or above the lower end
        assert abs(shape.x_mm[-1] - profile.along_mm[-1]) < 1e-3 and abs(shape.y_mm[-1] - profile.height_mm[-1]) < 1e-3
        assert shape.y_mm.min() >= min(profile.height_mm[0], profile.height_mm[-1]) - 1e-3


def test_a_light_strand_has_one_state():
    light = StrandParameters(flat_pitch_mm=37.3, pitch_gain_mm_per_deg=0.26, gravity_per_mm=3e-6)
    ends = np.array([[0.0, 20.0], [390.0, 20.0]])
    found = stable_states(light, {4: 30.0}, ends)
    assert len(found) == 1
    assert found[0].y_mm.max() > 80.0  # 450 mm of strand over 390 mm: one tall arch


def test_strand_that_cannot_reach_its_ends_is_a_clear_error():
    from rads_model.profile_solver import SolverError

    short = StrandParameters(flat_pitch_mm=30.0, pitch_gain_mm_per_deg=0.0, gravity_per_mm=1e-5)
    with pytest.raises(SolverError, match=r"cannot reach its held ends \(390.0 mm apart\)"):
        stable_states(short, {}, np.array([[0.0, 0.0], [390.0, 0.0]]))


def test_a_state_of_the_model_relaxes_to_itself_and_a_measured_one_is_scored_apart():
    """The relaxed score is the model's own equilibrium reached from the measured shape: zero for a
    state the model predicts; on a measured state, how far the model lets it move."""
    from rads_model.captures import Profile
    from rads_model.strand_model import relaxed_from_measured

    parameters = StrandParameters(flat_pitch_mm=37.3, pitch_gain_mm_per_deg=0.26, gravity_per_mm=1e-5,
                                  dead_band_deg=8.0, marker_offset_mm=6.0)
    crowns = {4: 30.0, 9: 30.0}
    state = stable_states(parameters, crowns, np.array([[0.0, 20.0], [390.0, 20.0]]))[0]
    own = Profile("own", state.marker_x_mm, state.marker_y_mm, 0, 390.0)
    assert relaxed_from_measured(parameters, "own", own, crowns).rms_mm < 0.5
    measured = strand_profile("AOM_L3_3_8_11_303030_1", read_markerxyz(STRAND)["AOM_L3_3_8_11_303030_1.csv"])
    placed = placed_from_strand_name(measured.name)
    assert relaxed_from_measured(parameters, measured.name, measured, placed).rms_mm > 3.0


def test_validate_strand_command(tmp_path):
    result = subprocess.run([sys.executable, "-m", "rads.cli", "validate", "--strand", str(STRAND), "--json"],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert len(report["captures"]) == 27
    first = report["captures"][0]
    assert {"name", "rms_mm", "max_mm", "arc_pct", "state_rank", "states", "relaxed_rms_mm"} <= set(first)
    summary = report["summary"]
    assert summary["held_out"] + summary["fitted"] == 27 and summary["fitted"] > 0
    # the model beats the paper's relations by far on the states it was not fitted on
    assert summary["model"]["mean_rms_mm"] < summary["paper_baseline"]["mean_rms_mm"] / 2
    one = subprocess.run([sys.executable, "-m", "rads.cli", "validate", "--strand", str(STRAND), "--max-states", "1",
                          "--json"], capture_output=True, text=True, timeout=300)
    assert one.returncode == 0, one.stderr
    for capture in json.loads(one.stdout)["captures"]:  # one state predicted: the lowest-energy one
        assert capture["states"] == 1 and capture["rms_mm"] == capture["top_state_rms_mm"]
    table = subprocess.run([sys.executable, "-m", "rads.cli", "validate", "--strand", str(STRAND)],
                           capture_output=True, text=True, timeout=300)
    assert table.returncode == 0 and "AOM_L3_1_4_7_303030_2" in table.stdout and "mean_baseline" in table.stdout
    mixed = subprocess.run([sys.executable, "-m", "rads.cli", "validate", "--strand", str(STRAND), "--flat-pitch-mm",
                            "36"], capture_output=True, text=True, timeout=60)
    assert mixed.returncode == 2 and "--captures only" in mixed.stderr
    bad = tmp_path / "bad.csv"
    bad.write_text("file,marker,x\n")
    broken = subprocess.run([sys.executable, "-m", "rads.cli", "validate", "--strand", str(bad)],
                            capture_output=True, text=True, timeout=60)
    assert broken.returncode != 0 and "bad.csv: line 1" in broken.stderr


def test_stored_parameters_load_and_bad_files_are_named(tmp_path):
    from rads_model.mechanics import load_mechanics

    stored = load_mechanics(ROOT / "params" / "mechanics_v1.yaml")
    assert stored.fitted_on and stored.gravity_per_mm > 0 and 0 < stored.pitch_gain_mm_per_deg < 1
    strand = StrandParameters.from_mechanics(stored)
    assert strand.dead_band_deg == stored.dead_band_deg and strand.cells == 12
    bad = tmp_path / "mechanics.yaml"
    bad.write_text("pitch_gain_mm_per_deg: 0.2\ndead_band_deg: 8\ngravity_per_mm: 1e-5\nclamp_start_deg: 28\nwobble: 1\n")
    with pytest.raises(ValueError, match=r"mechanics.yaml: wobble: unknown key"):
        load_mechanics(bad)
    bad.write_text("pitch_gain_mm_per_deg: 0.2\ndead_band_deg: -1\ngravity_per_mm: 1.0e-5\nclamp_start_deg: 28\n")
    with pytest.raises(ValueError, match=r"dead_band_deg: must be a finite number >= 0"):
        load_mechanics(bad)
