/*
 * test_q15.c -- C tests of the int16 kernels (no Python): table error bound,
 * the packed table, exact modular projection, every batch kernel against its
 * portable twin (_ref) on odd sizes, fused act == batch kernels, edge sizes,
 * the critic update's visiting order, status codes, a generated projection
 * == its stored arrays. The bit-exact comparison
 * with the golden model is tests/test_q15_kernels.py (both paths).
 * Run: make -C csrc test   (and make SANITIZE=1 test for ASan + UBSan).
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "hdpg_q15.h"
#include "q15_internal.h"   /* the packed table and Q15_AVX2 */

static int failures = 0;
#define CHECK(cond) do { if (!(cond)) { failures++; \
    fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond); } } while (0)

/* xorshift64*: deterministic test data, state passed explicitly. */
static uint32_t rnd(uint64_t *st)
{
    *st ^= *st >> 12; *st ^= *st << 25; *st ^= *st >> 27;
    return (uint32_t)((*st * 2685821657736338717ull) >> 32);
}
static int16_t rnd16(uint64_t *st) { return (int16_t)((int32_t)(rnd(st) & 0xFFFF) - 32768); }

static void test_table_error(void)
{
    const double two_pi = 6.283185307179586;
    double emax = 0.0;
    /* every 2^-21 turn (2^21 phases, all table cells and interpolation points
     * at 2^-12 cell resolution), plus odd low bits */
    for (uint32_t k = 0; k < (1u << 21); k++) {
        const uint32_t th = (k << 11) | (k & 0x7FF);
        int16_t c, s;
        CHECK(hdpg_sincos_q15(&c, &s, &th, 1) == HDPG_OK);
        const double a = two_pi * (double)th / 4294967296.0;
        const double ec = fabs(c - 32768.0 * cos(a)), es = fabs(s - 32768.0 * sin(a));
        if (ec > emax) emax = ec;
        if (es > emax) emax = es;
        CHECK(c >= -32767 && s >= -32767);
    }
    printf("  cos/sin max error %.3f LSB (bound 1.5)\n", emax);
    CHECK(emax <= 1.5);
    CHECK(hdpg_q15_cos_table[0] == 32767 && hdpg_q15_cos_table[HDPG_Q15_LUT_SIZE] == 32767);
    CHECK(hdpg_q15_cos_table[HDPG_Q15_LUT_SIZE / 2] == -32767);
#if Q15_AVX2
    /* the AVX2 copy: in each 32-bit half, T[k] in the low 16 bits and
     * T[k+1] - T[k] in the high 16 bits (two's complement), k = i in the low
     * half (cos) and k = i - 128 mod 512 in the high half (sin) */
    for (int i = 0; i < HDPG_Q15_LUT_SIZE; i++) {
        for (int half = 0; half < 2; half++) {
            const int k = half ? (i + 3 * HDPG_Q15_LUT_SIZE / 4) % HDPG_Q15_LUT_SIZE : i;
            const uint32_t e = (uint32_t)(hdpg_q15_packed_table[i] >> (32 * half));
            const int32_t lo = (int32_t)(e & 0xFFFFu) - (e & 0x8000u ? 65536 : 0);
            const int32_t hi = (int32_t)(e >> 16) - (e & 0x80000000u ? 65536 : 0);
            CHECK(lo == hdpg_q15_cos_table[k]);
            CHECK(hi == hdpg_q15_cos_table[k + 1] - hdpg_q15_cos_table[k]);
        }
    }
#endif
}

static void test_project_modular(void)
{
    uint64_t st = 1;
    enum { N = 3, n = 5, D = 7 };
    int16_t S[N * n], H[n * D];
    uint16_t B[D];
    uint32_t th[N * D];
    for (int i = 0; i < N * n; i++) S[i] = rnd16(&st);
    for (int i = 0; i < n * D; i++) H[i] = rnd16(&st);
    for (int i = 0; i < D; i++) B[i] = (uint16_t)rnd(&st);
    S[0] = H[0] = -32768;                      /* the extreme product, 2^30 */
    for (int sh = 0; sh <= 31; sh += 31) {
        CHECK(hdpg_project_q15(th, S, H, B, sh, N, n, D) == HDPG_OK);
        for (int i = 0; i < N; i++)
            for (int d = 0; d < D; d++) {
                int64_t dot = 0;
                for (int k = 0; k < n; k++)
                    dot += (int64_t)S[i * n + k] * H[k * D + d];
                const uint64_t want = (((uint64_t)dot << sh) + ((uint64_t)B[d] << 16)) & 0xFFFFFFFFu;
                CHECK(th[i * D + d] == (uint32_t)want);
            }
    }
}

