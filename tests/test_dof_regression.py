"""The authors' 20-cell die-off sweep, recomputed with the project's play operator."""

import ast
import csv

import numpy as np

from conftest import DATA
from rads_model.dof_sweep import ChainSweep, dof_table, free_cell_counts

FIXTURE = DATA / "authors_dof"


def test_every_row_of_the_authors_dof_table_is_reproduced():
    expected = np.loadtxt(FIXTURE / "DO_number_array.csv", delimiter=",")
    gaps = np.unique(expected[:, 0])
    angles = np.unique(expected[:, 1])
    assert len(expected) == 306 and len(gaps) == 6 and len(angles) == 51
    computed = dof_table(gaps, angles)
    np.testing.assert_array_equal(computed, expected)


def test_the_list_form_of_the_fixture_agrees_with_the_table():
    with open(FIXTURE / "data_from_1D_DOF.csv", newline="") as handle:
        rows = [[ast.literal_eval(cell) for cell in row] for row in csv.reader(handle)]
    assert len(rows) == 6
    for angles, counts, _angles_again, gaps, dof in rows:
        gap = gaps[0]
        assert set(gaps) == {gap}
        np.testing.assert_array_equal(free_cell_counts(gap, angles), counts)
        assert dof == counts


def test_count_grows_with_backlash_and_never_exceeds_the_chain():
    sweep = ChainSweep()
    counts = [free_cell_counts(gap, [40.0])[0] for gap in (0.5, 1.0, 2.0, 4.0, 8.0, 100.0)]
    assert counts == sorted(counts)
    assert counts[-1] == sweep.cells - 1  # every cell but the fixed one
    assert free_cell_counts(0.0, [40.0])[0] == 0  # rigid chain: nothing is free
