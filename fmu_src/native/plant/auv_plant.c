/*
 * NativeAuvPlant -- the REMUS 100 5-DOF AUV plant (FMU-CONTRACT §1, SPEC §1) as a native
 * FMI 2.0 co-simulation FMU written in C.  No Python is involved at run time.
 *
 * The equations and the floating-point operations are those of fmu_src/pppmath/vehicle.py
 * (Vehicle.forces, Vehicle.derivatives, Vehicle.rk4_step, j_apply, jinv_apply, current_body), in
 * the same order, so that this FMU and the pythonfmu AuvPlant agree to round-off
 * (tests/test_native_plant.py: 1e-9 over 100 s).  The only operation that is not the same is
 * M^-1: vehicle.py uses numpy.linalg.inv (LAPACK), this file a 5x5 Gauss-Jordan elimination with
 * partial pivoting (differences of the order of 1e-16).  Build with -ffp-contract=off (no fused
 * multiply-add) so that every product and sum is rounded as in Python.
 *
 *     M nu_r_dot = tau_sat + F(nu_r, theta),   nu_r = nu - nu_c(eta)
 *     nu_dot     = nu_r_dot + nu_c_dot + J(eta)^-1 dist
 *     eta_dot    = J(eta) nu
 *
 * integrated by classical RK4 with nsub = max(1, ceil(h / max_internal_step - 1e-9)) equal
 * sub-steps per doStep, inputs held over the step (zero-order hold); |theta| >= theta_max is an
 * error (fmi2Error, logged with the time), never a crash.
 *
 * Variables (names, value references, start values) come from the generated header
 * auv_plant_vars.h (fmu_src/native/plant/generate.py, the same table as modelDescription.xml).
 * All values live in the component (no globals); the FMU state is a copy of NapData.
 */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "auv_plant_vars.h"

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

/* ------------------------------------------------------------------------------------------ */
/* component                                                                                  */

enum {
    PH_INSTANTIATED = 1 << 0,
    PH_INIT = 1 << 1,          /* initialization mode */
    PH_STEP = 1 << 2,          /* stepComplete */
    PH_ERROR = 1 << 3,         /* a model error happened: only get*, reset, set/get state, free */
    PH_TERMINATED = 1 << 4
};
#define PH_ANY (PH_INSTANTIATED | PH_INIT | PH_STEP | PH_ERROR | PH_TERMINATED)

#define NAP_MAX_SUBSTEPS 1.0e9   /* refuse a doStep that would need more RK4 sub-steps */
#define NAP_MSG 600

/* everything that makes up the FMU state (copied by fmi2GetFMUstate) */
typedef struct {
    double r[NAP_NREAL];        /* all variable values, indexed by value reference */
    double eta[5], nu[5];       /* integrated state */
    double Minv[5][5];          /* M^-1, computed at exitInitializationMode */
    double m;                   /* W / g */
    double start_time, stop_time, time;  /* time: end of the last successful step */
    int stop_defined;
    int phase;
    int failed;                 /* sticky model error: every later doStep is refused */
    char failmsg[NAP_MSG];
} NapData;

#define NAP_COMP_MAGIC 0x4e41504331554c50ULL   /* "PLU1CPAN" */
#define NAP_STATE_MAGIC 0x4e41505354415445ULL  /* "ETATSPAN" */
#define NAP_SER_MAGIC "NAPSTATE"
#define NAP_SER_VERSION 1u

typedef struct {
    uint64_t magic;
    NapData d;
} NapState;

typedef struct {
    uint64_t magic;
    NapData d;
    fmi2CallbackFunctions cb;   /* a copy of the host's callbacks */
    char *instance_name;
    int logging_on;
    unsigned log_mask;          /* enabled categories */
} NapComp;

enum { CAT_WARNING = 1, CAT_DISCARD = 2, CAT_ERROR = 4, CAT_FATAL = 8, CAT_ALL = 16 };
static const char *const CAT_NAMES[] = {"logStatusWarning", "logStatusDiscard", "logStatusError",
                                        "logStatusFatal", "logAll"};

/* ------------------------------------------------------------------------------------------ */
/* helpers: memory, logging, number formatting                                                 */

static void *nap_alloc(const fmi2CallbackFunctions *cb, size_t n, size_t size) {
    if (cb && cb->allocateMemory) return cb->allocateMemory(n, size);
    return calloc(n, size);
}

static void nap_free(const fmi2CallbackFunctions *cb, void *p) {
    if (!p) return;
    if (cb && cb->freeMemory) cb->freeMemory(p);
    else free(p);
}

static const char *status_category(fmi2Status s) {
    switch (s) {
        case fmi2Warning: return "logStatusWarning";
        case fmi2Discard: return "logStatusDiscard";
        case fmi2Error: return "logStatusError";
        case fmi2Fatal: return "logStatusFatal";
        default: return "logAll";
    }
}

static unsigned status_mask(fmi2Status s) {
    switch (s) {
        case fmi2Warning: return CAT_WARNING;
        case fmi2Discard: return CAT_DISCARD;
        case fmi2Error: return CAT_ERROR;
        case fmi2Fatal: return CAT_FATAL;
        default: return CAT_ALL;
    }
}

/* Errors and fatal errors are always logged; everything else only with loggingOn and the
 * category enabled.  The message is formatted here and passed without arguments ('%' replaced
 * so that printf-style host loggers are safe). */
static void nap_log(NapComp *c, fmi2Status status, const char *fmt, ...) {
    char msg[2 * NAP_MSG];
    va_list ap;
    if (!c || !c->cb.logger) return;
    if (status < fmi2Error && !(c->logging_on && (c->log_mask & status_mask(status)))) return;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    for (char *p = msg; *p; ++p)
        if (*p == '%') *p = '?';
    c->cb.logger(c->cb.componentEnvironment, c->instance_name, status, status_category(status), msg);
}

