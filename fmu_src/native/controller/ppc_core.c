/*
 * ppc_core.c -- the PPController in pure C; see ppc_core.h.
 *
 * Each function below names the Python function it ports.  Expressions are written in the
 * Python operand order (C and Python both evaluate a + b + c and a * b * c left to right, and
 * unary minus binds tighter than * in both), so every intermediate result rounds the same way.
 * Compile with -ffp-contract=off (no fused multiply-add) and -fno-builtin-sin -fno-builtin-cos
 * (no sincos merging): math.sin & co. in CPython are the same libm calls.
 */
#include "ppc_core.h"

#include <math.h>

#include "linalg5.h"    /* inv5, sym_positive_definite (fmu_src/native/common) */
#include "kinematics5.h" /* Trig5, J, J^-1, J_dot nu, the current in the body frame (common) */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

#define EPS_CLAMP 5.0
#define FLOOR_RTOL 0.02
#define C_MIN 1e-3

static const char *const CH[5] = {"x", "y", "z", "theta", "psi"};

/* ------------------------------------------------------------------------------------------ */
/* message helpers                                                                            */

/* Python repr(float): the shortest string that round-trips, 'r' format rules */
void ppc_repr(double x, char *buf, size_t n) {
    if (isnan(x)) { snprintf(buf, n, "nan"); return; }
    if (isinf(x)) { snprintf(buf, n, x > 0 ? "inf" : "-inf"); return; }
    char tmp[64];
    int prec;
    for (prec = 1; prec <= 17; ++prec) {
        snprintf(tmp, sizeof tmp, "%.*e", prec - 1, x);
        if (strtod(tmp, NULL) == x) break;
    }
    /* tmp = [-]d.ddde[+-]XX */
    const char *p = tmp;
    int neg = 0;
    if (*p == '-') { neg = 1; ++p; }
    char digits[32];
    int nd = 0;
    for (; *p && *p != 'e'; ++p)
        if (*p >= '0' && *p <= '9') digits[nd++] = *p;
    digits[nd] = 0;
    int ex = atoi(p + 1);
    while (nd > 1 && digits[nd - 1] == '0') digits[--nd] = 0;
    char out[64];
    int k = 0;
    if (neg) out[k++] = '-';
    if (x == 0.0) { snprintf(out + k, sizeof out - k, "0.0"); snprintf(buf, n, "%s", out); return; }
    if (ex >= -4 && ex < 16) {
        if (ex >= 0) {
            for (int i = 0; i <= ex; ++i) out[k++] = i < nd ? digits[i] : '0';
            out[k++] = '.';
            if (nd > ex + 1)
                for (int i = ex + 1; i < nd; ++i) out[k++] = digits[i];
            else
                out[k++] = '0';
        } else {
            out[k++] = '0';
            out[k++] = '.';
            for (int i = 0; i < -ex - 1; ++i) out[k++] = '0';
            for (int i = 0; i < nd; ++i) out[k++] = digits[i];
        }
        out[k] = 0;
    } else {
        out[k++] = digits[0];
        if (nd > 1) {
            out[k++] = '.';
            for (int i = 1; i < nd; ++i) out[k++] = digits[i];
        }
        snprintf(out + k, sizeof out - k, "e%c%02d", ex < 0 ? '-' : '+', ex < 0 ? -ex : ex);
    }
    snprintf(buf, n, "%s", out);
}

typedef struct { char *buf; size_t n; int count; const char *sep; } Msgs;

static void msgs_add(Msgs *m, const char *fmt, ...) {
    if (m->buf == NULL || m->n == 0) { m->count++; return; }
    size_t len = strlen(m->buf);
    if (m->count > 0 && len + strlen(m->sep) < m->n) {
        strcat(m->buf, m->sep);
        len = strlen(m->buf);
    }
    va_list ap;
    va_start(ap, fmt);
    if (len < m->n) vsnprintf(m->buf + len, m->n - len, fmt, ap);
    va_end(ap);
    m->count++;
}

static void set_msg(char *msg, size_t n, const char *fmt, ...) {
    if (msg == NULL || n == 0) return;
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, n, fmt, ap);
    va_end(ap);
}

/* R(x): repr into a rotating static-free buffer supplied by the caller */
#define REPR(var, x) char var[40]; ppc_repr((x), var, sizeof var)

/* ------------------------------------------------------------------------------------------ */
/* configuration                                                                              */

enum { K_REAL = 'R', K_INT = 'I', K_BOOL = 'B', K_STR = 'S' };
typedef struct { const char *name; char kind; size_t off; } Param;

#define PR(n, f) {n, K_REAL, offsetof(PpcConfig, f)}
#define PI_(n, f) {n, K_INT, offsetof(PpcConfig, f)}
#define PB(n, f) {n, K_BOOL, offsetof(PpcConfig, f)}
#define PS(n, f) {n, K_STR, offsetof(PpcConfig, f)}
#define PR5(n, f) PR(n "_x", f[0]), PR(n "_y", f[1]), PR(n "_z", f[2]), PR(n "_theta", f[3]), \
    PR(n "_psi", f[4])

static const Param PARAMS[] = {
    PS("law", law), PS("pp_variant", pp_variant), PB("compensate", compensate),
    PS("observer", observer), PR("gamma_o", gamma_o), PR("a1", a1), PR("a2", a2),
    PI_("obs_m", m), PI_("obs_n", n), PR("eso_omega0", eso_omega0),
    PB("eso_zero_init", eso_zero_init), PR("smdo_lpf_tau", smdo_lpf_tau),
    PR("alpha", alpha), PR("beta", beta), PR("kappa1", kappa1), PR("kappa2", kappa2),
    PR("kappa3", kappa3), PI_("pp_p", p), PI_("pp_q", q), PR("n1", n1), PR("n2", n2),
    PR("lam", lam), PR("mu", mu), PS("performance", performance), PR("rho0", rho0),
    PR5("rho_inf", rho_inf), PR("sigma", sigma), PR("t_f", t_f), PR("delta", delta),
    PR("w0", w0), PR("rearm_margin", rearm_margin), PB("auto_rho0", auto_rho0),
    PB("rearm", rearm), PR5("Ud_dot_max", Ud_dot_max), PR("floor_ks", floor_ks),
    PS("floor_policy", floor_policy),
    PR("aftsmc_alpha", aftsmc_alpha), PR("aftsmc_beta", aftsmc_beta), PR("aftsmc_k1", aftsmc_k1),
    PR("aftsmc_k2", aftsmc_k2), PI_("aftsmc_p", aftsmc_p), PI_("aftsmc_q", aftsmc_q),
    PR("aftsmc_lam", aftsmc_lam),
    PR("ftsmc_alpha", ftsmc_alpha), PR("ftsmc_beta", ftsmc_beta), PR("ftsmc_phi", ftsmc_phi),
    PR("ftsmc_gamma", ftsmc_gamma), PI_("ftsmc_p", ftsmc_p), PI_("ftsmc_q", ftsmc_q),
    PI_("ftsmc_m", ftsmc_m), PI_("ftsmc_n", ftsmc_n), PR("ftsmc_mu", ftsmc_mu),
    PR("ntsmc_beta", ntsmc_beta), PR("ntsmc_phi", ntsmc_phi), PI_("ntsmc_p", ntsmc_p),
    PI_("ntsmc_q", ntsmc_q), PR("ntsmc_lam", ntsmc_lam),
    PS("inverse_model", inverse_model),
    PR("nom_W", nom[0]), PR("nom_B", nom[1]), PR("nom_g", nom[2]), PR("nom_Iy", nom[3]),
    PR("nom_Iz", nom[4]), PR("nom_z_G", nom[5]), PR("nom_z_B", nom[6]),
    PR("nom_X_udot", nom[7]), PR("nom_Y_vdot", nom[8]), PR("nom_Z_wdot", nom[9]),
    PR("nom_M_qdot", nom[10]), PR("nom_N_rdot", nom[11]), PR("nom_Y_rdot", nom[12]),
    PR("nom_N_vdot", nom[13]), PR("nom_Z_qdot", nom[14]), PR("nom_M_wdot", nom[15]),
    PR("nom_X_wq", nom[16]), PR("nom_X_qq", nom[17]), PR("nom_X_vr", nom[18]),
    PR("nom_X_rr", nom[19]), PR("nom_X_uu", nom[20]), PR("nom_Y_vv", nom[21]),
    PR("nom_Y_rr", nom[22]), PR("nom_Z_ww", nom[23]), PR("nom_Z_qq", nom[24]),
    PR("nom_M_ww", nom[25]), PR("nom_M_qq", nom[26]), PR("nom_N_vv", nom[27]),
    PR("nom_N_rr", nom[28]), PR("nom_Y_uv", nom[29]), PR("nom_Z_uw", nom[30]),
    PR("nom_M_uw", nom[31]), PR("nom_N_uv", nom[32]), PR("nom_Y_ur", nom[33]),
    PR("nom_Z_uq", nom[34]), PR("nom_M_uq", nom[35]), PR("nom_N_ur", nom[36]),
    PB("current_known", current_known), PR("nom_current_speed", nom_current_speed),
    PR("nom_current_direction", nom_current_direction),
    PR("tau_X_max", tau_max[0]), PR("tau_Y_max", tau_max[1]), PR("tau_Z_max", tau_max[2]),
    PR("tau_M_max", tau_max[3]), PR("tau_N_max", tau_max[4]), PR("theta_max", theta_max),
};
#define NPARAMS ((int)(sizeof PARAMS / sizeof PARAMS[0]))

/* vehicle coefficient indices (pppmath.vehicle.REMUS100 order) */
enum { V_W, V_B, V_g, V_Iy, V_Iz, V_z_G, V_z_B, V_X_udot, V_Y_vdot, V_Z_wdot, V_M_qdot,
       V_N_rdot, V_Y_rdot, V_N_vdot, V_Z_qdot, V_M_wdot, V_X_wq, V_X_qq, V_X_vr, V_X_rr,
       V_X_uu, V_Y_vv, V_Y_rr, V_Z_ww, V_Z_qq, V_M_ww, V_M_qq, V_N_vv, V_N_rr, V_Y_uv,
       V_Z_uw, V_M_uw, V_N_uv, V_Y_ur, V_Z_uq, V_M_uq, V_N_ur };

