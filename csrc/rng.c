/*
 * rng.c -- the learner's counter-based generator (hdpg_learn.h): word i of a
 * key is a pure function of (key, i), so a stream is the same on every
 * platform and a state is two integers (saved with the model). The finaliser
 * is splitmix64's (Steele, Lea and Flood 2014), a bijection of uint64.
 */
#include <math.h>

#include "hdpg_learn.h"
#include "hdpg_math.h"

#define GOLDEN 0x9E3779B97F4A7C15ULL

uint64_t hdpg_rng_next(hdpg_rng *rng)
{
    uint64_t z = rng->key + (++rng->counter) * GOLDEN;
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    return z ^ (z >> 31);
}

uint32_t hdpg_rng_below(hdpg_rng *rng, uint32_t bound)
{
    return (uint32_t)(((hdpg_rng_next(rng) >> 32) * (uint64_t)bound) >> 32);
}

hdpg_status hdpg_rng_permutation(int64_t *perm, hdpg_rng *rng, int N)
{
    if (!perm || !rng)
        return HDPG_ERR_NULL;
    if (N < 1)
        return HDPG_ERR_SIZE;
    for (int i = 0; i < N; i++)
        perm[i] = i;
    for (int i = N - 1; i >= 1; i--) {
        uint32_t j = hdpg_rng_below(rng, (uint32_t)i + 1u);
        int64_t tmp = perm[i];
        perm[i] = perm[j];
        perm[j] = tmp;
    }
    return HDPG_OK;
}

double hdpg_rng_normal(hdpg_rng *rng)
{
    const double two_pi = 6.283185307179586;
    double u1 = (double)((hdpg_rng_next(rng) >> 11) + 1) * 0x1p-53; /* (0, 1] */
    double u2 = (double)(hdpg_rng_next(rng) >> 11) * 0x1p-53;       /* [0, 1) */
    /* hdpg_math.h's log and cos (sqrt is exact everywhere): the same bits on
     * every machine, where libm's need not be */
    return sqrt(-2.0 * hdpg_log(u1)) * hdpg_cos(two_pi * u2);
}
