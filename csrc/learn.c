/*
 * learn.c -- one HDPG update from a full batch (hdpg_learn.h): the returns
 * and advantages, the actor's clipped-gradient epochs with Adam, the critic's
 * eq. 6 passes (float32 or int16), the observation statistics, sigma's
 * schedule. The NumPy reference it is tested against is hdpg/reference_update.py.
 *
 * cfg.math picks whose exp, log and pow run (libm's or hdpg_math.h's); with
 * HDPG_MATH_LIBM every call is the libm call it always was. cfg.reencode keeps
 * the batch as observations and encodes a row where a phase reads it (the
 * *_enc kernels and hdpg_actor_grad_ex), with the same sums in the same order.
 */
#include <math.h>
#include <string.h>

#include "hdpg_internal.h"
#include "hdpg_learn.h"
#include "hdpg_math.h"
#include "hdpg_q15.h"

#define W_FRAC 20      /* the int16 critic's master copy: M / D in Q20 */
#define R_FRAC 16      /* targets in Q15.16 */
#define STEP_FRAC 30   /* beta / D in Q30 */
#define STD_EPS 1e-8   /* the running statistics' epsilon (normaliser, rewards) */
#define ADV_EPS 1e-8   /* advantage normalisation: (A - mean) / (std + eps) */
#define ALIGN 64

#define CHECK(cond, status) do { if (!(cond)) return (status); } while (0)

/* ---- exp, log, pow: the platform's or the portable ones (cfg.math) ---------- */
static double m_exp(const hdpg_learn_config *c, double x)
{
    return c->math == HDPG_MATH_PORTABLE ? hdpg_exp(x) : exp(x);
}

static double m_log(const hdpg_learn_config *c, double x)
{
    return c->math == HDPG_MATH_PORTABLE ? hdpg_log(x) : log(x);
}

static double m_pow(const hdpg_learn_config *c, double x, double y)
{
    return c->math == HDPG_MATH_PORTABLE ? hdpg_pow(x, y) : pow(x, y);
}

/* ---- the scratch block: one layout, computed by one function ------------- */
typedef struct {
    double *ret, *adv, *rew, *tmp;  /* N each */
    float *adv32, *targets, *logp_new, *V;  /* N each */
    int64_t *plan;                  /* N x critic_epochs (shuffled critic); reencode: N */
    int64_t *perm;                  /* N (the actor's order of one epoch) */
    float *grad, *gls, *grad_scratch;
    float *M_re, *M_im;             /* D each: the int16 critic's float values */
    int16_t *cos_q, *sin_q;         /* N x D each (int16 training) */
    int32_t *R_q;                   /* N */
    float *enc_actor, *enc_critic;  /* reencode: 2 D each, a row's cos P and sin P
                                       (int16: enc_actor D, a row's X; no enc_critic) */
    int16_t *row_actor, *row_critic; /* reencode, int16: 2 D each, a row's cos_q and sin_q */
    uint64_t *plan_counter;         /* reencode: the generator's counter at the critic's orders */
} scratch_t;

/* The most rows a minibatch of a batch of at most N rows has: np.array_split
 * into n_mb = rint(N / size) chunks (1..N), so ceil(N / n_mb) <= 1.5 size + 1. */
static size_t max_minibatch(size_t N, int size)
{
    const size_t bound = (size_t)size + (size_t)size / 2 + 2;
    return N < bound ? N : bound;
}

static size_t round_up(size_t x) { return (x + ALIGN - 1) / ALIGN * ALIGN; }

