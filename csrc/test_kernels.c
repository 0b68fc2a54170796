/*
 * test_kernels.c -- the float32 kernels against double-precision loops, and
 * every error path, in plain C (no Python). Run by `make test`, and under
 * AddressSanitizer + UndefinedBehaviorSanitizer by the Python test suite.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "hdpg.h"
#include "test_util.h"

static float *randn(int len, double scale)
{
    float *a = malloc(sizeof(float) * (size_t)len);
    for (int i = 0; i < len; i++) {
        a[i] = (float)(scale * normal());
    }
    return a;
}

static void test_shapes(int N, int n, int D, int m)
{
    float *S = randn(N * n, 1.0), *H = randn(n * D, 1.0 / 3.0), *B = randn(D, 2.0);
    float *Ct = randn(m * D, 0.05), *Mre = randn(D, 3.0), *Mim = randn(D, 3.0);
    float *P = malloc(sizeof(float) * N * D), *c = malloc(sizeof(float) * N * D);
    float *s = malloc(sizeof(float) * N * D), *mu = malloc(sizeof(float) * N * m);
    float *V = malloc(sizeof(float) * N);

    EXPECT(hdpg_project_f32(P, S, H, B, N, n, D) == HDPG_OK, "project status");
    EXPECT(hdpg_encode_f32(c, s, S, H, B, N, n, D) == HDPG_OK, "encode status");
    double max_p = 0, max_cs = 0;
    for (int i = 0; i < N; i++)
        for (int d = 0; d < D; d++) {
            double p = B[d];
            for (int k = 0; k < n; k++)
                p += (double)S[i * n + k] * H[k * D + d];
            max_p = fmax(max_p, fabs(p - P[i * D + d]));
            /* encode works from its own float32 P: compare to cos of that. */
            max_cs = fmax(max_cs, fabs(cos((double)P[i * D + d]) - c[i * D + d]));
            max_cs = fmax(max_cs, fabs(sin((double)P[i * D + d]) - s[i * D + d]));
        }
    EXPECT(max_p < 1e-4, "project error %g (N=%d n=%d D=%d)", max_p, N, n, D);
    EXPECT(max_cs < 4e-7, "encode error %g (N=%d n=%d D=%d)", max_cs, N, n, D);

    EXPECT(hdpg_actor_mean_f32(mu, c, Ct, N, D, m) == HDPG_OK, "actor_mean status");
    EXPECT(hdpg_critic_value_f32(V, c, s, Mre, Mim, N, D) == HDPG_OK, "critic_value status");
    double max_mu = 0, max_v = 0;
    for (int i = 0; i < N; i++) {
        for (int j = 0; j < m; j++) {
            double acc = 0;
            for (int d = 0; d < D; d++)
                acc += (double)c[i * D + d] * Ct[j * D + d];
            max_mu = fmax(max_mu, fabs(acc - mu[i * m + j]));
        }
        double v = 0;
        for (int d = 0; d < D; d++)
            v += (double)c[i * D + d] * Mre[d] + (double)s[i * D + d] * Mim[d];
        max_v = fmax(max_v, fabs(v / D - V[i]));
    }
    EXPECT(max_mu < 1e-5 * sqrt(D), "actor_mean error %g", max_mu);
    EXPECT(max_v < 1e-5 * sqrt(D), "critic_value error %g", max_v);

    /* critic_update with beta = 1 on one sample puts its value on the target. */
    float target = 7.25f;
    EXPECT(hdpg_critic_update_f32(Mre, Mim, c, s, &target, NULL, 1.0f, 1, D, 0) == HDPG_OK, "update status");
    EXPECT(hdpg_critic_value_f32(V, c, s, Mre, Mim, 1, D) == HDPG_OK, "value status");
    EXPECT(fabs(V[0] - target) < 1e-4 * (1 + sqrt(D)), "beta=1 update: V=%g target=%g", V[0], target);

    free(S); free(H); free(B); free(Ct); free(Mre); free(Mim);
    free(P); free(c); free(s); free(mu); free(V);
}

