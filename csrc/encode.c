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
#include "hdpg_internal.h"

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

HDPG_INLINE void encode_row_body(float *restrict cos_P, float *restrict sin_P,
                                 const float *restrict s, const float *restrict H,
                                 const float *restrict B, int n, int D)
{
    float p[HDPG_CHUNK];
    for (int d0 = 0; d0 < D; d0 += HDPG_CHUNK) {
        const int len = D - d0 < HDPG_CHUNK ? D - d0 : HDPG_CHUNK;
        hdpg_project_row(p, s, H, B, n, D, d0, len);
        sincos_body(cos_P + d0, sin_P + d0, p, len);
    }
}
HDPG_PATHS(encode_row, (float *restrict cos_P, float *restrict sin_P, const float *restrict s,
                        const float *restrict H, const float *restrict B, int n, int D),
           (cos_P, sin_P, s, H, B, n, D))

void hdpg_encode_row(float *restrict cos_P, float *restrict sin_P,
                     const float *restrict s, const float *restrict H,
                     const float *restrict B, int n, int D)
{
    HDPG_RUN(encode_row, (cos_P, sin_P, s, H, B, n, D));
}

HDPG_INLINE void project_row_body(float *restrict p, const float *restrict s,
                                  const float *restrict H, const float *restrict B,
                                  int n, int D)
{
    hdpg_project_row(p, s, H, B, n, D, 0, D);
}
HDPG_PATHS(project_row, (float *restrict p, const float *restrict s, const float *restrict H,
                         const float *restrict B, int n, int D),
           (p, s, H, B, n, D))

hdpg_status hdpg_project_f32(float *P, const float *S, const float *H,
                             const float *B, int N, int n, int D)
{
    HDPG_CHECK(P && S && H && B, HDPG_ERR_NULL);
    HDPG_CHECK(N > 0 && n > 0 && D > 0, HDPG_ERR_SIZE);
    HDPG_FOR_SAMPLES(N, 16,
        HDPG_RUN(project_row, (P + (size_t)i * D, S + (size_t)i * n, H, B, n, D)));
    return HDPG_OK;
}

hdpg_status hdpg_encode_f32(float *cos_P, float *sin_P, const float *S,
                            const float *H, const float *B,
                            int N, int n, int D)
{
    HDPG_CHECK(cos_P && sin_P && S && H && B, HDPG_ERR_NULL);
    HDPG_CHECK(N > 0 && n > 0 && D > 0, HDPG_ERR_SIZE);
    HDPG_FOR_SAMPLES(N, 8,
        hdpg_encode_row(cos_P + (size_t)i * D, sin_P + (size_t)i * D,
                        S + (size_t)i * n, H, B, n, D));
    return HDPG_OK;
}
