/*
 * test_loop.c -- the firmware loop (hdpg_loop.h): every refusal returns its
 * status and changes nothing; a toy env runs through a few updates; a seed
 * gives the same actions and model on every run, drawn H and B give what the
 * same H and B from the caller give; a truncation stores V(next_obs); the
 * learned policy's model blob loads in the C runtime, whose act gives the
 * loop's mean action bit for bit (float32 and int16).
 * Run by `make test` (also under ASan/UBSan by tests/test_csrc.py).
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "hdpg_loop.h"
#include "hdpg_model.h"
#include "test_util.h"

#define N_OBS 2
#define N_ACT 2
#define DIM 48
#define BATCH 50

static const float LOW[N_ACT] = {-1.0f, -0.5f}, HIGH[N_ACT] = {1.0f, 0.5f};

static hdpg_loop_config small_config(void)
{
    hdpg_loop_config c = hdpg_loop_defaults(N_OBS, N_ACT, DIM);
    c.learn.T_max = BATCH;
    c.learn.minibatch_size = 10;
    return c;
}

/* A toy env: a point pushed by the action, rewarded for staying near 0,
 * truncated every 30 steps, terminated when it leaves [-3, 3]. */
typedef struct { double x[N_OBS]; int t; } toy;

static void toy_step(toy *e, double *reward, int *term, int *trunc, const float *a)
{
    *reward = 0.0;
    for (int k = 0; k < N_OBS; k++) {
        e->x[k] += 0.1 * a[k] + 0.01 * (k + 1);
        *reward -= e->x[k] * e->x[k];
    }
    *term = fabs(e->x[0]) > 3.0;
    *trunc = ++e->t % 30 == 0;
}

/* Runs `steps` env steps from a fixed start; actions[steps x m] written. */
static int run(hdpg_loop *lp, float *actions, int steps)
{
    toy e = {{0.5, -0.5}, 0};
    int updates = 0;
    for (int i = 0; i < steps; i++) {
        double next[N_OBS], r;
        int term, trunc, updated;
        EXPECT(hdpg_loop_act(lp, actions + (size_t)i * N_ACT, e.x) == HDPG_OK, "act %d", i);
        toy e2 = e;
        toy_step(&e2, &r, &term, &trunc, actions + (size_t)i * N_ACT);
        memcpy(next, e2.x, sizeof next);
        EXPECT(hdpg_loop_observe(lp, r, term, trunc, next, &updated) == HDPG_OK, "observe %d", i);
        updates += updated;
        e = e2;
        if (term || trunc)
            e.x[0] = 0.5, e.x[1] = -0.5;
    }
    return updates;
}

static void test_config_errors(void)
{
    hdpg_loop_config c = small_config();
    EXPECT(hdpg_loop_check(&c) == HDPG_OK, "defaults are valid");
    EXPECT(hdpg_loop_bytes(&c) > 0, "bytes of a valid config");
    EXPECT(hdpg_loop_check(NULL) == HDPG_ERR_NULL && hdpg_loop_bytes(NULL) == 0, "NULL cfg");
    hdpg_loop_config b;
    b = c; b.learn.K = 2;
    EXPECT(hdpg_loop_check(&b) == HDPG_ERR_SIZE && hdpg_loop_bytes(&b) == 0, "K = 2");
    b = c; b.learn.n = 0;
    EXPECT(hdpg_loop_check(&b) == HDPG_ERR_SIZE && hdpg_loop_bytes(&b) == 0, "n = 0");
    b = c; b.learn.T_max = 0;
    EXPECT(hdpg_loop_check(&b) == HDPG_ERR_SIZE, "T_max = 0");
    b = c; b.learn.m = HDPG_MAX_ACT + 1;
    EXPECT(hdpg_loop_check(&b) == HDPG_ERR_SIZE, "m too large");
    b = c; b.learn.precision = HDPG_LEARN_Q15;
    EXPECT(hdpg_loop_check(&b) == HDPG_OK && hdpg_loop_bytes(&b) > 0, "int16");
    b.learn.normalize_obs = 0;
    EXPECT(hdpg_loop_check(&b) == HDPG_ERR_VALUE, "int16 without the normaliser");
    b = c; b.obs_float32 = 2;
    EXPECT(hdpg_loop_check(&b) == HDPG_ERR_VALUE, "obs_float32 2");
    b = c; b.learn.lr = -1.0;
    EXPECT(hdpg_loop_check(&b) == HDPG_ERR_VALUE, "lr < 0");
    b = c; b.obs_clip = 0.0;
    EXPECT(hdpg_loop_check(&b) == HDPG_ERR_VALUE, "obs_clip = 0");
    b = c; b.bandwidth = NAN;
    EXPECT(hdpg_loop_check(&b) == HDPG_ERR_VALUE, "bandwidth NaN");
    b = c; b.draw_projection = 2;
    EXPECT(hdpg_loop_check(&b) == HDPG_ERR_VALUE, "draw_projection 2");
    b = c; b.total_steps = -1.0;
    EXPECT(hdpg_loop_check(&b) == HDPG_ERR_VALUE, "total_steps < 0");
}

