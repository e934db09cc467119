"""Envelope management and parameter validation — SPEC §9 (P1–P4, P8, finding 3)."""
import dataclasses
import math
import warnings

import pytest

from pppauv_cosim.fmu_src.pppmath import envelope
from pppauv_cosim.fmu_src.pppmath.channel_core import ControllerConfig
from pppauv_cosim.fmu_src.pppmath.conversion import G
from pppauv_cosim.fmu_src.pppmath.envelope import (EnvelopeChannel, observer_residual, phi_star, rho_inf_floor,
                                      validate_parameters)

UDD63 = [0.57, 0.105, 0.078, 0.064, 0.13]


# ---------------------------------------------------------------- Φ* and the floor (P2)
def test_phi_star_paper():
    assert phi_star(0.0) == pytest.approx(0.1275, abs=5e-5)
    assert phi_star(1.0) == pytest.approx(0.2549, abs=5e-5)
    assert phi_star(1.0) == pytest.approx(2 * phi_star(0.0), rel=1e-12)
    # "ακ3-only": 1/Φ* = 8.93 (δ = 0) and 4.47 (δ = 1)
    only = dict(beta=0.0, kappa1=0.0, kappa2=0.0)
    assert 1 / phi_star(0.0, **only) == pytest.approx(8.93, abs=5e-3)
    assert 1 / phi_star(1.0, **only) == pytest.approx(4.47, abs=5e-3)
    # closed form of the ακ3-only case: max_ε αε/cosh²ε · (1+δ)/2
    import scipy.optimize as so
    res = so.minimize_scalar(lambda x: -0.5 * x / math.cosh(x) ** 2, bounds=(0, 3), method="bounded",
                             options=dict(xatol=1e-12))
    assert phi_star(0.0, **only) == pytest.approx(-res.fun * 0.5, rel=1e-9)


def test_rho_inf_floor_h001():
    fl = rho_inf_floor(0.01, UDD63, 1.0, None, k_s=2)
    for a, b in zip(fl, [.0224, .0041, .0031, .0025, .0051]):
        assert a == pytest.approx(b, abs=5e-5)
    # exact definition: 2·(½h·sup|U̇d|)/Φ*(1)
    ps = phi_star(1.0)
    assert fl == pytest.approx([2 * 0.5 * 0.01 * d / ps for d in UDD63], rel=1e-14)


def test_rho_inf_floor_other_rows():
    # [D] at h = 0.05: [.112 .021 .015 .013 .026]; [C] δ = 0 at h = 0.01: [.045 .008 .006 .005 .010]
    # (the SPEC rounds these to 2–3 digits, sometimes upwards: 0.02550 is printed .026)
    for a, b in zip(rho_inf_floor(0.05, UDD63, 1.0), [.112, .021, .015, .013, .026]):
        assert a == pytest.approx(b, rel=0.05)
    for a, b in zip(rho_inf_floor(0.01, UDD63, 0.0), [.045, .008, .006, .005, .010]):
        assert a == pytest.approx(b, rel=0.03, abs=5e-4)
    # gains may be a config object
    assert rho_inf_floor(0.01, UDD63, 1.0, ControllerConfig()) == rho_inf_floor(0.01, UDD63, 1.0)


def test_observer_residual_models():
    assert observer_residual("ftsmdo_implicit", 0.01, UDD63) == pytest.approx([0.005 * d for d in UDD63])
    assert observer_residual("eso", 0.01, UDD63, gains=dict(eso_omega0=5.0)) == \
        pytest.approx([0.4 * d for d in UDD63])
    # γ_o < sup|Ud|: ultimately bounded, |Ũd| ≈ U̇d/a1 (SPEC §5.1)
    r = observer_residual("ftsmdo_implicit", 0.01, UDD63, Ud_max=[2, 2.7, 2.8, 2.4, 3],
                          gains=dict(gamma_o=0.2, a1=15))
    assert r[0] == pytest.approx(0.57 / 15 + 0.005 * 0.57)
    assert observer_residual("none", 0.01, UDD63) == [math.inf] * 5
    with pytest.raises(ValueError):
        observer_residual("kalman", 0.01, UDD63)


