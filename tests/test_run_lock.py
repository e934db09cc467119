"""A run folder belongs to one run, and every way a run ends leaves a final status.json (issue 13
items 3, 4 and 8):

* two runs with the same ``--out`` at once: one runs, the other is refused (exit 2) naming the
  holder's pid; ``--overwrite`` of a folder in use is refused and deletes nothing;
* a full disk while writing (a 2 MiB tmpfs, or ENOSPC injected at the write call where mounting
  is not allowed): status.json says ``error`` and that the disk is full, the rows written
  before are complete, no "internal error";
* an internal error of the CLI finalizes a ``running`` status.json;
* the recorder: a stop that output_interval does not divide still records t = stop; thinning
  the in-memory copy at a row that is not a multiple of the new stride keeps the stride."""
from __future__ import annotations

import contextlib
import errno
import io
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cosim_util import ROOT_DIR, fixture_fmus, loop_toml, write  # noqa: F401
from pppauv_cosim.cli import main


def cli(*args):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main([str(a) for a in args])
    return rc, out.getvalue(), err.getvalue()


def status(d):
    return json.loads((Path(d) / "status.json").read_text())


LONG = ["--set", "simulation.stop=1e5", "--set", "simulation.step=0.001",
        "--set", "simulation.output_interval=0.001"]


def _start(p, out, *extra):
    return subprocess.Popen([sys.executable, "-m", "pppauv_cosim.cli", str(p), "--out", str(out),
                             "-q", *LONG, *extra], cwd=ROOT_DIR, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)


def _wait_running(out, proc, timeout=120):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            st = status(out)
            if st.get("status") == "running" and (out / "timeseries.partial.csv").exists():
                return st
        except (OSError, ValueError):
            pass
        assert proc.poll() is None, proc.stderr.read()
        time.sleep(0.02)
    raise AssertionError("the first run did not start")


@pytest.mark.parametrize("mode", ["worker", "in-process"])
def test_a_second_run_or_an_overwrite_of_a_folder_in_use_is_refused(fixture_fmus, tmp_path,
                                                                    mode):
    p = write(tmp_path, loop_toml(fixture_fmus, tmp_path / "runs"))
    out = tmp_path / "shared"
    extra = ["--in-process"] if mode == "in-process" else []
    first = _start(p, out, *extra)
    try:
        st = _wait_running(out, first)
        for more in ([], ["--overwrite"]):
            rc, _, err = cli(p, "-q", "--no-postprocess", "--out", out, *more)
            assert rc == 2, (more, err)
            lines = [ln for ln in err.splitlines() if ln.startswith("error: ")]
            assert len(lines) == 1 and "in use" in lines[0], err
            assert f"pid {first.pid}" in lines[0], (first.pid, st, lines[0])
            assert status(out)["status"] == "running"            # nothing deleted
            assert (out / "timeseries.partial.csv").exists() and (out / "metadata.json").exists()
    finally:
        first.terminate()
        first.wait(timeout=60)
    st = status(out)
    assert st["status"] == "interrupted" and st["pid"] == first.pid, st
    rc, _, err = cli(p, "-q", "--no-postprocess", "--out", out, "--overwrite")   # free now
    assert rc == 0, err
    assert status(out)["status"] == "ok"


def test_the_worker_keeps_the_folder_locked_after_its_supervisor_died(fixture_fmus, tmp_path):
    """kill -9 of the CLI: its worker finishes the run's files (SIGTERM from the dying parent);
    until it has ended the folder stays locked."""
    import signal

    p = write(tmp_path, loop_toml(fixture_fmus, tmp_path / "runs"))
    out = tmp_path / "orphan"
    first = _start(p, out)
    st = _wait_running(out, first)
    deadline = time.monotonic() + 30
    while not st.get("worker_pid") and time.monotonic() < deadline:
        time.sleep(0.02)
        st = status(out)
    wpid = st["worker_pid"]
    os.kill(first.pid, signal.SIGKILL)
    first.wait(timeout=30)
    os.kill(wpid, signal.SIGSTOP)          # hold the orphan still while we try
    try:
        rc, _, err = cli(p, "-q", "--no-postprocess", "--out", out, "--overwrite")
        assert rc == 2 and "in use" in err, err
    finally:
        os.kill(wpid, signal.SIGCONT)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            os.kill(wpid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.05)
    assert status(out)["status"] == "interrupted"
    rc, _, err = cli(p, "-q", "--no-postprocess", "--out", out, "--overwrite")
    assert rc == 0, err


