/*
 * main_m4_learn.c -- the Cortex-M4 image of `make m4-learn`: HDPG learns the
 * C Pendulum-v1 from scratch on the bare-metal part (under qemu-system-arm's
 * netduinoplus2), the run of envs/pendulum_learn.h, the same code as the host's
 * `make pendulum-learn`, so the same lines.
 *
 * No OS, no heap, no stdio: the loop's block is a static array, SEED and STEPS
 * are compiled in (-DSEED=.. -DSTEPS=..: a board has no command line), and each
 * line goes to the host's standard output by ARM semihosting calls made here
 * (SYS_OPEN of ":tt", SYS_WRITE, SYS_EXIT), which QEMU serves with
 * -semihosting-config enable=on,target=native. The image exits with status 0
 * after the last step, 1 after printing an error on standard error.
 *
 * The learned policy leaves the board: when QEMU's command line has a word
 * after the image's name (`make m4-learn OUT=FILE`: -append FILE, read with
 * SYS_GET_CMDLINE), the image writes the model blob (hdpg_loop_save_model, the
 * bytes `make pendulum-learn OUT=FILE` writes on the host) to that host file
 * through SYS_OPEN "wb" and SYS_WRITE, streamed: no buffer for it in RAM.
 *
 * Each line is written by hdpg_m4_learn_emit: an instruction trace
 * (bench/bench_embedded.py) counts the instructions between two of its calls,
 * one batch of env steps and its update.
 */
#include <stdint.h>

#include "../envs/pendulum_learn.h"
#include "m4_startup.h"

#ifndef SEED
#define SEED 0
#endif
#ifndef STEPS
#define STEPS 150000
#endif

#define SYS_OPEN 0x01
#define SYS_CLOSE 0x02
#define SYS_WRITE 0x05
#define SYS_GET_CMDLINE 0x15
#define SYS_EXIT 0x18
#define ADP_STOPPED_APPLICATION_EXIT 0x20026
#define ADP_STOPPED_RUN_TIME_ERROR 0x20023

#ifdef HDPG_LEARN_INT16 /* make m4-learn PRECISION=int16 */
#define PRECISION HDPG_LEARN_Q15
static uint64_t block[HDPG_PENDULUM_LEARN_BYTES_INT16 / 8];
#else
#define PRECISION HDPG_LEARN_F32
static uint64_t block[HDPG_PENDULUM_LEARN_BYTES / 8];
#endif

static int semihost(int op, const void *arg)
{
    register int r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

/* A handle of the host's standard output (mode 4, "w") or error (8, "a"). */
static int open_tt(int mode)
{
    const uint32_t args[3] = {(uint32_t)(uintptr_t)":tt", (uint32_t)mode, 3};
    return semihost(SYS_OPEN, args);
}

/* A host file opened "wb" (mode 5), or -1. */
static int open_wb(const char *path)
{
    size_t len = 0;
    while (path[len])
        len++;
    const uint32_t args[3] = {(uint32_t)(uintptr_t)path, 5, (uint32_t)len};
    return semihost(SYS_OPEN, args);
}

static int write_all(int handle, const char *buf, size_t len)
{
    const uint32_t args[3] = {(uint32_t)handle, (uint32_t)(uintptr_t)buf, (uint32_t)len};
    return semihost(SYS_WRITE, args) != 0; /* the bytes not written */
}

static __attribute__((noreturn)) void exit_with(int failed)
{
    semihost(SYS_EXIT, (const void *)(uintptr_t)(failed ? ADP_STOPPED_RUN_TIME_ERROR
                                                        : ADP_STOPPED_APPLICATION_EXIT));
    for (;;) {}
}

/* One line per update (the trace's marker: noinline). */
__attribute__((noinline)) int hdpg_m4_learn_emit(void *ctx, const char *line, size_t len)
{
    return write_all(*(const int *)ctx, line, len);
}

static int write_model(void *ctx, const void *data, size_t len)
{
    return write_all(*(const int *)ctx, data, len);
}

/* The word after the image's name on QEMU's command line ("" when none). */
static char cmdline[256];
static const char *out_path(void)
{
    uint32_t args[2] = {(uint32_t)(uintptr_t)cmdline, sizeof cmdline - 1};
    if (semihost(SYS_GET_CMDLINE, args) != 0)
        return "";
    cmdline[args[1] < sizeof cmdline ? args[1] : sizeof cmdline - 1] = 0;
    char *p = cmdline;
    while (*p && *p != ' ')
        p++;
    while (*p == ' ')
        p++;
    char *end = p;
    while (*end && *end != ' ')
        end++;
    *end = 0;
    return p;
}

int main(void)
{
    int out = open_tt(4);
    const char *path = out_path();
    int model = -1;
    if (path[0] && (model = open_wb(path)) == -1) {
        const int err = open_tt(8);
        write_all(err, "hdpg_m4_learn: cannot open the model's file\n", 44);
        return 1;
    }
    const hdpg_status s = hdpg_pendulum_learn(block, sizeof block, SEED, STEPS, PRECISION,
                                              hdpg_m4_learn_emit, &out,
                                              model != -1 ? write_model : NULL, &model);
    if (model != -1)
        semihost(SYS_CLOSE, &(uint32_t){(uint32_t)model});
    if (s != HDPG_OK) {
        const char *msg = hdpg_status_str(s);
        size_t len = 0;
        while (msg[len])
            len++;
        const int err = open_tt(8);
        write_all(err, "hdpg_m4_learn: ", 15);
        write_all(err, msg, len);
        write_all(err, "\n", 1);
        return 1;
    }
    return 0;
}

/* ---- startup (m4_startup.h), then main */
void Reset_Handler(void)
{
    hdpg_m4_startup();
    exit_with(main());
}
