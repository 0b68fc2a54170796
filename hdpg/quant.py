"""int16 fixed point: the NumPy golden model, the quantiser and ``QuantizedPolicy``.

This module *defines* the int16 arithmetic of HDPG (docs/fixed-point.md gives
the derivations and error bounds). The C kernels in ``csrc/q15.c`` (wrapped by
``hdpg._q15``) must match the functions here bit for bit; the tests check it.
Every function works in int64/uint64 NumPy arithmetic that emulates the stated
widths exactly: wrap-around only where the format says "mod 2^k", saturation
where it says "sat", and every right shift is ``rshift_round`` (round half up,
i.e. ``floor(x / 2^s + 1/2)``).

Formats (F_x = number of fractional bits of x; value = integer * 2^-F_x):

=============  ========  =====================================================
quantity       storage   format
=============  ========  =====================================================
s (normalised  int16     Q(F_s), F_s = max F <= 15 with obs_clip * 2^F <= 32767
observation)             (F_s = 11 for clip 10); saturates at +-32767
H / (2 pi)     int16     turns per unit of s, Q(F_h); F_h from max |H| / (2 pi)
B / (2 pi)     uint16    turns, 2^16 = one turn (2 pi)
phase theta    uint32    turns, 2^32 = one turn; wraps (a DDS phase accumulator)
cos, sin       int16     Q15 in [-32767, 32767], 512-entry table + linear interp.
C (actor)      int16     Q(F_c[j]) per action column j (stored as Ct, m x D)
M / D          int16     Q(F_m), one exponent for M_re / D and M_im / D
mu, V          int32     Q15.16 (16 fractional bits), saturating
=============  ========  =====================================================

The projection ``theta = (sum_k s_q[k] H_q[k,d]) * 2^(32 - F_s - F_h) + B_q[d] * 2^16
(mod 2^32)`` is exact modular arithmetic: no rounding at all, and any summation
order gives the same bits. The actor and critic sums are exact in int64.
"""
import json
import math
import os

import numpy as np

# ---- format constants (mirrored in csrc/hdpg_q15.h) -------------------------
LUT_BITS = 9                      # table index = top 9 bits of the phase
LUT_SIZE = 1 << LUT_BITS          # 512 entries per turn (+1 guard entry)
LUT_FRAC_BITS = 16                # interpolation fraction: next 16 phase bits
COS_FRAC = 15                     # cos/sin are Q15
COS_MAX = 32767                   # |cos_q|, |sin_q| <= 32767 (never -32768)
OUT_FRAC = 16                     # mu and V are int32 with 16 fractional bits
PHASE_BITS = 32                   # 2^32 = one turn
B_BITS = 16                       # B_q: 2^16 = one turn
WEIGHT_FRAC_MIN, WEIGHT_FRAC_MAX = 1, 40   # range of F_c[j] and F_m
INT16_MAX = 32767
INT32_MIN, INT32_MAX = -(1 << 31), (1 << 31) - 1
MASK32 = (1 << 32) - 1
FORMAT_NAME = "hdpg-q15-model"
FORMAT_VERSION = 1


# ---- primitive operations ----------------------------------------------------
def rshift_round(x, s):
    """floor(x / 2^s + 1/2) for int64 ``x`` and shift ``s >= 0`` (scalar or array).

    Round half up (towards +inf); s = 0 returns x. The C kernels compute the
    same with well-defined operations only (see hdpg_q15_rsr64 in q15.c).
    """
    x = np.asarray(x, np.int64)
    s = np.asarray(s, np.int64)
    if np.any(s < 0) or np.any(s > 62):
        raise ValueError("shift out of range [0, 62]")
    half = np.where(s > 0, np.left_shift(np.int64(1), np.maximum(s - 1, 0)), 0)
    return np.right_shift(x + half, s)          # NumPy >> on int64 is floor


def saturate(x, lo, hi):
    """Clamp an int64 array to [lo, hi] (saturating arithmetic)."""
    return np.clip(np.asarray(x, np.int64), lo, hi)