/* shortest representation that reads back to the same double (like Python's repr) */
static const char *fmtnum(double x, char buf[40]) {
    if (isnan(x)) { strcpy(buf, "nan"); return buf; }
    if (isinf(x)) { strcpy(buf, x > 0 ? "inf" : "-inf"); return buf; }
    int prec = 1;
    for (; prec < 17; ++prec) {      /* fewest significant digits that read back exactly */
        snprintf(buf, 40, "%.*e", prec - 1, x);
        if (strtod(buf, NULL) == x) break;
    }
    snprintf(buf, 40, "%.*e", prec - 1, x);
    const int exp10 = atoi(strchr(buf, 'e') + 1);
    if (exp10 >= -4 && exp10 < 16)   /* positional notation, as Python's repr */
        snprintf(buf, 40, "%.*f", prec - 1 - exp10 > 0 ? prec - 1 - exp10 : 0, x);
    return buf;
}

static int phase_ok(NapComp *c, int mask, const char *fn) {
    static const char *names[] = {"instantiated", "initialization mode", "step complete", "error",
                                  "terminated"};
    const char *ph = "unknown";
    if (c->d.phase & mask) return 1;
    for (int i = 0; i < 5; ++i)
        if (c->d.phase == (1 << i)) ph = names[i];
    nap_log(c, fmi2Error, "%s is not allowed in state '%s' (FMI 2.0 co-simulation state machine)",
            fn, ph);
    return 0;
}

