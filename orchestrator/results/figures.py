"""Figures a reader of a prescribed-performance paper expects (issue 12 item 6), built as
matplotlib Figures (Agg, no pyplot state) and saved by :mod:`pppauv_cosim.results.plots`:

* :func:`envelope_figure` -- per channel |e| against ρ on a log axis over the whole run
  (transient and steady state in one view; dotted: the start of the metrics' "after" window) and
  a linear zoom on the first ``plots.zoom`` s (30) with ±ρ; strict violations (red ×) and
  re-arms (orange |) marked; no ρ drawn
  for a law without prescribed performance (AFTSMC, FTSMC, NTSMC act on raw errors, SPEC §6.2);
* :func:`formation_frame_figure` -- each follower's position in the leader's frame (forward,
  starboard, down) against its slot;
* :func:`distances_figure` -- inter-vehicle distances against the desired ones (from the
  references);
* :func:`formation_top_figure` -- top view with the formation's shape (the vehicles joined, the
  desired shape dashed) at several instants;
* :func:`animate_formation` -- the formation as an animated GIF (Pillow writer) or MP4 (ffmpeg)
  on request (``--animate`` / ``plots.animate = true``).

Each ``*_figure`` returns ``(fig, axes)`` so tests can check the artists, and so event markers
can be added with a hook ``mark_events(ax, run)`` on the returned axes.

May import: numpy, matplotlib, results.metrics (signals).
"""
from __future__ import annotations

import math

import numpy as np

from . import metrics as M

CH_LABEL = {"x": "x [m]", "y": "y [m]", "z": "z [m]", "theta": "θ [rad]", "psi": "ψ [rad]"}
PP_LAWS = ("pp_iftsmc",)


