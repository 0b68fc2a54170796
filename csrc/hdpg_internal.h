/*
 * hdpg_internal.h -- helpers shared by the float32 kernels (not installed).
 *
 * Loops here are written so that gcc -O3 vectorises them without
 * -ffast-math: reductions keep HDPG_LANES independent partial sums that are
 * combined in a fixed order, so a result depends on the binary, never on the
 * number of threads.
 */
#ifndef HDPG_INTERNAL_H
#define HDPG_INTERNAL_H

#include <stddef.h>
#include <stdint.h>
#include "hdpg.h"

#ifdef _OPENMP
#include <omp.h>
#endif

/* SIMD paths (hdpg.h). On x86-64 gcc each hot loop is compiled three times,
 * for the base ISA (SSE2), AVX2 and AVX-512F, by target attributes: the rest
 * of the library needs no -mavx2. The path is chosen at run time by
 * hdpg_simd_get() (util.c), not by an ifunc resolver, so that it can be
 * forced. -ffp-contract is off under -std=c99 and FMA is never enabled, so
 * every path rounds identically element by element. Elsewhere (aarch64,
 * armhf, clang, -DHDPG_NO_CLONES) there is one path, HDPG_SIMD_DEFAULT. */
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && \
    !defined(HDPG_NO_CLONES)
#define HDPG_X86_PATHS 1
#define HDPG_TARGET_AVX2 __attribute__((target("avx2")))
#ifdef HDPG_AVX512_ON_AVX2
/* A test build only: the avx512 path's source (16-float vectors and its block
 * widths, actor.c and encode.c) compiled for AVX2 and offered wherever AVX2
 * runs (util.c), so that a machine without AVX-512 runs that path's sums and
 * blocking and checks them against the others bit for bit (docs/performance.md,
 * "The AVX-512 path on a machine without it"). Its speed means nothing. */
#define HDPG_TARGET_AVX512 __attribute__((target("avx2")))
#define HDPG_AVX512_CPU "avx2"
/* gcc notes that a 64-byte vector passed without AVX-512F has another ABI:
 * these are static functions of one file, so no caller sees it. */
#pragma GCC diagnostic ignored "-Wpsabi"
#else
#define HDPG_TARGET_AVX512 __attribute__((target("avx512f")))
#define HDPG_AVX512_CPU "avx512f"
#endif
#else
#define HDPG_X86_PATHS 0
#endif

#define HDPG_INLINE static inline __attribute__((always_inline))

/* HDPG_PATHS(name, (params), (args)) defines name_default, name_avx2 and
 * name_avx512: static void functions whose body is the always-inline
 * name_body(args), so the one body is compiled for each target. HDPG_RUN(name,
 * (args)) calls the one of the current path. (OpenMP regions stay outside the
 * bodies: an outlined region would not inherit the target.) */
#if HDPG_X86_PATHS
#define HDPG_PATHS(name, params, args)                                          \
    static void name##_default params { name##_body args; }                    \
    HDPG_TARGET_AVX2 static void name##_avx2 params { name##_body args; }      \
    HDPG_TARGET_AVX512 static void name##_avx512 params { name##_body args; }
#define HDPG_RUN(name, args)                                                   \
    do {                                                                       \
        switch (hdpg_simd_get()) {                                             \
        case HDPG_SIMD_AVX512: name##_avx512 args; break;                      \
        case HDPG_SIMD_AVX2: name##_avx2 args; break;                          \
        default: name##_default args; break;                                   \
        }                                                                      \
    } while (0)
#else
#define HDPG_PATHS(name, params, args) \
    static void name##_default params { name##_body args; }
#define HDPG_RUN(name, args) name##_default args
#endif

#define HDPG_LANES 16

/* A loop over samples i = 0..N-1, run by OpenMP only when N >= min_n: even
 * a parallel region with a false if() clause costs ~0.5 us, which the
 * single-observation path cannot afford. `body` is a statement using i. */