def test_a_folder_another_run_has_just_made_is_refused(fixture_fmus, tmp_path):
    """The race of two runs started together, made deterministic: this process makes the run
    folder (as a run does first, before writing anything into it); a CLI run with the same
    --out, started while the folder is still empty, is refused naming this pid."""
    from pppauv_cosim.results import recording, runlock

    p = write(tmp_path, loop_toml(fixture_fmus, tmp_path / "runs"))
    out = tmp_path / "claimed"
    recording.make_run_dir(tmp_path / "runs", "x", out=out)
    try:
        r = subprocess.run([sys.executable, "-m", "pppauv_cosim.cli", str(p), "--out", str(out),
                            "-q", "--no-postprocess"], cwd=ROOT_DIR, capture_output=True,
                           text=True, timeout=120)
        assert r.returncode == 2, r.stderr
        assert f"in use by a running run (pid {os.getpid()})" in r.stderr, r.stderr
        assert [q.name for q in out.iterdir() if not q.name.startswith(".")] == []
    finally:
        runlock.release(out)
    r = subprocess.run([sys.executable, "-m", "pppauv_cosim.cli", str(p), "--out", str(out),
                        "-q", "--no-postprocess"], cwd=ROOT_DIR, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr


def test_runs_started_together_on_one_folder(fixture_fmus, tmp_path):
    """Three runs at once with the same --out: one runs, the others are refused (exit 2); the
    folder holds one consistent run (status, metadata and checksum agree)."""
    p = write(tmp_path, loop_toml(fixture_fmus, tmp_path / "runs"))
    out = tmp_path / "together"
    cmd = [sys.executable, "-m", "pppauv_cosim.cli", str(p), "--out", str(out), "-q",
           "--no-postprocess", "--set", "simulation.stop=600"]
    procs = [subprocess.Popen(cmd, cwd=ROOT_DIR, stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE, text=True) for _ in range(3)]
    rcs = [pr.wait(timeout=120) for pr in procs]
    errs = [pr.stderr.read() for pr in procs]
    assert sorted(rcs) == [0, 2, 2], (rcs, errs)
    for rc, err in zip(rcs, errs):
        if rc == 2:
            assert "error: --out:" in err and "internal error" not in err, err
    st = status(out)
    meta = json.loads((out / "metadata.json").read_text())
    winner = procs[rcs.index(0)].pid
    assert st["status"] == "ok" and st["pid"] == winner
    import hashlib

    assert hashlib.sha256((out / "timeseries.csv").read_bytes()).hexdigest() == \
        st["timeseries_sha256"]
    assert meta["run_dir"] == str(out)
    assert st["rows"] == 6001 and len((out / "timeseries.csv").read_text().splitlines()) == 6002


# ----------------------------------------------------------------------------------------------
# full disk


@pytest.fixture()
def small_disk(tmp_path):
    d = tmp_path / "full"
    d.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(d)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here ({r.stderr.strip()}); the injected "
                    "ENOSPC test covers the same paths")
    try:
        yield d
    finally:
        subprocess.run(["umount", "-l", str(d)], capture_output=True)


@pytest.mark.parametrize("mode", ["worker", "in-process"])
def test_a_full_disk_ends_with_a_final_status(fixture_fmus, tmp_path, small_disk, mode):
    p = write(tmp_path, loop_toml(fixture_fmus, tmp_path / "runs"))
    out = small_disk / "run"
    extra = ["--in-process"] if mode == "in-process" else []
    r = subprocess.run([sys.executable, "-m", "pppauv_cosim.cli", str(p), "--out", str(out),
                        "-q", "--set", "simulation.stop=20000", *extra], cwd=ROOT_DIR,
                       capture_output=True, text=True, timeout=300)
    assert "internal error" not in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert r.returncode == 1, r.stderr
    st = status(out)
    assert st["status"] == "error", st
    assert st["kind"] == "write_error" and "disk is full" in st["message"], st
    assert "run error" in r.stderr and "disk is full" in r.stderr, r.stderr
    from pppauv_cosim.results.recording import read_timeseries

    ts = out / "timeseries.csv"
    assert ts.exists() and not (out / "timeseries.partial.csv").exists()
    rows = read_timeseries(ts)["time"]
    assert len(rows) == st["rows"] > 100
    assert len(ts.read_text().splitlines()) == len(rows) + 1      # every line complete


