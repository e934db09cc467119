/*
 * NativeFollowerReference -- a follower's formation slot from the leader state received over an
 * acoustic link (FMU-CONTRACT §7, SPEC §13.1) as a native FMI 2.0 co-simulation FMU, the C twin
 * of the pythonfmu FollowerReference (fmu_src/models/pppauv_follower_reference.py).
 *
 * The operations are those of fmu_src/pppmath/acoustic.py (course_of, packet_prediction,
 * helix_prediction, blend_weights, blend, slot_reference, FollowerCore) and reference.py
 * (HelixPath.derivs, HelixPath.heading, _atan2_derivs, wrap_angle) in the same order; math.hypot
 * is CPython's (common/pymath.h).  Outputs bit-identical to the Python twin's
 * (tests/test_native_acoustic.py).  After doStep(t, h) the outputs belong to t + h.
 * A division by zero where Python raises ZeroDivisionError is a model error (fmi2Error, sticky).
 */
#include <math.h>
#include <string.h>

#include "fmi2_slave.h"
#include "follower_reference_vars.h"
#include "pymath.h"

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

#define SINC_SERIES 1e-4            /* pppmath.acoustic.SINC_SERIES */

typedef struct {
    int kind;                       /* 0: §2's virtual leader (helix), 1: a packet */
    double send, v[10];
} Source;

/* the model's part of the FMU state (plain data) */
typedef struct {
    double R0, period, climb, x_c, y_c, z_0, omega;   /* HelixPath */
    double a, b, T_b;
    Source cur, old;                /* FollowerCore.new, .old */
    int blending;
    double t_a;
} FolData;

typedef double Pi[4][4];            /* (x, y, z, chi) x (value, d/dt, d2/dt2, d3/dt3) */

#define P(name) (s->r[IR_##name])

static const int IR_LIN[10] = {IR_L_x, IR_L_y, IR_L_z, IR_L_theta, IR_L_psi,
                               IR_L_x_dot, IR_L_y_dot, IR_L_z_dot, IR_L_theta_dot, IR_L_psi_dot};
static const int IR_OUT[15] = {
    IR_x_d, IR_y_d, IR_z_d, IR_theta_d, IR_psi_d,
    IR_x_d_dot, IR_y_d_dot, IR_z_d_dot, IR_theta_d_dot, IR_psi_d_dot,
    IR_x_d_ddot, IR_y_d_ddot, IR_z_d_ddot, IR_theta_d_ddot, IR_psi_d_ddot};

static double wrap_angle(double a) { return atan2(sin(a), cos(a)); }

/* FollowerReference._make: 0 where HelixPath raises ValueError */
static int make(const Fmi2Slave *s, FolData *d) {
    if (!(P(R0) > 0.0) || P(period) == 0.0) return 0;
    d->R0 = P(R0);
    d->period = P(period);
    d->climb = P(climb);
    d->x_c = P(x_c);
    d->y_c = P(y_c);
    d->z_0 = P(z_0);
    d->omega = 2.0 * M_PI / d->period;
    d->a = P(a);
    d->b = P(b);
    d->T_b = P(blend_time);
    memset(&d->cur, 0, sizeof d->cur);
    memset(&d->old, 0, sizeof d->old);
    d->blending = 0;
    d->t_a = 0.0;
    return 1;
}