def _fig(rows, cols, width, height_per_row=1.9, sharex="col", cache=None, key=None):
    """(fig, axes) with fixed margins (constrained layout would double the time per figure) and
    room below the axes for a legend (:func:`legend_below`). With a ``cache`` (a dict) the figure
    of the same ``key`` is reused: its data artists are removed, the axes and their tick
    objects stay (building axes costs about as much as drawing them)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    k = key or ("grid", rows, cols, width, height_per_row, sharex)
    if cache is not None and k in cache:
        fig, axes = cache[k]
        reset_figure(fig)
        return fig, axes
    fig = Figure(figsize=(width, max(2.5, height_per_row * rows + 1.15)))
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False, sharex=sharex)
    h = fig.get_figheight()
    fig.subplots_adjust(left=0.95 / width, right=1 - 0.2 / width, bottom=0.95 / h,
                        top=1 - 0.35 / h, hspace=0.2, wspace=0.14 + 0.6 / width * cols)
    fixed_text_positions(axes)
    if cache is not None:
        cache[k] = (fig, axes)
    return fig, axes


def fixed_text_positions(axes, label_inches=0.62):
    """Y labels at a fixed distance left of the axes and titles at the top edge: matplotlib
    otherwise measures every tick label of the axes and its siblings at each draw to place
    them (a fifth of a figure's drawing time)."""
    for ax in np.ravel(axes):
        w = ax.get_position().width * ax.get_figure().get_figwidth()
        ax.yaxis.set_label_coords(-label_inches / max(w, 0.5), 0.5)
        ax._autotitlepos = False           # the title needs no room for top tick labels


def reset_figure(fig):
    """Remove what a figure function drew (lines, fills, texts, legends, titles, labels),
    keeping the Axes objects (their scales stay: a cache key is one kind of figure)."""
    for leg in list(fig.legends):
        leg.remove()
    for t in list(fig.texts):
        t.remove()
    for ax in fig.axes:
        for a in [*ax.lines, *ax.collections, *ax.texts, *ax.patches]:
            a.remove()
        if ax.get_legend() is not None:
            ax.get_legend().remove()
        ax.set_title("")
        ax.set_ylabel("")
        ax.set_xlabel("")
        ax.ignore_existing_data_limits = True
        ax.set_autoscale_on(True)


def finish_axes(axes):
    """Limits from what is drawn now (a reused axes still remembers the last figure's data)."""
    import numpy as _np

    for ax in _np.ravel(axes):
        ax.relim()
        ax.autoscale_view()


def legend_below(fig, entries, ncol=None):
    """One legend for the whole figure in its bottom margin (off the data): ``entries`` are
    (label, line kwargs) pairs, one per line style used."""
    from matplotlib.lines import Line2D

    if not entries:
        return None
    handles = [Line2D([], [], **kw) for _, kw in entries]
    labels = [lab for lab, _ in entries]
    return fig.legend(handles, labels, loc="lower center", ncol=ncol or min(len(entries), 6),
                      fontsize="small", frameon=False, bbox_to_anchor=(0.5, 0.0))


def split_time_axis(ax, t0, t1, zoom, share=0.4):
    """Stretch the first ``zoom`` s of a time axis to ``share`` of its width (the transient
    stays visible next to the whole run); a no-op when the run is shorter than 4 × ``zoom``.
    Returns whether the axis was split."""
    from matplotlib.ticker import FixedLocator, MaxNLocator

    if not (zoom and t1 - t0 > 4 * zoom):
        return False
    tz = t0 + zoom
    a = share / zoom
    b = (1 - share) / (t1 - tz)

    def fwd(x):
        x = np.asarray(x, dtype=float)
        return np.where(x <= tz, (x - t0) * a, share + (x - tz) * b)

    def inv(y):
        y = np.asarray(y, dtype=float)
        return np.where(y <= share, t0 + y / a, tz + (y - share) / b)

    ax.set_xscale("function", functions=(fwd, inv))
    first = MaxNLocator(nbins=3).tick_values(t0, tz)
    rest = MaxNLocator(nbins=4).tick_values(tz, t1)
    ticks = sorted({float(x) for x in first if t0 <= x <= tz} |
                   {float(x) for x in rest if tz + 0.15 * (t1 - tz) <= x <= t1})
    if t1 - ticks[-1] > 0.15 * (t1 - tz):
        ticks.append(float(f"{t1:.4g}"))
    ax.xaxis.set_major_locator(FixedLocator(ticks))
    ax.set_xlim(t0, t1)             # the margins of autoscaling would be stretched too
    ax.axvline(tz, color="0.6", lw=0.7, ls=(0, (1, 3)), gid="zoom_edge")
    return True


def decimate(t, y, max_points: int):
    """(t, y) with at most about ``max_points`` points: per bucket the samples at the minimum and
    the maximum are kept (in time order), so peaks and envelopes survive. NaNs are kept as they
    are only if the whole bucket is NaN."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    n = t.size
    if max_points is None or n <= max_points or max_points < 4:
        return t, y
    nb = max_points // 2
    b = int(math.ceil(n / nb))
    m = (n // b) * b
    yy = y[:m].reshape(-1, b)
    with np.errstate(invalid="ignore"):
        filled_lo = np.where(np.isnan(yy), np.inf, yy)
        filled_hi = np.where(np.isnan(yy), -np.inf, yy)
    base = np.arange(yy.shape[0]) * b
    i_lo = base + np.argmin(filled_lo, axis=1)
    i_hi = base + np.argmax(filled_hi, axis=1)
    idx = np.unique(np.concatenate([i_lo, i_hi, np.arange(m, n), [0, n - 1]]))
    return t[idx], y[idx]


def _dec(t, y, n):
    return decimate(t, y, n)


_SUP = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def _decade(x, pos=None):
    """A decade tick as plain text, 10⁻³ (matplotlib's default parses it as mathtext, which
    costs a millisecond or more per label)."""
    if not (x > 0 and math.isfinite(x)):
        return ""
    k = math.log10(x)
    if abs(k - round(k)) > 1e-9:
        return f"{x:g}"
    return "10" + str(int(round(k))).translate(_SUP)


def _log_axis(ax):
    """Log y axis with decade ticks only (minor log ticks cost most of a figure's drawing time),
    labelled in plain text."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullLocator

    ax.set_yscale("log")
    ax.yaxis.set_major_locator(LogLocator(base=10.0, numticks=6))
    ax.yaxis.set_minor_locator(NullLocator())
    ax.yaxis.set_major_formatter(FuncFormatter(_decade))


def has_envelope(info) -> bool:
    """Whether the vehicle's law has a prescribed-performance envelope (ρ means something)."""
    law = info.get("law")
    return law is None or str(law) in PP_LAWS


def event_times(series, ctrl, channel, tc):
    """{kind: times [s]} of strict violations, margin exits and re-arms of one channel, from the
    increments of the controller's counters ``violations_<c>`` ... (SPEC §12.3) on the recorded
    time base ``tc`` (resolution: the output interval)."""
    out = {}
    for kind in ("violations", "margin_exits", "rearms"):
        y = series.get(f"{ctrl}.{kind}_{channel}") if ctrl else None
        if y is None:
            out[kind] = np.array([])
            continue
        y = np.asarray(y, dtype=float)
        d = np.flatnonzero(np.diff(y) > 0) + 1
        out[kind] = np.asarray(tc)[d] if d.size else np.array([])
    return out


def envelope_figure(series, sig, v, *, zoom=30.0, t_after=None, max_points=6000, cache=None):
    """(fig, axes[5, 2]) of one vehicle: log |e| vs ρ over the run (the steady state is the
    right end of it) and the zoom on the transient (module docstring). ``t_after``: a dotted
    line where the "after" window of the metrics starts."""
    chs, tc, info = sig["channels"], sig["tc"], sig["info"]
    pp = has_envelope(info)
    fig, axes = _fig(5, 2, 12.0, sharex="col", cache=cache, key="envelope")
    used = {}
    for i, c in enumerate(M.CHANNELS):
        ch = chs[c]
        e, et = ch["e"], ch["e_t"]
        axl, axz = axes[i]
        if e is None:
            for ax in axes[i]:
                ax.text(0.5, 0.5, "no signal", transform=ax.transAxes, ha="center")
            continue
        ae = np.abs(e)
        m = ae > 0
        axl.plot(*_dec(et[m], ae[m], max_points), color="C0", lw=0.9, label="|e|")
        used["|e|"] = dict(color="C0", lw=0.9)
        rho = ch["rho"] if pp else None
        if rho is not None:
            mr = rho > 0
            axl.plot(*_dec(tc[mr], rho[mr], max_points), color="C3", lw=1.0, ls="--", label="ρ")
            used["ρ (log panel), ±ρ (zoom)"] = dict(color="C3", lw=1.0, ls="--")
        _log_axis(axl)
        zm = et <= et[0] + zoom
        axz.plot(et[zm], e[zm], color="C0", lw=1.0, label="e")
        used["e (zoom)"] = dict(color="C0", lw=1.0)
        if rho is not None:
            zr = (tc <= et[0] + zoom) & (rho > 0)
            axz.plot(tc[zr], rho[zr], color="C3", lw=0.9, ls="--", label="±ρ")
            axz.plot(tc[zr], -rho[zr], color="C3", lw=0.9, ls="--")
        if t_after is not None and t_after < et[-1]:
            axl.axvline(t_after, color="0.5", lw=0.8, ls=":", gid="after_window")
            used[f"metrics' window, t ≥ {t_after:.6g} s"] = dict(color="0.5", lw=0.8, ls=":")
        ev = event_times(series, v.controller, c, tc)
        for ax in (axl, axz):
            for k, (kind, mk, col) in enumerate((("violations", "x", "red"),
                                                 ("rearms", "|", "orange"))):
                ts = ev[kind]
                if ts.size:
                    lab = "strict violation" if kind == "violations" else "re-arm"
                    ys = np.interp(ts, et, ae) if ax is axl else np.interp(ts, et, e)
                    ax.plot(ts, np.where(ys > 0, ys, np.nan) if ax is axl else ys, ls="none",
                            marker=mk, color=col, ms=7, mew=1.5, label=lab,
                            gid=f"event_{kind}")
                    used[lab] = dict(ls="none", marker=mk, color=col, ms=7, mew=1.5)
        axl.set_ylabel("|e| " + CH_LABEL[c])
        axz.set_ylabel("e " + CH_LABEL[c])
        for ax in axes[i]:
            ax.grid(True, alpha=0.3)
    law = info.get("law") or "?"
    axes[0, 0].set_title(f"{v.name} ({law}): |e| and ρ (log)" if pp else
                         f"{v.name} ({law}, no prescribed envelope): |e| (log)")
    axes[0, 1].set_title(f"first {zoom:g} s" + (": e and ±ρ" if pp else ": e"))
    legend_below(fig, list(used.items()))
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    return fig, axes


# ----------------------------------------------------------------------------------------------
# formation


def formation_roles(system):
    """(leader, followers) vehicles of a formation (reference ``side`` 0 = leader), or
    (None, []) when the run is not a formation (fewer than two vehicles, no leader)."""
    vs = list(getattr(system, "vehicles", []) or [])
    if len(vs) < 2:
        return None, []
    leader = None
    for v in vs:
        side = M._value(system, v.reference, "side")
        if side is not None and int(side) == 0 and leader is None:
            leader = v
    if leader is None:
        return None, []
    return leader, [v for v in vs if v is not leader]


def _pos(sig, key):
    chs = sig["channels"]
    arr = [chs[c][key] for c in ("x", "y", "z")]
    return None if any(a is None for a in arr) else np.vstack(arr).T


def _psi(sig, key):
    return sig["channels"]["psi"][key]


def leader_frame(p, p_lead, psi_lead):
    """Positions ``p`` (N, 3) in the leader's horizontal frame: forward, starboard, down [m]
    (rotation by the leader's yaw ψ about the NED z axis)."""
    d = p - p_lead
    c, s = np.cos(psi_lead), np.sin(psi_lead)
    return np.vstack((c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2])).T


#: above this many lines a figure's legend names the line styles only (colours: vehicles)
LEGEND_MAX = 8


def add_lines(ax, lines, colors, **kw):
    """Many lines as one LineCollection (drawing hundreds of Line2D artists costs a millisecond
    each); ``lines``: a list of (n, 2) arrays. The axes' data limits follow them."""
    from matplotlib.collections import LineCollection

    kw = dict(kw)
    ls = kw.pop("ls", "-")
    lc = LineCollection(lines, colors=colors, linestyles=ls, **kw)
    ax.add_collection(lc, autolim=True)
    ax.autoscale_view()
    return lc


def _legend_lines(fig, ax, style_entries, ncol=None):
    """The legend below the figure: the labelled lines of ``ax`` when they are few, else the
    line styles only (``style_entries``)."""
    named = [ln for ln in ax.lines if not str(ln.get_label()).startswith("_")]
    if 0 < len(named) <= LEGEND_MAX:
        return fig.legend(named, [ln.get_label() for ln in named], loc="lower center",
                          ncol=ncol or min(len(named), 6), fontsize="small", frameon=False,
                          bbox_to_anchor=(0.5, 0.0))
    return legend_below(fig, style_entries, ncol)


def formation_frame_figure(t, sigs, leader, followers, max_points=6000, cache=None, zoom=None):
    """(fig, axes[3, 1]) forward/starboard/down offset of every follower from the leader,
    actual (solid) against its slot (the references' offset, dashed). ``zoom``: stretch the
    first ``zoom`` s of the time axis (:func:`split_time_axis`)."""
    fig, axes = _fig(3, 1, 11.0, height_per_row=2.2, cache=cache, key="frame")
    sl = sigs[leader.name]
    pl, pld = _pos(sl, "meas"), _pos(sl, "des")
    many = len(followers) > LEGEND_MAX     # one collection per style: one artist, not hundreds
    segs = {(j, st): ([], []) for j in range(3) for st in ("act", "slot")}
    for k, f in enumerate(followers):
        sf = sigs[f.name]
        pf, pfd = _pos(sf, "meas"), _pos(sf, "des")
        if pf is None or pl is None:
            continue
        act = leader_frame(pf, pl, _psi(sl, "meas"))
        slot = leader_frame(pfd, pld, _psi(sl, "des")) if pfd is not None and pld is not None \
            else None
        col = f"C{k % 10}"
        for j in range(3):
            if many:
                segs[(j, "act")][0].append(np.column_stack(_dec(t, act[:, j], max_points)))
                segs[(j, "act")][1].append(col)
                if slot is not None:
                    segs[(j, "slot")][0].append(np.column_stack(_dec(t, slot[:, j], max_points)))
                    segs[(j, "slot")][1].append(col)
                continue
            axes[j, 0].plot(*_dec(t, act[:, j], max_points), color=col, lw=1.0,
                            label=f"{f.name}")
            if slot is not None:
                axes[j, 0].plot(*_dec(t, slot[:, j], max_points), color=col, lw=1.0, ls="--",
                                label=f"{f.name} slot")
    if many:
        for (j, st), (lines, cols) in segs.items():
            if lines:
                add_lines(axes[j, 0], lines, cols, lw=1.0, ls="--" if st == "slot" else "-",
                          gid=f"frame_{st}")
    for j, lab in enumerate(("forward [m]", "starboard [m]", "down [m]")):
        axes[j, 0].set_ylabel(lab)
        axes[j, 0].grid(True, alpha=0.3)
    split = False
    if zoom and t.size:
        split = split_time_axis(axes[0, 0], float(t[0]), float(t[-1]), zoom)
        for j in (1, 2):
            if split:
                axes[j, 0].axvline(float(t[0]) + zoom, color="0.6", lw=0.7, ls=(0, (1, 3)))
    axes[0, 0].set_title(f"followers in the leader's frame ({leader.name}): actual (solid) and "
                         "slot (dashed)")
    _legend_lines(fig, axes[0, 0], [("actual (colour: follower)", dict(color="0.3", lw=1.0)),
                                    ("slot", dict(color="0.3", lw=1.0, ls="--"))], ncol=4)
    axes[-1, 0].set_xlabel("t [s]" + (f" (first {zoom:g} s stretched)" if split else ""))
    return fig, axes


#: above this many vehicles the distances figure draws the leader–follower pairs only and the
#: closest pair of all vehicles
ALL_PAIRS_MAX = 4


def distances_figure(t, sigs, vehicles, max_points=6000, cache=None):
    """(fig, axes[2, 1]): inter-vehicle distances (solid) and the desired ones (dashed, from the
    references) [m]; below, the distance error [m]. More than :data:`ALL_PAIRS_MAX` vehicles:
    the pairs with the first vehicle (the leader) and the smallest distance of all pairs."""
    fig, axes = _fig(2, 1, 11.0, height_per_row=2.4, cache=cache, key="distances")
    n = len(vehicles)
    pairs = [(a, b) for a in range(n) for b in range(a + 1, n)] if n <= ALL_PAIRS_MAX \
        else [(0, b) for b in range(1, n)]
    k = 0
    for a, b in pairs:
        va, vb = vehicles[a], vehicles[b]
        pa, pb = _pos(sigs[va.name], "meas"), _pos(sigs[vb.name], "meas")
        qa, qb = _pos(sigs[va.name], "des"), _pos(sigs[vb.name], "des")
        if pa is None or pb is None:
            continue
        d = np.linalg.norm(pa - pb, axis=1)
        col = f"C{k % 10}"
        k += 1
        lab = f"{va.name}–{vb.name}"
        axes[0, 0].plot(*_dec(t, d, max_points), color=col, lw=1.0, label=lab)
        if qa is not None and qb is not None:
            dd = np.linalg.norm(qa - qb, axis=1)
            axes[0, 0].plot(*_dec(t, dd, max_points), color=col, lw=1.0, ls="--",
                            label=f"{lab} desired")
            err = np.abs(d - dd)
            m = err > 0
            axes[1, 0].plot(*_dec(t[m], err[m], max_points), color=col, lw=0.9, label=lab)
    if n > ALL_PAIRS_MAX:
        P = [p for p in (_pos(sigs[v.name], "meas") for v in vehicles) if p is not None]
        if len(P) >= 2:
            A = np.stack(P)                                   # (vehicles, samples, 3)
            dmin = np.full(A.shape[1], np.inf)
            for i in range(A.shape[0] - 1):
                dmin = np.minimum(dmin, np.min(np.linalg.norm(A[i + 1:] - A[i], axis=2), axis=0))
            axes[0, 0].plot(*_dec(t, dmin, max_points), color="k", lw=1.4, gid="closest_pair",
                            label="closest pair (all vehicles)")
    axes[0, 0].set_ylabel("distance [m]")
    axes[1, 0].set_ylabel("|distance − desired| [m]")
    _log_axis(axes[1, 0])
    for ax in axes[:, 0]:
        ax.grid(True, alpha=0.3)
    axes[0, 0].set_title("inter-vehicle distances: actual (solid), desired (dashed)" +
                         ("" if n <= ALL_PAIRS_MAX else ": leader–follower pairs"))
    _legend_lines(fig, axes[0, 0], [("actual (colour: pair)", dict(color="0.3", lw=1.0)),
                                    ("desired", dict(color="0.3", lw=1.0, ls="--")),
                                    ("closest pair (all vehicles)", dict(color="k", lw=1.4))],
                  ncol=6)
    axes[-1, 0].set_xlabel("t [s]")
    return fig, axes


def snapshot_times(t, n=6, first=60.0):
    """n instants for the top view: the start, then spread over the run (denser early)."""
    t0, t1 = float(t[0]), float(t[-1])
    early = [t0 + x for x in (0.0, min(first, (t1 - t0) / 10))]
    rest = list(np.linspace(early[-1], t1, max(2, n - 1))[1:])
    return sorted(set(early + rest))


def _nearest(t, ts):
    return [int(np.clip(np.searchsorted(t, x), 0, t.size - 1)) for x in ts]


def formation_top_figure(t, sigs, vehicles, n=6):
    """(fig, ax) top view (east horizontal, north vertical) of the paths with the formation's
    shape at ``n`` instants: the vehicles joined (solid), the desired shape (dashed)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8.5, 8.0))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    idx = _nearest(t, snapshot_times(t, n))
    pos = {v.name: _pos(sigs[v.name], "meas") for v in vehicles}
    des = {v.name: _pos(sigs[v.name], "des") for v in vehicles}
    for k, v in enumerate(vehicles):
        p = pos[v.name]
        if p is None:
            continue
        st = max(1, p.shape[0] // 4000)
        ax.plot(p[::st, 1], p[::st, 0], color=f"C{k % 10}", lw=0.7, alpha=0.6, label=v.name)
    for j, i in enumerate(idx):
        pts = [pos[v.name][i] for v in vehicles if pos[v.name] is not None]
        if len(pts) >= 2:
            P = np.array(pts + [pts[0]])
            ax.plot(P[:, 1], P[:, 0], "-", color="k", lw=1.2, gid="formation_shape",
                    label="formation" if j == 0 else None)
            ax.plot(P[:-1, 1], P[:-1, 0], "o", color="k", ms=3)
        dpts = [des[v.name][i] for v in vehicles if des[v.name] is not None]
        if len(dpts) >= 2:
            D = np.array(dpts + [dpts[0]])
            ax.plot(D[:, 1], D[:, 0], "--", color="C3", lw=0.9, gid="desired_shape",
                    label="desired shape" if j == 0 else None)
        if pts:
            ax.annotate(f"t = {t[i]:.0f} s", (pts[0][1], pts[0][0]), fontsize=7,
                        xytext=(4, 4), textcoords="offset points")
    ax.set_xlabel("y (east) [m]")
    ax.set_ylabel("x (north) [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    fig.subplots_adjust(bottom=0.14)
    _legend_lines(fig, ax, [("path (colour: vehicle)", dict(color="0.3", lw=0.7)),
                            ("formation", dict(color="k", lw=1.2)),
                            ("desired shape", dict(color="C3", lw=0.9, ls="--"))], ncol=5)
    ax.set_title("top view: paths and the formation's shape at several instants")
    return fig, ax


def animate_formation(t, sigs, vehicles, path, *, frames=150, fps=15, dpi=80, window=None):
    """Write the formation as an animation to ``path`` (.gif with Pillow, .mp4 with ffmpeg):
    top view around the leader (± ``window`` m, default 4× the largest offset), the vehicles as
    dots with their recent tracks and the desired slots as crosses. Returns the path."""
    from matplotlib import animation
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    pos = [(_pos(sigs[v.name], "meas"), _pos(sigs[v.name], "des")) for v in vehicles]
    pos = [(p, d) for p, d in pos if p is not None]
    if not pos:
        return None
    idx = np.unique(np.linspace(0, t.size - 1, frames).astype(int))
    center = pos[0][0]
    if window is None:
        off = max(float(np.max(np.abs(p[:, :2] - center[:, :2]))) for p, _ in pos[1:]) \
            if len(pos) > 1 else 10.0
        window = max(10.0, 1.5 * min(off, 50.0))
    fig = Figure(figsize=(5.5, 5.5))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    dots = [ax.plot([], [], "o", color=f"C{k % 10}", ms=6, label=v.name)[0]
            for k, v in enumerate(vehicles[:len(pos)])]
    trails = [ax.plot([], [], "-", color=f"C{k % 10}", lw=0.8, alpha=0.6)[0]
              for k in range(len(pos))]
    slots = [ax.plot([], [], "x", color=f"C{k % 10}", ms=7)[0] for k in range(len(pos))]
    title = ax.set_title("")
    ax.set_xlabel("y (east) [m]")
    ax.set_ylabel("x (north) [m]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper right", fontsize="small")
    ax.set_aspect("equal")

    def draw(j):
        i = idx[j]
        c = center[i]
        ax.set_xlim(c[1] - window, c[1] + window)
        ax.set_ylim(c[0] - window, c[0] + window)
        i0 = max(0, i - max(1, t.size // 30))
        for (p, d), dot, tr, sl in zip(pos, dots, trails, slots):
            dot.set_data([p[i, 1]], [p[i, 0]])
            tr.set_data(p[i0:i + 1, 1], p[i0:i + 1, 0])
            if d is not None:
                sl.set_data([d[i, 1]], [d[i, 0]])
        title.set_text(f"formation, t = {t[i]:.1f} s (x: slots)")
        return dots + trails + slots + [title]

    anim = animation.FuncAnimation(fig, draw, frames=len(idx), blit=False)
    path = str(path)
    writer = (animation.PillowWriter(fps=fps) if path.endswith(".gif")
              else animation.FFMpegWriter(fps=fps))
    anim.save(path, writer=writer, dpi=dpi)
    return path


def residual_log(ax, t, r, **kw):
    """|Ud − Ûd| on a log axis (so a ±0.005 band is not hidden under a ±0.4 one)."""
    a = np.abs(np.asarray(r, dtype=float))
    m = a > 0
    line = ax.plot(t[m], a[m], **kw)
    ax.set_yscale("log")
    return line


def _finite_max(x):
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    return float(np.max(x)) if x.size else math.nan
