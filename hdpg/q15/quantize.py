"""Quantising float models to int16: choosing exponents and rounding arrays.

``quantize_model`` turns the float arrays of a model into the int16 arrays and
exponents of ``hdpg_q15_model`` (the fields that ``QuantizedPolicy``,
``hdpg._q15.Q15Model`` and ``golden.golden_act`` take by name). The rest serves
int16 training (csrc/q15_train.c): the critic's int32 master copy to its int16
forward copy, targets and the step in their fixed-point formats.
"""
import math

import numpy as np

from .formats import (B_BITS, INT16_MAX, INT32_MAX, INT32_MIN, R_FRAC, STEP_FRAC,
                      WEIGHT_FRAC_MAX, WEIGHT_FRAC_MIN, W_FRAC)
from .golden import rshift_round, saturate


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


# ---- a float model to int16 ------------------------------------------------------
def quantize_model(H, B, C, M_re, M_im, obs_mean, obs_inv_std, obs_clip):
    """Quantise float arrays (H n x D, B D, C D x m, M_re/M_im D, normaliser n) to the
    fields of hdpg_q15_model: a dict of obs_mean, obs_inv_std (float64), obs_clip,
    s_frac, H_q, B_q, h_frac, Ct_q, c_frac, M_re_q, M_im_q, m_frac.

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
    return dict(obs_mean=np.ascontiguousarray(obs_mean, np.float64),
                obs_inv_std=np.ascontiguousarray(obs_inv_std, np.float64),
                obs_clip=obs_clip, s_frac=s_frac, H_q=H_q, B_q=B_q, h_frac=h_frac,
                Ct_q=Ct_q, c_frac=c_frac, M_re_q=quantize_array(Mre, m_frac),
                M_im_q=quantize_array(Mim, m_frac), m_frac=m_frac)


# ---- int16 training (csrc/q15_train.c) ---------------------------------------------
def quantize_targets(R):
    """Float returns -> int32 Q15.16, rounded to nearest (half to even) and saturated."""
    x = np.clip(np.rint(np.asarray(R, np.float64) * 2.0 ** R_FRAC), INT32_MIN, INT32_MAX)
    return x.astype(np.int32)


def step_q(beta, D):
    """beta / D in Q30 (int32), rounded to nearest."""
    v = int(round(float(beta) / int(D) * 2.0 ** STEP_FRAC))
    if not 0 <= v <= INT32_MAX:
        raise ValueError("beta / D out of range for Q30")
    return v


def weights_to_q15(W_re, W_im, w_frac=W_FRAC):
    """int32 master W_re, W_im (Q(w_frac)) -> (int16 M_re_q, M_im_q, F_m) for the forward
    pass: the largest F_m in [1, 40] with max(|W_re|, |W_im|) 2^(F_m - w_frac) <= 32767
    (as ``quantize_model`` chooses it), then a rounding shift (or an exact left shift
    when F_m > w_frac); saturation can only clip the rounding of the largest value to
    +-32767."""
    big = max(int(np.abs(np.asarray(W_re, np.int64)).max()),
              int(np.abs(np.asarray(W_im, np.int64)).max()))
    f = frac_bits_for(big * 2.0 ** -w_frac, WEIGHT_FRAC_MIN, WEIGHT_FRAC_MAX)
    return weights_to_q15_with(W_re, f, w_frac), weights_to_q15_with(W_im, f, w_frac), f


def weights_to_q15_with(W, f, w_frac=W_FRAC):
    """int32 master W -> int16 in Q(f) (a given exponent, shared by M_re and M_im)."""
    W = np.asarray(W, np.int64)
    Wq = rshift_round(W, w_frac - f) if f <= w_frac else W << (f - w_frac)
    return saturate(Wq, -INT16_MAX, INT16_MAX).astype(np.int16)
