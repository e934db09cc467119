"""Fault injection (issue 7 item 2): FMUs that raise inside doStep, return NaN, hang, or end their
own process. Every co-simulation that runs such an FMU runs in a worker process (the
orchestrator's supervised worker, or a CLI subprocess): a crash fails one test, never the session.
In each case the results up to the fault are on disk and status.json names the block, the time
and how it failed."""
import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from cosim_util import ROOT_DIR, fixture_fmus, write  # noqa: F401
from pppauv_cosim.execution.run import run_scenario
from pppauv_cosim.results.recording import read_timeseries

H = 0.1


def fault_toml(fx, runs, model, params, sim=""):
    """plant (integrator) <- bad.y; the faulty block comes second in the order."""
    return textwrap.dedent(f"""
        [simulation]
        stop = 1.0
        step = {H}
        {sim}
        [fmus]
        bad = "{fx[model]}"
        integ = "{fx['FixtureIntegrator']}"
        [instances.plant]
        fmu = "integ"
        [instances.bad]
        fmu = "bad"
        parameters = {params}
        [[connections]]
        from = "bad.y"
        to = "plant.u"
        [outputs]
        directory = "{runs}"
        """)


def status_of(run_dir):
    return json.loads((run_dir / "status.json").read_text())


def run_isolated(tmp_path, text, overrides=None):
    p = write(tmp_path, text)
    t0 = time.monotonic()
    r = run_scenario(p, overrides, isolate=True)
    return r, time.monotonic() - t0


def assert_rows_up_to(run_dir, t_last):
    assert not (run_dir / "timeseries.partial.csv").exists()
    disk = read_timeseries(run_dir / "timeseries.csv")
    assert [round(t, 9) for t in disk["time"]] == [round(m * H, 9)
                                                  for m in range(round(t_last / H) + 1)]
    lines = (run_dir / "timeseries.csv").read_text().split("\n")
    assert lines[-1] == "" and all(len(l.split(",")) == 3 for l in lines[:-1])
    return disk


def test_exception_in_do_step(tmp_path, fixture_fmus):
    r, _ = run_isolated(tmp_path, fault_toml(fixture_fmus, tmp_path / "runs", "FixtureRaises",
                                             "{ fail_time = 0.5 }"))
    assert r.status == "failed" and r.exit_code == 1
    st = status_of(r.run_dir)
    assert (st["status"], st["instance"], st["model"], st["kind"], st["phase"]) == (
        "failed", "bad", "FixtureRaises", "fmi_status", "run")
    assert st["time"] == pytest.approx(0.5) and st["fmi_status"] in (3, 4)
    assert st["how"]["call"] == "fmi2DoStep" and st["steps_done"] == 5
    assert "fixture failure on purpose" in st["message"] and st["execution"] == "worker"
    assert st["worker_pid"] != os.getpid()
    assert_rows_up_to(r.run_dir, 0.5)
    assert "fixture failure on purpose" in (r.run_dir / "fmu_messages.log").read_text()
    assert r.failure.instance == "bad" and r.failure.kind == "fmi_status"
    assert list(r.series["time"])[-1] == pytest.approx(0.5)     # read back from the worker's file


def test_nan_output(tmp_path, fixture_fmus):
    r, _ = run_isolated(tmp_path, fault_toml(fixture_fmus, tmp_path / "runs", "FixtureNan",
                                             "{ nan_time = 0.35 }"))
    st = status_of(r.run_dir)
    assert (st["status"], st["instance"], st["variable"], st["value"], st["kind"]) == (
        "failed", "bad", "y", "nan", "non_finite")
    assert st["time"] == pytest.approx(0.4)
    disk = assert_rows_up_to(r.run_dir, 0.3)
    assert all(v == v for v in disk["bad.y"])


def test_hang_is_stopped_by_the_step_timeout(tmp_path, fixture_fmus):
    # the limit is well above what a healthy call takes on a loaded machine (also instantiate)
    r, took = run_isolated(tmp_path, fault_toml(fixture_fmus, tmp_path / "runs", "FixtureHang",
                                                "{ hang_time = 0.5 }", "step_timeout = 2.0"))
    st = status_of(r.run_dir)
    assert (st["status"], st["instance"], st["model"], st["kind"], st["phase"]) == (
        "failed", "bad", "FixtureHang", "step_timeout", "run")
    assert st["time"] == pytest.approx(0.5) and st["step"] == 5 and st["steps_done"] == 5
    assert st["how"]["limit_s"] == 2.0 and st["how"]["killed_by_supervisor"] == "SIGKILL"
    assert "while stepping 'bad' (FixtureHang) in macro step 5 at t = 0.5" in st["message"]
    assert st["rows"] == 6 and st["last_row_time"] == pytest.approx(0.5)
    assert_rows_up_to(r.run_dir, 0.5)
    assert r.exit_code == 1


