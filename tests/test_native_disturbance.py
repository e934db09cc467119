"""NativeOceanDisturbance: the disturbance profiles of SPEC §8 as a native C FMU (issue 10).

* built from fmu_src/native/disturbance/ on the common FMI 2.0 framework, variables generated
  from the pythonfmu OceanDisturbance (every attribute of every variable equal, the String
  parameter ``profile`` included);
* outputs equal the Python twin's over 1500 s for the three profiles with non-default
  amplitudes, scale and time offset (bit for bit);
* FMU state round trips bit for bit; many instances; String parameter handling;
* bad parameters (unknown profile, non-finite amplitude) are fmi2Error naming the parameter and
  SPEC §8;
* no libpython / numpy in the shared library; runs in fmpy.simulate_fmu.
(The order-1 output derivatives are tested in test_native_derivatives.py.)
"""
from __future__ import annotations

import math

import pytest

from native_util import (Inst, largest_relative_difference, ldd, run, shared_library, status,
                         variable_table)

NAME, TWIN = "NativeOceanDisturbance", "OceanDisturbance"


@pytest.fixture(scope="module")
def fmus():
    from pppauv_cosim.fmus.build import ensure_built
    return ensure_built([NAME, TWIN], log=None)


def test_builtin_and_stamped(fmus):
    from pppauv_cosim.fmus import native_build as nb
    from pppauv_cosim.fmus.build import NATIVE_FMUS
    assert NAME in NATIVE_FMUS and not nb.is_stale(NAME, fmus[NAME])


def test_model_description_equals_the_twin(fmus):
    nat, py = variable_table(fmus[NAME]), variable_table(fmus[TWIN])
    assert nat[0] == py[0]                  # every attribute of every variable
    assert nat[1:4] == py[1:4]              # Outputs, InitialUnknowns, UnitDefinitions
    cs = nat[4].coSimulation
    assert cs.modelIdentifier == NAME and cs.maxOutputDerivativeOrder == 1
    assert not cs.canInterpolateInputs and cs.canGetAndSetFMUstate and cs.canSerializeFMUstate
    assert [v.type for v in nat[4].modelVariables].count("String") == 1     # profile


@pytest.mark.parametrize("params", [
    {},
    {"profile": "paper63", "scale": 1.7, "time_offset": 33.3},
    {"profile": "paper61"},
    {"profile": "paper61", "u1": 0.3, "u2": 0.7, "u3": 0.11, "u4": 1.0, "u5": 0.05,
     "scale": 0.9, "time_offset": -12.0},
    {"profile": "none"},
], ids=["default", "paper63-scaled", "paper61", "paper61-amplitudes", "none"])
def test_equals_the_python_twin_over_1500_s(fmus, params, capsys):
    a = run(fmus[TWIN], 150000, params=params)
    b = run(fmus[NAME], 150000, params=params)
    rel = largest_relative_difference(a, b)
    with capsys.disabled():
        print(f"\n[native disturbance {params or 'defaults'}] 1500 s, h = 0.01, 5 outputs: "
              f"largest relative difference {rel:.3g} "
              f"({'bit-identical' if a == b else 'not bit-identical'})")
    assert rel <= 1e-12
    assert a == b
    if params.get("profile") != "none":
        assert max(abs(x) for r in b for x in r) > 0.5


def test_matches_the_math_module(fmus):
    from pppauv_cosim.fmu_src.pppmath.disturbance import Disturbance
    f = Inst(fmus[NAME]).start({"profile": "paper61", "u3": 0.4, "time_offset": 5.0})
    dist = Disturbance("paper61", amplitudes=[1, 1, 0.4, 1, 1], time_offset=5.0)
    for k in range(200):
        f.fmu.doStep(k * 0.1, 0.1)
        assert f.get(*f.outputs) == dist.value(k * 0.1 + 0.1)
    f.free()


