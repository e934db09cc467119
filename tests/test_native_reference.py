"""NativeFormationReference: the formation-slot reference of SPEC §2 as a native C FMU (issue 10).

* built from fmu_src/native/reference/ on the common FMI 2.0 framework, variables generated from
  the pythonfmu FormationReference (every attribute of every variable equal, ModelStructure too);
* outputs equal the Python twin's over 1500 s for the leader and both follower slots and
  non-default paths (bit for bit: same operations in the same order, CPython's math.hypot);
* FMU state round trips bit for bit, across instances; many instances at once;
* bad parameters are fmi2Error with a log line naming the parameter and SPEC §2;
* no libpython / numpy in the shared library; runs in fmpy.simulate_fmu and as
  ``builtin:NativeFormationReference`` (with ``builtin:NativeOceanDisturbance``) in a scenario.
"""
from __future__ import annotations

import csv
import math
import subprocess
import sys
from pathlib import Path

import pytest

from native_util import (Inst, largest_relative_difference, ldd, run, shared_library, status,
                         variable_table)

ROOT = Path(__file__).resolve().parents[1]
NAME, TWIN = "NativeFormationReference", "FormationReference"


@pytest.fixture(scope="module")
def fmus():
    from pppauv_cosim.fmus.build import ensure_built
    return ensure_built([NAME, TWIN], log=None)


def test_builtin_and_stamped(fmus):
    from pppauv_cosim.fmus import native_build as nb
    from pppauv_cosim.fmus.build import NATIVE_FMUS
    assert NAME in NATIVE_FMUS and not nb.is_stale(NAME, fmus[NAME])
    assert nb.build_native(NAME, fmus[NAME], log=None) == fmus[NAME]     # up to date: no rebuild


def test_model_description_equals_the_twin(fmus):
    nat, py = variable_table(fmus[NAME]), variable_table(fmus[TWIN])
    assert nat[0] == py[0]                  # every attribute of every variable
    assert nat[1:4] == py[1:4]              # Outputs, InitialUnknowns, UnitDefinitions
    md = nat[4]
    assert md.coSimulation.modelIdentifier == NAME and not md.coSimulation.needsExecutionTool
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    assert [v.type for v in md.modelVariables].count("Integer") == 1     # side


@pytest.mark.parametrize("params", [
    {"side": 0},
    {"side": 1},
    {"side": -1},
    {"side": 1, "R0": 45.0, "period": 700.0, "climb": -0.02, "x_c": 3.0, "y_c": -7.0,
     "z_0": 12.0, "R_f": 8.0, "beta_f": 1.1},
], ids=["leader", "starboard", "port", "other-path"])
def test_equals_the_python_twin_over_1500_s(fmus, params, capsys):
    a = run(fmus[TWIN], 150000, params=params)
    b = run(fmus[NAME], 150000, params=params)
    rel = largest_relative_difference(a, b)
    with capsys.disabled():
        print(f"\n[native reference {params}] 1500 s, h = 0.01, 15 outputs: largest relative "
              f"difference {rel:.3g} ({'bit-identical' if a == b else 'not bit-identical'})")
    assert rel <= 1e-12
    assert a == b


def test_start_time_and_initialization_mode_outputs(fmus):
    """Outputs are InitialUnknowns: in initialization mode they already hold the start time's."""
    out = {}
    for name in (TWIN, NAME):
        f = Inst(fmus[name])
        f.fmu.setupExperiment(startTime=250.0)
        f.fmu.enterInitializationMode()
        f.set({"side": -1})
        init = f.get(*f.outputs)
        f.fmu.exitInitializationMode()
        out[name] = (init, f.get(*f.outputs), f.drive(250.0, 50, 0.02))
        f.free()
    assert out[NAME] == out[TWIN]


def test_state_round_trip_is_bit_identical(fmus):
    p = Inst(fmus[NAME], "p").start({"side": 1})
    p.drive(0.0, 100)
    s = p.fmu.getFMUstate()
    ref = p.drive(1.0, 200)
    p.fmu.setFMUstate(s)
    assert p.drive(1.0, 200) == ref
    blob = p.fmu.serializeFMUstate(s)
    q = Inst(fmus[NAME], "q")                     # fresh, never initialized, default side 0
    qs = q.fmu.deSerializeFMUstate(blob)
    q.fmu.setFMUstate(qs)
    assert q.get("side") == [1] and q.drive(1.0, 200) == ref
    assert status(q.fmu.deSerializeFMUstate, blob[:-1]) == 3
    p.fmu.freeFMUstate(s)
    q.fmu.freeFMUstate(qs)
    p.free()
    q.free()


def test_many_instances_at_once(fmus):
    sides = [(-1, 0, 1)[k % 3] for k in range(60)]
    solo = {sd: run(fmus[NAME], 20, params={"side": sd})[1:] for sd in (-1, 0, 1)}
    insts = [Inst(fmus[NAME], f"i{k}").start({"side": sd}) for k, sd in enumerate(sides)]
    rows = {k: [] for k in range(len(insts))}
    for n in range(20):                           # interleaved
        for k, f in enumerate(insts):
            rows[k] += f.drive(n * 0.01, 1)
    for k, f in enumerate(insts):
        assert rows[k] == solo[sides[k]]
        f.free()


