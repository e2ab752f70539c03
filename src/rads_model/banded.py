"""Banded Cholesky factorization of a fixed sparse symmetric pattern (ROS-free, scipy).

Nets have a fixed sparsity pattern: a reverse Cuthill-McKee ordering, computed once,
packs it into a narrow band; each factorization then copies the new values into the
band and calls LAPACK's banded Cholesky, which also tells whether the matrix is
positive definite.
"""

from __future__ import annotations

from typing import Callable, Optional

import numpy as np
from scipy.linalg import LinAlgError, cho_solve_banded, cholesky_banded
from scipy.sparse import csc_matrix
from scipy.sparse.csgraph import reverse_cuthill_mckee


class BandedCholesky:
    """Factor symmetric matrices that share one CSC pattern (``indices``, ``indptr``)."""

    def __init__(self, indices: np.ndarray, indptr: np.ndarray, size: int):
        pattern = csc_matrix((np.ones(len(indices)), indices, indptr), shape=(size, size))
        self.perm = reverse_cuthill_mckee(pattern, symmetric_mode=True).astype(np.intp)
        inverse = np.empty(size, dtype=np.intp)
        inverse[self.perm] = np.arange(size)
        columns = np.repeat(np.arange(size), np.diff(indptr))
        i, j = inverse[indices], inverse[columns]
        upper = i <= j
        self.upper_slots = np.flatnonzero(upper)
        self.bandwidth = int((j - i)[upper].max()) if upper.any() else 0
        self.size = size
        self._positions = (self.bandwidth + i[upper] - j[upper]) * size + j[upper]
        self.diagonal_slots = np.flatnonzero(indices == columns)

    def factor(self, data: np.ndarray, shift: float = 0.0) -> Optional[Callable[[np.ndarray], np.ndarray]]:
        """A solve function for the matrix with values ``data`` (+ ``shift`` on the diagonal),
        or None if that matrix is not positive definite."""
        band = np.zeros((self.bandwidth + 1, self.size))
        band.ravel()[self._positions] = data[self.upper_slots]
        band[self.bandwidth] += shift
        try:
            factor = cholesky_banded(band, lower=False, check_finite=False)
        except LinAlgError:
            return None

        def solve(rhs: np.ndarray) -> np.ndarray:
            x = np.empty_like(rhs)
            x[self.perm] = cho_solve_banded((factor, False), rhs[self.perm], check_finite=False)
            return x
        return solve
