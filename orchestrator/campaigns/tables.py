"""Campaigns: result tables -- headline metrics per run, ``results.csv``/``.parquet``, the summary
(success rate, quantiles, worst case, failures).

May import: defaults, campaigns.{spec,folders}; pyarrow (optional)."""
from __future__ import annotations

import math
import os
from pathlib import Path


from .folders import Campaign, _cell, _write_csv, read_record
from .spec import ANG, HEADLINE, POS, _num

def _followers(system) -> list:
    vs = [v for v in system.vehicles if v.controller]
    fs = [v for v in vs if v.name != "leader"]
    return fs or vs


def _f(v):
    """A metrics value as float (JSON 'inf'/'nan' strings included), None if not a number."""
    if isinstance(v, bool) or v is None:
        return None
    if isinstance(v, (int, float)):
        return float(v)
    if isinstance(v, str):
        try:
            return float(v)
        except ValueError:
            return None
    return None


def _worst(vals):
    """max of the values, inf/nan aware: inf (never settled) wins; None if there are none."""
    vals = [v for v in vals if v is not None]
    if not vals:
        return None
    if any(math.isnan(v) for v in vals):
        return math.nan
    return max(vals)


def headline_from_rows(rows: list, followers: list) -> dict:
    """The headline columns from metrics.py rows (one per vehicle and channel): worst follower
    ``settling_time`` (inf if a follower never settles), ``settled``, ``settling_time.<f>``,
    ``max_abs_e_{pos,ang}[_after_settling|_after]``, ``violations``, ``rearms`` (summed)."""
    fset = set(followers)
    fr = [r for r in rows if r.get("vehicle") in fset]
    out = {}
    if not fr:
        return out
    per = {}
    for r in fr:
        per.setdefault(r["vehicle"], []).append(_f(r.get("settling_time")))
    for v in followers:
        if v in per:
            out[f"settling_time.{v}"] = _worst(per[v])
    st = _worst(out.get(f"settling_time.{v}") for v in followers if v in per)
    out["settling_time"] = st
    out["settled"] = st is not None and math.isfinite(st)
    for suffix, col in (("", "max_abs_e"), ("_after_settling", "max_abs_e_after_settling"),
                        ("_after", "max_abs_e_after")):
        for grp, chans in (("pos", POS), ("ang", ANG)):
            out[f"max_abs_e_{grp}{suffix}"] = _worst(_f(r.get(col)) for r in fr
                                                     if r.get("channel") in chans)
    for col in ("violations", "rearms"):
        seen = {}
        for r in fr:
            x = _f(r.get(col))
            if x is not None:
                seen[r["vehicle"]] = x       # the same count on every channel row of a vehicle
        if seen:
            out[col] = int(sum(seen.values()))
    return {k: v for k, v in out.items() if v is not None}


def flatten_rows(rows: list) -> dict:
    """metrics.py rows -> ``metrics.<vehicle>.<channel>.<column>`` (numeric columns only)."""
    out = {}
    for r in rows:
        v, ch = r.get("vehicle"), r.get("channel")
        if v is None or ch is None:
            continue
        for k, x in r.items():
            if k in ("vehicle", "channel", "tol", "after_t", "residual_after_t", "violations",
                     "rearms"):
                continue
            fx = _f(x)
            if fx is not None:
                out[f"metrics.{v}.{ch}.{k}"] = fx
    return out


def series_metrics(series: dict, system, settings=None) -> dict:
    """Fallback headline (no pppauv_cosim.results.metrics): from the controllers' ``e_*`` outputs with
    the metrics tolerances (scenario [metrics], else pppauv_cosim.defaults, else 0.01)."""
    import numpy as np

    try:
        from ..defaults import get_param

        tol_p = float(get_param("metrics", "tol_position", settings=settings))
        tol_a = float(get_param("metrics", "tol_angle", settings=settings))
    except Exception:
        tol_p = tol_a = 0.01
    t = np.asarray(series.get("time", []), dtype=float)
    rows = []
    if t.size == 0:
        return {}
    for v in _followers(system):
        for ch in POS + ANG:
            e = series.get(f"{v.controller}.e_{ch}")
            if e is None:
                continue
            a = np.abs(np.asarray(e, dtype=float))
            bad = np.flatnonzero(~(a < (tol_p if ch in POS else tol_a)))
            if bad.size == 0:
                ts = float(t[0])
            elif bad[-1] == t.size - 1:
                ts = math.inf
            else:
                ts = float(t[bad[-1] + 1])
            after = a[t >= ts] if math.isfinite(ts) else a[:0]
            row = {"vehicle": v.name, "channel": ch, "settling_time": ts,
                   "max_abs_e": float(a.max()),
                   "max_abs_e_after_settling": float(after.max()) if after.size else None}
            for col in ("violations", "rearms"):
                x = series.get(f"{v.controller}.{col}")
                if x is not None and len(x):
                    row[col] = float(x[-1])
            rows.append(row)
    return headline_from_rows(rows, [v.name for v in _followers(system)])


