/*
 * test_reencode.c -- the learner's re-encoding mode (hdpg_learn_config.reencode)
 * against its encoded-batch mode: a batch kept as normalised observations S,
 * re-encoded row by row where a phase reads it, gives the same model, the same
 * generator state and the same statistics, bit for bit, as the batch of its
 * encodings (cos P, sin P from hdpg_encode_f32: the same kernel as the act
 * path's), over a table of configurations (shuffled or not, learned sigma, Monte
 * Carlo targets, SGD, reward scaling, K = 2, a short last batch, uneven
 * minibatches, both exp/log/pow), whether the phases run in one call or one by
 * one; and the firmware loop (hdpg_loop.h) learns the same model both ways.
 * Plus the refusals of the new fields and the re-encoding kernels' twins.
 */
#include <stdlib.h>
#include <string.h>

#include "hdpg_learn.h"
#include "hdpg_loop.h"
#include "test_util.h"

enum { n = 3, m = 2, D = 72, K = 2, T = 60, N = T * K };

static float S[N * n], H[n * D], B[D], cos_P[N * D], sin_P[N * D];
static float actions[N * m], logp[N], values[N];
static double rewards[N], trunc_values[N], last_values[K], raw_obs[N * n];
static uint8_t terminated[N], truncated[N];

static hdpg_learn_config config(void)
{
    hdpg_learn_config c;
    memset(&c, 0, sizeof c);
    c.n = n; c.m = m; c.D = D; c.K = K; c.T_max = T;
    c.precision = HDPG_LEARN_F32;
    c.gamma = 0.99; c.gae_lambda = 0.95; c.norm_adv = 1;
    c.reward_scale = 0; c.reward_clip = 10.0; c.normalize_obs = 1;
    c.epochs = 3; c.minibatch_size = 23;  /* 120 rows: 5 chunks of 24 */
    c.clip_eps = 0.2; c.lr = 3e-3; c.lr_sigma_power = 1.0; c.lr_anneal = 1;
    c.adam_beta1 = 0.9; c.adam_beta2 = 0.999; c.adam_eps = 1e-8;
    c.sigma_init = 0.6; c.sigma_min = 0.05; c.sigma_half_life = 1000.0; c.log_sigma_lr = 3e-4;
    c.critic_epochs = 3; c.critic_shuffle = 1; c.critic_beta = 0.05;
    return c;
}

/* A batch of T_b steps: S, and its encodings by hdpg_encode_f32. */
static hdpg_batch make_batch(int T_b)
{
    const int Nb = T_b * K;
    for (int i = 0; i < Nb * n; i++) {
        S[i] = (float)(3.0 * normal());
        raw_obs[i] = (double)S[i] * 2.0 + 1.0;
    }
    EXPECT(hdpg_encode_f32(cos_P, sin_P, S, H, B, Nb, n, D) == HDPG_OK, "encode");
    for (int i = 0; i < Nb * m; i++)
        actions[i] = (float)normal();
    for (int i = 0; i < Nb; i++) {
        logp[i] = (float)(-2.0 + 0.3 * normal());
        values[i] = (float)normal();
        rewards[i] = normal();
        terminated[i] = uniform() < 0.05;
        truncated[i] = !terminated[i] && uniform() < 0.05;
        trunc_values[i] = truncated[i] ? normal() : 0.0;
    }
    last_values[0] = normal();
    last_values[1] = normal();
    hdpg_batch b;
    memset(&b, 0, sizeof b);
    b.T = T_b;
    b.cos_P = cos_P; b.sin_P = sin_P;
    b.actions = actions; b.logp = logp; b.values = values; b.rewards = rewards;
    b.terminated = terminated; b.truncated = truncated;
    b.trunc_values = trunc_values; b.last_values = last_values;
    b.raw_obs = raw_obs;
    b.S = S; b.H = H; b.B = B;
    return b;
}

static void *aligned(void *p) { return (void *)(((uintptr_t)p + 63) / 64 * 64); }

