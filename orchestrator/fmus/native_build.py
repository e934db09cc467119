"""Build the native (C) FMUs from fmu_src/native/ with gcc (issue 4, issue 10).

Each native FMU is a C twin of a pythonfmu FMU: the same variables (generated from the twin by
fmu_src/native/generate.py), the FMI 2.0 API from fmu_src/native/common/fmi2_slave.c, the model
in fmu_src/native/<folder>/.  The registry :data:`REGISTRY` lists them; an entry whose C sources
do not exist (yet) is not available (``available()``) and not built.

* ``build_native(name, dest=None, log=print, force=False, platforms=None) -> Path`` -- generate
  the header and the modelDescription, compile (:func:`compile_shared`, once per platform) and zip
  ``modelDescription.xml``, ``binaries/<platform>/<name>.<so|dll>``, ``sources/`` (the C files, the
  framework and the generated header), ``documentation/README.md`` and a build stamp; only when
  the FMU is missing, stale or ``force``.  ``dest`` is the .fmu path or a directory (default:
  ``pppauv_cosim.fmus.sources.build_dir()/<name>.fmu``).  ``platforms``: ``"linux64,win64"``, a
  list, or None -- this machine's platform only (win64 with mingw-w64 when named); one shared
  library per platform, one modelDescription.  Compilers, flags and the
  checks of each binary (a win64 DLL: PE32+ x86-64, the FMI 2.0 exports, system DLL imports only)
  live in :mod:`pppauv_cosim.fmus.platforms`; the stamp records the platform set.
* ``source_hash(name)`` / ``is_stale(name, fmu)`` -- SHA-256 over the model folder, the
  framework, the generator, this file and platforms.py (flags), the twin's Python sources (its
  variables) and the FMI headers, stored as ``resources/pppauv_build.json`` with the platform set,
  as pppauv_cosim.fmus.build does; the GUID is derived from the hash and checked by
  ``fmi2Instantiate``.
* ``compile_shared(sources, out, platform, include_dirs, cc=None, extra_flags=())`` -- compile
  for one platform (the command and flags are in platforms.py).
* FMI 3.0: every entry also builds as an FMI 3.0 Co-Simulation FMU under the name ``X@3``
  (``split_name``, ``file_name``: ``X.fmi3.fmu``; ``available_names((2, 3))`` lists both kinds):
  ``common/fmi2_slave.c`` compiled with ``-DPPPAUV_FMI3`` as the unexported core of
  ``common/fmi3_slave.c``, the modelDescription from ``generate.model_description3``, the
  binaries under ``x86_64-linux`` / ``x86_64-windows``, its own source hash and instantiation
  token (docs/fmi3.md).
* ``NativeBuildError`` -- raised with a one-line reason (gcc missing, compile error, platform).
* ``build_native_plant(dest, log, force)`` etc. -- the NativeAuvPlant shortcuts of issue 4.

Command line: ``python -m pppauv_cosim.fmus.native_build [--force] [--name NAME] [--platforms P] [DEST]``.

The compiler is ``gcc`` on PATH (``$PPPAUV_CC`` overrides it).  ``-ffp-contract=off`` keeps gcc
from fusing multiply-adds and the ``-fno-builtin-*`` flags from merging or expanding libm calls,
so the C code rounds every operation as the Python twin does.
"""
from __future__ import annotations

import argparse
import datetime as _dt
import hashlib
import importlib.util
import json
import os
import shutil
import subprocess
import sys
import tempfile
import uuid
import zipfile
from dataclasses import dataclass
from pathlib import Path

from . import platforms as _plat
from .sources import FMU_SRC

ROOT = FMU_SRC.parent
NATIVE_ROOT = FMU_SRC / "native"
COMMON = NATIVE_ROOT / "common"
GENERATOR = NATIVE_ROOT / "generate.py"
MODELS = FMU_SRC / "models"
MATH = FMU_SRC / "pppmath"
STAMP = "resources/pppauv_build.json"
FMI_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h",
               "fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h")