def cos_table():
    """The 513-entry Q15 cosine table (entry 512 repeats entry 0).

    T[i] = sat(rint(32768 * cos(2 pi i / 512) * (1 + h^2/16)), +-32767), h = 2 pi / 512.
    The factor (1 + h^2/16) lifts the nodes by half the worst chord error of a
    cosine arc, so linear interpolation errs on both sides (about +-0.31 LSB
    instead of 0..-0.62). The C table in csrc/q15.c is this array, written out.
    """
    h = 2.0 * math.pi / LUT_SIZE
    x = 2.0 * math.pi * np.arange(LUT_SIZE + 1) / LUT_SIZE
    v = np.rint(32768.0 * np.cos(x) * (1.0 + h * h / 16.0))
    v[LUT_SIZE] = v[0]
    return np.clip(v, -COS_MAX, COS_MAX).astype(np.int16)


_LUT = cos_table().astype(np.int64)


def quantize_obs(obs, obs_mean, obs_inv_std, obs_clip, s_frac):
    """Raw float64 observations -> s_q (int16, Q(s_frac)), exactly as the C kernel.

    In IEEE-754 binary64, element by element: t = (obs - mean) * inv_std;
    t = min(max(t, -clip), clip); x = t * 2^s_frac (exact);
    x = min(max(x, -32767), 32767); s_q = round half to even (x).
    These are correctly rounded operations with no fused multiply-add, so
    every IEEE-754 platform gives the same bits. Non-finite obs -> ValueError.
    """
    obs = np.asarray(obs, np.float64)
    if not np.all(np.isfinite(obs)):
        raise ValueError("observation holds NaN or inf")
    with np.errstate(over="ignore", invalid="ignore"):     # +-inf is clipped below
        t = (obs - np.asarray(obs_mean, np.float64)) * np.asarray(obs_inv_std, np.float64)
    clip = float(obs_clip)
    if np.any(np.isnan(t)):
        raise ValueError("(obs - mean) * inv_std is NaN")
    t = np.minimum(np.maximum(t, -clip), clip)
    x = t * float(2.0 ** int(s_frac))
    x = np.minimum(np.maximum(x, -32767.0), 32767.0)
    return np.rint(x).astype(np.int16)


def project(S_q, H_q, B_q, phase_shift):
    """theta[i,d] = (sum_k S_q[i,k] H_q[k,d]) * 2^phase_shift + B_q[d] * 2^16  (mod 2^32).

    S_q (N x n) int16, H_q (n x D) int16, B_q (D) uint16 -> theta (N x D) uint32.
    Each product fits int32 (|.| <= 2^30); the sum is taken mod 2^32 (a
    wrapping phase accumulator), so it never saturates and its order is free.
    """
    S = np.asarray(S_q, np.int64)
    H = np.asarray(H_q, np.int64)
    acc = (S @ H).astype(np.uint64) & np.uint64(MASK32)      # two's complement mod 2^32
    acc = (acc << np.uint64(int(phase_shift))) & np.uint64(MASK32)
    b = np.asarray(B_q, np.uint64) << np.uint64(B_BITS)
    return ((acc + b) & np.uint64(MASK32)).astype(np.uint32)


def cos_lut(theta):
    """Q15 cosine of a uint32 phase by table + linear interpolation.

    i = theta >> 23 (top 9 bits), f = (theta >> 7) & 0xFFFF (next 16 bits; the
    low 7 bits are dropped), cos_q = T[i] + rshift_round((T[i+1] - T[i]) * f, 16).
    |T[i+1]-T[i]| <= 403 so the product fits int32; the result stays within
    [-32767, 32767] (a convex combination of two entries, rounded).
    """
    th = np.asarray(theta, np.uint32).astype(np.int64)
    i = th >> (PHASE_BITS - LUT_BITS)
    f = (th >> (PHASE_BITS - LUT_BITS - LUT_FRAC_BITS)) & ((1 << LUT_FRAC_BITS) - 1)
    t0 = _LUT[i]
    return (t0 + rshift_round((_LUT[i + 1] - t0) * f, LUT_FRAC_BITS)).astype(np.int16)


def sincos(theta):
    """(cos_q, sin_q) of a uint32 phase; sin(theta) = cos(theta - 2^30) (a quarter turn)."""
    th = np.asarray(theta, np.uint32)
    s_th = ((th.astype(np.int64) - (1 << 30)) & MASK32).astype(np.uint32)
    return cos_lut(th), cos_lut(s_th)


def encode(S_q, H_q, B_q, phase_shift):
    """(cos_q, sin_q) = sincos(project(...)): both N x D int16 Q15."""
    return sincos(project(S_q, H_q, B_q, phase_shift))


