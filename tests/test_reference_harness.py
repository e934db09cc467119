"""Closed-loop reference harness of SPEC §11 (double integrator, exact ZOH plant step) and the
ControllerCore of SPEC §7 (validation, state save/restore)."""
import dataclasses
import math
import warnings

import numpy as np
import pytest

from pppauv_cosim.fmu_src.pppmath.channel_core import (ControllerConfig, ControllerCore, StepResult,
                                          tracking_errors)
from pppauv_cosim.fmu_src.pppmath.disturbance import Disturbance
from pppauv_cosim.fmu_src.pppmath.harness import run_double_integrator, settling_time
from pppauv_cosim.fmu_src.pppmath.reference import HelixPath, formation_reference, slot_offset

H = 0.01
T = 300.0
_cache = {}


def run(key, **cfg_changes):
    """Run (and cache) one §11 closed-loop configuration."""
    if key not in _cache:
        kw = cfg_changes.pop("_run", {})
        cfg = dataclasses.replace(ControllerConfig(), **cfg_changes)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            _cache[key] = run_double_integrator(cfg, kw.pop("h", H), kw.pop("T", T), **kw)
    return _cache[key]


def settle(r, tol=0.01):
    return settling_time(r["t"], r["e"], tol)


def max_after(r, key="e", t0=200.0):
    return np.abs(r[key][r["t"] >= t0 - 1e-9]).max(axis=0)


def assert_rows(got, ref, rel=0.05):
    """Each value within ±rel of the SPEC's or, for values given as strings, within one unit of the
    last printed digit (the SPEC's 1–2-digit maxima are not consistently rounded: e.g. 0.000547 is
    printed .0006 and 0.00643 is printed .007, while 0.00325 is printed .003)."""
    got = np.asarray(got, dtype=float)
    for i, (g, r) in enumerate(zip(got, ref)):
        tol = rel * abs(float(r))
        if isinstance(r, str):
            dec = len(r.split(".")[1].split("e")[0]) if "." in r else 0
            exp = int(r.split("e")[1]) if "e" in r else 0
            tol = max(tol, 1.0 * 10.0 ** (exp - dec))
        assert abs(g - float(r)) <= tol, (i, got.tolist(), ref)


# ---------------------------------------------------------------- PP-IFTSMC [D]
def test_pp_D_settling():
    r = run("D")
    assert_rows(settle(r), [9.68, 10.20, 8.89, 4.76, 7.63])
    assert r["violations"] == 0 and r["rearms"] == 0
    assert r["nonfinite_at"] is None


def test_pp_D_steady_and_effort():
    r = run("D")
    assert_rows(max_after(r), [".0069", ".0022", ".0015", ".0013", ".0014"])
    assert_rows(max_after(r, "U", 0.0), [5.19, 6.90, 2.87, 2.34, 2.96])
    # the envelope holds: |e| < ρ everywhere, ε bounded
    assert np.all(np.abs(r["e"]) < r["rho"])
    assert np.all(np.abs(r["eps"]) < 2.0)


def test_pp_D_initial_envelope():
    r = run("D")
    e0 = np.array([-8.0, 10.0, 3.0, 0.0794102, 0.5 - math.pi / 2])
    assert np.allclose(r["e"][0], e0, atol=1e-6)
    assert np.allclose(r["rho"][0], np.maximum(0.15, np.abs(e0) / 0.5), rtol=1e-6)


def test_pp_paper62_floor02():
    r = run("p62", pp_variant="paper62", rho_inf=[0.2] * 5)
    assert_rows(settle(r), [8.44, 8.52, 7.99, 4.48, 7.17])
    assert_rows(max_after(r), [".0065", ".0011", ".0007", ".0006", ".0009"])
    assert_rows(max_after(r, "U", 0.0), [5.16, 6.87, 2.85, 2.34, 2.96])
    assert r["violations"] == 0


