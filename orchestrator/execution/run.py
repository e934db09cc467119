"""Execution: one run end to end -- :func:`setup`, :func:`run_system`, :func:`execute` (run folder,
metadata, master, status.json, then the results hooks) and :class:`RunResult`;
:func:`run_scenario` is what the public API exports (:mod:`pppauv_cosim.api`).

May import: errors, setup, execution.*, results (lazily, as hooks)."""
from __future__ import annotations

import os
import platform
import signal
import sys
import time
from pathlib import Path

from ..errors import RunFailure
from ..setup.scenario import Scenario, load_scenario
from ..setup.system import System, build_system
from .result import RunResult, failure_fields

from .heartbeat import HB_PHASE, STOP_SIGNALS, _PHASE_CODE, new_heartbeat
from .master import Master, _Interrupt, _PythonWarningsToLog
from . import derivatives
from .observers import ProgressBar, TextProgress
from .slots import _KIND_OF

# ----------------------------------------------------------------------------------------------
# Python API


def _versions() -> dict:
    from .versions import package_versions    # cheap: versions remembered across runs

    return package_versions()


_GIT_COMMIT: list = []


def remember_git_commit() -> None:
    """Look the commit up once for this process and the runs it forks (a campaign worker)."""
    _GIT_COMMIT[:] = [_git_commit()]


def _git_commit() -> str | None:
    """The checkout's commit, + "-dirty" when orchestrator/ or fmu_src/ differ from it (None
    outside a git checkout, e.g. an installed wheel). One ``git status`` call (~5 ms)."""
    if _GIT_COMMIT:
        return _GIT_COMMIT[0]
    try:
        import subprocess

        root = Path(__file__).resolve().parents[2]       # orchestrator/execution/run.py
        if not (root / ".git").exists() or not (root / "orchestrator").is_dir():
            return None
        r = subprocess.run(["git", "-C", str(root), "status", "--porcelain=v2", "--branch",
                            "--", "orchestrator", "fmu_src"], capture_output=True, text=True,
                           timeout=5)
        if r.returncode != 0:
            return None
        lines = r.stdout.splitlines()
        oid = next((x.split()[2] for x in lines if x.startswith("# branch.oid ")), None)
        if oid is None or oid == "(initial)":
            return None
        dirty = any(not x.startswith("#") for x in lines)
        return oid + ("-dirty" if dirty else "")
    except Exception:
        return None


def metadata_for(system: System, run_dir: Path, argv=None) -> dict:
    import hashlib
    import json

    sc = system.scenario
    resolved = sc.resolved()
    canon = json.dumps(resolved, sort_keys=True, default=str).encode()
    scen_sha = None
    if sc.path is not None:
        try:
            scen_sha = hashlib.sha256(sc.path.read_bytes()).hexdigest()
        except OSError:
            pass
    return {
        "tool": "pppauv-cosim",
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "run_dir": str(run_dir),
        "scenario_file": str(sc.path.resolve()) if sc.path is not None else None,
        "scenario_sha256": scen_sha,
        "resolved_scenario": resolved,
        "resolved_scenario_sha256": hashlib.sha256(canon).hexdigest(),
        "overrides": list(sc.overrides),
        "seed": system.simulation.seed,
        "algorithm": system.simulation.algorithm,
        "step": system.simulation.step,
        "n_steps": system.simulation.n_steps,
        "record_every": system.simulation.record_every,
        "order": list(system.order),
        "cycle_breaks": list(system.cycle_breaks),
        "input_derivatives": derivatives.describe(system),
        "vehicles": [v.as_dict() for v in system.vehicles],
        "signals": system.signal_names,
        "fmus": {k: {"spec": f.spec, "path": str(f.path), "sha256": f.sha256,
                     "model_name": f.model_name, "guid": f.guid,
                     "generation_tool": f.generation_tool, "builtin": f.builtin}
                 for k, f in system.fmus.items()},
        "warnings": list(system.warnings),
        "warning_details": dict(getattr(system, "warning_details", {}) or {}),
        "packages": _versions(),
        "python": sys.version,
        "platform": platform.platform(),
        "machine": platform.machine(),
        "argv": list(argv) if argv is not None else list(sys.argv),
        "git_commit": _git_commit(),
        "wall_time": None,
    }