def _num_leaf(v):
    if isinstance(v, bool):
        return v
    if isinstance(v, (int, float)):
        return v
    if isinstance(v, str) and v.strip().lower() in ("nan", "inf", "-inf", "+inf", "infinity",
                                                    "-infinity"):
        return float(v)
    return None


# ----------------------------------------------------------------------------------------------
# aggregation


def aggregate(c: Campaign) -> list:
    """One row per planned run (``pending`` for runs without a record)."""
    rows = []
    for r in c.plan:
        rec = read_record(c.folder / "runs" / r.run_id)
        row = {"index": r.index, "run_id": r.run_id, "origin": r.origin}
        if rec is None:
            row.update(status="pending", error_kind=None, error=None, wall_time=None, sim_time=None)
            rec = {}
        else:
            row.update(status=rec.get("status"), error_kind=rec.get("error_kind"),
                       error=rec.get("error") or None, wall_time=rec.get("wall_time"),
                       sim_time=rec.get("sim_time"))
        for k, v in r.values.items():
            row[k] = v
        for k, v in (rec.get("init") or {}).items():
            row[f"init.{k}"] = v
        for k, v in (rec.get("metrics") or {}).items():
            row[k] = _num_leaf(v) if isinstance(v, str) else v
        rows.append(row)
    return rows


def _columns(rows: list, keys: list) -> list:
    fixed = ["index", "run_id", "origin", "status", "error_kind", "error", "wall_time", "sim_time"]
    seen = set(fixed)
    cols = list(fixed)
    for k in keys:
        if k not in seen:
            cols.append(k)
            seen.add(k)
    rest = []
    for row in rows:
        for k in row:
            if k not in seen:
                seen.add(k)
                rest.append(k)
    first = {k: i for i, k in enumerate(rest)}

    def order(k):
        if k.startswith("init."):
            return (0, first[k], "")          # as drawn: f1.x0 f1.y0 ...
        if k in HEADLINE:
            return (1, HEADLINE.index(k), "")
        if k.startswith("settling_time."):
            return (2, first[k], "")
        return (3, 0, k)
    return cols + sorted(rest, key=order)


def _parquet(path: Path, cols: list, rows: list) -> str | None:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return "results.parquet needs pyarrow (pip install pyarrow); only results.csv was written"
    arrays = {}
    for k in cols:
        vals = [row.get(k) for row in rows]
        present = [v for v in vals if v is not None]
        if present and all(isinstance(v, bool) for v in present):
            arrays[k] = pa.array(vals, type=pa.bool_())
        elif present and all(isinstance(v, int) and not isinstance(v, bool) for v in present):
            arrays[k] = pa.array(vals, type=pa.int64())
        elif present and all(_num(v) for v in present):
            arrays[k] = pa.array([None if v is None else float(v) for v in vals], type=pa.float64())
        else:
            arrays[k] = pa.array([None if v is None else (v if isinstance(v, str) else _cell(v))
                                  for v in vals], type=pa.string())
    table = pa.table(arrays)
    tmp = path.with_name(f".{path.name}.tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)
    return None


def write_results(c: Campaign, rows: list, summary: dict, text: str):
    from ..results.recording import write_json_atomic

    cols = _columns(rows, c.spec.swept_keys())
    _write_csv(c.folder / "results.csv", cols, rows)
    warn = _parquet(c.folder / "results.parquet", cols, rows)
    if warn:
        summary.setdefault("warnings", []).append(warn)
    write_json_atomic(c.folder / "summary.json", summary)
    tmp = c.folder / ".summary.txt.tmp"
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, c.folder / "summary.txt")


def _finite(v) -> bool:
    return _num(v) and math.isfinite(float(v))


def _quantiles(xs: list) -> dict:
    import numpy as np

    a = np.asarray(xs, dtype=float)
    q = {"n": int(a.size)}
    if a.size:
        for name, p in (("min", 0), ("p05", 5), ("p25", 25), ("p50", 50), ("p75", 75), ("p95", 95),
                        ("max", 100)):
            q[name] = float(np.percentile(a, p))
        q["mean"] = float(a.mean())
        q["std"] = float(a.std())
    return q


