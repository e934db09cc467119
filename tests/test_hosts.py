"""Our FMUs in other FMI hosts (issue 4 item 2).

* ``fmpy.simulate_fmu`` on each of the five FMUs alone, checked against independent oracles
  (the helix geometry, the pppmath disturbance, the native plant against the Python plant);
* the closed loop of one AUV (reference, disturbance, controller, plant) run by ecospy (ecos,
  in-process) and by libcosimpy (OSP libcosim 0.11), compared with our orchestrator with the same
  algorithm (both hosts are Jacobi fixed-step masters, so ours runs with algorithm = "jacobi")
  and the same step h = 0.01 s, over 20 s, every recorded signal at every 0.1 s sample;
* every difference is explained: each host equals, bit for bit, a plain fmpy Jacobi loop that
  computes the doStep times like that host (ecos accumulates t += h; libcosim counts integer
  nanoseconds and passes h_m = t_(m+1) - t_m), and our orchestrator equals the same loop with
  t = m*h. The hosts differ from us only through those last-bit time differences, which the
  high-gain controller amplifies to about 1e-11 relative in tau over 20 s (measured, ecos and
  libcosim alike: max |d tau| 1.2e-10 N, max |d|/max(|x|, 1) 1.4e-11; plant states 1e-14);
* ecos' out-of-process mode (every FMU behind its own proxyfmu process) once, with libpython
  preloaded and the venv's site-packages on PYTHONPATH.

Tolerances (stated, checked against the measurements above): plant, reference and disturbance
signals 1e-12 relative, every other signal (tau, U, observer, envelope diagnostics) 1e-9
relative (max(|x|, 1) scale), Integer counters equal; against the time-matched loop: 0.
Tests skip, with the reason, when a host is not importable (ecospy needs Debian's libtbb12).
"""
from __future__ import annotations

import copy
import json
import math
import subprocess
import sys
import time

import numpy as np
import pytest

import host_util as H

NAMES = ["AuvPlant", "PPController", "FormationReference", "OceanDisturbance", "NativeAuvPlant"]
TIGHT_REL = 1e-12     # plant, reference and disturbance outputs
LOOSE_REL = 1e-9      # controller outputs (amplified last-bit time differences)
STOP = 20.0

pytestmark = pytest.mark.hosts


@pytest.fixture(scope="module")
def five():
    from pppauv_cosim.fmus.build import ensure_built
    return ensure_built(names=NAMES, log=None)


@pytest.fixture(scope="module")
def one_auv(five, tmp_path_factory):
    """The scenario dict, its checked System and our Jacobi results."""
    from pppauv_cosim import run_scenario
    from pppauv_cosim.execution.run import setup

    sc = copy.deepcopy(H.ONE_AUV)
    sc["simulation"]["stop"] = STOP
    sc["outputs"] = {"directory": str(tmp_path_factory.mktemp("runs"))}
    res = run_scenario(sc, postprocess=False)
    assert res.ok, res.message
    return sc, setup(sc), res.series


def _check_against_ours(system, ours, theirs, host, capsys):
    tight = [k for k in theirs if k != "time" and not k.startswith("auv_ctrl.")]
    loose = [k for k in theirs if k.startswith("auv_ctrl.")]
    ints = [f"{i}.{v}" for i, v, k in H.signal_list(system) if k == "I"]
    a_t, r_t, w_t, n = H.compare(ours, theirs, tight)
    a_l, r_l, w_l, _ = H.compare(ours, theirs, loose)
    with capsys.disabled():
        print(f"\n  {host} vs ours (jacobi, h = 0.01 s, {STOP} s, {n} samples x "
              f"{len(theirs) - 1} signals): plant/reference/disturbance max |d| = {a_t:.3g} "
              f"(rel {r_t:.3g}, {w_t}); controller max |d| = {a_l:.3g} (rel {r_l:.3g}, {w_l})")
    assert n >= STOP / 0.1
    assert r_t <= TIGHT_REL, (w_t, r_t)
    assert r_l <= LOOSE_REL, (w_l, r_l)
    assert H.compare(ours, theirs, ints)[0] == 0.0
    assert H.finite_series(theirs)


# ---------------------------------------------------------------------------- fmpy alone

