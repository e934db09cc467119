"""Plots of the results layer: non-empty PNGs from a synthetic series, decimation, failures that
never propagate, speed on a formation-sized series."""
from __future__ import annotations

import logging
import time

import numpy as np
import pytest

from pppauv_cosim.results import plots as P
from test_metrics import make_fake

FAST = {"dpi": 50}
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _is_png(path):
    data = path.read_bytes()
    return len(data) > 2000 and data[:8] == PNG_MAGIC


def test_decimate_keeps_extremes_and_order():
    t = np.arange(100_000) * 0.01
    y = np.sin(t) + 0.001 * np.random.default_rng(0).normal(size=t.size)
    y[12_345] = 7.0
    y[54_321] = -9.0
    td, yd = P.decimate(t, y, 2000)
    assert len(td) <= 2000 + 2 + 100
    assert np.all(np.diff(td) > 0)
    assert yd.max() == 7.0 and yd.min() == -9.0
    assert td[0] == t[0] and td[-1] == t[-1]
    ts, ys = P.decimate(t[:500], y[:500], 2000)             # short series: unchanged
    assert np.array_equal(ts, t[:500]) and np.array_equal(ys, y[:500])


def test_decimate_handles_nan_buckets():
    t = np.arange(1000.0)
    y = np.ones(1000)
    y[100:200] = np.nan
    td, yd = P.decimate(t, y, 100)
    assert td.size < 200 and np.nanmax(yd) == 1.0


def test_make_plots_writes_nonempty_pngs(tmp_path):
    series, system = make_fake()
    paths = P.make_plots(tmp_path, series, system, FAST)
    names = sorted(p.name for p in paths)
    assert names == sorted(["trajectory_3d.png", "comparison.png",
                            "errors_a.png", "control_a.png", "disturbance_a.png",
                            "errors_b.png", "control_b.png", "disturbance_b.png"])
    for p in paths:
        assert _is_png(p), p


def test_no_comparison_plot_for_identical_controllers(tmp_path):
    series, system = make_fake(laws=("ntsmc", "ntsmc"))
    names = {p.name for p in P.make_plots(tmp_path, series, system, FAST)}
    assert "comparison.png" not in names and "errors_a.png" in names


def test_missing_diagnostics_skip_figures_not_the_run(tmp_path, caplog):
    series, system = make_fake(names=("a",), laws=("x",), diagnostics=False)
    with caplog.at_level(logging.WARNING, logger="pppauv_cosim.results.plots"):
        paths = P.make_plots(tmp_path, series, system, FAST)
    names = {p.name for p in paths}
    assert {"trajectory_3d.png", "errors_a.png", "control_a.png"} <= names
    assert "disturbance_a.png" not in names                  # no Ud_hat: skipped with a warning
    assert any("no Ud_hat" in r.message for r in caplog.records)
    for p in paths:
        assert _is_png(p)


def test_a_failing_figure_is_logged_and_skipped(tmp_path, caplog, monkeypatch):
    series, system = make_fake()

    def boom(*a, **k):
        raise RuntimeError("synthetic failure")
    monkeypatch.setattr(P, "plot_control", boom)
    with caplog.at_level(logging.WARNING, logger="pppauv_cosim.results.plots"):
        paths = P.make_plots(tmp_path, series, system, FAST)
    assert "control_a.png" not in {p.name for p in paths}
    assert "errors_a.png" in {p.name for p in paths}
    assert any("synthetic failure" in r.message for r in caplog.records)
    # broken input (an array of the wrong length) never raises either
    monkeypatch.undo()
    series["a.y"] = series["a.y"][:10]
    out = tmp_path / "broken"
    out.mkdir()
    paths = P.make_plots(out, series, system, FAST)
    assert "errors_b.png" in {p.name for p in paths}


def test_make_plots_tiny_series_never_raises(tmp_path):
    series, system = make_fake()
    short = {k: v[:1] for k, v in series.items()}
    assert P.make_plots(tmp_path, short, system) == []
    assert P.make_plots(tmp_path, {"time": np.array([])}, system) == []


def test_plot_settings(tmp_path):
    series, system = make_fake(names=("a",), laws=("x",))
    P.make_plots(tmp_path, series, system, {"dpi": 40, "max_vehicles": 0})
    names = {p.name for p in tmp_path.iterdir()}
    assert names == {"trajectory_3d.png"}


def test_formation_sized_series_is_fast(tmp_path):
    """~15000 samples x 3 vehicles (the 1500 s formation run at 0.1 s) in a few seconds."""
    series, system = make_fake(names=("leader", "f1", "f2"), laws=("pp_iftsmc",) * 3, T=1500.0)
    assert series["time"].size == 15001
    t0 = time.perf_counter()
    paths = P.make_plots(tmp_path, series, system)
    wall = time.perf_counter() - t0
    assert len(paths) == 10
    assert wall < 25.0, wall
