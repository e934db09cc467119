"""The table and figure of the acoustic-link campaign (scenarios/formation_acoustic_campaign.toml),
and the two-mode comparison figure of docs/acoustic-link.md.

    python -m pppauv_cosim.campaigns.acoustic CAMPAIGN_FOLDER [--markdown OUT.md] [--figure PNG]
    python -m pppauv_cosim.campaigns.acoustic --compare RUN_LEADER_STATE RUN_VIRTUAL --figure PNG

Campaign: reads every run record (``runs/*/sweep_run.json``) and the run's ``metrics.csv`` and
``metrics.json``; one table row per (mode, period T, loss) over the seeds of the grid:

* **slot error** (SPEC §13.1): e_slot of the followers against the actual leader over the
  metrics' after-window, max (the worst follower and seed) and RMS (the mean over followers and
  seeds), m;
* **margin exits**: the followers' envelope margin exits (SPEC §12.3), summed over the followers,
  the largest over the seeds;
* **peak |U|**: the largest |U_*| of the followers (virtual control, η̈ units: m/s² in x y z),
  over the channels x y z: over the whole run (the metrics' ``max_abs_U``: the initial transient)
  and over the after-window (from ``timeseries.csv``);
* **lost** / **max age**: packets lost of those sent (all followers and seeds) and the largest age
  of the packet in use, s;
* failed runs are counted in the "runs" column (ok/all) and left out of the numbers.

Compare: the slot error and the leader–follower distance |p_f − p_L| of two runs of the same
formation (a leader_state and a virtual run) in one figure.

May import: the standard library, numpy, matplotlib, results.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path


def _float(x):
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def run_row(rec: dict, run_dir: Path) -> dict:
    """One run: its values and the followers' measures (module doc)."""
    vals = rec.get("values", {})
    mode = vals.get("formation.mode", "leader_state")
    out = {"mode": mode, "period": vals.get("formation.link.period"),
           "loss": vals.get("formation.link.loss"), "seed": vals.get("formation.link.seed"),
           "blend_time": vals.get("formation.link.blend_time"), "status": rec.get("status"),
           "error": (rec.get("error") or "")[:200]}
    mfile = run_dir / "metrics.csv"
    if rec.get("status") != "ok" or not mfile.is_file():
        return out
    with open(mfile, encoding="utf-8") as fh:
        rows = [r for r in csv.DictReader(fh) if r["vehicle"] != "leader"]
    smax = [_float(r.get("slot_error_max")) for r in rows if r["channel"] == "x"]
    srms = [_float(r.get("slot_error_rms")) for r in rows if r["channel"] == "x"]
    exits = [_float(r.get("margin_exits")) for r in rows if r["channel"] == "x"]
    peak_u = [_float(r.get("max_abs_U")) for r in rows if r["channel"] in ("x", "y", "z")]
    after = next((_float(r.get("after_t")) for r in rows), None)
    out.update(peak_U_after=_peak_after(run_dir / "timeseries.csv",
                                        sorted({r["vehicle"] for r in rows}), after))
    out.update(slot_max=max((x for x in smax if x is not None), default=None),
               slot_rms=(sum(x for x in srms if x is not None) / len(srms)) if srms else None,
               margin_exits=sum(x for x in exits if x is not None),
               peak_U=max((x for x in peak_u if x is not None), default=None))
    try:
        doc = json.loads((run_dir / "metrics.json").read_text(encoding="utf-8"))
        links = (doc.get("formation_link") or {}).get("links") or {}
    except (OSError, ValueError):
        links = {}
    if links:
        out.update(sent=sum(s["sent"] or 0 for s in links.values()),
                   lost=sum(s["lost"] or 0 for s in links.values()),
                   max_age=max((s["max_age"] for s in links.values() if s["max_age"] is not None),
                               default=None))
    return out


def _peak_after(ts: Path, followers, after):
    """max |U_x|, |U_y|, |U_z| of the followers' controllers over t >= after (timeseries.csv)."""
    if after is None or not ts.is_file():
        return None
    with open(ts, encoding="utf-8") as fh:
        rd = csv.reader(fh)
        head = next(rd)
        cols = [i for i, n in enumerate(head)
                if any(n == f"{f}_ctrl.U_{c}" for f in followers for c in "xyz")]
        if not cols:
            return None
        peak = 0.0
        for row in rd:
            if float(row[0]) >= after:
                peak = max(peak, max(abs(float(row[i])) for i in cols))
    return peak