#: the suffix of a registry name that asks for the FMI 3.0 build (``NativeAuvPlant@3``)
FMI3_SUFFIX = "@3"

#: the flags of every platform (platforms.COMMON_CFLAGS): -ffp-contract=off: no FMA (same rounding
#: as Python); no sin/cos -> sincos fusion, no pow(x, 3) expansion: every libm call is CPython's
CFLAGS = list(_plat.COMMON_CFLAGS)


@dataclass(frozen=True)
class NativeFmu:
    """One native FMU of the registry."""
    name: str                        # model identifier (= FMU file stem, builtin:<name>)
    twin: str                        # "module:Class" of the pythonfmu twin in fmu_src/models
    folder: str                      # under fmu_src/native
    sources: tuple = ("*.c",)        # the model's C files in folder (glob patterns allowed)
    header: str = ""                 # the generated header (default <folder>_vars.h)
    can_interpolate_inputs: bool = False
    max_output_derivative_order: int = 0
    description: str = ""            # appended to the twin's description
    default_experiment: tuple | None = None   # (start, stop, step); None: the twin's
    exclude: tuple = ("c_host.c",)   # C files of the folder that are not part of the FMU

    @property
    def dir(self) -> Path:
        return NATIVE_ROOT / self.folder

    @property
    def header_name(self) -> str:
        return self.header or f"{self.folder}_vars.h"

    @property
    def source_files(self) -> list[Path]:
        out = []
        for pat in self.sources:
            for p in sorted(self.dir.glob(pat)):
                if p.is_file() and p.name not in self.exclude and p not in out:
                    out.append(p)
        return out

    @property
    def source_names(self) -> list[str]:
        return [p.name for p in self.source_files]

    @property
    def twin_module(self) -> str:
        return self.twin.split(":")[0]

    def available(self) -> bool:
        """The C sources exist and one of them defines the model (``const Fmi2Model fmi2_model``):
        a folder still being written is not built."""
        return any(b"Fmi2Model fmi2_model" in _file_bytes(p) for p in self.source_files)


_TWIN_NOTE = "native C implementation (no Python), same variables as {}"

#: every native FMU; an entry is built when its C sources exist
REGISTRY: tuple[NativeFmu, ...] = (
    NativeFmu("NativeAuvPlant", "pppauv_auv_plant:AuvPlant", "plant", ("auv_plant.c",),
              "auv_plant_vars.h", can_interpolate_inputs=True,
              description=_TWIN_NOTE.format("AuvPlant") + "; interpolates dist_* inputs "
              "(order 1)"),
    NativeFmu("NativeFormationReference", "pppauv_formation_reference:FormationReference",
              "reference", ("formation_reference.c",), "formation_reference_vars.h",
              description=_TWIN_NOTE.format("FormationReference")),
    NativeFmu("NativeOceanDisturbance", "pppauv_ocean_disturbance:OceanDisturbance",
              "disturbance", ("ocean_disturbance.c",), "ocean_disturbance_vars.h",
              max_output_derivative_order=1,
              description=_TWIN_NOTE.format("OceanDisturbance") + "; output derivatives "
              "(order 1)"),
    # fmu_src/native/controller/*.c (the controller work): built as soon as they exist
    NativeFmu("NativePPController", "pppauv_pp_controller:PPController", "controller",
              ("*.c",), "pp_controller_vars.h",
              description=_TWIN_NOTE.format("PPController")),
    NativeFmu("NativeAcousticLink", "pppauv_acoustic_link:AcousticLink", "acoustic_link",
              ("acoustic_link.c",), "acoustic_link_vars.h",
              description=_TWIN_NOTE.format("AcousticLink")),
    NativeFmu("NativeFollowerReference", "pppauv_follower_reference:FollowerReference",
              "follower_reference", ("follower_reference.c",), "follower_reference_vars.h",
              description=_TWIN_NOTE.format("FollowerReference")),
)


class NativeBuildError(RuntimeError):
    """A native FMU could not be built (the message says why and what to do)."""


