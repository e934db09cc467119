"""Prescribed-performance envelope management and parameter validation (SPEC §9, P1–P8).

* :func:`phi_star` — Φ*(δ) of SPEC §9 finding 3 (bounded-equilibrium margin of the exact law).
* :func:`observer_residual`, :func:`rho_inf_floor` — the ρ∞ floor of P2.
* :class:`EnvelopeChannel` — per-channel auto ρ0 (P1), δ = 0 fallback (P3), violation check with
  margin, event record and re-arm (P4), and the |ε| ≤ 5 last-resort clamp.  Counters (SPEC §12.3):
  ``violations`` = strict exits (w ∉ (lo, hi)), ``margin_exits`` = exits from the margin band while
  still inside (lo, hi), ``rearms``.
* :func:`validate_parameters` — P8 checks, one message per problem.

Units: e, ρ in m (x, y, z) or rad (θ, ψ); t in s; Ũd in unit/s².
"""

from __future__ import annotations

import functools
import math
import warnings
from typing import NamedTuple

from .conversion import G, domain
from .control_laws import kappa
from .performance import C_MIN, make_performance
from .sigfun import sig

__all__ = [
    "phi_star", "observer_residual", "rho_inf_floor", "EnvelopeChannel", "EnvelopeEvent",
    "EnvelopeSample", "validate_parameters", "EPS_CLAMP", "FLOOR_RTOL",
]

#: Last-resort clamp of the transformed error, |ε| ≤ EPS_CLAMP (SPEC §9 P4).
EPS_CLAMP = 5.0
#: Relative tolerance of the P2 floor check (the SPEC's default floors are rounded to 2 digits).
FLOOR_RTOL = 0.02

_PP_DEFAULTS = dict(alpha=0.5, beta=0.05, q=3, p=5, kappa1=0.12, kappa2=0.3, kappa3=1.0,
                    n1=0.1, n2=0.1)


def _get(obj, name, default=None):
    if obj is None:
        return default
    if isinstance(obj, dict):
        return obj.get(name, default)
    return getattr(obj, name, default)


def _per_channel(v, n=5) -> list[float]:
    if isinstance(v, (int, float)):
        return [float(v)] * n
    v = [float(x) for x in v]
    if len(v) != n:
        raise ValueError(f"expected a scalar or {n} per-channel values, got {len(v)}")
    return v


def _phi_star_obj(eps, delta, alpha, beta, a, k1, k2, k3, n1, n2):
    c = math.cosh(eps)
    return kappa(alpha * eps + beta * sig(eps, a), k1, k2, k3, n1, n2) * (1.0 + delta) / (2.0 * c * c)


def phi_star(delta: float = 1.0, alpha: float = 0.5, beta: float = 0.05, q: int = 3, p: int = 5,
             kappa1: float = 0.12, kappa2: float = 0.3, kappa3: float = 1.0,
             n1: float = 0.1, n2: float = 0.1) -> float:
    """Φ*(δ) = max_ε κ(αε + β sig^{q/p}(ε))·(1+δ)/(2cosh²ε) (SPEC §9 finding 3), dimensionless·1/s.

    A bounded equilibrium against a slowly varying residual Ũd exists only if |Ũd|/ρ ≤ Φ*.
    Paper gains: Φ*(0) = 0.1275, Φ*(1) = 0.2549.  Computed numerically (grid + golden section,
    ~2000 evaluations); the result is memoized per argument tuple (``functools.lru_cache``,
    typed: 1 and 1.0 are computed apart), so it is the same float as an uncached call.
    """
    args = (delta, alpha, beta, q, p, kappa1, kappa2, kappa3, n1, n2)
    try:
        hash(args)
    except TypeError:       # e.g. a gain given as a list: no memo (the computation says why)
        return _phi_star(*args)
    return _phi_star_memo(*args)


