# Declarations of csrc/hdpg_q15.h for Cython (int16 fixed-point kernels); the
# status codes come from chdpg.pxd (hdpg.h).
from libc.stdint cimport int8_t, int16_t, uint16_t, int32_t, uint32_t, int64_t

from hdpg.chdpg cimport hdpg_status

cdef extern from "hdpg_q15.h" nogil:
    int HDPG_Q15_LUT_SIZE
    int HDPG_Q15_BLOCK
    int HDPG_Q15_OUT_FRAC
    int HDPG_Q15_WFRAC_MIN
    int HDPG_Q15_SIMD_NONE
    int HDPG_Q15_SIMD_AVX2
    const int16_t hdpg_q15_cos_table[]

    ctypedef struct hdpg_q15_model:
        int n, D, m
        int s_frac, h_frac, m_frac
        const int8_t *c_frac
        double obs_clip
        const double *obs_mean
        const double *obs_inv_std
        const int16_t *H
        const uint16_t *B
        const int16_t *Ct
        const int16_t *M_re
        const int16_t *M_im
        uint32_t gen_seed
        int gen_mult

    int HDPG_Q15_GEN_MULT_MAX

    int hdpg_q15_simd_level()
    hdpg_status hdpg_gen_projection_q15(int16_t *H_q, uint16_t *B_q, uint32_t seed, int mult,
                                        int n, int D)
    hdpg_status hdpg_q15_model_check(const hdpg_q15_model *model)
    hdpg_status hdpg_quantize_obs_q15(int16_t *s_q, const double *obs, const double *obs_mean,
                                      const double *obs_inv_std, double obs_clip, int s_frac,
                                      int N, int n)
    hdpg_status hdpg_project_q15(uint32_t *theta, const int16_t *S_q, const int16_t *H_q,
                                 const uint16_t *B_q, int phase_shift, int N, int n, int D)
    hdpg_status hdpg_project_q15_ref(uint32_t *theta, const int16_t *S_q, const int16_t *H_q,
                                     const uint16_t *B_q, int phase_shift, int N, int n, int D)
    hdpg_status hdpg_sincos_q15(int16_t *c, int16_t *s, const uint32_t *theta, int len)
    hdpg_status hdpg_sincos_q15_ref(int16_t *c, int16_t *s, const uint32_t *theta, int len)
    hdpg_status hdpg_encode_q15(int16_t *cos_q, int16_t *sin_q, const int16_t *S_q,
                                const int16_t *H_q, const uint16_t *B_q, int phase_shift,
                                int N, int n, int D)
    hdpg_status hdpg_encode_q15_ref(int16_t *cos_q, int16_t *sin_q, const int16_t *S_q,
                                    const int16_t *H_q, const uint16_t *B_q, int phase_shift,
                                    int N, int n, int D)
    hdpg_status hdpg_actor_mean_q15(int32_t *mu_q, const int16_t *X_q, const int16_t *Ct_q,
                                    const int8_t *c_frac, int N, int D, int m)
    hdpg_status hdpg_actor_mean_q15_ref(int32_t *mu_q, const int16_t *X_q, const int16_t *Ct_q,
                                        const int8_t *c_frac, int N, int D, int m)
    hdpg_status hdpg_critic_value_q15(int32_t *V_q, const int16_t *cos_q, const int16_t *sin_q,
                                      const int16_t *M_re_q, const int16_t *M_im_q, int m_frac,
                                      int N, int D)
    hdpg_status hdpg_critic_value_q15_ref(int32_t *V_q, const int16_t *cos_q,
                                          const int16_t *sin_q, const int16_t *M_re_q,
                                          const int16_t *M_im_q, int m_frac, int N, int D)
    hdpg_status hdpg_forward_q15(int32_t *mu_q, int32_t *V_q, int64_t *acc,
                                 const hdpg_q15_model *model, const int16_t *s_q)
    hdpg_status hdpg_forward_q15_ref(int32_t *mu_q, int32_t *V_q, int64_t *acc,
                                     const hdpg_q15_model *model, const int16_t *s_q)
    hdpg_status hdpg_act_q15(int32_t *mu_q, int32_t *V_q, int16_t *s_q, int64_t *acc,
                             const hdpg_q15_model *model, const double *obs, int K)
    hdpg_status hdpg_act_q15_ref(int32_t *mu_q, int32_t *V_q, int16_t *s_q, int64_t *acc,
                                 const hdpg_q15_model *model, const double *obs, int K)
    hdpg_status hdpg_act_encode_q15(int32_t *mu_q, int32_t *V_q, int16_t *s_q, int16_t *cos_q,
                                    int16_t *sin_q, int64_t *acc, const hdpg_q15_model *model,
                                    const double *obs, int K)
    int hdpg_act_q15_work_bytes(int n, int m)
    hdpg_status hdpg_critic_update_q15(int32_t *W_re, int32_t *W_im, const int16_t *cos_q,
                                       const int16_t *sin_q, const int32_t *R_q,
                                       const int64_t *rows, int32_t step_q, int w_frac,
                                       int N, int D, int count)
    hdpg_status hdpg_critic_update_q15_ref(int32_t *W_re, int32_t *W_im, const int16_t *cos_q,
                                           const int16_t *sin_q, const int32_t *R_q,
                                           const int64_t *rows, int32_t step_q, int w_frac,
                                           int N, int D, int count)
