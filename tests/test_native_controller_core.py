"""The C controller core (fmu_src/native/controller/ppc_core.c) against the Python reference,
before any FMI wrapper: a ctypes shared library built here.

* every law (pp_iftsmc 'exact' and 'paper62', aftsmc, ftsmc, ntsmc) x every observer
  (ftsmdo_implicit, ftsmdo_explicit, smdo, eso, none) x delta in {0, 1}: a 100 s single-AUV
  closed loop (REMUS 100 plant of pppmath.vehicle, SPEC §6.3 disturbances, run_auv_loop style)
  with the C core, next to the same loop with the pythonfmu PPController's code run in-process
  (its _step: validation, theta guard, inverse, saturation, observer fed the applied U); plus
  inverse_model 'inertia', saturation and a known current;
* the SPEC §11 single steps (PP-IFTSMC output, comparison laws, observer steps, ESO matrices);
* parameter validation texts, state layout and round trip.

The largest relative difference measured is printed; it must be <= 1e-9 (the arithmetic is the
same, in the same order: on one machine the loops agree bit for bit except after saturation,
where M^-1 comes from LAPACK in Python and from Gauss-Jordan in C).
"""
from __future__ import annotations

import ctypes
import dataclasses
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pppauv_cosim.fmu_src.pppmath.channel_core import (FMU_PARAMETER_NAMES, ControllerConfig, ControllerCore,
                                          tracking_errors)
from pppauv_cosim.fmu_src.pppmath.disturbance import Disturbance
from pppauv_cosim.fmu_src.pppmath.envelope import validate_parameters
from pppauv_cosim.fmu_src.pppmath.interface import CHANNELS
from pppauv_cosim.fmu_src.pppmath.observers import eso_matrices
from pppauv_cosim.fmu_src.pppmath.reference import HelixPath, formation_reference
from pppauv_cosim.fmu_src.pppmath.vehicle import REMUS100, Vehicle, j_apply

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "fmu_src" / "native" / "controller"
CFLAGS = ["-shared", "-fPIC", "-O2", "-std=c99", "-Wall", "-Wextra", "-Werror",
          "-ffp-contract=off", "-fno-builtin-sin", "-fno-builtin-cos"]
TOL = 1e-9
D5 = ctypes.c_double * 5
MSG = 4096


class PpcOut(ctypes.Structure):
    _fields_ = [(n, D5) for n in ("tau", "U", "Ud_hat", "e", "rho", "eps", "s", "U_applied")] + \
        [("saturated", ctypes.c_int)]


# ------------------------------------------------------------------------------------ fixtures
@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    cc = os.environ.get("PPPAUV_CC", "gcc")
    if shutil.which(cc) is None:
        pytest.skip(f"no C compiler ({cc})")
    out = tmp_path_factory.mktemp("ppc") / "libppc_core.so"
    subprocess.run([cc, *CFLAGS, f"-I{SRC.parent / 'common'}", str(SRC / "ppc_core.c"), "-o", str(out), "-lm"],
                   check=True)
    L = ctypes.CDLL(str(out))
    P, D, I, S = ctypes.c_void_p, ctypes.c_double, ctypes.c_int, ctypes.c_size_t
    C = ctypes.c_char_p
    DP = ctypes.POINTER(ctypes.c_double)
    sig = {
        "ppc_core_size": ([], S), "ppc_config_size": ([], S),
        "ppc_config_default": ([P], None),
        "ppc_config_set_real": ([P, C, D], I), "ppc_config_set_int": ([P, C, I], I),
        "ppc_config_set_string": ([P, C, C], I),
        "ppc_param_name": ([I, C], C),
        "ppc_validate_parameters": ([P, C, S], I), "ppc_vehicle_problems": ([P, C, S], I),
        "ppc_init": ([P, P, C, S], I), "ppc_initialize": ([P, P, C, S], I),
        "ppc_validate": ([P, D, D, C, S, C, S, ctypes.POINTER(I)], I),
        "ppc_floor": ([P, D, DP], None),
        "ppc_core_step": ([P, D, DP, DP, DP, DP, DP, DP, DP, DP, DP, C, S], I),
        "ppc_core_advance": ([P, DP, D], None),
        "ppc_do_step": ([P, D, D, DP, DP, DP, DP, DP, ctypes.POINTER(PpcOut), C, S, C, S], I),
        "ppc_counts": ([P] + [ctypes.POINTER(I)] * 3 + [ctypes.POINTER(I)] * 3, None),
        "ppc_state_size": ([P], I), "ppc_get_state": ([P, DP], None),
        "ppc_set_state": ([P, DP, I], I),
        "ppc_eso_matrices": ([D, D, DP, DP], None),
        "ppc_repr": ([D, C, S], None),
        "ppc_event_repr": ([P, C, S], None),
        "ppc_nevents": ([P], I), "ppc_event": ([P, I], P),
    }
    for name, (args, res) in sig.items():
        f = getattr(L, name)
        f.argtypes = args
        f.restype = res
    return L


