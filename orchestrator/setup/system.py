"""Setup phase: a checked system structure from a :class:`~pppauv_cosim.setup.scenario.Scenario` and the
FMUs' modelDescriptions (read with ``fmpy.read_model_description``), before any FMU is
instantiated -- like OSP libcosim's system structure or fmpy's model description checks.

``build_system(scenario) -> System`` raises :class:`~pppauv_cosim.errors.ScenarioError` (one line:
file, key, fix) on the first problem and collects warnings in ``System.warnings``.

Domain feasibility checks plug in with :func:`add_feasibility_check`; a module
``orchestrator/feasibility.py``, if present, is imported before the checks run so it can register
its checks at import time.
"""
from __future__ import annotations

import fnmatch
import hashlib
import importlib
import importlib.util
import math
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from .. import limits
from . import archives
from ..errors import ScenarioError, did_you_mean
from .scenario import (Scenario, SimulationSpec, VehicleSpec, builtin_name, load_scenario,
                       resolve_fmu_path)

# ----------------------------------------------------------------------------------------------
# structure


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
    no_feedthrough: set    # output names declared with dependencies=""
    model_description: Any = field(repr=False, default=None)
    validation_warning: str | None = None

    def outputs(self):
        return [v for v in self.variables.values() if v.causality == "output"]

    def inputs(self):
        return [v for v in self.variables.values() if v.causality == "input"]


@dataclass
class Setting:
    var: Variable
    value: Any             # typed for the FMI setter (float/int/bool/str)
    key: str               # scenario key it came from


@dataclass
class Instance:
    name: str
    fmu: FmuInfo
    rate: int
    parameters: list       # Setting
    starts: list           # Setting (start values of inputs)
    key: str

    @property
    def model_name(self) -> str:
        return self.fmu.model_name

    def value(self, name: str):
        """The value a parameter/input starts with: the scenario's setting, else the
        modelDescription start value (None if neither)."""
        for s in self.parameters:
            if s.var.name == name:
                return s.value
        for s in self.starts:
            if s.var.name == name:
                return s.value
        v = self.fmu.variables.get(name)
        return None if v is None else v.start

    def setting_key(self, name: str) -> str | None:
        for s in self.parameters + self.starts:
            if s.var.name == name:
                return s.key
        return None

    def variable(self, name: str) -> Variable | None:
        return self.fmu.variables.get(name)


@dataclass
class Connection:
    src: str
    src_var: Variable
    dst: str
    dst_var: Variable
    gain: float = 1.0
    offset: float = 0.0
    key: str = ""
    feedthrough: bool = True   # the source output may depend directly on the source's inputs
    delayed: bool = False      # a feedthrough link cut to break a loop (read at the step start)

    @property
    def snapshot(self) -> bool:
        """Gauss-Seidel reads this link from the snapshot at the start of the macro step (the
        source's outputs at t): links from outputs without direct feedthrough, and cut links."""
        return self.delayed or not self.feedthrough

    @property
    def src_ref(self) -> str:
        return f"{self.src}.{self.src_var.name}"

    @property
    def dst_ref(self) -> str:
        return f"{self.dst}.{self.dst_var.name}"


@dataclass
class Signal:
    instance: str
    var: Variable

    @property
    def name(self) -> str:
        return f"{self.instance}.{self.var.name}"


