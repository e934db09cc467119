"""The observer residual the co-simulation really produces, and the ρ∞ floor built on it
(SPEC §9 P2 as amended by §12.1; issue 12 item 1).

SPEC §5.2b's ≈ ½h·sup|U̇d| assumes the plant integrates the continuous U_d(t). Under the FMI
master the disturbance reaches the plant as an input sampled at t_k and **held** over
[t_k, t_k+h) (every pythonfmu block: pythonfmu 0.7 has no input derivatives), and then the
slowly varying residual is ≈ h·sup|U̇d|; only when the plant integrates a ramp
U_d(t_k) + U̇_d(t_k)(t − t_k) (first-order FMI input derivatives, :mod:`execution.derivatives`)
it is ½h·sup|U̇d| (SPEC §12.1). Per observer (``h_eff`` = h held, ½h ramp):

=================================  ====================================================
observer                           |Ũd_i| (slowly varying residual) [unit/s²]
=================================  ====================================================
ftsmdo_implicit, γ_o ≥ sup|Ud_i|   h_eff·sup|U̇d_i|                (SPEC §5.2b, §12.1)
ftsmdo_implicit, γ_o < sup|Ud_i|   sup|U̇d_i|/a1 + h_eff·sup|U̇d_i|  (SPEC §5.1)
ftsmdo_explicit                    2γ_o, its chattering band     (SPEC §5.2a, §12.1)
eso                                (2/ω0 + h_eff)·sup|U̇d_i|       (ramp error of a double pole)
smdo with low-pass τ > 0           (τ + h_eff)·sup|U̇d_i| + γ_o·h/τ (lag + ripple); raw: 2γ_o
none                               sup|Ud_i|
=================================  ====================================================

These are what the setup check's floor uses (:func:`floor`, before the run). The band
prediction after the run (:func:`predicted_band`) knows more of the run: for the switching
observers it decides per channel from inf|Ud| and sup|Ud| of the window (the raw SMDO's band
is γ_o + sup|Ud|; the explicit FT-SMDO chatters only while |Ud| ≤ γ_o and is a lag 1/f'(s)
off its sliding mode; the implicit one with γ_o < sup|Ud| lags by 1/f'(s) + h_eff where
|Ud| > γ_o and by h_eff where it slides, per hold-grid point), and it declines ("cannot predict: <reason>") where the model is not
good to 10 % (a filtered SMDO whose switching ripple is not small, an SMDO without sliding
mode).

**τ held (every input treatment).** The controller's inverse gives τ_k with
applied_U(x_k, τ_k) = U_k; over the step τ_k is held while the state moves, so the plant's
η̈(t) − U_d(t) = U_k + (t − t_k)·Ṁ with Ṁ = d/dt applied_U(x(t), τ_k)
(:meth:`~pppauv_cosim.fmu_src.pppmath.vehicle.Vehicle.held_input_rate`): the observer reads the
step mean ½h·Ṁ as disturbance. To first order the residual is then the signal

    Ũd_i(t) ≈ c·U̇d_i(t) − ½h·Ṁ_i(t) (+ k)     (c: the lag coefficient above, h_eff, 1/a1 + h_eff, ...)

and the predicted band is its maximum over the window (:func:`predicted_band` with the hold
samples of the online metrics, the plant's model from its parameters). Ṁ is largest where τ is
large and the heading turns it, e.g. against a current: in the §6.3 formation with 0.5 m/s,
½h·sup|Ṁ_y| is 23 % of h·sup|U̇d_y| (README 'Deviations'). The setup check's floor cannot know
Ṁ before the run and leaves it out (k_s covers it there).

The P2 floor is ``ρ∞_i ≥ k_s·|Ũd_i|/Φ*(δ)`` (k_s = 2). :func:`predicted_band` evaluates the
model for metrics.json (with the sup|U̇d| measured over the residual window, so the prediction
can be compared with the measured band); :func:`floor` gives the floor of an instance for the
setup check (with the configured ``Ud_dot_max``).

Top-level (like defaults and errors): the setup check (setup.feasibility) and the metrics
(results.metrics) both use it. May import: fmu_src.pppmath, fmus.sources, numpy (inside the
functions that take arrays), the standard library.
"""
from __future__ import annotations

from pppauv_cosim.fmu_src.pppmath.envelope import phi_star

CHANNELS = ("x", "y", "z", "theta", "psi")
HELD, RAMP = "held", "ramp"


