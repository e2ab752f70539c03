"""The sparse Cholesky of a fixed pattern: solves, refuses what is not positive definite, guards stale factors."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from rads_model.sparse_cholesky import SparseCholesky, StaleFactorError


def _grid_laplacian(side: int) -> sp.csc_matrix:
    """A 2D grid's graph Laplacian plus the identity: sparse, symmetric positive definite."""
    path = sp.diags([-np.ones(side - 1), 2 * np.ones(side), -np.ones(side - 1)], [-1, 0, 1])
    eye = sp.identity(side)
    matrix = (sp.kron(path, eye) + sp.kron(eye, path) + sp.identity(side * side)).tocsc()
    matrix.sort_indices()
    return matrix


def test_solves_refuses_indefinite_values_and_guards_replaced_factors():
    matrix = _grid_laplacian(12)
    n = matrix.shape[0]
    cholesky = SparseCholesky(matrix.indices, matrix.indptr, n)
    assert sorted(cholesky.perm) == list(range(n))
    rhs = np.random.default_rng(3).standard_normal((n, 2))
    solve = cholesky.factor(matrix.data)
    np.testing.assert_allclose(matrix @ solve(rhs), rhs, atol=1e-10)
    np.testing.assert_allclose(matrix @ solve(rhs[:, 0]), rhs[:, 0], atol=1e-10)
    shifted = cholesky.factor(matrix.data, shift=2.0)  # the diagonal shift of a Levenberg step
    np.testing.assert_allclose((matrix + 2.0 * sp.identity(n)) @ shifted(rhs), rhs, atol=1e-10)
    with pytest.raises(StaleFactorError):
        solve(rhs)
    indefinite = matrix.data.copy()
    indefinite[cholesky.diagonal_slots[n // 2]] = -1.0
    assert cholesky.factor(indefinite) is None
    assert cholesky.factorizations == 3


def test_an_unsorted_pattern_is_refused():
    matrix = _grid_laplacian(3)
    indices = matrix.indices.copy()
    indices[[0, 1]] = indices[[1, 0]]
    with pytest.raises(ValueError, match="row indices sorted"):
        SparseCholesky(indices, matrix.indptr, matrix.shape[0])
