/*
 * q15_internal.h -- helpers shared by the int16 kernels (not installed):
 * q15.c (portable C and dispatch), q15_avx2.c (the AVX2 path), q15_table.c
 * (the generated tables) and q15_train.c (the critic update).
 *
 * Well-defined C only (the tests run under UBSan):
 *   - wrapping arithmetic (the phase) is done in uint32_t; a signed int32
 *     product is converted to uint32_t, which C defines as reduction mod 2^32;
 *   - every int16 x int16 product fits int32 (|.| <= 2^30);
 *   - right shifts of signed values never touch a negative operand: rounding
 *     shifts use floor(y / 2^s) = y >= 0 ? y >> s : ~(~y >> s), exact and
 *     portable (no reliance on the implementation-defined >> of negatives);
 *   - int64 sums cannot overflow: |sum| <= 2 D 2^30 < 2^62 for any int D.
 * Every sum is exact, so the loops may be vectorised or reordered freely
 * (gcc does) and every platform gives the same bits.
 */
#ifndef HDPG_Q15_INTERNAL_H
#define HDPG_Q15_INTERNAL_H

#include <stddef.h>
#include <stdint.h>
#include "hdpg_q15.h"
#if defined(__ARM_FEATURE_SIMD32)
#include <arm_acle.h>
#endif

#define Q15_CHECK(cond, code) do { if (!(cond)) return (code); } while (0)

/* Multi-versioned hot loops on x86-64 gcc (AVX2 when present). Integer
 * arithmetic is exact, so both versions give identical results. */
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && \
    !defined(HDPG_NO_CLONES) && defined(__ELF__)
#define Q15_HOT __attribute__((target_clones("avx2", "default")))
#else
#define Q15_HOT
#endif

/* The hand-vectorised AVX2 path (q15_avx2.c): x86-64 gcc >= 5 or clang, chosen
 * at run time (__builtin_cpu_supports). Everything else (x86 without AVX2,
 * aarch64, armhf, Cortex-M, -DHDPG_Q15_PORTABLE, -DHDPG_Q15_COMPACT) runs the
 * portable C of q15.c, which gcc auto-vectorises in parts. The arithmetic is
 * exact integer, so every path gives the bits of the portable C. */
#if !defined(HDPG_Q15_PORTABLE) && !defined(HDPG_Q15_COMPACT) && !defined(HDPG_NO_CLONES) && \
    defined(__x86_64__) && (defined(__clang__) || (defined(__GNUC__) && __GNUC__ >= 5))
#define Q15_AVX2 1
#else
#define Q15_AVX2 0
#endif

/* Columns per pass of the SIMD paths (stack: 2 x 512 bytes in the act path). */
#define Q15_VBLOCK 256

/* ---- primitives ------------------------------------------------------------- */

/* floor(x / 2^s + 1/2), s in [0, 62], |x| < 2^62: round half up. */
static inline int64_t q15_rsr64(int64_t x, int s)
{
    if (s == 0)
        return x;
    const int64_t y = x + ((int64_t)1 << (s - 1));
    return y >= 0 ? (y >> s) : ~((~y) >> s);
}

/* x saturated to [INT32_MIN, INT32_MAX]. */
static inline int32_t q15_sat32(int64_t x)
{
    return x > INT32_MAX ? INT32_MAX : (x < INT32_MIN ? INT32_MIN : (int32_t)x);
}

/* ---- the critic update (q15_train.c; its AVX2 path in q15_avx2.c) ----------- */

/* g_q of a visited row from its exact dot acc and its target R (see the
 * Scaling and Overflow Behavior of q15_train.c): one function for both paths. */
static inline int64_t q15_critic_g(int64_t acc, int32_t R, int32_t step_q, int w_frac)
{
    const int32_t V = q15_sat32(q15_rsr64(acc, w_frac - 1));
    const int32_t delta = q15_sat32((int64_t)R - V);
    return q15_sat32(q15_rsr64((int64_t)delta * step_q, 16));
}

/* sat32(W + rsr(g x, us)): the W update as defined, in int64 (|g x| <= 2^46). */
static inline int32_t q15_critic_w(int32_t W, int64_t g, int16_t x, int us)
{
    return q15_sat32((int64_t)W + q15_rsr64(g * x, us));
}

