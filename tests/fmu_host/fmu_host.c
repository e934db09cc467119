/*
 * fmu_host.c -- a small generic FMI 2.0 co-simulation master in plain C99 for Linux (dlopen) and
 * Windows (LoadLibrary), so the same host runs an FMU's linux64 .so natively and its win64 .dll
 * under wine and the two results can be compared (tests/test_win64.py, issue 16).
 *
 * Build:
 *     gcc -O2 -std=c99 -I<fmpy>/c-code tests/fmu_host/fmu_host.c -o fmu_host -ldl
 *     x86_64-w64-mingw32-gcc -O2 -std=c99 -I<fmpy>/c-code tests/fmu_host/fmu_host.c \
 *         -o fmu_host.exe -static-libgcc -static
 *
 * Usage:
 *     fmu_host [-n STEPS] [-h STEP] [-t START] [-s INST.VAR=VALUE]... [-c SRC.OUT=DST.IN]...
 *              [-p INST.VAR]... [-l] INST=FMU_DIR...
 *
 *   INST=FMU_DIR  an extracted FMU (modelDescription.xml, binaries/<platform>/<id>.<ext>) run as
 *                 instance INST (several: a loop of FMUs, e.g. plant + controller)
 *   -s            set a Real/Integer/Boolean/String variable in initialization mode (parameters,
 *                 constant inputs)
 *   -c            connection: before every step, all outputs are read, then the inputs set
 *                 (Jacobi), then every instance steps from t to t + STEP
 *   -p            print this variable at the end (default: every output of every instance)
 *   -l            loggingOn = fmi2True
 *
 * Prints "INST.VAR = VALUE" (Reals with %.17g) after the last step, "# ..." lines with the
 * platform, the FMI functions found, the step count and the wall time of the step loop.
 * Exit status 0 if every call returned fmi2OK (or fmi2Warning), 1 otherwise, 2 on usage errors.
 */
#if !defined(_WIN32)
#define _POSIX_C_SOURCE 200809L
#endif

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2FunctionTypes.h"

typedef void (*fn_t)(void);   /* a generic function pointer (ISO C: no object <-> function casts) */

#if defined(_WIN32)
#include <windows.h>
#define PLATFORM "win64"
#define LIBEXT ".dll"
#define SEP '\\'
typedef HMODULE lib_t;
static lib_t lib_open(const char *path) {
    return LoadLibraryExA(path, NULL, LOAD_WITH_ALTERED_SEARCH_PATH);
}
static fn_t lib_sym(lib_t l, const char *name) { return (fn_t)GetProcAddress(l, name); }
static void lib_close(lib_t l) { FreeLibrary(l); }
static const char *lib_error(void) {
    static char buf[64];
    snprintf(buf, sizeof buf, "Windows error %lu", (unsigned long)GetLastError());
    return buf;
}
static double now_seconds(void) {
    LARGE_INTEGER f, c;
    QueryPerformanceFrequency(&f);
    QueryPerformanceCounter(&c);
    return (double)c.QuadPart / (double)f.QuadPart;
}
#else
#include <dlfcn.h>
#include <time.h>
#if defined(__APPLE__)
#define PLATFORM "darwin64"
#define LIBEXT ".dylib"
#else
#define PLATFORM "linux64"
#define LIBEXT ".so"
#endif
#define SEP '/'
typedef void *lib_t;
static lib_t lib_open(const char *path) { return dlopen(path, RTLD_NOW | RTLD_LOCAL); }
static fn_t lib_sym(lib_t l, const char *name) {
    void *p = dlsym(l, name);
    fn_t f;
    memcpy(&f, &p, sizeof f);   /* POSIX guarantees the representations agree */
    return f;
}
static void lib_close(lib_t l) { dlclose(l); }
static const char *lib_error(void) { return dlerror(); }
static double now_seconds(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}
#endif

#define MAX_INST 16
#define MAX_ITEMS 256

/* ----------------------------------------------------------------------------- FMI functions */

#define FMI2_FUNCTIONS(X)                                                                       \
    X(GetTypesPlatform) X(GetVersion) X(SetDebugLogging) X(Instantiate) X(FreeInstance)         \
    X(SetupExperiment) X(EnterInitializationMode) X(ExitInitializationMode) X(Terminate)        \
    X(Reset) X(GetReal) X(GetInteger) X(GetBoolean) X(GetString) X(SetReal) X(SetInteger)      \
    X(SetBoolean) X(SetString) X(GetFMUstate) X(SetFMUstate) X(FreeFMUstate)                   \
    X(SerializedFMUstateSize) X(SerializeFMUstate) X(DeSerializeFMUstate)                      \
    X(GetDirectionalDerivative) X(SetRealInputDerivatives) X(GetRealOutputDerivatives)         \
    X(DoStep) X(CancelStep) X(GetStatus) X(GetRealStatus) X(GetIntegerStatus)                  \
    X(GetBooleanStatus) X(GetStringStatus)

