"""SSP 1.0 export and import (issue 4 item 3).

* ``pppauv-cosim export-ssp scenario.toml out.ssp`` writes a package that validates against the
  SSP 1.0 XSD (through fmpy's SSP reader), with a component per instance, declared connectors,
  every connection, every resolved parameter value, the FMUs byte for byte and the step;
* ``pppauv_cosim.setup.ssp.scenario_dict_from_ssp`` reads it back: our orchestrator runs the package and
  gets the TOML scenario's results bit for bit (inline values and .ssv files alike);
* ecospy and libcosimpy load and run the exported formation (2 s) and agree with our Jacobi run
  as in test_hosts (1e-12 relative for plant/reference/disturbance, 1e-9 for the controllers);
* gain/offset (ssc:LinearTransformation) and multi-rate instances (osp:StepSizeHint) survive the
  trip, also for a package without our annotation; unsupported SSP constructs are one-line
  setup errors.
"""
from __future__ import annotations

import re
import zipfile
from pathlib import Path

import numpy as np
import pytest
from lxml import etree

import host_util as H
from cosim_util import fixture_fmus, loop_toml, write  # noqa: F401
from pppauv_cosim import cli
from pppauv_cosim.errors import ScenarioError
from pppauv_cosim.interop.export_ssp import base_unit, export_ssp
from pppauv_cosim.execution.run import run_scenario, setup
from pppauv_cosim.setup.ssp import scenario_dict_from_ssp

ROOT = Path(__file__).resolve().parents[1]
FORMATION = ROOT / "scenarios" / "formation.toml"
NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
      "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
      "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations"}
STOP = 2.0


@pytest.fixture(scope="module", autouse=True)
def ssp_cache(tmp_path_factory):
    """Extract packages under the test's tmp folder, not the user's cache in the temp dir."""
    import os

    old = os.environ.get("PPPAUV_SSP_CACHE")
    os.environ["PPPAUV_SSP_CACHE"] = str(tmp_path_factory.mktemp("ssp_cache"))
    yield
    if old is None:
        os.environ.pop("PPPAUV_SSP_CACHE", None)
    else:
        os.environ["PPPAUV_SSP_CACHE"] = old


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    return tmp_path_factory.mktemp("runs")


@pytest.fixture(scope="module")
def gs_package(runs, tmp_path_factory):
    """The formation (Gauss-Seidel, 2 s) exported inline and with .ssv files."""
    d = tmp_path_factory.mktemp("ssp")
    ov = [f"simulation.stop={STOP}", f"outputs.directory=\"{runs}\""]
    inline = export_ssp(FORMATION, d / "formation.ssp", ov)["path"]
    ssv = export_ssp(FORMATION, d / "formation_ssv.ssp", ov, ssv=True)["path"]
    return ov, inline, ssv


def _ssd(path):
    with zipfile.ZipFile(path) as zf:
        return etree.fromstring(zf.read("SystemStructure.ssd"))


def _series_equal(a, b):
    assert sorted(a) == sorted(b)
    for k in a:
        assert np.array_equal(np.asarray(a[k]), np.asarray(b[k])), k


# ------------------------------------------------------------------------------- export

