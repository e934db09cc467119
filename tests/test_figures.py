"""Figures of issue 12 item 6 (results/figures.py through results/plots.py): the artists exist
and show the right things (not pixels)."""
from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np
import pytest

from pppauv_cosim import run_scenario
from pppauv_cosim.fmu_src.pppmath.reference import slot_offset
from pppauv_cosim.results import figures as F
from pppauv_cosim.results import metrics as M

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def formation(tmp_path_factory):
    out = tmp_path_factory.mktemp("fig") / "run"
    res = run_scenario(ROOT / "scenarios" / "formation.toml", out_dir=out,
                       overrides=["simulation.stop=20", "plots.animate=true"])
    assert res.status == "ok", res.message
    return res


def _labels(ax):
    return [ln.get_label() for ln in ax.lines]


def test_main_job_writes_the_new_figures(formation):
    names = {p.name for p in formation.run_dir.iterdir()}
    assert {"formation_frame.png", "formation_distances.png", "formation_top.png",  # noqa: E501
            "formation.gif", "errors_leader.png"} <= names
    from PIL import Image

    with Image.open(formation.run_dir / "formation.gif") as im:
        assert im.format == "GIF" and im.n_frames > 10


def test_envelope_log_axis_zoom_and_rho(formation):
    v = formation.system.vehicles[1]
    sig = M.vehicle_signals(formation.series, formation.system, v)
    fig, axes = F.envelope_figure(formation.series, sig, v, zoom=10.0, t_after=15.0)
    for i in range(5):
        assert axes[i, 0].get_yscale() == "log"
        assert "|e|" in _labels(axes[i, 0]) and "ρ" in _labels(axes[i, 0])
        assert "±ρ" in _labels(axes[i, 1])
        tz = axes[i, 1].lines[0].get_xdata()
        assert tz.max() <= 10.0 + 1e-9          # the zoom on the transient
        assert any(ln.get_gid() == "after_window" for ln in axes[i, 0].lines)
    # a law without prescribed performance: no ρ drawn
    sig2 = copy.copy(sig)
    sig2["info"] = dict(sig["info"], law="ftsmc")
    fig, axes = F.envelope_figure(formation.series, sig2, v, zoom=10.0, t_after=15.0)
    for i in range(5):
        assert not any("ρ" in lab for ax in axes[i] for lab in _labels(ax))
    assert "no prescribed envelope" in axes[0, 0].get_title()


def test_violations_and_rearms_are_marked(formation):
    v = formation.system.vehicles[1]
    series = dict(formation.series)
    n = series["time"].size
    # synthetic counters: a strict violation at row 50, a re-arm at rows 50 and 120 (channel x)
    viol = np.zeros(n)
    viol[50:] = 1
    rearm = np.zeros(n)
    rearm[50:] = 1
    rearm[120:] = 2
    series[f"{v.controller}.violations_x"] = viol
    series[f"{v.controller}.rearms_x"] = rearm
    sig = M.vehicle_signals(series, formation.system, v)
    fig, axes = F.envelope_figure(series, sig, v, zoom=20.0, t_after=15.0)
    gids = [ln.get_gid() for ln in axes[0, 0].lines]
    assert gids.count("event_violations") == 1 and gids.count("event_rearms") == 1
    re = next(ln for ln in axes[0, 0].lines if ln.get_gid() == "event_rearms")
    assert list(re.get_xdata()) == pytest.approx([sig["tc"][50], sig["tc"][120]])
    assert not any(str(ln.get_gid()).startswith("event") for ln in axes[1, 0].lines)  # y: none


def test_followers_in_the_leader_frame_against_their_slots(formation):
    sysm = formation.system
    leader, followers = F.formation_roles(sysm)
    assert leader.name == "leader" and [f.name for f in followers] == ["f1", "f2"]
    sigs = {v.name: M.vehicle_signals(formation.series, sysm, v) for v in sysm.vehicles}
    t = np.asarray(formation.series["time"])
    fig, axes = F.formation_frame_figure(t, sigs, leader, followers)
    for ax in axes[:, 0]:
        assert _labels(ax) == ["f1", "f1 slot", "f2", "f2 slot"]
    for k, side in enumerate((1, -1)):
        a, b = slot_offset(5.0, math.pi / 4, side)
        fwd = axes[0, 0].lines[2 * k + 1].get_ydata()
        stb = axes[1, 0].lines[2 * k + 1].get_ydata()
        # the slot, in the leader's frame, is the SPEC §2 offset (a forward, b starboard)
        assert np.allclose(fwd, a, atol=1e-6) and np.allclose(stb, b, atol=1e-6)


