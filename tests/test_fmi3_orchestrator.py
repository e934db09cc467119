"""FMI 3.0 blocks in the orchestrator (docs/fmi3.md):

* a system of FMI 2.0 and FMI 3.0 native blocks runs in the Python master (fmpy's FMU3Slave behind
  execution.fmu_slaves.FMU3Slave) and in the compiled loop (cloop.c's cl3_* calls) and gives the
  all-FMI 2.0 run bit for bit (input derivatives off: FMI 3.0 has none); the output derivatives
  of an FMI 3.0 source reach an FMI 2.0 target, in both loops alike;
* the setup checks read the FMI 3.0 modelDescription: types, causality, units (a unit mismatch
  and a connection into an output are refused with one-line errors), the independent ``time`` is
  no connector; no input derivatives are planned into an FMI 3.0 block;
* SSP export of the mixed system and the import of that .ssp run the same system; ecos runs the
  FMI 3.0 builds as it runs the FMI 2.0 builds;
* scenarios/formation_fmi3.toml (all four blocks FMI 3.0) is formation_native.toml with ``@3``
  builds and equals its FMI 2.0 run (input derivatives off) to 1e-12 (bit for bit, measured).
"""
from __future__ import annotations

import copy
import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import host_util as H

ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "scenarios"
NATIVE = {"plant": "NativeAuvPlant", "controller": "NativePPController",
          "reference": "NativeFormationReference", "disturbance": "NativeOceanDisturbance"}
#: the mixed system: plant and reference FMI 3.0, controller and disturbance FMI 2.0
MIXED = {"plant": "NativeAuvPlant@3", "controller": "NativePPController",
         "reference": "NativeFormationReference@3", "disturbance": "NativeOceanDisturbance"}


@pytest.fixture(scope="module")
def built():
    from pppauv_cosim.fmus.build import ensure_built
    names = list(NATIVE.values()) + [n + "@3" for n in NATIVE.values()]
    return ensure_built(names=names, log=None)


def one_auv(runs, fmus, stop=3.0, **sim):
    sc = copy.deepcopy(H.ONE_AUV)
    sc["simulation"].update(stop=stop, input_derivatives="off", **sim)
    sc["fmus"] = {k: f"builtin:{v}" for k, v in fmus.items()}
    sc["outputs"] = {"directory": str(runs), "signals": ["*"]}
    return sc


def status_of(res):
    return json.loads((Path(res.run_dir) / "status.json").read_text())


def test_mixed_system_equals_the_fmi2_run_in_both_loops(built, tmp_path):
    from pppauv_cosim import run_scenario

    ref = run_scenario(one_auv(tmp_path / "fmi2", NATIVE), postprocess=False)
    assert ref.ok, ref.message
    assert status_of(ref)["master"] == "compiled"
    for master in ("compiled", "python"):
        mixed = run_scenario(one_auv(tmp_path / master, MIXED, master=master),
                             postprocess=False)
        assert mixed.ok, mixed.message
        assert status_of(mixed)["master"] == master
        assert {n: i.fmu.fmi_version for n, i in mixed.system.instances.items()} == {
            "auv": "3.0", "auv_ctrl": "2.0", "auv_ref": "3.0", "auv_dist": "2.0"}
        assert sorted(mixed.series) == sorted(ref.series) and len(mixed.series["time"]) == 31
        for k, v in ref.series.items():
            assert np.array_equal(np.asarray(mixed.series[k]), np.asarray(v)), (master, k)