@pytest.mark.parametrize("law,ts,emax,umax", [
    ("aftsmc", [12.73, 13.72, 11.38, 5.38, 9.22], [".0095", ".0015", ".0009", ".0007", ".0011"],
     [2.50, 3.88, 2.57, 2.34, 2.96]),
    ("ftsmc", [11.37, 12.12, 9.84, 3.65, 7.86], [".0022", ".0003", ".0002", ".0002", ".0003"],
     [8.37, 10.47, 4.08, 2.34, 2.96]),
    ("ntsmc", [141.3, 154.5, 92.9, 12.3, 54.6], ["8e-4", "1.5e-4", "1e-4", "9e-5", "1.2e-4"],
     [11.8, 11.5, 10.4, 2.42, 7.37]),
])
def test_comparison_laws(law, ts, emax, umax):
    r = run(law, law=law)
    assert_rows(settle(r), ts)
    assert_rows(max_after(r), emax)
    assert_rows(max_after(r, "U", 0.0), umax)
    # comparison laws still report ρ (for plots) and ε = e
    assert np.array_equal(r["eps"], r["e"])
    assert np.all(r["rho"] > 0) and r["violations"] == 0


# ---------------------------------------------------------------- other [D] rows of SPEC §9
#: SPEC §12.4: the [D] formation rows start with the follower moving at u(0) = 0.3 m/s along its
#: initial heading, z2(0) = [0.3 cos ψ0, 0.3 sin ψ0, 0, 0, 0] (SPEC §9's table omits it)
U0_FORMATION = 0.3


def _formation(side, z0, u0=U0_FORMATION):
    a, b = slot_offset(5.0, math.pi / 4, side)
    z2 = [u0 * math.cos(z0[4]), u0 * math.sin(z0[4]), 0.0, 0.0, 0.0]
    return run(f"F{side}u{u0}", _run=dict(z1_0=z0, z2_0=z2, a=a, b=b))


def test_formation_F1():
    r = _formation(1, [58, -8, -.5, .2, 1.2])
    assert_rows(settle(r), [8.36, 9.35, 6.91, 6.31, 6.08], rel=0.01)
    assert r["violations"] == 0 and r["rearms"] == 0


def test_formation_F2():
    r = _formation(-1, [64, 6, -1, .4, 2.5])
    assert_rows(settle(r), [5.06, 10.17, 7.71, 6.91, 7.79], rel=0.01)
    assert r["violations"] == 0 and r["rearms"] == 0


def test_formation_F2_x():
    """The SPEC §9 row's x settling time (5.06 s) holds with §12.4's u(0) = 0.3 m/s; from rest
    (z2(0) = 0) x settles later, 6.37 s (SPEC §12.4), so the initial velocity matters."""
    r = _formation(-1, [64, 6, -1, .4, 2.5])
    assert_rows(settle(r)[:1], [5.06], rel=0.01)
    rest = _formation(-1, [64, 6, -1, .4, 2.5], u0=0.0)
    assert_rows(settle(rest), [6.37, 10.14, 7.71, 6.91, 7.79], rel=0.01)


def test_pp_D_h005():
    r = run("D05", rho_inf=[.112, .021, .015, .013, .026], _run=dict(h=0.05))
    assert r["violations"] == 0
    assert_rows(max_after(r), [".034", ".011", ".007", ".006", ".007"])


def test_pp_C_delta0():
    """[C]: δ = 0 with the δ = 0 floor: no violations, steady |e| ≈ ρ∞/2."""
    r = run("C", delta=0.0, rho_inf=[.045, .008, .006, .005, .010])
    assert r["violations"] == 0
    assert_rows(max_after(r), [".029", ".006", ".004", ".003", ".007"])
    # e never changes sign with δ = 0 (SPEC §4)
    assert np.all(np.sign(r["e"]) == np.sign(r["e"][0]))


def test_paper_literal_A_infeasible():
    """[A] paper literal: infeasible at t = 0 for x, y, z, ψ; the run becomes non-finite."""
    r = run("A", auto_rho0=False, rearm=False, rho_inf=[5e-5] * 5, delta=0.0, floor_policy="off",
            _run=dict(T=1.0))
    first = [ev for ev in r["events"] if ev.t == 0.0]
    assert sorted(ev.channel for ev in first) == [0, 1, 2, 4]
    assert all(ev.kind == "infeasible" and ev.strict for ev in first)
    assert r["nonfinite_at"] is not None and r["nonfinite_at"] <= 0.2


