"""Performance (funnel) functions ρ(t) (SPEC §3; paper P29, P39–P41).

Units: ρ in the units of the tracked error (m or rad), ρ̇ per second, ρ̈ per second², t in s,
σ in 1/s, t_f in s.

Both classes are immutable value objects: they carry no run-time state, so re-creating one from
the same parameters gives bit-identical results (used by the envelope's get_state/set_state).
"""

from __future__ import annotations

import math
import warnings

__all__ = ["ImprovedPerformance", "ExponentialPerformance", "make_performance", "C_MIN"]

#: Smallest c = σ·t_f for which the improved function is well conditioned (SPEC §3).
C_MIN = 1e-3


class ImprovedPerformance:
    """Improved, finite-time performance function of SPEC §3 (paper P39–P41).

    ::

        0 ≤ t ≤ t_f:  ρ(t) = k1 + k2 sin(a t) + k3 cos(a t) + k4 e^{−σt},   a = π/(2 t_f)
        t > t_f    :  ρ(t) = ρ_tf
        k0 = 2σt_f/π,  E = e^{−σ t_f},  k4 = (ρ0 − ρ_tf)/(−expm1(−c) − (k0 + k0²)E),  c = σ t_f
        k3 = −k0 k4 E,  k2 = k0² k4 E,  k1 = ρ0 + (k0 E − 1) k4

    ρ(0) = ρ0, ρ(t_f) = ρ_tf, ρ̇(t_f) = ρ̈(t_f) = 0 (C² at t_f).  ρ̇ < 0 on [0, t_f) for all σ, t_f > 0.

    Parameters: ``rho0`` (> 0, ≥ rho_tf), ``rho_tf`` (> 0; the ρ∞ of the parameter list),
    ``sigma`` [1/s] > 0, ``t_f`` [s] > 0.  A warning is issued for c = σ t_f < 1e-3 (ill-conditioned).
    """

    __slots__ = ("rho0", "rho_tf", "sigma", "t_f", "a", "k0", "k1", "k2", "k3", "k4")

    def __init__(self, rho0: float, rho_tf: float, sigma: float, t_f: float):
        rho0 = float(rho0)
        rho_tf = float(rho_tf)
        sigma = float(sigma)
        t_f = float(t_f)
        if not (sigma > 0.0):
            raise ValueError(f"performance: sigma = {sigma!r} must be > 0 (SPEC §3)")
        if not (t_f > 0.0):
            raise ValueError(f"performance: t_f = {t_f!r} must be > 0 (SPEC §3)")
        if not (rho_tf > 0.0):
            raise ValueError(f"performance: rho_inf = {rho_tf!r} must be > 0 (SPEC §3, §9 P8)")
        if not (rho0 >= rho_tf):
            raise ValueError(
                f"performance: rho0 = {rho0!r} must be >= rho_inf = {rho_tf!r} (SPEC §3, §9 P8)")
        c = sigma * t_f
        if c < C_MIN:
            warnings.warn(
                f"improved performance: c = sigma*t_f = {c:g} < {C_MIN:g}; the coefficients are "
                "ill-conditioned (cancellation ~1/c, SPEC §3)", RuntimeWarning, stacklevel=2)
        self.rho0 = rho0
        self.rho_tf = rho_tf
        self.sigma = sigma
        self.t_f = t_f
        self.a = math.pi / (2.0 * t_f)
        k0 = 2.0 * c / math.pi
        E = math.exp(-c)
        den = -math.expm1(-c) - (k0 + k0 * k0) * E
        k4 = (rho0 - rho_tf) / den
        self.k0 = k0
        self.k4 = k4
        self.k3 = -k0 * k4 * E
        self.k2 = k0 * k0 * k4 * E
        self.k1 = rho0 + (k0 * E - 1.0) * k4

    def eval(self, t: float) -> tuple[float, float, float]:
        """Return ``(ρ, ρ̇, ρ̈)`` at time ``t`` [s] since arming (SPEC §3).

        t < 0 is treated as 0; t > t_f gives (ρ_tf, 0, 0).  Clamps ρ ≥ ρ_tf and ρ̇ ≤ 0 (round-off).
        """
        if t > self.t_f:
            return self.rho_tf, 0.0, 0.0
        if t < 0.0:
            t = 0.0
        a = self.a
        sa = math.sin(a * t)
        ca = math.cos(a * t)
        ex = math.exp(-self.sigma * t)
        k2, k3, k4 = self.k2, self.k3, self.k4
        rho = self.k1 + k2 * sa + k3 * ca + k4 * ex
        rho_dot = a * (k2 * ca - k3 * sa) - self.sigma * k4 * ex
        rho_ddot = -a * a * (k2 * sa + k3 * ca) + self.sigma * self.sigma * k4 * ex
        if rho < self.rho_tf:
            rho = self.rho_tf
        if rho_dot > 0.0:
            rho_dot = 0.0
        return rho, rho_dot, rho_ddot

    __call__ = eval

    def __repr__(self) -> str:
        return (f"ImprovedPerformance(rho0={self.rho0!r}, rho_tf={self.rho_tf!r}, "
                f"sigma={self.sigma!r}, t_f={self.t_f!r})")


class ExponentialPerformance:
    """Classic exponential performance function (paper P29, SPEC §3).

    ``ρ(t) = (ρ0 − ρ∞) e^{−σt} + ρ∞``; t < 0 is treated as 0.
    Parameters: ``rho0`` ≥ ``rho_inf`` > 0, ``sigma`` [1/s] > 0.
    """

    __slots__ = ("rho0", "rho_inf", "sigma")

    def __init__(self, rho0: float, rho_inf: float, sigma: float):
        rho0 = float(rho0)
        rho_inf = float(rho_inf)
        sigma = float(sigma)
        if not (sigma > 0.0):
            raise ValueError(f"performance: sigma = {sigma!r} must be > 0 (SPEC §3)")
        if not (rho_inf > 0.0):
            raise ValueError(f"performance: rho_inf = {rho_inf!r} must be > 0 (SPEC §3, §9 P8)")
        if not (rho0 >= rho_inf):
            raise ValueError(
                f"performance: rho0 = {rho0!r} must be >= rho_inf = {rho_inf!r} (SPEC §3, §9 P8)")
        self.rho0 = rho0
        self.rho_inf = rho_inf
        self.sigma = sigma

    def eval(self, t: float) -> tuple[float, float, float]:
        """Return ``(ρ, ρ̇, ρ̈)`` at time ``t`` [s] since arming (P29)."""
        if t < 0.0:
            t = 0.0
        d = (self.rho0 - self.rho_inf) * math.exp(-self.sigma * t)
        return d + self.rho_inf, -self.sigma * d, self.sigma * self.sigma * d

    __call__ = eval

    def __repr__(self) -> str:
        return (f"ExponentialPerformance(rho0={self.rho0!r}, rho_inf={self.rho_inf!r}, "
                f"sigma={self.sigma!r})")


def make_performance(kind: str, rho0: float, rho_inf: float, sigma: float, t_f: float):
    """Factory: ``kind`` = 'improved' (P39–P41, uses t_f) or 'exponential' (P29, ignores t_f).

    Units as in the classes (SPEC §3).  Raises ValueError for an unknown kind.
    """
    if kind == "improved":
        return ImprovedPerformance(rho0, rho_inf, sigma, t_f)
    if kind == "exponential":
        return ExponentialPerformance(rho0, rho_inf, sigma)
    raise ValueError(f"performance kind = {kind!r} is not one of 'improved', 'exponential' (SPEC §3)")
