/* The compiled master loop (issue 10 item 5): K macro steps of the Gauss-Seidel or Jacobi
 * schedule of pppauv_cosim.execution.algorithms, entirely in C, through the fmi2 function
 * pointers of each instance (loaded by fmpy), on the master's own ctypes buffers.
 *
 * It makes exactly the FMI calls of the Python reference (algorithms.GaussSeidel / Jacobi and
 * Master._loop / Master._sample), in the same order, with the same arguments, and applies the
 * connections' gain and offset with the same floating-point operations (x * gain + offset,
 * compiled with -ffp-contract=off: no fused multiply-add), so the results are bit-identical.
 * What it also does like the Python master:
 *   - the heartbeat (HB_STEP, HB_TIME, HB_INST, HB_ROWS written into the same double array, a
 *     shared mmap in a worker process) and the stop-request word HB_STOP checked at the start of
 *     every macro step;
 *   - the non-finite checks of connected Real outputs after each instance's step and of recorded
 *     Real values at each sample;
 *   - per-step wall time against simulation.step_timeout (in-process check after the step);
 *   - FMI input derivatives (execution.derivatives): the groups read at the start of the macro
 *     step (Gauss-Seidel snapshot links, every Jacobi link), then before each target's doStep
 *     the late (Gauss-Seidel feedthrough) reads and every fmi2SetRealInputDerivatives;
 *   - recording at the output interval: the row in signal order into a numeric buffer and, when
 *     a formatter is given (CPython's PyOS_double_to_string, the function behind repr(float)),
 *     as the CSV line the Python recorder writes (repr of every value) into a text buffer.
 * On an FMI error (status > fmi2Warning), a non-finite value, a stop request or a slow step it
 * returns to Python with what happened (instance, call, status, time, step); Python raises the
 * master's own failure exceptions, so status.json is written by the unchanged code.
 *
 * FMI 3.0 instances: the cl3_* functions below have the FMI 2.0 signatures the loop calls and
 * call the instance's FMI 3.0 functions (fmi3GetFloat64 ..., fmi3DoStep; Booleans converted),
 * with a cl_fmi3 record as the component; the loop itself does not know the difference.
 *
 * Python side: pppauv_cosim.execution.cloop (the ctypes structures mirror the ones below). */
#define _POSIX_C_SOURCE 200809L
#include <math.h>
#include <stdarg.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#ifdef _WIN32
#include <windows.h>
#else
#include <time.h>
#endif

#if defined(_WIN32)
#define CL_EXPORT __declspec(dllexport)
#else
#define CL_EXPORT __attribute__((visibility("default")))
#endif

typedef int (*values_fn)(void *c, const unsigned int *vr, size_t n, void *v);
typedef int (*dostep_fn)(void *c, double t, double h, int no_set_prior);
typedef int (*deriv_fn)(void *c, const unsigned int *vr, size_t n, const int *order, double *v);
typedef char *(*format_fn)(double x, char code, int precision, int flags, int *type);
typedef void (*free_fn)(void *p);
typedef int (*gil_ensure_fn)(void);
typedef void (*gil_release_fn)(int state);

/* ------------------------------------------------------------------ FMI 3.0 instances */

typedef int (*values3_fn)(void *c, const unsigned int *vr, size_t n, void *v, size_t nv);
typedef int (*deriv3_fn)(void *c, const unsigned int *vr, size_t n, const int *order, double *v,
                         size_t nv);
typedef int (*dostep3_fn)(void *c, double t, double h, bool no_set_prior, bool *event,
                          bool *terminate, bool *early, double *last);

/* the "component" of an FMI 3.0 instance: its fmi3Instance and FMI 3.0 functions */
typedef struct {
    void *inst;
    values3_fn get_float64, set_float64, get_int32, set_int32, get_boolean, set_boolean;
    deriv3_fn get_output_derivatives;
    dostep3_fn do_step;
} cl_fmi3;

CL_EXPORT int cl3_get_float64(void *c, const unsigned int *vr, size_t n, void *v)
{
    const cl_fmi3 *a = c;
    return a->get_float64(a->inst, vr, n, v, n);
}

CL_EXPORT int cl3_set_float64(void *c, const unsigned int *vr, size_t n, void *v)
{
    const cl_fmi3 *a = c;
    return a->set_float64(a->inst, vr, n, v, n);
}

CL_EXPORT int cl3_get_int32(void *c, const unsigned int *vr, size_t n, void *v)
{
    const cl_fmi3 *a = c;
    return a->get_int32(a->inst, vr, n, v, n);
}

