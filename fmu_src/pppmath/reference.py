"""Reference trajectory and formation geometry (SPEC §2; paper sec 6.2, 6.3).

Leader (virtual leader) path, NED (z down), ω = 2π/period::

    x_L = x_c + R0 cos ωt,   y_L = y_c + R0 sin ωt,   z_L = z_0 + climb·t

Follower slot offset d = (a, b) in the leader's horizontal path frame (a along-track, b starboard)::

    p_d = p_L + Rz(ψ_L)[a, b, 0]ᵀ,   ψ_L = atan2(ẏ_L, ẋ_L)

Desired attitude from the vehicle's own desired path: ψ_d = atan2(ẏ_d, ẋ_d) (continuous, not
wrapped), θ_d = atan2(−ż_d, √(ẋ_d² + ẏ_d²)).  All derivatives come from the general formulas of
SPEC §2 (the φ̇/φ̈ of atan2, needing the path jerk; the follower needs the leader's snap).
Units: m, m/s, m/s², rad, rad/s, rad/s²; t in s.  Vectors are lists in the order x y z θ ψ.
"""

from __future__ import annotations

import math

__all__ = ["HelixPath", "slot_offset", "formation_reference", "wrap_angle"]


def wrap_angle(a: float) -> float:
    """Wrap an angle to (−π, π] via atan2(sin a, cos a) (SPEC §2, yaw error)."""
    return math.atan2(math.sin(a), math.cos(a))


class HelixPath:
    """The paper's helix (SPEC §2): radius ``R0`` [m], ``period`` [s] of one turn, ``climb`` [m/s]
    (rate of z, z down), centre (``x_c``, ``y_c``) [m], initial depth ``z_0`` [m].

    Starts at (x_c + R0, y_c, z_0) heading east (ψ = π/2) for period > 0.
    """

    def __init__(self, R0: float = 60.0, period: float = 1000.0, climb: float = 0.03,
                 x_c: float = 0.0, y_c: float = 0.0, z_0: float = 0.0):
        if not (R0 > 0.0):
            raise ValueError(f"HelixPath: R0 = {R0!r} must be > 0 m (SPEC §2)")
        if period == 0.0:
            raise ValueError("HelixPath: period must be nonzero (SPEC §2)")
        self.R0 = float(R0)
        self.period = float(period)
        self.climb = float(climb)
        self.x_c = float(x_c)
        self.y_c = float(y_c)
        self.z_0 = float(z_0)
        self.omega = 2.0 * math.pi / self.period

    def derivs(self, t: float, order: int = 4) -> list[tuple[float, float, float]]:
        """Position and its time derivatives ``[p, ṗ, p̈, p⃛, p⁗][:order+1]`` at t, each (x, y, z)."""
        w = self.omega
        R = self.R0
        c = math.cos(w * t)
        s = math.sin(w * t)
        out = [(self.x_c + R * c, self.y_c + R * s, self.z_0 + self.climb * t),
               (-R * w * s, R * w * c, self.climb)]
        wk = w
        cx, sx = -s, c        # d/dt of (c, s) pattern: (cos, sin) → (−sin, cos) → (−cos, −sin) → …
        for _ in range(2, order + 1):
            wk *= w
            cx, sx = -sx, cx
            out.append((R * wk * cx, R * wk * sx, 0.0))
        return out[:order + 1]

    def position(self, t: float) -> tuple[float, float, float]:
        """p_L(t) [m]."""
        return self.derivs(t, 0)[0]

    def velocity(self, t: float) -> tuple[float, float, float]:
        """ṗ_L(t) [m/s]."""
        return self.derivs(t, 1)[1]

    def acceleration(self, t: float) -> tuple[float, float, float]:
        """p̈_L(t) [m/s²]."""
        return self.derivs(t, 2)[2]

    def jerk(self, t: float) -> tuple[float, float, float]:
        """p⃛_L(t) [m/s³]."""
        return self.derivs(t, 3)[3]

    def heading(self, t: float) -> float:
        """Continuous (unwrapped) path heading ψ_L = ωt ± π/2 [rad] (SPEC §2)."""
        return self.omega * t + math.copysign(0.5 * math.pi, self.omega)


def slot_offset(R_f: float = 5.0, beta_f: float = math.pi / 4.0, side: int = 1) -> tuple[float, float]:
    """Follower offset ``(a, b) = R_f(−cos β_f, side·sin β_f)`` [m] in the leader path frame (SPEC §2).

    ``side`` = +1 starboard (F1), −1 port (F2), 0 leader (no offset → (0, 0)).
    """
    if side == 0:
        return 0.0, 0.0
    if side not in (1, -1):
        raise ValueError(f"slot_offset: side = {side!r} must be +1 (starboard), -1 (port) or 0 (SPEC §2)")
    return -R_f * math.cos(beta_f), side * R_f * math.sin(beta_f)


