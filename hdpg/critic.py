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

    def update(self, cos_P, sin_P, targets, beta, epochs, rng=None):
        """``epochs`` passes of paper eq. 6 over the batch.

        With ``rng`` the sample order is a fresh permutation every epoch (SPEC.md:
        in trajectory order the critic tracks only the latest samples); without
        it, the trajectory order (the paper's). Shuffled copies go into scratch
        buffers kept between calls, because the kernel walks rows in memory order.
        """
        targets = np.ascontiguousarray(targets, np.float32)
        N = cos_P.shape[0]
        if rng is None:
            for _ in range(epochs):
                kernels.critic_update(cos_P, sin_P, self.M_re, self.M_im, targets, beta)
            return
        if self._cos is None or self._cos.shape != cos_P.shape:
            self._cos = np.empty_like(cos_P)
            self._sin = np.empty_like(sin_P)
            self._tgt = np.empty(N, np.float32)
        for _ in range(epochs):
            perm = rng.permutation(N)
            np.take(cos_P, perm, axis=0, out=self._cos)
            np.take(sin_P, perm, axis=0, out=self._sin)
            np.take(targets, perm, out=self._tgt)
            kernels.critic_update(self._cos, self._sin, self.M_re, self.M_im, self._tgt, beta)
