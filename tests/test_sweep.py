"""`pppauv-cosim sweep`: [sweep] schema and plan (fast, no cluster), and one small campaign on a
real two-worker LocalCluster: two good runs, a setup failure (infeasible drawn parameter), an
exception inside doStep, a run process killed by SIGSEGV and a hung doStep killed by the per-run
timeout; then the table, statuses, resume (nothing rerun) and extension (only the new run)."""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from pppauv_cosim.campaigns import engine, folders, spec
from pppauv_cosim.errors import ScenarioError

CHAOS = '''
import os, signal, time
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real


class FixtureChaos(Fmi2Slave):
    """mode 0 fine, 1 raises, 2 hangs inside doStep, 3 kills its process (SIGSEGV), at t >= at"""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.mode = 0
        self.at = 0.5
        self.y = 0.0
        self.register_variable(Integer("mode", causality=Fmi2Causality.parameter,
                                       variability=Fmi2Variability.fixed))
        self.register_variable(Real("at", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        if current_time >= self.at - 1e-12:
            if self.mode == 1:
                raise RuntimeError("chaos: failure on purpose")
            if self.mode == 2:
                while True:
                    time.sleep(1.0)
            if self.mode == 3:
                os.kill(os.getpid(), signal.SIGSEGV)
        self.y = current_time + step_size
        return True
'''

STOP = 2.0
TIMEOUT = 12.0     # per run; a normal run here takes 1-3 s


@pytest.fixture(scope="module")
def chaos_fmu(tmp_path_factory):
    d = tmp_path_factory.mktemp("chaos")
    (d / "fixture_chaos.py").write_text(CHAOS)
    r = subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", "fixture_chaos.py",
                        "-d", str(d)], cwd=d, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    return d / "FixtureChaos.fmu"


def scenario_text(chaos: Path, sweep_text: str, extra: str = "") -> str:
    return textwrap.dedent(f"""
        [simulation]
        stop = {STOP}
        step = 0.01
        output_interval = 0.1
        [fmus]
        chaos = "{chaos}"
        [formation]
        followers = 1
        [instances.chaos]
        fmu = "chaos"
        [outputs]
        signals = ["*.x", "*.y", "*_ctrl.*", "*_ref.*_d", "*_dist.*", "chaos.y"]
        [metrics]
        tol_position = 0.05
        tol_angle = 0.02
        """) + textwrap.dedent(extra) + textwrap.dedent(sweep_text)


CAMPAIGN = f"""
    [sweep]
    timeout = {TIMEOUT}
    [sweep.grid]
    "formation.R_f" = [4.0, 6.0]
    [[sweep.cases]]
    "formation.controller.rho_inf_x" = 1e-6
    [[sweep.cases]]
    "instances.chaos.parameters.mode" = 1
    [[sweep.cases]]
    "instances.chaos.parameters.mode" = 2
    [[sweep.cases]]
    "instances.chaos.parameters.mode" = 3
    """