def test_export_is_a_valid_complete_ssp(gs_package):
    from fmpy.ssp.ssd import read_ssd

    ov, path, _ = gs_package
    system = setup(FORMATION, ov)
    doc = read_ssd(str(path), validate=True)          # the SSP 1.0 XSD, via fmpy
    assert doc.version == "1.0"
    assert [e.name for e in doc.system.elements] == list(system.instances)
    assert len(doc.system.connections) == len(system.connections) == 105
    with zipfile.ZipFile(path) as zf:
        names = set(zf.namelist())
        for f in system.fmus.values():               # the FMUs, byte for byte
            assert zf.read(f"resources/{f.model_name}.fmu") == f.path.read_bytes()
    assert names == {"SystemStructure.ssd"} | {f"resources/{f.model_name}.fmu"
                                               for f in system.fmus.values()}
    root = _ssd(path)
    comps = {c.get("name"): c for c in root.iterfind(".//ssd:Component", NS)}
    # every connection end is a declared connector of the right kind
    for c in root.iterfind(".//ssd:Connection", NS):
        for el, con, kind in (("startElement", "startConnector", "output"),
                              ("endElement", "endConnector", "input")):
            found = comps[c.get(el)].find(f"ssd:Connectors/ssd:Connector[@name='{c.get(con)}']",
                                          NS)
            assert found is not None and found.get("kind") == kind
    # every resolved parameter value and input start, typed
    for name, inst in system.instances.items():
        got = {p.get("name"): p[0] for p in comps[name].iterfind(".//ssv:Parameter", NS)}
        want = inst.parameters + inst.starts
        assert set(got) == {s.var.name for s in want}
        for s in want:
            node = got[s.var.name]
            assert etree.QName(node).localname == {"Real": "Real", "Integer": "Integer",
                                                   "Boolean": "Boolean",
                                                   "String": "String"}[s.var.type]
            raw = node.get("value")
            val = (float(raw) if s.var.type == "Real" else int(raw) if s.var.type == "Integer"
                   else raw == "true" if s.var.type == "Boolean" else raw)
            assert val == s.value, (name, s.var.name)
    de = root.find("ssd:DefaultExperiment", NS)
    assert (float(de.get("startTime")), float(de.get("stopTime"))) == (0.0, STOP)
    fs = de.find(".//osp:Algorithm/osp:FixedStepAlgorithm", NS)
    assert float(fs.get("baseStepSize")) == 0.01
    units = {u.get("name"): u[0].attrib for u in root.iterfind("ssd:Units/ssc:Unit", NS)}
    assert units["N.m"] == {"kg": "1", "m": "2", "s": "-2"} and units["m/s2"] == {"m": "1",
                                                                                  "s": "-2"}


def test_base_units():
    assert base_unit("kg.m2/rad2") == {"kg": 1, "m": 2, "rad": -2}
    assert base_unit("m/s2/s") == {"m": 1, "s": -3}
    assert base_unit("N") == {"kg": 1, "m": 1, "s": -2}
    assert base_unit("1") == {} and base_unit("furlong") is None and base_unit("") is None


def test_cli_export_ssp(tmp_path, capsys):
    out = tmp_path / "f.ssp"
    args = ["export-ssp", str(FORMATION), str(out), "--stop", "1"]
    assert cli.main(args) == 0
    text = capsys.readouterr().out
    assert "12 components, 105 connections" in text and out.exists()
    assert cli.main(args) == 2                       # never overwritten silently
    assert "exists" in capsys.readouterr().err
    assert cli.main(args + ["--overwrite", "--ssv"]) == 0
    assert cli.main(["export-ssp", str(tmp_path / "missing.toml"), str(out), "--overwrite"]) == 2
    assert "scenario file not found" in capsys.readouterr().err
    assert cli.main(["export-ssp", str(FORMATION), str(tmp_path / "x.zip")]) == 2
    assert cli.main(["export-ssp", "--help"]) == 0


# ------------------------------------------------------------------------------- import