#define CHECK_COMP(c, mask, fn)                                                         \
    NapComp *c = (NapComp *)(c##_);                                                      \
    if (!c || c->magic != NAP_COMP_MAGIC) return fmi2Error;                               \
    if (!phase_ok(c, (mask), (fn))) return fmi2Error

/* ------------------------------------------------------------------------------------------ */
/* the model: same operations, same order as fmu_src/pppmath/vehicle.py                        */

#define P(name) (d->r[VR_##name])

/* eta_dot = J(eta) nu (vehicle.j_apply) */
static void j_apply(const double eta[5], const double nu[5], double out[5]) {
    const double th = eta[3], ps = eta[4];
    const double ct = cos(th), st = sin(th), cp = cos(ps), sp = sin(ps);
    const double u = nu[0], v = nu[1], w = nu[2], q = nu[3], r = nu[4];
    out[0] = cp * ct * u - sp * v + cp * st * w;
    out[1] = sp * ct * u + cp * v + sp * st * w;
    out[2] = -st * u + ct * w;
    out[3] = q;
    out[4] = r / ct;
}

/* J(eta)^-1 a (vehicle.jinv_apply) */
static void jinv_apply(const double eta[5], const double a[5], double out[5]) {
    const double th = eta[3], ps = eta[4];
    const double ct = cos(th), st = sin(th), cp = cos(ps), sp = sin(ps);
    const double a1 = a[0], a2 = a[1], a3 = a[2], a4 = a[3], a5 = a[4];
    out[0] = cp * ct * a1 + sp * ct * a2 - st * a3;
    out[1] = -sp * a1 + cp * a2;
    out[2] = cp * st * a1 + sp * st * a2 + ct * a3;
    out[3] = a4;
    out[4] = ct * a5;
}

/* nu_c and nu_c_dot (vehicle.current_body): c = (uc, vc, wc, ucd, vcd, wcd) */
static void current_body(const double eta[5], const double nu[5], double speed, double direction,
                         double c[6]) {
    if (speed == 0.0) {
        c[0] = c[1] = c[2] = c[3] = c[4] = c[5] = 0.0;
        return;
    }
    const double th = eta[3], ps = eta[4];
    const double ct = cos(th), st = sin(th), cp = cos(ps), sp = sin(ps);
    const double vn = speed * cos(direction), ve = speed * sin(direction);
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

/* F(nu_r, theta) (vehicle.Vehicle.forces) */
static void forces(const NapData *d, const double nu_r[5], double theta, double F[5]) {
    const double m = d->m;
    const double u = nu_r[0], v = nu_r[1], w = nu_r[2], q = nu_r[3], r = nu_r[4];
    const double st = sin(theta), ct = cos(theta);
    const double WB = P(W) - P(B);
    F[0] = P(X_uu) * u * fabs(u) + (P(X_wq) - m) * w * q + P(X_qq) * q * q + (P(X_vr) + m) * v * r
           + P(X_rr) * r * r - WB * st;
    F[1] = P(Y_vv) * v * fabs(v) + P(Y_rr) * r * fabs(r) + (P(Y_ur) - m) * u * r + P(Y_uv) * u * v
           - m * P(z_G) * q * r;
    F[2] = P(Z_ww) * w * fabs(w) + P(Z_qq) * q * fabs(q) + (P(Z_uq) + m) * u * q + P(Z_uw) * u * w
           + m * P(z_G) * q * q + WB * ct;
    F[3] = P(M_ww) * w * fabs(w) + P(M_qq) * q * fabs(q) + P(M_uq) * u * q + P(M_uw) * u * w
           + m * P(z_G) * (v * r - w * q) - (P(z_G) * P(W) - P(z_B) * P(B)) * st;
    F[4] = P(N_vv) * v * fabs(v) + P(N_rr) * r * fabs(r) + P(N_ur) * u * r + P(N_uv) * u * v;
}

/* right-hand side (vehicle.Vehicle.derivatives) */
static void derivatives(const NapData *d, const double eta[5], const double nu[5],
                        const double tau[5], const double dist[5], double cur_speed,
                        double cur_dir, double eta_dot[5], double nu_dot[5]) {
    double c[6], nu_r[5], F[5], rhs[5];
    current_body(eta, nu, cur_speed, cur_dir, c);
    nu_r[0] = nu[0] - c[0];
    nu_r[1] = nu[1] - c[1];
    nu_r[2] = nu[2] - c[2];
    nu_r[3] = nu[3];
    nu_r[4] = nu[4];
    forces(d, nu_r, eta[3], F);
    for (int i = 0; i < 5; ++i) rhs[i] = tau[i] + F[i];
    for (int i = 0; i < 5; ++i) {
        const double *Mi = d->Minv[i];
        nu_dot[i] = Mi[0] * rhs[0] + Mi[1] * rhs[1] + Mi[2] * rhs[2] + Mi[3] * rhs[3]
                    + Mi[4] * rhs[4];
    }
    nu_dot[0] += c[3];
    nu_dot[1] += c[4];
    nu_dot[2] += c[5];
    if (dist[0] != 0.0 || dist[1] != 0.0 || dist[2] != 0.0 || dist[3] != 0.0 || dist[4] != 0.0) {
        double jd[5];
        jinv_apply(eta, dist, jd);
        for (int i = 0; i < 5; ++i) nu_dot[i] += jd[i];
    }
    j_apply(eta, nu, eta_dot);
}

/* one classical RK4 step of length h (vehicle.Vehicle.rk4_step), in place */
static void rk4_step(const NapData *d, double eta[5], double nu[5], const double tau[5],
                     const double dist[5], double cs, double cd, double h) {
    double k1e[5], k1n[5], k2e[5], k2n[5], k3e[5], k3n[5], k4e[5], k4n[5];
    double e[5], n[5];
    const double h2 = 0.5 * h;
    derivatives(d, eta, nu, tau, dist, cs, cd, k1e, k1n);
    for (int i = 0; i < 5; ++i) { e[i] = eta[i] + h2 * k1e[i]; n[i] = nu[i] + h2 * k1n[i]; }
    derivatives(d, e, n, tau, dist, cs, cd, k2e, k2n);
    for (int i = 0; i < 5; ++i) { e[i] = eta[i] + h2 * k2e[i]; n[i] = nu[i] + h2 * k2n[i]; }
    derivatives(d, e, n, tau, dist, cs, cd, k3e, k3n);
    for (int i = 0; i < 5; ++i) { e[i] = eta[i] + h * k3e[i]; n[i] = nu[i] + h * k3n[i]; }
    derivatives(d, e, n, tau, dist, cs, cd, k4e, k4n);
    const double h6 = h / 6.0;
    for (int i = 0; i < 5; ++i) {
        eta[i] = eta[i] + h6 * (k1e[i] + 2.0 * k2e[i] + 2.0 * k3e[i] + k4e[i]);
        nu[i] = nu[i] + h6 * (k1n[i] + 2.0 * k2n[i] + 2.0 * k3n[i] + k4n[i]);
    }
}

/* M = M_RB + M_A (vehicle.mass_matrix) */
static void mass_matrix(const NapData *d, double M[5][5]) {
    const double m = P(W) / P(g);
    memset(M, 0, 25 * sizeof(double));
    M[0][0] = m - P(X_udot);
    M[0][3] = m * P(z_G);
    M[1][1] = m - P(Y_vdot);
    M[1][4] = -P(Y_rdot);
    M[2][2] = m - P(Z_wdot);
    M[2][3] = -P(Z_qdot);
    M[3][0] = m * P(z_G);
    M[3][2] = -P(M_wdot);
    M[3][3] = P(Iy) - P(M_qdot);
    M[4][1] = -P(N_vdot);
    M[4][4] = P(Iz) - P(N_rdot);
}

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

/* state -> outputs (AuvPlant._publish) */
static void publish(NapData *d) {
    static const int VR_ETA[5] = {VR_x, VR_y, VR_z, VR_theta, VR_psi};
    static const int VR_NU[5] = {VR_u, VR_v, VR_w, VR_q, VR_r};
    static const int VR_ETA_DOT[5] = {VR_x_dot, VR_y_dot, VR_z_dot, VR_theta_dot, VR_psi_dot};
    double ed[5];
    j_apply(d->eta, d->nu, ed);
    for (int i = 0; i < 5; ++i) {
        d->r[VR_ETA[i]] = d->eta[i];
        d->r[VR_NU[i]] = d->nu[i];
        d->r[VR_ETA_DOT[i]] = ed[i];
    }
}

static void load_initial_state(NapData *d) {
    static const int VR_ETA0[5] = {VR_x0, VR_y0, VR_z0, VR_theta0, VR_psi0};
    static const int VR_NU0[5] = {VR_u0, VR_v0, VR_w0, VR_q0, VR_r0};
    for (int i = 0; i < 5; ++i) {
        d->eta[i] = d->r[VR_ETA0[i]];
        d->nu[i] = d->r[VR_NU0[i]];
    }
}

static void reset_data(NapData *d) {
    memset(d, 0, sizeof *d);
    memcpy(d->r, NAP_START, sizeof d->r);
    d->phase = PH_INSTANTIATED;
}

/* append "; text" to a problem list */
static void add_problem(char *buf, size_t size, const char *fmt, ...) {
    size_t len = strlen(buf);
    va_list ap;
    if (len + 3 >= size) return;
    if (len) { strcat(buf, "; "); len += 2; }
    va_start(ap, fmt);
    vsnprintf(buf + len, size - len, fmt, ap);
    va_end(ap);
}

/* parameter validation (AuvPlant._initialize, VehicleParams.problems); 1 if ok */
static int validate(NapData *d, char *msg, size_t size) {
    char b1[40], b2[40], b3[40], b4[40];
    msg[0] = '\0';
    for (int i = 0; i < NAP_NREAL; ++i) {
        if (NAP_CAUSALITY[i] != NAP_PARAMETER || isfinite(d->r[i])) continue;
        const int initial = i >= VR_x0 && i <= VR_r0;
        add_problem(msg, size, "%sparameter %s = %s is not finite", initial ? "initial state " : "",
                    NAP_NAME[i], fmtnum(d->r[i], b1));
    }
    if (msg[0]) return 0;
    if (!(P(W) > 0.0)) add_problem(msg, size, "parameter W = %s N must be > 0", fmtnum(P(W), b1));
    if (!(P(g) > 0.0)) add_problem(msg, size, "parameter g = %s m/s2 must be > 0", fmtnum(P(g), b1));
    if (!(P(Iy) > 0.0)) add_problem(msg, size, "parameter Iy = %s kg.m2 must be > 0", fmtnum(P(Iy), b1));
    if (!(P(Iz) > 0.0)) add_problem(msg, size, "parameter Iz = %s kg.m2 must be > 0", fmtnum(P(Iz), b1));
    if (!msg[0]) {
        double M[5][5];
        mass_matrix(d, M);
        static const struct { int row; const char *expr; int vr; } diag[5] = {
            {0, "W/g - X_udot", VR_X_udot}, {1, "W/g - Y_vdot", VR_Y_vdot},
            {2, "W/g - Z_wdot", VR_Z_wdot}, {3, "Iy - M_qdot", VR_M_qdot},
            {4, "Iz - N_rdot", VR_N_rdot}};
        int diag_bad = 0;
        for (int k = 0; k < 5; ++k) {
            const double v = M[diag[k].row][diag[k].row];
            if (!(v > 0.0)) {
                diag_bad = 1;
                add_problem(msg, size, "mass matrix M = M_RB + M_A is not positive definite: "
                            "M[%d][%d] = %s = %s <= 0 (parameter %s = %s)", k, k, diag[k].expr,
                            fmtnum(v, b1), NAP_NAME[diag[k].vr], fmtnum(d->r[diag[k].vr], b2));
            }
        }
        if (!diag_bad && !sym_positive_definite(M))
            add_problem(msg, size, "mass matrix M = M_RB + M_A is not positive definite (check the "
                        "coupling parameters z_G, Y_rdot, N_vdot, Z_qdot, M_wdot against the "
                        "diagonal W/g - X_udot, W/g - Y_vdot, W/g - Z_wdot, Iy - M_qdot, "
                        "Iz - N_rdot)");
    }
    const double thmax = P(theta_max);
    if (!(0.0 < thmax && thmax < M_PI / 2))
        add_problem(msg, size, "parameter theta_max = %s must lie in (0, pi/2) (SPEC §1)",
                    fmtnum(thmax, b1));
    static const int VR_TAU_MAX[5] = {VR_tau_X_max, VR_tau_Y_max, VR_tau_Z_max, VR_tau_M_max,
                                      VR_tau_N_max};
    for (int i = 0; i < 5; ++i)
        if (!(d->r[VR_TAU_MAX[i]] > 0.0))
            add_problem(msg, size, "parameter %s = %s must be > 0", NAP_NAME[VR_TAU_MAX[i]],
                        fmtnum(d->r[VR_TAU_MAX[i]], b1));
    if (!(P(max_internal_step) > 0.0))
        add_problem(msg, size, "parameter max_internal_step = %s s must be > 0",
                    fmtnum(P(max_internal_step), b1));
    if (!msg[0] && !(fabs(P(theta0)) < thmax))
        add_problem(msg, size, "parameter theta0 = %s: |theta| = %s rad reached theta_max = %s at "
                    "t = %s s (kinematics singular at pi/2, SPEC §1)", fmtnum(P(theta0), b1),
                    fmtnum(fabs(P(theta0)), b2), fmtnum(thmax, b3), fmtnum(d->start_time, b4));
    return msg[0] == '\0';
}

static void fail(NapComp *c, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(c->d.failmsg, sizeof c->d.failmsg, fmt, ap);
    va_end(ap);
    c->d.failed = 1;
    c->d.phase = PH_ERROR;
    nap_log(c, fmi2Error, "%s", c->d.failmsg);
}

/* ------------------------------------------------------------------------------------------ */
/* FMI 2.0: common functions                                                                  */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c_, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    CHECK_COMP(c, PH_ANY, "fmi2SetDebugLogging");
    unsigned mask = 0;
    if (nCategories > 0 && !categories) {
        nap_log(c, fmi2Error, "fmi2SetDebugLogging: categories is NULL with nCategories = %zu",
                nCategories);
        return fmi2Error;
    }
    for (size_t i = 0; i < nCategories; ++i) {
        int found = 0;
        for (int k = 0; k < 5; ++k)
            if (categories[i] && strcmp(categories[i], CAT_NAMES[k]) == 0) {
                mask |= 1u << k;
                found = 1;
            }
        if (!found) {
            nap_log(c, fmi2Error, "fmi2SetDebugLogging: unknown log category '%.100s' (known: "
                    "logStatusWarning, logStatusDiscard, logStatusError, logStatusFatal, logAll)",
                    categories[i] ? categories[i] : "(null)");
            return fmi2Error;
        }
    }
    c->logging_on = loggingOn ? 1 : 0;
    c->log_mask = nCategories ? mask : (CAT_WARNING | CAT_DISCARD | CAT_ERROR | CAT_FATAL | CAT_ALL);
    if (c->log_mask & CAT_ALL) c->log_mask |= CAT_WARNING | CAT_DISCARD | CAT_ERROR | CAT_FATAL;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    (void)fmuResourceLocation;
    (void)visible;
    if (!functions || !functions->logger) return NULL;
    const char *name = (instanceName && instanceName[0]) ? instanceName : NULL;
#define INST_ERR(...) functions->logger(functions->componentEnvironment, name ? name : "?", \
                                        fmi2Error, "logStatusError", __VA_ARGS__)
    if (!name) {
        INST_ERR("fmi2Instantiate: missing instance name");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        INST_ERR("fmi2Instantiate: " NAP_MODEL_IDENTIFIER " is a co-simulation FMU only "
                 "(fmuType = fmi2ModelExchange requested)");
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, NAP_GUID) != 0) {
        INST_ERR("fmi2Instantiate: GUID mismatch: the binary was built for " NAP_GUID
                 " (is modelDescription.xml from another build?)");
        return NULL;
    }
    NapComp *c = (NapComp *)nap_alloc(functions, 1, sizeof(NapComp));
    if (!c) {
        INST_ERR("fmi2Instantiate: out of memory");
        return NULL;
    }
    memset(c, 0, sizeof *c);
    c->cb = *functions;
    c->instance_name = (char *)nap_alloc(functions, strlen(name) + 1, 1);
    if (!c->instance_name) {
        nap_free(functions, c);
        INST_ERR("fmi2Instantiate: out of memory");
        return NULL;
    }