def test_distances_against_desired(formation):
    sysm = formation.system
    leader, followers = F.formation_roles(sysm)
    sigs = {v.name: M.vehicle_signals(formation.series, sysm, v) for v in sysm.vehicles}
    t = np.asarray(formation.series["time"])
    fig, axes = F.distances_figure(t, sigs, [leader] + followers)
    labs = _labels(axes[0, 0])
    assert labs == ["leader–f1", "leader–f1 desired", "leader–f2", "leader–f2 desired",
                    "f1–f2", "f1–f2 desired"]
    assert np.allclose(axes[0, 0].lines[1].get_ydata(), 5.0, atol=1e-6)          # R_f
    assert np.allclose(axes[0, 0].lines[5].get_ydata(), 10 * math.sin(math.pi / 4), atol=1e-6)
    assert axes[1, 0].get_yscale() == "log"


def test_top_view_shapes(formation):
    sysm = formation.system
    leader, followers = F.formation_roles(sysm)
    sigs = {v.name: M.vehicle_signals(formation.series, sysm, v) for v in sysm.vehicles}
    t = np.asarray(formation.series["time"])
    fig, ax = F.formation_top_figure(t, sigs, [leader] + followers, n=5)
    shapes = [ln for ln in ax.lines if ln.get_gid() == "formation_shape"]
    desired = [ln for ln in ax.lines if ln.get_gid() == "desired_shape"]
    assert len(shapes) == len(F.snapshot_times(t, 5)) == len(desired)
    assert all(len(ln.get_xdata()) == 4 for ln in shapes)          # a closed triangle


def test_not_a_formation():
    class S:
        vehicles = []

    assert F.formation_roles(S()) == (None, [])


def test_comparison_residuals_on_a_log_axis_narrow_on_top(monkeypatch, tmp_path):
    from pppauv_cosim.results import plots as P
    from test_metrics import make_fake

    series, system = make_fake()
    series = dict(series)
    key = f"{system.vehicles[1].controller}.Ud_hat_x"      # b: a 100x wider residual band
    base = np.asarray(series[key], dtype=float)
    series[key] = base + 100 * (np.max(np.abs(base)) + 1e-3) * np.sin(series["time"])
    figs = []
    monkeypatch.setattr(P, "_save", lambda fig, path, dpi: figs.append((path.name, fig)) or path)
    P.make_plots(tmp_path, series, system, {"dpi": 50, "workers": 1})
    fig = dict(figs)["comparison.png"]
    ax = fig.axes[3]                       # row x, column 4: the residual
    assert ax.get_yscale() == "log" and len(ax.lines) == 2
    widths = [float(np.max(ln.get_ydata())) for ln in ax.lines]
    z = [ln.get_zorder() for ln in ax.lines]
    assert z[int(np.argmin(widths))] > z[int(np.argmax(widths))]


def test_summary_lists_per_channel_counts():
    from pppauv_cosim.results import metrics as M
    from test_metrics import make_fake

    series, system = make_fake()
    rows = M.compute_metrics(series, system)
    for r in rows:
        r.update(violations=1, margin_exits=2, rearms=3, channel_violations=0,
                 channel_margin_exits=0, channel_rearms=0)
    rows[0].update(channel_violations=1, channel_margin_exits=2, channel_rearms=3)
    text = M.summary_text(rows, [], system)
    assert "viol  exits  rearm" in text
    line = next(x for x in text.splitlines() if "per channel [x y z theta psi]: violations" in x)
    assert "violations (strict) 1 0 0 0 0; margin exits 2 0 0 0 0; re-arms 3 0 0 0 0" in line
