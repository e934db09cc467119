"""The floor model's band prediction with the τ-hold term (issue 12 item 1; SPEC §12.1).

Ũd(t) ≈ c·U̇d(t) − ½h·Ṁ(t): the observer lag on U_d and the plant's drift under the held τ
(floor_model, Vehicle.held_input_rate). The shipped formation with its 0.5 m/s current is the
case where the τ-hold term matters (y: without it the band was 1.2–1.4× the prediction)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pppauv_cosim import floor_model, run_scenario
from pppauv_cosim.results import metrics as M
from pppauv_cosim.results import plots

ROOT = Path(__file__).resolve().parents[1]


def test_prediction_combines_lag_and_hold_terms_with_their_signs():
    class Inst:
        model_name = "PPController"

        def value(self, name):
            return {"observer": "ftsmdo_implicit", "gamma_o": 3.2, "a1": 15.0}.get(name)

    class Veh:
        name, controller, plant = "v", "c", "p"

    class Sim:
        step = 0.01

    class Sys:
        vehicles = [Veh()]
        instances = {"c": Inst()}
        simulation = Sim()
        derivative_links = set()

    udot = np.array([1.0, -1.0, 0.5])
    mdot = np.array([1.0, 1.0, 0.0])
    # held: c = h; max|h*udot - h/2*mdot| = max(0.005, 0.015, 0.005)
    pred, text = floor_model.predicted_band(Sys(), "v", "y", 1.0, None, hold=(udot, mdot))
    assert pred == pytest.approx(0.015)
    assert "tau held" in text and "U_d held" in text
    # without the hold samples: the lag term alone, h*sup|dUd|
    pred0, text0 = floor_model.predicted_band(Sys(), "v", "y", 1.0, None)
    assert pred0 == pytest.approx(0.01) and "tau held" not in text0
    # ramp input: c = h/2
    Sys.derivative_links = {("p", "dist_y")}
    pred, _ = floor_model.predicted_band(Sys(), "v", "y", 1.0, None, hold=(udot, mdot))
    assert pred == pytest.approx(0.01)


def _formation(tmp_path, scenario, monkeypatch, *extra):
    monkeypatch.setattr(plots, "make_plots", lambda *a, **k: [])       # metrics only
    out = tmp_path / "run"
    res = run_scenario(ROOT / "scenarios" / scenario, ["simulation.stop=300", *extra],
                       out_dir=out)
    assert res.status == "ok", res.message
    return res, json.loads((out / M.METRICS_JSON).read_text())


@pytest.mark.parametrize("scenario, extra", [
    ("formation_native.toml", ()),                           # U_d ramp (input derivatives)
    ("formation.toml", ("formation.followers=1",)),          # pythonfmu blocks: U_d held
])
def test_formation_with_current_band_matches_prediction(fmus, tmp_path, monkeypatch, scenario,
                                                        extra):
    res, doc = _formation(tmp_path, scenario, monkeypatch, *extra)
    worst = {}
    for r in doc["rows"]:
        assert "tau held" in r["residual_model"], r["residual_model"]
        assert r["residual_pred_ratio"] == pytest.approx(1.0, abs=0.10), (r["vehicle"],
                                                                          r["channel"])
        worst[r["channel"]] = max(worst.get(r["channel"], 0.0), r["residual_pred_ratio"])
        # the lag term alone under-predicts y (the current's drift under the held τ)
        if r["channel"] == "y":
            lag_only, _ = floor_model.predicted_band(res.system, r["vehicle"], "y",
                                                     r["sup_Ud_dot_after"], r["sup_Ud_after"])
            assert r["residual_band_after"] / lag_only > 1.15
            assert r["sup_hold_dot"] > 0.02
    print("band / prediction, worst per channel:", worst)
