/*
 * hdpg_math.h -- exp, log, pow, sin and cos in float64 that give the same
 * bits on every machine (csrc/pmath.c).
 *
 * A platform's libm need not round as another's does: glibc's exp and
 * newlib's (fdlibm's) differ in the last bit now and then, and one such bit in
 * an env's sin or in the learner's exp is enough for a board's learning run to
 * part from the host's. These functions are written in C99 double arithmetic
 * alone (+ - * /, conversions between double and integers, and moving bits
 * through memcpy), so every IEEE-754 binary64 machine computes the same
 * results, provided no multiply-add is contracted into an FMA (-std=c99, or
 * -ffp-contract=off) and double is binary64 without excess precision (SSE2 on
 * x86-64, soft-float or VFP on ARM; not x87). sqrt needs no twin: IEEE-754
 * rounds it correctly everywhere.
 *
 * The algorithms are fdlibm's (Sun Microsystems, 1993; the kernel of newlib's
 * and FreeBSD's libm): the same reductions and polynomial coefficients, so the
 * errors are fdlibm's, below 1 ulp (csrc/test_pmath.c measures them against
 * the host's libm). Domains: sin and cos reduce |x| < 2^19 pi/2 (about 8e5)
 * exactly; beyond it the result is still deterministic but loses accuracy.
 * pow(x, y) is exp(y log x) for x > 0, so its error grows with |y log x|
 * (about 1 + |y log x| ulps: 16 at most for Adam's 0.999^t, t <= 10 000);
 * pow(x, 0) = 1, pow(x, 1) = x exactly; x <= 0: 0, inf or NaN as C's pow.
 *
 * Used by: the C Pendulum (csrc/envs/pendulum.c), the learner's generator of
 * normals (hdpg_rng_normal), and the learner and the firmware loop when
 * hdpg_learn_config.math is HDPG_MATH_PORTABLE. The Python trainer keeps the
 * platform's libm (HDPG_MATH_LIBM), which its reference test holds it to.
 */
#ifndef HDPG_MATH_H
#define HDPG_MATH_H

#ifdef __cplusplus
extern "C" {
#endif

double hdpg_exp(double x);
double hdpg_log(double x);
double hdpg_pow(double x, double y);
double hdpg_sin(double x);
double hdpg_cos(double x);

#ifdef __cplusplus
}
#endif

#endif /* HDPG_MATH_H */
