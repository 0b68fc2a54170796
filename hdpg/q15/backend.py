"""Training in int16 (``precision='int16'``): the int16 backend of hdpg/backend.py.

Integer (the arithmetic of hdpg/q15/golden.py, bit-exact C kernels in csrc/q15*.c):

- **Every forward pass** while collecting: the observation quantiser, the phase
  accumulator, the cos/sin table, the actor mean ``mu_q`` and the critic value
  ``V_q``, with int64 accumulators. The env receives ``mu_q * 2^-16 + noise``.
- **The batch encodings** the updates use are the int16 ``cos_q``, ``sin_q`` of
  the same quantised observations, stored as ``cos_q * 2^-15`` in the float32
  buffer (exact: 15 bits fit float32's 24).
- **The critic update** (paper eq. 6, sample by sample, csrc/learn.c calling
  csrc/q15_train.c): an int32 master copy
  ``W = M / D`` in Q(``W_FRAC``) = Q20 (range +-2048, step 9.5e-7), targets in
  Q15.16, ``beta / D`` in Q30, int64 accumulators, rounding shifts and
  saturation as stated in csrc/q15_train.c. The critic's V for the advantages
  comes from V_q.

Not integer: the actor update keeps the float32 master copy of C (Adam on the
analytic gradient with X = the dequantised int16 ``cos_q``), as an FPGA design
would keep a wider master copy; C is re-quantised (per-column exponents) when
the backend is bound after an update. Returns, advantages, the normaliser
statistics, the noise and log-probabilities stay float64, as in float training.
"""
import numpy as np

from ..errors import ObservationError
from ..forward import BoundModel, float32_model
from .formats import INT32_MAX, INT32_MIN, OUT_FRAC, W_FRAC
from .policy import QuantizedPolicy
from .quantize import quantize_model, weights_to_q15


class Q15Critic:
    """The int16 critic: its int32 master copy W = M / D in Q(W_FRAC), ``master`` =
    (W_re, W_im). ``M_re`` and ``M_im`` are the float32 values W stands for, as a copy
    (as for the float32 Critic)."""

    def __init__(self, D):
        from hdpg import _q15
        self._q15 = _q15
        self.D = int(D)
        if self.D > (1 << 15):
            raise ValueError("int16 training supports D <= 32768")
        self.W_re = np.zeros(self.D, np.int32)
        self.W_im = np.zeros(self.D, np.int32)

    @property
    def master(self):
        return self.W_re, self.W_im

    def attach(self, W_re, W_im):
        """Use these arrays as the master copy (a worker process's shared memory)."""
        self.W_re, self.W_im = W_re, W_im

    @property
    def M_re(self):
        return (self.W_re * (self.D * 2.0 ** -W_FRAC)).astype(np.float32)

    @property
    def M_im(self):
        return (self.W_im * (self.D * 2.0 ** -W_FRAC)).astype(np.float32)

    def _from_float(self, W, M):
        x = np.rint(np.asarray(M, np.float64) / self.D * 2.0 ** W_FRAC)
        W[:] = np.clip(x, INT32_MIN, INT32_MAX).astype(np.int32)

    def set_M_re(self, values):
        """W_re from float M_re (a float model, or a file without W): rint(M / D 2^W_FRAC)."""
        self._from_float(self.W_re, values)

    def set_M_im(self, values):
        self._from_float(self.W_im, values)


class Int16Backend:
    """The int16 forward pass (quantised H, B, C and critic) and the Q15Critic."""

    precision = "int16"

    def __init__(self, H, B):
        from hdpg import _q15
        self._q15 = _q15
        self.H, self.B = H, B
        self.critic = Q15Critic(H.shape[1])
        self.policy = None  # the QuantizedPolicy last bound (its int16 arrays and exponents)
        self._bound = None
        self._source = None  # copies of what self._bound was quantised from

    def bind(self, mean32, inv_std32, obs_clip, C):
        """The quantised model of these arrays and the critic: the one bound last while
        none of them has changed since (compared with copies), else quantised anew."""
        source = (mean32, inv_std32, np.float64(obs_clip), C, *self.critic.master)
        if self._source is None or not all(np.array_equal(a, b)
                                           for a, b in zip(source, self._source)):
            self._bound = self._quantise(mean32, inv_std32, obs_clip, C)
            self._source = tuple(np.array(a, copy=True) for a in source)
        return self._bound

    def bind_float32(self, mean32, inv_std32, obs_clip, C):
        """The float32 forward pass of this model (its critic by the float values of W)."""
        return float32_model(self.H, self.B, self.critic.M_re, self.critic.M_im, mean32,
                             inv_std32, obs_clip, C)

    def _quantise(self, mean32, inv_std32, obs_clip, C):
        D = self.H.shape[1]
        f = quantize_model(self.H, self.B, np.asarray(C, np.float64), np.zeros(D), np.zeros(D),
                           np.asarray(mean32, np.float64), np.asarray(inv_std32, np.float64),
                           float(obs_clip))
        f["M_re_q"], f["M_im_q"], f["m_frac"] = weights_to_q15(self.critic.W_re, self.critic.W_im)
        p = self.policy = QuantizedPolicy(**f, backend="numpy")
        model = self._q15.Q15Model(**p.fields())
        encode, scratch = self._q15.encode, {}
        s_scale, out_scale = np.float32(2.0 ** -p.s_frac), np.float32(2.0 ** -OUT_FRAC)
        cos_scale = np.float32(2.0 ** -15)

        def forward(o, s, c, si, mu, v):
            K = o.shape[0]
            if K not in scratch:
                scratch[K] = (np.empty((K, mu.shape[1]), np.int32), np.empty(K, np.int32),
                              np.empty((K, s.shape[1]), np.int16))
            mu_q, V_q, s_q = scratch[K]
            model.act(np.ascontiguousarray(o, np.float64), mu_q, V_q, s_q)
            cq, sq = encode(s_q, p.H_q, p.B_q, p.phase_shift)
            np.multiply(cq, cos_scale, out=c, casting="unsafe")
            np.multiply(sq, cos_scale, out=si, casting="unsafe")
            np.multiply(s_q, s_scale, out=s, casting="unsafe")
            np.multiply(mu_q, out_scale, out=mu, casting="unsafe")
            np.multiply(V_q, out_scale, out=v, casting="unsafe")
        def sampler(buf, low, high, clipped, stride=1, offset=0):
            return self._q15.Q15StepSampler(model, buf.raw_obs, buf.s, buf.cos, buf.sin,
                                            buf.mu, buf.values, buf.actions, buf.noise,
                                            low, high, clipped, stride, offset)
        return BoundModel(forward, (mean32, inv_std32, C, self.critic.W_re, self.critic.W_im),
                          sampler)


def int16_policy(arrays, cfg, act_low, act_high):
    """A deterministic int16 policy f(obs_rows) -> clipped actions for a model's arrays."""
    cfg.check_int16()
    qp = QuantizedPolicy.from_arrays(arrays, cfg.obs_clip)

    def policy(rows):
        rows = np.asarray(rows, np.float64)
        if not np.all(np.isfinite(rows)):
            raise ObservationError("observation holds NaN or inf")
        return np.clip(qp.predict(rows).astype(np.float64), act_low, act_high)
    return policy
