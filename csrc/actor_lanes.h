/*
 * actor_lanes.h -- the register-blocked loops of actor.c for one SIMD path.
 * actor.c includes this file once per path, with
 *   HDPG_VW      floats per vector register: 4 (SSE2, NEON), 8 (AVX2), 16 (AVX-512)
 *   HDPG_MB      columns of C per register block in pass 1 (1..8)
 *   HDPG_GB      columns of the gradient per register block in pass 2 (1..8)
 *   HDPG_FN(x)   x with the path's suffix (x_default, x_avx2, x_avx512)
 *   HDPG_TGT     the path's target attribute (empty for the default path)
 *
 * Register layout. A dot product over D keeps HDPG_LANES = 16 logical lanes:
 * lane l sums x[d] y[d] for d = l mod 16, in increasing d (hdpg_dot_lanes).
 * Here the 16 lanes are HDPG_NV = 16 / HDPG_VW vector registers, register q
 * holding lanes q VW .. q VW + VW - 1, so 16 consecutive floats of a row load
 * straight into them and each lane sees the very same sequence of rounded
 * products and sums on every path. At the end the lanes go back to a
 * float[16] for the tail and hdpg_lanes_sum, the fixed pairwise order.
 *   pass 1 (mean): mb columns of C at once, mb x NV accumulators, one vector
 *     of the row of X live at a time: AVX2 6 x 2 = 12 of the 16 ymm,
 *     SSE2 3 x 4 = 12 of the 16 xmm, AVX-512 8 x 1 of the 32 zmm.
 *   pass 2 (gradient): a 16-column slice of gb gradient rows, gb x NV
 *     accumulators, summed over the samples in order (as before blocking),
 *     the slice of X (NV vectors) and one broadcast G[k, j] live: AVX2
 *     6 x 2 + 2 + 1, SSE2 2 x 4 + 4 + 1, AVX-512 8 x 1 + 1 + 1.
 * A wider register changes how many lanes one instruction adds, never which
 * terms a lane adds or in what order: the paths give the same bits.
 */
#define HDPG_NV (HDPG_LANES / HDPG_VW)

typedef float HDPG_FN(vec_t) __attribute__((vector_size(HDPG_VW * sizeof(float))));

/* One vector from p (rows are not aligned to the vector). */
HDPG_TGT HDPG_INLINE HDPG_FN(vec_t) HDPG_FN(load)(const float *p)
{
    HDPG_FN(vec_t) v;
    memcpy(&v, p, sizeof v);
    return v;
}

/* hdpg_lanes_sum of the 16 lanes in acc, in registers: with the lanes as
 * four quads Q0..Q3 (lanes 4i..4i+3), the pairwise steps w = 8, 4 are
 * R = (Q0 + Q2) + (Q1 + Q3) and w = 2, 1 are (R0 + R2) + (R1 + R3). (Going
 * through a float[16] instead stalls on store forwarding: ~70 cycles a sum.) */
typedef float HDPG_FN(quad_t) __attribute__((vector_size(4 * sizeof(float))));
HDPG_TGT HDPG_INLINE float HDPG_FN(lanes_total)(const HDPG_FN(vec_t) *acc)
{
    HDPG_FN(quad_t) lo, hi;
#if HDPG_VW == 4
    lo = acc[0] + acc[2];
    hi = acc[1] + acc[3];
#else
    typedef float oct_t __attribute__((vector_size(8 * sizeof(float))));
#if HDPG_VW == 8
    const oct_t t = acc[0] + acc[1];                /* (Q0 + Q2, Q1 + Q3) */
#else
    oct_t t0, t1;                                   /* one register: (Q0 Q1, Q2 Q3) */
    memcpy(&t0, &acc[0], sizeof t0);
    memcpy(&t1, (const char *)&acc[0] + sizeof t0, sizeof t1);
    const oct_t t = t0 + t1;
#endif
    memcpy(&lo, &t, sizeof lo);
    memcpy(&hi, (const char *)&t + sizeof lo, sizeof hi);
#endif
    const HDPG_FN(quad_t) r = lo + hi;
    return (r[0] + r[2]) + (r[1] + r[3]);
}

/* acc += x * c on the first w < 16 lanes, for the tail of a row: x and c
 * zero-padded to 16, so the other lanes add +0 (exact: a lane that starts at
 * +0 is never -0 in round-to-nearest, so a + 0 = a bit for bit). */
HDPG_TGT HDPG_INLINE void HDPG_FN(tail_add)(HDPG_FN(vec_t) *acc, const float *xpad,
                                            const float *c, int w)
{
    float cpad[HDPG_LANES] = {0};
    memcpy(cpad, c, (size_t)w * sizeof *c);
    for (int q = 0; q < HDPG_NV; q++)
        acc[q] += HDPG_FN(load)(xpad + q * HDPG_VW) * HDPG_FN(load)(cpad + q * HDPG_VW);
}

/* out[j] = hdpg_dot(x, Ct_j, D) for the mb rows Ct_j of Ct (stride D). */
HDPG_TGT HDPG_INLINE void HDPG_FN(dots_block)(float *restrict out, const float *restrict x,
                                              const float *restrict Ct, int D, const int mb)
{
    HDPG_FN(vec_t) acc[HDPG_MB][HDPG_NV];
    for (int j = 0; j < mb; j++)
        for (int q = 0; q < HDPG_NV; q++)
            acc[j][q] = (HDPG_FN(vec_t)){0};
    int d = 0;
    for (; d + HDPG_LANES <= D; d += HDPG_LANES)
        for (int q = 0; q < HDPG_NV; q++) {
            const HDPG_FN(vec_t) xv = HDPG_FN(load)(x + d + q * HDPG_VW);
            for (int j = 0; j < mb; j++)
                acc[j][q] += xv * HDPG_FN(load)(Ct + (size_t)j * D + d + q * HDPG_VW);
        }
    if (d < D) {
        float xpad[HDPG_LANES] = {0};
        memcpy(xpad, x + d, (size_t)(D - d) * sizeof *x);
        for (int j = 0; j < mb; j++)
            HDPG_FN(tail_add)(acc[j], xpad, Ct + (size_t)j * D + d, D - d);
    }
    for (int j = 0; j < mb; j++)
        out[j] = HDPG_FN(lanes_total)(acc[j]);
}

