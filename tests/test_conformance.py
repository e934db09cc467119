"""FMI 2.0 conformance of every FMU in build/ over the C API, through fmpy (issue 4 item 1).

Parametrized over every built-in FMU: the six pythonfmu FMUs and the native C FMUs of
pppauv_cosim.fmus.native_build's registry (NativeAuvPlant, NativeFormationReference,
NativeOceanDisturbance, NativePPController, NativeAcousticLink, NativeFollowerReference):

* the tools: ``fmutool -input X.fmu -check`` (fmu-manipulation-toolbox) and ``fmpy validate``
  (the command lines CI would run) are clean;
* legal calling sequences: the full life cycle with inputs set before and during initialization,
  outputs read in initialization mode, variable communication steps; fmi2Reset after
  fmi2Terminate, in the middle of a run and in initialization mode, then re-initialization (also
  at another start time) reproducing a fresh instance bit for bit; two instances interleaved;
* repeated instantiate/free: RSS growth per cycle measured in a child process (printed; a generous
  bound asserted);
* FMU state: several states alive at once restored in any order, a state serialized in one
  instance and deserialized into another, serialized size = fmi2SerializedFMUstateSize;
* illegal calls (doStep before initialization, in initialization mode, after terminate; an
  unknown value reference in get and set; a NaN or infinite input; a negative or zero step; a NaN
  parameter, and NaN in every Real parameter one at a time) are answered with a non-OK status and
  a log message, never a crash. They run in a child process (tests/fmi_conformance_driver.py), so
  a crash fails one case, not the session.

The statuses, as measured (``ANSWERS`` below is the documentation and the assertion):

================================  =========================================  ==================
case                              pythonfmu FMUs (AuvPlant, PPController,    NativeAuvPlant (C)
                                  FormationReference, OceanDisturbance)      (every Native*)
================================  =========================================  ==================
doStep before/in initialization,  fmi2Discard + an error-status log line;    fmi2Error + log;
after terminate                   the next legal call works                  usable after Reset
unknown value reference           fmi2Fatal + log "Fatal py exception ...    fmi2Error + log
(getReal, setReal)                KeyError ... value reference 999999"
                                  (pythonfmu maps every Python exception
                                  in get/set to fatal; the instance must not
                                  be called again, not even freed)
NaN / inf input                   setReal OK, doStep fmi2Discard + log,      setReal OK, doStep
                                  every later doStep refused (sticky)        fmi2Error + log
negative or zero step             fmi2Discard + log, the next step works     fmi2Error + log
NaN parameter                     exitInitializationMode OK + an error log,  exitInitialization-
                                  the first doStep fmi2Discard (sticky)      Mode fmi2Error + log
================================  =========================================  ==================

Why discard and not error for the pythonfmu FMUs: pythonfmu 0.7.0 maps ``do_step`` returning
False to fmi2Discard and a Python exception to fmi2Fatal, after which fmi2FreeInstance may
segfault (see fmu_src/models/pppauv_fmu_base.py); the base class therefore never raises from
``do_step`` or ``exit_initialization_mode``.
"""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import native_util
import pytest
from fmpy.fmi1 import FMICallException

HERE = Path(__file__).resolve().parent
DRIVER = HERE / "fmi_conformance_driver.py"
PYTHONFMU = ["AuvPlant", "PPController", "FormationReference", "OceanDisturbance", "AcousticLink",
             "FollowerReference"]
from pppauv_cosim.fmus.native_build import available_names  # noqa: E402

NATIVE = list(available_names())
NAMES = PYTHONFMU + NATIVE
#: the FMI 3.0 builds of the native blocks (docs/fmi3.md): the child-process cases below
#: (illegal calls, NaN parameters, instantiate/free memory) run over them too; the rest of their
#: conformance, over fmpy's FMU3Slave, is in tests/test_fmi3.py
NATIVE3 = [n + "@3" for n in NATIVE]
DRIVEN = NAMES + NATIVE3
BIN = Path(sys.executable).parent
OK, WARNING, DISCARD, ERROR, FATAL = 0, 1, 2, 3, 4

