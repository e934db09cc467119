"""The package installs like one (issue 14): a wheel built from this checkout, installed into a fresh
virtual environment, builds its FMUs into ./build of the current folder and runs a shipped scenario
from an unrelated folder; nothing named ``orchestrator`` or ``fmu_src`` lands at the top of
site-packages; ``python -m build`` leaves ``build/`` to the FMUs and prints no warning."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
pytest.importorskip("build")


def _env(**extra):
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "PPPAUV_BUILD_DIR", "PYTHONDONTWRITEBYTECODE")}
    env.update(extra)
    return env


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    out = tmp_path_factory.mktemp("dist")
    before = sorted(p.name for p in (ROOT / "build").glob("*")) if (ROOT / "build").is_dir() else []
    res = subprocess.run([sys.executable, "-m", "build", "--no-isolation", "--outdir", str(out), str(ROOT)],
                         capture_output=True, text=True, env=_env(), timeout=600)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    text = res.stdout + res.stderr
    warnings = [line for line in text.splitlines() if "warning" in line.lower()]
    assert not warnings, "python -m build warned:\n" + "\n".join(warnings[:20])
    after = sorted(p.name for p in (ROOT / "build").glob("*")) if (ROOT / "build").is_dir() else []
    # build/ holds the generated FMUs only; setuptools' folders (and our build lock) live elsewhere
    assert [n for n in after if not n.endswith(".fmu")] == [], after
    assert set(after) == set(before)
    wheels = list(out.glob("*.whl"))
    sdists = list(out.glob("*.tar.gz"))
    assert len(wheels) == 1 and len(sdists) == 1
    return wheels[0]


def test_wheel_contents(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names}
    assert tops == {"pppauv_cosim", wheel.name.split("-")[0] + "-" + wheel.name.split("-")[1] + ".dist-info"}
    for needed in ("pppauv_cosim/api.py", "pppauv_cosim/execution/master.py",
                   "pppauv_cosim/fmu_src/pppmath/envelope.py",
                   "pppauv_cosim/fmu_src/models/pppauv_pp_controller.py",
                   "pppauv_cosim/scenarios/formation.toml", "pppauv_cosim/scenarios/README.md",
                   "pppauv_cosim/docs/SPEC.md", "pppauv_cosim/docs/FMU-CONTRACT.md",
                   "pppauv_cosim/scenarios/scenario.schema.json"):
        assert needed in names, needed
    assert any(n.startswith("pppauv_cosim/fmu_src/native") and n.endswith(".c") for n in names)
    assert not any("__pycache__" in n for n in names)


@pytest.fixture(scope="module")
def venv(wheel, tmp_path_factory):
    """A fresh venv with the wheel installed (its dependencies come from this test's environment
    through a .pth line, so no download is needed)."""
    d = tmp_path_factory.mktemp("venv")
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(d)], check=True)
    py = d / "bin" / "python"
    res = subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "-q",
                          "--no-deps", str(wheel)], capture_output=True, text=True, env=_env())
    assert res.returncode == 0, res.stderr[-3000:]
    site = Path(subprocess.check_output([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                        text=True).strip())
    # the dependencies (numpy, fmpy, pythonfmu, ...) of this environment; not its .pth files, so
    # the editable install of the checkout stays invisible there
    (site / "zz_test_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    return d, site


def test_installed_package_runs_from_any_folder(venv, tmp_path):
    d, site = venv
    exe = d / "bin" / "pppauv-cosim"
    assert not (site / "orchestrator").exists() and not (site / "fmu_src").exists()
    assert (site / "pppauv_cosim").is_dir()
    work = tmp_path / "elsewhere"
    work.mkdir()
    cache = tmp_path / "cache"
    env = _env(XDG_CACHE_HOME=str(cache), HOME=str(tmp_path))
    where = subprocess.check_output([str(d / "bin" / "python"), "-c",
                                     "import pppauv_cosim; print(pppauv_cosim.__file__)"],
                                    cwd=work, env=env, text=True).strip()
    assert where.startswith(str(site)), where
    res = subprocess.run([str(exe), "build", "AuvPlant", "NativeAuvPlant"], cwd=work, env=env,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert sorted(p.name for p in (work / "build").glob("*.fmu")) == ["AuvPlant.fmu", "NativeAuvPlant.fmu"]
    assert not (site / "build").exists() and not (site / "pppauv_cosim" / "build").exists()
    res = subprocess.run([str(exe), "scenarios"], cwd=work, env=env, capture_output=True, text=True)
    assert res.returncode == 0 and "formation.toml" in res.stdout
    res = subprocess.run([str(exe), "init", "mine"], cwd=work, env=env, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert (work / "mine" / "formation.toml").is_file() and (work / "mine" / "README.md").is_file()
    res = subprocess.run([str(exe), "init", "mine"], cwd=work, env=env, capture_output=True, text=True)
    assert res.returncode == 2 and "exists already" in res.stderr
    res = subprocess.run([str(exe), "mine/formation.toml", "--stop", "10", "--quiet", "--no-postprocess",
                          "--out", "run1"], cwd=work, env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr
    status = json.loads((work / "run1" / "status.json").read_text())
    assert status["status"] == "ok"
    built = list(cache.rglob("PPController.fmu"))    # builtin: FMUs built on demand in the user cache
    assert built and all("site-packages" not in str(p) for p in built)
