"""Setup: reading FMU files -- what an FMU declares (:class:`Variable`, :class:`FmuInfo`), its
archive checked (setup.archives) and its modelDescription parsed with fmpy, the platform binary
checked for this machine (ELF/Mach-O/PE architecture), and the ``builtin:`` FMUs located or built
(fmus.build). FMI 2.0 and FMI 3.0 Co-Simulation FMUs are read; an FMI 3.0 variable's type is named
as the FMI 2.0 type the master handles it as (Float64 -> Real, Int32 -> Integer; Boolean, String
as they are); the other FMI 3.0 types keep their names (an enumeration: ``Enumeration (Int64)``),
which :mod:`.system` refuses to connect or set. :mod:`.system` builds the checked system
structure from these.

May import: errors, limits, setup.archives, setup.scenario (types), fmus (lazily); fmpy.
"""
from __future__ import annotations

import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pppauv_cosim.fmu_src.pppmath.units import BASE_SYMBOLS

from .. import limits
from . import archives
from .archives import sha256_file  # noqa: F401 (re-exported)
from ..errors import ScenarioError, did_you_mean
from .scenario import Scenario


@dataclass
class Variable:
    name: str
    vr: int
    type: str              # Real | Integer | Boolean | String | Enumeration
    causality: str
    variability: str
    initial: str | None
    unit: str | None
    start: Any
    min: float | None
    max: float | None
    description: str | None = None
    items: dict | None = None   # Enumeration: item name -> value


@dataclass
class FmuInfo:
    key: str               # name in [fmus]
    spec: str              # as written ("builtin:AuvPlant" or a path)
    path: Path
    builtin: str | None
    sha256: str
    model_name: str
    model_identifier: str
    guid: str
    fmi_version: str
    generation_tool: str | None
    variables: dict        # name -> Variable (modelDescription order)
    no_feedthrough: set    # output names declared with dependencies="" (not of a sampled block)
    model_description: Any = field(repr=False, default=None)
    validation_warning: str | None = None
    #: String parameter -> its allowed values (the pppauv-cosim VendorAnnotation's Choice table)
    choices: dict = field(default_factory=dict)
    #: the block's outputs after doStep(t, h) are computed from its inputs at t (annotation)
    sampled: bool = False
    #: unit name -> (SI base-unit exponents kg m s A K mol cd rad, factor, offset) of the
    #: modelDescription's UnitDefinitions (units without a BaseUnit are left out)
    base_units: dict = field(default_factory=dict)

    def outputs(self):
        return [v for v in self.variables.values() if v.causality == "output"]

    def inputs(self):
        return [v for v in self.variables.values() if v.causality == "input"]





#: the VendorAnnotations tool entry of the built-in FMUs (fmu_src/models/pppauv_fmu_base.py)
ANNOTATION_TOOL = "pppauv-cosim"