/* Lays scratch_t over `base` (NULL: only sizes it); returns the bytes used. */
static size_t layout(scratch_t *s, const hdpg_learn_config *c, void *base)
{
    const size_t N = (size_t)c->T_max * c->K, D = (size_t)c->D, m = (size_t)c->m;
    const int q15 = c->precision == HDPG_LEARN_Q15;
    size_t off = 0;
    char *p = (char *)base;
#define TAKE(field, type, count)                                       \
    do {                                                               \
        s->field = base ? (type *)(void *)(p + off) : NULL;            \
        off += round_up((count) * sizeof(type));                       \
    } while (0)
    if (c->reencode) {
        /* what is not read is not kept: in int16 neither the critic's float rows
         * nor V (its fit is not computed), and the targets are quantised as read */
        const size_t mb = max_minibatch(N, c->minibatch_size);
        const size_t tmp = c->reward_scale || c->critic_target == HDPG_TARGET_MC ? N : 1;
        if (q15) {
            /* the returns and advantages live in prepare only (no fit to compute
             * in finish): over the orders, which prepare does not write */
            const size_t plan = c->critic_shuffle ? N : 1;
            TAKE(plan, int64_t, plan); TAKE(perm, int64_t, N);
            s->ret = base ? (double *)(void *)s->plan : NULL;
            s->adv = base ? s->ret + N : NULL;
            if ((plan + N) * sizeof(int64_t) < 2 * N * sizeof(double))
                off += round_up(N * sizeof(double));  /* plan is 1: adv past perm */
        } else {
            TAKE(ret, double, N); TAKE(adv, double, N);
        }
        TAKE(rew, double, c->reward_scale ? N : 1); TAKE(tmp, double, tmp);
        TAKE(adv32, float, N); TAKE(targets, float, N); TAKE(logp_new, float, mb);
        TAKE(V, float, q15 ? 0 : N);
        if (!q15) {
            TAKE(plan, int64_t, c->critic_shuffle ? N : 1); TAKE(perm, int64_t, N);
        }
        TAKE(grad, float, m * D); TAKE(gls, float, m);
        TAKE(grad_scratch, float, (size_t)hdpg_actor_grad_scratch_f32((int)mb, (int)m));
        TAKE(enc_actor, float, q15 ? D : 2 * D); TAKE(enc_critic, float, q15 ? 1 : 2 * D);
        TAKE(row_actor, int16_t, q15 ? 2 * D : 0); TAKE(row_critic, int16_t, q15 ? 2 * D : 0);
        TAKE(plan_counter, uint64_t, 1);
        s->M_re = s->M_im = NULL;
        s->cos_q = s->sin_q = NULL;
        s->R_q = NULL;
        return off;
    }
    s->enc_actor = s->enc_critic = NULL;
    s->row_actor = s->row_critic = NULL;
    s->plan_counter = NULL;
    TAKE(ret, double, N); TAKE(adv, double, N); TAKE(rew, double, N); TAKE(tmp, double, N);
    TAKE(adv32, float, N); TAKE(targets, float, N); TAKE(logp_new, float, N); TAKE(V, float, N);
    TAKE(plan, int64_t, c->critic_shuffle ? N * (size_t)c->critic_epochs : 1);
    TAKE(perm, int64_t, N);
    TAKE(grad, float, m * D); TAKE(gls, float, m);
    TAKE(grad_scratch, float, (size_t)hdpg_actor_grad_scratch_f32((int)N, (int)m));
    TAKE(M_re, float, D); TAKE(M_im, float, D);
    TAKE(cos_q, int16_t, q15 ? N * D : 1); TAKE(sin_q, int16_t, q15 ? N * D : 1);
    TAKE(R_q, int32_t, q15 ? N : 1);
#undef TAKE
    return off;
}

hdpg_status hdpg_learn_check(const hdpg_learn_config *c)
{
    CHECK(c, HDPG_ERR_NULL);
    CHECK(c->n >= 1 && c->m >= 1 && c->m <= HDPG_MAX_ACT && c->D >= 1 && c->K >= 1 &&
          c->T_max >= 1 && c->epochs >= 1 && c->minibatch_size >= 1 && c->critic_epochs >= 1,
          HDPG_ERR_SIZE);
    CHECK((double)c->T_max * c->K <= 2147483647.0 / (c->critic_epochs + 1), HDPG_ERR_SIZE);
    CHECK(c->precision == HDPG_LEARN_F32 || c->precision == HDPG_LEARN_Q15, HDPG_ERR_VALUE);
    CHECK(c->precision == HDPG_LEARN_F32 || (c->D <= (1 << 15) && c->normalize_obs),
          HDPG_ERR_VALUE);
    CHECK(c->gamma >= 0 && c->gamma <= 1 && c->gae_lambda >= 0 && c->gae_lambda <= 1,
          HDPG_ERR_VALUE);
    CHECK(c->critic_target == HDPG_TARGET_GAE || c->critic_target == HDPG_TARGET_MC,
          HDPG_ERR_VALUE);
    CHECK(c->optimizer == HDPG_OPT_ADAM || c->optimizer == HDPG_OPT_SGD, HDPG_ERR_VALUE);
    CHECK(c->sigma_mode == HDPG_SIGMA_SCHEDULE || c->sigma_mode == HDPG_SIGMA_LEARNED,
          HDPG_ERR_VALUE);
    CHECK(c->clip_eps > 0 && c->lr > 0 && isfinite(c->lr_sigma_power) && c->reward_clip > 0,
          HDPG_ERR_VALUE);
    CHECK(c->adam_beta1 >= 0 && c->adam_beta1 < 1 && c->adam_beta2 >= 0 &&
          c->adam_beta2 < 1 && c->adam_eps > 0, HDPG_ERR_VALUE);
    CHECK(c->target_kl >= 0 && c->sigma_init > 0 && c->sigma_min > 0 &&
          c->sigma_min <= c->sigma_init && c->sigma_half_life >= 0 && c->log_sigma_lr > 0,
          HDPG_ERR_VALUE);
    CHECK(c->critic_beta > 0 && c->critic_beta <= 1, HDPG_ERR_VALUE);
    CHECK(c->reencode == 0 || c->reencode == 1, HDPG_ERR_VALUE);
    CHECK(c->math == HDPG_MATH_LIBM || c->math == HDPG_MATH_PORTABLE, HDPG_ERR_VALUE);
    return HDPG_OK;
}

