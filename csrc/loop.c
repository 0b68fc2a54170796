/*
 * loop.c -- the firmware's learning loop (hdpg_loop.h): one block of caller
 * memory, one call per action, one per outcome, an update per full batch.
 */
#include <math.h>
#include <string.h>

#include "hdpg_loop.h"
#include "hdpg_math.h"

#define ALIGN 64
#define LOG_2PI 1.8378770664093453 /* log(2 pi) */
#define TWO_PI 6.283185307179586

#define CHECK(cond, status) do { if (!(cond)) return (status); } while (0)

hdpg_loop_config hdpg_loop_defaults(int n, int m, int D)
{
    hdpg_loop_config c;
    memset(&c, 0, sizeof c);
    hdpg_learn_config *l = &c.learn;
    l->n = n; l->m = m; l->D = D; l->K = 1; l->T_max = 3000;
    l->precision = HDPG_LEARN_F32;
    l->gamma = 0.99; l->gae_lambda = 0.95;
    l->critic_target = HDPG_TARGET_GAE;
    l->norm_adv = 1;
    l->reward_scale = 0; l->reward_clip = 10.0;
    l->normalize_obs = 1;
    l->epochs = 10; l->minibatch_size = 250;
    l->clip_eps = 0.2; l->lr = 1e-4; l->lr_sigma_power = 1.0;
    l->lr_anneal = 1; l->optimizer = HDPG_OPT_ADAM;
    l->adam_beta1 = 0.9; l->adam_beta2 = 0.999; l->adam_eps = 1e-8;
    l->target_kl = 0.0;
    l->sigma_mode = HDPG_SIGMA_SCHEDULE;
    l->sigma_init = 0.6; l->sigma_min = 0.05; l->sigma_half_life = 300000.0;
    l->log_sigma_lr = 3e-4;
    l->critic_epochs = 10; l->critic_shuffle = 1; l->critic_beta = 0.05;
    l->reencode = 0;
    l->math = HDPG_MATH_PORTABLE;
    c.obs_clip = 10.0;
    c.bandwidth = 3.0;
    c.draw_projection = 1;
    c.total_steps = 0.0;
    return c;
}

hdpg_status hdpg_loop_check(const hdpg_loop_config *c)
{
    CHECK(c, HDPG_ERR_NULL);
    hdpg_status s = hdpg_learn_check(&c->learn);
    if (s != HDPG_OK)
        return s;
    CHECK(c->learn.K == 1, HDPG_ERR_SIZE);
    CHECK(c->learn.precision == HDPG_LEARN_F32, HDPG_ERR_VALUE);
    CHECK(c->obs_clip > 0 && c->obs_clip <= 3.4e38 && c->bandwidth > 0 &&
          c->bandwidth <= 3.4e38, HDPG_ERR_VALUE);
    CHECK(c->draw_projection == 0 || c->draw_projection == 1, HDPG_ERR_VALUE);
    CHECK(c->total_steps >= 0 && c->total_steps <= 1e300, HDPG_ERR_VALUE);
    return HDPG_OK;
}

/* ---- the block: one layout, computed by one function ------------------------ */
static size_t round_up(size_t x) { return (x + ALIGN - 1) / ALIGN * ALIGN; }

/* The carved block: the learner's state, the drawn H and B, and the loop's
 * arrays. */
typedef struct {
    void *state;
    float *H, *B;   /* NULL unless drawn */
} carved;

/* Lays the loop's arrays over `base` (NULL: only sizes them); returns the bytes
 * used from base, which must be ALIGN-aligned. */
static size_t layout(hdpg_loop *lp, carved *k, const hdpg_loop_config *c, char *base)
{
    const hdpg_learn_config *l = &c->learn;
    const size_t T = (size_t)l->T_max, n = (size_t)l->n, m = (size_t)l->m, D = (size_t)l->D;
    const int drawn = c->draw_projection;
    const size_t rows = l->reencode ? 1 : T; /* rows of encodings kept */
    size_t off = 0;
#define TAKE(ptr, type, count)                                      \
    do {                                                            \
        ptr = base ? (type *)(void *)(base + off) : NULL;           \
        off += round_up((count) * sizeof(type));                    \
    } while (0)
    TAKE(k->state, char, hdpg_learn_state_bytes(l));
    TAKE(lp->scratch, char, hdpg_learn_scratch_bytes(l));
    TAKE(k->H, float, drawn ? n * D : 0); TAKE(k->B, float, drawn ? D : 0);
    TAKE(lp->act_low, float, m); TAKE(lp->act_high, float, m);
    TAKE(lp->raw_obs, double, T * n); TAKE(lp->s, float, T * n);
    TAKE(lp->cos_P, float, rows * D); TAKE(lp->sin_P, float, rows * D);
    TAKE(lp->mu, float, T * m); TAKE(lp->actions, float, T * m);
    TAKE(lp->logp, float, T); TAKE(lp->values, float, T);
    TAKE(lp->rewards, double, T); TAKE(lp->trunc_values, double, T);
    TAKE(lp->terminated, uint8_t, T); TAKE(lp->truncated, uint8_t, T);
    TAKE(lp->s1, float, n); TAKE(lp->mu1, float, m);
    /* re-encoding: next_obs's forward pass uses the act's row (read by nobody
     * after the act) */
    TAKE(lp->cos1, float, l->reencode ? 0 : D); TAKE(lp->sin1, float, l->reencode ? 0 : D);
    if (base && l->reencode) {
        lp->cos1 = lp->cos_P;
        lp->sin1 = lp->sin_P;
    }
#undef TAKE
    return off;
}

