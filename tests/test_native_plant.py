"""NativeAuvPlant: the REMUS 100 plant as a native C FMI 2.0 FMU (issue 4 item 4).

* built from fmu_src/native/plant/ by pppauv_cosim.fmus.native_build (gcc, fmpy's FMI headers),
  rebuilt only when stale, a clear error without gcc;
* ``fmpy validate`` clean, exactly the variables of the pythonfmu AuvPlant;
* agrees with the pythonfmu AuvPlant to 1e-9 over 100 s with the same inputs (tau sequence with
  saturation, disturbance, current), every output at every step;
* FMU state get/set/serialize round trips; illegal calls answered with fmi2Error and a log line;
* runs in a C host without Python (and clean under valgrind), in fmpy.simulate_fmu, and in the
  orchestrator via scenarios/formation_native_plant.toml.
"""
from __future__ import annotations

import ctypes
import math
import shutil
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import calloc, free
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2Real, fmi2ValueReference)

from native_util import Inst, status
from pppauv_cosim.fmus import native_build as nb

ROOT = Path(__file__).resolve().parents[1]
OUT = ["x", "y", "z", "theta", "psi", "u", "v", "w", "q", "r",
       "x_dot", "y_dot", "z_dot", "theta_dot", "psi_dot"]
IN = ["tau_X", "tau_Y", "tau_Z", "tau_M", "tau_N", "dist_x", "dist_y", "dist_z", "dist_theta",
      "dist_psi", "current_speed", "current_direction"]
#: initial state and saturation limits of the agreement runs (tau_X and tau_N saturate)
PARAMS = dict(x0=60.0, y0=1.0, z0=2.0, theta0=0.05, psi0=1.5707963267948966, u0=0.3, v0=0.01,
              r0=0.01, tau_X_max=4.0, tau_N_max=0.6)
REL_TOL = 1e-9


def inputs(t):
    """The input sequence (the same formulas as inputs() in fmu_src/native/plant/c_host.c)."""
    return [3.0 + 1.5 * math.sin(0.2 * t), 2.0 * math.sin(0.13 * t + 0.3),
            -1.0 + 2.0 * math.sin(0.07 * t), 0.3 * math.sin(0.31 * t), 0.8 * math.cos(0.17 * t),
            0.02 * math.sin(0.5 * t), 0.01 * math.cos(0.3 * t), 0.015 * math.sin(0.2 * t + 1.0),
            0.002 * math.sin(0.4 * t), 0.003 * math.cos(0.25 * t),
            0.5 if t >= 5.0 else 0.0, 0.5235987755982988]


@pytest.fixture(scope="session")
def native():
    from pppauv_cosim.fmus.build import build_dir
    return nb.build_native_plant(build_dir() / "NativeAuvPlant.fmu", log=None)


def errors(inst):
    return inst.errors()


def run(path, n, h=0.01, params=PARAMS, steps=None, timing=False):
    """n steps with inputs(t); returns the outputs after every step (and µs per doStep)."""
    f = Inst(path).start(params)
    vin = (fmi2ValueReference * len(IN))(*[f.vr[n_] for n_ in IN])
    vout = (fmi2ValueReference * len(OUT))(*[f.vr[n_] for n_ in OUT])
    ubuf, ybuf = (fmi2Real * len(IN))(), (fmi2Real * len(OUT))()
    setr, getr, dostep, c = (f.fmu.fmi2SetReal, f.fmu.fmi2GetReal, f.fmu.fmi2DoStep,
                             f.fmu.component)
    rows, t, cost = [], 0.0, 0.0
    for k in range(n):
        hk = steps[k % len(steps)] if steps else h
        tk = t if steps else k * h
        ubuf[:] = inputs(tk)
        setr(c, vin, len(IN), ubuf)
        t0 = time.perf_counter()
        dostep(c, tk, hk, 1)
        cost += time.perf_counter() - t0
        getr(c, vout, len(OUT), ybuf)
        rows.append(list(ybuf))
        t = tk + hk
    f.fmu.terminate()
    f.free()
    return (rows, 1e6 * cost / n) if timing else rows


