"""FMI 2.0 compliance of every built-in FMU (issue 2 item 4)."""
import math
import zipfile
import xml.etree.ElementTree as ET

import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from fmi_util import Loaded

NAMES = ["AuvPlant", "PPController", "FormationReference", "OceanDisturbance", "AcousticLink",
         "FollowerReference"]


@pytest.mark.parametrize("name", NAMES)
def test_fmpy_validate_is_clean(fmus, name):
    assert validate_fmu(str(fmus[name])) == []


@pytest.mark.parametrize("name", NAMES)
def test_model_description_has_units_descriptions_initial_unknowns(fmus, name):
    with zipfile.ZipFile(fmus[name]) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    units = {u.get("name") for u in root.find("UnitDefinitions")}
    outputs = []
    for i, sv in enumerate(root.find("ModelVariables"), 1):
        assert sv.get("description"), f"{sv.get('name')} has no description"
        child = sv[0]
        if child.tag == "Real":
            assert child.get("unit") in units, f"{sv.get('name')} has no declared unit"
        if sv.get("causality") == "output":
            outputs.append(str(i))
    ms = root.find("ModelStructure")
    assert [u.get("index") for u in ms.find("Outputs")] == outputs
    assert [u.get("index") for u in ms.find("InitialUnknowns")] == outputs
    co = root.find("CoSimulation")
    assert co.get("canGetAndSetFMUstate") == "true" and co.get("canSerializeFMUstate") == "true"


def test_contract_variable_names(fmus):
    """The FMU-CONTRACT §1–4 names and causalities exist exactly."""
    ch = ["x", "y", "z", "theta", "psi"]
    want = {
        "AuvPlant": {"input": [f"tau_{c}" for c in "XYZMN"] + [f"dist_{c}" for c in ch]
                     + ["current_speed", "current_direction"],
                     "output": ch + ["u", "v", "w", "q", "r"] + [f"{c}_dot" for c in ch]},
        "PPController": {"input": ch + ["u", "v", "w", "q", "r"] + [f"{c}_d" for c in ch]
                         + [f"{c}_d_dot" for c in ch] + [f"{c}_d_ddot" for c in ch],
                         "output": [f"tau_{c}" for c in "XYZMN"]
                         + [f"{p}_{c}" for p in ("U", "Ud_hat", "e", "rho", "eps", "s") for c in ch]
                         + ["violations", "rearms"]
                         # SPEC §12.3 (docs/FMU-CONTRACT.md): margin exits apart, counts per channel
                         + ["margin_exits"] + [f"{k}_{c}" for k in ("violations", "margin_exits", "rearms")
                                               for c in ch]},
        "FormationReference": {"output": [f"{c}_d{s}" for s in ("", "_dot", "_ddot") for c in ch]},
        "OceanDisturbance": {"output": [f"dist_{c}" for c in ch]},
        # FMU-CONTRACT §7
        "AcousticLink": {"input": ch + [f"{c}_dot" for c in ch] + ["rx_x", "rx_y", "rx_z"],
                         "output": [f"L_{c}" for c in ch] + [f"L_{c}_dot" for c in ch]
                         + ["L_time", "packets_sent", "packets_received", "packets_lost"]},
        "FollowerReference": {"input": [f"L_{c}" for c in ch] + [f"L_{c}_dot" for c in ch]
                              + ["L_time"],
                              "output": [f"{c}_d{s}" for s in ("", "_dot", "_ddot") for c in ch]
                              + ["age"]},
    }
    for name, groups in want.items():
        md = read_model_description(str(fmus[name]))
        caus = {v.name: v.causality for v in md.modelVariables}
        for causality, names in groups.items():
            for n in names:
                assert caus.get(n) == causality, f"{name}.{n}: {caus.get(n)} != {causality}"
        assert [v.name for v in md.modelVariables if v.causality == "output"] == groups["output"]


@pytest.mark.parametrize("name", NAMES)
def test_state_round_trip_generic(fmus, name):
    """save at t1, step to t2, restore, step again → identical outputs (also serialized)."""
    inst = Loaded(fmus[name]).init()
    outs = [v for v in inst.md.modelVariables if v.causality == "output" and v.type == "Real"]
    ovr = [v.valueReference for v in outs]
    ins = [v.valueReference for v in inst.md.modelVariables
           if v.causality == "input" and v.type == "Real"]

    def run(t0, n):
        res = []
        for k in range(n):
            if ins:
                inst.fmu.setReal(ins, [0.001 * ((k + j) % 7) for j in range(len(ins))])
            inst.fmu.doStep(t0 + 0.01 * k, 0.01)
            res.append(inst.fmu.getReal(ovr))
        return res

    run(0.0, 10)
    st = inst.fmu.getFMUstate()
    a = run(0.1, 10)
    inst.fmu.setFMUstate(st)
    b = run(0.1, 10)
    inst.fmu.setFMUstate(inst.fmu.deSerializeFMUstate(inst.fmu.serializeFMUstate(st)))
    c = run(0.1, 10)
    inst.fmu.freeFMUstate(st)
    inst.free()
    assert a == b == c
    assert len(a) == 10 and any(any(x != 0.0 for x in row) for row in a)


@pytest.mark.parametrize("name", NAMES)
def test_illegal_calls_are_refused_not_crashing(fmus, name, capfd):
    inst = Loaded(fmus[name], logging=True)
    with pytest.raises(FMICallException):
        inst.fmu.doStep(0.0, 0.01)          # before exitInitializationMode
    inst.fmu.exitInitializationMode()
    with pytest.raises(FMICallException):
        inst.fmu.doStep(0.0, -0.01)         # negative step
    inst.fmu.freeInstance()
    text = capfd.readouterr().out
    assert "before exitInitializationMode" in text and "must be > 0" in text


def test_reset_and_reinitialize(fmus):
    p = Loaded(fmus["AuvPlant"]).init(u0=1.0)
    for _ in range(10):
        p.step(0.1)
    x1, = p.get("x")
    p.fmu.reset()
    p.fmu.setupExperiment(startTime=0.0)
    p.fmu.enterInitializationMode()
    p.set({"u0": 1.0})
    p.fmu.exitInitializationMode()
    p.t = 0.0
    assert p.get("x") == [0.0]
    for _ in range(10):
        p.step(0.1)
    assert p.get("x") == [x1]
    p.free()


def test_many_instances_in_one_process_are_independent(fmus):
    ctrls = [Loaded(fmus["PPController"], f"c{i}").init(gamma_o=3.2 + i) for i in range(3)]
    for i, c in enumerate(ctrls):
        c.set({"u": 0.01 * (i + 1)})
    for k in range(2):
        for c in ctrls:
            c.fmu.doStep(0.01 * k, 0.01)
    est = [c.get("Ud_hat_x")[0] for c in ctrls]
    for c in ctrls:
        c.free()
    assert len(set(est)) == 3
