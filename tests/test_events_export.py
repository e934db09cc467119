"""Scenario events through ``export-ssp`` (issue 15 item 6): every event in the package's own
annotation (read back by setup.ssp), and an OSP scenario file beside the .ssp in libcosim's
format, which libcosimpy loads (``CosimExecution.load_scenario``) and runs: the exported
formation with its events agrees with our run, and differs from the run without events."""
from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pytest

import host_util as H
from pppauv_cosim import cli
from pppauv_cosim.execution.run import run_scenario, setup
from pppauv_cosim.interop.export_ssp import export_ssp
from pppauv_cosim.interop.osp_scenario import check_osp_scenario
from pppauv_cosim.setup.ssp import scenario_dict_from_ssp

ROOT = Path(__file__).resolve().parents[1]
EVENTS = ROOT / "scenarios" / "formation_events.toml"
FORMATION = ROOT / "scenarios" / "formation.toml"


def test_export_writes_the_osp_scenario_beside_the_ssp(fmus, tmp_path, capsys):
    out = tmp_path / "fe.ssp"
    assert cli.main(["export-ssp", str(EVENTS), str(out)]) == 0
    o, e = capsys.readouterr()
    scen = tmp_path / "fe.scenario.json"
    assert f"wrote {scen}: the 5 scenario events as an OSP scenario" in o
    # the actuator fault (scale of a connected input) has no libcosim form: a warning, and its
    # reset goes too
    assert "events[1]: scale of the connected input f1.tau_X (f1_ctrl.tau_X -> f1.tau_X) has " \
           "no OSP scenario form" in e
    doc = json.loads(scen.read_text())
    assert check_osp_scenario(doc) == []
    assert [(x["time"], x["model"], x["variable"], x["action"], x.get("value"))
            for x in doc["events"]] == [(300.0, v, "current_speed", "override", 0.8)
                                        for v in ("leader", "f1", "f2")]
    assert doc["end"] == 1500.0
    # the package itself keeps every event (our annotation): read back, the same events
    d = scenario_dict_from_ssp(out)
    assert [(x["time"], x["target"], x["action"]) for x in d["events"]] == [
        (300.0, "leader.current_speed", "override"), (300.0, "f1.current_speed", "override"),
        (300.0, "f2.current_speed", "override"), (600.0, "f1.tau_X", "scale"),
        (900.0, "f1.tau_X", "reset")]
    a, b = setup(EVENTS), setup(out)
    strip = lambda e: {k: v for k, v in e.as_dict().items() if k != "written"}   # noqa: E731
    assert [strip(x) for x in a.events] == [strip(x) for x in b.events]


def test_export_without_events_writes_no_scenario_file(fmus, tmp_path):
    s = export_ssp(FORMATION, tmp_path / "f.ssp", ["simulation.stop=2"])
    assert s["scenario_file"] is None and not (tmp_path / "f.scenario.json").exists()


def _events_dict(stop, events):
    d = tomllib.loads(FORMATION.read_text())
    d["simulation"].update(stop=stop, algorithm="jacobi")
    d["formation"]["followers"] = 1
    d["events"] = events
    return d


#: every action with an OSP form: bias/override/reset as they are, scale and ramp of unconnected
#: inputs as overrides
EVENTS_2S = [
    {"time": 0.3, "target": "leader.current_direction", "action": "bias", "value": 0.3},
    {"time": 0.5, "target": "f1.current_speed", "action": "scale", "value": 1.6},
    {"time": 0.8, "target": "leader.current_speed", "action": "ramp", "value": 0.9,
     "duration": 0.5},
    {"time": 1.0, "target": "f1.dist_x", "action": "override", "value": 0.05},
    {"time": 1.5, "target": "leader.current_direction", "action": "reset"},
]


def test_unconnected_scale_and_ramp_become_exact_overrides(fmus, tmp_path):
    s = export_ssp(_events_dict(2.0, EVENTS_2S), tmp_path / "e.ssp")
    assert s["warnings"] == [] or all("scenario" not in w for w in s["warnings"])
    doc = json.loads(Path(s["scenario_file"]).read_text())
    assert check_osp_scenario(doc) == []
    ev = doc["events"]
    assert ev[0] == {"time": 0.3, "model": "leader", "variable": "current_direction",
                     "action": "bias", "value": 0.3}
    assert ev[1]["action"] == "override" and ev[1]["value"] == pytest.approx(0.5 * 1.6)
    ramp = [e for e in ev if e["variable"] == "current_speed" and e["model"] == "leader"]
    assert len(ramp) == 51 and ramp[0]["value"] == 0.5 and ramp[-1]["value"] == 0.9
    assert ramp[25]["value"] == pytest.approx(0.7) and ramp[25]["time"] == pytest.approx(1.05)
    assert ev[-1] == {"time": 1.5, "model": "leader", "variable": "current_direction",
                      "action": "reset"}


def test_check_osp_scenario_finds_problems():
    assert check_osp_scenario({"events": [{"time": "x", "model": "a", "variable": "v",
                                           "action": "scale", "value": 1}]}) == [
        "events[0]: time is not a number",
        "events[0]: action 'scale' is not one of ('override', 'bias', 'reset')"]
    assert check_osp_scenario({"defaults": {"model": "a", "action": "reset"},
                               "events": [{"time": 1, "variable": "v"}]}) == []
    assert check_osp_scenario({}) == ["no 'events' list"]


@pytest.mark.hosts
def test_libcosim_replays_the_exported_events(fmus, tmp_path, capsys):
    """libcosimpy: CosimExecution.from_ssp_file + a scenario manager loading the exported
    .scenario.json; 2 s of the one-follower formation (Jacobi, as libcosim) against ours."""
    H._cosim()
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimManipulator import CosimManipulator

    d = _events_dict(2.0, EVENTS_2S)
    d["outputs"]["directory"] = str(tmp_path / "runs")
    s = export_ssp(d, tmp_path / "e.ssp")
    system = setup(d)
    ours = run_scenario(d, postprocess=False)
    d0 = dict(d)
    d0.pop("events")
    plain = run_scenario(d0, postprocess=False)
    assert ours.ok and plain.ok
    ex = CosimExecution.from_ssp_file(str(s["path"]))
    man = CosimManipulator.create_scenario_manager()
    assert ex.add_manipulator(man)
    assert ex.load_scenario(man, str(s["scenario_file"]))
    sim = system.simulation
    theirs = H.cosim_sample(ex, H.signal_list(system), sim.n_steps, sim.record_every)
    ctrl = {v.controller for v in system.vehicles}
    loose = [k for k in theirs if k != "time" and k.split(".")[0] in ctrl]
    tight = [k for k in theirs if k != "time" and k not in loose]
    _, r_t, w_t, n = H.compare(ours.series, theirs, tight)
    _, r_l, w_l, _ = H.compare(ours.series, theirs, loose)
    _, r_p, w_p, _ = H.compare(plain.series, theirs, tight)
    with capsys.disabled():
        print(f"\n  libcosim with the exported events ({n} samples): rel {r_t:.3g} ({w_t}) / "
              f"controllers {r_l:.3g} ({w_l}); without events in ours: {r_p:.3g} ({w_p})")
    assert n >= 20 and r_t <= 1e-12 and r_l <= 1e-9
    assert r_p > 1e-3            # the events took effect (in both)
    del ex
