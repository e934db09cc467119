"""Master algorithms on the fixture FMUs: Gauss-Seidel vs Jacobi, initialization, multi-rate,
gain/offset, explicit order, failures (exception, NaN, timeout) and Ctrl-C."""
import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from cosim_util import ROOT_DIR, fixture_fmus, loop_toml, write  # noqa: F401
from pppauv_cosim.execution.run import run_scenario
from pppauv_cosim.results.recording import read_timeseries

H, K, X0, N = 0.1, -2.0, 1.0, 10


def gs_reference():
    x = [X0]
    for _ in range(N):
        x.append(x[-1] + H * (K * x[-1]))
    return x


def jacobi_reference():
    x, prev = [X0], X0          # initialization propagated u = x0 into the controller
    for _ in range(N):
        y = K * prev            # the controller output read at t (its input from t - h)
        prev = x[-1]
        x.append(x[-1] + H * y)
    return x


def run(tmp_path, text, overrides=None, **kw):
    p = write(tmp_path, text)
    return run_scenario(p, overrides, **kw)


def test_gauss_seidel_and_jacobi_differ_exactly_by_the_one_step_delay(tmp_path, fixture_fmus):
    text = loop_toml(fixture_fmus, tmp_path / "runs")
    gs = run(tmp_path, text)
    ja = run(tmp_path, text, ["simulation.algorithm=jacobi"])
    assert gs.status == ja.status == "ok"
    assert list(gs.series["plant.x"]) == gs_reference()
    assert list(ja.series["plant.x"]) == jacobi_reference()
    assert gs.series["plant.x"][1] != ja.series["plant.x"][2]
    # initialization propagated x0 into the controller before the first step
    assert gs.series["ctrl.y"][0] == ja.series["ctrl.y"][0] == K * X0
    assert list(gs.series["time"]) == [m * H for m in range(N + 1)]
    assert gs.system.order == ["ctrl", "plant"]
    # files hold the same numbers as the in-memory copy, at full precision
    disk = read_timeseries(gs.run_dir)
    assert list(disk["plant.x"]) == gs_reference()


def chain_toml(fx, runs, extra=""):
    return textwrap.dedent(f"""
        [simulation]
        stop = 1.0
        step = 0.1
        [fmus]
        clock = "{fx['FixtureClock']}"
        [instances.src]
        fmu = "clock"
        [instances.dst]
        fmu = "clock"
        [[connections]]
        from = "src.u"
        to = "dst.w"
        [[connections]]
        from = "src.calls"
        to = "dst.n_in"
        [outputs]
        directory = "{runs}"
        signals = ["dst.u_seen", "dst.n_seen", "src.*"]
        """) + textwrap.dedent(extra)


def test_open_chain_jacobi_input_is_the_gauss_seidel_input_one_step_late(tmp_path, fixture_fmus):
    text = chain_toml(fixture_fmus, tmp_path / "runs")
    gs = run(tmp_path, text)
    ja = run(tmp_path, text, ["simulation.algorithm=jacobi"])
    t = [round(m * H, 12) for m in range(N + 1)]
    # src.u is its end-of-step time; dst samples it when it steps
    assert [round(v, 12) for v in gs.series["dst.u_seen"][1:]] == t[1:]
    assert [round(v, 12) for v in ja.series["dst.u_seen"][1:]] == t[:-1]
    assert list(gs.series["dst.n_seen"]) == list(range(N + 1))              # Integer link
    assert list(ja.series["dst.n_seen"]) == [0] + list(range(N))
    assert gs.series["src.calls"][-1] == N
    names = gs.system.signal_names
    assert names[:2] == ["dst.u_seen", "dst.n_seen"]     # pattern order, then variable order
    assert sorted(names[2:]) == ["src.calls", "src.h", "src.n_seen", "src.t_end", "src.u",
                                 "src.u_seen"]
    # an explicit order overrides the dependency order: dst first = Jacobi-like here
    rev = run(tmp_path, text, ["simulation.order=['dst', 'src']"])
    assert rev.system.order == ["dst", "src"]
    assert list(rev.series["dst.u_seen"]) == list(ja.series["dst.u_seen"])