def compare(a, b):
    """(max abs difference, max difference relative to max(|x|, 1)) over all outputs and steps."""
    mabs = mrel = 0.0
    for ra, rb in zip(a, b, strict=True):
        for x, y in zip(ra, rb):
            d = abs(x - y)
            mabs = max(mabs, d)
            mrel = max(mrel, d / max(abs(x), 1.0))
    return mabs, mrel


# ------------------------------------------------------------------------------------ build

def test_build_is_stamped_and_only_rebuilt_when_stale(native, tmp_path):
    with zipfile.ZipFile(native) as z:
        names = set(z.namelist())
        import json
        stamp = json.loads(z.read(nb.STAMP))
    assert {"modelDescription.xml", "binaries/linux64/NativeAuvPlant.so", "sources/auv_plant.c",
            "sources/auv_plant_vars.h"} <= names
    assert stamp["source_sha256"] == nb.native_source_hash() and not nb.is_native_stale(native)
    dest = tmp_path / "NativeAuvPlant.fmu"
    logs = []
    assert nb.build_native_plant(tmp_path, log=logs.append) == dest     # a directory is accepted
    mtime = dest.stat().st_mtime_ns
    assert nb.build_native_plant(dest, log=logs.append) == dest
    assert dest.stat().st_mtime_ns == mtime and logs[-1].endswith("is up to date")


def test_missing_compiler_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setenv("PPPAUV_CC", "no-such-compiler-pppauv")
    with pytest.raises(nb.NativeBuildError, match="not found on PATH.*gcc"):
        nb.build_native_plant(tmp_path / "x.fmu", log=None, force=True)
    assert not (tmp_path / "x.fmu").exists()


def test_compiles_without_warnings_even_pedantic(tmp_path):
    spec = nb.spec_of("NativeAuvPlant")
    nb.generate(spec.name, tmp_path, "{test}")
    diag = nb.compile_shared([nb.COMMON / "fmi2_slave.c", *spec.source_files], tmp_path / "x.so",
                             None, [tmp_path, spec.dir, nb.COMMON, nb.fmi_headers_dir()],
                             extra_flags=["-pedantic", "-Werror"])
    assert diag.strip() == ""


# ------------------------------------------------------------------------ model description

def test_fmpy_validate_is_clean(native):
    from fmpy.validation import validate_fmu
    assert validate_fmu(str(native)) == []


def test_exactly_the_variables_of_the_python_plant(native, fmus):
    """Same names, value references, causality, variability, initial, units, start, min, max and
    descriptions as the pythonfmu AuvPlant: a scenario can swap one for the other."""
    def table(path):
        md = read_model_description(str(path))
        return [(v.name, v.valueReference, v.type, v.causality, v.variability, v.initial,
                 v.unit, None if v.start is None else float(v.start),
                 None if v.min is None else float(v.min), None if v.max is None else float(v.max),
                 v.description) for v in md.modelVariables], md
    nat, md_n = table(native)
    py, md_p = table(fmus["AuvPlant"])
    assert nat == py
    assert ([(u.variable.name, u.dependencies) for u in md_n.outputs]
            == [(u.variable.name, u.dependencies) for u in md_p.outputs])
    assert [u.variable.name for u in md_n.initialUnknowns] == [u.variable.name for u in md_p.initialUnknowns]
    assert {u.name for u in md_n.unitDefinitions} == {u.name for u in md_p.unitDefinitions}
    cs = md_n.coSimulation
    assert cs.modelIdentifier == "NativeAuvPlant" and cs.canGetAndSetFMUstate and cs.canSerializeFMUstate
    assert not cs.needsExecutionTool


# ---------------------------------------------------------------------------- agreement

def test_agrees_with_the_python_plant_to_1e9_over_100_s(native, fmus, capsys):
    """h = 0.01, 10 000 steps, tau sequence with saturation, disturbance, 0.5 m/s current from
    t = 5 s: all 15 outputs at every step."""
    a, cost_py = run(fmus["AuvPlant"], 10000, timing=True)
    b, cost_c = run(native, 10000, timing=True)
    mabs, mrel = compare(a, b)
    with capsys.disabled():
        print(f"\n[native plant] 100 s, h = 0.01: max |diff| = {mabs:.3g}, max rel = {mrel:.3g}; "
              f"doStep via fmpy: python {cost_py:.1f} us, native {cost_c:.2f} us")
    assert mrel <= REL_TOL
    assert max(abs(r[3]) for r in a) > 0.3 and a[-1][0] > 100.0   # the run does something


