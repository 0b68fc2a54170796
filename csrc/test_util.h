/*
 * test_util.h -- what the C test programs share: an EXPECT that counts and
 * reports failures without stopping, and a seeded xorshift generator (test
 * data without any global state in the library itself). Define
 * TEST_RNG_SEED before including to pick another stream, TEST_NO_EXPECT to
 * take only the generator.
 */
#ifndef HDPG_TEST_UTIL_H
#define HDPG_TEST_UTIL_H

#include <math.h>
#include <stdint.h>
#include <stdio.h>

#ifndef TEST_RNG_SEED
#define TEST_RNG_SEED 88172645463325252ULL
#endif

#ifndef TEST_NO_EXPECT /* a program with its own bookkeeping (the fuzzer) skips this part */
static int failures = 0;
static int checks = 0;

#define EXPECT(cond, ...)                                              \
    do {                                                               \
        checks++;                                                      \
        if (!(cond)) {                                                 \
            failures++;                                                \
            fprintf(stderr, "FAIL %s:%d: ", __FILE__, __LINE__);       \
            fprintf(stderr, __VA_ARGS__);                              \
            fputc('\n', stderr);                                       \
        }                                                              \
    } while (0)
#endif

static unsigned long long rng_state = TEST_RNG_SEED;

static inline uint64_t next_u64(void)
{
    rng_state ^= rng_state << 13;
    rng_state ^= rng_state >> 7;
    rng_state ^= rng_state << 17;
    return rng_state;
}

/* Uniform in [0, 1). */
static inline double uniform(void) { return (double)(next_u64() >> 11) / 9007199254740992.0; }

/* Standard normal (Box-Muller). */
static inline double normal(void)
{
    return sqrt(-2.0 * log(uniform() + 1e-12)) * cos(6.283185307179586 * uniform());
}

#endif /* HDPG_TEST_UTIL_H */