/* Three updates of one configuration, encoded then re-encoded, from one seed. */
static void same_bits(const char *name, hdpg_learn_config c, int phases)
{
    unsigned char *mem[2];
    hdpg_learn_stats out[2][3];
    memset(out, 0, sizeof out);
    size_t sb = 0, xb[2];
    for (int mode = 0; mode < 2; mode++) {
        c.reencode = mode;
        EXPECT(hdpg_learn_check(&c) == HDPG_OK, "%s: config", name);
        sb = hdpg_learn_state_bytes(&c);
        xb[mode] = hdpg_learn_scratch_bytes(&c);
        mem[mode] = malloc(sb);
        void *scratch = malloc(xb[mode] + 64);
        /* garbage in the scratch: it holds nothing between updates */
        memset(scratch, 0xA5, xb[mode] + 64);
        hdpg_learn_state st;
        EXPECT(hdpg_learn_state_layout(&st, &c, mem[mode], 7) == HDPG_OK, "%s: layout", name);
        rng_state = TEST_RNG_SEED;
        for (int u = 0; u < 3; u++) {
            hdpg_batch b = make_batch(u == 2 ? T - 13 : T);  /* a short last batch */
            if (mode)
                b.cos_P = b.sin_P = NULL;  /* not read */
            EXPECT(hdpg_learn_begin_batch(&st, &c, 400.0 * u) == HDPG_OK, "%s: begin", name);
            hdpg_status s;
            void *x = aligned(scratch);
            if (phases) {  /* the critic first: the orders do not depend on it */
                s = hdpg_learn_prepare(&st, &c, &b, x, &out[mode][u]);
                if (s == HDPG_OK)
                    s = hdpg_learn_critic(&st, &c, &b, x);
                if (s == HDPG_OK)
                    s = hdpg_learn_actor(&st, &c, &b, x, u / 3.0, &out[mode][u]);
                if (s == HDPG_OK)
                    s = hdpg_learn_finish(&st, &c, &b, x, &out[mode][u]);
            } else {
                s = hdpg_learn_update(&st, &c, &b, x, u / 3.0, &out[mode][u]);
            }
            EXPECT(s == HDPG_OK, "%s: update %d in mode %d: %s", name, u, mode,
                   hdpg_status_str(s));
        }
        free(scratch);
    }
    EXPECT(memcmp(mem[0], mem[1], sb) == 0, "%s: the same state bytes", name);
    EXPECT(memcmp(out[0], out[1], sizeof out[0]) == 0, "%s: the same statistics", name);
    EXPECT(xb[1] < xb[0], "%s: less scratch (%zu < %zu)", name, xb[1], xb[0]);
    free(mem[0]);
    free(mem[1]);
}

static void test_configurations(void)
{
    for (int i = 0; i < n * D; i++)
        H[i] = (float)normal();
    for (int d = 0; d < D; d++)
        B[d] = (float)(6.283185307179586 * uniform());
    for (int math = 0; math < 2; math++) {
        hdpg_learn_config c = config();
        c.math = math;
        same_bits("defaults", c, 0);
        same_bits("phases one by one", c, 1);
        c = config(); c.math = math; c.critic_shuffle = 0;
        same_bits("critic in order", c, 0);
        c = config(); c.math = math; c.sigma_mode = HDPG_SIGMA_LEARNED;
        same_bits("learned sigma", c, 0);
        c = config(); c.math = math; c.critic_target = HDPG_TARGET_MC; c.reward_scale = 1;
        same_bits("MC targets, reward scaling", c, 0);
        c = config(); c.math = math; c.optimizer = HDPG_OPT_SGD; c.minibatch_size = 1000;
        same_bits("SGD, one minibatch", c, 1);
        c = config(); c.math = math; c.minibatch_size = 7; c.epochs = 2;
        same_bits("small minibatches", c, 0);
    }
}

