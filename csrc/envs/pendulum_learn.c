/*
 * pendulum_learn.c -- the learning run of pendulum_learn.h: the host's and the
 * board's, the same code.
 */
#include <math.h>
#include <string.h>

#include "pendulum_learn.h"
#include "pendulum.h"

hdpg_loop_config hdpg_pendulum_learn_config(int precision)
{
    /* int16: D = 300, so that the image fits 64 KB of RAM (at D = 500 the block
     * alone is 73 KB); it learns as well (pendulum_learn.h) */
    const int D = precision == HDPG_LEARN_Q15 ? 300 : 500;
    hdpg_loop_config c = hdpg_loop_defaults(HDPG_PENDULUM_OBS, HDPG_PENDULUM_ACT, D);
    c.learn.precision = precision;
    c.learn.gamma = 0.9;
    c.learn.lr = 3e-3;
    c.learn.T_max = 500;
    c.obs_float32 = precision == HDPG_LEARN_Q15; /* gymnasium's float32 observations */
    c.learn.lr_anneal = 0;
    c.learn.reencode = 1;
    c.learn.math = HDPG_MATH_PORTABLE;
    c.bandwidth = 1.0;
    return c;
}

static double uniform(hdpg_rng *rng) { return (double)(hdpg_rng_next(rng) >> 11) * 0x1p-53; }

/* A reset on the next two uniforms, th's first: in statements of their own, as
 * C leaves the order of a call's arguments open (gcc takes them right to left
 * on x86-64, left to right on ARM). */
static void reset(hdpg_pendulum *env, double *obs, hdpg_rng *rng)
{
    const double u_th = uniform(rng);
    const double u_thdot = uniform(rng);
    hdpg_pendulum_reset(env, obs, u_th, u_thdot);
}

/* ---- the line, without stdio --------------------------------------------------- */
static char *put_u64(char *p, uint64_t v)
{
    char digits[20];
    int k = 0;
    do {
        digits[k++] = (char)('0' + v % 10);
        v /= 10;
    } while (v);
    while (k)
        *p++ = digits[--k];
    return p;
}

size_t hdpg_pendulum_learn_line(char *buf, int64_t steps, double mean)
{
    char *p = put_u64(buf, steps < 0 ? 0 : (uint64_t)steps);
    *p++ = ' ';
    uint64_t u;
    memcpy(&u, &mean, sizeof u);
    const uint64_t ex = (u >> 52) & 0x7FF, frac = u & 0x000FFFFFFFFFFFFFULL;
    if (ex == 0x7FF && frac) {
        memcpy(p, "nan", 3);
        p += 3;
    } else {
        if (u >> 63)
            *p++ = '-';
        if (ex >= 1023 + 64) {                    /* |mean| >= 2^64, inf included */
            memcpy(p, "inf", 3);
            p += 3;
        } else if (ex >= 1023 + 52) {             /* an integer below 2^64 */
            p = put_u64(p, (frac | 0x0010000000000000ULL) << (ex - 1075));
            memcpy(p, ".000", 4);
            p += 4;
        } else {
            /* |mean| = M 2^-sh with M < 2^53, sh >= 1: round M 1000 / 2^sh */
            const uint64_t M = ex ? frac | 0x0010000000000000ULL : frac;
            const int sh = ex ? 1075 - (int)ex : 1074;
            const uint64_t x = M * 1000u;         /* < 2^63 */
            uint64_t q = 0;
            if (sh < 64) {
                const uint64_t r = x & ((1ULL << sh) - 1), half = 1ULL << (sh - 1);
                q = x >> sh;
                q += r > half || (r == half && (q & 1));
            }                                     /* else x < 2^63 <= half: 0 */
            p = put_u64(p, q / 1000);
            *p++ = '.';
            *p++ = (char)('0' + q / 100 % 10);
            *p++ = (char)('0' + q / 10 % 10);
            *p++ = (char)('0' + q % 10);
        }
    }
    *p++ = '\n';
    *p = '\0';
    return (size_t)(p - buf);
}

/* ---- the run --------------------------------------------------------------------- */
hdpg_status hdpg_pendulum_learn(void *mem, size_t mem_bytes, uint64_t seed, int64_t steps,
                                int precision, hdpg_line_fn emit, void *ctx,
                                hdpg_write_fn save, void *save_ctx)
{
    if (!mem || !emit)
        return HDPG_ERR_NULL;
    const hdpg_loop_config cfg = hdpg_pendulum_learn_config(precision);
    const float low[1] = {-HDPG_PENDULUM_MAX_TORQUE}, high[1] = {HDPG_PENDULUM_MAX_TORQUE};
    hdpg_loop lp;
    hdpg_status s = hdpg_loop_init(&lp, &cfg, mem, mem_bytes, seed, low, high, NULL, NULL);
    if (s != HDPG_OK)
        return s;
    hdpg_rng env_rng = {seed ^ 0x50454E44554C554DULL, 0}; /* "PENDULUM" */
    hdpg_pendulum env;
    double obs[HDPG_PENDULUM_OBS], next[HDPG_PENDULUM_OBS];
    double returns[HDPG_PENDULUM_LEARN_WINDOW], episode = 0.0;
    int finished = 0;
    reset(&env, obs, &env_rng);
    while (lp.steps < steps) {
        float action[HDPG_PENDULUM_ACT];
        double reward;
        int terminated, truncated, updated;
        if ((s = hdpg_loop_act(&lp, action, obs)) != HDPG_OK)
            return s;
        hdpg_pendulum_step(&env, next, &reward, &terminated, &truncated, action[0]);
        if ((s = hdpg_loop_observe(&lp, reward, terminated, truncated, next, &updated)) !=
            HDPG_OK)
            return s;
        episode += reward;
        if (terminated || truncated) {
            returns[finished++ % HDPG_PENDULUM_LEARN_WINDOW] = episode;
            episode = 0.0;
            reset(&env, obs, &env_rng);
        } else {
            for (int k = 0; k < HDPG_PENDULUM_OBS; k++)
                obs[k] = next[k];
        }
        if (updated) {
            const int count = finished < HDPG_PENDULUM_LEARN_WINDOW ? finished
                                                                   : HDPG_PENDULUM_LEARN_WINDOW;
            double sum = 0.0;
            for (int i = 0; i < count; i++)
                sum += returns[i];
            char line[HDPG_PENDULUM_LEARN_LINE];
            const size_t len = hdpg_pendulum_learn_line(line, lp.steps,
                                                        count ? sum / count : NAN);
            if (emit(ctx, line, len))
                return HDPG_ERR_VALUE;
        }
    }
    return save ? hdpg_loop_save_model(&lp, save, save_ctx) : HDPG_OK;
}
