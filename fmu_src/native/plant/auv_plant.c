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
 * multiply-add) so that every product and sum is rounded as in Python.  cos/sin of theta and psi
 * are computed once per RK4 stage (Trig) and those of the current direction once per doStep
 * (Current), where vehicle.py calls them again in each function: the same values, so the same
 * results bit for bit, with 4 libm calls per stage instead of up to 16.
 *
 *     M nu_r_dot = tau_sat + F(nu_r, theta),   nu_r = nu - nu_c(eta)
 *     nu_dot     = nu_r_dot + nu_c_dot + J(eta)^-1 dist
 *     eta_dot    = J(eta) nu
 *
 * integrated by classical RK4 with nsub = max(1, ceil(h / max_internal_step - 1e-9)) equal
 * sub-steps per doStep, inputs held over the step (zero-order hold); |theta| >= theta_max is an
 * error (fmi2Error, logged with the time), never a crash.
 *
 * Input derivatives (canInterpolateInputs, issue 12): an order-1 derivative of dist_* set with
 * fmi2SetRealInputDerivatives after the value makes the disturbance a ramp over the step,
 * dist(t) = dist(t_k) + dist_dot (t - t_k) at every RK4 stage time; setting the value again
 * without a derivative resets it to 0 (held).  Without derivatives the operations are exactly
 * the zero-order-hold ones above.  Other inputs are always held (a derivative for them answers
 * fmi2Warning and is ignored).
 *
 * The FMI 2.0 API is common/fmi2_slave.c; this file supplies the model hooks.  The variables
 * (names, value references, start values) come from the generated header auv_plant_vars.h
 * (fmu_src/native/generate.py, from the pythonfmu AuvPlant).
 */
#include <math.h>

#include "linalg5.h"    /* inv5, sym_positive_definite (fmu_src/native/common) */
#include "kinematics5.h" /* Trig5, J, J^-1, the current in the body frame (common) */
#include <string.h>

#include "fmi2_slave.h"
#include "auv_plant_vars.h"

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

#define NAP_MAX_SUBSTEPS 1.0e9   /* refuse a doStep that would need more RK4 sub-steps */

/* the model's part of the FMU state */
typedef struct {
    double eta[5], nu[5];       /* integrated state */
    double Minv[5][5];          /* M^-1, computed at exitInitializationMode */
    double m;                   /* W / g */
} PlantData;

/* ------------------------------------------------------------------------------------------ */
/* the model: same operations, same order as fmu_src/pppmath/vehicle.py                        */

#define P(name) (s->r[IR_##name])

