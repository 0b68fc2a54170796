/*
 * actor.c -- the linear Gaussian actor: mean mu = X.C and the clipped policy
 * loss with its analytic gradient (docs/algorithm.md, "The actor and its gradient").
 *
 * C is held as Ct (m x D): row j is the model hypervector C_j, so every
 * product with it is a contiguous dot product over D.
 */
#include <math.h>
#include <string.h>
#include "hdpg_internal.h"

#define HDPG_HALF_LOG_2PI 0.91893853320467274178

/* Row of sample t: rows[t] when given, else t. */
static inline size_t row_of(const int64_t *rows, int t)
{
    return rows ? (size_t)rows[t] : (size_t)t;
}

/* Register blocking. Both passes over a minibatch's rows work on up to
 * HDPG_MB columns of C at once, so a row of X is read once for all of them
 * (pass 1) and a slice of the gradient stays in registers for all the
 * samples (pass 2). The block width is a compile-time constant in each
 * instance (the switches in actor_lanes.h), so the compiler keeps the
 * accumulators in registers; it is sized per path to its register file
 * (see actor_lanes.h for the layout). Every sum keeps the order of the
 * one-column loops it replaces: the lanes of hdpg_dot (pass 1) and samples in
 * order (pass 2), so the results are the same bits on every path and for
 * every block width. */
/* Samples per pass of the gradient over D (their rows of X: 32 x 6 KB at
 * D = 1500, in L2), and per block of the one-thread actor_grad. */
#define HDPG_GRAD_ROWS 32
/* Samples per pass of the mean over a chunk of C, and the chunk (columns):
 * 6 x 512 floats of C, 12 KB, stay in L1. Neither changes a sum (a sample's
 * lanes are stored and reloaded exactly between chunks), only the stack the
 * pass takes: a board's build may set them smaller (make m4-learn does). */
#ifndef HDPG_MEAN_ROWS
#define HDPG_MEAN_ROWS 32
#endif
#ifndef HDPG_MEAN_CHUNK
#define HDPG_MEAN_CHUNK 512
#endif
#define HDPG_VW 4   /* default: SSE2 (x86-64), NEON (aarch64), scalar pairs elsewhere */
#define HDPG_MB 3
#define HDPG_GB 2
#define HDPG_FN(x) x##_default
#define HDPG_TGT
#include "actor_lanes.h"
#undef HDPG_VW
#undef HDPG_MB
#undef HDPG_GB
#undef HDPG_FN
#undef HDPG_TGT
#if HDPG_X86_PATHS
#define HDPG_VW 8   /* AVX2: 16 ymm */
#define HDPG_MB 6
#define HDPG_GB 6
#define HDPG_FN(x) x##_avx2
#define HDPG_TGT HDPG_TARGET_AVX2
#include "actor_lanes.h"
#undef HDPG_VW
#undef HDPG_MB
#undef HDPG_GB
#undef HDPG_FN
#undef HDPG_TGT
#define HDPG_VW 16  /* AVX-512: 32 zmm */
#define HDPG_MB 8
#define HDPG_GB 8
#define HDPG_FN(x) x##_avx512
#define HDPG_TGT HDPG_TARGET_AVX512
#include "actor_lanes.h"
#undef HDPG_VW
#undef HDPG_MB
#undef HDPG_GB
#undef HDPG_FN
#undef HDPG_TGT
#endif

/* mu[t, j] = X[row t] . Ct_j for the T samples (T x m), HDPG_MEAN_ROWS
 * samples per task. */
static void minibatch_mean(float *restrict mu, const float *restrict X,
                           const int64_t *restrict rows, const float *restrict Ct,
                           int T, int D, int m)
{
    const int blocks = (T + HDPG_MEAN_ROWS - 1) / HDPG_MEAN_ROWS;
    HDPG_FOR_SAMPLES(blocks, 2, {
        const int t0 = i * HDPG_MEAN_ROWS;
        const int t1 = T - t0 < HDPG_MEAN_ROWS ? T : t0 + HDPG_MEAN_ROWS;
        HDPG_RUN(mean_rows, (mu, X, rows, Ct, t0, t1, D, m));
    });
}

hdpg_status hdpg_actor_mean_f32(float *mu, const float *X, const float *Ct,
                                int N, int D, int m)
{
    HDPG_CHECK(mu && X && Ct, HDPG_ERR_NULL);
    HDPG_CHECK(N > 0 && D > 0 && m > 0, HDPG_ERR_SIZE);
    minibatch_mean(mu, X, NULL, Ct, N, D, m);
    return HDPG_OK;
}

/* gradT[:, d0:d1] = scale * X[row]^T G over the Ta samples, in order (init,
 * fin: see xt_g in actor_lanes.h). */