static const double REMUS100[PPC_NVEH] = {
    299.0, 308.0, 9.81, 3.45, 3.45, 0.0196, 0.0, -0.930, -35.5, -35.5, -4.88, -4.88, 1.93,
    1.93, -1.93, -1.93, -35.5, -1.93, 35.5, -1.93, -1.62, -1310.0, 0.632, -131.0, -0.632, 3.18,
    -188.0, -3.18, -94.0, -28.6, -28.6, 24.0, -24.0, 5.22, -5.22, -2.00, -2.00};

const char *ppc_param_name(int i, char *kind) {
    if (i < 0 || i >= NPARAMS) return NULL;
    if (kind) *kind = PARAMS[i].kind;
    return PARAMS[i].name;
}

static const Param *find_param(const char *name) {
    for (int i = 0; i < NPARAMS; ++i)
        if (strcmp(PARAMS[i].name, name) == 0) return &PARAMS[i];
    return NULL;
}

int ppc_config_set_real(PpcConfig *cfg, const char *name, double v) {
    const Param *p = find_param(name);
    if (!p) return -1;
    if (p->kind != K_REAL) return -2;
    *(double *)((char *)cfg + p->off) = v;
    return 0;
}

int ppc_config_set_int(PpcConfig *cfg, const char *name, int v) {
    const Param *p = find_param(name);
    if (!p) return -1;
    if (p->kind != K_INT && p->kind != K_BOOL) return -2;
    *(int *)((char *)cfg + p->off) = p->kind == K_BOOL ? (v != 0) : v;
    return 0;
}

int ppc_config_set_string(PpcConfig *cfg, const char *name, const char *v) {
    const Param *p = find_param(name);
    if (!p) return -1;
    if (p->kind != K_STR) return -2;
    snprintf((char *)cfg + p->off, 32, "%s", v ? v : "");
    return 0;
}

void ppc_config_default(PpcConfig *c) {
    static const double rho_inf[5] = {0.0224, 0.0041, 0.0031, 0.0025, 0.0051};
    static const double udd[5] = {0.57, 0.105, 0.078, 0.064, 0.13};
    memset(c, 0, sizeof *c);
    snprintf(c->law, 32, "pp_iftsmc");
    snprintf(c->pp_variant, 32, "exact");
    snprintf(c->observer, 32, "ftsmdo_implicit");
    snprintf(c->performance, 32, "improved");
    snprintf(c->floor_policy, 32, "error");
    snprintf(c->inverse_model, 32, "full");
    c->compensate = 1;
    c->gamma_o = 3.2; c->a1 = 15.0; c->a2 = 0.1; c->m = 3; c->n = 5;
    c->eso_omega0 = 5.0; c->eso_zero_init = 0; c->smdo_lpf_tau = 0.0;
    c->alpha = 0.5; c->beta = 0.05; c->kappa1 = 0.12; c->kappa2 = 0.3; c->kappa3 = 1.0;
    c->p = 5; c->q = 3; c->n1 = 0.1; c->n2 = 0.1; c->lam = 1.5; c->mu = 0.02;
    c->rho0 = 0.15;
    memcpy(c->rho_inf, rho_inf, sizeof rho_inf);
    c->sigma = 0.1; c->t_f = 80.0; c->delta = 1.0; c->w0 = 0.5; c->rearm_margin = 0.02;
    c->auto_rho0 = 1; c->rearm = 1;
    memcpy(c->Ud_dot_max, udd, sizeof udd);
    c->floor_ks = 2.0;
    c->aftsmc_alpha = 0.5; c->aftsmc_beta = 0.05; c->aftsmc_k1 = 0.3; c->aftsmc_k2 = 0.3;
    c->aftsmc_p = 5; c->aftsmc_q = 3; c->aftsmc_lam = 1.5;
    c->ftsmc_alpha = 0.5; c->ftsmc_beta = 0.05; c->ftsmc_phi = 2.0; c->ftsmc_gamma = 0.01;
    c->ftsmc_p = 5; c->ftsmc_q = 3; c->ftsmc_m = 3; c->ftsmc_n = 5; c->ftsmc_mu = 1e-3;
    c->ntsmc_beta = 0.005; c->ntsmc_phi = 10.0; c->ntsmc_p = 5; c->ntsmc_q = 3;
    c->ntsmc_lam = 1.5;
    memcpy(c->nom, REMUS100, sizeof REMUS100);
    c->current_known = 0; c->nom_current_speed = 0.0; c->nom_current_direction = 0.0;
    for (int i = 0; i < 5; ++i) c->tau_max[i] = 1.0e9;
    c->theta_max = 1.2;
}

size_t ppc_core_size(void) { return sizeof(PpcCore); }
size_t ppc_config_size(void) { return sizeof(PpcConfig); }

/* ------------------------------------------------------------------------------------------ */
/* sigfun.py                                                                                  */

static double sgn(double x) {
    if (x > 0.0) return 1.0;
    if (x < 0.0) return -1.0;
    if (x == 0.0) return 0.0;
    return NAN;
}

static double sig(double x, double a) {
    if (x > 0.0) return pow(x, a);
    if (x < 0.0) return -(pow(-x, a));
    return x == 0.0 ? 0.0 : NAN;
}

static void sig_reg(double x, double a, double mu, double *val, double *der) {
    double ax = fabs(x);
    if (ax >= mu) {
        *val = sig(x, a);
        *der = a * pow(ax, a - 1.0);
        return;
    }
    double l1 = (2.0 - a) * pow(mu, a - 1.0);
    double l2 = (a - 1.0) * pow(mu, a - 2.0);
    *val = l1 * x + l2 * x * ax;
    *der = l1 + 2.0 * l2 * ax;
}

/* ------------------------------------------------------------------------------------------ */
/* performance.py                                                                             */

static void perf_make(PpcPerf *P, int improved, double rho0, double rho_tf, double sigma,
                      double t_f) {
    memset(P, 0, sizeof *P);
    P->improved = improved;
    P->rho0 = rho0;
    P->rho_tf = rho_tf;
    P->sigma = sigma;
    P->t_f = t_f;
    if (!improved) return;
    double c = sigma * t_f;
    P->a = M_PI / (2.0 * t_f);
    double k0 = 2.0 * c / M_PI;
    double E = exp(-c);
    double den = -expm1(-c) - (k0 + k0 * k0) * E;
    double k4 = (rho0 - rho_tf) / den;
    P->k0 = k0;
    P->k4 = k4;
    P->k3 = -k0 * k4 * E;
    P->k2 = k0 * k0 * k4 * E;
    P->k1 = rho0 + (k0 * E - 1.0) * k4;
}

static void perf_eval(const PpcPerf *P, double t, double *rho, double *rd, double *rdd) {
    if (P->improved) {
        if (t > P->t_f) { *rho = P->rho_tf; *rd = 0.0; *rdd = 0.0; return; }
        if (t < 0.0) t = 0.0;
        double a = P->a;
        double sa = sin(a * t);
        double ca = cos(a * t);
        double ex = exp(-P->sigma * t);
        double k2 = P->k2, k3 = P->k3, k4 = P->k4;
        double r = P->k1 + k2 * sa + k3 * ca + k4 * ex;
        double r1 = a * (k2 * ca - k3 * sa) - P->sigma * k4 * ex;
        double r2 = -a * a * (k2 * sa + k3 * ca) + P->sigma * P->sigma * k4 * ex;
        if (r < P->rho_tf) r = P->rho_tf;
        if (r1 > 0.0) r1 = 0.0;
        *rho = r; *rd = r1; *rdd = r2;
        return;
    }
    if (t < 0.0) t = 0.0;
    double d = (P->rho0 - P->rho_tf) * exp(-P->sigma * t);
    *rho = d + P->rho_tf;
    *rd = -P->sigma * d;
    *rdd = P->sigma * P->sigma * d;
}

/* ------------------------------------------------------------------------------------------ */
/* conversion.py                                                                              */

static double G(double eps, double delta, int pos) {
    double off = 0.5 * (1.0 - delta);
    return (pos ? off : -off) + 0.5 * (1.0 + delta) * tanh(eps);
}

static void domain(double delta, int pos, double *lo, double *hi) {
    if (pos) { *lo = -delta; *hi = 1.0; } else { *lo = -1.0; *hi = delta; }
}

typedef struct { double w, w_dot, A, B, eps, eps_dot, r, r_dot, H, phi1, phi2, v; } Conv;

static int convert(double e, double e_dot, double rho, double rho_dot, double rho_ddot,
                   double delta, int pos, Conv *c, char *msg, size_t n) {
    if (!(rho > 0.0)) {
        REPR(rs, rho);
        set_msg(msg, n, "error conversion: rho = %s must be > 0 (SPEC §3, §4)", rs);
        return -1;
    }
    double w = e / rho, A, B, AmB;
    if (pos) { A = w + delta; B = 1.0 - w; AmB = 2.0 * w + (delta - 1.0); }
    else { A = w + 1.0; B = delta - w; AmB = 2.0 * w + (1.0 - delta); }
    if (!(A > 0.0 && B > 0.0)) {
        double lo, hi;
        domain(delta, pos, &lo, &hi);
        REPR(ws, w); REPR(es, e); REPR(rs, rho); REPR(ls, lo); REPR(hs, hi); REPR(ds, delta);
        set_msg(msg, n, "error conversion: w = e/rho = %s (e = %s, rho = %s) is outside the "
                "admissible open interval (%s, %s) for delta = %s, pos = %s (SPEC §4, P30)",
                ws, es, rs, ls, hs, ds, pos ? "True" : "False");
        return -1;
    }
    double eps = 0.5 * log1p(AmB / B);
    double w_dot = (e_dot - w * rho_dot) / rho;
    double v = rho * w_dot;
    double AB = A * B;
    double phi1 = (1.0 + delta) / (2.0 * AB);
    double phi2 = 0.5 * (1.0 / (B * B) - 1.0 / (A * A));
    double r = phi1 / rho;
    double r_dot = (phi2 * v - phi1 * rho_dot) / (rho * rho);
    double eps_dot = phi1 * w_dot;
    double H = phi2 * w_dot * w_dot - (phi1 / rho) * (2.0 * rho_dot * w_dot + rho_ddot * w);
    c->w = w; c->w_dot = w_dot; c->A = A; c->B = B; c->eps = eps; c->eps_dot = eps_dot;
    c->r = r; c->r_dot = r_dot; c->H = H; c->phi1 = phi1; c->phi2 = phi2; c->v = v;
    return 0;
}

