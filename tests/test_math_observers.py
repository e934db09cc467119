"""Disturbance observers — SPEC §5.2 and the §11 oracles (single steps, ESO matrices, residual bands)."""
import math
import random

import numpy as np
import pytest

from pppauv_cosim.fmu_src.pppmath import observers
from pppauv_cosim.fmu_src.pppmath.disturbance import Disturbance
from pppauv_cosim.fmu_src.pppmath.harness import run_observer_test
from pppauv_cosim.fmu_src.pppmath.observers import (ESO, SMDO, ExplicitFTSMDO, ImplicitFTSMDO, NoObserver,
                                       eso_matrices, make_observer)

REL = 1e-9


def close(a, b, rel=REL, abs_=0.0):
    return a == pytest.approx(b, rel=rel, abs=abs_)


# ---------------------------------------------------------------- single steps (SPEC §11)
def test_explicit_single_step():
    o = ExplicitFTSMDO(a1=15, a2=0.1, m=3, n=5, gamma_o=0.2)
    assert o.estimate(0.05) == 0.0          # first call: ẑ2 = z2
    ud = o.estimate(0.1)                    # z2 = .1, ẑ2 = .05
    assert close(ud, 0.9665722700867)
    o.advance(0.3, 0.01)
    assert close(o.zhat, 0.062665722700867)


@pytest.mark.parametrize("gamma_o,s_ref,ud_ref", [
    (0.2, 4.161006166361e-2, 0.8389938336391),
    (3.2, 1.558058390728e-2, 3.441941609272),
])
def test_implicit_single_step(gamma_o, s_ref, ud_ref):
    o = ImplicitFTSMDO(a1=15, a2=0.1, m=3, n=5, gamma_o=gamma_o)
    assert o.estimate(0.0) == 0.0           # ẑ2_prev = 0
    o.advance(0.0, 0.01)                    # U_prev = 0
    ud = o.estimate(0.05)
    assert close(o.s, s_ref)
    assert close(ud, ud_ref)
    # the inclusion holds: s + h(a1 s + a2 sig(s)) + hγ sgn(s) = s̃
    s = o.s
    assert close(s + 0.01 * (15 * s + 0.1 * s ** 0.6) + 0.01 * gamma_o, 0.05, rel=1e-14)
    # estimate is idempotent within a step
    assert o.estimate(0.05) == ud


def test_implicit_dead_zone_and_sign():
    o = ImplicitFTSMDO(gamma_o=3.2)
    o.estimate(0.0)
    o.advance(0.0, 0.01)
    assert o.estimate(0.02) == pytest.approx(2.0, rel=1e-14)   # |s̃| ≤ hγ → s = 0, Ûd = s̃/h
    assert o.s == 0.0
    o2 = ImplicitFTSMDO(gamma_o=0.2)
    o2.estimate(0.0)
    o2.advance(0.0, 0.01)
    ud = o2.estimate(-0.05)
    assert close(ud, -0.8389938336391) and close(o2.s, -4.161006166361e-2)


def test_implicit_newton_robust():
    rng = random.Random(3)
    for _ in range(2000):
        h = rng.choice([1e-3, 0.01, 0.05])
        o = ImplicitFTSMDO(a1=rng.uniform(0.1, 50), a2=rng.uniform(0.01, 5), gamma_o=rng.uniform(0.01, 5))
        o.estimate(0.0)
        o.advance(0.0, h)
        st = rng.choice([-1, 1]) * 10 ** rng.uniform(-9, 1)
        o.estimate(st)
        s = o.s
        res = s + h * (o.a1 * s + o.a2 * math.copysign(abs(s) ** 0.6, s)) + h * o.gamma_o * np.sign(s)
        if s == 0.0:
            assert abs(st) <= h * o.gamma_o
        else:
            assert res == pytest.approx(st, rel=1e-13, abs=1e-18)


# ---------------------------------------------------------------- ESO (SPEC §5.2c)
def test_eso_matrices_oracle():
    (f11, f12, f21, f22), (g11, g12, g21, g22) = eso_matrices(5.0, 0.01)
    # printed with 11 decimals: compare to half a unit of the last printed digit
    for a, b in zip((f11, f12, f21, f22), (0.90366795328, 0.00951229425, -0.23780735613, 0.99879089573)):
        assert abs(a - b) <= 5.000001e-12
    for a, b in zip((g11, g12, g21, g22), (0.00951229425, 0.09633204672, -0.00120910427, 0.23780735613)):
        assert abs(a - b) <= 5.000001e-12


