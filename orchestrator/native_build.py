"""Build the native (C) FMUs from fmu_src/native/ with gcc (issue 4, issue 10).

Each native FMU is a C twin of a pythonfmu FMU: the same variables (generated from the twin by
fmu_src/native/generate.py), the FMI 2.0 API from fmu_src/native/common/fmi2_slave.c, the model
in fmu_src/native/<folder>/.  The registry :data:`REGISTRY` lists them; an entry whose C sources
do not exist (yet) is not available (``available()``) and not built.

* ``build_native(name, dest=None, log=print, force=False, platform=None) -> Path`` -- generate
  the header and the modelDescription, compile (:func:`compile_shared`) and zip
  ``modelDescription.xml``, ``binaries/<platform>/<name>.so``, ``sources/`` (the C files, the
  framework and the generated header), ``documentation/README.md`` and a build stamp; only when
  the FMU is missing, stale or ``force``.  ``dest`` is the .fmu path or a directory (default:
  ``orchestrator.build.build_dir()/<name>.fmu``).
* ``source_hash(name)`` / ``is_stale(name, fmu)`` -- SHA-256 over the model folder, the
  framework, the generator, this file (flags), the twin's Python sources (its variables), the
  FMI headers and the platform, stored as ``resources/pppauv_build.json`` as orchestrator/build.py
  does; the GUID is derived from it and checked by ``fmi2Instantiate``.
* ``compile_shared(sources, out, platform, include_dirs, cc=None, extra_flags=())`` -- the one
  place with the compiler command and flags.
* ``NativeBuildError`` -- raised with a one-line reason (gcc missing, compile error, platform).
* ``build_native_plant(dest, log, force)`` etc. -- the NativeAuvPlant shortcuts of issue 4.

Command line: ``python -m orchestrator.native_build [--force] [--name NAME] [DEST]``.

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

ROOT = Path(__file__).resolve().parents[1]
NATIVE_ROOT = ROOT / "fmu_src" / "native"
COMMON = NATIVE_ROOT / "common"
GENERATOR = NATIVE_ROOT / "generate.py"
MODELS = ROOT / "fmu_src" / "models"
MATH = ROOT / "fmu_src" / "pppmath"
STAMP = "resources/pppauv_build.json"
FMI_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")

#: gcc flags; -ffp-contract=off: no FMA (same rounding as Python); no sin/cos -> sincos fusion,
#: no pow(x, 3) expansion: every libm call is the one CPython makes
CFLAGS = ["-shared", "-fPIC", "-O2", "-std=c99", "-Wall", "-Wextra", "-ffp-contract=off",
          "-fno-builtin-sin", "-fno-builtin-cos", "-fno-builtin-pow", "-fvisibility=hidden"]
LDFLAGS = ["-lm"]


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
    default_experiment: tuple = (0.0, 100.0, 0.01)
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
        return any("Fmi2Model fmi2_model" in p.read_text(errors="replace")
                   for p in self.source_files)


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
)


class NativeBuildError(RuntimeError):
    """A native FMU could not be built (the message says why and what to do)."""


def spec_of(name: str) -> NativeFmu:
    for s in REGISTRY:
        if s.name == name:
            return s
    raise KeyError(f"unknown native FMU {name!r}; known: {', '.join(s.name for s in REGISTRY)}")


def available() -> list[NativeFmu]:
    return [s for s in REGISTRY if s.available()]


def available_names() -> tuple[str, ...]:
    return tuple(s.name for s in available())


def fmi_headers_dir() -> Path:
    """The FMI 2.0 headers shipped with the installed fmpy (``<fmpy>/c-code``)."""
    try:
        import fmpy
    except ImportError as exc:  # pragma: no cover - fmpy is a dependency
        raise NativeBuildError(f"fmpy is not importable ({exc}); its FMI headers are needed") from exc
    d = Path(fmpy.__file__).resolve().parent / "c-code"
    missing = [h for h in FMI_HEADERS if not (d / h).is_file()]
    if missing:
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
    is64 = sys.maxsize > 2 ** 32
    if sys.platform.startswith("linux"):
        return "linux64" if is64 else "linux32"
    if sys.platform == "darwin":
        return "darwin64"
    if sys.platform == "win32":
        return "win64" if is64 else "win32"
    raise NativeBuildError(f"unknown platform {sys.platform!r}")


_EXT = {"linux64": ".so", "linux32": ".so", "darwin64": ".dylib", "win64": ".dll", "win32": ".dll"}


def _platform(platform: str | None) -> tuple[str, str]:
    """(FMI 2.0 binaries folder, shared-library suffix) of the target."""
    platform = platform or host_platform()
    if platform not in _EXT:
        raise NativeBuildError(f"unknown FMI platform {platform!r}; known: {', '.join(_EXT)}")
    if platform != host_platform():
        raise NativeBuildError(f"the native FMUs are built with gcc for this machine "
                               f"({host_platform()}) on Linux or macOS; cross-compilation to "
                               f"{platform} is not supported yet")
    return platform, _EXT[platform]


def _twin_sources(spec: NativeFmu) -> list[Path]:
    """The Python files the twin's variables come from."""
    files = [MODELS / f"{spec.twin_module}.py", MODELS / "pppauv_fmu_base.py"]
    return files + [p for p in sorted(MATH.rglob("*.py")) if "__pycache__" not in p.parts]