static void test_actor_grad(void)
{
    const int N = 5, D = 7, m = 3;
    float *X = randn(N * D, 1.0), *Ct = randn(m * D, 0.3), *a = randn(N * m, 1.0);
    float sigma[3] = {0.5f, 0.8f, 1.1f}, logp_old[5], adv[5] = {1.5f, -0.7f, 2.0f, -1.0f, 0.3f};
    float gradT[21], logp[5], gls[3], scratch[64];
    double loss = 0;
    for (int t = 0; t < N; t++)
        logp_old[t] = -3.0f + 0.4f * t;
    EXPECT(hdpg_actor_grad_scratch_f32(N, m) <= 64, "scratch size");
    EXPECT(hdpg_actor_grad_f32(gradT, &loss, logp, gls, scratch, X, a, logp_old, adv, Ct, sigma,
                               NULL, 0, 0.2f, N, D, m) == HDPG_OK, "actor_grad status");
    /* Central differences of the loss, in double, for every entry of C. */
    double max_err = 0;
    for (int j = 0; j < m; j++)
        for (int d = 0; d < D; d++) {
            double Lp = 0, Lm = 0;
            for (int sgn = -1; sgn <= 1; sgn += 2) {
                double total = 0;
                for (int t = 0; t < N; t++) {
                    double quad = 0, lsum = 0;
                    for (int jj = 0; jj < m; jj++) {
                        double mu = 0;
                        for (int dd = 0; dd < D; dd++)
                            mu += (double)X[t * D + dd] *
                                  (Ct[jj * D + dd] + (jj == j && dd == d ? sgn * 1e-6 : 0));
                        double z = (a[t * m + jj] - mu) / sigma[jj];
                        quad += z * z;
                        lsum += log(sigma[jj]);
                    }
                    double lp = -0.5 * quad - lsum - m * 0.91893853320467274178;
                    double r = exp(lp - logp_old[t]), A = adv[t];
                    double rc = fmin(fmax(r, 0.8), 1.2);
                    total += fmin(r * A, rc * A);
                }
                if (sgn < 0) Lm = -total / N; else Lp = -total / N;
            }
            double fd = (Lp - Lm) / 2e-6;
            max_err = fmax(max_err, fabs(fd - gradT[j * D + d]));
        }
    EXPECT(max_err < 1e-3, "actor_grad vs finite differences: %g", max_err);
    free(X); free(Ct); free(a);
}

static void test_errors(void)
{
    float x[4] = {0}, y[4] = {0};
    double obs[2] = {0.0, NAN};
    double loss;
    float sigma_bad[1] = {0.0f};
    EXPECT(hdpg_project_f32(NULL, x, x, x, 1, 1, 1) == HDPG_ERR_NULL, "project NULL");
    EXPECT(hdpg_project_f32(x, x, x, x, 0, 1, 1) == HDPG_ERR_SIZE, "project N=0");
    EXPECT(hdpg_encode_f32(x, y, x, x, x, 1, -1, 1) == HDPG_ERR_SIZE, "encode n<0");
    EXPECT(hdpg_critic_update_f32(x, y, x, y, x, NULL, 0.1f, 1, 0, 0) == HDPG_ERR_SIZE, "update D=0");
    EXPECT(hdpg_actor_grad_f32(x, &loss, NULL, NULL, y, x, x, x, x, x, sigma_bad, NULL, 0, 0.2f,
                               1, 1, 1) == HDPG_ERR_VALUE, "actor_grad sigma=0");
    const int64_t bad_rows[2] = {0, 1};
    float one_sigma[1] = {1.0f};
    EXPECT(hdpg_actor_grad_f32(x, &loss, NULL, NULL, y, x, x, x, x, x, one_sigma, bad_rows, 2,
                               0.2f, 1, 1, 1) == HDPG_ERR_VALUE, "actor_grad row out of range");
    EXPECT(hdpg_critic_update_f32(x, y, x, y, x, bad_rows, 0.1f, 1, 1, 2) == HDPG_ERR_VALUE,
           "critic_update row out of range");
    EXPECT(hdpg_act_f32(x, x, x, x, x, obs, x, x, 10.0f, x, x, x, x, x, 1, 2, 1, 1)
           == HDPG_ERR_NONFINITE, "act NaN obs");
    EXPECT(hdpg_set_num_threads(0) == HDPG_ERR_VALUE, "threads 0");
    EXPECT(strlen(hdpg_status_str(HDPG_ERR_CHECKSUM)) > 0, "status string");
    EXPECT(strcmp(hdpg_status_str(HDPG_ERR_NONFINITE), "observation holds NaN or inf") == 0,
           "non-finite status string");
    EXPECT(strcmp(hdpg_status_str((hdpg_status)99), "unknown status") == 0, "unknown status");
}

