/*
 * peak.c -- this machine's own limits on one core, for bench_kernels.py to
 * set each kernel's speed beside: a STREAM-style copy (GB/s, counting the
 * bytes read and written) from a buffer in cache and from one in memory,
 * and the float32 arithmetic peak (GFLOP/s) of a loop of independent
 * multiply-adds, once as fused multiply-adds (the machine's peak) and once
 * as a multiply and an add (the peak of hdpg's kernels, which are built
 * without contraction so that every build rounds alike).
 *
 *   cc -O3 -march=native -ffp-contract=off bench/peak.c -o /tmp/peak && /tmp/peak
 *
 * Prints one "name value" line per figure. Best of several repeats: load on
 * a shared machine adds time, never removes it.
 */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#ifndef LANES
#define LANES 16          /* floats per vector value (one zmm, two ymm, ...) */
#endif
#define CHAINS 12         /* independent accumulators: covers FMA latency x ports */

typedef float vec __attribute__((vector_size(LANES * sizeof(float))));

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

/* Bytes moved per second by memcpy of `bytes` bytes, best of `reps`. */
static double copy_gbs(size_t bytes, int reps)
{
    char *a = malloc(bytes), *b = malloc(bytes);
    if (!a || !b)
        return 0.0;
    memset(a, 1, bytes);
    memset(b, 2, bytes);
    int inner = (int)(1e9 / bytes) + 1;   /* ~1 GB per repeat */
    double best = 1e30;
    for (int r = 0; r < reps; r++) {
        double t0 = now();
        for (int i = 0; i < inner; i++) {
            memcpy(b, a, bytes);
            __asm__ volatile("" : : "r"(b) : "memory");
        }
        double t = (now() - t0) / inner;
        best = t < best ? t : best;
    }
    free(a);
    free(b);
    return 2.0 * bytes / best / 1e9;
}

/* GFLOP/s of CHAINS independent a = a * x + y chains, fused or not. */
static double flops(int fused, long iters, int reps)
{
    vec acc[CHAINS], x, y;
    for (int l = 0; l < LANES; l++) {
        x[l] = 0.999999f;
        y[l] = 1e-7f;
    }
    double best = 1e30;
    for (int r = 0; r < reps; r++) {
        for (int c = 0; c < CHAINS; c++)
            for (int l = 0; l < LANES; l++)
                acc[c][l] = (float)(c + l);
        double t0 = now();
        if (fused) {
            for (long i = 0; i < iters; i++)
                for (int c = 0; c < CHAINS; c++) {
                    for (int l = 0; l < LANES; l++)
                        acc[c][l] = __builtin_fmaf(acc[c][l], x[l], y[l]);
                }
        } else {
            for (long i = 0; i < iters; i++) {
                for (int c = 0; c < CHAINS; c++)
                    acc[c] = acc[c] * x + y;   /* two operations: -ffp-contract=off */
            }
        }
        double t = now() - t0;
        best = t < best ? t : best;
        float s = 0;
        for (int c = 0; c < CHAINS; c++)
            s += acc[c][0];
        if (s == 12345.0f)
            puts("");   /* use the result */
    }
    return 2.0 * LANES * CHAINS * iters / best / 1e9;
}

int main(void)
{
    printf("copy_l2_gbs %.1f\n", copy_gbs(512 * 1024, 5));
    printf("copy_mem_gbs %.1f\n", copy_gbs(256u * 1024 * 1024, 3));
    printf("fma_gflops %.1f\n", flops(1, 20000000, 5));
    printf("mul_add_gflops %.1f\n", flops(0, 20000000, 5));
    return 0;
}
