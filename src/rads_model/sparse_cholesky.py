"""Sparse Cholesky factorization of a fixed symmetric pattern (ROS-free; CHOLMOD, METIS).

Nets have a fixed sparsity pattern.  A nested-dissection ordering of its graph (METIS,
through ``pymetis``) and CHOLMOD's symbolic analysis (through ``cvxopt``) are computed
once; each factorization then hands the new values to CHOLMOD's supernodal numeric
Cholesky, which also tells whether the matrix is positive definite.  On a 50 x 50 net the
factor has a third of the entries of a reverse Cuthill-McKee band (1.9 M against 5.8 M).
"""

from __future__ import annotations

from typing import Callable, Optional

import numpy as np
import pymetis
from cvxopt import cholmod, matrix, spmatrix


class StaleFactorError(RuntimeError):
    """A solve with a factorization that a later ``factor`` call has replaced."""


class SparseCholesky:
    """Factor symmetric matrices that share one CSC pattern (``indices``, ``indptr``, both triangles).

    One factorization is live at a time: ``factor`` overwrites the previous one, whose solve
    function then raises ``StaleFactorError``.
    """

    def __init__(self, indices: np.ndarray, indptr: np.ndarray, size: int):
        columns = np.repeat(np.arange(size), np.diff(indptr))
        rows = np.asarray(indices)
        lower = rows >= columns
        self.size = size
        self.lower_slots = np.flatnonzero(lower)
        self.diagonal_slots = np.flatnonzero(rows == columns)
        if not np.all(np.diff(columns[lower] * size + rows[lower]) > 0):
            raise ValueError("the pattern must be CSC with its row indices sorted in every column")
        self._rows, self._columns = rows[lower].astype(np.int64), columns[lower].astype(np.int64)
        self._lower_diagonal = np.flatnonzero(self._rows == self._columns)
        off = rows != columns
        adjacency = pymetis.CSRAdjacency(
            np.concatenate([[0], np.cumsum(np.bincount(columns[off], minlength=size))]).astype(np.int64),
            rows[off][np.argsort(columns[off], kind="stable")].astype(np.int64))
        self.perm = np.asarray(pymetis.nested_dissection(adjacency)[0], dtype=np.int64)
        # the lower triangle in CSC order (column by column, rows ascending), as CHOLMOD stores it
        self._matrix = spmatrix(1.0, self._rows, self._columns, (size, size))
        self._factor = cholmod.symbolic(self._matrix, p=matrix(self.perm.tolist(), tc="i"), uplo="L")
        self._generation = 0
        self.factorizations = 0  # numeric factorizations so far (positive definite or not)

    def factor(self, data: np.ndarray, shift: float = 0.0) -> Optional[Callable[[np.ndarray], np.ndarray]]:
        """A solve function for the matrix with values ``data`` (+ ``shift`` on the diagonal),
        or None if that matrix is not positive definite."""
        values = data[self.lower_slots]
        if shift:
            values[self._lower_diagonal] += shift
        self._generation += 1
        self.factorizations += 1
        generation, factor = self._generation, self._factor
        try:
            self._matrix.V = matrix(values)
            cholmod.numeric(self._matrix, factor)
        except ArithmeticError:
            return None

        def solve(rhs: np.ndarray) -> np.ndarray:
            if generation != self._generation:
                raise StaleFactorError("this factorization was replaced by a later one")
            right = matrix(np.ascontiguousarray(rhs, dtype=float).reshape(self.size, -1))
            cholmod.solve(factor, right)
            return np.array(right).reshape(np.shape(rhs))
        return solve
