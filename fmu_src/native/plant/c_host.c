/*
 * c_host.c -- a tiny FMI 2.0 co-simulation host in plain C (no Python anywhere): dlopen the
 * NativeAuvPlant shared library, run it, print the final state.  Used by
 * tests/test_native_plant.py; build and run by hand with
 *
 *     unzip build/NativeAuvPlant.fmu -d /tmp/nap
 *     gcc -O2 -I<fmpy>/c-code -I/tmp/nap/sources fmu_src/native/plant/c_host.c -o /tmp/nap/host -ldl -lm
 *     env -i /tmp/nap/host /tmp/nap/binaries/linux64/NativeAuvPlant.so 1000 0.01
 *
 * Usage: c_host LIBRARY [N_STEPS [H [CYCLES]]]
 *   runs N_STEPS doSteps of H seconds with the input sequence of the agreement test (the same
 *   formulas as inputs() in tests/test_native_plant.py), prints "x = ..." etc. with 17 digits,
 *   checks a get/set/serialize FMU-state round trip and a few illegal calls, then instantiates
 *   and frees CYCLES more instances and prints the heap growth per cycle (mallinfo2).
 * Exit status 0 if everything behaved, 1 otherwise.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <malloc.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi2Functions.h"
#define FMI2_NO_TABLES         /* only the macros of the generated header */
#include "auv_plant_vars.h"   /* value references and GUID (from the FMU's sources/) */

static int n_errors_logged = 0;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    va_list ap;
    (void)env;
    if (status >= fmi2Error) n_errors_logged++;
    fprintf(stderr, "[%s|%s|%d] ", name, category, (int)status);
    va_start(ap, message);
    vfprintf(stderr, message, ap);
    va_end(ap);
    fputc('\n', stderr);
}