@pytest.mark.parametrize("name", NAMES)
def test_fmpy_simulate_fmu_alone(five, name):
    from fmpy import simulate_fmu

    kw = dict(stop_time=5.0, output_interval=0.01)
    if name in ("AuvPlant", "NativeAuvPlant"):
        t = np.arange(0.0, 5.01, 0.01)
        sig = np.zeros(len(t), dtype=[("time", float), ("tau_X", float), ("tau_N", float),
                                      ("current_speed", float)])
        sig["time"], sig["tau_X"], sig["tau_N"] = t, 5.0 + np.sin(t), 0.3 * np.cos(t)
        sig["current_speed"] = 0.2
        kw.update(input=sig, start_values={"u0": 0.5, "psi0": 0.3})
    r = simulate_fmu(str(five[name]), **kw)
    assert abs(r["time"][-1] - 5.0) < 1e-9 and len(r) == 501
    for n in r.dtype.names:
        assert np.all(np.isfinite(r[n])), n
    if name == "FormationReference":      # the leader's helix: R = 60 m around the origin
        assert r["x_d"][0] == pytest.approx(60.0) and r["y_d"][0] == pytest.approx(0.0)
        assert np.allclose(np.hypot(r["x_d"], r["y_d"]), 60.0, rtol=1e-12)
        assert np.allclose(r["z_d_dot"], 0.03)
    elif name == "OceanDisturbance":      # the paper63 profile of pppmath
        from pppauv_cosim.fmu_src.pppmath.disturbance import Disturbance
        d = Disturbance("paper63")
        want = np.array([d.value(t) for t in r["time"]])
        got = np.stack([r[f"dist_{c}"] for c in ("x", "y", "z", "theta", "psi")], axis=1)
        assert np.array_equal(got, want)
    elif name == "NativeAuvPlant":        # two implementations of one plant, same inputs
        ref = simulate_fmu(str(five["AuvPlant"]), **kw)
        for n in ("x", "y", "z", "theta", "psi", "u", "v", "w", "q", "r"):
            assert np.allclose(r[n], ref[n], rtol=1e-9, atol=1e-9), n
        assert r["u"][-1] > 0.5              # the surge force accelerates it
    elif name == "PPController":
        assert any(np.any(r[f"tau_{c}"] != 0.0) for c in "XYZMN")


# ---------------------------------------------------------------------- closed loop, hosts

def test_closed_loop_in_ecos_matches_ours(one_auv, capsys):
    sc, system, ours = one_auv
    t0 = time.perf_counter()
    theirs = H.run_ecos(system)
    wall = time.perf_counter() - t0
    with capsys.disabled():
        print(f"\n  ecos in-process: {1e6 * wall / system.simulation.n_steps:.0f} us per macro "
              "step (4 FMUs, incl. setup)")
    _check_against_ours(system, ours, theirs, "ecos", capsys)


def test_closed_loop_in_libcosim_matches_ours(one_auv, capsys):
    sc, system, ours = one_auv
    t0 = time.perf_counter()
    theirs, keep = H.run_cosim(system)
    wall = time.perf_counter() - t0
    with capsys.disabled():
        print(f"\n  libcosim: {1e6 * wall / system.simulation.n_steps:.0f} us per macro step "
              "(4 FMUs, incl. setup)")
    _check_against_ours(system, ours, theirs, "libcosim", capsys)
    del keep


@pytest.mark.parametrize("host", ["ours", "ecos", "libcosim"])
def test_each_master_equals_a_jacobi_loop_with_its_time_arithmetic(one_auv, host):
    """The differences above come only from how the doStep times are computed."""
    sc, system, ours = one_auv
    short = copy.deepcopy(sc)
    short["simulation"]["stop"] = 5.0
    from pppauv_cosim import run_scenario
    from pppauv_cosim.execution.run import setup

    sys5 = setup(short)
    if host == "ours":
        theirs = run_scenario(short, postprocess=False).series
    elif host == "ecos":
        theirs = H.run_ecos(sys5)
    else:
        theirs, keep = H.run_cosim(sys5)
    loop = H.jacobi_loop(sys5, host)
    a, r, w, n = H.compare(loop, theirs)
    assert n >= 50 and a == 0.0, (H.TIME_ARITHMETIC[host], w, a)
    if host != "ours":    # and the time arithmetic does make a difference
        assert H.compare(H.jacobi_loop(sys5, "ours"), theirs)[0] > 0.0


def test_ecos_out_of_process_proxyfmu(one_auv, tmp_path, capsys):
    """Every FMU in its own proxyfmu process (a C++ host without Python): needs libpython
    preloaded and the venv's site-packages on PYTHONPATH (README, Interoperability)."""
    H.need("ecospy")
    sc, system, ours = one_auv
    short = copy.deepcopy(sc)
    short["simulation"]["stop"] = 2.0
    (tmp_path / "sc.json").write_text(json.dumps(short))
    env, cwd = H.proxy_env_and_dir(tmp_path)
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, H.__file__, "proxy", str(tmp_path / "sc.json"),
                          str(tmp_path / "out.json")], env=env, cwd=cwd, capture_output=True,
                         text=True, timeout=180)
    wall = time.perf_counter() - t0
    assert (tmp_path / "out.json").exists(), (res.returncode, res.stdout[-2000:],
                                              res.stderr[-3000:])
    out = json.loads((tmp_path / "out.json").read_text())
    series = {k: np.array(v) for k, v in out["series"].items()}
    from pppauv_cosim.execution.run import setup
    inproc = H.run_ecos(setup(short))
    a, r, w, n = H.compare(inproc, series)
    with capsys.disabled():
        print(f"\n  ecos proxyfmu (4 proxy processes): startup {out['startup_s']:.2f} s, "
              f"{out['us_per_step']:.0f} us per macro step, {wall:.2f} s wall for "
              f"{out['n_steps']} steps; vs in-process ecos max |d| = {a:.3g}")
    assert n == out["n_steps"] // system.simulation.record_every + 1
    assert a == 0.0, (w, a)          # the same host algorithm, in or out of process