def setup(source, overrides=None, log=None) -> System:
    """Load and check a scenario (no FMU is instantiated)."""
    from ..errors import ScenarioError
    from ..limits import check_environment

    for var, why in check_environment()[:1]:
        raise ScenarioError(why, file=f"environment variable {var}", hint="unset it or fix the "
                            "value")
    sc = source if isinstance(source, Scenario) else load_scenario(source, overrides)
    return build_system(sc, log=log)


def run_system(system: System, out_dir=None, overwrite=False, quiet=True, log=None,
               postprocess=True, progress=None, argv=None, isolate=False) -> RunResult:
    """Run a checked system; record into a new run folder. See :func:`run_scenario`.

    ``postprocess``: True = the online metrics, metrics files and plots; "metrics" = without
    the plots; False = neither.

    ``isolate=True``: run the FMUs in a worker process supervised by this one
    (:mod:`pppauv_cosim.execution.supervisor`): a crashing, hanging or self-killing FMU cannot take this
    process down, ``simulation.step_timeout`` / ``timeout`` stop a hung call, and ``status.json``
    names the block, the time and how it failed. ``False``: everything in this process."""
    emit = log or (lambda msg: None)
    # the stop signals are caught from before the first write into the run folder: one that
    # arrives before the run proper starts stops it at its first step (status interrupted)
    beat = new_heartbeat()
    with _Interrupt(beat) as early:
        return _run_system(system, out_dir, overwrite, emit, quiet=quiet, postprocess=postprocess,
                           progress=progress, argv=argv, isolate=isolate, early=early)


def _run_system(system, out_dir, overwrite, emit, *, quiet, postprocess, progress, argv, isolate,
                early):
    from ..results import recording, runfolder

    sc = system.scenario
    if out_dir is None:         # runs that died without a final status: settled first
        runfolder.settle_dead(sc.outputs["directory"])
    else:
        runfolder.settle_if_dead(out_dir)
    run_dir = recording.make_run_dir(sc.outputs["directory"], sc.stem, out=out_dir,
                                     overwrite=overwrite)
    try:
        return _run_in(system, run_dir, emit, quiet=quiet, postprocess=postprocess,
                       progress=progress, argv=argv, isolate=isolate, early=early)
    except OSError as exc:      # a write error outside the run proper (e.g. extracting the FMUs)
        msg = runfolder.describe_write_error(exc, "the run's files")
        runfolder.finalize(run_dir, "error", msg, kind="write_error",
                           how={"errno": exc.errno, "exception": type(exc).__name__})
        return RunResult(status="error", run_dir=run_dir, series={}, system=system,
                         wall_time=0.0, message=msg)
    except BaseException as exc:   # a bug or Ctrl-C outside the master: never leave 'running'
        if isinstance(exc, KeyboardInterrupt):
            runfolder.finalize(run_dir, "interrupted", "interrupted (Ctrl-C)", kind="interrupted")
        else:
            runfolder.finalize(run_dir, "error", f"{type(exc).__name__}: {exc}", kind="error",
                               how={"exception": type(exc).__name__})
        raise
    finally:
        runfolder.finish(run_dir)


