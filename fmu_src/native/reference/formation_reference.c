/*
 * NativeFormationReference -- the desired trajectory of one formation slot on the paper's helix
 * (FMU-CONTRACT §3, SPEC §2) as a native FMI 2.0 co-simulation FMU, the C twin of the pythonfmu
 * FormationReference (fmu_src/models/pppauv_formation_reference.py).
 *
 * The floating-point operations are those of fmu_src/pppmath/reference.py (HelixPath.derivs,
 * HelixPath.heading, slot_offset, _atan2_derivs, formation_reference, wrap_angle) in the same
 * order; math.hypot is CPython's own algorithm (common/pymath.h), sin/cos/atan2/pow the C
 * library's as in CPython.  Built with -ffp-contract=off -fno-builtin-sin/cos/pow the outputs are
 * bit-identical to the Python twin's (tests/test_native_reference.py).
 *
 * After doStep(t, h) the outputs are z1d, z2d, z1d_ddot at t + h (no inputs, no feedthrough);
 * in initialization mode and after exitInitializationMode at the start time.
 * A division by zero where Python raises ZeroDivisionError is a model error (fmi2Error, sticky).
 */
#include <math.h>
#include <string.h>

#include "fmi2_slave.h"
#include "formation_reference_vars.h"
#include "pymath.h"

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

/* the model's part of the FMU state: the path and the slot offset (from the parameters) */
typedef struct {
    double R0, period, climb, x_c, y_c, z_0, omega;   /* HelixPath */
    double a, b;                                      /* slot_offset */
} RefData;

#define P(name) (s->r[IR_##name])

/* HelixPath(...) and slot_offset(...) of the parameters; 0 where Python raises ValueError */
static int make_path(const Fmi2Slave *s, RefData *d) {
    if (!(P(R0) > 0.0) || P(period) == 0.0) return 0;
    const int side = FMI2_I(s, side);
    if (side != -1 && side != 0 && side != 1) return 0;
    d->R0 = P(R0);
    d->period = P(period);
    d->climb = P(climb);
    d->x_c = P(x_c);
    d->y_c = P(y_c);
    d->z_0 = P(z_0);
    d->omega = 2.0 * M_PI / d->period;
    if (side) {    /* slot_offset: R_f (-cos beta_f, side sin beta_f) */
        d->a = -P(R_f) * cos(P(beta_f));
        d->b = (double)side * P(R_f) * sin(P(beta_f));
    } else {
        d->a = 0.0;
        d->b = 0.0;
    }
    return 1;
}

static double wrap_angle(double a) { return atan2(sin(a), cos(a)); }

/* formation_reference(t, path, a, b): out = z1d[5], z2d[5], z1d_ddot[5]; 0 on a division by
 * zero (Python: ZeroDivisionError) */
