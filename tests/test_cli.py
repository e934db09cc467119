"""CLI and results folder: run/check/build/lazy subcommands, run folders (never overwritten),
metadata and status files, CSV/Parquet, determinism, metrics/plots hooks, a short formation run."""
import importlib.machinery
import json
import os
import subprocess
import sys
import types

import numpy as np
import pytest

from cosim_util import ROOT_DIR, fixture_fmus, loop_toml, write  # noqa: F401
from pppauv_cosim import cli
from pppauv_cosim.cli import main
from pppauv_cosim.results.recording import TimeseriesRecorder, make_run_dir, read_timeseries
from pppauv_cosim.errors import ScenarioError


@pytest.fixture
def loop(tmp_path, fixture_fmus):
    return write(tmp_path, loop_toml(fixture_fmus, tmp_path / "runs"), name="loop.toml")


def run_dirs(tmp_path):
    return sorted((tmp_path / "runs").iterdir())


def test_run_summary_folder_and_files(tmp_path, loop, capsys):
    assert main([str(loop), "--no-postprocess"]) == 0
    out, err = capsys.readouterr()
    (d,) = run_dirs(tmp_path)
    assert d.name.startswith("loop-") and len(d.name) == len("loop-20260101-120000")
    assert f"run folder: {d}" in out and "status: ok" in out
    assert "simulated s per wall s" in out
    # (hidden: the run's lock file, .pppauv-run.lock)
    assert sorted(p.name for p in d.iterdir() if not p.name.startswith(".")) == [
        "metadata.json", "status.json", "timeseries.csv"]
    header = (d / "timeseries.csv").read_text().splitlines()[0]
    assert header == "time,ctrl.y,ctrl.steps,plant.x"
    meta = json.loads((d / "metadata.json").read_text())
    assert meta["seed"] == 1 and meta["algorithm"] == "gauss-seidel"
    assert len(meta["fmus"]["gain"]["sha256"]) == 64
    assert meta["packages"]["fmpy"] and meta["packages"]["numpy"]
    assert meta["resolved_scenario"]["instances"]["ctrl"]["parameters"] == {"k": -2.0}
    assert meta["scenario_sha256"] and meta["wall_time"] > 0 and meta["python"]
    st = json.loads((d / "status.json").read_text())
    assert st["status"] == "ok" and st["steps_done"] == st["steps_total"] == 10 and st["rows"] == 11


def test_run_subcommand_quiet_stop_and_set(tmp_path, loop, capsys):
    assert main(["run", str(loop), "--quiet", "--stop", "0.5",
                 "--set", "instances.ctrl.parameters.k=-1.0"]) == 0
    out, err = capsys.readouterr()
    assert out == ""
    (d,) = run_dirs(tmp_path)
    s = read_timeseries(d)
    assert s["time"][-1] == 0.5 and s["ctrl.y"][0] == -1.0
    meta = json.loads((d / "metadata.json").read_text())
    assert meta["overrides"] == ["instances.ctrl.parameters.k=-1.0", "simulation.stop=0.5"]


def test_run_folders_are_never_overwritten(tmp_path, loop, capsys):
    for _ in range(3):
        assert main([str(loop), "-q"]) == 0
    dirs = run_dirs(tmp_path)
    assert len(dirs) == 3 and len({d.name for d in dirs}) == 3
    # same scenario and seed: byte-identical time series
    data = {(d / "timeseries.csv").read_bytes() for d in dirs}
    assert len(data) == 1