/* hdpg_act_q15 equals quantize_obs + encode + actor_mean + critic_value. */
static void check_act_composition(int n, int D, int m, uint64_t seed)
{
    uint64_t st = seed;
    int16_t *H = malloc(sizeof(int16_t) * n * D), *Ct = malloc(sizeof(int16_t) * m * D);
    int16_t *Mr = malloc(sizeof(int16_t) * D), *Mi = malloc(sizeof(int16_t) * D);
    uint16_t *B = malloc(sizeof(uint16_t) * D);
    int16_t *c = malloc(sizeof(int16_t) * D), *s = malloc(sizeof(int16_t) * D);
    int16_t *sq = malloc(sizeof(int16_t) * n), *sq2 = malloc(sizeof(int16_t) * n);
    double *obs = malloc(sizeof(double) * n), *mean = malloc(sizeof(double) * n);
    double *inv = malloc(sizeof(double) * n);
    int8_t *cf = malloc((size_t)m);
    int32_t *mu = malloc(sizeof(int32_t) * m), *mu2 = malloc(sizeof(int32_t) * m), V, V2;
    int64_t *acc = malloc(sizeof(int64_t) * (m + 1));
    for (int i = 0; i < n * D; i++) H[i] = (int16_t)(rnd16(&st) / 2);
    for (int i = 0; i < m * D; i++) Ct[i] = rnd16(&st);
    for (int i = 0; i < D; i++) { Mr[i] = rnd16(&st); Mi[i] = rnd16(&st); B[i] = (uint16_t)rnd(&st); }
    for (int k = 0; k < n; k++) {
        mean[k] = (rnd(&st) % 2001 - 1000) / 100.0;
        inv[k] = 0.05 + (rnd(&st) % 1000) / 100.0;
        obs[k] = mean[k] + (rnd(&st) % 20001 - 10000) / 1000.0;
    }
    obs[0] = 1e300;                            /* clipped to +clip */
    for (int j = 0; j < m; j++) cf[j] = (int8_t)(1 + rnd(&st) % 40);
    hdpg_q15_model M = {n, D, m, 11, 17, 12, cf, 10.0, mean, inv, H, B, Ct, Mr, Mi, 0, 0};
    CHECK(hdpg_q15_model_check(&M) == HDPG_OK);
    CHECK(hdpg_act_q15(mu, &V, sq, acc, &M, obs, 1) == HDPG_OK);
    CHECK(sq[0] == 20480);
    CHECK(hdpg_quantize_obs_q15(sq2, obs, mean, inv, 10.0, 11, 1, n) == HDPG_OK);
    CHECK(memcmp(sq, sq2, sizeof(int16_t) * n) == 0);
    CHECK(hdpg_encode_q15(c, s, sq, H, B, 32 - 11 - 17, 1, n, D) == HDPG_OK);
    CHECK(hdpg_actor_mean_q15(mu2, c, Ct, cf, 1, D, m) == HDPG_OK);
    CHECK(hdpg_critic_value_q15(&V2, c, s, Mr, Mi, 12, 1, D) == HDPG_OK);
    CHECK(memcmp(mu, mu2, sizeof(int32_t) * m) == 0);
    CHECK(V == V2);
    /* the SIMD path (whatever this CPU runs) against the portable reference */
    int32_t mu3[256], V3;
    CHECK(hdpg_act_q15_ref(mu3, &V3, sq2, acc, &M, obs, 1) == HDPG_OK);
    CHECK(memcmp(mu, mu3, sizeof(int32_t) * m) == 0 && V == V3);
    /* act_encode: the same mu and V, and the row's encodings, on both paths */
    int16_t *c2 = malloc(sizeof(int16_t) * D), *s2 = malloc(sizeof(int16_t) * D);
    for (int ref = 0; ref < 2; ref++) {
        memset(c2, 0, sizeof(int16_t) * D);
        memset(s2, 0, sizeof(int16_t) * D);
        CHECK((ref ? hdpg_act_encode_q15_ref : hdpg_act_encode_q15)(mu3, &V3, sq2, c2, s2, acc,
                                                                    &M, obs, 1) == HDPG_OK);
        CHECK(memcmp(mu, mu3, sizeof(int32_t) * m) == 0 && V == V3);
        CHECK(memcmp(c, c2, sizeof(int16_t) * D) == 0 && memcmp(s, s2, sizeof(int16_t) * D) == 0);
    }
    CHECK(hdpg_act_encode_q15(mu3, &V3, sq2, c2, NULL, acc, &M, obs, 1) == HDPG_ERR_NULL);
    /* a generated projection: the act path regenerates H and B and gives the bits
     * of the same model with the generator's arrays stored */
    const int mult = 1 + (int)(seed % HDPG_Q15_GEN_MULT_MAX);
    CHECK(hdpg_gen_projection_q15(H, B, (uint32_t)seed * 2654435761u, mult, n, D) == HDPG_OK);
    hdpg_q15_model G = M;
    G.H = NULL;
    G.B = NULL;
    G.gen_seed = (uint32_t)seed * 2654435761u;
    G.gen_mult = mult;
    CHECK(hdpg_q15_model_check(&G) == HDPG_OK);
    CHECK(hdpg_act_q15(mu, &V, sq, acc, &M, obs, 1) == HDPG_OK);
    CHECK(hdpg_act_q15(mu2, &V2, sq2, acc, &G, obs, 1) == HDPG_OK);
    CHECK(memcmp(mu, mu2, sizeof(int32_t) * m) == 0 && V == V2);
    CHECK(hdpg_act_encode_q15(mu, &V, sq, c, s, acc, &M, obs, 1) == HDPG_OK);
    CHECK(hdpg_act_encode_q15(mu2, &V2, sq2, c2, s2, acc, &G, obs, 1) == HDPG_OK);
    CHECK(memcmp(c, c2, sizeof(int16_t) * D) == 0 && memcmp(s, s2, sizeof(int16_t) * D) == 0);
    G.B = B;                                   /* arrays and a generator: refused */
    CHECK(hdpg_q15_model_check(&G) == HDPG_ERR_VALUE);
    G.B = NULL;
    G.gen_mult = HDPG_Q15_GEN_MULT_MAX + 1;
    CHECK(hdpg_q15_model_check(&G) == HDPG_ERR_VALUE);
    /* without the critic: same actions, V untouched */
    M.M_re = M.M_im = NULL;
    V2 = 12345;
    CHECK(hdpg_act_q15(mu2, &V2, sq2, acc, &M, obs, 1) == HDPG_OK);
    CHECK(memcmp(mu, mu2, sizeof(int32_t) * m) == 0 && V2 == 12345);
    for (int ref = 0; ref < 2; ref++) {      /* the encodings, sin_q too, without it */
        memset(c2, 0, sizeof(int16_t) * D);
        memset(s2, 0, sizeof(int16_t) * D);
        CHECK((ref ? hdpg_act_encode_q15_ref : hdpg_act_encode_q15)(mu2, NULL, sq2, c2, s2, acc,
                                                                    &M, obs, 1) == HDPG_OK);
        CHECK(memcmp(mu, mu2, sizeof(int32_t) * m) == 0);
        CHECK(memcmp(c, c2, sizeof(int16_t) * D) == 0 && memcmp(s, s2, sizeof(int16_t) * D) == 0);
    }
    free(c2); free(s2);
    free(H); free(Ct); free(Mr); free(Mi); free(B); free(c); free(s); free(sq); free(sq2);
    free(obs); free(mean); free(inv); free(cf); free(mu); free(mu2); free(acc);
}

