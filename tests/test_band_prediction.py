"""The floor model's band prediction with the τ-hold term (issue 12 item 1; SPEC §12.1 covers
the U_d lag only, the τ-hold term is floor_model's addition).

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
    # per grid interval (min, max of U̇d over every step, Ṁ at the interval's start): the
    # corners with Ṁ at both ends of the interval; a U̇d peak between grid points counts
    lo, hi, md = np.array([-2.0, 0.0]), np.array([1.0, 0.5]), np.array([0.0, 1.0])
    pred, _ = floor_model.predicted_band(Sys(), "v", "y", 1.0, None, hold=(lo, hi, md))
    assert pred == pytest.approx(abs(0.01 * -2.0 - 0.005))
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


def test_the_residual_window_ends_at_an_event_that_changes_what_the_observer_sees():
    from types import SimpleNamespace as NS

    sim = NS(start=0.0, step=0.01)
    veh = NS(name="v", plant="p", controller="c")

    def ev(i, inst, name, step, causality="parameter"):
        return NS(index=i, instance=inst, var=NS(name=name, causality=causality), step=step,
                  action="override")

    def until(*events):
        return M.ud_valid_until(NS(simulation=sim, events=list(events)), veh)[0]

    assert until() is None
    assert until(ev(0, "c", "x_d", 100, "input")) is None           # a reference: not seen
    assert until(ev(0, "c", "rho_inf_x", 100)) is None               # a gain: same U_d
    assert until(ev(0, "other", "current_speed", 100, "input")) is None
    assert until(ev(0, "p", "current_speed", 30000, "input")) == pytest.approx(300.0)
    assert until(ev(0, "c", "x", 500, "input"), ev(1, "c", "nom_X_uu", 200)) == pytest.approx(2.0)
    assert until(ev(0, "c", "current_known", 700)) == pytest.approx(7.0)