/* ------------------------------------------------------------------------------------------ */
/* control_laws.py                                                                            */

static double kappa(double s, double k1, double k2, double k3, double n1, double n2) {
    return k1 * atan(n1 * s) + k2 * fabs(s) * asinh(n2 * s) + k3 * s;
}

static void pp_paper62(const PpcConfig *g, const Conv *conv, double rho, double delta,
                       double z1dd, double Ud, double *U, double *s) {
    double a = (double)g->q / (double)g->p;
    double eps = conv->eps;
    double sv = g->alpha * eps + conv->eps_dot + g->beta * sig(eps, a);
    double k = kappa(sv, g->kappa1, g->kappa2, g->kappa3, g->n1, g->n2);
    double ae = fabs(eps);
    double term = ae > 0.0 ? tanh(ae / g->lam) * pow(ae, a - 1.0) : 0.0;
    double inner = (-g->alpha * conv->eps_dot - term * g->beta * a * conv->eps_dot - k - conv->H);
    *U = (2.0 * rho * conv->A * conv->B / (1.0 + delta)) * inner + z1dd - Ud;
    *s = sv;
}

static void aftsmc(const PpcConfig *g, double e, double e_dot, double z1dd, double Ud, double *U,
                   double *s) {
    double a = (double)g->aftsmc_q / (double)g->aftsmc_p;
    double sv = e_dot + g->aftsmc_alpha * e + g->aftsmc_beta * sig(e, a);
    double ae = fabs(e);
    double term = ae > 0.0 ? tanh(ae / g->aftsmc_lam) * pow(ae, a - 1.0) : 0.0;
    *U = (-g->aftsmc_alpha * e_dot - term * g->aftsmc_beta * a * e_dot - g->aftsmc_k1 * sv
          - g->aftsmc_k2 * fabs(sv) * sgn(sv) + z1dd - Ud);
    *s = sv;
}

static void ftsmc(const PpcConfig *g, double e, double e_dot, double z1dd, double Ud, double *U,
                  double *s) {
    double vs, dvs;
    sig_reg(e, (double)g->ftsmc_q / (double)g->ftsmc_p, g->ftsmc_mu, &vs, &dvs);
    double sv = e_dot + g->ftsmc_alpha * e + g->ftsmc_beta * vs;
    *U = (-g->ftsmc_alpha * e_dot - g->ftsmc_beta * dvs * e_dot - g->ftsmc_phi * sv
          - g->ftsmc_gamma * sig(sv, (double)g->ftsmc_m / (double)g->ftsmc_n) + z1dd - Ud);
    *s = sv;
}

static void ntsmc(const PpcConfig *g, double e, double e_dot, double z1dd, double Ud, double *U,
                  double *s) {
    double r = (double)g->ntsmc_p / (double)g->ntsmc_q;
    double sv = e + sig(e_dot, r) / g->ntsmc_beta;
    *U = (-g->ntsmc_beta * ((double)g->ntsmc_q / (double)g->ntsmc_p) * sig(e_dot, 2.0 - r)
          - g->ntsmc_phi * tanh(sv / g->ntsmc_lam) + z1dd - Ud);
    *s = sv;
}

/* ------------------------------------------------------------------------------------------ */
/* observers.py                                                                               */

static void obs_reset(PpcObs *o) { memset(o, 0, sizeof *o); }

static double implicit_solve(const PpcCore *C, double s_tilde, double h) {
    const PpcConfig *g = &C->cfg;
    double hg = h * g->gamma_o;
    double mag = fabs(s_tilde);
    if (mag <= hg) return 0.0;
    double R = mag - hg;
    double c1 = 1.0 + h * g->a1;
    double c2 = h * g->a2;
    double e = C->expo;
    double hi = R / c1, lo = 0.0, x = hi;
    for (int it = 0; it < 60; ++it) {
        double xe = pow(x, e);
        double f = c1 * x + c2 * xe - R;
        if (f > 0.0) hi = x;
        else if (f < 0.0) lo = x;
        else break;
        double fp = c1 + c2 * e * xe / x;
        double xn = x - f / fp;
        if (!(lo < xn && xn < hi)) xn = 0.5 * (lo + hi);
        if (fabs(xn - x) <= 1e-16 * x || xn == x) { x = xn; break; }
        x = xn;
    }
    return s_tilde > 0.0 ? x : -x;
}

static double obs_estimate(PpcCore *C, int i, double z2) {
    PpcObs *o = &C->obs[i];
    const PpcConfig *g = &C->cfg;
    switch (C->observer) {
    case PPC_OBS_IMPLICIT: {
        if (!o->initialized) {
            o->initialized = 1.0; o->zhat = z2; o->zpred = z2; o->s = 0.0; o->ud_hat = 0.0;
            return 0.0;
        }
        double h = o->h;
        double s_tilde = z2 - o->zpred;
        if (h <= 0.0) {
            o->s = s_tilde; o->zhat = o->zpred; o->ud_hat = 0.0;
            return 0.0;
        }
        double s = implicit_solve(C, s_tilde, h);
        o->s = s;
        o->zhat = z2 - s;
        o->ud_hat = (s_tilde - s) / h;
        return o->ud_hat;
    }
    case PPC_OBS_EXPLICIT: {
        if (!o->initialized) { o->initialized = 1.0; o->zhat = z2; }
        double s = z2 - o->zhat;
        o->s = s;
        o->ud_hat = g->a1 * s + g->a2 * sig(s, C->expo) + g->gamma_o * sgn(s);
        return o->ud_hat;
    }
    case PPC_OBS_SMDO: {
        if (!o->initialized) { o->initialized = 1.0; o->zhat = z2; }
        double s = z2 - o->zhat;
        o->s = s;
        o->raw = g->gamma_o * sgn(s);
        if (g->smdo_lpf_tau > 0.0) {
            if (o->h > 0.0) {
                double gg = -expm1(-o->h / g->smdo_lpf_tau);
                o->ud_hat = o->uf_prev + gg * (o->raw - o->uf_prev);
            } else {
                o->ud_hat = o->uf_prev;
            }
        } else {
            o->ud_hat = o->raw;
        }
        return o->ud_hat;
    }
    case PPC_OBS_ESO:
        if (!o->initialized) {
            o->initialized = 1.0;
            o->x1 = g->eso_zero_init ? 0.0 : z2;
            o->x2 = 0.0;
        }
        o->z2 = z2;
        return o->x2;
    default:
        return 0.0;
    }
}

static void eso_matrices(double omega0, double h, double f[4], double gm[4]) {
    double w = omega0;
    double ex = exp(-w * h);
    double f11 = ex * (1.0 - w * h);
    double f12 = ex * h;
    double f21 = -ex * w * w * h;
    double f22 = ex * (1.0 + w * h);
    double m11 = f11 - 1.0, m12 = f12, m21 = f21, m22 = f22 - 1.0;
    double w2 = w * w;
    double n11 = -m21 / w2;
    double n12 = -m22 / w2;
    double n21 = m11 - 2.0 * m21 / w;
    double n22 = m12 - 2.0 * m22 / w;
    f[0] = f11; f[1] = f12; f[2] = f21; f[3] = f22;
    gm[0] = n11;
    gm[1] = n11 * 2.0 * w + n12 * w2;
    gm[2] = n21;
    gm[3] = n21 * 2.0 * w + n22 * w2;
}

static void obs_advance(PpcCore *C, int i, double U, double h) {
    PpcObs *o = &C->obs[i];
    if (C->observer == PPC_OBS_NONE || !o->initialized) return;
    switch (C->observer) {
    case PPC_OBS_IMPLICIT:
        o->h = h;
        o->zpred = o->zhat + o->h * U;
        break;
    case PPC_OBS_EXPLICIT:
        o->zhat = o->zhat + h * (U + o->ud_hat);
        break;
    case PPC_OBS_SMDO:
        o->h = h;
        o->zhat = o->zhat + o->h * (U + o->raw);
        o->uf_prev = o->ud_hat;
        break;
    case PPC_OBS_ESO: {
        double f[4], gm[4];
        eso_matrices(C->cfg.eso_omega0, h, f, gm);
        double x1 = o->x1, x2 = o->x2, z2 = o->z2;
        o->x1 = f[0] * x1 + f[1] * x2 + gm[0] * U + gm[1] * z2;
        o->x2 = f[2] * x1 + f[3] * x2 + gm[2] * U + gm[3] * z2;
        break;
    }
    default:
        break;
    }
}

static int obs_state_size(int kind) {
    switch (kind) {
    case PPC_OBS_IMPLICIT: return 6;
    case PPC_OBS_EXPLICIT: return 4;
    case PPC_OBS_SMDO: return 7;
    case PPC_OBS_ESO: return 4;
    default: return 0;
    }
}

/* field pointers per kind, in the order of the Python _STATE tuples */
static int obs_fields(int kind, PpcObs *o, double *f[7]) {
    switch (kind) {
    case PPC_OBS_IMPLICIT:   /* initialized zhat zpred h ud_hat s */
        f[0] = &o->initialized; f[1] = &o->zhat; f[2] = &o->zpred; f[3] = &o->h;
        f[4] = &o->ud_hat; f[5] = &o->s;
        return 6;
    case PPC_OBS_EXPLICIT:   /* initialized zhat ud_hat s */
        f[0] = &o->initialized; f[1] = &o->zhat; f[2] = &o->ud_hat; f[3] = &o->s;
        return 4;
    case PPC_OBS_SMDO:       /* initialized zhat raw uf_prev ud_hat h s */
        f[0] = &o->initialized; f[1] = &o->zhat; f[2] = &o->raw; f[3] = &o->uf_prev;
        f[4] = &o->ud_hat; f[5] = &o->h; f[6] = &o->s;
        return 7;
    case PPC_OBS_ESO:        /* initialized x1 x2 z2 */
        f[0] = &o->initialized; f[1] = &o->x1; f[2] = &o->x2; f[3] = &o->z2;
        return 4;
    default:
        return 0;
    }
}