def test_eso_matrices_match_expm():
    scipy_linalg = pytest.importorskip("scipy.linalg")
    for w0, h in ((5.0, 0.01), (3.0, 0.05), (20.0, 0.02)):
        A = np.array([[-2 * w0, 1.0], [-w0 ** 2, 0.0]])
        B = np.array([[1.0, 2 * w0], [0.0, w0 ** 2]])
        M = np.zeros((4, 4))
        M[:2, :2] = A * h
        M[:2, 2:] = B * h
        E = scipy_linalg.expm(M)
        Phi, Gam = eso_matrices(w0, h)
        np.testing.assert_allclose(np.array(Phi).reshape(2, 2), E[:2, :2], rtol=1e-11, atol=1e-14)
        np.testing.assert_allclose(np.array(Gam).reshape(2, 2), E[:2, 2:], rtol=1e-9, atol=1e-14)


def test_eso_step_and_cache():
    o = ESO(5.0, zero_init=True)
    assert o.estimate(0.2) == 0.0
    o.advance(1.0, 0.01)
    (f11, f12, f21, f22), (g11, g12, g21, g22) = eso_matrices(5.0, 0.01)
    assert o.x1 == g11 * 1.0 + g12 * 0.2 and o.x2 == g21 * 1.0 + g22 * 0.2
    assert o.estimate(0.21) == o.x2
    p1 = o.matrices(0.01)
    assert o.matrices(0.01)[0] is p1[0]       # cached per h
    o2 = ESO(5.0)           # default: x̂2 initialised to the first measurement
    o2.estimate(0.2)
    assert o2.x1 == 0.2


# ---------------------------------------------------------------- SMDO, none, factory
def test_smdo_raw_and_lpf():
    o = SMDO(gamma_o=2.1)
    assert o.estimate(0.0) == 0.0
    o.advance(0.0, 0.01)
    assert o.estimate(0.01) == 2.1 and o.estimate(-0.01) == -2.1
    f = SMDO(gamma_o=2.1, lpf_tau=0.5)
    f.estimate(0.0)
    f.advance(0.0, 0.01)
    g = -math.expm1(-0.01 / 0.5)
    assert close(f.estimate(0.01), g * 2.1, rel=1e-14)


def test_none_and_factory():
    n = NoObserver()
    assert n.estimate(3.0) == 0.0 and n.get_state() == []
    assert isinstance(make_observer(), ImplicitFTSMDO)
    assert isinstance(make_observer("ftsmdo_explicit", a1=10), ExplicitFTSMDO)
    assert isinstance(make_observer("smdo", gamma_o=2.1, lpf_tau=0.5, a1=3), SMDO)
    assert make_observer("eso", omega0=3.0).omega0 == 3.0
    assert isinstance(make_observer("none"), NoObserver)
    assert make_observer("ftsmdo_implicit", gamma_o=1.5).gamma_o == 1.5
    with pytest.raises(ValueError):
        make_observer("kalman")
    with pytest.raises(TypeError):
        make_observer("eso", omgea0=3.0)
    with pytest.raises(ValueError):
        make_observer("ftsmdo_implicit", m=2)
    with pytest.raises(ValueError):
        make_observer("ftsmdo_implicit", m=5, n=3)
    with pytest.raises(ValueError):
        make_observer("smdo", gamma_o=-1)
    assert observers.OBSERVER_NAMES == ("ftsmdo_implicit", "ftsmdo_explicit", "smdo", "eso", "none")


@pytest.mark.parametrize("name,kw", [
    ("ftsmdo_implicit", dict(gamma_o=3.2)), ("ftsmdo_explicit", dict(gamma_o=0.2)),
    ("smdo", dict(gamma_o=2.1, lpf_tau=0.5)), ("eso", dict(omega0=5.0)), ("none", {}),
])
def test_state_round_trip(name, kw):
    """get_state/set_state restore exactly: identical subsequent outputs, bit for bit."""
    dist = Disturbance("paper63")
    h = 0.01

    def drive(o, z, k0, k1, out):
        z1, z2 = z
        for k in range(k0, k1):
            out.append(o.estimate(z2))
            u = -0.25 * z1 - z2
            o.advance(u, h)
            i1, i2 = dist.increment(k * h, h)
            z1, z2 = z1 + z2 * h + 0.5 * u * h * h + i2[0], z2 + u * h + i1[0]
        return z1, z2

    a = make_observer(name, **kw)
    out_a = []
    z = drive(a, (0.3, -0.1), 0, 300, out_a)
    st = a.get_state()
    assert all(isinstance(v, float) for v in st)
    cont_a = []
    drive(a, z, 300, 600, cont_a)
    b = make_observer(name, **kw)
    b.set_state(st)
    cont_b = []
    drive(b, z, 300, 600, cont_b)
    assert cont_a == cont_b
    # reset returns to the fresh state
    b.reset()
    assert b.get_state() == make_observer(name, **kw).get_state()
    with pytest.raises(ValueError):
        b.set_state(st + [0.0])


