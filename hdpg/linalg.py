"""Dense linear algebra shared by the least-squares critic and the natural policy step:
a Gram matrix and a damped Cholesky solve, in float64.

NumPy's matmul and ``np.linalg.cholesky`` release the GIL, so these run beside the
other half of the update (``parallel_update``); SciPy's f2py wrappers of the same BLAS
and LAPACK routines (``scipy.linalg.blas.dsyrk``, ``cho_factor``) were measured to hold
it, stalling the actor's thread for the whole factorisation. Only the two triangular
solves (O(n²) per right-hand side, milliseconds) go through SciPy. The BLAS has its own
thread count (``OPENBLAS_NUM_THREADS``), not ``hdpg train --threads``'s.
"""
import numpy as np
from scipy.linalg import solve_triangular


def gram(A, rows=False):
    """AᵀA (or AAᵀ with ``rows``), float64, for A (N x k, float32 or float64). NumPy
    computes a product of an array with its own transpose by BLAS syrk."""
    A64 = np.asarray(A, np.float64)
    return A64 @ A64.T if rows else A64.T @ A64


def mean_diag(A):
    return float(np.mean(np.diag(A)))


def damped_cholesky(A, lam):
    """The lower Cholesky factor L of A + λ·I (A symmetric positive semi-definite, λ > 0)."""
    A = A.copy()
    A[np.diag_indices_from(A)] += lam
    return np.linalg.cholesky(A)


def cho_solve(L, b):
    """x with L·Lᵀ·x = b (b a vector or a matrix of columns)."""
    y = solve_triangular(L, b, lower=True, check_finite=False)
    return solve_triangular(L.T, y, lower=False, check_finite=False)