/* Ask for visit r + 2's row of cos_q and sin_q (D int16 each) to be brought
 * into cache: a shuffled order defeats the hardware prefetcher. */
static inline void q15_prefetch_ahead(const int16_t *cos_q, const int16_t *sin_q,
                                      const int64_t *rows, int r, int count, size_t D)
{
    if (r + 2 >= count)
        return;
    const size_t t2 = rows ? (size_t)rows[r + 2] : (size_t)(r + 2);
    for (size_t off = 0; off < D; off += 32) {
        __builtin_prefetch(cos_q + t2 * D + off);
        __builtin_prefetch(sin_q + t2 * D + off);
    }
}

/* The shifts us = 45 - w_frac the AVX2 update covers (q15_avx2.c). */
#define Q15_AVX2_US_MIN 16
#define Q15_AVX2_US_MAX 32

/* Inlined even at -Os (the M4 images): as a call, the projection generator's 5
 * operations, or the table's interpolation, cost as much again in call, return
 * and spills. */
#if defined(__GNUC__)
#define Q15_ALWAYS_INLINE inline __attribute__((always_inline))
#else
#define Q15_ALWAYS_INLINE inline
#endif

/* ---- the table (q15_table.c) ------------------------------------------------ */

/* cos_q of a phase: table + linear interpolation (see hdpg_sincos_q15).
 * (dt f + 2^15) is in (-2^25, 2^25): its floor shift is a plain >> under GCC and
 * Clang; elsewhere adding 2^30 makes it non-negative, and the 2^30 comes back
 * out as 2^14. */
static Q15_ALWAYS_INLINE int32_t q15_interp(uint32_t i, int32_t f)
{
    const int32_t t0 = hdpg_q15_cos_table[i];
    const int32_t dt = hdpg_q15_cos_table[i + 1] - t0;
#if defined(__GNUC__)
    /* GCC and Clang define >> of a negative int as the floor shift: the same
     * value without the offset, two instructions fewer per value */
    return t0 + ((dt * f + (1 << 15)) >> HDPG_Q15_LUT_FRAC);
#else
    return t0 + ((dt * f + (1 << 15) + (1 << 30)) >> HDPG_Q15_LUT_FRAC) - (1 << 14);
#endif
}

static inline int16_t q15_cos(uint32_t theta)
{
    const uint32_t i = theta >> (32 - HDPG_Q15_LUT_BITS);
    const int32_t f = (int32_t)((theta >> (32 - HDPG_Q15_LUT_BITS - HDPG_Q15_LUT_FRAC)) & 0xFFFFu);
    return (int16_t)q15_interp(i, f);
}

/* cos and sin share the fraction: sin(theta) = cos(theta - 2^30) moves the
 * index by a quarter of the table (128 entries) and leaves f unchanged. */
static inline void q15_cos_sin(int16_t *c, int16_t *s, uint32_t theta)
{
    const uint32_t i = theta >> (32 - HDPG_Q15_LUT_BITS);
    const int32_t f = (int32_t)((theta >> (32 - HDPG_Q15_LUT_BITS - HDPG_Q15_LUT_FRAC)) & 0xFFFFu);
    *c = (int16_t)q15_interp(i, f);
    *s = (int16_t)q15_interp((i - HDPG_Q15_LUT_SIZE / 4) & (HDPG_Q15_LUT_SIZE - 1), f);
}

/* ---- the projection generator (hdpg_gen_projection_q15) -------------------- */

/* Word i of the stream of seed: a Weyl sequence through a 32-bit bijective
 * mixer (all arithmetic mod 2^32, in uint32_t). */
static Q15_ALWAYS_INLINE uint32_t q15_gen_word(uint32_t seed, uint32_t i)
{
    uint32_t x = seed + i * 0x9E3779B9u;
    x ^= x >> 16;
    x *= 0x7FEB352Du;
    x ^= x >> 15;
    x *= 0x846CA68Bu;
    x ^= x >> 16;
    return x;
}

/* The sum of the 4 bytes of x, in [0, 1020]: one USADA8 where the core has
 * the DSP extension (Cortex-M4, M7, A-profile ARM), else two pairwise adds of
 * 16-bit lanes. */
