"""``report.html``: one page per run folder that a browser opens offline.

:func:`write_report` reads what the run left (status.json, metadata.json, metrics.json,
comparison rows, events.csv, the figures) and writes ``report.html`` beside it: the status, the
settings, the metrics table with units and the definitions of its columns, the events, every
figure (``<img>`` with a relative link, so the page works wherever the folder is copied) and
links to every file. No script, no external resource. :func:`write_campaign_report` does the
same for a campaign folder (its tables and plots).

May import: the standard library, results.recording (JSON), results.plots (figure names).
"""
from __future__ import annotations

import csv
import html
import json
import math
from pathlib import Path

REPORT = "report.html"

#: metric columns of the table: (key, header, unit kind, definition)
#: unit kinds: "e" the channel's unit (m or rad), "U" its acceleration, "tau" N or N·m,
#: "s" seconds, "es" unit·s, "" none
METRIC_COLUMNS = (
    ("settling_time", "t_settle", "s", "time after which |e| stays below the settling tolerance "
                                       "(metrics.tol_position / tol_angle); inf: never settled"),
    ("max_abs_e", "max|e|", "e", "largest tracking error |e| over the run"),
    ("max_abs_e_after", "max|e| after", "e", "largest |e| over the metrics' window "
                                             "t ≥ after_t (the steady state)"),
    ("iae", "IAE", "es", "integral of |e| over the run"),
    ("rho_final", "ρ(T)", "e", "the prescribed envelope at the end of the run"),
    ("max_abs_w", "max|e/ρ|", "", "largest normalized error; above 1 the envelope was left"),
    ("max_abs_U", "max|U|", "U", "largest virtual control |U| (η̈ coordinates)"),
    ("max_abs_tau", "max|τ|", "tau", "largest generalized force |τ| applied to the plant"),
    ("residual_lo", "res. min", "U", "smallest observer residual Ud − Ûd over its window"),
    ("residual_hi", "res. max", "U", "largest observer residual Ud − Ûd over its window"),
    ("channel_violations", "viol.", "", "strict envelope violations |e| ≥ ρ of this channel"),
    ("channel_margin_exits", "exits", "", "exits from the envelope's safety margin"),
    ("channel_rearms", "re-arms", "", "re-arms of the envelope after a violation"),
)

ACC = {"m": "m/s²", "rad": "rad/s²"}
TAU_UNIT = {"x": "N", "y": "N", "z": "N", "theta": "N·m", "psi": "N·m"}

#: what each figure shows (by file-name prefix)
FIGURE_TEXT = (
    ("trajectory_3d", "paths of every vehicle in 3-D (z down) and from above, references dashed"),
    ("formation_errors", "tracking error |e| of every vehicle per channel (log) against the "
                         "settling tolerance"),
    ("formation_frame", "followers in the leader's frame (forward, starboard, down) against "
                        "their slots"),
    ("formation_distances", "inter-vehicle distances against the desired ones, and their "
                            "error"),
    ("formation_top", "top view with the formation's shape at several instants"),
    ("comparison", "every vehicle side by side per channel: e, |e| against the tolerance, U, "
                   "the observer residual"),
    ("errors_", "tracking error per channel inside its envelope ±ρ: the whole run (log) and "
                "the transient"),
    ("control_", "generalized forces τ and virtual control U per channel (bands: min/max "
                 "over every step)"),
    ("disturbance_", "disturbance estimate Ûd against dist_*, and the residual Ud − Ûd"),
)

CSS = """
body{font-family:system-ui,sans-serif;margin:1.5em;max-width:1400px;color:#222}
h1{font-size:1.5em;margin-bottom:.2em} h2{font-size:1.2em;margin-top:1.6em;border-bottom:1px
solid #ccc} table{border-collapse:collapse;font-size:.85em;margin:.5em 0}
td,th{border:1px solid #ccc;padding:2px 6px;text-align:right;white-space:nowrap}
th{background:#f2f2f2}
td.l,th.l{text-align:left} .ok{color:#060;font-weight:bold} .bad{color:#a00;font-weight:bold}
figure{margin:1em 0} figure img{max-width:100%;border:1px solid #ddd}
figcaption{font-size:.9em;color:#444} dl{font-size:.85em} dt{font-weight:bold}
.small{font-size:.85em;color:#555}
"""


def _e(x) -> str:
    return html.escape(str(x), quote=True)


def _read_json(p: Path):
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def _num(v) -> str:
    if v is None or v == "":
        return "–"
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, int):
        return str(v)
    try:
        x = float(v)
    except (TypeError, ValueError):
        return _e(v)
    if math.isnan(x):
        return "–"
    if math.isinf(x):
        return "inf" if x > 0 else "−inf"
    return f"{x:.4g}"


def _unit(kind: str, row: dict) -> str:
    u = row.get("unit") or ""
    return {"e": u, "U": ACC.get(u, ""), "tau": TAU_UNIT.get(row.get("channel"), ""),
            "s": "s", "es": f"{u}·s" if u else "", "": ""}[kind]


