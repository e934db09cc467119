"""Build the native (C) plant FMU ``NativeAuvPlant`` from fmu_src/native/plant/ with gcc (issue 4).

* ``build_native_plant(dest=None, log=print, force=False) -> Path`` -- compile
  ``fmu_src/native/plant/auv_plant.c`` with ``gcc -shared -fPIC -O2`` against the FMI 2.0 headers
  of the installed fmpy (``<fmpy>/c-code``) and zip ``modelDescription.xml``,
  ``binaries/<platform>/NativeAuvPlant.so``, ``sources/`` (the C source and the generated header)
  and a build stamp; only when the FMU is missing, stale or ``force``.  ``dest`` is the .fmu path
  or a directory (default: ``orchestrator.build.build_dir()/NativeAuvPlant.fmu``).
* ``native_source_hash()`` / ``is_native_stale(fmu)`` -- the SHA-256 over the C source, the
  variable table and its generator, this file (compiler flags) and the FMI headers, stored in the
  FMU as ``resources/pppauv_build.json`` exactly like orchestrator/build.py does.
* ``NativeBuildError`` -- raised with a one-line reason (gcc missing, compile error, platform).

Command line: ``python -m orchestrator.native_build [--force] [DEST]``.

The compiler is ``gcc`` on PATH (``$PPPAUV_CC`` overrides it).  ``-ffp-contract=off`` keeps gcc
from fusing multiply-adds, so the C code rounds every operation as vehicle.py does in Python.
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
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NATIVE_SRC = ROOT / "fmu_src" / "native" / "plant"
C_SOURCE = NATIVE_SRC / "auv_plant.c"
GENERATOR = NATIVE_SRC / "generate.py"
README = NATIVE_SRC / "README.md"
NATIVE_NAME = "NativeAuvPlant"
STAMP = "resources/pppauv_build.json"
FMI_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")

#: gcc flags; -ffp-contract=off: no FMA (same rounding as Python), no sin/cos -> sincos fusion
CFLAGS = ["-shared", "-fPIC", "-O2", "-std=c99", "-Wall", "-Wextra", "-ffp-contract=off",
          "-fno-builtin-sin", "-fno-builtin-cos", "-fvisibility=hidden"]
LDFLAGS = ["-lm"]


class NativeBuildError(RuntimeError):
    """The native plant could not be built (the message says why and what to do)."""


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
    """fmu_src/native/plant/generate.py as a module (loaded by path: native/ is data)."""
    spec = importlib.util.spec_from_file_location("_pppauv_native_plant_generate", GENERATOR)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod    # dataclasses need the module registered
    try:
        spec.loader.exec_module(mod)
    finally:
        sys.modules.pop(spec.name, None)
    return mod


def _platform() -> tuple[str, str]:
    """(FMI 2.0 binaries folder, shared-library suffix) of this machine."""
    is64 = sys.maxsize > 2 ** 32
    if sys.platform.startswith("linux"):
        return ("linux64" if is64 else "linux32"), ".so"
    if sys.platform == "darwin":
        return ("darwin64" if is64 else "darwin32"), ".dylib"
    raise NativeBuildError(f"the native plant is built with gcc on Linux or macOS only, "
                           f"not on {sys.platform!r}")


def native_source_hash() -> str:
    """SHA-256 over everything the NativeAuvPlant FMU is built from."""
    gen = _generator()
    h = hashlib.sha256()
    h.update(b"NativeAuvPlant build 1\n")
    h.update(Path(__file__).read_bytes())
    for f in (C_SOURCE, GENERATOR):
        h.update(f.name.encode() + b"\0" + f.read_bytes() + b"\0")
    h.update(gen.table_text().encode() + b"\0")
    hdr = fmi_headers_dir()
    for name in FMI_HEADERS:
        h.update(name.encode() + b"\0" + (hdr / name).read_bytes() + b"\0")
    return h.hexdigest()


def guid_for(source_hash: str) -> str:
    return "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, f"pppauv-cosim:{NATIVE_NAME}:{source_hash}")) + "}"


def default_path() -> Path:
    from .build import build_dir
    return build_dir() / f"{NATIVE_NAME}.fmu"


def _resolve_dest(dest) -> Path:
    if dest is None:
        return default_path()
    dest = Path(dest)
    if dest.is_dir() or dest.suffix.lower() != ".fmu":
        return dest / f"{NATIVE_NAME}.fmu"
    return dest


def _stamp_of(fmu: Path) -> str | None:
    try:
        with zipfile.ZipFile(fmu) as z:
            return json.loads(z.read(STAMP))["source_sha256"]
    except (OSError, KeyError, ValueError, zipfile.BadZipFile):
        return None


def is_native_stale(fmu=None) -> bool:
    return _stamp_of(_resolve_dest(fmu)) != native_source_hash()


def find_compiler() -> str:
    cc = os.environ.get("PPPAUV_CC") or "gcc"
    path = shutil.which(cc)
    if path is None:
        raise NativeBuildError(
            f"C compiler '{cc}' not found on PATH: the native plant {NATIVE_NAME} is compiled from "
            f"{C_SOURCE.relative_to(ROOT)} at build time. Install gcc (e.g. `apt-get install gcc`) "
            "or point $PPPAUV_CC at a C compiler; the pythonfmu AuvPlant does not need it.")
    return path


def compile_shared_library(out: Path, include_dirs, cc: str | None = None,
                           extra_flags=()) -> str:
    """Compile auv_plant.c into ``out``; returns the compiler's diagnostics (warnings)."""
    cc = cc or find_compiler()
    cmd = [cc, *CFLAGS, *extra_flags, *[f"-I{d}" for d in include_dirs], str(C_SOURCE),
           "-o", str(out), *LDFLAGS]
    try:
        res = subprocess.run(cmd, capture_output=True, text=True)
    except OSError as exc:
        raise NativeBuildError(f"cannot run the C compiler {cc}: {exc}") from exc
    if res.returncode != 0:
        raise NativeBuildError(f"compiling {C_SOURCE.name} failed ({' '.join(cmd)}):\n"
                               f"{res.stdout}{res.stderr}")
    return res.stdout + res.stderr