CL_EXPORT int cl3_set_int32(void *c, const unsigned int *vr, size_t n, void *v)
{
    const cl_fmi3 *a = c;
    return a->set_int32(a->inst, vr, n, v, n);
}

/* Booleans: the loop's buffers hold fmi2Boolean (int), FMI 3.0 takes bool */
CL_EXPORT int cl3_get_boolean(void *c, const unsigned int *vr, size_t n, void *v)
{
    const cl_fmi3 *a = c;
    bool b[n > 0 ? n : 1];
    int st = a->get_boolean(a->inst, vr, n, b, n);
    for (size_t i = 0; i < n; i++)
        ((int *)v)[i] = b[i] ? 1 : 0;
    return st;
}

CL_EXPORT int cl3_set_boolean(void *c, const unsigned int *vr, size_t n, void *v)
{
    const cl_fmi3 *a = c;
    bool b[n > 0 ? n : 1];
    for (size_t i = 0; i < n; i++)
        b[i] = ((const int *)v)[i] != 0;
    return a->set_boolean(a->inst, vr, n, b, n);
}

CL_EXPORT int cl3_get_output_derivatives(void *c, const unsigned int *vr, size_t n,
                                         const int *order, double *v)
{
    const cl_fmi3 *a = c;
    return a->get_output_derivatives(a->inst, vr, n, order, v, n);
}

CL_EXPORT int cl3_do_step(void *c, double t, double h, int no_set_prior)
{
    const cl_fmi3 *a = c;
    bool event, terminate, early;
    double last;
    return a->do_step(a->inst, t, h, no_set_prior != 0, &event, &terminate, &early, &last);
}

/* ---------------------------------------------------------------------------------------- */

/* one fmi2Set* or fmi2Get* call: function, value references, count, buffer, kind 0 R, 1 I, 2 B */
typedef struct {
    values_fn fn;
    void *comp;
    const unsigned int *vr;
    size_t n;
    void *buf;
    int kind;
    int slot;
} cl_io;

/* one link segment: dst[0:n] = src[0:n] (elem 8 = double, 4 = int), or x * gain + offset */
typedef struct {
    void *dst;
    const void *src;
    size_t n;
    int elem;
    const double *gain;      /* NULL: a plain copy */
    const double *offset;
} cl_link;

typedef struct {
    void *comp;
    dostep_fn do_step;
    long long rate;
    double h;                /* the slot's step h * rate (the Python float) */
    double index;            /* heartbeat HB_INST value */
    int in0, in1;            /* sets: io[in0:in1] */
    int out0, out1;          /* gets: io[out0:out1] */
    const double *rbuf;      /* connected Real outputs (finite check), or NULL */
    int rn;
    int sn0, sn1;            /* snapshot links (Gauss-Seidel, read at the step's start) */
    int ft0, ft1;            /* feedthrough links (Gauss-Seidel, read before the slot steps) */
    int al0, al1;            /* every link (Jacobi) */
    int dv0, dv1;            /* derivative groups into this slot: dtgt[dv0:dv1] */
} cl_slot;

/* one group of FMI input-derivative links from one source slot to one target slot
 * (execution.derivatives._Group): fmi2GetRealOutputDerivatives of the source (order 1) into
 * sbuf, dbuf = sbuf (or sbuf * gain), fmi2SetRealInputDerivatives of the target from dbuf */
typedef struct {
    deriv_fn get;
    void *scomp;
    const unsigned int *svr;
    deriv_fn set;
    void *dcomp;
    const unsigned int *dvr;
    size_t n;
    const int *order;
    double *sbuf;
    double *dbuf;
    const double *gain;      /* NULL: dbuf = sbuf */
    int src, dst;            /* slot indices */
    int at_start;            /* read at the macro step's start (else before the target steps) */
    int pad;
} cl_deriv;