def _table(header: list, rows: list, left=1) -> str:
    out = ["<table><tr>"]
    out += [f'<th class="{"l" if i < left else ""}">{h}</th>' for i, h in enumerate(header)]
    out.append("</tr>")
    for r in rows:
        out.append("<tr>" + "".join(f'<td class="{"l" if i < left else ""}">{c}</td>'
                                    for i, c in enumerate(r)) + "</tr>")
    out.append("</table>")
    return "".join(out)


def _figure_text(name: str) -> str:
    for prefix, text in FIGURE_TEXT:
        if name.startswith(prefix):
            return text
    return ""


def _figures(run_dir: Path) -> list:
    order = [p for p, _ in FIGURE_TEXT]

    def key(p):
        k = next((i for i, pre in enumerate(order) if p.name.startswith(pre)), len(order))
        return (k, p.name)

    return sorted((p for p in run_dir.iterdir()
                   if p.suffix.lower() in (".png", ".gif") and p.is_file()), key=key)


def _events(run_dir: Path) -> list:
    p = run_dir / "events.csv"
    if not p.is_file():
        return []
    try:
        with open(p, newline="", encoding="utf-8") as f:
            return list(csv.DictReader(f))
    except (OSError, csv.Error):
        return []


def _status_block(st: dict, meta: dict) -> str:
    ok = st.get("status") == "ok"
    parts = [f'<p>status: <span class="{"ok" if ok else "bad"}">{_e(st.get("status", "?"))}'
             f'</span> — {_e(st.get("message", ""))}</p>']
    facts = []
    if st.get("sim_time") is not None:
        facts.append(("simulated up to", f"{_num(st.get('sim_time'))} s"))
    if st.get("wall_time") is not None:
        facts.append(("co-simulation wall time", f"{_num(st.get('wall_time'))} s"))
    if st.get("realtime_factor"):
        facts.append(("simulated s per wall s", _num(st.get("realtime_factor"))))
    facts.append(("steps", f"{st.get('steps_done', '?')} / {st.get('steps_total', '?')}"))
    for k in ("instance", "variable", "time", "kind"):
        if not ok and st.get(k) not in (None, ""):
            facts.append((k, _e(st.get(k))))
    if st.get("postprocess_errors"):
        facts.append(("post-processing errors", "<br>".join(_e(x)
                                                            for x in st["postprocess_errors"])))
    facts.append(("created", _e(meta.get("created", ""))))
    facts.append(("execution", _e(st.get("execution", meta.get("execution", "")))))
    return "".join(parts) + _table(["", ""], facts)


def _settings_block(meta: dict) -> str:
    rs = meta.get("resolved_scenario") or {}
    sim = rs.get("simulation") or {}
    rows = [(k, _e(sim[k])) for k in ("start", "stop", "step", "algorithm", "output_interval",
                                      "seed") if k in sim]
    rows.append(("scenario file", _e(meta.get("scenario_file", ""))))
    if meta.get("overrides"):
        rows.append(("overrides (--set)", "<br>".join(_e(x) for x in meta["overrides"])))
    if meta.get("git_commit"):
        rows.append(("git commit", _e(meta["git_commit"])))
    out = [_table(["setting", "value"], rows)]
    fmus = meta.get("fmus") or {}
    if isinstance(fmus, dict) and fmus:
        frows = []
        for k, f in fmus.items():
            f = f if isinstance(f, dict) else {"path": f}
            frows.append((_e(k), _e(f.get("model_name", "")), _e(f.get("path", "")),
                          _e(str(f.get("sha256", ""))[:12])))
        out.append(_table(["FMU", "model", "file", "sha256"], frows, left=4))
    vs = meta.get("vehicles") or []
    if vs:
        vrows = [tuple(_e(v.get(k, "")) if isinstance(v, dict) else _e(v)
                       for k in ("name", "plant", "controller", "reference", "disturbance"))
                 for v in vs[:200]]
        out.append(_table(["vehicle", "plant", "controller", "reference", "disturbance"],
                          vrows, left=5))
        if len(vs) > 200:
            out.append(f'<p class="small">… and {len(vs) - 200} more vehicles '
                       "(metadata.json)</p>")
    ws = meta.get("warnings") or []
    if ws:
        out.append("<p>setup warnings:</p><ul>" + "".join(f"<li>{_e(w)}</li>" for w in ws[:50])
                   + "</ul>")
    return "".join(out)


