"""Disturbance profiles and their closed-form step integrals — SPEC §8, §11."""
import math

import numpy as np
import pytest

from pppauv_cosim.fmu_src.pppmath.disturbance import PROFILES, Disturbance


def test_profiles_values():
    d = Disturbance("paper63")
    t = 12.3
    ref = [math.sin(.07 * t) + math.cos(.5 * t),
           1.5 * math.sin(.03 * t) + 1.2 * math.cos(.05 * t),
           1.8 * math.sin(.01 * t) + math.cos(.06 * t),
           math.sin(.05 * t) + 1.4 * math.cos(.01 * t),
           2 * math.sin(.05 * t) + math.cos(.03 * t)]
    assert d.value(t) == pytest.approx(ref, rel=1e-15)
    u = [0.2, 0.4, 0.6, 0.8, 1.0]
    d1 = Disturbance("paper61", amplitudes=u)
    ref1 = [u[0] * (math.sin(.02 * t) + math.cos(.05 * t)), u[1] * (math.sin(.03 * t) + math.cos(.03 * t)),
            u[2] * (math.sin(.04 * t) + math.cos(.02 * t)), u[3] * (math.sin(.05 * t) + math.cos(.01 * t)),
            u[4] * (math.sin(.02 * t) + math.cos(.03 * t))]
    assert d1.value(t) == pytest.approx(ref1, rel=1e-15)
    assert Disturbance("none").value(t) == [0.0] * 5
    assert Disturbance("paper63", amplitudes=u).value(t) == d.value(t)      # amplitudes: 6.1 only
    # scale and time offset
    ds = Disturbance("paper63", scale=0.5, time_offset=100.0)
    assert ds.value(t) == pytest.approx([0.5 * v for v in d.value(t + 100.0)], rel=1e-14)
    assert PROFILES == ("none", "paper61", "paper63")
    with pytest.raises(ValueError):
        Disturbance("paper64")
    with pytest.raises(ValueError):
        Disturbance("paper61", amplitudes=[1, 2])


def test_sup_values():
    d = Disturbance("paper63")
    assert d.sup_abs() == pytest.approx([2, 2.7, 2.8, 2.4, 3], rel=1e-15)
    assert d.sup_abs_dot() == pytest.approx([0.57, 0.105, 0.078, 0.064, 0.13], rel=1e-14)
    d1 = Disturbance("paper61")
    # Ud2 = sin .03t + cos .03t has a single frequency: sup = √2; the others 2 (SPEC §5.1)
    assert d1.sup_abs() == pytest.approx([2, math.sqrt(2), 2, 2, 2], rel=1e-15)
    # the sup is attained (dense sampling comes close)
    t = np.linspace(0, 20000, 2_000_001)
    v = np.abs(d.value_array(t)).max(axis=0)
    assert np.all(v <= np.array(d.sup_abs()) + 1e-12) and np.all(v >= 0.97 * np.array(d.sup_abs()))


def _simpson(f, a, b, n=2000):
    x = np.linspace(a, b, n + 1)
    y = f(x)
    return (b - a) / (3 * n) * (y[0] + y[-1] + 4 * y[1:-1:2].sum() + 2 * y[2:-1:2].sum())


@pytest.mark.parametrize("profile", ["paper61", "paper63"])
@pytest.mark.parametrize("t,h", [(0.0, 0.01), (37.3, 0.01), (512.0, 0.05), (999.99, 1.0)])
def test_increments_match_quadrature(profile, t, h):
    d = Disturbance(profile, time_offset=3.0, scale=1.3)
    I1, I2 = d.increment(t, h)
    for i in range(5):
        q1 = _simpson(lambda s: d.value_array(s)[:, i], t, t + h)
        q2 = _simpson(lambda s: (h - s) * d.value_array(t + s)[:, i], 0.0, h)
        assert I1[i] == pytest.approx(q1, rel=1e-11, abs=1e-16)
        assert I2[i] == pytest.approx(q2, rel=1e-10, abs=1e-18)


def test_increment_small_step_series():
    """Cancellation-free for tiny ωh: I2 ≈ h²/2·Ud(t) + h³/6·U̇d(t)."""
    d = Disturbance("paper63")
    t, h = 3.0, 1e-6
    I1, I2 = d.increment(t, h)
    v = d.value(t)
    vd = [(a - b) / 2e-3 for a, b in zip(d.value(t + 1e-3), d.value(t - 1e-3))]
    for i in range(5):
        assert I1[i] == pytest.approx(h * v[i] + 0.5 * h * h * vd[i], rel=1e-12)
        assert I2[i] == pytest.approx(0.5 * h * h * v[i] + h ** 3 / 6 * vd[i], rel=1e-12)


def test_vectorised_matches_scalar():
    d = Disturbance("paper61", amplitudes=[1, .5, .3, .2, .1], time_offset=1.5)
    ts = np.array([0.0, 0.7, 123.4, 999.0])
    A1, A2 = d.increment_array(ts, 0.02)
    V = d.value_array(ts)
    for k, t in enumerate(ts):
        I1, I2 = d.increment(float(t), 0.02)
        assert A1[k] == pytest.approx(I1, rel=1e-13, abs=1e-18)
        assert A2[k] == pytest.approx(I2, rel=1e-13, abs=1e-18)
        assert V[k] == pytest.approx(d.value(float(t)), rel=1e-14)


def test_exact_plant_step():
    """z2 += Uh + I1, z1 += z2 h + Uh²/2 + I2 equals a fine RK4 integration (SPEC §11)."""
    d = Disturbance("paper63")
    t0, h, U = 40.0, 0.05, 0.7
    z1, z2 = 1.0, -0.2
    I1, I2 = d.increment(t0, h)
    ex1 = z1 + z2 * h + 0.5 * U * h * h + I2[0]
    ex2 = z2 + U * h + I1[0]
    n = 200
    dt = h / n
    y = np.array([z1, z2])

    def f(t, y):
        return np.array([y[1], U + d.value(t)[0]])
    t = t0
    for _ in range(n):
        k1 = f(t, y)
        k2 = f(t + dt / 2, y + dt / 2 * k1)
        k3 = f(t + dt / 2, y + dt / 2 * k2)
        k4 = f(t + dt, y + dt * k3)
        y = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t += dt
    assert ex1 == pytest.approx(y[0], rel=1e-13)
    assert ex2 == pytest.approx(y[1], rel=1e-13)