#undef INST_ERR
    strcpy(c->instance_name, name);
    c->magic = NAP_COMP_MAGIC;
    c->logging_on = loggingOn ? 1 : 0;
    c->log_mask = CAT_WARNING | CAT_DISCARD | CAT_ERROR | CAT_FATAL | CAT_ALL;
    reset_data(&c->d);
    nap_log(c, fmi2OK, "fmi2Instantiate: " NAP_MODEL_IDENTIFIER " instance created");
    return c;
}

void fmi2FreeInstance(fmi2Component c_) {
    NapComp *c = (NapComp *)c_;
    if (!c || c->magic != NAP_COMP_MAGIC) return;
    fmi2CallbackFunctions cb = c->cb;
    nap_log(c, fmi2OK, "fmi2FreeInstance");
    c->magic = 0;
    nap_free(&cb, c->instance_name);
    nap_free(&cb, c);
}

fmi2Status fmi2SetupExperiment(fmi2Component c_, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    CHECK_COMP(c, PH_INSTANTIATED, "fmi2SetupExperiment");
    char b1[40], b2[40];
    (void)toleranceDefined;
    (void)tolerance;
    if (!isfinite(startTime)) {
        nap_log(c, fmi2Error, "fmi2SetupExperiment: start time %s is not finite", fmtnum(startTime, b1));
        return fmi2Error;
    }
    if (stopTimeDefined && !(stopTime >= startTime)) {
        nap_log(c, fmi2Error, "fmi2SetupExperiment: stop time %s is before the start time %s",
                fmtnum(stopTime, b1), fmtnum(startTime, b2));
        return fmi2Error;
    }
    c->d.start_time = startTime;
    c->d.time = startTime;
    c->d.stop_defined = stopTimeDefined ? 1 : 0;
    c->d.stop_time = stopTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c_) {
    CHECK_COMP(c, PH_INSTANTIATED, "fmi2EnterInitializationMode");
    c->d.phase = PH_INIT;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c_) {
    CHECK_COMP(c, PH_INIT, "fmi2ExitInitializationMode");
    NapData *d = &c->d;
    char msg[NAP_MSG];
    double M[5][5];
    if (!validate(d, msg, sizeof msg)) {
        fail(c, "initialization failed: invalid parameters: %s", msg);
        return fmi2Error;
    }
    mass_matrix(d, M);
    if (!inv5(M, d->Minv)) {
        fail(c, "initialization failed: the mass matrix M = M_RB + M_A is singular");
        return fmi2Error;
    }
    d->m = P(W) / P(g);
    load_initial_state(d);
    publish(d);
    d->time = d->start_time;
    d->phase = PH_STEP;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c_) {
    CHECK_COMP(c, PH_STEP | PH_ERROR, "fmi2Terminate");
    c->d.phase = PH_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c_) {
    CHECK_COMP(c, PH_ANY, "fmi2Reset");
    reset_data(&c->d);
    return fmi2OK;
}

