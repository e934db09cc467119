/* 5-DOF kinematics shared by the native plant and controller (header-only, static): J(eta) nu,
 * J(eta)^-1 a, J_dot(eta, nu) nu and the current in the body frame, with the cos/sin of theta
 * and psi computed once by trig5_of and passed to each (fmu_src/pppmath/vehicle.py computes
 * them anew in every function: the values are the same, so are the results, bit for bit).
 * Same operations in the same order as vehicle.j_apply, jinv_apply, jdot_nu, current_body.
 * One copy, so the two twins evaluate the kinematics the same way. */
#ifndef PPPAUV_KINEMATICS5_H
#define PPPAUV_KINEMATICS5_H

#include <math.h>

/* cos and sin of theta (eta[3]) and psi (eta[4]) */
typedef struct {
    double ct, st, cp, sp;
} Trig5;

static inline Trig5 trig5_of(const double eta[5]) {
    Trig5 g;
    g.ct = cos(eta[3]);
    g.st = sin(eta[3]);
    g.cp = cos(eta[4]);
    g.sp = sin(eta[4]);
    return g;
}

/* eta_dot = J(eta) nu (vehicle.j_apply) */
static inline void j5_apply(const Trig5 *g, const double nu[5], double out[5]) {
    const double ct = g->ct, st = g->st, cp = g->cp, sp = g->sp;
    const double u = nu[0], v = nu[1], w = nu[2], q = nu[3], r = nu[4];
    out[0] = cp * ct * u - sp * v + cp * st * w;
    out[1] = sp * ct * u + cp * v + sp * st * w;
    out[2] = -st * u + ct * w;
    out[3] = q;
    out[4] = r / ct;
}

/* J(eta)^-1 a (vehicle.jinv_apply) */
static inline void j5inv_apply(const Trig5 *g, const double a[5], double out[5]) {
    const double ct = g->ct, st = g->st, cp = g->cp, sp = g->sp;
    const double a1 = a[0], a2 = a[1], a3 = a[2], a4 = a[3], a5 = a[4];
    out[0] = cp * ct * a1 + sp * ct * a2 - st * a3;
    out[1] = -sp * a1 + cp * a2;
    out[2] = cp * st * a1 + sp * st * a2 + ct * a3;
    out[3] = a4;
    out[4] = ct * a5;
}

/* J_dot(eta, nu) nu (vehicle.jdot_nu) */
static inline void j5dot_nu(const Trig5 *g, const double nu[5], double out[5]) {
    const double ct = g->ct, st = g->st, cp = g->cp, sp = g->sp;
    const double u = nu[0], v = nu[1], w = nu[2], q = nu[3], r = nu[4];
    const double ox = -r * st / ct, oy = q, oz = r;
    const double cx = oy * w - oz * v;
    const double cy = oz * u - ox * w;
    const double cz = ox * v - oy * u;
    out[0] = cp * ct * cx - sp * cy + cp * st * cz;
    out[1] = sp * ct * cx + cp * cy + sp * st * cz;
    out[2] = -st * cx + ct * cz;
    out[3] = 0.0;
    out[4] = q * r * st / (ct * ct);
}

/* the current's north and east components speed cos(direction), speed sin(direction) (constant
 * over a step: the plant computes them once per doStep) */
typedef struct {
    double speed, vn, ve;
} Current5;

static inline Current5 current5_of(double speed, double direction) {
    Current5 c = {speed, 0.0, 0.0};
    if (speed != 0.0) {
        c.vn = speed * cos(direction);
        c.ve = speed * sin(direction);
    }
    return c;
}

/* nu_c and nu_c_dot (vehicle.current_body): c = (uc, vc, wc, ucd, vcd, wcd) */
static inline void current5_body(const Trig5 *g, const double nu[5], const Current5 *cur,
                                 double c[6]) {
    if (cur->speed == 0.0) {
        c[0] = c[1] = c[2] = c[3] = c[4] = c[5] = 0.0;
        return;
    }
    const double ct = g->ct, st = g->st, cp = g->cp, sp = g->sp;
    const double vn = cur->vn, ve = cur->ve;
    const double uc = cp * ct * vn + sp * ct * ve;
    const double vc = -sp * vn + cp * ve;
    const double wc = cp * st * vn + sp * st * ve;
    const double q = nu[3], r = nu[4];
    const double ox = -r * st / ct, oy = q, oz = r;
    c[0] = uc;
    c[1] = vc;
    c[2] = wc;
    c[3] = -(oy * wc - oz * vc);
    c[4] = -(oz * uc - ox * wc);
    c[5] = -(ox * vc - oy * uc);
}

#endif