# ---------------------------------------------------------------- EnvelopeChannel (P1, P3, P4)
def test_auto_rho0_P1():
    ch = EnvelopeChannel(rho0=0.15, rho_inf=0.0224, delta=1.0)
    smp = ch.update(0.0, -8.0)
    assert ch.rho0_eff == 16.0 and smp.rho == pytest.approx(16.0, rel=1e-14)
    assert smp.w == pytest.approx(-0.5, rel=1e-14) and not smp.pos and smp.events == ()
    ch2 = EnvelopeChannel(rho0=0.15, rho_inf=0.0224)
    ch2.update(0.0, 0.01)
    assert ch2.rho0_eff == 0.15                  # ρ0_cfg dominates
    ch3 = EnvelopeChannel(rho0=0.15, rho_inf=0.1)
    ch3.update(0.0, 0.01)
    assert ch3.rho0_eff == 0.2                   # 2ρ∞ dominates
    # δ = 0 and |e(t0)|/w0 ≥ ρ0_cfg gives ε(t0) = 0 (w = 0.5)
    ch4 = EnvelopeChannel(rho0=0.15, rho_inf=0.0224, delta=0.0)
    smp = ch4.update(0.0, 3.0)
    assert smp.w == pytest.approx(0.5) and smp.delta == 0.0


def test_auto_rho0_disabled_is_infeasible():
    ch = EnvelopeChannel(rho0=0.15, rho_inf=5e-5, delta=0.0, auto_rho0=False, rearm=False)
    smp = ch.update(0.0, -8.0)
    assert [e.kind for e in smp.events] == ["infeasible"]
    assert smp.events[0].strict and ch.violations == 1
    # the last-resort clamp keeps |ε| ≤ 5
    lo = G(-envelope.EPS_CLAMP, 0.0, False)
    assert smp.e_c == pytest.approx(lo * smp.rho, rel=1e-12)
    # feasible case with auto ρ0 disabled: no event
    ok = EnvelopeChannel(rho0=0.15, rho_inf=5e-5, delta=0.0, auto_rho0=False)
    assert ok.update(0.0, 0.0794).events == ()