/* Extreme weights: every H, Ct, M entry at -32768 or +32767 and |s_q| at its
 * limit, so pair sums reach the one pmaddwd overflow (2 (-2^15)^2 = 2^31) in
 * the phase and the largest actor / critic pair sums; SIMD == portable. */
static void check_act_extremes(int n, int D, int m, uint64_t seed)
{
    uint64_t st = seed;
    int16_t *H = malloc(sizeof(int16_t) * n * D), *Ct = malloc(sizeof(int16_t) * m * D);
    int16_t *Mr = malloc(sizeof(int16_t) * D), *Mi = malloc(sizeof(int16_t) * D);
    uint16_t *B = malloc(sizeof(uint16_t) * D);
    int16_t sq[64], sq2[64];
    double obs[64], mean[64], inv[64];
    int8_t cf[8];
    int32_t mu[8], mu2[8], V, V2;
    int64_t acc[9];
    for (int i = 0; i < n * D; i++) H[i] = (rnd(&st) & 1) ? -32768 : 32767;
    for (int i = 0; i < m * D; i++) Ct[i] = (rnd(&st) & 3) ? -32768 : 32767;
    for (int i = 0; i < D; i++) {
        Mr[i] = (rnd(&st) & 3) ? -32768 : 32767;
        Mi[i] = (rnd(&st) & 3) ? -32768 : 32767;
        B[i] = (uint16_t)rnd(&st);
    }
    for (int k = 0; k < n; k++) {
        mean[k] = 0.0; inv[k] = 1.0;
        obs[k] = (rnd(&st) & 1) ? -1e9 : 1e9;   /* clipped to -+16 -> s_q = -+32767 */
    }
    for (int j = 0; j < m; j++) cf[j] = (int8_t)(1 + j);
    hdpg_q15_model M = {n, D, m, 11, 21, 40, cf, 16.0, mean, inv, H, B, Ct, Mr, Mi, 0, 0};
    CHECK(hdpg_q15_model_check(&M) == HDPG_OK);
    CHECK(hdpg_act_q15(mu, &V, sq, acc, &M, obs, 1) == HDPG_OK);
    CHECK(hdpg_act_q15_ref(mu2, &V2, sq2, acc, &M, obs, 1) == HDPG_OK);
    CHECK(sq[0] == -32767 || sq[0] == 32767);
    CHECK(memcmp(mu, mu2, sizeof(int32_t) * m) == 0 && V == V2);
    /* s_q = -32768 is outside what quantize_obs gives but valid for forward */
    for (int k = 0; k < n; k++) sq[k] = -32768;
    CHECK(hdpg_forward_q15(mu, &V, acc, &M, sq) == HDPG_OK);
    int16_t *c = malloc(sizeof(int16_t) * D), *s = malloc(sizeof(int16_t) * D);
    CHECK(hdpg_encode_q15(c, s, sq, H, B, 0, 1, n, D) == HDPG_OK);
    CHECK(hdpg_actor_mean_q15(mu2, c, Ct, cf, 1, D, m) == HDPG_OK);
    CHECK(hdpg_critic_value_q15(&V2, c, s, Mr, Mi, 40, 1, D) == HDPG_OK);
    CHECK(memcmp(mu, mu2, sizeof(int32_t) * m) == 0 && V == V2);
    free(H); free(Ct); free(Mr); free(Mi); free(B); free(c); free(s);
}

