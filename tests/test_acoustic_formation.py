"""Leader–follower over an acoustic link in closed loop (SPEC §13.1), with the native blocks:

* scenarios/formation_acoustic.toml: the slot error against the actual leader (max, RMS over the
  after-window) in metrics.csv, metrics.json and summary.txt, the link counters and link.csv
  (one row per packet arrival and per loss, consistent with the counters), slot_error.png;
* the ideal link (period = h, latency 0, no range delay, no loss, blend 0) reproduces SPEC §2's
  "actual leader state" alternative: slot errors of the order of the virtual-leader tracking
  errors.
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "scenarios" / "formation_acoustic.toml"
IDEAL = ["formation.link.period=0.01", "formation.link.latency=0.0", "formation.link.loss=0.0",
         "formation.link.range_delay=false", "formation.link.blend_time=0.0"]


@pytest.fixture
def no_figures(monkeypatch):
    """Metrics without the figures (a shorter post-processing)."""
    monkeypatch.setattr("pppauv_cosim.results.plots.make_plots", lambda *a, **k: [])


def _run(tmp_path, name, overrides, scenario=SCEN):
    from pppauv_cosim import run_scenario
    res = run_scenario(scenario, overrides, out_dir=tmp_path / name)
    assert res.status == "ok", res.message
    return tmp_path / name


def _metrics(d):
    with open(d / "metrics.csv") as fh:
        rows = list(csv.DictReader(fh))
    return {r["vehicle"]: r for r in rows if r["channel"] == "x"}, rows


def test_shipped_scenario_measures_slot_error_and_link(tmp_path):
    d = _run(tmp_path, "acoustic", ["simulation.stop=40"])
    by_v, rows = _metrics(d)
    assert by_v["leader"]["slot_error_max"] == ""            # the leader has no slot
    for f in ("f1", "f2"):
        mx, rms = float(by_v[f]["slot_error_max"]), float(by_v[f]["slot_error_rms"])
        assert 0.0 < rms <= mx < 1.0, (f, mx, rms)
    doc = json.loads((d / "metrics.json").read_text())["formation_link"]
    links = doc["links"]
    assert set(links) == {"f1", "f2"} and doc["file"] == "link.csv"
    with open(d / "link.csv") as fh:
        ev = list(csv.DictReader(fh))
    for f, st in links.items():
        # sent every 2 s at 10 ... 38 s (the last doStep starts at 39.99 s): 15 packets
        assert st["sent"] == 15 and st["received"] + st["lost"] <= 15 and st["lost"] > 0
        got = [e for e in ev if e["receiver"] == f]
        assert sum(e["event"] == "received" for e in got) == st["received"]
        assert sum(e["event"] == "lost" for e in got) == st["lost"]
        ages = [float(e["age"]) for e in got if e["event"] == "received"]
        assert min(ages) > 0.5 and max(ages) < 0.6 + 1e-9      # latency + range, next sample
        assert st["max_age"] >= 2.0
    text = (d / "summary.txt").read_text()
    assert "slot error vs the actual leader" in text and "acoustic links (link.csv)" in text
    assert (d / "slot_error.png").stat().st_size > 10_000


def test_ideal_link_tracks_the_actual_leader_like_the_virtual_formation(tmp_path, no_figures):
    """SPEC §13.1 item: T = h, L = 0, no loss, T_b = 0 is §2's actual-leader alternative."""
    stop = ["simulation.stop=300"]
    ideal = _metrics(_run(tmp_path, "ideal", stop + IDEAL))
    virt = _metrics(_run(tmp_path, "virtual", stop + ["formation.mode=virtual"]))
    for f in ("f1", "f2"):
        e_ideal = float(ideal[0][f]["slot_error_max"])
        e_virt = float(virt[0][f]["slot_error_max"])
        track = max(float(r["max_abs_e_after"]) for r in virt[1]
                    if r["vehicle"] == f and r["channel"] in ("x", "y", "z"))
        print(f"\n[ideal link] {f}: slot error max {e_ideal:.4g} m (virtual formation "
              f"{e_virt:.4g} m; its tracking max|e| {track:.4g} m)")
        assert e_ideal < 5.0 * track and e_ideal < 3.0 * e_virt


def _distances(d, followers=("f1", "f2")):
    """max over t >= 100 s of | |p_f - p_L| - 5 m | per follower (R_f = 5 m)."""
    import numpy as np
    with open(d / "timeseries.csv") as fh:
        rows = list(csv.DictReader(fh))
    t = np.array([float(r["time"]) for r in rows])
    m = t >= 100.0
    P = {v: np.array([[float(r[f"{v}.{c}"]) for c in "xyz"] for r in rows])[m]
         for v in ("leader",) + tuple(followers)}
    return {f: float(np.max(np.abs(np.linalg.norm(P[f] - P["leader"], axis=1) - 5.0)))
            for f in followers}


def test_leader_off_its_nominal_path_leader_state_keeps_the_formation(tmp_path, no_figures):
    """Item: a leader on another path than the nominal helix (not told to the followers). The
    leader_state followers keep their slots around the actual leader; the virtual-mode
    followers keep the nominal path and the formation breaks."""
    out = {}
    for mode in ("leader_state", "virtual"):
        d = _run(tmp_path, mode, ["simulation.stop=300", f"formation.mode={mode}"],
                 ROOT / "scenarios" / "formation_acoustic_off_path.toml")
        out[mode] = (_metrics(d)[0], _distances(d))
    for f in ("f1", "f2"):
        ls, vi = out["leader_state"], out["virtual"]
        e_ls, e_vi = float(ls[0][f]["slot_error_max"]), float(vi[0][f]["slot_error_max"])
        print(f"\n[leader off path, t in [200, 300] s] {f}: slot error max leader_state "
              f"{e_ls:.3g} m, virtual {e_vi:.3g} m; | |p_f - p_L| - R_f | max (t >= 100 s) "
              f"leader_state {ls[1][f]:.3g} m, virtual {vi[1][f]:.3g} m")
        assert e_ls < 0.1 and e_vi > 10.0
        assert ls[1][f] < 0.1 and vi[1][f] > 5.0