def input_treatment(system, plant: str | None, channel: str) -> str:
    """'ramp' when the master passes first-order input derivatives to the plant's ``dist_<c>``
    (``system.derivative_links`` holds (instance, variable) of those inputs), else 'held'."""
    links = getattr(system, "derivative_links", None) or set()
    return RAMP if (plant, f"dist_{channel}") in links else HELD


def _val(inst, name, default):
    try:
        v = inst.value(name)
    except Exception:
        return default
    if v is None:
        return default
    return v.decode() if isinstance(v, bytes) else v


def lag_model(observer: str, h: float, treatment: str = HELD, *, gamma_o=3.2, a1=15.0,
              omega0=5.0, lpf_tau=0.0, ud_max=None, slow=False):
    """(c [s], k [unit/s²], text) of one channel's residual |Ũd| = c·sup|U̇d| + k (table
    above); c is None for the observers whose band is not a lag (k alone: the explicit
    FT-SMDO's and the raw SMDO's chattering, no observer). ``h`` [s]; ``ud_max`` = sup|Ud|
    [unit/s²] or None; ``slow``: leave out the filtered SMDO's switching ripple γ_o·h/τ."""
    he = h if treatment == HELD else 0.5 * h
    hs = "h" if treatment == HELD else "h/2"
    if observer == "ftsmdo_implicit":
        if ud_max is not None and gamma_o < ud_max:
            return 1.0 / a1 + he, 0.0, f"sup|dUd|/a1 + {hs}*sup|dUd| (gamma_o < sup|Ud|)"
        return he, 0.0, f"{hs}*sup|dUd|"
    if observer == "ftsmdo_explicit":
        return None, 2.0 * gamma_o, "2*gamma_o (chattering band)"
    if observer == "eso":
        return 2.0 / omega0 + he, 0.0, f"(2/omega0 + {hs})*sup|dUd|"
    if observer == "smdo":
        if lpf_tau > 0.0:
            if slow:
                return lpf_tau + he, 0.0, f"(tau_lpf + {hs})*sup|dUd| (slow part)"
            return (lpf_tau + he, gamma_o * h / lpf_tau,
                    f"(tau_lpf + {hs})*sup|dUd| + gamma_o*h/tau_lpf (filtered switching)")
        return None, 2.0 * gamma_o, "2*gamma_o (raw switching)"
    if observer == "none":
        return None, (ud_max if ud_max is not None else float("inf")), "sup|Ud| (no observer)"
    return None, float("nan"), f"unknown observer {observer!r}"


def residual(observer: str, h: float, ud_dot: float, treatment: str = HELD, *, gamma_o=3.2,
             a1=15.0, omega0=5.0, lpf_tau=0.0, ud_max=None, slow=False) -> tuple[float, str]:
    """(|Ũd| [unit/s²], the model's formula as text) for one channel (table above, without
    the τ-hold term). ``h`` [s]; ``ud_dot`` = sup|U̇d| [unit/s³]; ``ud_max`` = sup|Ud|
    [unit/s²] or None. ``slow``: only the slowly varying part (what P2's floor is about; the
    filtered SMDO's switching ripple γ_o·h/τ is left out -- the loop filters it)."""
    c, k, text = lag_model(observer, h, treatment, gamma_o=gamma_o, a1=a1, omega0=omega0,
                           lpf_tau=lpf_tau, ud_max=ud_max, slow=slow)
    return (k if c is None else c * ud_dot + k), text


def plant_vehicle(system, plant: str | None):
    """The :class:`~pppauv_cosim.fmu_src.pppmath.vehicle.Vehicle` of a plant instance of the
    AuvPlant family (its coefficient parameters as set up), or None for any other plant."""
    from .fmus.sources import model_family
    from pppauv_cosim.fmu_src.pppmath.vehicle import Vehicle, VehicleParams

    inst = (getattr(system, "instances", None) or {}).get(plant) if plant else None
    if inst is None or model_family(getattr(inst, "model_name", None)) != "AuvPlant":
        return None
    vals = {}
    for n in VehicleParams.names():
        v = _val(inst, n, None)
        if v is not None:
            vals[n] = float(v)
    return Vehicle(VehicleParams(**vals))


def plant_tau_limits(system, plant: str | None):
    """The plant's clamp |τ_i| ≤ ``tau_*_max`` (numpy array of 5, inf where not set)."""
    import numpy as np

    inst = (getattr(system, "instances", None) or {}).get(plant) if plant else None
    out = []
    for n in ("tau_X", "tau_Y", "tau_Z", "tau_M", "tau_N"):
        v = _val(inst, f"{n}_max", None) if inst is not None else None
        try:
            out.append(float(v) if v is not None else np.inf)
        except (TypeError, ValueError):
            out.append(np.inf)
    return np.array(out)