static void test_rounding_and_quantize(void)
{
    const double mean[4] = {0, 0, 0, 0}, inv[4] = {1, 1, 1, 1};
    const double obs[4] = {0.5 / 2048, 1.5 / 2048, -0.5 / 2048, -2.5 / 2048};
    int16_t s[4];
    CHECK(hdpg_quantize_obs_q15(s, obs, mean, inv, 10.0, 11, 1, 4) == HDPG_OK);
    CHECK(s[0] == 0 && s[1] == 2 && s[2] == 0 && s[3] == -2);      /* half to even */
    /* round half up in the output shift: acc = 3 * 2^(F-1) ... */
    const int16_t x[2] = {1, -1}, ct[2] = {3, 3};
    const int8_t cf2[1] = {2};                  /* shift F_c - 1 = 1 */
    int32_t mu;
    CHECK(hdpg_actor_mean_q15(&mu, x, ct, cf2, 1, 1, 1) == HDPG_OK && mu == 2);   /* 1.5 -> 2 */
    CHECK(hdpg_actor_mean_q15(&mu, x + 1, ct, cf2, 1, 1, 1) == HDPG_OK && mu == -1); /* -1.5 -> -1 */
}

static void test_status_codes(void)
{
    int16_t a[4] = {0}; uint16_t b[2] = {0}; uint32_t th[4]; int32_t o[4]; int64_t acc[4];
    int8_t cf[2] = {1, 1}; double d[2] = {0, 0}, one[2] = {1, 1};
    CHECK(hdpg_project_q15(NULL, a, a, b, 0, 1, 1, 1) == HDPG_ERR_NULL);
    CHECK(hdpg_project_q15(th, a, a, b, 0, 0, 1, 1) == HDPG_ERR_SIZE);
    CHECK(hdpg_project_q15(th, a, a, b, 32, 1, 1, 1) == HDPG_ERR_VALUE);
    CHECK(hdpg_sincos_q15(a, a, th, 0) == HDPG_ERR_SIZE);
    CHECK(hdpg_actor_mean_q15(o, a, a, cf, 1, 1, 0) == HDPG_ERR_SIZE);
    cf[1] = 41;
    CHECK(hdpg_actor_mean_q15(o, a, a, cf, 1, 1, 2) == HDPG_ERR_VALUE);
    CHECK(hdpg_critic_value_q15(o, a, a, a, a, 0, 1, 1) == HDPG_ERR_VALUE);
    cf[1] = 1;
    CHECK(hdpg_quantize_obs_q15(a, d, d, one, 10.0, 16, 1, 2) == HDPG_ERR_VALUE);
    CHECK(hdpg_quantize_obs_q15(a, d, d, one, NAN, 11, 1, 2) == HDPG_ERR_VALUE);
    double bad[2] = {0, INFINITY};
    CHECK(hdpg_quantize_obs_q15(a, bad, d, one, 10.0, 11, 1, 2) == HDPG_ERR_NONFINITE);
    hdpg_q15_model M = {2, 2, 2, 11, 17, 11, cf, 10.0, d, one, a, b, a, a, a, 0, 0};
    CHECK(hdpg_q15_model_check(&M) == HDPG_OK);
    CHECK(hdpg_act_q15(o, o + 2, a, acc, &M, bad, 1) == HDPG_ERR_NONFINITE);
    CHECK(hdpg_act_q15_ref(o, o + 2, a, acc, &M, bad, 1) == HDPG_ERR_NONFINITE);
    /* the _ref twins check their arguments as the dispatching kernels do */
    CHECK(hdpg_project_q15_ref(th, a, a, b, 32, 1, 1, 1) == HDPG_ERR_VALUE);
    CHECK(hdpg_sincos_q15_ref(a, a, th, 0) == HDPG_ERR_SIZE);
    CHECK(hdpg_encode_q15_ref(NULL, a, a, a, b, 0, 1, 1, 1) == HDPG_ERR_NULL);
    CHECK(hdpg_actor_mean_q15_ref(o, a, a, cf, 1, 1, 0) == HDPG_ERR_SIZE);
    CHECK(hdpg_critic_value_q15_ref(o, a, a, a, a, 0, 1, 1) == HDPG_ERR_VALUE);
    CHECK(hdpg_forward_q15_ref(o, o + 2, acc, NULL, a) == HDPG_ERR_NULL);
    /* the critic update: argument order of hdpg_critic_update_f32 */
    int32_t W[2] = {0, 0}, W2[2] = {0, 0}, R[2] = {0, 0};
    const int64_t rows_bad[2] = {0, 2}, rows_ok[2] = {1, 0};
    CHECK(hdpg_critic_update_q15(W, W2, a, a, R, rows_bad, 10, 20, 2, 2, 2) == HDPG_ERR_VALUE);
    CHECK(hdpg_critic_update_q15(W, W2, a, a, R, rows_ok, 10, 20, 2, 2, 0) == HDPG_ERR_SIZE);
    CHECK(hdpg_critic_update_q15(W, W2, a, a, R, NULL, 10, 0, 2, 2, 0) == HDPG_ERR_VALUE);
    CHECK(hdpg_critic_update_q15(W, W2, a, a, R, NULL, -1, 20, 2, 2, 0) == HDPG_ERR_VALUE);
    CHECK(hdpg_critic_update_q15(NULL, W2, a, a, R, NULL, 10, 20, 2, 2, 0) == HDPG_ERR_NULL);
    CHECK(hdpg_critic_update_q15(W, W2, a, a, R, NULL, 10, 20, 2, 1 << 16, 0) == HDPG_ERR_SIZE);
    CHECK(hdpg_critic_update_q15(W, W2, a, a, R, rows_ok, 10, 20, 2, 2, 2) == HDPG_OK);
    CHECK(hdpg_act_q15(o, o + 2, a, acc, &M, d, 0) == HDPG_ERR_SIZE);
    CHECK(hdpg_act_q15(o, o + 2, a, acc, NULL, d, 1) == HDPG_ERR_NULL);
    M.h_frac = 22;                              /* F_s + F_h = 33 */
    CHECK(hdpg_q15_model_check(&M) == HDPG_ERR_VALUE);
    M.h_frac = 17; M.obs_clip = INFINITY;
    CHECK(hdpg_q15_model_check(&M) == HDPG_ERR_VALUE);
    M.obs_clip = 10.0; M.M_im = NULL;
    CHECK(hdpg_q15_model_check(&M) == HDPG_ERR_NULL);
    M.M_im = a; M.D = 0;
    CHECK(hdpg_q15_model_check(&M) == HDPG_ERR_SIZE);
    CHECK(hdpg_act_q15_work_bytes(17, 6) > 0);
}