#define LOAD(name)                                                          \
    name##TYPE *name = (name##TYPE *)dlsym(lib, #name);                     \
    if (!name) { fprintf(stderr, "missing symbol %s\n", #name); return 1; }

#define CHECK(call)                                                         \
    do {                                                                    \
        fmi2Status st_ = (call);                                            \
        if (st_ != fmi2OK) {                                                \
            fprintf(stderr, "%s returned %d\n", #call, (int)st_);           \
            return 1;                                                       \
        }                                                                   \
    } while (0)

static void inputs(double t, double u[12]) {
    u[0] = 3.0 + 1.5 * sin(0.2 * t);
    u[1] = 2.0 * sin(0.13 * t + 0.3);
    u[2] = -1.0 + 2.0 * sin(0.07 * t);
    u[3] = 0.3 * sin(0.31 * t);
    u[4] = 0.8 * cos(0.17 * t);
    u[5] = 0.02 * sin(0.5 * t);
    u[6] = 0.01 * cos(0.3 * t);
    u[7] = 0.015 * sin(0.2 * t + 1.0);
    u[8] = 0.002 * sin(0.4 * t);
    u[9] = 0.003 * cos(0.25 * t);
    u[10] = t >= 5.0 ? 0.5 : 0.0;
    u[11] = 0.5235987755982988;
}

int main(int argc, char **argv) {
    if (argc < 2) {
        fprintf(stderr, "usage: %s LIBRARY [N_STEPS [H [CYCLES]]]\n", argv[0]);
        return 2;
    }
    const long n = argc > 2 ? atol(argv[2]) : 1000;
    const double h = argc > 3 ? atof(argv[3]) : 0.01;
    const long cycles = argc > 4 ? atol(argv[4]) : 1000;
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 1; }
    LOAD(fmi2Instantiate) LOAD(fmi2FreeInstance) LOAD(fmi2SetupExperiment)
    LOAD(fmi2EnterInitializationMode) LOAD(fmi2ExitInitializationMode) LOAD(fmi2Terminate)
    LOAD(fmi2SetReal) LOAD(fmi2GetReal) LOAD(fmi2DoStep) LOAD(fmi2GetFMUstate)
    LOAD(fmi2SetFMUstate) LOAD(fmi2FreeFMUstate) LOAD(fmi2SerializedFMUstateSize)
    LOAD(fmi2SerializeFMUstate) LOAD(fmi2DeSerializeFMUstate) LOAD(fmi2GetVersion)

    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    printf("fmi2GetVersion = %s\n", fmi2GetVersion());
    fmi2Component c = fmi2Instantiate("c_host", fmi2CoSimulation, FMI2_GUID, "", &cb, fmi2False,
                                      fmi2False);
    if (!c) { fprintf(stderr, "fmi2Instantiate failed\n"); return 1; }
    CHECK(fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    CHECK(fmi2EnterInitializationMode(c));
    const fmi2ValueReference pvr[] = {VR_x0, VR_y0, VR_z0, VR_theta0, VR_psi0, VR_u0, VR_v0,
                                      VR_r0, VR_tau_X_max, VR_tau_N_max};
    const double pval[] = {60.0, 1.0, 2.0, 0.05, 1.5707963267948966, 0.3, 0.01, 0.01, 4.0, 0.6};
    CHECK(fmi2SetReal(c, pvr, 10, pval));
    CHECK(fmi2ExitInitializationMode(c));

    const fmi2ValueReference ivr[] = {VR_tau_X, VR_tau_Y, VR_tau_Z, VR_tau_M, VR_tau_N,
                                      VR_dist_x, VR_dist_y, VR_dist_z, VR_dist_theta,
                                      VR_dist_psi, VR_current_speed, VR_current_direction};
    const fmi2ValueReference ovr[] = {VR_x, VR_y, VR_z, VR_theta, VR_psi, VR_u, VR_v, VR_w,
                                      VR_q, VR_r};
    static const char *onames[] = {"x", "y", "z", "theta", "psi", "u", "v", "w", "q", "r"};
    double u[12], y[10], y2[10];
    fmi2FMUstate half = NULL;
    struct timespec w0, w1;
    clock_gettime(CLOCK_MONOTONIC, &w0);
    for (long k = 0; k < n; ++k) {
        const double t = (double)k * h;
        if (k == n / 2) CHECK(fmi2GetFMUstate(c, &half));
        inputs(t, u);
        CHECK(fmi2SetReal(c, ivr, 12, u));
        CHECK(fmi2DoStep(c, t, h, fmi2True));
    }
    clock_gettime(CLOCK_MONOTONIC, &w1);
    CHECK(fmi2GetReal(c, ovr, 10, y));
    for (int i = 0; i < 10; ++i) printf("%s = %.17g\n", onames[i], y[i]);
    printf("us per step (inputs + fmi2SetReal + fmi2DoStep) = %.3f\n",
           n ? ((double)(w1.tv_sec - w0.tv_sec) * 1e6 + (double)(w1.tv_nsec - w0.tv_nsec) * 1e-3) / (double)n
             : 0.0);

    /* FMU state: serialize the mid-run state, restore it into a second instance, replay */
    size_t size = 0;
    CHECK(fmi2SerializedFMUstateSize(c, half, &size));
    fmi2Byte *buf = (fmi2Byte *)malloc(size);
    CHECK(fmi2SerializeFMUstate(c, half, buf, size));
    fmi2Component c2 = fmi2Instantiate("c_host_2", fmi2CoSimulation, FMI2_GUID, "", &cb,
                                       fmi2False, fmi2False);
    if (!c2) return 1;
    fmi2FMUstate restored = NULL;
    CHECK(fmi2DeSerializeFMUstate(c2, buf, size, &restored));
    CHECK(fmi2SetFMUstate(c2, restored));
    for (long k = n / 2; k < n; ++k) {
        const double t = (double)k * h;
        inputs(t, u);
        CHECK(fmi2SetReal(c2, ivr, 12, u));
        CHECK(fmi2DoStep(c2, t, h, fmi2True));
    }
    CHECK(fmi2GetReal(c2, ovr, 10, y2));
    int same = memcmp(y, y2, sizeof y) == 0;
    printf("state round trip identical = %d\n", same);
    CHECK(fmi2FreeFMUstate(c2, &restored));
    CHECK(fmi2FreeFMUstate(c, &half));
    free(buf);

    /* illegal calls: error status, a log line, no crash */
    const fmi2ValueReference bad = 9999;
    const int before = n_errors_logged;
    int illegal_ok = fmi2GetReal(c, &bad, 1, y) == fmi2Error && fmi2DoStep(c, 0.0, -1.0, fmi2True) == fmi2Error;
    illegal_ok = illegal_ok && n_errors_logged == before + 2;
    printf("illegal calls refused = %d\n", illegal_ok);

    CHECK(fmi2Terminate(c));
    CHECK(fmi2Terminate(c2));
    fmi2FreeInstance(c);
    fmi2FreeInstance(c2);

    /* repeated instantiate / initialize / free: heap growth per cycle */
    struct mallinfo2 m0 = mallinfo2();
    for (long k = -1; k < cycles; ++k) {   /* k = -1: warm-up, not counted */
        if (k == 0) m0 = mallinfo2();
        fmi2Component ci = fmi2Instantiate("cycle", fmi2CoSimulation, FMI2_GUID, "", &cb,
                                           fmi2False, fmi2False);
        if (!ci) return 1;
        CHECK(fmi2SetupExperiment(ci, fmi2False, 0.0, 0.0, fmi2False, 0.0));
        CHECK(fmi2EnterInitializationMode(ci));
        CHECK(fmi2ExitInitializationMode(ci));
        CHECK(fmi2DoStep(ci, 0.0, h, fmi2True));
        fmi2FMUstate s = NULL;
        CHECK(fmi2GetFMUstate(ci, &s));
        CHECK(fmi2FreeFMUstate(ci, &s));
        CHECK(fmi2Terminate(ci));
        fmi2FreeInstance(ci);
    }
    struct mallinfo2 m1 = mallinfo2();
    printf("heap bytes per instantiate/free cycle = %.3f (%ld cycles)\n",
           cycles ? ((double)m1.uordblks - (double)m0.uordblks) / (double)cycles : 0.0, cycles);
    dlclose(lib);
    return (same && illegal_ok) ? 0 : 1;
}
