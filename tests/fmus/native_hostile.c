/* Test fixture (tests/test_robustness.py): a native FMI 2.0 co-simulation FMU that misbehaves
 * on purpose, each behaviour switched on by a parameter (0 = off). In fmi2DoStep:
 *   fork_mode   1: fork a child that sleeps for an hour (same process group), 2: the child moves
 *               to its own process group, 3: the child forks a grandchild that starts its own
 *               session, then exits (the grandchild is the sleeper). Once, at t >= fork_time.
 *   spam_bytes  write that many bytes to stdout and to stderr per step.
 *   alloc_mb    allocate (and touch) that many MiB per step, never freed.
 *   log_bytes   log one message of that many bytes per step.
 *   hang_time   at t >= hang_time hang in an endless loop (only SIGKILL ends it).
 * Outputs: y = t + h, child_pid = the sleeper's pid (0 before). Also logs once, at the first
 * step, a printf-style message with arguments ("%zu GiB"). Value references: see VR_*. */
#include <stdlib.h>
#include <stddef.h>
#include <string.h>
#include <unistd.h>
#include <sys/types.h>

#if defined(_WIN32)
#define EXP __declspec(dllexport)
#else
#define EXP __attribute__((visibility("default")))
#endif

enum { VR_FORK_TIME, VR_FORK_MODE, VR_SPAM, VR_ALLOC, VR_LOG, VR_HANG, VR_Y, VR_CHILD, NV };

typedef struct { void (*logger)(void *, const char *, int, const char *, const char *, ...);
                 void *(*alloc)(size_t, size_t); void (*free)(void *); void *step_finished;
                 void *env; } callbacks;
typedef struct { double v[NV]; const callbacks *cb; char name[64]; int forked; int logged;
                 int pipefd[2]; } inst;

EXP const char *fmi2GetTypesPlatform(void) { return "default"; }
EXP const char *fmi2GetVersion(void) { return "2.0"; }
EXP int fmi2SetDebugLogging(void *c, int on, size_t n, const char *const cat[]) { (void)c; (void)on; (void)n; (void)cat; return 0; }
EXP void *fmi2Instantiate(const char *name, int type, const char *guid, const char *res,
                          const callbacks *cb, int visible, int logging)
{
    (void)type; (void)guid; (void)res; (void)visible; (void)logging;
    inst *s = calloc(1, sizeof *s);
    if (!s) return NULL;
    s->v[VR_FORK_TIME] = 1e300; s->v[VR_HANG] = 1e300; s->cb = cb;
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
{ inst *s = c; for (size_t i = 0; i < n; i++) { if (vr[i] >= NV) return 3; v[i] = s->v[vr[i]]; } return 0; }
EXP int fmi2SetReal(void *c, const unsigned *vr, size_t n, const double *v)
{ inst *s = c; for (size_t i = 0; i < n; i++) { if (vr[i] >= NV) return 3; s->v[vr[i]] = v[i]; } return 0; }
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

static void sleeper(int report_fd)
{
    pid_t me = getpid();
    if (write(report_fd, &me, sizeof me) != (ssize_t)sizeof me) _exit(1);
    close(report_fd);
    sleep(3600);
    _exit(0);
}

static pid_t start_child(int mode)
{
    int fd[2];
    if (pipe(fd) != 0) return -1;
    pid_t pid = fork();
    if (pid == 0) {
        close(fd[0]);
        if (mode == 2) setpgid(0, 0);
        if (mode == 3) {
            if (fork() == 0) { setsid(); sleeper(fd[1]); }
            _exit(0);
        }
        sleeper(fd[1]);
    }
    close(fd[1]);
    pid_t got = -1;
    if (pid > 0 && read(fd[0], &got, sizeof got) != (ssize_t)sizeof got) got = -1;
    close(fd[0]);
    return got;
}

static void spam(int fd, size_t n)
{
    char buf[4096];
    memset(buf, 'x', sizeof buf);
    buf[sizeof buf - 1] = '\n';
    while (n > 0) {
        size_t k = n < sizeof buf ? n : sizeof buf;
        ssize_t w = write(fd, buf, k);
        if (w <= 0) return;
        n -= (size_t)w;
    }
}

EXP int fmi2DoStep(void *c, double t, double h, int flag)
{
    (void)flag;
    inst *s = c;
    if (!s->logged) {
        s->logged = 1;
        s->cb->logger(s->cb->env, s->name, 0, "logAll", "reserved %zu GiB for %s", (size_t)2, "the test");
    }
    if (t >= s->v[VR_HANG] - 1e-12) {
        volatile unsigned long long k = 0;
        for (;;) k++;
    }
    if (s->v[VR_FORK_MODE] > 0 && !s->forked && t >= s->v[VR_FORK_TIME] - 1e-12) {
        s->forked = 1;
        s->v[VR_CHILD] = (double)start_child((int)s->v[VR_FORK_MODE]);
    }
    if (s->v[VR_SPAM] > 0) {
        spam(1, (size_t)s->v[VR_SPAM]);
        spam(2, (size_t)s->v[VR_SPAM]);
    }
    if (s->v[VR_ALLOC] > 0) {
        size_t n = (size_t)(s->v[VR_ALLOC] * 1048576.0);
        char *p = malloc(n);
        if (p) for (size_t i = 0; i < n; i += 4096) p[i] = 1;
    }
    if (s->v[VR_LOG] > 0) {
        size_t n = (size_t)s->v[VR_LOG];
        char *m = malloc(n + 1);
        if (m) {
            memset(m, 'L', n);
            m[n] = 0;
            s->cb->logger(s->cb->env, s->name, 0, "logAll", m);   /* no %: the text itself */
            free(m);
        }
    }
    s->v[VR_Y] = t + h;
    return 0;
}