/* Fill x (len int16) with random values, a share of them at -32768 / 32767. */
static void fill16(int16_t *x, size_t len, uint64_t *st, int extremes)
{
    for (size_t i = 0; i < len; i++) {
        const uint32_t r = rnd(st);
        x[i] = extremes && (r & 7) == 0 ? ((r & 8) ? 32767 : -32768) : rnd16(st);
    }
}

/* Every batch kernel equals its portable twin (_ref) bit for bit, for an N x n
 * batch at D columns: with table-like inputs (no -32768, the SIMD pair sums)
 * and with -32768 present (the exact int64 fallback). */
static void check_simd_equals_ref(int N, int n, int D, int m, uint64_t seed)
{
    uint64_t st = seed;
    const size_t ND = (size_t)N * D;
    int16_t *S = malloc(sizeof(int16_t) * (size_t)N * n), *H = malloc(sizeof(int16_t) * (size_t)n * D);
    int16_t *Ct = malloc(sizeof(int16_t) * (size_t)m * D), *Mr = malloc(sizeof(int16_t) * D);
    int16_t *Mi = malloc(sizeof(int16_t) * D);
    uint16_t *B = malloc(sizeof(uint16_t) * D);
    uint32_t *th = malloc(sizeof(uint32_t) * ND), *th2 = malloc(sizeof(uint32_t) * ND);
    int16_t *c = malloc(sizeof(int16_t) * ND), *s = malloc(sizeof(int16_t) * ND);
    int16_t *c2 = malloc(sizeof(int16_t) * ND), *s2 = malloc(sizeof(int16_t) * ND);
    int32_t *mu = malloc(sizeof(int32_t) * (size_t)N * m), *mu2 = malloc(sizeof(int32_t) * (size_t)N * m);
    int32_t *V = malloc(sizeof(int32_t) * N), *V2 = malloc(sizeof(int32_t) * N);
    int8_t cf[8];
    for (int j = 0; j < m; j++) cf[j] = (int8_t)(1 + rnd(&st) % 40);
    for (int extremes = 0; extremes <= 1; extremes++) {
        fill16(S, (size_t)N * n, &st, extremes);
        fill16(H, (size_t)n * D, &st, extremes);
        fill16(Ct, (size_t)m * D, &st, extremes);
        fill16(Mr, (size_t)D, &st, extremes);
        fill16(Mi, (size_t)D, &st, extremes);
        for (int d = 0; d < D; d++) B[d] = (uint16_t)rnd(&st);
        for (int sh = 0; sh <= 31; sh += 31) {
            CHECK(hdpg_project_q15(th, S, H, B, sh, N, n, D) == HDPG_OK);
            CHECK(hdpg_project_q15_ref(th2, S, H, B, sh, N, n, D) == HDPG_OK);
            CHECK(memcmp(th, th2, sizeof(uint32_t) * ND) == 0);
            CHECK(hdpg_encode_q15(c, s, S, H, B, sh, N, n, D) == HDPG_OK);
            CHECK(hdpg_encode_q15_ref(c2, s2, S, H, B, sh, N, n, D) == HDPG_OK);
            CHECK(memcmp(c, c2, sizeof(int16_t) * ND) == 0 && memcmp(s, s2, sizeof(int16_t) * ND) == 0);
            /* the actor's cos alone: the same cos */
            memset(c2, 0, sizeof(int16_t) * ND);
            CHECK(hdpg_encode_cos_q15(c2, S, H, B, sh, N, n, D) == HDPG_OK);
            CHECK(memcmp(c, c2, sizeof(int16_t) * ND) == 0);
        }
        CHECK(hdpg_sincos_q15(c, s, th, (int)ND) == HDPG_OK);
        CHECK(hdpg_sincos_q15_ref(c2, s2, th, (int)ND) == HDPG_OK);
        CHECK(memcmp(c, c2, sizeof(int16_t) * ND) == 0 && memcmp(s, s2, sizeof(int16_t) * ND) == 0);
        /* table outputs (|x| <= 32767), then raw int16 rows (-32768 included) */
        for (int raw = 0; raw <= 1; raw++) {
            if (raw) { fill16(c, ND, &st, 1); fill16(s, ND, &st, 1); }
            CHECK(hdpg_actor_mean_q15(mu, c, Ct, cf, N, D, m) == HDPG_OK);
            CHECK(hdpg_actor_mean_q15_ref(mu2, c, Ct, cf, N, D, m) == HDPG_OK);
            CHECK(memcmp(mu, mu2, sizeof(int32_t) * (size_t)N * m) == 0);
            for (int mf = 1; mf <= 40; mf += 39) {
                CHECK(hdpg_critic_value_q15(V, c, s, Mr, Mi, mf, N, D) == HDPG_OK);
                CHECK(hdpg_critic_value_q15_ref(V2, c, s, Mr, Mi, mf, N, D) == HDPG_OK);
                CHECK(memcmp(V, V2, sizeof(int32_t) * N) == 0);
            }
        }
        /* the streaming forward pass of one observation */
        double mean[32], inv[32];
        for (int k = 0; k < n; k++) { mean[k] = 0.0; inv[k] = 1.0; }
        hdpg_q15_model M = {n, D, m, 11, 17, 12, cf, 10.0, mean, inv, H, B, Ct, Mr, Mi, 0, 0};
        int64_t acc[9];
        CHECK(hdpg_forward_q15(mu, V, acc, &M, S) == HDPG_OK);
        CHECK(hdpg_forward_q15_ref(mu2, V2, acc, &M, S) == HDPG_OK);
        CHECK(memcmp(mu, mu2, sizeof(int32_t) * m) == 0 && V[0] == V2[0]);
    }
    free(S); free(H); free(Ct); free(Mr); free(Mi); free(B); free(th); free(th2);
    free(c); free(s); free(c2); free(s2); free(mu); free(mu2); free(V); free(V2);
}

