/*
 * fmi3_slave.c -- the FMI 3.0 Co-Simulation API for the native pppauv FMUs.
 *
 * One model table, two FMI layers: a model (its generated <model>_vars.h and its fmi2_model
 * hooks, see fmi2_slave.h) is built either with fmi2_slave.c alone (the FMI 2.0 FMU) or with
 * fmi2_slave.c compiled as an internal core (-DPPPAUV_FMI3: its functions are renamed
 * pppauv_fmi2Xxx and not exported, fmi2_internal.h) plus this file, which exports exactly the
 * FMI 3.0 functions (fmi3Functions.h) and maps them onto the core:
 *
 *  - the same variables, value references, start values and checks: Float64 = Real, Int32 =
 *    Integer, Boolean (converted between fmi3Boolean and fmi2Boolean), String; every variable is
 *    a scalar (nValues must equal nValueReferences); the other FMI 3.0 types have no variables;
 *  - the independent variable "time" (FMI 3.0 requires one) has the value reference after the
 *    model's last one; fmi3GetFloat64 of it answers the time of the last communication point
 *    (the start time in initialization mode), it cannot be set;
 *  - Co-Simulation without event mode (hasEventMode = false: eventModeUsed is refused), without
 *    intermediate update and early return; fmi3DoStep reports no event, no termination and
 *    lastSuccessfulTime; output derivatives through the model's hook; no input derivatives
 *    (FMI 3.0 has no fmi3SetInputDerivatives: the inputs are held over a step);
 *  - FMU state and serialization as the core's (the serialized header carries this build's
 *    instantiation token, so a state of the FMI 2.0 build is refused);
 *  - the core's log messages reach the host's logMessage with the FMI 3.0 names of the functions
 *    and types (fmi2GetReal -> fmi3GetFloat64, Real -> Float64, ...);
 *  - Model Exchange, Scheduled Execution, clocks, configuration mode, dependencies and
 *    directional/adjoint derivatives are not provided: their functions answer fmi3Error with a
 *    log line saying so (the instantiate functions of the other interfaces return NULL);
 *  - memory from calloc/free (FMI 3.0 has no memory callbacks); no globals.
 */
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2_slave.h"
#include "fmi3Functions.h"

#ifndef PPPAUV_FMI3
#error "compile the FMI 3.0 build with -DPPPAUV_FMI3 (fmi2_slave.c becomes its internal core)"
#endif

#define M (&fmi2_model)
#define INST_MAGIC 0x5050504155563349ULL   /* FMI 3.0 instance */
#define NBUF 64                            /* Booleans converted on the stack */

typedef struct {
    uint64_t magic;
    fmi2Component core;
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
} Inst;

/* ------------------------------------------------------------------------------------------ */
/* logging                                                                                     */

/* core name -> FMI 3.0 name, longest first where one is the prefix of another */
static const char *const RENAME[][2] = {
    {"fmi2GetRealOutputDerivatives", "fmi3GetOutputDerivatives"},
    {"fmi2GetReal", "fmi3GetFloat64"},
    {"fmi2SetReal", "fmi3SetFloat64"},
    {"fmi2GetInteger", "fmi3GetInt32"},
    {"fmi2SetInteger", "fmi3SetInt32"},
    {"fmi2GetFMUstate", "fmi3GetFMUState"},
    {"fmi2SetFMUstate", "fmi3SetFMUState"},
    {"fmi2FreeFMUstate", "fmi3FreeFMUState"},
    {"fmi2SerializedFMUstateSize", "fmi3SerializedFMUStateSize"},
    {"fmi2SerializeFMUstate", "fmi3SerializeFMUState"},
    {"fmi2DeSerializeFMUstate", "fmi3DeserializeFMUState"},
    {"fmi2Instantiate", "fmi3InstantiateCoSimulation"},
    {"fmi2SetupExperiment", "fmi3EnterInitializationMode"},
    {" Real ", " Float64 "},
    {" Integer ", " Int32 "},
    {"FMI 2.0", "FMI 3.0"},
    {"fmi2", "fmi3"},
};

static void rename_names(const char *in, char *out, size_t size) {
    size_t n = 0;
    while (*in && n + 1 < size) {
        size_t k = 0;
        const size_t nren = sizeof RENAME / sizeof RENAME[0];
        for (; k < nren; ++k)
            if (strncmp(in, RENAME[k][0], strlen(RENAME[k][0])) == 0) break;
        if (k < nren) {
            const size_t len = strlen(RENAME[k][1]);
            if (n + len + 1 > size) break;
            memcpy(out + n, RENAME[k][1], len);
            n += len;
            in += strlen(RENAME[k][0]);
        } else {
            out[n++] = *in++;
        }
    }
    out[n] = '\0';
}

