"""The four native FMUs outside our orchestrator, with no Python in the process (issue 10 item 4).

* **no Python in the binaries**: every native FMU's linux64 .so needs only libc and libm (ELF
  NEEDED), ``ldd`` names no libpython / numpy / missing library, and no undefined dynamic symbol
  is a Python or numpy one. ``ldd`` alone would not do: a pythonfmu binary shows no libpython in
  ``ldd`` either (it leaves ~40 ``Py*`` symbols for the host to provide) -- the check flags it;
* **the project's C host** (tests/fmu_host/fmu_host.c, gcc, run with a bare environment, the
  libraries it loads listed by ``LD_DEBUG=libs``: no libpython): each native FMU alone; the
  all-native one-AUV closed loop (100 s) and the 3-vehicle formation (scenarios/
  formation_native.toml, 60 s) against our orchestrator's Jacobi run of the same System --
  fmu_host is a Jacobi master with our time arithmetic (tests/c_host.py). Tolerance 1e-9
  relative (max(|x|, 1) scale); measured: bit for bit (every output of every instance);
* **ecospy** (ecos) in process and out of process (every instance behind its own proxyfmu
  process, the wheel's proxyfmu made executable in the test's folder) with NO LD_PRELOAD and
  nothing added to PYTHONPATH (the pythonfmu FMUs need both: tests/test_hosts.py), and
  **libcosimpy** (OSP libcosim) in process, on the all-native formation over 20 s, against our
  Jacobi run with the tolerances of tests/test_hosts.py (plant/reference/disturbance 1e-12,
  controller 1e-9 relative, Integer counters equal); each host equals bit for bit a plain Jacobi
  loop with its own doStep time arithmetic (the differences are those last-bit times), and ecos
  out of process equals ecos in process bit for bit. libcosimpy 0.0.6 ships no proxyfmu
  executable (its out-of-process mode needs one of its own proxy-fmu version), so libcosim runs
  in process only;
* **fmpy.simulate_fmu** runs each native FMU alone and gives its pythonfmu twin's results
  (plant 1e-9 relative, the other three bit for bit).

Skips (with the reason) when a host is not importable or gcc is missing.
"""
from __future__ import annotations

import copy
import json
import math
import os
import re
import shutil
import subprocess
import sys
import time
import tomllib
import zipfile
from pathlib import Path

import numpy as np
import pytest

import c_host as C
import host_util as H

ROOT = Path(__file__).resolve().parents[1]
NATIVE = {"plant": "NativeAuvPlant", "controller": "NativePPController",
          "reference": "NativeFormationReference", "disturbance": "NativeOceanDisturbance"}
TWIN = {"NativeAuvPlant": "AuvPlant", "NativePPController": "PPController",
        "NativeFormationReference": "FormationReference",
        "NativeOceanDisturbance": "OceanDisturbance"}
C_HOST_REL = 1e-9
TIGHT_REL = 1e-12     # plant, reference and disturbance outputs (as tests/test_hosts.py)
LOOSE_REL = 1e-9      # controller outputs
HOST_STOP = 20.0
#: a bare environment: no LD_PRELOAD, no PYTHONPATH, no virtualenv on PATH
BARE_ENV = {"PATH": "/usr/bin:/bin", "LANG": "C"}
#: what the native binaries may need (ELF NEEDED)
SYSTEM_LIBS = {"libc.so.6", "libm.so.6"}

pytestmark = pytest.mark.hosts


@pytest.fixture(scope="module")
def built():
    from pppauv_cosim.fmus.build import ensure_built
    return ensure_built(names=list(NATIVE.values()) + list(TWIN.values()), log=None)


def _so(fmu: Path, into: Path) -> Path:
    with zipfile.ZipFile(fmu) as z:
        z.extractall(into)
    return next((into / "binaries" / "linux64").glob("*.so"))


def python_problems(so: Path) -> list[str]:
    """Why ``so`` is not a Python-free shared library (empty: it is one)."""
    probs = []
    ldd = subprocess.run(["ldd", str(so)], capture_output=True, text=True).stdout
    for word in ("python", "numpy", "not found"):
        if word in ldd.lower():
            probs.append(f"ldd: {word}: {' '.join(ldd.split())}")
    dyn = subprocess.run(["readelf", "-d", str(so)], capture_output=True, text=True,
                         check=True).stdout
    needed = set(re.findall(r"\(NEEDED\)\s+Shared library: \[(.+?)\]", dyn))
    if needed - SYSTEM_LIBS:
        probs.append(f"needs {sorted(needed - SYSTEM_LIBS)} beyond {sorted(SYSTEM_LIBS)}")
    und = subprocess.run(["nm", "-D", "--undefined-only", str(so)], capture_output=True,
                         text=True, check=True).stdout.split()
    py = sorted({s for s in und if s.startswith(("Py", "_Py", "PyArray", "numpy"))})
    if py:
        probs.append(f"{len(py)} undefined Python symbols ({', '.join(py[:4])}, ...)")
    return probs