@dataclass
class System:
    scenario: Scenario
    simulation: SimulationSpec
    fmus: dict                  # key -> FmuInfo (only the used ones)
    instances: dict             # name -> Instance (declaration order)
    connections: list           # Connection
    order: list                 # instance names, execution order
    vehicles: list              # VehicleSpec
    signals: list               # Signal
    warnings: list
    cycle_breaks: list = field(default_factory=list)   # "a.y -> b.u" links cut to break loops
    events: list = field(default_factory=list)         # setup.events.Event, in time order
    #: connections with first-order input derivatives (see derivative_connections)
    derivative_connections: list = field(default_factory=list)

    @property
    def derivative_links(self) -> set:
        """(target instance, input name) of the inputs that get derivatives."""
        return {(c.dst, c.dst_var.name) for c in self.derivative_connections}

    @property
    def file(self) -> str:
        return self.scenario.file

    def error(self, key: str | None, message: str, hint: str | None = None) -> ScenarioError:
        """A ScenarioError naming the scenario file (use in feasibility checks: raise it)."""
        return self.scenario.error(key, message, hint)

    def warn(self, message: str) -> None:
        self.warnings.append(message)

    def instance(self, name: str) -> Instance:
        return self.instances[name]

    def connections_into(self, name: str) -> list:
        return [c for c in self.connections if c.dst == name]

    def connections_from(self, name: str) -> list:
        return [c for c in self.connections if c.src == name]

    def source_of(self, inst: str, var: str) -> Connection | None:
        for c in self.connections:
            if c.dst == inst and c.dst_var.name == var:
                return c
        return None

    def instances_of(self, model_name: str) -> list:
        return [i for i in self.instances.values() if i.model_name == model_name]

    @property
    def signal_names(self) -> list:
        return [s.name for s in self.signals]

    def summary(self) -> dict:
        return {
            "instances": {n: {"fmu": i.fmu.key, "model": i.model_name, "rate": i.rate}
                          for n, i in self.instances.items()},
            "order": list(self.order),
            "cycle_breaks": list(self.cycle_breaks),
            "connections": len(self.connections),
            "signals": len(self.signals),
            "vehicles": [v.as_dict() for v in self.vehicles],
        }


# ----------------------------------------------------------------------------------------------
# feasibility hook

_CHECKS: list = []   # (name, model or None, fn)


def add_feasibility_check(fn: Callable, *, model: str | None = None, name: str | None = None):
    """Register a domain check run at the end of the setup phase.

    * ``model=None``: called as ``fn(system)`` once;
    * ``model="PPController"``: called as ``fn(system, instance)`` for every instance whose
      modelName is ``model``.

    A check raises ``system.error(key, message, hint)`` to stop the run at setup (exit 2) and
    may call ``system.warn(message)``. ``instance.value(name)`` gives effective parameter values
    and ``instance.setting_key(name)`` the scenario key to name in the message.
    Registering the same function twice is a no-op. Returns ``fn`` (usable as a decorator).
    """
    label = name or getattr(fn, "__qualname__", repr(fn))
    for _, m, f in _CHECKS:
        if f is fn and m == model:
            return fn
    _CHECKS.append((label, model, fn))
    return fn


def remove_feasibility_check(fn: Callable) -> None:
    _CHECKS[:] = [c for c in _CHECKS if c[2] is not fn]


def _load_plugins():
    mod = "pppauv_cosim.setup.feasibility"
    try:
        if importlib.util.find_spec(mod) is None:
            return
    except (ImportError, ValueError):
        return
    try:
        importlib.import_module(mod)
    except Exception as exc:  # a broken plugin must not give a traceback
        raise ScenarioError(f"cannot import {mod}: {type(exc).__name__}: {exc}",
                            file="orchestrator/feasibility.py") from None


def _run_feasibility(system: System):
    _load_plugins()
    for label, model, fn in list(_CHECKS):
        try:
            if model is None:
                fn(system)
            else:
                for inst in system.instances.values():
                    if inst.model_name == model:
                        fn(system, inst)
        except ScenarioError:
            raise
        except Exception as exc:
            raise system.error(None, f"feasibility check {label} failed with "
                               f"{type(exc).__name__}: {exc}",
                               "this is a bug in the check; please report it") from None


# ----------------------------------------------------------------------------------------------
# FMU files


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _fmpy_platform():
    import fmpy

    return fmpy.platform, fmpy.sharedLibraryExtension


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
                  "give a .fmu file exported by an FMI 2.0 tool")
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
            heads = {}
            for n in names:     # the first bytes of every binary (checked below)
                if n.startswith("binaries/") and not n.endswith("/"):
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
    if m and not m.group(1).decode("ascii", "replace").startswith("2."):
        ver = m.group(1).decode("ascii", "replace")[:20]
        raise err(f"{shown} is an FMI {ver} FMU; pppauv-cosim runs FMI 2.0",
                  "export it as FMI 2.0 Co-Simulation")
    warn = None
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
    if md.fmiVersion != "2.0":
        raise err(f"{shown} is an FMI {md.fmiVersion} FMU; pppauv-cosim runs FMI 2.0",
                  "export it as FMI 2.0 Co-Simulation")
    if md.coSimulation is None:
        raise err(f"{shown} has no CoSimulation interface (Model Exchange only)",
                  "export it as FMI 2.0 Co-Simulation")
    mid = md.coSimulation.modelIdentifier
    plat, ext = _fmpy_platform()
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
    problem = _binary_problem(heads.get(binary, b""), plat)
    if problem:
        raise err(f"{shown}: {binary} is not a shared library for {plat} ({problem})",
                  "re-export the FMU for this platform")
    variables = {}
    for v in md.modelVariables:
        t = v.type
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
    no_ft = set()
    for o in md.outputs or []:
        if o.dependencies is not None and len(o.dependencies) == 0:
            no_ft.add(o.variable.name)
    info = FmuInfo(key=key, spec=spec, path=path, builtin=builtin, sha256=sha256_file(path),
                   model_name=md.modelName, model_identifier=mid, guid=md.guid,
                   fmi_version=md.fmiVersion, generation_tool=md.generationTool,
                   variables=variables, no_feedthrough=no_ft, model_description=md,
                   validation_warning=warn)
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