def actor_mean(X_q, Ct_q, c_frac):
    """mu_q[i,j] = sat32(rshift_round(sum_d X_q[i,d] Ct_q[j,d], F_c[j] + 15 - 16)).

    X_q (N x D) int16 Q15, Ct_q (m x D) int16 with column exponents c_frac (m)
    -> mu_q (N x m) int32 Q15.16. The sum is exact (int64: |.| <= D 2^30).
    """
    X = np.asarray(X_q, np.int64)
    Ct = np.asarray(Ct_q, np.int64)
    shift = np.asarray(c_frac, np.int64) + COS_FRAC - OUT_FRAC
    acc = X @ Ct.T
    return saturate(rshift_round(acc, shift[None, :]), INT32_MIN, INT32_MAX).astype(np.int32)


def critic_value(cos_q, sin_q, M_re_q, M_im_q, m_frac):
    """V_q[i] = sat32(rshift_round(sum_d cos_q M_re_q + sin_q M_im_q, F_m + 15 - 16)).

    M_re_q, M_im_q (D) int16 hold M / D in Q(F_m) (the 1/D of V is folded into
    the weights at quantisation), so V_q is int32 Q15.16. Exact int64 sum.
    """
    acc = (np.asarray(cos_q, np.int64) @ np.asarray(M_re_q, np.int64)
           + np.asarray(sin_q, np.int64) @ np.asarray(M_im_q, np.int64))
    return saturate(rshift_round(acc, int(m_frac) + COS_FRAC - OUT_FRAC),
                    INT32_MIN, INT32_MAX).astype(np.int32)


def dequantize_out(q):
    """An int32 Q15.16 output -> float64, exactly: q * 2^-16 (no rounding in binary64)."""
    return np.asarray(q, np.int32).astype(np.float64) * (2.0 ** -OUT_FRAC)


# ---- choosing exponents --------------------------------------------------------
def frac_bits_for(maxabs, lo, hi, limit=INT16_MAX):
    """Largest F in [lo, hi] with maxabs * 2^F <= limit (hi when maxabs == 0).

    Raises ValueError when even F = lo overflows (the values do not fit).
    """
    maxabs = float(maxabs)
    if not math.isfinite(maxabs):
        raise ValueError("non-finite value in the model")
    if maxabs == 0.0:
        return int(hi)
    f = int(math.floor(math.log2(limit / maxabs)))
    while f > lo and maxabs * 2.0 ** f > limit:     # guard log2 rounding
        f -= 1
    while f < hi and maxabs * 2.0 ** (f + 1) <= limit:
        f += 1
    f = min(max(f, lo), hi)
    if maxabs * 2.0 ** f > limit:
        raise ValueError(f"values up to {maxabs:g} do not fit int16 with {lo} fractional bits")
    return f


def quantize_array(x, frac):
    """rint(x * 2^frac) saturated to +-32767, as int16 (frac per element or scalar)."""
    x = np.asarray(x, np.float64) * np.exp2(np.asarray(frac, np.float64))
    return np.clip(np.rint(x), -INT16_MAX, INT16_MAX).astype(np.int16)


# ---- the quantised policy ---------------------------------------------------------
_ARRAY_FIELDS = {
    "H_q": np.int16, "B_q": np.uint16, "Ct_q": np.int16, "M_re_q": np.int16,
    "M_im_q": np.int16, "c_frac": np.int8, "obs_mean": np.float64, "obs_inv_std": np.float64,
}
_SCALAR_FIELDS = ("s_frac", "h_frac", "m_frac", "obs_clip")