def split_name(name: str) -> tuple[str, int]:
    """``"NativeAuvPlant@3"`` -> ``("NativeAuvPlant", 3)``, ``"NativeAuvPlant"`` -> (.., 2)."""
    if name.endswith(FMI3_SUFFIX):
        return name[:-len(FMI3_SUFFIX)], 3
    return name, 2


def file_name(name: str) -> str:
    """The FMU file of a registry name: ``NativeAuvPlant.fmu`` (FMI 2.0),
    ``NativeAuvPlant.fmi3.fmu`` (FMI 3.0, ``NativeAuvPlant@3``)."""
    base, version = split_name(name)
    return f"{base}.fmi3.fmu" if version == 3 else f"{base}.fmu"


def spec_of(name: str) -> NativeFmu:
    """The registry entry of ``name`` (``X`` or its FMI 3.0 build ``X@3``)."""
    name = split_name(name)[0]
    for s in REGISTRY:
        if s.name == name:
            return s
    raise KeyError(f"unknown native FMU {name!r}; known: {', '.join(s.name for s in REGISTRY)}")


def available() -> list[NativeFmu]:
    return [s for s in REGISTRY if s.available()]


def available_names(fmi_versions=(2,)) -> tuple[str, ...]:
    """The names of the available entries: their FMI 2.0 builds (``X``), with ``fmi_versions=(2,
    3)`` then their FMI 3.0 builds (``X@3``)."""
    names = [s.name for s in available()]
    return tuple((names if 2 in fmi_versions else []) +
                 ([n + FMI3_SUFFIX for n in names] if 3 in fmi_versions else []))


def fmi_headers_dir() -> Path:
    """The FMI 2.0 headers shipped with the installed fmpy (``<fmpy>/c-code``), found without
    importing fmpy (``importlib.util.find_spec``: the stale check of every run needs only the
    path)."""
    try:
        spec = importlib.util.find_spec("fmpy")
    except (ImportError, ValueError):
        spec = None
    if spec is None or not spec.origin:   # pragma: no cover - fmpy is a dependency
        raise NativeBuildError("fmpy is not importable; its FMI headers are needed")
    d = Path(spec.origin).resolve().parent / "c-code"
    missing = [h for h in FMI_HEADERS if not (d / h).is_file()]
    if missing:
        import fmpy
        raise NativeBuildError(f"FMI 2.0 headers {', '.join(missing)} not found in {d} "
                               f"(fmpy {getattr(fmpy, '__version__', '?')})")
    return d


def _generator():
    """fmu_src/native/generate.py as a module (loaded by path: fmu_src/native is data)."""
    spec = importlib.util.spec_from_file_location("_pppauv_native_generate", GENERATOR)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod    # dataclasses need the module registered
    try:
        spec.loader.exec_module(mod)
    finally:
        sys.modules.pop(spec.name, None)
    return mod


def host_platform() -> str:
    """FMI 2.0 binaries folder of this machine."""
    try:
        return _plat.host_platform()
    except _plat.PlatformError as exc:
        raise NativeBuildError(str(exc)) from exc


def _platforms(platforms) -> list[str]:
    try:
        return _plat.resolve(platforms)
    except _plat.PlatformError as exc:
        raise NativeBuildError(str(exc)) from exc


def _twin_sources(spec: NativeFmu) -> list[Path]:
    """The Python files the twin's variables come from."""
    files = [MODELS / f"{spec.twin_module}.py", MODELS / "pppauv_fmu_base.py"]
    return files + [p for p in sorted(MATH.rglob("*.py")) if "__pycache__" not in p.parts]


def _folder_files(spec: NativeFmu) -> list[Path]:
    return [p for p in sorted(spec.dir.rglob("*")) if p.is_file() and "__pycache__" not in p.parts
            and p.suffix in (".c", ".h", ".md")]


