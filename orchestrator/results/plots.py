"""PNG figures of a run, chosen by the scenario's kind (matplotlib, Agg canvas, no pyplot state).

:func:`make_plots` is the hook the master calls after a successful run; :func:`plan` says which
figures a run gets (``pppauv-cosim plot RUN_DIR`` re-draws them from the run folder). The kind
(:func:`scenario_kind`): ``formation`` (a ``[formation]`` table, or a leader with followers off
its path), ``comparison`` (independent vehicles whose controllers differ, e.g. ``law`` or
``observer``), ``vehicles`` (anything else). Files in the run folder:

* ``trajectory_3d.png`` -- every vehicle's path x, y, z (NED, depth axis pointing down) with its
  reference (black dashed, on top), and a top view (east horizontal, north vertical);
* ``errors_<vehicle>.png`` -- tracking error per channel inside its ±ρ envelope: the whole run
  (log) and a zoom on the first ``plots.zoom`` s;
* ``control_<vehicle>.png`` -- τ (generalized forces) and U (virtual control) per channel;
* ``disturbance_<vehicle>.png`` -- Ûd against the plant's dist_* per channel, and the residual
  Ud − Ûd when the true disturbance is known;
* comparison only: ``comparison.png`` -- per channel, every vehicle side by side: e, |e| (log)
  against the settling tolerance, U and, where known, |Ud − Ûd| (log);
* formation only: ``formation_errors.png`` (|e| of every vehicle per channel, log),
  ``formation_frame.png``, ``formation_distances.png``, ``formation_top.png``
  (:mod:`pppauv_cosim.results.figures`); with acoustic links (SPEC §13.1) ``slot_error.png``,
  the slot error against the actual leader with each link's packet arrivals and losses
  (:mod:`pppauv_cosim.results.link_metrics`).

Per-vehicle figures: for a formation the leader and the ``plots.detail_followers`` followers
with the largest max|e| after the metrics' window (every vehicle is in the formation figures);
otherwise every vehicle, at most ``plots.max_vehicles``. Time axes of τ, U, Ûd and of the
formation frame stretch the first ``plots.zoom`` s when the run is longer than 4 × that (the
transient is not squeezed into a pixel). Where the online metrics ran, each signal is drawn with
its full-rate min/max band (every macro step, not just the recorded samples), so a plotted peak
is the metric's peak. Every axis has its unit; legends sit below the axes.

Speed: long series are decimated per line with a min/max-preserving rule (``plots.max_points``);
a figure of the same layout is reused from one vehicle to the next (its axes and ticks stay);
with ``plots.workers`` = 2 (default) the figures are drawn by two processes (fork). A figure
that fails is skipped with a logged warning; :func:`make_plots` never raises for a plotting
problem. ``progress(text)`` (optional) gets one line per figure.
"""
from __future__ import annotations

import json
import logging
import math
import os
import re
import time
from pathlib import Path

import numpy as np

from . import metrics as M
from .event_marks import mark_events
from ..defaults import get_param
from .figures import decimate  # noqa: F401  (min/max-preserving decimation, used by every figure)

log = logging.getLogger(__name__)

CH_LABEL = {"x": "x [m]", "y": "y [m]", "z": "z [m]", "theta": "θ [rad]", "psi": "ψ [rad]"}
TAU_LABEL = {"x": "X [N]", "y": "Y [N]", "z": "Z [N]", "theta": "M [N·m]", "psi": "N [N·m]"}
ACC_UNIT = {"x": "m/s²", "y": "m/s²", "z": "m/s²", "theta": "rad/s²", "psi": "rad/s²"}
#: PNG compression: level 1 writes about as small a file as the default at a fraction of the time
PNG_OPTIONS = {"compress_level": 1}


# ----------------------------------------------------------------------------------------------
# helpers


def _stride(n: int, max_points) -> int:
    return max(1, int(math.ceil(n / max_points))) if max_points else 1


def _safe_name(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name) or "vehicle"


def _figure(rows, cols, width=11.0, height_per_row=1.9, cache=None, key=None):
    from .figures import _fig

    return _fig(rows, cols, width, height_per_row, sharex="col", cache=cache, key=key)


def _save(fig, path: Path, dpi) -> Path:
    fig.savefig(path, dpi=dpi, pil_kwargs=PNG_OPTIONS)
    return path