#define HDPG_FOR_SAMPLES(N, min_n, body)                           \
    do {                                                           \
        if ((N) < (min_n)) {                                       \
            for (int i = 0; i < (N); i++) { body; }                \
        } else {                                                   \
            _Pragma("omp parallel for schedule(static)")           \
            for (int i = 0; i < (N); i++) { body; }                \
        }                                                          \
    } while (0)

#define HDPG_CHECK(cond, code) do { if (!(cond)) return (code); } while (0)

/* Dot products as HDPG_LANES partial sums ("lanes"), kept by the caller so
 * that a product over D can be accumulated block by block: x[d] y[d] is added
 * to lane d mod HDPG_LANES, in increasing d, as long as every block starts at
 * a multiple of HDPG_LANES (its length is free). hdpg_lanes_sum combines the
 * lanes in a fixed pairwise order. hdpg_dot / hdpg_dot2 are the one-block
 * case, so a blocked sum equals them bit for bit (model.c's float32 path
 * streams over D this way and gives the actions of hdpg_act_f32). */
HDPG_INLINE void hdpg_dot_lanes(float *restrict acc, const float *restrict x,
                                  const float *restrict y, int len)
{
    int d = 0;
    for (; d + HDPG_LANES <= len; d += HDPG_LANES)
        for (int l = 0; l < HDPG_LANES; l++)
            acc[l] += x[d + l] * y[d + l];
    for (int l = 0; d < len; d++, l++)
        acc[l] += x[d] * y[d];
}

/* Lanes of sum_d x1[d] y1[d] + x2[d] y2[d], in one pass. */
HDPG_INLINE void hdpg_dot2_lanes(float *restrict acc, const float *restrict x1,
                                   const float *restrict y1, const float *restrict x2,
                                   const float *restrict y2, int len)
{
    int d = 0;
    for (; d + HDPG_LANES <= len; d += HDPG_LANES)
        for (int l = 0; l < HDPG_LANES; l++)
            acc[l] += x1[d + l] * y1[d + l] + x2[d + l] * y2[d + l];
    for (int l = 0; d < len; d++, l++)
        acc[l] += x1[d] * y1[d] + x2[d] * y2[d];
}

/* The total of HDPG_LANES lanes, pairwise: lane l + lane l + 8, then + 4,
 * + 2, + 1. Written out in values rather than in place: the in-place loop was
 * vectorised into loads of what it had just stored in pieces, which stall on
 * store forwarding (~70 cycles a sum, measured on Zen 3). */
typedef char hdpg_lanes_are_16[HDPG_LANES == 16 ? 1 : -1];
HDPG_INLINE float hdpg_lanes_sum(const float *acc)
{
    float a[8], b[4];
    for (int l = 0; l < 8; l++)
        a[l] = acc[l] + acc[l + 8];
    for (int l = 0; l < 4; l++)
        b[l] = a[l] + a[l + 4];
    return (b[0] + b[2]) + (b[1] + b[3]);
}

/* sum_d x[d] y[d]. */
HDPG_INLINE float hdpg_dot(const float *restrict x, const float *restrict y, int len)
{
    float acc[HDPG_LANES] = {0};
    hdpg_dot_lanes(acc, x, y, len);
    return hdpg_lanes_sum(acc);
}

/* sum_d x1[d] y1[d] + x2[d] y2[d], in one pass. */
HDPG_INLINE float hdpg_dot2(const float *restrict x1, const float *restrict y1,
                              const float *restrict x2, const float *restrict y2, int len)
{
    float acc[HDPG_LANES] = {0};
    hdpg_dot2_lanes(acc, x1, y1, x2, y2, len);
    return hdpg_lanes_sum(acc);
}

/* s[k] = clip((float)obs[k] - mean[k]) * inv_std[k], +-clip): the normalised
 * observation of the float32 act path (hdpg_act_f32 and the model runtime). */
HDPG_INLINE void hdpg_normalize_row(float *restrict s, const double *restrict obs,
                                      const float *restrict mean,
                                      const float *restrict inv_std, float clip, int n)
{
    for (int k = 0; k < n; k++) {
        const float z = ((float)obs[k] - mean[k]) * inv_std[k];
        s[k] = z < -clip ? -clip : (z > clip ? clip : z);
    }
}