/* The critic update visits rows in the order given: rows = 0..N-1 is rows =
 * NULL, and two passes in one call are two calls. */
static void test_critic_update_order(void)
{
    enum { N = 5, D = 33 };
    uint64_t st = 42;
    int16_t c[N * D], s[N * D];
    int32_t R[N], W1[D], V1[D], W2[D], V2[D];
    int64_t rows[2 * N];
    for (int i = 0; i < N * D; i++) { c[i] = rnd16(&st); s[i] = rnd16(&st); }
    for (int i = 0; i < N; i++) R[i] = (int32_t)(rnd(&st) >> 8) - (1 << 23);
    for (int i = 0; i < 2 * N; i++) rows[i] = i % N;
    memset(W1, 0, sizeof W1); memset(V1, 0, sizeof V1);
    memset(W2, 0, sizeof W2); memset(V2, 0, sizeof V2);
    const int32_t step = (int32_t)(0.05 / D * 1073741824.0);
    CHECK(hdpg_critic_update_q15(W1, V1, c, s, R, NULL, step, 20, N, D, 0) == HDPG_OK);
    CHECK(hdpg_critic_update_q15(W2, V2, c, s, R, rows, step, 20, N, D, N) == HDPG_OK);
    CHECK(memcmp(W1, W2, sizeof W1) == 0 && memcmp(V1, V2, sizeof V1) == 0);
    int nonzero = 0;
    for (int d = 0; d < D; d++) nonzero |= W1[d] != 0;
    CHECK(nonzero);
    CHECK(hdpg_critic_update_q15(W1, V1, c, s, R, NULL, step, 20, N, D, 0) == HDPG_OK);
    memset(W2, 0, sizeof W2); memset(V2, 0, sizeof V2);
    CHECK(hdpg_critic_update_q15(W2, V2, c, s, R, rows, step, 20, N, D, 2 * N) == HDPG_OK);
    CHECK(memcmp(W1, W2, sizeof W1) == 0 && memcmp(V1, V2, sizeof V1) == 0);
}