def _phi_star(delta, alpha, beta, q, p, kappa1, kappa2, kappa3, n1, n2) -> float:
    """Φ*(δ) of :func:`phi_star`, computed."""
    a = q / p
    args = (delta, alpha, beta, a, kappa1, kappa2, kappa3, n1, n2)
    f = lambda x: _phi_star_obj(x, *args)  # noqa: E731
    # the objective is odd in ε; it decays like e^{-2ε}·poly(ε), so [0, 20] is ample
    n = 2000
    xs = [20.0 * i / n for i in range(n + 1)]
    vals = [f(x) for x in xs]
    i = max(range(n + 1), key=vals.__getitem__)
    lo = xs[max(i - 1, 0)]
    hi = xs[min(i + 1, n)]
    g = (math.sqrt(5.0) - 1.0) / 2.0
    x1 = hi - g * (hi - lo)
    x2 = lo + g * (hi - lo)
    f1, f2 = f(x1), f(x2)
    for _ in range(200):
        if hi - lo < 1e-13:
            break
        if f1 < f2:
            lo, x1, f1 = x1, x2, f2
            x2 = lo + g * (hi - lo)
            f2 = f(x2)
        else:
            hi, x2, f2 = x2, x1, f1
            x1 = hi - g * (hi - lo)
            f1 = f(x1)
    return max(f1, f2, vals[i])


_phi_star_memo = functools.lru_cache(maxsize=64, typed=True)(_phi_star)


def observer_residual(observer: str, h: float, Ud_dot_max, Ud_max=None, gains=None) -> list[float]:
    """Heuristic slowly varying observer residual |Ũd_i| per channel (SPEC §9 P2, §5, §11).

    * 'ftsmdo_implicit' / 'ftsmdo_explicit' with γ_o ≥ sup|Ud| (or sup|Ud| unknown): ½h·sup|U̇d|
      (one-step averaging, SPEC §5.2b); if γ_o < sup|Ud|: sup|U̇d|/a1 + ½h·sup|U̇d| (§5.1).
    * 'eso': 2 sup|U̇d|/ω0 (steady error to a ramp, double pole at −ω0).
    * 'smdo': with LPF τ > 0: (τ + ½h)·sup|U̇d|; raw: 2γ_o (the switching amplitude).
    * 'none': sup|Ud| (infinite if unknown).

    ``Ud_dot_max``, ``Ud_max``: scalar or 5 values [unit/s³, unit/s²]; ``gains``: any object/dict with
    gamma_o, a1, eso_omega0 (or omega0), smdo_lpf_tau (or lpf_tau).  Returns 5 values [unit/s²].
    """
    Ud_dot_max = _per_channel(Ud_dot_max)
    Ud_max_l = _per_channel(Ud_max) if Ud_max is not None else None
    gamma_o = float(_get(gains, "gamma_o", 3.2))
    a1 = float(_get(gains, "a1", 15.0))
    if observer in ("ftsmdo_implicit", "ftsmdo_explicit"):
        out = []
        for i, d in enumerate(Ud_dot_max):
            r = 0.5 * h * d
            if Ud_max_l is not None and gamma_o < Ud_max_l[i]:
                r += d / a1
            out.append(r)
        return out
    if observer == "eso":
        w0 = float(_get(gains, "eso_omega0", _get(gains, "omega0", 5.0)))
        return [2.0 * d / w0 for d in Ud_dot_max]
    if observer == "smdo":
        tau = float(_get(gains, "smdo_lpf_tau", _get(gains, "lpf_tau", 0.0)))
        if tau > 0.0:
            return [(tau + 0.5 * h) * d for d in Ud_dot_max]
        return [2.0 * gamma_o] * 5
    if observer == "none":
        return list(Ud_max_l) if Ud_max_l is not None else [math.inf] * 5
    raise ValueError(f"observer = {observer!r} is unknown (SPEC §5.2)")


def rho_inf_floor(h: float, Ud_dot_max, delta: float = 1.0, gains=None, k_s: float = 2.0,
                  observer: str = "ftsmdo_implicit", Ud_max=None, obs_gains=None) -> list[float]:
    """ρ∞ floor per channel, ``ρ∞_i ≥ k_s |Ũd_i| / Φ*(δ, gains)`` (SPEC §9 P2).

    ``h`` [s] sampling step; ``Ud_dot_max`` sup|U̇d_i| (scalar or 5); ``gains``: PP gains object/dict
    (alpha, beta, q, p, kappa1..3, n1, n2; paper values if None); ``observer``/``obs_gains``/``Ud_max``
    select the residual model of :func:`observer_residual` (default implicit FT-SMDO: |Ũd| ≈ ½h·sup|U̇d|).
    At h = 0.01, δ = 1 and sup|U̇d| = [0.57, 0.105, 0.078, 0.064, 0.13]: [.0224 .0041 .0031 .0025 .0051].
    """
    ps = phi_star(delta, **{k: _get(gains, k, v) for k, v in _PP_DEFAULTS.items()})
    res = observer_residual(observer, h, Ud_dot_max, Ud_max,
                            obs_gains if obs_gains is not None else gains)
    return [k_s * r / ps for r in res]


