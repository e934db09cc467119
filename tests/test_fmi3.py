"""The FMI 3.0 Co-Simulation builds of the native blocks (``NativeX.fmi3.fmu``,
``builtin:NativeX@3``; docs/fmi3.md), checked like the FMI 2.0 builds:

* the file: ``fmutool -check`` and ``platforms.check_fmu`` clean (``fmpy validate`` against the
  FMI 3.0 schema, a linux
  and a win64 binary under ``x86_64-linux`` / ``x86_64-windows``), the exported symbols exactly
  the FMI 3.0 functions on both platforms, no libpython (no Python at all);
* the variables: those of the FMI 2.0 build (names, value references, causality, variability,
  initial, units, start, min/max, descriptions, output dependencies and initial unknowns, unit
  definitions, default experiment) with FMI 3.0 types, plus the independent variable ``time``;
* FMPy's ``simulate_fmu`` runs each and gives the FMI 2.0 build's result bit for bit; driven
  step by step with the same inputs, every output equals the FMI 2.0 build's bit for bit;
* conformance over fmpy's FMU3Slave: life cycle, reset and re-initialization, two interleaved
  instances, FMU states in any order, serialization across instances (and a state of the FMI 2.0
  build refused), repeated instantiate/free, illegal calls answered with fmi3Error and a log line
  (then usable after fmi3Reset), the FMI 3.0 features the builds leave out refused.
"""
from __future__ import annotations

import ctypes
import math
import struct
import subprocess
import sys
import zipfile
from pathlib import Path

import native_util
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import FMU3Slave

from pppauv_cosim.fmus import platforms as P
from pppauv_cosim.fmus.native_build import available_names

NATIVE = list(available_names())
OK, WARNING, DISCARD, ERROR, FATAL = 0, 1, 2, 3, 4
TYPE2 = {"Float64": "Real", "Int32": "Integer", "Boolean": "Boolean", "String": "String"}


@pytest.fixture(scope="module")
def fmus():
    from pppauv_cosim.fmus.build import ensure_built
    win = P.find_compiler("win64") is not None      # the DLLs are built when asked for
    return ensure_built(names=NATIVE + [n + "@3" for n in NATIVE], log=None,
                        platforms="linux64,win64" if win else None)


_EXTRACTED: dict = {}


class I3:
    """One instance of an FMI 3.0 FMU through fmpy's FMU3Slave, with a recording logger;
    ``inputs`` / ``outputs``: the value references of its Float64 inputs and outputs."""

    def __init__(self, path, name="inst", logging=True, **instantiate):
        path = str(path)
        if path not in _EXTRACTED:
            _EXTRACTED[path] = (read_model_description(path), extract(path))
        self.md, d = _EXTRACTED[path]
        self.log: list[tuple[int, str]] = []
        real = [v for v in self.md.modelVariables if v.type == "Float64"]
        self.inputs = [v.valueReference for v in real if v.causality == "input"]
        self.outputs = [v.valueReference for v in real if v.causality == "output"]

        def log_message(env, status, category, message):
            self.log.append((status, (message or b"").decode("utf-8", "replace")))

        self.fmu = FMU3Slave(guid=self.md.guid, unzipDirectory=d,
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=name)
        self.fmu.instantiate(loggingOn=logging, logMessage=log_message, **instantiate)

    def init(self, t0=0.0, stop=None):
        self.fmu.enterInitializationMode(startTime=t0, stopTime=stop)
        self.fmu.exitInitializationMode()
        return self

    def drive(self, t0, n, h=0.01, phase=0):
        rows = []
        for k in range(n):
            if self.inputs:
                self.fmu.setFloat64(self.inputs, u(k + phase, len(self.inputs)))
            self.fmu.doStep(t0 + k * h, h)
            rows.append(self.fmu.getFloat64(self.outputs))
        return rows

    def errors(self):
        return [m for s, m in self.log if s >= ERROR]

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


def u(k, n):
    """Deterministic small inputs (as tests/test_conformance.py's)."""
    return [0.01 * math.sin(0.3 * k + j) for j in range(n)]


def bits(rows):
    return [[struct.pack("<d", x) for x in r] for r in rows]


def status(fn, *args, **kw):
    try:
        fn(*args, **kw)
        return OK
    except FMICallException as exc:
        return exc.status


