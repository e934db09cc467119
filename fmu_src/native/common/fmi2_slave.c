/*
 * fmi2_slave.c -- the FMI 2.0 co-simulation API for the native pppauv FMUs (see fmi2_slave.h).
 *
 * Every fmi2* function of the standard is here; the model (fmi2_model, defined by the model's
 * .c file) supplies the variable table and the hooks.  Behaviour, for every model:
 *
 *  - state machine with the Reference FMUs' phase masks: instantiated -> initialization mode ->
 *    step complete -> terminated, fmi2Reset from anywhere; a call in the wrong state is fmi2Error
 *    with a log line naming the call and the state;
 *  - errors are always logged, other messages with loggingOn and the category enabled; the
 *    message is passed pre-formatted with '%' replaced (printf-style host loggers are safe);
 *  - get/set for the four types: unknown value references, a value reference of another type,
 *    setting an output, a fixed parameter after initialization, a constant: fmi2Error + log; a set
 *    is all or nothing;
 *  - doStep: a sticky model error refuses every later step naming it; h <= 0 / non-finite, a
 *    non-finite communication point, a call in the wrong state: fmi2Error (not sticky); a
 *    non-finite Real input: fmi2Error, sticky;
 *  - FMU state = a byte copy of the state block (values, input derivatives, model data, phase,
 *    times, error); serialized as a header (magic, version, size, GUID) + the block; a buffer of
 *    the wrong size, header or GUID is refused;
 *  - input derivatives (canInterpolateInputs): order 1 stored per Real input, reset to 0 when the
 *    input's value is set again; output derivatives through the model's hook;
 *  - all memory from the host's allocateMemory/freeMemory; no globals (any number of
 *    instances).
 */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2_slave.h"

#define M (&fmi2_model)
#define PH_ANY (FMI2_PH_INSTANTIATED | FMI2_PH_INIT | FMI2_PH_STEP | FMI2_PH_ERROR | \
                FMI2_PH_TERMINATED)
#define GET_MASK (FMI2_PH_INIT | FMI2_PH_STEP | FMI2_PH_ERROR | FMI2_PH_TERMINATED)
#define SET_MASK (FMI2_PH_INSTANTIATED | FMI2_PH_INIT | FMI2_PH_STEP)
#define STATUS_MASK (FMI2_PH_STEP | FMI2_PH_ERROR | FMI2_PH_TERMINATED)

#define COMP_MAGIC 0x5050504155564331ULL    /* component */
#define STATE_MAGIC 0x5050504155565354ULL   /* FMU state object */
#define SER_MAGIC "PPPAUVST"
#define SER_VERSION 2u
#define STR_SLOT (FMI2_STRING_MAX + 1)

enum { CAT_WARNING = 1, CAT_DISCARD = 2, CAT_ERROR = 4, CAT_FATAL = 8, CAT_ALL = 16 };
static const char *const CAT_NAMES[] = {"logStatusWarning", "logStatusDiscard", "logStatusError",
                                        "logStatusFatal", "logAll"};
static const char *const TYPE_NAMES[] = {"Real", "Integer", "Boolean", "String"};

typedef struct {
    uint64_t magic;
    uint64_t size;          /* bytes of the block copy that follows (16-byte aligned start) */
} StateHead;

typedef struct {
    char magic[8];
    uint32_t version;
    uint32_t data_size;
    char guid[48];
} SerHead;

/* ------------------------------------------------------------------------------------------ */
/* memory, logging, numbers                                                                    */

static void *mem_alloc(const fmi2CallbackFunctions *cb, size_t n, size_t size) {
    if (cb && cb->allocateMemory) return cb->allocateMemory(n, size);
    return calloc(n, size);
}

static void mem_free(const fmi2CallbackFunctions *cb, void *p) {
    if (!p) return;
    if (cb && cb->freeMemory) cb->freeMemory(p);
    else free(p);
}

static const char *status_category(fmi2Status st) {
    switch (st) {
        case fmi2Warning: return "logStatusWarning";
        case fmi2Discard: return "logStatusDiscard";
        case fmi2Error: return "logStatusError";
        case fmi2Fatal: return "logStatusFatal";
        default: return "logAll";
    }
}

static unsigned status_mask(fmi2Status st) {
    switch (st) {
        case fmi2Warning: return CAT_WARNING;
        case fmi2Discard: return CAT_DISCARD;
        case fmi2Error: return CAT_ERROR;
        case fmi2Fatal: return CAT_FATAL;
        default: return CAT_ALL;
    }
}

static void vlog(Fmi2Slave *s, fmi2Status status, const char *fmt, va_list ap) {
    char msg[2 * FMI2_MSG];
    if (!s || !s->cb.logger) return;
    if (status < fmi2Error && !(s->logging_on && (s->log_mask & status_mask(status)))) return;
    vsnprintf(msg, sizeof msg, fmt, ap);
    for (char *p = msg; *p; ++p)
        if (*p == '%') *p = '?';
    s->cb.logger(s->cb.componentEnvironment, s->instance_name, status, status_category(status),
                 msg);
}