/* the core's logger: forwards to the host's logMessage (the message is pre-formatted, '%'-free) */
static void core_logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                        fmi2String category, fmi2String message, ...) {
    Inst *I = (Inst *)env;
    char msg[2 * FMI2_MSG + 64];
    (void)name;
    if (!I || !I->log) return;
    rename_names(message ? message : "", msg, sizeof msg);
    I->log(I->env, (fmi3Status)status, category, msg);
}

/* an error of this layer (always logged) */
static fmi3Status fail3(Inst *I, const char *fmt, ...) FMI2_PRINTF(2, 3);
static fmi3Status fail3(Inst *I, const char *fmt, ...) {
    char msg[FMI2_MSG];
    va_list ap;
    if (!I->log) return fmi3Error;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    I->log(I->env, fmi3Error, "logStatusError", msg);
    return fmi3Error;
}

#define INST(I, inst)                                                                      \
    Inst *I = (Inst *)(inst);                                                              \
    if (!I || I->magic != INST_MAGIC) return fmi3Error

static fmi3Status st3(fmi2Status st) { return st == fmi2Pending ? fmi3Error : (fmi3Status)st; }

static fmi3ValueReference time_vr(void) {
    return M->n_vars ? (fmi3ValueReference)(M->vars[M->n_vars - 1].vr + 1) : 0;
}

static double core_time(const Inst *I) { return ((const Fmi2Slave *)I->core)->core->time; }

static int n_values_ok(Inst *I, const char *fn, size_t nvr, size_t nValues) {
    if (nvr == nValues) return 1;
    fail3(I, "%s: nValues = %zu for %zu value references (every variable of %s is a scalar)", fn,
          nValues, nvr, M->model_identifier);
    return 0;
}

/* ------------------------------------------------------------------------------------------ */
/* inquire version, logging, instances                                                         */

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    INST(I, instance);
    return st3(fmi2SetDebugLogging(I->core, loggingOn ? fmi2True : fmi2False, nCategories,
                                   categories));
}

/* an instantiation refused: "<instance>: <function>: <model>: <why>" (no instance to log on) */
static void refuse_instance(fmi3String name, fmi3InstanceEnvironment env,
                            fmi3LogMessageCallback log, const char *fn, const char *why) {
    char msg[FMI2_MSG];
    if (!log) return;
    snprintf(msg, sizeof msg, "%s: %s: %s %s", name && name[0] ? name : "?", fn,
             M->model_identifier, why);
    log(env, fmi3Error, "logStatusError", msg);
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    refuse_instance(instanceName, instanceEnvironment, logMessage,
                    "fmi3InstantiateModelExchange", "has no Model Exchange interface (an FMI 3.0 "
                    "Co-Simulation FMU only)");
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
    fmi3LockPreemptionCallback lockPreemption, fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    refuse_instance(instanceName, instanceEnvironment, logMessage,
                    "fmi3InstantiateScheduledExecution", "has no Scheduled Execution interface "
                    "(an FMI 3.0 Co-Simulation FMU only)");
    return NULL;
}

fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
    fmi3Boolean earlyReturnAllowed, const fmi3ValueReference requiredIntermediateVariables[],
    size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate) {
    /* no early return and no intermediate update: the step always completes */
    (void)earlyReturnAllowed; (void)requiredIntermediateVariables;
    (void)nRequiredIntermediateVariables; (void)intermediateUpdate;
    if (eventModeUsed) {
        refuse_instance(instanceName, instanceEnvironment, logMessage,
                        "fmi3InstantiateCoSimulation", "has no event mode (hasEventMode = "
                        "false): instantiate it with eventModeUsed = false");
        return NULL;
    }
    Inst *I = (Inst *)calloc(1, sizeof *I);
    if (!I) {
        refuse_instance(instanceName, instanceEnvironment, logMessage,
                        "fmi3InstantiateCoSimulation", "cannot be instantiated: out of memory");
        return NULL;
    }
    I->env = instanceEnvironment;
    I->log = logMessage;
    const fmi2CallbackFunctions cb = {core_logger, NULL, NULL, NULL, I};
    I->core = fmi2Instantiate(instanceName, fmi2CoSimulation, instantiationToken, resourcePath,
                              &cb, visible ? fmi2True : fmi2False,
                              loggingOn ? fmi2True : fmi2False);
    if (!I->core) {
        free(I);
        return NULL;
    }
    I->magic = INST_MAGIC;
    return I;
}

