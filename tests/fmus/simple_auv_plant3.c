/* Test fixture: a "third-party" AUV plant as an FMI 3.0 Co-Simulation FMU, in plain C against the
 * standard's fmi3Functions.h only (no code of this project's FMU framework): the model of
 * tests/fmus/simple_auv_plant.c (diagonal mass, linear damping, no Coriolis, no lift, neutrally
 * buoyant, current ignored; classical RK4 with sub-steps <= max_internal_step), the same
 * arithmetic in the same order, so its outputs equal that FMI 2.0 plant's bit for bit.
 *
 * Value references (the modelDescription is written by tests/test_fmi3_thirdparty.py):
 *   0..4 tau_*, 5..9 dist_*, 10, 11 current_*      Float64 inputs
 *   12..16 x y z theta psi, 17..21 u v w q r,
 *   22..26 *_dot                                    Float64 outputs
 *   27..36 x0 .. r0, 37..50 the model parameters    Float64 parameters
 *   51 time                                         the independent variable
 * No event mode, no FMU state, no intermediate update; every other FMI 3.0 function answers
 * fmi3Error.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi3Functions.h"

enum {
    VR_TAU = 0, VR_DIST = 5, VR_CUR = 10, VR_ETA = 12, VR_NU = 17, VR_ETADOT = 22, VR_INIT = 27,
    VR_PAR = 37, N_PAR = 14, N_VR = 37 + 14, VR_TIME = N_VR
};

static const double PAR_DEFAULT[N_PAR] = {
    32.0, 62.0, 62.0, 9.0, 9.0, 8.0, 60.0, 60.0, 12.0, 12.0, 2.0, 6.0, 0.01, 1.2
};

typedef enum { INSTANTIATED, INIT_MODE, STEP_MODE, TERMINATED } Phase;

typedef struct {
    double v[N_VR];
    double state[10];
    double time;
    Phase phase;
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
} Plant;

static fmi3Status error(Plant *p, const char *msg) {
    if (p && p->log) p->log(p->env, fmi3Error, "logStatusError", msg);
    return fmi3Error;
}

static void deriv(const Plant *c, const double *s, double *ds) {
    const double *P = c->v + VR_PAR, *tau = c->v + VR_TAU, *d = c->v + VR_DIST;
    double th = s[3], ps = s[4], u = s[5], v = s[6], w = s[7], q = s[8], r = s[9];
    double ct = cos(th), st = sin(th), cp = cos(ps), sp = sin(ps);
    ds[0] = cp * ct * u - sp * v + cp * st * w;
    ds[1] = sp * ct * u + cp * v + sp * st * w;
    ds[2] = -st * u + ct * w;
    ds[3] = q;
    ds[4] = r / ct;
    double nd[5];
    nd[0] = (tau[0] - P[5] * u - P[10] * u * fabs(u)) / P[0];
    nd[1] = (tau[1] - P[6] * v) / P[1];
    nd[2] = (tau[2] - P[7] * w) / P[2];
    nd[3] = (tau[3] - P[8] * q - P[11] * st) / P[3];
    nd[4] = (tau[4] - P[9] * r) / P[4];
    nd[0] += cp * ct * d[0] + sp * ct * d[1] - st * d[2];
    nd[1] += -sp * d[0] + cp * d[1];
    nd[2] += cp * st * d[0] + sp * st * d[1] + ct * d[2];
    nd[3] += d[3];
    nd[4] += ct * d[4];
    memcpy(ds + 5, nd, sizeof nd);
}

static void publish(Plant *c) {
    double ds[10];
    memcpy(c->v + VR_ETA, c->state, 10 * sizeof(double));
    deriv(c, c->state, ds);
    memcpy(c->v + VR_ETADOT, ds, 5 * sizeof(double));
}

static void defaults(Plant *p) {
    memset(p->v, 0, sizeof p->v);
    memset(p->state, 0, sizeof p->state);
    memcpy(p->v + VR_PAR, PAR_DEFAULT, sizeof PAR_DEFAULT);
    p->phase = INSTANTIATED;
    p->time = 0.0;
}

/* ---------------------------------------------------------------------------------------- */

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance i, fmi3Boolean on, size_t n, const fmi3String c[]) {
    (void)i; (void)on; (void)n; (void)c;
    return fmi3OK;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token, fmi3String res,
                                         fmi3Boolean visible, fmi3Boolean logging,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturn,
                                         const fmi3ValueReference req[], size_t nreq,
                                         fmi3InstanceEnvironment env, fmi3LogMessageCallback log,
                                         fmi3IntermediateUpdateCallback upd) {
    (void)name; (void)token; (void)res; (void)visible; (void)logging; (void)earlyReturn;
    (void)req; (void)nreq; (void)upd;
    if (eventModeUsed) {
        if (log) log(env, fmi3Error, "logStatusError", "this plant has no event mode");
        return NULL;
    }
    Plant *p = calloc(1, sizeof *p);
    if (!p) return NULL;
    p->env = env;
    p->log = log;
    defaults(p);
    return p;
}

