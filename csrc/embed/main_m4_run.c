/*
 * main_m4_run.c -- the Cortex-M4 image that `make m4-run` runs under
 * qemu-system-arm: hdpg_run's loop on the bare-metal part.
 *
 * The model is linked in as the const array of `hdpg export --format c`
 * (MODEL_C), in flash, as in main_m4.c. Standard input and output are the
 * host's, through ARM semihosting (newlib's rdimon): one observation per
 * line in, one action line out, in hdpg_run's format ("%.9g" values
 * separated by spaces; blank lines skipped), so its output can be compared
 * with `hdpg predict --precision int16` line by line. Errors go to stderr
 * and the image exits with status 1 (a bad line stops the run, as in
 * hdpg_run).
 *
 * Each act runs between two calls, hdpg_m4_act_begin and hdpg_m4_act_end:
 * an instruction trace (qemu -d exec with one instruction per block, see
 * bench/bench_embedded.py) counts the instructions between them.
 */
#include <ctype.h>
#include <errno.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "hdpg_model.h"
#include "m4_startup.h"

#define LINE_MAX_CHARS 4096

extern const uint64_t hdpg_model_data[];
extern const size_t hdpg_model_data_size;
extern void initialise_monitor_handles(void);

static hdpg_model model;
static uint64_t work[HDPG_MODEL_WORK_WORDS_Q15(OBS_DIM, ACT_DIM)];
static char line[LINE_MAX_CHARS];

/* The markers of one act in an instruction trace. */
__attribute__((noinline)) void hdpg_m4_act_begin(void) { __asm__ volatile("" ::: "memory"); }
__attribute__((noinline)) void hdpg_m4_act_end(void) { __asm__ volatile("" ::: "memory"); }

/* The numbers of `text` into obs; their count (-1 after printing an error). */
static int parse(const char *text, double *obs, long lineno)
{
    int k = 0;
    const char *p = text;
    for (;;) {
        while (isspace((unsigned char)*p))
            p++;
        if (*p == '\0')
            return k;
        char *end;
        errno = 0;
        const double v = strtod(p, &end);
        /* hexadecimal forms ("0x10") are strtod's, not a number here (hdpg predict) */
        if (end == p || !(*end == '\0' || isspace((unsigned char)*end)) ||
            memchr(p, 'x', (size_t)(end - p)) || memchr(p, 'X', (size_t)(end - p))) {
            int len = 0;
            while (p[len] && !isspace((unsigned char)p[len]))
                len++;
            fprintf(stderr, "hdpg_m4: line %ld: '%.*s' is not a number\n", lineno, len, p);
            return -1;
        }
        if (k < OBS_DIM)
            obs[k] = v;
        k++;
        p = end;
    }
}

int main(void)
{
    initialise_monitor_handles();
    hdpg_status st = hdpg_model_load(&model, hdpg_model_data, hdpg_model_data_size);
    if (st != HDPG_OK) {
        fprintf(stderr, "hdpg_m4: model: %s\n", hdpg_status_str(st));
        return 1;
    }
    if (model.n != OBS_DIM || model.m != ACT_DIM) {
        fprintf(stderr, "hdpg_m4: the model has n=%d, m=%d; this image was built for "
                        "OBS_DIM=%d, ACT_DIM=%d\n", model.n, model.m, OBS_DIM, ACT_DIM);
        return 1;
    }
    double obs[OBS_DIM], action[ACT_DIM];
    for (long lineno = 1; fgets(line, sizeof line, stdin); lineno++) {
        const size_t len = strlen(line);
        if (len == sizeof line - 1 && line[len - 1] != '\n') {
            fprintf(stderr, "hdpg_m4: line %ld is longer than %d characters\n", lineno,
                    LINE_MAX_CHARS - 2);
            return 1;
        }
        const int k = parse(line, obs, lineno);
        if (k < 0)
            return 1;
        if (k == 0)
            continue;   /* blank line */
        if (k != OBS_DIM) {
            fprintf(stderr, "hdpg_m4: line %ld: %d values; the model expects observations "
                            "of %d\n", lineno, k, OBS_DIM);
            return 1;
        }
        hdpg_m4_act_begin();
        st = hdpg_model_act(action, NULL, work, sizeof work, &model, obs);
        hdpg_m4_act_end();
        if (st != HDPG_OK) {
            fprintf(stderr, "hdpg_m4: line %ld: %s\n", lineno,
                    st == HDPG_ERR_NONFINITE ? "observation holds NaN or inf"
                                             : hdpg_status_str(st));
            return 1;
        }
        for (int j = 0; j < ACT_DIM; j++)
            printf(j ? " %.9g" : "%.9g", action[j]);
        putchar('\n');
    }
    fflush(stdout);
    return 0;
}

/* ---- startup (m4_startup.h), then main */
void Reset_Handler(void)
{
    hdpg_m4_startup();
    exit(main());   /* semihosting: the emulator exits with main's status */
}