def _run_in(system, run_dir, emit, *, quiet, postprocess, progress, argv, isolate, early):
    from ..results import recording, runfolder

    runfolder.reserve(run_dir)
    use_worker = False
    if isolate:
        from . import supervisor

        use_worker = supervisor.available()
        if not use_worker:
            emit("warning: no os.fork on this platform; running the FMUs in this process")
    meta = metadata_for(system, run_dir, argv)
    meta["execution"] = "worker" if use_worker else "in-process"
    status = {"status": "running", "message": "", "instance": None, "variable": None,
              "time": None, "steps_done": 0, "steps_total": system.simulation.n_steps,
              "pid": os.getpid(), "execution": meta["execution"]}
    try:
        write_metadata(run_dir, meta)
        recording.write_json_atomic(run_dir / "status.json", status)
    except OSError as exc:
        msg = runfolder.describe_write_error(exc, "metadata.json/status.json")
        runfolder.write_status(run_dir, dict(status, status="error", message=msg,
                                             kind="write_error", how={"errno": exc.errno}))
        return RunResult(status="error", run_dir=run_dir, series={}, system=system,
                         wall_time=0.0, message=msg)
    tty = sys.stderr.isatty()
    show_bar = progress if progress is not None else (not quiet and tty)
    show_text = progress is None and not quiet and not tty
    if use_worker:
        return supervisor.run_supervised(system, run_dir, meta, execute=execute, emit=emit,
                                         postprocess=postprocess, show_bar=show_bar,
                                         show_text=show_text, early=early.flag)
    observers = [ProgressBar()] if show_bar else [TextProgress()] if show_text else []
    return execute(system, run_dir, meta, emit=emit, postprocess=postprocess,
                   observers=observers, beat=early.flag)


def write_metadata(run_dir, meta: dict) -> None:
    """metadata.json, within ``MAX_METADATA_BYTES`` (:mod:`pppauv_cosim.limits`): above it the
    warnings are cut to the first ``MAX_WARNINGS_SHOWN`` (and a count), then the resolved
    scenario is replaced by a note (its sha256 stays)."""
    import json

    from .. import limits
    from ..results import recording

    cap = limits.get("MAX_METADATA_BYTES")

    def size(m):
        return len(json.dumps(recording._clean(m), indent=2, default=recording._json_default))

    if cap and size(meta) > cap:
        meta = dict(meta)
        ws = list(meta.get("warnings") or [])
        n = limits.get("MAX_WARNINGS_SHOWN") or 20
        if len(ws) > n:
            meta["warnings"] = ws[:n]
            meta["warnings_omitted"] = len(ws) - n
        if size(meta) > cap:
            meta["resolved_scenario"] = {
                "omitted": f"too big for metadata.json ({limits.describe('MAX_METADATA_BYTES')})"
                           "; see resolved_scenario_sha256 and the scenario file"}
        meta["truncated"] = limits.describe("MAX_METADATA_BYTES")
    recording.write_json_atomic(Path(run_dir) / "metadata.json", meta)