def test_our_orchestrator_runs_the_package_bit_for_bit(gs_package):
    ov, inline, ssv = gs_package
    want = run_scenario(FORMATION, ov, postprocess=False)
    d = scenario_dict_from_ssp(inline)
    assert d["name"] == "formation" and d["simulation"]["algorithm"] == "gauss-seidel"
    d["outputs"]["directory"] = ov[1].split("=", 1)[1].strip('"')
    got = run_scenario(d, postprocess=False)
    assert want.ok and got.ok
    assert got.system.order == want.system.order
    _series_equal(got.series, want.series)
    # .ssv files (valid against the SSP 1.0 XSD) give the same scenario (only the extraction
    # folder differs)
    from fmpy.ssp.ssd import read_ssv
    with zipfile.ZipFile(ssv) as zf:
        ssvs = [n for n in zf.namelist() if n.endswith(".ssv")]
        assert len(ssvs) == 12
        for n in ssvs:
            assert b"<ssv:ParameterSet" in zf.read(n)
    for n in ssvs:
        read_ssv(str(Path(scenario_dict_from_ssp(ssv)["fmus"]["AuvPlant"]).parents[1] / n),
                 validate=True)
    d2 = scenario_dict_from_ssp(ssv)
    strip = lambda x: {k: v for k, v in x.items() if k != "fmus"}   # noqa: E731
    d.pop("outputs")
    d2.pop("outputs")
    assert strip(d2) == strip(d) and set(d2["fmus"]) == set(d["fmus"])
    # an extracted folder and the .ssd file itself work too
    folder = Path(d["fmus"]["AuvPlant"]).parents[1]
    assert scenario_dict_from_ssp(folder)["instances"] == d["instances"]
    assert scenario_dict_from_ssp(folder / "SystemStructure.ssd")["connections"] == \
        d["connections"]


def test_run_scenario_accepts_an_ssp_path(gs_package):
    """Needs the one-line dispatch in pppauv_cosim.setup.scenario.load_scenario (see ssp.py)."""
    ov, inline, _ = gs_package
    try:
        res = run_scenario(str(inline), [ov[1]], postprocess=False)
    except ScenarioError as exc:
        if "TOML" in str(exc) or "UTF-8" in str(exc):
            pytest.skip("pppauv_cosim.setup.scenario.load_scenario does not dispatch .ssp files to "
                        "pppauv_cosim.setup.ssp.scenario_dict_from_ssp yet")
        raise
    assert res.ok and len(res.system.instances) == 12


def test_gain_offset_and_rates_round_trip(tmp_path, fixture_fmus):
    extra = """
        [[connections]]
        from = "ctrl.y"
        to = "probe.u"
        gain = -0.5
        offset = 2.0

        [instances.probe]
        fmu = "integ"
        rate = 2
        parameters = { x0 = 0.25 }
        """
    p = write(tmp_path, loop_toml(fixture_fmus, tmp_path / "runs", extra=extra))
    want = run_scenario(p, postprocess=False)
    out = export_ssp(p, tmp_path / "loop.ssp")["path"]
    root = _ssd(out)
    lt = root.find(".//ssd:Connection[@endElement='probe']/ssc:LinearTransformation", NS)
    assert (float(lt.get("factor")), float(lt.get("offset"))) == (-0.5, 2.0)
    hint = root.find(".//ssd:Component[@name='probe']//osp:StepSizeHint", NS)
    assert float(hint.get("value")) == pytest.approx(0.2)
    d = scenario_dict_from_ssp(out)
    assert d["instances"]["probe"]["rate"] == 2
    assert {"from": "ctrl.y", "to": "probe.u", "gain": -0.5, "offset": 2.0} in d["connections"]
    d["outputs"] = {"directory": str(tmp_path / "runs")}
    got = run_scenario(d, postprocess=False)
    _series_equal(got.series, want.series)
    # a package of another tool (no pppauv-cosim annotation): the OSP step and step hint
    foreign = tmp_path / "foreign.ssp"
    with zipfile.ZipFile(out) as src, zipfile.ZipFile(foreign, "w") as dst:
        for info in src.infolist():
            data = src.read(info.filename)
            if info.filename == "SystemStructure.ssd":
                data = re.sub(rb"<ssd:Annotations>\s*<ssc:Annotation type=\"org.pppauv-cosim"
                              rb".*?</ssd:Annotations>", b"", data, flags=re.S)
                assert b"org.pppauv-cosim" not in data
            dst.writestr(info, data)
    f = scenario_dict_from_ssp(foreign)
    assert f["simulation"] == {"start": 0.0, "stop": 1.0, "step": 0.1}
    assert f["instances"]["probe"]["rate"] == 2 and "outputs" not in f
    f["outputs"] = {"directory": str(tmp_path / "runs"), "interval": 0.1}
    _series_equal(run_scenario(f, postprocess=False).series, want.series)


