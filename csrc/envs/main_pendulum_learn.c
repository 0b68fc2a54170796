/*
 * main_pendulum_learn.c -- HDPG learns Pendulum-v1 from scratch, in C alone,
 * on the host: the run of pendulum_learn.h (the firmware loop of hdpg_loop.h on
 * the C Pendulum of pendulum.h), which `make m4-learn` runs on a Cortex-M4.
 *
 *   pendulum_learn [SEED [STEPS [PRECISION [OUT]]]]   (defaults 0, 150000, float32;
 *                                                       PRECISION float32 or int16)
 *
 * prints one line per update on stdout and nothing else: the env steps so
 * far, then the mean return of the last 20 finished episodes ("nan" before
 * the first ends); a seed gives the same lines on every run and on the board.
 * With OUT, the learned policy's model blob (csrc/hdpg_model.h: `hdpg info OUT`,
 * `hdpg_run OUT`) is written to that file at the end, as the board writes it.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "pendulum_learn.h"

static int write_line(void *ctx, const char *line, size_t len)
{
    return fwrite(line, 1, len, (FILE *)ctx) != len;
}

static int write_bytes(void *ctx, const void *data, size_t len)
{
    return fwrite(data, 1, len, (FILE *)ctx) != len;
}

int main(int argc, char **argv)
{
    const unsigned long long seed = argc > 1 ? strtoull(argv[1], NULL, 10) : 0;
    const long long steps = argc > 2 ? strtoll(argv[2], NULL, 10) : 150000;
    const char *precision = argc > 3 ? argv[3] : "float32";
    const int int16 = strcmp(precision, "int16") == 0;
    const char *out_path = argc > 4 ? argv[4] : NULL;
    if (argc > 5 || steps < 0 || (!int16 && strcmp(precision, "float32") != 0)) {
        fprintf(stderr, "usage: pendulum_learn [SEED [STEPS [float32|int16 [OUT]]]]\n");
        return 2;
    }
    /* as on the board: the block of the precision's image */
    static uint64_t block[HDPG_PENDULUM_LEARN_BYTES / 8];
    static uint64_t block16[HDPG_PENDULUM_LEARN_BYTES_INT16 / 8];
    FILE *out = NULL;
    if (out_path && !(out = fopen(out_path, "wb"))) {
        fprintf(stderr, "pendulum_learn: cannot write %s\n", out_path);
        return 1;
    }
    const hdpg_write_fn save = out ? write_bytes : NULL;
    const hdpg_status s = int16
        ? hdpg_pendulum_learn(block16, sizeof block16, seed, steps, HDPG_LEARN_Q15, write_line,
                              stdout, save, out)
        : hdpg_pendulum_learn(block, sizeof block, seed, steps, HDPG_LEARN_F32, write_line,
                              stdout, save, out);
    if (out && fclose(out) != 0 && s == HDPG_OK) {
        fprintf(stderr, "pendulum_learn: cannot write %s\n", out_path);
        return 1;
    }
    if (s != HDPG_OK) {
        fprintf(stderr, "pendulum_learn: %s\n", hdpg_status_str(s));
        return 1;
    }
    return fflush(stdout) != 0;
}