def write(tmp_path, text, name="mc.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def pid_alive(pid: int) -> bool:
    try:
        import psutil

        p = psutil.Process(pid)
        return p.status() != psutil.STATUS_ZOMBIE
    except Exception:
        return False


# ----------------------------------------------------------------------------------------------
# the campaign (one real two-worker LocalCluster)


def test_campaign_on_two_workers_failures_timeout_resume(tmp_path, chaos_fmu):
    import pyarrow.parquet as pq

    path = write(tmp_path, scenario_text(chaos_fmu, CAMPAIGN))
    out = tmp_path / "camp"
    t0 = time.perf_counter()
    res = engine.run_campaign(path, out=out, workers=2, quiet=True)
    wall = time.perf_counter() - t0
    assert res.workers == 2 and res.ran == 6 and not res.interrupted
    rows = {r["index"]: r for r in res.rows}
    assert [rows[i]["status"] for i in range(6)] == ["ok", "ok", "failed", "failed", "timeout",
                                                      "failed"]
    assert [rows[i]["error_kind"] for i in range(6)] == [None, None, "setup", "run", "timeout",
                                                          "crash"]
    # the messages name what happened
    assert "rho_inf" in rows[2]["error"] and "infeasible" in rows[2]["error"]
    assert rows[2]["error"].startswith(f"{path} (sweep: formation.controller.rho_inf_x = 1e-06): "
                                       "formation.controller.rho_inf_x: infeasible")
    assert "chaos" in rows[3]["error"] and "t = 0.5" in rows[3]["error"]
    assert "killed" in rows[4]["error"] and f"{TIMEOUT:g} s" in rows[4]["error"]
    assert "SIGSEGV" in rows[5]["error"]
    assert TIMEOUT <= rows[4]["wall_time"] < TIMEOUT + 10
    # drawn values, metrics and initial states are in the table
    assert rows[0]["formation.R_f"] == 4.0 and rows[1]["formation.R_f"] == 6.0
    for i in (0, 1):
        r = rows[i]
        assert r["sim_time"] == pytest.approx(STOP)
        assert r["settling_time"] is not None and r["settled"] in (True, False)
        assert r["metrics.f1.x.max_abs_e"] > 0
        assert "init.f1.x0" in r and 55.0 <= r["init.f1.x0"] <= 65.0
    # every run folder has its record; the hung run's process is gone and its status says so
    run_dirs = {i: out / "runs" / rows[i]["run_id"] for i in rows}
    for i, d in run_dirs.items():
        rec = json.loads((d / spec.RECORD).read_text())
        assert rec["status"] == rows[i]["status"]
    hung = json.loads((run_dirs[4] / spec.RECORD).read_text())
    assert not pid_alive(hung["pid"])
    st = json.loads((run_dirs[4] / "status.json").read_text())
    assert st["status"] == "failed" and "timeout" in st["message"]
    assert (run_dirs[4] / "timeseries.partial.csv").exists()       # results up to the hang
    assert (run_dirs[0] / "timeseries.csv").exists() and (run_dirs[0] / "metrics.json").exists()
    # a run's metrics come from every macro step (the online metrics), not from the 0.1 s
    # samples, and the results row carries those numbers
    mrows = json.loads((run_dirs[0] / "metrics.json").read_text())["rows"]
    assert mrows and {m["source"] for m in mrows} == {"online (every macro step)"}
    fx = next(m for m in mrows if m["vehicle"] == "f1" and m["channel"] == "x")
    assert rows[0]["metrics.f1.x.max_abs_U"] == pytest.approx(fx["max_abs_U"])
    # every run used the campaign's frozen copies of the FMUs (never build/ directly)
    meta = json.loads((run_dirs[0] / "metadata.json").read_text())
    assert {Path(f["path"]).parent for f in meta["fmus"].values()} == {(out / "fmus").resolve()}
    assert len(list((out / "fmus").glob("*.fmu"))) == 5
    # aggregate files
    assert (out / "plan.csv").read_text().count("\n") == 7
    csv_lines = (out / "results.csv").read_text().splitlines()
    assert len(csv_lines) == 7 and csv_lines[0].startswith("index,run_id,origin,status")
    table = pq.read_table(out / "results.parquet")
    assert table.num_rows == 6
    assert table.column("status").to_pylist() == [rows[i]["status"] for i in range(6)]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status_counts"] == {"ok": 2, "failed": 3, "timeout": 1}
    assert summary["success_rate"] == pytest.approx(2 / 6)
    assert len(summary["failures"]) == 4
    assert "success rate 33.3 %" in (out / "summary.txt").read_text()
    for png in ("settling_time_hist.png", "metric_vs_parameters.png", "trajectories_xy.png"):
        assert (out / "plots" / png).stat().st_size > 1000
    report = (out / "report.html").read_text()      # the campaign's page: tables and plots
    for png in ("settling_time_hist.png", "metric_vs_parameters.png", "trajectories_xy.png"):
        assert f'src="plots/{png}"' in report
    assert "<h2>results.csv</h2>" in report
    assert wall < 60

    # resume: the same command runs nothing and leaves every record untouched
    stamps = {i: (d / spec.RECORD).stat().st_mtime_ns for i, d in run_dirs.items()}
    again = engine.run_campaign(path, out=out, workers=2, quiet=True, plots=False)
    assert again.ran == 0 and again.skipped == 6
    assert [r["status"] for r in again.rows] == [rows[i]["status"] for i in range(6)]
    assert {i: (d / spec.RECORD).stat().st_mtime_ns for i, d in run_dirs.items()} == stamps

    # a grid value more: only the new run is executed; the others keep their ids
    more = engine.run_campaign(path, ["sweep.grid.formation.R_f=[4.0, 6.0, 5.0]"], out=out,
                              workers=1, quiet=True, plots=False)
    assert more.ran == 1 and more.skipped == 6 and len(more.rows) == 7
    ids = {r["run_id"] for r in more.rows}
    assert {rows[i]["run_id"] for i in rows} <= ids
    new = [r for r in more.rows if r["run_id"] not in {rows[i]["run_id"] for i in rows}]
    assert new[0]["formation.R_f"] == 5.0 and new[0]["status"] == "ok"
    assert {i: (d / spec.RECORD).stat().st_mtime_ns for i, d in run_dirs.items()} == stamps

    # another base scenario into the same folder is refused, naming the difference
    with pytest.raises(ScenarioError, match=r"different base scenario.*simulation\.stop"):
        engine.run_campaign(path, ["simulation.stop=3.0"], out=out, quiet=True)


# ----------------------------------------------------------------------------------------------
# schema, plan, command line (no cluster)


def err_of(tmp_path, chaos_fmu, sweep_text, overrides=()):
    p = write(tmp_path, scenario_text(chaos_fmu, sweep_text), "bad.toml")
    with pytest.raises(ScenarioError) as ei:
        folders.load_campaign(p, list(overrides), out=tmp_path / "c")
    text = str(ei.value)
    assert "\n" not in text and text.startswith((str(p), "--set "))
    return text


@pytest.mark.parametrize("body, expect", [
    ("[sweep]\nrunz = 3\n", "sweep.runz: unknown key; did you mean 'runs'?"),
    ("[sweep]\nruns = 3\n[sweep.random]\n\"formation.R_f\" = { uniforn = [1, 2] }\n",
     "sweep.random.formation.R_f.uniforn: unknown distribution; did you mean 'uniform'?"),
    ("[sweep]\nruns = 3\n[sweep.random]\n\"formation.R_f\" = { uniform = [5, 1] }\n",
     "lower bound 5.0 > upper bound 1.0; swap them"),
    ("[sweep]\nruns = 3\n[sweep.random]\n\"formation.R_f\" = [1, 2]\n",
     "sweep.random.formation.R_f: expected a table { uniform = [lo, hi] }"),
    ("[sweep]\nruns = 3\n[sweep.grid]\n\"formation.R_f\" = [4.0, 5.0]\n",
     "sweep.runs: runs = 3 needs [sweep.random] or initial_states = true"),
    ("[sweep]\n[sweep.random]\n\"formation.R_f\" = { normal = [5, 1] }\n",
     "sweep: random draws need the number of runs; add runs = N"),
    ("[sweep]\n", "sweep: the [sweep] section defines no runs"),
    ("[sweep]\n[sweep.grid]\n\"formaton.R_f\" = [4.0]\n",
     "sweep.grid.formaton.R_f: 'formaton' is not a scenario section; did you mean 'formation'?"),
    ("[sweep]\n[sweep.grid]\n\"formation.R_f\" = 4.0\n",
     "sweep.grid.formation.R_f: expected a non-empty array of values"),
    ("[sweep]\n[sweep.grid]\n\"formation.controler.t_f\" = [4.0]\n",
     "(sweep: formation.controler.t_f = 4.0): formation.controler: unknown key; did you mean "
     "'controller'?"),
    ("[sweep]\n[sweep.grid]\n\"formation.followers\" = [1, \"two\"]\n",
     "(sweep: formation.followers = \"two\"): formation.followers: expected an integer"),
    ("[sweep]\ninitial_states = true\nruns = 2\n[sweep.grid]\n\"simulation.seed\" = [1, 2]\n",
     "initial_states = true already draws simulation.seed"),
    ("[sweep]\nmetric = \"setling_time\"\n[sweep.grid]\n\"formation.R_f\" = [4.0]\n",
     "sweep.metric: 'setling_time' is not a metric of the results table; did you mean "
     "'settling_time'?"),
])
def test_bad_sweep_sections_give_one_line(tmp_path, chaos_fmu, body, expect):
    assert expect in err_of(tmp_path, chaos_fmu, body)


def test_set_override_is_named_and_missing_section(tmp_path, chaos_fmu):
    text = err_of(tmp_path, chaos_fmu, "[sweep]\nruns = 2\ninitial_states = true\n",
                  ["sweep.timeout=-1"])
    assert "--set sweep.timeout=-1 (" in text and "): sweep.timeout: must be >= 0" in text
    p = write(tmp_path, scenario_text(chaos_fmu, ""), "nosweep.toml")
    with pytest.raises(ScenarioError, match="no \\[sweep\\] section"):
        folders.load_campaign(p)


def test_plan_is_stable_and_draws_are_per_key_streams(tmp_path, chaos_fmu):
    body = """
        [sweep]
        runs = 4
        seed = 7
        initial_states = true
        [sweep.random]
        "formation.controller.t_f" = { uniform = [40.0, 80.0] }
        "formation.current_speed" = { normal = [0.5, 0.1], clip = [0.4, 0.6] }
        "formation.controller.law" = { choice = ["pp_iftsmc", "ftsmc"] }
        [sweep.grid]
        "formation.R_f" = [4.0, 6.0]
        [[sweep.cases]]
        formation.R_f = 9.0
        """
    p = write(tmp_path, scenario_text(chaos_fmu, textwrap.dedent(body)))
    a = folders.load_campaign(p, out=tmp_path / "c")
    b = folders.load_campaign(p, out=tmp_path / "c")
    assert len(a.plan) == 2 * 4 + 1
    assert [r.run_id for r in a.plan] == [r.run_id for r in b.plan]
    assert len({r.run_id for r in a.plan}) == len(a.plan)
    # common random numbers: sample i is the same at both grid points
    assert [r.values["formation.controller.t_f"] for r in a.plan[:4]] == \
        [r.values["formation.controller.t_f"] for r in a.plan[4:8]]
    assert a.plan[-1].values == {"formation.R_f": 9.0} and a.plan[-1].origin == "case[0]"
    for r in a.plan[:8]:
        assert 40.0 <= r.values["formation.controller.t_f"] <= 80.0
        assert 0.4 <= r.values["formation.current_speed"] <= 0.6
        assert r.values["formation.controller.law"] in ("pp_iftsmc", "ftsmc")
        assert isinstance(r.values["simulation.seed"], int)
    # more runs keep the earlier draws; dropping a key leaves the other keys' draws alone
    c = folders.load_campaign(p, ["sweep.runs=6"], out=tmp_path / "c")
    assert [r.run_id for r in c.plan[:4]] == [r.run_id for r in a.plan[:4]]
    body2 = body.replace('"formation.controller.law" = { choice = ["pp_iftsmc", "ftsmc"] }\n', "")
    d = folders.load_campaign(write(tmp_path, scenario_text(chaos_fmu, textwrap.dedent(body2)), "d.toml"),
                            out=tmp_path / "d")
    assert [r.values["formation.controller.t_f"] for r in d.plan[:8]] == \
        [r.values["formation.controller.t_f"] for r in a.plan[:8]]
    # the overrides are TOML literals the loader reads back exactly
    ov = a.plan[0].overrides()
    assert any(o.startswith("formation.controller.law=\"") for o in ov)
    from pppauv_cosim.setup.scenario import parse_override

    for o, (k, v) in zip(ov, a.plan[0].values.items()):
        assert parse_override(o) == (k.split("."), v)


def test_cli_plan_and_exit_status(tmp_path, chaos_fmu):
    from pppauv_cosim.cli import main

    p = write(tmp_path, scenario_text(chaos_fmu, "[sweep]\nruns = 3\ninitial_states = true\n"))
    assert main(["sweep", str(p), "--plan", "--out", str(tmp_path / "c"), "-q"]) == 0
    plan = (tmp_path / "c" / "plan.csv").read_text().splitlines()
    assert len(plan) == 4 and plan[0] == "index,run_id,origin,simulation.seed"
    bad = write(tmp_path, scenario_text(chaos_fmu, "[sweep]\nrunz = 3\n"), "bad.toml")
    r = subprocess.run([sys.executable, "-m", "pppauv_cosim.cli", "sweep", str(bad)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "did you mean 'runs'?" in r.stderr
    assert "Traceback" not in r.stderr
    assert main(["sweep", str(p), "--workers", "0"]) == 2
    assert main(["sweep", str(p), "--aggregate-only", "--out", str(tmp_path / "none")]) == 2


def test_fmus_are_frozen_per_campaign_and_kept_on_resume(tmp_path, chaos_fmu):
    p = write(tmp_path, scenario_text(chaos_fmu, "[sweep]\nruns = 2\ninitial_states = true\n"))
    out = tmp_path / "c"
    c = folders.load_campaign(p, out=out)
    folders._prepare_folder(c)
    msgs = []
    folders._freeze_fmus(c, msgs.append)
    folders._write_manifest(c)
    assert not msgs
    frozen = sorted(f.name for f in (out / "fmus").glob("*.fmu"))
    assert len(frozen) == 5 and any(f.startswith("chaos-") for f in frozen)
    task = folders._task(c, c.plan[0])
    assert all(str(out.resolve() / "fmus") in v for v in task["data"]["fmus"].values())
    assert c.base["fmus"]["chaos"] == str(chaos_fmu)          # the plan keeps what was written
    # the FMU changes (a rebuild): a resumed campaign keeps its copy and says so
    d = folders.load_campaign(p, out=out)
    key = ("chaos", str(chaos_fmu))
    d.fmu_sources[key] = (d.fmu_sources[key][0], "0" * 64)
    folders._freeze_fmus(d, msgs.append)
    assert len(msgs) == 1 and "fmus.chaos" in msgs[0] and "keeps its copy" in msgs[0]
    assert sorted(f.name for f in (out / "fmus").glob("*.fmu")) == frozen
    assert d.fmu_map == c.fmu_map


def test_campaign_plot_axes_carry_units():
    from pppauv_cosim.campaigns.plots import _label, metric_unit, param_unit
    assert _label("settling_time", metric_unit("settling_time")) == "settling_time [s]"
    assert metric_unit("max_abs_e_pos_after") == "m" and metric_unit("max_abs_e_ang") == "rad"
    assert metric_unit("violations") == "count"
    assert param_unit("init.f1.x0") == "m" and param_unit("formation.beta_f") == "rad"
    assert param_unit("instances.leader.inputs.current_speed") == "m/s"
    assert _label("plant_scale.mass", param_unit("plant_scale.mass")) == "plant_scale.mass"


def test_forked_run_wait_times_out_then_returns_the_exit_status():
    """_ForkedRun.wait: the per-run timeout expires while the run process lives (it blocks on a
    pipe), then the exit status once it ends (woken by its pidfd, or by polling without)."""
    import os

    from pppauv_cosim.campaigns.worker import _ForkedRun

    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:     # pragma: no cover - the stand-in run process
        os.close(w)
        os.read(r, 1)
        os._exit(3)
    os.close(r)
    proc = object.__new__(_ForkedRun)
    proc.pid, proc.returncode = pid, None
    try:
        with pytest.raises(subprocess.TimeoutExpired):
            proc.wait(timeout=0.05)
        assert proc.returncode is None
        os.write(w, b"x")
        assert proc.wait(timeout=60) == 3 and proc.returncode == 3
    finally:
        os.close(w)
        if proc.returncode is None:
            proc.kill()
            os.waitpid(pid, 0)


def test_warm_setup_extracts_the_fmus_for_the_forked_runs(tmp_path):
    """The Dask worker sets the campaign's scenario up once and extracts its FMUs: a forked
    run process finds every FMU of its system in the extraction cache (no extraction per run)."""
    import os

    from pppauv_cosim.campaigns import worker
    from pppauv_cosim.execution import run as R, slots
    from pppauv_cosim.setup.scenario import load_scenario

    root = Path(__file__).resolve().parents[1]
    import tomllib

    data = tomllib.loads((root / "scenarios" / "formation_native.toml").read_text())
    req = tmp_path / "req.json"
    req.write_text(json.dumps({"data": data, "overrides": ["simulation.stop=0.1"]}))
    worker._warm_setup(req)
    system = R.setup(load_scenario(data, ["simulation.stop=0.1"]), log=lambda m="": None)
    assert system.fmus
    for f in system.fmus.values():
        d = slots._EXTRACTED.get(f.sha256)
        assert d is not None and os.path.isfile(os.path.join(d, "modelDescription.xml"))