def _metrics_block(m: dict) -> str:
    rows = m.get("rows") or []
    if not rows:
        return "<p>no metrics (run with post-processing for metrics.csv)</p>"
    header = ["vehicle", "channel"] + [f"{h}" for _, h, _, _ in METRIC_COLUMNS]
    body = []
    for r in rows:
        cells = [_e(r.get("vehicle", "")), _e(r.get("channel", ""))]
        for key, _, kind, _ in METRIC_COLUMNS:
            u = _unit(kind, r)
            v = _num(r.get(key))
            cells.append(v + (f" {u}" if u and v not in ("–",) else ""))
        body.append(cells)
    src = {r.get("source") for r in rows if r.get("source")}
    out = [_table(header, body, left=2)]
    if src:
        out.append(f'<p class="small">computed from: {_e(", ".join(sorted(src)))}</p>')
    out.append("<dl>" + "".join(f"<dt>{h}</dt><dd>{_e(d)}</dd>"
                               for _, h, _, d in METRIC_COLUMNS) + "</dl>")
    comp = m.get("comparison") or []
    if comp:
        keys = [k for k in ("vehicle", "label", "violations", "rearms") if k in comp[0]]
        keys += [k for k in comp[0] if k.startswith("settling_time_")][:5]
        out.append("<h3>comparison</h3>" + _table(keys, [[_num(c.get(k)) if k not in
                                                          ("vehicle", "label") else
                                                          _e(c.get(k, "")) for k in keys]
                                                         for c in comp], left=2))
    return "".join(out)


def _files_block(run_dir: Path) -> str:
    items = []
    for p in sorted(run_dir.iterdir()):
        if p.is_file() and p.name != REPORT:
            items.append(f'<li><a href="{_e(p.name)}">{_e(p.name)}</a> '
                         f'<span class="small">({p.stat().st_size:,} bytes)</span></li>')
    return "<ul>" + "".join(items) + "</ul>"


def _page(title: str, sections: list) -> str:
    body = "".join(f"<h2>{_e(h)}</h2>{s}" for h, s in sections)
    return (f'<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">'
            f'<meta name="viewport" content="width=device-width, initial-scale=1">'
            f"<title>{_e(title)}</title><style>{CSS}</style></head>"
            f"<body><h1>{_e(title)}</h1>{body}</body></html>\n")


def _write(path: Path, text: str) -> Path:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)
    return path


def write_report(run_dir, series=None, system=None, settings=None) -> Path:
    """Write ``report.html`` into the run folder ``run_dir`` (the hook after the figures; the
    other arguments are those of the hooks and not needed). Returns its path."""
    run_dir = Path(run_dir)
    st = _read_json(run_dir / "status.json") or {}
    meta = _read_json(run_dir / "metadata.json") or {}
    m = _read_json(run_dir / "metrics.json") or {}
    title = f"{Path(str(meta.get('scenario_file', run_dir.name))).stem} — {run_dir.name}"
    desc = (meta.get("resolved_scenario") or {}).get("description")
    sections = [("status", (f"<p>{_e(desc)}</p>" if desc else "") + _status_block(st, meta)),
                ("metrics", _metrics_block(m))]
    evs = _events(run_dir)
    if evs:
        keys = [k for k in ("time", "target", "action", "value", "value_before") if k in evs[0]]
        sections.append(("events", _table(keys, [[_e(e.get(k, "")) for k in keys]
                                                 for e in evs], left=len(keys))))
    figs = _figures(run_dir)
    if figs:
        sections.append(("figures", "".join(
            f'<figure id="{_e(p.stem)}"><img src="{_e(p.name)}" alt="{_e(p.name)}" '
            f'loading="eager"><figcaption><b>{_e(p.name)}</b> — {_e(_figure_text(p.name))}'
            "</figcaption></figure>" for p in figs)))
    else:
        sections.append(("figures", "<p>no figures (--no-plots, or the run did not finish; "
                                    "`pppauv-cosim plot RUN_DIR` draws them)</p>"))
    sections.append(("settings", _settings_block(meta)))
    sections.append(("files", _files_block(run_dir)))
    return _write(run_dir / REPORT, _page(title, sections))


def write_campaign_report(folder, rows=None) -> Path:
    """``report.html`` of a campaign folder: its summary tables (CSV files) and plots."""
    folder = Path(folder)
    sections = []
    for name in ("summary.csv", "statistics.csv", "results.csv"):
        p = folder / name
        if not p.is_file():
            continue
        try:
            with open(p, newline="", encoding="utf-8") as f:
                data = list(csv.reader(f))
        except (OSError, csv.Error):
            continue
        if not data:
            continue
        shown = data[1:201]
        more = len(data) - 1 - len(shown)
        sections.append((name, _table([_e(h) for h in data[0]],
                                      [[_e(c) for c in r] for r in shown], left=1) +
                         (f'<p class="small">… {more} more rows in <a href="{_e(name)}">'
                          f"{_e(name)}</a></p>" if more > 0 else "")))
    figs = sorted(p.relative_to(folder).as_posix() for d in (folder, folder / "plots")
                  if d.is_dir() for p in d.iterdir() if p.suffix.lower() == ".png")
    if figs:
        sections.append(("plots", "".join(
            f'<figure><img src="{_e(p)}" alt="{_e(p)}"><figcaption>{_e(p)}'
            "</figcaption></figure>" for p in figs)))
    sections.append(("files", _files_block(folder)))
    return _write(folder / REPORT, _page(f"campaign {folder.name}", sections))
