"""Integrity of the results (issue 7 item 3): a kill -9 at any moment leaves complete files (or
none), checksums in the metadata, byte-identical time series for the same scenario and seed, and
no run folder is ever overwritten unless asked."""
import csv
import hashlib
import json
import os
import random
import signal
import subprocess
import sys
import time

import pytest

from cosim_util import ROOT_DIR, fixture_fmus, loop_toml, write  # noqa: F401
from pppauv_cosim.cli import main
from pppauv_cosim.execution.run import run_scenario
from pppauv_cosim.results.recording import read_timeseries


def sha(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def check_csv(path, partial=False):
    """Every row complete: terminated, all columns, numbers. A partial file may end in one
    unterminated fragment (it is not a row)."""
    text = path.read_text(encoding="utf-8")
    lines = text.split("\n")
    tail = lines.pop()               # '' if the file ends with a newline
    if not partial:
        assert tail == "", f"{path.name}: unterminated last line {tail[:80]!r}"
    assert lines, f"{path.name}: no header"
    header = next(csv.reader([lines[0]]))
    assert header[0] == "time"
    for ln in lines[1:]:
        fields = ln.split(",")
        assert len(fields) == len(header), f"{path.name}: incomplete row {ln[:80]!r}"
        [float(x) for x in fields]
    return len(lines) - 1


def check_run_folder(d, allow_partial):
    """Every file present parses completely. Hidden ``.NAME.PID.tmp`` files are the temporaries
    of the atomic JSON writes (not results)."""
    names = sorted(p.name for p in d.iterdir() if not p.name.startswith("."))
    for name in names:
        p = d / name
        if name.endswith(".json"):
            json.loads(p.read_text(encoding="utf-8"))
        elif name == "timeseries.csv":
            check_csv(p)
        elif name == "timeseries.partial.csv":
            assert allow_partial, "partial time series left although a process survived"
            check_csv(p, partial=True)
        elif name.endswith(".log"):
            p.read_text(encoding="utf-8")
        else:
            raise AssertionError(f"unexpected file {name}")
    if "status.json" in names:
        st = json.loads((d / "status.json").read_text())
        assert st["status"] in ("running", "ok", "failed", "interrupted")
        if st["status"] != "running" and st.get("timeseries"):
            assert (d / "timeseries.csv").exists()
            assert sha(d / "timeseries.csv") == st["timeseries_sha256"]
    return names


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


def _rows_on_disk(out):
    try:
        return (out / "timeseries.partial.csv").read_bytes().count(b"\n") - 1
    except OSError:
        return 0


def _worker_pid(out):
    try:
        return json.loads((out / "status.json").read_text()).get("worker_pid")
    except (OSError, ValueError):
        return None


@pytest.mark.parametrize("whom", ["cli", "cli+worker"])
def test_kill_9_at_random_moments_leaves_complete_files(tmp_path, fixture_fmus, whom):
    """kill -9 of the CLI (its worker stops cleanly), or of the CLI and its worker at once (the
    worst case: only then may timeseries.partial.csv be left, with complete rows)."""
    p = write(tmp_path, loop_toml(fixture_fmus, tmp_path / "runs"))
    rng = random.Random(7 if whom == "cli" else 11)
    # (event, delay after it): two kills at moments after the start (wherever the run is by
    # then: setup, folder, metadata...), two at moments after rows have begun to be written
    delays = [("start", 0.05), ("start", 0.45)] + [("rows", rng.uniform(0.0, 0.5))
                                                   for _ in range(2)]
    seen_rows = 0
    for i, (event, delay) in enumerate(delays):
        out = tmp_path / f"run{i}"
        proc = subprocess.Popen([sys.executable, "-m", "pppauv_cosim.cli", str(p), "--out", str(out),
                                 "-q", "--set", "simulation.stop=1e5", "--set",
                                 "simulation.step=0.001", "--set",
                                 "simulation.output_interval=0.001"], cwd=ROOT_DIR,
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        wpid = None
        try:
            if event == "rows":         # an event, not a time: a loaded machine is slower
                deadline = time.monotonic() + 120
                while _rows_on_disk(out) < 20 and time.monotonic() < deadline:
                    assert proc.poll() is None, proc.stderr.read()
                    wpid = wpid or _worker_pid(out)
                    time.sleep(0.005)
            t_end = time.monotonic() + delay
            while time.monotonic() < t_end:
                wpid = wpid or _worker_pid(out)
                time.sleep(0.005)
            wpid = wpid or _worker_pid(out)
            proc.kill()
            if whom == "cli+worker" and wpid:
                try:
                    os.kill(wpid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            proc.wait(timeout=30)
            if wpid:
                deadline = time.monotonic() + 90
                while _alive(wpid) and time.monotonic() < deadline:
                    time.sleep(0.02)
                assert not _alive(wpid), "the worker outlived its supervisor"
        finally:
            if proc.poll() is None:
                proc.kill()
        assert "Traceback" not in proc.stderr.read()
        if not out.exists():
            continue               # killed before the run folder was made: nothing, fine
        names = check_run_folder(out, allow_partial=(whom == "cli+worker"))
        if whom == "cli" and wpid:
            # the worker got SIGTERM from the dying supervisor and finished the files itself
            st = json.loads((out / "status.json").read_text())
            assert st["status"] == "interrupted" and "timeseries.csv" in names
            seen_rows = max(seen_rows, st["rows"])
        for f in ("timeseries.csv", "timeseries.partial.csv"):
            if (out / f).exists():
                seen_rows = max(seen_rows, len(read_timeseries(out / f)["time"]))
    assert seen_rows > 10, "no kill landed while rows were being written"


def test_metadata_checksums(tmp_path, fixture_fmus):
    p = write(tmp_path, loop_toml(fixture_fmus, tmp_path / "runs"))
    assert main([str(p), "-q", "--set", "simulation.seed=5", "--out", str(tmp_path / "r")]) == 0
    d = tmp_path / "r"
    meta = json.loads((d / "metadata.json").read_text())
    st = json.loads((d / "status.json").read_text())
    for key, fmu in meta["fmus"].items():
        assert fmu["sha256"] == sha(fixture_fmus["FixtureGain" if key == "gain"
                                                  else "FixtureIntegrator"])
    assert meta["scenario_sha256"] == sha(p)
    canon = json.dumps(meta["resolved_scenario"], sort_keys=True, default=str).encode()
    assert meta["resolved_scenario_sha256"] == hashlib.sha256(canon).hexdigest()
    assert meta["resolved_scenario"]["simulation"]["seed"] == 5 == meta["seed"]
    assert meta["resolved_scenario"]["simulation"]["step_timeout"] == 0.0
    assert st["timeseries_sha256"] == sha(d / "timeseries.csv")
    assert meta["execution"] == st["execution"] == "worker"
    assert meta["packages"]["fmpy"] and meta["wall_time"] > 0


def test_same_scenario_and_seed_give_byte_identical_time_series(tmp_path, fmus):
    p = write(tmp_path, f"""
        [simulation]
        stop = 1.0
        seed = 3
        [formation]
        followers = 2
        [outputs]
        directory = "{tmp_path / 'runs'}"
    """)
    a = run_scenario(p, isolate=True, postprocess=False)
    b = run_scenario(p, isolate=True, postprocess=False)
    c = run_scenario(p, postprocess=False)                     # in-process: the same bytes
    d = run_scenario(p, ["simulation.seed=4"], isolate=True, postprocess=False)
    assert a.ok and b.ok and c.ok and d.ok
    ta, tb, tc, td = ((r.run_dir / "timeseries.csv").read_bytes() for r in (a, b, c, d))
    assert ta == tb == tc and len(ta) > 1000
    assert td != ta                   # another seed draws other follower initial states
    ma, mb = (json.loads((r.run_dir / "metadata.json").read_text()) for r in (a, b))
    assert ma["resolved_scenario_sha256"] == mb["resolved_scenario_sha256"]


def test_runs_started_together_never_share_a_folder(tmp_path, fixture_fmus):
    p = write(tmp_path, loop_toml(fixture_fmus, tmp_path / "runs"))
    procs = [subprocess.Popen([sys.executable, "-m", "pppauv_cosim.cli", str(p), "-q",
                               "--no-postprocess"], cwd=ROOT_DIR, stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE) for _ in range(3)]
    for pr in procs:
        assert pr.wait(timeout=60) == 0
    dirs = sorted((tmp_path / "runs").iterdir())
    assert len(dirs) == 3
    for d in dirs:
        assert check_run_folder(d, allow_partial=False) == ["metadata.json", "status.json",
                                                            "timeseries.csv"]
        assert json.loads((d / "status.json").read_text())["status"] == "ok"
    # --out never replaces an earlier run without --overwrite (see also test_cli)
    assert main([str(p), "-q", "--out", str(dirs[0])]) == 2
    assert json.loads((dirs[0] / "status.json").read_text())["status"] == "ok"
