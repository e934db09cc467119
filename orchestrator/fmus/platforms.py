"""FMI 2.0 binary platforms of the native (C) FMUs: compilers, flags and checks (issue 16).

A native FMU carries one shared library per platform, ``binaries/<platform>/<id><suffix>``, and
one modelDescription for all of them.  This module knows, per platform:

* ``PLATFORMS`` -- ``linux64`` (gcc, ``.so``), ``darwin64`` (cc, ``.dylib``) and ``win64``
  (the mingw-w64 cross compiler, ``.dll``): compiler candidates, the variable that overrides them
  ($PPPAUV_CC for the machine's own platform, $PPPAUV_CC_WIN64 for Windows), the target
  ``cc -dumpmachine`` must report, and the toolchain flags.
* ``find_compiler(platform)`` -> path or None; ``require_compiler(platform)`` -> path or
  :class:`PlatformError` saying what to install.
* ``resolve(spec)`` -- the platform list of a build: ``None`` means the machine's own platform only
  (cross platforms are built when named); ``"linux64,win64"`` or a list is taken as given.
* ``compile_shared(sources, out, platform, include_dirs=())`` -- compile C sources into one shared
  library for the platform; returns the compiler's diagnostics.  ``COMMON_CFLAGS`` (no fused
  multiply-adds, no sin/cos fusion: the C code rounds like the Python models) are used on every
  platform; win64 links libgcc and everything else MinGW statically (``-static-libgcc -static``)
  so the DLL needs only Windows system DLLs, strips it and omits the PE time stamp (reproducible).
* ``check_binary(path, platform)`` / ``check_pe_dll(path)`` / ``check_elf_shared(path)`` /
  ``check_fmu(fmu)`` -- a list of problems (empty: fine), like fmpy's validation: a win64 DLL must
  be PE32+ x86-64, export every FMI 2.0 co-simulation function under its standard name and import
  only Windows system DLLs (KERNEL32, msvcrt, ucrtbase, api-ms-win-*: no libgcc_s/libwinpthread).
  PE files are read with ``pefile`` (the ``win64`` extra) or, without it, ``objdump -p``.
* ``fmu_platforms(fmu)`` -- the platforms an FMU file carries a binary for (also for an FMI 3.0
  FMU, whose folders are ``binaries_folder(platform, 3)``: ``x86_64-linux``, ``x86_64-windows``);
  ``FMI3_FUNCTIONS``: what an FMI 3.0 native FMU exports (``check_binary(..., fmi_version=3)``).
* ``stamp_info(platforms)`` -- compilers and flags per platform, for the FMU's build stamp.

Command line: ``python -m pppauv_cosim.fmus.platforms [FMU ...]`` prints the compilers found, and
the problems of each FMU given (exit status 1 if any).
"""
from __future__ import annotations

import os
import re
import shutil
import struct
import subprocess
import sys
import zipfile
from dataclasses import dataclass
from pathlib import Path


class PlatformError(RuntimeError):
    """A platform cannot be built (unknown name, compiler missing, compile failed)."""


#: compile flags of every native FMU on every platform: -ffp-contract=off (no FMA), no sin/cos
#: -> sincos fusion and no pow(x, 3) expansion, so every operation rounds as in CPython
COMMON_CFLAGS = ("-O2", "-std=c99", "-Wall", "-Wextra", "-ffp-contract=off",
                 "-fno-builtin-sin", "-fno-builtin-cos", "-fno-builtin-pow")

#: FMI 2.0 functions every co-simulation FMU exports (fmi2Functions.h, FMI 2.0.x §2.1.x, §4.2)
FMI2_COMMON_FUNCTIONS = (
    "fmi2GetTypesPlatform", "fmi2GetVersion", "fmi2SetDebugLogging", "fmi2Instantiate",
    "fmi2FreeInstance", "fmi2SetupExperiment", "fmi2EnterInitializationMode",
    "fmi2ExitInitializationMode", "fmi2Terminate", "fmi2Reset", "fmi2GetReal", "fmi2GetInteger",
    "fmi2GetBoolean", "fmi2GetString", "fmi2SetReal", "fmi2SetInteger", "fmi2SetBoolean",
    "fmi2SetString", "fmi2GetFMUstate", "fmi2SetFMUstate", "fmi2FreeFMUstate",
    "fmi2SerializedFMUstateSize", "fmi2SerializeFMUstate", "fmi2DeSerializeFMUstate",
    "fmi2GetDirectionalDerivative")
