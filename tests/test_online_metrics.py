"""Online metrics (issue 12 item 4): computed at every macro step by an observer of the master,
so they do not depend on simulation.output_interval; windows (metrics.windows); the floor
model's predicted band next to the measured one (item 1)."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from pppauv_cosim import run_scenario
from pppauv_cosim.errors import ScenarioError
from pppauv_cosim.results import metrics as M
from pppauv_cosim.results.online_metrics import ONLINE_COLUMNS, check_windows

ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "scenarios" / "controller_comparison.toml"
STOP = 25.0


def _one_auv(tmp_path, interval, extra=()):
    """The PP-IFTSMC AUV of the §6.2 comparison (the other three laws dropped) for STOP s."""
    import tomllib

    data = tomllib.loads(SCEN.read_text())
    keep = ("pp_iftsmc", "pp_iftsmc_ref", "pp_iftsmc_ctrl", "pp_iftsmc_dist")
    data["instances"] = {k: v for k, v in data["instances"].items() if k in keep}
    for key in ("connect_by_name", "connections", "vehicles"):
        if key in data:
            data[key] = [c for c in data[key]
                         if all(str(c.get(f, "pp_iftsmc")).split(".")[0] in keep
                                for f in ("from", "to", "plant", "controller"))]
    data["simulation"].update(stop=STOP, output_interval=interval)
    data["outputs"]["directory"] = str(tmp_path)
    out = tmp_path / f"run-{interval}"
    res = run_scenario(data, overrides=list(extra), out_dir=out)
    assert res.status == "ok", res.message
    return res, json.loads((out / M.METRICS_JSON).read_text())


@pytest.fixture(scope="module")
def two_intervals(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("online")
    return _one_auv(tmp, 0.1), _one_auv(tmp, 0.01)


def test_metrics_do_not_depend_on_output_interval(two_intervals):
    (_, a), (_, b) = two_intervals
    assert a["settings"]["source"] == "online (every macro step)"
    assert len(a["rows"]) == len(b["rows"]) == 5
    for ra, rb in zip(a["rows"], b["rows"]):
        for k in ONLINE_COLUMNS:
            va, vb = ra.get(k), rb.get(k)
            if isinstance(va, float):
                assert vb == pytest.approx(va, rel=1e-12, abs=1e-15), (ra["channel"], k)
            else:
                assert va == vb, (ra["channel"], k)


def test_online_agrees_with_samples_at_every_step(two_intervals):
    """Recorded at every step (output_interval = h), the sample-based functions on the record
    give what the observer computed online (SPEC [D]: max|U_x| = 5.19 with the §6.2 loop)."""
    _, (res, doc) = two_intervals
    assert res.system.simulation.record_every == 1
    rows = M.compute_metrics(res.series, res.system)          # sample-based, every step
    for r, o in zip(rows, doc["rows"]):
        for k in ("settling_time", "iae", "max_abs_e", "max_abs_U", "max_abs_tau", "max_abs_w",
                  "max_abs_e_after", "rho_final"):
            assert o[k] == pytest.approx(r[k], rel=1e-9), (r["channel"], k)
        # the residual: sample-based pairs Ud_hat with a Taylor-shifted Ud, online with the
        # exact Ud of the controller's sample time
        assert o["residual_hi"] == pytest.approx(r["residual_hi"], rel=0.05)
    x = doc["rows"][0]
    assert x["max_abs_U"] == pytest.approx(5.19, abs=0.01)
    # ∫U² dt: U is held over every step, so it is Σ U_k² h over the controller's samples
    sig = M.vehicle_signals(res.series, res.system, res.system.vehicles[0])
    for c, o in zip(("x", "y", "z", "theta", "psi"), doc["rows"]):
        u = np.asarray(sig["channels"][c]["U"], dtype=float)
        assert o["int_U2"] == pytest.approx(0.01 * float(np.nansum(u * u)), rel=1e-9), c


def test_interval_01_differs_for_sample_based(two_intervals):
    """Without the observer, the 0.1 s record misses the peak of U (the issue's 3.72)."""
    (res, doc), _ = two_intervals
    rows = M.compute_metrics(res.series, res.system)
    assert rows[0]["max_abs_U"] < 0.9 * doc["rows"][0]["max_abs_U"]


def test_predicted_band_matches_measured(two_intervals):
    _, (_, doc) = two_intervals
    for r in doc["rows"]:
        assert r["residual_model"].startswith("ftsmdo_implicit, U_d held")
        assert r["residual_pred"] > 0
    x = doc["rows"][0]
    # x: h*sup|dUd| (held input), the measured band within 10 %
    assert x["residual_pred_ratio"] == pytest.approx(1.0, abs=0.10)


def test_windows_rows(tmp_path):
    res, doc = _one_auv(tmp_path, 0.1, ["metrics.windows=[[0.0, 10.0], [10.0, 25.0]]"])
    w = doc["windows"]
    assert len(w) == 2 * 5
    assert (tmp_path / "run-0.1" / M.METRICS_WINDOWS_CSV).is_file()
    by = {(r["window_start"], r["channel"]): r for r in w}
    for c, r in zip(("x", "y", "z", "theta", "psi"), doc["rows"]):
        a, b = by[(0.0, c)], by[(10.0, c)]
        assert max(a["max_abs_U"], b["max_abs_U"]) == pytest.approx(r["max_abs_U"], rel=1e-12)
        assert max(a["max_abs_e"], b["max_abs_e"]) == pytest.approx(r["max_abs_e"], rel=1e-12)
        # IAE: the windows share the sample at t = 10 s, so they add up exactly
        assert a["iae"] + b["iae"] == pytest.approx(r["iae"], rel=1e-9)
        assert a["violations"] == 0 and b["rearms"] == 0
    # x settles at 9.69 s: inside the first window; the second starts settled (at its start)
    assert by[(0.0, "x")]["settling_time"] == pytest.approx(doc["rows"][0]["settling_time"])
    assert by[(10.0, "x")]["settling_time"] == 10.0


@pytest.mark.parametrize("bad", [5, [[1.0]], [[3.0, 1.0]], [["a", 2.0]], [[0.0, float("inf")]]])
def test_check_windows(bad):
    assert check_windows(bad)


def test_bad_windows_is_a_scenario_error():
    with pytest.raises(ScenarioError) as ei:
        run_scenario(SCEN, overrides=["metrics.windows=[[5.0, 1.0]]"])
    assert "metrics.windows" in str(ei.value) and "t0 < t1" in str(ei.value)


def test_a_failing_observer_never_fails_the_run(tmp_path, monkeypatch):
    from pppauv_cosim.results import online_metrics as OM

    def boom(self, master):
        raise RuntimeError("synthetic")

    monkeypatch.setattr(OM.OnlineMetrics, "_start", boom)
    res, doc = _one_auv(tmp_path, 0.1)
    assert doc["settings"]["source"] == "recorded samples"
    assert "synthetic" in doc["settings"]["online_error"]
    assert doc["rows"][0]["max_abs_U"] is not None


def test_online_off_uses_the_samples(tmp_path):
    res, doc = _one_auv(tmp_path, 0.1, ["metrics.online=false"])
    assert doc["settings"]["source"] == "recorded samples"
    assert res.system.online_metrics is None


def test_band_prediction_does_not_depend_on_output_interval(two_intervals):
    """The τ-hold term is sampled on metrics.hold_grid, not on the recording: same prediction."""
    (_, a), (_, b) = two_intervals
    for ra, rb in zip(a["rows"], b["rows"]):
        assert "tau held" in ra["residual_model"]
        assert rb["residual_pred"] == pytest.approx(ra["residual_pred"], rel=1e-12)
        assert rb["sup_hold_dot"] == pytest.approx(ra["sup_hold_dot"], rel=1e-12)
