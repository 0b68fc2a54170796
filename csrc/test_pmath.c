/*
 * test_pmath.c -- hdpg_math.h's exp, log, pow, sin, cos against this
 * platform's libm: within 1 ulp of it over the ranges the learner, the noise
 * and the Pendulum use (and wider), exact where C's functions are (exp(0),
 * log(1), pow(x, 1), ...), and the special values. (That they give the same
 * bits on every machine is shown where it matters: `make m4-learn` prints
 * `make pendulum-learn`'s lines, tests/test_m4_learn.py.)
 */
#include <string.h>

#include "hdpg_math.h"
#include "test_util.h"

/* Distance in ulps between two finite doubles of the same sign. */
static int64_t ulps(double a, double b)
{
    int64_t x, y;
    memcpy(&x, &a, sizeof x);
    memcpy(&y, &b, sizeof y);
    x = x < 0 ? INT64_MIN - x : x;
    y = y < 0 ? INT64_MIN - y : y;
    return x > y ? x - y : y - x;
}

typedef double (*fn1)(double);

static void within_1ulp(const char *name, fn1 ours, fn1 theirs, double lo, double hi, int log_scale)
{
    int64_t worst = 0;
    double at = 0.0;
    for (int i = 0; i < 200000; i++) {
        const double u = uniform();
        const double x = log_scale ? exp(lo + (hi - lo) * u) : lo + (hi - lo) * u;
        const int64_t d = ulps(ours(x), theirs(x));
        if (d > worst) {
            worst = d;
            at = x;
        }
    }
    EXPECT(worst <= 1, "%s on [%g, %g]: %lld ulps at %.17g", name, lo, hi, (long long)worst, at);
}

static double pow_beta2(double t) { return hdpg_pow(0.999, t); }
static double libm_beta2(double t) { return pow(0.999, t); }
static double pow_half(double t) { return hdpg_pow(0.5, t); }
static double libm_half(double t) { return pow(0.5, t); }

int main(void)
{
    within_1ulp("exp", hdpg_exp, exp, -30.0, 30.0, 0);
    within_1ulp("exp", hdpg_exp, exp, -745.0, 709.0, 0);
    within_1ulp("exp", hdpg_exp, exp, -1e-6, 1e-6, 0);
    within_1ulp("log", hdpg_log, log, -700.0, 700.0, 1);
    within_1ulp("log", hdpg_log, log, 0.5, 2.0, 0);
    within_1ulp("log", hdpg_log, log, 1.0 - 1e-6, 1.0 + 1e-6, 0);
    within_1ulp("sin", hdpg_sin, sin, -7.0, 7.0, 0);
    within_1ulp("cos", hdpg_cos, cos, -7.0, 7.0, 0);
    within_1ulp("sin", hdpg_sin, sin, -300.0, 300.0, 0);   /* a spinning pendulum's angle */
    within_1ulp("cos", hdpg_cos, cos, -300.0, 300.0, 0);
    within_1ulp("sin", hdpg_sin, sin, -1e5, 1e5, 0);
    within_1ulp("cos", hdpg_cos, cos, -1e5, 1e5, 0);
    within_1ulp("sin", hdpg_sin, sin, -1e-9, 1e-9, 0);
    /* pow = exp(y log x): the error grows with |y log x| (Adam's 0.999^t, t <= 10000:
     * |y log x| <= 10, <= 16 ulps) */
    int64_t worst = 0;
    for (int i = 0; i < 100000; i++) {
        const double t = floor(1.0 + 10000.0 * uniform());
        const int64_t d = ulps(pow_beta2(t), libm_beta2(t));
        worst = d > worst ? d : worst;
        const double h = 3.0 * uniform();
        const int64_t e = ulps(pow_half(h), libm_half(h));
        worst = e > worst ? e : worst;
    }
    EXPECT(worst <= 16, "pow: %lld ulps", (long long)worst);
    /* exact values and special cases */
    EXPECT(hdpg_exp(0.0) == 1.0 && hdpg_log(1.0) == 0.0 && hdpg_sin(0.0) == 0.0 &&
           hdpg_cos(0.0) == 1.0, "exp(0), log(1), sin(0), cos(0)");
    EXPECT(hdpg_pow(0.37, 1.0) == 0.37 && hdpg_pow(0.37, 0.0) == 1.0 &&
           hdpg_pow(1.0, 1e300) == 1.0, "pow(x, 1), pow(x, 0), pow(1, y)");
    EXPECT(isinf(hdpg_exp(710.0)) && hdpg_exp(-746.0) == 0.0, "exp's overflow and underflow");
    EXPECT(hdpg_exp(-740.0) > 0.0 && ulps(hdpg_exp(-740.0), exp(-740.0)) <= 1, "exp subnormal");
    EXPECT(isnan(hdpg_exp(NAN)) && isnan(hdpg_log(-1.0)) && isinf(hdpg_log(0.0)) &&
           hdpg_log(0.0) < 0 && isinf(hdpg_log(INFINITY)), "exp, log: NaN, -1, 0, inf");
    EXPECT(ulps(hdpg_log(4.9e-324), log(4.9e-324)) <= 1, "log of a subnormal");
    EXPECT(isnan(hdpg_sin(INFINITY)) && isnan(hdpg_cos(NAN)), "sin(inf), cos(NaN)");
    EXPECT(hdpg_pow(-2.0, 3.0) < 0 && ulps(hdpg_pow(-2.0, 3.0), -8.0) <= 2 &&
           hdpg_pow(-2.0, 2.0) > 0 && isnan(hdpg_pow(-2.0, 0.5)), "pow of x < 0");
    EXPECT(hdpg_pow(0.0, 2.0) == 0.0 && isinf(hdpg_pow(0.0, -1.0)), "pow of 0");
    if (failures) {
        printf("test_pmath: %d of %d checks failed\n", failures, checks);
        return 1;
    }
    printf("test_pmath: all passed (%d checks)\n", checks);
    return 0;
}