def execute(system: System, run_dir: Path, meta: dict, *, emit=None, postprocess=True,
            observers=(), beat=None, flush_seconds: float = 1.0, signals=None) -> RunResult:
    """Run ``system`` in this process into the prepared ``run_dir`` (metadata.json written).

    Order of the end (a crash in an FMU's fmi2FreeInstance must not lose anything): close and
    rename the time series, write status.json, then terminate/free the instances, then the
    metrics/plots hooks (status.json updated with their errors). ``beat``: the heartbeat array
    (shared with a supervisor); ``flush_seconds``: see TimeseriesRecorder; ``signals``: those
    turned into a clean stop (default SIGINT, SIGTERM and SIGHUP)."""
    from ..results import recording, runfolder
    from .messagelog import MessageLog
    from .slots import warning_summary

    emit = emit or (lambda msg: None)
    sc = system.scenario
    beat = beat if beat is not None else new_heartbeat()
    sink = MessageLog(run_dir)

    kinds = [_KIND_OF[s.var.type] for s in system.signals]
    n_rows = system.simulation.n_steps // system.simulation.record_every + 2
    rec = recording.TimeseriesRecorder(run_dir, system.signal_names, kinds, expected_rows=n_rows,
                                       fmt=sc.outputs["format"], flush_seconds=flush_seconds)
    observers = list(observers)
    if postprocess:          # metrics at every macro step; a problem here never fails the run
        try:
            from ..results import online_metrics

            online_metrics.attach(system, observers)
        except Exception as exc:
            system.online_metrics = None
            emit(f"warning: online metrics unavailable ({type(exc).__name__}: {exc}); metrics "
                 "come from the recorded samples")
    master = Master(system, recorder=rec, observers=observers, log=emit, message_sink=sink,
                    beat=beat)
    failure = None
    write_error = None
    warnings = list(system.warnings)
    wall0 = time.perf_counter()
    sig = STOP_SIGNALS if signals is None else signals
    with _Interrupt(beat, signals=sig) as intr, _PythonWarningsToLog(sink) as pyw:
        try:
            try:
                master.run(interrupt=intr, timeout=system.simulation.timeout, shutdown=False)
            except RunFailure as f:
                failure = f
            wall = time.perf_counter() - wall0
            beat[HB_PHASE] = _PHASE_CODE["writing results"]
            try:
                rec.close()
            except OSError as exc:     # a full disk: the complete rows are kept
                write_error = exc
            if sc.outputs["format"] == "parquet" and write_error is None:
                try:
                    rec.write_parquet()
                except ImportError:
                    warnings.append("outputs.format: parquet needs pyarrow (pip install pyarrow); "
                                    "only timeseries.csv was written")
                    emit("warning: " + warnings[-1])
                except Exception as exc:
                    warnings.append(f"outputs.format: writing parquet failed: {exc}")
                    emit("warning: " + warnings[-1])
            st = "ok" if failure is None else failure.status
            msg = "completed" if failure is None else failure.message
            if write_error is not None:
                st = "error"
                msg = (runfolder.describe_write_error(write_error, "the time series") +
                       f"; {rec.rows_on_disk or 0} complete rows kept" +
                       (f" (the run had stopped: {failure.message})" if failure else ""))
            fmi_warn, warn_lines = warning_summary(master._ordered)
            for w in warn_lines:
                emit("warning: " + w)
            warnings.extend(warn_lines)
            sim_t = master.time - system.simulation.start
            status = {"status": st, "message": msg,
                      "time": failure.time if failure else master.time,
                      **failure_fields(failure),
                      "steps_done": master.steps_done, "steps_total": system.simulation.n_steps,
                      "sim_time": master.time,
                      "rows": rec.rows if rec.rows_on_disk is None else rec.rows_on_disk,
                      "memory_stride": rec.memory_stride, "wall_time": wall,
                      "realtime_factor": (sim_t / wall) if wall > 0 else None,
                      "timeseries": recording.CSV_NAME,
                      "timeseries_sha256": _sha_or_none(recording, rec.final),
                      "execution": meta.get("execution", "in-process"), "pid": os.getpid(),
                      "master": getattr(master, "loop_kind", None)}
            try:
                status.update(_events_and_pacing(master, run_dir, emit))
            except OSError as exc:      # events.csv on a full disk: the status still gets written
                emit("warning: " + runfolder.describe_write_error(exc, "events.csv"))
            if write_error is not None:
                status.update(kind="write_error", how={"errno": write_error.errno,
                                                       "file": recording.PARTIAL_NAME,
                                                       "disk_full": runfolder.is_disk_full(
                                                           write_error)})
            if fmi_warn:
                status["fmi_warnings"] = fmi_warn
            if sink.dropped:
                status["fmu_messages_dropped"] = sink.dropped
            if status["execution"] == "worker":    # this is the worker; pid = the supervisor
                status.update(pid=os.getppid(), worker_pid=os.getpid())
            if failure is not None and getattr(failure, "traceback", None):
                status["traceback"] = failure.traceback
            runfolder.write_status(run_dir, status)
            beat[HB_PHASE] = _PHASE_CODE["shutdown"]
            master.shutdown()
        finally:
            if not rec.closed:      # an exception above: keep what was recorded
                try:
                    rec.close()
                except Exception:
                    pass
            master.shutdown()
            sink.close()
    if pyw.count:
        emit(f"warning: the FMUs issued {pyw.count} Python warning(s) during the run; see "
             f"{run_dir / 'fmu_messages.log'}")
    series = rec.series()
    result = RunResult(status=st, run_dir=run_dir, series=series, system=system, wall_time=wall,
                       message=msg, failure=failure, steps_done=master.steps_done,
                       warnings=warnings)
    if failure is None and write_error is None and postprocess:
        beat[HB_PHASE] = _PHASE_CODE["postprocess"]
        post = _postprocess(run_dir, series, system, emit, plots=postprocess != "metrics")
        if post:
            status["postprocess_errors"] = post
            result.warnings.extend(post)
            runfolder.write_status(run_dir, status)
    meta["wall_time"] = wall
    meta["warnings"] = warnings
    try:
        write_metadata(run_dir, meta)
    except OSError as exc:
        emit("warning: " + runfolder.describe_write_error(exc, "metadata.json (final)"))
    beat[HB_PHASE] = _PHASE_CODE["done"]
    return result


