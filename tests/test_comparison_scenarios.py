"""The two comparison studies run end to end (shortened) and leave their tables and figures:
scenarios/controller_comparison.toml (paper §6.2) and scenarios/observer_comparison.toml (§6.1)."""
from __future__ import annotations

import csv
import math
from pathlib import Path

import pytest

import pppauv_cosim

ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "scenarios"
FILES = ("metrics.csv", "metrics.json", "summary.txt", "comparison.csv", "comparison.png",
         "trajectory_3d.png")


def _run(name, tmp_path, stop=20.0):
    res = pppauv_cosim.run_scenario(SCEN / name, overrides=[f"simulation.stop={stop}"],
                                    out_dir=tmp_path / "run")
    assert res.ok, res.message
    assert not [w for w in res.warnings if "failed" in w], res.warnings
    return res


def _comparison(run_dir):
    with open(run_dir / "comparison.csv", newline="") as fh:
        return {r["vehicle"]: r for r in csv.DictReader(fh)}


def _f(x):
    return float(x) if x not in ("", None) else math.nan


@pytest.fixture(scope="module")
def controller_run(tmp_path_factory, fmus):
    return _run("controller_comparison.toml", tmp_path_factory.mktemp("cc"))


@pytest.fixture(scope="module")
def observer_run(tmp_path_factory, fmus):
    # 60 s: the explicit FT-SMDO starts chattering (s crossing 0) after about 40 s
    return _run("observer_comparison.toml", tmp_path_factory.mktemp("oc"), stop=60.0)


def test_controller_comparison_files(controller_run):
    d = controller_run.run_dir
    for f in FILES:
        assert (d / f).stat().st_size > 0, f
    for law in ("pp_iftsmc", "aftsmc", "ftsmc", "ntsmc"):
        for kind in ("errors", "control", "disturbance"):
            assert (d / f"{kind}_{law}.png").stat().st_size > 2000
    with open(d / "metrics.csv", newline="") as fh:
        assert len(list(csv.DictReader(fh))) == 4 * 5
    # independent vehicles: no leader, no followers, no formation figure
    assert not list(d.glob("formation_*.png"))


def test_controller_comparison_table(controller_run):
    comp = _comparison(controller_run.run_dir)
    assert list(comp) == ["pp_iftsmc", "aftsmc", "ftsmc", "ntsmc"]
    assert [comp[v]["label"] for v in comp] == [f"law={v}" for v in comp]
    # SPEC §11 closed-loop table (t(|e| < 0.01), h = 0.01), on the 0.1 s record: within ~5 %
    spec = {"pp_iftsmc": (9.68, 10.20, 8.89, 4.76, 7.63),
            "aftsmc": (12.73, 13.72, 11.38, 5.38, 9.22),
            "ftsmc": (11.37, 12.12, 9.84, 3.65, 7.86)}
    for law, ts in spec.items():
        got = [_f(comp[law][f"settling_time_{c}"]) for c in ("x", "y", "z", "theta", "psi")]
        assert got == pytest.approx(ts, rel=0.05, abs=0.15), law
        assert comp[law]["violations"] == "0" and comp[law]["rearms"] == "0"
        # the inverse knows the current: dist_* is the true Ud, the implicit FT-SMDO residual
        # is about h·|dUd/dt| (x: 0.57·0.01)
        assert comp[law]["ud_source"].startswith("dist_* (current known to the inverse")
        assert abs(_f(comp[law]["residual_lo_x"])) < 0.01
        assert abs(_f(comp[law]["residual_hi_x"])) < 0.01
    # NTSMC is slow (SPEC §11: 141 s on x): not settled after 20 s
    assert comp["ntsmc"]["settling_time_x"] == "inf"


def test_controller_comparison_summary(controller_run):
    text = (controller_run.run_dir / "summary.txt").read_text()
    assert "pp_iftsmc (law=pp_iftsmc)" in text and "comparison.csv" in text


def test_observer_comparison_files(observer_run):
    d = observer_run.run_dir
    for f in FILES:
        assert (d / f).stat().st_size > 0, f
    for obs in ("ftsmdo_implicit", "ftsmdo_explicit", "smdo", "eso"):
        assert (d / f"disturbance_{obs}.png").stat().st_size > 2000
    assert not list(d.glob("formation_*.png"))


def test_observer_comparison_bands(observer_run):
    comp = _comparison(observer_run.run_dir)
    assert list(comp) == ["ftsmdo_implicit", "ftsmdo_explicit", "smdo", "eso"]
    assert [comp[v]["label"] for v in comp] == [f"observer={v}" for v in comp]

    def band(obs):
        return max(max(abs(_f(comp[obs][f"residual_lo_{c}"])), abs(_f(comp[obs][f"residual_hi_{c}"])))
                   for c in ("x", "y", "z", "theta", "psi"))
    for obs in comp:
        assert comp[obs]["ud_source"].startswith("dist_* (no current")
        assert comp[obs]["violations"] == "0"
    # SPEC §11 observer bands (over t >= 20 s of 1000 s; here of 60 s):
    # explicit FT-SMDO +-0.40 (chatter 2 gamma_o), implicit ~0.005, ESO omega0 = 5 ~0.03,
    # low-pass SMDO ~0.08
    assert band("ftsmdo_explicit") == pytest.approx(0.4, abs=0.05)
    assert band("ftsmdo_implicit") < 0.01
    assert band("eso") < 0.06
    assert band("smdo") < 0.15
    assert band("ftsmdo_implicit") < band("eso") < band("ftsmdo_explicit")