void fmi3FreeInstance(fmi3Instance i) { free(i); }

fmi3Status fmi3EnterInitializationMode(fmi3Instance i, fmi3Boolean tolDef, fmi3Float64 tol,
                                       fmi3Float64 t0, fmi3Boolean stopDef, fmi3Float64 stop) {
    Plant *p = i;
    (void)tolDef; (void)tol; (void)stopDef; (void)stop;
    if (p->phase != INSTANTIATED) return error(p, "fmi3EnterInitializationMode: wrong state");
    p->time = t0;
    p->phase = INIT_MODE;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance i) {
    Plant *p = i;
    if (p->phase != INIT_MODE) return error(p, "fmi3ExitInitializationMode: wrong state");
    for (int k = 0; k < N_PAR; k++)
        if (!isfinite(p->v[VR_PAR + k]) || (k < 5 && p->v[VR_PAR + k] <= 0))
            return error(p, "invalid parameter");
    memcpy(p->state, p->v + VR_INIT, 10 * sizeof(double));
    publish(p);
    p->phase = STEP_MODE;
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance i) {
    ((Plant *)i)->phase = TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance i) {
    defaults(i);
    return fmi3OK;
}

fmi3Status fmi3GetFloat64(fmi3Instance i, const fmi3ValueReference vr[], size_t nvr,
                          fmi3Float64 values[], size_t nValues) {
    Plant *p = i;
    if (nvr != nValues) return error(p, "fmi3GetFloat64: nValues != nValueReferences");
    if (p->phase == INIT_MODE) {          /* outputs in initialization mode: the initial state */
        memcpy(p->state, p->v + VR_INIT, 10 * sizeof(double));
        publish(p);
    }
    for (size_t k = 0; k < nvr; k++) {
        if (vr[k] == VR_TIME) values[k] = p->time;
        else if (vr[k] < N_VR) values[k] = p->v[vr[k]];
        else return error(p, "fmi3GetFloat64: unknown value reference");
    }
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance i, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Float64 values[], size_t nValues) {
    Plant *p = i;
    if (nvr != nValues) return error(p, "fmi3SetFloat64: nValues != nValueReferences");
    for (size_t k = 0; k < nvr; k++)
        if (vr[k] >= N_VR || (vr[k] >= VR_ETA && vr[k] < VR_INIT))
            return error(p, "fmi3SetFloat64: not an input or a parameter");
    for (size_t k = 0; k < nvr; k++) p->v[vr[k]] = values[k];
    return fmi3OK;
}

