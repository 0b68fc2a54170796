/*
 * pendulum.c -- Pendulum-v1 (pendulum.h), in gymnasium's order of operations.
 */
#include <math.h>

#include "../hdpg_math.h"

#include "pendulum.h"

#define PI 3.141592653589793
#define TWO_PI 6.283185307179586 /* 2 * np.pi, exactly */
#define DT 0.05
#define MAX_SPEED 8.0

/* ((x + pi) % 2pi) - pi with NumPy's float modulo: the remainder takes the
 * divisor's sign. */
static double angle_normalize(double x)
{
    double r = fmod(x + PI, TWO_PI);
    if (r < 0.0)
        r += TWO_PI;
    return r - PI;
}

static void observe(double *obs, const hdpg_pendulum *env)
{
    obs[0] = (double)(float)hdpg_cos(env->th);
    obs[1] = (double)(float)hdpg_sin(env->th);
    obs[2] = (double)(float)env->thdot;
}

hdpg_status hdpg_pendulum_set_state(hdpg_pendulum *env, double *obs, double th, double thdot)
{
    if (!env || !obs)
        return HDPG_ERR_NULL;
    if (!isfinite(th) || !isfinite(thdot))
        return HDPG_ERR_NONFINITE;
    env->th = th;
    env->thdot = thdot;
    env->steps = 0;
    observe(obs, env);
    return HDPG_OK;
}

hdpg_status hdpg_pendulum_reset(hdpg_pendulum *env, double *obs, double u_th, double u_thdot)
{
    if (!(u_th >= 0.0 && u_th < 1.0 && u_thdot >= 0.0 && u_thdot < 1.0))
        return HDPG_ERR_VALUE;
    /* NumPy's uniform(low, high): low + (high - low) u. */
    return hdpg_pendulum_set_state(env, obs, -PI + TWO_PI * u_th, -1.0 + 2.0 * u_thdot);
}

hdpg_status hdpg_pendulum_step(hdpg_pendulum *env, double *obs, double *reward,
                               int *terminated, int *truncated, float action)
{
    if (!env || !obs || !reward || !terminated || !truncated)
        return HDPG_ERR_NULL;
    if (isnan(action))
        return HDPG_ERR_NONFINITE;
    const float u = action < -HDPG_PENDULUM_MAX_TORQUE ? -HDPG_PENDULUM_MAX_TORQUE
                  : action > HDPG_PENDULUM_MAX_TORQUE ? HDPG_PENDULUM_MAX_TORQUE : action;
    const double th = env->th, thdot = env->thdot;
    const double a = angle_normalize(th);
    const float torque_cost = 0.001f * (u * u); /* float32, as NumPy computes it */
    *reward = -(a * a + 0.1 * (thdot * thdot) + (double)torque_cost);
    double newthdot = thdot + (15.0 * hdpg_sin(th) + (double)(3.0f * u)) * DT;
    newthdot = newthdot < -MAX_SPEED ? -MAX_SPEED : newthdot > MAX_SPEED ? MAX_SPEED : newthdot;
    env->th = th + newthdot * DT;
    env->thdot = newthdot;
    env->steps++;
    *terminated = 0;
    *truncated = env->steps >= HDPG_PENDULUM_MAX_STEPS;
    observe(obs, env);
    return HDPG_OK;
}