def _annotation(xml: bytes) -> tuple[dict, bool]:
    """(choices, sampled) of the pppauv-cosim VendorAnnotation ({} and False without one); in an
    FMI 3.0 modelDescription the ``<Annotations><Annotation type="pppauv-cosim">``."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.fromstring(xml)
    except ET.ParseError:
        return {}, False
    tools = [(t.get("name"), t) for t in root.findall("VendorAnnotations/Tool")]
    tools += [(a.get("type"), a) for a in root.findall("Annotations/Annotation")]
    for tool_name, tool in tools:
        if tool_name != ANNOTATION_TOOL:
            continue
        block = tool.find("Block")
        if block is None:
            break
        choices = {c.get("variable"): tuple(c.get("values", "").split())
                   for c in block.findall("Choice") if c.get("variable")}
        return choices, block.get("sampled") == "true"
    return {}, False


def _fmpy_platform(fmi_version: str = "2.0"):
    """(binaries folder, library suffix) of this machine: ``linux64`` (FMI 2.0) or
    ``x86_64-linux`` (FMI 3.0)."""
    import fmpy

    plat = fmpy.platform_tuple if fmi_version.startswith("3") else fmpy.platform
    return plat, fmpy.sharedLibraryExtension


#: FMI 3.0 variable type -> the FMI 2.0 type the master handles it as (an FMI 3.0 enumeration is
#: an Int64: not an FMI 2.0 Integer)
FMI3_TYPES = {"Float64": "Real", "Int32": "Integer", "Enumeration": "Enumeration (Int64)"}


def _parse_start(v, type_: str):
    s = v.start
    if s is None:
        return None
    try:
        if type_ == "Real":
            return float(s)
        if type_ in ("Integer", "Enumeration"):
            return int(s)
        if type_ == "Boolean":
            return s in ("true", "1", True, 1)
        return s
    except (TypeError, ValueError):
        return None


def _num(x):
    try:
        return None if x is None else float(x)
    except (TypeError, ValueError):
        return None


#: parsed modelDescriptions by (file, size, mtime): a campaign's forked run processes share the
#: parse of their warm parent (fmpy's parse with validation is most of a setup)
_MD_CACHE: dict = {}


def read_fmu(key: str, spec: str, path: Path, builtin: str | None, err) -> FmuInfo:
    """Check an FMU file and read its modelDescription. ``err(message, hint)`` makes the error."""
    from fmpy import read_model_description

    shown = spec if builtin else f"'{spec}'"
    if len(shown) > 200:
        shown = shown[:100] + "..." + shown[-60:]
    try:
        exists = path.exists()
        is_file = path.is_file()
        is_zip = is_file and zipfile.is_zipfile(path)
    except (OSError, ValueError) as exc:   # name too long, permission, NUL, loops ...
        raise err(f"cannot open {shown}: {getattr(exc, 'strerror', None) or exc}",
                  "check the path (relative to the scenario file)") from None
    if not exists and path.is_symlink():
        raise err(f"{shown} is a symbolic link to nothing (or a loop of links)",
                  "point it at an FMU file")
    if not exists:
        raise err(f"file {shown} not found (looked at {path})",
                  "check the path (relative to the scenario file) or use \"builtin:NAME\"")
    if not is_file:
        raise err(f"{shown} is a directory, not an FMU file" if path.is_dir() else
                  f"{shown} is not a regular file", "give the path of a .fmu file")
    if not is_zip:
        raise err(f"{shown} is not an FMU (not a zip archive)",
                  "give a .fmu file exported by an FMI 2.0 or FMI 3.0 tool")
    try:
        with zipfile.ZipFile(path) as zf:
            try:
                archives.check_zip(zf)
            except archives.UnsafeArchive as exc:
                raise err(f"{shown}: {exc}", "refusing to extract it; re-export the FMU with a "
                          "plain zip tool") from None
            names = set(zf.namelist())
            if "modelDescription.xml" not in names:
                raise err(f"{shown} has no modelDescription.xml at the top level of the archive",
                          "it is a zip but not an FMU; re-export it")
            md_size = zf.getinfo("modelDescription.xml").file_size
            if limits.exceeded("MAX_MODEL_DESCRIPTION_BYTES", md_size):
                raise err(f"{shown}: modelDescription.xml is {md_size} bytes "
                          f"({limits.describe('MAX_MODEL_DESCRIPTION_BYTES')})",
                          "check the FMU, or raise the limit if it is really that big")
            xml = zf.read("modelDescription.xml")
            heads, sizes = {}, {}
            for n in names:     # the first bytes of every binary (checked below)
                if n.startswith("binaries/") and not n.endswith("/"):
                    sizes[n] = zf.getinfo(n).file_size
                    with zf.open(n) as fh:
                        heads[n] = fh.read(4096)
    except ScenarioError:
        raise
    except Exception as exc:  # BadZipFile, zlib.error, CRC errors, truncated archives ...
        raise err(f"{shown} is a corrupt zip archive ({type(exc).__name__}: "
                  f"{' '.join(str(exc).split())[:200]})", "re-export or re-copy the FMU")
    if not xml.strip():
        raise err(f"{shown} has an empty modelDescription.xml", "re-export the FMU")
    import re

    m = re.search(rb'fmiVersion\s*=\s*["\']([^"\']*)["\']', xml[:4096])
    if m and not m.group(1).decode("ascii", "replace").startswith(("2.", "3.")):
        ver = m.group(1).decode("ascii", "replace")[:20]
        raise err(f"{shown} is an FMI {ver} FMU; pppauv-cosim runs FMI 2.0 and FMI 3.0",
                  "export it as FMI 2.0 or FMI 3.0 Co-Simulation")
    warn = None
    try:
        st = path.stat()
        ckey = (str(path.resolve()), st.st_size, st.st_mtime_ns)
    except OSError:
        ckey = None
    if ckey is not None and ckey in _MD_CACHE:
        md, warn = _MD_CACHE[ckey]
    else:
        try:
            md = read_model_description(str(path), validate=True)
        except Exception as exc:  # fmpy ValidationError, XML errors, ...
            first = " ".join(str(exc).split())
            try:
                md = read_model_description(str(path), validate=False)
                warn = first
            except Exception as exc2:
                raise err(f"{shown}: cannot read modelDescription.xml: "
                          f"{' '.join(str(exc2).split())[:300]}",
                          "the XML is broken; re-export the FMU")
        if ckey is not None:
            if len(_MD_CACHE) >= 64:
                _MD_CACHE.clear()
            _MD_CACHE[ckey] = (md, warn)
    if md.fmiVersion not in ("2.0", "3.0"):
        raise err(f"{shown} is an FMI {md.fmiVersion} FMU; pppauv-cosim runs FMI 2.0 and FMI 3.0",
                  "export it as FMI 2.0 or FMI 3.0 Co-Simulation")
    if md.coSimulation is None:
        raise err(f"{shown} has no CoSimulation interface (Model Exchange only)",
                  f"export it as FMI {md.fmiVersion} Co-Simulation")
    mid = md.coSimulation.modelIdentifier
    plat, ext = _fmpy_platform(md.fmiVersion)
    binary = f"binaries/{plat}/{mid}{ext}"
    if binary not in names:
        have = sorted({n.split("/")[1] for n in names
                       if n.startswith("binaries/") and n.count("/") >= 2 and n.split("/")[1]})
        srcs = any(n.startswith("sources/") for n in names)
        have_txt = ", ".join(have) if have else "none"
        raise err(f"{shown} has no binary for this platform ({binary} missing; platforms in it: "
                  f"{have_txt})",
                  "compile it for " + plat + (" (it ships sources: fmpy compile)" if srcs else
                                              " or use an FMU built for this platform"))
    problem = _binary_problem(heads.get(binary, b""), _fmpy_platform()[0], size=sizes.get(binary))
    if problem:
        raise err(f"{shown}: {binary} is not a shared library for {plat} ({problem})",
                  "re-export the FMU for this platform")
    variables = {}
    for v in md.modelVariables:
        if v.name in variables:
            raise err(f"{shown}: modelDescription.xml declares the variable '{v.name[:200]}' "
                      f"twice (value references {variables[v.name].vr} and "
                      f"{v.valueReference})", "variable names must be unique (FMI 2.0); fix or "
                      "re-export the FMU")
        t = FMI3_TYPES.get(v.type, v.type) if md.fmiVersion == "3.0" else v.type
        dt = v.declaredType
        unit = getattr(v, "unit", None) or (getattr(dt, "unit", None) if dt is not None else None)
        vmin = _num(v.min if v.min is not None else (getattr(dt, "min", None) if dt else None))
        vmax = _num(v.max if v.max is not None else (getattr(dt, "max", None) if dt else None))
        items = None
        if t == "Enumeration" and dt is not None:
            items = {it.name: int(it.value) for it in getattr(dt, "items", [])}
        variables[v.name] = Variable(name=v.name, vr=int(v.valueReference), type=t,
                                     causality=v.causality or "local",
                                     variability=v.variability or "continuous",
                                     initial=v.initial, unit=unit, start=_parse_start(v, t),
                                     min=vmin, max=vmax, description=v.description, items=items)
    choices, sampled = _annotation(xml)
    no_ft = set()
    for o in md.outputs or []:
        # a sampled block's outputs do not change without a doStep either, but after doStep(t, h)
        # they are the values computed from the inputs at t: the master passes them on in the
        # same macro step (the controller -> plant link of a Gauss-Seidel step)
        if o.dependencies is not None and len(o.dependencies) == 0 and not sampled:
            no_ft.add(o.variable.name)
    base_units = {}
    for u in md.unitDefinitions or []:
        b = u.baseUnit
        if u.name and b is not None:
            base_units[u.name] = (tuple(int(getattr(b, k)) for k in BASE_SYMBOLS),
                                  float(b.factor), float(b.offset))
    info = FmuInfo(key=key, spec=spec, path=path, builtin=builtin, sha256=sha256_file(path),
                   model_name=md.modelName, model_identifier=mid, guid=md.guid,
                   fmi_version=md.fmiVersion, generation_tool=md.generationTool,
                   variables=variables, no_feedthrough=no_ft, model_description=md,
                   validation_warning=warn, choices=choices, sampled=sampled,
                   base_units=base_units)
    return info


#: CPU names of platform.machine() -> (ELF e_machine, Mach-O cputype, PE Machine)
_ARCH = {
    "x86_64": (62, 0x01000007, 0x8664), "amd64": (62, 0x01000007, 0x8664),
    "aarch64": (183, 0x0100000C, 0xAA64), "arm64": (183, 0x0100000C, 0xAA64),
    "i386": (3, 7, 0x14C), "i686": (3, 7, 0x14C), "x86": (3, 7, 0x14C),
    "armv7l": (40, 12, 0x1C4), "ppc64le": (21, None, None), "riscv64": (243, None, None),
    "s390x": (22, None, None),
}
_ELF_NAMES = {3: "x86 (i386)", 40: "ARM (32-bit)", 62: "x86-64", 183: "AArch64 (ARM64)",
              21: "PowerPC64", 22: "IBM S/390", 243: "RISC-V", 8: "MIPS", 20: "PowerPC"}
_MACHO_NAMES = {7: "i386", 0x01000007: "x86-64", 12: "ARM", 0x0100000C: "ARM64",
                18: "PowerPC", 0x01000012: "PowerPC64"}
_PE_NAMES = {0x14C: "x86 (i386)", 0x8664: "x86-64", 0xAA64: "ARM64", 0x1C4: "ARM (Thumb-2)",
             0x200: "Itanium"}


def _machine() -> str:
    import platform

    return platform.machine().lower()


def _binary_problem(head: bytes, plat: str, machine: str | None = None,
                    size: int | None = None) -> str | None:
    """Why ``head`` (the first bytes of the FMU's binary) cannot be this platform's shared
    library, or None. Cheap magic-number and architecture checks (ELF ``e_machine``, Mach-O
    ``cputype``, PE ``Machine``), no loading. ``machine``: ``platform.machine()`` (default: this
    one); an unknown machine skips the architecture check. ``size``: the binary's size (an ELF
    file whose program or section header table lies past its end is truncated)."""
    import struct

    want = _ARCH.get((machine or _machine()).lower())
    if plat.startswith("linux"):
        if head[:4] != b"\x7fELF":
            return "not an ELF file"
        bits = {1: 32, 2: 64}.get(head[4] if len(head) > 4 else 0)
        want_bits = 64 if plat.endswith("64") else 32
        if bits != want_bits:
            return f"an ELF file for {bits or '?'}-bit, this is {want_bits}-bit"
        order = "<" if len(head) > 5 and head[5] == 1 else ">"
        if len(head) >= 18 and struct.unpack(order + "H", head[16:18])[0] != 3:   # ET_DYN
            return "an ELF file that is not a shared object"
        if want and want[0] and len(head) >= 20:
            em = struct.unpack(order + "H", head[18:20])[0]
            if em != want[0]:
                return (f"an ELF shared object for {_ELF_NAMES.get(em, f'e_machine {em}')}, "
                        f"this machine is {_ELF_NAMES.get(want[0], machine or _machine())}")
        return _elf_truncated(head, bits, order, size)
    if plat.startswith("darwin"):
        magics = {b"\xcf\xfa\xed\xfe": "<", b"\xce\xfa\xed\xfe": "<",
                  b"\xfe\xed\xfa\xcf": ">", b"\xfe\xed\xfa\xce": ">"}
        if head[:4] == b"\xca\xfe\xba\xbe":           # universal binary: any slice will do
            n = struct.unpack(">I", head[4:8])[0] if len(head) >= 8 else 0
            cpus = [struct.unpack(">i", head[8 + 20 * k: 12 + 20 * k])[0]
                    for k in range(min(n, 16)) if len(head) >= 12 + 20 * k]
            if want and want[1] and cpus and want[1] not in cpus:
                return ("a universal Mach-O file without a slice for this machine (has "
                        + ", ".join(_MACHO_NAMES.get(c, str(c)) for c in cpus) + ")")
            return None
        if head[:4] not in magics:
            return "not a Mach-O file"
        cpu = struct.unpack(magics[head[:4]] + "i", head[4:8])[0] if len(head) >= 8 else None
        if want and want[1] and cpu is not None and cpu != want[1]:
            return (f"a Mach-O file for {_MACHO_NAMES.get(cpu, f'cputype {cpu}')}, this machine "
                    f"is {_MACHO_NAMES.get(want[1], machine or _machine())}")
        return None
    if plat.startswith("win"):
        if head[:2] != b"MZ":
            return "not a Windows DLL"
        if len(head) >= 64:
            off = struct.unpack("<I", head[60:64])[0]
            if off + 6 <= len(head) and head[off:off + 4] == b"PE\0\0":
                mach = struct.unpack("<H", head[off + 4:off + 6])[0]
                if want and want[2] and mach != want[2]:
                    return (f"a Windows DLL for {_PE_NAMES.get(mach, f'Machine {mach:#x}')}, "
                            f"this machine is {_PE_NAMES.get(want[2], machine or _machine())}")
        return None
    return None


def _elf_truncated(head: bytes, bits, order: str, size) -> str | None:
    """The ELF header's program and section header tables must end within the file."""
    import struct

    if size is None:
        return None
    if bits == 64 and len(head) >= 64:
        phoff, shoff = struct.unpack(order + "QQ", head[32:48])
        phent, phnum, shent, shnum = struct.unpack(order + "HHHH", head[54:62])
    elif bits == 32 and len(head) >= 52:
        phoff, shoff = struct.unpack(order + "II", head[28:36])
        phent, phnum, shent, shnum = struct.unpack(order + "HHHH", head[42:50])
    else:
        return f"a truncated ELF file ({size} bytes)"
    end = max(phoff + phent * phnum if phnum else 0, shoff + shent * shnum if shnum else 0)
    if end > size:
        return (f"a truncated ELF file: its headers reach byte {end}, the file has {size} "
                "bytes")
    return None