/* ------------------------------------------------------------------------------------------ */
/* envelope.py: EnvelopeChannel                                                               */

static void env_add_event(PpcCore *C, int kind, int ch, double t, double w, int strict,
                          int rearmed, double rho0) {
    if (C->nevents >= PPC_MAX_EVENTS) return;
    PpcEvent *ev = &C->events[C->nevents++];
    ev->kind = kind; ev->channel = ch; ev->t = t; ev->w = w; ev->strict = strict;
    ev->rearmed = rearmed; ev->rho0 = rho0;
}

static void env_reset(PpcCore *C, int i) {
    PpcEnv *E = &C->env[i];
    memset(E, 0, sizeof *E);
    E->pos = 1.0;
    E->rho0_eff = C->cfg.rho0;
    E->delta_eff = C->cfg.delta;
}

static void env_make_perf(PpcCore *C, int i) {
    PpcEnv *E = &C->env[i];
    perf_make(&E->perf, C->performance == PPC_PERF_IMPROVED, E->rho0_eff, C->rho_inf[i],
              C->cfg.sigma, C->cfg.t_f);
}

static double env_rho0_for(const PpcCore *C, int i, double e) {
    const PpcConfig *g = &C->cfg;
    double m = g->rho0, b, c = 2.0 * C->rho_inf[i];
    if (g->auto_rho0) {
        b = fabs(e) / g->w0;
        if (b > m) m = b;
        if (c > m) m = c;
        return m;
    }
    b = C->rho_inf[i];
    return b > m ? b : m;
}

static void env_arm(PpcCore *C, int i, double t, double e, int p3) {
    PpcEnv *E = &C->env[i];
    E->t0 = t;
    E->pos = e >= 0.0 ? 1.0 : 0.0;
    E->rho0_eff = env_rho0_for(C, i, e);
    E->delta_eff = C->cfg.delta;
    if (p3 && C->cfg.delta == 0.0 && fabs(e) < 0.05 * E->rho0_eff) {
        E->delta_eff = 1.0;
        env_add_event(C, PPC_EV_DELTA_FALLBACK, i, t, e / E->rho0_eff, 0, 0, E->rho0_eff);
    }
    env_make_perf(C, i);
    E->armed = 1.0;
}

static void env_band(const PpcCore *C, int i, double *lo, double *hi, double *lom, double *him) {
    const PpcEnv *E = &C->env[i];
    domain(E->delta_eff, E->pos != 0.0, lo, hi);
    double span = *hi - *lo;
    *lom = *lo + C->cfg.rearm_margin * span;
    *him = *hi - C->cfg.rearm_margin * span;
}

/* EnvelopeChannel.update_tuple: rho, rho_dot, rho_ddot, delta_eff, pos, e_c */
static void env_update(PpcCore *C, int i, double t, double e, double *rho, double *rd,
                       double *rdd, double *delta, int *pos, double *e_c) {
    PpcEnv *E = &C->env[i];
    double lo, hi, lom, him, w;
    if (!E->armed) {
        env_arm(C, i, t, e, 1);
        perf_eval(&E->perf, 0.0, rho, rd, rdd);
        w = e / *rho;
        env_band(C, i, &lo, &hi, &lom, &him);
        if (!(lo < w && w < hi)) {
            E->violations += 1.0;
            env_add_event(C, PPC_EV_INFEASIBLE, i, t, w, 1, 0, E->rho0_eff);
        }
    } else {
        perf_eval(&E->perf, t - E->t0, rho, rd, rdd);
        w = e / *rho;
        env_band(C, i, &lo, &hi, &lom, &him);
        if (!(lom < w && w < him)) {
            int strict = !(lo < w && w < hi);
            int kind;
            if (strict) { E->violations += 1.0; kind = PPC_EV_VIOLATION; }
            else { E->margin_exits += 1.0; kind = PPC_EV_MARGIN_EXIT; }
            if (C->cfg.rearm) {
                env_arm(C, i, t, e, 1);
                E->rearms += 1.0;
                env_add_event(C, kind, i, t, w, strict, 1, E->rho0_eff);
                perf_eval(&E->perf, 0.0, rho, rd, rdd);
                double w2 = e / *rho;
                env_band(C, i, &lo, &hi, &lom, &him);
                if (!(lo < w2 && w2 < hi))
                    env_add_event(C, PPC_EV_INFEASIBLE, i, t, w2, 1, 1, E->rho0_eff);
                w = w2;
            } else {
                env_add_event(C, kind, i, t, w, strict, 0, E->rho0_eff);
            }
        }
    }
    int p = E->pos != 0.0;
    double gl = G(-EPS_CLAMP, E->delta_eff, p), gh = G(EPS_CLAMP, E->delta_eff, p);
    double wc = w;
    if (wc > gh) wc = gh;
    else if (wc < gl) wc = gl;
    *e_c = wc == w ? e : wc * *rho;
    *delta = E->delta_eff;
    *pos = p;
}

static void env_arm_for_display(PpcCore *C, int i, double t, double e) {
    if (!C->env[i].armed) env_arm(C, i, t, e, 0);
}

static double env_rho_at(const PpcCore *C, int i, double t) {
    const PpcEnv *E = &C->env[i];
    if (!E->armed) return C->cfg.rho0;
    double r, rd, rdd;
    perf_eval(&E->perf, t - E->t0, &r, &rd, &rdd);
    return r;
}

/* ------------------------------------------------------------------------------------------ */
/* envelope.py: phi_star, observer_residual, rho_inf_floor, validate_parameters               */

static double phi_star_obj(double eps, double delta, double alpha, double beta, double a,
                           double k1, double k2, double k3, double n1, double n2) {
    double c = cosh(eps);
    return kappa(alpha * eps + beta * sig(eps, a), k1, k2, k3, n1, n2) * (1.0 + delta)
           / (2.0 * c * c);
}

double ppc_phi_star(double delta, double alpha, double beta, int q, int p, double k1, double k2,
                    double k3, double n1, double n2) {
    double a = (double)q / (double)p;
#define F(x) phi_star_obj((x), delta, alpha, beta, a, k1, k2, k3, n1, n2)
    enum { N = 2000 };
    static const int n = N;
    double best = -INFINITY;
    int ib = 0;
    for (int i = 0; i <= n; ++i) {
        double v = F(20.0 * i / n);
        if (i == 0 || v > best) { best = v; ib = i; }
    }
    double lo = 20.0 * (ib - 1 > 0 ? ib - 1 : 0) / n;
    double hi = 20.0 * (ib + 1 < n ? ib + 1 : n) / n;
    double g = (sqrt(5.0) - 1.0) / 2.0;
    double x1 = hi - g * (hi - lo);
    double x2 = lo + g * (hi - lo);
    double f1 = F(x1), f2 = F(x2);
    for (int it = 0; it < 200; ++it) {
        if (hi - lo < 1e-13) break;
        if (f1 < f2) {
            lo = x1; x1 = x2; f1 = f2;
            x2 = lo + g * (hi - lo);
            f2 = F(x2);
        } else {
            hi = x2; x2 = x1; f2 = f1;
            x1 = hi - g * (hi - lo);
            f1 = F(x1);
        }
    }
#undef F
    /* Python max(f1, f2, vals[i]): the first of the largest */
    double m = f1;
    if (f2 > m) m = f2;
    if (best > m) m = best;
    return m;
}

void ppc_floor(const PpcCore *C, double h, double out[5]) {
    const PpcConfig *c = &C->cfg;
    double ps = ppc_phi_star(c->delta, c->alpha, c->beta, c->q, c->p, c->kappa1, c->kappa2,
                             c->kappa3, c->n1, c->n2);
    for (int i = 0; i < 5; ++i) {
        double d = c->Ud_dot_max[i], r;
        switch (C->observer) {
        case PPC_OBS_IMPLICIT:
        case PPC_OBS_EXPLICIT:
            r = 0.5 * h * d;          /* Ud_max is None in the FMU: no d/a1 term */
            break;
        case PPC_OBS_ESO:
            r = 2.0 * d / c->eso_omega0;
            break;
        case PPC_OBS_SMDO:
            r = c->smdo_lpf_tau > 0.0 ? (c->smdo_lpf_tau + 0.5 * h) * d : 2.0 * c->gamma_o;
            break;
        default:
            r = INFINITY;
            break;
        }
        out[i] = c->floor_ks * r / ps;
    }
}

static int is_odd_int(int x) { return x > 0 && x % 2 == 1; }

