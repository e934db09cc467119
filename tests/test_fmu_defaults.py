"""The FMUs in any FMI tool with that tool's defaults, describing themselves fully.

* every FMU in build/ runs with ``fmpy.simulate_fmu`` and no simulation arguments (no Error), and
  every native FMU in the C host for 20 steps of its DefaultExperiment's stepSize;
* the modelDescriptions: a DefaultExperiment, every unit with its SI BaseUnit exponents, true
  ModelStructure dependencies (the controllers: no output depends on an input after
  initialization, e_* on their channel in initialization), the pppauv-cosim VendorAnnotation
  (String choices, sampled); each native FMU carries its twin's;
* floor_policy 'raise' (the controllers' default, SPEC §13.2): a host's larger step raises
  rho_inf to the floor with one warning, alike in both twins; 'error' refuses the step;
* the twins in the FMI 2.0 states: outputs read in initialization mode follow the inputs set so
  far; fmi2Terminate before initialization is refused;
* ``check`` refuses a String parameter outside the FMU's choices; connected units are compared by
  their BaseUnits.
"""
from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import c_host as C
import host_defaults as HD
from native_util import Inst, status
from pppauv_cosim.cli import main
from pppauv_cosim.fmu_src.pppmath.channel_core import CHOICES, FMU_PARAMETER_NAMES
from pppauv_cosim.fmu_src.pppmath.disturbance import PROFILES
from pppauv_cosim.fmu_src.pppmath.units import BASE_SYMBOLS, base_unit
from pppauv_cosim.fmus.native_build import REGISTRY, available_names

#: native FMU -> its pythonfmu twin, every block of the registry
TWINS = {s.name: s.twin.split(":")[1] for s in REGISTRY if s.name in available_names()}
NAMES = list(TWINS.values()) + list(TWINS)
CH = ("x", "y", "z", "theta", "psi")
WARNING = 1


@pytest.fixture(scope="module")
def built():
    from pppauv_cosim.fmus.build import ensure_built
    return ensure_built(names=NAMES, log=None)


def _md(path) -> ET.Element:
    with zipfile.ZipFile(path) as z:
        return ET.fromstring(z.read("modelDescription.xml"))


def _canon(el: ET.Element) -> bytes:
    """The element without indentation (text and tail whitespace)."""
    el = ET.fromstring(ET.tostring(el))
    for e in el.iter():
        e.text = (e.text or "").strip() or None
        e.tail = None
    return ET.tostring(el)


# ------------------------------------------------------------------------ hosts' defaults

