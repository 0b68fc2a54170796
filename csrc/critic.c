/*
 * critic.c -- HDC regression critic: V = real(Z . conj(M)) / D and the
 * sequential update of paper eq. 6 (docs/algorithm.md, "The critic (paper eq. 6)").
 */
#include "hdpg_internal.h"

/* Lanes of R dot2 products at once (rows c + r D, s + r D against M, r < R),
 * so each vector of M is loaded once for all of them (one row at a time took
 * 8 loads per 16 columns, 4 rows 5); each row's lanes get the very terms of
 * hdpg_dot2_lanes in the same order. (Software prefetch of the rows ahead,
 * 1 to 8 KB, made batch 250 and 3000 slower on Zen 3.) */
#define HDPG_VALUE_ROWS 4
HDPG_INLINE void dot2_rows_lanes(float (*restrict acc)[HDPG_LANES], const float *restrict c,
                                 const float *restrict s, const float *restrict M_re,
                                 const float *restrict M_im, int D, const int R)
{
    int d = 0;
    for (; d + HDPG_LANES <= D; d += HDPG_LANES) {
        for (int r = 0; r < R; r++)
            for (int l = 0; l < HDPG_LANES; l++)
                acc[r][l] += c[(size_t)r * D + d + l] * M_re[d + l] +
                             s[(size_t)r * D + d + l] * M_im[d + l];
    }
    for (int r = 0; r < R; r++)
        for (int l = 0, e = d; e < D; e++, l++)
            acc[r][l] += c[(size_t)r * D + e] * M_re[e] + s[(size_t)r * D + e] * M_im[e];
}

/* V of the R <= HDPG_VALUE_ROWS rows from c, s. */
HDPG_INLINE void value_rows_body(float *restrict v, const float *restrict c,
                                 const float *restrict s, const float *restrict M_re,
                                 const float *restrict M_im, float inv_D, int D, int R)
{
    float acc[HDPG_VALUE_ROWS][HDPG_LANES] = {{0}};
    switch (R) {  /* a constant row count in each instance */
    case 4: dot2_rows_lanes(acc, c, s, M_re, M_im, D, 4); break;
    case 3: dot2_rows_lanes(acc, c, s, M_re, M_im, D, 3); break;
    case 2: dot2_rows_lanes(acc, c, s, M_re, M_im, D, 2); break;
    default: dot2_rows_lanes(acc, c, s, M_re, M_im, D, 1); break;
    }
    for (int r = 0; r < R; r++)
        v[r] = hdpg_lanes_sum(acc[r]) * inv_D;
}
HDPG_PATHS(value_rows, (float *restrict v, const float *restrict c, const float *restrict s,
                        const float *restrict M_re, const float *restrict M_im, float inv_D,
                        int D, int R),
           (v, c, s, M_re, M_im, inv_D, D, R))

hdpg_status hdpg_critic_value_f32(float *V, const float *cos_P,
                                  const float *sin_P, const float *M_re,
                                  const float *M_im, int N, int D)
{
    HDPG_CHECK(V && cos_P && sin_P && M_re && M_im, HDPG_ERR_NULL);
    HDPG_CHECK(N > 0 && D > 0, HDPG_ERR_SIZE);
    const float inv_D = 1.0f / (float)D;
    const int blocks = (N + HDPG_VALUE_ROWS - 1) / HDPG_VALUE_ROWS;
    HDPG_FOR_SAMPLES(blocks, 16, {
        const int i0 = i * HDPG_VALUE_ROWS;
        const int R = N - i0 < HDPG_VALUE_ROWS ? N - i0 : HDPG_VALUE_ROWS;
        HDPG_RUN(value_rows, (V + i0, cos_P + (size_t)i0 * D, sin_P + (size_t)i0 * D,
                              M_re, M_im, inv_D, D, R));
    });
    return HDPG_OK;
}

/* M += step * (c, s), and return the dot of the updated M with the next
 * sample (cn, sn): one pass over D per sample instead of two. */
HDPG_INLINE float update_and_dot_next(float *restrict M_re, float *restrict M_im,
                                        const float *restrict c, const float *restrict s,
                                        float step,
                                        const float *restrict cn, const float *restrict sn,
                                        int D)
{
    float acc[HDPG_LANES] = {0};
    int d = 0;
    for (; d + HDPG_LANES <= D; d += HDPG_LANES)
        for (int l = 0; l < HDPG_LANES; l++) {
            const float re = M_re[d + l] + step * c[d + l];
            const float im = M_im[d + l] + step * s[d + l];
            M_re[d + l] = re;
            M_im[d + l] = im;
            acc[l] += cn[d + l] * re + sn[d + l] * im;
        }
    for (int l = 0; d < D; d++, l++) {
        const float re = M_re[d] + step * c[d];
        const float im = M_im[d] + step * s[d];
        M_re[d] = re;
        M_im[d] = im;
        acc[l] += cn[d] * re + sn[d] * im;
    }
    return hdpg_lanes_sum(acc);
}

/* Ask for row r of cos_P and sin_P (D floats each) to be brought into cache. */
HDPG_INLINE void prefetch_row(const float *cos_P, const float *sin_P, size_t r, int D)
{
    const char *c = (const char *)(cos_P + r * D), *s = (const char *)(sin_P + r * D);
    for (size_t off = 0; off < (size_t)D * sizeof(float); off += 64) {
        __builtin_prefetch(c + off);
        __builtin_prefetch(s + off);
    }
}

