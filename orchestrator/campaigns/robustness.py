"""Tables and the summary plot of the robustness campaign (scenarios/robustness_campaign.toml).

    python -m pppauv_cosim.campaigns.robustness CAMPAIGN_FOLDER [--markdown OUT.md]

Reads every run record (``runs/*/sweep_run.json``) of a campaign whose grid sweeps
``instances.<plant>.plant_scale`` (the plant case), ``formation.controller.inverse_model``,
``formation.controller.law`` and ``instances.<ctrl>.parameters`` (the tau limits, ``{}`` = none),
and writes ``robustness.md`` (the README tables) and ``plots/robustness.png`` into the folder.

Definitions (one AUV, 300 s):
* **bounded**: the run completed (no non-finite value, |θ| < θ_max; SPEC §1) and
  max|e| over t ≥ 200 s (the metrics' ``t_after``) is below 1 m in position and 0.5 rad in angle;
* **settled**: the metrics' settling (|e| below the scenario's [metrics] tolerances for the rest of
  the run); settling time = the latest channel's, s;
* max|τ| = the largest |tau_*| over the five channels (N, N m), from the recorded samples;
* saturated = share of samples with some |tau_i| at its limit (limited runs, from timeseries.csv);
* violations / re-arms: envelope counts of PP-IFTSMC (SPEC §12.3); FTSMC has no envelope.

May import: the standard library, numpy, matplotlib.
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

BOUND_POS, BOUND_ANG = 1.0, 0.5   # m, rad: "bounded" (module doc)
from ..setup.plant_match import GROUPS as _GROUPS  # noqa: E402

GROUP_ORDER = tuple(_GROUPS)          # the coefficient groups of plant_scale, in their order


def case_label(scale: dict) -> str:
    """'nominal', 'mass x0.5', 'damping missing', 'damping, lift, restoring missing'."""
    if not scale:
        return "nominal (REMUS 100)"
    missing = [g for g in GROUP_ORDER if g in scale and scale[g] == 0]
    scaled = [f"{g} x{scale[g]:g}" for g in GROUP_ORDER if g in scale and scale[g] != 0]
    parts = scaled + ([", ".join(missing) + " missing"] if missing else [])
    return "; ".join(parts)


def _limits_label(limits: dict) -> str:
    """'none', 'REMUS-100' (9, 12, 12, 8, 8; scenarios/formation_limited.toml), 'REMUS-100 x10'."""
    if not limits:
        return "none"
    base = {"tau_X_max": 9.0, "tau_Y_max": 12.0, "tau_Z_max": 12.0, "tau_M_max": 8.0,
            "tau_N_max": 8.0}
    k = {limits.get(n, math.nan) / v for n, v in base.items()}
    if len(k) == 1 and math.isfinite(next(iter(k))):
        k = next(iter(k))
        return "REMUS-100" if k == 1 else f"REMUS-100 x{k:g}"
    return "limits " + ", ".join(f"{v:g}" for v in limits.values())


def _saturated_share(run_dir: Path, limits: dict, ctrl: str) -> float | None:
    """Share of recorded samples with any of the controller's τ at its limit (``limits``:
    ``tau_*_max`` of the case)."""
    import numpy as np

    from ..results.recording import read_timeseries

    p = run_dir / "timeseries.csv"
    if not limits or not p.exists():
        return None
    series = read_timeseries(p)
    cols = [(series[f"{ctrl}.{k[:-4]}"], float(v)) for k, v in limits.items()
            if k.endswith("_max") and f"{ctrl}.{k[:-4]}" in series]
    if not len(series["time"]):
        return None
    if not cols:
        return 0.0
    a = np.abs(np.column_stack([x for x, _ in cols]))
    lim = np.asarray([v for _, v in cols])
    return float(np.mean(np.any(a >= lim * (1 - 1e-9), axis=1)))


def collect(folder: Path) -> list:
    """One dict per finished run (module doc)."""
    out = []
    for rec_path in sorted((folder / "runs").glob("*/sweep_run.json")):
        rec = json.loads(rec_path.read_text(encoding="utf-8"))
        vals = rec.get("values", {})
        scale = next((v for k, v in vals.items() if k.endswith(".plant_scale")), {})
        lim_key = next((k for k in vals if k.startswith("instances.") and k.endswith(".parameters")),
                       None)
        limits = vals.get(lim_key, {}) if lim_key else {}
        ctrl = lim_key.split(".")[1] if lim_key else "leader_ctrl"
        m = rec.get("metrics") or {}
        ok = rec.get("status") == "ok"
        taus = [v for k, v in m.items() if k.endswith(".max_abs_tau") and v is not None]
        pos, ang = m.get("max_abs_e_pos_after"), m.get("max_abs_e_ang_after")
        bounded = bool(ok and pos is not None and ang is not None and math.isfinite(pos)
                       and math.isfinite(ang) and pos < BOUND_POS and ang < BOUND_ANG)
        out.append({
            "case": case_label(scale), "scale": scale,
            "inverse_model": vals.get("formation.controller.inverse_model", "full"),
            "law": vals.get("formation.controller.law", "pp_iftsmc"),
            "limits": _limits_label(limits),
            "status": rec.get("status"), "t_end": rec.get("sim_time"),
            "error": (rec.get("error") or "")[:300],
            "bounded": bounded, "settled": bool(ok and m.get("settled")),
            "settling_time": m.get("settling_time") if ok else None,
            "max_e_pos_after": pos, "max_e_ang_after": ang,
            "max_abs_tau": max(taus) if taus else None,
            "violations": m.get("violations"), "rearms": m.get("rearms"),
            "saturated": _saturated_share(rec_path.parent, limits, ctrl) if ok else None,
        })
    return out


def _f(x, fmt="{:.3g}", none="–"):
    return none if x is None or (isinstance(x, float) and not math.isfinite(x)) else fmt.format(x)


def _cell(r) -> str:
    if r["status"] != "ok":
        return f"✗ {_f(r['t_end'], '{:.3g}')} s"
    if not r["bounded"]:
        return f"unbounded ({_f(r['max_e_pos_after'])} m)"
    if r["settled"]:
        return f"{_f(r['settling_time'], '{:.1f}')} s"
    return f"bounded ({_f(r['max_e_pos_after'])} m)"


def _limits_key(lim: str):
    """none, REMUS-100, REMUS-100 x10, x30, ..., other limits."""
    if lim == "none":
        return (0, 0.0, lim)
    if lim == "REMUS-100":
        return (1, 1.0, lim)
    if lim.startswith("REMUS-100 x"):
        return (1, float(lim.split("x", 1)[1]), lim)
    return (2, 0.0, lim)


def _combo_key(c):
    return (_limits_key(c[2]), c[0] != "full", c[1] != "pp_iftsmc", c)


def tables(rows: list) -> str:
    combos = sorted({(r["inverse_model"], r["law"], r["limits"]) for r in rows}, key=_combo_key)
    lines = ["| inverse_model | law | limits | bounded | settled | t_settle median [max] s | "
             "max\\|τ\\| median [max] | saturated (median) | violations / re-arms (total) |",
             "|---|---|---|---|---|---|---|---|---|"]
    import numpy as np
    for c in combos:
        rs = [r for r in rows if (r["inverse_model"], r["law"], r["limits"]) == c]
        b = [r for r in rs if r["bounded"]]
        st = [r["settling_time"] for r in rs if r["settled"] and r["settling_time"] is not None]
        tau = [r["max_abs_tau"] for r in b if r["max_abs_tau"] is not None]
        sat = [r["saturated"] for r in b if r["saturated"] is not None]
        vio = sum(int(r["violations"] or 0) for r in b)
        rea = sum(int(r["rearms"] or 0) for r in b)
        lines.append(
            f"| {c[0]} | {c[1]} | {c[2]} | {len(b)}/{len(rs)} | {len(st)}/{len(rs)} | "
            f"{_f(float(np.median(st)) if st else None, '{:.1f}')} [{_f(max(st) if st else None, '{:.1f}')}] | "
            f"{_f(float(np.median(tau)) if tau else None)} [{_f(max(tau) if tau else None)}] | "
            f"{_f(float(np.median(sat)) if sat else None, '{:.0%}')} | {vio} / {rea} |")
    out = "\n".join(lines) + "\n\n"
    for lim in sorted({r["limits"] for r in rows}, key=_limits_key):
        cols = [c for c in combos if c[2] == lim]
        cases = []
        for r in rows:
            if r["case"] not in cases:
                cases.append(r["case"])
        cases.sort(key=lambda s: (not s.startswith("nominal"), "missing" in s, s))
        out += (f"Per plant case, limits {lim} (settling time, or the end of a failed run ✗):\n\n"
                "| plant | " + " | ".join(f"{c[0]} / {c[1]}" for c in cols) + " |\n"
                "|---|" + "---|" * len(cols) + "\n")
        for case in cases:
            cells = []
            for c in cols:
                r = next((r for r in rows if r["case"] == case and
                          (r["inverse_model"], r["law"], r["limits"]) == c), None)
                cells.append(_cell(r) if r else "")
            out += f"| {case} | " + " | ".join(cells) + " |\n"
        out += "\n"
    return out


def plot(rows: list, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    combos = sorted({(r["inverse_model"], r["law"], r["limits"]) for r in rows}, key=_combo_key)
    cases = []
    for r in rows:
        if r["case"] not in cases:
            cases.append(r["case"])
    cases.sort(key=lambda s: (not s.startswith("nominal"), "missing" in s, s))
    M = np.full((len(cases), len(combos)), np.nan)
    fig, ax = plt.subplots(figsize=(1.3 * len(combos) + 3.5, 0.42 * len(cases) + 1.8))
    for r in rows:
        i, j = cases.index(r["case"]), combos.index((r["inverse_model"], r["law"], r["limits"]))
        M[i, j] = 2 if r["settled"] else (1 if r["bounded"] else 0)
        ax.text(j, i, _cell(r).replace(" s", ""), ha="center", va="center", fontsize=6.5)
    cmap = matplotlib.colors.ListedColormap(["#f4a6a6", "#f7e3a1", "#a9dfa9"])
    ax.imshow(M, cmap=cmap, vmin=-0.5, vmax=2.5, aspect="auto")
    ax.set_xticks(range(len(combos)))
    ax.set_xticklabels([f"{a}\n{b}\n{c}" for a, b, c in combos], fontsize=7)
    ax.set_yticks(range(len(cases)))
    ax.set_yticklabels(cases, fontsize=7)
    ax.set_title("plant mismatch x inverse_model x law x tau limits, 300 s: green settled, "
                 "yellow bounded, red failed/unbounded", fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("folder", type=Path)
    ap.add_argument("--markdown", type=Path, default=None)
    a = ap.parse_args(argv)
    rows = collect(a.folder)
    text = tables(rows)
    (a.markdown or a.folder / "robustness.md").write_text(text, encoding="utf-8")
    (a.folder / "robustness.json").write_text(json.dumps(rows, indent=1), encoding="utf-8")
    plot(rows, a.folder / "plots" / "robustness.png")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