def compiler_version(cc: str) -> str:
    try:
        return subprocess.run([cc, "--version"], capture_output=True, text=True).stdout.splitlines()[0]
    except (OSError, IndexError):
        return "?"


def build_native_plant(dest: Path | None = None, log=print, force: bool = False) -> Path:
    """Build ``NativeAuvPlant.fmu`` at ``dest`` (a .fmu path or a directory) if missing/stale/forced.

    Returns the FMU path.  Raises :class:`NativeBuildError` (a RuntimeError) when gcc is missing or
    the compilation fails; an existing FMU at ``dest`` is never left half-written.
    """
    fmu = _resolve_dest(dest)
    src_hash = native_source_hash()
    if not force and _stamp_of(fmu) == src_hash:
        if log:
            log(f"{fmu} is up to date")
        return fmu
    folder, ext = _platform()
    cc = find_compiler()
    hdr = fmi_headers_dir()
    if log:
        log(f"building {fmu} (gcc, native C) ...")
    gen = _generator()
    guid = guid_for(src_hash)
    now = _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat().replace("+00:00", "Z")
    tmp = Path(tempfile.mkdtemp(prefix="pppauv_native_"))
    try:
        header = gen.c_header(guid)
        (tmp / "auv_plant_vars.h").write_text(header)
        md = gen.model_description(guid, generation_time=now)
        lib = tmp / f"{NATIVE_NAME}{ext}"
        warnings = compile_shared_library(lib, [tmp, hdr], cc=cc)
        if warnings.strip() and log:
            log(f"compiler diagnostics:\n{warnings}")
        stamp = {"source_sha256": src_hash, "name": NATIVE_NAME, "guid": guid,
                 "compiler": compiler_version(cc), "cflags": CFLAGS, "platform": folder}
        fmu.parent.mkdir(parents=True, exist_ok=True)
        part = fmu.with_name(fmu.stem + ".tmp.fmu")
        with zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("modelDescription.xml", md)
            z.write(lib, f"binaries/{folder}/{NATIVE_NAME}{ext}")
            z.write(C_SOURCE, "sources/auv_plant.c")
            z.writestr("sources/auv_plant_vars.h", header)
            if README.is_file():
                z.write(README, "documentation/README.md")
            z.writestr(STAMP, json.dumps(stamp, indent=1))
        os.replace(part, fmu)    # atomic: a failed build never leaves a half-written FMU at dest
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return fmu


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m orchestrator.native_build",
                                 description=f"Build {NATIVE_NAME}.fmu (the C plant) with gcc.")
    ap.add_argument("dest", nargs="?", default=None, help="FMU path or directory (default build/)")
    ap.add_argument("--force", action="store_true", help="rebuild even when up to date")
    args = ap.parse_args(argv)
    try:
        print(build_native_plant(args.dest, force=args.force))
    except NativeBuildError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
