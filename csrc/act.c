/*
 * act.c -- the fused per-step path: normalise -> project -> cos/sin ->
 * actor mean and critic value, one call per env step (or per K vector envs).
 * The model runtime (model.c) streams the same helpers over D and gives the
 * same bits (see hdpg_dot_lanes in hdpg_internal.h).
 */
#include <math.h>
#include "hdpg_internal.h"

/* One observation: s, cos_P, sin_P, mu (m) and V of obs (n). */
HDPG_INLINE void act_one_body(float *restrict mu, float *restrict V, float *restrict s,
                              float *restrict c, float *restrict sn, const double *restrict obs,
                              const float *restrict obs_mean, const float *restrict obs_inv_std,
                              float obs_clip, const float *restrict H, const float *restrict B,
                              const float *restrict Ct, const float *restrict M_re,
                              const float *restrict M_im, int n, int D, int m)
{
    hdpg_normalize_row(s, obs, obs_mean, obs_inv_std, obs_clip, n);
    hdpg_encode_row(c, sn, s, H, B, n, D);
    for (int j = 0; j < m; j++)
        mu[j] = hdpg_dot(c, Ct + (size_t)j * D, D);
    *V = hdpg_dot2(c, M_re, sn, M_im, D) * (1.0f / (float)D);
}
HDPG_PATHS(act_one, (float *restrict mu, float *restrict V, float *restrict s,
                     float *restrict c, float *restrict sn, const double *restrict obs,
                     const float *restrict obs_mean, const float *restrict obs_inv_std,
                     float obs_clip, const float *restrict H, const float *restrict B,
                     const float *restrict Ct, const float *restrict M_re,
                     const float *restrict M_im, int n, int D, int m),
           (mu, V, s, c, sn, obs, obs_mean, obs_inv_std, obs_clip, H, B, Ct, M_re, M_im, n, D, m))

hdpg_status hdpg_act_f32(float *mu, float *V, float *s, float *cos_P,
                         float *sin_P, const double *obs,
                         const float *obs_mean, const float *obs_inv_std,
                         float obs_clip, const float *H, const float *B,
                         const float *Ct, const float *M_re,
                         const float *M_im, int K, int n, int D, int m)
{
    HDPG_CHECK(mu && V && s && cos_P && sin_P && obs && obs_mean && obs_inv_std &&
               H && B && Ct && M_re && M_im, HDPG_ERR_NULL);
    HDPG_CHECK(K > 0 && n > 0 && D > 0 && m > 0, HDPG_ERR_SIZE);
    HDPG_CHECK(obs_clip > 0.0f, HDPG_ERR_VALUE);
    for (size_t i = 0; i < (size_t)K * n; i++)
        HDPG_CHECK(isfinite(obs[i]), HDPG_ERR_NONFINITE);
    for (int i = 0; i < K; i++)
        HDPG_RUN(act_one, (mu + (size_t)i * m, V + i, s + (size_t)i * n, cos_P + (size_t)i * D,
                           sin_P + (size_t)i * D, obs + (size_t)i * n, obs_mean, obs_inv_std,
                           obs_clip, H, B, Ct, M_re, M_im, n, D, m));
    return HDPG_OK;
}
