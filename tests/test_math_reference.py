"""Reference trajectory and formation geometry — SPEC §2 and the §11 formation oracles."""
import math

import pytest

from pppauv_cosim.fmu_src.pppmath.reference import HelixPath, formation_reference, slot_offset, wrap_angle

W = 2 * math.pi / 1000.0

# SPEC §11 formation references at t = 0 (printed with 6 decimals or 6 significant digits)
F1 = ([56.464466, -3.535534, 0, -0.084195, 1.508263], [0.022214, 0.354777, 0.03, 0, 0.006283],
      [-0.00222913, 0.00013958, 0, 0, 0])
LEADER = ([60, 0, 0, -0.079410, math.pi / 2], [0, 0.376991, 0.03, 0, 0.006283],
          [-0.00236871, 0, 0, 0, 0])


def _cmp(got, ref, abs_):
    assert len(got) == 5
    for g, r in zip(got, ref):
        assert g == pytest.approx(r, abs=abs_), (got, ref)


@pytest.mark.parametrize("side,ref", [(1, F1), (0, LEADER)])
def test_formation_t0(side, ref):
    a, b = slot_offset(5.0, math.pi / 4, side)
    z1d, z2d, zdd = formation_reference(0.0, HelixPath(), a, b)
    _cmp(z1d, ref[0], 5e-7)
    _cmp(z2d, ref[1], 5e-7)
    _cmp(zdd, ref[2], 5e-9)


def test_slot_table():
    """SPEC §2 table: (a, b), R_i, χ_i, θ_d for F1, F2, leader."""
    rows = [(1, (-3.535534, 3.535534), 56.575047, -0.062534, -0.084195),
            (-1, (-3.535534, -3.535534), 63.633828, -0.055589, -0.074893),
            (0, (0.0, 0.0), 60.0, 0.0, -0.079410)]
    P = HelixPath()
    for side, ab, R, chi, th in rows:
        a, b = slot_offset(5.0, math.pi / 4, side)
        assert (a, b) == pytest.approx(ab, abs=5e-7)
        assert math.hypot(60 - b, a) == pytest.approx(R, abs=5e-7)
        assert math.atan2(a, 60 - b) == pytest.approx(chi, abs=5e-7)
        R, chi = math.hypot(60 - b, a), math.atan2(a, 60 - b)     # unrounded
        for t in (0.0, 137.0, 612.5):
            z1d, z2d, zdd = formation_reference(t, P, a, b)
            # closed form of the circle: radius R_i, phase χ_i
            assert z1d[0] == pytest.approx(R * math.cos(W * t + chi), abs=1e-12)
            assert z1d[1] == pytest.approx(R * math.sin(W * t + chi), abs=1e-12)
            assert z1d[3] == pytest.approx(th, abs=5e-7)
            assert z1d[4] == pytest.approx(W * t + chi + math.pi / 2, abs=1e-13)   # continuous ψ_d
            assert z2d[3] == pytest.approx(0.0, abs=1e-15) and zdd[3] == pytest.approx(0.0, abs=1e-15)
            assert z2d[4] == pytest.approx(W, rel=1e-12) and zdd[4] == pytest.approx(0.0, abs=1e-15)
            assert zdd[0] == pytest.approx(-W * W * z1d[0], rel=1e-12)
            assert zdd[1] == pytest.approx(-W * W * z1d[1], rel=1e-9, abs=1e-15)
            assert z2d[2] == 0.03 and zdd[2] == 0.0


def test_psi_continuous_over_laps():
    P = HelixPath()
    a, b = slot_offset(5.0, math.pi / 4, -1)
    prev = None
    for k in range(0, 3001):
        t = k * 0.5
        psi = formation_reference(t, P, a, b)[0][4]
        if prev is not None:
            assert abs(psi - prev - W * 0.5) < 1e-9
        prev = psi
    assert prev > 2 * math.pi * 1.4


def test_slot_offset():
    assert slot_offset(5.0, math.pi / 4, 0) == (0.0, 0.0)
    a, b = slot_offset(5.0, math.pi / 4, 1)
    assert a < 0 and b > 0
    a2, b2 = slot_offset(5.0, math.pi / 4, -1)
    assert a2 == a and b2 == -b
    with pytest.raises(ValueError):
        slot_offset(5.0, 0.3, 2)


def test_helix_derivatives():
    P = HelixPath(R0=60, period=1000, climb=0.03, x_c=3.0, y_c=-2.0, z_0=1.0)
    assert P.position(0.0) == (63.0, -2.0, 1.0)
    t, h = 77.0, 1e-3
    for k in range(4):
        d0 = P.derivs(t - h)[k]
        d1 = P.derivs(t + h)[k]
        fd = [(x1 - x0) / (2 * h) for x0, x1 in zip(d0, d1)]
        assert list(P.derivs(t)[k + 1]) == pytest.approx(fd, rel=1e-6, abs=1e-12)
    assert P.velocity(t) == P.derivs(t)[1] and P.jerk(t) == P.derivs(t)[3]
    assert P.heading(0.0) == pytest.approx(math.pi / 2)


class _WavyPath:
    """A non-circular test path (varying speed, climb and curvature) exercising the general
    atan2-derivative formulas of SPEC §2, with analytic derivatives up to the snap:
    x = 2t + 10 cos(.05t),  y = 0.5t + 10 sin(.1t),  z = 0.4 sin(.02t)."""

    @staticmethod
    def _dk(t, k):
        def dcos(a):
            return a ** k * math.cos(a * t + k * math.pi / 2)

        def dsin(a):
            return a ** k * math.sin(a * t + k * math.pi / 2)

        def lin(c):
            return c * t if k == 0 else (c if k == 1 else 0.0)
        return (lin(2.0) + 10 * dcos(0.05), lin(0.5) + 10 * dsin(0.1), 0.4 * dsin(0.02))

    def derivs(self, t, order=4):
        return [self._dk(t, k) for k in range(order + 1)]

    def heading(self, t):
        v = self._dk(t, 1)
        return math.atan2(v[1], v[0])


@pytest.mark.parametrize("side", [0, 1, -1])
def test_general_formulas_finite_difference(side):
    P = _WavyPath()
    a, b = slot_offset(5.0, math.pi / 4, side)
    h = 1e-4
    for t in (3.0, 21.0, 48.0):
        z1, z2, z3 = formation_reference(t, P, a, b)
        p1, p2, _ = formation_reference(t + h, P, a, b)
        m1, m2, _ = formation_reference(t - h, P, a, b)
        fd1 = [(x - y) / (2 * h) for x, y in zip(p1, m1)]
        fd2 = [(x - y) / (2 * h) for x, y in zip(p2, m2)]
        assert z2 == pytest.approx(fd1, rel=1e-6, abs=1e-8)
        assert z3 == pytest.approx(fd2, rel=1e-6, abs=1e-8)
        # θ_d, ψ_d from the vehicle's own desired velocity
        assert z1[4] == pytest.approx(P.heading(t) + wrap_angle(math.atan2(z2[1], z2[0]) - P.heading(t)))
        assert z1[3] == pytest.approx(math.atan2(-z2[2], math.hypot(z2[0], z2[1])))


def test_wrap_angle():
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_angle(-0.3) == pytest.approx(-0.3)
