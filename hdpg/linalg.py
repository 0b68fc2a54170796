"""Dense linear algebra shared by the least-squares critic and the natural policy step:
a Gram matrix by BLAS syrk and a damped Cholesky factor, both in float64.

Both run in NumPy/SciPy's BLAS (OpenBLAS here), whose thread count is its own
(``OPENBLAS_NUM_THREADS``), not ``hdpg train --threads``'s.
"""
import numpy as np
import scipy.linalg
from scipy.linalg.blas import dsyrk


def gram_upper(A, rows=False):
    """AᵀA (or AAᵀ with ``rows``), float64, for A (N x k, float32 or float64): BLAS syrk,
    the upper triangle only (the strict lower triangle is 0)."""
    A64 = np.asarray(A, np.float64)
    return dsyrk(1.0, A64.T, trans=1 if rows else 0)  # A64.T is Fortran-ordered: no copy


def symmetric(upper):
    """The full symmetric matrix of an upper triangle (a new array)."""
    return np.triu(upper) + np.triu(upper, 1).T


def mean_diag(A):
    return float(np.mean(np.diag(A)))


def damped_cholesky(upper, lam):
    """Cholesky factor of A + λ·I from A's upper triangle (for :func:`cho_solve`)."""
    A = upper.copy()
    A[np.diag_indices_from(A)] += lam
    return scipy.linalg.cho_factor(A, lower=False, overwrite_a=True, check_finite=False)


def cho_solve(factor, b):
    return scipy.linalg.cho_solve(factor, b, check_finite=False)