def test_state_round_trip_is_bit_identical(fmus):
    p = Inst(fmus[NAME], "p").start({"profile": "paper61", "scale": 2.0})
    p.drive(0.0, 100)
    s = p.fmu.getFMUstate()
    ref = p.drive(1.0, 300)
    p.fmu.setFMUstate(s)
    assert p.drive(1.0, 300) == ref
    blob = p.fmu.serializeFMUstate(s)
    q = Inst(fmus[NAME], "q")                     # fresh: profile paper63
    qs = q.fmu.deSerializeFMUstate(blob)
    q.fmu.setFMUstate(qs)
    assert q.get("profile") == [b"paper61"] and q.drive(1.0, 300) == ref
    bad = bytearray(blob)
    bad[20] ^= 0x55                               # in the GUID of the header
    assert status(q.fmu.deSerializeFMUstate, bytes(bad)) == 3
    p.fmu.freeFMUstate(s)
    q.fmu.freeFMUstate(qs)
    p.free()
    q.free()


def test_many_instances_at_once(fmus):
    profiles = ["none", "paper61", "paper63"]
    solo = {pr: run(fmus[NAME], 20, params={"profile": pr})[1:] for pr in profiles}
    insts = [Inst(fmus[NAME], f"i{k}").start({"profile": profiles[k % 3]}) for k in range(60)]
    rows = {k: [] for k in range(len(insts))}
    for n in range(20):
        for k, f in enumerate(insts):
            rows[k] += f.drive(n * 0.01, 1)
    for k, f in enumerate(insts):
        assert rows[k] == solo[profiles[k % 3]]
        f.free()


def test_string_parameter(fmus):
    f = Inst(fmus[NAME])
    f.fmu.setupExperiment(startTime=0.0)
    vr = f.vrs("profile")
    f.fmu.setString(vr, ["paper61"])              # before initialization mode
    f.fmu.enterInitializationMode()
    assert f.fmu.getString(vr) == [b"paper61"]
    assert status(f.fmu.setString, vr, ["x" * 256]) == 3 and "longer than 255" in f.errors()[-1]
    assert status(f.fmu.setString, vr, [None]) == 3 and "NULL string" in f.errors()[-1]
    assert status(f.fmu.setReal, vr, [1.0]) == 3 and "String variable 'profile'" in f.errors()[-1]
    f.fmu.setString(vr, ["none"])
    assert f.get(*f.outputs) == [0.0] * 5          # initialization mode follows the profile
    f.fmu.exitInitializationMode()
    assert status(f.fmu.setString, vr, ["paper63"]) == 3 and "fixed parameter" in f.errors()[-1]
    assert f.fmu.getString(vr) == [b"none"]
    f.free()


@pytest.mark.parametrize("params, words", [
    ({"profile": "paper62"}, "parameter profile = 'paper62': use one of none, paper61, paper63 "
                             "(SPEC §8)"),
    ({"profile": ""}, "parameter profile = ''"),
    ({"u3": math.nan}, "parameter u3 = nan is not finite"),
    ({"scale": -math.inf}, "parameter scale = -inf is not finite"),
])
def test_bad_parameters_are_errors_naming_the_parameter(fmus, params, words):
    f = Inst(fmus[NAME])
    f.fmu.setupExperiment(startTime=0.0)
    f.fmu.enterInitializationMode()
    f.set(params)
    assert status(f.fmu.exitInitializationMode) == 3
    assert words in f.errors()[-1] and f.errors()[-1].startswith("initialization failed")
    assert status(f.fmu.doStep, 0.0, 0.01) == 3
    f.fmu.reset()
    f.start()
    f.fmu.doStep(0.0, 0.01)
    f.free()


def test_no_python_in_the_shared_library(fmus, tmp_path):
    text = ldd(shared_library(fmus[NAME], tmp_path)).lower()
    assert "libm" in text and "python" not in text and "numpy" not in text


def test_fmpy_simulate_fmu(fmus):
    from fmpy import simulate_fmu
    kw = dict(stop_time=60.0, output_interval=0.5,
              start_values={"profile": "paper61", "u2": 0.5, "time_offset": 3.0})
    res = simulate_fmu(str(fmus[NAME]), **kw)
    ref = simulate_fmu(str(fmus[TWIN]), **kw)
    assert res.dtype.names == ref.dtype.names and len(res) == len(ref) == 121
    for n in res.dtype.names:
        assert list(res[n]) == list(ref[n]), n
