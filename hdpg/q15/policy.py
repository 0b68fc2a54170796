"""``QuantizedPolicy``: an HDPG actor and critic in int16 fixed point, for inference.

Built from explicit arrays: the int16 arrays and exponents of hdpg_q15_model
(``FIELDS``, by name), from the float arrays of a model (``from_float``) or
from a model.npz's arrays dict (``from_arrays``). ``predict(obs)`` gives the
deterministic action (the action mean, optionally clipped to the action
bounds), ``value(obs)`` the critic's V. The C act path (``hdpg._q15.Q15Model``)
runs it when built, else the golden model (hdpg/q15/golden.py): both give
identical bits.
"""
import math

import numpy as np

from .formats import WEIGHT_FRAC_MAX, WEIGHT_FRAC_MIN, dequantize_out
from .golden import golden_act
from .quantize import quantize_model

# The fields of hdpg_q15_model, as QuantizedPolicy, hdpg._q15.Q15Model and
# golden.golden_act take them (keyword arguments).
FIELDS = ("obs_mean", "obs_inv_std", "obs_clip", "s_frac", "H_q", "B_q", "h_frac", "Ct_q",
          "c_frac", "M_re_q", "M_im_q", "m_frac")


class QuantizedPolicy:
    """An HDPG actor and critic in int16 fixed point (formats: hdpg/q15/formats.py).

    The keyword arguments are ``FIELDS`` (converted to their formats' dtypes and
    checked) plus the optional action bounds. ``backend``: "c" (hdpg._q15),
    "numpy" (the golden model) or "auto" (C when built). The arrays are used in
    place by the C model: replace a policy rather than rebinding its arrays.
    """

    def __init__(self, *, obs_mean, obs_inv_std, obs_clip, s_frac, H_q, B_q, h_frac, Ct_q,
                 c_frac, M_re_q, M_im_q, m_frac, act_low=None, act_high=None, backend="auto"):
        self.H_q = np.ascontiguousarray(H_q, np.int16)
        self.B_q = np.ascontiguousarray(B_q, np.uint16)
        self.Ct_q = np.ascontiguousarray(Ct_q, np.int16)
        self.M_re_q = np.ascontiguousarray(M_re_q, np.int16)
        self.M_im_q = np.ascontiguousarray(M_im_q, np.int16)
        self.c_frac = np.ascontiguousarray(c_frac, np.int8)
        self.obs_mean = np.ascontiguousarray(obs_mean, np.float64)
        self.obs_inv_std = np.ascontiguousarray(obs_inv_std, np.float64)
        self.s_frac, self.h_frac, self.m_frac = int(s_frac), int(h_frac), int(m_frac)
        self.obs_clip = float(obs_clip)
        self.act_low = None if act_low is None else np.asarray(act_low, np.float64)
        self.act_high = None if act_high is None else np.asarray(act_high, np.float64)
        self._check()
        if backend not in ("auto", "c", "numpy"):
            raise ValueError("backend must be 'auto', 'c' or 'numpy'")
        self.backend = backend
        self._model = None           # the C act path, when used
        if backend in ("auto", "c"):
            try:
                from hdpg import _q15
            except ImportError:
                if backend == "c":
                    raise
            else:
                self._model = _q15.Q15Model(**self.fields())

    # -- shape / range checks (the C side checks the same in hdpg_q15_model_check)
    def _check(self):
        if self.H_q.ndim != 2:
            raise ValueError("H_q must be n x D")
        n, D = self.H_q.shape
        m = self.Ct_q.shape[0] if self.Ct_q.ndim == 2 else -1
        if n < 1 or D < 1 or m < 1 or self.Ct_q.shape != (m, D):
            raise ValueError(f"Ct_q must be m x D with D = {D}, got {self.Ct_q.shape}")
        for name, shape in (("B_q", (D,)), ("M_re_q", (D,)), ("M_im_q", (D,)),
                            ("c_frac", (m,)), ("obs_mean", (n,)), ("obs_inv_std", (n,))):
            if getattr(self, name).shape != shape:
                raise ValueError(f"{name} must have shape {shape}, got {getattr(self, name).shape}")
        if not 0 <= self.s_frac <= 15:
            raise ValueError("s_frac must be in [0, 15]")
        if not (0 <= self.h_frac and 0 <= 32 - self.s_frac - self.h_frac <= 31):
            raise ValueError("need 0 <= h_frac and 1 <= s_frac + h_frac <= 32")
        for f in list(self.c_frac) + [self.m_frac]:
            if not WEIGHT_FRAC_MIN <= int(f) <= WEIGHT_FRAC_MAX:
                raise ValueError(f"weight exponents must be in "
                                 f"[{WEIGHT_FRAC_MIN}, {WEIGHT_FRAC_MAX}]")
        if not (math.isfinite(self.obs_clip) and self.obs_clip > 0):
            raise ValueError("obs_clip must be finite and > 0")
        if not (np.all(np.isfinite(self.obs_mean)) and np.all(np.isfinite(self.obs_inv_std))):
            raise ValueError("normaliser statistics must be finite")
        self.n, self.D, self.m = n, D, m

    def fields(self):
        """The int16 arrays and exponents by name (``FIELDS``; the arrays themselves)."""
        return {k: getattr(self, k) for k in FIELDS}

    @property
    def phase_shift(self):
        """32 - F_s - F_h: left shift that puts the integer dot product in 2^-32 turns."""
        return 32 - self.s_frac - self.h_frac

    # -- construction -------------------------------------------------------------
    @classmethod
    def from_float(cls, H, B, C, M_re, M_im, obs_mean, obs_inv_std, obs_clip=10.0,
                   act_low=None, act_high=None, backend="auto"):
        """Quantise float arrays (H n x D, B D, C D x m, M_re/M_im D, normaliser n) with
        ``quantize.quantize_model`` (its docstring says how each exponent is chosen)."""
        return cls(**quantize_model(H, B, C, M_re, M_im, obs_mean, obs_inv_std, obs_clip),
                   act_low=act_low, act_high=act_high, backend=backend)

    @classmethod
    def from_arrays(cls, arrays, obs_clip, eps=1e-8, backend="auto"):
        """Quantise a float model from its arrays, as ``hdpg.modelio.load_model`` returns
        them (H, B, C, M_re, M_im, obs_mean, obs_var; act_low/act_high when present) with
        the model's ``obs_clip``: inv_std = 1 / sqrt(obs_var + eps), the normaliser's."""
        inv_std = 1.0 / np.sqrt(np.asarray(arrays["obs_var"], np.float64) + eps)
        return cls.from_float(arrays["H"], arrays["B"], arrays["C"], arrays["M_re"],
                              arrays["M_im"], arrays["obs_mean"], inv_std, obs_clip,
                              act_low=arrays.get("act_low"), act_high=arrays.get("act_high"),
                              backend=backend)

    # -- inference ----------------------------------------------------------------------
    def _obs2d(self, obs):
        obs = np.asarray(obs, np.float64)
        single = obs.ndim == 1
        obs = np.atleast_2d(obs)
        if obs.ndim != 2 or obs.shape[1] != self.n:
            raise ValueError(f"observations must have {self.n} values, got shape {obs.shape}")
        return np.ascontiguousarray(obs), single

    def forward_q(self, obs):
        """Raw observations (n or N x n) -> (mu_q (.. x m) int32, V_q (..) int32), Q15.16."""
        obs, single = self._obs2d(obs)
        if self._model is not None:
            mu, V = self._model.act(obs)
        else:
            mu, V = golden_act(obs, **self.fields())
        return (mu[0], V[0]) if single else (mu, V)

    def forward(self, obs):
        """(action mean, value) as float64, dequantised exactly (q * 2^-16)."""
        mu, V = self.forward_q(obs)
        return dequantize_out(mu), dequantize_out(V)

    def predict(self, obs, deterministic=True, clip=False):
        """Deterministic action = the action mean (float32); ``clip`` clips it to the
        action bounds when the model has them. Only deterministic=True is supported."""
        if not deterministic:
            raise ValueError("QuantizedPolicy.predict is deterministic only")
        mu, _ = self.forward(obs)
        if clip and self.act_low is not None:
            mu = np.clip(mu, self.act_low, self.act_high)
        return mu.astype(np.float32)

    def value(self, obs):
        """Critic value V(obs) as float64."""
        return self.forward(obs)[1]