def test_delta0_fallback_P3():
    ch = EnvelopeChannel(rho0=0.15, rho_inf=0.0224, delta=0.0, channel=3)
    with pytest.warns(RuntimeWarning, match="P3"):
        smp = ch.update(0.0, 0.001)           # |e| < 0.05 ρ0
    assert smp.delta == 1.0 and ch.delta_eff == 1.0
    assert [e.kind for e in smp.events] == ["delta_fallback"] and smp.events[0].channel == 3
    ch2 = EnvelopeChannel(rho0=0.15, rho_inf=0.0224, delta=0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        smp2 = ch2.update(0.0, 0.01)          # 0.01 ≥ 0.05·0.15
    assert smp2.delta == 0.0
    ch3 = EnvelopeChannel(rho0=0.15, rho_inf=0.0224, delta=0.0)
    with pytest.warns(RuntimeWarning):
        assert ch3.update(0.0, 0.0).delta == 1.0   # e(t0) = 0 is undefined for δ = 0


def test_violation_rearm_P4():
    ch = EnvelopeChannel(rho0=0.15, rho_inf=0.0224, delta=1.0, margin=0.02, channel=2)
    ch.update(0.0, 0.05)                       # ρ0 = 0.15, w = 1/3
    r = ch.rho_at(10.0)[0]
    # inside the margin band: nothing
    assert ch.update(10.0, 0.95 * r).events == ()
    # just outside the band (0.96) but inside the domain: margin exit (not a violation) + re-arm
    smp = ch.update(10.0, 0.97 * r)
    (ev,) = smp.events
    assert ev.kind == "margin_exit" and not ev.strict and ev.rearmed and ev.channel == 2
    assert ev.t == 10.0 and ev.w == pytest.approx(0.97)
    assert ch.violations == 0 and ch.margin_exits == 1 and ch.rearms == 1 and ch.t0 == 10.0
    assert ch.rho0_eff == max(0.15, 0.97 * r / 0.5, 2 * 0.0224)
    assert smp.rho == pytest.approx(ch.rho0_eff) and abs(smp.w) <= 0.5 + 1e-12
    # strict violation with a sign change re-arms with the new sign case
    r2 = ch.rho_at(20.0)[0]
    smp = ch.update(20.0, -1.5 * r2)
    assert smp.events[0].strict and smp.events[0].kind == "violation" and not smp.pos
    assert ch.rearms == 2 and ch.violations == 1 and ch.margin_exits == 1
    # re-arm disabled: violation recorded every step, clamp keeps |ε| ≤ 5
    nr = EnvelopeChannel(rho0=0.15, rho_inf=0.0224, rearm=False)
    nr.update(0.0, 0.05)
    for k in range(3):
        smp = nr.update(1.0 + k, 2.0)
        assert smp.events[0].kind == "violation" and not smp.events[0].rearmed
        assert smp.e_c == pytest.approx(math.tanh(5.0) * smp.rho, rel=1e-12)
    assert nr.violations == 3 and nr.rearms == 0 and nr.margin_exits == 0


def test_strict_and_margin_counts_are_separate_SPEC_12_3():
    """SPEC §12.3: strict violation w ∉ (lo, hi); margin exit w ∉ (lo + m·span, hi − m·span) while
    inside; both re-arm; counted apart. δ = 1: (lo, hi) = (−1, 1), band (−0.96, 0.96)."""
    for rearm in (True, False):
        ch = EnvelopeChannel(rho0=1.0, rho_inf=0.01, delta=1.0, margin=0.02, rearm=rearm,
                             w0=0.5, auto_rho0=False)
        ch.update(0.0, 0.5)
        cases = [(0.97, "margin_exit"), (-0.97, "margin_exit"), (1.2, "violation"),
                 (-1.5, "violation"), (0.5, None)]
        exp_v = exp_m = 0
        for k, (w, kind) in enumerate(cases):
            t = 100.0 + k            # beyond t_f: rho = rho_inf, unless just re-armed
            rho = ch.rho_at(t)[0]
            smp = ch.update(t, w * rho)
            kinds = [ev.kind for ev in smp.events if ev.kind != "delta_fallback"
                     and ev.kind != "infeasible"]
            if kind is None:
                assert kinds == []
                continue
            assert kinds == [kind], (w, smp.events)
            exp_v += kind == "violation"
            exp_m += kind == "margin_exit"
            assert (ch.violations, ch.margin_exits) == (exp_v, exp_m)
            assert ch.rearms == (exp_v + exp_m if rearm else 0)
    # the state carries the new counter
    st = ch.get_state()
    assert len(st) == EnvelopeChannel.state_size == 8 and st[-1] == ch.margin_exits


def test_exponential_envelope():
    ch = EnvelopeChannel(rho0=0.15, rho_inf=0.0224, kind="exponential")
    ch.update(5.0, 0.01)                       # arms at t0 = 5
    assert ch.rho_at(15.0)[0] == pytest.approx((0.15 - 0.0224) * math.exp(-1.0) + 0.0224, rel=1e-14)


def test_envelope_state_round_trip():
    ch = EnvelopeChannel(rho0=0.15, rho_inf=0.0224, delta=1.0)
    ch.update(0.0, 0.3)
    ch.update(3.0, 0.58)                       # violation → re-arm at t = 3
    st = ch.get_state()
    other = EnvelopeChannel(rho0=0.15, rho_inf=0.0224, delta=1.0)
    other.set_state(st)
    for t, e in ((4.0, 0.2), (9.0, -0.5), (30.0, 0.001)):
        assert other.update(t, e) == ch.update(t, e)
    assert other.get_state() == ch.get_state()


def test_channel_constructor_checks():
    with pytest.raises(ValueError, match="delta"):
        EnvelopeChannel(delta=1.5)
    with pytest.raises(ValueError, match="rho_inf"):
        EnvelopeChannel(rho_inf=0.0)
    with pytest.raises(ValueError, match="w0"):
        EnvelopeChannel(w0=1.0)


# ---------------------------------------------------------------- validate_parameters (P8)
def test_defaults_valid():
    assert validate_parameters(ControllerConfig()) == []
    assert validate_parameters({}) == []


@pytest.mark.parametrize("change,param,section", [
    (dict(q=5, p=5), "q", "§6.1"),
    (dict(q=2), "q", "§6.1"),
    (dict(p=4), "p", "§6.1"),
    (dict(q=7, p=5), "q", "§6.1"),
    (dict(m=5, n=3), "m", "§5.1"),
    (dict(m=2), "m", "§5.1"),
    (dict(n=6), "n", "§5.1"),
    (dict(kappa3=0.5), "kappa3", "§9 P8"),
    (dict(delta=-0.1), "delta", "§4"),
    (dict(delta=1.2), "delta", "§4"),
    (dict(rho0=0.001), "rho0[0]", "§3"),
    (dict(rho_inf=[0.0224, 0.0, 0.0031, 0.0025, 0.0051]), "rho_inf[1]", "§3"),
    (dict(sigma=0.0), "sigma", "§3"),
    (dict(t_f=-1.0), "t_f", "§3"),
    (dict(sigma=1e-5, t_f=10.0), "sigma*t_f", "§3"),
    (dict(gamma_o=0.0), "gamma_o", "§5.1"),
    (dict(w0=1.0), "w0", "§9 P1"),
    (dict(rearm_margin=0.6), "rearm_margin", "§9 P4"),
])
def test_validate_catches_each_rule(change, param, section):
    cfg = dataclasses.replace(ControllerConfig(), **change)
    probs = validate_parameters(cfg)
    assert probs, change
    msg = " | ".join(probs)
    assert param in msg and "violates" in msg and "SPEC" in msg and section in msg
    # the message names the offending value
    v = change.get(param.split("[")[0])
    if isinstance(v, (int, float)) and param != "sigma*t_f":
        assert repr(v) in msg
    # also works on a dict
    assert validate_parameters({**dataclasses.asdict(cfg)}) == probs


def test_validate_exponential_skips_c_rule():
    cfg = dataclasses.replace(ControllerConfig(), sigma=1e-5, t_f=10.0, performance="exponential")
    assert validate_parameters(cfg) == []


def test_phi_star_memo_gives_the_computed_float():
    """Issue 10 item 5: phi_star is memoized; the result is the uncached computation's float."""
    from pppauv_cosim.fmu_src.pppmath import envelope as env

    env._phi_star_memo.cache_clear()
    for kw in ({}, {"delta": 0.0}, {"alpha": 0.7, "q": 5, "p": 7, "kappa2": 0.25}):
        args = dict(delta=1.0, alpha=0.5, beta=0.05, q=3, p=5, kappa1=0.12, kappa2=0.3,
                    kappa3=1.0, n1=0.1, n2=0.1) | kw
        first = phi_star(**args)
        assert phi_star(**args) == first == env._phi_star(**args)
        assert math.copysign(1.0, first) == 1.0 and first.hex() == env._phi_star(**args).hex()
    info = env._phi_star_memo.cache_info()
    assert info.misses == 3 and info.hits == 3
    assert phi_star(1) == env._phi_star(1, 0.5, 0.05, 3, 5, 0.12, 0.3, 1.0, 0.1, 0.1)
    assert env._phi_star_memo.cache_info().misses == 4          # typed: 1 is not 1.0