void fmi2_log(Fmi2Slave *s, fmi2Status status, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    vlog(s, status, fmt, ap);
    va_end(ap);
}

fmi2Status fmi2_fail(Fmi2Slave *s, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(s->core->failmsg, sizeof s->core->failmsg, fmt, ap);
    va_end(ap);
    s->core->failed = 1;
    s->core->phase = FMI2_PH_ERROR;
    fmi2_log(s, fmi2Error, "%s", s->core->failmsg);
    return fmi2Error;
}

void fmi2_add_problem(char *buf, size_t size, const char *fmt, ...) {
    size_t len = strlen(buf);
    va_list ap;
    if (len + 3 >= size) return;
    if (len) {
        strcat(buf, "; ");
        len += 2;
    }
    va_start(ap, fmt);
    vsnprintf(buf + len, size - len, fmt, ap);
    va_end(ap);
}

const char *fmi2_fmtnum(double x, char buf[40]) {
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

char *fmi2_string(const Fmi2Slave *s, unsigned index) { return s->str + (size_t)index * STR_SLOT; }

const Fmi2Var *fmi2_real_var(const Fmi2Slave *s, unsigned k) {
    return &s->model->vars[s->model->real_var[k]];
}
const Fmi2Var *fmi2_integer_var(const Fmi2Slave *s, unsigned k) {
    return &s->model->vars[s->model->integer_var[k]];
}
const Fmi2Var *fmi2_boolean_var(const Fmi2Slave *s, unsigned k) {
    return &s->model->vars[s->model->boolean_var[k]];
}
const Fmi2Var *fmi2_string_var(const Fmi2Slave *s, unsigned k) {
    return &s->model->vars[s->model->string_var[k]];
}

int fmi2_check_finite_parameters(Fmi2Slave *s, char *msg, size_t size) {
    char b[40];
    int n = 0;
    for (unsigned k = 0; k < M->n_real; ++k) {
        const Fmi2Var *v = fmi2_real_var(s, k);
        if (v->causality != FMI2_PARAMETER || isfinite(s->r[k])) continue;
        fmi2_add_problem(msg, size, "parameter %s = %s is not finite", v->name,
                         fmi2_fmtnum(s->r[k], b));
        ++n;
    }
    return n;
}

/* ------------------------------------------------------------------------------------------ */
/* component, state block                                                                      */

static size_t align16(size_t n) { return (n + 15u) & ~(size_t)15u; }

/* offsets of the parts of the state block */
typedef struct { size_t r, rder, i, b, str, data, total; } Layout;

static Layout layout(void) {
    Layout L;
    size_t o = align16(sizeof(Fmi2Core));
    L.r = o;    o = align16(o + M->n_real * sizeof(double));
    L.rder = o; o = align16(o + M->n_real * sizeof(double));
    L.i = o;    o = align16(o + M->n_integer * sizeof(fmi2Integer));
    L.b = o;    o = align16(o + M->n_boolean * sizeof(fmi2Boolean));
    L.str = o;  o = align16(o + M->n_string * (size_t)STR_SLOT);
    L.data = o; o = align16(o + M->data_size);
    L.total = o;
    return L;
}

static void reset_block(Fmi2Slave *s) {
    memset(s->block, 0, s->block_size);
    for (unsigned k = 0; k < M->n_real; ++k) s->r[k] = fmi2_real_var(s, k)->real_start;
    for (unsigned k = 0; k < M->n_integer; ++k) s->i[k] = fmi2_integer_var(s, k)->int_start;
    for (unsigned k = 0; k < M->n_boolean; ++k)
        s->b[k] = fmi2_boolean_var(s, k)->int_start ? fmi2True : fmi2False;
    for (unsigned k = 0; k < M->n_string; ++k) {
        const char *st = fmi2_string_var(s, k)->string_start;
        if (st) strncpy(fmi2_string(s, k), st, FMI2_STRING_MAX);
    }
    s->core->phase = FMI2_PH_INSTANTIATED;
}

static const char *phase_name(int phase) {
    switch (phase) {
        case FMI2_PH_INSTANTIATED: return "instantiated";
        case FMI2_PH_INIT: return "initialization mode";
        case FMI2_PH_STEP: return "step complete";
        case FMI2_PH_ERROR: return "error";
        case FMI2_PH_TERMINATED: return "terminated";
        default: return "unknown";
    }
}

static int phase_ok(Fmi2Slave *s, int mask, const char *fn) {
    if (s->core->phase & mask) return 1;
    fmi2_log(s, fmi2Error, "%s is not allowed in state '%s' (FMI 2.0 co-simulation state machine)",
             fn, phase_name(s->core->phase));
    return 0;
}

#define CHECK_COMP(s, mask, fn)                                                            \
    Fmi2Slave *s = (Fmi2Slave *)(s##_);                                                     \
    if (!s || s->magic != COMP_MAGIC) return fmi2Error;                                     \
    if (!phase_ok(s, (mask), (fn))) return fmi2Error

static void preview(Fmi2Slave *s) {
    if (s->core->phase == FMI2_PH_INIT && M->preview) M->preview(s);
}

/* the variable with value reference vr, or NULL (vars are sorted by value reference) */
static const Fmi2Var *find_var(fmi2ValueReference vr) {
    if (vr < M->n_vars && M->vars[vr].vr == vr) return &M->vars[vr];
    unsigned lo = 0, hi = M->n_vars;
    while (lo < hi) {
        const unsigned mid = lo + (hi - lo) / 2;
        if (M->vars[mid].vr < vr) lo = mid + 1;
        else hi = mid;
    }
    return (lo < M->n_vars && M->vars[lo].vr == vr) ? &M->vars[lo] : NULL;
}

static unsigned n_of_type(int type) {
    switch (type) {
        case FMI2_REAL: return M->n_real;
        case FMI2_INTEGER: return M->n_integer;
        case FMI2_BOOLEAN: return M->n_boolean;
        default: return M->n_string;
    }
}

/* every vr a variable of type; 1 if ok (else logged) */
static int check_vrs(Fmi2Slave *s, const char *fn, int type, const fmi2ValueReference vr[],
                     size_t nvr, const void *value) {
    if (nvr == 0) return 1;
    if (!vr || !value) {
        fmi2_log(s, fmi2Error, "%s: NULL value reference or value array with nvr = %zu", fn, nvr);
        return 0;
    }
    for (size_t k = 0; k < nvr; ++k) {
        const Fmi2Var *v = find_var(vr[k]);
        if (v && v->type == type) continue;
        if (!n_of_type(type))
            fmi2_log(s, fmi2Error, "%s: unknown value reference %u (this FMU has no %s "
                     "variables)", fn, (unsigned)vr[k], TYPE_NAMES[type]);
        else if (v)
            fmi2_log(s, fmi2Error, "%s: unknown value reference %u for a %s variable (it is the "
                     "%s variable '%s')", fn, (unsigned)vr[k], TYPE_NAMES[type],
                     TYPE_NAMES[v->type], v->name);
        else
            fmi2_log(s, fmi2Error, "%s: unknown value reference %u (the value references are "
                     "0..%u)", fn, (unsigned)vr[k], M->n_vars ? (unsigned)M->vars[M->n_vars - 1].vr
                     : 0u);
        return 0;
    }
    return 1;
}

/* may variable v be set now? 1 if yes (else logged) */
static int settable(Fmi2Slave *s, const char *fn, const Fmi2Var *v) {
    if (v->causality == FMI2_OUTPUT) {
        fmi2_log(s, fmi2Error, "%s: '%s' (value reference %u) is an output and cannot be set", fn,
                 v->name, (unsigned)v->vr);
        return 0;
    }
    if (v->variability == FMI2_CONSTANT ||
        (v->causality != FMI2_INPUT && v->causality != FMI2_PARAMETER)) {
        fmi2_log(s, fmi2Error, "%s: '%s' (value reference %u) cannot be set (not an input or a "
                 "parameter)", fn, v->name, (unsigned)v->vr);
        return 0;
    }
    if (v->causality == FMI2_PARAMETER && v->variability == FMI2_FIXED &&
        s->core->phase == FMI2_PH_STEP) {
        fmi2_log(s, fmi2Error, "%s: '%s' (value reference %u) is a fixed parameter: it can only "
                 "be set before fmi2ExitInitializationMode", fn, v->name, (unsigned)v->vr);
        return 0;
    }
    return 1;
}

/* ------------------------------------------------------------------------------------------ */
/* FMI 2.0: common functions                                                                  */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component s_, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    CHECK_COMP(s, PH_ANY, "fmi2SetDebugLogging");
    unsigned mask = 0;
    if (nCategories > 0 && !categories) {
        fmi2_log(s, fmi2Error, "fmi2SetDebugLogging: categories is NULL with nCategories = %zu",
                 nCategories);
        return fmi2Error;
    }
    for (size_t k = 0; k < nCategories; ++k) {
        int found = 0;
        for (int c = 0; c < 5; ++c)
            if (categories[k] && strcmp(categories[k], CAT_NAMES[c]) == 0) {
                mask |= 1u << c;
                found = 1;
            }
        if (!found) {
            fmi2_log(s, fmi2Error, "fmi2SetDebugLogging: unknown log category '%.100s' (known: "
                     "logStatusWarning, logStatusDiscard, logStatusError, logStatusFatal, logAll)",
                     categories[k] ? categories[k] : "(null)");
            return fmi2Error;
        }
    }
    s->logging_on = loggingOn ? 1 : 0;
    s->log_mask = nCategories ? mask : (CAT_WARNING | CAT_DISCARD | CAT_ERROR | CAT_FATAL | CAT_ALL);
    if (s->log_mask & CAT_ALL) s->log_mask |= CAT_WARNING | CAT_DISCARD | CAT_ERROR | CAT_FATAL;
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
    char msg[FMI2_MSG];
#define INST_ERR(...)                                                                     \
    do {                                                                                  \
        snprintf(msg, sizeof msg, __VA_ARGS__);                                           \
        for (char *p_ = msg; *p_; ++p_)                                                   \
            if (*p_ == '%') *p_ = '?';                                                    \
        functions->logger(functions->componentEnvironment, name ? name : "?", fmi2Error, \
                          "logStatusError", msg);                                         \
    } while (0)
    if (!name) {
        INST_ERR("fmi2Instantiate: missing instance name");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        INST_ERR("fmi2Instantiate: %s is a co-simulation FMU only (fmuType = fmi2ModelExchange "
                 "requested)", M->model_identifier);
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, M->guid) != 0) {
        INST_ERR("fmi2Instantiate: GUID mismatch: the binary was built for %s (is "
                 "modelDescription.xml from another build?)", M->guid);
        return NULL;
    }
    if (!M->do_step || (M->max_output_derivative_order > 0 && !M->output_derivative)) {
        INST_ERR("fmi2Instantiate: %s: the model lacks its do_step or output_derivative hook "
                 "(build error)", M->model_identifier);
        return NULL;
    }
    const Layout L = layout();
    Fmi2Slave *s = (Fmi2Slave *)mem_alloc(functions, 1, sizeof(Fmi2Slave));
    char *iname = (char *)mem_alloc(functions, strlen(name) + 1, 1);
    unsigned char *block = (unsigned char *)mem_alloc(functions, 1, L.total);
    if (!s || !iname || !block) {
        mem_free(functions, s);
        mem_free(functions, iname);
        mem_free(functions, block);
        INST_ERR("fmi2Instantiate: out of memory");
        return NULL;
    }
#undef INST_ERR
    memset(s, 0, sizeof *s);
    s->cb = *functions;
    strcpy(iname, name);
    s->instance_name = iname;
    s->block = block;
    s->block_size = L.total;
    s->core = (Fmi2Core *)block;
    s->r = (double *)(block + L.r);
    s->rder = (double *)(block + L.rder);
    s->i = (fmi2Integer *)(block + L.i);
    s->b = (fmi2Boolean *)(block + L.b);
    s->str = (char *)(block + L.str);
    s->data = block + L.data;
    s->model = M;
    s->magic = COMP_MAGIC;
    s->logging_on = loggingOn ? 1 : 0;
    s->log_mask = CAT_WARNING | CAT_DISCARD | CAT_ERROR | CAT_FATAL | CAT_ALL;
    reset_block(s);
    fmi2_log(s, fmi2OK, "fmi2Instantiate: %s instance created", M->model_identifier);
    return s;
}

