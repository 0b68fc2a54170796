"""The arithmetic a model runs in: float32, or int16 fixed point.

A backend owns the critic and gives, for the model as it stands, the fused
forward pass the collectors call once per step:

    model = backend.bind(mean32, inv_std32, obs_clip, C)
    model.forward(o, s, c, si, mu, v)   # raw obs rows in; normalised obs, cos P,
                                        # sin P, μ and V out (kernels.act's outputs)
    sample = model.sampler(buf, low, high, clipped)
    sample(t, obs)                      # step t of the batch: obs into the buffer,
                                        # the forward pass, μ + noise, the clip

Everything it reads is passed in explicitly (no reference back to the agent).
The float32 backend reads the arrays in place, so in-batch normaliser merges
and the updates are seen at once; the int16 backend quantises them when bound
(after each update), see hdpg/q15/backend.py. ``model.arrays`` are what
worker processes copy to run the same forward pass themselves: mean, inv_std
and C (float32), and the critic's master copy (float32 M_re, M_im, or the
int16 critic's int32 W_re, W_im).
"""
from typing import Callable, NamedTuple, Tuple

import numpy as np

from . import kernels
from .critic import Critic


class BoundModel(NamedTuple):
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


class Float32Backend:
    """kernels.act and the float32 Critic."""

    precision = "float32"

    def __init__(self, H, B):
        self.H, self.B = H, B
        self.critic = Critic(H.shape[1])

    def model_changed(self):
        """Nothing to do: bind() reads the arrays in place."""

    def bind(self, mean32, inv_std32, obs_clip, C):
        return float32_model(self.H, self.B, self.critic.M_re, self.critic.M_im, mean32,
                             inv_std32, obs_clip, C)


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


def make_backend(precision, H, B):
    """The backend for ``precision`` ('float32' or 'int16') over the encoder's H, B."""
    if precision == "float32":
        return Float32Backend(H, B)
    if precision == "int16":
        from .q15.backend import Int16Backend
        return Int16Backend(H, B)
    raise ValueError(f"unknown precision {precision!r} (float32 or int16)")