def test_paper_B_theta_leaves():
    """[B] auto ρ0, ρ∞ = 5e-5, δ = 0 (no re-arm): θ leaves the envelope at ≈ 47 s; non-finite."""
    r = run("B", rho_inf=[5e-5] * 5, delta=0.0, rearm=False, floor_policy="off", _run=dict(T=80.0))
    first = next(ev for ev in r["events"] if ev.kind in ("violation", "margin_exit"))
    assert first.channel == 3 and 38.0 <= first.t <= 49.0
    assert r["nonfinite_at"] is not None


def test_explicit_observer_rows():
    """Paper's explicit FT-SMDO (γ_o = .2): x never settles below 0.01; steady |e_x| set by the chatter."""
    ref = {"ftsmc": 0.017, "pp_iftsmc": 0.035, "aftsmc": 0.057}
    for law, ex in ref.items():
        r = run(f"expl-{law}", law=law, observer="ftsmdo_explicit", gamma_o=0.2)
        assert math.isinf(settle(r)[0])
        assert_rows(max_after(r)[:1], [ex], rel=0.10)
        if law == "pp_iftsmc":
            assert all(5 <= n <= 8 for n in r["rearms_per_channel"])
            assert not any(ev.strict for ev in r["events"])


def test_no_compensation_rows():
    ranges = {"ntsmc": (0.14, 0.39), "ftsmc": (1.3, 2.5), "pp_iftsmc": (2.2, 4.8)}
    for law, (lo, hi) in ranges.items():
        r = run(f"nocomp-{law}", law=law, compensate=False)
        m = max_after(r)
        assert np.all(m > 0.05)
        assert 0.9 * lo <= m.min() and m.max() <= 1.1 * hi, (law, m)
        if law == "pp_iftsmc":
            assert all(42 <= n <= 50 for n in r["rearms_per_channel"])
    r = run("nocomp-aftsmc", law="aftsmc", compensate=False)
    m = max_after(r)
    assert np.all(m > 0.05) and m.max() == pytest.approx(8.4, rel=0.05)


# ---------------------------------------------------------------- ControllerCore API (SPEC §7)
def test_tracking_errors_wraps_psi():
    e, ed = tracking_errors([1, 2, 3, 0.1, 0.2], [0.1] * 5, [0, 0, 0, 0, 0.2 + 2 * math.pi - 0.3],
                            [0.0] * 5)
    assert e[:4] == [1, 2, 3, 0.1] and e[4] == pytest.approx(0.3)
    assert ed == [0.1] * 5


def test_validate():
    core = ControllerCore()
    assert core.validate(0.01) == []
    probs = core.validate(0.05)
    assert len(probs) == 5 and all("P2" in p and "rho_inf" in p for p in probs)
    warn = ControllerCore(ControllerConfig(floor_policy="warn"))
    with pytest.warns(RuntimeWarning, match="P2"):
        assert warn.validate(0.05) == []
    assert len(warn.validation_warnings) == 5
    assert ControllerCore(ControllerConfig(floor_policy="off")).validate(0.05) == []
    bad = ControllerCore(ControllerConfig(kappa3=0.4, q=7))
    probs = bad.validate(0.01)
    assert any("kappa3" in p for p in probs) and any("q = 7" in p for p in probs)
    assert any("100 x" in p for p in ControllerCore().validate(0.01, solver_abs_err=1e-3))
    # the [A] configuration is rejected by the floor check
    lit = ControllerCore(ControllerConfig(rho_inf=[5e-5] * 5, delta=0.0, auto_rho0=False))
    assert len(lit.validate(0.01)) == 5
    with pytest.raises(ValueError, match="law"):
        ControllerCore(ControllerConfig(law="pid"))
    with pytest.raises(ValueError, match="observer"):
        ControllerCore(ControllerConfig(observer="kalman"))
    with pytest.raises(TypeError, match="unknown"):
        ControllerConfig.from_dict({"gama_o": 3.0})
    assert ControllerConfig.from_dict({"gamma_o": 3.0}).gamma_o == 3.0