static void test_init_errors(void)
{
    hdpg_loop_config c = small_config();
    const size_t bytes = hdpg_loop_bytes(&c);
    void *mem = malloc(bytes);
    hdpg_loop lp;
    const float bad_low[N_ACT] = {2.0f, -0.5f}, nan_low[N_ACT] = {NAN, -0.5f};
    EXPECT(hdpg_loop_init(NULL, &c, mem, bytes, 1, LOW, HIGH, NULL, NULL) == HDPG_ERR_NULL, "lp");
    EXPECT(hdpg_loop_init(&lp, NULL, mem, bytes, 1, LOW, HIGH, NULL, NULL) == HDPG_ERR_NULL, "cfg");
    EXPECT(hdpg_loop_init(&lp, &c, NULL, bytes, 1, LOW, HIGH, NULL, NULL) == HDPG_ERR_NULL, "mem");
    EXPECT(hdpg_loop_init(&lp, &c, mem, bytes, 1, NULL, HIGH, NULL, NULL) == HDPG_ERR_NULL, "low");
    EXPECT(hdpg_loop_init(&lp, &c, mem, bytes, 1, LOW, NULL, NULL, NULL) == HDPG_ERR_NULL, "high");
    EXPECT(hdpg_loop_init(&lp, &c, mem, bytes - 1, 1, LOW, HIGH, NULL, NULL) == HDPG_ERR_SIZE,
           "a block one byte short");
    EXPECT(hdpg_loop_init(&lp, &c, mem, bytes, 1, bad_low, HIGH, NULL, NULL) == HDPG_ERR_VALUE,
           "low > high");
    EXPECT(hdpg_loop_init(&lp, &c, mem, bytes, 1, nan_low, HIGH, NULL, NULL) == HDPG_ERR_VALUE,
           "low NaN");
    hdpg_loop_config given = c;
    given.draw_projection = 0;
    const size_t given_bytes = hdpg_loop_bytes(&given);
    EXPECT(given_bytes < bytes, "no H and B in the block when the caller gives them");
    float H[N_OBS * DIM] = {0}, B[DIM] = {0};
    EXPECT(hdpg_loop_init(&lp, &given, mem, given_bytes, 1, LOW, HIGH, NULL, B) == HDPG_ERR_NULL,
           "H NULL");
    EXPECT(hdpg_loop_init(&lp, &given, mem, given_bytes, 1, LOW, HIGH, H, NULL) == HDPG_ERR_NULL,
           "B NULL");
    B[DIM - 1] = INFINITY;
    EXPECT(hdpg_loop_init(&lp, &given, mem, given_bytes, 1, LOW, HIGH, H, B) == HDPG_ERR_VALUE,
           "B inf");
    hdpg_loop_config bad = c;
    bad.learn.K = 3;
    EXPECT(hdpg_loop_init(&lp, &bad, mem, bytes, 1, LOW, HIGH, NULL, NULL) == HDPG_ERR_SIZE, "K");
    free(mem);
}