/* The critic update's SIMD path == its portable twin, bit for bit, on data at
 * the bounds: every w_frac (45 - w_frac inside and outside both the SIMD
 * path's [16, 32] and the portable 32-bit lanes' [17, 30]), D around the
 * vector width (8) and the training sizes, cos / sin over the whole int16
 * range (-32768 and 32767 included), masters at and near INT32_MIN and
 * INT32_MAX, steps up to INT32_MAX and targets at the int32 limits (so that g
 * and the updates saturate), rows repeated. */
static void test_critic_update_simd(void)
{
    enum { N = 6, COUNT = 14 };
    const int dims[] = {1, 7, 8, 9, 15, 16, 17, 29, 33, 1000, 1500};
    const int32_t steps[] = {0, 1, 1 << 20, 53687, INT32_MAX};
    const int64_t rows[COUNT] = {3, 3, 0, 5, 1, 1, 1, 4, 2, 0, 5, 5, 3, 2};
    uint64_t st = 7;
    int32_t R[N];
    for (int i = 0; i < N; i++) R[i] = (int32_t)(rnd(&st) >> 4) - (1 << 27);
    R[0] = INT32_MIN; R[1] = INT32_MAX; R[2] = 0;
    int cases = 0, mismatches = 0;
    for (size_t k = 0; k < sizeof dims / sizeof dims[0]; k++) {
        const int D = dims[k];
        int16_t *c = malloc(sizeof(int16_t) * N * D), *s = malloc(sizeof(int16_t) * N * D);
        int32_t *W0 = malloc(sizeof(int32_t) * 2 * D), *W1 = malloc(sizeof(int32_t) * 2 * D),
                *W2 = malloc(sizeof(int32_t) * 2 * D);
        for (int i = 0; i < N * D; i++) { c[i] = rnd16(&st); s[i] = rnd16(&st); }
        for (int i = 0; i < N * D; i += 5) { c[i] = INT16_MIN; s[i] = INT16_MIN; }
        for (int i = 2; i < N * D; i += 7) { c[i] = INT16_MAX; s[i] = INT16_MIN; }
        for (int d = 0; d < D; d++) c[d] = s[d] = INT16_MIN;       /* row 0: all -32768 */
        for (int d = 0; d < D; d++) c[D + d] = s[D + d] = INT16_MAX; /* row 1: all 32767 */
        for (int w_frac = 1; w_frac <= 45; w_frac++)
            for (size_t j = 0; j < sizeof steps / sizeof steps[0]; j++) {
            for (int big = 0; big < 2; big++) {
                /* big: masters at the limits; else |W| < 2^11, where V does not
                 * saturate and the low bits of the dot decide its rounding */
                for (int d = 0; d < 2 * D; d++) {
                    const uint32_t u = rnd(&st);
                    switch (big ? d % 4 : 4) {
                    case 0: W0[d] = INT32_MAX - (int32_t)(u & 0xFFFF); break;
                    case 1: W0[d] = INT32_MIN + (int32_t)(u & 0xFFFF); break;
                    case 2: W0[d] = (int32_t)u; break;
                    case 3: W0[d] = (int32_t)(u >> 12) - (1 << 19); break;
                    default: W0[d] = (int32_t)(u >> 21) - (1 << 10); break;
                    }
                }
                memcpy(W1, W0, sizeof(int32_t) * 2 * D);
                memcpy(W2, W0, sizeof(int32_t) * 2 * D);
                CHECK(hdpg_critic_update_q15(W1, W1 + D, c, s, R, rows, steps[j], w_frac, N, D,
                                             COUNT) == HDPG_OK);
                CHECK(hdpg_critic_update_q15_ref(W2, W2 + D, c, s, R, rows, steps[j], w_frac, N,
                                                 D, COUNT) == HDPG_OK);
                mismatches += memcmp(W1, W2, sizeof(int32_t) * 2 * D) != 0;
                CHECK(hdpg_critic_update_q15(W1, W1 + D, c, s, R, NULL, steps[j], w_frac, N, D,
                                             0) == HDPG_OK);
                CHECK(hdpg_critic_update_q15_ref(W2, W2 + D, c, s, R, NULL, steps[j], w_frac, N,
                                                 D, 0) == HDPG_OK);
                mismatches += memcmp(W1, W2, sizeof(int32_t) * 2 * D) != 0;
                cases += 2;
            }
            }
        free(c); free(s); free(W0); free(W1); free(W2);
    }
    CHECK(mismatches == 0);
    printf("  critic update: SIMD == portable twin on %d cases (%d mismatches)\n", cases,
           mismatches);
}

