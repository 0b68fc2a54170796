/*
 * encode_lanes.h -- the projection's register blocks and the batch encoder
 * for one SIMD path. encode.c includes this file once per path, with
 *   HDPG_VW      floats per vector register: 4 (SSE2, NEON), 8 (AVX2), 16 (AVX-512)
 *   HDPG_FN(x)   x with the path's suffix (x_default, x_avx2, x_avx512)
 *   HDPG_TGT     the path's target attribute (empty for the default path)
 *
 * Register layout: a block of HDPG_PV vector registers holds HDPG_PV * VW
 * consecutive columns of one row of P (32 on SSE2, 64 on AVX2, 128 on
 * AVX-512): 8 independent sums, enough to hide the add latency, 8 of the 16
 * (SSE2, AVX2) or 32 (AVX-512) registers. Each column is B[d] plus its n terms
 * s[k] H[k, d] in k order, as in hdpg_project_row, so the bits do not depend
 * on the block.
 */
#define HDPG_PV 8

typedef float HDPG_FN(pvec_t) __attribute__((vector_size(HDPG_VW * sizeof(float))));

/* p[d] = B[d0 + d] + sum_k s[k] H[k, d0 + d] for d < len. */
HDPG_TGT HDPG_INLINE void HDPG_FN(project_cols)(float *restrict p, const float *restrict s,
                                                const float *restrict H,
                                                const float *restrict B,
                                                int n, int D, int d0, int len)
{
    int d = 0;
    for (; d + HDPG_PV * HDPG_VW <= len; d += HDPG_PV * HDPG_VW) {
        HDPG_FN(pvec_t) acc[HDPG_PV];
        for (int v = 0; v < HDPG_PV; v++)
            memcpy(&acc[v], B + d0 + d + v * HDPG_VW, sizeof acc[v]);
        for (int k = 0; k < n; k++) {
            const float sk = s[k];
            const float *restrict h = H + (size_t)k * D + d0 + d;
            for (int v = 0; v < HDPG_PV; v++) {
                HDPG_FN(pvec_t) hv;
                memcpy(&hv, h + v * HDPG_VW, sizeof hv);
                acc[v] += sk * hv;
            }
        }
        for (int v = 0; v < HDPG_PV; v++)
            memcpy(p + d + v * HDPG_VW, &acc[v], sizeof acc[v]);
    }
    hdpg_project_row(p + d, s, H, B, n, D, d0 + d, len - d);
}

/* Rows i0..i1-1 of P = S.H + B (cos_P NULL: into P) or of cos P and sin P,
 * chunk by chunk of D (HDPG_ECHUNK columns), every row of the block per chunk. */
HDPG_TGT static void HDPG_FN(encode_rows)(float *restrict cos_P, float *restrict sin_P,
                                          float *restrict P, const float *restrict S,
                                          const float *restrict H, const float *restrict B,
                                          int n, int D, int i0, int i1)
{
    float p[HDPG_ECHUNK];
    for (int d0 = 0; d0 < D; d0 += HDPG_ECHUNK) {
        const int len = D - d0 < HDPG_ECHUNK ? D - d0 : HDPG_ECHUNK;
        for (int i = i0; i < i1; i++) {
            const float *si = S + (size_t)i * n;
            if (!cos_P) {
                HDPG_FN(project_cols)(P + (size_t)i * D + d0, si, H, B, n, D, d0, len);
                continue;
            }
            HDPG_FN(project_cols)(p, si, H, B, n, D, d0, len);
            sincos_body(cos_P + (size_t)i * D + d0, sin_P + (size_t)i * D + d0, p, len);
        }
    }
}

#undef HDPG_PV