def hold_rates(system, vehicle: str, samples: dict | None, tau_key: str = "tau"):
    """Ṁ (n, 5) [unit/s³] of the τ-hold term at the hold samples of one vehicle (the online
    metrics' ``hold_samples``: η, ν, τ, U_d, current per row), with the plant's own model; None
    for a plant outside the AuvPlant family or without samples. ``tau_key`` = "tau_mean": with
    the grid interval's mean τ (Ṁ is affine in τ: the τ-hold term an observer slower than the
    step sees when τ chatters)."""
    import numpy as np

    v = next((x for x in getattr(system, "vehicles", []) or [] if x.name == vehicle), None)
    veh = plant_vehicle(system, v.plant) if v is not None else None
    if veh is None or samples is None:
        return None
    lim = plant_tau_limits(system, v.plant)
    tau = np.clip(samples[tau_key], -lim, lim)     # what the plant applies (its own clamp)
    eta, nu, tau = samples["eta"].tolist(), samples["nu"].tolist(), tau.tolist()
    ud, cur = samples["ud"].tolist(), samples["current"].tolist()
    out = np.empty((len(eta), 5))
    for i in range(len(eta)):
        if any(x != x for x in tau[i]) or any(x != x for x in ud[i]):
            out[i] = np.nan          # τ or U_d not recorded (not connected)
            continue
        out[i] = veh.held_input_rate(eta[i], nu[i], tau[i], ud[i], cur[i][0], cur[i][1])
    return out


def _controller_params(inst):
    return {"observer": str(_val(inst, "observer", "ftsmdo_implicit")),
            "gamma_o": float(_val(inst, "gamma_o", 3.2)), "a1": float(_val(inst, "a1", 15.0)),
            "a2": float(_val(inst, "a2", 0.1)),
            "expo": float(_val(inst, "obs_m", 3)) / float(_val(inst, "obs_n", 5)),
            "omega0": float(_val(inst, "eso_omega0", 5.0)),
            "lpf_tau": float(_val(inst, "smdo_lpf_tau", 0.0))}


#: a prediction whose unmodelled part may exceed this fraction of it is declined
PRED_TOL = 0.10


def explicit_lag(ud, a1: float, a2: float, gamma_o: float, expo: float):
    """1/f'(s) [s] of the explicit FT-SMDO off its sliding mode (|Ud| > γ_o): s sits at the
    equilibrium f(s) = a1 s + a2 sig^{m/n}(s) + γ_o sgn(s) = Ud and Ûd follows Ud through
    ṡ = Ud − f(s), a first-order lag with gain f'(s) = a1 + a2 (m/n)|s|^{m/n−1} (numpy array
    of |Ud| [unit/s²] in, array out; Newton on the monotone a1 σ + a2 σ^{m/n} = |Ud| − γ_o)."""
    import numpy as np

    rhs = np.maximum(np.abs(np.asarray(ud, dtype=float)) - gamma_o, 0.0)
    sig = rhs / a1
    for _ in range(60):
        f = a1 * sig + a2 * sig ** expo - rhs
        d = a1 + a2 * expo * np.where(sig > 0, sig, 1.0) ** (expo - 1.0)
        sig = np.maximum(sig - f / d, 0.5 * sig)
    with np.errstate(divide="ignore"):
        return 1.0 / (a1 + a2 * expo * sig ** (expo - 1.0))


def _hold_max(c, hold, h):
    """max over the hold grid's interval corners of |c·U̇d − ½h·Ṁ| (c scalar or per interval),
    or None when no interval is finite."""
    import numpy as np

    if len(hold) == 2:                 # (U̇d, Ṁ) at the grid points only
        lo = hi = np.asarray(hold[0], dtype=float)
    else:                              # (min U̇d, max U̇d over each grid interval, Ṁ)
        lo, hi = (np.asarray(x, dtype=float) for x in hold[:2])
    mdot = np.asarray(hold[-1], dtype=float)
    # Ṁ over an interval: between its value at the interval's start and at the next one
    k0 = 0.5 * h * mdot
    k1 = np.r_[k0[1:], k0[-1:]] if k0.size else k0
    c = np.broadcast_to(np.asarray(c, dtype=float), lo.shape)
    cand = [np.abs(c * u - kk) for u in (lo, hi) for kk in (k0, k1)]
    ok = np.isfinite(lo) & np.isfinite(hi) & np.isfinite(k0) & np.isfinite(k1) & np.isfinite(c)
    if not np.any(ok):
        return None
    return float(max(np.max(x[ok]) for x in cand))