def test_out_refuses_existing_folder_unless_overwrite(tmp_path, loop, capsys):
    out = tmp_path / "mine"
    assert main([str(loop), "-q", "--out", str(out)]) == 0
    first = (out / "metadata.json").read_text()
    assert main([str(loop), "-q", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "error: --out: " in err and "exists and is not empty" in err and "--overwrite" in err
    assert (out / "metadata.json").read_text() == first
    assert main([str(loop), "-q", "--out", str(out), "--overwrite"]) == 0
    assert (out / "metadata.json").read_text() != first
    other = tmp_path / "notarun"
    other.mkdir()
    (other / "precious.txt").write_text("keep me")
    assert main([str(loop), "-q", "--out", str(other), "--overwrite"]) == 2
    assert "is not a pppauv-cosim run folder" in capsys.readouterr().err
    assert (other / "precious.txt").read_text() == "keep me"
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main([str(loop), "-q", "--out", str(empty)]) == 0


def test_make_run_dir_suffixes(tmp_path):
    a = make_run_dir(tmp_path, "s")
    b = make_run_dir(tmp_path, "s")
    c = make_run_dir(tmp_path, "s")
    assert len({a, b, c}) == 3 and all(x.is_dir() and x.name.startswith("s-") for x in (a, b, c))
    with pytest.raises(ScenarioError):
        (tmp_path / "f").write_text("x")
        make_run_dir(tmp_path, "s", out=tmp_path / "f")


def test_check_command(tmp_path, loop, capsys):
    assert main(["check", str(loop)]) == 0
    out, err = capsys.readouterr()
    assert "ok -- 2 instances, 2 connections, 3 recorded signals" in out
    assert "order: ctrl -> plant" in out
    assert not (tmp_path / "runs").exists()


def test_failed_run_exit_1(tmp_path, fixture_fmus, capsys):
    text = loop_toml(fixture_fmus, tmp_path / "runs").replace(
        'integ = "', f'bad = "{fixture_fmus["FixtureRaises"]}"\ninteg = "') + \
        '[instances.r]\nfmu = "bad"\nparameters = { fail_time = 0.3 }\n'
    p = write(tmp_path, text)
    assert main([str(p)]) == 1
    out, err = capsys.readouterr()
    assert "run failed: r (FixtureRaises): fmi2DoStep returned status" in err
    assert "status: failed" in out
    assert "Traceback" not in err


def test_parquet_output(tmp_path, loop):
    pq = pytest.importorskip("pyarrow.parquet")
    assert main([str(loop), "-q", "--set", "outputs.format=parquet"]) == 0
    (d,) = run_dirs(tmp_path)
    t = pq.read_table(d / "timeseries.parquet")
    assert t.column_names == ["time", "ctrl.y", "ctrl.steps", "plant.x"]
    csv = read_timeseries(d)
    assert t.column("plant.x").to_pylist() == list(csv["plant.x"])
    assert str(t.schema.field("ctrl.steps").type) == "int64"


def test_signal_selection_and_missing_signals_warn(tmp_path, loop, capsys):
    assert main([str(loop), "-q", "--set", "outputs.signals=['plant.*', 'ctrl.u', 'ctrl.nope']"]) == 0
    err = capsys.readouterr().err
    assert "outputs.signals[2]: requested signal 'ctrl.nope' does not exist" in err
    (d,) = run_dirs(tmp_path)
    assert (d / "timeseries.csv").read_text().splitlines()[0] == "time,plant.x,ctrl.u"


def test_metrics_and_plots_hooks(tmp_path, loop, monkeypatch):
    calls = []

    def fake(name, fn):
        m = types.ModuleType(name)
        m.__spec__ = importlib.machinery.ModuleSpec(name, None)
        setattr(m, fn, lambda run_dir, series, system: calls.append((name, run_dir, series, system)))
        monkeypatch.setitem(sys.modules, name, m)

    fake("pppauv_cosim.results.metrics", "compute_and_write")
    fake("pppauv_cosim.results.plots", "make_plots")
    assert main([str(loop), "-q", "--in-process"]) == 0
    assert [c[0] for c in calls] == ["pppauv_cosim.results.metrics", "pppauv_cosim.results.plots"]
    _, run_dir, series, system = calls[0]
    assert set(series) == {"time", "ctrl.y", "ctrl.steps", "plant.x"}
    assert isinstance(series["time"], np.ndarray) and system.vehicles == []
    # a failing hook is reported, the run stays ok
    m = sys.modules["pppauv_cosim.results.plots"]
    m.make_plots = lambda *a: 1 / 0
    assert main([str(loop), "-q"]) == 0            # in the worker process
    st = json.loads((sorted(run_dirs(tmp_path))[-1] / "status.json").read_text())
    assert st["status"] == "ok" and "ZeroDivisionError" in st["postprocess_errors"][0]
    calls.clear()
    assert main([str(loop), "-q", "--no-postprocess", "--in-process"]) == 0
    assert calls == []
    # the worker runs the hooks too (they see the worker's in-memory series)
    m.make_plots = lambda run_dir, series, system: (run_dir / "hook.txt").write_text(
        f"{len(series['time'])} {os.getpid()}")
    assert main([str(loop), "-q"]) == 0
    rows, pid = (sorted(run_dirs(tmp_path))[-1] / "hook.txt").read_text().split()
    assert rows == "11" and int(pid) != os.getpid()


def test_lazy_subcommands(capsys, monkeypatch):
    for name in ("sweep", "export-ssp", "crosscheck"):
        mod = cli.LAZY[name]
        if mod in sys.modules or importlib.util.find_spec(mod) is not None:
            continue
        assert main([name, "x"]) == 2
        assert "is not available yet" in capsys.readouterr().err
    m = types.ModuleType("pppauv_cosim.campaigns.cli")
    m.main = lambda args: 7 if args == ["a", "--b"] else 0
    monkeypatch.setitem(sys.modules, "pppauv_cosim.campaigns.cli", m)
    assert main(["sweep", "a", "--b"]) == 7


def test_build_command(capsys, monkeypatch):
    import pppauv_cosim.fmus.build as b

    seen = {}

    def ensure(names=None, force=False, log=print, out=None):
        seen.update(names=names, force=force)
        return {"AuvPlant": "/x/AuvPlant.fmu"}

    monkeypatch.setattr(b, "ensure_built", ensure)
    assert main(["build", "--force"]) == 0
    assert seen == {"names": list(b.BUILTIN_FMUS) + list(b.NATIVE_FMUS), "force": True}
    assert "AuvPlant: /x/AuvPlant.fmu" in capsys.readouterr().out


def test_usage_errors_exit_2(capsys):
    assert main([]) == 2
    assert main(["run"]) == 2
    assert main(["x.toml", "--bogus"]) == 2
    assert main(["nonexistent.toml"]) == 2
    assert "error: nonexistent.toml: scenario file not found" in capsys.readouterr().err


def test_recorder_memory_is_bounded(tmp_path):
    rec = TimeseriesRecorder(tmp_path, ["a", "b"], expected_rows=10_000, memory_limit=8 * 3 * 300)
    for i in range(1000):
        rec.write(i * 0.1, (float(i), i))
    rec.close()
    s = rec.series()
    assert len(s["time"]) <= 300 and rec.memory_stride >= 4
    assert np.all(np.diff(s["a"]) == rec.memory_stride)      # evenly thinned
    assert len(read_timeseries(tmp_path)["a"]) == 1000       # the CSV keeps every row


def test_console_entry_point_module(tmp_path, loop):
    r = subprocess.run([sys.executable, "-m", "pppauv_cosim.cli", str(loop), "--quiet"],
                       cwd=ROOT_DIR, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout == "", r.stderr


def test_short_formation_run_with_the_builtin_fmus(tmp_path, fmus, capsys):
    p = write(tmp_path, f"""
        [simulation]
        stop = 2.0
        [formation]
        followers = 2
        [outputs]
        directory = "{tmp_path / 'runs'}"
        signals = ["*.x", "*_ctrl.e_*", "*_ctrl.violations", "leader_ctrl.tau_*"]
    """)
    assert main([str(p), "-q", "--no-postprocess"]) == 0
    (d,) = run_dirs(tmp_path)
    s = read_timeseries(d)
    assert len(s["time"]) == 21
    for v in ("leader", "f1", "f2"):
        assert np.all(np.isfinite(s[f"{v}_ctrl.e_x"]))
    meta = json.loads((d / "metadata.json").read_text())
    assert [v["name"] for v in meta["vehicles"]] == ["leader", "f1", "f2"]
    assert set(meta["fmus"]) == {"plant", "controller", "reference", "disturbance"}


def test_progress_bar_observer(tmp_path, loop, capsys):
    from pppauv_cosim.execution.run import run_scenario

    r = run_scenario(loop, quiet=False, progress=True, postprocess=False)
    assert r.ok
    assert "step" in capsys.readouterr().err      # tqdm wrote to stderr
