/*
 * pymath.h -- the few CPython math functions whose results differ from the C library's, so that
 * a native FMU rounds exactly as its Python twin (header-only, static functions).
 *
 *   py_hypot(x, y)   math.hypot (CPython >= 3.10 computes it with its own vector_norm, not with
 *                    libm hypot: glibc's differs in the last bit for about 0.2 % of arguments).
 *                    Same algorithm as CPython's Modules/mathmodule.c vector_norm for two
 *                    coordinates: lossless scaling by a power of two, exact squares (Dekker's
 *                    product, bit-identical to the fma form), compensated sum, one Newton
 *                    correction of the square root.
 *
 * math.sin/cos/atan2/pow call the C library functions directly and need nothing here (compile
 * with -fno-builtin-sin -fno-builtin-cos -fno-builtin-pow -ffp-contract=off).
 */
#ifndef PPPAUV_PYMATH_H
#define PPPAUV_PYMATH_H

#include <float.h>
#include <math.h>

/* hi + lo = a * b exactly (Dekker / Veltkamp split; |a|, |b| < 1 here, no overflow) */
static void py__two_prod(double a, double b, double *hi, double *lo) {
    const double split = 134217729.0;   /* 2^27 + 1 */
    const double p = a * b;
    const double ta = split * a, ah = ta - (ta - a), al = a - ah;
    const double tb = split * b, bh = tb - (tb - b), bl = b - bh;
    *hi = p;
    *lo = ((ah * bh - p) + ah * bl + al * bh) + al * bl;
}

static double py__vector_norm2(double v0, double v1, double max) {
    int max_e;
    if (max == 0.0) return max;
    frexp(max, &max_e);
    if (max_e < -1023)              /* subnormals: ldexp(1, -max_e) would overflow */
        return DBL_MIN * py__vector_norm2(v0 / DBL_MIN, v1 / DBL_MIN, max / DBL_MIN);
    const double scale = ldexp(1.0, -max_e);
    double csum = 1.0, frac1 = 0.0, frac2 = 0.0, hi, lo, x, h, sm_hi, sm_lo;
    const double v[2] = {v0, v1};
    for (int i = 0; i < 2; ++i) {
        x = v[i] * scale;            /* lossless scaling */
        py__two_prod(x, x, &hi, &lo);   /* lossless squaring */
        sm_hi = csum + hi;           /* lossless addition (|csum| >= |hi|) */
        sm_lo = (csum - sm_hi) + hi;
        csum = sm_hi;
        frac1 += lo;
        frac2 += sm_lo;
    }
    h = sqrt(csum - 1.0 + (frac1 + frac2));
    py__two_prod(-h, h, &hi, &lo);
    sm_hi = csum + hi;
    sm_lo = (csum - sm_hi) + hi;
    csum = sm_hi;
    frac1 += lo;
    frac2 += sm_lo;
    x = csum - 1.0 + (frac1 + frac2);
    h += x / (2.0 * h);              /* differential correction */
    return h / scale;
}

/* math.hypot(x, y) of CPython 3.10+ */
static double py_hypot(double x, double y) {
    const double ax = fabs(x), ay = fabs(y);
    if (isinf(ax) || isinf(ay)) return HUGE_VAL;
    if (isnan(ax) || isnan(ay)) return NAN;
    return py__vector_norm2(ax, ay, ax > ay ? ax : ay);
}

#endif