# ---------------------------------------------------------------------------------- the file

@pytest.mark.parametrize("name", NATIVE)
def test_fmi3_build_is_clean_with_exactly_the_fmi3_exports_and_no_python(fmus, name, tmp_path):
    fmu = fmus[name + "@3"]
    assert fmu.name == f"{name}.fmi3.fmu" and fmu.parent == fmus[name].parent
    assert P.check_fmu(fmu) == []            # fmpy validate (FMI 3.0 schema) + both binaries
    res = subprocess.run([str(Path(sys.executable).parent / "fmutool"), "-input", str(fmu),
                          "-check"], capture_output=True, text=True, timeout=120)
    text = res.stdout + res.stderr
    assert res.returncode == 0 and "No semantic error against the FMI-3 standard." in text, text
    assert not [ln for ln in text.splitlines() if ln.startswith(("ERROR", "CRITICAL", "WARNING"))]
    md = read_model_description(str(fmu))
    assert md.fmiVersion == "3.0" and md.modelExchange is None
    cs = md.coSimulation
    assert cs.modelIdentifier == name
    assert (cs.canGetAndSetFMUstate, cs.canSerializeFMUstate) == (True, True)   # fmpy's names
    assert not cs.hasEventMode and not cs.providesIntermediateUpdate
    win = P.find_compiler("win64") is not None      # mingw-w64: the DLL is built too
    with zipfile.ZipFile(fmu) as z:
        bins = sorted(n for n in z.namelist() if n.startswith("binaries/"))
        assert bins == [f"binaries/x86_64-linux/{name}.so"] + (
            [f"binaries/x86_64-windows/{name}.dll"] if win else [])
        so = z.extract(bins[0], tmp_path)
        dll = z.extract(bins[1], tmp_path) if win else None
    nm = subprocess.run(["nm", "-D", "--defined-only", so], capture_output=True, text=True,
                        check=True).stdout
    exported = sorted(ln.split()[-1] for ln in nm.splitlines() if ln.split()[1:2] == ["T"])
    assert exported == sorted(P.FMI3_FUNCTIONS) and len(exported) == 75
    needed = subprocess.run(["objdump", "-p", so], capture_output=True, text=True,
                            check=True).stdout
    libs = [ln.split()[1] for ln in needed.splitlines() if ln.strip().startswith("NEEDED")]
    assert libs and not [x for x in libs if "python" in x.lower()], libs
    if win:
        pe = P.pe_info(dll)
        assert sorted(pe.exports) == sorted(P.FMI3_FUNCTIONS)
        assert all(P.is_system_dll(x) for x in pe.imports), pe.imports
        assert not [x for x in pe.imports if "python" in x.lower()]


@pytest.mark.parametrize("name", NATIVE)
def test_fmi3_variables_are_the_fmi2_builds(fmus, name):
    t2, out2, init2, units2, md2 = native_util.variable_table(fmus[name])
    t3, out3, init3, units3, md3 = native_util.variable_table(fmus[name + "@3"])
    time = [r for r in t3 if dict(r)["causality"] == "independent"]
    assert len(time) == 1 and dict(time[0])["name"] == "time"
    assert dict(time[0])["valueReference"] == max(v.valueReference for v in md2.modelVariables) + 1

    def norm(row):
        d = dict(row)
        d["type"] = TYPE2[d["type"]] if d["type"] in TYPE2 else d["type"]
        d["clocks"] = d["clocks"] or None       # fmpy: [] (FMI 2.0) / None (FMI 3.0)
        if d["type"] == "Boolean" and d["start"] is not None:
            d["start"] = str(d["start"]).lower() in ("true", "1")
        return d

    assert [norm(r) for r in t3 if r not in time] == [norm(r) for r in t2]
    assert (out3, init3, units3) == (out2, init2, units2)
    de2, de3 = md2.defaultExperiment, md3.defaultExperiment
    assert (de3.startTime, de3.stopTime, de3.stepSize) == (de2.startTime, de2.stopTime,
                                                           de2.stepSize)
    assert md3.guid != md2.guid                # two builds: another instantiation token


# ------------------------------------------------------------------------ bit-identical results