typedef struct {
    int nslots;
    cl_slot *slots;
    cl_io *io;
    cl_link *links;
    int jacobi;
    double t0, h;
    long long n_steps, rec_every;
    volatile double *beat;
    int hb_step, hb_time, hb_inst, hb_rows, hb_stop;
    double step_timeout;     /* s, 0 = none */
    /* recording */
    int nrec;
    cl_io *rec;              /* the recording's get calls, concatenated in this order */
    int nconcat;
    double *concat;          /* scratch: the values of rec in call order */
    int nsig;
    const int *perm;         /* signal j -> position in concat */
    const int *sig_kind;     /* signal j -> 0 R, else integer */
    double *rows;            /* rows_cap x (nsig + 1): time, signals */
    int rows_cap;
    char *text;              /* CSV text of the rows (if fmt) */
    size_t text_cap;
    format_fn fmt;
    free_fn pyfree;
    gil_ensure_fn gil_ensure;
    gil_release_fn gil_release;
    double rows_total;       /* rows recorded so far (HB_ROWS) */
    /* per signal: the bits and the text of the last value formatted (a value that did not
     * change since the last row is not formatted again: same bits, same repr) */
    unsigned long long *last_bits;
    char *last_text;         /* nsig x CL_TEXT_W, NUL-terminated; "" = none yet */
    /* FMI input derivatives (execution.derivatives): the groups, the ones read at the start
     * of every macro step (in this order), and per target slot its groups (cl_slot.dv0/dv1) */
    int nderiv;
    cl_deriv *deriv;
    int nstart;
    const int *dstart;
    const int *dtgt;
    /* the per-step tap (a step observer's block, results.online_metrics): after every macro
     * step m1 its getter calls, then block[nrow][j] = *tap_src[j], tap_t[nrow] = t0 + m1 h;
     * the call returns to Python after the step whose row fills the block (tap_nrow ==
     * tap_cap) or at step tap_stop_m (Python work at that step); a getter status > Warning
     * switches the tap off (tap_status, tap_slot: the observer stops, the run goes on) */
    int tap_on;
    int ntap;
    cl_io *tap_io;
    int tap_ncol;
    double *const *tap_src;
    double *tap_block;
    double *tap_t;
    int tap_cap;
    int tap_nrow;
    long long tap_stop_m;    /* -1: none */
    int tap_status;
    int tap_slot;
} cl_ctx;

#define CL_TEXT_W 32

enum { CL_OK = 0, CL_STOP = 1, CL_FMI = 2, CL_NONFINITE = 3, CL_NONFINITE_REC = 4,
       CL_STEP_TIMEOUT = 5, CL_TEXT_FULL = 6, CL_NONFINITE_IN = 7 };
enum { CALL_SET = 0, CALL_DOSTEP = 1, CALL_GET = 2, CALL_GET_REC = 3, CALL_DGET = 4,
       CALL_DSET = 5 };

typedef struct {
    int code;
    int slot;                /* index in ctx->slots (or -1) */
    int call;                /* CALL_* */
    int kind;                /* io kind of a failed get */
    int status;              /* FMI status */
    int var;                 /* rbuf index (CL_NONFINITE) or concat position (CL_NONFINITE_REC) */
    double t;                /* time of the failure as the Python master names it */
    double value;            /* the non-finite value */
    double took;             /* CL_STEP_TIMEOUT: wall seconds of the step */
    long long m;             /* macro step being executed (or the step that failed) */
    long long m_done;        /* macro steps completed */
    int rows;                /* rows in ctx->rows / ctx->text from this call */
    int pad;
    size_t text_len;
} cl_result;

static double now_s(void)
{
#ifdef _WIN32
    LARGE_INTEGER f, c;
    QueryPerformanceFrequency(&f);
    QueryPerformanceCounter(&c);
    return (double)c.QuadPart / (double)f.QuadPart;
#else
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
#endif
}

static void copy_links(const cl_link *L, int a, int b)
{
    for (int i = a; i < b; i++) {
        const cl_link *k = &L[i];
        if (k->gain == NULL) {
            memcpy(k->dst, k->src, k->n * (size_t)k->elem);
        } else {
            double *d = (double *)k->dst;
            const double *s = (const double *)k->src;
            for (size_t j = 0; j < k->n; j++)
                d[j] = s[j] * k->gain[j] + k->offset[j];
        }
    }
}

/* the setter or getter calls io[a..b) of slot si; the first one failing (status > fmi2Warning)
 * fills r with the call kind and returns 1 */
static int call_io(cl_ctx *C, int si, int a, int b, int call, double t, cl_result *r)
{
    for (int i = a; i < b; i++) {
        const cl_io *io = &C->io[i];
        int st = io->fn(io->comp, io->vr, io->n, io->buf);
        if (st > 1) {
            r->code = CL_FMI; r->slot = si; r->call = call; r->kind = io->kind;
            r->status = st; r->t = t;
            return 1;
        }
    }
    return 0;
}

/* the Real inputs (io kind 0) must be finite before they are set (a gain or offset can
 * overflow a finite output); the first one that is not fills r (CL_NONFINITE_IN) */
