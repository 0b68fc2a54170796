/*
 * act.c -- the fused per-step path: normalise -> project -> cos/sin ->
 * actor mean and critic value, one call per env step (or per K vector envs).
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
        HDPG_CHECK(isfinite(obs[i]), HDPG_ERR_VALUE);

    const float inv_D = 1.0f / (float)D;
    for (int i = 0; i < K; i++) {
        float *si = s + (size_t)i * n;
        float *c = cos_P + (size_t)i * D, *sn = sin_P + (size_t)i * D;
        for (int k = 0; k < n; k++) {
            const float z = ((float)obs[(size_t)i * n + k] - obs_mean[k]) * obs_inv_std[k];
            si[k] = z < -obs_clip ? -obs_clip : (z > obs_clip ? obs_clip : z);
        }
        hdpg_encode_row(c, sn, si, H, B, n, D);
        for (int j = 0; j < m; j++)
            mu[(size_t)i * m + j] = hdpg_dot(c, Ct + (size_t)j * D, D);
        V[i] = hdpg_dot2(c, M_re, sn, M_im, D) * inv_D;
    }
    return HDPG_OK;
}