size_t hdpg_learn_scratch_bytes(const hdpg_learn_config *c)
{
    scratch_t s;
    return hdpg_learn_check(c) == HDPG_OK ? layout(&s, c, NULL) : 0;
}

/* ---- the state as one block (a firmware's) ------------------------------- */
static size_t state_layout(hdpg_learn_state *st, const hdpg_learn_config *c, void *base)
{
    const size_t D = (size_t)c->D, m = (size_t)c->m, n = (size_t)c->n, K = (size_t)c->K;
    const int q15 = c->precision == HDPG_LEARN_Q15;
    size_t off = 0;
    char *p = (char *)base;
#define TAKE(field, type, count)                                       \
    do {                                                               \
        st->field = base ? (type *)(void *)(p + off) : NULL;           \
        off += ((count) * sizeof(type) + 7) / 8 * 8;                   \
    } while (0)
    TAKE(Ct, float, m * D); TAKE(adam_m, float, m * D); TAKE(adam_v, float, m * D);
    TAKE(log_sigma, double, m); TAKE(sigma, float, m);
    TAKE(sigma_m, double, m); TAKE(sigma_v, double, m); TAKE(steps, int64_t, 2);
    TAKE(M_re, float, q15 ? 0 : D); TAKE(M_im, float, q15 ? 0 : D);
    TAKE(W_re, int32_t, q15 ? D : 0); TAKE(W_im, int32_t, q15 ? D : 0);
    TAKE(obs_mean, double, n); TAKE(obs_var, double, n); TAKE(obs_count, double, 1);
    TAKE(obs_mean32, float, n); TAKE(obs_inv_std32, float, n);
    TAKE(ret_running, double, K); TAKE(ret_stats, double, 3);
    TAKE(rng, hdpg_rng, 1);
#undef TAKE
    if (base) {
        if (q15)
            st->M_re = st->M_im = NULL;
        else
            st->W_re = st->W_im = NULL;
    }
    return off;
}

size_t hdpg_learn_state_bytes(const hdpg_learn_config *c)
{
    hdpg_learn_state st;
    return hdpg_learn_check(c) == HDPG_OK ? state_layout(&st, c, NULL) : 0;
}

hdpg_status hdpg_learn_state_layout(hdpg_learn_state *st, const hdpg_learn_config *c,
                                    void *mem, uint64_t key)
{
    CHECK(st && mem, HDPG_ERR_NULL);
    hdpg_status s = hdpg_learn_check(c);
    if (s != HDPG_OK)
        return s;
    memset(mem, 0, state_layout(st, c, NULL));
    state_layout(st, c, mem);
    for (int j = 0; j < c->m; j++) {
        st->log_sigma[j] = m_log(c, c->sigma_init);
        st->sigma[j] = (float)c->sigma_init;
    }
    for (int j = 0; j < c->n; j++) {
        st->obs_var[j] = 1.0;
        st->obs_inv_std32[j] = 1.0f;
    }
    st->ret_stats[1] = 1.0;
    st->rng->key = key;
    st->rng->counter = 0;
    return HDPG_OK;
}