@pytest.mark.parametrize("name", NATIVE)
def test_simulate_fmu_gives_the_fmi2_result_bit_for_bit(fmus, name):
    import fmpy
    import numpy as np

    kw = dict(stop_time=0.5, step_size=0.01, output_interval=0.01)
    r3 = fmpy.simulate_fmu(str(fmus[name + "@3"]), **kw)
    r2 = fmpy.simulate_fmu(str(fmus[name]), **kw)
    assert r3.dtype.names == r2.dtype.names and len(r3) == len(r2) == 51
    for col in r2.dtype.names:
        assert np.array_equal(r3[col], r2[col]), col
    assert all(np.all(np.isfinite(r3[c])) for c in r3.dtype.names if r3[c].dtype.kind == "f")


@pytest.mark.parametrize("name", NATIVE)
def test_driven_step_by_step_every_output_equals_the_fmi2_build(fmus, name):
    a = I3(fmus[name + "@3"], "fmi3").init()
    b = native_util.Inst(fmus[name], "fmi2")
    b.fmu.setupExperiment(startTime=0.0)
    b.fmu.enterInitializationMode()
    b.fmu.exitInitializationMode()
    outs = [v for v in a.md.modelVariables if v.causality == "output"]
    by = {t: [v.valueReference for v in outs if v.type == t] for t in ("Float64", "Int32",
                                                                       "Boolean")}
    ins = a.inputs
    for k in range(300):
        if ins:
            vals = u(k, len(ins))
            a.fmu.setFloat64(ins, vals)
            b.fmu.setReal(ins, vals)
        a.fmu.doStep(0.01 * k, 0.01)
        b.fmu.doStep(0.01 * k, 0.01)
        assert bits([a.fmu.getFloat64(by["Float64"])]) == bits([b.fmu.getReal(by["Float64"])]), k
        if by["Int32"]:
            assert a.fmu.getInt32(by["Int32"]) == b.fmu.getInteger(by["Int32"]), k
        if by["Boolean"]:
            assert a.fmu.getBoolean(by["Boolean"]) == [bool(x) for x in
                                                       b.fmu.getBoolean(by["Boolean"])], k
    assert not a.errors() and not [m for s, m in b.log if s >= ERROR]
    a.close()
    b.fmu.terminate()
    b.fmu.freeInstance()


# ---------------------------------------------------------------------------------- conformance

@pytest.mark.parametrize("name", NATIVE)
def test_life_cycle_reset_and_interleaved_instances(fmus, name):
    path = fmus[name + "@3"]
    p = I3(path, "p")
    assert p.fmu.getVersion() == "3.0"
    p.fmu.enterInitializationMode(tolerance=1e-6, startTime=0.0, stopTime=2.0)
    if p.inputs:
        p.fmu.setFloat64(p.inputs, u(1, len(p.inputs)))
    init_out = p.fmu.getFloat64(p.outputs)        # InitialUnknowns: computed in init mode
    p.fmu.exitInitializationMode()
    assert all(math.isfinite(x) for x in init_out)
    ref = p.drive(0.0, 40)
    _, _, _, last = p.fmu.doStep(0.4, 0.005)
    assert last == 0.405
    time_vr = next(v.valueReference for v in p.md.modelVariables if v.name == "time")
    assert p.fmu.getFloat64([time_vr, p.outputs[0]])[0] == 0.405
    p.fmu.terminate()
    p.fmu.reset()
    p.init()
    assert p.drive(0.0, 40) == ref                # reset after terminate reproduces the run
    p.fmu.reset()
    p.init()
    assert p.drive(0.0, 40) == ref                # reset in step mode
    p.fmu.reset()
    p.init(t0=7.5)
    late = p.drive(7.5, 20)
    q = I3(path, "fresh").init(t0=7.5)
    assert q.drive(7.5, 20) == late               # re-initialized at 7.5 = a fresh instance there
    a, b = I3(path, "a").init(), I3(path, "b").init()
    ra, rb = [], []
    for k in range(20):
        ra += a.drive(0.01 * k, 1, phase=k)
        rb += b.drive(0.01 * k, 1, phase=k + 3)
    solo = I3(path, "solo").init()
    assert ra == ref[:20] and rb == solo.drive(0.0, 20, phase=3)
    assert not p.errors() + q.errors() + a.errors() + b.errors()
    for i in (p, q, a, b, solo):
        i.close()


