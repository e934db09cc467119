"""The 5-channel controller core (SPEC §7 steps 2–5 and 7), no vehicle model.

Usage per communication step (SPEC §7)::

    core = ControllerCore(ControllerConfig())
    problems = core.validate(h)                       # P8 + P2 floor; refuse to run if non-empty
    e, e_dot = tracking_errors(z1, z2, z1d, z2d)      # step 2 (ψ wrapped)
    res = core.step(t, e, e_dot, z1d_ddot, z2)        # steps 3–5: Ûd, envelope, law → res.U
    ...                                               # step 6: inverse, saturation → U_applied
    core.advance(U_applied, h)                        # step 7

Vectors are lists of 5 floats in the order x y z θ ψ.  Units: m, rad, s; U and Ûd in m/s², rad/s².
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field, fields

from .control_laws import (LAW_NAMES, PP_VARIANTS, AFTSMCGains, FTSMCGains, NTSMCGains, PPGains,
                           aftsmc, ftsmc, ntsmc, pp_iftsmc)
from .conversion import convert
from .envelope import FLOOR_RTOL, EnvelopeChannel, rho_inf_floor, validate_parameters
from .observers import OBSERVER_NAMES, make_observer
from .vehicle import INVERSE_MODELS

__all__ = ["ControllerConfig", "ControllerCore", "StepResult", "tracking_errors", "CHANNELS",
           "FMU_PARAMETER_NAMES", "config_from_fmu"]

from .interface import CHANNELS  # noqa: E402  (x y z theta psi, FMU-CONTRACT)

#: what validate(h) does with a configured rho_inf below the P2 floor for step h (SPEC §9 P2,
#: §13.2): raise it to the floor (one warning) | refuse | warn | skip the check
FLOOR_POLICIES = ("raise", "error", "warn", "off")
#: performance function kinds (SPEC §3)
PERFORMANCE_KINDS = ("improved", "exponential")
#: ControllerConfig field -> its allowed values (the String parameters with a fixed set)
CHOICES = {"law": LAW_NAMES, "pp_variant": PP_VARIANTS, "observer": OBSERVER_NAMES,
           "performance": PERFORMANCE_KINDS, "floor_policy": FLOOR_POLICIES,
           "inverse_model": INVERSE_MODELS}


def _five(v) -> list[float]:
    if isinstance(v, (int, float)):
        return [float(v)] * 5
    v = [float(x) for x in v]
    if len(v) != 5:
        raise ValueError(f"expected a scalar or 5 per-channel values, got {len(v)}")
    return v


@dataclass
class ControllerConfig:
    """Every gain of SPEC §5, §6 and §9; defaults = the SPEC's recommended configuration [D].

    Law and variant
        law: 'pp_iftsmc' | 'aftsmc' | 'ftsmc' | 'ntsmc' (SPEC §6);  pp_variant: 'exact' | 'paper62';
        compensate: use −Ûd in the law (False = observer runs, but its estimate is not used).
    Observer (SPEC §5)
        observer: 'ftsmdo_implicit' | 'ftsmdo_explicit' | 'smdo' | 'eso' | 'none';
        gamma_o [m/s²], a1 [1/s], a2, m, n (odd, m < n);  eso_omega0 [rad/s];  eso_zero_init
        (True: literal x_0 = 0 of SPEC §5.2c; default False: x̂2_0 = z2_0);
        smdo_lpf_tau [s] (0 = raw switching estimate).
    PP-IFTSMC (SPEC §6, §6.1)
        alpha, beta, kappa1, kappa2, kappa3, p, q (odd, q < p), n1, n2, lam (tanh width), mu
        (regularization width of ς in ε units).
    Envelope (SPEC §3, §9)
        performance: 'improved' | 'exponential';  rho0 (ρ0_cfg, scalar or 5);  rho_inf (5 values);
        sigma [1/s];  t_f [s];  delta ∈ [0, 1];  w0 (auto-ρ0 target);  rearm_margin (m of P4);
        auto_rho0 (P1);  rearm (P4).
    ρ∞ floor (SPEC §9 P2)
        Ud_dot_max: sup|U̇d| per channel;  Ud_max: sup|Ud| per channel or None (used for the residual
        model of the observers);  floor_ks (k_s = 2);  floor_policy: 'raise' | 'error' | 'warn' | 'off' (:data:`FLOOR_POLICIES`;
        'raise': ρ∞ below the floor for the step in use is raised to it, SPEC §13.2).
    Comparison laws (SPEC §6.2)
        aftsmc_*, ftsmc_*, ntsmc_* as in the SPEC table.
    Inverse (SPEC §1, §12.2; used by the controller FMU and run_auv_loop, not by the core)
        inverse_model: 'full' (exact inverse of the nominal model, default) | 'inertia'
        (tau = M_nom J⁻¹(U − J̇ν) only; the rest of the dynamics is left to the observer).
    The law gains' defaults are those of control_laws' gain classes (one table).
    """

    # law
    law: str = "pp_iftsmc"
    pp_variant: str = "exact"
    compensate: bool = True
    # observer
    observer: str = "ftsmdo_implicit"
    gamma_o: float = 3.2
    a1: float = 15.0
    a2: float = 0.1
    m: int = 3
    n: int = 5
    eso_omega0: float = 5.0
    eso_zero_init: bool = False
    smdo_lpf_tau: float = 0.0
    # PP-IFTSMC
    alpha: float = PPGains.alpha
    beta: float = PPGains.beta
    kappa1: float = PPGains.kappa1
    kappa2: float = PPGains.kappa2
    kappa3: float = PPGains.kappa3
    p: int = PPGains.p
    q: int = PPGains.q
    n1: float = PPGains.n1
    n2: float = PPGains.n2
    lam: float = PPGains.lam
    mu: float = PPGains.mu
    # envelope
    performance: str = "improved"
    rho0: float = 0.15
    rho_inf: list = field(default_factory=lambda: [0.0224, 0.0041, 0.0031, 0.0025, 0.0051])
    sigma: float = 0.1
    t_f: float = 80.0
    delta: float = 1.0
    w0: float = 0.5
    rearm_margin: float = 0.02
    auto_rho0: bool = True
    rearm: bool = True
    # floor (P2)
    Ud_dot_max: list = field(default_factory=lambda: [0.57, 0.105, 0.078, 0.064, 0.13])
    Ud_max: list | None = None
    floor_ks: float = 2.0
    floor_policy: str = "error"
    # comparison laws (SPEC §6.2)
    aftsmc_alpha: float = AFTSMCGains.alpha
    aftsmc_beta: float = AFTSMCGains.beta
    aftsmc_k1: float = AFTSMCGains.k1
    aftsmc_k2: float = AFTSMCGains.k2
    aftsmc_p: int = AFTSMCGains.p
    aftsmc_q: int = AFTSMCGains.q
    aftsmc_lam: float = AFTSMCGains.lam
    ftsmc_alpha: float = FTSMCGains.alpha
    ftsmc_beta: float = FTSMCGains.beta
    ftsmc_phi: float = FTSMCGains.phi
    ftsmc_gamma: float = FTSMCGains.gamma_F
    ftsmc_p: int = FTSMCGains.p
    ftsmc_q: int = FTSMCGains.q
    ftsmc_m: int = FTSMCGains.m
    ftsmc_n: int = FTSMCGains.n
    ftsmc_mu: float = FTSMCGains.mu
    ntsmc_beta: float = NTSMCGains.beta
    ntsmc_phi: float = NTSMCGains.phi
    ntsmc_p: int = NTSMCGains.p
    ntsmc_q: int = NTSMCGains.q
    ntsmc_lam: float = NTSMCGains.lam
    # inverse (SPEC §12.2)
    inverse_model: str = "full"

    @classmethod
    def from_dict(cls, d: dict) -> "ControllerConfig":
        """Build from a dict; unknown keys raise TypeError naming them."""
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise TypeError(f"ControllerConfig: unknown parameter(s) {sorted(unknown)}")
        return cls(**d)

    def pp_gains(self) -> PPGains:
        """The PP-IFTSMC gains (SPEC §6.1)."""
        return PPGains(self.alpha, self.beta, self.kappa1, self.kappa2, self.kappa3, self.p, self.q,
                       self.n1, self.n2, self.lam, self.mu)

    def aftsmc_gains(self) -> AFTSMCGains:
        """The AFTSMC gains (SPEC §6.2)."""
        return AFTSMCGains(self.aftsmc_alpha, self.aftsmc_beta, self.aftsmc_k1, self.aftsmc_k2,
                           self.aftsmc_p, self.aftsmc_q, self.aftsmc_lam)

    def ftsmc_gains(self) -> FTSMCGains:
        """The FTSMC gains (SPEC §6.2)."""
        return FTSMCGains(self.ftsmc_alpha, self.ftsmc_beta, self.ftsmc_phi, self.ftsmc_gamma,
                          self.ftsmc_p, self.ftsmc_q, self.ftsmc_m, self.ftsmc_n, self.ftsmc_mu)

    def ntsmc_gains(self) -> NTSMCGains:
        """The NTSMC gains (SPEC §6.2)."""
        return NTSMCGains(self.ntsmc_beta, self.ntsmc_phi, self.ntsmc_p, self.ntsmc_q, self.ntsmc_lam)

    def observer_gains(self) -> dict:
        """Keyword gains for :func:`observers.make_observer`."""
        return dict(a1=self.a1, a2=self.a2, m=self.m, n=self.n, gamma_o=self.gamma_o,
                    lpf_tau=self.smdo_lpf_tau, omega0=self.eso_omega0, zero_init=self.eso_zero_init)


def tracking_errors(z1, z2, z1d, z2d) -> tuple[list[float], list[float]]:
    """``e = z1 − z1d`` with the ψ error wrapped to (−π, π], ``ė = z2 − z2d`` (SPEC §2, §7 step 2)."""
    e = [z1[i] - z1d[i] for i in range(5)]
    d = z1[4] - z1d[4]
    e[4] = math.atan2(math.sin(d), math.cos(d))
    e_dot = [z2[i] - z2d[i] for i in range(5)]
    return e, e_dot


@dataclass
class StepResult:
    """Outputs of :meth:`ControllerCore.step` (lists of 5; events = list of EnvelopeEvent).

    U: virtual control [unit/s²];  Ud_hat: observer estimate;  rho: envelope;  eps: transformed error
    (= e for the comparison laws);  s: sliding variable;  e: tracking error;  events: new events.
    """

    U: list
    Ud_hat: list
    rho: list
    eps: list
    s: list
    e: list
    events: list


class ControllerCore:
    """Five scalar channels of observer + envelope + law (SPEC §7 steps 3–5, 7).

    Counters ``violations`` (strict exits), ``margin_exits`` and ``rearms`` are totals over the
    channels (SPEC §9 P4, §12.3); ``*_per_channel`` give them per channel (x y z θ ψ).
    ``get_state()``/``set_state()`` restore the core exactly (observer + envelope states).
    ``events`` keeps the first MAX_EVENTS envelope events (the counters keep counting).
    """

    MAX_EVENTS = 10000

    def __init__(self, cfg: ControllerConfig | None = None):
        cfg = ControllerConfig() if cfg is None else cfg
        if cfg.law not in LAW_NAMES:
            raise ValueError(f"law = {cfg.law!r} is not one of {LAW_NAMES} (SPEC §6)")
        if cfg.pp_variant not in PP_VARIANTS:
            raise ValueError(f"pp_variant = {cfg.pp_variant!r} is not one of {PP_VARIANTS} (SPEC §6.1)")
        if cfg.observer not in OBSERVER_NAMES:
            raise ValueError(f"observer = {cfg.observer!r} is not one of {OBSERVER_NAMES} (SPEC §5.2)")
        if cfg.inverse_model not in INVERSE_MODELS:
            raise ValueError(f"inverse_model = {cfg.inverse_model!r} is not one of "
                             f"{INVERSE_MODELS} (SPEC §12.2)")
        if cfg.floor_policy not in FLOOR_POLICIES:
            raise ValueError(f"floor_policy = {cfg.floor_policy!r} is not one of 'raise', 'error', "
                             "'warn', 'off'")
        self.cfg = cfg
        self._rho0 = _five(cfg.rho0)
        self._rho_inf = _five(cfg.rho_inf)
        self.observers = [make_observer(cfg.observer, **cfg.observer_gains()) for _ in range(5)]
        self.envelopes = [
            EnvelopeChannel(rho0=self._rho0[i], rho_inf=self._rho_inf[i], sigma=cfg.sigma, t_f=cfg.t_f,
                            kind=cfg.performance, delta=cfg.delta, w0=cfg.w0,
                            margin=cfg.rearm_margin, auto_rho0=cfg.auto_rho0, rearm=cfg.rearm,
                            channel=i)
            for i in range(5)
        ]
        if cfg.performance not in PERFORMANCE_KINDS:    # make_performance's message, at once
            raise ValueError(f"performance kind = {cfg.performance!r} is not one of 'improved', "
                             "'exponential' (SPEC §3)")
        self.law = cfg.law
        self.variant = cfg.pp_variant
        self.compensate = bool(cfg.compensate)
        self.gains = {
            "pp_iftsmc": cfg.pp_gains(), "aftsmc": cfg.aftsmc_gains(),
            "ftsmc": cfg.ftsmc_gains(), "ntsmc": cfg.ntsmc_gains(),
        }[cfg.law]
        self._cmp = {"aftsmc": aftsmc, "ftsmc": ftsmc, "ntsmc": ntsmc}.get(cfg.law)
        # the fused per-channel form of convert + pp_iftsmc 'exact' (see step)
        self._fast = None
        if self._cmp is None and self.variant == "exact":
            g = self.gains
            a = g.q / g.p
            self._fast = (g.alpha, g.beta, a, g.mu, (2.0 - a) * g.mu ** (a - 1.0),
                          (a - 1.0) * g.mu ** (a - 2.0), a - 1.0, g.kappa1, g.kappa2, g.kappa3,
                          g.n1, g.n2)
        self.validation_warnings: list[str] = []
        self.events: list = []          # events so far, at most MAX_EVENTS (not part of the state)

    # -- validation --------------------------------------------------------------------------
    def floor(self, h: float) -> list[float]:
        """P2 ρ∞ floor per channel for step h (SPEC §9 P2) for the configured observer and δ."""
        c = self.cfg
        return rho_inf_floor(h, c.Ud_dot_max, c.delta, c, k_s=c.floor_ks, observer=c.observer,
                             Ud_max=c.Ud_max, obs_gains=c)

    def validate(self, h: float, solver_abs_err: float | None = None) -> list[str]:
        """P8 parameter problems plus the P2 ρ∞ floor for step h [s] (SPEC §9 P2, P8).

        Floor shortfalls (checked only for law 'pp_iftsmc', relative tolerance 2 % for the SPEC's
        rounded defaults) are problems with floor_policy 'error', go to ``validation_warnings``
        (and a RuntimeWarning) with 'warn', and are skipped with 'off'.  ``solver_abs_err``: the
        plant solver's absolute position/angle error; requires ρ∞ ≥ 100× it (P2).
        """
        c = self.cfg
        probs = validate_parameters(c)
        if not (h > 0.0):
            probs.append(f"h = {h!r} violates 'h > 0' (SPEC §5.2, §7)")
            return probs
        if c.observer == "ftsmdo_explicit" and c.a1 * h >= 2.0:
            probs.append(f"a1*h = {c.a1 * h!r} violates 'a1*h < 2' (explicit FT-SMDO stability, "
                         "SPEC §5.2a)")
        self.validation_warnings = []
        if c.law == "pp_iftsmc" and c.floor_policy != "off" and not probs:
            fl = self.floor(h)
            msgs = []
            for i, (ri, fi) in enumerate(zip(self._rho_inf, fl)):
                if ri < fi * (1.0 - FLOOR_RTOL):
                    msgs.append(
                        f"rho_inf[{i}] ({CHANNELS[i]}) = {ri!r} violates 'rho_inf >= k_s*|Ud_tilde|/"
                        f"Phi*(delta)' = {fi:.4g} for h = {h:g} s, observer {c.observer!r}, "
                        f"delta = {c.delta:g} (SPEC §9 P2)")
                if solver_abs_err is not None and ri < 100.0 * solver_abs_err:
                    msgs.append(f"rho_inf[{i}] ({CHANNELS[i]}) = {ri!r} violates 'rho_inf >= 100 x "
                                f"solver absolute error' = {100.0 * solver_abs_err:g} (SPEC §9 P2)")
            if c.floor_policy == "raise":
                msgs = self._raise_to_floor(h, fl, solver_abs_err, probs)
            elif c.floor_policy == "error":
                probs.extend(msgs)
                msgs = []
            self.validation_warnings = msgs
            for msg in msgs:
                warnings.warn(msg, RuntimeWarning, stacklevel=2)
        return probs

    def _raise_to_floor(self, h, fl, solver_abs_err, probs) -> list[str]:
        """floor_policy 'raise' (SPEC §13.2): every channel whose rho_inf lies below the floor
        ``fl`` for step h (or below 100x the solver error) gets rho_inf = that bound; with
        auto_rho0, rho0 follows (at least 2 rho_inf, P1). Returns the one warning naming the
        channels, the step and the new values ([] when nothing was raised); a raise that would
        reach a fixed rho0 (auto_rho0 off) is a problem appended to ``probs`` instead."""
        c = self.cfg
        raised = []
        for i, (ri, fi) in enumerate(zip(self._rho_inf, fl)):
            need = fi
            if solver_abs_err is not None:
                need = max(need, 100.0 * solver_abs_err)
            if not ri < need * (1.0 - FLOOR_RTOL):
                continue
            if not c.auto_rho0 and not self._rho0[i] > need:
                probs.append(f"rho_inf[{i}] ({CHANNELS[i]}) = {ri!r} raised to the P2 floor "
                             f"{need:.4g} for h = {h:g} s would reach rho0 = {self._rho0[i]!r} "
                             "(auto_rho0 off; SPEC §9 P2, §13.2)")
                continue
            raised.append((i, ri, need))
        if probs or not raised:
            return []
        for i, _, need in raised:
            self._rho_inf[i] = need
            self.envelopes[i].raise_rho_inf(need)
        return [f"floor_policy 'raise': rho_inf below the P2 floor for h = {h:g} s (observer "
                f"{c.observer!r}, delta = {c.delta:g}, k_s = {c.floor_ks:g}) raised to it: "
                + ", ".join(f"rho_inf_{CHANNELS[i]} {ri:.4g} -> {need:.4g}" for i, ri, need in raised)
                + (" (rho0 follows: auto_rho0)" if c.auto_rho0 else "") + " (SPEC §13.2)"]

    @property
    def rho_inf(self) -> list[float]:
        """The rho_inf in use per channel (the configured ones unless floor_policy 'raise' raised
        them)."""
        return list(self._rho_inf)

    def set_rho_inf(self, values) -> None:
        """Restore :attr:`rho_inf` (part of an FMU state with floor_policy 'raise')."""
        for i, v in enumerate(values):
            v = float(v)
            if v != self._rho_inf[i]:
                self._rho_inf[i] = v
                self.envelopes[i].raise_rho_inf(v)

    # -- counters ----------------------------------------------------------------------------
    @property
    def violations(self) -> int:
        """Total strict envelope violations (w ∉ (lo, hi)) over all channels (SPEC §12.3)."""
        return int(sum(env.violations for env in self.envelopes))

    @property
    def margin_exits(self) -> int:
        """Total margin-band exits still inside (lo, hi) over all channels (SPEC §12.3)."""
        return int(sum(env.margin_exits for env in self.envelopes))

    @property
    def rearms(self) -> int:
        """Total re-arms over all channels (SPEC §9 P4)."""
        return int(sum(env.rearms for env in self.envelopes))

    def counts_per_channel(self) -> tuple[list[int], list[int], list[int]]:
        """(violations, margin_exits, rearms), each a list of 5 ints (SPEC §12.3)."""
        envs = self.envelopes
        return ([int(env.violations) for env in envs], [int(env.margin_exits) for env in envs],
                [int(env.rearms) for env in envs])

    # -- execution ---------------------------------------------------------------------------
    def step(self, t: float, e, e_dot, z1d_ddot, z2) -> StepResult:
        """SPEC §7 steps 3–5 at time t [s].

        ``e``, ``e_dot`` from :func:`tracking_errors`; ``z1d_ddot`` desired acceleration; ``z2`` = η̇
        measured (observer input).  Returns a :class:`StepResult`.

        For PP-IFTSMC 'exact' (the default) this evaluates :func:`conversion.convert` and
        :func:`control_laws.pp_iftsmc` fused per channel -- only the quantities the law uses,
        the same expressions in the same order, so the results are bit-identical to
        :meth:`step_reference` (tests/test_fast_paths.py); every other law takes that path.
        """
        fast = self._fast
        if fast is None:
            return self.step_reference(t, e, e_dot, z1d_ddot, z2)
        (alpha, beta, a, mu, l1, l2, am1, k1, k2, k3, n1, n2) = fast
        U = [0.0] * 5
        Ud = [0.0] * 5
        rho = [0.0] * 5
        eps = [0.0] * 5
        s = [0.0] * 5
        new_events: list = []
        compensate = self.compensate
        observers = self.observers
        envelopes = self.envelopes
        log1p, atan, asinh = math.log1p, math.atan, math.asinh
        for i in range(5):
            ud = observers[i].estimate(z2[i])
            Ud[i] = ud
            udc = ud if compensate else 0.0
            ei = float(e[i])
            edi = float(e_dot[i])
            r, rd, rdd, delta, pos, _, ec, evs = envelopes[i].update_tuple(t, ei)
            if evs:
                new_events.extend(evs)
            # conversion.convert(ec, edi, r, rd, rdd, delta, pos): what the law needs
            if not (r > 0.0):
                raise ValueError(f"error conversion: rho = {r!r} must be > 0 (SPEC §3, §4)")
            w = ec / r
            if pos:
                A, B, AmB = w + delta, 1.0 - w, 2.0 * w + (delta - 1.0)
            else:
                A, B, AmB = w + 1.0, delta - w, 2.0 * w + (1.0 - delta)
            if not (A > 0.0 and B > 0.0):
                convert(ec, edi, r, rd, rdd, delta, pos)   # raises the ValueError
            ep = 0.5 * log1p(AmB / B)
            w_dot = (edi - w * rd) / r
            AB = A * B
            eps_dot = (1.0 + delta) / (2.0 * AB) * w_dot
            # control_laws.pp_iftsmc(..., 'exact') with sigfun.sig_reg and control_laws.kappa
            ax = abs(ep)
            if ax >= mu:
                if ep > 0.0:
                    vs = ep ** a
                elif ep < 0.0:
                    vs = -((-ep) ** a)
                else:
                    vs = 0.0 if ep == 0.0 else math.nan
                dvs = a * ax ** am1
            else:
                vs, dvs = l1 * ep + l2 * ep * ax, l1 + 2.0 * l2 * ax
            si = alpha * ep + eps_dot + beta * vs
            k = k1 * atan(n1 * si) + k2 * abs(si) * asinh(n2 * si) + k3 * si
            U[i] = (z1d_ddot[i] - udc
                    - (alpha + beta * dvs) * r * w_dot
                    - (2.0 * r * AB / (1.0 + delta)) * k
                    - r * (A - B) / AB * w_dot * w_dot
                    + 2.0 * rd * w_dot + rdd * w)
            s[i] = si
            rho[i] = r
            eps[i] = ep
        if new_events and len(self.events) < self.MAX_EVENTS:
            self.events.extend(new_events[:self.MAX_EVENTS - len(self.events)])
        return StepResult(U, Ud, rho, eps, s, [float(x) for x in e], new_events)

    def step_reference(self, t: float, e, e_dot, z1d_ddot, z2) -> StepResult:
        """:meth:`step` composed of the public functions (envelope update, convert, the law):
        the readable form, and the path of every law but PP-IFTSMC 'exact'."""
        U = [0.0] * 5
        Ud = [0.0] * 5
        rho = [0.0] * 5
        eps = [0.0] * 5
        s = [0.0] * 5
        new_events: list = []
        gains = self.gains
        for i in range(5):
            ud = self.observers[i].estimate(z2[i])
            Ud[i] = ud
            udc = ud if self.compensate else 0.0
            env = self.envelopes[i]
            ei = float(e[i])
            edi = float(e_dot[i])
            if self._cmp is None:
                smp = env.update(t, ei)
                if smp.events:
                    new_events.extend(smp.events)
                r, rd, rdd = smp.rho, smp.rho_dot, smp.rho_ddot
                conv = convert(smp.e_c, edi, r, rd, rdd, smp.delta, smp.pos)
                U[i], s[i] = pp_iftsmc(conv, r, rd, rdd, smp.delta, z1d_ddot[i], udc, gains,
                                       self.variant)
                rho[i] = r
                eps[i] = conv.eps
            else:
                env.arm_for_display(t, ei)
                rho[i] = env.rho_at(t)[0]
                U[i], s[i] = self._cmp(ei, edi, z1d_ddot[i], udc, gains)
                eps[i] = ei
        if new_events and len(self.events) < self.MAX_EVENTS:
            self.events.extend(new_events[:self.MAX_EVENTS - len(self.events)])
        return StepResult(U, Ud, rho, eps, s, [float(x) for x in e], new_events)

    def advance(self, U_applied, h: float) -> None:
        """SPEC §7 step 7: give every observer the applied U (after saturation) over step h [s]."""
        for i in range(5):
            self.observers[i].advance(U_applied[i], h)

    def reset(self) -> None:
        """Back to the freshly constructed state."""
        for o in self.observers:
            o.reset()
        for env in self.envelopes:
            env.reset()
        self.events = []

    # -- state -------------------------------------------------------------------------------
    def get_state(self) -> list[float]:
        """Flat list: the 5 observer states, then the 5 envelope states (exact restore)."""
        out: list[float] = []
        for o in self.observers:
            out.extend(o.get_state())
        for env in self.envelopes:
            out.extend(env.get_state())
        return out

    @property
    def state_size(self) -> int:
        """Length of get_state()."""
        return sum(o.state_size for o in self.observers) + 5 * EnvelopeChannel.state_size

    def set_state(self, state) -> None:
        """Restore a get_state() list exactly."""
        state = list(state)
        if len(state) != self.state_size:
            raise ValueError(f"ControllerCore.set_state: expected {self.state_size} values, "
                             f"got {len(state)}")
        k = 0
        for o in self.observers:
            n = o.state_size
            o.set_state(state[k:k + n])
            k += n
        for env in self.envelopes:
            n = EnvelopeChannel.state_size
            env.set_state(state[k:k + n])
            k += n


#: ControllerConfig fields whose PPController FMU parameter has another name (the FMU's state
#: input ``q`` would clash with the terminal power ``q``). List fields become ``<name>_<channel>``.
FMU_PARAMETER_NAMES = {"p": "pp_p", "q": "pp_q", "m": "obs_m", "n": "obs_n"}


def config_from_fmu(get) -> ControllerConfig:
    """Build a ControllerConfig from PPController FMU parameter values.

    ``get(name)`` returns the FMU parameter's value (or None: the field keeps its default).
    Used by the FMU itself and by the orchestrator's setup-phase feasibility checks.
    """
    kw = {}
    defaults = ControllerConfig()
    for f in fields(ControllerConfig):
        default = getattr(defaults, f.name)
        if isinstance(default, list):
            vals = [get(f"{f.name}_{c}") for c in CHANNELS]
            if all(v is not None for v in vals):
                kw[f.name] = [float(v) for v in vals]
        elif default is None:
            continue
        else:
            v = get(FMU_PARAMETER_NAMES.get(f.name, f.name))
            if v is not None:
                kw[f.name] = type(default)(v)
    return ControllerConfig(**kw)