static int reference(const RefData *d, double t, double out[15]) {
    /* HelixPath.derivs(t, 4) */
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

    /* leader heading psi_L = atan2(y_L', x_L') and its derivatives up to the third */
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
    const double href = w * t + copysign(0.5 * M_PI, w);     /* HelixPath.heading */
    const double psiL = href + wrap_angle(atan2(a0, b0) - href);

    double pd[3], vd[3], ad[3], jd[3];
    if (d->a != 0.0 || d->b != 0.0) {
        const double cp = cos(psiL), sp = sin(psiL);
        const double qx = cp * d->a - sp * d->b;
        const double qy = sp * d->a + cp * d->b;
        const double Sqx = -qy, Sqy = qx;
        const double w1 = psiL1, w2 = psiL2, w3 = psiL3;
        pd[0] = p[0] + qx;
        pd[1] = p[1] + qy;
        pd[2] = p[2];
        vd[0] = v[0] + w1 * Sqx;
        vd[1] = v[1] + w1 * Sqy;
        vd[2] = v[2];
        ad[0] = ac[0] + w2 * Sqx - w1 * w1 * qx;
        ad[1] = ac[1] + w2 * Sqy - w1 * w1 * qy;
        ad[2] = ac[2];
        const double k3 = -3.0 * w1 * w2;
        const double k1 = w3 - w1 * w1 * w1;
        jd[0] = jk[0] + k1 * Sqx + k3 * qx;
        jd[1] = jk[1] + k1 * Sqy + k3 * qy;
        jd[2] = jk[2];
    } else {
        memcpy(pd, p, sizeof pd);
        memcpy(vd, v, sizeof vd);
        memcpy(ad, ac, sizeof ad);
        memcpy(jd, jk, sizeof jd);
    }

    /* psi_d = atan2(y_d', x_d'), continuous near psi_L (_atan2_derivs) */
    {
        const double e0 = vd[1], e1 = ad[1], e2 = jd[1], f0 = vd[0], f1 = ad[0], f2 = jd[0];
        const double Np = e1 * f0 - e0 * f1;
        const double Dp = e0 * e0 + f0 * f0;
        const double Ddp = 2.0 * (e0 * e1 + f0 * f1);
        const double Ndp = e2 * f0 - e0 * f2;
        if (Dp == 0.0 || Dp * Dp == 0.0) return 0;
        const double psi1 = Np / Dp;
        const double psi2 = (Ndp * Dp - Np * Ddp) / (Dp * Dp);
        const double psi_raw = atan2(e0, f0);
        out[4] = psiL + wrap_angle(psi_raw - psiL);
        out[9] = psi1;
        out[14] = psi2;
    }
    /* theta_d = atan2(-z_d', h), h = hypot(x_d', y_d') */
    {
        const double hxy = py_hypot(vd[0], vd[1]);
        const double g1 = vd[0] * ad[0] + vd[1] * ad[1];
        const double h3 = pow(hxy, 3.0);
        if (hxy == 0.0 || h3 == 0.0) return 0;
        const double h1 = g1 / hxy;
        const double h2 = (ad[0] * ad[0] + vd[0] * jd[0] + ad[1] * ad[1] + vd[1] * jd[1]) / hxy
                          - g1 * g1 / h3;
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
    for (int i = 0; i < 3; ++i) {
        out[i] = pd[i];
        out[5 + i] = vd[i];
        out[10 + i] = ad[i];
    }
    return 1;
}

static const int IR_OUT[15] = {
    IR_x_d, IR_y_d, IR_z_d, IR_theta_d, IR_psi_d,
    IR_x_d_dot, IR_y_d_dot, IR_z_d_dot, IR_theta_d_dot, IR_psi_d_dot,
    IR_x_d_ddot, IR_y_d_ddot, IR_z_d_ddot, IR_theta_d_ddot, IR_psi_d_ddot};

static fmi2Status publish(Fmi2Slave *s, double t) {
    double out[15];
    char b[40];
    if (!reference((const RefData *)s->data, t, out))
        return fmi2_fail(s, "t = %s: division by zero in the reference of SPEC §2 (the path "
                         "velocity vanishes: check R0, period, R_f)", fmi2_fmtnum(t, b));
    for (int k = 0; k < 15; ++k) s->r[IR_OUT[k]] = out[k];
    return fmi2OK;
}

/* FormationReference._initialize (+ the base's finiteness check), every problem at once */
static int ref_validate(Fmi2Slave *s, char *msg, size_t size) {
    char b1[40], b2[40];
    if (!(P(R0) > 0.0))
        fmi2_add_problem(msg, size, "parameter R0 = %s m must be > 0 (helix radius, SPEC §2)",
                         fmi2_fmtnum(P(R0), b1));
    if (!(P(period) > 0.0))
        fmi2_add_problem(msg, size, "parameter period = %s s must be > 0 (omega = 2 pi / period, "
                         "SPEC §2)", fmi2_fmtnum(P(period), b1));
    const int side = FMI2_I(s, side);
    if (side != -1 && side != 0 && side != 1)
        fmi2_add_problem(msg, size, "parameter side = %d must be -1, 0 or +1 (port, leader, "
                         "starboard; SPEC §2)", side);
    if (P(R_f) >= P(R0))
        fmi2_add_problem(msg, size, "parameter R_f = %s m must be smaller than R0 = %s m "
                         "(SPEC §2)", fmi2_fmtnum(P(R_f), b1), fmi2_fmtnum(P(R0), b2));
    fmi2_check_finite_parameters(s, msg, size);
    return msg[0] == '\0';
}

static fmi2Status ref_initialize(Fmi2Slave *s) {
    make_path(s, (RefData *)s->data);
    return publish(s, s->core->start_time);
}

/* FormationReference._preview: outputs at the start time when they can be computed */
static void ref_preview(Fmi2Slave *s) {
    RefData d;
    double out[15];
    if (!make_path(s, &d) || !reference(&d, s->core->start_time, out)) return;
    for (int k = 0; k < 15; ++k) s->r[IR_OUT[k]] = out[k];
}

static fmi2Status ref_step(Fmi2Slave *s, double t, double h) { return publish(s, t + h); }

const Fmi2Model fmi2_model = {
    FMI2_GENERATED_FIELDS,
    .data_size = sizeof(RefData),
    .validate = ref_validate,
    .initialize = ref_initialize,
    .preview = ref_preview,
    .do_step = ref_step,
};
