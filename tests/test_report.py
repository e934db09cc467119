"""What a run leaves for a reader: report.html (also in headless Chromium), the figures by
scenario kind with units on every axis, the full-rate extremes, --no-plots, and the `plot` and
`compare` commands on finished runs. Short all-native formation runs."""
from __future__ import annotations

import csv
import html.parser
import json
import math
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from pppauv_cosim import run_scenario
from pppauv_cosim.cli import main
from pppauv_cosim.results import envelope as E
from pppauv_cosim.results import plots as P

ROOT = Path(__file__).resolve().parents[1]
NATIVE = ROOT / "scenarios" / "formation_native.toml"
CHROMIUM = shutil.which("chromium") or ("/usr/bin/chromium" if Path("/usr/bin/chromium").exists()
                                        else None)


@pytest.fixture(scope="module")
def run(tmp_path_factory, fmus):
    out = tmp_path_factory.mktemp("rep") / "run"
    res = run_scenario(NATIVE, out_dir=out, overrides=["simulation.stop=12"])
    assert res.status == "ok", res.message
    return res


class _Imgs(html.parser.HTMLParser):
    def __init__(self):
        super().__init__()
        self.imgs, self.links, self.scripts = [], [], 0

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "img":
            self.imgs.append(a.get("src"))
        elif tag == "a":
            self.links.append(a.get("href"))
        elif tag in ("script", "link", "iframe"):
            self.scripts += 1


def test_report_html_holds_status_metrics_figures_and_files(run):
    d = run.run_dir
    text = (d / "report.html").read_text(encoding="utf-8")
    p = _Imgs()
    p.feed(text)
    pngs = sorted(x.name for x in d.glob("*.png"))
    assert pngs and sorted(p.imgs) == pngs                  # every figure, relative links
    assert all(not re.match(r"^[a-z]+:", s) for s in p.imgs + p.links)   # nothing external
    assert p.scripts == 0
    for f in ("timeseries.csv", "metrics.csv", "status.json", "metadata.json"):
        assert f in p.links
    assert ">ok</span>" in text and "t_settle" in text and "max|e| after" in text
    rows = json.loads((d / "metrics.json").read_text())["rows"]
    assert len(rows) == 3 * 5
    # units next to the numbers: metres, rad, seconds, m/s², N·m
    for unit in (" m<", " rad<", " s<", " m/s²<", " N·m<"):
        assert unit in text, unit


@pytest.mark.skipif(CHROMIUM is None, reason="no chromium on PATH (apt-get install chromium)")
def test_report_opens_in_headless_chromium(run, tmp_path):
    d = run.run_dir
    # a copy beside the report (same relative links) with a check that lists broken images
    # and script errors in the DOM; the report itself has no script
    check = ('<script>window.onerror=function(m){document.title="JSERROR "+m};'
             'window.addEventListener("load",function(){var im=document.images,bad=[];'
             'for(var i=0;i<im.length;i++){if(!(im[i].complete&&im[i].naturalWidth>0))'
             'bad.push(im[i].getAttribute("src"))}var p=document.createElement("pre");'
             'p.id="imgcheck";p.textContent="IMAGES "+im.length+" BROKEN "+bad.length+" "+'
             'bad.join(" ");document.body.appendChild(p)});</script>')
    page = d / "report_check.html"
    page.write_text((d / "report.html").read_text(encoding="utf-8").replace(
        "</body>", check + "</body>"), encoding="utf-8")
    base = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--enable-logging=stderr",
            "--v=0", "--virtual-time-budget=10000", f"--user-data-dir={tmp_path / 'profile'}"]
    try:
        dom = subprocess.run(base + ["--dump-dom", page.as_uri()], capture_output=True,
                             text=True, timeout=120)
        shot = tmp_path / "report.png"
        subprocess.run(base + [f"--screenshot={shot}", "--window-size=1400,2400",
                               (d / "report.html").as_uri()], capture_output=True, text=True,
                       timeout=120)
    finally:
        page.unlink()
    m = re.search(r"IMAGES (\d+) BROKEN (\d+)([^<]*)", dom.stdout)
    assert m, dom.stderr[-2000:]
    n_png = len(list(d.glob("*.png")))
    assert int(m.group(1)) == n_png and int(m.group(2)) == 0, m.group(0)
    title = re.search(r"<title>([^<]*)</title>", dom.stdout)
    assert title and not title.group(1).startswith("JSERROR"), title
    console = [ln for ln in dom.stderr.splitlines() if ":CONSOLE" in ln]
    assert console == [], console
    assert shot.is_file() and shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert shot.stat().st_size > 20_000             # a page, not a blank


def test_formation_figures_and_units_on_every_axis(run, monkeypatch):
    figs = {}
    monkeypatch.setattr(P, "_save", lambda fig, path, dpi: figs.update({path.name: _axes_of(fig)})
                        or path)
    P.make_plots(run.run_dir, run.series, run.system, {"workers": 1})
    assert {"formation_errors.png", "formation_frame.png", "formation_distances.png",
            "formation_top.png", "trajectory_3d.png", "errors_f1.png", "control_f2.png"} \
        <= set(figs)
    for name, axes in figs.items():
        for ylabel, xlabel, zlabel, has_data, bottom in axes:
            if not has_data:
                continue
            assert re.search(r"\[[^\]]+\]", ylabel), (name, ylabel)
            if bottom:
                assert re.search(r"\[[^\]]+\]", xlabel), (name, xlabel)
            if zlabel is not None:
                assert "[m]" in zlabel