void fmi3FreeInstance(fmi3Instance instance) {
    Inst *I = (Inst *)instance;
    if (!I || I->magic != INST_MAGIC) return;
    fmi2FreeInstance(I->core);
    I->magic = 0;
    free(I);
}

/* ------------------------------------------------------------------------------------------ */
/* life cycle                                                                                  */

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    INST(I, instance);
    const fmi2Status st = fmi2SetupExperiment(I->core, toleranceDefined ? fmi2True : fmi2False,
                                              tolerance, startTime,
                                              stopTimeDefined ? fmi2True : fmi2False, stopTime);
    if (st != fmi2OK) return st3(st);
    return st3(fmi2EnterInitializationMode(I->core));
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    INST(I, instance);
    return st3(fmi2ExitInitializationMode(I->core));     /* -> step mode (no event mode) */
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    INST(I, instance);
    return fail3(I, "fmi3EnterEventMode: %s has no event mode (hasEventMode = false)",
                 M->model_identifier);
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    INST(I, instance);
    return st3(fmi2Terminate(I->core));
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    INST(I, instance);
    return st3(fmi2Reset(I->core));
}

/* ------------------------------------------------------------------------------------------ */
/* getting and setting values                                                                  */

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues) {
    INST(I, instance);
    if (!n_values_ok(I, "fmi3GetFloat64", nValueReferences, nValues)) return fmi3Error;
    const fmi3ValueReference tvr = time_vr();
    size_t k = 0;
    if (valueReferences)
        while (k < nValueReferences && valueReferences[k] != tvr) ++k;
    if (!valueReferences || k == nValueReferences)
        return st3(fmi2GetReal(I->core, valueReferences, nValueReferences, values));
    /* the independent variable among them: one by one (the phase check of the core first) */
    fmi2Status st = fmi2GetReal(I->core, NULL, 0, NULL);
    if (st != fmi2OK) return st3(st);
    if (!values) return fail3(I, "fmi3GetFloat64: NULL value array");
    for (k = 0; k < nValueReferences; ++k) {
        if (valueReferences[k] == tvr) {
            values[k] = core_time(I);
            continue;
        }
        st = fmi2GetReal(I->core, &valueReferences[k], 1, &values[k]);
        if (st != fmi2OK) return st3(st);
    }
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues) {
    INST(I, instance);
    if (!n_values_ok(I, "fmi3SetFloat64", nValueReferences, nValues)) return fmi3Error;
    const fmi3ValueReference tvr = time_vr();
    for (size_t k = 0; valueReferences && k < nValueReferences; ++k)
        if (valueReferences[k] == tvr)
            return fail3(I, "fmi3SetFloat64: 'time' (value reference %u) is the independent "
                         "variable and cannot be set", (unsigned)tvr);
    return st3(fmi2SetReal(I->core, valueReferences, nValueReferences, values));
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Int32 values[], size_t nValues) {
    INST(I, instance);
    if (!n_values_ok(I, "fmi3GetInt32", nValueReferences, nValues)) return fmi3Error;
    return st3(fmi2GetInteger(I->core, valueReferences, nValueReferences, (fmi2Integer *)values));
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Int32 values[], size_t nValues) {
    INST(I, instance);
    if (!n_values_ok(I, "fmi3SetInt32", nValueReferences, nValues)) return fmi3Error;
    return st3(fmi2SetInteger(I->core, valueReferences, nValueReferences,
                              (const fmi2Integer *)values));
}

fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Boolean values[], size_t nValues) {
    INST(I, instance);
    fmi2Boolean buf[NBUF], *b = buf;
    if (!n_values_ok(I, "fmi3GetBoolean", nValueReferences, nValues)) return fmi3Error;
    if (nValueReferences > NBUF && !(b = (fmi2Boolean *)calloc(nValueReferences, sizeof *b)))
        return fail3(I, "fmi3GetBoolean: out of memory");
    const fmi2Status st = fmi2GetBoolean(I->core, valueReferences, nValueReferences,
                                         values ? b : NULL);
    if (st == fmi2OK)
        for (size_t k = 0; k < nValueReferences; ++k) values[k] = b[k] ? true : false;
    if (b != buf) free(b);
    return st3(st);
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Boolean values[], size_t nValues) {
    INST(I, instance);
    fmi2Boolean buf[NBUF], *b = buf;
    if (!n_values_ok(I, "fmi3SetBoolean", nValueReferences, nValues)) return fmi3Error;
    if (nValueReferences > NBUF && !(b = (fmi2Boolean *)calloc(nValueReferences, sizeof *b)))
        return fail3(I, "fmi3SetBoolean: out of memory");
    for (size_t k = 0; values && k < nValueReferences; ++k) b[k] = values[k] ? fmi2True : fmi2False;
    const fmi2Status st = fmi2SetBoolean(I->core, valueReferences, nValueReferences,
                                         values ? b : NULL);
    if (b != buf) free(b);
    return st3(st);
}

fmi3Status fmi3GetString(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, fmi3String values[], size_t nValues) {
    INST(I, instance);
    if (!n_values_ok(I, "fmi3GetString", nValueReferences, nValues)) return fmi3Error;
    return st3(fmi2GetString(I->core, valueReferences, nValueReferences, values));
}

fmi3Status fmi3SetString(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const fmi3String values[], size_t nValues) {
    INST(I, instance);
    if (!n_values_ok(I, "fmi3SetString", nValueReferences, nValues)) return fmi3Error;
    return st3(fmi2SetString(I->core, valueReferences, nValueReferences, values));
}

/* the FMI 3.0 types this FMU has no variable of: an empty call is fine, any value reference is
 * unknown */
static fmi3Status no_variables(Inst *I, const char *fn, const char *type,
                               const fmi3ValueReference vr[], size_t nvr) {
    if (nvr == 0) return fmi3OK;
    return fail3(I, "%s: unknown value reference %u (this FMU has no %s variables; its types are "
                 "Float64, Int32, Boolean and String)", fn, vr ? (unsigned)vr[0] : 0u, type);
}

#define NO_TYPE(Get, T, CT)                                                                 \
    fmi3Status fmi3##Get##T(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, \
                            CT values[], size_t nValues) {                                  \
        INST(I, instance);                                                                  \
        (void)values; (void)nValues;                                                        \
        return no_variables(I, "fmi3" #Get #T, #T, vr, nvr);                                \
    }

NO_TYPE(Get, Float32, fmi3Float32)
NO_TYPE(Get, Int8, fmi3Int8)
NO_TYPE(Get, UInt8, fmi3UInt8)
NO_TYPE(Get, Int16, fmi3Int16)
NO_TYPE(Get, UInt16, fmi3UInt16)
NO_TYPE(Get, UInt32, fmi3UInt32)
NO_TYPE(Get, Int64, fmi3Int64)
NO_TYPE(Get, UInt64, fmi3UInt64)
NO_TYPE(Set, Float32, const fmi3Float32)
NO_TYPE(Set, Int8, const fmi3Int8)
NO_TYPE(Set, UInt8, const fmi3UInt8)
NO_TYPE(Set, Int16, const fmi3Int16)
NO_TYPE(Set, UInt16, const fmi3UInt16)
NO_TYPE(Set, UInt32, const fmi3UInt32)
NO_TYPE(Set, Int64, const fmi3Int64)
NO_TYPE(Set, UInt64, const fmi3UInt64)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues) {
    INST(I, instance);
    (void)valueSizes; (void)values; (void)nValues;
    return no_variables(I, "fmi3GetBinary", "Binary", vr, nvr);
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    INST(I, instance);
    (void)valueSizes; (void)values; (void)nValues;
    return no_variables(I, "fmi3SetBinary", "Binary", vr, nvr);
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                        fmi3Clock values[]) {
    INST(I, instance);
    (void)values;
    return no_variables(I, "fmi3GetClock", "Clock", vr, nvr);
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                        const fmi3Clock values[]) {
    INST(I, instance);
    (void)values;
    return no_variables(I, "fmi3SetClock", "Clock", vr, nvr);
}

