"""The acoustic-link campaign: scenarios/formation_acoustic_campaign.toml plans the runs of
SPEC §13.1's table, and pppauv_cosim.campaigns.acoustic turns run records into that table."""
import csv
import json
import subprocess
import sys
from pathlib import Path

from pppauv_cosim.campaigns import acoustic as A
from pppauv_cosim.results.metrics import COLUMNS

ROOT = Path(__file__).resolve().parents[1]


def test_campaign_plan(tmp_path):
    r = subprocess.run([sys.executable, "-m", "pppauv_cosim.campaigns",
                        str(ROOT / "scenarios" / "formation_acoustic_campaign.toml"), "--plan",
                        "--out", str(tmp_path / "c")], capture_output=True, text=True,
                       cwd=str(tmp_path), timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    with open(tmp_path / "c" / "plan.csv") as fh:
        plan = list(csv.DictReader(fh))
    assert len(plan) == 37
    periods = {float(p["formation.link.period"]) for p in plan if p["formation.link.period"]}
    assert periods == {0.01, 0.5, 1.0, 2.0, 5.0, 10.0}
    assert sum(p.get("formation.mode") == "virtual" for p in plan) == 1


def _fake_run(folder, i, values, status="ok", slot=(0.05, 0.02), exits=3, U=2.5, lost=4):
    d = folder / "runs" / f"r{i}"
    d.mkdir(parents=True)
    (d / "sweep_run.json").write_text(json.dumps({"values": values, "status": status,
                                                  "error": "" if status == "ok" else "boom"}))
    if status != "ok":
        return
    with open(d / "metrics.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, COLUMNS, extrasaction="ignore")
        w.writeheader()
        for v in ("leader", "f1", "f2"):
            for c in ("x", "y", "z", "theta", "psi"):
                w.writerow({"vehicle": v, "channel": c, "max_abs_U": U * (2 if v == "leader" else 1),
                            "margin_exits": exits,
                            "slot_error_max": "" if v == "leader" else slot[0],
                            "slot_error_rms": "" if v == "leader" else slot[1]})
    links = {f: {"sent": 100, "received": 100 - lost, "lost": lost, "max_age": 6.5}
             for f in ("f1", "f2")}
    (d / "metrics.json").write_text(json.dumps({"formation_link": {"links": links}}))


def test_table_from_run_records(tmp_path):
    base = {"formation.link.period": 2.0, "formation.link.loss": 0.2}
    _fake_run(tmp_path, 0, dict(base, **{"formation.link.seed": 1}), slot=(0.05, 0.02))
    _fake_run(tmp_path, 1, dict(base, **{"formation.link.seed": 2}), slot=(0.08, 0.04), exits=5)
    _fake_run(tmp_path, 2, {"formation.link.period": 10.0, "formation.link.loss": 0.5,
                            "formation.link.seed": 1}, status="failed")
    _fake_run(tmp_path, 3, {"formation.mode": "virtual"}, slot=(0.011, 0.005), exits=0, lost=0)
    g = A.group(A.collect(tmp_path))
    assert [x["mode"] for x in g] == ["virtual", "leader_state", "leader_state"]
    two = g[1]
    assert two["slot_max"] == 0.08 and abs(two["slot_rms"] - 0.03) < 1e-12
    assert two["margin_exits"] == 10 and two["peak_U"] == 2.5 and two["runs"] == "2/2"
    assert abs(two["lost_share"] - 0.04) < 1e-12 and two["max_age"] == 6.5
    assert g[2]["runs"] == "0/1" and g[2]["slot_max"] is None
    text = A.table(g)
    assert "| virtual leader (SPEC §2) |" in text and "| leader_state | 2 | 0.2 | 1 | 2/2 | 0.08 |" in text
    assert "Failed runs" in text and "boom" in text
    assert A.figure(g, tmp_path / "a.png").stat().st_size > 5000