FMI2_CS_FUNCTIONS = FMI2_COMMON_FUNCTIONS + (
    "fmi2SetRealInputDerivatives", "fmi2GetRealOutputDerivatives", "fmi2DoStep",
    "fmi2CancelStep", "fmi2GetStatus", "fmi2GetRealStatus", "fmi2GetIntegerStatus",
    "fmi2GetBooleanStatus", "fmi2GetStringStatus")

#: FMI 3.0 functions (fmi3Functions.h): an FMI 3.0 native FMU exports exactly these (the
#: interfaces it does not provide answer fmi3Error, common/fmi3_slave.c)
FMI3_FUNCTIONS = (
    "fmi3GetVersion", "fmi3SetDebugLogging", "fmi3InstantiateModelExchange",
    "fmi3InstantiateCoSimulation", "fmi3InstantiateScheduledExecution", "fmi3FreeInstance",
    "fmi3EnterInitializationMode", "fmi3ExitInitializationMode", "fmi3EnterEventMode",
    "fmi3Terminate", "fmi3Reset", "fmi3GetFloat32", "fmi3GetFloat64", "fmi3GetInt8",
    "fmi3GetUInt8", "fmi3GetInt16", "fmi3GetUInt16", "fmi3GetInt32", "fmi3GetUInt32",
    "fmi3GetInt64", "fmi3GetUInt64", "fmi3GetBoolean", "fmi3GetString", "fmi3GetBinary",
    "fmi3GetClock", "fmi3SetFloat32", "fmi3SetFloat64", "fmi3SetInt8", "fmi3SetUInt8",
    "fmi3SetInt16", "fmi3SetUInt16", "fmi3SetInt32", "fmi3SetUInt32", "fmi3SetInt64",
    "fmi3SetUInt64", "fmi3SetBoolean", "fmi3SetString", "fmi3SetBinary", "fmi3SetClock",
    "fmi3GetNumberOfVariableDependencies", "fmi3GetVariableDependencies", "fmi3GetFMUState",
    "fmi3SetFMUState", "fmi3FreeFMUState", "fmi3SerializedFMUStateSize", "fmi3SerializeFMUState",
    "fmi3DeserializeFMUState", "fmi3GetDirectionalDerivative", "fmi3GetAdjointDerivative",
    "fmi3EnterConfigurationMode", "fmi3ExitConfigurationMode", "fmi3GetIntervalDecimal",
    "fmi3GetIntervalFraction", "fmi3GetShiftDecimal", "fmi3GetShiftFraction",
    "fmi3SetIntervalDecimal", "fmi3SetIntervalFraction", "fmi3SetShiftDecimal",
    "fmi3SetShiftFraction", "fmi3EvaluateDiscreteStates", "fmi3UpdateDiscreteStates",
    "fmi3EnterContinuousTimeMode", "fmi3CompletedIntegratorStep", "fmi3SetTime",
    "fmi3SetContinuousStates", "fmi3GetContinuousStateDerivatives", "fmi3GetEventIndicators",
    "fmi3GetContinuousStates", "fmi3GetNominalsOfContinuousStates",
    "fmi3GetNumberOfEventIndicators", "fmi3GetNumberOfContinuousStates", "fmi3EnterStepMode",
    "fmi3GetOutputDerivatives", "fmi3DoStep", "fmi3ActivateModelPartition")

#: FMI 3.0 binaries/ folder (platform tuple) of each platform
FMI3_FOLDERS = {"linux64": "x86_64-linux", "win64": "x86_64-windows", "darwin64": "x86_64-darwin"}