def test_hang_is_stopped_by_the_run_timeout(tmp_path, fixture_fmus):
    # the hang (t = 0.3, three steps in) comes well before the limit, also on a loaded machine;
    # then the 2 s grace for a clean stop, then SIGKILL
    r, took = run_isolated(tmp_path, fault_toml(fixture_fmus, tmp_path / "runs", "FixtureHang",
                                                "{ hang_time = 0.3 }", "timeout = 4.0"))
    st = status_of(r.run_dir)
    assert (st["status"], st["instance"], st["kind"]) == ("failed", "bad", "timeout")
    assert st["how"]["limit_s"] == 4.0 and st["how"]["forced"] is True
    assert st["time"] == pytest.approx(0.3)
    assert_rows_up_to(r.run_dir, 0.3)


def test_run_timeout_stops_a_slow_but_live_run_cleanly(tmp_path, fixture_fmus):
    """Not stuck: the worker sees the supervisor's stop request at the next macro step and writes
    its results itself (no kill)."""
    r, took = run_isolated(tmp_path, fault_toml(fixture_fmus, tmp_path / "runs", "FixtureHang",
                                                "{ hang_time = 1e9 }", "timeout = 2.0"),
                           ["simulation.stop=1e6", "simulation.output_interval=1.0"])
    st = status_of(r.run_dir)
    assert st["kind"] == "timeout" and "forced" not in st["how"]
    assert "worker_exit" not in st and st["steps_done"] > 0


def test_slow_step_in_process_fails_after_the_step(tmp_path, fixture_fmus):
    """In-process (Python API default) a step cannot be interrupted, but one that took longer
    than step_timeout fails the run when it returns."""
    p = write(tmp_path, fault_toml(fixture_fmus, tmp_path / "runs", "FixtureHang",
                                   "{ hang_time = 0.2, hang_seconds = 1.5 }", "step_timeout = 1.0"))
    r = run_scenario(p)
    st = status_of(r.run_dir)
    assert (st["kind"], st["execution"]) == ("step_timeout", "in-process")
    assert st["time"] == pytest.approx(0.2) and st["how"]["took_s"] >= 1.5
    ok = run_scenario(p, ["simulation.step_timeout=5"], isolate=True)    # under the limit
    assert ok.ok


@pytest.mark.parametrize("mode,how", [(0, {"exit_code": 3}),
                                      (1, {"signal": "SIGKILL", "signal_number": 9}),
                                      (2, {"signal": "SIGSEGV", "signal_number": 11})])
def test_fmu_that_kills_its_process(tmp_path, fixture_fmus, mode, how):
    r, _ = run_isolated(tmp_path, fault_toml(fixture_fmus, tmp_path / "runs", "FixtureCrash",
                                             f"{{ crash_time = 0.5, mode = {mode} }}"))
    st = status_of(r.run_dir)
    assert (st["status"], st["instance"], st["model"], st["kind"], st["phase"]) == (
        "failed", "bad", "FixtureCrash", "worker_died", "run")
    assert st["how"] == how and st["time"] == pytest.approx(0.5) and st["steps_done"] == 5
    assert st["timeseries_sha256"] and r.exit_code == 1
    assert_rows_up_to(r.run_dir, 0.5)
    if mode == 2:   # the Python stack of the fatal signal is kept in the run folder
        assert st["crash_log"] == "worker_crash.log"
        assert any("fixture_crash.py" in f for f in st["crash_stack"])
        assert "Segmentation fault" in (r.run_dir / "worker_crash.log").read_text()
    else:
        assert not (r.run_dir / "worker_crash.log").exists()
    meta = json.loads((r.run_dir / "metadata.json").read_text())
    assert meta["wall_time"] > 0 and meta["execution"] == "worker"


def test_crash_during_setup_names_the_phase(tmp_path, fixture_fmus):
    r, _ = run_isolated(tmp_path, fault_toml(fixture_fmus, tmp_path / "runs", "FixtureCrash",
                                             "{ crash_time = 0.0, mode = 2 }"))
    st = status_of(r.run_dir)
    assert st["kind"] == "worker_died" and st["instance"] == "bad"
    assert st["time"] == 0.0 and st["rows"] == 1       # the initial sample is kept


def test_crash_after_the_run_keeps_the_results(tmp_path, fixture_fmus):
    """The FMU crashes in fmi2Terminate, after status.json and the time series are final."""
    r, _ = run_isolated(tmp_path, fault_toml(fixture_fmus, tmp_path / "runs", "FixtureCrash",
                                             "{ in_terminate = true, mode = 2 }"))
    st = status_of(r.run_dir)
    assert st["status"] == "ok" and r.ok and st["steps_done"] == 10
    assert st["worker_exit"]["signal"] == "SIGSEGV" and st["worker_exit"]["phase"] == "shutdown"
    assert_rows_up_to(r.run_dir, 1.0)