/* ------------------------------------------------------------------------------------------ */
/* getting and setting values                                                                  */

#define GET_MASK (PH_INIT | PH_STEP | PH_ERROR | PH_TERMINATED)
#define SET_MASK (PH_INSTANTIATED | PH_INIT | PH_STEP)

static int check_vrs(NapComp *c, const char *fn, const fmi2ValueReference vr[], size_t nvr,
                     const void *value) {
    if (nvr == 0) return 1;
    if (!vr || !value) {
        nap_log(c, fmi2Error, "%s: NULL value reference or value array with nvr = %zu", fn, nvr);
        return 0;
    }
    for (size_t i = 0; i < nvr; ++i)
        if (vr[i] >= NAP_NREAL) {
            nap_log(c, fmi2Error, "%s: unknown value reference %u (the Real variables are 0..%d)",
                    fn, (unsigned)vr[i], NAP_NREAL - 1);
            return 0;
        }
    return 1;
}

fmi2Status fmi2GetReal(fmi2Component c_, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    CHECK_COMP(c, GET_MASK, "fmi2GetReal");
    if (!check_vrs(c, "fmi2GetReal", vr, nvr, value)) return fmi2Error;
    if (c->d.phase == PH_INIT) {
        /* initial unknowns: the outputs follow the initial-state parameters */
        load_initial_state(&c->d);
        publish(&c->d);
    }
    for (size_t i = 0; i < nvr; ++i) value[i] = c->d.r[vr[i]];
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c_, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    CHECK_COMP(c, SET_MASK, "fmi2SetReal");
    if (!check_vrs(c, "fmi2SetReal", vr, nvr, value)) return fmi2Error;
    for (size_t i = 0; i < nvr; ++i) {   /* all or nothing */
        const int caus = NAP_CAUSALITY[vr[i]];
        if (caus == NAP_OUTPUT) {
            nap_log(c, fmi2Error, "fmi2SetReal: '%s' (value reference %u) is an output and cannot "
                    "be set", NAP_NAME[vr[i]], (unsigned)vr[i]);
            return fmi2Error;
        }
        if (caus == NAP_PARAMETER && c->d.phase == PH_STEP) {
            nap_log(c, fmi2Error, "fmi2SetReal: '%s' (value reference %u) is a fixed parameter: it "
                    "can only be set before fmi2ExitInitializationMode", NAP_NAME[vr[i]],
                    (unsigned)vr[i]);
            return fmi2Error;
        }
    }
    for (size_t i = 0; i < nvr; ++i) c->d.r[vr[i]] = value[i];
    return fmi2OK;
}