def _hash_inputs(name: str) -> tuple[str, list[Path]]:
    """(the text, the files) :func:`source_hash` of ``name`` is computed from, besides
    pythonfmu's version (its files: :func:`pppauv_cosim.fmus.stamps` keeps the hash while they
    are unchanged)."""
    spec = spec_of(name)
    files = [GENERATOR, *sorted(COMMON.glob("*")), *_folder_files(spec), *_twin_sources(spec)]
    hdr = fmi_headers_dir()
    return (f"pppauv native build 4\n{name}\n{spec!r}",
            [Path(__file__), *_plat.fingerprint_files(), *files, *(hdr / n for n in FMI_HEADERS),
             *pythonfmu_files()])


def pythonfmu_files() -> list[Path]:
    """The files pythonfmu's version is read from (found without importing pythonfmu, whose
    import costs ~10 ms); [] if it is not installed (the hash then fails on its import)."""
    try:
        spec = importlib.util.find_spec("pythonfmu")
    except (ImportError, ValueError):
        return []
    if spec is None or not spec.origin:
        return []
    init = Path(spec.origin)
    return [init] + [f for f in [init.with_name("_version.py")] if f.is_file()]


def source_hash(name: str) -> str:
    """SHA-256 over everything the native FMU ``name`` is built from (not the platform set: the
    GUID is the same for every binary; the stamp records the platforms apart).  Computed when one
    of its inputs changed since the last call (stat stamps, :mod:`pppauv_cosim.fmus.stamps`)."""
    from . import stamps

    extra, files = _hash_inputs(name)
    return stamps.remembered("native-source", f"{name}\0{ROOT}", files,
                             lambda: _compute_source_hash(name), extra)


def _compute_source_hash(name: str) -> str:
    import pythonfmu
    spec = spec_of(name)
    h = hashlib.sha256()
    h.update(f"pppauv native build 4\n{name}\npythonfmu {pythonfmu.__version__}\n".encode())
    h.update(repr(spec).encode() + b"\0")
    h.update(Path(__file__).read_bytes())
    h.update(_plat.fingerprint())
    files = [GENERATOR, *sorted(COMMON.glob("*")), *_folder_files(spec), *_twin_sources(spec)]
    for f in files:
        h.update(f.relative_to(ROOT).as_posix().encode() + b"\0" + _file_bytes(f) + b"\0")
    hdr = fmi_headers_dir()
    for n in FMI_HEADERS:
        h.update(n.encode() + b"\0" + _file_bytes(hdr / n) + b"\0")
    return h.hexdigest()


_FILES: dict = {}      # path -> (stat key, bytes): the four FMUs share most sources


def _file_bytes(f: Path) -> bytes:
    """The file's content, read once per process while its size, mtime, ctime and inode stay the
    same (ctime and inode: an edit that keeps the size and puts the mtime back still shows)."""
    st = f.stat()
    key = (st.st_mtime_ns, st.st_ctime_ns, st.st_size, st.st_ino)
    hit = _FILES.get(f)
    if hit is not None and hit[0] == key:
        return hit[1]
    data = f.read_bytes()
    _FILES[f] = (key, data)
    return data


def guid_for(name: str, src_hash: str) -> str:
    return "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, f"pppauv-cosim:{name}:{src_hash}")) + "}"


def default_path(name: str) -> Path:
    from .sources import build_dir
    return build_dir() / file_name(name)


def _resolve_dest(name: str, dest) -> Path:
    if dest is None:
        return default_path(name)
    dest = Path(dest)
    if dest.is_dir() or dest.suffix.lower() != ".fmu":
        return dest / file_name(name)
    return dest


def _stamp_of(fmu: Path) -> tuple | None:
    """(source hash, platforms) of the FMU's build stamp."""
    try:
        with zipfile.ZipFile(fmu) as z:
            st = json.loads(z.read(STAMP))
        return st["source_sha256"], tuple(st.get("platforms") or [st["platform"]])
    except (OSError, KeyError, TypeError, ValueError, zipfile.BadZipFile):
        return None


