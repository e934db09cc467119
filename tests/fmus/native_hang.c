/* Test fixture (tests/test_cloop.py): a native FMI 2.0 co-simulation FMU whose fmi2DoStep hangs
 * for good (an endless C loop that only SIGKILL ends) once t >= hang_time, or fails with
 * fmi2Error at t >= fail_time. Output y = t + h after each step. Value references: 0 hang_time,
 * 1 fail_time, 2 y. No FMI headers: the functions fmpy loads, with their C types. */
#include <stdlib.h>
#include <stddef.h>

#if defined(_WIN32)
#define EXP __declspec(dllexport)
#else
#define EXP __attribute__((visibility("default")))
#endif

typedef struct { void (*logger)(void *, const char *, int, const char *, const char *, ...);
                 void *(*alloc)(size_t, size_t); void (*free)(void *); void *step_finished;
                 void *env; } callbacks;
typedef struct { double v[3]; const callbacks *cb; char name[64]; } inst;

EXP const char *fmi2GetTypesPlatform(void) { return "default"; }
EXP const char *fmi2GetVersion(void) { return "2.0"; }
EXP int fmi2SetDebugLogging(void *c, int on, size_t n, const char *const cat[]) { (void)c; (void)on; (void)n; (void)cat; return 0; }
EXP void *fmi2Instantiate(const char *name, int type, const char *guid, const char *res,
                          const callbacks *cb, int visible, int logging)
{
    (void)type; (void)guid; (void)res; (void)visible; (void)logging;
    inst *s = calloc(1, sizeof *s);
    if (!s) return NULL;
    s->v[0] = 1e300; s->v[1] = 1e300; s->cb = cb;
    for (int i = 0; name && name[i] && i < 63; i++) s->name[i] = name[i];
    return s;
}
EXP void fmi2FreeInstance(void *c) { free(c); }
EXP int fmi2SetupExperiment(void *c, int a, double b, double t0, int d, double e) { (void)c; (void)a; (void)b; (void)t0; (void)d; (void)e; return 0; }
EXP int fmi2EnterInitializationMode(void *c) { (void)c; return 0; }
EXP int fmi2ExitInitializationMode(void *c) { (void)c; return 0; }
EXP int fmi2Terminate(void *c) { (void)c; return 0; }
EXP int fmi2Reset(void *c) { (void)c; return 0; }
EXP int fmi2GetReal(void *c, const unsigned *vr, size_t n, double *v)
{ inst *s = c; for (size_t i = 0; i < n; i++) { if (vr[i] > 2) return 3; v[i] = s->v[vr[i]]; } return 0; }
EXP int fmi2SetReal(void *c, const unsigned *vr, size_t n, const double *v)
{ inst *s = c; for (size_t i = 0; i < n; i++) { if (vr[i] > 2) return 3; s->v[vr[i]] = v[i]; } return 0; }
#define NOVALS(name, T) EXP int name(void *c, const unsigned *vr, size_t n, T v) { (void)c; (void)vr; (void)v; return n ? 3 : 0; }
NOVALS(fmi2GetInteger, int *)
NOVALS(fmi2GetBoolean, int *)
NOVALS(fmi2GetString, const char **)
NOVALS(fmi2SetInteger, const int *)
NOVALS(fmi2SetBoolean, const int *)
NOVALS(fmi2SetString, const char *const *)
#define ERR0(name) EXP int name() { return 3; }
ERR0(fmi2GetFMUstate) ERR0(fmi2SetFMUstate) ERR0(fmi2FreeFMUstate) ERR0(fmi2SerializedFMUstateSize)
ERR0(fmi2SerializeFMUstate) ERR0(fmi2DeSerializeFMUstate) ERR0(fmi2GetDirectionalDerivative)
ERR0(fmi2SetRealInputDerivatives) ERR0(fmi2GetRealOutputDerivatives) ERR0(fmi2CancelStep)
ERR0(fmi2GetStatus) ERR0(fmi2GetRealStatus) ERR0(fmi2GetIntegerStatus) ERR0(fmi2GetBooleanStatus)
ERR0(fmi2GetStringStatus)
EXP int fmi2DoStep(void *c, double t, double h, int flag)
{
    (void)flag;
    inst *s = c;
    if (t >= s->v[0] - 1e-12) {
        volatile unsigned long long k = 0;
        for (;;) k++;             /* hang for good */
    }
    if (t >= s->v[1] - 1e-12) {
        s->cb->logger(s->cb->env, s->name, 3, "logStatusError", "native fixture failure on purpose");
        return 3;
    }
    s->v[2] = t + h;
    return 0;
}
