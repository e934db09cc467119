"""First-order FMI input derivatives in the master (issue 12 item 2), with a tiny C FMU pair
compiled here (tests/fmus_c/deriv_pair.c against fmpy's FMI 2.0 headers): a source y = a sin(w t)
with maxOutputDerivativeOrder = 1 and an integrator x = ∫u with canInterpolateInputs = true.

With derivatives the integrator integrates the ramp u_k + u̇_k (t − t_k): the error of x(T)
against ∫ a sin(w t) dt is O(h²); held (``input_derivatives = "off"``), O(h)."""
from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import textwrap
import zipfile
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
SRC = HERE / "fmus_c" / "deriv_pair.c"

MD = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="{id}" guid="{{{guid}}}"
  generationTool="pppauv-cosim tests" variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="{id}" canHandleVariableCommunicationStepSize="true"
    {caps}/>
  <ModelVariables>
{vars}
  </ModelVariables>
  <ModelStructure>
    <Outputs>
{outs}
    </Outputs>
    <InitialUnknowns>
{outs}
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""

SOURCE_VARS = """    <ScalarVariable name="y" valueReference="0" causality="output" variability="continuous" initial="calculated"><Real/></ScalarVariable>
    <ScalarVariable name="a" valueReference="1" causality="parameter" variability="fixed" initial="exact"><Real start="1.0"/></ScalarVariable>
    <ScalarVariable name="w" valueReference="2" causality="parameter" variability="fixed" initial="exact"><Real start="1.0"/></ScalarVariable>
    <ScalarVariable name="n_der" valueReference="3" causality="output" variability="discrete" initial="calculated"><Real/></ScalarVariable>"""
INTEG_VARS = """    <ScalarVariable name="u" valueReference="0" causality="input" variability="continuous"><Real start="0.0"/></ScalarVariable>
    <ScalarVariable name="x" valueReference="1" causality="output" variability="continuous" initial="calculated"><Real/></ScalarVariable>
    <ScalarVariable name="n_set" valueReference="2" causality="output" variability="discrete" initial="calculated"><Real/></ScalarVariable>"""


def _outs(idx):
    return "\n".join(f'      <Unknown index="{i}" dependencies=""/>' for i in idx)


def _build(tmp: Path, ident: str, define: str | None, caps: str, vars_: str, outs) -> Path:
    import fmpy

    inc = Path(fmpy.__file__).parent / "c-code"
    d = tmp / ident
    (d / "binaries" / "linux64").mkdir(parents=True)
    cmd = ["gcc", "-shared", "-fPIC", "-O1", f"-I{inc}", str(SRC), "-o",
           str(d / "binaries" / "linux64" / f"{ident}.so"), "-lm"]
    if define:
        cmd.insert(1, f"-D{define}")
    subprocess.run(cmd, check=True, capture_output=True)
    guid = {"SineSource": "1a2b3c4d-0000-0000-0000-000000000001",
            "RampIntegrator": "1a2b3c4d-0000-0000-0000-000000000002",
            "HoldIntegrator": "1a2b3c4d-0000-0000-0000-000000000003"}[ident]
    (d / "modelDescription.xml").write_text(MD.format(id=ident, guid=guid, caps=caps,
                                                      vars=vars_, outs=_outs(outs)))
    fmu = tmp / f"{ident}.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        for p in d.rglob("*"):
            if p.is_file():
                z.write(p, p.relative_to(d).as_posix())
    return fmu


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    if shutil.which("gcc") is None or os.uname().machine != "x86_64":
        pytest.skip("needs gcc on linux64")
    tmp = tmp_path_factory.mktemp("derivfmus")
    return {
        "source": _build(tmp, "SineSource", "SINE_SOURCE", 'maxOutputDerivativeOrder="1"',
                         SOURCE_VARS, (1, 4)),
        "ramp": _build(tmp, "RampIntegrator", None, 'canInterpolateInputs="true"', INTEG_VARS,
                       (2, 3)),
        "hold": _build(tmp, "HoldIntegrator", None, 'canInterpolateInputs="false"', INTEG_VARS,
                       (2, 3)),
    }


