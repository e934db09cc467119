"""Control laws and sign-carrying powers — SPEC §0, §6 and the §11 oracles."""
import math
import random

import pytest

from pppauv_cosim.fmu_src.pppmath import control_laws as cl
from pppauv_cosim.fmu_src.pppmath.control_laws import (AFTSMCGains, FTSMCGains, NTSMCGains, PPGains, aftsmc,
                                          ftsmc, kappa, ntsmc, pp_iftsmc)
from pppauv_cosim.fmu_src.pppmath.conversion import convert, domain
from pppauv_cosim.fmu_src.pppmath.performance import ImprovedPerformance
from pppauv_cosim.fmu_src.pppmath.sigfun import sig, sig_reg, sgn

REL = 1e-9


def close(a, b, rel=REL, abs_=0.0):
    return a == pytest.approx(b, rel=rel, abs=abs_)


# ---------------------------------------------------------------- sigfun (SPEC §0, §6.1)
def test_sgn_sig():
    assert sgn(0.0) == 0.0 and sgn(-0.0) == 0.0 and sgn(2.0) == 1.0 and sgn(-3.0) == -1.0
    assert sig(0.0, 0.6) == 0.0
    assert close(sig(-8.0, 1 / 3), -2.0, rel=1e-15)       # real odd root
    assert close(sig(0.5, 0.6), 0.5 ** 0.6, rel=1e-15)
    assert close(sig(-0.5, 0.6), -(0.5 ** 0.6), rel=1e-15)


def test_sig_reg_oracle():
    a, mu = 0.6, 0.02
    assert close(sig_reg(0.001, a, mu)[0], 0.006598832249)
    assert close(sig_reg(-0.001, a, mu)[0], -0.006598832249)
    assert close(sig_reg(0.0, a, mu)[1], 6.694467498530)
    assert close(sig_reg(0.3, a, mu)[0], 0.485593374830)
    assert sig_reg(0.0, a, mu)[0] == 0.0


def test_sig_reg_is_C1():
    a, mu = 0.6, 0.02
    for x in (mu, -mu):
        lo = sig_reg(x * (1 - 1e-12), a, mu)
        hi = sig_reg(x * (1 + 1e-12), a, mu)
        assert close(lo[0], hi[0], rel=1e-9) and close(lo[1], hi[1], rel=1e-9)
    # derivative = d/dx value, inside and outside
    for x in (-0.3, -0.01, 0.004, 0.05):
        h = 1e-7
        fd = (sig_reg(x + h, a, mu)[0] - sig_reg(x - h, a, mu)[0]) / (2 * h)
        assert close(sig_reg(x, a, mu)[1], fd, rel=1e-6)


# ---------------------------------------------------------------- κ (P60)
def test_kappa():
    s = 0.7
    ref = 0.12 * math.atan(0.1 * s) + 0.3 * abs(s) * math.asinh(0.1 * s) + 1.0 * s
    assert close(kappa(s, 0.12, 0.3, 1.0, 0.1, 0.1), ref, rel=1e-15)
    assert kappa(-s, 0.12, 0.3, 1.0, 0.1, 0.1) == -kappa(s, 0.12, 0.3, 1.0, 0.1, 0.1)
    assert kappa(0.0, 0.12, 0.3, 1.0, 0.1, 0.1) == 0.0


# ---------------------------------------------------------------- PP-IFTSMC (SPEC §6.1)
def _state(delta):
    rho, rd, rdd = ImprovedPerformance(0.15, 5e-5, 0.1, 80.0).eval(10.0)
    return convert(0.03, -0.004, rho, rd, rdd, delta, True), rho, rd, rdd


@pytest.mark.parametrize("delta,s_ref,U_exact,U_62", [
    (0.0, 2.894978982996e-2, -9.875603444921e-2, -9.882156961346e-2),
    (1.0, .3225910037418, -.1105177680268, -.1105386006819),
])
def test_pp_oracle(delta, s_ref, U_exact, U_62):
    conv, rho, rd, rdd = _state(delta)
    U, s = pp_iftsmc(conv, rho, rd, rdd, delta, 0.001, 0.1, PPGains(), "exact")
    assert close(s, s_ref)
    assert close(U, U_exact)
    U2, s2 = pp_iftsmc(conv, rho, rd, rdd, delta, 0.001, 0.1, PPGains(), "paper62")
    assert close(U2, U_62)
    assert close(s2, s_ref)   # |ε| > μ here: both surfaces coincide


def test_pp_compensation_is_minus_udhat():
    conv, rho, rd, rdd = _state(1.0)
    for variant in ("exact", "paper62"):
        U1, _ = pp_iftsmc(conv, rho, rd, rdd, 1.0, 0.001, 0.1, PPGains(), variant)
        U0, _ = pp_iftsmc(conv, rho, rd, rdd, 1.0, 0.001, 0.0, PPGains(), variant)
        assert close(U0 - U1, 0.1, rel=1e-12)