int ppc_validate_parameters(const PpcConfig *c, char *msg, size_t n) {
    Msgs M = {msg, n, 0, "; "};
    if (msg && n) msg[0] = 0;
#define BAD(name, vstr, rule, sec) msgs_add(&M, "%s = %s violates %s (SPEC %s)", name, vstr, rule, sec)
    char vs[48], rule[160];
    if (!is_odd_int(c->p)) { snprintf(vs, sizeof vs, "%d", c->p); BAD("p", vs, "'p is an odd positive integer'", "§6.1, §9 P8"); }
    if (!is_odd_int(c->q)) { snprintf(vs, sizeof vs, "%d", c->q); BAD("q", vs, "'q is an odd positive integer'", "§6.1, §9 P8"); }
    if (is_odd_int(c->p) && is_odd_int(c->q) && !(c->q < c->p)) {
        snprintf(vs, sizeof vs, "%d", c->q);
        snprintf(rule, sizeof rule, "'q < p' (p = %d)", c->p);
        BAD("q", vs, rule, "§6.1, §9 P8");
    }
    if (!is_odd_int(c->m)) { snprintf(vs, sizeof vs, "%d", c->m); BAD("m", vs, "'m is an odd positive integer'", "§5.1, §9 P8"); }
    if (!is_odd_int(c->n)) { snprintf(vs, sizeof vs, "%d", c->n); BAD("n", vs, "'n is an odd positive integer'", "§5.1, §9 P8"); }
    if (is_odd_int(c->m) && is_odd_int(c->n) && !(c->m < c->n)) {
        snprintf(vs, sizeof vs, "%d", c->m);
        snprintf(rule, sizeof rule, "'m < n' (n = %d)", c->n);
        BAD("m", vs, rule, "§5.1, §9 P8");
    }
    if (!(c->kappa3 > 0.5)) { ppc_repr(c->kappa3, vs, sizeof vs); BAD("kappa3", vs, "'kappa3 > 1/2'", "§6.3, §10 item 22, §9 P8"); }
    if (!(0.0 <= c->delta && c->delta <= 1.0)) { ppc_repr(c->delta, vs, sizeof vs); BAD("delta", vs, "'0 <= delta <= 1'", "§4, §9 P8"); }
    if (!(c->sigma > 0.0)) { ppc_repr(c->sigma, vs, sizeof vs); BAD("sigma", vs, "'sigma > 0'", "§3, §9 P8"); }
    if (!(c->t_f > 0.0)) { ppc_repr(c->t_f, vs, sizeof vs); BAD("t_f", vs, "'t_f > 0'", "§3, §9 P8"); }
    if (strcmp(c->performance, "improved") == 0 && c->sigma > 0.0 && c->t_f > 0.0
        && c->sigma * c->t_f < C_MIN) {
        ppc_repr(c->sigma * c->t_f, vs, sizeof vs);
        snprintf(rule, sizeof rule, "'c = sigma*t_f >= %g' (ill-conditioned coefficients)", C_MIN);
        BAD("sigma*t_f", vs, rule, "§3");
    }
    for (int i = 0; i < 5; ++i) {
        double a = c->rho0, b = c->rho_inf[i];
        char nm[32];
        if (!(b > 0.0)) {
            snprintf(nm, sizeof nm, "rho_inf[%d]", i);
            ppc_repr(b, vs, sizeof vs);
            BAD(nm, vs, "'rho_inf > 0'", "§3, §9 P8");
        } else if (!(a > b)) {
            char bs[40];
            snprintf(nm, sizeof nm, "rho0[%d]", i);
            ppc_repr(a, vs, sizeof vs);
            ppc_repr(b, bs, sizeof bs);
            snprintf(rule, sizeof rule, "'rho0 > rho_inf' (rho_inf[%d] = %s)", i, bs);
            BAD(nm, vs, rule, "§3, §9 P8");
        }
    }
    struct { const char *name; double v; const char *sec; } pos[] = {
        {"alpha", c->alpha, "§6.1"}, {"beta", c->beta, "§6.1"}, {"n1", c->n1, "§6"},
        {"n2", c->n2, "§6"}, {"lam", c->lam, "§6.1"}, {"mu", c->mu, "§6.1"},
        {"kappa1", c->kappa1, "§6"}, {"kappa2", c->kappa2, "§6"},
        {"gamma_o", c->gamma_o, "§5.1"}, {"a1", c->a1, "§5.1"}, {"a2", c->a2, "§5.1"},
        {"eso_omega0", c->eso_omega0, "§5.1"}};
    for (size_t k = 0; k < sizeof pos / sizeof pos[0]; ++k) {
        int ge = strcmp(pos[k].name, "kappa1") == 0 || strcmp(pos[k].name, "kappa2") == 0;
        if (ge ? !(pos[k].v >= 0.0) : !(pos[k].v > 0.0)) {
            ppc_repr(pos[k].v, vs, sizeof vs);
            snprintf(rule, sizeof rule, "'%s %s 0'", pos[k].name, ge ? ">=" : ">");
            BAD(pos[k].name, vs, rule, pos[k].sec);
        }
    }
    if (!(0.0 < c->w0 && c->w0 < 1.0)) { ppc_repr(c->w0, vs, sizeof vs); BAD("w0", vs, "'0 < w0 < 1'", "§9 P1"); }
    if (!(0.0 <= c->rearm_margin && c->rearm_margin < 0.5)) {
        ppc_repr(c->rearm_margin, vs, sizeof vs);
        BAD("rearm_margin", vs, "'0 <= rearm_margin < 0.5'", "§9 P4");
    }
    if (!(c->smdo_lpf_tau >= 0.0)) { ppc_repr(c->smdo_lpf_tau, vs, sizeof vs); BAD("smdo_lpf_tau", vs, "'smdo_lpf_tau >= 0'", "§11"); }
#undef BAD
    return M.count;
}

/* ------------------------------------------------------------------------------------------ */
/* vehicle.py                                                                                 */

static void mass_matrix(const double *P, double M[5][5], double *mass) {
    double m = P[V_W] / P[V_g];
    memset(M, 0, 25 * sizeof(double));
    M[0][0] = m - P[V_X_udot];
    M[0][3] = m * P[V_z_G];
    M[1][1] = m - P[V_Y_vdot];
    M[1][4] = -P[V_Y_rdot];
    M[2][2] = m - P[V_Z_wdot];
    M[2][3] = -P[V_Z_qdot];
    M[3][0] = m * P[V_z_G];
    M[3][2] = -P[V_M_wdot];
    M[3][3] = P[V_Iy] - P[V_M_qdot];
    M[4][1] = -P[V_N_vdot];
    M[4][4] = P[V_Iz] - P[V_N_rdot];
    *mass = m;
}



int ppc_vehicle_problems(const PpcConfig *c, char *msg, size_t n) {
    Msgs M = {msg, n, 0, "; "};
    if (msg && n) msg[0] = 0;
    const double *P = c->nom;
    char a[40], b[40];
    if (!(P[V_W] > 0 && P[V_g] > 0)) {
        ppc_repr(P[V_W], a, sizeof a); ppc_repr(P[V_g], b, sizeof b);
        msgs_add(&M, "nominal vehicle (nom_*): W = %s N and g = %s m/s2 must be > 0", a, b);
    }
    if (!(P[V_Iy] > 0 && P[V_Iz] > 0)) {
        ppc_repr(P[V_Iy], a, sizeof a); ppc_repr(P[V_Iz], b, sizeof b);
        msgs_add(&M, "nominal vehicle (nom_*): Iy = %s, Iz = %s kg.m2 must be > 0", a, b);
    }
    double Mm[5][5], mass;
    mass_matrix(P, Mm, &mass);
    if (!sym_positive_definite(Mm))
        msgs_add(&M, "nominal vehicle (nom_*): mass matrix M = M_RB + M_A is not positive definite "
                 "(Cholesky of its symmetric part fails)");
    return M.count;
}

void ppc_j_apply(const double eta[5], const double nu[5], double out[5]) {
    const Trig5 g = trig5_of(eta);
    j5_apply(&g, nu, out);
}

static void nu_dot_desired(const Trig5 *g, const double nu[5], const double U[5],
                           double out[5]) {
    double jd[5], a[5];
    j5dot_nu(g, nu, jd);
    for (int i = 0; i < 5; ++i) a[i] = U[i] - jd[i];
    j5inv_apply(g, a, out);
}

/* Vehicle.forces (readable form); st, ct: sin and cos of theta */
static void forces(const double *P, double m, const double nr[5], double st, double ct,
                   double F[5]) {
    double u = nr[0], v = nr[1], w = nr[2], q = nr[3], r = nr[4];
    double WB = P[V_W] - P[V_B];
    F[0] = P[V_X_uu] * u * fabs(u) + (P[V_X_wq] - m) * w * q + P[V_X_qq] * q * q
           + (P[V_X_vr] + m) * v * r + P[V_X_rr] * r * r - WB * st;
    F[1] = P[V_Y_vv] * v * fabs(v) + P[V_Y_rr] * r * fabs(r) + (P[V_Y_ur] - m) * u * r
           + P[V_Y_uv] * u * v - m * P[V_z_G] * q * r;
    F[2] = P[V_Z_ww] * w * fabs(w) + P[V_Z_qq] * q * fabs(q) + (P[V_Z_uq] + m) * u * q
           + P[V_Z_uw] * u * w + m * P[V_z_G] * q * q + WB * ct;
    F[3] = P[V_M_ww] * w * fabs(w) + P[V_M_qq] * q * fabs(q) + P[V_M_uq] * u * q
           + P[V_M_uw] * u * w + m * P[V_z_G] * (v * r - w * q)
           - (P[V_z_G] * P[V_W] - P[V_z_B] * P[V_B]) * st;
    F[4] = P[V_N_vv] * v * fabs(v) + P[V_N_rr] * r * fabs(r) + P[V_N_ur] * u * r
           + P[V_N_uv] * u * v;
}

/* Vehicle.inverse (the scalar closure _make_inverse; same expressions as inverse_reference) */
static void inverse_t(const PpcCore *C, const Trig5 *g, const double nu[5], const double U[5],
                      double speed, double direction, double tau[5]) {
    const double *P = C->cfg.nom;
    const double m = C->mass;
    const double Xuu = P[V_X_uu], Xwq = P[V_X_wq] - m, Xqq = P[V_X_qq], Xvr = P[V_X_vr] + m,
                 Xrr = P[V_X_rr], WB = P[V_W] - P[V_B], Yvv = P[V_Y_vv], Yrr = P[V_Y_rr],
                 Yur = P[V_Y_ur] - m, Yuv = P[V_Y_uv], mzG = m * P[V_z_G], Zww = P[V_Z_ww],
                 Zqq = P[V_Z_qq], Zuq = P[V_Z_uq] + m, Zuw = P[V_Z_uw], Mww = P[V_M_ww],
                 Mqq = P[V_M_qq], Muq = P[V_M_uq], Muw = P[V_M_uw],
                 BG = P[V_z_G] * P[V_W] - P[V_z_B] * P[V_B], Nvv = P[V_N_vv], Nrr = P[V_N_rr],
                 Nur = P[V_N_ur], Nuv = P[V_N_uv];
    double ct = g->ct, st = g->st, cp = g->cp, sp = g->sp;
    double u = nu[0], v = nu[1], w = nu[2], q = nu[3], r = nu[4];
    double ox = -r * st / ct;
    double cx = q * w - r * v;
    double cy = r * u - ox * w;
    double cz = ox * v - q * u;
    double j0 = cp * ct * cx - sp * cy + cp * st * cz;
    double j1 = sp * ct * cx + cp * cy + sp * st * cz;
    double j2 = -st * cx + ct * cz;
    double j4 = q * r * st / (ct * ct);
    double a0 = U[0] - j0, a1 = U[1] - j1, a2 = U[2] - j2, a3 = U[3] - 0.0, a4 = U[4] - j4;
    double nd0 = cp * ct * a0 + sp * ct * a1 - st * a2;
    double nd1 = -sp * a0 + cp * a1;
    double nd2 = cp * st * a0 + sp * st * a1 + ct * a2;
    double nd3 = a3;
    double nd4 = ct * a4;
    double uc, vc, wc, ucd, vcd, wcd;
    if (speed == 0.0) {
        uc = vc = wc = ucd = vcd = wcd = 0.0;
    } else {
        double vn = speed * cos(direction), ve = speed * sin(direction);
        uc = cp * ct * vn + sp * ct * ve;
        vc = -sp * vn + cp * ve;
        wc = cp * st * vn + sp * st * ve;
        ucd = -(q * wc - r * vc);
        vcd = -(r * uc - ox * wc);
        wcd = -(ox * vc - q * uc);
    }
    nd0 -= ucd;
    nd1 -= vcd;
    nd2 -= wcd;
    double ur = u - uc, vr = v - vc, wr = w - wc;
    double F0 = (Xuu * ur * fabs(ur) + Xwq * wr * q + Xqq * q * q + Xvr * vr * r + Xrr * r * r
                 - WB * st);
    double F1 = Yvv * vr * fabs(vr) + Yrr * r * fabs(r) + Yur * ur * r + Yuv * ur * vr
                - mzG * q * r;
    double F2 = (Zww * wr * fabs(wr) + Zqq * q * fabs(q) + Zuq * ur * q + Zuw * ur * wr
                 + mzG * q * q + WB * ct);
    double F3 = (Mww * wr * fabs(wr) + Mqq * q * fabs(q) + Muq * ur * q + Muw * ur * wr
                 + mzG * (vr * r - wr * q) - BG * st);
    double F4 = Nvv * vr * fabs(vr) + Nrr * r * fabs(r) + Nur * ur * r + Nuv * ur * vr;
    const double (*M)[5] = C->M;
    double nd[5] = {nd0, nd1, nd2, nd3, nd4};
    double F[5] = {F0, F1, F2, F3, F4};
    for (int i = 0; i < 5; ++i)
        tau[i] = M[i][0] * nd[0] + M[i][1] * nd[1] + M[i][2] * nd[2] + M[i][3] * nd[3]
                 + M[i][4] * nd[4] - F[i];
}

