/*
 * pendulum.h -- gymnasium's Pendulum-v1 in C, step for step (gymnasium 1.x,
 * envs/classic_control/pendulum.py, with its TimeLimit of 200 steps): for a
 * float32 action it gives the state, reward and float32 observation that
 * gymnasium gives, to the rounding of sin and cos.
 *
 *   u = clip(action, -2, 2)                        (float32, as the Box's dtype)
 *   reward = -(angle_normalize(th)^2 + 0.1 thdot^2 + 0.001f u^2)
 *   thdot' = clip(thdot + (15 sin th + 3u) dt, -8, 8),  th' = th + thdot' dt
 *   obs = (float)(cos th, sin th, thdot)           (3 values)
 * with g = 10, m = l = 1, dt = 0.05. As in NumPy (float32 arrays meeting
 * Python floats stay float32), 0.001 u^2 and 3u are float32 products; the rest
 * is float64. Never terminates; truncated after 200 steps.
 *
 * One deliberate difference: u^2 is u*u (exact IEEE arithmetic, the same bits
 * on every machine) where NumPy's float32 scalar power calls powf, which is one
 * float32 ulp off in about 0.1% of steps: the reward then differs by 2^-33
 * (1.2e-10). Everything else follows gymnasium to the rounding of sin and cos.
 *
 * No state outside the struct, no allocation, no OS: hdpg_math.h's sin and cos
 * (csrc/pmath.c: the same bits on every machine, where glibc's and newlib's
 * differ in a last bit now and then) and libm's fmod (exact everywhere).
 * Randomness comes from the caller: a reset takes two uniforms in [0, 1).
 */
#ifndef HDPG_PENDULUM_H
#define HDPG_PENDULUM_H

#include "../hdpg.h"

#ifdef __cplusplus
extern "C" {
#endif

#define HDPG_PENDULUM_OBS 3
#define HDPG_PENDULUM_ACT 1
#define HDPG_PENDULUM_MAX_STEPS 200
#define HDPG_PENDULUM_MAX_TORQUE 2.0f

typedef struct {
    double th, thdot;   /* angle (0 upright) and angular velocity */
    int steps;          /* steps since the last reset (TimeLimit's count) */
} hdpg_pendulum;

/* gymnasium's reset: th uniform in [-pi, pi), thdot in [-1, 1), from the
 * caller's uniforms u_th, u_thdot in [0, 1). obs (3) is written. */
hdpg_status hdpg_pendulum_reset(hdpg_pendulum *env, double *obs, double u_th, double u_thdot);

/* Set the state as it is (a test feeds gymnasium's reset state); the step count
 * restarts at 0. obs (3) is written. */
hdpg_status hdpg_pendulum_set_state(hdpg_pendulum *env, double *obs, double th, double thdot);

/* One step: obs (3) after it, the reward, terminated (always 0) and truncated
 * (1 at the 200th step since the reset). HDPG_ERR_NONFINITE for a NaN action. */
hdpg_status hdpg_pendulum_step(hdpg_pendulum *env, double *obs, double *reward,
                               int *terminated, int *truncated, float action);

#ifdef __cplusplus
}
#endif

#endif /* HDPG_PENDULUM_H */