/* ---- sigma ------------------------------------------------------------------ */
static void set_sigma(hdpg_learn_state *st, const hdpg_learn_config *c, double s)
{
    s = s > c->sigma_min ? s : c->sigma_min;
    for (int j = 0; j < c->m; j++) {
        st->log_sigma[j] = m_log(c, s);
        st->sigma[j] = (float)s;
    }
}

hdpg_status hdpg_learn_begin_batch(hdpg_learn_state *st, const hdpg_learn_config *c,
                                   double steps)
{
    CHECK(st && c && st->log_sigma && st->sigma, HDPG_ERR_NULL);
    if (c->sigma_mode != HDPG_SIGMA_SCHEDULE)
        return HDPG_OK;
    double s = c->sigma_init;
    if (c->sigma_half_life > 0) {
        s = c->sigma_init * m_pow(c, 0.5, steps / c->sigma_half_life);
        s = s > c->sigma_min ? s : c->sigma_min;
    }
    set_sigma(st, c, s);
    return HDPG_OK;
}

/* ---- helpers ------------------------------------------------------------------ */
static double mean_of(const double *x, int N)
{
    double s = 0.0;
    for (int i = 0; i < N; i++)
        s += x[i];
    return s / N;
}

/* Var(x) and Var(x - y) by two passes each (population variances). */
static double explained_variance(const double *targets, const float *values, int N)
{
    const double mt = mean_of(targets, N);
    double vt = 0.0, md = 0.0, vd = 0.0;
    for (int i = 0; i < N; i++)
        vt += (targets[i] - mt) * (targets[i] - mt);
    vt /= N;
    for (int i = 0; i < N; i++)
        md += targets[i] - (double)values[i];
    md /= N;
    for (int i = 0; i < N; i++) {
        const double d = targets[i] - (double)values[i] - md;
        vd += d * d;
    }
    vd /= N;
    return vt > 0 ? 1.0 - vd / vt : NAN;
}

/* What every phase does first: check the config, the batch and the state, then
 * lay the scratch block out as *sp. */
static hdpg_status open_phase(scratch_t *sp, const hdpg_learn_state *st,
                              const hdpg_learn_config *c, const hdpg_batch *b, void *scratch)
{
    CHECK(st && c && b && scratch, HDPG_ERR_NULL);
    hdpg_status s = hdpg_learn_check(c);
    if (s != HDPG_OK)
        return s;
    CHECK(b->T >= 1 && b->T <= c->T_max, HDPG_ERR_SIZE);
    CHECK(b->merged_rows >= 0 && b->merged_rows <= b->T * c->K, HDPG_ERR_SIZE);
    const int q15 = c->precision == HDPG_LEARN_Q15;
    CHECK((!c->reencode ? b->cos_P && b->sin_P
           : q15 ? b->S_q && b->H_q && b->B_q : b->S && b->H && b->B) && b->actions &&
          b->logp && b->values && b->rewards &&
          b->terminated && b->truncated && b->trunc_values && b->last_values &&
          (b->raw_obs || b->raw_obs32 || !c->normalize_obs), HDPG_ERR_NULL);
    CHECK(st->Ct && st->adam_m && st->adam_v && st->log_sigma && st->sigma && st->sigma_m &&
          st->sigma_v && st->steps && st->obs_mean && st->obs_var && st->obs_count &&
          st->obs_mean32 && st->obs_inv_std32 && st->ret_running && st->ret_stats && st->rng,
          HDPG_ERR_NULL);
    if (q15)
        CHECK(st->W_re && st->W_im, HDPG_ERR_NULL);
    else
        CHECK(st->M_re && st->M_im, HDPG_ERR_NULL);
    if (q15 && c->reencode)
        CHECK(b->phase_shift >= 0 && b->phase_shift <= 31, HDPG_ERR_VALUE);
    layout(sp, c, scratch);
    return HDPG_OK;
}

/* The re-encoder of the batch's rows (cfg.reencode); row: the int16 row's
 * scratch (2 D), used in int16 only. */