def test_agrees_with_sub_steps_and_variable_communication_steps(native, fmus):
    """max_internal_step = 0.003 (several RK4 sub-steps), alternating h = 0.01 / 0.025 / 0.007."""
    params = dict(PARAMS, max_internal_step=0.003)
    steps = [0.01, 0.025, 0.007]
    a = run(fmus["AuvPlant"], 1500, params=params, steps=steps)
    b = run(native, 1500, params=params, steps=steps)
    assert compare(a, b)[1] <= REL_TOL


def test_matches_the_math_module_rk4(native):
    from pppauv_cosim.fmu_src.pppmath import vehicle as V
    p = Inst(native).start(dict(psi0=0.3, u0=1.0, max_internal_step=0.005))
    tau = [10.0, -2.0, 1.0, 0.3, -0.1]
    p.set(dict(zip(IN[:5], tau)))
    p.set({"dist_x": 0.1, "current_speed": 0.2, "current_direction": 0.5})
    veh = V.Vehicle()
    eta, nu = [0.0, 0.0, 0.0, 0.0, 0.3], [1.0, 0.0, 0.0, 0.0, 0.0]
    for k in range(100):
        p.fmu.doStep(k * 0.01, 0.01)
        for _ in range(2):
            eta, nu = veh.rk4_step(eta, nu, tau, [0.1, 0, 0, 0, 0], 0.2, 0.5, 0.005)
    got = p.get(*OUT[:10])
    assert got == pytest.approx(eta + nu, abs=1e-13)
    assert p.get(*OUT[10:]) == pytest.approx(V.j_apply(eta, nu), abs=1e-13)
    p.free()


def test_initial_outputs_in_initialization_mode(native):
    """Outputs are InitialUnknowns: in initialization mode they follow x0 ... r0."""
    p = Inst(native)
    p.fmu.setupExperiment(startTime=0.0)
    p.fmu.enterInitializationMode()
    p.set({"x0": 5.0, "psi0": 0.5, "u0": 2.0})
    x, psi, xd, yd = p.get("x", "psi", "x_dot", "y_dot")
    assert (x, psi) == (5.0, 0.5) and xd == pytest.approx(2 * math.cos(0.5)) and yd == pytest.approx(2 * math.sin(0.5))
    p.fmu.exitInitializationMode()
    assert p.get("x", "u") == [5.0, 2.0]
    p.free()


# --------------------------------------------------------------------------------- state

def _drive(p, t0, n, h=0.01):
    for k in range(n):
        t = t0 + k * h
        p.set(dict(zip(IN, inputs(t))))
        p.fmu.doStep(t, h)
    return p.get(*OUT)


def test_fmu_state_round_trips(native):
    p = Inst(native, "a").start(PARAMS)
    _drive(p, 0.0, 500)
    s = p.fmu.getFMUstate()
    ref = _drive(p, 5.0, 500)
    p.fmu.setFMUstate(s)
    assert _drive(p, 5.0, 500) == ref                      # bit for bit
    again = p.fmu.getFMUstate()
    p.fmu.fmi2GetFMUstate(p.fmu.component, ctypes.byref(s))  # reuse of an existing state object
    blob = p.fmu.serializeFMUstate(s)
    q = Inst(native, "b")                                  # a fresh instance, never initialized
    qs = q.fmu.deSerializeFMUstate(blob)
    q.fmu.setFMUstate(qs)
    assert q.get(*OUT) == p.get(*OUT)
    assert _drive(q, 10.0, 300) == _drive(p, 10.0, 300)
    # a state taken before initialization brings the instance back to that phase
    r = Inst(native, "c")
    fresh = r.fmu.getFMUstate()
    r.start(PARAMS)
    _drive(r, 0.0, 10)
    r.fmu.setFMUstate(fresh)
    assert status(r.fmu.doStep, 0.0, 0.01) == 3
    for inst, st in ((p, s), (p, again), (q, qs), (r, fresh)):
        inst.fmu.freeFMUstate(st)
    for inst in (p, q, r):
        inst.free()