/* helix_prediction; 0 on a division by zero */
static int helix_prediction(const FolData *d, double t, Pi out) {
    const double w = d->omega, R = d->R0;
    const double c = cos(w * t), s = sin(w * t);
    const double p[3] = {d->x_c + R * c, d->y_c + R * s, d->z_0 + d->climb * t};
    const double v[3] = {-R * w * s, R * w * c, d->climb};
    double wk = w, cx = -s, sx = c, tmp;
    wk *= w; tmp = cx; cx = -sx; sx = tmp;
    const double ac[3] = {R * wk * cx, R * wk * sx, 0.0};
    wk *= w; tmp = cx; cx = -sx; sx = tmp;
    const double jk[3] = {R * wk * cx, R * wk * sx, 0.0};
    wk *= w; tmp = cx; cx = -sx; sx = tmp;
    const double sn[3] = {R * wk * cx, R * wk * sx, 0.0};
    const double a0 = v[1], a1 = ac[1], a2 = jk[1], a3 = sn[1];
    const double b0 = v[0], b1 = ac[0], b2 = jk[0], b3 = sn[0];
    const double N = a1 * b0 - a0 * b1;
    const double D = a0 * a0 + b0 * b0;
    const double Nd = a2 * b0 - a0 * b2;
    const double Dd = 2.0 * (a0 * a1 + b0 * b1);
    const double Ndd = a3 * b0 + a2 * b1 - a1 * b2 - a0 * b3;
    const double Ddd = 2.0 * (a1 * a1 + a0 * a2 + b1 * b1 + b0 * b2);
    if (D == 0.0 || D * D == 0.0 || D * D * D == 0.0) return 0;
    const double psiL1 = N / D;
    const double num2 = Nd * D - N * Dd;
    const double psiL2 = num2 / (D * D);
    const double psiL3 = (Ndd * D - N * Ddd) / (D * D) - 2.0 * num2 * Dd / (D * D * D);
    const double href = w * t + copysign(0.5 * M_PI, w);
    const double psiL = href + wrap_angle(atan2(a0, b0) - href);
    for (int i = 0; i < 3; ++i) {
        out[i][0] = p[i];
        out[i][1] = v[i];
        out[i][2] = ac[i];
        out[i][3] = jk[i];
    }
    out[3][0] = psiL;
    out[3][1] = psiL1;
    out[3][2] = psiL2;
    out[3][3] = psiL3;
    return 1;
}

/* packet_prediction */
static void packet_prediction(const double pk[10], double age, Pi out) {
    const double V = py_hypot(pk[5], pk[6]);
    double chi_k;
    if (pk[5] == 0.0 && pk[6] == 0.0)
        chi_k = pk[4];
    else
        chi_k = pk[4] + wrap_angle(atan2(pk[6], pk[5]) - pk[4]);
    const double w = pk[9];
    const double chi = chi_k + w * age;
    const double hh = 0.5 * w * age;
    double sinc;
    if (fabs(hh) < SINC_SERIES)
        sinc = 1.0 - hh * hh / 6.0;
    else
        sinc = sin(hh) / hh;
    const double r = V * age * sinc;
    const double cm = chi_k + hh;
    const double c = cos(chi), s = sin(chi);
    const double Vw = V * w;
    const double Vww = Vw * w;
    out[0][0] = pk[0] + r * cos(cm);
    out[0][1] = V * c;
    out[0][2] = -Vw * s;
    out[0][3] = -Vww * c;
    out[1][0] = pk[1] + r * sin(cm);
    out[1][1] = V * s;
    out[1][2] = Vw * c;
    out[1][3] = -Vww * s;
    out[2][0] = pk[2] + pk[7] * age;
    out[2][1] = pk[7];
    out[2][2] = 0.0;
    out[2][3] = 0.0;
    out[3][0] = chi;
    out[3][1] = w;
    out[3][2] = 0.0;
    out[3][3] = 0.0;
}

static int source(const FolData *d, const Source *src, double t, Pi out) {
    if (src->kind == 0) return helix_prediction(d, t, out);
    packet_prediction(src->v, t - src->send, out);
    return 1;
}