def binaries_folder(platform: str, fmi_version: int = 2) -> str:
    """The ``binaries/`` folder of ``platform`` in an FMI 2.0 (``linux64``) or FMI 3.0
    (``x86_64-linux``) FMU."""
    get(platform)
    return FMI3_FOLDERS[platform] if fmi_version == 3 else platform


def exported_functions(fmi_version: int = 2) -> tuple:
    return FMI3_FUNCTIONS if fmi_version == 3 else FMI2_CS_FUNCTIONS


#: DLLs every Windows (7 and later) has: the C runtimes, the kernel and the usual system libraries
WINDOWS_SYSTEM_DLLS = frozenset({
    "kernel32.dll", "kernelbase.dll", "ntdll.dll", "msvcrt.dll", "ucrtbase.dll", "advapi32.dll",
    "user32.dll", "gdi32.dll", "shell32.dll", "ole32.dll", "oleaut32.dll", "ws2_32.dll",
    "bcrypt.dll", "shlwapi.dll", "version.dll", "psapi.dll", "dbghelp.dll"})
_SYSTEM_DLL_RE = re.compile(r"^(api-ms-win-[a-z0-9-]+|ext-ms-win-[a-z0-9-]+)\.dll$")
#: MinGW runtime DLLs a careless link pulls in (not on a Windows machine without MinGW)
MINGW_RUNTIME_RE = re.compile(r"^(libgcc_s_[a-z0-9]+-\d|libwinpthread-\d|libstdc\+\+-\d|"
                              r"libgomp-\d|libquadmath-\d|libssp-\d)\.dll$")

_PE_MACHINE_AMD64 = 0x8664
_PE32PLUS_MAGIC = 0x20B
_PE_FILE_DLL = 0x2000


@dataclass(frozen=True)
class Platform:
    name: str                    # FMI 2.0 binaries/ folder
    suffix: str                  # shared-library file suffix
    env: str                     # variable naming the compiler (overrides the candidates)
    candidates: tuple[str, ...]  # compiler names tried on PATH, in order
    target: str                  # regex `cc -dumpmachine` must match (cross compilers only)
    flags: tuple[str, ...]       # toolchain flags before the sources
    libs: tuple[str, ...]        # after the sources
    install: str                 # how to get the compiler

    def library(self, model_identifier: str) -> str:
        return model_identifier + self.suffix


PLATFORMS: dict[str, Platform] = {
    "linux64": Platform(
        "linux64", ".so", "PPPAUV_CC", ("gcc",), r"^x86_64-.*linux",
        ("-shared", "-fPIC", "-fvisibility=hidden", "-Wl,--no-undefined"), ("-lm",),
        "install gcc (e.g. `apt-get install gcc`) or point $PPPAUV_CC at a C compiler"),
    "darwin64": Platform(
        "darwin64", ".dylib", "PPPAUV_CC", ("cc", "gcc", "clang"), r"^(x86_64|arm64|aarch64)-.*darwin",
        ("-shared", "-fPIC", "-fvisibility=hidden"), ("-lm",),
        "install the Xcode command line tools or point $PPPAUV_CC at a C compiler"),
    "win64": Platform(
        "win64", ".dll", "PPPAUV_CC_WIN64",
        ("x86_64-w64-mingw32-gcc", "x86_64-w64-mingw32-gcc-win32", "x86_64-w64-mingw32-gcc-posix",
         "x86_64-w64-mingw32-clang"),
        r"^x86_64-.*(mingw32|windows)",
        # C99 printf formats (%zu) from MinGW's own stdio, not msvcrt's;
        # DLL exports come from FMI2_Export (__declspec(dllexport)); libgcc and any other MinGW
        # library linked statically (no libgcc_s_seh-1.dll / libwinpthread-1.dll to ship);
        # stripped; no time stamp in the PE header and a fixed preferred base (the automatic one
        # hashes the output path, a temporary folder), so a rebuild is byte-identical
        ("-shared", "-D__USE_MINGW_ANSI_STDIO=1", "-static-libgcc", "-static", "-s",
         "-Wl,--no-insert-timestamp",
         "-Wl,--disable-auto-image-base"), ("-lm",),
        "install the mingw-w64 cross compiler (`apt-get install gcc-mingw-w64-x86-64`) or point "
        "$PPPAUV_CC_WIN64 at one"),
}


