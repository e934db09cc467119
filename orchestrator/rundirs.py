"""Finished run folders, after the fact: ``pppauv-cosim plot`` and ``pppauv-cosim compare``.

::

    pppauv-cosim plot RUN_DIR [FIGURE ...] [--set plots.KEY=V ...]
        re-draw a run's figures (all of them, or the named ones: file names or stems such as
        errors_f1) from its timeseries.csv, envelope.npz and metrics.json, and report.html
    pppauv-cosim compare RUN_A RUN_B [RUN ...] [--out DIR]
        overlay the runs' errors (with their envelopes ρ) and controls for the vehicles they
        share (compare_<vehicle>.png) and write their metrics side by side with the differences
        to the first run (compare.csv, compare.html)

A run folder is re-opened with the scenario file and overrides recorded in its metadata.json
(the FMUs are read, not run). Errors: one line naming the folder and the fix, exit status 2.

May import: everything (a command layer like cli.py).
"""
from __future__ import annotations

import argparse
import csv
import html
import json
import math
import sys
from pathlib import Path

from .errors import EXIT_OK, EXIT_SETUP, ScenarioError

PROG = "pppauv-cosim"


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        self.print_usage(sys.stderr)
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(EXIT_SETUP)


class RunDirError(Exception):
    pass


class Run:
    """A finished run folder: ``system`` (re-set-up from its scenario), ``series``,
    ``metrics`` (metrics.json), ``meta``, ``status``."""

    def __init__(self, run_dir, overrides=()):
        from .execution.run import setup
        from .results import recording

        d = Path(run_dir)
        if not d.is_dir():
            raise RunDirError(f"{d}: not a folder; give a run folder (it holds status.json)")
        self.dir = d
        self.meta = _json(d / "metadata.json")
        self.status = _json(d / "status.json")
        if self.meta is None:
            raise RunDirError(f"{d}: no readable metadata.json; give the folder of a run of "
                              f"`{PROG} SCENARIO.toml`")
        scen = self.meta.get("scenario_file")
        if not scen or not Path(scen).is_file():
            raise RunDirError(f"{d}: its scenario file {scen!r} is gone; restore it to "
                              "re-open the run")
        ov = list(self.meta.get("overrides") or []) + list(overrides)
        self.system = setup(scen, ov)
        ts = d / recording.CSV_NAME
        if not ts.is_file():
            ts = d / recording.PARTIAL_NAME
        if not ts.is_file():
            raise RunDirError(f"{d}: no timeseries.csv; the run recorded nothing to draw")
        self.series = read_series(ts)
        self.metrics = _json(d / "metrics.json") or {}

    @property
    def name(self) -> str:
        return self.dir.name


def _json(p: Path):
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def read_series(path) -> dict:
    """timeseries.csv -> {name: ndarray} (numpy's C parser; an unterminated last line of a
    partial file is dropped)."""
    import io

    import numpy as np

    text = Path(path).read_text(encoding="utf-8")
    if not text.endswith("\n"):
        text = text[:text.rfind("\n") + 1]
    head, _, body = text.partition("\n")
    names = next(csv.reader([head]))
    arr = np.loadtxt(io.StringIO(body), delimiter=",", ndmin=2) if body.strip() else \
        np.empty((0, len(names)))
    return {n: arr[:, j] for j, n in enumerate(names)}


# ----------------------------------------------------------------------------------------------
# plot