def _drive(core, z1, z2, k0, k1, h=H, dist=Disturbance("paper63"), path=HelixPath()):
    """Closed-loop steps k0..k1-1 in the §11 order; returns the outputs and the final plant state."""
    out = []
    z1, z2 = list(z1), list(z2)
    for k in range(k0, k1):
        t = k * h
        z1d, z2d, zdd = formation_reference(t, path, 0.0, 0.0)
        e, ed = tracking_errors(z1, z2, z1d, z2d)
        res = core.step(t, e, ed, zdd, z2)
        out.append((res.U, res.Ud_hat, res.rho, res.eps, res.s, core.violations, core.rearms))
        core.advance(res.U, h)
        i1, i2 = dist.increment(t, h)
        for i in range(5):
            z1[i] += z2[i] * h + 0.5 * res.U[i] * h * h + i2[i]
            z2[i] += res.U[i] * h + i1[i]
    return out, z1, z2


@pytest.mark.parametrize("changes", [
    {}, dict(observer="ftsmdo_explicit", gamma_o=0.2), dict(observer="eso"),
    dict(observer="smdo", gamma_o=3.2, smdo_lpf_tau=0.5), dict(observer="none", compensate=False),
    dict(law="ftsmc"), dict(pp_variant="paper62", performance="exponential"),
])
def test_core_state_round_trip(changes):
    """get_state/set_state of ControllerCore: the restored core's outputs are bit-identical."""
    cfg = dataclasses.replace(ControllerConfig(), **changes)
    a = ControllerCore(cfg)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        _, z1, z2 = _drive(a, [52, 10, 3, 0, 0.5], [0.0] * 5, 0, 700)
        st = a.get_state()
        assert len(st) == a.state_size and all(isinstance(v, float) for v in st)
        out_a, _, _ = _drive(a, z1, z2, 700, 1200)
        b = ControllerCore(cfg)
        b.set_state(st)
        out_b, _, _ = _drive(b, z1, z2, 700, 1200)
    assert out_a == out_b
    assert b.get_state() == a.get_state()
    with pytest.raises(ValueError):
        b.set_state(st[:-1])


def test_core_state_round_trip_after_rearm():
    """Exact restore also across re-arms (explicit observer re-arms several times)."""
    cfg = ControllerConfig(observer="ftsmdo_explicit", gamma_o=0.2)
    a = ControllerCore(cfg)
    _, z1, z2 = _drive(a, [52, 10, 3, 0, 0.5], [0.0] * 5, 0, 12000)
    assert a.rearms > 0
    st = a.get_state()
    out_a, _, _ = _drive(a, z1, z2, 12000, 16000)
    b = ControllerCore(cfg)
    b.set_state(st)
    out_b, _, _ = _drive(b, z1, z2, 12000, 16000)
    assert out_a == out_b and a.rearms > 0


def test_step_result_and_reset():
    core = ControllerCore()
    z1d, z2d, zdd = formation_reference(0.0, HelixPath(), 0, 0)
    e, ed = tracking_errors([52, 10, 3, 0, 0.5], [0.0] * 5, z1d, z2d)
    res = core.step(0.0, e, ed, zdd, [0.0] * 5)
    assert isinstance(res, StepResult)
    for f in ("U", "Ud_hat", "rho", "eps", "s", "e"):
        assert len(getattr(res, f)) == 5 and all(isinstance(v, float) for v in getattr(res, f))
    assert res.Ud_hat == [0.0] * 5 and res.events == []
    fresh = ControllerCore().get_state()
    core.advance(res.U, H)
    assert core.get_state() != fresh
    core.reset()
    assert core.get_state() == fresh


def test_harness_matches_manual_loop():
    """run_double_integrator follows the §11 order exactly (same numbers as the manual loop)."""
    r = run_double_integrator(ControllerConfig(), H, 2.0)
    out, _, _ = _drive(ControllerCore(), [52, 10, 3, 0, 0.5], [0.0] * 5, 0, 201)
    # (the harness uses the vectorised disturbance integrals: equal up to round-off)
    np.testing.assert_allclose(r["U"], np.array([o[0] for o in out]), rtol=1e-9, atol=1e-12)