fmi3Status fmi3DoStep(fmi3Instance i, fmi3Float64 t, fmi3Float64 h, fmi3Boolean noSet,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    Plant *c = i;
    (void)noSet;
    *eventHandlingNeeded = fmi3False;
    *terminateSimulation = fmi3False;
    *earlyReturn = fmi3False;
    if (c->phase != STEP_MODE || !(h > 0)) return error(c, "fmi3DoStep: wrong state or step");
    double hmax = c->v[VR_PAR + 12];
    int n = (int)ceil(h / hmax - 1e-9);
    if (n < 1) n = 1;
    double dt = h / n, *s = c->state, k1[10], k2[10], k3[10], k4[10], tmp[10];
    for (int k = 0; k < n; k++) {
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
    *lastSuccessfulTime = c->time;
    for (int j = 0; j < 10; j++)
        if (!isfinite(s[j])) return error(c, "non-finite state (diverged)");
    if (fabs(s[3]) >= c->v[VR_PAR + 13])
        return error(c, "abs(theta) reached theta_max (kinematics singular at pi/2)");
    publish(c);
    return fmi3OK;
}

/* ---------------------------------------------------------------------------------------- */
/* everything else: not provided                                                             */

#define UNSUPPORTED(name, ...)                                                               \
    fmi3Status name(fmi3Instance instance, __VA_ARGS__) {                                   \
        return error(instance, #name ": not supported");                                    \
    }
#define UNSUPPORTED0(name)                                                                   \
    fmi3Status name(fmi3Instance instance) { return error(instance, #name ": not supported"); }
#define NO_TYPE(T, CT)                                                                       \
    UNSUPPORTED(fmi3Get##T, const fmi3ValueReference vr[], size_t n, CT v[], size_t nv)      \
    UNSUPPORTED(fmi3Set##T, const fmi3ValueReference vr[], size_t n, const CT v[], size_t nv)

fmi3Instance fmi3InstantiateModelExchange(fmi3String n, fmi3String t, fmi3String r, fmi3Boolean v,
                                          fmi3Boolean l, fmi3InstanceEnvironment e,
                                          fmi3LogMessageCallback m) {
    (void)n; (void)t; (void)r; (void)v; (void)l; (void)e; (void)m;
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String n, fmi3String t, fmi3String r,
                                               fmi3Boolean v, fmi3Boolean l,
                                               fmi3InstanceEnvironment e, fmi3LogMessageCallback m,
                                               fmi3ClockUpdateCallback c,
                                               fmi3LockPreemptionCallback lp,
                                               fmi3UnlockPreemptionCallback up) {
    (void)n; (void)t; (void)r; (void)v; (void)l; (void)e; (void)m; (void)c; (void)lp; (void)up;
    return NULL;
}

#pragma GCC diagnostic ignored "-Wunused-parameter"
UNSUPPORTED0(fmi3EnterEventMode)
NO_TYPE(Float32, fmi3Float32)
NO_TYPE(Int8, fmi3Int8)
NO_TYPE(UInt8, fmi3UInt8)
NO_TYPE(Int16, fmi3Int16)
NO_TYPE(UInt16, fmi3UInt16)
NO_TYPE(Int32, fmi3Int32)
NO_TYPE(UInt32, fmi3UInt32)
NO_TYPE(Int64, fmi3Int64)
NO_TYPE(UInt64, fmi3UInt64)
NO_TYPE(Boolean, fmi3Boolean)
NO_TYPE(String, fmi3String)
UNSUPPORTED(fmi3GetBinary, const fmi3ValueReference vr[], size_t n, size_t s[], fmi3Binary v[],
            size_t nv)
UNSUPPORTED(fmi3SetBinary, const fmi3ValueReference vr[], size_t n, const size_t s[],
            const fmi3Binary v[], size_t nv)
UNSUPPORTED(fmi3GetClock, const fmi3ValueReference vr[], size_t n, fmi3Clock v[])
UNSUPPORTED(fmi3SetClock, const fmi3ValueReference vr[], size_t n, const fmi3Clock v[])
UNSUPPORTED(fmi3GetNumberOfVariableDependencies, fmi3ValueReference vr, size_t *n)
UNSUPPORTED(fmi3GetVariableDependencies, fmi3ValueReference d, size_t e[], fmi3ValueReference i[],
            size_t ei[], fmi3DependencyKind k[], size_t n)
UNSUPPORTED(fmi3GetFMUState, fmi3FMUState *s)
UNSUPPORTED(fmi3SetFMUState, fmi3FMUState s)
UNSUPPORTED(fmi3FreeFMUState, fmi3FMUState *s)
UNSUPPORTED(fmi3SerializedFMUStateSize, fmi3FMUState s, size_t *n)
UNSUPPORTED(fmi3SerializeFMUState, fmi3FMUState s, fmi3Byte b[], size_t n)
UNSUPPORTED(fmi3DeserializeFMUState, const fmi3Byte b[], size_t n, fmi3FMUState *s)
UNSUPPORTED(fmi3GetDirectionalDerivative, const fmi3ValueReference u[], size_t nu,
            const fmi3ValueReference k[], size_t nk, const fmi3Float64 s[], size_t ns,
            fmi3Float64 r[], size_t nr)
UNSUPPORTED(fmi3GetAdjointDerivative, const fmi3ValueReference u[], size_t nu,
            const fmi3ValueReference k[], size_t nk, const fmi3Float64 s[], size_t ns,
            fmi3Float64 r[], size_t nr)
UNSUPPORTED0(fmi3EnterConfigurationMode)
UNSUPPORTED0(fmi3ExitConfigurationMode)
UNSUPPORTED(fmi3GetIntervalDecimal, const fmi3ValueReference vr[], size_t n, fmi3Float64 i[],
            fmi3IntervalQualifier q[])
UNSUPPORTED(fmi3GetIntervalFraction, const fmi3ValueReference vr[], size_t n, fmi3UInt64 c[],
            fmi3UInt64 r[], fmi3IntervalQualifier q[])
UNSUPPORTED(fmi3GetShiftDecimal, const fmi3ValueReference vr[], size_t n, fmi3Float64 s[])
UNSUPPORTED(fmi3GetShiftFraction, const fmi3ValueReference vr[], size_t n, fmi3UInt64 c[],
            fmi3UInt64 r[])
UNSUPPORTED(fmi3SetIntervalDecimal, const fmi3ValueReference vr[], size_t n, const fmi3Float64 i[])
UNSUPPORTED(fmi3SetIntervalFraction, const fmi3ValueReference vr[], size_t n, const fmi3UInt64 c[],
            const fmi3UInt64 r[])
UNSUPPORTED(fmi3SetShiftDecimal, const fmi3ValueReference vr[], size_t n, const fmi3Float64 s[])
UNSUPPORTED(fmi3SetShiftFraction, const fmi3ValueReference vr[], size_t n, const fmi3UInt64 c[],
            const fmi3UInt64 r[])
UNSUPPORTED0(fmi3EvaluateDiscreteStates)
UNSUPPORTED(fmi3UpdateDiscreteStates, fmi3Boolean *a, fmi3Boolean *b, fmi3Boolean *c,
            fmi3Boolean *d, fmi3Boolean *e, fmi3Float64 *f)
UNSUPPORTED0(fmi3EnterContinuousTimeMode)
UNSUPPORTED(fmi3CompletedIntegratorStep, fmi3Boolean n, fmi3Boolean *e, fmi3Boolean *t)
UNSUPPORTED(fmi3SetTime, fmi3Float64 t)
UNSUPPORTED(fmi3SetContinuousStates, const fmi3Float64 x[], size_t n)
UNSUPPORTED(fmi3GetContinuousStateDerivatives, fmi3Float64 d[], size_t n)
UNSUPPORTED(fmi3GetEventIndicators, fmi3Float64 z[], size_t n)
UNSUPPORTED(fmi3GetContinuousStates, fmi3Float64 x[], size_t n)
UNSUPPORTED(fmi3GetNominalsOfContinuousStates, fmi3Float64 x[], size_t n)
UNSUPPORTED(fmi3GetNumberOfEventIndicators, size_t *n)
UNSUPPORTED(fmi3GetNumberOfContinuousStates, size_t *n)
UNSUPPORTED0(fmi3EnterStepMode)
UNSUPPORTED(fmi3GetOutputDerivatives, const fmi3ValueReference vr[], size_t n, const fmi3Int32 o[],
            fmi3Float64 v[], size_t nv)
UNSUPPORTED(fmi3ActivateModelPartition, fmi3ValueReference c, fmi3Float64 t)