def test_corrupt_serialized_state_is_refused(native):
    p = Inst(native).start(PARAMS)
    blob = bytearray(p.fmu.serializeFMUstate(p.fmu.getFMUstate()))
    assert status(p.fmu.deSerializeFMUstate, bytes(blob[:-1])) == 3
    blob[0] ^= 0xFF
    assert status(p.fmu.deSerializeFMUstate, bytes(blob)) == 3
    assert len(errors(p)) == 2 and "not a serialized state" in errors(p)[-1]
    p.free()


# ------------------------------------------------------------------------- error statuses

def test_illegal_calls_are_errors_with_a_log_line(native):
    p = Inst(native)
    f = p.fmu
    assert status(f.doStep, 0.0, 0.01) == 3 and "not allowed in state 'instantiated'" in errors(p)[-1]
    assert status(f.getReal, [0]) == 3                      # get before initialization
    assert status(f.exitInitializationMode) == 3
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    assert status(f.setupExperiment, None, 0.0) == 3
    assert status(f.setReal, [999], [1.0]) == 3 and "unknown value reference 999" in errors(p)[-1]
    assert status(f.getReal, [81]) == 3 and "unknown value reference 81" in errors(p)[-1]
    assert status(f.setReal, [p.vr["x"]], [1.0]) == 3 and "'x'" in errors(p)[-1] and "output" in errors(p)[-1]
    for fn, args in ((f.getInteger, ([0],)), (f.getBoolean, ([0],)), (f.getString, ([0],)),
                     (f.setInteger, ([0], [1])), (f.setBoolean, ([0], [True])),
                     (f.setString, ([0], ["a"]))):
        assert status(fn, *args) == 3 and "unknown value reference 0" in errors(p)[-1]
    assert f.getInteger([]) == [] and f.getBoolean([]) == []
    f.exitInitializationMode()
    assert status(f.doStep, 0.0, -0.01) == 3 and "step size -0.01" in errors(p)[-1]
    assert status(f.doStep, 0.0, 0.0) == 3
    assert status(f.setReal, [p.vr["W"]], [300.0]) == 3 and "fixed parameter" in errors(p)[-1]
    f.doStep(0.0, 0.01)                                     # those were not sticky
    assert status(f.getStatus, 0) == 2                      # fmi2DoStepStatus: discard
    assert f.getRealStatus(2) == 0.01                       # fmi2LastSuccessfulTime
    assert f.getBooleanStatus(3) == 0                       # fmi2Terminated: false
    assert status(f.getIntegerStatus, 0) == 2 and status(f.getStringStatus, 0) == 2
    assert status(f.cancelStep) == 3
    assert status(f.getDirectionalDerivative, [p.vr["x"]], [0], [1.0]) == 3
    assert status(f.setDebugLogging, True, ["noSuchCategory"]) == 3
    f.setDebugLogging(True, ["logStatusError"])
    n = len(p.log)
    p.set({"tau_X": float("nan")})
    assert status(f.doStep, 0.01, 0.01) == 3 and "input 'tau_X' = nan is not finite at t = 0.01" in errors(p)[-1]
    assert status(f.doStep, 0.01, 0.01) == 3 and "refused after an earlier error" in errors(p)[-1]
    assert len(p.log) == n + 2
    f.terminate()
    f.reset()                                               # back to instantiated: usable again
    p.start(PARAMS)
    _drive(p, 0.0, 10)
    f.terminate()
    assert status(f.doStep, 0.1, 0.01) == 3
    p.free()


