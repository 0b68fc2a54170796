"""The arithmetic a model runs in: float32, or int16 fixed point. The choice is made
once, by :func:`make_backend`; the rest of hdpg asks the backend.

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
and the updates are seen at once; the int16 backend quantises them when bound,
and again at the next bind after any of them changed (hdpg/q15/backend.py), so
no caller has to say so. ``model.arrays`` are what worker processes copy into
shared memory to run the same bind themselves (hdpg/workers.py): mean, inv_std
and C (float32), and the critic's master copy (``critic.master``: float32 M_re,
M_im, or the int16 critic's int32 W_re, W_im).

``bind_float32`` is the float32 forward pass of the same model, whatever the
backend (an int16-trained model's critic through its float values M_re, M_im).
"""
from .critic import Critic
from .forward import float32_model


class Float32Backend:
    """kernels.act and the float32 Critic."""

    precision = "float32"

    def __init__(self, H, B):
        self.H, self.B = H, B
        self.critic = Critic(H.shape[1])

    def bind(self, mean32, inv_std32, obs_clip, C):
        return float32_model(self.H, self.B, *self.critic.master, mean32, inv_std32,
                             obs_clip, C)

    bind_float32 = bind


def make_backend(precision, H, B):
    """The backend for ``precision`` ('float32' or 'int16') over the encoder's H, B."""
    if precision == "float32":
        return Float32Backend(H, B)
    if precision == "int16":
        from .q15.backend import Int16Backend
        return Int16Backend(H, B)
    raise ValueError(f"unknown precision {precision!r} (float32 or int16)")