def _ppcontroller_class():
    """pppauv_pp_controller.PPController imported in-process (as the FMU bundles it: top-level
    ``pppauv_fmu_base`` and ``pppmath``); the new sys.modules entries are removed again."""
    before = set(sys.modules)
    old = list(sys.path)
    sys.path[:0] = [str(ROOT / "fmu_src" / "models"), str(ROOT / "fmu_src")]
    try:
        import pppauv_pp_controller as mod
    finally:
        sys.path[:] = old
        for k in set(sys.modules) - before:
            if k.startswith(("pppmath", "pppauv_")):
                del sys.modules[k]
    return mod.PPController


@pytest.fixture(scope="module")
def PPController():
    return _ppcontroller_class()


# ------------------------------------------------------------------------------------ helpers
def fmu_params(cfg: ControllerConfig) -> dict:
    """ControllerConfig -> PPController FMU parameter values (inverse of config_from_fmu)."""
    out = {}
    for f in dataclasses.fields(ControllerConfig):
        v = getattr(cfg, f.name)
        if v is None:
            continue
        if isinstance(v, list):
            for c, x in zip(CHANNELS, v):
                out[f"{f.name}_{c}"] = float(x)
        else:
            out[FMU_PARAMETER_NAMES.get(f.name, f.name)] = v
    return out


class CCore:
    """A PpcCore + PpcConfig pair in ctypes buffers."""

    def __init__(self, L, params: dict):
        self.L = L
        self.cfg = ctypes.create_string_buffer(L.ppc_config_size())
        self.core = ctypes.create_string_buffer(L.ppc_core_size())
        L.ppc_config_default(self.cfg)
        for k, v in params.items():
            self.set(k, v)

    def set(self, name, v):
        L, b = self.L, name.encode()
        if isinstance(v, str):
            rc = L.ppc_config_set_string(self.cfg, b, v.encode())
        elif isinstance(v, (bool, int)):
            rc = L.ppc_config_set_int(self.cfg, b, int(v))
        else:
            rc = L.ppc_config_set_real(self.cfg, b, float(v))
        assert rc == 0, (name, v, rc)

    def init(self):
        msg = ctypes.create_string_buffer(MSG)
        rc = self.L.ppc_init(self.core, self.cfg, msg, MSG)
        return rc, msg.value.decode()

    def initialize(self):
        msg = ctypes.create_string_buffer(MSG)
        rc = self.L.ppc_initialize(self.core, self.cfg, msg, MSG)
        return rc, msg.value.decode()

    def state(self):
        n = self.L.ppc_state_size(self.core)
        buf = (ctypes.c_double * n)()
        self.L.ppc_get_state(self.core, buf)
        return list(buf)

    def set_state(self, st):
        buf = (ctypes.c_double * len(st))(*st)
        return self.L.ppc_set_state(self.core, buf, len(st))

    def counts(self):
        I = ctypes.c_int
        t = [I() for _ in range(3)]
        per = [(I * 5)() for _ in range(3)]
        self.L.ppc_counts(self.core, *[ctypes.byref(x) for x in t],
                          *[ctypes.cast(p, ctypes.POINTER(I)) for p in per])
        return [x.value for x in t] + [list(p) for p in per]