typedef struct {
#define X(f) fmi2##f##TYPE *f;
    FMI2_FUNCTIONS(X)
#undef X
} Api;

/* --------------------------------------------------------------------- model description */

typedef enum { T_REAL, T_INTEGER, T_BOOLEAN, T_STRING } VarType;

typedef struct {
    char name[128];
    fmi2ValueReference vr;
    VarType type;
    int is_output;
} Var;

typedef struct {
    char name[64];
    char dir[1024];
    char guid[128];
    char ident[128];
    Var *vars;
    int nvars;
    lib_t lib;
    Api api;
    fmi2Component c;
} Inst;

static Inst inst[MAX_INST];
static int ninst = 0;

static void fail(const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    fputs("fmu_host: ", stderr);
    vfprintf(stderr, fmt, ap);
    fputc('\n', stderr);
    va_end(ap);
    exit(1);
}

static char *read_file(const char *path) {
    FILE *f = fopen(path, "rb");
    if (!f) return NULL;
    size_t cap = 1 << 16, len = 0, n;
    char *buf = (char *)malloc(cap + 1);
    while (buf && (n = fread(buf + len, 1, cap - len, f)) > 0) {
        len += n;
        if (len == cap) buf = (char *)realloc(buf, (cap *= 2) + 1);
    }
    fclose(f);
    if (buf) buf[len] = '\0';
    return buf;
}

/* attribute NAME="..." inside the tag [tag, end): unescaped into out; 1 if found */
static int attr(const char *tag, const char *end, const char *name, char *out, size_t n) {
    size_t ln = strlen(name);
    for (const char *p = tag; p && p < end; ++p) {
        p = strstr(p, name);
        if (!p || p >= end) return 0;
        if ((p[-1] == ' ' || p[-1] == '\t' || p[-1] == '\n' || p[-1] == '\r') && p[ln] == '='
            && p[ln + 1] == '"') {
            const char *v = p + ln + 2;
            size_t k = 0;
            while (*v && *v != '"' && v < end && k + 1 < n) {
                if (*v == '&') {
                    static const char *ent[] = {"&amp;", "&lt;", "&gt;", "&quot;", "&apos;"};
                    static const char chr[] = "&<>\"'";
                    int done = 0;
                    for (int e = 0; e < 5 && !done; ++e) {
                        size_t le = strlen(ent[e]);
                        if (strncmp(v, ent[e], le) == 0) { out[k++] = chr[e]; v += le; done = 1; }
                    }
                    if (done) continue;
                }
                out[k++] = *v++;
            }
            out[k] = '\0';
            return 1;
        }
    }
    return 0;
}

static void parse_model_description(Inst *in) {
    char path[1200];
    snprintf(path, sizeof path, "%s%cmodelDescription.xml", in->dir, SEP);
    char *xml = read_file(path);
    if (!xml) fail("cannot read %s", path);
    const char *md = strstr(xml, "<fmiModelDescription");
    if (!md) fail("%s: no <fmiModelDescription>", path);
    if (!attr(md, strchr(md, '>'), "guid", in->guid, sizeof in->guid)) fail("%s: no guid", path);
    const char *cs = strstr(xml, "<CoSimulation");
    if (!cs || !attr(cs, strchr(cs, '>'), "modelIdentifier", in->ident, sizeof in->ident))
        fail("%s: no CoSimulation modelIdentifier", path);
    int cap = 64;
    in->vars = (Var *)calloc((size_t)cap, sizeof(Var));
    for (const char *p = strstr(xml, "<ScalarVariable"); p; p = strstr(p + 1, "<ScalarVariable")) {
        const char *end = strchr(p, '>');
        char buf[128];
        if (!end) break;
        if (in->nvars == cap) in->vars = (Var *)realloc(in->vars, sizeof(Var) * (size_t)(cap *= 2));
        Var *v = &in->vars[in->nvars];
        memset(v, 0, sizeof *v);
        if (!attr(p, end, "name", v->name, sizeof v->name)) continue;
        if (!attr(p, end, "valueReference", buf, sizeof buf)) continue;
        v->vr = (fmi2ValueReference)strtoul(buf, NULL, 10);
        v->is_output = attr(p, end, "causality", buf, sizeof buf) && strcmp(buf, "output") == 0;
        const char *t = end + 1;
        while (*t == ' ' || *t == '\t' || *t == '\r' || *t == '\n') ++t;
        if (strncmp(t, "<Real", 5) == 0) v->type = T_REAL;
        else if (strncmp(t, "<Integer", 8) == 0 || strncmp(t, "<Enumeration", 12) == 0) v->type = T_INTEGER;
        else if (strncmp(t, "<Boolean", 8) == 0) v->type = T_BOOLEAN;
        else if (strncmp(t, "<String", 7) == 0) v->type = T_STRING;
        else continue;
        in->nvars++;
    }
    free(xml);
}

