"""`pppauv-cosim build`: builds into build/, only when sources changed."""
import json
import shutil
import zipfile

from pppauv_cosim.fmus import build


def test_build_only_when_stale(tmp_path, monkeypatch):
    monkeypatch.setenv("PPPAUV_BUILD_DIR", str(tmp_path))
    logs = []
    p = build.ensure_built(["OceanDisturbance"], log=logs.append)["OceanDisturbance"]
    assert p.exists() and logs[0].startswith("building") and logs[-1].lstrip().startswith("built")
    mtime = p.stat().st_mtime_ns
    build.ensure_built(["OceanDisturbance"], log=logs.append)
    assert "up to date" in logs[-1] and p.stat().st_mtime_ns == mtime
    # a stamp that no longer matches the sources makes the FMU stale
    tmp = tmp_path / "x.fmu"
    with zipfile.ZipFile(p) as zin, zipfile.ZipFile(tmp, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item)
            if item.filename == build.STAMP:
                data = json.dumps({"source_sha256": "0" * 64}).encode()
            zout.writestr(item, data)
    shutil.move(tmp, p)
    assert build.is_stale("OceanDisturbance", p)
    n = len(logs)
    build.ensure_built(["OceanDisturbance"], log=logs.append)
    assert logs[n].startswith("building") and not build.is_stale("OceanDisturbance", p)


def test_source_hash_follows_the_math_sources(tmp_path, monkeypatch):
    before = build.source_hash("AuvPlant")
    math_copy = tmp_path / "pppmath"
    shutil.copytree(build.MATH, math_copy, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(build, "MATH", math_copy)
    assert build.source_hash("AuvPlant") == before
    (math_copy / "vehicle.py").write_text((math_copy / "vehicle.py").read_text() + "\n# edit\n")
    assert build.source_hash("AuvPlant") != before


def test_bundled_modules_are_renamed_per_source_version(fmus):
    """Two FMU builds from different sources never share a Python module (pythonfmu imports by
    module name into one interpreter)."""
    with zipfile.ZipFile(fmus["PPController"]) as z:
        names = z.namelist()
        stamp = json.loads(z.read(build.STAMP))
    h = stamp["module_suffix"]
    assert f"resources/pppauv_pp_controller_{h}.py" in names
    assert any(n.startswith(f"resources/pppmath_{h}/") for n in names)
    assert not any(n.startswith("resources/pppmath/") for n in names)