def _binary_problem(head: bytes, plat: str, machine: str | None = None) -> str | None:
    """Why ``head`` (the first bytes of the FMU's binary) cannot be this platform's shared
    library, or None. Cheap magic-number and architecture checks (ELF ``e_machine``, Mach-O
    ``cputype``, PE ``Machine``), no loading. ``machine``: ``platform.machine()`` (default: this
    one); an unknown machine skips the architecture check."""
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
        return None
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


# ----------------------------------------------------------------------------------------------
# values


def _coerce(var: Variable, value, err):
    """Check a scenario value against a variable's type and bounds; return the typed value."""
    t = var.type
    if t == "Real":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise err(f"'{var.name}' is Real; got {type(value).__name__} {value!r}",
                      "give a number")
        value = float(value)
        if not math.isfinite(value):
            raise err(f"'{var.name}' must be finite, got {value}", "give a finite number")
    elif t == "Integer":
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if isinstance(value, bool) or not isinstance(value, int):
            raise err(f"'{var.name}' is Integer; got {type(value).__name__} {value!r}",
                      "give an integer")
        if not -2**31 <= value < 2**31:
            raise err(f"'{var.name}' = {value} does not fit a 32-bit FMI Integer")
    elif t == "Enumeration":
        if isinstance(value, str) and var.items:
            if value not in var.items:
                raise err(f"'{value}' is not an item of '{var.name}'",
                          did_you_mean(value, var.items) or
                          ("items: " + ", ".join(var.items)))
            value = var.items[value]
        if isinstance(value, bool) or not isinstance(value, int):
            raise err(f"'{var.name}' is an Enumeration; got {value!r}",
                      "give an item name or its integer value")
    elif t == "Boolean":
        if not isinstance(value, bool):
            raise err(f"'{var.name}' is Boolean; got {type(value).__name__} {value!r}",
                      "write true or false")
    elif t == "String":
        if not isinstance(value, str):
            raise err(f"'{var.name}' is a String; got {type(value).__name__} {value!r}",
                      "put the value in double quotes")
    else:
        raise err(f"'{var.name}' has unsupported type {t}")
    if t in ("Real", "Integer", "Enumeration"):
        if var.min is not None and value < var.min:
            raise err(f"{value!r} is below the declared min {var.min:g} of '{var.name}'"
                      f"{' [' + var.unit + ']' if var.unit else ''}",
                      f"use a value in [{_fmt(var.min)}, {_fmt(var.max)}]")
        if var.max is not None and value > var.max:
            raise err(f"{value!r} is above the declared max {var.max:g} of '{var.name}'"
                      f"{' [' + var.unit + ']' if var.unit else ''}",
                      f"use a value in [{_fmt(var.min)}, {_fmt(var.max)}]")
    return value


def _fmt(x):
    return "..." if x is None else f"{x:g}"


def _var_dym(name, fmu: FmuInfo, causalities=None):
    cands = [v.name for v in fmu.variables.values()
             if causalities is None or v.causality in causalities]
    # a variable of the wanted causality first, also a looser match ('xo' -> 'x0'), before any
    # variable at all (which could not be used there)
    return (did_you_mean(name, cands) or did_you_mean(name, cands, cutoff=0.5)
            or did_you_mean(name, list(fmu.variables)))


# ----------------------------------------------------------------------------------------------
# build