def predicted_band(system, vehicle: str, channel: str, ud_dot, ud_max=None, hold=None,
                   ud_min=None, ud=None, hold_slow=None):
    """(predicted half-band of Ud − Ûd [unit/s²], model text) of one vehicle's channel, or
    (None, reason): "cannot predict: ..." where the model does not hold to ``PRED_TOL``.
    ``ud_dot``/``ud_max``/``ud_min``: sup|U̇d|, sup|Ud|, inf|Ud| measured over the residual
    window. ``hold``: (min U̇d, max U̇d, Ṁ) of the channel per interval of the hold grid of
    that window (the extremes of U̇d over every step of the interval, Ṁ at its start; arrays),
    or (U̇d, Ṁ) at the grid points, or None; ``ud``: Ud at those grid points; ``hold_slow``:
    the same with Ṁ of the interval's mean τ (for the explicit FT-SMDO off its sliding mode: a
    first-order lag of 1/f' ≈ 7 steps does not see the step-rate part of Ṁ that the other
    channels' chattering puts into τ). With ``hold`` a
    lag model's band is max|c·U̇d − ½h·Ṁ| over the intervals' corners (Ṁ between the
    interval's two grid points; the τ-hold term, module docstring).

    Per observer (``h_eff`` = h held, ½h ramp; U* = sup|Ud| of the window):

    * ftsmdo_implicit with γ_o < U*: per grid point off its sliding mode (|Ud| > γ_o) the lag
      1/f'(s(Ud)) of :func:`explicit_lag` + h_eff, sliding (|Ud| ≤ γ_o) h_eff alone (the
      observer leaves and regains s = 0 within ~1/a1); without the hold samples (1/a1 +
      h_eff)·sup|U̇d| when |Ud| > γ_o throughout, else declined;
    * ftsmdo_implicit (γ_o ≥ U*), eso, filtered smdo: the lag models of :func:`lag_model`; the filtered
      SMDO only while its switching ripple γ_o·h/τ is below ``PRED_TOL`` of the lag part
      (the ripple lies between 0 and twice that, the switching pattern decides where);
    * smdo raw: Ûd = ±γ_o switches in both directions all the time, so the band is γ_o + U*
      (needs γ_o > U*; else no sliding mode, SPEC §5.1);
    * ftsmdo_explicit, decided per channel from inf|Ud| and sup|Ud|: |Ud| ≤ γ_o throughout:
      it chatters, s within one step of 0, band γ_o + U* + a1·h·(γ_o − U*) (the a1 s term of
      the largest negative s, h(γ_o − U*)); |Ud| > γ_o throughout: it does not chatter, a lag
      with c(t) = 1/f'(s(Ud(t))) (:func:`explicit_lag`) − ½h for a ramp input (the explicit
      form's Ûd_k sees the step ahead); crossing ±γ_o: the chattering band at the crossing,
      2γ_o;
    * none: U*."""
    v = next((x for x in getattr(system, "vehicles", []) or [] if x.name == vehicle), None)
    if v is None or not v.controller:
        return None, None
    inst = (getattr(system, "instances", None) or {}).get(v.controller)
    from .fmus.sources import model_family

    if inst is None or model_family(getattr(inst, "model_name", None)) != "PPController":
        return None, "not a PPController"
    if ud_dot is None:
        return None, "true Ud unknown"
    p = _controller_params(inst)
    obs, g = p["observer"], p["gamma_o"]
    tr = input_treatment(system, v.plant, channel)
    h = float(system.simulation.step) * int(getattr(inst, "rate", 1) or 1)
    head = f"{obs}, U_d {tr}"

    def cannot(why):
        return None, f"cannot predict ({head}): {why}"

    if obs == "smdo":
        if ud_max is None:
            return cannot("sup|Ud| unknown")
        if g <= ud_max:
            return cannot(f"gamma_o = {g:g} <= sup|Ud| = {ud_max:.4g}: no sliding mode "
                          "(SPEC 5.1: the SMDO diverges)")
        if p["lpf_tau"] <= 0.0:
            return g + float(ud_max), f"{head}: gamma_o + sup|Ud| (raw switching)"
        ripple = g * h / p["lpf_tau"]
        lag = (p["lpf_tau"] + (h if tr == HELD else 0.5 * h)) * float(ud_dot)
        if ripple > PRED_TOL * lag:
            return cannot(f"filtered switching ripple gamma_o*h/tau_lpf = {ripple:.3g} is "
                          f"{100 * ripple / lag:.1f} % of the lag part {lag:.3g}: the band lies "
                          f"between {lag:.3g} and {lag + 2 * ripple:.3g}, the switching "
                          "pattern decides where")
    if obs == "ftsmdo_explicit":
        if ud_max is None:
            return cannot("sup|Ud| unknown")
        if ud_max <= g:
            val = g + ud_max + p["a1"] * h * (g - ud_max)
            return val, f"{head}: |Ud| <= gamma_o, chattering: gamma_o + sup|Ud| + a1*h*(gamma_o - sup|Ud|)"
        if ud_min is None:
            return cannot("inf|Ud| over the window unknown (online metrics needed)")
        if ud_min <= g:
            return 2.0 * g, f"{head}: Ud crosses +-gamma_o, chattering there: 2*gamma_o"
        if hold is None or ud is None:
            return cannot("|Ud| > gamma_o, a lag set by Ud(t): needs the hold samples "
                          "(online metrics, an AuvPlant plant)")
        import numpy as np

        c = explicit_lag(ud, p["a1"], p["a2"], g, p["expo"]) - (0.0 if tr == HELD else 0.5 * h)
        val = _hold_max(c, hold_slow if hold_slow is not None else hold, h)
        if val is None:
            return cannot("no finite hold samples")
        return val, (f"{head}, tau held: |Ud| > gamma_o, no chattering: max|c(Ud)*dUd - h/2*dM|,"
                     f" c = 1/f'(s){'' if tr == HELD else ' - h/2'} in "
                     f"[{float(np.nanmin(c)):.4g}, {float(np.nanmax(c)):.4g}] s")
    c, k, text = lag_model(obs, h, tr, gamma_o=g, a1=p["a1"], omega0=p["omega0"],
                           lpf_tau=p["lpf_tau"], ud_max=ud_max)
    if obs == "ftsmdo_implicit" and ud_max is not None and g < ud_max and (
            (hold is not None and ud is not None) or ud_min is None or ud_min <= g):
        if hold is None or ud is None:
            return cannot("Ud crosses +-gamma_o (sliding part of the time): needs the hold "
                          "samples")
        import numpy as np

        he = h if tr == HELD else 0.5 * h
        u = np.asarray(ud, dtype=float)
        cc = he + np.where(np.abs(u) > g, explicit_lag(u, p["a1"], p["a2"], g, p["expo"]), 0.0)
        val = _hold_max(cc, hold, h)
        if val is not None:
            return val, (f"{head}, tau held: gamma_o < sup|Ud|: max|c*dUd - h/2*dM|, "
                         "c = 1/f'(s) + h_eff where |Ud| > gamma_o, h_eff where it slides")
    if c is not None and hold is not None:
        val = _hold_max(c, hold, h)
        if val is not None:
            return val + k, f"{head}, tau held: max|{text.replace('sup|dUd|', 'dUd')} - h/2*dM|"
    val = k if c is None else c * float(ud_dot) + k
    return val, f"{head}: {text}"


