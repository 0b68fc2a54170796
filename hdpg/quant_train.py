"""Training in int16 (issue 4, item 4): what is integer and what is not.

Integer (the arithmetic of hdpg/q15/golden.py, bit-exact C kernels in csrc/q15.c and
csrc/q15_train.c):

- **Every forward pass** while collecting: the observation quantiser, the phase
  accumulator, the cos/sin table, the actor mean ``mu_q`` and the critic value
  ``V_q`` (``hdpg_act_q15``), with int64 accumulators. The env receives
  ``mu_q * 2^-16 + noise``.
- **The batch encodings** the updates use are the int16 ``cos_q``, ``sin_q`` of
  the same quantised observations (``hdpg_encode_q15``), stored as
  ``cos_q * 2^-15`` in the float32 buffer (exact: 15 bits fit float32's 24).
- **The critic update** (paper eq. 6, sample by sample): an int32 master copy
  ``W = M / D`` in Q(``W_FRAC``) = Q20 (range +-2048, step 9.5e-7), targets
  ``R_q`` in Q15.16, ``beta / D`` in Q30, int64 accumulators, rounding shifts
  and saturation as stated in csrc/q15_train.c (golden model:
  ``hdpg.q15.golden.critic_update``). The critic's V for the advantages comes from V_q.

Not integer:

- **The actor update** keeps the float32 master copy of C (Adam on the
  analytic gradient ``X^T G`` with X = the dequantised int16 ``cos_q``), as an
  FPGA design would keep a wider master copy. After each update C is
  re-quantised to int16 (per-column exponents, as ``hdpg.q15.quantize.quantize_model``)
  for the next collection.
- Returns, advantages (float64), the running normaliser statistics, the
  exploration noise and log-probabilities (float64), as in the float trainer.

``Q15Training`` holds this state; the agent (``HDPGConfig.precision = "int16"``)
uses its ``act`` (same signature as ``kernels.act``) and its ``critic`` (the
``Critic`` interface).
"""
import numpy as np

from .q15.formats import INT32_MAX, INT32_MIN, OUT_FRAC, W_FRAC
from .q15.policy import QuantizedPolicy
from .q15.quantize import quantize_model, quantize_targets, step_q, weights_to_q15


class Q15Critic:
    """The int16 critic with its int32 master copy; the ``Critic`` interface of
    hdpg/critic.py (``M_re``/``M_im`` are float32 views M = W 2^-w_frac D, for
    saving and for the float-precision tools)."""

    def __init__(self, D, owner):
        from hdpg import _q15
        self._q15 = _q15
        self.D = int(D)
        if self.D > (1 << 15):
            raise ValueError("int16 training supports D <= 32768")
        self.W_re = np.zeros(self.D, np.int32)
        self.W_im = np.zeros(self.D, np.int32)
        self._owner = owner

    @property
    def M_re(self):
        return (self.W_re * (self.D * 2.0 ** -W_FRAC)).astype(np.float32)

    @property
    def M_im(self):
        return (self.W_im * (self.D * 2.0 ** -W_FRAC)).astype(np.float32)

    def load_float(self, M_re, M_im):
        """Set W from float M (a saved model): W = rint(M / D 2^w_frac), saturated."""
        for W, M in ((self.W_re, M_re), (self.W_im, M_im)):
            x = np.rint(np.asarray(M, np.float64) / self.D * 2.0 ** W_FRAC)
            W[:] = np.clip(x, INT32_MIN, INT32_MAX).astype(np.int32)
        self._owner.dirty = True

    plan = staticmethod(lambda *a, **k: __import__("hdpg.critic", fromlist=["Critic"])
                        .Critic.plan(*a, **k))

    def update(self, cos_P, sin_P, targets, beta, plan):
        """Paper eq. 6 in fixed point over the batch (see csrc/q15_train.c). cos_P, sin_P
        are the float32 buffers holding cos_q 2^-15 exactly; they are turned back into
        int16 without loss."""
        cq = np.rint(np.asarray(cos_P, np.float32) * 32768.0).astype(np.int16)
        sq = np.rint(np.asarray(sin_P, np.float32) * 32768.0).astype(np.int16)
        R = quantize_targets(targets)
        st = step_q(beta, self.D)
        for order in plan:
            self._q15.critic_update(cq, sq, self.W_re, self.W_im, R, st, W_FRAC, rows=order)
        self._owner.dirty = True


class Q15Training:
    """The int16 state of an agent being trained: the quantised H and B (fixed),
    C and the critic re-quantised from their master copies whenever they changed
    (lazily, at the next forward pass), and the per-step ``act``."""

    def __init__(self, agent):
        from hdpg import _q15
        self._q15 = _q15
        self.agent = agent
        self.dirty = True
        self.critic = Q15Critic(agent.dim, self)
        self._model = None
        self._mu = self._V = self._s = None

    def _sync(self):
        a = self.agent
        norm = a.normalizer
        if not norm.enabled:
            raise ValueError("int16 training needs observation normalisation (its clip "
                             "bounds |s|)")
        mean = np.asarray(norm.mean32, np.float64)
        inv = np.asarray(norm.inv_std32, np.float64)
        clip = float(norm.clip)
        C = np.asarray(a.actor.C, np.float64)
        f = quantize_model(a.encoder.H, a.encoder.B, C, np.zeros(a.dim), np.zeros(a.dim),
                           mean, inv, clip)
        f["M_re_q"], f["M_im_q"], f["m_frac"] = weights_to_q15(self.critic.W_re, self.critic.W_im)
        self.policy = QuantizedPolicy(**f, backend="numpy")
        self._model = self._q15.Q15Model(**self.policy.fields())
        self.dirty = False

    def act(self, o, mean, inv, clip, H, B, C, Mre, Mim, s, c, si, mu, v):
        """``kernels.act``'s signature and outputs, computed in int16: s (the quantised
        observation, dequantised), c, si (cos_q, sin_q 2^-15), mu, v (2^-16). The
        float model arguments are ignored: the int16 copies are synced from the master
        copies after each update."""
        if self.dirty or self._model is None:
            self._sync()
        K = o.shape[0]
        if self._mu is None or self._mu.shape[0] != K:
            self._mu = np.empty((K, self.agent.m), np.int32)
            self._V = np.empty(K, np.int32)
            self._s = np.empty((K, self.agent.n), np.int16)
        p = self.policy
        self._model.act(np.ascontiguousarray(o, np.float64), self._mu, self._V, self._s)
        cq, sq = self._q15.encode(self._s, p.H_q, p.B_q, p.phase_shift)
        np.multiply(cq, np.float32(2.0 ** -15), out=c, casting="unsafe")
        np.multiply(sq, np.float32(2.0 ** -15), out=si, casting="unsafe")
        np.multiply(self._s, np.float32(2.0 ** -p.s_frac), out=s, casting="unsafe")
        np.multiply(self._mu, np.float32(2.0 ** -OUT_FRAC), out=mu, casting="unsafe")
        np.multiply(self._V, np.float32(2.0 ** -OUT_FRAC), out=v, casting="unsafe")

