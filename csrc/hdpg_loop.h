/*
 * hdpg_loop.h -- HDPG learning in a firmware's step loop (as RLtools offers):
 * init once, then per env step
 *
 *   hdpg_loop_act(&lp, action, obs);                      the action to apply
 *   (the env steps)
 *   hdpg_loop_observe(&lp, reward, terminated, truncated, next_obs, &updated);
 *
 * and, when an episode ended, reset the env and act on its first observation.
 * observe stores the transition in the batch (hdpg_learn.h's hdpg_batch, one
 * env: K = 1) and, once T_max steps are stored, runs hdpg_learn_update and
 * hdpg_learn_begin_batch for the next batch. next_obs is the observation the
 * step led to, before any reset: V(next_obs) bootstraps a truncation, and at
 * the batch's last step it is the batch's last value.
 *
 * The step is the host trainer's (hdpg/collect.py, hdpg/actor.py):
 *   hdpg_act_f32 (normalise, encode, mu, V) on obs;
 *   eps_j = hdpg_rng_normal(noise generator), j < m (float64);
 *   logp = -eps.eps / 2 - sum_j log sigma_j - m log(2 pi) / 2 (float64, stored float32);
 *   a = mu + (float)(sigma eps) (float32), stored unclipped;
 *   action = min(max(a, act_low), act_high), what the env gets.
 * The noise has its own generator (not the learner's), so that the learner's
 * minibatch and critic orders are the stream the host trainer's learner draws.
 *
 * With learn.reencode = 1 the batch keeps each step's normalised observation s
 * (n floats) instead of its encodings (2 D floats), and the update re-encodes
 * rows as it reads them (hdpg_learn.h): the same model, bit for bit, in
 * O(T n + D) memory instead of O(T D) -- what lets a 128 KB part learn. With
 * learn.math = HDPG_MATH_PORTABLE (the default here) every exp, log and pow of
 * the loop and the learner is hdpg_math.h's, and the noise's (hdpg_rng_normal)
 * always is: a seed gives the same bits on every machine.
 *
 * With learn.precision = HDPG_LEARN_Q15 the loop trains as the host's int16
 * trainer does (`--precision int16`, hdpg/q15/backend.py): every forward pass
 * is hdpg_act_q15 of the model quantised as hdpg/q15/quantize.py quantises it
 * (H and B once at init: F_s from obs_clip, F_h from max |H| / (2 pi), B_q =
 * rint(B / (2 pi) 2^16) mod 2^16; after init and after every update C with
 * per-column exponents, the critic's int32 master W as weights_to_q15 rounds
 * it, the normaliser's float32 statistics widened to float64); mu = (float)
 * (mu_q 2^-16), V = (float)(V_q 2^-16); the batch keeps s_q (int16, T x n)
 * and, without reencode, cos_q 2^-15 and sin_q 2^-15; the update is
 * hdpg_learn_update in Q15 (the float32 actor on X = cos_q 2^-15, the int16
 * critic). The drawn H and B are drawn twice (the projection's stream is
 * counter-based): once for max |H|, once to quantise, and never kept in float.
 *
 * Conventions are hdpg.h's: the caller owns every byte -- hdpg_loop_bytes(&cfg)
 * first, then hdpg_loop_init carves from that one block (any alignment) the
 * learner's state (hdpg_learn_state_layout), its scratch, the batch and, when
 * drawn, H and B (float32) or H_q and B_q (int16). Nothing allocates, prints or
 * exits; every call returns an hdpg_status and writes nothing when it refuses.
 */
#ifndef HDPG_LOOP_H
#define HDPG_LOOP_H

#include <stddef.h>
#include <stdint.h>

#include "hdpg.h"
#include "hdpg_learn.h"
#include "hdpg_q15.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef struct {
    hdpg_learn_config learn;  /* sizes and hyperparameters: K = 1, precision F32 or
                                 Q15; T_max is the batch (hdpg/config.py's update_every) */
    double obs_clip;          /* clip of the normalised observation (> 0) */
    double bandwidth;         /* H ~ N(0, 1 / bandwidth^2) when drawn (> 0) */
    int draw_projection;      /* 1: H and B drawn from the seed into the block;
                                 0: the caller's H and B, read in place */
    double total_steps;       /* lr_anneal's horizon: progress = steps / total_steps
                                 before each batch; 0: progress stays 0 */
    int obs_float32;          /* 1: every observation is a float32 value (gymnasium's
                                 Box(float32); act refuses one that is not,
                                 HDPG_ERR_VALUE) and the batch keeps them as float,
                                 exactly: half the bytes, the same bits */
} hdpg_loop_config;

/* The loop: a small struct the caller keeps (static, or on the stack). Fields
 * the caller may read: steps, updates, stats (the last update's), st (the
 * learner's state: the model). The rest is the loop's own. */