def _fresh(stamp, src_hash: str, platforms) -> bool:
    """An FMU's stamp matches: the source hash, and the platforms -- exactly the ones named, or
    with ``platforms=None`` (this machine's only) any set that includes this machine's (an FMU
    built with ``--platforms linux64,win64`` serves a run here as it is)."""
    if stamp is None or stamp[0] != src_hash:
        return False
    plats = tuple(_platforms(platforms))
    return set(plats) <= set(stamp[1]) if platforms is None else stamp[1] == plats


def is_stale(name: str, fmu=None, platforms=None) -> bool:
    return not _fresh(_stamp_of(_resolve_dest(name, fmu)), source_hash(name), platforms)


def find_compiler(what: str = "the native FMUs") -> str:
    cc = os.environ.get("PPPAUV_CC") or "gcc"
    path = shutil.which(cc)
    if path is None:
        raise NativeBuildError(
            f"C compiler '{cc}' not found on PATH: {what} are compiled from "
            f"{NATIVE_ROOT.relative_to(ROOT)} at build time. Install gcc (e.g. `apt-get install "
            "gcc`) or point $PPPAUV_CC at a C compiler; the pythonfmu FMUs do not need it.")
    return path


def compile_shared(sources, out: Path, platform: str | None, include_dirs, cc: str | None = None,
                   extra_flags=()) -> str:
    """Compile ``sources`` into the shared library ``out`` for ``platform`` (FMI binaries folder
    name, None = this machine) with the flags of :mod:`pppauv_cosim.fmus.platforms`; returns the
    compiler's diagnostics (warnings)."""
    platform = platform or host_platform()
    if platform == host_platform() and cc is None:
        cc = find_compiler()
    try:
        return _plat.compile_shared(sources, out, platform, include_dirs, cc=cc,
                                    extra_flags=extra_flags)
    except _plat.PlatformError as exc:
        raise NativeBuildError(str(exc)) from exc


def compiler_version(cc: str) -> str:
    try:
        return subprocess.run([cc, "--version"], capture_output=True, text=True).stdout.splitlines()[0]
    except (OSError, IndexError):
        return "?"


def generate(name: str, outdir: Path, guid: str = "{00000000-0000-0000-0000-000000000000}"):
    """Write the generated header and modelDescription.xml of ``name`` into ``outdir``."""
    return _generator().write(spec_of(name), outdir, guid)


