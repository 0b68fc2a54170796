"""HDC regression critic: V(S) = (cos P·M_re + sin P·M_im)/D (paper eqs. 4-6), fitted to a
batch by passes of eq. 6 (:meth:`Critic.update`) or as a ridge problem (:func:`ridge_fit`)."""
import numpy as np

from . import kernels
from .linalg import cho_solve, damped_cholesky, gram, mean_diag


class Critic:
    """The complex model hypervector M = M_re + i·M_im, zero-initialised."""

    def __init__(self, D):
        self.D = int(D)
        self.M_re = np.zeros(self.D, np.float32)
        self.M_im = np.zeros(self.D, np.float32)

    def set_M_re(self, values):
        self.M_re[:] = values

    def set_M_im(self, values):
        self.M_im[:] = values

    def value(self, cos_P, sin_P, out=None):
        return kernels.critic_value(cos_P, sin_P, self.M_re, self.M_im, out=out)

    @staticmethod
    def plan(N, epochs, rng=None, block=1):
        """The visiting order of ``epochs`` passes over N samples, drawn now.

        A list with one int64 row-index array per epoch: None (trajectory order, the
        paper's) without ``rng``; with it a fresh random order each epoch, of single
        samples (``block`` = 1) or of blocks of ``block`` consecutive samples.
        Drawing the whole plan up front keeps the generator's stream the same when
        the update itself runs in another thread.
        """
        if rng is None:
            return [None] * epochs
        if block <= 1:
            return [rng.permutation(N).astype(np.int64) for _ in range(epochs)]
        offsets = np.arange(block, dtype=np.int64)
        plans = []
        for _ in range(epochs):
            starts = rng.permutation(-(-N // block)).astype(np.int64) * block
            rows = (starts[:, None] + offsets).ravel()
            plans.append(rows[rows < N])
        return plans

    def update(self, cos_P, sin_P, targets, beta, plan):
        """Passes of paper eq. 6 over the batch, one per entry of ``plan``.

        Order matters (SPEC.md): in trajectory order the critic tracks only the
        latest samples, so the default plan reshuffles every epoch. The kernel
        visits the rows in the plan's order without copying them (``rows=``).
        """
        targets = np.ascontiguousarray(targets, np.float32)
        for order in plan:
            kernels.critic_update(cos_P, sin_P, self.M_re, self.M_im, targets, beta, rows=order)

    def fit(self, cos_P, sin_P, targets, ridge):
        """critic_solver='lstsq': M from :func:`ridge_fit` (rounded to float32)."""
        M_re, M_im = ridge_fit(cos_P, sin_P, targets, self.M_re, self.M_im, ridge)
        self.M_re[:] = M_re
        self.M_im[:] = M_im


def ridge_fit(cos_P, sin_P, targets, M_re, M_im, ridge):
    """(M_re, M_im), float64, minimising ``||Z w - R||² + λ||w - w0||²``.

    V is linear in w = [M_re, M_im] with features z = [cos P, sin P]/D, so a batch's fit is
    a ridge problem regularised toward the current model w0. λ = ``ridge`` times the mean
    diagonal of ZᵀZ (which is N/(2D²): cos² + sin² = 1), so ``ridge`` is relative and does
    not depend on N or D. Solved exactly in float64 by Cholesky, in whichever of the two
    equivalent forms is smaller: the primal ``(ZᵀZ + λI)Δ = Zᵀ(R - Z w0)`` (2D x 2D) when
    2D <= N, else the dual ``Δ = Zᵀ(ZZᵀ + λI)⁻¹(R - Z w0)`` (N x N); ``w = w0 + Δ``.
    Internally in F = [cos P, sin P] = D·Z and u = w/D, for which λ and the relative
    ridge are the same.
    """
    D = cos_P.shape[1]
    F = np.empty((cos_P.shape[0], 2 * D), np.float64)
    F[:, :D], F[:, D:] = cos_P, sin_P
    u0 = np.concatenate([M_re, M_im]).astype(np.float64) / D
    resid = np.asarray(targets, np.float64) - F @ u0
    if 2 * D <= F.shape[0]:
        A = gram(F)
        du = cho_solve(damped_cholesky(A, ridge * mean_diag(A)), F.T @ resid)
    else:  # the dual: the same λ (trace FFᵀ = trace FᵀF), the same solution
        K = gram(F, rows=True)
        lam = ridge * float(np.trace(K)) / (2 * D)
        du = F.T @ cho_solve(damped_cholesky(K, lam), resid)
    w = (u0 + du) * D
    return w[:D], w[D:]