# ---------------------------------------------------------------- residual bands (SPEC §11)
def _band(r):
    return float(r["band_lo"].min()), float(r["band_hi"].max())


def _within(val, ref, tol=0.10):
    return abs(val - ref) <= tol * abs(ref)


def test_band_implicit():
    r = run_observer_test("ftsmdo_implicit", h=0.01, T=1000.0, gamma_o=0.2)
    lo, hi = _band(r)
    assert _within(lo, -0.0048) and _within(hi, 0.0047), (lo, hi)


def test_band_implicit_h005():
    r = run_observer_test("ftsmdo_implicit", h=0.05, T=1000.0, gamma_o=0.2)
    lo, hi = _band(r)
    assert _within(lo, -0.0062) and _within(hi, 0.0062), (lo, hi)


def test_band_explicit():
    r = run_observer_test("ftsmdo_explicit", h=0.01, T=1000.0, gamma_o=0.2)
    assert np.all(np.abs(r["band_lo"] + 0.40) <= 0.04) and np.all(np.abs(r["band_hi"] - 0.40) <= 0.04)
    assert np.all(r["rms"] >= 0.055 * 0.9) and np.all(r["rms"] <= 0.10 * 1.1)
    r2 = run_observer_test("ftsmdo_explicit", h=0.05, T=1000.0, gamma_o=0.2)
    assert np.all(np.abs(r2["band_lo"] + 0.40) <= 0.04) and np.all(np.abs(r2["band_hi"] - 0.40) <= 0.04)


@pytest.mark.parametrize("w0,lo_ref,hi_ref", [(5.0, -0.028, 0.027), (3.0, -0.047, 0.044)])
def test_band_eso(w0, lo_ref, hi_ref):
    r = run_observer_test("eso", h=0.01, T=1000.0, omega0=w0)
    lo, hi = _band(r)
    assert _within(lo, lo_ref) and _within(hi, hi_ref), (lo, hi)


def test_band_smdo():
    raw = run_observer_test("smdo", h=0.01, T=1000.0, gamma_o=2.1)
    lo, hi = _band(raw)
    assert _within(lo, -4.0) and _within(hi, 4.0), (lo, hi)
    lpf = run_observer_test("smdo", h=0.01, T=1000.0, gamma_o=2.1, lpf_tau=0.5)
    lo, hi = _band(lpf)
    assert _within(lo, -0.080) and _within(hi, 0.078), (lo, hi)


def test_smdo_low_gain_diverges():
    """γ_o = 0.2 < sup|Ud|: |z2 − ẑ2| grows to about 100 (SPEC §5.1)."""
    r = run_observer_test("smdo", h=0.01, T=1000.0, gamma_o=0.2)
    assert np.nanmax(np.abs(r["innovation"])) > 50.0


@pytest.mark.parametrize("name,kw,ref", [
    ("ftsmdo_implicit", dict(gamma_o=0.2), ["0.040", "0.0072", "0.0054", "0.0044", "0.0090"]),
    ("ftsmdo_implicit", dict(gamma_o=3.2), ["0.0028", "0.0005", "0.0004", "0.0003", "0.0006"]),
    ("eso", dict(omega0=5.0), ["0.226", "0.041", "0.031", "0.025", "0.052"]),
])
def test_band_sec63(name, kw, ref):
    r = run_observer_test(name, h=0.01, T=1000.0, disturbance=Disturbance("paper63"), **kw)
    amp = np.maximum(-r["band_lo"], r["band_hi"])
    # ±10 %, or half a unit of the last printed digit for the 1-digit entries
    for a, b in zip(amp, ref):
        half_digit = 0.5 * 10.0 ** -(len(b.split(".")[1]))
        assert abs(a - float(b)) <= max(0.10 * float(b), half_digit), (amp, ref)
    assert np.allclose(-r["band_lo"], r["band_hi"], rtol=0.1)   # symmetric band