def test_outputs_without_feedthrough_are_read_at_the_start_of_the_step(tmp_path, fixture_fmus):
    """docs/ARCHITECTURE.md: a source declared with dependencies="" (plant state, function of
    time) is seen at t by Gauss-Seidel too, whatever the order: GS == Jacobi on such a link."""
    fx = dict(fixture_fmus, FixtureClock=fixture_fmus["FixtureClockNoFT"])
    text = chain_toml(fx, tmp_path / "runs").replace(
        'clock = "', f'clock2 = "{fixture_fmus["FixtureClock"]}"\nclock = "').replace(
        '[instances.dst]\nfmu = "clock"', '[instances.dst]\nfmu = "clock2"')
    gs = run(tmp_path, text)
    ja = run(tmp_path, text, ["simulation.algorithm=jacobi"])
    assert gs.system.order == ["src", "dst"]
    assert all(c.snapshot and c.feedthrough is False for c in gs.system.connections)
    t = [round(m * H, 12) for m in range(N + 1)]
    assert [round(v, 12) for v in gs.series["dst.u_seen"][1:]] == t[:-1]
    assert list(gs.series["dst.u_seen"]) == list(ja.series["dst.u_seen"])
    assert list(gs.series["dst.n_seen"]) == list(ja.series["dst.n_seen"])


def test_multi_rate(tmp_path, fixture_fmus):
    text = chain_toml(fixture_fmus, tmp_path / "runs", "").replace(
        '[instances.dst]\nfmu = "clock"', '[instances.dst]\nfmu = "clock"\nrate = 3')
    for algo in ("gauss-seidel", "jacobi"):
        r = run(tmp_path, text, [f"simulation.algorithm={algo}",
                                 "outputs.signals=['dst.calls', 'dst.h', 'dst.t_end', 'src.calls']"])
        assert r.status == "ok"
        s = r.series
        assert list(s["dst.calls"]) == [0, 1, 1, 1, 2, 2, 2, 3, 3, 3, 4]
        assert list(s["src.calls"]) == list(range(11))
        # steps of 3h, the last one shortened to end at stop
        assert [round(v, 12) for v in s["dst.h"]] == [0, .3, .3, .3, .3, .3, .3, .3, .3, .3, .1]
        assert round(s["dst.t_end"][-1], 12) == 1.0


def test_gain_and_offset(tmp_path, fixture_fmus):
    text = chain_toml(fixture_fmus, tmp_path / "runs").replace(
        'to = "dst.w"', 'to = "dst.w"\ngain = 2.0\noffset = 1.0')
    r = run(tmp_path, text)
    assert [round(v, 12) for v in r.series["dst.u_seen"][1:]] == [
        round(2.0 * m * H + 1.0, 12) for m in range(1, N + 1)]


def failing_toml(fx, runs, model, params, connect=True):
    conn = '[[connections]]\nfrom = "bad.y"\nto = "plant.u"\n' if connect else ""
    return textwrap.dedent(f"""
        [simulation]
        stop = 1.0
        step = 0.1
        [fmus]
        bad = "{fx[model]}"
        integ = "{fx['FixtureIntegrator']}"
        [instances.plant]
        fmu = "integ"
        [instances.bad]
        fmu = "bad"
        parameters = {params}
        [outputs]
        directory = "{runs}"
        """) + conn


def status_of(run_dir):
    return json.loads((run_dir / "status.json").read_text())


