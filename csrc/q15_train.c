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
 * Two paths, one result (hdpg_critic_update_q15_ref runs the first only):
 *   - portable C (gcc clones it for AVX2, which cannot change exact integer
 *     results): the W update runs in 32-bit lanes (add_rsr32) for the shifts
 *     training uses (17 <= 45 - w_frac <= 30), with the int64 form of the
 *     comment above as its definition and its fallback; on ARM that int64 form
 *     itself (SMULL and QADD), 1 <= 45 - w_frac <= 31;
 *   - AVX2 (q15_avx2.c, when hdpg_q15_simd_level() says so and
 *     16 <= 45 - w_frac <= 32): exact int64 products from vpmuldq, the dot of
 *     row r + 1 in the same pass as the update of row r (as the float32
 *     kernel does), and the saturation check skipped while a bound on |W|
 *     shows it cannot fire; the bounds are in its comment.
 * Both compute g_q with q15_critic_g and the columns they do not vectorise
 * with q15_critic_w (q15_internal.h).
 */
#include "q15_internal.h"
#if defined(__ARM_FEATURE_DSP)
#include <arm_acle.h>
#endif

/* sat32(W + rsr(g x, us)) for g = gh 2^16 + gl (gh = g >> 16, gl = g & 0xFFFF,
 * |g| <= 2^31), |x| <= 2^15 and 17 <= us <= 30, in int32 arithmetic only:
 *   P = gh x (|P| <= 2^30) = P1 2^(us-16) + P0,  L = gl x (fits int32),
 *   g x + 2^(us-1) = P1 2^us + E + L  with E = P0 2^16 + 2^(us-1) even, so
 *   rsr(g x, us) = P1 + floor((E + L) / 2^us) = P1 + ((E/2 + (L >> 1)) >> (us - 1)),
 * where |E/2 + (L >> 1)| < 2^31; then the add saturates as q15_sat32 would. */
static inline int32_t asr32(int32_t x, int s) /* floor(x / 2^s), portably */
{
    return x >= 0 ? x >> s : ~(~x >> s);
}

static inline int32_t add_rsr32(int32_t W, int32_t gh, int32_t gl, int16_t x, int us)
{
    const int32_t P = gh * x, L = gl * x;
    const int32_t P1 = asr32(P, us - 16), P0 = P - P1 * (1 << (us - 16));
    const int32_t r = P1 + asr32(P0 * (1 << 15) + (1 << (us - 2)) + asr32(L, 1), us - 1);
    /* W + r wraps in uint32; it overflowed iff W and r share a sign the sum lacks. */
    const uint32_t sum = (uint32_t)W + (uint32_t)r;
    if ((((uint32_t)W ^ sum) & ((uint32_t)r ^ sum)) >> 31)
        return W < 0 ? INT32_MIN : INT32_MAX;
    return sum >> 31 ? -(int32_t)(~sum) - 1 : (int32_t)sum;
}

/* Q15_ARM_LONG: an ARM core under GCC or Clang, whose >> of a negative signed
 * integer is the arithmetic (floor) shift, as both compilers document. */
#if defined(__ARM_ARCH) && defined(__GNUC__)
#define Q15_ARM_LONG 1
#else
#define Q15_ARM_LONG 0
#endif

/* sat32(W + r): QADD where the core has the DSP extension (Cortex-M4, M7). */
static inline int32_t q15_add_sat32(int32_t W, int32_t r)
{
#if defined(__ARM_FEATURE_DSP)
    return __qadd(W, r);
#else
    return q15_sat32((int64_t)W + r);
#endif
}

#if Q15_ARM_LONG
/* W[d] = sat32(W[d] + rsr(g x[d], us)), 1 <= us <= 31, on ARM: the definition
 * itself is the fast form there. g x + 2^(us-1) is exact in int64 (SMULL, or
 * SMLAL: one instruction), and the floor shift, below 2^22 in magnitude for an
 * int32 g (q15_critic_g saturates it), is the low word of the 64-bit shift:
 * (hi << (32 - us)) | (lo >> us); then the saturating add (QADD on the M4).
 * noinline: g reaches it as an int32, so GCC multiplies 32 x 32 (inlined, it
 * sees g's int64 origin and multiplies 64 x 64). */
