/*
 * NativePPController -- the prescribed-performance controller (FMU-CONTRACT §2) as a native
 * FMI 2.0 co-simulation FMU, the C twin of the pythonfmu PPController
 * (fmu_src/models/pppauv_pp_controller.py).
 *
 * The variables (names, value references, causality, units, start values, descriptions) are
 * generated from the twin (fmu_src/native/generate.py -> pp_controller_vars.h); the FMI boilerplate
 * is common/fmi2_slave.c; the controller itself is ppc_core.c (the same floating-point operations,
 * in the same order, as pppmath -- tests/test_native_controller_core.py and
 * tests/test_native_controller.py).  This file only maps FMU variables to the core:
 *
 *   exitInitializationMode: every parameter -> PpcConfig by its FMU name (the core's parameter
 *     table, ppc_param_name), ppc_initialize (SPEC §9 P8 validation with the twin's messages,
 *     naming the parameter and the SPEC rule; unknown law / observer / inverse_model ...), then
 *     no parameter may be NaN or infinite; the e_* outputs show the initial tracking error
 *     (in initialization mode they follow the inputs set so far, as the twin's);
 *   doStep(t, h): ppc_do_step (P2 floor check when h changes, theta guard, errors, observer,
 *     envelope, law, inverse, saturation, observer fed the applied U) -> outputs; the envelope
 *     counters change only with an event (logged as the twin logs it).
 *
 * A model error is fmi2Error with the message logged, and every later doStep is refused (the
 * framework's sticky error); the twin reports the same message (it returns fmi2Discard from
 * doStep and fmi2OK from exitInitializationMode, a pythonfmu limitation).
 * The FMU state is the framework's block: the values and the flat PpcCore.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "fmi2_slave.h"
#include "pp_controller_vars.h"
#include "ppc_core.h"

typedef struct {
    PpcCore core;
} CtrlData;

static const unsigned IN_ETA[5] = {IR_x, IR_y, IR_z, IR_theta, IR_psi};
static const unsigned IN_NU[5] = {IR_u, IR_v, IR_w, IR_q, IR_r};
static const unsigned IN_Z1D[5] = {IR_x_d, IR_y_d, IR_z_d, IR_theta_d, IR_psi_d};
static const unsigned IN_Z2D[5] = {IR_x_d_dot, IR_y_d_dot, IR_z_d_dot, IR_theta_d_dot,
                                   IR_psi_d_dot};
static const unsigned IN_ZDD[5] = {IR_x_d_ddot, IR_y_d_ddot, IR_z_d_ddot, IR_theta_d_ddot,
                                   IR_psi_d_ddot};
static const unsigned OUT_TAU[5] = {IR_tau_X, IR_tau_Y, IR_tau_Z, IR_tau_M, IR_tau_N};
static const unsigned OUT_U[5] = {IR_U_x, IR_U_y, IR_U_z, IR_U_theta, IR_U_psi};
static const unsigned OUT_UD[5] = {IR_Ud_hat_x, IR_Ud_hat_y, IR_Ud_hat_z, IR_Ud_hat_theta,
                                   IR_Ud_hat_psi};
static const unsigned OUT_E[5] = {IR_e_x, IR_e_y, IR_e_z, IR_e_theta, IR_e_psi};
static const unsigned OUT_RHO[5] = {IR_rho_x, IR_rho_y, IR_rho_z, IR_rho_theta, IR_rho_psi};
static const unsigned OUT_EPS[5] = {IR_eps_x, IR_eps_y, IR_eps_z, IR_eps_theta, IR_eps_psi};
static const unsigned OUT_S[5] = {IR_s_x, IR_s_y, IR_s_z, IR_s_theta, IR_s_psi};
static const unsigned OUT_VIOL[5] = {II_violations_x, II_violations_y, II_violations_z,
                                     II_violations_theta, II_violations_psi};
static const unsigned OUT_MEXIT[5] = {II_margin_exits_x, II_margin_exits_y, II_margin_exits_z,
                                      II_margin_exits_theta, II_margin_exits_psi};
static const unsigned OUT_REARM[5] = {II_rearms_x, II_rearms_y, II_rearms_z, II_rearms_theta,
                                      II_rearms_psi};

static void read5(const Fmi2Slave *s, const unsigned idx[5], double out[5]) {
    for (int i = 0; i < 5; ++i) out[i] = s->r[idx[i]];
}

static void write5(Fmi2Slave *s, const unsigned idx[5], const double v[5]) {
    for (int i = 0; i < 5; ++i) s->r[idx[i]] = v[i];
}

static const Fmi2Var *var_named(const char *name) {
    for (unsigned k = 0; k < fmi2_model.n_vars; ++k)
        if (strcmp(fmi2_model.vars[k].name, name) == 0) return &fmi2_model.vars[k];
    return NULL;
}

/* config_from_fmu: every parameter of the core's table from the FMU variable of that name */
static int read_config(Fmi2Slave *s, PpcConfig *cfg, char *msg, size_t n) {
    ppc_config_default(cfg);
    char kind;
    const char *name;
    for (int i = 0; (name = ppc_param_name(i, &kind)) != NULL; ++i) {
        const Fmi2Var *v = var_named(name);
        int rc = -1;
        if (v == NULL) {
            snprintf(msg, n, "internal error: the controller core's parameter %s is not a variable "
                     "of this FMU", name);
            return 0;
        }
        switch (v->type) {
        case FMI2_REAL: rc = ppc_config_set_real(cfg, name, s->r[v->index]); break;
        case FMI2_INTEGER: rc = ppc_config_set_int(cfg, name, s->i[v->index]); break;
        case FMI2_BOOLEAN: rc = ppc_config_set_int(cfg, name, s->b[v->index] ? 1 : 0); break;
        case FMI2_STRING: rc = ppc_config_set_string(cfg, name, fmi2_string(s, v->index)); break;
        default: break;
        }
        if (rc != 0) {
            snprintf(msg, n, "internal error: parameter %s has another type in the core", name);
            return 0;
        }
    }
    return 1;
}