@pytest.mark.parametrize("name", NATIVE)
def test_fmu_states_any_order_serialized_across_instances(fmus, name):
    path = fmus[name + "@3"]
    p = I3(path, "p").init()
    p.drive(0.0, 10)
    s1 = p.fmu.getFMUState()
    a = p.drive(0.1, 10, phase=10)
    s2 = p.fmu.getFMUState()
    b = p.drive(0.2, 10, phase=20)
    p.fmu.setFMUState(s2)
    assert p.drive(0.2, 10, phase=20) == b
    p.fmu.setFMUState(s1)
    assert p.drive(0.1, 10, phase=10) == a
    blob = p.fmu.serializeFMUState(s1)
    n = ctypes.c_size_t()
    assert p.fmu.fmi3SerializedFMUStateSize(p.fmu.component, s1, ctypes.byref(n)) == OK
    assert n.value == len(blob) > 0
    q = I3(path, "q").init()
    q.drive(0.0, 3, phase=99)
    qs = q.fmu.deserializeFMUState(blob)
    q.fmu.setFMUState(qs)
    assert q.drive(0.1, 10, phase=10) == a
    assert q.fmu.serializeFMUState(qs) == blob
    # a state serialized by the FMI 2.0 build is another build's: refused, named
    f2 = native_util.Inst(fmus[name], "fmi2")
    f2.fmu.setupExperiment(startTime=0.0)
    f2.fmu.enterInitializationMode()
    f2.fmu.exitInitializationMode()
    blob2 = f2.fmu.serializeFMUstate(f2.fmu.getFMUstate())
    assert len(blob2) == len(blob)
    assert status(q.fmu.deserializeFMUState, blob2) == ERROR
    assert any("serialized by another build" in m for m in q.errors())
    for inst, st in ((p, s1), (p, s2), (q, qs)):
        inst.fmu.freeFMUState(st)
    p.close()
    q.close()


@pytest.mark.parametrize("name", NATIVE)
def test_repeated_instantiate_free_keeps_memory_flat(fmus, name, capsys):
    path = fmus[name + "@3"]
    I3(path)                                        # extracted, read
    md, d = _EXTRACTED[str(path)]
    f = FMU3Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=name, instanceName="m")

    def rss():
        with open("/proc/self/status") as fh:
            return next(int(ln.split()[1]) for ln in fh if ln.startswith("VmRSS:"))

    def cycle():
        f.instantiate()
        f.enterInitializationMode(startTime=0.0)
        f.exitInitializationMode()
        f.doStep(0.0, 0.01)
        f.terminate()
        f.fmi3FreeInstance(f.component)             # raw: no dlclose between cycles

    for _ in range(200):
        cycle()
    r0 = rss()
    n = 2000
    for _ in range(n):
        cycle()
    kb = (rss() - r0) / n
    with capsys.disabled():
        print(f"\n  {name}@3: {kb:.3f} KB RSS per instantiate/free cycle ({n} cycles)")
    assert kb < 4.0


