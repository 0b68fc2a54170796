/*
 * act.c -- the fused per-step path: normalise -> project -> cos/sin ->
 * actor mean and critic value, one call per env step (or per K vector envs).
 * The model runtime (model.c) streams the same helpers over D and gives the
 * same bits (see hdpg_dot_lanes in hdpg_internal.h).
 */
#include <math.h>
#include "hdpg_internal.h"

HDPG_HOT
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

    const float inv_D = 1.0f / (float)D;
    for (int i = 0; i < K; i++) {
        float *si = s + (size_t)i * n;
        float *c = cos_P + (size_t)i * D, *sn = sin_P + (size_t)i * D;
        hdpg_normalize_row(si, obs + (size_t)i * n, obs_mean, obs_inv_std, obs_clip, n);
        hdpg_encode_row(c, sn, si, H, B, n, D);
        for (int j = 0; j < m; j++)
            mu[(size_t)i * m + j] = hdpg_dot(c, Ct + (size_t)j * D, D);
        V[i] = hdpg_dot2(c, M_re, sn, M_im, D) * inv_D;
    }
    return HDPG_OK;
}
