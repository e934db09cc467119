"""A user's FMI 3.0 block swaps in (docs/fmi3.md): a third-party-style AUV plant written by hand in
C against the FMI 3.0 headers only (tests/fmus/simple_auv_plant3.c, no code of our FMU framework;
the model of tests/fmus/simple_auv_plant.c), with a hand-written FMI 3.0 modelDescription, runs in
the one-AUV loop under our controller:

* the FMU is clean for ``fmpy validate``;
* under the native PP controller (inverse_model = "inertia", §6.3 disturbances) the run is ok, in
  the compiled loop, and every recorded signal equals the run with the FMI 2.0 build of the same
  plant (tests/fmus/simple_auv_plant.c) bit for bit.
"""
from __future__ import annotations

import copy
import json
import subprocess
import uuid
import zipfile
from pathlib import Path

import numpy as np
import pytest

import host_util as H
from test_plant_mismatch import CH, NU, PAR, _model_description

HERE = Path(__file__).resolve().parent


def _model_description3(token: str) -> str:
    rows, vr = [], 0

    def add(name, causality, start=None, variability="continuous"):
        nonlocal vr
        s = f' start="{start!r}"' if start is not None else ""
        rows.append(f'    <Float64 name="{name}" valueReference="{vr}" causality="{causality}" '
                    f'variability="{variability}"{s}/>')
        vr += 1

    for n in ("tau_X", "tau_Y", "tau_Z", "tau_M", "tau_N"):
        add(n, "input", 0.0)
    for c in CH:
        add(f"dist_{c}", "input", 0.0)
    add("current_speed", "input", 0.0)
    add("current_direction", "input", 0.0)
    for n in CH + NU:
        add(n, "output")
    for c in CH:
        add(f"{c}_dot", "output")
    for n in CH + NU:
        add(f"{n}0", "parameter", 0.0, "fixed")
    for n, v, _ in PAR:
        add(n, "parameter", v, "fixed")
    rows.append(f'    <Float64 name="time" valueReference="{vr}" causality="independent" '
                f'variability="continuous"/>')
    outs = "".join(f'    <Output valueReference="{k}"/>\n' for k in range(12, 27))
    init = "".join(f'    <InitialUnknown valueReference="{k}"/>\n' for k in range(12, 27))
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="SimpleAuvPlant3" instantiationToken="{token}"
  generationTool="hand-written test fixture" variableNamingConvention="flat">
  <CoSimulation modelIdentifier="SimpleAuvPlant3" canHandleVariableCommunicationStepSize="true"/>
  <DefaultExperiment startTime="0" stopTime="10" stepSize="0.01"/>
  <ModelVariables>
{chr(10).join(rows)}
  </ModelVariables>
  <ModelStructure>
{outs}{init}  </ModelStructure>
</fmiModelDescription>
"""


def _compile(src: Path, out: Path, name: str, folder: str, md: str) -> Path:
    import fmpy

    so = out / f"{name}.so"
    inc = Path(fmpy.__file__).parent / "c-code"
    res = subprocess.run(["gcc", "-O2", "-shared", "-fPIC", "-std=c99", "-Wall", "-Werror",
                          f"-I{inc}", str(src), "-o", str(so), "-lm"], capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    fmu = out / f"{name}.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        z.writestr("modelDescription.xml", md)
        z.write(so, f"binaries/{folder}/{name}.so")
    return fmu


@pytest.fixture(scope="module")
def plants(tmp_path_factory):
    """(the FMI 3.0 plant, the FMI 2.0 plant of the same model), compiled here with gcc."""
    out = tmp_path_factory.mktemp("thirdparty3")
    token = "{" + str(uuid.uuid4()) + "}"
    p3 = _compile(HERE / "fmus" / "simple_auv_plant3.c", out, "SimpleAuvPlant3", "x86_64-linux",
                  _model_description3(token))
    p2 = _compile(HERE / "fmus" / "simple_auv_plant.c", out, "SimpleAuvPlant", "linux64",
                  _model_description("{" + str(uuid.uuid4()) + "}"))
    return p3, p2


def test_the_thirdparty_fmi3_plant_is_valid(plants):
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(plants[0])) == []


def test_the_thirdparty_fmi3_plant_runs_under_our_controller(plants, tmp_path):
    from pppauv_cosim import run_scenario

    def scenario(plant, runs):
        sc = copy.deepcopy(H.ONE_AUV)
        sc["simulation"].update(stop=10.0, algorithm="gauss-seidel")
        sc["fmus"].update(plant=str(plant), controller="builtin:NativePPController")
        sc["instances"]["auv_ctrl"]["parameters"] = {"inverse_model": "inertia"}
        sc["outputs"] = {"directory": str(runs), "signals": ["auv.*", "auv_ctrl.*"]}
        return sc

    r3 = run_scenario(scenario(plants[0], tmp_path / "fmi3"), postprocess=False)
    r2 = run_scenario(scenario(plants[1], tmp_path / "fmi2"), postprocess=False)
    assert r3.ok and r2.ok, (r3.message, r2.message)
    assert r3.system.instances["auv"].fmu.fmi_version == "3.0"
    assert json.loads((Path(r3.run_dir) / "status.json").read_text())["master"] == "compiled"
    assert sorted(r3.series) == sorted(r2.series) and len(r3.series["time"]) == 101
    for k, v in r2.series.items():
        assert np.array_equal(np.asarray(r3.series[k]), np.asarray(v)), k
    # the loop closed: the controller moved the plant (its tracking errors shrink)
    e = np.abs(np.asarray(r3.series["auv_ctrl.e_x"]))
    assert np.all(np.isfinite(e)) and e[-1] < 0.5 * e[0]


def test_fmi3_types_the_master_does_not_handle_are_refused_at_setup(plants, tmp_path):
    """A Float32 output or an FMI 3.0 enumeration of a user's block: setup refuses to connect or
    set it with one line naming the variable and its type (nothing reaches the master)."""
    from pppauv_cosim.errors import ScenarioError
    from pppauv_cosim.setup.system import check_scenario

    md = _model_description3("{" + str(uuid.uuid4()) + "}").replace(
        '  </ModelVariables>',
        '    <Float32 name="f32_out" valueReference="60" causality="output" '
        'variability="continuous"/>\n'
        '    <Float32 name="f32_in" valueReference="61" causality="input" '
        'variability="continuous" start="0"/>\n'
        '    <Enumeration name="mode" valueReference="62" declaredType="Mode" '
        'causality="parameter" variability="fixed" start="1"/>\n  </ModelVariables>').replace(
        '  <DefaultExperiment', '  <TypeDefinitions>\n    <EnumerationType name="Mode">\n'
        '      <Item name="a" value="1"/><Item name="b" value="2"/>\n'
        '    </EnumerationType>\n  </TypeDefinitions>\n  <DefaultExperiment').replace(
        '    <Output valueReference="12"/>', '    <Output valueReference="60"/>\n'
        '    <Output valueReference="12"/>').replace(
        '    <InitialUnknown valueReference="12"/>', '    <InitialUnknown valueReference="60"/>\n'
        '    <InitialUnknown valueReference="12"/>')
    fmu = _compile(HERE / "fmus" / "simple_auv_plant3.c", tmp_path, "SimpleAuvPlant3",
                   "x86_64-linux", md)
    from fmpy.validation import validate_fmu
    assert validate_fmu(str(fmu)) == []

    def scenario(**edit):
        sc = copy.deepcopy(H.ONE_AUV)
        sc["fmus"].update(plant=str(fmu), controller="builtin:NativePPController")
        sc["instances"]["auv2"] = {"fmu": "plant"}
        sc["outputs"] = {"directory": str(tmp_path / "runs"), "signals": ["auv.x"]}
        sc.update(edit)
        return sc

    info = check_scenario(scenario()).instances["auv"].fmu
    assert info.variables["f32_out"].type == "Float32"
    assert info.variables["mode"].type == "Enumeration (Int64)"
    with pytest.raises(ScenarioError, match=r"'auv.f32_out' is Float32, a type pppauv-cosim "
                                            r"does not connect"):
        check_scenario(scenario(connections=[{"from": "auv.f32_out", "to": "auv2.f32_in"}]))
    sc = scenario()
    sc["instances"]["auv2"]["parameters"] = {"mode": 2}
    with pytest.raises(ScenarioError, match=r"'mode' has unsupported type Enumeration \(Int64\)"):
        check_scenario(sc)
