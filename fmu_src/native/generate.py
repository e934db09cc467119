"""Generator of the modelDescription.xml and the C variable header of a native FMU from its twin.

A native FMU (fmu_src/native/<folder>/) is a drop-in replacement of a pythonfmu slave of
fmu_src/models/ (its *twin*): the same variables with the same names, value references, types,
causality, variability, initial, units, start values, min/max and descriptions, and the same
ModelStructure.  None of that is typed here: :func:`twin` instantiates the twin's slave class
(in a child interpreter, so that its modules never enter the calling process) and returns its own
``to_xml()`` (the XML the pythonfmu FMU ships, UnitDefinitions and InitialUnknowns included)
together with the exact start values of its attributes; the generator copies the twin's
``UnitDefinitions``, ``ModelVariables`` and ``ModelStructure`` elements verbatim, and its ``DefaultExperiment`` and
``VendorAnnotations`` (the block's string choices, whether it is sampled) when it has them, and
writes a new header (model identifier, GUID, capabilities) around them. A block added to the
registry thus gets the twin's units (with their BaseUnits), dependencies, DefaultExperiment and
choices without a line here.

* :func:`twin(spec)` -> :class:`Twin` -- the twin's variables (``Twin.variables``: one
  :class:`Variable` per ScalarVariable, value-reference order);
* :func:`model_description(spec, tw, guid, generation_time="")` -- ``modelDescription.xml``
  (FMI 2.0 co-simulation, the spec's ``canInterpolateInputs`` / ``maxOutputDerivativeOrder``);
* :func:`model_description3(spec, tw, guid, generation_time="")` -- the FMI 3.0 Co-Simulation
  ``modelDescription.xml``, converted from the FMI 2.0 one (same variables, value references,
  units, default experiment, dependencies; plus the independent ``time``, :func:`time_vr`);
* :func:`c_header(spec, tw, guid)` -- ``<spec.header>``: ``VR_<name>`` (value reference) and
  ``IR_/II_/IB_/IS_<name>`` (index among the Real / Integer / Boolean / String values) per
  variable, the ``Fmi2Var`` table and ``FMI2_GENERATED_FIELDS`` (the generated part of the
  ``Fmi2Model`` initializer, see common/fmi2_slave.h);
* :func:`write(spec, outdir, guid=...)` -- both files.

``spec`` is any object with the attributes of ``pppauv_cosim.fmus.native_build.NativeFmu``: ``name``
(model identifier), ``twin`` (``"module:Class"`` in fmu_src/models), ``folder``, ``sources`` (the
model's C files), ``header``, ``can_interpolate_inputs``, ``max_output_derivative_order``,
``description``.

By hand: ``python fmu_src/native/generate.py NAME OUTDIR`` (NAME from the registry in
orchestrator/native_build.py, a zero GUID), then compile as native_build.compile_shared does.
"""
from __future__ import annotations

import copy
import json
import math
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
MODELS = ROOT / "fmu_src" / "models"
MATH_PARENT = ROOT / "fmu_src"
COMMON = HERE / "common"

TYPES = ("Real", "Integer", "Boolean", "String")
TYPE_PREFIX = {"Real": "IR_", "Integer": "II_", "Boolean": "IB_", "String": "IS_"}
CAUSALITY = {"input": "FMI2_INPUT", "output": "FMI2_OUTPUT", "parameter": "FMI2_PARAMETER",
             "calculatedParameter": "FMI2_CALCULATED_PARAMETER", "local": "FMI2_LOCAL",
             "independent": "FMI2_INDEPENDENT"}
VARIABILITY = {"constant": "FMI2_CONSTANT", "fixed": "FMI2_FIXED", "tunable": "FMI2_TUNABLE",
               "discrete": "FMI2_DISCRETE", "continuous": "FMI2_CONTINUOUS"}
STRING_MAX = 255        # FMI2_STRING_MAX of common/fmi2_slave.h


@dataclass(frozen=True)
class Variable:
    name: str
    vr: int
    type: str                 # Real | Integer | Boolean | String
    causality: str
    variability: str
    index: int                # among the variables of its type
    start: object             # the twin's attribute value (float, int, bool, str)


@dataclass
class Twin:
    module: str
    cls: str
    xml: str                  # the twin's to_xml()
    variables: list
    description: str

    @property
    def root(self) -> ET.Element:
        return ET.fromstring(self.xml)

    def of_type(self, kind: str) -> list:
        return [v for v in self.variables if v.type == kind]


