/* Two tiny FMI 2.0 co-simulation FMUs for the master's input-derivative tests (issue 12 item 2).
 *
 * -DSINE_SOURCE: output y = a*sin(w*t) (no feedthrough, maxOutputDerivativeOrder = 1;
 *   fmi2GetRealOutputDerivatives(order 1) = a*w*cos(w*t)); output n_der counts those calls.
 * otherwise (Integrator): input u, output x = integral of u (no feedthrough,
 *   canInterpolateInputs = true). doStep integrates u(t) = u_k + du_k*(t - t_k) exactly:
 *   x += u_k*h + du_k*h^2/2. fmi2SetReal of u resets du to 0 (a value without a derivative is
 *   held); output n_set counts fmi2SetRealInputDerivatives calls.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"

typedef struct {
    double t, a, w, u, du, x, n_der, n_set;
} Comp;

#ifdef SINE_SOURCE
enum { VR_Y = 0, VR_A = 1, VR_W = 2, VR_NDER = 3 };
#else
enum { VR_U = 0, VR_X = 1, VR_NSET = 2 };
#endif

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean l, size_t n, const fmi2String x[]) {
    (void)c; (void)l; (void)n; (void)x; return fmi2OK;
}
fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String loc,
                              const fmi2CallbackFunctions *cb, fmi2Boolean vis, fmi2Boolean log) {
    (void)name; (void)type; (void)guid; (void)loc; (void)cb; (void)vis; (void)log;
    Comp *c = calloc(1, sizeof(Comp));
    c->a = 1.0; c->w = 1.0;
    return c;
}
void fmi2FreeInstance(fmi2Component c) { free(c); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real t0,
                               fmi2Boolean sd, fmi2Real t1) {
    (void)td; (void)tol; (void)sd; (void)t1; ((Comp *)c)->t = t0; return fmi2OK;
}
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2GetReal(fmi2Component cc, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    Comp *c = cc;
    for (size_t i = 0; i < n; i++) {
        switch (vr[i]) {
#ifdef SINE_SOURCE
        case VR_Y: v[i] = c->a * sin(c->w * c->t); break;
        case VR_A: v[i] = c->a; break;
        case VR_W: v[i] = c->w; break;
        case VR_NDER: v[i] = c->n_der; break;
#else
        case VR_U: v[i] = c->u; break;
        case VR_X: v[i] = c->x; break;
        case VR_NSET: v[i] = c->n_set; break;
#endif
        default: return fmi2Error;
        }
    }
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component cc, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    Comp *c = cc;
    for (size_t i = 0; i < n; i++) {
        switch (vr[i]) {
#ifdef SINE_SOURCE
        case VR_A: c->a = v[i]; break;
        case VR_W: c->w = v[i]; break;
#else
        case VR_U: c->u = v[i]; c->du = 0.0; break;
#endif
        default: return fmi2Error;
        }
    }
    return fmi2OK;
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) {
    (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) {
    (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
    (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK;
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) {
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
    (void)c; (void)s; (void)b; (void)n; return fmi2Error;
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz,
                                        const fmi2Real dv[], fmi2Real dz[]) {
    (void)c; (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz; return fmi2Error;
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component cc, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real v[]) {
#ifdef SINE_SOURCE
    (void)cc; (void)vr; (void)n; (void)order; (void)v; return fmi2Error;
#else
    Comp *c = cc;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] != VR_U || order[i] != 1) return fmi2Error;
        c->du = v[i];
    }
    c->n_set += 1.0;
    return fmi2OK;
#endif
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component cc, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real v[]) {
#ifdef SINE_SOURCE
    Comp *c = cc;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] != VR_Y || order[i] != 1) return fmi2Error;
        v[i] = c->a * c->w * cos(c->w * c->t);
    }
    c->n_der += 1.0;
    return fmi2OK;
#else
    (void)cc; (void)vr; (void)n; (void)order; (void)v; return fmi2Error;
#endif
}
fmi2Status fmi2DoStep(fmi2Component cc, fmi2Real t, fmi2Real h, fmi2Boolean noSet) {
    Comp *c = cc;
    (void)noSet;
#ifndef SINE_SOURCE
    c->x += c->u * h + 0.5 * c->du * h * h;
#endif
    c->t = t + h;
    return fmi2OK;
}
fmi2Status fmi2CancelStep(fmi2Component c) { (void)c; return fmi2Error; }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *v) {
    (void)c; (void)s; (void)v; return fmi2Error;
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *v) {
    (void)c; (void)s; (void)v; return fmi2Error;
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *v) {
    (void)c; (void)s; (void)v; return fmi2Error;
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *v) {
    (void)c; (void)s; (void)v; return fmi2Error;
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *v) {
    (void)c; (void)s; (void)v; return fmi2Error;
}
