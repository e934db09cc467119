"""PNG figures of a run, like the paper's (matplotlib, Agg canvas, no pyplot state).

:func:`make_plots` is the hook the master calls after a successful run. Files in the run folder:

* ``trajectory_3d.png`` -- every vehicle's path x, y, z (NED, depth axis pointing down) with its
  reference dashed, and a top view (east horizontal, north vertical);
* ``errors_<vehicle>.png`` -- tracking error per channel inside its ±ρ envelope: the whole run and
  the "after" window (:mod:`pppauv_cosim.defaults` ``metrics.after``);
* ``control_<vehicle>.png`` -- τ (generalized forces) and U (virtual control) per channel;
* ``disturbance_<vehicle>.png`` -- Ûd against the plant's dist_* per channel, and the residual
  Ud − Ûd when the true disturbance is known;
* ``slot_error.png`` -- a formation's slot error against the actual leader with the packet
  arrivals and losses of each follower's acoustic link (:mod:`.link_metrics`);
* ``comparison.png`` -- when the vehicles' controllers differ (e.g. ``law`` or ``observer``): the
  error of every vehicle per channel (linear and log |e|) and, where known, the residual.

Signals and time bases come from :func:`pppauv_cosim.results.metrics.vehicle_signals`. Long series are
decimated per line with a min/max-preserving rule (``plots.max_points``). A figure that fails is
skipped with a logged warning; :func:`make_plots` never raises for a plotting problem.
"""
from __future__ import annotations

import logging
import math
import re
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


# ----------------------------------------------------------------------------------------------
# helpers


def _stride(n: int, max_points) -> int:
    return max(1, int(math.ceil(n / max_points))) if max_points else 1


def _safe_name(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name) or "vehicle"


def _figure(rows, cols, width=11.0, height_per_row=1.9):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    # fixed margins: constrained layout would double the time per figure
    fig = Figure(figsize=(width, max(2.5, height_per_row * rows + 0.8)))
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False, sharex="col")
    fig.subplots_adjust(left=0.75 / width, right=1 - 0.2 / width, bottom=0.55 / fig.get_figheight(),
                        top=1 - 0.35 / fig.get_figheight(), hspace=0.18, wspace=0.12 + 0.5 / width * cols)
    return fig, axes


def _save(fig, path: Path, dpi) -> Path:
    fig.savefig(path, dpi=dpi)
    fig.clear()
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

    def sig(self, v):
        if v.name not in self._sig:
            self._sig[v.name] = M.vehicle_signals(self.series, self.system, v, self.settings)
        return self._sig[v.name]

    def line(self, ax, t, y, *args, **kw):
        tt, yy = decimate(t, y, self.max_points)
        return ax.plot(tt, yy, *args, **kw)


def _tail(t, y, t0):
    m = t >= t0
    return t[m], y[m]


# ----------------------------------------------------------------------------------------------
# figures