static fmi2Status no_vars(NapComp *c, const char *fn, const char *type,
                          const fmi2ValueReference vr[], size_t nvr, const void *value) {
    if (nvr == 0) return fmi2OK;
    if (!vr || !value) {
        nap_log(c, fmi2Error, "%s: NULL value reference or value array with nvr = %zu", fn, nvr);
        return fmi2Error;
    }
    nap_log(c, fmi2Error, "%s: unknown value reference %u (this FMU has no %s variables)", fn,
            (unsigned)vr[0], type);
    return fmi2Error;
}

fmi2Status fmi2GetInteger(fmi2Component c_, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    CHECK_COMP(c, GET_MASK, "fmi2GetInteger");
    return no_vars(c, "fmi2GetInteger", "Integer", vr, nvr, value);
}

fmi2Status fmi2GetBoolean(fmi2Component c_, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    CHECK_COMP(c, GET_MASK, "fmi2GetBoolean");
    return no_vars(c, "fmi2GetBoolean", "Boolean", vr, nvr, value);
}

fmi2Status fmi2GetString(fmi2Component c_, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    CHECK_COMP(c, GET_MASK, "fmi2GetString");
    return no_vars(c, "fmi2GetString", "String", vr, nvr, value);
}

fmi2Status fmi2SetInteger(fmi2Component c_, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    CHECK_COMP(c, SET_MASK, "fmi2SetInteger");
    return no_vars(c, "fmi2SetInteger", "Integer", vr, nvr, value);
}

fmi2Status fmi2SetBoolean(fmi2Component c_, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    CHECK_COMP(c, SET_MASK, "fmi2SetBoolean");
    return no_vars(c, "fmi2SetBoolean", "Boolean", vr, nvr, value);
}

fmi2Status fmi2SetString(fmi2Component c_, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    CHECK_COMP(c, SET_MASK, "fmi2SetString");
    return no_vars(c, "fmi2SetString", "String", vr, nvr, value);
}

/* ------------------------------------------------------------------------------------------ */
/* FMU state                                                                                   */

typedef struct {
    char magic[8];
    uint32_t version;
    uint32_t data_size;
    char guid[48];
} NapSerHeader;