static int set_inputs(cl_ctx *C, int si, double t, cl_result *r)
{
    const cl_slot *s = &C->slots[si];
    for (int i = s->in0; i < s->in1; i++) {
        const cl_io *io = &C->io[i];
        if (io->kind != 0)
            continue;
        const double *b = (const double *)io->buf;
        for (size_t j = 0; j < io->n; j++) {
            if (!isfinite(b[j])) {
                r->code = CL_NONFINITE_IN; r->slot = si; r->var = (int)j; r->value = b[j];
                r->t = t;
                return 1;
            }
        }
    }
    return call_io(C, si, s->in0, s->in1, CALL_SET, t, r);
}

static int read_outputs(cl_ctx *C, int si, double t, cl_result *r)
{
    const cl_slot *s = &C->slots[si];
    if (call_io(C, si, s->out0, s->out1, CALL_GET, t, r))
        return 1;
    if (s->rbuf != NULL) {
        for (int i = 0; i < s->rn; i++) {
            double v = s->rbuf[i];
            if (!isfinite(v)) {
                r->code = CL_NONFINITE; r->slot = si; r->var = i; r->value = v; r->t = t;
                return 1;
            }
        }
    }
    return 0;
}

/* _Group.read: the source's output derivatives, times the gains */
static int deriv_read(const cl_deriv *g, double t, cl_result *r)
{
    int st = g->get(g->scomp, g->svr, g->n, g->order, g->sbuf);
    if (st > 1) {
        r->code = CL_FMI; r->slot = g->src; r->call = CALL_DGET; r->status = st; r->t = t;
        return 1;
    }
    if (g->gain == NULL) {
        memcpy(g->dbuf, g->sbuf, g->n * sizeof(double));
    } else {
        for (size_t j = 0; j < g->n; j++)
            g->dbuf[j] = g->sbuf[j] * g->gain[j];
    }
    return 0;
}

/* derivatives.install's do_step wrapper: the late (feedthrough) reads, then every set */
static int deriv_before_step(cl_ctx *C, int si, double t, cl_result *r)
{
    const cl_slot *s = &C->slots[si];
    for (int i = s->dv0; i < s->dv1; i++) {
        const cl_deriv *g = &C->deriv[C->dtgt[i]];
        if (!g->at_start && deriv_read(g, t, r))
            return 1;
    }
    for (int i = s->dv0; i < s->dv1; i++) {
        const cl_deriv *g = &C->deriv[C->dtgt[i]];
        int st = g->set(g->dcomp, g->dvr, g->n, g->order, g->dbuf);
        if (st > 1) {
            r->code = CL_FMI; r->slot = g->dst; r->call = CALL_DSET; r->status = st; r->t = t;
            return 1;
        }
    }
    return 0;
}

static int do_step(cl_ctx *C, int si, double t, double hs, cl_result *r)
{
    const cl_slot *s = &C->slots[si];
    if (s->dv0 < s->dv1 && deriv_before_step(C, si, t, r))
        return 1;
    int st = s->do_step(s->comp, t, hs, 1);
    if (st > 1) {
        r->code = CL_FMI; r->slot = si; r->call = CALL_DOSTEP; r->status = st; r->t = t;
        return 1;
    }
    return 0;
}

static inline double slot_h(const cl_slot *s, long long m, long long n, double h)
{
    return (m + s->rate <= n) ? s->h : (double)(n - m) * h;
}

/* one macro step m at t (algorithms.GaussSeidel.step / Jacobi.step) */
static int macro_step(cl_ctx *C, long long m, double t, cl_result *r)
{
    const long long n = C->n_steps;
    const double h = C->h;
    volatile double *beat = C->beat;
    const int ns = C->nslots;
    for (int i = 0; i < C->nstart; i++) {    /* derivatives.install's step wrapper */
        const cl_deriv *g = &C->deriv[C->dstart[i]];
        beat[C->hb_inst] = C->slots[g->src].index;
        if (deriv_read(g, t, r))
            return 1;
    }
    if (!C->jacobi) {
        for (int i = 0; i < ns; i++) {
            const cl_slot *s = &C->slots[i];
            if (m % s->rate == 0)
                copy_links(C->links, s->sn0, s->sn1);
        }
        for (int i = 0; i < ns; i++) {
            const cl_slot *s = &C->slots[i];
            if (m % s->rate != 0)
                continue;
            copy_links(C->links, s->ft0, s->ft1);
            beat[C->hb_inst] = s->index;
            if (set_inputs(C, i, t, r))
                return 1;
            double hs = slot_h(s, m, n, h);
            if (do_step(C, i, t, hs, r))
                return 1;
            if (read_outputs(C, i, t + hs, r))
                return 1;
        }
        return 0;
    }
    for (int i = 0; i < ns; i++) {
        const cl_slot *s = &C->slots[i];
        if (m % s->rate != 0)
            continue;
        beat[C->hb_inst] = s->index;
        copy_links(C->links, s->al0, s->al1);
        if (set_inputs(C, i, t, r))
            return 1;
    }
    for (int i = 0; i < ns; i++) {
        const cl_slot *s = &C->slots[i];
        if (m % s->rate != 0)
            continue;
        double hs = slot_h(s, m, n, h);
        beat[C->hb_inst] = s->index;
        if (do_step(C, i, t, hs, r))
            return 1;
    }
    for (int i = 0; i < ns; i++) {
        const cl_slot *s = &C->slots[i];
        if (m % s->rate != 0)
            continue;
        double hs = slot_h(s, m, n, h);
        beat[C->hb_inst] = s->index;
        if (read_outputs(C, i, t + hs, r))
            return 1;
    }
    return 0;
}

