"""Performance functions ρ(t) — SPEC §3 and the §11 oracles."""
import math
import warnings

import pytest

from pppauv_cosim.fmu_src.pppmath import performance
from pppauv_cosim.fmu_src.pppmath.performance import (ExponentialPerformance, ImprovedPerformance,
                                         make_performance)

REL = 1e-9


def close(a, b, rel=REL, abs_=0.0):
    return a == pytest.approx(b, rel=rel, abs=abs_)


PAPER = dict(rho0=0.15, rho_tf=5e-5, sigma=0.1, t_f=80.0)

# SPEC §11 improved-ρ table: t, ρ, ρ̇, ρ̈, ρ_exp
TABLE = [
    (0.0, 1.5000000000e-1, -1.5131978189e-2, 1.5158873794e-3, 1.5000000000e-1),
    (10.0, 5.4446240581e-2, -5.5498791282e-3, 5.5762579413e-4, 5.5213522204e-2),
    (40.0, 2.2059854489e-3, -2.5571852764e-4, 2.7473659201e-5, 2.7964300514e-3),
    (79.0, 5.0009025908e-5, -2.7306440508e-8, 5.5536646906e-8, 1.0559299389e-4),
    (80.0, 5.0e-5, 0.0, 0.0, 1.0030262105e-4),
]


def test_coefficients_paper():
    p = ImprovedPerformance(**PAPER)
    # the SPEC prints 11 significant digits; compare to that precision
    assert close(p.k0, 5.0929581789, rel=1e-10)
    assert close(p.k1, -1.3197818924e-3, rel=1e-10)
    assert close(p.k2, 1.3189328853e-3, rel=1e-10)
    assert close(p.k3, -2.5897186645e-4, rel=1e-10)
    assert close(p.k4, 1.5157875376e-1, rel=1e-10)


@pytest.mark.parametrize("t,rho,rho_dot,rho_ddot,rho_exp", TABLE)
def test_rho_table(t, rho, rho_dot, rho_ddot, rho_exp):
    p = ImprovedPerformance(**PAPER)
    r, rd, rdd = p.eval(t)
    assert close(r, rho)
    assert close(rd, rho_dot, abs_=1e-15)
    assert close(rdd, rho_ddot, abs_=1e-15)
    pe = ExponentialPerformance(0.15, 5e-5, 0.1)
    assert close(pe.eval(t)[0], rho_exp)


def test_second_case():
    p = ImprovedPerformance(16.0, 0.05, 0.1, 80.0)
    assert close(p.eval(0.0)[0], 16.0)
    assert close(p.eval(10.0)[0], 5.8360622692)
    assert close(p.eval(40.0)[0], 0.27932956259)
    assert close(p.eval(80.0)[0], 0.05)


def test_boundary_conditions_and_ranges():
    p = ImprovedPerformance(**PAPER)
    assert p.eval(-5.0) == p.eval(0.0)           # t < 0 treated as 0
    assert p.eval(80.0 + 1e-9) == (5e-5, 0.0, 0.0)
    assert p.eval(1e6) == (5e-5, 0.0, 0.0)
    # C² at t_f: derivatives approach 0 from the left
    r, rd, rdd = p.eval(80.0 - 1e-6)
    assert abs(rd) < 1e-15 and abs(rdd) < 1e-12
    # monotone and clamped on a grid
    prev = math.inf
    for k in range(0, 8001):
        r, rd, _ = p.eval(k * 0.01)
        assert r >= 5e-5 and rd <= 0.0 and r <= prev
        prev = r


@pytest.mark.parametrize("sigma", [1e-3, 1e-2, 0.1, 1.0, 10.0])
@pytest.mark.parametrize("t_f", [1.0, 80.0, 1000.0])
def test_monotone_grid(sigma, t_f):
    """SPEC §3: ρ̇ < 0 on [0, t_f) for every σ, t_f > 0; ρ(0) = ρ0, ρ(t_f) = ρ_tf."""
    if sigma * t_f < performance.C_MIN:
        pytest.skip("ill-conditioned, covered by the warning test")
    p = ImprovedPerformance(1.0, 0.01, sigma, t_f)
    assert close(p.eval(0.0)[0], 1.0, rel=1e-9)
    assert close(p.eval(t_f)[0], 0.01, rel=1e-6)
    prev = math.inf
    for k in range(200):
        r, rd, _ = p.eval(t_f * k / 200.0)
        # strictly decreasing in exact arithmetic; for c ≫ 1 late values round to ρ_tf, ρ̇ to 0
        assert rd <= 0.0 and r >= 0.01 and r <= prev
        if sigma * t_f <= 50.0:
            assert rd < 0.0
        prev = r


def test_expm1_stable_small_c():
    # c = 2e-3: the naive denominator 1 − (1+k0+k0²)E loses ~3 digits; the stable one keeps ρ(0) exact
    p = ImprovedPerformance(0.15, 0.05, 1e-4, 20.0)
    assert close(p.eval(0.0)[0], 0.15, rel=1e-9)
    assert close(p.eval(20.0)[0], 0.05, rel=1e-9)


def test_small_c_warns():
    with pytest.warns(RuntimeWarning, match="sigma\\*t_f"):
        ImprovedPerformance(0.15, 0.05, 1e-6, 10.0)


def test_large_c_tends_to_exponential():
    p = ImprovedPerformance(1.0, 0.1, 1.0, 300.0)   # c = 300
    assert close(p.k4, 0.9, rel=1e-12)
    assert close(p.k1, 0.1, rel=1e-9)


def test_invalid_parameters():
    for kw in (dict(sigma=0.0), dict(t_f=-1.0), dict(rho_tf=0.0), dict(rho0=1e-5)):
        args = dict(PAPER)
        args.update(kw)
        with pytest.raises(ValueError):
            ImprovedPerformance(**args)
    with pytest.raises(ValueError):
        ExponentialPerformance(0.1, 0.2, 0.1)


def test_exponential_derivatives():
    pe = ExponentialPerformance(0.15, 5e-5, 0.1)
    r, rd, rdd = pe.eval(10.0)
    h = 1e-4
    assert close(rd, (pe.eval(10 + h)[0] - pe.eval(10 - h)[0]) / (2 * h), rel=1e-7)
    assert close(rdd, (pe.eval(10 + h)[1] - pe.eval(10 - h)[1]) / (2 * h), rel=1e-7)


def test_improved_derivatives_fd():
    p = ImprovedPerformance(**PAPER)
    for t in (1.0, 33.0, 70.0):
        h = 1e-4
        assert close(p.eval(t)[1], (p.eval(t + h)[0] - p.eval(t - h)[0]) / (2 * h), rel=1e-6)
        assert close(p.eval(t)[2], (p.eval(t + h)[1] - p.eval(t - h)[1]) / (2 * h), rel=1e-6)


def test_factory():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        a = make_performance("improved", 0.15, 5e-5, 0.1, 80.0)
        b = make_performance("exponential", 0.15, 5e-5, 0.1, 80.0)
    assert isinstance(a, ImprovedPerformance) and isinstance(b, ExponentialPerformance)
    assert a.eval(10.0) == ImprovedPerformance(**PAPER).eval(10.0)
    with pytest.raises(ValueError, match="kind"):
        make_performance("linear", 0.15, 5e-5, 0.1, 80.0)