int main(void)
{
    test_table_error();
    test_project_modular();
    const int dims[][3] = {{1, 1, 1}, {3, 7, 2}, {17, 63, 6}, {17, 64, 6}, {17, 65, 6},
                           {17, 1500, 6}, {5, 129, 1}, {2, 16, 1}, {16, 256, 3}, {16, 257, 3},
                           {17, 272, 6}, {9, 531, 7}, {4, 17, 2}, {17, 31, 6}};
    for (size_t i = 0; i < sizeof dims / sizeof dims[0]; i++)
        check_act_composition(dims[i][0], dims[i][1], dims[i][2], 7 + i);
    const int edims[][3] = {{1, 1, 1}, {2, 16, 1}, {17, 15, 6}, {17, 16, 6}, {16, 257, 3},
                            {3, 513, 2}, {17, 1500, 6}, {4, 4111, 8}};
    for (size_t i = 0; i < sizeof edims / sizeof edims[0]; i++)
        check_act_extremes(edims[i][0], edims[i][1], edims[i][2], 99 + i);
    /* odd sizes around the SIMD width (16) and block sizes (64, 256) */
    const int sizes[] = {1, 3, 7, 15, 16, 17, 31, 33, 63, 65, 129, 255, 257, 513, 1500};
    const int bdims[][3] = {{1, 1, 1}, {3, 3, 3}, {7, 7, 7}, {1, 17, 6}, {3, 2, 1}};
    for (size_t i = 0; i < sizeof sizes / sizeof sizes[0]; i++)
        for (size_t b = 0; b < sizeof bdims / sizeof bdims[0]; b++)
            check_simd_equals_ref(bdims[b][0], bdims[b][1], sizes[i], bdims[b][2], 1000 + 16 * i + b);
    printf("  SIMD level %d: every batch kernel == its portable twin\n", hdpg_q15_simd_level());
    test_critic_update_order();
    test_critic_update_simd();
    test_rounding_and_quantize();
    test_status_codes();
    if (failures) {
        fprintf(stderr, "test_q15: %d failure(s)\n", failures);
        return 1;
    }
    printf("test_q15: ok\n");
    return 0;
}