fmi2Status fmi2GetFMUstate(fmi2Component c_, fmi2FMUstate *FMUstate) {
    CHECK_COMP(c, PH_ANY, "fmi2GetFMUstate");
    if (!FMUstate) {
        nap_log(c, fmi2Error, "fmi2GetFMUstate: FMUstate pointer is NULL");
        return fmi2Error;
    }
    NapState *s = (NapState *)*FMUstate;
    if (s && s->magic != NAP_STATE_MAGIC) {
        nap_log(c, fmi2Error, "fmi2GetFMUstate: *FMUstate is not a state of this FMU (pass NULL "
                "for a new one)");
        return fmi2Error;
    }
    if (!s) {
        s = (NapState *)nap_alloc(&c->cb, 1, sizeof(NapState));
        if (!s) {
            nap_log(c, fmi2Error, "fmi2GetFMUstate: out of memory");
            return fmi2Error;
        }
        memset(s, 0, sizeof *s);
    }
    s->magic = NAP_STATE_MAGIC;
    s->d = c->d;
    *FMUstate = s;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c_, fmi2FMUstate FMUstate) {
    CHECK_COMP(c, PH_ANY, "fmi2SetFMUstate");
    const NapState *s = (const NapState *)FMUstate;
    if (!s || s->magic != NAP_STATE_MAGIC) {
        nap_log(c, fmi2Error, "fmi2SetFMUstate: not a state of this FMU (NULL or freed)");
        return fmi2Error;
    }
    c->d = s->d;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c_, fmi2FMUstate *FMUstate) {
    CHECK_COMP(c, PH_ANY, "fmi2FreeFMUstate");
    if (!FMUstate || !*FMUstate) return fmi2OK;
    NapState *s = (NapState *)*FMUstate;
    if (s->magic != NAP_STATE_MAGIC) {
        nap_log(c, fmi2Error, "fmi2FreeFMUstate: not a state of this FMU (freed twice?)");
        return fmi2Error;
    }
    s->magic = 0;
    nap_free(&c->cb, s);
    *FMUstate = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c_, fmi2FMUstate FMUstate, size_t *size) {
    CHECK_COMP(c, PH_ANY, "fmi2SerializedFMUstateSize");
    const NapState *s = (const NapState *)FMUstate;
    if (!s || s->magic != NAP_STATE_MAGIC || !size) {
        nap_log(c, fmi2Error, "fmi2SerializedFMUstateSize: invalid FMU state or size pointer");
        return fmi2Error;
    }
    *size = sizeof(NapSerHeader) + sizeof(NapData);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c_, fmi2FMUstate FMUstate,
                                 fmi2Byte serializedState[], size_t size) {
    CHECK_COMP(c, PH_ANY, "fmi2SerializeFMUstate");
    const NapState *s = (const NapState *)FMUstate;
    if (!s || s->magic != NAP_STATE_MAGIC || !serializedState) {
        nap_log(c, fmi2Error, "fmi2SerializeFMUstate: invalid FMU state or buffer");
        return fmi2Error;
    }
    if (size < sizeof(NapSerHeader) + sizeof(NapData)) {
        nap_log(c, fmi2Error, "fmi2SerializeFMUstate: buffer of %zu bytes is too small (%zu needed)",
                size, sizeof(NapSerHeader) + sizeof(NapData));
        return fmi2Error;
    }
    NapSerHeader h;
    memset(&h, 0, sizeof h);
    memcpy(h.magic, NAP_SER_MAGIC, 8);
    h.version = NAP_SER_VERSION;
    h.data_size = (uint32_t)sizeof(NapData);
    strncpy(h.guid, NAP_GUID, sizeof h.guid - 1);
    memcpy(serializedState, &h, sizeof h);
    memcpy(serializedState + sizeof h, &s->d, sizeof(NapData));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c_, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    CHECK_COMP(c, PH_ANY, "fmi2DeSerializeFMUstate");
    NapSerHeader h;
    NapData d;
    if (!serializedState || !FMUstate) {
        nap_log(c, fmi2Error, "fmi2DeSerializeFMUstate: NULL buffer or FMUstate pointer");
        return fmi2Error;
    }
    if (size != sizeof(NapSerHeader) + sizeof(NapData)) {
        nap_log(c, fmi2Error, "fmi2DeSerializeFMUstate: %zu bytes, expected %zu: not a serialized "
                "state of this FMU", size, sizeof(NapSerHeader) + sizeof(NapData));
        return fmi2Error;
    }
    memcpy(&h, serializedState, sizeof h);
    h.guid[sizeof h.guid - 1] = '\0';
    if (memcmp(h.magic, NAP_SER_MAGIC, 8) != 0 || h.version != NAP_SER_VERSION ||
        h.data_size != sizeof(NapData)) {
        nap_log(c, fmi2Error, "fmi2DeSerializeFMUstate: not a serialized state of this FMU "
                "(bad header)");
        return fmi2Error;
    }
    if (strcmp(h.guid, NAP_GUID) != 0) {
        nap_log(c, fmi2Error, "fmi2DeSerializeFMUstate: the state was serialized by another build "
                "(GUID %.40s, this build " NAP_GUID ")", h.guid);
        return fmi2Error;
    }
    memcpy(&d, serializedState + sizeof h, sizeof d);
    d.failmsg[sizeof d.failmsg - 1] = '\0';
    if (!(d.phase == PH_INSTANTIATED || d.phase == PH_INIT || d.phase == PH_STEP ||
          d.phase == PH_ERROR || d.phase == PH_TERMINATED)) {
        nap_log(c, fmi2Error, "fmi2DeSerializeFMUstate: corrupt state (phase %d)", d.phase);
        return fmi2Error;
    }
    NapState *s = (NapState *)*FMUstate;
    if (s && s->magic != NAP_STATE_MAGIC) {
        nap_log(c, fmi2Error, "fmi2DeSerializeFMUstate: *FMUstate is not a state of this FMU");
        return fmi2Error;
    }
    if (!s) {
        s = (NapState *)nap_alloc(&c->cb, 1, sizeof(NapState));
        if (!s) {
            nap_log(c, fmi2Error, "fmi2DeSerializeFMUstate: out of memory");
            return fmi2Error;
        }
        memset(s, 0, sizeof *s);
    }
    s->magic = NAP_STATE_MAGIC;
    s->d = d;
    *FMUstate = s;
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c_, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    CHECK_COMP(c, PH_ANY, "fmi2GetDirectionalDerivative");
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown;
    (void)dvUnknown;
    nap_log(c, fmi2Error, "fmi2GetDirectionalDerivative is not supported "
            "(providesDirectionalDerivative = false)");
    return fmi2Error;
}

/* ------------------------------------------------------------------------------------------ */
/* co-simulation                                                                              */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c_, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    CHECK_COMP(c, PH_ANY, "fmi2SetRealInputDerivatives");
    (void)vr; (void)nvr; (void)order; (void)value;
    nap_log(c, fmi2Error, "fmi2SetRealInputDerivatives is not supported (canInterpolateInputs = "
            "false)");
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c_, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[], fmi2Real value[]) {
    CHECK_COMP(c, PH_ANY, "fmi2GetRealOutputDerivatives");
    (void)vr; (void)nvr; (void)order; (void)value;
    nap_log(c, fmi2Error, "fmi2GetRealOutputDerivatives is not supported "
            "(maxOutputDerivativeOrder = 0)");
    return fmi2Error;
}