def _tools():
    for tool in ("ldd", "readelf", "nm"):
        if shutil.which(tool) is None:
            pytest.skip(f"{tool} is not installed (binutils / libc-bin)")


@pytest.mark.parametrize("name", list(NATIVE.values()))
def test_native_binary_has_no_python(built, name, tmp_path):
    _tools()
    so = _so(built[name], tmp_path)
    assert python_problems(so) == []


def test_the_check_flags_a_pythonfmu_binary(built, tmp_path):
    """ldd of a pythonfmu binary shows no libpython either; the undefined Py* symbols do."""
    _tools()
    so = _so(built["AuvPlant"], tmp_path)
    probs = python_problems(so)
    assert any("undefined Python symbols" in p for p in probs), probs
    assert not any(p.startswith("ldd") for p in probs)     # why ldd alone is not enough


# ------------------------------------------------------------------------------- the C host

@pytest.fixture(scope="module")
def chost(tmp_path_factory):
    if shutil.which("gcc") is None:
        pytest.skip("gcc is not installed: cannot build tests/fmu_host/fmu_host.c")
    return C.compile_host(tmp_path_factory.mktemp("fmu_host") / "fmu_host")


def run_c_host(chost, args, timeout=600):
    """fmu_host with a bare environment; (CompletedProcess, libraries the loader loaded)."""
    env = dict(BARE_ENV, LD_DEBUG="libs")
    r = subprocess.run([str(chost), *args], capture_output=True, text=True, env=env,
                       timeout=timeout)
    libs = sorted(set(re.findall(r"calling init: (\S+)", r.stderr)))
    r.stderr = "\n".join(ln for ln in r.stderr.splitlines() if "file=" not in ln
                         and "calling" not in ln and "find library" not in ln
                         and "search path" not in ln and "trying file" not in ln)
    return r, libs


def _no_python_loaded(libs):
    assert libs and any("libc.so" in x for x in libs), libs
    assert not [x for x in libs if "python" in x.lower() or "numpy" in x.lower()], libs


#: one instance of each native FMU alone for 10 s (inputs at their start values)
ALONE = {"NativeAuvPlant": ["-s", "m.tau_X=5", "-s", "m.tau_N=0.1", "-s", "m.current_speed=0.2"],
         "NativePPController": ["-s", "m.x=52", "-s", "m.u=0.3", "-s", "m.x_d=60",
                                "-s", "m.x_d_dot=0.3", "-s", "m.y_d=1"],
         "NativeFormationReference": ["-s", "m.side=1"],
         "NativeOceanDisturbance": ["-s", "m.profile=paper63"]}


@pytest.mark.parametrize("name", list(NATIVE.values()))
def test_each_native_fmu_runs_alone_in_the_c_host(built, chost, name, tmp_path):
    d = tmp_path / name
    with zipfile.ZipFile(built[name]) as z:
        z.extractall(d)
    r, libs = run_c_host(chost, ["-n", "1000", "-h", "0.01", *ALONE[name], f"m={d}"])
    assert r.returncode == 0, r.stderr[-2000:]
    assert f"# m: {name}.so, 34 of 34 FMI 2.0 functions found" in r.stdout
    assert "steps = 1000 of 1000, t = 10" in r.stdout
    out = C.parse(r.stdout)
    assert len(out) >= 4 and all(math.isfinite(v) for v in out.values())
    _no_python_loaded(libs)


def _scenario(kind: str, stop: float, tmp: Path) -> dict:
    if kind == "one_auv":
        sc = copy.deepcopy(H.ONE_AUV)
        sc["fmus"] = {k: f"builtin:{v}" for k, v in NATIVE.items()}
    else:
        with open(ROOT / "scenarios" / "formation_native.toml", "rb") as fh:
            sc = tomllib.load(fh)
        sc["simulation"]["algorithm"] = "jacobi"   # the hosts are Jacobi masters
    sc["simulation"]["stop"] = stop
    # the hosts hold every input over the step (no FMI input derivatives): so does our run here
    sc["simulation"]["input_derivatives"] = "off"
    sc["outputs"] = {"directory": str(tmp), "signals": ["*"]}
    return sc


def _ours(sc):
    from pppauv_cosim import run_scenario
    from pppauv_cosim.execution.run import setup
    res = run_scenario(sc, postprocess=False)
    assert res.ok, res.message
    return setup(sc), res.series