void ppc_inverse(const PpcCore *C, const double eta[5], const double nu[5], const double U[5],
                 double speed, double direction, double tau[5]) {
    const Trig5 g = trig5_of(eta);
    inverse_t(C, &g, nu, U, speed, direction, tau);
}

static void inverse_inertia_t(const PpcCore *C, const Trig5 *g, const double nu[5],
                              const double U[5], double tau[5]) {
    double nd[5];
    nu_dot_desired(g, nu, U, nd);
    const double (*M)[5] = C->M;
    for (int i = 0; i < 5; ++i)
        tau[i] = M[i][0] * nd[0] + M[i][1] * nd[1] + M[i][2] * nd[2] + M[i][3] * nd[3]
                 + M[i][4] * nd[4];
}

void ppc_inverse_inertia(const PpcCore *C, const double eta[5], const double nu[5],
                         const double U[5], double tau[5]) {
    const Trig5 g = trig5_of(eta);
    inverse_inertia_t(C, &g, nu, U, tau);
}

/* Vehicle.applied_U: J nu_dot + J_dot nu with nu_dot from Vehicle.derivatives (dist = 0) */
static void applied_U_t(const PpcCore *C, const Trig5 *g, const double nu[5],
                        const double tau[5], double speed, double dir, double U[5]) {
    double c[6], nr[5], F[5], rhs[5], nd[5], a[5], jd[5];
    const Current5 cur = current5_of(speed, dir);
    current5_body(g, nu, &cur, c);
    nr[0] = nu[0] - c[0]; nr[1] = nu[1] - c[1]; nr[2] = nu[2] - c[2]; nr[3] = nu[3];
    nr[4] = nu[4];
    forces(C->cfg.nom, C->mass, nr, g->st, g->ct, F);
    for (int i = 0; i < 5; ++i) rhs[i] = tau[i] + F[i];
    const double (*Mi)[5] = C->Minv;
    for (int i = 0; i < 5; ++i)
        nd[i] = Mi[i][0] * rhs[0] + Mi[i][1] * rhs[1] + Mi[i][2] * rhs[2] + Mi[i][3] * rhs[3]
                + Mi[i][4] * rhs[4];
    nd[0] += c[3];
    nd[1] += c[4];
    nd[2] += c[5];
    j5_apply(g, nd, a);
    j5dot_nu(g, nu, jd);
    for (int i = 0; i < 5; ++i) U[i] = a[i] + jd[i];
}

void ppc_applied_U(const PpcCore *C, const double eta[5], const double nu[5],
                   const double tau[5], double speed, double dir, double U[5]) {
    const Trig5 g = trig5_of(eta);
    applied_U_t(C, &g, nu, tau, speed, dir, U);
}

static void applied_U_inertia_t(const PpcCore *C, const Trig5 *g, const double nu[5],
                                const double tau[5], double U[5]) {
    double nd[5], a[5], jd[5];
    const double (*Mi)[5] = C->Minv;
    for (int i = 0; i < 5; ++i)
        nd[i] = Mi[i][0] * tau[0] + Mi[i][1] * tau[1] + Mi[i][2] * tau[2] + Mi[i][3] * tau[3]
                + Mi[i][4] * tau[4];
    j5_apply(g, nd, a);
    j5dot_nu(g, nu, jd);
    for (int i = 0; i < 5; ++i) U[i] = a[i] + jd[i];
}

void ppc_applied_U_inertia(const PpcCore *C, const double eta[5], const double nu[5],
                           const double tau[5], double U[5]) {
    const Trig5 g = trig5_of(eta);
    applied_U_inertia_t(C, &g, nu, tau, U);
}

/* ------------------------------------------------------------------------------------------ */
/* channel_core.py: ControllerCore                                                            */

static int index_of(const char *s, const char *const *names, int n) {
    for (int i = 0; i < n; ++i)
        if (strcmp(s, names[i]) == 0) return i;
    return -1;
}

static const char *const LAWS[] = {"pp_iftsmc", "aftsmc", "ftsmc", "ntsmc"};
static const char *const VARIANTS[] = {"exact", "paper62"};
static const char *const OBSERVERS[] = {"ftsmdo_implicit", "ftsmdo_explicit", "smdo", "eso",
                                        "none"};
static const char *const PERFS[] = {"improved", "exponential"};
static const char *const FLOORS[] = {"error", "warn", "off", "raise"};   /* PPC_FLOOR_* */
static const char *const INVERSES[] = {"full", "inertia"};

static void py_str_repr(const char *s, char *buf, size_t n) { snprintf(buf, n, "'%s'", s); }

static int check_pos(const char *name, double v, char *msg, size_t n) {
    if (!(v > 0.0) || isinf(v)) {
        REPR(vs, v);
        set_msg(msg, n, "observer: %s = %s must be a positive finite number (SPEC §5)", name, vs);
        return -1;
    }
    return 0;
}

int ppc_init(PpcCore *C, const PpcConfig *cfg, char *msg, size_t n) {
    memset(C, 0, sizeof *C);
    C->cfg = *cfg;
    const PpcConfig *g = &C->cfg;
    char rs[64];
    if ((C->law = index_of(g->law, LAWS, 4)) < 0) {
        py_str_repr(g->law, rs, sizeof rs);
        set_msg(msg, n, "law = %s is not one of ('pp_iftsmc', 'aftsmc', 'ftsmc', 'ntsmc') (SPEC §6)", rs);
        return -1;
    }
    if ((C->variant = index_of(g->pp_variant, VARIANTS, 2)) < 0) {
        py_str_repr(g->pp_variant, rs, sizeof rs);
        set_msg(msg, n, "pp_variant = %s is not one of ('exact', 'paper62') (SPEC §6.1)", rs);
        return -1;
    }
    if ((C->observer = index_of(g->observer, OBSERVERS, 5)) < 0) {
        py_str_repr(g->observer, rs, sizeof rs);
        set_msg(msg, n, "observer = %s is not one of ('ftsmdo_implicit', 'ftsmdo_explicit', "
                "'smdo', 'eso', 'none') (SPEC §5.2)", rs);
        return -1;
    }
    if ((C->inverse = index_of(g->inverse_model, INVERSES, 2)) < 0) {
        py_str_repr(g->inverse_model, rs, sizeof rs);
        set_msg(msg, n, "inverse_model = %s is not one of ('full', 'inertia') (SPEC §12.2)", rs);
        return -1;
    }
    if ((C->floor_policy = index_of(g->floor_policy, FLOORS, 4)) < 0) {
        py_str_repr(g->floor_policy, rs, sizeof rs);
        set_msg(msg, n, "floor_policy = %s is not one of 'raise', 'error', 'warn', 'off'", rs);
        return -1;
    }
    /* observers (make_observer: the gains the chosen observer uses) */
    if (C->observer == PPC_OBS_IMPLICIT || C->observer == PPC_OBS_EXPLICIT) {
        if (check_pos("a1", g->a1, msg, n) || check_pos("a2", g->a2, msg, n)) return -1;
        int m = g->m, nn = g->n;
        if (m <= 0 || nn <= 0 || m % 2 == 0 || nn % 2 == 0 || !(m < nn)) {
            set_msg(msg, n, "observer: m = %d, n = %d must be odd positive integers with m < n "
                    "(SPEC §5.1, P54, §9 P8)", m, nn);
            return -1;
        }
        C->expo = (double)m / (double)nn;
        if (check_pos("gamma_o", g->gamma_o, msg, n)) return -1;
    } else if (C->observer == PPC_OBS_SMDO) {
        if (check_pos("gamma_o", g->gamma_o, msg, n)) return -1;
        if (!(g->smdo_lpf_tau >= 0.0) || isinf(g->smdo_lpf_tau)) {
            REPR(vs, g->smdo_lpf_tau);
            set_msg(msg, n, "observer: smdo_lpf_tau = %s must be >= 0 (SPEC §11)", vs);
            return -1;
        }
    } else if (C->observer == PPC_OBS_ESO) {
        if (check_pos("eso_omega0", g->eso_omega0, msg, n)) return -1;
    }
    /* envelopes (EnvelopeChannel.__init__) */
    for (int i = 0; i < 5; ++i) {
        if (!(0.0 <= g->delta && g->delta <= 1.0)) {
            REPR(vs, g->delta);
            set_msg(msg, n, "envelope: delta = %s violates 0 <= delta <= 1 (SPEC §4, §9 P8)", vs);
            return -1;
        }
        if (!(g->rho_inf[i] > 0.0)) {
            REPR(vs, g->rho_inf[i]);
            set_msg(msg, n, "envelope: rho_inf = %s must be > 0 (SPEC §9 P8)", vs);
            return -1;
        }
        if (!(0.0 < g->w0 && g->w0 < 1.0)) {
            REPR(vs, g->w0);
            set_msg(msg, n, "envelope: w0 = %s must lie in (0, 1) (SPEC §9 P1)", vs);
            return -1;
        }
        if (!(0.0 <= g->rearm_margin && g->rearm_margin < 0.5)) {
            REPR(vs, g->rearm_margin);
            set_msg(msg, n, "envelope: rearm_margin = %s must lie in [0, 0.5) (SPEC §9 P4)", vs);
            return -1;
        }
    }
    /* as ControllerCore.__init__ (make_performance's text) */
    if ((C->performance = index_of(g->performance, PERFS, 2)) < 0) {
        py_str_repr(g->performance, rs, sizeof rs);
        set_msg(msg, n, "performance kind = %s is not one of 'improved', 'exponential' (SPEC §3)",
                rs);
        return -1;
    }
    /* nominal vehicle */
    mass_matrix(g->nom, C->M, &C->mass);
    if (!inv5(C->M, C->Minv)) {
        set_msg(msg, n, "nominal vehicle (nom_*): the mass matrix is singular");
        return -1;
    }
    for (int i = 0; i < 5; ++i) C->rho_inf[i] = g->rho_inf[i];
    ppc_reset(C);
    return 0;
}

