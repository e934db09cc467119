"""Scenario events (issue 15): the [[events]] setup checks (one line, exit 2), the manipulator
(override wins over a connection until reset; bias, scale, ramp; tunable parameters; Boolean;
Gauss-Seidel and Jacobi; the compiled loop falls back), events.csv, the plot marks, the
formation with vehicle names and globs, and the shipped events scenario (shortened)."""
from __future__ import annotations

import csv

import numpy as np
import pytest

from cosim_util import fixture_fmus, loop_toml, write  # noqa: F401
from pppauv_cosim.cli import main
from pppauv_cosim.execution.run import run_scenario, setup

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FORMATION = ROOT / "scenarios" / "formation.toml"


def ev(time, target, action, value=None, duration=None):
    s = f"\n[[events]]\ntime = {time!r}\ntarget = \"{target}\"\naction = \"{action}\"\n"
    if value is not None:
        s += f"value = {str(value).lower() if isinstance(value, bool) else repr(value)}\n"
    if duration is not None:
        s += f"duration = {duration!r}\n"
    return s


def check_fails(tmp_path, capsys, text, *needles):
    p = write(tmp_path, text)
    rc = main(["check", str(p)])
    out, err = capsys.readouterr()
    assert rc == 2, (out, err)
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1, err
    assert lines[0].startswith(f"error: {p}: "), lines[0]
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


def read_events(run_dir):
    with open(Path(run_dir) / "events.csv", newline="") as f:
        return list(csv.DictReader(f))


# ---------------------------------------------------------------------------------- setup checks

@pytest.mark.parametrize("events,needles", [
    (ev(0.5, "ctl.k", "override", 0.0), ("events[0].target", "'ctl' is not an instance",
                                         "did you mean 'ctrl'")),
    (ev(0.5, "ctrl.kk", "override", 0.0), ("events[0].target", "'ctrl.kk' is not a variable",
                                           "did you mean 'k'")),
    (ev(0.5, "ctrl.y", "override", 0.0), ("events[0].target", "is an output",
                                          'write target = "plant.u"')),
    (ev(1.5, "ctrl.k", "override", 0.0), ("events[0].time", "outside the run [0.0, 1.0]")),
    (ev(-0.1, "ctrl.k", "override", 0.0), ("events[0].time", "outside the run")),
    (ev(0.6, "ctrl.k", "override", 0.0) + ev(0.3, "plant.u", "bias", 1.0),
     ("events[1].time", "before events[0].time = 0.6", "time order")),
    (ev(0.5, "plant.u", "override", 0.0) + ev(0.5, "plant.u", "bias", 1.0),
     ("events[1].time", "events[0] and events[1] both act on 'plant.u'", "same macro step")),
    (ev(0.41, "plant.u", "override", 0.0) + ev(0.5, "plant.u", "bias", 1.0),
     ("events[1].time", "at t = 0.5 s (the same macro step)")),   # h = 0.1: both at step 5
    (ev(0.2, "plant.u", "ramp", 1.0, 0.5) + ev(0.5, "plant.u", "bias", 1.0),
     ("events[1].time", "still ramping", "ends at 0.7 s")),
    (ev(0.5, "plant.u", "reset"), ("events[0].action", "no earlier event acts on it")),
    (ev(0.5, "plant.u", "overide", 1.0), ("events[0].action", "did you mean 'override'")),
    (ev(0.5, "plant.u", "bias"), ("events[0]", "missing key 'value'")),
    (ev(0.5, "plant.u", "override", 1.0, 2.0), ("events[0].duration", "only a ramp")),
    (ev(0.5, "plant.u", "ramp", 1.0), ("events[0]", "missing key 'duration'")),
    (ev(0.5, "plant.u", "ramp", 1.0, 0.0), ("events[0].duration", "must be a number > 0")),
    (ev(0.5, "plant.u", "reset", 1.0), ("events[0].value", "a reset takes no value")),
    (ev(0.5, "ctrl.mode", "bias", 1), ("events[0].action", "bias needs a Real variable",
                                       "Integer")),
    (ev(0.5, "ctrl.enabled", "override", 1.5), ("events[0].value", "is Boolean")),
    (ev(0.5, "ctrl.label", "override", 1.0), ("events[0].target", "is a String")),
    (ev(0.5, "plantu", "override", 1.0), ("events[0].target", "not of the form")),
    ("\n[[events]]\ntime = 0.5\ntarget = 'plant.u'\naction = 'bias'\nvalu = 1.0\n",
     ("events[0].valu", "unknown key", "did you mean 'value'")),
    ("\n[[events]]\ntarget = 'plant.u'\naction = 'bias'\nvalue = 1.0\n",
     ("events[0]", "missing key 'time'")),
])
def test_bad_events_stop_at_setup(tmp_path, capsys, fixture_fmus, events, needles):
    check_fails(tmp_path, capsys, loop_toml(fixture_fmus, tmp_path / "runs", events), *needles)
    assert not (tmp_path / "runs").exists()