#: case -> (the call that answers, its status, a word of the log line) per FMU kind
ANSWERS = {
    "pythonfmu": {
        "dostep_instantiated": ("doStep", DISCARD, "before exitInitializationMode"),
        "dostep_in_init_mode": ("doStep", DISCARD, "before exitInitializationMode"),
        "dostep_after_terminate": ("doStep", DISCARD, "phase 'terminated'"),
        "get_unknown_vr": ("getReal(unknown vr)", FATAL, "value reference 999999"),
        "set_unknown_vr": ("setReal(unknown vr)", FATAL, "value reference 999999"),
        "nan_input": ("doStep", DISCARD, "= nan is not finite"),
        "inf_input": ("doStep", DISCARD, "= inf is not finite"),
        "negative_step": ("doStep", DISCARD, "step size -0.01"),
        "zero_step": ("doStep", DISCARD, "step size 0.0"),
        "nan_parameter": ("doStep", DISCARD, "nan"),
    },
    "native": {
        "dostep_instantiated": ("doStep", ERROR, "not allowed in state 'instantiated'"),
        "dostep_in_init_mode": ("doStep", ERROR, "not allowed in state 'initialization mode'"),
        "dostep_after_terminate": ("doStep", ERROR, "not allowed in state 'terminated'"),
        "get_unknown_vr": ("getReal(unknown vr)", ERROR, "unknown value reference 999999"),
        "set_unknown_vr": ("setReal(unknown vr)", ERROR, "unknown value reference 999999"),
        "nan_input": ("doStep", ERROR, "= nan is not finite"),
        "inf_input": ("doStep", ERROR, "= inf is not finite"),
        "negative_step": ("doStep", ERROR, "step size -0.01"),
        "zero_step": ("doStep", ERROR, "step size 0 "),
        "nan_parameter": ("exitInitializationMode", ERROR, "= nan "),  # names the parameter and the value
    },
}
CASES = list(ANSWERS["native"])
#: pythonfmu: host call-sequence errors are not sticky (the next legal call works)
NOT_STICKY = {"dostep_instantiated", "dostep_in_init_mode", "negative_step", "zero_step"}
#: generous bounds on the RSS growth per instantiate/free cycle (measured: pythonfmu 14-36 KB,
#: native 0.02 KB; HOSTS.md: pythonfmu leaks about 20 KB per cycle)
MEMORY_BOUND_KB = {"pythonfmu": 200.0, "native": 4.0}
MEMORY_CYCLES = {"pythonfmu": 200, "native": 2000}


def kind(name):
    return "native" if name in NATIVE or name in NATIVE3 else "pythonfmu"


@pytest.fixture(scope="module")
def five():
    from pppauv_cosim.fmus.build import ensure_built
    return ensure_built(names=DRIVEN, log=None)


# ---------------------------------------------------------------------------------- helpers

class Inst(native_util.Inst):
    """One instance, not yet set up, with a recording logger (native_util.Inst); ``inputs`` /
    ``outputs`` here are the value references of its Real inputs and outputs."""

    def __init__(self, path, name="inst", logging=True):
        super().__init__(path, name, logging)
        real = [v for v in self.md.modelVariables if v.type == "Real"]
        self.inputs = [v.valueReference for v in real if v.causality == "input"]
        self.outputs = [v.valueReference for v in real if v.causality == "output"]

    def init(self, t0=0.0, stop=None):
        self.fmu.setupExperiment(startTime=t0, stopTime=stop)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()
        return self

    def drive(self, t0, n, h=0.01, phase=0):
        """n steps from t0 with deterministic inputs; the Real outputs after each step."""
        rows = []
        for k in range(n):
            if self.inputs:
                self.fmu.setReal(self.inputs, u(k + phase, len(self.inputs)))
            self.fmu.doStep(t0 + k * h, h)
            rows.append(self.fmu.getReal(self.outputs))
        return rows

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


def u(k, n):
    """Deterministic small inputs (the same for every FMU)."""
    return [0.01 * math.sin(0.3 * k + j) for j in range(n)]


def finite(rows):
    return all(math.isfinite(x) for r in rows for x in r)


def status(fn, *args):
    try:
        fn(*args)
        return OK
    except FMICallException as exc:
        return exc.status


# ---------------------------------------------------------------------------------- tools