# ------------------------------------------------------------------------------------ the twin

def _dump_twin(target: str) -> None:
    """Child interpreter: print the twin's XML and exact start values as one JSON line."""
    sys.path[:0] = [str(MODELS), str(MATH_PARENT)]
    module, cls = target.split(":")
    mod = __import__(module)
    slave = getattr(mod, cls)(instance_name="pppauv-native-generate")
    root = slave.to_xml()
    starts = {}
    for v in slave.vars.values():
        val = getattr(slave, v.name)
        if isinstance(val, float) and not math.isfinite(val):
            val = repr(val)                     # JSON has no inf/nan
            starts[v.name] = {"float": val}
        else:
            starts[v.name] = val
    print(json.dumps({"xml": ET.tostring(root, encoding="unicode"), "starts": starts}))


def twin(spec) -> Twin:
    """The variables of ``spec.twin`` as its pythonfmu slave declares them (child interpreter)."""
    res = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--dump-twin",
                          spec.twin], capture_output=True, text=True, cwd=str(ROOT))
    if res.returncode != 0:
        raise RuntimeError(f"instantiating the twin {spec.twin} of {spec.name} failed:\n"
                           f"{res.stdout}{res.stderr}")
    data = json.loads(res.stdout.strip().splitlines()[-1])
    root = ET.fromstring(data["xml"])
    counts = dict.fromkeys(TYPES, 0)
    out = []
    for sv in root.find("ModelVariables").findall("ScalarVariable"):
        kind = sv[0].tag
        if kind not in TYPES:
            raise ValueError(f"{spec.twin}: variable {sv.get('name')} has type {kind}")
        name = sv.get("name")
        start = data["starts"][name]
        if isinstance(start, dict):
            start = float(start["float"])
        if kind == "Real":
            start = float(start)
        elif kind in ("Integer", "Boolean"):
            start = int(start)
        else:
            start = str(start)
            if len(start.encode()) > STRING_MAX:
                raise ValueError(f"{spec.twin}: String start of {name} longer than {STRING_MAX}")
        out.append(Variable(name, int(sv.get("valueReference")), kind, sv.get("causality", "local"),
                            sv.get("variability", "continuous"), counts[kind], start))
        counts[kind] += 1
    vrs = [v.vr for v in out]
    if vrs != sorted(vrs) or len(set(vrs)) != len(vrs):
        raise ValueError(f"{spec.twin}: value references not increasing: {vrs}")
    return Twin(spec.twin.split(":")[0], spec.twin.split(":")[1], data["xml"], out,
                root.get("description", ""))


# ------------------------------------------------------------------------- modelDescription

LOG_CATEGORIES = [
    ("logStatusWarning", "Log messages with fmi2Warning status."),
    ("logStatusDiscard", "Log messages with fmi2Discard status."),
    ("logStatusError", "Log messages with fmi2Error status (always logged)."),
    ("logStatusFatal", "Log messages with fmi2Fatal status."),
    ("logAll", "Log all messages (life-cycle calls too)."),
]


def _b(x: bool) -> str:
    return "true" if x else "false"