class QuantizedPolicy:
    """An HDPG actor and critic in int16 fixed point (formats in the module docstring).

    Build one from a float model with :meth:`from_float` (plain arrays) or
    :meth:`from_model` (a model.npz path, a dict of its arrays, or an object
    with the arrays as attributes). ``predict(obs)`` gives the deterministic
    action (the action mean, optionally clipped to the action bounds).
    ``backend``: "c" (hdpg._q15), "numpy" (this golden model) or "auto" (C
    when built). Both give identical bits.
    """

    def __init__(self, *, H_q, B_q, Ct_q, M_re_q, M_im_q, c_frac, s_frac, h_frac, m_frac,
                 obs_mean, obs_inv_std, obs_clip, act_low=None, act_high=None, backend="auto"):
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
        self.backend = backend
        self._impl = None
        self._select_backend(backend)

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
                raise ValueError(f"weight exponents must be in [{WEIGHT_FRAC_MIN}, {WEIGHT_FRAC_MAX}]")
        if not (math.isfinite(self.obs_clip) and self.obs_clip > 0):
            raise ValueError("obs_clip must be finite and > 0")
        if not (np.all(np.isfinite(self.obs_mean)) and np.all(np.isfinite(self.obs_inv_std))):
            raise ValueError("normaliser statistics must be finite")
        self.n, self.D, self.m = n, D, m

    def _select_backend(self, backend):
        if backend not in ("auto", "c", "numpy"):
            raise ValueError("backend must be 'auto', 'c' or 'numpy'")
        if backend in ("auto", "c"):
            try:
                from hdpg import _q15
                self._impl = _q15
            except ImportError:
                if backend == "c":
                    raise
                self._impl = None

    @property
    def phase_shift(self):
        """32 - F_s - F_h: left shift that puts the integer dot product in 2^-32 turns."""
        return 32 - self.s_frac - self.h_frac

    # -- construction -------------------------------------------------------------
    @classmethod
    def from_float(cls, H, B, C, M_re, M_im, obs_mean, obs_inv_std, obs_clip=10.0,
                   act_low=None, act_high=None, backend="auto"):
        """Quantise float arrays (H n x D, B D, C D x m, M_re/M_im D, normaliser n).

        Scales: F_s from obs_clip (the largest |s| the normaliser lets through);
        F_h from max |H| / (2 pi) (capped so F_s + F_h <= 32); F_c[j] from
        max |C[:, j]|; F_m from max(|M_re|, |M_im|) / D. Each is the largest
        exponent that keeps the extreme value within +-32767, so no weight
        saturates and each is rounded to nearest with error <= 1/2 LSB.
        """
        H = np.asarray(H, np.float64)
        if H.ndim != 2:
            raise ValueError("H must be n x D")
        n, D = H.shape
        C = np.asarray(C, np.float64)
        if C.ndim == 1:
            C = C[:, None]
        if C.ndim != 2 or C.shape[0] != D:
            raise ValueError(f"C must be D x m with D = {D}, got {C.shape}")
        B = np.asarray(B, np.float64).reshape(-1)
        M_re = np.asarray(M_re, np.float64).reshape(-1)
        M_im = np.asarray(M_im, np.float64).reshape(-1)
        if B.shape != (D,) or M_re.shape != (D,) or M_im.shape != (D,):
            raise ValueError("B, M_re, M_im must have D elements")
        for name, a in (("H", H), ("B", B), ("C", C), ("M_re", M_re), ("M_im", M_im)):
            if not np.all(np.isfinite(a)):
                raise ValueError(f"{name} holds NaN or inf")
        obs_clip = float(obs_clip)
        if not (math.isfinite(obs_clip) and obs_clip > 0):
            raise ValueError("obs_clip must be finite and > 0 for int16 (it bounds |s|)")
        s_frac = frac_bits_for(obs_clip, 0, 15)
        Ht = H / (2.0 * math.pi)
        h_frac = frac_bits_for(np.abs(Ht).max(), 0, 32 - s_frac - 0)
        if s_frac + h_frac < 1:
            raise ValueError("H too large for the int16 phase format")
        H_q = quantize_array(Ht, h_frac)
        B_q = (np.rint(B / (2.0 * math.pi) * 2.0 ** B_BITS).astype(np.int64)
               % (1 << B_BITS)).astype(np.uint16)
        c_frac = np.array([frac_bits_for(np.abs(C[:, j]).max(), WEIGHT_FRAC_MIN, WEIGHT_FRAC_MAX)
                           for j in range(C.shape[1])], np.int8)
        Ct_q = quantize_array(C.T, c_frac[:, None])
        Mre, Mim = M_re / D, M_im / D
        m_frac = frac_bits_for(max(np.abs(Mre).max(), np.abs(Mim).max()),
                               WEIGHT_FRAC_MIN, WEIGHT_FRAC_MAX)
        return cls(H_q=H_q, B_q=B_q, Ct_q=Ct_q, M_re_q=quantize_array(Mre, m_frac),
                   M_im_q=quantize_array(Mim, m_frac), c_frac=c_frac, s_frac=s_frac,
                   h_frac=h_frac, m_frac=m_frac, obs_mean=obs_mean, obs_inv_std=obs_inv_std,
                   obs_clip=obs_clip, act_low=act_low, act_high=act_high, backend=backend)

    @classmethod
    def from_model(cls, model, eps=1e-8, obs_clip=None, backend="auto"):
        """Quantise a trained float model.

        ``model``: a model.npz path, a mapping of its arrays (H, B, C, M_re,
        M_im, obs_mean, obs_var; optional act_low/act_high, and obs_inv_std
        instead of obs_var), or an object with those as attributes.
        inv_std = 1 / sqrt(obs_var + eps) (the normaliser's eps, 1e-8). obs_clip
        defaults to the model's config value, else 10.
        """
        meta = {}
        if isinstance(model, (str, os.PathLike)):
            try:
                from hdpg.modelio import load_model
                arrays, meta = load_model(model)
            except ImportError:
                with np.load(model, allow_pickle=False) as z:
                    arrays = {k: z[k] for k in z.files}
        elif isinstance(model, dict):
            arrays = model
        else:
            arrays = {k: getattr(model, k) for k in ("H", "B", "C", "M_re", "M_im", "obs_mean",
                                                     "obs_var", "obs_inv_std", "act_low",
                                                     "act_high") if hasattr(model, k)}
        if isinstance(meta, dict) and obs_clip is None:
            cfg = meta.get("config") or {}
            if isinstance(cfg, dict) and cfg.get("obs_clip") is not None:
                obs_clip = float(cfg["obs_clip"])
            if isinstance(cfg, dict) and cfg.get("normalize_obs") is False:
                raise ValueError("int16 needs a model trained with observation normalisation "
                                 "(the clip bounds |s|)")
        if obs_clip is None:
            obs_clip = 10.0
        if "obs_inv_std" in arrays:
            inv_std = np.asarray(arrays["obs_inv_std"], np.float64)
        else:
            inv_std = 1.0 / np.sqrt(np.asarray(arrays["obs_var"], np.float64) + eps)
        return cls.from_float(arrays["H"], arrays["B"], arrays["C"], arrays["M_re"],
                              arrays["M_im"], arrays["obs_mean"], inv_std, obs_clip,
                              act_low=arrays.get("act_low"), act_high=arrays.get("act_high"),
                              backend=backend)

    # -- persistence ------------------------------------------------------------------
    def save(self, path):
        """Write the quantised arrays, exponents and normaliser to an .npz (no pickle)."""
        meta = {"format": FORMAT_NAME, "format_version": FORMAT_VERSION,
                "s_frac": self.s_frac, "h_frac": self.h_frac, "m_frac": self.m_frac,
                "obs_clip": self.obs_clip, "lut_bits": LUT_BITS, "out_frac": OUT_FRAC}
        arrays = {k: getattr(self, k) for k in _ARRAY_FIELDS}
        if self.act_low is not None:
            arrays["act_low"], arrays["act_high"] = self.act_low, self.act_high
        arrays["__meta__"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
        np.savez(path, **arrays)

    @classmethod
    def load(cls, path, backend="auto"):
        """Read a file written by :meth:`save` (checks format name and version)."""
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        meta = json.loads(bytes(arrays.pop("__meta__")).decode())
        if meta.get("format") != FORMAT_NAME or meta.get("format_version") != FORMAT_VERSION:
            raise ValueError(f"{path}: not a {FORMAT_NAME} v{FORMAT_VERSION} file")
        if meta.get("lut_bits") != LUT_BITS or meta.get("out_frac") != OUT_FRAC:
            raise ValueError(f"{path}: table / output format differs from this build")
        kw = {k: arrays[k] for k in _ARRAY_FIELDS}
        kw.update({k: meta[k] for k in _SCALAR_FIELDS})
        return cls(act_low=arrays.get("act_low"), act_high=arrays.get("act_high"),
                   backend=backend, **kw)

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
        if self._impl is not None:
            mu, V = self._impl.act(self, obs)
        else:
            mu, V = golden_act(self, obs)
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

    # -- static cost -----------------------------------------------------------------------
    def nbytes(self):
        """Bytes of the int16 model: H, B, Ct, M_re, M_im, exponents, normaliser, table."""
        return int(self.H_q.nbytes + self.B_q.nbytes + self.Ct_q.nbytes + self.M_re_q.nbytes
                   + self.M_im_q.nbytes + self.c_frac.nbytes + self.obs_mean.nbytes
                   + self.obs_inv_std.nbytes + 8 + 3 * 4 + (LUT_SIZE + 1) * 2)


def golden_act(policy, obs):
    """The whole int16 act path in the golden model: obs (N x n) float64 -> (mu_q, V_q)."""
    p = policy
    S_q = quantize_obs(obs, p.obs_mean, p.obs_inv_std, p.obs_clip, p.s_frac)
    c, s = encode(S_q, p.H_q, p.B_q, p.phase_shift)
    return actor_mean(c, p.Ct_q, p.c_frac), critic_value(c, s, p.M_re_q, p.M_im_q, p.m_frac)


def float_forward(H, B, C, M_re, M_im, obs_mean, obs_inv_std, obs_clip, obs):
    """The float64 reference of the same act path (for accuracy figures)."""
    obs = np.atleast_2d(np.asarray(obs, np.float64))
    s = np.clip((obs - obs_mean) * obs_inv_std, -obs_clip, obs_clip)
    P = s @ np.asarray(H, np.float64) + np.asarray(B, np.float64)
    c, si = np.cos(P), np.sin(P)
    D = P.shape[1]
    return s, c, si, c @ np.asarray(C, np.float64), (c @ M_re + si @ M_im) / D


def random_model(n=17, D=1500, m=6, seed=0, bandwidth=3.0):
    """A random float model that resembles a trained one (for bench and tests).

    H ~ N(0, 1/bandwidth^2), B ~ U(0, 2 pi); C ~ N(0, (0.5/sqrt(D))^2) so that
    |mu| ~ 0.35 like a trained policy's mean in [-1, 1]; M ~ N(0, (100 sqrt(D))^2)
    so that V ~ N(0, 100^2) (returns of MuJoCo tasks); a normaliser with mean ~ N(0,1) and
    std ~ U(0.1, 3). Returns a dict of float32 arrays plus obs_inv_std (f64).
    """
    rng = np.random.default_rng(seed)
    var = rng.uniform(0.1, 3.0, n) ** 2
    return {
        "H": (rng.standard_normal((n, D)) / bandwidth).astype(np.float32),
        "B": rng.uniform(0, 2 * np.pi, D).astype(np.float32),
        "C": (rng.standard_normal((D, m)) * 0.5 / np.sqrt(D)).astype(np.float32),
        "M_re": (rng.standard_normal(D) * 100 * np.sqrt(D)).astype(np.float32),
        "M_im": (rng.standard_normal(D) * 100 * np.sqrt(D)).astype(np.float32),
        "obs_mean": rng.standard_normal(n),
        "obs_var": var,
        "obs_inv_std": 1.0 / np.sqrt(var + 1e-8),
    }


def packed_table():
    """The table as 512 int32 (value, slope) pairs: T[i] in the low 16 bits (two's
    complement) and T[i+1] - T[i] in the high 16 bits (|.| <= 403), so that one
    32-bit read (an AVX2 gather) gives both operands of the interpolation. A
    storage layout only: the arithmetic is that of :func:`sincos`."""
    t = cos_table().astype(np.int64)
    e = (t[:-1] & 0xFFFF) | ((t[1:] - t[:-1]) << 16)
    return (((e + (1 << 31)) % (1 << 32)) - (1 << 31)).astype(np.int32)


def c_table_source():
    """The C source of the cosine tables (pasted into csrc/q15.c)."""
    t = cos_table()
    rows = [", ".join(f"{int(v):6d}" for v in t[i:i + 10]) for i in range(0, len(t), 10)]
    e = packed_table()
    prow = [", ".join(f"{int(v)}" for v in e[i:i + 8]) for i in range(0, len(e), 8)]
    return ("const int16_t hdpg_q15_cos_table[HDPG_Q15_LUT_SIZE + 1] = {\n    "
            + ",\n    ".join(rows) + "\n};\n\n"
            + "static const int32_t q15_packed[HDPG_Q15_LUT_SIZE] = {\n    "
            + ",\n    ".join(prow) + "\n};\n")


if __name__ == "__main__":  # pragma: no cover
    print(c_table_source(), end="")