void fmi2FreeInstance(fmi2Component s_) {
    Fmi2Slave *s = (Fmi2Slave *)s_;
    if (!s || s->magic != COMP_MAGIC) return;
    fmi2CallbackFunctions cb = s->cb;
    fmi2_log(s, fmi2OK, "fmi2FreeInstance");
    s->magic = 0;
    mem_free(&cb, s->block);
    mem_free(&cb, s->instance_name);
    mem_free(&cb, s);
}

fmi2Status fmi2SetupExperiment(fmi2Component s_, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    CHECK_COMP(s, FMI2_PH_INSTANTIATED, "fmi2SetupExperiment");
    char b1[40], b2[40];
    (void)toleranceDefined;
    (void)tolerance;
    if (!isfinite(startTime)) {
        fmi2_log(s, fmi2Error, "fmi2SetupExperiment: start time %s is not finite",
                 fmi2_fmtnum(startTime, b1));
        return fmi2Error;
    }
    if (stopTimeDefined && !(stopTime >= startTime)) {
        fmi2_log(s, fmi2Error, "fmi2SetupExperiment: stop time %s is before the start time %s",
                 fmi2_fmtnum(stopTime, b1), fmi2_fmtnum(startTime, b2));
        return fmi2Error;
    }
    s->core->start_time = startTime;
    s->core->time = startTime;
    s->core->stop_defined = stopTimeDefined ? 1 : 0;
    s->core->stop_time = stopTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component s_) {
    CHECK_COMP(s, FMI2_PH_INSTANTIATED, "fmi2EnterInitializationMode");
    s->core->phase = FMI2_PH_INIT;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component s_) {
    CHECK_COMP(s, FMI2_PH_INIT, "fmi2ExitInitializationMode");
    char msg[FMI2_MSG];
    msg[0] = '\0';
    if (M->validate && !M->validate(s, msg, sizeof msg))
        return fmi2_fail(s, "initialization failed: invalid parameters: %s", msg);
    s->core->time = s->core->start_time;
    if (M->initialize) {
        const fmi2Status st = M->initialize(s);
        if (st >= fmi2Error) {
            if (!s->core->failed) return fmi2_fail(s, "initialization failed");
            return st;
        }
    }
    s->core->phase = FMI2_PH_STEP;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component s_) {
    CHECK_COMP(s, FMI2_PH_STEP | FMI2_PH_ERROR, "fmi2Terminate");
    s->core->phase = FMI2_PH_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component s_) {
    CHECK_COMP(s, PH_ANY, "fmi2Reset");
    reset_block(s);
    return fmi2OK;
}

