"""Prescribed-performance error conversion (SPEC §4; paper P30–P31, P50, P51, P59).

Bounds (P30), with the sign case ``pos = (e(t0) ≥ 0)`` frozen per channel until a re-arm:

* pos: ``−δρ < e < ρ``;  neg: ``−ρ < e < δρ``;  0 ≤ δ ≤ 1.

``w = e/ρ`` is dimensionless, ε (the transformed error) is dimensionless, time derivatives are per
second.  ``e`` and ``ρ`` share a unit (m or rad).
"""

from __future__ import annotations

import math
from typing import NamedTuple

__all__ = ["G", "G_prime", "phi", "domain", "convert", "Conversion"]


def domain(delta: float, pos: bool) -> tuple[float, float]:
    """Open admissible interval ``(lo, hi)`` of ``w = e/ρ`` (SPEC §4): (−δ, 1) pos, (−1, δ) neg."""
    return (-delta, 1.0) if pos else (-1.0, delta)


def G(eps: float, delta: float, pos: bool) -> float:
    """Smooth bijection G: ℝ → domain (SPEC §4, P31).

    pos: ``G(ε) = (e^ε − δe^{−ε})/(e^ε + e^{−ε})``, range (−δ, 1);
    neg: ``G(ε) = (δe^ε − e^{−ε})/(e^ε + e^{−ε})``, range (−1, δ).
    Evaluated in the overflow-free form ``±(1−δ)/2 + (1+δ)/2·tanh ε``.  Dimensionless.
    """
    off = 0.5 * (1.0 - delta)
    return (off if pos else -off) + 0.5 * (1.0 + delta) * math.tanh(eps)


def G_prime(eps: float, delta: float) -> float:
    """``G′(ε) = 2(1+δ)e^{2ε}/(e^{2ε}+1)² = (1+δ)/(2cosh²ε)`` (SPEC §4), same for both cases."""
    c = math.cosh(eps)
    return (1.0 + delta) / (2.0 * c * c)


def _AB(w: float, delta: float, pos: bool) -> tuple[float, float, float]:
    """Return (A, B, A−B) of SPEC §4; A−B is formed directly for accuracy near ε = 0."""
    if pos:
        return w + delta, 1.0 - w, 2.0 * w + (delta - 1.0)
    return w + 1.0, delta - w, 2.0 * w + (1.0 - delta)


def phi(w: float, delta: float, pos: bool) -> float:
    """Inverse conversion ``ε = φ(w) = G⁻¹(w) = ½ ln(A/B)`` (SPEC §4).

    pos: A = w + δ, B = 1 − w (valid −δ < w < 1); neg: A = w + 1, B = δ − w (valid −1 < w < δ).
    Raises ValueError outside the open domain (the envelope layer, SPEC §9 P4, prevents this).
    """
    A, B, AmB = _AB(w, delta, pos)
    if not (A > 0.0 and B > 0.0):
        lo, hi = domain(delta, pos)
        raise ValueError(
            f"error conversion: w = e/rho = {w!r} is outside the admissible open interval "
            f"({lo!r}, {hi!r}) for delta = {delta!r}, pos = {pos} (SPEC §4, P30)")
    return 0.5 * math.log1p(AmB / B)


class Conversion(NamedTuple):
    """State of the error conversion at one instant (SPEC §4).

    Fields: ``w`` = e/ρ, ``w_dot`` [1/s], ``A``, ``B``, ``eps`` = ε, ``eps_dot`` [1/s],
    ``r`` = φ′/ρ [1/unit(e)], ``r_dot`` [1/(unit(e)·s)], ``H`` [1/s²] (P59),
    ``phi1`` = φ′(w), ``phi2`` = φ″(w), ``v`` = ρẇ = ė − eρ̇/ρ [unit(e)/s].
    """

    w: float
    w_dot: float
    A: float
    B: float
    eps: float
    eps_dot: float
    r: float
    r_dot: float
    H: float
    phi1: float
    phi2: float
    v: float


def convert(e: float, e_dot: float, rho: float, rho_dot: float, rho_ddot: float,
            delta: float, pos: bool) -> Conversion:
    """Full conversion state (SPEC §4; P50, P51, P59).

    ::

        w = e/ρ,  ẇ = (ė − wρ̇)/ρ,  v = ρẇ,  ε = ½ln(A/B)
        φ′ = (1+δ)/(2AB),  φ″ = ½(1/B² − 1/A²)
        r = φ′/ρ,  ṙ = (φ″v − φ′ρ̇)/ρ²,  ε̇ = φ′ẇ
        H = φ″ẇ² − (φ′/ρ)(2ρ̇ẇ + ρ̈w)      (≡ paper P59 form)

    Inputs: e [m|rad], ė [unit/s], ρ > 0, ρ̇, ρ̈ (same unit), δ ∈ [0, 1], pos (frozen sign case).
    Raises ValueError for ρ ≤ 0 or w outside the open domain.
    """
    if not (rho > 0.0):
        raise ValueError(f"error conversion: rho = {rho!r} must be > 0 (SPEC §3, §4)")
    w = e / rho
    A, B, AmB = _AB(w, delta, pos)
    if not (A > 0.0 and B > 0.0):
        lo, hi = domain(delta, pos)
        raise ValueError(
            f"error conversion: w = e/rho = {w!r} (e = {e!r}, rho = {rho!r}) is outside the "
            f"admissible open interval ({lo!r}, {hi!r}) for delta = {delta!r}, pos = {pos} "
            "(SPEC §4, P30)")
    eps = 0.5 * math.log1p(AmB / B)
    w_dot = (e_dot - w * rho_dot) / rho
    v = rho * w_dot
    AB = A * B
    phi1 = (1.0 + delta) / (2.0 * AB)
    phi2 = 0.5 * (1.0 / (B * B) - 1.0 / (A * A))
    r = phi1 / rho
    r_dot = (phi2 * v - phi1 * rho_dot) / (rho * rho)
    eps_dot = phi1 * w_dot
    H = phi2 * w_dot * w_dot - (phi1 / rho) * (2.0 * rho_dot * w_dot + rho_ddot * w)
    return Conversion(w, w_dot, A, B, eps, eps_dot, r, r_dot, H, phi1, phi2, v)