/* The serial loop of hdpg_critic_update_f32 (arguments checked). */
HDPG_INLINE void update_loop_body(float *restrict M_re, float *restrict M_im,
                                  const float *restrict cos_P, const float *restrict sin_P,
                                  const float *restrict targets, const int64_t *restrict rows,
                                  float beta, int D, int count)
{
    const float inv_D = 1.0f / (float)D;
    /* The dot with sample i is computed while applying the update of i-1;
     * hdpg_dot2 gives the very same sums for the first (same lanes, same order). */
    size_t r = rows ? (size_t)rows[0] : 0;
    float dot = hdpg_dot2(cos_P + r * D, M_re, sin_P + r * D, M_im, D);
    for (int i = 0; i < count; i++) {
        const float *c = cos_P + r * D, *s = sin_P + r * D;
        const float step = beta * (targets[r] - dot * inv_D);
        /* The last sample has no successor: dot with itself, discarded. */
        const int in = i + 1 < count ? i + 1 : i;
        const size_t next = rows ? (size_t)rows[in] : (size_t)in;
        if (i + 2 < count) /* a shuffled order defeats the hardware prefetcher */
            prefetch_row(cos_P, sin_P, rows ? (size_t)rows[i + 2] : (size_t)(i + 2), D);
        dot = update_and_dot_next(M_re, M_im, c, s, step, cos_P + next * D, sin_P + next * D, D);
        r = next;
    }
}
HDPG_PATHS(update_loop, (float *restrict M_re, float *restrict M_im,
                         const float *restrict cos_P, const float *restrict sin_P,
                         const float *restrict targets, const int64_t *restrict rows,
                         float beta, int D, int count),
           (M_re, M_im, cos_P, sin_P, targets, rows, beta, D, count))

/* The visiting order of an update: rows[0..count) (each in [0, N)), or all N
 * rows when rows is NULL (count is then set to N). */
static hdpg_status check_rows(const int64_t *rows, int *count, int N)
{
    if (!rows)
        *count = N;
    HDPG_CHECK(*count > 0, HDPG_ERR_SIZE);
    if (rows)
        for (int i = 0; i < *count; i++)
            HDPG_CHECK(rows[i] >= 0 && rows[i] < N, HDPG_ERR_VALUE);
    return HDPG_OK;
}

hdpg_status hdpg_critic_update_f32(float *M_re, float *M_im,
                                   const float *cos_P, const float *sin_P,
                                   const float *targets, const int64_t *rows,
                                   float beta, int N, int D, int count)
{
    HDPG_CHECK(M_re && M_im && cos_P && sin_P && targets, HDPG_ERR_NULL);
    HDPG_CHECK(N > 0 && D > 0, HDPG_ERR_SIZE);
    const hdpg_status rs = check_rows(rows, &count, N);
    if (rs != HDPG_OK)
        return rs;
    HDPG_RUN(update_loop, (M_re, M_im, cos_P, sin_P, targets, rows, beta, D, count));
    return HDPG_OK;
}

/* ---- re-encoding twins: each row's (cos P, sin P) computed where it is read ---- */

/* One sample of eq. 6 on its row (c, s): the dot, then the update, as the
 * batch loop above computes them (hdpg_dot2 gives update_and_dot_next's sums). */
HDPG_INLINE void update_row_body(float *restrict M_re, float *restrict M_im,
                                 const float *restrict c, const float *restrict s,
                                 float target, float beta, int D)
{
    const float inv_D = 1.0f / (float)D;
    const float step = beta * (target - hdpg_dot2(c, M_re, s, M_im, D) * inv_D);
    for (int d = 0; d < D; d++) {
        M_re[d] = M_re[d] + step * c[d];
        M_im[d] = M_im[d] + step * s[d];
    }
}
HDPG_PATHS(update_row, (float *restrict M_re, float *restrict M_im, const float *restrict c,
                        const float *restrict s, float target, float beta, int D),
           (M_re, M_im, c, s, target, beta, D))

hdpg_status hdpg_critic_update_enc_f32(float *M_re, float *M_im, float *enc, const float *S,
                                       const float *H, const float *B, const float *targets,
                                       const int64_t *rows, float beta, int N, int n, int D,
                                       int count)
{
    HDPG_CHECK(M_re && M_im && enc && S && H && B && targets, HDPG_ERR_NULL);
    HDPG_CHECK(N > 0 && n > 0 && D > 0, HDPG_ERR_SIZE);
    const hdpg_status rs = check_rows(rows, &count, N);
    if (rs != HDPG_OK)
        return rs;
    for (int i = 0; i < count; i++) {
        const size_t r = rows ? (size_t)rows[i] : (size_t)i;
        hdpg_encode_row(enc, enc + D, S + r * n, H, B, n, D);
        HDPG_RUN(update_row, (M_re, M_im, enc, enc + D, targets[r], beta, D));
    }
    return HDPG_OK;
}

hdpg_status hdpg_critic_value_enc_f32(float *V, float *enc, const float *S, const float *H,
                                      const float *B, const float *M_re, const float *M_im,
                                      int N, int n, int D)
{
    HDPG_CHECK(V && enc && S && H && B && M_re && M_im, HDPG_ERR_NULL);
    HDPG_CHECK(N > 0 && n > 0 && D > 0, HDPG_ERR_SIZE);
    const float inv_D = 1.0f / (float)D;
    for (int i = 0; i < N; i++) {
        hdpg_encode_row(enc, enc + D, S + (size_t)i * n, H, B, n, D);
        HDPG_RUN(value_rows, (V + i, enc, enc + D, M_re, M_im, inv_D, D, 1));
    }
    return HDPG_OK;
}
