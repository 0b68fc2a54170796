"""HDC regression critic: V(S) = (cos P·M_re + sin P·M_im)/D (paper eqs. 4-6)."""
import numpy as np

from . import kernels


class Critic:
    """The complex model hypervector M = M_re + i·M_im, zero-initialised."""

    def __init__(self, D):
        self.D = int(D)
        self.M_re = np.zeros(self.D, np.float32)
        self.M_im = np.zeros(self.D, np.float32)
        self._cos = self._sin = self._tgt = None

    def value(self, cos_P, sin_P, out=None):
        return kernels.critic_value(cos_P, sin_P, self.M_re, self.M_im, out=out)

    def update(self, cos_P, sin_P, targets, beta, epochs, rng=None, block=1):
        """``epochs`` passes of paper eq. 6 over the batch.

        Without ``rng``: trajectory order (the paper's). With ``rng`` the order is
        reshuffled every epoch (SPEC.md: in trajectory order the critic tracks only
        the latest samples). ``block`` = 1 shuffles single samples; the kernel walks
        rows in memory order, so that gathers the encodings into scratch buffers
        every epoch, which costs ten times the kernel. ``block`` = k > 1 visits
        blocks of k consecutive rows in a fresh random order instead (one kernel
        call per block, no copy); k = 8 matched single-sample shuffling on
        held-out MSE (docs/algorithm.md).
        """
        targets = np.ascontiguousarray(targets, np.float32)
        N = cos_P.shape[0]
        update = kernels.critic_update
        M_re, M_im = self.M_re, self.M_im
        if rng is None:
            for _ in range(epochs):
                update(cos_P, sin_P, M_re, M_im, targets, beta)
            return
        if block > 1:
            bounds = list(range(0, N, block))
            views = [(cos_P[b:b + block], sin_P[b:b + block], targets[b:b + block])
                     for b in bounds]
            for _ in range(epochs):
                for i in rng.permutation(len(views)):
                    c, s, t = views[i]
                    update(c, s, M_re, M_im, t, beta)
            return
        if self._cos is None or self._cos.shape != cos_P.shape:
            self._cos = np.empty_like(cos_P)
            self._sin = np.empty_like(sin_P)
            self._tgt = np.empty(N, np.float32)
        for _ in range(epochs):
            perm = rng.permutation(N)
            np.take(cos_P, perm, axis=0, out=self._cos, mode="clip")  # see Actor.update
            np.take(sin_P, perm, axis=0, out=self._sin, mode="clip")
            np.take(targets, perm, out=self._tgt, mode="clip")
            update(self._cos, self._sin, M_re, M_im, self._tgt, beta)
