/*
 * hdpg_learn.h -- HDPG's update in C: one call learns from a full batch.
 *
 * The algorithm is docs/algorithm.md's; this is the one implementation that
 * `hdpg train`, HDPG.learn and a firmware's loop all run. Per batch:
 *
 *   1. the rewards trained on: raw, or divided by the running std of each
 *      env's discounted return and clipped (reward_scale, SB3's norm_reward);
 *   2. GAE(lambda) advantages with the truncation bootstrap, and the critic's
 *      targets (the lambda-return, or the Monte Carlo R_t), the advantages
 *      normalised per batch;
 *   3. the actor: `epochs` passes of minibatch Adam (or SGD) on the clipped
 *      loss (hdpg_actor_grad_f32), the rate lr (sigma/sigma0)^p annealed by
 *      the run's progress; a learned log sigma by its own Adam;
 *   4. the critic: `critic_epochs` passes of paper eq. 6, in float32 or in
 *      the int16 arithmetic of hdpg_critic_update_q15;
 *   5. the observation statistics take in the batch (Chan's merge).
 * and sigma's schedule for the next batch (hdpg_learn_begin_batch).
 *
 * Conventions are hdpg.h's: the caller owns every byte (the state arrays and
 * one scratch block of hdpg_learn_scratch_bytes(&cfg)), nothing allocates,
 * prints or exits, every call returns an hdpg_status. Randomness (the
 * minibatch and critic orders) is the explicit counter-based stream of
 * hdpg_rng (key, counter): the same bits on every platform. Steps 3 and 4
 * are independent given step 2, so a caller with threads may run
 * hdpg_learn_actor and hdpg_learn_critic at the same time; hdpg_learn_update
 * runs the four phases one after the other, with the same result.
 *
 * Rounding: float32 where the kernels are float32 (C, its Adam moments, the
 * critic), float64 for returns, advantages, statistics and log sigma; every
 * sum runs left to right in sample order, no FMA contraction (-std=c99), so
 * a build gives the same bits for any thread count.
 */
#ifndef HDPG_LEARN_H
#define HDPG_LEARN_H

#include <stddef.h>
#include <stdint.h>

#include "hdpg.h"