def host_platform() -> str:
    """The FMI 2.0 platform of this machine (``linux64``, ``darwin64``, ``win64``)."""
    if sys.maxsize <= 2 ** 32:
        raise PlatformError("native FMUs are built for 64-bit platforms only")
    if sys.platform.startswith("linux"):
        return "linux64"
    if sys.platform == "darwin":
        return "darwin64"
    if sys.platform == "win32":
        return "win64"
    raise PlatformError(f"no FMI platform for {sys.platform!r}")


def get(name: str) -> Platform:
    try:
        return PLATFORMS[name]
    except KeyError:
        raise PlatformError(f"unknown platform {name!r}; known: {', '.join(PLATFORMS)}") from None


def _is_host(name: str) -> bool:
    try:
        return name == host_platform()
    except PlatformError:
        return False


_TARGETS: dict[str, str] = {}


def _dumpmachine(cc: str) -> str:
    """``cc -dumpmachine``: once per process, and remembered across runs while the compiler's
    file (its real path) is unchanged (:mod:`.stamps`: a subprocess per compiler is ~3 ms of every
    run's stale check)."""
    if cc not in _TARGETS:
        from . import stamps

        real = os.path.realpath(cc)
        if os.path.basename(real).lower().split(".")[0] in _WRAPPERS:
            # a compiler cache in front of the compiler: its file says nothing about the
            # compiler it runs, so ask every time
            _TARGETS[cc] = _run_dumpmachine(cc) or ""
        else:
            _TARGETS[cc] = stamps.remembered("dumpmachine", f"{cc}\0{real}", [real],
                                             lambda: _run_dumpmachine(cc)) or ""
    return _TARGETS[cc]


#: compiler wrappers whose file is not the compiler (the -dumpmachine answer is not remembered)
_WRAPPERS = ("ccache", "sccache", "distcc", "icecc")


def _run_dumpmachine(cc: str) -> str | None:
    """The target, or None (not remembered) when the compiler cannot tell."""
    try:
        out = subprocess.run([cc, "-dumpmachine"], capture_output=True, text=True,
                             timeout=30).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return out or None


def find_compiler(name: str) -> str | None:
    """The compiler for platform ``name``: ``$<env>`` if set (trusted as given), else the first
    candidate on PATH; for a cross platform the candidate must target it (``-dumpmachine``)."""
    p = get(name)
    if os.environ.get(p.env):
        return shutil.which(os.environ[p.env])
    for cand in p.candidates:
        path = shutil.which(cand)
        if path and (_is_host(name) or re.search(p.target, _dumpmachine(path))):
            return path
    return None


def require_compiler(name: str, what: str = "the native FMUs") -> str:
    cc = find_compiler(name)
    if cc is None:
        p = get(name)
        wanted = os.environ.get(p.env) or p.candidates[0]
        raise PlatformError(f"C compiler '{wanted}' for {name} not found on PATH: {what} are "
                            f"compiled from C at build time. To build them for {name}, {p.install}.")
    return cc


def available() -> list[str]:
    """Platforms whose compiler is found here (the machine's own first)."""
    return [n for n in _ordered(PLATFORMS) if find_compiler(n)]


def _ordered(names) -> list[str]:
    names = list(dict.fromkeys(names))
    try:
        host = host_platform()
    except PlatformError:
        return names
    return ([host] if host in names else []) + [n for n in names if n != host]


def resolve(spec=None) -> list[str]:
    """The platforms to build: ``None``/"" -> this machine's platform only (its compiler is
    required: the orchestrator runs the FMU here; cross platforms such as win64 are built when
    named); ``"linux64,win64"`` or a list -> exactly those (each compiler required at compile
    time).  The machine's own platform comes first."""
    if spec is None or spec == "" or spec == []:
        return [host_platform()]
    names = [s.strip() for s in spec.split(",")] if isinstance(spec, str) else list(spec)
    names = [n for n in names if n]
    for n in names:
        get(n)
    if not names:
        raise PlatformError("no platform given")
    return _ordered(names)


