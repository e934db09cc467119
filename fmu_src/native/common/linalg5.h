/* 5x5 linear algebra shared by the native plant and controller (header-only, static): the mass
 * matrix inverse and its positive-definiteness check.  One copy, so the two twins invert M the
 * same way (numpy.linalg.inv in the Python reference differs from it in the last bits,
 * docs/ARCHITECTURE.md "Two implementations of every block"). */
#ifndef PPPAUV_LINALG5_H
#define PPPAUV_LINALG5_H

#include <math.h>

/* 5x5 Gauss-Jordan elimination with partial pivoting; 0 if singular */
static int inv5(double M[5][5], double Mi[5][5]) {
    double A[5][10];
    for (int i = 0; i < 5; ++i)
        for (int j = 0; j < 5; ++j) {
            A[i][j] = M[i][j];
            A[i][5 + j] = (i == j) ? 1.0 : 0.0;
        }
    for (int k = 0; k < 5; ++k) {
        int p = k;
        for (int i = k + 1; i < 5; ++i)
            if (fabs(A[i][k]) > fabs(A[p][k])) p = i;
        if (!(fabs(A[p][k]) > 0.0) || !isfinite(A[p][k])) return 0;
        if (p != k)
            for (int j = 0; j < 10; ++j) { double t = A[k][j]; A[k][j] = A[p][j]; A[p][j] = t; }
        const double piv = A[k][k];
        for (int j = 0; j < 10; ++j) A[k][j] /= piv;
        for (int i = 0; i < 5; ++i) {
            if (i == k) continue;
            const double f = A[i][k];
            if (f == 0.0) continue;
            for (int j = 0; j < 10; ++j) A[i][j] -= f * A[k][j];
        }
    }
    for (int i = 0; i < 5; ++i)
        for (int j = 0; j < 5; ++j) Mi[i][j] = A[i][5 + j];
    return 1;
}

/* positive definiteness of the symmetric part (vehicle.VehicleParams.problems: eigvalsh > 0) */
static int sym_positive_definite(double M[5][5]) {
    double L[5][5];
    for (int i = 0; i < 5; ++i)
        for (int j = 0; j <= i; ++j) {
            double s = 0.5 * (M[i][j] + M[j][i]);
            for (int k = 0; k < j; ++k) s -= L[i][k] * L[j][k];
            if (i == j) {
                if (!(s > 0.0) || !isfinite(s)) return 0;
                L[i][i] = sqrt(s);
            } else {
                L[i][j] = s / L[j][j];
            }
        }
    return 1;
}

#endif
