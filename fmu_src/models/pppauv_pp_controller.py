"""PPController FMU: prescribed-performance controller with disturbance observer (FMU-CONTRACT §2).

At doStep(t, h) the controller samples its inputs at t (SPEC §7): z2 = J(η)ν, the tracking errors
(ψ wrapped), the observer estimate Ûd, the envelope bookkeeping (auto ρ0, violation, re-arm), the
law U, the exact feedback-linearization inverse τ(η, ν, U) with the nominal vehicle model, the
saturation, and the observer update with the U that τ_sat really produces. τ is held over
[t, t+h). Law, observer and inverse are selected by the String parameters ``law``, ``observer``
and ``inverse_model`` ('full' exact inverse, or 'inertia' = M_nom ν̇_des only, SPEC §12.2).
"""
from __future__ import annotations

import math
import warnings
from dataclasses import fields
from operator import itemgetter

from pythonfmu.enums import Fmi2Status

from pppauv_fmu_base import PppauvSlave, ModelError, use_this_bundle

use_this_bundle(__file__)   # before the pppmath imports (see pppauv_fmu_base)
from pppmath.channel_core import (CHOICES, ControllerConfig, ControllerCore, tracking_errors,
                                  FMU_PARAMETER_NAMES as FMU_NAME, config_from_fmu)
from pppmath.interface import CHANNELS as CH, ETA, NU, TAU, ETA_UNITS, NU_UNITS, ACC_UNITS, TAU_UNITS
from pppmath.envelope import validate_parameters
from pppmath.vehicle import REMUS100, Vehicle, VehicleParams, j_apply, THETA_MAX_DEFAULT

STATE_IN = ETA + NU
STATE_UNITS = ETA_UNITS + NU_UNITS
TAU_MAX = tuple(f"{n}_max" for n in TAU)
# output names per quantity, precomputed for the step (no f-strings in the hot path)
OUT_U = tuple(f"U_{c}" for c in CH)
OUT_UD = tuple(f"Ud_hat_{c}" for c in CH)
OUT_E = tuple(f"e_{c}" for c in CH)
OUT_RHO = tuple(f"rho_{c}" for c in CH)
OUT_EPS = tuple(f"eps_{c}" for c in CH)
OUT_S = tuple(f"s_{c}" for c in CH)
OUT_VIOL = tuple(f"violations_{c}" for c in CH)
OUT_MEXIT = tuple(f"margin_exits_{c}" for c in CH)
OUT_REARM = tuple(f"rearms_{c}" for c in CH)
#: every Real output written by a step, in the order of _step's value list
OUT_ALL = TAU + OUT_U + OUT_UD + OUT_E + OUT_RHO + OUT_EPS + OUT_S
#: the Real inputs read by a step: eta, nu, z1d, z2d, z1d_ddot
IN_ALL = (STATE_IN + tuple(f"{c}_d" for c in CH) + tuple(f"{c}_d_dot" for c in CH)
          + tuple(f"{c}_d_ddot" for c in CH))
_read_inputs = itemgetter(*IN_ALL)
_read_limits = itemgetter(*TAU_MAX)