def model_description(spec, tw: Twin, guid: str, generation_time: str = "") -> str:
    src = tw.root
    desc = tw.description + (f" -- {spec.description}" if spec.description else
                             f" -- native C implementation (no Python), same variables as {tw.cls}")
    attrs = {"fmiVersion": "2.0", "modelName": spec.name, "guid": guid, "description": desc,
             "author": src.get("author", "pppauv-cosim"), "license": src.get("license", "MIT"),
             "version": src.get("version", "0.1.0"),
             "generationTool": "pppauv-cosim pppauv_cosim.fmus.native_build (gcc)"}
    if generation_time:
        attrs["generationDateAndTime"] = generation_time
    attrs["variableNamingConvention"] = src.get("variableNamingConvention", "structured")
    attrs["numberOfEventIndicators"] = "0"
    root = ET.Element("fmiModelDescription", attrs)
    cs = ET.SubElement(root, "CoSimulation", {
        "modelIdentifier": spec.name, "needsExecutionTool": "false",
        "canHandleVariableCommunicationStepSize": "true",
        "canInterpolateInputs": _b(spec.can_interpolate_inputs),
        "maxOutputDerivativeOrder": str(int(spec.max_output_derivative_order)),
        "canRunAsynchronuously": "false", "canBeInstantiatedOnlyOncePerProcess": "false",
        "canNotUseMemoryManagementFunctions": "false", "canGetAndSetFMUstate": "true",
        "canSerializeFMUstate": "true", "providesDirectionalDerivative": "false"})
    files = ET.SubElement(cs, "SourceFiles")
    # the file names (FMI 2.0 §4.3.1: names relative to sources/, no patterns): spec.sources
    # may hold glob patterns ("*.c"), source_names the files they resolve to
    names = getattr(spec, "source_names", None) or [Path(p).name for p in spec.sources]
    for f in ["fmi2_slave.c", *names]:
        ET.SubElement(files, "File", {"name": f})
    ud = src.find("UnitDefinitions")
    if ud is not None:
        root.append(copy.deepcopy(ud))
    cats = ET.SubElement(root, "LogCategories")
    for name, text in LOG_CATEGORIES:
        ET.SubElement(cats, "Category", {"name": name, "description": text})
    if getattr(spec, "default_experiment", None) is not None:
        start, stop, step = spec.default_experiment
        ET.SubElement(root, "DefaultExperiment", {"startTime": repr(float(start)),
                                                  "stopTime": repr(float(stop)),
                                                  "stepSize": repr(float(step))})
    elif src.find("DefaultExperiment") is not None:
        root.append(copy.deepcopy(src.find("DefaultExperiment")))
    if src.find("VendorAnnotations") is not None:
        root.append(copy.deepcopy(src.find("VendorAnnotations")))
    root.append(copy.deepcopy(src.find("ModelVariables")))
    root.append(copy.deepcopy(src.find("ModelStructure")))
    ET.indent(root, "  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


# ------------------------------------------------------------------ FMI 3.0 modelDescription

#: FMI 2.0 ScalarVariable type element -> FMI 3.0 variable element
FMI3_TYPE = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}
#: the FMI 2.0 attributes of a ScalarVariable / of its type element that FMI 3.0 keeps as they are
_VAR_ATTRS = ("name", "valueReference", "description", "causality", "variability", "initial")
_TYPE_ATTRS = ("declaredType", "quantity", "unit", "displayUnit", "relativeQuantity", "min", "max",
               "nominal", "unbounded", "reinit")
#: name of the FMI 3.0 independent variable (FMI 3.0 requires exactly one)
TIME_NAME = "time"


def time_vr(tw: Twin) -> int:
    """Value reference of the FMI 3.0 independent variable ``time``: the one after the twin's
    last (common/fmi3_slave.c uses the same rule)."""
    return (max(v.vr for v in tw.variables) + 1) if tw.variables else 0