def compiler_version(cc: str) -> str:
    try:
        return subprocess.run([cc, "--version"], capture_output=True, text=True,
                              timeout=30).stdout.splitlines()[0]
    except (OSError, IndexError, subprocess.SubprocessError):
        return "?"


def command(sources, out, platform: str, include_dirs=(), cflags=COMMON_CFLAGS, cc=None,
            extra_flags=()) -> list[str]:
    """The compiler command line of :func:`compile_shared`."""
    p = get(platform)
    cc = cc or require_compiler(platform)
    return [cc, *p.flags, *cflags, *extra_flags, *[f"-I{d}" for d in include_dirs],
            *[str(s) for s in sources], "-o", str(out), *p.libs]


def compile_shared(sources, out, platform: str, include_dirs=(), cflags=COMMON_CFLAGS, cc=None,
                   extra_flags=()) -> str:
    """Compile the C ``sources`` into the shared library ``out`` for ``platform``.

    Returns the compiler's diagnostics (warnings, usually empty); raises :class:`PlatformError`
    with the command and its output when the compiler is missing or fails."""
    cmd = command(sources, out, platform, include_dirs, cflags, cc, extra_flags)
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    try:
        res = subprocess.run(cmd, capture_output=True, text=True)
    except OSError as exc:
        raise PlatformError(f"cannot run the C compiler {cmd[0]}: {exc}") from exc
    if res.returncode != 0:
        raise PlatformError(f"compiling {', '.join(Path(s).name for s in sources)} for {platform} "
                            f"failed ({' '.join(cmd)}):\n{res.stdout}{res.stderr}")
    return res.stdout + res.stderr


def stamp_info(platforms) -> dict:
    """Per platform: compiler (path and version) and the full flag list, for a build stamp."""
    info = {}
    for n in platforms:
        p = get(n)
        cc = find_compiler(n)
        info[n] = {"compiler": compiler_version(cc) if cc else None,
                   "flags": [*p.flags, *COMMON_CFLAGS, *p.libs]}
    return info


def fingerprint_files() -> list[Path]:
    """The files :func:`fingerprint` reads (the stat stamps of the stale checks watch them)."""
    return [Path(__file__)]


def fingerprint() -> bytes:
    """Bytes that change whenever a flag or a check here changes (part of every stale-check)."""
    return b"".join(f.read_bytes() for f in fingerprint_files())


# ------------------------------------------------------------------------------------ checks

def is_system_dll(name: str) -> bool:
    n = name.lower()
    return n in WINDOWS_SYSTEM_DLLS or bool(_SYSTEM_DLL_RE.match(n))


@dataclass
class PEInfo:
    machine: int
    magic: int
    characteristics: int
    exports: list[str]
    imports: list[str]


def _pe_info_pefile(path: Path) -> PEInfo:
    import pefile
    try:
        pe = pefile.PE(str(path), fast_load=True)
    except pefile.PEFormatError as exc:
        raise ValueError(f"not a PE file ({exc})") from exc
    try:
        pe.parse_data_directories(directories=[
            pefile.DIRECTORY_ENTRY["IMAGE_DIRECTORY_ENTRY_EXPORT"],
            pefile.DIRECTORY_ENTRY["IMAGE_DIRECTORY_ENTRY_IMPORT"]])
        exports = [s.name.decode(errors="replace")
                   for s in getattr(getattr(pe, "DIRECTORY_ENTRY_EXPORT", None), "symbols", [])
                   if s.name]
        imports = [e.dll.decode(errors="replace") for e in getattr(pe, "DIRECTORY_ENTRY_IMPORT", [])]
        return PEInfo(pe.FILE_HEADER.Machine, pe.OPTIONAL_HEADER.Magic,
                      pe.FILE_HEADER.Characteristics, exports, imports)
    finally:
        pe.close()


def _objdump() -> str | None:
    for cand in ("x86_64-w64-mingw32-objdump", "objdump"):
        path = shutil.which(cand)
        if path:
            return path
    return None