class _Ctx:
    def __init__(self, run_dir, series, system, settings):
        self.run_dir = Path(run_dir)
        self.series = series
        self.system = system
        self.settings = M.merged_settings(system, settings)
        self.dpi = get_param("plots", "dpi", settings=self.settings)
        self.max_points = int(get_param("plots", "max_points", settings=self.settings))
        self.zoom = float(get_param("plots", "zoom", settings=self.settings))
        t = np.asarray(series.get("time", ()), dtype=float)
        self.t = t
        after = get_param("plots", "tail_after", settings=self.settings)
        if after is None:
            after = get_param("metrics", "after", settings=self.settings)
        frac = get_param("metrics", "after_fraction", settings=self.settings)
        self.t_after = M.window_start(float(t[0]), float(t[-1]), float(after), float(frac)) \
            if t.size else 0.0
        self.t_res = M.window_start(
            float(t[0]), float(t[-1]),
            float(get_param("metrics", "residual_after", settings=self.settings)),
            float(get_param("metrics", "residual_fraction", settings=self.settings))) \
            if t.size else 0.0
        self._sig = {}
        self.cache = {}          # figure layout -> (fig, axes), reused from vehicle to vehicle
        self.envelope = None     # results.envelope.Envelope (full-rate min/max), if any
        self.events = _load_events(self.run_dir)

    def sig(self, v):
        if v.name not in self._sig:
            self._sig[v.name] = M.vehicle_signals(self.series, self.system, v, self.settings)
        return self._sig[v.name]

    def line(self, ax, t, y, *args, **kw):
        tt, yy = decimate(t, y, self.max_points)
        return ax.plot(tt, yy, *args, **kw)

    def band(self, ax, v, c, kind, t_lag=0.0, transform=None, t_from=None, color="C0"):
        """The full-rate min/max band of signal ``kind`` of vehicle ``v``, channel ``c`` (from
        the online metrics), drawn under the sampled line; False if there is none."""
        env = self.envelope
        if env is None:
            return False
        got = env.get(v.name, c, kind)
        if got is None:
            return False
        t, lo, hi = got
        t = t - t_lag
        if transform is not None:
            lo, hi = transform(lo, hi)
        if t_from is not None:
            m = t >= t_from
            t, lo, hi = t[m], lo[m], hi[m]
        if t.size < 2:
            return False
        t, lo, hi = _band_decimate(t, lo, hi, self.max_points)
        ax.fill_between(t, lo, hi, color=color, alpha=0.25, lw=0, gid="full_rate_band")
        return True

    def time_axis(self, axes_col):
        """Stretch the first ``zoom`` s of a column's (shared) time axis."""
        from .figures import split_time_axis

        if not self.t.size:
            return False
        t0, t1 = float(self.t[0]), float(self.t[-1])
        split = split_time_axis(axes_col[0], t0, t1, self.zoom)
        if split:
            for ax in axes_col[1:]:
                ax.axvline(t0 + self.zoom, color="0.6", lw=0.7, ls=(0, (1, 3)), gid="zoom_edge")
        return split

    def xlabel(self, split):
        return "t [s]" + (f" (first {self.zoom:g} s stretched)" if split else "")

    def mark(self, axes):
        if self.events:
            mark_events(axes, self.events)


def _load_events(run_dir):
    from .event_marks import load_events

    try:
        return load_events(run_dir / "events.csv")
    except Exception:
        return []