def _d5(x):
    return D5(*[float(v) for v in x])


class PyCtrl:
    """The pythonfmu PPController's code, run in-process (no FMI)."""

    def __init__(self, cls, params: dict, name="ref"):
        self.c = cls(instance_name=name)
        self.c.setup_experiment(0.0)
        self.c.enter_initialization_mode()
        for k, v in params.items():
            setattr(self.c, k, v)
        self.c.exit_initialization_mode()

    @property
    def failed(self):
        return self.c._failed

    def step(self, t, h, eta, nu, z1d, z2d, zdd):
        c = self.c
        for names, vals in ((("x", "y", "z", "theta", "psi"), eta), (("u", "v", "w", "q", "r"), nu),
                            ([f"{n}_d" for n in CHANNELS], z1d),
                            ([f"{n}_d_dot" for n in CHANNELS], z2d),
                            ([f"{n}_d_ddot" for n in CHANNELS], zdd)):
            for n, v in zip(names, vals):
                setattr(c, n, float(v))
        return c.do_step(t, h)

    def outputs(self):
        c = self.c
        g = lambda p: [getattr(c, f"{p}{x}") for x in CHANNELS]  # noqa: E731
        tau = [c.tau_X, c.tau_Y, c.tau_Z, c.tau_M, c.tau_N]
        return {"tau": tau, "U": g("U_"), "Ud_hat": g("Ud_hat_"), "e": g("e_"), "rho": g("rho_"),
                "eps": g("eps_"), "s": g("s_")}

    def counts(self):
        c = self.c
        return [c.violations, c.margin_exits, c.rearms,
                [getattr(c, f"violations_{x}") for x in CHANNELS],
                [getattr(c, f"margin_exits_{x}") for x in CHANNELS],
                [getattr(c, f"rearms_{x}") for x in CHANNELS]]

    def messages(self):
        return [m.msg for m in self.c.log_queue]


def _round_numbers(text, digits=8):
    import re
    return re.sub(r"-?\d+\.\d+(e[-+]\d+)?", lambda m: f"{float(m.group(0)):.{digits}g}", text)