/* out[j] = hdpg_dot(x, Ct_j, D) for j < m: one sample's mu. */
HDPG_TGT static void HDPG_FN(mean_row)(float *restrict out, const float *restrict x,
                                       const float *restrict Ct, int D, int m)
{
    for (int j0 = 0; j0 < m; j0 += HDPG_MB) {
        const int mb = m - j0 < HDPG_MB ? m - j0 : HDPG_MB;
        float *o = out + j0;
        const float *c = Ct + (size_t)j0 * D;
        switch (mb) {  /* a constant block width in each instance */
#if HDPG_MB > 6
        case 8: HDPG_FN(dots_block)(o, x, c, D, 8); break;
        case 7: HDPG_FN(dots_block)(o, x, c, D, 7); break;
#endif
#if HDPG_MB > 3
        case 6: HDPG_FN(dots_block)(o, x, c, D, 6); break;
        case 5: HDPG_FN(dots_block)(o, x, c, D, 5); break;
        case 4: HDPG_FN(dots_block)(o, x, c, D, 4); break;
#endif
        case 3: HDPG_FN(dots_block)(o, x, c, D, 3); break;
        case 2: HDPG_FN(dots_block)(o, x, c, D, 2); break;
        default: HDPG_FN(dots_block)(o, x, c, D, 1); break;
        }
    }
}

/* gradT[j0 + j, d0:d1] = scale * sum_k G[k, j0 + j] X[row k, d0:d1] for
 * j < mb, over the Ta samples k in order. d0 is a multiple of HDPG_LANES. */
HDPG_TGT HDPG_INLINE void HDPG_FN(grad_block)(float *restrict gradT, const float *restrict X,
                                              const int *restrict row, const float *restrict G,
                                              float scale, int Ta, int D, int m, int j0,
                                              const int mb, int d0, int d1)
{
    int d = d0;
    for (; d + HDPG_LANES <= d1; d += HDPG_LANES) {
        HDPG_FN(vec_t) acc[HDPG_GB][HDPG_NV];
        for (int j = 0; j < mb; j++)
            for (int q = 0; q < HDPG_NV; q++)
                acc[j][q] = (HDPG_FN(vec_t)){0};
        for (int k = 0; k < Ta; k++) {
            const float *restrict x = X + (size_t)row[k] * D + d;
            const float *restrict g = G + (size_t)k * m + j0;
            HDPG_FN(vec_t) xv[HDPG_NV];
            for (int q = 0; q < HDPG_NV; q++)
                xv[q] = HDPG_FN(load)(x + q * HDPG_VW);
            for (int j = 0; j < mb; j++) {
                const float gj = g[j];  /* one broadcast live at a time */
                for (int q = 0; q < HDPG_NV; q++)
                    acc[j][q] += gj * xv[q];
            }
        }
        for (int j = 0; j < mb; j++)
            for (int q = 0; q < HDPG_NV; q++) {
                const HDPG_FN(vec_t) v = acc[j][q] * scale;
                memcpy(gradT + (size_t)(j0 + j) * D + d + q * HDPG_VW, &v, sizeof v);
            }
    }
    if (d < d1) {  /* the last, partial block */
        const int w = d1 - d;
        float acc[HDPG_GB][HDPG_LANES] = {{0}};
        for (int k = 0; k < Ta; k++) {
            const float *restrict x = X + (size_t)row[k] * D + d;
            const float *restrict g = G + (size_t)k * m + j0;
            for (int j = 0; j < mb; j++)
                for (int l = 0; l < w; l++)
                    acc[j][l] += g[j] * x[l];
        }
        for (int j = 0; j < mb; j++)
            for (int l = 0; l < w; l++)
                gradT[(size_t)(j0 + j) * D + d + l] = acc[j][l] * scale;
    }
}

/* gradT[:, d0:d1] = scale * X[row]^T G over the Ta samples, in order. */
HDPG_TGT static void HDPG_FN(xt_g)(float *restrict gradT, const float *restrict X,
                                   const int *restrict row, const float *restrict G,
                                   float scale, int Ta, int D, int m, int d0, int d1)
{
    for (int j0 = 0; j0 < m; j0 += HDPG_GB) {
        const int mb = m - j0 < HDPG_GB ? m - j0 : HDPG_GB;
#define HDPG_GRAD(b) HDPG_FN(grad_block)(gradT, X, row, G, scale, Ta, D, m, j0, b, d0, d1)
        switch (mb) {
#if HDPG_GB > 6
        case 8: HDPG_GRAD(8); break;
        case 7: HDPG_GRAD(7); break;
#endif
#if HDPG_GB > 3
        case 6: HDPG_GRAD(6); break;
        case 5: HDPG_GRAD(5); break;
        case 4: HDPG_GRAD(4); break;
#endif
        case 3: HDPG_GRAD(3); break;
        case 2: HDPG_GRAD(2); break;
        default: HDPG_GRAD(1); break;
        }
#undef HDPG_GRAD
    }
}

#undef HDPG_NV