def build_system(scenario: Scenario, log=None) -> System:
    """Check the scenario against the FMUs and return the :class:`System` (see module doc)."""
    log = log or (lambda *a, **k: None)
    warnings = list(scenario.warnings)
    sim = scenario.simulation

    # --- FMUs (only those an instance uses)
    used = []
    for inst in scenario.instances.values():
        if inst.fmu not in used:
            used.append(inst.fmu)
    for key in scenario.fmus:
        if key not in used:
            warnings.append(f"{scenario.file}: fmus.{key}: not used by any instance")
    builtins = []
    paths = {}
    for key in used:
        spec = scenario.fmus[key]
        b = builtin_name(spec)
        if b is not None:
            if not b:
                raise scenario.error(f"fmus.{key}", "'builtin:' needs a name",
                                     'write e.g. "builtin:AuvPlant"')
            builtins.append((key, b))
        else:
            paths[key] = resolve_fmu_path(scenario, spec)
    if builtins:
        paths.update(_builtin_paths(builtins, scenario, log))
    fmus = {}
    for key in used:
        spec = scenario.fmus[key]
        b = builtin_name(spec)

        def err(message, hint=None, _key=key):
            return scenario.error(f"fmus.{_key}", message, hint)

        info = read_fmu(key, spec, paths[key], b, err)
        if info.validation_warning:
            warnings.append(f"{scenario.file}: fmus.{key}: modelDescription.xml does not validate "
                            f"({info.validation_warning[:200]}); continuing")
        fmus[key] = info

    # --- instances
    instances = {}
    for name, spec in scenario.instances.items():
        fmu = fmus[spec.fmu]
        params, starts = [], []
        for var_name, value in spec.parameters.items():
            key = spec.param_keys.get(var_name, f"{spec.key}.parameters.{var_name}")
            var = fmu.variables.get(var_name)
            if var is None:
                raise scenario.error(key, f"'{var_name}' is not a variable of {fmu.model_name} "
                                     f"(instance '{name}')",
                                     _var_dym(var_name, fmu, ("parameter",)) or
                                     "see the FMU's parameters with `fmpy info`")
            if var.causality != "parameter" or var.variability == "constant":
                if var.causality == "input":
                    hint = f"it is an input: set it under instances.{name}.start or connect it"
                elif var.variability == "constant":
                    hint = "it is a constant and cannot be set"
                else:
                    hint = f"it is {_article(var.causality)} and cannot be set"
                raise scenario.error(key, f"causality mismatch: '{var_name}' of {fmu.model_name} "
                                     f"is {_article(var.causality)}, not a parameter", hint)
            value = _coerce(var, value, lambda m, h=None, k=key: scenario.error(k, m, h))
            params.append(Setting(var, value, key))
        for var_name, value in spec.start.items():
            key = spec.start_keys.get(var_name, f"{spec.key}.start.{var_name}")
            var = fmu.variables.get(var_name)
            if var is None:
                raise scenario.error(key, f"'{var_name}' is not a variable of {fmu.model_name} "
                                     f"(instance '{name}')",
                                     _var_dym(var_name, fmu, ("input",)) or
                                     "see the FMU's inputs with `fmpy info`")
            if var.causality != "input":
                hint = (f"set it under instances.{name}.parameters" if var.causality == "parameter"
                        else "only inputs take start values here")
                raise scenario.error(key, f"causality mismatch: '{var_name}' of {fmu.model_name} "
                                     f"is {_article(var.causality)}, not an input", hint)
            value = _coerce(var, value, lambda m, h=None, k=key: scenario.error(k, m, h))
            starts.append(Setting(var, value, key))
        instances[name] = Instance(name=name, fmu=fmu, rate=spec.rate, parameters=params,
                                   starts=starts, key=spec.key)

    # --- connections
    connections: list[Connection] = []
    taken: dict = {}   # (dst inst, var name) -> key

    def resolve(ref, key, role):
        inst_name, _, var_name = ref.partition(".")
        inst = instances.get(inst_name)
        if inst is None:
            raise scenario.error(key, f"'{inst_name}' is not an instance",
                                 did_you_mean(inst_name, instances) or
                                 ("instances: " + ", ".join(instances)))
        var = inst.fmu.variables.get(var_name)
        if var is None:
            want = ("output",) if role == "from" else ("input",)
            raise scenario.error(key, f"'{ref}' is not a variable of {inst.model_name}",
                                 _var_dym(var_name, inst.fmu, want) or
                                 f"its {want[0]}s: " + _names(inst.fmu, want[0]))
        return inst, var

    def add(src: Instance, sv: Variable, dst: Instance, dv: Variable, gain, offset, has_gain, key):
        sref, dref = f"{src.name}.{sv.name}", f"{dst.name}.{dv.name}"
        if sv.causality != "output":
            if sv.causality == "input":
                raise scenario.error(key, f"'{sref}' is an input of {src.model_name}; a connection "
                                     "starts at an output", "swap from and to, or pick an output")
            raise scenario.error(key, f"causality mismatch: '{sref}' is {_article(sv.causality)}"
                                 f" of {src.model_name}; a connection starts at an output",
                                 "pick an output as 'from'")
        if dv.causality != "input":
            if dv.causality == "output":
                raise scenario.error(key, f"output-to-output: '{dref}' is an output of "
                                     f"{dst.model_name}", "connect to an input")
            raise scenario.error(key, f"causality mismatch: '{dref}' is {_article(dv.causality)}"
                                 f" of {dst.model_name}, not an input",
                                 f"set it under instances.{dst.name}.parameters instead"
                                 if dv.causality == "parameter" else "connect to an input")
        dkey = (dst.name, dv.name)
        if dkey in taken:
            raise scenario.error(key, f"input '{dref}' is connected twice (also by {taken[dkey]})",
                                 "remove one of the two connections")
        st = "Integer" if sv.type == "Enumeration" else sv.type
        dt = "Integer" if dv.type == "Enumeration" else dv.type
        if st != dt:
            raise scenario.error(key, f"type mismatch: '{sref}' is {sv.type}, '{dref}' is {dv.type}",
                                 "connect variables of the same type")
        if st == "String":
            raise scenario.error(key, f"String connections are not supported ('{sref}')",
                                 "connect Real, Integer or Boolean variables")
        if st != "Real" and (gain != 1.0 or offset != 0.0):
            raise scenario.error(key, f"gain/offset need Real variables; '{sref}' is {sv.type}",
                                 "remove gain and offset")
        if sv.unit and dv.unit and sv.unit != dv.unit and not has_gain:
            raise scenario.error(key, f"unit mismatch: '{sref}' is in {sv.unit}, '{dref}' in "
                                 f"{dv.unit}", "add gain = <factor> to convert (an explicit "
                                 "gain, even 1.0, accepts the connection)")
        taken[dkey] = key
        connections.append(Connection(src.name, sv, dst.name, dv, gain, offset, key,
                                      feedthrough=sv.name not in src.fmu.no_feedthrough))

    for c in scenario.connections:
        s_inst, s_var = resolve(c.src, f"{c.key}.from", "from")
        d_inst, d_var = resolve(c.dst, f"{c.key}.to", "to")
        add(s_inst, s_var, d_inst, d_var, c.gain, c.offset, c.has_gain, c.key)

    for b in scenario.by_name:
        for role, n in (("from", b.src), ("to", b.dst)):
            if n not in instances:
                k = f"{b.key}.{role}" if b.key.startswith("connect_by_name") else b.key
                raise scenario.error(k, f"'{n}' is not an instance",
                                     did_you_mean(n, instances) or
                                     ("instances: " + ", ".join(instances)))
        src, dst = instances[b.src], instances[b.dst]
        for ex in b.exclude:
            if ex not in src.fmu.variables and ex not in dst.fmu.variables:
                raise scenario.error(f"{b.key}.exclude", f"'{ex}' is a variable of neither "
                                     f"'{b.src}' nor '{b.dst}'",
                                     _var_dym(ex, src.fmu) or _var_dym(ex, dst.fmu) or
                                     "list variable names")
        d_inputs = {v.name: v for v in dst.fmu.inputs()}
        n_made = 0
        n_matched = 0
        for sv in src.fmu.outputs():
            dv = d_inputs.get(sv.name)
            if dv is None or sv.name in b.exclude:
                continue
            n_matched += 1
            if (dst.name, dv.name) in taken and taken[(dst.name, dv.name)].startswith("connections["):
                continue   # an explicit connection wins over a by-name one
            add(src, sv, dst, dv, 1.0, 0.0, False, f"{b.key} ({sv.name})")
            n_made += 1
        if n_matched == 0:
            raise scenario.error(b.key, f"no output of '{b.src}' ({src.model_name}) has the name of "
                                 f"an input of '{b.dst}' ({dst.model_name})",
                                 "connect them explicitly with [[connections]]")

    # --- unconnected inputs (warning)
    for inst in instances.values():
        started = {s.var.name for s in inst.starts}
        free = [v.name for v in inst.fmu.inputs()
                if (inst.name, v.name) not in taken and v.name not in started]
        if free:
            warnings.append(f"{scenario.file}: {inst.key}: inputs of '{inst.name}' left "
                            f"unconnected (held at their start values): {', '.join(free)}")

    # --- vehicles
    vehicles = list(scenario.vehicles) or infer_vehicles(instances, connections)
    for v in vehicles:
        for role in ("plant", "controller", "reference", "disturbance"):
            n = getattr(v, role)
            if n is not None and n not in instances:
                raise scenario.error("formation", f"vehicle '{v.name}': {role} '{n}' is not an "
                                     "instance", "do not remove expanded formation instances")

    # --- order
    breaks: list = []
    if sim.order is not None:
        order = list(sim.order)
    else:
        order = compute_order(list(instances), connections, {v.plant for v in vehicles},
                              breaks, warnings, scenario.file)

    # --- signals
    signals = resolve_signals(scenario, instances, warnings)

    # --- events (setup.events: targets, causality/variability, values, conflicts)
    from .events import resolve_events
    events = resolve_events(scenario, instances, connections, vehicles, warnings)

    system = System(scenario=scenario, simulation=sim, fmus=fmus, instances=instances,
                    connections=connections, order=order, vehicles=vehicles, signals=signals,
                    warnings=warnings, cycle_breaks=breaks, events=events,
                    derivative_connections=derivative_connections(connections, instances, sim))
    from .formation_slots import check_slot_separation
    from .plant_match import apply_plant_match
    system.setting_type = Setting
    apply_plant_match(system)          # nominal_from_plant, plant_scale, inverse-model warnings
    check_slot_separation(system)      # formation slots distinct (SPEC §2)
    _run_feasibility(system)
    return system


