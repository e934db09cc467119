"""The scalar hot paths of pppmath (issue 5) are bit-identical to their readable forms.

* ``Vehicle.rk4_step`` / ``Vehicle.inverse`` against ``rk4_step_reference`` /
  ``inverse_reference`` (list helpers: derivatives, forces, current_body, J, J⁻¹, J̇ν);
* ``ControllerCore.step`` (convert + PP-IFTSMC 'exact' fused per channel, the envelope's
  ``update_tuple`` fast path) against ``step_reference`` (envelope ``update``, ``convert``,
  ``pp_iftsmc``), over closed-loop runs that re-arm, clamp, fall back to δ = 1 and restore states.

Bit-identical means equal as IEEE doubles (signed zeros included), not approximately equal.
"""
from __future__ import annotations

import math
import random
import struct
import warnings

import pytest

from pppauv_cosim.fmu_src.pppmath import channel_core as C
from pppauv_cosim.fmu_src.pppmath import vehicle as V
from pppauv_cosim.fmu_src.pppmath.disturbance import Disturbance


def _bits(xs):
    return [struct.pack("<d", float(x)) for x in xs]


def _random_case(rng, it):
    eta = [rng.uniform(-50, 50), rng.uniform(-50, 50), rng.uniform(-5, 5),
           rng.uniform(-1.2, 1.2), rng.uniform(-7, 7)]
    nu = [rng.uniform(-1, 2), rng.uniform(-.5, .5), rng.uniform(-.5, .5),
          rng.uniform(-.3, .3), rng.uniform(-.3, .3)]
    if it % 7 == 0:
        nu = [0.0] * 5
    if it % 11 == 0:
        nu[1] = -0.0
    tau = [rng.uniform(-500, 500) for _ in range(5)]
    dist = [rng.uniform(-2, 2) for _ in range(5)] if it % 3 else [0.0] * 5
    if it % 5 == 0:
        dist[2] = -0.0
    cs = 0.0 if it % 4 == 0 else rng.uniform(0, 1)
    return eta, nu, tau, dist, cs, rng.uniform(-4, 4)


@pytest.mark.parametrize("params", [V.VehicleParams(), V.VehicleParams(z_B=0.01, W=310.0)])
def test_vehicle_rk4_and_inverse_are_bit_identical_to_the_reference_forms(params):
    veh = V.Vehicle(params)
    rng = random.Random(5)
    for it in range(3000):
        eta, nu, tau, dist, cs, cd = _random_case(rng, it)
        h = rng.choice([0.01, 0.005, 0.0033])
        a = veh.rk4_step(eta, nu, tau, dist, cs, cd, h)
        b = veh.rk4_step_reference(eta, nu, tau, dist, cs, cd, h)
        assert _bits(a[0] + a[1]) == _bits(b[0] + b[1]), (it, a, b)
        U = [rng.uniform(-3, 3) for _ in range(5)]
        assert _bits(veh.inverse(eta, nu, U, cs, cd)) == \
            _bits(veh.inverse_reference(eta, nu, U, cs, cd)), it


def test_vehicle_fast_paths_propagate_nan_like_the_reference():
    veh = V.Vehicle()
    eta, nu = [0.0, 0.0, 0.0, 0.1, 0.2], [0.5, 0.0, 0.0, 0.0, 0.0]
    tau = [math.nan, 0.0, 0.0, 0.0, 0.0]
    a = veh.rk4_step(eta, nu, tau, [0.0] * 5, 0.3, 0.4, 0.01)
    b = veh.rk4_step_reference(eta, nu, tau, [0.0] * 5, 0.3, 0.4, 0.01)
    assert [math.isnan(x) for x in a[0] + a[1]] == [math.isnan(x) for x in b[0] + b[1]]


CONFIGS = [
    {}, {"delta": 0.0}, {"performance": "exponential"}, {"compensate": False},
    {"observer": "eso", "floor_policy": "off"}, {"pp_variant": "paper62"}, {"law": "ftsmc"},
    {"rho_inf": [0.002] * 5, "floor_policy": "off", "gamma_o": 0.5},
    {"rearm_margin": 0.3, "gamma_o": 0.3, "floor_policy": "off", "rho_inf": [0.001] * 5},
    {"rearm": False, "rho_inf": [0.001] * 5, "floor_policy": "off", "gamma_o": 0.3},
    {"mu": 0.5}, {"delta": 0.5, "w0": 0.9},
]


