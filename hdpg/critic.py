"""HDC regression critic: V(S) = (cos P·M_re + sin P·M_im)/D (paper eqs. 4-6), fitted to a
batch by passes of eq. 6 (:meth:`Critic.update`)."""
import numpy as np

from . import kernels


class Critic:
    """The complex model hypervector M = M_re + i·M_im, zero-initialised.

    As for every critic (hdpg/q15/backend.py's Q15Critic too): ``master`` is the pair
    of arrays the update writes in place and a forward pass reads (here float32 M_re,
    M_im), and ``M_re``, ``M_im`` are the float32 values of M as a copy the caller
    owns."""

    def __init__(self, D):
        self.D = int(D)
        self.master = (np.zeros(self.D, np.float32), np.zeros(self.D, np.float32))

    @property
    def M_re(self):
        return self.master[0].copy()

    @property
    def M_im(self):
        return self.master[1].copy()

    def attach(self, M_re, M_im):
        """Use these arrays as the master copy (a worker process's shared memory)."""
        self.master = (M_re, M_im)

    def set_M_re(self, values):
        self.master[0][:] = values

    def set_M_im(self, values):
        self.master[1][:] = values

    @staticmethod
    def plan(N, epochs, rng=None):
        """The visiting order of ``epochs`` passes over N samples, drawn now.

        A list with one int64 row-index array per epoch: None (trajectory order, the
        paper's) without ``rng``; with it a fresh random order each epoch. Drawing the
        whole plan up front keeps the generator's stream the same when the update
        itself runs in another thread.
        """
        if rng is None:
            return [None] * epochs
        return [rng.permutation(N).astype(np.int64) for _ in range(epochs)]

    def update(self, cos_P, sin_P, targets, beta, plan):
        """Passes of paper eq. 6 over the batch, one per entry of ``plan``.

        Order matters (docs/algorithm.md): in trajectory order the critic tracks only the
        latest samples, so the default plan reshuffles every epoch. The kernel
        visits the rows in the plan's order without copying them (``rows=``).
        """
        targets = np.ascontiguousarray(targets, np.float32)
        M_re, M_im = self.master
        for order in plan:
            kernels.critic_update(cos_P, sin_P, M_re, M_im, targets, beta, rows=order)