def _events_and_pacing(master, run_dir, emit) -> dict:
    """events.csv of the applied scenario events (execution.events) and the real-time report
    (execution.pacing) -> the fields they add to status.json (none for a run without either)."""
    out = {}
    if master.events is not None:
        from .events import EVENTS_CSV, write_events_csv

        write_events_csv(run_dir / EVENTS_CSV, master.events.records)
        out.update(events_applied=len(master.events.records), events_file=EVENTS_CSV)
    if master.pacer is not None:
        from .pacing import summary_line

        rep = master.pacer.report()
        out["real_time"] = rep
        if not rep["kept_up"]:
            emit("warning: " + summary_line(rep))
    return out
def _sha_or_none(recording, path):
    try:
        return recording.file_sha256(path)
    except OSError:
        return None


def _postprocess(run_dir, series, system, emit, plots=True) -> list:
    """Call the results hooks -- metrics.compute_and_write, plots.make_plots,
    report.write_report (the last two only with ``plots``) -- if those modules exist, with a
    ``progress:`` line per phase (and per figure). Returns error messages (a failing hook never
    fails the run)."""
    import importlib
    import importlib.util
    import inspect

    errors = []
    t0 = time.perf_counter()
    hooks = (("pppauv_cosim.results.metrics", "compute_and_write", "metrics"),
             ("pppauv_cosim.results.plots", "make_plots", "figures"),
             ("pppauv_cosim.results.report", "write_report", "report.html"))
    for mod, fn, what in hooks if plots else hooks[:1]:
        try:
            if importlib.util.find_spec(mod) is None:
                continue
        except (ImportError, ValueError):
            continue
        try:
            m = importlib.import_module(mod)
            f = getattr(m, fn, None)
            if f is None:
                continue
            emit(f"progress: post-processing: {what} ({time.perf_counter() - t0:.1f} s)")
            try:
                kw = {"progress": lambda text: emit(f"progress: post-processing: {text}")} \
                    if "progress" in inspect.signature(f).parameters else {}
            except (TypeError, ValueError):
                kw = {}
            f(run_dir, series, system, **kw)
        except Exception as exc:
            text = f"{mod}.{fn} failed: {type(exc).__name__}: {exc}"
            errors.append(text)
            emit("warning: " + text)
    emit(f"progress: post-processing: done ({time.perf_counter() - t0:.1f} s)")
    return errors


def run_scenario(path_or_dict, overrides=None, out_dir=None, quiet=True, *, overwrite=False,
                 log=None, postprocess=True, progress=None, argv=None,
                 isolate=False) -> RunResult:
    """Load, check and run a scenario; returns a :class:`RunResult`.

    ``path_or_dict``: a TOML path or an equivalent dict; ``overrides``: ``['k=v', ...]`` as
    ``--set``, or a dict ``{'simulation.stop': 200}``; ``out_dir``: exact run folder (else a new one under ``outputs.directory``).
    Raises :class:`~pppauv_cosim.errors.ScenarioError` for setup problems; run failures and
    interruptions are reported in the result (``status``, ``failure``), never raised.
    ``log``: callable for warnings/messages (default: print to stderr unless ``quiet``).
    ``isolate``: run the FMUs in a supervised worker process (the CLI's default; see
    :func:`run_system`); the default here is this process.
    """
    if log is None:
        log = (lambda msg="": None) if quiet else (lambda msg="": print(msg, file=sys.stderr))
    system = setup(path_or_dict, overrides,
                   log=lambda msg="": None if "up to date" in str(msg) else log(msg))
    for w in system.warnings:
        log("warning: " + w)
    return run_system(system, out_dir=out_dir, overwrite=overwrite, quiet=quiet, log=log,
                      postprocess=postprocess, progress=progress, argv=argv, isolate=isolate)