static hdpg_row_encoder row_encoder(const hdpg_learn_config *c, const hdpg_batch *b,
                                    int16_t *row)
{
    hdpg_row_encoder e;
    memset(&e, 0, sizeof e);
    e.n = c->n;
    e.D = c->D;
    if (c->precision == HDPG_LEARN_Q15) {
        e.S_q = b->S_q; e.H_q = b->H_q; e.B_q = b->B_q; e.phase_shift = b->phase_shift;
        e.cos_q = row; e.sin_q = row + c->D;
    } else {
        e.S = b->S; e.H = b->H; e.B = b->B;
    }
    return e;
}

/* ---- phase 1: rewards, returns, advantages, the critic's orders ---------------- */
hdpg_status hdpg_learn_prepare(hdpg_learn_state *st, const hdpg_learn_config *c,
                               const hdpg_batch *b, void *scratch, hdpg_learn_stats *out)
{
    scratch_t s;
    hdpg_status status = open_phase(&s, st, c, b, scratch);
    if (status != HDPG_OK)
        return status;
    CHECK(out, HDPG_ERR_NULL);
    const int T = b->T, K = c->K, N = T * K;
    const double *rewards = b->rewards;
    out->reward_std = NAN;
    if (c->reward_scale) {
        /* Each env's running discounted return after every step (0 after an
         * episode's end), merged into their statistics before the batch is
         * divided by their std. */
        for (int k = 0; k < K; k++) {
            double acc = st->ret_running[k];
            for (int t = 0; t < T; t++) {
                const size_t i = (size_t)t * K + k;
                acc = acc * c->gamma + b->rewards[i];
                s.tmp[i] = acc;
                if (b->terminated[i] || b->truncated[i])
                    acc = 0.0;
            }
            st->ret_running[k] = acc;
        }
        hdpg_stats_merge(&st->ret_stats[0], &st->ret_stats[1], &st->ret_stats[2], NULL, NULL,
                         s.tmp, STD_EPS, N, 1);
        const double std = sqrt(st->ret_stats[1] + STD_EPS);
        for (int i = 0; i < N; i++) {
            const double r = b->rewards[i] / std;
            s.rew[i] = r < -c->reward_clip ? -c->reward_clip
                     : r > c->reward_clip ? c->reward_clip : r;
        }
        rewards = s.rew;
        out->reward_std = std;
    }
    hdpg_gae(s.ret, s.adv, rewards, b->values, b->terminated, b->truncated, b->trunc_values,
             b->last_values, c->gamma, c->gae_lambda, T, K);
    if (c->critic_target == HDPG_TARGET_MC && c->gae_lambda != 1.0)
        hdpg_gae(s.ret, s.tmp, rewards, b->values, b->terminated, b->truncated,
                 b->trunc_values, b->last_values, c->gamma, 1.0, T, K);
    out->explained_variance = explained_variance(s.ret, b->values, N);
    if (c->norm_adv) {
        const double mean = mean_of(s.adv, N);
        double q = 0.0;
        for (int i = 0; i < N; i++)
            q += (s.adv[i] - mean) * (s.adv[i] - mean);
        const double std = sqrt(q / N);
        for (int i = 0; i < N; i++)
            s.adv[i] = (s.adv[i] - mean) / (std + ADV_EPS);
    }
    for (int i = 0; i < N; i++) {
        s.adv32[i] = (float)s.adv[i];
        s.targets[i] = (float)s.ret[i];
    }
    /* The critic's orders are drawn before the actor's, so that the stream does
     * not depend on which phase runs first. */
    if (c->critic_shuffle && c->reencode) {
        /* The same words, drawn again epoch by epoch in the critic's phase:
         * hdpg_rng_permutation of N takes N - 1 words. */
        *s.plan_counter = st->rng->counter;
        st->rng->counter += (uint64_t)c->critic_epochs * (uint64_t)(N - 1);
    } else if (c->critic_shuffle) {
        for (int e = 0; e < c->critic_epochs; e++)
            hdpg_rng_permutation(s.plan + (size_t)e * N, st->rng, N);
    }
    return HDPG_OK;
}

/* ---- phase 2: the actor -------------------------------------------------------- */
static void adam_f32(float *param, float *m, float *v, const float *g, size_t len,
                     const hdpg_learn_config *c, int64_t t, double lr)
{
    const float b1 = (float)c->adam_beta1, b1c = (float)(1.0 - c->adam_beta1);
    const float b2 = (float)c->adam_beta2, b2c = (float)(1.0 - c->adam_beta2);
    const float eps = (float)c->adam_eps;
    const float step = (float)(lr * sqrt(1.0 - m_pow(c, c->adam_beta2, (double)t)) /
                               (1.0 - m_pow(c, c->adam_beta1, (double)t)));
    for (size_t i = 0; i < len; i++) {
        m[i] = m[i] * b1 + b1c * g[i];
        v[i] = v[i] * b2 + g[i] * g[i] * b2c;
        param[i] -= m[i] / (sqrtf(v[i]) + eps) * step;
    }
}