size_t hdpg_loop_bytes(const hdpg_loop_config *c)
{
    hdpg_loop lp;
    carved k;
    /* ALIGN - 1 bytes of slack: init aligns the block's start. */
    return hdpg_loop_check(c) == HDPG_OK ? layout(&lp, &k, c, NULL) + ALIGN - 1 : 0;
}

static double uniform53(hdpg_rng *rng) { return (double)(hdpg_rng_next(rng) >> 11) * 0x1p-53; }

hdpg_status hdpg_loop_init(hdpg_loop *lp, const hdpg_loop_config *c, void *mem,
                           size_t mem_bytes, uint64_t seed, const float *act_low,
                           const float *act_high, const float *H, const float *B)
{
    CHECK(lp && c && mem && act_low && act_high, HDPG_ERR_NULL);
    hdpg_status s = hdpg_loop_check(c);
    if (s != HDPG_OK)
        return s;
    CHECK(c->draw_projection || (H && B), HDPG_ERR_NULL);
    CHECK(mem_bytes >= hdpg_loop_bytes(c), HDPG_ERR_SIZE);
    const int n = c->learn.n, m = c->learn.m, D = c->learn.D;
    for (int j = 0; j < m; j++)
        CHECK(act_low[j] <= act_high[j], HDPG_ERR_VALUE); /* NaN fails too */
    if (!c->draw_projection) {
        for (size_t i = 0; i < (size_t)n * D; i++)
            CHECK(isfinite(H[i]), HDPG_ERR_VALUE);
        for (int d = 0; d < D; d++)
            CHECK(isfinite(B[d]), HDPG_ERR_VALUE);
    }

    memset(lp, 0, sizeof *lp);
    lp->cfg = *c;
    carved k;
    layout(lp, &k, c, (char *)mem + (ALIGN - (uintptr_t)mem % ALIGN) % ALIGN);
    hdpg_rng keys = {seed, 0};
    const uint64_t learn_key = hdpg_rng_next(&keys);
    lp->noise_rng.key = hdpg_rng_next(&keys);
    hdpg_rng proj = {hdpg_rng_next(&keys), 0};
    s = hdpg_learn_state_layout(&lp->st, &lp->cfg.learn, k.state, learn_key);
    if (s != HDPG_OK)
        return s;
    if (c->draw_projection) {
        for (size_t i = 0; i < (size_t)n * D; i++)
            k.H[i] = (float)(hdpg_rng_normal(&proj) / c->bandwidth);
        for (int d = 0; d < D; d++)
            k.B[d] = (float)(TWO_PI * uniform53(&proj));
        lp->H = k.H;
        lp->B = k.B;
    } else {
        lp->H = H;
        lp->B = B;
    }
    memcpy(lp->act_low, act_low, (size_t)m * sizeof(float));
    memcpy(lp->act_high, act_high, (size_t)m * sizeof(float));
    return hdpg_learn_begin_batch(&lp->st, &lp->cfg.learn, 0.0);
}

/* ---- one step ------------------------------------------------------------------ */
/* hdpg_act_f32 of one observation under the current model. */
static hdpg_status forward(hdpg_loop *lp, float *mu, float *V, float *s, float *cos_P,
                           float *sin_P, const double *obs)
{
    const hdpg_learn_config *l = &lp->cfg.learn;
    return hdpg_act_f32(mu, V, s, cos_P, sin_P, obs, lp->st.obs_mean32, lp->st.obs_inv_std32,
                        (float)lp->cfg.obs_clip, lp->H, lp->B, lp->st.Ct, lp->st.M_re,
                        lp->st.M_im, 1, l->n, l->D, l->m);
}