def test_an_event_after_the_last_step_is_a_warning(tmp_path, fixture_fmus):
    p = write(tmp_path, loop_toml(fixture_fmus, tmp_path / "runs", ev(1.0, "ctrl.k", "override",
                                                                     0.0)))
    system = setup(p)
    assert any("after the last macro step" in w and "events[0].time" in w
               for w in system.warnings)


def test_formation_vehicle_names_and_globs(fmus):
    ov = ["simulation.stop=2", "formation.followers=2"]
    d = _formation_dict([{"time": 1.0, "target": "*.current_speed", "action": "override",
                          "value": 0.7},
                         {"time": 1.0, "target": "f1.tau_X", "action": "scale", "value": 0.5}])
    system = setup(d, ov)
    tg = [(e.target, e.via) for e in system.events]
    assert tg == [("leader.current_speed", None), ("f1.current_speed", None),
                  ("f2.current_speed", None), ("f1.tau_X", "f1_ctrl.tau_X -> f1.tau_X")]


@pytest.mark.parametrize("target,needles", [
    ("leadr.tau_X", ("'leadr' is not an instance or a vehicle", "did you mean 'leader'")),
    ("f3.tau_X", ("'f3' is not an instance or a vehicle", "instances: leader, ")),
    ("f1.tau_x", ("did you mean 'tau_X'",)),
    ("f1_ctrl.tau_X", ("is an output of PPController", 'write target = "f1.tau_X"')),
    ("f1.x0", ("'f1.x0' is a fixed parameter of AuvPlant", "cannot change during the run",
               "[instances.f1.parameters]")),
    ("*.nothing", ("matches no input or tunable parameter",)),
])
def test_formation_bad_targets(fmus, target, needles):
    from pppauv_cosim.errors import ScenarioError

    d = _formation_dict([{"time": 1.0, "target": target, "action": "override", "value": 0.0}])
    with pytest.raises(ScenarioError) as ei:
        setup(d, ["simulation.stop=2"])
    text = str(ei.value)
    assert "\n" not in text and text.startswith("<dict>: events[0].target: ")
    for n in needles:
        assert n in text, text


def _formation_dict(events, **sim):
    import tomllib

    d = tomllib.loads(FORMATION.read_text())
    d["simulation"].update(sim)
    d["events"] = events
    return d


# ---------------------------------------------------------------------------------- the engine

@pytest.mark.parametrize("algo", ["gauss-seidel", "jacobi"])
def test_override_wins_over_the_connection_until_reset(tmp_path, fixture_fmus, algo):
    """x' = u, u = ctrl.y = -2 x: plant.u overridden to 1.0 over [0.5, 0.8): x grows by
    exactly h*1.0 per step there while the controller still outputs -2 x; after the reset the
    connection drives x again."""
    evs = ev(0.5, "plant.u", "override", 1.0) + ev(0.8, "plant.u", "reset")
    p = write(tmp_path, loop_toml(fixture_fmus, tmp_path / "runs", evs,
                                  sim=f'algorithm = "{algo}"'))
    r = run_scenario(p, out_dir=tmp_path / "run", postprocess=False)
    assert r.ok, r.message
    t, x, y = r.series["time"], r.series["plant.x"], r.series["ctrl.y"]
    i = {round(v, 6): k for k, v in enumerate(t)}
    for a in (0.5, 0.6, 0.7):
        assert x[i[round(a + 0.1, 6)]] - x[i[a]] == pytest.approx(0.1, abs=1e-12)
    for a in (0.5, 0.6):        # the controller still computes -2 x (x read at the step start)
        assert y[i[round(a + 0.1, 6)]] == pytest.approx(-2.0 * x[i[a]], abs=1e-12)
    assert x[i[0.9]] - x[i[0.8]] < 0            # the connection (u = -2x < 0) again
    rows = read_events(tmp_path / "run")
    assert [(r_["target"], r_["action"]) for r_ in rows] == [("plant.u", "override"),
                                                             ("plant.u", "reset")]
    assert float(rows[0]["time"]) == pytest.approx(0.5) and float(rows[0]["value_after"]) == 1.0
    assert float(rows[1]["value_before"]) == 1.0
    assert float(rows[1]["value_after"]) < 0 and rows[1]["connection"] == "ctrl.y -> plant.u"
    # without the events the run differs only from t = 0.5 on
    p0 = write(tmp_path, loop_toml(fixture_fmus, tmp_path / "runs0", sim=f'algorithm = "{algo}"'),
               "base.toml")
    r0 = run_scenario(p0, out_dir=tmp_path / "run0", postprocess=False)
    before = t <= 0.5 + 1e-9
    assert np.array_equal(r0.series["plant.x"][before], x[before])
    assert not np.array_equal(r0.series["plant.x"][~before], x[~before])


