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

/* mu[t, j0 + j] = hdpg_dot(X[row t], Ct_{j0 + j}, D) for j < mb and the
 * samples t0 <= t < t1 (at most HDPG_MEAN_ROWS). D is walked in chunks of
 * HDPG_MEAN_CHUNK columns, each chunk of C (mb x 2 KB) copied into cb, where
 * its rows are aligned to the vector (Ct's rows, D floats apart, are not: at
 * D = 1500 half the loads of every other row crossed a cache line) and stay in
 * L1 while every sample's lanes pass over it; the last chunk ends with the
 * rows' tails, zero-padded to 16 lanes. Between chunks a sample's lanes wait in
 * `lanes` (stored and loaded exactly, so the sums are those of one pass). */
HDPG_TGT HDPG_INLINE void HDPG_FN(dots_rows)(float *restrict mu, const float *restrict X,
                                             const int64_t *restrict rows,
                                             const float *restrict Ct, int t0, int t1,
                                             int D, int m, int j0, const int mb)
{
    enum { CB = HDPG_MEAN_CHUNK + HDPG_LANES };  /* a row of cb */
    HDPG_FN(vec_t) lanes[HDPG_MEAN_ROWS][HDPG_MB][HDPG_NV];
    float cb[HDPG_MB][CB] __attribute__((aligned(64)));
    const int full = D / HDPG_LANES * HDPG_LANES;  /* columns in whole lane blocks */
    const float *restrict C = Ct + (size_t)j0 * D;
    for (int c0 = 0;; c0 += HDPG_MEAN_CHUNK) {
        const int c1 = full - c0 < HDPG_MEAN_CHUNK ? full : c0 + HDPG_MEAN_CHUNK;
        /* The chunk's columns, then (last chunk) the padded tail: end. */
        const int tail = c1 == full && full < D;
        const int end = c1 - c0 + (tail ? HDPG_LANES : 0);
        for (int j = 0; j < mb; j++) {
            memcpy(cb[j], C + (size_t)j * D + c0, (size_t)(c1 - c0) * sizeof *C);
            if (tail) {
                memset(cb[j] + (c1 - c0), 0, HDPG_LANES * sizeof *C);
                memcpy(cb[j] + (c1 - c0), C + (size_t)j * D + full,
                       (size_t)(D - full) * sizeof *C);
            }
        }
        for (int t = t0; t < t1; t++) {
            const float *restrict x = X + row_of(rows, t) * D;
            HDPG_FN(vec_t) (*restrict saved)[HDPG_NV] = lanes[t - t0];
            /* The row's tail, zero-padded, written long before it is read
             * (a load of just-stored pieces waits for them). */
            float xpad[HDPG_LANES] __attribute__((aligned(64))) = {0};
            if (tail)
                memcpy(xpad, x + full, (size_t)(D - full) * sizeof *x);
            HDPG_FN(vec_t) acc[HDPG_MB][HDPG_NV];
            for (int j = 0; j < mb; j++)
                for (int q = 0; q < HDPG_NV; q++)
                    acc[j][q] = c0 == 0 ? (HDPG_FN(vec_t)){0} : saved[j][q];
            /* The next sample's slice of X is fetched meanwhile, a line per
             * step (rows come from L3 at a batch's sizes). */
            const float *xn = X + row_of(rows, t + 1 < t1 ? t + 1 : t) * D;
            for (int e = 0; e < c1 - c0; e += HDPG_LANES) {
                __builtin_prefetch(xn + c0 + e);
                for (int q = 0; q < HDPG_NV; q++) {
                    const HDPG_FN(vec_t) xv = HDPG_FN(load)(x + c0 + e + q * HDPG_VW);
                    for (int j = 0; j < mb; j++)
                        acc[j][q] += xv * HDPG_FN(load)(cb[j] + e + q * HDPG_VW);
                }
            }
            if (c1 < full) {
                for (int j = 0; j < mb; j++)
                    for (int q = 0; q < HDPG_NV; q++)
                        saved[j][q] = acc[j][q];
                continue;
            }
            if (tail) {  /* x and C zero-padded to 16: the other lanes add +0, exact (a
                         * lane that starts at +0 is never -0 in round-to-nearest,
                         * so a + 0 = a bit for bit) */
                const int e = end - HDPG_LANES;
                for (int q = 0; q < HDPG_NV; q++) {
                    const HDPG_FN(vec_t) xv = HDPG_FN(load)(xpad + q * HDPG_VW);
                    for (int j = 0; j < mb; j++)
                        acc[j][q] += xv * HDPG_FN(load)(cb[j] + e + q * HDPG_VW);
                }
            }
            for (int j = 0; j < mb; j++)
                mu[(size_t)t * m + j0 + j] = HDPG_FN(lanes_total)(acc[j]);
        }
        if (c1 == full)
            break;
    }
}

