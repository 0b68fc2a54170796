/*
 * peak.c -- this machine's own limits on one core, for bench_kernels.py to
 * set each kernel's speed beside: a STREAM-style copy (GB/s, counting the
 * bytes read and written) from a buffer in cache and from one in memory,
 * and the float32 arithmetic peak (GFLOP/s) of one SIMD path, once as fused
 * multiply-adds (the machine's peak) and once as a multiply and an add (the
 * peak of hdpg's kernels, which are built without contraction so that every
 * build and every path rounds alike).
 *
 * One build per SIMD path, with that path's register width (LANES floats)
 * and only its instructions:
 *   cc -O3 -ffp-contract=off -DLANES=4                bench/peak.c -lm  # default (SSE2)
 *   cc -O3 -ffp-contract=off -DLANES=8  -mavx2 -mfma  bench/peak.c -lm  # avx2
 *   cc -O3 -ffp-contract=off -DLANES=16 -mavx512f -mfma bench/peak.c -lm  # avx512
 * (-mfma only enables the fused loop's instruction: the multiply-then-add
 * loop is two operations either way.) The fused loop's multiply-add is
 * __builtin_fmaf per lane, vectorised; a build without FMA (the default
 * path) prints fma_gflops nan rather than time libm's fmaf.
 *
 * Each loop runs CHAINS independent accumulator vectors, enough to cover the
 * latency of a multiply and an add on two pipes each (Zen, Intel since
 * Skylake), and every lane of every chain feeds the printed checksum, so no
 * lane can be optimised away. Prints one "name value" line per figure. Best
 * of several repeats: load on a shared machine adds time, never removes it.
 */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#ifndef LANES
#define LANES 4           /* floats per vector register: 4 SSE2, 8 AVX2, 16 AVX-512 */
#endif
#define CHAINS 12         /* independent accumulators (12 + 2 of 16 registers) */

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

static volatile float seed_x = 0.999999f, seed_y = 1e-7f;
static volatile float sink;

/* GFLOP/s of CHAINS independent a = a * x + y chains, fused or not. */
static double flops(int fused, long iters, int reps)
{
    vec acc[CHAINS], x, y;
    for (int l = 0; l < LANES; l++) {
        x[l] = seed_x;   /* volatile: the compiler cannot fold the chains */
        y[l] = seed_y;
    }
    double best = 1e30;
    for (int r = 0; r < reps; r++) {
        for (int c = 0; c < CHAINS; c++)
            for (int l = 0; l < LANES; l++)
                acc[c][l] = (float)(c + l);
        double t0 = now();
        if (fused) {
            for (long i = 0; i < iters; i++)
                for (int c = 0; c < CHAINS; c++)
                    for (int l = 0; l < LANES; l++)
                        acc[c][l] = __builtin_fmaf(acc[c][l], x[l], y[l]);
        } else {
            for (long i = 0; i < iters; i++)
                for (int c = 0; c < CHAINS; c++)
                    acc[c] = acc[c] * x + y;   /* two operations: -ffp-contract=off */
        }
        double t = now() - t0;
        best = t < best ? t : best;
        float s = 0;                           /* every lane of every chain */
        for (int c = 0; c < CHAINS; c++)
            for (int l = 0; l < LANES; l++)
                s += acc[c][l];
        sink = s;
    }
    return 2.0 * LANES * CHAINS * iters / best / 1e9;
}

int main(void)
{
    printf("lanes %d\n", LANES);
    printf("copy_l2_gbs %.1f\n", copy_gbs(512 * 1024, 5));
    printf("copy_mem_gbs %.1f\n", copy_gbs(256u * 1024 * 1024, 3));
#if defined(__FMA__) || defined(__AVX512F__)
    printf("fma_gflops %.1f\n", flops(1, 20000000 / LANES * 4, 5));
#else
    printf("fma_gflops nan\n");
#endif
    printf("mul_add_gflops %.1f\n", flops(0, 20000000 / LANES * 4, 5));
    return 0;
}
