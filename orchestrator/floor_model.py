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

The P2 floor is ``ρ∞_i ≥ k_s·|Ũd_i|/Φ*(δ)`` (k_s = 2). :func:`predicted_band` evaluates the
model for metrics.json (with the sup|U̇d| measured over the residual window, so the prediction
can be compared with the measured band); :func:`floor` gives the floor of an instance for the
setup check (with the configured ``Ud_dot_max``).

Top-level (like defaults and errors): the setup check (setup.feasibility) and the metrics
(results.metrics) both use it. May import: fmu_src.pppmath, the standard library.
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


def residual(observer: str, h: float, ud_dot: float, treatment: str = HELD, *, gamma_o=3.2,
             a1=15.0, omega0=5.0, lpf_tau=0.0, ud_max=None, slow=False) -> tuple[float, str]:
    """(|Ũd| [unit/s²], the model's formula as text) for one channel (table above).
    ``h`` [s]; ``ud_dot`` = sup|U̇d| [unit/s³]; ``ud_max`` = sup|Ud| [unit/s²] or None.
    ``slow``: only the slowly varying part (what P2's floor is about; the filtered SMDO's
    switching ripple γ_o·h/τ is left out -- the loop filters it)."""
    he = h if treatment == HELD else 0.5 * h
    hs = "h" if treatment == HELD else "h/2"
    if observer == "ftsmdo_implicit":
        if ud_max is not None and gamma_o < ud_max:
            return ud_dot / a1 + he * ud_dot, f"sup|dUd|/a1 + {hs}*sup|dUd| (gamma_o < sup|Ud|)"
        return he * ud_dot, f"{hs}*sup|dUd|"
    if observer == "ftsmdo_explicit":
        return 2.0 * gamma_o, "2*gamma_o (chattering band)"
    if observer == "eso":
        return (2.0 / omega0 + he) * ud_dot, f"(2/omega0 + {hs})*sup|dUd|"
    if observer == "smdo":
        if lpf_tau > 0.0:
            if slow:
                return (lpf_tau + he) * ud_dot, f"(tau_lpf + {hs})*sup|dUd| (slow part)"
            return ((lpf_tau + he) * ud_dot + gamma_o * h / lpf_tau,
                    f"(tau_lpf + {hs})*sup|dUd| + gamma_o*h/tau_lpf (filtered switching)")
        return 2.0 * gamma_o, "2*gamma_o (raw switching)"
    if observer == "none":
        return (ud_max if ud_max is not None else float("inf")), "sup|Ud| (no observer)"
    return float("nan"), f"unknown observer {observer!r}"


def _controller_params(inst):
    return {"observer": str(_val(inst, "observer", "ftsmdo_implicit")),
            "gamma_o": float(_val(inst, "gamma_o", 3.2)), "a1": float(_val(inst, "a1", 15.0)),
            "omega0": float(_val(inst, "eso_omega0", 5.0)),
            "lpf_tau": float(_val(inst, "smdo_lpf_tau", 0.0))}


def predicted_band(system, vehicle: str, channel: str, ud_dot, ud_max=None):
    """(predicted half-band of Ud − Ûd [unit/s²], model text) of one vehicle's channel, or
    (None, reason). ``ud_dot``/``ud_max``: sup|U̇d|, sup|Ud| measured over the residual window."""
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
    tr = input_treatment(system, v.plant, channel)
    h = float(system.simulation.step) * int(getattr(inst, "rate", 1) or 1)
    val, text = residual(p["observer"], h, float(ud_dot), tr, gamma_o=p["gamma_o"], a1=p["a1"],
                         omega0=p["omega0"], lpf_tau=p["lpf_tau"], ud_max=ud_max)
    return val, f"{p['observer']}, U_d {tr}: {text}"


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