#: ControllerConfig field -> (unit, description). Every gain is an FMU parameter (FMU-CONTRACT §2).
PARAM_DOC = {
    "law": ("", "control law: pp_iftsmc (SPEC §6.1) | aftsmc | ftsmc | ntsmc (SPEC §6.2)"),
    "pp_variant": ("", "PP-IFTSMC terminal term: exact (regularized, SPEC §6.1) | paper62 (sec 6.2 tanh form)"),
    "compensate": ("", "use -Ud_hat in the law (false: the observer runs but is not used)"),
    "observer": ("", "disturbance observer: ftsmdo_implicit (default) | ftsmdo_explicit | smdo | eso | none (SPEC §5.2)"),
    "gamma_o": ("m/s2", "observer switching gain gamma_o; finite-time reaching needs gamma_o > sup|Ud| (SPEC §5.1)"),
    "a1": ("1/s", "FT-SMDO linear gain a1 (explicit form stable for a1*h < 2)"),
    "a2": ("1", "FT-SMDO power-term gain a2"),
    "m": ("1", "FT-SMDO power numerator m (odd, m < n)"),
    "n": ("1", "FT-SMDO power denominator n (odd)"),
    "eso_omega0": ("rad/s", "ESO bandwidth omega0 (varpi1 = 2 omega0, varpi2 = omega0^2, SPEC §5.2c)"),
    "smdo_lpf_tau": ("s", "ordinary SMDO low-pass time constant (0 = raw switching estimate)"),
    "alpha": ("1/s", "sliding surface gain alpha (s = alpha eps + eps_dot + beta sig^(q/p)(eps))"),
    "beta": ("1/s", "terminal term gain beta"),
    "kappa1": ("1", "reaching law gain kappa1 (atan term, P60)"),
    "kappa2": ("1", "reaching law gain kappa2 (|s| asinh term, P60)"),
    "kappa3": ("1/s", "reaching law linear gain kappa3 (> 1/2, SPEC §9 P8)"),
    "p": ("1", "terminal power denominator p (odd, q < p)"),
    "q": ("1", "terminal power numerator q (odd)"),
    "n1": ("1", "reaching law atan scale n1"),
    "n2": ("1", "reaching law asinh scale n2"),
    "lam": ("1", "tanh width lambda (sec 6.2 forms)"),
    "mu": ("1", "regularization width of the terminal term in eps units ('exact', SPEC §6.1)"),
    "performance": ("", "performance function: improved (t_f-settable, P39-P41) | exponential (P29)"),
    "rho0": ("1", "configured rho0 (SPEC §3); with auto_rho0 raised per channel to |e(t0)|/w0 (P1)"),
    "rho_inf": ("1", "final envelope rho_inf = rho(t_f) of channel {ch} (m or rad); must respect the P2 floor"),
    "sigma": ("1/s", "performance decay rate sigma"),
    "t_f": ("s", "prescribed convergence time t_f (improved function)"),
    "delta": ("1", "envelope asymmetry delta in [0, 1]; 1 = symmetric funnel (SPEC §9 P3)"),
    "w0": ("1", "auto-rho0 target |w(t0)| (SPEC §9 P1)"),
    "rearm_margin": ("1", "violation margin m of the envelope guard (SPEC §9 P4)"),
    "auto_rho0": ("", "raise rho0 per channel so that e(t0) is inside the envelope (SPEC §9 P1)"),
    "rearm": ("", "re-arm a channel whose error leaves the envelope (SPEC §9 P4)"),
    "Ud_dot_max": ("1", "sup|dUd/dt| of channel {ch} used for the rho_inf floor (SPEC §9 P2)"),
    "floor_ks": ("1", "safety factor k_s of the rho_inf floor (SPEC §9 P2)"),
    "floor_policy": ("", "rho_inf below the P2 floor for the step in use (SPEC §9 P2, §13.2): raise "
                     "(default: raised to the floor, rho0 with auto_rho0, one warning) | error "
                     "(doStep refused) | warn | off"),
    "eso_zero_init": ("", "ESO starts from x_hat = 0 (SPEC literal) instead of the first measurement"),
    "inverse_model": ("", "feedback-linearization inverse: full (exact inverse of the nominal model, "
                      "SPEC §1) | inertia (tau = M_nom J^-1 (U - Jdot nu) only; Coriolis, damping, "
                      "lift, restoring forces and current are left to the observer, SPEC §12.2)"),
}
_CMP_DOC = "comparison law gain (SPEC §6.2)"
#: FMU start values that differ from ControllerConfig's defaults: a host that chooses its own
#: step gets rho_inf raised to the floor instead of a refused doStep (SPEC §13.2)
FMU_START = {"floor_policy": "raise"}


