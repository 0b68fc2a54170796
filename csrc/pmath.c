/*
 * pmath.c -- exp, log, pow, sin, cos with the same bits on every machine
 * (hdpg_math.h). The reductions and coefficients are fdlibm's:
 *
 * ====================================================
 * Copyright (C) 1993 by Sun Microsystems, Inc. All rights reserved.
 *
 * Developed at SunSoft, a Sun Microsystems, Inc. business.
 * Permission to use, copy, modify, and distribute this
 * software is freely granted, provided that this notice
 * is preserved.
 * ====================================================
 *
 * written again here in plain C99 double arithmetic (no libm call, no word
 * access through unions: bits move through memcpy), so that the results do
 * not depend on the platform's libm.
 */
#include <stdint.h>
#include <string.h>

#include "hdpg_math.h"

static uint64_t bits_of(double x)
{
    uint64_t u;
    memcpy(&u, &x, sizeof u);
    return u;
}

static double double_of(uint64_t u)
{
    double x;
    memcpy(&x, &u, sizeof x);
    return x;
}

/* 2^k, exactly, for k in [-1022, 1023]. */
static double pow2i(int k) { return double_of((uint64_t)(k + 1023) << 52); }

static double inf_(void) { return double_of(0x7FF0000000000000ULL); }
static double nan_(void) { return double_of(0x7FF8000000000000ULL); }

/* Nearest integer of x (ties away from zero), |x| < 2^31. */
static int nearest(double x) { return (int)(x >= 0.0 ? x + 0.5 : x - 0.5); }

/* ---- exp: x = k ln2 + r, |r| <= ln2 / 2; exp(r) by fdlibm's rational form ---- */
#define LN2_HI 0x1.62e42fee00000p-1   /* ln 2's first 32 bits: k LN2_HI is exact */
#define LN2_LO 0x1.a39ef35793c76p-33
#define INV_LN2 0x1.71547652b82fep+0
#define EXP_HI 0x1.62e42fefa39efp+9   /* 709.78...: above, exp overflows */
#define EXP_LO (-0x1.74910d52d3051p+9) /* -745.13...: below, exp is 0 */

double hdpg_exp(double x)
{
    static const double P1 = 0x1.555555555553ep-3, P2 = -0x1.6c16c16bebd93p-9,
                        P3 = 0x1.1566aaf25de2cp-14, P4 = -0x1.bbd41c5d26bf1p-20,
                        P5 = 0x1.6376972bea4d0p-25;
    if (x != x)
        return x;
    if (x > EXP_HI)
        return inf_();
    if (x < EXP_LO)
        return 0.0;
    const int k = nearest(x * INV_LN2);
    const double hi = x - k * LN2_HI, lo = k * LN2_LO;
    const double r = hi - lo;
    const double t = r * r;
    const double c = r - t * (P1 + t * (P2 + t * (P3 + t * (P4 + t * P5))));
    const double y = 1.0 - ((lo - (r * c) / (2.0 - c)) - hi);
    if (k > 1023)
        return y * 2.0 * pow2i(1023);
    if (k < -1021)
        return y * pow2i(k + 1000) * pow2i(-1000);
    return y * pow2i(k);
}

/* ---- log: x = 2^k (1 + f), sqrt(2)/2 <= 1 + f < sqrt(2); log(1 + f) by
 * s = f / (2 + f) and fdlibm's polynomial in s^2 ---- */
double hdpg_log(double x)
{
    static const double Lg1 = 0x1.5555555555593p-1, Lg2 = 0x1.999999997fa04p-2,
                        Lg3 = 0x1.2492494229359p-2, Lg4 = 0x1.c71c51d8e78afp-3,
                        Lg5 = 0x1.7466496cb03dep-3, Lg6 = 0x1.39a09d078c69fp-3,
                        Lg7 = 0x1.2f112df3e5244p-3;
    if (x != x || x < 0.0)
        return nan_();
    if (x == 0.0)
        return -inf_();
    uint64_t u = bits_of(x);
    if (u >= 0x7FF0000000000000ULL)
        return x; /* +inf */
    int k = 0;
    if (u < 0x0010000000000000ULL) { /* subnormal: scale by 2^54 */
        x *= 0x1p54;
        k = -54;
        u = bits_of(x);
    }
    k += (int)(u >> 52) - 1023;
    double m = double_of((u & 0x000FFFFFFFFFFFFFULL) | 0x3FF0000000000000ULL); /* [1, 2) */
    if (m > 0x1.6a09e667f3bcdp+0) { /* sqrt(2): m / 2 instead (exact) */
        m *= 0.5;
        k += 1;
    }
    const double f = m - 1.0; /* exact */
    const double s = f / (2.0 + f);
    const double z = s * s, w = z * z;
    const double t1 = w * (Lg2 + w * (Lg4 + w * Lg6));
    const double t2 = z * (Lg1 + w * (Lg3 + w * (Lg5 + w * Lg7)));
    const double R = t2 + t1;
    const double hfsq = 0.5 * f * f;
    const double dk = (double)k;
    return dk * LN2_HI - ((hfsq - (s * (hfsq + R) + dk * LN2_LO)) - f);
}