def build_native(name: str, dest=None, log=print, force: bool = False, platforms=None) -> Path:
    """Build ``<name>.fmu`` at ``dest`` (a .fmu path or a directory) if missing/stale/forced.

    ``platforms``: see :func:`pppauv_cosim.fmus.platforms.resolve` (None: this machine's
    only; an FMU that also has other platforms is up to date).  Each binary is checked before it is zipped.

    Returns the FMU path.  Raises :class:`NativeBuildError` (a RuntimeError) when gcc is missing,
    the sources are missing or the compilation fails; an existing FMU at ``dest`` is never left
    half-written.
    """
    spec = spec_of(name)
    version = split_name(name)[1]
    if not spec.available():
        raise NativeBuildError(f"{name}: no C sources {', '.join(spec.sources)} defining "
                               f"'const Fmi2Model fmi2_model' in {spec.dir.relative_to(ROOT)}")
    fmu = _resolve_dest(name, dest)
    src_hash = source_hash(name)
    plats = _platforms(platforms)
    if not force and _fresh(_stamp_of(fmu), src_hash, platforms):
        if log:
            log(f"{fmu} is up to date")
        return fmu
    host = host_platform()
    cc = find_compiler() if host in plats else None
    hdr = fmi_headers_dir()
    if log:
        log(f"building {fmu} (native C, FMI {version}.0; {', '.join(plats)}) ...")
    gen = _generator()
    guid = guid_for(name, src_hash)
    now = _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat().replace("+00:00", "Z")
    tmp = Path(tempfile.mkdtemp(prefix="pppauv_native_"))
    try:
        try:
            tw = gen.twin(spec)
        except (RuntimeError, ValueError) as exc:
            raise NativeBuildError(str(exc)) from exc
        header = gen.c_header(spec, tw, guid)
        (tmp / spec.header_name).write_text(header)
        if version == 3:
            md = gen.model_description3(spec, tw, guid, generation_time=now)
            layers = [COMMON / "fmi2_slave.c", COMMON / "fmi3_slave.c"]
            flags = ("-DPPPAUV_FMI3",)      # fmi2_slave.c is the FMI 3.0 layer's internal core
        else:
            md = gen.model_description(spec, tw, guid, generation_time=now)
            layers, flags = [COMMON / "fmi2_slave.c"], ()
        sources = [*layers, *spec.source_files]
        libs = {}
        for plat in plats:
            lib = libs[plat] = tmp / plat / _plat.get(plat).library(spec.name)
            warnings = compile_shared(sources, lib, plat, [tmp, spec.dir, COMMON, hdr],
                                      cc=cc if plat == host else None, extra_flags=flags)
            problems = _plat.check_binary(lib, plat, version)
            if problems:
                raise NativeBuildError(f"the {plat} binary of {name} is unusable: "
                                       + "; ".join(problems))
            if warnings.strip() and log:
                log(f"compiler diagnostics ({plat}):\n{warnings}")
        stamp = {"source_sha256": src_hash, "name": name, "fmi_version": f"{version}.0",
                 "guid": guid, "twin": spec.twin,
                 "compiler": compiler_version(cc) if cc else None, "cflags": CFLAGS,
                 "platform": host, "platforms": plats, "toolchains": _plat.stamp_info(plats)}
        fmu.parent.mkdir(parents=True, exist_ok=True)
        part = fmu.with_name(f"{fmu.stem}.{os.getpid()}.tmp.fmu")
        with zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("modelDescription.xml", md)
            for plat, lib in libs.items():
                z.write(lib, f"binaries/{_plat.binaries_folder(plat, version)}/{lib.name}")
            for f in [*layers, *spec.source_files, *sorted(spec.dir.glob("*.h")),
                      *sorted(COMMON.glob("*.h"))]:     # every shared header (fmi2_slave.h, ...)
                z.write(f, f"sources/{f.name}")
            z.writestr(f"sources/{spec.header_name}", header)
            readme = spec.dir / "README.md"
            if readme.is_file():
                z.write(readme, "documentation/README.md")
            z.writestr(STAMP, json.dumps(stamp, indent=1))
        os.replace(part, fmu)    # atomic: a failed build never leaves a half-written FMU at dest
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return fmu


# ------------------------------------------------------------- NativeAuvPlant (issue 4 API)

NATIVE_NAME = "NativeAuvPlant"
NATIVE_SRC = NATIVE_ROOT / "plant"


def build_native_plant(dest=None, log=print, force: bool = False, platforms=None) -> Path:
    return build_native(NATIVE_NAME, dest, log=log, force=force, platforms=platforms)


def native_source_hash() -> str:
    return source_hash(NATIVE_NAME)


def is_native_stale(fmu=None, platforms=None) -> bool:
    return is_stale(NATIVE_NAME, fmu, platforms)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pppauv_cosim.fmus.native_build",
                                 description="Build the native C FMUs with gcc.")
    ap.add_argument("dest", nargs="?", default=None, help="FMU path or directory (default build/)")
    ap.add_argument("--name", action="append", help="FMU to build (repeatable; default: all "
                    f"available of {', '.join(s.name for s in REGISTRY)})")
    ap.add_argument("--force", action="store_true", help="rebuild even when up to date")
    ap.add_argument("--platforms", default=None, help="e.g. linux64,win64 (default: this "
                    "machine's platform only)")
    args = ap.parse_args(argv)
    names = args.name or list(available_names((2, 3)))
    try:
        for n in names:
            dest = args.dest if len(names) == 1 or args.dest is None else Path(args.dest)
            print(build_native(n, dest, force=args.force, platforms=args.platforms))
    except (NativeBuildError, KeyError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
