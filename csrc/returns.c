/*
 * returns.c -- the learner's float64 bookkeeping (hdpg_learn.h): GAE(lambda)
 * with the truncation bootstrap, and the running mean / variance that the
 * observation normaliser and the reward scaling keep. Plain loops in a fixed
 * order: every sum runs over samples left to right.
 */
#include <math.h>

#include "hdpg_learn.h"

hdpg_status hdpg_gae(double *returns, double *adv, const double *rewards, const float *values,
                     const uint8_t *terminated, const uint8_t *truncated,
                     const double *trunc_values, const double *last_values,
                     double gamma, double lam, int T, int K)
{
    if (!adv || !rewards || !values || !terminated || !truncated || !trunc_values ||
        !last_values)
        return HDPG_ERR_NULL;
    if (T < 1 || K < 1)
        return HDPG_ERR_SIZE;
    const double gl = gamma * lam;
    for (int k = 0; k < K; k++) {
        double a_next = 0.0;
        double v_next = last_values[k];
        for (int t = T - 1; t >= 0; t--) {
            const size_t i = (size_t)t * K + k;
            const double r = rewards[i], v = (double)values[i];
            if (terminated[i])
                a_next = r - v;
            else if (truncated[i])
                a_next = r + gamma * trunc_values[i] - v;
            else
                a_next = r + gamma * v_next - v + gl * a_next;
            adv[i] = a_next;
            v_next = v;
        }
    }
    if (returns)
        for (size_t i = 0; i < (size_t)T * K; i++)
            returns[i] = adv[i] + (double)values[i];
    return HDPG_OK;
}

/* Row i's column j, of float64 rows or (rows NULL) of float32 rows widened. */
#define ROW(i, j) (rows ? rows[(size_t)(i) * n + (j)] : (double)rows32[(size_t)(i) * n + (j)])

static hdpg_status stats_merge(double *mean, double *var, double *count, float *mean32,
                               float *inv_std32, const double *rows, const float *rows32,
                               double eps, int nb, int n)
{
    if (!mean || !var || !count || (nb > 0 && !rows && !rows32))
        return HDPG_ERR_NULL;
    if (n < 1 || nb < 0)
        return HDPG_ERR_SIZE;
    for (int j = 0; j < n && nb > 0; j++) {
        /* The batch's mean, then its variance about that mean (two passes). */
        double s = 0.0;
        for (int i = 0; i < nb; i++)
            s += ROW(i, j);
        const double b_mean = s / nb;
        double q = 0.0;
        for (int i = 0; i < nb; i++) {
            const double d = ROW(i, j) - b_mean;
            q += d * d;
        }
        const double b_var = q / nb;
        if (*count == 0.0) {
            mean[j] = b_mean;
            var[j] = b_var;
        } else {
            const double tot = *count + nb;
            const double delta = b_mean - mean[j];
            const double m2 = var[j] * *count + b_var * nb + delta * delta * *count * nb / tot;
            mean[j] = mean[j] + delta * nb / tot;
            var[j] = m2 / tot;
        }
    }
    if (nb > 0)
        *count = *count + nb;
    if (mean32 && inv_std32)
        for (int j = 0; j < n; j++) {
            mean32[j] = (float)mean[j];
            inv_std32[j] = (float)(1.0 / sqrt(var[j] + eps));
        }
    return HDPG_OK;
}
#undef ROW

hdpg_status hdpg_stats_merge(double *mean, double *var, double *count, float *mean32,
                             float *inv_std32, const double *rows, double eps, int nb, int n)
{
    return stats_merge(mean, var, count, mean32, inv_std32, rows, NULL, eps, nb, n);
}

hdpg_status hdpg_stats_merge_f32rows(double *mean, double *var, double *count, float *mean32,
                                     float *inv_std32, const float *rows, double eps, int nb,
                                     int n)
{
    return stats_merge(mean, var, count, mean32, inv_std32, NULL, rows, eps, nb, n);
}
