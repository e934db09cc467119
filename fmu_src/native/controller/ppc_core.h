/*
 * ppc_core -- the PPController of pppauv-cosim in pure C (no FMI): the port of
 *
 *   fmu_src/pppmath/sigfun.py, performance.py, conversion.py, control_laws.py, observers.py,
 *   envelope.py, channel_core.py (ControllerCore), vehicle.py (kinematics, exact and inertia
 *   inverse, applied U) and fmu_src/models/pppauv_pp_controller.py (_step/_control: theta guard,
 *   saturation, observer fed the applied U)
 *
 * with the same floating-point operations in the same order, so that results agree with the
 * Python reference to round-off (tests/test_native_controller_core.py).  Build with
 *   gcc -O2 -std=c99 -ffp-contract=off -fno-builtin-sin -fno-builtin-cos
 * The only operation that differs is M^-1 (numpy/LAPACK in Python, Gauss-Jordan here), used
 * only for the applied U after saturation and by the 'inertia' applied U.
 *
 * Everything lives in one flat struct (PpcCore: no pointers), so a state save/restore is a
 * memcpy; ppc_get_state/ppc_set_state give the Python ControllerCore.get_state() layout
 * (5 observer states, then 5 envelope states) for cross-checks.
 *
 * Error messages (parameter validation, model errors) are the texts of the Python reference,
 * numbers formatted as Python's repr().
 */
#ifndef PPC_CORE_H
#define PPC_CORE_H

#include <stddef.h>