/* F(nu_r, theta) (vehicle.Vehicle.forces); st, ct: sin and cos of theta */
static void forces(const Fmi2Slave *s, const double nu_r[5], double st, double ct, double F[5]) {
    const double m = ((const PlantData *)s->data)->m;
    const double u = nu_r[0], v = nu_r[1], w = nu_r[2], q = nu_r[3], r = nu_r[4];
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
static void derivatives(const Fmi2Slave *s, const double eta[5], const double nu[5],
                        const double tau[5], const double dist[5], const Current5 *cur,
                        double eta_dot[5], double nu_dot[5]) {
    double c[6], nu_r[5], F[5], rhs[5];
    const Trig5 g = trig5_of(eta);
    current5_body(&g, nu, cur, c);
    nu_r[0] = nu[0] - c[0];
    nu_r[1] = nu[1] - c[1];
    nu_r[2] = nu[2] - c[2];
    nu_r[3] = nu[3];
    nu_r[4] = nu[4];
    forces(s, nu_r, g.st, g.ct, F);
    for (int i = 0; i < 5; ++i) rhs[i] = tau[i] + F[i];
    for (int i = 0; i < 5; ++i) {
        const double *Mi = ((const PlantData *)s->data)->Minv[i];
        nu_dot[i] = Mi[0] * rhs[0] + Mi[1] * rhs[1] + Mi[2] * rhs[2] + Mi[3] * rhs[3]
                    + Mi[4] * rhs[4];
    }
    nu_dot[0] += c[3];
    nu_dot[1] += c[4];
    nu_dot[2] += c[5];
    if (dist[0] != 0.0 || dist[1] != 0.0 || dist[2] != 0.0 || dist[3] != 0.0 || dist[4] != 0.0) {
        double jd[5];
        j5inv_apply(&g, dist, jd);
        for (int i = 0; i < 5; ++i) nu_dot[i] += jd[i];
    }
    j5_apply(&g, nu, eta_dot);
}

/* one classical RK4 step of length h (vehicle.Vehicle.rk4_step), in place; the disturbance is
 * d1 at the start, d2 at the midpoint and d4 at the end of the step (all the same array without
 * input derivatives: then the operations are exactly those of vehicle.py) */
static void rk4_step(const Fmi2Slave *s, double eta[5], double nu[5], const double tau[5],
                     const double d1[5], const double d2[5], const double d4[5],
                     const Current5 *cur, double h) {
    double k1e[5], k1n[5], k2e[5], k2n[5], k3e[5], k3n[5], k4e[5], k4n[5];
    double e[5], n[5];
    const double h2 = 0.5 * h;
    derivatives(s, eta, nu, tau, d1, cur, k1e, k1n);
    for (int i = 0; i < 5; ++i) { e[i] = eta[i] + h2 * k1e[i]; n[i] = nu[i] + h2 * k1n[i]; }
    derivatives(s, e, n, tau, d2, cur, k2e, k2n);
    for (int i = 0; i < 5; ++i) { e[i] = eta[i] + h2 * k2e[i]; n[i] = nu[i] + h2 * k2n[i]; }
    derivatives(s, e, n, tau, d2, cur, k3e, k3n);
    for (int i = 0; i < 5; ++i) { e[i] = eta[i] + h * k3e[i]; n[i] = nu[i] + h * k3n[i]; }
    derivatives(s, e, n, tau, d4, cur, k4e, k4n);
    const double h6 = h / 6.0;
    for (int i = 0; i < 5; ++i) {
        eta[i] = eta[i] + h6 * (k1e[i] + 2.0 * k2e[i] + 2.0 * k3e[i] + k4e[i]);
        nu[i] = nu[i] + h6 * (k1n[i] + 2.0 * k2n[i] + 2.0 * k3n[i] + k4n[i]);
    }
}

/* M = M_RB + M_A (vehicle.mass_matrix) */
static void mass_matrix(const Fmi2Slave *s, double M[5][5]) {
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



/* state -> outputs (AuvPlant._publish) */
static void publish(Fmi2Slave *s) {
    static const int IR_ETA[5] = {IR_x, IR_y, IR_z, IR_theta, IR_psi};
    static const int IR_NU[5] = {IR_u, IR_v, IR_w, IR_q, IR_r};
    static const int IR_ETA_DOT[5] = {IR_x_dot, IR_y_dot, IR_z_dot, IR_theta_dot, IR_psi_dot};
    const PlantData *d = (const PlantData *)s->data;
    double ed[5];
    const Trig5 g = trig5_of(d->eta);
    j5_apply(&g, d->nu, ed);
    for (int i = 0; i < 5; ++i) {
        s->r[IR_ETA[i]] = d->eta[i];
        s->r[IR_NU[i]] = d->nu[i];
        s->r[IR_ETA_DOT[i]] = ed[i];
    }
}

static void load_initial_state(Fmi2Slave *s) {
    static const int IR_ETA0[5] = {IR_x0, IR_y0, IR_z0, IR_theta0, IR_psi0};
    static const int IR_NU0[5] = {IR_u0, IR_v0, IR_w0, IR_q0, IR_r0};
    PlantData *d = (PlantData *)s->data;
    for (int i = 0; i < 5; ++i) {
        d->eta[i] = s->r[IR_ETA0[i]];
        d->nu[i] = s->r[IR_NU0[i]];
    }
}

static const int IR_TAU_MAX[5] = {IR_tau_X_max, IR_tau_Y_max, IR_tau_Z_max, IR_tau_M_max,
                                  IR_tau_N_max};

/* parameter validation (AuvPlant._initialize, VehicleParams.problems); 1 if ok */
static int plant_validate(Fmi2Slave *s, char *msg, size_t size) {
    char b1[40], b2[40], b3[40], b4[40];
    for (int i = 0; i < FMI2_NREAL; ++i) {
        const Fmi2Var *v = fmi2_real_var(s, (unsigned)i);
        if (v->causality != FMI2_PARAMETER || isfinite(s->r[i])) continue;
        const int initial = i >= IR_x0 && i <= IR_r0;
        fmi2_add_problem(msg, size, "%sparameter %s = %s is not finite",
                         initial ? "initial state " : "", v->name, fmi2_fmtnum(s->r[i], b1));
    }
    if (msg[0]) return 0;
    if (!(P(W) > 0.0)) fmi2_add_problem(msg, size, "parameter W = %s N must be > 0", fmi2_fmtnum(P(W), b1));
    if (!(P(g) > 0.0)) fmi2_add_problem(msg, size, "parameter g = %s m/s2 must be > 0", fmi2_fmtnum(P(g), b1));
    if (!(P(Iy) > 0.0)) fmi2_add_problem(msg, size, "parameter Iy = %s kg.m2 must be > 0", fmi2_fmtnum(P(Iy), b1));
    if (!(P(Iz) > 0.0)) fmi2_add_problem(msg, size, "parameter Iz = %s kg.m2 must be > 0", fmi2_fmtnum(P(Iz), b1));
    if (!msg[0]) {
        double M[5][5];
        mass_matrix(s, M);
        static const struct { int row; const char *expr; int idx; } diag[5] = {
            {0, "W/g - X_udot", IR_X_udot}, {1, "W/g - Y_vdot", IR_Y_vdot},
            {2, "W/g - Z_wdot", IR_Z_wdot}, {3, "Iy - M_qdot", IR_M_qdot},
            {4, "Iz - N_rdot", IR_N_rdot}};
        int diag_bad = 0;
        for (int k = 0; k < 5; ++k) {
            const double v = M[diag[k].row][diag[k].row];
            if (!(v > 0.0)) {
                diag_bad = 1;
                fmi2_add_problem(msg, size, "mass matrix M = M_RB + M_A is not positive definite: "
                                 "M[%d][%d] = %s = %s <= 0 (parameter %s = %s)", k, k,
                                 diag[k].expr, fmi2_fmtnum(v, b1),
                                 fmi2_real_var(s, (unsigned)diag[k].idx)->name,
                                 fmi2_fmtnum(s->r[diag[k].idx], b2));
            }
        }
        if (!diag_bad && !sym_positive_definite(M))
            fmi2_add_problem(msg, size, "mass matrix M = M_RB + M_A is not positive definite "
                             "(check the coupling parameters z_G, Y_rdot, N_vdot, Z_qdot, M_wdot "
                             "against the diagonal W/g - X_udot, W/g - Y_vdot, W/g - Z_wdot, "
                             "Iy - M_qdot, Iz - N_rdot)");
    }
    const double thmax = P(theta_max);
    if (!(0.0 < thmax && thmax < M_PI / 2))
        fmi2_add_problem(msg, size, "parameter theta_max = %s must lie in (0, pi/2) (SPEC §1)",
                         fmi2_fmtnum(thmax, b1));
    for (int i = 0; i < 5; ++i)
        if (!(s->r[IR_TAU_MAX[i]] > 0.0))
            fmi2_add_problem(msg, size, "parameter %s = %s must be > 0",
                             fmi2_real_var(s, (unsigned)IR_TAU_MAX[i])->name,
                             fmi2_fmtnum(s->r[IR_TAU_MAX[i]], b1));
    if (!(P(max_internal_step) > 0.0))
        fmi2_add_problem(msg, size, "parameter max_internal_step = %s s must be > 0",
                         fmi2_fmtnum(P(max_internal_step), b1));
    if (!msg[0] && !(fabs(P(theta0)) < thmax))
        fmi2_add_problem(msg, size, "parameter theta0 = %s: |theta| = %s rad reached theta_max = "
                         "%s at t = %s s (kinematics singular at pi/2, SPEC §1)",
                         fmi2_fmtnum(P(theta0), b1), fmi2_fmtnum(fabs(P(theta0)), b2),
                         fmi2_fmtnum(thmax, b3), fmi2_fmtnum(s->core->start_time, b4));
    return msg[0] == '\0';
}

/* exitInitializationMode after validate: M^-1, initial state, outputs */
static fmi2Status plant_initialize(Fmi2Slave *s) {
    PlantData *d = (PlantData *)s->data;
    double M[5][5];
    mass_matrix(s, M);
    if (!inv5(M, d->Minv))
        return fmi2_fail(s, "initialization failed: the mass matrix M = M_RB + M_A is singular");
    d->m = P(W) / P(g);
    load_initial_state(s);
    publish(s);
    return fmi2OK;
}

/* initialization mode: the outputs follow the initial-state parameters (InitialUnknowns) */
static void plant_preview(Fmi2Slave *s) {
    load_initial_state(s);
    publish(s);
}

static int plant_interpolates(const Fmi2Var *v) {
    return v->vr == VR_dist_x || v->vr == VR_dist_y || v->vr == VR_dist_z ||
           v->vr == VR_dist_theta || v->vr == VR_dist_psi;
}

static fmi2Status plant_step(Fmi2Slave *s, double t, double h) {
    PlantData *d = (PlantData *)s->data;
    char b1[40], b2[40], b3[40], b4[40];
    const double ratio = h / P(max_internal_step) - 1e-9;
    if (!(ratio <= NAP_MAX_SUBSTEPS)) {
        fmi2_log(s, fmi2Error, "doStep with h = %s s needs more than %g RK4 sub-steps of "
                 "max_internal_step = %s s; increase max_internal_step", fmi2_fmtnum(h, b1),
                 NAP_MAX_SUBSTEPS, fmi2_fmtnum(P(max_internal_step), b2));
        return fmi2Error;
    }
    /* saturation (AuvPlant._step) */
    static const int IR_TAU[5] = {IR_tau_X, IR_tau_Y, IR_tau_Z, IR_tau_M, IR_tau_N};
    static const int IR_DIST[5] = {IR_dist_x, IR_dist_y, IR_dist_z, IR_dist_theta, IR_dist_psi};
    double tau[5], dist[5], ddot[5];
    int ramp = 0;
    for (int i = 0; i < 5; ++i) {
        const double lim = s->r[IR_TAU_MAX[i]], val = s->r[IR_TAU[i]];
        tau[i] = val > lim ? lim : (val < -lim ? -lim : val);
        dist[i] = s->r[IR_DIST[i]];
        ddot[i] = s->rder[IR_DIST[i]];
        if (ddot[i] != 0.0) ramp = 1;
    }
    const Current5 cur = current5_of(P(current_speed), P(current_direction));
    double nsub_d = ceil(ratio);
    if (nsub_d < 1.0) nsub_d = 1.0;
    const long nsub = (long)nsub_d;
    const double hs = h / (double)nsub;
    const double thmax = P(theta_max);
    double eta[5], nu[5];
    memcpy(eta, d->eta, sizeof eta);
    memcpy(nu, d->nu, sizeof nu);
    for (long k = 0; k < nsub; ++k) {
        if (!ramp) {
            rk4_step(s, eta, nu, tau, dist, dist, dist, &cur, hs);
        } else {                /* dist(t_k + tau) = dist + ddot tau at the RK4 stage times */
            const double t1 = (double)k * hs, t2 = t1 + 0.5 * hs, t4 = t1 + hs;
            double d1[5], d2[5], d4[5];
            for (int i = 0; i < 5; ++i) {
                d1[i] = dist[i] + ddot[i] * t1;
                d2[i] = dist[i] + ddot[i] * t2;
                d4[i] = dist[i] + ddot[i] * t4;
            }
            rk4_step(s, eta, nu, tau, d1, d2, d4, &cur, hs);
        }
        if (!(fabs(eta[3]) < thmax)) {
            memcpy(d->eta, eta, sizeof eta);
            memcpy(d->nu, nu, sizeof nu);
            return fmi2_fail(s, "t = %s: |theta| = %.6g rad reached theta_max = %s at t = %.6g s "
                             "(kinematics singular at pi/2, SPEC §1)", fmi2_fmtnum(t, b1),
                             fabs(eta[3]), fmi2_fmtnum(thmax, b2), t + (double)(k + 1) * hs);
        }
    }
    for (int i = 0; i < 5; ++i)
        if (!isfinite(eta[i]) || !isfinite(nu[i]))
            return fmi2_fail(s, "t = %s: state became non-finite during [%s, %s] s",
                             fmi2_fmtnum(t, b1), fmi2_fmtnum(t, b3), fmi2_fmtnum(t + h, b4));
    memcpy(d->eta, eta, sizeof eta);
    memcpy(d->nu, nu, sizeof nu);
    publish(s);
    return fmi2OK;
}

const Fmi2Model fmi2_model = {
    FMI2_GENERATED_FIELDS,
    .data_size = sizeof(PlantData),
    .validate = plant_validate,
    .initialize = plant_initialize,
    .preview = plant_preview,
    .do_step = plant_step,
    .interpolates_input = plant_interpolates,
};
