"""The first run of a scenario builds only the FMUs it uses, for this machine's platform only,
and says on screen what it builds and how long each build takes."""
from __future__ import annotations

import json
import zipfile
from pathlib import Path

from pppauv_cosim.fmus import build as B
from pppauv_cosim.fmus import native_build as nb
from pppauv_cosim.fmus import platforms as P

ROOT = Path(__file__).resolve().parents[1]


def test_a_native_scenario_asks_for_its_own_fmus_only(monkeypatch):
    from pppauv_cosim.api import setup

    asked = []
    real = B.ensure_built

    def spy(names=None, **kw):
        asked.append((sorted(names), kw.get("platforms")))
        return real(names=names, **kw)

    monkeypatch.setattr(B, "ensure_built", spy)
    setup(ROOT / "scenarios" / "formation_native.toml")
    assert asked == [(["NativeAuvPlant", "NativeFormationReference", "NativeOceanDisturbance",
                       "NativePPController"], None)]          # no FMI 3.0 build, no pythonfmu


def test_default_build_is_this_platform_only_and_says_what_and_how_long(tmp_path):
    logs = []
    paths = B.ensure_built(names=["NativeOceanDisturbance"], out=tmp_path, log=logs.append)
    fmu = paths["NativeOceanDisturbance"]
    host = P.host_platform()
    assert P.fmu_platforms(fmu) == [host]
    with zipfile.ZipFile(fmu) as z:
        assert json.loads(z.read(nb.STAMP))["platforms"] == [host]
    assert logs[0] == (f"building 1 FMU into {tmp_path} ({host}; once, until their sources "
                       "change): NativeOceanDisturbance")
    assert logs[-1].startswith("  built NativeOceanDisturbance.fmu in ") and logs[-1].endswith(" s")
    logs.clear()
    assert B.ensure_built(names=["NativeOceanDisturbance"], out=tmp_path, log=logs.append) == paths
    assert logs == [f"{fmu} is up to date"]
