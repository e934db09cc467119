"""Helpers for the orchestrator tests: the tiny fixture FMUs of tests/fmus/ (built once per test
session with `pythonfmu build`), broken FMU files, and scenario writing."""
from __future__ import annotations

import re
import subprocess
import sys
import tempfile
import textwrap
import zipfile
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
ROOT_DIR = HERE.parent
SOURCES = HERE / "fmus"
FIXTURES = {  # model name -> unique module file
    "FixtureIntegrator": "fixture_integrator.py",
    "FixtureGain": "fixture_gain.py",
    "FixtureClock": "fixture_clock.py",
    "FixtureRaises": "fixture_raises.py",
    "FixtureNan": "fixture_nan.py",
    "FixtureHang": "fixture_hang.py",
    "FixtureCrash": "fixture_crash.py",
}
# extra modelDescription attributes (pythonfmu 0.7 writes no units or bounds)
ATTRS = {
    "FixtureIntegrator": {"u": {"unit": "m/s"}, "x": {"unit": "m"},
                          "x0": {"unit": "m", "min": "-100", "max": "100"}},
    "FixtureGain": {"u": {"unit": "m"}, "y": {"unit": "m/s"}, "k": {"min": "-10", "max": "10"}},
}
UNITS = ("m", "m/s")

_CACHE: dict = {}


def _postprocess(fmu: Path, attrs: dict, no_feedthrough: bool = False) -> None:
    with zipfile.ZipFile(fmu) as zf:
        items = [(i, zf.read(i.filename)) for i in zf.infolist()]
    out = []
    for info, data in items:
        if info.filename == "modelDescription.xml":
            xml = data.decode("utf-8")
            for var, at in attrs.items():
                extra = "".join(f' {k}="{v}"' for k, v in at.items())
                xml, n = re.subn(rf'(<ScalarVariable name="{re.escape(var)}"[^>]*>\s*<Real)',
                                 rf"\g<1>{extra}", xml, count=1)
                assert n == 1, (fmu, var)
            if no_feedthrough:
                xml = re.sub(r'<Unknown index="(\d+)"/>', r'<Unknown index="\1" dependencies=""/>', xml)
            units = "".join(f'<Unit name="{u}"/>' for u in UNITS)
            xml = xml.replace("<LogCategories>",
                              f"<UnitDefinitions>{units}</UnitDefinitions>\n\t<LogCategories>", 1)
            data = xml.encode("utf-8")
        out.append((info, data))
    tmp = fmu.with_suffix(".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        for info, data in out:
            zf.writestr(info.filename, data)
    tmp.replace(fmu)


def build_fixture_fmus() -> dict:
    """{model name: Path} of the fixture FMUs, built once per process (in parallel)."""
    if _CACHE:
        return dict(_CACHE)
    out = Path(tempfile.mkdtemp(prefix="pppauv-fixture-fmus-"))
    procs = {}
    for model, src in FIXTURES.items():
        procs[model] = subprocess.Popen(
            [sys.executable, "-m", "pythonfmu", "build", "-f", str(SOURCES / src), "-d", str(out)],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, cwd=out)
    for model, p in procs.items():
        text, _ = p.communicate(timeout=120)
        if p.returncode != 0:
            raise RuntimeError(f"building {model} failed:\n{text.decode(errors='replace')}")
    for model in FIXTURES:
        path = out / f"{model}.fmu"
        assert path.exists(), path
        if model in ATTRS:
            _postprocess(path, ATTRS[model])
        _CACHE[model] = path
    # the clock with its outputs declared without direct feedthrough (dependencies="")
    noft = out / "FixtureClockNoFT.fmu"
    noft.write_bytes(_CACHE["FixtureClock"].read_bytes())
    _postprocess(noft, {}, no_feedthrough=True)
    _CACHE["FixtureClockNoFT"] = noft
    return dict(_CACHE)


@pytest.fixture(scope="session")
def fixture_fmus():
    return build_fixture_fmus()


def bad_fmus(folder: Path, good: Path) -> dict:
    """Broken FMU files next to each other: notzip, nomd, corrupt, nobinary."""
    folder.mkdir(parents=True, exist_ok=True)
    p = {}
    p["notzip"] = folder / "notzip.fmu"
    p["notzip"].write_text("this is not an FMU\n")
    p["nomd"] = folder / "nomd.fmu"
    with zipfile.ZipFile(p["nomd"], "w") as zf:
        zf.writestr("resources/readme.txt", "no model description here")
    p["corrupt"] = folder / "corrupt.fmu"
    data = bytearray(good.read_bytes())
    with zipfile.ZipFile(good) as zf:
        info = zf.getinfo("modelDescription.xml")
        start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)
    for i in range(start, min(start + 200, len(data))):   # clobber the compressed XML
        data[i] ^= 0x5A
    p["corrupt"].write_bytes(bytes(data))
    p["nobinary"] = folder / "nobinary.fmu"
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(p["nobinary"], "w") as dst:
        for info in src.infolist():
            if not info.filename.startswith("binaries/linux64/"):
                dst.writestr(info.filename, src.read(info.filename))
    return p


def write(tmp_path: Path, text: str, name: str = "scenario.toml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text).lstrip())
    return path


def loop_toml(fx: dict, runs: Path, extra: str = "", sim: str = "") -> str:
    """Integrator plant x' = u with a gain controller u = k*x (k = -2), h = 0.1, 1 s."""
    return textwrap.dedent(f"""
        [simulation]
        stop = 1.0
        step = 0.1
        output_interval = 0.1
        {sim}

        [fmus]
        gain = "{fx['FixtureGain']}"
        integ = "{fx['FixtureIntegrator']}"

        [instances.ctrl]
        fmu = "gain"
        parameters = {{ k = -2.0 }}

        [instances.plant]
        fmu = "integ"
        parameters = {{ x0 = 1.0 }}

        [[connections]]
        from = "plant.x"
        to = "ctrl.u"

        [[connections]]
        from = "ctrl.y"
        to = "plant.u"

        [outputs]
        directory = "{runs}"
        """) + textwrap.dedent(extra)