@pytest.mark.parametrize("name", NATIVE)
def test_illegal_calls_are_errors_with_a_log_line_and_reset_recovers(fmus, name):
    path = fmus[name + "@3"]
    p = I3(path)
    par = next(v for v in p.md.modelVariables
               if v.causality == "parameter" and v.type == "Float64")

    def answered(fn, *args, word, **kw):
        n = len(p.log)
        assert status(fn, *args, **kw) == ERROR
        lines = [m for s, m in p.log[n:] if s >= ERROR]
        assert any(word in m for m in lines), (word, p.log[n:])
        assert not any("fmi2" in m for m in lines), lines      # FMI 3.0 names in every message

    def recovered():
        p.fmu.reset()
        p.init()
        p.drive(0.0, 2)
        p.fmu.reset()

    answered(p.fmu.doStep, 0.0, 0.01, word="fmi3DoStep")                 # instantiated
    p.fmu.enterInitializationMode(startTime=0.0)
    answered(p.fmu.doStep, 0.0, 0.01, word="not allowed in state 'initialization mode'")
    recovered()
    p.init()
    answered(p.fmu.getFloat64, [999_999], word="unknown value reference 999999")
    answered(p.fmu.setFloat64, [999_999], [1.0], word="fmi3SetFloat64: unknown value reference")
    answered(p.fmu.doStep, 0.0, -0.01, word="step size -0.01")
    answered(p.fmu.doStep, 0.0, 0.0, word="step size 0 ")
    time_vr = next(v.valueReference for v in p.md.modelVariables if v.name == "time")
    answered(p.fmu.setFloat64, [time_vr], [1.0], word="independent variable")
    answered(p.fmu.getFloat32, [0], word="no Float32 variables")
    answered(p.fmu.enterEventMode, word="no event mode")
    answered(p.fmu.fmi3EnterStepMode, p.fmu.component, word="no event mode")
    n3 = ctypes.c_size_t()
    answered(p.fmu.fmi3GetNumberOfVariableDependencies, p.fmu.component, 0, ctypes.byref(n3),
             word="providesPerElementDependencies = false")
    vals = (ctypes.c_double * 2)()
    vr = (ctypes.c_uint32 * 1)(p.outputs[0])
    answered(p.fmu.fmi3GetFloat64, p.fmu.component, vr, 1, vals, 2, word="nValues = 2")
    p.drive(0.0, 2)                                 # host errors are not sticky
    if p.inputs:
        p.fmu.setFloat64([p.inputs[0]], [math.nan])
        answered(p.fmu.doStep, 0.02, 0.01, word="= nan is not finite")
        answered(p.fmu.doStep, 0.03, 0.01, word="refused after an earlier error")   # sticky
        recovered()
    else:
        p.fmu.reset()
    p.fmu.enterInitializationMode(startTime=0.0)
    p.fmu.setFloat64([par.valueReference], [math.nan])
    answered(p.fmu.exitInitializationMode, word="= nan")
    recovered()
    p.init()
    p.fmu.terminate()
    answered(p.fmu.doStep, 0.0, 0.01, word="not allowed in state 'terminated'")
    recovered()
    p.fmu.freeInstance()
    # the interfaces and modes the builds leave out
    with pytest.raises(Exception, match="Failed to instantiate"):
        I3(path, "events", eventModeUsed=True)
    md, d = _EXTRACTED[str(path)]
    log = []
    cb = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_int, ctypes.c_char_p,
                          ctypes.c_char_p)(lambda e, s, c, m: log.append(m.decode()))
    lib = ctypes.CDLL(str(Path(d) / "binaries" / "x86_64-linux" / f"{name}.so"))
    lib.fmi3InstantiateModelExchange.restype = ctypes.c_void_p
    assert lib.fmi3InstantiateModelExchange(b"me", md.guid.encode(), b"", False, False, None,
                                            cb) is None
    assert any("has no Model Exchange interface" in m for m in log), log
    lib.fmi3InstantiateCoSimulation.restype = ctypes.c_void_p
    assert lib.fmi3InstantiateCoSimulation(b"ev", md.guid.encode(), b"", False, False, True,
                                           False, None, 0, None, cb, None) is None
    assert any("ev: fmi3InstantiateCoSimulation: " + name + " has no event mode" in m
               for m in log), log


@pytest.mark.parametrize("name", NATIVE)
def test_nan_in_any_parameter_is_never_a_silent_nan(fmus, name):
    """NaN set into each Float64 parameter in turn (initialization mode), then exit and one
    step: fmi3Error with an error log line, or harmless (every output finite);
    never NaN outputs with fmi3OK (tests/test_conformance.py's case for the FMI 2.0 builds)."""
    path = fmus[name + "@3"]
    p = I3(path)
    pars = [v for v in p.md.modelVariables if v.causality == "parameter" and v.type == "Float64"]
    silent, answered, harmless = [], [], []
    for par in pars:
        p.fmu.reset()
        p.fmu.enterInitializationMode(startTime=0.0)
        p.fmu.setFloat64([par.valueReference], [math.nan])
        n = len(p.log)
        st = status(p.fmu.exitInitializationMode)
        if st == OK:
            st = status(p.fmu.doStep, 0.0, 0.01)
        if st == OK:
            outs = p.fmu.getFloat64(p.outputs)
            (harmless if all(math.isfinite(x) for x in outs) else silent).append(par.name)
        else:
            assert st == ERROR and [m for s, m in p.log[n:] if s >= ERROR], (par.name, st)
            answered.append(par.name)
    assert silent == [] and answered, (silent, answered, harmless)
    p.fmu.freeInstance()