def collect(folder: Path) -> list:
    return [run_row(json.loads(p.read_text(encoding="utf-8")), p.parent)
            for p in sorted((Path(folder) / "runs").glob("*/sweep_run.json"))]


def _key(r):
    virt = r["mode"] == "virtual"
    return (0 if virt else 1, r["period"] or 0.0, r["loss"] or 0.0)


def group(rows: list) -> list:
    """One dict per (mode, period, loss), over the seeds (module doc)."""
    groups: dict = {}
    for r in rows:
        k = _key(r)
        groups.setdefault(k, []).append(r)
    out = []
    for k in sorted(groups):
        rs = groups[k]
        ok = [r for r in rs if r["status"] == "ok" and r.get("slot_max") is not None]

        def mx(name):
            v = [r[name] for r in ok if r.get(name) is not None]
            return max(v) if v else None
        rms = [r["slot_rms"] for r in ok if r.get("slot_rms") is not None]
        sent = sum(r.get("sent") or 0 for r in ok)
        lost = sum(r.get("lost") or 0 for r in ok)
        out.append({"mode": rs[0]["mode"], "period": rs[0]["period"], "loss": rs[0]["loss"],
                    "blend_time": rs[0]["blend_time"], "runs": f"{len(ok)}/{len(rs)}",
                    "slot_max": mx("slot_max"), "slot_rms": sum(rms) / len(rms) if rms else None,
                    "margin_exits": mx("margin_exits"), "peak_U": mx("peak_U"),
                    "peak_U_after": mx("peak_U_after"),
                    "lost_share": lost / sent if sent else None, "max_age": mx("max_age"),
                    "failures": [r["error"] for r in rs if r["status"] != "ok"]})
    return out


def _f(x, fmt="{:.3g}"):
    return "–" if x is None else fmt.format(x)


def table(groups: list, h: float = 0.01) -> str:
    head = ("| formation | T [s] | loss | T_b [s] | runs ok | slot error max [m] | "
            "slot error RMS [m] | margin exits | peak \\|U\\| [m/s²] | peak \\|U\\| after [m/s²] | "
            "lost | max age [s] |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|---|\n")
    lines = []
    for g in groups:
        if g["mode"] == "virtual":
            first, T, loss, tb = "virtual leader (SPEC §2)", "–", "–", "–"
        else:
            first = "leader_state"
            T = "h = 0.01" if g["period"] is not None and abs(g["period"] - h) < 1e-12 \
                else _f(g["period"], "{:g}")
            loss, tb = _f(g["loss"], "{:g}"), _f(g["blend_time"] if g["blend_time"] is not None
                                                 else 1.0, "{:g}")
        lines.append(f"| {first} | {T} | {loss} | {tb} | {g['runs']} | {_f(g['slot_max'])} | "
                     f"{_f(g['slot_rms'])} | {_f(g['margin_exits'], '{:.0f}')} | "
                     f"{_f(g['peak_U'])} | {_f(g['peak_U_after'])} | "
                     f"{_f(g['lost_share'], '{:.0%}')} | "
                     f"{_f(g['max_age'], '{:.3g}')} |")
    fails = [(g, e) for g in groups for e in g["failures"]]
    text = head + "\n".join(lines) + "\n"
    if fails:
        text += "\nFailed runs:\n\n" + "\n".join(
            f"* T = {g['period']}, loss = {g['loss']}: {e}" for g, e in fails) + "\n"
    return text


