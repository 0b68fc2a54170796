/*
 * bench_act.c -- host latency of hdpg_model_act (one observation, one
 * thread) for an exported model: bench_act MODEL.bin [reps]. Prints
 * "ns_per_act <median of 7 runs>". Observations cycle through 64 random
 * vectors so the branch predictor does not see one input only.
 */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "hdpg_model.h"

static double now_ns(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec * 1e9 + (double)t.tv_nsec;
}

static int cmp(const void *a, const void *b)
{
    const double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

int main(int argc, char **argv)
{
    if (argc < 2)
        return 2;
    const long reps = argc > 2 ? atol(argv[2]) : 20000;
    FILE *f = fopen(argv[1], "rb");
    if (!f)
        return 1;
    fseek(f, 0, SEEK_END);
    const long size = ftell(f);
    fseek(f, 0, SEEK_SET);
    void *blob = malloc((size_t)size);
    if (!blob || fread(blob, 1, (size_t)size, f) != (size_t)size)
        return 1;
    fclose(f);
    hdpg_model model;
    hdpg_status st = hdpg_model_load(&model, blob, (size_t)size);
    if (st != HDPG_OK) {
        fprintf(stderr, "%s\n", hdpg_status_str(st));
        return 1;
    }
    const size_t wb = hdpg_model_work_bytes(&model);
    void *work = malloc(wb);
    double *obs = malloc(sizeof(double) * 64 * (size_t)model.n), action[HDPG_MAX_ACT];
    unsigned long long s = 88172645463325252ULL;
    for (int i = 0; i < 64 * model.n; i++) {
        s ^= s << 13; s ^= s >> 7; s ^= s << 17;
        obs[i] = (double)(s >> 11) / 9007199254740992.0 * 4.0 - 2.0;
    }
    double runs[7], sink = 0.0;
    for (int r = 0; r < 7; r++) {
        const double t0 = now_ns();
        for (long i = 0; i < reps; i++) {
            hdpg_model_act(action, NULL, work, wb, &model, obs + (size_t)(i & 63) * model.n);
            sink += action[0];
        }
        runs[r] = (now_ns() - t0) / (double)reps;
    }
    qsort(runs, 7, sizeof runs[0], cmp);
    printf("ns_per_act %.1f\n", runs[3]);
    fprintf(stderr, "(checksum %g)\n", sink);
    free(obs);
    free(work);
    free(blob);
    return 0;
}
