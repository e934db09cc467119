/* Test fixture: a "third-party" AUV plant in plain C (FMI 2.0 co-simulation), written without any
 * code of this project, with the FMU-CONTRACT interface (tau_*, dist_*, current_* inputs; eta, nu,
 * eta_dot outputs) but a model structure different from the REMUS 100 of AuvPlant:
 *
 *   diagonal mass          M = diag(m_u, m_v, m_w, I_q, I_r)   (no off-diagonal added mass)
 *   linear damping         d_u u, d_v v, d_w w, d_q q, d_r r    (+ one quadratic surge drag)
 *   no Coriolis / centripetal terms, no lift
 *   restoring              neutrally buoyant (no heave force), pitch moment -BG_W sin(theta)
 *   current                ignored (the inputs exist so scenarios can set them)
 *
 *   M nu_dot = tau - D(nu) nu - g(eta) ;  nu_dot += J^-1 dist  (dist adds to eta_ddot, contract)
 *   eta_dot  = J(eta) nu                 (5-DOF kinematics, roll = 0; SPEC §1)
 *
 * Classical RK4 with sub-steps <= max_internal_step; |theta| >= theta_max is an fmi2Error.
 * Value references: see VR_* below and the modelDescription written by tests/test_plant_mismatch.py.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"

enum {
    VR_TAU = 0,        /* 0..4   tau_X tau_Y tau_Z tau_M tau_N           input  */
    VR_DIST = 5,       /* 5..9   dist_x .. dist_psi                      input  */
    VR_CUR = 10,       /* 10, 11 current_speed current_direction        input  */
    VR_ETA = 12,       /* 12..16 x y z theta psi                         output */
    VR_NU = 17,        /* 17..21 u v w q r                               output */
    VR_ETADOT = 22,    /* 22..26 x_dot .. psi_dot                        output */
    VR_INIT = 27,      /* 27..36 x0 .. r0                                parameter */
    VR_PAR = 37,       /* 37..   m_u m_v m_w I_q I_r d_u d_v d_w d_q d_r c_uu BG_W max_internal_step theta_max */
    N_PAR = 14,
    N_VR = 37 + 14
};

static const double PAR_DEFAULT[N_PAR] = {
    32.0, 62.0, 62.0, 9.0, 9.0,          /* mass and inertia: kg, kg, kg, kg m2, kg m2 */
    8.0, 60.0, 60.0, 12.0, 12.0,         /* linear damping: kg/s, kg/s, kg/s, kg m2/s, kg m2/s */
    2.0,                                 /* quadratic surge drag coefficient, kg/m */
    6.0,                                 /* BG * W, N m */
    0.01, 1.2                            /* max_internal_step s, theta_max rad */
};

typedef struct {
    double v[N_VR];
    double state[10];          /* eta (5), nu (5) */
    double time;
    int initialized;
    fmi2CallbackFunctions cb;
    char name[64];
} Comp;

static void logmsg(Comp *c, fmi2Status st, const char *msg) {
    /* the message is the format string (no %): some hosts do not expand varargs */
    if (c->cb.logger) c->cb.logger(c->cb.componentEnvironment, c->name, st, "logError", msg);
}

static void deriv(const Comp *c, const double *s, double *ds) {
    const double *P = c->v + VR_PAR, *tau = c->v + VR_TAU, *d = c->v + VR_DIST;
    double th = s[3], ps = s[4], u = s[5], v = s[6], w = s[7], q = s[8], r = s[9];
    double ct = cos(th), st = sin(th), cp = cos(ps), sp = sin(ps);
    /* kinematics eta_dot = J nu */
    ds[0] = cp * ct * u - sp * v + cp * st * w;
    ds[1] = sp * ct * u + cp * v + sp * st * w;
    ds[2] = -st * u + ct * w;
    ds[3] = q;
    ds[4] = r / ct;
    /* dynamics, diagonal M, linear damping, pitch restoring only */
    double nd[5];
    nd[0] = (tau[0] - P[5] * u - P[10] * u * fabs(u)) / P[0];
    nd[1] = (tau[1] - P[6] * v) / P[1];
    nd[2] = (tau[2] - P[7] * w) / P[2];
    nd[3] = (tau[3] - P[8] * q - P[11] * st) / P[3];
    nd[4] = (tau[4] - P[9] * r) / P[4];
    /* + J^-1 dist: R^T on the linear part, diag(1, cos theta) on the angles */
    nd[0] += cp * ct * d[0] + sp * ct * d[1] - st * d[2];
    nd[1] += -sp * d[0] + cp * d[1];
    nd[2] += cp * st * d[0] + sp * st * d[1] + ct * d[2];
    nd[3] += d[3];
    nd[4] += ct * d[4];
    memcpy(ds + 5, nd, sizeof nd);
}