static void accumulate_xt_g(float *restrict gradT, const float *restrict X,
                            const int *restrict row, const float *restrict G,
                            float scale, int Ta, int D, int m, int d0, int d1,
                            int init, int fin)
{
    HDPG_RUN(xt_g, (gradT, X, row, G, scale, Ta, D, m, d0, d1, init, fin));
}

/* The per-sample part of the gradient for samples t0..t1-1, whose mu rows G
 * holds: logp, ratio, clipped objective (into *total, gls: sums in sample
 * order), and each active sample's G row, compacted to row *Ta of G with its
 * row of X in active_row. Serial: O(m) per sample. */
static void sample_terms(float *restrict G, int *restrict active_row, int *Ta,
                         double *total, double *restrict gls, float *logp_new,
                         const float *restrict actions, const float *restrict logp_old,
                         const float *restrict adv, const float *restrict sigma,
                         const int64_t *restrict rows, double log_sigma_sum, float clip_eps,
                         int want_gls, int t0, int t1, int m, hdpg_fn1 exp_fn)
{
    const double lo = 1.0 - clip_eps, hi = 1.0 + clip_eps;
    for (int t = t0; t < t1; t++) {
        const size_t r = row_of(rows, t);
        float *g = G + (size_t)t * m;
        const float *a = actions + r * m;
        double quad = 0.0;
        for (int j = 0; j < m; j++) {
            const double z = ((double)a[j] - g[j]) / sigma[j];
            quad += z * z;
        }
        const double logp = -0.5 * quad - log_sigma_sum - m * HDPG_HALF_LOG_2PI;
        if (logp_new)
            logp_new[t] = (float)logp;
        const double ratio = exp_fn(logp - (double)logp_old[r]);
        const double A = adv[r];
        const double rc = ratio < lo ? lo : (ratio > hi ? hi : ratio);
        *total += ratio * A < rc * A ? ratio * A : rc * A;
        const int active = !((A > 0.0 && ratio > hi) || (A < 0.0 && ratio < lo));
        const double w = active ? A * ratio : 0.0;
        for (int j = 0; j < m; j++) {
            const double sj = sigma[j];
            const double diff = (double)a[j] - g[j];
            if (want_gls) {
                const double term = w * (diff * diff / (sj * sj) - 1.0);
                gls[j] += term;
            }
            g[j] = (float)(w * diff / (sj * sj));
        }
        if (active) {  /* a clipped sample's G row is zero: it adds nothing */
            float *dst = G + (size_t)*Ta * m;
            for (int j = 0; j < m; j++)
                dst[j] = g[j];
            active_row[(*Ta)++] = (int)r;
        }
    }
}

/* G (T x m floats), then the T indices of the active samples' rows (ints). */
int hdpg_actor_grad_scratch_f32(int N, int m)
{
    return N * (m + 1);
}

hdpg_status hdpg_actor_grad_f32(float *gradT, double *loss, float *logp_new,
                                float *grad_log_sigma, float *scratch,
                                const float *X, const float *actions,
                                const float *logp_old, const float *adv,
                                const float *Ct, const float *sigma,
                                const int64_t *rows, int count,
                                float clip_eps, int N, int D, int m)
{
    HDPG_CHECK(X, HDPG_ERR_NULL);
    return hdpg_actor_grad_ex(gradT, loss, logp_new, grad_log_sigma, scratch, NULL, X, NULL,
                              actions, logp_old, adv, Ct, sigma, rows, count, clip_eps, exp,
                              log, N, D, m);
}

