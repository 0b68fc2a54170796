# Declarations of csrc/hdpg.h for Cython (float32 kernels and status codes).
from libc.stdint cimport int64_t

cdef extern from "hdpg.h" nogil:
    ctypedef enum hdpg_status:
        HDPG_OK
        HDPG_ERR_NULL
        HDPG_ERR_SIZE
        HDPG_ERR_VALUE
        HDPG_ERR_FORMAT
        HDPG_ERR_CHECKSUM
        HDPG_ERR_NONFINITE
    int HDPG_MAX_ACT

    const char *hdpg_status_str(hdpg_status status)
    int hdpg_has_openmp()
    int hdpg_get_num_threads()
    hdpg_status hdpg_set_num_threads(int n)

    int HDPG_SIMD_COUNT
    int hdpg_simd_supported(int path)
    int hdpg_simd_get()
    hdpg_status hdpg_simd_set(int path)
    const char *hdpg_simd_name(int path)

    hdpg_status hdpg_project_f32(float *P, const float *S, const float *H,
                                 const float *B, int N, int n, int D)
    hdpg_status hdpg_encode_f32(float *cos_P, float *sin_P, const float *S,
                                const float *H, const float *B, int N, int n, int D)
    hdpg_status hdpg_sincos_f32(float *c, float *s, const float *x, int len)
    hdpg_status hdpg_actor_mean_f32(float *mu, const float *X, const float *Ct,
                                    int N, int D, int m)
    hdpg_status hdpg_critic_value_f32(float *V, const float *cos_P, const float *sin_P,
                                      const float *M_re, const float *M_im, int N, int D)
    hdpg_status hdpg_critic_update_f32(float *M_re, float *M_im, const float *cos_P,
                                       const float *sin_P, const float *targets,
                                       const int64_t *rows, float beta, int N, int D,
                                       int count)
    int hdpg_actor_grad_scratch_f32(int N, int m)
    hdpg_status hdpg_actor_grad_f32(float *gradT, double *loss, float *logp_new,
                                    float *grad_log_sigma, float *scratch,
                                    const float *X, const float *actions,
                                    const float *logp_old, const float *adv,
                                    const float *Ct, const float *sigma,
                                    const int64_t *rows, int count,
                                    float clip_eps, int N, int D, int m)
    hdpg_status hdpg_act_f32(float *mu, float *V, float *s, float *cos_P, float *sin_P,
                             const double *obs, const float *obs_mean,
                             const float *obs_inv_std, float obs_clip,
                             const float *H, const float *B, const float *Ct,
                             const float *M_re, const float *M_im,
                             int K, int n, int D, int m)