static void test_refusals(void)
{
    hdpg_learn_config c = config();
    c.reencode = 2;
    EXPECT(hdpg_learn_check(&c) == HDPG_ERR_VALUE, "reencode 2");
    c = config();
    c.math = 2;
    EXPECT(hdpg_learn_check(&c) == HDPG_ERR_VALUE, "math 2");
    c = config();
    c.reencode = 1;
    c.precision = HDPG_LEARN_Q15;
    EXPECT(hdpg_learn_check(&c) == HDPG_OK && hdpg_learn_scratch_bytes(&c) > 0,
           "re-encoding in int16 (tests/test_loop_int16.py: the batch path's bits)");
    c = config();
    c.reencode = 1;
    const size_t sb = hdpg_learn_state_bytes(&c), xb = hdpg_learn_scratch_bytes(&c);
    void *mem = malloc(sb), *scratch = malloc(xb + 64);
    hdpg_learn_state st;
    hdpg_learn_state_layout(&st, &c, mem, 1);
    rng_state = TEST_RNG_SEED;
    hdpg_batch b = make_batch(T);
    hdpg_learn_stats out;
    b.S = NULL;
    EXPECT(hdpg_learn_update(&st, &c, &b, aligned(scratch), 0.0, &out) == HDPG_ERR_NULL,
           "no S");
    b.S = S;
    b.H = NULL;
    EXPECT(hdpg_learn_update(&st, &c, &b, aligned(scratch), 0.0, &out) == HDPG_ERR_NULL,
           "no H");
    b.H = H;
    b.cos_P = b.sin_P = NULL;
    EXPECT(hdpg_learn_update(&st, &c, &b, aligned(scratch), 0.0, &out) == HDPG_OK,
           "no encodings needed");
    free(mem);
    free(scratch);
    /* the kernels' own checks */
    float M[2 * D], enc[2 * D], V[N], targets[N];
    memset(M, 0, sizeof M);
    memset(targets, 0, sizeof targets);
    const int64_t bad[1] = {N};
    EXPECT(hdpg_critic_update_enc_f32(M, M + D, enc, S, H, NULL, targets, NULL, 0.1f, N, n, D,
                                      N) == HDPG_ERR_NULL, "update: no B");
    EXPECT(hdpg_critic_update_enc_f32(M, M + D, enc, S, H, B, targets, bad, 0.1f, N, n, D,
                                      1) == HDPG_ERR_VALUE, "update: a row out of range");
    EXPECT(hdpg_critic_value_enc_f32(V, enc, S, H, B, M, M + D, N, 0, D) == HDPG_ERR_SIZE,
           "value: n = 0");
}

/* The kernels alone: updating on re-encoded rows is updating on the encoded
 * batch, and so are the values. */
static void test_kernels(void)
{
    rng_state = TEST_RNG_SEED + 1;
    make_batch(T);
    float M[2][2 * D], V[2][N], enc[2 * D], targets[N];
    int64_t rows[2 * N];
    for (int i = 0; i < N; i++)
        targets[i] = (float)normal();
    for (int i = 0; i < 2 * N; i++)
        rows[i] = (int64_t)(uniform() * N);
    for (int k = 0; k < 2; k++)
        for (int d = 0; d < 2 * D; d++)
            M[k][d] = 0.0f;
    EXPECT(hdpg_critic_update_f32(M[0], M[0] + D, cos_P, sin_P, targets, rows, 0.05f, N, D,
                                  2 * N) == HDPG_OK, "update");
    EXPECT(hdpg_critic_update_enc_f32(M[1], M[1] + D, enc, S, H, B, targets, rows, 0.05f, N, n,
                                      D, 2 * N) == HDPG_OK, "update enc");
    EXPECT(memcmp(M[0], M[1], sizeof M[0]) == 0, "the same critic, rows with repeats");
    EXPECT(hdpg_critic_update_f32(M[0], M[0] + D, cos_P, sin_P, targets, NULL, 0.05f, N, D,
                                  0) == HDPG_OK, "update in order");
    EXPECT(hdpg_critic_update_enc_f32(M[1], M[1] + D, enc, S, H, B, targets, NULL, 0.05f, N, n,
                                      D, 0) == HDPG_OK, "update enc in order");
    EXPECT(memcmp(M[0], M[1], sizeof M[0]) == 0, "the same critic, in order");
    EXPECT(hdpg_critic_value_f32(V[0], cos_P, sin_P, M[0], M[0] + D, N, D) == HDPG_OK, "V");
    EXPECT(hdpg_critic_value_enc_f32(V[1], enc, S, H, B, M[1], M[1] + D, N, n, D) == HDPG_OK,
           "V enc");
    EXPECT(memcmp(V[0], V[1], sizeof V[0]) == 0, "the same values");
}

