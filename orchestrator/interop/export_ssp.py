"""``pppauv-cosim export-ssp SCENARIO.toml OUT.ssp``: any scenario as an SSP 1.0 package.

::

    pppauv-cosim export-ssp SCENARIO.toml OUT.ssp [--set KEY=VALUE ...] [--stop T] [--ssv]
                            [--overwrite]

The package (a zip) holds

* ``SystemStructure.ssd``: one ``ssd:Component`` per instance (``source="resources/X.fmu"``) with
  ``ssd:Connectors`` for every input and output of its FMU (libcosim and ecos refuse a connection
  whose connectors are not declared) and its parameter values and input start values as an
  inline ``ssd:ParameterBinding`` (``--ssv``: one ``resources/<instance>.ssv`` file each),
  ``ssv:ParameterSet name="initial"`` (ecos applies parameter sets by name:
  ``EcosSimulation.init(parameter_set="initial")``; libcosim takes the first set);
  ``ssd:Connections`` with ``ssc:LinearTransformation`` for gain/offset; ``ssd:Units`` with the SI
  base-unit exponents of every declared unit it can parse; ``ssd:DefaultExperiment`` with start,
  stop and the step as the Open Simulation Platform annotation
  (``osp:FixedStepAlgorithm baseStepSize``; without a step libcosim segfaults), and a
  ``osp:StepSizeHint`` on instances with ``rate > 1``;
* ``resources/<Model>.fmu``: every FMU the scenario uses, byte for byte;
* scenario events (``[[events]]``; SSP 1.0 has no timed events): in our annotation (read back by
  :mod:`pppauv_cosim.setup.ssp`) and as an OSP scenario file ``OUT.scenario.json`` beside the
  package for libcosim/cosim-cli (:mod:`pppauv_cosim.interop.osp_scenario`);
* an annotation ``org.pppauv-cosim.scenario`` with what SSP has no place for (algorithm, step,
  recording, output signals, metrics/plots settings, instance rates, seed) as JSON, so that
  :func:`pppauv_cosim.setup.ssp.scenario_dict_from_ssp` reads the package back into the same scenario.

Values are the fully resolved ones (defaults, ``--set`` overrides and the ``[formation]``
expansion applied, drawn initial states included), so the package is self-contained.
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import re
import sys
import tempfile
import zipfile
from pathlib import Path

from pppauv_cosim.fmu_src.pppmath.units import base_unit  # noqa: F401 (also this module's API)

from ..errors import EXIT_OK, EXIT_SETUP, ScenarioError
from ..setup.events import event_table

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    "pc": "https://pppauv-cosim.invalid/ssp/1.0",
}
SCENARIO_ANNOTATION = "org.pppauv-cosim.scenario"
OSP_ANNOTATION = "com.opensimulationplatform"
PARAMETER_SET = "initial"
FMU_TYPE = "application/x-fmu-sharedlibrary"
_SSP_TYPE = {"Real": "Real", "Integer": "Integer", "Enumeration": "Integer", "Boolean": "Boolean",
             "String": "String"}
_KIND = {"input": "input", "output": "output", "parameter": "parameter",
         "calculatedParameter": "calculatedParameter"}

def _q(prefix, tag):
    return f"{{{NS[prefix]}}}{tag}"


def _fmt(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _resource_names(system) -> dict:
    """FMU key -> file name in resources/ (the model name, made unique)."""
    names, used = {}, set()
    for key, f in system.fmus.items():
        base = re.sub(r"[^A-Za-z0-9_.-]", "_", f.model_name) or key
        name = f"{base}.fmu"
        if name in used:
            name = f"{base}_{re.sub(r'[^A-Za-z0-9_.-]', '_', key)}.fmu"
        used.add(name)
        names[key] = name
    return names


def _parameter_set(E, inst):
    """The ssv:ParameterSet of one instance (parameters and input starts)."""
    ps = E(_q("ssv", "ParameterSet"), {"version": "1.0", "name": PARAMETER_SET},
           nsmap={"ssv": NS["ssv"]})   # the ssv: prefix also in a standalone .ssv file
    params = E(_q("ssv", "Parameters"))
    ps.append(params)
    for s in inst.parameters + inst.starts:
        p = E(_q("ssv", "Parameter"), {"name": s.var.name})
        p.append(E(_q("ssv", _SSP_TYPE[s.var.type]), {"value": _fmt(s.value)}))
        params.append(p)
    return ps, len(params)


def _scenario_annotation(system) -> dict:
    sc, sim = system.scenario, system.simulation
    return {
        "format": 1,
        "description": sc.description,
        "simulation": {"start": sim.start, "stop": sim.stop, "step": sim.step,
                       "algorithm": sim.algorithm, "output_interval": sim.output_interval,
                       "seed": sim.seed, "order": sim.order, "timeout": sim.timeout},
        "outputs": {"signals": list(sc.outputs["signals"]), "format": sc.outputs["format"]},
        "metrics": dict(sc.metrics),
        "plots": dict(sc.plots),
        "rates": {n: i.rate for n, i in system.instances.items() if i.rate != 1},
        "vehicles": [v.as_dict() for v in system.vehicles],
        "source_scenario": str(sc.path) if sc.path is not None else None,
        # scenario events (SSP 1.0 has no timed events): every one, targets resolved; also as an
        # OSP scenario file beside the .ssp (interop.osp_scenario)
        **({"events": [event_table(e) for e in system.events]} if system.events else {}),
    }


def build_ssd(system, resources: dict, ssv: bool):
    """(ssd root element, {resource name: bytes of extra files})."""
    from lxml import etree

    E = etree.Element
    sc, sim = system.scenario, system.simulation
    from .. import __version__

    root = E(_q("ssd", "SystemStructureDescription"), nsmap=NS)
    root.set("version", "1.0")
    root.set("name", sc.stem)
    root.set("generationTool", f"pppauv-cosim {__version__}")
    root.set("generationDateAndTime",
             datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"))
    sysel = etree.SubElement(root, _q("ssd", "System"), {"name": sc.stem})
    if sc.description:
        sysel.set("description", sc.description)
    elements = etree.SubElement(sysel, _q("ssd", "Elements"))
    extra: dict = {}
    units_used = set()
    for name, inst in system.instances.items():
        comp = etree.SubElement(elements, _q("ssd", "Component"), {
            "name": name, "type": FMU_TYPE, "source": f"resources/{resources[inst.fmu.key]}"})
        conns = etree.SubElement(comp, _q("ssd", "Connectors"))
        set_names = {s.var.name for s in inst.parameters + inst.starts}
        for v in inst.fmu.variables.values():
            if v.causality not in ("input", "output") and not (
                    v.causality == "parameter" and v.name in set_names):
                continue
            if v.type not in _SSP_TYPE:
                continue
            c = etree.SubElement(conns, _q("ssd", "Connector"), {"name": v.name,
                                                                 "kind": _KIND[v.causality]})
            if v.description:
                c.set("description", v.description)
            t = etree.SubElement(c, _q("ssc", _SSP_TYPE[v.type]))
            if v.type == "Real" and v.unit and base_unit(v.unit) is not None:
                t.set("unit", v.unit)
                units_used.add(v.unit)
        if not len(conns):
            comp.remove(conns)
        if inst.parameters or inst.starts:
            ps, _ = _parameter_set(E, inst)
            bindings = etree.SubElement(comp, _q("ssd", "ParameterBindings"))
            if ssv:
                fname = f"resources/{name}.ssv"
                doc = etree.ElementTree(ps)
                extra[fname] = etree.tostring(doc, xml_declaration=True, encoding="UTF-8",
                                              pretty_print=True)
                etree.SubElement(bindings, _q("ssd", "ParameterBinding"), {
                    "type": "application/x-ssp-parameter-set", "source": fname})
            else:
                b = etree.SubElement(bindings, _q("ssd", "ParameterBinding"),
                                     {"type": "application/x-ssp-parameter-set"})
                pv = etree.SubElement(b, _q("ssd", "ParameterValues"))
                pv.append(ps)
        if inst.rate != 1:
            anns = etree.SubElement(comp, _q("ssd", "Annotations"))
            a = etree.SubElement(anns, _q("ssc", "Annotation"), {"type": OSP_ANNOTATION})
            etree.SubElement(a, _q("osp", "StepSizeHint"), {"value": repr(sim.step * inst.rate)})
    if system.connections:
        cel = etree.SubElement(sysel, _q("ssd", "Connections"))
        for c in system.connections:
            e = etree.SubElement(cel, _q("ssd", "Connection"), {
                "startElement": c.src, "startConnector": c.src_var.name,
                "endElement": c.dst, "endConnector": c.dst_var.name})
            if c.gain != 1.0 or c.offset != 0.0:
                etree.SubElement(e, _q("ssc", "LinearTransformation"),
                                 {"factor": repr(float(c.gain)), "offset": repr(float(c.offset))})
    if units_used:
        uel = etree.SubElement(root, _q("ssd", "Units"))
        for u in sorted(units_used):
            ue = etree.SubElement(uel, _q("ssc", "Unit"), {"name": u})
            etree.SubElement(ue, _q("ssc", "BaseUnit"),
                             {k: str(v) for k, v in sorted(base_unit(u).items())})
    stop = sim.start + sim.n_steps * sim.step
    if abs(stop - sim.stop) <= 1e-9 * max(1.0, abs(sim.stop)):
        stop = sim.stop
    de = etree.SubElement(root, _q("ssd", "DefaultExperiment"),
                          {"startTime": repr(sim.start), "stopTime": repr(stop)})
    anns = etree.SubElement(de, _q("ssd", "Annotations"))
    a = etree.SubElement(anns, _q("ssc", "Annotation"), {"type": OSP_ANNOTATION})
    alg = etree.SubElement(a, _q("osp", "Algorithm"))
    etree.SubElement(alg, _q("osp", "FixedStepAlgorithm"), {"baseStepSize": repr(sim.step)})
    anns = etree.SubElement(root, _q("ssd", "Annotations"))
    a = etree.SubElement(anns, _q("ssc", "Annotation"), {"type": SCENARIO_ANNOTATION})
    pc = etree.SubElement(a, _q("pc", "Scenario"), {"format": "application/json"})
    pc.text = json.dumps(_scenario_annotation(system), sort_keys=True, default=str)
    return root, extra


def export_ssp(source, out, overrides=None, *, ssv: bool = False, overwrite: bool = False,
               log=None) -> dict:
    """Write the SSP package of a scenario (TOML path or dict); returns a summary dict.
    Raises :class:`ScenarioError` for setup problems and an existing ``out`` (unless
    ``overwrite``)."""
    from lxml import etree

    from ..execution.run import setup

    out = Path(out)
    if out.suffix.lower() != ".ssp":
        raise ScenarioError(f"'{out}' does not end in .ssp", file=str(out),
                            hint="name the package e.g. formation.ssp")
    if out.exists() and not overwrite:
        raise ScenarioError(f"'{out}' exists", file=str(out),
                            hint="pass --overwrite to replace it or choose another name")
    system = setup(source, overrides, log=log)
    resources = _resource_names(system)
    root, extra = build_ssd(system, resources, ssv)
    ssd = etree.tostring(etree.ElementTree(root), xml_declaration=True, encoding="UTF-8",
                         pretty_print=True)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=out.name + ".", suffix=".tmp", dir=str(out.parent))
    os.close(fd)
    try:
        with zipfile.ZipFile(tmp, "w") as zf:
            zf.writestr(zipfile.ZipInfo("SystemStructure.ssd", date_time=_now()), ssd,
                        compress_type=zipfile.ZIP_DEFLATED)
            for key, name in resources.items():
                # an FMU is a zip already: stored, byte for byte
                zf.write(system.fmus[key].path, f"resources/{name}",
                         compress_type=zipfile.ZIP_STORED)
            for name, data in extra.items():
                zf.writestr(zipfile.ZipInfo(name, date_time=_now()), data,
                            compress_type=zipfile.ZIP_DEFLATED)
        os.replace(tmp, out)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    from .osp_scenario import write_osp_scenario

    scen_path, scen_warn = write_osp_scenario(system, out)
    return {"path": out, "components": len(system.instances),
            "connections": len(system.connections), "fmus": dict(resources),
            "parameters": sum(len(i.parameters) + len(i.starts)
                              for i in system.instances.values()),
            "step": system.simulation.step, "warnings": list(system.warnings) + scen_warn,
            "events": len(system.events), "scenario_file": scen_path}


def _now():
    return datetime.datetime.now().timetuple()[:6]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="pppauv-cosim export-ssp",
        description="Write a scenario as an SSP 1.0 package (SystemStructure.ssd + the FMUs) "
                    "that ecos, libcosim (OSP) or pppauv-cosim itself can run.")
    ap.add_argument("scenario", help="scenario TOML file")
    ap.add_argument("out", help="the .ssp file to write")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="override any dotted key (as for a run)")
    ap.add_argument("--stop", type=float, default=None, metavar="T",
                    help="shorthand for --set simulation.stop=T")
    ap.add_argument("--ssv", action="store_true",
                    help="parameter values in resources/<instance>.ssv files instead of inline")
    ap.add_argument("--overwrite", action="store_true", help="replace an existing OUT")
    try:
        args = ap.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code) if isinstance(exc.code, int) and exc.code else (
            EXIT_OK if exc.code in (0, None) else EXIT_SETUP)
    ov = list(args.overrides)
    if args.stop is not None:
        ov.append(f"simulation.stop={args.stop!r}")
    summary = export_ssp(args.scenario, args.out, ov, ssv=args.ssv, overwrite=args.overwrite,
                         log=lambda msg="": None)
    for w in summary["warnings"]:
        print(w if w.startswith("warning:") else f"warning: {w}", file=sys.stderr)
    print(f"wrote {summary['path']}: {summary['components']} components, "
          f"{summary['connections']} connections, {summary['parameters']} parameter values, "
          f"{len(summary['fmus'])} FMUs, step {summary['step']!r} s")
    if summary.get("scenario_file"):
        print(f"wrote {summary['scenario_file']}: the {summary['events']} scenario events as an "
              "OSP scenario (cosim run ... --scenario FILE; libcosimpy load_scenario)")
    return EXIT_OK