class EnvelopeEvent(NamedTuple):
    """One envelope event (SPEC §9 P3, P4).

    kind: 'violation' (strict: w left the open domain (lo, hi) itself, SPEC §12.3),
    'margin_exit' (w left the margin band but is still inside (lo, hi), SPEC §12.3),
    'delta_fallback' (P3), 'infeasible' (|e(t0)| ≥ ρ0 with auto ρ0 disabled, or still outside after
    a re-arm).  ``strict`` is True for 'violation' and 'infeasible'.  ``rearmed`` tells whether the channel was re-armed; ``rho0`` is the (new) ρ0.
    """

    kind: str
    channel: int
    t: float
    w: float
    strict: bool
    rearmed: bool
    rho0: float


class EnvelopeSample(NamedTuple):
    """Output of :meth:`EnvelopeChannel.update`: ρ, ρ̇, ρ̈ [unit, unit/s, unit/s²], the effective δ
    and sign case, ``w`` = e/ρ (unclamped), ``e_c`` = the error to feed the conversion (clamped so
    that |ε| ≤ 5), and the events of this step."""

    rho: float
    rho_dot: float
    rho_ddot: float
    delta: float
    pos: bool
    w: float
    e_c: float
    events: tuple


class EnvelopeChannel:
    """Per-channel prescribed-performance envelope (SPEC §9 P1, P3, P4; §3, §4).

    Parameters: ``rho0`` (ρ0_cfg), ``rho_inf`` (ρ∞ of this channel), ``sigma`` [1/s], ``t_f`` [s],
    ``kind`` ('improved'|'exponential'), ``delta`` (δ_cfg ∈ [0, 1]), ``w0`` (auto-ρ0 target |w(t0)|,
    default 0.5), ``margin`` m (default 0.02), ``auto_rho0`` (P1), ``rearm`` (P4), ``channel`` index.

    ``update(t, e)`` arms the channel on the first call (t0 = t, pos = e ≥ 0, ρ0 by P1), evaluates
    ρ(t − t0), checks the margin band ``(lo + m·span, hi − m·span)`` and, when w leaves it, records an
    event and (if enabled) re-arms.  With auto ρ0 disabled, |e(t0)| ≥ ρ0 is reported as 'infeasible'.

    Counters (SPEC §12.3, floats in the state): ``violations`` -- strict exits w ∉ (lo, hi), the
    'infeasible' arming included; ``margin_exits`` -- exits from the margin band with w still in
    (lo, hi); ``rearms`` -- re-arms (either exit re-arms when ``rearm`` is on).
    """

    _STATE = ("armed", "t0", "pos", "rho0_eff", "delta_eff", "violations", "rearms", "margin_exits")

    def __init__(self, rho0: float = 0.15, rho_inf: float = 0.0224, sigma: float = 0.1,
                 t_f: float = 80.0, kind: str = "improved", delta: float = 1.0, w0: float = 0.5,
                 margin: float = 0.02, auto_rho0: bool = True, rearm: bool = True, channel: int = 0):
        self.rho0_cfg = float(rho0)
        self.rho_inf = float(rho_inf)
        self.sigma = float(sigma)
        self.t_f = float(t_f)
        self.kind = kind
        self.delta_cfg = float(delta)
        self.w0 = float(w0)
        self.margin = float(margin)
        self.auto_rho0 = bool(auto_rho0)
        self.rearm_enabled = bool(rearm)
        self.channel = int(channel)
        if not (0.0 <= self.delta_cfg <= 1.0):
            raise ValueError(f"envelope: delta = {delta!r} violates 0 <= delta <= 1 (SPEC §4, §9 P8)")
        if not (self.rho_inf > 0.0):
            raise ValueError(f"envelope: rho_inf = {rho_inf!r} must be > 0 (SPEC §9 P8)")
        if not (0.0 < self.w0 < 1.0):
            raise ValueError(f"envelope: w0 = {w0!r} must lie in (0, 1) (SPEC §9 P1)")
        if not (0.0 <= self.margin < 0.5):
            raise ValueError(f"envelope: rearm_margin = {margin!r} must lie in [0, 0.5) (SPEC §9 P4)")
        self._gmax = None
        self.reset()

    # -- state -------------------------------------------------------------------------------
    def reset(self) -> None:
        """Disarm; the next update() arms again.  Counters are cleared."""
        self.armed = 0.0
        self.t0 = 0.0
        self.pos = 1.0
        self.rho0_eff = self.rho0_cfg
        self.delta_eff = self.delta_cfg
        self.violations = 0.0
        self.rearms = 0.0
        self.margin_exits = 0.0
        self.perf = None
        self._band = None

    def get_state(self) -> list[float]:
        """[armed, t0, pos, ρ0_eff, δ_eff, violations, rearms, margin_exits] (exact restore)."""
        return [float(getattr(self, k)) for k in self._STATE]

    def set_state(self, state) -> None:
        """Restore get_state() output exactly (the performance function is rebuilt from ρ0_eff)."""
        if len(state) != len(self._STATE):
            raise ValueError(f"EnvelopeChannel.set_state: expected {len(self._STATE)} values")
        for k, v in zip(self._STATE, state):
            setattr(self, k, float(v))
        self.perf = self._make_perf(self.rho0_eff) if self.armed else None
        self._gmax = None
        self._band = None

    state_size = len(_STATE)

    # -- helpers -----------------------------------------------------------------------------
    def raise_rho_inf(self, rho_inf: float) -> None:
        """Use ``rho_inf`` from now on (the controller's floor_policy 'raise', SPEC §13.2). An
        armed channel keeps t0 and rebuilds its performance function, rho0 raised with
        auto_rho0 to at least 2 rho_inf (P1)."""
        self.rho_inf = float(rho_inf)
        if self.armed:
            if self.auto_rho0 and self.rho0_eff < 2.0 * self.rho_inf:
                self.rho0_eff = 2.0 * self.rho_inf
            self.perf = self._make_perf(self.rho0_eff)
            self._gmax = None
            self._band = None

    def _make_perf(self, rho0):
        return make_performance(self.kind, rho0, self.rho_inf, self.sigma, self.t_f)

    def _rho0_for(self, e: float) -> float:
        if self.auto_rho0:
            return max(self.rho0_cfg, abs(e) / self.w0, 2.0 * self.rho_inf)
        return max(self.rho0_cfg, self.rho_inf)

    def _arm(self, t: float, e: float, events: list, p3: bool = True) -> None:
        """(Re-)arm at t: t0 = t, pos = (e ≥ 0), ρ0 by P1, δ by P3 if ``p3`` (SPEC §9)."""
        self.t0 = float(t)
        self.pos = 1.0 if e >= 0.0 else 0.0
        self.rho0_eff = self._rho0_for(e)
        self.delta_eff = self.delta_cfg
        if p3 and self.delta_cfg == 0.0 and abs(e) < 0.05 * self.rho0_eff:
            self.delta_eff = 1.0
            # constant text so Python's default warning filter shows it once per channel;
            # the details (t, e, ρ0) are in the event record
            msg = (f"envelope channel {self.channel}: delta = 0 with |e(t0)| < 0.05*rho0; using "
                   "delta = 1 for this channel (SPEC §9 P3)")
            warnings.warn(msg, RuntimeWarning, stacklevel=3)
            events.append(EnvelopeEvent("delta_fallback", self.channel, float(t), e / self.rho0_eff,
                                        False, False, self.rho0_eff))
        self.perf = self._make_perf(self.rho0_eff)
        self.armed = 1.0
        self._gmax = None
        self._band = None

    def band(self) -> tuple[float, float, float, float]:
        """(lo, hi, lo_margin, hi_margin) of w for the current δ and sign case (SPEC §4, §9 P4).

        Cached per arming (δ_eff and the sign case change only in _arm and set_state)."""
        b = self._band
        if b is None or b[4] != self.delta_eff or b[5] != self.pos:
            lo, hi = domain(self.delta_eff, bool(self.pos))
            span = hi - lo
            b = self._band = (lo, hi, lo + self.margin * span, hi - self.margin * span,
                              self.delta_eff, self.pos)
        return b[:4]

    def _w_clamp(self) -> tuple[float, float]:
        if self._gmax is None:
            d, pos = self.delta_eff, bool(self.pos)
            self._gmax = (G(-EPS_CLAMP, d, pos), G(EPS_CLAMP, d, pos))
        return self._gmax

    # -- main --------------------------------------------------------------------------------
    def update(self, t: float, e: float) -> EnvelopeSample:
        """Envelope bookkeeping for one step (SPEC §7 step 4, §9 P1, P3, P4).

        ``t`` [s] absolute time, ``e`` tracking error [unit].  Returns an :class:`EnvelopeSample`.
        """
        return EnvelopeSample(*self.update_tuple(t, e))

    def update_tuple(self, t: float, e: float) -> tuple:
        """:meth:`update` returning a plain tuple in the EnvelopeSample field order (the hot
        path of the controller core: no NamedTuple per channel and step)."""
        b = self._band
        if (self.armed and b is not None and b[4] == self.delta_eff and b[5] == self.pos
                and self._gmax is not None):
            # armed, nothing to re-arm unless the margin band is left: the common case
            rho, rd, rdd = self.perf.eval(t - self.t0)
            w = e / rho
            if b[2] < w < b[3]:
                gl, gh = self._gmax
                if w > gh:
                    return rho, rd, rdd, self.delta_eff, bool(self.pos), w, gh * rho, ()
                if w < gl:
                    return rho, rd, rdd, self.delta_eff, bool(self.pos), w, gl * rho, ()
                return rho, rd, rdd, self.delta_eff, bool(self.pos), w, e, ()
        return self._update_full(t, e)

    def _update_full(self, t: float, e: float) -> tuple:
        events: list = []
        if not self.armed:
            self._arm(t, e, events)
            rho, rd, rdd = self.perf.eval(0.0)
            w = e / rho
            lo, hi, lom, him = self.band()
            if not (lo < w < hi):
                self.violations += 1.0
                events.append(EnvelopeEvent("infeasible", self.channel, float(t), w, True, False,
                                            self.rho0_eff))
        else:
            rho, rd, rdd = self.perf.eval(t - self.t0)
            w = e / rho
            lo, hi, lom, him = self.band()
            if not (lom < w < him):
                strict = not (lo < w < hi)
                if strict:
                    self.violations += 1.0
                    kind = "violation"
                else:
                    self.margin_exits += 1.0
                    kind = "margin_exit"
                if self.rearm_enabled:
                    self._arm(t, e, events)
                    self.rearms += 1.0
                    events.append(EnvelopeEvent(kind, self.channel, float(t), w, strict, True,
                                                self.rho0_eff))
                    rho, rd, rdd = self.perf.eval(0.0)
                    w2 = e / rho
                    lo, hi, lom, him = self.band()
                    if not (lo < w2 < hi):
                        events.append(EnvelopeEvent("infeasible", self.channel, float(t), w2, True,
                                                    True, self.rho0_eff))
                    w = w2
                else:
                    events.append(EnvelopeEvent(kind, self.channel, float(t), w, strict, False,
                                                self.rho0_eff))
        gl, gh = self._w_clamp()
        wc = w
        if wc > gh:
            wc = gh
        elif wc < gl:
            wc = gl
        e_c = e if wc == w else wc * rho
        return rho, rd, rdd, self.delta_eff, bool(self.pos), w, e_c, tuple(events)

    def arm_for_display(self, t: float, e: float) -> None:
        """Arm (P1 only, no P3, no events) when the envelope is only reported, e.g. for the
        comparison laws of SPEC §6.2, which do not use it."""
        if not self.armed:
            self._arm(t, e, [], p3=False)

    def rho_at(self, t: float) -> tuple[float, float, float]:
        """(ρ, ρ̇, ρ̈) at absolute time t for the current arming (no bookkeeping)."""
        if not self.armed:
            return self.rho0_cfg, 0.0, 0.0
        return self.perf.eval(t - self.t0)