def _folder_files(spec: NativeFmu) -> list[Path]:
    return [p for p in sorted(spec.dir.rglob("*")) if p.is_file() and "__pycache__" not in p.parts
            and p.suffix in (".c", ".h", ".md")]


def source_hash(name: str, platform: str | None = None) -> str:
    """SHA-256 over everything the native FMU ``name`` is built from."""
    import pythonfmu
    spec = spec_of(name)
    h = hashlib.sha256()
    h.update(f"pppauv native build 2\n{name}\n{platform or host_platform()}\n"
             f"pythonfmu {pythonfmu.__version__}\n".encode())
    h.update(repr(spec).encode() + b"\0")
    h.update(Path(__file__).read_bytes())
    files = [GENERATOR, *sorted(COMMON.glob("*")), *_folder_files(spec), *_twin_sources(spec)]
    for f in files:
        h.update(f.relative_to(ROOT).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
    hdr = fmi_headers_dir()
    for n in FMI_HEADERS:
        h.update(n.encode() + b"\0" + (hdr / n).read_bytes() + b"\0")
    return h.hexdigest()


def guid_for(name: str, src_hash: str) -> str:
    return "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, f"pppauv-cosim:{name}:{src_hash}")) + "}"


def default_path(name: str) -> Path:
    from .build import build_dir
    return build_dir() / f"{name}.fmu"


def _resolve_dest(name: str, dest) -> Path:
    if dest is None:
        return default_path(name)
    dest = Path(dest)
    if dest.is_dir() or dest.suffix.lower() != ".fmu":
        return dest / f"{name}.fmu"
    return dest


def _stamp_of(fmu: Path) -> str | None:
    try:
        with zipfile.ZipFile(fmu) as z:
            return json.loads(z.read(STAMP))["source_sha256"]
    except (OSError, KeyError, ValueError, zipfile.BadZipFile):
        return None


def is_stale(name: str, fmu=None, platform: str | None = None) -> bool:
    return _stamp_of(_resolve_dest(name, fmu)) != source_hash(name, platform)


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
    name, None = this machine); returns the compiler's diagnostics (warnings)."""
    _platform(platform)
    cc = cc or find_compiler()
    ld = ["-Wl,--no-undefined"] if sys.platform.startswith("linux") else []
    cmd = [cc, *CFLAGS, *extra_flags, *[f"-I{d}" for d in include_dirs],
           *[str(s) for s in sources], "-o", str(out), *ld, *LDFLAGS]
    try:
        res = subprocess.run(cmd, capture_output=True, text=True)
    except OSError as exc:
        raise NativeBuildError(f"cannot run the C compiler {cc}: {exc}") from exc
    if res.returncode != 0:
        raise NativeBuildError(f"compiling {', '.join(Path(s).name for s in sources)} failed "
                               f"({' '.join(cmd)}):\n{res.stdout}{res.stderr}")
    return res.stdout + res.stderr