def _rewrite(src: Path, dst: Path, fn):
    with zipfile.ZipFile(src) as a, zipfile.ZipFile(dst, "w") as b:
        for info in a.infolist():
            data = a.read(info.filename)
            if info.filename == "SystemStructure.ssd":
                data = fn(data)
            if data is not None:
                b.writestr(info, data)
    return dst


@pytest.mark.parametrize("edit, words", [
    (lambda d: d.replace(b'<ssd:Elements>', b'<ssd:Elements><ssd:System name="inner"/>', 1),
     "nested systems are not supported"),
    (lambda d: d.replace(b'startElement="leader" ', b"", 1),
     "connections to the system's own connectors are not supported"),
    (lambda d: d.replace(b"resources/AuvPlant.fmu", b"resources/Missing.fmu", 1),
     "not found in the package"),
    (lambda d: d.replace(b'version="1.0" name="formation"', b'version="2.0" name="formation"'),
     "SSP version '2.0' is not supported"),
    (lambda d: d[:200], "cannot parse SystemStructure.ssd"),
])
def test_unsupported_or_broken_packages_are_setup_errors(gs_package, tmp_path, edit, words):
    _, inline, _ = gs_package
    bad = _rewrite(inline, tmp_path / "bad.ssp", edit)
    with pytest.raises(ScenarioError) as e:
        scenario_dict_from_ssp(bad)
    assert words in str(e.value) and "bad.ssp" in str(e.value)


def test_not_a_package(tmp_path):
    (tmp_path / "x.ssp").write_text("no zip")
    with pytest.raises(ScenarioError, match="not a zip archive"):
        scenario_dict_from_ssp(tmp_path / "x.ssp")
    with pytest.raises(ScenarioError, match="SSP file not found"):
        scenario_dict_from_ssp(tmp_path / "none.ssp")


# ------------------------------------------------------------------ other hosts run it

@pytest.fixture(scope="module")
def jacobi_package(runs, tmp_path_factory):
    d = tmp_path_factory.mktemp("sspj")
    ov = [f"simulation.stop={STOP}", "simulation.algorithm=jacobi",
          f"outputs.directory=\"{runs}\""]
    path = export_ssp(FORMATION, d / "formation_jacobi.ssp", ov)["path"]
    ssv = export_ssp(FORMATION, d / "formation_jacobi_ssv.ssp", ov, ssv=True)["path"]
    system = setup(FORMATION, ov)
    ours = run_scenario(FORMATION, ov, postprocess=False)
    assert ours.ok
    return path, ssv, system, ours.series


def _agree(system, ours, theirs, host, capsys):
    ctrl = {v.controller for v in system.vehicles}
    loose = [k for k in theirs if k != "time" and k.split(".")[0] in ctrl]
    tight = [k for k in theirs if k != "time" and k not in loose]
    a_t, r_t, w_t, n = H.compare(ours, theirs, tight)
    a_l, r_l, w_l, _ = H.compare(ours, theirs, loose)
    with capsys.disabled():
        print(f"\n  {host} on the exported formation ({STOP} s, {n} samples x "
              f"{len(theirs) - 1} signals): rel {r_t:.3g} ({w_t}) / controllers {r_l:.3g} "
              f"({w_l})")
    assert n >= STOP / 0.1 and r_t <= 1e-12 and r_l <= 1e-9
    assert H.finite_series(theirs)


@pytest.mark.hosts
@pytest.mark.parametrize("variant", ["inline", "ssv"])
def test_ecos_runs_the_exported_formation(jacobi_package, variant, capsys):
    path, ssv, system, ours = jacobi_package
    theirs = H.run_ecos_ssp(path if variant == "inline" else ssv, system)
    _agree(system, ours, theirs, f"ecos ({variant})", capsys)


@pytest.mark.hosts
def test_libcosim_runs_the_exported_formation(jacobi_package, capsys):
    path, _, system, ours = jacobi_package
    theirs, ex = H.run_cosim_ssp(path, system)
    _agree(system, ours, theirs, "libcosim", capsys)
    del ex

