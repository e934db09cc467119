"""Campaigns: the campaign plots (settling-time histogram, metric against parameters, x-y
trajectories).

May import: campaigns.{spec,folders,tables}; matplotlib."""
from __future__ import annotations

import json
import math
from pathlib import Path


from .folders import Campaign
from .spec import FINISHED, _num
from .folders import _cell
from .tables import _finite

# plots


def _read_xy(run_dir: Path, names: list, max_points=600):
    """{name: ndarray} of a few columns of a run's time series (decimated)."""
    import csv

    import numpy as np

    p = run_dir / "timeseries.csv"
    if not p.exists():
        p = run_dir / "timeseries.partial.csv"
        if not p.exists():
            return None
    with open(p, encoding="utf-8", newline="") as fh:
        rd = csv.reader(fh)
        try:
            header = next(rd)
        except StopIteration:
            return None
        idx = {n: header.index(n) for n in names if n in header}
        if not idx:
            return None
        cols = {n: [] for n in idx}
        width = len(header)
        for row in rd:
            if len(row) != width:
                continue
            for n, j in idx.items():
                cols[n].append(float(row[j]))
    out = {}
    for n, v in cols.items():
        a = np.asarray(v, dtype=float)
        step = max(1, a.size // max_points)
        out[n] = a[::step]
    return out


def metric_unit(metric: str) -> str:
    """The unit of a campaign metric (campaigns.tables' headline columns) for axis labels."""
    m = metric.split(".")[-1] if metric.startswith("metrics.") else metric
    if m.startswith("settling_time") or m.endswith("after_t"):
        return "s"
    if "_pos" in m:
        return "m"
    if "_ang" in m:
        return "rad"
    if m in ("violations", "margin_exits", "rearms", "settled") or m.startswith("channel_"):
        return "count"
    return ""


def param_unit(key: str) -> str:
    """The unit of a swept key where its name says it (drawn initial states, currents, times)."""
    leaf = key.split(".")[-1]
    if leaf in ("x0", "y0", "z0", "R_f", "R0", "min_separation", "spacing"):
        return "m"
    if leaf in ("theta0", "psi0", "beta_f", "current_direction"):
        return "rad"
    if leaf in ("u0", "v0", "w0", "current_speed"):
        return "m/s"
    if leaf in ("q0", "r0"):
        return "rad/s"
    if leaf in ("stop", "step", "t_f", "timeout"):
        return "s"
    return ""


def _label(name: str, unit: str) -> str:
    return f"{name} [{unit}]" if unit else name


def make_plots(c: Campaign, rows: list) -> list:
    """plots/settling_time_hist.png, plots/metric_vs_parameters.png, plots/trajectories_xy.png"""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    pdir = c.folder / "plots"
    pdir.mkdir(exist_ok=True)
    made = []
    metric = c.spec.metric
    ok = [r for r in rows if r["status"] == "ok"]
    bad = [r for r in rows if r["status"] in ("failed", "timeout")]

    # 1. histogram
    xs = [float(r[metric]) for r in ok if _finite(r.get(metric))]
    fig, ax = plt.subplots(figsize=(7, 4.2))
    if xs:
        ax.hist(xs, bins=min(40, max(5, int(math.sqrt(len(xs))) * 2)), color="tab:blue",
                edgecolor="white")
        for q, ls in ((50, "-"), (95, "--")):
            v = float(np.percentile(xs, q))
            ax.axvline(v, color="k", ls=ls, lw=1, label=f"p{q} = {v:.3g}")
        ax.legend()
    ns = sum(1 for r in ok if r.get("settled") is False)
    ax.set_xlabel(_label(metric, metric_unit(metric)))
    ax.set_ylabel("runs")
    ax.set_title(f"{c.spec.name}: {len(xs)} ok runs" + (f", {ns} not settled" if ns else "") +
                 (f", {len(bad)} failed" if bad else ""), fontsize=10)
    fig.tight_layout()
    name = "settling_time_hist.png" if metric == "settling_time" else f"{metric}_hist.png"
    fig.savefig(pdir / name, dpi=110)
    plt.close(fig)
    made.append(pdir / name)

    # 2. metric against each swept parameter (and drawn initial state) that varies
    params = []
    init_cols = []
    for r in rows:
        init_cols += [k for k in r if k.startswith("init.") and k not in init_cols]
    keys = [k for k in c.spec.swept_keys()
            if not (c.spec.initial_states and k == "simulation.seed")]   # a seed: no axis
    for k in keys + init_cols:
        vals = {_cell(r.get(k)) for r in rows if r.get(k) is not None}
        if len(vals) > 1 and k not in params:
            params.append(k)
    if params:
        ncol = min(4, len(params))
        nrow = math.ceil(len(params) / ncol)
        fig, axes = plt.subplots(nrow, ncol, figsize=(3.4 * ncol, 2.8 * nrow), squeeze=False)
        for ax, k in zip(axes.flat, params):
            allv = [r.get(k) for r in rows if r.get(k) is not None]
            numeric = all(_num(v) for v in allv)
            cats = sorted({_cell(v) for v in allv}) if not numeric else None

            def pos(v):
                return float(v) if numeric else cats.index(_cell(v))
            pts = [(pos(r[k]), float(r[metric])) for r in ok
                   if r.get(k) is not None and _finite(r.get(metric))]
            if pts:
                ax.scatter(*zip(*pts), s=10, alpha=0.7, color="tab:blue", label="ok runs")
            fx = [pos(r[k]) for r in rows if r.get(k) is not None and (
                r["status"] in ("failed", "timeout") or (r["status"] == "ok" and not _finite(r.get(metric))))]
            if fx:
                ax.scatter(fx, [0.0] * len(fx), marker="x", color="tab:red", s=18,
                           transform=ax.get_xaxis_transform(), clip_on=False,
                           label="failed / not settled")
            if cats:
                ax.set_xticks(range(len(cats)))
                ax.set_xticklabels(cats, rotation=30, fontsize=7)
            ax.set_xlabel(_label(k, param_unit(k)), fontsize=8)
            ax.set_ylabel(_label(metric, metric_unit(metric)), fontsize=8)
            ax.tick_params(labelsize=7)
            if pts or fx:
                ax.legend(fontsize=6, loc="best")
        for ax in list(axes.flat)[len(params):]:
            ax.set_visible(False)
        fig.suptitle(f"{c.spec.name}: {metric} against the swept values", fontsize=10)
        fig.tight_layout()
        fig.savefig(pdir / "metric_vs_parameters.png", dpi=110)
        plt.close(fig)
        made.append(pdir / "metric_vs_parameters.png")

    # 3. all trajectories overlaid in x-y
    vehicles = _vehicle_plants(c)
    if vehicles and c.spec.max_trajectories > 0:
        fig, ax = plt.subplots(figsize=(7, 6.5))
        colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
        drawn = 0
        cand = [r for r in rows if r["status"] in FINISHED]
        for r in cand[: c.spec.max_trajectories]:
            cols = [f"{p}.{a}" for p in vehicles for a in ("x", "y")]
            d = _read_xy(c.folder / "runs" / r["run_id"], cols)
            if not d:
                continue
            drawn += 1
            failed = r["status"] != "ok"
            for i, p in enumerate(vehicles):
                if f"{p}.x" not in d or f"{p}.y" not in d:
                    continue
                if p == "leader":
                    col, lw, al = "k", 0.8, 0.5
                else:
                    col, lw, al = colors[i % len(colors)], 0.6, 0.35
                ax.plot(d[f"{p}.y"], d[f"{p}.x"], color="tab:red" if failed else col, lw=lw,
                        alpha=0.8 if failed else al, ls="--" if failed else "-")
                ax.plot(d[f"{p}.y"][:1], d[f"{p}.x"][:1], "o", ms=2, color=col, alpha=0.6)
        ax.set_xlabel("y (east) [m]")
        ax.set_ylabel("x (north) [m]")
        ax.set_aspect("equal", adjustable="datalim")
        more = f" (first {drawn} of {len(cand)})" if len(cand) > drawn else ""
        ax.set_title(f"{c.spec.name}: {drawn} runs overlaid{more}; "
                     + ", ".join(vehicles) + "; failed dashed red", fontsize=9)
        fig.tight_layout()
        fig.savefig(pdir / "trajectories_xy.png", dpi=110)
        plt.close(fig)
        made.append(pdir / "trajectories_xy.png")
    return made


def _vehicle_plants(c: Campaign) -> list:
    """Plant instances of the vehicles (from the first finished run's metadata)."""
    for r in c.plan:
        p = c.folder / "runs" / r.run_id / "metadata.json"
        if p.exists():
            try:
                meta = json.loads(p.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                continue
            vs = [v.get("plant") for v in meta.get("vehicles", []) if v.get("plant")]
            if vs:
                return vs
    return []


# ----------------------------------------------------------------------------------------------
