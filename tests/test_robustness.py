"""Nothing a user or an FMU does destroys data, hangs the command or leaves a run "running"
(docs/robustness.md):

* ``--out DIR --overwrite`` removes only a folder this tool made (its marker file with the format
  tag), also through a symlink; anything else is refused naming what was found, and no lock file
  is left in a refused folder;
* an FMU that forks a child (in its process group, its own group, or a session of its own) does
  not keep the command waiting or the folder locked: every descendant ends with the run;
* signals: kill -9 of the command while an FMU hangs, SIGTERM right after the first write,
  SIGHUP, and what a run killed with all its processes leaves (settled at the next start);
* output nobody reads does not disable the watchdog; FMU stdout/stderr, FMU messages and
  status.json are bounded; the memory limit;
* wrong data: duplicate variable names, a truncated binary, inputs that overflow;
* the small ones: real_time, PPPAUV_* values, MAX_TOML_DEPTH = 0, .ssp labels, pacing waits,
  printf arguments of FMU messages.

The misbehaving FMU is tests/fmus/native_hostile.c (tests/hostile_util.py)."""
from __future__ import annotations

import contextlib
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from cosim_util import ROOT_DIR, fixture_fmus, loop_toml, write  # noqa: F401
from hostile_util import hostile_fmu, hostile_toml, needs_cc
from pppauv_cosim.cli import main
from pppauv_cosim.results import runfolder, runlock


def cli(*args):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main([str(a) for a in args])
    return rc, out.getvalue(), err.getvalue()


def status(d):
    return json.loads((Path(d) / "status.json").read_text())


@pytest.fixture
def loop(tmp_path, fixture_fmus):
    return write(tmp_path, loop_toml(fixture_fmus, tmp_path / "runs"), name="loop.toml")


# ----------------------------------------------------------------------------------------------
# --overwrite


def _user_folder(d: Path) -> dict:
    """A folder that is not a run folder although it holds a metadata.json and a status.json."""
    (d / "src").mkdir(parents=True)
    files = {d / "thesis.tex": "\\documentclass{article}", d / "src" / "main.c": "int main;",
             d / "metadata.json": "{}", d / "status.json": '{"status": "ok"}'}
    for p, text in files.items():
        p.write_text(text)
    return files


def _unchanged(d: Path, files: dict):
    for p, text in files.items():
        assert p.read_text() == text, p
    assert not (d / runlock.LOCK_NAME).exists()
    assert not (d / runfolder.MARKER_NAME).exists()


def test_overwrite_refuses_a_folder_this_tool_did_not_make(tmp_path, loop):
    d = tmp_path / "thesis"
    files = _user_folder(d)
    for more in ([], ["--overwrite"]):
        rc, _, err = cli(loop, "-q", "--out", d, *more)
        assert rc == 2, err
        (line,) = [ln for ln in err.splitlines() if ln.startswith("error: ")]
        assert line.startswith("error: --out: "), line
        if more:
            assert "not a pppauv-cosim run folder" in line and runfolder.MARKER_NAME in line
            assert "thesis.tex" in line and "src/" in line, line
        _unchanged(d, files)


def test_overwrite_through_a_symlink_is_refused_the_same(tmp_path, loop):
    d = tmp_path / "thesis"
    files = _user_folder(d)
    link = tmp_path / "link"
    link.symlink_to(d)
    rc, _, err = cli(loop, "-q", "--out", link, "--overwrite")
    assert rc == 2 and "not a pppauv-cosim run folder" in err, err
    _unchanged(d, files)
    assert link.is_symlink()


def test_a_marker_that_is_a_symlink_or_of_another_format_is_not_ours(tmp_path, loop):
    good = tmp_path / "good"
    assert cli(loop, "-q", "--out", good)[0] == 0
    assert runfolder.is_run_folder(good)
    d = tmp_path / "faked"
    files = _user_folder(d)
    (d / runfolder.MARKER_NAME).symlink_to(good / runfolder.MARKER_NAME)
    rc, _, err = cli(loop, "-q", "--out", d, "--overwrite")
    assert rc == 2 and "not a regular file" in err, err
    for p, text in files.items():
        assert p.read_text() == text
    (d / runfolder.MARKER_NAME).unlink()
    (d / runfolder.MARKER_NAME).write_text("pppauv-cosim run folder, format 999\n")
    rc, _, err = cli(loop, "-q", "--out", d, "--overwrite")
    assert rc == 2 and "format 999" in err, err
    for p, text in files.items():
        assert p.read_text() == text
    assert not (d / runlock.LOCK_NAME).exists()