def _pe_info_objdump(path: Path) -> PEInfo:
    tool = _objdump()
    if tool is None:
        raise ValueError("neither pefile (pip install pefile) nor objdump is available to read it")
    res = subprocess.run([tool, "-p", str(path)], capture_output=True, text=True)
    text = res.stdout
    fmt = re.search(r"file format (\S+)", text)
    if res.returncode != 0 or not fmt or not fmt.group(1).startswith("pe"):
        raise ValueError(f"not a PE file ({(res.stderr or text).strip()[:200]})")
    machine = {"pei-x86-64": _PE_MACHINE_AMD64, "pei-i386": 0x14C,
               "pei-aarch64-little": 0xAA64}.get(fmt.group(1), 0)
    magic = re.search(r"^Magic\s+([0-9a-fA-F]+)", text, re.M)
    chars = re.search(r"^Characteristics\s+0x([0-9a-fA-F]+)", text, re.M)
    exports, in_names = [], False
    for line in text.splitlines():     # "[Ordinal/Name Pointer] Table" then "\t[   0] name"
        if line.strip() == "[Ordinal/Name Pointer] Table":
            in_names = True
            continue
        if in_names:
            m = re.match(r"^\s*\[\s*\d+\]\s+(\S+)\s*$", line)
            if not m:
                in_names = False
            elif m.group(1) not in exports:
                exports.append(m.group(1))
    imports = re.findall(r"^\s*DLL Name:\s*(\S+)", text, re.M)
    return PEInfo(machine, int(magic.group(1), 16) if magic else 0,
                  int(chars.group(1), 16) if chars else 0, exports, imports)


def pe_info(path, reader: str = "auto") -> PEInfo:
    """Machine, magic, characteristics, exported names and imported DLLs of a PE file.
    ``reader``: "pefile", "objdump" or "auto" (pefile if importable)."""
    path = Path(path)
    if reader == "pefile" or (reader == "auto" and _have_pefile()):
        return _pe_info_pefile(path)
    return _pe_info_objdump(path)


def _have_pefile() -> bool:
    try:
        import pefile  # noqa: F401
        return True
    except ImportError:
        return False


def check_pe_dll(path, required=FMI2_CS_FUNCTIONS, reader: str = "auto") -> list[str]:
    """Problems of a win64 FMU binary (empty list: fine)."""
    path = Path(path)
    try:
        info = pe_info(path, reader)
    except (OSError, ValueError) as exc:
        return [f"{path.name}: cannot read it as a Windows DLL: {exc}"]
    problems = []
    if info.machine != _PE_MACHINE_AMD64:
        problems.append(f"{path.name}: machine 0x{info.machine:04x}, not x86-64 (0x8664)")
    if info.magic != _PE32PLUS_MAGIC:
        problems.append(f"{path.name}: optional-header magic 0x{info.magic:03x}, not PE32+ (0x20b)")
    if not info.characteristics & _PE_FILE_DLL:
        problems.append(f"{path.name}: not a DLL (IMAGE_FILE_DLL not set)")
    exported = set(info.exports)
    missing = [f for f in required if f not in exported]
    if missing:
        decorated = sorted(e for e in exported if any(e.lstrip("_").startswith(m) for m in missing))
        hint = f" (exported as {', '.join(decorated[:5])}: decorated names)" if decorated else ""
        ver = "3.0" if required and required[0].startswith("fmi3") else "2.0"
        problems.append(f"{path.name}: {len(missing)} FMI {ver} functions not exported under their "
                        f"standard names: {', '.join(missing)}{hint}")
    for dll in info.imports:
        if MINGW_RUNTIME_RE.match(dll.lower()):
            problems.append(f"{path.name}: imports the MinGW runtime DLL {dll}, which Windows "
                            "machines do not have (link with -static-libgcc -static)")
        elif not is_system_dll(dll):
            problems.append(f"{path.name}: imports {dll}, not a Windows system DLL")
    return problems