/* repr(x) of CPython (the shortest decimal that reads back as x; of several, the nearest) by
 * exact integer arithmetic, for normal x with 2^-16 <= |x| < 2^50 (most recorded values); -1
 * for any other x and for the rare cases it does not decide itself (a tie, a nearest candidate
 * outside the round-trip interval): then CPython's own PyOS_double_to_string formats it.
 * Zeros are formatted here too ("0.0", "-0.0").
 * x = m 2^e; the values that read back as x are the interval [L, U] 2^-s around X 2^-s, X = 4m,
 * s = 2 - e (L, U inclusive when m is even: round-half-even). The digits are the k of the
 * largest P such that some k 10^P lies in the interval. tests/test_cloop.py compares it with
 * repr() on millions of values. */
__extension__ typedef unsigned __int128 u128;   /* gcc and clang on 64-bit targets */

/* 10^k for 0 <= k <= 38 (the callers need k <= 30), a table instead of k multiplications (the
 * search below asks for a power per candidate exponent: this was most of fast_repr's time) */
#define CL_E19 10000000000000000000ULL
static const u128 POW10[39] = {
    1ULL, 10ULL, 100ULL, 1000ULL, 10000ULL, 100000ULL, 1000000ULL, 10000000ULL, 100000000ULL,
    1000000000ULL, 10000000000ULL, 100000000000ULL, 1000000000000ULL, 10000000000000ULL,
    100000000000000ULL, 1000000000000000ULL, 10000000000000000ULL, 100000000000000000ULL,
    1000000000000000000ULL, CL_E19,
    (u128)CL_E19 * 10ULL, (u128)CL_E19 * 100ULL, (u128)CL_E19 * 1000ULL,
    (u128)CL_E19 * 10000ULL, (u128)CL_E19 * 100000ULL, (u128)CL_E19 * 1000000ULL,
    (u128)CL_E19 * 10000000ULL, (u128)CL_E19 * 100000000ULL, (u128)CL_E19 * 1000000000ULL,
    (u128)CL_E19 * 10000000000ULL, (u128)CL_E19 * 100000000000ULL,
    (u128)CL_E19 * 1000000000000ULL, (u128)CL_E19 * 10000000000000ULL,
    (u128)CL_E19 * 100000000000000ULL, (u128)CL_E19 * 1000000000000000ULL,
    (u128)CL_E19 * 10000000000000000ULL, (u128)CL_E19 * 100000000000000000ULL,
    (u128)CL_E19 * 1000000000000000000ULL, (u128)CL_E19 * CL_E19};

static u128 pow10_u128(int k)
{
    return POW10[k];
}

/* the multiples k 10^P in the interval: k in [*klo, *khi] (non-empty: return 1); always inlined
 * (gcc and clang): called out of line, its two 128-bit results went through memory and every
 * read-back stalled (a store-to-load forwarding failure, a third of fast_repr's time) */
static inline __attribute__((always_inline)) int
multiples(int P, int s, unsigned long long L, unsigned long long U, int incl, u128 *klo,
          u128 *khi)
{
    u128 lo, hi;
    if (P >= 0) {
        if (P > 30 || s > 90)
            return 0;
        u128 T = pow10_u128(P) << s;
        if (T > (u128)U)
            return 0;
        lo = incl ? ((u128)L + T - 1) / T : (u128)L / T + 1;
        hi = incl ? (u128)U / T : ((u128)U - 1) / T;
    } else {
        u128 p10 = pow10_u128(-P);
        u128 A = (u128)L * p10, B = (u128)U * p10, mask = ((u128)1 << s) - 1;
        lo = incl ? (A >> s) + ((A & mask) != 0) : (A >> s) + 1;
        hi = incl ? (B >> s) : ((B - 1) >> s);
    }
    *klo = lo;
    *khi = hi;
    return lo <= hi;
}