/* ------------------------------------------------------------------------------------------ */
/* FMU state                                                                                   */

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    INST(I, instance);
    return st3(fmi2GetFMUstate(I->core, (fmi2FMUstate *)FMUState));
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    INST(I, instance);
    return st3(fmi2SetFMUstate(I->core, (fmi2FMUstate)FMUState));
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    INST(I, instance);
    return st3(fmi2FreeFMUstate(I->core, (fmi2FMUstate *)FMUState));
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    INST(I, instance);
    return st3(fmi2SerializedFMUstateSize(I->core, (fmi2FMUstate)FMUState, size));
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState,
                                 fmi3Byte serializedState[], size_t size) {
    INST(I, instance);
    return st3(fmi2SerializeFMUstate(I->core, (fmi2FMUstate)FMUState,
                                     (fmi2Byte *)serializedState, size));
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState *FMUState) {
    INST(I, instance);
    return st3(fmi2DeSerializeFMUstate(I->core, (const fmi2Byte *)serializedState, size,
                                       (fmi2FMUstate *)FMUState));
}

/* ------------------------------------------------------------------------------------------ */
/* not provided (see the modelDescription's capability flags)                                  */

#define NOT_PROVIDED(I, fn, why) return fail3((I), "%s is not supported by %s (%s)", (fn),   \
                                              M->model_identifier, (why))

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference vr,
                                               size_t *nDependencies) {
    INST(I, instance);
    (void)vr; (void)nDependencies;
    NOT_PROVIDED(I, "fmi3GetNumberOfVariableDependencies", "providesPerElementDependencies = "
                 "false; the dependencies are in ModelStructure");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    INST(I, instance);
    (void)dependent; (void)elementIndicesOfDependent; (void)independents;
    (void)elementIndicesOfIndependents; (void)dependencyKinds; (void)nDependencies;
    NOT_PROVIDED(I, "fmi3GetVariableDependencies", "providesPerElementDependencies = false; the "
                 "dependencies are in ModelStructure");
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference u[],
                                        size_t nu, const fmi3ValueReference k[], size_t nk,
                                        const fmi3Float64 seed[], size_t nSeed,
                                        fmi3Float64 sensitivity[], size_t nSensitivity) {
    INST(I, instance);
    (void)u; (void)nu; (void)k; (void)nk; (void)seed; (void)nSeed; (void)sensitivity;
    (void)nSensitivity;
    NOT_PROVIDED(I, "fmi3GetDirectionalDerivative", "providesDirectionalDerivatives = false");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference u[],
                                    size_t nu, const fmi3ValueReference k[], size_t nk,
                                    const fmi3Float64 seed[], size_t nSeed,
                                    fmi3Float64 sensitivity[], size_t nSensitivity) {
    INST(I, instance);
    (void)u; (void)nu; (void)k; (void)nk; (void)seed; (void)nSeed; (void)sensitivity;
    (void)nSensitivity;
    NOT_PROVIDED(I, "fmi3GetAdjointDerivative", "providesAdjointDerivatives = false");
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    INST(I, instance);
    NOT_PROVIDED(I, "fmi3EnterConfigurationMode", "no structural parameters");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    INST(I, instance);
    NOT_PROVIDED(I, "fmi3ExitConfigurationMode", "no structural parameters");
}

#define NO_CLOCKS(name, params, ...)                                                         \
    fmi3Status name params {                                                                \
        INST(I, instance);                                                                  \
        __VA_ARGS__;                                                                        \
        NOT_PROVIDED(I, #name, "no clocks");                                                \
    }

NO_CLOCKS(fmi3GetIntervalDecimal, (fmi3Instance instance, const fmi3ValueReference vr[],
          size_t nvr, fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]),
          (void)vr, (void)nvr, (void)intervals, (void)qualifiers)
NO_CLOCKS(fmi3GetIntervalFraction, (fmi3Instance instance, const fmi3ValueReference vr[],
          size_t nvr, fmi3UInt64 counters[], fmi3UInt64 resolutions[],
          fmi3IntervalQualifier qualifiers[]),
          (void)vr, (void)nvr, (void)counters, (void)resolutions, (void)qualifiers)
NO_CLOCKS(fmi3GetShiftDecimal, (fmi3Instance instance, const fmi3ValueReference vr[],
          size_t nvr, fmi3Float64 shifts[]), (void)vr, (void)nvr, (void)shifts)
NO_CLOCKS(fmi3GetShiftFraction, (fmi3Instance instance, const fmi3ValueReference vr[],
          size_t nvr, fmi3UInt64 counters[], fmi3UInt64 resolutions[]),
          (void)vr, (void)nvr, (void)counters, (void)resolutions)
NO_CLOCKS(fmi3SetIntervalDecimal, (fmi3Instance instance, const fmi3ValueReference vr[],
          size_t nvr, const fmi3Float64 intervals[]), (void)vr, (void)nvr, (void)intervals)
