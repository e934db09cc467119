"""REMUS 100 5-DOF vehicle: kinematics, dynamics with ocean current, exact feedback linearization.

SPEC §1 (paper sec. 2.2, eqs. P7-P26) and FMU-CONTRACT §5.

State ``eta = [x, y, z, theta, psi]`` (m, m, m, rad, rad, NED, z down) and
``nu = [u, v, w, q, r]`` (m/s, m/s, m/s, rad/s, rad/s, body frame, over ground).
Input ``tau = [X, Y, Z, M, N]`` (N, N, N, N.m, N.m).  Roll is held at zero (5-DOF); the roll rate that
this implies, p = -r tan(theta), enters the kinematics only (SPEC §1, erratum 3).

Dynamics (Fossen form, SPEC §1, all hydrodynamic and rigid-body terms in the relative velocity
``nu_r = nu - nu_c``, current constant in NED)::

    M nu_r_dot = tau + F(nu_r, theta)
    nu_dot     = nu_r_dot + nu_c_dot + J^-1 dist          (dist: additive U_d on eta_ddot, P26)

with ``M = M_RB + M_A`` (5x5, x_G = y_G = 0, z_G below the centre of buoyancy at the origin) and
``F`` the rigid-body Coriolis, added-mass cross terms, quadratic damping, body/fin lift and
hydrostatics of Prestero (2001), reduced to p = 0 in the force balance:

    X: X_uu u|u| + (X_wq - m) w q + X_qq q^2 + (X_vr + m) v r + X_rr r^2 - (W - B) sin(theta)
    Y: Y_vv v|v| + Y_rr r|r| + (Y_ur - m) u r + Y_uv u v - m z_G q r
    Z: Z_ww w|w| + Z_qq q|q| + (Z_uq + m) u q + Z_uw u w + m z_G q^2 + (W - B) cos(theta)
    M: M_ww w|w| + M_qq q|q| + M_uq u q + M_uw u w + m z_G (v r - w q) - (z_G W - z_B B) sin(theta)
    N: N_vv v|v| + N_rr r|r| + N_ur u r + N_uv u v

(u, v, w are the relative velocities here.)  The feedback-linearization inverse (SPEC §1 [S-7]) uses
the same equations, so with nominal = true parameters, no disturbance and no current, eta_ddot = U
to round-off.

Everything here is scalar Python (lists of floats); a :class:`Vehicle` precomputes M^-1 once.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, asdict

# at import, not in a function: an FMU built on this module (pythonfmu) fails in fmi2Instantiate
# when the host interpreter lacks numpy, instead of in initialization, which pythonfmu reports
# as fmi2OK
import numpy as np

__all__ = [
    "REMUS100", "VehicleParams", "Vehicle", "eta_dot", "jdot_nu", "jinv_apply", "j_apply",
    "current_body", "nu_dot_desired", "THETA_MAX_DEFAULT", "INVERSE_MODELS",
]

THETA_MAX_DEFAULT = 1.2  # rad, SPEC §1 singularity guard (J singular at |theta| = pi/2)
#: controller inverse models (SPEC §12.2): 'full' = exact inverse of the nominal model (default),
#: 'inertia' = tau = M_nom nu_dot_des only (everything else is left to the observer as U_d)
INVERSE_MODELS = ("full", "inertia")

# name -> (value, unit, description); the single table of vehicle defaults (REMUS 100, Prestero 2001)
REMUS100 = {
    "W": (299.0, "N", "weight"),
    "B": (308.0, "N", "buoyancy"),
    "g": (9.81, "m/s2", "gravitational acceleration (m = W/g)"),
    "Iy": (3.45, "kg.m2", "pitch moment of inertia"),
    "Iz": (3.45, "kg.m2", "yaw moment of inertia"),
    "z_G": (0.0196, "m", "centre of gravity below the centre of buoyancy (body z)"),
    "z_B": (0.0, "m", "centre of buoyancy (body origin)"),
    "X_udot": (-0.930, "kg", "added mass X_u_dot"),
    "Y_vdot": (-35.5, "kg", "added mass Y_v_dot"),
    "Z_wdot": (-35.5, "kg", "added mass Z_w_dot"),
    "M_qdot": (-4.88, "kg.m2", "added mass M_q_dot"),
    "N_rdot": (-4.88, "kg.m2", "added mass N_r_dot"),
    "Y_rdot": (1.93, "kg.m", "added mass Y_r_dot"),
    "N_vdot": (1.93, "kg.m", "added mass N_v_dot"),
    "Z_qdot": (-1.93, "kg.m", "added mass Z_q_dot"),
    "M_wdot": (-1.93, "kg.m", "added mass M_w_dot"),
    "X_wq": (-35.5, "kg", "added-mass cross term X_wq"),
    "X_qq": (-1.93, "kg.m", "added-mass cross term X_qq"),
    "X_vr": (35.5, "kg", "added-mass cross term X_vr"),
    "X_rr": (-1.93, "kg.m", "added-mass cross term X_rr"),
    "X_uu": (-1.62, "kg/m", "quadratic damping X_u|u|"),
    "Y_vv": (-1310.0, "kg/m", "quadratic damping Y_v|v| (as published; Z_w|w| = -131 suggests a typo)"),
    "Y_rr": (0.632, "kg.m/rad2", "quadratic damping Y_r|r|"),
    "Z_ww": (-131.0, "kg/m", "quadratic damping Z_w|w|"),
    "Z_qq": (-0.632, "kg.m/rad2", "quadratic damping Z_q|q|"),
    "M_ww": (3.18, "kg", "quadratic damping M_w|w|"),
    "M_qq": (-188.0, "kg.m2/rad2", "quadratic damping M_q|q|"),
    "N_vv": (-3.18, "kg", "quadratic damping N_v|v|"),
    "N_rr": (-94.0, "kg.m2/rad2", "quadratic damping N_r|r|"),
    "Y_uv": (-28.6, "kg/m", "body and fin lift Y_uv"),
    "Z_uw": (-28.6, "kg/m", "body and fin lift Z_uw"),
    "M_uw": (24.0, "kg", "body and fin lift M_uw"),
    "N_uv": (-24.0, "kg", "body and fin lift N_uv"),
    "Y_ur": (5.22, "kg/rad", "added mass and lift Y_ur"),
    "Z_uq": (-5.22, "kg/rad", "added mass and lift Z_uq"),
    "M_uq": (-2.00, "kg.m/rad", "added mass and lift M_uq"),
    "N_ur": (-2.00, "kg.m/rad", "added mass and lift N_ur"),
}


@dataclass
class VehicleParams:
    """Vehicle coefficients (SI). Defaults are REMUS 100 (FMU-CONTRACT §5)."""
    W: float = REMUS100["W"][0]
    B: float = REMUS100["B"][0]
    g: float = REMUS100["g"][0]
    Iy: float = REMUS100["Iy"][0]
    Iz: float = REMUS100["Iz"][0]
    z_G: float = REMUS100["z_G"][0]
    z_B: float = REMUS100["z_B"][0]
    X_udot: float = REMUS100["X_udot"][0]
    Y_vdot: float = REMUS100["Y_vdot"][0]
    Z_wdot: float = REMUS100["Z_wdot"][0]
    M_qdot: float = REMUS100["M_qdot"][0]
    N_rdot: float = REMUS100["N_rdot"][0]
    Y_rdot: float = REMUS100["Y_rdot"][0]
    N_vdot: float = REMUS100["N_vdot"][0]
    Z_qdot: float = REMUS100["Z_qdot"][0]
    M_wdot: float = REMUS100["M_wdot"][0]
    X_wq: float = REMUS100["X_wq"][0]
    X_qq: float = REMUS100["X_qq"][0]
    X_vr: float = REMUS100["X_vr"][0]
    X_rr: float = REMUS100["X_rr"][0]
    X_uu: float = REMUS100["X_uu"][0]
    Y_vv: float = REMUS100["Y_vv"][0]
    Y_rr: float = REMUS100["Y_rr"][0]
    Z_ww: float = REMUS100["Z_ww"][0]
    Z_qq: float = REMUS100["Z_qq"][0]
    M_ww: float = REMUS100["M_ww"][0]
    M_qq: float = REMUS100["M_qq"][0]
    N_vv: float = REMUS100["N_vv"][0]
    N_rr: float = REMUS100["N_rr"][0]
    Y_uv: float = REMUS100["Y_uv"][0]
    Z_uw: float = REMUS100["Z_uw"][0]
    M_uw: float = REMUS100["M_uw"][0]
    N_uv: float = REMUS100["N_uv"][0]
    Y_ur: float = REMUS100["Y_ur"][0]
    Z_uq: float = REMUS100["Z_uq"][0]
    M_uq: float = REMUS100["M_uq"][0]
    N_ur: float = REMUS100["N_ur"][0]

    @classmethod
    def names(cls) -> list[str]:
        return [f.name for f in fields(cls)]

    def as_dict(self) -> dict:
        return asdict(self)

    def problems(self) -> list[str]:
        """Physical sanity of the coefficients: positive weight, mass matrix positive definite."""
        out = []
        if not (self.W > 0 and self.g > 0):
            out.append(f"W = {self.W} N and g = {self.g} m/s2 must be > 0")
        if not (self.Iy > 0 and self.Iz > 0):
            out.append(f"Iy = {self.Iy}, Iz = {self.Iz} kg.m2 must be > 0")
        try:
            M = np.array(mass_matrix(self))
            ev = np.linalg.eigvalsh(0.5 * (M + M.T))
            if not np.all(ev > 0):
                out.append(f"mass matrix M = M_RB + M_A is not positive definite (eigenvalues {ev})")
        except Exception as exc:  # pragma: no cover - numpy always present
            out.append(f"mass matrix check failed: {exc}")
        return out


def mass_matrix(p: VehicleParams) -> list[list[float]]:
    """M = M_RB + M_A (5x5, rows/cols u v w q r), FMU-CONTRACT §5, Prestero (2001) eqs. reduced to 5-DOF."""
    m = p.W / p.g
    return [
        [m - p.X_udot, 0.0, 0.0, m * p.z_G, 0.0],
        [0.0, m - p.Y_vdot, 0.0, 0.0, -p.Y_rdot],
        [0.0, 0.0, m - p.Z_wdot, -p.Z_qdot, 0.0],
        [m * p.z_G, 0.0, -p.M_wdot, p.Iy - p.M_qdot, 0.0],
        [0.0, -p.N_vdot, 0.0, 0.0, p.Iz - p.N_rdot],
    ]


def _inv5(M):
    return [list(map(float, row)) for row in np.linalg.inv(np.array(M, dtype=float))]


# ----------------------------------------------------------------------------- kinematics (SPEC §1)

def j_apply(eta, nu):
    """eta_dot = J(eta) nu (SPEC §1). eta in m/rad, nu in m/s, rad/s; returns m/s, rad/s."""
    th, ps = eta[3], eta[4]
    ct, st, cp, sp = math.cos(th), math.sin(th), math.cos(ps), math.sin(ps)
    u, v, w, q, r = nu
    return [
        cp * ct * u - sp * v + cp * st * w,
        sp * ct * u + cp * v + sp * st * w,
        -st * u + ct * w,
        q,
        r / ct,
    ]


eta_dot = j_apply


def jinv_apply(eta, a):
    """J(eta)^-1 a = blockdiag(R^T, diag(1, cos theta)) a (SPEC §1)."""
    th, ps = eta[3], eta[4]
    ct, st, cp, sp = math.cos(th), math.sin(th), math.cos(ps), math.sin(ps)
    a1, a2, a3, a4, a5 = a
    return [
        cp * ct * a1 + sp * ct * a2 - st * a3,
        -sp * a1 + cp * a2,
        cp * st * a1 + sp * st * a2 + ct * a3,
        a4,
        ct * a5,
    ]


def jdot_nu(eta, nu):
    """J_dot(eta, nu) nu = [R (omega_e x nu1); 0; q r sin(theta)/cos^2(theta)], omega_e = (-r tan(theta), q, r).

    SPEC §1 (verified symbolically). Units m/s2, rad/s2.
    """
    th, ps = eta[3], eta[4]
    ct, st, cp, sp = math.cos(th), math.sin(th), math.cos(ps), math.sin(ps)
    u, v, w, q, r = nu
    ox, oy, oz = -r * st / ct, q, r
    # omega_e x nu1
    cx = oy * w - oz * v
    cy = oz * u - ox * w
    cz = ox * v - oy * u
    return [
        cp * ct * cx - sp * cy + cp * st * cz,
        sp * ct * cx + cp * cy + sp * st * cz,
        -st * cx + ct * cz,
        0.0,
        q * r * st / (ct * ct),
    ]


def current_body(eta, nu, speed, direction):
    """Body-frame current nu_c = [R^T V_c; 0; 0] and its derivative nu_c_dot = [-omega_e x (R^T V_c); 0; 0].

    V_c = speed * [cos(direction), sin(direction), 0] in NED (direction it flows toward, from north).
    SPEC §1 (verified). Returns (uc, vc, wc, ucd, vcd, wcd) in m/s and m/s2.
    """
    if speed == 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    th, ps = eta[3], eta[4]
    ct, st, cp, sp = math.cos(th), math.sin(th), math.cos(ps), math.sin(ps)
    vn, ve = speed * math.cos(direction), speed * math.sin(direction)
    uc = cp * ct * vn + sp * ct * ve
    vc = -sp * vn + cp * ve
    wc = cp * st * vn + sp * st * ve
    q, r = nu[3], nu[4]
    ox, oy, oz = -r * st / ct, q, r
    # -(omega_e x c)
    ucd = -(oy * wc - oz * vc)
    vcd = -(oz * uc - ox * wc)
    wcd = -(ox * vc - oy * uc)
    return uc, vc, wc, ucd, vcd, wcd


def nu_dot_desired(eta, nu, U):
    """nu_dot_des = J^-1 (U - J_dot nu): body acceleration that gives eta_ddot = U (SPEC §1)."""
    jd = jdot_nu(eta, nu)
    return jinv_apply(eta, [U[i] - jd[i] for i in range(5)])


class Vehicle:
    """One vehicle model: forces, ODE right-hand side and the exact inverse (SPEC §1, [S-7]).

    ``forces``, ``derivatives``, ``applied_U`` and ``rk4_step_reference`` are the readable forms
    on lists; ``rk4_step`` and ``inverse`` (the hot paths of the plant and controller FMUs) are
    scalar rewrites of the same expressions, evaluated in the same order, so they return
    bit-identical results (tests/test_vehicle.py checks it).
    """

    def __init__(self, params: VehicleParams | None = None):
        self.p = params or VehicleParams()
        self.m = self.p.W / self.p.g
        self.M = mass_matrix(self.p)
        self.Minv = _inv5(self.M)
        self._rhs = _make_rhs(self.p, self.m, self.Minv)
        self._inv = _make_inverse(self.p, self.m, self.M)

    # F(nu_r, theta): everything of the force balance except tau (module docstring)
    def forces(self, nu_r, theta):
        """F(nu_r, theta) in N, N.m: M nu_r_dot = tau + F. Module docstring lists the terms."""
        p, m = self.p, self.m
        u, v, w, q, r = nu_r
        st, ct = math.sin(theta), math.cos(theta)
        WB = p.W - p.B
        return [
            p.X_uu * u * abs(u) + (p.X_wq - m) * w * q + p.X_qq * q * q + (p.X_vr + m) * v * r
            + p.X_rr * r * r - WB * st,
            p.Y_vv * v * abs(v) + p.Y_rr * r * abs(r) + (p.Y_ur - m) * u * r + p.Y_uv * u * v
            - m * p.z_G * q * r,
            p.Z_ww * w * abs(w) + p.Z_qq * q * abs(q) + (p.Z_uq + m) * u * q + p.Z_uw * u * w
            + m * p.z_G * q * q + WB * ct,
            p.M_ww * w * abs(w) + p.M_qq * q * abs(q) + p.M_uq * u * q + p.M_uw * u * w
            + m * p.z_G * (v * r - w * q) - (p.z_G * p.W - p.z_B * p.B) * st,
            p.N_vv * v * abs(v) + p.N_rr * r * abs(r) + p.N_ur * u * r + p.N_uv * u * v,
        ]

    def derivatives(self, eta, nu, tau, dist, cur_speed, cur_dir):
        """Right-hand side of the plant ODE: (eta_dot, nu_dot). SPEC §1, FMU-CONTRACT §1.

        tau in N/N.m (already saturated), dist = U_d in m/s2, rad/s2 added to eta_ddot.
        """
        uc, vc, wc, ucd, vcd, wcd = current_body(eta, nu, cur_speed, cur_dir)
        nu_r = [nu[0] - uc, nu[1] - vc, nu[2] - wc, nu[3], nu[4]]
        F = self.forces(nu_r, eta[3])
        rhs = [tau[i] + F[i] for i in range(5)]
        Mi = self.Minv
        nrd = [Mi[i][0] * rhs[0] + Mi[i][1] * rhs[1] + Mi[i][2] * rhs[2] + Mi[i][3] * rhs[3]
               + Mi[i][4] * rhs[4] for i in range(5)]
        nrd[0] += ucd
        nrd[1] += vcd
        nrd[2] += wcd
        if dist[0] or dist[1] or dist[2] or dist[3] or dist[4]:
            jd = jinv_apply(eta, dist)
            for i in range(5):
                nrd[i] += jd[i]
        return j_apply(eta, nu), nrd

    def inverse(self, eta, nu, U, cur_speed=0.0, cur_dir=0.0):
        """Exact feedback-linearization inverse tau(eta, nu, U) (SPEC §1 [S-7]):

        tau = M (nu_dot_des - nu_c_dot) - F(nu_r, theta),  nu_dot_des = J^-1 (U - J_dot nu).
        U in m/s2, rad/s2; returns tau in N, N.m (a new list).  cur_speed = 0 is the 'current
        unknown' inverse.  Scalar form of :meth:`inverse_reference` (bit-identical).
        """
        return self._inv(eta, nu, U, cur_speed, cur_dir)

    def inverse_reference(self, eta, nu, U, cur_speed=0.0, cur_dir=0.0):
        """:meth:`inverse` written with the list helpers (the readable form, for tests)."""
        nd = nu_dot_desired(eta, nu, U)
        uc, vc, wc, ucd, vcd, wcd = current_body(eta, nu, cur_speed, cur_dir)
        nd[0] -= ucd
        nd[1] -= vcd
        nd[2] -= wcd
        nu_r = [nu[0] - uc, nu[1] - vc, nu[2] - wc, nu[3], nu[4]]
        F = self.forces(nu_r, eta[3])
        M = self.M
        return [M[i][0] * nd[0] + M[i][1] * nd[1] + M[i][2] * nd[2] + M[i][3] * nd[3]
                + M[i][4] * nd[4] - F[i] for i in range(5)]

    def inverse_inertia(self, eta, nu, U):
        """Inertia-only inverse (SPEC §12.2, ``inverse_model = 'inertia'``):

        tau = M nu_dot_des,  nu_dot_des = J^-1 (U - J_dot nu)   (rigid body + added mass only).

        Coriolis, damping, lift, restoring forces and the current are not compensated: they are
        part of the U_d that the observer estimates.  U in m/s2, rad/s2; returns tau (a new list).
        """
        nd = nu_dot_desired(eta, nu, U)
        M = self.M
        return [M[i][0] * nd[0] + M[i][1] * nd[1] + M[i][2] * nd[2] + M[i][3] * nd[3]
                + M[i][4] * nd[4] for i in range(5)]

    def applied_U_inertia(self, eta, nu, tau):
        """U that tau produces in the inertia-only model: J M^-1 tau + J_dot nu (SPEC §12.2;
        the observer input after saturation with ``inverse_model = 'inertia'``)."""
        Mi = self.Minv
        nd = [Mi[i][0] * tau[0] + Mi[i][1] * tau[1] + Mi[i][2] * tau[2] + Mi[i][3] * tau[3]
              + Mi[i][4] * tau[4] for i in range(5)]
        a = j_apply(eta, nd)
        jd = jdot_nu(eta, nu)
        return [a[i] + jd[i] for i in range(5)]

    def applied_U(self, eta, nu, tau, cur_speed=0.0, cur_dir=0.0):
        """U actually produced by tau (after saturation): J nu_dot + J_dot nu (SPEC §1, observer input)."""
        _, nd = self.derivatives(eta, nu, tau, (0.0, 0.0, 0.0, 0.0, 0.0), cur_speed, cur_dir)
        a = j_apply(eta, nd)
        jd = jdot_nu(eta, nu)
        return [a[i] + jd[i] for i in range(5)]

    def rk4_step(self, eta, nu, tau, dist, cur_speed, cur_dir, h):
        """One classical RK4 step of length h (s) with inputs held (ZOH). Returns (eta, nu),
        two new lists.  Scalar form of :meth:`rk4_step_reference` (bit-identical)."""
        x, y, z, th, ps = eta
        u, v, w, q, r = nu
        t0, t1, t2, t3, t4 = tau
        d0, d1, d2, d3, d4 = dist
        has_dist = bool(d0 or d1 or d2 or d3 or d4)
        if cur_speed == 0.0:
            vn = ve = None
        else:
            vn, ve = cur_speed * math.cos(cur_dir), cur_speed * math.sin(cur_dir)
        f = self._rhs
        a0, a1, a2, a3, a4, b0, b1, b2, b3, b4 = f(th, ps, u, v, w, q, r, t0, t1, t2, t3, t4,
                                                   has_dist, d0, d1, d2, d3, d4, vn, ve)
        h2 = 0.5 * h
        c0, c1, c2, c3, c4, e0, e1, e2, e3, e4 = f(
            th + h2 * a3, ps + h2 * a4, u + h2 * b0, v + h2 * b1, w + h2 * b2, q + h2 * b3,
            r + h2 * b4, t0, t1, t2, t3, t4, has_dist, d0, d1, d2, d3, d4, vn, ve)
        g0, g1, g2, g3, g4, k0, k1, k2, k3, k4 = f(
            th + h2 * c3, ps + h2 * c4, u + h2 * e0, v + h2 * e1, w + h2 * e2, q + h2 * e3,
            r + h2 * e4, t0, t1, t2, t3, t4, has_dist, d0, d1, d2, d3, d4, vn, ve)
        l0, l1, l2, l3, l4, m0, m1, m2, m3, m4 = f(
            th + h * g3, ps + h * g4, u + h * k0, v + h * k1, w + h * k2, q + h * k3,
            r + h * k4, t0, t1, t2, t3, t4, has_dist, d0, d1, d2, d3, d4, vn, ve)
        h6 = h / 6.0
        return ([x + h6 * (a0 + 2.0 * c0 + 2.0 * g0 + l0),
                 y + h6 * (a1 + 2.0 * c1 + 2.0 * g1 + l1),
                 z + h6 * (a2 + 2.0 * c2 + 2.0 * g2 + l2),
                 th + h6 * (a3 + 2.0 * c3 + 2.0 * g3 + l3),
                 ps + h6 * (a4 + 2.0 * c4 + 2.0 * g4 + l4)],
                [u + h6 * (b0 + 2.0 * e0 + 2.0 * k0 + m0),
                 v + h6 * (b1 + 2.0 * e1 + 2.0 * k1 + m1),
                 w + h6 * (b2 + 2.0 * e2 + 2.0 * k2 + m2),
                 q + h6 * (b3 + 2.0 * e3 + 2.0 * k3 + m3),
                 r + h6 * (b4 + 2.0 * e4 + 2.0 * k4 + m4)])

    def rk4_step_reference(self, eta, nu, tau, dist, cur_speed, cur_dir, h):
        """:meth:`rk4_step` written with :meth:`derivatives` on lists (the readable form)."""
        f = self.derivatives
        k1e, k1n = f(eta, nu, tau, dist, cur_speed, cur_dir)
        h2 = 0.5 * h
        e2 = [eta[i] + h2 * k1e[i] for i in range(5)]
        n2 = [nu[i] + h2 * k1n[i] for i in range(5)]
        k2e, k2n = f(e2, n2, tau, dist, cur_speed, cur_dir)
        e3 = [eta[i] + h2 * k2e[i] for i in range(5)]
        n3 = [nu[i] + h2 * k2n[i] for i in range(5)]
        k3e, k3n = f(e3, n3, tau, dist, cur_speed, cur_dir)
        e4 = [eta[i] + h * k3e[i] for i in range(5)]
        n4 = [nu[i] + h * k3n[i] for i in range(5)]
        k4e, k4n = f(e4, n4, tau, dist, cur_speed, cur_dir)
        h6 = h / 6.0
        return ([eta[i] + h6 * (k1e[i] + 2.0 * k2e[i] + 2.0 * k3e[i] + k4e[i]) for i in range(5)],
                [nu[i] + h6 * (k1n[i] + 2.0 * k2n[i] + 2.0 * k3n[i] + k4n[i]) for i in range(5)])

    def held_input_rate(self, eta, nu, tau, dist, cur_speed=0.0, cur_dir=0.0, dt=1e-3):
        """Ṁ = d/dt applied_U(x(t), τ) with τ held [m/s³, rad/s³]: the τ-hold term of the band
        prediction (orchestrator/floor_model.py; an addition to SPEC §12.1, which has U_d only).

        The controller's inverse makes applied_U(x_k, τ_k) = U_k at the sample; inside the step
        the plant's state moves while τ_k stays, so η̈(t) − U_d(t) = U_k + (t − t_k)·Ṁ + O(h²):
        the observer sees ½h·Ṁ more disturbance than U_d (floor_model). Central difference of
        :meth:`applied_U` along the state's direction of motion ẋ = :meth:`derivatives`
        (``dt`` [s] along it; the error is O(dt²))."""
        ed, nd = self.derivatives(eta, nu, tau, dist, cur_speed, cur_dir)
        ep = [eta[i] + dt * ed[i] for i in range(5)]
        npl = [nu[i] + dt * nd[i] for i in range(5)]
        em = [eta[i] - dt * ed[i] for i in range(5)]
        nm = [nu[i] - dt * nd[i] for i in range(5)]
        ap = self.applied_U(ep, npl, tau, cur_speed, cur_dir)
        am = self.applied_U(em, nm, tau, cur_speed, cur_dir)
        return [(ap[i] - am[i]) / (2.0 * dt) for i in range(5)]


# ----------------------------------------------------------------------------- scalar hot paths
# The closures below evaluate exactly the expressions of current_body, forces, derivatives,
# jinv_apply, j_apply, jdot_nu and nu_dot_desired above, term by term in the same order (Python
# evaluates a + b + c left to right, so a constant factor may be hoisted only where it is the
# leading factor of a product), with the coefficients bound once per vehicle.

def _force_coefficients(p: VehicleParams, m: float):
    return (p.X_uu, p.X_wq - m, p.X_qq, p.X_vr + m, p.X_rr, p.W - p.B,
            p.Y_vv, p.Y_rr, p.Y_ur - m, p.Y_uv, m * p.z_G,
            p.Z_ww, p.Z_qq, p.Z_uq + m, p.Z_uw,
            p.M_ww, p.M_qq, p.M_uq, p.M_uw, p.z_G * p.W - p.z_B * p.B,
            p.N_vv, p.N_rr, p.N_ur, p.N_uv)


def _make_rhs(p: VehicleParams, m: float, Minv):
    """f(th, ps, u, v, w, q, r, tau0..4, has_dist, dist0..4, vn, ve) -> the 10 derivatives
    (eta_dot, nu_dot) of :meth:`Vehicle.derivatives`; vn is None for no current, else the NED
    current (speed cos(direction), speed sin(direction))."""
    (Xuu, Xwq, Xqq, Xvr, Xrr, WB, Yvv, Yrr, Yur, Yuv, mzG, Zww, Zqq, Zuq, Zuw,
     Mww, Mqq, Muq, Muw, BG, Nvv, Nrr, Nur, Nuv) = _force_coefficients(p, m)
    ((i00, i01, i02, i03, i04), (i10, i11, i12, i13, i14), (i20, i21, i22, i23, i24),
     (i30, i31, i32, i33, i34), (i40, i41, i42, i43, i44)) = Minv
    cos, sin = math.cos, math.sin

    def rhs(th, ps, u, v, w, q, r, t0, t1, t2, t3, t4, has_dist, d0, d1, d2, d3, d4, vn, ve):
        ct, st, cp, sp = cos(th), sin(th), cos(ps), sin(ps)
        if vn is None:
            uc = vc = wc = ucd = vcd = wcd = 0.0
        else:
            uc = cp * ct * vn + sp * ct * ve
            vc = -sp * vn + cp * ve
            wc = cp * st * vn + sp * st * ve
            ox = -r * st / ct
            ucd = -(q * wc - r * vc)
            vcd = -(r * uc - ox * wc)
            wcd = -(ox * vc - q * uc)
        ur, vr, wr = u - uc, v - vc, w - wc
        # forces(nu_r, th): the relative velocities; q and r are not shifted by the current
        r0 = t0 + (Xuu * ur * abs(ur) + Xwq * wr * q + Xqq * q * q + Xvr * vr * r
                   + Xrr * r * r - WB * st)
        r1 = t1 + (Yvv * vr * abs(vr) + Yrr * r * abs(r) + Yur * ur * r + Yuv * ur * vr
                   - mzG * q * r)
        r2 = t2 + (Zww * wr * abs(wr) + Zqq * q * abs(q) + Zuq * ur * q + Zuw * ur * wr
                   + mzG * q * q + WB * ct)
        r3 = t3 + (Mww * wr * abs(wr) + Mqq * q * abs(q) + Muq * ur * q + Muw * ur * wr
                   + mzG * (vr * r - wr * q) - BG * st)
        r4 = t4 + (Nvv * vr * abs(vr) + Nrr * r * abs(r) + Nur * ur * r + Nuv * ur * vr)
        n0 = i00 * r0 + i01 * r1 + i02 * r2 + i03 * r3 + i04 * r4
        n1 = i10 * r0 + i11 * r1 + i12 * r2 + i13 * r3 + i14 * r4
        n2 = i20 * r0 + i21 * r1 + i22 * r2 + i23 * r3 + i24 * r4
        n3 = i30 * r0 + i31 * r1 + i32 * r2 + i33 * r3 + i34 * r4
        n4 = i40 * r0 + i41 * r1 + i42 * r2 + i43 * r3 + i44 * r4
        n0 += ucd
        n1 += vcd
        n2 += wcd
        if has_dist:
            n0 += cp * ct * d0 + sp * ct * d1 - st * d2
            n1 += -sp * d0 + cp * d1
            n2 += cp * st * d0 + sp * st * d1 + ct * d2
            n3 += d3
            n4 += ct * d4
        return (cp * ct * u - sp * v + cp * st * w,
                sp * ct * u + cp * v + sp * st * w,
                -st * u + ct * w,
                q,
                r / ct,
                n0, n1, n2, n3, n4)

    return rhs


def _make_inverse(p: VehicleParams, m: float, M):
    """f(eta, nu, U, speed, direction) -> tau of :meth:`Vehicle.inverse_reference`."""
    (Xuu, Xwq, Xqq, Xvr, Xrr, WB, Yvv, Yrr, Yur, Yuv, mzG, Zww, Zqq, Zuq, Zuw,
     Mww, Mqq, Muq, Muw, BG, Nvv, Nrr, Nur, Nuv) = _force_coefficients(p, m)
    ((m00, m01, m02, m03, m04), (m10, m11, m12, m13, m14), (m20, m21, m22, m23, m24),
     (m30, m31, m32, m33, m34), (m40, m41, m42, m43, m44)) = M
    cos, sin = math.cos, math.sin

    def inverse(eta, nu, U, speed, direction):
        th, ps = eta[3], eta[4]
        ct, st, cp, sp = cos(th), sin(th), cos(ps), sin(ps)
        u, v, w, q, r = nu
        U0, U1, U2, U3, U4 = U
        # jdot_nu(eta, nu)
        ox = -r * st / ct
        cx = q * w - r * v
        cy = r * u - ox * w
        cz = ox * v - q * u
        j0 = cp * ct * cx - sp * cy + cp * st * cz
        j1 = sp * ct * cx + cp * cy + sp * st * cz
        j2 = -st * cx + ct * cz
        j4 = q * r * st / (ct * ct)
        # nu_dot_desired = J^-1 (U - J_dot nu)
        a0, a1, a2, a3, a4 = U0 - j0, U1 - j1, U2 - j2, U3 - 0.0, U4 - j4
        nd0 = cp * ct * a0 + sp * ct * a1 - st * a2
        nd1 = -sp * a0 + cp * a1
        nd2 = cp * st * a0 + sp * st * a1 + ct * a2
        nd3 = a3
        nd4 = ct * a4
        # current_body
        if speed == 0.0:
            uc = vc = wc = ucd = vcd = wcd = 0.0
        else:
            vn, ve = speed * cos(direction), speed * sin(direction)
            uc = cp * ct * vn + sp * ct * ve
            vc = -sp * vn + cp * ve
            wc = cp * st * vn + sp * st * ve
            oxc = ox
            ucd = -(q * wc - r * vc)
            vcd = -(r * uc - oxc * wc)
            wcd = -(oxc * vc - q * uc)
        nd0 -= ucd
        nd1 -= vcd
        nd2 -= wcd
        ur, vr, wr = u - uc, v - vc, w - wc
        F0 = (Xuu * ur * abs(ur) + Xwq * wr * q + Xqq * q * q + Xvr * vr * r + Xrr * r * r
              - WB * st)
        F1 = Yvv * vr * abs(vr) + Yrr * r * abs(r) + Yur * ur * r + Yuv * ur * vr - mzG * q * r
        F2 = (Zww * wr * abs(wr) + Zqq * q * abs(q) + Zuq * ur * q + Zuw * ur * wr
              + mzG * q * q + WB * ct)
        F3 = (Mww * wr * abs(wr) + Mqq * q * abs(q) + Muq * ur * q + Muw * ur * wr
              + mzG * (vr * r - wr * q) - BG * st)
        F4 = Nvv * vr * abs(vr) + Nrr * r * abs(r) + Nur * ur * r + Nuv * ur * vr
        return [m00 * nd0 + m01 * nd1 + m02 * nd2 + m03 * nd3 + m04 * nd4 - F0,
                m10 * nd0 + m11 * nd1 + m12 * nd2 + m13 * nd3 + m14 * nd4 - F1,
                m20 * nd0 + m21 * nd1 + m22 * nd2 + m23 * nd3 + m24 * nd4 - F2,
                m30 * nd0 + m31 * nd1 + m32 * nd2 + m33 * nd3 + m34 * nd4 - F3,
                m40 * nd0 + m41 * nd1 + m42 * nd2 + m43 * nd3 + m44 * nd4 - F4]

    return inverse