def _double_integrator(core_step, cfg, T=30.0, h=0.01, restore_at=None):
    """SPEC §11-style closed loop driving core_step(core, ...); returns every output bit."""
    from pppauv_cosim.fmu_src.pppmath.reference import HelixPath, formation_reference

    core = C.ControllerCore(cfg)
    dist = Disturbance("paper63", scale=3.0)
    path = HelixPath()
    z1 = [52.0, 10.0, 3.0, 0.0, 0.5]
    z2 = [0.0] * 5
    out = []
    for k in range(int(round(T / h))):
        t = k * h
        if restore_at is not None and k == restore_at:
            fresh = C.ControllerCore(cfg)
            fresh.set_state(core.get_state())
            core = fresh
        z1d, z2d, zdd = formation_reference(t, path)
        e, ed = C.tracking_errors(z1, z2, z1d, z2d)
        res = core_step(core, t, e, ed, zdd, z2)
        out.append(_bits(res.U + res.Ud_hat + res.rho + res.eps + res.s + res.e))
        out.append(tuple((ev.kind, ev.channel, ev.t, ev.w, ev.strict, ev.rearmed, ev.rho0)
                         for ev in res.events))
        core.advance(res.U, h)
        d = dist.value(t)
        for i in range(5):
            z1[i] = z1[i] + z2[i] * h + 0.5 * h * h * (res.U[i] + d[i])
            z2[i] = z2[i] + h * (res.U[i] + d[i])
        if not all(math.isfinite(x) for x in z1 + z2):
            break
    return out, core.violations, core.rearms


@pytest.mark.parametrize("kw", CONFIGS, ids=lambda kw: ",".join(f"{k}={v}" for k, v in kw.items())
                         or "default")
def test_controller_core_step_is_bit_identical_to_step_reference(kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        cfg = C.ControllerConfig(**kw)
        fast = _double_integrator(lambda c, *a: c.step(*a), cfg, restore_at=1234)
        ref = _double_integrator(lambda c, *a: c.step_reference(*a), cfg, restore_at=1234)
    assert fast[1:] == ref[1:]
    assert fast[0] == ref[0]


def test_fast_step_raises_the_conversion_error_of_the_reference():
    class Broken:                 # a performance function gone wrong: rho <= 0
        @staticmethod
        def eval(t):
            return -1.0, 0.0, 0.0

    for step in ("step", "step_reference"):
        core = C.ControllerCore(C.ControllerConfig())
        core.step(0.0, [0.1] * 5, [0.0] * 5, [0.0] * 5, [0.0] * 5)   # arm
        core.advance([0.0] * 5, 0.01)
        core.step(0.01, [0.1] * 5, [0.0] * 5, [0.0] * 5, [0.0] * 5)  # caches filled
        core.advance([0.0] * 5, 0.01)
        core.envelopes[0].perf = Broken()
        with pytest.raises(ValueError, match="rho = -1.0 must be > 0"):
            getattr(core, step)(0.02, [0.1] * 5, [0.0] * 5, [0.0] * 5, [0.0] * 5)


@pytest.mark.parametrize("kw", [{}, {"delta": 0.0}, {"kind": "exponential"},
                                {"rearm": False, "rho_inf": 0.001},
                                {"margin": 0.3, "rho_inf": 0.001}, {"auto_rho0": False, "rho0": 3.0}])
def test_envelope_update_fast_path_equals_the_full_update(kw):
    from pppauv_cosim.fmu_src.pppmath.envelope import EnvelopeChannel

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        fast, full = EnvelopeChannel(**kw), EnvelopeChannel(**kw)
        rng = random.Random(11)
        e = 0.8
        for k in range(20000):
            t = 0.01 * k
            e = e * 0.999 + rng.gauss(0.0, 0.002) + (rng.choice([-1, 1]) * 0.5
                                                     if rng.random() < 0.001 else 0.0)
            if k == 7000:            # a state round trip in the middle
                st = fast.get_state()
                fast = EnvelopeChannel(**kw)
                fast.set_state(st)
            a = fast.update_tuple(t, e)
            b = full._update_full(t, e)
            assert _bits(a[:7]) == _bits(b[:7]) and a[7] == b[7], (k, a, b)
        assert fast.get_state() == full.get_state()
