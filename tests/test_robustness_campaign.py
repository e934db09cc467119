"""The robustness campaign and the limited formation (issue 11 items 3-4).

* scenarios/robustness_campaign.toml plans 208 runs; grid values that are inline tables become
  one ``--set KEY={...}`` each, and every swept value passes the setup checks;
* pppauv_cosim.campaigns.robustness classifies runs (bounded / settled / failed) from run records;
* scenarios/formation_limited.toml behaves as the README says: with REMUS-100-class limits the
  paper's gains saturate every channel from the first samples and the leader reaches
  theta_max at t = 5.7 s; results.saturation measures the time at the limits.
"""
from __future__ import annotations

import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "scenarios"


def test_campaign_plan_and_table_values(tmp_path):
    import tomllib

    from pppauv_cosim.campaigns.spec import _Ctx, expand, parse_sweep, toml_literal
    from pppauv_cosim.setup.system import check_scenario

    path = SCEN / "robustness_campaign.toml"
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    spec = parse_sweep(data["sweep"], _Ctx(str(path)), path.stem)
    plan = expand(spec)
    assert len(plan) == 13 * 2 * 2 * 4
    assert toml_literal({"mass": 0.5, "lift": 0}) == '{"mass" = 0.5, "lift" = 0}'
    r = next(p for p in plan if p.values["instances.leader.plant_scale"] == {"damping": 0.0}
             and p.values["instances.leader_ctrl.parameters"])
    ov = r.overrides()
    assert 'instances.leader.plant_scale={"damping" = 0.0}' in ov
    system = check_scenario(path, ov)
    assert system.instance("leader").value("Y_vv") == 0.0
    assert system.instance("leader_ctrl").value("tau_M_max") in (8.0, 80.0, 240.0)
    if system.instance("leader_ctrl").value("inverse_model") == "full":
        assert any("differ from the plant's own coefficients" in w for w in system.warnings)


def test_robustness_tables_classify_runs(tmp_path):
    from pppauv_cosim.campaigns import robustness

    def rec(i, scale, inv, status, **m):
        d = tmp_path / "runs" / f"r{i}"
        d.mkdir(parents=True)
        (d / "sweep_run.json").write_text(json.dumps({
            "values": {"instances.leader.plant_scale": scale,
                       "formation.controller.inverse_model": inv,
                       "formation.controller.law": "pp_iftsmc",
                       "instances.leader_ctrl.parameters": {}},
            "status": status, "sim_time": 300.0 if status == "ok" else 0.21,
            "metrics": m}))

    rec(0, {}, "full", "ok", settled=True, settling_time=8.4, max_abs_e_pos_after=0.003,
        max_abs_e_ang_after=0.001, violations=0, rearms=1)
    rec(1, {"damping": 0.0}, "full", "failed")
    rec(2, {"damping": 0.0}, "inertia", "ok", settled=False, settling_time=None,
        max_abs_e_pos_after=2.5, max_abs_e_ang_after=0.01)
    rows = robustness.collect(tmp_path)
    by = {(r["case"], r["inverse_model"]): r for r in rows}
    assert by[("nominal (REMUS 100)", "full")]["settled"]
    assert not by[("damping missing", "full")]["bounded"]
    assert not by[("damping missing", "inertia")]["bounded"]      # 2.5 m after 200 s
    text = robustness.tables(rows)
    assert "| full | pp_iftsmc | none | 1/2 | 1/2 |" in text
    assert "✗ 0.21 s" in text and "unbounded (2.5 m)" in text
    assert robustness.case_label({"mass": 2.0, "lift": 0.0}) == "mass x2; lift missing"


def test_formation_limited_saturates_and_loses_pitch_as_documented(tmp_path):
    from pppauv_cosim import run_scenario
    from pppauv_cosim.results.saturation import saturation

    res = run_scenario(SCEN / "formation_limited.toml", ["simulation.stop=8"],
                       out_dir=tmp_path / "run", postprocess=False)
    assert res.status == "failed"
    assert res.failure.instance == "leader" and "theta_max" in res.message
    assert res.failure.time == pytest.approx(5.7, abs=0.05)
    sat = saturation(tmp_path / "run")
    assert set(sat) == {"leader", "f1", "f2"}
    for v, s in sat.items():
        assert s["any"] > 0.9, (v, s)
        assert s["channels"]["tau_M"]["limit"] == 8.0
        assert s["channels"]["tau_M"]["first"] <= 0.5