def fmu_capability(fmu, name: str, default=None):
    """A CoSimulation capability flag of an FMU's modelDescription (e.g.
    ``maxOutputDerivativeOrder``, ``canInterpolateInputs``), ``default`` if unknown."""
    md = getattr(fmu, "model_description", None)
    cs = getattr(md, "coSimulation", None) if md is not None else None
    return getattr(cs, name, default) if cs is not None else default


def derivative_connections(connections, instances, sim) -> list:
    """The Real connections on which the master passes first-order input derivatives (issue 12
    item 2): the source FMU declares ``maxOutputDerivativeOrder >= 1`` and the target FMU
    ``canInterpolateInputs = true``; none when ``simulation.input_derivatives = "off"``."""
    if getattr(sim, "input_derivatives", "auto") == "off":
        return []
    out = []
    for c in connections:
        if c.src_var.type != "Real" or c.dst_var.type != "Real":
            continue
        src, dst = instances.get(c.src), instances.get(c.dst)
        if src is None or dst is None:
            continue
        try:
            order = int(fmu_capability(src.fmu, "maxOutputDerivativeOrder", 0) or 0)
        except (TypeError, ValueError):
            order = 0
        if order >= 1 and bool(fmu_capability(dst.fmu, "canInterpolateInputs", False)):
            out.append(c)
    return out