/* ------------------------------------------------------------------------------------------ */
/* getting and setting values                                                                  */

fmi2Status fmi2GetReal(fmi2Component s_, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    CHECK_COMP(s, GET_MASK, "fmi2GetReal");
    if (!check_vrs(s, "fmi2GetReal", FMI2_REAL, vr, nvr, value)) return fmi2Error;
    preview(s);
    for (size_t k = 0; k < nvr; ++k) value[k] = s->r[find_var(vr[k])->index];
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component s_, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    CHECK_COMP(s, GET_MASK, "fmi2GetInteger");
    if (!check_vrs(s, "fmi2GetInteger", FMI2_INTEGER, vr, nvr, value)) return fmi2Error;
    preview(s);
    for (size_t k = 0; k < nvr; ++k) value[k] = s->i[find_var(vr[k])->index];
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component s_, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    CHECK_COMP(s, GET_MASK, "fmi2GetBoolean");
    if (!check_vrs(s, "fmi2GetBoolean", FMI2_BOOLEAN, vr, nvr, value)) return fmi2Error;
    preview(s);
    for (size_t k = 0; k < nvr; ++k) value[k] = s->b[find_var(vr[k])->index];
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component s_, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    CHECK_COMP(s, GET_MASK, "fmi2GetString");
    if (!check_vrs(s, "fmi2GetString", FMI2_STRING, vr, nvr, value)) return fmi2Error;
    preview(s);
    for (size_t k = 0; k < nvr; ++k) value[k] = fmi2_string(s, find_var(vr[k])->index);
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component s_, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    CHECK_COMP(s, SET_MASK, "fmi2SetReal");
    if (!check_vrs(s, "fmi2SetReal", FMI2_REAL, vr, nvr, value)) return fmi2Error;
    for (size_t k = 0; k < nvr; ++k)    /* all or nothing */
        if (!settable(s, "fmi2SetReal", find_var(vr[k]))) return fmi2Error;
    for (size_t k = 0; k < nvr; ++k) {
        const unsigned idx = find_var(vr[k])->index;
        s->r[idx] = value[k];
        s->rder[idx] = 0.0;        /* a new value without derivative: held (FMI 2.0 semantics) */
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component s_, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    CHECK_COMP(s, SET_MASK, "fmi2SetInteger");
    if (!check_vrs(s, "fmi2SetInteger", FMI2_INTEGER, vr, nvr, value)) return fmi2Error;
    for (size_t k = 0; k < nvr; ++k)
        if (!settable(s, "fmi2SetInteger", find_var(vr[k]))) return fmi2Error;
    for (size_t k = 0; k < nvr; ++k) s->i[find_var(vr[k])->index] = value[k];
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component s_, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    CHECK_COMP(s, SET_MASK, "fmi2SetBoolean");
    if (!check_vrs(s, "fmi2SetBoolean", FMI2_BOOLEAN, vr, nvr, value)) return fmi2Error;
    for (size_t k = 0; k < nvr; ++k)
        if (!settable(s, "fmi2SetBoolean", find_var(vr[k]))) return fmi2Error;
    for (size_t k = 0; k < nvr; ++k)
        s->b[find_var(vr[k])->index] = value[k] ? fmi2True : fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component s_, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    CHECK_COMP(s, SET_MASK, "fmi2SetString");
    if (!check_vrs(s, "fmi2SetString", FMI2_STRING, vr, nvr, value)) return fmi2Error;
    for (size_t k = 0; k < nvr; ++k) {
        const Fmi2Var *v = find_var(vr[k]);
        if (!settable(s, "fmi2SetString", v)) return fmi2Error;
        if (!value[k]) {
            fmi2_log(s, fmi2Error, "fmi2SetString: NULL string for '%s'", v->name);
            return fmi2Error;
        }
        if (strlen(value[k]) > FMI2_STRING_MAX) {
            fmi2_log(s, fmi2Error, "fmi2SetString: the value for '%s' is longer than %d bytes",
                     v->name, FMI2_STRING_MAX);
            return fmi2Error;
        }
    }
    for (size_t k = 0; k < nvr; ++k) {
        char *dst = fmi2_string(s, find_var(vr[k])->index);
        memset(dst, 0, STR_SLOT);
        memcpy(dst, value[k], strlen(value[k]));
    }
    return fmi2OK;
}

/* ------------------------------------------------------------------------------------------ */
/* FMU state                                                                                   */

static StateHead *state_of(fmi2FMUstate st) {
    StateHead *h = (StateHead *)st;
    return (h && h->magic == STATE_MAGIC) ? h : NULL;
}

static unsigned char *state_block(StateHead *h) { return (unsigned char *)h + align16(sizeof *h); }

static StateHead *new_state(Fmi2Slave *s, const char *fn) {
    StateHead *h = (StateHead *)mem_alloc(&s->cb, 1, align16(sizeof(StateHead)) + s->block_size);
    if (!h) {
        fmi2_log(s, fmi2Error, "%s: out of memory", fn);
        return NULL;
    }
    h->magic = STATE_MAGIC;
    h->size = s->block_size;
    return h;
}

fmi2Status fmi2GetFMUstate(fmi2Component s_, fmi2FMUstate *FMUstate) {
    CHECK_COMP(s, PH_ANY, "fmi2GetFMUstate");
    if (!FMUstate) {
        fmi2_log(s, fmi2Error, "fmi2GetFMUstate: FMUstate pointer is NULL");
        return fmi2Error;
    }
    StateHead *h = (StateHead *)*FMUstate;
    if (h && (!state_of(h) || h->size != s->block_size)) {
        fmi2_log(s, fmi2Error, "fmi2GetFMUstate: *FMUstate is not a state of this FMU (pass NULL "
                 "for a new one)");
        return fmi2Error;
    }
    if (!h && !(h = new_state(s, "fmi2GetFMUstate"))) return fmi2Error;
    memcpy(state_block(h), s->block, s->block_size);
    *FMUstate = h;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component s_, fmi2FMUstate FMUstate) {
    CHECK_COMP(s, PH_ANY, "fmi2SetFMUstate");
    StateHead *h = state_of(FMUstate);
    if (!h || h->size != s->block_size) {
        fmi2_log(s, fmi2Error, "fmi2SetFMUstate: not a state of this FMU (NULL or freed)");
        return fmi2Error;
    }
    memcpy(s->block, state_block(h), s->block_size);
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component s_, fmi2FMUstate *FMUstate) {
    CHECK_COMP(s, PH_ANY, "fmi2FreeFMUstate");
    if (!FMUstate || !*FMUstate) return fmi2OK;
    StateHead *h = state_of(*FMUstate);
    if (!h) {
        fmi2_log(s, fmi2Error, "fmi2FreeFMUstate: not a state of this FMU (freed twice?)");
        return fmi2Error;
    }
    h->magic = 0;
    mem_free(&s->cb, h);
    *FMUstate = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component s_, fmi2FMUstate FMUstate, size_t *size) {
    CHECK_COMP(s, PH_ANY, "fmi2SerializedFMUstateSize");
    StateHead *h = state_of(FMUstate);
    if (!h || h->size != s->block_size || !size) {
        fmi2_log(s, fmi2Error, "fmi2SerializedFMUstateSize: invalid FMU state or size pointer");
        return fmi2Error;
    }
    *size = sizeof(SerHead) + s->block_size;
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component s_, fmi2FMUstate FMUstate,
                                 fmi2Byte serializedState[], size_t size) {
    CHECK_COMP(s, PH_ANY, "fmi2SerializeFMUstate");
    StateHead *h = state_of(FMUstate);
    if (!h || h->size != s->block_size || !serializedState) {
        fmi2_log(s, fmi2Error, "fmi2SerializeFMUstate: invalid FMU state or buffer");
        return fmi2Error;
    }
    if (size < sizeof(SerHead) + s->block_size) {
        fmi2_log(s, fmi2Error, "fmi2SerializeFMUstate: buffer of %zu bytes is too small (%zu "
                 "needed)", size, sizeof(SerHead) + s->block_size);
        return fmi2Error;
    }
    SerHead sh;
    memset(&sh, 0, sizeof sh);
    memcpy(sh.magic, SER_MAGIC, 8);
    sh.version = SER_VERSION;
    sh.data_size = (uint32_t)s->block_size;
    strncpy(sh.guid, M->guid, sizeof sh.guid - 1);
    memcpy(serializedState, &sh, sizeof sh);
    memcpy(serializedState + sizeof sh, state_block(h), s->block_size);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component s_, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    CHECK_COMP(s, PH_ANY, "fmi2DeSerializeFMUstate");
    SerHead sh;
    if (!serializedState || !FMUstate) {
        fmi2_log(s, fmi2Error, "fmi2DeSerializeFMUstate: NULL buffer or FMUstate pointer");
        return fmi2Error;
    }
    if (size != sizeof(SerHead) + s->block_size) {
        fmi2_log(s, fmi2Error, "fmi2DeSerializeFMUstate: %zu bytes, expected %zu: not a "
                 "serialized state of this FMU", size, sizeof(SerHead) + s->block_size);
        return fmi2Error;
    }
    memcpy(&sh, serializedState, sizeof sh);
    sh.guid[sizeof sh.guid - 1] = '\0';
    if (memcmp(sh.magic, SER_MAGIC, 8) != 0 || sh.version != SER_VERSION ||
        sh.data_size != s->block_size) {
        fmi2_log(s, fmi2Error, "fmi2DeSerializeFMUstate: not a serialized state of this FMU "
                 "(bad header)");
        return fmi2Error;
    }
    if (strcmp(sh.guid, M->guid) != 0) {
        fmi2_log(s, fmi2Error, "fmi2DeSerializeFMUstate: the state was serialized by another "
                 "build (GUID %.40s, this build %s)", sh.guid, M->guid);
        return fmi2Error;
    }
    const Fmi2Core *core = (const Fmi2Core *)(serializedState + sizeof sh);
    int phase;
    memcpy(&phase, &core->phase, sizeof phase);
    if (!(phase == FMI2_PH_INSTANTIATED || phase == FMI2_PH_INIT || phase == FMI2_PH_STEP ||
          phase == FMI2_PH_ERROR || phase == FMI2_PH_TERMINATED)) {
        fmi2_log(s, fmi2Error, "fmi2DeSerializeFMUstate: corrupt state (phase %d)", phase);
        return fmi2Error;
    }
    StateHead *h = (StateHead *)*FMUstate;
    if (h && (!state_of(h) || h->size != s->block_size)) {
        fmi2_log(s, fmi2Error, "fmi2DeSerializeFMUstate: *FMUstate is not a state of this FMU");
        return fmi2Error;
    }
    if (!h && !(h = new_state(s, "fmi2DeSerializeFMUstate"))) return fmi2Error;
    unsigned char *blk = state_block(h);
    memcpy(blk, serializedState + sizeof sh, s->block_size);
    /* terminate every text of the copy, whatever the buffer held */
    ((Fmi2Core *)blk)->failmsg[FMI2_MSG - 1] = '\0';
    const Layout L = layout();
    for (unsigned k = 0; k < M->n_string; ++k) blk[L.str + (size_t)k * STR_SLOT + FMI2_STRING_MAX] = 0;
    *FMUstate = h;
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component s_, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    CHECK_COMP(s, PH_ANY, "fmi2GetDirectionalDerivative");
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown;
    (void)dvUnknown;
    fmi2_log(s, fmi2Error, "fmi2GetDirectionalDerivative is not supported "
             "(providesDirectionalDerivative = false)");
    return fmi2Error;
}

/* ------------------------------------------------------------------------------------------ */
/* co-simulation                                                                              */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component s_, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    CHECK_COMP(s, PH_ANY, "fmi2SetRealInputDerivatives");
    char b[40];
    if (!M->can_interpolate_inputs) {
        fmi2_log(s, fmi2Error, "fmi2SetRealInputDerivatives is not supported "
                 "(canInterpolateInputs = false)");
        return fmi2Error;
    }
    if (!phase_ok(s, SET_MASK, "fmi2SetRealInputDerivatives")) return fmi2Error;
    if (nvr && !order) {
        fmi2_log(s, fmi2Error, "fmi2SetRealInputDerivatives: NULL order array with nvr = %zu",
                 nvr);
        return fmi2Error;
    }
    if (!check_vrs(s, "fmi2SetRealInputDerivatives", FMI2_REAL, vr, nvr, value)) return fmi2Error;
    for (size_t k = 0; k < nvr; ++k) {     /* all or nothing */
        const Fmi2Var *v = find_var(vr[k]);
        if (v->causality != FMI2_INPUT) {
            fmi2_log(s, fmi2Error, "fmi2SetRealInputDerivatives: '%s' (value reference %u) is not "
                     "an input", v->name, (unsigned)v->vr);
            return fmi2Error;
        }
        if (order[k] < 1) {
            fmi2_log(s, fmi2Error, "fmi2SetRealInputDerivatives: order %d for '%s' must be >= 1",
                     (int)order[k], v->name);
            return fmi2Error;
        }
        if (!isfinite(value[k])) {
            fmi2_log(s, fmi2Error, "fmi2SetRealInputDerivatives: derivative of '%s' = %s is not "
                     "finite", v->name, fmi2_fmtnum(value[k], b));
            return fmi2Error;
        }
    }
    fmi2Status st = fmi2OK;
    for (size_t k = 0; k < nvr; ++k) {
        const Fmi2Var *v = find_var(vr[k]);
        if (order[k] == 1 && (!M->interpolates_input || M->interpolates_input(v))) {
            s->rder[v->index] = value[k];
        } else {
            fmi2_log(s, fmi2Warning, "fmi2SetRealInputDerivatives: order %d derivative of '%s' "
                     "ignored (%s)", (int)order[k], v->name, order[k] == 1 ?
                     "this input is held over the step" : "only order 1 is used");
            st = fmi2Warning;
        }
    }
    return st;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component s_, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[], fmi2Real value[]) {
    CHECK_COMP(s, PH_ANY, "fmi2GetRealOutputDerivatives");
    if (M->max_output_derivative_order < 1) {
        fmi2_log(s, fmi2Error, "fmi2GetRealOutputDerivatives is not supported "
                 "(maxOutputDerivativeOrder = 0)");
        return fmi2Error;
    }
    if (!phase_ok(s, GET_MASK, "fmi2GetRealOutputDerivatives")) return fmi2Error;
    if (nvr && !order) {
        fmi2_log(s, fmi2Error, "fmi2GetRealOutputDerivatives: NULL order array with nvr = %zu",
                 nvr);
        return fmi2Error;
    }
    if (!check_vrs(s, "fmi2GetRealOutputDerivatives", FMI2_REAL, vr, nvr, value)) return fmi2Error;
    for (size_t k = 0; k < nvr; ++k) {
        const Fmi2Var *v = find_var(vr[k]);
        if (v->causality != FMI2_OUTPUT) {
            fmi2_log(s, fmi2Error, "fmi2GetRealOutputDerivatives: '%s' (value reference %u) is "
                     "not an output", v->name, (unsigned)v->vr);
            return fmi2Error;
        }
        if (order[k] < 1 || order[k] > M->max_output_derivative_order) {
            fmi2_log(s, fmi2Error, "fmi2GetRealOutputDerivatives: order %d for '%s' is outside "
                     "1..%d (maxOutputDerivativeOrder)", (int)order[k], v->name,
                     M->max_output_derivative_order);
            return fmi2Error;
        }
    }
    preview(s);
    for (size_t k = 0; k < nvr; ++k) {
        const fmi2Status st = M->output_derivative(s, find_var(vr[k]), (int)order[k], &value[k]);
        if (st >= fmi2Error) return st;
    }
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component s_, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    Fmi2Slave *s = (Fmi2Slave *)s_;
    char b1[40], b2[40];
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!s || s->magic != COMP_MAGIC) return fmi2Error;
    const double t = currentCommunicationPoint, h = communicationStepSize;
    if (s->core->failed) {
        fmi2_log(s, fmi2Error, "doStep refused after an earlier error: %s", s->core->failmsg);
        return fmi2Error;
    }
    if (s->core->phase != FMI2_PH_STEP) {
        phase_ok(s, FMI2_PH_STEP, "fmi2DoStep (before fmi2ExitInitializationMode or after "
                 "fmi2Terminate)");
        return fmi2Error;
    }
    if (!(h > 0.0) || !isfinite(h)) {
        fmi2_log(s, fmi2Error, "doStep with step size %s at t = %s: must be > 0",
                 fmi2_fmtnum(h, b1), fmi2_fmtnum(t, b2));
        return fmi2Error;
    }
    if (!isfinite(t)) {
        fmi2_log(s, fmi2Error, "doStep at t = %s: the communication point must be finite",
                 fmi2_fmtnum(t, b1));
        return fmi2Error;
    }
    for (unsigned k = 0; k < M->n_real; ++k) {
        if (isfinite(s->r[k])) continue;     /* the values first, the variable table only for a */
        const Fmi2Var *v = fmi2_real_var(s, k);    /* non-finite one (same check, same order) */
        if (v->causality == FMI2_INPUT)
            return fmi2_fail(s, "input '%s' = %s is not finite at t = %s", v->name,
                             fmi2_fmtnum(s->r[k], b1), fmi2_fmtnum(t, b2));
    }
    const fmi2Status st = M->do_step(s, t, h);
    if (st >= fmi2Error) return st;
    s->core->time = t + h;
    return st;
}