def test_overwrite_replaces_a_run_folder_and_keeps_it_marked(tmp_path, loop):
    d = tmp_path / "run"
    assert cli(loop, "-q", "--out", d)[0] == 0
    assert runfolder.is_run_folder(d)
    (d / "stray.txt").write_text("a file the last run left")
    (d / "sub").mkdir()
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "keep.txt").write_text("keep")
    (d / "sub" / "link").symlink_to(outside)        # a link is removed, never followed
    (d / "link2").symlink_to(outside)
    first = status(d)["pid"]
    rc, _, err = cli(loop, "-q", "--out", d, "--overwrite")
    assert rc == 0, err
    assert not (d / "stray.txt").exists() and not (d / "sub").exists()
    assert (outside / "keep.txt").read_text() == "keep"
    assert runfolder.is_run_folder(d) and status(d)["status"] == "ok"
    assert status(d)["pid"] == first      # the same process made both runs
    # a run folder from outputs.directory is marked too
    assert cli(loop, "-q")[0] == 0
    (auto,) = sorted((tmp_path / "runs").iterdir())
    assert runfolder.is_run_folder(auto)


def test_a_non_empty_folder_without_overwrite_gets_no_lock_file(tmp_path, loop):
    d = tmp_path / "mine"
    d.mkdir()
    (d / "notes.txt").write_text("x")
    rc, _, err = cli(loop, "-q", "--out", d)
    assert rc == 2 and "exists and is not empty" in err, err
    assert sorted(p.name for p in d.iterdir()) == ["notes.txt"]


# ----------------------------------------------------------------------------------------------
# processes an FMU starts

linux = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="fork-based worker, /proc")


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            data = fh.read()
    except OSError:
        return False
    return data[data.rfind(b")") + 2:][:1] not in (b"Z", b"X")


def run_cli(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "pppauv_cosim.cli", *map(str, args)],
                          cwd=ROOT_DIR, capture_output=True, text=True, timeout=timeout)


@needs_cc
@linux
@pytest.mark.parametrize("mode", [1, 2, 3])
def test_a_forked_child_of_an_fmu_ends_with_the_run(tmp_path, fixture_fmus, mode):
    from pppauv_cosim.results.recording import read_timeseries

    fmu = hostile_fmu(tmp_path / "fmu")
    p = write(tmp_path, hostile_toml(fmu, fixture_fmus["FixtureIntegrator"], tmp_path / "runs",
                                     {"fork_mode": mode, "fork_time": 0.3}))
    out = tmp_path / "run"
    # the child holds the CLI's stdout and stderr: run() returns only once it has ended
    r = run_cli(p, "-q", "--no-postprocess", "--out", out)
    assert r.returncode == 0, r.stderr
    child = int(read_timeseries(out)["bad.child_pid"][-1])
    assert child > 0
    assert not _alive(child), f"the FMU's child {child} outlived the run"
    assert status(out)["status"] == "ok"
    r = run_cli(p, "-q", "--no-postprocess", "--out", out, "--overwrite")   # not locked
    assert r.returncode == 0, r.stderr
    child = int(read_timeseries(out)["bad.child_pid"][-1])
    assert not _alive(child)


def _wait_for(pred, what, timeout=90.0, proc=None):
    """Wait for an event (a file's content, a process's end); the timeout only ends a broken
    test, it measures nothing."""
    import time

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        got = pred()
        if got:
            return got
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"{what}: the command ended ({proc.returncode}): "
                                 f"{proc.stderr.read() if proc.stderr else ''}")
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")