static void test_call_order_and_bad_steps(void)
{
    hdpg_loop_config c = small_config();
    const size_t bytes = hdpg_loop_bytes(&c);
    char *mem = malloc(bytes + 1);
    hdpg_loop lp;
    /* A block at an odd address: init aligns inside its slack. */
    EXPECT(hdpg_loop_init(&lp, &c, mem + 1, bytes, 7, LOW, HIGH, NULL, NULL) == HDPG_OK, "init");
    double obs[N_OBS] = {0.1, 0.2}, bad[N_OBS] = {0.1, NAN};
    float a[N_ACT];
    int updated = -1;
    EXPECT(hdpg_loop_observe(&lp, 0.0, 0, 0, obs, &updated) == HDPG_ERR_VALUE,
           "observe before act");
    EXPECT(hdpg_loop_act(NULL, a, obs) == HDPG_ERR_NULL, "act lp");
    EXPECT(hdpg_loop_act(&lp, NULL, obs) == HDPG_ERR_NULL, "act action");
    EXPECT(hdpg_loop_act(&lp, a, NULL) == HDPG_ERR_NULL, "act obs");
    EXPECT(hdpg_loop_act(&lp, a, bad) == HDPG_ERR_NONFINITE, "act NaN obs");
    EXPECT(hdpg_loop_act(&lp, a, obs) == HDPG_OK, "act after a refusal");
    for (int j = 0; j < N_ACT; j++)
        EXPECT(a[j] >= LOW[j] && a[j] <= HIGH[j], "action in bounds");
    EXPECT(hdpg_loop_act(&lp, a, obs) == HDPG_ERR_VALUE, "act twice");
    EXPECT(hdpg_loop_observe(&lp, NAN, 0, 0, obs, &updated) == HDPG_ERR_VALUE, "NaN reward");
    EXPECT(hdpg_loop_observe(&lp, 0.0, 0, 0, bad, &updated) == HDPG_ERR_NONFINITE, "NaN next");
    EXPECT(hdpg_loop_observe(NULL, 0.0, 0, 0, obs, &updated) == HDPG_ERR_NULL, "observe lp");
    EXPECT(hdpg_loop_observe(&lp, 0.0, 0, 0, NULL, &updated) == HDPG_ERR_NULL, "observe next");
    EXPECT(lp.t == 0 && lp.steps == 0, "nothing stored by the refusals");
    /* A truncation stores V(next_obs) under the model as it is. */
    const double next[N_OBS] = {-0.3, 0.4};
    float mu[N_ACT], V, s[N_OBS], cosP[DIM], sinP[DIM];
    EXPECT(hdpg_act_f32(mu, &V, s, cosP, sinP, next, lp.st.obs_mean32, lp.st.obs_inv_std32,
                        (float)c.obs_clip, lp.H, lp.B, lp.st.Ct, lp.st.M_re, lp.st.M_im, 1,
                        N_OBS, DIM, N_ACT) == HDPG_OK, "V(next)");
    EXPECT(hdpg_loop_observe(&lp, -1.0, 0, 1, next, NULL) == HDPG_OK, "observe, truncated");
    EXPECT(lp.truncated[0] == 1 && lp.terminated[0] == 0 && lp.trunc_values[0] == (double)V,
           "truncation stored with V(next_obs)");
    EXPECT(hdpg_loop_act(&lp, a, obs) == HDPG_OK, "act");
    EXPECT(hdpg_loop_observe(&lp, -1.0, 1, 1, next, &updated) == HDPG_OK && updated == 0,
           "observe, both flags");
    EXPECT(lp.terminated[1] == 1 && lp.truncated[1] == 0 && lp.trunc_values[1] == 0.0,
           "a termination that is also a truncation is a termination");
    EXPECT(lp.t == 2 && lp.steps == 2, "two steps stored");
    free(mem);
}

static void test_learns_deterministically(void)
{
    const int steps = 3 * BATCH + 7;
    hdpg_loop_config c = small_config();
    const size_t bytes = hdpg_loop_bytes(&c);
    void *mem1 = malloc(bytes), *mem2 = malloc(bytes);
    float *a1 = malloc(sizeof(float) * steps * N_ACT), *a2 = malloc(sizeof(float) * steps * N_ACT);
    hdpg_loop l1, l2;
    EXPECT(hdpg_loop_init(&l1, &c, mem1, bytes, 42, LOW, HIGH, NULL, NULL) == HDPG_OK, "init 1");
    EXPECT(hdpg_loop_init(&l2, &c, mem2, bytes, 42, LOW, HIGH, NULL, NULL) == HDPG_OK, "init 2");
    EXPECT(run(&l1, a1, steps) == 3 && l1.updates == 3 && l1.steps == steps && l1.t == 7,
           "three updates");
    EXPECT(l1.stats.epochs == c.learn.epochs && isfinite(l1.stats.loss), "the last update's stats");
    double moved = 0.0;
    for (int i = 0; i < N_ACT * DIM; i++)
        moved += fabs(l1.st.Ct[i]);
    EXPECT(moved > 0.0, "the actor moved");
    for (int i = 0; i < steps * N_ACT; i++)
        EXPECT(a1[i] >= LOW[i % N_ACT] && a1[i] <= HIGH[i % N_ACT], "action %d in bounds", i);
    EXPECT(run(&l2, a2, steps) == 3, "the second run");
    EXPECT(memcmp(a1, a2, sizeof(float) * steps * N_ACT) == 0, "one seed, the same actions");
    EXPECT(memcmp(l1.st.Ct, l2.st.Ct, sizeof(float) * N_ACT * DIM) == 0 &&
           memcmp(l1.st.M_re, l2.st.M_re, sizeof(float) * DIM) == 0, "one seed, the same model");

    /* The caller's H and B (here the drawn ones) give the same run. */
    hdpg_loop_config given = c;
    given.draw_projection = 0;
    const size_t given_bytes = hdpg_loop_bytes(&given);
    void *mem3 = malloc(given_bytes);
    hdpg_loop l3;
    EXPECT(hdpg_loop_init(&l3, &given, mem3, given_bytes, 42, LOW, HIGH, l1.H, l1.B) == HDPG_OK,
           "init with H and B given");
    EXPECT(l3.H == l1.H && l3.B == l1.B, "H and B read in place");
    EXPECT(run(&l3, a2, steps) == 3, "the run with H and B given");
    EXPECT(memcmp(a1, a2, sizeof(float) * steps * N_ACT) == 0, "given H and B, the same actions");

    /* Another seed, other actions. */
    EXPECT(hdpg_loop_init(&l2, &c, mem2, bytes, 43, LOW, HIGH, NULL, NULL) == HDPG_OK, "init 43");
    run(&l2, a2, steps);
    EXPECT(memcmp(a1, a2, sizeof(float) * steps * N_ACT) != 0, "another seed, other actions");
    free(mem1); free(mem2); free(mem3); free(a1); free(a2);
}