def _scenario(tmp_path, fmus, target="ramp", sim="", gain=1.0):
    text = textwrap.dedent(f"""
        [simulation]
        stop = 10.0
        step = 0.1
        output_interval = 0.1
        {sim}

        [fmus]
        src = "{fmus['source']}"
        integ = "{fmus[target]}"

        [instances.sine]
        fmu = "src"
        parameters = {{ a = 1.0, w = 0.7 }}

        [instances.integ]
        fmu = "integ"

        [[connections]]
        from = "sine.y"
        to = "integ.u"
        gain = {gain}

        [outputs]
        directory = "{tmp_path / 'runs'}"
        """)
    p = tmp_path / "deriv.toml"
    p.write_text(text)
    return p


def _run(path, overrides=()):
    from pppauv_cosim import run_scenario

    res = run_scenario(path, overrides=list(overrides))
    assert res.status == "ok", res.message
    return res


def _exact(T, a=1.0, w=0.7):
    return a * (1.0 - math.cos(w * T)) / w


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_ramp_with_derivatives_is_second_order(tmp_path, fmus, algorithm):
    path = _scenario(tmp_path, fmus, sim=f'algorithm = "{algorithm}"')
    on = _run(path)
    off = _run(path, ['simulation.input_derivatives="off"'])
    T = 10.0
    x_on, x_off = on.series["integ.x"][-1], off.series["integ.x"][-1]
    err_on, err_off = abs(x_on - _exact(T)), abs(x_off - _exact(T))
    # held: the left Riemann sum, error ~ h/2 * |y(T) - y(0)| (O(h)); ramp: trapezoid, O(h²)
    assert err_off > 0.02
    assert err_on < 0.1 * err_off and err_on < 2e-3
    # one derivative call per macro step on each side, none when off
    n = on.system.simulation.n_steps
    assert on.series["sine.n_der"][-1] == n and on.series["integ.n_set"][-1] == n
    assert off.series["sine.n_der"][-1] == 0 and off.series["integ.n_set"][-1] == 0
    meta = json.loads((on.run_dir / "metadata.json").read_text())
    assert meta["input_derivatives"] == {"mode": "auto", "links": ["sine.y -> integ.u"]}
    meta = json.loads((off.run_dir / "metadata.json").read_text())
    assert meta["input_derivatives"] == {"mode": "off", "links": []}


def test_trapezoid_exactly(tmp_path, fmus):
    """The ramp the target integrates is u_k + ẏ(t_k)(t − t_k): x(T) equals that sum."""
    res = _run(_scenario(tmp_path, fmus))
    h, w = 0.1, 0.7
    x = sum(math.sin(w * k * h) * h + 0.5 * w * math.cos(w * k * h) * h * h for k in range(100))
    assert res.series["integ.x"][-1] == pytest.approx(x, rel=1e-12)


def test_gain_applies_to_the_derivative(tmp_path, fmus):
    res = _run(_scenario(tmp_path, fmus, gain=2.0))
    assert res.series["integ.x"][-1] == pytest.approx(2.0 * _exact(10.0), abs=4e-3)


def test_no_derivatives_without_both_capabilities(tmp_path, fmus):
    from pppauv_cosim.api import setup

    sysm = setup(_scenario(tmp_path, fmus, target="hold"))
    assert sysm.derivative_connections == []
    res = _run(_scenario(tmp_path, fmus, target="hold"))
    assert res.series["sine.n_der"][-1] == 0


def test_compiled_master_falls_back_and_matches(tmp_path, fmus, monkeypatch):
    from pppauv_cosim.execution import fastloop, master

    path = _scenario(tmp_path, fmus)
    ref = _run(path).series["integ.x"]
    monkeypatch.setattr(master, "ALGORITHMS", {**master.ALGORITHMS, **fastloop.ALGORITHMS})
    got = _run(path).series["integ.x"]
    assert list(got) == list(ref)


def test_shipped_pythonfmu_blocks_stay_sample_and_hold():
    """pythonfmu 0.7 has no input derivatives: the formation's links are all held."""
    from pppauv_cosim.api import setup

    root = HERE.parent
    sysm = setup(root / "scenarios" / "formation.toml")
    assert sysm.derivative_connections == []


def test_bad_mode_is_a_scenario_error(tmp_path, fmus):
    from pppauv_cosim.api import setup
    from pppauv_cosim.errors import ScenarioError

    with pytest.raises(ScenarioError) as ei:
        setup(_scenario(tmp_path, fmus), ['simulation.input_derivatives="on"'])
    assert "simulation.input_derivatives" in str(ei.value)