int ppc_initialize(PpcCore *C, const PpcConfig *cfg, char *msg, size_t n) {
    char buf[PPC_MSG], vb[PPC_MSG];
    int np = ppc_validate_parameters(cfg, buf, sizeof buf);
    int nv = ppc_vehicle_problems(cfg, vb, sizeof vb);
    if (np + nv > 0) {
        set_msg(msg, n, "parameter validation failed (SPEC §9 P8): %s%s%s", buf,
                (np && nv) ? "; " : "", vb);
        return -1;
    }
    if (ppc_init(C, cfg, buf, sizeof buf) != 0) {
        set_msg(msg, n, "invalid parameter: %s", buf);
        return -1;
    }
    return 0;
}

void ppc_reset(PpcCore *C) {
    for (int i = 0; i < 5; ++i) {
        obs_reset(&C->obs[i]);
        env_reset(C, i);
    }
    C->validated_h = 0.0;
    C->nevents = 0;
}

/* EnvelopeChannel.raise_rho_inf */
static void env_raise_rho_inf(PpcCore *C, int i, double rho_inf) {
    PpcEnv *E = &C->env[i];
    C->rho_inf[i] = rho_inf;
    if (E->armed != 0.0) {
        if (C->cfg.auto_rho0 && E->rho0_eff < 2.0 * rho_inf) E->rho0_eff = 2.0 * rho_inf;
        env_make_perf(C, i);
    }
}

/* ControllerCore._raise_to_floor: the one warning into W, or problems into M */
static void raise_to_floor(PpcCore *C, double h, const double fl[5], double solver_abs_err,
                           Msgs *M, Msgs *W) {
    const PpcConfig *c = &C->cfg;
    int idx[5], nr = 0;
    double old[5], need[5];
    for (int i = 0; i < 5; ++i) {
        double ri = C->rho_inf[i], nd = fl[i];
        if (solver_abs_err >= 0.0 && 100.0 * solver_abs_err > nd) nd = 100.0 * solver_abs_err;
        if (!(ri < nd * (1.0 - FLOOR_RTOL))) continue;
        if (!c->auto_rho0 && !(c->rho0 > nd)) {
            char rs[40], r0[40];
            ppc_repr(ri, rs, sizeof rs);
            ppc_repr(c->rho0, r0, sizeof r0);
            msgs_add(M, "rho_inf[%d] (%s) = %s raised to the P2 floor %.4g for h = %g s would "
                     "reach rho0 = %s (auto_rho0 off; SPEC §9 P2, §13.2)", i, CH[i], rs, nd, h, r0);
            continue;
        }
        idx[nr] = i; old[nr] = ri; need[nr] = nd; ++nr;
    }
    if (M->count > 0 || nr == 0) return;
    char os[64], list[512];
    size_t k = 0;
    list[0] = '\0';
    for (int j = 0; j < nr; ++j) {
        env_raise_rho_inf(C, idx[j], need[j]);
        k += (size_t)snprintf(list + k, k < sizeof list ? sizeof list - k : 0, "%srho_inf_%s %.4g -> %.4g",
                              j ? ", " : "", CH[idx[j]], old[j], need[j]);
        if (k >= sizeof list) k = sizeof list - 1;
    }
    py_str_repr(c->observer, os, sizeof os);
    msgs_add(W, "floor_policy 'raise': rho_inf below the P2 floor for h = %g s (observer %s, "
             "delta = %g, k_s = %g) raised to it: %s%s (SPEC §13.2)", h, os, c->delta,
             c->floor_ks, list, c->auto_rho0 ? " (rho0 follows: auto_rho0)" : "");
}

int ppc_validate(PpcCore *C, double h, double solver_abs_err, char *msg, size_t n,
                 char *warn, size_t nw, int *nwarn) {
    const PpcConfig *c = &C->cfg;
    Msgs M = {msg, n, 0, "; "};
    int probs = ppc_validate_parameters(c, msg, n);
    M.count = probs;
    if (nwarn) *nwarn = 0;
    if (warn && nw) warn[0] = 0;
    if (!(h > 0.0)) {
        REPR(hs, h);
        msgs_add(&M, "h = %s violates 'h > 0' (SPEC §5.2, §7)", hs);
        return M.count;
    }
    if (C->observer == PPC_OBS_EXPLICIT && c->a1 * h >= 2.0) {
        REPR(vs, c->a1 * h);
        msgs_add(&M, "a1*h = %s violates 'a1*h < 2' (explicit FT-SMDO stability, SPEC §5.2a)", vs);
    }
    if (C->law == PPC_LAW_PP && C->floor_policy != PPC_FLOOR_OFF && M.count == 0) {
        double fl[5];
        ppc_floor(C, h, fl);
        Msgs W = {warn, nw, 0, "\n"};
        if (C->floor_policy == PPC_FLOOR_RAISE) {
            raise_to_floor(C, h, fl, solver_abs_err, &M, &W);
            if (nwarn) *nwarn = W.count;
            return M.count;
        }
        Msgs *dst = C->floor_policy == PPC_FLOOR_ERROR ? &M : &W;
        for (int i = 0; i < 5; ++i) {
            double ri = C->rho_inf[i], fi = fl[i];
            char rs[40], os[64];
            ppc_repr(ri, rs, sizeof rs);
            py_str_repr(c->observer, os, sizeof os);
            if (ri < fi * (1.0 - FLOOR_RTOL))
                msgs_add(dst, "rho_inf[%d] (%s) = %s violates 'rho_inf >= k_s*|Ud_tilde|/"
                         "Phi*(delta)' = %.4g for h = %g s, observer %s, delta = %g (SPEC §9 P2)",
                         i, CH[i], rs, fi, h, os, c->delta);
            if (solver_abs_err >= 0.0 && ri < 100.0 * solver_abs_err)
                msgs_add(dst, "rho_inf[%d] (%s) = %s violates 'rho_inf >= 100 x solver absolute "
                         "error' = %g (SPEC §9 P2)", i, CH[i], rs, 100.0 * solver_abs_err);
        }
        if (nwarn) *nwarn = W.count;
    }
    return M.count;
}

int ppc_core_step(PpcCore *C, double t, const double e[5], const double e_dot[5],
                  const double z1d_ddot[5], const double z2[5], double U[5], double Ud[5],
                  double rho[5], double eps[5], double s[5], char *msg, size_t n) {
    const PpcConfig *g = &C->cfg;
    C->nevents = 0;
    if (C->law != PPC_LAW_PP) {
        for (int i = 0; i < 5; ++i) {
            double ud = obs_estimate(C, i, z2[i]);
            Ud[i] = ud;
            double udc = g->compensate ? ud : 0.0;
            double ei = e[i], edi = e_dot[i];
            env_arm_for_display(C, i, t, ei);
            rho[i] = env_rho_at(C, i, t);
            if (C->law == PPC_LAW_AFTSMC) aftsmc(g, ei, edi, z1d_ddot[i], udc, &U[i], &s[i]);
            else if (C->law == PPC_LAW_FTSMC) ftsmc(g, ei, edi, z1d_ddot[i], udc, &U[i], &s[i]);
            else ntsmc(g, ei, edi, z1d_ddot[i], udc, &U[i], &s[i]);
            eps[i] = ei;
        }
        return 0;
    }
    if (C->variant == PPC_VAR_PAPER62) {
        for (int i = 0; i < 5; ++i) {
            double ud = obs_estimate(C, i, z2[i]);
            Ud[i] = ud;
            double udc = g->compensate ? ud : 0.0;
            double r, rd, rdd, delta, ec;
            int pos;
            env_update(C, i, t, e[i], &r, &rd, &rdd, &delta, &pos, &ec);
            Conv cv;
            if (convert(ec, e_dot[i], r, rd, rdd, delta, pos, &cv, msg, n)) return -1;
            pp_paper62(g, &cv, r, delta, z1d_ddot[i], udc, &U[i], &s[i]);
            rho[i] = r;
            eps[i] = cv.eps;
        }
        return 0;
    }
    /* PP-IFTSMC 'exact': the fused form of ControllerCore.step */
    const double alpha = g->alpha, beta = g->beta, a = (double)g->q / (double)g->p, mu = g->mu;
    const double l1 = (2.0 - a) * pow(mu, a - 1.0), l2 = (a - 1.0) * pow(mu, a - 2.0);
    const double am1 = a - 1.0;
    const double k1 = g->kappa1, k2 = g->kappa2, k3 = g->kappa3, n1 = g->n1, n2 = g->n2;
    for (int i = 0; i < 5; ++i) {
        double ud = obs_estimate(C, i, z2[i]);
        Ud[i] = ud;
        double udc = g->compensate ? ud : 0.0;
        double ei = e[i], edi = e_dot[i];
        double r, rd, rdd, delta, ec;
        int pos;
        env_update(C, i, t, ei, &r, &rd, &rdd, &delta, &pos, &ec);
        if (!(r > 0.0)) {
            REPR(rs, r);
            set_msg(msg, n, "error conversion: rho = %s must be > 0 (SPEC §3, §4)", rs);
            return -1;
        }
        double w = ec / r, A, B, AmB;
        if (pos) { A = w + delta; B = 1.0 - w; AmB = 2.0 * w + (delta - 1.0); }
        else { A = w + 1.0; B = delta - w; AmB = 2.0 * w + (1.0 - delta); }
        if (!(A > 0.0 && B > 0.0)) {
            Conv cv;
            convert(ec, edi, r, rd, rdd, delta, pos, &cv, msg, n);
            return -1;
        }
        double ep = 0.5 * log1p(AmB / B);
        double w_dot = (edi - w * rd) / r;
        double AB = A * B;
        double eps_dot = (1.0 + delta) / (2.0 * AB) * w_dot;
        double ax = fabs(ep), vs, dvs;
        if (ax >= mu) {
            if (ep > 0.0) vs = pow(ep, a);
            else if (ep < 0.0) vs = -(pow(-ep, a));
            else vs = ep == 0.0 ? 0.0 : NAN;
            dvs = a * pow(ax, am1);
        } else {
            vs = l1 * ep + l2 * ep * ax;
            dvs = l1 + 2.0 * l2 * ax;
        }
        double si = alpha * ep + eps_dot + beta * vs;
        double k = k1 * atan(n1 * si) + k2 * fabs(si) * asinh(n2 * si) + k3 * si;
        U[i] = (z1d_ddot[i] - udc
                - (alpha + beta * dvs) * r * w_dot
                - (2.0 * r * AB / (1.0 + delta)) * k
                - r * (A - B) / AB * w_dot * w_dot
                + 2.0 * rd * w_dot + rdd * w);
        s[i] = si;
        rho[i] = r;
        eps[i] = ep;
    }
    return 0;
}

