"""HDC regression critic: V(S) = (cos P·M_re + sin P·M_im)/D (paper eqs. 4-6)."""
import numpy as np

from . import kernels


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
