/*
 * main_pendulum_learn.c -- HDPG learns Pendulum-v1 from scratch, in C alone,
 * on the host: the run of pendulum_learn.h (the firmware loop of hdpg_loop.h on
 * the C Pendulum of pendulum.h), which `make m4-learn` runs on a Cortex-M4.
 *
 *   pendulum_learn [SEED [STEPS [PRECISION]]]   (defaults 0, 150000, float32;
 *                                                 PRECISION float32 or int16)
 *
 * prints one line per update on stdout and nothing else: the env steps so
 * far, then the mean return of the last 20 finished episodes ("nan" before
 * the first ends); a seed gives the same lines on every run and on the board.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "pendulum_learn.h"

static int write_line(void *ctx, const char *line, size_t len)
{
    return fwrite(line, 1, len, (FILE *)ctx) != len;
}

int main(int argc, char **argv)
{
    const unsigned long long seed = argc > 1 ? strtoull(argv[1], NULL, 10) : 0;
    const long long steps = argc > 2 ? strtoll(argv[2], NULL, 10) : 150000;
    const char *precision = argc > 3 ? argv[3] : "float32";
    const int int16 = strcmp(precision, "int16") == 0;
    if (argc > 4 || steps < 0 || (!int16 && strcmp(precision, "float32") != 0)) {
        fprintf(stderr, "usage: pendulum_learn [SEED [STEPS [float32|int16]]]\n");
        return 2;
    }
    /* as on the board: the block of the precision's image */
    static uint64_t block[HDPG_PENDULUM_LEARN_BYTES / 8];
    static uint64_t block16[HDPG_PENDULUM_LEARN_BYTES_INT16 / 8];
    const hdpg_status s = int16
        ? hdpg_pendulum_learn(block16, sizeof block16, seed, steps, HDPG_LEARN_Q15, write_line,
                              stdout)
        : hdpg_pendulum_learn(block, sizeof block, seed, steps, HDPG_LEARN_F32, write_line,
                              stdout);
    if (s != HDPG_OK) {
        fprintf(stderr, "pendulum_learn: %s\n", hdpg_status_str(s));
        return 1;
    }
    return fflush(stdout) != 0;
}