def _rows_reach(d: Path, t: float):
    def pred():
        try:
            text = (d / "timeseries.partial.csv").read_text()
        except OSError:
            return False
        lines = [ln for ln in text.split("\n")[1:-1] if ln]
        return bool(lines) and float(lines[-1].split(",")[0]) >= t - 1e-9
    return pred


def _status_field(d: Path, key):
    def pred():
        try:
            return json.loads((d / "status.json").read_text()).get(key)
        except (OSError, ValueError):
            return None
    return pred


@needs_cc
@linux
def test_kill_9_of_the_command_while_an_fmu_hangs_finalizes_the_run(tmp_path, fixture_fmus):
    import signal

    fmu = hostile_fmu(tmp_path / "fmu")
    p = write(tmp_path, hostile_toml(fmu, fixture_fmus["FixtureIntegrator"], tmp_path / "runs",
                                     {"hang_time": 0.3}))
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "pppauv_cosim.cli", str(p), "-q",
                             "--no-postprocess", "--out", str(out)], cwd=ROOT_DIR,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        wpid = _wait_for(_status_field(out, "worker_pid"), "the worker", proc=proc)
        _wait_for(_rows_reach(out, 0.3), "the row before the hang", proc=proc)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
        _wait_for(lambda: not _alive(wpid), "the orphaned worker to end")
    finally:
        if proc.poll() is None:
            proc.kill()
    st = status(out)
    assert st["status"] == "interrupted", st
    assert st["instance"] == "bad" and st["time"] == pytest.approx(0.3), st
    assert "supervising process ended" in st["message"], st["message"]
    assert not (out / "timeseries.partial.csv").exists()
    from pppauv_cosim.results.recording import read_timeseries

    assert read_timeseries(out / "timeseries.csv")["time"][-1] == pytest.approx(0.3)


# ----------------------------------------------------------------------------------------------
# signals: from the first write on; SIGHUP like SIGTERM; what dead runs leave behind

EARLY = """
import os, signal, sys
from pppauv_cosim.execution import run
orig = run.write_metadata
def write_then_signal(*a, **k):       # the first status.json comes right after this
    orig(*a, **k)
    os.kill(os.getpid(), signal.SIGTERM)
run.write_metadata = write_then_signal
r = run.run_scenario(sys.argv[1], out_dir=sys.argv[2], isolate=sys.argv[3] == "worker",
                     postprocess=False)
print(r.status)
"""


@linux
@pytest.mark.parametrize("mode", ["worker", "in-process"])
def test_a_sigterm_right_after_the_first_status_is_a_clean_stop(tmp_path, loop, mode):
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-c", EARLY, str(loop), str(out), mode], cwd=ROOT_DIR,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "interrupted", (r.returncode, r.stderr)
    st = status(out)
    assert st["status"] == "interrupted" and "SIGTERM" in st["message"], st
    assert (out / "timeseries.csv").exists() and not (out / "timeseries.partial.csv").exists()


LONG = ["--set", "simulation.stop=1e5", "--set", "simulation.step=0.001",
        "--set", "simulation.output_interval=0.001"]


def _start(p, out, *extra, env=None):
    return subprocess.Popen([sys.executable, "-m", "pppauv_cosim.cli", str(p), "--out", str(out),
                             "-q", "--no-postprocess", *LONG, *extra], cwd=ROOT_DIR,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            env=env)


@linux
@pytest.mark.parametrize("mode", ["worker", "in-process"])
def test_sighup_ends_a_run_like_sigterm(tmp_path, loop, mode):
    import signal

    out = tmp_path / "run"
    proc = _start(loop, out, *(["--in-process"] if mode == "in-process" else []))
    try:
        _wait_for(_rows_reach(out, 0.05), "rows", proc=proc)
        proc.send_signal(signal.SIGHUP)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, (proc.returncode, err)
    st = status(out)
    assert st["status"] == "interrupted" and "SIGHUP" in st["message"], st
    assert "run interrupted" in err and "SIGHUP" in err, err
    assert not (out / "timeseries.partial.csv").exists()
    assert not (out / runfolder.RESERVE_NAME).exists()


