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


def _fake_system(params, step=0.01, ramp=False):
    class Inst:
        model_name = "PPController"

        def value(self, name):
            return params.get(name)

    class Veh:
        name, controller, plant = "v", "c", "p"

    class Sim:
        pass

    Sim.step = step

    class Sys:
        vehicles = [Veh()]
        instances = {"c": Inst()}
        simulation = Sim()
        derivative_links = {("p", "dist_x")} if ramp else set()

    return Sys()


def test_switching_observers_band_and_regimes():
    """Raw SMDO: γ_o + sup|Ud|; explicit FT-SMDO per channel by inf|Ud|, sup|Ud| against γ_o;
    a filtered SMDO whose ripple is not small, or a SMDO without sliding mode, is declined."""
    smdo = _fake_system({"observer": "smdo", "gamma_o": 3.2})
    assert floor_model.predicted_band(smdo, "v", "x", 0.5, 2.0)[0] == pytest.approx(5.2)
    pred, why = floor_model.predicted_band(smdo, "v", "x", 0.5, 3.5)
    assert pred is None and why.startswith("cannot predict") and "sliding" in why
    filt = _fake_system({"observer": "smdo", "gamma_o": 2.1, "smdo_lpf_tau": 0.5})
    pred, why = floor_model.predicted_band(filt, "v", "x", 0.07, 2.0)
    assert pred is None and "ripple" in why           # 0.042 against a lag part of 0.035
    pred, _ = floor_model.predicted_band(filt, "v", "x", 7.0, 2.0)   # ripple 1 % of the lag
    assert pred == pytest.approx(0.51 * 7.0 + 2.1 * 0.01 / 0.5)

    ex = _fake_system({"observer": "ftsmdo_explicit", "gamma_o": 0.2, "a1": 15.0, "a2": 0.1,
                       "obs_m": 3, "obs_n": 5})
    # |Ud| inside ±γ_o throughout: chattering band γ_o + U* + a1 h (γ_o − U*)
    pred, text = floor_model.predicted_band(ex, "v", "x", 0.05, 0.1, ud_min=0.0)
    assert pred == pytest.approx(0.2 + 0.1 + 15 * 0.01 * 0.1) and "chattering" in text
    # crossing ±γ_o: 2γ_o
    assert floor_model.predicted_band(ex, "v", "x", 0.05, 1.0, ud_min=0.0)[0] == pytest.approx(0.4)
    # outside throughout: a lag with c = 1/f'(s) at the grid's Ud, needs the hold samples
    pred, why = floor_model.predicted_band(ex, "v", "x", 0.05, 1.0, ud_min=0.5)
    assert pred is None and "hold samples" in why
    ud = np.array([1.0, 1.6])
    udot = (np.array([0.05, -0.05]), np.array([0.05, -0.05]), np.zeros(2))
    c = floor_model.explicit_lag(ud, 15.0, 0.1, 0.2, 0.6)
    # c = 1/f'(s) at the root s of f(s) = 15 s + 0.1 s^(3/5) + 0.2 = Ud
    s = (1.0 / c - 15.0) / 0.06
    s = s ** (1 / -0.4)
    assert 15.0 * s + 0.1 * s ** 0.6 + 0.2 == pytest.approx(ud, rel=1e-9)
    pred, text = floor_model.predicted_band(ex, "v", "x", 0.05, 1.6, ud_min=1.0, hold=udot,
                                            ud=ud)
    assert pred == pytest.approx(0.05 * float(np.max(c))) and "no chattering" in text
    ramp = _fake_system({"observer": "ftsmdo_explicit", "gamma_o": 0.2, "a1": 15.0, "a2": 0.1,
                         "obs_m": 3, "obs_n": 5}, ramp=True)
    pr, _ = floor_model.predicted_band(ramp, "v", "x", 0.05, 1.6, ud_min=1.0, hold=udot, ud=ud)
    assert pr == pytest.approx(pred - 0.05 * 0.005)   # the ramp input: c − h/2

    # implicit FT-SMDO with γ_o = 1 < sup|Ud|: h where it slides (|Ud| ≤ γ_o), h + 1/f'(s) off it
    imp = _fake_system({"observer": "ftsmdo_implicit", "gamma_o": 1.0, "a1": 15.0, "a2": 0.1,
                        "obs_m": 3, "obs_n": 5})
    ud = np.array([0.5, 1.5])
    hold = (np.array([0.08, 0.05]), np.array([0.08, 0.05]), np.zeros(2))
    c_off = 0.01 + float(floor_model.explicit_lag(np.array([1.5]), 15.0, 0.1, 1.0, 0.6)[0])
    pred, text = floor_model.predicted_band(imp, "v", "x", 0.08, 1.5, ud_min=0.2, hold=hold,
                                            ud=ud)
    assert pred == pytest.approx(max(0.01 * 0.08, c_off * 0.05)) and "slides" in text
    pred, why = floor_model.predicted_band(imp, "v", "x", 0.08, 1.5, ud_min=0.2)
    assert pred is None and "crosses" in why


