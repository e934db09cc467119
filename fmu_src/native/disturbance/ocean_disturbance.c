/*
 * NativeOceanDisturbance -- the paper's unknown perturbations U_d (FMU-CONTRACT §4, SPEC §8) as a
 * native FMI 2.0 co-simulation FMU, the C twin of the pythonfmu OceanDisturbance
 * (fmu_src/models/pppauv_ocean_disturbance.py).
 *
 * The floating-point operations are those of fmu_src/pppmath/disturbance.py (Disturbance.__init__
 * term amplitudes, Disturbance.value) in the same order, so the outputs are bit-identical to the
 * Python twin's (tests/test_native_disturbance.py):
 *
 *     U_d,i(t) = sum_j A_ij sin(w_ij tau)  or  A_ij cos(w_ij tau),   tau = t + time_offset,
 *     A_ij = scale * (A0_ij * u_i) for paper61, scale * A0_ij for paper63, no terms for none.
 *
 * After doStep(t, h) the outputs are U_d(t + h).  Output derivatives (issue 12):
 * maxOutputDerivativeOrder = 1, fmi2GetRealOutputDerivatives(order 1) is the analytic
 * dU_d/dt = sum A w cos(w tau) (sin terms) - A w sin(w tau) (cos terms) at the last communication
 * point, so a master can extrapolate the plant's disturbance input over the next step.
 */
#include <math.h>
#include <string.h>

#include "fmi2_slave.h"
#include "ocean_disturbance_vars.h"

#define P(name) (s->r[IR_##name])

/* (kind, amplitude, omega) of disturbance.py: kind 0 = sin, 1 = cos; two terms per channel */
typedef struct { int kind; double A, w; } Term;
static const Term P61[5][2] = {
    {{0, 1.0, 0.02}, {1, 1.0, 0.05}},
    {{0, 1.0, 0.03}, {1, 1.0, 0.03}},
    {{0, 1.0, 0.04}, {1, 1.0, 0.02}},
    {{0, 1.0, 0.05}, {1, 1.0, 0.01}},
    {{0, 1.0, 0.02}, {1, 1.0, 0.03}},
};
static const Term P63[5][2] = {
    {{0, 1.0, 0.07}, {1, 1.0, 0.5}},
    {{0, 1.5, 0.03}, {1, 1.2, 0.05}},
    {{0, 1.8, 0.01}, {1, 1.0, 0.06}},
    {{0, 1.0, 0.05}, {1, 1.4, 0.01}},
    {{0, 2.0, 0.05}, {1, 1.0, 0.03}},
};
static const char *const PROFILES[] = {"none", "paper61", "paper63"};

/* the model's part of the FMU state: the terms of Disturbance(...) */
typedef struct {
    int nterms;              /* per channel: 0 (none) or 2 */
    Term terms[5][2];
    double time_offset;
} DistData;

static int profile_of(const Fmi2Slave *s) {
    const char *p = FMI2_S(s, profile);
    for (int k = 0; k < 3; ++k)
        if (strcmp(p, PROFILES[k]) == 0) return k;
    return -1;
}

/* Disturbance(profile, amplitudes=[u1..u5], scale, time_offset).terms */
static void make(const Fmi2Slave *s, DistData *d) {
    const int prof = profile_of(s);
    const double amps[5] = {P(u1), P(u2), P(u3), P(u4), P(u5)};
    const double scale = P(scale);
    memset(d, 0, sizeof *d);
    d->time_offset = P(time_offset);
    if (prof <= 0) return;
    d->nterms = 2;
    for (int i = 0; i < 5; ++i)
        for (int j = 0; j < 2; ++j) {
            const Term *t = prof == 1 ? &P61[i][j] : &P63[i][j];
            const double A = prof == 1 ? t->A * amps[i] : t->A;
            d->terms[i][j].kind = t->kind;
            d->terms[i][j].A = scale * A;
            d->terms[i][j].w = t->w;
        }
}

static const int IR_OUT[5] = {IR_dist_x, IR_dist_y, IR_dist_z, IR_dist_theta, IR_dist_psi};

/* Disturbance.value(t) into the outputs */
static void publish(Fmi2Slave *s, double t) {
    const DistData *d = (const DistData *)s->data;
    const double tau = t + d->time_offset;
    for (int i = 0; i < 5; ++i) {
        double v = 0.0;
        for (int j = 0; j < d->nterms; ++j) {
            const Term *q = &d->terms[i][j];
            v += q->A * (q->kind == 0 ? sin(q->w * tau) : cos(q->w * tau));
        }
        s->r[IR_OUT[i]] = v;
    }
}

static int dist_validate(Fmi2Slave *s, char *msg, size_t size) {
    if (profile_of(s) < 0)
        fmi2_add_problem(msg, size, "parameter profile = '%.60s': use one of none, paper61, "
                         "paper63 (SPEC §8)", FMI2_S(s, profile));
    fmi2_check_finite_parameters(s, msg, size);
    return msg[0] == '\0';
}

static fmi2Status dist_initialize(Fmi2Slave *s) {
    make(s, (DistData *)s->data);
    publish(s, s->core->start_time);
    return fmi2OK;
}

static void dist_preview(Fmi2Slave *s) {
    if (profile_of(s) < 0) return;
    make(s, (DistData *)s->data);
    publish(s, s->core->start_time);
}

static fmi2Status dist_step(Fmi2Slave *s, double t, double h) {
    publish(s, t + h);
    return fmi2OK;
}

/* dU_d/dt of one output at the last communication point */
static fmi2Status dist_derivative(Fmi2Slave *s, const Fmi2Var *v, int order, double *value) {
    const DistData *d = (const DistData *)s->data;
    const double tau = s->core->time + d->time_offset;
    int i = 0;
    while (i < 4 && IR_OUT[i] != (int)v->index) ++i;    /* the channel of output v */
    double dv = 0.0;
    (void)order;                /* 1 (maxOutputDerivativeOrder) */
    for (int j = 0; j < d->nterms; ++j) {
        const Term *q = &d->terms[i][j];
        dv += q->kind == 0 ? q->A * q->w * cos(q->w * tau) : -(q->A * q->w * sin(q->w * tau));
    }
    *value = dv;
    return fmi2OK;
}

const Fmi2Model fmi2_model = {
    FMI2_GENERATED_FIELDS,
    .data_size = sizeof(DistData),
    .validate = dist_validate,
    .initialize = dist_initialize,
    .preview = dist_preview,
    .do_step = dist_step,
    .output_derivative = dist_derivative,
};