/* mu[t, :] for the samples t0 <= t < t1 (at most HDPG_MEAN_ROWS). */
HDPG_TGT static void HDPG_FN(mean_rows)(float *restrict mu, const float *restrict X,
                                        const int64_t *restrict rows, const float *restrict Ct,
                                        int t0, int t1, int D, int m)
{
    for (int j0 = 0; j0 < m; j0 += HDPG_MB) {
        const int mb = m - j0 < HDPG_MB ? m - j0 : HDPG_MB;
#define HDPG_DOTS(b) HDPG_FN(dots_rows)(mu, X, rows, Ct, t0, t1, D, m, j0, b)
        switch (mb) {  /* a constant block width in each instance */
#if HDPG_MB > 6
        case 8: HDPG_DOTS(8); break;
        case 7: HDPG_DOTS(7); break;
#endif
#if HDPG_MB > 3
        case 6: HDPG_DOTS(6); break;
        case 5: HDPG_DOTS(5); break;
        case 4: HDPG_DOTS(4); break;
#endif
        case 3: HDPG_DOTS(3); break;
        case 2: HDPG_DOTS(2); break;
        default: HDPG_DOTS(1); break;
        }
#undef HDPG_DOTS
    }
}

/* The samples k0..k1-1 of gradT[j0 + j, d0:d1] = scale * sum_k G[k, j0 + j]
 * X[row k, d0:d1] for j < mb, in order of k: from 0 when `first`, else from
 * the partial sums gradT holds; times scale when `last`, else the partial
 * sums. (A float partial sum stored and loaded again is the same float, so
 * the bits do not depend on how the samples are cut.) d0 is a multiple of
 * HDPG_LANES. */