def _is_odd_int(x) -> bool:
    try:
        return float(x) == int(x) and int(x) > 0 and int(x) % 2 == 1
    except (TypeError, ValueError, OverflowError):
        return False


def validate_parameters(cfg) -> list[str]:
    """Check the P8 rules (SPEC §9 P8) on a config object or dict; return a list of problems.

    Rules: q < p odd positive integers (§6.1); m < n odd (§5.1); κ3 > ½ (§6.3, errata 22);
    0 ≤ δ ≤ 1 (§4); ρ0 > ρ∞ > 0 per channel (§3); σ > 0, t_f > 0 (§3); c = σ t_f ≥ 1e-3 for the
    improved function (§3); plus positivity of the other gains.  Each message names the parameter,
    its value, the violated rule and the SPEC section.  Empty list = valid.
    """
    probs: list[str] = []
    g = lambda k, d=None: _get(cfg, k, d)  # noqa: E731

    def bad(name, value, rule, sec):
        probs.append(f"{name} = {value!r} violates {rule} (SPEC {sec})")

    p, q = g("p", 5), g("q", 3)
    if not _is_odd_int(p):
        bad("p", p, "'p is an odd positive integer'", "§6.1, §9 P8")
    if not _is_odd_int(q):
        bad("q", q, "'q is an odd positive integer'", "§6.1, §9 P8")
    if _is_odd_int(p) and _is_odd_int(q) and not q < p:
        bad("q", q, f"'q < p' (p = {p!r})", "§6.1, §9 P8")
    m, n = g("m", 3), g("n", 5)
    if not _is_odd_int(m):
        bad("m", m, "'m is an odd positive integer'", "§5.1, §9 P8")
    if not _is_odd_int(n):
        bad("n", n, "'n is an odd positive integer'", "§5.1, §9 P8")
    if _is_odd_int(m) and _is_odd_int(n) and not m < n:
        bad("m", m, f"'m < n' (n = {n!r})", "§5.1, §9 P8")
    k3 = g("kappa3", 1.0)
    if not (k3 > 0.5):
        bad("kappa3", k3, "'kappa3 > 1/2'", "§6.3, §10 item 22, §9 P8")
    delta = g("delta", 1.0)
    if not (0.0 <= delta <= 1.0):
        bad("delta", delta, "'0 <= delta <= 1'", "§4, §9 P8")
    sigma, t_f = g("sigma", 0.1), g("t_f", 80.0)
    if not (sigma > 0.0):
        bad("sigma", sigma, "'sigma > 0'", "§3, §9 P8")
    if not (t_f > 0.0):
        bad("t_f", t_f, "'t_f > 0'", "§3, §9 P8")
    if g("performance", "improved") == "improved" and sigma > 0.0 and t_f > 0.0 \
            and sigma * t_f < C_MIN:
        bad("sigma*t_f", sigma * t_f, f"'c = sigma*t_f >= {C_MIN:g}' (ill-conditioned coefficients)",
            "§3")
    rho0 = g("rho0", 0.15)
    rho_inf = g("rho_inf", 0.0224)
    try:
        r0 = _per_channel(rho0)
        ri = _per_channel(rho_inf)
    except (TypeError, ValueError) as exc:
        probs.append(f"rho0/rho_inf: {exc} (SPEC §9 P8)")
        r0, ri = [], []
    for i, (a, b) in enumerate(zip(r0, ri)):
        if not (b > 0.0):
            bad(f"rho_inf[{i}]", b, "'rho_inf > 0'", "§3, §9 P8")
        elif not (a > b):
            bad(f"rho0[{i}]", a, f"'rho0 > rho_inf' (rho_inf[{i}] = {b!r})", "§3, §9 P8")
    for name, sec in (("alpha", "§6.1"), ("beta", "§6.1"), ("n1", "§6"), ("n2", "§6"),
                      ("lam", "§6.1"), ("mu", "§6.1"), ("kappa1", "§6"), ("kappa2", "§6"),
                      ("gamma_o", "§5.1"), ("a1", "§5.1"), ("a2", "§5.1"),
                      ("eso_omega0", "§5.1")):
        v = g(name, None)
        if v is None:
            continue
        if name in ("kappa1", "kappa2"):
            if not (v >= 0.0):
                bad(name, v, f"'{name} >= 0'", sec)
        elif not (v > 0.0):
            bad(name, v, f"'{name} > 0'", sec)
    w0 = g("w0", None)
    if w0 is not None and not (0.0 < w0 < 1.0):
        bad("w0", w0, "'0 < w0 < 1'", "§9 P1")
    rm = g("rearm_margin", None)
    if rm is not None and not (0.0 <= rm < 0.5):
        bad("rearm_margin", rm, "'0 <= rearm_margin < 0.5'", "§9 P4")
    tau = g("smdo_lpf_tau", None)
    if tau is not None and not (tau >= 0.0):
        bad("smdo_lpf_tau", tau, "'smdo_lpf_tau >= 0'", "§11")
    return probs