def test_physical_form_equals_P61():
    """SPEC §6.1: physical form ≡ z̈1d − Ûd + (1/r)[−αε̇ − βς′ε̇ − κ(s) − H], rel ≤ 1e-13."""
    g = PPGains()
    rng = random.Random(7)
    worst = 0.0
    for _ in range(2000):
        delta = rng.choice([0.0, 1.0, rng.random()])
        pos = rng.random() < 0.5
        rho = 10 ** rng.uniform(-3, 0.5)
        rd = -rng.uniform(0, 0.2) * rho
        rdd = rng.uniform(0, 0.02) * rho
        lo, hi = domain(delta, pos)
        w = lo + (hi - lo) * rng.uniform(0.02, 0.98)
        e = w * rho
        ed = rng.uniform(-2, 2) * rho
        z1dd = rng.uniform(-0.01, 0.01)
        ud = rng.uniform(-3, 3)
        c = convert(e, ed, rho, rd, rdd, delta, pos)
        U, s = pp_iftsmc(c, rho, rd, rdd, delta, z1dd, ud, g, "exact")
        vs, dvs = sig_reg(c.eps, g.q / g.p, g.mu)
        s2 = g.alpha * c.eps + c.eps_dot + g.beta * vs
        k = kappa(s2, g.kappa1, g.kappa2, g.kappa3, g.n1, g.n2)
        U61 = z1dd - ud + (-g.alpha * c.eps_dot - g.beta * dvs * c.eps_dot - k - c.H) / c.r
        assert s == s2
        scale = abs(z1dd) + abs(ud) + abs((g.alpha * c.eps_dot + g.beta * dvs * c.eps_dot + k) / c.r) \
            + abs(c.H / c.r)
        worst = max(worst, abs(U - U61) / scale)
    assert worst <= 1e-13


def test_exact_law_closed_loop_identity():
    """With the exact law and Ũd = 0, ṡ = −κ(s) (SPEC §6.1): check by finite differences."""
    g = PPGains()
    perf = ImprovedPerformance(0.15, 5e-5, 0.1, 80.0)
    delta = 1.0
    # integrate ë = U − z̈1d exactly over a tiny step with a fixed U (z̈1d = 0 here)
    t, e, ed = 10.0, 0.03, -0.004
    c = convert(e, ed, *perf.eval(t), delta, True)
    U, s0 = pp_iftsmc(c, *perf.eval(t), delta, 0.0, 0.0, g, "exact")
    h = 1e-6
    e1 = e + ed * h + 0.5 * U * h * h
    ed1 = ed + U * h
    c1 = convert(e1, ed1, *perf.eval(t + h), delta, True)
    _, s1 = pp_iftsmc(c1, *perf.eval(t + h), delta, 0.0, 0.0, g, "exact")
    sdot = (s1 - s0) / h
    assert sdot == pytest.approx(-kappa(s0, g.kappa1, g.kappa2, g.kappa3, g.n1, g.n2), rel=1e-4)


def test_paper62_nonsingular_at_zero():
    conv = convert(0.0, 0.001, 0.1, -0.01, 0.001, 1.0, True)
    U, s = pp_iftsmc(conv, 0.1, -0.01, 0.001, 1.0, 0.0, 0.0, PPGains(), "paper62")
    assert math.isfinite(U) and math.isfinite(s)
    U2, _ = pp_iftsmc(conv, 0.1, -0.01, 0.001, 1.0, 0.0, 0.0, PPGains(), "exact")
    assert math.isfinite(U2)


def test_bad_variant():
    conv, rho, rd, rdd = _state(1.0)
    with pytest.raises(ValueError, match="pp_variant"):
        pp_iftsmc(conv, rho, rd, rdd, 1.0, 0.0, 0.0, PPGains(), "literal")


def test_accepts_any_gain_object():
    from types import SimpleNamespace
    conv, rho, rd, rdd = _state(1.0)
    ns = SimpleNamespace(**PPGains().__dict__)
    assert pp_iftsmc(conv, rho, rd, rdd, 1.0, 0.001, 0.1, ns) == \
        pp_iftsmc(conv, rho, rd, rdd, 1.0, 0.001, 0.1, PPGains())


# ---------------------------------------------------------------- comparison laws (SPEC §6.2)
@pytest.mark.parametrize("law,gains,ref", [
    (aftsmc, AFTSMCGains(), (-0.05851990286, -0.052752812942)),
    (ftsmc, FTSMCGains(), (-0.31562642242, 0.060304340203)),
    (ntsmc, NTSMCGains(), (9.877577902698, -10.001753943833)),
])
def test_comparison_oracle(law, gains, ref):
    for (e, ed), U_ref in zip(((0.5, -0.1), (-0.5, 0.2)), ref):
        U, s = law(e, ed, 0.0, 0.0, gains)
        assert close(U, U_ref, rel=1e-9)
        assert math.isfinite(s)


def test_comparison_compensation_and_reference():
    for law, g in ((aftsmc, AFTSMCGains()), (ftsmc, FTSMCGains()), (ntsmc, NTSMCGains())):
        U0, s0 = law(0.2, 0.1, 0.0, 0.0, g)
        U1, s1 = law(0.2, 0.1, 0.05, 0.3, g)
        assert s0 == s1
        assert close(U1 - U0, 0.05 - 0.3, rel=1e-12)
        # finite at e = 0 / ė = 0
        assert all(math.isfinite(v) for v in law(0.0, 0.0, 0.0, 0.0, g))
        assert all(math.isfinite(v) for v in law(0.0, 0.3, 0.0, 0.0, g))


def test_ntsmc_surface_consistency():
    """ṡ = (p/(qβ))|ė|^{p/q−1}(−φ tanh(s/λ) + Ũd) for the consistent NTSMC law (SPEC §6.2)."""
    g = NTSMCGains()
    e, ed = 0.3, -0.2
    U, s0 = ntsmc(e, ed, 0.0, 0.0, g)
    h = 1e-7
    _, s1 = ntsmc(e + ed * h + 0.5 * U * h * h, ed + U * h, 0.0, 0.0, g)
    ref = (g.p / (g.q * g.beta)) * abs(ed) ** (g.p / g.q - 1) * (-g.phi * math.tanh(s0 / g.lam))
    assert (s1 - s0) / h == pytest.approx(ref, rel=1e-5)


def test_names():
    assert cl.LAW_NAMES == ("pp_iftsmc", "aftsmc", "ftsmc", "ntsmc")
    assert cl.PP_VARIANTS == ("exact", "paper62")
