"""Sign-carrying fractional powers (SPEC §0) and the C¹-regularized terminal term (SPEC §6.1).

All functions are scalar (Python floats) and dimension-agnostic: the unit of the result is the
unit of ``x`` raised to ``a``.  Fractional powers of negative numbers are never evaluated with
``pow`` on a negative base (SPEC §0, REQUIRED).
"""

from __future__ import annotations

import math

__all__ = ["sgn", "sig", "sig_reg"]


def sgn(x: float) -> float:
    """Sign function with ``sgn(0) = 0`` (SPEC §0).

    Returns 1.0, -1.0 or 0.0 (dimensionless).  NaN propagates as NaN.
    """
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    if x == 0.0:
        return 0.0
    return math.nan


def sig(x: float, a: float) -> float:
    """``sig^a(x) = sign(x)·|x|^a`` (SPEC §0).

    For odd integers m, n this equals the paper's real odd root ``x^(m/n)`` with a = m/n.
    Units: [x]^a.  ``sig(0, a) = 0`` for any a > 0.
    """
    if x > 0.0:
        return x ** a
    if x < 0.0:
        return -((-x) ** a)
    return 0.0 if x == 0.0 else math.nan


def sig_reg(x: float, a: float, mu: float) -> tuple[float, float]:
    """C¹-regularized ``ς(x)`` and ``ς′(x)`` (SPEC §6.1, 'exact' terminal term; paper P58).

    ::

        ς(x)  = sig^a(x)                 if |x| ≥ μ,   else  l1 x + l2 sig²(x)
        ς′(x) = a |x|^(a−1)              if |x| ≥ μ,   else  l1 + 2 l2 |x|
        l1 = (2 − a) μ^(a−1),   l2 = (a − 1) μ^(a−2)

    ``ς`` and ``ς′`` are continuous at |x| = μ, and ``ς′`` is bounded (no |x|^(a−1) singularity at 0).
    Units: value in [x]^a, derivative in [x]^(a−1); μ in the units of x (ε units for the PP law,
    metres/radians for FTSMC).  Requires μ > 0.

    Returns ``(value, derivative)``.
    """
    ax = abs(x)
    if ax >= mu:
        return sig(x, a), a * ax ** (a - 1.0)
    l1 = (2.0 - a) * mu ** (a - 1.0)
    l2 = (a - 1.0) * mu ** (a - 2.0)
    return l1 * x + l2 * x * ax, l1 + 2.0 * l2 * ax