def _band_decimate(t, lo, hi, max_points):
    """Min of ``lo`` and max of ``hi`` per bucket (at most about ``max_points`` buckets)."""
    n = t.size
    if not max_points or n <= max_points:
        return t, lo, hi
    b = int(math.ceil(n / max_points))
    m = (n // b) * b
    tt = t[:m].reshape(-1, b)[:, 0]
    with np.errstate(invalid="ignore"):
        ll = np.nanmin(np.where(np.isnan(lo[:m]), np.inf, lo[:m]).reshape(-1, b), axis=1)
        hh = np.nanmax(np.where(np.isnan(hi[:m]), -np.inf, hi[:m]).reshape(-1, b), axis=1)
    ll = np.where(np.isinf(ll), np.nan, ll)
    hh = np.where(np.isinf(hh), np.nan, hh)
    if m < n:
        tt = np.append(tt, t[m])
        ll = np.append(ll, np.nanmin(lo[m:]) if np.any(np.isfinite(lo[m:])) else np.nan)
        hh = np.append(hh, np.nanmax(hi[m:]) if np.any(np.isfinite(hi[m:])) else np.nan)
    return tt, ll, hh


def _abs_band(lo, hi):
    """The band of |x| from the band of x."""
    a, b = np.abs(lo), np.abs(hi)
    top = np.maximum(a, b)
    bottom = np.where((lo <= 0) & (hi >= 0), np.nan, np.minimum(a, b))
    return np.where(np.isfinite(bottom) & (bottom > 0), bottom, top * 1e-3), top


def _tail(t, y, t0):
    m = t >= t0
    return t[m], y[m]


# ----------------------------------------------------------------------------------------------
# scenario kind


def scenario_kind(system) -> str:
    """``formation``, ``comparison`` or ``vehicles`` (module docstring)."""
    from .figures import formation_roles

    vehicles = list(getattr(system, "vehicles", []) or [])
    scen = getattr(system, "scenario", None)
    if len(vehicles) >= 2 and getattr(scen, "formation", None):
        return "formation"
    leader, followers = formation_roles(system) if len(vehicles) >= 2 else (None, [])
    if leader is not None:
        for f in followers:
            side = M._value(system, f.reference, "side") if f.reference else None
            try:
                if side is not None and int(side) != 0:
                    return "formation"
            except (TypeError, ValueError):
                pass
    try:
        if len(vehicles) >= 2 and M.varied_parameters(system):
            return "comparison"
    except Exception:
        pass
    return "vehicles"


# ----------------------------------------------------------------------------------------------
# figures


def plot_trajectories(ctx: _Ctx, vehicles, path: Path) -> Path | None:
    """3-D paths of all vehicles (z down: the depth axis is inverted) and the top view; the
    references in black dashes on top of the paths (a tracked reference would hide under its
    path otherwise)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from mpl_toolkits.mplot3d import Axes3D  # noqa: F401  (registers the 3d projection)

    from .figures import legend_below

    have = []
    for v in vehicles:
        chs = ctx.sig(v)["channels"]
        if all(chs[c]["meas"] is not None for c in ("x", "y", "z")):
            have.append(v)
    if not have:
        log.warning("plots: no vehicle has recorded x, y, z; trajectory_3d.png skipped")
        return None
    fig = Figure(figsize=(13, 6.4))
    fig.subplots_adjust(left=0.02, right=0.97, bottom=0.14, top=0.93, wspace=0.12)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    ax2 = fig.add_subplot(1, 2, 2)
    colors = [f"C{i % 10}" for i in range(len(have))]
    max_points = max(200, ctx.max_points // 4) if len(have) > 8 else ctx.max_points
    any_ref = False
    many = len(have) > 8          # collections: one artist per style instead of hundreds
    acc = {"p3": [], "p2": [], "r3": [], "r2": [], "s": [], "c": []}
    for v, col in zip(have, colors):
        chs = ctx.sig(v)["channels"]
        k = _stride(ctx.t.size, max_points)    # one index set for x, y, z (smooth paths)
        x, y, z = (chs[c]["meas"][::k] for c in ("x", "y", "z"))
        ref = all(chs[c]["des"] is not None for c in ("x", "y", "z"))
        any_ref |= ref
        if ref:
            xd, yd, zd = (chs[c]["des"][::k] for c in ("x", "y", "z"))
        if many:
            acc["p3"].append(np.column_stack((x, y, z)))
            acc["p2"].append(np.column_stack((y, x)))
            acc["s"].append((x[0], y[0], z[0]))
            acc["c"].append(col)
            if ref:
                acc["r3"].append(np.column_stack((xd, yd, zd)))
                acc["r2"].append(np.column_stack((yd, xd)))
            continue
        ax.plot(x, y, z, color=col, lw=1.2, label=v.name)
        ax.scatter([x[0]], [y[0]], [z[0]], color=col, marker="o", s=14)
        ax2.plot(y, x, color=col, lw=1.2, label=v.name)
        ax2.plot([y[0]], [x[0]], "o", color=col, ms=4)
        if ref:
            ax.plot(xd, yd, zd, color="k", lw=0.8, ls=(0, (3, 3)), alpha=0.9, zorder=5)
            ax2.plot(yd, xd, color="k", lw=0.8, ls=(0, (3, 3)), alpha=0.9, zorder=5)
    if many:
        from matplotlib.collections import LineCollection
        from mpl_toolkits.mplot3d.art3d import Line3DCollection

        ax.add_collection3d(Line3DCollection(acc["p3"], colors=acc["c"], linewidths=1.2))
        S = np.array(acc["s"])
        ax.scatter(S[:, 0], S[:, 1], S[:, 2], c=acc["c"], marker="o", s=14)
        ax2.add_collection(LineCollection(acc["p2"], colors=acc["c"], linewidths=1.2))
        ax2.scatter(S[:, 1], S[:, 0], c=acc["c"], marker="o", s=14)
        if acc["r3"]:
            ax.add_collection3d(Line3DCollection(acc["r3"], colors="k", linewidths=0.8,
                                                 linestyles=(0, (3, 3)), alpha=0.9))
            ax2.add_collection(LineCollection(acc["r2"], colors="k", linewidths=0.8,
                                              linestyles=(0, (3, 3)), alpha=0.9, zorder=5))
        P3 = np.vstack(acc["p3"] + acc["r3"])
        ax.auto_scale_xyz(P3[:, 0], P3[:, 1], P3[:, 2])
        ax2.autoscale_view()
    ax.set_xlabel("x (north) [m]")
    ax.set_ylabel("y (east) [m]")
    ax.set_zlabel("z (down) [m]")
    ax.invert_zaxis()
    ax.set_title("trajectories" + (" and references" if any_ref else ""))
    ax2.set_xlabel("y (east) [m]")
    ax2.set_ylabel("x (north) [m]")
    ax2.set_aspect("equal", adjustable="datalim")
    ax2.grid(True, alpha=0.3)
    ax2.set_title("top view")
    entries = [(v.name, dict(color=col, lw=1.2)) for v, col in zip(have, colors)] \
        if len(have) <= 8 else [("path (colour: vehicle)", dict(color="0.3", lw=1.2))]
    entries.append(("start", dict(ls="none", marker="o", color="0.3", ms=4)))
    if any_ref:
        entries.append(("reference", dict(color="k", lw=0.8, ls=(0, (3, 3)))))
    legend_below(fig, entries, ncol=min(len(entries), 6))
    return _save(fig, path, ctx.dpi)


def plot_errors(ctx: _Ctx, v, path: Path) -> Path | None:
    """Per channel: |e| against ρ on a log axis over the whole run and a zoom on the first
    ``plots.zoom`` s; strict violations and re-arms marked; ρ only for a
    law with a prescribed envelope (:func:`pppauv_cosim.results.figures.envelope_figure`)."""
    from .figures import envelope_figure

    sig = ctx.sig(v)
    chs = sig["channels"]
    if all(chs[c]["e"] is None for c in M.CHANNELS):
        log.warning("plots: %s has no tracking error signals; %s skipped", v.name, path.name)
        return None
    fig, axes = envelope_figure(ctx.series, sig, v, zoom=ctx.zoom, t_after=ctx.t_after,
                                max_points=ctx.max_points, cache=ctx.cache)
    for i, c in enumerate(M.CHANNELS):
        ctx.band(axes[i, 0], v, c, "e", transform=_abs_band)
    ctx.mark(axes)
    return _save(fig, path, ctx.dpi)


def plot_formation(ctx: _Ctx, vehicles, kind: str, path: Path) -> Path | None:
    """Formation figures (:mod:`pppauv_cosim.results.figures`): ``kind`` 'frame' (followers in
    the leader's frame against their slots), 'distances', 'top' (shape at several instants)."""
    from . import figures as F

    leader, followers = F.formation_roles(ctx.system)
    if leader is None:
        return None
    sigs = {v.name: ctx.sig(v) for v in vehicles}
    if kind == "frame":
        fig, _ = F.formation_frame_figure(ctx.t, sigs, leader, followers, ctx.max_points,
                                          cache=ctx.cache, zoom=ctx.zoom)
    elif kind == "distances":
        fig, _ = F.distances_figure(ctx.t, sigs, [leader] + followers, ctx.max_points,
                                    cache=ctx.cache)
    else:
        fig, _ = F.formation_top_figure(ctx.t, sigs, [leader] + followers)
    return _save(fig, path, ctx.dpi)


def plot_formation_errors(ctx: _Ctx, vehicles, path: Path) -> Path | None:
    """|e| of every vehicle per channel (log), the whole formation in one view."""
    from .figures import _legend_lines, _log_axis

    from .figures import LEGEND_MAX, add_lines

    fig, axes = _figure(5, 1, 11.0, 1.7, cache=ctx.cache, key="formation_errors")
    many = len(vehicles) > LEGEND_MAX
    mp = max(300, ctx.max_points // 4) if many else ctx.max_points
    coll = {i: ([], []) for i in range(5)}
    for k, v in enumerate(vehicles):
        chs = ctx.sig(v)["channels"]
        for i, c in enumerate(M.CHANNELS):
            e = chs[c]["e"]
            if e is None:
                continue
            ae = np.abs(e)
            m = ae > 0
            tt, yy = decimate(chs[c]["e_t"][m], ae[m], mp)
            if many:
                coll[i][0].append(np.column_stack((tt, yy)))
                coll[i][1].append(f"C{k % 10}")
            else:
                axes[i, 0].plot(tt, yy, color=f"C{k % 10}", lw=0.8, label=v.name)
    for i, c in enumerate(M.CHANNELS):
        _log_axis(axes[i, 0])
        if coll[i][0]:
            add_lines(axes[i, 0], coll[i][0], coll[i][1], lw=0.8)
        axes[i, 0].set_ylabel("|e| " + CH_LABEL[c])
        axes[i, 0].grid(True, alpha=0.3)
        tol = float(get_param("metrics", "tol_angle" if c in M.ANGLES else "tol_position",
                              settings=ctx.settings))
        axes[i, 0].axhline(tol, color="0.4", lw=0.8, ls=":", label="_tol")
    axes[0, 0].set_title(f"tracking error |e| of every vehicle ({len(vehicles)}), log")
    entries = [("|e| (colour: vehicle)", dict(color="0.3", lw=0.8)),
               ("settling tolerance", dict(color="0.4", lw=0.8, ls=":"))]
    leg = _legend_lines(fig, axes[0, 0], entries, ncol=6)
    if leg is not None and len(vehicles) <= 8:
        from .figures import legend_below

        leg.remove()
        legend_below(fig, [(v.name, dict(color=f"C{k % 10}", lw=0.8))
                           for k, v in enumerate(vehicles)] + entries[1:], ncol=6)
    axes[-1, 0].set_xlabel("t [s]")
    ctx.mark(axes)
    return _save(fig, path, ctx.dpi)


def plot_animation(ctx: _Ctx, vehicles, path: Path) -> Path | None:
    """The formation as an animation (``plots.animate``; GIF with Pillow, MP4 with ffmpeg)."""
    from . import figures as F

    leader, followers = F.formation_roles(ctx.system)
    order = [leader] + followers if leader is not None else list(vehicles)
    sigs = {v.name: ctx.sig(v) for v in order}
    p = F.animate_formation(ctx.t, sigs, order, path)
    return Path(p) if p else None


def plot_control(ctx: _Ctx, v, path: Path) -> Path | None:
    """τ (left) and U (right) per channel."""
    from .figures import legend_below

    sig = ctx.sig(v)
    chs = sig["channels"]
    if all(chs[c]["tau"] is None and chs[c]["U"] is None for c in M.CHANNELS):
        log.warning("plots: %s has neither tau nor U signals; %s skipped", v.name, path.name)
        return None
    fig, axes = _figure(5, 2, cache=ctx.cache, key="control")
    banded = False
    for i, c in enumerate(M.CHANNELS):
        ch = chs[c]
        for j, (y, lab, kind) in enumerate(((ch["tau"], "τ " + TAU_LABEL[c], "tau"),
                                            (ch["U"], f"U {CH_LABEL[c].split()[0]} "
                                                      f"[{ACC_UNIT[c]}]", "U"))):
            ax = axes[i, j]
            col = "C0" if j == 0 else "C2"
            if y is None:
                ax.text(0.5, 0.5, "no signal", transform=ax.transAxes, ha="center")
            else:
                ctx.line(ax, sig["tc"], y, color=col, lw=0.9)
                banded |= ctx.band(ax, v, c, kind, t_lag=sig["lag"], color=col)
            ax.set_ylabel(lab)
            ax.grid(True, alpha=0.3)
    split = [ctx.time_axis(axes[:, j]) for j in range(2)][0]
    axes[0, 0].set_title(f"{v.name}: generalized forces τ")
    axes[0, 1].set_title("virtual control U (η̈ coordinates)")
    for ax in axes[-1]:
        ax.set_xlabel(ctx.xlabel(split))
    entries = [("τ (recorded samples)", dict(color="C0", lw=0.9)),
               ("U (recorded samples)", dict(color="C2", lw=0.9))]
    if banded:
        entries.append(("min/max over every step", dict(color="0.5", lw=6, alpha=0.25)))
    if split:
        entries.append((f"end of the stretched first {ctx.zoom:g} s",
                        dict(color="0.6", lw=0.7, ls=(0, (1, 3)))))
    legend_below(fig, entries)
    ctx.mark(axes)
    return _save(fig, path, ctx.dpi)


def plot_disturbance(ctx: _Ctx, v, path: Path) -> Path | None:
    """Ûd against dist_* (left) and the residual Ud − Ûd (right, when the true Ud is known)."""
    from .figures import legend_below

    sig = ctx.sig(v)
    chs = sig["channels"]
    if all(chs[c]["Ud_hat"] is None for c in M.CHANNELS):
        log.warning("plots: %s has no Ud_hat signals; %s skipped", v.name, path.name)
        return None
    fig, axes = _figure(5, 2, cache=ctx.cache, key="disturbance")
    tc = sig["tc"]
    known = sig["info"]["ud_known"]
    banded = False
    for i, c in enumerate(M.CHANNELS):
        ch = chs[c]
        ax, axr = axes[i]
        unit = f"[{ACC_UNIT[c]}]"
        if ch["Ud_hat"] is not None:
            ctx.line(ax, tc, ch["Ud_hat"], color="C0", lw=0.8, label="Ûd")
        if ch["Ud"] is not None:
            ctx.line(ax, tc, ch["Ud"], color="k", lw=1.0, ls="--",
                     label="Ud (dist_*)" if known else "dist_* (not the full Ud)")
        ax.set_ylabel(f"Ud {CH_LABEL[c].split()[0]} {unit}")
        ax.grid(True, alpha=0.3)
        if ch["residual"] is not None:
            tr, rr = _tail(tc, ch["residual"], ctx.t_res)
            ctx.line(axr, tr, rr, color="C1", lw=0.8)
            banded |= ctx.band(axr, v, c, "residual", t_lag=sig["lag"], t_from=ctx.t_res,
                               color="C1")
        else:
            axr.text(0.5, 0.5, "true Ud unknown", transform=axr.transAxes, ha="center")
        axr.set_ylabel(f"Ud − Ûd {CH_LABEL[c].split()[0]} {unit}")
        axr.grid(True, alpha=0.3)
    split = ctx.time_axis(axes[:, 0])
    axes[0, 0].set_title(f"{v.name}: disturbance estimate (observer "
                         f"{sig['info'].get('observer') or '?'})")
    axes[0, 1].set_title(f"residual Ud − Ûd, t ≥ {ctx.t_res:.6g} s" + ("" if known else
                                               f" ({sig['info']['ud_source']})"[:70]))
    axes[-1, 0].set_xlabel(ctx.xlabel(split))
    axes[-1, 1].set_xlabel("t [s]")
    entries = [("Ûd (estimate)", dict(color="C0", lw=0.8)),
               ("Ud (dist_*)" if known else "dist_* (not the full Ud)",
                dict(color="k", lw=1.0, ls="--")),
               ("residual Ud − Ûd", dict(color="C1", lw=0.8))]
    if banded:
        entries.append(("residual min/max over every step", dict(color="C1", lw=6, alpha=0.25)))
    legend_below(fig, entries)
    ctx.mark(axes)
    return _save(fig, path, ctx.dpi)


def plot_comparison(ctx: _Ctx, vehicles, labels: dict, path: Path) -> Path | None:
    """Per channel, every vehicle side by side: e (time axis with the transient stretched),
    |e| (log) against the settling tolerance, U and, where known, |Ud − Ûd| (log)."""
    from .figures import _log_axis, legend_below

    sigs = [(v, ctx.sig(v)) for v in vehicles]
    with_res = any(s["channels"][c]["residual"] is not None for _, s in sigs for c in M.CHANNELS)
    cols = 4 if with_res else 3
    fig, axes = _figure(5, cols, width=18 if with_res else 14.5, cache=ctx.cache,
                        key=("comparison", cols))
    for k, (v, s) in enumerate(sigs):
        col = f"C{k % 10}"
        lab = labels.get(v.name, v.name)
        for i, c in enumerate(M.CHANNELS):
            ch = s["channels"][c]
            if ch["e"] is not None:
                ctx.line(axes[i, 0], ch["e_t"], ch["e"], color=col, lw=0.9, label=lab)
                ae = np.abs(ch["e"])
                m = ae > 0
                ctx.line(axes[i, 1], ch["e_t"][m], ae[m], color=col, lw=0.8)
            if ch["U"] is not None:
                ctx.line(axes[i, 2], s["tc"], ch["U"], color=col, lw=0.8)
            if with_res and ch["residual"] is not None:
                # |Ud − Ûd| on a log axis, the widest band first (drawn underneath): a ±0.005
                # band stays visible next to a ±0.4 one
                tr, rr = _tail(s["tc"], ch["residual"], ctx.t_res)
                ar = np.abs(rr)
                mr = ar > 0
                width = float(np.max(ar)) if ar.size else 0.0
                tt, yy = decimate(tr[mr], ar[mr], ctx.max_points)
                axes[i, 3].plot(tt, yy, color=col, lw=0.7, alpha=0.9,
                                zorder=3 + 1.0 / (1.0 + width))
    for i, c in enumerate(M.CHANNELS):
        axes[i, 0].set_ylabel("e " + CH_LABEL[c])
        axes[i, 1].set_ylabel("|e| " + CH_LABEL[c])
        axes[i, 2].set_ylabel(f"U {CH_LABEL[c].split()[0]} [{ACC_UNIT[c]}]")
        _log_axis(axes[i, 1])
        tol = float(get_param("metrics", "tol_angle" if c in M.ANGLES else "tol_position",
                              settings=ctx.settings))
        axes[i, 1].axhline(tol, color="0.4", lw=0.8, ls=":")
        if with_res:
            axes[i, 3].set_ylabel(f"|Ud − Ûd| [{ACC_UNIT[c]}]")
        for ax in axes[i]:
            ax.grid(True, alpha=0.3)
    split = ctx.time_axis(axes[:, 0])
    ctx.time_axis(axes[:, 2])
    axes[0, 0].set_title("tracking error e")
    axes[0, 1].set_title("|e| (log) and the settling tolerance")
    axes[0, 2].set_title("virtual control U")
    if with_res:
        axes[0, 3].set_title(f"observer residual |Ud − Ûd| (log), t ≥ {ctx.t_res:.6g} s")
        for i in range(5):
            if axes[i, 3].lines:
                _log_axis(axes[i, 3])
    entries = [(labels.get(v.name, v.name), dict(color=f"C{k % 10}", lw=0.9))
               for k, (v, _) in enumerate(sigs)]
    entries.append(("settling tolerance", dict(color="0.4", lw=0.8, ls=":")))
    legend_below(fig, entries, ncol=min(len(entries), 6))
    for j, ax in enumerate(axes[-1]):
        ax.set_xlabel(ctx.xlabel(split) if j in (0, 2) else "t [s]")
    ctx.mark(axes)
    return _save(fig, path, ctx.dpi)


# ----------------------------------------------------------------------------------------------
# which figures


def detail_vehicles(system, settings=None, rows=None) -> list:
    """The vehicles that get per-vehicle figures (module docstring). ``rows``: the metrics rows
    (to rank followers by max|e| after the window; without them the first followers)."""
    from .figures import formation_roles

    st = M.merged_settings(system, settings)
    vehicles = list(getattr(system, "vehicles", []) or [])
    nmax = int(get_param("plots", "max_vehicles", settings=st))
    if scenario_kind(system) != "formation":
        return vehicles[:nmax]
    leader, followers = formation_roles(system)
    if leader is None:
        return vehicles[:nmax]
    k = int(get_param("plots", "detail_followers", settings=st))
    if rows:
        worst: dict = {}
        for r in rows:
            x = r.get("max_abs_e_after")
            try:
                x = float(x)
            except (TypeError, ValueError):
                continue
            if math.isfinite(x):
                worst[r.get("vehicle")] = max(worst.get(r.get("vehicle"), 0.0), x)
        followers = sorted(followers, key=lambda f: -worst.get(f.name, -1.0))
    picked = {leader.name} | {f.name for f in followers[:max(0, k)]}
    return [v for v in vehicles if v.name in picked][:nmax]


def plot_slot_error(ctx, vehicles, path: Path):
    """slot_error.png: e_slot per follower with its link's arrivals and losses."""
    from .link_metrics import link_events, slot_errors

    errs = slot_errors(ctx.series, ctx.system)
    if not errs:
        return None
    events = link_events(ctx.series, ctx.system)
    fig, axes = _figure(len(errs), 1, width=11.0, height_per_row=2.4, cache=None,
                        key="slot_error")
    axes = np.atleast_1d(axes).ravel()
    for ax, (name, e) in zip(axes, errs.items()):
        ctx.line(ax, ctx.t, e, lw=0.8, label=f"{name}: e_slot vs the actual leader")
        ax.set_yscale("log")
        ax.set_ylabel("e_slot [m]")
        rec = [r["time"] for r in events if r["receiver"] == name and r["event"] == "received"]
        lost = [r["time"] for r in events if r["receiver"] == name and r["event"] == "lost"]
        if rec or lost:
            tw = ax.twinx()
            if rec:
                tw.plot(rec, np.ones(len(rec)), "|", color="tab:green", ms=8,
                        label="packet arrivals")
            if lost:
                tw.plot(lost, np.zeros(len(lost)), "x", color="tab:red", ms=4, label="lost")
            tw.set_ylim(-0.5, 1.5)
            tw.set_yticks([0, 1], ["lost", "arrived"])
            tw.legend(loc="upper right", fontsize=7)
        ax.legend(loc="upper left", fontsize=7)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    fig.subplots_adjust(right=0.93)
    return _save(fig, path, ctx.dpi)


def plan(system, settings=None, rows=None) -> list:
    """[(file name, figure function, args)] of a run's figures, by scenario kind."""
    st = M.merged_settings(system, settings)
    vehicles = list(getattr(system, "vehicles", []) or [])
    kind = scenario_kind(system)
    jobs = []
    if vehicles:
        jobs.append(("trajectory_3d.png", plot_trajectories, (vehicles,)))
    if kind == "formation":
        jobs.append(("formation_errors.png", plot_formation_errors, (vehicles,)))
        for fk in ("frame", "distances", "top"):
            jobs.append((f"formation_{fk}.png", plot_formation, (vehicles, fk)))
        from .link_metrics import has_link
        if has_link(system):
            jobs.append(("slot_error.png", plot_slot_error, (vehicles,)))
    if kind == "comparison":
        varied = M.varied_parameters(system)
        keys = [k for k in get_param("metrics", "label_keys", settings=st) if k in varied] \
            or varied[:3]
        labels = {v.name: ", ".join(f"{M._value(system, v.controller, k)}" for k in keys)
                  for v in vehicles if v.controller}
        cmp_v = [v for v in vehicles if v.controller]
        jobs.append(("comparison.png", plot_comparison, (cmp_v, labels)))
    for v in detail_vehicles(system, st, rows):
        n = _safe_name(v.name)
        jobs.append((f"errors_{n}.png", plot_errors, (v,)))
        jobs.append((f"control_{n}.png", plot_control, (v,)))
        jobs.append((f"disturbance_{n}.png", plot_disturbance, (v,)))
    if vehicles and get_param("plots", "animate", settings=st):
        fmt = str(get_param("plots", "animation_format", settings=st))
        jobs.append((f"formation.{fmt}", plot_animation, (vehicles,)))
    return jobs


# ----------------------------------------------------------------------------------------------
# hook


def make_plots(run_dir, series, system, settings=None, *, only=None, progress=None,
               rows=None, envelope=None) -> list:
    """Hook of the master (after a successful run): write the PNG figures into ``run_dir``.
    Returns the paths written. A figure that fails is logged as a warning and skipped.

    ``only``: file names (or stems) to draw, of :func:`plan`'s; ``progress(text)``: called per
    figure; ``rows``: the metrics rows (default: metrics.json of the run folder);
    ``envelope``: a :class:`pppauv_cosim.results.envelope.Envelope` (default: the online
    metrics' one, or envelope.npz of the run folder)."""
    written: list = []
    try:
        ctx = _Ctx(run_dir, series, system, settings)
    except Exception as exc:   # never fail the run because of a plot
        log.warning("plots: skipped (%s: %s)", type(exc).__name__, exc)
        return written
    try:        # envelope.npz also without figures: `pppauv-cosim plot` draws them later
        from . import envelope as E

        ctx.envelope = envelope if envelope is not None else E.for_run(system, ctx.run_dir)
    except Exception as exc:
        log.warning("plots: no full-rate min/max bands (%s: %s)", type(exc).__name__, exc)
    if not get_param("plots", "enabled", settings=ctx.settings):
        return written
    if ctx.t.size < 2:
        log.warning("plots: fewer than two samples; no figures")
        return written
    if rows is None:
        rows = _metrics_rows(ctx.run_dir)
    try:
        jobs = plan(system, ctx.settings, rows)
    except Exception as exc:
        log.warning("plots: skipped (%s: %s)", type(exc).__name__, exc)
        return written
    vehicles = list(getattr(system, "vehicles", []) or [])
    nd = len([j for j in jobs if j[0].startswith("errors_")])
    if scenario_kind(system) == "formation" and nd < len(vehicles):
        log.info("plots: per-vehicle figures for %d of %d vehicles (plots.detail_followers)",
                 nd, len(vehicles))
    if only:
        want = {str(x) for x in only} | {f"{x}.png" for x in only}
        jobs = [j for j in jobs if j[0] in want or j[0].rsplit(".", 1)[0] in want]
    workers = int(get_param("plots", "workers", settings=ctx.settings))
    t0 = time.perf_counter()
    report = _Progress(progress, len(jobs), t0)
    try:
        if workers >= 2 and len(jobs) >= 4 and hasattr(os, "fork") and (os.cpu_count() or 1) >= 2:
            paths = _run_forked(ctx, jobs, report)
        else:
            paths = []
            for j in jobs:
                p = _run_one(ctx, *j)
                report.done(j[0], p is not None)
                paths.append(p)
    finally:
        report.close()
    return written + [p for p in paths if p is not None]


def _metrics_rows(run_dir):
    try:
        return json.loads((Path(run_dir) / "metrics.json").read_text()).get("rows")
    except (OSError, ValueError, AttributeError):
        return None


class _Progress:
    """One line per finished figure; between two of them a line at least every
    :data:`QUIET_SECONDS` (a ticker thread), so the post-processing is never silent for long."""

    QUIET_SECONDS = 1.5

    def __init__(self, fn, n, t0):
        import threading

        self.fn, self.n, self.t0, self.k = fn, n, t0, 0
        self.lock = threading.Lock()
        self.last = time.perf_counter()
        self.stop = threading.Event()
        self.ticker = None
        if fn is not None and n:
            self.ticker = threading.Thread(target=self._tick, daemon=True, name="plots-progress")
            self.ticker.start()

    def _say(self, text):
        try:
            self.fn(text)
        except Exception:
            pass
        self.last = time.perf_counter()

    def _tick(self):
        while not self.stop.wait(0.25):
            with self.lock:
                if time.perf_counter() - self.last >= self.QUIET_SECONDS:
                    self._say(f"figures: {self.k}/{self.n} drawn "
                              f"({time.perf_counter() - self.t0:.1f} s)")

    def done(self, name, ok):
        with self.lock:
            self.k += 1
            if self.fn is not None:
                self._say(f"figure {self.k}/{self.n}: {name}" + ("" if ok else " (skipped)") +
                          f" ({time.perf_counter() - self.t0:.1f} s)")

    def close(self):
        self.stop.set()
        if self.ticker is not None:
            self.ticker.join()


def _cost(job) -> float:
    """Relative drawing time of a figure (to split them between two processes)."""
    name = job[0]
    if name.startswith("comparison"):
        return 2.0
    if name.startswith(("errors_", "control_", "disturbance_", "trajectory")):
        return 1.0
    if name.endswith((".gif", ".mp4")):
        return 6.0
    return 0.4


def _run_forked(ctx, jobs, report) -> list:
    """Draw ``jobs`` in this process and a forked child (half the drawing time each on two
    cores; the child shares the series copy-on-write). The child reports each figure on a pipe
    (read by a thread: its figures are reported as they finish); if it dies, its figures are
    drawn here."""

    # whole groups of one layout per process (a reused figure pays within a process), the
    # largest group first to the less loaded side; a group above half the total is split
    groups: dict = {}
    for i, j in enumerate(jobs):
        groups.setdefault(j[0].split("_", 1)[0] if "_" in j[0] else j[0], []).append(i)
    total = sum(_cost(j) for j in jobs)
    parts = []
    for g in groups.values():
        cost = sum(_cost(jobs[i]) for i in g)
        if cost > total / 2 and len(g) > 1:
            parts += [g[: len(g) // 2], g[len(g) // 2:]]
        else:
            parts.append(g)
    parts.sort(key=lambda g: -sum(_cost(jobs[i]) for i in g))
    mine, theirs, load = [], [], [0.0, 0.0]
    for g in parts:
        side = 0 if load[0] <= load[1] else 1
        (mine if side == 0 else theirs).extend(g)
        load[side] += sum(_cost(jobs[i]) for i in g)
    mine.sort()
    theirs.sort()
    rfd, wfd = os.pipe()
    pid = os.fork()
    if pid == 0:     # pragma: no cover - the child (coverage does not follow os._exit)
        code = 0
        try:
            os.close(rfd)
            msgs: list = []
            grab = logging.Handler(logging.WARNING)
            grab.emit = lambda rec: msgs.append(rec.getMessage())
            log.handlers, log.propagate = [grab], False     # the parent logs them
            for i in theirs:
                p = _run_one(ctx, *jobs[i])
                os.write(wfd, (json.dumps([i, str(p) if p else None, msgs]) + "\n").encode())
                msgs.clear()
        except BaseException:
            code = 1
        finally:
            os._exit(code)
    os.close(wfd)
    import threading

    got: dict = {}

    def reader():          # the child's figures, reported as they come
        buf = b""
        while True:
            try:
                chunk = os.read(rfd, 65536)
            except OSError:
                return
            if not chunk:
                return
            buf += chunk
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                i, p, msgs = json.loads(line)
                for m in msgs:
                    log.warning("%s", m)
                got[i] = Path(p) if p else None
                report.done(jobs[i][0], p is not None)

    th = threading.Thread(target=reader, daemon=True, name="plots-child")
    th.start()
    results: dict = {}
    try:
        for i in mine:
            results[i] = _run_one(ctx, *jobs[i])
            report.done(jobs[i][0], results[i] is not None)
    finally:
        _, status = os.waitpid(pid, 0)
        th.join()
        os.close(rfd)
    for i in theirs:
        if i in got:
            results[i] = got[i]
        else:            # the child ended early: draw what it did not report
            log.warning("plots: the second drawing process ended (status %s); %s drawn here",
                        status, jobs[i][0])
            results[i] = _run_one(ctx, *jobs[i])
            report.done(jobs[i][0], results[i] is not None)
    return [results[i] for i in range(len(jobs))]


def _run_one(ctx, name, fn, args):
    try:
        return fn(ctx, *args, ctx.run_dir / name)
    except Exception as exc:
        log.warning("plots: %s failed (%s: %s)", name, type(exc).__name__, exc)
        return None