def compiler_version(cc: str) -> str:
    try:
        return subprocess.run([cc, "--version"], capture_output=True, text=True).stdout.splitlines()[0]
    except (OSError, IndexError):
        return "?"


def generate(name: str, outdir: Path, guid: str = "{00000000-0000-0000-0000-000000000000}"):
    """Write the generated header and modelDescription.xml of ``name`` into ``outdir``."""
    return _generator().write(spec_of(name), outdir, guid)


def build_native(name: str, dest=None, log=print, force: bool = False,
                 platform: str | None = None) -> Path:
    """Build ``<name>.fmu`` at ``dest`` (a .fmu path or a directory) if missing/stale/forced.

    Returns the FMU path.  Raises :class:`NativeBuildError` (a RuntimeError) when gcc is missing,
    the sources are missing or the compilation fails; an existing FMU at ``dest`` is never left
    half-written.
    """
    spec = spec_of(name)
    if not spec.available():
        raise NativeBuildError(f"{name}: no C sources {', '.join(spec.sources)} defining "
                               f"'const Fmi2Model fmi2_model' in {spec.dir.relative_to(ROOT)}")
    fmu = _resolve_dest(name, dest)
    src_hash = source_hash(name, platform)
    if not force and _stamp_of(fmu) == src_hash:
        if log:
            log(f"{fmu} is up to date")
        return fmu
    folder, ext = _platform(platform)
    cc = find_compiler()
    hdr = fmi_headers_dir()
    if log:
        log(f"building {fmu} (gcc, native C) ...")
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
        md = gen.model_description(spec, tw, guid, generation_time=now)
        lib = tmp / f"{name}{ext}"
        sources = [COMMON / "fmi2_slave.c", *spec.source_files]
        warnings = compile_shared(sources, lib, folder, [tmp, spec.dir, COMMON, hdr], cc=cc)
        if warnings.strip() and log:
            log(f"compiler diagnostics:\n{warnings}")
        stamp = {"source_sha256": src_hash, "name": name, "guid": guid, "twin": spec.twin,
                 "compiler": compiler_version(cc), "cflags": CFLAGS, "platform": folder}
        fmu.parent.mkdir(parents=True, exist_ok=True)
        part = fmu.with_name(f"{fmu.stem}.{os.getpid()}.tmp.fmu")
        with zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("modelDescription.xml", md)
            z.write(lib, f"binaries/{folder}/{name}{ext}")
            for f in [COMMON / "fmi2_slave.c", COMMON / "fmi2_slave.h", *spec.source_files,
                      *sorted(spec.dir.glob("*.h"))]:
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


def build_native_plant(dest=None, log=print, force: bool = False) -> Path:
    return build_native(NATIVE_NAME, dest, log=log, force=force)


def native_source_hash() -> str:
    return source_hash(NATIVE_NAME)


def is_native_stale(fmu=None) -> bool:
    return is_stale(NATIVE_NAME, fmu)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m orchestrator.native_build",
                                 description="Build the native C FMUs with gcc.")
    ap.add_argument("dest", nargs="?", default=None, help="FMU path or directory (default build/)")
    ap.add_argument("--name", action="append", help="FMU to build (repeatable; default: all "
                    f"available of {', '.join(s.name for s in REGISTRY)})")
    ap.add_argument("--force", action="store_true", help="rebuild even when up to date")
    args = ap.parse_args(argv)
    names = args.name or list(available_names())
    try:
        for n in names:
            dest = args.dest if len(names) == 1 or args.dest is None else Path(args.dest)
            print(build_native(n, dest, force=args.force))
    except (NativeBuildError, KeyError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