def _atan2_derivs(a, b):
    """φ = atan2(a0, b0) and φ̇, φ̈, φ⃛ from a = (a0, ȧ, ä, a⃛), b = (b0, ḃ, b̈, b⃛) (SPEC §2).

    Missing higher derivatives give only the lower-order results (returns as many as possible).
    """
    a0, a1, a2 = a[0], a[1], a[2]
    b0, b1, b2 = b[0], b[1], b[2]
    N = a1 * b0 - a0 * b1
    D = a0 * a0 + b0 * b0
    Dd = 2.0 * (a0 * a1 + b0 * b1)
    Nd = a2 * b0 - a0 * b2
    ph1 = N / D
    ph2 = (Nd * D - N * Dd) / (D * D)
    return math.atan2(a0, b0), ph1, ph2


def formation_reference(t: float, path: HelixPath, a: float = 0.0, b: float = 0.0):
    """Desired z1d, z2d, z̈1d of one formation slot at time t (SPEC §2).

    ``a``, ``b`` [m]: slot offset (from :func:`slot_offset`; (0, 0) = the leader itself).
    Returns three lists of 5 (order x y z θ ψ): ``z1d = [x_d, y_d, z_d, θ_d, ψ_d]``,
    ``z2d = [ẋ_d, ẏ_d, ż_d, θ̇_d, ψ̇_d]``, ``z̈1d = [ẍ_d, ÿ_d, z̈_d, θ̈_d, ψ̈_d]``.
    ψ_d is continuous (the branch nearest the path's continuous heading), never wrapped.
    """
    P = path.derivs(t, 4)
    p, v, ac, jk, sn = P
    # leader heading ψ_L = atan2(ẏ_L, ẋ_L) and derivatives up to ψ⃛_L (needs the snap)
    ya = (v[1], ac[1], jk[1], sn[1])
    xb = (v[0], ac[0], jk[0], sn[0])
    a0, a1, a2, a3 = ya
    b0, b1, b2, b3 = xb
    N = a1 * b0 - a0 * b1
    D = a0 * a0 + b0 * b0
    Nd = a2 * b0 - a0 * b2
    Dd = 2.0 * (a0 * a1 + b0 * b1)
    Ndd = a3 * b0 + a2 * b1 - a1 * b2 - a0 * b3
    Ddd = 2.0 * (a1 * a1 + a0 * a2 + b1 * b1 + b0 * b2)
    psiL1 = N / D
    num2 = Nd * D - N * Dd
    psiL2 = num2 / (D * D)
    psiL3 = (Ndd * D - N * Ddd) / (D * D) - 2.0 * num2 * Dd / (D * D * D)
    href = path.heading(t)
    psiL = href + wrap_angle(math.atan2(a0, b0) - href)

    if a != 0.0 or b != 0.0:
        c = math.cos(psiL)
        s = math.sin(psiL)
        qx = c * a - s * b
        qy = s * a + c * b
        Sqx, Sqy = -qy, qx
        w1, w2, w3 = psiL1, psiL2, psiL3
        pd = (p[0] + qx, p[1] + qy, p[2])
        vd = (v[0] + w1 * Sqx, v[1] + w1 * Sqy, v[2])
        ad = (ac[0] + w2 * Sqx - w1 * w1 * qx, ac[1] + w2 * Sqy - w1 * w1 * qy, ac[2])
        k3 = -3.0 * w1 * w2
        k1 = w3 - w1 * w1 * w1
        jd = (jk[0] + k1 * Sqx + k3 * qx, jk[1] + k1 * Sqy + k3 * qy, jk[2])
    else:
        pd, vd, ad, jd = p, v, ac, jk

    # ψ_d = atan2(ẏ_d, ẋ_d), continuous near ψ_L
    psi_raw, psi1, psi2 = _atan2_derivs((vd[1], ad[1], jd[1]), (vd[0], ad[0], jd[0]))
    psi_d = psiL + wrap_angle(psi_raw - psiL)
    # θ_d = atan2(−ż_d, h), h = √(ẋ_d² + ẏ_d²)
    hxy = math.hypot(vd[0], vd[1])
    g1 = vd[0] * ad[0] + vd[1] * ad[1]
    h1 = g1 / hxy
    h2 = (ad[0] * ad[0] + vd[0] * jd[0] + ad[1] * ad[1] + vd[1] * jd[1]) / hxy - g1 * g1 / (hxy ** 3)
    th, th1, th2 = _atan2_derivs((-vd[2], -ad[2], -jd[2]), (hxy, h1, h2))

    z1d = [pd[0], pd[1], pd[2], th, psi_d]
    z2d = [vd[0], vd[1], vd[2], th1, psi1]
    z1d_ddot = [ad[0], ad[1], ad[2], th2, psi2]
    return z1d, z2d, z1d_ddot