def test_bias_scale_and_a_tunable_parameter(tmp_path, fixture_fmus):
    evs = (ev(0.2, "plant.u", "bias", 0.5) + ev(0.4, "plant.u", "scale", 0.5)
           + ev(0.6, "ctrl.k", "override", 0.0) + ev(0.8, "ctrl.k", "reset"))
    p = write(tmp_path, loop_toml(fixture_fmus, tmp_path / "runs", evs))
    r = run_scenario(p, out_dir=tmp_path / "run", postprocess=False)
    assert r.ok, r.message
    rows = {(x["target"], x["action"]): x for x in read_events(tmp_path / "run")}
    b, s = rows[("plant.u", "bias")], rows[("plant.u", "scale")]
    assert float(b["value_after"]) == float(b["value_before"]) + 0.5
    # the scale replaces the bias: before = connection + 0.5, after = connection * 0.5
    assert float(s["value_after"]) == pytest.approx((float(s["value_before"]) - 0.5) * 0.5)
    k0, k1 = rows[("ctrl.k", "override")], rows[("ctrl.k", "reset")]
    assert (float(k0["value_before"]), float(k0["value_after"])) == (-2.0, 0.0)
    assert (float(k1["value_before"]), float(k1["value_after"])) == (0.0, -2.0)
    t, y = r.series["time"], r.series["ctrl.y"]
    on = (t > 0.6 + 1e-9) & (t < 0.8 + 1e-9)    # k = 0 for the steps starting at 0.6, 0.7
    assert np.all(y[on] == 0.0) and np.all(y[t > 0.85] != 0.0)


def test_boolean_override_and_ramp(tmp_path, fixture_fmus):
    evs = ev(0.3, "ctrl.enabled", "override", False) + ev(0.5, "ctrl.enabled", "reset") + \
        ev(0.5, "ctrl.k", "ramp", 0.0, 0.4)
    p = write(tmp_path, loop_toml(fixture_fmus, tmp_path / "runs", evs))
    r = run_scenario(p, out_dir=tmp_path / "run", postprocess=False)
    assert r.ok, r.message
    t, x, y = r.series["time"], r.series["plant.x"], r.series["ctrl.y"]
    i = {round(v, 6): k for k, v in enumerate(t)}
    assert y[i[0.4]] == 0.0 and y[i[0.5]] == 0.0 and y[i[0.3]] != 0.0
    # the ramp: k(t) = -2 + 2 (t - 0.5)/0.4 at the step starts 0.5, 0.6, ..., then 0; y = k*x
    for a in (0.5, 0.6, 0.7, 0.8):
        k = -2.0 + 2.0 * (a - 0.5) / 0.4
        assert y[i[round(a + 0.1, 6)]] == pytest.approx(k * x[i[a]], abs=1e-12)
    assert y[i[1.0]] == 0.0


def test_compiled_loop_falls_back_with_events(tmp_path, fixture_fmus, monkeypatch):
    from pppauv_cosim.execution import algorithms as A, fastloop

    made = []
    for name, cls in fastloop.ALGORITHMS.items():
        monkeypatch.setitem(A.ALGORITHMS, name, lambda cls=cls: made.append(cls()) or made[-1])
    evs = ev(0.5, "plant.u", "override", 1.0)
    p = write(tmp_path, loop_toml(fixture_fmus, tmp_path / "runs", evs))
    r = run_scenario(p, out_dir=tmp_path / "run", postprocess=False)
    assert r.ok and made and made[-1].source is None        # the generic algorithm ran
    monkeypatch.undo()
    g = run_scenario(p, out_dir=tmp_path / "gen", postprocess=False)
    assert np.array_equal(g.series["plant.x"], r.series["plant.x"])


