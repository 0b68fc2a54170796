/*
 * pendulum_learn.h -- the learning run that `make pendulum-learn` (the host,
 * envs/main_pendulum_learn.c) and `make m4-learn` (a Cortex-M4 under QEMU,
 * embed/main_m4_learn.c) both run: HDPG learns the C Pendulum-v1 from scratch
 * with the firmware loop (hdpg_loop.h). One config, one loop, one line format,
 * so that the two print the same lines, bit for bit.
 *
 * The config is the board's: D = 500, float32, 500 steps per update, the batch
 * kept as observations and re-encoded by the update (learn.reencode), the
 * portable exp / log / pow (learn.math); otherwise hdpg/config.py's defaults but
 * for issue 21's Pendulum hint (gamma 0.9, lr 3e-3, bandwidth 1, no rate
 * annealing). Its block is 93 311 bytes (hdpg_loop_bytes; 2.1 MB with the
 * encodings kept).
 *
 * One line per update: the env steps so far, a space, the mean return of the
 * last 20 finished episodes with 3 decimals ("nan" before the first ends), and
 * a newline -- what printf("%lld %.3f\n") prints, formatted here without stdio
 * (a bare-metal image has no heap for its buffers).
 */
#ifndef HDPG_PENDULUM_LEARN_H
#define HDPG_PENDULUM_LEARN_H

#include <stddef.h>
#include <stdint.h>

#include "../hdpg_loop.h"

#ifdef __cplusplus
extern "C" {
#endif

#define HDPG_PENDULUM_LEARN_WINDOW 20 /* episodes in the printed mean */
#define HDPG_PENDULUM_LEARN_LINE 48   /* bytes a line needs, its NUL included */
/* The block both programs give the loop, static: hdpg_loop_bytes of the config
 * is 93 311 bytes (hdpg_loop_init refuses a smaller block: HDPG_ERR_SIZE). The int16
 * config (precision Q15, D = 300, float32 observations kept) needs 57 535. */
#define HDPG_PENDULUM_LEARN_BYTES (96 * 1024)
/* The int16 config's block. */
#define HDPG_PENDULUM_LEARN_BYTES_INT16 57600

/* The config in float32 (HDPG_LEARN_F32) or int16 (HDPG_LEARN_Q15). */
hdpg_loop_config hdpg_pendulum_learn_config(int precision);

/* Writes one line (len bytes, no NUL); nonzero stops the run. */
typedef int (*hdpg_line_fn)(void *ctx, const char *line, size_t len);

/* Learns for `steps` env steps from `seed` in `mem` (mem_bytes >=
 * hdpg_loop_bytes(&cfg)), calling emit once per update. The env's resets
 * draw from their own generator keyed by the seed. HDPG_ERR_VALUE when emit
 * stops the run. save (may be NULL): the learned policy's model blob
 * (hdpg_loop_save_model) goes to it after the last step. */
hdpg_status hdpg_pendulum_learn(void *mem, size_t mem_bytes, uint64_t seed, int64_t steps,
                                int precision, hdpg_line_fn emit, void *ctx,
                                hdpg_write_fn save, void *save_ctx);

/* "<steps> <mean>\n" into buf (HDPG_PENDULUM_LEARN_LINE bytes) as glibc's
 * printf("%lld %.3f\n") writes it: the mean's exact binary value rounded to
 * nearest, ties to even, in integer arithmetic; "nan" for any NaN and "inf" for
 * |mean| >= 2^64 (where printf would print "-nan" or all the digits). steps >= 0.
 * Returns the length. */
size_t hdpg_pendulum_learn_line(char *buf, int64_t steps, double mean);

#ifdef __cplusplus
}
#endif

#endif /* HDPG_PENDULUM_LEARN_H */