def _article(word: str) -> str:
    return ("an " if word[:1] in "aeiou" else "a ") + word


def _names(fmu: FmuInfo, causality: str) -> str:
    ns = [v.name for v in fmu.variables.values() if v.causality == causality]
    s = ", ".join(ns[:12]) + (", ..." if len(ns) > 12 else "")
    return s or "none"


def infer_vehicles(instances: dict, connections: list) -> list:
    """Vehicles from controller -> plant ``tau_*`` connections (non-formation scenarios)."""
    pairs = []
    for c in connections:
        if c.dst_var.name.startswith("tau_") and (c.src, c.dst) not in pairs:
            pairs.append((c.src, c.dst))
    out = []
    for ctrl, plant in pairs:
        ref = next((c.src for c in connections if c.dst == ctrl and c.dst_var.name.endswith(
            ("_d", "_d_dot", "_d_ddot")) and c.src != plant), None)
        dist = next((c.src for c in connections if c.dst == plant
                     and c.dst_var.name.startswith("dist_")), None)
        out.append(VehicleSpec(name=plant, plant=plant, controller=ctrl, reference=ref,
                               disturbance=dist))
    return out


def compute_order(names: list, connections: list, plants: set, breaks: list, warnings: list,
                  file: str) -> list:
    """Gauss-Seidel order (see docs/ARCHITECTURE.md, "Timing of the master").

    A link from an output without direct feedthrough (ModelStructure ``dependencies=""``: plant
    states, functions of time) is read from the snapshot at the start of the macro step whatever
    the order, so only feedthrough links constrain the order. The order is the topological order
    of all links (sources first) that keeps the declaration order where it can; in a loop the
    non-feedthrough links are dropped first.
    A loop of feedthrough links is cut (the cut links become snapshot links, ``delayed``): at the
    links leaving a vehicle's plant if the loop has one, else at the links whose source comes last
    in the declaration order (with a warning)."""
    import heapq

    idx = {n: i for i, n in enumerate(names)}
    # every link orders (sources first: reference, disturbance -> controller -> plant) but only
    # feedthrough links must: in a loop the others are dropped first, silently
    active = [c for c in connections if c.src != c.dst]
    indeg = {n: 0 for n in names}
    out_links = {n: [] for n in names}
    for c in active:
        indeg[c.dst] += 1
        out_links[c.src].append(c)
    heap = [idx[n] for n in names if indeg[n] == 0]
    heapq.heapify(heap)
    order, placed = [], set()
    live = set(map(id, active))

    def drop(c):
        live.discard(id(c))
        indeg[c.dst] -= 1
        if indeg[c.dst] == 0:
            heapq.heappush(heap, idx[c.dst])

    while len(order) < len(names):
        if heap:
            n = names[heapq.heappop(heap)]
            order.append(n)
            placed.add(n)
            for c in out_links[n]:
                if id(c) in live:
                    drop(c)
            continue
        loop = [c for c in active if id(c) in live and c.src not in placed]
        soft = [c for c in loop if not c.feedthrough]
        if soft:
            for c in soft:
                drop(c)
            continue
        cut = [c for c in loop if c.src in plants]
        if not cut:
            last = max((c.src for c in loop), key=lambda n: idx[n])
            cut = [c for c in loop if c.src == last]
            warnings.append(
                f"{file}: simulation.order: the feedthrough connections form a loop; it is cut at "
                + ", ".join(f"'{c.src_ref} -> {c.dst_ref}'" for c in cut)
                + " (read from the start of each step, as in Jacobi); set simulation.order to "
                "choose another cut")
        for c in cut:
            c.delayed = True
            breaks.append(f"{c.src_ref} -> {c.dst_ref}")
            drop(c)
    return order