@pytest.mark.parametrize("kind,stop", [("one_auv", 100.0), ("formation", 60.0)])
def test_c_host_closed_loop_equals_our_jacobi_run(built, chost, kind, stop, tmp_path, capsys):
    system, ours = _ours(_scenario(kind, stop, tmp_path / "runs"))
    assert all(Path(i.fmu.path).stem in TWIN for i in system.instances.values())
    folders = C.unpack(system, tmp_path / "fmus")
    t0 = time.perf_counter()
    r, libs = run_c_host(chost, C.host_args(system, folders))
    wall = time.perf_counter() - t0
    assert r.returncode == 0, r.stderr[-2000:]
    n = system.simulation.n_steps
    assert f"# steps = {n} of {n}" in r.stdout
    _no_python_loaded(libs)
    final = C.parse(r.stdout)
    names = {f"{s.instance}.{s.var.name}" for s in system.signals}
    assert names <= set(final)              # every recorded signal is an output it printed
    worst, where, same, count = C.final_differences(ours, final)
    assert count == len(names) and ours["time"][-1] == pytest.approx(stop, abs=1e-9)
    with capsys.disabled():
        print(f"\n  C host, {kind} ({len(system.instances)} native FMUs, {stop:g} s, {n} steps): "
              f"{wall:.2f} s wall, step loop {C.loop_seconds(r.stdout):.3f} s; final values vs "
              f"our Jacobi run: {same}/{count} identical, max rel {worst:.3g} ({where})")
    assert worst <= C_HOST_REL, (where, worst)


# ------------------------------------------------------------------ ecospy and libcosimpy

@pytest.fixture(scope="module")
def formation(built, tmp_path_factory):
    """The all-native formation (Jacobi, 20 s): (scenario, System, our series)."""
    sc = _scenario("formation", HOST_STOP, tmp_path_factory.mktemp("runs"))
    system, ours = _ours(sc)
    return sc, system, ours


def _check(system, ours, theirs, host, capsys):
    tight = [k for k in theirs if k != "time" and "_ctrl." not in k]
    loose = [k for k in theirs if "_ctrl." in k]
    ints = [f"{i}.{v}" for i, v, k in H.signal_list(system) if k == "I"]
    a_t, r_t, w_t, n = H.compare(ours, theirs, tight)
    a_l, r_l, w_l, _ = H.compare(ours, theirs, loose)
    with capsys.disabled():
        print(f"\n  {host} vs ours, all-native formation (jacobi, h = 0.01 s, {HOST_STOP} s, "
              f"{n} samples x {len(theirs) - 1} signals): plant/reference/disturbance max |d| = "
              f"{a_t:.3g} (rel {r_t:.3g}, {w_t}); controller max |d| = {a_l:.3g} (rel {r_l:.3g}, "
              f"{w_l})")
    assert n >= HOST_STOP / 0.1 and len(theirs) - 1 == len(system.signals)
    assert r_t <= TIGHT_REL, (w_t, r_t)
    assert r_l <= LOOSE_REL, (w_l, r_l)
    assert ints and H.compare(ours, theirs, ints)[0] == 0.0
    assert H.finite_series(theirs)


def test_ecos_in_process_runs_the_native_formation(formation, capsys):
    sc, system, ours = formation
    t0 = time.perf_counter()
    theirs = H.run_ecos(system)
    wall = time.perf_counter() - t0
    with capsys.disabled():
        print(f"\n  ecos in-process, 12 native FMUs: {1e6 * wall / system.simulation.n_steps:.0f}"
              " us per macro step (incl. setup)")
    _check(system, ours, theirs, "ecos", capsys)


def test_libcosim_in_process_runs_the_native_formation(formation, capsys):
    sc, system, ours = formation
    t0 = time.perf_counter()
    theirs, keep = H.run_cosim(system)
    wall = time.perf_counter() - t0
    with capsys.disabled():
        print(f"\n  libcosim in-process, 12 native FMUs: "
              f"{1e6 * wall / system.simulation.n_steps:.0f} us per macro step (incl. setup)")
    _check(system, ours, theirs, "libcosim", capsys)
    del keep


@pytest.mark.parametrize("host", ["ecos", "libcosim"])
def test_host_equals_a_jacobi_loop_with_its_time_arithmetic(formation, host, tmp_path):
    from pppauv_cosim.execution.run import setup
    sc = copy.deepcopy(formation[0])
    sc["simulation"]["stop"] = 5.0
    system = setup(sc)
    if host == "ecos":
        theirs = H.run_ecos(system)
    else:
        theirs, keep = H.run_cosim(system)
    a, r, w, n = H.compare(H.jacobi_loop(system, host), theirs)
    assert n >= 50 and a == 0.0, (H.TIME_ARITHMETIC[host], w, a)