/* "INST.VAR" -> instance and variable, or fail */
static void lookup(const char *ref, Inst **pi, Var **pv) {
    const char *dot = strchr(ref, '.');
    if (!dot) fail("'%s' is not INST.VAR", ref);
    for (int i = 0; i < ninst; ++i) {
        if (strlen(inst[i].name) != (size_t)(dot - ref) || strncmp(inst[i].name, ref, (size_t)(dot - ref)))
            continue;
        for (int k = 0; k < inst[i].nvars; ++k)
            if (strcmp(inst[i].vars[k].name, dot + 1) == 0) {
                *pi = &inst[i];
                *pv = &inst[i].vars[k];
                return;
            }
        fail("instance %s has no variable '%s'", inst[i].name, dot + 1);
    }
    fail("no instance '%.*s' (in '%s')", (int)(dot - ref), ref, ref);
}

/* ---------------------------------------------------------------------------- callbacks */

static void host_logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                        fmi2String category, fmi2String message, ...) {
    va_list ap;
    (void)env;
    fprintf(stderr, "[%s|%s|%d] ", name ? name : "?", category ? category : "?", (int)status);
    va_start(ap, message);
    vfprintf(stderr, message, ap);
    va_end(ap);
    fputc('\n', stderr);
}

static int n_bad = 0;

static void check(fmi2Status st, const char *what, const Inst *in) {
    if (st > fmi2Warning) {
        fprintf(stderr, "fmu_host: %s of %s returned status %d\n", what, in->name, (int)st);
        n_bad++;
    }
}

/* --------------------------------------------------------------------------------- main */

typedef struct { Inst *i; Var *v; char value[256]; } Setting;
typedef struct { Inst *si; Var *sv; Inst *di; Var *dv; } Conn;
typedef struct { Inst *i; Var *v; } Probe;

static void usage(void) {
    fprintf(stderr, "usage: fmu_host [-n STEPS] [-h STEP] [-t START] [-s INST.VAR=VALUE]... "
                    "[-c SRC.OUT=DST.IN]... [-p INST.VAR]... [-l] INST=FMU_DIR...\n");
    exit(2);
}

static void set_value(Setting *s) {
    Inst *in = s->i;
    const fmi2ValueReference vr = s->v->vr;
    switch (s->v->type) {
    case T_REAL: {
        char *e;
        fmi2Real x = strtod(s->value, &e);
        if (*e) fail("'%s' is not a number", s->value);
        check(in->api.SetReal(in->c, &vr, 1, &x), "fmi2SetReal", in);
        break;
    }
    case T_INTEGER: {
        fmi2Integer x = (fmi2Integer)strtol(s->value, NULL, 10);
        check(in->api.SetInteger(in->c, &vr, 1, &x), "fmi2SetInteger", in);
        break;
    }
    case T_BOOLEAN: {
        fmi2Boolean x = (strcmp(s->value, "true") == 0 || strcmp(s->value, "1") == 0);
        check(in->api.SetBoolean(in->c, &vr, 1, &x), "fmi2SetBoolean", in);
        break;
    }
    case T_STRING: {
        fmi2String x = s->value;
        check(in->api.SetString(in->c, &vr, 1, &x), "fmi2SetString", in);
        break;
    }
    }
}

static void print_value(Inst *in, Var *v) {
    const fmi2ValueReference vr = v->vr;
    switch (v->type) {
    case T_REAL: {
        fmi2Real x = 0;
        check(in->api.GetReal(in->c, &vr, 1, &x), "fmi2GetReal", in);
        printf("%s.%s = %.17g\n", in->name, v->name, x);
        break;
    }
    case T_INTEGER: {
        fmi2Integer x = 0;
        check(in->api.GetInteger(in->c, &vr, 1, &x), "fmi2GetInteger", in);
        printf("%s.%s = %d\n", in->name, v->name, (int)x);
        break;
    }
    case T_BOOLEAN: {
        fmi2Boolean x = 0;
        check(in->api.GetBoolean(in->c, &vr, 1, &x), "fmi2GetBoolean", in);
        printf("%s.%s = %d\n", in->name, v->name, (int)x);
        break;
    }
    case T_STRING: {
        fmi2String x = NULL;
        check(in->api.GetString(in->c, &vr, 1, &x), "fmi2GetString", in);
        printf("%s.%s = %s\n", in->name, v->name, x ? x : "");
        break;
    }
    }
}