NATIVE = ['fmus.plant="builtin:NativeAuvPlant"', 'fmus.controller="builtin:NativePPController"',
          'fmus.reference="builtin:NativeFormationReference"',
          'fmus.disturbance="builtin:NativeOceanDisturbance"']


def _check_rows(doc):
    """Every channel with a known Ud: predicted within 10 % or declined with a reason."""
    n_pred = 0
    for r in doc["rows"]:
        if r["residual_band_after"] is None:
            continue
        if r["residual_pred"] is None:
            assert r["residual_model"].startswith("cannot predict"), r["residual_model"]
            continue
        n_pred += 1
        assert r["residual_pred_ratio"] == pytest.approx(1.0, abs=0.10), (
            r["vehicle"], r["channel"], r["residual_model"])
    return n_pred


@pytest.mark.parametrize("treatment", ["auto", "off"])       # U_d ramp / held
def test_observer_study_band_predicted_or_declined(fmus, tmp_path, monkeypatch, treatment):
    _, doc = _formation(tmp_path, "observer_comparison.toml", monkeypatch, *NATIVE,
                        f'simulation.input_derivatives="{treatment}"')
    assert _check_rows(doc) >= 15           # implicit, explicit, ESO: every channel predicted
    smdo = [r for r in doc["rows"] if r["vehicle"] == "smdo"]
    assert all("ripple" in r["residual_model"] for r in smdo)   # 0.042 ripple, ~0.03 lag
    summary = (tmp_path / "run" / M.SUMMARY_TXT).read_text()
    assert "    psi: cannot predict (smdo" in summary and "n/a" in summary


@pytest.mark.parametrize("gamma_o", [0.2, 3.2])
def test_explicit_ftsmdo_in_the_62_loop(fmus, tmp_path, monkeypatch, gamma_o):
    """The paper's γ_o = 0.2: U_d,θ stays outside ±γ_o after 200 s (a lag, band ~0.0035), the
    other channels cross it (2γ_o); γ_o = 3.2 > sup|Ud|: it chatters in every channel."""
    p = "instances.pp_iftsmc_ctrl.parameters"
    _, doc = _formation(tmp_path, "controller_comparison.toml", monkeypatch, *NATIVE,
                        f'{p}.observer="ftsmdo_explicit"', f"{p}.gamma_o={gamma_o}",
                        f'{p}.floor_policy="warn"')
    assert _check_rows(doc) == 20
    th = next(r for r in doc["rows"] if r["vehicle"] == "pp_iftsmc" and r["channel"] == "theta")
    if gamma_o == 0.2:
        assert th["inf_Ud_after"] > 0.2 and "no chattering" in th["residual_model"]
        assert th["residual_band_after"] < 0.01
    else:
        assert "chattering" in th["residual_model"] and th["residual_band_after"] > 5.0


def test_implicit_ftsmdo_sliding_part_of_the_time_in_the_62_loop(fmus, tmp_path, monkeypatch):
    """γ_o = 1 between inf|Ud| and sup|Ud|: off its sliding mode the implicit FT-SMDO lags by
    1/f'(s), sliding by h; a single lag 1/a1 + h over the window over-predicts (x: 1.14×)."""
    p = "instances.pp_iftsmc_ctrl.parameters"
    res, doc = _formation(tmp_path, "controller_comparison.toml", monkeypatch, *NATIVE,
                          'simulation.input_derivatives="off"', f"{p}.gamma_o=1.0",
                          f'{p}.floor_policy="warn"')
    rows = [r for r in doc["rows"] if r["vehicle"] == "pp_iftsmc"]
    assert _check_rows({"rows": rows}) == 5
    x = rows[0]
    assert x["inf_Ud_after"] < 1.0 < x["sup_Ud_after"] and "slides" in x["residual_model"]
    single = (1 / 15.0 + 0.01) * x["sup_Ud_dot_after"]
    assert x["residual_band_after"] / single < 0.9