@pytest.mark.parametrize("name", NAMES)
def test_fmpy_simulate_fmu_with_its_defaults_reports_no_error(built, name):
    # in a process of its own, as a user's script would: simulate_fmu unloads the FMU's library
    # at its end, and a pythonfmu library unloaded under a live interpreter leaves objects that
    # point into it (a later pythonfmu error message in this process would jump there)
    child = ("import json, sys; sys.path.insert(0, sys.argv[2]); import host_defaults as HD; "
             "print(json.dumps(HD.fmpy_defaults(sys.argv[1])))")
    r = subprocess.run([sys.executable, "-c", child, str(built[name]), str(Path(__file__).parent)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    n, step, errors = json.loads(r.stdout.strip().splitlines()[-1])
    de = HD.default_experiment(built[name])
    assert not errors, errors[0]
    assert step == de["stepSize"]                   # FMPy steps with the FMU's own step
    assert n == round((de["stopTime"] - de["startTime"]) / de["stepSize"]) + 1


@pytest.fixture(scope="module")
def chost(tmp_path_factory):
    if shutil.which("gcc") is None:
        pytest.skip("gcc is not installed: cannot build tests/fmu_host/fmu_host.c")
    return C.compile_host(tmp_path_factory.mktemp("fmu_host") / "fmu_host")


@pytest.mark.parametrize("name", list(TWINS))
def test_c_host_runs_20_default_experiment_steps(built, chost, name, tmp_path):
    r = HD.c_host_defaults(chost, built[name], tmp_path, n=20)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "steps = 20 of 20, t = 0.2" in r.stdout, r.stdout[-500:]


@pytest.mark.parametrize("step", [None, 0.2])
@pytest.mark.parametrize("name", ["PPController", "NativePPController"])
def test_both_controllers_in_the_c_host(built, chost, name, step, tmp_path):
    """20 steps of the DefaultExperiment's step, and of 0.2 s (FMUComplianceChecker's default
    for a 100 s experiment): no call fails; at 0.2 s the raise is logged. The pythonfmu
    controller runs with libpython preloaded; pythonfmu 0.7.0 may abort the process at exit
    after the last call (SIGABRT in its interpreter finalization), which is all it may do."""
    env = HD.python_env() if not name.startswith("Native") else None
    r = HD.c_host_defaults(chost, built[name], tmp_path, n=20, step=step, env=env, log=True)
    ok_exit = (0,) if env is None else (0, -6)
    assert r.returncode in ok_exit, r.stderr[-2000:]
    assert "steps = 20 of 20" in r.stdout and "returned status" not in r.stderr, r.stderr[-2000:]
    if step == 0.2:
        assert "floor_policy 'raise'" in r.stderr and "for h = 0.2 s" in r.stderr


# ------------------------------------------------------------------------ modelDescriptions

@pytest.mark.parametrize("name", NAMES)
def test_default_experiment_and_base_units(built, name):
    root = _md(built[name])
    de = root.find("DefaultExperiment")
    assert de is not None and float(de.get("stepSize")) > 0.0
    assert float(de.get("stopTime")) > float(de.get("startTime", "0"))
    units = root.findall("UnitDefinitions/Unit")
    declared = {u.get("name") for u in units}
    used = {sv[0].get("unit") for sv in root.iter("ScalarVariable") if sv[0].get("unit")}
    assert used and used <= declared
    for u in units:
        b = u.find("BaseUnit")
        assert b is not None, u.get("name")
        want = base_unit(u.get("name"))
        assert {k: int(b.get(k, "0")) for k in BASE_SYMBOLS if b.get(k)} == want, u.get("name")


def test_the_base_units_of_force_moment_and_rates():
    assert base_unit("N") == {"kg": 1, "m": 1, "s": -2}
    assert base_unit("N.m") == {"kg": 1, "m": 2, "s": -2}
    assert base_unit("rad/s2") == {"rad": 1, "s": -2}
    assert base_unit("m/s2/s") == {"m": 1, "s": -3}
    assert base_unit("1") == {} and base_unit("furlong") is None


@pytest.mark.parametrize("name", ["PPController", "NativePPController"])
def test_controller_model_structure_says_what_is_true(built, name):
    root = _md(built[name])
    svs = root.findall("ModelVariables/ScalarVariable")
    names = {str(k): sv.get("name") for k, sv in enumerate(svs, start=1)}
    outs = root.findall("ModelStructure/Outputs/Unknown")
    assert outs and all(u.get("dependencies") == "" for u in outs)
    init = {names[u.get("index")]: u.get("dependencies") for u in
            root.findall("ModelStructure/InitialUnknowns/Unknown")}
    for n, deps in init.items():
        got = sorted(names[i] for i in deps.split()) if deps else []
        want = sorted([n[2:], n[2:] + "_d"]) if n in {f"e_{c}" for c in CH} else []
        assert got == want, n
    block = root.find("VendorAnnotations/Tool[@name='pppauv-cosim']/Block")
    assert block is not None and block.get("sampled") == "true"


def test_no_output_of_the_controller_changes_without_a_do_step(built):
    """What the declared dependencies rest on: after a step, new inputs change no output."""
    for name in ("PPController", "NativePPController"):
        f = Inst(built[name], "dep").start()
        f.set({"x": 1.0, "x_d": 1.5, "u": 0.2})
        f.fmu.doStep(0.0, 0.01)
        before = f.get(*f.outputs)
        f.set({"x": 3.0, "y": -2.0, "x_d": 0.0, "psi": 0.4, "u": 0.5})
        assert f.get(*f.outputs) == before, name
        f.free()


def test_native_fmus_carry_their_twins_descriptions(built):
    for nat, twin in TWINS.items():
        a, b = _md(built[nat]), _md(built[twin])
        for tag in ("UnitDefinitions", "DefaultExperiment", "VendorAnnotations", "ModelStructure"):
            ea, eb = a.find(tag), b.find(tag)
            assert (ea is None) == (eb is None), (nat, tag)
            if ea is not None:
                assert _canon(ea) == _canon(eb), (nat, tag)


def test_choices_are_the_math_layers_tables(built):
    want = {FMU_PARAMETER_NAMES.get(k, k): tuple(v) for k, v in CHOICES.items()}
    for name in ("PPController", "NativePPController"):
        block = _md(built[name]).find("VendorAnnotations/Tool/Block")
        got = {c.get("variable"): tuple(c.get("values").split()) for c in block}
        assert got == want
    for name in ("OceanDisturbance", "NativeOceanDisturbance"):
        block = _md(built[name]).find("VendorAnnotations/Tool/Block")
        assert {c.get("variable"): tuple(c.get("values").split()) for c in block} == \
            {"profile": tuple(PROFILES)}


@pytest.mark.parametrize("var", sorted(CHOICES))
def test_both_controller_twins_accept_each_choice_and_refuse_others(built, var):
    fname = FMU_PARAMETER_NAMES.get(var, var)
    for name in ("PPController", "NativePPController"):
        for value in CHOICES[var]:
            f = Inst(built[name], "c").start({fname: value})
            assert not f.errors(), (name, value, f.errors())
            f.free()
        f = Inst(built[name], "c", logging=True)    # pythonfmu logs only with loggingOn
        f.fmu.setupExperiment(startTime=0.0)
        f.fmu.enterInitializationMode()
        f.set({fname: "no_such_choice"})
        status(f.fmu.exitInitializationMode)
        msg = next((m for m in f.errors() if "'no_such_choice'" in m), None)
        assert msg is not None, (name, f.errors())
        # the refusal names the allowed values: the C core's list is the table's
        listed = re.findall(r"'([a-z0-9_]+)'", msg.split("is not one of", 1)[1])
        assert set(listed) == set(CHOICES[var]), (name, msg)
        f.free()


# ------------------------------------------------------------------------ floor_policy

def _floor_run(path, h, params=None, n=20):
    f = Inst(path, "floor", logging=True).start(params)
    f.set({"x": 1.0, "x_d": 1.2, "u": 0.1, "psi": 0.2})
    st = [status(f.fmu.doStep, k * h, h) for k in range(n)]
    out = f.get(*f.outputs)
    warns = [m for s, m in f.log if s == WARNING and "floor_policy 'raise'" in m]
    errs = f.errors()
    f.free()
    return st, out, warns, errs


@pytest.mark.parametrize("h", [0.16, 0.2])
def test_floor_policy_raise_is_the_default_and_alike_in_both_twins(built, h):
    st_p, out_p, w_p, e_p = _floor_run(built["PPController"], h)
    st_n, out_n, w_n, e_n = _floor_run(built["NativePPController"], h)
    assert st_p == st_n == [0] * 20 and not e_p and not e_n
    assert len(w_p) == len(w_n) == 1
    assert w_p[0].endswith(w_n[0][len("warning: "):])        # the twin prefixes its instance
    assert f"for h = {h:g} s" in w_n[0] and "rho_inf_x 0.0224 -> " in w_n[0]
    assert out_p == out_n
    raised = float(re.search(r"rho_inf_x 0.0224 -> ([0-9.e+-]+)", w_n[0]).group(1))
    rho_x = out_n[Inst(built["NativePPController"], "r").outputs.index("rho_x")]
    assert raised > 0.3 and rho_x >= raised      # the envelope decays towards the raised value


def test_floor_policy_error_refuses_the_step_in_both_twins(built):
    st_p, _, _, e_p = _floor_run(built["PPController"], 0.2, {"floor_policy": "error"}, n=1)
    st_n, _, _, e_n = _floor_run(built["NativePPController"], 0.2, {"floor_policy": "error"}, n=1)
    assert st_p == [2] and st_n == [3]          # pythonfmu reports a failed step as discard
    assert "infeasible configuration for step h = 0.2 s" in e_n[-1]
    assert e_n[-1] in e_p[-1]


def test_a_raise_that_would_reach_a_fixed_rho0_is_refused_alike(built):
    params = {"auto_rho0": False, "rho0": 20.0}      # rho0 holds the initial error (x: 0.2)
    _, _, w, e = _floor_run(built["NativePPController"], 0.01, params, n=1)
    assert not e and not w                            # the configured floor holds at 0.01 s
    params["rho0"] = 0.3                              # above the x floor at 0.01 s, not at 0.2 s
    st_p, _, _, e_p = _floor_run(built["PPController"], 0.2, params, n=1)
    st_n, _, _, e_n = _floor_run(built["NativePPController"], 0.2, params, n=1)
    assert st_p == [2] and st_n == [3]
    assert "raised to the P2 floor 0.4472 for h = 0.2 s would reach rho0 = 0.3" in e_n[-1]
    assert e_n[-1] in e_p[-1]


def test_raised_rho_inf_survives_a_state_round_trip(built):
    for name in ("PPController", "NativePPController"):
        a = Inst(built[name], "a").start()
        a.fmu.doStep(0.0, 0.2)                   # raises rho_inf
        s = a.fmu.serializeFMUstate(a.fmu.getFMUstate())
        ref = a.drive(0.2, 5, h=0.2)
        b = Inst(built[name], "b").start()
        b.fmu.setFMUstate(b.fmu.deSerializeFMUstate(s))
        assert b.drive(0.2, 5, h=0.2) == ref, name
        a.free()
        b.free()


# ------------------------------------------------------------------------ FMI 2.0 states

@pytest.mark.parametrize("name", ["PPController", "NativePPController"])
def test_outputs_in_initialization_mode_follow_the_inputs(built, name):
    f = Inst(built[name], "init")
    f.fmu.setupExperiment(startTime=0.0)
    f.fmu.enterInitializationMode()
    assert f.get("e_x", "e_psi") == [0.0, 0.0]
    f.set({"x": 2.0, "x_d": 0.5, "psi": 0.3, "psi_d": 0.1, "y": 7.0})
    e = f.get("e_x", "e_y", "e_psi", "tau_X")
    assert e[0] == 1.5 and e[1] == 7.0 and e[2] == pytest.approx(0.2, abs=1e-15) and e[3] == 0.0
    f.fmu.exitInitializationMode()
    assert f.get("e_x") == [1.5]
    f.free()


def test_both_controller_twins_give_the_same_outputs_in_initialization_mode(built):
    got = []
    for name in ("PPController", "NativePPController"):
        f = Inst(built[name], "init")
        f.fmu.setupExperiment(startTime=0.0)
        f.fmu.enterInitializationMode()
        f.set({"x": 2.0, "x_d": 0.5, "psi": 3.0, "psi_d": -3.0, "theta": 0.1, "z_d": 4.0})
        got.append(f.get(*f.outputs))
        f.free()
    assert got[0] == got[1]


@pytest.mark.parametrize("name", NAMES)
def test_terminate_before_initialization_is_refused(built, name):
    """FMI 2.0 co-simulation: fmi2Terminate is allowed after initialization only. Both twins
    log the refusal with status error and stay usable; the native FMU answers fmi2Error, the
    pythonfmu FMU fmi2OK (pythonfmu 0.7.0 can answer it with fmi2Fatal only)."""
    f = Inst(built[name], "term", logging=True)
    st = status(f.fmu.terminate)
    assert st == (3 if name.startswith("Native") else 0)
    assert any("fmi2Terminate is not allowed in state 'instantiated'" in m for m in f.errors())
    f.fmu.setupExperiment(startTime=0.0)           # nothing changed: the life cycle goes on
    f.fmu.enterInitializationMode()
    f.fmu.exitInitializationMode()
    f.fmu.doStep(0.0, 0.01)
    f.fmu.terminate()
    f.free()


def _to_state(f, state):
    if state == "instantiated":
        return
    f.fmu.setupExperiment(startTime=0.0)
    f.fmu.enterInitializationMode()
    if state == "initialization mode":
        return
    f.fmu.exitInitializationMode()
    f.fmu.doStep(0.0, 0.01)
    if state == "terminated":
        f.fmu.terminate()


def _first_real_parameter(f):
    return next(v for v in f.md.modelVariables if v.causality == "parameter" and v.type == "Real")


CALLS = {
    "fmi2GetReal": lambda f: f.fmu.getReal([f.var[f.outputs[0]].valueReference]),
    "fmi2SetReal": lambda f: f.fmu.setReal([_first_real_parameter(f).valueReference], [1.25]),
    "fmi2SetupExperiment": lambda f: f.fmu.setupExperiment(startTime=0.0),
    "fmi2EnterInitializationMode": lambda f: f.fmu.enterInitializationMode(),
    "fmi2ExitInitializationMode": lambda f: f.fmu.exitInitializationMode(),
    "fmi2DoStep": lambda f: f.fmu.doStep(0.0, 0.01),
    "fmi2Terminate": lambda f: f.fmu.terminate(),
}
STATES = ("instantiated", "initialization mode", "step complete", "terminated")


@pytest.mark.parametrize("native", list(TWINS))
def test_twins_refuse_the_same_calls_in_every_fmi_state(built, native):
    """FMI 2.0 co-simulation state machine: in each state, each call is either accepted by both
    twins or refused by both with an error-status log line, and a refused set changes nothing.
    The native FMU answers a refusal with fmi2Error; the pythonfmu FMU with fmi2OK (fmi2Discard
    for doStep), the statuses pythonfmu 0.7.0 can give without an exception."""
    refused = []
    for state in STATES:
        for call, fn in CALLS.items():
            got = []
            for name in (TWINS[native], native):
                f = Inst(built[name], "sm", logging=True)
                _to_state(f, state)
                par = _first_real_parameter(f).name
                before = f.get(par) if state != "instantiated" else None
                f.log.clear()
                st = status(fn, f)
                errs = [m for s_, m in f.log if s_ >= 3]
                if errs and call == "fmi2SetReal" and before is not None:
                    assert f.get(par) == before, (name, state)       # nothing was set
                got.append((st, bool(errs)))
                f.free()
            (st_p, err_p), (st_n, err_n) = got
            assert err_p == err_n == (st_n == 3), (state, call, got)
            if err_p:
                assert st_p == (2 if call == "fmi2DoStep" else 0), (state, call, got)
                refused.append(f"{call} in {state}")
    assert "fmi2Terminate in instantiated" in refused and "fmi2SetReal in step complete" in refused
    assert "fmi2DoStep in step complete" not in refused and len(refused) >= 12


# ------------------------------------------------------------------------ setup checks

def test_check_refuses_a_profile_outside_the_fmus_choices(tmp_path, capsys):
    p = tmp_path / "dist.toml"
    p.write_text(textwrap.dedent("""
        [simulation]
        stop = 1.0
        step = 0.01
        [fmus]
        d = "builtin:NativeOceanDisturbance"
        [instances.dist]
        fmu = "d"
        parameters = { profile = "paper64" }
        """))
    assert main(["check", str(p)]) == 2
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1 and "Traceback" not in err
    assert lines[0].startswith(f"error: {p}: instances.dist.parameters.profile: profile = "
                               "'paper64' is not a choice of NativeOceanDisturbance")
    assert "use one of 'none', 'paper61', 'paper63'" in lines[0]


def test_unit_check_compares_base_units():
    from pppauv_cosim.errors import ScenarioError
    from pppauv_cosim.setup.system import _check_units

    sc = SimpleNamespace(error=lambda key, msg, hint=None: ScenarioError(f"{key}: {msg}; {hint}"))
    m = ((0, 1, 0, 0, 0, 0, 0, 0), 1.0, 0.0)
    km = ((0, 1, 0, 0, 0, 0, 0, 0), 1000.0, 0.0)
    mps = ((0, 1, -1, 0, 0, 0, 0, 0), 1.0, 0.0)
    a = SimpleNamespace(base_units={"m": m, "meter": m, "km": km, "m/s": mps})
    var = lambda u: SimpleNamespace(unit=u)  # noqa: E731
    _check_units(sc, "k", "a.x", var("m"), a, "b.u", var("meter"), a)      # same base units
    with pytest.raises(ScenarioError, match=r"other scale\); add gain = 1000.0 to convert"):
        _check_units(sc, "k", "a.x", var("km"), a, "b.u", var("m"), a)
    with pytest.raises(ScenarioError, match="other SI base units"):
        _check_units(sc, "k", "a.x", var("m"), a, "b.u", var("m/s"), a)
    none = SimpleNamespace(base_units={})
    _check_units(sc, "k", "a.x", var("m"), none, "b.u", var("m"), none)   # names, as before
    with pytest.raises(ScenarioError, match="unit mismatch"):
        _check_units(sc, "k", "a.x", var("m"), none, "b.u", var("meter"), none)


# ------------------------------------------------------------------------ the closed loop

def _formation_native(h, stop, floor_policy=None):
    import tomllib

    from cosim_util import ROOT_DIR
    with open(ROOT_DIR / "scenarios" / "formation_native.toml", "rb") as fh:
        sc = tomllib.load(fh)
    sc["simulation"].update(stop=stop, step=h, output_interval=max(0.1, h))
    if floor_policy:
        sc["formation"]["controller"]["floor_policy"] = floor_policy
    sc["outputs"] = {"signals": ["*_ctrl.e_*", "*_ctrl.rho_*", "*_ctrl.violations"]}
    return sc


@pytest.mark.parametrize("h", [0.05, 0.1])
def test_shipped_formation_at_a_larger_step_with_the_raised_floor(built, h, capsys):
    """The native formation at h = 0.05 and 0.1 s with floor_policy = 'raise' set: the setup
    warns with the raised values, and every vehicle converges into its raised envelope (no
    violation; the tracking error of the last 100 s inside rho_inf). Left at the FMU's
    default the setup check refuses the same step, as with 'error'."""
    from pppauv_cosim import run_scenario
    from pppauv_cosim.errors import ScenarioError
    from pppauv_cosim.execution.run import setup

    with pytest.raises(ScenarioError, match="infeasible: rho_inf"):
        setup(_formation_native(h, 300.0))
    res = run_scenario(_formation_native(h, 300.0, "raise"), postprocess=False)
    assert res.ok, res.message
    raised = [w for w in res.warnings if "floor_policy 'raise'" in w]
    assert len(raised) == 3 and f"for h = {h:g} s" in raised[0]
    s = res.series
    tail = s["time"] >= s["time"][-1] - 100.0
    rows = []
    for v in ("leader", "f1", "f2"):
        assert s[f"{v}_ctrl.violations"][-1] == 0
        for c in CH:
            rho = float(s[f"{v}_ctrl.rho_{c}"][-1])
            e = float(np.max(np.abs(s[f"{v}_ctrl.e_{c}"][tail])))
            assert e < rho, (v, c, e, rho)
            rows.append(f"{v}.{c} {e:.3g}/{rho:.3g}")
    with capsys.disabled():
        print(f"\n  formation_native, h = {h} s, floor raised, 300 s: max|e| of the last 100 s / "
              f"rho_inf: {', '.join(r for r in rows if r.startswith('f1'))}")
