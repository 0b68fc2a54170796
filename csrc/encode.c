/*
 * encode.c -- projection P = S.H + B and the fused cos/sin encoder.
 *
 * cos/sin are computed here, not by libm: glibc's scalar cosf+sinf costs
 * about 9 us for D = 1500 values, NumPy's vectorised pair about 2.4 us. The
 * loop below is branch-free so that gcc vectorises it (with -fno-trapping-math,
 * which lets it turn the selects into blends; it changes no result):
 *   1. k = round(x / 2 pi) by the 1.5 * 2^23 trick (exact for |x| < 2^21),
 *      r = x - k 2pi in two steps (Cody-Waite: 2pi = 6.28125 + 0.0019353...;
 *      k * 6.28125 is exact for |k| < 2^15), so r is in [-pi, pi];
 *   2. a = |r|; when a > pi/2 fold a -> pi - a (sin unchanged, cos negated);
 *   3. Taylor polynomials on [0, pi/2]: sin to x^11 (truncation < 6e-8),
 *      cos to x^12 (< 7e-9); sin(r) = sign(r) sin(a). Rounding of k can
 *      leave |r| a little above pi; the identities hold there too (a < 0).
 * Measured against float64 over |x| < 1e3: |error| < 3e-7 (tests/test_kernels.py).
 */
#include <math.h>
#include <string.h>
#include "hdpg_internal.h"
#include "hdpg_q15.h"

#define HDPG_INV_2PI 0.15915494309189535f
#define HDPG_2PI_HI 6.28125f
#define HDPG_2PI_LO 0.0019353071795864769f
#define HDPG_PI 3.14159265358979323846f
#define HDPG_HALF_PI 1.57079632679489661923f
#define HDPG_ROUND_MAGIC 12582912.0f /* 1.5 * 2^23 */

HDPG_INLINE void sincos_body(float *restrict c, float *restrict s,
                             const float *restrict x, int len)
{
    for (int i = 0; i < len; i++) {
        const float xi = x[i];
        const float k = (xi * HDPG_INV_2PI + HDPG_ROUND_MAGIC) - HDPG_ROUND_MAGIC;
        const float r = (xi - k * HDPG_2PI_HI) - k * HDPG_2PI_LO;
        const float a0 = fabsf(r);
        const float a1 = HDPG_PI - a0;  /* both computed: a select, not a branch */
        const int fold = a0 > HDPG_HALF_PI;
        const float a = fold ? a1 : a0;
        const float a2 = a * a;
        const float sp = a * (1.0f + a2 * (-1.6666667e-1f + a2 * (8.3333333e-3f
                         + a2 * (-1.9841270e-4f + a2 * (2.7557319e-6f
                         + a2 * -2.5052108e-8f)))));
        const float cp = 1.0f + a2 * (-0.5f + a2 * (4.1666667e-2f + a2 * (-1.3888889e-3f
                         + a2 * (2.4801587e-5f + a2 * (-2.7557319e-7f
                         + a2 * 2.0876757e-9f)))));
        const float cn = -cp;
        s[i] = copysignf(1.0f, r) * sp;  /* sp may be < 0 when |r| > pi */
        c[i] = fold ? cn : cp;
    }
}
HDPG_PATHS(sincos, (float *restrict c, float *restrict s, const float *restrict x, int len),
           (c, s, x, len))

void hdpg_sincos_block(float *restrict c, float *restrict s,
                       const float *restrict x, int len)
{
    HDPG_RUN(sincos, (c, s, x, len));
}

hdpg_status hdpg_sincos_f32(float *c, float *s, const float *x, int len)
{
    HDPG_CHECK(c && s && x, HDPG_ERR_NULL);
    HDPG_CHECK(len > 0, HDPG_ERR_SIZE);
    hdpg_sincos_block(c, s, x, len);
    return HDPG_OK;
}

/* The batch encoder per SIMD path (encode_lanes.h): columns of P in
 * registers, 8 vectors per block; D in chunks of HDPG_ECHUNK columns, so that a
 * chunk of H (n x HDPG_ECHUNK floats, 17 KB for n = 17) stays in L1 while
 * every sample of a block of HDPG_EROWS passes over it. Neither changes a
 * bit: each column of P is B plus its n terms in k order. */