static int fast_repr(double x, char *out)
{
    unsigned long long bits;
    memcpy(&bits, &x, sizeof bits);
    int neg = (int)(bits >> 63);
    int be = (int)((bits >> 52) & 0x7ff);
    unsigned long long f = bits & ((1ULL << 52) - 1);
    if (be == 0 && f == 0) {                      /* repr(0.0), repr(-0.0): a fifth of the */
        memcpy(out, neg ? "-0.0" : "0.0", neg ? 5 : 4);   /* formation's recorded values */
        return neg ? 4 : 3;
    }
    if (be == 0 || be == 0x7ff)
        return -1;
    int e = be - 1075;
    if (e < -68 || e > -3)
        return -1;
    unsigned long long m = f | (1ULL << 52);
    int s = 2 - e;
    unsigned long long X = 4 * m, U = X + 2, L = (f == 0 && be > 1) ? X - 1 : X - 2;
    int incl = (m & 1) == 0;
    int E = (int)floor((double)(e + 52) * 0.30102999566398120);   /* floor(log10 x) or one less */
    int P = E - 18;
    if (P < -21)
        P = -21;                                  /* U 10^21 < 2^128; still <= E - 16 here */
    u128 klo, khi, a, b;
    if (!multiples(P, s, L, U, incl, &klo, &khi))
        return -1;
    while (P < 30 && multiples(P + 1, s, L, U, incl, &a, &b)) {
        P++;
        klo = a;
        khi = b;
    }
    /* the nearest k to X 2^-s / 10^P */
    u128 k, twice_rem, unit;
    if (P >= 0) {
        u128 T = pow10_u128(P) << s;
        k = (u128)X / T;
        twice_rem = 2 * ((u128)X - k * T);
        unit = T;
    } else {
        u128 Xr = (u128)X * pow10_u128(-P);
        k = Xr >> s;
        twice_rem = 2 * (Xr & (((u128)1 << s) - 1));
        unit = (u128)1 << s;
    }
    if (twice_rem == unit)
        return -1;                                /* a tie: leave it to CPython */
    if (twice_rem > unit)
        k += 1;
    if (k < klo || k > khi)
        return -1;                                /* the nearest is outside: CPython decides */
    /* the digits of k, two at a time from the right (a division by 100 per pair) */
    static const char DIG2[] = "00010203040506070809101112131415161718192021222324252627282930"
                               "31323334353637383940414243444546474849505152535455565758596061"
                               "6263646566676869707172737475767778798081828384858687888990919293"
                               "949596979899";
    char dbuf[24];
    int pos = 24;
    unsigned long long kk = (unsigned long long)k;
    while (kk >= 100) {
        unsigned d = (unsigned)(kk % 100);
        kk /= 100;
        pos -= 2;
        dbuf[pos] = DIG2[2 * d];
        dbuf[pos + 1] = DIG2[2 * d + 1];
    }
    if (kk >= 10) {
        pos -= 2;
        dbuf[pos] = DIG2[2 * kk];
        dbuf[pos + 1] = DIG2[2 * kk + 1];
    } else if (kk) {
        dbuf[--pos] = (char)('0' + kk);
    }
    int n = 24 - pos;
    if (n == 0 || n > 17)
        return -1;
    const char *dig = dbuf + pos;
    int decpt = n + P;                            /* x = 0.d1d2..dn 10^decpt */
    char *p = out;
    if (neg)
        *p++ = '-';
    if (decpt <= -4 || decpt > 16) {              /* CPython's 'r' mode: exponent notation */
        *p++ = dig[0];
        if (n > 1) {
            *p++ = '.';
            memcpy(p, dig + 1, (size_t)(n - 1));
            p += n - 1;
        }
        int ex = decpt - 1;
        *p++ = 'e';
        *p++ = ex < 0 ? '-' : '+';
        if (ex < 0)
            ex = -ex;
        if (ex >= 100)
            *p++ = (char)('0' + ex / 100);
        *p++ = (char)('0' + (ex / 10) % 10);
        *p++ = (char)('0' + ex % 10);
    } else if (decpt <= 0) {
        *p++ = '0';
        *p++ = '.';
        for (int i = 0; i < -decpt; i++)
            *p++ = '0';
        memcpy(p, dig, (size_t)n);
        p += n;
    } else if (decpt < n) {
        memcpy(p, dig, (size_t)decpt);
        p += decpt;
        *p++ = '.';
        memcpy(p, dig + decpt, (size_t)(n - decpt));
        p += n - decpt;
    } else {
        memcpy(p, dig, (size_t)n);
        p += n;
        for (int i = n; i < decpt; i++)
            *p++ = '0';
        *p++ = '.';
        *p++ = '0';
    }
    *p = '\0';
    return (int)(p - out);
}

