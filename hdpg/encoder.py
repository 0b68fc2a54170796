"""The fixed random projection P = S·H + B shared by actor and critic.

``H`` (n x D) is drawn i.i.d. N(0, 1/bandwidth²) and ``B`` (D) i.i.d. U(0, 2π),
once, from the seeded generator; neither is ever trained. The actor reads
X = cos P and the critic Z = e^{iP} = (cos P, sin P); both come from one
``kernels.encode`` call (or from the fused ``kernels.act`` on the hot path).
"""
import numpy as np

from . import kernels


class Encoder:
    """H and B, and the encodings of observation batches."""

    def __init__(self, H, B):
        self.H = np.ascontiguousarray(H, np.float32)
        self.B = np.ascontiguousarray(B, np.float32)
        if self.H.ndim != 2 or self.B.shape != (self.H.shape[1],):
            raise ValueError(f"H {self.H.shape} and B {self.B.shape} do not fit")

    @classmethod
    def random(cls, n, D, bandwidth, rng):
        """Draw H ~ N(0, 1/bandwidth²) (n x D) and B ~ U(0, 2π) (D) from ``rng``."""
        H = rng.standard_normal((n, D)) / bandwidth
        B = rng.uniform(0.0, 2.0 * np.pi, D)
        return cls(H.astype(np.float32), B.astype(np.float32))

    @property
    def n(self):
        return self.H.shape[0]

    @property
    def D(self):
        return self.H.shape[1]

    def encode(self, S, cos_out=None, sin_out=None):
        """(cos P, sin P) for normalised observations S (N x n, float32)."""
        S = np.ascontiguousarray(S, np.float32)
        return kernels.encode(S, self.H, self.B, cos_out=cos_out, sin_out=sin_out)
