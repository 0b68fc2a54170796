"""The model's forward pass as the collectors run it: what a backend's ``bind``
returns (:class:`BoundModel`), and the float32 one over arrays read in place
(:func:`float32_model`). The collection step of each is one C call per step:
kernels.StepSampler (float32), hdpg._q15.Q15StepSampler (int16)."""
from typing import Callable, NamedTuple, Tuple

import numpy as np

from . import kernels


class BoundModel(NamedTuple):
    """The model as it stands, as a collector runs it (hdpg/backend.py's ``bind``)."""
    forward: Callable
    arrays: Tuple[np.ndarray, ...]
    sampler: Callable  # (buf, low, high, clipped, stride=1, offset=0) -> sample(t, obs)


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