def plot_main(argv) -> int:
    p = _Parser(prog=f"{PROG} plot", description="re-draw the figures of a finished run folder "
                "(and its report.html)")
    p.add_argument("run_dir", metavar="RUN_DIR")
    p.add_argument("figures", nargs="*", metavar="FIGURE",
                   help="figures to draw (file names or stems, e.g. errors_f1); default: all "
                        "of the run's kind")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a setting, e.g. --set plots.zoom=60 or "
                        "--set plots.detail_followers=64")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress lines")
    try:
        args = p.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code) if isinstance(exc.code, int) else EXIT_SETUP
    from .results import plots, report

    try:
        run = Run(args.run_dir, [o for o in args.overrides if o.startswith("plots.")])
    except (RunDirError, ScenarioError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_SETUP
    say = (lambda text: None) if args.quiet else (lambda text: print(f"progress: {text}",
                                                                     file=sys.stderr,
                                                                     flush=True))
    names = [j[0] for j in plots.plan(run.system, None, run.metrics.get("rows"))]
    if args.figures:
        known = set(names) | {n.rsplit(".", 1)[0] for n in names}
        bad = [f for f in args.figures if f not in known and f"{f}.png" not in known]
        if bad:
            # a vehicle's figure outside the detail set: draw it anyway
            extra = _detail_names(run.system)
            bad = [f for f in bad if f not in extra and f"{f}.png" not in extra]
        if bad:
            print(f"error: {run.dir}: no figure {bad[0]!r} for this run; known: "
                  f"{', '.join(names)}", file=sys.stderr)
            return EXIT_SETUP
    settings = {"plots.enabled": True}          # also for a run made with --no-plots
    if args.figures and any(f.startswith(("errors_", "control_", "disturbance_"))
                            for f in args.figures):
        settings.update({"plots.detail_followers": len(run.system.vehicles),
                         "plots.max_vehicles": len(run.system.vehicles)})
    written = plots.make_plots(run.dir, run.series, run.system, settings,
                               only=args.figures or None, progress=say,
                               rows=run.metrics.get("rows"))
    report.write_report(run.dir)
    for w in written:
        print(w)
    print(run.dir / report.REPORT)
    return EXIT_OK


def _detail_names(system) -> set:
    from .results.plots import _safe_name

    return {f"{k}_{_safe_name(v.name)}.png" for v in system.vehicles
            for k in ("errors", "control", "disturbance")}


# ----------------------------------------------------------------------------------------------
# compare

#: the metrics compared (key, label, unit kind as in results.report)
COMPARED = ("settling_time", "max_abs_e", "max_abs_e_after", "iae", "max_abs_U", "max_abs_tau",
            "rho_final", "residual_lo", "residual_hi", "channel_violations", "channel_rearms")
MAX_VEHICLE_FIGURES = 6


def compare_main(argv) -> int:
    p = _Parser(prog=f"{PROG} compare", description="overlay two or more finished runs: errors, "
                "envelopes and controls of the vehicles they share, metrics side by side")
    p.add_argument("runs", nargs="+", metavar="RUN_DIR")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="folder for compare.csv, compare.html and the figures (default: "
                        "./compare-<first run>-<second run>)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress lines")
    try:
        args = p.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code) if isinstance(exc.code, int) else EXIT_SETUP
    if len(args.runs) < 2:
        print(f"error: compare needs at least two run folders (got {len(args.runs)})",
              file=sys.stderr)
        return EXIT_SETUP
    say = (lambda text: None) if args.quiet else (lambda text: print(f"progress: {text}",
                                                                     file=sys.stderr,
                                                                     flush=True))
    runs = []
    try:
        for r in args.runs:
            say(f"reading {r}")
            runs.append(Run(r))
    except (RunDirError, ScenarioError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_SETUP
    labels = _labels(runs)
    shared = [v.name for v in runs[0].system.vehicles
              if all(v.name in {w.name for w in r.system.vehicles} for r in runs[1:])]
    if not shared:
        print(f"error: the runs share no vehicle ({runs[0].dir}: "
              f"{', '.join(v.name for v in runs[0].system.vehicles)}); compare runs of the "
              "same scenario", file=sys.stderr)
        return EXIT_SETUP
    out = Path(args.out) if args.out else Path.cwd() / f"compare-{runs[0].name}-{runs[1].name}"
    out.mkdir(parents=True, exist_ok=True)
    figs = []
    for k, name in enumerate(shared[:MAX_VEHICLE_FIGURES]):
        say(f"figure {k + 1}/{min(len(shared), MAX_VEHICLE_FIGURES)}: compare_{name}.png")
        figs.append(compare_figure(runs, labels, name, out / f"compare_{_safe(name)}.png"))
    table = metrics_table(runs, labels, shared)
    _write_csv(out / "compare.csv", table)
    _write_html(out / "compare.html", runs, labels, shared, table, figs)
    for f in figs:
        print(f)
    print(out / "compare.csv")
    print(out / "compare.html")
    return EXIT_OK


def _safe(name: str) -> str:
    from .results.plots import _safe_name

    return _safe_name(name)


def _labels(runs) -> list:
    """A short label per run: its folder name, with the overrides that differ from the first."""
    out = []
    base = set(runs[0].meta.get("overrides") or [])
    for r in runs:
        ov = [o for o in (r.meta.get("overrides") or []) if o not in base]
        out.append(r.name + (f" ({', '.join(ov)})" if ov and r is not runs[0] else ""))
    return out


def compare_figure(runs, labels, vehicle: str, path: Path) -> Path:
    """Per channel: |e| (log) of every run with its ρ (dashed), and U; colour = run."""
    import numpy as np

    from .results import metrics as M
    from .results.figures import _fig, _log_axis, legend_below
    from .results.plots import ACC_UNIT, CH_LABEL, PNG_OPTIONS, decimate

    fig, axes = _fig(5, 2, 13.0)
    for k, r in enumerate(runs):
        v = next(x for x in r.system.vehicles if x.name == vehicle)
        sig = M.vehicle_signals(r.series, r.system, v)
        col = f"C{k % 10}"
        for i, c in enumerate(M.CHANNELS):
            ch = sig["channels"][c]
            if ch["e"] is not None:
                ae = np.abs(ch["e"])
                m = ae > 0
                axes[i, 0].plot(*decimate(ch["e_t"][m], ae[m], 4000), color=col, lw=0.9)
            if ch["rho"] is not None:
                mr = ch["rho"] > 0
                axes[i, 0].plot(*decimate(sig["tc"][mr], ch["rho"][mr], 4000), color=col,
                                lw=0.9, ls="--")
            if ch["U"] is not None:
                axes[i, 1].plot(*decimate(sig["tc"], ch["U"], 4000), color=col, lw=0.9)
    for i, c in enumerate(M.CHANNELS):
        if axes[i, 0].lines:
            _log_axis(axes[i, 0])
        axes[i, 0].set_ylabel("|e| " + CH_LABEL[c])
        axes[i, 1].set_ylabel(f"U {CH_LABEL[c].split()[0]} [{ACC_UNIT[c]}]")
        for ax in axes[i]:
            ax.grid(True, alpha=0.3)
    axes[0, 0].set_title(f"{vehicle}: |e| (solid) and ρ (dashed), log")
    axes[0, 1].set_title(f"{vehicle}: virtual control U")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    entries = [(lab, dict(color=f"C{k % 10}", lw=0.9)) for k, lab in enumerate(labels)]
    entries += [("|e|, U", dict(color="0.3", lw=0.9)), ("ρ", dict(color="0.3", lw=0.9, ls="--"))]
    legend_below(fig, entries, ncol=min(len(entries), 4))
    fig.savefig(path, dpi=90, pil_kwargs=PNG_OPTIONS)
    return path


def _float(x):
    try:
        return float(x)
    except (TypeError, ValueError):
        return None


def metrics_table(runs, labels, shared) -> list:
    """Rows (vehicle, channel, metric, unit, value per run ..., difference to the first run
    per further run)."""
    from .results.report import METRIC_COLUMNS, _unit

    kinds = {k: kind for k, _, kind, _ in METRIC_COLUMNS}
    by = []
    for r in runs:
        by.append({(x.get("vehicle"), x.get("channel")): x for x in r.metrics.get("rows") or []})
    header = ["vehicle", "channel", "metric", "unit"] + labels + \
        [f"{lab} − {labels[0]}" for lab in labels[1:]]
    rows = [header]
    chans = ("x", "y", "z", "theta", "psi")
    for v in shared:
        for c in chans:
            base = by[0].get((v, c))
            if base is None:
                continue
            for key in COMPARED:
                vals = [b.get((v, c), {}).get(key) for b in by]
                if all(x is None for x in vals):
                    continue
                f0 = _float(vals[0])
                diffs = []
                for x in vals[1:]:
                    fx = _float(x)
                    diffs.append("" if fx is None or f0 is None or not math.isfinite(fx) or
                                 not math.isfinite(f0) else repr(fx - f0))
                rows.append([v, c, key, _unit(kinds.get(key, ""), base)] +
                            ["" if x is None else str(x) for x in vals] + diffs)
    return rows


def _write_csv(path: Path, rows: list) -> None:
    with open(path, "w", newline="", encoding="utf-8") as f:
        csv.writer(f).writerows(rows)


def _write_html(path: Path, runs, labels, shared, table, figs) -> None:
    from .results.report import CSS, _num, _page, _table

    e = lambda x: html.escape(str(x), quote=True)   # noqa: E731
    n = len(runs)
    body = [(k[0], k[1], k[2], k[3]) for k in table[1:]]
    cells = []
    for row, (v, c, key, unit) in zip(table[1:], body):
        vals = row[4:4 + n]
        diffs = row[4 + n:]
        cells.append([e(v), e(c), e(key), e(unit)] + [_num(x) for x in vals] +
                     [_num(x) for x in diffs])
    runs_list = "<ul>" + "".join(
        f'<li>{e(lab)}: <a href="{e(_rel(r.dir, path.parent))}/report.html">'
        f"{e(r.dir)}</a> ({e((r.status or {}).get('status', '?'))})</li>"
        for r, lab in zip(runs, labels)) + "</ul>"
    sections = [("runs", runs_list),
                ("figures", "".join(f'<figure><img src="{e(f.name)}" alt="{e(f.name)}">'
                                    f"<figcaption>{e(f.name)}</figcaption></figure>"
                                    for f in figs) or "<p>no figures</p>"),
                ("metrics side by side", _table([e(h) for h in table[0]], cells, left=4) +
                 '<p class="small">the last columns: difference to the first run '
                 '(compare.csv has every digit)</p>')]
    if len(shared) > MAX_VEHICLE_FIGURES:
        sections[1] = ("figures", sections[1][1] + f'<p class="small">figures for the first '
                       f"{MAX_VEHICLE_FIGURES} of {len(shared)} shared vehicles</p>")
    _ = CSS
    path.write_text(_page("compare " + " vs ".join(labels), sections), encoding="utf-8")


def _rel(target: Path, start: Path) -> str:
    import os

    try:
        return os.path.relpath(Path(target).resolve(), Path(start).resolve())
    except ValueError:
        return str(Path(target).resolve())