NO_CLOCKS(fmi3SetIntervalFraction, (fmi3Instance instance, const fmi3ValueReference vr[],
          size_t nvr, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]),
          (void)vr, (void)nvr, (void)counters, (void)resolutions)
NO_CLOCKS(fmi3SetShiftDecimal, (fmi3Instance instance, const fmi3ValueReference vr[],
          size_t nvr, const fmi3Float64 shifts[]), (void)vr, (void)nvr, (void)shifts)
NO_CLOCKS(fmi3SetShiftFraction, (fmi3Instance instance, const fmi3ValueReference vr[],
          size_t nvr, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]),
          (void)vr, (void)nvr, (void)counters, (void)resolutions)
NO_CLOCKS(fmi3ActivateModelPartition, (fmi3Instance instance, fmi3ValueReference clockReference,
          fmi3Float64 activationTime), (void)clockReference, (void)activationTime)

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    INST(I, instance);
    NOT_PROVIDED(I, "fmi3EvaluateDiscreteStates", "providesEvaluateDiscreteStates = false");
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    INST(I, instance);
    (void)discreteStatesNeedUpdate; (void)terminateSimulation;
    (void)nominalsOfContinuousStatesChanged; (void)valuesOfContinuousStatesChanged;
    (void)nextEventTimeDefined; (void)nextEventTime;
    NOT_PROVIDED(I, "fmi3UpdateDiscreteStates", "no event mode (hasEventMode = false)");
}

/* Model Exchange (never instantiated: fmi3InstantiateModelExchange returns NULL) */
#define NO_ME(name, params, ...)                                                             \
    fmi3Status name params {                                                                \
        INST(I, instance);                                                                  \
        __VA_ARGS__;                                                                        \
        NOT_PROVIDED(I, #name, "not a Model Exchange FMU");                                 \
    }

NO_ME(fmi3EnterContinuousTimeMode, (fmi3Instance instance), (void)0)
NO_ME(fmi3CompletedIntegratorStep, (fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
      fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation),
      (void)noSetFMUStatePriorToCurrentPoint, (void)enterEventMode, (void)terminateSimulation)
NO_ME(fmi3SetTime, (fmi3Instance instance, fmi3Float64 time), (void)time)
NO_ME(fmi3SetContinuousStates, (fmi3Instance instance, const fmi3Float64 x[], size_t nx),
      (void)x, (void)nx)
NO_ME(fmi3GetContinuousStateDerivatives, (fmi3Instance instance, fmi3Float64 d[], size_t n),
      (void)d, (void)n)
NO_ME(fmi3GetEventIndicators, (fmi3Instance instance, fmi3Float64 z[], size_t n), (void)z,
      (void)n)
NO_ME(fmi3GetContinuousStates, (fmi3Instance instance, fmi3Float64 x[], size_t n), (void)x,
      (void)n)
NO_ME(fmi3GetNominalsOfContinuousStates, (fmi3Instance instance, fmi3Float64 x[], size_t n),
      (void)x, (void)n)
NO_ME(fmi3GetNumberOfEventIndicators, (fmi3Instance instance, size_t *n), (void)n)
NO_ME(fmi3GetNumberOfContinuousStates, (fmi3Instance instance, size_t *n), (void)n)

/* ------------------------------------------------------------------------------------------ */
/* co-simulation                                                                               */

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    INST(I, instance);
    return fail3(I, "fmi3EnterStepMode: %s has no event mode (hasEventMode = false): "
                 "fmi3ExitInitializationMode enters step mode", M->model_identifier);
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance,
                                    const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[],
                                    fmi3Float64 values[], size_t nValues) {
    INST(I, instance);
    if (!n_values_ok(I, "fmi3GetOutputDerivatives", nValueReferences, nValues)) return fmi3Error;
    return st3(fmi2GetRealOutputDerivatives(I->core, valueReferences, nValueReferences,
                                            (const fmi2Integer *)orders, values));
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    INST(I, instance);
    const fmi2Status st = fmi2DoStep(I->core, currentCommunicationPoint, communicationStepSize,
                                     noSetFMUStatePriorToCurrentPoint ? fmi2True : fmi2False);
    if (eventHandlingNeeded) *eventHandlingNeeded = false;
    if (terminateSimulation) *terminateSimulation = false;
    if (earlyReturn) *earlyReturn = false;
    if (lastSuccessfulTime) *lastSuccessfulTime = core_time(I);
    return st3(st);
}
