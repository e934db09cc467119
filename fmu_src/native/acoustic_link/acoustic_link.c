/*
 * NativeAcousticLink -- the leader's state over an acoustic modem to one follower (FMU-CONTRACT §7,
 * SPEC §13.1) as a native FMI 2.0 co-simulation FMU, the C twin of the pythonfmu AcousticLink
 * (fmu_src/models/pppauv_acoustic_link.py).
 *
 * The operations are those of fmu_src/pppmath/acoustic.py (SplitMix64, time_tol, quantize,
 * AcousticLinkCore.step) in the same order, so the outputs are bit-identical to the Python twin's
 * (tests/test_native_acoustic.py).  At doStep(t, h): every packet due by t is sent with the
 * inputs at t (one splitmix64 draw each decides its loss), then every packet arriving by t + h is
 * delivered; the outputs hold the newest packet received (no feedthrough).
 */
#include <math.h>
#include <stdint.h>
#include <string.h>

#include "fmi2_slave.h"
#include "acoustic_link_vars.h"

#define MAX_IN_FLIGHT 1024          /* pppmath.acoustic.MAX_IN_FLIGHT */

typedef struct {
    double arrival, send, v[10];
} Packet;

/* the model's part of the FMU state (plain data) */
typedef struct {
    uint64_t rng;                   /* splitmix64 state */
    long long k;                    /* index of the next packet to send */
    int n_pending, has_held;
    int sent, received, lost;
    double held_send, held[10];
    Packet pending[MAX_IN_FLIGHT];  /* in send order */
} LinkData;

#define P(name) (s->r[IR_##name])

static const int IR_STATE[10] = {IR_x, IR_y, IR_z, IR_theta, IR_psi,
                                 IR_x_dot, IR_y_dot, IR_z_dot, IR_theta_dot, IR_psi_dot};
static const int IR_L[10] = {IR_L_x, IR_L_y, IR_L_z, IR_L_theta, IR_L_psi,
                             IR_L_x_dot, IR_L_y_dot, IR_L_z_dot, IR_L_theta_dot, IR_L_psi_dot};

static uint64_t splitmix64(uint64_t *state) {
    uint64_t z = (*state += 0x9E3779B97F4A7C15ULL);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    return z ^ (z >> 31);
}

static double uniform(uint64_t *state) {
    return (double)(splitmix64(state) >> 11) * (1.0 / 9007199254740992.0);
}

static double time_tol(double t) {
    const double a = fabs(t);
    return 1e-9 * (a > 1.0 ? a : 1.0);
}

static double quantize(double v, double q) {
    if (q > 0.0) return floor(v / q + 0.5) * q;
    return v;
}

static void publish(Fmi2Slave *s) {
    const LinkData *d = (const LinkData *)s->data;
    if (d->has_held) {
        for (int k = 0; k < 10; ++k) s->r[IR_L[k]] = d->held[k];
        P(L_time) = d->held_send;
    }
    FMI2_I(s, packets_sent) = d->sent;
    FMI2_I(s, packets_received) = d->received;
    FMI2_I(s, packets_lost) = d->lost;
}

/* AcousticLinkCore.check (+ the base's finiteness check), every problem at once */
static int link_validate(Fmi2Slave *s, char *msg, size_t size) {
    char b[40];
    if (!(P(period) > 0.0))
        fmi2_add_problem(msg, size, "parameter period = %s s must be > 0 (SPEC §13.1)",
                         fmi2_fmtnum(P(period), b));
    if (!(P(latency) >= 0.0))
        fmi2_add_problem(msg, size, "parameter latency = %s s must be >= 0 (SPEC §13.1)",
                         fmi2_fmtnum(P(latency), b));
    if (!(P(sound_speed) > 0.0))
        fmi2_add_problem(msg, size, "parameter sound_speed = %s m/s must be > 0 (SPEC §13.1)",
                         fmi2_fmtnum(P(sound_speed), b));
    if (!(0.0 <= P(loss) && P(loss) <= 1.0))
        fmi2_add_problem(msg, size, "parameter loss = %s must be in [0, 1] (SPEC §13.1)",
                         fmi2_fmtnum(P(loss), b));
    if (!(P(quantize_position) >= 0.0))
        fmi2_add_problem(msg, size, "parameter quantize_position = %s m must be >= 0",
                         fmi2_fmtnum(P(quantize_position), b));
    if (!(P(quantize_angle) >= 0.0))
        fmi2_add_problem(msg, size, "parameter quantize_angle = %s rad must be >= 0",
                         fmi2_fmtnum(P(quantize_angle), b));
    fmi2_check_finite_parameters(s, msg, size);
    return msg[0] == '\0';
}

static fmi2Status link_initialize(Fmi2Slave *s) {
    LinkData *d = (LinkData *)s->data;
    memset(d, 0, sizeof *d);
    d->rng = (uint64_t)(int64_t)FMI2_I(s, seed);
    publish(s);
    return fmi2OK;
}

static fmi2Status link_step(Fmi2Slave *s, double t, double h) {
    LinkData *d = (LinkData *)s->data;
    const double tt = t + time_tol(t);
    const double qp = P(quantize_position), qa = P(quantize_angle);
    char b1[40], b2[40];
    while (P(first_send) + (double)d->k * P(period) <= tt) {
        d->k += 1;
        d->sent += 1;
        if (uniform(&d->rng) < P(loss)) {
            d->lost += 1;
            continue;
        }
        double delay = P(latency);
        if (FMI2_B(s, range_delay)) {
            const double dx = P(rx_x) - P(x), dy = P(rx_y) - P(y), dz = P(rx_z) - P(z);
            delay = delay + sqrt(dx * dx + dy * dy + dz * dz) / P(sound_speed);
        }
        if (d->n_pending >= MAX_IN_FLIGHT)
            return fmi2_fail(s, "t = %s: more than %d packets in flight (latency and range delay "
                             "much longer than the period %s s)", fmi2_fmtnum(t, b1),
                             MAX_IN_FLIGHT, fmi2_fmtnum(P(period), b2));
        Packet *p = &d->pending[d->n_pending++];
        p->arrival = t + delay;
        p->send = t;
        for (int k = 0; k < 10; ++k) {
            const double v = s->r[IR_STATE[k]];
            p->v[k] = k < 3 ? quantize(v, qp) : k < 5 ? quantize(v, qa) : v;
        }
    }
    double te = t + h;
    te = te + time_tol(te);
    int keep = 0;
    for (int i = 0; i < d->n_pending; ++i) {
        const Packet *p = &d->pending[i];
        if (p->arrival <= te) {
            d->received += 1;
            if (!d->has_held || p->send > d->held_send) {
                d->has_held = 1;
                d->held_send = p->send;
                memcpy(d->held, p->v, sizeof d->held);
            }
        } else {
            if (keep != i) d->pending[keep] = *p;
            ++keep;
        }
    }
    d->n_pending = keep;
    publish(s);
    return fmi2OK;
}

const Fmi2Model fmi2_model = {
    FMI2_GENERATED_FIELDS,
    .data_size = sizeof(LinkData),
    .validate = link_validate,
    .initialize = link_initialize,
    .do_step = link_step,
};
