/*
 * act_c.c -- single-step act latency in C: hdpg_act_f32 against hdpg_act_q15
 * on the same random model (no Python). Best of many repeats, because the
 * machine is shared: load adds time, never removes it.
 *
 *   cc -O3 -std=c99 -fno-wrapv -fno-math-errno -fno-trapping-math -Icsrc \
 *      bench/act_c.c $(ls csrc/*.c | grep -v -e test_ -e run_ -e main_) -lm -o /tmp/act_c
 *   /tmp/act_c [D n m which repeats]  (default 1500 17 6 3 301; which: 1 f32, 2 q15, 3 both)
 *   valgrind --tool=callgrind /tmp/act_c 1500 17 6 2 1   (instructions: divide by 201 calls)
 *
 * The flags are setup.py's (without OpenMP: K = 1 never uses it). Prints
 * the minimum and median of R repeats of `inner` calls each, in us per call.
 */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include "hdpg.h"
#include "hdpg_q15.h"

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

static uint64_t rng_state = 88172645463325252ull;
static uint32_t rnd(void)
{
    rng_state ^= rng_state << 13; rng_state ^= rng_state >> 7; rng_state ^= rng_state << 17;
    return (uint32_t)(rng_state >> 16);
}
static double unif(void) { return (rnd() + 0.5) / 4294967296.0; }
static double gauss(void)
{
    double s = 0;                               /* Irwin-Hall: good enough for timing */
    for (int i = 0; i < 12; i++) s += unif();
    return s - 6.0;
}

static int cmp_d(const void *a, const void *b)
{
    const double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

#define MAX_REPEATS 301
#define INNER 200

int main(int argc, char **argv)
{
    const int D = argc > 1 ? atoi(argv[1]) : 1500;
    const int n = argc > 2 ? atoi(argv[2]) : 17;
    const int m = argc > 3 ? atoi(argv[3]) : 6;
    const int which = argc > 4 ? atoi(argv[4]) : 3;     /* 1 f32, 2 q15, 3 both */
    int REPEATS = argc > 5 ? atoi(argv[5]) : MAX_REPEATS; /* 1 for callgrind */
    if (REPEATS < 1 || REPEATS > MAX_REPEATS) REPEATS = MAX_REPEATS;
    float *H = malloc(sizeof(float) * n * D), *B = malloc(sizeof(float) * D);
    float *Ct = malloc(sizeof(float) * m * D), *Mre = malloc(sizeof(float) * D);
    float *Mim = malloc(sizeof(float) * D), *mean = malloc(sizeof(float) * n);
    float *inv = malloc(sizeof(float) * n), *s = malloc(sizeof(float) * n);
    float *cP = malloc(sizeof(float) * D), *sP = malloc(sizeof(float) * D);
    float mu[256], V;
    double *obs = malloc(sizeof(double) * n), *mean64 = malloc(sizeof(double) * n);
    double *inv64 = malloc(sizeof(double) * n);
    int16_t *Hq = malloc(2 * (size_t)n * D), *Ctq = malloc(2 * (size_t)m * D);
    int16_t *Mrq = malloc(2 * (size_t)D), *Miq = malloc(2 * (size_t)D);
    uint16_t *Bq = malloc(2 * (size_t)D);
    int8_t cf[256];
    for (int i = 0; i < n * D; i++) { H[i] = gauss() / 3; Hq[i] = (int16_t)(rnd() % 4001) - 2000; }
    for (int i = 0; i < D; i++) {
        B[i] = 6.2831853f * unif(); Bq[i] = (uint16_t)rnd();
        Mre[i] = gauss(); Mim[i] = gauss();
        Mrq[i] = (int16_t)(rnd() % 60001) - 30000; Miq[i] = (int16_t)(rnd() % 60001) - 30000;
    }
    for (int i = 0; i < m * D; i++) { Ct[i] = gauss() * 0.01f; Ctq[i] = (int16_t)(rnd() % 60001) - 30000; }
    for (int k = 0; k < n; k++) {
        mean[k] = (float)gauss(); inv[k] = 1.0f; mean64[k] = mean[k]; inv64[k] = 1.0;
        obs[k] = mean[k] + 2 * gauss();
    }
    for (int j = 0; j < m; j++) cf[j] = 20;
    hdpg_q15_model q = {n, D, m, 11, 17, 24, cf, 10.0, mean64, inv64, Hq, Bq, Ctq, Mrq, Miq};
    int32_t mu_q[256], V_q;
    int16_t s_q[4096];
    int64_t acc[257];

    double t[MAX_REPEATS];
    if (which & 1) {
        hdpg_act_f32(mu, &V, s, cP, sP, obs, mean, inv, 10.0f, H, B, Ct, Mre, Mim, 1, n, D, m);
        for (int r = 0; r < REPEATS; r++) {
            const double t0 = now_s();
            for (int i = 0; i < INNER; i++)
                hdpg_act_f32(mu, &V, s, cP, sP, obs, mean, inv, 10.0f, H, B, Ct, Mre, Mim, 1, n, D, m);
            t[r] = (now_s() - t0) / INNER * 1e6;
        }
        qsort(t, REPEATS, sizeof t[0], cmp_d);
        printf("hdpg_act_f32  D=%d n=%d m=%d: min %.3f us  median %.3f us\n", D, n, m, t[0],
               t[REPEATS / 2]);
    }
    if (which & 2) {
        if (hdpg_act_q15(mu_q, &V_q, s_q, acc, &q, obs, 1) != HDPG_OK) {
            fprintf(stderr, "hdpg_act_q15 failed\n");
            return 1;
        }
        for (int r = 0; r < REPEATS; r++) {
            const double t0 = now_s();
            for (int i = 0; i < INNER; i++)
                hdpg_act_q15(mu_q, &V_q, s_q, acc, &q, obs, 1);
            t[r] = (now_s() - t0) / INNER * 1e6;
        }
        qsort(t, REPEATS, sizeof t[0], cmp_d);
        printf("hdpg_act_q15  D=%d n=%d m=%d: min %.3f us  median %.3f us  (mu_q[0] %d V_q %d)\n",
               D, n, m, t[0], t[REPEATS / 2], (int)mu_q[0], (int)V_q);
    }
    return 0;
}