@pytest.mark.parametrize("params, words", [
    ({"R0": -1.0}, "parameter R0 = -1 m must be > 0 (helix radius, SPEC §2)"),
    ({"period": 0.0}, "parameter period = 0 s must be > 0"),
    ({"side": 2}, "parameter side = 2 must be -1, 0 or +1"),
    ({"R_f": 60.0}, "parameter R_f = 60 m must be smaller than R0 = 60 m (SPEC §2)"),
    ({"beta_f": math.nan}, "parameter beta_f = nan is not finite"),
    ({"climb": math.inf}, "parameter climb = inf is not finite"),
])
def test_bad_parameters_are_errors_naming_the_parameter(fmus, params, words):
    f = Inst(fmus[NAME])
    f.fmu.setupExperiment(startTime=0.0)
    f.fmu.enterInitializationMode()
    f.set(params)
    assert status(f.fmu.exitInitializationMode) == 3
    assert words in f.errors()[-1] and f.errors()[-1].startswith("initialization failed")
    assert status(f.fmu.doStep, 0.0, 0.01) == 3 and "refused after an earlier error" in f.errors()[-1]
    f.fmu.reset()
    f.start()                                     # the defaults are valid again
    f.fmu.doStep(0.0, 0.01)
    f.free()


def test_type_checks_of_the_integer_parameter(fmus):
    f = Inst(fmus[NAME])
    f.fmu.setupExperiment(startTime=0.0)
    f.fmu.enterInitializationMode()
    vr_side, vr_r0 = f.vrs("side", "R0")
    assert status(f.fmu.setReal, [vr_side], [1.0]) == 3 and "Integer variable 'side'" in f.errors()[-1]
    assert status(f.fmu.setInteger, [vr_r0], [1]) == 3 and "Real variable 'R0'" in f.errors()[-1]
    assert status(f.fmu.getBoolean, [vr_side]) == 3 and "no Boolean variables" in f.errors()[-1]
    f.fmu.setInteger([vr_side], [-1])
    f.fmu.exitInitializationMode()
    assert status(f.fmu.setInteger, [vr_side], [1]) == 3 and "fixed parameter" in f.errors()[-1]
    assert f.get("side") == [-1]
    f.free()


def test_no_python_in_the_shared_library(fmus, tmp_path):
    text = ldd(shared_library(fmus[NAME], tmp_path)).lower()
    assert "libm" in text and "python" not in text and "numpy" not in text


def test_fmpy_simulate_fmu(fmus):
    from fmpy import simulate_fmu
    kw = dict(stop_time=30.0, output_interval=0.5, start_values={"side": 1, "R0": 50.0})
    res = simulate_fmu(str(fmus[NAME]), **kw)
    ref = simulate_fmu(str(fmus[TWIN]), **kw)
    assert res.dtype.names == ref.dtype.names and len(res) == len(ref) == 61
    for n in res.dtype.names:
        assert list(res[n]) == list(ref[n]), n


def test_scenario_with_native_reference_and_disturbance(tmp_path):
    """scenarios/formation.toml with builtin:NativeFormationReference and
    builtin:NativeOceanDisturbance: the closed loop gives the same recorded signals."""
    text = (ROOT / "scenarios" / "formation.toml").read_text()
    nat = text.replace('reference = "builtin:FormationReference"',
                       'reference = "builtin:NativeFormationReference"')
    nat = nat.replace('disturbance = "builtin:OceanDisturbance"',
                      'disturbance = "builtin:NativeOceanDisturbance"')
    assert nat.count("builtin:Native") == 2
    scen = tmp_path / "formation_native_sources.toml"
    scen.write_text(nat)
    out = {}
    for tag, path in (("native", scen), ("python", ROOT / "scenarios" / "formation.toml")):
        d = tmp_path / tag
        res = subprocess.run([sys.executable, "-m", "pppauv_cosim.cli", "run", str(path),
                              "--stop", "2", "--out", str(d), "-q", "--no-postprocess"],
                             capture_output=True, text=True, cwd=str(ROOT), timeout=300)
        assert res.returncode == 0, res.stdout + res.stderr
        with open(d / "timeseries.csv") as fh:
            out[tag] = list(csv.reader(fh))
    assert out["native"][0] == out["python"][0]
    assert out["native"] == out["python"]         # every recorded value, bit for bit


@pytest.mark.parametrize("name", [NAME, "NativeOceanDisturbance"])
def test_compiles_without_warnings_even_pedantic(name, tmp_path):
    from pppauv_cosim.fmus import native_build as nb
    spec = nb.spec_of(name)
    nb.generate(name, tmp_path, "{test}")
    diag = nb.compile_shared([nb.COMMON / "fmi2_slave.c", *spec.source_files], tmp_path / "x.so",
                             None, [tmp_path, spec.dir, nb.COMMON, nb.fmi_headers_dir()],
                             extra_flags=["-pedantic", "-Werror"])
    assert diag.strip() == ""