def _builtin_paths(names: list, scenario: Scenario, log) -> dict:
    try:
        from ..fmus import build as buildmod
    except Exception as exc:
        raise scenario.error("fmus", f"built-in FMUs unavailable: cannot import pppauv_cosim.fmus.build "
                             f"({type(exc).__name__}: {exc})",
                             "give FMU paths instead of builtin: names") from None
    known = list(getattr(buildmod, "BUILTIN_FMUS", None) or [])
    known += list(getattr(buildmod, "NATIVE_FMUS", ()))
    if known:
        for key, n in names:
            if n not in known:
                raise scenario.error(f"fmus.{key}", f"'builtin:{n}' is not a built-in FMU",
                                     did_you_mean(n, known) or
                                     ("built-ins: " + ", ".join(known)))
    ensure = getattr(buildmod, "ensure_built", None)
    if ensure is None:
        raise scenario.error(f"fmus.{names[0][0]}", "built-in FMUs are not available yet "
                             "(pppauv_cosim.fmus.build.ensure_built is missing)",
                             "give FMU paths instead of builtin: names")
    wanted = sorted({n for _, n in names})
    try:
        paths = ensure(names=wanted, force=False, log=log)
    except ScenarioError:
        raise
    except Exception as exc:
        raise scenario.error(f"fmus.{names[0][0]}", f"building the built-in FMUs failed: "
                             f"{type(exc).__name__}: {' '.join(str(exc).split())[:300]}",
                             "run `pppauv-cosim build --force` to see the full output") from None
    out = {}
    for key, n in names:
        p = paths.get(n) if isinstance(paths, dict) else None
        if p is None:
            raise scenario.error(f"fmus.{key}", f"pppauv_cosim.fmus.build did not provide 'builtin:{n}'",
                                 "run `pppauv-cosim build`")
        out[key] = Path(p)
    return out
