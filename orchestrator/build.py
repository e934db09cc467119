"""`pppauv-cosim build`: build the four FMUs from fmu_src/ into build/ (issue 2).

* ``BUILTIN_FMUS`` -- the built-in FMU names.
* ``build_dir()`` -- where FMUs are written: ``$PPPAUV_BUILD_DIR``, else ``<repo>/build``.
* ``ensure_built(names=None, force=False, log=print) -> dict[str, Path]`` -- builds the named FMUs
  when missing or stale (a SHA-256 over their sources and the pythonfmu version, stored in the
  FMU as ``resources/pppauv_build.json``) and returns their paths.
* ``builtin_path(name)`` -- ``ensure_built([name])[name]``.

Each FMU is built in a child interpreter (``python -m orchestrator.build --one NAME OUT``) so that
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

ROOT = Path(__file__).resolve().parents[1]
FMU_SRC = ROOT / "fmu_src"
MODELS = FMU_SRC / "models"
MATH = FMU_SRC / "pppmath"

#: name -> model script (module names are unique: pythonfmu shares modules per process)
BUILTIN_FMUS = {
    "AuvPlant": "pppauv_auv_plant.py",
    "PPController": "pppauv_pp_controller.py",
    "FormationReference": "pppauv_formation_reference.py",
    "OceanDisturbance": "pppauv_ocean_disturbance.py",
}
_COMMON = ["pppauv_fmu_base.py"]
STAMP = "resources/pppauv_build.json"


def build_dir() -> Path:
    env = os.environ.get("PPPAUV_BUILD_DIR")
    return Path(env) if env else ROOT / "build"


def _sources(name: str) -> list[Path]:
    files = [MODELS / BUILTIN_FMUS[name]] + [MODELS / c for c in _COMMON]
    files += sorted(p for p in MATH.rglob("*.py") if "__pycache__" not in p.parts)
    return files


def source_hash(name: str) -> str:
    """SHA-256 over the FMU's sources (paths and contents) and the pythonfmu version."""
    import pythonfmu
    h = hashlib.sha256()
    h.update(f"pythonfmu {pythonfmu.__version__}\n".encode())
    h.update(Path(__file__).read_bytes())
    for f in _sources(name):
        h.update(str(f.relative_to(FMU_SRC)).encode() + b"\0" + f.read_bytes() + b"\0")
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


def ensure_built(names=None, force: bool = False, log=print) -> dict[str, Path]:
    """Build the named built-in FMUs (all by default) if missing, stale or ``force``; return paths."""
    names = list(BUILTIN_FMUS) if names is None else list(names)
    out = build_dir()
    out.mkdir(parents=True, exist_ok=True)
    paths = {}
    for name in names:
        if name not in BUILTIN_FMUS:
            raise KeyError(f"unknown built-in FMU {name!r}; known: {', '.join(BUILTIN_FMUS)}")
        fmu = out / f"{name}.fmu"
        if force or is_stale(name, fmu):
            if log:
                log(f"building {fmu} ...")
            cmd = [sys.executable, "-m", "orchestrator.build", "--one", name, str(fmu)]
            env = dict(os.environ)
            env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in [env.get("PYTHONPATH")] if p])
            res = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=str(ROOT))
            if res.returncode != 0:
                raise RuntimeError(f"building {name} failed:\n{res.stdout}{res.stderr}")
        elif log:
            log(f"{fmu} is up to date")
        paths[name] = fmu
    return paths


def builtin_path(name: str) -> Path:
    return ensure_built([name], log=None)[name]


def _build_one(name: str, dest: Path) -> None:
    """Child-process worker: run the pythonfmu builder and stamp the FMU."""
    from pythonfmu.builder import FmuBuilder
    sys.path.insert(0, str(FMU_SRC))   # so the builder can import `pppmath` and the base
    sys.path.insert(0, str(MODELS))
    tmp = dest.with_name(dest.name + ".tmp")
    tmp.parent.mkdir(parents=True, exist_ok=True)
    if tmp.exists():
        tmp.unlink()
    built = FmuBuilder.build_FMU(
        MODELS / BUILTIN_FMUS[name], dest=tmp.parent / (name + ".tmp.fmu"),
        project_files=[MATH] + [MODELS / c for c in _COMMON],
        canGetAndSetFMUstate=True, canSerializeFMUstate=True, needsExecutionTool=True,
    )
    stamp = {"source_sha256": source_hash(name), "name": name}
    with zipfile.ZipFile(built, "a") as z:
        z.writestr(STAMP, json.dumps(stamp, indent=1))
    os.replace(built, dest)     # atomic: a crash never leaves a half-written FMU at dest


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="pppauv-cosim build",
                                 description="Build the built-in FMUs into build/ (only when stale).")
    ap.add_argument("names", nargs="*", help=f"FMUs to build (default: all of {', '.join(BUILTIN_FMUS)})")
    ap.add_argument("--force", action="store_true", help="rebuild even when up to date")
    ap.add_argument("--one", nargs=2, metavar=("NAME", "DEST"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.one:
        _build_one(args.one[0], Path(args.one[1]))
        return 0
    try:
        paths = ensure_built(args.names or None, force=args.force)
    except (KeyError, RuntimeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    for p in paths.values():
        print(p)
    return 0


if __name__ == "__main__":
    sys.exit(main())