@pytest.mark.parametrize("params, words", [
    ({"theta_max": 1.6}, "parameter theta_max = 1.6 must lie in (0, pi/2)"),
    ({"theta_max": 0.0}, "parameter theta_max = 0 must lie in (0, pi/2)"),
    ({"X_udot": 100.0}, "not positive definite: M[0][0] = W/g - X_udot"),
    ({"M_qdot": 10.0}, "(parameter M_qdot = 10)"),
    ({"Y_rdot": 80.0, "N_vdot": 80.0}, "mass matrix M = M_RB + M_A is not positive definite (check"),
    ({"W": -1.0}, "parameter W = -1 N must be > 0"),
    ({"Iz": 0.0}, "parameter Iz = 0 kg.m2 must be > 0"),
    ({"x0": float("nan")}, "initial state parameter x0 = nan is not finite"),
    ({"r0": float("inf")}, "initial state parameter r0 = inf is not finite"),
    ({"theta0": 1.3}, "parameter theta0 = 1.3: |theta| = 1.3 rad reached theta_max = 1.2"),
    ({"tau_M_max": 0.0}, "parameter tau_M_max = 0 must be > 0"),
    ({"max_internal_step": -1.0}, "parameter max_internal_step = -1 s must be > 0"),
])
def test_parameter_validation_names_the_parameter(native, params, words):
    p = Inst(native)
    f = p.fmu
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    p.set(params)
    assert status(f.exitInitializationMode) == 3
    assert words in errors(p)[-1] and errors(p)[-1].startswith("initialization failed")
    assert status(f.doStep, 0.0, 0.01) == 3 and "refused after an earlier error" in errors(p)[-1]
    f.reset()
    p.start()                                               # defaults are valid again
    f.doStep(0.0, 0.01)
    p.free()


def test_theta_beyond_theta_max_is_an_error_naming_the_time(native):
    p = Inst(native).start({"u0": 1.5})
    p.set({"tau_M": 40.0})
    t, st = 0.0, 0
    while st == 0 and t < 20.0:
        st = status(p.fmu.doStep, t, 0.1)
        t += 0.1 if st == 0 else 0.0
    assert st == 3
    msg = errors(p)[-1]
    assert "reached theta_max = 1.2 at t = " in msg and msg.startswith(f"t = {t!r}: ")
    assert abs(p.get("theta")[0]) < 1.2                     # outputs: the last good step
    p.free()


def test_wrong_guid_and_model_exchange_are_refused(native):
    md = read_model_description(str(native))
    d = extract(str(native))
    try:
        f = FMU2Slave(guid="{wrong}", unzipDirectory=d, modelIdentifier="NativeAuvPlant",
                      instanceName="g")
        with pytest.raises(Exception, match="Failed to instantiate"):
            f.instantiate()
        lib = ctypes.CDLL(str(Path(d) / "binaries" / "linux64" / "NativeAuvPlant.so"))
        lib.fmi2Instantiate.restype = ctypes.c_void_p
        cb = fmi2CallbackFunctions()
        seen = []
        cb.logger = fmi2CallbackLoggerTYPE(lambda *a: seen.append(a[-1].decode()))
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        assert lib.fmi2Instantiate(b"me", 0, md.guid.encode(), b"", ctypes.byref(cb), 0, 0) is None
        assert "co-simulation FMU only" in seen[-1]
    finally:
        shutil.rmtree(d, ignore_errors=True)


# ------------------------------------------------------------------------- other hosts

def _c_host(native, tmp_path):
    d = tmp_path / "fmu"
    with zipfile.ZipFile(native) as z:
        z.extractall(d)
    exe = tmp_path / "c_host"
    subprocess.run(["gcc", "-O2", "-Wall", "-Wextra", "-Werror", f"-I{nb.fmi_headers_dir()}",
                    f"-I{d / 'sources'}", str(nb.NATIVE_SRC / "c_host.c"), "-o", str(exe),
                    "-ldl", "-lm"], check=True, capture_output=True, text=True)
    return exe, d / "binaries" / "linux64" / "NativeAuvPlant.so"