def rel_diff(a, b):
    """max over components of |a - b| / max|b| (exact equality required where b is all 0)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    worst = 0.0
    for j in range(a.shape[1]):
        sa, sb = a[:, j], b[:, j]
        fa, fb = np.isfinite(sa), np.isfinite(sb)
        assert np.array_equal(fa, fb), f"non-finite pattern differs in column {j}"
        if not fb.any():
            continue
        scale = float(np.max(np.abs(sb[fb])))
        d = float(np.max(np.abs(sa[fa] - sb[fb])))
        if scale == 0.0:
            assert d == 0.0
            continue
        worst = max(worst, d / scale)
    return worst


# ------------------------------------------------------------------------------------ closed loop
LAWS = [("pp_iftsmc", "exact"), ("pp_iftsmc", "paper62"), ("aftsmc", "exact"),
        ("ftsmc", "exact"), ("ntsmc", "exact")]
OBSERVERS = ["ftsmdo_implicit", "ftsmdo_explicit", "smdo", "eso", "none"]
ETA0 = (58.0, 1.0, 0.5, 0.05, math.pi / 2 - 0.1)
NU0 = (0.3, 0.0, 0.0, 0.0, 0.0)
MEASURED = {}


def closed_loop(L, PPController, params, T=100.0, h=0.01, current=(0.0, 0.0), eta0=ETA0,
                nu0=NU0):
    """Two closed loops on the REMUS 100 plant (RK4, disturbance held): the pythonfmu
    PPController's code and the C core. Returns (max relative difference, python records,
    number of steps, the two controllers)."""
    py = PyCtrl(PPController, params)
    cc = CCore(L, params)
    rc, msg = cc.initialize()
    if py.failed:
        assert rc != 0 and "initialization failed: " + msg == py.failed, (msg, py.failed)
        return 0.0, None, 0, py, cc
    assert rc == 0, msg
    veh = Vehicle()
    path = HelixPath()
    dist = Disturbance("paper63")
    cs, cd = current
    N = int(round(T / h))
    st = {"py": ([float(x) for x in eta0], [float(x) for x in nu0]),
          "c": ([float(x) for x in eta0], [float(x) for x in nu0])}
    rec = {k: {q: [] for q in ("tau", "U", "Ud_hat", "e", "rho", "eps", "s", "eta", "nu")}
           for k in ("py", "c")}
    out = PpcOut()
    msg = ctypes.create_string_buffer(MSG)
    warn = ctypes.create_string_buffer(MSG)
    n_done = 0
    saturated = False
    for k in range(N):
        t = k * h
        z1d, z2d, zdd = formation_reference(t, path, 0.0, 0.0)
        # python
        eta, nu = st["py"]
        ok_py = py.step(t, h, eta, nu, z1d, z2d, zdd)
        # C
        eta_c, nu_c = st["c"]
        rc = L.ppc_do_step(cc.core, t, h, _d5(eta_c), _d5(nu_c), _d5(z1d), _d5(z2d), _d5(zdd),
                           ctypes.byref(out), msg, MSG, warn, MSG)
        if k == 0:
            pw = [m.split("warning: ", 1)[1] for m in py.messages() if "warning: " in m]
            cw = [w for w in warn.value.decode().split("\n") if w]
            assert pw == cw
        if not ok_py:
            assert rc != 0
            assert py.failed == f"t = {t!r}: " + msg.value.decode()
            break
        assert rc == 0, msg.value.decode()
        saturated = saturated or bool(out.saturated)
        # events: the same log lines
        if py.c.log_queue:
            ev = [m.msg for m in py.c.log_queue if "envelope event" in m.msg]
            py.c.log_queue.clear()
            cev = []
            buf = ctypes.create_string_buffer(512)
            for i in range(L.ppc_nevents(cc.core)):
                L.ppc_event_repr(L.ppc_event(cc.core, i), buf, 512)
                cev.append(f"[ref] envelope event at t = {t:.6g} s: {buf.value.decode()}")
            if ev != cev:   # after saturation the values differ by round-off (M^-1)
                assert [_round_numbers(x) for x in ev] == [_round_numbers(x) for x in cev]
        o = py.outputs()
        for q in o:
            rec["py"][q].append(o[q])
            rec["c"][q].append(list(getattr(out, q)))
        for key, tau in (("py", o["tau"]), ("c", list(out.tau))):
            eta, nu = st[key]
            rec[key]["eta"].append(eta)
            rec[key]["nu"].append(nu)
            d = dist.value(t)
            eta, nu = veh.rk4_step(eta, nu, tau, d, cs, cd, h)
            st[key] = (eta, nu)
        n_done = k + 1
    assert py.counts() == cc.counts()
    if n_done and not saturated:
        assert py.c._core.get_state() == cc.state()
    elif n_done:    # M^-1 of the applied U: round-off
        assert np.allclose(cc.state(), py.c._core.get_state(), rtol=TOL, atol=1e-12)
    worst = max(rel_diff(rec["c"][q], rec["py"][q]) for q in rec["py"]) if n_done else 0.0
    return worst, rec["py"], n_done, py, cc


def _case_params(law, variant, observer, delta, **extra):
    cfg = ControllerConfig(law=law, pp_variant=variant, observer=observer, delta=delta)
    p = fmu_params(cfg)
    p["floor_policy"] = "warn"      # every combination runs; the warnings are compared
    p.update(extra)
    return p


@pytest.mark.parametrize("delta", [0.0, 1.0])
@pytest.mark.parametrize("observer", OBSERVERS)
@pytest.mark.parametrize("law,variant", LAWS)
def test_closed_loop_every_law_observer_delta(lib, PPController, law, variant, observer, delta):
    worst, rec, n, py, cc = closed_loop(lib, PPController,
                                        _case_params(law, variant, observer, delta))
    MEASURED[(law, variant, observer, delta)] = (worst, n)
    print(f"\n{law}/{variant} {observer} delta={delta:g}: {n} steps, max rel diff {worst:.3g}")
    assert n == 10000 or py.failed
    assert worst <= TOL


@pytest.mark.parametrize("extra,current", [
    ({"inverse_model": "inertia"}, (0.0, 0.0)),
    ({"current_known": True, "nom_current_speed": 0.5, "nom_current_direction": math.pi / 6},
     (0.5, math.pi / 6)),
    ({"tau_X_max": 20.0, "tau_Y_max": 40.0, "tau_N_max": 5.0}, (0.0, 0.0)),
    ({"inverse_model": "inertia", "tau_X_max": 20.0, "tau_N_max": 5.0}, (0.2, 1.0)),
])
def test_closed_loop_inverse_current_saturation(lib, PPController, extra, current):
    p = _case_params("pp_iftsmc", "exact", "ftsmdo_implicit", 1.0, **extra)
    worst, rec, n, py, cc = closed_loop(lib, PPController, p, current=current)
    MEASURED[tuple(sorted(extra))] = (worst, n)
    print(f"\n{extra}: {n} steps, max rel diff {worst:.3g}" + (f"; both stop: {py.failed}"
                                                                if py.failed else ""))
    assert (n == 10000 or py.failed) and worst <= TOL


def test_print_largest_difference():
    if MEASURED:
        worst = max(MEASURED.values())
        print(f"\nlargest relative difference C core vs Python over {len(MEASURED)} closed loops: "
              f"{worst[0]:.3g}")


def test_model_error_text_is_the_pythons(lib, PPController):
    """theta beyond theta_max: the same fmi2-level message at the same step."""
    p = _case_params("pp_iftsmc", "exact", "ftsmdo_implicit", 1.0, theta_max=0.06)
    worst, rec, n, py, cc = closed_loop(lib, PPController, p, T=5.0)
    assert py.failed and "theta_max" in py.failed and n < 500


# ------------------------------------------------------------------------------------ SPEC §11
PAPER_RHO = dict(rho0=0.15, rho_inf_x=5e-5, rho_inf_y=5e-5, rho_inf_z=5e-5, rho_inf_theta=5e-5,
                 rho_inf_psi=5e-5, sigma=0.1, t_f=80.0, auto_rho0=False, rearm=False,
                 floor_policy="off", observer="none")


def _core_step(L, cc, t, e, ed, zdd, z2):
    bufs = [D5() for _ in range(5)]
    msg = ctypes.create_string_buffer(MSG)
    rc = L.ppc_core_step(cc.core, t, _d5(e), _d5(ed), _d5(zdd), _d5(z2), *bufs, msg, MSG)
    assert rc == 0, msg.value
    return [list(b) for b in bufs]


@pytest.mark.parametrize("variant,delta,U_exp,s_exp", [
    ("exact", 0.0, -9.875603444921e-2, 2.894978982996e-2),
    ("exact", 1.0, -0.1105177680268, 0.3225910037418),
    ("paper62", 0.0, -9.882156961346e-2, None),
    ("paper62", 1.0, -0.1105386006819, None),
])
def test_spec11_pp_iftsmc_output(lib, variant, delta, U_exp, s_exp):
    cc = CCore(lib, dict(PAPER_RHO, pp_variant=variant, delta=delta))
    assert cc.init()[0] == 0
    cfg = ControllerConfig(pp_variant=variant, delta=delta, rho0=0.15, rho_inf=[5e-5] * 5,
                           auto_rho0=False, rearm=False, floor_policy="off", observer="none")
    core = ControllerCore(cfg)
    e, ed, zdd = [0.03, 0, 0, 0, 0], [-0.004, 0, 0, 0, 0], [0.001 - 0.1, 0, 0, 0, 0]
    for t in (0.0, 10.0):
        U, Ud, rho, eps, s = _core_step(lib, cc, t, e, ed, zdd, [0.0] * 5)
        res = core.step(t, e, ed, zdd, [0.0] * 5)
        assert (U, rho, eps, s) == (res.U, res.rho, res.eps, res.s)
    assert rho[0] == pytest.approx(5.444624058053e-2, rel=1e-9)
    assert U[0] == pytest.approx(U_exp, rel=1e-9)
    if s_exp is not None:
        assert s[0] == pytest.approx(s_exp, rel=1e-9)


@pytest.mark.parametrize("law,U_exp", [
    ("aftsmc", [-0.05851990286, -0.052752812942]),
    ("ftsmc", [-0.31562642242, 0.060304340203]),
    ("ntsmc", [9.877577902698, -10.001753943833]),
])
def test_spec11_comparison_laws(lib, law, U_exp):
    cc = CCore(lib, dict(law=law, observer="none"))
    assert cc.init()[0] == 0
    core = ControllerCore(ControllerConfig(law=law, observer="none"))
    e, ed = [0.5, -0.5, 0, 0, 0], [-0.1, 0.2, 0, 0, 0]
    U, *_ = _core_step(lib, cc, 0.0, e, ed, [0.0] * 5, [0.0] * 5)
    assert U == core.step(0.0, e, ed, [0.0] * 5, [0.0] * 5).U
    assert U[:2] == pytest.approx(U_exp, rel=1e-9)


@pytest.mark.parametrize("observer,gamma,z_prev,z2,Ud_exp,zhat_after", [
    ("ftsmdo_implicit", 0.2, 0.0, 0.05, 0.8389938336391, None),
    ("ftsmdo_implicit", 3.2, 0.0, 0.05, 3.441941609272, None),
    ("ftsmdo_explicit", 0.2, 0.05, 0.1, 0.9665722700867, 0.062665722700867),
])
def test_spec11_observer_single_steps(lib, observer, gamma, z_prev, z2, Ud_exp, zhat_after):
    cc = CCore(lib, dict(observer=observer, gamma_o=gamma, law="ftsmc"))
    assert cc.init()[0] == 0
    h = 0.01
    z = [0.0] * 5
    _core_step(lib, cc, 0.0, z, z, z, [z_prev] * 5)
    lib.ppc_core_advance(cc.core, _d5(z), h)
    _, Ud, *_ = _core_step(lib, cc, h, z, z, z, [z2] * 5)
    assert Ud[0] == pytest.approx(Ud_exp, rel=1e-9)
    if zhat_after is not None:
        lib.ppc_core_advance(cc.core, _d5([0.3] * 5), h)
        assert cc.state()[1] == pytest.approx(zhat_after, rel=1e-12)   # zhat of channel x


def test_spec11_eso_matrices(lib):
    f, g = D5(), D5()
    lib.ppc_eso_matrices(5.0, 0.01, f, g)
    pf, pg = eso_matrices(5.0, 0.01)
    assert tuple(f)[:4] == pf and tuple(g)[:4] == pg
    assert tuple(f)[:4] == pytest.approx((0.90366795328, 0.00951229425, -0.23780735613,
                                          0.99879089573), abs=1e-11)
    assert tuple(g)[:4] == pytest.approx((0.00951229425, 0.09633204672, -0.00120910427,
                                          0.23780735613), abs=1e-11)


# ------------------------------------------------------------------------------------ texts, state
BAD = [dict(q=4), dict(p=3, q=5), dict(q=7), dict(m=2), dict(m=5, n=3), dict(n=6),
       dict(kappa3=0.4), dict(delta=1.5), dict(delta=-0.1), dict(rho0=0.001),
       dict(rho_inf=[0.0224, 0.0, 0.0031, 0.0025, 0.0051]), dict(sigma=0.0), dict(t_f=-1.0),
       dict(sigma=1e-5, t_f=10.0), dict(gamma_o=0.0), dict(a1=-1.0), dict(w0=1.0),
       dict(rearm_margin=0.6), dict(smdo_lpf_tau=-1.0), dict(kappa1=-0.1), dict(mu=0.0),
       dict(alpha=0.0, beta=-1.0, lam=0.0), dict(eso_omega0=0.0)]


@pytest.mark.parametrize("change", BAD)
def test_validation_messages_are_the_pythons(lib, PPController, change):
    cfg = dataclasses.replace(ControllerConfig(), **change)
    cc = CCore(lib, fmu_params(cfg))
    buf = ctypes.create_string_buffer(MSG)
    n = lib.ppc_validate_parameters(cc.cfg, buf, MSG)
    probs = validate_parameters(cfg)
    assert n == len(probs) > 0
    assert buf.value.decode() == "; ".join(probs)
    # the FMU's initialization message
    py = PyCtrl(PPController, fmu_params(cfg))
    rc, msg = cc.initialize()
    assert rc != 0 and py.failed == "initialization failed: " + msg


@pytest.mark.parametrize("change", [dict(law="pid"), dict(pp_variant="x"), dict(observer="kalman"),
                                    dict(inverse_model="linear"), dict(floor_policy="never"),
                                    dict(performance="linear")])
def test_selector_errors_are_the_pythons(lib, PPController, change):
    cfg = dataclasses.replace(ControllerConfig(), **change)
    cc = CCore(lib, fmu_params(cfg))
    rc, msg = cc.init()
    assert rc != 0
    if change.get("performance"):
        assert msg == ("performance kind = 'linear' is not one of 'improved', 'exponential' "
                       "(SPEC §3)")
        return
    with pytest.raises(ValueError) as exc:
        ControllerCore(cfg)
    assert msg == str(exc.value)
    py = PyCtrl(PPController, fmu_params(cfg))
    assert py.failed == "initialization failed: " + cc.initialize()[1]


@pytest.mark.parametrize("h,observer,delta", [(0.01, "ftsmdo_implicit", 0.0), (0.05, "eso", 1.0),
                                              (0.2, "ftsmdo_explicit", 1.0), (0.01, "none", 1.0),
                                              (0.01, "smdo", 1.0), (-1.0, "smdo", 1.0)])
def test_floor_and_step_messages_are_the_pythons(lib, h, observer, delta):
    cfg = ControllerConfig(observer=observer, delta=delta)
    cc = CCore(lib, fmu_params(cfg))
    assert cc.init()[0] == 0
    buf = ctypes.create_string_buffer(MSG)
    wb = ctypes.create_string_buffer(MSG)
    nw = ctypes.c_int()
    n = lib.ppc_validate(cc.core, h, -1.0, buf, MSG, wb, MSG, ctypes.byref(nw))
    probs = ControllerCore(cfg).validate(h)
    assert n == len(probs) and buf.value.decode() == "; ".join(probs)
    fl = D5()
    if h > 0:
        lib.ppc_floor(cc.core, h, fl)
        assert list(fl) == ControllerCore(cfg).floor(h)


def test_repr_is_pythons(lib):
    buf = ctypes.create_string_buffer(64)
    rng = np.random.default_rng(1)
    vals = [0.0, -0.0, 1.0, 0.1, 1e-5, 1.5e-7, 1e16, 1.2345678901234567e15, 123456.0, 5e-324,
            1.7976931348623157e308, math.pi, -2.5, 0.0224, 3.2, math.inf, -math.inf]
    vals += list(rng.standard_normal(200) * 10.0 ** rng.integers(-20, 20, 200))
    for v in vals:
        lib.ppc_repr(v, buf, 64)
        assert buf.value.decode() == repr(float(v)), v


def test_parameter_table_matches_the_fmu(lib, fmus):
    """Every PPController parameter (name, kind, start value) is in the C table with the same
    default, and nothing else."""
    from fmpy import read_model_description
    md = read_model_description(str(fmus["PPController"]))
    fmu = {v.name: v for v in md.modelVariables if v.causality == "parameter"}
    names = {}
    kind = ctypes.create_string_buffer(2)
    i = 0
    while True:
        n = lib.ppc_param_name(i, kind)
        if n is None:
            break
        names[n.decode()] = kind.value.decode()
        i += 1
    assert set(names) == set(fmu)
    cc = CCore(lib, {})
    for name, v in fmu.items():
        assert names[name] == v.type[0], name
    # defaults: a C core built from its defaults (ControllerConfig's) equals one built from the
    # FMU start values, but for the one the FMU sets apart (pppauv_pp_controller.FMU_START)
    assert fmu["floor_policy"].start == "raise" and ControllerConfig().floor_policy == "error"
    starts = {}
    for name, v in fmu.items():
        if name == "floor_policy":
            continue
        s = v.start
        starts[name] = (s if v.type == "String" else (s in ("true", "1", True)) if v.type == "Boolean"
                        else int(s) if v.type == "Integer" else float(s))
    cc2 = CCore(lib, starts)
    assert bytes(cc.cfg) == bytes(cc2.cfg)


def test_state_layout_and_round_trip(lib):
    """ppc_get_state = ControllerCore.get_state(); set_state restores bit for bit."""
    for observer in OBSERVERS:
        params = _case_params("pp_iftsmc", "exact", observer, 1.0)
        cc = CCore(lib, params)
        assert cc.init()[0] == 0
        core = ControllerCore(dataclasses.replace(ControllerConfig(), observer=observer))
        assert lib.ppc_state_size(cc.core) == core.state_size
        assert cc.state() == core.get_state()
        rng = np.random.default_rng(2)
        outs = []
        snap = None
        for k in range(60):
            e = list(rng.standard_normal(5) * 0.05)
            ed = list(rng.standard_normal(5) * 0.01)
            if k == 30:
                snap = cc.state()
                raw = bytes(cc.core)
            o = _core_step(lib, cc, 0.01 * k, e, ed, [0.0] * 5, ed)
            lib.ppc_core_advance(cc.core, _d5(o[0]), 0.01)
            res = core.step(0.01 * k, e, ed, [0.0] * 5, ed)
            core.advance(res.U, 0.01)
            assert o[0] == res.U and o[1] == res.Ud_hat
            assert cc.state() == core.get_state()
            if k >= 30:
                outs.append(o)
        assert cc.set_state(snap) == 0
        again = []
        rng = np.random.default_rng(2)
        for k in range(60):
            e = list(rng.standard_normal(5) * 0.05)
            ed = list(rng.standard_normal(5) * 0.01)
            if k < 30:
                continue
            o = _core_step(lib, cc, 0.01 * k, e, ed, [0.0] * 5, ed)
            lib.ppc_core_advance(cc.core, _d5(o[0]), 0.01)
            again.append(o)
        assert again == outs
        assert cc.set_state(snap[:-1]) != 0
        ctypes.memmove(cc.core, raw, len(raw))   # the flat struct: a memcpy is a state restore
        assert cc.state() == snap
