"""pppauv_cosim.execution.fastloop (issue 5): the compiled Gauss-Seidel / Jacobi make the generic
algorithms' calls -- bit-identical results, the same failure reports, and a fallback for
multi-rate systems."""
import json

import numpy as np
import pytest

from cosim_util import fixture_fmus  # noqa: F401
from pppauv_cosim.execution import fastloop
from pathlib import Path

from pppauv_cosim.execution import master as M
from pppauv_cosim.execution.run import run_scenario
from test_master import H, N, chain_toml, failing_toml, run

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def compiled(monkeypatch):
    """Make run_scenario use the compiled algorithms (the hook described in fastloop)."""
    made = []

    def factory(cls):
        def make():
            a = cls()
            made.append(a)
            return a
        return make

    for name, cls in fastloop.ALGORITHMS.items():
        monkeypatch.setitem(M.ALGORITHMS, name, factory(cls))
    return made


def _same(a, b):
    assert sorted(a) == sorted(b)
    for k in a:
        assert np.array_equal(np.asarray(a[k]), np.asarray(b[k])), k


@pytest.mark.parametrize("algo", ["gauss-seidel", "jacobi"])
def test_formation_is_bit_identical(fmus, tmp_path, algo, monkeypatch):
    ov = ["simulation.stop=2", "formation.followers=1", f"simulation.algorithm={algo}"]
    scen = ROOT / "scenarios" / "formation.toml"
    ref = run_scenario(scen, ov, out_dir=tmp_path / "ref", postprocess=False)
    for name, cls in fastloop.ALGORITHMS.items():
        monkeypatch.setitem(M.ALGORITHMS, name, cls)
    got = run_scenario(scen, ov, out_dir=tmp_path / "got", postprocess=False)
    assert ref.status == got.status == "ok"
    _same(ref.series, got.series)


def test_compiled_source_and_fallback(tmp_path, fixture_fmus, compiled):
    r = run(tmp_path, chain_toml(fixture_fmus, tmp_path / "runs"))
    assert r.status == "ok" and compiled[-1].source and "def step(m, t):" in compiled[-1].source
    multi = chain_toml(fixture_fmus, tmp_path / "runs", "").replace(
        '[instances.dst]\nfmu = "clock"', '[instances.dst]\nfmu = "clock"\nrate = 3')
    r = run(tmp_path, multi, ["outputs.signals=['dst.calls', 'dst.h', 'src.calls']"])
    assert r.status == "ok" and compiled[-1].source is None       # multi-rate: generic path
    assert list(r.series["dst.calls"]) == [0, 1, 1, 1, 2, 2, 2, 3, 3, 3, 4]


@pytest.mark.parametrize("algo", ["gauss-seidel", "jacobi"])
def test_fixture_loops_with_gain_and_offset_are_identical(tmp_path, fixture_fmus, algo,
                                                          monkeypatch):
    text = chain_toml(fixture_fmus, tmp_path / "runs").replace(
        'to = "dst.w"', 'to = "dst.w"\ngain = 2.0\noffset = 1.0')
    ov = [f"simulation.algorithm={algo}"]
    ref = run(tmp_path, text, ov)
    for name, cls in fastloop.ALGORITHMS.items():
        monkeypatch.setitem(M.ALGORITHMS, name, cls)
    got = run(tmp_path, text, ov)
    _same(ref.series, got.series)
    if algo == "gauss-seidel":
        assert [round(v, 12) for v in got.series["dst.u_seen"][1:]] == [
            round(2.0 * m * H + 1.0, 12) for m in range(1, N + 1)]


@pytest.mark.parametrize("connect", [True, False])
def test_nan_failure_is_reported_the_same_way(tmp_path, fixture_fmus, connect, monkeypatch):
    text = failing_toml(fixture_fmus, tmp_path / "runs", "FixtureNan", "{ nan_time = 0.35 }",
                        connect=connect)
    if not connect:
        text = text.replace('[outputs]', '[instances.plant.start]\nu = 0.0\n[outputs]')
    ref = run(tmp_path, text)
    for name, cls in fastloop.ALGORITHMS.items():
        monkeypatch.setitem(M.ALGORITHMS, name, cls)
    got = run(tmp_path, text)
    keys = ("status", "instance", "variable", "value", "time", "message", "steps_done")
    a = json.loads((ref.run_dir / "status.json").read_text())
    b = json.loads((got.run_dir / "status.json").read_text())
    assert [a[k] for k in keys] == [b[k] for k in keys]
    assert b["status"] == "failed" and "bad.y is nan" in b["message"]


def test_a_refused_dostep_is_reported_the_same_way(fmus, tmp_path, fixture_fmus, monkeypatch):
    """A NaN reaching AuvPlant's input: the plant refuses the step (fmi2Discard), named."""
    text = f"""
[simulation]
stop = 1.0
step = 0.1
[fmus]
bad = "{fixture_fmus['FixtureNan']}"
plant = "builtin:AuvPlant"
[instances.bad]
fmu = "bad"
parameters = {{ nan_time = 0.35 }}
[instances.auv]
fmu = "plant"
[[connections]]
from = "bad.y"
to = "auv.tau_X"
[outputs]
signals = ["auv.x"]
directory = "{tmp_path / 'runs'}"
"""
    ref = run(tmp_path, text)
    for name, cls in fastloop.ALGORITHMS.items():
        monkeypatch.setitem(M.ALGORITHMS, name, cls)
    got = run(tmp_path, text)
    a = json.loads((ref.run_dir / "status.json").read_text())
    b = json.loads((got.run_dir / "status.json").read_text())
    assert b["status"] == "failed"
    for k in ("instance", "variable", "time", "fmi_status", "message", "steps_done"):
        assert a[k] == b[k], k
