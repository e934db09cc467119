"""Variable table of the native plant and the generator of its modelDescription.xml and C header.

The NativeAuvPlant FMU must be a drop-in replacement of the pythonfmu ``AuvPlant``
(fmu_src/models/pppauv_auv_plant.py, FMU-CONTRACT §1): the same variables with the same names,
value references, causality, variability, units, start values, min/max and descriptions.  This
module is the single table the native FMU is built from:

* :func:`variables` -- the 81 Real variables, in value-reference order (0..80), vehicle defaults
  taken from ``fmu_src/pppmath/vehicle.py`` (``REMUS100``, ``THETA_MAX_DEFAULT``) exactly as the
  Python plant does;
* :func:`c_header` -- ``auv_plant_vars.h``: the GUID, one ``VR_<name>`` macro per variable, the
  start values, names and causalities that ``auv_plant.c`` includes;
* :func:`model_description` -- ``modelDescription.xml`` (FMI 2.0 co-simulation, UnitDefinitions,
  ModelStructure with Outputs ``dependencies=""`` and InitialUnknowns).

Used by ``orchestrator/native_build.py``; run ``python fmu_src/native/plant/generate.py OUTDIR`` to
write both files by hand (e.g. to compile ``auv_plant.c`` without the build command).
"""
from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

MODEL_IDENTIFIER = "NativeAuvPlant"
DESCRIPTION = ("5-DOF nonlinear AUV (REMUS 100, Prestero 2001) with constant ocean current; SPEC §1 "
               "-- native C implementation (no Python), same variables as AuvPlant")

_ROOT = Path(__file__).resolve().parents[3]
if str(_ROOT) not in sys.path:
    sys.path.insert(0, str(_ROOT))
# the FMU-CONTRACT names, units and descriptions the Python plant declares too
from fmu_src.pppmath.interface import (ETA, NU, TAU, DIST, ETA_UNITS, NU_UNITS,  # noqa: E402
                                       TAU_UNITS, ACC_UNITS, ETA_DESC, NU_DESC)

CAUSALITY_CODE = {"input": 0, "output": 1, "parameter": 2}


@dataclass(frozen=True)
class Var:
    name: str
    causality: str          # input | output | parameter
    start: float | None     # None for outputs (initial = calculated)
    description: str
    unit: str
    vmin: float | None = None
    vmax: float | None = None

    @property
    def variability(self) -> str:
        return "fixed" if self.causality == "parameter" else "continuous"


def _vehicle_defaults():
    """REMUS100 and THETA_MAX_DEFAULT of fmu_src/pppmath/vehicle.py (the single table of defaults)."""
    from fmu_src.pppmath.vehicle import REMUS100, THETA_MAX_DEFAULT
    return REMUS100, THETA_MAX_DEFAULT


def variables() -> list[Var]:
    """The plant's variables in value-reference order (the order of pppauv_auv_plant.AuvPlant)."""
    remus, theta_max = _vehicle_defaults()
    out: list[Var] = []
    for n, u in zip(TAU, TAU_UNITS):
        out.append(Var(n, "input", 0.0, f"generalized body force/moment {n[-1]} (SPEC §1)", u))
    for n, u in zip(DIST, ACC_UNITS):
        out.append(Var(n, "input", 0.0, f"additive disturbance U_d on eta_ddot, channel {n[5:]} "
                       "(SPEC §1, eq. P26); applied as nu_dot += J^-1 dist", u))
    out.append(Var("current_speed", "input", 0.0, "ocean current speed, constant in NED", "m/s"))
    out.append(Var("current_direction", "input", 0.0,
                   "direction the current flows toward, from north", "rad"))
    for n, u, d in zip(ETA, ETA_UNITS, ETA_DESC):
        out.append(Var(n, "output", None, f"{d} (eta)", u))
    for n, u, d in zip(NU, NU_UNITS, NU_DESC):
        out.append(Var(n, "output", None, f"{d} (nu, body frame, over ground)", u))
    for n, u in zip(ETA, NU_UNITS):
        out.append(Var(f"{n}_dot", "output", None, f"d{n}/dt, eta_dot = J(eta) nu", u))
    for n, u, d in zip(ETA, ETA_UNITS, ETA_DESC):
        out.append(Var(f"{n}0", "parameter", 0.0, f"initial {d}", u))
    for n, u, d in zip(NU, NU_UNITS, NU_DESC):
        out.append(Var(f"{n}0", "parameter", 0.0, f"initial {d}", u))
    for name, (val, unit, desc) in remus.items():
        out.append(Var(name, "parameter", float(val),
                       f"{desc} (REMUS 100 default, FMU-CONTRACT §5)", unit))
    for n, u in zip(TAU, TAU_UNITS):
        out.append(Var(f"{n}_max", "parameter", 1.0e9,
                       f"saturation |{n}| <= {n}_max applied by the plant", u, vmin=0.0))
    out.append(Var("max_internal_step", "parameter", 0.01,
                   "largest RK4 sub-step inside doStep", "s", vmin=1e-9))
    out.append(Var("theta_max", "parameter", float(theta_max),
                   "|theta| >= theta_max is an error (J singular at pi/2, SPEC §1)", "rad",
                   vmin=0.0, vmax=1.5))
    return out


def table_text() -> str:
    """A canonical text of the variable table (hashed into the build stamp and the GUID)."""
    return "\n".join(repr((v.name, v.causality, v.start, v.description, v.unit, v.vmin, v.vmax))
                     for v in variables())


