/*
 * q15_train.c -- the int16 critic update (issue 4, item 4): paper eq. 6 in
 * fixed point, with an int32 master copy of the critic (see hdpg_q15.h and
 * docs/fixed-point.md, "Training in int16"). Golden model:
 * hdpg/q15/golden.py (critic_update).
 *
 * Scaling and Overflow Behavior (hdpg_critic_update_q15), per visited row t:
 *   W_re, W_im   int32, M / D in Q(w_frac)                 (master copy)
 *   acc  = sum_d cos_q[t,d] W_re[d] + sin_q[t,d] W_im[d]    int64, exact
 *          (|.| <= 2 D 2^15 2^31 < 2^63 for D <= 2^15)
 *   V_q  = sat32(rsr(acc, w_frac - 1))                      Q15.16
 *   d_q  = sat32(R_q[t] - V_q)                              Q15.16 (delta)
 *   g_q  = sat32(rsr(d_q step_q, 16))                       Q30: delta beta / D
 *          (step_q = beta / D in Q30; the product is < 2^62)
 *   W[d] = sat32(W[d] + rsr(g_q x_q[d], 45 - w_frac))        x = cos or sin
 *          (|g_q x_q| < 2^46; Q30 x Q15 = Q45 -> Q(w_frac))
 *   rsr(x, s) = floor(x / 2^s + 1/2) (round half up), as everywhere in q15.
 * Each row sees the W left by the previous one (sample by sample, in the
 * order of `rows`, or 0..N-1 when rows is NULL), as in the float kernel.
 * Portable C only (no hand-written SIMD twin; gcc clones it for AVX2, which
 * cannot change exact integer results).
 */
#include "q15_internal.h"

Q15_HOT
hdpg_status hdpg_critic_update_q15(int32_t *W_re, int32_t *W_im, const int16_t *cos_q,
                                   const int16_t *sin_q, const int32_t *R_q,
                                   const int64_t *rows, int32_t step_q, int w_frac,
                                   int N, int D, int count)
{
    Q15_CHECK(W_re && W_im && cos_q && sin_q && R_q, HDPG_ERR_NULL);
    Q15_CHECK(N >= 1 && D >= 1 && D <= (1 << 15), HDPG_ERR_SIZE);
    if (!rows)
        count = N;
    Q15_CHECK(count >= 1, HDPG_ERR_SIZE);
    Q15_CHECK(w_frac >= 1 && w_frac <= 45 && step_q >= 0, HDPG_ERR_VALUE);
    if (rows)
        for (int r = 0; r < count; r++)
            Q15_CHECK(rows[r] >= 0 && rows[r] < N, HDPG_ERR_VALUE);
    const int vs = w_frac - 1, us = 45 - w_frac;
    for (int r = 0; r < count; r++) {
        const size_t t = rows ? (size_t)rows[r] : (size_t)r;
        const int16_t *restrict c = cos_q + t * D, *restrict s = sin_q + t * D;
        int64_t acc = 0;
        for (int d = 0; d < D; d++)
            acc += (int64_t)c[d] * W_re[d] + (int64_t)s[d] * W_im[d];
        const int32_t V = q15_sat32(q15_rsr64(acc, vs));
        const int32_t delta = q15_sat32((int64_t)R_q[t] - V);
        const int64_t g = q15_sat32(q15_rsr64((int64_t)delta * step_q, 16));
        for (int d = 0; d < D; d++) {
            W_re[d] = q15_sat32((int64_t)W_re[d] + q15_rsr64(g * c[d], us));
            W_im[d] = q15_sat32((int64_t)W_im[d] + q15_rsr64(g * s[d], us));
        }
    }
    return HDPG_OK;
}