/* blend(old, new, s, T_b) into out */
static void blend(Pi old, Pi nw, double s, double T_b, Pi out) {
    const double s2 = s * s;
    const double b0 = 1.0 - s2 * s * (10.0 - 15.0 * s + 6.0 * s2);
    const double u = 1.0 - s;
    const double d1 = -30.0 * s2 * u * u;
    const double d2 = -60.0 * s * u * (1.0 - 2.0 * s);
    const double d3 = -60.0 * (1.0 - 6.0 * s + 6.0 * s2);
    const double b1 = d1 / T_b, b2 = d2 / (T_b * T_b), b3 = d3 / (T_b * T_b * T_b);
    for (int ch = 0; ch < 4; ++ch) {
        const double *o = old[ch], *n = nw[ch];
        double e0 = o[0] - n[0];
        if (ch == 3) e0 = wrap_angle(e0);
        const double e1 = o[1] - n[1];
        const double e2 = o[2] - n[2];
        const double e3 = o[3] - n[3];
        out[ch][0] = n[0] + b0 * e0;
        out[ch][1] = n[1] + b1 * e0 + b0 * e1;
        out[ch][2] = n[2] + b2 * e0 + 2.0 * b1 * e1 + b0 * e2;
        out[ch][3] = n[3] + b3 * e0 + 3.0 * b2 * e1 + 3.0 * b1 * e2 + b0 * e3;
    }
}

/* FollowerCore.leader; 0 on a division by zero */
static int leader(FolData *d, double t, Pi out) {
    Pi nw, old;
    if (!source(d, &d->cur, t, nw)) return 0;
    if (d->blending) {
        const double s = (t - d->t_a) / d->T_b;
        if (s < 1.0) {
            if (!source(d, &d->old, t, old)) return 0;
            blend(old, nw, s, d->T_b, out);
            return 1;
        }
        d->blending = 0;
        memset(&d->old, 0, sizeof d->old);
    }
    memcpy(out, nw, sizeof(Pi));
    return 1;
}

/* slot_reference: out = z1d[5], z2d[5], z1d_ddot[5]; 0 on a division by zero */
static int slot_reference(Pi P_, double a, double b, double out[15]) {
    const double chi = P_[3][0], w1 = P_[3][1], w2 = P_[3][2], w3 = P_[3][3];
    const double c = cos(chi), s = sin(chi);
    const double qx = c * a - s * b;
    const double qy = s * a + c * b;
    const double Sqx = -qy, Sqy = qx;
    const double k1 = w3 - w1 * w1 * w1;
    const double k3 = -3.0 * w1 * w2;
    const double pd[3] = {P_[0][0] + qx, P_[1][0] + qy, P_[2][0]};
    const double vd[3] = {P_[0][1] + w1 * Sqx, P_[1][1] + w1 * Sqy, P_[2][1]};
    const double ad[3] = {P_[0][2] + w2 * Sqx - w1 * w1 * qx, P_[1][2] + w2 * Sqy - w1 * w1 * qy,
                          P_[2][2]};
    const double jd[3] = {P_[0][3] + k1 * Sqx + k3 * qx, P_[1][3] + k1 * Sqy + k3 * qy, P_[2][3]};
    for (int i = 0; i < 3; ++i) {
        out[i] = pd[i];
        out[5 + i] = vd[i];
        out[10 + i] = ad[i];
    }
    if (vd[0] == 0.0 && vd[1] == 0.0) {     /* a slot at rest: the course's heading, level */
        out[3] = 0.0;
        out[4] = chi;
        out[8] = 0.0;
        out[9] = w1;
        out[13] = 0.0;
        out[14] = w2;
        return 1;
    }
    {   /* psi_d = atan2(y_d', x_d'), continuous near chi (_atan2_derivs) */
        const double e0 = vd[1], e1 = ad[1], e2 = jd[1], f0 = vd[0], f1 = ad[0], f2 = jd[0];
        const double Np = e1 * f0 - e0 * f1;
        const double Dp = e0 * e0 + f0 * f0;
        const double Ddp = 2.0 * (e0 * e1 + f0 * f1);
        const double Ndp = e2 * f0 - e0 * f2;
        if (Dp == 0.0 || Dp * Dp == 0.0) return 0;
        out[9] = Np / Dp;
        out[14] = (Ndp * Dp - Np * Ddp) / (Dp * Dp);
        out[4] = chi + wrap_angle(atan2(e0, f0) - chi);
    }
    {   /* theta_d = atan2(-z_d', h), h = hypot(x_d', y_d') */
        const double hxy = py_hypot(vd[0], vd[1]);
        const double g1 = vd[0] * ad[0] + vd[1] * ad[1];
        if (hxy == 0.0 || hxy * hxy * hxy == 0.0) return 0;
        const double h1 = g1 / hxy;
        const double h2 = (ad[0] * ad[0] + vd[0] * jd[0] + ad[1] * ad[1] + vd[1] * jd[1]) / hxy
                          - g1 * g1 / (hxy * hxy * hxy);
        const double e0 = -vd[2], e1 = -ad[2], e2 = -jd[2], f0 = hxy, f1 = h1, f2 = h2;
        const double Nt = e1 * f0 - e0 * f1;
        const double Dt = e0 * e0 + f0 * f0;
        const double Ddt = 2.0 * (e0 * e1 + f0 * f1);
        const double Ndt = e2 * f0 - e0 * f2;
        if (Dt == 0.0 || Dt * Dt == 0.0) return 0;
        out[3] = atan2(e0, f0);
        out[8] = Nt / Dt;
        out[13] = (Ndt * Dt - Nt * Ddt) / (Dt * Dt);
    }
    return 1;
}