static void publish_counts(Fmi2Slave *s, const PpcCore *core) {
    int v, m, r, v5[5], m5[5], r5[5];
    ppc_counts(core, &v, &m, &r, v5, m5, r5);
    FMI2_I(s, violations) = v;
    FMI2_I(s, margin_exits) = m;
    FMI2_I(s, rearms) = r;
    for (int i = 0; i < 5; ++i) {
        s->i[OUT_VIOL[i]] = v5[i];
        s->i[OUT_MEXIT[i]] = m5[i];
        s->i[OUT_REARM[i]] = r5[i];
    }
}

static void ctrl_preview(Fmi2Slave *s);

static fmi2Status ctrl_initialize(Fmi2Slave *s) {
    CtrlData *d = (CtrlData *)s->data;
    PpcConfig cfg;
    char msg[PPC_MSG];
    msg[0] = '\0';
    if (!read_config(s, &cfg, msg, sizeof msg))
        return fmi2_fail(s, "initialization failed: %s", msg);
    if (ppc_initialize(&d->core, &cfg, msg, sizeof msg) != 0)
        return fmi2_fail(s, "initialization failed: %s", msg);
    /* after the model's own checks (their messages are more specific), as pppauv_fmu_base */
    msg[0] = '\0';
    if (fmi2_check_finite_parameters(s, msg, sizeof msg) > 0) {
        char *semi = strstr(msg, "; ");
        if (semi) *semi = '\0';          /* the twin names the first one */
        return fmi2_fail(s, "initialization failed: %s", msg);
    }
    ctrl_preview(s);     /* the initial tracking error; tau, U, ... stay 0 */
    return fmi2OK;
}

/* PPController._preview: in initialization mode e_* follow the inputs set so far */
static void ctrl_preview(Fmi2Slave *s) {
    double z1[5], z1d[5], zero[5] = {0, 0, 0, 0, 0}, e[5], ed[5];
    read5(s, IN_ETA, z1);
    read5(s, IN_Z1D, z1d);
    ppc_tracking_errors(z1, zero, z1d, zero, e, ed);
    write5(s, OUT_E, e);
}

static fmi2Status ctrl_step(Fmi2Slave *s, double t, double h) {
    CtrlData *d = (CtrlData *)s->data;
    double eta[5], nu[5], z1d[5], z2d[5], zdd[5];
    read5(s, IN_ETA, eta);
    read5(s, IN_NU, nu);
    read5(s, IN_Z1D, z1d);
    read5(s, IN_Z2D, z2d);
    read5(s, IN_ZDD, zdd);
    PpcOut out;
    char msg[PPC_MSG], warn[PPC_MSG], ts[40];
    msg[0] = warn[0] = '\0';
    const double validated = d->core.validated_h;
    if (ppc_do_step(&d->core, t, h, eta, nu, z1d, z2d, zdd, &out, msg, sizeof msg, warn,
                    sizeof warn) != 0)
        return ppc_repr(t, ts, sizeof ts), fmi2_fail(s, "t = %s: %s", ts, msg);
    if (validated != h && warn[0]) {     /* floor warnings ('warn', 'raise'), once per h */
        const fmi2Status level = d->core.floor_policy == PPC_FLOOR_RAISE ? fmi2Warning : fmi2OK;
        for (char *line = warn, *next; line && *line; line = next) {
            next = strchr(line, '\n');
            if (next) *next++ = '\0';
            fmi2_log(s, level, "warning: %s", line);
        }
    }
    write5(s, OUT_TAU, out.tau);
    write5(s, OUT_U, out.U);
    write5(s, OUT_UD, out.Ud_hat);
    write5(s, OUT_E, out.e);
    write5(s, OUT_RHO, out.rho);
    write5(s, OUT_EPS, out.eps);
    write5(s, OUT_S, out.s);
    const int nev = ppc_nevents(&d->core);
    if (nev > 0) {    /* the counters change only together with an event (SPEC §9 P4) */
        publish_counts(s, &d->core);
        char buf[512];
        for (int i = 0; i < nev; ++i) {
            ppc_event_repr(ppc_event(&d->core, i), buf, sizeof buf);
            fmi2_log(s, fmi2OK, "envelope event at t = %.6g s: %s", t, buf);
        }
    }
    return fmi2OK;
}

const Fmi2Model fmi2_model = {
    FMI2_GENERATED_FIELDS,
    .data_size = sizeof(CtrlData),
    .initialize = ctrl_initialize,
    .preview = ctrl_preview,
    .do_step = ctrl_step,
};