static void publish(Comp *c) {
    double ds[10];
    memcpy(c->v + VR_ETA, c->state, 10 * sizeof(double));
    deriv(c, c->state, ds);
    memcpy(c->v + VR_ETADOT, ds, 5 * sizeof(double));
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {
    (void)c; (void)on; (void)n; (void)cat; return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String loc,
                              const fmi2CallbackFunctions *cb, fmi2Boolean vis, fmi2Boolean log) {
    (void)guid; (void)loc; (void)vis; (void)log;
    if (type != fmi2CoSimulation) return NULL;
    Comp *c = calloc(1, sizeof(Comp));
    if (!c) return NULL;
    if (cb) c->cb = *cb;
    snprintf(c->name, sizeof c->name, "%s", name ? name : "plant");
    memcpy(c->v + VR_PAR, PAR_DEFAULT, sizeof PAR_DEFAULT);
    return c;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real t0,
                               fmi2Boolean stopDef, fmi2Real stop) {
    (void)tolDef; (void)tol; (void)stopDef; (void)stop;
    ((Comp *)c)->time = t0;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2ExitInitializationMode(fmi2Component cc) {
    Comp *c = cc;
    for (int i = 0; i < N_PAR; i++)
        if (!isfinite(c->v[VR_PAR + i]) || (i < 5 && c->v[VR_PAR + i] <= 0)) {
            logmsg(c, fmi2Error, "invalid parameter");
            return fmi2Error;
        }
    memcpy(c->state, c->v + VR_INIT, 10 * sizeof(double));
    c->initialized = 1;
    publish(c);
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2Reset(fmi2Component cc) {
    Comp *c = cc;
    memset(c->v, 0, sizeof c->v);
    memcpy(c->v + VR_PAR, PAR_DEFAULT, sizeof PAR_DEFAULT);
    c->initialized = 0;
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component cc, const fmi2ValueReference vr[], size_t n, fmi2Real val[]) {
    Comp *c = cc;
    if (!c->initialized) publish(c);    /* outputs in initialization mode: the initial state */
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_VR) return fmi2Error;
        val[i] = c->v[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component cc, const fmi2ValueReference vr[], size_t n, const fmi2Real val[]) {
    Comp *c = cc;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_VR) return fmi2Error;
        c->v[vr[i]] = val[i];
        if (!c->initialized && vr[i] >= VR_INIT && vr[i] < VR_INIT + 10)
            c->state[vr[i] - VR_INIT] = val[i];
    }
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component cc, fmi2Real t, fmi2Real h, fmi2Boolean noSet) {
    Comp *c = cc;
    (void)noSet;
    if (!c->initialized || !(h > 0)) return fmi2Error;
    double hmax = c->v[VR_PAR + 12];
    int n = (int)ceil(h / hmax - 1e-9);
    if (n < 1) n = 1;
    double dt = h / n, *s = c->state, k1[10], k2[10], k3[10], k4[10], tmp[10];
    for (int i = 0; i < n; i++) {
        deriv(c, s, k1);
        for (int j = 0; j < 10; j++) tmp[j] = s[j] + 0.5 * dt * k1[j];
        deriv(c, tmp, k2);
        for (int j = 0; j < 10; j++) tmp[j] = s[j] + 0.5 * dt * k2[j];
        deriv(c, tmp, k3);
        for (int j = 0; j < 10; j++) tmp[j] = s[j] + dt * k3[j];
        deriv(c, tmp, k4);
        for (int j = 0; j < 10; j++) s[j] += dt / 6.0 * (k1[j] + 2 * k2[j] + 2 * k3[j] + k4[j]);
    }
    c->time = t + h;
    for (int j = 0; j < 10; j++)
        if (!isfinite(s[j])) { logmsg(c, fmi2Error, "non-finite state (diverged)"); return fmi2Error; }
    if (fabs(s[3]) >= c->v[VR_PAR + 13]) {
        logmsg(c, fmi2Error, "abs(theta) reached theta_max (kinematics singular at pi/2)");
        return fmi2Error;
    }
    publish(c);
    return fmi2OK;
}

/* not supported (canGetAndSetFMUstate = false, no derivatives) */
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
    (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) {
    (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) {
    (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) {
    (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) {
    (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {
    (void)c; (void)s; (void)n; return fmi2Error;
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    (void)c; (void)s; (void)b; (void)n; return fmi2Error;
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) {
    (void)c; (void)b; (void)n; (void)s; return fmi2Error;
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz,
                                        const fmi2Real dv[], fmi2Real dz[]) {
    (void)c; (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz; return fmi2Error;
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer o[], const fmi2Real v[]) {
    (void)c; (void)vr; (void)n; (void)o; (void)v; return fmi2Error;
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer o[], fmi2Real v[]) {
    (void)c; (void)vr; (void)n; (void)o; (void)v; return fmi2Error;
}
fmi2Status fmi2CancelStep(fmi2Component c) { (void)c; return fmi2Error; }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) {
    (void)c; (void)k; (void)v; return fmi2Error;
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) {
    (void)c; (void)k; (void)v; return fmi2Error;
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) {
    (void)c; (void)k; (void)v; return fmi2Error;
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) {
    (void)c; (void)k; (void)v; return fmi2Error;
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) {
    (void)c; (void)k; (void)v; return fmi2Error;
}
