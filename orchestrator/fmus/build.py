"""`pppauv-cosim build`: build the four FMUs from fmu_src/ into build/ (issue 2).

* ``BUILTIN_FMUS`` -- the built-in FMU names.
* ``build_dir()`` -- where ``builtin:NAME`` FMUs are built on demand and found:
  ``$PPPAUV_BUILD_DIR``; else, in a source checkout, ``<checkout>/build`` (the design card's
  ``build/``); else the user cache folder (``platformdirs.user_cache_dir("pppauv-cosim")``,
  ``/fmus-<version>``) -- never site-packages. ``pppauv-cosim build`` itself writes into
  ``./build`` of the current folder (``--out DIR`` to choose).
* ``ensure_built(names=None, force=False, log=print) -> dict[str, Path]`` -- builds the named FMUs
  when missing or stale (a SHA-256 over their sources and the pythonfmu version, stored in the
  FMU as ``resources/pppauv_build.json``) and returns their paths.  The hash is recomputed only
  when a source's stat stamp changed (:mod:`pppauv_cosim.fmus.stamps`), and FMUs that are all up
  to date are returned without taking the build lock: the check of every run costs ~1 ms.
* ``builtin_path(name)`` -- ``ensure_built([name])[name]``.
* ``NATIVE_FMUS`` also names the FMI 3.0 Co-Simulation build of every native FMU: ``NativeX@3``
  (``builtin:NativeX@3`` in a scenario), file ``NativeX.fmi3.fmu`` beside ``NativeX.fmu``.
* ``ensure_built(..., platforms="linux64,win64")`` -- the binary platforms of the native (C) FMUs
  (default: this machine's only; win64 when named, orchestrator/fmus/platforms.py);
  the pythonfmu FMUs carry the binaries pythonfmu ships.

Each FMU is built in a child interpreter (``python -m pppauv_cosim.fmus.build --one NAME OUT``) so that
the model modules the pythonfmu builder imports never end up in the calling process.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

from .sources import FMU_SRC, PKG, build_dir, source_checkout  # noqa: F401 (re-exported)

MODELS = FMU_SRC / "models"
MATH = FMU_SRC / "pppmath"

#: name -> model script (module names are unique: pythonfmu shares modules per process)
BUILTIN_FMUS = {
    "AuvPlant": "pppauv_auv_plant.py",
    "PPController": "pppauv_pp_controller.py",
    "FormationReference": "pppauv_formation_reference.py",
    "OceanDisturbance": "pppauv_ocean_disturbance.py",
    "AcousticLink": "pppauv_acoustic_link.py",
    "FollowerReference": "pppauv_follower_reference.py",
}
#: built-ins that are not pythonfmu FMUs: compiled from C by pppauv_cosim.fmus.native_build (its
#: registry; an entry counts once its C sources exist)
from .native_build import available_names as _native_names  # noqa: E402

NATIVE_FMUS = _native_names((2, 3))
_COMMON = ["pppauv_fmu_base.py"]
STAMP = "resources/pppauv_build.json"


def _math_files() -> list[tuple[str, Path]]:
    return [("pppmath/" + p.relative_to(MATH).as_posix(), p)
            for p in sorted(MATH.rglob("*.py")) if "__pycache__" not in p.parts]


def _sources(name: str) -> list[tuple[str, Path]]:
    """(label, path) of every source the FMU bundles."""
    files = [(f"models/{f}", MODELS / f) for f in [BUILTIN_FMUS[name]] + _COMMON]
    return files + _math_files()


def source_hash(name: str) -> str:
    """SHA-256 over the FMU's sources (paths and contents) and the pythonfmu version; computed
    when one of them changed since the last call (stat stamps, :mod:`pppauv_cosim.fmus.stamps`)."""
    from . import stamps
    from .native_build import pythonfmu_files

    files = [Path(__file__)] + [f for _, f in _sources(name)] + pythonfmu_files()
    labels = "\n".join(label for label, _ in _sources(name))
    return stamps.remembered("pythonfmu-source", f"{name}\0{FMU_SRC}", files,
                             lambda: _compute_source_hash(name), labels)


def _compute_source_hash(name: str) -> str:
    import pythonfmu
    h = hashlib.sha256()
    h.update(f"pythonfmu {pythonfmu.__version__}\n".encode())
    h.update(Path(__file__).read_bytes())
    for label, f in _sources(name):
        h.update(label.encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()


def _stamp_of(fmu: Path) -> str | None:
    try:
        with zipfile.ZipFile(fmu) as z:
            return json.loads(z.read(STAMP))["source_sha256"]
    except (OSError, KeyError, ValueError, zipfile.BadZipFile):
        return None


def is_stale(name: str, fmu: Path | None = None) -> bool:
    fmu = fmu or build_dir() / f"{name}.fmu"
    return _stamp_of(fmu) != source_hash(name)


def ensure_built(names=None, force: bool = False, log=print, out=None,
                 platforms=None) -> dict[str, Path]:
    """Build the named built-in FMUs if missing, stale or ``force``; return their paths.

    ``out``: the folder (default :func:`build_dir`, where ``builtin:`` FMUs are looked up).

    ``names=None``: the four pythonfmu FMUs (what scenarios use by default). The native C FMUs
    (``NATIVE_FMUS``: NativeAuvPlant, NativeFormationReference, ...) are built when named
    (``pppauv-cosim build`` names them too).
    """
    names = list(BUILTIN_FMUS) if names is None else list(names)
    out = Path(out) if out is not None else build_dir()
    out.mkdir(parents=True, exist_ok=True)
    if not force:
        fresh = _all_up_to_date(names, out, platforms)
        if fresh is not None:
            if log:
                for p in fresh.values():
                    log(f"{p} is up to date")
            return fresh
    with _build_lock(out):
        return _ensure_built(names, out, force, log, platforms)


def _stale(names, out, platforms) -> list:
    """The named FMUs that a build would (re)build now."""
    from . import native_build as nb

    todo = []
    for name in names:
        if name in NATIVE_FMUS:
            if nb.is_stale(name, out / nb.file_name(name), platforms):
                todo.append(name)
        elif name in BUILTIN_FMUS and is_stale(name, out / f"{name}.fmu"):
            todo.append(name)
    return todo


def _all_up_to_date(names, out, platforms) -> dict[str, Path] | None:
    """The paths when every named FMU is up to date, else None; checked without the build lock
    (every build replaces its FMU atomically, so an FMU is never seen half-written; a stale or
    unknown one goes the locked way, which checks again)."""
    from . import native_build as nb

    paths = {}
    for name in names:
        fmu = out / (nb.file_name(name) if name in NATIVE_FMUS else f"{name}.fmu")
        if name in NATIVE_FMUS:
            if not nb.spec_of(name).available() or nb.is_stale(name, fmu, platforms):
                return None
        elif name not in BUILTIN_FMUS or is_stale(name, fmu):
            return None
        paths[name] = fmu
    return paths


class _build_lock:
    """An exclusive lock per build folder: concurrent runs (sweeps, parallel tests) build each FMU
    once and never read a half-written one. The lock file lives in the user cache folder
    (``<user cache>/pppauv-cosim/locks/build-<hash of the folder>.lock``, filelock), so the build
    folder holds nothing but FMUs."""

    def __init__(self, folder: Path):
        import hashlib as _h

        from filelock import FileLock
        from platformdirs import user_cache_dir

        key = _h.sha256(str(Path(folder).resolve()).encode()).hexdigest()[:16]
        locks = Path(user_cache_dir("pppauv-cosim")) / "locks"
        locks.mkdir(parents=True, exist_ok=True, mode=0o700)
        self.path = locks / f"build-{key}.lock"
        self._lock = FileLock(str(self.path))

    def __enter__(self):
        self._lock.acquire()
        return self

    def __exit__(self, *exc):
        self._lock.release()


def _ensure_built(names, out, force, log, platforms=None) -> dict[str, Path]:
    import time

    from .platforms import resolve

    todo = list(names) if force else _stale(names, out, platforms)
    if log and todo:
        log(f"building {len(todo)} FMU{'s' if len(todo) > 1 else ''} into {out} "
            f"({', '.join(resolve(platforms))}; once, until their sources change): "
            + ", ".join(todo))
    t_all = time.perf_counter()
    paths = {}
    for name in names:
        t0 = time.perf_counter()
        if name in NATIVE_FMUS:
            from .native_build import build_native, file_name
            paths[name] = build_native(name, out / file_name(name), log=log, force=force,
                                       platforms=platforms)
            if log and name in todo:
                log(f"  built {paths[name].name} in {time.perf_counter() - t0:.1f} s")
            continue
        if name not in BUILTIN_FMUS:
            known = ", ".join(list(BUILTIN_FMUS) + list(NATIVE_FMUS))
            raise KeyError(f"unknown built-in FMU {name!r}; known: {known}")
        fmu = out / f"{name}.fmu"
        if force or is_stale(name, fmu):
            if log:
                log(f"building {fmu} ...")
            cmd = [sys.executable, "-m", "pppauv_cosim.fmus.build", "--one", name, str(fmu)]
            res = subprocess.run(cmd, capture_output=True, text=True)
            if res.returncode != 0:
                raise RuntimeError(f"building {name} failed:\n{res.stdout}{res.stderr}")
            if log:
                log(f"  built {fmu.name} in {time.perf_counter() - t0:.1f} s")
        elif log:
            log(f"{fmu} is up to date")
        paths[name] = fmu
    if log and len(todo) > 1:
        log(f"built {len(todo)} FMUs in {time.perf_counter() - t_all:.1f} s")
    return paths


def builtin_path(name: str) -> Path:
    return ensure_built([name], log=None)[name]


def _common_hash() -> str:
    """Hash of the code every FMU bundles (pppmath + the slave base): names the bundled modules."""
    h = hashlib.sha256()
    for label, f in [(f"models/{c}", MODELS / c) for c in _COMMON] + _math_files():
        h.update(label.encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()[:10]


def _build_one(name: str, dest: Path) -> None:
    """Child-process worker: run the pythonfmu builder and stamp the FMU.

    pythonfmu imports every model by module name into the host's single interpreter, so two FMUs
    that bundle different versions of the same module would silently share the first one loaded.
    The bundled modules are therefore renamed with a hash of their sources:
    ``pppmath`` -> ``pppmath_<h>``, ``pppauv_fmu_base`` -> ``pppauv_fmu_base_<h>`` and the model
    script ``pppauv_x`` -> ``pppauv_x_<h>`` (the modelIdentifier stays the class name).
    """
    import re
    import shutil
    import tempfile
    from pythonfmu.builder import FmuBuilder
    h = _common_hash()
    tmp_src = Path(tempfile.mkdtemp(prefix="pppauv_build_"))
    try:
        math_dst = tmp_src / f"pppmath_{h}"
        shutil.copytree(MATH, math_dst, ignore=shutil.ignore_patterns("__pycache__"))
        rename = {"pppmath": f"pppmath_{h}"}
        for c in _COMMON:
            rename[Path(c).stem] = f"{Path(c).stem}_{h}"
        pattern = re.compile(r"\b(" + "|".join(map(re.escape, rename)) + r")\b")
        project = [math_dst]
        for c in _COMMON:
            text = pattern.sub(lambda m: rename[m.group(1)], (MODELS / c).read_text())
            dst = tmp_src / f"{Path(c).stem}_{h}.py"
            dst.write_text(text)
            project.append(dst)
        script = MODELS / BUILTIN_FMUS[name]
        script_dst = tmp_src / f"{script.stem}_{h}.py"
        script_dst.write_text(pattern.sub(lambda m: rename[m.group(1)], script.read_text()))
        sys.path.insert(0, str(tmp_src))   # so the builder can import the renamed modules
        tmp = dest.with_name(f"{name}.{os.getpid()}.tmp.fmu")
        tmp.parent.mkdir(parents=True, exist_ok=True)
        if tmp.exists():
            tmp.unlink()
        built = FmuBuilder.build_FMU(
            script_dst, dest=tmp, project_files=project,
            canGetAndSetFMUstate=True, canSerializeFMUstate=True, needsExecutionTool=True,
        )
        stamp = {"source_sha256": source_hash(name), "name": name, "module_suffix": h}
        with zipfile.ZipFile(built, "a") as z:
            z.writestr(STAMP, json.dumps(stamp, indent=1))
        os.replace(built, dest)     # atomic: a crash never leaves a half-written FMU at dest
    finally:
        shutil.rmtree(tmp_src, ignore_errors=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="pppauv-cosim build",
                                 description="Build the built-in FMUs into ./build (only when stale).")
    ap.add_argument("names", nargs="*", help="FMUs to build (default: all of "
                    f"{', '.join(list(BUILTIN_FMUS) + list(NATIVE_FMUS))})")
    ap.add_argument("--force", action="store_true", help="rebuild even when up to date")
    ap.add_argument("--out", metavar="DIR", default=None,
                    help="folder to write the FMUs into (default: ./build of the current folder)")
    ap.add_argument("--platforms", default=None, help="binary platforms of the native FMUs, e.g. "
                    "linux64,win64 (default: this machine's platform only)")
    ap.add_argument("--one", nargs=2, metavar=("NAME", "DEST"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.one:
        _build_one(args.one[0], Path(args.one[1]))
        return 0
    known = list(BUILTIN_FMUS) + list(NATIVE_FMUS)
    unknown = [n for n in args.names if n not in known]
    if unknown:
        print(f"pppauv-cosim build: unknown built-in FMU {unknown[0]!r}; known: {', '.join(known)}",
              file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else Path.cwd() / "build"
    try:
        paths = ensure_built(args.names or known, force=args.force, out=out,
                             platforms=args.platforms)
    except (KeyError, RuntimeError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"pppauv-cosim build: {msg}", file=sys.stderr)
        return 1
    from .platforms import fmu_platforms
    for p in paths.values():
        print(f"{p} ({', '.join(fmu_platforms(p))})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