/* The blob of a loop after three updates: hdpg_model_load takes it, and its act is the
 * loop's mean (lp->mu, clipped to the bounds), bit for bit. */
static void test_model_blob(int precision)
{
    hdpg_loop_config c = small_config();
    c.learn.precision = precision;
    const size_t bytes = hdpg_loop_bytes(&c);
    EXPECT(bytes > 0, "config (precision %d)", precision);
    void *mem = malloc(bytes);
    float *a = malloc(sizeof(float) * 200 * N_ACT);
    hdpg_loop lp;
    EXPECT(hdpg_loop_init(&lp, &c, mem, bytes, 7, LOW, HIGH, NULL, NULL) == HDPG_OK, "init");
    EXPECT(run(&lp, a, 3 * BATCH) == 3, "three updates");
    const size_t size = hdpg_loop_model_bytes(&lp);
    EXPECT(size % 8 == 0 && size > HDPG_MODEL_HEADER_SIZE, "blob size %zu", size);
    uint64_t *blob = calloc(size / 8 + 1, 8);
    size_t written = 0;
    EXPECT(hdpg_loop_write_model(&lp, blob, size - 1, &written) == HDPG_ERR_SIZE && written == 0,
           "a short buffer is refused");
    EXPECT(hdpg_loop_write_model(&lp, blob, size, &written) == HDPG_OK && written == size,
           "the blob written");
    hdpg_model model;
    EXPECT(hdpg_model_load(&model, blob, size) == HDPG_OK, "the runtime loads it");
    EXPECT(model.n == N_OBS && model.m == N_ACT && model.D == DIM && model.has_critic &&
           model.precision == (precision == HDPG_LEARN_Q15 ? HDPG_PRECISION_INT16
                                                           : HDPG_PRECISION_FLOAT32),
           "its sizes and precision");
    uint64_t work[HDPG_MODEL_WORK_WORDS(N_OBS, N_ACT)];
    for (int i = 0; i < 20; i++) {
        const double obs[N_OBS] = {-2.0 + 0.21 * i, 1.5 - 0.13 * i};
        hdpg_loop probe = lp; /* act on a copy: the model is not changed by it */
        float action[N_ACT];
        double got[N_ACT];
        EXPECT(hdpg_loop_act(&probe, action, obs) == HDPG_OK, "act %d", i);
        EXPECT(hdpg_model_act(got, NULL, work, sizeof work, &model, obs) == HDPG_OK,
               "the runtime's act %d", i);
        for (int j = 0; j < N_ACT; j++) {
            const float mu = probe.mu[j] < LOW[j] ? LOW[j] : probe.mu[j] > HIGH[j] ? HIGH[j]
                                                                                    : probe.mu[j];
            EXPECT(got[j] == (double)mu, "obs %d action %d: %.9g, the loop's mean %.9g", i, j,
                   got[j], (double)mu);
        }
    }
    ((unsigned char *)blob)[size - 9] ^= 1;
    EXPECT(hdpg_model_load(&model, blob, size) == HDPG_ERR_CHECKSUM, "a flipped bit is caught");
    free(mem); free(a); free(blob);
}

int main(void)
{
    test_model_blob(HDPG_LEARN_F32);
    test_model_blob(HDPG_LEARN_Q15);
    test_config_errors();
    test_init_errors();
    test_call_order_and_bad_steps();
    test_learns_deterministically();
    if (failures) {
        fprintf(stderr, "test_loop: %d of %d checks failed\n", failures, checks);
        return 1;
    }
    printf("test_loop: all passed (%d checks)\n", checks);
    return 0;
}