def check_elf_shared(path) -> list[str]:
    """Problems of a linux64 FMU binary: a 64-bit little-endian x86-64 ELF shared object."""
    path = Path(path)
    try:
        head = path.read_bytes()[:20]
    except OSError as exc:
        return [f"{path.name}: cannot read it: {exc}"]
    if len(head) < 20 or head[:4] != b"\x7fELF":
        return [f"{path.name}: not an ELF file"]
    problems = []
    if head[4] != 2 or head[5] != 1:
        problems.append(f"{path.name}: not a 64-bit little-endian ELF file")
    e_type, e_machine = struct.unpack_from("<HH", head, 16)
    if e_type != 3:
        problems.append(f"{path.name}: ELF type {e_type}, not a shared object (3)")
    if e_machine != 62:
        problems.append(f"{path.name}: ELF machine {e_machine}, not x86-64 (62)")
    return problems


def check_binary(path, platform: str, fmi_version: int = 2) -> list[str]:
    """Problems of one FMU binary for ``platform`` (win64 and linux64 are checked in depth)."""
    if platform == "win64":
        return check_pe_dll(path, exported_functions(fmi_version))
    if platform == "linux64":
        return check_elf_shared(path)
    return [] if Path(path).is_file() else [f"{Path(path).name}: missing"]


def fmu_platforms(fmu) -> list[str]:
    """Platforms the FMU file carries a binary for (``binaries/<platform>/<file>``), sorted with
    this machine's first; [] if the file cannot be read."""
    try:
        with zipfile.ZipFile(fmu) as z:
            names = z.namelist()
    except (OSError, zipfile.BadZipFile):
        return []
    found = {n.split("/")[1] for n in names
             if n.startswith("binaries/") and n.count("/") >= 2 and not n.endswith("/")}
    back = {v: k for k, v in FMI3_FOLDERS.items()}      # FMI 3.0 folders by their platform name
    return _ordered(sorted({back.get(f, f) for f in found}))


def check_fmu(fmu, platforms=None, validate: bool = True) -> list[str]:
    """Problems of an FMU file: ``fmpy validate`` (modelDescription) and, for each platform given
    (default: every one it carries), that ``binaries/<platform>/<modelIdentifier><suffix>`` exists
    and passes :func:`check_binary`."""
    import tempfile
    fmu = Path(fmu)
    problems = []
    if validate:
        from fmpy.validation import validate_fmu
        problems += [f"fmpy validate: {p}" for p in validate_fmu(str(fmu))]
    from fmpy import read_model_description
    try:
        md = read_model_description(str(fmu), validate=False)
    except Exception as exc:  # noqa: BLE001 - any parse failure is a problem to report
        return problems + [f"{fmu.name}: cannot read the modelDescription: {exc}"]
    if md.coSimulation is None:
        return problems + [f"{fmu.name}: no CoSimulation interface"]
    ident = md.coSimulation.modelIdentifier
    version = 3 if md.fmiVersion.startswith("3") else 2
    plats = fmu_platforms(fmu) if platforms is None else list(platforms)
    with zipfile.ZipFile(fmu) as z, tempfile.TemporaryDirectory(prefix="pppauv_check_") as tmp:
        names = set(z.namelist())
        for plat in plats:
            member = f"binaries/{binaries_folder(plat, version)}/{ident}{get(plat).suffix}"
            if member not in names:
                problems.append(f"{fmu.name}: {member} is missing")
                continue
            lib = Path(z.extract(member, tmp))
            problems += [f"{fmu.name}: {member}: {p.split(': ', 1)[-1]}"
                         for p in check_binary(lib, plat, version)]
    return problems


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    for n in PLATFORMS:
        cc = find_compiler(n)
        print(f"{n}: {cc + ' (' + compiler_version(cc) + ')' if cc else 'no compiler found'}")
    bad = 0
    for f in argv:
        probs = check_fmu(f)
        print(f"{f}: {', '.join(fmu_platforms(f)) or 'no binaries'}: "
              + ("clean" if not probs else f"{len(probs)} problems"))
        for p in probs:
            print(f"  {p}")
        bad += bool(probs)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