void ppc_core_advance(PpcCore *C, const double U_applied[5], double h) {
    for (int i = 0; i < 5; ++i) obs_advance(C, i, U_applied[i], h);
}

void ppc_tracking_errors(const double z1[5], const double z2[5], const double z1d[5],
                         const double z2d[5], double e[5], double e_dot[5]) {
    for (int i = 0; i < 5; ++i) e[i] = z1[i] - z1d[i];
    double d = z1[4] - z1d[4];
    e[4] = atan2(sin(d), cos(d));
    for (int i = 0; i < 5; ++i) e_dot[i] = z2[i] - z2d[i];
}

/* PPController._control */
int ppc_control(PpcCore *C, double t, const double eta[5], const double nu[5],
                const double z1d[5], const double z2d[5], const double z1d_ddot[5], PpcOut *out,
                char *msg, size_t n) {
    const PpcConfig *g = &C->cfg;
    double theta_max = g->theta_max;
    if (!(fabs(eta[3]) < theta_max)) {
        REPR(ts, theta_max);
        set_msg(msg, n, "|theta| = %.6g rad >= theta_max = %s (SPEC §1)", fabs(eta[3]), ts);
        return -1;
    }
    if (!(fabs(z1d[3]) < theta_max)) {
        REPR(ts, theta_max);
        set_msg(msg, n, "|theta_d| = %.6g rad >= theta_max = %s", fabs(z1d[3]), ts);
        return -1;
    }
    double z2[5], e_dot[5];
    const Trig5 trig = trig5_of(eta);     /* shared by every kinematic function of this step */
    j5_apply(&trig, nu, z2);
    ppc_tracking_errors(eta, z2, z1d, z2d, out->e, e_dot);
    if (ppc_core_step(C, t, out->e, e_dot, z1d_ddot, z2, out->U, out->Ud_hat, out->rho, out->eps,
                      out->s, msg, n))
        return -1;
    double *U = out->U;
    double x = U[0] + U[1] + U[2] + U[3] + U[4];   /* Python sum(U): left to right */
    if (x - x != 0.0) {
        for (int i = 0; i < 5; ++i)
            if (!isfinite(U[i])) {
                char b[5][40], ts[40];
                for (int k = 0; k < 5; ++k) ppc_repr(U[k], b[k], sizeof b[k]);
                ppc_repr(t, ts, sizeof ts);
                set_msg(msg, n, "control law produced a non-finite U = [%s, %s, %s, %s, %s] at t = %s",
                        b[0], b[1], b[2], b[3], b[4], ts);
                return -1;
            }
    }
    double cs = 0.0, cd = 0.0;
    if (g->current_known) { cs = g->nom_current_speed; cd = g->nom_current_direction; }
    int inertia = C->inverse == PPC_INV_INERTIA;
    if (inertia) inverse_inertia_t(C, &trig, nu, U, out->tau);
    else inverse_t(C, &trig, nu, U, cs, cd, out->tau);
    int sat = 0;
    for (int i = 0; i < 5; ++i) {
        double lim = g->tau_max[i];
        if (out->tau[i] > lim) { out->tau[i] = lim; sat = 1; }
        else if (out->tau[i] < -lim) { out->tau[i] = -lim; sat = 1; }
    }
    out->saturated = sat;
    if (sat) {
        if (inertia) applied_U_inertia_t(C, &trig, nu, out->tau, out->U_applied);
        else applied_U_t(C, &trig, nu, out->tau, cs, cd, out->U_applied);
    } else {
        for (int i = 0; i < 5; ++i) out->U_applied[i] = U[i];
    }
    return 0;
}

/* PPController._step */
int ppc_do_step(PpcCore *C, double t, double h, const double eta[5], const double nu[5],
                const double z1d[5], const double z2d[5], const double z1d_ddot[5], PpcOut *out,
                char *msg, size_t n, char *warn, size_t nw) {
    if (warn && nw) warn[0] = 0;
    if (C->validated_h != h) {
        char buf[PPC_MSG];
        int nwarn = 0;
        if (ppc_validate(C, h, -1.0, buf, sizeof buf, warn, nw, &nwarn) > 0) {
            set_msg(msg, n, "infeasible configuration for step h = %g s: %s", h, buf);
            return -1;
        }
        C->validated_h = h;
    }
    if (ppc_control(C, t, eta, nu, z1d, z2d, z1d_ddot, out, msg, n)) return -1;
    ppc_core_advance(C, out->U_applied, h);
    return 0;
}

void ppc_counts(const PpcCore *C, int *viol, int *mexit, int *rearms, int v5[5], int m5[5],
                int r5[5]) {
    double v = 0.0, m = 0.0, r = 0.0;
    for (int i = 0; i < 5; ++i) {
        const PpcEnv *E = &C->env[i];
        v = v + E->violations;    /* Python sum() of floats, then int() */
        m = m + E->margin_exits;
        r = r + E->rearms;
        if (v5) v5[i] = (int)E->violations;
        if (m5) m5[i] = (int)E->margin_exits;
        if (r5) r5[i] = (int)E->rearms;
    }
    if (viol) *viol = (int)v;
    if (mexit) *mexit = (int)m;
    if (rearms) *rearms = (int)r;
}

void ppc_event_repr(const PpcEvent *ev, char *buf, size_t n) {
    static const char *const kinds[] = {"violation", "margin_exit", "delta_fallback", "infeasible"};
    char ts[40], ws[40], rs[40];
    ppc_repr(ev->t, ts, sizeof ts);
    ppc_repr(ev->w, ws, sizeof ws);
    ppc_repr(ev->rho0, rs, sizeof rs);
    snprintf(buf, n, "EnvelopeEvent(kind='%s', channel=%d, t=%s, w=%s, strict=%s, rearmed=%s, "
             "rho0=%s)", kinds[ev->kind], ev->channel, ts, ws, ev->strict ? "True" : "False",
             ev->rearmed ? "True" : "False", rs);
}

/* ------------------------------------------------------------------------------------------ */
/* state (ControllerCore.get_state layout)                                                    */

int ppc_state_size(const PpcCore *C) { return 5 * obs_state_size(C->observer) + 5 * 8; }

void ppc_get_state(const PpcCore *C, double *out) {
    int k = 0;
    for (int i = 0; i < 5; ++i) {
        double *f[7];
        int nf = obs_fields(C->observer, (PpcObs *)&C->obs[i], f);
        for (int j = 0; j < nf; ++j) out[k++] = *f[j];
    }
    for (int i = 0; i < 5; ++i) {
        const PpcEnv *E = &C->env[i];
        out[k++] = E->armed; out[k++] = E->t0; out[k++] = E->pos; out[k++] = E->rho0_eff;
        out[k++] = E->delta_eff; out[k++] = E->violations; out[k++] = E->rearms;
        out[k++] = E->margin_exits;
    }
}

int ppc_set_state(PpcCore *C, const double *st, int n) {
    if (n != ppc_state_size(C)) return -1;
    int k = 0;
    for (int i = 0; i < 5; ++i) {
        double *f[7];
        int nf = obs_fields(C->observer, &C->obs[i], f);
        for (int j = 0; j < nf; ++j) *f[j] = st[k++];
    }
    for (int i = 0; i < 5; ++i) {
        PpcEnv *E = &C->env[i];
        E->armed = st[k++]; E->t0 = st[k++]; E->pos = st[k++]; E->rho0_eff = st[k++];
        E->delta_eff = st[k++]; E->violations = st[k++]; E->rearms = st[k++];
        E->margin_exits = st[k++];
        if (E->armed) env_make_perf(C, i);
        else memset(&E->perf, 0, sizeof E->perf);
    }
    return 0;
}

/* observers.py eso_matrices, exported for the tests: f = Phi, g = Gamma (row-major) */
void ppc_eso_matrices(double omega0, double h, double f[4], double g[4]) {
    eso_matrices(omega0, h, f, g);
}

int ppc_nevents(const PpcCore *C) { return C->nevents; }

const PpcEvent *ppc_event(const PpcCore *C, int i) {
    return (i >= 0 && i < C->nevents) ? &C->events[i] : NULL;
}
