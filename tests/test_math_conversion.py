"""Error conversion G, φ = G⁻¹ and derivatives — SPEC §4 and the §11 oracles."""
import math
import random

import pytest

from pppauv_cosim.fmu_src.pppmath import conversion
from pppauv_cosim.fmu_src.pppmath.conversion import G, G_prime, convert, domain, phi
from pppauv_cosim.fmu_src.pppmath.performance import ImprovedPerformance

REL = 1e-9


def close(a, b, rel=REL, abs_=0.0):
    return a == pytest.approx(b, rel=rel, abs=abs_)


GINV = [
    # delta, pos, w, eps
    (0.0, True, 0.1, -1.0986122887), (0.0, True, 0.25, -0.5493061443), (0.0, True, 0.5, 0.0),
    (0.0, True, 0.75, 0.5493061443), (0.0, True, 0.9, 1.0986122887), (0.0, True, 0.99, 2.2975599251),
    (0.0, False, -0.9, -1.0986122887), (0.0, False, -0.5, 0.0), (0.0, False, -0.1, 1.0986122887),
    (1.0, True, 0.5, 0.5493061443), (1.0, True, 0.9, 1.4722194896),
    (0.5, True, 0.25, 0.0), (0.5, True, 0.75, 0.8047189562),
]


@pytest.mark.parametrize("delta,pos,w,eps", GINV)
def test_ginv_table(delta, pos, w, eps):
    # the SPEC prints 11 significant digits
    assert close(phi(w, delta, pos), eps, rel=1e-10, abs_=1e-15)
    # and G is its inverse
    assert close(G(eps, delta, pos), w, rel=1e-9, abs_=1e-10)


def test_delta1_is_atanh():
    for w in (-0.99, -0.5, -1e-9, 0.0, 1e-12, 0.3, 0.999):
        assert close(phi(w, 1.0, True), math.atanh(w), rel=1e-14, abs_=1e-300)
        assert close(phi(w, 1.0, False), math.atanh(w), rel=1e-14, abs_=1e-300)
        assert close(G(math.atanh(w), 1.0, True), w, rel=1e-14, abs_=1e-300)


def test_phi_prime_values():
    # δ = 0, w = .5 → 2 ; w = .9 → 5.5555555556
    for w, ref in ((0.5, 2.0), (0.9, 5.5555555556)):
        c = convert(w, 0.0, 1.0, 0.0, 0.0, 0.0, True)
        assert close(c.phi1, ref, rel=1e-10)


def test_G_properties():
    for delta in (0.0, 0.3, 1.0):
        lo, hi = domain(delta, True)
        assert (lo, hi) == (-delta, 1.0)
        assert domain(delta, False) == (-1.0, delta)
        assert close(G(0.0, delta, True), (1 - delta) / 2, abs_=1e-16)
        assert close(G(0.0, delta, False), -(1 - delta) / 2, abs_=1e-16)
        # the SPEC's exponential form, and no overflow at large |ε|
        for eps in (-3.0, -0.2, 0.0, 0.7, 2.5):
            ref = (math.exp(eps) - delta * math.exp(-eps)) / (math.exp(eps) + math.exp(-eps))
            assert close(G(eps, delta, True), ref, rel=1e-14, abs_=1e-16)
            refn = (delta * math.exp(eps) - math.exp(-eps)) / (math.exp(eps) + math.exp(-eps))
            assert close(G(eps, delta, False), refn, rel=1e-14, abs_=1e-16)
            e2 = math.exp(2 * eps)
            assert close(G_prime(eps, delta), 2 * (1 + delta) * e2 / (e2 + 1) ** 2, rel=1e-13)
            # φ′(G(ε)) = 2cosh²ε/(1+δ)
            w = G(eps, delta, True)
            c = convert(w, 0.0, 1.0, 0.0, 0.0, delta, True)
            assert close(c.phi1, 2 * math.cosh(eps) ** 2 / (1 + delta), rel=1e-9)
        assert G(1e3, delta, True) == 1.0 and G(-1e3, delta, False) == -1.0


RHO10 = (5.444624058053e-2, -5.549879128246e-3, 5.576257941310e-4)
STATE_TABLE = [
    # δ, e, ė, w, ε, r, ṙ, ε̇, H
    (0.0, 0.03, -0.004, .5510022304594, .1023604685256, 37.11970926653, 3.518934644332,
     -3.496692283201e-2, -1.828428549267e-2),
    (1.0, 0.03, -0.004, .5510022304594, .6198193405697, 26.37396929314, 1.966299769744,
     -2.484439041333e-2, -1.248821339016e-2),
    (1.0, -0.02, 0.001, -.3673348203063, -.3853386986446, 21.23162798131, 2.508188029026,
     -2.205252450957e-2, -5.040600769391e-4),
    (0.0, -0.02, 0.001, -.3673348203063, .2718337955578, 39.51537211531, 3.167282917182,
     -4.104318862619e-2, 6.207403750791e-4),
]