hdpg_status hdpg_loop_act(hdpg_loop *lp, float *action, const double *obs)
{
    CHECK(lp && action && obs, HDPG_ERR_NULL);
    CHECK(!lp->pending, HDPG_ERR_VALUE);
    const int n = lp->cfg.learn.n, m = lp->cfg.learn.m, D = lp->cfg.learn.D;
    const size_t t = (size_t)lp->t, row = lp->cfg.learn.reencode ? 0 : t;
    hdpg_status s = forward(lp, lp->mu + t * m, lp->values + t, lp->s + t * n,
                            lp->cos_P + row * D, lp->sin_P + row * D, obs);
    if (s != HDPG_OK)
        return s;
    memcpy(lp->raw_obs + t * n, obs, (size_t)n * sizeof(double));
    double sq = 0.0, log_sigma = 0.0;
    for (int j = 0; j < m; j++) {
        const double eps = hdpg_rng_normal(&lp->noise_rng);
        const double sigma = lp->cfg.learn.math == HDPG_MATH_PORTABLE
                           ? hdpg_exp(lp->st.log_sigma[j]) : exp(lp->st.log_sigma[j]);
        const float a = lp->mu[t * m + j] + (float)(eps * sigma);
        lp->actions[t * m + j] = a;
        action[j] = a < lp->act_low[j] ? lp->act_low[j] : a > lp->act_high[j] ? lp->act_high[j] : a;
        sq += eps * eps;
        log_sigma += lp->st.log_sigma[j];
    }
    lp->logp[t] = (float)(-0.5 * sq - log_sigma - 0.5 * m * LOG_2PI);
    lp->pending = 1;
    return HDPG_OK;
}

/* V(obs) by the one-row forward pass. */
static hdpg_status value_of(hdpg_loop *lp, double *V, const double *obs)
{
    float v;
    hdpg_status s = forward(lp, lp->mu1, &v, lp->s1, lp->cos1, lp->sin1, obs);
    *V = (double)v;
    return s;
}

static hdpg_status update(hdpg_loop *lp)
{
    const hdpg_learn_config *l = &lp->cfg.learn;
    const int T = lp->t;
    hdpg_batch b;
    memset(&b, 0, sizeof b);
    b.T = T;
    if (l->reencode) {
        b.S = lp->s; b.H = lp->H; b.B = lp->B;
    } else {
        b.cos_P = lp->cos_P; b.sin_P = lp->sin_P;
    }
    b.actions = lp->actions; b.logp = lp->logp; b.values = lp->values;
    b.rewards = lp->rewards;
    b.terminated = lp->terminated; b.truncated = lp->truncated;
    b.trunc_values = lp->trunc_values; b.last_values = &lp->last_value;
    b.raw_obs = lp->raw_obs;
    b.merged_rows = 0;
    const double before = (double)(lp->steps - T);
    double progress = lp->cfg.total_steps > 0 ? before / lp->cfg.total_steps : 0.0;
    progress = progress > 1.0 ? 1.0 : progress;
    hdpg_status s = hdpg_learn_update(&lp->st, l, &b, lp->scratch, progress, &lp->stats);
    if (s != HDPG_OK)
        return s;
    lp->updates++;
    lp->t = 0;
    return hdpg_learn_begin_batch(&lp->st, l, (double)lp->steps);
}

hdpg_status hdpg_loop_observe(hdpg_loop *lp, double reward, int terminated, int truncated,
                              const double *next_obs, int *updated)
{
    CHECK(lp && next_obs, HDPG_ERR_NULL);
    CHECK(lp->pending && isfinite(reward), HDPG_ERR_VALUE);
    for (int k = 0; k < lp->cfg.learn.n; k++)
        CHECK(isfinite(next_obs[k]), HDPG_ERR_NONFINITE);
    if (updated)
        *updated = 0;
    const size_t t = (size_t)lp->t;
    const int last = lp->t + 1 == lp->cfg.learn.T_max;
    lp->rewards[t] = reward;
    lp->terminated[t] = terminated != 0;
    lp->truncated[t] = truncated != 0 && terminated == 0;
    lp->trunc_values[t] = 0.0;
    hdpg_status s = HDPG_OK;
    if (lp->truncated[t])
        s = value_of(lp, &lp->trunc_values[t], next_obs);
    if (s == HDPG_OK && last)
        s = value_of(lp, &lp->last_value, next_obs);
    if (s != HDPG_OK)
        return s;
    lp->pending = 0;
    lp->t++;
    lp->steps++;
    if (!last)
        return HDPG_OK;
    s = update(lp);
    if (s == HDPG_OK && updated)
        *updated = 1;
    return s;
}