fmi2Status fmi2CancelStep(fmi2Component s_) {
    CHECK_COMP(s, PH_ANY, "fmi2CancelStep");
    fmi2_log(s, fmi2Error, "fmi2CancelStep: doStep is synchronous here (it never returns "
             "fmi2Pending); nothing to cancel");
    return fmi2Error;
}

fmi2Status fmi2GetStatus(fmi2Component s_, const fmi2StatusKind k, fmi2Status *value) {
    CHECK_COMP(s, STATUS_MASK, "fmi2GetStatus");
    (void)value;
    fmi2_log(s, fmi2Discard, "fmi2GetStatus(%d): not available (doStep is synchronous and never "
             "returns fmi2Pending)", (int)k);
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component s_, const fmi2StatusKind k, fmi2Real *value) {
    CHECK_COMP(s, STATUS_MASK, "fmi2GetRealStatus");
    if (k == fmi2LastSuccessfulTime && value) {
        *value = s->core->time;
        return fmi2OK;
    }
    fmi2_log(s, fmi2Discard, "fmi2GetRealStatus(%d): only fmi2LastSuccessfulTime is available",
             (int)k);
    return fmi2Discard;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component s_, const fmi2StatusKind k, fmi2Integer *value) {
    CHECK_COMP(s, STATUS_MASK, "fmi2GetIntegerStatus");
    (void)value;
    fmi2_log(s, fmi2Discard, "fmi2GetIntegerStatus(%d): not available", (int)k);
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component s_, const fmi2StatusKind k, fmi2Boolean *value) {
    CHECK_COMP(s, STATUS_MASK, "fmi2GetBooleanStatus");
    if (k == fmi2Terminated && value) {
        *value = fmi2False;   /* the slave never asks to end the simulation */
        return fmi2OK;
    }
    fmi2_log(s, fmi2Discard, "fmi2GetBooleanStatus(%d): only fmi2Terminated is available", (int)k);
    return fmi2Discard;
}

fmi2Status fmi2GetStringStatus(fmi2Component s_, const fmi2StatusKind k, fmi2String *value) {
    CHECK_COMP(s, STATUS_MASK, "fmi2GetStringStatus");
    (void)value;
    fmi2_log(s, fmi2Discard, "fmi2GetStringStatus(%d): not available (no asynchronous doStep)",
             (int)k);
    return fmi2Discard;
}