fmi2Status fmi2DoStep(fmi2Component c_, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    NapComp *c = (NapComp *)c_;
    char b1[40], b2[40], b3[40], b4[40];
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!c || c->magic != NAP_COMP_MAGIC) return fmi2Error;
    NapData *d = &c->d;
    const double t = currentCommunicationPoint, h = communicationStepSize;
    if (d->failed) {
        nap_log(c, fmi2Error, "doStep refused after an earlier error: %s", d->failmsg);
        return fmi2Error;
    }
    if (d->phase != PH_STEP) {
        phase_ok(c, PH_STEP, "fmi2DoStep (before fmi2ExitInitializationMode or after "
                 "fmi2Terminate)");
        return fmi2Error;
    }
    if (!(h > 0.0) || !isfinite(h)) {
        nap_log(c, fmi2Error, "doStep with step size %s at t = %s: must be > 0", fmtnum(h, b1),
                fmtnum(t, b2));
        return fmi2Error;
    }
    if (!isfinite(t)) {
        nap_log(c, fmi2Error, "doStep at t = %s: the communication point must be finite",
                fmtnum(t, b1));
        return fmi2Error;
    }
    for (int i = 0; i < NAP_NREAL; ++i)
        if (NAP_CAUSALITY[i] == NAP_INPUT && !isfinite(d->r[i])) {
            fail(c, "input '%s' = %s is not finite at t = %s", NAP_NAME[i], fmtnum(d->r[i], b1),
                 fmtnum(t, b2));
            return fmi2Error;
        }
    const double ratio = h / P(max_internal_step) - 1e-9;
    if (!(ratio <= NAP_MAX_SUBSTEPS)) {
        nap_log(c, fmi2Error, "doStep with h = %s s needs more than %g RK4 sub-steps of "
                "max_internal_step = %s s; increase max_internal_step", fmtnum(h, b1),
                NAP_MAX_SUBSTEPS, fmtnum(P(max_internal_step), b2));
        return fmi2Error;
    }
    /* saturation (AuvPlant._step) */
    static const int VR_TAU[5] = {VR_tau_X, VR_tau_Y, VR_tau_Z, VR_tau_M, VR_tau_N};
    static const int VR_TAU_MAX[5] = {VR_tau_X_max, VR_tau_Y_max, VR_tau_Z_max, VR_tau_M_max,
                                      VR_tau_N_max};
    static const int VR_DIST[5] = {VR_dist_x, VR_dist_y, VR_dist_z, VR_dist_theta, VR_dist_psi};
    double tau[5], dist[5];
    for (int i = 0; i < 5; ++i) {
        const double lim = d->r[VR_TAU_MAX[i]], val = d->r[VR_TAU[i]];
        tau[i] = val > lim ? lim : (val < -lim ? -lim : val);
        dist[i] = d->r[VR_DIST[i]];
    }
    const double cs = P(current_speed), cd = P(current_direction);
    double nsub_d = ceil(ratio);
    if (nsub_d < 1.0) nsub_d = 1.0;
    const long nsub = (long)nsub_d;
    const double hs = h / (double)nsub;
    const double thmax = P(theta_max);
    double eta[5], nu[5];
    memcpy(eta, d->eta, sizeof eta);
    memcpy(nu, d->nu, sizeof nu);
    for (long k = 0; k < nsub; ++k) {
        rk4_step(d, eta, nu, tau, dist, cs, cd, hs);
        if (!(fabs(eta[3]) < thmax)) {
            memcpy(d->eta, eta, sizeof eta);
            memcpy(d->nu, nu, sizeof nu);
            fail(c, "t = %s: |theta| = %.6g rad reached theta_max = %s at t = %.6g s (kinematics "
                 "singular at pi/2, SPEC §1)", fmtnum(t, b1), fabs(eta[3]), fmtnum(thmax, b2),
                 t + (double)(k + 1) * hs);
            return fmi2Error;
        }
    }
    for (int i = 0; i < 5; ++i)
        if (!isfinite(eta[i]) || !isfinite(nu[i])) {
            fail(c, "t = %s: state became non-finite during [%s, %s] s", fmtnum(t, b1),
                 fmtnum(t, b3), fmtnum(t + h, b4));
            return fmi2Error;
        }
    memcpy(d->eta, eta, sizeof eta);
    memcpy(d->nu, nu, sizeof nu);
    publish(d);
    d->time = t + h;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c_) {
    CHECK_COMP(c, PH_ANY, "fmi2CancelStep");
    nap_log(c, fmi2Error, "fmi2CancelStep: doStep is synchronous here (it never returns "
            "fmi2Pending); nothing to cancel");
    return fmi2Error;
}

#define STATUS_MASK (PH_STEP | PH_ERROR | PH_TERMINATED)

fmi2Status fmi2GetStatus(fmi2Component c_, const fmi2StatusKind s, fmi2Status *value) {
    CHECK_COMP(c, STATUS_MASK, "fmi2GetStatus");
    (void)value;
    nap_log(c, fmi2Discard, "fmi2GetStatus(%d): not available (doStep is synchronous and never "
            "returns fmi2Pending)", (int)s);
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component c_, const fmi2StatusKind s, fmi2Real *value) {
    CHECK_COMP(c, STATUS_MASK, "fmi2GetRealStatus");
    if (s == fmi2LastSuccessfulTime && value) {
        *value = c->d.time;
        return fmi2OK;
    }
    nap_log(c, fmi2Discard, "fmi2GetRealStatus(%d): only fmi2LastSuccessfulTime is available",
            (int)s);
    return fmi2Discard;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c_, const fmi2StatusKind s, fmi2Integer *value) {
    CHECK_COMP(c, STATUS_MASK, "fmi2GetIntegerStatus");
    (void)value;
    nap_log(c, fmi2Discard, "fmi2GetIntegerStatus(%d): not available", (int)s);
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c_, const fmi2StatusKind s, fmi2Boolean *value) {
    CHECK_COMP(c, STATUS_MASK, "fmi2GetBooleanStatus");
    if (s == fmi2Terminated && value) {
        *value = fmi2False;   /* the slave never asks to end the simulation */
        return fmi2OK;
    }
    nap_log(c, fmi2Discard, "fmi2GetBooleanStatus(%d): only fmi2Terminated is available", (int)s);
    return fmi2Discard;
}

fmi2Status fmi2GetStringStatus(fmi2Component c_, const fmi2StatusKind s, fmi2String *value) {
    CHECK_COMP(c, STATUS_MASK, "fmi2GetStringStatus");
    (void)value;
    nap_log(c, fmi2Discard, "fmi2GetStringStatus(%d): not available (no asynchronous doStep)",
            (int)s);
    return fmi2Discard;
}