@linux
def test_the_next_start_cleans_up_after_a_run_killed_with_all_its_processes(tmp_path, loop):
    import signal

    from pppauv_cosim import scratch

    tmp = tmp_path / "tmp"
    tmp.mkdir()
    env = dict(os.environ, TMPDIR=str(tmp))
    runs = tmp_path / "runs"
    proc = subprocess.Popen([sys.executable, "-m", "pppauv_cosim.cli", str(loop), "-q",
                             "--no-postprocess", *LONG], cwd=ROOT_DIR, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        dead = _wait_for(lambda: next(iter(runs.glob("loop-*")), None), "the run folder",
                         proc=proc)
        wpid = _wait_for(_status_field(dead, "worker_pid"), "the worker", proc=proc)
        _wait_for(_rows_reach(dead, 0.05), "rows", proc=proc)
        os.kill(wpid, signal.SIGSTOP)       # no process of the run gets to clean up
        proc.kill()
        proc.wait(timeout=30)
        os.kill(wpid, signal.SIGKILL)
        _wait_for(lambda: not _alive(wpid), "the worker to end")
    finally:
        if proc.poll() is None:
            proc.kill()
    (left,) = tmp.glob("pppauv-cosim-fmus-*")
    assert status(dead)["status"] == "running" and (dead / runfolder.RESERVE_NAME).exists()
    old = left.stat().st_mtime - scratch.MIN_AGE - 1
    os.utime(left, (old, old))
    r = subprocess.run([sys.executable, "-m", "pppauv_cosim.cli", str(loop), "-q",
                        "--no-postprocess"], cwd=ROOT_DIR, env=env, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert not left.exists()
    assert list(tmp.glob("pppauv-cosim-fmus-*")) == []     # the new run's own is gone too
    st = status(dead)
    assert st["status"] == "interrupted" and "without writing a final status" in st["message"]
    assert not (dead / runfolder.RESERVE_NAME).exists()
    assert (dead / "timeseries.csv").exists() and not (dead / "timeseries.partial.csv").exists()


# ----------------------------------------------------------------------------------------------
# output nobody reads


def _full_pipe():
    r, w = os.pipe()
    os.set_blocking(w, False)
    try:
        while True:
            os.write(w, b"x" * 65536)
    except BlockingIOError:
        pass
    try:
        while True:
            os.write(w, b"x")
    except BlockingIOError:
        pass
    os.set_blocking(w, True)
    return r, w


@needs_cc
@linux
def test_a_stalled_stderr_does_not_disable_the_step_timeout(tmp_path, fixture_fmus):
    fmu = hostile_fmu(tmp_path / "fmu")
    p = write(tmp_path, hostile_toml(fmu, fixture_fmus["FixtureIntegrator"], tmp_path / "runs",
                                     {"hang_time": 0.3}, sim="step_timeout = 0.5"))
    out = tmp_path / "run"
    r, w = _full_pipe()          # stdout and stderr: a pipe nobody reads, full already
    env = dict(os.environ, PPPAUV_PROGRESS_SECONDS="0")    # a progress line at every poll
    proc = subprocess.Popen([sys.executable, "-m", "pppauv_cosim.cli", str(p), "--no-postprocess",
                             "--out", str(out)], cwd=ROOT_DIR, stdout=w, stderr=w, env=env)
    os.close(w)
    try:
        _wait_for(lambda: _status_field(out, "status")() == "failed", "the step_timeout",
                  proc=proc)
    finally:
        proc.kill()              # it may block writing its last lines: that is allowed
        proc.wait(timeout=30)
        os.close(r)
    st = status(out)
    assert st["kind"] == "step_timeout" and st["instance"] == "bad", st


# ----------------------------------------------------------------------------------------------
# bounded files and messages; FMU output


@needs_cc
@linux
def test_fmu_stdout_and_stderr_go_to_the_run_folder_bounded(tmp_path, fixture_fmus):
    fmu = hostile_fmu(tmp_path / "fmu")
    p = write(tmp_path, hostile_toml(fmu, fixture_fmus["FixtureIntegrator"], tmp_path / "runs",
                                     {"spam_bytes": 1_000_000}))
    out = tmp_path / "run"
    env = dict(os.environ, PPPAUV_MAX_FMU_OUTPUT_BYTES=str(1 << 20))
    r = subprocess.run([sys.executable, "-m", "pppauv_cosim.cli", str(p), "--no-postprocess",
                        "--out", str(out)], cwd=ROOT_DIR, capture_output=True, timeout=120,
                       env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    assert len(r.stdout) + len(r.stderr) < 10_000, (len(r.stdout), len(r.stderr))
    log = (out / "fmu_output.log").read_bytes()
    assert (1 << 20) - 70_000 < len(log) < (1 << 20) + 1000
    lines = log.split(b"\n")[:-1]
    assert all(ln.startswith(b"bad: ") for ln in lines[:-1]), lines[0][:40]
    assert b"truncated here" in lines[-1] and b"MAX_FMU_OUTPUT_BYTES" in lines[-1]


@needs_cc
@linux
def test_huge_fmu_messages_are_cut_and_status_json_stays_bounded(tmp_path, fixture_fmus):
    from pppauv_cosim import limits

    fmu = hostile_fmu(tmp_path / "fmu")
    p = write(tmp_path, hostile_toml(fmu, fixture_fmus["FixtureIntegrator"], tmp_path / "runs",
                                     {"log_bytes": 3_000_000, "hang_time": 0.5},
                                     sim="step_timeout = 0.5"))
    out = tmp_path / "run"
    r = run_cli(p, "-q", "--no-postprocess", "--out", out)
    assert r.returncode == 1, r.stderr[-2000:]
    assert (out / "status.json").stat().st_size < limits.get("MAX_STATUS_BYTES")
    st = status(out)
    assert st["kind"] == "step_timeout" and st["log"], st["message"][:300]
    n = limits.get("MAX_MESSAGE_CHARS")
    for line in st["log"]:
        assert len(line) < n + 300 and "cut: 3000000 bytes in all" in line, line[-200:]
    biggest = max(len(x) for x in (out / "fmu_messages.log").read_text().splitlines())
    assert biggest < n + 300
    # the same bound on any status, whatever field is big
    from pppauv_cosim.results import runfolder as rf

    d = tmp_path / "big"
    d.mkdir()
    rf.write_status(d, {"status": "failed", "message": "m" * 5_000_000,
                        "log": ["x" * 1_000_000] * 30, "traceback": "t" * 3_000_000})
    assert (d / "status.json").stat().st_size <= limits.get("MAX_STATUS_BYTES")
    st = status(d)
    assert st["status"] == "failed" and "MAX_STATUS_BYTES" in st["truncated"]
    assert st["message"].startswith("mmmm") and "5000000 characters in all" in st["message"]


# ----------------------------------------------------------------------------------------------
# memory


@needs_cc
@linux
def test_the_memory_limit_ends_a_run_that_allocates_without_end(tmp_path, fixture_fmus):
    from pppauv_cosim.results.recording import read_timeseries

    fmu = hostile_fmu(tmp_path / "fmu")
    p = write(tmp_path, hostile_toml(fmu, fixture_fmus["FixtureIntegrator"], tmp_path / "runs",
                                     {"alloc_mb": 16}, sim="memory_limit = 300",
                                     stop=1.0, step=0.01))
    out = tmp_path / "run"
    r = run_cli(p, "-q", "--no-postprocess", "--out", out)
    assert r.returncode == 1, r.stderr[-2000:]
    st = status(out)
    assert (st["status"], st["kind"], st["instance"]) == ("failed", "memory_limit", "bad"), st
    assert "simulation.memory_limit = 300 MiB" in st["message"], st["message"]
    assert st["how"]["rss_bytes"] > 300 << 20
    t = read_timeseries(out / "timeseries.csv")["time"]
    assert 0 < len(t) < 101 and st["rows"] == len(t)


def test_memory_limit_is_checked_at_setup(tmp_path, loop):
    rc, _, err = cli(loop, "--set", "simulation.memory_limit=-1")
    assert rc == 2 and "simulation.memory_limit" in err and "must be a number of MiB" in err, err
    from pppauv_cosim.execution import memory

    assert memory.limit_bytes(None) == (memory.machine_ram() or 0) // 2
    assert memory.limit_bytes(0) == 0 and memory.limit_bytes(2) == 2 << 20


# ----------------------------------------------------------------------------------------------
# wrong data


@needs_cc
def test_a_model_description_with_two_variables_of_one_name_is_refused(tmp_path, fixture_fmus):
    fmu = hostile_fmu(tmp_path / "fmu", duplicate="y")
    p = write(tmp_path, hostile_toml(fmu, fixture_fmus["FixtureIntegrator"], tmp_path / "runs",
                                     {}))
    for sub in (["check"], []):
        rc, _, err = cli(*sub, p, "-q") if not sub else cli(*sub, p)
        assert rc == 2, err
        (line,) = [ln for ln in err.splitlines() if ln.startswith("error: ")]
        assert "declares the variable 'y' twice" in line and "unique" in line, line
    assert not (tmp_path / "runs").exists()


def _overflow_toml(fx, runs, extra=""):
    """plant.u = 1e308 * ctrl.y: a finite gain on a finite output gives -inf."""
    return f"""
[simulation]
stop = 1.0
step = 0.1
[fmus]
gain = "{fx['FixtureGain']}"
integ = "{fx['FixtureIntegrator']}"
[instances.ctrl]
fmu = "gain"
parameters = {{ k = -2.0 }}
[instances.plant]
fmu = "integ"
parameters = {{ x0 = 1.0 }}
[[connections]]
from = "plant.x"
to = "ctrl.u"
[[connections]]
from = "ctrl.y"
to = "plant.u"
{extra}
[outputs]
directory = "{runs}"
"""


@pytest.mark.parametrize("master", ["python", "compiled"])
def test_a_gain_that_overflows_an_input_is_named_as_that_input(tmp_path, fixture_fmus, master):
    extra = "gain = 1e308\n"         # goes into the second connection (ctrl.y -> plant.u)
    p = write(tmp_path, _overflow_toml(fixture_fmus, tmp_path / "runs", extra))
    for x0, t_fail in ((1.0, 0.0), (1e-10, 0.1)):     # in the initialization, in the loop
        out = tmp_path / f"o-{x0}"
        rc, _, err = cli(p, "-q", "--in-process", "--no-postprocess", "--out", out,
                         "--set", f'simulation.master="{master}"',
                         "--set", f"instances.plant.parameters.x0={x0}")
        assert rc == 1, err
        st = status(out)
        assert (st["kind"], st["instance"], st["variable"]) == ("non_finite", "plant", "u"), st
        assert "non-finite input" in st["message"], st["message"]
        assert st["time"] == pytest.approx(t_fail) and st["how"]["direction"] == "input"
        if t_fail:
            assert st["master"] == master, st


def test_a_scale_event_that_overflows_an_input_is_named_as_that_input(tmp_path, fixture_fmus):
    extra = ('\n[[events]]\ntime = 0.3\ntarget = "plant.u"\naction = "scale"\n'
             'value = 1e308\n')
    p = write(tmp_path, _overflow_toml(fixture_fmus, tmp_path / "runs", extra))
    rc, _, err = cli(p, "-q", "--in-process", "--no-postprocess", "--out", tmp_path / "o")
    assert rc == 1, err
    st = status(tmp_path / "o")
    assert (st["kind"], st["instance"], st["variable"]) == ("non_finite", "plant", "u"), st
    assert "non-finite input" in st["message"] and st["time"] >= 0.3 - 1e-9


@needs_cc
def test_a_truncated_shared_library_is_refused_at_check(tmp_path, fixture_fmus):
    import zipfile

    good = hostile_fmu(tmp_path / "fmu")
    bad = tmp_path / "truncated.fmu"
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(bad, "w") as dst:
        for info in src.infolist():
            data = src.read(info.filename)
            if info.filename.endswith(".so"):
                data = data[: len(data) // 2]
            dst.writestr(info.filename, data)
    p = write(tmp_path, hostile_toml(bad, fixture_fmus["FixtureIntegrator"], tmp_path / "runs",
                                     {}))
    rc, _, err = cli("check", p)
    assert rc == 2 and "a truncated ELF file" in err, err


# ----------------------------------------------------------------------------------------------
# the small ones


def test_a_real_time_factor_that_paces_for_ever_is_a_setup_error(tmp_path, loop):
    rc, _, err = cli("check", loop, "--set", "simulation.real_time=1e-300")
    lines = [ln for ln in err.splitlines() if ln.startswith("error: ")]
    assert rc == 2 and len(lines) == 1 and "simulation.real_time" in lines[0], err
    assert "Traceback" not in err and "internal error" not in err


@pytest.mark.parametrize("value", ["lots", "-5", "1e3", "9" * 40])
def test_garbage_in_a_limit_variable_is_refused_in_one_line(tmp_path, loop, monkeypatch, value):
    monkeypatch.setenv("PPPAUV_MAX_FMU_LOG_BYTES", value)
    rc, _, err = cli("check", loop)
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1, err
    assert "PPPAUV_MAX_FMU_LOG_BYTES" in lines[0] and "not an integer" in lines[0], err
    monkeypatch.setenv("PPPAUV_MAX_FMU_LOG_BYTES", "1_000_000")
    monkeypatch.setenv("PPPAUV_PROGRESS_SECONDS", "soon")
    rc, _, err = cli("check", loop)
    assert rc == 2 and "PPPAUV_PROGRESS_SECONDS" in err, err


def test_max_toml_depth_zero_means_no_limit_in_the_message(tmp_path, monkeypatch):
    p = tmp_path / "deep.toml"
    p.write_text("a = " + "[" * 3000 + "]" * 3000 + "\n")
    monkeypatch.setenv("PPPAUV_MAX_TOML_DEPTH", "0")
    rc, _, err = cli("check", p)
    assert rc == 2 and "more than 0" not in err and "no limit of its own" in err, err


def test_ssp_errors_name_the_package(tmp_path, loop):
    ssp = tmp_path / "loop.ssp"
    assert cli("export-ssp", loop, ssp)[0] == 0
    rc, _, err = cli("check", ssp, "--set", "simulation.step=-1")
    (line,) = [ln for ln in err.splitlines() if ln.startswith("error: ")]
    # the value came from --set: the line names that --set and the package (never "<dict>")
    assert rc == 2 and line.startswith("error: --set simulation.step=-1") \
        and f"({ssp})" in line and "<dict>" not in line, line


@linux
def test_a_long_pacing_wait_is_no_hang_and_ends_on_a_stop_request(tmp_path, loop):
    import signal

    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "pppauv_cosim.cli", str(loop), "-q",
                             "--no-postprocess", "--out", str(out), "--set",
                             "simulation.real_time=0.005", "--set", "simulation.step_timeout=1"],
                            cwd=ROOT_DIR, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True)
    try:
        _wait_for(_rows_reach(out, 0.1), "the first step", proc=proc)   # then a 20 s wait
        # the supervisor sees no step for longer than step_timeout: that is pacing, not a hang
        # (give it two step_timeouts to get it wrong; the status below would say so)
        import time

        t_end = time.monotonic() + 2.0
        while time.monotonic() < t_end:
            assert proc.poll() is None, proc.stderr.read()
            time.sleep(0.05)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    st = status(out)
    assert proc.returncode == 130 and st["status"] == "interrupted", (st, err)
    assert "forced" not in (st.get("how") or {}), st      # it stopped itself, at once


@needs_cc
@pytest.mark.parametrize("mode", ["worker", "in-process"])
def test_printf_arguments_of_fmu_messages_are_expanded(tmp_path, fixture_fmus, mode):
    fmu = hostile_fmu(tmp_path / "fmu")
    p = write(tmp_path, hostile_toml(fmu, fixture_fmus["FixtureIntegrator"], tmp_path / "runs",
                                     {}))
    out = tmp_path / "run"
    rc, _, err = cli(p, "-q", "--no-postprocess", "--out", out,
                     *(["--in-process"] if mode == "in-process" else []))
    assert rc == 0, err
    log = (out / "fmu_messages.log").read_text()
    assert "bad: [OK] reserved 2 GiB for the test" in log, log
