"""The golden model of the int16 arithmetic: NumPy, bit for bit what the C kernels do.

This module *defines* the int16 arithmetic of HDPG (docs/fixed-point.md gives
the derivations and error bounds; hdpg/q15/formats.py the formats). The C
kernels of ``csrc/q15*.c`` (wrapped by ``hdpg._q15``) must match the functions
here bit for bit, in both their paths (SIMD and portable); the tests check it.
Every function works in int64/uint64 NumPy arithmetic that emulates the stated
widths exactly: wrap-around only where the format says "mod 2^k", saturation
where it says "sat", and every right shift is ``rshift_round`` (round half up,
i.e. ``floor(x / 2^s + 1/2)``).

The projection ``theta = (sum_k s_q[k] H_q[k,d]) * 2^(32 - F_s - F_h) + B_q[d] * 2^16
(mod 2^32)`` is exact modular arithmetic: no rounding at all, and any summation
order gives the same bits. The actor and critic sums are exact in int64.
"""
import numpy as np

from .formats import (B_BITS, COS_FRAC, INT32_MAX, INT32_MIN, LUT_BITS, LUT_FRAC_BITS, MASK32,
                      OUT_FRAC, PHASE_BITS, W_FRAC, cos_table)


# ---- primitive operations ----------------------------------------------------
def rshift_round(x, s):
    """floor(x / 2^s + 1/2) for int64 ``x`` and shift ``s >= 0`` (scalar or array).

    Round half up (towards +inf); s = 0 returns x. The C kernels compute the
    same with well-defined operations only (q15_rsr64 in csrc/q15_internal.h).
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


_LUT = cos_table().astype(np.int64)


# ---- the act path ------------------------------------------------------------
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


def golden_act(obs, *, obs_mean, obs_inv_std, obs_clip, s_frac, H_q, B_q, h_frac, Ct_q, c_frac,
               M_re_q=None, M_im_q=None, m_frac=None):
    """The whole int16 act path: obs (N x n) float64 -> (mu_q (N x m), V_q (N)) int32.

    The keyword arguments are the fields of hdpg_q15_model (``QuantizedPolicy.fields()``);
    V_q is None for a model without critic (M_re_q = M_im_q = None).
    """
    S_q = quantize_obs(obs, obs_mean, obs_inv_std, obs_clip, s_frac)
    c, s = encode(S_q, H_q, B_q, 32 - int(s_frac) - int(h_frac))
    mu = actor_mean(c, Ct_q, c_frac)
    return mu, (None if M_re_q is None else critic_value(c, s, M_re_q, M_im_q, m_frac))


# ---- training ------------------------------------------------------------------
def critic_update(cos_q, sin_q, W_re, W_im, R_q, step_q, w_frac=W_FRAC, rows=None):
    """The golden model of ``hdpg_critic_update_q15`` (the argument order of
    ``hdpg._q15.critic_update``): returns the new int32 W_re, W_im, the inputs are
    not modified. Slow (a Python loop over rows): for tests. See csrc/q15_train.c."""
    Wr = np.asarray(W_re, np.int64).copy()
    Wi = np.asarray(W_im, np.int64).copy()
    C = np.asarray(cos_q, np.int64)
    S = np.asarray(sin_q, np.int64)
    R = np.asarray(R_q, np.int64)
    order = range(C.shape[0]) if rows is None else np.asarray(rows, np.int64)
    for t in order:
        acc = int(C[t] @ Wr + S[t] @ Wi)
        V = int(saturate(rshift_round(acc, w_frac - 1), INT32_MIN, INT32_MAX))
        delta = int(saturate(R[t] - V, INT32_MIN, INT32_MAX))
        g = int(saturate(rshift_round(delta * int(step_q), 16), INT32_MIN, INT32_MAX))
        Wr = saturate(Wr + rshift_round(g * C[t], 45 - w_frac), INT32_MIN, INT32_MAX)
        Wi = saturate(Wi + rshift_round(g * S[t], 45 - w_frac), INT32_MIN, INT32_MAX)
    return Wr.astype(np.int32), Wi.astype(np.int32)