def test_rho_at_10_matches_conversion_header():
    r = ImprovedPerformance(0.15, 5e-5, 0.1, 80.0).eval(10.0)
    for a, b in zip(r, RHO10):
        assert close(a, b, rel=1e-11)


@pytest.mark.parametrize("row", STATE_TABLE)
def test_conversion_state_table(row):
    delta, e, ed, w, eps, r, rd, epsd, H = row
    rho, rho_d, rho_dd = ImprovedPerformance(0.15, 5e-5, 0.1, 80.0).eval(10.0)
    c = convert(e, ed, rho, rho_d, rho_dd, delta, e >= 0)
    assert close(c.w, w)
    assert close(c.eps, eps)
    assert close(c.r, r)
    assert close(c.r_dot, rd)
    assert close(c.eps_dot, epsd)
    assert close(c.H, H)
    assert c.A + c.B == pytest.approx(1 + delta, rel=1e-15)


def test_paper_H_form_equals_clean_form():
    rng = random.Random(1)
    for _ in range(500):
        delta = rng.choice([0.0, 0.5, 1.0, rng.random()])
        pos = rng.random() < 0.5
        rho = 10 ** rng.uniform(-3, 0)
        rho_d = -rng.uniform(0, 0.1) * rho
        rho_dd = rng.uniform(0, 0.01) * rho
        lo, hi = domain(delta, pos)
        w = lo + (hi - lo) * rng.uniform(0.02, 0.98)
        e = w * rho
        ed = rng.uniform(-1, 1) * rho
        c = convert(e, ed, rho, rho_d, rho_dd, delta, pos)
        Hp = c.r_dot * c.v - c.r * (ed * rho_d / rho + e * rho_dd / rho - e * rho_d ** 2 / rho ** 2)
        assert c.H == pytest.approx(Hp, rel=1e-9, abs=1e-12 * (abs(c.H) + c.r_dot * abs(c.v) + 1))
        assert close(c.phi2 / c.phi1, (c.A - c.B) / (c.A * c.B), rel=1e-9)


def test_derivatives_finite_difference():
    """ε̇ and ε̈ = H + r ë along a smooth trajectory e(t), ρ(t) (SPEC §4)."""
    perf = ImprovedPerformance(0.15, 5e-5, 0.1, 80.0)
    for delta in (0.0, 0.5, 1.0):
        def e_of(t):
            return 0.02 + 0.005 * math.sin(0.3 * t), 0.0015 * math.cos(0.3 * t), -0.00045 * math.sin(0.3 * t)

        def eps_of(t):
            e, ed, _ = e_of(t)
            r = perf.eval(t)
            return convert(e, ed, *r, delta, True)
        t, h = 12.0, 1e-4
        c = eps_of(t)
        e, ed, edd = e_of(t)
        assert close(c.eps_dot, (eps_of(t + h).eps - eps_of(t - h).eps) / (2 * h), rel=1e-6)
        eps_ddot = c.H + c.r * edd
        assert close(eps_ddot, (eps_of(t + h).eps_dot - eps_of(t - h).eps_dot) / (2 * h), rel=1e-5)
        assert close(c.r_dot, (eps_of(t + h).r - eps_of(t - h).r) / (2 * h), rel=1e-6)


def test_domain_errors():
    with pytest.raises(ValueError, match="outside the admissible"):
        phi(1.0, 1.0, True)
    with pytest.raises(ValueError, match="outside the admissible"):
        phi(0.0, 0.0, True)           # δ = 0, e = 0: undefined (SPEC §4)
    with pytest.raises(ValueError, match="outside the admissible"):
        phi(0.1, 0.0, False)
    with pytest.raises(ValueError, match="outside the admissible"):
        convert(0.2, 0.0, 0.1, 0.0, 0.0, 1.0, True)
    with pytest.raises(ValueError, match="rho"):
        convert(0.0, 0.0, 0.0, 0.0, 0.0, 1.0, True)
    assert conversion.Conversion._fields[:11] == (
        "w", "w_dot", "A", "B", "eps", "eps_dot", "r", "r_dot", "H", "phi1", "phi2")