static void adam_f64(double *param, double *m, double *v, const float *g, int len,
                     const hdpg_learn_config *c, int64_t t, double lr)
{
    const double b1 = c->adam_beta1, b2 = c->adam_beta2;
    const double step =
        lr * sqrt(1.0 - m_pow(c, b2, (double)t)) / (1.0 - m_pow(c, b1, (double)t));
    for (int i = 0; i < len; i++) {
        const double gi = (double)g[i];
        m[i] = m[i] * b1 + (1.0 - b1) * gi;
        v[i] = v[i] * b2 + gi * gi * (1.0 - b2);
        param[i] -= m[i] / (sqrt(v[i]) + c->adam_eps) * step;
    }
}

hdpg_status hdpg_learn_actor(hdpg_learn_state *st, const hdpg_learn_config *c,
                             const hdpg_batch *b, void *scratch, double progress,
                             hdpg_learn_stats *out)
{
    scratch_t s;
    hdpg_status status = open_phase(&s, st, c, b, scratch);
    if (status != HDPG_OK)
        return status;
    CHECK(out, HDPG_ERR_NULL);
    const int N = b->T * c->K, D = c->D, m = c->m;
    const int learned = c->sigma_mode == HDPG_SIGMA_LEARNED;
    int n_mb = (int)rint((double)N / c->minibatch_size);
    n_mb = n_mb < 1 ? 1 : n_mb > N ? N : n_mb;
    double sig_mean = 0.0;
    for (int j = 0; j < m; j++)
        sig_mean += m_exp(c, st->log_sigma[j]);
    const double sig_ratio = sig_mean / m / c->sigma_init;
    const double lr = c->lr * m_pow(c, sig_ratio, c->lr_sigma_power) *
                      (c->lr_anneal ? 1.0 - progress : 1.0);
    const double log_floor = m_log(c, c->sigma_min);
    const hdpg_fn1 exp_fn = c->math == HDPG_MATH_PORTABLE ? hdpg_exp : exp;
    const hdpg_fn1 log_fn = c->math == HDPG_MATH_PORTABLE ? hdpg_log : log;
    const size_t mb_max = max_minibatch((size_t)c->T_max * c->K, c->minibatch_size);
    const hdpg_row_encoder enc_rows = row_encoder(c, b, s.row_actor);
    double loss = 0.0, kl_epoch = 0.0, clip_epoch = 0.0;
    int epochs_run = 0;
    for (int e = 0; e < c->epochs; e++) {
        hdpg_rng_permutation(s.perm, st->rng, N);
        double kl_sum = 0.0, clip_sum = 0.0;
        /* np.array_split's chunks: the first N % n_mb hold one more row. */
        const int q = N / n_mb, extra = N % n_mb;
        int start = 0;
        for (int mb = 0; mb < n_mb; mb++) {
            const int k = q + (mb < extra);
            const int64_t *idx = s.perm + start;
            start += k;
            if (c->reencode && (size_t)k > mb_max)
                return HDPG_ERR_SIZE; /* cannot be: max_minibatch bounds every chunk */
            status = hdpg_actor_grad_ex(s.grad, &loss, s.logp_new, learned ? s.gls : NULL,
                                        s.grad_scratch, s.enc_actor,
                                        c->reencode ? NULL : b->cos_P,
                                        c->reencode ? &enc_rows : NULL,
                                        b->actions, b->logp, s.adv32, st->Ct, st->sigma, idx,
                                        k, (float)c->clip_eps, exp_fn, log_fn, N, D, m);
            if (status != HDPG_OK)
                return status;
            double kl = 0.0, clipped = 0.0;
            for (int i = 0; i < k; i++) {
                const double logr = (double)s.logp_new[i] - (double)b->logp[idx[i]];
                const double r = exp_fn(logr);
                kl += (r - 1.0) - logr;
                clipped += fabs(r - 1.0) > c->clip_eps ? 1.0 : 0.0;
            }
            kl_sum += kl / k;
            clip_sum += clipped / k;
            if (c->optimizer == HDPG_OPT_ADAM) {
                st->steps[0] += 1;
                adam_f32(st->Ct, st->adam_m, st->adam_v, s.grad, (size_t)m * D, c,
                         st->steps[0], lr);
            } else {
                const float lr32 = (float)lr;
                for (size_t i = 0; i < (size_t)m * D; i++)
                    st->Ct[i] -= lr32 * s.grad[i];
            }
            if (learned) {
                st->steps[1] += 1;
                adam_f64(st->log_sigma, st->sigma_m, st->sigma_v, s.gls, m, c, st->steps[1],
                         c->log_sigma_lr);
                for (int j = 0; j < m; j++) {
                    if (st->log_sigma[j] < log_floor)
                        st->log_sigma[j] = log_floor;
                    st->sigma[j] = (float)m_exp(c, st->log_sigma[j]);
                }
            }
        }
        epochs_run++;
        kl_epoch = kl_sum / n_mb;
        clip_epoch = clip_sum / n_mb;
        if (c->target_kl > 0 && kl_epoch > c->target_kl)
            break;
    }
    out->loss = loss;
    out->approx_kl = kl_epoch;
    out->clip_frac = clip_epoch;
    out->epochs = epochs_run;
    out->lr = lr;
    return HDPG_OK;
}