def resolve_signals(scenario: Scenario, instances: dict, warnings: list) -> list:
    recordable = ("Real", "Integer", "Boolean", "Enumeration")
    out, seen = [], set()
    for i, pat in enumerate(scenario.outputs["signals"]):
        key = f"outputs.signals[{i}]"
        if any(ch in pat for ch in "*?["):
            n = 0
            for inst in instances.values():
                for v in inst.fmu.variables.values():
                    if v.causality != "output" or v.type not in recordable:
                        continue
                    ref = f"{inst.name}.{v.name}"
                    if fnmatch.fnmatchcase(ref, pat):
                        n += 1
                        if ref not in seen:
                            seen.add(ref)
                            out.append(Signal(inst.name, v))
            if n == 0:
                warnings.append(f"{scenario.file}: {key}: '{pat}' matches no output")
        else:
            inst_name, _, var_name = pat.partition(".")
            inst = instances.get(inst_name)
            v = inst.fmu.variables.get(var_name) if inst else None
            if v is None:
                hint = (did_you_mean(inst_name, instances) if inst is None
                        else _var_dym(var_name, inst.fmu))
                warnings.append(f"{scenario.file}: {key}: requested signal '{pat}' does not exist"
                                f"{'; ' + hint if hint else ''}; not recorded")
                continue
            if v.type not in recordable:
                warnings.append(f"{scenario.file}: {key}: '{pat}' is a {v.type}; not recorded")
                continue
            if pat not in seen:
                seen.add(pat)
                out.append(Signal(inst.name, v))
    return out


def check_scenario(source, overrides=None, log=None) -> System:
    """load_scenario + build_system."""
    return build_system(load_scenario(source, overrides), log=log)
