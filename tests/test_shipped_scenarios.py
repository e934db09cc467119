"""Every shipped scenario is usable (issue 3 item 7); the formation meets its accuracy targets."""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pppauv_cosim import run_scenario

ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "scenarios"
CH = ["x", "y", "z", "theta", "psi"]


@pytest.mark.slow
def test_formation_defaults_meet_the_accuracy_targets(fmus, tmp_path):
    """Issue 3: with the defaults every follower's position error < 0.05 m after 200 s and heading
    error < 0.02 rad (run to 260 s; the full 1500 s run is the README's main job)."""
    res = run_scenario(SCEN / "formation.toml", overrides=["simulation.stop=260"],
                       out_dir=tmp_path / "run", postprocess=False)
    assert res.status == "ok", res
    t = res.series["time"]
    late = t >= 200.0
    followers = [v.name for v in res.system.vehicles if v.name != "leader"]
    assert len(followers) == 2
    for v in followers:
        for c in ("x", "y", "z"):
            assert np.abs(res.series[f"{v}_ctrl.e_{c}"][late]).max() < 0.05, (v, c)
        assert np.abs(res.series[f"{v}_ctrl.e_psi"][late]).max() < 0.02, v
        assert res.series[f"{v}_ctrl.violations"][-1] == 0


@pytest.mark.parametrize("name", ["formation", "controller_comparison", "observer_comparison",
                                  "formation_native_plant", "formation_native",
                                  "formation_monte_carlo"])
def test_shipped_scenario_runs_shortened(fmus, tmp_path, name):
    path = SCEN / f"{name}.toml"
    if not path.exists():
        pytest.skip(f"{path.name} not shipped yet")
    res = run_scenario(path, overrides=["simulation.stop=5"], out_dir=tmp_path / "run")
    assert res.status == "ok", res
    assert (tmp_path / "run" / "timeseries.csv").exists()


def test_paper_literal_stops_at_setup_citing_spec(fmus):
    """The paper's printed parameters: exit 2 at setup, one line citing SPEC §9, no traceback."""
    r = subprocess.run([sys.executable, "-m", "pppauv_cosim.cli", str(SCEN / "paper_literal.toml")],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "SPEC §9" in lines[0] and "Traceback" not in r.stderr
    assert "paper_literal.toml" in lines[0] and "auto_rho0" in lines[0]