/* ---- phase 3: the critic --------------------------------------------------------- */
static int32_t sat32(double x)
{
    return x < -2147483648.0 ? INT32_MIN : x > 2147483647.0 ? INT32_MAX : (int32_t)x;
}

hdpg_status hdpg_learn_critic(hdpg_learn_state *st, const hdpg_learn_config *c,
                              const hdpg_batch *b, void *scratch)
{
    scratch_t s;
    hdpg_status status = open_phase(&s, st, c, b, scratch);
    if (status != HDPG_OK)
        return status;
    const int N = b->T * c->K, D = c->D;
    const double step = rint(c->critic_beta / D * (double)(1 << STEP_FRAC));
    if (c->precision == HDPG_LEARN_Q15)
        CHECK(step >= 0 && step <= 2147483647.0, HDPG_ERR_VALUE);
    if (c->reencode && c->precision == HDPG_LEARN_Q15) {
        /* int16, re-encoded: each visited row encoded as the act path encoded it
         * (hdpg_encode_q15 of S_q), its target quantised as below, then that one
         * row's update: the rows, their order and their sums of the batch kernel
         * below, so the same bits. */
        const hdpg_row_encoder e = row_encoder(c, b, s.row_critic);
        for (int ep = 0; ep < c->critic_epochs && status == HDPG_OK; ep++) {
            if (c->critic_shuffle) {
                hdpg_rng again = {st->rng->key,
                                  *s.plan_counter + (uint64_t)ep * (uint64_t)(N - 1)};
                hdpg_rng_permutation(s.plan, &again, N);
            }
            for (int i = 0; i < N && status == HDPG_OK; i++) {
                const size_t r = c->critic_shuffle ? (size_t)s.plan[i] : (size_t)i;
                const int32_t R_q = sat32(rint((double)s.targets[r] * (double)(1 << R_FRAC)));
                status = hdpg_encode_q15(e.cos_q, e.sin_q, b->S_q + r * c->n, b->H_q, b->B_q,
                                         b->phase_shift, 1, c->n, D);
                if (status == HDPG_OK)
                    status = hdpg_critic_update_q15(st->W_re, st->W_im, e.cos_q, e.sin_q, &R_q,
                                                    NULL, (int32_t)step, W_FRAC, 1, D, 1);
            }
        }
        return status;
    }
    if (c->reencode) {
        for (int e = 0; e < c->critic_epochs && status == HDPG_OK; e++) {
            if (c->critic_shuffle) {
                hdpg_rng again = {st->rng->key,
                                  *s.plan_counter + (uint64_t)e * (uint64_t)(N - 1)};
                hdpg_rng_permutation(s.plan, &again, N);
            }
            status = hdpg_critic_update_enc_f32(st->M_re, st->M_im, s.enc_critic, b->S, b->H,
                                                b->B, s.targets,
                                                c->critic_shuffle ? s.plan : NULL,
                                                (float)c->critic_beta, N, c->n, D, N);
        }
        return status;
    }
    if (c->precision == HDPG_LEARN_F32) {
        for (int e = 0; e < c->critic_epochs && status == HDPG_OK; e++)
            status = hdpg_critic_update_f32(st->M_re, st->M_im, b->cos_P, b->sin_P, s.targets,
                                            c->critic_shuffle ? s.plan + (size_t)e * N : NULL,
                                            (float)c->critic_beta, N, D, N);
        return status;
    }
    /* int16: the batch holds cos_q 2^-15 exactly; targets in Q15.16 rounded half
     * to even and saturated; beta / D in Q30 rounded to nearest. */
    for (size_t i = 0; i < (size_t)N * D; i++) {
        s.cos_q[i] = (int16_t)(b->cos_P[i] * 32768.0f);
        s.sin_q[i] = (int16_t)(b->sin_P[i] * 32768.0f);
    }
    for (int i = 0; i < N; i++)
        s.R_q[i] = sat32(rint((double)s.targets[i] * (double)(1 << R_FRAC)));
    for (int e = 0; e < c->critic_epochs && status == HDPG_OK; e++)
        status = hdpg_critic_update_q15(st->W_re, st->W_im, s.cos_q, s.sin_q, s.R_q,
                                        c->critic_shuffle ? s.plan + (size_t)e * N : NULL,
                                        (int32_t)step, W_FRAC, N, D, N);
    return status;
}

