"""Campaigns: one run on the worker side -- the Dask task (:func:`execute_run`) and the run process
it starts (``python -m pppauv_cosim.campaigns --run-one FILE``, :func:`run_one`), killed with its
process group after the per-run timeout.

May import: errors, setup, execution.run, results; campaigns.{spec,folders}."""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

from ..errors import EXIT_FAILED, EXIT_OK, EXIT_SETUP, ScenarioError

from .folders import _relabel, read_record
from .spec import EXIT_ORPHAN, FINISHED, LOG, RECORD, REQUEST, ROOT
from .tables import _followers, flatten_rows, headline_from_rows, series_metrics

# one run (worker side: the Dask task, and the run process it starts)


def _base_record(run_id, index, values) -> dict:
    return {"run_id": run_id, "index": index, "values": values, "status": "failed",
            "error_kind": None, "error": "", "wall_time": None, "sim_time": None,
            "returncode": None, "metrics": {}, "init": {}, "host": None, "finished": None}


def _kill_group(proc):
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError, AttributeError):
        try:
            proc.kill()
        except ProcessLookupError:
            pass


def _last_time(run_dir: Path):
    """Simulated time of the last row on disk (partial or final time series)."""
    for name in ("timeseries.partial.csv", "timeseries.csv"):
        p = run_dir / name
        if not p.exists():
            continue
        try:
            with open(p, "rb") as fh:
                fh.seek(0, 2)
                size = fh.tell()
                fh.seek(max(0, size - 65536))
                lines = fh.read().decode("utf-8", "replace").splitlines()
            for line in reversed(lines[1:] if size <= 65536 else lines):
                head = line.split(",", 1)[0]
                try:
                    return float(head)
                except ValueError:
                    continue
        except OSError:
            pass
    return None


def _signame(rc: int) -> str:
    try:
        return signal.Signals(-rc).name
    except (ValueError, AttributeError):
        return f"signal {-rc}"


