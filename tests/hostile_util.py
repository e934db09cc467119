"""The misbehaving native FMU of tests/fmus/native_hostile.c (built per test folder with the
project's C compiler settings) and a scenario around it: an integrator plant driven by its y."""
from __future__ import annotations

import shutil
import textwrap
import uuid
import zipfile
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
ROOT_DIR = HERE.parent

needs_cc = pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None,
                              reason="needs a C compiler")

PARAMS = ("fork_time", "fork_mode", "spam_bytes", "alloc_mb", "log_bytes", "hang_time")
_BUILT: dict = {}


def hostile_fmu(folder: Path, name: str = "NativeHostile", duplicate: str | None = None) -> Path:
    """The FMU (linux64 only); ``duplicate``: declare a second variable of that name."""
    from pppauv_cosim.fmus import platforms as P

    plat = P.host_platform()
    if plat != "linux64":
        pytest.skip("the hostile fixture is built for linux64 here")
    folder.mkdir(parents=True, exist_ok=True)
    lib = _BUILT.get(name)
    if lib is None or not lib.exists():
        lib = folder / f"{name}.so"
        P.compile_shared([HERE / "fmus" / "native_hostile.c"], lib, plat)
        _BUILT[name] = lib
    var = []
    for i, p in enumerate(PARAMS):
        start = "1e300" if p.endswith("_time") else "0"
        var.append(f'<ScalarVariable name="{p}" valueReference="{i}" causality="parameter" '
                   f'variability="tunable"><Real start="{start}"/></ScalarVariable>')
    for i, p in ((6, "y"), (7, "child_pid")):
        var.append(f'<ScalarVariable name="{p}" valueReference="{i}" causality="output" '
                   f'variability="continuous" initial="exact"><Real start="0"/></ScalarVariable>')
    if duplicate:
        var.append(f'<ScalarVariable name="{duplicate}" valueReference="3" causality="output" '
                   f'variability="continuous" initial="exact"><Real start="0"/></ScalarVariable>')
    n = len(PARAMS)
    unknowns = "".join(f'<Unknown index="{n + k}" dependencies=""/>' for k in (1, 2))
    if duplicate:
        unknowns += f'<Unknown index="{n + 3}" dependencies=""/>'
    md = textwrap.dedent(f"""\
        <?xml version="1.0" encoding="UTF-8"?>
        <fmiModelDescription fmiVersion="2.0" modelName="{name}" guid="{{{uuid.uuid4()}}}"
            variableNamingConvention="flat" numberOfEventIndicators="0">
          <CoSimulation modelIdentifier="{name}" canHandleVariableCommunicationStepSize="true"/>
          <ModelVariables>
            {''.join(var)}
          </ModelVariables>
          <ModelStructure><Outputs>{unknowns}</Outputs></ModelStructure>
        </fmiModelDescription>
        """)
    fmu = folder / f"{name}{'-dup' if duplicate else ''}.fmu"
    with zipfile.ZipFile(fmu, "w") as zf:
        zf.writestr("modelDescription.xml", md)
        zf.write(lib, f"binaries/linux64/{name}.so")
    return fmu


def hostile_toml(fmu: Path, integ: Path, runs: Path, params: dict, sim: str = "",
                 stop: float = 1.0, step: float = 0.1) -> str:
    par = ", ".join(f"{k} = {v!r}" for k, v in params.items())
    return textwrap.dedent(f"""
        [simulation]
        stop = {stop}
        step = {step}
        {sim}
        [fmus]
        bad = "{fmu}"
        integ = "{integ}"
        [instances.plant]
        fmu = "integ"
        [instances.bad]
        fmu = "bad"
        parameters = {{ {par} }}
        [[connections]]
        from = "bad.y"
        to = "plant.u"
        [outputs]
        directory = "{runs}"
        """)