/* ---- phase 4: the observation statistics, the critic's fit ------------------------ */
hdpg_status hdpg_learn_finish(hdpg_learn_state *st, const hdpg_learn_config *c,
                              const hdpg_batch *b, void *scratch, hdpg_learn_stats *out)
{
    scratch_t s;
    hdpg_status status = open_phase(&s, st, c, b, scratch);
    if (status != HDPG_OK)
        return status;
    CHECK(out, HDPG_ERR_NULL);
    const int N = b->T * c->K, D = c->D;
    if (c->normalize_obs) {
        const size_t first = (size_t)b->merged_rows * c->n;
        status = b->raw_obs
               ? hdpg_stats_merge(st->obs_mean, st->obs_var, st->obs_count, st->obs_mean32,
                                  st->obs_inv_std32, b->raw_obs + first, STD_EPS,
                                  N - b->merged_rows, c->n)
               : hdpg_stats_merge_f32rows(st->obs_mean, st->obs_var, st->obs_count,
                                          st->obs_mean32, st->obs_inv_std32,
                                          b->raw_obs32 + first, STD_EPS, N - b->merged_rows,
                                          c->n);
        if (status != HDPG_OK)
            return status;
    }
    if (c->reencode && c->precision == HDPG_LEARN_Q15) {
        out->explained_variance_fit = NAN; /* not computed (hdpg_learn_config.reencode) */
        return HDPG_OK;
    }
    const float *M_re = st->M_re, *M_im = st->M_im;
    if (c->precision == HDPG_LEARN_Q15) {
        const double scale = D * ldexp(1.0, -W_FRAC);
        for (int d = 0; d < D; d++) {
            s.M_re[d] = (float)(st->W_re[d] * scale);
            s.M_im[d] = (float)(st->W_im[d] * scale);
        }
        M_re = s.M_re;
        M_im = s.M_im;
    }
    status = c->reencode
           ? hdpg_critic_value_enc_f32(s.V, s.enc_critic, b->S, b->H, b->B, M_re, M_im, N,
                                       c->n, D)
           : hdpg_critic_value_f32(s.V, b->cos_P, b->sin_P, M_re, M_im, N, D);
    out->explained_variance_fit = explained_variance(s.ret, s.V, N);
    return status;
}

hdpg_status hdpg_learn_update(hdpg_learn_state *st, const hdpg_learn_config *c,
                              const hdpg_batch *b, void *scratch, double progress,
                              hdpg_learn_stats *out)
{
    hdpg_status status = hdpg_learn_prepare(st, c, b, scratch, out);
    if (status == HDPG_OK)
        status = hdpg_learn_actor(st, c, b, scratch, progress, out);
    if (status == HDPG_OK)
        status = hdpg_learn_critic(st, c, b, scratch);
    if (status == HDPG_OK)
        status = hdpg_learn_finish(st, c, b, scratch, out);
    return status;
}