def model_description3(spec, tw: Twin, guid: str, generation_time: str = "") -> str:
    """``modelDescription.xml`` of the FMI 3.0 Co-Simulation build, converted from the FMI 2.0 one
    of :func:`model_description` (so both carry the same variables, value references, start
    values, units, default experiment and dependencies): ``guid`` -> ``instantiationToken``;
    ScalarVariable -> Float64 / Int32 / Boolean / String; ModelStructure indices -> value
    references; VendorAnnotations -> Annotations; the independent variable ``time``
    (:func:`time_vr`); no event mode, no intermediate update, no early return."""
    src = ET.fromstring(model_description(spec, tw, guid, generation_time))
    attrs = {k: v for k, v in src.attrib.items()
             if k not in ("fmiVersion", "guid", "numberOfEventIndicators")}
    attrs = {"fmiVersion": "3.0", "modelName": attrs.pop("modelName"),
             "instantiationToken": guid, **attrs}
    root = ET.Element("fmiModelDescription", attrs)
    cs2 = src.find("CoSimulation")
    ET.SubElement(root, "CoSimulation", {
        "modelIdentifier": cs2.get("modelIdentifier"), "needsExecutionTool": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false",
        "canGetAndSetFMUState": cs2.get("canGetAndSetFMUstate"),
        "canSerializeFMUState": cs2.get("canSerializeFMUstate"),
        "providesDirectionalDerivatives": "false", "providesAdjointDerivatives": "false",
        "providesPerElementDependencies": "false",
        "canHandleVariableCommunicationStepSize":
            cs2.get("canHandleVariableCommunicationStepSize"),
        "maxOutputDerivativeOrder": cs2.get("maxOutputDerivativeOrder"),
        "providesIntermediateUpdate": "false", "mightReturnEarlyFromDoStep": "false",
        "canReturnEarlyAfterIntermediateUpdate": "false", "hasEventMode": "false",
        "providesEvaluateDiscreteStates": "false"})
    for tag in ("UnitDefinitions",):
        el = src.find(tag)
        if el is not None:
            root.append(copy.deepcopy(el))
    td = src.find("TypeDefinitions")
    if td is not None:
        out = ET.SubElement(root, "TypeDefinitions")
        for st in td:
            t = st[0]
            ET.SubElement(out, FMI3_TYPE.get(t.tag, t.tag) + "Type",
                          {"name": st.get("name"), **({"description": st.get("description")}
                                                      if st.get("description") else {}),
                           **{k: v for k, v in t.attrib.items() if k in _TYPE_ATTRS}})
    cats = src.find("LogCategories")
    if cats is not None:
        out = ET.SubElement(root, "LogCategories")
        for c in cats:
            ET.SubElement(out, "Category", {"name": c.get("name"), "description":
                                            c.get("description", "").replace("fmi2", "fmi3")})
    de = src.find("DefaultExperiment")
    if de is not None:
        root.append(copy.deepcopy(de))
    mv = ET.SubElement(root, "ModelVariables")
    ET.SubElement(mv, "Float64", {"name": TIME_NAME, "valueReference": str(time_vr(tw)),
                                  "description": "simulation time", "causality": "independent",
                                  "variability": "continuous"})
    svs = src.find("ModelVariables").findall("ScalarVariable")
    vr_of_index = {}
    for k, sv in enumerate(svs, start=1):
        vr_of_index[str(k)] = sv.get("valueReference")
        t = sv[0]
        a = {n: sv.get(n) for n in _VAR_ATTRS if sv.get(n) is not None}
        a.update({n: t.get(n) for n in _TYPE_ATTRS if t.get(n) is not None})
        if t.get("derivative") is not None:     # FMI 2.0: an index, FMI 3.0: a value reference
            a["derivative"] = vr_of_index.get(t.get("derivative")) or \
                svs[int(t.get("derivative")) - 1].get("valueReference")
        el = ET.SubElement(mv, FMI3_TYPE[t.tag], a)
        if t.get("start") is not None:
            if t.tag == "String":                # FMI 3.0: <String><Start value=".."/></String>
                ET.SubElement(el, "Start", {"value": t.get("start")})
            else:
                el.set("start", t.get("start"))
    ms = ET.SubElement(root, "ModelStructure")
    ms2 = src.find("ModelStructure")
    for group, tag in (("Outputs", "Output"), ("Derivatives", "ContinuousStateDerivative"),
                       ("InitialUnknowns", "InitialUnknown")):
        g = ms2.find(group)
        for u in (g if g is not None else []):
            a = {"valueReference": vr_of_index[u.get("index")]}
            if u.get("dependencies") is not None:
                a["dependencies"] = " ".join(vr_of_index[i] for i in u.get("dependencies").split())
            if u.get("dependenciesKind") is not None:
                a["dependenciesKind"] = u.get("dependenciesKind")
            ET.SubElement(ms, tag, a)
    va = src.find("VendorAnnotations")     # FMI 3.0: <Annotations><Annotation type="tool">
    if va is not None and len(va):
        anns = ET.SubElement(root, "Annotations")
        for tool in va.findall("Tool"):
            ann = ET.SubElement(anns, "Annotation", {"type": tool.get("name")})
            ann.extend(copy.deepcopy(list(tool)))
    ET.indent(root, "  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


# ---------------------------------------------------------------------------------- C header

def c_name(name: str) -> str:
    return re.sub(r"\W", "_", name)


def _c_double(x: float) -> str:
    if math.isnan(x):
        return "NAN"
    if math.isinf(x):
        return "HUGE_VAL" if x > 0 else "(-HUGE_VAL)"
    r = repr(float(x))
    return r if any(c in r for c in ".en") else r + ".0"


def _c_string(s: str) -> str:
    out = []
    for ch in s:
        if ch in '\\"':
            out.append("\\" + ch)
        elif 32 <= ord(ch) < 127:
            out.append(ch)
        else:
            out.extend(f"\\{b:03o}" for b in ch.encode())
    return '"' + "".join(out) + '"'


def c_header(spec, tw: Twin, guid: str) -> str:
    vs = tw.variables
    guard = c_name(Path(spec.header).name).upper()
    names = [c_name(v.name) for v in vs]
    if len(set(names)) != len(names):
        raise ValueError(f"{spec.name}: variable names collide as C identifiers")
    n = {k: len(tw.of_type(k)) for k in TYPES}
    lines = [
        f"/* {Path(spec.header).name} -- GENERATED by fmu_src/native/generate.py from the",
        f" * pythonfmu twin {spec.twin}; do not edit. */",
        f"#ifndef {guard}",
        f"#define {guard}",
        "",
        "#include <math.h>",
        '#include "fmi2_slave.h"',
        "",
        f"#define FMI2_MODEL_IDENTIFIER {_c_string(spec.name)}",
        f"#define FMI2_GUID {_c_string(guid)}",
        f"#define FMI2_NVARS {len(vs)}",
        f"#define FMI2_NREAL {n['Real']}",
        f"#define FMI2_NINTEGER {n['Integer']}",
        f"#define FMI2_NBOOLEAN {n['Boolean']}",
        f"#define FMI2_NSTRING {n['String']}",
        "",
        "/* value references (as the twin's) */",
    ]
    lines += [f"#define VR_{c} {v.vr}" for c, v in zip(names, vs)]
    lines += ["", "/* index among the values of the variable's type: s->r[IR_x], s->i[II_n], "
              "s->b[IB_f], fmi2_string(s, IS_name) */"]
    lines += [f"#define {TYPE_PREFIX[v.type]}{c} {v.index}" for c, v in zip(names, vs)]
    lines += ["", "#ifndef FMI2_NO_TABLES  /* define it in every other .c file of the model */",
              "static const Fmi2Var FMI2_VARS[FMI2_NVARS] = {",
              "    /* name, vr, type, causality, variability, index, real_start, int_start, "
              "string_start */"]
    for v in vs:
        rs = _c_double(v.start) if v.type == "Real" else "0.0"
        ist = str(int(v.start)) if v.type in ("Integer", "Boolean") else "0"
        ss = _c_string(v.start) if v.type == "String" else "NULL"
        lines.append(f"    {{{_c_string(v.name)}, {v.vr}, FMI2_{v.type.upper()}, "
                     f"{CAUSALITY[v.causality]}, {VARIABILITY[v.variability]}, {v.index}, {rs}, "
                     f"{ist}, {ss}}},")
    lines.append("};")
    pos = {v.name: k for k, v in enumerate(vs)}
    for kind in TYPES:
        items = [str(pos[v.name]) for v in tw.of_type(kind)] or ["0"]
        lines.append(f"static const unsigned short FMI2_{kind.upper()}_VAR[{len(items)}] = "
                     f"{{{', '.join(items)}}};")
    lines += [
        "",
        "/* the generated part of the model's Fmi2Model initializer */",
        "#define FMI2_GENERATED_FIELDS \\",
        f"    .model_identifier = FMI2_MODEL_IDENTIFIER, .guid = FMI2_GUID, .vars = FMI2_VARS, \\",
        f"    .n_vars = FMI2_NVARS, .n_real = FMI2_NREAL, .n_integer = FMI2_NINTEGER, \\",
        f"    .n_boolean = FMI2_NBOOLEAN, .n_string = FMI2_NSTRING, .real_var = FMI2_REAL_VAR, \\",
        f"    .integer_var = FMI2_INTEGER_VAR, .boolean_var = FMI2_BOOLEAN_VAR, \\",
        f"    .string_var = FMI2_STRING_VAR, \\",
        f"    .can_interpolate_inputs = {int(bool(spec.can_interpolate_inputs))}, "
        f".max_output_derivative_order = {int(spec.max_output_derivative_order)}",
        "#endif",
        "",
        "#endif",
        "",
    ]
    return "\n".join(lines)


def write(spec, outdir, guid: str = "{00000000-0000-0000-0000-000000000000}",
          tw: Twin | None = None) -> Twin:
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    tw = tw or twin(spec)
    (outdir / Path(spec.header).name).write_text(c_header(spec, tw, guid))
    (outdir / "modelDescription.xml").write_text(model_description(spec, tw, guid))
    return tw


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) == 2 and argv[0] == "--dump-twin":
        _dump_twin(argv[1])
        return 0
    if len(argv) != 2:
        print("usage: python fmu_src/native/generate.py NAME OUTDIR", file=sys.stderr)
        return 2
    sys.path.insert(0, str(ROOT))
    from pppauv_cosim.fmus.native_build import spec_of
    write(spec_of(argv[0]), Path(argv[1]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