def test_runs_in_a_c_host_without_python(native, tmp_path):
    exe, so = _c_host(native, tmp_path)
    ldd = subprocess.run(["ldd", str(so)], capture_output=True, text=True).stdout
    assert "python" not in ldd.lower()
    env = {"PATH": "/usr/bin:/bin"}                         # no LD_PRELOAD, PYTHONPATH, venv
    res = subprocess.run([str(exe), str(so), "1000", "0.01", "2000"], capture_output=True,
                         text=True, env=env, timeout=60)
    assert res.returncode == 0, res.stdout + res.stderr
    vals = dict(line.split(" = ") for line in res.stdout.splitlines() if " = " in line)
    assert vals["state round trip identical"] == "1" and vals["illegal calls refused"] == "1"
    assert float(vals["heap bytes per instantiate/free cycle"].split()[0]) < 1.0
    ref = run(native, 1000)[-1]                             # the same library through fmpy
    assert [float(vals[n]) for n in OUT[:10]] == ref[:10]


@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind not installed")
def test_c_host_is_clean_under_valgrind(native, tmp_path):
    exe, so = _c_host(native, tmp_path)
    res = subprocess.run(["valgrind", "-q", "--leak-check=full", "--errors-for-leak-kinds=all",
                          "--error-exitcode=9", str(exe), str(so), "300", "0.01", "50"],
                         capture_output=True, text=True, env={"PATH": "/usr/bin:/bin"}, timeout=120)
    assert res.returncode == 0, res.stderr[-3000:]


def test_fmpy_simulate_fmu(native, fmus):
    """fmpy's own master runs the native FMU alone, with the same result as the Python plant."""
    from fmpy import simulate_fmu
    kw = dict(stop_time=20.0, output_interval=0.1, output=OUT,
              start_values={"tau_X": 3.0, "tau_N": 0.2, "psi0": 0.5, "current_speed": 0.3})
    res = simulate_fmu(str(native), **kw)
    ref = simulate_fmu(str(fmus["AuvPlant"]), **kw)
    assert res["time"][-1] == pytest.approx(20.0) and len(res) == len(ref)
    assert res["x"][-1] > 5.0 and res["u"][-1] > 0.3
    for n in OUT:
        assert list(res[n]) == pytest.approx(list(ref[n]), rel=REL_TOL, abs=REL_TOL)


def test_formation_scenario_with_the_native_plant(native, tmp_path):
    """scenarios/formation_native_plant.toml = formation.toml with the plant FMU by path; the
    closed loop (reference, disturbance, controller, plant, 3 vehicles) gives the same plant
    trajectories as with the pythonfmu plant."""
    import csv
    nat = (ROOT / "scenarios" / "formation_native_plant.toml").read_text()
    py = (ROOT / "scenarios" / "formation.toml").read_text()
    assert 'plant = "builtin:NativeAuvPlant"' in nat
    # the scenarios differ in the plant line only
    strip = lambda s: [ln for ln in s.splitlines() if ln.strip() and not ln.startswith("#")
                       and not ln.startswith("plant =")]
    assert strip(nat) == strip(py)
    out = {}
    for tag, scen in (("native", "formation_native_plant.toml"), ("python", "formation.toml")):
        d = tmp_path / tag
        res = subprocess.run([sys.executable, "-m", "pppauv_cosim.cli", "run",
                              str(ROOT / "scenarios" / scen), "--stop", "2", "--out", str(d),
                              "-q", "--no-postprocess"], capture_output=True, text=True,
                             cwd=str(ROOT), timeout=300)
        assert res.returncode == 0, res.stdout + res.stderr
        with open(d / "timeseries.csv") as fh:
            rows = list(csv.reader(fh))
        out[tag] = rows
    hn, hp = out["native"][0], out["python"][0]
    assert hn == hp
    cols = [i for i, n in enumerate(hn) if n.split(".")[0] in ("leader", "f1", "f2")
            and n.split(".")[-1] in OUT]
    assert len(cols) == 45
    num = lambda v: float(v) if v != "" else math.nan
    for k, (rn, rp) in enumerate(zip(out["native"][1:], out["python"][1:], strict=True)):
        # both plants report x0 ... r0 in initialization mode (InitialUnknowns), so every row,
        # t = 0 included, agrees
        for i in range(1, len(hn)):
            assert num(rn[i]) == pytest.approx(num(rp[i]), rel=REL_TOL, abs=REL_TOL, nan_ok=True), hn[i]