double hdpg_pow(double x, double y)
{
    if (y == 0.0 || x == 1.0)
        return 1.0;
    if (y == 1.0)
        return x;
    if (x != x || y != y)
        return nan_();
    if (x > 0.0)
        return hdpg_exp(y * hdpg_log(x));
    /* x <= 0: C's pow for an integer y (odd y keeps the sign), NaN otherwise */
    const int integer = y > -0x1p53 && y < 0x1p53 ? y == (double)(int64_t)y
                                                 : y - y == 0.0; /* |y| >= 2^53: even */
    const int odd = integer && y > -0x1p53 && y < 0x1p53 && ((int64_t)y & 1);
    if (x == 0.0) {
        if (y > 0.0)
            return odd ? x : 0.0;
        return odd && bits_of(x) >> 63 ? -inf_() : inf_();
    }
    if (!integer)
        return nan_();
    const double p = hdpg_exp(y * hdpg_log(-x));
    return odd ? -p : p;
}

/* ---- sin, cos: x = n pi/2 + (y0 + y1), |y0 + y1| <= pi/4 (fdlibm's medium
 * reduction: pi/2 as three pieces, the first two 33 bits long, so n times each
 * is exact for |n| < 2^20); then fdlibm's kernels on [-pi/4, pi/4] ---- */
#define INV_PIO2 0x1.45f306dc9c883p-1
#define PIO2_1 0x1.921fb54400000p+0
#define PIO2_2 0x1.0b4611a600000p-34
#define PIO2_2T 0x1.3198a2e037073p-69
#define PIO4 0x1.921fb54442d18p-1

static double k_sin(double x, double y)
{
    static const double S1 = -0x1.5555555555549p-3, S2 = 0x1.111111110f8a6p-7,
                        S3 = -0x1.a01a019c161d5p-13, S4 = 0x1.71de357b1fe7dp-19,
                        S5 = -0x1.ae5e68a2b9cebp-26, S6 = 0x1.5d93a5acfd57cp-33;
    const double z = x * x, v = z * x;
    const double r = S2 + z * (S3 + z * (S4 + z * (S5 + z * S6)));
    return x - ((z * (0.5 * y - v * r) - y) - v * S1);
}

static double k_cos(double x, double y)
{
    static const double C1 = 0x1.555555555554cp-5, C2 = -0x1.6c16c16c15177p-10,
                        C3 = 0x1.a01a019cb1590p-16, C4 = -0x1.27e4f809c52adp-22,
                        C5 = 0x1.1ee9ebdb4b1c4p-29, C6 = -0x1.8fae9be8838d4p-37;
    const double z = x * x;
    const double r = z * (C1 + z * (C2 + z * (C3 + z * (C4 + z * (C5 + z * C6)))));
    const double hz = 0.5 * z, w = 1.0 - hz;
    return w + (((1.0 - w) - hz) + (z * r - x * y));
}

/* n mod 4 and y0 + y1 = x - n pi/2 (x finite). */
static int reduce(double x, double *y0, double *y1)
{
    if (x >= -PIO4 && x <= PIO4) {
        *y0 = x;
        *y1 = 0.0;
        return 0;
    }
    double fn = x * INV_PIO2;
    fn = fn >= 0.0 ? fn + 0.5 : fn - 0.5;
    const int big = !(fn > -0x1p52 && fn < 0x1p52); /* then fn is an integer already */
    if (!big)
        fn = (double)(int64_t)fn;                 /* truncation: the nearest integer */
    const double r1 = x - fn * PIO2_1;            /* exact for |n| < 2^20 */
    const double w1 = fn * PIO2_2;                /* exact for |n| < 2^20 */
    const double r2 = r1 - w1;
    const double w2 = fn * PIO2_2T - ((r1 - r2) - w1);
    *y0 = r2 - w2;
    *y1 = (r2 - *y0) - w2;
    if (big)
        return 0; /* beyond the domain: deterministic, not accurate */
    return (int)((uint64_t)(int64_t)fn & 3u);     /* n mod 4 */
}

double hdpg_sin(double x)
{
    if (x != x || x - x != 0.0) /* NaN, inf */
        return nan_();
    double y0, y1;
    switch (reduce(x, &y0, &y1)) {
    case 0: return k_sin(y0, y1);
    case 1: return k_cos(y0, y1);
    case 2: return -k_sin(y0, y1);
    default: return -k_cos(y0, y1);
    }
}

double hdpg_cos(double x)
{
    if (x != x || x - x != 0.0)
        return nan_();
    double y0, y1;
    switch (reduce(x, &y0, &y1)) {
    case 0: return k_cos(y0, y1);
    case 1: return -k_sin(y0, y1);
    case 2: return -k_cos(y0, y1);
    default: return k_sin(y0, y1);
    }
}