def _c_double(x: float) -> str:
    r = repr(float(x))
    return r if any(c in r for c in ".en") else r + ".0"


def _c_string(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def c_header(guid: str) -> str:
    vs = variables()
    lines = [
        "/* auv_plant_vars.h -- GENERATED by fmu_src/native/plant/generate.py; do not edit. */",
        "#ifndef AUV_PLANT_VARS_H",
        "#define AUV_PLANT_VARS_H",
        "",
        f"#define NAP_MODEL_IDENTIFIER {_c_string(MODEL_IDENTIFIER)}",
        f"#define NAP_GUID {_c_string(guid)}",
        f"#define NAP_NREAL {len(vs)}",
        "",
        "/* causality codes */",
        "#define NAP_INPUT 0",
        "#define NAP_OUTPUT 1",
        "#define NAP_PARAMETER 2",
        "",
    ]
    for i, v in enumerate(vs):
        lines.append(f"#define VR_{v.name} {i}")
    lines += ["", "static const double NAP_START[NAP_NREAL] = {"]
    lines += [f"    {_c_double(v.start if v.start is not None else 0.0)},  /* {v.name} */" for v in vs]
    lines += ["};", "", "static const char *const NAP_NAME[NAP_NREAL] = {"]
    lines += [f"    {_c_string(v.name)}," for v in vs]
    lines += ["};", "", "static const unsigned char NAP_CAUSALITY[NAP_NREAL] = {"]
    lines += [f"    {CAUSALITY_CODE[v.causality]},  /* {v.name} */" for v in vs]
    lines += ["};", "", "#endif", ""]
    return "\n".join(lines)


def _xml_num(x: float) -> str:
    return repr(float(x))


def model_description(guid: str, generation_time: str = "") -> str:
    vs = variables()
    units = sorted({v.unit for v in vs})
    a = quoteattr
    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<fmiModelDescription fmiVersion="2.0" modelName={a(MODEL_IDENTIFIER)} guid={a(guid)}'
        f' description={a(DESCRIPTION)} author="pppauv-cosim" license="MIT" version="0.1.0"'
        f' generationTool="pppauv-cosim orchestrator.native_build (gcc)"'
        + (f' generationDateAndTime={a(generation_time)}' if generation_time else "")
        + ' variableNamingConvention="structured" numberOfEventIndicators="0">',
        f'  <CoSimulation modelIdentifier={a(MODEL_IDENTIFIER)} needsExecutionTool="false"'
        ' canHandleVariableCommunicationStepSize="true" canInterpolateInputs="false"'
        ' maxOutputDerivativeOrder="0" canRunAsynchronuously="false"'
        ' canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="false"'
        ' canGetAndSetFMUstate="true" canSerializeFMUstate="true"'
        ' providesDirectionalDerivative="false">',
        '    <SourceFiles>',
        '      <File name="auv_plant.c"/>',
        '    </SourceFiles>',
        '  </CoSimulation>',
        '  <UnitDefinitions>',
    ]
    out += [f'    <Unit name={a(u)}/>' for u in units]
    out += [
        '  </UnitDefinitions>',
        '  <LogCategories>',
        '    <Category name="logStatusWarning" description="Log messages with fmi2Warning status."/>',
        '    <Category name="logStatusDiscard" description="Log messages with fmi2Discard status."/>',
        '    <Category name="logStatusError" description="Log messages with fmi2Error status (always logged)."/>',
        '    <Category name="logStatusFatal" description="Log messages with fmi2Fatal status."/>',
        '    <Category name="logAll" description="Log all messages (life-cycle calls too)."/>',
        '  </LogCategories>',
        '  <DefaultExperiment startTime="0.0" stopTime="100.0" stepSize="0.01"/>',
        '  <ModelVariables>',
    ]
    for i, v in enumerate(vs):
        out.append(f'    <!-- index {i + 1} -->')
        out.append(f'    <ScalarVariable name={a(v.name)} valueReference="{i}"'
                   f' description={a(v.description)} causality="{v.causality}"'
                   f' variability="{v.variability}">')
        attrs = ""
        if v.start is not None:
            attrs += f' start="{_xml_num(v.start)}"'
        attrs += f' unit={a(v.unit)}'
        if v.vmin is not None:
            attrs += f' min="{_xml_num(v.vmin)}"'
        if v.vmax is not None:
            attrs += f' max="{_xml_num(v.vmax)}"'
        out.append(f'      <Real{attrs}/>')
        out.append('    </ScalarVariable>')
    outputs = [i + 1 for i, v in enumerate(vs) if v.causality == "output"]
    out += ['  </ModelVariables>', '  <ModelStructure>', '    <Outputs>']
    out += [f'      <Unknown index="{i}" dependencies=""/>' for i in outputs]
    out += ['    </Outputs>', '    <InitialUnknowns>']
    out += [f'      <Unknown index="{i}"/>' for i in outputs]
    out += ['    </InitialUnknowns>', '  </ModelStructure>', '</fmiModelDescription>', '']
    return "\n".join(out)


def write(outdir: Path, guid: str = "{00000000-0000-0000-0000-000000000000}") -> None:
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    (outdir / "auv_plant_vars.h").write_text(c_header(guid))
    (outdir / "modelDescription.xml").write_text(model_description(guid))


if __name__ == "__main__":
    write(Path(sys.argv[1] if len(sys.argv) > 1 else "."))
