"""Control laws, scalar per channel (SPEC §6; paper P58–P62 and sec 6.2).

Units: e in m or rad, ė in unit/s, z̈1d, Ûd and the output U in unit/s² (η̈ coordinates, P26).
ε, ε̇ and s of the PP law are dimensionless (per second for ε̇); s of the comparison laws is in unit/s
(NTSMC: unit).

Gains containers (documented dataclasses, frozen; any object with the same attribute names works,
e.g. :class:`channel_core.ControllerConfig` for :class:`PPGains`):

* :class:`PPGains` — α, β, κ1..κ3, p, q, n1, n2, λ, μ (SPEC §6, §6.1)
* :class:`AFTSMCGains`, :class:`FTSMCGains`, :class:`NTSMCGains` — SPEC §6.2
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .conversion import Conversion
from .sigfun import sgn, sig, sig_reg

__all__ = [
    "kappa", "PPGains", "AFTSMCGains", "FTSMCGains", "NTSMCGains",
    "pp_iftsmc", "aftsmc", "ftsmc", "ntsmc", "PP_VARIANTS", "LAW_NAMES",
]

PP_VARIANTS = ("exact", "paper62")
LAW_NAMES = ("pp_iftsmc", "aftsmc", "ftsmc", "ntsmc")


def kappa(s: float, k1: float, k2: float, k3: float, n1: float, n2: float) -> float:
    """Reaching function ``κ(s) = κ1 atan(n1 s) + κ2 |s| asinh(n2 s) + κ3 s`` (P60, SPEC §6).

    Odd and strictly increasing in s for positive gains; the closed loop is ṡ = −κ(s) + rŨd.
    """
    return k1 * math.atan(n1 * s) + k2 * abs(s) * math.asinh(n2 * s) + k3 * s


@dataclass(frozen=True)
class PPGains:
    """Gains of PP-IFTSMC (SPEC §6, §6.1; paper sec 6.2 values as defaults).

    alpha, beta: surface s = αε + ε̇ + βς(ε) [1/s, 1/s];  kappa1..3, n1, n2: reaching law κ (P60);
    p, q: terminal power q/p (odd, q < p);  lam: tanh width λ of the 'paper62' variant;
    mu: regularization width of ς in ε units ('exact' variant).
    """

    alpha: float = 0.5
    beta: float = 0.05
    kappa1: float = 0.12
    kappa2: float = 0.3
    kappa3: float = 1.0
    p: int = 5
    q: int = 3
    n1: float = 0.1
    n2: float = 0.1
    lam: float = 1.5
    mu: float = 0.02


@dataclass(frozen=True)
class AFTSMCGains:
    """AFTSMC gains (SPEC §6.2): s = ė + αe + β sig^{q/p}(e); k1, k2 reaching gains; λ tanh width."""

    alpha: float = 0.5
    beta: float = 0.05
    k1: float = 0.3
    k2: float = 0.3
    p: int = 5
    q: int = 3
    lam: float = 1.5


@dataclass(frozen=True)
class FTSMCGains:
    """FTSMC gains (SPEC §6.2): s = ė + αe + βς(e) with ς regularized over μ (physical units);
    reaching −φ s − γ_F sig^{m/n}(s)."""

    alpha: float = 0.5
    beta: float = 0.05
    phi: float = 2.0
    gamma_F: float = 0.01
    p: int = 5
    q: int = 3
    m: int = 3
    n: int = 5
    mu: float = 1e-3


@dataclass(frozen=True)
class NTSMCGains:
    """NTSMC gains (SPEC §6.2): s = e + (1/β) sig^{p/q}(ė); reaching −φ tanh(s/λ)."""

    beta: float = 0.005
    phi: float = 10.0
    p: int = 5
    q: int = 3
    lam: float = 1.5


def pp_iftsmc(conv: Conversion, rho: float, rho_dot: float, rho_ddot: float, delta: float,
              z1d_ddot: float, Ud_hat: float, gains, variant: str = "exact") -> tuple[float, float]:
    """PP-IFTSMC law in the PHYSICAL form (SPEC §6.1; paper P58, P61, P62).

    'exact' (RECOMMENDED, C¹-regularized ς with width μ)::

        s = αε + ε̇ + βς(ε)
        U = z̈1d − Ûd − (α + βς′(ε)) ρẇ − (2ρAB/(1+δ)) κ(s) − ρ (A−B)/(AB) ẇ² + 2ρ̇ẇ + ρ̈w

    ⇒ closed loop ṡ = −κ(s) + rŨd.  Algebraically identical to P61's (1/r)[…] form.

    'paper62' (sec 6.2 law with −Ûd added)::

        s = αε + ε̇ + β sig^{q/p}(ε)
        U = r⁻¹(−αε̇ − tanh(|ε|/λ) β (q/p)|ε|^{q/p−1} ε̇ − κ(s) − H) + z̈1d − Ûd

    Inputs: ``conv`` from :func:`conversion.convert` at the same (e, ė, ρ, ρ̇, ρ̈, δ, pos); ρ, ρ̇, ρ̈
    in unit, unit/s, unit/s²; z̈1d and Ûd in unit/s² (pass Ûd = 0 for no compensation);
    ``gains``: :class:`PPGains` or any object with the same attributes.  Returns ``(U, s)``.
    """
    a = gains.q / gains.p
    eps = conv.eps
    w_dot = conv.w_dot
    if variant == "exact":
        vs, dvs = sig_reg(eps, a, gains.mu)
        s = gains.alpha * eps + conv.eps_dot + gains.beta * vs
        k = kappa(s, gains.kappa1, gains.kappa2, gains.kappa3, gains.n1, gains.n2)
        A, B = conv.A, conv.B
        AB = A * B
        U = (z1d_ddot - Ud_hat
             - (gains.alpha + gains.beta * dvs) * rho * w_dot
             - (2.0 * rho * AB / (1.0 + delta)) * k
             - rho * (A - B) / AB * w_dot * w_dot
             + 2.0 * rho_dot * w_dot + rho_ddot * conv.w)
        return U, s
    if variant == "paper62":
        s = gains.alpha * eps + conv.eps_dot + gains.beta * sig(eps, a)
        k = kappa(s, gains.kappa1, gains.kappa2, gains.kappa3, gains.n1, gains.n2)
        ae = abs(eps)
        term = math.tanh(ae / gains.lam) * ae ** (a - 1.0) if ae > 0.0 else 0.0
        inner = (-gains.alpha * conv.eps_dot - term * gains.beta * a * conv.eps_dot - k - conv.H)
        # 1/r = ρ/φ′ = 2ρAB/(1+δ)
        U = (2.0 * rho * conv.A * conv.B / (1.0 + delta)) * inner + z1d_ddot - Ud_hat
        return U, s
    raise ValueError(f"pp_variant = {variant!r} is not one of {PP_VARIANTS} (SPEC §6.1)")


def aftsmc(e: float, e_dot: float, z1d_ddot: float, Ud_hat: float, gains) -> tuple[float, float]:
    """AFTSMC comparison law as printed (SPEC §6.2, paper sec 6.2)::

        s = ė + αe + β sig^{q/p}(e)
        U = −αė − tanh(|e|/λ) β (q/p)|e|^{q/p−1} ė − k1 s − k2|s|sgn(s) + z̈1d − Ûd

    (k2|s|sgn(s) ≡ k2 s; no adaptive law is given.)  Returns ``(U, s)``; pass Ûd = 0 for no compensation.
    """
    a = gains.q / gains.p
    s = e_dot + gains.alpha * e + gains.beta * sig(e, a)
    ae = abs(e)
    term = math.tanh(ae / gains.lam) * ae ** (a - 1.0) if ae > 0.0 else 0.0
    U = (-gains.alpha * e_dot - term * gains.beta * a * e_dot - gains.k1 * s
         - gains.k2 * abs(s) * sgn(s) + z1d_ddot - Ud_hat)
    return U, s


def ftsmc(e: float, e_dot: float, z1d_ddot: float, Ud_hat: float, gains) -> tuple[float, float]:
    """FTSMC comparison law (SPEC §6.2), terminal term regularized over μ (physical units)::

        s = ė + αe + βς(e)
        U = −αė − βς′(e)ė − φ s − γ_F sig^{m/n}(s) + z̈1d − Ûd

    Returns ``(U, s)``.
    """
    vs, dvs = sig_reg(e, gains.q / gains.p, gains.mu)
    s = e_dot + gains.alpha * e + gains.beta * vs
    U = (-gains.alpha * e_dot - gains.beta * dvs * e_dot - gains.phi * s
         - gains.gamma_F * sig(s, gains.m / gains.n) + z1d_ddot - Ud_hat)
    return U, s


def ntsmc(e: float, e_dot: float, z1d_ddot: float, Ud_hat: float, gains) -> tuple[float, float]:
    """NTSMC comparison law, consistent with its surface (SPEC §6.2)::

        s = e + (1/β) sig^{p/q}(ė)
        U = −β (q/p) sig^{2−p/q}(ė) − φ tanh(s/λ) + z̈1d − Ûd

    ⇒ ṡ = (p/(qβ))|ė|^{p/q−1}(−φ tanh(s/λ) + Ũd).  Returns ``(U, s)`` (s in the unit of e).
    """
    r = gains.p / gains.q
    s = e + sig(e_dot, r) / gains.beta
    U = (-gains.beta * (gains.q / gains.p) * sig(e_dot, 2.0 - r)
         - gains.phi * math.tanh(s / gains.lam) + z1d_ddot - Ud_hat)
    return U, s
