"""The public Python API (issue 14): the names at the top of pppauv_cosim, overrides as a dict or as
``k=v`` strings (the same scenario either way), RunResult as a numpy structured array / DataFrame."""
from __future__ import annotations

import numpy as np
import pytest

import pppauv_cosim as pc
from pppauv_cosim.setup.scenario import override_texts

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]
FORMATION = ROOT / "scenarios" / "formation.toml"


def test_public_names():
    for name in ("run_scenario", "load_scenario", "setup", "RunResult", "export_ssp", "read_ssp",
                 "run_campaign", "ScenarioError", "RunFailure"):
        assert callable(getattr(pc, name)), name
    import pppauv_cosim.setup.scenario as sc_mod   # the subpackage is still a package
    assert pc.setup.scenario is sc_mod
    system = pc.setup(FORMATION, {"simulation.stop": 1.0})
    assert [v.name for v in system.scenario.vehicles] == ["leader", "f1", "f2"]


def test_overrides_dict_equals_strings():
    a = pc.load_scenario(FORMATION, {"simulation.stop": 12.5, "formation.followers": 2,
                                     "simulation.algorithm": "jacobi"})
    b = pc.load_scenario(FORMATION, ["simulation.stop=12.5", "formation.followers=2",
                                     "simulation.algorithm=jacobi"])
    assert a.simulation.stop == b.simulation.stop == 12.5
    assert a.simulation.algorithm == b.simulation.algorithm == "jacobi"
    assert override_texts({"a.b": [1, 2.5, "x"], "c": {"d": True}}) == ['a.b=[1, 2.5, "x"]',
                                                                         'c={"d" = true}']
    assert override_texts("simulation.stop=3") == ["simulation.stop=3"]
    with pytest.raises(pc.ScenarioError, match="override"):
        pc.load_scenario(FORMATION, [("simulation.stop", 3)])
    with pytest.raises(pc.ScenarioError, match="simulation.stop"):
        pc.load_scenario(FORMATION, {"simulation.stop": "soon"})


def test_run_result_tables(tmp_path):
    res = pc.run_scenario(FORMATION, {"simulation.stop": 1.0}, out_dir=tmp_path / "r",
                          postprocess=False)
    assert res.ok
    arr = res.to_numpy()
    assert arr.dtype.names[0] == "time" and "f1.x" in arr.dtype.names
    assert np.array_equal(arr["f1.x"], res.series["f1.x"])
    assert len(arr) == len(res.series["time"])
    pd = pytest.importorskip("pandas")
    df = res.to_dataframe()
    assert isinstance(df, pd.DataFrame) and df.index.name == "time"
    assert np.array_equal(df["f1.x"].to_numpy(), res.series["f1.x"])
