/*
 * loop.c -- the firmware's learning loop (hdpg_loop.h): one block of caller
 * memory, one call per action, one per outcome, an update per full batch.
 */
#include <math.h>
#include <string.h>

#include "hdpg_loop.h"
#include "hdpg_math.h"
#include "hdpg_model.h"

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
    CHECK(c->obs_clip > 0 && c->obs_clip <= 3.4e38 && c->bandwidth > 0 &&
          c->bandwidth <= 3.4e38, HDPG_ERR_VALUE);
    CHECK(c->draw_projection == 0 || c->draw_projection == 1, HDPG_ERR_VALUE);
    CHECK(c->obs_float32 == 0 || c->obs_float32 == 1, HDPG_ERR_VALUE);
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
    const int q15 = l->precision == HDPG_LEARN_Q15;
    const size_t rows = l->reencode ? (q15 ? 0 : 1) : T; /* rows of float encodings kept */
    const size_t f32 = q15 ? 0 : 1, iq = q15 ? 1 : 0;
    size_t off = 0;
#define TAKE(ptr, type, count)                                      \
    do {                                                            \
        ptr = base ? (type *)(void *)(base + off) : NULL;           \
        off += round_up((count) * sizeof(type));                    \
    } while (0)
    TAKE(k->state, char, hdpg_learn_state_bytes(l));
    TAKE(lp->scratch, char, hdpg_learn_scratch_bytes(l));
    TAKE(k->H, float, drawn ? f32 * n * D : 0); TAKE(k->B, float, drawn ? f32 * D : 0);
    TAKE(lp->act_low, float, m); TAKE(lp->act_high, float, m);
    TAKE(lp->raw_obs, double, c->obs_float32 ? 0 : T * n);
    TAKE(lp->raw_obs32, float, c->obs_float32 ? T * n : 0); TAKE(lp->s, float, f32 * T * n);
    TAKE(lp->cos_P, float, rows * D); TAKE(lp->sin_P, float, rows * D);
    TAKE(lp->mu, float, m); TAKE(lp->actions, float, T * m);   /* mu: the act's row */
    TAKE(lp->logp, float, T); TAKE(lp->values, float, T);
    TAKE(lp->rewards, double, T); TAKE(lp->trunc_values, double, T);
    TAKE(lp->terminated, uint8_t, T); TAKE(lp->truncated, uint8_t, T);
    TAKE(lp->s1, float, f32 * n); TAKE(lp->mu1, float, m);
    /* re-encoding: next_obs's forward pass uses the act's row (read by nobody
     * after the act); int16 needs no float row for it */
    TAKE(lp->cos1, float, l->reencode || q15 ? 0 : D);
    TAKE(lp->sin1, float, l->reencode || q15 ? 0 : D);
    if (base && l->reencode) {
        lp->cos1 = lp->cos_P;
        lp->sin1 = lp->sin_P;
    }
    /* int16 */
    TAKE(lp->H_q, int16_t, iq * n * D); TAKE(lp->B_q, uint16_t, iq * D);
    TAKE(lp->Ct_q, int16_t, iq * m * D);
    TAKE(lp->M_re_q, int16_t, iq * D); TAKE(lp->M_im_q, int16_t, iq * D);
    TAKE(lp->c_frac, int8_t, iq * m);
    TAKE(lp->obs_mean64, double, iq * n); TAKE(lp->obs_inv_std64, double, iq * n);
    TAKE(lp->acc, int64_t, iq * (m + 1)); TAKE(lp->mu_q, int32_t, iq * (m + 1));
    TAKE(lp->s_q, int16_t, iq * T * n); TAKE(lp->s1_q, int16_t, iq * n);
    TAKE(lp->cos_q1, int16_t, q15 && !l->reencode ? D : 0);
    TAKE(lp->sin_q1, int16_t, q15 && !l->reencode ? D : 0);
    if (base) {
        if (c->obs_float32)
            lp->raw_obs = NULL;
        else
            lp->raw_obs32 = NULL;
    }
    if (base && q15 && l->reencode)
        lp->cos_P = lp->sin_P = NULL;  /* no float rows: the act need not encode */
    if (base && !q15) {
        lp->H_q = lp->Ct_q = lp->M_re_q = lp->M_im_q = lp->s_q = lp->s1_q = NULL;
        lp->B_q = NULL;
        lp->c_frac = NULL;
        lp->obs_mean64 = lp->obs_inv_std64 = NULL;
        lp->acc = NULL;
        lp->mu_q = NULL;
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

/* ---- int16: the model quantised as hdpg/q15/quantize.py quantises it ------------- */
#define Q15_W_FRAC 20 /* the critic's master copy W = M / D in Q20 (learn.c, formats.py) */

/* frac_bits_for: the largest F in [lo, hi] with maxabs 2^F <= 32767 (hi for 0);
 * -1 when not even lo fits. ldexp is exact: the same F as the Python's. */
static int frac_bits(double maxabs, int lo, int hi)
{
    int f = hi;
    while (f > lo && ldexp(maxabs, f) > 32767.0)
        f--;
    return ldexp(maxabs, f) > 32767.0 ? -1 : f;
}

static int16_t sat16(double x) /* x an integer value */
{
    return (int16_t)(x < -32767.0 ? -32767 : x > 32767.0 ? 32767 : x);
}

/* H_q (n x D) and B_q (D) of the float H and B (H drawn when proj is non-NULL:
 * two passes over the same stream), F_s and F_h into the model. */
static hdpg_status quantize_projection(hdpg_loop *lp, const hdpg_loop_config *c,
                                       uint64_t proj_key, const float *H, const float *B)
{
    const int n = c->learn.n, D = c->learn.D;
    const size_t nD = (size_t)n * D;
    hdpg_q15_model *q = &lp->qm;
    q->s_frac = frac_bits(c->obs_clip, 0, 15);
    if (q->s_frac < 0)
        return HDPG_ERR_VALUE;
    hdpg_rng proj = {proj_key, 0};
    double big = 0.0;
    for (size_t i = 0; i < nD; i++) {
        const float h = H ? H[i] : (float)(hdpg_rng_normal(&proj) / c->bandwidth);
        const double t = fabs((double)h / TWO_PI);
        big = t > big ? t : big;
    }
    q->h_frac = frac_bits(big, 0, 32 - q->s_frac);
    if (q->h_frac < 0 || q->s_frac + q->h_frac < 1)
        return HDPG_ERR_VALUE;
    const double scale = ldexp(1.0, q->h_frac);
    proj.counter = 0;
    for (size_t i = 0; i < nD; i++) {
        const float h = H ? H[i] : (float)(hdpg_rng_normal(&proj) / c->bandwidth);
        lp->H_q[i] = sat16(rint((double)h / TWO_PI * scale));
    }
    for (int d = 0; d < D; d++) {
        const float b = B ? B[d] : (float)(TWO_PI * uniform53(&proj));
        const double t = rint((double)b / TWO_PI * 65536.0); /* in [0, 2^16]: b >= 0 */
        lp->B_q[d] = (uint16_t)((int64_t)t & 0xFFFF);
    }
    return HDPG_OK;
}

/* C, the critic and the normaliser into the int16 model (the host's bind). */
static hdpg_status quantize_policy(hdpg_loop *lp)
{
    const hdpg_learn_config *l = &lp->cfg.learn;
    const int n = l->n, m = l->m, D = l->D;
    for (int j = 0; j < m; j++) {
        const float *C = lp->st.Ct + (size_t)j * D;
        double big = 0.0;
        for (int d = 0; d < D; d++) {
            const double v = fabs((double)C[d]);
            big = v > big ? v : big;
        }
        const int f = frac_bits(big, HDPG_Q15_WFRAC_MIN, HDPG_Q15_WFRAC_MAX);
        if (f < 0)
            return HDPG_ERR_VALUE;
        lp->c_frac[j] = (int8_t)f;
        const double scale = ldexp(1.0, f);
        for (int d = 0; d < D; d++)
            lp->Ct_q[(size_t)j * D + d] = sat16(rint((double)C[d] * scale));
    }
    /* weights_to_q15: F_m from max |W| 2^-20, then a rounding shift (round half
     * up) or an exact left shift, saturated */
    int64_t big = 0;
    for (int d = 0; d < D; d++) {
        const int64_t a = lp->st.W_re[d] < 0 ? -(int64_t)lp->st.W_re[d] : lp->st.W_re[d];
        const int64_t b = lp->st.W_im[d] < 0 ? -(int64_t)lp->st.W_im[d] : lp->st.W_im[d];
        big = a > big ? a : big;
        big = b > big ? b : big;
    }
    const int f = frac_bits(ldexp((double)big, -Q15_W_FRAC), HDPG_Q15_WFRAC_MIN,
                            HDPG_Q15_WFRAC_MAX);
    if (f < 0)
        return HDPG_ERR_VALUE;
    for (int d = 0; d < D; d++) {
        for (int part = 0; part < 2; part++) {
            const int64_t w = part ? lp->st.W_im[d] : lp->st.W_re[d];
            int64_t x;
            if (f <= Q15_W_FRAC) {
                const int s = Q15_W_FRAC - f;
                const int64_t y = s ? w + ((int64_t)1 << (s - 1)) : w;
                x = s ? (y >= 0 ? y >> s : ~(~y >> s)) : w; /* floor(y / 2^s), portably */
            } else {
                x = w * ((int64_t)1 << (f - Q15_W_FRAC));
            }
            (part ? lp->M_im_q : lp->M_re_q)[d] = sat16((double)x);
        }
    }
    lp->qm.m_frac = f;
    for (int k = 0; k < n; k++) {
        lp->obs_mean64[k] = (double)lp->st.obs_mean32[k];
        lp->obs_inv_std64[k] = (double)lp->st.obs_inv_std32[k];
    }
    return hdpg_q15_model_check(&lp->qm);
}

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
    if (c->learn.precision == HDPG_LEARN_Q15) {
        hdpg_q15_model *q = &lp->qm;
        q->n = n; q->D = D; q->m = m;
        q->c_frac = lp->c_frac; q->obs_clip = c->obs_clip;
        q->obs_mean = lp->obs_mean64; q->obs_inv_std = lp->obs_inv_std64;
        q->H = lp->H_q; q->B = lp->B_q; q->Ct = lp->Ct_q;
        q->M_re = lp->M_re_q; q->M_im = lp->M_im_q;
        q->gen_seed = 0; q->gen_mult = 0;
        s = quantize_projection(lp, c, proj.key, c->draw_projection ? NULL : H,
                                c->draw_projection ? NULL : B);
        if (s == HDPG_OK)
            s = quantize_policy(lp);
        if (s != HDPG_OK)
            return s;
    } else if (c->draw_projection) {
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
/* hdpg_act_f32 of one observation under the current model; in int16 hdpg_act_q15
 * (s: s_q, int16) or, with cos_P non-NULL, hdpg_act_encode_q15 and its rows as
 * cos_q 2^-15, sin_q 2^-15 (the host's int16 sampler). */
static hdpg_status forward(hdpg_loop *lp, float *mu, float *V, void *s, float *cos_P,
                           float *sin_P, const double *obs)
{
    const hdpg_learn_config *l = &lp->cfg.learn;
    if (l->precision != HDPG_LEARN_Q15)
        return hdpg_act_f32(mu, V, (float *)s, cos_P, sin_P, obs, lp->st.obs_mean32,
                            lp->st.obs_inv_std32, (float)lp->cfg.obs_clip, lp->H, lp->B,
                            lp->st.Ct, lp->st.M_re, lp->st.M_im, 1, l->n, l->D, l->m);
    int32_t *mu_q = lp->mu_q, *V_q = lp->mu_q + l->m;
    hdpg_status st;
    if (cos_P) {
        st = hdpg_act_encode_q15(mu_q, V_q, (int16_t *)s, lp->cos_q1, lp->sin_q1, lp->acc,
                                 &lp->qm, obs, 1);
        for (int d = 0; st == HDPG_OK && d < l->D; d++) {
            cos_P[d] = (float)lp->cos_q1[d] * 0x1p-15f;
            sin_P[d] = (float)lp->sin_q1[d] * 0x1p-15f;
        }
    } else {
        st = hdpg_act_q15(mu_q, V_q, (int16_t *)s, lp->acc, &lp->qm, obs, 1);
    }
    if (st != HDPG_OK)
        return st;
    for (int j = 0; j < l->m; j++)
        mu[j] = (float)(mu_q[j] * 0x1p-16);
    *V = (float)(*V_q * 0x1p-16);
    return HDPG_OK;
}

hdpg_status hdpg_loop_act(hdpg_loop *lp, float *action, const double *obs)
{
    CHECK(lp && action && obs, HDPG_ERR_NULL);
    CHECK(!lp->pending, HDPG_ERR_VALUE);
    if (lp->raw_obs32)
        for (int k = 0; k < lp->cfg.learn.n; k++)
            CHECK(isnan(obs[k]) || (double)(float)obs[k] == obs[k], HDPG_ERR_VALUE);
    const int n = lp->cfg.learn.n, m = lp->cfg.learn.m, D = lp->cfg.learn.D;
    const int q15 = lp->cfg.learn.precision == HDPG_LEARN_Q15;
    const size_t t = (size_t)lp->t, row = lp->cfg.learn.reencode ? 0 : t;
    float *cos_P = lp->cos_P ? lp->cos_P + row * D : NULL;
    float *sin_P = lp->sin_P ? lp->sin_P + row * D : NULL;
    hdpg_status s = forward(lp, lp->mu, lp->values + t,
                            q15 ? (void *)(lp->s_q + t * n) : (void *)(lp->s + t * n),
                            cos_P, sin_P, obs);
    if (s != HDPG_OK)
        return s;
    if (lp->raw_obs32)
        for (int k = 0; k < n; k++)
            lp->raw_obs32[t * n + k] = (float)obs[k];
    else
        memcpy(lp->raw_obs + t * n, obs, (size_t)n * sizeof(double));
    double sq = 0.0, log_sigma = 0.0;
    for (int j = 0; j < m; j++) {
        const double eps = hdpg_rng_normal(&lp->noise_rng);
        const double sigma = lp->cfg.learn.math == HDPG_MATH_PORTABLE
                           ? hdpg_exp(lp->st.log_sigma[j]) : exp(lp->st.log_sigma[j]);
        const float a = lp->mu[j] + (float)(eps * sigma);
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
    const int q15 = lp->cfg.learn.precision == HDPG_LEARN_Q15;
    hdpg_status s = forward(lp, lp->mu1, &v, q15 ? (void *)lp->s1_q : (void *)lp->s1,
                            q15 ? NULL : lp->cos1, q15 ? NULL : lp->sin1, obs);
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
    if (l->reencode && l->precision == HDPG_LEARN_Q15) {
        b.S_q = lp->s_q; b.H_q = lp->H_q; b.B_q = lp->B_q;
        b.phase_shift = 32 - lp->qm.s_frac - lp->qm.h_frac;
    } else if (l->reencode) {
        b.S = lp->s; b.H = lp->H; b.B = lp->B;
    } else {
        b.cos_P = lp->cos_P; b.sin_P = lp->sin_P;
    }
    b.actions = lp->actions; b.logp = lp->logp; b.values = lp->values;
    b.rewards = lp->rewards;
    b.terminated = lp->terminated; b.truncated = lp->truncated;
    b.trunc_values = lp->trunc_values; b.last_values = &lp->last_value;
    b.raw_obs = lp->raw_obs;
    b.raw_obs32 = lp->raw_obs32;
    b.merged_rows = 0;
    const double before = (double)(lp->steps - T);
    double progress = lp->cfg.total_steps > 0 ? before / lp->cfg.total_steps : 0.0;
    progress = progress > 1.0 ? 1.0 : progress;
    hdpg_status s = hdpg_learn_update(&lp->st, l, &b, lp->scratch, progress, &lp->stats);
    if (s == HDPG_OK && l->precision == HDPG_LEARN_Q15)
        s = quantize_policy(lp);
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

/* ---- the policy as a model blob (hdpg_model.h, version 1) ------------------------ */
/* A pass over the payload: counts its bytes, runs its CRC-32, and (write non-NULL)
 * hands them on in pieces; the zero padding that starts each array at a multiple
 * of 8 from the blob's start is part of it. */
typedef struct {
    hdpg_write_fn write; /* NULL: count and checksum only */
    void *ctx;
    size_t off;          /* from the blob's start */
    uint32_t crc;
    int failed;
} blob_pass;

static void emit(blob_pass *w, const void *src, size_t len)
{
    w->crc = hdpg_crc32(w->crc, src, len);
    if (w->write && !w->failed && len)
        w->failed = w->write(w->ctx, src, len) != 0;
    w->off += len;
}

static void pad8(blob_pass *w)
{
    static const unsigned char zeros[8];
    if (w->off % 8)
        emit(w, zeros, 8 - w->off % 8);
}

static void put(blob_pass *w, const void *src, size_t len)
{
    pad8(w);
    emit(w, src, len);
}

static void put_f64_of_f32(blob_pass *w, const float *src, int len)
{
    pad8(w);
    for (int i = 0; i < len; i++) {
        const double v = (double)src[i];
        emit(w, &v, 8);
    }
}

static void le16(unsigned char *p, uint16_t v)
{
    p[0] = (unsigned char)v;
    p[1] = (unsigned char)(v >> 8);
}

static void le32(unsigned char *p, uint32_t v)
{
    for (int i = 0; i < 4; i++)
        p[i] = (unsigned char)(v >> (8 * i));
}

static void put_payload(const hdpg_loop *lp, blob_pass *w)
{
    const hdpg_learn_config *l = &lp->cfg.learn;
    const size_t n = (size_t)l->n, m = (size_t)l->m, D = (size_t)l->D;
    if (l->precision == HDPG_LEARN_Q15) {
        put(w, lp->obs_mean64, n * 8);
        put(w, lp->obs_inv_std64, n * 8);
        put_f64_of_f32(w, lp->act_low, (int)m);
        put_f64_of_f32(w, lp->act_high, (int)m);
        put(w, lp->c_frac, m);
        put(w, lp->H_q, n * D * 2);
        put(w, lp->B_q, D * 2);
        put(w, lp->Ct_q, m * D * 2);
        put(w, lp->M_re_q, D * 2);
        put(w, lp->M_im_q, D * 2);
    } else {
        put(w, lp->st.obs_mean32, n * 4);
        put(w, lp->st.obs_inv_std32, n * 4);
        put_f64_of_f32(w, lp->act_low, (int)m);
        put_f64_of_f32(w, lp->act_high, (int)m);
        put(w, lp->H, n * D * 4);
        put(w, lp->B, D * 4);
        put(w, lp->st.Ct, m * D * 4);
        put(w, lp->st.M_re, D * 4);
        put(w, lp->st.M_im, D * 4);
    }
    pad8(w);
}

size_t hdpg_loop_model_bytes(const hdpg_loop *lp)
{
    if (!lp)
        return 0;
    blob_pass w = {NULL, NULL, HDPG_MODEL_HEADER_SIZE, 0, 0};
    put_payload(lp, &w);
    return w.off;
}

hdpg_status hdpg_loop_save_model(const hdpg_loop *lp, hdpg_write_fn write, void *ctx)
{
    CHECK(lp && write, HDPG_ERR_NULL);
    blob_pass w = {NULL, NULL, HDPG_MODEL_HEADER_SIZE, 0, 0};
    put_payload(lp, &w); /* the payload's size and CRC first: they are in the header */
    const int q15 = lp->cfg.learn.precision == HDPG_LEARN_Q15;
    unsigned char h[HDPG_MODEL_HEADER_SIZE] = {0};
    memcpy(h, HDPG_MODEL_MAGIC, 8);
    le16(h + 8, HDPG_MODEL_VERSION);
    le16(h + 10, HDPG_MODEL_HEADER_SIZE);
    h[12] = q15 ? HDPG_PRECISION_INT16 : HDPG_PRECISION_FLOAT32;
    h[13] = HDPG_MODEL_FLAG_CRITIC | HDPG_MODEL_FLAG_BOUNDS;
    h[14] = q15 ? HDPG_Q15_LUT_BITS : 0;
    h[15] = q15 ? HDPG_Q15_OUT_FRAC : 0;
    le32(h + 16, (uint32_t)lp->cfg.learn.n);
    le32(h + 20, (uint32_t)lp->cfg.learn.D);
    le32(h + 24, (uint32_t)lp->cfg.learn.m);
    if (q15) {
        h[28] = (unsigned char)lp->qm.s_frac;
        h[29] = (unsigned char)lp->qm.h_frac;
        h[30] = (unsigned char)lp->qm.m_frac;
    }
    /* float32: the obs_clip its act compares in (what `hdpg export` writes) */
    const double clip = q15 ? lp->cfg.obs_clip : (double)(float)lp->cfg.obs_clip;
    memcpy(h + 32, &clip, 8);
    le32(h + 40, (uint32_t)(w.off - HDPG_MODEL_HEADER_SIZE));
    le32(h + 44, w.crc);
    le32(h + 60, hdpg_crc32(0, h, 60));
    CHECK(write(ctx, h, sizeof h) == 0, HDPG_ERR_VALUE);
    blob_pass out = {write, ctx, HDPG_MODEL_HEADER_SIZE, 0, 0};
    put_payload(lp, &out);
    return out.failed ? HDPG_ERR_VALUE : HDPG_OK;
}

typedef struct {
    unsigned char *p;
    size_t len;
} buf_sink;

static int to_buf(void *ctx, const void *data, size_t len)
{
    buf_sink *b = ctx;
    memcpy(b->p + b->len, data, len);
    b->len += len;
    return 0;
}

hdpg_status hdpg_loop_write_model(const hdpg_loop *lp, void *buf, size_t size, size_t *written)
{
    CHECK(lp && buf, HDPG_ERR_NULL);
    CHECK(size >= hdpg_loop_model_bytes(lp), HDPG_ERR_SIZE);
    buf_sink b = {buf, 0};
    const hdpg_status s = hdpg_loop_save_model(lp, to_buf, &b);
    if (s == HDPG_OK && written)
        *written = b.len;
    return s;
}