HDPG_TGT HDPG_INLINE void HDPG_FN(grad_block)(float *restrict gradT, const float *restrict X,
                                              const int *restrict row, const float *restrict G,
                                              const float (*restrict xtail)[HDPG_LANES],
                                              float scale, int k0, int k1, int first, int last,
                                              int D, int m, int j0, const int mb, int d0, int d1)
{
    int d = d0;
    for (; d + HDPG_LANES <= d1; d += HDPG_LANES) {
        HDPG_FN(vec_t) acc[HDPG_GB][HDPG_NV];
        for (int j = 0; j < mb; j++)
            for (int q = 0; q < HDPG_NV; q++)
                acc[j][q] = first ? (HDPG_FN(vec_t)){0}
                                  : HDPG_FN(load)(gradT + (size_t)(j0 + j) * D + d + q * HDPG_VW);
        for (int k = k0; k < k1; k++) {
            const float *restrict x = X + (size_t)row[k] * D + d;
            const float *restrict g = G + (size_t)k * m + j0;
            __builtin_prefetch(x + 4 * HDPG_LANES);  /* this row, 4 slices on */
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
                const HDPG_FN(vec_t) v = last ? acc[j][q] * scale : acc[j][q];
                memcpy(gradT + (size_t)(j0 + j) * D + d + q * HDPG_VW, &v, sizeof v);
            }
    }
    if (d < d1) {  /* the last, partial block: w < 16 columns, from xtail */
        const int w = d1 - d;
        HDPG_FN(vec_t) acc[HDPG_GB][HDPG_NV];
        for (int j = 0; j < mb; j++) {
            float a[HDPG_LANES] = {0};
            if (!first)
                memcpy(a, gradT + (size_t)(j0 + j) * D + d, (size_t)w * sizeof *a);
            for (int q = 0; q < HDPG_NV; q++)
                acc[j][q] = HDPG_FN(load)(a + q * HDPG_VW);
        }
        for (int k = k0; k < k1; k++) {
            const float *restrict g = G + (size_t)k * m + j0;
            HDPG_FN(vec_t) xv[HDPG_NV];
            for (int q = 0; q < HDPG_NV; q++)
                xv[q] = HDPG_FN(load)(xtail[k - k0] + q * HDPG_VW);
            for (int j = 0; j < mb; j++) {
                const float gj = g[j];
                for (int q = 0; q < HDPG_NV; q++)
                    acc[j][q] += gj * xv[q];
            }
        }
        for (int j = 0; j < mb; j++) {  /* lanes l < w: the sums of the scalar loop */
            float a[HDPG_LANES];
            for (int q = 0; q < HDPG_NV; q++) {
                const HDPG_FN(vec_t) v = last ? acc[j][q] * scale : acc[j][q];
                memcpy(a + q * HDPG_VW, &v, sizeof v);
            }
            memcpy(gradT + (size_t)(j0 + j) * D + d, a, (size_t)w * sizeof *a);
        }
    }
}

/* gradT[:, d0:d1] = scale * X[row]^T G over the Ta samples, in order. */
/* (init: from 0, else adding to the partial sums in gradT; fin: times scale,
 * else left as partial sums.) */
HDPG_TGT static void HDPG_FN(xt_g)(float *restrict gradT, const float *restrict X,
                                   const int *restrict row, const float *restrict G,
                                   float scale, int Ta, int D, int m, int d0, int d1,
                                   int init, int fin)
{
    /* HDPG_GRAD_ROWS samples at a time, so that their slices of X stay in
     * cache while every gradient block walks them. */
    for (int k0 = 0;; k0 += HDPG_GRAD_ROWS) {
        const int k1 = Ta - k0 < HDPG_GRAD_ROWS ? Ta : k0 + HDPG_GRAD_ROWS;
        const int first = init && k0 == 0, last = fin && k1 == Ta;
        /* The samples' columns of the last, partial block (d1 - d0 not a
         * multiple of 16), zero-padded to 16, written here so that no load
         * waits on the pieces just stored. */
        float xtail[HDPG_GRAD_ROWS][HDPG_LANES] __attribute__((aligned(64)));
        const int dt = d0 + (d1 - d0) / HDPG_LANES * HDPG_LANES;
        if (dt < d1)
            for (int k = k0; k < k1; k++) {
                memset(xtail[k - k0], 0, sizeof xtail[k - k0]);
                memcpy(xtail[k - k0], X + (size_t)row[k] * D + dt, (size_t)(d1 - dt) * sizeof *X);
            }
        for (int j0 = 0; j0 < m; j0 += HDPG_GB) {
            const int mb = m - j0 < HDPG_GB ? m - j0 : HDPG_GB;
#define HDPG_GRAD(b) HDPG_FN(grad_block)(gradT, X, row, G, (const float (*)[HDPG_LANES])xtail, \
                                         scale, k0, k1, first, last, D, m, j0, b, d0, d1)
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
#if HDPG_GB > 2
            case 3: HDPG_GRAD(3); break;
#endif
            case 2: HDPG_GRAD(2); break;
            default: HDPG_GRAD(1); break;
            }
#undef HDPG_GRAD
        }
        if (k1 == Ta)
            break;
    }
}

#undef HDPG_NV
