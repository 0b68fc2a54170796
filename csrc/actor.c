/*
 * actor.c -- the linear Gaussian actor: mean mu = X.C and the clipped policy
 * loss with its analytic gradient (SPEC.md, "Actor update").
 *
 * C is held as Ct (m x D): row j is the model hypervector C_j, so every
 * product with it is a contiguous dot product over D.
 */
#include <math.h>
#include "hdpg_internal.h"

#define HDPG_HALF_LOG_2PI 0.91893853320467274178

HDPG_HOT
hdpg_status hdpg_actor_mean_f32(float *mu, const float *X, const float *Ct,
                                int N, int D, int m)
{
    HDPG_CHECK(mu && X && Ct, HDPG_ERR_NULL);
    HDPG_CHECK(N > 0 && D > 0 && m > 0, HDPG_ERR_SIZE);
    HDPG_FOR_SAMPLES(N, 16,
        for (int j = 0; j < m; j++)
            mu[(size_t)i * m + j] = hdpg_dot(X + (size_t)i * D, Ct + (size_t)j * D, D));
    return HDPG_OK;
}

int hdpg_actor_grad_scratch_f32(int N, int m)
{
    return N * m;
}

/* Row of sample t: rows[t] when given, else t. */
static inline size_t row_of(const int64_t *rows, int t)
{
    return rows ? (size_t)rows[t] : (size_t)t;
}

/* gradT[j, d0:d1] = scale * sum_t G[t, j] X[row t, d0:d1], t in order. */
HDPG_HOT
static void accumulate_xt_g(float *restrict gradT, const float *restrict X,
                            const int64_t *restrict rows, const float *restrict G,
                            float scale, int T, int D, int m, int d0, int d1)
{
    for (int j = 0; j < m; j++) {
        float *restrict g = gradT + (size_t)j * D;
        for (int d = d0; d < d1; d++)
            g[d] = 0.0f;
    }
    for (int i = 0; i < T; i++) {
        const float *restrict x = X + row_of(rows, i) * D;
        for (int j = 0; j < m; j++) {
            const float gij = G[(size_t)i * m + j];
            if (gij == 0.0f)
                continue;  /* clipped sample: contributes exactly zero */
            float *restrict g = gradT + (size_t)j * D;
            for (int d = d0; d < d1; d++)
                g[d] += gij * x[d];
        }
    }
    for (int j = 0; j < m; j++) {
        float *restrict g = gradT + (size_t)j * D;
        for (int d = d0; d < d1; d++)
            g[d] *= scale;
    }
}

hdpg_status hdpg_actor_grad_f32(float *gradT, double *loss, float *logp_new,
                                float *grad_log_sigma, float *scratch,
                                const float *X, const float *actions,
                                const float *logp_old, const float *adv,
                                const float *Ct, const float *sigma,
                                const int64_t *rows, int count,
                                float clip_eps, int N, int D, int m)
{
    HDPG_CHECK(gradT && loss && scratch && X && actions && logp_old && adv && Ct && sigma,
               HDPG_ERR_NULL);
    HDPG_CHECK(N > 0 && D > 0 && m > 0 && m <= HDPG_MAX_ACT, HDPG_ERR_SIZE);
    HDPG_CHECK(clip_eps >= 0.0f && isfinite(clip_eps), HDPG_ERR_VALUE);
    const int T = rows ? count : N;  /* samples in the sums */
    HDPG_CHECK(T > 0, HDPG_ERR_SIZE);
    if (rows)
        for (int t = 0; t < T; t++)
            HDPG_CHECK(rows[t] >= 0 && rows[t] < N, HDPG_ERR_VALUE);
    double log_sigma_sum = 0.0;
    for (int j = 0; j < m; j++) {
        HDPG_CHECK(sigma[j] > 0.0f && isfinite(sigma[j]), HDPG_ERR_VALUE);
        log_sigma_sum += log((double)sigma[j]);
    }

    float *G = scratch;  /* T x m: mu, then G in place */
    HDPG_FOR_SAMPLES(T, 16,
        for (int j = 0; j < m; j++)
            G[(size_t)i * m + j] = hdpg_dot(X + row_of(rows, i) * D, Ct + (size_t)j * D, D));

    /* Per sample: ratio, clipped objective, G. Serial: it is O(N m), and its
     * sums (loss, grad_log_sigma) then run in sample order. */
    const double lo = 1.0 - clip_eps, hi = 1.0 + clip_eps;
    double total = 0.0;
    double gls[HDPG_MAX_ACT] = {0};  /* grad_log_sigma accumulators */
    for (int t = 0; t < T; t++) {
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
        const double ratio = exp(logp - (double)logp_old[r]);
        const double A = adv[r];
        const double rc = ratio < lo ? lo : (ratio > hi ? hi : ratio);
        total += ratio * A < rc * A ? ratio * A : rc * A;
        const int active = !((A > 0.0 && ratio > hi) || (A < 0.0 && ratio < lo));
        const double w = active ? A * ratio : 0.0;
        for (int j = 0; j < m; j++) {
            const double sj = sigma[j];
            const double diff = (double)a[j] - g[j];
            if (grad_log_sigma) {
                const double term = w * (diff * diff / (sj * sj) - 1.0);
                gls[j] += term;
            }
            g[j] = (float)(w * diff / (sj * sj));
        }
    }
    *loss = -total / T;
    if (grad_log_sigma)
        for (int j = 0; j < m; j++)
            grad_log_sigma[j] = (float)(-gls[j] / T);

    const float scale = -1.0f / (float)T;
    if (T * (size_t)D < 32768) {  /* small: one thread, no region overhead */
        accumulate_xt_g(gradT, X, rows, G, scale, T, D, m, 0, D);
        return HDPG_OK;
    }
    #pragma omp parallel
    {
#ifdef _OPENMP
        const int nt = omp_get_num_threads(), tid = omp_get_thread_num();
#else
        const int nt = 1, tid = 0;
#endif
        /* Split D into per-thread column ranges, aligned to 16 floats. */
        const int per = ((D + nt - 1) / nt + 15) & ~15;
        const int d0 = tid * per < D ? tid * per : D;
        const int d1 = d0 + per < D ? d0 + per : D;
        if (d0 < d1)
            accumulate_xt_g(gradT, X, rows, G, scale, T, D, m, d0, d1);
    }
    return HDPG_OK;
}