static Q15_ALWAYS_INLINE uint32_t q15_byte_sum(uint32_t x)
{
#if defined(__ARM_FEATURE_SIMD32)
    return __usada8(x, 0u, 0u);
#else
    const uint32_t y = (x & 0x00FF00FFu) + ((x >> 8) & 0x00FF00FFu);
    return (y & 0xFFFFu) + (y >> 16);
#endif
}

/* Whether an n x D projection fits the stream: (n + 1) D <= 2^32 words. */
static inline int q15_gen_fits(int n, int D)
{
    return ((uint64_t)n + 1) * (uint64_t)D <= ((uint64_t)1 << 32);
}

/* B_q of stream word i: its top 16 bits. */
static inline uint32_t q15_gen_b(uint32_t seed, uint32_t i)
{
    return q15_gen_word(seed, i) >> 16;
}

/* H_q of stream word i: mult times the centred byte sum. */
static inline int32_t q15_gen_h(uint32_t seed, int32_t mult, uint32_t i)
{
    return mult * ((int32_t)q15_byte_sum(q15_gen_word(seed, i)) - 510);
}

#if Q15_AVX2
/* The table packed for SIMD gathers. The pair e(i) holds T[i] in its low 16
 * bits (two's complement) and T[i+1] - T[i] in its high 16 bits, so that one
 * 32-bit read gives both operands of the interpolation; entry i holds the
 * cosine's pair e(i) in its low 32 bits and the sine's, e((i - 128) mod 512),
 * in its high 32 bits: one 64-bit read (vpgatherdq) serves cos and sin, and a
 * 32-bit read at 8 i (vpgatherdd, scale 8) the cosine alone. A storage
 * layout, not a new format (q15_table.c, generated with the table). */
extern const uint64_t hdpg_q15_packed_table[HDPG_Q15_LUT_SIZE];

/* ---- the AVX2 path (q15_avx2.c) ----------------------------------------------
 * Each function covers the columns [0, len & ~15) (or [0, D & ~15)) and leaves
 * the tail to the portable code (but hdpg_q15_avx2_forward: every column);
 * every one gives the bits of the portable C.
 * Call only when hdpg_q15_simd_level() == HDPG_Q15_SIMD_AVX2. */

/* theta of one observation s (n), in column order. */
void hdpg_q15_avx2_project_row(uint32_t *th, const int16_t *s, const int16_t *H,
                               const uint16_t *B, int sh, int n, int D);
/* cos_q, sin_q of one observation, in column order. */
void hdpg_q15_avx2_encode_row(int16_t *c, int16_t *sn, const int16_t *s, const int16_t *H,
                              const uint16_t *B, int sh, int n, int D);
/* cos_q, sin_q of len phases. */
void hdpg_q15_avx2_sincos(int16_t *c, int16_t *s, const uint32_t *th, int len);
/* 1 when x[0..len) (all of it, tail included) holds -32768. */
int hdpg_q15_avx2_has_min16(const int16_t *x, int len);
/* sum_d x[d] w[d], exact when x holds no -32768. */
int64_t hdpg_q15_avx2_dot(const int16_t *x, const int16_t *w, int len);
/* sum_d c[d] u[d] + s[d] v[d], exact when neither c nor s holds -32768. */
int64_t hdpg_q15_avx2_dot2(const int16_t *c, const int16_t *u, const int16_t *s,
                           const int16_t *v, int len);
/* hdpg_critic_update_q15 with its arguments checked, for Q15_AVX2_US_MIN <=
 * 45 - w_frac <= Q15_AVX2_US_MAX (all D columns, tail included). */
void hdpg_q15_avx2_critic_update(int32_t *W_re, int32_t *W_im, const int16_t *cos_q,
                                 const int16_t *sin_q, const int32_t *R_q, const int64_t *rows,
                                 int32_t step_q, int w_frac, int D, int count);
/* The act path's exact actor sums acc[0..m-1] and critic sum acc[m] (when
 * critic) of one observation, added to acc: every column, for D >= 16. */
void hdpg_q15_avx2_forward(int64_t *acc, const hdpg_q15_model *p, const int16_t *s_q,
                           int critic, int16_t *enc_c, int16_t *enc_s);
#endif

#endif /* HDPG_Q15_INTERNAL_H */