hdpg_status hdpg_actor_grad_ex(float *gradT, double *loss, float *logp_new,
                               float *grad_log_sigma, float *scratch, float *enc,
                               const float *X, const hdpg_row_encoder *enc_rows,
                               const float *actions,
                               const float *logp_old, const float *adv,
                               const float *Ct, const float *sigma,
                               const int64_t *rows, int count, float clip_eps,
                               hdpg_fn1 exp_fn, hdpg_fn1 log_fn,
                               int N, int D, int m)
{
    HDPG_CHECK(gradT && loss && scratch && actions && logp_old && adv && Ct && sigma &&
               exp_fn && log_fn && (X || (enc_rows && enc)), HDPG_ERR_NULL);
    HDPG_CHECK(N > 0 && D > 0 && m > 0 && m <= HDPG_MAX_ACT, HDPG_ERR_SIZE);
    HDPG_CHECK(X || enc_rows->D == D, HDPG_ERR_SIZE);
    HDPG_CHECK(clip_eps >= 0.0f && isfinite(clip_eps), HDPG_ERR_VALUE);
    const int T = rows ? count : N;  /* samples in the sums */
    HDPG_CHECK(T > 0, HDPG_ERR_SIZE);
    if (rows)
        for (int t = 0; t < T; t++)
            HDPG_CHECK(rows[t] >= 0 && rows[t] < N, HDPG_ERR_VALUE);
    double log_sigma_sum = 0.0;
    for (int j = 0; j < m; j++) {
        HDPG_CHECK(sigma[j] > 0.0f && isfinite(sigma[j]), HDPG_ERR_VALUE);
        log_sigma_sum += log_fn((double)sigma[j]);
    }

    float *G = scratch;  /* T x m: mu, then G in place, then compacted */
    int *active_row = (int *)(scratch + (size_t)T * m);
    double total = 0.0;
    double gls[HDPG_MAX_ACT] = {0};  /* grad_log_sigma accumulators */
    int Ta = 0;                       /* active samples so far */
    const float scale = -1.0f / (float)T;
#ifdef _OPENMP
    const int serial = !X || omp_get_max_threads() == 1 || T * (size_t)D < 32768;
#else
    const int serial = 1;
#endif
    if (!X) {
        /* Re-encoded: the one-thread path below with blocks of one sample, its
         * row of X encoded into enc (float32: its cos and sin, 2 D floats;
         * int16: its cos, D floats) just before it is read (twice: its mean,
         * then its part of the gradient). */
        const int zero = 0;
        memset(gradT, 0, sizeof(float) * (size_t)m * D);
        for (int t = 0; t < T; t++) {
            const size_t r = row_of(rows, t);
            hdpg_row_encode(enc_rows, enc, enc_rows->S_q ? NULL : enc + D, r);
            HDPG_RUN(mean_rows, (G + (size_t)t * m, enc, NULL, Ct, 0, 1, D, m));
            const int Ta0 = Ta;
            sample_terms(G, active_row, &Ta, &total, gls, logp_new, actions, logp_old, adv,
                         sigma, rows, log_sigma_sum, clip_eps, grad_log_sigma != NULL, t, t + 1,
                         m, exp_fn);
            if (Ta > Ta0)
                accumulate_xt_g(gradT, enc, &zero, G + (size_t)Ta0 * m, scale, 1, D, m, 0, D,
                                0, 0);
        }
        for (size_t i = 0; i < (size_t)m * D; i++)
            gradT[i] *= scale;
    } else if (serial) {
        /* One thread: both passes per block of HDPG_GRAD_ROWS samples, so the
         * block's rows of X are read from memory once (pass 2 finds them in
         * L2). gradT holds the partial sums (from 0, times scale at the end):
         * the same sums in the same order as the two whole passes below. */
        memset(gradT, 0, sizeof(float) * (size_t)m * D);
        for (int t0 = 0; t0 < T; t0 += HDPG_GRAD_ROWS) {
            const int t1 = T - t0 < HDPG_GRAD_ROWS ? T : t0 + HDPG_GRAD_ROWS;
            for (int b = t0; b < t1; b += HDPG_MEAN_ROWS) {
                const int b1 = t1 - b < HDPG_MEAN_ROWS ? t1 : b + HDPG_MEAN_ROWS;
                HDPG_RUN(mean_rows, (G, X, rows, Ct, b, b1, D, m));
            }
            const int Ta0 = Ta;
            sample_terms(G, active_row, &Ta, &total, gls, logp_new, actions, logp_old, adv,
                         sigma, rows, log_sigma_sum, clip_eps, grad_log_sigma != NULL, t0, t1, m,
                         exp_fn);
            if (Ta > Ta0)
                accumulate_xt_g(gradT, X, active_row + Ta0, G + (size_t)Ta0 * m, scale, Ta - Ta0,
                                D, m, 0, D, 0, 0);
        }
        for (size_t i = 0; i < (size_t)m * D; i++)
            gradT[i] *= scale;
    } else {
        minibatch_mean(G, X, rows, Ct, T, D, m);
        sample_terms(G, active_row, &Ta, &total, gls, logp_new, actions, logp_old, adv, sigma,
                     rows, log_sigma_sum, clip_eps, grad_log_sigma != NULL, 0, T, m, exp_fn);
    }
    *loss = -total / T;
    if (grad_log_sigma)
        for (int j = 0; j < m; j++)
            grad_log_sigma[j] = (float)(-gls[j] / T);
    if (serial)
        return HDPG_OK;
    #pragma omp parallel
    {
#ifdef _OPENMP
        const int nt = omp_get_num_threads(), tid = omp_get_thread_num();
#else
        const int nt = 1, tid = 0;
#endif
        /* Split D into per-thread column ranges, whole gradient blocks. */
        const int per = ((D + nt - 1) / nt + HDPG_LANES - 1) / HDPG_LANES * HDPG_LANES;
        const int d0 = tid * per < D ? tid * per : D;
        const int d1 = d0 + per < D ? d0 + per : D;
        if (d0 < d1)
            accumulate_xt_g(gradT, X, active_row, G, scale, Ta, D, m, d0, d1, 1, 1);
    }
    return HDPG_OK;
}