__attribute__((noinline)) static void arm_critic_w(int32_t *restrict W,
                                                   const int16_t *restrict x, int32_t g,
                                                   int us, int D)
{
    const int64_t half = (int64_t)1 << (us - 1);
    for (int d = 0; d < D; d++) {
        const uint64_t p = (uint64_t)((int64_t)g * x[d] + half);
        const uint32_t lo = (uint32_t)p, hi = (uint32_t)(p >> 32);
        W[d] = q15_add_sat32(W[d], (int32_t)((hi << (32 - us)) | (lo >> us)));
    }
}
#endif

/* The portable loop (arguments checked). */
Q15_HOT
static void critic_update_portable(int32_t *W_re, int32_t *W_im, const int16_t *cos_q,
                                   const int16_t *sin_q, const int32_t *R_q,
                                   const int64_t *rows, int32_t step_q, int w_frac, int D,
                                   int count)
{
    const int us = 45 - w_frac;
    for (int r = 0; r < count; r++) {
        const size_t t = rows ? (size_t)rows[r] : (size_t)r;
        const int16_t *restrict c = cos_q + t * D, *restrict s = sin_q + t * D;
        q15_prefetch_ahead(cos_q, sin_q, rows, r, count, (size_t)D);
        int64_t acc = 0;
        for (int d = 0; d < D; d++) {   /* two multiply-accumulates (SMLAL on ARM) */
            acc += (int64_t)c[d] * W_re[d];
            acc += (int64_t)s[d] * W_im[d];
        }
        const int64_t g = q15_critic_g(acc, R_q[t], step_q, w_frac);
#if Q15_ARM_LONG
        if (us >= 1 && us <= 31) {
            arm_critic_w(W_re, c, (int32_t)g, us, D);
            arm_critic_w(W_im, s, (int32_t)g, us, D);
            continue;
        }
#endif
        if (us >= 17 && us <= 30) {
            /* The same rsr(g x, us) in 32-bit lanes (see add_rsr32): 3x faster on AVX2,
             * which has no 64-bit arithmetic shift. */
            const int32_t gh = (int32_t)(g >> 16), gl = (int32_t)(g & 0xFFFF);
            for (int d = 0; d < D; d++) {
                W_re[d] = add_rsr32(W_re[d], gh, gl, c[d], us);
                W_im[d] = add_rsr32(W_im[d], gh, gl, s[d], us);
            }
        } else {
            for (int d = 0; d < D; d++) {
                W_re[d] = q15_critic_w(W_re[d], g, c[d], us);
                W_im[d] = q15_critic_w(W_im[d], g, s[d], us);
            }
        }
    }
}

static hdpg_status critic_update(int32_t *W_re, int32_t *W_im, const int16_t *cos_q,
                                 const int16_t *sin_q, const int32_t *R_q, const int64_t *rows,
                                 int32_t step_q, int w_frac, int N, int D, int count, int simd)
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
#if Q15_AVX2
    const int us = 45 - w_frac;
    if (simd == HDPG_Q15_SIMD_AVX2 && us >= Q15_AVX2_US_MIN && us <= Q15_AVX2_US_MAX) {
        hdpg_q15_avx2_critic_update(W_re, W_im, cos_q, sin_q, R_q, rows, step_q, w_frac, D,
                                    count);
        return HDPG_OK;
    }
#endif
    (void)simd;
    critic_update_portable(W_re, W_im, cos_q, sin_q, R_q, rows, step_q, w_frac, D, count);
    return HDPG_OK;
}

hdpg_status hdpg_critic_update_q15(int32_t *W_re, int32_t *W_im, const int16_t *cos_q,
                                   const int16_t *sin_q, const int32_t *R_q,
                                   const int64_t *rows, int32_t step_q, int w_frac,
                                   int N, int D, int count)
{
    return critic_update(W_re, W_im, cos_q, sin_q, R_q, rows, step_q, w_frac, N, D, count,
                         hdpg_q15_simd_level());
}

hdpg_status hdpg_critic_update_q15_ref(int32_t *W_re, int32_t *W_im, const int16_t *cos_q,
                                       const int16_t *sin_q, const int32_t *R_q,
                                       const int64_t *rows, int32_t step_q, int w_frac,
                                       int N, int D, int count)
{
    return critic_update(W_re, W_im, cos_q, sin_q, R_q, rows, step_q, w_frac, N, D, count,
                         HDPG_Q15_SIMD_NONE);
}