#ifdef __cplusplus
extern "C" {
#endif

#define PPC_MSG 4096
#define PPC_NVEH 37      /* nominal vehicle coefficients, order of pppmath.vehicle.REMUS100 */
#define PPC_MAX_EVENTS 20

enum { PPC_LAW_PP = 0, PPC_LAW_AFTSMC, PPC_LAW_FTSMC, PPC_LAW_NTSMC };
enum { PPC_VAR_EXACT = 0, PPC_VAR_PAPER62 };
enum { PPC_OBS_IMPLICIT = 0, PPC_OBS_EXPLICIT, PPC_OBS_SMDO, PPC_OBS_ESO, PPC_OBS_NONE };
enum { PPC_PERF_IMPROVED = 0, PPC_PERF_EXPONENTIAL };
enum { PPC_FLOOR_ERROR = 0, PPC_FLOOR_WARN, PPC_FLOOR_OFF, PPC_FLOOR_RAISE };
enum { PPC_INV_FULL = 0, PPC_INV_INERTIA };
enum { PPC_EV_VIOLATION = 0, PPC_EV_MARGIN_EXIT, PPC_EV_DELTA_FALLBACK, PPC_EV_INFEASIBLE };

/* ControllerConfig + the PPController FMU's other parameters (nominal vehicle, current, limits) */
typedef struct {
    char law[32], pp_variant[32], observer[32], performance[32], floor_policy[32],
        inverse_model[32];
    int compensate;
    /* observer */
    double gamma_o, a1, a2;
    int m, n;
    double eso_omega0;
    int eso_zero_init;
    double smdo_lpf_tau;
    /* PP-IFTSMC */
    double alpha, beta, kappa1, kappa2, kappa3;
    int p, q;
    double n1, n2, lam, mu;
    /* envelope */
    double rho0, rho_inf[5], sigma, t_f, delta, w0, rearm_margin;
    int auto_rho0, rearm;
    /* floor */
    double Ud_dot_max[5], floor_ks;
    /* comparison laws */
    double aftsmc_alpha, aftsmc_beta, aftsmc_k1, aftsmc_k2;
    int aftsmc_p, aftsmc_q;
    double aftsmc_lam;
    double ftsmc_alpha, ftsmc_beta, ftsmc_phi, ftsmc_gamma;
    int ftsmc_p, ftsmc_q, ftsmc_m, ftsmc_n;
    double ftsmc_mu;
    double ntsmc_beta, ntsmc_phi;
    int ntsmc_p, ntsmc_q;
    double ntsmc_lam;
    /* FMU-level parameters of PPController */
    double nom[PPC_NVEH];
    int current_known;
    double nom_current_speed, nom_current_direction;
    double tau_max[5];
    double theta_max;
} PpcConfig;

typedef struct {
    int improved;
    double rho0, rho_tf, sigma, t_f, a, k0, k1, k2, k3, k4;
} PpcPerf;

typedef struct {   /* state fields first, in the order of EnvelopeChannel._STATE */
    double armed, t0, pos, rho0_eff, delta_eff, violations, rearms, margin_exits;
    PpcPerf perf;  /* valid when armed (rebuilt from rho0_eff by set_state) */
} PpcEnv;

typedef struct {   /* union of the observers' state fields (layout per kind in ppc_get_state) */
    double initialized, zhat, zpred, h, ud_hat, s, raw, uf_prev, x1, x2, z2;
} PpcObs;

typedef struct {
    int kind, channel, strict, rearmed;
    double t, w, rho0;
} PpcEvent;

typedef struct {
    PpcConfig cfg;
    int law, variant, observer, performance, floor_policy, inverse;
    double expo;                    /* m/n of the FT-SMDOs */
    /* nominal vehicle */
    double M[5][5], Minv[5][5], mass;
    PpcObs obs[5];
    PpcEnv env[5];
    double rho_inf[5];              /* in use: cfg.rho_inf, raised by floor_policy 'raise' */
    double validated_h;             /* the step h validated last (0: none) */
    int nevents;                    /* events of the last step */
    PpcEvent events[PPC_MAX_EVENTS];
} PpcCore;

/* one controller step (SPEC §7 steps 1-6) */
typedef struct {
    double tau[5], U[5], Ud_hat[5], e[5], rho[5], eps[5], s[5], U_applied[5];
    int saturated;
} PpcOut;

/* ---- configuration ---------------------------------------------------------------------- */
/* defaults = ControllerConfig() (the PPController FMU's start values but floor_policy, whose
 * FMU start value is 'raise': pppauv_pp_controller.FMU_START) */
void ppc_config_default(PpcConfig *cfg);
/* set a parameter by its PPController FMU name; 0 = ok, -1 unknown name, -2 wrong kind */
int ppc_config_set_real(PpcConfig *cfg, const char *name, double v);
int ppc_config_set_int(PpcConfig *cfg, const char *name, int v);     /* Integer and Boolean */
int ppc_config_set_string(PpcConfig *cfg, const char *name, const char *v);
/* parameter table: i-th FMU parameter name and kind ('R', 'I', 'B', 'S'); NULL past the end */
const char *ppc_param_name(int i, char *kind);

/* ---- life cycle ------------------------------------------------------------------------- */
/* P8 problems of SPEC §9 (validate_parameters), "; "-joined into msg; returns their number */
int ppc_validate_parameters(const PpcConfig *cfg, char *msg, size_t n);
/* nominal vehicle problems (VehicleParams.problems), "; "-joined; returns their number */
int ppc_vehicle_problems(const PpcConfig *cfg, char *msg, size_t n);
/* ControllerCore(cfg) + Vehicle(nominal): 0 = ok, else -1 with the ValueError text in msg */
int ppc_init(PpcCore *core, const PpcConfig *cfg, char *msg, size_t n);
/* the PPController FMU's initialization: validate_parameters + vehicle problems, then
 * ppc_init; the message is the FMU's ("parameter validation failed (SPEC §9 P8): ...") */
int ppc_initialize(PpcCore *core, const PpcConfig *cfg, char *msg, size_t n);
void ppc_reset(PpcCore *core);
/* ControllerCore.validate(h): problems "; "-joined in msg (return count); floor warnings
 * (floor_policy 'warn'; with 'raise' the one warning naming the raised channels, whose rho_inf
 * is raised to the floor) "\n"-joined in warn (count in *nwarn); solver_abs_err < 0 = None */
int ppc_validate(PpcCore *core, double h, double solver_abs_err, char *msg, size_t n,
                 char *warn, size_t nw, int *nwarn);
/* P2 floor per channel for step h (ControllerCore.floor) */
void ppc_floor(const PpcCore *core, double h, double out[5]);
double ppc_phi_star(double delta, double alpha, double beta, int q, int p, double k1, double k2,
                    double k3, double n1, double n2);

/* ---- execution -------------------------------------------------------------------------- */
/* ControllerCore.step (steps 3-5): U, Ud_hat, rho, eps, s; 0 ok, -1 error (msg) */
int ppc_core_step(PpcCore *core, double t, const double e[5], const double e_dot[5],
                  const double z1d_ddot[5], const double z2[5], double U[5], double Ud[5],
                  double rho[5], double eps[5], double s[5], char *msg, size_t n);
void ppc_core_advance(PpcCore *core, const double U_applied[5], double h);
/* PPController._control at t (steps 1-6); does not advance */
int ppc_control(PpcCore *core, double t, const double eta[5], const double nu[5],
                const double z1d[5], const double z2d[5], const double z1d_ddot[5], PpcOut *out,
                char *msg, size_t n);
/* PPController._step: validate(h) if h changed (problems -> -1 with the FMU's message; floor
 * warnings in warn), _control, advance.  0 ok, -1 error */
int ppc_do_step(PpcCore *core, double t, double h, const double eta[5], const double nu[5],
                const double z1d[5], const double z2d[5], const double z1d_ddot[5], PpcOut *out,
                char *msg, size_t n, char *warn, size_t nw);

/* counters: totals and per channel (SPEC §12.3) */
void ppc_counts(const PpcCore *core, int *viol, int *mexit, int *rearms, int v5[5], int m5[5],
                int r5[5]);
/* the text of an event as Python's repr of EnvelopeEvent */
void ppc_event_repr(const PpcEvent *ev, char *buf, size_t n);
/* events of the last step (envelope bookkeeping, SPEC §9 P3, P4, §12.3) */
int ppc_nevents(const PpcCore *core);
const PpcEvent *ppc_event(const PpcCore *core, int i);

/* ---- state ------------------------------------------------------------------------------ */
int ppc_state_size(const PpcCore *core);                 /* len(ControllerCore.get_state()) */
void ppc_get_state(const PpcCore *core, double *out);
int ppc_set_state(PpcCore *core, const double *st, int n);   /* 0 ok, -1 wrong size */

/* ---- pieces, exported for the tests ----------------------------------------------------- */
void ppc_tracking_errors(const double z1[5], const double z2[5], const double z1d[5],
                         const double z2d[5], double e[5], double e_dot[5]);
void ppc_j_apply(const double eta[5], const double nu[5], double out[5]);
void ppc_inverse(const PpcCore *core, const double eta[5], const double nu[5], const double U[5],
                 double speed, double dir, double tau[5]);
void ppc_inverse_inertia(const PpcCore *core, const double eta[5], const double nu[5],
                         const double U[5], double tau[5]);
void ppc_applied_U(const PpcCore *core, const double eta[5], const double nu[5],
                   const double tau[5], double speed, double dir, double U[5]);
void ppc_applied_U_inertia(const PpcCore *core, const double eta[5], const double nu[5],
                           const double tau[5], double U[5]);
void ppc_repr(double x, char *buf, size_t n);   /* Python repr(float) */
void ppc_eso_matrices(double omega0, double h, double f[4], double g[4]);
size_t ppc_core_size(void);
size_t ppc_config_size(void);

#ifdef __cplusplus
}
#endif
#endif