def floor(cfg, h: float, treatment_of) -> tuple[list, list, list, float]:
    """(floor with k_s, slowly varying residuals |Ũd_i|, model texts, Φ*) per channel of a ControllerConfig ``cfg``
    for step ``h`` [s]; ``treatment_of(channel)`` -> 'held' | 'ramp'. Uses the configured
    sup|U̇d| (``Ud_dot_max``) and sup|Ud| (``Ud_max``, may be None)."""
    g = {k: getattr(cfg, k) for k in ("alpha", "beta", "q", "p", "kappa1", "kappa2", "kappa3",
                                      "n1", "n2") if hasattr(cfg, k)}
    ps = phi_star(cfg.delta, **g)
    udd = list(cfg.Ud_dot_max) if hasattr(cfg.Ud_dot_max, "__len__") else [cfg.Ud_dot_max] * 5
    udm = cfg.Ud_max
    udm = (list(udm) if hasattr(udm, "__len__") else [udm] * 5) if udm is not None else [None] * 5
    res, texts = [], []
    for i, c in enumerate(CHANNELS):
        r, t = residual(cfg.observer, h, float(udd[i]), treatment_of(c),
                        gamma_o=float(cfg.gamma_o), a1=float(cfg.a1),
                        omega0=float(getattr(cfg, "eso_omega0", 5.0)),
                        lpf_tau=float(getattr(cfg, "smdo_lpf_tau", 0.0)), ud_max=udm[i],
                        slow=True)
        res.append(r)
        texts.append(t)
    return [cfg.floor_ks * r / ps for r in res], res, texts, ps