def _kind(val):
    if isinstance(val, bool):
        return "Boolean"
    if isinstance(val, int):
        return "Integer"
    if isinstance(val, float):
        return "Real"
    if isinstance(val, str):
        return "String"
    return None


class PPController(PppauvSlave):
    """PP-IFTSMC / AFTSMC / FTSMC / NTSMC with FT-SMDO / SMDO / ESO (FMU-CONTRACT §2)."""

    description = ("Prescribed-performance fast terminal sliding-mode controller with finite-time "
                   "disturbance observer and exact feedback linearization (SPEC §1, §3-§9)")
    # no output changes without a doStep: doStep(t, h) computes them from the inputs at t and
    # holds them over the step (in initialization mode e_* follow the inputs: _initial_dependencies)
    feedthrough = False
    sampled = True
    choices = {FMU_NAME.get(k, k): v for k, v in CHOICES.items()}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for n, u in zip(STATE_IN, STATE_UNITS):
            self._real(n, "input", 0.0, f"measured {n} (connect from the plant output {n})", u)
        for c, u in zip(CH, ETA_UNITS):
            self._real(f"{c}_d", "input", 0.0, f"desired {c} (z1d)", u)
        for c, u in zip(CH, NU_UNITS):
            self._real(f"{c}_d_dot", "input", 0.0, f"desired d{c}/dt (z2d)", u)
        for c, u in zip(CH, ACC_UNITS):
            self._real(f"{c}_d_ddot", "input", 0.0, f"desired d2{c}/dt2 (z1d_ddot)", u)
        for n, u in zip(TAU, TAU_UNITS):
            self._real(n, "output", 0.0, f"generalized force {n[-1]} for the plant (after the inverse "
                       "and saturation, SPEC §1)", u)
        for c, u in zip(CH, ACC_UNITS):
            self._real(f"U_{c}", "output", 0.0, f"virtual control U_{c} (eta_ddot coordinates, SPEC §6)", u)
        for c, u in zip(CH, ACC_UNITS):
            self._real(f"Ud_hat_{c}", "output", 0.0, f"disturbance estimate Ud_hat_{c} (SPEC §5)", u)
        for c, u in zip(CH, ETA_UNITS):
            self._real(f"e_{c}", "output", 0.0, f"tracking error e_{c} = z1 - z1d (psi wrapped)", u)
        for c, u in zip(CH, ETA_UNITS):
            self._real(f"rho_{c}", "output", 0.0, f"performance envelope rho_{c} (SPEC §3)", u)
        for c in CH:
            self._real(f"eps_{c}", "output", 0.0, f"transformed error eps_{c} (SPEC §4)", "1")
        for c in CH:
            self._real(f"s_{c}", "output", 0.0, f"sliding variable s_{c} (SPEC §6)", "1")
        self._var("Integer", "violations", "output", 0, "strict envelope violations so far (w outside "
                  "(lo, hi)), all channels (SPEC §9 P4, §12.3; margin exits are counted apart)")
        self._var("Integer", "rearms", "output", 0, "envelope re-arms so far, all channels (SPEC §9 P4)")
        self._var("Integer", "margin_exits", "output", 0, "envelope margin-band exits so far with w "
                  "still inside (lo, hi), all channels (SPEC §12.3)")
        for c in CH:
            self._var("Integer", f"violations_{c}", "output", 0,
                      f"strict envelope violations of channel {c} so far (SPEC §12.3)")
        for c in CH:
            self._var("Integer", f"margin_exits_{c}", "output", 0,
                      f"margin-band exits of channel {c} so far, still inside (lo, hi) (SPEC §12.3)")
        for c in CH:
            self._var("Integer", f"rearms_{c}", "output", 0,
                      f"envelope re-arms of channel {c} so far (SPEC §9 P4)")
        # every ControllerConfig field as a parameter
        defaults = ControllerConfig()
        for f in fields(ControllerConfig):
            val = FMU_START.get(f.name, getattr(defaults, f.name))
            unit, desc = PARAM_DOC.get(f.name, ("1", _CMP_DOC))
            if isinstance(val, list):
                per = ETA_UNITS if f.name == "rho_inf" else ACC_UNITS
                for c, v, u in zip(CH, val, per):
                    self._real(f"{f.name}_{c}", "parameter", float(v), desc.format(ch=c),
                               u if f.name in ("rho_inf",) else f"{u}/s")
            elif val is None:
                continue   # optional fields (Ud_max) are not exposed
            else:
                kind = _kind(val)
                unit = unit or None
                fname = FMU_NAME.get(f.name, f.name)
                if kind == "Real":
                    self._real(fname, "parameter", val, desc, unit)
                else:
                    self._var(kind, fname, "parameter", val, desc)
        # nominal vehicle of the inverse (same equations as the plant, FMU-CONTRACT §5)
        for name, (val, unit, desc) in REMUS100.items():
            self._real(f"nom_{name}", "parameter", val, f"nominal model for the inverse: {desc}", unit)
        self._var("Boolean", "current_known", "parameter", False,
                  "the inverse knows the current (else it appears in Ud and the observer estimates it)")
        self._real("nom_current_speed", "parameter", 0.0, "current speed assumed by the inverse", "m/s")
        self._real("nom_current_direction", "parameter", 0.0, "current direction assumed by the inverse", "rad")
        for n, u in zip(TAU, TAU_UNITS):
            self._real(f"{n}_max", "parameter", 1.0e9, f"controller saturation |{n}| <= {n}_max; the "
                       "observer is fed the U that the saturated tau produces (SPEC §1)", u, vmin=0.0)
        self._real("theta_max", "parameter", THETA_MAX_DEFAULT,
                   "|theta| or |theta_d| >= theta_max is an error (SPEC §1)", "rad", vmin=0.0, vmax=1.5)
        self._core = None
        self._veh = None
        self._inertia = False
        self._validated_h = None

    # ------------------------------------------------------------------
    def config(self) -> ControllerConfig:
        return config_from_fmu(lambda name: getattr(self, name))

    def _build(self):
        cfg = self.config()
        try:
            core = ControllerCore(cfg)
        except ValueError as exc:
            raise ModelError(f"invalid parameter: {exc}") from None
        veh = Vehicle(VehicleParams(**{n: getattr(self, f"nom_{n}") for n in REMUS100}))
        return core, veh

    def _initialize(self):
        problems = validate_parameters(self.config())
        params = VehicleParams(**{n: getattr(self, f"nom_{n}") for n in REMUS100})
        problems += [f"nominal vehicle (nom_*): {p}" for p in params.problems()]
        if problems:
            raise ModelError("parameter validation failed (SPEC §9 P8): " + "; ".join(problems))
        self._core, self._veh = self._build()
        self._inertia = self._core.cfg.inverse_model == "inertia"
        self._validated_h = None
        # initial outputs: the tracking error; tau, U, ... stay 0 until the first doStep, so every
        # host (Jacobi ones included) starts from the same, host-independent values
        self._preview()

    def _initial_dependencies(self):
        """In initialization mode e_c follows the inputs c and c_d (_preview); every other output
        keeps its start value until the first doStep."""
        deps = {n: () for n in self._meta if self._meta[n]["causality"] == "output"}
        deps.update({f"e_{c}": (c, f"{c}_d") for c in CH})
        return deps

    def _preview(self):
        e, _ = tracking_errors(self._z1(), [0.0] * 5, self._z1d(), [0.0] * 5)
        self.__dict__.update(zip(OUT_E, e))

    def _z1(self):
        return [self.x, self.y, self.z, self.theta, self.psi]

    def _z1d(self):
        return [self.x_d, self.y_d, self.z_d, self.theta_d, self.psi_d]

    def _step(self, t, h):
        core = self._core
        if self._validated_h != h:
            with warnings.catch_warnings():     # logged below; never printed by the host
                warnings.simplefilter("ignore")
                problems = core.validate(h)
            if problems:
                raise ModelError("infeasible configuration for step h = %g s: %s"
                                 % (h, "; ".join(problems)))
            for w in core.validation_warnings:
                self.log(f"[{self.instance_name}] warning: {w}",
                         Fmi2Status.warning if self.floor_policy == "raise" else Fmi2Status.ok)
            self._validated_h = h
        tau, U, res, U_applied = self._control(t)
        self._core.advance(U_applied, h)
        self._publish_outputs(tau, U, res)
        if res.events:
            for ev in res.events:
                self.log(f"[{self.instance_name}] envelope event at t = {t:.6g} s: {ev}")

    def _control(self, t):
        """SPEC §7 steps 1-6 at time t from the current inputs: (tau, U, StepResult, U_applied)."""
        core = self._core
        d = self.__dict__
        x = _read_inputs(d)
        eta, nu, z1d, z2d, zdd = x[0:5], x[5:10], x[10:15], x[15:20], x[20:25]
        theta_max = d["theta_max"]
        if not abs(eta[3]) < theta_max:
            raise ModelError(f"|theta| = {abs(eta[3]):.6g} rad >= theta_max = {theta_max} (SPEC §1)")
        if not abs(z1d[3]) < theta_max:
            raise ModelError(f"|theta_d| = {abs(z1d[3]):.6g} rad >= theta_max = {theta_max}")
        z2 = j_apply(eta, nu)
        e, e_dot = tracking_errors(eta, z2, z1d, z2d)
        res = core.step(t, e, e_dot, zdd, z2)
        U = res.U
        x = sum(U)
        if x - x != 0.0:
            for v in U:
                if not math.isfinite(v):
                    raise ModelError(f"control law produced a non-finite U = {U} at t = {t}")
        cs, cd = (d["nom_current_speed"], d["nom_current_direction"]) if d["current_known"] \
            else (0.0, 0.0)
        veh = self._veh
        inertia = self._inertia
        tau = veh.inverse_inertia(eta, nu, U) if inertia else veh.inverse(eta, nu, U, cs, cd)
        sat = False
        for i, lim in enumerate(_read_limits(d)):
            if tau[i] > lim:
                tau[i], sat = lim, True
            elif tau[i] < -lim:
                tau[i], sat = -lim, True
        if sat:
            U_applied = (veh.applied_U_inertia(eta, nu, tau) if inertia
                         else veh.applied_U(eta, nu, tau, cs, cd))
        else:
            U_applied = U
        return tau, U, res, U_applied

    def _publish_outputs(self, tau, U, res):
        d = self.__dict__
        d.update(zip(OUT_ALL, tau + U + res.Ud_hat + res.e + res.rho + res.eps + res.s))
        if res.events:   # the counters change only together with an event (SPEC §9 P4)
            core = self._core
            d["violations"] = core.violations
            d["margin_exits"] = core.margin_exits
            d["rearms"] = core.rearms
            v, m, r = core.counts_per_channel()
            d.update(zip(OUT_VIOL, v))
            d.update(zip(OUT_MEXIT, m))
            d.update(zip(OUT_REARM, r))

    # ------------------------------------------------------------------ FMU state
    def _internal_state(self):
        return {"core": self._core.get_state() if self._core is not None else None,
                "rho_inf": self._core.rho_inf if self._core is not None else None,
                "validated_h": self._validated_h}

    def _restore_internal_state(self, st):
        if st["core"] is not None:
            if self._core is None:
                self._core, self._veh = self._build()
                self._inertia = self._core.cfg.inverse_model == "inertia"
            self._core.set_state(st["core"])
            if st.get("rho_inf") is not None:
                self._core.set_rho_inf(st["rho_inf"])
        self._validated_h = st["validated_h"]