static void copy_value(Conn *c) {
    const fmi2ValueReference s = c->sv->vr, d = c->dv->vr;
    switch (c->sv->type) {
    case T_REAL: {
        fmi2Real x;
        check(c->si->api.GetReal(c->si->c, &s, 1, &x), "fmi2GetReal", c->si);
        check(c->di->api.SetReal(c->di->c, &d, 1, &x), "fmi2SetReal", c->di);
        break;
    }
    case T_INTEGER: {
        fmi2Integer x;
        check(c->si->api.GetInteger(c->si->c, &s, 1, &x), "fmi2GetInteger", c->si);
        check(c->di->api.SetInteger(c->di->c, &d, 1, &x), "fmi2SetInteger", c->di);
        break;
    }
    case T_BOOLEAN: {
        fmi2Boolean x;
        check(c->si->api.GetBoolean(c->si->c, &s, 1, &x), "fmi2GetBoolean", c->si);
        check(c->di->api.SetBoolean(c->di->c, &d, 1, &x), "fmi2SetBoolean", c->di);
        break;
    }
    case T_STRING:
        fail("String connections are not supported");
    }
}

int main(int argc, char **argv) {
    long n = 1000;
    double h = 0.01, t0 = 0.0;
    int logging = 0;
    static const char *sets[MAX_ITEMS], *conns[MAX_ITEMS], *probes[MAX_ITEMS];
    int nsets = 0, nconns = 0, nprobes = 0;

    for (int a = 1; a < argc; ++a) {
        const char *o = argv[a];
        if (o[0] == '-' && o[1] && !o[2] && strchr("nhtscp", o[1])) {
            if (a + 1 >= argc) usage();
            const char *val = argv[++a];
            switch (o[1]) {
            case 'n': n = atol(val); break;
            case 'h': h = atof(val); break;
            case 't': t0 = atof(val); break;
            case 's': if (nsets < MAX_ITEMS) sets[nsets++] = val; break;
            case 'c': if (nconns < MAX_ITEMS) conns[nconns++] = val; break;
            case 'p': if (nprobes < MAX_ITEMS) probes[nprobes++] = val; break;
            }
        } else if (strcmp(o, "-l") == 0) {
            logging = 1;
        } else if (o[0] == '-') {
            usage();
        } else {
            if (ninst == MAX_INST) fail("at most %d FMUs", MAX_INST);
            Inst *in = &inst[ninst++];
            const char *eq = strchr(o, '=');
            if (!eq) fail("'%s' is not INST=FMU_DIR", o);
            snprintf(in->name, sizeof in->name, "%.*s", (int)(eq - o), o);
            snprintf(in->dir, sizeof in->dir, "%s", eq + 1);
            for (char *p = in->dir; *p; ++p) if (*p == '/' || *p == '\\') *p = SEP;
        }
    }
    if (ninst == 0 || n < 0 || !(h > 0)) usage();
    printf("# platform = %s\n", PLATFORM);

    fmi2CallbackFunctions cb = {host_logger, calloc, free, NULL, NULL};
    for (int i = 0; i < ninst; ++i) {
        Inst *in = &inst[i];
        parse_model_description(in);
        char path[1400], uri[1400];
        snprintf(path, sizeof path, "%s%cbinaries%c%s%c%s%s", in->dir, SEP, SEP, PLATFORM, SEP,
                 in->ident, LIBEXT);
        in->lib = lib_open(path);
        if (!in->lib) fail("cannot load %s: %s", path, lib_error());
        int found = 0, total = 0;
#define X(f)                                                                        \
        total++;                                                                    \
        in->api.f = (fmi2##f##TYPE *)lib_sym(in->lib, "fmi2" #f);                   \
        if (in->api.f) found++; else fprintf(stderr, "fmu_host: %s: fmi2" #f " not exported\n", path);
        FMI2_FUNCTIONS(X)
#undef X
        printf("# %s: %s%s, %d of %d FMI 2.0 functions found, fmi2GetVersion = %s\n", in->name,
               in->ident, LIBEXT, found, total, in->api.GetVersion ? in->api.GetVersion() : "?");
        if (found != total) fail("%s lacks FMI 2.0 functions", path);
        /* resources URI: file:///C:/dir/resources (Windows) or file:///dir/resources */
        char fwd[1100];
        snprintf(fwd, sizeof fwd, "%s", in->dir);
        for (char *p = fwd; *p; ++p) if (*p == '\\') *p = '/';
        snprintf(uri, sizeof uri, "file://%s%s/resources", fwd[0] == '/' ? "" : "/", fwd);
        in->c = in->api.Instantiate(in->name, fmi2CoSimulation, in->guid, uri, &cb, fmi2False,
                                    logging ? fmi2True : fmi2False);
        if (!in->c) fail("fmi2Instantiate of %s failed", in->name);
    }

    Setting *st = (Setting *)calloc((size_t)nsets + 1, sizeof(Setting));
    for (int k = 0; k < nsets; ++k) {
        const char *eq = strchr(sets[k], '=');
        char ref[256];
        if (!eq) fail("'%s' is not INST.VAR=VALUE", sets[k]);
        snprintf(ref, sizeof ref, "%.*s", (int)(eq - sets[k]), sets[k]);
        lookup(ref, &st[k].i, &st[k].v);
        snprintf(st[k].value, sizeof st[k].value, "%s", eq + 1);
    }
    Conn *cn = (Conn *)calloc((size_t)nconns + 1, sizeof(Conn));
    for (int k = 0; k < nconns; ++k) {
        const char *eq = strchr(conns[k], '=');
        char ref[256];
        if (!eq) fail("'%s' is not SRC.OUT=DST.IN", conns[k]);
        snprintf(ref, sizeof ref, "%.*s", (int)(eq - conns[k]), conns[k]);
        lookup(ref, &cn[k].si, &cn[k].sv);
        lookup(eq + 1, &cn[k].di, &cn[k].dv);
        if (cn[k].sv->type != cn[k].dv->type) fail("'%s': the types differ", conns[k]);
    }
    Probe *pr = (Probe *)calloc((size_t)nprobes + 1, sizeof(Probe));
    for (int k = 0; k < nprobes; ++k) lookup(probes[k], &pr[k].i, &pr[k].v);

    const double tend = t0 + (double)n * h;
    for (int i = 0; i < ninst; ++i) {
        check(inst[i].api.SetupExperiment(inst[i].c, fmi2False, 0.0, t0, fmi2True, tend),
              "fmi2SetupExperiment", &inst[i]);
        check(inst[i].api.EnterInitializationMode(inst[i].c), "fmi2EnterInitializationMode", &inst[i]);
    }
    for (int k = 0; k < nsets; ++k) set_value(&st[k]);
    for (int k = 0; k < nconns; ++k) copy_value(&cn[k]);
    for (int i = 0; i < ninst; ++i)
        check(inst[i].api.ExitInitializationMode(inst[i].c), "fmi2ExitInitializationMode", &inst[i]);
    if (n_bad) fail("initialization failed");

    const double w0 = now_seconds();
    long k;
    for (k = 0; k < n && !n_bad; ++k) {
        const double t = t0 + (double)k * h;
        for (int c = 0; c < nconns; ++c) copy_value(&cn[c]);   /* outputs at t -> inputs */
        for (int i = 0; i < ninst; ++i)
            check(inst[i].api.DoStep(inst[i].c, t, h, fmi2True), "fmi2DoStep", &inst[i]);
    }
    const double w1 = now_seconds();
    printf("# steps = %ld of %ld, t = %.17g\n", k, n, t0 + (double)k * h);
    printf("# step loop wall seconds = %.6f (%.3f us per step)\n", w1 - w0,
           k ? (w1 - w0) * 1e6 / (double)k : 0.0);

    if (nprobes) {
        for (int p = 0; p < nprobes; ++p) print_value(pr[p].i, pr[p].v);
    } else {
        for (int i = 0; i < ninst; ++i)
            for (int v = 0; v < inst[i].nvars; ++v)
                if (inst[i].vars[v].is_output) print_value(&inst[i], &inst[i].vars[v]);
    }
    for (int i = 0; i < ninst; ++i) {
        check(inst[i].api.Terminate(inst[i].c), "fmi2Terminate", &inst[i]);
        inst[i].api.FreeInstance(inst[i].c);
        lib_close(inst[i].lib);
        free(inst[i].vars);
    }
    free(st);
    free(cn);
    free(pr);
    fflush(stdout);
    return n_bad ? 1 : 0;
}
