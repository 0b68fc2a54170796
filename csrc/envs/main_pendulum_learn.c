/*
 * main_pendulum_learn.c -- HDPG learns Pendulum-v1 from scratch, in C alone:
 * the firmware loop (hdpg_loop.h) on the C Pendulum (pendulum.h).
 *
 *   pendulum_learn [SEED [STEPS]]      (defaults 0 and 150000)
 *
 * prints one line per update on stdout and nothing else: the env steps so
 * far, then the mean return of the last 20 finished episodes ("nan" before
 * the first ends). Hyperparameters: hdpg/config.py's defaults but for those of
 * issue 21's hint (D = 500, gamma 0.9, lr 3e-3, 1000 steps per update,
 * bandwidth 1, no rate annealing). The env's resets draw from their own
 * hdpg_rng, keyed by the seed; the loop's generators come from the seed too,
 * so a seed gives the same lines on every run.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "../hdpg_loop.h"
#include "pendulum.h"

#define WINDOW 20 /* episodes in the printed mean */

static double uniform(hdpg_rng *rng) { return (double)(hdpg_rng_next(rng) >> 11) * 0x1p-53; }

static hdpg_loop_config pendulum_config(void)
{
    hdpg_loop_config c = hdpg_loop_defaults(HDPG_PENDULUM_OBS, HDPG_PENDULUM_ACT, 500);
    c.learn.gamma = 0.9;
    c.learn.lr = 3e-3;
    c.learn.T_max = 1000;
    c.learn.lr_anneal = 0;
    c.bandwidth = 1.0;
    return c;
}

static int fail(const char *what, hdpg_status s)
{
    fprintf(stderr, "pendulum_learn: %s: %s\n", what, hdpg_status_str(s));
    return 1;
}

int main(int argc, char **argv)
{
    const unsigned long long seed = argc > 1 ? strtoull(argv[1], NULL, 10) : 0;
    const long long steps = argc > 2 ? strtoll(argv[2], NULL, 10) : 150000;
    if (argc > 3 || steps < 0) {
        fprintf(stderr, "usage: pendulum_learn [SEED [STEPS]]\n");
        return 2;
    }
    const hdpg_loop_config cfg = pendulum_config();
    const size_t bytes = hdpg_loop_bytes(&cfg);
    void *mem = malloc(bytes); /* the host's one allocation; a board uses a static block */
    if (!mem) {
        fprintf(stderr, "pendulum_learn: out of memory (%zu bytes)\n", bytes);
        return 1;
    }
    const float low[1] = {-HDPG_PENDULUM_MAX_TORQUE}, high[1] = {HDPG_PENDULUM_MAX_TORQUE};
    hdpg_loop lp;
    hdpg_status s = hdpg_loop_init(&lp, &cfg, mem, bytes, seed, low, high, NULL, NULL);
    if (s != HDPG_OK)
        return fail("init", s);

    hdpg_rng env_rng = {seed ^ 0x50454E44554C554DULL, 0}; /* "PENDULUM" */
    hdpg_pendulum env;
    double obs[HDPG_PENDULUM_OBS], next[HDPG_PENDULUM_OBS];
    double returns[WINDOW], episode = 0.0;
    int finished = 0;
    hdpg_pendulum_reset(&env, obs, uniform(&env_rng), uniform(&env_rng));
    while (lp.steps < steps) {
        float action[HDPG_PENDULUM_ACT];
        double reward;
        int terminated, truncated, updated;
        if ((s = hdpg_loop_act(&lp, action, obs)) != HDPG_OK)
            return fail("act", s);
        hdpg_pendulum_step(&env, next, &reward, &terminated, &truncated, action[0]);
        s = hdpg_loop_observe(&lp, reward, terminated, truncated, next, &updated);
        if (s != HDPG_OK)
            return fail("observe", s);
        episode += reward;
        if (terminated || truncated) {
            returns[finished++ % WINDOW] = episode;
            episode = 0.0;
            hdpg_pendulum_reset(&env, obs, uniform(&env_rng), uniform(&env_rng));
        } else {
            for (int k = 0; k < HDPG_PENDULUM_OBS; k++)
                obs[k] = next[k];
        }
        if (updated) {
            const int count = finished < WINDOW ? finished : WINDOW;
            double sum = 0.0;
            for (int i = 0; i < count; i++)
                sum += returns[i];
            printf("%lld %.3f\n", (long long)lp.steps, count ? sum / count : NAN);
        }
    }
    free(mem);
    return 0;
}