def test_formation_scale_acts_on_the_connection(fmus, tmp_path):
    """f1.tau_X scaled by 1.0 is bit-identical to no event; by 0.5 identical up to the event and
    different after; events.csv has value_after = 0.5 * value_before."""
    ov = ["simulation.stop=2", "formation.followers=1"]
    base = run_scenario(FORMATION, ov, out_dir=tmp_path / "base", postprocess=False)
    one = run_scenario(_formation_dict([{"time": 1.0, "target": "f1.tau_X", "action": "scale",
                                         "value": 1.0}]), ov, out_dir=tmp_path / "one",
                       postprocess=False)
    half = run_scenario(_formation_dict([{"time": 1.0, "target": "f1.tau_X", "action": "scale",
                                          "value": 0.5}]), ov, out_dir=tmp_path / "half",
                        postprocess=False)
    assert base.ok and one.ok and half.ok
    t = base.series["time"]
    for k in base.series:
        assert np.array_equal(base.series[k], one.series[k]), k
    pre = t <= 1.0 + 1e-9
    assert np.array_equal(base.series["f1.u"][pre], half.series["f1.u"][pre])
    assert not np.array_equal(base.series["f1.u"][~pre], half.series["f1.u"][~pre])
    assert np.array_equal(base.series["leader.x"], half.series["leader.x"])   # only f1
    row, = read_events(tmp_path / "half")
    assert float(row["value_after"]) == 0.5 * float(row["value_before"])
    assert row["connection"] == "f1_ctrl.tau_X -> f1.tau_X"


def test_shipped_events_scenario_shortened(fmus, tmp_path):
    """scenarios/formation_events.toml with its events moved into a 4 s run: events.csv, the
    marked plots, the status fields."""
    import json

    ov = ["simulation.stop=4", "events.0.time=1.0", "events.1.time=2.0", "events.2.time=3.0"]
    r = run_scenario(ROOT / "scenarios" / "formation_events.toml", ov, out_dir=tmp_path / "run")
    assert r.ok, r.message
    rows = read_events(tmp_path / "run")
    assert [(x["time"], x["target"], x["action"]) for x in rows] == [
        ("1.0", "leader.current_speed", "override"), ("1.0", "f1.current_speed", "override"),
        ("1.0", "f2.current_speed", "override"), ("2.0", "f1.tau_X", "scale"),
        ("3.0", "f1.tau_X", "reset")]
    st = json.loads((tmp_path / "run" / "status.json").read_text())
    assert st["events_applied"] == 5 and st["events_file"] == "events.csv"
    assert (tmp_path / "run" / "errors_f1.png").is_file()


def test_event_marks_on_axes(tmp_path):
    from matplotlib.figure import Figure

    from pppauv_cosim.results.event_marks import mark_events

    (tmp_path / "events.csv").write_text(
        "time,target,action,value,value_before,value_after,event_time,connection\n"
        "1.0,a.u,override,2.0,0,2.0,1.0,\n1.0,b.u,override,2.0,0,2.0,1.0,\n"
        "5.0,a.u,reset,,2.0,0,5.0,\n")
    fig = Figure()
    axes = fig.subplots(2, 2, squeeze=False)
    for ax in axes.flat:
        ax.plot([0, 10], [0, 1])
    axes[0, 1].set_xlim(4, 10)          # a zoomed window: only the event at 5 s, limits kept
    assert mark_events(axes, tmp_path / "events.csv") == 4
    xs = lambda ax: sorted(ln.get_xdata()[0] for ln in ax.lines[1:])   # noqa: E731
    assert xs(axes[0, 0]) == [1.0, 5.0] and xs(axes[0, 1]) == [5.0]
    assert axes[0, 1].get_xlim() == (4.0, 10.0)
    texts = [t.get_text() for t in axes[0, 0].texts]
    assert texts == ["override u 2 ×2", "reset u"] and not axes[1, 0].texts
    assert mark_events(axes, tmp_path / "missing.csv") == 0


def test_check_lists_events(tmp_path, capsys, fixture_fmus):
    p = write(tmp_path, loop_toml(fixture_fmus, tmp_path / "runs",
                                  ev(0.25, "plant.u", "ramp", 1.0, 0.5)))
    assert main(["check", str(p)]) == 0
    out = capsys.readouterr().out
    assert "event t = 0.25 s (step 3): ramp plant.u 1.0 over 0.5 s (connection ctrl.y -> " \
           "plant.u)" in out