def test_an_injected_enospc_at_the_write_call_ends_with_a_final_status(fixture_fmus, tmp_path,
                                                                       monkeypatch):
    """The same without a mount: the time series' write call raises ENOSPC past 4 KiB, with the
    compiled loop (block writes) and the Python loop (row writes)."""
    from pppauv_cosim.results import recording

    orig = recording.TimeseriesRecorder.__init__

    class Full(io.TextIOWrapper):
        pass

    def init(self, *a, **k):
        orig(self, *a, **k)
        fh, n = self._fh, [0]

        class Wrapper:       # the disk holds 4 KiB of time series (row by row or in blocks)
            def write(self, s):
                if n[0] + len(s) > 4096:
                    n[0] = 4097
                    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
                n[0] += len(s)
                return fh.write(s)

            def flush(self):
                if n[0] > 4096:
                    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
                return fh.flush()

            def __getattr__(self, name):
                return getattr(fh, name)

        self._fh = Wrapper()

    monkeypatch.setattr(recording.TimeseriesRecorder, "__init__", init)
    p = write(tmp_path, loop_toml(fixture_fmus, tmp_path / "runs"))
    out = tmp_path / "run"
    for master in ("compiled", "python"):
        out = tmp_path / f"run-{master}"
        rc, _, err = cli(p, "-q", "--in-process", "--out", out, "--set", "simulation.stop=100",
                         "--set", f'simulation.master="{master}"')
        assert rc == 1 and "internal error" not in err, (master, err)
        st = status(out)
        assert st["status"] == "error" and "disk is full" in st["message"], (master, st)
        assert (out / "timeseries.csv").exists()


def test_enospc_writing_status_json_uses_the_reserve(tmp_path, monkeypatch):
    from pppauv_cosim.results import recording, runfolder

    d = tmp_path / "r"
    d.mkdir()
    runfolder.reserve(d)
    assert (d / runfolder.RESERVE_NAME).stat().st_size == runfolder.RESERVE_BYTES
    calls = []
    orig = recording.write_json_atomic

    def full_once(path, obj):
        calls.append(path)
        if len(calls) == 1:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
        return orig(path, obj)

    monkeypatch.setattr(recording, "write_json_atomic", full_once)
    runfolder.write_status(d, {"status": "error", "message": "x"})
    assert not (d / runfolder.RESERVE_NAME).exists()          # freed for the retry
    st = status(d)
    assert st["status"] == "error" and st["disk_full"] is True


def test_an_internal_error_finalizes_the_running_status(fixture_fmus, tmp_path, monkeypatch):
    from pppauv_cosim.execution import run

    def boom(*a, **k):
        raise RuntimeError("a bug in the master")

    monkeypatch.setattr(run, "execute", boom)
    p = write(tmp_path, loop_toml(fixture_fmus, tmp_path / "runs"))
    rc, _, err = cli(p, "-q", "--in-process", "--out", tmp_path / "run")
    assert rc == 1 and "internal error: RuntimeError: a bug in the master" in err, err
    st = status(tmp_path / "run")
    assert st["status"] == "error" and "a bug in the master" in st["message"], st


# ----------------------------------------------------------------------------------------------
# recorder paths


def test_a_stop_that_output_interval_does_not_divide_records_t_stop(fixture_fmus, tmp_path):
    p = write(tmp_path, loop_toml(fixture_fmus, tmp_path / "runs"))
    rc, _, err = cli(p, "-q", "--in-process", "--no-postprocess", "--out", tmp_path / "run",
                     "--set", "simulation.stop=1.0", "--set", "simulation.output_interval=0.3")
    assert rc == 0, err
    from pppauv_cosim.results.recording import read_timeseries

    t = read_timeseries(tmp_path / "run")["time"]
    assert np.allclose(t, [0.0, 0.3, 0.6, 0.9, 1.0]), t
    assert t[-1] == 1.0


def test_thinning_at_a_row_that_is_not_a_multiple_of_the_new_stride(tmp_path):
    """An in-memory copy of 17 rows: it fills at row 17 and is halved (stride 2) -- row 17 itself
    is odd and must not enter the table; the next thinning comes at row 34 (stride 4, 34 is not
    a multiple of 4). Every kept row is a multiple of the current stride, none is missing."""
    from pppauv_cosim.results.recording import TimeseriesRecorder

    rec = TimeseriesRecorder(tmp_path, ["a"], expected_rows=17)
    assert rec._cap == 17
    n = 200
    thinned_at = []
    for i in range(n):
        before = rec._mstride
        rec.write(float(i), [float(i)])
        if rec._mstride != before:
            thinned_at.append((i, rec._mstride))
        kept = rec._mem[: rec._mrows, 0]
        assert np.array_equal(kept, np.arange(0, i + 1, rec._mstride, dtype=float)), \
            (i, rec._mstride, kept)
    assert (17, 2) in thinned_at and (34, 4) in thinned_at, thinned_at
    rec.close()
    s = rec.series()
    assert np.array_equal(s["time"], np.arange(0, n, rec.memory_stride, dtype=float))
    assert np.array_equal(s["a"], s["time"])
    assert len(np.loadtxt(tmp_path / "timeseries.csv", delimiter=",", skiprows=1)) == n