def figure(groups: list, path: Path) -> Path:
    """Slot error max and RMS against the period, one line per loss; the virtual baseline."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 4))
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2)
    ls = [g for g in groups if g["mode"] != "virtual"]
    virt = [g for g in groups if g["mode"] == "virtual"]
    for ax, key, name in ((axes[0], "slot_max", "max"), (axes[1], "slot_rms", "RMS")):
        for loss in sorted({g["loss"] for g in ls}):
            pts = [(g["period"], g[key]) for g in ls if g["loss"] == loss and g[key] is not None]
            if pts:
                ax.plot(*zip(*pts), "o-", label=f"loss {loss:g}")
        for g in virt:
            if g[key] is not None:
                ax.axhline(g[key], color="k", ls="--", lw=0.9, label="virtual leader")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("broadcast period T [s]")
        ax.set_ylabel(f"slot error {name} [m]")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path


def compare(run_ls: Path, run_v: Path, path: Path) -> Path:
    """Slot error and leader–follower distance of a leader_state and a virtual run."""
    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 6))
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 2, sharex=True)
    for col, (run, title) in enumerate(((run_ls, "leader_state (acoustic link)"),
                                        (run_v, "virtual leader"))):
        with open(Path(run) / "timeseries.csv", encoding="utf-8") as fh:
            rows = list(csv.DictReader(fh))
        t = np.array([float(r["time"]) for r in rows])
        P = {v: np.array([[float(r[f"{v}.{c}"]) for c in "xyz"] for r in rows])
             for v in ("leader", "f1", "f2")}
        chi = np.array([math.atan2(float(r["leader.y_dot"]), float(r["leader.x_dot"]))
                        for r in rows])
        doc = json.loads((Path(run) / "metrics.json").read_text(encoding="utf-8"))
        for f in ("f1", "f2"):
            ref = _ref_slot(run, f)
            c, s = np.cos(chi), np.sin(chi)
            if ref is not None:
                a, b = ref
                d = P[f] - (P["leader"] + np.stack([c * a - s * b, s * a + c * b,
                                                    0 * c], axis=1))
                axes[0, col].plot(t, np.linalg.norm(d, axis=1), lw=0.8, label=f)
            axes[1, col].plot(t, np.linalg.norm(P[f] - P["leader"], axis=1), lw=0.8, label=f)
        axes[0, col].set_yscale("log")
        axes[0, col].set_title(title + f" (after {doc['formation_link']['after_t']:g} s: max "
                               + ", ".join(f"{k} {v['max']:.3g} m" for k, v in
                                           doc['formation_link']['slot_error'].items()) + ")",
                               fontsize=9)
        axes[0, col].set_ylabel("slot error vs the actual leader [m]")
        axes[1, col].set_ylabel("|p_f − p_L| [m] (R_f = 5 m)")
        axes[1, col].set_xlabel("t [s]")
        for ax in axes[:, col]:
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    return path


def _ref_slot(run, f):
    """(a, b) of follower f's slot from the run's resolved scenario (metadata.json)."""
    meta = json.loads((Path(run) / "metadata.json").read_text(encoding="utf-8"))
    sc = meta.get("resolved_scenario") or {}
    inst = (sc.get("instances") or {}).get(f"{f}_ref") or {}
    p = inst.get("parameters") or {}
    if "a" in p and "b" in p:
        return float(p["a"]), float(p["b"])
    if "R_f" in p and "side" in p and "beta_f" in p:
        return (-float(p["R_f"]) * math.cos(float(p["beta_f"])),
                int(p["side"]) * float(p["R_f"]) * math.sin(float(p["beta_f"])))
    return None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("folder", type=Path, nargs="?")
    ap.add_argument("--markdown", type=Path, default=None)
    ap.add_argument("--figure", type=Path, default=None)
    ap.add_argument("--compare", type=Path, nargs=2, default=None,
                    metavar=("RUN_LEADER_STATE", "RUN_VIRTUAL"))
    a = ap.parse_args(argv)
    if a.compare:
        print(compare(a.compare[0], a.compare[1], a.figure or Path("acoustic_compare.png")))
        return 0
    if a.folder is None:
        ap.error("give a campaign folder or --compare")
    groups = group(collect(a.folder))
    text = table(groups)
    (a.markdown or a.folder / "acoustic.md").write_text(text, encoding="utf-8")
    (a.folder / "acoustic.json").write_text(json.dumps(groups, indent=1), encoding="utf-8")
    print(figure(groups, a.figure or a.folder / "plots" / "acoustic.png"))
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