def test_output_derivatives_of_an_fmi3_source_reach_an_fmi2_plant_in_both_loops(built, tmp_path):
    """NativeOceanDisturbance@3 (fmi3GetOutputDerivatives) -> NativeAuvPlant (FMI 2.0,
    canInterpolateInputs): the derivatives are passed, in C as in Python."""
    from pppauv_cosim import run_scenario
    from pppauv_cosim.setup.system import check_scenario, derivative_connections

    fmus = dict(NATIVE, disturbance="NativeOceanDisturbance@3", controller="NativePPController@3")
    sc = one_auv(tmp_path / "plan", fmus)
    sc["simulation"]["input_derivatives"] = "auto"
    system = check_scenario(sc)
    plan = derivative_connections(system.connections, system.instances, system.simulation)
    assert len(plan) == 5 and {c.src for c in plan} == {"auv_dist"}
    runs = {}
    for master in ("compiled", "python", "held"):
        sc = one_auv(tmp_path / master, fmus, master="python" if master == "held" else master)
        sc["simulation"]["input_derivatives"] = "off" if master == "held" else "auto"
        r = run_scenario(sc, postprocess=False)
        assert r.ok, r.message
        assert status_of(r)["master"] == ("python" if master == "held" else master)
        runs[master] = r.series
    for k, v in runs["python"].items():
        assert np.array_equal(np.asarray(runs["compiled"][k]), np.asarray(v)), k
    assert not np.array_equal(runs["python"]["auv.x"], runs["held"]["auv.x"])


def test_setup_reads_the_fmi3_model_description(built, tmp_path):
    from pppauv_cosim.errors import ScenarioError
    from pppauv_cosim.setup.system import check_scenario as build_system
    from pppauv_cosim.setup.system import derivative_connections

    sc = one_auv(tmp_path, MIXED)
    sc["simulation"]["input_derivatives"] = "auto"
    system = build_system(sc)
    plant = system.instances["auv"].fmu
    assert plant.fmi_version == "3.0" and plant.path.name == "NativeAuvPlant.fmi3.fmu"
    x = plant.variables["x"]
    assert (x.type, x.causality, x.unit) == ("Real", "output", "m")
    assert plant.variables["time"].causality == "independent"
    assert "x" in plant.no_feedthrough                  # ModelStructure Output dependencies=""
    assert not any(c.src == "time" or c.src_var.name == "time" for c in system.connections)
    # the disturbance (FMI 2.0, output derivatives) feeds the FMI 3.0 plant: held, not planned
    assert derivative_connections(system.connections, system.instances,
                                  system.simulation) == []
    bad = copy.deepcopy(sc)
    bad["connections"] = [{"from": "auv_ref.x_d", "to": "auv.tau_X"}]
    with pytest.raises(ScenarioError, match=r"unit mismatch: 'auv_ref.x_d' is in m, "
                                            r"'auv.tau_X' in N"):
        build_system(bad)
    bad["connections"] = [{"from": "auv_ref.x_d", "to": "auv.x"}]
    with pytest.raises(ScenarioError, match="output"):
        build_system(bad)


def test_ssp_export_and_import_of_the_mixed_system(built, tmp_path):
    from pppauv_cosim import run_scenario
    from pppauv_cosim.interop.export_ssp import export_ssp
    from pppauv_cosim.setup.ssp import scenario_dict_from_ssp

    sc = one_auv(tmp_path / "runs", MIXED, stop=1.0)
    ssp = Path(export_ssp(sc, tmp_path / "mixed.ssp")["path"])
    back = scenario_dict_from_ssp(ssp)
    back.setdefault("outputs", {}).update(directory=str(tmp_path / "runs"), signals=["*"])
    back.setdefault("simulation", {})["input_derivatives"] = "off"
    a = run_scenario(sc, postprocess=False)
    b = run_scenario(back, postprocess=False)
    assert a.ok and b.ok, (a.message, b.message)
    versions = {n: i.fmu.fmi_version for n, i in b.system.instances.items()}
    assert versions == {"auv": "3.0", "auv_ctrl": "2.0", "auv_ref": "3.0", "auv_dist": "2.0"}
    for k, v in a.series.items():
        assert np.array_equal(np.asarray(b.series[k]), np.asarray(v)), k