@pytest.mark.parametrize("name", NAMES)
def test_fmutool_check_and_fmpy_validate_are_clean(five, name):
    """The two command lines, as CI runs them: exit status 0 and no error line."""
    res = subprocess.run([str(BIN / "fmutool"), "-input", str(five[name]), "-check"],
                         capture_output=True, text=True, timeout=120)
    text = res.stdout + res.stderr
    assert res.returncode == 0, text
    bad = [ln for ln in text.splitlines() if ln.startswith(("ERROR", "CRITICAL", "WARNING"))]
    assert not bad, text
    assert "This FMU seems to be compliant with FMI-2.0." in text, text
    assert "No semantic error against the FMI-2 standard." in text, text
    res = subprocess.run([str(BIN / "fmpy"), "validate", str(five[name])], capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0 and "No problems found" in res.stdout, res.stdout + res.stderr


def test_fmutool_check_fails_on_a_semantic_error(five, tmp_path):
    """The check above is not vacuous: an output declared fixed is reported (exit status 7)."""
    import zipfile

    bad = tmp_path / "bad.fmu"
    with zipfile.ZipFile(five["OceanDisturbance"]) as src, zipfile.ZipFile(bad, "w") as dst:
        for info in src.infolist():
            data = src.read(info.filename)
            if info.filename == "modelDescription.xml":
                data = data.replace(b'causality="output" variability="continuous"',
                                    b'causality="output" variability="fixed"', 1)
            dst.writestr(info, data)
    res = subprocess.run([str(BIN / "fmutool"), "-input", str(bad), "-check"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode != 0
    assert "cannot be combined" in res.stdout + res.stderr


# ------------------------------------------------------------------------ legal sequences

@pytest.mark.parametrize("name", NAMES)
def test_full_life_cycle(five, name):
    p = Inst(five[name])
    f = p.fmu
    assert f.getVersion() == "2.0" and f.getTypesPlatform() == "default"
    f.setupExperiment(tolerance=1e-6, startTime=0.0, stopTime=2.0)
    if p.inputs:                                   # inputs may be set before initialization
        f.setReal(p.inputs, u(0, len(p.inputs)))
    f.enterInitializationMode()
    if p.inputs:
        f.setReal(p.inputs, u(1, len(p.inputs)))
    init_out = f.getReal(p.outputs)                # InitialUnknowns: computed in init mode
    f.exitInitializationMode()
    assert finite([init_out, f.getReal(p.outputs)])
    rows = p.drive(0.0, 50)
    # variable communication steps (every FMU declares canHandleVariableCommunicationStepSize;
    # the controller refuses h above the step its rho_inf floor was set for, 0.01 s by default)
    assert p.md.coSimulation.canHandleVariableCommunicationStepSize
    t = 0.5
    for h in (0.005, 0.0025, 0.01, 0.0075):
        f.doStep(t, h)
        t += h
    rows.append(f.getReal(p.outputs))
    assert finite(rows) and len(rows[0]) == len(p.outputs)
    assert not [m for s, m in p.log if s > OK]
    p.close()


@pytest.mark.parametrize("name", NAMES)
def test_reset_and_reinitialization_reproduce_a_fresh_instance(five, name):
    p = Inst(five[name])
    p.init()
    ref = p.drive(0.0, 40)
    # reset after terminate
    p.fmu.terminate()
    p.fmu.reset()
    p.init()
    assert p.drive(0.0, 40) == ref
    # reset in the middle of a run (step mode), no terminate
    p.fmu.reset()
    p.init()
    assert p.drive(0.0, 40) == ref
    # reset in initialization mode
    p.fmu.reset()
    p.fmu.setupExperiment(startTime=0.0)
    p.fmu.enterInitializationMode()
    p.fmu.reset()
    p.init()
    assert p.drive(0.0, 40) == ref
    # re-initialization at another start time equals a fresh instance started there
    p.fmu.reset()
    p.init(t0=7.5)
    late = p.drive(7.5, 20)
    q = Inst(five[name], "fresh")
    q.init(t0=7.5)
    assert q.drive(7.5, 20) == late
    assert not [m for s, m in p.log + q.log if s > OK]
    p.close()
    q.close()


@pytest.mark.parametrize("name", NAMES)
def test_two_interleaved_instances_equal_their_solo_runs(five, name):
    solo = []
    for phase in (0, 3):
        s = Inst(five[name], f"solo{phase}")
        s.init()
        solo.append(s.drive(0.0, 30, phase=phase))
        s.close()
    a, b = Inst(five[name], "a").init(), Inst(five[name], "b").init()
    ra, rb = [], []
    for k in range(30):
        ra += a.drive(0.01 * k, 1, phase=k)
        rb += b.drive(0.01 * k, 1, phase=k + 3)
    assert (ra, rb) == (solo[0], solo[1])
    a.close()
    b.close()


# -------------------------------------------------------------------------- memory per cycle

@pytest.mark.parametrize("name", DRIVEN)
def test_repeated_instantiate_free_memory_per_cycle(five, name, capsys):
    k = kind(name)
    res = subprocess.run([sys.executable, str(DRIVER), str(five[name]), "memory",
                          str(MEMORY_CYCLES[k])], capture_output=True, text=True, timeout=300)
    lines = [json.loads(ln) for ln in res.stdout.splitlines() if ln.startswith("{")]
    assert lines and lines[-1] == {"end": True}, (res.returncode, res.stdout, res.stderr[-2000:])
    m = lines[0]
    with capsys.disabled():
        print(f"\n  {name}: {m['kb_per_cycle']:.2f} KB RSS per instantiate/free cycle "
              f"({m['cycles']} cycles, {m['ms_per_cycle']:.2f} ms each, RSS "
              f"{m['rss_start_kb']} -> {m['rss_end_kb']} KB)")
    assert m["kb_per_cycle"] < MEMORY_BOUND_KB[k]


# --------------------------------------------------------------------------------- FMU state

@pytest.mark.parametrize("name", NAMES)
def test_several_states_any_order_and_across_instances(five, name):
    p = Inst(five[name], "p").init()
    p.drive(0.0, 10)
    s1 = p.fmu.getFMUstate()
    a = p.drive(0.1, 10, phase=10)
    s2 = p.fmu.getFMUstate()
    b = p.drive(0.2, 10, phase=20)
    # restore the later state first, then the earlier one, then the later one again
    p.fmu.setFMUstate(s2)
    assert p.drive(0.2, 10, phase=20) == b
    p.fmu.setFMUstate(s1)
    assert p.drive(0.1, 10, phase=10) == a
    p.fmu.setFMUstate(s2)
    assert p.drive(0.2, 10, phase=20) == b
    # serialize in p, deserialize into another initialized instance q and continue there
    blob = p.fmu.serializeFMUstate(s1)
    size = p.fmu.fmi2SerializedFMUstateSize
    from ctypes import byref, c_size_t
    n = c_size_t()
    size(p.fmu.component, s1, byref(n))
    assert n.value == len(blob) > 0
    q = Inst(five[name], "q").init()
    q.drive(0.0, 3, phase=99)                      # somewhere else entirely
    qs = q.fmu.deSerializeFMUstate(blob)
    q.fmu.setFMUstate(qs)
    assert q.drive(0.1, 10, phase=10) == a
    assert q.fmu.serializeFMUstate(qs) == blob     # the round trip keeps every byte
    for inst, st in ((p, s1), (p, s2), (q, qs)):
        inst.fmu.freeFMUstate(st)
    assert p.drive(0.3, 5) and q.drive(0.2, 5)     # freeing a state leaves the instance alone
    assert not [m for s, m in p.log + q.log if s > OK]
    p.close()
    q.close()


# ----------------------------------------------------------------- illegal calls (in a child)

_DRIVEN: dict = {}


def driven(path, name) -> dict:
    """case -> result of the driver for one FMU (cached); a crash in a case is recorded as
    {'crashed': text} for that case and the driver resumes with the next case."""
    if name in _DRIVEN:
        return _DRIVEN[name]
    out, todo = {}, list(CASES)
    while todo:
        res = subprocess.run([sys.executable, str(DRIVER), str(path), "cases", *todo],
                             capture_output=True, text=True, timeout=300)
        for ln in res.stdout.splitlines():
            if ln.startswith("{"):
                d = json.loads(ln)
                if "case" in d:
                    out[d["case"]] = d
        rest = [c for c in todo if c not in out]
        if rest:
            out[rest[0]] = {"crashed": f"the driver died in this case (exit status "
                                       f"{res.returncode}): {res.stderr[-1500:]}"}
            rest = rest[1:]
        todo = rest
    _DRIVEN[name] = out
    return out


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("name", DRIVEN)
def test_illegal_call_is_answered_not_crashing(five, name, case):
    r = driven(five[name], name)[case]
    assert "crashed" not in r, r.get("crashed")
    if r.get("not_applicable"):
        pytest.skip(f"{name}: {r['not_applicable']}")
    call, want, word = ANSWERS[kind(name)][case]
    assert r["answer"] == [call, want], (r["answer"], r["calls"])
    # a log line with at least error status naming the problem
    lines = [m for s, cat, m in r["log"] if s >= ERROR]
    assert any(word in m for m in lines), r["log"]
    if want == FATAL:
        assert r["freed"] == "not called (fmi2Fatal)"
    else:
        assert r["freed"] is True
    if kind(name) == "native":
        assert r["recovered"] == "after fmi2Reset"
    elif case in NOT_STICKY:
        assert r["recovered"] is True
    elif case in ("nan_input", "inf_input", "nan_parameter"):
        # sticky model errors: every later step is refused with the same status
        assert r["answer"][1] == DISCARD


@pytest.mark.parametrize("name", DRIVEN)
def test_nan_in_any_parameter_is_never_a_silent_nan(five, name):
    """NaN set into each Real parameter in turn: answered with a non-OK status, or harmless
    (every output finite); never NaN outputs with fmi2OK."""
    res = subprocess.run([sys.executable, str(DRIVER), str(five[name]), "nan_every_parameter"],
                         capture_output=True, text=True, timeout=300)
    lines = [json.loads(ln) for ln in res.stdout.splitlines() if ln.startswith("{")]
    assert lines and lines[-1] == {"end": True}, (res.returncode, res.stderr[-2000:])
    r = lines[0]
    assert r["silent"] == [], f"NaN outputs with fmi2OK for NaN parameters {r['silent']}"
    assert r["answered"], r
    want = DISCARD if kind(name) == "pythonfmu" else ERROR
    assert {st for _, st in r["answered"].values()} == {want}
    assert r["log_lines"] >= len(r["answered"])
