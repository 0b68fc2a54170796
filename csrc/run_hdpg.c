/*
 * run_hdpg.c -- the example runner: hdpg_run MODEL.bin
 *
 * Reads raw observations on stdin, one per line (whitespace-separated
 * numbers; blank lines skipped), and prints the deterministic action of the
 * exported model for each, one line of space-separated %.9g values, flushed
 * per line: the same lines as `hdpg predict MODEL.npz --precision P` for a
 * model exported with `hdpg export --precision P` (int16: bit-identical).
 * Errors go to stderr with exit status 1 (a bad line stops the run, as in
 * `hdpg predict`), a usage error exits 2.
 *
 * This is a hosted program (stdio, malloc); the library calls it makes
 * (hdpg_model_blob_size, hdpg_model_load, hdpg_model_work_bytes,
 * hdpg_model_act) allocate nothing and are what firmware calls.
 */
#include <ctype.h>
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "hdpg_model.h"

/* The whole file in a malloc'd buffer (malloc's alignment covers 8 bytes). */
static void *read_file(const char *path, size_t *size)
{
    FILE *f = fopen(path, "rb");
    if (!f)
        return NULL;
    size_t cap = 1 << 16, len = 0;
    unsigned char *buf = malloc(cap);
    while (buf) {
        len += fread(buf + len, 1, cap - len, f);
        if (len < cap)
            break;
        unsigned char *nb = realloc(buf, cap * 2);
        if (!nb) {
            free(buf);
            buf = NULL;
            break;
        }
        buf = nb;
        cap *= 2;
    }
    if (buf && ferror(f)) {
        free(buf);
        buf = NULL;
    }
    fclose(f);
    *size = len;
    return buf;
}

/* One line of any length into *line (grown with realloc); 0 at EOF. */
static int read_line(char **line, size_t *cap)
{
    size_t len = 0;
    if (*line == NULL) {
        *cap = 256;
        if (!(*line = malloc(*cap)))
            return -1;
    }
    for (;;) {
        if (!fgets(*line + len, (int)(*cap - len), stdin))
            return len > 0;
        len += strlen(*line + len);
        if (len > 0 && (*line)[len - 1] == '\n')
            return 1;
        if (len + 1 < *cap)   /* EOF without a newline */
            return 1;
        char *nl = realloc(*line, *cap * 2);
        if (!nl)
            return -1;
        *line = nl;
        *cap *= 2;
    }
}

int main(int argc, char **argv)
{
    if (argc != 2 || argv[1][0] == '-') {
        fprintf(stderr, "usage: hdpg_run MODEL.bin < observations > actions\n"
                        "  MODEL.bin from `hdpg export MODEL.npz --format bin -o MODEL.bin`\n");
        return 2;
    }
    size_t size = 0;
    void *blob = read_file(argv[1], &size);
    if (!blob) {
        fprintf(stderr, "hdpg_run: cannot read %s: %s\n", argv[1],
                errno ? strerror(errno) : "error");
        return 1;
    }
    hdpg_model model;
    hdpg_status st = hdpg_model_load(&model, blob, size);
    if (st != HDPG_OK) {
        fprintf(stderr, "hdpg_run: %s: %s\n", argv[1], hdpg_status_str(st));
        free(blob);
        return 1;
    }
    const int n = model.n, m = model.m;
    const size_t work_bytes = hdpg_model_work_bytes(&model);
    void *work = malloc(work_bytes);
    double *obs = malloc(sizeof(double) * (size_t)n);
    double *action = malloc(sizeof(double) * (size_t)m);
    char *line = NULL;
    size_t cap = 0;
    int rc = 0;
    if (!work || !obs || !action) {
        fputs("hdpg_run: out of memory\n", stderr);
        rc = 1;
        goto done;
    }
    for (long lineno = 1;; lineno++) {
        const int got = read_line(&line, &cap);
        if (got < 0) {
            fprintf(stderr, "hdpg_run: out of memory (line %ld)\n", lineno);
            rc = 1;
            break;
        }
        if (got == 0)
            break;
        int k = 0;
        char *p = line;
        for (;;) {
            while (isspace((unsigned char)*p))
                p++;
            if (*p == '\0')
                break;
            char *end;
            errno = 0;
            const double v = strtod(p, &end);
            /* hexadecimal forms ("0x10") are strtod's, not a number here (hdpg predict) */
        if (end == p || !(*end == '\0' || isspace((unsigned char)*end)) ||
            memchr(p, 'x', (size_t)(end - p)) || memchr(p, 'X', (size_t)(end - p))) {
                char *tok_end = p;
                while (*tok_end && !isspace((unsigned char)*tok_end))
                    tok_end++;
                *tok_end = '\0';
                fprintf(stderr, "hdpg_run: line %ld: '%s' is not a number\n", lineno, p);
                rc = 1;
                goto done;
            }
            if (k < n)
                obs[k] = v;
            k++;
            p = end;
        }
        if (k == 0)
            continue;   /* blank line */
        if (k != n) {
            fprintf(stderr, "hdpg_run: line %ld: %d values; the model expects observations "
                            "of %d\n", lineno, k, n);
            rc = 1;
            break;
        }
        st = hdpg_model_act(action, NULL, work, work_bytes, &model, obs);
        if (st == HDPG_ERR_NONFINITE) {
            fprintf(stderr, "hdpg_run: line %ld: observation holds NaN or inf\n", lineno);
            rc = 1;
            break;
        }
        if (st != HDPG_OK) {
            fprintf(stderr, "hdpg_run: line %ld: %s\n", lineno, hdpg_status_str(st));
            rc = 1;
            break;
        }
        for (int j = 0; j < m; j++)
            printf(j ? " %.9g" : "%.9g", action[j]);
        putchar('\n');
        fflush(stdout);
    }
done:
    free(line);
    free(action);
    free(obs);
    free(work);
    free(blob);
    return rc;
}