def test_formation_fmi3_scenario_is_formation_native_with_fmi3_builds():
    import tomllib
    f3 = tomllib.loads((SCEN / "formation_fmi3.toml").read_text())
    nat = tomllib.loads((SCEN / "formation_native.toml").read_text())
    assert f3["fmus"] == {k: f"builtin:{v}@3" for k, v in NATIVE.items()}
    f3.pop("fmus"), nat.pop("fmus")
    assert f3 == nat


def _table(run_dir):
    with open(Path(run_dir) / "timeseries.csv") as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array(rows[1:], dtype=float)


@pytest.mark.slow
def test_formation_fmi3_equals_the_fmi2_formation(built, tmp_path):
    out = {}
    for tag, scen, extra in (("fmi3", "formation_fmi3.toml", []),
                             ("fmi2", "formation_native.toml",
                              ["--set", "simulation.input_derivatives=off"])):
        d = tmp_path / tag
        r = subprocess.run([sys.executable, "-m", "pppauv_cosim.cli", "run", str(SCEN / scen),
                            "--stop", "3", "--out", str(d), "-q", "--no-postprocess", *extra],
                           capture_output=True, text=True, cwd=str(ROOT), timeout=600)
        assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
        out[tag] = d
    (h3, a3), (h2, a2) = _table(out["fmi3"]), _table(out["fmi2"])
    assert h3 == h2 and a3.shape == a2.shape == (31, len(h2))
    rel = np.abs(a3 - a2) / np.maximum(np.abs(a2), 1.0)
    assert rel.max() <= 1e-12
    s3 = json.loads((out["fmi3"] / "status.json").read_text())
    assert s3["status"] == "ok" and s3["master"] == "compiled"


def test_ecos_runs_the_fmi3_builds_as_the_fmi2_builds(built, tmp_path):
    """A third-party host with FMI 3.0 support (ecospy) runs the one-AUV loop of FMI 3.0 builds
    and gives its run of the FMI 2.0 builds bit for bit (libcosim has no FMI 3.0: docs/fmi3.md)."""
    from pppauv_cosim.execution.run import setup

    H.need("ecospy")
    sc3 = one_auv(tmp_path, {k: v + "@3" for k, v in NATIVE.items()}, stop=2.0)
    s3, s2 = setup(sc3), setup(one_auv(tmp_path, NATIVE, stop=2.0))
    assert {i.fmu.fmi_version for i in s3.instances.values()} == {"3.0"}
    a, b = H.run_ecos(s3), H.run_ecos(s2)
    assert sorted(a) == sorted(b) and len(b["time"]) == 21 and H.finite_series(a)
    for k, v in b.items():
        assert np.array_equal(np.asarray(a[k]), np.asarray(v)), k


def test_a_failing_fmi3_block_stops_the_run_cleanly_naming_the_fmi3_call(built, tmp_path):
    """The plant (FMI 3.0) refuses a step (|theta| reached theta_max): the run stops in both
    loops with the block, the FMI 3.0 call and the time named, the rows so far kept."""
    from pppauv_cosim import run_scenario

    for master in ("compiled", "python"):
        sc = one_auv(tmp_path / master, MIXED, master=master)
        sc["instances"]["auv"]["parameters"]["theta_max"] = 1e-4
        r = run_scenario(sc, postprocess=False)
        st = status_of(r)
        assert r.status == "failed" and st["master"] == master
        assert r.message.startswith("auv (NativeAuvPlant): fmi3DoStep returned status Error at "
                                    "t = "), r.message
        assert "reached theta_max" in r.message and r.failure.instance == "auv"
        assert 0 < len(r.series["time"]) < 31 and r.failure.time > 0