/* ---- the loop: a toy linear system, encoded against re-encoded ---------------- */
static uint64_t loop_digest(int reencode, int64_t *updates)
{
    hdpg_loop_config c = hdpg_loop_defaults(2, 1, 48);
    c.learn.T_max = 64;
    c.learn.minibatch_size = 20;
    c.learn.epochs = 2;
    c.learn.critic_epochs = 2;
    c.learn.reencode = reencode;
    const size_t bytes = hdpg_loop_bytes(&c);
    void *mem = malloc(bytes);
    const float low[1] = {-1.0f}, high[1] = {1.0f};
    hdpg_loop lp;
    EXPECT(hdpg_loop_init(&lp, &c, mem, bytes, 5, low, high, NULL, NULL) == HDPG_OK, "init");
    double x[2] = {0.5, -0.2}, next[2];
    for (int t = 0; t < 64 * 4 + 10; t++) {
        float a[1];
        EXPECT(hdpg_loop_act(&lp, a, x) == HDPG_OK, "act");
        next[0] = 0.9 * x[0] + 0.1 * x[1];
        next[1] = 0.8 * x[1] + 0.3 * a[0];
        const int trunc = t % 50 == 49;
        EXPECT(hdpg_loop_observe(&lp, -(x[0] * x[0]) - 0.1 * a[0] * a[0], 0, trunc, next,
                                 NULL) == HDPG_OK, "observe");
        x[0] = trunc ? 0.5 : next[0];
        x[1] = trunc ? -0.2 : next[1];
    }
    uint64_t h = 14695981039346656037ULL;
#define MIX(p, len)                                                 \
    for (size_t i = 0; i < (len); i++)                              \
        h = (h ^ ((const unsigned char *)(p))[i]) * 1099511628211ULL
    MIX(lp.st.Ct, sizeof(float) * 48);
    MIX(lp.st.adam_m, sizeof(float) * 48);
    MIX(lp.st.M_re, sizeof(float) * 48);
    MIX(lp.st.M_im, sizeof(float) * 48);
    MIX(lp.st.log_sigma, sizeof(double));
    MIX(lp.st.obs_mean, sizeof(double) * 2);
    MIX(lp.st.obs_var, sizeof(double) * 2);
    MIX(lp.st.rng, sizeof(hdpg_rng));
    MIX(&lp.noise_rng, sizeof(hdpg_rng));
    MIX(&lp.stats, sizeof lp.stats);
#undef MIX
    *updates = lp.updates;
    free(mem);
    return h;
}

static void test_loop(void)
{
    int64_t u0, u1;
    const uint64_t stored = loop_digest(0, &u0), again = loop_digest(1, &u1);
    EXPECT(u0 == 4 && u1 == 4, "4 updates (%lld, %lld)", (long long)u0, (long long)u1);
    EXPECT(stored == again, "the loop learns the same model re-encoding (%016llx, %016llx)",
           (unsigned long long)stored, (unsigned long long)again);
    hdpg_loop_config c = hdpg_loop_defaults(3, 1, 500);
    c.learn.T_max = 500;
    hdpg_loop_config r = c;
    r.learn.reencode = 1;
    EXPECT(hdpg_loop_bytes(&r) * 20 < hdpg_loop_bytes(&c), "O(T n + D) memory: %zu against %zu",
           hdpg_loop_bytes(&r), hdpg_loop_bytes(&c));
}

int main(void)
{
    test_configurations();
    test_kernels();
    test_refusals();
    test_loop();
    if (failures) {
        printf("test_reencode: %d of %d checks failed\n", failures, checks);
        return 1;
    }
    printf("test_reencode: all passed (%d checks)\n", checks);
    return 0;
}