def test_exception_in_do_step_stops_cleanly_and_keeps_results(tmp_path, fixture_fmus):
    # in a worker process: a Python exception inside a pythonfmu model can corrupt the
    # interpreter it runs in (later FMU loads/frees may segfault), so never in the test process
    r = run(tmp_path, failing_toml(fixture_fmus, tmp_path / "runs", "FixtureRaises",
                                   "{ fail_time = 0.5 }"), isolate=True)
    assert r.status == "failed" and r.exit_code == 1
    st = status_of(r.run_dir)
    assert st["status"] == "failed" and st["instance"] == "bad"
    assert st["time"] == pytest.approx(0.5) and st["fmi_status"] in (3, 4)
    assert "fixture failure on purpose" in st["message"]
    assert st["steps_done"] == 5
    assert not (r.run_dir / "timeseries.partial.csv").exists()
    disk = read_timeseries(r.run_dir / "timeseries.csv")
    assert [round(t, 12) for t in disk["time"]] == [0.0, 0.1, 0.2, 0.3, 0.4, 0.5]
    assert "fixture failure on purpose" in (r.run_dir / "fmu_messages.log").read_text()
    # this process is still fine: a new run works
    ok = run(tmp_path, failing_toml(fixture_fmus, tmp_path / "runs", "FixtureRaises",
                                    "{ fail_time = 5.0 }"), isolate=True)
    assert ok.status == "ok"


@pytest.mark.parametrize("connect,t_fail", [(True, 0.4), (False, 0.4)])
def test_nan_output_names_instance_variable_and_time(tmp_path, fixture_fmus, connect, t_fail):
    text = failing_toml(fixture_fmus, tmp_path / "runs", "FixtureNan", "{ nan_time = 0.35 }",
                        connect=connect)
    if not connect:
        text = text.replace('[outputs]', '[instances.plant.start]\nu = 0.0\n[outputs]')
    r = run(tmp_path, text)
    assert r.status == "failed"
    st = status_of(r.run_dir)
    assert (st["instance"], st["variable"], st["value"]) == ("bad", "y", "nan")
    assert st["time"] == pytest.approx(t_fail)
    assert "bad.y is nan" in st["message"]
    disk = read_timeseries(r.run_dir)
    assert disk["time"][-1] == pytest.approx(0.3)
    assert all(v == v for v in disk["bad.y"])


def test_timeout(tmp_path, fixture_fmus):
    text = loop_toml(fixture_fmus, tmp_path / "runs", sim="timeout = 0.2")
    r = run(tmp_path, text, ["simulation.stop=100000", "simulation.step=0.01",
                             "simulation.output_interval=1.0"])
    assert r.status == "failed" and "timeout" in r.message
    assert 0 < r.steps_done < 10_000_000
    assert r.wall_time < 5


def test_ctrl_c_keeps_partial_results(tmp_path, fixture_fmus):
    p = write(tmp_path, loop_toml(fixture_fmus, tmp_path / "runs"))
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "pppauv_cosim.cli", str(p), "--out", str(out),
                             "--set", "simulation.stop=100000", "--set", "simulation.step=0.01"],
                            cwd=ROOT_DIR, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.time() + 30
        while time.time() < deadline:
            part = out / "timeseries.partial.csv"
            if part.exists() and part.stat().st_size > 2000:
                break
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        so, se = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, se
    assert "Traceback" not in se
    st = status_of(out)
    assert st["status"] == "interrupted" and "interrupted" in st["message"]
    assert st["steps_done"] > 0
    disk = read_timeseries(out / "timeseries.csv")
    assert len(disk["time"]) >= 10
    assert "status: interrupted" in so


def test_python_api_result(tmp_path, fixture_fmus):
    import pppauv_cosim

    r = pppauv_cosim.run_scenario(write(tmp_path, loop_toml(fixture_fmus, tmp_path / "runs")))
    assert isinstance(r, pppauv_cosim.RunResult) and r.ok and r.exit_code == 0
    assert set(r.series) == {"time", "ctrl.y", "ctrl.steps", "plant.x"}
    assert r.system.vehicles == [] and r.wall_time > 0
    assert os.path.isdir(r.run_dir)
