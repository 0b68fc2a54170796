"""The model's forward pass as the collectors run it: what a backend's ``bind``
returns (:class:`BoundModel`), the float32 one over arrays read in place
(:func:`float32_model`), and the NumPy step over any forward pass
(:class:`ViewSampler`, the int16 model's)."""
from typing import Callable, NamedTuple, Tuple

import numpy as np

from . import kernels


class BoundModel(NamedTuple):
    """The model as it stands, as a collector runs it (hdpg/backend.py's ``bind``)."""
    forward: Callable
    arrays: Tuple[np.ndarray, ...]
    sampler: Callable  # (buf, low, high, clipped, stride=1, offset=0) -> sample(t, obs)


class ViewSampler:
    """sample(t, obs) from a forward pass and NumPy, over the rows of step t
    (t·stride + offset, K of them, K = clipped.shape[0]): copy obs in, forward,
    actions = μ + noise, clipped = min(max(actions, low), high). The int16
    model's step; the float32 one is the kernel kernels.StepSampler, which
    computes the same in C."""

    def __init__(self, forward, buf, low, high, clipped, stride=1, offset=0):
        self.forward, self.clipped = forward, clipped
        self.low, self.high = low, high
        K = clipped.shape[0]
        arrays = (buf.raw_obs, buf.s, buf.cos, buf.sin, buf.mu, buf.values, buf.actions,
                  buf.noise)
        self.views = [tuple(a[t * stride + offset:t * stride + offset + K] for a in arrays)
                      for t in range((buf.N - offset - K) // stride + 1)]

    def __call__(self, t, obs):
        o, s, c, si, mu, v, a, noise = self.views[t]
        np.copyto(o, obs)
        self.forward(o, s, c, si, mu, v)
        np.add(mu, noise, out=a)
        np.maximum(a, self.low, out=self.clipped)
        np.minimum(self.clipped, self.high, out=self.clipped)



def float32_model(H, B, M_re, M_im, mean32, inv_std32, obs_clip, C):
    """The float32 forward pass (kernels.act) over these arrays, read in place; also the
    float32 view of an int16-trained model (its critic's float M_re, M_im)."""
    act, clip = kernels.act, np.float32(obs_clip)

    def forward(o, s, c, si, mu, v):
        act(o, mean32, inv_std32, clip, H, B, C, M_re, M_im, s, c, si, mu, v)

    def sampler(buf, low, high, clipped, stride=1, offset=0):
        return kernels.StepSampler(mean32, inv_std32, clip, H, B, C, M_re, M_im, buf.raw_obs,
                                   buf.s, buf.cos, buf.sin, buf.mu, buf.values, buf.actions,
                                   buf.noise, low, high, clipped, stride, offset)
    return BoundModel(forward, (mean32, inv_std32, C, M_re, M_im), sampler)