/* p[d] = B[d] + sum_k s[k] H[k, d0 + d] for d < len: one row of P, columns
 * d0..d0+len of a D-wide H. Terms are added in k order. Blocks of
 * HDPG_PBLOCK columns keep their sums in registers across all n terms, so
 * only H streams from memory. */
#define HDPG_PBLOCK 32
HDPG_INLINE void hdpg_project_row(float *restrict p, const float *restrict s,
                                    const float *restrict H, const float *restrict B,
                                    int n, int D, int d0, int len)
{
    int d = 0;
    for (; d + HDPG_PBLOCK <= len; d += HDPG_PBLOCK) {
        float acc[HDPG_PBLOCK];
        for (int l = 0; l < HDPG_PBLOCK; l++)
            acc[l] = B[d0 + d + l];
        for (int k = 0; k < n; k++) {
            const float sk = s[k];
            const float *restrict h = H + (size_t)k * D + d0 + d;
            for (int l = 0; l < HDPG_PBLOCK; l++)
                acc[l] += sk * h[l];
        }
        for (int l = 0; l < HDPG_PBLOCK; l++)
            p[d + l] = acc[l];
    }
    for (; d < len; d++) {
        float acc = B[d0 + d];
        for (int k = 0; k < n; k++)
            acc += s[k] * H[(size_t)k * D + d0 + d];
        p[d] = acc;
    }
}

/* Branch-free cos and sin of len values (see encode.c). */
void hdpg_sincos_block(float *restrict c, float *restrict s,
                       const float *restrict x, int len);

/* cos_P, sin_P rows of one observation s (n): chunked so P never lands in memory. */
void hdpg_encode_row(float *restrict cos_P, float *restrict sin_P,
                     const float *restrict s, const float *restrict H,
                     const float *restrict B, int n, int D);

/* A batch kept as observations, each row encoded where it is read (the
 * learner's cfg.reencode): float32, X[r] = cos of hdpg_encode_row(S[r], H, B);
 * int16 (S_q non-NULL), X[r] = cos_q 2^-15 of hdpg_encode_q15(S_q[r], H_q, B_q,
 * phase_shift), through the int16 row cos_q, sin_q (D each, the caller's) -- the
 * encodings the int16 trainer stores, exactly. */
typedef struct {
    int n, D;
    const float *S, *H, *B;              /* float32: N x n, n x D, D */
    const int16_t *S_q, *H_q;            /* int16: N x n, n x D */
    const uint16_t *B_q;                 /* int16: D */
    int phase_shift;                     /* int16: 32 - F_s - F_h */
    int16_t *cos_q, *sin_q;              /* int16: one row each (D), scratch */
} hdpg_row_encoder;

/* Row r's cos (D floats) and, with sin_P non-NULL, sin into cos_P, sin_P. */
void hdpg_row_encode(const hdpg_row_encoder *e, float *cos_P, float *sin_P, size_t r);

/* hdpg_actor_grad_f32 with the exp and log it calls named (libm's, or
 * hdpg_math.h's), and X either given (enc_rows NULL) or re-encoded row by
 * row: X[r] = hdpg_row_encode(enc_rows, r) into enc (D floats), the same sums
 * in the same order as the one-thread path on the encoded batch. */
typedef double (*hdpg_fn1)(double);
hdpg_status hdpg_actor_grad_ex(float *gradT, double *loss, float *logp_new,
                               float *grad_log_sigma, float *scratch, float *enc,
                               const float *X, const hdpg_row_encoder *enc_rows,
                               const float *actions,
                               const float *logp_old, const float *adv,
                               const float *Ct, const float *sigma,
                               const int64_t *rows, int count, float clip_eps,
                               hdpg_fn1 exp_fn, hdpg_fn1 log_fn,
                               int N, int D, int m);

#endif /* HDPG_INTERNAL_H */