typedef struct {
    hdpg_loop_config cfg;
    hdpg_learn_state st;
    hdpg_rng noise_rng;
    void *scratch;                       /* hdpg_learn_scratch_bytes */
    const float *H, *B;                  /* n x D, D */
    float *act_low, *act_high;           /* m each */
    /* the batch, T_max rows each (hdpg_batch's fields) */
    double *raw_obs;                     /* T x n (NULL with obs_float32) */
    float *raw_obs32;                    /* T x n with obs_float32, else NULL */
    float *s, *cos_P, *sin_P, *mu;       /* T x n, T x D (1 x D when re-encoding), same, m
                                            (the act's mean) */
    float *actions, *logp, *values;      /* T x m, T, T */
    double *rewards, *trunc_values;      /* T each */
    uint8_t *terminated, *truncated;     /* T each */
    double last_value;
    /* one-row forward pass of next_obs (its V) */
    float *s1, *cos1, *sin1, *mu1;
    /* int16 (precision Q15; NULL in float32): the forward pass's model, quantised
     * as the host trainer's int16 backend binds it, and its arrays */
    hdpg_q15_model qm;
    int16_t *H_q, *Ct_q, *M_re_q, *M_im_q;  /* n x D, m x D, D, D */
    uint16_t *B_q;                       /* D */
    int8_t *c_frac;                      /* m */
    double *obs_mean64, *obs_inv_std64;  /* n each: the float32 statistics, widened */
    int64_t *acc;                        /* m + 1, the forward pass's */
    int32_t *mu_q;                       /* m + 1: mu_q, then V_q */
    int16_t *s_q, *s1_q;                 /* T x n (the batch), n */
    int16_t *cos_q1, *sin_q1;            /* D each, a row's encodings (reencode 0) */
    int t;                               /* steps stored in this batch */
    int pending;                         /* act ran, its observe has not */
    int64_t steps, updates;
    hdpg_learn_stats stats;
} hdpg_loop;

/* hdpg/config.py's defaults (HDPGConfig()) for n observations, m actions, D
 * dimensions, K = 1, T_max = update_every = 3000, H drawn; the batch keeps its
 * encodings (reencode 0), the math is the portable one. */
hdpg_loop_config hdpg_loop_defaults(int n, int m, int D);

/* HDPG_OK, or the status of the first field out of its domain. */
hdpg_status hdpg_loop_check(const hdpg_loop_config *cfg);

/* Bytes of the block hdpg_loop_init carves (0 when cfg is refused). */
size_t hdpg_loop_bytes(const hdpg_loop_config *cfg);

/* Carve `mem` (mem_bytes >= hdpg_loop_bytes(cfg), else HDPG_ERR_SIZE), start a
 * new model (hdpg_learn_state_layout) and the first batch (sigma for step 0).
 * From `seed`, three keys (the first three words of the hdpg_rng {seed, 0}):
 * the learner's generator, the noise's, and H and B's when drawn (H[k,d] =
 * (float)(normal / bandwidth) row by row, then B[d] = (float)(2 pi u), u a
 * 53-bit uniform in [0, 1)). H and B: NULL when drawn, else the caller's,
 * which must outlive the loop. act_low, act_high (m each, low <= high) are
 * copied. */
hdpg_status hdpg_loop_init(hdpg_loop *lp, const hdpg_loop_config *cfg, void *mem,
                           size_t mem_bytes, uint64_t seed, const float *act_low,
                           const float *act_high, const float *H, const float *B);

/* The action (m, clipped to the bounds) for observation obs (n, float64).
 * HDPG_ERR_VALUE when the last act has not been observed yet,
 * HDPG_ERR_NONFINITE when obs holds NaN or inf. */
hdpg_status hdpg_loop_act(hdpg_loop *lp, float *action, const double *obs);

/* The step's outcome: reward, terminated, truncated (0 / 1; a truncation that
 * is also a termination counts as a termination), next_obs (n). *updated (may
 * be NULL) is 1 when this step completed a batch and the model was updated.
 * HDPG_ERR_VALUE without an act before it or for a non-finite reward,
 * HDPG_ERR_NONFINITE when next_obs holds NaN or inf (nothing stored). */
hdpg_status hdpg_loop_observe(hdpg_loop *lp, double reward, int terminated, int truncated,
                              const double *next_obs, int *updated);

/* A byte sink: writes len bytes; nonzero stops the writer (HDPG_ERR_VALUE). */
typedef int (*hdpg_write_fn)(void *ctx, const void *data, size_t len);

/* The loop's current policy as the C runtime's model blob (hdpg_model.h, format
 * version 1, both checksums), what `hdpg export` writes for the same model:
 * critic (M_re, M_im) and the action bounds included, H and B stored. In int16
 * (precision Q15) the int16 model the act runs on (H_q, B_q, C_q with its
 * exponents, the critic as weights_to_q15 rounds it, the normaliser widened),
 * so hdpg_model_act gives the loop's mean action bit for bit; in float32 the
 * float32 arrays (obs_mean32, obs_inv_std32, H, B, C^T, M). The model is the
 * one of the last update (or of init before it). hdpg_loop_model_bytes: its
 * size (a multiple of 8; 0 for NULL). save_model streams it to `write` in
 * pieces, header first (two passes over the model: the payload's CRC-32 goes
 * in the header), so a board needs no buffer for it (int16 D = 300: 4.5 KB).
 * write_model writes it into buf: HDPG_ERR_SIZE when size is short (nothing
 * written); *written (may be NULL) gets the size. */
size_t hdpg_loop_model_bytes(const hdpg_loop *lp);
hdpg_status hdpg_loop_save_model(const hdpg_loop *lp, hdpg_write_fn write, void *ctx);
hdpg_status hdpg_loop_write_model(const hdpg_loop *lp, void *buf, size_t size, size_t *written);

#ifdef __cplusplus
}
#endif

#endif /* HDPG_LOOP_H */