def test_the_fmu3slave_adapter_gets_sets_and_restores_states(built):
    """execution.fmu_slaves.FMU3Slave: the FMU2Slave calls the master makes, on an FMI 3.0
    build, give the FMI 2.0 build's answers (the Boolean conversion of the hot-loop call
    included), and its FMU state calls restore a run."""
    import ctypes

    from fmpy import extract, read_model_description
    from fmpy.fmi2 import fmi2Boolean, fmi2ValueReference

    from pppauv_cosim.execution.fmu_slaves import FMU2Slave, FMU3Slave, slave_class
    from pppauv_cosim.execution.slots import _shared_callbacks

    assert slave_class("3.0") is FMU3Slave and slave_class("2.0") is FMU2Slave
    name = "NativePPController"
    out = {}
    for cls, key in ((FMU3Slave, name + "@3"), (FMU2Slave, name)):
        md = read_model_description(str(built[key]))
        var = {v.name: v for v in md.modelVariables}
        f = cls(guid=md.guid, unzipDirectory=extract(str(built[key])),
                modelIdentifier=name, instanceName="a")
        f.instantiate(visible=False, callbacks=_shared_callbacks(), loggingOn=False)
        f.setupExperiment(startTime=0.0, stopTime=1.0)
        f.enterInitializationMode()
        f.setString([var["law"].valueReference], ["pp_iftsmc"])
        bools = [v.valueReference for v in md.modelVariables if v.type == "Boolean"]
        f.setBoolean(bools[:1], [True])
        f.exitInitializationMode()
        ins = [v.valueReference for v in md.modelVariables
               if v.causality == "input" and v.type in ("Real", "Float64")]
        reals = [v.valueReference for v in md.modelVariables
                 if v.causality == "output" and v.type in ("Real", "Float64")]
        ints = [v.valueReference for v in md.modelVariables if v.type in ("Integer", "Int32")]
        get_b = f._functions["fmi2GetBoolean"]
        vr = (fmi2ValueReference * len(bools))(*bools)
        buf = (fmi2Boolean * len(bools))()
        assert get_b(f.component, vr, len(bools), buf) == 0
        rows = []
        for k in range(20):
            f.setReal(ins, [0.01 * ((k + j) % 7) for j in range(len(ins))])
            if k == 10:
                state = f.getFMUstate()
                blob = f.serializeFMUstate(state)
            f.doStep(0.01 * k, 0.01)
            rows.append(f.getReal(reals) + f.getInteger(ints))
        f.setFMUstate(f.deSerializeFMUstate(blob))
        f.freeFMUstate(state)
        again = []
        for k in range(10, 20):
            f.setReal(ins, [0.01 * ((k + j) % 7) for j in range(len(ins))])
            f.doStep(0.01 * k, 0.01)
            again.append(f.getReal(reals) + f.getInteger(ints))
        assert again == rows[10:]
        out[key] = (rows, list(buf), f.getString([var["law"].valueReference]))
        f.terminate()
        f.freeInstance()
    assert out[name + "@3"] == out[name]
    assert out[name][1][0] == 1 and ctypes.sizeof(fmi2Boolean) == 4


def test_setup_reads_the_same_block_from_both_builds(built):
    """Per native block: the FmuInfo setup makes of the FMI 3.0 build equals the FMI 2.0 build's
    (variables as the master handles them, no-feedthrough outputs, the pppauv-cosim annotation:
    sampled and the String choices, the units' SI base units), ``time`` aside."""
    from pppauv_cosim.fmus.build import ensure_built
    from pppauv_cosim.fmus.native_build import available_names
    from pppauv_cosim.setup.fmu_files import read_fmu

    names = list(available_names())
    paths = ensure_built(names=names + [n + "@3" for n in names], log=None)

    def err(msg, hint=""):
        raise AssertionError(msg)

    for n in names:
        a = read_fmu("x", f"builtin:{n}@3", paths[n + "@3"], n + "@3", err)
        b = read_fmu("x", f"builtin:{n}", paths[n], n, err)
        assert (a.fmi_version, b.fmi_version) == ("3.0", "2.0")
        assert a.variables.pop("time").causality == "independent"
        assert a.variables == b.variables, n
        assert (a.no_feedthrough, a.choices, a.sampled, a.base_units) == (
            b.no_feedthrough, b.choices, b.sampled, b.base_units), n
    assert read_fmu("x", "c", paths["NativePPController@3"], "c", err).sampled