/* for the tests: fast_repr's text of x (length), or -1 where CPython formats it */
/* The FMI logger of every instance: the message is a printf format (FMI 2.0), expanded here
 * (a ctypes callback cannot read C variable arguments) and handed to the Python sink. */
typedef void (*cl_log_fn)(void *, const char *, int, const char *, const char *);
static cl_log_fn cl_log_sink = NULL;

CL_EXPORT void cl_set_log_sink(cl_log_fn f) { cl_log_sink = f; }

CL_EXPORT void cl_log_message(void *env, const char *name, int status, const char *category,
                              const char *fmt, ...)
{
    char small[4096];
    va_list ap, again;
    if (cl_log_sink == NULL)
        return;
    if (fmt == NULL) {
        cl_log_sink(env, name, status, category, NULL);
        return;
    }
    va_start(ap, fmt);
    va_copy(again, ap);
    int n = vsnprintf(small, sizeof small, fmt, ap);
    va_end(ap);
    if (n < 0) {
        cl_log_sink(env, name, status, category, fmt);
    } else if ((size_t)n < sizeof small) {
        cl_log_sink(env, name, status, category, small);
    } else {
        char *big = malloc((size_t)n + 1);
        if (big != NULL) {
            vsnprintf(big, (size_t)n + 1, fmt, again);
            cl_log_sink(env, name, status, category, big);
            free(big);
        } else {
            cl_log_sink(env, name, status, category, small);
        }
    }
    va_end(again);
}

CL_EXPORT int cl_repr(double x, char *out)
{
    return fast_repr(x, out);
}

/* append repr(x) (CPython's float repr) or the integer to the text buffer */
static int put_value(cl_ctx *C, char **p, char *end, double x, int integer)
{
    if (integer) {
        int k = snprintf(*p, (size_t)(end - *p), "%d", (int)x);
        if (k < 0 || k >= end - *p)
            return 1;
        *p += k;
        return 0;
    }
    char fast[40];
    int kf = fast_repr(x, fast);
    if (kf > 0) {
        if (kf >= end - *p)
            return 1;
        memcpy(*p, fast, (size_t)kf);
        *p += kf;
        return 0;
    }
    char *s = C->fmt(x, 'r', 0, 2 /* Py_DTSF_ADD_DOT_0 */, NULL);
    if (s == NULL)
        return 1;
    size_t k = strlen(s);
    int full = (ptrdiff_t)k >= end - *p;
    if (!full) {
        memcpy(*p, s, k);
        *p += k;
    }
    C->pyfree(s);
    return full;
}

/* Master._sample(tn): the recording's gets, the finite check, the row */
static int sample(cl_ctx *C, double tn, cl_result *r)
{
    volatile double *beat = C->beat;
    int pos = 0;
    for (int i = 0; i < C->nrec; i++) {
        const cl_io *io = &C->rec[i];
        beat[C->hb_inst] = C->slots[io->slot].index;
        int st = io->fn(io->comp, io->vr, io->n, io->buf);
        if (st > 1) {
            r->code = CL_FMI; r->slot = io->slot; r->call = CALL_GET_REC; r->kind = io->kind;
            r->status = st; r->t = tn;
            return 1;
        }
        if (io->kind == 0) {
            memcpy(C->concat + pos, io->buf, io->n * sizeof(double));
        } else {
            const int *b = (const int *)io->buf;
            for (size_t j = 0; j < io->n; j++)
                C->concat[pos + (int)j] = (double)b[j];
        }
        pos += (int)io->n;
    }
    pos = 0;
    for (int i = 0; i < C->nrec; i++) {
        const cl_io *io = &C->rec[i];
        if (io->kind == 0) {
            for (size_t j = 0; j < io->n; j++) {
                double v = C->concat[pos + (int)j];
                if (!isfinite(v)) {
                    r->code = CL_NONFINITE_REC; r->slot = io->slot; r->var = pos + (int)j;
                    r->value = v; r->t = tn;
                    return 1;
                }
            }
        }
        pos += (int)io->n;
    }
    double *row = C->rows + (size_t)r->rows * (size_t)(C->nsig + 1);
    row[0] = tn;
    for (int j = 0; j < C->nsig; j++)
        row[j + 1] = C->concat[C->perm[j]];
    if (C->fmt != NULL) {
        char *p = C->text + r->text_len, *end = C->text + C->text_cap;
        int gil = C->gil_ensure();
        int full = put_value(C, &p, end, tn, 0);
        for (int j = 0; j < C->nsig && !full; j++) {
            if (p >= end) { full = 1; break; }
            *p++ = ',';
            double x = row[j + 1];
            unsigned long long bits;
            memcpy(&bits, &x, sizeof bits);
            char *cache = C->last_text + (size_t)j * CL_TEXT_W;
            if (cache[0] != '\0' && C->last_bits[j] == bits) {
                size_t k = strlen(cache);
                if ((ptrdiff_t)k >= end - p) { full = 1; break; }
                memcpy(p, cache, k);
                p += k;
                continue;
            }
            char *at = p;
            full = put_value(C, &p, end, x, C->sig_kind[j]);
            size_t k = (size_t)(p - at);
            if (!full && k < CL_TEXT_W) {
                memcpy(cache, at, k);
                cache[k] = '\0';
                C->last_bits[j] = bits;
            } else {
                cache[0] = '\0';
            }
        }
        C->gil_release(gil);
        if (full || p >= end) {
            r->code = CL_TEXT_FULL; r->t = tn;   /* cannot happen: Python sizes the buffer */
            return 1;
        }
        *p++ = '\n';
        r->text_len = (size_t)(p - C->text);
    }
    r->rows += 1;
    C->rows_total += 1.0;
    beat[C->hb_rows] = C->rows_total;
    return 0;
}

