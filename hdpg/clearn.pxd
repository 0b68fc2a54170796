# Declarations of csrc/hdpg_learn.h for Cython (the learner).
from libc.stdint cimport uint8_t, int32_t, int64_t, uint64_t

from hdpg.chdpg cimport hdpg_status

cdef extern from "hdpg_learn.h" nogil:
    ctypedef struct hdpg_rng:
        uint64_t key
        uint64_t counter

    uint64_t hdpg_rng_next(hdpg_rng *rng)
    hdpg_status hdpg_rng_permutation(int64_t *perm, hdpg_rng *rng, int N)
    double hdpg_rng_normal(hdpg_rng *rng)
    hdpg_status hdpg_stats_merge(double *mean, double *var, double *count, float *mean32,
                                 float *inv_std32, const double *rows, double eps, int nb, int n)
    hdpg_status hdpg_gae(double *returns, double *adv, const double *rewards,
                         const float *values, const uint8_t *terminated,
                         const uint8_t *truncated, const double *trunc_values,
                         const double *last_values, double gamma, double lam, int T, int K)

    int HDPG_LEARN_F32, HDPG_LEARN_Q15
    int HDPG_TARGET_GAE, HDPG_TARGET_MC
    int HDPG_OPT_ADAM, HDPG_OPT_SGD
    int HDPG_SIGMA_SCHEDULE, HDPG_SIGMA_LEARNED
    int HDPG_MATH_LIBM, HDPG_MATH_PORTABLE

    ctypedef struct hdpg_learn_config:
        int n, m, D, K, T_max
        int precision
        double gamma, gae_lambda
        int critic_target
        int norm_adv
        int reward_scale
        double reward_clip
        int normalize_obs
        int epochs, minibatch_size
        double clip_eps, lr, lr_sigma_power
        int lr_anneal, optimizer
        double adam_beta1, adam_beta2, adam_eps
        double target_kl
        int sigma_mode
        double sigma_init, sigma_min, sigma_half_life, log_sigma_lr
        int critic_epochs, critic_shuffle
        double critic_beta
        int reencode
        int math

    ctypedef struct hdpg_learn_state:
        float *Ct
        float *adam_m
        float *adam_v
        double *log_sigma
        float *sigma
        double *sigma_m
        double *sigma_v
        int64_t *steps
        float *M_re
        float *M_im
        int32_t *W_re
        int32_t *W_im
        double *obs_mean
        double *obs_var
        double *obs_count
        float *obs_mean32
        float *obs_inv_std32
        double *ret_running
        double *ret_stats
        hdpg_rng *rng

    ctypedef struct hdpg_batch:
        int T
        const float *cos_P
        const float *sin_P
        const float *actions
        const float *logp
        const float *values
        const double *rewards
        const uint8_t *terminated
        const uint8_t *truncated
        const double *trunc_values
        const double *last_values
        const double *raw_obs
        int merged_rows
        const float *S
        const float *H
        const float *B

    ctypedef struct hdpg_learn_stats:
        double loss, approx_kl, clip_frac, lr
        double explained_variance, explained_variance_fit, reward_std
        int epochs

    hdpg_status hdpg_learn_check(const hdpg_learn_config *cfg)
    size_t hdpg_learn_scratch_bytes(const hdpg_learn_config *cfg)
    hdpg_status hdpg_learn_begin_batch(hdpg_learn_state *st, const hdpg_learn_config *cfg,
                                       double steps)
    hdpg_status hdpg_learn_prepare(hdpg_learn_state *st, const hdpg_learn_config *cfg,
                                   const hdpg_batch *b, void *scratch, hdpg_learn_stats *out)
    hdpg_status hdpg_learn_actor(hdpg_learn_state *st, const hdpg_learn_config *cfg,
                                 const hdpg_batch *b, void *scratch, double progress,
                                 hdpg_learn_stats *out)
    hdpg_status hdpg_learn_critic(hdpg_learn_state *st, const hdpg_learn_config *cfg,
                                  const hdpg_batch *b, void *scratch)
    hdpg_status hdpg_learn_finish(hdpg_learn_state *st, const hdpg_learn_config *cfg,
                                  const hdpg_batch *b, void *scratch, hdpg_learn_stats *out)
