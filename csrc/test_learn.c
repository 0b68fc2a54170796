/*
 * test_learn.c -- the learner in C alone (csrc/hdpg_learn.h), no Python: the
 * generator's known words (the same on every platform: this test runs under
 * qemu for aarch64 and armhf too), a state laid out in one block, updates on a
 * synthetic batch that leave a finite model and repeat bit for bit, and the
 * status codes of bad calls. The update's arithmetic is held to the NumPy
 * reference by tests/test_learn.py.
 */
#include <stdlib.h>
#include <string.h>

#include "hdpg_learn.h"
#include "test_util.h"

enum { n = 3, m = 2, D = 40, K = 2, T = 50, N = T * K };

static hdpg_learn_config config(int precision)
{
    hdpg_learn_config c;
    memset(&c, 0, sizeof c);
    c.n = n; c.m = m; c.D = D; c.K = K; c.T_max = T;
    c.precision = precision;
    c.gamma = 0.99; c.gae_lambda = 0.95; c.norm_adv = 1;
    c.reward_scale = 1; c.reward_clip = 10.0; c.normalize_obs = 1;
    c.epochs = 3; c.minibatch_size = 30;
    c.clip_eps = 0.2; c.lr = 1e-3; c.lr_sigma_power = 1.0; c.lr_anneal = 1;
    c.adam_beta1 = 0.9; c.adam_beta2 = 0.999; c.adam_eps = 1e-8;
    c.sigma_init = 0.6; c.sigma_min = 0.05; c.sigma_half_life = 1000.0; c.log_sigma_lr = 3e-4;
    c.critic_epochs = 2; c.critic_shuffle = 1; c.critic_beta = 0.05;
    return c;
}

/* A batch of random data (cos, sin on the int16 grid, so both precisions take it). */
static float cs[2][N * D], actions[N * m], logp[N], values[N];
static double rewards[N], trunc_values[N], last_values[K], raw_obs[N * n];
static uint8_t terminated[N], truncated[N];

static hdpg_batch make_batch(void)
{
    for (int i = 0; i < N * D; i++) {
        const double p = 6.283185307179586 * uniform();
        cs[0][i] = (float)(floor(cos(p) * 32767.0 + 0.5) / 32768.0);
        cs[1][i] = (float)(floor(sin(p) * 32767.0 + 0.5) / 32768.0);
    }
    for (int i = 0; i < N * m; i++)
        actions[i] = (float)normal();
    for (int i = 0; i < N; i++) {
        logp[i] = (float)(-2.0 + 0.1 * normal());
        values[i] = (float)normal();
        rewards[i] = normal();
        terminated[i] = uniform() < 0.05;
        truncated[i] = !terminated[i] && uniform() < 0.05;
        trunc_values[i] = truncated[i] ? normal() : 0.0;
    }
    for (int i = 0; i < N * n; i++)
        raw_obs[i] = 2.0 * normal() + 1.0;
    last_values[0] = normal();
    last_values[1] = normal();
    hdpg_batch b = {T, cs[0], cs[1], actions, logp, values, rewards, terminated, truncated,
                    trunc_values, last_values, raw_obs, 0, NULL, NULL, NULL,
                    NULL, NULL, NULL, 0, NULL};
    return b;
}

static void test_generator_known_words(void)
{
    /* From the NumPy twin (hdpg/reference_update.py's Rng) for key 1. */
    const uint64_t want[3] = {10451216379200822465ULL, 13757245211066428519ULL,
                              17911839290282890590ULL};
    hdpg_rng g = {1, 0};
    for (int i = 0; i < 3; i++)
        EXPECT(hdpg_rng_next(&g) == want[i], "word %d of key 1", i);
    EXPECT(g.counter == 3, "counter %llu", (unsigned long long)g.counter);
    int64_t perm[10];
    int seen[10] = {0};
    EXPECT(hdpg_rng_permutation(perm, &g, 10) == HDPG_OK, "permutation");
    for (int i = 0; i < 10; i++)
        seen[perm[i]]++;
    for (int i = 0; i < 10; i++)
        EXPECT(seen[i] == 1, "value %d appears %d times", i, seen[i]);
    EXPECT(hdpg_rng_permutation(perm, &g, 0) == HDPG_ERR_SIZE, "N = 0");
}