def test_cli_survives_a_segfaulting_fmu(tmp_path, fixture_fmus):
    p = write(tmp_path, fault_toml(fixture_fmus, tmp_path / "runs", "FixtureCrash",
                                   "{ crash_time = 0.5, mode = 2 }"))
    r = subprocess.run([sys.executable, "-m", "pppauv_cosim.cli", str(p), "--out",
                        str(tmp_path / "out")], cwd=ROOT_DIR, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 1, r.stderr
    assert "Traceback" not in r.stderr
    err = [l for l in r.stderr.splitlines() if "run failed" in l]
    assert len(err) == 1 and "SIGSEGV" in err[0] and "'bad' (FixtureCrash)" in err[0]
    assert "status: failed" in r.stdout
    assert status_of(tmp_path / "out")["kind"] == "worker_died"


def _wait_for(pred, timeout=90):
    """Wait for an event; the deadline only ends a broken test (it measures nothing)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = pred()
        if v:
            return v
        time.sleep(0.02)
    raise AssertionError("timed out waiting")


def _rows_on_disk(out):
    try:
        return (out / "timeseries.partial.csv").read_bytes().count(b"\n") - 1
    except OSError:
        return 0


def _running_status(out):
    try:
        st = status_of(out)
    except (OSError, ValueError):
        return None
    return st if st.get("worker_pid") else None


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:   # a zombie (not yet reaped by its parent) counts as gone
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


def test_sigterm_to_the_cli_while_an_fmu_hangs(tmp_path, fixture_fmus):
    """The clean stop request cannot reach a hung worker: after the grace period the supervisor
    kills it and records the interruption itself."""
    p = write(tmp_path, fault_toml(fixture_fmus, tmp_path / "runs", "FixtureHang",
                                   "{ hang_time = 0.3 }"))
    out = tmp_path / "out"
    hung = tmp_path / "hung"
    proc = subprocess.Popen([sys.executable, "-m", "pppauv_cosim.cli", str(p), "--out", str(out)],
                            cwd=ROOT_DIR, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, FIXTURE_HANG_FILE=str(hung)))
    try:
        _wait_for(hung.exists)          # the FMU is inside its endless doStep
        proc.send_signal(signal.SIGTERM)
        so, se = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, se
    assert "Traceback" not in se
    st = status_of(out)
    assert (st["status"], st["kind"], st["instance"]) == ("interrupted", "interrupted", "bad")
    assert st["how"]["signal"] == "SIGTERM" and st["how"]["forced"] is True
    assert_rows_up_to(out, 0.3)


def test_kill_9_of_the_cli_stops_its_worker_cleanly(tmp_path, fixture_fmus):
    """The worker gets SIGTERM when its supervisor dies (no orphan keeps running) and records an
    interrupted run with complete files."""
    p = write(tmp_path, fault_toml(fixture_fmus, tmp_path / "runs", "FixtureHang",
                                   "{ hang_time = 1e9 }"))
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "pppauv_cosim.cli", str(p), "--out", str(out),
                             "--set", "simulation.stop=1e6"], cwd=ROOT_DIR,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wpid = _wait_for(lambda: (_running_status(out) or {}).get("worker_pid"))
        _wait_for(lambda: _rows_on_disk(out) > 2)          # rows are being written
        proc.kill()
        proc.wait(timeout=30)
        _wait_for(lambda: not _alive(wpid))
    finally:
        if proc.poll() is None:
            proc.kill()
    st = _wait_for(lambda: (lambda s: s if s and s["status"] != "running" else None)(
        _running_status(out) or status_of(out)))
    assert st["status"] == "interrupted" and "SIGTERM" in st["message"]
    assert (out / "timeseries.csv").exists() and not (out / "timeseries.partial.csv").exists()
    assert len(read_timeseries(out)["time"]) == st["rows"] > 1


def test_second_ctrl_c_kills_a_hung_worker_at_once(tmp_path, fixture_fmus):
    p = write(tmp_path, fault_toml(fixture_fmus, tmp_path / "runs", "FixtureHang",
                                   "{ hang_time = 0.3 }"))
    out = tmp_path / "out"
    hung = tmp_path / "hung"
    proc = subprocess.Popen([sys.executable, "-m", "pppauv_cosim.cli", str(p), "--out", str(out)],
                            cwd=ROOT_DIR, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, FIXTURE_HANG_FILE=str(hung)))
    try:
        _wait_for(hung.exists)          # the FMU is inside its endless doStep
        proc.send_signal(signal.SIGINT)
        seen = []
        for line in proc.stderr:        # the supervisor has taken the first one
            seen.append(line)
            if "a second signal kills the worker" in line:
                break
        else:
            raise AssertionError("".join(seen))
        proc.send_signal(signal.SIGINT)
        so, se = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130 and "Traceback" not in se, se
    st = status_of(out)     # killed at once: not after the grace period of a clean stop
    assert (st["status"], st["instance"]) == ("interrupted", "bad")
    assert "SIGINT twice" in st["message"] and st["how"]["forced"] is True
    assert_rows_up_to(out, 0.3)