def _tolerances(c: Campaign) -> dict:
    m = c.base.get("metrics") if isinstance(c.base.get("metrics"), dict) else {}
    out = {}
    for k, name in (("position", "tol_position"), ("angle", "tol_angle")):
        v = m.get(name)
        if v is None:
            try:
                from ..defaults import get_param

                v = get_param("metrics", name)
            except Exception:
                v = 0.01
        out[k] = v
    return out


def summarize(c: Campaign, rows: list):
    """(summary dict, printable text)."""
    n = len(rows)
    counts = {}
    for r in rows:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    done = n - counts.get("pending", 0)
    ok_rows = [r for r in rows if r["status"] == "ok"]
    metric = c.spec.metric
    vals = [(float(r[metric]), r) for r in ok_rows if _finite(r.get(metric))]
    not_settled = [r for r in ok_rows if metric == "settling_time" and r.get("settled") is False]
    s = {"campaign": str(c.folder), "scenario_file": str(c.path), "runs": n, "finished": done,
         "status_counts": counts,
         "success_rate": (len(ok_rows) / done) if done else None,
         "metric": metric, "metric_stats": _quantiles([v for v, _ in vals]),
         "not_settled": len(not_settled),
         "tolerance": _tolerances(c)}
    def shown(w):
        d = {k: w.get(k) for k in c.spec.swept_keys() if w.get(k) is not None}
        d.update({k: v for k, v in w.items() if k.startswith("init.")})
        return d

    worst = None
    if not_settled:
        w = not_settled[0]
        worst = {"run_id": w["run_id"], "index": w["index"], metric: None, "reason": "did not settle",
                 "values": shown(w)}
    elif vals:
        v, w = max(vals, key=lambda x: x[0])
        worst = {"run_id": w["run_id"], "index": w["index"], metric: v, "values": shown(w)}
    s["worst_case"] = worst
    extra = {}
    for k in ("max_abs_e_pos_after_settling", "max_abs_e_ang_after_settling", "max_abs_e_pos_after",
              "max_abs_e_ang_after"):
        xs = [(float(r[k]), r) for r in ok_rows if _finite(r.get(k))]
        if xs:
            v, w = max(xs, key=lambda x: x[0])
            extra[k] = dict(_quantiles([x for x, _ in xs]), worst_run=w["run_id"])
    s["other_metrics"] = extra
    fails = [r for r in rows if r["status"] in ("failed", "timeout")]
    s["failures"] = [{"run_id": r["run_id"], "index": r["index"], "status": r["status"],
                      "error_kind": r.get("error_kind"), "error": r.get("error")} for r in fails]

    lines = [f"campaign {c.folder} ({c.path.name}): {n} runs, {done} finished"]
    cs = ", ".join(f"{counts.get(k, 0)} {k}" for k in ("ok", "failed", "timeout", "pending")
                   if counts.get(k))
    rate = f"{100.0 * s['success_rate']:.1f} %" if s["success_rate"] is not None else "n/a"
    lines.append(f"status: {cs}; success rate {rate}")
    ms = s["metric_stats"]
    if ms["n"]:
        unit = " s" if metric.startswith("settling_time") else ""
        tl = s["tolerance"]
        tol = (f" (worst follower and channel, |e| < {tl['position']:g} m / {tl['angle']:g} rad)"
               if metric == "settling_time" else "")
        lines.append(f"{metric}{tol}, {ms['n']} runs" +
                     (f", {len(not_settled)} did not settle" if not_settled else "") + ":")
        lines.append("  " + "  ".join(f"{k} {ms[k]:.4g}{unit}" for k in
                                      ("min", "p05", "p25", "p50", "p75", "p95", "max")) +
                     f"  mean {ms['mean']:.4g}{unit}")
    elif not_settled:
        lines.append(f"{metric}: no run settled ({len(not_settled)} ok runs did not settle)")
    for k, q in extra.items():
        unit = "m" if "pos" in k else "rad"
        lines.append(f"{k} [{unit}]: p50 {q['p50']:.3g}  p95 {q['p95']:.3g}  max {q['max']:.3g} "
                         f"(run {q['worst_run']})")
    if worst:
        vals_txt = ", ".join(f"{k} = {_cell(v)}" for k, v in worst["values"].items())
        what = worst.get("reason") or f"{metric} = {worst[metric]:.4g}"
        lines.append(f"worst case: run {worst['index']} ({worst['run_id']}): {what}" +
                     (f"; {vals_txt}" if vals_txt else ""))
    for f in s["failures"][:10]:
        lines.append(f"  {f['status']} run {f['index']} ({f['run_id']}, {f['error_kind']}): "
                     f"{(f['error'] or '')[:240]}")
    if len(s["failures"]) > 10:
        lines.append(f"  ... {len(s['failures']) - 10} more in results.csv")
    return s, "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------------------------