def plot_trajectories(ctx: _Ctx, vehicles, path: Path) -> Path | None:
    """3-D paths of all vehicles (z down: the depth axis is inverted) and the top view."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from mpl_toolkits.mplot3d import Axes3D  # noqa: F401  (registers the 3d projection)

    have = []
    for v in vehicles:
        chs = ctx.sig(v)["channels"]
        if all(chs[c]["meas"] is not None for c in ("x", "y", "z")):
            have.append(v)
    if not have:
        log.warning("plots: no vehicle has recorded x, y, z; trajectory_3d.png skipped")
        return None
    fig = Figure(figsize=(13, 6))
    fig.subplots_adjust(left=0.02, right=0.97, bottom=0.09, top=0.93, wspace=0.12)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    ax2 = fig.add_subplot(1, 2, 2)
    colors = [f"C{i % 10}" for i in range(len(have))]
    for v, col in zip(have, colors):
        chs = ctx.sig(v)["channels"]
        k = _stride(ctx.t.size, ctx.max_points)    # one index set for x, y, z (smooth paths)
        x, y, z = (chs[c]["meas"][::k] for c in ("x", "y", "z"))
        ax.plot(x, y, z, color=col, lw=1.2, label=v.name)
        ax.scatter([x[0]], [y[0]], [z[0]], color=col, marker="o", s=14)
        ax2.plot(y, x, color=col, lw=1.2, label=v.name)
        ax2.plot([y[0]], [x[0]], "o", color=col, ms=4)
        if all(chs[c]["des"] is not None for c in ("x", "y", "z")):
            xd, yd, zd = (chs[c]["des"][::k] for c in ("x", "y", "z"))
            ax.plot(xd, yd, zd, color=col, lw=0.9, ls="--", alpha=0.8)
            ax2.plot(yd, xd, color=col, lw=0.9, ls="--", alpha=0.8)
    ax.set_xlabel("x (north) [m]")
    ax.set_ylabel("y (east) [m]")
    ax.set_zlabel("z (down) [m]")
    ax.invert_zaxis()
    ax.set_title("trajectories (solid) and references (dashed)")
    ax.legend(loc="upper left", fontsize="small")
    ax2.set_xlabel("y (east) [m]")
    ax2.set_ylabel("x (north) [m]")
    ax2.set_aspect("equal", adjustable="datalim")
    ax2.grid(True, alpha=0.3)
    ax2.set_title("top view")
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
                                max_points=ctx.max_points)
    mark_events(axes, ctx.run_dir / "events.csv")   # scenario events (issue 15)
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
        fig, _ = F.formation_frame_figure(ctx.t, sigs, leader, followers, ctx.max_points)
    elif kind == "distances":
        fig, _ = F.distances_figure(ctx.t, sigs, [leader] + followers, ctx.max_points)
    else:
        fig, _ = F.formation_top_figure(ctx.t, sigs, [leader] + followers)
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
    sig = ctx.sig(v)
    chs = sig["channels"]
    if all(chs[c]["tau"] is None and chs[c]["U"] is None for c in M.CHANNELS):
        log.warning("plots: %s has neither tau nor U signals; %s skipped", v.name, path.name)
        return None
    fig, axes = _figure(5, 2)
    for i, c in enumerate(M.CHANNELS):
        ch = chs[c]
        for j, (y, lab) in enumerate(((ch["tau"], "τ " + TAU_LABEL[c]),
                                      (ch["U"], f"U {CH_LABEL[c].split()[0]} [{ACC_UNIT[c]}]"))):
            ax = axes[i, j]
            if y is None:
                ax.text(0.5, 0.5, "no signal", transform=ax.transAxes, ha="center")
            else:
                ctx.line(ax, sig["tc"], y, color="C0" if j == 0 else "C2", lw=0.9)
            ax.set_ylabel(lab)
            ax.grid(True, alpha=0.3)
    axes[0, 0].set_title(f"{v.name}: generalized forces τ")
    axes[0, 1].set_title("virtual control U (η̈ coordinates)")
    axes[-1, 0].set_xlabel("t [s]")
    axes[-1, 1].set_xlabel("t [s]")
    mark_events(axes, ctx.run_dir / "events.csv")   # scenario events (issue 15)
    return _save(fig, path, ctx.dpi)


def plot_disturbance(ctx: _Ctx, v, path: Path) -> Path | None:
    """Ûd against dist_* (left) and the residual Ud − Ûd (right, when the true Ud is known)."""
    sig = ctx.sig(v)
    chs = sig["channels"]
    if all(chs[c]["Ud_hat"] is None for c in M.CHANNELS):
        log.warning("plots: %s has no Ud_hat signals; %s skipped", v.name, path.name)
        return None
    fig, axes = _figure(5, 2)
    tc = sig["tc"]
    known = sig["info"]["ud_known"]
    for i, c in enumerate(M.CHANNELS):
        ch = chs[c]
        ax, axr = axes[i]
        if ch["Ud_hat"] is not None:
            ctx.line(ax, tc, ch["Ud_hat"], color="C0", lw=0.8, label="Ûd")
        if ch["Ud"] is not None:
            ctx.line(ax, tc, ch["Ud"], color="k", lw=1.0, ls="--",
                     label="Ud (dist_*)" if known else "dist_* (not the full Ud)")
        ax.set_ylabel(f"{CH_LABEL[c].split()[0]} [{ACC_UNIT[c]}]")
        ax.grid(True, alpha=0.3)
        if ch["residual"] is not None:
            tr, rr = _tail(tc, ch["residual"], ctx.t_res)
            ctx.line(axr, tr, rr, color="C1", lw=0.8)
        else:
            axr.text(0.5, 0.5, "true Ud unknown", transform=axr.transAxes, ha="center")
        axr.grid(True, alpha=0.3)
    axes[0, 0].set_title(f"{v.name}: disturbance estimate (observer "
                         f"{sig['info'].get('observer') or '?'})")
    axes[0, 0].legend(loc="upper right", fontsize="small")
    axes[0, 1].set_title(f"residual Ud − Ûd, t ≥ {ctx.t_res:.6g} s" + ("" if known else
                                               f" ({sig['info']['ud_source']})"[:70]))
    axes[-1, 0].set_xlabel("t [s]")
    axes[-1, 1].set_xlabel("t [s]")
    mark_events(axes, ctx.run_dir / "events.csv")   # scenario events (issue 15)
    return _save(fig, path, ctx.dpi)


def plot_comparison(ctx: _Ctx, vehicles, labels: dict, path: Path) -> Path | None:
    """Per channel: e of every vehicle (linear), |e| (log) and, where known, Ud − Ûd."""
    sigs = [(v, ctx.sig(v)) for v in vehicles]
    with_res = any(s["channels"][c]["residual"] is not None for _, s in sigs for c in M.CHANNELS)
    cols = 3 if with_res else 2
    fig, axes = _figure(5, cols, width=15 if with_res else 11.5)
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
            if with_res and ch["residual"] is not None:
                # |Ud − Ûd| on a log axis, the widest band first (drawn underneath): a ±0.005
                # band stays visible next to a ±0.4 one
                tr, rr = _tail(s["tc"], ch["residual"], ctx.t_res)
                ar = np.abs(rr)
                mr = ar > 0
                width = float(np.max(ar)) if ar.size else 0.0
                tt, yy = decimate(tr[mr], ar[mr], ctx.max_points)
                axes[i, 2].plot(tt, yy, color=col, lw=0.7, alpha=0.9,
                                zorder=3 + 1.0 / (1.0 + width))
    for i, c in enumerate(M.CHANNELS):
        axes[i, 0].set_ylabel("e " + CH_LABEL[c])
        axes[i, 1].set_yscale("log")
        tol = float(get_param("metrics", "tol_angle" if c in M.ANGLES else "tol_position",
                              settings=ctx.settings))
        axes[i, 1].axhline(tol, color="0.4", lw=0.8, ls=":")
        for ax in axes[i]:
            ax.grid(True, alpha=0.3)
    axes[0, 0].set_title("tracking error e")
    axes[0, 1].set_title("|e| (log; dotted: settling tolerance)")
    if with_res:
        axes[0, 2].set_title(f"observer residual |Ud − Ûd| (log), t ≥ {ctx.t_res:.6g} s")
        from .figures import _log_axis

        for i in range(5):
            if axes[i, 2].lines:
                _log_axis(axes[i, 2])
    axes[0, 0].legend(loc="upper right", fontsize="small")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    mark_events(axes, ctx.run_dir / "events.csv")   # scenario events (issue 15)
    return _save(fig, path, ctx.dpi)


# ----------------------------------------------------------------------------------------------
# hook


def make_plots(run_dir, series, system, settings=None) -> list:
    """Hook of the master (after a successful run): write the PNG figures into ``run_dir``.
    Returns the paths written. A figure that fails is logged as a warning and skipped."""
    written: list = []
    try:
        ctx = _Ctx(run_dir, series, system, settings)
    except Exception as exc:   # never fail the run because of a plot
        log.warning("plots: skipped (%s: %s)", type(exc).__name__, exc)
        return written
    if ctx.t.size < 2:
        log.warning("plots: fewer than two samples; no figures")
        return written
    vehicles = list(getattr(system, "vehicles", []) or [])
    nmax = int(get_param("plots", "max_vehicles", settings=ctx.settings))
    jobs = []
    if vehicles:
        jobs.append(("trajectory_3d.png", plot_trajectories, (vehicles,)))
    if len(vehicles) > nmax:
        log.warning("plots: %d vehicles; per-vehicle figures only for the first %d "
                    "(plots.max_vehicles)", len(vehicles), nmax)
    for v in vehicles[:nmax]:
        n = _safe_name(v.name)
        jobs.append((f"errors_{n}.png", plot_errors, (v,)))
        jobs.append((f"control_{n}.png", plot_control, (v,)))
        jobs.append((f"disturbance_{n}.png", plot_disturbance, (v,)))
    try:
        varied = M.varied_parameters(system)
    except Exception:
        varied = []
    if varied:
        keys = [k for k in get_param("metrics", "label_keys", settings=ctx.settings)
                if k in varied] or varied[:3]
        labels = {v.name: ", ".join(f"{M._value(system, v.controller, k)}" for k in keys)
                  for v in vehicles if v.controller}
        cmp_v = [v for v in vehicles if v.controller]
        jobs.append(("comparison.png", plot_comparison, (cmp_v, labels)))
    from .figures import formation_roles

    if vehicles and formation_roles(system)[0] is not None:
        for kind in ("frame", "distances", "top"):
            jobs.append((f"formation_{kind}.png", plot_formation, (vehicles, kind)))
        from .link_metrics import plot_slot_error
        jobs.append(("slot_error.png", plot_slot_error, (vehicles,)))
    if vehicles and get_param("plots", "animate", settings=ctx.settings):
        fmt = str(get_param("plots", "animation_format", settings=ctx.settings))
        jobs.append((f"formation.{fmt}", plot_animation, (vehicles,)))
    return written + [p for p in (_run_one(ctx, *j) for j in jobs) if p is not None]


def _run_one(ctx, name, fn, args):
    try:
        return fn(ctx, *args, ctx.run_dir / name)
    except Exception as exc:
        log.warning("plots: %s failed (%s: %s)", name, type(exc).__name__, exc)
        return None