#define HDPG_ECHUNK 256
#define HDPG_EROWS 8
#define HDPG_VW 4
#define HDPG_FN(x) x##_default
#define HDPG_TGT
#include "encode_lanes.h"
#undef HDPG_VW
#undef HDPG_FN
#undef HDPG_TGT
#if HDPG_X86_PATHS
#define HDPG_VW 8
#define HDPG_FN(x) x##_avx2
#define HDPG_TGT HDPG_TARGET_AVX2
#include "encode_lanes.h"
#undef HDPG_VW
#undef HDPG_FN
#undef HDPG_TGT
#define HDPG_VW 16
#define HDPG_FN(x) x##_avx512
#define HDPG_TGT HDPG_TARGET_AVX512
#include "encode_lanes.h"
#undef HDPG_VW
#undef HDPG_FN
#undef HDPG_TGT
#endif

void hdpg_encode_row(float *restrict cos_P, float *restrict sin_P,
                     const float *restrict s, const float *restrict H,
                     const float *restrict B, int n, int D)
{
    HDPG_RUN(encode_rows, (cos_P, sin_P, NULL, s, H, B, n, D, 0, 1));
}

void hdpg_row_encode(const hdpg_row_encoder *e, float *cos_P, float *sin_P, size_t r)
{
    const int n = e->n, D = e->D;
    if (!e->S_q) {
        hdpg_encode_row(cos_P, sin_P, e->S + r * n, e->H, e->B, n, D);
        return;
    }
    /* arguments valid by construction (the learner checked them) */
    if (sin_P)
        hdpg_encode_q15(e->cos_q, e->sin_q, e->S_q + r * n, e->H_q, e->B_q, e->phase_shift, 1,
                        n, D);
    else /* the actor's row: its cos alone */
        hdpg_encode_cos_q15(e->cos_q, e->S_q + r * n, e->H_q, e->B_q, e->phase_shift, 1, n, D);
    const float scale = 0x1p-15f; /* cos_q 2^-15: exact in float32 */
    for (int d = 0; d < D; d++)
        cos_P[d] = (float)e->cos_q[d] * scale;
    if (sin_P)
        for (int d = 0; d < D; d++)
            sin_P[d] = (float)e->sin_q[d] * scale;
}

/* Rows of P (cos_P NULL) or of cos P, sin P, HDPG_EROWS samples per task. */
static void encode_batch(float *cos_P, float *sin_P, float *P, const float *S,
                         const float *H, const float *B, int N, int n, int D)
{
    const int blocks = (N + HDPG_EROWS - 1) / HDPG_EROWS;
    HDPG_FOR_SAMPLES(blocks, 2, {
        const int i0 = i * HDPG_EROWS;
        const int i1 = N - i0 < HDPG_EROWS ? N : i0 + HDPG_EROWS;
        HDPG_RUN(encode_rows, (cos_P, sin_P, P, S, H, B, n, D, i0, i1));
    });
}

hdpg_status hdpg_project_f32(float *P, const float *S, const float *H,
                             const float *B, int N, int n, int D)
{
    HDPG_CHECK(P && S && H && B, HDPG_ERR_NULL);
    HDPG_CHECK(N > 0 && n > 0 && D > 0, HDPG_ERR_SIZE);
    encode_batch(NULL, NULL, P, S, H, B, N, n, D);
    return HDPG_OK;
}

hdpg_status hdpg_encode_f32(float *cos_P, float *sin_P, const float *S,
                            const float *H, const float *B,
                            int N, int n, int D)
{
    HDPG_CHECK(cos_P && sin_P && S && H && B, HDPG_ERR_NULL);
    HDPG_CHECK(N > 0 && n > 0 && D > 0, HDPG_ERR_SIZE);
    encode_batch(cos_P, sin_P, NULL, S, H, B, N, n, D);
    return HDPG_OK;
}