def _axes_of(fig):
    out = []
    for ax in fig.axes:
        has = bool(ax.lines or ax.collections)
        ss = ax.get_subplotspec()
        bottom = ss is None or ss.is_last_row()
        z = ax.get_zlabel() if hasattr(ax, "get_zlabel") else None
        out.append((ax.get_ylabel(), ax.get_xlabel(), z, has, bottom))
    return out


def test_plotted_extremes_are_the_metrics(run):
    """The full-rate band of U reaches the online metric max|U| exactly; the recorded samples
    alone may not."""
    env = E.load(run.run_dir)
    assert env is not None
    rows = json.loads((run.run_dir / "metrics.json").read_text())["rows"]
    for r in rows:
        got = env.extreme(r["vehicle"], r["channel"], "U")
        assert got == pytest.approx(r["max_abs_U"], rel=1e-12, abs=1e-15), r
        e = env.extreme(r["vehicle"], r["channel"], "e")
        assert e == pytest.approx(r["max_abs_e"], rel=1e-12, abs=1e-15), r


def test_no_plots_keeps_metrics_and_report(tmp_path, fmus):
    out = tmp_path / "np"
    assert main([str(NATIVE), "-q", "--stop", "3", "--out", str(out), "--no-plots"]) == 0
    assert (out / "metrics.csv").stat().st_size > 0 and (out / "report.html").is_file()
    assert not list(out.glob("*.png"))
    assert "no figures" in (out / "report.html").read_text()
    assert (out / "envelope.npz").is_file()           # `plot` draws the bands later
    assert main(["plot", str(out), "control_leader", "-q"]) == 0
    assert (out / "control_leader.png").stat().st_size > 2000


def test_comparison_kind_gets_comparison_figures_only():
    from test_metrics import make_fake

    series, system = make_fake()
    names = [j[0] for j in P.plan(system)]
    assert P.scenario_kind(system) == "comparison"
    assert "comparison.png" in names and not any(n.startswith("formation") for n in names)


def test_plot_redraws_and_compare_writes_side_by_side(run, tmp_path, fmus, capsys):
    d = run.run_dir
    target = d / "errors_leader.png"
    target.unlink()
    assert main(["plot", str(d), "errors_leader", "-q"]) == 0
    assert target.stat().st_size > 2000
    assert main(["plot", str(d), "nonsense_fig", "-q"]) == 2
    assert "no figure 'nonsense_fig'" in capsys.readouterr().err
    other = tmp_path / "b"
    res = run_scenario(NATIVE, out_dir=other,
                       overrides=["simulation.stop=12", "formation.controller.gamma_o=2.0"])
    assert res.status == "ok"
    out = tmp_path / "cmp"
    assert main(["compare", str(d), str(other), "--out", str(out), "-q"]) == 0
    for v in ("leader", "f1", "f2"):
        assert (out / f"compare_{v}.png").stat().st_size > 2000
    with open(out / "compare.csv", newline="") as f:
        rows = list(csv.reader(f))
    head = rows[0]
    assert head[:4] == ["vehicle", "channel", "metric", "unit"] and len(head) == 7
    assert len(rows) > 3 * 5 * 5
    changed = 0
    for r in rows[1:]:
        if r[6]:
            assert float(r[6]) == pytest.approx(float(r[5]) - float(r[4]), abs=1e-15)
            changed += float(r[6]) != 0.0
    assert changed > 0                      # the observer gain changed something
    assert "compare_f1.png" in (out / "compare.html").read_text()
    assert main(["compare", str(d), "-q"]) == 2


def test_plot_refuses_a_folder_without_a_run(tmp_path, capsys):
    assert main(["plot", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "metadata.json" in err and "Traceback" not in err


def test_band_decimation_keeps_the_extremes():
    t = np.arange(20_000) * 0.1
    lo = -np.ones_like(t)
    hi = np.ones_like(t)
    lo[12_345], hi[7_777] = -9.0, 5.0
    tt, ll, hh = P._band_decimate(t, lo, hi, 1000)
    assert tt.size <= 1001 and ll.min() == -9.0 and hh.max() == 5.0 and math.isfinite(tt[-1])


def test_post_processing_reports_every_phase(tmp_path, fmus, capsys):
    out = tmp_path / "pr"
    assert main([str(NATIVE), "--stop", "3", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("progress: post-processing:")]
    text = "\n".join(lines)
    n = len(list(out.glob("*.png")))
    assert "post-processing: metrics" in text and "post-processing: report.html" in text
    assert sum(" figure " in ln for ln in lines) == n and f"figure {n}/{n}:" in text
    assert lines[-1].startswith("progress: post-processing: done")
    assert "warning: progress" not in err
    assert main([str(NATIVE), "--stop", "3", "--out", str(out), "--overwrite", "-q"]) == 0
    assert "progress:" not in capsys.readouterr().err