def test_ecos_out_of_process_without_ld_preload(formation, tmp_path, capsys):
    """Every instance in its own proxyfmu process (a C++ program): the native FMUs need neither
    LD_PRELOAD of libpython nor PYTHONPATH, which the pythonfmu FMUs do."""
    ecospy = H.need("ecospy")
    src = Path(ecospy.__file__).parent / "binaries" / "proxyfmu"
    if not src.exists():
        pytest.skip(f"ecospy ships no proxyfmu binary ({src})")
    shutil.copy2(src, tmp_path / "proxyfmu")
    (tmp_path / "proxyfmu").chmod(0o755)         # the wheel's copy lacks the execute bit
    sc = copy.deepcopy(formation[0])
    sc["simulation"]["stop"] = 2.0
    (tmp_path / "sc.json").write_text(json.dumps(sc))
    env = {k: v for k, v in os.environ.items() if k not in ("LD_PRELOAD", "PYTHONPATH")}
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, H.__file__, "proxy", str(tmp_path / "sc.json"),
                        str(tmp_path / "out.json")], env=env, cwd=tmp_path, capture_output=True,
                       text=True, timeout=300)
    wall = time.perf_counter() - t0
    assert (tmp_path / "out.json").exists(), (r.returncode, r.stdout[-2000:], r.stderr[-3000:])
    out = json.loads((tmp_path / "out.json").read_text())
    series = {k: np.array(v) for k, v in out["series"].items()}
    from pppauv_cosim.execution.run import setup
    system = setup(sc)
    inproc = H.run_ecos(system)
    a, rel, w, n = H.compare(inproc, series)
    with capsys.disabled():
        print(f"\n  ecos proxyfmu, 12 native FMUs in 12 proxy processes, no LD_PRELOAD: startup "
              f"{out['startup_s']:.2f} s, {out['us_per_step']:.0f} us per macro step, "
              f"{wall:.2f} s wall for {out['n_steps']} steps; vs in-process ecos max |d| = {a:.3g}")
    assert n == out["n_steps"] // system.simulation.record_every + 1
    assert a == 0.0, (w, a)
    assert H.compare(formation[2], series)[1] <= LOOSE_REL


# ---------------------------------------------------------------------------- fmpy alone

def _simulate_kw(name):
    kw = dict(stop_time=5.0, output_interval=0.01)
    t = np.arange(0.0, 5.01, 0.01)
    if name == "NativeAuvPlant":
        sig = np.zeros(len(t), dtype=[("time", float), ("tau_X", float), ("tau_N", float),
                                      ("current_speed", float)])
        sig["time"], sig["tau_X"], sig["tau_N"] = t, 5.0 + np.sin(t), 0.3 * np.cos(t)
        sig["current_speed"] = 0.2
        kw.update(input=sig, start_values={"u0": 0.5, "psi0": 0.3})
    elif name == "NativePPController":
        sig = np.zeros(len(t), dtype=[("time", float), ("x", float), ("u", float),
                                      ("x_d", float), ("x_d_dot", float), ("y_d", float)])
        sig["time"], sig["x"], sig["u"] = t, 52.0 + 0.3 * t, 0.3
        sig["x_d"], sig["x_d_dot"], sig["y_d"] = 60.0 + 0.35 * t, 0.35, np.sin(0.1 * t)
        kw.update(input=sig)
    elif name == "NativeFormationReference":
        kw.update(start_values={"side": 1})
    return kw


@pytest.mark.parametrize("name", list(NATIVE.values()))
def test_fmpy_simulate_fmu_gives_the_twins_results(built, name, capsys):
    from fmpy import simulate_fmu
    kw = _simulate_kw(name)
    r = simulate_fmu(str(built[name]), **kw)
    ref = simulate_fmu(str(built[TWIN[name]]), **kw)
    assert abs(r["time"][-1] - 5.0) < 1e-9 and len(r) == len(ref) == 501
    assert r.dtype.names == ref.dtype.names
    worst = 0.0
    for n in r.dtype.names:
        a, b = np.asarray(r[n], float), np.asarray(ref[n], float)
        assert np.all(np.isfinite(a)), n
        worst = max(worst, float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1.0))))
        if name == "NativeAuvPlant":
            assert np.allclose(a, b, rtol=1e-9, atol=1e-9), n
        else:
            assert np.array_equal(a, b), n           # those twins are bit-identical
    moving = [n for n in r.dtype.names if n != "time" and np.ptp(r[n]) > 0]
    assert moving, "nothing changed in 5 s"
    with capsys.disabled():
        print(f"\n  fmpy.simulate_fmu {name} vs {TWIN[name]}: {len(r.dtype.names) - 1} outputs x "
              f"{len(r)} samples, max rel difference {worst:.3g}")