/* Two runs of three updates from one seed give the same bytes of state. */
static void test_updates(int precision)
{
    hdpg_learn_config c = config(precision);
    EXPECT(hdpg_learn_check(&c) == HDPG_OK, "config");
    const size_t sb = hdpg_learn_state_bytes(&c), xb = hdpg_learn_scratch_bytes(&c);
    EXPECT(sb > 0 && xb > 0, "sizes %zu %zu", sb, xb);
    unsigned char *mem[2] = {malloc(sb), malloc(sb)};
    void *scratch = malloc(xb + 64);
    void *aligned = (void *)(((uintptr_t)scratch + 63) / 64 * 64);
    for (int run = 0; run < 2; run++) {
        rng_state = TEST_RNG_SEED;
        hdpg_learn_state st;
        EXPECT(hdpg_learn_state_layout(&st, &c, mem[run], 42) == HDPG_OK, "layout");
        for (int u = 0; u < 3; u++) {
            hdpg_batch b = make_batch();
            hdpg_learn_stats out;
            EXPECT(hdpg_learn_begin_batch(&st, &c, 500.0 * u) == HDPG_OK, "begin");
            EXPECT(hdpg_learn_update(&st, &c, &b, aligned, u / 3.0, &out) == HDPG_OK, "update");
            EXPECT(out.epochs == 3 && isfinite(out.loss) && isfinite(out.explained_variance_fit),
                   "stats");
        }
        int finite = 1;
        for (int i = 0; i < m * D; i++)
            finite &= isfinite(st.Ct[i]) && st.Ct[i] != 0.0f;
        EXPECT(finite, "C is finite and trained");
        EXPECT(st.steps[0] == 3 * 3 * 3, "Adam steps %lld", (long long)st.steps[0]);
        EXPECT(st.obs_count[0] == 3 * N, "normaliser count %g", st.obs_count[0]);
        EXPECT(st.rng->counter > 0, "generator used");
        EXPECT(fabs(st.sigma[0] - 0.6 * pow(0.5, 1000.0 / 1000.0)) < 1e-6, "sigma %g",
               st.sigma[0]);
    }
    EXPECT(memcmp(mem[0], mem[1], sb) == 0, "two runs, the same bytes (%s)",
           precision ? "int16" : "float32");
    /* FNV-1a of the state: tests/test_embedded.py compares it across ISAs. */
    uint64_t h = 14695981039346656037ULL;
    for (size_t i = 0; i < sb; i++)
        h = (h ^ mem[0][i]) * 1099511628211ULL;
    printf("test_learn: %s state digest %016llx\n", precision ? "int16" : "float32",
           (unsigned long long)h);
    free(mem[0]);
    free(mem[1]);
    free(scratch);
}

static void test_refusals(void)
{
    hdpg_learn_config c = config(HDPG_LEARN_F32);
    c.minibatch_size = 0;
    EXPECT(hdpg_learn_check(&c) == HDPG_ERR_SIZE, "minibatch 0");
    EXPECT(hdpg_learn_scratch_bytes(&c) == 0, "no scratch for a refused config");
    c = config(HDPG_LEARN_F32);
    c.sigma_min = 1.0;
    EXPECT(hdpg_learn_check(&c) == HDPG_ERR_VALUE, "sigma_min > sigma_init");
    c = config(HDPG_LEARN_Q15);
    c.D = 40000;
    EXPECT(hdpg_learn_check(&c) == HDPG_ERR_VALUE, "int16 D > 2^15");
    c = config(HDPG_LEARN_F32);
    EXPECT(hdpg_learn_check(NULL) == HDPG_ERR_NULL, "NULL config");
    static unsigned char mem[1 << 16];
    static double scratch[1 << 16];
    hdpg_learn_state st;
    EXPECT(hdpg_learn_state_bytes(&c) <= sizeof mem, "state fits");
    EXPECT(hdpg_learn_state_layout(&st, &c, mem, 1) == HDPG_OK, "layout");
    EXPECT(hdpg_learn_scratch_bytes(&c) <= sizeof scratch, "scratch fits");
    hdpg_batch b = make_batch();
    hdpg_learn_stats out;
    b.T = T + 1;
    EXPECT(hdpg_learn_update(&st, &c, &b, scratch, 0.0, &out) == HDPG_ERR_SIZE, "T > T_max");
    b = make_batch();
    b.rewards = NULL;
    EXPECT(hdpg_learn_update(&st, &c, &b, scratch, 0.0, &out) == HDPG_ERR_NULL, "no rewards");
    b = make_batch();
    EXPECT(hdpg_learn_update(&st, &c, &b, NULL, 0.0, &out) == HDPG_ERR_NULL, "no scratch");
    st.M_re = NULL;
    EXPECT(hdpg_learn_update(&st, &c, &b, scratch, 0.0, &out) == HDPG_ERR_NULL, "no critic");
}

int main(void)
{
    test_generator_known_words();
    test_updates(HDPG_LEARN_F32);
    test_updates(HDPG_LEARN_Q15);
    test_refusals();
    if (failures) {
        printf("test_learn: %d of %d checks failed\n", failures, checks);
        return 1;
    }
    printf("test_learn: all passed (%d checks)\n", checks);
    return 0;
}