#ifdef __cplusplus
extern "C" {
#endif

/* ---- the counter-based generator ---------------------------------------
 * Word i of key k is splitmix64's finaliser of k + (i + 1) * 0x9E3779B97F4A7C15
 * (wrapping uint64); state = (key, counter), the counter counting words used. */
typedef struct {
    uint64_t key;
    uint64_t counter;
} hdpg_rng;

uint64_t hdpg_rng_next(hdpg_rng *rng);

/* Uniform integer in [0, bound), bound >= 1: the high 32 bits of a word times
 * bound, >> 32 (one word, no rejection; bias < bound / 2^32). */
uint32_t hdpg_rng_below(hdpg_rng *rng, uint32_t bound);

/* perm = a uniformly shuffled 0..N-1: Fisher-Yates from the top, i = N-1 .. 1,
 * swapping perm[i] with perm[hdpg_rng_below(rng, i + 1)] (N - 1 words). */
hdpg_status hdpg_rng_permutation(int64_t *perm, hdpg_rng *rng, int N);

/* A standard normal float64 (Box-Muller on two words, the cosine branch; 53-bit
 * uniforms in (0, 1]), with hdpg_math.h's log and cos: the same bits on every
 * machine. For a board's noise; the host trainer draws NumPy's. */
double hdpg_rng_normal(hdpg_rng *rng);

/* ---- running statistics (normaliser, reward scaling) ----------------------
 * mean, var (n each, float64) and *count of the rows seen so far; merging nb
 * rows (nb x n, row-major float64) gives the population mean and variance of
 * all rows (Chan et al.'s parallel merge of the batch's own mean and variance,
 * each summed over rows in order). With mean32 / inv_std32 non-NULL they are
 * refreshed: (float)mean and (float)(1 / sqrt(var + eps)), what the act kernel
 * reads. nb = 0 changes nothing. */
hdpg_status hdpg_stats_merge(double *mean, double *var, double *count, float *mean32,
                             float *inv_std32, const double *rows, double eps, int nb, int n);
/* The same of float32 rows, each widened to float64: the same bits as the
 * float64 rows of the same values. */
hdpg_status hdpg_stats_merge_f32rows(double *mean, double *var, double *count, float *mean32,
                                     float *inv_std32, const float *rows, double eps, int nb,
                                     int n);

/* ---- the returns ----------------------------------------------------------
 * GAE(lam) over a batch of T steps of K envs (row t*K + k), float64:
 *   V_next = 0 after a termination, trunc_values[t,k] after a truncation,
 *            last_values[k] after the batch's last step, values[t+1,k] else;
 *   delta = r + gamma V_next - V;  A = delta + gamma lam A_next inside an
 *   episode (cut at termination and truncation);  R = A + V.
 * returns may be NULL (advantages only). */
hdpg_status hdpg_gae(double *returns, double *adv, const double *rewards, const float *values,
                     const uint8_t *terminated, const uint8_t *truncated,
                     const double *trunc_values, const double *last_values,
                     double gamma, double lam, int T, int K);

/* ---- the learner ----------------------------------------------------------- */
enum { HDPG_LEARN_F32 = 0, HDPG_LEARN_Q15 = 1 };          /* precision */
enum { HDPG_TARGET_GAE = 0, HDPG_TARGET_MC = 1 };         /* critic_target */
enum { HDPG_OPT_ADAM = 0, HDPG_OPT_SGD = 1 };             /* optimizer */
enum { HDPG_SIGMA_SCHEDULE = 0, HDPG_SIGMA_LEARNED = 1 }; /* sigma_mode */
enum { HDPG_MATH_LIBM = 0, HDPG_MATH_PORTABLE = 1 };      /* math */

/* The hyperparameters (hdpg/config.py names them all and gives the defaults)
 * and the sizes. T_max: the most steps per batch (a shorter last batch is fine). */
typedef struct {
    int n, m, D, K, T_max;
    int precision;                 /* HDPG_LEARN_F32 / HDPG_LEARN_Q15 */
    double gamma, gae_lambda;
    int critic_target;             /* HDPG_TARGET_* */
    int norm_adv;
    int reward_scale;              /* 0: raw rewards, 1: return_std */
    double reward_clip;
    int normalize_obs;
    int epochs, minibatch_size;
    double clip_eps, lr, lr_sigma_power;
    int lr_anneal, optimizer;      /* HDPG_OPT_* */
    double adam_beta1, adam_beta2, adam_eps;
    double target_kl;              /* 0: never stop the epochs early */
    int sigma_mode;                /* HDPG_SIGMA_* */
    double sigma_init, sigma_min, sigma_half_life, log_sigma_lr;
    int critic_epochs, critic_shuffle;
    double critic_beta;
    /* How, not what: neither changes a result's bits but as said. */
    int reencode;                  /* 0: a batch holds its encodings cos_P, sin_P (N x D);
                                      1: it holds the normalised observations S (N x n)
                                      and the projection H, B, and the update re-encodes
                                      each row where it reads it (as an FPGA would): the
                                      same bits when the act path encoded those rows with
                                      the same kernel (hdpg_act_f32; in int16, hdpg_act_q15
                                      and hdpg_encode_q15 of S_q), scratch O(N + D)
                                      instead of O(N D). In int16 the critic's fit
                                      (explained_variance_fit, a diagnostic) is not
                                      computed: NaN */
    int math;                      /* HDPG_MATH_LIBM: the platform's exp, log and pow (the
                                      host trainer); HDPG_MATH_PORTABLE: hdpg_math.h's,
                                      the same bits on every machine (a board's loop) */
} hdpg_learn_config;

/* What an update changes, all caller memory (a NumPy model's own arrays, or
 * carved from one block by hdpg_learn_state_layout). */
typedef struct {
    float *Ct;                     /* m x D actor model (C^T, as hdpg.h) */
    float *adam_m, *adam_v;        /* m x D, Adam's moments of C */
    double *log_sigma;             /* m */
    float *sigma;                  /* m: (float)exp(log_sigma), what kernels read */
    double *sigma_m, *sigma_v;     /* m, Adam's moments of log sigma */
    int64_t *steps;                /* [0] Adam steps of C, [1] of log sigma */
    float *M_re, *M_im;            /* D, the float32 critic (precision F32) */
    int32_t *W_re, *W_im;          /* D, the int16 critic's master M / D in Q20 (Q15) */
    double *obs_mean, *obs_var;    /* n */
    double *obs_count;             /* 1 */
    float *obs_mean32, *obs_inv_std32; /* n */
    double *ret_running;           /* K, each env's running discounted return */
    double *ret_stats;             /* 3: mean, var, count of those returns */
    hdpg_rng *rng;
} hdpg_learn_state;

/* One batch as collected: T steps of K envs, N = T K rows (row t*K + k). */
typedef struct {
    int T;
    const float *cos_P, *sin_P;    /* N x D: X = cos P and Z = (cos P, sin P); in
                                      int16 training cos_q 2^-15 (exact in float32) */
    const float *actions;          /* N x m, unclipped */
    const float *logp;             /* N, log p(a) under the collecting policy */
    const float *values;           /* N, V(S_t) when collected */
    const double *rewards;         /* T x K, raw */
    const uint8_t *terminated, *truncated;  /* T x K, 0 / 1 */
    const double *trunc_values;    /* T x K, V(final obs) where truncated */
    const double *last_values;     /* K, V(obs after the last step) */
    const double *raw_obs;         /* N x n, the observations as the env gave them */
    int merged_rows;               /* rows of raw_obs already merged (obs_norm_every) */
    /* cfg.reencode = 1 (cos_P and sin_P are then not read and may be NULL): */
    const float *S;                /* N x n, each row's normalised observation as encoded */
    const float *H, *B;            /* n x D and D, the projection: row r's encoding is
                                      hdpg_encode_f32 of S[r] */
    /* cfg.reencode = 1 with precision Q15 (S, H, B are then not read): */
    const int16_t *S_q;            /* N x n, each row's quantised observation (Q(F_s)) */
    const int16_t *H_q;            /* n x D, the int16 projection (hdpg_q15.h) ... */
    const uint16_t *B_q;           /* D */
    int phase_shift;               /* 32 - F_s - F_h: row r's encoding is
                                      hdpg_encode_q15 of S_q[r], what the act path used */
    const float *raw_obs32;        /* with raw_obs NULL: the observations, float32 values
                                      (as gymnasium's Box(float32) gives them), N x n */
} hdpg_batch;

typedef struct {
    double loss;                   /* the last minibatch's clipped loss */
    double approx_kl, clip_frac;   /* means over the last epoch's minibatches */
    double lr;                     /* the actor rate this update used */
    double explained_variance;     /* of the targets by the collected values */
    double explained_variance_fit; /* ... by the critic after its update */
    double reward_std;             /* the return std the rewards were divided by */
    int epochs;                    /* actor epochs run (target_kl may stop early) */
} hdpg_learn_stats;

/* HDPG_OK, or the status of the first field out of its domain (as config.py). */
hdpg_status hdpg_learn_check(const hdpg_learn_config *cfg);

/* Bytes of scratch one update needs (0 when cfg is refused), 64-byte aligned
 * blocks inside: returns, advantages and targets (N), the orders (N x
 * (critic_epochs + 1)), the gradient (m x D) and, for int16, the batch as int16
 * (2 N D). With reencode: returns, advantages, targets, V (N), one critic order
 * and one actor order (N; the critic's epochs are drawn again from the
 * generator's counter, the same words), the per-minibatch arrays, the gradient
 * and two rows of encodings (one for the actor, one for the critic, so that the
 * phases may still run at once). The scratch holds nothing between updates. */
size_t hdpg_learn_scratch_bytes(const hdpg_learn_config *cfg);

/* The state's arrays carved from one block of hdpg_learn_state_bytes(cfg) bytes
 * (8-byte aligned `mem`), zeroed, then set as a new model has them: C = 0, log
 * sigma = log sigma0, normaliser mean 0 / var 1, the generator at (key, 0). */
size_t hdpg_learn_state_bytes(const hdpg_learn_config *cfg);
hdpg_status hdpg_learn_state_layout(hdpg_learn_state *st, const hdpg_learn_config *cfg,
                                    void *mem, uint64_t key);

/* sigma for a batch collected after `steps` env steps: with the schedule,
 * max(sigma_min, sigma0 0.5^(steps / half_life)) (sigma0 when half_life = 0)
 * into log_sigma and sigma; a learned sigma is left as it is. */
hdpg_status hdpg_learn_begin_batch(hdpg_learn_state *st, const hdpg_learn_config *cfg,
                                   double steps);

/* The update in four phases (prepare; actor and critic, in either order or at
 * once; finish) or in one call. progress in [0, 1]: the fraction of the run
 * done before this batch (lr_anneal's factor 1 - progress). */
hdpg_status hdpg_learn_prepare(hdpg_learn_state *st, const hdpg_learn_config *cfg,
                               const hdpg_batch *b, void *scratch, hdpg_learn_stats *out);
hdpg_status hdpg_learn_actor(hdpg_learn_state *st, const hdpg_learn_config *cfg,
                             const hdpg_batch *b, void *scratch, double progress,
                             hdpg_learn_stats *out);
hdpg_status hdpg_learn_critic(hdpg_learn_state *st, const hdpg_learn_config *cfg,
                              const hdpg_batch *b, void *scratch);
hdpg_status hdpg_learn_finish(hdpg_learn_state *st, const hdpg_learn_config *cfg,
                              const hdpg_batch *b, void *scratch, hdpg_learn_stats *out);
hdpg_status hdpg_learn_update(hdpg_learn_state *st, const hdpg_learn_config *cfg,
                              const hdpg_batch *b, void *scratch, double progress,
                              hdpg_learn_stats *out);

#ifdef __cplusplus
}
#endif

#endif /* HDPG_LEARN_H */