/* Every kernel's output on one SIMD path, into out (sizes of paths_run). */
static void paths_run(float *out, int N, int n, int D, int m, const float *S, const float *H,
                      const float *B, const float *Ct, const float *Mre, const float *Mim,
                      const float *act, const float *lp_old, const float *adv)
{
    float *c = out, *s = c + N * D, *P = s + N * D, *mu = P + N * D, *V = mu + N * m;
    float *mr = V + N, *mi = mr + D, *g = mi + D, *lp = g + m * D, *gls = lp + N;
    float *scratch = malloc(sizeof(float) * (size_t)hdpg_actor_grad_scratch_f32(N, m));
    float sigma[8] = {0.5f, 0.3f, 0.7f, 0.4f, 0.6f, 0.2f, 0.9f, 0.5f};
    double loss;
    EXPECT(hdpg_encode_f32(c, s, S, H, B, N, n, D) == HDPG_OK, "encode status");
    EXPECT(hdpg_project_f32(P, S, H, B, N, n, D) == HDPG_OK, "project status");
    EXPECT(hdpg_actor_mean_f32(mu, c, Ct, N, D, m) == HDPG_OK, "actor_mean status");
    EXPECT(hdpg_critic_value_f32(V, c, s, Mre, Mim, N, D) == HDPG_OK, "critic_value status");
    memcpy(mr, Mre, sizeof(float) * D);
    memcpy(mi, Mim, sizeof(float) * D);
    EXPECT(hdpg_critic_update_f32(mr, mi, c, s, V, NULL, 0.05f, N, D, N) == HDPG_OK,
           "critic_update status");
    EXPECT(hdpg_actor_grad_f32(g, &loss, lp, gls, scratch, c, act, lp_old, adv, Ct, sigma, NULL,
                               N, 0.2f, N, D, m) == HDPG_OK, "actor_grad status");
    gls[m] = (float)loss;
    free(scratch);
}

/* The SIMD paths this CPU supports give the same bits as the default path. */
static void test_paths(int N, int n, int D, int m)
{
    float *S = randn(N * n, 1.0), *H = randn(n * D, 1.0 / 3.0), *B = randn(D, 2.0);
    float *Ct = randn(m * D, 0.05), *Mre = randn(D, 3.0), *Mim = randn(D, 3.0);
    float *act = randn(N * m, 0.5), *lp_old = randn(N, 1.0), *adv = randn(N, 1.0);
    const size_t len = (size_t)N * D * 3 + (size_t)N * m + N + 2 * D + (size_t)m * D + N + m + 1;
    float *ref = calloc(len, sizeof(float)), *out = calloc(len, sizeof(float));
    const int start = hdpg_simd_get();
    EXPECT(hdpg_simd_set(HDPG_SIMD_DEFAULT) == HDPG_OK, "default path always runs");
    paths_run(ref, N, n, D, m, S, H, B, Ct, Mre, Mim, act, lp_old, adv);
    for (int p = 1; p < HDPG_SIMD_COUNT; p++) {
        if (!hdpg_simd_supported(p)) {
            const int before = hdpg_simd_get();
            EXPECT(hdpg_simd_set(p) == HDPG_ERR_VALUE && hdpg_simd_get() == before,
                   "an unsupported path (%s) is refused, the path unchanged", hdpg_simd_name(p));
            continue;
        }
        EXPECT(hdpg_simd_set(p) == HDPG_OK && hdpg_simd_get() == p, "set %s", hdpg_simd_name(p));
        paths_run(out, N, n, D, m, S, H, B, Ct, Mre, Mim, act, lp_old, adv);
        EXPECT(memcmp(out, ref, len * sizeof(float)) == 0, "path %s == default (N=%d D=%d m=%d)",
               hdpg_simd_name(p), N, D, m);
    }
    EXPECT(hdpg_simd_set(start) == HDPG_OK, "restore path");
    EXPECT(hdpg_simd_set(HDPG_SIMD_COUNT) == HDPG_ERR_VALUE && hdpg_simd_name(-1) == NULL,
           "not a path");
    free(S); free(H); free(B); free(Ct); free(Mre); free(Mim); free(act); free(lp_old);
    free(adv); free(ref); free(out);
}

int main(void)
{
    const int shapes[][4] = {{1, 1, 1, 1}, {1, 17, 1500, 6}, {3, 5, 7, 2}, {17, 4, 33, 1},
                             {40, 11, 513, 3}};
    for (size_t k = 0; k < sizeof shapes / sizeof shapes[0]; k++)
        test_shapes(shapes[k][0], shapes[k][1], shapes[k][2], shapes[k][3]);
    test_actor_grad();
    test_errors();
    const int pshapes[][4] = {{1, 3, 5, 1}, {20, 17, 1500, 6}, {37, 5, 531, 7}, {9, 4, 64, 8}};
    for (size_t k = 0; k < sizeof pshapes / sizeof pshapes[0]; k++)
        test_paths(pshapes[k][0], pshapes[k][1], pshapes[k][2], pshapes[k][3]);
    if (failures) {
        fprintf(stderr, "test_kernels: %d of %d checks failed\n", failures, checks);
        return 1;
    }
    printf("test_kernels: all passed (openmp=%d, simd path %s, %d checks)\n", hdpg_has_openmp(),
           hdpg_simd_name(hdpg_simd_get()), checks);
    return 0;
}
