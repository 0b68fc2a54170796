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
 * Conventions are hdpg.h's: the caller owns every byte -- hdpg_loop_bytes(&cfg)
 * first, then hdpg_loop_init carves from that one block (any alignment) the
 * learner's state (hdpg_learn_state_layout), its scratch, the batch and, when
 * drawn, H and B. Nothing allocates, prints or exits; every call returns an
 * hdpg_status and writes nothing when it refuses. float32 training only.
 */
#ifndef HDPG_LOOP_H
#define HDPG_LOOP_H

#include <stddef.h>
#include <stdint.h>

#include "hdpg.h"
#include "hdpg_learn.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef struct {
    hdpg_learn_config learn;  /* sizes and hyperparameters: K = 1, precision F32;
                                 T_max is the batch (hdpg/config.py's update_every) */
    double obs_clip;          /* clip of the normalised observation (> 0) */
    double bandwidth;         /* H ~ N(0, 1 / bandwidth^2) when drawn (> 0) */
    int draw_projection;      /* 1: H and B drawn from the seed into the block;
                                 0: the caller's H and B, read in place */
    double total_steps;       /* lr_anneal's horizon: progress = steps / total_steps
                                 before each batch; 0: progress stays 0 */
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
    double *raw_obs;                     /* T x n */
    float *s, *cos_P, *sin_P, *mu;       /* T x n, T x D (1 x D when re-encoding), same, T x m */
    float *actions, *logp, *values;      /* T x m, T, T */
    double *rewards, *trunc_values;      /* T each */
    uint8_t *terminated, *truncated;     /* T each */
    double last_value;
    /* one-row forward pass of next_obs (its V) */
    float *s1, *cos1, *sin1, *mu1;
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

#ifdef __cplusplus
}
#endif

#endif /* HDPG_LOOP_H */