/* the tap's row after macro step m1 (OnlineMetrics.step -> _read_row) */
static void tap_row(cl_ctx *C, double t)
{
    for (int i = 0; i < C->ntap; i++) {
        const cl_io *io = &C->tap_io[i];
        int st = io->fn(io->comp, io->vr, io->n, io->buf);
        if (st > 1) {
            C->tap_on = 0; C->tap_status = st; C->tap_slot = io->slot;
            return;
        }
    }
    double *row = C->tap_block + (size_t)C->tap_nrow * (size_t)C->tap_ncol;
    for (int j = 0; j < C->tap_ncol; j++)
        row[j] = *C->tap_src[j];
    C->tap_t[C->tap_nrow] = t;
    C->tap_nrow += 1;
}

/* Run macro steps m_begin .. m_max-1 (Master._loop), returning early after rows_max rows, on a
 * stop request or a failure. r->m_done: steps completed. Returns r->code. */
CL_EXPORT int cl_run(cl_ctx *C, long long m_begin, long long m_max, int rows_max, cl_result *r)
{
    memset(r, 0, sizeof *r);
    r->slot = -1;
    const long long n = C->n_steps, rec = C->rec_every;
    const double t0 = C->t0, h = C->h, st_to = C->step_timeout;
    volatile double *beat = C->beat;
    if (rows_max > C->rows_cap)
        rows_max = C->rows_cap;
    r->m_done = m_begin;
    for (long long m = m_begin; m < m_max; m++) {
        double t = t0 + (double)m * h;
        r->m = m;
        if (beat[C->hb_stop] != 0.0) {
            r->code = CL_STOP; r->t = t;
            return r->code;
        }
        beat[C->hb_step] = (double)m;
        beat[C->hb_time] = t;
        double c0 = st_to > 0.0 ? now_s() : 0.0;
        if (macro_step(C, m, t, r))
            return r->code;
        long long m1 = m + 1;
        r->m_done = m1;
        if (C->tap_on)
            tap_row(C, t0 + (double)m1 * h);
        if (m1 % rec == 0 || m1 == n) {
            if (sample(C, t0 + (double)m1 * h, r))
                return r->code;
        }
        if (st_to > 0.0) {
            double took = now_s() - c0;
            if (took > st_to) {
                r->code = CL_STEP_TIMEOUT; r->t = t; r->took = took;
                return r->code;
            }
        }
        if (r->rows >= rows_max)
            break;
        if (C->tap_on && (C->tap_nrow >= C->tap_cap || m1 == C->tap_stop_m))
            break;
    }
    return CL_OK;
}

/* the sizes of the structures, checked by the Python binding against its ctypes mirrors */
CL_EXPORT void cl_sizes(size_t *out)
{
    out[0] = sizeof(cl_io);
    out[1] = sizeof(cl_link);
    out[2] = sizeof(cl_slot);
    out[3] = sizeof(cl_ctx);
    out[4] = sizeof(cl_result);
    out[5] = sizeof(cl_deriv);
}