def execute_run(task: dict) -> dict:
    """The Dask task of one run: start the run process, wait for it with the per-run timeout,
    kill it (with its process group) if it hangs, write ``sweep_run.json``. Never raises for a
    failing run."""
    import socket

    from ..results.recording import write_json_atomic

    camp = Path(task["campaign"])
    rid = task["run_id"]
    run_dir = camp / "runs" / rid
    if not task.get("force"):
        old = read_record(run_dir)
        if old is not None and old.get("status") in FINISHED:   # e.g. a retried task
            return old
    if run_dir.exists():            # an unfinished earlier attempt: start afresh
        shutil.rmtree(run_dir, ignore_errors=True)
    work = camp / "runs" / f".{rid}.work"
    shutil.rmtree(work, ignore_errors=True)
    (work / "tmp").mkdir(parents=True)
    req = dict(task, run_dir=str(run_dir), result=str(work / "result.json"), ppid=os.getpid())
    write_json_atomic(work / REQUEST, req)
    env = dict(os.environ)
    pp = env.get("PYTHONPATH", "")
    root = task.get("root") or str(ROOT)
    if root not in pp.split(os.pathsep):
        env["PYTHONPATH"] = root + (os.pathsep + pp if pp else "")
    env.update(TMPDIR=str(work / "tmp"), MPLBACKEND="Agg", OMP_NUM_THREADS="1",
               OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    rec = _base_record(rid, task["index"], task["values"])
    rec["host"] = socket.gethostname()
    timeout = float(task.get("timeout") or 0.0)
    t0 = time.perf_counter()
    timed_out = False
    with open(work / LOG, "wb") as logfh:
        if task.get("fork", True) and hasattr(os, "fork"):
            proc = _ForkedRun(work / REQUEST, logfh, env, camp)
        else:
            proc = subprocess.Popen([sys.executable, "-m", "pppauv_cosim.campaigns", "--run-one",
                                     str(work / REQUEST)], stdin=subprocess.DEVNULL,
                                    stdout=logfh, stderr=subprocess.STDOUT, env=env,
                                    cwd=str(camp), start_new_session=True)
        rec["pid"] = proc.pid
        try:
            rc = proc.wait(timeout=timeout if timeout > 0 else None)
        except subprocess.TimeoutExpired:
            timed_out = True
            _kill_group(proc)
            rc = proc.wait()
        except BaseException:
            _kill_group(proc)
            proc.wait()
            raise
    wall = time.perf_counter() - t0
    rec["wall_time"] = wall
    rec["returncode"] = rc
    child = None
    try:
        child = json.loads((work / "result.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        pass
    if timed_out:
        t = _last_time(run_dir)
        where = f"; the last sample on disk is t = {t!r} s" if t is not None else ""
        rec.update(status="timeout", error_kind="timeout", sim_time=t,
                   error=f"timeout: the run took longer than sweep.timeout = {timeout:g} s of wall "
                         f"time and was killed{where}")
        _mark_killed(run_dir, rec["error"], t)
    elif child is not None:
        rec.update({k: child.get(k, rec.get(k)) for k in
                    ("status", "error_kind", "error", "sim_time", "metrics", "init",
                     "metrics_error")})
    else:
        t = _last_time(run_dir)
        how = f"was killed by {_signame(rc)}" if rc < 0 else f"exited with status {rc}"
        tail = _log_tail(work / LOG)
        rec.update(status="failed", error_kind="crash", sim_time=t,
                   error=f"the run process {how} without a result" +
                         (f" (last sample on disk t = {t!r} s)" if t is not None else "") +
                         (f"; log: {tail}" if tail else ""))
        _mark_killed(run_dir, rec["error"], t)
    rec["finished"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    run_dir.mkdir(parents=True, exist_ok=True)
    for name in (LOG, REQUEST):
        try:
            os.replace(work / name, run_dir / name)
        except OSError:
            pass
    write_json_atomic(run_dir / RECORD, rec)
    shutil.rmtree(work, ignore_errors=True)
    return rec


def _warm_imports():
    """What every run process needs, imported once in the Dask worker: a forked run process
    starts with it (about 0.3 s of imports less per run than a fresh interpreter; the modules a
    run imports on its way -- the C loop, the FMU slaves, the run-folder lock -- included)."""
    import filelock  # noqa: F401
    import platformdirs  # noqa: F401

    from .. import scratch  # noqa: F401
    from ..execution import cloop, fmu_slaves, messagelog, run, versions  # noqa: F401
    from ..fmus import platforms, stamps  # noqa: F401
    from ..results import link_metrics, metrics, online_metrics, recording, runfolder  # noqa: F401
    from ..setup import scenario  # noqa: F401


_WARM: set = set()


def _warm_setup(request):
    """Set the scenario up once in the Dask worker (not run): the forked run processes then
    find its FMUs' parsed modelDescriptions in the cache of setup.fmu_files and the FMUs
    extracted (execution.slots, a private folder of the worker shared with its forks, as the
    supervisor does); the git commit is looked up once as well."""
    try:
        req = json.loads(Path(request).read_text(encoding="utf-8"))
        key = json.dumps(req.get("data"), sort_keys=True, default=str)[:100000]
        if key in _WARM:
            return
        from ..execution import run as R
        from ..setup.scenario import load_scenario

        system = R.setup(load_scenario(req["data"], req["overrides"]), log=lambda msg="": None)
        R.remember_git_commit()
        from ..execution import slots

        for f in system.fmus.values():   # extracted once: the run processes load them from there
            slots.extracted_dir(f)
        _WARM.add(key)
    except Exception:
        pass        # the run process reports what is wrong


class _ForkedRun:
    """The run process as a fork of this (warm) worker process instead of a fresh interpreter:
    the same request file, log file, environment, working folder and own session (killed with
    its process group on a timeout); the child runs :func:`run_one` and leaves with
    ``os._exit``. ``wait(timeout)`` and ``pid`` as subprocess.Popen."""

    def __init__(self, request, logfh, env, cwd):
        _warm_imports()
        _warm_setup(request)
        for f in (sys.stdout, sys.stderr):
            try:
                f.flush()
            except Exception:
                pass
        pid = os.fork()
        if pid == 0:     # pragma: no cover - the run process (coverage does not follow _exit)
            code = EXIT_FAILED
            try:
                for sig in (signal.SIGINT, signal.SIGTERM):
                    signal.signal(sig, signal.SIG_DFL)        # not the Dask worker's handlers
                os.setsid()
                fd = logfh.fileno()
                devnull = os.open(os.devnull, os.O_RDONLY)
                os.dup2(devnull, 0)
                os.dup2(fd, 1)
                os.dup2(fd, 2)
                os.environ.clear()
                os.environ.update(env)
                os.chdir(cwd)
                import tempfile

                from ..results import recording

                tempfile.tempdir = None          # TMPDIR of this run
                recording.FSYNC = False          # the record (sweep_run.json) is fsynced
                code = run_one(request)
            except BaseException:
                import traceback

                traceback.print_exc()
            finally:
                try:
                    sys.stdout.flush()
                    sys.stderr.flush()
                except Exception:
                    pass
                os._exit(code)
        self.pid = pid
        self.returncode = None

    def poll(self):
        if self.returncode is None:
            done, status = os.waitpid(self.pid, os.WNOHANG)
            if done == self.pid:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout=None):
        if self.returncode is not None:
            return self.returncode
        if timeout is None:
            _, status = os.waitpid(self.pid, 0)
            self.returncode = os.waitstatus_to_exitcode(status)
            return self.returncode
        deadline = time.monotonic() + timeout
        if self._wait_pidfd(timeout):
            return self.returncode
        delay = 0.001
        while self.poll() is None:
            left = deadline - time.monotonic()
            if left <= 0:
                raise subprocess.TimeoutExpired(["run_one"], timeout)
            time.sleep(min(delay, left))
            delay = min(delay * 2, 0.02)
        return self.returncode

    def _wait_pidfd(self, timeout) -> bool:
        """Wait on a pidfd (Linux ≥ 5.3): woken when the run process ends, not at the next
        poll. True when it ended (returncode set); False without pidfd or on the timeout's
        expiry (the polling loop then decides)."""
        import select

        try:
            fd = os.pidfd_open(self.pid)
        except (AttributeError, OSError):
            return False
        try:
            p = select.poll()
            p.register(fd, select.POLLIN)
            end = time.monotonic() + timeout
            left = end - time.monotonic()
            if left <= 0 or not p.poll(max(1, int(left * 1000) + 1)):
                return False
            return self.poll() is not None
        except InterruptedError:
            return False
        finally:
            os.close(fd)

    def kill(self):
        try:
            os.kill(self.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def _log_tail(path: Path, n=300) -> str:
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return ""
    lines = [l.strip() for l in text.splitlines() if l.strip()]
    return " | ".join(lines[-3:])[-n:]


def _mark_killed(run_dir: Path, message: str, t):
    """A killed run's status.json still says 'running': say what happened."""
    from ..results.recording import write_json_atomic

    p = run_dir / "status.json"
    try:
        st = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return
    if st.get("status") == "running":
        st.update(status="failed", message=message, time=t, killed_by="pppauv-cosim sweep")
        try:
            write_json_atomic(p, st)
        except OSError:
            pass


def _arm_parent_death(ppid: int | None):
    """The run process dies with its Dask worker: PR_SET_PDEATHSIG on Linux, a watchdog thread
    elsewhere (and as a backstop)."""
    import threading

    from ..execution.heartbeat import parent_death_signal

    parent_death_signal(signal.SIGKILL)
    if ppid and os.getppid() != ppid:
        os._exit(EXIT_ORPHAN)

    def watch():
        while True:
            time.sleep(2.0)
            if ppid and os.getppid() != ppid:
                os._exit(EXIT_ORPHAN)

    threading.Thread(target=watch, daemon=True, name="parent-watch").start()


def run_one(request_path) -> int:
    """The run process: load the base + overrides, run with the results in ``run_dir``, compute
    the metrics, write the result file. Exit 0 ok, 1 failed, 2 setup error."""
    from ..results.recording import write_json_atomic

    req = json.loads(Path(request_path).read_text(encoding="utf-8"))
    _arm_parent_death(req.get("ppid"))
    out = {"status": "failed", "error_kind": None, "error": "", "sim_time": None,
           "metrics": {}, "init": {}}
    result_path = Path(req["result"])
    label = req.get("label", "<scenario>")
    run_dir = Path(req["run_dir"])
    code = EXIT_FAILED
    try:
        from ..execution.run import run_system, setup
        from ..setup.scenario import load_scenario

        try:
            sc = load_scenario(req["data"], req["overrides"])
        except ScenarioError as e:
            raise _relabel(e, label, swept=True) from None
        if sc.formation and sc.formation.get("drawn_initial_states"):
            out["init"] = {f"{v}.{k}": x for v, d in sc.formation["drawn_initial_states"].items()
                           for k, x in d.items()}
        try:
            system = setup(sc, log=lambda msg="": None)
        except ScenarioError as e:
            raise _relabel(e, label, swept=True) from None
        res = run_system(system, out_dir=run_dir, overwrite=True, quiet=True,
                         log=lambda m="": print(m, file=sys.stderr), postprocess="metrics",
                         argv=["pppauv-cosim", "sweep", "--run-one", str(request_path)])
        out["sim_time"] = res.steps_done * system.simulation.step + system.simulation.start
        if res.ok:
            out["status"], code = "ok", EXIT_OK
            out["metrics"], merr = _run_metrics(res, system, req, run_dir)
            if merr:
                out["metrics_error"] = merr
        else:
            out.update(status="failed", error_kind="run", error=res.message)
            code = EXIT_FAILED
    except ScenarioError as e:
        out.update(status="failed", error_kind="setup", error=str(e))
        code = EXIT_SETUP
    except Exception as e:  # a bug or an FMU loader crash in Python: reported, not raised
        import traceback

        out.update(status="failed", error_kind="internal",
                   error=f"internal error: {type(e).__name__}: {e}")
        traceback.print_exc()
        code = EXIT_FAILED
    write_json_atomic(result_path, out)
    return code


def _run_metrics(res, system, req, run_dir):
    """(flat metrics dict, error text): the headline columns and the orchestrator's metrics rows
    flattened, from the run folder's metrics.json -- written by ``run_system(postprocess=
    "metrics")`` from the online metrics (every macro step; from the recorded samples with
    ``metrics.online = false``); without it, the headline from the controllers' e_* outputs
    (:func:`series_metrics`)."""
    import importlib
    import importlib.util

    # run_system wrote metrics.csv/json (its metrics hook); what failed there is in the warnings
    errors = [w for w in res.warnings if w.startswith("pppauv_cosim.results.metrics.")]
    hooks = []
    if req.get("run_plots"):
        hooks.append(("pppauv_cosim.results.plots", "make_plots"))
    for mod, fn in hooks:
        try:
            if importlib.util.find_spec(mod) is None:
                continue
            f = getattr(importlib.import_module(mod), fn, None)
            if f is not None:
                f(run_dir, res.series, system)
        except Exception as exc:
            errors.append(f"{mod}.{fn}: {type(exc).__name__}: {exc}")
    followers = [v.name for v in _followers(system)]
    m = {}
    mj = run_dir / "metrics.json"
    rows = None
    if mj.exists():
        try:
            rows = json.loads(mj.read_text(encoding="utf-8")).get("rows")
        except Exception as exc:
            errors.append(f"metrics.json: {type(exc).__name__}: {exc}")
    if rows:
        m.update(headline_from_rows(rows, followers))
        m.update(flatten_rows(rows))
    else:
        try:
            m.update(series_metrics(res.series, system, getattr(system.scenario, "metrics", None)))
        except Exception as exc:
            errors.append(f"sweep metrics: {type(exc).__name__}: {exc}")
    return m, "; ".join(errors)