static int outputs_at(FolData *d, double t, double out[15]) {
    Pi L;
    return leader(d, t, L) && slot_reference(L, d->a, d->b, out);
}

static void set_outputs(Fmi2Slave *s, const double out[15], double age) {
    for (int k = 0; k < 15; ++k) s->r[IR_OUT[k]] = out[k];
    P(age) = age;
}

static fmi2Status fail_div(Fmi2Slave *s, double t) {
    char b[40];
    return fmi2_fail(s, "t = %s: division by zero in the slot reference (the predicted path "
                     "velocity vanishes)", fmi2_fmtnum(t, b));
}

/* FollowerReference._initialize (+ the base's finiteness check), every problem at once */
static int fol_validate(Fmi2Slave *s, char *msg, size_t size) {
    char b1[40], b2[40];
    if (!(P(R0) > 0.0) || !(P(period) > 0.0))
        fmi2_add_problem(msg, size, "parameters R0 = %s m and period = %s s must be > 0",
                         fmi2_fmtnum(P(R0), b1), fmi2_fmtnum(P(period), b2));
    if (!(P(blend_time) >= 0.0))
        fmi2_add_problem(msg, size, "parameter blend_time = %s s must be >= 0",
                         fmi2_fmtnum(P(blend_time), b1));
    fmi2_check_finite_parameters(s, msg, size);
    return msg[0] == '\0';
}

static fmi2Status fol_initialize(Fmi2Slave *s) {
    FolData *d = (FolData *)s->data;
    double out[15];
    make(s, d);
    if (!outputs_at(d, s->core->start_time, out)) return fail_div(s, s->core->start_time);
    set_outputs(s, out, -1.0);
    return fmi2OK;
}

static void fol_preview(Fmi2Slave *s) {
    FolData d;
    double out[15];
    if (!make(s, &d) || !outputs_at(&d, s->core->start_time, out)) return;
    set_outputs(s, out, -1.0);
}

static fmi2Status fol_step(Fmi2Slave *s, double t, double h) {
    FolData *d = (FolData *)s->data;
    const double L_time = P(L_time);
    double out[15];
    /* FollowerCore.receive */
    if (L_time >= 0.0 && (d->cur.kind == 0 || L_time > d->cur.send)) {
        if (d->T_b > 0.0) {
            d->old = d->cur;
            d->blending = 1;
            d->t_a = t;
        }
        d->cur.kind = 1;
        d->cur.send = L_time;
        for (int k = 0; k < 10; ++k) d->cur.v[k] = s->r[IR_LIN[k]];
    }
    const double te = t + h;
    if (!outputs_at(d, te, out)) return fail_div(s, t);
    set_outputs(s, out, d->cur.kind == 0 ? -1.0 : te - d->cur.send);
    return fmi2OK;
}

const Fmi2Model fmi2_model = {
    FMI2_GENERATED_FIELDS,
    .data_size = sizeof(FolData),
    .validate = fol_validate,
    .initialize = fol_initialize,
    .preview = fol_preview,
    .do_step = fol_step,
};
