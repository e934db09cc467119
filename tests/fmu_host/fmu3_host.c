/*
 * fmu3_host.c -- a minimal FMI 3.0 Co-Simulation host in plain C99 for Linux (dlopen) and Windows
 * (LoadLibrary): one instance of one FMU binary, stepped with fixed Float64 inputs, so that an
 * FMI 3.0 FMU's x86_64-linux .so (natively) and its x86_64-windows .dll (under wine) can be
 * compared (tests/test_fmi3_win64.py).
 *
 * Build:
 *     gcc -O2 -std=c99 -I<fmpy>/c-code tests/fmu_host/fmu3_host.c -o fmu3_host -ldl
 *     x86_64-w64-mingw32-gcc -O2 -std=c99 -I<fmpy>/c-code tests/fmu_host/fmu3_host.c \
 *         -o fmu3_host.exe -static-libgcc -static
 *
 * Usage:
 *     fmu3_host LIBRARY TOKEN STEPS STEP [VR=VALUE]... -- OUT_VR...
 *
 *   LIBRARY  the shared library (binaries/<platform>/<id>.<ext>)
 *   TOKEN    the modelDescription's instantiationToken
 *   VR=VALUE a Float64 set in initialization mode (an input held over the run, or a parameter)
 *   OUT_VR   a Float64 printed after the last step
 *
 * Prints "# platform = ...", "# steps = N, t = T" and "VR = VALUE" (%.17g) per output.
 * Exit status 0 if every call returned fmi3OK or fmi3Warning, 1 otherwise, 2 on usage errors.
 */
#if !defined(_WIN32)
#define _POSIX_C_SOURCE 200809L
#endif

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3FunctionTypes.h"

typedef void (*fn_t)(void);

#if defined(_WIN32)
#include <windows.h>
#define PLATFORM "x86_64-windows"
static void *open_lib(const char *p) { return (void *)LoadLibraryA(p); }
static fn_t find(void *lib, const char *name) {
    return (fn_t)(void (*)(void))GetProcAddress((HMODULE)lib, name);
}
#else
#include <dlfcn.h>
#define PLATFORM "x86_64-linux"
static void *open_lib(const char *p) { return dlopen(p, RTLD_NOW | RTLD_LOCAL); }
static fn_t find(void *lib, const char *name) {
    fn_t f;
    void *sym = dlsym(lib, name);
    memcpy(&f, &sym, sizeof f);     /* POSIX: a function's address through a data pointer */
    return f;
}
#endif

static void log_message(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                        fmi3String message) {
    (void)env;
    if (status >= fmi3Error) fprintf(stderr, "[%d %s] %s\n", (int)status, category, message);
}

#define MAX_VARS 256

int main(int argc, char **argv) {
    if (argc < 5) {
        fprintf(stderr, "usage: fmu3_host LIBRARY TOKEN STEPS STEP [VR=VALUE]... -- OUT_VR...\n");
        return 2;
    }
    const long steps = strtol(argv[3], NULL, 10);
    const double h = strtod(argv[4], NULL);
    fmi3ValueReference in_vr[MAX_VARS], out_vr[MAX_VARS];
    double in_val[MAX_VARS], out_val[MAX_VARS];
    size_t nin = 0, nout = 0;
    int outs = 0;
    for (int k = 5; k < argc; ++k) {
        if (strcmp(argv[k], "--") == 0) { outs = 1; continue; }
        if (outs && nout < MAX_VARS) {
            out_vr[nout++] = (fmi3ValueReference)strtoul(argv[k], NULL, 10);
        } else if (!outs && nin < MAX_VARS && strchr(argv[k], '=')) {
            in_vr[nin] = (fmi3ValueReference)strtoul(argv[k], NULL, 10);
            in_val[nin++] = strtod(strchr(argv[k], '=') + 1, NULL);
        } else {
            fprintf(stderr, "usage: bad argument '%s'\n", argv[k]);
            return 2;
        }
    }
    void *lib = open_lib(argv[1]);
    if (!lib) { fprintf(stderr, "cannot load %s\n", argv[1]); return 1; }
    fmi3InstantiateCoSimulationTYPE *inst = (fmi3InstantiateCoSimulationTYPE *)find(lib, "fmi3InstantiateCoSimulation");
    fmi3EnterInitializationModeTYPE *enter = (fmi3EnterInitializationModeTYPE *)find(lib, "fmi3EnterInitializationMode");
    fmi3ExitInitializationModeTYPE *exit_init = (fmi3ExitInitializationModeTYPE *)find(lib, "fmi3ExitInitializationMode");
    fmi3SetFloat64TYPE *set = (fmi3SetFloat64TYPE *)find(lib, "fmi3SetFloat64");
    fmi3GetFloat64TYPE *get = (fmi3GetFloat64TYPE *)find(lib, "fmi3GetFloat64");
    fmi3DoStepTYPE *step = (fmi3DoStepTYPE *)find(lib, "fmi3DoStep");
    fmi3TerminateTYPE *term = (fmi3TerminateTYPE *)find(lib, "fmi3Terminate");
    fmi3FreeInstanceTYPE *free_inst = (fmi3FreeInstanceTYPE *)find(lib, "fmi3FreeInstance");
    if (!inst || !enter || !exit_init || !set || !get || !step || !term || !free_inst) {
        fprintf(stderr, "an FMI 3.0 Co-Simulation function is missing\n");
        return 1;
    }
    printf("# platform = %s\n", PLATFORM);
    fmi3Instance c = inst("host", argv[2], "", fmi3False, fmi3False, fmi3False, fmi3False, NULL,
                          0, NULL, log_message, NULL);
    if (!c) return 1;
    int bad = enter(c, fmi3False, 0.0, 0.0, fmi3False, 0.0) > fmi3Warning;
    bad = bad || (nin && set(c, in_vr, nin, in_val, nin) > fmi3Warning);
    bad = bad || exit_init(c) > fmi3Warning;
    double t = 0.0;
    long k = 0;
    for (; !bad && k < steps; ++k) {
        fmi3Boolean ev, te, er;
        double last;
        bad = step(c, t, h, fmi3True, &ev, &te, &er, &last) > fmi3Warning;
        t = (double)(k + 1) * h;
    }
    bad = bad || (nout && get(c, out_vr, nout, out_val, nout) > fmi3Warning);
    printf("# steps = %ld, t = %.17g\n", k, t);
    for (size_t j = 0; !bad && j < nout; ++j) printf("%u = %.17g\n", (unsigned)out_vr[j], out_val[j]);
    term(c);
    free_inst(c);
    return bad ? 1 : 0;
}
